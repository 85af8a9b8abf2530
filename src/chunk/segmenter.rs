//! The separator bits over a corpus of letters and the lexicon of the words they make, kept
//! incrementally: the state both the batch sampler ([`super::gibbs`]) and the streaming chunker
//! ([`super::stream`]) move. [`Segmenter::sample_site`] is one Gibbs step of eq. 16: it removes
//! the words around a separator from the [`Lexicon`], evaluates L = L(d) + L(dict) with each
//! alternative added back and draws the separator. With the bigram objective
//! ([`Segmenter::with_bigram`]) L(d) is the bigram word code of [`super::bigram`] instead,
//! and a flip also moves the bigrams with the words before and after the site.

use rand::{Rng, RngExt};

use super::bigram::{BOUNDARY, BigramCode};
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
    /// The bigram word code, when the objective is `bigram` (L(d) of the lexicon is then unused).
    pub(super) bigram: Option<BigramCode>,
}

/// Each word's first and last letter (inclusive), in corpus order, from the separator bits.
fn word_spans(bound: &[bool]) -> impl Iterator<Item = (usize, usize)> + '_ {
    let mut start = 0;
    bound
        .iter()
        .enumerate()
        .filter(|(_, b)| **b)
        .map(move |(end, _)| {
            let span = (start, end);
            start = end + 1;
            span
        })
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
            bigram: None,
        };
        for doc in docs {
            seg.extend(doc, &mut init);
        }
        seg
    }

    /// Like [`Segmenter::new`], and with a (fresh) bigram code the objective is that code plus
    /// L(dict).
    pub fn with_bigram(
        docs: &[Vec<u32>],
        end_marker: bool,
        bigram: Option<BigramCode>,
        mut init: impl FnMut(usize) -> bool,
    ) -> Segmenter {
        let mut seg = Segmenter::new(&[], end_marker, |_| false);
        seg.bigram = bigram;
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
        let mut prev = BOUNDARY;
        for i in first..self.letters.len() {
            if self.bound[i] {
                let id = self.lex.intern(&self.letters[start..=i]);
                self.lex.add(id);
                self.start_id[start] = id;
                start = i + 1;
                if let Some(code) = &mut self.bigram {
                    code.add(prev, id);
                    prev = id;
                }
            }
        }
        if let Some(code) = &mut self.bigram
            && !doc.is_empty()
        {
            code.add(prev, BOUNDARY);
        }
    }

    /// Lets the separator after the last letter be sampled (it was a document end); the
    /// streaming chunker calls this before appending the next letter.
    pub(crate) fn unforce_last(&mut self) {
        debug_assert!(self.bigram.is_none(), "the streaming chunker is unigram");
        if let Some(f) = self.forced.last_mut() {
            *f = false;
        }
    }

    /// Removes the first `n` letters, which must end at a separator, with their words; a word
    /// for which `keep` returns true stays counted in the lexicon (a streaming chunker's memory
    /// of the words that left its history).
    pub(crate) fn drain_front(&mut self, n: usize, mut keep: impl FnMut(&[u32]) -> bool) {
        debug_assert!(self.bigram.is_none(), "the streaming chunker is unigram");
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
            self.compact();
        }
    }

    /// Drops the interned words with count 0 (word ids change; the code lengths do not).
    pub(crate) fn compact(&mut self) {
        self.lex.compact();
        // Ids changed: look the current words up again.
        for (start, end) in word_spans(&self.bound) {
            self.start_id[start] = self.lex.intern(&self.letters[start..=end]);
        }
        self.recount_bigrams();
    }

    /// Rebuilds the bigram counts from the current words (after their ids changed).
    fn recount_bigrams(&mut self) {
        let Some(mut code) = self.bigram.take() else {
            return;
        };
        let mut pairs = Vec::with_capacity(self.letters.len());
        let mut prev = BOUNDARY;
        for (start, end) in word_spans(&self.bound) {
            let id = self.start_id[start];
            pairs.push((prev, id));
            prev = id;
            if self.forced[end] {
                pairs.push((prev, BOUNDARY));
                prev = BOUNDARY;
            }
        }
        code.recount(pairs);
        self.bigram = Some(code);
    }

    /// The current words of each non-empty document, in order.
    pub fn doc_words(&self) -> Vec<Vec<&[u32]>> {
        let mut docs = vec![Vec::new()];
        for (start, end) in word_spans(&self.bound) {
            docs.last_mut()
                .expect("a document")
                .push(&self.letters[start..=end]);
            if self.forced[end] {
                docs.push(Vec::new());
            }
        }
        docs.pop();
        docs
    }

    /// The bigram code, if the objective is `bigram`.
    pub fn bigram(&self) -> Option<&BigramCode> {
        self.bigram.as_ref()
    }

    /// The code length of the words given the dictionary: L(d) (eq. 10), or the bigram word
    /// code's, nats.
    #[inline]
    pub fn dl_words(&self) -> f64 {
        match &self.bigram {
            Some(code) => code.dl_words(),
            None => self.lex.dl_doc(),
        }
    }

    /// L(dict), eq. 12, nats.
    #[inline]
    pub fn dl_dict(&self) -> f64 {
        self.lex.dl_dict()
    }

    /// The objective L: [`Segmenter::dl_words`] + L(dict), nats.
    #[inline]
    pub fn dl_total(&self) -> f64 {
        self.dl_words() + self.lex.dl_dict()
    }

    /// With the bigram objective, re-chooses the α that are not fixed as the grid values that
    /// minimise L for the current words ([`BigramCode::fit_alphas`], repeated until neither
    /// moves); a no-op for the unigram code, which has no parameter.
    pub fn fit_code(&mut self) {
        if let Some(code) = &mut self.bigram {
            for _ in 0..64 {
                if !code.fit_alphas() {
                    break;
                }
            }
        }
    }

    /// The word before the word starting at letter `s` (`BOUNDARY` at a document's start).
    #[inline]
    fn word_before(&self, s: usize) -> WordId {
        if s == 0 || self.forced[s - 1] {
            BOUNDARY
        } else {
            self.start_id[self.word_start(s - 1)]
        }
    }

    /// The word after the word ending at letter `e - 1` (`BOUNDARY` at a document's end).
    #[inline]
    fn word_after(&self, e: usize) -> WordId {
        if self.forced[e - 1] {
            BOUNDARY
        } else {
            self.start_id[e]
        }
    }

    /// The words before and after the span of site `i`'s words.
    #[inline]
    fn site_context(&self, i: usize) -> (WordId, WordId) {
        let (s, e) = (self.word_start(i), self.word_end(i + 1));
        (self.word_before(s), self.word_after(e))
    }

    /// The letters (dense).
    pub fn letters(&self) -> &[u32] {
        &self.letters
    }

    /// The current words, in corpus order.
    pub fn words(&self) -> impl Iterator<Item = &[u32]> + '_ {
        word_spans(&self.bound).map(|(start, end)| &self.letters[start..=end])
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

    #[inline]
    fn apply(&mut self, i: usize, b: bool, [w, w1, w2]: [WordId; 3]) {
        let s = self.word_start(i);
        let context = self.bigram.is_some().then(|| self.site_context(i));
        if let (Some((p, q)), Some(code)) = (context, &mut self.bigram) {
            let lex = &mut self.lex;
            if b {
                move_words(lex, code, p, q, &[w], false);
                move_words(lex, code, p, q, &[w1, w2], true);
                self.start_id[s] = w1;
                self.start_id[i + 1] = w2;
            } else {
                move_words(lex, code, p, q, &[w1, w2], false);
                move_words(lex, code, p, q, &[w], true);
                self.start_id[s] = w;
            }
            self.bound[i] = b;
            return;
        }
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
    ///
    /// The alternative's change of L is computed from the counts without moving them (the words'
    /// part: [`Lexicon::doc_delta`] or [`BigramCode::delta`]; the dictionary's:
    /// [`Lexicon::dict_delta`]), and the counts move only if the alternative is drawn.
    #[inline]
    pub fn sample_site(&mut self, i: usize, beta: f64, rng: &mut impl Rng) -> bool {
        debug_assert!(!self.forced[i], "separator {i} is forced");
        let ids = self.site_words(i);
        let [w, w1, w2] = ids;
        let was = self.bound[i];
        let words = match &self.bigram {
            Some(code) => {
                let (p, q) = self.site_context(i);
                let (from, to): (&[WordId], &[WordId]) = if was {
                    (&[w1, w2], &[w])
                } else {
                    (&[w], &[w1, w2])
                };
                code.delta(p, q, from, to)
            }
            None => self.lex.doc_delta(ids, !was),
        };
        let delta = words + self.lex.dict_delta(ids, !was);
        // L1 - L0: the alternative's change, seen from the state without the separator.
        let l1_minus_l0 = if was { -delta } else { delta };
        let b = if beta.is_infinite() {
            if l1_minus_l0 == 0.0 {
                was
            } else {
                l1_minus_l0 < 0.0
            }
        } else {
            // p(z=1) = e^{-βL1} / (e^{-βL0} + e^{-βL1}).
            let p1 = 1.0 / (1.0 + (beta * l1_minus_l0).exp());
            rng.random::<f64>() < p1
        };
        if b != was {
            self.apply(i, b, ids);
        }
        b != was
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
        debug_assert!(self.bigram.is_none(), "the streaming chunker is unigram");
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
        if let Some(code) = &mut self.bigram {
            code.refresh();
        }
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

/// Adds (`add`) or removes the words `ws` standing between `p` and `q`: their counts and the
/// bigrams `p ws[0]`, `ws[0] ws[1]`, ..., `ws[last] q`.
#[inline]
fn move_words(
    lex: &mut Lexicon,
    code: &mut BigramCode,
    p: WordId,
    q: WordId,
    ws: &[WordId],
    add: bool,
) {
    move_bigrams(code, p, q, ws, add);
    move_lexicon(lex, ws, add);
}

/// The bigrams of [`move_words`].
#[inline]
fn move_bigrams(code: &mut BigramCode, p: WordId, q: WordId, ws: &[WordId], add: bool) {
    let mut prev = p;
    for &w in ws.iter().chain(std::iter::once(&q)) {
        if add {
            code.add(prev, w);
        } else {
            code.remove(prev, w);
        }
        prev = w;
    }
}

/// The word counts of [`move_words`].
#[inline]
fn move_lexicon(lex: &mut Lexicon, ws: &[WordId], add: bool) {
    for &w in ws {
        if add {
            lex.add(w);
        } else {
            lex.remove(w);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn bigram_delta_equals_the_change_of_a_flip(
            docs in prop::collection::vec(prop::collection::vec(0u32..3, 1..10), 1..5),
            init in any::<u64>(),
            alpha0 in 0.1f64..1e3,
            alpha1 in 0.1f64..1e3,
        ) {
            let code = BigramCode::new(Some(alpha0), Some(alpha1));
            let mut seg = Segmenter::with_bigram(&docs, true, Some(code), |i| (init >> (i % 64)) & 1 == 1);
            for i in seg.free_sites() {
                let [w, w1, w2] = seg.site_words(i);
                let (p, q) = seg.site_context(i);
                let was = seg.bound[i];
                let (from, to): (&[WordId], &[WordId]) =
                    if was { (&[w1, w2], &[w]) } else { (&[w], &[w1, w2]) };
                let predicted = seg.bigram().unwrap().delta(p, q, from, to);
                let before = seg.dl_words();
                seg.set(i, !was);
                let actual = seg.dl_words() - before;
                prop_assert!((predicted - actual).abs() < 1e-9 * (1.0 + before.abs()), "{} {}", predicted, actual);
                // Every other site is flipped back, so contexts change between sites.
                if i % 2 == 0 {
                    seg.set(i, was);
                }
            }
        }
    }
}
