//! The parameters of one sample of a model, as written by `segment --out` and in daemon
//! checkpoints, and the sticky HDP-HMM rebuilt from them.

use serde::{Deserialize, Serialize};

use nalgebra::DMatrix;

use super::mniw::{ArState, MniwPrior};
use super::{Gaussian, MemorySnapshot, MlHmm, ModelError, Priors, StickyHdpHmm};
use crate::config::{EmissionKind, ModelConfig};

/// The parameters of one sample: `segment --out`'s model, and a daemon checkpoint's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelSnapshot {
    /// L.
    pub truncation: usize,
    /// States with at least one frame in this sample, ascending.
    pub states_used: Vec<usize>,
    /// α, γ, κ of the sample.
    pub alpha: f64,
    /// γ.
    pub gamma: f64,
    /// κ.
    pub kappa: f64,
    /// β.
    pub beta: Vec<f64>,
    /// π, L rows of L.
    pub pi: Vec<Vec<f64>>,
    /// π₀.
    pub pi0: Vec<f64>,
    /// μ_k for every state (for autoregressive states, A_k's constant column).
    pub means: Vec<Vec<f64>>,
    /// Σ_k for every state (row-major D × D).
    pub covs: Vec<Vec<Vec<f64>>>,
    /// Autoregressive states: their coefficients and prior (absent for Gaussian states).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ar: Option<ArSnapshot>,
    /// The rolling posterior's memory of evicted frames (a stream's model, or a batch fit saved
    /// for streams), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub memory: Option<MemorySnapshot>,
    /// w, the power of each frame's emission density the model was sampled with (1 when absent).
    #[serde(default = "untempered")]
    pub emission_weight: f64,
}

fn untempered() -> f64 {
    1.0
}

impl ModelSnapshot {
    /// The parameters of `model`; `labels` marks the states used.
    pub fn of(model: &StickyHdpHmm, labels: &[Vec<u32>]) -> Self {
        let (alpha, gamma, kappa) = model.hyperparameters();
        let mut s = Self::from_parts(
            [alpha, gamma, kappa],
            model.beta().to_vec(),
            &model.transition_matrix(),
            model.initial_distribution().to_vec(),
            model.states(),
            labels,
        );
        s.memory = model.memory().map(super::Memory::snapshot);
        s.emission_weight = model.emission_weight();
        if let (Some(states), Some(prior)) = (model.ar_states(), model.ar_prior()) {
            let p = prior.n_regressors();
            s.means = states
                .iter()
                .map(|st| st.a.column(p - 1).iter().copied().collect())
                .collect();
            s.covs = states.iter().map(|st| rows(&st.cov)).collect();
            s.ar = Some(ArSnapshot {
                lags: model.lags(),
                coefficients: states.iter().map(|st| rows(&st.a)).collect(),
                m0: rows(&prior.m0),
                k0: rows(&prior.k0),
                nu0: prior.nu0,
                s0: rows(&prior.s0),
            });
        }
        s
    }

    /// The parameters of a maximum-likelihood HMM (β uniform, hyperparameters 0).
    pub fn of_ml(model: &MlHmm, labels: &[Vec<u32>]) -> Self {
        let l = model.n_states();
        Self::from_parts(
            [0.0; 3],
            vec![1.0 / l as f64; l],
            model.transition_matrix(),
            model.initial_distribution().to_vec(),
            model.states(),
            labels,
        )
    }

