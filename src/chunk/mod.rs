//! The MDL chunker (seed study sec. 3): documents of letters into words, and keywords.
//!
//! - [`document`]: letters with frame spans ([`Letter`], [`Document::from_labels`]) and the text
//!   formats of `articulate chunk`.
//! - [`mdl`]: the two-part code length L(d) + L(dict) (eqs. 10-13), kept incrementally.
//! - [`bigram`]: the bigram word code of `objective = "bigram"` (a deviation from the study).
//! - [`gibbs`]: the Gibbs sampler over separator bits (eqs. 14-16) and [`chunk_corpus`].
//! - [`select`]: the description length by which `objective = "auto"` keeps one chain's words.
//! - [`keywords`]: unit motions (sec. 3.3) with every occurrence.
//! - [`stream`]: the daemon's incremental chunker with a stable keyword registry.

pub mod bigram;
pub mod bouts;
pub mod document;
pub mod gibbs;
pub mod keywords;
pub mod mdl;
pub mod segmenter;
pub mod select;
pub mod stream;

pub use bouts::{Bout, BoutTracker, EventKind, Repetition};
pub use document::{Document, Letter, TextCorpus, TextFormat};
pub use gibbs::{Candidate, ChunkResult, DictEntry, TracePoint, chunk_corpus};
pub use keywords::{DocOccurrence, Keyword, Occurrence};
pub use stream::{ChunkerResume, KeywordMemory, StreamChunker, StreamChunkerState};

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
    /// A letter handed to the streaming chunker is inconsistent with the stream.
    #[error("stream letter {index}: {message}")]
    Stream {
        /// 0-based index of the letter in the stream.
        index: u64,
        /// What is wrong.
        message: String,
    },
    /// A keyword registry handed to the streaming chunker is inconsistent.
    #[error("invalid keyword registry: {message}")]
    Registry {
        /// What is wrong.
        message: String,
    },
    /// A saved streaming-chunker state is inconsistent.
    #[error("invalid saved chunker state: {message}")]
    State {
        /// What is wrong.
        message: String,
    },
}
