//! Configuration: `config/default.toml` mirrors [`Config::default`] key for key.
//!
//! A file given with `--config` overrides only the keys it names; an unknown key is an error
//! naming the key (every section is `deny_unknown_fields`). Two stages: the TOML is parsed into
//! typed fields (an unset path or count is `None`, spelt `""` or `0` in the file; intervals are
//! [`Duration`]s, spelt in seconds), then [`Config::validate`] checks the ranges. Both happen in
//! [`Config::load_with`] (with a binary's command-line overrides applied in between), so nothing
//! downstream re-checks. Priors are written as multiples of the data scale.

use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

/// Errors reading or validating a configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The TOML did not parse or named an unknown key.
    #[error("invalid config {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What toml reported (names the key for unknown keys).
        message: String,
    },
    /// A value is out of its range.
    #[error("invalid config value {key} = {value}: {reason}")]
    Value {
        /// `section.key`.
        key: &'static str,
        /// The offending value, printed.
        value: String,
        /// What the range is.
        reason: &'static str,
    },
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Dimensionality reduction (SVD/PCA).
    pub reduce: ReduceConfig,
    /// The sticky HDP-HMM.
    pub model: ModelConfig,
    /// The blocked Gibbs sampler schedule.
    pub sampler: SamplerConfig,
    /// The MDL chunker.
    pub chunker: ChunkerConfig,
    /// Keyword (unit motion) extraction.
    pub keywords: KeywordsConfig,
    /// Repetition bouts of keywords and periodic letter runs.
    pub bouts: BoutsConfig,
    /// The daemon's sliding window.
    pub window: WindowConfig,
    /// The daemon process.
    pub daemon: DaemonConfig,
    /// iceoryx2 service names.
    pub ipc: IpcConfig,
    /// How input files become frames.
    pub input: InputConfig,
    /// The model `segment` fits, and the classical baselines.
    pub baseline: BaselineConfig,
}

/// `[reduce]`: SVD/PCA reduction (seed study sec. 4.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReduceConfig {
    /// Keep the smallest k whose cumulative explained variance is >= this (0 < v <= 1).
    pub variance_kept: f64,
    /// A fixed number of dimensions instead of `variance_kept` (`None`, spelt 0: unset).
    #[serde(with = "spelt::count")]
    pub dims: Option<NonZeroUsize>,
    /// Divide each channel by its standard deviation before the SVD.
    pub standardize: bool,
}

impl Default for ReduceConfig {
    fn default() -> Self {
        Self {
            variance_kept: 0.8,
            dims: None,
            standardize: true,
        }
    }
}

/// How the emission priors are set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PriorMode {
    /// Σ₀ = `mean_prior_scale` · diag(var), Δ = `cov_prior_scale` · diag(var) of the reduced data.
    Auto,
    /// Σ₀ = `d_s` · I, Δ = `d_f` · I (the seed study's absolute values).
    Absolute,
}

/// The emission family of the states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EmissionKind {
    /// y_t ~ N(μ_k, Σ_k) under Normal / inverse-Wishart priors (the seed study's model).
    Gaussian,
    /// y_t = A_k [y_{t−r}; …; y_{t−1}; 1] + e_t, e_t ~ N(0, Σ_k), r = `ar_lags`, under a
    /// matrix-normal inverse-Wishart prior: a state is a linear dynamical regime.
    Ar,
}

impl ModelConfig {
    /// κ for frames at `rate_hz`: a fixed `kappa` as it is; `"auto"`: κ = α (d · rate − 1), 0 if
    /// d is shorter than a frame, d = `state_duration_s`.
    ///
    /// Under the prior a state's self-transition probability is about ρ = κ / (α + κ) (its
    /// share α β_k of the rest left aside), so a state is kept for 1 / (1 − ρ) = (α + κ) / α
    /// frames on average; this κ makes that d seconds at any rate. The study's α = 0.1, κ = 1
    /// is 11 frames: 1.1 s at 10 Hz, 0.09 s at 120 Hz.
    pub fn kappa_at(&self, rate_hz: f64) -> f64 {
        match self.kappa {
            Kappa::Fixed(k) => k,
            Kappa::Auto => self.alpha * (self.state_duration_s * rate_hz - 1.0).max(0.0),
        }
    }

    /// This config with κ fixed at [`kappa_at`](Self::kappa_at)`(rate_hz)`: what a model of
    /// frames at `rate_hz` is built from.
    pub fn at_rate(&self, rate_hz: f64) -> Self {
        Self {
            kappa: Kappa::Fixed(self.kappa_at(rate_hz)),
            ..self.clone()
        }
    }

    /// r, the previous frames a state's emission reads: `ar_lags` with `emission = "ar"`, else 0.
    pub fn lags(&self) -> usize {
        match self.emission {
            EmissionKind::Gaussian => 0,
            EmissionKind::Ar => self.ar_lags,
        }
    }
}

/// `[model] emission_weight`: estimated from the data (`"auto"`), or a fixed number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EmissionWeight {
    /// `"auto"`: w = (1 − ρ) / (1 + ρ), ρ the lag-1 correlation of a VAR fit's innovations.
    Auto,
    /// A fixed w in (0, 1].
    Fixed(f64),
}

/// `[model] kappa`: derived from `state_duration_s` and the frame rate (`"auto"`), or a fixed
/// number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kappa {
    /// `"auto"`: κ = α (d · rate − 1), d = `state_duration_s` ([`ModelConfig::kappa_at`]).
    Auto,
    /// A fixed κ ≥ 0.
    Fixed(f64),
}

/// Serialises `None` as `"auto"` and `Some(v)` as the number.
fn serialize_auto_or<S: serde::Serializer>(v: Option<f64>, s: S) -> Result<S::Ok, S::Error> {
    match v {
        None => s.serialize_str("auto"),
        Some(v) => s.serialize_f64(v),
    }
}

/// Reads `"auto"` (as `None`) or a number; `expecting` says what else was expected.
fn deserialize_auto_or<'de, D: serde::Deserializer<'de>>(
    d: D,
    expecting: &'static str,
) -> Result<Option<f64>, D::Error> {
    struct Visitor(&'static str);
    impl serde::de::Visitor<'_> for Visitor {
        type Value = Option<f64>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str(self.0)
        }
        fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Self::Value, E> {
            if v == "auto" {
                Ok(None)
            } else {
                Err(E::invalid_value(serde::de::Unexpected::Str(v), &self))
            }
        }
        fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Self::Value, E> {
            Ok(Some(v))
        }
        fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Self::Value, E> {
            Ok(Some(v as f64))
        }
        fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Self::Value, E> {
            Ok(Some(v as f64))
        }
    }
    d.deserialize_any(Visitor(expecting))
}

impl Serialize for EmissionWeight {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        serialize_auto_or(
            match self {
                Self::Auto => None,
                Self::Fixed(w) => Some(*w),
            },
            s,
        )
    }
}

impl<'de> Deserialize<'de> for EmissionWeight {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(
            match deserialize_auto_or(d, "\"auto\" or a number in (0, 1]")? {
                None => Self::Auto,
                Some(w) => Self::Fixed(w),
            },
        )
    }
}

impl Serialize for Kappa {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        serialize_auto_or(
            match self {
                Self::Auto => None,
                Self::Fixed(k) => Some(*k),
            },
            s,
        )
    }
}

impl<'de> Deserialize<'de> for Kappa {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(match deserialize_auto_or(d, "\"auto\" or a number >= 0")? {
            None => Self::Auto,
            Some(k) => Self::Fixed(k),
        })
    }
}

/// How the sampler's first state is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InitMode {
    /// State means by k-means++ seeding on the frames, covariances at the prior mean.
    Kmeans,
    /// Every θ_k drawn from its prior (Fox et al.; pyhsmm).
    Prior,
}

