//! The weak-limit sticky HDP-HMM and one blocked Gibbs sweep (Fox et al. 2011, Algorithm 3;
//! seed study sec. 2.4).
//!
//! Generative model with truncation L: β ~ Dir(γ/L, …, γ/L); π_j ~ Dir(αβ + κ e_j);
//! π₀ ~ Dir(αβ) (the initial-state distribution is one more restaurant of the franchise,
//! without the sticky bonus); z_1 ~ π₀, z_t ~ π_{z_{t−1}}; θ_k = (μ_k, Σ_k) from the
//! Normal / inverse-Wishart prior of [`super::niw`]; y_t ~ N(μ_{z_t}, Σ_{z_t}).
//!
//! One sweep, in Fox et al.'s order: (1) backward messages and (2) forward sampling of z for
//! every sequence; transition counts n_jk and per-state statistics; (3) table counts
//! m_jk ~ CRT(n_jk, αβ_k + κ δ_jk), override counts w_j ~ Binomial(m_jj, ρ/(ρ + β_j(1 − ρ))),
//! ρ = κ/(α + κ), m̄_jk = m_jk − δ_jk w_j; (4) β ~ Dir(γ/L + m̄_·k); (5) π_j ~
//! Dir(αβ + κ e_j + n_j·), π₀ ~ Dir(αβ + n₀), θ_k from its two conditionals; (6) optionally
//! α + κ, γ and ρ from their Gamma/Beta hyperpriors.
//!
//! **Rolling posterior.** A model with a [`Memory`] (a stream's, see [`super::memory`]) adds the
//! evicted frames' statistics to every conditional: the window's first frame follows the newest
//! evicted frame (z_1 ~ π_{z_last}, counted as a transition, not an initial state), the window's
//! customers are seated after memory's in the table counts, β's m̄ adds memory's informative
//! tables, π_j's counts add memory's n_jk, and θ_k is drawn given window + memory statistics, so a
//! state with memory is never redrawn from its prior.

use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use rand::Rng;
use serde::Serialize;

use super::ModelError;
use super::aligned::AlignedVec;
use super::emission::{EmissionTable, padded};
use super::hyper::{
    binomial, crt_after, dirichlet_ln, ln_restaurant, override_probability, resample_concentration,
    resample_gamma, transition_params,
};
use super::memory::Memory;
use super::messages::{FlushSubnormals, MessageWorkspace, emitting_frames};
use super::mniw::ArStats;
mod ar;
mod birth;
mod dormant;
use ar::ArEmissions;
pub use birth::Birth;

use super::niw::{
    Gaussian, LN_2PI, Priors, StatsAccumulator, SuffStats, sample_cov_given_mean,
    sample_mean_given_cov,
};
use crate::config::ModelConfig;

/// What one sweep reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SweepTrace {
    /// ln p(y | π, π₀, θ) with z summed out, under the parameters the sweep started from.
    pub ln_lik: f64,
    /// ln p(y, z, θ_used | β, α, κ) at the end of the sweep, π and π₀ integrated out (see
    /// `StickyHdpHmm::ln_joint`); `None` when the model does not score its sweeps
    /// ([`StickyHdpHmm::set_scored`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ln_joint: Option<f64>,
    /// States with at least one frame.
    pub states_used: usize,
    /// States with at least 1% of the frames.
    pub states_used_1pct: usize,
    /// α after the sweep.
    pub alpha: f64,
    /// γ after the sweep.
    pub gamma: f64,
    /// κ after the sweep.
    pub kappa: f64,
    /// Wall time of the sweep.
    pub seconds: f64,
}

impl SweepTrace {
    /// The states whose frame count is `used`, and those holding at least 1% of the `total`
    /// frames (the trace's `states_used` and `states_used_1pct`).
    pub(crate) fn occupancy(
        stats: &[SuffStats],
        total: usize,
        used: impl Fn(f64) -> bool,
    ) -> (usize, usize) {
        let used = stats.iter().filter(|s| used(s.n)).count();
        let big = stats.iter().filter(|s| s.n >= 0.01 * total as f64).count();
        (used, big)
    }
}

/// The model: parameters (β, π, π₀, θ), hyperparameters and the sweep's buffers.
#[derive(Debug, Clone)]
pub struct StickyHdpHmm {
    n_dims: usize,
    n_states: usize,
    n_pad: usize,
    /// α, transition concentration.
    alpha: f64,
    /// γ, top-level concentration.
    gamma: f64,
    /// κ, self-transition bonus.
    kappa: f64,
    config: ModelConfig,
    /// β held at uniform (a finite Bayesian HMM, [`StickyHdpHmm::finite`]).
    fixed_beta: bool,
    priors: Priors,
    ln_beta: Vec<f64>,
    beta: Vec<f64>,
    /// π row-major, n_pad × n_pad (zero padding).
    pi: AlignedVec,
    /// π transposed, n_pad × n_pad.
    pi_t: AlignedVec,
    /// ln π, L × L.
    ln_pi: Vec<f64>,
    /// π₀, n_pad.
    pi0: Vec<f64>,
    ln_pi0: Vec<f64>,
    states: Vec<Gaussian>,
    /// Autoregressive states and their prior, when the emissions are autoregressive (`states`
    /// then only start the chain).
    ar: Option<ArEmissions>,
    /// Values of one frame's input to the emission: (r + 1) D for lag order r (D for Gaussian
    /// states). The statistics of a state are those of its frames' inputs.
    n_input: usize,
    table: EmissionTable,
    /// The rolling posterior's memory of evicted frames (streams only).
    memory: Option<Memory>,
    /// Whether a sweep resamples the parameters (else only the labels, given fixed parameters).
    adapt: bool,
    /// Whether a sweep computes its `ln_joint` (a batch fit keeps its best-scored sample).
    scored: bool,
    // Sweep buffers.
    msg: MessageWorkspace,
    /// The sweep's model without its dormant states.
    dormant: dormant::Dormant,
    stats: Vec<SuffStats>,
    /// Window + memory statistics (θ's conditional when there is memory).
    post: Vec<SuffStats>,
    acc: StatsAccumulator,
    n_trans: Vec<u64>,
    n_init: Vec<u64>,
    m_tables: Vec<u64>,
    m_init: Vec<u64>,
    w_override: Vec<u64>,
    params: Vec<f64>,
    ln_row: Vec<f64>,
    row: Vec<f64>,
}

