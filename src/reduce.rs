//! Dimensionality reduction by SVD/PCA (seed study sec. 4.1, eq. 17).
//!
//! Channels are centred (and optionally standardised); the right singular vectors of the centred
//! data matrix X (T x D) are those of its covariance XᵀX/(T − 1), whose singular values are
//! the squared singular values of X over T − 1 (nalgebra's SVD of the D x D covariance, so a
//! fit costs one pass over the frames). We keep the smallest k whose cumulative explained variance reaches
//! `variance_kept` (0.8 in the study), or a fixed `dims`. The fitted [`Projection`] is part of
//! every output and can be saved (`articulate fit`) and loaded by the daemon.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::config::ReduceConfig;

/// Errors of the reduction.
#[derive(Debug, thiserror::Error)]
pub enum ReduceError {
    /// Too few frames to fit.
    #[error("cannot fit the reduction on {n_frames} frames: need at least 2")]
    TooFewFrames {
        /// Frames given.
        n_frames: usize,
    },
    /// `dims` asks for more dimensions than the data has.
    #[error("reduce.dims = {dims} but the data has {n_dims} channels")]
    TooManyDims {
        /// Requested.
        dims: usize,
        /// Available.
        n_dims: usize,
    },
    /// All channels are constant.
    #[error("the data has no variance (every channel is constant)")]
    NoVariance,
    /// A value is NaN or infinite.
    #[error(
        "cannot fit the reduction: frame {frame}, column {column}: value is not finite ({value})"
    )]
    NonFinite {
        /// 1-based frame, counted over every recording of the fit.
        frame: usize,
        /// 1-based column.
        column: usize,
        /// The value.
        value: f64,
    },
    /// A channel's values are so large that its variance (or the frames' squared distances
    /// from the mean) overflow an f64.
    #[error(
        "cannot fit the reduction: column {column}: values as large as {peak:e} make its variance overflow; rescale that channel"
    )]
    Overflow {
        /// 1-based column.
        column: usize,
        /// Its largest magnitude.
        peak: f64,
    },
    /// The SVD did not converge within its iteration bound.
    #[error(
        "the SVD of the {n_dims} x {n_dims} covariance did not converge in {max_iterations} iterations"
    )]
    NoConvergence {
        /// D.
        n_dims: usize,
        /// The bound.
        max_iterations: usize,
    },
    /// A frame of the wrong width was projected.
    #[error("frame has {found} values, the projection expects {expected}")]
    Width {
        /// Channels the projection was fitted on.
        expected: usize,
        /// Channels given.
        found: usize,
    },
    /// A saved projection that cannot project (see [`Projection::check`]).
    #[error("projection unusable: {message}")]
    Unusable {
        /// What is wrong, with the offending value.
        message: String,
    },
}

/// A fitted linear reduction y = W (x - mean) / scale.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Projection {
    /// D, channels in.
    pub dims_in: usize,
    /// k, dimensions out.
    pub dims_out: usize,
    /// Per-channel mean (D).
    pub mean: Vec<f64>,
    /// Per-channel divisor (D): 1, or the standard deviation when standardising.
    pub scale: Vec<f64>,
    /// k x D row-major: the leading right singular vectors.
    pub components: Vec<f64>,
    /// Variance of each kept dimension (eigenvalues of the covariance).
    pub variances: Vec<f64>,
    /// Fraction of the total variance each of the D components explains.
    pub explained_ratio: Vec<f64>,
    /// Cumulative explained variance of the kept dimensions.
    pub explained_total: f64,
}

