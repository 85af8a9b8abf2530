//! The ingest side: frames from iceoryx2 into per-stream bounded rings.
//!
//! The ingest thread sleeps in a WaitSet on the frames service's listener (no busy polling),
//! drains every received frame, validates it against its stream ([`Ingest::accept`]) and pushes
//! it into the stream's ring. It never waits on a model worker: when a ring is full the oldest
//! unprocessed frame is dropped and counted. Bad frames (NaN/inf values, a value count that
//! differs from the stream's, a sequence number that goes backwards, a foreign schema version,
//! one stream too many, a frame of a stream that failed) are rejected and counted by reason, with
//! one WARN per reason per stats interval naming the sequence number. A capture time earlier than
//! the stream's previous one is counted and replaced by that one, so capture times never run
//! backwards within a stream. A stream that received nothing for `daemon.stream_idle_s` is handed
//! to its worker to be released ([`Ingest::release_idle`]).
//!
//! Reliable frames ([`super::FRAME_RELIABLE`], docs/ipc.md "Exactly once") follow stricter
//! sequence rules: a frame at or before the stream's last accepted one is a `duplicate`, one past
//! the next expected (without [`super::FRAME_GAP`]) a `gap`; both are rejected without a WARN
//! (they are the protocol at work, not bad input) and answered with a `RESUME` ack naming the
//! frame wanted next, at most one per stream per [`RESUME_INTERVAL`] unless that frame changed.
//! A stream first seen continues from its resume sidecar (`stream-<id>.resume` in
//! `daemon.state_dir`, the last frame its checkpoint covers); with none, its first reliable
//! frame must carry [`super::FRAME_GAP`] (the capture's first frame does). A gap the capture
//! flags is accepted and its frames counted `lost`, with one WARN per interval.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use crossbeam_channel::Sender;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use ringbuf::HeapRb;
use ringbuf::traits::Observer;

use super::ports::{self, Svc};
use super::publish::Outbound;
use super::{Frame, FrameAck, IpcError, MAX_VALUES};
use crate::frame::FrameIndex;

/// How many [`RejectReason`]s there are.
const N_REASONS: usize = 8;

/// The least time between two `RESUME` acks of a stream naming the same frame.
pub const RESUME_INTERVAL: Duration = Duration::from_millis(100);

/// The resume sidecar of stream `id` in `state_dir`: the last sequence number its checkpoint
/// covers, as decimal text.
pub fn resume_path(state_dir: &std::path::Path, id: u32) -> std::path::PathBuf {
    state_dir.join(format!("stream-{id}.resume"))
}

/// Stream `id`'s resume point from its sidecar (`None`: no file, or one that does not parse,
/// which is logged).
pub fn read_resume_point(state_dir: &std::path::Path, id: u32) -> Option<FrameIndex> {
    let path = resume_path(state_dir, id);
    match std::fs::read_to_string(&path) {
        Ok(text) => match text.trim().parse() {
            Ok(seq) => Some(seq),
            Err(_) => {
                tracing::error!(
                    stream = id,
                    "{} is not a sequence number: ignored",
                    path.display()
                );
                None
            }
        },
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => {
            tracing::error!(stream = id, "cannot read {}: {e}", path.display());
            None
        }
    }
}

/// Why a frame was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum RejectReason {
    /// A value is NaN or infinite.
    NonFinite,
    /// The value count differs from the stream's first frame's.
    Width,
    /// The sequence number is not greater than the stream's last accepted one.
    Backwards,
    /// Another schema version or a value count beyond the payload's capacity.
    Malformed,
    /// A new stream beyond `daemon.max_streams`.
    TooManyStreams,
    /// A frame of a stream whose stage failed (panicked): the stream is no longer processed.
    StreamFailed,
    /// A reliable frame at or before the stream's last accepted one (a re-sent frame).
    Duplicate,
    /// A reliable frame past the next expected one, without the gap flag.
    Gap,
}

impl RejectReason {
    /// Every reason, in counter order.
    pub const ALL: [RejectReason; N_REASONS] = [
        RejectReason::NonFinite,
        RejectReason::Width,
        RejectReason::Backwards,
        RejectReason::Malformed,
        RejectReason::TooManyStreams,
        RejectReason::StreamFailed,
        RejectReason::Duplicate,
        RejectReason::Gap,
    ];

    /// The counter's name.
    pub fn name(self) -> &'static str {
        match self {
            RejectReason::NonFinite => "non_finite",
            RejectReason::Width => "width",
            RejectReason::Backwards => "backwards",
            RejectReason::Malformed => "malformed",
            RejectReason::TooManyStreams => "too_many_streams",
            RejectReason::StreamFailed => "stream_failed",
            RejectReason::Duplicate => "duplicate",
            RejectReason::Gap => "gap",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// A validated frame in a stream's ring: the payload's values as sent (f32, so a ring slot is
/// half the size an f64 copy would be; the stream model converts to f64 as it reads them).
#[derive(Debug, Clone)]
pub struct RingFrame {
    /// The publisher's sequence number.
    pub sequence: FrameIndex,
    /// Capture time, ns.
    pub capture_ns: u64,
    /// The frame's flags ([`Frame::flags`]).
    pub flags: u32,
    n_values: usize,
    values: [f32; MAX_VALUES],
}

/// The bytes the rings of `max_streams` streams of `ring_frames` slots each take when all
/// streams are served.
pub fn ring_bytes(ring_frames: usize, max_streams: usize) -> u128 {
    std::mem::size_of::<RingFrame>() as u128 * ring_frames as u128 * max_streams as u128
}

/// The machine's physical memory in bytes (`None` if the system does not say).
pub fn physical_memory() -> Option<u128> {
    // SAFETY: sysconf(3) only reads system constants.
    let (pages, page_size) = unsafe {
        (
            libc::sysconf(libc::_SC_PHYS_PAGES),
            libc::sysconf(libc::_SC_PAGESIZE),
        )
    };
    (pages > 0 && page_size > 0).then(|| pages as u128 * page_size as u128)
}

impl RingFrame {
    /// Copies a frame's header and values.
    pub fn from_frame(frame: &Frame) -> Self {
        let src = frame.values();
        let mut values = [0.0; MAX_VALUES];
        values[..src.len()].copy_from_slice(src);
        Self {
            sequence: frame.sequence(),
            capture_ns: frame.capture_ns(),
            flags: frame.flags(),
            n_values: src.len(),
            values,
        }
    }

    /// The values.
    pub fn values(&self) -> &[f32] {
        &self.values[..self.n_values]
    }

    /// The frame as a stage reads it.
    pub fn view(&self) -> crate::online::FrameView<'_> {
        crate::online::FrameView {
            sequence: self.sequence,
            capture_ns: self.capture_ns,
            values: self.values(),
        }
    }
}

/// Counters of one stream, shared by the ingest thread, its worker and the stats logger.
#[derive(Debug, Default)]
pub struct StreamCounters {
    /// Frames received for this stream (accepted + rejected).
    pub received: AtomicU64,
    /// Frames accepted into the ring.
    pub accepted: AtomicU64,
    /// Rejected frames by [`RejectReason`] (index = `RejectReason as usize`).
    pub rejected: [AtomicU64; N_REASONS],
    /// Accepted frames dropped unprocessed because the ring was full.
    pub dropped: AtomicU64,
    /// Accepted frames never processed because the stream failed before their turn.
    pub discarded: AtomicU64,
    /// Accepted frames whose capture time was earlier than the stream's previous one (each got
    /// that previous capture time instead).
    pub capture_backwards: AtomicU64,
    /// Frames the model worker has processed.
    pub processed: AtomicU64,
    /// The stage's totals as its worker last recorded them.
    pub stage: std::sync::Mutex<crate::online::StageStats>,
    /// Events handed to the publisher.
    pub events: AtomicU64,
    /// Model errors (the stream's worker logs each and keeps going).
    pub model_errors: AtomicU64,
    /// `RESUME` acks sent for the stream.
    pub resumes: AtomicU64,
    /// Frames lost in gaps the capture flagged ([`super::FRAME_GAP`]).
    pub lost: AtomicU64,
    /// Reliable frames the worker skipped because its restored checkpoint covers them.
    pub skipped: AtomicU64,
    /// Events decided again after a restart and not published twice (the journal had them).
    pub suppressed: AtomicU64,
    /// Journaled events of a previous life published at the stream's restart.
    pub journal_replayed: AtomicU64,
}

impl StreamCounters {
    /// Adds one rejection for `reason`.
    pub fn reject(&self, reason: RejectReason) {
        self.rejected[reason.index()].fetch_add(1, Ordering::Relaxed);
    }

