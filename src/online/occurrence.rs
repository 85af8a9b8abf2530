//! A keyword occurrence as the live pipeline reports it (the domain event: the streaming
//! chunker's [`chunk::Occurrence`] on a stream, with capture times; the shared-memory payload
//! [`UnitMotionEvent`](crate::ipc::UnitMotionEvent) is made from it) and the JSON Lines record
//! of an event ([`EventRecord`]), live or batch.

use crate::chunk;
use crate::chunk::EventKind;
use crate::frame::FrameIndex;
use crate::metrics::Span;

/// The fields of a [`UnitMotionEvent`](crate::ipc::UnitMotionEvent) before it is stamped with its sequence number and
/// publish time.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Occurrence {
    /// The stream.
    pub stream_id: u32,
    /// The streaming chunker's occurrence: the keyword's id (stable for the same letter
    /// sequence within a daemon's life), its letters (elemental-motion state labels), its first
    /// letter and its frames (sequence numbers, end exclusive).
    pub word: chunk::Occurrence,
    /// Capture time of the first frame, ns.
    pub start_ns: u64,
    /// Capture time of the frame at `end_frame` (or the last frame's plus one period), ns.
    pub end_ns: u64,
    /// Sequence number of the frame whose processing decided the occurrence (the settle
    /// delays after `end_frame`; at shutdown, the stream's last frame).
    pub decided_frame: FrameIndex,
    /// An occurrence, or the start or end of a bout of the keyword `word` names (its frames
    /// then span the bout's repetitions).
    pub kind: EventKind,
    /// A bout's repetitions so far (1 for an occurrence).
    pub count: u32,
    /// A bout's mean period, ns (0 for an occurrence).
    pub period_ns: u64,
    /// The standard deviation of a bout's periods, ns.
    pub period_spread_ns: u64,
}

impl Occurrence {
    /// The frames it spans (for [`unit_motion_scores`](crate::metrics::unit_motion_scores)).
    pub fn span(&self) -> Span {
        Span {
            start: self.word.start_frame,
            end: self.word.end_frame,
        }
    }
}

/// One line of the JSON Lines event format (docs/ipc.md), keys in the contract's order: what
/// `segment --events-out`, `listen --json` and the daemon's `events_jsonl` write. The daemon's
/// events also carry their number, publish time and deciding frame (a batch run has none of
/// them, and leaves them out).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct EventRecord {
    /// Stream id.
    pub stream: u32,
    /// `occurrence`, `bout_started` or `bout_ended` (`occurrence` when absent).
    #[serde(default, skip_serializing_if = "EventKind::is_occurrence")]
    pub kind: EventKind,
    /// Keyword id.
    pub keyword: u32,
    /// The keyword's letters.
    pub letters: Vec<u32>,
    /// First frame's sequence number.
    pub start_frame: FrameIndex,
    /// One past the last frame's sequence number.
    pub end_frame: FrameIndex,
    /// Capture time of the first frame, ns.
    pub start_ns: u64,
    /// Capture time at the end, ns.
    pub end_ns: u64,
    /// A bout's repetitions so far (bout events only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count: Option<u32>,
    /// A bout's mean period, ns (bout events only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub period_ns: Option<u64>,
    /// The standard deviation of a bout's periods, ns (bout events only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub period_spread_ns: Option<u64>,
    /// The event's number within its stream (live events).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub event: Option<u64>,
    /// When the daemon published it, ns (live events).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub publish_ns: Option<u64>,
    /// Sequence number of the frame whose processing decided it (live events).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decided_frame: Option<FrameIndex>,
}

impl EventRecord {
    /// The frames it spans.
    pub fn span(&self) -> Span {
        Span {
            start: self.start_frame,
            end: self.end_frame,
        }
    }
}
