//! The streaming daemon (docs/architecture.md, docs/ipc.md): threads, per-stream workers, counters, shutdown.
//!
//! ```text
//! main thread: ingest (WaitSet on the frames listener + a stats interval)
//!     --per-stream ring + job channel--> worker pool (daemon.workers threads)
//!     --crossbeam channel--> publisher thread --> iceoryx2 events (+ JSON Lines sink)
//! ```
//! A worker owns a stream while it drains that stream's ring (a stream is never processed by
//! two workers at once; see [`Stream::reschedule_after_drain`]), so with more streams than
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
//! state), and an unusable file is renamed `*.rejected`.

mod checkpoint;
mod stats;
mod worker;

use std::sync::Arc;
use std::time::Instant;

use crate::config::Config;
use crate::ipc::ingest::{self, Ingest, Registry, Stream};
use crate::ipc::publish::{self, JsonSink, PublishCounters};
use crate::ipc::{IpcError, UnitMotionEvent, ports};
use crate::online::StageFactory;

use checkpoint::Checkpoints;
use stats::{LatencyHooks, log_stats, snapshot, write_stats_file};
pub use stats::{Stats, StreamStats};
use worker::{Works, worker_loop};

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
    let sink = match &d.events_jsonl {
        None => None,
        Some(path) => Some(JsonSink::open(path)?),
    };
    let (event_tx, event_rx) = crossbeam_channel::unbounded::<UnitMotionEvent>();
    let publish_counters = Arc::new(PublishCounters::default());
    let publisher = publish::spawn(
        format!("articulate-daemon-{pid}-publish"),
        config.ipc.events_service.clone(),
        event_rx,
        sink,
        publish_counters.clone(),
        d.shutdown_linger,
    )?;
    let latency = d.latency_stats.then(|| LatencyHooks {
        ingest: Arc::default(),
        event: Arc::default(),
    });
    let (job_tx, job_rx) = crossbeam_channel::unbounded::<Arc<Stream>>();
    let works: Works = Arc::default();
    let n_workers = d.workers.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        |n| n.get(),
    );
    let checkpoints = Checkpoints {
        dir: d.state_dir.clone(),
        interval: d.checkpoint_interval,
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
    let stats_path = d.stats_file.clone();
    let interval = d.stats_interval;
    // The counters now, logged (`final_record`: the last record, at shutdown).
    let counters = |final_record: bool| {
        let stats = snapshot(
            started,
            &registry,
            &orphan,
            &publish_counters,
            latency.as_ref(),
            final_record,
        );
        log_stats(&stats);
        stats
    };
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
            let stats = counters(false);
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
    worker::finish_streams(&works, &registry, &event_tx, &checkpoints);
    drop(event_tx);
    match publisher.join() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => tracing::error!("publisher: {e}"),
        Err(_) => tracing::error!("the publisher thread panicked"),
    }
    let stats = counters(true);
    if let Some(path) = &stats_path {
        write_stats_file(path, &stats)?;
    }
    stop?;
    drop(node);
    tracing::info!("daemon stopped cleanly");
    Ok(stats)
}
