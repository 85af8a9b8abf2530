//! The event publisher: unit-motion events from the model workers' channel to iceoryx2
//! subscribers (with a wake-up notify) and to an optional JSON Lines sink, and the daemon's
//! frame acknowledgements ([`FrameAck`]) to the captures on `<frames_service>/acks`. The channel
//! carries both ([`Outbound`]), so one thread owns every port the daemon sends on. After each
//! event it sent, the thread tells its [`Published`] hook (the daemon's `published.log`).
//!
//! The events service has safe overflow on, so a slow or dead controller never blocks the
//! publisher: it loses its own oldest events. The thread ends when every sender of the channel
//! is dropped, after publishing everything still queued (that is how shutdown flushes).
//!
//! iceoryx2 reclaims a dropped publisher's samples that a subscriber has not yet connected to
//! (a subscriber connects on its first `receive` after the publisher appeared). So before the
//! ports close the thread lingers for `linger` while subscribers exist: a subscriber woken by
//! the last notify connects within that time and then keeps every sample it was sent.

use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use crossbeam_channel::Receiver;

use super::ports::{self, Svc};
use super::{FrameAck, IpcError, UnitMotionEvent, monotonic_ns};
use iceoryx2::prelude::*;

/// Counters of the publisher thread.
#[derive(Debug, Default)]
pub struct PublishCounters {
    /// Events sent over iceoryx2.
    pub published: AtomicU64,
    /// Events written to the JSON Lines sink.
    pub written: AtomicU64,
    /// Failed sends or sink writes (each logged).
    pub errors: AtomicU64,
    /// Acks sent.
    pub acks: AtomicU64,
}

/// What the publisher thread sends.
#[derive(Debug, Clone, Copy)]
pub enum Outbound {
    /// An event for the controllers.
    Event(UnitMotionEvent),
    /// An acknowledgement for the captures.
    Ack(FrameAck),
}

/// Told of every event the publisher sent, right after the send (the daemon records it in its
/// `published.log`).
pub trait Published: Send {
    /// `event` was sent.
    fn published(&mut self, event: &UnitMotionEvent);
    /// The channel closed: the last call.
    fn close(&mut self) {}
}

/// Where the publisher thread sends.
#[derive(Debug, Clone)]
pub struct Services {
    /// The events service.
    pub events: String,
    /// The acks service ([`super::ports::acks_service_name`]), if acks are sent.
    pub acks: Option<String>,
}

/// Where JSON Lines go besides iceoryx2.
pub struct JsonSink {
    name: String,
    out: Box<dyn Write + Send>,
}

impl JsonSink {
    /// `"-"` = standard output, otherwise a file created (truncated) at `path`.
    pub fn open(path: &std::path::Path) -> Result<Self, IpcError> {
        let out: Box<dyn Write + Send> = if path.as_os_str() == "-" {
            Box::new(std::io::stdout())
        } else {
            Box::new(
                std::fs::File::create(path).map_err(|source| IpcError::Sink {
                    path: path.display().to_string(),
                    source,
                })?,
            )
        };
        Ok(Self {
            name: path.display().to_string(),
            out,
        })
    }

    /// A sink over any writer (named `name` in errors).
    pub fn new(name: &str, out: Box<dyn Write + Send>) -> Self {
        Self {
            name: name.into(),
            out,
        }
    }

    /// Writes one event as a JSON line and flushes, so readers see it live.
    pub fn write(&mut self, event: &UnitMotionEvent) -> Result<(), IpcError> {
        let sink_err = |source| IpcError::Sink {
            path: self.name.clone(),
            source,
        };
        writeln!(self.out, "{}", event.to_json()).map_err(sink_err)?;
        self.out.flush().map_err(|source| IpcError::Sink {
            path: self.name.clone(),
            source,
        })
    }
}

