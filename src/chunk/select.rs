//! The choice made by `[chunker] objective = "auto"`: of the segmentations found by a chain
//! under the study's unigram code and by a chain under the bigram code, keep the one that
//! describes the corpus in fewer nats.
//!
//! The two chains' own objectives cannot be compared with each other: the study's L(d)
//! (eqs. 10-11) prices each word at its relative count in the very sample being priced (a
//! maximum-likelihood plug-in, which does not pay for the counts themselves), and the bigram
//! chain's code has α fixed for the search. So each segmentation is priced again, by proper
//! sequential codes of the same message (the words of every document and where each document
//! ends), with their parameters chosen by MDL:
//!
//! - the Dirichlet-process unigram code (a Chinese restaurant of concentration α, one table per
//!   word, as the bigram code's levels):
//!   `ln Γ(N + α) - ln Γ(α) - K ln α - Σ_w ln Γ(#(w))` over the N word tokens and one
//!   end-of-document token per document, K types;
//! - the hierarchical Dirichlet-process bigram code of [`super::bigram`];
//!
//! each at the α of the grid 2^(k/4) ([`super::bigram::ALPHA_GRID`]) that minimises it, plus
//! the same dictionary code L(dict) (eqs. 12-13) for the words spelled. A segmentation's
//! description length is the shorter of the two codes plus `ln 2` for saying which; the grid
//! indices cost the same for every segmentation and are left out. The chain whose segmentation
//! has the shorter description length is kept: a corpus whose words depend on their neighbours
//! (the collocations of child-directed speech) is described better by the bigram chain's words,
//! a corpus of unit motions among background letters by the unigram chain's (docs/chunking.md,
//! "Choosing the code by description length").

use statrs::function::gamma::ln_gamma;

use super::bigram::{BOUNDARY, BigramCode, grid_argmin};
use super::mdl::Lexicon;

/// A segmentation priced by the codes of the choice (nats).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Description {
    /// The Dirichlet-process unigram code of the words and document ends at its best α.
    pub unigram: f64,
    /// That α.
    pub unigram_alpha: f64,
    /// The bigram code of the words and document ends at its best α₀, α₁.
    pub bigram: f64,
    /// Those α₀, α₁.
    pub bigram_alphas: [f64; 2],
    /// L(dict) of the segmentation's dictionary (eqs. 12-13), common to both codes.
    pub dict: f64,
}

impl Description {
    /// The description length: the shorter code, `ln 2` to say which, and L(dict).
    pub fn length(&self) -> f64 {
        self.unigram.min(self.bigram) + std::f64::consts::LN_2 + self.dict
    }
}

/// Prices the segmentation of `docs` (letter symbols) whose words end at `word_ends` (per
/// document, exclusive ends, as in [`super::ChunkResult`]), with `dict` its L(dict).
pub fn describe(docs: &[Vec<u32>], word_ends: &[Vec<usize>], dict: f64) -> Description {
    let mut lex = Lexicon::new();
    let mut code = BigramCode::new(None, None);
    let mut n_docs = 0;
    for (doc, ends) in docs.iter().zip(word_ends) {
        if ends.is_empty() {
            continue;
        }
        n_docs += 1;
        let (mut start, mut prev) = (0, BOUNDARY);
        for &end in ends {
            let id = lex.intern(&doc[start..end]);
            lex.add(id);
            code.add(prev, id);
            (start, prev) = (end, id);
        }
        code.add(prev, BOUNDARY);
    }
    code.refresh();
    let counts = lex.words().map(|(_, n)| n);
    let (unigram, unigram_alpha) = unigram_code(counts.chain([n_docs]));
    let (bigram, bigram_alphas) = code.grid_minimum();
    Description {
        unigram,
        unigram_alpha,
        bigram,
        bigram_alphas,
        dict,
    }
}

