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

/// Generates `seconds` of motion at `rate_hz` that passes smoothly between `n_states` poses in
/// `n_dims` dimensions, the way motion capture oversamples a body: each pose (its mean drawn
/// from N(0, I)) is held for 2 to 6 s (uniform; never the same pose twice in a row), the path
/// between poses is the pose sequence smoothed by a Gaussian kernel of 0.1 s, and the jitter about
/// it is white noise smoothed by a Gaussian kernel of 0.03 s, of standard deviation 0.35 per
/// dimension. The labels are the held poses. Every 4th frame of a chain at 120 Hz is the same
/// motion captured at 30 Hz.
pub fn smooth_pose_chain(
    seed: u64,
    rate_hz: f64,
    seconds: f64,
    n_states: usize,
    n_dims: usize,
) -> SyntheticHmm {
    let mut rng = seeded(seed);
    let n_frames = (seconds * rate_hz) as usize;
    let means: Vec<Vec<f64>> = (0..n_states)
        .map(|_| (0..n_dims).map(|_| normal(&mut rng)).collect())
        .collect();
    let mut labels = Vec::with_capacity(n_frames);
    let mut prev = usize::MAX;
    while labels.len() < n_frames {
        let k = rng.random_range(0..n_states);
        if k == prev && n_states > 1 {
            continue;
        }
        let hold = (rng.random_range(2.0..6.0) * rate_hz) as usize;
        labels.extend(std::iter::repeat_n(k as u32, hold));
        prev = k;
    }
    labels.truncate(n_frames);
    let path = smooth_columns(
        &labels
            .iter()
            .flat_map(|&k| means[k as usize].iter().copied())
            .collect::<Vec<_>>(),
        n_dims,
        0.1 * rate_hz,
        false,
    );
    let white: Vec<f64> = (0..n_frames * n_dims).map(|_| normal(&mut rng)).collect();
    let jitter = smooth_columns(&white, n_dims, 0.03 * rate_hz, true);
    let data = path
        .iter()
        .zip(&jitter)
        .map(|(p, j)| p + 0.35 * j)
        .collect();
    SyntheticHmm {
        data,
        labels,
        n_dims,
    }
}

/// Each column of the row-major `values` (`d` columns) filtered by a Gaussian kernel of `sigma`
/// frames, the ends padded with their first and last value; `unit_power`: the kernel scaled so
/// white noise keeps its variance (else it sums to 1, so a held level keeps its value).
fn smooth_columns(values: &[f64], d: usize, sigma: f64, unit_power: bool) -> Vec<f64> {
    let n = values.len() / d;
    let half = (4.0 * sigma).ceil() as isize;
    let mut kernel: Vec<f64> = (-half..=half)
        .map(|i| (-0.5 * (i as f64 / sigma).powi(2)).exp())
        .collect();
    let norm = if unit_power {
        kernel.iter().map(|k| k * k).sum::<f64>().sqrt()
    } else {
        kernel.iter().sum()
    };
    kernel.iter_mut().for_each(|k| *k /= norm);
    let mut out = vec![0.0; values.len()];
    for t in 0..n as isize {
        for (i, k) in kernel.iter().enumerate() {
            let src = (t + i as isize - half).clamp(0, n as isize - 1) as usize;
            for c in 0..d {
                out[t as usize * d + c] += k * values[src * d + c];
            }
        }
    }
    out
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
