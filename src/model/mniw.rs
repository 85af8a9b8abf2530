//! Autoregressive emissions with a matrix-normal inverse-Wishart (MNIW) prior: the conjugate
//! pieces of a state that is a linear dynamical regime (docs/model.md, "Autoregressive states").
//!
//! A state k of lag order r explains frame y_t (D values) from its regressor
//! x_t = [y_{t−r}; …; y_{t−1}; 1] (p = D r + 1 values, the previous frames oldest first, so
//! they are the r frames stored just before y_t) as y_t = A_k x_t + e_t, e_t ~ N(0, Σ_k), with
//! A_k a D × p matrix. The prior is
//! - Σ_k ~ IW(ν₀, S₀) (mean S₀ / (ν₀ − D − 1));
//! - A_k | Σ_k ~ MN(M₀, Σ_k, K₀⁻¹): vec(A_k) ~ N(vec(M₀), K₀⁻¹ ⊗ Σ_k), K₀ the p × p column
//!   precision.
//!
//! Given the state's frames, with S_xx = Σ x xᵀ, S_yx = Σ y xᵀ, S_yy = Σ y yᵀ and n frames
//! ([`ArStats`]), the posterior is MNIW again ([`ArPosterior`]):
//! - K_n = K₀ + S_xx;
//! - M_n = (M₀ K₀ + S_yx) K_n⁻¹;
//! - S_n = S₀ + S_yy + M₀ K₀ M₀ᵀ − M_n K_n M_nᵀ;
//! - ν_n = ν₀ + n;
//!
//! and the blocked Gibbs step draws Σ_k ~ IW(ν_n, S_n), then A_k = M_n + L_Σ Z L_K⁻¹ with
//! Z a D × p matrix of standard normals, L_Σ L_Σᵀ = Σ_k and L_K L_Kᵀ = K_n, whose vec has
//! covariance K_n⁻¹ ⊗ Σ_k. The emission of a frame is the Gaussian density of its residual
//! y − A x under Σ_k, so a state's cached factor is L_Σ, as for a Gaussian state.

use nalgebra::{Cholesky, DMatrix, DVector, Dyn};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use super::ModelError;
use super::niw::{LN_2PI, SuffStats, cholesky_and_ln_det, ln_mvgamma, sample_inverse_wishart};

/// The number of values of the regressor of lag order `lags` over `n_dims` channels: the `lags`
/// previous frames and a constant.
pub fn regressor_len(n_dims: usize, lags: usize) -> usize {
    n_dims * lags + 1
}

/// Writes the regressor of frame `t` of `frames` (row-major, `n_dims` per frame) into `x`:
/// frames t−`lags`, …, t−1 (the stored frames just before t, in order) and a final 1. Needs
/// `t >= lags`.
pub fn regressor_into(frames: &[f64], n_dims: usize, lags: usize, t: usize, x: &mut [f64]) {
    debug_assert!(t >= lags && x.len() == regressor_len(n_dims, lags));
    x[..n_dims * lags].copy_from_slice(&frames[(t - lags) * n_dims..t * n_dims]);
    x[n_dims * lags] = 1.0;
}

/// The MNIW prior of an autoregressive state.
#[derive(Debug, Clone)]
pub struct MniwPrior {
    /// M₀, D × p: the prior mean of A.
    pub m0: DMatrix<f64>,
    /// K₀, p × p: the column precision of A's prior.
    pub k0: DMatrix<f64>,
    /// ν₀ > D − 1.
    pub nu0: f64,
    /// S₀, D × D, positive definite: the inverse-Wishart scale.
    pub s0: DMatrix<f64>,
    /// ln|K₀|.
    ln_det_k0: f64,
    /// ln|S₀|.
    ln_det_s0: f64,
}