/// `[model]`: the sticky HDP-HMM (Fox et al. 2011; seed study sec. 2.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// L, the weak-limit truncation (maximum number of states).
    pub truncation: usize,
    /// α, transition concentration.
    pub alpha: f64,
    /// γ, top-level (β) concentration.
    pub gamma: f64,
    /// κ, the self-transition bonus: `auto` derives it from `state_duration_s` and the frame
    /// rate ([`ModelConfig::kappa_at`]), a number fixes it (the study: 1).
    pub kappa: Kappa,
    /// With `kappa = "auto"`: d, the expected stay in a state under the prior, in seconds, so the
    /// stickiness means the same time at any frame rate.
    pub state_duration_s: f64,
    /// `auto` (multiples of the data variance) or `absolute` (d_s, d_f).
    pub prior: PriorMode,
    /// With `auto`: Σ₀ = this · diag(var) (mean prior covariance).
    pub mean_prior_scale: f64,
    /// With `auto`: Δ = this · diag(var) (inverse-Wishart scale / ν).
    pub cov_prior_scale: f64,
    /// With `absolute`: Σ₀ = d_s · I.
    pub d_s: f64,
    /// With `absolute`: Δ = d_f · I.
    pub d_f: f64,
    /// ν = D + this (inverse-Wishart degrees of freedom; the study uses D + 3).
    pub nu_offset: f64,
    /// Resample (α+κ), γ and ρ = κ/(α+κ) each sweep under the hyperpriors below.
    pub resample_hyperparameters: bool,
    /// Shape a of the Gamma(a, b) hyperprior on α+κ.
    pub alpha_kappa_shape: f64,
    /// Rate b of the Gamma(a, b) hyperprior on α+κ.
    pub alpha_kappa_rate: f64,
    /// Shape of the Gamma hyperprior on γ.
    pub gamma_shape: f64,
    /// Rate of the Gamma hyperprior on γ.
    pub gamma_rate: f64,
    /// c of the Beta(c, d) hyperprior on ρ.
    pub rho_a: f64,
    /// d of the Beta(c, d) hyperprior on ρ.
    pub rho_b: f64,
    /// The sampler's starting point: `kmeans` or `prior`.
    pub init: InitMode,
    /// Jitter added to a covariance's diagonal, as a multiple of the data variance, when its
    /// Cholesky factorisation fails (0 = fail with an error instead).
    pub cov_jitter: f64,
    /// The emission family: `gaussian` or `ar` (autoregressive).
    pub emission: EmissionKind,
    /// r, the lag order of autoregressive states (1 to 3).
    pub ar_lags: usize,
    /// With `ar`: K₀ (A's column precision) = this · diag(variance of each lag, 1), the weight
    /// in frames of the prior that A continues the newest frame.
    pub ar_prior_frames: f64,
    /// With `ar`: E(Σ) under the prior = this · diag(variance of the frame-to-frame
    /// differences), S₀ set to match (ν₀ = D + `nu_offset`).
    pub ar_noise_scale: f64,
    /// w, the power each frame's emission density is raised to (a tempered likelihood):
    /// `auto` estimates it from the data (`crate::model::tempering`), a number fixes it
    /// (1 = the model as written).
    pub emission_weight: EmissionWeight,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            truncation: 30,
            alpha: 0.1,
            gamma: 0.1,
            kappa: Kappa::Auto,
            state_duration_s: 0.5,
            prior: PriorMode::Auto,
            mean_prior_scale: 10.0,
            cov_prior_scale: 1.0,
            d_s: 1e-3,
            d_f: 1e-4,
            nu_offset: 3.0,
            resample_hyperparameters: false,
            alpha_kappa_shape: 1.0,
            alpha_kappa_rate: 0.01,
            gamma_shape: 1.0,
            gamma_rate: 0.01,
            rho_a: 10.0,
            rho_b: 1.0,
            init: InitMode::Kmeans,
            cov_jitter: 1e-9,
            emission: EmissionKind::Gaussian,
            ar_lags: 1,
            ar_prior_frames: 1.0,
            ar_noise_scale: 0.75,
            emission_weight: EmissionWeight::Auto,
        }
    }
}

/// `[sampler]`: the blocked Gibbs schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SamplerConfig {
    /// Number of blocked Gibbs sweeps.
    pub sweeps: usize,
    /// Seed of the named RNG (Xoshiro256++).
    pub seed: u64,
}

impl Default for SamplerConfig {
    fn default() -> Self {
        Self {
            sweeps: 100,
            seed: 0,
        }
    }
}

/// Order in which a sweep visits the separator bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ScanOrder {
    /// A fresh random permutation of the positions every sweep.
    Random,
    /// Left to right through the corpus.
    Sequential,
}

/// How a chain's initial separators are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ChunkInit {
    /// Each separator independently with probability `init_boundary_prob`.
    Random,
    /// Documents read one at a time, each resampled given the ones before (as in streaming).
    Incremental,
}

/// The code length the chunker minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ChunkObjective {
    /// The study's two-part code L(d) + L(dict), eqs. 10-13: each word coded by its relative
    /// count.
    Unigram,
    /// Each word coded given the word before it (the hierarchical Dirichlet-process bigram of
    /// Goldwater et al. 2009, concentrations chosen by MDL) + L(dict): a deviation from the
    /// study (`src/chunk/bigram.rs`). Batch chunking only; the streaming chunker stays unigram.
    Bigram,
    /// Both: a chain under each code, and the segmentation with the shorter description length
    /// under proper codes with MDL-chosen parameters is kept (`src/chunk/select.rs`). The
    /// default; the streaming chunker stays unigram.
    Auto,
}

/// The smallest fixed α of the bigram code (the MDL grid's, `2^-4`).
pub const BIGRAM_ALPHA_MIN: f64 = 0.0625;
/// The largest fixed α of the bigram code (the MDL grid's, `2^20`).
pub const BIGRAM_ALPHA_MAX: f64 = 1_048_576.0;

/// `[chunker]`: the MDL chunker (seed study sec. 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChunkerConfig {
    /// `unigram` (the study's L(d) + L(dict)), `bigram` (a bigram word code + L(dict)) or
    /// `auto` (a chain under each; the shorter description is kept).
    pub objective: ChunkObjective,
    /// With `objective = "bigram"` (and the bigram chain of `auto`): α₀, the concentration of
    /// the bigram code's unigram level (Goldwater et al. 2009); 0 = chosen by MDL for each
    /// sample.
    pub bigram_alpha0: f64,
    /// With `objective = "bigram"` (and the bigram chain of `auto`): α₁, the concentration of
    /// each context's word distribution (Goldwater et al. 2009); 0 = chosen by MDL for each
    /// sample.
    pub bigram_alpha1: f64,
    /// β, inverse temperature of p(z) ∝ exp(-β L), L in nats (β = 1: the code's own distribution).
    pub beta: f64,
    /// Spell each dictionary entry with a final end-of-word letter in L(dict) (a decodable
    /// dictionary code; the seed's eq. 12 has none).
    pub dict_end_marker: bool,
    /// Gibbs sweeps over all separator bits (per restart), annealing sweeps included.
    pub sweeps: usize,
    /// `random` or `sequential` scan order of a sweep.
    pub scan: ScanOrder,
    /// β of the first sweep when annealing (β rises geometrically from this to `beta`).
    pub beta_start: f64,
    /// Sweeps over which β rises from `beta_start` to `beta` (0 = no annealing).
    pub anneal_sweeps: usize,
    /// After every this many sweeps, one sweep of type-based block moves (Liang et al. 2010):
    /// all places where the same letters read `w` or `w1 | w2` are resampled jointly (0 = never).
    pub block_every: usize,
    /// Zero-temperature sweeps after `sweeps` (a flip is taken only if it lowers L).
    pub greedy_sweeps: usize,
    /// Independent chains from fresh random initial separators; the lowest L over all is kept.
    pub restarts: usize,
    /// `random` or `incremental` initial separators of a chain.
    pub init: ChunkInit,
    /// Probability of a separator at each position in a chain's initial state.
    pub init_boundary_prob: f64,
    /// Streaming: letters of history kept (older words are dropped with their counts).
    pub history_letters: usize,
    /// Streaming: a word whose closing separator is this many letters or more behind the newest
    /// letter is decided: reported if it is a keyword occurrence then.
    pub settle_letters: usize,
    /// Streaming: an occurrence that only appears (or only becomes a keyword's) after its word
    /// was decided is still reported while its last letter is at most `settle_letters +
    /// late_letters` letters behind the newest (0 = never late).
    pub late_letters: usize,
    /// Streaming: random positions of the whole history resampled per step, besides the new
    /// letters' and the undecided ones.
    pub resample_budget: usize,
    /// Streaming: sweeps over the new letters' separators per step.
    pub stream_sweeps: usize,
    /// Streaming: every this many steps, a fresh segmentation of the whole history is proposed
    /// and kept if its L is lower (0 = never).
    pub stream_restart_every: usize,
    /// Streaming: Gibbs sweeps of each proposed fresh segmentation.
    pub stream_restart_sweeps: usize,
    /// Streaming: at most this many keyword ids (further keywords are counted, not reported).
    pub max_keywords: usize,
    /// Streaming, with `window.memory_half_life_s` > 0: words leaving the history stay counted
    /// in the lexicon's code lengths, thinned with that half-life (false: they leave with it).
    pub lexicon_memory: bool,
}

