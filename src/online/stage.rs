//! What a daemon worker runs per stream: the [`Stage`] interface, the frame it is given and the
//! totals it reports. The daemon (`src/daemon/`) is generic over it; the per-stream pipeline
//! ([`super::StreamModel`]) implements it.

use std::sync::Arc;

use super::Occurrence;
use crate::frame::FrameIndex;

/// One validated frame of a stream, as a stage reads it: the sender's sequence number, its
/// capture time and the values as sent (f32; the pipeline converts them to f64 once).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameView<'a> {
    /// The publisher's sequence number.
    pub sequence: FrameIndex,
    /// Capture time, ns.
    pub capture_ns: u64,
    /// The values.
    pub values: &'a [f32],
}

/// What a model worker does with one stream's validated frames.
pub trait Stage: Send {
    /// Consumes one frame (in sequence order); pushes the keyword occurrences whose last letter
    /// settled with it.
    fn push(&mut self, frame: FrameView<'_>, out: &mut Vec<Occurrence>) -> crate::Result<()>;
    /// End of the stream (daemon shutdown): pushes the occurrences that can still be settled.
    fn finish(&mut self, out: &mut Vec<Occurrence>) -> crate::Result<()>;
    /// Running totals for the counters.
    fn stats(&self) -> StageStats;
    /// The state to continue from after a restart, for the daemon's checkpoint (`None`: nothing
    /// worth saving yet, or a stage without state).
    fn checkpoint(&self) -> Option<serde_json::Value> {
        None
    }
}

/// Running totals a [`Stage`] reports (the model's part of a stream's counters).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct StageStats {
    /// Blocked Gibbs sweeps run.
    pub sweeps: u64,
    /// Total time in sweeps, ns.
    pub sweep_ns: u64,
    /// Letters settled into the stream's document.
    pub letters_settled: u64,
    /// States whose memory was forgotten to make room for a new motion.
    pub states_recycled: u64,
    /// States opened for a motion the model had no state for (accepted births).
    pub states_born: u64,
    /// Batch refits of the stream's frames it continued from (`window.refit_at_s`).
    pub refits: u64,
}

/// Makes the stage of a new stream from its id, its frames' value count and, when the stream
/// has a checkpoint, the state its stage saved ([`Stage::checkpoint`]).
pub type StageFactory = Arc<
    dyn Fn(u32, usize, Option<serde_json::Value>) -> crate::Result<Box<dyn Stage>> + Send + Sync,
>;