impl MniwPrior {
    /// Checks the shapes and that K₀ and S₀ are positive definite and ν₀ > D − 1.
    pub fn new(
        m0: DMatrix<f64>,
        k0: DMatrix<f64>,
        nu0: f64,
        s0: DMatrix<f64>,
    ) -> Result<Self, ModelError> {
        let (d, p) = m0.shape();
        let bad = |what: &'static str| Err(ModelError::Prior { what });
        if k0.shape() != (p, p) || s0.shape() != (d, d) {
            return bad("M0 (D x p), K0 (p x p) and S0 (D x D) shapes disagree");
        }
        if !(nu0.is_finite() && nu0 > d as f64 - 1.0) {
            return bad("nu0 must exceed D - 1");
        }
        let (Ok((_, ln_det_k0)), Ok((_, ln_det_s0))) =
            (cholesky_and_ln_det(&k0, 0), cholesky_and_ln_det(&s0, 0))
        else {
            return bad("K0 and S0 must be positive definite");
        };
        Ok(Self {
            m0,
            k0,
            nu0,
            s0,
            ln_det_k0,
            ln_det_s0,
        })
    }

    /// The `auto` prior of lag order `lags` for data whose reduced channels have variances
    /// `var` and whose first differences have variances `diff_var` (docs/model.md,
    /// "Autoregressive states"):
    /// - M₀ = [0, …, 0, I, 0]: a priori a state continues its newest frame (y_t ≈ y_{t−1}), the
    ///   motion of smoothly sampled data;
    /// - K₀ = c · diag(var (each lag), 1) with c = `prior_frames`: the evidence of c frames of
    ///   the data's spread about M₀ (S_xx of n frames is about n · diag(var, 1));
    /// - ν₀ = D + `nu_offset`;
    /// - S₀ = (ν₀ − D − 1) · `noise_scale` · diag(diff_var), so E(Σ) = `noise_scale` ·
    ///   diag(diff_var): the innovation of a random walk on the data.
    pub fn auto(
        var: &[f64],
        diff_var: &[f64],
        lags: usize,
        prior_frames: f64,
        nu_offset: f64,
        noise_scale: f64,
    ) -> Result<Self, ModelError> {
        let d = var.len();
        if d == 0 || diff_var.len() != d || lags == 0 {
            return Err(ModelError::Prior {
                what: "an autoregressive prior needs channels and at least one lag",
            });
        }
        let p = regressor_len(d, lags);
        let floor = |v: &[f64]| {
            let max = v.iter().copied().fold(0.0f64, f64::max);
            if max > 0.0 && max.is_finite() {
                Ok(v.iter().map(|x| x.max(max * 1e-12)).collect::<Vec<_>>())
            } else {
                Err(ModelError::Prior {
                    what: "the data has no variance",
                })
            }
        };
        let (var, diff_var) = (floor(var)?, floor(diff_var)?);
        let mut m0 = DMatrix::zeros(d, p);
        for i in 0..d {
            m0[(i, (lags - 1) * d + i)] = 1.0;
        }
        let k0 = DMatrix::from_diagonal(&DVector::from_iterator(
            p,
            (0..p).map(|j| prior_frames * if j < d * lags { var[j % d] } else { 1.0 }),
        ));
        let nu0 = d as f64 + nu_offset;
        let s0 = DMatrix::from_diagonal(&DVector::from_iterator(
            d,
            diff_var
                .iter()
                .map(|v| (nu0 - d as f64 - 1.0).max(1.0) * noise_scale * v),
        ));
        Self::new(m0, k0, nu0, s0)
    }

    /// ln p(A, Σ) under the prior: ln MN(A; M₀, Σ, K₀⁻¹) + ln IW(Σ; ν₀, S₀).
    pub fn ln_density(&self, s: &ArState) -> f64 {
        let (d, p) = self.m0.shape();
        let (df, pf) = (d as f64, p as f64);
        let dev = &s.a - &self.m0;
        // tr(Σ⁻¹ (A − M₀) K₀ (A − M₀)ᵀ) + tr(Σ⁻¹ S₀) = tr(Σ⁻¹ [(A − M₀) K₀ (A − M₀)ᵀ + S₀]).
        let q = &dev * &self.k0 * dev.transpose() + &self.s0;
        -0.5 * df * pf * LN_2PI + 0.5 * df * self.ln_det_k0 - 0.5 * pf * s.ln_det
            + 0.5 * self.nu0 * self.ln_det_s0
            - 0.5 * self.nu0 * df * std::f64::consts::LN_2
            - ln_mvgamma(d, self.nu0 / 2.0)
            - 0.5 * (self.nu0 + df + 1.0) * s.ln_det
            - 0.5 * s.trace_inv_times(&q)
    }