/// A power of two at least (about) the largest magnitude of each channel of `blocks`
/// (row-major, width `n_dims`; 1 for a channel of zeros), or the first value that is not
/// finite. Dividing by a power of two is exact, so statistics computed on the scaled values
/// and scaled back are those of the raw values bit for bit, yet no sum or square of scaled
/// values can overflow.
fn channel_scales(blocks: &[&[f64]], n_dims: usize) -> Result<Vec<f64>, ReduceError> {
    let mut peak = vec![0.0f64; n_dims];
    let mut frame = 0;
    for b in blocks {
        for row in b.chunks_exact(n_dims) {
            frame += 1;
            for (j, (p, v)) in peak.iter_mut().zip(row).enumerate() {
                if !v.is_finite() {
                    return Err(ReduceError::NonFinite {
                        frame,
                        column: j + 1,
                        value: *v,
                    });
                }
                *p = p.max(v.abs());
            }
        }
    }
    Ok(peak
        .iter()
        .map(|&p| {
            if p > 0.0 {
                // Clamped so the scale itself stays a finite, normal number.
                2f64.powi((p.log2().ceil() as i32).clamp(-1022, 1023))
            } else {
                1.0
            }
        })
        .collect())
}

/// The mean frame of `blocks` (row-major, width `n_dims`, `n_frames` frames in all), in units
/// of each channel's `scales`.
fn frame_mean(blocks: &[&[f64]], n_dims: usize, n_frames: usize, scales: &[f64]) -> Vec<f64> {
    let mut mean = vec![0.0; n_dims];
    for b in blocks {
        for row in b.chunks_exact(n_dims) {
            for ((m, v), s) in mean.iter_mut().zip(row).zip(scales) {
                *m += v / s;
            }
        }
    }
    mean.iter_mut().for_each(|m| *m /= n_frames as f64);
    mean
}

/// The scatter matrix Σ (x − mean)(x − mean)ᵀ of the frames of `blocks` (row-major, width
/// `n_dims`), with x and `mean` in units of `scales`, summed over the lower triangle and
/// mirrored; and each channel's largest |x − mean|, in the same units.
fn centred_scatter(
    blocks: &[&[f64]],
    n_dims: usize,
    mean: &[f64],
    scales: &[f64],
) -> (DMatrix<f64>, Vec<f64>) {
    let mut scatter = DMatrix::<f64>::zeros(n_dims, n_dims);
    let mut centred = vec![0.0; n_dims];
    let mut widest = vec![0.0f64; n_dims];
    for b in blocks {
        for row in b.chunks_exact(n_dims) {
            for ((((c, v), m), s), w) in centred
                .iter_mut()
                .zip(row)
                .zip(mean)
                .zip(scales)
                .zip(&mut widest)
            {
                *c = v / s - m;
                *w = w.max(c.abs());
            }
            for i in 0..n_dims {
                for j in 0..=i {
                    scatter[(i, j)] += centred[i] * centred[j];
                }
            }
        }
    }
    for i in 0..n_dims {
        for j in 0..i {
            scatter[(j, i)] = scatter[(i, j)];
        }
    }
    (scatter, widest)
}

/// The most QR sweeps the SVD may take, so a fit ends with an error rather than spinning:
/// LAPACK's bound for the bidiagonal SVD (`dbdsqr`: 6 D² inner steps, a sweep over the whole
/// matrix counting D of them) is 6 D full sweeps; nalgebra counts a sweep per call whatever
/// the size of the block it works on, hence the margin. Each sweep costs O(D²), so the bound
/// keeps a fit of the widest input (1024 channels) to seconds.
fn max_svd_iterations(n_dims: usize) -> usize {
    6 * n_dims + 1000
}

/// The fewest leading components whose `explained_ratio` adds up to `variance_kept` (all of
/// them if it never does).
fn dims_for_variance(explained_ratio: &[f64], variance_kept: f64) -> usize {
    let mut acc = 0.0;
    let mut k = explained_ratio.len();
    for (i, r) in explained_ratio.iter().enumerate() {
        acc += r;
        // A small tolerance so 0.8 of exactly representable data is reached at the exact k.
        if acc >= variance_kept - 1e-12 {
            k = i + 1;
            break;
        }
    }
    k
}