impl ChunkerConfig {
    /// The config of a chunking that a stream goes on from (its refits): `auto` becomes the
    /// streaming chunker's unigram code, so the stream does not continue under one code from
    /// words chosen under another; `unigram` and `bigram` are kept as asked for.
    pub fn for_stream(&self) -> Self {
        let objective = match self.objective {
            ChunkObjective::Auto => ChunkObjective::Unigram,
            other => other,
        };
        Self {
            objective,
            ..self.clone()
        }
    }
}

impl Default for ChunkerConfig {
    fn default() -> Self {
        Self {
            objective: ChunkObjective::Auto,
            bigram_alpha0: 3000.0,
            bigram_alpha1: 100.0,
            beta: 1.0,
            dict_end_marker: true,
            sweeps: 200,
            scan: ScanOrder::Random,
            beta_start: 0.1,
            anneal_sweeps: 0,
            block_every: 10,
            greedy_sweeps: 0,
            restarts: 1,
            init: ChunkInit::Incremental,
            init_boundary_prob: 0.5,
            history_letters: 2000,
            settle_letters: 10,
            late_letters: 200,
            resample_budget: 64,
            stream_sweeps: 2,
            stream_restart_every: 20,
            stream_restart_sweeps: 40,
            max_keywords: 4096,
            lexicon_memory: false,
        }
    }
}

/// `[keywords]`: keyword extraction (seed study sec. 3.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KeywordsConfig {
    /// A keyword occurs at least this often (the study: more than once).
    pub min_count: usize,
    /// r_τ: the shortest/longest duration ratio of a keyword's occurrences must exceed this.
    pub r_tau: f64,
    /// τ_min: the shortest occurrence must last longer than this many seconds.
    pub tau_min_s: f64,
    /// The shortest and the longest `floor(n * duration_trim)` of a word's n occurrences are
    /// left out of the r_τ and τ_min tests (0 = the study: all; below 0.05 nothing is left out
    /// before 20 occurrences), so one odd performance in a long stream does not disqualify a
    /// unit motion seen hundreds of times.
    pub duration_trim: f64,
    /// Frame rate of the input in Hz, for durations (CSV files carry none).
    pub frame_rate_hz: f64,
}

impl Default for KeywordsConfig {
    fn default() -> Self {
        Self {
            min_count: 2,
            r_tau: 0.5,
            tau_min_s: 1.0,
            duration_trim: 0.05,
            frame_rate_hz: DEFAULT_FRAME_RATE_HZ,
        }
    }
}

/// `[bouts]`: repetition bouts ("jumping jacks x 7" as one event): consecutive occurrences of a
/// keyword, or of a short cycle of keywords, and letter runs whose frames repeat a cycle
/// (`src/chunk/bouts.rs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BoutsConfig {
    /// Two occurrences are consecutive repetitions when the gap between them is at most this
    /// times the mean of their durations.
    pub max_gap_ratio: f64,
    /// The most keywords in a repeated cycle (1: only one keyword repeated).
    pub max_cycle: usize,
    /// Look for a repeated cycle within a single letter's run (a periodic motion labelled as
    /// one long state run).
    pub periodic_runs: bool,
    /// A letter's run is searched for a cycle once it lasts at least this many seconds.
    pub min_run_s: f64,
    /// The shortest cycle of a periodic run, seconds.
    pub min_period_s: f64,
    /// A run is periodic when the correlation of its frames with themselves one cycle later
    /// (each centred on the run's mean) reaches this (and three times its chance level).
    pub min_autocorrelation: f64,
}

impl Default for BoutsConfig {
    fn default() -> Self {
        Self {
            max_gap_ratio: 0.25,
            max_cycle: 3,
            periodic_runs: true,
            min_run_s: 2.0,
            min_period_s: 0.25,
            min_autocorrelation: 0.3,
        }
    }
}

/// `[window]`: the daemon's sliding window over a stream. Lengths are in seconds of the stream
/// (at `keywords.frame_rate_hz`), so streams of different rates get the same time spans; the
/// frame counts a stream uses are [`Config::window_frames`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindowConfig {
    /// W, the window's length, seconds.
    pub seconds: f64,
    /// A tick (warm-started sweeps over the window) every this many seconds of new frames.
    pub tick_s: f64,
    /// Warm-started blocked Gibbs sweeps per tick.
    pub sweeps_per_tick: usize,
    /// Labels this many seconds behind the newest frame are settled.
    pub settle_s: f64,
    /// The PCA and the model start on a stream's first this many seconds (unless loaded).
    pub fit_s: f64,
    /// Burn-in sweeps when a stream's model starts (its first tick).
    pub init_sweeps: usize,
    /// Half-life, in seconds of the stream's frames, of the rolling posterior's memory of the
    /// frames that left the window (0 = no memory, `inf` = never forget).
    pub memory_half_life_s: f64,
    /// Whether a stream's model keeps learning (false: a model loaded with `daemon --model`
    /// labels with its parameters as loaded).
    pub adapt: bool,
    /// Seconds of frames between birth proposals, which open a free state for frames no state
    /// explains when that raises the collapsed posterior (0 = never).
    pub birth_s: f64,
    /// Ages (seconds of a new stream's frames, ascending) at which the stream refits itself:
    /// the batch pipeline over every frame it has had, whose model the stream then continues
    /// from, its keywords keeping the ids of the stream's events they overlap ([] = never). A
    /// stream keeps its raw frames until the last of them.
    pub refit_at_s: Vec<f64>,
}

impl Default for WindowConfig {
    fn default() -> Self {
        Self {
            seconds: 20.0,
            tick_s: 0.2,
            sweeps_per_tick: 2,
            settle_s: 2.0,
            fit_s: 20.0,
            init_sweeps: 20,
            memory_half_life_s: 1800.0,
            adapt: true,
            birth_s: 1.0,
            refit_at_s: vec![60.0, 120.0, 240.0, 480.0, 960.0],
        }
    }
}

/// The window's lengths in frames at the stream's rate ([`Config::window_frames`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WindowFrames {
    /// W.
    pub frames: usize,
    /// Frames between ticks.
    pub tick: usize,
    /// Settle delay.
    pub settle: usize,
    /// Frames the PCA and the model start on.
    pub fit: usize,
    /// Frames between birth proposals (0 = never).
    pub birth: usize,
    /// Frames a birth's new state is fitted to (a quarter second, at least one frame).
    pub birth_span: usize,
}

/// `[keywords] frame_rate_hz`'s default: the rate taken for frames whose file states none.
pub const DEFAULT_FRAME_RATE_HZ: f64 = 60.0;

/// The longest window, fit, settle delay or refit age in frames a config may ask for: 2^20
/// frames (4.9 hours at 60 Hz). A stream holds its fit frames, its window and (until its last
/// refit) its raw frames as f64, so a stream of the widest frame (128 values) holds at most
/// 1 GiB in each.
pub const MAX_WINDOW_FRAMES: usize = 1 << 20;

/// The most states a model may have (`model.truncation`, `baseline.states`): the sampler keeps
/// an L x L transition matrix, an L x D x D covariance per state and T x L messages, so 1000
/// states over an hour at 60 Hz already take 1.7 GB of messages.
pub const MAX_STATES: usize = 1000;

/// The most sweeps, iterations or restarts of any loop a config sets (each a full pass over
/// the data): a million.
pub const MAX_ITERATIONS: usize = 1_000_000;

/// The most letters the streaming chunker may keep or look back over (`chunker.history_letters`,
/// `settle_letters`, `late_letters`, `resample_budget`, `max_keywords`).
pub const MAX_LETTERS: usize = 1_000_000;

/// The most streams a daemon may serve, and the largest frame ring a stream may have (each
/// slot holds a whole frame of up to 128 values, about half a KiB, so a ring of 65536 frames
/// takes 35 MB). The daemon also refuses to start when the rings of `max_streams` streams
/// would not fit in the machine's physical memory.
pub const MAX_STREAMS: usize = 65_536;

/// The longest interval between checkpoints or counter logs: a day.
pub const MAX_INTERVAL: Duration = Duration::from_secs(86_400);

