//! The two-part code length of a segmented corpus (seed study eqs. 10-13), kept incrementally.
//!
//! With `#(w)` the count of word `w` in the segmented corpus, `N = Σ #(w)`, and `#(a)` the count
//! of letter `a` over the dictionary's entries (each distinct word once), `M = Σ #(a)`:
//!
//! - eq. 10-11: `L(d) = -Σ_w #(w) ln(#(w)/N) = N ln N - Σ_w #(w) ln #(w)`
//! - eq. 12-13: `L(dict) = -Σ_a #(a) ln(#(a)/M) = M ln M - Σ_a #(a) ln #(a)`
//!
//! Code lengths are in nats, so that `exp(-L)` is the probability the code assigns and
//! β = 1 in `p(z) ∝ exp(-β L)` (eq. 14) samples the code's own distribution.
//!
//! [`Lexicon`] keeps the counts and the two sums `Σ n ln n` as words are added and removed:
//! adding or removing one occurrence is O(1), plus O(word length) when the word enters or leaves
//! the dictionary (its letters change the letter counts). Letters here are dense indices
//! `0..n_letters` (the callers map symbols to them).

/// Size of the `n ln n` table (counts below it are looked up, not computed).
const XLNX_TABLE: usize = 1 << 16;

static XLNX: std::sync::LazyLock<Box<[f64]>> =
    std::sync::LazyLock::new(|| (0..XLNX_TABLE as u64).map(xlnx_exact).collect());

fn xlnx_exact(n: u64) -> f64 {
    if n < 2 {
        0.0
    } else {
        let x = n as f64;
        x * x.ln()
    }
}

/// `n ln n`, with `0 ln 0 = 0` (tabulated for small `n`: the sampler's hot path).
#[inline]
pub fn xlnx(n: u64) -> f64 {
    match XLNX.get(n as usize) {
        Some(&v) => v,
        None => xlnx_exact(n),
    }
}

/// A word of at most 15 letters, each below 256, as one integer: the length in the low byte
/// and letter `j` in byte `j + 1` (one-to-one on such words); `None` for any other word.
#[inline]
fn pack(letters: &[u32]) -> Option<u128> {
    if letters.len() > 15 {
        return None;
    }
    let mut key = letters.len() as u128;
    for (j, &a) in letters.iter().enumerate() {
        if a > 0xff {
            return None;
        }
        key |= u128::from(a) << (8 * (j + 1));
    }
    Some(key)
}

/// The lexicon's map (rustc's Fx hash: fast and deterministic). Only used for lookups; nothing
/// that affects results iterates the map.
pub use rustc_hash::FxHashMap;

/// Index of a word type in a [`Lexicon`].
pub type WordId = u32;

/// Word and letter counts of a segmented corpus with its code lengths, updated incrementally.
#[derive(Debug, Clone, Default)]
pub struct Lexicon {
    /// The ids of words that [`pack`] fits in one integer (nearly all: dense alphabets are
    /// small and words short), looked up without following a pointer to their letters.
    short_ids: FxHashMap<u128, WordId>,
    /// The ids of the other words.
    ids: FxHashMap<Box<[u32]>, WordId>,
    /// Letters of word `id` are `arena[spans[id].0 .. spans[id].0 + spans[id].1]`.
    arena: Vec<u32>,
    spans: Vec<(u32, u32)>,
    counts: Vec<u64>,
    letter_counts: Vec<u64>,
    n_tokens: u64,
    n_types: usize,
    n_dict_letters: u64,
    /// Σ_w #(w) ln #(w).
    s_tokens: f64,
    /// Σ_a #(a) ln #(a) over the dictionary's letters.
    s_letters: f64,
    /// Whether every dictionary entry ends with an end-of-word letter (see [`Lexicon::with_end_marker`]).
    end_marker: bool,
    /// Scratch of [`Lexicon::dict_delta`] (all 0 between calls): each letter's change of `#(a)`,
    /// with the letters touched.
    letter_change: Vec<i64>,
    touched: Vec<u32>,
}

