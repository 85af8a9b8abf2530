//! Gaussian emissions with independent Normal / inverse-Wishart priors (seed study eqs. 4-9).
//!
//! Prior: μ_k ~ N(μ₀, Σ₀), Σ_k ~ IW(ν, νΔ) (scale matrix νΔ, so E(Σ_k) = νΔ/(ν − D − 1)).
//! The blocked Gibbs step draws, for each state k with data Y_k (n = |Y_k|, s = Σ y):
//! - eq. 4, 6, 7: Σ_k | μ_k ~ IW(ν + n, νΔ + Σ_{y∈Y_k} (y − μ_k)(y − μ_k)ᵀ);
//! - eq. 5, 8, 9: μ_k | Σ_k ~ N(μ̄, Σ̄), Σ̄ = (Σ₀⁻¹ + n Σ_k⁻¹)⁻¹,
//!   μ̄ = Σ̄ (Σ₀⁻¹ μ₀ + Σ_k⁻¹ s). The printed eq. 9 has Σ_k where Σ_k⁻¹ belongs; this is the
//!   corrected form (Fox et al. 2011, the Normal conditional of a Gaussian mean).
//!
//! Each [`Gaussian`] caches its Cholesky factor and ln|Σ| = 2 Σ ln L_ii; Mahalanobis terms use
//! triangular solves.

use nalgebra::{Cholesky, DMatrix, DVector, Dyn};
use rand::Rng;
use rand_distr::{ChiSquared, Distribution, StandardNormal};

use super::ModelError;
use super::aligned::AlignedVec;
use super::emission::{LANES, Simd, padded};
use crate::config::{ModelConfig, PriorMode};

/// ln(2π).
pub const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// The emission priors, with the factorisations the sampler reuses.
#[derive(Debug, Clone)]
pub struct Priors {
    /// D, the dimension of the (reduced) data.
    pub n_dims: usize,
    /// μ₀, mean of the Normal prior on state means.
    pub mu0: DVector<f64>,
    /// Σ₀, covariance of the Normal prior on state means.
    pub sigma0: DMatrix<f64>,
    /// ν, inverse-Wishart degrees of freedom.
    pub nu: f64,
    /// Δ, so the inverse-Wishart scale matrix is νΔ.
    pub delta: DMatrix<f64>,
    /// Σ₀⁻¹.
    sigma0_inv: DMatrix<f64>,
    /// Σ₀⁻¹ μ₀.
    sigma0_inv_mu0: DVector<f64>,
    /// Cholesky factor of νΔ.
    scale_chol: DMatrix<f64>,
    /// Cholesky factor of Σ₀.
    sigma0_chol: DMatrix<f64>,
}

impl Priors {
    /// Priors from explicit values. Fails if Σ₀ or Δ is not positive definite, or ν ≤ D − 1.
    pub fn new(
        mu0: DVector<f64>,
        sigma0: DMatrix<f64>,
        nu: f64,
        delta: DMatrix<f64>,
    ) -> Result<Self, ModelError> {
        let n_dims = mu0.len();
        if sigma0.nrows() != n_dims || delta.nrows() != n_dims {
            return Err(ModelError::Width {
                expected: n_dims,
                found: sigma0.nrows().max(delta.nrows()),
            });
        }
        if nu <= n_dims as f64 - 1.0 || !nu.is_finite() {
            return Err(ModelError::Prior {
                what: "nu must exceed D - 1",
            });
        }
        let s0 = Cholesky::new(sigma0.clone()).ok_or(ModelError::Prior {
            what: "Sigma_0 is not positive definite",
        })?;
        let sigma0_inv = s0.inverse();
        let sigma0_chol = s0.l();
        let sigma0_inv_mu0 = &sigma0_inv * &mu0;
        let scale_chol = Cholesky::new(&delta * nu)
            .ok_or(ModelError::Prior {
                what: "Delta is not positive definite",
            })?
            .l();
        Ok(Self {
            n_dims,
            mu0,
            sigma0,
            nu,
            delta,
            sigma0_inv,
            sigma0_inv_mu0,
            scale_chol,
            sigma0_chol,
        })
    }