/// `[daemon]`: the streaming daemon.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// Directory of the streams' checkpoints, `stream-<id>.json` (`None`, spelt "": none):
    /// written every `checkpoint_interval_s` and at shutdown, continued from by the next daemon.
    #[serde(with = "spelt::path")]
    pub state_dir: Option<PathBuf>,
    /// Time between a stream's checkpoints while it receives frames (`checkpoint_interval_s`).
    #[serde(rename = "checkpoint_interval_s", with = "spelt::seconds")]
    pub checkpoint_interval: Duration,
    /// Streams served at most; frames of further streams are rejected and counted.
    pub max_streams: usize,
    /// A stream that receives no frame for this long is released: its stage is finished (its
    /// last events published), checkpointed and dropped, freeing its slot of `max_streams`; its
    /// id coming back later continues from the checkpoint (`stream_idle_s`; `None`, spelt 0:
    /// never).
    #[serde(rename = "stream_idle_s", with = "spelt::optional_seconds")]
    pub stream_idle: Option<Duration>,
    /// Capacity of each stream's frame ring.
    pub ring_frames: usize,
    /// Time between counter logs (`stats_interval_s`).
    #[serde(rename = "stats_interval_s", with = "spelt::seconds")]
    pub stats_interval: Duration,
    /// Also write events as JSON Lines here (`None`, spelt "": off; "-" = stdout).
    #[serde(with = "spelt::path")]
    pub events_jsonl: Option<PathBuf>,
    /// Model worker threads shared by all streams (`None`, spelt 0: one per core).
    #[serde(with = "spelt::count")]
    pub workers: Option<NonZeroUsize>,
    /// Write the counters as JSON here at every stats interval and at shutdown (`None`, spelt
    /// "": off).
    #[serde(with = "spelt::path")]
    pub stats_file: Option<PathBuf>,
    /// At shutdown, keep the events publisher open this long so subscribers take the last events
    /// (`shutdown_linger_s`).
    #[serde(rename = "shutdown_linger_s", with = "spelt::seconds")]
    pub shutdown_linger: Duration,
    /// A projection written by `articulate fit` used for every stream (`None`, spelt "": fit
    /// per stream).
    #[serde(with = "spelt::path")]
    pub projection: Option<PathBuf>,
    /// A model file written by `segment --save-model` every new stream starts from (`None`,
    /// spelt "": each stream fits its own).
    #[serde(with = "spelt::path")]
    pub model: Option<PathBuf>,
    /// Record ingest and event-emission latency against the frames' capture times and write
    /// their percentiles with the counters (for `articulate bench`; capture times must be
    /// CLOCK_MONOTONIC send times).
    pub latency_stats: bool,
    /// With a `state_dir`: journal every decided event (`stream-<id>.journal`, fsynced before
    /// it is published) and record what was published (`published.log`), so a daemon killed and
    /// restarted publishes every event exactly once (docs/ipc.md, "Exactly once"). Off: events
    /// decided after a stream's last checkpoint are decided again after a kill and published
    /// again (same numbers), and those decided but not yet sent when it died are lost unless
    /// decided again.
    pub journal: bool,
    /// Run the model workers under Linux's `SCHED_BATCH` policy (`batch_workers`): the kernel
    /// treats them as CPU-bound and lets the ingest and publisher threads run at once when a
    /// frame or an event arrives, instead of after a worker's time slice. Their share of the
    /// CPU is unchanged and no privilege is needed. Off: the default policy.
    pub batch_workers: bool,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        Self {
            state_dir: None,
            checkpoint_interval: Duration::from_secs(60),
            max_streams: 256,
            stream_idle: Some(Duration::from_secs(600)),
            ring_frames: 4096,
            stats_interval: Duration::from_secs(10),
            events_jsonl: None,
            workers: None,
            stats_file: None,
            shutdown_linger: Duration::from_millis(500),
            projection: None,
            model: None,
            latency_stats: false,
            journal: true,
            batch_workers: true,
        }
    }
}

/// `[ipc]`: iceoryx2 service names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IpcConfig {
    /// Publish-subscribe service of incoming frames.
    pub frames_service: String,
    /// Publish-subscribe service of outgoing unit-motion events.
    pub events_service: String,
    /// Frames a reliable capture ([`crate::ipc::capture::ReliablePublisher`]: `replay`, the
    /// demo) keeps per stream until the daemon acknowledges them durable (about 544 bytes
    /// each: 16384 frames are 8.5 MiB).
    pub resend_frames: usize,
}

/// The most frames [`IpcConfig::resend_frames`] allows (about 570 MB per stream).
pub const MAX_RESEND_FRAMES: usize = 1 << 20;

impl Default for IpcConfig {
    fn default() -> Self {
        Self {
            frames_service: "articulate/frames".into(),
            events_service: "articulate/events".into(),
            resend_frames: 16384,
        }
    }
}

/// `[input]`: how BVH/AMC (and headed CSV) files become frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputConfig {
    /// Keep only these joints (all their channels) or channels (`lowerback.rx`); empty = all.
    pub joints: Vec<String>,
    /// Rotation features: `euler` (as written), `quat` (hemisphere-continuous), `expmap`
    /// (unwrapped exponential map).
    pub features: crate::formats::Features,
    /// Keep the root's translation channels.
    pub root_translation: bool,
}

impl Default for InputConfig {
    fn default() -> Self {
        Self {
            joints: Vec::new(),
            features: crate::formats::Features::Expmap,
            root_translation: true,
        }
    }
}

impl InputConfig {
    /// The read options this section sets (no ASF override, the file's rate).
    pub fn read_options(&self) -> crate::formats::ReadOptions {
        crate::formats::ReadOptions {
            asf: None,
            joints: self.joints.clone(),
            features: self.features,
            root_translation: self.root_translation,
            rate_hz: None,
        }
    }
}

/// Which model `segment` fits (the seed study sec. 5.3 compares all three).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    /// The weak-limit sticky HDP-HMM (`[model]`, L = `model.truncation`).
    #[default]
    StickyHdp,
    /// A finite Bayesian HMM with K = `baseline.states` states by blocked Gibbs: symmetric
    /// Dirichlet rows, the same emission priors.
    BayesHmm,
    /// A maximum-likelihood HMM with K states by Baum-Welch (EM), k-means initialisation.
    MlHmm,
}

/// `[baseline]`: the model kind and the finite HMM baselines (seed study sec. 5.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaselineConfig {
    /// The model `segment` fits.
    pub model: ModelKind,
    /// K, the number of states of the finite HMMs.
    pub states: usize,
    /// a, each transition row of the Bayes-HMM is π_j ~ Dir(a, …, a) a priori (π₀ too).
    pub row_concentration: f64,
    /// ε, the ML-HMM's covariance regulariser: Σ_k = (weighted scatter)/n_k + ε I.
    pub epsilon: f64,
    /// Lloyd iterations of the finite HMMs' k-means initialisation.
    pub kmeans_iterations: usize,
    /// k-means runs from fresh k-means++ seeds; the one with the least within-cluster sum of
    /// squares starts the finite HMMs.
    pub kmeans_restarts: usize,
}

impl Default for BaselineConfig {
    fn default() -> Self {
        Self {
            model: ModelKind::StickyHdp,
            states: 12,
            row_concentration: 1.0,
            epsilon: 1e-4,
            kmeans_iterations: 20,
            kmeans_restarts: 5,
        }
    }
}

/// A value as an error shows it (a float like `1e300` in exponent form).
trait Shown {
    fn shown(&self) -> String;
}

impl Shown for f64 {
    fn shown(&self) -> String {
        crate::formats::shown(*self)
    }
}

impl Shown for usize {
    fn shown(&self) -> String {
        self.to_string()
    }
}

impl Shown for String {
    fn shown(&self) -> String {
        self.clone()
    }
}

fn check(
    ok: bool,
    key: &'static str,
    value: impl Shown,
    reason: &'static str,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::Value {
            key,
            value: value.shown(),
            reason,
        })
    }
}

