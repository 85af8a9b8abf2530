//! Births: how a stream's model opens a state for a motion it has never seen (docs/model.md,
//! "Births").
//!
//! The weak-limit sampler cannot do it alone. A state without frames has β_k ~ Gamma(γ/L)
//! (normalised) and π_jk ~ Beta(αβ_k, ·), both astronomically small, and its θ_k is a draw from
//! the broad prior, so the forward sampling never moves a frame into it; in a batch fit every
//! state starts with frames, but a stream's states are those its first seconds supported.
//!
//! A birth is a proposal scored on the posterior with π and θ integrated out, and accepted only
//! when that posterior rises (the rule of the birth moves of memoized variational inference for
//! the HDP-HMM, Hughes, Stephenson and Sudderth 2015, where a birth must raise the objective):
//!
//! 1. the free state k* with the largest β_k (among states with neither window frames nor
//!    memory) is the candidate;
//! 2. its θ* is fitted to `span` consecutive window frames its current states explain badly
//!    (a stretch drawn at random from the tenth with the lowest summed ln N(y_t | θ_{z_t})): μ*
//!    their mean, Σ* the inverse-Wishart posterior mode given μ*;
//! 3. one backward pass and forward draw over the window, with θ* in k* and the transitions into
//!    k* opened to their conditional mean after one observed entry, marks the frames k* would
//!    take; the proposal moves those frames to k* and keeps every other label;
//! 4. the gain is Δ ln p(y | z) + Δ ln p(z | β): the emission term with θ collapsed under the
//!    conjugate Normal-inverse-Wishart prior of the same scale (μ | Σ ~ N(μ₀, Σ/κ₀), κ₀ matching
//!    the prior's mean spread tr E[Σ] / tr Σ₀), over window + memory statistics of every state
//!    the move touches; the transition term with π collapsed (Dirichlet-multinomial with
//!    pseudo-counts αβ_k + κ δ_jk + memory's n_jk). Its Occam factors keep a state from being
//!    born for frames the present states explain; paying the entries into k* at the tiny αβ_k*
//!    keeps it from being born for a few odd frames;
//! 5. accepted, the parameters (β, π, θ) are drawn given the new labels, so the next sweep sees
//!    the state with its frames; rejected, nothing changes.

use rand::{Rng, RngExt};

use super::StickyHdpHmm;
use crate::model::ModelError;
use crate::model::hyper::ln_restaurant;
use crate::model::memory::Memory;
use crate::model::messages::{FlushSubnormals, backward, sample_forward};
use crate::model::mniw::{ArPosterior, ArState, ArStats};
use crate::model::niw::{Gaussian, Priors, SuffStats, ln_mvgamma};

/// An accepted birth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Birth {
    /// The state that was opened.
    pub state: usize,
    /// Window frames it took.
    pub frames: usize,
    /// The rise of the collapsed log posterior that accepted it (nats).
    pub gain: f64,
}

/// A proposed state's parameters.
enum Theta {
    Gaussian(Gaussian),
    Ar(ArState),
}

/// The conjugate Normal-inverse-Wishart prior a birth is scored with: μ | Σ ~ N(μ₀, Σ/κ₀),
/// Σ ~ IW(ν, νΔ), with the sampler's μ₀, ν, Δ.
struct Conjugate<'a> {
    priors: &'a Priors,
    kappa0: f64,
    ln_det_psi0: f64,
    ln_mvgamma_nu0: f64,
}

impl<'a> Conjugate<'a> {
    fn new(priors: &'a Priors) -> Self {
        let d = priors.n_dims as f64;
        let psi_trace = (&priors.delta * priors.nu).trace();
        // E[Σ] under IW(ν, νΔ) is νΔ / (ν − D − 1) when that exists.
        let mean_cov_trace = psi_trace / (priors.nu - d - 1.0).max(1.0);
        let kappa0 = mean_cov_trace / priors.sigma0.trace();
        let ln_det_psi0 = 2.0
            * priors
                .scale_chol()
                .diagonal()
                .iter()
                .map(|x| x.ln())
                .sum::<f64>();
        Self {
            priors,
            kappa0,
            ln_det_psi0,
            ln_mvgamma_nu0: ln_mvgamma(priors.n_dims, priors.nu / 2.0),
        }
    }