/// The Dirichlet-process unigram code of tokens with these type counts (zero counts ignored),
/// minimised over α on [`super::bigram::ALPHA_GRID`]: `(length, α)`.
pub fn unigram_code(counts: impl IntoIterator<Item = u64>) -> (f64, f64) {
    let (mut n, mut k, mut ln_fact) = (0u64, 0u64, 0.0);
    for c in counts.into_iter().filter(|&c| c > 0) {
        n += c;
        k += 1;
        ln_fact += ln_gamma(c as f64);
    }
    grid_argmin(|a| ln_gamma(n as f64 + a) - ln_gamma(a) - k as f64 * a.ln() - ln_fact)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chunk::bigram::{ALPHA_GRID, alpha_at, words_code_length};

    /// -ln of the probability of `tokens` read one at a time from a Chinese restaurant of
    /// concentration `alpha`, every token of a type at the type's one table: the type's first
    /// token opens it with probability α / (i + α), a later one joins it with m / (i + α), m
    /// the type's earlier tokens (i tokens read before).
    fn sequential(tokens: &[u32], alpha: f64) -> f64 {
        let mut seen: std::collections::BTreeMap<u32, u64> = Default::default();
        let mut l = 0.0;
        for (i, t) in tokens.iter().enumerate() {
            let m = seen.entry(*t).or_insert(0);
            let p = if *m == 0 { alpha } else { *m as f64 } / (i as f64 + alpha);
            l -= p.ln();
            *m += 1;
        }
        l
    }

    #[test]
    fn the_unigram_code_is_the_chinese_restaurant_read_one_token_at_a_time() {
        let tokens = [3, 1, 3, 3, 2, 1, 3, 0, 0, 3, 1];
        let mut counts = [0u64; 4];
        for &t in &tokens {
            counts[t as usize] += 1;
        }
        let (l, a) = unigram_code(counts);
        let best = ALPHA_GRID
            .map(|k| sequential(&tokens, alpha_at(k)))
            .fold(f64::INFINITY, f64::min);
        assert!((l - best).abs() < 1e-9, "{l} against {best}");
        assert!((sequential(&tokens, a) - l).abs() < 1e-9);
        // Order does not matter, and a zero count is no type.
        let (l2, _) = unigram_code([0, counts[3], 0, counts[1], counts[0], counts[2]]);
        assert!((l2 - l).abs() < 1e-9);
    }

    #[test]
    fn a_description_prices_words_and_document_ends_at_the_best_grid_alphas() {
        // Documents "ab|c|ab", "c|ab", "ab|ab|c" over letters a=0, b=1, c=2.
        let docs = vec![vec![0, 1, 2, 0, 1], vec![2, 0, 1], vec![0, 1, 0, 1, 2]];
        let ends = vec![vec![2, 3, 5], vec![1, 3], vec![2, 4, 5]];
        let d = describe(&docs, &ends, 7.5);
        let (ab, c) = ("ab", "c");
        let words = vec![vec![ab, c, ab], vec![c, ab], vec![ab, ab, c]];
        let mut best = (f64::INFINITY, [0.0; 2]);
        for k0 in ALPHA_GRID {
            for k1 in ALPHA_GRID {
                let (a0, a1) = (alpha_at(k0), alpha_at(k1));
                let l = words_code_length(&words, a0, a1);
                if l < best.0 {
                    best = (l, [a0, a1]);
                }
            }
        }
        assert!(
            (d.bigram - best.0).abs() < 1e-9,
            "{} against {}",
            d.bigram,
            best.0
        );
        assert_eq!(d.bigram_alphas, best.1);
        // The unigram code: 5 "ab", 3 "c" and 3 document ends.
        let (u, _) = unigram_code([5, 3, 3]);
        assert!((d.unigram - u).abs() < 1e-12);
        assert_eq!(d.dict, 7.5);
        let expect = d.unigram.min(d.bigram) + std::f64::consts::LN_2 + 7.5;
        assert!((d.length() - expect).abs() < 1e-12);
        // Empty documents are not priced.
        let mut docs2 = docs.clone();
        docs2.push(Vec::new());
        let mut ends2 = ends.clone();
        ends2.push(Vec::new());
        assert_eq!(describe(&docs2, &ends2, 7.5), d);
    }
}
