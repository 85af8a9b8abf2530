//! The parameters of one sample of a model, as written by `segment --out` and in daemon
//! checkpoints, and the sticky HDP-HMM rebuilt from them.

use serde::{Deserialize, Serialize};

use super::{Gaussian, MemorySnapshot, MlHmm, ModelError, Priors, StickyHdpHmm};
use crate::config::ModelConfig;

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
    /// μ_k for every state.
    pub means: Vec<Vec<f64>>,
    /// Σ_k for every state (row-major D × D).
    pub covs: Vec<Vec<Vec<f64>>>,
    /// The rolling posterior's memory of evicted frames (a stream's model, or a batch fit saved
    /// for streams), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub memory: Option<MemorySnapshot>,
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
            covs: states
                .iter()
                .map(|g| {
                    g.cov
                        .row_iter()
                        .map(|r| r.iter().copied().collect())
                        .collect()
                })
                .collect(),
            memory: None,
        }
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
        let mut model = StickyHdpHmm::new(config, priors)?;
        model.set_hyperparameters(self.alpha, self.gamma, self.kappa);
        let pi: Vec<f64> = self.pi.iter().flatten().copied().collect();
        model.set_transitions(&self.beta, &pi, &self.pi0);
        for k in 0..l {
            let mean = nalgebra::DVector::from_column_slice(&self.means[k]);
            let cov = nalgebra::DMatrix::from_fn(d, d, |i, j| self.covs[k][i][j]);
            model.set_state(k, Gaussian::new(mean, cov, k)?);
        }
        if let Some(m) = &self.memory {
            model.set_memory(Some(m.restore(l, d)?));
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
        assert_eq!(ModelSnapshot::of(&restored, &labels), snap);
    }
}