impl Lexicon {
    /// An empty lexicon.
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty lexicon whose dictionary code spells every entry with a final end-of-word letter
    /// (counted like a letter in eq. 12-13, `#(end) = ` the number of types), which makes the
    /// dictionary a decodable code: without it, eq. 12 does not say where entries end.
    pub fn with_end_marker(end_marker: bool) -> Self {
        Self {
            end_marker,
            ..Self::default()
        }
    }

    /// The id of the word with these letters, interning it (with count 0) if new.
    #[inline]
    pub fn intern(&mut self, letters: &[u32]) -> WordId {
        let key = pack(letters);
        if let Some(id) = self.lookup(key, letters) {
            return id;
        }
        let id = WordId::try_from(self.spans.len()).expect("more than 2^32 word types");
        let start = u32::try_from(self.arena.len()).expect("word arena exceeds 2^32 letters");
        self.arena.extend_from_slice(letters);
        self.spans.push((start, letters.len() as u32));
        self.counts.push(0);
        match key {
            Some(k) => self.short_ids.insert(k, id),
            None => self.ids.insert(letters.into(), id),
        };
        id
    }

    #[inline]
    fn lookup(&self, key: Option<u128>, letters: &[u32]) -> Option<WordId> {
        match key {
            Some(k) => self.short_ids.get(&k),
            None => self.ids.get(letters),
        }
        .copied()
    }

    /// The id of a word if it was interned.
    pub fn get(&self, letters: &[u32]) -> Option<WordId> {
        self.lookup(pack(letters), letters)
    }

    /// The letters of word `id`.
    #[inline]
    pub fn letters(&self, id: WordId) -> &[u32] {
        let (s, n) = self.spans[id as usize];
        &self.arena[s as usize..(s + n) as usize]
    }

    /// `#(w)` of word `id`.
    #[inline]
    pub fn count(&self, id: WordId) -> u64 {
        self.counts[id as usize]
    }

    /// `#(a)` over the dictionary (distinct words) of dense letter `a`.
    pub fn letter_count(&self, a: u32) -> u64 {
        self.letter_counts.get(a as usize).copied().unwrap_or(0)
    }

    /// N, the number of word tokens.
    pub fn n_tokens(&self) -> u64 {
        self.n_tokens
    }

    /// The number of distinct words with a positive count (the dictionary size).
    pub fn n_types(&self) -> usize {
        self.n_types
    }

    /// The number of interned word ids (including words whose count fell to 0).
    pub fn n_interned(&self) -> usize {
        self.spans.len()
    }

    /// Adds one occurrence of word `id`.
    #[inline]
    pub fn add(&mut self, id: WordId) {
        let n = self.counts[id as usize];
        self.counts[id as usize] = n + 1;
        self.s_tokens += xlnx(n + 1) - xlnx(n);
        self.n_tokens += 1;
        if n == 0 {
            self.n_types += 1;
            self.change_letters(id, true);
        }
    }

    /// Removes one occurrence of word `id` (which must have one).
    #[inline]
    pub fn remove(&mut self, id: WordId) {
        let n = self.counts[id as usize];
        debug_assert!(n > 0, "removing word {id} with count 0");
        self.counts[id as usize] = n - 1;
        self.s_tokens += xlnx(n - 1) - xlnx(n);
        self.n_tokens -= 1;
        if n == 1 {
            self.n_types -= 1;
            self.change_letters(id, false);
        }
    }

    fn change_letters(&mut self, id: WordId, add: bool) {
        let (s, n) = self.spans[id as usize];
        for k in s..s + n {
            let a = self.arena[k as usize] as usize;
            if a >= self.letter_counts.len() {
                self.letter_counts.resize(a + 1, 0);
            }
            let m = self.letter_counts[a];
            let m2 = if add { m + 1 } else { m - 1 };
            self.letter_counts[a] = m2;
            self.s_letters += xlnx(m2) - xlnx(m);
        }
        let mut n = u64::from(n);
        if self.end_marker {
            // The end-of-word letter's count is the number of types (already updated).
            let t = self.n_types as u64;
            let before = if add { t - 1 } else { t + 1 };
            self.s_letters += xlnx(t) - xlnx(before);
            n += 1;
        }
        if add {
            self.n_dict_letters += n;
        } else {
            self.n_dict_letters -= n;
        }
    }