impl Projection {
    /// Fits on frames given as row-major blocks of width `n_dims` (several recordings share one fit).
    pub fn fit(
        blocks: &[&[f64]],
        n_dims: usize,
        config: &ReduceConfig,
    ) -> Result<Self, ReduceError> {
        let n_frames: usize = blocks.iter().map(|b| b.len() / n_dims).sum();
        if n_frames < 2 {
            return Err(ReduceError::TooFewFrames { n_frames });
        }
        if let Some(dims) = config.dims
            && dims.get() > n_dims
        {
            return Err(ReduceError::TooManyDims {
                dims: dims.get(),
                n_dims,
            });
        }
        // Two passes (mean, then centred scatter) for accuracy far from the origin, each channel
        // in units of a power of two near its largest magnitude so nothing overflows.
        let units = channel_scales(blocks, n_dims)?;
        let mean_in_units = frame_mean(blocks, n_dims, n_frames, &units);
        let (scatter, widest) = centred_scatter(blocks, n_dims, &mean_in_units, &units);
        let mean: Vec<f64> = mean_in_units
            .iter()
            .zip(&units)
            .map(|(m, u)| m * u)
            .collect();
        let mut cov = scatter / (n_frames as f64 - 1.0);
        let mut scale = vec![1.0; n_dims];
        let overflow = |column: usize| ReduceError::Overflow {
            column: column + 1,
            peak: blocks
                .iter()
                .flat_map(|b| b.iter().skip(column).step_by(n_dims))
                .fold(0.0f64, |a, v| a.max(v.abs())),
        };
        // A frame is projected as w · (x − mean) / scale in raw units: |x − mean| must stay
        // below half the largest f64, so neither it nor its product with a component (|w| <= 1,
        // up to rounding) overflows.
        if let Some(i) = (0..n_dims).find(|&i| widest[i] * units[i] > f64::MAX / 2.0) {
            return Err(overflow(i));
        }
        if config.standardize {
            // The correlation matrix: unit-free, so computed in the channels' units.
            let sd: Vec<f64> = (0..n_dims).map(|i| cov[(i, i)].sqrt()).collect();
            for (i, s) in scale.iter_mut().enumerate() {
                if sd[i] > 0.0 {
                    *s = sd[i] * units[i];
                    if !s.is_finite() {
                        return Err(overflow(i));
                    }
                }
            }
            for i in 0..n_dims {
                for j in 0..n_dims {
                    // A constant channel's row is zero: divided by 1, as left.
                    let s = |k: usize| if sd[k] > 0.0 { sd[k] } else { 1.0 };
                    cov[(i, j)] /= s(i) * s(j);
                }
            }
        } else {
            // The raw covariance; every frame's squared distance from the mean (what the model
            // squares and sums downstream) must be finite, so the scatter's trace must be.
            let mut trace = 0.0;
            for i in 0..n_dims {
                for j in 0..n_dims {
                    cov[(i, j)] *= units[i] * units[j];
                }
                trace += cov[(i, i)] * (n_frames as f64 - 1.0);
                if !trace.is_finite() {
                    return Err(overflow(i));
                }
            }
        }
        // The SVD of the (symmetric, positive semi-definite) covariance: its singular values are
        // the variances along the principal axes (the squared singular values of X / (T − 1))
        // and its right singular vectors the principal axes (those of X). nalgebra's `svd` is
        // `try_svd` with this epsilon and no iteration bound.
        let max_iterations = max_svd_iterations(n_dims);
        let svd = cov
            .try_svd(false, true, f64::EPSILON, max_iterations)
            .ok_or(ReduceError::NoConvergence {
                n_dims,
                max_iterations,
            })?;
        let v_t = svd.v_t.expect("requested V^T");
        let mut order: Vec<usize> = (0..n_dims).collect();
        order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
        let lambdas: Vec<f64> = order
            .iter()
            .map(|&i| svd.singular_values[i].max(0.0))
            .collect();
        let total: f64 = lambdas.iter().sum();
        if total <= 0.0 || !total.is_finite() {
            return Err(ReduceError::NoVariance);
        }
        let explained_ratio: Vec<f64> = lambdas.iter().map(|l| l / total).collect();
        let dims_out = if let Some(dims) = config.dims {
            dims.get()
        } else {
            dims_for_variance(&explained_ratio, config.variance_kept)
        };
        let mut components = Vec::with_capacity(dims_out * n_dims);
        for &i in &order[..dims_out] {
            let v = v_t.row(i).transpose();
            // Sign convention: the largest-magnitude entry is positive, so fits are reproducible.
            let pivot = v
                .iter()
                .copied()
                .fold(0.0f64, |a, x| if x.abs() > a.abs() { x } else { a });
            let sign = if pivot < 0.0 { -1.0 } else { 1.0 };
            components.extend(v.iter().map(|x| x * sign));
        }
        Ok(Self {
            dims_in: n_dims,
            dims_out,
            mean,
            scale,
            components,
            variances: lambdas[..dims_out].to_vec(),
            explained_total: explained_ratio[..dims_out].iter().sum(),
            explained_ratio,
        })
    }