    /// ln p(Y) of frames with statistics `s`, θ integrated out (0 for no frames). Counts may be
    /// fractional (decayed memory).
    fn ln_marginal(&self, s: &SuffStats, state: usize) -> Result<f64, ModelError> {
        if s.n <= 1e-9 {
            return Ok(0.0);
        }
        let pr = self.priors;
        let d = pr.n_dims;
        let (n, k0) = (s.n, self.kappa0);
        let kn = k0 + n;
        let nun = pr.nu + n;
        let mean = &s.sum / n;
        let dev = &mean - &pr.mu0;
        // Ψ_n = νΔ + S + (κ₀ n / κ_n)(ȳ − μ₀)(ȳ − μ₀)ᵀ, S the scatter about ȳ.
        let mut psi = &pr.delta * pr.nu + &s.outer - &mean * s.sum.transpose();
        psi += &dev * dev.transpose() * (k0 * n / kn);
        let psi = (&psi + psi.transpose()) * 0.5;
        let chol = nalgebra::Cholesky::new(psi).ok_or(ModelError::Cholesky { state })?;
        let ln_det_psin = 2.0 * chol.l().diagonal().iter().map(|x| x.ln()).sum::<f64>();
        let df = d as f64;
        Ok(
            -0.5 * n * df * std::f64::consts::PI.ln() + ln_mvgamma(d, nun / 2.0)
                - self.ln_mvgamma_nu0
                + 0.5 * pr.nu * self.ln_det_psi0
                - 0.5 * nun * ln_det_psin
                + 0.5 * df * (k0 / kn).ln(),
        )
    }
}

impl StickyHdpHmm {
    /// Proposes a birth on the window `data` (one sequence, following memory's newest frame)
    /// whose labels of the last sweep are `labels` (see the module docs); `span` is the length in
    /// frames of the stretch θ* is fitted to. Returns the birth if accepted; `labels` then hold
    /// the new labels and the parameters are drawn given them. A model that does not adapt, has
    /// no free state or too short a window proposes nothing.
    pub fn propose_birth<R: Rng + ?Sized>(
        &mut self,
        data: &[f64],
        labels: &mut [u32],
        span: usize,
        rng: &mut R,
    ) -> Result<Option<Birth>, ModelError> {
        let (d, l, r) = (self.n_dims, self.n_states, self.lags());
        let n_frames = data.len() / d;
        // Enough frames to fit θ*: D + 2 for a covariance, and as many as A has columns.
        let span = span.max(self.n_input + 2);
        if !self.adapt || self.fixed_beta || n_frames < 2 * span + r || labels.len() != n_frames {
            return Ok(None);
        }
        let pred = self
            .memory
            .as_ref()
            .and_then(Memory::last)
            .map(|z| z as usize);
        // 1.
        let Some(kb) = self.birth_candidate(pred) else {
            return Ok(None);
        };
        // 2.-3.
        let theta = self.birth_theta(data, labels, span, kb, rng)?;
        let mut z_prop = self.birth_draw(data, kb, &theta, pred, rng);
        // The proposal: the frames k* took move to it, every other label stays (the first r,
        // conditioned on, follow the first emitting frame).
        let mut moved = vec![SuffStats::new(self.n_input); l];
        let mut born = 0usize;
        for t in r..n_frames {
            let z = labels[t];
            if z_prop[t] as usize == kb {
                moved[z as usize].add(&data[(t - r) * d..(t + 1) * d]);
                born += 1;
            } else {
                z_prop[t] = z;
            }
        }
        let first = z_prop[r];
        z_prop[..r].fill(first);
        if born == 0 {
            return Ok(None);
        }
        // 4.
        let (old_trans, old_init) = (self.n_trans.clone(), self.n_init.clone());
        let gain = self.emission_gain(&mut moved, kb)?
            + self.transition_gain(data, &z_prop, pred, &old_trans, &old_init);
        if gain > 0.0 {
            // 5. Accepted: the parameters given the new labels.
            labels.copy_from_slice(&z_prop);
            self.acc.write_to(&mut self.stats);
            self.sample_parameters(rng)?;
            Ok(Some(Birth {
                state: kb,
                frames: born,
                gain,
            }))
        } else {
            self.n_trans = old_trans;
            self.n_init = old_init;
            Ok(None)
        }
    }