    /// The change of [`Lexicon::dl_doc`] for the flip of [`Lexicon::dict_delta`] (the same
    /// arguments), from the counts: N changes by one and three counts (two if `w1 = w2`) by one
    /// or two.
    pub fn doc_delta(&self, [w, w1, w2]: [WordId; 3], split: bool) -> f64 {
        let s: i64 = if split { 1 } else { -1 };
        // Σ #(w) ln #(w) after minus before, for a count n changing by d.
        let step = |id: WordId, d: i64| {
            let n = self.counts[id as usize];
            debug_assert!(
                n as i64 + d >= 0,
                "removing word {id} more often than counted"
            );
            xlnx((n as i64 + d) as u64) - xlnx(n)
        };
        let parts = if w1 == w2 {
            step(w1, 2 * s)
        } else {
            step(w1, s) + step(w2, s)
        };
        let n = self.n_tokens;
        let n2 = (n as i64 + s) as u64;
        xlnx(n2) - xlnx(n) - (step(w, -s) + parts)
    }

    /// The change of [`Lexicon::dl_dict`] if a separator between the words `w1` and `w2` were
    /// removed (`split = false`: one occurrence each of `w1` and `w2` replaced by one of `w`) or
    /// set (`split`: one `w` replaced by `w1` and `w2`), where `w` is spelled `w1` then `w2`;
    /// computed from the counts without changing them. Only words that enter or leave the
    /// dictionary change it, and since `w`'s letters are `w1`'s and `w2`'s, each of those two
    /// spellings changes the letter counts by a coefficient of -2..=2: when a word leaves as its
    /// two parts enter (or the reverse) the letters cancel, and the cost does not depend on the
    /// words' length. The single-site sampler's alternative, which is usually not taken.
    pub fn dict_delta(&mut self, [w, w1, w2]: [WordId; 3], split: bool) -> f64 {
        debug_assert!(
            self.letters(w).len() == self.letters(w1).len() + self.letters(w2).len()
                && self.letters(w).starts_with(self.letters(w1))
                && self.letters(w).ends_with(self.letters(w2)),
            "word {w} is not word {w1} then word {w2}"
        );
        let count = |id: WordId| self.counts[id as usize] as i64;
        // +1 if a word with count n enters the dictionary when its count changes by d, -1 if
        // it leaves it.
        let enters = |n: i64, d: i64| {
            debug_assert!(n + d >= 0, "removing a word more often than counted");
            i64::from(n + d > 0) - i64::from(n > 0)
        };
        // The change of each part's count; `w` changes by the opposite.
        let s = if split { 1 } else { -1 };
        let e = enters(count(w), -s);
        // Coefficients of w1's and of w2's letters, and the change of the number of types.
        let (c1, c2, types) = if w1 == w2 {
            let e1 = enters(count(w1), 2 * s);
            (2 * e + e1, 0, e + e1)
        } else {
            let (e1, e2) = (enters(count(w1), s), enters(count(w2), s));
            (e + e1, e + e2, e + e1 + e2)
        };
        if (c1, c2, types) == (0, 0, 0) {
            return 0.0;
        }
        let mut change = std::mem::take(&mut self.letter_change);
        let mut touched = std::mem::take(&mut self.touched);
        let mut dict_letters = self.n_dict_letters as i64 + i64::from(self.end_marker) * types;
        for (id, c) in [(w1, c1), (w2, c2)] {
            if c == 0 {
                continue;
            }
            let letters = self.letters(id);
            dict_letters += c * letters.len() as i64;
            for &a in letters {
                let a = a as usize;
                if a >= change.len() {
                    change.resize(a + 1, 0);
                }
                if change[a] == 0 {
                    touched.push(a as u32);
                }
                change[a] += c;
            }
        }
        // Σ #(a) ln #(a) over the letters whose count changes (a letter whose changes cancel
        // adds 0), and the end-of-word letter.
        let mut d_letters = 0.0;
        for &a in &touched {
            let m = self.letter_count(a);
            let m2 = (m as i64 + change[a as usize]) as u64;
            d_letters += xlnx(m2) - xlnx(m);
            change[a as usize] = 0;
        }
        touched.clear();
        self.letter_change = change;
        self.touched = touched;
        if self.end_marker && types != 0 {
            let t = self.n_types as i64;
            d_letters += xlnx((t + types) as u64) - xlnx(t as u64);
        }
        xlnx(dict_letters as u64) - xlnx(self.n_dict_letters) - d_letters
    }

