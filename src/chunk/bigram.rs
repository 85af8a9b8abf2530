//! A bigram word code (`[chunker] objective = "bigram"`): a deviation from the seed study's
//! unigram L(d), kept incrementally like [`super::mdl`].
//!
//! The words of each document, followed by an end-of-document token `$`, are coded one after
//! the other, each given the word before it (`$` before the first word), by the hierarchical
//! Dirichlet-process bigram of Goldwater, Griffiths and Johnson (2009, "A Bayesian framework for
//! word segmentation", sec. 5): word `w` after context `c` is drawn from the context's Chinese
//! restaurant (concentration α₁), whose new tables draw their word from a shared unigram
//! restaurant (concentration α₀), whose new tables spell a new word with the study's dictionary
//! code L(dict) (eq. 12-13; `$` costs nothing to spell). With one table per word in each
//! restaurant (the "minimal path" seating, as in interpolated Kneser-Ney), the code length of a
//! segmentation is a function of counts alone, so it does not depend on the order the words are
//! read in:
//!
//! ```text
//! L = Σ_c [ln Γ(n_c + α₁) - ln Γ(α₁) - K_c ln α₁ - Σ_w ln Γ(n(c,w))]     (the contexts)
//!   + ln Γ(T + α₀) - ln Γ(α₀) - K ln α₀ - Σ_w ln Γ(t(w))                  (the unigram level)
//!   + L(dict)                                                           (spelling the words)
//! ```
//!
//! with `n(c,w)` the count of the bigram `c w`, `n_c = Σ_w n(c,w)`, `K_c` the number of distinct
//! words after `c`, `t(w)` the number of distinct contexts before `w`, `T = Σ_w t(w)` the
//! number of distinct bigrams and `K` the number of distinct words (with `$`). It is `-ln` of
//! the probability of the words together with that seating, a code for both. Adding or removing
//! one bigram changes each sum by one logarithm (`Γ(n+1) = n Γ(n)`), so a separator's flip costs
//! O(1) beyond the lexicon's update.
//!
//! α₀ and α₁ are either fixed (the config's `bigram_alpha0`, `bigram_alpha1`) or chosen by
//! [`BigramCode::fit_alphas`] as the value of a fixed log-spaced grid ([`ALPHA_GRID`],
//! `2^(k/4)`) that minimises L for the current counts (the two-part MDL choice of a parameter
//! coded by its grid index: that index's code length is the same for every segmentation, so it
//! is left out of L).

use statrs::function::gamma::ln_gamma;

use super::mdl::WordId;

/// The end-of-document token: the context of a document's first word and the word after its
/// last.
pub const BOUNDARY: WordId = WordId::MAX;

/// The grid of α₀ and α₁ chosen by MDL: α = 2^(k/4) for k = -16 ..= 80 (1/16 to 2^20).
pub const ALPHA_GRID: std::ops::RangeInclusive<i32> = -16..=80;

/// α of grid index `k`.
#[inline]
pub fn alpha_at(k: i32) -> f64 {
    (f64::from(k) / 4.0).exp2()
}

/// The smallest `f(α)` over the α of [`ALPHA_GRID`], with that α (the first one on a tie).
pub fn grid_argmin(f: impl Fn(f64) -> f64) -> (f64, f64) {
    ALPHA_GRID
        .map(alpha_at)
        .map(|a| (f(a), a))
        .fold((f64::INFINITY, 1.0), |b, c| if c.0 < b.0 { c } else { b })
}

/// The grid index nearest to `alpha` (clamped to the grid).
fn grid_index(alpha: f64) -> i32 {
    let k = (4.0 * alpha.log2()).round();
    (k.clamp(f64::from(*ALPHA_GRID.start()), f64::from(*ALPHA_GRID.end()))) as i32
}

#[inline]
fn slot(w: WordId) -> usize {
    if w == BOUNDARY { 0 } else { w as usize + 1 }
}

/// Size of the tables of `ln n` and `ln(n + α₁)` (larger counts are computed).
const LN_TABLE: usize = 1 << 16;

