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
//!
//! Most entries of a row are negligible after burn-in (the states far from the frame, whose
//! parameters are prior draws). A message step then sums over the entries that can matter and
//! keeps the result only when it provably moves no entry of the message by more than
//! [`SPARSE_TOLERANCE`] relative (the dense sum's own rounding); otherwise it takes the dense
//! step (`message_step_sparse`).
//!
//! A model may also run the pass without some of its states altogether (states with no frames
//! whose inflow is astronomically small: [`LeftOut`]); the pass then bounds what those states
//! could have added to every message and to every forward draw, and the caller keeps the pass
//! only when that bound is within the same tolerance ([`Slack`]).

use rand::Rng;
use rand::RngExt;

use super::aligned::AlignedVec;
use super::emission::{
    EmissionTable, LANES, Simd, fast_exp, fast_exp_impl, fmadd, ln_lik_row_kernel,
};

/// While alive, subnormal floating-point results are flushed to zero and subnormal inputs read
/// as zero (x86 MXCSR FTZ and DAZ), restoring the previous mode on drop. Products of tiny
/// transition probabilities and messages otherwise fall into the subnormal range, where each
/// FMA takes a microcode assist costing ~100 cycles: measured at L = 50, T = 60000 it made a
/// sweep ten times slower. Values below 2.2e-308 are far below anything a sampling probability
/// resolves, so zero is exact for our purposes; the state is per thread.
pub struct FlushSubnormals {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

impl FlushSubnormals {
    /// Sets FTZ and DAZ on this thread.
    #[allow(deprecated)] // _mm_getcsr/_mm_setcsr: the documented way to reach MXCSR from Rust.
    pub fn new() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::{_mm_getcsr, _mm_setcsr};
            // SAFETY: reading and writing MXCSR only changes this thread's rounding of
            // subnormals; bits 15 (FTZ) and 6 (DAZ) are defined on every x86-64 CPU with SSE2.
            let saved = unsafe { _mm_getcsr() };
            unsafe { _mm_setcsr(saved | (1 << 15) | (1 << 6)) };
            Self { saved }
        }
        #[cfg(not(target_arch = "x86_64"))]
        Self {}
    }
}

impl Default for FlushSubnormals {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for FlushSubnormals {
    #[allow(deprecated)]
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: restores the mode saved in `new`.
        unsafe {
            std::arch::x86_64::_mm_setcsr(self.saved)
        };
    }
}

/// Buffers for one sweep, sized once and reused (nothing is allocated per frame).
#[derive(Debug, Clone, Default)]
pub struct MessageWorkspace {
    /// b_t rows, T × n_pad.
    b: AlignedVec,
    /// One row of emission log-likelihoods.
    ll: AlignedVec,
    /// The message m_{t+1,t}.
    m: AlignedVec,
    /// The states a sparse message step sums over.
    active: Vec<u32>,
    /// Per state j, the largest transition probability into it from another state,
    /// max_{k != j} π_k(j), and its own π_j(j) (see [`SparseWeights`]).
    col_max: AlignedVec,
    diag: AlignedVec,
    /// Message steps taken sparsely and densely since the workspace was made.
    steps: [u64; 2],
    /// Every message step dense (the tests' reference).
    dense_only: bool,
    /// The states the model left out of the next pass, when the pass is to bound them.
    left_out: Option<LeftOut>,
    /// What the last pass with `left_out` set measured.
    slack: Slack,
}

/// States a model leaves out of a backward pass, in the terms the pass needs to bound what they
/// could add: with S the left-out states, c_j the largest value of state j's log-density (its
/// table's constant, the row entry at a residual of zero) and P_j the largest probability of
/// entering j from any state kept in the pass or at a sequence's first frame,
/// `ln_mass` = ln Σ_{j ∈ S} P_j e^{c_j} and `ln_peak` = max_{j ∈ S} c_j. A pass with nothing
/// left out (`ln_mass` = −∞) still measures its [`Slack`], for the model to choose the next
/// sweep's states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeftOut {
    /// ln Σ_{j ∈ S} P_j e^{c_j}.
    pub ln_mass: f64,
    /// max_{j ∈ S} c_j (an upper bound will do).
    pub ln_peak: f64,
}

/// What a backward pass with [`LeftOut`] states measured: the pass is as exact as one with every
/// state when `ln_mass` is at most [`MessageWorkspace::slack`], the smaller of the message
/// steps' slack and the first frame's.
///
/// The bound. Rows are scaled per frame: row_t(k) = e^{ln e_t(k) − ln max_t} · m_t(k) / r_{t+1},
/// with ln max_t the largest log-density of the kept states at frame t, m_t the message from
/// frame t + 1 and r_{t+1} the largest entry of row t + 1. A left-out state's true entry is at
/// most e^{c_j − ln max_t} M_t, where M_t bounds m_t(j) / r_{t+1} for every left-out j: m_t(j)
/// averages row t + 1 over π_j, so M_{t−1} = max(1, e^{ln_peak − ln max_t} M_t / r_t) (times
/// 1 + 1e-6 for the kept entries' own rounding), from M_{T−1} = 1. What the left-out states add
/// to any message entry m_{t−1}(k), k kept, is then at most e^{ln_mass − ln max_t} M_t, and the
/// pass requires that to be within [`SPARSE_TOLERANCE`] of the smallest kept entry of m_{t−1}:
/// `messages` is the smallest over t of ln tol + ln min_k m_{t−1}(k) + ln max_t − ln M_t. As the
/// forward draw at frame t ≥ 1 from a kept state k weighs the row by π_k, its total is
/// m_{t−1}(k), so the same bound keeps every draw within the tolerance; the first frame's draw
/// is checked against its own total. Logarithms of m and r are taken from their binary
/// exponents (lower bounds, so the slack is never overstated).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slack {
    /// The smallest slack of the message steps (−∞ when one could not be bounded).
    messages: f64,
    /// ln max_0, the first frame's largest kept log-density.
    ln_max_first: f64,
    /// ln M_0.
    ln_m_first: f64,
}

impl Default for Slack {
    fn default() -> Self {
        Self {
            messages: f64::NEG_INFINITY,
            ln_max_first: 0.0,
            ln_m_first: f64::INFINITY,
        }
    }
}

/// ln SPARSE_TOLERANCE.
const LN_TOLERANCE: f64 = -34.538776394910684;

/// ln(1 + 1e-6): the growth allowed to M per step for the kept entries' accumulated rounding
/// (each step moves them by at most [`SPARSE_TOLERANCE`] relative).
const LN_M_GROWTH: f64 = 1e-6;

/// A lower bound of ln x from x's binary exponent (within ln 2 below it), −∞ for x not a
/// positive normal number.
#[inline(always)]
fn ln_lower(x: f64) -> f64 {
    if x >= f64::MIN_POSITIVE {
        (((x.to_bits() >> 52) as i64 - 1023) as f64) * std::f64::consts::LN_2
    } else {
        f64::NEG_INFINITY
    }
}

impl MessageWorkspace {
    /// Grows the buffers for T frames and `n_pad` states (a no-op when they are large enough).
    pub fn reserve(&mut self, n_frames: usize, n_pad: usize) {
        if self.b.len() < n_frames * n_pad {
            self.b.resize(n_frames * n_pad);
        }
        if self.ll.len() < n_pad {
            self.ll.resize(n_pad);
            self.m.resize(n_pad);
            self.col_max.resize(n_pad);
            self.diag.resize(n_pad);
        }
        if self.active.len() < n_pad {
            self.active.resize(n_pad, 0);
        }
    }

    /// How many message steps were sparse and how many dense since the workspace was made
    /// ([`SPARSE_TOLERANCE`]).
    pub fn message_steps(&self) -> (u64, u64) {
        (self.steps[0], self.steps[1])
    }

    /// The normalised b_t row (tests).
    pub fn row(&self, t: usize, n_pad: usize) -> &[f64] {
        &self.b[t * n_pad..(t + 1) * n_pad]
    }

    /// Makes the next passes bound the states `left_out` (None: measure nothing).
    pub fn set_left_out(&mut self, left_out: Option<LeftOut>) {
        self.left_out = left_out;
    }

    /// The last pass's slack ([`Slack`]; meaningful after a pass with
    /// [`set_left_out`](Self::set_left_out) given): the smaller of the message steps' and the
    /// first frame's, ln tol + ln Σ_k init(k) b_1(k) + ln max_0 − ln M_0, with `init` the first
    /// frame's distribution over the pass's states (π₀, or the row of the state a sequence
    /// continues from), padded to the row width `n_pad`.
    pub fn slack(&self, init: &[f64], n_pad: usize) -> f64 {
        let total: f64 = init[..n_pad]
            .iter()
            .zip(&self.b[..n_pad])
            .map(|(p, b)| p * b)
            .sum();
        let first =
            LN_TOLERANCE + ln_lower(total) + self.slack.ln_max_first - self.slack.ln_m_first;
        self.slack.messages.min(first)
    }
}

/// The frames of a sequence of `len` values that emit under states of lag order `lags`: all
/// but the first `lags`, which are conditioned on.
pub fn emitting_frames(len: usize, n_dims: usize, lags: usize) -> usize {
    (len / n_dims).saturating_sub(lags)
}

