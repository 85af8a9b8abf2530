//! The capture side of exactly-once delivery (docs/ipc.md, "Exactly once"): a frames publisher
//! that flags its frames reliable, keeps them until the daemon acknowledges them durable, and
//! re-sends them when the daemon asks.
//!
//! [`ReliablePublisher::send`] sets [`FRAME_RELIABLE`] (and [`FRAME_GAP`] on a stream's first
//! frame: nothing before it can be re-sent), keeps the frame in the stream's re-send buffer
//! (`ipc.resend_frames` frames) and sends it. Then it drains the daemon's acks:
//!
//! - `PROGRESS{durable}` forgets the frames up to `durable`.
//! - `RESUME{epoch, next}` with `next` before the next frame to send re-sends the buffered
//!   frames from `next` on. A rewind happens once: a later `RESUME` of the same epoch naming a
//!   frame at or after the last rewind point is ignored (it was caused by frames in flight when
//!   the rewind started, and the rewind answers it), until the daemon reports it processed the
//!   rewind point (then the ones in flight have all arrived) or the acks fell silent for
//!   [`PROBE_INTERVAL`]. A `next` older than the oldest buffered frame means frames are lost: a
//!   WARN, and the first re-sent frame carries [`FRAME_GAP`]. A `next` beyond what was sent
//!   (the daemon is ahead: this capture was restarted) is exposed as
//!   [`ReliablePublisher::resume_point`] so a file replay can skip ahead.
//!
//! A frame no daemon takes stays buffered; sends never block for long: the frames publisher
//! discards a frame a full daemon buffer holds back for
//! [`super::ports::FRAME_BACKPRESSURE_LIMIT`], and when a send reaches no daemon while some are
//! listed, dead nodes are cleaned up (at most once a second). When a buffer holds half its
//! capacity, every half-buffer of frames one carries [`FRAME_CHECKPOINT`], asking the daemon to
//! make the stream durable; a full buffer drops its oldest frame (counted, WARN) unless the
//! caller waits for room first ([`ReliablePublisher::wait_for_room`], as `replay` does).

use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

use super::ports::{AckSubscriber, FramePublisher, Svc};
use super::{FRAME_CHECKPOINT, FRAME_GAP, FRAME_RELIABLE, Frame, FrameAck, IpcError};
use crate::frame::FrameIndex;

/// Acks silent this long while frames are unacknowledged: the last frame is sent again as a
/// probe (a restarted daemon answers it with a `RESUME`), and a pending rewind point lapses.
pub const PROBE_INTERVAL: Duration = Duration::from_secs(1);

/// How often, at most, dead nodes are cleaned up when sends reach no daemon.
const CLEANUP_INTERVAL: Duration = Duration::from_secs(1);

/// Totals of a [`ReliablePublisher`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CaptureStats {
    /// Frames given to [`ReliablePublisher::send`].
    pub sent: u64,
    /// Frames sent again (rewinds and probes).
    pub resent: u64,
    /// Rewinds done on a `RESUME`.
    pub rewinds: u64,
    /// `RESUME`s ignored by the rewind rule.
    pub resumes_ignored: u64,
    /// Frames acknowledged durable (forgotten).
    pub acknowledged: u64,
    /// Frames dropped from a full buffer before they were acknowledged.
    pub dropped: u64,
    /// Frames the daemon asked for that were no longer buffered.
    pub lost: u64,
    /// Sends no daemon took.
    pub undelivered: u64,
}

/// How a wait ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitOutcome {
    /// What was waited for happened.
    Done,
    /// The timeout passed first.
    TimedOut,
    /// SIGINT or SIGTERM.
    Interrupted,
}

