//! The streaming daemon (DESIGN.md sec. 2): threads, per-stream workers, counters, shutdown.
//!
//! ```text
//! main thread: ingest (WaitSet on the frames listener + a stats interval)
//!     --per-stream ring + job channel--> worker pool (daemon.workers threads)
//!     --crossbeam channel--> publisher thread --> iceoryx2 events (+ JSON Lines sink)
//! ```
//! A worker owns a stream while it drains that stream's ring (a stream is never processed by
//! two workers at once; see [`Stream::reschedule_after_drain`]), so with more streams than
//! workers the streams share the pool. What a worker does with a frame is a [`Stage`]: the
//! streaming model (reduce -> window -> sweeps -> settle -> chunk -> keywords) made by a
//! [`StageFactory`] for each new stream.
//!
//! Shutdown (SIGINT/SIGTERM, reported by the WaitSet): ingest drains what arrived, the job
//! channel closes, workers finish every queued frame, each stream's stage is finished (it may
//! emit the occurrences it can still settle), the event channel closes, the publisher sends
//! everything queued and lingers briefly for subscribers to connect, final counters are logged
//! (and written to `daemon.stats_file`), and the iceoryx2 node is dropped, releasing its
//! resources.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender};
use serde::Serialize;

use crate::config::Config;
use crate::ipc::ingest::{self, Ingest, Registry, RejectReason, RingFrame, Stream, StreamCounters};
use crate::ipc::publish::{self, JsonSink, PublishCounters};
use crate::ipc::{IpcError, Occurrence, UnitMotionEvent, monotonic_ns, ports};
use crate::latency::{Percentiles, SharedLatency};

/// Frames a worker takes from a ring per lock.
const BATCH_FRAMES: usize = 256;

/// What a model worker does with one stream's validated frames.
pub trait Stage: Send {
    /// Consumes one frame (in sequence order); pushes the keyword occurrences whose last letter
    /// settled with it.
    fn push(&mut self, frame: &RingFrame, out: &mut Vec<Occurrence>) -> crate::Result<()>;
    /// End of the stream (daemon shutdown): pushes the occurrences that can still be settled.
    fn finish(&mut self, out: &mut Vec<Occurrence>) -> crate::Result<()>;
    /// Running totals for the counters.
    fn stats(&self) -> StageStats;
}

/// Running totals a [`Stage`] reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StageStats {
    /// Blocked Gibbs sweeps run.
    pub sweeps: u64,
    /// Total time in sweeps, ns.
    pub sweep_ns: u64,
    /// Letters settled into the stream's document.
    pub letters_settled: u64,
}

/// Makes the stage of a new stream from its id and its frames' value count.
pub type StageFactory = Arc<dyn Fn(u32, usize) -> crate::Result<Box<dyn Stage>> + Send + Sync>;

/// One stream's worker-side state.
struct StreamWork {
    stage: Option<Box<dyn Stage>>,
    next_event: u64,
    batch: Vec<RingFrame>,
    occurrences: Vec<Occurrence>,
    errors_logged: u64,
}

type Works = Arc<Mutex<BTreeMap<u32, Arc<Mutex<StreamWork>>>>>;

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn work_of(works: &Works, id: u32) -> Arc<Mutex<StreamWork>> {
    lock(works)
        .entry(id)
        .or_insert_with(|| {
            Arc::new(Mutex::new(StreamWork {
                stage: None,
                next_event: 0,
                batch: Vec::with_capacity(BATCH_FRAMES),
                occurrences: Vec::new(),
                errors_logged: 0,
            }))
        })
        .clone()
}

impl StreamWork {
    fn model_error(&mut self, stream: &Stream, e: &crate::Error) {
        stream.counters.model_errors.fetch_add(1, Ordering::Relaxed);
        // The first error and then every 1000th, so a broken stream cannot flood the log.
        if self.errors_logged.is_multiple_of(1000) {
            tracing::error!(stream = stream.id, "model: {e}");
        }
        self.errors_logged += 1;
    }