/// Runs the backward pass over one sequence (`data` T × D row-major). `pi_t` is the transposed
/// transition matrix, n_pad × n_pad with zero padding: `pi_t[j * n_pad + k] = π_k(j)`.
/// With autoregressive states of lag order r the first r frames are conditioned on: the rows
/// are those of the T − r frames after them ([`emitting_frames`]), row t for frame r + t.
/// Returns ln C_1, the log scale of b_1 (see [`sample_forward`]).
pub fn backward(
    table: &EmissionTable,
    pi_t: &[f64],
    data: &[f64],
    n_dims: usize,
    ws: &mut MessageWorkspace,
) -> f64 {
    let n_frames = emitting_frames(data.len(), n_dims, table.lags());
    ws.reserve(n_frames, table.n_pad());
    match table.simd() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: Avx512 is only selected when the CPU reports avx512f and fma.
        Simd::Avx512 => unsafe { backward_avx512(table, pi_t, data, n_dims, ws) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: Avx2Fma is only selected when the CPU reports avx2 and fma.
        Simd::Avx2Fma => unsafe { backward_avx2(table, pi_t, data, n_dims, ws) },
        _ => backward_kernel::<false, false>(table, pi_t, data, n_dims, ws),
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
    backward_kernel::<true, false>(table, pi_t, data, n_dims, ws)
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
    backward_kernel::<true, true>(table, pi_t, data, n_dims, ws)
}

/// The largest entry, lane-wise so it vectorises (`xs.len()` a multiple of [`LANES`]).
#[inline(always)]
fn lane_max(xs: &[f64]) -> f64 {
    lane_fold(xs, f64::NEG_INFINITY, |x, acc| x > acc)
}

/// The extreme of `xs` under `wins(x, acc)` (x replaces acc when it wins; `init` if empty),
/// folded lane-wise so it vectorises, then across the lanes.
#[inline(always)]
fn lane_fold(xs: &[f64], init: f64, wins: impl Fn(f64, f64) -> bool) -> f64 {
    let mut acc = [init; LANES];
    let full = xs.len() / LANES * LANES;
    for c in xs[..full].chunks_exact(LANES) {
        for l in 0..LANES {
            acc[l] = if wins(c[l], acc[l]) { c[l] } else { acc[l] };
        }
    }
    for (l, &v) in xs[full..].iter().enumerate() {
        acc[l] = if wins(v, acc[l]) { v } else { acc[l] };
    }
    acc.iter()
        .copied()
        .fold(init, |a, x| if wins(x, a) { x } else { a })
}

/// row(k) = (row(k) · inv) · m(k), returning the new row's largest entry.
#[inline(always)]
fn scale_row(row: &mut [f64], m: &[f64], inv: f64) -> f64 {
    for (rc, mc) in row.chunks_exact_mut(LANES).zip(m.chunks_exact(LANES)) {
        for l in 0..LANES {
            rc[l] = (rc[l] * inv) * mc[l];
        }
    }
    lane_max(row)
}

/// [`lane_max`] in zmm registers (the scalar loops compiled to scalar code inside the AVX-512
/// kernel). `vmaxpd(c, acc)` returns `acc` when `c` is NaN, as `lane_max` skips NaN; the
/// result is the same value.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn lane_max_avx512(xs: &[f64]) -> f64 {
    use std::arch::x86_64::*;
    debug_assert!(xs.len().is_multiple_of(LANES));
    let mut acc = _mm512_set1_pd(f64::NEG_INFINITY);
    for c in xs.chunks_exact(LANES) {
        // SAFETY: c holds LANES = 8 values.
        acc = _mm512_max_pd(unsafe { _mm512_loadu_pd(c.as_ptr()) }, acc);
    }
    _mm512_reduce_max_pd(acc)
}

/// [`scale_row`] in zmm registers, fused with the maximum: the same products in the same
/// order, so the same row.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn scale_row_avx512(row: &mut [f64], m: &[f64], inv: f64) -> f64 {
    use std::arch::x86_64::*;
    debug_assert!(row.len().is_multiple_of(LANES) && m.len() >= row.len());
    let iv = _mm512_set1_pd(inv);
    let mut acc = _mm512_set1_pd(f64::NEG_INFINITY);
    for (rc, mc) in row.chunks_exact_mut(LANES).zip(m.chunks_exact(LANES)) {
        // SAFETY: rc and mc hold LANES = 8 values each.
        unsafe {
            let v = _mm512_mul_pd(
                _mm512_mul_pd(_mm512_loadu_pd(rc.as_ptr()), iv),
                _mm512_loadu_pd(mc.as_ptr()),
            );
            _mm512_storeu_pd(rc.as_mut_ptr(), v);
            acc = _mm512_max_pd(v, acc);
        }
    }
    _mm512_reduce_max_pd(acc)
}

/// [`scale_row`] in ymm registers, fused with the maximum, as [`scale_row_avx512`] (the
/// portable loop compiles to scalar multiplies here too): the same products in the same
/// order, so the same row. `row.len()` is a multiple of 4.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn scale_row_avx2(row: &mut [f64], m: &[f64], inv: f64) -> f64 {
    use std::arch::x86_64::*;
    debug_assert!(row.len().is_multiple_of(4) && m.len() >= row.len());
    let iv = _mm256_set1_pd(inv);
    let mut acc = _mm256_set1_pd(f64::NEG_INFINITY);
    for (rc, mc) in row.chunks_exact_mut(4).zip(m.chunks_exact(4)) {
        // SAFETY: rc and mc hold 4 values each.
        unsafe {
            let v = _mm256_mul_pd(
                _mm256_mul_pd(_mm256_loadu_pd(rc.as_ptr()), iv),
                _mm256_loadu_pd(mc.as_ptr()),
            );
            _mm256_storeu_pd(rc.as_mut_ptr(), v);
            acc = _mm256_max_pd(v, acc);
        }
    }
    let mut lanes = [0.0f64; 4];
    // SAFETY: lanes holds 4 values.
    unsafe { _mm256_storeu_pd(lanes.as_mut_ptr(), acc) };
    lanes.into_iter().fold(f64::NEG_INFINITY, f64::max)
}