    /// The rejection count for `reason`.
    pub fn rejected(&self, reason: RejectReason) -> u64 {
        self.rejected[reason.index()].load(Ordering::Relaxed)
    }
}

/// Everything the daemon keeps of one stream, in one place, shared between the ingest thread
/// and the model worker that drains it: what its frames must match (set by its first frame; the
/// ingest thread's), its ring, whether a worker has it scheduled, its counters, and the worker's
/// state `W` (the daemon's stage and event numbering; only the worker that drains the stream
/// locks it).
pub struct Stream<W = ()> {
    /// The stream id.
    pub id: u32,
    /// Values per frame (its first frame's).
    pub n_values: usize,
    /// The last accepted sequence number (the ingest thread's; meaningless until `any_accepted`).
    last_sequence: AtomicU64,
    /// Whether a frame was accepted yet.
    any_accepted: AtomicBool,
    /// The capture time of the last accepted frame (the ingest thread's).
    last_capture_ns: AtomicU64,
    /// When the ingest thread last received a frame of the stream (CLOCK_MONOTONIC ns).
    last_received_ns: AtomicU64,
    /// Set when the entry was made with a resume sidecar on disk (a checkpoint of an earlier
    /// life): until the stream's worker has judged the frames against the checkpoint it
    /// continues from ([`Stream::settle_resume`]), frames are accepted in order without the
    /// reliable rules.
    resume_pending: AtomicBool,
    /// The `next` of the last `RESUME` sent (the ingest thread's; [`super::ACK_NONE`] - 1:
    /// none yet) and when, ns.
    last_resume_next: AtomicU64,
    last_resume_ns: AtomicU64,
    /// Set by the stream's worker when its stage failed: its frames are rejected from then on.
    pub failed: AtomicBool,
    /// Set by the ingest thread when the stream has been idle for `daemon.stream_idle_s`, to
    /// the `last_received_ns` it saw (0 = no request): its worker releases it if no frame came
    /// since ([`Stream::take_release`]).
    releasing: AtomicU64,
    ring: Mutex<HeapRb<RingFrame>>,
    scheduled: AtomicBool,
    /// Its counters.
    pub counters: StreamCounters,
    /// The worker's state.
    pub work: Mutex<W>,
}

impl<W> std::fmt::Debug for Stream<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Stream")
            .field("id", &self.id)
            .field("pending", &self.pending())
            .finish_non_exhaustive()
    }
}

impl<W: Default> Stream<W> {
    fn new(id: u32, n_values: usize, ring_frames: usize, resume_pending: bool) -> Self {
        Self {
            id,
            n_values,
            last_sequence: AtomicU64::new(0),
            any_accepted: AtomicBool::new(false),
            last_capture_ns: AtomicU64::new(0),
            last_received_ns: AtomicU64::new(super::monotonic_ns().max(1)),
            resume_pending: AtomicBool::new(resume_pending),
            last_resume_next: AtomicU64::new(super::ACK_NONE - 1),
            last_resume_ns: AtomicU64::new(0),
            failed: AtomicBool::new(false),
            releasing: AtomicU64::new(0),
            ring: Mutex::new(HeapRb::new(ring_frames)),
            scheduled: AtomicBool::new(false),
            counters: StreamCounters::default(),
            work: Mutex::new(W::default()),
        }
    }
}

impl<W> Stream<W> {
    /// The last accepted sequence number, if any frame was accepted.
    pub fn last_accepted(&self) -> Option<FrameIndex> {
        self.any_accepted
            .load(Ordering::Acquire)
            .then(|| self.last_sequence.load(Ordering::Acquire))
    }

    /// Whether the stream waits for its worker to settle its resume ([`Stream::settle_resume`]).
    pub fn resume_pending(&self) -> bool {
        self.resume_pending.load(Ordering::Acquire)
    }