static LN: std::sync::LazyLock<Box<[f64]>> = std::sync::LazyLock::new(|| {
    (0..LN_TABLE as u64)
        .map(|n| if n < 2 { 0.0 } else { (n as f64).ln() })
        .collect()
});

/// `ln n`, and 0 for n = 0 (tabulated: the sampler's hot path).
#[inline]
fn ln_or_zero(n: u64) -> f64 {
    match LN.get(n as usize) {
        Some(&v) => v,
        None => (n as f64).ln(),
    }
}

/// Bigram counts of a segmented corpus with the word part of the bigram code length.
#[derive(Debug, Clone)]
pub struct BigramCode {
    /// n(c, w) (only lookups; nothing iterates it in its own order).
    pairs: PairTable,
    /// n_c, by [`slot`].
    ctx_tokens: Vec<u64>,
    /// t(w), by [`slot`].
    tables: Vec<u64>,
    /// T, the number of distinct bigrams.
    n_pair_types: u64,
    /// K, the number of words with t(w) > 0.
    n_dishes: u64,
    /// Σ_c [ln Γ(n_c + α₁) - ln Γ(α₁)].
    ln_ctx: f64,
    /// Σ_{c,w} ln Γ(n(c,w)).
    ln_pairs: f64,
    /// Σ_w ln Γ(t(w)).
    ln_tables: f64,
    /// ln Γ(T + α₀) - ln Γ(α₀).
    ln_top: f64,
    /// α₀ (the unigram level's concentration) and α₁ (each context's).
    alpha: [f64; 2],
    /// ln α₀ and ln α₁.
    ln_alpha: [f64; 2],
    /// Whether α₀, α₁ are chosen by MDL ([`BigramCode::fit_alphas`]) rather than fixed.
    fitted: [bool; 2],
    /// `ln(m + α₁)` for m < [`LN_TABLE`].
    ln_ctx_step: Vec<f64>,
    /// `ln(t + α₀)` for t < [`LN_TABLE`].
    ln_top_step: Vec<f64>,
}

impl BigramCode {
    /// No bigrams; α₀ and α₁ fixed at the given values, or (`None`) chosen by MDL, starting
    /// at 1. Fixed values must be finite and positive.
    pub fn new(alpha0: Option<f64>, alpha1: Option<f64>) -> Self {
        let mut code = Self {
            pairs: PairTable::default(),
            ctx_tokens: Vec::new(),
            tables: Vec::new(),
            n_pair_types: 0,
            n_dishes: 0,
            ln_ctx: 0.0,
            ln_pairs: 0.0,
            ln_tables: 0.0,
            ln_top: 0.0,
            alpha: [1.0; 2],
            ln_alpha: [0.0; 2],
            fitted: [alpha0.is_none(), alpha1.is_none()],
            ln_ctx_step: Vec::new(),
            ln_top_step: Vec::new(),
        };
        code.set_alphas([alpha0.unwrap_or(1.0), alpha1.unwrap_or(1.0)]);
        code
    }

    /// α₀ and α₁.
    pub fn alphas(&self) -> [f64; 2] {
        self.alpha
    }

    /// Sets α₀ and α₁ (finite, positive) and what depends on them.
    pub fn set_alphas(&mut self, [alpha0, alpha1]: [f64; 2]) {
        debug_assert!(alpha0 > 0.0 && alpha0.is_finite() && alpha1 > 0.0 && alpha1.is_finite());
        self.alpha = [alpha0, alpha1];
        self.ln_alpha = [alpha0.ln(), alpha1.ln()];
        self.ln_ctx_step = (0..LN_TABLE).map(|m| (m as f64 + alpha1).ln()).collect();
        self.ln_top_step = (0..LN_TABLE).map(|t| (t as f64 + alpha0).ln()).collect();
        self.ln_ctx = self.ln_ctx_at(alpha1);
        self.ln_top = ln_rising(alpha0, self.n_pair_types);
    }