    /// ln p(Y | X) of frames with statistics `stats`, (A, Σ) integrated out (0 for no frames;
    /// counts may be fractional): −(nD/2) ln π + (D/2)(ln|K₀| − ln|K_n|) + (ν₀/2) ln|S₀|
    /// − (ν_n/2) ln|S_n| + ln Γ_D(ν_n/2) − ln Γ_D(ν₀/2).
    pub fn ln_marginal(&self, stats: &ArStats, state: usize) -> Result<f64, ModelError> {
        if stats.n <= 1e-9 {
            return Ok(0.0);
        }
        let post = ArPosterior::new(self, stats, state)?;
        let d = self.n_dims();
        let df = d as f64;
        let ln_det_kn = 2.0
            * post
                .precision_chol
                .diagonal()
                .iter()
                .map(|x| x.ln())
                .sum::<f64>();
        let ln_det_sn = post.ln_det_scale;
        Ok(-0.5 * stats.n * df * std::f64::consts::PI.ln()
            + 0.5 * df * (self.ln_det_k0 - ln_det_kn)
            + 0.5 * self.nu0 * self.ln_det_s0
            - 0.5 * post.nu * ln_det_sn
            + ln_mvgamma(d, post.nu / 2.0)
            - ln_mvgamma(d, self.nu0 / 2.0))
    }

    /// D.
    pub fn n_dims(&self) -> usize {
        self.m0.nrows()
    }

    /// p, the regressor's length.
    pub fn n_regressors(&self) -> usize {
        self.m0.ncols()
    }
}

/// The sufficient statistics of an autoregressive state's frames: n, S_xx, S_yx, S_yy.
#[derive(Debug, Clone, PartialEq)]
pub struct ArStats {
    /// Frames (weighted count).
    pub n: f64,
    /// Σ x xᵀ, p × p.
    pub sxx: DMatrix<f64>,
    /// Σ y xᵀ, D × p.
    pub syx: DMatrix<f64>,
    /// Σ y yᵀ, D × D.
    pub syy: DMatrix<f64>,
}

impl ArStats {
    /// Empty statistics for D channels and p regressors.
    pub fn new(n_dims: usize, n_regressors: usize) -> Self {
        Self {
            n: 0.0,
            sxx: DMatrix::zeros(n_regressors, n_regressors),
            syx: DMatrix::zeros(n_dims, n_regressors),
            syy: DMatrix::zeros(n_dims, n_dims),
        }
    }

    /// Adds frame `y` with its regressor `x`.
    pub fn add(&mut self, y: &[f64], x: &[f64]) {
        self.add_weighted(y, x, 1.0);
    }

    /// Adds frame `y` with its regressor `x`, counted `w` times.
    pub fn add_weighted(&mut self, y: &[f64], x: &[f64], w: f64) {
        let (d, p) = self.syx.shape();
        debug_assert!(y.len() == d && x.len() == p);
        self.n += w;
        for j in 0..p {
            let wx = w * x[j];
            for i in 0..p {
                self.sxx[(i, j)] += x[i] * wx;
            }
            for i in 0..d {
                self.syx[(i, j)] += y[i] * wx;
            }
        }
        for j in 0..d {
            let wy = w * y[j];
            for i in 0..d {
                self.syy[(i, j)] += y[i] * wy;
            }
        }
    }
}