impl StickyHdpHmm {
    /// A model with L = `config.truncation` states for data of the priors' dimension, its
    /// emissions untempered ([`from_config`](Self::from_config) applies `emission_weight`). The
    /// parameters are a neutral start (β uniform, π at its prior mean, every θ_k at the prior
    /// mean); call [`init_from_data`](Self::init_from_data) or set states before sampling. A
    /// `kappa = "auto"` is taken at [`ModelConfig::at_rate`]'s rate when the config was fixed
    /// there, else at the default frame rate ([`crate::config::DEFAULT_FRAME_RATE_HZ`]).
    pub fn new(config: &ModelConfig, priors: Priors) -> Result<Self, ModelError> {
        let n_dims = priors.n_dims;
        let n_states = config.truncation;
        let n_pad = padded(n_states);
        let cov0 = &priors.delta * (priors.nu / (priors.nu - n_dims as f64 - 1.0).max(1.0));
        let g0 = Gaussian::new(priors.mu0.clone(), cov0, 0)?;
        let mut model = Self {
            n_dims,
            n_states,
            n_pad,
            alpha: config.alpha,
            gamma: config.gamma,
            kappa: config.kappa_at(crate::config::DEFAULT_FRAME_RATE_HZ),
            config: config.clone(),
            fixed_beta: false,
            ln_beta: vec![0.0; n_states],
            beta: vec![0.0; n_states],
            pi: AlignedVec::zeros(n_pad * n_pad),
            pi_t: AlignedVec::zeros(n_pad * n_pad),
            ln_pi: vec![0.0; n_states * n_states],
            pi0: vec![0.0; n_pad],
            ln_pi0: vec![0.0; n_states],
            states: vec![g0; n_states],
            ar: None,
            n_input: n_dims,
            table: EmissionTable::new(n_dims, n_states),
            memory: None,
            adapt: true,
            scored: true,
            msg: MessageWorkspace::default(),
            dormant: dormant::Dormant::default(),
            stats: vec![SuffStats::new(n_dims); n_states],
            post: Vec::new(),
            acc: StatsAccumulator::default(),
            n_trans: vec![0; n_states * n_states],
            n_init: vec![0; n_states],
            m_tables: vec![0; n_states * n_states],
            m_init: vec![0; n_states],
            w_override: vec![0; n_states],
            params: vec![0.0; n_states],
            ln_row: vec![0.0; n_states],
            row: vec![0.0; n_states],
            priors,
        };
        let l = n_states as f64;
        let beta = vec![1.0 / l; n_states];
        let mut pi = vec![0.0; n_states * n_states];
        for j in 0..n_states {
            for k in 0..n_states {
                pi[j * n_states + k] = (model.alpha * beta[k]
                    + if j == k { model.kappa } else { 0.0 })
                    / (model.alpha + model.kappa);
            }
        }
        model.set_transitions(&beta, &pi, &beta);
        for k in 0..n_states {
            model.table.set_state(k, &model.states[k]);
        }
        Ok(model)
    }

    /// The finite Bayesian HMM of the seed study's comparison (sec. 5.3, "Bayes-HMM") with
    /// K = `n_states` states: π_j ~ Dir(a, …, a) and π₀ ~ Dir(a, …, a) with a =
    /// `row_concentration`, the same emission priors and start as `config`, and the same blocked
    /// Gibbs sweep. It is this model with β held at uniform (α = aK, so αβ_k = a), κ = 0 and no
    /// hyperparameter resampling: steps 3-4 and 6 of the sweep are skipped.
    pub fn finite(
        config: &ModelConfig,
        priors: Priors,
        n_states: usize,
        row_concentration: f64,
    ) -> Result<Self, ModelError> {
        let finite = ModelConfig {
            truncation: n_states,
            alpha: row_concentration * n_states as f64,
            kappa: crate::config::Kappa::Fixed(0.0),
            resample_hyperparameters: false,
            ..config.clone()
        };
        let mut model = Self::new(&finite, priors)?;
        model.fixed_beta = true;
        Ok(model)
    }

    /// D.
    pub fn n_dims(&self) -> usize {
        self.n_dims
    }

    /// r, the lag order of the states (0 for Gaussian states): the first r frames of every
    /// sequence are conditioned on, and take the label of the frame after them.
    pub fn lags(&self) -> usize {
        self.ar.as_ref().map_or(0, |a| a.lags)
    }

    /// Values of one frame's input to the emission, (r + 1) D: the dimension of the states'
    /// statistics and of memory.
    pub fn n_input(&self) -> usize {
        self.n_input
    }

    /// L, the truncation.
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// β.
    pub fn beta(&self) -> &[f64] {
        &self.beta
    }

    /// π as an L × L row-major matrix.
    pub fn transition_matrix(&self) -> Vec<f64> {
        let l = self.n_states;
        (0..l * l)
            .map(|i| self.pi[(i / l) * self.n_pad + i % l])
            .collect()
    }

    /// π₀.
    pub fn initial_distribution(&self) -> &[f64] {
        &self.pi0[..self.n_states]
    }

    /// θ_k for every state.
    pub fn states(&self) -> &[Gaussian] {
        &self.states
    }

    /// The emission priors.
    pub fn priors(&self) -> &Priors {
        &self.priors
    }

    /// (α, γ, κ) now.
    pub fn hyperparameters(&self) -> (f64, f64, f64) {
        (self.alpha, self.gamma, self.kappa)
    }

    /// Sets β, π (L × L row-major) and π₀ directly (tests, checkpoints).
    pub fn set_transitions(&mut self, beta: &[f64], pi: &[f64], pi0: &[f64]) {
        let (l, p) = (self.n_states, self.n_pad);
        for k in 0..l {
            self.beta[k] = beta[k];
            self.ln_beta[k] = beta[k].ln();
            self.pi0[k] = pi0[k];
            self.ln_pi0[k] = pi0[k].ln();
            for j in 0..l {
                let v = pi[j * l + k];
                self.pi[j * p + k] = v;
                self.pi_t[k * p + j] = v;
                self.ln_pi[j * l + k] = v.ln();
            }
        }
    }

    /// Sets α, γ and κ (a checkpoint of a chain that resamples them).
    pub fn set_hyperparameters(&mut self, alpha: f64, gamma: f64, kappa: f64) {
        self.alpha = alpha;
        self.gamma = gamma;
        self.kappa = kappa;
    }

    /// Sets a Gaussian θ_k and refreshes its cached factors (a model with autoregressive
    /// states keeps it as the start of its chain only).
    pub fn set_state(&mut self, k: usize, g: Gaussian) {
        if self.ar.is_none() {
            self.table.set_state(k, &g);
        }
        self.states[k] = g;
    }

    /// The memory of evicted frames, if the model has one.
    pub fn memory(&self) -> Option<&Memory> {
        self.memory.as_ref()
    }

    /// Gives the model a memory (or takes it away with `None`): from now on the sweeps condition
    /// on it.
    pub fn set_memory(&mut self, memory: Option<Memory>) {
        if memory.is_some() {
            self.ensure_post();
        }
        self.memory = memory;
    }

    /// Gives θ's conditional statistics a buffer of their own (memory and tempering make them
    /// differ from the window's; [`conditional_stats`](Self::conditional_stats)).
    fn ensure_post(&mut self) {
        if self.post.is_empty() {
            self.post = vec![SuffStats::new(self.n_input); self.n_states];
        }
    }

