//! Emission log-likelihoods of one frame under every state, in one pass.
//!
//! A Gaussian state: ln N(y; μ_k, Σ_k) = c_k − ½ ‖W_k y − b_k‖², with W_k = L_k⁻¹ (L_k the
//! cached Cholesky factor of Σ_k), b_k = W_k μ_k and c_k = −½ (D ln 2π + ln|Σ_k|). An
//! autoregressive state of lag order r ([`super::mniw`]) explains y_t from the r frames before
//! it, u = [y_{t−r}; …; y_{t−1}] (stored just before y_t, so the frame's whole input is one
//! contiguous slice [u; y_t]): ln N(y_t; A_k [u; 1], Σ_k) = c_k − ½ ‖W_k y_t − B_k u − b_k‖²
//! with B_k = W_k A_k's lag columns and b_k = W_k times its constant column: the Gaussian row
//! plus one dense D × rD product per state. The table stores W, B and b state-innermost
//! (`[entry][state]`, states padded to a multiple of [`LANES`]) so the inner loops run over
//! states and vectorise; the x86-64 build dispatches at run time to AVX2+FMA or AVX-512
//! versions of the same loops. Nothing is allocated per frame.

use super::aligned::AlignedVec;
use super::mniw::ArState;
use super::niw::{Gaussian, LN_2PI};

/// States are padded to a multiple of this (one AVX-512 vector, two AVX2 vectors of f64).
pub const LANES: usize = 8;

/// Which kernels the CPU runs (decided once).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Simd {
    /// Portable loops (SSE2 on x86-64); the default, which every CPU runs.
    #[default]
    Portable,
    /// AVX2 with fused multiply-add.
    Avx2Fma,
    /// AVX-512F (with FMA).
    Avx512,
}

impl Simd {
    /// The best available on this CPU.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Simd::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Simd::Avx2Fma;
            }
        }
        Simd::Portable
    }
}

impl Simd {
    /// Whether this CPU runs these kernels.
    pub fn available(self) -> bool {
        match self {
            Simd::Portable => true,
            Simd::Avx2Fma => Simd::detect() != Simd::Portable,
            Simd::Avx512 => Simd::detect() == Simd::Avx512,
        }
    }

    /// Every kernel set this CPU runs (tests compare them).
    pub fn all_available() -> Vec<Simd> {
        [Simd::Portable, Simd::Avx2Fma, Simd::Avx512]
            .into_iter()
            .filter(|s| s.available())
            .collect()
    }
}

/// Pads a state count to the lane width.
pub fn padded(n_states: usize) -> usize {
    n_states.div_ceil(LANES) * LANES
}

/// Per-state whitening factors for all states, state-innermost.
#[derive(Debug, Clone)]
pub struct EmissionTable {
    n_dims: usize,
    /// r D, the values of the previous frames a row reads (0 for Gaussian states).
    n_lag: usize,
    n_states: usize,
    n_pad: usize,
    /// Packed lower triangle of W_k: entry (i, j), j ≤ i, at i(i+1)/2 + j, times n_pad.
    w: AlignedVec,
    /// B_k = W_k A_k (lag columns): entry (i, j) at i·rD + j, times n_pad.
    a: AlignedVec,
    /// b_k = W_k μ_k (or W_k times A_k's constant column): `[i][state]`.
    b: AlignedVec,
    /// c_k = −½ (D ln 2π + ln|Σ_k|).
    c: AlignedVec,
    /// The emission weight w: the rows are w ln p(y | θ_k), stored as √w W_k, √w b_k, √w B_k and
    /// w c_k, so every kernel computes them unchanged.
    weight: f64,
    simd: Simd,
}

/// A table's arrays as the kernels read them.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Rows<'a> {
    /// D.
    pub d: usize,
    /// r D (0 for Gaussian states).
    pub lag: usize,
    /// States padded to the lane width.
    pub n_pad: usize,
    /// The states rounded up to a multiple of 4: the columns the AVX2 kernels compute (the
    /// 4-lane blocks beyond them hold only padding states).
    pub n_cols4: usize,
    /// W, packed lower triangles.
    pub w: &'a [f64],
    /// B, D × rD per state.
    pub a: &'a [f64],
    /// b.
    pub b: &'a [f64],
    /// c.
    pub c: &'a [f64],
}

impl<'a> Rows<'a> {
    /// Every length the kernels index within, checked once per call.
    #[inline(always)]
    fn check(&self, frames: usize, input: usize, out: usize) {
        let (d, n_pad) = (self.d, self.n_pad);
        assert!(
            self.w.len() >= d * (d + 1) / 2 * n_pad
                && self.a.len() >= d * self.lag * n_pad
                && self.b.len() >= d * n_pad
                && self.c.len() >= n_pad
        );
        assert!(input >= self.lag + frames * d && out >= frames * n_pad);
        assert!(n_pad.is_multiple_of(LANES));
    }
}

impl EmissionTable {
    /// A table for L Gaussian states of dimension D (all states zero until set).
    pub fn new(n_dims: usize, n_states: usize) -> Self {
        Self::with_lags(n_dims, 0, n_states)
    }

    /// A table for L states of dimension D that read `lags` previous frames (0: Gaussian
    /// states, else autoregressive states of that order).
    pub fn with_lags(n_dims: usize, lags: usize, n_states: usize) -> Self {
        let n_pad = padded(n_states);
        let n_lag = n_dims * lags;
        Self {
            n_dims,
            n_lag,
            n_states,
            n_pad,
            w: AlignedVec::zeros(n_dims * (n_dims + 1) / 2 * n_pad),
            a: AlignedVec::zeros(n_dims * n_lag * n_pad),
            b: AlignedVec::zeros(n_dims * n_pad),
            // Padding states have zero density (ln = −∞), so whole padded rows can be processed.
            c: {
                let mut c = AlignedVec::zeros(n_pad);
                c[n_states..].fill(f64::NEG_INFINITY);
                c
            },
            weight: 1.0,
            simd: Simd::detect(),
        }
    }

