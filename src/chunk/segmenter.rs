//! The separator bits over a corpus of letters and the lexicon of the words they make, kept
//! incrementally: the state both the batch sampler ([`super::gibbs`]) and the streaming chunker
//! ([`super::stream`]) move. [`Segmenter::sample_site`] is one Gibbs step of eq. 16: it removes
//! the words around a separator from the [`Lexicon`], evaluates L = L(d) + L(dict) with each
//! alternative added back and draws the separator.

use rand::{Rng, RngExt};

use super::mdl::{Lexicon, WordId};

/// Separator bits over a corpus of letters, with the lexicon of the words they make.
#[derive(Debug, Clone)]
pub struct Segmenter {
    pub(super) letters: Vec<u32>,
    /// `bound[i]`: a separator after letter `i`.
    pub(super) bound: Vec<bool>,
    /// `forced[i]`: letter `i` ends a document (its separator never changes).
    pub(super) forced: Vec<bool>,
    /// `start_id[s]`: the id of the word starting at letter `s` (meaningful only where a word
    /// starts), so the current words around a site need no lookup.
    pub(super) start_id: Vec<WordId>,
    pub(super) lex: Lexicon,
}

impl Segmenter {
    /// A segmenter over documents of dense letters with the given separators (`bound[i]` after
    /// letter `i` of the concatenated documents; document ends are set regardless).
    pub fn new(
        docs: &[Vec<u32>],
        end_marker: bool,
        mut init: impl FnMut(usize) -> bool,
    ) -> Segmenter {
        let n: usize = docs.iter().map(Vec::len).sum();
        let mut seg = Segmenter {
            letters: Vec::with_capacity(n),
            bound: Vec::with_capacity(n),
            forced: Vec::with_capacity(n),
            start_id: Vec::with_capacity(n),
            lex: Lexicon::with_end_marker(end_marker),
        };
        for doc in docs {
            seg.extend(doc, &mut init);
        }
        seg
    }

    /// Appends a document (its last letter ends it).
    pub fn extend(&mut self, doc: &[u32], mut init: impl FnMut(usize) -> bool) {
        let first = self.letters.len();
        for (k, &a) in doc.iter().enumerate() {
            let i = first + k;
            let last = k + 1 == doc.len();
            self.letters.push(a);
            self.forced.push(last);
            self.bound.push(last || init(i));
            self.start_id.push(WordId::MAX);
        }
        let mut start = first;
        for i in first..self.letters.len() {
            if self.bound[i] {
                let id = self.lex.intern(&self.letters[start..=i]);
                self.lex.add(id);
                self.start_id[start] = id;
                start = i + 1;
            }
        }
    }

    /// Lets the separator after the last letter be sampled (it was a document end); the
    /// streaming chunker calls this before appending the next letter.
    pub(crate) fn unforce_last(&mut self) {
        if let Some(f) = self.forced.last_mut() {
            *f = false;
        }
    }

    /// Removes the first `n` letters, which must end at a separator, with their words; a word
    /// for which `keep` returns true stays counted in the lexicon (a streaming chunker's memory
    /// of the words that left its history).
    pub(crate) fn drain_front(&mut self, n: usize, mut keep: impl FnMut(&[u32]) -> bool) {
        debug_assert!(
            n == 0 || self.bound[n - 1],
            "drain_front({n}) splits a word"
        );
        let mut start = 0;
        for i in 0..n {
            if self.bound[i] {
                let word = &self.letters[start..=i];
                if !keep(word) {
                    let id = self.lex.intern(word);
                    self.lex.remove(id);
                }
                start = i + 1;
            }
        }
        self.letters.drain(..n);
        self.bound.drain(..n);
        self.forced.drain(..n);
        self.start_id.drain(..n);
    }

    /// Drops interned words with count 0 when they outnumber the live ones (bounded memory).
    pub(crate) fn compact_if_sparse(&mut self) {
        if self.lex.n_interned() > 4 * self.lex.n_types() + 1024 {
            self.lex.compact();
            // Ids changed: look the current words up again.
            let mut start = 0;
            for i in 0..self.letters.len() {
                if self.bound[i] {
                    self.start_id[start] = self.lex.intern(&self.letters[start..=i]);
                    start = i + 1;
                }
            }
        }
    }

    /// The letters (dense).
    pub fn letters(&self) -> &[u32] {
        &self.letters
    }

