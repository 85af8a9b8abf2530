//! The live side: the per-stream pipeline a daemon worker runs (reduce -> window -> sweeps ->
//! settle -> chunk -> keywords), beside the batch pipeline of [`crate::offline`]. It knows no
//! transport: the daemon and `ipc/` convert frames into a [`FrameView`] and [`Occurrence`]s into
//! payloads at the edge (docs/architecture.md).

pub mod bouts;
pub mod occurrence;
pub mod pipeline;
pub mod refit;
pub mod stage;
pub mod window;

pub use occurrence::{EventRecord, Occurrence};
pub use pipeline::{
    RecordingRun, StreamCheckpoint, StreamModel, StreamModelState, factory, run_recording,
    run_recording_from,
};
pub use refit::{BatchFit, RefitState, Refitted};
pub use stage::{FrameView, Stage, StageFactory, StageStats};