    /// Makes the rows tempered densities w ln p(y | θ_k) (w in (0, 1]); every state must be set
    /// again afterwards.
    pub fn set_weight(&mut self, weight: f64) {
        assert!(
            weight > 0.0 && weight <= 1.0,
            "an emission weight in (0, 1]"
        );
        self.weight = weight;
    }

    /// w, the power of the densities the rows hold.
    pub fn weight(&self) -> f64 {
        self.weight
    }

    /// Forces a kernel choice (tests compare them); one the CPU lacks falls back to portable.
    pub fn with_simd(mut self, simd: Simd) -> Self {
        self.simd = if simd.available() {
            simd
        } else {
            Simd::Portable
        };
        self
    }

    /// L.
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// L padded to the lane width.
    pub fn n_pad(&self) -> usize {
        self.n_pad
    }

    /// r, the previous frames a row reads.
    pub fn lags(&self) -> usize {
        self.n_lag / self.n_dims.max(1)
    }

    /// Refreshes Gaussian state k's factors from its cached Cholesky factor.
    pub fn set_state(&mut self, k: usize, g: &Gaussian) {
        debug_assert_eq!(self.n_lag, 0, "a Gaussian state in an autoregressive table");
        let w = whitening(&g.chol) * self.weight.sqrt();
        let bvec = &w * &g.mean;
        self.set_factors(k, &w, &bvec, g.ln_det);
    }

    /// Refreshes autoregressive state k's factors (its lag order must be the table's).
    pub fn set_ar_state(&mut self, k: usize, s: &ArState) {
        let (d, lag, n_pad) = (self.n_dims, self.n_lag, self.n_pad);
        assert_eq!(s.a.shape(), (d, lag + 1), "A_k's shape is D x (rD + 1)");
        let w = whitening(&s.chol) * self.weight.sqrt();
        let wa = &w * &s.a;
        for i in 0..d {
            for j in 0..lag {
                self.a[(i * lag + j) * n_pad + k] = wa[(i, j)];
            }
        }
        let bvec = wa.column(lag).into_owned();
        self.set_factors(k, &w, &bvec, s.ln_det);
    }

    fn set_factors(
        &mut self,
        k: usize,
        w: &nalgebra::DMatrix<f64>,
        bvec: &nalgebra::DVector<f64>,
        ln_det: f64,
    ) {
        let (d, n_pad) = (self.n_dims, self.n_pad);
        for i in 0..d {
            for j in 0..=i {
                self.w[(i * (i + 1) / 2 + j) * n_pad + k] = w[(i, j)];
            }
            self.b[i * n_pad + k] = bvec[i];
        }
        self.c[k] = -0.5 * self.weight * (d as f64 * LN_2PI + ln_det);
    }

    /// The emission log-likelihood of one frame under every state into `out[..n_pad]`
    /// (padding entries are −∞). `input` is the frame's whole input: the r previous frames
    /// then the frame, (r + 1) D values (just the frame for Gaussian states).
    #[inline]
    pub fn ln_lik_row(&self, input: &[f64], out: &mut [f64]) {
        debug_assert_eq!(input.len(), self.n_lag + self.n_dims);
        let rows = self.rows();
        match self.simd {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: Avx512 is only selected when the CPU reports avx512f and fma.
            Simd::Avx512 => unsafe { ln_lik_row_avx512_intrinsics(rows, input, out) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: Avx2Fma is only selected when the CPU reports avx2 and fma.
            Simd::Avx2Fma => unsafe { ln_lik_row_avx2(rows, input, out) },
            _ => ln_lik_row_kernel::<false>(rows, input, out),
        }
    }

    /// This table's states `keep` (in that order) as the states of `out`, which is remade when
    /// it is not a table of `keep.len()` states of this table's dimension, lag order and
    /// weight. Every factor is copied, so `out`'s rows are this table's columns `keep`.
    pub fn gather_into(&self, keep: &[u32], out: &mut EmissionTable) {
        let k = keep.len();
        if out.n_states != k
            || out.n_dims != self.n_dims
            || out.n_lag != self.n_lag
            || out.weight != self.weight
        {
            *out = EmissionTable::with_lags(self.n_dims, self.lags(), k);
            out.weight = self.weight;
        }
        out.simd = self.simd;
        let (n_pad, out_pad) = (self.n_pad, out.n_pad);
        let gather = |src: &[f64], dst: &mut [f64]| {
            for (s, d) in src.chunks_exact(n_pad).zip(dst.chunks_exact_mut(out_pad)) {
                for (d, &j) in d.iter_mut().zip(keep) {
                    *d = s[j as usize];
                }
            }
        };
        gather(&self.w, &mut out.w);
        gather(&self.a, &mut out.a);
        gather(&self.b, &mut out.b);
        gather(&self.c, &mut out.c);
    }

    /// c_k = −½ w (D ln 2π + ln|Σ_k|) for every state: the largest value state k's row entry
    /// takes (at a whitened residual of zero), padding states −∞.
    pub fn peaks(&self) -> &[f64] {
        &self.c[..self.n_pad]
    }

    /// The arrays, for fused kernels.
    pub(crate) fn rows(&self) -> Rows<'_> {
        Rows {
            d: self.n_dims,
            lag: self.n_lag,
            n_pad: self.n_pad,
            n_cols4: self.n_states.div_ceil(4) * 4,
            w: &self.w,
            a: &self.a,
            b: &self.b,
            c: &self.c,
        }
    }

