//! Opening the two services with the QoS every peer uses, so `open_or_create` agrees.
//!
//! Each publish-subscribe service has an event service of the same name: publishers
//! `notify()` after sending and subscribers sleep on a listener or WaitSet (no busy polling).
//!
//! - Frames: safe overflow off, so a capture publisher is held back (never silently overrun)
//!   when the daemon's ingest buffer is full; the ingest thread always drains into its rings.
//! - Events: safe overflow on, so a slow controller loses its oldest events, never blocks the
//!   daemon.
//! - Acks (`<frames_service>/acks`, [`acks_service_name`]): safe overflow on, so the daemon
//!   never blocks on a capture; a capture that falls behind loses old acks, and every ack
//!   repeats the whole state it reports, so a later one replaces a lost one.

use iceoryx2::port::listener::ListenerWaitError;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use super::{Frame, FrameAck, IpcError, UnitMotionEvent};

/// Samples a frames subscriber buffers before the publisher waits.
pub const FRAMES_BUFFER: usize = 1024;
/// Samples an events subscriber buffers before its oldest are overwritten.
pub const EVENTS_BUFFER: usize = 1024;
/// Capture publishers (and their notifiers) per frames service.
pub const MAX_FRAME_PUBLISHERS: usize = 16;
/// Controllers (subscribers) per events service.
pub const MAX_EVENT_SUBSCRIBERS: usize = 16;
/// Samples an acks subscriber buffers before its oldest are overwritten.
pub const ACKS_BUFFER: usize = 1024;
/// How long a frames publisher with [`FramePublisher::new_bounded`] retries a frame a
/// daemon's full buffer holds back before discarding it for that daemon.
pub const FRAME_BACKPRESSURE_LIMIT: core::time::Duration = core::time::Duration::from_secs(1);

/// The iceoryx2 service flavour used throughout (inter-process, ports stay on their thread).
pub type Svc = ipc::Service;

/// A node with iceoryx2's own logging reduced to errors (it warns about a missing config file).
///
/// iceoryx2 installs its SIGINT/SIGTERM handler lazily, on the first wait; the node waits once
/// here so a signal arriving before the process's first real wait is handled, not fatal.
pub fn node(name: &str) -> Result<Node<Svc>, IpcError> {
    set_log_level_from_env_or(LogLevel::Error);
    let node_name =
        NodeName::new(name).map_err(|e| IpcError::iceoryx(format!("name node {name}"), e))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .create::<Svc>()
        .map_err(|e| IpcError::iceoryx("create node", e))?;
    // An Err means a termination request is already pending: the caller's next wait sees it.
    let _ = node.wait(core::time::Duration::ZERO);
    Ok(node)
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| IpcError::iceoryx(format!("name service {name:?}"), e))
}

/// The QoS of a publish-subscribe service of the contract: a peer that creates the service
/// must use exactly these values (a peer that opens it with higher demands fails), whatever its
/// language (`articulate layout` prints them for clients outside Rust).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct PubSubQos {
    /// Safe overflow: a full subscriber buffer loses its oldest sample instead of holding the
    /// publisher back.
    pub safe_overflow: bool,
    /// Samples a subscriber buffers.
    pub subscriber_max_buffer_size: usize,
    /// Samples a late subscriber is given from before it connected.
    pub history_size: usize,
    /// Publishers the service admits.
    pub max_publishers: usize,
    /// Subscribers the service admits.
    pub max_subscribers: usize,
}

/// The QoS of the wake-up event service paired with every publish-subscribe service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct WakeQos {
    /// Notifiers (publishers that wake) the service admits.
    pub max_notifiers: usize,
    /// Listeners (subscribers that sleep) the service admits.
    pub max_listeners: usize,
}

/// The frames service: the capture is held back (never silently overrun) when the daemon's
/// buffer is full.
pub const FRAMES_QOS: PubSubQos = PubSubQos {
    safe_overflow: false,
    subscriber_max_buffer_size: FRAMES_BUFFER,
    history_size: 0,
    max_publishers: MAX_FRAME_PUBLISHERS,
    max_subscribers: 4,
};

