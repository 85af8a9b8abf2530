//! The weak-limit sticky HDP-HMM (Fox et al. 2011) and its blocked Gibbs sampler.

/// Errors of the model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A covariance is not positive definite even after the configured jitter.
    #[error("covariance of state {state} is not positive definite (Cholesky failed)")]
    Cholesky {
        /// The state.
        state: usize,
    },
    /// Data of the wrong width.
    #[error("data has {found} dimensions, the model expects {expected}")]
    Width {
        /// The model's D.
        expected: usize,
        /// Given.
        found: usize,
    },
    /// No data to sample on.
    #[error("no frames to sample on")]
    NoData,
}

pub mod window;