/// One sequence's backward pass, every per-frame step fused and inlined. Rows b_t are kept
/// with their maximum near 1 (not normalised to sum 1: every use is scale-free per frame);
/// the log of every dropped scale factor goes into the returned ln C_1, with the logs of the
/// message maxima multiplied up and taken only when the product leaves [1e-150, 1].
// Long on purpose (113 lines): the hot loop of every sweep (emission rows, exp, the message
// recursion, rescaling) is one #[inline(always)] body, so each (FMA, AVX512) instance compiles
// to one loop nest. Splitting it is a performance change, to be measured with the messages
// bench, not part of a behaviour-preserving split.
#[inline(always)]
fn backward_kernel<const FMA: bool, const AVX512: bool>(
    table: &EmissionTable,
    pi_t: &[f64],
    data: &[f64],
    n_dims: usize,
    ws: &mut MessageWorkspace,
) -> f64 {
    let rows = table.rows();
    let (d, lag, n_pad) = (rows.d, rows.lag, rows.n_pad);
    // The columns the kernels compute: the AVX2 ones skip the last 4-lane blocks when they
    // hold only padding states (at L = 20, n_pad = 24 but 20 columns), whose entries stay 0 in
    // b and m.
    let n_cols = if FMA && !AVX512 { rows.n_cols4 } else { n_pad };
    debug_assert_eq!(d, n_dims);
    // Frame t's input is data[t·D..(t + 1)·D + lag]: the r frames it conditions on, then itself.
    let n_frames = emitting_frames(data.len(), n_dims, table.lags());
    let n_states = table.n_states();
    let MessageWorkspace {
        b,
        ll,
        m,
        active,
        col_max,
        diag,
        steps,
        dense_only,
        left_out,
        slack,
    } = ws;
    let track = *left_out;
    // M_t of the bound on left-out states ([`Slack`]), in logs, and the smallest slack so far.
    let (mut ln_m, mut least) = (0.0f64, f64::INFINITY);
    // Per frame of a chunk, for the bound (worked out after the chunk's recursion, so it stays
    // off the recursion's registers): the largest kept log-density, the row's largest entry
    // and the smallest entry of the message it gave.
    let mut ln_maxes = [0.0f64; CHUNK];
    let mut row_maxes = [0.0f64; CHUNK];
    let mut least_ms = [0.0f64; CHUNK];
    // Sparse message steps are tried first when the last message predicts one can be exact
    // enough (`message_step_sparse`), else the dense one is taken. Not in the AVX-512 kernel,
    // whose dense step has not been measured against it.
    let try_sparse = !AVX512 && n_states >= SPARSE_MIN_STATES && !*dense_only;
    if try_sparse {
        sparse_weights(pi_t, n_states, n_pad, col_max, diag);
    }
    let weights = SparseWeights {
        col_max: &col_max[..n_pad],
        diag: &diag[..n_pad],
    };
    let m = &mut m[..n_pad];
    // The smallest entry of the last message relative to the row it came from (see
    // `message_step_sparse`); 0 until a step has measured it.
    let mut m_floor = 0.0f64;
    // Where sparse steps keep failing (rows with most entries above the cut, as Gaussian
    // states give), they are tried less often: `wait` dense steps before the next attempt,
    // `backoff` the wait after the next declined one.
    let (mut wait, mut backoff) = (0u32, 1u32);
    let ll = &mut ll[..n_pad];
    m[..n_states].fill(1.0);
    m[n_states..].fill(0.0);
    let mut ln_scale = 0.0;
    // Product of the row maxima not yet folded into ln_scale (each in (1e-290, 1]).
    let mut prod = 1.0f64;
    // 1 / max of the previous (later) row: m is scaled by it when the next row is formed, so the
    // maximum is computed beside the message instead of before it.
    let mut inv = 1.0f64;
    // Frames go backwards in chunks: first every frame's exp(ln e_t − max) (independent
    // across frames, so throughput-bound), then the recursion over the chunk, the only
    // sequential part.
    const CHUNK: usize = 64;
    let mut end = n_frames;
    while end > 0 {
        let start = end.saturating_sub(CHUNK);
        let mut t = start;
        #[cfg(target_arch = "x86_64")]
        if AVX512 || FMA {
            // The chunk's log-likelihood rows, four frames at a time, straight into their b
            // rows (lane group by lane group, so each group's table entries stay in L1).
            let n4 = (end - start) / 4 * 4;
            let out = &mut b[start * n_pad..(start + n4) * n_pad];
            let inputs = &data[start * n_dims..(start + n4) * n_dims + lag];
            if AVX512 {
                // SAFETY: AVX512 is true only inside backward_avx512, which requires avx512f.
                unsafe { super::emission::ln_lik_rows_block_avx512(rows, inputs, out, n4) };
            } else {
                // SAFETY: FMA (without AVX512) is true only inside backward_avx2 (avx2, fma).
                unsafe { super::emission::ln_lik_rows_block_avx2(rows, inputs, out, n4) };
            }
            for (row, slot) in out.chunks_exact_mut(n_pad).zip(ln_maxes.iter_mut()) {
                let (row, padding) = row.split_at_mut(n_cols);
                let ln_max = if AVX512 {
                    // SAFETY: AVX512 is true only inside backward_avx512, which requires avx512f.
                    unsafe { lane_max_avx512(row) }
                } else {
                    lane_max(row)
                };
                *slot = ln_max;
                ln_scale += ln_max;
                for r in row.iter_mut() {
                    *r = fast_exp_impl::<FMA>(*r - ln_max);
                }
                padding.fill(0.0);
            }
            t += n4;
        }
        while t < end {
            let y = &data[t * n_dims..(t + 1) * n_dims + lag];
            #[cfg(target_arch = "x86_64")]
            if AVX512 {
                // SAFETY: AVX512 is true only inside backward_avx512, which requires avx512f.
                unsafe { super::emission::ln_lik_row_avx512_intrinsics(rows, y, ll) };
            } else {
                ln_lik_row_kernel::<FMA>(rows, y, ll);
            }
            #[cfg(not(target_arch = "x86_64"))]
            ln_lik_row_kernel::<FMA>(rows, y, ll);
            let ln_max = lane_max(ll);
            ln_maxes[t - start] = ln_max;
            ln_scale += ln_max;
            let row = &mut b[t * n_pad..(t + 1) * n_pad];
            for (r, &l) in row.iter_mut().zip(ll.iter()) {
                *r = fast_exp_impl::<FMA>(l - ln_max);
            }
            t += 1;
        }
        for t in (start..end).rev() {
            let row = &mut b[t * n_pad..(t + 1) * n_pad];
            #[cfg(target_arch = "x86_64")]
            // SAFETY: AVX512 is true only inside backward_avx512, which requires avx512f.
            let mut row_max = if AVX512 {
                unsafe { scale_row_avx512(row, m, inv) }
            } else if FMA {
                // SAFETY: FMA (without AVX512) is true only inside backward_avx2 (avx2, fma).
                unsafe { scale_row_avx2(&mut row[..n_cols], m, inv) }
            } else {
                scale_row(row, m, inv)
            };
            #[cfg(not(target_arch = "x86_64"))]
            let mut row_max = scale_row(row, m, inv);
            if row_max <= 1e-290 || row_max.is_nan() {
                // Rare: the product underflowed; rebuild this row in log space.
                let y = &data[t * n_dims..(t + 1) * n_dims + lag];
                ln_lik_row_kernel::<FMA>(rows, y, ll);
                let ln_max = lane_max(ll);
                ln_scale += log_space_row(&ll[..n_states], ln_max, &m[..n_states], inv, row);
                row_max = 1.0;
                // The row's scale is no longer the one the bound assumes: not bounded.
                least = f64::NEG_INFINITY;
            }
            if t > 0 {
                let floor = m_floor * row_max;
                let attempt = try_sparse && wait == 0;
                wait = wait.saturating_sub(1);
                let sparse = attempt && {
                    #[cfg(target_arch = "x86_64")]
                    if FMA {
                        // SAFETY: FMA (without AVX512) is true only inside backward_avx2 (avx2, fma).
                        unsafe {
                            message_step_sparse_avx2(
                                pi_t, row, m, active, weights, n_states, n_pad, n_cols, floor,
                            )
                        }
                    } else {
                        message_step_sparse::<FMA>(
                            pi_t, row, m, active, weights, n_states, n_pad, floor,
                        )
                    }
                    #[cfg(not(target_arch = "x86_64"))]
                    message_step_sparse::<FMA>(
                        pi_t, row, m, active, weights, n_states, n_pad, floor,
                    )
                };
                if sparse {
                    steps[0] += 1;
                } else {
                    #[cfg(target_arch = "x86_64")]
                    if AVX512 {
                        // SAFETY: AVX512 is true only inside backward_avx512, which requires avx512f.
                        unsafe { message_step_avx512(pi_t, row, m, n_states, n_pad) };
                    } else if FMA {
                        // SAFETY: FMA (without AVX512) is true only inside backward_avx2 (avx2, fma).
                        unsafe { message_step_avx2(pi_t, row, m, n_states, n_pad, n_cols) };
                    } else {
                        message_step_kernel::<FMA>(pi_t, row, m, n_states, n_pad);
                    }
                    #[cfg(not(target_arch = "x86_64"))]
                    message_step_kernel::<FMA>(pi_t, row, m, n_states, n_pad);
                    steps[1] += 1;
                }
                if attempt {
                    if sparse {
                        backoff = 1;
                    } else {
                        wait = backoff;
                        backoff = (2 * backoff).min(SPARSE_MAX_WAIT);
                    }
                }
                if (try_sparse && wait == 0) || track.is_some() {
                    let least_m = state_min(m, n_states);
                    m_floor = least_m / row_max;
                    least_ms[t - start] = least_m;
                    row_maxes[t - start] = row_max;
                }
                prod *= row_max;
                inv = 1.0 / row_max;
                if prod <= 1e-150 {
                    ln_scale += prod.ln();
                    prod = 1.0;
                }
            }
        }
        if let Some(lo) = track {
            for t in (start.max(1)..end).rev() {
                let (ln_max, i) = (ln_maxes[t - start], t - start);
                least = least.min(LN_TOLERANCE + ln_lower(least_ms[i]) + ln_max - ln_m);
                ln_m = LN_M_GROWTH + (lo.ln_peak - ln_max + ln_m - ln_lower(row_maxes[i])).max(0.0);
            }
        }
        end = start;
    }
    if track.is_some() {
        *slack = Slack {
            messages: least,
            ln_max_first: if n_frames > 0 { ln_maxes[0] } else { 0.0 },
            ln_m_first: ln_m,
        };
    }
    ln_scale + prod.ln()
}

/// The row b(k) = e(k) m(k) / r recomputed in log space when the direct product underflows
/// (`inv` = 1/r): leaves the row with maximum 1 and returns the log of the factor it was
/// divided by (relative to exp(ln_max)). Where m(k) itself underflowed to 0 the state has no
/// path to the future; if that holds for every state with emission mass, the chain restarts
/// from a uniform message (a degenerate case, reported through the likelihood).
#[cold]
#[inline(never)]
fn log_space_row(ll: &[f64], ln_max: f64, m: &[f64], inv: f64, row: &mut [f64]) -> f64 {
    let n_states = ll.len();
    let ln_inv = inv.ln();
    let mut best = f64::NEG_INFINITY;
    for (k, (&l, &mk)) in ll.iter().zip(m).enumerate() {
        let v = if mk > 0.0 {
            l - ln_max + mk.ln() + ln_inv
        } else {
            f64::NEG_INFINITY
        };
        row[k] = v;
        best = best.max(v);
    }
    if best == f64::NEG_INFINITY {
        for (r, &l) in row[..n_states].iter_mut().zip(ll) {
            *r = l - ln_max;
        }
        best = 0.0;
    }
    for r in row[..n_states].iter_mut() {
        *r = fast_exp(*r - best);
    }
    best
}

/// m(k) = Σ_j π_k(j) b(j) over the padded states, in register tiles.
#[inline(always)]
fn message_step_kernel<const FMA: bool>(
    pi_t: &[f64],
    b: &[f64],
    m: &mut [f64],
    n_states: usize,
    n_pad: usize,
) {
    // Bounds are checked once here; the tiles index within them.
    assert!(
        pi_t.len() >= n_states * n_pad
            && b.len() >= n_states
            && m.len() >= n_pad
            && n_pad.is_multiple_of(LANES)
    );
    message_tiles::<FMA>(pi_t, b, m, n_states, |j| j, n_pad);
}

/// m over every block of `n_pad` states from the `count` rows `idx(0..count)` of π_t (each
/// below the asserted row count): tiles of two blocks, the sum four ways.
#[inline(always)]
fn message_tiles<const FMA: bool>(
    pi_t: &[f64],
    b: &[f64],
    m: &mut [f64],
    count: usize,
    idx: impl Fn(usize) -> usize + Copy,
    n_pad: usize,
) {
    let n_blocks = n_pad / LANES;
    let mut blk = 0;
    while blk + 2 <= n_blocks {
        message_tile::<2, 4, FMA>(pi_t, b, m, count, idx, n_pad, blk * LANES);
        blk += 2;
    }
    if blk < n_blocks {
        message_tile::<1, 4, FMA>(pi_t, b, m, count, idx, n_pad, blk * LANES);
    }
}

/// The smallest of m[0..n_states], lane-wise so it vectorises.
#[inline(always)]
fn state_min(m: &[f64], n_states: usize) -> f64 {
    lane_fold(&m[..n_states], f64::INFINITY, |x, acc| x < acc)
}

/// The largest entry a sparse step leaves out, for the predicted smallest message entry
/// `floor` (see [`message_step_sparse`]).
#[inline(always)]
fn sparse_cut(floor: f64, n_states: usize) -> f64 {
    SPARSE_TOLERANCE * floor / (2 * n_states) as f64
}

/// Whether a sparse step over `n_active` of `n_states` rows is cheaper than the dense one: at
/// most half of them. The dense step's cost is n_states rows, but finding the active ones and
/// the exactness check come on top: measured on the peer's chains at L = 50 (AVX2), sparse
/// steps kept at up to 3/4 of the rows made the backward pass 4-9% slower than dense steps.
#[inline(always)]
fn sparse_is_cheaper(n_active: usize, n_states: usize) -> bool {
    2 * n_active <= n_states
}

/// The most dense steps taken before a sparse step is tried again, after attempts that were
/// not kept (each declined attempt doubles the wait, from 1; a kept one resets it).
const SPARSE_MAX_WAIT: u32 = 64;

/// Whether the sparse m, with left-out entries summing to `left_out`, is within
/// [`SPARSE_TOLERANCE`] of the dense sum in every entry (see [`message_step_sparse`]).
#[inline(always)]
fn sparse_is_exact(m: &[f64], n_states: usize, left_out: f64) -> bool {
    left_out == 0.0 || state_min(m, n_states) * SPARSE_TOLERANCE >= left_out
}

/// The largest relative change a sparse message step may make to any entry of the message:
/// below the rounding bound of the dense sum itself (n_states products added in f64, about
/// n_states · 1.1e-16), so a sparse step is as exact as the dense one.
pub const SPARSE_TOLERANCE: f64 = 1e-15;