/// One stream's side of the protocol.
#[derive(Debug)]
struct CaptureStream {
    buffer: VecDeque<Frame>,
    /// One past the last new frame sent.
    next_to_send: Option<FrameIndex>,
    /// Frames were forgotten (acknowledged durable or dropped): a daemon asking for frames
    /// before the buffer then lost them.
    forgot: bool,
    /// The next frame sent carries [`FRAME_GAP`].
    gap_next: bool,
    epoch: Option<u64>,
    rewind_point: Option<FrameIndex>,
    processed: Option<FrameIndex>,
    durable: Option<FrameIndex>,
    resume_point: Option<FrameIndex>,
    since_checkpoint_mark: usize,
    last_ack: Instant,
    warned_full: bool,
    /// The daemon said the stream failed (`FAILED`): it discards every frame.
    failed: bool,
}

impl CaptureStream {
    fn new(capacity: usize) -> Self {
        Self {
            buffer: VecDeque::with_capacity(capacity),
            next_to_send: None,
            forgot: false,
            gap_next: true,
            epoch: None,
            rewind_point: None,
            processed: None,
            durable: None,
            resume_point: None,
            since_checkpoint_mark: 0,
            last_ack: Instant::now(),
            warned_full: false,
            failed: false,
        }
    }

    /// A new epoch (a restarted daemon) forgets the last one's rewind point.
    fn see_epoch(&mut self, epoch: u64) {
        if self.epoch != Some(epoch) {
            self.epoch = Some(epoch);
            self.rewind_point = None;
        }
    }
}

/// What an ack asks the publisher to send again: buffered frames from `from` on, the first
/// flagged [`FRAME_GAP`] if `gap`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Rewind {
    stream: u32,
    from: FrameIndex,
    gap: bool,
}

/// A frames publisher with re-send buffers and the daemon's acks: see the module doc.
pub struct ReliablePublisher {
    publisher: FramePublisher,
    acks: AckSubscriber,
    capacity: usize,
    streams: BTreeMap<u32, CaptureStream>,
    last_cleanup: Option<Instant>,
    stats: CaptureStats,
    /// The acks of one [`ReliablePublisher::poll`], kept so a poll per frame allocates nothing.
    acks_read: Vec<FrameAck>,
}

impl ReliablePublisher {
    /// Opens the frames service `frames_service` and its acks service on `node`; each stream
    /// keeps up to `resend_frames` (`ipc.resend_frames`, at least 2) frames.
    pub fn new(
        node: &Node<Svc>,
        frames_service: &str,
        resend_frames: usize,
    ) -> Result<Self, IpcError> {
        Ok(Self {
            publisher: FramePublisher::new_bounded(node, frames_service)?,
            acks: AckSubscriber::new(node, frames_service)?,
            capacity: resend_frames.max(2),
            streams: BTreeMap::new(),
            last_cleanup: None,
            stats: CaptureStats::default(),
            acks_read: Vec::new(),
        })
    }

    /// The raw port (daemons subscribed: [`FramePublisher::n_subscribers`]).
    pub fn port(&self) -> &FramePublisher {
        &self.publisher
    }

    /// The totals so far.
    pub fn stats(&self) -> CaptureStats {
        self.stats
    }

    /// Frames of `stream` buffered, not yet acknowledged durable.
    pub fn buffered(&self, stream: u32) -> usize {
        self.streams.get(&stream).map_or(0, |s| s.buffer.len())
    }

    /// The last frame of `stream` the daemon reported durable.
    pub fn durable(&self, stream: u32) -> Option<FrameIndex> {
        self.streams.get(&stream).and_then(|s| s.durable)
    }

    /// The last frame of `stream` the daemon reported processed.
    pub fn processed(&self, stream: u32) -> Option<FrameIndex> {
        self.streams.get(&stream).and_then(|s| s.processed)
    }

    /// Where the daemon wants `stream` to continue when it already holds frames beyond those
    /// this publisher sent (a restarted capture): a file replay skips to it.
    pub fn resume_point(&self, stream: u32) -> Option<FrameIndex> {
        self.streams.get(&stream).and_then(|s| s.resume_point)
    }

