//! Backward messages and forward sampling of the state sequence (Fox et al. 2011, blocked
//! Gibbs step 1-2; seed study sec. 2.4 with the message sum corrected to run over j with
//! m_{t+1,t}(j)).
//!
//! Scaled form: with e_t(k) = N(y_t; θ_k) and π_k the transition rows, the messages are
//! m_{T,T−1} = 1, m_{t,t−1}(k) = Σ_j π_k(j) e_t(j) m_{t+1,t}(j). We store, for every frame,
//! the normalised b_t(k) ∝ e_t(k) m_{t+1,t}(k) (emission times future), keeping the log of
//! every normaliser, so nothing underflows: emissions are exponentiated after subtracting the
//! row maximum, each message is divided by its maximum, and a row whose product underflows is
//! recomputed in log space. Forward sampling then draws z_1 ∝ π₀(k) b_1(k) and
//! z_t ∝ π_{z_{t−1}}(k) b_t(k). ln p(y_{1:T} | π, θ) falls out of the normalisers.

use rand::Rng;
use rand::RngExt;

use super::emission::{EmissionTable, LANES, Simd, fast_exp, fast_exp_impl, ln_lik_row_kernel};

/// Buffers for one sweep, sized once and reused (nothing is allocated per frame).
#[derive(Debug, Clone, Default)]
pub struct MessageWorkspace {
    /// b_t rows, T × n_pad.
    b: Vec<f64>,
    /// One row of emission log-likelihoods.
    ll: Vec<f64>,
    /// The message m_{t+1,t}.
    m: Vec<f64>,
}

impl MessageWorkspace {
    /// Grows the buffers for T frames and `n_pad` states (a no-op when they are large enough).
    pub fn reserve(&mut self, n_frames: usize, n_pad: usize) {
        if self.b.len() < n_frames * n_pad {
            self.b.resize(n_frames * n_pad, 0.0);
        }
        if self.ll.len() < n_pad {
            self.ll.resize(n_pad, 0.0);
            self.m.resize(n_pad, 0.0);
        }
    }

    /// The normalised b_t row (tests).
    pub fn row(&self, t: usize, n_pad: usize) -> &[f64] {
        &self.b[t * n_pad..(t + 1) * n_pad]
    }
}