/// Checks each count of `counts` (`section.key` and its value) is at most `max`, as `reason`
/// says.
fn at_most(
    counts: &[(&'static str, usize)],
    max: usize,
    reason: &'static str,
) -> Result<(), ConfigError> {
    for &(key, v) in counts {
        check(v <= max, key, v, reason)?;
    }
    Ok(())
}

impl Config {
    /// Parses TOML text (keys not named keep their defaults) and validates it.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, ConfigError> {
        Self::from_toml_str_with(text, path, |_| {})
    }

    /// [`Config::from_toml_str`] with `overrides` applied before the one validation.
    pub fn from_toml_str_with(
        text: &str,
        path: &Path,
        overrides: impl FnOnce(&mut Self),
    ) -> Result<Self, ConfigError> {
        let mut config = Self::parse(text, path)?;
        overrides(&mut config);
        config.validate()?;
        Ok(config)
    }

    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::load_with(Some(path), |_| {})
    }

    /// The file's config, or the defaults without one.
    pub fn load_or_default(path: Option<&Path>) -> Result<Self, ConfigError> {
        Self::load_with(path, |_| {})
    }

    /// The file's config (or the defaults without one) with `overrides` applied (a binary's
    /// command-line options), then validated: the one place a binary's config is checked.
    pub fn load_with(
        path: Option<&Path>,
        overrides: impl FnOnce(&mut Self),
    ) -> Result<Self, ConfigError> {
        let Some(path) = path else {
            let mut config = Self::default();
            overrides(&mut config);
            config.validate()?;
            return Ok(config);
        };
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str_with(&text, path, overrides)
    }

    /// The first stage: TOML into typed fields, unknown keys and mistyped values rejected.
    fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| {
            // toml's own rendering spans several lines; one line, with the offending one quoted.
            let at = e.span().map(|span| {
                let start = text[..span.start].rfind('\n').map_or(0, |i| i + 1);
                let line = text[start..].lines().next().unwrap_or("").trim();
                let number = text[..span.start].matches('\n').count() + 1;
                format!(" (line {number}: `{line}`)")
            });
            ConfigError::Parse {
                path: path.to_path_buf(),
                message: format!("{}{}", e.message(), at.unwrap_or_default()),
            }
        })
    }

    /// The window's lengths in frames at `keywords.frame_rate_hz` (rounded; a tick at least one
    /// frame).
    pub fn window_frames(&self) -> WindowFrames {
        let rate = self.keywords.frame_rate_hz;
        let w = &self.window;
        let n = |s: f64| (s * rate).round().max(0.0) as usize;
        WindowFrames {
            frames: n(w.seconds),
            tick: n(w.tick_s).max(1),
            settle: n(w.settle_s),
            fit: n(w.fit_s),
            birth: if w.birth_s > 0.0 {
                n(w.birth_s).max(1)
            } else {
                0
            },
            birth_span: n(0.25).max(1),
        }
    }

    /// Checks every range once.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_reduce()?;
        self.validate_model()?;
        self.validate_chunker()?;
        self.validate_keywords()?;
        self.validate_bouts()?;
        self.validate_window()?;
        self.validate_daemon()?;
        self.validate_baseline()
    }

    /// The ranges of `[reduce]`.
    fn validate_reduce(&self) -> Result<(), ConfigError> {
        let r = &self.reduce;
        check(
            r.variance_kept > 0.0 && r.variance_kept <= 1.0,
            "reduce.variance_kept",
            r.variance_kept,
            "must be in (0, 1]",
        )?;
        check(
            r.dims.is_none_or(|d| d.get() <= crate::frame::MAX_CHANNELS),
            "reduce.dims",
            r.dims.map_or(0, NonZeroUsize::get),
            "must be at most 1024 (the most channels a recording may have)",
        )?;
        Ok(())
    }

    /// The ranges of `[model]` and `[sampler]`.
    fn validate_model(&self) -> Result<(), ConfigError> {
        let m = &self.model;
        check(
            (1..=MAX_STATES).contains(&m.truncation),
            "model.truncation",
            m.truncation,
            "must be in [1, 1000]",
        )?;
        at_most(
            &[("sampler.sweeps", self.sampler.sweeps)],
            MAX_ITERATIONS,
            "must be at most 10^6",
        )?;
        check(
            m.alpha > 0.0 && m.alpha.is_finite(),
            "model.alpha",
            m.alpha,
            "must be > 0",
        )?;
        check(
            m.gamma > 0.0 && m.gamma.is_finite(),
            "model.gamma",
            m.gamma,
            "must be > 0",
        )?;
        if let Kappa::Fixed(k) = m.kappa {
            check(
                k >= 0.0 && k.is_finite(),
                "model.kappa",
                k,
                "must be \"auto\" or a number >= 0",
            )?;
        }
        check(
            m.state_duration_s > 0.0 && m.state_duration_s <= 86400.0,
            "model.state_duration_s",
            m.state_duration_s,
            "must be > 0 and at most 86400 (a day)",
        )?;
        for (key, v) in [
            ("model.mean_prior_scale", m.mean_prior_scale),
            ("model.cov_prior_scale", m.cov_prior_scale),
            ("model.d_s", m.d_s),
            ("model.d_f", m.d_f),
            ("model.alpha_kappa_shape", m.alpha_kappa_shape),
            ("model.alpha_kappa_rate", m.alpha_kappa_rate),
            ("model.gamma_shape", m.gamma_shape),
            ("model.gamma_rate", m.gamma_rate),
            ("model.rho_a", m.rho_a),
            ("model.rho_b", m.rho_b),
            ("model.ar_prior_frames", m.ar_prior_frames),
            ("model.ar_noise_scale", m.ar_noise_scale),
        ] {
            check(
                v > 0.0 && v.is_finite(),
                key,
                v,
                "must be a finite number > 0",
            )?;
        }
        check(
            m.nu_offset > 1.0 && m.nu_offset.is_finite(),
            "model.nu_offset",
            m.nu_offset,
            "must be > 1 (so the inverse-Wishart prior has a mean)",
        )?;
        check(
            m.cov_jitter >= 0.0 && m.cov_jitter.is_finite(),
            "model.cov_jitter",
            m.cov_jitter,
            "must be a finite number >= 0",
        )?;
        if let EmissionWeight::Fixed(w) = m.emission_weight {
            check(
                w > 0.0 && w <= 1.0,
                "model.emission_weight",
                w,
                "must be \"auto\" or a number in (0, 1]",
            )?;
        }
        check(
            (1..=3).contains(&m.ar_lags),
            "model.ar_lags",
            m.ar_lags,
            "must be in [1, 3]",
        )?;
        Ok(())
    }

    /// The ranges of `[chunker]`.
    fn validate_chunker(&self) -> Result<(), ConfigError> {
        let c = &self.chunker;
        at_most(
            &[
                ("chunker.sweeps", c.sweeps),
                ("chunker.greedy_sweeps", c.greedy_sweeps),
                ("chunker.stream_sweeps", c.stream_sweeps),
                ("chunker.stream_restart_sweeps", c.stream_restart_sweeps),
            ],
            MAX_ITERATIONS,
            "must be at most 10^6",
        )?;
        at_most(
            &[("chunker.restarts", c.restarts)],
            1000,
            "must be at most 1000",
        )?;
        at_most(
            &[
                ("chunker.history_letters", c.history_letters),
                ("chunker.settle_letters", c.settle_letters),
                ("chunker.late_letters", c.late_letters),
                ("chunker.resample_budget", c.resample_budget),
                ("chunker.max_keywords", c.max_keywords),
            ],
            MAX_LETTERS,
            "must be at most 10^6",
        )?;
        check(
            c.beta > 0.0 && c.beta.is_finite(),
            "chunker.beta",
            c.beta,
            "must be > 0",
        )?;
        for (key, alpha) in [
            ("chunker.bigram_alpha0", c.bigram_alpha0),
            ("chunker.bigram_alpha1", c.bigram_alpha1),
        ] {
            check(
                alpha == 0.0 || (BIGRAM_ALPHA_MIN..=BIGRAM_ALPHA_MAX).contains(&alpha),
                key,
                alpha,
                "must be 0 (chosen by MDL) or in [0.0625, 1048576]",
            )?;
        }
        check(
            c.beta_start > 0.0 && c.beta_start.is_finite(),
            "chunker.beta_start",
            c.beta_start,
            "must be > 0",
        )?;
        check(
            c.anneal_sweeps <= c.sweeps,
            "chunker.anneal_sweeps",
            c.anneal_sweeps,
            "must be <= chunker.sweeps",
        )?;
        check(
            c.restarts >= 1,
            "chunker.restarts",
            c.restarts,
            "must be >= 1",
        )?;
        check(
            (0.0..=1.0).contains(&c.init_boundary_prob),
            "chunker.init_boundary_prob",
            c.init_boundary_prob,
            "must be in [0, 1]",
        )?;
        check(
            c.settle_letters >= 1,
            "chunker.settle_letters",
            c.settle_letters,
            "must be >= 1",
        )?;
        check(
            c.history_letters > 2 * c.settle_letters + c.late_letters,
            "chunker.history_letters",
            c.history_letters,
            "must be > 2 * chunker.settle_letters + chunker.late_letters",
        )?;
        check(
            c.max_keywords >= 1,
            "chunker.max_keywords",
            c.max_keywords,
            "must be >= 1",
        )?;
        Ok(())
    }

    /// The ranges of `[keywords]`.
    fn validate_keywords(&self) -> Result<(), ConfigError> {
        let k = &self.keywords;
        check(
            k.min_count >= 1,
            "keywords.min_count",
            k.min_count,
            "must be >= 1",
        )?;
        check(
            (0.0..=1.0).contains(&k.r_tau),
            "keywords.r_tau",
            k.r_tau,
            "must be in [0, 1]",
        )?;
        check(
            (0.0..0.5).contains(&k.duration_trim),
            "keywords.duration_trim",
            k.duration_trim,
            "must be in [0, 0.5)",
        )?;
        check(
            k.tau_min_s >= 0.0 && k.tau_min_s.is_finite(),
            "keywords.tau_min_s",
            k.tau_min_s,
            "must be a finite number >= 0",
        )?;
        check(
            crate::frame::rate_in_range(k.frame_rate_hz),
            "keywords.frame_rate_hz",
            k.frame_rate_hz,
            "must be in [0.001, 100000]",
        )?;
        Ok(())
    }

    /// The ranges of `[bouts]`.
    fn validate_bouts(&self) -> Result<(), ConfigError> {
        let b = &self.bouts;
        check(
            (0.0..=10.0).contains(&b.max_gap_ratio),
            "bouts.max_gap_ratio",
            b.max_gap_ratio,
            "must be in [0, 10]",
        )?;
        check(
            (1..=8).contains(&b.max_cycle),
            "bouts.max_cycle",
            b.max_cycle,
            "must be in 1-8",
        )?;
        check(
            (0.0..=3600.0).contains(&b.min_run_s),
            "bouts.min_run_s",
            b.min_run_s,
            "must be in [0, 3600]",
        )?;
        check(
            b.min_period_s > 0.0 && b.min_period_s <= 600.0,
            "bouts.min_period_s",
            b.min_period_s,
            "must be in (0, 600]",
        )?;
        check(
            b.min_autocorrelation > 0.0 && b.min_autocorrelation <= 1.0,
            "bouts.min_autocorrelation",
            b.min_autocorrelation,
            "must be in (0, 1]",
        )?;
        Ok(())
    }

    /// The ranges of `[window]`, whose lengths are frames at `keywords.frame_rate_hz`.
    fn validate_window(&self) -> Result<(), ConfigError> {
        let w = &self.window;
        let rate = self.keywords.frame_rate_hz;
        let max_frames = MAX_WINDOW_FRAMES as f64;
        for (key, v) in [
            ("window.seconds", w.seconds),
            ("window.tick_s", w.tick_s),
            ("window.settle_s", w.settle_s),
            ("window.fit_s", w.fit_s),
            ("window.birth_s", w.birth_s),
        ] {
            check(
                v.is_finite() && v >= 0.0 && v * rate <= max_frames,
                key,
                v,
                "must be >= 0 and at most 2^20 frames at keywords.frame_rate_hz",
            )?;
        }
        at_most(
            &[
                ("window.sweeps_per_tick", w.sweeps_per_tick),
                ("window.init_sweeps", w.init_sweeps),
            ],
            MAX_ITERATIONS,
            "must be at most 10^6",
        )?;
        let f = self.window_frames();
        check(
            f.frames >= 2,
            "window.seconds",
            w.seconds,
            "must be >= 2 frames",
        )?;
        check(f.tick >= 1, "window.tick_s", w.tick_s, "must be >= 1 frame")?;
        check(
            f.settle < f.frames,
            "window.settle_s",
            w.settle_s,
            "must be < window.seconds",
        )?;
        check(f.fit >= 2, "window.fit_s", w.fit_s, "must be >= 2 frames")?;
        for (i, &at) in w.refit_at_s.iter().enumerate() {
            check(
                at.is_finite() && at >= w.fit_s && at * rate <= max_frames,
                "window.refit_at_s",
                at,
                "must be >= window.fit_s and at most 2^20 frames",
            )?;
            check(
                i == 0 || at > w.refit_at_s[i - 1],
                "window.refit_at_s",
                at,
                "must be ascending",
            )?;
        }
        check(
            w.memory_half_life_s >= 0.0 && !w.memory_half_life_s.is_nan(),
            "window.memory_half_life_s",
            w.memory_half_life_s,
            "must be >= 0 (inf = never forget)",
        )?;
        Ok(())
    }

    /// The ranges of `[daemon]`.
    fn validate_daemon(&self) -> Result<(), ConfigError> {
        let d = &self.daemon;
        check(
            d.max_streams >= 1,
            "daemon.max_streams",
            d.max_streams,
            "must be >= 1",
        )?;
        check(
            d.max_streams <= MAX_STREAMS,
            "daemon.max_streams",
            d.max_streams,
            "must be at most 65536",
        )?;
        check(
            (1..=MAX_STREAMS).contains(&d.ring_frames),
            "daemon.ring_frames",
            d.ring_frames,
            "must be in [1, 65536]",
        )?;
        check(
            d.workers.is_none_or(|w| w.get() <= 1024),
            "daemon.workers",
            d.workers.map_or(0, NonZeroUsize::get),
            "must be at most 1024",
        )?;
        for (key, interval) in [
            ("daemon.stats_interval_s", d.stats_interval),
            ("daemon.checkpoint_interval_s", d.checkpoint_interval),
        ] {
            check(
                !interval.is_zero() && interval <= MAX_INTERVAL,
                key,
                interval.as_secs_f64(),
                "must be > 0 and at most 86400 (a day)",
            )?;
        }
        if let Some(idle) = d.stream_idle {
            check(
                idle >= Duration::from_millis(100) && idle <= MAX_INTERVAL,
                "daemon.stream_idle_s",
                idle.as_secs_f64(),
                "must be 0 (never) or in [0.1, 86400] (a day)",
            )?;
        }
        check(
            d.shutdown_linger <= Duration::from_secs(60),
            "daemon.shutdown_linger_s",
            d.shutdown_linger.as_secs_f64(),
            "must be in [0, 60]",
        )?;
        check(
            (2..=MAX_RESEND_FRAMES).contains(&self.ipc.resend_frames),
            "ipc.resend_frames",
            self.ipc.resend_frames,
            "must be in [2, 1048576]",
        )?;
        Ok(())
    }

    /// The ranges of `[baseline]` and `[input]`.
    fn validate_baseline(&self) -> Result<(), ConfigError> {
        let b = &self.baseline;
        check(
            (1..=MAX_STATES).contains(&b.states),
            "baseline.states",
            b.states,
            "must be in [1, 1000]",
        )?;
        at_most(
            &[("baseline.kmeans_iterations", b.kmeans_iterations)],
            MAX_ITERATIONS,
            "must be at most 10^6",
        )?;
        at_most(
            &[("baseline.kmeans_restarts", b.kmeans_restarts)],
            1000,
            "must be at most 1000",
        )?;
        check(
            b.row_concentration > 0.0 && b.row_concentration.is_finite(),
            "baseline.row_concentration",
            b.row_concentration,
            "must be a finite number > 0",
        )?;
        check(
            b.epsilon >= 0.0 && b.epsilon.is_finite(),
            "baseline.epsilon",
            b.epsilon,
            "must be a finite number >= 0",
        )?;
        for j in &self.input.joints {
            check(
                !j.trim().is_empty() && !j.contains(','),
                "input.joints",
                format!("{j:?}"),
                "names must be non-empty and hold no comma",
            )?;
        }
        Ok(())
    }
}