/// The events service: a slow controller loses its oldest events, never blocks the daemon.
pub const EVENTS_QOS: PubSubQos = PubSubQos {
    safe_overflow: true,
    subscriber_max_buffer_size: EVENTS_BUFFER,
    history_size: 0,
    max_publishers: 2,
    max_subscribers: MAX_EVENT_SUBSCRIBERS,
};

/// The acks service: the daemon never blocks on a capture.
pub const ACKS_QOS: PubSubQos = PubSubQos {
    safe_overflow: true,
    subscriber_max_buffer_size: ACKS_BUFFER,
    history_size: 0,
    // A daemon, and a dead one's port until it is cleaned up.
    max_publishers: 4,
    max_subscribers: MAX_FRAME_PUBLISHERS,
};

/// Every wake-up event service.
pub const WAKE_QOS: WakeQos = WakeQos {
    max_notifiers: MAX_FRAME_PUBLISHERS + 2,
    max_listeners: MAX_EVENT_SUBSCRIBERS + 2,
};

/// Opens or creates publish-subscribe service `name` of payload `T` with `qos`.
fn pubsub_service<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    name: &str,
    qos: &PubSubQos,
) -> Result<publish_subscribe::PortFactory<Svc, T, ()>, IpcError> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .enable_safe_overflow(qos.safe_overflow)
        .subscriber_max_buffer_size(qos.subscriber_max_buffer_size)
        .history_size(qos.history_size)
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx(format!("open service {name}"), e))
}

/// The frames publish-subscribe service ([`FRAMES_QOS`]).
pub fn frames_service(
    node: &Node<Svc>,
    name: &str,
) -> Result<publish_subscribe::PortFactory<Svc, Frame, ()>, IpcError> {
    pubsub_service(node, name, &FRAMES_QOS)
}

/// The events publish-subscribe service ([`EVENTS_QOS`]).
pub fn events_service(
    node: &Node<Svc>,
    name: &str,
) -> Result<publish_subscribe::PortFactory<Svc, UnitMotionEvent, ()>, IpcError> {
    pubsub_service(node, name, &EVENTS_QOS)
}

/// The name of the acks service of frames service `frames_service`: `<frames_service>/acks`.
pub fn acks_service_name(frames_service: &str) -> String {
    format!("{frames_service}/acks")
}

/// The acks publish-subscribe service `name` (see [`acks_service_name`]; [`ACKS_QOS`]).
pub fn acks_service(
    node: &Node<Svc>,
    name: &str,
) -> Result<publish_subscribe::PortFactory<Svc, FrameAck, ()>, IpcError> {
    pubsub_service(node, name, &ACKS_QOS)
}

/// The wake-up event service paired with publish-subscribe service `name` ([`WAKE_QOS`]).
pub fn wake_service(node: &Node<Svc>, name: &str) -> Result<event::PortFactory<Svc>, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(WAKE_QOS.max_notifiers)
        .max_listeners(WAKE_QOS.max_listeners)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx(format!("open event service {name}"), e))
}

/// A frames publisher with its notifier: what a capture process needs.
pub struct FramePublisher {
    service: publish_subscribe::PortFactory<Svc, Frame, ()>,
    wake: event::PortFactory<Svc>,
    publisher: Publisher<Svc, Frame, ()>,
    notifier: iceoryx2::port::notifier::Notifier<Svc>,
}

impl FramePublisher {
    /// Opens (or creates) the frames service `service` on `node`. A send waits for as long as
    /// a daemon's full buffer holds the frame back (the raw port: see
    /// [`FramePublisher::new_bounded`]).
    pub fn new(node: &Node<Svc>, service: &str) -> Result<Self, IpcError> {
        Self::open(node, service, false)
    }

    /// [`FramePublisher::new`], but a frame a daemon's full buffer holds back for
    /// [`FRAME_BACKPRESSURE_LIMIT`] is discarded for that daemon instead (a daemon that died
    /// with a full buffer then no longer blocks the capture).
    pub fn new_bounded(node: &Node<Svc>, service: &str) -> Result<Self, IpcError> {
        Self::open(node, service, true)
    }

