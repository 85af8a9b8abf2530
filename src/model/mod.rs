//! The weak-limit sticky HDP-HMM (Fox et al. 2011) and its blocked Gibbs sampler.
//!
//! - [`niw`]: Gaussian emissions, Normal / inverse-Wishart conditionals (seed eqs. 4-9, eq. 9
//!   corrected to use Σ_k⁻¹), cached Cholesky factors.
//! - [`emission`]: log-likelihoods of a frame under all states in one vectorised pass.
//! - [`messages`]: scaled backward messages and forward sampling of z.
//! - [`hyper`]: log-space Dirichlet draws, CRT table counts, overrides, hyperparameters.
//! - [`sticky_hdp`]: the model and one blocked Gibbs sweep; [`StickyHdpHmm::finite`] is the
//!   finite Bayesian HMM baseline.
//! - [`baum_welch`]: the maximum-likelihood HMM baseline (Baum-Welch from k-means).
//! - [`kmeans`]: k-means++ and Lloyd, the finite baselines' start.
//! - [`memory`]: the rolling posterior's memory of frames evicted from a stream's window.
//! - [`snapshot`]: a sample's parameters (output, checkpoints) and the model rebuilt from them.

pub mod aligned;
pub mod baum_welch;
pub mod emission;
pub mod hyper;
pub mod kmeans;
pub mod memory;
pub mod messages;
pub mod mniw;
pub mod niw;
pub mod snapshot;
pub mod sticky_hdp;
pub mod tempering;

pub use baum_welch::MlHmm;
pub use memory::{Memory, MemorySnapshot};
pub use niw::{Gaussian, Priors};
pub use snapshot::ModelSnapshot;
pub use sticky_hdp::{StickyHdpHmm, SweepTrace};

/// Σ T_i over sequences of T_i × D values; an error if one is not a whole number of frames
/// or there is no frame at all.
pub(crate) fn count_frames(seqs: &[&[f64]], n_dims: usize) -> Result<usize, ModelError> {
    let mut total = 0;
    for s in seqs {
        if !s.len().is_multiple_of(n_dims) {
            return Err(ModelError::Width {
                expected: n_dims,
                found: s.len() % n_dims,
            });
        }
        total += s.len() / n_dims;
    }
    if total == 0 {
        return Err(ModelError::NoData);
    }
    Ok(total)
}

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
    /// A prior parameter is invalid.
    #[error("invalid emission prior: {what}")]
    Prior {
        /// What is wrong.
        what: &'static str,
    },
    /// No data to sample on.
    #[error("no frames to sample on")]
    NoData,
    /// Saved parameters that do not make a model.
    #[error("invalid model snapshot: {message}")]
    Snapshot {
        /// What is wrong.
        message: String,
    },
}