    /// Starts an empty memory if the model has none.
    pub fn enable_memory(&mut self) {
        if self.memory.is_none() {
            self.set_memory(Some(Memory::new(self.n_states, self.n_input)));
        }
    }

    /// Whether sweeps resample the parameters.
    pub fn adapts(&self) -> bool {
        self.adapt
    }

    /// With `false`, sweeps only resample the labels given the current parameters (a frozen
    /// model); with `true` (the default), the whole blocked Gibbs sweep.
    pub fn set_adapt(&mut self, adapt: bool) {
        self.adapt = adapt;
    }

    /// With `false`, sweeps leave [`SweepTrace::ln_joint`] out: a stream's sweeps, which
    /// keep no best sample, then skip its cost (the emission and prior densities of every state
    /// and the label sequence's Dirichlet-multinomial terms, a few percent of a window's sweep).
    /// `true` is the default.
    pub fn set_scored(&mut self, scored: bool) {
        self.scored = scored;
    }

    /// Moves an evicted frame with its (now fixed) label into memory, seated under the current
    /// α, β, κ. `input` is the frame's input ([`n_input`](Self::n_input) values: for lag order
    /// r the r frames before it, then the frame). No-op without memory.
    pub fn absorb<R: Rng + ?Sized>(&mut self, input: &[f64], z: u32, rng: &mut R) {
        debug_assert_eq!(input.len(), self.n_input);
        if let Some(m) = &mut self.memory {
            m.absorb(input, z, (self.alpha, &self.beta, self.kappa), rng);
        }
    }

    /// Absorbs one sequence's frames (`data`, T × D row-major, labelled by `labels`, one per
    /// frame) into memory, as [`absorb`](Self::absorb) each frame with its input; the first r
    /// frames, which a sweep conditions on, are skipped. No-op without memory.
    pub fn absorb_sequence<R: Rng + ?Sized>(&mut self, data: &[f64], labels: &[u32], rng: &mut R) {
        let (d, r, n) = (self.n_dims, self.lags(), self.n_input);
        for (t, &z) in labels.iter().enumerate().skip(r) {
            if (t + 1) * d > data.len() {
                break;
            }
            self.absorb(&data[(t - r) * d..(t - r) * d + n], z, rng);
        }
    }

    /// Ends the sequence memory absorbs (see [`Memory::end_sequence`]).
    pub fn end_memory_sequence(&mut self) {
        if let Some(m) = &mut self.memory {
            m.end_sequence();
        }
    }

    /// Multiplies memory by `factor` (its decay over the frames since the last call).
    pub fn decay_memory(&mut self, factor: f64) {
        if let Some(m) = &mut self.memory {
            m.decay(factor);
        }
    }

    /// Frames of state k in the window at the last sweep.
    pub fn window_count(&self, k: usize) -> f64 {
        self.stats[k].n
    }

    /// Keeps a state free for a motion never seen, after a sweep: states without frames in the
    /// window whose memory decayed below `min_mass` frames are forgotten; then, if every state
    /// still holds memory or window frames, the one without window frames with the least memory
    /// mass (never the window's predecessor) is forgotten too and returned with its mass (the
    /// caller logs it). A forgotten state is drawn from its prior at the next sweep.
    pub fn tidy_memory(&mut self, min_mass: f64) -> Option<(usize, f64)> {
        let mem = self.memory.as_mut()?;
        let l = self.n_states;
        let last = mem.last().map(|z| z as usize);
        let stats = &self.stats;
        let idle = |k: usize| stats[k].n == 0.0 && Some(k) != last;
        for k in 0..l {
            if idle(k) && mem.mass(k) > 0.0 && mem.mass(k) < min_mass {
                mem.forget(k);
            }
        }
        let free = (0..l).any(|k| stats[k].n == 0.0 && mem.mass(k) == 0.0);
        if free {
            return None;
        }
        let pick = (0..l)
            .filter(|&k| idle(k))
            .min_by(|&a, &b| mem.mass(a).total_cmp(&mem.mass(b)))?;
        let mass = mem.mass(pick);
        mem.forget(pick);
        Some((pick, mass))
    }

    /// The statistics θ_k was last drawn from: the window's frames of k at the last sweep plus
    /// memory's (the window's alone without memory), times the emission weight.
    pub fn conditional_stats(&self, k: usize) -> &SuffStats {
        if self.post.is_empty() {
            &self.stats[k]
        } else {
            &self.post[k]
        }
    }

    /// w, the power of each frame's emission density ([`ModelConfig::emission_weight`]).
    pub fn emission_weight(&self) -> f64 {
        self.table.weight()
    }

    /// Tempers the emissions: from now on each frame's density enters as p(y_t | θ_k)^w, in the
    /// messages and in θ_k's conditional (the statistics times w), w in (0, 1].
    pub fn set_emission_weight(&mut self, weight: f64) {
        self.table.set_weight(weight);
        if weight != 1.0 {
            self.ensure_post();
        }
        for k in 0..self.n_states {
            self.refresh_factors(k);
        }
    }

    /// Writes θ_k's cached factors into the emission table again.
    pub(crate) fn refresh_factors(&mut self, k: usize) {
        match &self.ar {
            None => self.table.set_state(k, &self.states[k]),
            Some(ar) => self.table.set_ar_state(k, &ar.states[k]),
        }
    }

    /// The configured start ([`InitMode`](crate::config::InitMode)).
    pub fn initialize<R: Rng + ?Sized>(
        &mut self,
        seqs: &[&[f64]],
        rng: &mut R,
    ) -> Result<(), ModelError> {
        match self.config.init {
            crate::config::InitMode::Kmeans => self.init_from_data(seqs, rng),
            crate::config::InitMode::Prior => self.init_from_prior(rng),
        }
    }

    /// Every θ_k drawn from its prior; β uniform, π at its prior mean.
    pub fn init_from_prior<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Result<(), ModelError> {
        if let Some(ar) = &self.ar {
            let none = ArStats::new(self.n_dims, ar.prior.n_regressors());
            for k in 0..self.n_states {
                self.draw_ar_state(k, &none, rng)?;
            }
            return Ok(());
        }
        for k in 0..self.n_states {
            let (mean, cov) = self.priors.sample_prior(rng);
            let mut g = self.factorable(cov, k)?;
            g.mean = mean;
            self.set_state(k, g);
        }
        Ok(())
    }