    fn emit(&mut self, stream: &Stream, events: &Sender<UnitMotionEvent>) {
        for occ in self.occurrences.drain(..) {
            match UnitMotionEvent::new(&occ, self.next_event, 0) {
                Ok(ev) => {
                    self.next_event += 1;
                    stream.counters.events.fetch_add(1, Ordering::Relaxed);
                    let _ = events.send(ev);
                }
                Err(e) => {
                    stream.counters.model_errors.fetch_add(1, Ordering::Relaxed);
                    tracing::error!(stream = stream.id, "event not published: {e}");
                }
            }
        }
    }

    fn record_stats(&self, c: &StreamCounters) {
        if let Some(stage) = &self.stage {
            let s = stage.stats();
            c.sweeps.store(s.sweeps, Ordering::Relaxed);
            c.sweep_ns.store(s.sweep_ns, Ordering::Relaxed);
            c.letters_settled
                .store(s.letters_settled, Ordering::Relaxed);
        }
    }

    /// Drains the stream's ring through the stage; with `event_latency`, records for each
    /// occurrence the time from the capture timestamp of the frame that completed it to its
    /// hand-over to the publisher.
    fn drain(
        &mut self,
        stream: &Stream,
        factory: &StageFactory,
        events: &Sender<UnitMotionEvent>,
        event_latency: Option<&SharedLatency>,
    ) {
        loop {
            self.batch.clear();
            if stream.pop_into(&mut self.batch, BATCH_FRAMES) == 0 {
                break;
            }
            let batch = std::mem::take(&mut self.batch);
            for frame in &batch {
                if self.stage.is_none() {
                    match factory(stream.id, frame.values().len()) {
                        Ok(s) => self.stage = Some(s),
                        Err(e) => {
                            self.model_error(stream, &e);
                            continue;
                        }
                    }
                }
                let stage = self.stage.as_mut().expect("created above");
                let r = stage.push(frame, &mut self.occurrences);
                stream.counters.processed.fetch_add(1, Ordering::Relaxed);
                if let Err(e) = r {
                    self.model_error(stream, &e);
                }
                if let Some(l) = event_latency {
                    let lag = monotonic_ns().saturating_sub(frame.capture_ns);
                    for _ in &self.occurrences {
                        l.record_ns(lag);
                    }
                }
                self.emit(stream, events);
            }
            self.batch = batch;
            self.record_stats(&stream.counters);
        }
    }
}

fn worker_loop(
    jobs: Receiver<Arc<Stream>>,
    works: Works,
    factory: StageFactory,
    events: Sender<UnitMotionEvent>,
    event_latency: Option<Arc<SharedLatency>>,
) {
    for stream in jobs.iter() {
        let work = work_of(&works, stream.id);
        let mut work = lock(&work);
        loop {
            work.drain(&stream, &factory, &events, event_latency.as_deref());
            if !stream.reschedule_after_drain() {
                break;
            }
        }
    }
}

/// Counters of one stream as logged and written to the stats file.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct StreamStats {
    /// Stream id.
    pub stream: u32,
    /// Frames received.
    pub received: u64,
    /// Frames accepted into the ring.
    pub accepted: u64,
    /// Rejections by reason.
    pub rejected: BTreeMap<String, u64>,
    /// Frames dropped from a full ring.
    pub dropped: u64,
    /// Frames the model processed.
    pub processed: u64,
    /// Blocked Gibbs sweeps.
    pub sweeps: u64,
    /// Mean time per sweep, ms.
    pub mean_sweep_ms: f64,
    /// Letters settled.
    pub letters_settled: u64,
    /// Events handed to the publisher.
    pub events: u64,
    /// Model errors.
    pub model_errors: u64,
}

/// All counters at one instant.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Stats {
    /// Seconds since the daemon started.
    pub uptime_s: f64,
    /// Per stream, by id.
    pub streams: Vec<StreamStats>,
    /// Rejections of frames of no served stream, by reason.
    pub orphan_rejected: BTreeMap<String, u64>,
    /// Events sent over iceoryx2.
    pub events_published: u64,
    /// Events written to the JSON Lines sink.
    pub events_written: u64,
    /// Failed event sends or sink writes.
    pub publish_errors: u64,
    /// True in the final record written at shutdown.
    pub final_record: bool,
    /// With `daemon.latency_stats`: frame capture -> accepted into its ring, µs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ingest_latency_us: Option<Percentiles>,
    /// With `daemon.latency_stats`: capture of the frame that completed an occurrence -> the
    /// event handed to the publisher, µs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub event_latency_us: Option<Percentiles>,
}