impl ArStats {
    /// The statistics of a state of lag order `lags` from the statistics of its frames' inputs
    /// u = [y_{t−r}; …; y_{t−1}; y_t] ((r + 1) D values, see [`super::emission`]): with
    /// x = [y_{t−r}; …; y_{t−1}; 1], S_xx, S_yx and S_yy are blocks of Σ u uᵀ bordered by Σ u
    /// and n. Only the lower triangle of Σ u uᵀ is read.
    pub fn from_inputs(s: &SuffStats, n_dims: usize, lags: usize) -> Self {
        let (d, q) = (n_dims, n_dims * lags);
        debug_assert_eq!(s.sum.len(), q + d);
        let p = q + 1;
        let outer = |i: usize, j: usize| s.outer[(i.max(j), i.min(j))];
        let mut out = Self::new(d, p);
        out.n = s.n;
        for i in 0..q {
            for j in 0..q {
                out.sxx[(i, j)] = outer(i, j);
            }
            out.sxx[(i, q)] = s.sum[i];
            out.sxx[(q, i)] = s.sum[i];
        }
        out.sxx[(q, q)] = s.n;
        for i in 0..d {
            for j in 0..q {
                out.syx[(i, j)] = outer(q + i, j);
            }
            out.syx[(i, q)] = s.sum[q + i];
            for j in 0..d {
                out.syy[(i, j)] = outer(q + i, q + j);
            }
        }
        out
    }

    /// Σ_t (y_t − A x_t)(y_t − A x_t)ᵀ = S_yy − A S_yxᵀ − S_yx Aᵀ + A S_xx Aᵀ.
    pub fn residual_scatter(&self, a: &DMatrix<f64>) -> DMatrix<f64> {
        let cross = a * self.syx.transpose();
        &self.syy - &cross - cross.transpose() + a * &self.sxx * a.transpose()
    }
}

/// An MNIW posterior: M_n, the Cholesky factor of K_n, ν_n and S_n.
#[derive(Debug, Clone)]
pub struct ArPosterior {
    /// M_n, D × p: E(A | Σ, data).
    pub mean: DMatrix<f64>,
    /// K_n, p × p.
    pub precision: DMatrix<f64>,
    /// The lower Cholesky factor of K_n.
    pub precision_chol: DMatrix<f64>,
    /// ν_n.
    pub nu: f64,
    /// S_n, D × D.
    pub scale: DMatrix<f64>,
    /// The lower Cholesky factor of S_n.
    pub scale_chol: DMatrix<f64>,
    /// ln|S_n|.
    pub ln_det_scale: f64,
}

impl ArPosterior {
    /// The posterior of `prior` given `stats` (the module's equations). `state` names the
    /// state in an error (a K_n or S_n that lost positive definiteness to rounding).
    pub fn new(prior: &MniwPrior, stats: &ArStats, state: usize) -> Result<Self, ModelError> {
        let kn = &prior.k0 + &stats.sxx;
        let kn = (&kn + kn.transpose()) * 0.5;
        let kc = Cholesky::<f64, Dyn>::new(kn.clone()).ok_or(ModelError::Cholesky { state })?;
        // M_n = (M₀ K₀ + S_yx) K_n⁻¹: solve K_n M_nᵀ = (M₀ K₀ + S_yx)ᵀ (K_n symmetric).
        let rhs = (&prior.m0 * &prior.k0 + &stats.syx).transpose();
        let mean = kc.solve(&rhs).transpose();
        let sn = &prior.s0 + &stats.syy + &prior.m0 * &prior.k0 * prior.m0.transpose()
            - &mean * &kn * mean.transpose();
        let sn = (&sn + sn.transpose()) * 0.5;
        let (scale_chol, ln_det_scale) = cholesky_and_ln_det(&sn, state)?;
        Ok(Self {
            mean,
            precision: kn,
            precision_chol: kc.l(),
            nu: prior.nu0 + stats.n,
            scale: sn,
            scale_chol,
            ln_det_scale,
        })
    }

    /// E(Σ) = S_n / (ν_n − D − 1) (finite for ν_n > D + 1).
    pub fn mean_cov(&self) -> DMatrix<f64> {
        let d = self.scale.nrows() as f64;
        &self.scale / (self.nu - d - 1.0)
    }

