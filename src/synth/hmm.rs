//! A plain seeded sticky Gaussian HMM, for tests, benchmarks and examples.
//!
//! Like pyhsmm's benchmark generator in kind: K states with means drawn uniformly in a box and
//! kept at least `min_separation` apart, random covariances with eigenvalues in [0.5, 1.5],
//! self-transition probability `p_self` and uniform switches otherwise.

use nalgebra::{DMatrix, DVector};
use rand::RngExt;

use super::{normal, random_orthonormal};
use crate::rng::{SeedRng, seeded};

/// A generated chain: T × D data (row-major) and its true state labels.
#[derive(Debug, Clone)]
pub struct SyntheticHmm {
    /// T × D values.
    pub data: Vec<f64>,
    /// True state per frame.
    pub labels: Vec<u32>,
    /// D.
    pub n_dims: usize,
}

/// Generates `n_frames` frames of a K-state, D-dimensional sticky Gaussian HMM.
pub fn sticky_gaussian_hmm(
    seed: u64,
    n_frames: usize,
    n_states: usize,
    n_dims: usize,
    p_self: f64,
    min_separation: f64,
) -> SyntheticHmm {
    let mut rng = seeded(seed);
    let means = separated_means(&mut rng, n_states, n_dims, min_separation);
    let chols: Vec<DMatrix<f64>> = (0..n_states)
        .map(|_| random_covariance_factor(&mut rng, n_dims))
        .collect();
    let mut z = rng.random_range(0..n_states);
    let mut data = Vec::with_capacity(n_frames * n_dims);
    let mut labels = Vec::with_capacity(n_frames);
    for _ in 0..n_frames {
        if n_states > 1 && rng.random::<f64>() > p_self {
            z = (z + 1 + rng.random_range(0..n_states - 1)) % n_states;
        }
        labels.push(z as u32);
        let e = DVector::from_fn(n_dims, |_, _| normal(&mut rng));
        let y = &means[z] + &chols[z] * e;
        data.extend(y.iter());
    }
    SyntheticHmm {
        data,
        labels,
        n_dims,
    }
}

/// Generates `n_frames` frames of a K-state sticky switching VAR(r) chain in D dimensions, like
/// the autoregressive peer's benchmark generator: state k is y_t = Σ_l A_kl y_{t−l} + b_k + e_t
/// with each A_kl a random orthonormal matrix times a diagonal uniform in [0.2, 0.9 / r) (so
/// the regime is stable), b_k uniform in [-2, 2)^D and e_t ~ N(0, 0.25 I); frames before the
/// first count as 0. Self-transition `p_self`, uniform switches otherwise.
pub fn sticky_var_chain(
    seed: u64,
    n_frames: usize,
    n_states: usize,
    n_dims: usize,
    lags: usize,
    p_self: f64,
) -> SyntheticHmm {
    let mut rng = seeded(seed);
    let d = n_dims;
    let regimes: Vec<(Vec<DMatrix<f64>>, DVector<f64>)> = (0..n_states)
        .map(|_| {
            let blocks = (0..lags)
                .map(|_| {
                    let q = random_orthonormal(&mut rng, d, d);
                    let scale =
                        DVector::from_fn(d, |_, _| rng.random_range(0.2..0.9 / lags as f64));
                    q * DMatrix::from_diagonal(&scale)
                })
                .collect();
            (
                blocks,
                DVector::from_fn(d, |_, _| rng.random_range(-2.0..2.0)),
            )
        })
        .collect();
    let mut z = rng.random_range(0..n_states);
    let mut data: Vec<f64> = Vec::with_capacity(n_frames * d);
    let mut labels = Vec::with_capacity(n_frames);
    for t in 0..n_frames {
        if n_states > 1 && rng.random::<f64>() > p_self {
            z = (z + 1 + rng.random_range(0..n_states - 1)) % n_states;
        }
        labels.push(z as u32);
        let (blocks, bias) = &regimes[z];
        let mut y = bias + DVector::from_fn(d, |_, _| 0.5 * normal(&mut rng));
        for (l, a) in blocks.iter().enumerate() {
            if t > l {
                let prev = DVector::from_column_slice(&data[(t - l - 1) * d..(t - l) * d]);
                y += a * prev;
            }
        }
        data.extend(y.iter());
    }
    SyntheticHmm {
        data,
        labels,
        n_dims,
    }
}

/// `n_states` means uniform in [-4, 4)^D, each drawn again until it is at least
/// `min_separation` from those before it (the separation is given up after 10 000 draws in
/// all: tiny boxes, many states).
fn separated_means(
    rng: &mut SeedRng,
    n_states: usize,
    n_dims: usize,
    min_separation: f64,
) -> Vec<DVector<f64>> {
    let mut means: Vec<DVector<f64>> = Vec::with_capacity(n_states);
    let mut tries = 0;
    while means.len() < n_states {
        let m = DVector::from_fn(n_dims, |_, _| rng.random_range(-4.0..4.0));
        tries += 1;
        if tries > 10_000 || means.iter().all(|o| (&m - o).norm() >= min_separation) {
            means.push(m);
        }
    }
    means
}

/// The lower Cholesky factor of a random D × D covariance Q diag(λ) Qᵀ: Q a random orthonormal
/// matrix, λ uniform in [0.5, 1.5).
fn random_covariance_factor(rng: &mut SeedRng, n_dims: usize) -> DMatrix<f64> {
    let q = random_orthonormal(rng, n_dims, n_dims);
    let ev = DVector::from_fn(n_dims, |_, _| rng.random_range(0.5..1.5));
    let cov = &q * DMatrix::from_diagonal(&ev) * q.transpose();
    let cov = (&cov + cov.transpose()) * 0.5;
    nalgebra::Cholesky::new(cov)
        .expect("positive definite by construction")
        .l()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_chain_with_its_states_sticky_and_apart() {
        let (k, d, p_self) = (5, 3, 0.95);
        let a = sticky_gaussian_hmm(3, 4000, k, d, p_self, 4.0);
        let b = sticky_gaussian_hmm(3, 4000, k, d, p_self, 4.0);
        assert_eq!(
            (a.data.len(), a.labels.len(), a.n_dims),
            (4000 * d, 4000, d)
        );
        assert!(a.data == b.data && a.labels == b.labels);
        assert_ne!(a.data, sticky_gaussian_hmm(4, 4000, k, d, p_self, 4.0).data);
        assert!(a.labels.iter().all(|&z| (z as usize) < k));
        // Switches happen at rate 1 - p_self (0.05: 200 expected of 3999 steps).
        let switches = a.labels.windows(2).filter(|w| w[0] != w[1]).count();
        assert!((150..250).contains(&switches), "{switches}");
        // Per-state sample means stay at least the separation apart, less the noise.
        let mean = |s: u32| {
            let rows: Vec<&[f64]> = a
                .data
                .chunks(d)
                .zip(&a.labels)
                .filter(|&(_, &z)| z == s)
                .map(|(r, _)| r)
                .collect();
            DVector::from_fn(d, |j, _| {
                rows.iter().map(|r| r[j]).sum::<f64>() / rows.len() as f64
            })
        };
        let means: Vec<DVector<f64>> = (0..k as u32).map(mean).collect();
        for i in 0..k {
            for j in 0..i {
                assert!((&means[i] - &means[j]).norm() > 3.0);
            }
        }
    }
}