fn rejected_map(c: &StreamCounters) -> BTreeMap<String, u64> {
    RejectReason::ALL
        .iter()
        .map(|r| (r.name().to_string(), c.rejected(*r)))
        .collect()
}

fn snapshot(
    started: Instant,
    registry: &Registry,
    orphan: &StreamCounters,
    publish: &PublishCounters,
    latency: Option<&LatencyHooks>,
    final_record: bool,
) -> Stats {
    let streams = lock(registry)
        .values()
        .map(|s| {
            let c = &s.counters;
            let sweeps = c.sweeps.load(Ordering::Relaxed);
            let sweep_ns = c.sweep_ns.load(Ordering::Relaxed);
            StreamStats {
                stream: s.id,
                received: c.received.load(Ordering::Relaxed),
                accepted: c.accepted.load(Ordering::Relaxed),
                rejected: rejected_map(c),
                dropped: c.dropped.load(Ordering::Relaxed),
                processed: c.processed.load(Ordering::Relaxed),
                sweeps,
                mean_sweep_ms: if sweeps == 0 {
                    0.0
                } else {
                    sweep_ns as f64 / sweeps as f64 / 1e6
                },
                letters_settled: c.letters_settled.load(Ordering::Relaxed),
                events: c.events.load(Ordering::Relaxed),
                model_errors: c.model_errors.load(Ordering::Relaxed),
            }
        })
        .collect();
    Stats {
        uptime_s: started.elapsed().as_secs_f64(),
        streams,
        orphan_rejected: rejected_map(orphan),
        events_published: publish.published.load(Ordering::Relaxed),
        events_written: publish.written.load(Ordering::Relaxed),
        publish_errors: publish.errors.load(Ordering::Relaxed),
        final_record,
        ingest_latency_us: latency.and_then(|l| l.ingest.percentiles_us()),
        event_latency_us: latency.and_then(|l| l.event.percentiles_us()),
    }
}

/// The latency recorders of `daemon.latency_stats`.
struct LatencyHooks {
    ingest: Arc<SharedLatency>,
    event: Arc<SharedLatency>,
}

fn log_stats(stats: &Stats) {
    for s in &stats.streams {
        let rejected: u64 = s.rejected.values().sum();
        tracing::info!(
            stream = s.stream,
            received = s.received,
            accepted = s.accepted,
            rejected,
            rejected_non_finite = s.rejected["non_finite"],
            rejected_width = s.rejected["width"],
            rejected_backwards = s.rejected["backwards"],
            rejected_malformed = s.rejected["malformed"],
            dropped = s.dropped,
            processed = s.processed,
            sweeps = s.sweeps,
            mean_sweep_ms = s.mean_sweep_ms,
            letters_settled = s.letters_settled,
            events = s.events,
            "stream counters"
        );
    }
    tracing::info!(
        events_published = stats.events_published,
        events_written = stats.events_written,
        publish_errors = stats.publish_errors,
        orphan_too_many_streams = stats.orphan_rejected["too_many_streams"],
        orphan_malformed = stats.orphan_rejected["malformed"],
        final_record = stats.final_record,
        "daemon counters"
    );
}

fn write_stats_file(path: &std::path::Path, stats: &Stats) -> Result<(), IpcError> {
    let tmp = path.with_extension("tmp");
    let text = serde_json::to_string_pretty(stats).expect("stats always serialize");
    std::fs::write(&tmp, text + "\n")
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|source| IpcError::Sink {
            path: path.display().to_string(),
            source,
        })
}

