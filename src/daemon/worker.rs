//! The worker pool's side of a stream: its stage, event numbering, checkpoint timing and the
//! drain loop that feeds the ring's frames through the stage.

use std::sync::Arc;
use std::sync::atomic::Ordering;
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

/// One stream's worker-side state.
pub(super) struct StreamWork {
    stage: Option<Box<dyn Stage>>,
    next_event: u64,
    /// When the stream's checkpoint was last written (or the stream created).
    checkpointed: Instant,
    batch: Vec<RingFrame>,
    occurrences: Vec<Occurrence>,
    errors_logged: u64,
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
        }
    }
}

/// A stream as the daemon holds it: the ingest side's and this worker side's state together.
pub(super) type DaemonStream = Stream<StreamWork>;

impl StreamWork {
    fn model_error(&mut self, stream: &DaemonStream, e: &crate::Error) {
        stream.counters.model_errors.fetch_add(1, Ordering::Relaxed);
        // The first error and then every 1000th, so a broken stream cannot flood the log.
        if self.errors_logged.is_multiple_of(1000) {
            tracing::error!(stream = stream.id, "model: {e}");
        }
        self.errors_logged += 1;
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
    /// hand-over to the publisher.
    fn drain(
        &mut self,
        stream: &DaemonStream,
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
        stream: &DaemonStream,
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

pub(super) fn worker_loop(
    jobs: Receiver<Arc<DaemonStream>>,
    factory: StageFactory,
    checkpoints: Checkpoints,
    events: Sender<UnitMotionEvent>,
    event_latency: Option<Arc<SharedLatency>>,
) {
    for stream in jobs.iter() {
        let mut work = lock(&stream.work);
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

/// At shutdown, after the workers stopped: finishes every stream's stage (the occurrences it can
/// still settle go to the publisher), records its counters and writes its checkpoint.
pub(super) fn finish_streams(
    registry: &Registry<StreamWork>,
    events: &Sender<UnitMotionEvent>,
    checkpoints: &Checkpoints,
) {
    let streams: Vec<Arc<DaemonStream>> = lock(registry).values().cloned().collect();
    for stream in streams {
        let mut guard = lock(&stream.work);
        let work = &mut *guard;
        if let Some(stage) = work.stage.as_mut() {
            if let Err(e) = stage.finish(&mut work.occurrences) {
                work.model_error(&stream, &e);
            }
            work.emit(&stream, events);
            work.record_stats(&stream.counters);
            if checkpoints.dir.is_some() {
                work.checkpoint(stream.id, checkpoints);
            }
        }
    }
}