    /// Priors from the config: μ₀ = 0, ν = D + `nu_offset`, and Σ₀, Δ either absolute
    /// (d_s I, d_f I) or `auto` multiples of the reduced data's per-dimension variance.
    pub fn from_config(config: &ModelConfig, data_var: &[f64]) -> Result<Self, ModelError> {
        let n_dims = data_var.len();
        if n_dims == 0 {
            return Err(ModelError::NoData);
        }
        // A dimension with zero variance would give a singular prior: floor it relative to the rest.
        let max_var = data_var.iter().copied().fold(0.0f64, f64::max);
        if max_var <= 0.0 || !max_var.is_finite() {
            return Err(ModelError::Prior {
                what: "the data has no variance",
            });
        }
        let var: Vec<f64> = data_var.iter().map(|v| v.max(max_var * 1e-12)).collect();
        let (s0, d) = match config.prior {
            PriorMode::Auto => (
                DMatrix::from_diagonal(&DVector::from_iterator(
                    n_dims,
                    var.iter().map(|v| v * config.mean_prior_scale),
                )),
                DMatrix::from_diagonal(&DVector::from_iterator(
                    n_dims,
                    var.iter().map(|v| v * config.cov_prior_scale),
                )),
            ),
            PriorMode::Absolute => (
                DMatrix::identity(n_dims, n_dims) * config.d_s,
                DMatrix::identity(n_dims, n_dims) * config.d_f,
            ),
        };
        Self::new(
            DVector::zeros(n_dims),
            s0,
            n_dims as f64 + config.nu_offset,
            d,
        )
    }

    /// Lower Cholesky factor of Σ₀.
    pub fn sigma0_chol(&self) -> &DMatrix<f64> {
        &self.sigma0_chol
    }

    /// Lower Cholesky factor of the inverse-Wishart scale νΔ.
    pub fn scale_chol(&self) -> &DMatrix<f64> {
        &self.scale_chol
    }

    /// Draws θ = (μ, Σ) from the prior (the caller factors Σ).
    pub fn sample_prior<R: Rng + ?Sized>(&self, rng: &mut R) -> (DVector<f64>, DMatrix<f64>) {
        let cov = sample_inverse_wishart(self.nu, &self.scale_chol, rng);
        let mean = &self.mu0 + &self.sigma0_chol * standard_normal_vector(self.n_dims, rng);
        (mean, cov)
    }
}

/// Sufficient statistics of the frames assigned to one state: n, Σ y, Σ y yᵀ.
#[derive(Debug, Clone, PartialEq)]
pub struct SuffStats {
    /// n = |Y_k|.
    pub n: f64,
    /// Σ y.
    pub sum: DVector<f64>,
    /// Σ y yᵀ (lower triangle kept up to date; see [`SuffStats::symmetrize`]).
    pub outer: DMatrix<f64>,
}

impl SuffStats {
    /// Empty statistics for dimension D.
    pub fn new(n_dims: usize) -> Self {
        Self {
            n: 0.0,
            sum: DVector::zeros(n_dims),
            outer: DMatrix::zeros(n_dims, n_dims),
        }
    }

    /// Resets to empty.
    pub fn clear(&mut self) {
        self.n = 0.0;
        self.sum.fill(0.0);
        self.outer.fill(0.0);
    }

    /// Adds one frame (lower triangle of the outer product only).
    #[inline]
    pub fn add(&mut self, y: &[f64]) {
        let d = y.len();
        debug_assert_eq!(d, self.sum.len());
        self.n += 1.0;
        for (s, v) in self.sum.as_mut_slice().iter_mut().zip(y) {
            *s += v;
        }
        // Column-major storage: column j holds (i, j) for i >= j at j·D + i.
        let outer = self.outer.as_mut_slice();
        for (j, &yj) in y.iter().enumerate() {
            let col = &mut outer[j * d + j..(j + 1) * d];
            for (o, &yi) in col.iter_mut().zip(&y[j..]) {
                *o += yi * yj;
            }
        }
    }

    /// Adds one frame with weight w (a posterior responsibility; lower triangle only).
    #[inline]
    pub fn add_weighted(&mut self, y: &[f64], w: f64) {
        let d = y.len();
        self.n += w;
        for i in 0..d {
            let wyi = w * y[i];
            self.sum[i] += wyi;
            for j in 0..=i {
                self.outer[(i, j)] += wyi * y[j];
            }
        }
    }

