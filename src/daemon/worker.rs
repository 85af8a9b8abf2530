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
//!
//! Exactly once (docs/ipc.md): after each drain the worker acknowledges the frames it processed
//! (`PROGRESS`, with what its last durable checkpoint covers); a frame flagged
//! [`FRAME_CHECKPOINT`](crate::ipc::FRAME_CHECKPOINT) brings the next checkpoint forward to the
//! end of its drain. With `daemon.journal`, every decided event is journaled and fsynced before
//! it goes to the publisher; a stream continued from a previous life first publishes what its
//! journal holds beyond what was published, then suppresses the events its restored stage
//! decides again (checking each against the journal: a mismatch is an ERROR, the journaled one
//! stands).

use std::any::Any;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use crossbeam_channel::{Receiver, Sender};

use super::checkpoint::Checkpoints;
use super::journal::{Journal, Marks};
use crate::ipc::ingest::{Registry, RingFrame, Stream, StreamCounters};
use crate::ipc::publish::Outbound;
use crate::ipc::{FRAME_CHECKPOINT, FRAME_RELIABLE, FrameAck, UnitMotionEvent, monotonic_ns};
use crate::latency::SharedLatency;
use crate::lock;
use crate::online::EventRecord;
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
    /// To the publisher thread: events and acks.
    pub(super) events: Sender<Outbound>,
    /// The daemon's life id, in every ack.
    pub(super) epoch: u64,
    /// With `daemon.journal` (and a state_dir): the last event number the publisher sent per
    /// stream (its `published.log`, shared) and the last handed to it in this life.
    pub(super) journal: Option<JournalMarks>,
    pub(super) event_latency: Option<Arc<SharedLatency>>,
    pub(super) registry: Registry<StreamWork>,
    pub(super) counters: Arc<DaemonCounters>,
    /// [`FAILPOINT_PANIC`], if set.
    pub(super) failpoint: Option<(u32, u64)>,
}

/// What the workers share of the journals: the marks of published and handed-over events.
#[derive(Clone)]
pub(super) struct JournalMarks {
    /// Published (from `published.log`, updated by the publisher thread).
    pub(super) published: Marks,
    /// Handed to the publisher in this life.
    pub(super) handed: Marks,
}

impl JournalMarks {
    /// The last event of stream `id` known to be on its way out or out.
    fn last_out(&self, id: u32) -> Option<u64> {
        let p = crate::lock(&self.published).get(&id).copied();
        let h = crate::lock(&self.handed).get(&id).copied();
        p.max(h)
    }
}

/// One stream's worker-side state.
pub(super) struct StreamWork {
    stage: Option<Box<dyn Stage>>,
    next_event: u64,
    /// The last frame pushed into the stage.
    last_pushed: Option<u64>,
    /// The last frame the last durable checkpoint covers (restored or written).
    durable: Option<u64>,
    /// Reliable frames up to this one are covered by the checkpoint the stage was restored from:
    /// skipped (a safety net behind the ingest thread's duplicate rule).
    restored_last: Option<u64>,
    /// A processed frame asked for a checkpoint.
    checkpoint_asked: bool,
    /// The stream's journal (`daemon.journal`).
    journal: Option<Journal>,
    /// Events journaled by a previous life that the restored stage will decide again: each is
    /// suppressed when decided (checked against the journaled one).
    journaled_ahead: std::collections::BTreeMap<u64, EventRecord>,
    /// Events decided by the current push, journaled before they are handed over.
    decided: Vec<UnitMotionEvent>,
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
            last_pushed: None,
            durable: None,
            restored_last: None,
            checkpoint_asked: false,
            journal: None,
            journaled_ahead: std::collections::BTreeMap::new(),
            decided: Vec::new(),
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
        // The frames up to the newest accepted are discarded: a reliable capture forgets them.
        if let Some(last) = stream.last_accepted() {
            let ack = FrameAck::failed(stream.id, ctx.epoch, last);
            let _ = ctx.events.send(Outbound::Ack(ack));
        }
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