    fn open(node: &Node<Svc>, service: &str, bounded: bool) -> Result<Self, IpcError> {
        let factory = frames_service(node, service)?;
        let builder = factory
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered);
        let builder = if bounded {
            builder.set_backpressure_handler(|info: &iceoryx2::port::BackpressureInfo| {
                if info.elapsed_time >= FRAME_BACKPRESSURE_LIMIT {
                    iceoryx2::port::BackpressureAction::DiscardData
                } else {
                    iceoryx2::port::BackpressureAction::Retry
                }
            })
        } else {
            builder
        };
        let publisher = builder
            .create()
            .map_err(|e| IpcError::iceoryx("create frames publisher", e))?;
        let wake = wake_service(node, service)?;
        let notifier = wake
            .notifier_builder()
            .create()
            .map_err(|e| IpcError::iceoryx("create frames notifier", e))?;
        Ok(Self {
            service: factory,
            wake,
            publisher,
            notifier,
        })
    }

    /// The publisher's port id, as iceoryx2 names it in its logs and in the names of the port's
    /// shared memory (`iox2_…_<id>.data` for its data segment).
    pub fn port_id(&self) -> u128 {
        self.publisher.id().value()
    }

    /// Daemons ready to take frames: subscribers that also listen for wake-ups (a daemon
    /// creates its listener after its subscriber, so this counts daemons fully up).
    pub fn n_subscribers(&self) -> usize {
        let subscribers = self.service.dynamic_config().number_of_subscribers();
        subscribers.min(self.wake.dynamic_config().number_of_listeners())
    }

    /// Sends one frame and wakes the subscribers; returns how many subscribers got it.
    ///
    /// 0 means nobody took it: no daemon, or a daemon that has not connected to this publisher
    /// yet (iceoryx2 drops a sample for a subscriber that has not connected once its buffer is
    /// full). [`FramePublisher::send_delivered`] retries until a daemon takes the frame.
    pub fn send(&self, frame: &Frame) -> Result<usize, IpcError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| IpcError::iceoryx("loan a frame sample", e))?;
        let n = sample
            .write_payload(*frame)
            .send()
            .map_err(|e| IpcError::iceoryx("send a frame", e))?;
        self.notifier
            .notify()
            .map_err(|e| IpcError::iceoryx("notify frames listeners", e))?;
        Ok(n)
    }

    /// Sends `frame` until at least one subscriber takes it, waiting on `node` (so SIGINT and
    /// SIGTERM still end the process's loops) between tries. Returns `Ok(false)` on a
    /// termination request, an error if nobody takes it within `timeout`.
    pub fn send_delivered(
        &self,
        node: &Node<Svc>,
        frame: &Frame,
        timeout: core::time::Duration,
    ) -> Result<bool, IpcError> {
        let start = std::time::Instant::now();
        loop {
            if self.send(frame)? > 0 {
                return Ok(true);
            }
            if start.elapsed() > timeout {
                return Err(IpcError::NotDelivered {
                    sequence: frame.sequence(),
                    seconds: timeout.as_secs_f64(),
                });
            }
            if node.wait(core::time::Duration::from_micros(500)).is_err() {
                return Ok(false);
            }
        }
    }
}

/// A payload a subscriber checks before handing it on: a foreign peer may write anything.
pub trait Checked: std::fmt::Debug + ZeroCopySend + 'static {
    /// What the peer wrote is well-formed (the payload's own `check`).
    fn checked(&self) -> Result<(), IpcError>;
}

impl Checked for Frame {
    fn checked(&self) -> Result<(), IpcError> {
        self.check()
    }
}

impl Checked for FrameAck {
    fn checked(&self) -> Result<(), IpcError> {
        self.check()
    }
}

impl Checked for UnitMotionEvent {
    fn checked(&self) -> Result<(), IpcError> {
        self.check()
    }
}

/// A subscriber with its listener on one service of the contract, connected once made (so
/// nothing published from then on is lost).
pub struct Subscription<T: Checked> {
    subscriber: Subscriber<Svc, T, ()>,
    listener: iceoryx2::port::listener::Listener<Svc>,
    what: &'static str,
}