    /// A data-driven start: state means by k-means++ (D²) seeding on the frames, every
    /// covariance the inverse-Wishart prior mean, β uniform and π at its prior mean given β.
    /// Any start is valid for the Gibbs sampler; this one shortens burn-in.
    pub fn init_from_data<R: Rng + ?Sized>(
        &mut self,
        seqs: &[&[f64]],
        rng: &mut R,
    ) -> Result<(), ModelError> {
        use rand::RngExt;
        let d = self.n_dims;
        for s in seqs {
            if s.len() % d != 0 {
                return Err(ModelError::Width {
                    expected: d,
                    found: s.len() % d,
                });
            }
        }
        let total: usize = seqs.iter().map(|s| s.len() / d).sum();
        if total == 0 {
            return Err(ModelError::NoData);
        }
        // Candidate frames: a strided subsample of at most 4000 (k-means++ is O(n L)).
        let stride = total.div_ceil(4000).max(1);
        let mut cand: Vec<&[f64]> = Vec::with_capacity(total / stride + 1);
        let mut i = 0usize;
        for s in seqs {
            for y in s.chunks_exact(d) {
                if i.is_multiple_of(stride) {
                    cand.push(y);
                }
                i += 1;
            }
        }
        let mut dist = vec![f64::INFINITY; cand.len()];
        let cov0 = self.states[0].cov.clone();
        let mut chosen = cand[rng.random_range(0..cand.len())];
        for k in 0..self.n_states {
            let g = Gaussian::new(DVector::from_row_slice(chosen), cov0.clone(), k)?;
            if self.ar.is_some() {
                // The autoregressive state that predicts the centre whatever came before: the
                // first sweep labels frames as the Gaussian start would, then A is fitted.
                self.set_ar_constant(k, &g)?;
            }
            self.set_state(k, g);
            let mut sum = 0.0;
            for (dst, y) in dist.iter_mut().zip(&cand) {
                let dd: f64 = y.iter().zip(chosen).map(|(a, b)| (a - b) * (a - b)).sum();
                *dst = dst.min(dd);
                sum += *dst;
            }
            if sum <= 0.0 {
                chosen = cand[rng.random_range(0..cand.len())];
                continue;
            }
            let u = rng.random::<f64>() * sum;
            let mut acc = 0.0;
            let mut pick = cand.len() - 1;
            for (idx, dst) in dist.iter().enumerate() {
                acc += dst;
                if u < acc {
                    pick = idx;
                    break;
                }
            }
            chosen = cand[pick];
        }
        Ok(())
    }

    /// One blocked Gibbs sweep over the sequences (each T_i × D row-major). `labels[i]` is
    /// resized to T_i and overwritten with the sampled z.
    pub fn sweep<R: Rng + ?Sized>(
        &mut self,
        seqs: &[&[f64]],
        labels: &mut [Vec<u32>],
        rng: &mut R,
    ) -> Result<SweepTrace, ModelError> {
        let start = Instant::now();
        let (d, l) = (self.n_dims, self.n_states);
        let r = self.lags();
        assert_eq!(seqs.len(), labels.len(), "one label buffer per sequence");
        super::count_frames(seqs, d)?;
        let total: usize = seqs.iter().map(|s| emitting_frames(s.len(), d, r)).sum();
        if total == 0 {
            return Err(ModelError::NoData);
        }

        // Steps 1-2: messages and states, sequence by sequence; counts and statistics.
        let mut ln_lik = 0.0;
        self.n_trans.fill(0);
        self.n_init.fill(0);
        self.acc.reset(l, self.n_input);
        // With memory, the first sequence (the window) continues from the newest evicted frame.
        let continues = self
            .memory
            .as_ref()
            .and_then(Memory::last)
            .map(|j| j as usize);
        let flush = FlushSubnormals::new();
        self.plan_dormant(continues);
        for (i, (data, z)) in seqs.iter().zip(labels.iter_mut()).enumerate() {
            let n_frames = data.len() / d;
            z.resize(n_frames, 0);
            if n_frames <= r {
                z.fill(0);
                continue;
            }
            let pred = if i == 0 { continues } else { None };
            let (cond, emit) = z.split_at_mut(r);
            ln_lik += self.draw_labels(data, emit, pred, rng);
            cond.fill(emit[0]);
            self.tally(data, emit, pred);
        }
        drop(flush);
        self.acc.write_to(&mut self.stats);
        if self.adapt {
            self.sample_parameters(rng)?;
        }

        let ln_joint = self.scored.then(|| self.ln_joint());
        let (states_used, states_used_1pct) =
            SweepTrace::occupancy(&self.stats, total, |n| n > 0.0);
        Ok(SweepTrace {
            ln_lik,
            ln_joint,
            states_used,
            states_used_1pct,
            alpha: self.alpha,
            gamma: self.gamma,
            kappa: self.kappa,
            seconds: start.elapsed().as_secs_f64(),
        })
    }

    /// Adds one labelled sequence to the sweep's counts (n_jk, or the initial count when the
    /// sequence has no predecessor `pred`) and statistics. `z` labels the sequence's emitting
    /// frames (all but the first r).
    fn tally(&mut self, data: &[f64], z: &[u32], pred: Option<usize>) {
        let l = self.n_states;
        let mut prev = match pred {
            Some(j) => j,
            None => {
                self.n_init[z[0] as usize] += 1;
                usize::MAX
            }
        };
        let d = self.n_dims;
        // Runs of one state go to the statistics together (a sticky chain's runs are long).
        let mut start = 0;
        for (t, &zt) in z.iter().enumerate() {
            let k = zt as usize;
            if prev != usize::MAX {
                self.n_trans[prev * l + k] += 1;
                if k != prev {
                    self.acc.add_frames(prev, &data[start * d..], d, t - start);
                    start = t;
                }
            }
            prev = k;
        }
        self.acc
            .add_frames(prev, &data[start * d..], d, z.len() - start);
    }

