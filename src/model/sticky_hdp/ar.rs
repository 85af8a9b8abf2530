//! Autoregressive states in the sticky HDP-HMM (docs/model.md, "Autoregressive states"): the
//! same blocked Gibbs sweep with θ_k = (A_k, Σ_k) drawn from its matrix-normal inverse-Wishart
//! conditional ([`crate::model::mniw`]).
//!
//! A state's statistics are those of its frames' inputs u_t = [y_{t−r}; …; y_{t−1}; y_t]
//! (the sampler's [`SuffStats`] of dimension (r + 1) D), which hold S_xx, S_yx and S_yy of the
//! regressor x_t = [y_{t−r}; …; y_{t−1}; 1] as blocks ([`ArStats::from_inputs`]); so the sweep's
//! accumulator, memory and its decay work unchanged on them.

use nalgebra::DMatrix;
use rand::Rng;

use super::StickyHdpHmm;
use crate::config::{EmissionKind, EmissionWeight, ModelConfig};
use crate::model::ModelError;
use crate::model::emission::EmissionTable;
use crate::model::mniw::{ArPosterior, ArState, ArStats, MniwPrior};
use crate::model::niw::{Gaussian, Priors, SuffStats};
use crate::model::tempering;

/// The autoregressive states of a model and their prior.
#[derive(Debug, Clone)]
pub(super) struct ArEmissions {
    /// r.
    pub lags: usize,
    pub prior: MniwPrior,
    pub states: Vec<ArState>,
    /// The conditional of a state with no frames (the prior itself), factored once: most
    /// states of a settled chain hold none, and each would otherwise factor K₀ and S₀ again.
    pub prior_post: Option<ArPosterior>,
}

impl ArEmissions {
    /// w ln p(y | z, θ) + ln p(θ) over the states that hold frames (`stats` of their inputs; w
    /// the emission weight).
    pub fn ln_joint(&self, stats: &[SuffStats], n_dims: usize, weight: f64) -> f64 {
        self.states
            .iter()
            .zip(stats)
            .filter(|(_, s)| s.n > 0.0)
            .map(|(st, s)| {
                weight * st.ln_lik(&ArStats::from_inputs(s, n_dims, self.lags))
                    + self.prior.ln_density(st)
            })
            .sum()
    }
}

impl StickyHdpHmm {
    /// A model with L = `config.truncation` autoregressive states of the lag order of `prior`
    /// (its regressor holds r frames and a constant). `priors` are the Gaussian priors of the
    /// same data: they scale the covariance jitter, the births' fit and the start of
    /// [`init_from_data`](Self::init_from_data). Every state starts at the prior mean
    /// (A = M₀, Σ = E(Σ)).
    pub fn autoregressive(
        config: &ModelConfig,
        priors: Priors,
        prior: MniwPrior,
    ) -> Result<Self, ModelError> {
        let d = priors.n_dims;
        let p = prior.n_regressors();
        if prior.n_dims() != d || p < d + 1 || !(p - 1).is_multiple_of(d) {
            return Err(ModelError::Prior {
                what: "the autoregressive prior's shape is not D x (rD + 1) for the data's D",
            });
        }
        let lags = (p - 1) / d;
        let mut model = Self::new(config, priors)?;
        let l = model.n_states;
        let cov0 = &prior.s0 / (prior.nu0 - d as f64 - 1.0).max(1.0);
        let s0 = ArState::new(prior.m0.clone(), cov0, 0)?;
        model.n_input = d * (lags + 1);
        model.table = EmissionTable::with_lags(d, lags, l);
        model.stats = vec![SuffStats::new(model.n_input); l];
        model.ar = Some(ArEmissions {
            lags,
            prior,
            states: vec![s0.clone(); l],
            prior_post: None,
        });
        for k in 0..l {
            model.set_ar_state(k, s0.clone());
        }
        Ok(model)
    }

    /// The model `config` asks for: Gaussian states under `priors`, or with `emission = "ar"`
    /// autoregressive states of lag order `ar_lags` under the `auto` MNIW prior
    /// ([`MniwPrior::auto`]) scaled from the reduced data's variances `var` and its sequences
    /// `seqs` (T_i × D row-major; their frame-to-frame differences set the innovation scale),
    /// its emissions tempered by `emission_weight` (fixed, or estimated on `seqs`:
    /// [`tempering::auto_weight`]).
    pub fn from_config(
        config: &ModelConfig,
        priors: Priors,
        var: &[f64],
        seqs: &[&[f64]],
    ) -> Result<Self, ModelError> {
        let mut model = Self::of_family(config, priors, var, seqs)?;
        let weight = match config.emission_weight {
            EmissionWeight::Fixed(w) => w,
            EmissionWeight::Auto => tempering::auto_weight(seqs, model.n_dims, config.lags()),
        };
        if weight != 1.0 {
            model.set_emission_weight(weight);
        }
        Ok(model)
    }