    /// Called by the stream's worker, with the registry locked (so no frame comes in meanwhile),
    /// once its stage exists: `covered` is the last frame of the checkpoint it continues from
    /// (`None`: it starts afresh). Judges the frames accepted while the resume was pending:
    /// - a reliable first frame after `covered + 1` not flagged [`FRAME_GAP`](super::FRAME_GAP)
    ///   (the frames between are missing), or with nothing covered a reliable first frame not
    ///   flagged as starting a gap: every frame waiting is dropped (counted `skipped`), the
    ///   stream's last accepted frame becomes `covered`, and the `RESUME` to send is returned
    ///   (`Some(next)`);
    /// - otherwise the frames stay (those `covered` already are skipped by the worker) and,
    ///   with no frame after `covered` yet, the stream continues from `covered`.
    pub fn settle_resume(&self, covered: Option<FrameIndex>) -> Option<Option<FrameIndex>> {
        if !self.resume_pending.swap(false, Ordering::AcqRel) {
            return None;
        }
        let mut ring = self.ring();
        let front = ring
            .iter()
            .find(|f| covered.is_none_or(|c| f.sequence > c))
            .map(|f| (f.sequence, f.flags));
        let starts_gap = |flags: u32| flags & super::FRAME_GAP != 0;
        let reliable = |flags: u32| flags & super::FRAME_RELIABLE != 0;
        let asks = match (covered, front) {
            (Some(c), Some((seq, flags)))
                if reliable(flags) && !starts_gap(flags) && seq > c.saturating_add(1) =>
            {
                Some(c.checked_add(1))
            }
            (None, Some((_, flags))) if reliable(flags) && !starts_gap(flags) => Some(None),
            _ => None,
        };
        match (asks, covered, front) {
            (Some(_), _, _) => {
                let n = ring.occupied_len() as u64;
                ring.clear();
                self.counters.skipped.fetch_add(n, Ordering::Relaxed);
                // The frames sent again are older than those dropped: their capture times
                // stand as sent.
                self.last_capture_ns.store(0, Ordering::Release);
                // The RESUME the worker sends counts for the ingest thread's rate limit.
                let next = asks.flatten().unwrap_or(super::ACK_NONE);
                self.last_resume_next.store(next, Ordering::Relaxed);
                self.last_resume_ns
                    .store(super::monotonic_ns(), Ordering::Relaxed);
                match covered {
                    Some(c) => self.set_last_accepted(c),
                    None => self.any_accepted.store(false, Ordering::Release),
                }
            }
            (None, Some(c), None) => {
                let last = self.last_accepted().map_or(c, |l| l.max(c));
                self.set_last_accepted(last);
            }
            _ => {}
        }
        asks
    }

    fn set_last_accepted(&self, sequence: FrameIndex) {
        self.last_sequence.store(sequence, Ordering::Release);
        self.any_accepted.store(true, Ordering::Release);
    }

    fn ring(&self) -> MutexGuard<'_, HeapRb<RingFrame>> {
        // A panic while holding the lock leaves the ring itself consistent; keep serving.
        crate::lock(&self.ring)
    }

    /// Moves up to `max` frames from the ring into `out` (oldest first); returns how many.
    pub fn pop_into(&self, out: &mut Vec<RingFrame>, max: usize) -> usize {
        let mut ring = self.ring();
        let mut n = 0;
        while n < max {
            match ring.try_pop() {
                Some(f) => {
                    out.push(f);
                    n += 1;
                }
                None => break,
            }
        }
        n
    }

    /// Frames waiting in the ring.
    pub fn pending(&self) -> usize {
        self.ring().occupied_len()
    }

    /// Called by the worker after draining: true if the ingest thread asked for the stream to
    /// be released (it was idle for `daemon.stream_idle_s`) and no frame was received since it
    /// asked; the request is cleared either way.
    pub fn take_release(&self) -> bool {
        let asked_at = self.releasing.swap(0, Ordering::SeqCst);
        asked_at != 0 && self.last_received_ns.load(Ordering::SeqCst) == asked_at
    }

    /// Called by the worker after draining: true if it must keep going (frames arrived, or a
    /// release was asked for, and nobody else scheduled the stream), false if it may stop.
    pub fn reschedule_after_drain(&self) -> bool {
        self.scheduled.store(false, Ordering::SeqCst);
        (self.pending() > 0 || self.releasing.load(Ordering::SeqCst) != 0)
            && !self.scheduled.swap(true, Ordering::SeqCst)
    }
}

/// All streams by id: the one map of the daemon's per-stream state, shared with the workers'
/// shutdown and the stats logger (only the ingest thread inserts).
pub type Registry<W = ()> = Arc<Mutex<BTreeMap<u32, Arc<Stream<W>>>>>;

/// The ingest state: validation, rings, scheduling of the stream's worker.
pub struct Ingest<W = ()> {
    max_streams: usize,
    ring_frames: usize,
    registry: Registry<W>,
    work: Sender<Arc<Stream<W>>>,
    /// Rejections of frames that belong to no served stream (too many streams, malformed).
    pub orphan: Arc<StreamCounters>,
    /// Times the frames subscriber could not connect to a publisher (see [`run`]).
    pub connection_failures: Arc<AtomicU64>,
    warned: [bool; N_REASONS],
    warned_lost: bool,
    latency: Option<Arc<crate::latency::SharedLatency>>,
    /// Where `RESUME` acks go, and the daemon's epoch.
    acks: Option<(Sender<Outbound>, u64)>,
    /// `daemon.state_dir`, for the streams' resume sidecars.
    state_dir: Option<std::path::PathBuf>,
    /// [`RESUME_INTERVAL`] (longer in tests, so no timing enters them).
    resume_interval: Duration,
}

impl<W: Default> Ingest<W> {
    /// Empty state; scheduled streams are sent on `work`.
    pub fn new(
        max_streams: usize,
        ring_frames: usize,
        registry: Registry<W>,
        work: Sender<Arc<Stream<W>>>,
    ) -> Self {
        Self {
            max_streams,
            ring_frames,
            registry,
            work,
            orphan: Arc::new(StreamCounters::default()),
            connection_failures: Arc::new(AtomicU64::new(0)),
            warned: [false; N_REASONS],
            warned_lost: false,
            latency: None,
            acks: None,
            state_dir: None,
            resume_interval: RESUME_INTERVAL,
        }
    }

    /// Sends `RESUME` acks of daemon life `epoch` on `tx` (for the publisher thread).
    pub fn with_acks(mut self, tx: Sender<Outbound>, epoch: u64) -> Self {
        self.acks = Some((tx, epoch));
        self
    }

    /// Repeats a `RESUME` naming the same frame only after `interval` (default
    /// [`RESUME_INTERVAL`]).
    pub fn with_resume_interval(mut self, interval: Duration) -> Self {
        self.resume_interval = interval;
        self
    }

    /// Reads each new stream's resume sidecar in `state_dir` ([`read_resume_point`]).
    pub fn with_state_dir(mut self, state_dir: Option<std::path::PathBuf>) -> Self {
        self.state_dir = state_dir;
        self
    }

    /// Records, for every accepted frame, the time from its capture timestamp to its push into
    /// the ring (`daemon.latency_stats`).
    pub fn with_latency(mut self, latency: Arc<crate::latency::SharedLatency>) -> Self {
        self.latency = Some(latency);
        self
    }

    /// Allows one more WARN per reason (called every stats interval).
    pub fn rearm_warnings(&mut self) {
        self.warned = [false; N_REASONS];
        self.warned_lost = false;
    }