    /// From the parameters: (α, γ, κ), β, π (L × L row-major), π₀, θ.
    fn from_parts(
        [alpha, gamma, kappa]: [f64; 3],
        beta: Vec<f64>,
        pi: &[f64],
        pi0: Vec<f64>,
        states: &[Gaussian],
        labels: &[Vec<u32>],
    ) -> Self {
        let l = states.len();
        let mut used = vec![false; l];
        for z in labels.iter().flatten() {
            used[*z as usize] = true;
        }
        Self {
            truncation: l,
            states_used: (0..l).filter(|&k| used[k]).collect(),
            alpha,
            gamma,
            kappa,
            beta,
            pi: pi.chunks(l).map(<[f64]>::to_vec).collect(),
            pi0,
            means: states
                .iter()
                .map(|g| g.mean.iter().copied().collect())
                .collect(),
            covs: states.iter().map(|g| rows(&g.cov)).collect(),
            ar: None,
            memory: None,
            emission_weight: 1.0,
        }
    }
}

/// Autoregressive states of a sample: lag order, every A_k and the MNIW prior they were drawn
/// under (M₀, K₀, ν₀, S₀), so a model restored from it samples as the one saved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArSnapshot {
    /// r.
    pub lags: usize,
    /// A_k for every state (row-major D × (rD + 1)).
    pub coefficients: Vec<Vec<Vec<f64>>>,
    /// M₀ (row-major D × (rD + 1)).
    pub m0: Vec<Vec<f64>>,
    /// K₀ (row-major).
    pub k0: Vec<Vec<f64>>,
    /// ν₀.
    pub nu0: f64,
    /// S₀ (row-major D × D).
    pub s0: Vec<Vec<f64>>,
}

/// A matrix as rows.
fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    m.row_iter().map(|r| r.iter().copied().collect()).collect()
}

/// A matrix of `n_rows` × `n_cols` from rows, if they have that shape and finite entries.
fn matrix(rows: &[Vec<f64>], n_rows: usize, n_cols: usize) -> Option<DMatrix<f64>> {
    let ok = rows.len() == n_rows
        && rows
            .iter()
            .all(|r| r.len() == n_cols && r.iter().all(|x| x.is_finite()));
    ok.then(|| DMatrix::from_fn(n_rows, n_cols, |i, j| rows[i][j]))
}

impl ArSnapshot {
    /// The prior, and A_k for every one of `l` states of dimension `d`; errors name the part
    /// that does not fit.
    fn restore(&self, l: usize, d: usize) -> Result<(MniwPrior, Vec<DMatrix<f64>>), ModelError> {
        let bad = |what: String| ModelError::Snapshot { message: what };
        let p = d * self.lags + 1;
        if !(1..=3).contains(&self.lags) {
            return Err(bad(format!("ar.lags {} (must be 1 to 3)", self.lags)));
        }
        let (Some(m0), Some(k0), Some(s0)) = (
            matrix(&self.m0, d, p),
            matrix(&self.k0, p, p),
            matrix(&self.s0, d, d),
        ) else {
            return Err(bad(format!(
                "ar prior not of dimension {d} with {} lags",
                self.lags
            )));
        };
        let prior = MniwPrior::new(m0, k0, self.nu0, s0)?;
        if self.coefficients.len() != l {
            return Err(bad(format!("ar coefficients not of {l} states")));
        }
        let a = self
            .coefficients
            .iter()
            .map(|c| matrix(c, d, p))
            .collect::<Option<Vec<_>>>()
            .ok_or_else(|| bad(format!("ar coefficients not D x {p} finite values")))?;
        Ok((prior, a))
    }
}