    fn of_family(
        config: &ModelConfig,
        priors: Priors,
        var: &[f64],
        seqs: &[&[f64]],
    ) -> Result<Self, ModelError> {
        match config.emission {
            EmissionKind::Gaussian => Self::new(config, priors),
            EmissionKind::Ar => {
                let diff = crate::reduce::difference_variance(seqs, priors.n_dims);
                let prior = MniwPrior::auto(
                    var,
                    &diff,
                    config.ar_lags,
                    config.ar_prior_frames,
                    config.nu_offset,
                    config.ar_noise_scale,
                )?;
                Self::autoregressive(config, priors, prior)
            }
        }
    }

    /// The autoregressive states, if the model's are.
    pub fn ar_states(&self) -> Option<&[ArState]> {
        self.ar.as_ref().map(|a| &a.states[..])
    }

    /// The autoregressive prior, if the model's states are autoregressive.
    pub fn ar_prior(&self) -> Option<&MniwPrior> {
        self.ar.as_ref().map(|a| &a.prior)
    }

    /// Sets autoregressive θ_k = (A_k, Σ_k) and refreshes its cached factors.
    ///
    /// # Panics
    /// If the model's states are Gaussian or A_k is not D × (rD + 1).
    pub fn set_ar_state(&mut self, k: usize, s: ArState) {
        let ar = self
            .ar
            .as_mut()
            .expect("set_ar_state on a model with Gaussian states");
        self.table.set_ar_state(k, &s);
        ar.states[k] = s;
    }

    /// The autoregressive state that predicts `g`'s mean whatever the previous frames, with
    /// `g`'s covariance (A = [0 … 0, μ]).
    pub(super) fn set_ar_constant(&mut self, k: usize, g: &Gaussian) -> Result<(), ModelError> {
        let (d, q) = (self.n_dims, self.n_input - self.n_dims);
        let mut a = DMatrix::zeros(d, q + 1);
        a.column_mut(q).copy_from(&g.mean);
        self.set_ar_state(k, ArState::new(a, g.cov.clone(), k)?);
        Ok(())
    }