    /// Multiplies the count and both sums by `factor` (a decay, or the emission weight of a
    /// tempered likelihood: the statistics of frames whose density is raised to that power).
    pub fn scale(&mut self, factor: f64) {
        self.n *= factor;
        self.sum *= factor;
        self.outer *= factor;
    }

    /// Copies the lower triangle of the outer-product sum to the upper.
    pub fn symmetrize(&mut self) {
        let d = self.sum.len();
        for i in 0..d {
            for j in 0..i {
                self.outer[(j, i)] = self.outer[(i, j)];
            }
        }
    }

    /// Σ (y − μ)(y − μ)ᵀ = Σ y yᵀ − μ sᵀ − s μᵀ + n μ μᵀ (requires [`symmetrize`](Self::symmetrize)).
    pub fn scatter_about(&self, mu: &DVector<f64>) -> DMatrix<f64> {
        let ms = mu * self.sum.transpose();
        &self.outer - &ms - ms.transpose() + mu * mu.transpose() * self.n
    }
}

/// Per-state sufficient statistics of one pass in flat buffers: for state k, n, Σ y and the
/// lower triangle of Σ y yᵀ, each row i (entries (i, 0..=i)) starting a padded row of `width` =
/// D rounded up to [`LANES`] values. Frames are added in runs of one state ([`add_frames`]),
/// up to eight at a time: each 8-lane block of a row is loaded once, takes
/// `acc = acc + y_i · y[block]` for every frame of the group in order (a multiply then an add,
/// so the sums are rounded exactly as one frame at a time), and is stored once. Columns beyond
/// i in a row's last block collect unused products; frames are zero-padded to `width`. With
/// autoregressive inputs of (r + 1) D = 36 values a frame is 100 blocks where the scalar
/// triangle was 666 multiply-adds, and the accumulator's memory is touched once per group.
///
/// [`add_frames`]: StatsAccumulator::add_frames
#[derive(Debug, Clone, Default)]
pub struct StatsAccumulator {
    n_dims: usize,
    width: usize,
    stride: usize,
    buf: AlignedVec,
    /// Up to [`GROUP`] frames being added, each zero-padded to `width`.
    frames: AlignedVec,
    /// The kernel set the groups are added with.
    simd: Simd,
}

/// Frames of one state added per pass over its accumulator.
const GROUP: usize = 8;

impl StatsAccumulator {
    /// Zeroed statistics for `n_states` states of dimension D (reuses the buffers).
    pub fn reset(&mut self, n_states: usize, n_dims: usize) {
        self.n_dims = n_dims;
        self.width = padded(n_dims);
        // n, then the sum's padded row, then D padded rows: a multiple of LANES, so every
        // state's block starts on a 64-byte line.
        self.stride = (n_dims + 2) * self.width;
        let len = n_states * self.stride;
        if self.buf.len() < len {
            self.buf.resize(len);
        }
        self.buf[..len].fill(0.0);
        if self.frames.len() < GROUP * self.width {
            self.frames.resize(GROUP * self.width);
        }
        self.frames.fill(0.0);
        self.simd = Simd::detect();
    }

    /// Adds frame `y` to state k.
    pub fn add(&mut self, k: usize, y: &[f64]) {
        assert_eq!(y.len(), self.n_dims);
        self.add_frames(k, y, 0, 1);
    }

    /// Adds `count` frames to state k, frame f being `data[f · step..f · step + D]` (`step`
    /// = D for consecutive frames; smaller for the overlapping inputs of autoregressive
    /// states, whose D here is (r + 1) times the frame's).
    pub fn add_frames(&mut self, k: usize, data: &[f64], step: usize, count: usize) {
        let (d, w) = (self.n_dims, self.width);
        assert!((k + 1) * self.stride <= self.buf.len());
        assert!(count == 0 || (count - 1) * step + d <= data.len());
        let acc = &mut self.buf[k * self.stride..(k + 1) * self.stride];
        let mut f = 0;
        while f < count {
            let g = (count - f).min(GROUP);
            for (i, frame) in self.frames.chunks_exact_mut(w).take(g).enumerate() {
                let start = (f + i) * step;
                frame[..d].copy_from_slice(&data[start..start + d]);
            }
            for _ in 0..g {
                acc[0] += 1.0;
            }
            let frames = &self.frames[..g * w];
            match self.simd {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: Avx512 is only selected when the CPU reports avx512f.
                Simd::Avx512 => unsafe { add_group_avx512(&mut acc[w..], frames, w, d) },
                #[cfg(target_arch = "x86_64")]
                // SAFETY: Avx2Fma is only selected when the CPU reports avx2.
                Simd::Avx2Fma => unsafe { add_group_avx2(&mut acc[w..], frames, w, d) },
                _ => add_group(&mut acc[w..], frames, w, d),
            }
            f += g;
        }
    }