    /// Sends `frame` reliably (see the module doc): returns how many daemons took it now (0:
    /// it stays buffered and goes again when the daemon asks).
    pub fn send(&mut self, node: &Node<Svc>, frame: &Frame) -> Result<usize, IpcError> {
        let capacity = self.capacity;
        let id = frame.stream_id();
        let st = self
            .streams
            .entry(id)
            .or_insert_with(|| CaptureStream::new(capacity));
        let mut f = *frame;
        let mut flags = f.flags() | FRAME_RELIABLE;
        if std::mem::take(&mut st.gap_next) {
            flags |= FRAME_GAP;
        }
        if st.buffer.len() >= capacity {
            st.buffer.pop_front();
            st.forgot = true;
            self.stats.dropped += 1;
            if !std::mem::replace(&mut st.warned_full, true) {
                tracing::warn!(
                    stream = id,
                    sequence = f.sequence(),
                    "re-send buffer full (ipc.resend_frames = {capacity}): the oldest \
                     unacknowledged frames are dropped (counted; a daemon restart now loses them)"
                );
            }
        } else {
            st.warned_full = false;
        }
        st.since_checkpoint_mark += 1;
        if st.buffer.len() >= capacity / 2 && st.since_checkpoint_mark >= capacity / 2 {
            flags |= FRAME_CHECKPOINT;
            st.since_checkpoint_mark = 0;
        }
        f.set_flags(flags);
        st.buffer.push_back(f);
        st.next_to_send = f.sequence().checked_add(1);
        self.stats.sent += 1;
        let n = self.deliver(node, &f)?;
        self.poll(node)?;
        Ok(n)
    }

    /// Sends one frame, counting a frame nobody took and cleaning up dead daemons then.
    fn deliver(&mut self, node: &Node<Svc>, frame: &Frame) -> Result<usize, IpcError> {
        let n = self.publisher.send(frame)?;
        if n == 0 {
            self.stats.undelivered += 1;
            if self.publisher.n_subscribers() > 0
                && self
                    .last_cleanup
                    .is_none_or(|t| t.elapsed() >= CLEANUP_INTERVAL)
            {
                self.last_cleanup = Some(Instant::now());
                let _ = node.try_cleanup_dead_nodes();
            }
        }
        Ok(n)
    }

    /// Drains the acks and acts on them (forgets, rewinds); returns how many were read.
    pub fn poll(&mut self, node: &Node<Svc>) -> Result<usize, IpcError> {
        let mut acks = std::mem::take(&mut self.acks_read);
        acks.clear();
        let read = self.acks.drain(|a| acks.push(*a));
        let mut resent = Ok(());
        for ack in &acks {
            if let Some(rewind) = self.on_ack(ack) {
                resent = self.resend(node, rewind);
                if resent.is_err() {
                    break;
                }
            }
        }
        self.acks_read = acks;
        let (n, _malformed) = read?;
        resent.map(|()| n)
    }