    /// The current words, in corpus order.
    pub fn words(&self) -> impl Iterator<Item = &[u32]> + '_ {
        let mut start = 0;
        (0..self.letters.len())
            .filter(|&i| self.bound[i])
            .map(move |i| {
                let w = &self.letters[start..=i];
                start = i + 1;
                w
            })
    }

    /// The separator bits.
    pub fn bounds(&self) -> &[bool] {
        &self.bound
    }

    /// Whether the separator after letter `i` is forced (a document end).
    pub fn is_forced(&self, i: usize) -> bool {
        self.forced[i]
    }

    /// The lexicon of the current words.
    pub fn lexicon(&self) -> &Lexicon {
        &self.lex
    }

    /// First letter of the word containing letter `i`.
    #[inline]
    pub fn word_start(&self, i: usize) -> usize {
        let mut s = i;
        while s > 0 && !self.bound[s - 1] {
            s -= 1;
        }
        s
    }

    /// One past the last letter of the word containing letter `i`.
    #[inline]
    pub fn word_end(&self, i: usize) -> usize {
        let mut e = i;
        while !self.bound[e] {
            e += 1;
        }
        e + 1
    }

    /// The ids of the words around separator `i`: the merged word and the two split words
    /// (the current ones come from `start_id`, only the alternative is looked up).
    #[inline]
    pub(super) fn site_words(&mut self, i: usize) -> [WordId; 3] {
        let (s, e) = (self.word_start(i), self.word_end(i + 1));
        let ids = if self.bound[i] {
            [
                self.lex.intern(&self.letters[s..e]),
                self.start_id[s],
                self.start_id[i + 1],
            ]
        } else {
            [
                self.start_id[s],
                self.lex.intern(&self.letters[s..=i]),
                self.lex.intern(&self.letters[i + 1..e]),
            ]
        };
        debug_assert_eq!(self.lex.letters(ids[0]), &self.letters[s..e]);
        debug_assert_eq!(self.lex.letters(ids[1]), &self.letters[s..=i]);
        debug_assert_eq!(self.lex.letters(ids[2]), &self.letters[i + 1..e]);
        ids
    }

    /// L(d) + L(dict) without (`.0`) and with (`.1`) separator `i`, leaving the state as it was.
    #[inline]
    fn cost_both(&mut self, i: usize, [w, w1, w2]: [WordId; 3]) -> (f64, f64) {
        if self.bound[i] {
            self.lex.remove(w1);
            self.lex.remove(w2);
        } else {
            self.lex.remove(w);
        }
        self.lex.add(w);
        let l0 = self.lex.dl_total();
        self.lex.remove(w);
        self.lex.add(w1);
        self.lex.add(w2);
        let l1 = self.lex.dl_total();
        if !self.bound[i] {
            self.lex.remove(w1);
            self.lex.remove(w2);
            self.lex.add(w);
        }
        (l0, l1)
    }

    #[inline]
    fn apply(&mut self, i: usize, b: bool, [w, w1, w2]: [WordId; 3]) {
        let s = self.word_start(i);
        if b {
            self.lex.remove(w);
            self.lex.add(w1);
            self.lex.add(w2);
            self.start_id[s] = w1;
            self.start_id[i + 1] = w2;
        } else {
            self.lex.remove(w1);
            self.lex.remove(w2);
            self.lex.add(w);
            self.start_id[s] = w;
        }
        self.bound[i] = b;
    }

    /// Sets separator `i` (not forced) to `b`, updating the counts.
    pub fn set(&mut self, i: usize, b: bool) {
        debug_assert!(!self.forced[i], "separator {i} is forced");
        if self.bound[i] != b {
            let ids = self.site_words(i);
            self.apply(i, b, ids);
        }
    }

    /// Resamples separator `i` (not forced) from its conditional at inverse temperature `beta`;
    /// `beta = ∞` takes the lower L (keeping the current bit on a tie). Returns whether it changed.
    #[inline]
    pub fn sample_site(&mut self, i: usize, beta: f64, rng: &mut impl Rng) -> bool {
        debug_assert!(!self.forced[i], "separator {i} is forced");
        let ids = self.site_words(i);
        let (l0, l1) = self.cost_both(i, ids);
        let b = if beta.is_infinite() {
            if l1 == l0 { self.bound[i] } else { l1 < l0 }
        } else {
            // p(z=1) = e^{-βL1} / (e^{-βL0} + e^{-βL1}).
            let p1 = 1.0 / (1.0 + (beta * (l1 - l0)).exp());
            rng.random::<f64>() < p1
        };
        let changed = b != self.bound[i];
        if changed {
            self.apply(i, b, ids);
        }
        changed
    }

    /// The positions whose separator is free (not a document end).
    pub fn free_sites(&self) -> Vec<usize> {
        (0..self.letters.len())
            .filter(|&i| !self.forced[i])
            .collect()
    }

    /// Adds `n` occurrences of a word that is not in the letters (remembered from a history
    /// that was dropped) to the lexicon.
    pub(crate) fn remember(&mut self, word: &[u32], n: u64) {
        let id = self.lex.intern(word);
        for _ in 0..n {
            self.lex.add(id);
        }
    }

    /// Removes `n` remembered occurrences of `word` (added by [`Segmenter::remember`] or kept by
    /// [`Segmenter::drain_front`]) from the lexicon.
    pub(crate) fn forget(&mut self, word: &[u32], n: u64) {
        let id = self.lex.intern(word);
        for _ in 0..n {
            self.lex.remove(id);
        }
    }

    /// Recomputes the lexicon's sums (removes floating-point drift).
    pub fn refresh(&mut self) {
        self.lex.refresh();
    }

    /// Replaces all separators (a saved sample) and recounts.
    pub fn restore(&mut self, bound: &[bool]) {
        debug_assert_eq!(bound.len(), self.bound.len());
        for (i, &b) in bound.iter().enumerate() {
            if !self.forced[i] && self.bound[i] != b {
                self.set(i, b);
            }
        }
        self.refresh();
    }
}