    /// Writes the statistics into `out` (one per state, symmetric outer products).
    pub fn write_to(&self, out: &mut [SuffStats]) {
        let (d, w) = (self.n_dims, self.width);
        for (k, s) in out.iter_mut().enumerate() {
            let acc = &self.buf[k * self.stride..(k + 1) * self.stride];
            s.n = acc[0];
            s.sum.as_mut_slice().copy_from_slice(&acc[w..w + d]);
            for i in 0..d {
                let row = &acc[(i + 2) * w..(i + 2) * w + i + 1];
                for (j, &v) in row.iter().enumerate() {
                    s.outer[(i, j)] = v;
                    s.outer[(j, i)] = v;
                }
            }
        }
    }
}

/// A group of frames (each `w` wide, zero-padded) into a state's sum and triangle rows (`acc`:
/// the sum's row then D rows, each `w` wide), block by block, frames in order.
fn add_group(acc: &mut [f64], frames: &[f64], w: usize, d: usize) {
    assert!(acc.len() >= (d + 1) * w && w.is_multiple_of(LANES) && d <= w);
    let (sum, rows) = acc.split_at_mut(w);
    for frame in frames.chunks_exact(w) {
        for (s, &v) in sum.iter_mut().zip(frame) {
            *s += v;
        }
    }
    for i in 0..d {
        let cols = (i / LANES + 1) * LANES;
        let row = &mut rows[i * w..i * w + cols];
        for frame in frames.chunks_exact(w) {
            let yi = frame[i];
            for (o, &yj) in row.iter_mut().zip(&frame[..cols]) {
                *o += yi * yj;
            }
        }
    }
}

/// [`add_group`] in vector registers of `$lanes` f64 lanes: the same multiplies and adds in the
/// same order (no FMA), each block loaded and stored once per group. Row i's blocks run to
/// the one holding column i (the portable kernel's last 8-column block may go further; those
/// columns are never read). One body for the AVX-512 and AVX2 kernels.
macro_rules! add_group_simd {
    ($name:ident, $feature:literal, $lanes:literal, $load:ident, $store:ident, $add:ident,
     $mul:ident, $set1:ident) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        unsafe fn $name(acc: &mut [f64], frames: &[f64], w: usize, d: usize) {
            use std::arch::x86_64::*;
            assert!(acc.len() >= (d + 1) * w && w.is_multiple_of($lanes) && d <= w);
            assert!(frames.len().is_multiple_of(w));
            let n_frames = frames.len() / w;
            let (ap, fp) = (acc.as_mut_ptr(), frames.as_ptr());
            // SAFETY: the sum's row is acc[..w] and row i acc[(i + 1)·w..(i + 2)·w], whose
            // blocks at c < (i / lanes + 1)·lanes <= w are read and written; frame g is read at
            // g·w + c + lanes <= n_frames·w and at g·w + i, i < d <= w: all within the asserted
            // lengths.
            unsafe {
                let mut c = 0;
                while c < w {
                    let mut s = $load(ap.add(c));
                    for g in 0..n_frames {
                        s = $add(s, $load(fp.add(g * w + c)));
                    }
                    $store(ap.add(c), s);
                    c += $lanes;
                }
                for i in 0..d {
                    let row = ap.add((i + 1) * w);
                    let mut c = 0;
                    while c <= i {
                        let mut o = $load(row.add(c));
                        for g in 0..n_frames {
                            let f = fp.add(g * w);
                            o = $add(o, $mul($set1(*f.add(i)), $load(f.add(c))));
                        }
                        $store(row.add(c), o);
                        c += $lanes;
                    }
                }
            }
        }
    };
}

add_group_simd!(
    add_group_avx512,
    "avx512f",
    8,
    _mm512_loadu_pd,
    _mm512_storeu_pd,
    _mm512_add_pd,
    _mm512_mul_pd,
    _mm512_set1_pd
);
add_group_simd!(
    add_group_avx2,
    "avx2",
    4,
    _mm256_loadu_pd,
    _mm256_storeu_pd,
    _mm256_add_pd,
    _mm256_mul_pd,
    _mm256_set1_pd
);

