//! The end-to-end event latency bookkeeping of `articulate bench`: the send time of every frame
//! published, and per event received the latency from its deciding and its last frame.

use articulate::frame::{FrameIndex, frame_index};
use articulate::ipc::UnitMotionEvent;
use articulate::latency::Latency;

/// The send time of every frame of every stream a bench publisher sent, and the end-to-end
/// latencies of the events received for them.
///
/// For an event of stream `s`, decided by the daemon's processing of frame `decided_frame`:
/// - `event`: receive time - send time of frame `decided_frame` (the daemon's own cost, from
///   the deciding frame's send to the subscriber holding the event);
/// - `total`: receive time - send time of frame `end_frame - 1`, the unit motion's last frame
///   (adds the data-dependent settle delay).
///
/// Events that cannot be attributed to a sent frame (an unknown stream, a `decided_frame` not
/// sent yet) are counted, not recorded.
#[derive(Debug, Clone)]
pub struct SendLog {
    sent_ns: Vec<Vec<u64>>,
    event: Latency,
    total: Latency,
    unattributed: u64,
}

impl SendLog {
    /// `n_streams` streams (ids `0..n_streams`) of up to `n_frames` frames each, preallocated so
    /// that logging a send never allocates.
    pub fn new(n_streams: usize, n_frames: usize) -> Self {
        Self {
            sent_ns: (0..n_streams)
                .map(|_| Vec::with_capacity(n_frames))
                .collect(),
            event: Latency::new(),
            total: Latency::new(),
            unattributed: 0,
        }
    }

    /// Logs the send time of the next frame of `stream` (frames of a stream are sent in
    /// sequence order from 0); returns its sequence number.
    ///
    /// # Panics
    /// If `stream` is not below the `n_streams` given to [`SendLog::new`] (a bench bug).
    pub fn sent(&mut self, stream: usize, send_ns: u64) -> FrameIndex {
        let log = &mut self.sent_ns[stream];
        log.push(send_ns);
        frame_index(log.len()) - 1
    }

    /// Frames of `stream` sent so far (0 for an unknown stream).
    pub fn n_sent(&self, stream: usize) -> FrameIndex {
        self.sent_ns.get(stream).map_or(0, |l| frame_index(l.len()))
    }

    /// Records event `e`, received at `receive_ns`; false (and counted) if it cannot be
    /// attributed to a sent frame.
    pub fn received(&mut self, e: &UnitMotionEvent, receive_ns: u64) -> bool {
        let Some(log) = self.sent_ns.get(e.stream_id() as usize) else {
            self.unattributed += 1;
            return false;
        };
        let at = |seq: FrameIndex| usize::try_from(seq).ok().and_then(|i| log.get(i)).copied();
        match (
            at(e.decided_frame()),
            e.end_frame().checked_sub(1).and_then(at),
        ) {
            (Some(decided), Some(last)) => {
                self.event.record_ns(receive_ns.saturating_sub(decided));
                self.total.record_ns(receive_ns.saturating_sub(last));
                true
            }
            _ => {
                self.unattributed += 1;
                false
            }
        }
    }

    /// Deciding frame sent -> event received (see the type's docs).
    pub fn event(&self) -> &Latency {
        &self.event
    }

    /// Unit motion's last frame sent -> event received.
    pub fn total(&self) -> &Latency {
        &self.total
    }

    /// Events received that could not be attributed to a sent frame.
    pub fn unattributed(&self) -> u64 {
        self.unattributed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(stream: u32, end_frame: FrameIndex, decided_frame: FrameIndex) -> UnitMotionEvent {
        let occ = articulate::online::Occurrence {
            stream_id: stream,
            word: articulate::chunk::Occurrence {
                keyword: 0,
                letters: vec![1, 2],
                start_letter: 0,
                start_frame: end_frame - 1,
                end_frame,
            },
            start_ns: 0,
            end_ns: 0,
            decided_frame,
            kind: articulate::chunk::EventKind::Occurrence,
            count: 1,
            period_ns: 0,
            period_spread_ns: 0,
        };
        UnitMotionEvent::new(&occ, 0, 0).unwrap()
    }

    #[test]
    fn send_log_measures_from_the_deciding_and_the_last_frame() {
        let mut log = SendLog::new(2, 4);
        // Stream 0 sends frames 0..3 at 100, 200, 300 ns; stream 1 frame 0 at 50 ns (values
        // below 2048 are exact at 3 significant digits).
        for (i, t) in (0..).zip([100, 200, 300]) {
            assert_eq!(log.sent(0, t), i);
        }
        assert_eq!(log.sent(1, 50), 0);
        assert_eq!((log.n_sent(0), log.n_sent(1), log.n_sent(7)), (3, 1, 0));
        // Last frame 0 (end 1), decided by frame 2: event from 300, total from 100.
        assert!(log.received(&event(0, 1, 2), 350));
        assert!(log.received(&event(1, 1, 0), 90));
        let ev = log.event().percentiles(1.0).unwrap();
        let tot = log.total().percentiles(1.0).unwrap();
        assert_eq!((ev.n, tot.n), (2, 2));
        assert_eq!((ev.p50, ev.max), (40.0, 50.0));
        assert_eq!((tot.p50, tot.max), (40.0, 250.0));
        assert_eq!(log.unattributed(), 0);
    }

    #[test]
    fn send_log_counts_events_it_cannot_attribute() {
        let mut log = SendLog::new(1, 2);
        log.sent(0, 10);
        log.sent(0, 20);
        // Decided by a frame not sent (a shutdown flush would name one), an unknown stream.
        assert!(!log.received(&event(0, 1, 2), 30));
        assert!(!log.received(&event(3, 1, 1), 30));
        // A frame sent before the deciding one is the last: still attributable.
        assert!(log.received(&event(0, 2, 1), 30));
        assert_eq!(log.unattributed(), 2);
        assert_eq!(log.event().len(), 1);
        assert_eq!(log.total().len(), 1);
    }
}
