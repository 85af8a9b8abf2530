//! The worker pool's side of a stream: its stage, event numbering, checkpoint timing, the drain
//! loop that feeds the ring's frames through the stage, and the stream boundary faults stop at.
//!
//! Every call into a stream's stage (creation, push, finish, checkpoint) runs under
//! [`std::panic::catch_unwind`]. A panic fails that stream alone: its stage is dropped, its
//! checkpoint quarantined (`*.rejected`, so the next daemon does not repeat it), an ERROR is
//! logged at once, the daemon's `streams_failed` counter goes up (the binary then exits 3), and
//! from then on the ingest thread rejects its frames (`stream_failed`) while the other streams,
//! on the same worker or not, go on. A failed stream is released like any other once idle; its
//! id coming back later starts afresh.

use std::any::Any;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use crossbeam_channel::{Receiver, Sender};

use super::checkpoint::Checkpoints;
use crate::ipc::ingest::{Registry, RingFrame, Stream, StreamCounters};
use crate::ipc::{UnitMotionEvent, monotonic_ns};
use crate::latency::SharedLatency;
use crate::lock;
use crate::online::{Occurrence, Stage, StageFactory};

/// Frames a worker takes from a ring per lock.
const BATCH_FRAMES: usize = 256;

/// The environment variable of the fault-injection point: `ARTICULATE_FAILPOINT_PANIC=S:Q`
/// makes stream S's stage panic when given its frame of sequence number Q, inside the same
/// guard a real panic meets, so the containment can be seen working in a real daemon (the
/// tests do). Unset, it costs one comparison per frame.
pub(super) const FAILPOINT_PANIC: &str = "ARTICULATE_FAILPOINT_PANIC";

/// [`FAILPOINT_PANIC`] read: `(stream, sequence)`. A value that does not parse is an error.
pub(super) fn failpoint_from_env() -> crate::Result<Option<(u32, u64)>> {
    let Ok(text) = std::env::var(FAILPOINT_PANIC) else {
        return Ok(None);
    };
    let parsed = text
        .split_once(':')
        .and_then(|(s, q)| Some((s.trim().parse().ok()?, q.trim().parse().ok()?)));
    match parsed {
        Some(point) => {
            tracing::warn!(
                "{FAILPOINT_PANIC}={text}: stream {} will panic at frame {}",
                point.0,
                point.1
            );
            Ok(Some(point))
        }
        None => Err(crate::config::ConfigError::Value {
            key: FAILPOINT_PANIC,
            value: text,
            reason: "must be STREAM:SEQUENCE",
        }
        .into()),
    }
}

/// The daemon's own counters (not of one stream), shared by the workers and the stats.
#[derive(Debug, Default)]
pub(super) struct DaemonCounters {
    /// Streams whose stage panicked.
    pub(super) streams_failed: AtomicU64,
    /// Idle streams released.
    pub(super) streams_released: AtomicU64,
}

/// What every worker shares: how stages are made and checkpointed, where events go, the
/// registry (to release streams) and the daemon's counters.
#[derive(Clone)]
pub(super) struct WorkerContext {
    pub(super) factory: StageFactory,
    pub(super) checkpoints: Checkpoints,
    pub(super) events: Sender<UnitMotionEvent>,
    pub(super) event_latency: Option<Arc<SharedLatency>>,
    pub(super) registry: Registry<StreamWork>,
    pub(super) counters: Arc<DaemonCounters>,
    /// [`FAILPOINT_PANIC`], if set.
    pub(super) failpoint: Option<(u32, u64)>,
}

/// One stream's worker-side state.
pub(super) struct StreamWork {
    stage: Option<Box<dyn Stage>>,
    next_event: u64,
    /// When the stream's checkpoint was last written (or the stream created).
    checkpointed: Instant,
    batch: Vec<RingFrame>,
    occurrences: Vec<Occurrence>,
    errors_logged: u64,
    /// Why the stream failed (its stage panicked), if it did.
    failed: Option<String>,
}

impl Default for StreamWork {
    fn default() -> Self {
        Self {
            stage: None,
            next_event: 0,
            checkpointed: Instant::now(),
            batch: Vec::with_capacity(BATCH_FRAMES),
            occurrences: Vec::new(),
            errors_logged: 0,
            failed: None,
        }
    }
}

/// A stream as the daemon holds it: the ingest side's and this worker side's state together.
pub(super) type DaemonStream = Stream<StreamWork>;

