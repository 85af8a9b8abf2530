//! The streaming daemon (docs/architecture.md, docs/ipc.md): threads, per-stream workers, counters, shutdown.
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
//!
//! Checkpoints (`daemon.state_dir`): a stream's worker writes `stream-<id>.json` (what its
//! stage saves, [`Stage::checkpoint`], plus the next event number) every
//! `checkpoint_interval_s` after a drain, and for every stream at shutdown after its stage
//! finished; a new stream whose file exists continues from it (the factory gets the saved
//! state), and an unusable file is renamed `*.rejected`.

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
use crate::ipc::{IpcError, UnitMotionEvent, monotonic_ns, ports};
use crate::latency::{Percentiles, SharedLatency};
use crate::online::{Occurrence, Stage, StageFactory, StageStats};

/// Frames a worker takes from a ring per lock.
const BATCH_FRAMES: usize = 256;

/// Version of the checkpoint file layout.
const CHECKPOINT_SCHEMA: u32 = 1;

/// One stream's checkpoint file, `<state_dir>/stream-<id>.json`.
#[derive(Debug, Serialize, serde::Deserialize)]
struct Checkpoint {
    schema: u32,
    stream: u32,
    /// The next event's sequence number.
    next_event: u64,
    /// Unix time of writing, ms.
    written_unix_ms: u64,
    /// What the stage saved.
    stage: serde_json::Value,
}

/// Where and how often streams are checkpointed (`daemon.state_dir`, `checkpoint_interval_s`).
#[derive(Debug, Clone)]
struct Checkpoints {
    dir: Option<PathBuf>,
    interval: Duration,
}

impl Checkpoints {
    fn path(&self, id: u32) -> Option<PathBuf> {
        self.dir
            .as_ref()
            .map(|d| d.join(format!("stream-{id}.json")))
    }

    /// The stream's checkpoint, if there is one that parses. One that does not is renamed
    /// `*.rejected` (kept for inspection, never overwritten by the new life) with a warning.
    fn load(&self, id: u32) -> Option<Checkpoint> {
        let path = self.path(id)?;
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return None,
            Err(e) => {
                tracing::warn!(
                    stream = id,
                    "cannot read {}: {e}; starting afresh",
                    path.display()
                );
                return None;
            }
        };
        match serde_json::from_str::<Checkpoint>(&text) {
            Ok(cp) if cp.schema == CHECKPOINT_SCHEMA && cp.stream == id => Some(cp),
            Ok(cp) => {
                self.reject(id, &format!("schema {} of stream {}", cp.schema, cp.stream));
                None
            }
            Err(e) => {
                self.reject(id, &e.to_string());
                None
            }
        }
    }

    fn reject(&self, id: u32, why: &str) {
        let Some(path) = self.path(id) else { return };
        let to = path.with_extension("json.rejected");
        tracing::warn!(
            stream = id,
            "checkpoint {} unusable ({why}); starting the stream afresh, the file is kept as {}",
            path.display(),
            to.display()
        );
        if let Err(e) = std::fs::rename(&path, &to) {
            tracing::error!(stream = id, "cannot rename {}: {e}", path.display());
        }
    }

    /// Writes the stream's checkpoint atomically (a temporary file renamed over the old one).
    fn write(&self, id: u32, next_event: u64, stage: serde_json::Value) -> std::io::Result<()> {
        let Some(path) = self.path(id) else {
            return Ok(());
        };
        let cp = Checkpoint {
            schema: CHECKPOINT_SCHEMA,
            stream: id,
            next_event,
            written_unix_ms: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_millis() as u64),
            stage,
        };
        let tmp = path.with_extension("json.tmp");
        let bytes = serde_json::to_vec(&cp).map_err(std::io::Error::other)?;
        std::fs::write(&tmp, bytes)?;
        std::fs::rename(&tmp, &path)
    }
}

