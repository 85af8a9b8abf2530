//! The streaming daemon (docs/architecture.md, docs/ipc.md): threads, per-stream workers, counters, shutdown.
//!
//! ```text
//! main thread: ingest (WaitSet on the frames listener + an interval re-arming its WARNs)
//!     --per-stream ring + job channel--> worker pool (daemon.workers threads)
//!     --crossbeam channel--> publisher thread --> iceoryx2 events (+ JSON Lines sink)
//! stats thread: a counter record every daemon.stats_interval_s (logged, daemon.stats_file)
//! ```
//! A worker owns a stream while it drains that stream's ring (a stream is never processed by
//! two workers at once; see [`crate::ipc::ingest::Stream::reschedule_after_drain`]), so with more streams than
//! workers the streams share the pool. What a worker does with a frame is a [`Stage`](crate::online::Stage): the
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
//! stage saves, [`Stage::checkpoint`](crate::online::Stage::checkpoint), plus the next event number) every
//! `checkpoint_interval_s` after a drain, and for every stream at shutdown after its stage
//! finished; a new stream whose file exists continues from it (the factory gets the saved
//! state, which it checks), and an unusable file is renamed `*.rejected` with an ERROR.
//!
//! Exactly once (docs/ipc.md): the publisher thread also sends the frame acknowledgements on
//! `<frames_service>/acks` (`PROGRESS` from the workers, `RESUME` from the ingest thread); each
//! ack carries the daemon's epoch, its life id. Checkpoints are durable and leave a resume
//! sidecar `stream-<id>.resume`; with `daemon.journal`, the workers journal their events
//! (`stream-<id>.journal`) and the publisher records what it sent (`published.log`, see
//! `journal`).
//!
//! Faults stay in their stream (`worker`): a stage that panics fails its stream alone, which
//! [`Stats::streams_failed`] reports. A stream idle for `daemon.stream_idle_s` is released
//! (finished, checkpointed, removed). Only one daemon serves a service name (`lock`).

mod checkpoint;
mod journal;
mod lock;
mod stats;
mod worker;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use crate::config::Config;
use crate::ipc::ingest::{self, Ingest, Registry};
use crate::ipc::publish::{self, JsonSink, Outbound, PublishCounters, Published};
use crate::ipc::{IpcError, ports};
use crate::online::StageFactory;

use checkpoint::Checkpoints;
use journal::PublishedLog;
use lock::ServiceLocks;
use stats::{LatencyHooks, LossMarks, log_stats, snapshot, warn_of_losses, write_stats_file};
pub use stats::{Stats, StreamStats};
use worker::{DaemonCounters, DaemonStream, JournalMarks, StreamWork, WorkerContext, worker_loop};