    /// Step 1: the free state (no window frames, no memory, not the window's predecessor) with
    /// the largest β.
    fn birth_candidate(&self, pred: Option<usize>) -> Option<usize> {
        let mem = self.memory.as_ref();
        let mem_mass = |k: usize| mem.map_or(0.0, |m| m.mass(k));
        (0..self.n_states)
            .filter(|&k| self.stats[k].n == 0.0 && mem_mass(k) == 0.0 && Some(k) != pred)
            .max_by(|&a, &b| self.beta[a].total_cmp(&self.beta[b]))
    }

    /// Step 2: θ* fitted to a stretch of `span` window frames drawn from the tenth its states
    /// explain worst (only emitting frames: the first r are conditioned on).
    fn birth_theta<R: Rng + ?Sized>(
        &self,
        data: &[f64],
        labels: &[u32],
        span: usize,
        kb: usize,
        rng: &mut R,
    ) -> Result<Theta, ModelError> {
        let (d, lags) = (self.n_dims, self.lags());
        let n_frames = data.len() / d - lags;
        let mut row = vec![0.0; self.n_pad];
        let mut ln_fit = Vec::with_capacity(n_frames);
        for (t, &z) in labels[lags..].iter().enumerate() {
            self.table
                .ln_lik_row(&data[t * d..t * d + self.n_input], &mut row);
            ln_fit.push(row[z as usize]);
        }
        // sums[a] = Σ ln_fit[a..a + span].
        let n_starts = n_frames + 1 - span;
        let mut sums = Vec::with_capacity(n_starts);
        let mut run: f64 = ln_fit[..span].iter().sum();
        sums.push(run);
        for t in span..n_frames {
            run += ln_fit[t] - ln_fit[t - span];
            sums.push(run);
        }
        // One of the worst tenth of the stretches, at random: a stretch whose birth was refused
        // stays in the window for its whole length and must not hide the others.
        let mut order: Vec<usize> = (0..n_starts).collect();
        let decile = (n_starts / 10).max(1);
        order.select_nth_unstable_by(decile - 1, |&a, &b| sums[a].total_cmp(&sums[b]));
        let start = order[rng.random_range(0..decile)];
        let mut fit = SuffStats::new(self.n_input);
        for t in start..start + span {
            fit.add(&data[t * d..t * d + self.n_input]);
        }
        fit.symmetrize();
        fit.scale(self.table.weight());
        if let Some(ar) = &self.ar {
            // The MNIW posterior's mode given the stretch: A = M_n, Σ = S_n / (ν_n + D + 1).
            let post = ArPosterior::new(&ar.prior, &ArStats::from_inputs(&fit, d, lags), kb)?;
            let cov = &post.scale / (post.nu + d as f64 + 1.0);
            return Ok(Theta::Ar(ArState::new(post.mean, cov, kb)?));
        }
        let mean = &fit.sum / fit.n;
        let pr = &self.priors;
        let cov = (fit.scatter_about(&mean) + &pr.delta * pr.nu) / (fit.n + pr.nu + d as f64 + 1.0);
        let cov = (&cov + cov.transpose()) * 0.5;
        Ok(Theta::Gaussian(Gaussian::new(mean, cov, kb)?))
    }

