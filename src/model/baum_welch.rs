//! The maximum-likelihood HMM baseline of the seed study's comparison (sec. 5.3, "ML-HMM"):
//! K Gaussian states fitted by Baum-Welch (EM; Rabiner 1989), started from k-means.
//!
//! E-step: log-space forward-backward over every sequence with the emissions of
//! [`EmissionTable::ln_lik_row`]: ln α_t(k) = ln e_t(k) + ln Σ_j α_{t−1}(j) π_jk,
//! ln β_t(j) = ln Σ_k π_jk e_{t+1}(k) β_{t+1}(k), responsibilities γ_t(k) = α_t(k) β_t(k) / p(y)
//! and pair posteriors ξ_t(j, k) = α_t(j) π_jk e_{t+1}(k) β_{t+1}(k) / p(y).
//! M-step: π_jk = Σ_t ξ_t(j, k) / Σ_{t,k} ξ_t(j, k), π₀ = the mean γ_1 over sequences,
//! μ_k = Σ_t γ_t(k) y_t / n_k, Σ_k = Σ_t γ_t(k)(y_t − μ_k)(y_t − μ_k)ᵀ / n_k + ε I with
//! n_k = Σ_t γ_t(k). The regulariser ε I (the study: ε = 1e-4) keeps a collapsing state
//! factorable; it also biases Σ_k, so with ε > 0 the likelihood is not guaranteed to rise at
//! every iteration (with ε = 0 it is). A state with no responsibility keeps its parameters, and
//! a row with no transitions out keeps its π_j. Labels are the Viterbi path.

use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use rand::Rng;
#[cfg(test)]
use rand::RngExt;

use super::ModelError;
use super::emission::EmissionTable;
use super::kmeans::kmeans;
use super::niw::{Gaussian, SuffStats};
use super::sticky_hdp::SweepTrace;

/// ln Σ exp(x) over a slice (−∞ for an empty or all −∞ slice).
pub(crate) fn ln_sum_exp(xs: impl Iterator<Item = f64> + Clone) -> f64 {
    let max = xs.clone().fold(f64::NEG_INFINITY, f64::max);
    if max == f64::NEG_INFINITY {
        return max;
    }
    max + xs.map(|x| (x - max).exp()).sum::<f64>().ln()
}

/// A K-state Gaussian HMM estimated by maximum likelihood.
#[derive(Debug, Clone)]
pub struct MlHmm {
    n_dims: usize,
    n_states: usize,
    /// ε, the covariance regulariser.
    epsilon: f64,
    /// π, K × K row-major.
    pi: Vec<f64>,
    /// π₀.
    pi0: Vec<f64>,
    states: Vec<Gaussian>,
    table: EmissionTable,
    // E-step buffers (T × K for the longest sequence).
    ln_e: Vec<f64>,
    ln_a: Vec<f64>,
    ln_b: Vec<f64>,
    row: Vec<f64>,
    stats: Vec<SuffStats>,
    xi: Vec<f64>,
    first: Vec<f64>,
}

impl MlHmm {
    /// An HMM of K states for D-dimensional data (call [`init_kmeans`](Self::init_kmeans)).
    pub fn new(n_dims: usize, n_states: usize, epsilon: f64) -> Result<Self, ModelError> {
        if n_dims == 0 {
            return Err(ModelError::NoData);
        }
        if n_states == 0 {
            return Err(ModelError::Prior {
                what: "an HMM needs at least one state",
            });
        }
        let g = Gaussian::new(DVector::zeros(n_dims), DMatrix::identity(n_dims, n_dims), 0)?;
        let k = n_states as f64;
        let table = EmissionTable::new(n_dims, n_states);
        let mut model = Self {
            n_dims,
            n_states,
            epsilon,
            pi: vec![1.0 / k; n_states * n_states],
            pi0: vec![1.0 / k; n_states],
            states: vec![g; n_states],
            row: vec![0.0; table.n_pad()],
            table,
            ln_e: Vec::new(),
            ln_a: Vec::new(),
            ln_b: Vec::new(),
            stats: vec![SuffStats::new(n_dims); n_states],
            xi: vec![0.0; n_states * n_states],
            first: vec![0.0; n_states],
        };
        for k in 0..n_states {
            model.table.set_state(k, &model.states[k]);
        }
        Ok(model)
    }