impl<T: Checked> Subscription<T> {
    /// Subscribes to `factory`, service `name`, buffering `buffer` samples; `what` names the
    /// payload in errors ("events").
    fn open(
        node: &Node<Svc>,
        factory: publish_subscribe::PortFactory<Svc, T, ()>,
        name: &str,
        buffer: usize,
        what: &'static str,
    ) -> Result<Self, IpcError> {
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| IpcError::iceoryx(format!("create {what} subscriber"), e))?;
        let listener = wake_service(node, name)?
            .listener_builder()
            .create()
            .map_err(|e| IpcError::iceoryx(format!("create {what} listener"), e))?;
        // Connect now, so nothing published from here on is lost.
        let _ = subscriber
            .receive()
            .map_err(|e| IpcError::iceoryx(format!("receive {what}"), e))?;
        Ok(Self {
            subscriber,
            listener,
            what,
        })
    }

    /// The listener, to attach to a WaitSet.
    pub fn listener(&self) -> &iceoryx2::port::listener::Listener<Svc> {
        &self.listener
    }

    /// Sleeps until notified or `timeout` passes (a signal ends the sleep early).
    pub fn wait(&self, timeout: core::time::Duration) -> Result<(), IpcError> {
        // A timeout below the socket's 1 us resolution becomes a zero receive timeout, which
        // POSIX reads as "block forever": a caller computing `deadline - now` hung there when
        // the deadline had just passed. Such a wait returns at once.
        if timeout < core::time::Duration::from_micros(1) {
            return Ok(());
        }
        match self.listener.timed_wait(|_| {}, timeout) {
            // A signal interrupted the wait (SIGCHLD, SIGWINCH, or a termination request the
            // caller sees on its next node.wait).
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(IpcError::iceoryx(format!("wait for {}", self.what), e)),
        }
    }

    /// Sleeps until notified or `timeout` passes, then hands every received sample to `f`
    /// ([`Subscription::drain`]).
    pub fn wait_and_drain(
        &self,
        timeout: core::time::Duration,
        f: impl FnMut(&T),
    ) -> Result<(usize, usize), IpcError> {
        self.wait(timeout)?;
        self.drain(f)
    }

    /// Consumes pending notifications and hands every well-formed sample to `f`; returns
    /// (samples handed over, samples skipped as malformed).
    pub fn drain(&self, mut f: impl FnMut(&T)) -> Result<(usize, usize), IpcError> {
        self.listener
            .try_wait(|_| {})
            .map_err(|e| IpcError::iceoryx(format!("consume {} notifications", self.what), e))?;
        let (mut good, mut bad) = (0, 0);
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| IpcError::iceoryx(format!("receive {}", self.what), e))?
        {
            if sample.payload().checked().is_ok() {
                f(sample.payload());
                good += 1;
            } else {
                bad += 1;
            }
        }
        Ok((good, bad))
    }
}

/// An acks subscriber with its listener: what a reliable capture reads
/// ([`super::capture::ReliablePublisher`]).
pub type AckSubscriber = Subscription<FrameAck>;

impl Subscription<FrameAck> {
    /// Opens (or creates) the acks service of frames service `frames_service` on `node`.
    pub fn new(node: &Node<Svc>, frames_service: &str) -> Result<Self, IpcError> {
        let name = acks_service_name(frames_service);
        Self::open(node, acks_service(node, &name)?, &name, ACKS_BUFFER, "acks")
    }
}

/// An events subscriber with its listener: what a controller needs.
pub type EventSubscriber = Subscription<UnitMotionEvent>;

impl Subscription<UnitMotionEvent> {
    /// Opens (or creates) the events service `service` on `node`.
    pub fn new(node: &Node<Svc>, service: &str) -> Result<Self, IpcError> {
        Self::open(
            node,
            events_service(node, service)?,
            service,
            EVENTS_BUFFER,
            "events",
        )
    }
}