    /// Steps 3-6 of the sweep, given this sweep's labels' counts and statistics (and memory's).
    fn sample_parameters<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Result<(), ModelError> {
        let (l, p) = (self.n_states, self.n_pad);
        // Steps 3-4 (and the optional hyperparameter step); a finite HMM keeps β fixed.
        if !self.fixed_beta {
            self.sample_top_level(rng);
        }

        // Step 5: π_j ~ Dir(αβ + κ e_j + n_j·), π₀ ~ Dir(αβ + n₀).
        for j in 0..l {
            transition_params(
                self.alpha,
                &self.beta,
                self.kappa,
                &self.n_trans[j * l..(j + 1) * l],
                Some(j),
                &mut self.params,
            );
            if let Some(m) = &self.memory {
                m.add_transition_counts(Some(j), &mut self.params);
            }
            dirichlet_ln(&self.params, &mut self.ln_row, &mut self.row, rng);
            for k in 0..l {
                self.ln_pi[j * l + k] = self.ln_row[k];
                self.pi[j * p + k] = self.row[k];
                self.pi_t[k * p + j] = self.row[k];
            }
        }
        transition_params(
            self.alpha,
            &self.beta,
            self.kappa,
            &self.n_init,
            None,
            &mut self.params,
        );
        if let Some(m) = &self.memory {
            m.add_transition_counts(None, &mut self.params);
        }
        dirichlet_ln(&self.params, &mut self.ln_pi0, &mut self.row, rng);
        self.pi0[..l].copy_from_slice(&self.row);

        // Step 5: θ_k from Σ | μ (eq. 4) then μ | Σ (eq. 5, corrected eq. 9), given the window's
        // frames and memory's; states with neither from the prior.
        // With a tempered likelihood, θ_k's conditional is the conjugate posterior of the
        // statistics times w.
        let weight = self.table.weight();
        for (k, post) in self.post.iter_mut().enumerate() {
            let w = &self.stats[k];
            post.n = w.n;
            post.sum.copy_from(&w.sum);
            post.outer.copy_from(&w.outer);
            if let Some(m) = &self.memory {
                let r = m.stats(k);
                post.n += r.n;
                post.sum += &r.sum;
                post.outer += &r.outer;
            }
            if weight != 1.0 {
                post.scale(weight);
            }
        }
        if let Some(lags) = self.ar.as_ref().map(|a| a.lags) {
            for k in 0..l {
                let stats = ArStats::from_inputs(self.conditional_stats(k), self.n_dims, lags);
                self.draw_ar_state(k, &stats, rng)?;
            }
            return Ok(());
        }
        for k in 0..l {
            let stats = self.conditional_stats(k);
            let g = if stats.n > 0.0 {
                let cov = sample_cov_given_mean(&self.priors, stats, &self.states[k].mean, k, rng)?;
                let cov = self.factorable(cov, k)?;
                let mean = sample_mean_given_cov(&self.priors, stats, &cov.chol, k, rng)?;
                Gaussian {
                    mean,
                    cov: cov.cov,
                    chol: cov.chol,
                    ln_det: cov.ln_det,
                }
            } else {
                let (mean, cov) = self.priors.sample_prior(rng);
                let mut g = self.factorable(cov, k)?;
                g.mean = mean;
                g
            };
            self.set_state(k, g);
        }
        Ok(())
    }

    /// Steps 3-4: table counts m, overrides w and m̄, then optionally α + κ, γ, ρ (step 7, which
    /// needs this sweep's m and w, so it runs before β and π use them), then β ~ Dir(γ/L + m̄_·k).
    fn sample_top_level<R: Rng + ?Sized>(&mut self, rng: &mut R) {
        let l = self.n_states;
        let mem = self.memory.as_ref();
        // Step 3: auxiliary table counts m, overrides w, informative m̄; with memory, the
        // window's customers are seated after memory's (whose tables stay as seated).
        let mut m_bar = vec![0.0f64; l];
        let mut total_tables = 0u64;
        let mut total_override = 0u64;
        for j in 0..l {
            for k in 0..l {
                let c = self.alpha * self.beta[k] + if j == k { self.kappa } else { 0.0 };
                let before = mem.map_or(0.0, |m| m.transitions()[j * l + k]);
                let m = crt_after(
                    before,
                    self.n_trans[j * l + k],
                    c.max(f64::MIN_POSITIVE),
                    rng,
                );
                self.m_tables[j * l + k] = m;
                total_tables += m;
            }
            let mjj = self.m_tables[j * l + j];
            let w = binomial(
                mjj,
                override_probability(self.alpha, self.kappa, self.beta[j]),
                rng,
            );
            self.w_override[j] = w;
            total_override += w;
        }
        for k in 0..l {
            self.m_init[k] = crt_after(
                mem.map_or(0.0, |m| m.initial()[k]),
                self.n_init[k],
                (self.alpha * self.beta[k]).max(f64::MIN_POSITIVE),
                rng,
            );
            let mut s = self.m_init[k];
            for j in 0..l {
                s += self.m_tables[j * l + k];
            }
            m_bar[k] =
                (s - self.w_override[k]) as f64 + mem.map_or(0.0, |m| m.informative_tables(k));
        }
        if let Some(m) = mem {
            // Memory's (decayed, so fractional) tables enter the hyperparameter step rounded.
            let (tables, overrides) = m.total_tables();
            total_tables += tables.round() as u64;
            total_override += (overrides.round() as u64).min(total_tables);
        }

        // Optional step 7 (needs this sweep's m and w; done before β, π so they use the new values).
        if self.config.resample_hyperparameters {
            let customers: Vec<u64> = (0..l)
                .map(|j| {
                    self.n_trans[j * l..(j + 1) * l].iter().sum::<u64>()
                        + mem.map_or(0, |m| m.customers(j).round() as u64)
                })
                .collect();
            let ak = resample_concentration(
                self.alpha + self.kappa,
                &customers,
                total_tables,
                self.config.alpha_kappa_shape,
                self.config.alpha_kappa_rate,
                rng,
            );
            let rho = super::hyper::beta_draw(
                self.config.rho_a + total_override as f64,
                self.config.rho_b + (total_tables - total_override) as f64,
                rng,
            );
            self.alpha = (ak * (1.0 - rho)).max(1e-12);
            self.kappa = ak * rho;
            let informative = m_bar.iter().sum::<f64>().round() as u64;
            let dishes = m_bar.iter().filter(|&&m| m > 0.0).count() as u64;
            self.gamma = resample_gamma(
                self.gamma,
                informative,
                dishes,
                self.config.gamma_shape,
                self.config.gamma_rate,
                rng,
            )
            .max(1e-12);
        }

        // Step 4: β ~ Dir(γ/L + m̄_·k).
        for k in 0..l {
            self.params[k] = self.gamma / l as f64 + m_bar[k];
        }
        dirichlet_ln(&self.params, &mut self.ln_beta, &mut self.beta, rng);
    }

    /// Σ with its Cholesky factor; on failure, the configured jitter (a multiple of the mean
    /// data-scale diagonal of Δ) is added once, else the error names the state.
    fn factorable(&self, cov: DMatrix<f64>, k: usize) -> Result<Gaussian, ModelError> {
        let mean = DVector::zeros(self.n_dims);
        match Gaussian::new(mean.clone(), cov.clone(), k) {
            Ok(g) => Ok(g),
            Err(e) if self.config.cov_jitter > 0.0 => {
                let scale = self.priors.delta.diagonal().mean();
                let jittered = cov
                    + DMatrix::identity(self.n_dims, self.n_dims)
                        * (self.config.cov_jitter * scale);
                Gaussian::new(mean, jittered, k).map_err(|_| e)
            }
            Err(e) => Err(e),
        }
    }