    /// Draws θ_k from its MNIW conditional given the regressor statistics `stats` of its frames
    /// (the prior for none): Σ_k ~ IW(ν_n, S_n), then A_k | Σ_k. A Σ_k that does not factor is
    /// given the configured jitter once, as for Gaussian states.
    pub(super) fn draw_ar_state<R: Rng + ?Sized>(
        &mut self,
        k: usize,
        stats: &ArStats,
        rng: &mut R,
    ) -> Result<(), ModelError> {
        let ar = self.ar.as_mut().expect("autoregressive states");
        // No frames: the cached prior conditional (taken out while self is borrowed below).
        let empty = stats.n == 0.0;
        let cached = if empty { ar.prior_post.take() } else { None };
        let post = match cached {
            Some(post) => post,
            None => ArPosterior::new(&ar.prior, stats, k)?,
        };
        let cov = post.sample_cov(rng);
        let g = self.factorable(cov, k)?;
        let a = post.sample_a(&g.chol, rng);
        if empty {
            self.ar.as_mut().expect("autoregressive states").prior_post = Some(post);
        }
        self.set_ar_state(
            k,
            ArState {
                a,
                cov: g.cov,
                chol: g.chol,
                ln_det: g.ln_det,
            },
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::hamming_error;
    use crate::model::niw::standard_normal_vector;
    use crate::rng::seeded;
    use nalgebra::DVector;
    use rand::RngExt;

    /// Three two-channel VAR(1) regimes whose frames overlap in space (two rotations at
    /// different speeds and directions, a decay to a point): only their dynamics tell them apart.
    fn regimes() -> Vec<DMatrix<f64>> {
        let rot = |w: f64, r: f64| {
            DMatrix::from_row_slice(
                2,
                3,
                &[
                    r * w.cos(),
                    -r * w.sin(),
                    0.0,
                    r * w.sin(),
                    r * w.cos(),
                    0.0,
                ],
            )
        };
        vec![
            rot(0.15, 0.99),
            rot(-0.5, 0.97),
            DMatrix::from_row_slice(2, 3, &[0.8, 0.0, 0.2, 0.0, 0.8, -0.2]),
        ]
    }

    /// A sticky switching VAR(1) chain with noise sd 0.1: frames and true labels.
    fn switching_var(seed: u64, n: usize, p_self: f64) -> (Vec<f64>, Vec<i64>) {
        let a = regimes();
        let mut rng = seeded(seed);
        let mut z = 0usize;
        let mut y = DVector::from_vec(vec![1.0, 0.0]);
        let (mut data, mut labels) = (Vec::with_capacity(2 * n), Vec::with_capacity(n));
        data.extend(y.iter());
        labels.push(0);
        for _ in 1..n {
            if rng.random::<f64>() > p_self {
                z = (z + 1 + rng.random_range(0..a.len() - 1)) % a.len();
            }
            let x = DVector::from_vec(vec![y[0], y[1], 1.0]);
            y = &a[z] * x + standard_normal_vector(2, &mut rng) * 0.1;
            data.extend(y.iter());
            labels.push(z as i64);
        }
        (data, labels)
    }

    /// The model as written (emission weight 1), or with `weight` tempering.
    fn fit_weighted(
        data: &[f64],
        lags: usize,
        sweeps: usize,
        seed: u64,
        weight: EmissionWeight,
    ) -> (StickyHdpHmm, Vec<u32>) {
        let config = ModelConfig {
            truncation: 10,
            emission: EmissionKind::Ar,
            ar_lags: lags,
            emission_weight: weight,
            ..ModelConfig::default()
        };
        let var = crate::reduce::column_variance(data, 2);
        let priors = Priors::from_config(&config, &var).unwrap();
        let mut model = StickyHdpHmm::from_config(&config, priors, &var, &[data]).unwrap();
        assert_eq!(model.lags(), lags);
        let mut rng = seeded(seed);
        model.initialize(&[data], &mut rng).unwrap();
        let mut labels = vec![Vec::new()];
        for _ in 0..sweeps {
            model.sweep(&[data], &mut labels, &mut rng).unwrap();
        }
        (model, labels.pop().unwrap())
    }

    fn fit(data: &[f64], lags: usize, sweeps: usize, seed: u64) -> (StickyHdpHmm, Vec<u32>) {
        fit_weighted(data, lags, sweeps, seed, EmissionWeight::Fixed(1.0))
    }

    /// A state with no frames draws θ from the prior through the cached conditional, also
    /// when the draws alternate with a state's that has frames (whose conditional must not be
    /// the one cached): the cache equals the prior's conditional computed afresh, and 4000
    /// draws' mean Σ and A match E(Σ) = S₀ / (ν₀ − D − 1) and E(A) = M₀ within five standard
    /// errors of the draws themselves.
    #[test]
    fn a_state_without_frames_draws_from_the_cached_prior() {
        let (data, _) = switching_var(6, 1500, 0.99);
        let (mut model, _) = fit(&data, 1, 10, 2);
        let lags = model.lags();
        let full = (0..model.n_states)
            .find(|&k| model.conditional_stats(k).n > 10.0)
            .expect("a state with frames");
        let with_frames = ArStats::from_inputs(model.conditional_stats(full), model.n_dims, lags);
        let (prior, d) = (model.ar.as_ref().unwrap().prior.clone(), model.n_dims);
        let none = ArStats::new(d, prior.n_regressors());
        let fresh = ArPosterior::new(&prior, &none, 1).unwrap();
        let (n, empty) = (4000, (full + 1) % model.n_states);
        let mut rng = seeded(5);
        let (mut covs, mut as_) = (Vec::new(), Vec::new());
        for _ in 0..n {
            model.draw_ar_state(full, &with_frames, &mut rng).unwrap();
            model.draw_ar_state(empty, &none, &mut rng).unwrap();
            let st = &model.ar.as_ref().unwrap().states[empty];
            covs.push(st.cov.clone());
            as_.push(st.a.clone());
        }
        let cached = model.ar.as_ref().unwrap().prior_post.as_ref().unwrap();
        assert_eq!(cached.mean, fresh.mean);
        assert_eq!(cached.scale, fresh.scale);
        assert_eq!(cached.precision_chol, fresh.precision_chol);
        let expect_cov = &prior.s0 / (prior.nu0 - d as f64 - 1.0);
        let check = |draws: &[DMatrix<f64>], expect: &DMatrix<f64>, what: &str| {
            for i in 0..expect.nrows() {
                for j in 0..expect.ncols() {
                    let xs: Vec<f64> = draws.iter().map(|m| m[(i, j)]).collect();
                    let mean = xs.iter().sum::<f64>() / n as f64;
                    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
                    let se = (var / n as f64).sqrt();
                    assert!(
                        (mean - expect[(i, j)]).abs() <= 5.0 * se,
                        "{what}[{i},{j}]: mean {mean} against {} (se {se})",
                        expect[(i, j)]
                    );
                }
            }
        };
        check(&covs, &expect_cov, "Σ");
        check(&as_, &prior.m0, "A");
    }

    #[test]
    fn a_switching_var_chain_is_recovered_with_its_dynamics() {
        for seed in [6, 7, 8] {
            recovers(seed);
        }
    }

    #[test]
    fn the_auto_weight_tempers_a_switching_chain_yet_keeps_its_regimes() {
        // One VAR fit to every regime leaves innovations correlated by the regimes' persistence,
        // so "auto" tempers this chain although its states are exactly VAR (docs/model.md); the
        // regimes are still found.
        for seed in [6, 7, 8] {
            let (data, truth) = switching_var(seed, 3000, 0.99);
            let (model, z) = fit_weighted(&data, 1, 100, 2, EmissionWeight::Auto);
            let w = model.emission_weight();
            assert!(w < 0.5, "seed {seed}: w {w}");
            let pred: Vec<i64> = z.iter().map(|&s| i64::from(s)).collect();
            let h = hamming_error(&truth, &pred);
            assert!(h <= 0.05, "seed {seed}: w {w}, Hamming error {h}");
        }
    }

    fn recovers(seed: u64) {
        let (data, truth) = switching_var(seed, 3000, 0.99);
        let (mut model, z) = fit(&data, 1, 100, 2);
        assert_eq!(z.len(), truth.len());
        let pred: Vec<i64> = z.iter().map(|&s| i64::from(s)).collect();
        let h = hamming_error(&truth, &pred);
        assert!(h <= 0.02, "seed {seed}: Hamming error {h}");
        // Each regime's majority state carries its A to within 0.05, averaged over 20 more
        // sweeps' draws (the posterior mean, not one draw's noise: a single draw of the
        // largest of the D x (D + 1) entries' errors reaches 0.07 on a correct sampler).
        let majority = |z: &[u32], k: usize| {
            let mut votes = [0usize; 10];
            for (t, &s) in truth.iter().zip(z) {
                if *t == k as i64 {
                    votes[s as usize] += 1;
                }
            }
            (0..10).max_by_key(|&j| votes[j]).unwrap()
        };
        let regimes = regimes();
        let mut mean_a: Vec<DMatrix<f64>> = regimes.iter().map(|a| a * 0.0).collect();
        let (mut rng, mut labels) = (seeded(seed + 100), vec![z]);
        let draws = 20;
        for _ in 0..draws {
            model.sweep(&[&data], &mut labels, &mut rng).unwrap();
            let states = model.ar_states().unwrap();
            for (k, m) in mean_a.iter_mut().enumerate() {
                *m += &states[majority(&labels[0], k)].a / draws as f64;
            }
        }
        for (k, (a, m)) in regimes.iter().zip(&mean_a).enumerate() {
            let err = (m - a).abs().max();
            assert!(err < 0.05, "seed {seed}: regime {k}: A off by {err}\n{m}");
        }
    }

    #[test]
    fn gaussian_states_cannot_tell_the_regimes_apart() {
        // The control: the same frames with Gaussian states (positions only) miss the regimes
        // by far, so the recovery above is the dynamics' doing.
        let (data, truth) = switching_var(5, 3000, 0.99);
        let config = ModelConfig {
            truncation: 10,
            ..ModelConfig::default()
        };
        let var = crate::reduce::column_variance(&data, 2);
        let priors = Priors::from_config(&config, &var).unwrap();
        let mut model = StickyHdpHmm::from_config(&config, priors, &var, &[&data]).unwrap();
        let mut rng = seeded(2);
        model.initialize(&[&data], &mut rng).unwrap();
        let mut labels = vec![Vec::new()];
        for _ in 0..60 {
            model.sweep(&[&data], &mut labels, &mut rng).unwrap();
        }
        let pred: Vec<i64> = labels[0].iter().map(|&s| i64::from(s)).collect();
        let h = hamming_error(&truth, &pred);
        assert!(h > 0.2, "Hamming error {h}");
    }

    #[test]
    fn the_first_frames_are_conditioned_on_and_labelled_as_the_next() {
        let (data, _) = switching_var(9, 400, 0.99);
        for lags in 1..=3 {
            let (_, z) = fit(&data, lags, 3, 1);
            assert_eq!(z.len(), 400);
            assert!(z[..lags].iter().all(|&s| s == z[lags]), "lags {lags}");
        }
        // A sequence no longer than the lags has no emitting frame.
        let (mut model, _) = fit(&data, 2, 1, 1);
        let mut labels = vec![Vec::new()];
        let short = &data[..4];
        assert!(matches!(
            model.sweep(&[short], &mut labels, &mut seeded(1)),
            Err(ModelError::NoData)
        ));
    }

    /// A continuous chain through the regimes of `schedule`, `block` frames each (noise sd 0.1).
    fn scheduled(schedule: &[usize], block: usize, seed: u64) -> (Vec<f64>, Vec<i64>) {
        let a = regimes();
        let mut rng = seeded(seed);
        let mut y = DVector::from_vec(vec![1.0, 0.0]);
        let (mut data, mut labels) = (Vec::new(), Vec::new());
        for &z in schedule {
            for _ in 0..block {
                let x = DVector::from_vec(vec![y[0], y[1], 1.0]);
                y = &a[z] * x + standard_normal_vector(2, &mut rng) * 0.1;
                data.extend(y.iter());
                labels.push(z as i64);
            }
        }
        (data, labels)
    }

    /// An AR model fitted to 2400 frames of regimes 0 and 2 that remembers them, then swept 5
    /// times on `window`: the model, its labels and its generator.
    fn remembering_two_regimes(
        window: &[f64],
        seed: u64,
    ) -> (StickyHdpHmm, Vec<Vec<u32>>, crate::rng::SeedRng) {
        let config = ModelConfig {
            truncation: 10,
            emission: EmissionKind::Ar,
            ..ModelConfig::default()
        };
        let (start, _) = scheduled(&[0, 2].repeat(12), 100, seed);
        let var = crate::reduce::column_variance(&start, 2);
        let priors = Priors::from_config(&config, &var).unwrap();
        let mut model = StickyHdpHmm::from_config(&config, priors, &var, &[&start]).unwrap();
        model.enable_memory();
        let mut rng = seeded(seed);
        model.initialize(&[&start], &mut rng).unwrap();
        let mut labels = vec![Vec::new()];
        for _ in 0..60 {
            model.sweep(&[&start], &mut labels, &mut rng).unwrap();
        }
        model.absorb_sequence(&start, &labels[0], &mut rng);
        for _ in 0..5 {
            model.sweep(&[window], &mut labels, &mut rng).unwrap();
        }
        (model, labels, rng)
    }

    #[test]
    fn a_regime_never_seen_is_given_its_own_state_by_a_birth() {
        // Memory holds 2400 frames of regimes 0 and 2; the window then shows regime 1, whose
        // frames overlap regime 0's in space: only its dynamics tell it apart, so the birth's
        // fit and its collapsed score must be the autoregressive ones.
        let mut born = 0;
        for seed in 0..3u64 {
            let (window, truth) = scheduled(&[0, 1, 2, 1], 100, seed + 10);
            let (mut model, mut labels, mut rng) = remembering_two_regimes(&window, seed);
            for _ in 0..5 {
                if model
                    .propose_birth(&window, &mut labels[0], 20, &mut rng)
                    .unwrap()
                    .is_some()
                {
                    born += 1;
                }
                model.sweep(&[&window], &mut labels, &mut rng).unwrap();
            }
            // Regime 1's 200 frames in one state that holds at most 20 of the 200 others.
            let separated = |z: &[u32]| {
                let new = z[150];
                let of = |want: bool| {
                    truth
                        .iter()
                        .zip(z)
                        .filter(|(t, s)| (**t == 1) == want && **s == new)
                        .count()
                };
                of(true) >= 180 && of(false) <= 20
            };
            assert!(separated(&labels[0]), "seed {seed}: {:?}", labels[0]);
        }
        // Accepted births that label the new regime right. (The sampler alone often separates
        // it too here: a free AR state's prior draw continues the newest frame, close enough to
        // a smooth regime to be tried; the births' refusals are checked below.)
        assert!(born >= 2, "{born} births");
    }

    #[test]
    fn no_state_is_born_for_regimes_the_states_explain() {
        // The collapsed MNIW score's Occam factor: on windows of known regimes every proposal
        // is refused.
        for seed in 0..3u64 {
            let (window, _) = scheduled(&[0, 2, 0, 2], 100, seed + 10);
            let (mut model, mut labels, mut rng) = remembering_two_regimes(&window, seed);
            for _ in 0..5 {
                let b = model
                    .propose_birth(&window, &mut labels[0], 20, &mut rng)
                    .unwrap();
                assert!(b.is_none(), "seed {seed}: {b:?}");
                model.sweep(&[&window], &mut labels, &mut rng).unwrap();
            }
        }
    }
}