    /// Draws Σ ~ IW(ν_n, S_n).
    pub fn sample_cov<R: Rng + ?Sized>(&self, rng: &mut R) -> DMatrix<f64> {
        sample_inverse_wishart(self.nu, &self.scale_chol, rng)
    }

    /// Draws A | Σ ~ MN(M_n, Σ, K_n⁻¹) given the lower Cholesky factor of Σ:
    /// A = M_n + L_Σ Z L_K⁻¹.
    pub fn sample_a<R: Rng + ?Sized>(&self, cov_chol: &DMatrix<f64>, rng: &mut R) -> DMatrix<f64> {
        let (d, p) = self.mean.shape();
        let z = DMatrix::<f64>::from_fn(d, p, |_, _| {
            Distribution::<f64>::sample(&StandardNormal, rng)
        });
        // W = Z L_K⁻¹, i.e. L_Kᵀ Wᵀ = Zᵀ (upper triangular).
        let wt = self
            .precision_chol
            .transpose()
            .solve_upper_triangular(&z.transpose())
            .expect("a Cholesky factor has a positive diagonal");
        &self.mean + cov_chol * wt.transpose()
    }

    /// Draws (A, Σ) from the posterior: Σ first, then A given it.
    pub fn sample<R: Rng + ?Sized>(
        &self,
        state: usize,
        rng: &mut R,
    ) -> Result<ArState, ModelError> {
        let cov = self.sample_cov(rng);
        let (chol, ln_det) = cholesky_and_ln_det(&cov, state)?;
        let a = self.sample_a(&chol, rng);
        Ok(ArState {
            a,
            cov,
            chol,
            ln_det,
        })
    }
}

/// An autoregressive state (A_k, Σ_k) with the cached Cholesky factor of Σ_k.
#[derive(Debug, Clone)]
pub struct ArState {
    /// A_k, D × p.
    pub a: DMatrix<f64>,
    /// Σ_k.
    pub cov: DMatrix<f64>,
    /// Lower Cholesky factor of Σ_k.
    pub chol: DMatrix<f64>,
    /// ln|Σ_k|.
    pub ln_det: f64,
}

impl ArState {
    /// Builds the state and its cache; `state` names it in the error.
    pub fn new(a: DMatrix<f64>, cov: DMatrix<f64>, state: usize) -> Result<Self, ModelError> {
        let (chol, ln_det) = cholesky_and_ln_det(&cov, state)?;
        Ok(Self {
            a,
            cov,
            chol,
            ln_det,
        })
    }

    /// tr(Σ⁻¹ Q) by triangular solves with the cached factor.
    pub fn trace_inv_times(&self, q: &DMatrix<f64>) -> f64 {
        let w = self
            .chol
            .solve_lower_triangular(&DMatrix::identity(q.nrows(), q.nrows()))
            .expect("a Cholesky factor has a positive diagonal");
        (w.transpose() * &w).component_mul(q).sum()
    }

    /// ln p(frames | A, Σ) of frames with statistics `stats`:
    /// −½ n (D ln 2π + ln|Σ|) − ½ tr(Σ⁻¹ Σ_t (y_t − A x_t)(y_t − A x_t)ᵀ).
    pub fn ln_lik(&self, stats: &ArStats) -> f64 {
        let d = self.cov.nrows() as f64;
        -0.5 * stats.n * (d * LN_2PI + self.ln_det)
            - 0.5 * self.trace_inv_times(&stats.residual_scatter(&self.a))
    }

