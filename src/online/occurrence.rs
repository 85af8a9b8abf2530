//! A keyword occurrence as the live pipeline reports it (the domain event; the shared-memory
//! payload [`UnitMotionEvent`](crate::ipc::UnitMotionEvent) and the JSON Lines record are made
//! from it).

use crate::metrics::Span;

/// The fields of a [`UnitMotionEvent`](crate::ipc::UnitMotionEvent) before it is stamped with its sequence number and
/// publish time.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Occurrence {
    /// The stream.
    pub stream_id: u32,
    /// The keyword's id, stable for the same letter sequence within a daemon's life.
    pub keyword_id: u32,
    /// The keyword's letters (elemental-motion state labels).
    pub letters: Vec<u32>,
    /// Sequence number of the first frame.
    pub start_frame: u64,
    /// Sequence number one past the last frame (end exclusive).
    pub end_frame: u64,
    /// Capture time of the first frame, ns.
    pub start_ns: u64,
    /// Capture time of the frame at `end_frame` (or the last frame's plus one period), ns.
    pub end_ns: u64,
    /// Sequence number of the frame whose processing decided the occurrence (the settle
    /// delays after `end_frame`; at shutdown, the stream's last frame).
    pub decided_frame: u64,
}

impl Occurrence {
    /// The frames it spans (for [`unit_motion_scores`](crate::metrics::unit_motion_scores)).
    pub fn span(&self) -> Span {
        Span {
            start: self.start_frame,
            end: self.end_frame,
        }
    }
}