/// How typed fields are spelt in TOML, which has no null: an unset path is `""`, an unset count
/// `0`, a duration a number of seconds. Old files keep parsing; serializing writes the same
/// spelling, so `config/default.toml` still names every key.
mod spelt {
    /// `Option<PathBuf>` as a string, `""` = `None`.
    pub mod path {
        use std::path::PathBuf;

        use serde::{Deserialize, Deserializer, Serializer};

        pub fn serialize<S: Serializer>(v: &Option<PathBuf>, s: S) -> Result<S::Ok, S::Error> {
            match v {
                Some(p) => match p.to_str() {
                    Some(text) => s.serialize_str(text),
                    None => Err(serde::ser::Error::custom("path is not UTF-8")),
                },
                None => s.serialize_str(""),
            }
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<PathBuf>, D::Error> {
            let text = String::deserialize(d)?;
            Ok((!text.is_empty()).then(|| PathBuf::from(text)))
        }
    }

    /// `Option<NonZeroUsize>` as an integer, `0` = `None`.
    pub mod count {
        use std::num::NonZeroUsize;

        use serde::{Deserialize, Deserializer, Serializer};

        pub fn serialize<S: Serializer>(v: &Option<NonZeroUsize>, s: S) -> Result<S::Ok, S::Error> {
            s.serialize_u64(v.map_or(0, |n| n.get() as u64))
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(
            d: D,
        ) -> Result<Option<NonZeroUsize>, D::Error> {
            Ok(NonZeroUsize::new(usize::deserialize(d)?))
        }
    }