/// Runs the backward pass over one sequence (`data` T × D row-major). `pi_t` is the transposed
/// transition matrix, n_pad × n_pad with zero padding: `pi_t[j * n_pad + k] = π_k(j)`.
/// Returns ln C_1, the log scale of b_1 (see [`sample_forward`]).
pub fn backward(
    table: &EmissionTable,
    pi_t: &[f64],
    data: &[f64],
    n_dims: usize,
    ws: &mut MessageWorkspace,
) -> f64 {
    let n_frames = data.len() / n_dims;
    ws.reserve(n_frames, table.n_pad());
    match table.simd() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: Avx512 is only selected when the CPU reports avx512f and fma.
        Simd::Avx512 => unsafe { backward_avx512(table, pi_t, data, n_dims, ws) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: Avx2Fma is only selected when the CPU reports avx2 and fma.
        Simd::Avx2Fma => unsafe { backward_avx2(table, pi_t, data, n_dims, ws) },
        _ => backward_kernel::<false>(table, pi_t, data, n_dims, ws),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn backward_avx2(
    table: &EmissionTable,
    pi_t: &[f64],
    data: &[f64],
    n_dims: usize,
    ws: &mut MessageWorkspace,
) -> f64 {
    backward_kernel::<true>(table, pi_t, data, n_dims, ws)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
unsafe fn backward_avx512(
    table: &EmissionTable,
    pi_t: &[f64],
    data: &[f64],
    n_dims: usize,
    ws: &mut MessageWorkspace,
) -> f64 {
    backward_kernel::<true>(table, pi_t, data, n_dims, ws)
}

/// The largest entry, lane-wise so it vectorises (`xs.len()` a multiple of [`LANES`]).
#[inline(always)]
fn lane_max(xs: &[f64]) -> f64 {
    let mut acc = [f64::NEG_INFINITY; LANES];
    for c in xs.chunks_exact(LANES) {
        for l in 0..LANES {
            acc[l] = if c[l] > acc[l] { c[l] } else { acc[l] };
        }
    }
    acc.iter()
        .copied()
        .fold(f64::NEG_INFINITY, |a, x| if x > a { x } else { a })
}

/// One sequence's backward pass, every per-frame step fused and inlined. Rows b_t are kept
/// with their maximum near 1 (not normalised to sum 1: every use is scale-free per frame);
/// the log of every dropped scale factor goes into the returned ln C_1, with the logs of the
/// message maxima multiplied up and taken only when the product leaves [1e-150, 1].
#[inline(always)]
fn backward_kernel<const FMA: bool>(
    table: &EmissionTable,
    pi_t: &[f64],
    data: &[f64],
    n_dims: usize,
    ws: &mut MessageWorkspace,
) -> f64 {
    let n_frames = data.len() / n_dims;
    let n_states = table.n_states();
    let (d, n_pad, w, bb, c) = table.raw();
    debug_assert_eq!(d, n_dims);
    let MessageWorkspace { b, ll, m } = ws;
    let m = &mut m[..n_pad];
    let ll = &mut ll[..n_pad];
    m[..n_states].fill(1.0);
    m[n_states..].fill(0.0);
    let mut ln_scale = 0.0;
    let mut prod = 1.0f64;
    for t in (0..n_frames).rev() {
        let y = &data[t * n_dims..(t + 1) * n_dims];
        ln_lik_row_kernel::<FMA>(d, n_pad, w, bb, c, y, ll);
        let ln_max = lane_max(ll);
        let row = &mut b[t * n_pad..(t + 1) * n_pad];
        for ((r, &l), &mk) in row.iter_mut().zip(ll.iter()).zip(m.iter()) {
            *r = fast_exp_impl::<FMA>(l - ln_max) * mk;
        }
        let row_max = lane_max(row);
        ln_scale += ln_max;
        if row_max <= 1e-290 || row_max.is_nan() {
            ln_scale += log_space_row(&ll[..n_states], ln_max, &m[..n_states], row);
        }
        if t > 0 {
            let m_max = message_step_kernel::<FMA>(pi_t, row, m, n_states, n_pad);
            prod *= m_max;
            if prod <= 1e-150 || prod.is_nan() {
                ln_scale += prod.ln();
                prod = 1.0;
            }
        }
    }
    ln_scale + prod.ln()
}

/// The row b(k) = e(k) m(k) recomputed in log space when the direct product underflows:
/// leaves the row with maximum 1 and returns the log of the factor it was divided by
/// (relative to exp(ln_max)).
#[cold]
#[inline(never)]
fn log_space_row(ll: &[f64], ln_max: f64, m: &[f64], row: &mut [f64]) -> f64 {
    let n_states = ll.len();
    let mut best = f64::NEG_INFINITY;
    for (k, (&l, &mk)) in ll.iter().zip(m).enumerate() {
        let v = if mk > 0.0 {
            l - ln_max + mk.ln()
        } else {
            f64::NEG_INFINITY
        };
        row[k] = v;
        best = best.max(v);
    }
    for r in row[..n_states].iter_mut() {
        *r = fast_exp(*r - best);
    }
    best
}

/// m(k) = Σ_j π_k(j) b(j), then divided by its maximum; returns the maximum.
#[inline(always)]
fn message_step_kernel<const FMA: bool>(
    pi_t: &[f64],
    b: &[f64],
    m: &mut [f64],
    n_states: usize,
    n_pad: usize,
) -> f64 {
    const W: usize = super::emission::LANES;
    // Bounds are checked once here; the loops below index within them.
    assert!(
        pi_t.len() >= n_states * n_pad
            && b.len() >= n_states
            && m.len() >= n_pad
            && n_pad.is_multiple_of(W)
    );
    let (pp, bp) = (pi_t.as_ptr(), b.as_ptr());
    // Register tiles of up to four blocks of W states, each with two accumulators (even and odd
    // j), so eight independent FMA chains hide the FMA latency.
    const G: usize = 2;
    let mut kb = 0;
    while kb < n_pad {
        let g = ((n_pad - kb) / W).min(G);
        let mut even = [[0.0f64; W]; G];
        let mut odd = [[0.0f64; W]; G];
        let mut j = 0;
        while j + 1 < n_states {
            // SAFETY: j + 1 < n_states and kb + g·W <= n_pad, within the asserted lengths.
            let (b0, b1, r0, r1) = unsafe {
                (
                    *bp.add(j),
                    *bp.add(j + 1),
                    pp.add(j * n_pad + kb),
                    pp.add((j + 1) * n_pad + kb),
                )
            };
            for blk in 0..g {
                // SAFETY: blk < g, so the lanes lie within rows j and j + 1.
                let (p0, p1) = unsafe {
                    (
                        std::ptr::read_unaligned(r0.add(blk * W) as *const [f64; W]),
                        std::ptr::read_unaligned(r1.add(blk * W) as *const [f64; W]),
                    )
                };
                for l in 0..W {
                    even[blk][l] = if FMA {
                        p0[l].mul_add(b0, even[blk][l])
                    } else {
                        p0[l] * b0 + even[blk][l]
                    };
                    odd[blk][l] = if FMA {
                        p1[l].mul_add(b1, odd[blk][l])
                    } else {
                        p1[l] * b1 + odd[blk][l]
                    };
                }
            }
            j += 2;
        }
        if j < n_states {
            // SAFETY: as above.
            let (b0, r0) = unsafe { (*bp.add(j), pp.add(j * n_pad + kb)) };
            for blk in 0..g {
                // SAFETY: as above.
                let p0 = unsafe { std::ptr::read_unaligned(r0.add(blk * W) as *const [f64; W]) };
                for l in 0..W {
                    even[blk][l] = if FMA {
                        p0[l].mul_add(b0, even[blk][l])
                    } else {
                        p0[l] * b0 + even[blk][l]
                    };
                }
            }
        }
        for blk in 0..g {
            for l in 0..W {
                m[kb + blk * W + l] = even[blk][l] + odd[blk][l];
            }
        }
        kb += g * W;
    }
    let m_max = lane_max(&m[..n_pad]);
    if m_max > 0.0 {
        let inv = 1.0 / m_max;
        m[..n_pad].iter_mut().for_each(|x| *x *= inv);
        m_max
    } else {
        // No state can reach the future: impossible for a valid π and b; keep the sampler alive.
        m[..n_states].fill(1.0);
        f64::MIN_POSITIVE
    }
}

/// Draws z_{1:T} after [`backward`] and returns ln p(y_{1:T} | π, π₀, θ).
/// `pi` is row-major n_pad × n_pad (π_j(k) at `j * n_pad + k`), `pi0` the initial distribution.
pub fn sample_forward<R: Rng + ?Sized>(
    pi: &[f64],
    pi0: &[f64],
    ln_scale: f64,
    n_states: usize,
    n_pad: usize,
    ws: &MessageWorkspace,
    z: &mut [u32],
    rng: &mut R,
) -> f64 {
    let n_frames = z.len();
    let mut ln_lik = ln_scale;
    let mut prev = usize::MAX;
    for (t, zt) in z.iter_mut().enumerate() {
        let row = &ws.b[t * n_pad..t * n_pad + n_states];
        let weights = if t == 0 {
            &pi0[..n_states]
        } else {
            &pi[prev * n_pad..prev * n_pad + n_states]
        };
        let mut total = 0.0;
        for (w, r) in weights.iter().zip(row) {
            total += w * r;
        }
        if t == 0 {
            ln_lik += total.ln();
        }
        let u = rng.random::<f64>() * total;
        let mut acc = 0.0;
        let mut pick = n_states - 1;
        for k in 0..n_states {
            acc += weights[k] * row[k];
            if u < acc {
                pick = k;
                break;
            }
        }
        // Floating-point slack can leave u ≥ acc: take the last state with mass.
        if u >= acc {
            pick = (0..n_states)
                .rev()
                .find(|&k| weights[k] * row[k] > 0.0)
                .unwrap_or(pick);
        }
        *zt = pick as u32;
        prev = pick;
    }
    debug_assert_eq!(n_frames, z.len());
    ln_lik
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::emission::padded;
    use crate::model::niw::Gaussian;
    use crate::rng::seeded;
    use nalgebra::{DMatrix, DVector};

    /// A tiny HMM: exact posterior over every z by enumeration vs forward-sampled frequencies.
    fn tiny() -> (Vec<Gaussian>, Vec<f64>, Vec<f64>, Vec<f64>) {
        let states = vec![
            Gaussian::new(
                DVector::from_vec(vec![0.0]),
                DMatrix::from_element(1, 1, 1.0),
                0,
            )
            .unwrap(),
            Gaussian::new(
                DVector::from_vec(vec![1.5]),
                DMatrix::from_element(1, 1, 0.5),
                1,
            )
            .unwrap(),
            Gaussian::new(
                DVector::from_vec(vec![-1.0]),
                DMatrix::from_element(1, 1, 2.0),
                2,
            )
            .unwrap(),
        ];
        let pi = vec![0.7, 0.2, 0.1, 0.15, 0.8, 0.05, 0.3, 0.3, 0.4];
        let pi0 = vec![0.5, 0.3, 0.2];
        let data = vec![0.1, 1.2, 1.9, -0.4, -1.5, 0.8];
        (states, pi, pi0, data)
    }

    fn pad(pi: &[f64], l: usize) -> (Vec<f64>, Vec<f64>) {
        let p = padded(l);
        let mut a = vec![0.0; p * p];
        let mut at = vec![0.0; p * p];
        for j in 0..l {
            for k in 0..l {
                a[j * p + k] = pi[j * l + k];
                at[k * p + j] = pi[j * l + k];
            }
        }
        (a, at)
    }

    #[test]
    fn forward_samples_match_exact_enumeration_and_the_likelihood() {
        let (states, pi, pi0, data) = tiny();
        let (l, t) = (3usize, data.len());
        // Exact joint over all 3^6 paths.
        let mut probs = vec![0.0; l.pow(t as u32)];
        for (idx, p) in probs.iter_mut().enumerate() {
            let mut z = vec![0usize; t];
            let mut r = idx;
            for zt in z.iter_mut() {
                *zt = r % l;
                r /= l;
            }
            let mut lp = pi0[z[0]].ln() + states[z[0]].ln_pdf(&[data[0]]);
            for s in 1..t {
                lp += pi[z[s - 1] * l + z[s]].ln() + states[z[s]].ln_pdf(&[data[s]]);
            }
            *p = lp.exp();
        }
        let evidence: f64 = probs.iter().sum();
        for simd in Simd::all_available() {
            let mut table = EmissionTable::new(1, l).with_simd(simd);
            for (k, g) in states.iter().enumerate() {
                table.set_state(k, g);
            }
            let (a, at) = pad(&pi, l);
            let mut p0 = pi0.clone();
            p0.resize(padded(l), 0.0);
            let mut ws = MessageWorkspace::default();
            let mut rng = seeded(1);
            let n = 200_000;
            let mut counts = vec![0u32; probs.len()];
            let mut marg = vec![[0u32; 3]; t];
            let mut z = vec![0u32; t];
            let ln_scale = backward(&table, &at, &data, 1, &mut ws);
            let mut ln_lik = 0.0;
            for _ in 0..n {
                ln_lik = sample_forward(&a, &p0, ln_scale, l, padded(l), &ws, &mut z, &mut rng);
                let idx = z.iter().rev().fold(0usize, |acc, &s| acc * l + s as usize);
                counts[idx] += 1;
                for (s, &zs) in z.iter().enumerate() {
                    marg[s][zs as usize] += 1;
                }
            }
            assert!(
                (ln_lik - evidence.ln()).abs() < 1e-10,
                "{simd:?}: ln p(y) {ln_lik} vs {}",
                evidence.ln()
            );
            // Every path frequency within 5 binomial standard deviations (+ a floor).
            for (idx, &c) in counts.iter().enumerate() {
                let p = probs[idx] / evidence;
                let sd = (n as f64 * p * (1.0 - p)).sqrt();
                assert!(
                    (c as f64 - n as f64 * p).abs() < 5.0 * sd + 3.0,
                    "{simd:?}: path {idx}: {c} vs {}",
                    n as f64 * p
                );
            }
            // Marginals to 0.006 absolute.
            for s in 0..t {
                for k in 0..l {
                    let exact: f64 = probs
                        .iter()
                        .enumerate()
                        .filter(|(idx, _)| (idx / l.pow(s as u32)) % l == k)
                        .map(|(_, p)| p)
                        .sum::<f64>()
                        / evidence;
                    let got = marg[s][k] as f64 / n as f64;
                    assert!(
                        (got - exact).abs() < 0.006,
                        "{simd:?}: p(z_{s}={k}) {got} vs {exact}"
                    );
                }
            }
        }
    }

    #[test]
    fn messages_do_not_underflow_on_far_apart_states() {
        // Emissions ~exp(-1e5) apart and a near-zero transition: scaled messages stay finite.
        let states = [
            Gaussian::new(
                DVector::from_vec(vec![0.0]),
                DMatrix::from_element(1, 1, 1e-4),
                0,
            )
            .unwrap(),
            Gaussian::new(
                DVector::from_vec(vec![10.0]),
                DMatrix::from_element(1, 1, 1e-4),
                1,
            )
            .unwrap(),
        ];
        let pi = vec![1.0 - 1e-300, 1e-300, 1e-300, 1.0 - 1e-300];
        let (a, at) = pad(&pi, 2);
        let mut table = EmissionTable::new(1, 2);
        for (k, g) in states.iter().enumerate() {
            table.set_state(k, g);
        }
        let data: Vec<f64> = (0..400).map(|t| if t < 200 { 0.0 } else { 10.0 }).collect();
        let mut ws = MessageWorkspace::default();
        let ln_scale = backward(&table, &at, &data, 1, &mut ws);
        let mut z = vec![0u32; data.len()];
        let mut p0 = [0.5, 0.5].to_vec();
        p0.resize(padded(2), 0.0);
        let ln_lik = sample_forward(&a, &p0, ln_scale, 2, padded(2), &ws, &mut z, &mut seeded(3));
        assert!(ln_lik.is_finite(), "{ln_lik}");
        assert!(z[..200].iter().all(|&s| s == 0) && z[200..].iter().all(|&s| s == 1));
        let expect = 0.5f64.ln() + 1e-300f64.ln() + 400.0 * states[0].ln_pdf(&[0.0]);
        assert!(
            (ln_lik - expect).abs() < 1e-6 * expect.abs(),
            "{ln_lik} vs {expect}"
        );
    }
}