/// Runs the daemon on this thread until SIGINT/SIGTERM; `on_ready` runs once frames can be
/// received and events published. Returns the final counters (a failed stream is counted in
/// [`Stats::streams_failed`], not an error). Fails at once, before opening anything, if
/// another daemon serves `ipc.frames_service` or `ipc.events_service`
/// ([`IpcError::ServiceTaken`]).
pub fn run(
    config: &Config,
    factory: StageFactory,
    on_ready: impl FnOnce(),
) -> crate::Result<Stats> {
    let started = Instant::now();
    let d = &config.daemon;
    // Rings are allocated as streams arrive; refuse a config whose rings, all streams served,
    // could not be held at all.
    if let Some(memory) = ingest::physical_memory()
        && ingest::ring_bytes(d.ring_frames, d.max_streams) > memory
    {
        return Err(crate::config::ConfigError::Value {
            key: "daemon.ring_frames",
            value: d.ring_frames.to_string(),
            reason: "times daemon.max_streams frame slots (about half a KiB each) exceed this machine's physical memory",
        }
        .into());
    }
    let locks = ServiceLocks::acquire(&[&config.ipc.frames_service, &config.ipc.events_service])?;
    let pid = std::process::id();
    let node = ports::node(&format!("articulate-daemon-{pid}"))?;
    let epoch = epoch(pid);
    let checkpoints = open_checkpoints(config)?;
    let (published_log, journal) = match (&d.state_dir, d.journal) {
        (Some(dir), true) => {
            let log = PublishedLog::open(dir).map_err(|source| crate::Error::Write {
                path: PublishedLog::path(dir),
                source,
            })?;
            let marks = JournalMarks {
                published: log.marks(),
                handed: Arc::default(),
            };
            (Some(Box::new(log) as Box<dyn Published>), Some(marks))
        }
        _ => (None, None),
    };
    let (event_tx, event_rx) = crossbeam_channel::unbounded::<Outbound>();
    let publish_counters = Arc::new(PublishCounters::default());
    let publisher = start_publisher(
        config,
        pid,
        event_rx,
        publish_counters.clone(),
        published_log,
    )?;
    let latency = d.latency_stats.then(|| LatencyHooks {
        ingest: Arc::default(),
        event: Arc::default(),
    });
    let (job_tx, job_rx) = crossbeam_channel::unbounded::<Arc<DaemonStream>>();
    let n_workers = worker_count(d.workers);
    let registry: Registry<StreamWork> = Registry::default();
    let ctx = WorkerContext {
        factory,
        checkpoints,
        events: event_tx.clone(),
        epoch,
        journal,
        event_latency: latency.as_ref().map(|l| l.event.clone()),
        registry: registry.clone(),
        counters: Arc::new(DaemonCounters::default()),
        failpoint: worker::failpoint_from_env()?,
    };
    let workers = spawn_workers(n_workers, d.batch_workers, &job_rx, &ctx)?;
    drop(job_rx);
    let mut ingest = Ingest::new(d.max_streams, d.ring_frames, registry.clone(), job_tx)
        .with_acks(event_tx, epoch)
        .with_state_dir(d.state_dir.clone());
    if let Some(l) = &latency {
        ingest = ingest.with_latency(l.ingest.clone());
    }
    let source = StatsSource {
        started,
        registry: registry.clone(),
        orphan: ingest.orphan.clone(),
        connection_failures: ingest.connection_failures.clone(),
        publish: publish_counters.clone(),
        daemon: ctx.counters.clone(),
        checkpoints_rejected: ctx.checkpoints.rejected.clone(),
        latency,
        path: d.stats_file.clone(),
    };
    // Periodic records are taken, logged and written on a thread of their own, so the ingest
    // thread never waits for them (it only re-arms its once-per-interval WARNs).
    let (stop_stats, stats_thread) = spawn_stats(source, d.stats_interval)?;
    let stop = ingest::run(
        &node,
        &config.ipc.frames_service,
        &mut ingest,
        d.stats_interval,
        d.stream_idle,
        || {
            tracing::info!(
                frames = config.ipc.frames_service,
                events = config.ipc.events_service,
                workers = n_workers,
                epoch,
                "daemon ready"
            );
            on_ready();
        },
        |ingest| ingest.rearm_warnings(),
    );
    // Whatever ended ingest, shut the rest down in order so queued work is not lost.
    drop(ingest);
    shut_down(workers, ctx, publisher);
    drop(stop_stats);
    let (source, mut marks) = stats_thread
        .join()
        .map_err(|_| IpcError::iceoryx("join the stats thread", "it panicked"))?;
    let stats = source.record(true, &mut marks);
    if let Some(path) = &source.path {
        write_stats_file(path, &stats)?;
    }
    stop?;
    drop(node);
    drop(locks);
    if stats.streams_failed == 0 {
        tracing::info!("daemon stopped cleanly");
    } else {
        tracing::error!(
            streams_failed = stats.streams_failed,
            "daemon stopped; streams failed during its life (see the ERRORs above)"
        );
    }
    Ok(stats)
}

/// The daemon's life id, in every ack: its pid in the high half, the low bits of its start
/// time (ns since the Unix epoch) in the low half, so a restarted daemon (even one given the
/// same pid) has another.
fn epoch(pid: u32) -> u64 {
    let ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    (u64::from(pid) << 32) ^ (ns & 0xffff_ffff)
}

/// What the daemon's counter records are read from.
struct StatsSource {
    started: Instant,
    registry: Registry<StreamWork>,
    orphan: Arc<ingest::StreamCounters>,
    /// [`ingest::Ingest::connection_failures`].
    connection_failures: Arc<AtomicU64>,
    publish: Arc<PublishCounters>,
    daemon: Arc<DaemonCounters>,
    checkpoints_rejected: Arc<AtomicU64>,
    latency: Option<LatencyHooks>,
    /// `daemon.stats_file`.
    path: Option<std::path::PathBuf>,
}

impl StatsSource {
    /// The counters now, logged, with a WARN for frames lost or mistimed since `marks`
    /// (`final_record`: the last record, at shutdown).
    fn record(&self, final_record: bool, marks: &mut LossMarks) -> Stats {
        let stats = snapshot(
            self.started,
            &self.registry,
            &self.orphan,
            &self.publish,
            &self.daemon,
            self.checkpoints_rejected.load(Ordering::Relaxed),
            self.connection_failures.load(Ordering::Relaxed),
            self.latency.as_ref(),
            final_record,
        );
        log_stats(&stats);
        warn_of_losses(&stats, marks);
        stats
    }
}

/// The stats thread: a record every `interval` (logged, and written to `daemon.stats_file` if
/// set) until the returned sender is dropped; it then hands back its source and loss marks for
/// the final record.
#[allow(clippy::type_complexity)]
fn spawn_stats(
    source: StatsSource,
    interval: std::time::Duration,
) -> crate::Result<(
    crossbeam_channel::Sender<()>,
    std::thread::JoinHandle<(StatsSource, LossMarks)>,
)> {
    let (stop_tx, stop_rx) = crossbeam_channel::bounded::<()>(0);
    let handle = std::thread::Builder::new()
        .name("stats".into())
        .spawn(move || {
            let mut marks = LossMarks::new();
            while let Err(crossbeam_channel::RecvTimeoutError::Timeout) =
                stop_rx.recv_timeout(interval)
            {
                let stats = source.record(false, &mut marks);
                if let Some(path) = &source.path
                    && let Err(e) = write_stats_file(path, &stats)
                {
                    tracing::error!("{e}");
                }
            }
            (source, marks)
        })
        .map_err(|e| IpcError::iceoryx("spawn the stats thread", e))?;
    Ok((stop_tx, handle))
}