    /// K.
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// π as a K × K row-major matrix.
    pub fn transition_matrix(&self) -> &[f64] {
        &self.pi
    }

    /// π₀.
    pub fn initial_distribution(&self) -> &[f64] {
        &self.pi0
    }

    /// θ_k for every state.
    pub fn states(&self) -> &[Gaussian] {
        &self.states
    }

    /// Sets every parameter (tests).
    pub fn set_parameters(&mut self, pi: &[f64], pi0: &[f64], states: Vec<Gaussian>) {
        self.pi.copy_from_slice(pi);
        self.pi0.copy_from_slice(pi0);
        for (k, g) in states.into_iter().enumerate() {
            self.table.set_state(k, &g);
            self.states[k] = g;
        }
    }

    fn check(&self, seqs: &[&[f64]]) -> Result<usize, ModelError> {
        super::count_frames(seqs, self.n_dims)
    }

    /// k-means start ([`kmeans`] over all frames, the best of `restarts`), then each state's
    /// mean and covariance (+ ε I) from its cluster (the pooled covariance for a cluster too
    /// small to have one), π from the clusters' label transitions with one added count per
    /// entry, π₀ uniform.
    pub fn init_kmeans<R: Rng + ?Sized>(
        &mut self,
        seqs: &[&[f64]],
        iterations: usize,
        restarts: usize,
        rng: &mut R,
    ) -> Result<(), ModelError> {
        self.check(seqs)?;
        let (d, kk) = (self.n_dims, self.n_states);
        let frames: Vec<&[f64]> = seqs.iter().flat_map(|s| s.chunks_exact(d)).collect();
        let (centres, assign) = kmeans(&frames, kk, iterations, restarts, rng);
        // Parameters from the clusters.
        let mut pooled = SuffStats::new(d);
        self.stats.iter_mut().for_each(SuffStats::clear);
        for (&a, y) in assign.iter().zip(&frames) {
            self.stats[a].add(y);
            pooled.add(y);
        }
        pooled.symmetrize();
        let pooled_mean = &pooled.sum / pooled.n;
        let pooled_cov = pooled.scatter_about(&pooled_mean) / pooled.n.max(1.0);
        let eps = DMatrix::identity(d, d) * self.epsilon;
        for k in 0..kk {
            let s = &mut self.stats[k];
            s.symmetrize();
            let mean = DVector::from_column_slice(&centres[k]);
            let cov = if s.n > d as f64 {
                s.scatter_about(&mean) / s.n + &eps
            } else {
                &pooled_cov + &eps
            };
            let g = match Gaussian::new(mean.clone(), cov, k) {
                Ok(g) => g,
                Err(_) => Gaussian::new(mean, &pooled_cov + &eps, k)?,
            };
            self.table.set_state(k, &g);
            self.states[k] = g;
        }
        let mut counts = vec![1.0; kk * kk];
        let mut offset = 0;
        for s in seqs {
            let n = s.len() / d;
            for t in 1..n {
                counts[assign[offset + t - 1] * kk + assign[offset + t]] += 1.0;
            }
            offset += n;
        }
        for j in 0..kk {
            let row = &mut counts[j * kk..(j + 1) * kk];
            let sum: f64 = row.iter().sum();
            row.iter_mut().for_each(|c| *c /= sum);
        }
        self.pi = counts;
        self.pi0 = vec![1.0 / kk as f64; kk];
        Ok(())
    }

    /// ln e_t(k) for one sequence into `self.ln_e` (T × K).
    fn emissions(&mut self, data: &[f64]) {
        let (d, kk) = (self.n_dims, self.n_states);
        let n = data.len() / d;
        self.ln_e.resize(n * kk, 0.0);
        for (t, y) in data.chunks_exact(d).enumerate() {
            self.table.ln_lik_row(y, &mut self.row);
            self.ln_e[t * kk..(t + 1) * kk].copy_from_slice(&self.row[..kk]);
        }
    }

