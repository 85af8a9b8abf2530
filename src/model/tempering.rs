//! The emission weight of tempered emissions, estimated from the data (docs/model.md,
//! "Tempered emissions").
//!
//! The HMM treats frames as independent given their states. Real motion is smooth: a frame
//! says little that its neighbour did not, so the likelihood of T frames counts the same
//! evidence many times, and the posterior grows confident enough to split one motion into
//! many states. The usual calibration of such a
//! misspecified likelihood raises it to a power w < 1 (a tempered or "coarsened" posterior,
//! Miller and Dunson 2019): with residuals that are AR(1) with lag-1 correlation ρ, the
//! integrated autocorrelation time is τ = (1 + ρ) / (1 − ρ), T frames hold about T / τ
//! independent observations, and w = 1 / τ.
//!
//! ρ is measured once, before sampling and without labels, on the innovations of one
//! least-squares VAR(r) fit (with a constant) to all the frames, r the autoregressive states'
//! lag order (1 for Gaussian states): what a linear dynamic of the last frames does not
//! predict. Each dimension is divided by its innovation's standard deviation, and ρ pools
//! every pair of consecutive innovations. Frames whose innovations are independent (ρ ≤ 0:
//! noise about levels, or a true VAR process) keep w = 1, the model as written. A reference of
//! k-means residuals instead (frames about the nearest of L centres) tempered far more on
//! smooth recordings and was measured worse (docs/results.md).

use super::mniw::{ArStats, regressor_into, regressor_len};

/// The smallest weight an estimate gives (ρ near 1: τ of 100 frames).
pub const MIN_WEIGHT: f64 = 0.01;

/// w = (1 − ρ) / (1 + ρ) in [`MIN_WEIGHT`], 1].
pub fn weight_of_autocorrelation(rho: f64) -> f64 {
    if !rho.is_finite() || rho <= 0.0 {
        return 1.0;
    }
    ((1.0 - rho) / (1.0 + rho)).clamp(MIN_WEIGHT, 1.0)
}

/// The emission weight for `seqs` (T_i × D row-major) and states of lag order `lags` (0 for
/// Gaussian states, whose reference is a VAR(1) fit).
pub fn auto_weight(seqs: &[&[f64]], n_dims: usize, lags: usize) -> f64 {
    weight_of_autocorrelation(var_residual_autocorrelation(seqs, n_dims, lags.max(1)))
}

/// ρ of the innovations of one least-squares VAR(`lags`) fit (with a constant) to all the
/// sequences, each dimension divided by its innovation's standard deviation:
/// Σ_i (Σ_t e_ti e_(t−1)i) / v_i over Σ_i (Σ_t ½ (e_ti² + e_(t−1)i²)) / v_i, v_i = Σ_t e_ti² / n,
/// so one pass over the innovations gives every sum.
pub fn var_residual_autocorrelation(seqs: &[&[f64]], d: usize, lags: usize) -> f64 {
    let p = regressor_len(d, lags);
    let mut stats = ArStats::new(d, p);
    let mut x = vec![0.0; p];
    for s in seqs {
        for t in lags..s.len() / d {
            regressor_into(s, d, lags, t, &mut x);
            stats.add(&s[t * d..(t + 1) * d], &x);
        }
    }
    if stats.n < (p + 2) as f64 {
        return 0.0;
    }
    // A tiny ridge keeps constant or collinear channels solvable.
    let mut sxx = stats.sxx;
    let ridge = 1e-9 * (sxx.trace() / p as f64).max(1e-300);
    for i in 0..p {
        sxx[(i, i)] += ridge;
    }
    let Some(chol) = sxx.cholesky() else {
        return 0.0;
    };
    // A = S_yx S_xx⁻¹.
    let a = chol.solve(&stats.syx.transpose()).transpose();
    // Per dimension: Σ e², Σ e_t e_(t−1) and Σ ½ (e_t² + e_(t−1)²) over consecutive pairs.
    let (mut sq, mut cross, mut power) = (vec![0.0; d], vec![0.0; d], vec![0.0; d]);
    let (mut e, mut prev) = (vec![0.0; d], vec![0.0; d]);
    for s in seqs {
        for t in lags..s.len() / d {
            regressor_into(s, d, lags, t, &mut x);
            for (i, ei) in e.iter_mut().enumerate() {
                let pred: f64 = (0..p).map(|j| a[(i, j)] * x[j]).sum();
                *ei = s[t * d + i] - pred;
                sq[i] += *ei * *ei;
                if t > lags {
                    cross[i] += *ei * prev[i];
                    power[i] += 0.5 * (*ei * *ei + prev[i] * prev[i]);
                }
            }
            std::mem::swap(&mut e, &mut prev);
        }
    }
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..d {
        // Dimensions without innovations (constant, or predicted exactly) weigh nothing.
        if sq[i] > 0.0 {
            let v = sq[i] / stats.n;
            num += cross[i] / v;
            den += power[i] / v;
        }
    }
    if den > 0.0 { num / den } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::seeded;
    use rand_distr::{Distribution, StandardNormal};

    #[test]
    fn the_weight_is_one_over_the_autocorrelation_time() {
        assert_eq!(weight_of_autocorrelation(-0.3), 1.0);
        assert_eq!(weight_of_autocorrelation(0.0), 1.0);
        assert!((weight_of_autocorrelation(0.6) - 0.25).abs() < 1e-12);
        assert_eq!(weight_of_autocorrelation(0.9999), MIN_WEIGHT);
        assert_eq!(weight_of_autocorrelation(f64::NAN), 1.0);
    }

    #[test]
    fn the_var_residuals_of_a_var_process_are_uncorrelated_and_of_smooth_data_are_not() {
        // A stable VAR(1) with independent innovations: its own fit leaves white residuals.
        let mut rng = seeded(4);
        let (d, n) = (2, 6000);
        let mut y = vec![0.0; d];
        let mut data = Vec::with_capacity(n * d);
        for _ in 0..n {
            let z0: f64 = StandardNormal.sample(&mut rng);
            let z1: f64 = StandardNormal.sample(&mut rng);
            y = vec![0.9 * y[0] - 0.2 * y[1] + z0, 0.3 * y[0] + 0.7 * y[1] + z1];
            data.extend_from_slice(&y);
        }
        let rho = var_residual_autocorrelation(&[&data], d, 1);
        assert!(rho.abs() < 0.05, "VAR(1): rho {rho}");
        assert_eq!(auto_weight(&[&data], d, 1), 1.0);
        // An AR(2) process fitted with one lag leaves correlated innovations.
        let mut rng = seeded(5);
        let (mut a, mut b) = (0.0f64, 0.0f64);
        let mut smooth = Vec::with_capacity(n);
        for _ in 0..n {
            let z: f64 = StandardNormal.sample(&mut rng);
            let c = 1.6 * a - 0.8 * b + z;
            (b, a) = (a, c);
            smooth.push(c);
        }
        let rho1 = var_residual_autocorrelation(&[&smooth], 1, 1);
        let rho2 = var_residual_autocorrelation(&[&smooth], 1, 2);
        assert!(rho1 > 0.3, "AR(2) fitted with 1 lag: rho {rho1}");
        assert!(rho2.abs() < 0.05, "AR(2) fitted with 2 lags: rho {rho2}");
    }
}