/// ln Γ_D(a), the multivariate Gamma function.
pub fn ln_mvgamma(d: usize, a: f64) -> f64 {
    let df = d as f64;
    df * (df - 1.0) / 4.0 * std::f64::consts::PI.ln()
        + (0..d)
            .map(|j| statrs::function::gamma::ln_gamma(a - j as f64 / 2.0))
            .sum::<f64>()
}

/// The lower Cholesky factor L of a covariance and ln|Σ| = 2 Σ ln L_ii; `state` names the state
/// in the error.
pub fn cholesky_and_ln_det(
    cov: &DMatrix<f64>,
    state: usize,
) -> Result<(DMatrix<f64>, f64), ModelError> {
    let chol = Cholesky::new(cov.clone())
        .ok_or(ModelError::Cholesky { state })?
        .l();
    let ln_det = 2.0 * chol.diagonal().iter().map(|x| x.ln()).sum::<f64>();
    Ok((chol, ln_det))
}

/// A Gaussian state with its cached Cholesky factor.
#[derive(Debug, Clone)]
pub struct Gaussian {
    /// μ_k.
    pub mean: DVector<f64>,
    /// Σ_k.
    pub cov: DMatrix<f64>,
    /// Lower Cholesky factor of Σ_k.
    pub chol: DMatrix<f64>,
    /// ln|Σ_k| = 2 Σ ln L_ii.
    pub ln_det: f64,
}

impl Gaussian {
    /// One-dimensional states from (mean, variance) pairs, state k the k-th (tests' fixtures).
    #[cfg(test)]
    pub(crate) fn scalars(params: &[(f64, f64)]) -> Vec<Self> {
        params
            .iter()
            .enumerate()
            .map(|(k, &(mean, var))| {
                let (mean, cov) = (
                    DVector::from_vec(vec![mean]),
                    DMatrix::from_element(1, 1, var),
                );
                Self::new(mean, cov, k).expect("a positive variance")
            })
            .collect()
    }

    /// Builds the state and its cache; `state` names it in the error.
    pub fn new(mean: DVector<f64>, cov: DMatrix<f64>, state: usize) -> Result<Self, ModelError> {
        let (chol, ln_det) = cholesky_and_ln_det(&cov, state)?;
        Ok(Self {
            mean,
            cov,
            chol,
            ln_det,
        })
    }

    /// ln N(y; μ, Σ) by a triangular solve (for tests and single evaluations).
    pub fn ln_pdf(&self, y: &[f64]) -> f64 {
        let d = y.len();
        let mut r = DVector::from_iterator(d, y.iter().zip(self.mean.iter()).map(|(a, b)| a - b));
        self.chol.solve_lower_triangular_mut(&mut r);
        -0.5 * (d as f64 * LN_2PI + self.ln_det + r.norm_squared())
    }
}

/// A vector of D standard normal draws.
pub fn standard_normal_vector<R: Rng + ?Sized>(n: usize, rng: &mut R) -> DVector<f64> {
    DVector::from_iterator(
        n,
        (0..n).map(|_| Distribution::<f64>::sample(&StandardNormal, rng)),
    )
}

/// Σ ~ IW(ν, Ψ) (density ∝ |Σ|^{-(ν+D+1)/2} exp(−tr(Ψ Σ⁻¹)/2), mean Ψ/(ν − D − 1)), given
/// the lower Cholesky factor U of Ψ, by the Bartlett decomposition: with A lower triangular,
/// A_ii = √χ²(ν − i), A_ij ~ N(0, 1) (i > j), W = U⁻ᵀ A Aᵀ U⁻¹ ~ Wishart(ν, Ψ⁻¹), so
/// Σ = W⁻¹ = (U A⁻ᵀ)(U A⁻ᵀ)ᵀ.
pub fn sample_inverse_wishart<R: Rng + ?Sized>(
    nu: f64,
    scale_chol: &DMatrix<f64>,
    rng: &mut R,
) -> DMatrix<f64> {
    let d = scale_chol.nrows();
    let mut a = DMatrix::<f64>::zeros(d, d);
    for i in 0..d {
        let chi = ChiSquared::new(nu - i as f64).expect("nu > D - 1 checked in Priors::new");
        a[(i, i)] = chi.sample(rng).sqrt();
        for j in 0..i {
            a[(i, j)] = Distribution::<f64>::sample(&StandardNormal, rng);
        }
    }
    // A⁻ᵀ: solve Aᵀ X = I (upper triangular).
    let a_inv_t = a
        .transpose()
        .solve_upper_triangular(&DMatrix::identity(d, d))
        .expect("Bartlett factor has a positive diagonal");
    let b = scale_chol * a_inv_t;
    let sigma = &b * b.transpose();
    // Exact symmetry, for the Cholesky cache.
    (&sigma + sigma.transpose()) * 0.5
}