    /// L(d), eq. 10, in nats.
    #[inline]
    pub fn dl_doc(&self) -> f64 {
        xlnx(self.n_tokens) - self.s_tokens
    }

    /// L(dict), eq. 12, in nats.
    #[inline]
    pub fn dl_dict(&self) -> f64 {
        xlnx(self.n_dict_letters) - self.s_letters
    }

    /// L(d) + L(dict) in nats.
    #[inline]
    pub fn dl_total(&self) -> f64 {
        self.dl_doc() + self.dl_dict()
    }

    /// Recomputes the two sums from the counts, removing floating-point drift of the running sums.
    pub fn refresh(&mut self) {
        self.s_tokens = self.counts.iter().map(|&n| xlnx(n)).sum();
        self.s_letters = self.letter_counts.iter().map(|&m| xlnx(m)).sum();
        if self.end_marker {
            self.s_letters += xlnx(self.n_types as u64);
        }
    }

    /// Drops the interned words whose count is 0 (ids change; counts and code lengths do not).
    /// Keeps memory bounded when the lexicon lives long (the streaming chunker).
    pub fn compact(&mut self) {
        let mut fresh = Lexicon {
            letter_counts: std::mem::take(&mut self.letter_counts),
            n_tokens: self.n_tokens,
            n_types: self.n_types,
            n_dict_letters: self.n_dict_letters,
            s_tokens: self.s_tokens,
            s_letters: self.s_letters,
            end_marker: self.end_marker,
            ..Lexicon::default()
        };
        for id in 0..self.spans.len() as WordId {
            let n = self.counts[id as usize];
            if n > 0 {
                let new = fresh.intern(self.letters(id));
                fresh.counts[new as usize] = n;
            }
        }
        *self = fresh;
    }

    /// The dictionary: every word with a positive count, with its letters, in id order.
    pub fn words(&self) -> impl Iterator<Item = (&[u32], u64)> + '_ {
        (0..self.spans.len() as WordId)
            .filter(|&id| self.counts[id as usize] > 0)
            .map(|id| (self.letters(id), self.counts[id as usize]))
    }
}