    /// `Duration` as seconds (a float), which must be finite and not negative.
    pub mod seconds {
        use std::time::Duration;

        use serde::{Deserialize, Deserializer, Serializer};

        pub fn serialize<S: Serializer>(v: &Duration, s: S) -> Result<S::Ok, S::Error> {
            s.serialize_f64(v.as_secs_f64())
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
            let secs = f64::deserialize(d)?;
            Duration::try_from_secs_f64(secs).map_err(|_| {
                serde::de::Error::custom(format!(
                    "{} is not a duration: seconds must be finite and >= 0",
                    crate::formats::shown(secs)
                ))
            })
        }
    }

    /// `Option<Duration>` as seconds (a float, finite and not negative), `0` = `None`.
    pub mod optional_seconds {
        use std::time::Duration;

        use serde::{Deserialize, Deserializer, Serializer};

        pub fn serialize<S: Serializer>(v: &Option<Duration>, s: S) -> Result<S::Ok, S::Error> {
            super::seconds::serialize(&v.unwrap_or(Duration::ZERO), s)
        }

        /// Only `0` itself is `None`: a positive value too small for a `Duration` (1e-300) is
        /// `Some(ZERO)`, so validation refuses it rather than reading it as "never".
        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Duration>, D::Error> {
            let secs = f64::deserialize(d)?;
            let d = super::seconds::deserialize(serde::de::value::F64Deserializer::new(secs))?;
            Ok((secs != 0.0).then_some(d))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_input_defaults_are_the_read_defaults() {
        assert_eq!(
            InputConfig::default().read_options(),
            crate::formats::ReadOptions::default()
        );
    }

    fn default_file() -> String {
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/default.toml"))
            .unwrap()
    }

    #[test]
    fn default_toml_equals_builtin_defaults() {
        let parsed =
            Config::from_toml_str(&default_file(), Path::new("config/default.toml")).unwrap();
        assert_eq!(parsed, Config::default());
    }

    #[test]
    fn default_toml_names_every_key_with_a_comment() {
        // Every key of the serialized defaults appears in the file, each line preceded by a comment.
        let text = default_file();
        let builtin = toml::to_string(&Config::default()).unwrap();
        let value: toml::Table = toml::from_str(&builtin).unwrap();
        for (section, table) in &value {
            assert!(
                text.contains(&format!("[{section}]")),
                "section [{section}] missing"
            );
            for key in table.as_table().unwrap().keys() {
                let lines: Vec<&str> = text.lines().collect();
                let i = lines
                    .iter()
                    .position(|l| l.trim_start().starts_with(&format!("{key} =")))
                    .unwrap_or_else(|| {
                        panic!("key {section}.{key} missing from config/default.toml")
                    });
                assert!(
                    i > 0 && lines[i - 1].trim_start().starts_with('#'),
                    "key {key} has no comment"
                );
            }
        }
    }

    #[test]
    fn unknown_key_is_an_error_naming_the_key() {
        let err = Config::from_toml_str("[model]\nkapa = 2.0\n", Path::new("x.toml")).unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("kapa"), "{msg}");
        let err = Config::from_toml_str("[modle]\n", Path::new("x.toml")).unwrap_err();
        assert!(err.to_string().contains("modle"), "{err}");
    }

    #[test]
    fn partial_file_overrides_only_named_keys() {
        let c = Config::from_toml_str("[model]\nkappa = 5.0\n", Path::new("x.toml")).unwrap();
        assert_eq!(c.model.kappa, Kappa::Fixed(5.0));
        assert_eq!(c.model.alpha, ModelConfig::default().alpha);
        assert_eq!(c.window, WindowConfig::default());
    }

    #[test]
    fn input_section_parses_features_and_checks_joint_names() {
        let c = Config::from_toml_str(
            "[input]\nfeatures = \"quat\"\njoints = [\"root\", \"lowerback.rx\"]\n",
            Path::new("x.toml"),
        )
        .unwrap();
        assert_eq!(c.input.features, crate::formats::Features::Quat);
        assert_eq!(c.input.joints, ["root", "lowerback.rx"]);
        assert!(c.input.root_translation);
        let err = Config::from_toml_str("[input]\nfeatures = \"eul\"\n", Path::new("x.toml"))
            .unwrap_err();
        assert!(err.to_string().contains("eul"), "{err}");
        let err = Config::from_toml_str("[input]\njoints = [\"a,b\"]\n", Path::new("x.toml"))
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid config value input.joints = \"a,b\": names must be non-empty and hold no comma"
        );
    }

    #[test]
    fn streams_chunk_auto_as_unigram_and_keep_an_explicit_objective() {
        assert_eq!(ChunkerConfig::default().objective, ChunkObjective::Auto);
        let c = Config::from_toml_str("[chunker]\nobjective = \"auto\"\n", Path::new("x.toml"))
            .unwrap();
        let stream = c.chunker.for_stream();
        assert_eq!(stream.objective, ChunkObjective::Unigram);
        assert_eq!(
            ChunkerConfig {
                objective: c.chunker.objective,
                ..stream
            },
            c.chunker
        );
        for o in [ChunkObjective::Unigram, ChunkObjective::Bigram] {
            let c = ChunkerConfig {
                objective: o,
                ..ChunkerConfig::default()
            };
            assert_eq!(c.for_stream(), c);
        }
    }

    #[test]
    fn chunker_objective_and_bigram_alphas_are_checked() {
        let c = Config::from_toml_str(
            "[chunker]\nobjective = \"bigram\"\nbigram_alpha1 = 0.0\n",
            Path::new("x.toml"),
        )
        .unwrap();
        assert_eq!(c.chunker.objective, ChunkObjective::Bigram);
        assert_eq!(c.chunker.bigram_alpha1, 0.0);
        let err =
            Config::from_toml_str("[chunker]\nobjective = \"trigram\"\n", Path::new("x.toml"))
                .unwrap_err();
        assert!(err.to_string().contains("trigram"), "{err}");
        let err = Config::from_toml_str("[chunker]\nbigram_alpha0 = 0.01\n", Path::new("x.toml"))
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid config value chunker.bigram_alpha0 = 0.01: must be 0 (chosen by MDL) or in [0.0625, 1048576]"
        );
    }

    #[test]
    fn out_of_range_values_are_rejected_naming_the_key() {
        let err = Config::from_toml_str("[reduce]\nvariance_kept = 1.5\n", Path::new("x.toml"))
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid config value reduce.variance_kept = 1.5: must be in (0, 1]"
        );
    }

    #[test]
    fn unset_paths_and_counts_are_none_and_spelt_as_the_file_spells_them() {
        let c = Config::from_toml_str(
            "[reduce]\ndims = 0\n[daemon]\nstate_dir = \"\"\nworkers = 0\nmodel = \"m.json\"\n",
            Path::new("x.toml"),
        )
        .unwrap();
        assert_eq!(c.reduce.dims, None);
        assert_eq!(c.daemon.state_dir, None);
        assert_eq!(c.daemon.workers, None);
        assert_eq!(c.daemon.model, Some(PathBuf::from("m.json")));
        let c = Config::from_toml_str(
            "[reduce]\ndims = 3\n[daemon]\nworkers = 2\nstats_interval_s = 0.25\n",
            Path::new("x.toml"),
        )
        .unwrap();
        assert_eq!(c.reduce.dims, NonZeroUsize::new(3));
        assert_eq!(c.daemon.workers, NonZeroUsize::new(2));
        assert_eq!(c.daemon.stats_interval, Duration::from_millis(250));
        // What a binary writes for its daemon child reads back as the same config.
        let text = toml::to_string(&c).unwrap();
        assert_eq!(
            Config::from_toml_str(&text, Path::new("y.toml")).unwrap(),
            c
        );
    }

