//! The MDL chunker (seed study sec. 3): documents of letters into words, and keywords.

/// Errors of the chunker.
#[derive(Debug, thiserror::Error)]
pub enum ChunkError {
    /// An input line is malformed.
    #[error("{path}:{line}: {message}")]
    Input {
        /// The file.
        path: std::path::PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
}