/// A frames subscriber with its listener: what a process standing in for the daemon on a
/// capture host reads (`articulate bridge --role rig`). It counts as a daemon for
/// [`FramePublisher::n_subscribers`].
pub type FrameSubscriber = Subscription<Frame>;

impl Subscription<Frame> {
    /// Opens (or creates) the frames service `service` on `node`.
    pub fn new(node: &Node<Svc>, service: &str) -> Result<Self, IpcError> {
        Self::open(
            node,
            frames_service(node, service)?,
            service,
            FRAMES_BUFFER,
            "frames",
        )
    }
}

/// A publisher that never blocks (a full subscriber loses its oldest sample) with its
/// notifier: how the daemon sends events and acks.
pub struct Sender<T: Checked> {
    publisher: Publisher<Svc, T, ()>,
    notifier: iceoryx2::port::notifier::Notifier<Svc>,
    what: &'static str,
}

impl<T: Checked> Sender<T> {
    fn open(
        node: &Node<Svc>,
        factory: &publish_subscribe::PortFactory<Svc, T, ()>,
        name: &str,
        what: &'static str,
    ) -> Result<Self, IpcError> {
        let publisher = factory
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| IpcError::iceoryx(format!("create {what} publisher"), e))?;
        let notifier = wake_service(node, name)?
            .notifier_builder()
            .create()
            .map_err(|e| IpcError::iceoryx(format!("create {what} notifier"), e))?;
        Ok(Self {
            publisher,
            notifier,
            what,
        })
    }

    /// Loans, writes and sends one sample, runs `sent` once it is sent and before any
    /// subscriber is woken, then notifies the listeners.
    pub fn send_then(&self, payload: T, sent: impl FnOnce()) -> Result<(), IpcError> {
        let what = self.what;
        self.publisher
            .loan_uninit()
            .map_err(|e| IpcError::iceoryx(format!("loan a {what} sample"), e))?
            .write_payload(payload)
            .send()
            .map_err(|e| IpcError::iceoryx(format!("send {what}"), e))?;
        sent();
        self.notifier
            .notify()
            .map_err(|e| IpcError::iceoryx(format!("notify {what} listeners"), e))?;
        Ok(())
    }

    /// [`Sender::send_then`] with nothing in between.
    pub fn send(&self, payload: T) -> Result<(), IpcError> {
        self.send_then(payload, || {})
    }
}

impl Sender<UnitMotionEvent> {
    /// The events publisher of service `service`, and the service itself (for its
    /// subscriber count).
    pub fn events(
        node: &Node<Svc>,
        service: &str,
    ) -> Result<
        (
            Self,
            publish_subscribe::PortFactory<Svc, UnitMotionEvent, ()>,
        ),
        IpcError,
    > {
        let factory = events_service(node, service)?;
        Ok((Self::open(node, &factory, service, "events")?, factory))
    }
}

impl Sender<FrameAck> {
    /// The acks publisher of acks service `name` ([`acks_service_name`]).
    pub fn acks(node: &Node<Svc>, name: &str) -> Result<Self, IpcError> {
        Self::open(node, &acks_service(node, name)?, name, "acks")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A wait whose deadline has just passed (zero or sub-microsecond timeout) returns at once
    /// instead of blocking forever (the socket reads a zero timeout as "no timeout"); the
    /// `articulate bench` smoke test hung on this. The watchdog only guards the failure.
    #[test]
    fn waits_with_an_expired_deadline_return() {
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let service = format!("articulate-test/expired-wait/{}", std::process::id());
            let node = node("expired-wait-test").unwrap();
            let sub = EventSubscriber::new(&node, &service).unwrap();
            let a = sub
                .wait_and_drain(core::time::Duration::ZERO, |_| {})
                .unwrap();
            let b = sub
                .wait_and_drain(core::time::Duration::from_nanos(500), |_| {})
                .unwrap();
            tx.send((a, b)).unwrap();
        });
        let got = rx
            .recv_timeout(std::time::Duration::from_secs(30))
            .expect("wait_and_drain blocked on an expired deadline");
        assert_eq!(got, ((0, 0), (0, 0)));
    }
}