/// One stream's worker-side state.
struct StreamWork {
    stage: Option<Box<dyn Stage>>,
    next_event: u64,
    /// When the stream's checkpoint was last written (or the stream created).
    checkpointed: Instant,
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
                checkpointed: Instant::now(),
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
            *c.stage.lock().unwrap_or_else(|e| e.into_inner()) = stage.stats();
        }
    }

    /// Drains the stream's ring through the stage; with `event_latency`, records for each
    /// occurrence the time from the capture timestamp of the frame that completed it to its
    /// hand-over to the publisher.
    fn drain(
        &mut self,
        stream: &Stream,
        factory: &StageFactory,
        checkpoints: &Checkpoints,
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
                    match self.create_stage(stream, frame.values().len(), factory, checkpoints) {
                        Ok(s) => self.stage = Some(s),
                        Err(e) => {
                            self.model_error(stream, &e);
                            continue;
                        }
                    }
                }
                let stage = self.stage.as_mut().expect("created above");
                let r = stage.push(frame.view(), &mut self.occurrences);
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
        if checkpoints.dir.is_some() && self.checkpointed.elapsed() >= checkpoints.interval {
            self.checkpoint(stream.id, checkpoints);
        }
    }

    /// The stream's stage: continued from its checkpoint if it has a usable one (the event
    /// numbering continues too), otherwise new.
    fn create_stage(
        &mut self,
        stream: &Stream,
        n_values: usize,
        factory: &StageFactory,
        checkpoints: &Checkpoints,
    ) -> crate::Result<Box<dyn Stage>> {
        if let Some(cp) = checkpoints.load(stream.id) {
            match factory(stream.id, n_values, Some(cp.stage)) {
                Ok(stage) => {
                    self.next_event = cp.next_event;
                    tracing::info!(
                        stream = stream.id,
                        next_event = cp.next_event,
                        "stream continues from its checkpoint"
                    );
                    return Ok(stage);
                }
                Err(e) => checkpoints.reject(stream.id, &e.to_string()),
            }
        }
        factory(stream.id, n_values, None)
    }

    /// Writes the stream's checkpoint now (errors are logged: the stream keeps running).
    fn checkpoint(&mut self, id: u32, checkpoints: &Checkpoints) {
        self.checkpointed = Instant::now();
        let Some(state) = self.stage.as_ref().and_then(|s| s.checkpoint()) else {
            return;
        };
        match checkpoints.write(id, self.next_event, state) {
            Ok(()) => tracing::debug!(stream = id, "checkpoint written"),
            Err(e) => tracing::error!(stream = id, "checkpoint not written: {e}"),
        }
    }
}

fn worker_loop(
    jobs: Receiver<Arc<Stream>>,
    works: Works,
    factory: StageFactory,
    checkpoints: Checkpoints,
    events: Sender<UnitMotionEvent>,
    event_latency: Option<Arc<SharedLatency>>,
) {
    for stream in jobs.iter() {
        let work = work_of(&works, stream.id);
        let mut work = lock(&work);
        loop {
            work.drain(
                &stream,
                &factory,
                &checkpoints,
                &events,
                event_latency.as_deref(),
            );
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
    /// The model's totals (sweeps, sweep time, letters settled, states recycled and born).
    #[serde(flatten)]
    pub stage: StageStats,
    /// Mean time per sweep, ms.
    pub mean_sweep_ms: f64,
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
            let stage = *c.stage.lock().unwrap_or_else(|e| e.into_inner());
            StreamStats {
                stream: s.id,
                received: c.received.load(Ordering::Relaxed),
                accepted: c.accepted.load(Ordering::Relaxed),
                rejected: rejected_map(c),
                dropped: c.dropped.load(Ordering::Relaxed),
                processed: c.processed.load(Ordering::Relaxed),
                mean_sweep_ms: if stage.sweeps == 0 {
                    0.0
                } else {
                    stage.sweep_ns as f64 / stage.sweeps as f64 / 1e6
                },
                stage,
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
            sweeps = s.stage.sweeps,
            mean_sweep_ms = s.mean_sweep_ms,
            letters_settled = s.stage.letters_settled,
            states_recycled = s.stage.states_recycled,
            states_born = s.stage.states_born,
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
    let checkpoints = Checkpoints {
        dir: (!d.state_dir.is_empty()).then(|| PathBuf::from(&d.state_dir)),
        interval: Duration::from_secs_f64(d.checkpoint_interval_s),
    };
    if let Some(dir) = &checkpoints.dir {
        std::fs::create_dir_all(dir).map_err(|source| crate::Error::Write {
            path: dir.clone(),
            source,
        })?;
    }
    let workers: Vec<_> = (0..n_workers)
        .map(|i| {
            let (jobs, works, factory, events, checkpoints) = (
                job_rx.clone(),
                works.clone(),
                factory.clone(),
                event_tx.clone(),
                checkpoints.clone(),
            );
            let event_latency = latency.as_ref().map(|l| l.event.clone());
            std::thread::Builder::new()
                .name(format!("worker-{i}"))
                .spawn(move || {
                    worker_loop(jobs, works, factory, checkpoints, events, event_latency)
                })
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
            if checkpoints.dir.is_some() {
                work.checkpoint(id, &checkpoints);
            }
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