    /// Checks a projection read from a file (`articulate fit`, a model file, a checkpoint) before
    /// it is used: 1 <= k <= D, every vector of the length D and k say, every number finite,
    /// every scale > 0 and every component a unit vector (the fit's singular vectors are, to
    /// rounding). A projection failing this would index out of bounds or turn every frame into
    /// NaN or infinity.
    pub fn check(&self) -> Result<(), ReduceError> {
        let bad = |message: String| Err(ReduceError::Unusable { message });
        let (d, k) = (self.dims_in, self.dims_out);
        if d == 0 || k == 0 || k > d {
            return bad(format!(
                "dims_out = {k} for dims_in = {d} (need 1 <= dims_out <= dims_in)"
            ));
        }
        let lengths = [
            ("mean", self.mean.len(), d),
            ("scale", self.scale.len(), d),
            ("components", self.components.len(), k * d),
            ("variances", self.variances.len(), k),
            ("explained_ratio", self.explained_ratio.len(), d),
        ];
        for (what, found, expected) in lengths {
            if found != expected {
                return bad(format!(
                    "{what} has {found} values, dims_in = {d} and dims_out = {k} need {expected}"
                ));
            }
        }
        let vectors: [(&str, &[f64]); 5] = [
            ("mean", &self.mean),
            ("scale", &self.scale),
            ("components", &self.components),
            ("variances", &self.variances),
            ("explained_ratio", &self.explained_ratio),
        ];
        for (what, v) in vectors {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return bad(format!("{what}[{i}] = {} is not finite", v[i]));
            }
        }
        if let Some(i) = self.scale.iter().position(|&s| s <= 0.0) {
            return bad(format!("scale[{i}] = {} (must be > 0)", self.scale[i]));
        }
        for (i, row) in self.components.chunks_exact(d).enumerate() {
            let norm = row.iter().map(|x| x * x).sum::<f64>().sqrt();
            if (norm - 1.0).abs() > 1e-6 {
                return bad(format!("component {i} has norm {norm}, not 1"));
            }
        }
        Ok(())
    }

    /// Projects one frame into `out` (length k). No allocation.
    pub fn project_into(&self, frame: &[f64], out: &mut [f64]) -> Result<(), ReduceError> {
        if frame.len() != self.dims_in {
            return Err(ReduceError::Width {
                expected: self.dims_in,
                found: frame.len(),
            });
        }
        debug_assert_eq!(out.len(), self.dims_out);
        for (k, o) in out.iter_mut().enumerate() {
            let w = &self.components[k * self.dims_in..(k + 1) * self.dims_in];
            let mut acc = 0.0;
            for d in 0..self.dims_in {
                acc += w[d] * (frame[d] - self.mean[d]) / self.scale[d];
            }
            *o = acc;
        }
        Ok(())
    }

    /// Projects a row-major block of frames, returning T x k row-major.
    pub fn project(&self, block: &[f64]) -> Result<Vec<f64>, ReduceError> {
        let n = block.len() / self.dims_in;
        let mut out = vec![0.0; n * self.dims_out];
        for (row, o) in block
            .chunks_exact(self.dims_in)
            .zip(out.chunks_exact_mut(self.dims_out))
        {
            self.project_into(row, o)?;
        }
        Ok(out)
    }
}