/// Runs the daemon on this thread until SIGINT/SIGTERM; `on_ready` runs once frames can be
/// received and events published. Returns the final counters.
pub fn run(
    config: &Config,
    factory: StageFactory,
    on_ready: impl FnOnce(),
) -> crate::Result<Stats> {
    let started = Instant::now();
    let d = &config.daemon;
    let pid = std::process::id();
    let node = ports::node(&format!("articulate-daemon-{pid}"))?;
    let sink = match d.events_jsonl.as_str() {
        "" => None,
        path => Some(JsonSink::open(path)?),
    };
    let (event_tx, event_rx) = crossbeam_channel::unbounded::<UnitMotionEvent>();
    let publish_counters = Arc::new(PublishCounters::default());
    let publisher = publish::spawn(
        format!("articulate-daemon-{pid}-publish"),
        config.ipc.events_service.clone(),
        event_rx,
        sink,
        publish_counters.clone(),
        Duration::from_secs_f64(d.shutdown_linger_s),
    )?;
    let latency = d.latency_stats.then(|| LatencyHooks {
        ingest: Arc::default(),
        event: Arc::default(),
    });
    let (job_tx, job_rx) = crossbeam_channel::unbounded::<Arc<Stream>>();
    let works: Works = Arc::default();
    let n_workers = if d.workers == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        d.workers
    };
    let workers: Vec<_> = (0..n_workers)
        .map(|i| {
            let (jobs, works, factory, events) = (
                job_rx.clone(),
                works.clone(),
                factory.clone(),
                event_tx.clone(),
            );
            let event_latency = latency.as_ref().map(|l| l.event.clone());
            std::thread::Builder::new()
                .name(format!("worker-{i}"))
                .spawn(move || worker_loop(jobs, works, factory, events, event_latency))
                .map_err(|e| IpcError::iceoryx("spawn a worker thread", e))
        })
        .collect::<Result<_, _>>()?;
    drop(job_rx);
    let registry = Registry::default();
    let mut ingest = Ingest::new(d.max_streams, d.ring_frames, registry.clone(), job_tx);
    if let Some(l) = &latency {
        ingest = ingest.with_latency(l.ingest.clone());
    }
    let orphan = ingest.orphan.clone();
    let stats_path = (!d.stats_file.is_empty()).then(|| PathBuf::from(&d.stats_file));
    let interval = Duration::from_secs_f64(d.stats_interval_s);
    let stop = ingest::run(
        &node,
        &config.ipc.frames_service,
        &mut ingest,
        interval,
        || {
            tracing::info!(
                frames = config.ipc.frames_service,
                events = config.ipc.events_service,
                workers = n_workers,
                "daemon ready"
            );
            on_ready();
        },
        |ingest| {
            let stats = snapshot(
                started,
                &registry,
                &orphan,
                &publish_counters,
                latency.as_ref(),
                false,
            );
            log_stats(&stats);
            if let Some(path) = &stats_path
                && let Err(e) = write_stats_file(path, &stats)
            {
                tracing::error!("{e}");
            }
            ingest.rearm_warnings();
        },
    );
    // Whatever ended ingest, shut the rest down in order so queued work is not lost.
    drop(ingest);
    for w in workers {
        if w.join().is_err() {
            tracing::error!("a worker thread panicked");
        }
    }
    let works: Vec<(u32, Arc<Mutex<StreamWork>>)> =
        lock(&works).iter().map(|(k, v)| (*k, v.clone())).collect();
    for (id, work) in works {
        let stream = lock(&registry).get(&id).cloned();
        let (Some(stream), mut guard) = (stream, lock(&work)) else {
            continue;
        };
        let work = &mut *guard;
        if let Some(stage) = work.stage.as_mut() {
            if let Err(e) = stage.finish(&mut work.occurrences) {
                work.model_error(&stream, &e);
            }
            work.emit(&stream, &event_tx);
            work.record_stats(&stream.counters);
        }
    }
    drop(event_tx);
    match publisher.join() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => tracing::error!("publisher: {e}"),
        Err(_) => tracing::error!("the publisher thread panicked"),
    }
    let stats = snapshot(
        started,
        &registry,
        &orphan,
        &publish_counters,
        latency.as_ref(),
        true,
    );
    log_stats(&stats);
    if let Some(path) = &stats_path {
        write_stats_file(path, &stats)?;
    }
    stop?;
    drop(node);
    tracing::info!("daemon stopped cleanly");
    Ok(stats)
}