    /// The occurrences of the last push (or finish) as numbered events: journaled and synced
    /// (with `daemon.journal`), then handed to the publisher. An event a previous life journaled
    /// already is not handed over again.
    fn emit(&mut self, stream: &DaemonStream, ctx: &WorkerContext) {
        if self.occurrences.is_empty() {
            return;
        }
        self.decided.clear();
        for occ in self.occurrences.drain(..) {
            match UnitMotionEvent::new(&occ, self.next_event, 0) {
                Ok(ev) => {
                    self.next_event += 1;
                    match self.journaled_ahead.remove(&ev.event_sequence()) {
                        Some(before) => {
                            stream.counters.suppressed.fetch_add(1, Ordering::Relaxed);
                            let mut now = EventRecord::from(&ev);
                            now.publish_ns = None;
                            if now != before {
                                tracing::error!(
                                    stream = stream.id,
                                    event = ev.event_sequence(),
                                    "event decided again differs from the one journaled before \
                                     the restart (the stage is not deterministic); the journaled \
                                     one stands: before {}, now {}",
                                    serde_json::to_string(&before).unwrap_or_default(),
                                    serde_json::to_string(&now).unwrap_or_default()
                                );
                            }
                        }
                        None => self.decided.push(ev),
                    }
                }
                Err(e) => {
                    stream.counters.model_errors.fetch_add(1, Ordering::Relaxed);
                    tracing::error!(stream = stream.id, "event not published: {e}");
                }
            }
        }
        if self.decided.is_empty() {
            return;
        }
        if let Some(j) = self.journal.as_mut()
            && let Err(e) = j.append(&self.decided)
        {
            tracing::error!(stream = stream.id, "cannot journal events: {e}");
        }
        self.hand_over(stream, ctx);
    }

    /// Sends `self.decided` to the publisher.
    fn hand_over(&mut self, stream: &DaemonStream, ctx: &WorkerContext) {
        for ev in self.decided.drain(..) {
            if let Some(m) = &ctx.journal {
                let mut handed = crate::lock(&m.handed);
                let h = handed.entry(stream.id).or_insert(ev.event_sequence());
                *h = (*h).max(ev.event_sequence());
            }
            stream.counters.events.fetch_add(1, Ordering::Relaxed);
            let _ = ctx.events.send(Outbound::Event(ev));
        }
    }