/// Opens the events service on `node` (and the acks service, if named) and sends everything
/// from `rx` until the channel closes. `on_ready` runs once the ports exist. Each event is
/// stamped with its publish time, then handed to `published` once sent.
#[allow(clippy::too_many_arguments)]
pub fn run(
    node: &Node<Svc>,
    services: &Services,
    rx: &Receiver<Outbound>,
    mut sink: Option<JsonSink>,
    counters: &PublishCounters,
    linger: std::time::Duration,
    mut published: Option<Box<dyn Published>>,
    on_ready: impl FnOnce(),
) -> Result<(), IpcError> {
    let (publisher, factory) = ports::Sender::events(node, &services.events)?;
    let acks = match &services.acks {
        None => None,
        Some(name) => Some(ports::Sender::acks(node, name)?),
    };
    on_ready();
    for out in rx.iter() {
        let mut event = match out {
            Outbound::Event(e) => e,
            Outbound::Ack(ack) => {
                if let Some(acks) = &acks {
                    match acks.send(ack) {
                        Ok(()) => counters.acks.fetch_add(1, Ordering::Relaxed),
                        Err(e) => {
                            tracing::error!("{e}");
                            counters.errors.fetch_add(1, Ordering::Relaxed)
                        }
                    };
                }
                continue;
            }
        };
        event.set_publish_ns(monotonic_ns());
        // Marked published before any subscriber is woken: a subscriber that saw the event
        // (and a daemon killed then) leaves it marked, so a restart does not publish it again.
        let sent = publisher.send_then(event, || {
            if let Some(p) = published.as_mut() {
                p.published(&event);
            }
        });
        match sent {
            Ok(()) => counters.published.fetch_add(1, Ordering::Relaxed),
            Err(e) => {
                tracing::error!("{e}");
                counters.errors.fetch_add(1, Ordering::Relaxed)
            }
        };
        if let Some(sink) = sink.as_mut() {
            match sink.write(&event) {
                Ok(()) => counters.written.fetch_add(1, Ordering::Relaxed),
                Err(e) => {
                    tracing::error!("{e}");
                    counters.errors.fetch_add(1, Ordering::Relaxed)
                }
            };
        }
    }
    if let Some(p) = published.as_mut() {
        p.close();
    }
    if factory.dynamic_config().number_of_subscribers() > 0 && !linger.is_zero() {
        std::thread::sleep(linger);
    }
    Ok(())
}