/// Eq. 4, 6, 7: Σ_k | μ_k, Y_k ~ IW(ν + n, νΔ + Σ (y − μ)(y − μ)ᵀ).
pub fn sample_cov_given_mean<R: Rng + ?Sized>(
    priors: &Priors,
    stats: &SuffStats,
    mean: &DVector<f64>,
    state: usize,
    rng: &mut R,
) -> Result<DMatrix<f64>, ModelError> {
    let scale = &priors.delta * priors.nu + stats.scatter_about(mean);
    let scale = (&scale + scale.transpose()) * 0.5;
    let chol = Cholesky::<f64, Dyn>::new(scale)
        .ok_or(ModelError::Cholesky { state })?
        .l();
    Ok(sample_inverse_wishart(priors.nu + stats.n, &chol, rng))
}

/// Eq. 5, 8, 9 (corrected): μ_k | Σ_k, Y_k ~ N(μ̄, Σ̄), Σ̄⁻¹ = Σ₀⁻¹ + n Σ_k⁻¹,
/// μ̄ = Σ̄ (Σ₀⁻¹ μ₀ + Σ_k⁻¹ s). Returns the draw; `cov_chol` is the Cholesky factor of Σ_k.
pub fn sample_mean_given_cov<R: Rng + ?Sized>(
    priors: &Priors,
    stats: &SuffStats,
    cov_chol: &DMatrix<f64>,
    state: usize,
    rng: &mut R,
) -> Result<DVector<f64>, ModelError> {
    let d = priors.n_dims;
    // Σ_k⁻¹ from its factor: L⁻ᵀ L⁻¹.
    let l_inv = cov_chol
        .solve_lower_triangular(&DMatrix::identity(d, d))
        .ok_or(ModelError::Cholesky { state })?;
    let cov_inv = l_inv.transpose() * &l_inv;
    let precision = &priors.sigma0_inv + &cov_inv * stats.n;
    let precision = (&precision + precision.transpose()) * 0.5;
    let h = &priors.sigma0_inv_mu0 + &cov_inv * &stats.sum;
    let pc = Cholesky::new(precision).ok_or(ModelError::Cholesky { state })?;
    let mean = pc.solve(&h);
    // x = μ̄ + L_P⁻ᵀ ε has covariance (L_P L_Pᵀ)⁻¹ = Σ̄.
    let mut eps = standard_normal_vector(d, rng);
    pc.l().transpose().solve_upper_triangular_mut(&mut eps);
    Ok(mean + eps)
}