impl ModelSnapshot {
    /// The sticky HDP-HMM with these parameters, for data of the priors' dimension, ready to
    /// sweep (its sweep buffers fresh). Errors name what does not fit: the truncation differs
    /// from `config.truncation`, a vector or matrix has the wrong size, a value is not finite,
    /// a covariance is not positive definite or a distribution is not one.
    pub fn restore(
        &self,
        config: &ModelConfig,
        priors: Priors,
    ) -> Result<StickyHdpHmm, ModelError> {
        let (l, d) = (config.truncation, priors.n_dims);
        let bad = |what: String| Err(ModelError::Snapshot { message: what });
        if self.truncation != l {
            return bad(format!(
                "truncation {} (the config has {l})",
                self.truncation
            ));
        }
        let sizes_ok = self.beta.len() == l
            && self.pi0.len() == l
            && self.pi.len() == l
            && self.pi.iter().all(|r| r.len() == l)
            && self.means.len() == l
            && self.means.iter().all(|m| m.len() == d)
            && self.covs.len() == l
            && self
                .covs
                .iter()
                .all(|c| c.len() == d && c.iter().all(|r| r.len() == d));
        if !sizes_ok {
            return bad(format!("parameters not of {l} states of dimension {d}"));
        }
        let distribution = |p: &[f64]| {
            p.iter().all(|&x| x.is_finite() && x >= 0.0)
                && (p.iter().sum::<f64>() - 1.0).abs() < 1e-6
        };
        if !distribution(&self.beta)
            || !distribution(&self.pi0)
            || !self.pi.iter().all(|r| distribution(r))
        {
            return bad("beta, pi0 or a row of pi is not a probability distribution".into());
        }
        let finite = |x: &f64| x.is_finite();
        if ![self.alpha, self.gamma, self.kappa]
            .iter()
            .all(|&x| x.is_finite() && x >= 0.0)
            || !self.means.iter().flatten().all(finite)
            || !self.covs.iter().flatten().flatten().all(finite)
        {
            return bad("a hyperparameter, mean or covariance is not finite".into());
        }
        if !(self.emission_weight > 0.0 && self.emission_weight <= 1.0) {
            return bad(format!(
                "emission_weight {} (must be in (0, 1])",
                self.emission_weight
            ));
        }
        let wanted = config.emission == EmissionKind::Ar;
        if self.ar.is_some() != wanted {
            let (saved, asked) = if wanted {
                ("gaussian", "ar")
            } else {
                ("ar", "gaussian")
            };
            return bad(format!(
                "its states are {saved} and the config asks for model.emission = \"{asked}\""
            ));
        }
        let mut model = match &self.ar {
            None => StickyHdpHmm::new(config, priors)?,
            Some(ar) => {
                let (prior, coefficients) = ar.restore(l, d)?;
                let mut model = StickyHdpHmm::autoregressive(config, priors, prior)?;
                for (k, a) in coefficients.into_iter().enumerate() {
                    let cov = DMatrix::from_fn(d, d, |i, j| self.covs[k][i][j]);
                    model.set_ar_state(k, ArState::new(a, cov, k)?);
                }
                model
            }
        };
        model.set_hyperparameters(self.alpha, self.gamma, self.kappa);
        let pi: Vec<f64> = self.pi.iter().flatten().copied().collect();
        model.set_transitions(&self.beta, &pi, &self.pi0);
        if self.ar.is_none() {
            for k in 0..l {
                let mean = nalgebra::DVector::from_column_slice(&self.means[k]);
                let cov = DMatrix::from_fn(d, d, |i, j| self.covs[k][i][j]);
                model.set_state(k, Gaussian::new(mean, cov, k)?);
            }
        }
        if let Some(m) = &self.memory {
            model.set_memory(Some(m.restore(l, model.n_input())?));
        }
        if self.emission_weight != 1.0 {
            model.set_emission_weight(self.emission_weight);
        }
        Ok(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::seeded;

    #[test]
    fn a_snapshot_with_memory_round_trips_bit_for_bit() {
        let config = ModelConfig {
            truncation: 6,
            ..ModelConfig::default()
        };
        let data: Vec<f64> = (0..900)
            .map(|i| ((i * 7919) % 1000) as f64 / 250.0 + (i % 3) as f64)
            .collect();
        let var = crate::reduce::column_variance(&data, 3);
        let priors = Priors::from_config(&config, &var).unwrap();
        let mut model = StickyHdpHmm::new(&config, priors.clone()).unwrap();
        model.set_emission_weight(0.37);
        let mut rng = seeded(1);
        model.initialize(&[&data], &mut rng).unwrap();
        let mut labels = vec![Vec::new()];
        model.sweep(&[&data], &mut labels, &mut rng).unwrap();
        model.enable_memory();
        for (y, &z) in data.chunks_exact(3).zip(&labels[0]) {
            model.absorb(y, z, &mut rng);
        }
        model.decay_memory(0.987_654_321);
        let snap = ModelSnapshot::of(&model, &labels);
        assert!(snap.memory.is_some());
        let json = serde_json::to_string(&snap).unwrap();
        let back: ModelSnapshot = serde_json::from_str(&json).unwrap();
        assert_eq!(back, snap);
        let restored = back.restore(&config, priors).unwrap();
        assert_eq!(restored.memory(), model.memory());
        assert_eq!(restored.emission_weight(), 0.37);
        assert_eq!(ModelSnapshot::of(&restored, &labels), snap);
        // A weight outside (0, 1] is refused with the value.
        let mut bad = snap.clone();
        bad.emission_weight = 1.5;
        let err = bad
            .restore(&config, restored.priors().clone())
            .unwrap_err()
            .to_string();
        assert!(err.contains("emission_weight 1.5"), "{err}");
    }

    #[test]
    fn an_autoregressive_snapshot_with_memory_round_trips_bit_for_bit() {
        let config = ModelConfig {
            truncation: 5,
            emission: EmissionKind::Ar,
            ar_lags: 2,
            ..ModelConfig::default()
        };
        let data: Vec<f64> = (0..900)
            .map(|i| ((i * 7919) % 1000) as f64 / 250.0 + ((i / 3) as f64 * 0.05).sin())
            .collect();
        let var = crate::reduce::column_variance(&data, 3);
        let priors = Priors::from_config(&config, &var).unwrap();
        let mut model = StickyHdpHmm::from_config(&config, priors.clone(), &var, &[&data]).unwrap();
        model.set_emission_weight(0.6);
        let mut rng = seeded(1);
        model.initialize(&[&data], &mut rng).unwrap();
        let mut labels = vec![Vec::new()];
        model.sweep(&[&data], &mut labels, &mut rng).unwrap();
        model.enable_memory();
        let n = model.n_input();
        assert_eq!(n, 9);
        for t in 2..300 {
            model.absorb(&data[(t - 2) * 3..(t - 2) * 3 + n], labels[0][t], &mut rng);
        }
        let snap = ModelSnapshot::of(&model, &labels);
        assert_eq!(snap.ar.as_ref().map(|a| a.lags), Some(2));
        let json = serde_json::to_string(&snap).unwrap();
        let back: ModelSnapshot = serde_json::from_str(&json).unwrap();
        assert_eq!(back, snap);
        let restored = back.restore(&config, priors.clone()).unwrap();
        assert_eq!(restored.memory(), model.memory());
        assert_eq!(restored.emission_weight(), 0.6);
        assert_eq!(ModelSnapshot::of(&restored, &labels), snap);
        // The restored chain continues as the saved one.
        let (mut a, mut b) = (model.clone(), restored);
        let (mut la, mut lb) = (labels.clone(), labels.clone());
        a.sweep(&[&data], &mut la, &mut seeded(5)).unwrap();
        b.sweep(&[&data], &mut lb, &mut seeded(5)).unwrap();
        assert_eq!(la, lb);
        // A config that asks for the other emission is refused with what it found.
        let gaussian = ModelConfig {
            emission: EmissionKind::Gaussian,
            ..config.clone()
        };
        let err = snap
            .restore(&gaussian, priors.clone())
            .unwrap_err()
            .to_string();
        assert!(err.contains("its states are ar"), "{err}");
        let mut bent = snap.clone();
        bent.ar.as_mut().unwrap().coefficients[3][1].pop();
        let err = bent.restore(&config, priors).unwrap_err().to_string();
        assert!(err.contains("ar coefficients"), "{err}");
    }
}