/// The fewest states for which a message step tries the sparse sum: at L = 20 (AVX2, the
/// messages bench and `segment` of the peer chain) finding the entries costs what the skipped
/// products save; at L = 50 it is 1.3-1.5x faster.
pub const SPARSE_MIN_STATES: usize = 32;

/// What a sparse message step needs of π besides π_t, per state j < n_states (0 beyond):
/// `col_max[j]` = max_{k != j} π_k(j), the most any other state's message takes from b(j),
/// and `diag[j]` = π_j(j), the state's own term. Taken from π_t once per backward pass.
#[derive(Debug, Clone, Copy)]
struct SparseWeights<'a> {
    col_max: &'a [f64],
    diag: &'a [f64],
}

/// Fills [`SparseWeights`]' arrays from π_t (`pi_t[j * n_pad + k] = π_k(j)`).
fn sparse_weights(
    pi_t: &[f64],
    n_states: usize,
    n_pad: usize,
    col_max: &mut [f64],
    diag: &mut [f64],
) {
    for j in 0..n_pad {
        let (mut most, mut own) = (0.0f64, 0.0);
        if j < n_states {
            let row = &pi_t[j * n_pad..j * n_pad + n_states];
            own = row[j];
            for (k, &p) in row.iter().enumerate() {
                // A NaN probability makes the weight NaN, so every step with it is dense.
                if k != j && (p > most || p.is_nan()) {
                    most = p;
                }
            }
        }
        col_max[j] = most;
        diag[j] = own;
    }
}

/// The message step summed over the states whose row entry b(j) can matter, m(k) =
/// Σ_{j active} π_t[j][k] b(j), plus each left-out state's own term π_k(k) b(k); returns
/// false (m then undefined, the caller takes the dense step) when that cannot be shown to be
/// within [`SPARSE_TOLERANCE`] of the dense sum, or would not be cheaper.
///
/// `floor` predicts the smallest entry of the message (the last message's smallest entry
/// relative to its row, times this row's maximum). State j is left out when its weighted
/// entry P_j b(j), with P_j = max_{k != j} π_k(j) (`weights.col_max`), is not above
/// `SPARSE_TOLERANCE · floor / (2 n_states)` (with a floor of 0, only the zeros). Its own
/// term is added back, so what is left out of any m(k) is Σ_{j left out, j != k} π_k(j) b(j)
/// <= s = Σ_{j left out} P_j b(j), and the step is kept only when every m(k), k < n_states,
/// is at least `s / SPARSE_TOLERANCE`: then every entry is within that relative tolerance of
/// the dense sum. The weights matter for sticky chains: a state with no frames is reached
/// from the others with tiny probabilities (its β is tiny), so its entry can be left out
/// where b(j) alone could not (Gaussian rows at L = 50 kept 35-40 of 50 entries under the
/// unweighted bound). A NaN entry or weight is never active and makes `s` NaN, so such a row
/// always takes the dense step.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn message_step_sparse<const FMA: bool>(
    pi_t: &[f64],
    b: &[f64],
    m: &mut [f64],
    active: &mut [u32],
    weights: SparseWeights<'_>,
    n_states: usize,
    n_pad: usize,
    floor: f64,
) -> bool {
    assert!(
        pi_t.len() >= n_states * n_pad
            && b.len() >= n_states
            && m.len() >= n_pad
            && active.len() >= n_states
            && weights.col_max.len() >= n_states
            && weights.diag.len() >= n_states
            && n_pad.is_multiple_of(LANES)
    );
    let cut = sparse_cut(floor, n_states);
    // Lane-wise sums of the left-out entries (independent adds), the active states in order.
    let mut left_out = [0.0f64; LANES];
    let mut n_active = 0;
    for (k, &v) in b[..n_states].iter().enumerate() {
        let w = weights.col_max[k] * v;
        let keep = w > cut;
        active[n_active] = k as u32;
        n_active += keep as usize;
        left_out[k % LANES] += if keep { 0.0 } else { w };
    }
    if !sparse_is_cheaper(n_active, n_states) {
        return false;
    }
    let active = &active[..n_active];
    message_tiles::<FMA>(pi_t, b, m, n_active, |j| active[j] as usize, n_pad);
    for (k, &v) in b[..n_states].iter().enumerate() {
        let keep = weights.col_max[k] * v > cut;
        if !keep {
            m[k] = fmadd::<FMA>(weights.diag[k], v, m[k]);
        }
    }
    sparse_is_exact(m, n_states, left_out.iter().sum())
}

/// The AVX-512 message step with explicit intrinsics: up to four 8-lane blocks at once, each
/// broadcast b(j) shared by all of them, with the sum over j split two ways (up to eight zmm
/// accumulators): L = 50 (7 blocks) runs as 4 + 3, L = 20 as 3.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
#[inline]
unsafe fn message_step_avx512(
    pi_t: &[f64],
    b: &[f64],
    m: &mut [f64],
    n_states: usize,
    n_pad: usize,
) {
    assert!(
        LANES == 8
            && pi_t.len() >= n_states * n_pad
            && b.len() >= n_states
            && m.len() >= n_pad
            && n_pad.is_multiple_of(8)
    );
    let n_blocks = n_pad / 8;
    let mut blk = 0;
    // SAFETY (every call): blocks blk..blk + G lie within n_pad, the asserted lengths hold.
    unsafe {
        while n_blocks - blk >= 4 {
            message_blocks_avx512::<4>(pi_t, b, m, n_states, n_pad, blk * 8);
            blk += 4;
        }
        match n_blocks - blk {
            3 => message_blocks_avx512::<3>(pi_t, b, m, n_states, n_pad, blk * 8),
            2 => message_blocks_avx512::<2>(pi_t, b, m, n_states, n_pad, blk * 8),
            1 => message_blocks_avx512::<1>(pi_t, b, m, n_states, n_pad, blk * 8),
            _ => {}
        }
    }
}

/// m[kb..kb + 8G] = Σ_j π_t[j][kb..] b(j): G blocks, the sum over j in two halves (even and
/// odd j). The caller guarantees kb + 8G <= n_pad and the lengths `message_step_avx512`
/// asserts.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
#[inline]
unsafe fn message_blocks_avx512<const G: usize>(
    pi_t: &[f64],
    b: &[f64],
    m: &mut [f64],
    n_states: usize,
    n_pad: usize,
    kb: usize,
) {
    use std::arch::x86_64::*;
    let (pp, bp, mp) = (pi_t.as_ptr(), b.as_ptr(), m.as_mut_ptr());
    // SAFETY (whole body): row j < n_states is read at j·n_pad + kb + 8g + 8 <= n_states·n_pad,
    // b at j < n_states, m written at kb + 8g + 8 <= n_pad (the caller's contract).
    unsafe {
        let mut even = [_mm512_setzero_pd(); G];
        let mut odd = [_mm512_setzero_pd(); G];
        let mut j = 0;
        while j + 2 <= n_states {
            let (r0, r1) = (pp.add(j * n_pad + kb), pp.add((j + 1) * n_pad + kb));
            let (b0, b1) = (_mm512_set1_pd(*bp.add(j)), _mm512_set1_pd(*bp.add(j + 1)));
            for g in 0..G {
                even[g] = _mm512_fmadd_pd(_mm512_loadu_pd(r0.add(8 * g)), b0, even[g]);
                odd[g] = _mm512_fmadd_pd(_mm512_loadu_pd(r1.add(8 * g)), b1, odd[g]);
            }
            j += 2;
        }
        if j < n_states {
            let r0 = pp.add(j * n_pad + kb);
            let b0 = _mm512_set1_pd(*bp.add(j));
            for g in 0..G {
                even[g] = _mm512_fmadd_pd(_mm512_loadu_pd(r0.add(8 * g)), b0, even[g]);
            }
        }
        for g in 0..G {
            _mm512_storeu_pd(mp.add(kb + 8 * g), _mm512_add_pd(even[g], odd[g]));
        }
    }
}

/// The AVX2 message step with explicit intrinsics: [`message_step_avx512`] with 4-lane ymm
/// blocks, up to four of them (eight accumulators) sharing each broadcast b(j).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn message_step_avx2(
    pi_t: &[f64],
    b: &[f64],
    m: &mut [f64],
    n_states: usize,
    n_pad: usize,
    n_cols: usize,
) {
    assert!(
        pi_t.len() >= n_states * n_pad
            && b.len() >= n_states
            && m.len() >= n_pad
            && n_pad.is_multiple_of(4)
            && n_cols.is_multiple_of(4)
            && n_cols <= n_pad
    );
    // SAFETY: every j < n_states, the asserted lengths hold.
    unsafe { message_blocks_all_avx2(pi_t, b, m, n_states, |j| j, n_pad, n_cols) };
}

/// The first `n_cols` entries of m from the `count` rows `idx(0..count)` of π_t (rows of
/// `n_pad`), in 4-lane blocks: four at a time, then the rest. The caller guarantees each idx(j)
/// is a row of π_t and an entry of b, and n_cols <= n_pad, both multiples of 4, with m
/// holding n_pad values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn message_blocks_all_avx2(
    pi_t: &[f64],
    b: &[f64],
    m: &mut [f64],
    count: usize,
    idx: impl Fn(usize) -> usize + Copy,
    n_pad: usize,
    n_cols: usize,
) {
    let n_blocks = n_cols / 4;
    let mut blk = 0;
    // SAFETY (every call): blocks blk..blk + G lie within n_pad; the rest is the caller's.
    unsafe {
        while n_blocks - blk >= 4 {
            message_blocks_avx2::<4>(pi_t, b, m, count, idx, n_pad, blk * 4);
            blk += 4;
        }
        match n_blocks - blk {
            3 => message_blocks_avx2::<3>(pi_t, b, m, count, idx, n_pad, blk * 4),
            2 => message_blocks_avx2::<2>(pi_t, b, m, count, idx, n_pad, blk * 4),
            1 => message_blocks_avx2::<1>(pi_t, b, m, count, idx, n_pad, blk * 4),
            _ => {}
        }
    }
}