    /// Forward-backward over one sequence (after [`emissions`](Self::emissions)); returns
    /// ln p(y_{1:T}) and leaves ln α, ln β in the buffers.
    fn forward_backward(&mut self, n: usize, ln_pi: &[f64], ln_pi0: &[f64]) -> f64 {
        let kk = self.n_states;
        self.ln_a.resize(n * kk, 0.0);
        self.ln_b.resize(n * kk, 0.0);
        for k in 0..kk {
            self.ln_a[k] = ln_pi0[k] + self.ln_e[k];
        }
        for t in 1..n {
            for k in 0..kk {
                let prev = &self.ln_a[(t - 1) * kk..t * kk];
                let v = ln_sum_exp((0..kk).map(|j| prev[j] + ln_pi[j * kk + k]));
                self.ln_a[t * kk + k] = v + self.ln_e[t * kk + k];
            }
        }
        self.ln_b[(n - 1) * kk..n * kk].fill(0.0);
        for t in (0..n - 1).rev() {
            for j in 0..kk {
                let (e, b) = (
                    &self.ln_e[(t + 1) * kk..(t + 2) * kk],
                    &self.ln_b[(t + 1) * kk..(t + 2) * kk],
                );
                self.ln_b[t * kk + j] =
                    ln_sum_exp((0..kk).map(|k| ln_pi[j * kk + k] + e[k] + b[k]));
            }
        }
        ln_sum_exp(self.ln_a[(n - 1) * kk..n * kk].iter().copied())
    }

    /// ln p(y | π, π₀, θ) summed over the sequences, z summed out.
    pub fn ln_likelihood(&mut self, seqs: &[&[f64]]) -> Result<f64, ModelError> {
        self.check(seqs)?;
        let (ln_pi, ln_pi0) = self.ln_transitions();
        let mut total = 0.0;
        for data in seqs {
            let n = data.len() / self.n_dims;
            if n > 0 {
                self.emissions(data);
                total += self.forward_backward(n, &ln_pi, &ln_pi0);
            }
        }
        Ok(total)
    }

    fn ln_transitions(&self) -> (Vec<f64>, Vec<f64>) {
        (
            self.pi.iter().map(|p| p.ln()).collect(),
            self.pi0.iter().map(|p| p.ln()).collect(),
        )
    }

    /// One EM iteration: the E-step under the current parameters, then the M-step. The trace's
    /// `ln_lik` (and `ln_joint`, there being no prior) is ln p(y) under the parameters the
    /// iteration started from; states used count the states with an expected occupancy of at
    /// least one frame (and 1% of the frames).
    pub fn iterate(&mut self, seqs: &[&[f64]]) -> Result<SweepTrace, ModelError> {
        let start = Instant::now();
        let total = self.check(seqs)?;
        let (d, kk) = (self.n_dims, self.n_states);
        let (ln_pi, ln_pi0) = self.ln_transitions();
        self.stats.iter_mut().for_each(SuffStats::clear);
        self.xi.fill(0.0);
        self.first.fill(0.0);
        let mut ln_lik = 0.0;
        let mut n_seqs = 0usize;
        for data in seqs {
            let n = data.len() / d;
            if n == 0 {
                continue;
            }
            n_seqs += 1;
            self.emissions(data);
            let ll = self.forward_backward(n, &ln_pi, &ln_pi0);
            ln_lik += ll;
            for (t, y) in data.chunks_exact(d).enumerate() {
                for k in 0..kk {
                    let g = (self.ln_a[t * kk + k] + self.ln_b[t * kk + k] - ll).exp();
                    if g > 0.0 {
                        self.stats[k].add_weighted(y, g);
                    }
                    if t == 0 {
                        self.first[k] += g;
                    }
                }
                if t + 1 < n {
                    for j in 0..kk {
                        let a = self.ln_a[t * kk + j] - ll;
                        for k in 0..kk {
                            let v = a
                                + ln_pi[j * kk + k]
                                + self.ln_e[(t + 1) * kk + k]
                                + self.ln_b[(t + 1) * kk + k];
                            self.xi[j * kk + k] += v.exp();
                        }
                    }
                }
            }
        }
        // M-step.
        for j in 0..kk {
            let row = &self.xi[j * kk..(j + 1) * kk];
            let sum: f64 = row.iter().sum();
            if sum > 0.0 {
                for k in 0..kk {
                    self.pi[j * kk + k] = row[k] / sum;
                }
            }
        }
        for k in 0..kk {
            self.pi0[k] = self.first[k] / n_seqs as f64;
        }
        let eps = DMatrix::identity(d, d) * self.epsilon;
        for k in 0..kk {
            let s = &mut self.stats[k];
            if s.n < 1e-10 {
                continue;
            }
            s.symmetrize();
            let mean = &s.sum / s.n;
            let cov = s.scatter_about(&mean) / s.n + &eps;
            let cov = (&cov + cov.transpose()) * 0.5;
            let g = Gaussian::new(mean, cov, k)?;
            self.table.set_state(k, &g);
            self.states[k] = g;
        }
        // Soft counts: a state is used with at least one expected frame.
        let (states_used, states_used_1pct) =
            SweepTrace::occupancy(&self.stats, total, |n| n >= 1.0);
        Ok(SweepTrace {
            ln_lik,
            ln_joint: Some(ln_lik),
            states_used,
            states_used_1pct,
            alpha: 0.0,
            gamma: 0.0,
            kappa: 0.0,
            seconds: start.elapsed().as_secs_f64(),
        })
    }