/// Per-column variance of the frame-to-frame differences y_t − y_{t−1} within each of the
/// sequences (T_i x D row-major), pooled (the autoregressive prior's innovation scale).
pub fn difference_variance(seqs: &[&[f64]], n_dims: usize) -> Vec<f64> {
    let mut diffs = Vec::new();
    for s in seqs {
        for (a, b) in s.chunks_exact(n_dims).zip(s.chunks_exact(n_dims).skip(1)) {
            diffs.extend(a.iter().zip(b).map(|(x, y)| y - x));
        }
    }
    column_variance(&diffs, n_dims)
}

/// Per-column variance of a T x D row-major block (the auto priors' scale).
pub fn column_variance(data: &[f64], n_dims: usize) -> Vec<f64> {
    let n = (data.len() / n_dims).max(1) as f64;
    let mut mean = vec![0.0; n_dims];
    for row in data.chunks_exact(n_dims) {
        for (m, x) in mean.iter_mut().zip(row) {
            *m += x / n;
        }
    }
    let mut var = vec![0.0; n_dims];
    for row in data.chunks_exact(n_dims) {
        for ((v, x), m) in var.iter_mut().zip(row).zip(&mean) {
            *v += (x - m) * (x - m) / n;
        }
    }
    var
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::seeded;
    use rand_distr::{Distribution, StandardNormal};

    #[test]
    fn recovers_a_planted_subspace_and_its_variance_share() {
        // 3 latent dims with sds 10, 5, 1 mixed into 8 channels plus tiny noise, far from the origin.
        let mut rng = seeded(1);
        let (t, d) = (4000, 8);
        let mix: Vec<f64> = (0..3 * d)
            .map(|_| StandardNormal.sample(&mut rng))
            .collect();
        let mut data = Vec::with_capacity(t * d);
        for _ in 0..t {
            let z: [f64; 3] = [
                10.0 * Distribution::<f64>::sample(&StandardNormal, &mut rng),
                5.0 * Distribution::<f64>::sample(&StandardNormal, &mut rng),
                Distribution::<f64>::sample(&StandardNormal, &mut rng),
            ];
            for c in 0..d {
                let noise: f64 = StandardNormal.sample(&mut rng);
                data.push(1e4 + (0..3).map(|k| z[k] * mix[k * d + c]).sum::<f64>() + 1e-3 * noise);
            }
        }
        // On the raw scale (standardising would change the variance shares).
        let raw = ReduceConfig {
            standardize: false,
            ..ReduceConfig::default()
        };
        let p = Projection::fit(&[&data], d, &raw).unwrap();
        assert_eq!(
            p.dims_out, 1,
            "the first component alone explains ~80%: {:?}",
            p.explained_ratio
        );
        let p = Projection::fit(
            &[&data],
            d,
            &ReduceConfig {
                variance_kept: 0.999_99,
                ..raw.clone()
            },
        )
        .unwrap();
        assert_eq!(p.dims_out, 3);
        let sum: f64 = p.explained_ratio.iter().sum();
        assert!((sum - 1.0).abs() < 1e-12);
        // Projected data has the reported variances and is uncorrelated.
        let y = p.project(&data).unwrap();
        for k in 0..3 {
            let m: f64 = y.iter().skip(k).step_by(3).sum::<f64>() / t as f64;
            let v: f64 = y
                .iter()
                .skip(k)
                .step_by(3)
                .map(|x| (x - m).powi(2))
                .sum::<f64>()
                / (t as f64 - 1.0);
            assert!(m.abs() < 1e-6, "mean {m}");
            assert!(
                (v / p.variances[k] - 1.0).abs() < 1e-9,
                "var {v} vs {}",
                p.variances[k]
            );
        }
        let c01: f64 = (0..t).map(|i| y[i * 3] * y[i * 3 + 1]).sum::<f64>() / t as f64;
        assert!(c01.abs() < 1e-6 * p.variances[0]);
    }

    /// 200 frames of 3 channels near 0.5, with `value` at frame 6 of `column` (0-based).
    fn with_outlier(column: usize, value: f64) -> Vec<f64> {
        let mut rng = seeded(3);
        let mut data: Vec<f64> = (0..600)
            .map(|_| 0.5 + 0.1 * Distribution::<f64>::sample(&StandardNormal, &mut rng))
            .collect();
        data[5 * 3 + column] = value;
        data
    }

    #[test]
    fn extreme_magnitudes_are_scaled_before_squaring_or_name_their_column() {
        let raw = ReduceConfig {
            standardize: false,
            ..ReduceConfig::default()
        };
        for value in [1e155, -1e200, 1e300, 8e307] {
            let data = with_outlier(1, value);
            // Standardised, the statistics are taken in units of a power of two near each
            // channel's largest value: a finite fit whose projections are finite.
            let p = Projection::fit(&[&data], 3, &ReduceConfig::default()).unwrap();
            assert!(p.scale.iter().chain(&p.components).all(|v| v.is_finite()));
            assert!(p.project(&data).unwrap().iter().all(|v| v.is_finite()));
            // On the raw scale the squared deviations overflow: an error naming the column.
            let e = Projection::fit(&[&data], 3, &raw).unwrap_err();
            assert!(
                matches!(e, ReduceError::Overflow { column: 2, peak } if peak == value.abs()),
                "{e}"
            );
        }
        let e = Projection::fit(&[&with_outlier(1, 1e155)], 3, &raw).unwrap_err();
        assert_eq!(
            e.to_string(),
            "cannot fit the reduction: column 2: values as large as 1e155 make its variance overflow; rescale that channel"
        );
        // Beyond half the largest f64 from the mean, a projection could overflow.
        let e = Projection::fit(&[&with_outlier(1, f64::MAX)], 3, &ReduceConfig::default());
        assert!(
            matches!(e, Err(ReduceError::Overflow { column: 2, .. })),
            "{e:?}"
        );
        // Values of both signs near f64::MAX: even the standard deviation overflows.
        let mut data = with_outlier(0, 0.0);
        for (t, row) in data.chunks_exact_mut(3).enumerate() {
            row[2] = if t % 2 == 0 { f64::MAX } else { -f64::MAX };
        }
        let e = Projection::fit(&[&data], 3, &ReduceConfig::default()).unwrap_err();
        assert!(matches!(e, ReduceError::Overflow { column: 3, .. }), "{e}");
        // Found by the fuzz harness: a finite standard deviation, but a frame's distance from
        // the mean (what a projection subtracts) overflows.
        let m = f64::MAX;
        let data = [m, -101.125, m, -101.125, m, -101.125, -m, 2.2e-308];
        let e = Projection::fit(&[&data], 2, &ReduceConfig::default()).unwrap_err();
        assert!(matches!(e, ReduceError::Overflow { column: 1, .. }), "{e}");
        // And one whose distance is finite, but not its product with a component (1 + 1 ulp).
        let data = [
            1.8e19, m, 2.7e279, 27.875, -m, 0.0, 9.671e186, 8.07e85, -5.59e298,
        ];
        let e = Projection::fit(&[&data], 3, &ReduceConfig::default()).unwrap_err();
        assert!(matches!(e, ReduceError::Overflow { column: 2, .. }), "{e}");
        let e = Projection::fit(&[&with_outlier(2, f64::NAN)], 3, &raw).unwrap_err();
        assert_eq!(
            e.to_string(),
            "cannot fit the reduction: frame 6, column 3: value is not finite (NaN)"
        );
    }

    #[test]
    fn scaling_by_powers_of_two_leaves_ordinary_fits_bit_for_bit() {
        // The statistics of data scaled by 2^k are those of the data times 2^k exactly, so a
        // fit of ordinary data is the fit without any scaling: the standardised fit of data
        // and of data * 2^40 agree bit for bit in everything unit-free.
        let data = with_outlier(0, 3.0);
        let scaled: Vec<f64> = data.iter().map(|v| v * 2f64.powi(40)).collect();
        let a = Projection::fit(&[&data], 3, &ReduceConfig::default()).unwrap();
        let b = Projection::fit(&[&scaled], 3, &ReduceConfig::default()).unwrap();
        assert_eq!(a.components, b.components);
        assert_eq!(a.explained_ratio, b.explained_ratio);
        let mean: Vec<f64> = a.mean.iter().map(|m| m * 2f64.powi(40)).collect();
        assert_eq!(mean, b.mean);
    }

    #[test]
    fn fixed_dims_and_errors() {
        let data = [1.0, 2.0, 3.0, 2.0, 4.0, 7.0, 3.0, 6.0, 1.0];
        let p = Projection::fit(
            &[&data],
            3,
            &ReduceConfig {
                dims: std::num::NonZeroUsize::new(2),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(p.dims_out, 2);
        assert!(matches!(
            Projection::fit(
                &[&data],
                3,
                &ReduceConfig {
                    dims: std::num::NonZeroUsize::new(4),
                    ..Default::default()
                }
            ),
            Err(ReduceError::TooManyDims { dims: 4, n_dims: 3 })
        ));
        assert!(matches!(
            Projection::fit(&[&[1.0, 2.0]], 2, &ReduceConfig::default()),
            Err(ReduceError::TooFewFrames { .. })
        ));
        assert!(matches!(
            Projection::fit(&[&[1.0, 1.0, 1.0, 1.0]], 2, &ReduceConfig::default()),
            Err(ReduceError::NoVariance)
        ));
        let mut out = [0.0; 2];
        assert!(matches!(
            p.project_into(&[1.0], &mut out),
            Err(ReduceError::Width {
                expected: 3,
                found: 1
            })
        ));
    }

    #[test]
    fn a_projection_that_cannot_project_is_rejected_naming_the_value() {
        let data: Vec<f64> = (0..600)
            .map(|i| ((i * 7919) % 1000) as f64 / 100.0 + (i % 3) as f64)
            .collect();
        let p = Projection::fit(&[&data], 3, &ReduceConfig::default()).unwrap();
        p.check().unwrap();
        let broken = |f: &dyn Fn(&mut Projection)| {
            let mut q = p.clone();
            f(&mut q);
            q.check().unwrap_err().to_string()
        };
        // The mean of another width: projecting indexed past its end before.
        let msg = broken(&|q| q.mean.push(0.0));
        assert!(msg.contains("mean has 4 values"), "{msg}");
        let msg = broken(&|q| {
            q.components.pop();
        });
        assert!(msg.contains("components has"), "{msg}");
        let msg = broken(&|q| q.dims_out = q.dims_in + 1);
        assert!(msg.contains("dims_out"), "{msg}");
        let msg = broken(&|q| q.scale[1] = 0.0);
        assert_eq!(msg, "projection unusable: scale[1] = 0 (must be > 0)");
        let msg = broken(&|q| q.mean[0] = f64::NAN);
        assert!(msg.contains("mean[0] = NaN is not finite"), "{msg}");
        let msg = broken(&|q| q.components[0] *= 2.0);
        assert!(msg.contains("component 0 has norm"), "{msg}");
    }
}