    /// Applies one ack to its stream's state; the frames to send again, if any.
    fn on_ack(&mut self, ack: &FrameAck) -> Option<Rewind> {
        let id = ack.stream_id();
        let st = self.streams.get_mut(&id)?;
        st.last_ack = Instant::now();
        st.see_epoch(ack.epoch());
        if ack.is_failed() {
            // Nothing is to be sent again: the daemon discards the stream's frames.
            if !st.failed {
                tracing::error!(
                    stream = id,
                    "the daemon reports the stream failed (see its log): it discards its frames"
                );
            }
            st.failed = true;
            let upto = ack.processed().unwrap_or(0);
            while st.buffer.front().is_some_and(|f| f.sequence() <= upto) {
                st.buffer.pop_front();
                st.forgot = true;
            }
            return None;
        }
        if !ack.is_resume() {
            st.processed = ack.processed();
            st.durable = ack.durable();
            if let Some(d) = st.durable {
                while st.buffer.front().is_some_and(|f| f.sequence() <= d) {
                    st.buffer.pop_front();
                    st.forgot = true;
                    self.stats.acknowledged += 1;
                }
            }
            if let (Some(r), Some(p)) = (st.rewind_point, st.processed)
                && p >= r
            {
                st.rewind_point = None;
            }
            return None;
        }
        let oldest = st.buffer.front().map(Frame::sequence);
        let next = match ack.next() {
            Some(n) => n,
            // The daemon holds nothing of the stream: from the oldest frame there is.
            None => match oldest {
                Some(o) => o,
                None => {
                    st.gap_next = true;
                    return None;
                }
            },
        };
        let next_to_send = st.next_to_send.unwrap_or(0);
        if next >= next_to_send {
            if next > next_to_send {
                // The daemon is ahead of this capture: it holds the frames before `next`.
                st.resume_point = Some(next);
                st.rewind_point = Some(next);
                while st.buffer.front().is_some_and(|f| f.sequence() < next) {
                    st.buffer.pop_front();
                }
            }
            return None;
        }
        if st.rewind_point.is_some_and(|r| next >= r) {
            self.stats.resumes_ignored += 1;
            return None;
        }
        st.rewind_point = Some(next);
        self.stats.rewinds += 1;
        let lost_before = match oldest {
            Some(o) if o > next => o - next,
            None => next_to_send - next,
            _ => 0,
        };
        // With nothing held by the daemon (`next` none), frames before the buffer are lost
        // only if this capture forgot some.
        let lost = if ack.next().is_none() && !st.forgot {
            0
        } else {
            lost_before
        };
        if lost > 0 {
            self.stats.lost += lost;
            tracing::warn!(
                stream = id,
                from = next,
                frames = lost,
                "the daemon asks for frames no longer buffered: they are lost"
            );
        }
        let gap = ack.next().is_none() || lost_before > 0;
        match oldest {
            Some(o) => Some(Rewind {
                stream: id,
                from: next.max(o),
                gap,
            }),
            None => {
                st.gap_next = true;
                None
            }
        }
    }

    /// Sends the buffered frames of `r.stream` from `r.from` on again.
    fn resend(&mut self, node: &Node<Svc>, r: Rewind) -> Result<(), IpcError> {
        let Some(st) = self.streams.get(&r.stream) else {
            return Ok(());
        };
        let start = st.buffer.partition_point(|f| f.sequence() < r.from);
        let frames: Vec<Frame> = st.buffer.range(start..).copied().collect();
        for (i, mut f) in frames.into_iter().enumerate() {
            if i == 0 && r.gap {
                f.set_flags(f.flags() | FRAME_GAP);
            }
            self.stats.resent += 1;
            self.deliver(node, &f)?;
        }
        Ok(())
    }

    /// When the acks of a stream with unacknowledged frames were silent for
    /// [`PROBE_INTERVAL`]: its rewind point lapses and its last frame is sent again.
    fn probe(&mut self, node: &Node<Svc>) -> Result<(), IpcError> {
        let mut probes = Vec::new();
        for st in self.streams.values_mut() {
            if st.last_ack.elapsed() >= PROBE_INTERVAL
                && let Some(last) = st.buffer.back()
            {
                st.last_ack = Instant::now();
                st.rewind_point = None;
                probes.push(*last);
            }
        }
        for f in probes {
            self.stats.resent += 1;
            self.deliver(node, &f)?;
        }
        Ok(())
    }