    /// The kernel in use.
    pub fn simd(&self) -> Simd {
        self.simd
    }
}

/// W = L⁻¹ by forward substitution, column by column.
fn whitening(chol: &nalgebra::DMatrix<f64>) -> nalgebra::DMatrix<f64> {
    let d = chol.nrows();
    chol.solve_lower_triangular(&nalgebra::DMatrix::identity(d, d))
        .expect("a Cholesky factor has a positive diagonal")
}

#[inline(always)]
pub(crate) fn fmadd<const FMA: bool>(a: f64, b: f64, c: f64) -> f64 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// Loads four lanes at `p + offset` (caller guarantees bounds).
#[inline(always)]
unsafe fn load4(p: *const f64, offset: usize) -> [f64; LANES] {
    // SAFETY: the caller checked that offset + LANES <= the slice's length.
    unsafe { std::ptr::read_unaligned(p.add(offset) as *const [f64; LANES]) }
}

/// One frame's row: `input` holds the r D lag values then the frame's D values.
#[inline(always)]
pub(crate) fn ln_lik_row_kernel<const FMA: bool>(t: Rows<'_>, input: &[f64], out: &mut [f64]) {
    // Bounds are checked once here; the loops below index within them.
    t.check(1, input.len(), out.len());
    let Rows {
        d,
        lag,
        n_pad,
        w,
        a,
        b,
        c,
        ..
    } = t;
    let (wp, ap, bp, xp) = (w.as_ptr(), a.as_ptr(), b.as_ptr(), input.as_ptr());
    // SAFETY: lag + d <= input.len() was checked.
    let yp = unsafe { xp.add(lag) };
    for kb in (0..n_pad).step_by(LANES) {
        let mut sq = [0.0f64; LANES];
        let mut tri = 0;
        for i in 0..d {
            // r = b_k + B_k u − W_k y, whose squared norm equals that of W_k y − B_k u − b_k.
            // SAFETY: i < d and kb + LANES <= n_pad, within the checked lengths.
            let mut acc = unsafe { load4(bp, i * n_pad + kb) };
            for j in 0..lag {
                // SAFETY: i·lag + j < d·lag and j < lag, within the checked lengths.
                let (av, xj) = unsafe { (load4(ap, (i * lag + j) * n_pad + kb), *xp.add(j)) };
                for l in 0..LANES {
                    acc[l] = fmadd::<FMA>(av[l], xj, acc[l]);
                }
            }
            for j in 0..=i {
                // SAFETY: tri + j < d(d+1)/2 and j < d, within the checked lengths.
                let (wv, yj) = unsafe { (load4(wp, (tri + j) * n_pad + kb), -*yp.add(j)) };
                for l in 0..LANES {
                    acc[l] = fmadd::<FMA>(wv[l], yj, acc[l]);
                }
            }
            tri += i + 1;
            for l in 0..LANES {
                sq[l] = fmadd::<FMA>(acc[l], acc[l], sq[l]);
            }
        }
        let (o, cc) = (&mut out[kb..kb + LANES], &c[kb..kb + LANES]);
        for l in 0..LANES {
            o[l] = fmadd::<FMA>(-0.5, sq[l], cc[l]);
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn ln_lik_row_avx2(t: Rows<'_>, input: &[f64], out: &mut [f64]) {
    ln_lik_row_kernel::<true>(t, input, out)
}

/// The AVX-512 emission row with explicit intrinsics: pairs of 8-state blocks share each
/// broadcast input value; W and B walk by one row of `n_pad` per entry.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
#[inline]
pub(crate) unsafe fn ln_lik_row_avx512_intrinsics(t: Rows<'_>, input: &[f64], out: &mut [f64]) {
    use std::arch::x86_64::*;
    t.check(1, input.len(), out.len());
    let Rows {
        d,
        lag,
        n_pad,
        w,
        a,
        b,
        c,
        ..
    } = t;
    let (wp, ap, bp, cp, xp, op) = (
        w.as_ptr(),
        a.as_ptr(),
        b.as_ptr(),
        c.as_ptr(),
        input.as_ptr(),
        out.as_mut_ptr(),
    );
    let n_blocks = n_pad / 8;
    let half = _mm512_set1_pd(-0.5);
    // SAFETY (whole body): entry e of W is read at e·n_pad + kb (+8) < d(d+1)/2·n_pad, of B at
    // e·n_pad + kb (+8) < d·lag·n_pad, b at i·n_pad + kb (+8), c and out at kb (+8) < n_pad, the
    // input at j < lag + d: all within the checked lengths.
    unsafe {
        let yp = xp.add(lag);
        let mut blk = 0;
        while blk + 2 <= n_blocks {
            let kb = blk * 8;
            let (mut sq0, mut sq1) = (_mm512_setzero_pd(), _mm512_setzero_pd());
            let mut wq = wp.add(kb);
            let mut aq = ap.add(kb);
            for i in 0..d {
                let mut a0 = _mm512_loadu_pd(bp.add(i * n_pad + kb));
                let mut a1 = _mm512_loadu_pd(bp.add(i * n_pad + kb + 8));
                for j in 0..lag {
                    let xj = _mm512_set1_pd(*xp.add(j));
                    a0 = _mm512_fmadd_pd(_mm512_loadu_pd(aq), xj, a0);
                    a1 = _mm512_fmadd_pd(_mm512_loadu_pd(aq.add(8)), xj, a1);
                    aq = aq.add(n_pad);
                }
                for j in 0..=i {
                    let yj = _mm512_set1_pd(*yp.add(j));
                    a0 = _mm512_fnmadd_pd(_mm512_loadu_pd(wq), yj, a0);
                    a1 = _mm512_fnmadd_pd(_mm512_loadu_pd(wq.add(8)), yj, a1);
                    wq = wq.add(n_pad);
                }
                sq0 = _mm512_fmadd_pd(a0, a0, sq0);
                sq1 = _mm512_fmadd_pd(a1, a1, sq1);
            }
            _mm512_storeu_pd(
                op.add(kb),
                _mm512_fmadd_pd(half, sq0, _mm512_loadu_pd(cp.add(kb))),
            );
            _mm512_storeu_pd(
                op.add(kb + 8),
                _mm512_fmadd_pd(half, sq1, _mm512_loadu_pd(cp.add(kb + 8))),
            );
            blk += 2;
        }
        if blk < n_blocks {
            let kb = blk * 8;
            let mut sq0 = _mm512_setzero_pd();
            let mut wq = wp.add(kb);
            let mut aq = ap.add(kb);
            for i in 0..d {
                let mut a0 = _mm512_loadu_pd(bp.add(i * n_pad + kb));
                for j in 0..lag {
                    a0 = _mm512_fmadd_pd(_mm512_loadu_pd(aq), _mm512_set1_pd(*xp.add(j)), a0);
                    aq = aq.add(n_pad);
                }
                for j in 0..=i {
                    a0 = _mm512_fnmadd_pd(_mm512_loadu_pd(wq), _mm512_set1_pd(*yp.add(j)), a0);
                    wq = wq.add(n_pad);
                }
                sq0 = _mm512_fmadd_pd(a0, a0, sq0);
            }
            _mm512_storeu_pd(
                op.add(kb),
                _mm512_fmadd_pd(half, sq0, _mm512_loadu_pd(cp.add(kb))),
            );
        }
    }
}

/// The emission rows of `n_frames` consecutive frames (a multiple of 4) with AVX-512, four
/// frames at a time: each W and B entry is loaded once and used by four frames' FMA chains.
/// `inputs` is the frames' inputs overlapped as stored: the r frames before the first, then
/// the frames ((r + n_frames) D values); frame f's row goes to
/// `out[f * n_pad..(f + 1) * n_pad]`. The loop runs lane group by lane group, so one group's
/// W and B entries (D(D + 1)/2 + rD² lines, 23 KB at D = 12, r = 2) stay in L1 while every
/// frame of the block reads them; frame by frame over all groups would stream the whole table
/// (164 KB at L = 50) from L2 for every four frames.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
#[inline]
pub(crate) unsafe fn ln_lik_rows_block_avx512(
    t: Rows<'_>,
    inputs: &[f64],
    out: &mut [f64],
    n_frames: usize,
) {
    assert!(n_frames.is_multiple_of(4));
    t.check(n_frames, inputs.len(), out.len());
    let (xp, op) = (inputs.as_ptr(), out.as_mut_ptr());
    // Gaussian rows of small D have their loops unrolled at compile time (0: any D and lag).
    // SAFETY: the lengths were checked above; each arm's D is t.d and its lag 0.
    unsafe {
        match (t.lag, t.d) {
            (0, 1) => groups::<1>(t, xp, op, n_frames),
            (0, 2) => groups::<2>(t, xp, op, n_frames),
            (0, 3) => groups::<3>(t, xp, op, n_frames),
            (0, 4) => groups::<4>(t, xp, op, n_frames),
            (0, 5) => groups::<5>(t, xp, op, n_frames),
            (0, 6) => groups::<6>(t, xp, op, n_frames),
            (0, 7) => groups::<7>(t, xp, op, n_frames),
            (0, 8) => groups::<8>(t, xp, op, n_frames),
            _ => groups::<0>(t, xp, op, n_frames),
        }
    }
}

/// Every lane group and block of four frames of [`ln_lik_rows_block_avx512`] (which checked
/// the lengths): by [`rows4_gauss_avx512`] for Gaussian states of dimension `D` > 0, else by
/// [`rows4_group_avx512`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
#[inline]
unsafe fn groups<const D: usize>(t: Rows<'_>, xp: *const f64, op: *mut f64, n_frames: usize) {
    for kb in (0..t.n_pad).step_by(8) {
        for f in (0..n_frames).step_by(4) {
            // SAFETY: frames f..f + 4 lie within the checked n_frames, so their inputs start at
            // f·D and their rows at f·n_pad within the checked lengths; kb + 8 <= n_pad.
            unsafe {
                let (x, o) = (xp.add(f * t.d), op.add(f * t.n_pad));
                if D == 0 {
                    rows4_group_avx512(t, x, o, kb)
                } else {
                    rows4_gauss_avx512::<D>(t, x, o, kb)
                }
            };
        }
    }
}

/// [`rows4_group_avx512`] for Gaussian states (no lag values) of dimension `D`, known at
/// compile time so the triangle's loops unroll; the same FMAs in the same order.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
#[inline]
unsafe fn rows4_gauss_avx512<const D: usize>(t: Rows<'_>, xp: *const f64, op: *mut f64, kb: usize) {
    use std::arch::x86_64::*;
    debug_assert!(t.d == D && t.lag == 0);
    let Rows { n_pad, w, b, c, .. } = t;
    let (wp, bp, cp) = (w.as_ptr(), b.as_ptr(), c.as_ptr());
    // SAFETY (whole body): W entry e is read at e·n_pad + kb < D(D+1)/2·n_pad, b at i·n_pad +
    // kb, c at kb (the table's lengths, checked by the caller), frame f's input at f·D + j <
    // 4D and its row at f·n_pad + kb (the caller's contract).
    unsafe {
        let mut sq = [_mm512_setzero_pd(); 4];
        let mut e = 0;
        for i in 0..D {
            let mut acc = [_mm512_loadu_pd(bp.add(i * n_pad + kb)); 4];
            for j in 0..=i {
                let wv = _mm512_loadu_pd(wp.add((e + j) * n_pad + kb));
                for (f, a) in acc.iter_mut().enumerate() {
                    *a = _mm512_fnmadd_pd(wv, _mm512_set1_pd(*xp.add(f * D + j)), *a);
                }
            }
            e += i + 1;
            for (s, a) in sq.iter_mut().zip(acc) {
                *s = _mm512_fmadd_pd(a, a, *s);
            }
        }
        let (half, cv) = (_mm512_set1_pd(-0.5), _mm512_loadu_pd(cp.add(kb)));
        for (f, s) in sq.into_iter().enumerate() {
            _mm512_storeu_pd(op.add(f * n_pad + kb), _mm512_fmadd_pd(half, s, cv));
        }
    }
}

/// Lane group `kb` (8 states) of four consecutive frames' rows: `xp` points at the first
/// frame's input ((r + 4) D values readable), `op` at its row (4 rows of n_pad writable).
/// The sum over the lag values runs in two halves (even and odd j), so eight FMA chains are
/// in flight instead of four.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
#[inline]
unsafe fn rows4_group_avx512(t: Rows<'_>, xp: *const f64, op: *mut f64, kb: usize) {
    use std::arch::x86_64::*;
    let Rows {
        d,
        lag,
        n_pad,
        w,
        a,
        b,
        c,
        ..
    } = t;
    let (wp, ap, bp, cp) = (w.as_ptr(), a.as_ptr(), b.as_ptr(), c.as_ptr());
    // acc[f] ± v · x[f][j] for the four frames' inputs x[f].
    #[inline(always)]
    unsafe fn fma4<const NEG: bool>(
        v: __m512d,
        x: &[*const f64; 4],
        j: usize,
        acc: &mut [__m512d; 4],
    ) {
        for (a, xf) in acc.iter_mut().zip(x) {
            // SAFETY: the caller passes j within every frame's input, and is itself an
            // avx512f function this one is inlined into.
            unsafe {
                let xj = _mm512_set1_pd(*xf.add(j));
                *a = if NEG {
                    _mm512_fnmadd_pd(v, xj, *a)
                } else {
                    _mm512_fmadd_pd(v, xj, *a)
                };
            }
        }
    }
    // SAFETY (whole body): W entry e is read at e·n_pad + kb < d(d+1)/2·n_pad, B entry e at
    // e·n_pad + kb < d·lag·n_pad, b at i·n_pad + kb, c at kb (the table's lengths, checked by
    // the callers), frame f's input at f·d + j < 3d + lag + d and its row at f·n_pad + kb
    // (the caller's contract).
    unsafe {
        let xs = [xp, xp.add(d), xp.add(2 * d), xp.add(3 * d)];
        let ys = xs.map(|x| x.add(lag));
        let mut sq = [_mm512_setzero_pd(); 4];
        let mut wq = wp.add(kb);
        let mut aq = ap.add(kb);
        for i in 0..d {
            let mut acc = [_mm512_loadu_pd(bp.add(i * n_pad + kb)); 4];
            let mut odd = [_mm512_setzero_pd(); 4];
            let mut j = 0;
            while j + 2 <= lag {
                fma4::<false>(_mm512_loadu_pd(aq), &xs, j, &mut acc);
                fma4::<false>(_mm512_loadu_pd(aq.add(n_pad)), &xs, j + 1, &mut odd);
                aq = aq.add(2 * n_pad);
                j += 2;
            }
            if j < lag {
                fma4::<false>(_mm512_loadu_pd(aq), &xs, j, &mut acc);
                aq = aq.add(n_pad);
            }
            if lag > 1 {
                for (a, o) in acc.iter_mut().zip(odd) {
                    *a = _mm512_add_pd(*a, o);
                }
            }
            for j in 0..=i {
                fma4::<true>(_mm512_loadu_pd(wq), &ys, j, &mut acc);
                wq = wq.add(n_pad);
            }
            for (s, a) in sq.iter_mut().zip(acc) {
                *s = _mm512_fmadd_pd(a, a, *s);
            }
        }
        let (half, cv) = (_mm512_set1_pd(-0.5), _mm512_loadu_pd(cp.add(kb)));
        for (f, s) in sq.into_iter().enumerate() {
            _mm512_storeu_pd(op.add(f * n_pad + kb), _mm512_fmadd_pd(half, s, cv));
        }
    }
}

/// Four consecutive frames' emission rows with AVX2 (`n_frames` a multiple of 4), two lane
/// groups (4 states each) at a time: [`ln_lik_rows_block_avx512`] with 4-lane blocks, one
/// kernel for every shape ([`rows_avx2`]), whose Gaussian rows of D <= 8 have D fixed at
/// compile time.
/// Only the lane groups up to [`Rows::n_cols4`] are computed; the rest of each row, padding
/// states only, is set to −∞.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub(crate) unsafe fn ln_lik_rows_block_avx2(
    t: Rows<'_>,
    inputs: &[f64],
    out: &mut [f64],
    n_frames: usize,
) {
    assert!(n_frames.is_multiple_of(4));
    t.check(n_frames, inputs.len(), out.len());
    let (xp, op) = (inputs.as_ptr(), out.as_mut_ptr());
    // SAFETY: the lengths were checked above; each arm's D is t.d and its lag 0.
    unsafe {
        match (t.lag, t.d) {
            (0, 1) => groups_avx2::<1>(t, xp, op, n_frames),
            (0, 2) => groups_avx2::<2>(t, xp, op, n_frames),
            (0, 3) => groups_avx2::<3>(t, xp, op, n_frames),
            (0, 4) => groups_avx2::<4>(t, xp, op, n_frames),
            (0, 5) => groups_avx2::<5>(t, xp, op, n_frames),
            (0, 6) => groups_avx2::<6>(t, xp, op, n_frames),
            (0, 7) => groups_avx2::<7>(t, xp, op, n_frames),
            (0, 8) => groups_avx2::<8>(t, xp, op, n_frames),
            _ => groups_avx2::<0>(t, xp, op, n_frames),
        }
    }
    // The blocks of padding states only are not computed: their value is known.
    if t.n_cols4 < t.n_pad {
        for row in out[..n_frames * t.n_pad].chunks_exact_mut(t.n_pad) {
            row[t.n_cols4..].fill(f64::NEG_INFINITY);
        }
    }
}

/// Every 4-state lane group and block of four frames of [`ln_lik_rows_block_avx2`] (which
/// checked the lengths): the lane groups in pairs, the odd one alone ([`rows_avx2`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn groups_avx2<const D: usize>(t: Rows<'_>, xp: *const f64, op: *mut f64, n_frames: usize) {
    let mut kb = 0;
    while kb + 8 <= t.n_cols4 {
        for f in (0..n_frames).step_by(4) {
            // SAFETY: frames f..f + 4 lie within the checked n_frames, so their inputs start at
            // f·d and their rows at f·n_pad within the checked lengths; kb + 8 <= n_pad.
            unsafe { rows_avx2::<D, 2>(t, xp.add(f * t.d), op.add(f * t.n_pad), kb) };
        }
        kb += 8;
    }
    if kb < t.n_cols4 {
        for f in (0..n_frames).step_by(4) {
            // SAFETY: as above, with kb + 4 <= n_pad.
            unsafe { rows_avx2::<D, 1>(t, xp.add(f * t.d), op.add(f * t.n_pad), kb) };
        }
    }
}

/// `G` 4-state lane groups from `kb` (G = 1 or 2) of four consecutive frames' rows (`xp`: the
/// first frame's input, (r + 4) d values readable; `op`: its row, 4 rows of n_pad writable).
/// `D` > 0: Gaussian states of that dimension (t.d == D, no lags), so the loops unroll; 0: any
/// d and lag. Each frame's FMAs are those of [`ln_lik_row_kernel`] in the same order, except
/// that with one group the sum over the lag values runs in two halves, so that eight FMA
/// chains are in flight, as the two FMA pipes need; two groups have eight chains anyway, and
/// share each input broadcast, which made the autoregressive sweeps 1.1-1.15x faster (the
/// Gaussian rows, unrolled, time alike; three groups spill their accumulators and were slower).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn rows_avx2<const D: usize, const G: usize>(
    t: Rows<'_>,
    xp: *const f64,
    op: *mut f64,
    kb: usize,
) {
    use std::arch::x86_64::*;
    let (d, lag) = if D > 0 { (D, 0) } else { (t.d, t.lag) };
    debug_assert!(D == 0 || (t.d == D && t.lag == 0));
    let Rows {
        n_pad, w, a, b, c, ..
    } = t;
    let (wp, ap, bp, cp) = (w.as_ptr(), a.as_ptr(), b.as_ptr(), c.as_ptr());
    // acc[g][f] ± v[g] · x[f][j] for the groups' table entries v and the frames' inputs x.
    #[inline(always)]
    unsafe fn fma_groups<const NEG: bool, const G: usize>(
        v: [__m256d; G],
        x: &[*const f64; 4],
        j: usize,
        acc: &mut [[__m256d; 4]; G],
    ) {
        for (f, xf) in x.iter().enumerate() {
            // SAFETY: the caller passes j within every frame's input, and is itself an avx2
            // function this one is inlined into.
            unsafe {
                let xj = _mm256_set1_pd(*xf.add(j));
                for (acc, v) in acc.iter_mut().zip(v) {
                    acc[f] = if NEG {
                        _mm256_fnmadd_pd(v, xj, acc[f])
                    } else {
                        _mm256_fmadd_pd(v, xj, acc[f])
                    };
                }
            }
        }
    }
    // SAFETY (whole body): W entry e is read at e·n_pad + kb + 4g < d(d+1)/2·n_pad, B entry e
    // at e·n_pad + kb + 4g < d·lag·n_pad, b at i·n_pad + kb + 4g, c at kb + 4g (the table's
    // lengths, checked by the callers, with kb + 4G <= n_pad), frame f's input at
    // f·d + j < 3d + lag + d and its row at f·n_pad + kb + 4g (the caller's contract).
    unsafe {
        let xs = [xp, xp.add(d), xp.add(2 * d), xp.add(3 * d)];
        let ys = xs.map(|x| x.add(lag));
        let lanes =
            |p: *const f64| std::array::from_fn::<_, G, _>(|g| _mm256_loadu_pd(p.add(4 * g)));
        let mut sq = [[_mm256_setzero_pd(); 4]; G];
        let mut wq = wp.add(kb);
        let mut aq = ap.add(kb);
        for i in 0..d {
            let mut acc = lanes(bp.add(i * n_pad + kb)).map(|v| [v; 4]);
            if lag > 0 && G == 1 {
                let mut odd = [[_mm256_setzero_pd(); 4]; G];
                let mut j = 0;
                while j + 2 <= lag {
                    fma_groups::<false, G>(lanes(aq), &xs, j, &mut acc);
                    fma_groups::<false, G>(lanes(aq.add(n_pad)), &xs, j + 1, &mut odd);
                    aq = aq.add(2 * n_pad);
                    j += 2;
                }
                if j < lag {
                    fma_groups::<false, G>(lanes(aq), &xs, j, &mut acc);
                    aq = aq.add(n_pad);
                }
                for (acc, odd) in acc.iter_mut().zip(odd) {
                    for (a, o) in acc.iter_mut().zip(odd) {
                        *a = _mm256_add_pd(*a, o);
                    }
                }
            } else {
                for j in 0..lag {
                    fma_groups::<false, G>(lanes(aq), &xs, j, &mut acc);
                    aq = aq.add(n_pad);
                }
            }
            for j in 0..=i {
                fma_groups::<true, G>(lanes(wq), &ys, j, &mut acc);
                wq = wq.add(n_pad);
            }
            for (sq, acc) in sq.iter_mut().zip(acc) {
                for (s, a) in sq.iter_mut().zip(acc) {
                    *s = _mm256_fmadd_pd(a, a, *s);
                }
            }
        }
        let half = _mm256_set1_pd(-0.5);
        for (g, sq) in sq.into_iter().enumerate() {
            let cv = _mm256_loadu_pd(cp.add(kb + 4 * g));
            for (f, s) in sq.into_iter().enumerate() {
                _mm256_storeu_pd(op.add(f * n_pad + kb + 4 * g), _mm256_fmadd_pd(half, s, cv));
            }
        }
    }
}

