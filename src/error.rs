//! The crate's error type: each module has its own thiserror enum; [`Error`] wraps them.

use crate::{
    chunk::ChunkError,
    config::ConfigError,
    formats::{FormatError, FrameError},
    ipc::IpcError,
    model::ModelError,
    offline::evaluate::EvalError,
    offline::live_model::LiveModelError,
    reduce::ReduceError,
};

/// Any error of the library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Reading frames (files).
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// Motion-capture files (BVH, ASF/AMC).
    #[error(transparent)]
    Format(#[from] FormatError),
    /// Dimensionality reduction.
    #[error(transparent)]
    Reduce(#[from] ReduceError),
    /// The sticky HDP-HMM.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// The chunker.
    #[error(transparent)]
    Chunk(#[from] ChunkError),
    /// iceoryx2 and the event sink.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// Evaluation inputs.
    #[error(transparent)]
    Eval(#[from] EvalError),
    /// A live model file (`segment --save-model`).
    #[error(transparent)]
    LiveModel(#[from] LiveModelError),
    /// A daemon checkpoint that cannot be used.
    #[error("checkpoint: {message}")]
    Checkpoint {
        /// What is wrong.
        message: String,
    },
    /// Writing output.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