    /// Waits (on the acks, probing a silent daemon) until `done` holds, `timeout` passes or a
    /// termination request arrives.
    fn wait_until(
        &mut self,
        node: &Node<Svc>,
        timeout: Duration,
        mut done: impl FnMut(&Self) -> bool,
    ) -> Result<WaitOutcome, IpcError> {
        let start = Instant::now();
        loop {
            self.poll(node)?;
            if done(self) {
                return Ok(WaitOutcome::Done);
            }
            let left = timeout.saturating_sub(start.elapsed());
            if left.is_zero() {
                return Ok(WaitOutcome::TimedOut);
            }
            if node.wait(Duration::ZERO).is_err() {
                return Ok(WaitOutcome::Interrupted);
            }
            self.probe(node)?;
            self.acks.wait(left.min(Duration::from_millis(100)))?;
        }
    }

    /// Waits until `stream`'s buffer has room for a frame (acks forget frames).
    pub fn wait_for_room(
        &mut self,
        node: &Node<Svc>,
        stream: u32,
        timeout: Duration,
    ) -> Result<WaitOutcome, IpcError> {
        let capacity = self.capacity;
        self.wait_until(node, timeout, |p| p.buffered(stream) < capacity)
    }

    /// Whether the daemon reported `stream` failed (its frames are discarded).
    pub fn failed(&self, stream: u32) -> bool {
        self.streams.get(&stream).is_some_and(|s| s.failed)
    }

    /// Waits until the daemon reports frame `sequence` of `stream` processed or durable, or the
    /// stream failed ([`ReliablePublisher::failed`]).
    pub fn wait_acknowledged(
        &mut self,
        node: &Node<Svc>,
        stream: u32,
        sequence: FrameIndex,
        timeout: Duration,
    ) -> Result<WaitOutcome, IpcError> {
        self.wait_until(node, timeout, |p| {
            p.failed(stream) || p.processed(stream).max(p.durable(stream)) >= Some(sequence)
        })
    }