/// L(d) and L(dict) (nats) of a list of words computed from scratch, straight from eqs. 10-13:
/// the reference the incremental [`Lexicon`] is tested against.
pub fn description_length<'a>(
    words: impl IntoIterator<Item = &'a [u32]>,
    end_marker: bool,
) -> (f64, f64) {
    use std::collections::BTreeMap;
    let mut word_counts: BTreeMap<&[u32], u64> = BTreeMap::new();
    for w in words {
        *word_counts.entry(w).or_default() += 1;
    }
    let n: u64 = word_counts.values().sum();
    if n == 0 {
        return (0.0, 0.0);
    }
    let dl_doc = -word_counts
        .values()
        .map(|&c| c as f64 * (c as f64 / n as f64).ln())
        .sum::<f64>();
    let mut letter_counts: BTreeMap<u32, u64> = BTreeMap::new();
    for w in word_counts.keys() {
        for &a in *w {
            *letter_counts.entry(a).or_default() += 1;
        }
    }
    let mut letter_counts: Vec<u64> = letter_counts.into_values().collect();
    if end_marker {
        letter_counts.push(word_counts.len() as u64);
    }
    let m: u64 = letter_counts.iter().sum();
    let dl_dict = -letter_counts
        .iter()
        .map(|&c| c as f64 * (c as f64 / m as f64).ln())
        .sum::<f64>();
    (dl_doc, dl_dict)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn add_then_remove_restores_the_empty_lexicon() {
        let mut lex = Lexicon::new();
        let ab = lex.intern(&[0, 1]);
        let a = lex.intern(&[0]);
        lex.add(ab);
        lex.add(ab);
        lex.add(a);
        assert_eq!(lex.n_tokens(), 3);
        assert_eq!(lex.n_types(), 2);
        assert_eq!(lex.letter_count(0), 2);
        lex.remove(ab);
        lex.remove(a);
        lex.remove(ab);
        assert_eq!(lex.n_tokens(), 0);
        assert_eq!(lex.letter_count(0), 0);
        assert!(lex.dl_total().abs() < 1e-12);
    }

    proptest::proptest! {
        /// Setting or removing the separator between two words changes L(dict) and L(d) by
        /// what `dict_delta` and `doc_delta` predicted: words entering and leaving, a word split
        /// into two equal halves, letters shared by the parts.
        #[test]
        fn dict_and_doc_deltas_equal_the_change_of_the_flip(
            w1 in proptest::collection::vec(0u32..4, 1..6),
            w2 in proptest::collection::vec(0u32..4, 1..6),
            same in proptest::bool::ANY,
            others in proptest::collection::vec(proptest::collection::vec(0u32..4, 1..5), 0..4),
            counts in proptest::collection::vec(0u64..4, 7),
            split in proptest::bool::ANY,
            end_marker in proptest::bool::ANY,
        ) {
            let w2 = if same { w1.clone() } else { w2 };
            let w: Vec<u32> = w1.iter().chain(&w2).copied().collect();
            let mut lex = Lexicon::with_end_marker(end_marker);
            let ids = [lex.intern(&w), lex.intern(&w1), lex.intern(&w2)];
            let all: Vec<WordId> =
                ids.iter().copied().chain(others.iter().map(|o| lex.intern(o))).collect();
            for (&id, &n) in all.iter().zip(&counts) {
                for _ in 0..n {
                    lex.add(id);
                }
            }
            let (from, to): (Vec<WordId>, Vec<WordId>) =
                if split { (vec![ids[0]], vec![ids[1], ids[2]]) } else { (vec![ids[1], ids[2]], vec![ids[0]]) };
            for &v in &from {
                // Only what is counted can be removed.
                proptest::prop_assume!(from.iter().filter(|&&u| u == v).count() as u64 <= lex.count(v));
            }
            let predicted = lex.dict_delta(ids, split);
            let predicted_doc = lex.doc_delta(ids, split);
            let (before, before_doc) = (lex.dl_dict(), lex.dl_doc());
            for &v in &from {
                lex.remove(v);
            }
            for &v in &to {
                lex.add(v);
            }
            let actual = lex.dl_dict() - before;
            proptest::prop_assert!((predicted - actual).abs() < 1e-9 * (1.0 + before), "{} {}", predicted, actual);
            let actual_doc = lex.dl_doc() - before_doc;
            proptest::prop_assert!((predicted_doc - actual_doc).abs() < 1e-9 * (1.0 + before_doc), "{} {}", predicted_doc, actual_doc);
        }
    }

    #[test]
    fn short_and_long_words_intern_apart_and_alike() {
        let mut lex = Lexicon::new();
        let long: Vec<u32> = (0..16).collect();
        let words: [&[u32]; 7] = [&[], &[0], &[0, 0], &[1, 0], &[256], &long, &long[..15]];
        let ids: Vec<WordId> = words.iter().map(|w| lex.intern(w)).collect();
        assert_eq!(ids, (0..7).collect::<Vec<_>>());
        for (w, &id) in words.iter().zip(&ids) {
            assert_eq!(lex.intern(w), id);
            assert_eq!(lex.get(w), Some(id));
            assert_eq!(lex.letters(id), *w);
        }
        assert_eq!(lex.get(&[0, 1]), None);
        assert_eq!(pack(&[0]), Some(1));
        assert_eq!(pack(&[256]), None);
        assert_eq!(pack(&long), None);
    }

    #[test]
    fn compact_keeps_counts_and_lengths() {
        let mut lex = Lexicon::new();
        let ids: Vec<_> = [&[0u32, 1][..], &[2], &[0, 1, 2], &[1]]
            .iter()
            .map(|w| lex.intern(w))
            .collect();
        lex.add(ids[0]);
        lex.add(ids[2]);
        lex.add(ids[2]);
        let before = (lex.dl_doc(), lex.dl_dict());
        lex.compact();
        assert_eq!(lex.n_interned(), 2);
        assert_eq!((lex.dl_doc(), lex.dl_dict()), before);
        assert_eq!(lex.count(lex.get(&[0, 1, 2]).unwrap()), 2);
        assert!(lex.get(&[2]).is_none());
    }
}