    /// Sends `RESUME{next}` for `stream` unless the last one named the same frame less than
    /// [`RESUME_INTERVAL`] ago.
    fn resume(&self, stream: &Stream<W>, next: Option<FrameIndex>) {
        let Some((_, epoch)) = &self.acks else {
            return;
        };
        let ack = FrameAck::resume(stream.id, *epoch, next);
        if self.rate_limited(stream, next.unwrap_or(super::ACK_NONE), ack) {
            stream.counters.resumes.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Sends `FAILED` for a frame of a failed `stream` (so a reliable capture forgets it and
    /// learns why), rate-limited as [`Ingest::resume`] is.
    fn failed(&self, stream: &Stream<W>, sequence: FrameIndex) {
        let Some((_, epoch)) = &self.acks else {
            return;
        };
        // A code no RESUME uses: the frame sequence with the top bit set.
        let code = sequence | 1 << 63;
        self.rate_limited(stream, code, FrameAck::failed(stream.id, *epoch, sequence));
    }

    /// Sends `ack` unless the last rate-limited ack of `stream` had the same `code` less than
    /// the resume interval ago; whether it was sent.
    fn rate_limited(&self, stream: &Stream<W>, code: u64, ack: FrameAck) -> bool {
        let Some((tx, _)) = &self.acks else {
            return false;
        };
        let now = super::monotonic_ns();
        let last = stream.last_resume_next.load(Ordering::Relaxed);
        let at = stream.last_resume_ns.load(Ordering::Relaxed);
        let interval = u64::try_from(self.resume_interval.as_nanos()).unwrap_or(u64::MAX);
        if last == code && now.saturating_sub(at) < interval {
            return false;
        }
        stream.last_resume_next.store(code, Ordering::Relaxed);
        stream.last_resume_ns.store(now, Ordering::Relaxed);
        let _ = tx.send(Outbound::Ack(ack));
        true
    }

    fn warn(&mut self, reason: RejectReason, stream: u32, sequence: FrameIndex, detail: &str) {
        if !std::mem::replace(&mut self.warned[reason.index()], true) {
            tracing::warn!(
                stream,
                sequence,
                reason = reason.name(),
                "frame rejected: {detail} (further {} rejections this interval are only counted)",
                reason.name()
            );
        }
    }

    /// The first non-finite value of `frame`, as a rejection.
    fn non_finite(&self, frame: &Frame) -> Option<(RejectReason, String)> {
        frame.values().iter().position(|v| !v.is_finite()).map(|i| {
            (
                RejectReason::NonFinite,
                format!("value {i} is {}", frame.values()[i]),
            )
        })
    }

    /// Validates one received frame and queues it for its stream's worker; `Err` names why it
    /// was rejected (already counted and, once per interval, logged). The registry stays locked
    /// until the frame is in its stream's ring, so a worker releasing the stream
    /// ([`Ingest::release_idle`]) never removes it with a frame on the way in.
    pub fn accept(&mut self, frame: &Frame) -> Result<(), RejectReason> {
        let (id, seq) = (frame.stream_id(), frame.sequence());
        let registry = self.registry.clone();
        let mut streams = crate::lock(&registry);
        let known = streams.get(&id).cloned();
        if let Err(e) = frame.check() {
            match known {
                Some(s) => {
                    s.counters.received.fetch_add(1, Ordering::Relaxed);
                    s.counters.reject(RejectReason::Malformed);
                }
                None => self.orphan.reject(RejectReason::Malformed),
            }
            drop(streams);
            self.warn(RejectReason::Malformed, id, seq, &e.to_string());
            return Err(RejectReason::Malformed);
        }
        let stream = match known {
            Some(s) => s,
            None => {
                if streams.len() >= self.max_streams {
                    drop(streams);
                    self.orphan.reject(RejectReason::TooManyStreams);
                    let detail =
                        format!("already serving daemon.max_streams = {}", self.max_streams);
                    self.warn(RejectReason::TooManyStreams, id, seq, &detail);
                    return Err(RejectReason::TooManyStreams);
                }
                let resume_from = self
                    .state_dir
                    .as_deref()
                    .and_then(|dir| read_resume_point(dir, id));
                let stream = Arc::new(Stream::new(
                    id,
                    frame.n_values(),
                    self.ring_frames,
                    resume_from.is_some(),
                ));
                streams.insert(id, stream.clone());
                tracing::info!(
                    stream = id,
                    n_values = frame.n_values(),
                    resume_from,
                    "new stream"
                );
                stream
            }
        };
        stream.counters.received.fetch_add(1, Ordering::Relaxed);
        // Never 0, which means "no release asked" in `releasing`.
        stream
            .last_received_ns
            .store(super::monotonic_ns().max(1), Ordering::SeqCst);
        let last = stream.last_accepted();
        let reliable = frame.is_reliable();
        let mut lost = 0;
        let rejection = if stream.failed.load(Ordering::Relaxed) {
            Some((
                RejectReason::StreamFailed,
                "the stream failed and is no longer processed".to_string(),
            ))
        } else if frame.n_values() != stream.n_values {
            Some((
                RejectReason::Width,
                format!(
                    "{} values, the stream has {}",
                    frame.n_values(),
                    stream.n_values
                ),
            ))
        } else if reliable && !stream.resume_pending() {
            // The last frame the daemon holds: accepted in this life, or covered by the
            // checkpoint the stream continues from (set when its worker settled the resume).
            match last {
                Some(held) if seq <= held => {
                    drop(streams);
                    stream.counters.reject(RejectReason::Duplicate);
                    self.resume(&stream, held.checked_add(1));
                    return Err(RejectReason::Duplicate);
                }
                Some(held) if seq - held > 1 && !frame.accepts_gap() => {
                    drop(streams);
                    stream.counters.reject(RejectReason::Gap);
                    self.resume(&stream, Some(held + 1));
                    return Err(RejectReason::Gap);
                }
                None if !frame.accepts_gap() => {
                    drop(streams);
                    stream.counters.reject(RejectReason::Gap);
                    self.resume(&stream, None);
                    return Err(RejectReason::Gap);
                }
                Some(held) => {
                    lost = seq - held - 1;
                    None
                }
                None => None,
            }
            .or_else(|| self.non_finite(frame))
        } else if let Some(last) = last.filter(|&last| seq <= last) {
            Some((
                RejectReason::Backwards,
                format!("sequence {seq} after {last}"),
            ))
        } else {
            self.non_finite(frame)
        };
        if let Some((reason, detail)) = rejection {
            drop(streams);
            stream.counters.reject(reason);
            self.warn(reason, id, seq, &detail);
            if reason == RejectReason::StreamFailed && reliable {
                self.failed(&stream, seq);
            }
            return Err(reason);
        }
        let mut ring_frame = RingFrame::from_frame(frame);
        let last_capture = stream.last_capture_ns.load(Ordering::Relaxed);
        if last.is_some() && ring_frame.capture_ns < last_capture {
            // Capture times are the events' times: they must not run backwards.
            stream
                .counters
                .capture_backwards
                .fetch_add(1, Ordering::Relaxed);
            ring_frame.capture_ns = last_capture;
        }
        if lost > 0 {
            stream.counters.lost.fetch_add(lost, Ordering::Relaxed);
            if !std::mem::replace(&mut self.warned_lost, true) {
                tracing::warn!(
                    stream = id,
                    sequence = seq,
                    lost,
                    "frames lost: the capture could no longer re-send them (further losses this \
                     interval are only counted)"
                );
            }
        }
        // Only this thread writes them; the worker reads them for its acks.
        stream.last_sequence.store(seq, Ordering::Release);
        stream
            .last_capture_ns
            .store(ring_frame.capture_ns, Ordering::Relaxed);
        stream.any_accepted.store(true, Ordering::Release);
        stream.counters.accepted.fetch_add(1, Ordering::Relaxed);
        if stream.ring().push_overwrite(ring_frame).is_some() {
            stream.counters.dropped.fetch_add(1, Ordering::Relaxed);
        }
        drop(streams);
        if let Some(l) = &self.latency {
            l.record_ns(super::monotonic_ns().saturating_sub(frame.capture_ns()));
        }
        if !stream.scheduled.swap(true, Ordering::SeqCst) {
            // The pool is gone only during shutdown, after ingest stopped: nothing to do then.
            let _ = self.work.send(stream);
        }
        Ok(())
    }

    /// Asks the worker pool to release every stream that received no frame for `idle`
    /// (`daemon.stream_idle_s`): its worker finishes its stage, checkpoints it and removes it
    /// from the registry (see `daemon::worker`), so a later frame of its id starts a new entry,
    /// continued from the checkpoint. Returns how many streams were handed over.
    pub fn release_idle(&mut self, idle: Duration) -> usize {
        let now = super::monotonic_ns();
        let idle_ns = u64::try_from(idle.as_nanos()).unwrap_or(u64::MAX);
        let streams: Vec<Arc<Stream<W>>> = crate::lock(&self.registry)
            .values()
            .filter(|s| {
                now.saturating_sub(s.last_received_ns.load(Ordering::SeqCst)) >= idle_ns
                    && s.releasing.load(Ordering::SeqCst) == 0
            })
            .cloned()
            .collect();
        for stream in &streams {
            let seen = stream.last_received_ns.load(Ordering::SeqCst);
            stream.releasing.store(seen, Ordering::SeqCst);
            if !stream.scheduled.swap(true, Ordering::SeqCst) {
                let _ = self.work.send(stream.clone());
            }
        }
        streams.len()
    }
}

/// The first wait before the frames subscriber is made again after it could not connect to a
/// publisher; doubled after every attempt that fails too, up to [`RECONNECT_MAX`].
pub const RECONNECT_FIRST: Duration = Duration::from_secs(1);

/// The longest wait between two attempts to reconnect the frames subscriber.
pub const RECONNECT_MAX: Duration = Duration::from_secs(60);

/// Runs the ingest loop on this thread until SIGINT/SIGTERM: sleeps in a WaitSet on the frames
/// listener and a `tick` interval, drains the subscriber into `ingest` on each wake-up, and calls
/// `on_tick` every `tick`. With `idle` (`daemon.stream_idle_s`), streams idle that long are
/// released ([`Ingest::release_idle`], checked every quarter of it). `on_ready` runs once the
/// ports exist (before any wait).
///
/// A publisher the subscriber cannot connect to (its data segment cannot be opened, or its
/// creator did not finish it within iceoryx2's `creation_timeout`) would otherwise be left
/// unconnected until the set of publishers changes, its frames never read. Each such failure is
/// counted ([`Ingest::connection_failures`]) and logged, and after a wait ([`RECONNECT_FIRST`],
/// checked every [`RECONNECT_FIRST`], doubling to [`RECONNECT_MAX`] while attempts fail) a new
/// subscriber is made, which connects to every publisher as it is created; the old one is
/// drained before it is dropped (a frame both received is rejected by its sequence number).
pub fn run<W: Default>(
    node: &Node<Svc>,
    service: &str,
    ingest: &mut Ingest<W>,
    tick: Duration,
    idle: Option<Duration>,
    on_ready: impl FnOnce(),
    mut on_tick: impl FnMut(&mut Ingest<W>),
) -> Result<(), IpcError> {
    let failures = ingest.connection_failures.clone();
    let connect = || {
        let failures = failures.clone();
        ports::frames_service(node, service)?
            .subscriber_builder()
            .buffer_size(ports::FRAMES_BUFFER)
            .set_degradation_handler(
                move |_: iceoryx2::port::DegradationCause,
                      info: &iceoryx2::port::DegradationInfo| {
                    failures.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!(
                        publisher = %format!("{:032x}", info.sender_port_id),
                        "could not connect to a frames publisher: its frames are not received \
                         until the subscriber reconnects"
                    );
                    iceoryx2::port::DegradationAction::Ignore
                },
            )
            .create()
            .map_err(|e| IpcError::iceoryx("create frames subscriber", e))
    };
    let subscriber = std::cell::RefCell::new(connect()?);
    // Failures already answered by a new subscriber, and when the next attempt may be made.
    let mut answered = 0;
    let mut backoff = RECONNECT_FIRST;
    let mut next_attempt = std::time::Instant::now() + backoff;
    let listener = ports::wake_service(node, service)?
        .listener_builder()
        .create()
        .map_err(|e| IpcError::iceoryx("create frames listener", e))?;
    let waitset = WaitSetBuilder::new()
        .create::<Svc>()
        .map_err(|e| IpcError::iceoryx("create waitset", e))?;
    let on_frames = waitset
        .attach_notification(&listener)
        .map_err(|e| IpcError::iceoryx("attach frames listener", e))?;
    let on_interval = waitset
        .attach_interval(tick)
        .map_err(|e| IpcError::iceoryx("attach stats interval", e))?;
    let on_reconnect_check = waitset
        .attach_interval(RECONNECT_FIRST)
        .map_err(|e| IpcError::iceoryx("attach reconnect interval", e))?;
    let on_idle_check = match idle {
        None => None,
        Some(idle) => Some(
            waitset
                .attach_interval(idle / 4)
                .map_err(|e| IpcError::iceoryx("attach idle stream interval", e))?,
        ),
    };
    let mut failure = None;
    let drain = |ingest: &mut Ingest<W>| -> Result<(), IpcError> {
        let subscriber = subscriber.borrow();
        while let Some(sample) = subscriber
            .receive()
            .map_err(|e| IpcError::iceoryx("receive frames", e))?
        {
            let _ = ingest.accept(sample.payload());
        }
        Ok(())
    };
    // A new subscriber if a connection failed since the last one was made and the wait is
    // over (see above).
    let mut reconnect = |ingest: &mut Ingest<W>| -> Result<(), IpcError> {
        let seen = failures.load(Ordering::Relaxed);
        let now = std::time::Instant::now();
        if seen == answered || now < next_attempt {
            return Ok(());
        }
        let connected = match connect() {
            Ok(fresh) => {
                drain(ingest)?;
                let _old = subscriber.replace(fresh);
                // Failures of the new subscriber's own connections ask for the next attempt.
                answered = seen;
                failures.load(Ordering::Relaxed) == seen
            }
            Err(e) => {
                // The old subscriber goes on serving the publishers it has; tried again later.
                tracing::warn!(error = %e, "could not make a new frames subscriber");
                false
            }
        };
        if connected {
            tracing::warn!("the frames subscriber reconnected to every publisher");
            backoff = RECONNECT_FIRST;
        } else {
            backoff = (2 * backoff).min(RECONNECT_MAX);
        }
        next_attempt = now + backoff;
        Ok(())
    };
    drain(ingest)?;
    on_ready();
    let mut on_wake = |id: WaitSetAttachmentId<Svc>| {
        if id.has_event_from(&on_frames) {
            if let Err(e) = listener.try_wait(|_| {}) {
                failure = Some(IpcError::iceoryx("consume frame notifications", e));
                return CallbackProgression::Stop;
            }
            if let Err(e) = drain(ingest) {
                failure = Some(e);
                return CallbackProgression::Stop;
            }
        } else if id.has_event_from(&on_interval) {
            // Frames may also arrive from a publisher that never notifies.
            if let Err(e) = drain(ingest) {
                failure = Some(e);
                return CallbackProgression::Stop;
            }
            on_tick(ingest);
        } else if id.has_event_from(&on_reconnect_check) {
            if let Err(e) = reconnect(ingest) {
                failure = Some(e);
                return CallbackProgression::Stop;
            }
        } else if let (Some(check), Some(idle)) = (&on_idle_check, idle)
            && id.has_event_from(check)
        {
            if let Err(e) = drain(ingest) {
                failure = Some(e);
                return CallbackProgression::Stop;
            }
            let n = ingest.release_idle(idle);
            if n > 0 {
                tracing::debug!(streams = n, "idle streams handed over for release");
            }
        }
        CallbackProgression::Continue
    };
    loop {
        let result = waitset
            .wait_and_process(&mut on_wake)
            .map_err(|e| IpcError::iceoryx("wait for frames", e))?;
        match result {
            // SIGINT or SIGTERM (iceoryx2's handler reports both as a termination request).
            WaitSetRunResult::TerminationRequest => break,
            // A wait interrupted by some other signal: wait again (a pending termination
            // request is reported by the next call at once).
            WaitSetRunResult::Interrupt | WaitSetRunResult::AllEventsHandled => {}
            WaitSetRunResult::StopRequest => break,
        }
    }
    if let Some(e) = failure {
        return Err(e);
    }
    // Frames that arrived with the signal are still processed.
    drain(ingest)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ingest(
        max_streams: usize,
        ring: usize,
    ) -> (Ingest, crossbeam_channel::Receiver<Arc<Stream>>) {
        let (tx, rx) = crossbeam_channel::unbounded();
        (Ingest::new(max_streams, ring, Registry::default(), tx), rx)
    }

    fn frame(stream: u32, seq: FrameIndex, values: &[f32]) -> Frame {
        Frame::new(stream, seq, seq * 1000, values).unwrap()
    }

    #[test]
    fn bad_frames_are_rejected_by_reason_and_good_ones_continue() {
        let (mut ing, rx) = ingest(4, 16);
        assert_eq!(ing.accept(&frame(0, 0, &[1.0, 2.0])), Ok(()));
        assert_eq!(
            ing.accept(&frame(0, 1, &[f32::NAN, 2.0])),
            Err(RejectReason::NonFinite)
        );
        assert_eq!(
            ing.accept(&frame(0, 2, &[f32::INFINITY, 2.0])),
            Err(RejectReason::NonFinite)
        );
        assert_eq!(
            ing.accept(&frame(0, 3, &[1.0, 2.0, 3.0])),
            Err(RejectReason::Width)
        );
        assert_eq!(ing.accept(&frame(0, 5, &[1.0, 2.0])), Ok(()));
        assert_eq!(
            ing.accept(&frame(0, 4, &[1.0, 2.0])),
            Err(RejectReason::Backwards)
        );
        assert_eq!(
            ing.accept(&frame(0, 5, &[1.0, 2.0])),
            Err(RejectReason::Backwards)
        );
        assert_eq!(ing.accept(&frame(0, 6, &[3.0, 4.0])), Ok(()));
        let s = rx.try_recv().unwrap();
        assert!(rx.try_recv().is_err(), "scheduled once while pending");
        let c = &s.counters;
        assert_eq!(c.received.load(Ordering::Relaxed), 8);
        assert_eq!(c.accepted.load(Ordering::Relaxed), 3);
        assert_eq!(c.rejected(RejectReason::NonFinite), 2);
        assert_eq!(c.rejected(RejectReason::Width), 1);
        assert_eq!(c.rejected(RejectReason::Backwards), 2);
        let mut out = Vec::new();
        assert_eq!(s.pop_into(&mut out, 100), 3);
        let seqs: Vec<FrameIndex> = out.iter().map(|f| f.sequence).collect();
        assert_eq!(seqs, [0, 5, 6]);
        assert_eq!(out[2].values(), &[3.0, 4.0]);
    }

    #[test]
    fn the_largest_sequence_number_once_accepted_is_never_accepted_again() {
        let (mut ing, _rx) = ingest(1, 4);
        let at = |seq| Frame::new(0, seq, 0, &[1.0]).unwrap();
        assert_eq!(ing.accept(&at(u64::MAX - 1)), Ok(()));
        assert_eq!(ing.accept(&at(u64::MAX)), Ok(()));
        assert_eq!(ing.accept(&at(u64::MAX)), Err(RejectReason::Backwards));
    }

    #[test]
    fn a_stream_is_one_registry_entry_shared_with_its_worker() {
        // The worker receives the registry's own entry (counters, ring and its work state in
        // one place), and a stream's width is its first frame's.
        let (tx, rx) = crossbeam_channel::unbounded();
        let registry: Registry<Vec<u32>> = Registry::default();
        let mut ing = Ingest::new(4, 16, registry.clone(), tx);
        assert_eq!(ing.accept(&frame(3, 0, &[1.0])), Ok(()));
        assert_eq!(ing.accept(&frame(5, 0, &[1.0, 2.0])), Ok(()));
        let (a, b) = (rx.try_recv().unwrap(), rx.try_recv().unwrap());
        let streams = registry.lock().unwrap();
        assert!(Arc::ptr_eq(&a, &streams[&3]) && Arc::ptr_eq(&b, &streams[&5]));
        assert_eq!((a.n_values, b.n_values), (1, 2));
        a.work.lock().unwrap().push(7);
        assert_eq!(*streams[&3].work.lock().unwrap(), [7]);
    }

    #[test]
    fn capture_times_never_run_backwards_within_a_stream() {
        let (mut ing, _rx) = ingest(2, 16);
        let at = |stream, seq, ns| Frame::new(stream, seq, ns, &[1.0]).unwrap();
        for (seq, ns) in [(0, 1000), (1, 2000), (2, 500), (3, 2500), (4, 2400)] {
            ing.accept(&at(0, seq, ns)).unwrap();
        }
        // Another stream has its own clock.
        ing.accept(&at(1, 0, 10)).unwrap();
        let streams = ing.registry.lock().unwrap().clone();
        let mut out = Vec::new();
        streams[&0].pop_into(&mut out, 10);
        let times: Vec<u64> = out.iter().map(|f| f.capture_ns).collect();
        assert_eq!(times, [1000, 2000, 2000, 2500, 2500]);
        let c = &streams[&0].counters;
        assert_eq!(c.capture_backwards.load(Ordering::Relaxed), 2);
        assert_eq!(c.accepted.load(Ordering::Relaxed), 5);
        let c = &streams[&1].counters;
        assert_eq!(c.capture_backwards.load(Ordering::Relaxed), 0);
    }

    #[test]
    fn a_failed_streams_frames_are_rejected_and_the_others_accepted() {
        let (mut ing, _rx) = ingest(2, 16);
        ing.accept(&frame(0, 0, &[1.0])).unwrap();
        ing.accept(&frame(1, 0, &[1.0])).unwrap();
        let s0 = ing.registry.lock().unwrap()[&0].clone();
        s0.failed.store(true, Ordering::SeqCst);
        assert_eq!(
            ing.accept(&frame(0, 1, &[1.0])),
            Err(RejectReason::StreamFailed)
        );
        assert_eq!(ing.accept(&frame(1, 1, &[1.0])), Ok(()));
        assert_eq!(s0.counters.rejected(RejectReason::StreamFailed), 1);
        assert_eq!(s0.counters.received.load(Ordering::Relaxed), 2);
    }

    #[test]
    fn an_idle_stream_is_handed_to_its_worker_once_to_be_released() {
        let (mut ing, rx) = ingest(2, 16);
        ing.accept(&frame(0, 0, &[1.0])).unwrap();
        let s = rx.try_recv().unwrap();
        let mut out = Vec::new();
        s.pop_into(&mut out, 10);
        assert!(!s.reschedule_after_drain());
        // Not idle for an hour yet.
        assert_eq!(ing.release_idle(Duration::from_secs(3600)), 0);
        assert!(rx.try_recv().is_err());
        assert_eq!(ing.release_idle(Duration::ZERO), 1);
        let job = rx.try_recv().unwrap();
        assert!(Arc::ptr_eq(&job, &s));
        // Asked once until its worker takes the request.
        assert_eq!(ing.release_idle(Duration::ZERO), 0);
        assert!(s.take_release());
        assert!(!s.take_release());
    }

    #[test]
    fn a_release_asked_while_the_worker_drains_is_kept_and_one_a_frame_overtook_is_dropped() {
        let (mut ing, rx) = ingest(2, 16);
        ing.accept(&frame(0, 0, &[1.0])).unwrap();
        let s = rx.try_recv().unwrap();
        let mut out = Vec::new();
        s.pop_into(&mut out, 10);
        // The worker found no request; then the ingest thread asks while the stream is still
        // scheduled (no job sent): the worker must not stop with the request pending.
        assert!(!s.take_release());
        assert_eq!(ing.release_idle(Duration::ZERO), 1);
        assert!(rx.try_recv().is_err(), "the stream was still scheduled");
        assert!(
            s.reschedule_after_drain(),
            "a pending release keeps the worker going"
        );
        assert!(s.take_release());
        assert!(!s.reschedule_after_drain());
        // Asked, but a frame arrives before the worker takes the request: the stream is active,
        // so the request lapses.
        assert_eq!(ing.release_idle(Duration::ZERO), 1);
        let _job = rx.try_recv().unwrap();
        // The clock must move for the frame's receipt to differ from the request's.
        let asked = s.releasing.load(Ordering::SeqCst);
        while super::super::monotonic_ns() <= asked {
            std::hint::spin_loop();
        }
        ing.accept(&frame(0, 1, &[1.0])).unwrap();
        s.pop_into(&mut out, 10);
        assert!(!s.take_release(), "a frame came after the request");
        assert_eq!(s.releasing.load(Ordering::SeqCst), 0);
    }

    #[test]
    fn ring_overflow_drops_the_oldest_and_counts() {
        let (mut ing, _rx) = ingest(1, 3);
        for seq in 0..5 {
            ing.accept(&frame(7, seq, &[seq as f32])).unwrap();
        }
        let s = ing.registry.lock().unwrap()[&7].clone();
        assert_eq!(s.counters.dropped.load(Ordering::Relaxed), 2);
        let mut out = Vec::new();
        s.pop_into(&mut out, 10);
        let seqs: Vec<FrameIndex> = out.iter().map(|f| f.sequence).collect();
        assert_eq!(seqs, [2, 3, 4]);
    }

    #[test]
    fn streams_beyond_the_cap_and_malformed_frames_are_counted_as_orphans() {
        let (mut ing, _rx) = ingest(1, 4);
        ing.accept(&frame(0, 0, &[1.0])).unwrap();
        assert_eq!(
            ing.accept(&frame(1, 0, &[1.0])),
            Err(RejectReason::TooManyStreams)
        );
        assert_eq!(ing.orphan.rejected(RejectReason::TooManyStreams), 1);
        assert_eq!(ing.registry.lock().unwrap().len(), 1);
    }

    #[test]
    fn rescheduling_after_drain_sees_frames_that_arrived_meanwhile() {
        let (mut ing, rx) = ingest(1, 4);
        ing.accept(&frame(0, 0, &[1.0])).unwrap();
        let s = rx.try_recv().unwrap();
        let mut out = Vec::new();
        s.pop_into(&mut out, 10);
        // A frame arrives while the worker is busy: no second job, the worker must continue.
        ing.accept(&frame(0, 1, &[1.0])).unwrap();
        assert!(rx.try_recv().is_err());
        assert!(s.reschedule_after_drain());
        s.pop_into(&mut out, 10);
        assert!(!s.reschedule_after_drain());
        // Now idle: the next frame schedules a new job.
        ing.accept(&frame(0, 2, &[1.0])).unwrap();
        assert!(rx.try_recv().is_ok());
    }

    fn reliable(stream: u32, seq: FrameIndex, flags: u32) -> Frame {
        Frame::with_flags(
            stream,
            seq,
            seq,
            &[1.0],
            super::super::FRAME_RELIABLE | flags,
        )
        .unwrap()
    }

    /// The `next` of every RESUME ack sent so far.
    fn resumes(rx: &crossbeam_channel::Receiver<Outbound>) -> Vec<Option<FrameIndex>> {
        rx.try_iter()
            .map(|o| match o {
                Outbound::Ack(a) if a.is_resume() => a.next(),
                other => panic!("{other:?}"),
            })
            .collect()
    }

    #[test]
    fn reliable_duplicates_and_gaps_are_rejected_and_answered_with_one_resume() {
        let (mut ing, _rx) = ingest(2, 64);
        let (tx, acks) = crossbeam_channel::unbounded();
        ing = ing.with_acks(tx, 9);
        ing.resume_interval = Duration::from_secs(3600);
        use super::super::FRAME_GAP;
        // A stream the daemon holds nothing of starts at a frame flagged GAP only.
        assert_eq!(ing.accept(&reliable(0, 5, 0)), Err(RejectReason::Gap));
        assert_eq!(resumes(&acks), [None]);
        assert_eq!(ing.accept(&reliable(0, 5, FRAME_GAP)), Ok(()));
        assert_eq!(ing.accept(&reliable(0, 6, 0)), Ok(()));
        // Re-sent frames are duplicates (not backwards), a frame ahead is a gap; the RESUMEs
        // name frame 7 once within the rate limit.
        for seq in [3, 6, 5] {
            assert_eq!(
                ing.accept(&reliable(0, seq, 0)),
                Err(RejectReason::Duplicate)
            );
        }
        assert_eq!(ing.accept(&reliable(0, 9, 0)), Err(RejectReason::Gap));
        assert_eq!(ing.accept(&reliable(0, 10, 0)), Err(RejectReason::Gap));
        assert_eq!(resumes(&acks), [Some(7)]);
        assert_eq!(ing.accept(&reliable(0, 7, 0)), Ok(()));
        // A gap the capture flags is accepted and its frames counted lost.
        assert_eq!(ing.accept(&reliable(0, 12, FRAME_GAP)), Ok(()));
        // A GAP flag does not make a duplicate acceptable.
        assert_eq!(
            ing.accept(&reliable(0, 12, FRAME_GAP)),
            Err(RejectReason::Duplicate)
        );
        assert_eq!(resumes(&acks), [Some(13)]);
        let s = ing.registry.lock().unwrap()[&0].clone();
        let c = &s.counters;
        assert_eq!(c.rejected(RejectReason::Duplicate), 4);
        assert_eq!(c.rejected(RejectReason::Gap), 3);
        assert_eq!(c.rejected(RejectReason::Backwards), 0);
        assert_eq!(c.lost.load(Ordering::Relaxed), 4);
        assert_eq!(c.resumes.load(Ordering::Relaxed), 3);
        let mut out = Vec::new();
        s.pop_into(&mut out, 100);
        let seqs: Vec<FrameIndex> = out.iter().map(|f| f.sequence).collect();
        assert_eq!(seqs, [5, 6, 7, 12]);
        // Unreliable frames of another stream keep the old rules: any first frame, gaps.
        assert_eq!(ing.accept(&frame(1, 40, &[1.0])), Ok(()));
        assert_eq!(ing.accept(&frame(1, 50, &[1.0])), Ok(()));
        assert_eq!(
            ing.accept(&frame(1, 50, &[1.0])),
            Err(RejectReason::Backwards)
        );
        assert!(resumes(&acks).is_empty());
    }

    #[test]
    fn a_new_stream_with_a_checkpoint_is_judged_against_it_once_its_worker_settles_it() {
        // A stream first seen with a resume sidecar accepts frames in order until its worker
        // has restored the checkpoint and knows what it covers (the sidecar alone may belong to
        // a checkpoint the worker then refuses).
        let dir = tempfile::tempdir().unwrap();
        let ids = [3, 4, 5, 6];
        for id in ids {
            std::fs::write(resume_path(dir.path(), id), "99\n").unwrap();
        }
        let (ing, _rx) = ingest(8, 64);
        let (tx, acks) = crossbeam_channel::unbounded();
        let mut ing = ing
            .with_acks(tx, 1)
            .with_state_dir(Some(dir.path().to_path_buf()));
        ing.resume_interval = Duration::from_secs(3600);
        let registry = ing.registry.clone();
        let stream = |id: u32| registry.lock().unwrap()[&id].clone();
        // Stream 3: the capture went on past the checkpoint while the daemon was down; its
        // first frame after the restart is 150.
        assert_eq!(ing.accept(&reliable(3, 150, 0)), Ok(()));
        assert_eq!(ing.accept(&reliable(3, 151, 0)), Ok(()));
        let s3 = stream(3);
        assert!(s3.resume_pending());
        // The checkpoint covers up to 99: frames 100..149 are missing, ask for them.
        assert_eq!(s3.settle_resume(Some(99)), Some(Some(100)));
        assert_eq!(
            (s3.pending(), s3.counters.skipped.load(Ordering::Relaxed)),
            (0, 2)
        );
        assert_eq!(
            ing.accept(&reliable(3, 99, 0)),
            Err(RejectReason::Duplicate)
        );
        assert_eq!(ing.accept(&reliable(3, 151, 0)), Err(RejectReason::Gap));
        // The worker sends the settling RESUME; the ingest thread's own for 100 are within its
        // rate limit of that one.
        assert_eq!(resumes(&acks), []);
        assert_eq!(ing.accept(&reliable(3, 100, 0)), Ok(()));
        // Stream 4: a restarted capture numbering from 0 (flagged GAP) while the checkpoint
        // covers up to 99: its frames wait; the worker skips those covered, and the stream
        // continues from 99 (later duplicates ask for 100).
        assert_eq!(ing.accept(&reliable(4, 0, super::super::FRAME_GAP)), Ok(()));
        assert_eq!(stream(4).settle_resume(Some(99)), None);
        assert_eq!(ing.accept(&reliable(4, 1, 0)), Err(RejectReason::Duplicate));
        // Stream 5: the checkpoint turned out unusable and the capture's first frame does not
        // start a gap: it is asked to send from its oldest frame.
        assert_eq!(ing.accept(&reliable(5, 150, 0)), Ok(()));
        assert_eq!(stream(5).settle_resume(None), Some(None));
        assert_eq!(ing.accept(&reliable(5, 151, 0)), Err(RejectReason::Gap));
        // Stream 6: the capture's first frame starts a gap (it had nothing older): kept.
        assert_eq!(ing.accept(&reliable(6, 7, super::super::FRAME_GAP)), Ok(()));
        assert_eq!(stream(6).settle_resume(None), None);
        assert_eq!(stream(6).pending(), 1);
        // Settled once.
        assert_eq!(stream(6).settle_resume(None), None);
        // Unreliable frames follow today's rules.
        std::fs::write(resume_path(dir.path(), 7), "99\n").unwrap();
        assert_eq!(ing.accept(&frame(7, 0, &[1.0])), Ok(()));
        assert_eq!(read_resume_point(dir.path(), 9), None);
    }
}