    /// Waits until the daemon reports frame `sequence` of `stream` durable.
    pub fn wait_durable(
        &mut self,
        node: &Node<Svc>,
        stream: u32,
        sequence: FrameIndex,
        timeout: Duration,
    ) -> Result<WaitOutcome, IpcError> {
        self.wait_until(node, timeout, |p| {
            p.durable(stream).is_some_and(|d| d >= sequence)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::ports;

    /// A publisher on a unique service (no daemon: acks are fed to `on_ack` directly, sends
    /// reach nobody and stay buffered).
    fn publisher(test: &str, capacity: usize) -> (Node<Svc>, ReliablePublisher) {
        let service = format!("articulate-test/capture/{test}/{}", std::process::id());
        let node = ports::node(&format!("capture-{test}")).unwrap();
        let p = ReliablePublisher::new(&node, &service, capacity).unwrap();
        (node, p)
    }

    fn frame(seq: FrameIndex) -> Frame {
        Frame::new(0, seq, seq, &[seq as f32]).unwrap()
    }

    fn send_all(node: &Node<Svc>, p: &mut ReliablePublisher, seqs: std::ops::Range<u64>) {
        for s in seqs {
            assert_eq!(p.send(node, &frame(s)).unwrap(), 0);
        }
    }

    #[test]
    fn frames_are_flagged_buffered_and_forgotten_when_durable() {
        let (node, mut p) = publisher("durable", 100);
        send_all(&node, &mut p, 0..10);
        let st = &p.streams[&0];
        assert!(st.buffer.iter().all(Frame::is_reliable));
        assert!(
            st.buffer[0].accepts_gap(),
            "the first frame has nothing before it"
        );
        assert!(st.buffer.iter().skip(1).all(|f| !f.accepts_gap()));
        assert_eq!(p.buffered(0), 10);
        let ack = FrameAck::progress(0, 1, Some(8), Some(5), Some(9));
        assert_eq!(p.on_ack(&ack), None);
        assert_eq!(p.buffered(0), 4);
        assert_eq!(p.durable(0), Some(5));
        assert_eq!(p.stats().acknowledged, 6);
    }

    #[test]
    fn a_resume_rewinds_once_and_in_flight_duplicates_cannot_ping_pong() {
        let (node, mut p) = publisher("rewind", 100);
        send_all(&node, &mut p, 0..20);
        let rewind = |from| {
            Some(Rewind {
                stream: 0,
                from,
                gap: false,
            })
        };
        assert_eq!(p.on_ack(&FrameAck::resume(0, 7, Some(10))), rewind(10));
        // The same again, and later frames in flight when the rewind started: ignored.
        assert_eq!(p.on_ack(&FrameAck::resume(0, 7, Some(10))), None);
        assert_eq!(p.on_ack(&FrameAck::resume(0, 7, Some(15))), None);
        assert_eq!(p.stats().resumes_ignored, 2);
        // An earlier frame is a new rewind.
        assert_eq!(p.on_ack(&FrameAck::resume(0, 7, Some(8))), rewind(8));
        assert_eq!(p.on_ack(&FrameAck::resume(0, 7, Some(9))), None);
        // Once the daemon processed the rewind point, a later RESUME is genuine.
        p.on_ack(&FrameAck::progress(0, 7, Some(12), None, Some(13)));
        assert_eq!(p.on_ack(&FrameAck::resume(0, 7, Some(14))), rewind(14));
        // A restarted daemon (another epoch) is answered at once.
        assert_eq!(p.on_ack(&FrameAck::resume(0, 8, Some(14))), rewind(14));
        assert_eq!(p.stats().rewinds, 4);
        // Up to date: nothing to do.
        assert_eq!(p.on_ack(&FrameAck::resume(0, 9, Some(20))), None);
        assert_eq!(p.resume_point(0), None);
    }

    #[test]
    fn frames_asked_for_but_forgotten_are_lost_and_the_first_resent_one_flags_the_gap() {
        let (node, mut p) = publisher("lost", 100);
        send_all(&node, &mut p, 0..20);
        p.on_ack(&FrameAck::progress(0, 1, Some(9), Some(9), Some(10)));
        // A daemon that lost its state asks for frame 4.
        let r = p.on_ack(&FrameAck::resume(0, 2, Some(4)));
        assert_eq!(
            r,
            Some(Rewind {
                stream: 0,
                from: 10,
                gap: true
            })
        );
        assert_eq!(p.stats().lost, 6);
        // One holding nothing: from the oldest frame, flagged, and lost are those forgotten.
        let r = p.on_ack(&FrameAck::resume(0, 3, None));
        assert_eq!(
            r,
            Some(Rewind {
                stream: 0,
                from: 10,
                gap: true
            })
        );
    }

    #[test]
    fn a_daemon_ahead_of_a_restarted_capture_gives_its_resume_point() {
        let (node, mut p) = publisher("ahead", 100);
        send_all(&node, &mut p, 0..3);
        assert_eq!(p.on_ack(&FrameAck::resume(0, 1, Some(500))), None);
        assert_eq!(p.resume_point(0), Some(500));
        assert_eq!(
            p.buffered(0),
            0,
            "frames before the daemon's are not wanted"
        );
        // Duplicates in flight then name the same frame: no rewind.
        send_all(&node, &mut p, 500..505);
        assert_eq!(p.on_ack(&FrameAck::resume(0, 1, Some(500))), None);
        assert_eq!(p.stats().rewinds, 0);
    }

    #[test]
    fn a_full_buffer_drops_its_oldest_and_marks_checkpoints_once_per_half_buffer() {
        let (node, mut p) = publisher("full", 8);
        send_all(&node, &mut p, 0..20);
        assert_eq!(p.buffered(0), 8);
        assert_eq!(p.stats().dropped, 12);
        let marked: Vec<u64> = p.streams[&0]
            .buffer
            .iter()
            .filter(|f| f.wants_checkpoint())
            .map(Frame::sequence)
            .collect();
        // The buffer reached half (4 frames) at frame 3; then every 4th frame.
        assert_eq!(marked, [12, 16]);
    }
}
