//! The daemon's counters at an instant: per stream and in total, logged every
//! `daemon.stats_interval_s` and written to `daemon.stats_file`.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Instant;

use serde::Serialize;

use super::worker::DaemonCounters;
use crate::ipc::IpcError;
use crate::ipc::ingest::{Registry, RejectReason, StreamCounters};
use crate::ipc::publish::PublishCounters;
use crate::latency::{Percentiles, SharedLatency};
use crate::lock;
use crate::online::StageStats;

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
    /// Accepted frames never processed because the stream failed first.
    pub discarded: u64,
    /// Accepted frames whose capture time ran backwards (given the previous one instead).
    pub capture_backwards: u64,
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
    /// The stream's stage panicked: it is no longer processed, its frames are rejected.
    pub failed: bool,
    /// `RESUME` acks sent (after `duplicate` and `gap` rejections of reliable frames).
    #[serde(default)]
    pub resumes: u64,
    /// Frames lost in gaps the capture flagged (it could no longer re-send them).
    #[serde(default)]
    pub lost: u64,
    /// Reliable frames the worker skipped because the checkpoint it continued from covers them.
    #[serde(default)]
    pub skipped: u64,
    /// Events decided again after a restart and not published twice (`daemon.journal`).
    #[serde(default)]
    pub suppressed: u64,
    /// Journaled events of a previous life published at the stream's restart.
    #[serde(default)]
    pub journal_replayed: u64,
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
    /// Frame acknowledgements sent to captures.
    #[serde(default)]
    pub acks_published: u64,
    /// Streams that failed (their stage panicked) over the daemon's life, released ones
    /// included; the binary exits 3 when it is not 0.
    pub streams_failed: u64,
    /// Idle streams released (`daemon.stream_idle_s`).
    pub streams_released: u64,
    /// Checkpoint files quarantined as `*.rejected`.
    pub checkpoints_rejected: u64,
    /// Times the frames subscriber could not connect to a capture's publisher (each followed
    /// by a reconnect; docs/ipc.md, "A publisher that cannot be connected").
    #[serde(default)]
    pub publisher_connection_failures: u64,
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

pub(super) fn snapshot<W>(
    started: Instant,
    registry: &Registry<W>,
    orphan: &StreamCounters,
    publish: &PublishCounters,
    daemon: &DaemonCounters,
    checkpoints_rejected: u64,
    publisher_connection_failures: u64,
    latency: Option<&LatencyHooks>,
    final_record: bool,
) -> Stats {
    // The registry is locked for the list only: the ingest thread locks it for every frame.
    let listed: Vec<_> = lock(registry).values().cloned().collect();
    let streams = listed
        .iter()
        .map(|s| {
            let c = &s.counters;
            let stage = *lock(&c.stage);
            StreamStats {
                stream: s.id,
                received: c.received.load(Ordering::Relaxed),
                accepted: c.accepted.load(Ordering::Relaxed),
                rejected: rejected_map(c),
                dropped: c.dropped.load(Ordering::Relaxed),
                discarded: c.discarded.load(Ordering::Relaxed),
                capture_backwards: c.capture_backwards.load(Ordering::Relaxed),
                processed: c.processed.load(Ordering::Relaxed),
                mean_sweep_ms: if stage.sweeps == 0 {
                    0.0
                } else {
                    stage.sweep_ns as f64 / stage.sweeps as f64 / 1e6
                },
                stage,
                events: c.events.load(Ordering::Relaxed),
                model_errors: c.model_errors.load(Ordering::Relaxed),
                failed: s.failed.load(Ordering::Relaxed),
                resumes: c.resumes.load(Ordering::Relaxed),
                lost: c.lost.load(Ordering::Relaxed),
                skipped: c.skipped.load(Ordering::Relaxed),
                suppressed: c.suppressed.load(Ordering::Relaxed),
                journal_replayed: c.journal_replayed.load(Ordering::Relaxed),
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
        acks_published: publish.acks.load(Ordering::Relaxed),
        streams_failed: daemon.streams_failed.load(Ordering::Relaxed),
        streams_released: daemon.streams_released.load(Ordering::Relaxed),
        checkpoints_rejected,
        publisher_connection_failures,
        final_record,
        ingest_latency_us: latency.and_then(|l| l.ingest.percentiles_us()),
        event_latency_us: latency.and_then(|l| l.event.percentiles_us()),
    }
}

/// The latency recorders of `daemon.latency_stats`.
pub(super) struct LatencyHooks {
    pub(super) ingest: Arc<SharedLatency>,
    pub(super) event: Arc<SharedLatency>,
}

pub(super) fn log_stats(stats: &Stats) {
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
            rejected_stream_failed = s.rejected["stream_failed"],
            rejected_duplicate = s.rejected["duplicate"],
            rejected_gap = s.rejected["gap"],
            resumes = s.resumes,
            lost = s.lost,
            skipped = s.skipped,
            suppressed = s.suppressed,
            dropped = s.dropped,
            discarded = s.discarded,
            capture_backwards = s.capture_backwards,
            processed = s.processed,
            sweeps = s.stage.sweeps,
            mean_sweep_ms = s.mean_sweep_ms,
            letters_settled = s.stage.letters_settled,
            states_recycled = s.stage.states_recycled,
            states_born = s.stage.states_born,
            refits = s.stage.refits,
            events = s.events,
            failed = s.failed,
            "stream counters"
        );
    }
    tracing::info!(
        events_published = stats.events_published,
        events_written = stats.events_written,
        publish_errors = stats.publish_errors,
        acks_published = stats.acks_published,
        streams_failed = stats.streams_failed,
        streams_released = stats.streams_released,
        checkpoints_rejected = stats.checkpoints_rejected,
        orphan_too_many_streams = stats.orphan_rejected["too_many_streams"],
        orphan_malformed = stats.orphan_rejected["malformed"],
        final_record = stats.final_record,
        "daemon counters"
    );
}