/// Runs `f`, turning a panic into its message.
fn guarded<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    // The stage a panic interrupted is dropped unused, so no broken invariant is observed.
    catch_unwind(AssertUnwindSafe(f)).map_err(|p| panic_message(&*p))
}

fn panic_message(payload: &(dyn Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic without a message".to_string()
    }
}

impl StreamWork {
    fn model_error(&mut self, stream: &DaemonStream, e: &crate::Error) {
        stream.counters.model_errors.fetch_add(1, Ordering::Relaxed);
        // The first error and then every 1000th, so a broken stream cannot flood the log.
        if self.errors_logged.is_multiple_of(1000) {
            tracing::error!(stream = stream.id, "model: {e}");
        }
        self.errors_logged += 1;
    }

    /// The stream's stage panicked `during` something: the stream fails (see the module doc).
    fn fail(&mut self, stream: &DaemonStream, during: &str, panic: &str, ctx: &WorkerContext) {
        self.stage = None;
        self.occurrences.clear();
        stream.failed.store(true, Ordering::SeqCst);
        ctx.counters.streams_failed.fetch_add(1, Ordering::Relaxed);
        let why = format!("its stage panicked {during}: {panic}");
        tracing::error!(
            stream = stream.id,
            "stream failed: {why}; its frames are rejected from now on, the other streams go on"
        );
        ctx.checkpoints
            .reject(stream.id, &why, "the stream is marked failed");
        self.failed = Some(why);
    }