    #[test]
    fn a_mistyped_value_is_one_line_naming_its_line() {
        for (text, says) in [
            (
                "[daemon]\nstats_interval_s = -1.0\n",
                "-1 is not a duration: seconds must be finite and >= 0 (line 2: `stats_interval_s = -1.0`)",
            ),
            ("[daemon]\nworkers = -1\n", "(line 2: `workers = -1`)"),
            ("[daemon]\nstate_dir = 3\n", "(line 2: `state_dir = 3`)"),
        ] {
            let err = Config::from_toml_str(text, Path::new("x.toml")).unwrap_err();
            let msg = err.to_string();
            assert!(msg.ends_with(says), "{msg}");
            assert!(!msg.contains('\n'), "{msg}");
        }
        let err = Config::from_toml_str("[daemon]\nstats_interval_s = 0.0\n", Path::new("x.toml"))
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid config value daemon.stats_interval_s = 0: must be > 0 and at most 86400 (a day)"
        );
    }

    #[test]
    fn kappa_is_auto_or_a_number_and_auto_keeps_the_expected_stay_in_seconds() {
        let parse = |v: &str| {
            Config::from_toml_str(&format!("[model]\nkappa = {v}\n"), Path::new("x.toml"))
        };
        assert_eq!(parse("\"auto\"").unwrap().model.kappa, Kappa::Auto);
        assert_eq!(parse("0").unwrap().model.kappa, Kappa::Fixed(0.0));
        assert_eq!(parse("2.5").unwrap().model.kappa, Kappa::Fixed(2.5));
        for v in ["-1", "nan", "inf"] {
            let err = parse(v).unwrap_err().to_string();
            assert!(
                err.starts_with("invalid config value model.kappa = ")
                    && err.ends_with("must be \"auto\" or a number >= 0"),
                "{v}: {err}"
            );
        }
        let err = parse("\"sticky\"").unwrap_err().to_string();
        assert!(err.contains("expected \"auto\" or a number >= 0"), "{err}");
        for v in ["0", "-1", "1e6", "nan"] {
            let err = Config::from_toml_str(
                &format!("[model]\nstate_duration_s = {v}\n"),
                Path::new("x.toml"),
            )
            .unwrap_err()
            .to_string();
            assert!(err.contains("model.state_duration_s"), "{v}: {err}");
        }
        // The prior's expected stay, (alpha + kappa) / alpha frames, is state_duration_s seconds
        // at every rate; a fixed kappa ignores the rate.
        let m = ModelConfig {
            state_duration_s: 0.5,
            ..ModelConfig::default()
        };
        for rate in [10.0, 30.0, 120.0, 1000.0] {
            let kappa = m.kappa_at(rate);
            let stay_s = (m.alpha + kappa) / m.alpha / rate;
            assert!((stay_s - 0.5).abs() < 1e-12, "{rate}: {stay_s}");
            assert_eq!(m.at_rate(rate).kappa, Kappa::Fixed(kappa));
        }
        // Shorter than a frame: no stickiness at all.
        assert_eq!(m.kappa_at(1.0), 0.0);
        let fixed = ModelConfig {
            kappa: Kappa::Fixed(1.0),
            ..m
        };
        assert_eq!((fixed.kappa_at(10.0), fixed.kappa_at(120.0)), (1.0, 1.0));
    }

    #[test]
    fn the_emission_weight_is_auto_or_a_number_in_zero_to_one() {
        let parse = |v: &str| {
            Config::from_toml_str(
                &format!("[model]\nemission_weight = {v}\n"),
                Path::new("x.toml"),
            )
        };
        assert_eq!(
            parse("\"auto\"").unwrap().model.emission_weight,
            EmissionWeight::Auto
        );
        assert_eq!(
            parse("0.25").unwrap().model.emission_weight,
            EmissionWeight::Fixed(0.25)
        );
        assert_eq!(
            parse("1").unwrap().model.emission_weight,
            EmissionWeight::Fixed(1.0)
        );
        for v in ["0", "-1", "1.5", "nan", "inf"] {
            let err = parse(v).unwrap_err().to_string();
            assert!(
                err.starts_with("invalid config value model.emission_weight = ")
                    && err.ends_with("must be \"auto\" or a number in (0, 1]"),
                "{v}: {err}"
            );
        }
        for v in ["\"bogus\"", "true", "[1.0]"] {
            let err = parse(v).unwrap_err().to_string();
            assert!(
                err.contains("expected \"auto\" or a number in (0, 1]"),
                "{v}: {err}"
            );
            assert!(!err.contains('\n'), "{v}: {err}");
        }
        // The default round-trips through the file format.
        let text = toml::to_string(&Config::default()).unwrap();
        assert!(text.contains("emission_weight = \"auto\""), "{text}");
    }

    #[test]
    fn sizes_durations_and_rates_have_upper_bounds_named_in_the_error() {
        for (text, says) in [
            (
                "[model]\ntruncation = 100000\n",
                "invalid config value model.truncation = 100000: must be in [1, 1000]",
            ),
            (
                "[baseline]\nstates = 100000000\n",
                "invalid config value baseline.states = 100000000: must be in [1, 1000]",
            ),
            (
                "[daemon]\nring_frames = 1000000000\n",
                "invalid config value daemon.ring_frames = 1000000000: must be in [1, 65536]",
            ),
            (
                "[daemon]\ncheckpoint_interval_s = 1e18\n",
                "invalid config value daemon.checkpoint_interval_s = 1e18: must be > 0 and at most 86400 (a day)",
            ),
            (
                "[window]\nfit_s = 1e16\n",
                "invalid config value window.fit_s = 1e16: must be >= 0 and at most 2^20 frames at keywords.frame_rate_hz",
            ),
            (
                "[window]\nseconds = 17477\n",
                "invalid config value window.seconds = 17477: must be >= 0 and at most 2^20 frames at keywords.frame_rate_hz",
            ),
            (
                "[keywords]\nframe_rate_hz = 1e-300\n",
                "invalid config value keywords.frame_rate_hz = 1e-300: must be in [0.001, 100000]",
            ),
            (
                "[sampler]\nsweeps = 1000001\n",
                "invalid config value sampler.sweeps = 1000001: must be at most 10^6",
            ),
            (
                "[chunker]\nsettle_letters = 9223372036854775807\n",
                "invalid config value chunker.settle_letters = 9223372036854775807: must be at most 10^6",
            ),
            (
                "[reduce]\ndims = 1025\n",
                "invalid config value reduce.dims = 1025: must be at most 1024 (the most channels a recording may have)",
            ),
        ] {
            let err = Config::from_toml_str(text, Path::new("x.toml")).unwrap_err();
            assert_eq!(err.to_string(), says);
        }
        // The bounds themselves are accepted: a window of 2^20 frames, a day's interval.
        let c = Config::from_toml_str(
            "[window]\nseconds = 17476\n[daemon]\nstats_interval_s = 86400\n\
             [model]\ntruncation = 1000\n",
            Path::new("x.toml"),
        )
        .unwrap();
        assert_eq!(c.window_frames().frames, 1_048_560);
        // A duration too large for `Duration` at all is refused as it is parsed, shortly.
        let err =
            Config::from_toml_str("[daemon]\nstats_interval_s = 1e300\n", Path::new("x.toml"))
                .unwrap_err();
        assert!(err.to_string().contains("1e300 is not a duration"), "{err}");
    }

    #[test]
    fn overrides_are_validated_with_the_file_once() {
        let c = Config::load_with(None, |c| c.sampler.seed = 9).unwrap();
        assert_eq!(c.sampler.seed, 9);
        let err = Config::load_with(None, |c| c.model.truncation = 0).unwrap_err();
        assert!(err.to_string().contains("model.truncation"), "{err}");
    }

    #[test]
    fn stream_idle_s_of_0_never_releases_and_a_tiny_one_is_refused() {
        let c =
            Config::from_toml_str("[daemon]\nstream_idle_s = 0\n", Path::new("x.toml")).unwrap();
        assert_eq!(c.daemon.stream_idle, None);
        let c =
            Config::from_toml_str("[daemon]\nstream_idle_s = 2.5\n", Path::new("x.toml")).unwrap();
        assert_eq!(c.daemon.stream_idle, Some(Duration::from_millis(2500)));
        let err = Config::from_toml_str("[daemon]\nstream_idle_s = 0.01\n", Path::new("x.toml"))
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid config value daemon.stream_idle_s = 0.01: must be 0 (never) or in [0.1, 86400] (a day)"
        );
    }
}