    /// n(c, w).
    pub fn pair_count(&self, c: WordId, w: WordId) -> u64 {
        self.pairs.get(c, w)
    }

    /// The number of bigram tokens (one per word and one per document end).
    pub fn n_pairs(&self) -> u64 {
        self.ctx_tokens.iter().sum()
    }

    /// ln Γ(m + 1 + α₁) - ln Γ(m + α₁) = ln(m + α₁).
    #[inline]
    fn ctx_step(&self, m: u64) -> f64 {
        match self.ln_ctx_step.get(m as usize) {
            Some(&v) => v,
            None => (m as f64 + self.alpha[1]).ln(),
        }
    }

    /// ln Γ(T + 1 + α₀) - ln Γ(T + α₀) = ln(T + α₀).
    #[inline]
    fn top_step(&self, t: u64) -> f64 {
        match self.ln_top_step.get(t as usize) {
            Some(&v) => v,
            None => (t as f64 + self.alpha[0]).ln(),
        }
    }

    #[inline]
    fn grow(v: &mut Vec<u64>, s: usize) {
        if s >= v.len() {
            v.resize(s + 1, 0);
        }
    }

    /// Adds one bigram `c w`.
    #[inline]
    pub fn add(&mut self, c: WordId, w: WordId) {
        let n = self.pairs.add(c, w);
        self.ln_pairs += ln_or_zero(n);
        let sc = slot(c);
        Self::grow(&mut self.ctx_tokens, sc);
        let m = self.ctx_tokens[sc];
        self.ln_ctx += self.ctx_step(m);
        self.ctx_tokens[sc] = m + 1;
        if n == 0 {
            self.ln_top += self.top_step(self.n_pair_types);
            self.n_pair_types += 1;
            let sw = slot(w);
            Self::grow(&mut self.tables, sw);
            let t = self.tables[sw];
            self.ln_tables += ln_or_zero(t);
            self.tables[sw] = t + 1;
            if t == 0 {
                self.n_dishes += 1;
            }
        }
    }

    /// Removes one bigram `c w` (which must be counted).
    #[inline]
    pub fn remove(&mut self, c: WordId, w: WordId) {
        let n = self.pairs.remove(c, w);
        self.ln_pairs -= ln_or_zero(n);
        let sc = slot(c);
        let m = self.ctx_tokens[sc] - 1;
        self.ctx_tokens[sc] = m;
        self.ln_ctx -= self.ctx_step(m);
        if n == 0 {
            self.n_pair_types -= 1;
            self.ln_top -= self.top_step(self.n_pair_types);
            let sw = slot(w);
            let t = self.tables[sw] - 1;
            self.tables[sw] = t;
            self.ln_tables -= ln_or_zero(t);
            if t == 0 {
                self.n_dishes -= 1;
            }
        }
    }