    /// The most probable state path of one sequence (Viterbi, log space) into `z`.
    pub fn viterbi(&mut self, data: &[f64], z: &mut Vec<u32>) -> Result<(), ModelError> {
        let (d, kk) = (self.n_dims, self.n_states);
        if !data.len().is_multiple_of(d) {
            return Err(ModelError::Width {
                expected: d,
                found: data.len() % d,
            });
        }
        let n = data.len() / d;
        z.clear();
        if n == 0 {
            return Ok(());
        }
        self.emissions(data);
        let (ln_pi, ln_pi0) = self.ln_transitions();
        let mut delta: Vec<f64> = (0..kk).map(|k| ln_pi0[k] + self.ln_e[k]).collect();
        let mut next = vec![0.0; kk];
        let mut back = vec![0u32; n * kk];
        for t in 1..n {
            for k in 0..kk {
                let (arg, best) = (0..kk)
                    .map(|j| (j, delta[j] + ln_pi[j * kk + k]))
                    .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
                back[t * kk + k] = arg as u32;
                next[k] = best + self.ln_e[t * kk + k];
            }
            std::mem::swap(&mut delta, &mut next);
        }
        let mut state = (0..kk)
            .max_by(|&a, &b| delta[a].total_cmp(&delta[b]))
            .expect("K >= 1") as u32;
        z.resize(n, 0);
        for t in (0..n).rev() {
            z[t] = state;
            if t > 0 {
                state = back[t * kk + state as usize];
            }
        }
        Ok(())
    }
}