    /// ln p(y, z, θ_used | β, α, κ) with π and π₀ integrated out: the emission term of the
    /// frames (times the emission weight w: the tempered target the sampler draws from), the prior density of the states that hold frames, and the Dirichlet-multinomial
    /// probability of the label sequence,
    /// Σ_j [ln Γ(Σ_k a_jk) − ln Γ(Σ_k a_jk + n_j·) + Σ_k (ln Γ(a_jk + n_jk) − ln Γ(a_jk))],
    /// a_jk = αβ_k + κ δ_jk (and a_0k = αβ_k for the initial state). Unlike the density of the
    /// sampled π and β, whose tiny weak-limit parameters make it swing by orders of magnitude
    /// from sweep to sweep, this stays comparable between sweeps.
    fn ln_joint(&self) -> f64 {
        let weight = self.table.weight();
        if let Some(ar) = &self.ar {
            return ar.ln_joint(&self.stats, self.n_dims, weight) + self.ln_p_labels_given_beta();
        }
        let d = self.n_dims;
        let df = d as f64;
        let mut lp = 0.0;
        // ln p(y | z, θ) = Σ_k [−½ n_k (D ln 2π + ln|Σ_k|) − ½ tr(Σ_k⁻¹ S_k)], S_k about μ_k,
        // times w for tempered emissions.
        for (g, s) in self.states.iter().zip(&self.stats) {
            if s.n > 0.0 {
                let scatter = s.scatter_about(&g.mean);
                lp += weight
                    * (-0.5 * s.n * (df * LN_2PI + g.ln_det)
                        - 0.5 * trace_inv_times(&g.chol, &scatter));
            }
        }
        lp += self.ln_p_labels_given_beta();
        // ln p(θ_k) for the states in use.
        let pr = &self.priors;
        let s0_chol = pr.sigma0_chol();
        let ln_det0 = 2.0 * s0_chol.diagonal().iter().map(|x| x.ln()).sum::<f64>();
        let psi = &pr.delta * pr.nu;
        let ln_det_psi = 2.0
            * pr.scale_chol()
                .diagonal()
                .iter()
                .map(|x| x.ln())
                .sum::<f64>();
        let nu = pr.nu;
        let ln_mvgamma = super::niw::ln_mvgamma(d, nu / 2.0);
        for (g, s) in self.states.iter().zip(&self.stats) {
            if s.n == 0.0 {
                continue;
            }
            let mut r = &g.mean - &pr.mu0;
            s0_chol.solve_lower_triangular_mut(&mut r);
            lp += -0.5 * (df * LN_2PI + ln_det0 + r.norm_squared());
            lp += 0.5 * nu * ln_det_psi
                - 0.5 * nu * df * std::f64::consts::LN_2
                - ln_mvgamma
                - 0.5 * (nu + df + 1.0) * g.ln_det
                - 0.5 * trace_inv_times(&g.chol, &psi);
        }
        lp
    }
}

impl StickyHdpHmm {
    /// ln p(z | β) of this sweep's labels with π_j and π₀ collapsed (the label term of
    /// `ln_joint`).
    fn ln_p_labels_given_beta(&self) -> f64 {
        let l = self.n_states;
        let params = (self.alpha, &self.beta[..], self.kappa);
        (0..l)
            .map(|j| ln_restaurant(params, &self.n_trans[j * l..(j + 1) * l], Some(j), None))
            .sum::<f64>()
            + ln_restaurant(params, &self.n_init, None, None)
    }
}