    /// The change of [`BigramCode::dl_words`] if the words `from` between `p` and `q` were
    /// replaced by `to` (the bigrams `p from[0]`, ..., `from[last] q` removed and those of `to`
    /// added), computed from the counts without changing them: the single-site sampler's
    /// alternative, which is usually not taken.
    pub fn delta(&self, p: WordId, q: WordId, from: &[WordId], to: &[WordId]) -> f64 {
        // Counts changed so far by this move: (key, change), a handful each.
        let mut pairs: [((WordId, WordId), i64); 8] = [((0, 0), 0); 8];
        let mut ctxs: [(usize, i64); 8] = [(0, 0); 8];
        let mut tabs: [(usize, i64); 8] = [(0, 0); 8];
        let (mut n_pairs, mut n_ctxs, mut n_tabs) = (0, 0, 0);
        let mut t = self.n_pair_types;
        let mut d = 0.0;
        // The bigrams' counts are far apart in memory: their loads are started together.
        for ws in [from, to] {
            let mut prev = p;
            for &w in ws.iter().chain(std::iter::once(&q)) {
                self.pairs.prefetch(prev, w);
                prefetch(&self.ctx_tokens, slot(prev));
                prefetch(&self.tables, slot(w));
                prev = w;
            }
        }
        let mut bump = |c: WordId, w: WordId, up: bool| {
            let sign = if up { 1 } else { -1 };
            let pk = find(&mut pairs, &mut n_pairs, (c, w));
            let n = (self.pair_count(c, w) as i64 + pairs[pk].1) as u64;
            debug_assert!(up || n > 0, "removing bigram ({c}, {w}) with count 0");
            pairs[pk].1 += sign;
            let ck = find(&mut ctxs, &mut n_ctxs, slot(c));
            let m = (self.ctx_tokens.get(slot(c)).copied().unwrap_or(0) as i64 + ctxs[ck].1) as u64;
            ctxs[ck].1 += sign;
            // Σ ln Γ(n(c,w)) and Σ_c [ln Γ(n_c + α₁) - ln Γ(α₁)].
            if up {
                d -= ln_or_zero(n);
                d += self.ctx_step(m);
            } else {
                d += ln_or_zero(n - 1);
                d -= self.ctx_step(m - 1);
            }
            let new_type = if up { n == 0 } else { n == 1 };
            if new_type {
                let tk = find(&mut tabs, &mut n_tabs, slot(w));
                let tw =
                    (self.tables.get(slot(w)).copied().unwrap_or(0) as i64 + tabs[tk].1) as u64;
                tabs[tk].1 += sign;
                // -T ln α₁, ln Γ(T + α₀), -K ln α₀, -Σ ln Γ(t(w)).
                if up {
                    d -= self.ln_alpha[1];
                    d += self.top_step(t);
                    t += 1;
                    d -= ln_or_zero(tw);
                    if tw == 0 {
                        d -= self.ln_alpha[0];
                    }
                } else {
                    d += self.ln_alpha[1];
                    t -= 1;
                    d -= self.top_step(t);
                    d += ln_or_zero(tw - 1);
                    if tw == 1 {
                        d += self.ln_alpha[0];
                    }
                }
            }
        };
        for (ws, up) in [(from, false), (to, true)] {
            let mut prev = p;
            for &w in ws.iter().chain(std::iter::once(&q)) {
                bump(prev, w, up);
                prev = w;
            }
        }
        d
    }

    /// The contexts' part of L at α₁ = `alpha1`, nats (from the counts: for fitting α₁).
    fn dl_contexts_at(&self, alpha1: f64) -> f64 {
        self.ln_ctx_at(alpha1) - self.n_pair_types as f64 * alpha1.ln() - self.ln_pairs
    }

    /// The unigram level's part of L at α₀ = `alpha0`, nats (from the counts).
    fn dl_unigram_level_at(&self, alpha0: f64) -> f64 {
        ln_rising(alpha0, self.n_pair_types) - self.n_dishes as f64 * alpha0.ln() - self.ln_tables
    }

    /// The code length of the words given their spellings (everything but L(dict)), nats: the
    /// running sums at the current α.
    #[inline]
    pub fn dl_words(&self) -> f64 {
        let [ln_a0, ln_a1] = self.ln_alpha;
        self.ln_ctx - self.n_pair_types as f64 * ln_a1 - self.ln_pairs + self.ln_top
            - self.n_dishes as f64 * ln_a0
            - self.ln_tables
    }

    /// Σ_c [ln Γ(n_c + α₁) - ln Γ(α₁)] from the counts.
    fn ln_ctx_at(&self, alpha1: f64) -> f64 {
        let g = ln_gamma(alpha1);
        self.ctx_tokens
            .iter()
            .filter(|&&n| n > 0)
            .map(|&n| ln_gamma(n as f64 + alpha1) - g)
            .sum()
    }

    /// Recomputes the running sums from the counts (removes floating-point drift).
    pub fn refresh(&mut self) {
        self.ln_ctx = self.ln_ctx_at(self.alpha[1]);
        self.ln_top = ln_rising(self.alpha[0], self.n_pair_types);
        self.ln_tables = self.tables.iter().map(|&t| ln_gamma_int(t)).sum();
        // Summed in sorted order: nothing that affects results iterates the map's order.
        let mut counts: Vec<u64> = self.pairs.counts().collect();
        counts.sort_unstable();
        self.ln_pairs = counts.into_iter().map(ln_gamma_int).sum();
    }