/// What [`warn_of_losses`] remembers between intervals: per stream, the ring drops and backwards
/// capture times counted so far.
pub(super) type LossMarks = BTreeMap<u32, (u64, u64)>;

/// One WARN per kind when, since the last call (the last stats interval), frames were dropped
/// from full rings or capture times ran backwards: the total, the streams and the counts of
/// the first few. `marks` are the counts of the last call.
pub(super) fn warn_of_losses(stats: &Stats, marks: &mut LossMarks) {
    let mut dropped = Vec::new();
    let mut backwards = Vec::new();
    for s in &stats.streams {
        let (d0, b0) = marks.get(&s.stream).copied().unwrap_or((0, 0));
        // A released stream coming back starts its counters afresh.
        let (d0, b0) = (d0.min(s.dropped), b0.min(s.capture_backwards));
        if s.dropped > d0 {
            dropped.push((s.stream, s.dropped - d0));
        }
        if s.capture_backwards > b0 {
            backwards.push((s.stream, s.capture_backwards - b0));
        }
    }
    *marks = stats
        .streams
        .iter()
        .map(|s| (s.stream, (s.dropped, s.capture_backwards)))
        .collect();
    let listed = |v: &[(u32, u64)]| {
        let mut text: Vec<String> = v.iter().take(8).map(|(s, n)| format!("{s}: {n}")).collect();
        if v.len() > 8 {
            text.push("...".into());
        }
        text.join(", ")
    };
    if !dropped.is_empty() {
        let total: u64 = dropped.iter().map(|d| d.1).sum();
        tracing::warn!(
            frames = total,
            streams = dropped.len(),
            "frames dropped unprocessed from full rings since the last counters (the model falls \
             behind; daemon.ring_frames, daemon.workers); by stream: {}",
            listed(&dropped)
        );
    }
    if !backwards.is_empty() {
        let total: u64 = backwards.iter().map(|d| d.1).sum();
        tracing::warn!(
            frames = total,
            streams = backwards.len(),
            "capture times ran backwards since the last counters (each such frame was given its \
             stream's previous capture time); by stream: {}",
            listed(&backwards)
        );
    }
}

pub(super) fn write_stats_file(path: &std::path::Path, stats: &Stats) -> Result<(), IpcError> {
    let tmp = path.with_extension("tmp");
    let text = serde_json::to_string_pretty(stats).expect("stats always serialize");
    std::fs::write(&tmp, text + "\n")
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|source| IpcError::Sink {
            path: path.display().to_string(),
            source,
        })
}
