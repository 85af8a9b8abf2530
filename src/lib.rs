//! # articulate
//!
//! Live unsupervised segmentation of human motion into *unit motions* by double articulation
//! (Taniguchi et al.; "the seed study"): frames are reduced by SVD/PCA ([`reduce`]), labelled
//! with elemental motions by a weak-limit sticky HDP-HMM with a blocked Gibbs sampler
//! (Fox et al. 2011; [`model`]), the label sequence with repeats removed is a document of
//! letters, an MDL chunker splits documents into words ([`chunk`]), and recurring words of
//! stable duration are keywords = unit motions.
//!
//! ```
//! use articulate::{config::Config, rng::seeded};
//! # fn main() -> Result<(), articulate::Error> {
//! let config = Config::default();
//! let mut rng = seeded(config.sampler.seed);
//! # let _ = &mut rng;
//! # Ok(())
//! # }
//! ```
//!
//! Feature flags: `bridge` (off by default) builds `articulate bridge`, which carries events and
//! frames between hosts over zenoh (its async runtime stays out of the default build;
//! `cargo test` and `cargo bench` turn it on). The library's [`ipc::wire`] (payload bytes, the
//! checks a bridge applies to frames from the network) needs no feature.

pub mod chunk;
pub mod config;
pub mod daemon;
pub mod error;
pub mod formats;
pub mod frame;
pub mod ipc;
pub mod latency;
pub mod metrics;
pub mod model;
pub mod offline;
pub mod online;
pub mod reduce;
pub mod rng;
pub mod synth;

pub use error::{Error, Result};

/// Locks `m`, taking the data of a mutex another thread panicked while holding: every mutex
/// here guards data that stays consistent across a panic (rings, counters, registries, stream
/// work), and the daemon keeps serving rather than propagate one thread's panic.
pub(crate) fn lock<T>(m: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Sends `tracing` logs to standard error, filtered by the `ARTICULATE_LOG` environment variable
/// (`EnvFilter` syntax, e.g. `articulate::online=debug`), else by `default_filter`; colours only
/// on a terminal. The binary uses `info`; programs embedding the library may call it once at
/// start (a second call panics, as `tracing` allows one global subscriber).
pub fn init_logging(default_filter: &str) {
    use std::io::IsTerminal;
    let filter = tracing_subscriber::EnvFilter::try_from_env("ARTICULATE_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_filter));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
}