    /// Moves each α chosen by MDL by steps of [`ALPHA_GRID`] while that lowers L, to the grid
    /// value that minimises L for the current counts (L is convex in ln α₀; for α₁ the descent
    /// finds a local minimum). Returns whether either changed.
    pub fn fit_alphas(&mut self) -> bool {
        let mut alpha = self.alpha;
        if self.fitted[0] {
            let k = descend(grid_index(alpha[0]), |k| {
                self.dl_unigram_level_at(alpha_at(k))
            });
            alpha[0] = alpha_at(k);
        }
        if self.fitted[1] {
            let k = descend(grid_index(alpha[1]), |k| self.dl_contexts_at(alpha_at(k)));
            alpha[1] = alpha_at(k);
        }
        let changed = alpha != self.alpha;
        if changed {
            self.set_alphas(alpha);
        }
        changed
    }

    /// The smallest [`BigramCode::dl_words`] over every pair of [`ALPHA_GRID`] values, with
    /// that pair: the code length when both α are chosen by MDL for these counts, found over the
    /// whole grid (the two levels' parts depend on one α each, so each is minimised on its own).
    pub fn grid_minimum(&self) -> (f64, [f64; 2]) {
        let (l0, a0) = grid_argmin(|a| self.dl_unigram_level_at(a));
        let (l1, a1) = grid_argmin(|a| self.dl_contexts_at(a));
        (l0 + l1, [a0, a1])
    }

    /// Rebuilds every count from a sequence of bigrams (keeping α and the tables that depend
    /// on it: 2^17 logarithms, which the lexicon's compactions rebuilt each time otherwise).
    pub fn recount(&mut self, bigrams: impl IntoIterator<Item = (WordId, WordId)>) {
        self.pairs.clear();
        self.ctx_tokens.clear();
        self.tables.clear();
        (self.n_pair_types, self.n_dishes) = (0, 0);
        // The running sums restart at the empty corpus's (and are recomputed below).
        (self.ln_ctx, self.ln_pairs, self.ln_tables, self.ln_top) = (0.0, 0.0, 0.0, 0.0);
        for (c, w) in bigrams {
            self.add(c, w);
        }
        self.refresh();
    }
}

/// The bigram counts n(c, w): an open-addressing table (linear probing, at most half full,
/// backward-shift deletion) of 12-byte slots, so a lookup touches one slot's cache line and the
/// lookups of one site can be started together ([`PairTable::prefetch`]); a general hash map's
/// separate control bytes cost a second dependent miss per lookup, which dominated the bigram
/// sampler. Most lookups are of the alternative's bigrams, which are usually absent: an absent
/// key probes about 2.5 slots at half load against 8.5 at three quarters (Knuth's estimates for
/// linear probing), 8% of the bigram chain's time on Brent.
#[derive(Debug, Clone, Default)]
struct PairTable {
    /// `n == 0` marks an empty slot (a bigram whose count falls to 0 leaves the table).
    /// Capacity 0 or a power of 2.
    slots: Vec<PairSlot>,
    /// Occupied slots.
    len: usize,
}

#[derive(Debug, Clone, Copy, Default)]
struct PairSlot {
    c: WordId,
    w: WordId,
    /// The count (a bigram token per word: below 2^32 for any corpus held in memory).
    n: u32,
}

impl PairTable {
    /// The home slot of `(c, w)` (Fibonacci hashing of the packed pair; capacity a power of 2).
    #[inline]
    fn home(&self, c: WordId, w: WordId) -> usize {
        let key = (u64::from(c) << 32) | u64::from(w);
        let bits = self.slots.len().trailing_zeros();
        (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> (64 - bits)) as usize
    }