/// m[kb..kb + 4G] = Σ_j π_t[idx(j)][kb..] b(idx(j)) over j < count: G 4-lane blocks, the sum
/// in two halves (even and odd j), as [`message_blocks_avx512`] does with 8 lanes. The caller
/// guarantees kb + 4G <= n_pad and that each idx(j) is a row of π_t and an entry of b.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn message_blocks_avx2<const G: usize>(
    pi_t: &[f64],
    b: &[f64],
    m: &mut [f64],
    count: usize,
    idx: impl Fn(usize) -> usize,
    n_pad: usize,
    kb: usize,
) {
    use std::arch::x86_64::*;
    let (pp, bp, mp) = (pi_t.as_ptr(), b.as_ptr(), m.as_mut_ptr());
    // SAFETY (whole body): row i = idx(j) is read at i·n_pad + kb + 4g + 4 <= pi_t.len(), b
    // at i, m written at kb + 4g + 4 <= n_pad (the caller's contract).
    unsafe {
        let mut even = [_mm256_setzero_pd(); G];
        let mut odd = [_mm256_setzero_pd(); G];
        let mut j = 0;
        while j + 2 <= count {
            let (i0, i1) = (idx(j), idx(j + 1));
            let (r0, r1) = (pp.add(i0 * n_pad + kb), pp.add(i1 * n_pad + kb));
            let (b0, b1) = (_mm256_set1_pd(*bp.add(i0)), _mm256_set1_pd(*bp.add(i1)));
            for g in 0..G {
                even[g] = _mm256_fmadd_pd(_mm256_loadu_pd(r0.add(4 * g)), b0, even[g]);
                odd[g] = _mm256_fmadd_pd(_mm256_loadu_pd(r1.add(4 * g)), b1, odd[g]);
            }
            j += 2;
        }
        if j < count {
            let i0 = idx(j);
            let r0 = pp.add(i0 * n_pad + kb);
            let b0 = _mm256_set1_pd(*bp.add(i0));
            for g in 0..G {
                even[g] = _mm256_fmadd_pd(_mm256_loadu_pd(r0.add(4 * g)), b0, even[g]);
            }
        }
        for g in 0..G {
            _mm256_storeu_pd(mp.add(kb + 4 * g), _mm256_add_pd(even[g], odd[g]));
        }
    }
}

/// For each 4-bit mask, the positions of its set bits, packed low (the rest 0).
#[cfg(target_arch = "x86_64")]
const PACK_4: [[u32; 4]; 16] = {
    let mut table = [[0u32; 4]; 16];
    let mut mask = 0;
    while mask < 16 {
        let (mut bit, mut n) = (0, 0);
        while bit < 4 {
            if mask & (1 << bit) != 0 {
                table[mask][n] = bit as u32;
                n += 1;
            }
            bit += 1;
        }
        mask += 1;
    }
    table
};

/// [`message_step_sparse`] with AVX2 over the first `n_cols` entries of m (n_states <= n_cols
/// <= n_pad, multiples of 4): the active states counted, then compacted, by vector compares,
/// `movemask` and [`PACK_4`]; the sums by [`message_blocks_avx2`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn message_step_sparse_avx2(
    pi_t: &[f64],
    b: &[f64],
    m: &mut [f64],
    active: &mut [u32],
    weights: SparseWeights<'_>,
    n_states: usize,
    n_pad: usize,
    n_cols: usize,
    floor: f64,
) -> bool {
    use std::arch::x86_64::*;
    assert!(
        pi_t.len() >= n_states * n_pad
            && b.len() >= n_pad
            && m.len() >= n_pad
            && active.len() >= n_pad
            && weights.col_max.len() >= n_states
            && weights.diag.len() >= n_states
            && n_pad.is_multiple_of(4)
            && n_cols.is_multiple_of(4)
            && n_states <= n_cols
            && n_cols <= n_pad
    );
    let cut_s = sparse_cut(floor, n_states);
    let cut = _mm256_set1_pd(cut_s);
    let (bp, pp, dp) = (b.as_ptr(), weights.col_max.as_ptr(), weights.diag.as_ptr());
    // Block kb's entries b and whether each is kept (P_j b(j) above the cut), with P_j b(j).
    // SAFETY (every call): kb + 4 <= n_states, within b and both weights (asserted).
    let block = |kb: usize| unsafe {
        let v = _mm256_loadu_pd(bp.add(kb));
        let w = _mm256_mul_pd(_mm256_loadu_pd(pp.add(kb)), v);
        (v, w, _mm256_cmp_pd::<_CMP_GT_OQ>(w, cut))
    };
    // The same for one state of the tail beyond the last whole block.
    let weighted = |k: usize| {
        let w = weights.col_max[k] * b[k];
        (w, w > cut_s)
    };
    let mut left_out = _mm256_setzero_pd();
    let full = n_states / 4 * 4;
    // First the count (compares, masks and popcounts, no branch on the data), so a step that
    // would not be cheaper costs one pass over b.
    let mut n_active = 0;
    for kb in (0..full).step_by(4) {
        let (_, w, keep_v) = block(kb);
        left_out = _mm256_add_pd(left_out, _mm256_andnot_pd(keep_v, w));
        n_active += _mm256_movemask_pd(keep_v).count_ones() as usize;
    }
    let mut tail = 0.0;
    for k in full..n_states {
        let (w, keep) = weighted(k);
        n_active += keep as usize;
        tail += if keep { 0.0 } else { w };
    }
    if !sparse_is_cheaper(n_active, n_states) {
        return false;
    }
    // Then the active states in order, without a branch on the data: each 4-state block's
    // mask picks its row of PACK_4 (the kept offsets, packed low), which is stored whole and
    // the write position advanced by the mask's popcount.
    let mut n = 0;
    for kb in (0..full).step_by(4) {
        let bits = _mm256_movemask_pd(block(kb).2) as usize;
        // SAFETY: the store writes active[n..n + 4] with n <= kb, so within kb + 4 <= n_states
        // <= active.len().
        unsafe {
            let offsets = _mm_loadu_si128(PACK_4[bits].as_ptr() as *const __m128i);
            let idx = _mm_add_epi32(offsets, _mm_set1_epi32(kb as i32));
            _mm_storeu_si128(active.as_mut_ptr().add(n) as *mut __m128i, idx);
        }
        n += bits.count_ones() as usize;
    }
    for k in full..n_states {
        active[n] = k as u32;
        n += weighted(k).1 as usize;
    }
    debug_assert_eq!(n, n_active);
    let active = &active[..n_active];
    // SAFETY: every active j < n_states, the lengths asserted.
    unsafe { message_blocks_all_avx2(pi_t, b, m, n_active, |j| active[j] as usize, n_pad, n_cols) };
    // The left-out states' own terms: m(k) += π_k(k) b(k) where k was not kept (adding 0
    // elsewhere, which leaves those entries as they are).
    for kb in (0..full).step_by(4) {
        let (v, _, keep_v) = block(kb);
        // SAFETY: kb + 4 <= n_states <= m.len() and diag.len().
        unsafe {
            let own = _mm256_andnot_pd(keep_v, v);
            let mk = _mm256_fmadd_pd(
                own,
                _mm256_loadu_pd(dp.add(kb)),
                _mm256_loadu_pd(m.as_ptr().add(kb)),
            );
            _mm256_storeu_pd(m.as_mut_ptr().add(kb), mk);
        }
    }
    for k in full..n_states {
        if !weighted(k).1 {
            m[k] = weights.diag[k].mul_add(b[k], m[k]);
        }
    }
    let mut lanes = [0.0f64; 4];
    // SAFETY: lanes holds 4 values.
    unsafe { _mm256_storeu_pd(lanes.as_mut_ptr(), left_out) };
    sparse_is_exact(m, n_states, lanes.iter().sum::<f64>() + tail)
}

/// G blocks of LANES states starting at `kb`, the sum over j split S ways so G·S independent
/// FMA chains hide the FMA latency.
#[inline(always)]
fn message_tile<const G: usize, const S: usize, const FMA: bool>(
    pi_t: &[f64],
    b: &[f64],
    m: &mut [f64],
    count: usize,
    idx: impl Fn(usize) -> usize,
    n_pad: usize,
    kb: usize,
) {
    debug_assert!(kb + G * LANES <= n_pad);
    let (pp, bp) = (pi_t.as_ptr(), b.as_ptr());
    let mut acc = [[[0.0f64; LANES]; G]; S];
    let mut j = 0;
    while j + S <= count {
        for s in 0..S {
            let i = idx(j + s);
            debug_assert!((i + 1) * n_pad <= pi_t.len() && i < b.len());
            // SAFETY: idx(j) is below the row count the caller asserted for pi_t and b, and
            // kb + G·LANES <= n_pad.
            let (bj, row) = unsafe { (*bp.add(i), pp.add(i * n_pad + kb)) };
            for g in 0..G {
                // SAFETY: as above.
                let p =
                    unsafe { std::ptr::read_unaligned(row.add(g * LANES) as *const [f64; LANES]) };
                for l in 0..LANES {
                    acc[s][g][l] = fmadd::<FMA>(p[l], bj, acc[s][g][l]);
                }
            }
        }
        j += S;
    }
    while j < count {
        let i = idx(j);
        debug_assert!((i + 1) * n_pad <= pi_t.len() && i < b.len());
        // SAFETY: as above.
        let (bj, row) = unsafe { (*bp.add(i), pp.add(i * n_pad + kb)) };
        for g in 0..G {
            // SAFETY: as above.
            let p = unsafe { std::ptr::read_unaligned(row.add(g * LANES) as *const [f64; LANES]) };
            for l in 0..LANES {
                acc[0][g][l] = fmadd::<FMA>(p[l], bj, acc[0][g][l]);
            }
        }
        j += 1;
    }
    for g in 0..G {
        for l in 0..LANES {
            let mut sum = acc[0][g][l];
            for s in 1..S {
                sum += acc[s][g][l];
            }
            m[kb + g * LANES + l] = sum;
        }
    }
}