/// exp(x) for x ≤ 709 as straight-line arithmetic (so loops over it vectorise): Cody–Waite
/// reduction x = n ln2 + r, |r| ≤ ln2/2, a degree-11 Taylor polynomial (truncation error
/// below 7e-15 relative) evaluated by Estrin's scheme, and 2ⁿ built from its bits. Below −708
/// it returns 0.
#[inline(always)]
pub fn fast_exp(x: f64) -> f64 {
    fast_exp_impl::<false>(x)
}

#[inline(always)]
pub(crate) fn fast_exp_impl<const FMA: bool>(x: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    const LN2_HI: f64 = 6.931_471_803_691_238e-1;
    const LN2_LO: f64 = 1.908_214_929_270_588e-10;
    const SHIFT: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52: adding it rounds to an integer.
    let xc = x.clamp(-708.0, 709.0);
    let t = fmadd::<FMA>(xc, LOG2E, SHIFT);
    let n = t - SHIFT;
    let r = fmadd::<FMA>(-n, LN2_LO, fmadd::<FMA>(-n, LN2_HI, xc));
    // Estrin: p(r) = Σ r^k / k!, k = 0..11, in pairs.
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let p01 = fmadd::<FMA>(r, 1.0, 1.0);
    let p23 = fmadd::<FMA>(r, 1.0 / 6.0, 0.5);
    let p45 = fmadd::<FMA>(r, 1.0 / 120.0, 1.0 / 24.0);
    let p67 = fmadd::<FMA>(r, 1.0 / 5_040.0, 1.0 / 720.0);
    let p89 = fmadd::<FMA>(r, 1.0 / 362_880.0, 1.0 / 40_320.0);
    let p1011 = fmadd::<FMA>(r, 1.0 / 39_916_800.0, 1.0 / 3_628_800.0);
    let p03 = fmadd::<FMA>(p23, r2, p01);
    let p47 = fmadd::<FMA>(p67, r2, p45);
    let p811 = fmadd::<FMA>(p1011, r2, p89);
    let p07 = fmadd::<FMA>(p47, r4, p03);
    let p = fmadd::<FMA>(p811, r8, p07);
    // The low 12 bits of t's representation hold n (two's complement): 2^n has exponent n + 1023.
    let scale = f64::from_bits(t.to_bits().wrapping_add(1023) << 52);
    let e = p * scale;
    if x < -708.0 { 0.0 } else { e }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::seeded;
    use nalgebra::{DMatrix, DVector};
    use rand::RngExt;

    #[test]
    fn fast_exp_matches_std_to_1e14_relative() {
        let mut rng = seeded(4);
        for i in 0..200_000 {
            let x = if i < 1000 {
                -708.0 + i as f64 * 1.417
            } else {
                rng.random_range(-708.0..709.0)
            };
            let (a, b) = (fast_exp(x), x.exp());
            assert!(((a - b) / b).abs() < 1e-14, "exp({x}) = {a}, std {b}");
            // The fused-multiply-add form the SIMD backward kernels inline.
            let f = fast_exp_impl::<true>(x);
            assert!(((f - b) / b).abs() < 1e-14, "fma exp({x}) = {f}, std {b}");
        }
        assert_eq!(fast_exp(-709.0), 0.0);
        assert_eq!(fast_exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(fast_exp(0.0), 1.0);
    }

    #[test]
    fn autoregressive_rows_match_each_state_density_with_every_kernel() {
        use crate::model::mniw::{ArState, regressor_into, regressor_len};
        let mut rng = seeded(7);
        for (d, r, l) in [(3, 1, 5), (4, 2, 17), (1, 3, 9)] {
            let p = regressor_len(d, r);
            let states: Vec<ArState> = (0..l)
                .map(|k| {
                    let a = DMatrix::from_fn(d, p, |_, _| rng.random_range(-1.0..1.0));
                    let m = DMatrix::from_fn(d, d, |_, _| rng.random_range(-1.0..1.0));
                    let cov = &m * m.transpose() + DMatrix::identity(d, d) * 0.1;
                    ArState::new(a, cov, k).unwrap()
                })
                .collect();
            let frames: Vec<f64> = (0..(r + 30) * d)
                .map(|_| rng.random_range(-2.0..2.0))
                .collect();
            let mut x = vec![0.0; p];
            // Tempered tables hold w ln p: weight 0.3 checks the folding of √w and w.
            for (simd, weight) in Simd::all_available()
                .into_iter()
                .flat_map(|s| [(s, 1.0), (s, 0.3)])
            {
                let mut table = EmissionTable::with_lags(d, r, l).with_simd(simd);
                table.set_weight(weight);
                assert_eq!(table.lags(), r);
                for (k, s) in states.iter().enumerate() {
                    table.set_ar_state(k, s);
                }
                let mut out = vec![0.0; table.n_pad()];
                for t in r..r + 30 {
                    table.ln_lik_row(&frames[(t - r) * d..(t + 1) * d], &mut out);
                    regressor_into(&frames, d, r, t, &mut x);
                    for (k, s) in states.iter().enumerate() {
                        let want = weight * s.ln_pdf(&frames[t * d..(t + 1) * d], &x);
                        assert!(
                            (out[k] - want).abs() < 1e-9 * (1.0 + want.abs()),
                            "{simd:?} d {d} r {r} state {k}: {} vs {want}",
                            out[k]
                        );
                    }
                    assert!(out[l..].iter().all(|&v| v == f64::NEG_INFINITY));
                }
            }
        }
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_block_of_frames_equals_single_rows() {
        use crate::model::mniw::{ArState, regressor_len};
        let mut rng = seeded(8);
        // Lane groups 1, 2, 3 and 7 (blocks of 3 + 3 + 1), AR tables and Gaussian ones of
        // every dimension with an unrolled kernel (1-8) and one beyond (9).
        let gaussian = [
            (1, 3),
            (2, 9),
            (3, 4),
            (4, 12),
            (5, 30),
            (6, 20),
            (7, 8),
            (8, 11),
            (9, 8),
        ];
        let cases = [(3, 1, 5), (4, 2, 17), (12, 2, 50)]
            .into_iter()
            .chain(gaussian.map(|(d, l)| (d, 0, l)));
        let sets = [Simd::Avx512, Simd::Avx2Fma]
            .into_iter()
            .filter(|s| s.available())
            .collect::<Vec<_>>();
        for (simd, (d, r, l)) in sets
            .iter()
            .flat_map(|&s| cases.clone().map(move |c| (s, c)))
        {
            let mut table = EmissionTable::with_lags(d, r, l).with_simd(simd);
            table.set_weight(0.7);
            for k in 0..l {
                let m = DMatrix::from_fn(d, d, |_, _| rng.random_range(-1.0..1.0));
                let cov = &m * m.transpose() + DMatrix::identity(d, d) * 0.1;
                if r == 0 {
                    let mean = DVector::from_fn(d, |_, _| rng.random_range(-2.0..2.0));
                    table.set_state(k, &Gaussian::new(mean, cov, k).unwrap());
                } else {
                    let a = DMatrix::from_fn(d, regressor_len(d, r), |_, _| {
                        rng.random_range(-1.0..1.0)
                    });
                    table.set_ar_state(k, &ArState::new(a, cov, k).unwrap());
                }
            }
            let n_frames = 12;
            let inputs: Vec<f64> = (0..(r + n_frames) * d)
                .map(|_| rng.random_range(-2.0..2.0))
                .collect();
            let n_pad = table.n_pad();
            let mut block = vec![0.0; n_frames * n_pad];
            // SAFETY: the CPU has the kernel set (filtered above).
            unsafe {
                if simd == Simd::Avx512 {
                    ln_lik_rows_block_avx512(table.rows(), &inputs, &mut block, n_frames)
                } else {
                    ln_lik_rows_block_avx2(table.rows(), &inputs, &mut block, n_frames)
                }
            };
            let mut one = vec![0.0; n_pad];
            for f in 0..n_frames {
                table.ln_lik_row(&inputs[f * d..(f + r + 1) * d], &mut one);
                for k in 0..n_pad {
                    let (x, y) = (block[f * n_pad + k], one[k]);
                    assert!(
                        x == y || (x - y).abs() < 1e-12 * (1.0 + y.abs()),
                        "{simd:?} d {d} r {r} l {l} frame {f} state {k}: {x} vs {y}"
                    );
                }
            }
        }
    }

    #[test]
    fn table_rows_match_each_state_density_tempered_or_not_with_every_kernel() {
        let mut rng = seeded(6);
        let (d, l) = (5, 7);
        let mut states = Vec::new();
        for k in 0..l {
            let a = DMatrix::from_fn(d, d, |_, _| rng.random_range(-1.0..1.0));
            let cov = &a * a.transpose() + DMatrix::identity(d, d) * 0.1;
            let mean = DVector::from_fn(d, |_, _| rng.random_range(-3.0..3.0));
            states.push(Gaussian::new(mean, cov, k).unwrap());
        }
        for (simd, weight) in Simd::all_available()
            .into_iter()
            .flat_map(|s| [(s, 1.0), (s, 0.3)])
        {
            let mut table = EmissionTable::new(d, l).with_simd(simd);
            table.set_weight(weight);
            for (k, g) in states.iter().enumerate() {
                table.set_state(k, g);
            }
            let mut out = vec![0.0; table.n_pad()];
            for _ in 0..50 {
                let y: Vec<f64> = (0..d).map(|_| rng.random_range(-4.0..4.0)).collect();
                table.ln_lik_row(&y, &mut out);
                for (k, g) in states.iter().enumerate() {
                    let want = weight * g.ln_pdf(&y);
                    assert!(
                        (out[k] - want).abs() < 1e-9 * (1.0 + want.abs()),
                        "{simd:?} weight {weight} state {k}"
                    );
                }
            }
        }
    }
}