    /// The slot holding `(c, w)`, or the empty slot where it would go.
    #[inline]
    fn find(&self, c: WordId, w: WordId) -> usize {
        let mask = self.slots.len() - 1;
        let mut i = self.home(c, w);
        loop {
            let s = &self.slots[i];
            if s.n == 0 || (s.c == c && s.w == w) {
                return i;
            }
            i = (i + 1) & mask;
        }
    }

    /// n(c, w).
    #[inline]
    fn get(&self, c: WordId, w: WordId) -> u64 {
        if self.slots.is_empty() {
            return 0;
        }
        u64::from(self.slots[self.find(c, w)].n)
    }

    /// Starts loading the home slot of `(c, w)` into the cache.
    #[inline]
    fn prefetch(&self, c: WordId, w: WordId) {
        if !self.slots.is_empty() {
            prefetch(&self.slots, self.home(c, w));
        }
    }

    /// Counts one more `(c, w)`; returns the count before.
    #[inline]
    fn add(&mut self, c: WordId, w: WordId) -> u64 {
        if 2 * (self.len + 1) > self.slots.len() {
            self.grow();
        }
        let i = self.find(c, w);
        let s = &mut self.slots[i];
        if s.n == 0 {
            *s = PairSlot { c, w, n: 0 };
            self.len += 1;
        }
        s.n = s.n.checked_add(1).expect("a bigram counted 2^32 times");
        u64::from(s.n - 1)
    }

    /// Counts one less `(c, w)` (which must be counted); returns the count after.
    #[inline]
    fn remove(&mut self, c: WordId, w: WordId) -> u64 {
        let mut i = if self.slots.is_empty() {
            0
        } else {
            self.find(c, w)
        };
        match self.slots.get_mut(i) {
            Some(s) if s.n > 0 => s.n -= 1,
            _ => panic!("removing bigram ({c}, {w}) with count 0"),
        }
        let n = u64::from(self.slots[i].n);
        if n == 0 {
            // Backward-shift deletion: later slots of the probe run move up to keep every
            // entry reachable from its home.
            self.len -= 1;
            let mask = self.slots.len() - 1;
            let mut j = i;
            loop {
                j = (j + 1) & mask;
                let s = self.slots[j];
                if s.n == 0 {
                    break;
                }
                let h = self.home(s.c, s.w);
                // Move s to i unless its home lies cyclically in (i, j].
                let stays = if i <= j {
                    i < h && h <= j
                } else {
                    i < h || h <= j
                };
                if !stays {
                    self.slots[i] = s;
                    self.slots[j].n = 0;
                    i = j;
                }
            }
        }
        n
    }

    /// Empties the table, keeping its capacity.
    fn clear(&mut self) {
        self.slots.fill(PairSlot::default());
        self.len = 0;
    }

    /// Doubles the capacity (at least 16 slots) and reinserts every entry.
    fn grow(&mut self) {
        let capacity = (2 * self.slots.len()).max(16);
        let old = std::mem::replace(&mut self.slots, vec![PairSlot::default(); capacity]);
        for s in old.into_iter().filter(|s| s.n > 0) {
            let i = self.find(s.c, s.w);
            self.slots[i] = s;
        }
    }

    /// The nonzero counts, in slot order.
    fn counts(&self) -> impl Iterator<Item = u64> + '_ {
        self.slots
            .iter()
            .filter(|s| s.n > 0)
            .map(|s| u64::from(s.n))
    }
}