/// Draws z_{1:T} after [`backward`] and returns ln p(y_{1:T} | π, π₀, θ).
/// `pi` is row-major n_pad × n_pad (π_j(k) at `j * n_pad + k`), `pi0` the initial distribution
/// and `ln_pi0` its logarithm (L entries): when every state the first frame could take has an
/// initial probability that underflowed to 0 (a Dirichlet draw of ln π₀ = −800, say), the first
/// draw is made in log space instead.
#[allow(clippy::too_many_arguments)]
pub fn sample_forward<R: Rng + ?Sized>(
    pi: &[f64],
    pi0: &[f64],
    ln_pi0: &[f64],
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
    assert!(pi.len() >= n_states * n_pad && pi0.len() >= n_pad && ws.b.len() >= n_frames * n_pad);
    for (t, zt) in z.iter_mut().enumerate() {
        // Whole padded rows (padding carries zero mass) so the total vectorises lane-wise.
        let row = &ws.b[t * n_pad..(t + 1) * n_pad];
        let weights = if t == 0 {
            &pi0[..n_pad]
        } else {
            &pi[prev * n_pad..(prev + 1) * n_pad]
        };
        let mut lanes = [0.0f64; LANES];
        for (wc, rc) in weights.chunks_exact(LANES).zip(row.chunks_exact(LANES)) {
            for l in 0..LANES {
                lanes[l] += wc[l] * rc[l];
            }
        }
        let total: f64 = lanes.iter().sum();
        if t == 0 {
            if !(total > 0.0 && total.is_finite()) {
                let (pick, ln_total) = first_draw_in_log_space(&ln_pi0[..n_states], row, rng);
                ln_lik += ln_total;
                *zt = pick as u32;
                prev = pick;
                continue;
            }
            ln_lik += total.ln();
        }
        let u = rng.random::<f64>() * total;
        // The interval [0, total) is laid out with the previous state's mass first (by far the
        // likeliest outcome under a sticky π), then the others in order: an exact draw that
        // usually needs no scan.
        let stay = if t > 0 {
            weights[prev] * row[prev]
        } else {
            0.0
        };
        let pick = if u < stay {
            prev
        } else {
            let mut acc = stay;
            let mut pick = usize::MAX;
            for k in 0..n_states {
                if k == prev {
                    continue;
                }
                acc += weights[k] * row[k];
                if u < acc {
                    pick = k;
                    break;
                }
            }
            if pick == usize::MAX {
                // Floating-point slack left u ≥ acc: take the last state with mass.
                pick = (0..n_states)
                    .rev()
                    .find(|&k| weights[k] * row[k] > 0.0)
                    .unwrap_or(n_states - 1);
            }
            pick
        };
        *zt = pick as u32;
        prev = pick;
    }
    debug_assert_eq!(n_frames, z.len());
    ln_lik
}