    /// Step 3: one backward pass and forward draw over the window with θ* in k* and the entries
    /// into k* opened to their conditional mean after one observed entry; the parameters are
    /// restored afterwards. Returns the drawn labels.
    fn birth_draw<R: Rng + ?Sized>(
        &mut self,
        data: &[f64],
        kb: usize,
        theta: &Theta,
        pred: Option<usize>,
        rng: &mut R,
    ) -> Vec<u32> {
        let (d, l, p) = (self.n_dims, self.n_states, self.n_pad);
        let mem = self.memory.as_ref();
        let saved = (self.pi.clone(), self.pi_t.clone(), self.pi0.clone());
        let (alpha, kappa) = (self.alpha, self.kappa);
        for j in 0..l {
            if j == kb {
                for k in 0..l {
                    let v = (alpha * self.beta[k] + if k == kb { kappa } else { 0.0 })
                        / (alpha + kappa);
                    self.pi[j * p + k] = v;
                    self.pi_t[k * p + j] = v;
                }
                continue;
            }
            let n_j = self.n_trans[j * l..(j + 1) * l].iter().sum::<u64>() as f64
                + mem.map_or(0.0, |m| m.customers(j));
            let open = (alpha * self.beta[kb] + 1.0) / (alpha + kappa + n_j + 1.0);
            for k in 0..l {
                let v = if k == kb {
                    open
                } else {
                    self.pi[j * p + k] * (1.0 - open)
                };
                self.pi[j * p + k] = v;
                self.pi_t[k * p + j] = v;
            }
        }
        let n0: f64 = self.n_init.iter().sum::<u64>() as f64
            + mem.map_or(0.0, |m| m.initial().iter().sum::<f64>());
        let open0 = (alpha * self.beta[kb] + 1.0) / (alpha + n0 + 1.0);
        for k in 0..l {
            self.pi0[k] = if k == kb {
                open0
            } else {
                self.pi0[k] * (1.0 - open0)
            };
        }
        match theta {
            Theta::Gaussian(g) => self.table.set_state(kb, g),
            Theta::Ar(s) => self.table.set_ar_state(kb, s),
        }
        let r = self.lags();
        let mut z_prop = vec![0u32; data.len() / d];
        {
            let _flush = FlushSubnormals::new();
            let ln_scale = backward(&self.table, &self.pi_t, data, d, &mut self.msg);
            // The opened π and π₀ in log space (the entries into k* were changed above).
            let ln_init: Vec<f64> = match pred {
                Some(j) => self.pi[j * p..j * p + l].iter().map(|v| v.ln()).collect(),
                None => self.pi0[..l].iter().map(|v| v.ln()).collect(),
            };
            let init = match pred {
                Some(j) => &self.pi[j * p..(j + 1) * p],
                None => &self.pi0[..],
            };
            let emit = &mut z_prop[r..];
            sample_forward(
                &self.pi, init, &ln_init, ln_scale, l, p, &self.msg, emit, rng,
            );
        }
        (self.pi, self.pi_t, self.pi0) = saved;
        self.refresh_factors(kb);
        z_prop
    }

    /// Step 4, emissions: Δ ln p(y | z) with θ collapsed, for k* taking the `moved` frames
    /// (per state they came from) over window + memory statistics.
    fn emission_gain(&self, moved: &mut [SuffStats], kb: usize) -> Result<f64, ModelError> {
        let conj = Conjugate::new(&self.priors);
        // ln p(frames) with θ integrated out, for the model's emission family.
        let marginal = |s: &SuffStats, k: usize| match &self.ar {
            None => conj.ln_marginal(s, k),
            Some(ar) => ar
                .prior
                .ln_marginal(&ArStats::from_inputs(s, self.n_dims, ar.lags), k),
        };
        let weight = self.table.weight();
        let mut gain = 0.0;
        let mut taken = SuffStats::new(self.n_input);
        for (k, mv) in moved.iter_mut().enumerate() {
            if mv.n == 0.0 {
                continue;
            }
            mv.symmetrize();
            // Tempered: the moved frames' statistics count w each, as in θ_k's conditional.
            mv.scale(weight);
            // The statistics θ_k was drawn from at the sweep: window + memory (times w).
            let before = self.conditional_stats(k);
            let mut after = before.clone();
            after.n -= mv.n;
            after.sum -= &mv.sum;
            after.outer -= &mv.outer;
            gain += marginal(&after, k)? - marginal(before, k)?;
            taken.n += mv.n;
            taken.sum += &mv.sum;
            taken.outer += &mv.outer;
        }
        Ok(gain + marginal(&taken, kb)?)
    }