    /// The stream's `PROGRESS` ack: processed, durable (everything processed when nothing can
    /// be durable, without a state_dir), and the next frame the ingest thread expects.
    fn progress(&self, stream: &DaemonStream, ctx: &WorkerContext) {
        let durable = if ctx.checkpoints.dir.is_some() {
            self.durable
        } else {
            self.last_pushed
        };
        let next = stream.last_accepted().and_then(|s| s.checked_add(1));
        let ack = FrameAck::progress(stream.id, ctx.epoch, self.last_pushed, durable, next);
        let _ = ctx.events.send(Outbound::Ack(ack));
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
        let pushed_before = self.last_pushed;
        if stream.resume_pending() {
            self.settle_resume(stream, ctx);
        }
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
                    // A reliable capture forgets them and learns why.
                    let last = batch[n - 1].sequence;
                    let ack = FrameAck::failed(stream.id, ctx.epoch, last);
                    let _ = ctx.events.send(Outbound::Ack(ack));
                    break;
                }
                self.push(stream, frame, ctx);
            }
            self.batch = batch;
            self.record_stats(&stream.counters);
        }
        let c = &ctx.checkpoints;
        if c.dir.is_some()
            && (self.checkpoint_asked || self.checkpointed.elapsed() >= c.interval)
            && self.failed.is_none()
        {
            // Acknowledges with the new durable point.
            self.checkpoint(stream, ctx);
        } else if self.last_pushed != pushed_before {
            self.progress(stream, ctx);
        }
    }

    /// A stream new in this daemon life with a checkpoint on disk: its stage is created now
    /// (continuing from the checkpoint if it is usable), and the frames the ingest thread
    /// accepted meanwhile are judged against what the stage covers: a reliable capture whose
    /// first frame is past the frame after the checkpoint (or, with no usable checkpoint, one
    /// not flagged as starting a gap) is asked to send from there (`RESUME`).
    fn settle_resume(&mut self, stream: &DaemonStream, ctx: &WorkerContext) {
        if self.stage.is_none() {
            match guarded(|| self.create_stage(stream, stream.n_values, ctx)) {
                Ok(Ok(s)) => self.stage = Some(s),
                Ok(Err(e)) => self.model_error(stream, &e),
                Err(panic) => return self.fail(stream, "when created", &panic, ctx),
            }
        }
        let covered = self.restored_last;
        let asks = {
            let _ingest_waits = lock(&ctx.registry);
            stream.settle_resume(covered)
        };
        if let Some(next) = asks {
            stream.counters.resumes.fetch_add(1, Ordering::Relaxed);
            let ack = FrameAck::resume(stream.id, ctx.epoch, next);
            let _ = ctx.events.send(Outbound::Ack(ack));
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
        if frame.flags & FRAME_RELIABLE != 0
            && self
                .restored_last
                .is_some_and(|last| frame.sequence <= last)
        {
            stream.counters.skipped.fetch_add(1, Ordering::Relaxed);
            return;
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
                self.last_pushed = Some(frame.sequence);
                self.checkpoint_asked |= frame.flags & FRAME_CHECKPOINT != 0;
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
        self.emit(stream, ctx);
    }

    /// The stream's stage: continued from its checkpoint if it has a usable one (the event
    /// numbering continues too), otherwise new; an unusable checkpoint is quarantined.
    fn create_stage(
        &mut self,
        stream: &DaemonStream,
        n_values: usize,
        ctx: &WorkerContext,
    ) -> crate::Result<Box<dyn Stage>> {
        self.open_journal(stream, ctx);
        if let Some(cp) = ctx.checkpoints.load(stream.id) {
            match (ctx.factory)(stream.id, n_values, Some(cp.stage)) {
                Ok(stage) => {
                    self.next_event = cp.next_event;
                    self.restored_last = cp.last_sequence;
                    self.durable = cp.last_sequence;
                    self.last_pushed = cp.last_sequence;
                    tracing::info!(
                        stream = stream.id,
                        next_event = cp.next_event,
                        last_sequence = cp.last_sequence,
                        "stream continues from its checkpoint"
                    );
                    self.replay_journal(stream, ctx);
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
        self.replay_journal(stream, ctx);
        (ctx.factory)(stream.id, n_values, None)
    }

    /// Opens the stream's journal (`daemon.journal`); failing that, the stream runs without.
    fn open_journal(&mut self, stream: &DaemonStream, ctx: &WorkerContext) {
        let (Some(_), Some(dir)) = (&ctx.journal, &ctx.checkpoints.dir) else {
            return;
        };
        if self.journal.is_some() {
            return;
        }
        match Journal::open(dir, stream.id) {
            Ok(j) => self.journal = Some(j),
            Err(e) => tracing::error!(stream = stream.id, "cannot open its journal: {e}"),
        }
    }

    /// A stream (re)starting with journal entries from a previous life: those beyond what was
    /// published go to the publisher now; those the stage will decide again (numbered from
    /// `next_event` on) are remembered, to be suppressed.
    fn replay_journal(&mut self, stream: &DaemonStream, ctx: &WorkerContext) {
        let (Some(marks), Some(j)) = (&ctx.journal, &self.journal) else {
            return;
        };
        let out = marks.last_out(stream.id);
        self.decided.clear();
        self.journaled_ahead.clear();
        for (&n, r) in j.entries() {
            if n >= self.next_event {
                self.journaled_ahead.insert(n, r.clone());
            }
            if out.is_some_and(|o| n <= o) {
                continue;
            }
            match UnitMotionEvent::from_record(r) {
                Ok(ev) => self.decided.push(ev),
                Err(e) => tracing::error!(stream = stream.id, event = n, "journal entry: {e}"),
            }
        }
        if !self.decided.is_empty() {
            let n = self.decided.len() as u64;
            stream
                .counters
                .journal_replayed
                .fetch_add(n, Ordering::Relaxed);
            tracing::info!(
                stream = stream.id,
                events = n,
                "journaled events never published are published now"
            );
        }
        // Numbers the stage will not reach again are not suppressed: below next_event they
        // were all decided before the checkpoint.
        self.hand_over(stream, ctx);
    }

    /// Writes the stream's checkpoint now (errors are logged: the stream keeps running).
    fn checkpoint(&mut self, stream: &DaemonStream, ctx: &WorkerContext) {
        self.checkpointed = Instant::now();
        let Some(stage) = self.stage.as_ref() else {
            return;
        };
        let state = match guarded(|| stage.checkpoint()) {
            Ok(Some(state)) => state,
            Ok(None) => {
                self.checkpoint_asked = false;
                return self.progress(stream, ctx);
            }
            Err(panic) => return self.fail(stream, "writing its checkpoint", &panic, ctx),
        };
        self.checkpoint_asked = false;
        match ctx
            .checkpoints
            .write(stream.id, self.next_event, self.last_pushed, state)
        {
            Ok(()) => {
                tracing::debug!(stream = stream.id, "checkpoint written");
                self.durable = self.last_pushed;
                self.trim_journal(stream, ctx);
            }
            Err(e) => tracing::error!(stream = stream.id, "checkpoint not written: {e}"),
        }
        self.progress(stream, ctx);
    }

    /// After a checkpoint: the journal keeps only entries a restart could still need, those
    /// numbered from the checkpoint's next event on and those not yet published.
    fn trim_journal(&mut self, stream: &DaemonStream, ctx: &WorkerContext) {
        let (Some(marks), Some(j)) = (&ctx.journal, self.journal.as_mut()) else {
            return;
        };
        let published = crate::lock(&marks.published).get(&stream.id).copied();
        let next_event = self.next_event;
        if let Err(e) = j.rewrite(|n| n >= next_event || published.is_none_or(|p| n > p)) {
            tracing::error!(stream = stream.id, "cannot rewrite its journal: {e}");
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
        self.emit(stream, ctx);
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
        work_on(&stream, &ctx);
    }
}

/// One job: drains the stream (and releases it if asked) until nothing is left to do.
fn work_on(stream: &Arc<DaemonStream>, ctx: &WorkerContext) {
    let mut work = lock(&stream.work);
    loop {
        work.drain(stream, ctx);
        if stream.take_release() {
            work.release(stream, ctx);
        }
        if !stream.reschedule_after_drain() {
            break;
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

#[cfg(test)]
mod tests {
    //! The restart machinery with a deterministic toy stage whose checkpoint is exact: a
    //! daemon "killed" (its state dropped with no shutdown path: no finish, no final
    //! checkpoint) after publishing only part of what it decided, then restarted on the same
    //! state_dir, publishes exactly the events of an uninterrupted run.

    use super::*;
    use crate::ipc::ingest::Ingest;
    use crate::ipc::publish::Published;
    use crate::ipc::{FRAME_GAP, Frame};
    use crate::online::{FrameView, StageStats};

    use super::super::journal::PublishedLog;

    /// An event every `K` frames; keyword = a hash of the values seen; state = the counters.
    const K: u64 = 7;

    #[derive(serde::Serialize, serde::Deserialize)]
    struct Toy {
        frames: u64,
        hash: u64,
        /// Decides other keywords (a nondeterministic stage, seen by the journal check).
        #[serde(skip)]
        skew: u32,
    }

    impl Stage for Toy {
        fn push(&mut self, f: FrameView<'_>, out: &mut Vec<Occurrence>) -> crate::Result<()> {
            self.frames += 1;
            for v in f.values {
                self.hash = (self.hash ^ u64::from(v.to_bits())).wrapping_mul(0x100_0000_01b3);
            }
            if self.frames.is_multiple_of(K) {
                out.push(Occurrence {
                    stream_id: 0,
                    word: crate::chunk::Occurrence {
                        keyword: (self.hash % 1000) as u32 + self.skew,
                        letters: vec![(self.frames % 5) as u32 + 1],
                        start_letter: 0,
                        start_frame: f.sequence + 1 - K,
                        end_frame: f.sequence + 1,
                    },
                    start_ns: f.capture_ns,
                    end_ns: f.capture_ns + 1,
                    decided_frame: f.sequence,
                    kind: crate::chunk::EventKind::Occurrence,
                    count: 1,
                    period_ns: 0,
                    period_spread_ns: 0,
                });
            }
            Ok(())
        }
        fn finish(&mut self, _: &mut Vec<Occurrence>) -> crate::Result<()> {
            Ok(())
        }
        fn stats(&self) -> StageStats {
            StageStats::default()
        }
        fn checkpoint(&self) -> Option<serde_json::Value> {
            serde_json::to_value(self).ok()
        }
    }

    fn factory(skew: u32) -> StageFactory {
        Arc::new(move |_, _, saved| {
            let mut toy: Toy = match saved {
                Some(v) => serde_json::from_value(v)
                    .map_err(|e| crate::Error::from(crate::ipc::IpcError::iceoryx("restore", e)))?,
                None => Toy {
                    frames: 0,
                    hash: 0,
                    skew: 0,
                },
            };
            toy.skew = skew;
            Ok(Box::new(toy) as Box<dyn Stage>)
        })
    }

    /// One daemon life on `dir` (journal on, checkpoints only when a frame asks).
    struct Life {
        ingest: Ingest<StreamWork>,
        jobs: Receiver<Arc<DaemonStream>>,
        ctx: WorkerContext,
        out: Receiver<Outbound>,
        log: PublishedLog,
        /// Events handed over, not yet "published".
        pending: Vec<UnitMotionEvent>,
    }

    fn life(dir: &std::path::Path, epoch: u64, skew: u32) -> Life {
        let log = PublishedLog::open(dir).unwrap();
        let (tx, out) = crossbeam_channel::unbounded();
        let (job_tx, jobs) = crossbeam_channel::unbounded();
        let registry: Registry<StreamWork> = Registry::default();
        let ctx = WorkerContext {
            factory: factory(skew),
            checkpoints: Checkpoints {
                dir: Some(dir.to_path_buf()),
                interval: std::time::Duration::from_secs(3600),
                rejected: Arc::default(),
            },
            events: tx.clone(),
            epoch,
            journal: Some(JournalMarks {
                published: log.marks(),
                handed: Arc::default(),
            }),
            event_latency: None,
            registry: registry.clone(),
            counters: Arc::default(),
            failpoint: None,
        };
        let ingest = Ingest::new(4, 1024, registry, job_tx)
            .with_acks(tx, epoch)
            .with_state_dir(Some(dir.to_path_buf()))
            .with_resume_interval(std::time::Duration::from_secs(3600));
        Life {
            ingest,
            jobs,
            ctx,
            out,
            log,
            pending: Vec::new(),
        }
    }

    fn frame(seq: u64, flags: u32) -> Frame {
        let v = [(seq % 13) as f32, (seq * seq % 17) as f32];
        Frame::with_flags(0, seq, 1000 * seq, &v, FRAME_RELIABLE | flags).unwrap()
    }

    impl Life {
        /// Frames in, the worker run on them; returns the RESUMEs' `next`s.
        fn feed(&mut self, seqs: impl IntoIterator<Item = (u64, u32)>) -> Vec<Option<u64>> {
            for (seq, flags) in seqs {
                let _ = self.ingest.accept(&frame(seq, flags));
            }
            while let Ok(stream) = self.jobs.try_recv() {
                work_on(&stream, &self.ctx);
            }
            let mut resumes = Vec::new();
            for o in self.out.try_iter() {
                match o {
                    Outbound::Ack(a) if a.is_resume() => resumes.push(a.next()),
                    Outbound::Ack(_) => {}
                    Outbound::Event(e) => self.pending.push(e),
                }
            }
            resumes
        }

        /// "Publishes" the events handed over: the first `n` (all if `None`) are sent and
        /// recorded in published.log; the rest never leave (the daemon dies first).
        fn publish(&mut self, n: Option<usize>, into: &mut Vec<EventRecord>) {
            let events = std::mem::take(&mut self.pending);
            for e in events.iter().take(n.unwrap_or(usize::MAX)) {
                self.log.published(e);
                into.push(EventRecord::from(e));
            }
        }
    }

    fn all(range: std::ops::Range<u64>) -> impl Iterator<Item = (u64, u32)> {
        range.map(|s| (s, if s == 0 { FRAME_GAP } else { 0 }))
    }

    fn reference() -> Vec<EventRecord> {
        let dir = tempfile::tempdir().unwrap();
        let mut l = life(dir.path(), 1, 0);
        l.feed(all(0..150));
        let mut out = Vec::new();
        l.publish(None, &mut out);
        out
    }

    /// Kills life 1 after it checkpointed at frame 60, processed to 99 and published `published`
    /// of the events decided after the checkpoint; restarts on the same directory.
    fn killed_and_restarted(published: usize, skew: u32) -> (Vec<EventRecord>, Life) {
        let dir = tempfile::tempdir().unwrap();
        let mut out = Vec::new();
        let mut l1 = life(dir.path(), 1, 0);
        l1.feed(all(0..61).map(|(s, f)| (s, if s == 60 { f | FRAME_CHECKPOINT } else { f })));
        l1.publish(None, &mut out);
        l1.feed(all(61..100));
        l1.publish(Some(published), &mut out);
        drop(l1); // no finish, no checkpoint: as a SIGKILL leaves the directory
        let mut l2 = life(dir.path(), 2, skew);
        // The capture goes on with frame 100: a gap after the resume point.
        assert_eq!(l2.feed([(100, 0)]), [Some(61)]);
        // It rewinds to 61 (re-sending a few more: duplicates, answered by the RESUME
        // already sent).
        assert_eq!(l2.feed((55..150).map(|s| (s, 0))), []);
        l2.publish(None, &mut out);
        // The directory is dropped with life 1's and 2's files: keep it for the caller.
        std::mem::forget(dir);
        (out, l2)
    }

    fn without_times(v: &[EventRecord]) -> Vec<EventRecord> {
        v.iter()
            .map(|e| EventRecord {
                publish_ns: None,
                ..e.clone()
            })
            .collect()
    }

    #[test]
    fn a_killed_daemon_restarted_on_its_state_publishes_each_event_once() {
        let want = without_times(&reference());
        assert_eq!(want.len(), 150 / K as usize);
        // Events 8..=13 are decided after the checkpoint (frames 61..99); none, some or all
        // of them published before the kill.
        for published in [0, 3, 6] {
            let (got, l2) = killed_and_restarted(published, 0);
            assert_eq!(
                without_times(&got),
                want,
                "{published} published before the kill"
            );
            let s = lock(&l2.ctx.registry)[&0].clone();
            let c = &s.counters;
            assert_eq!(
                c.journal_replayed.load(Ordering::Relaxed),
                6 - published as u64
            );
            assert_eq!(c.suppressed.load(Ordering::Relaxed), 6);
            assert_eq!(c.rejected(crate::ipc::ingest::RejectReason::Duplicate), 6);
        }
    }

    #[test]
    fn an_event_decided_differently_after_the_restart_keeps_its_journaled_form() {
        let want = without_times(&reference());
        // The restored stage decides other keywords: the journaled events (8..=13) stand, later
        // ones are the stage's own.
        let (got, _) = killed_and_restarted(2, 1);
        let got = without_times(&got);
        assert_eq!(got.len(), want.len());
        assert_eq!(got[..14], want[..14]);
        assert!(
            got[14..]
                .iter()
                .zip(&want[14..])
                .all(|(g, w)| g.keyword == w.keyword + 1)
        );
    }
}