/// The analytic moments of the Normal conditional (for tests and the posterior mean).
pub fn mean_conditional_moments(
    priors: &Priors,
    stats: &SuffStats,
    cov: &DMatrix<f64>,
) -> (DVector<f64>, DMatrix<f64>) {
    let cov_inv = cov.clone().try_inverse().expect("positive definite");
    let sigma_bar = (&priors.sigma0_inv + &cov_inv * stats.n)
        .try_inverse()
        .expect("positive definite");
    let mu_bar = &sigma_bar * (&priors.sigma0_inv_mu0 + cov_inv * &stats.sum);
    (mu_bar, sigma_bar)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::seeded;

    fn spd(d: usize, seed: u64) -> DMatrix<f64> {
        let mut rng = seeded(seed);
        let a = DMatrix::from_fn(d, d, |_, _| {
            Distribution::<f64>::sample(&StandardNormal, &mut rng)
        });
        &a * a.transpose() + DMatrix::identity(d, d) * 0.5
    }

    #[test]
    fn inverse_wishart_draws_match_the_analytic_mean_and_variance() {
        // E[Σ] = Ψ/(ν−D−1); Var[Σ_ii] = 2 Ψ_ii² / ((ν−D−1)²(ν−D−3)).
        let (d, nu) = (3, 12.0);
        let psi = spd(d, 3);
        let chol = Cholesky::new(psi.clone()).unwrap().l();
        let mut rng = seeded(11);
        let n = 40_000;
        let mut mean = DMatrix::<f64>::zeros(d, d);
        let mut sq = DVector::<f64>::zeros(d);
        for _ in 0..n {
            let s = sample_inverse_wishart(nu, &chol, &mut rng);
            mean += &s;
            for i in 0..d {
                sq[i] += s[(i, i)] * s[(i, i)];
            }
        }
        mean /= n as f64;
        let expect = &psi / (nu - d as f64 - 1.0);
        for i in 0..d {
            for j in 0..d {
                let tol = 0.03 * (expect[(i, i)] * expect[(j, j)]).sqrt();
                assert!(
                    (mean[(i, j)] - expect[(i, j)]).abs() < tol,
                    "E[S]({i},{j}) {} vs {}",
                    mean[(i, j)],
                    expect[(i, j)]
                );
            }
            let var = sq[i] / n as f64 - mean[(i, i)].powi(2);
            let k = nu - d as f64;
            let expect_var = 2.0 * psi[(i, i)].powi(2) / ((k - 1.0).powi(2) * (k - 3.0));
            assert!(
                (var / expect_var - 1.0).abs() < 0.1,
                "Var[S_{i}{i}] {var} vs {expect_var}"
            );
        }
    }

    #[test]
    fn mean_conditional_matches_its_analytic_moments_and_uses_the_precision() {
        // Data with a covariance far from identity, so Σ in place of Σ⁻¹ (the printed eq. 9)
        // gives a visibly different mean.
        let d = 3;
        let cov = spd(d, 5) * 0.02;
        let priors = Priors::new(
            DVector::from_vec(vec![1.0, -1.0, 0.5]),
            DMatrix::identity(d, d) * 4.0,
            6.0,
            DMatrix::identity(d, d),
        )
        .unwrap();
        let mut stats = SuffStats::new(d);
        let mut rng = seeded(2);
        for t in 0..7 {
            let y = [0.3 * t as f64, 1.0 - 0.1 * t as f64, 2.0];
            stats.add(&y);
        }
        stats.symmetrize();
        let (mu_bar, sigma_bar) = mean_conditional_moments(&priors, &stats, &cov);
        let chol = Cholesky::new(cov.clone()).unwrap().l();
        let n = 60_000;
        let mut m = DVector::<f64>::zeros(d);
        let mut c = DMatrix::<f64>::zeros(d, d);
        for _ in 0..n {
            let x = sample_mean_given_cov(&priors, &stats, &chol, 0, &mut rng).unwrap();
            m += &x;
            c += &x * x.transpose();
        }
        m /= n as f64;
        c = c / n as f64 - &m * m.transpose();
        for i in 0..d {
            let sd = sigma_bar[(i, i)].sqrt();
            assert!(
                (m[i] - mu_bar[i]).abs() < 0.02 * sd + 1e-12,
                "mean {i}: {} vs {}",
                m[i],
                mu_bar[i]
            );
            for j in 0..d {
                let tol = 0.03 * (sigma_bar[(i, i)] * sigma_bar[(j, j)]).sqrt();
                assert!((c[(i, j)] - sigma_bar[(i, j)]).abs() < tol, "cov ({i},{j})");
            }
        }
        // The printed (wrong) eq. 9 would centre elsewhere: make sure the test could tell.
        let wrong = &sigma_bar * (&priors.sigma0_inv_mu0 + &cov * &stats.sum);
        let gap = (&wrong - &mu_bar).norm();
        assert!(
            gap > 10.0 * sigma_bar.diagonal().map(f64::sqrt).max(),
            "the test must separate eq. 9 from its typo"
        );
        // Closed form, n → 0 limit: the prior.
        let empty = SuffStats::new(d);
        let (mu0, s0) = mean_conditional_moments(&priors, &empty, &cov);
        assert!((mu0 - &priors.mu0).norm() < 1e-12 && (s0 - &priors.sigma0).norm() < 1e-12);
    }

    #[test]
    fn covariance_conditional_centres_on_its_posterior_scale() {
        // E[Σ | μ, Y] = (νΔ + S_μ)/(ν + n − D − 1).
        let d = 2;
        let priors = Priors::new(
            DVector::zeros(d),
            DMatrix::identity(d, d),
            5.0,
            DMatrix::identity(d, d) * 0.3,
        )
        .unwrap();
        let mut stats = SuffStats::new(d);
        for t in 0..20 {
            let y = [(t as f64 * 0.7).sin() * 2.0, (t as f64 * 1.3).cos() + 1.0];
            stats.add(&y);
        }
        stats.symmetrize();
        let mu = DVector::from_vec(vec![0.1, 0.9]);
        let expect = (&priors.delta * priors.nu + stats.scatter_about(&mu))
            / (priors.nu + stats.n - d as f64 - 1.0);
        let mut rng = seeded(9);
        let n = 40_000;
        let mut mean = DMatrix::<f64>::zeros(d, d);
        for _ in 0..n {
            mean += sample_cov_given_mean(&priors, &stats, &mu, 0, &mut rng).unwrap();
        }
        mean /= n as f64;
        assert!(
            (&mean - &expect).norm() < 0.01 * expect.norm(),
            "{mean} vs {expect}"
        );
    }

    #[test]
    fn flat_accumulator_matches_the_matrix_statistics() {
        let mut rng = seeded(3);
        let (d, l) = (4, 3);
        let mut acc = StatsAccumulator::default();
        acc.reset(l, d);
        let mut direct = vec![SuffStats::new(d); l];
        for t in 0..200 {
            let y: Vec<f64> = (0..d)
                .map(|_| Distribution::<f64>::sample(&StandardNormal, &mut rng) + 1e3)
                .collect();
            acc.add(t % l, &y);
            direct[t % l].add(&y);
        }
        direct.iter_mut().for_each(SuffStats::symmetrize);
        let mut flat = vec![SuffStats::new(d); l];
        acc.write_to(&mut flat);
        assert_eq!(flat, direct);
    }

    #[test]
    fn runs_of_overlapping_inputs_match_frame_by_frame_statistics_with_every_kernel() {
        let mut rng = seeded(4);
        // Widths inside one block, across blocks and the 36 inputs of D = 12, r = 2; runs
        // shorter than, equal to and longer than a group; the inputs overlap as AR inputs do.
        for (n, step) in [(3, 3), (9, 3), (36, 12), (8, 8)] {
            for simd in Simd::all_available() {
                let l = 3;
                let runs = [(0, 1), (2, 8), (1, 19), (0, 5), (2, 16), (1, 3)];
                let total: usize = runs.iter().map(|r| r.1).sum();
                let data: Vec<f64> = (0..(total - 1) * step + n)
                    .map(|_| Distribution::<f64>::sample(&StandardNormal, &mut rng) + 1e3)
                    .collect();
                let mut acc = StatsAccumulator::default();
                acc.reset(l, n);
                acc.simd = simd;
                let mut direct = vec![SuffStats::new(n); l];
                let mut t = 0;
                for &(k, len) in &runs {
                    acc.add_frames(k, &data[t * step..], step, len);
                    for f in t..t + len {
                        direct[k].add(&data[f * step..f * step + n]);
                    }
                    t += len;
                }
                direct.iter_mut().for_each(SuffStats::symmetrize);
                let mut flat = vec![SuffStats::new(n); l];
                acc.write_to(&mut flat);
                assert_eq!(flat, direct, "n {n} step {step} {simd:?}");
            }
        }
    }

    #[test]
    fn gaussian_cache_matches_the_direct_density() {
        let d = 4;
        let cov = spd(d, 8);
        let mean = DVector::from_vec(vec![1.0, 2.0, -1.0, 0.0]);
        let g = Gaussian::new(mean.clone(), cov.clone(), 0).unwrap();
        let y = [0.5, 1.0, 0.0, 2.0];
        let diff = DVector::from_row_slice(&y) - &mean;
        let direct = -0.5
            * (d as f64 * LN_2PI
                + cov.determinant().ln()
                + (diff.transpose() * cov.try_inverse().unwrap() * &diff)[0]);
        assert!((g.ln_pdf(&y) - direct).abs() < 1e-10);
        assert!(matches!(
            Gaussian::new(mean, DMatrix::zeros(d, d), 7),
            Err(ModelError::Cholesky { state: 7 })
        ));
    }
}