    /// Step 4, transitions: Δ ln p(z | β) with π collapsed between the sweep's counts (`old_*`)
    /// and those of `z_prop`, which it leaves in the sweep's counts and statistics.
    fn transition_gain(
        &mut self,
        data: &[f64],
        z_prop: &[u32],
        pred: Option<usize>,
        old_trans: &[u64],
        old_init: &[u64],
    ) -> f64 {
        let ln_pz_old = self.ln_p_labels(old_trans, old_init);
        self.n_trans.fill(0);
        self.n_init.fill(0);
        self.acc.reset(self.n_states, self.n_input);
        self.tally(data, &z_prop[self.lags()..], pred);
        self.ln_p_labels(&self.n_trans, &self.n_init) - ln_pz_old
    }

    /// ln p(z | β) of the window's transition counts with π collapsed, memory's counts part of
    /// each row's Dirichlet parameters: Σ_j [ln Γ(Σ_k a_jk) − ln Γ(Σ_k a_jk + n_j·) +
    /// Σ_k (ln Γ(a_jk + n_jk) − ln Γ(a_jk))], a_jk = αβ_k + κ δ_jk + n^mem_jk (and the initial row).
    fn ln_p_labels(&self, n_trans: &[u64], n_init: &[u64]) -> f64 {
        let l = self.n_states;
        let mem = self.memory.as_ref();
        let params = (self.alpha, &self.beta[..], self.kappa);
        (0..l)
            .map(|j| {
                let prior = mem.map(|m| &m.transitions()[j * l..(j + 1) * l]);
                ln_restaurant(params, &n_trans[j * l..(j + 1) * l], Some(j), prior)
            })
            .sum::<f64>()
            + ln_restaurant(params, n_init, None, mem.map(Memory::initial))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ModelConfig;
    use crate::rng::seeded;
    use nalgebra::DMatrix;
    use nalgebra::DVector;
    use rand_distr::{Distribution, StandardNormal};
    use statrs::function::gamma::ln_gamma;

    #[test]
    fn the_conjugate_marginal_of_one_frame_is_its_student_t_predictive() {
        // D = 1: NIW(μ₀, κ₀, ν, ψ) gives y ~ t_ν(μ₀, ψ (κ₀ + 1) / (κ₀ ν)).
        let priors = Priors::new(
            DVector::from_element(1, 0.3),
            DMatrix::from_element(1, 1, 4.0),
            5.0,
            DMatrix::from_element(1, 1, 0.7),
        )
        .unwrap();
        let conj = Conjugate::new(&priors);
        let (nu, psi, k0) = (5.0, 0.7 * 5.0, conj.kappa0);
        // κ₀ = tr E[Σ] / tr Σ₀ = (ψ / (ν − 2)) / 4.
        assert!((k0 - psi / 3.0 / 4.0).abs() < 1e-12);
        for y in [-2.0, 0.3, 1.5] {
            let mut s = SuffStats::new(1);
            s.add(&[y]);
            let scale2 = psi * (k0 + 1.0) / (k0 * nu);
            let u = (y - 0.3f64).powi(2) / (nu * scale2);
            let t = ln_gamma((nu + 1.0) / 2.0)
                - ln_gamma(nu / 2.0)
                - 0.5 * (nu * std::f64::consts::PI * scale2).ln()
                - (nu + 1.0) / 2.0 * u.ln_1p();
            let ml = conj.ln_marginal(&s, 0).unwrap();
            assert!((ml - t).abs() < 1e-10, "y = {y}: {ml} vs {t}");
        }
    }

    const D: usize = 6;

    /// Cluster c's mean: 0, 6 e₀ and 3 e₁ (the new motion, 3 sd from cluster 0).
    fn mean(c: usize) -> [f64; D] {
        let mut m = [0.0; D];
        match c {
            1 => m[0] = 6.0,
            2 => m[1] = 3.0,
            _ => {}
        }
        m
    }

    /// Frames of cluster `order[i]` (sd 1 per dimension) in blocks of 40.
    fn blocks(order: &[usize], seed: u64) -> Vec<f64> {
        let mut rng = seeded(seed);
        let mut out = Vec::new();
        for &c in order {
            for _ in 0..40 {
                for m in mean(c) {
                    let e: f64 = StandardNormal.sample(&mut rng);
                    out.push(m + e);
                }
            }
        }
        out
    }

    /// A model with memory of 1600 frames of clusters 0 and 1, then swept on `window`.
    fn streaming_model(window: &[f64], seed: u64) -> (StickyHdpHmm, Vec<Vec<u32>>) {
        let start = blocks(&[0, 1].repeat(20), seed);
        let config = ModelConfig {
            truncation: 10,
            ..ModelConfig::default()
        };
        let n = (start.len() / D) as f64;
        let var: Vec<f64> = (0..D)
            .map(|c| {
                let col = start.iter().skip(c).step_by(D);
                let mean = col.clone().sum::<f64>() / n;
                col.map(|v| (v - mean) * (v - mean)).sum::<f64>() / n
            })
            .collect();
        let priors = Priors::from_config(&config, &var).unwrap();
        let mut model = StickyHdpHmm::new(&config, priors).unwrap();
        model.enable_memory();
        let mut rng = seeded(seed);
        model.init_from_data(&[&start], &mut rng).unwrap();
        let mut labels = vec![Vec::new()];
        for _ in 0..30 {
            model.sweep(&[&start], &mut labels, &mut rng).unwrap();
        }
        for (y, &z) in start.chunks_exact(D).zip(&labels[0]) {
            model.absorb(y, z, &mut rng);
        }
        for _ in 0..5 {
            model.sweep(&[window], &mut labels, &mut rng).unwrap();
        }
        (model, labels)
    }

    /// Whether the frames of window blocks 1 and 3 (cluster 2) have a state of their own: at
    /// least 76 of their 80 frames in one state that holds at most 4 of the 80 known frames.
    fn separated(z: &[u32]) -> bool {
        let of = |b: usize| &z[b * 40..(b + 1) * 40];
        let new = of(1)[20];
        let known = of(0).iter().chain(of(2)).filter(|&&s| s == new).count();
        let right = of(1).iter().chain(of(3)).filter(|&&s| s == new).count();
        known <= 4 && right >= 76
    }

    #[test]
    fn a_motion_never_seen_is_given_its_own_state() {
        let mut without = 0;
        for seed in 0..5 {
            let window = blocks(&[0, 2, 1, 2], 100 + seed);
            let (mut model, mut labels) = streaming_model(&window, seed);
            let (mut plain, mut plain_labels) = (model.clone(), labels.clone());
            let mut rng = seeded(seed + 50);
            let mut born = 0;
            for _ in 0..5 {
                if model
                    .propose_birth(&window, &mut labels[0], 10, &mut rng)
                    .unwrap()
                    .is_some()
                {
                    born += 1;
                }
                model.sweep(&[&window], &mut labels, &mut rng).unwrap();
                plain
                    .sweep(&[&window], &mut plain_labels, &mut rng)
                    .unwrap();
            }
            assert!(born >= 1, "seed {seed}: no birth");
            assert!(separated(&labels[0]), "seed {seed}: {:?}", labels[0]);
            without += usize::from(separated(&plain_labels[0]));
        }
        // Without births the sampler leaves the new motion in the known states.
        assert!(without <= 1, "{without} of 5 separated without births");
    }

    #[test]
    fn no_state_is_born_for_motions_the_states_explain() {
        // The gain is a collapsed posterior's, so a proposal fitted to the worst-explained
        // frames can still win now and then by chance: measured 1 of these 200 proposals with
        // the default stickiness (kappa 2.9 at 60 Hz), none with kappa 1 or 6. A criterion
        // 10 nats too lenient (accepting gains above -10) lets 5 of them through.
        let mut born = Vec::new();
        for seed in 0..10 {
            let window = blocks(&[1, 0, 1, 0], 200 + seed);
            let (mut model, mut labels) = streaming_model(&window, seed);
            let mut rng = seeded(seed + 60);
            for attempt in 0..20 {
                if let Some(b) = model
                    .propose_birth(&window, &mut labels[0], 10, &mut rng)
                    .unwrap()
                {
                    born.push((seed, attempt, b));
                }
                model.sweep(&[&window], &mut labels, &mut rng).unwrap();
            }
        }
        assert!(
            born.len() <= 2,
            "{} of 200 proposals born: {born:?}",
            born.len()
        );
    }
}