/// The first frame's draw from ln π₀(k) + ln b_1(k) when π₀ ⊙ b_1 underflowed; returns the
/// state and ln Σ_k π₀(k) b_1(k).
#[cold]
#[inline(never)]
fn first_draw_in_log_space<R: Rng + ?Sized>(
    ln_pi0: &[f64],
    row: &[f64],
    rng: &mut R,
) -> (usize, f64) {
    let w = |k: usize| {
        if row[k] > 0.0 {
            ln_pi0[k] + row[k].ln()
        } else {
            f64::NEG_INFINITY
        }
    };
    let max = (0..ln_pi0.len()).map(w).fold(f64::NEG_INFINITY, f64::max);
    if max == f64::NEG_INFINITY {
        // No state can emit the first frame at all: a degenerate model, reported through ln p.
        return (0, f64::NEG_INFINITY);
    }
    let sum: f64 = (0..ln_pi0.len()).map(|k| (w(k) - max).exp()).sum();
    let u = rng.random::<f64>() * sum;
    let mut acc = 0.0;
    let mut pick = 0;
    for k in 0..ln_pi0.len() {
        let p = (w(k) - max).exp();
        if p > 0.0 {
            pick = k;
        }
        acc += p;
        if u < acc {
            break;
        }
    }
    (pick, max + sum.ln())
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
        let states = Gaussian::scalars(&[(0.0, 1.0), (1.5, 0.5), (-1.0, 2.0)]);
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

    /// Checks the forward draws and ln p(y) after [`backward`] against exact enumeration of
    /// every path of `t` emitting frames: `ln_e(k, s)` is frame s's emission under state k,
    /// `table(simd)` the same states in a table, `data` the frames (with the table's lags first).
    fn check_against_enumeration(
        pi: &[f64],
        pi0: &[f64],
        data: &[f64],
        d: usize,
        t: usize,
        ln_e: impl Fn(usize, usize) -> f64,
        table: impl Fn(Simd) -> EmissionTable,
    ) {
        let l = pi0.len();
        let mut probs = vec![0.0; l.pow(t as u32)];
        for (idx, p) in probs.iter_mut().enumerate() {
            let mut z = vec![0usize; t];
            let mut r = idx;
            for zt in z.iter_mut() {
                *zt = r % l;
                r /= l;
            }
            let mut lp = pi0[z[0]].ln() + ln_e(z[0], 0);
            for s in 1..t {
                lp += pi[z[s - 1] * l + z[s]].ln() + ln_e(z[s], s);
            }
            *p = lp.exp();
        }
        let evidence: f64 = probs.iter().sum();
        for simd in Simd::all_available() {
            let table = table(simd);
            let (a, at) = pad(pi, l);
            let mut p0 = pi0.to_vec();
            p0.resize(padded(l), 0.0);
            let ln_p0: Vec<f64> = pi0.iter().map(|p| p.ln()).collect();
            let mut ws = MessageWorkspace::default();
            let mut rng = seeded(1);
            let n = 200_000;
            let mut counts = vec![0u32; probs.len()];
            let mut marg = vec![vec![0u32; l]; t];
            let mut z = vec![0u32; t];
            let ln_scale = backward(&table, &at, data, d, &mut ws);
            let mut ln_lik = 0.0;
            for _ in 0..n {
                ln_lik = sample_forward(
                    &a,
                    &p0,
                    &ln_p0,
                    ln_scale,
                    l,
                    padded(l),
                    &ws,
                    &mut z,
                    &mut rng,
                );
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
    fn forward_samples_match_exact_enumeration_and_the_likelihood() {
        let (states, pi, pi0, data) = tiny();
        check_against_enumeration(
            &pi,
            &pi0,
            &data,
            1,
            data.len(),
            |k, s| states[k].ln_pdf(&[data[s]]),
            |simd| {
                let mut table = EmissionTable::new(1, 3).with_simd(simd);
                for (k, g) in states.iter().enumerate() {
                    table.set_state(k, g);
                }
                table
            },
        );
    }

    #[test]
    fn forward_samples_match_exact_enumeration_with_autoregressive_states() {
        // Three VAR(2) states of two channels; 8 frames, the first 2 conditioned on, so 6
        // emitting frames (3^6 paths; the AVX-512 kernel takes four of them in one block).
        use crate::model::mniw::{ArState, regressor_into, regressor_len};
        let (d, r) = (2usize, 2usize);
        let p = regressor_len(d, r);
        let coef = [
            [0.9, 0.0, 0.5, -0.3, 0.0, 0.2, 0.1, 0.6, 0.0, -0.5],
            [-0.2, 0.4, 1.0, 0.0, 0.3, 0.1, -0.6, 0.2, 0.9, 0.4],
            [0.0, 0.0, 0.1, 0.1, 1.5, 0.5, 0.0, -0.7, 0.2, -1.0],
        ];
        let covs = [[0.3, 0.1, 0.4], [0.8, -0.2, 0.5], [0.2, 0.05, 0.9]];
        let states: Vec<ArState> = (0..3)
            .map(|k| {
                let a = DMatrix::from_row_slice(d, p, &coef[k]);
                let c = covs[k];
                let cov = DMatrix::from_row_slice(2, 2, &[c[0], c[1], c[1], c[2]]);
                ArState::new(a, cov, k).unwrap()
            })
            .collect();
        let data = [
            0.2, -0.1, 0.5, 0.3, 0.9, 0.2, 0.4, -0.6, -0.3, 0.1, 1.1, 0.7, 0.0, -0.2, 0.6, 0.4,
        ];
        let pi = vec![0.7, 0.2, 0.1, 0.15, 0.8, 0.05, 0.3, 0.3, 0.4];
        let pi0 = vec![0.5, 0.3, 0.2];
        let ln_e = |k: usize, s: usize| {
            let mut x = vec![0.0; p];
            regressor_into(&data, d, r, s + r, &mut x);
            states[k].ln_pdf(&data[(s + r) * d..(s + r + 1) * d], &x)
        };
        check_against_enumeration(&pi, &pi0, &data, d, 6, ln_e, |simd| {
            let mut table = EmissionTable::with_lags(d, r, 3).with_simd(simd);
            for (k, s) in states.iter().enumerate() {
                table.set_ar_state(k, s);
            }
            table
        });
    }

    /// L states, 8 of them near the data (a sticky 8-state chain) and the rest far from it, as
    /// after a sampler's burn-in; transitions with entries spread over 1e-60..1 and the
    /// diagonal heavy, like Dirichlet draws with small concentrations.
    fn wide_problem(simd: Simd, l: usize, n_frames: usize) -> (EmissionTable, Vec<f64>, Vec<f64>) {
        use rand::RngExt;
        let d = 6;
        let chain = crate::synth::sticky_gaussian_hmm(7, n_frames, 8, d, 0.95, 5.0);
        let mut rng = seeded(3);
        let mut table = EmissionTable::new(d, l).with_simd(simd);
        for k in 0..l {
            let spread = if k < 8 { 4.0 } else { 40.0 };
            let mean = DVector::from_fn(d, |_, _| rng.random_range(-spread..spread));
            let var = if k < 8 { 1.0 } else { 0.3 };
            table.set_state(
                k,
                &Gaussian::new(mean, DMatrix::identity(d, d) * var, k).unwrap(),
            );
        }
        let mut pi = vec![0.0; l * l];
        for j in 0..l {
            let row = &mut pi[j * l..(j + 1) * l];
            for (k, v) in row.iter_mut().enumerate() {
                *v = if j == k {
                    50.0
                } else {
                    10f64.powf(-60.0 * rng.random::<f64>().powi(2))
                };
            }
            let total: f64 = row.iter().sum();
            row.iter_mut().for_each(|v| *v /= total);
        }
        (table, pi, chain.data)
    }

    /// Rows 0..n_frames of two backward passes agree to 1e-10 relative in their first `states`
    /// entries.
    fn assert_rows_agree(
        a: &MessageWorkspace,
        b: &MessageWorkspace,
        n_frames: usize,
        states: usize,
        n_pad: usize,
        what: &str,
    ) {
        for t in 0..n_frames {
            let (x, y) = (a.row(t, n_pad), b.row(t, n_pad));
            for k in 0..states {
                assert!(
                    (x[k] - y[k]).abs() <= 1e-10 * y[k].abs(),
                    "{what}, frame {t}, state {k}: {} vs {}",
                    x[k],
                    y[k]
                );
            }
        }
    }

    #[test]
    fn every_kernel_set_gives_the_same_backward_rows() {
        // L = 9, 20, 50 leave a 4-lane block of padding states only, which the AVX2 kernels
        // skip; L = 13 does not. Every state is near the data, so every entry counts.
        let _flush = FlushSubnormals::new();
        for l in [9, 13, 20, 50] {
            let n_pad = padded(l);
            let passes: Vec<(Simd, f64, MessageWorkspace)> = Simd::all_available()
                .into_iter()
                .map(|simd| {
                    let (mut table, pi, data) = wide_problem(simd, l, 1000);
                    let mut rng = seeded(5);
                    for k in 0..l {
                        let mean = DVector::from_fn(6, |_, _| rng.random_range(-4.0..4.0));
                        let var = rng.random_range(0.5..2.0);
                        let g = Gaussian::new(mean, DMatrix::identity(6, 6) * var, k).unwrap();
                        table.set_state(k, &g);
                    }
                    let (_, at) = pad(&pi, l);
                    let mut ws = MessageWorkspace {
                        dense_only: true,
                        ..MessageWorkspace::default()
                    };
                    let ln_c = backward(&table, &at, &data, 6, &mut ws);
                    (simd, ln_c, ws)
                })
                .collect();
            let (_, ln_ref, reference) = &passes[0];
            for (simd, ln_c, ws) in &passes[1..] {
                assert!(
                    (ln_c - ln_ref).abs() < 1e-9,
                    "{simd:?}, L = {l}: {ln_c} vs {ln_ref}"
                );
                assert_rows_agree(
                    ws,
                    reference,
                    1000,
                    n_pad,
                    n_pad,
                    &format!("{simd:?}, L = {l}"),
                );
            }
        }
    }

    #[test]
    fn sparse_message_steps_agree_with_dense_ones() {
        let _flush = FlushSubnormals::new();
        for (simd, l) in Simd::all_available()
            .into_iter()
            .flat_map(|simd| [(simd, 20), (simd, 50)])
        {
            let (table, pi, data) = wide_problem(simd, l, 3000);
            let (_, at) = pad(&pi, l);
            let n_pad = padded(l);
            let mut sparse = MessageWorkspace::default();
            let ln_sparse = backward(&table, &at, &data, 6, &mut sparse);
            let mut dense = MessageWorkspace {
                dense_only: true,
                ..MessageWorkspace::default()
            };
            let ln_dense = backward(&table, &at, &data, 6, &mut dense);
            let (n_sparse, n_dense) = sparse.message_steps();
            assert_eq!(n_sparse + n_dense, 2999);
            if simd != Simd::Avx512 && l >= SPARSE_MIN_STATES {
                assert!(
                    n_sparse > 2000,
                    "{simd:?}, L = {l}: {n_sparse} sparse steps of 2999"
                );
            } else {
                assert_eq!(n_sparse, 0, "{simd:?}, L = {l}");
            }
            assert_eq!(dense.message_steps(), (0, 2999));
            assert!(
                (ln_sparse - ln_dense).abs() < 1e-9,
                "{ln_sparse} vs {ln_dense}"
            );
            assert_rows_agree(
                &sparse,
                &dense,
                3000,
                l,
                n_pad,
                &format!("{simd:?}, L = {l}"),
            );
        }
    }

    /// The sparse step of every kernel set on one hand-made row: (whether it was kept, m).
    fn sparse_steps(
        pi_t: &[f64],
        b: &[f64],
        n_states: usize,
        floor: f64,
    ) -> Vec<(Simd, bool, Vec<f64>)> {
        let n_pad = padded(n_states);
        let (mut col_max, mut diag) = (vec![0.0; n_pad], vec![0.0; n_pad]);
        sparse_weights(pi_t, n_states, n_pad, &mut col_max, &mut diag);
        let w = SparseWeights {
            col_max: &col_max,
            diag: &diag,
        };
        [Simd::Portable, Simd::Avx2Fma]
            .into_iter()
            .filter(|s| s.available())
            .map(|simd| {
                let (mut m, mut active) = (vec![f64::NAN; n_pad], vec![0u32; n_pad]);
                let (pt, bb, mm, aa) = (pi_t, b, &mut m[..], &mut active[..]);
                let kept = match simd {
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: the CPU reports this kernel set (filtered above).
                    Simd::Avx2Fma => unsafe {
                        let n_cols = n_states.div_ceil(4) * 4;
                        message_step_sparse_avx2(pt, bb, mm, aa, w, n_states, n_pad, n_cols, floor)
                    },
                    _ => message_step_sparse::<false>(pt, bb, mm, aa, w, n_states, n_pad, floor),
                };
                (simd, kept, m)
            })
            .collect()
    }

    /// Every kernel set's sparse step at a floor of 1 is kept and within 1e-14 of the dense sum.
    fn assert_sparse_step_kept_and_dense(pi_t: &[f64], b: &[f64], l: usize) {
        let n_pad = padded(l);
        let dense: Vec<f64> = (0..l)
            .map(|k| (0..l).map(|j| pi_t[j * n_pad + k] * b[j]).sum())
            .collect();
        for (simd, kept, m) in sparse_steps(pi_t, b, l, 1.0) {
            assert!(kept, "{simd:?}");
            for k in 0..l {
                assert!(
                    (m[k] - dense[k]).abs() <= 1e-14 * dense[k],
                    "{simd:?} {k}: {} vs {}",
                    m[k],
                    dense[k]
                );
            }
        }
    }

    #[test]
    fn a_sparse_step_keeps_the_own_term_of_a_state_it_leaves_out() {
        // States 4-7 are reached from the others with probability 1e-30, so they are left out
        // (P_j b(j) = 1e-33), but each keeps half its own mass: m(k) = 0.5 b(k) + 0.5, and
        // without its own term m(k) would be 0.5, 1e-3 off.
        let (l, n_pad) = (8, padded(8));
        let b: Vec<f64> = (0..n_pad).map(|j| if j < 4 { 1.0 } else { 1e-3 }).collect();
        let mut pi_t = vec![0.0; l * n_pad];
        for j in 0..l {
            for k in 0..l {
                // pi_t[j][k] = π_k(j).
                pi_t[j * n_pad + k] = match (k < 4, j < 4) {
                    (true, true) => 0.25,
                    (false, true) => 0.125,
                    (false, false) if j == k => 0.5,
                    _ => 1e-30,
                };
            }
        }
        assert_sparse_step_kept_and_dense(&pi_t, &b, l);
    }

    #[test]
    fn a_sparse_step_is_kept_only_when_no_entry_can_move_beyond_the_tolerance() {
        // Five states carry the row, fifteen are 1e-30 of it and left out at a floor of 1.
        let (l, n_pad) = (20, padded(20));
        let b: Vec<f64> = (0..n_pad)
            .map(|j| {
                if j < 5 {
                    1.0
                } else if j < l {
                    1e-30
                } else {
                    0.0
                }
            })
            .collect();
        let mut pi_t = vec![0.0; l * n_pad];
        for j in 0..l {
            for k in 0..l {
                pi_t[j * n_pad + k] = 1.0 / l as f64;
            }
        }
        assert_sparse_step_kept_and_dense(&pi_t, &b, l);
        // State 0 now goes only to a left-out state: its entry would be 0 instead of 1e-30.
        for j in 0..l {
            pi_t[j * n_pad] = if j == 10 { 1.0 } else { 0.0 };
        }
        for (simd, kept, _) in sparse_steps(&pi_t, &b, l, 1.0) {
            assert!(!kept, "{simd:?}");
        }
        // A NaN entry is never left out silently.
        let mut nan = b.clone();
        nan[7] = f64::NAN;
        for (simd, kept, _) in sparse_steps(&pi_t, &nan, l, 1.0) {
            assert!(!kept, "{simd:?}");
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
        let ln_p0 = [0.5f64.ln(); 2];
        let ln_lik = sample_forward(
            &a,
            &p0,
            &ln_p0,
            ln_scale,
            2,
            padded(2),
            &ws,
            &mut z,
            &mut seeded(3),
        );
        assert!(ln_lik.is_finite(), "{ln_lik}");
        assert!(z[..200].iter().all(|&s| s == 0) && z[200..].iter().all(|&s| s == 1));
        let expect = 0.5f64.ln() + 1e-300f64.ln() + 400.0 * states[0].ln_pdf(&[0.0]);
        assert!(
            (ln_lik - expect).abs() < 1e-6 * expect.abs(),
            "{ln_lik} vs {expect}"
        );
    }

    #[test]
    fn a_first_frame_whose_likely_states_have_underflowed_initial_mass_is_drawn_in_log_space() {
        // π₀ = (1, e^-800): the second entry is 0 in f64, its logarithm is not. The first frame
        // sits on state 1 (state 0's density there underflows): z_1 must be 1, not a fallback,
        // and ln p(y) must be finite and exact.
        let g = |m: f64| {
            Gaussian::new(
                DVector::from_vec(vec![m]),
                DMatrix::from_element(1, 1, 1e-4),
                0,
            )
            .unwrap()
        };
        let states = [g(0.0), g(10.0), g(-10.0)];
        let pi = vec![0.98, 0.01, 0.01, 0.01, 0.98, 0.01, 0.01, 0.01, 0.98];
        let (a, at) = pad(&pi, 3);
        let mut table = EmissionTable::new(1, 3);
        for (k, s) in states.iter().enumerate() {
            table.set_state(k, s);
        }
        let data = [10.0, 10.0, 10.0, 0.0];
        let mut ws = MessageWorkspace::default();
        let _flush = FlushSubnormals::new();
        let ln_scale = backward(&table, &at, &data, 1, &mut ws);
        let ln_p0 = [0.0, -800.0, -f64::INFINITY];
        let mut p0: Vec<f64> = ln_p0.iter().map(|v: &f64| v.exp()).collect();
        assert_eq!(p0[1], 0.0);
        p0.resize(padded(3), 0.0);
        let mut z = vec![0u32; 4];
        let ln_lik = sample_forward(
            &a,
            &p0,
            &ln_p0,
            ln_scale,
            3,
            padded(3),
            &ws,
            &mut z,
            &mut seeded(1),
        );
        assert_eq!(z, vec![1, 1, 1, 0]);
        let expect = -800.0
            + 3.0 * states[1].ln_pdf(&[10.0])
            + 2.0 * 0.98f64.ln()
            + 0.01f64.ln()
            + states[0].ln_pdf(&[0.0]);
        assert!(
            (ln_lik - expect).abs() < 1e-6 * expect.abs(),
            "{ln_lik} vs {expect}"
        );
    }

    /// One model of the left-out bound: the full model's pass, and the pass over states
    /// 0..kept with the rest left out (scalar Gaussian states `params`, π row-major L × L).
    /// Returns whether the kept pass's bound held, and the most the left-out states add,
    /// relative, in the full model to any kept state's message entry m_{t−1}(k) or to the
    /// first frame's total.
    fn left_out_case(
        params: &[(f64, f64)],
        data: &[f64],
        pi: &[f64],
        pi0: &[f64],
        kept: usize,
    ) -> (bool, f64) {
        let (l, t_len) = (params.len(), data.len());
        let states = Gaussian::scalars(params);
        let mut full = EmissionTable::new(1, l);
        for (k, g) in states.iter().enumerate() {
            full.set_state(k, g);
        }
        // The full model's rows.
        let (a, at) = pad(pi, l);
        let p = padded(l);
        let mut ws = MessageWorkspace {
            dense_only: true,
            ..Default::default()
        };
        backward(&full, &at, data, 1, &mut ws);
        // The kept states' model and the left-out states' terms.
        let keep: Vec<u32> = (0..kept as u32).collect();
        let mut table = EmissionTable::new(1, 1);
        full.gather_into(&keep, &mut table);
        let peaks = full.peaks();
        let weight = |j: usize| {
            let from_kept = (0..kept).map(|k| pi[k * l + j]).fold(pi0[j], f64::max);
            from_kept.ln() + peaks[j]
        };
        let ln_mass = crate::model::baum_welch::ln_sum_exp((kept..l).map(weight));
        let ln_peak = (kept..l)
            .map(|j| peaks[j])
            .fold(f64::NEG_INFINITY, f64::max);
        let sub: Vec<f64> = (0..kept)
            .flat_map(|j| (0..kept).map(move |k| (j, k)))
            .map(|(j, k)| pi[j * l + k])
            .collect();
        let (_, sub_t) = pad(&sub, kept);
        let mut cws = MessageWorkspace::default();
        cws.set_left_out(Some(LeftOut { ln_mass, ln_peak }));
        backward(&table, &sub_t, data, 1, &mut cws);
        let mut init = pi0[..kept].to_vec();
        init.resize(padded(kept), 0.0);
        let slack = cws.slack(&init, padded(kept));
        // What the left-out states add, relative, in the full model: to m_{t-1}(k) for
        // every kept k, and to the first frame's total.
        let mut worst = 0.0f64;
        for t in 0..t_len {
            let row = ws.row(t, p);
            let sources: Vec<&[f64]> = if t == 0 {
                vec![pi0]
            } else {
                (0..kept).map(|k| &a[k * p..k * p + l]).collect()
            };
            for w in sources {
                let part = |r: std::ops::Range<usize>| -> f64 { r.map(|j| w[j] * row[j]).sum() };
                let (inside, outside) = (part(0..kept), part(kept..l));
                worst = worst.max(outside / inside);
            }
        }
        (ln_mass <= slack, worst)
    }

    #[test]
    fn the_bounds_log_tolerance_is_that_of_the_sparse_steps() {
        assert_eq!(LN_TOLERANCE, SPARSE_TOLERANCE.ln());
    }

    /// The bound on left-out states ([`Slack`]) against the full model's own rows: on random
    /// models with three states in use and three whose inflow is anywhere from 1e-120 to 1e-3,
    /// whenever a pass over the kept states says its bound holds, what the left-out states add
    /// to every kept message entry and to the first frame's draw (computed from the full
    /// model's pass) is within the tolerance; and both outcomes occur, including passes whose
    /// left-out states would have mattered, which the bound must refuse.
    #[test]
    fn a_pass_without_left_out_states_holds_only_when_they_could_not_matter() {
        use rand::RngExt;
        let (l, kept, t_len) = (6usize, 3usize, 40usize);
        let mut rng = seeded(11);
        let (mut held, mut refused, mut mattered) = (0, 0, 0);
        for case in 0..600 {
            let hard = case % 2 == 0;
            // Kept states 0..3 near the data, left-out ones anywhere, some right on it.
            let params: Vec<(f64, f64)> = (0..l)
                .map(|k| {
                    if k < kept && !hard {
                        (k as f64 * 2.0, rng.random_range(0.3..1.5))
                    } else if k < kept {
                        // Two broad states on the data (their log-densities well below 0) and
                        // one far from it (the smallest message entries are its).
                        if k == kept - 1 {
                            (30.0, 0.5)
                        } else {
                            let decades = rng.random_range(-1.0..3.0);
                            (k as f64 * 2.0, (decades * std::f64::consts::LN_10).exp())
                        }
                    } else {
                        // In every other case left-out states on the data and tight (their
                        // rows near their peaks, far above the kept states'), else anywhere.
                        if !hard {
                            return (rng.random_range(-6.0..10.0), rng.random_range(0.05..2.0));
                        }
                        let near = rng.random_range(0..kept - 1) as f64 * 2.0;
                        let mean = near;
                        (
                            mean,
                            (rng.random_range(-2.5..0.3) * std::f64::consts::LN_10).exp(),
                        )
                    }
                })
                .collect();
            let visited = if hard { kept - 1 } else { kept };
            let data: Vec<f64> = (0..t_len)
                .map(|t| {
                    // Hard cases' frames sit on the left-out states' means (the bound's peaks
                    // are then their rows' values).
                    let noise = if hard {
                        0.0
                    } else {
                        rng.random_range(-0.3..0.3)
                    };
                    (t / 10 % visited) as f64 * 2.0 + noise
                })
                .collect();
            let mut pi = vec![0.0; l * l];
            let mut pi0 = vec![0.0; l];
            let decade = std::f64::consts::LN_10;
            let ln_in: Vec<f64> = (0..l)
                .map(|_| rng.random_range(-120.0..-3.0) * decade)
                .collect();
            for j in 0..l {
                let row = &mut pi[j * l..(j + 1) * l];
                for (k, r) in row.iter_mut().enumerate() {
                    *r = if k == j {
                        0.9
                    } else if k >= kept {
                        ln_in[k].exp() * rng.random_range(0.1..1.0)
                    } else {
                        // Transitions among the kept states from likely to astronomically
                        // rare (so their messages' smallest entries range as widely), or not.
                        if hard {
                            (rng.random_range(-30.0..-1.0) * decade).exp()
                        } else {
                            0.05
                        }
                    };
                }
                let sum: f64 = row.iter().sum();
                row.iter_mut().for_each(|r| *r /= sum);
                pi0[j] = if j < kept {
                    1.0
                } else {
                    ln_in[j].exp() * rng.random_range(0.1..1.0)
                };
            }
            let s0: f64 = pi0.iter().sum();
            pi0.iter_mut().for_each(|p| *p /= s0);
            let (holds, worst) = left_out_case(&params, &data, &pi, &pi0, kept);
            assert!(worst.is_finite(), "case {case}: {worst}");
            if holds {
                held += 1;
                assert!(
                    worst <= SPARSE_TOLERANCE,
                    "case {case}: the bound held but the left-out states add {worst:e}"
                );
            } else {
                refused += 1;
            }
            if worst > SPARSE_TOLERANCE {
                mattered += 1;
            }
        }
        assert!(
            held >= 40 && refused >= 40 && mattered >= 40,
            "{held} {refused} {mattered}"
        );
    }

    /// The same check on models where the bound is tight, so that every term of it counts:
    /// both frames sit on the left-out state's mean (its row entry is its peak), the one kept
    /// state B with frames elsewhere has the smallest message entry, m_0(B) = π_B(A) = ε (far
    /// below the row's largest entry), A is broad (the rows' largest log-density well below 0)
    /// and the left-out state's inflow P sweeps from 1e-60 to 1e-10. A bound that compared with
    /// the row's largest entry instead of the message's smallest, or dropped the row's largest
    /// log-density, holds for inflows that move m_0(B) by far more than the tolerance.
    #[test]
    fn a_tight_left_out_bound_holds_exactly_up_to_the_tolerance() {
        // A broad on the data, B far from it, C (left out) tight on it.
        let params = [(0.0, 1e6), (1e4, 1.0), (0.0, 100.0)];
        let data = [0.0, 0.0];
        let (mut held, mut mattered) = (0, 0);
        for eps in [1e-20, 1e-8] {
            for step in 0..=200 {
                let inflow = 10f64.powf(-60.0 + 0.25 * step as f64);
                let pi = [
                    0.9,
                    0.1 - inflow,
                    inflow,
                    eps,
                    1.0 - eps - inflow,
                    inflow,
                    0.05,
                    0.05,
                    0.9,
                ];
                let pi0 = [0.999, 0.001 - inflow, inflow];
                let (holds, worst) = left_out_case(&params, &data, &pi, &pi0, 2);
                if holds {
                    held += 1;
                    assert!(
                        worst <= SPARSE_TOLERANCE,
                        "ε {eps:e}, inflow {inflow:e}: the bound held but the left-out state adds {worst:e}"
                    );
                }
                if worst > SPARSE_TOLERANCE {
                    mattered += 1;
                }
            }
        }
        // The bound is tight: it holds up to within a few nats of the tolerance.
        assert!(held >= 2 * 60 && mattered >= 2 * 60, "{held} {mattered}");
    }
}