    /// ln N(y; A x, Σ) by a triangular solve of the residual (tests and single evaluations).
    pub fn ln_pdf(&self, y: &[f64], x: &[f64]) -> f64 {
        let d = y.len();
        let pred = &self.a * DVector::from_column_slice(x);
        let mut r = DVector::from_iterator(d, y.iter().zip(pred.iter()).map(|(a, b)| a - b));
        self.chol.solve_lower_triangular_mut(&mut r);
        -0.5 * (d as f64 * LN_2PI + self.ln_det + r.norm_squared())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::seeded;

    /// A stable two-channel VAR(1) with a bias: y_t = A [y_{t−1}; 1] + e, e ~ N(0, Σ).
    fn var1(n: usize, a: &DMatrix<f64>, cov: &DMatrix<f64>, seed: u64) -> Vec<f64> {
        let mut rng = seeded(seed);
        let l = Cholesky::new(cov.clone()).unwrap().l();
        let d = cov.nrows();
        let mut frames = vec![0.0; d];
        let mut x = vec![0.0; regressor_len(d, 1)];
        for t in 1..n {
            regressor_into(&frames, d, 1, t, &mut x);
            let e = &l * super::super::niw::standard_normal_vector(d, &mut rng);
            let y = a * DVector::from_column_slice(&x) + e;
            frames.extend(y.iter());
        }
        frames
    }

    fn truth() -> (DMatrix<f64>, DMatrix<f64>) {
        let a = DMatrix::from_row_slice(2, 3, &[0.9, -0.2, 0.5, 0.1, 0.7, -1.0]);
        let cov = DMatrix::from_row_slice(2, 2, &[0.04, 0.01, 0.01, 0.09]);
        (a, cov)
    }

    fn weak_prior(d: usize, p: usize) -> MniwPrior {
        MniwPrior::new(
            DMatrix::zeros(d, p),
            DMatrix::identity(p, p) * 1e-3,
            d as f64 + 2.0,
            DMatrix::identity(d, d) * 1e-2,
        )
        .unwrap()
    }

    fn stats_of(frames: &[f64], d: usize, lags: usize) -> ArStats {
        let p = regressor_len(d, lags);
        let mut s = ArStats::new(d, p);
        let mut x = vec![0.0; p];
        for t in lags..frames.len() / d {
            regressor_into(frames, d, lags, t, &mut x);
            s.add(&frames[t * d..(t + 1) * d], &x);
        }
        s
    }

    #[test]
    fn the_regressor_holds_the_previous_frames_oldest_first_and_a_one() {
        let frames: Vec<f64> = (0..12).map(f64::from).collect(); // 6 frames of 2
        let mut x = vec![0.0; regressor_len(2, 2)];
        regressor_into(&frames, 2, 2, 3, &mut x);
        assert_eq!(x, vec![2.0, 3.0, 4.0, 5.0, 1.0]);
    }

    #[test]
    fn the_posterior_of_a_simulated_regime_recovers_its_a_and_sigma() {
        // 20 000 frames of a known VAR(1): the posterior mean of A is within a few standard
        // errors of the truth, and so is E(Σ); regressors shifted by one frame miss by far.
        let (a, cov) = truth();
        let frames = var1(20_000, &a, &cov, 3);
        let post = ArPosterior::new(&weak_prior(2, 3), &stats_of(&frames, 2, 1), 0).unwrap();
        let err = (&post.mean - &a).abs().max();
        assert!(err < 0.03, "A off by {err}: {}", post.mean);
        let cov_err = (post.mean_cov() - &cov).abs().max();
        assert!(cov_err < 0.005, "Σ off by {cov_err}: {}", post.mean_cov());
        // The same data with y_t regressed on y_{t-2} (an alignment off by one frame).
        let p = 3;
        let mut s = ArStats::new(2, p);
        let mut x = vec![0.0; p];
        for t in 2..frames.len() / 2 {
            regressor_into(&frames, 2, 1, t - 1, &mut x);
            s.add(&frames[t * 2..(t + 1) * 2], &x);
        }
        let shifted = ArPosterior::new(&weak_prior(2, 3), &s, 0).unwrap();
        assert!((&shifted.mean - &a).abs().max() > 0.1);
    }

    #[test]
    fn with_a_vanishing_prior_the_mean_is_least_squares_and_the_scale_the_residuals() {
        let (a, cov) = truth();
        let frames = var1(500, &a, &cov, 9);
        let stats = stats_of(&frames, 2, 1);
        let prior = MniwPrior::new(
            DMatrix::zeros(2, 3),
            DMatrix::identity(3, 3) * 1e-12,
            1.5,
            DMatrix::identity(2, 2) * 1e-12,
        )
        .unwrap();
        let post = ArPosterior::new(&prior, &stats, 0).unwrap();
        let ls = &stats.syx * stats.sxx.clone().try_inverse().unwrap();
        assert!((&post.mean - &ls).abs().max() < 1e-8);
        // S_n = Σ (y − A_ls x)(y − A_ls x)ᵀ, summed directly.
        let mut resid = DMatrix::<f64>::zeros(2, 2);
        let mut x = vec![0.0; 3];
        for t in 1..frames.len() / 2 {
            regressor_into(&frames, 2, 1, t, &mut x);
            let r = DVector::from_column_slice(&frames[t * 2..t * 2 + 2])
                - &ls * DVector::from_column_slice(&x);
            resid += &r * r.transpose();
        }
        assert!((&post.scale - &resid).abs().max() < 1e-8 * resid.abs().max());
        assert_eq!(post.nu, 1.5 + 499.0);
    }

    #[test]
    fn draws_have_the_conditional_moments_of_the_closed_form() {
        // E(Σ) = S_n/(ν_n − D − 1); given Σ, E[A] = M_n and Cov(vec A) = K_n⁻¹ ⊗ Σ.
        let (a, cov) = truth();
        let frames = var1(40, &a, &cov, 5);
        let post = ArPosterior::new(&weak_prior(2, 3), &stats_of(&frames, 2, 1), 0).unwrap();
        let mut rng = seeded(11);
        let n = 40_000;
        let mut sum_cov = DMatrix::<f64>::zeros(2, 2);
        for _ in 0..n {
            sum_cov += post.sample_cov(&mut rng);
        }
        let mean_cov = post.mean_cov();
        let rel = ((sum_cov / n as f64) - &mean_cov).abs().max() / mean_cov.abs().max();
        assert!(rel < 0.03, "E(Σ) off by {rel}");
        let l = Cholesky::new(cov.clone()).unwrap().l();
        let mut sum = DVector::<f64>::zeros(6);
        let mut outer = DMatrix::<f64>::zeros(6, 6);
        for _ in 0..n {
            let v = DVector::from_column_slice(post.sample_a(&l, &mut rng).as_slice());
            sum += &v;
            outer += &v * v.transpose();
        }
        let mean = &sum / n as f64;
        let emp = &outer / n as f64 - &mean * mean.transpose();
        let exact = post
            .precision
            .clone()
            .try_inverse()
            .unwrap()
            .kronecker(&cov);
        let m_vec = DVector::from_column_slice(post.mean.as_slice());
        let sd = exact.diagonal().map(f64::sqrt);
        for i in 0..6 {
            assert!(
                (mean[i] - m_vec[i]).abs() < 5.0 * sd[i] / (n as f64).sqrt(),
                "E[A] entry {i}"
            );
        }
        let rel = (&emp - &exact).abs().max() / exact.abs().max();
        assert!(rel < 0.05, "Cov(vec A) off by {rel}\n{emp}\n{exact}");
    }

    #[test]
    fn input_statistics_hold_the_regressor_statistics_as_blocks() {
        let (a, cov) = truth();
        let frames = var1(300, &a, &cov, 4);
        let d = 2;
        for lags in 1..=3 {
            let mut inputs = SuffStats::new(d * (lags + 1));
            for t in lags..frames.len() / d {
                inputs.add(&frames[(t - lags) * d..(t + 1) * d]);
            }
            let got = ArStats::from_inputs(&inputs, d, lags);
            let want = stats_of(&frames, d, lags);
            assert!((got.n - want.n).abs() < 1e-12);
            for (g, w) in [
                (&got.sxx, &want.sxx),
                (&got.syx, &want.syx),
                (&got.syy, &want.syy),
            ] {
                assert!((g - w).abs().max() < 1e-9, "lags {lags}: {g} vs {w}");
            }
        }
    }

    #[test]
    fn the_marginal_likelihood_is_likelihood_times_prior_over_posterior() {
        // Bayes' rule at any (A, Σ): ln p(Y | X) = ln p(Y | X, A, Σ) + ln p(A, Σ) − ln p(A, Σ | Y).
        let (a, cov) = truth();
        let frames = var1(60, &a, &cov, 8);
        let stats = stats_of(&frames, 2, 1);
        let prior = MniwPrior::new(
            DMatrix::from_row_slice(2, 3, &[0.5, 0.0, 0.0, 0.0, 0.5, 0.0]),
            DMatrix::from_diagonal(&DVector::from_vec(vec![2.0, 3.0, 0.5])),
            5.0,
            DMatrix::from_row_slice(2, 2, &[0.2, 0.05, 0.05, 0.3]),
        )
        .unwrap();
        let post = ArPosterior::new(&prior, &stats, 0).unwrap();
        let post_as_prior = MniwPrior::new(
            post.mean.clone(),
            post.precision.clone(),
            post.nu,
            post.scale.clone(),
        )
        .unwrap();
        let marginal = prior.ln_marginal(&stats, 0).unwrap();
        let mut rng = seeded(2);
        for _ in 0..5 {
            let at = post.sample(0, &mut rng).unwrap();
            let bayes = at.ln_lik(&stats) + prior.ln_density(&at) - post_as_prior.ln_density(&at);
            assert!(
                (bayes - marginal).abs() < 1e-8 * marginal.abs(),
                "{bayes} vs {marginal}"
            );
        }
        // ln_lik sums the frames' densities.
        let mut x = vec![0.0; 3];
        let direct: f64 = (1..frames.len() / 2)
            .map(|t| {
                regressor_into(&frames, 2, 1, t, &mut x);
                ArState::new(a.clone(), cov.clone(), 0)
                    .unwrap()
                    .ln_pdf(&frames[t * 2..t * 2 + 2], &x)
            })
            .sum();
        let summed = ArState::new(a.clone(), cov.clone(), 0)
            .unwrap()
            .ln_lik(&stats);
        assert!((direct - summed).abs() < 1e-9 * direct.abs());
    }

    #[test]
    fn the_auto_prior_centres_on_a_random_walk_with_the_innovation_scale() {
        let prior = MniwPrior::auto(&[4.0, 1.0], &[0.1, 0.2], 2, 1.0, 3.0, 0.75).unwrap();
        // Regressor [y_{t−2}; y_{t−1}; 1]: M₀ continues y_{t−1}.
        let m0 = DMatrix::from_row_slice(2, 5, &[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        assert_eq!(prior.m0, m0);
        assert_eq!(
            prior.k0.diagonal().as_slice(),
            &[4.0, 1.0, 4.0, 1.0, 1.0][..]
        );
        assert_eq!(prior.nu0, 5.0);
        let mean_cov = &prior.s0 / (prior.nu0 - 3.0);
        assert!(
            (mean_cov[(0, 0)] - 0.075).abs() < 1e-12 && (mean_cov[(1, 1)] - 0.15).abs() < 1e-12
        );
        assert!(MniwPrior::auto(&[1.0], &[1.0], 0, 1.0, 3.0, 0.75).is_err());
        assert!(MniwPrior::auto(&[0.0], &[0.0], 1, 1.0, 3.0, 0.75).is_err());
    }

    #[test]
    fn the_density_is_the_gaussian_of_the_residual() {
        let (a, cov) = truth();
        let s = ArState::new(a.clone(), cov.clone(), 0).unwrap();
        let (y, x) = ([0.3, -0.2], [0.1, 0.4, 1.0]);
        let r = DVector::from_column_slice(&y) - &a * DVector::from_column_slice(&x);
        let direct = -0.5
            * (2.0 * LN_2PI
                + cov.determinant().ln()
                + (r.transpose() * cov.try_inverse().unwrap() * &r)[(0, 0)]);
        assert!((s.ln_pdf(&y, &x) - direct).abs() < 1e-12);
    }
}