    fn emit(&mut self, stream: &DaemonStream, events: &Sender<UnitMotionEvent>) {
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
            *lock(&c.stage) = stage.stats();
        }
    }

    /// Drains the stream's ring through the stage; with `event_latency`, records for each
    /// occurrence the time from the capture timestamp of the frame that completed it to its
    /// hand-over to the publisher. A failed stream's frames are counted as discarded.
    fn drain(&mut self, stream: &DaemonStream, ctx: &WorkerContext) {
        loop {
            self.batch.clear();
            let n = stream.pop_into(&mut self.batch, BATCH_FRAMES);
            if n == 0 {
                break;
            }
            let batch = std::mem::take(&mut self.batch);
            for (i, frame) in batch.iter().enumerate() {
                if self.failed.is_some() {
                    let left = (n - i) as u64;
                    stream.counters.discarded.fetch_add(left, Ordering::Relaxed);
                    break;
                }
                self.push(stream, frame, ctx);
            }
            self.batch = batch;
            self.record_stats(&stream.counters);
        }
        let c = &ctx.checkpoints;
        if c.dir.is_some() && self.checkpointed.elapsed() >= c.interval {
            self.checkpoint(stream, ctx);
        }
    }

    /// One frame through the stage (created first if need be), its occurrences to the publisher.
    fn push(&mut self, stream: &DaemonStream, frame: &RingFrame, ctx: &WorkerContext) {
        if self.stage.is_none() {
            let n_values = frame.values().len();
            match guarded(|| self.create_stage(stream, n_values, ctx)) {
                Ok(Ok(s)) => self.stage = Some(s),
                Ok(Err(e)) => return self.model_error(stream, &e),
                Err(panic) => {
                    stream.counters.discarded.fetch_add(1, Ordering::Relaxed);
                    let during = format!("when created at frame {}", frame.sequence);
                    return self.fail(stream, &during, &panic, ctx);
                }
            }
        }
        let (Some(stage), occurrences) = (self.stage.as_mut(), &mut self.occurrences) else {
            unreachable!("created above");
        };
        let failpoint = ctx.failpoint == Some((stream.id, frame.sequence));
        match guarded(|| {
            if failpoint {
                panic!("{FAILPOINT_PANIC} reached");
            }
            stage.push(frame.view(), occurrences)
        }) {
            Ok(r) => {
                stream.counters.processed.fetch_add(1, Ordering::Relaxed);
                if let Err(e) = r {
                    self.model_error(stream, &e);
                }
            }
            Err(panic) => {
                stream.counters.discarded.fetch_add(1, Ordering::Relaxed);
                let during = format!("on frame {}", frame.sequence);
                return self.fail(stream, &during, &panic, ctx);
            }
        }
        if let Some(l) = &ctx.event_latency {
            let lag = monotonic_ns().saturating_sub(frame.capture_ns);
            for _ in &self.occurrences {
                l.record_ns(lag);
            }
        }
        self.emit(stream, &ctx.events);
    }

    /// The stream's stage: continued from its checkpoint if it has a usable one (the event
    /// numbering continues too), otherwise new; an unusable checkpoint is quarantined.
    fn create_stage(
        &mut self,
        stream: &DaemonStream,
        n_values: usize,
        ctx: &WorkerContext,
    ) -> crate::Result<Box<dyn Stage>> {
        if let Some(cp) = ctx.checkpoints.load(stream.id) {
            match (ctx.factory)(stream.id, n_values, Some(cp.stage)) {
                Ok(stage) => {
                    self.next_event = cp.next_event;
                    tracing::info!(
                        stream = stream.id,
                        next_event = cp.next_event,
                        "stream continues from its checkpoint"
                    );
                    return Ok(stage);
                }
                Err(e) => {
                    let why = e.to_string();
                    ctx.checkpoints
                        .reject(stream.id, &why, "starting the stream afresh");
                }
            }
        }
        // A new stream numbers from 0; one restarted within this life (released with no
        // checkpoint to write, frames arriving meanwhile) keeps its numbering.
        (ctx.factory)(stream.id, n_values, None)
    }

    /// Writes the stream's checkpoint now (errors are logged: the stream keeps running).
    fn checkpoint(&mut self, stream: &DaemonStream, ctx: &WorkerContext) {
        self.checkpointed = Instant::now();
        let Some(stage) = self.stage.as_ref() else {
            return;
        };
        let state = match guarded(|| stage.checkpoint()) {
            Ok(Some(state)) => state,
            Ok(None) => return,
            Err(panic) => return self.fail(stream, "writing its checkpoint", &panic, ctx),
        };
        match ctx.checkpoints.write(stream.id, self.next_event, state) {
            Ok(()) => tracing::debug!(stream = stream.id, "checkpoint written"),
            Err(e) => tracing::error!(stream = stream.id, "checkpoint not written: {e}"),
        }
    }

    /// Ends the stream's stage (daemon shutdown, or the stream released): the occurrences it
    /// can still settle go to the publisher, its counters are recorded and its checkpoint
    /// written. A failed stream has no stage: nothing happens.
    fn finish(&mut self, stream: &DaemonStream, ctx: &WorkerContext) {
        let (Some(stage), occurrences) = (self.stage.as_mut(), &mut self.occurrences) else {
            return;
        };
        match guarded(|| stage.finish(occurrences)) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => self.model_error(stream, &e),
            Err(panic) => return self.fail(stream, "when finished", &panic, ctx),
        }
        self.emit(stream, &ctx.events);
        self.record_stats(&stream.counters);
        if ctx.checkpoints.dir.is_some() {
            self.checkpoint(stream, ctx);
        }
    }

    /// Releases an idle stream (asked by the ingest thread): finishes and checkpoints its stage
    /// and drops it, then removes the stream from the registry unless frames arrived meanwhile
    /// (then it stays, and its next frame restores the stage from the checkpoint just written,
    /// as a new entry would).
    fn release(&mut self, stream: &Arc<DaemonStream>, ctx: &WorkerContext) {
        if stream.pending() > 0 {
            return;
        }
        self.finish(stream, ctx);
        self.stage = None;
        let mut streams = lock(&ctx.registry);
        let ours = streams
            .get(&stream.id)
            .is_some_and(|s| Arc::ptr_eq(s, stream));
        if ours && stream.pending() == 0 {
            streams.remove(&stream.id);
            drop(streams);
            ctx.counters
                .streams_released
                .fetch_add(1, Ordering::Relaxed);
            let c = &stream.counters;
            tracing::info!(
                stream = stream.id,
                received = c.received.load(Ordering::Relaxed),
                processed = c.processed.load(Ordering::Relaxed),
                events = c.events.load(Ordering::Relaxed),
                failed = self.failed.is_some(),
                checkpointed = ctx.checkpoints.dir.is_some() && self.failed.is_none(),
                "idle stream released"
            );
        }
    }
}

pub(super) fn worker_loop(jobs: Receiver<Arc<DaemonStream>>, ctx: WorkerContext) {
    for stream in jobs.iter() {
        let mut work = lock(&stream.work);
        loop {
            work.drain(&stream, &ctx);
            if stream.take_release() {
                work.release(&stream, &ctx);
            }
            if !stream.reschedule_after_drain() {
                break;
            }
        }
    }
}

/// At shutdown, after the workers stopped: finishes every stream's stage (the occurrences it can
/// still settle go to the publisher), records its counters and writes its checkpoint.
pub(super) fn finish_streams(ctx: &WorkerContext) {
    let streams: Vec<Arc<DaemonStream>> = lock(&ctx.registry).values().cloned().collect();
    for stream in streams {
        lock(&stream.work).finish(&stream, ctx);
    }
}