/// tr(Σ⁻¹ A) given the Cholesky factor L of Σ: Σ⁻¹ = L⁻ᵀ L⁻¹.
fn trace_inv_times(chol: &DMatrix<f64>, a: &DMatrix<f64>) -> f64 {
    let d = chol.nrows();
    let w = chol
        .solve_lower_triangular(&DMatrix::identity(d, d))
        .expect("positive diagonal");
    let inv = w.transpose() * &w;
    inv.component_mul(a).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::EmissionKind;
    use crate::metrics::hamming_error;
    use crate::rng::seeded;
    use rand::RngExt;
    use rand_distr::{Distribution, StandardNormal};

    /// A seeded sticky Gaussian HMM: states with the given means, isotropic sd, self-transition p.
    fn sticky_hmm(
        seed: u64,
        n_frames: usize,
        means: &[[f64; 3]],
        sd: f64,
        p_self: f64,
    ) -> (Vec<f64>, Vec<i64>) {
        let mut rng = seeded(seed);
        let k = means.len();
        let mut z = rng.random_range(0..k);
        let (mut data, mut labels) = (
            Vec::with_capacity(n_frames * 3),
            Vec::with_capacity(n_frames),
        );
        for _ in 0..n_frames {
            if rng.random::<f64>() > p_self {
                z = (z + 1 + rng.random_range(0..k - 1)) % k;
            }
            labels.push(z as i64);
            for m in means[z] {
                data.push(m + sd * Distribution::<f64>::sample(&StandardNormal, &mut rng));
            }
        }
        (data, labels)
    }

    fn run(data: &[f64], config: &ModelConfig, sweeps: usize, seed: u64) -> (Vec<u32>, SweepTrace) {
        let priors = Priors::from_config(config, &crate::reduce::column_variance(data, 3)).unwrap();
        let mut model = StickyHdpHmm::new(config, priors).unwrap();
        let mut rng = seeded(seed);
        model.initialize(&[data], &mut rng).unwrap();
        let mut labels = vec![Vec::new()];
        let mut last = None;
        for _ in 0..sweeps {
            last = Some(model.sweep(&[data], &mut labels, &mut rng).unwrap());
        }
        (labels.pop().unwrap(), last.unwrap())
    }

    const MEANS: [[f64; 3]; 4] = [
        [0.0, 0.0, 0.0],
        [4.0, 0.0, 1.0],
        [0.0, 4.0, -1.0],
        [3.0, 3.0, 3.0],
    ];

    /// Leaving dormant states out keeps the full model's chain: two chains from one seed at
    /// L = 40 for 4 planted states, one with every state in every pass, take the same labels
    /// in every sweep (a pick can only differ where a draw falls within the tolerance of a
    /// boundary), while most passes leave states out; and the chain recovers the states.
    #[test]
    fn leaving_dormant_states_out_keeps_the_full_models_chain() {
        let (data, truth) = sticky_hmm(23, 3000, &MEANS, 0.7, 0.97);
        let config = ModelConfig {
            truncation: 40,
            ..ModelConfig::default()
        };
        let priors =
            Priors::from_config(&config, &crate::reduce::column_variance(&data, 3)).unwrap();
        let mut models = [true, false].map(|on| {
            let mut m = StickyHdpHmm::new(&config, priors.clone()).unwrap();
            m.set_leave_out_dormant(on);
            m
        });
        let mut rngs = [seeded(4), seeded(4)];
        for (m, rng) in models.iter_mut().zip(rngs.iter_mut()) {
            m.initialize(&[&data], rng).unwrap();
        }
        let mut labels = [vec![Vec::new()], vec![Vec::new()]];
        let (mut differ, sweeps) = (0usize, 60);
        for _ in 0..sweeps {
            for ((m, rng), z) in models
                .iter_mut()
                .zip(rngs.iter_mut())
                .zip(labels.iter_mut())
            {
                m.sweep(&[&data], z, rng).unwrap();
            }
            differ += labels[0][0]
                .iter()
                .zip(&labels[1][0])
                .filter(|(a, b)| a != b)
                .count();
        }
        assert!(differ == 0, "{differ} labels differ over {sweeps} sweeps");
        let (kept, redone) = models[0].dormant_passes();
        assert!(
            kept >= sweeps as u64 / 2 && redone < kept,
            "passes without dormant states: {kept} held, {redone} redone"
        );
        assert_eq!(models[1].dormant_passes(), (0, 0));
        let pred: Vec<i64> = labels[0][0].iter().map(|&s| s as i64).collect();
        let h = hamming_error(&truth, &pred);
        assert!(h < 0.02, "Hamming error {h}");
    }

    #[test]
    fn recovers_planted_states_with_the_study_settings() {
        // Study hyperparameters (α = γ = 0.1, κ = 1), auto priors, L = 10 for 4 true states.
        let (data, truth) = sticky_hmm(21, 2000, &MEANS, 0.7, 0.97);
        let config = ModelConfig {
            truncation: 10,
            ..ModelConfig::default()
        };
        let (z, trace) = run(&data, &config, 80, 3);
        let pred: Vec<i64> = z.iter().map(|&s| s as i64).collect();
        let h = hamming_error(&truth, &pred);
        assert!(
            h < 0.02,
            "Hamming error {h}, states used {}",
            trace.states_used
        );
        assert!(
            trace.states_used_1pct == 4,
            "states with >= 1% of frames: {}",
            trace.states_used_1pct
        );
        assert!(trace.ln_lik.is_finite() && trace.ln_joint.is_some_and(f64::is_finite));
    }

    #[test]
    fn stickiness_separates_overlapping_states_that_kappa_zero_fragments() {
        // Two states 1.6 sd apart that persist for ~100 frames: with a strong κ the sampler keeps
        // long runs; the number of switches it infers is close to the truth.
        let means = [[0.0, 0.0, 0.0], [1.6, 0.0, 0.0]];
        let (data, truth) = sticky_hmm(5, 800, &means, 1.0, 0.99);
        let switches = |z: &[i64]| z.windows(2).filter(|w| w[0] != w[1]).count();
        let true_switches = switches(&truth);
        let sticky = ModelConfig {
            truncation: 6,
            alpha: 1.0,
            kappa: crate::config::Kappa::Fixed(500.0),
            cov_prior_scale: 0.1,
            ..ModelConfig::default()
        };
        let (z, _) = run(&data, &sticky, 60, 1);
        let pred: Vec<i64> = z.iter().map(|&s| s as i64).collect();
        let h = hamming_error(&truth, &pred);
        assert!(h < 0.12, "sticky: Hamming {h}");
        assert!(
            switches(&pred) < 3 * true_switches,
            "sticky: {} switches vs {true_switches}",
            switches(&pred)
        );
        let loose = ModelConfig {
            kappa: crate::config::Kappa::Fixed(0.0),
            ..sticky
        };
        let (z, _) = run(&data, &loose, 60, 1);
        let pred: Vec<i64> = z.iter().map(|&s| s as i64).collect();
        assert!(
            switches(&pred) > 3 * true_switches,
            "without kappa the labels should fragment: {}",
            switches(&pred)
        );
    }

    #[test]
    fn same_seed_same_chain() {
        let (data, _) = sticky_hmm(2, 500, &MEANS, 0.7, 0.95);
        let config = ModelConfig {
            truncation: 8,
            ..ModelConfig::default()
        };
        let (a, ta) = run(&data, &config, 5, 9);
        let (b, tb) = run(&data, &config, 5, 9);
        assert_eq!(a, b);
        assert_eq!(ta.ln_joint, tb.ln_joint);
    }

    #[test]
    fn emission_cache_follows_resampled_states() {
        let (data, _) = sticky_hmm(3, 400, &MEANS, 0.7, 0.95);
        let config = ModelConfig {
            truncation: 5,
            ..ModelConfig::default()
        };
        let priors =
            Priors::from_config(&config, &crate::reduce::column_variance(&data, 3)).unwrap();
        let mut model = StickyHdpHmm::new(&config, priors).unwrap();
        let mut rng = seeded(4);
        model.initialize(&[&data], &mut rng).unwrap();
        let mut labels = vec![Vec::new()];
        model.sweep(&[&data], &mut labels, &mut rng).unwrap();
        let mut row = vec![0.0; model.table.n_pad()];
        let y = &data[..3];
        model.table.ln_lik_row(y, &mut row);
        for (k, g) in model.states().iter().enumerate() {
            assert!(
                (row[k] - g.ln_pdf(y)).abs() < 1e-9,
                "state {k}: cached {} vs {}",
                row[k],
                g.ln_pdf(y)
            );
        }
    }

    #[test]
    fn with_memory_theta_is_conditioned_on_window_plus_evicted_frames() {
        // A batch fit labels 900 frames; the first 600 are then evicted into memory with those
        // labels fixed and a fresh sweep runs on the last 300 (the window). The statistics θ_k is
        // drawn from must be those of the evicted frames (their labels) plus the window's frames
        // (the sweep's new labels), for every state; a state only the evicted frames use keeps a
        // mean near theirs instead of a draw from the prior.
        let means = [[0.0, 0.0, 0.0], [4.0, 0.0, 1.0], [0.0, 4.0, -1.0]];
        let (mut data, _) = sticky_hmm(11, 600, &means, 0.5, 0.97);
        let (window, _) = sticky_hmm(12, 300, &means[..2], 0.5, 0.97);
        data.extend_from_slice(&window);
        let config = ModelConfig {
            truncation: 8,
            ..ModelConfig::default()
        };
        let priors =
            Priors::from_config(&config, &crate::reduce::column_variance(&data, 3)).unwrap();
        let mut model = StickyHdpHmm::new(&config, priors).unwrap();
        let mut rng = seeded(5);
        model.initialize(&[&data], &mut rng).unwrap();
        let mut labels = vec![Vec::new()];
        for _ in 0..30 {
            model.sweep(&[&data], &mut labels, &mut rng).unwrap();
        }
        let fixed = labels[0][..600].to_vec();
        model.enable_memory();
        for (y, &z) in data[..1800].chunks_exact(3).zip(&fixed) {
            model.absorb(y, z, &mut rng);
        }
        let mut wl = vec![Vec::new()];
        model.sweep(&[&data[1800..]], &mut wl, &mut rng).unwrap();
        let mut expected = vec![SuffStats::new(3); 8];
        for (y, &z) in data.chunks_exact(3).zip(fixed.iter().chain(&wl[0])) {
            expected[z as usize].add(y);
        }
        for (k, e) in expected.iter_mut().enumerate() {
            e.symmetrize();
            let got = model.conditional_stats(k);
            assert_eq!(got.n, e.n, "state {k}");
            let scale = e.outer.abs().max().max(1.0);
            assert!((&got.sum - &e.sum).abs().max() <= 1e-9 * scale, "state {k}");
            assert!(
                (&got.outer - &e.outer).abs().max() <= 1e-9 * scale,
                "state {k}"
            );
        }
        // The third true state appears only among the evicted frames.
        let only_evicted = (0..8)
            .find(|&k| model.window_count(k) == 0.0 && expected[k].n > 100.0)
            .expect("a state used only by the evicted frames");
        let e = &expected[only_evicted];
        let mean = &e.sum / e.n;
        let drift = (&model.states()[only_evicted].mean - &mean).norm();
        assert!(
            drift < 0.3,
            "remembered state's mean moved {drift} from its frames' mean"
        );
        // Without memory the same state is redrawn from its prior: far from its frames.
        model.set_memory(None);
        model.sweep(&[&data[1800..]], &mut wl, &mut rng).unwrap();
        let drift = (&model.states()[only_evicted].mean - &mean).norm();
        assert!(drift > 0.3, "a forgotten state stayed at {drift}");
    }

    /// The draws of one parameter of a one-state model over `sweeps` sweeps (after 20) of `data`
    /// (D = 1) with emission weight `w`: μ for Gaussian states, A's lag coefficient for AR(1).
    fn one_state_draws(data: &[f64], emission: EmissionKind, w: f64, sweeps: usize) -> Vec<f64> {
        let config = ModelConfig {
            truncation: 1,
            emission,
            emission_weight: crate::config::EmissionWeight::Fixed(w),
            ..ModelConfig::default()
        };
        let var = crate::reduce::column_variance(data, 1);
        let priors = Priors::from_config(&config, &var).unwrap();
        let mut model = StickyHdpHmm::from_config(&config, priors, &var, &[data]).unwrap();
        assert_eq!(model.emission_weight(), w);
        let mut rng = seeded(3);
        model.initialize(&[data], &mut rng).unwrap();
        let mut labels = vec![Vec::new()];
        let mut draws = Vec::new();
        for i in 0..20 + sweeps {
            model.sweep(&[data], &mut labels, &mut rng).unwrap();
            if i >= 20 {
                draws.push(match model.ar_states() {
                    Some(ar) => ar[0].a[(0, 0)],
                    None => model.states()[0].mean[0],
                });
            }
        }
        draws
    }

    #[test]
    fn a_tempered_state_is_as_uncertain_as_w_times_its_frames_make_it() {
        // One state over n frames: with the density raised to w, θ's conditional is the
        // posterior of w n frames, so a parameter's spread over the chain grows by 1 / √w:
        // Var(μ) ≈ σ² / (w n) for a Gaussian state, Var(a) ≈ σ_e² / (w Σ y²_{t−1}) for AR(1).
        let n = 600;
        let mut rng = seeded(17);
        let iid: Vec<f64> = (0..n)
            .map(|_| 2.0 * Distribution::<f64>::sample(&StandardNormal, &mut rng))
            .collect();
        let mut ar = vec![0.0];
        for t in 1..n {
            let e: f64 = Distribution::<f64>::sample(&StandardNormal, &mut rng);
            ar.push(0.8 * ar[t - 1] + e);
        }
        let variance = |x: &[f64]| {
            let m = x.iter().sum::<f64>() / x.len() as f64;
            x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() - 1) as f64
        };
        let sxx: f64 = ar[..n - 1].iter().map(|y| y * y).sum();
        for (data, emission, sigma2, info) in [
            (&iid, EmissionKind::Gaussian, 4.0, n as f64),
            (&ar, EmissionKind::Ar, 1.0, sxx),
        ] {
            for w in [1.0, 0.25] {
                let got = variance(&one_state_draws(data, emission, w, 1500));
                let want = sigma2 / (w * info);
                assert!(
                    (got / want - 1.0).abs() < 0.2,
                    "{emission:?} w {w}: variance {got}, tempered posterior {want}"
                );
            }
        }
    }

    #[test]
    fn a_tempered_state_is_drawn_from_w_times_window_plus_memory() {
        let (data, _) = sticky_hmm(13, 600, &MEANS, 0.7, 0.97);
        let config = ModelConfig {
            truncation: 6,
            ..ModelConfig::default()
        };
        let priors =
            Priors::from_config(&config, &crate::reduce::column_variance(&data, 3)).unwrap();
        let mut model = StickyHdpHmm::new(&config, priors).unwrap();
        let mut rng = seeded(2);
        model.initialize(&[&data], &mut rng).unwrap();
        model.set_emission_weight(0.4);
        let mut labels = vec![Vec::new()];
        for _ in 0..10 {
            model.sweep(&[&data], &mut labels, &mut rng).unwrap();
        }
        model.enable_memory();
        for (y, &z) in data[..900].chunks_exact(3).zip(&labels[0]) {
            model.absorb(y, z, &mut rng);
        }
        let mut wl = vec![Vec::new()];
        model.sweep(&[&data[900..]], &mut wl, &mut rng).unwrap();
        let mut expected = vec![SuffStats::new(3); 6];
        for (y, &z) in data
            .chunks_exact(3)
            .zip(labels[0][..300].iter().chain(&wl[0]))
        {
            expected[z as usize].add(y);
        }
        for (k, e) in expected.iter_mut().enumerate() {
            e.symmetrize();
            e.scale(0.4);
            let got = model.conditional_stats(k);
            assert!(
                (got.n - e.n).abs() < 1e-9,
                "state {k}: n {} vs {}",
                got.n,
                e.n
            );
            let scale = e.outer.abs().max().max(1.0);
            assert!((&got.sum - &e.sum).abs().max() <= 1e-9 * scale, "state {k}");
            assert!(
                (&got.outer - &e.outer).abs().max() <= 1e-9 * scale,
                "state {k}"
            );
        }
    }

    #[test]
    fn hyperparameter_resampling_runs_and_stays_positive() {
        let (data, truth) = sticky_hmm(8, 1500, &MEANS, 0.7, 0.97);
        let config = ModelConfig {
            truncation: 10,
            resample_hyperparameters: true,
            ..ModelConfig::default()
        };
        let (z, t) = run(&data, &config, 60, 2);
        assert!(t.alpha > 0.0 && t.gamma > 0.0 && t.kappa > 0.0);
        // κ/(α+κ) is pulled towards the data's stickiness (0.97 self-transitions).
        assert!(
            t.kappa / (t.alpha + t.kappa) > 0.5,
            "rho {}",
            t.kappa / (t.alpha + t.kappa)
        );
        let pred: Vec<i64> = z.iter().map(|&s| s as i64).collect();
        assert!(hamming_error(&truth, &pred) < 0.05);
    }
}