/// Seeded data from a planted Gaussian HMM (tests of the baselines): `pi` K × K row-major,
/// isotropic noise of standard deviation `sd` around `means`; returns (T × D data, labels).
#[cfg(test)]
pub(crate) fn planted_hmm(
    seed: u64,
    n_frames: usize,
    means: &[Vec<f64>],
    sd: f64,
    pi: &[f64],
) -> (Vec<f64>, Vec<i64>) {
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = crate::rng::seeded(seed);
    let kk = means.len();
    let mut z = rng.random_range(0..kk);
    let mut data = Vec::with_capacity(n_frames * means[0].len());
    let mut labels = Vec::with_capacity(n_frames);
    for t in 0..n_frames {
        if t > 0 {
            let u: f64 = rng.random();
            let mut acc = 0.0;
            z = (0..kk)
                .position(|k| {
                    acc += pi[z * kk + k];
                    u < acc
                })
                .unwrap_or(kk - 1);
        }
        labels.push(z as i64);
        for m in &means[z] {
            data.push(m + sd * Distribution::<f64>::sample(&StandardNormal, &mut rng));
        }
    }
    (data, labels)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::hamming_error;
    use crate::rng::seeded;

    pub(crate) const PI3: [f64; 9] = [0.9, 0.07, 0.03, 0.05, 0.9, 0.05, 0.1, 0.1, 0.8];

    fn means3() -> Vec<Vec<f64>> {
        vec![vec![0.0, 0.0], vec![3.0, 0.5], vec![1.0, 3.0]]
    }

    fn fit(data: &[f64], k: usize, eps: f64, iters: usize, seed: u64) -> (MlHmm, Vec<f64>) {
        let mut m = MlHmm::new(2, k, eps).unwrap();
        let mut rng = seeded(seed);
        m.init_kmeans(&[data], 10, 1, &mut rng).unwrap();
        let lls = (0..iters)
            .map(|_| m.iterate(&[data]).unwrap().ln_lik)
            .collect();
        (m, lls)
    }

    #[test]
    fn likelihood_never_decreases_without_the_regulariser() {
        // Overlapping states (sd 1.2 at means 3 apart) so EM takes many steps.
        for seed in [1, 2, 3] {
            let (data, _) = planted_hmm(seed, 600, &means3(), 1.2, &PI3);
            let (mut m, lls) = fit(&data, 4, 0.0, 30, seed);
            for w in lls.windows(2) {
                assert!(
                    w[1] >= w[0] - 1e-9 * w[0].abs(),
                    "seed {seed}: ln p(y) fell from {} to {}",
                    w[0],
                    w[1]
                );
            }
            assert!(
                lls[lls.len() - 1] > lls[0] + 1.0,
                "EM made no progress: {lls:?}"
            );
            // The trace's value is the likelihood under the starting parameters of the step.
            let now = m.ln_likelihood(&[&data]).unwrap();
            assert!(now >= lls[lls.len() - 1] - 1e-9 * now.abs());
        }
    }

    #[test]
    fn forward_backward_likelihood_matches_enumeration() {
        let states = Gaussian::scalars(&[(0.0, 1.0), (1.5, 0.5)]);
        let pi = [0.8, 0.2, 0.3, 0.7];
        let pi0 = [0.6, 0.4];
        let data = [0.1, 1.2, 1.9, -0.4, 0.8];
        let mut m = MlHmm::new(1, 2, 0.0).unwrap();
        m.set_parameters(&pi, &pi0, states.clone());
        let mut evidence = 0.0;
        for idx in 0..(1 << data.len()) {
            let z: Vec<usize> = (0..data.len()).map(|t| (idx >> t) & 1).collect();
            let mut lp = pi0[z[0]].ln() + states[z[0]].ln_pdf(&[data[0]]);
            for t in 1..data.len() {
                lp += pi[z[t - 1] * 2 + z[t]].ln() + states[z[t]].ln_pdf(&[data[t]]);
            }
            evidence += lp.exp();
        }
        let ll = m.ln_likelihood(&[&data]).unwrap();
        assert!(
            (ll - evidence.ln()).abs() < 1e-12,
            "{ll} vs {}",
            evidence.ln()
        );
    }

    #[test]
    fn one_em_step_equals_the_m_step_of_exact_posteriors() {
        // K = 2, T = 6, 1-D: γ and ξ by enumerating all 2^6 paths, then the M-step by hand.
        let eps = 0.01;
        let states = Gaussian::scalars(&[(0.0, 1.0), (1.5, 0.5)]);
        let (pi, pi0) = ([0.8f64, 0.2, 0.3, 0.7], [0.6f64, 0.4]);
        let data = [0.1, 1.2, 1.9, -0.4, 0.8, 2.2];
        let n = data.len();
        let (mut gamma, mut xi, mut z_sum) = (vec![[0.0f64; 2]; n], [[0.0f64; 2]; 2], 0.0);
        for idx in 0..(1usize << n) {
            let z: Vec<usize> = (0..n).map(|t| (idx >> t) & 1).collect();
            let mut lp = pi0[z[0]].ln() + states[z[0]].ln_pdf(&[data[0]]);
            for t in 1..n {
                lp += pi[z[t - 1] * 2 + z[t]].ln() + states[z[t]].ln_pdf(&[data[t]]);
            }
            let w = lp.exp();
            z_sum += w;
            for t in 0..n {
                gamma[t][z[t]] += w;
                if t + 1 < n {
                    xi[z[t]][z[t + 1]] += w;
                }
            }
        }
        let mut m = MlHmm::new(1, 2, eps).unwrap();
        m.set_parameters(&pi, &pi0, states);
        m.iterate(&[&data]).unwrap();
        for k in 0..2 {
            let nk: f64 = gamma.iter().map(|g| g[k] / z_sum).sum();
            let mu = gamma
                .iter()
                .zip(&data)
                .map(|(g, y)| g[k] / z_sum * y)
                .sum::<f64>()
                / nk;
            let var = gamma
                .iter()
                .zip(&data)
                .map(|(g, y)| g[k] / z_sum * (y - mu).powi(2))
                .sum::<f64>()
                / nk
                + eps;
            assert!((m.states()[k].mean[0] - mu).abs() < 1e-10, "mean {k}");
            assert!(
                (m.states()[k].cov[(0, 0)] - var).abs() < 1e-10,
                "variance {k}"
            );
            assert!((m.initial_distribution()[k] - gamma[0][k] / z_sum).abs() < 1e-10);
            let row: f64 = xi[k].iter().sum();
            for j in 0..2 {
                let want = xi[k][j] / row;
                let got = m.transition_matrix()[k * 2 + j];
                assert!((got - want).abs() < 1e-10, "pi[{k}][{j}] {got} vs {want}");
            }
        }
    }

    #[test]
    fn recovers_a_planted_hmm() {
        let (data, truth) = planted_hmm(7, 3000, &means3(), 0.5, &PI3);
        let (mut m, _) = fit(&data, 3, 1e-4, 40, 5);
        let mut z = Vec::new();
        m.viterbi(&data, &mut z).unwrap();
        let pred: Vec<i64> = z.iter().map(|&s| s as i64).collect();
        let h = hamming_error(&truth, &pred);
        assert!(h < 0.01, "Hamming {h}");
        // Match states to the planted ones by their means, then compare π and μ.
        let order: Vec<usize> = means3()
            .iter()
            .map(|mu| {
                (0..3)
                    .min_by(|&a, &b| {
                        let da = (&m.states()[a].mean - DVector::from_row_slice(mu)).norm();
                        let db = (&m.states()[b].mean - DVector::from_row_slice(mu)).norm();
                        da.total_cmp(&db)
                    })
                    .unwrap()
            })
            .collect();
        for (i, &a) in order.iter().enumerate() {
            let mu = DVector::from_row_slice(&means3()[i]);
            assert!((&m.states()[a].mean - mu).norm() < 0.1, "mean of state {i}");
            assert!(
                (m.states()[a].cov[(0, 0)] - 0.25).abs() < 0.05,
                "variance of state {i}"
            );
            for (j, &b) in order.iter().enumerate() {
                let got = m.transition_matrix()[a * 3 + b];
                assert!(
                    (got - PI3[i * 3 + j]).abs() < 0.04,
                    "pi[{i}][{j}] = {got}, planted {}",
                    PI3[i * 3 + j]
                );
            }
        }
    }

    #[test]
    fn regulariser_keeps_a_degenerate_state_factorable() {
        // Two coincident frames form their own cluster: without ε its covariance is singular.
        let mut data = Vec::new();
        let (spread, _) = planted_hmm(3, 200, &means3(), 0.5, &PI3);
        data.extend_from_slice(&spread);
        data.extend_from_slice(&[50.0, 50.0, 50.0, 50.0]);
        let (m, lls) = fit(&data, 4, 1e-4, 5, 1);
        assert!(lls.iter().all(|l| l.is_finite()));
        assert!(m.states().iter().any(|g| g.cov[(0, 0)] < 1e-3));
        let mut bad = MlHmm::new(2, 4, 0.0).unwrap();
        let mut rng = seeded(1);
        bad.init_kmeans(&[&data], 10, 1, &mut rng).unwrap();
        assert!(matches!(
            (0..5).try_for_each(|_| bad.iterate(&[&data]).map(|_| ())),
            Err(ModelError::Cholesky { .. })
        ));
    }
}