/// The number of worker threads: `workers` (`daemon.workers`), or one per available core.
fn worker_count(workers: Option<std::num::NonZeroUsize>) -> usize {
    workers.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        |n| n.get(),
    )
}

/// Opens the events' JSON Lines sink (`daemon.events_jsonl`, if any) and starts the publisher
/// thread, which sends the events of `event_rx` on `ipc.events_service` until the channel
/// closes.
fn start_publisher(
    config: &Config,
    pid: u32,
    event_rx: crossbeam_channel::Receiver<Outbound>,
    publish_counters: Arc<PublishCounters>,
    published: Option<Box<dyn Published>>,
) -> crate::Result<std::thread::JoinHandle<Result<(), IpcError>>> {
    let d = &config.daemon;
    let sink = match &d.events_jsonl {
        None => None,
        Some(path) => Some(JsonSink::open(path)?),
    };
    Ok(publish::spawn(
        format!("articulate-daemon-{pid}-publish"),
        publish::Services {
            events: config.ipc.events_service.clone(),
            acks: Some(ports::acks_service_name(&config.ipc.frames_service)),
        },
        event_rx,
        sink,
        publish_counters,
        d.shutdown_linger,
        published,
    )?)
}

/// Where and how often streams are checkpointed (`daemon.state_dir`, created if need be,
/// and `daemon.checkpoint_interval_s`).
fn open_checkpoints(config: &Config) -> crate::Result<Checkpoints> {
    let d = &config.daemon;
    let checkpoints = Checkpoints {
        dir: d.state_dir.clone(),
        interval: d.checkpoint_interval,
        rejected: Arc::new(AtomicU64::new(0)),
    };
    if let Some(dir) = &checkpoints.dir {
        std::fs::create_dir_all(dir).map_err(|source| crate::Error::Write {
            path: dir.clone(),
            source,
        })?;
    }
    Ok(checkpoints)
}

/// Starts `n_workers` worker threads (`worker-<i>`), each taking streams from `job_rx`
/// ([`worker_loop`]); with `batch`, under the batch scheduling policy ([`batch_policy`]),
/// taken before this returns (a worker that cannot take it warns and works on).
fn spawn_workers(
    n_workers: usize,
    batch: bool,
    job_rx: &crossbeam_channel::Receiver<Arc<DaemonStream>>,
    ctx: &WorkerContext,
) -> crate::Result<Vec<std::thread::JoinHandle<()>>> {
    // Each worker drops its sender once its policy is set (or it could not be).
    let (policy_tx, policy_rx) = crossbeam_channel::bounded::<()>(0);
    let workers = (0..n_workers)
        .map(|i| {
            let (jobs, ctx, policy_tx) = (job_rx.clone(), ctx.clone(), policy_tx.clone());
            std::thread::Builder::new()
                .name(format!("worker-{i}"))
                .spawn(move || {
                    if batch && let Err(e) = batch_policy() {
                        // Only the ingest tail suffers: say so, and go on.
                        tracing::warn!("worker-{i}: cannot take the batch scheduling policy: {e}");
                    }
                    drop(policy_tx);
                    worker_loop(jobs, ctx)
                })
                .map_err(|e| IpcError::iceoryx("spawn a worker thread", e))
        })
        .collect::<Result<Vec<_>, _>>()?;
    drop(policy_tx);
    // Nothing is ever sent: this returns once every sender is dropped.
    let _ = policy_rx.recv();
    Ok(workers)
}

/// Puts the calling thread under `SCHED_BATCH` (Linux: allowed without privilege, same nice
/// value and CPU share), so that a woken ingest thread no longer waits for a worker's slice.
/// Measured in docs/performance.md ("Targets"): the ingest tail p99 fell from ~1 ms to ~0.3 ms.
fn batch_policy() -> std::io::Result<()> {
    #[cfg(target_os = "linux")]
    {
        let param = libc::sched_param { sched_priority: 0 };
        // SAFETY: pid 0 is the calling thread; `param` is a valid sched_param.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_BATCH, &param) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(())
    }
    #[cfg(not(target_os = "linux"))]
    Err(std::io::Error::other("no batch policy on this system"))
}

/// Shuts the threads down in order once ingest has ended (and with it the job channel): the
/// `workers` finish their queued frames, each stream's stage is finished (and checkpointed),
/// the event channel closes (`ctx`, the last sender, is dropped) and the `publisher` sends
/// what is queued. Failures are logged.
fn shut_down(
    workers: Vec<std::thread::JoinHandle<()>>,
    ctx: WorkerContext,
    publisher: std::thread::JoinHandle<Result<(), IpcError>>,
) {
    for w in workers {
        if w.join().is_err() {
            tracing::error!("a worker thread panicked");
        }
    }
    worker::finish_streams(&ctx);
    drop(ctx);
    match publisher.join() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => tracing::error!("publisher: {e}"),
        Err(_) => tracing::error!("the publisher thread panicked"),
    }
}