/// Starts loading `v[i]` into the cache, if it exists (a hint: no effect on results).
#[inline]
fn prefetch<T>(v: &[T], i: usize) {
    #[cfg(target_arch = "x86_64")]
    if let Some(x) = v.get(i) {
        let p = std::ptr::from_ref(x).cast::<i8>();
        // SAFETY: a prefetch reads nothing and writes nothing; `p` points into `v`.
        unsafe { std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (v, i);
}

/// The index of `key` in the first `*n` entries of `list`, appended (with change 0) if absent.
#[inline]
fn find<K: PartialEq + Copy>(list: &mut [(K, i64)], n: &mut usize, key: K) -> usize {
    if let Some(k) = list[..*n].iter().position(|e| e.0 == key) {
        return k;
    }
    list[*n] = (key, 0);
    *n += 1;
    *n - 1
}

/// ln Γ(n + α) - ln Γ(α).
fn ln_rising(alpha: f64, n: u64) -> f64 {
    ln_gamma(n as f64 + alpha) - ln_gamma(alpha)
}

/// ln Γ(n) for a count n >= 1 (0 for n = 0: an absent table contributes nothing).
fn ln_gamma_int(n: u64) -> f64 {
    if n < 2 { 0.0 } else { ln_gamma(n as f64) }
}

/// The grid index reached from `k` by single steps that lower `f`, first down, then up.
fn descend(mut k: i32, f: impl Fn(i32) -> f64) -> i32 {
    let mut fk = f(k);
    for dir in [-1, 1] {
        loop {
            let next = k + dir;
            if !ALPHA_GRID.contains(&next) {
                break;
            }
            let fn_ = f(next);
            if fn_ < fk {
                k = next;
                fk = fn_;
            } else {
                break;
            }
        }
    }
    k
}

/// The bigram code's word part (everything but L(dict)) of documents of words computed from
/// scratch, straight from the formula in the module docs at the given α₀, α₁: the reference the
/// incremental [`BigramCode`] is tested against. Words are any comparable values.
pub fn words_code_length<W: Ord + Clone>(docs: &[Vec<W>], alpha0: f64, alpha1: f64) -> f64 {
    use std::collections::{BTreeMap, BTreeSet};
    // None is the boundary token.
    let mut pairs: BTreeMap<(Option<W>, Option<W>), u64> = BTreeMap::new();
    for doc in docs {
        if doc.is_empty() {
            continue;
        }
        let mut prev = None;
        for w in doc {
            *pairs.entry((prev, Some(w.clone()))).or_default() += 1;
            prev = Some(w.clone());
        }
        *pairs.entry((prev, None)).or_default() += 1;
    }
    let mut ctx: BTreeMap<&Option<W>, (u64, u64)> = BTreeMap::new();
    let mut tables: BTreeMap<&Option<W>, u64> = BTreeMap::new();
    let mut ln_pairs = 0.0;
    for ((c, w), &n) in &pairs {
        let e = ctx.entry(c).or_default();
        e.0 += n;
        e.1 += 1;
        *tables.entry(w).or_default() += 1;
        ln_pairs += ln_gamma(n as f64);
    }
    let mut l = -ln_pairs;
    for &(n, k) in ctx.values() {
        l += ln_gamma(n as f64 + alpha1) - ln_gamma(alpha1) - k as f64 * alpha1.ln();
    }
    let t: u64 = tables.values().sum();
    let dishes: BTreeSet<_> = tables.keys().collect();
    l += ln_gamma(t as f64 + alpha0) - ln_gamma(alpha0) - dishes.len() as f64 * alpha0.ln();
    l -= tables.values().map(|&t| ln_gamma(t as f64)).sum::<f64>();
    l
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_document_by_hand() {
        // Words a b a: bigrams ($ a) (a b) (b a) (a $), each once. Contexts $: n=1 K=1;
        // a: n=2 K=2; b: n=1 K=1. T = 4, dishes {a, b, $}: t(a)=2, t(b)=1, t($)=1.
        // With α₀ = α₁ = 1: contexts ln Γ(2) + ln Γ(3) + ln Γ(2) - 4 ln 1 - 0 = ln 2;
        // unigram level ln Γ(5) - ln Γ(1) - 3 ln 1 - ln Γ(2) = ln 24. L = ln 48.
        let l = words_code_length(&[vec!['a', 'b', 'a']], 1.0, 1.0);
        assert!((l - 48f64.ln()).abs() < 1e-12, "{l}");
        // α₀ = 2, α₁ = 3: contexts ln(Γ(4)/Γ(3)) + ln(Γ(5)/Γ(3)) + ln(Γ(4)/Γ(3)) - 4 ln 3
        //   = ln 3 + ln 12 + ln 3 - 4 ln 3 = ln(108 / 81);
        // unigram ln(Γ(6)/Γ(2)) - 3 ln 2 = ln(120 / 8) = ln 15.
        let l = words_code_length(&[vec!['a', 'b', 'a']], 2.0, 3.0);
        assert!((l - (108.0f64 / 81.0 * 15.0).ln()).abs() < 1e-12, "{l}");
        let mut code = BigramCode::new(Some(2.0), Some(1.0));
        let (a, b) = (0, 1);
        for (c, w) in [(BOUNDARY, a), (a, b), (b, a), (a, BOUNDARY)] {
            code.add(c, w);
        }
        let expect = words_code_length(&[vec!['a', 'b', 'a']], 2.0, 1.0);
        assert!((code.dl_words() - expect).abs() < 1e-12);
        code.remove(a, b);
        code.remove(b, a);
        code.add(a, a);
        let expect = words_code_length(&[vec!['a', 'a']], 2.0, 1.0);
        assert!((code.dl_words() - expect).abs() < 1e-12);
    }

    #[test]
    fn the_pair_table_counts_like_a_map_through_growth_and_deletions() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(5);
        let mut table = PairTable::default();
        let mut map: std::collections::BTreeMap<(WordId, WordId), u64> = Default::default();
        for step in 0..20_000 {
            // Few distinct words, so probe runs collide, wrap and shift back on deletion.
            let key = (rng.random_range(0..40), rng.random_range(0..40));
            let key = if step % 97 == 0 {
                (BOUNDARY, key.1)
            } else {
                key
            };
            let n = map.get(&key).copied().unwrap_or(0);
            if n > 0 && rng.random::<f64>() < 0.55 {
                assert_eq!(table.remove(key.0, key.1), n - 1);
                if n == 1 {
                    map.remove(&key);
                } else {
                    map.insert(key, n - 1);
                }
            } else {
                assert_eq!(table.add(key.0, key.1), n);
                map.insert(key, n + 1);
            }
            if step % 1000 == 0 {
                for (&(c, w), &n) in &map {
                    assert_eq!(table.get(c, w), n, "({c}, {w}) at step {step}");
                }
                assert_eq!(table.len, map.len());
                let mut counts: Vec<u64> = table.counts().collect();
                counts.sort_unstable();
                let mut expect: Vec<u64> = map.values().copied().collect();
                expect.sort_unstable();
                assert_eq!(counts, expect);
            }
        }
        assert_eq!(table.get(1000, 1000), 0);
        assert!(2 * table.len <= table.slots.len());
        assert_eq!(std::mem::size_of::<PairSlot>(), 12);
    }

    #[test]
    #[should_panic(expected = "count 0")]
    fn the_pair_table_refuses_to_remove_an_absent_pair() {
        let mut table = PairTable::default();
        table.add(1, 2);
        table.remove(2, 1);
    }

    #[test]
    fn fitted_alphas_are_the_grid_minimum() {
        // A corpus with repeated and varied bigrams; every grid pair is checked.
        let docs: Vec<Vec<u32>> = (0..60u32)
            .map(|d| (0..(3 + d % 5)).map(|k| (d * 7 + k * k) % 11).collect())
            .collect();
        let mut code = BigramCode::new(None, None);
        for doc in &docs {
            let mut prev = BOUNDARY;
            for &w in doc {
                code.add(prev, w);
                prev = w;
            }
            code.add(prev, BOUNDARY);
        }
        while code.fit_alphas() {}
        let [a0, a1] = code.alphas();
        let mut best = (f64::INFINITY, 0, 0);
        for a in ALPHA_GRID {
            for b in ALPHA_GRID {
                let l = words_code_length(&docs, alpha_at(a), alpha_at(b));
                if l < best.0 {
                    best = (l, a, b);
                }
            }
        }
        assert_eq!((a0, a1), (alpha_at(best.1), alpha_at(best.2)));
        assert!((code.dl_words() - best.0).abs() < 1e-9 * best.0);
    }
}