/// Spawns [`run`] on its own thread with its own node; returns once the ports exist (or the
/// error that prevented them).
pub fn spawn(
    node_name: String,
    services: Services,
    rx: Receiver<Outbound>,
    sink: Option<JsonSink>,
    counters: Arc<PublishCounters>,
    linger: std::time::Duration,
    published: Option<Box<dyn Published>>,
) -> Result<std::thread::JoinHandle<Result<(), IpcError>>, IpcError> {
    let (ready_tx, ready_rx) = crossbeam_channel::bounded::<()>(1);
    let handle = std::thread::Builder::new()
        .name("publish".into())
        .spawn(move || {
            let node = ports::node(&node_name)?;
            run(
                &node,
                &services,
                &rx,
                sink,
                &counters,
                linger,
                published,
                || {
                    let _ = ready_tx.send(());
                },
            )
        })
        .map_err(|e| IpcError::iceoryx("spawn the publisher thread", e))?;
    if ready_rx.recv().is_err() {
        // The thread ended before it was ready: report its error.
        return match handle.join() {
            Ok(Err(e)) => Err(e),
            _ => Err(IpcError::iceoryx(
                "start the publisher thread",
                "ended early",
            )),
        };
    }
    Ok(handle)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::ports::EventSubscriber;
    use crate::online::EventRecord;
    use crate::online::Occurrence;
    use std::sync::Mutex;
    use std::time::Duration;

    #[derive(Clone, Default)]
    struct Shared(Arc<Mutex<Vec<u8>>>);
    impl Write for Shared {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn events_only(events: String) -> Services {
        Services { events, acks: None }
    }

    fn event(i: u64) -> UnitMotionEvent {
        let occ = Occurrence {
            stream_id: 1,
            word: crate::chunk::Occurrence {
                keyword: (i % 3) as u32,
                letters: vec![4, 2, i as u32],
                start_letter: 0,
                start_frame: 10 * i,
                end_frame: 10 * i + 7,
            },
            start_ns: i,
            end_ns: i + 1,
            decided_frame: 10 * i + 20,
            kind: crate::chunk::EventKind::Occurrence,
            count: 1,
            period_ns: 0,
            period_spread_ns: 0,
        };
        UnitMotionEvent::new(&occ, i, 0).unwrap()
    }

    #[test]
    fn queued_events_reach_a_real_subscriber_and_the_sink_in_order() {
        let service = format!("articulate-test/publish/{}", std::process::id());
        let node = ports::node("publish-test").unwrap();
        let sub = EventSubscriber::new(&node, &service).unwrap();
        let (tx, rx) = crossbeam_channel::unbounded();
        for i in 0..50 {
            tx.send(Outbound::Event(event(i))).unwrap();
        }
        let buf = Shared::default();
        let counters = Arc::new(PublishCounters::default());
        let sink = JsonSink::new("memory", Box::new(buf.clone()));
        let h = spawn(
            "publish-thread".into(),
            events_only(service),
            rx,
            Some(sink),
            counters.clone(),
            Duration::ZERO,
            None,
        )
        .unwrap();
        let mut got = Vec::new();
        // Bounded tries: a guard against a hang, each try ends on the first notification.
        for _ in 0..100 {
            if got.len() >= 50 {
                break;
            }
            sub.wait_and_drain(Duration::from_secs(5), |e| got.push(*e))
                .unwrap();
        }
        drop(tx);
        h.join().unwrap().unwrap();
        let seqs: Vec<u64> = got.iter().map(|e| e.event_sequence()).collect();
        assert_eq!(seqs, (0..50).collect::<Vec<_>>());
        assert!(got.iter().all(|e| e.publish_ns() > 0));
        assert_eq!(counters.published.load(Ordering::Relaxed), 50);
        let text = String::from_utf8(buf.0.lock().unwrap().clone()).unwrap();
        let recs: Vec<EventRecord> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(recs.len(), 50);
        assert_eq!(recs[7], EventRecord::from(&got[7]));
    }

    #[test]
    fn events_flushed_at_shutdown_reach_a_subscriber_that_connects_during_the_linger() {
        let service = format!("articulate-test/linger/{}", std::process::id());
        let node = ports::node("linger-test").unwrap();
        let sub = EventSubscriber::new(&node, &service).unwrap();
        let (tx, rx) = crossbeam_channel::unbounded();
        let counters = Arc::new(PublishCounters::default());
        let h = spawn(
            "linger-thread".into(),
            events_only(service),
            rx,
            None,
            counters.clone(),
            Duration::from_secs(3),
            None,
        )
        .unwrap();
        for i in 0..20 {
            tx.send(Outbound::Event(event(i))).unwrap();
        }
        drop(tx); // shutdown: the thread publishes the queue, then lingers
        let mut got = Vec::new();
        for _ in 0..100 {
            if got.len() >= 20 {
                break;
            }
            sub.wait_and_drain(Duration::from_secs(5), |e| got.push(e.event_sequence()))
                .unwrap();
        }
        h.join().unwrap().unwrap();
        assert_eq!(got, (0..20).collect::<Vec<_>>());
    }

    #[test]
    fn a_subscriber_that_never_reads_does_not_block_the_publisher() {
        let service = format!("articulate-test/slow/{}", std::process::id());
        let node = ports::node("slow-test").unwrap();
        let slow = EventSubscriber::new(&node, &service).unwrap();
        let (tx, rx) = crossbeam_channel::unbounded();
        let n = 3 * ports::EVENTS_BUFFER as u64;
        for i in 0..n {
            tx.send(Outbound::Event(event(i))).unwrap();
        }
        drop(tx);
        let counters = Arc::new(PublishCounters::default());
        let h = spawn(
            "slow-thread".into(),
            events_only(service),
            rx,
            None,
            counters.clone(),
            Duration::ZERO,
            None,
        )
        .unwrap();
        // Connect once so the subscriber holds its buffer, then never read while it fills.
        let _ = slow.drain(|_| {});
        h.join().unwrap().unwrap();
        assert_eq!(counters.published.load(Ordering::Relaxed), n);
        assert_eq!(counters.errors.load(Ordering::Relaxed), 0);
    }
}
