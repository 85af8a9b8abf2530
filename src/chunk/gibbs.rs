//! The Gibbs sampler over separator bits (seed study sec. 3.2, eqs. 14-16).
//!
//! `z_l = 1` puts a separator after letter `l`. The last letter of every document always carries
//! one (documents never share a word). Sampling `z_l` given the rest only changes the words
//! around `l`: either one word `w = [s, e)` (no separator) or the two words `w1 = [s, l]` and
//! `w2 = [l+1, e)` (separator). [`Segmenter::sample_site`] computes L₁ - L₀ (L = L(d) + L(dict))
//! from the counts of the [`Lexicon`](super::mdl::Lexicon) without changing them, draws `z_l = 1`
//! with probability `1 / (1 + exp(β (L₁ - L₀)))`, and moves the counts only if `z_l` changes.
//! Finding `s` and `e` and hashing the words costs O(word length); the pricing is O(1) plus the
//! letters of a part whose dictionary entry changes without the other's (O(length)), and so is a
//! move.
//!
//! [`chunk_corpus`] runs `restarts` chains of `sweeps` sweeps (random or sequential scan), with
//! an optional geometric annealing of β over the first `anneal_sweeps` sweeps, optional
//! zero-temperature sweeps at the end (accept a flip only if it lowers L), and keeps the sample
//! with the lowest L over all sweeps and restarts (the seed's ẑ).

use std::collections::BTreeMap;

use rand::seq::SliceRandom;
use rand::{Rng, RngExt};

use super::bigram::BigramCode;
use super::mdl::{FxHashMap, WordId};
use super::segmenter::Segmenter;
use super::select;
use crate::config::{ChunkInit, ChunkObjective, ChunkerConfig, ScanOrder};

/// One sweep's description lengths.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TracePoint {
    /// The restart (chain), from 0.
    pub restart: usize,
    /// The sweep within the restart, from 0.
    pub sweep: usize,
    /// β used in this sweep (`inf` for a zero-temperature sweep).
    pub beta: f64,
    /// L(d), nats, after the sweep.
    pub dl_doc: f64,
    /// L(dict), nats, after the sweep.
    pub dl_dict: f64,
    /// L(d) + L(dict).
    pub dl_total: f64,
    /// Separators that changed in the sweep.
    pub flips: usize,
}

/// A dictionary entry of the best sample.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct DictEntry {
    /// The word's letters (the input symbols).
    pub letters: Vec<u32>,
    /// Its count in the segmented corpus.
    pub count: u64,
}

/// The chunker's result: the lowest-L sample.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ChunkResult {
    /// Per document, the exclusive end of each word in letters (the last equals the length).
    pub word_ends: Vec<Vec<usize>>,
    /// Every word of the best sample with its count, by count descending then letters.
    pub dictionary: Vec<DictEntry>,
    /// L(d), L(dict) and their sum after every sweep of every restart.
    pub trace: Vec<TracePoint>,
    /// The lowest L(d) + L(dict) seen (that of `word_ends`).
    pub best_total: f64,
    /// L(d) of the best sample.
    pub best_dl_doc: f64,
    /// L(dict) of the best sample.
    pub best_dl_dict: f64,
    /// The L of the initial segmentation of the first restart.
    pub initial_total: f64,
    /// With the bigram code: α₀ and α₁ of the bigram code at the best sample.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bigram_alphas: Option<[f64; 2]>,
    /// The code the words were found under (`unigram` or `bigram`; with `objective = "auto"`,
    /// the kept chain's).
    #[serde(default = "unigram")]
    pub objective: ChunkObjective,
    /// With `objective = "auto"`: each chain's segmentation priced by [`super::select`]
    /// (unigram chain first); the result is the one with the shorter description length.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub candidates: Vec<Candidate>,
}

/// One chain of `objective = "auto"` and how its segmentation was priced.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Candidate {
    /// The code the chain searched (`unigram` or `bigram`).
    pub objective: ChunkObjective,
    /// Its segmentation under the codes of the choice.
    pub description: select::Description,
}

/// The objective of a result saved before results named theirs.
fn unigram() -> ChunkObjective {
    ChunkObjective::Unigram
}

impl ChunkResult {
    /// The words of document `doc` as letter ranges.
    pub fn words(&self, doc: usize) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        let ends = &self.word_ends[doc];
        ends.iter()
            .enumerate()
            .map(move |(k, &e)| if k == 0 { 0 } else { ends[k - 1] }..e)
    }
}

/// β of sweep `sweep` under the config's annealing schedule: geometric from `beta_start` to
/// `beta` over the first `anneal_sweeps` sweeps, `beta` afterwards.
pub fn beta_at(config: &ChunkerConfig, sweep: usize) -> f64 {
    if sweep < config.anneal_sweeps {
        let t = sweep as f64 / config.anneal_sweeps as f64;
        config.beta_start * (config.beta / config.beta_start).powf(t)
    } else {
        config.beta
    }
}

/// Letters of documents mapped to dense indices `0..n` (sorted symbol order), and back.
pub(crate) fn densify(docs: &[Vec<u32>]) -> (Vec<Vec<u32>>, Vec<u32>) {
    let mut index: BTreeMap<u32, u32> = docs.iter().flatten().map(|&a| (a, 0)).collect();
    let symbols: Vec<u32> = index.keys().copied().collect();
    for (k, v) in index.values_mut().enumerate() {
        *v = k as u32;
    }
    let dense = docs
        .iter()
        .map(|d| d.iter().map(|a| index[a]).collect())
        .collect();
    (dense, symbols)
}

/// One sweep over `sites` at inverse temperature `beta`, then the lexicon's upkeep (compaction
/// when sparse, sums recomputed); returns the number of flips.
pub fn sweep(
    seg: &mut Segmenter,
    sites: &mut [usize],
    order: ScanOrder,
    beta: f64,
    rng: &mut impl Rng,
) -> usize {
    let flips = scan(seg, sites, order, beta, rng);
    seg.compact_if_sparse();
    seg.refresh();
    flips
}

/// Each of `sites` resampled once, in `order`, at inverse temperature `beta` (the single-site
/// Gibbs pass of [`sweep`], without its upkeep); returns the number of flips.
pub(crate) fn scan(
    seg: &mut Segmenter,
    sites: &mut [usize],
    order: ScanOrder,
    beta: f64,
    rng: &mut impl Rng,
) -> usize {
    match order {
        ScanOrder::Random => sites.shuffle(rng),
        // Block sweeps shuffle `sites`; restore left-to-right order (cheap when sorted).
        ScanOrder::Sequential => sites.sort_unstable(),
    }
    let mut flips = 0;
    for &i in sites.iter() {
        flips += usize::from(seg.sample_site(i, beta, rng));
    }
    flips
}

/// Whether a word with `len` letters currently starts at `p` and ends at a separator.
#[inline]
fn is_word_at(bound: &[bool], p: usize, len: usize) -> bool {
    (p == 0 || bound[p - 1])
        && p + len <= bound.len()
        && bound[p + len - 1]
        && !bound[p..p + len - 1].iter().any(|&b| b)
}

/// `NONE` in the second slot of an occurrence key: the occurrence of a single word.
const NONE: WordId = WordId::MAX;

/// One sweep of type-based block moves (Liang, Jordan and Klein 2010, "Type-based MCMC"):
/// visiting the sites in random order, each unvisited site `i` with merged word `w = w1 w2`
/// gathers every non-overlapping place where the same letters currently read either `w` or
/// `w1 | w2`, and all of them are resampled jointly: the number `m` of them split is drawn from
/// `p(m) ∝ C(n, m) exp(-β L(m))` (all places are exchangeable, so L depends only on `m`), and
/// a random `m` of them get the separator. One move can split or merge a word type everywhere
/// at once, which single-site Gibbs does only through a long uphill path of single flips.
///
/// The occurrence index is built at the start of the sweep and updated with the words the
/// moves create (not with the new neighbour pairs they create), so a block may miss places
/// that became eligible during the sweep: the move is a search move for the lowest L (the
/// sampler keeps the best sample) rather than an exact Gibbs step. Returns the number of
/// separators that changed.
pub fn type_sweep(
    seg: &mut Segmenter,
    sites: &mut [usize],
    beta: f64,
    rng: &mut impl Rng,
) -> usize {
    let n_letters = seg.letters.len();
    let mut occ = occurrence_index(seg);
    sites.shuffle(rng);
    let mut visited = vec![false; n_letters];
    let mut flips = 0;
    let mut cands: Vec<(usize, bool)> = Vec::new();
    let mut block: Vec<(usize, bool)> = Vec::new();
    let mut ln_p: Vec<f64> = Vec::new();
    for &i in sites.iter() {
        if visited[i] {
            continue;
        }
        let site = BlockSite::at(seg, i);
        block_places(seg, &occ, &site, &mut cands, &mut block);
        let n = block.len();
        for &(p, _) in &block {
            visited[p + site.len1 - 1] = true;
        }
        let m = if seg.bigram.is_some() {
            block.shuffle(rng);
            ln_split_counts_by_flips(seg, &site, &block, beta, &mut ln_p);
            let m = sample_index(&ln_p, beta.is_infinite(), rng);
            for &(p, _) in &block[m..] {
                seg.set(p + site.len1 - 1, false);
            }
            m
        } else {
            ln_split_counts(seg, &site, &block, beta, &mut ln_p);
            let m = sample_index(&ln_p, beta.is_infinite(), rng);
            for _ in m..n {
                seg.lex.remove(site.w1);
                seg.lex.remove(site.w2);
                seg.lex.add(site.w);
            }
            block.shuffle(rng);
            m
        };
        flips += set_block(seg, &mut occ, &site, &block, m);
    }
    seg.refresh();
    flips
}

/// Where each word and each pair of adjacent words (not across a forced separator) currently
/// starts: `(w, NONE)` lists the starts of word `w`, `(w1, w2)` those of `w1` followed by `w2`.
fn occurrence_index(seg: &mut Segmenter) -> FxHashMap<(WordId, WordId), Vec<u32>> {
    let mut occ: FxHashMap<(WordId, WordId), Vec<u32>> = FxHashMap::default();
    let mut prev: Option<(WordId, usize)> = None;
    let mut start = 0;
    for i in 0..seg.letters.len() {
        if seg.bound[i] {
            let id = seg.lex.intern(&seg.letters[start..=i]);
            occ.entry((id, NONE)).or_default().push(start as u32);
            if let Some((pid, pstart)) = prev {
                occ.entry((pid, id)).or_default().push(pstart as u32);
            }
            prev = if seg.forced[i] {
                None
            } else {
                Some((id, start))
            };
            start = i + 1;
        }
    }
    occ
}

/// The site of a type-block move: the merged word `w` starting at `start`, `len` letters long,
/// and its halves `w1` (the first `len1` letters, up to the site) and `w2`.
struct BlockSite {
    /// The merged word's first letter.
    start: usize,
    /// The merged word's length in letters.
    len: usize,
    /// The first half's length in letters: the site is letter `start + len1 - 1`.
    len1: usize,
    /// The merged word.
    w: WordId,
    /// The first half.
    w1: WordId,
    /// The second half.
    w2: WordId,
}

impl BlockSite {
    /// The words around site `i` (a separator after letter `i` or not).
    fn at(seg: &mut Segmenter, i: usize) -> Self {
        let (s, e) = (seg.word_start(i), seg.word_end(i + 1));
        let [w, w1, w2] = seg.site_words(i);
        BlockSite {
            start: s,
            len: e - s,
            len1: i + 1 - s,
            w,
            w1,
            w2,
        }
    }
}

/// Fills `block` with the places moved together with `site`: the site's own span first
/// (with whether it is split now), then, left to right, every place in `occ` where the same
/// letters read `w` or `w1 | w2` and that overlaps neither the site nor a place taken before.
/// `cands` is scratch space.
fn block_places(
    seg: &Segmenter,
    occ: &FxHashMap<(WordId, WordId), Vec<u32>>,
    site: &BlockSite,
    cands: &mut Vec<(usize, bool)>,
    block: &mut Vec<(usize, bool)>,
) {
    let BlockSite {
        start: s,
        len,
        len1,
        w,
        w1,
        w2,
    } = *site;
    cands.clear();
    if let Some(ps) = occ.get(&(w, NONE)) {
        for &p in ps {
            let p = p as usize;
            if p != s && is_word_at(&seg.bound, p, len) {
                cands.push((p, false));
            }
        }
    }
    if let Some(ps) = occ.get(&(w1, w2)) {
        for &p in ps {
            let p = p as usize;
            if p != s
                && is_word_at(&seg.bound, p, len1)
                && is_word_at(&seg.bound, p + len1, len - len1)
            {
                cands.push((p, true));
            }
        }
    }
    cands.sort_unstable();
    block.clear();
    block.push((s, seg.bound[s + len1 - 1]));
    let mut free_from = 0;
    for &(p, split) in &cands[..] {
        // Keep non-overlapping places: the site's own span first, then left to right.
        let clear_of_site = p + len <= s || p >= s + len;
        if p >= free_from && clear_of_site {
            block.push((p, split));
            free_from = p + len;
        }
    }
}

/// Takes the `block`'s words out of the lexicon and fills `ln_p[m]`, for `m` = 0 ..= n of
/// the n places split, with ln C(n, m) - β L(m) (-L(m) when β is infinite). The lexicon is
/// left with all n places split.
fn ln_split_counts(
    seg: &mut Segmenter,
    site: &BlockSite,
    block: &[(usize, bool)],
    beta: f64,
    ln_p: &mut Vec<f64>,
) {
    let BlockSite { w, w1, w2, .. } = *site;
    let n = block.len();
    for &(_, split) in block {
        if split {
            seg.lex.remove(w1);
            seg.lex.remove(w2);
        } else {
            seg.lex.remove(w);
        }
    }
    for _ in 0..n {
        seg.lex.add(w);
    }
    fill_ln_split(n, beta, ln_p, |m| {
        if m > 0 {
            seg.lex.remove(w);
            seg.lex.add(w1);
            seg.lex.add(w2);
        }
        seg.lex.dl_total()
    });
}

/// `ln_p[m]` = ln C(n, m) - β L(m) (-L(m) when β is infinite) for m = 0 ..= n, where
/// `split_and_dl(m)` splits the m-th place (none for m = 0) and returns L after it.
fn fill_ln_split(
    n: usize,
    beta: f64,
    ln_p: &mut Vec<f64>,
    mut split_and_dl: impl FnMut(usize) -> f64,
) {
    ln_p.clear();
    let mut ln_choose = 0.0;
    for m in 0..=n {
        if m > 0 {
            ln_choose += ((n - m + 1) as f64 / m as f64).ln();
        }
        let l = split_and_dl(m);
        ln_p.push(if beta.is_infinite() {
            -l
        } else {
            ln_choose - beta * l
        });
    }
}

/// [`ln_split_counts`] under the bigram objective, where L depends on which places are split
/// (each place has its own neighbouring words), not only on how many: `ln_p[m]` is ln C(n, m) -
/// β L with the first `m` places of the (shuffled) `block` split, each reached by flipping the
/// place's separator (a search move, as the block sweep is). The segmenter is left with all n
/// places split.
fn ln_split_counts_by_flips(
    seg: &mut Segmenter,
    site: &BlockSite,
    block: &[(usize, bool)],
    beta: f64,
    ln_p: &mut Vec<f64>,
) {
    let n = block.len();
    for &(p, _) in block {
        seg.set(p + site.len1 - 1, false);
    }
    fill_ln_split(n, beta, ln_p, |m| {
        if m > 0 {
            seg.set(block[m - 1].0 + site.len1 - 1, true);
        }
        seg.dl_total()
    });
}

/// Splits the first `m` places of `block` (shuffled) and merges the rest: their separators and
/// word ids, and in `occ` the words a changed place creates. Returns the number of separators
/// that changed.
fn set_block(
    seg: &mut Segmenter,
    occ: &mut FxHashMap<(WordId, WordId), Vec<u32>>,
    site: &BlockSite,
    block: &[(usize, bool)],
    m: usize,
) -> usize {
    let BlockSite {
        len1, w, w1, w2, ..
    } = *site;
    let mut flips = 0;
    for (k, &(p, was_split)) in block.iter().enumerate() {
        let split = k < m;
        seg.bound[p + len1 - 1] = split;
        if split {
            seg.start_id[p] = w1;
            seg.start_id[p + len1] = w2;
        } else {
            seg.start_id[p] = w;
        }
        if split != was_split {
            flips += 1;
            if split {
                occ.entry((w1, w2)).or_default().push(p as u32);
                occ.entry((w1, NONE)).or_default().push(p as u32);
                occ.entry((w2, NONE)).or_default().push((p + len1) as u32);
            } else {
                occ.entry((w, NONE)).or_default().push(p as u32);
            }
        }
    }
    flips
}

/// Draws an index with probability ∝ exp(ln_p), or the first maximum when `argmax`.
fn sample_index(ln_p: &[f64], argmax: bool, rng: &mut impl Rng) -> usize {
    let max = ln_p.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if argmax {
        return ln_p.iter().position(|&x| x == max).unwrap_or(0);
    }
    let total: f64 = ln_p.iter().map(|&x| (x - max).exp()).sum();
    let mut u = rng.random::<f64>() * total;
    for (k, &x) in ln_p.iter().enumerate() {
        u -= (x - max).exp();
        if u <= 0.0 {
            return k;
        }
    }
    ln_p.len() - 1
}

/// The separators found by reading the documents one at a time, as the streaming chunker does:
/// each new document starts from random separators (`init_boundary_prob`) and its sites are
/// resampled `stream_sweeps` times given the words of the documents before it, plus
/// `resample_budget` random earlier sites (like Brent's MBDP-1 and Venkataraman's incremental
/// segmenters, the lexicon grows with the corpus instead of all documents being searched at once).
pub fn incremental_init(
    docs: &[Vec<u32>],
    config: &ChunkerConfig,
    rng: &mut impl Rng,
) -> Vec<bool> {
    let p = config.init_boundary_prob;
    let bigram = config.objective == ChunkObjective::Bigram;
    let mut seg =
        Segmenter::with_bigram(&[], config.dict_end_marker, bigram_code(config), |_| false);
    let mut new_sites = Vec::new();
    // The bigram code's α are re-chosen each time the corpus read so far grew by 5%.
    let mut fitted_at = 0;
    for doc in docs {
        if bigram && seg.letters.len() as f64 >= 1.05 * fitted_at as f64 {
            seg.fit_code();
            fitted_at = seg.letters.len().max(1);
        }
        let first = seg.letters.len();
        seg.extend(doc, |_| rng.random::<f64>() < p);
        new_sites.clear();
        new_sites.extend((first..seg.letters.len()).filter(|&i| !seg.forced[i]));
        for _ in 0..config.stream_sweeps {
            scan(
                &mut seg,
                &mut new_sites,
                ScanOrder::Random,
                config.beta,
                rng,
            );
        }
        if first > 0 {
            for _ in 0..config.resample_budget {
                let i = rng.random_range(0..first);
                if !seg.forced[i] {
                    seg.sample_site(i, config.beta, rng);
                }
            }
        }
    }
    seg.bound
}

/// Chunks a corpus: documents of letter symbols (any `u32`; consecutive repeats are allowed and
/// kept) into words, minimising L(d) + L(dict) by Gibbs sampling. Deterministic for the RNG's
/// state. Empty documents give no words. With `objective = "auto"`, a chain under the unigram
/// code and one under the bigram code run side by side (two threads), and the result is the
/// chain whose segmentation has the shorter description length of [`super::select`]. The
/// unigram chain draws from `rng` as `objective = "unigram"` does (so where it is kept, the
/// result is that objective's); the bigram chain from [`crate::rng::child`]`(s, 1)`, `s` the
/// first draw of a copy of `rng`.
pub fn chunk_corpus<R: Rng + Clone>(
    docs: &[Vec<u32>],
    config: &ChunkerConfig,
    rng: &mut R,
) -> ChunkResult {
    if config.objective != ChunkObjective::Auto {
        return chunk_chain(docs, config, rng);
    }
    let with = |objective: ChunkObjective| ChunkerConfig {
        objective,
        ..config.clone()
    };
    let bigram_seed = rng.clone().random::<u64>();
    let bigram_chain = || {
        let mut rng = crate::rng::child(bigram_seed, 1);
        chunk_chain(docs, &with(ChunkObjective::Bigram), &mut rng)
    };
    let (unigram, bigram) = std::thread::scope(|scope| {
        // On a machine that cannot start a thread the chains run one after the other.
        let handle = std::thread::Builder::new()
            .name("chunk-bigram".into())
            .spawn_scoped(scope, bigram_chain)
            .ok();
        let unigram = chunk_chain(docs, &with(ChunkObjective::Unigram), rng);
        let bigram = match handle {
            Some(h) => h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)),
            None => bigram_chain(),
        };
        (unigram, bigram)
    });
    let candidates: Vec<Candidate> = [&unigram, &bigram]
        .iter()
        .map(|r| Candidate {
            objective: r.objective,
            description: select::describe(docs, &r.word_ends, r.best_dl_dict),
        })
        .collect();
    let keep_bigram = candidates[1].description.length() < candidates[0].description.length();
    let mut result = if keep_bigram { bigram } else { unigram };
    result.candidates = candidates;
    result
}

/// One objective's chains (`config.objective` is `unigram` or `bigram`).
fn chunk_chain(docs: &[Vec<u32>], config: &ChunkerConfig, rng: &mut impl Rng) -> ChunkResult {
    let (dense, symbols) = densify(docs);
    let mut trace = Vec::new();
    let mut best: Best = None;
    let mut initial_total = f64::NAN;
    let code = bigram_code(config);
    let mut seg = Segmenter::with_bigram(&dense, config.dict_end_marker, code, |_| false);
    let mut sites = seg.free_sites();
    for restart in 0..config.restarts.max(1) {
        let init = match config.init {
            ChunkInit::Random => {
                let p = config.init_boundary_prob;
                (0..seg.letters.len())
                    .map(|_| rng.random::<f64>() < p)
                    .collect()
            }
            ChunkInit::Incremental => incremental_init(&dense, config, rng),
        };
        seg.restore(&init);
        seg.fit_code();
        if restart == 0 {
            initial_total = seg.dl_total();
        }
        let n_sweeps = config.sweeps + config.greedy_sweeps;
        sites.sort_unstable();
        for s in 0..n_sweeps {
            let beta = if s < config.sweeps {
                beta_at(config, s)
            } else {
                f64::INFINITY
            };
            let mut flips = sweep(&mut seg, &mut sites, config.scan, beta, rng);
            if config.block_every > 0 && (s + 1).is_multiple_of(config.block_every) {
                flips += type_sweep(&mut seg, &mut sites, beta, rng);
            }
            seg.fit_code();
            let total = seg.dl_total();
            trace.push(TracePoint {
                restart,
                sweep: s,
                beta,
                dl_doc: seg.dl_words(),
                dl_dict: seg.dl_dict(),
                dl_total: total,
                flips,
            });
            keep_if_best(&mut best, &seg, total);
        }
        if n_sweeps == 0 {
            keep_if_best(&mut best, &seg, seg.dl_total());
        }
    }
    let (_, bound, alphas) = best.unwrap_or_default();
    if !bound.is_empty() {
        seg.restore(&bound);
    }
    if let (Some(code), Some(alphas)) = (&mut seg.bigram, alphas) {
        code.set_alphas(alphas);
    }
    finish(&seg, docs, &symbols, trace, initial_total)
}

/// The lowest description length seen, with its separators and bigram α.
type Best = Option<(f64, Vec<bool>, Option<[f64; 2]>)>;

/// Keeps the segmenter's state in `best` if its description length `total` is the lowest yet.
fn keep_if_best(best: &mut Best, seg: &Segmenter, total: f64) {
    if best.as_ref().is_none_or(|(b, ..)| total < *b) {
        *best = Some((total, seg.bounds().to_vec(), alphas(seg)));
    }
}

/// The bigram code's α₀ and α₁, if the objective is bigram.
fn alphas(seg: &Segmenter) -> Option<[f64; 2]> {
    seg.bigram().map(BigramCode::alphas)
}

/// A fresh bigram code if the objective is bigram, with the config's α (0: chosen by MDL).
pub(crate) fn bigram_code(config: &ChunkerConfig) -> Option<BigramCode> {
    let fixed = |a: f64| (a > 0.0).then_some(a);
    (config.objective == ChunkObjective::Bigram)
        .then(|| BigramCode::new(fixed(config.bigram_alpha0), fixed(config.bigram_alpha1)))
}

fn finish(
    seg: &Segmenter,
    docs: &[Vec<u32>],
    symbols: &[u32],
    trace: Vec<TracePoint>,
    initial_total: f64,
) -> ChunkResult {
    let bound = seg.bounds();
    let mut word_ends = Vec::with_capacity(docs.len());
    let mut offset = 0;
    for d in docs {
        let ends: Vec<usize> = (0..d.len())
            .filter(|&k| bound[offset + k])
            .map(|k| k + 1)
            .collect();
        offset += d.len();
        word_ends.push(ends);
    }
    let lex = seg.lexicon();
    let bigram_alphas = alphas(seg);
    let mut dictionary: Vec<DictEntry> = lex
        .words()
        .map(|(w, count)| DictEntry {
            letters: w.iter().map(|&a| symbols[a as usize]).collect(),
            count,
        })
        .collect();
    dictionary.sort_by(|a, b| {
        b.count
            .cmp(&a.count)
            .then_with(|| a.letters.cmp(&b.letters))
    });
    ChunkResult {
        word_ends,
        dictionary,
        trace,
        best_total: seg.dl_total(),
        best_dl_doc: seg.dl_words(),
        best_dl_dict: seg.dl_dict(),
        initial_total,
        bigram_alphas,
        objective: if bigram_alphas.is_some() {
            ChunkObjective::Bigram
        } else {
            ChunkObjective::Unigram
        },
        candidates: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chunk::bigram::{self, BOUNDARY};
    use crate::chunk::mdl::description_length;
    use crate::metrics::token_prf;
    use crate::rng::seeded;
    use proptest::prelude::*;
    use std::collections::BTreeMap;

    fn words_of(seg: &Segmenter) -> Vec<Vec<u32>> {
        seg.words().map(<[u32]>::to_vec).collect()
    }

    #[test]
    fn seed_example_description_lengths_by_hand() {
        // Seed study sec. 3.2: d = (a b a b a a b c a b), z = (0,1,0,1,1,0,1,0,1,1)
        // gives [a b][a b][a][a b][c a][b]. With a=0, b=1, c=2:
        let d = vec![0, 1, 0, 1, 0, 0, 1, 2, 0, 1];
        let z = [0, 1, 0, 1, 1, 0, 1, 0, 1, 1];
        let seg = Segmenter::new(&[d], false, |i| z[i] == 1);
        let words = words_of(&seg);
        assert_eq!(
            words,
            vec![
                vec![0, 1],
                vec![0, 1],
                vec![0],
                vec![0, 1],
                vec![2, 0],
                vec![1]
            ]
        );
        // L(d), eq. 10-11: N = 6 tokens; #[ab] = 3, #[a] = #[ca] = #[b] = 1.
        //   L(d) = -(3 ln(3/6) + 3 · 1 ln(1/6)) = 3 ln 2 + 3 ln 6 = 3 ln 12 = 7.454719949364
        // L(dict), eq. 12-13: dict = {ab, a, ca, b}; letters a: 3 (ab, a, ca), b: 2 (ab, b),
        //   c: 1 (ca); M = 6.
        //   L(dict) = -(3 ln(3/6) + 2 ln(2/6) + 1 ln(1/6)) = 3 ln 2 + 2 ln 3 + ln 6
        //           = 2.079442 + 2.197225 + 1.791759 = 6.068425588244
        // Sum: 13.523145537608.
        let lex = seg.lexicon();
        assert!(
            (lex.dl_doc() - 7.454_719_949_364).abs() < 1e-9,
            "{}",
            lex.dl_doc()
        );
        assert!(
            (lex.dl_dict() - 6.068_425_588_244).abs() < 1e-9,
            "{}",
            lex.dl_dict()
        );
        assert!((lex.dl_total() - 13.523_145_537_608).abs() < 1e-9);
        // With the end-of-word letter: 4 types add #(end) = 4, M = 10:
        //   L(dict) = -(3 ln .3 + 2 ln .2 + ln .1 + 4 ln .4) = 3.611918 + 3.218876 + 2.302585
        //           + 3.665163 = 12.798542
        let seg = Segmenter::new(&[vec![0, 1, 0, 1, 0, 0, 1, 2, 0, 1]], true, |i| z[i] == 1);
        let expect = -(3.0 * 0.3f64.ln() + 2.0 * 0.2f64.ln() + 0.1f64.ln() + 4.0 * 0.4f64.ln());
        assert!((seg.lexicon().dl_dict() - expect).abs() < 1e-9);
        assert!((expect - 12.798_542).abs() < 1e-6);
    }

    #[derive(Debug, Clone)]
    enum Op {
        Flip(usize),
        Sample(usize),
        Block,
        Compact,
        Fit,
    }

    /// Applies `ops` to the segmenter (sites are indexed modulo their number).
    fn run_ops(seg: &mut Segmenter, ops: Vec<Op>, rng: &mut impl Rng) {
        let mut sites = seg.free_sites();
        for op in ops {
            if sites.is_empty() {
                break;
            }
            match op {
                Op::Flip(k) => {
                    let i = sites[k % sites.len()];
                    let b = !seg.bounds()[i];
                    seg.set(i, b);
                }
                Op::Sample(k) => {
                    seg.sample_site(sites[k % sites.len()], 0.7, rng);
                }
                Op::Block => {
                    type_sweep(seg, &mut sites, 1.0, rng);
                }
                Op::Compact => seg.compact(),
                Op::Fit => seg.fit_code(),
            }
        }
    }

    fn corpus() -> impl Strategy<Value = Vec<Vec<u32>>> {
        prop::collection::vec(prop::collection::vec(0u32..3, 0..12), 1..5)
    }

    fn ops() -> impl Strategy<Value = Vec<Op>> {
        prop::collection::vec(
            prop_oneof![
                4 => any::<usize>().prop_map(Op::Flip),
                2 => any::<usize>().prop_map(Op::Sample),
                1 => Just(Op::Block),
            ],
            0..60,
        )
    }

    proptest! {
        #[test]
        fn incremental_counts_equal_a_full_recount(
            docs in corpus(),
            init in any::<u64>(),
            ops in ops(),
            end_marker in any::<bool>(),
            seed in any::<u64>(),
        ) {
            let mut seg = Segmenter::new(&docs, end_marker, |i| (init >> (i % 64)) & 1 == 1);
            run_ops(&mut seg, ops, &mut seeded(seed));
            let words = words_of(&seg);
            let (dl_doc, dl_dict) = description_length(words.iter().map(Vec::as_slice), end_marker);
            let lex = seg.lexicon();
            prop_assert!((lex.dl_doc() - dl_doc).abs() < 1e-9 * (1.0 + dl_doc), "{} {}", lex.dl_doc(), dl_doc);
            prop_assert!((lex.dl_dict() - dl_dict).abs() < 1e-9 * (1.0 + dl_dict), "{} {}", lex.dl_dict(), dl_dict);
            let mut counts: BTreeMap<&[u32], u64> = BTreeMap::new();
            for w in &words {
                *counts.entry(w).or_default() += 1;
            }
            prop_assert_eq!(lex.n_tokens(), words.len() as u64);
            prop_assert_eq!(lex.n_types(), counts.len());
            for (w, &c) in &counts {
                prop_assert_eq!(lex.count(lex.get(w).unwrap()), c);
            }
            let dict: Vec<_> = lex.words().map(|(w, c)| (w.to_vec(), c)).collect();
            prop_assert_eq!(dict.len(), counts.len());
            // Document ends stay separators.
            let mut end = 0;
            for d in &docs {
                end += d.len();
                if !d.is_empty() {
                    prop_assert!(seg.bounds()[end - 1]);
                }
            }
        }
    }

    fn bigram_ops() -> impl Strategy<Value = Vec<Op>> {
        prop::collection::vec(
            prop_oneof![
                4 => any::<usize>().prop_map(Op::Flip),
                2 => any::<usize>().prop_map(Op::Sample),
                1 => Just(Op::Block),
                1 => Just(Op::Compact),
                1 => Just(Op::Fit),
            ],
            0..60,
        )
    }

    proptest! {
        #[test]
        fn bigram_code_length_equals_a_recomputation_from_scratch(
            docs in corpus(),
            init in any::<u64>(),
            ops in bigram_ops(),
            alpha0 in prop::option::of(0.1f64..1e4),
            alpha1 in prop::option::of(0.1f64..1e4),
            seed in any::<u64>(),
        ) {
            let code = BigramCode::new(alpha0, alpha1);
            let mut seg = Segmenter::with_bigram(&docs, true, Some(code), |i| (init >> (i % 64)) & 1 == 1);
            run_ops(&mut seg, ops, &mut seeded(seed));
            let [a0, a1] = seg.bigram().unwrap().alphas();
            if let Some(a) = alpha0 {
                prop_assert_eq!(a0, a);
            }
            if let Some(a) = alpha1 {
                prop_assert_eq!(a1, a);
            }
            let words = seg.doc_words();
            let expect = bigram::words_code_length(&words, a0, a1);
            let got = seg.dl_words();
            // ln Γ(n + α) - ln Γ(α) of a large α cancels digits: the scale of those terms.
            let n_letters: usize = docs.iter().map(Vec::len).sum();
            let scale = 1.0 + expect.abs() + 2.0 * n_letters as f64 * (1.0 + a0.max(a1)).ln();
            prop_assert!((got - expect).abs() < 1e-10 * scale, "{} {}", got, expect);
            let (_, dl_dict) = description_length(words.iter().flatten().copied(), true);
            prop_assert!((seg.dl_dict() - dl_dict).abs() < 1e-9 * (1.0 + dl_dict));
            prop_assert!((seg.dl_total() - expect - dl_dict).abs() < 1e-10 * scale + 1e-9 * (1.0 + dl_dict));
            // The bigram tokens: one per word plus one per non-empty document, which begins
            // after the boundary token once.
            let n_words: usize = words.iter().map(Vec::len).sum();
            let code = seg.bigram().unwrap();
            prop_assert_eq!(code.n_pairs(), (n_words + words.len()) as u64);
            let starts: u64 = words
                .iter()
                .map(|d| d[0])
                .collect::<std::collections::BTreeSet<_>>()
                .into_iter()
                .map(|w| code.pair_count(BOUNDARY, seg.lexicon().get(w).unwrap()))
                .sum();
            prop_assert_eq!(starts, words.len() as u64);
            prop_assert_eq!(seg.lexicon().n_tokens(), n_words as u64);
        }
    }

    /// The L of every segmentation of `docs` from scratch (bigram word code at α + L(dict)), in
    /// the order of the free sites' bits.
    fn every_bigram_segmentation(docs: &[Vec<u32>], alphas: [f64; 2]) -> Vec<(f64, Vec<bool>)> {
        let seg = Segmenter::new(docs, true, |_| false);
        let free = seg.free_sites();
        let n = seg.letters().len();
        (0..1u64 << free.len())
            .map(|mask| {
                let mut bound: Vec<bool> = (0..n).map(|i| seg.is_forced(i)).collect();
                for (k, &i) in free.iter().enumerate() {
                    bound[i] = (mask >> k) & 1 == 1;
                }
                let s = Segmenter::new(docs, true, |i| bound[i]);
                let words = s.doc_words();
                let l = bigram::words_code_length(&words, alphas[0], alphas[1])
                    + description_length(words.iter().flatten().copied(), true).1;
                (l, bound)
            })
            .collect()
    }

    #[test]
    fn bigram_chunker_finds_the_enumerated_optimum() {
        // "ab" and "cd" mostly together, and also alone. 16 free sites: all 65 536
        // segmentations are enumerated.
        let (a, b, c, d) = (0, 1, 2, 3);
        let docs = vec![
            vec![a, b, c, d],
            vec![a, b, c, d],
            vec![a, b, c, d],
            vec![a, b],
            vec![c, d],
            vec![a, b, c, d, a, b],
        ];
        let alphas = [1.0, 1.0];
        let all = every_bigram_segmentation(&docs, alphas);
        let (l_min, best) = all
            .iter()
            .min_by(|x, y| x.0.total_cmp(&y.0))
            .cloned()
            .unwrap();
        // The optimum is unique and splits every "abcd" into "ab cd".
        let second = all
            .iter()
            .filter(|(_, z)| *z != best)
            .map(|(l, _)| *l)
            .fold(f64::INFINITY, f64::min);
        assert!(second > l_min + 1e-6, "{l_min} {second}");
        // Every word has two letters: a separator after every odd letter.
        let expect: Vec<usize> = (1..22).step_by(2).collect();
        let split: Vec<usize> = (0..best.len()).filter(|&i| best[i]).collect();
        assert_eq!(split, expect);
        let config = ChunkerConfig {
            objective: ChunkObjective::Bigram,
            bigram_alpha0: alphas[0],
            bigram_alpha1: alphas[1],
            ..ChunkerConfig::default()
        };
        let result = chunk_corpus(&docs, &config, &mut seeded(0));
        assert!(
            (result.best_total - l_min).abs() < 1e-9,
            "{} {l_min}",
            result.best_total
        );
        assert_eq!(result.word_ends[0], vec![2, 4]);
        assert_eq!(result.word_ends[5], vec![2, 4, 6]);
        assert_eq!(result.bigram_alphas, Some(alphas));
    }

    #[test]
    fn unigram_merges_a_collocation_that_bigram_keeps_as_two_words() {
        // 12 x "abcd", once "ab", once "cd". Unigram: 12 tokens of "abcd" are cheaper than 24
        // of "ab" and "cd" (L 24.66 against 27.39 nats); bigram: "cd" after "ab" costs little
        // (26.97 against 33.60 at α₀ = α₁ = 1).
        let (a, b, c, d) = (0, 1, 2, 3);
        let mut docs = vec![vec![a, b, c, d]; 12];
        docs.push(vec![a, b]);
        docs.push(vec![c, d]);
        let merged: Vec<Vec<Vec<u32>>> = docs.iter().map(|doc| vec![doc.clone()]).collect();
        let mut split = merged.clone();
        for doc in &mut split[..12] {
            *doc = vec![vec![a, b], vec![c, d]];
        }
        let flat = |ws: &[Vec<Vec<u32>>]| ws.iter().flatten().cloned().collect::<Vec<_>>();
        let unigram_l = |ws: &[Vec<Vec<u32>>]| {
            let (l, dict) = description_length(flat(ws).iter().map(Vec::as_slice), true);
            l + dict
        };
        let bigram_l = |ws: &[Vec<Vec<u32>>]| {
            bigram::words_code_length(ws, 1.0, 1.0)
                + description_length(flat(ws).iter().map(Vec::as_slice), true).1
        };
        assert!(
            (unigram_l(&merged) - 24.66).abs() < 0.01 && (unigram_l(&split) - 27.39).abs() < 0.01
        );
        assert!(
            (bigram_l(&split) - 26.97).abs() < 0.01 && (bigram_l(&merged) - 33.60).abs() < 0.01
        );
        let unigram = ChunkerConfig {
            objective: ChunkObjective::Unigram,
            ..ChunkerConfig::default()
        };
        let unigram = chunk_corpus(&docs, &unigram, &mut seeded(0));
        let bigram = ChunkerConfig {
            objective: ChunkObjective::Bigram,
            bigram_alpha0: 1.0,
            bigram_alpha1: 1.0,
            ..ChunkerConfig::default()
        };
        let bigram = chunk_corpus(&docs, &bigram, &mut seeded(0));
        for k in 0..12 {
            assert_eq!(unigram.word_ends[k], vec![4], "unigram, document {k}");
            assert_eq!(bigram.word_ends[k], vec![2, 4], "bigram, document {k}");
        }
        assert!(bigram.best_total <= bigram_l(&split) + 1e-9);
    }

    #[test]
    fn bigram_alphas_chosen_by_mdl_minimise_the_best_samples_code_length() {
        let (docs, _, _) = planted(6, 8, 80);
        let config = ChunkerConfig {
            objective: ChunkObjective::Bigram,
            bigram_alpha0: 0.0,
            bigram_alpha1: 0.0,
            sweeps: 30,
            ..ChunkerConfig::default()
        };
        let result = chunk_corpus(&docs, &config, &mut seeded(4));
        let [a0, a1] = result.bigram_alphas.unwrap();
        // Rebuild the best sample's words and check that no grid neighbour of either α
        // prices them lower.
        let docs_words: Vec<Vec<Vec<u32>>> = docs
            .iter()
            .enumerate()
            .map(|(k, d)| result.words(k).map(|r| d[r].to_vec()).collect())
            .collect();
        let l = |a0: f64, a1: f64| bigram::words_code_length(&docs_words, a0, a1);
        let here = l(a0, a1);
        assert!((here + result.best_dl_dict - result.best_total).abs() < 1e-9 * here);
        let step = 0.25f64.exp2();
        for (b0, b1) in [
            (a0 * step, a1),
            (a0 / step, a1),
            (a0, a1 * step),
            (a0, a1 / step),
        ] {
            assert!(l(b0, b1) >= here, "α ({b0}, {b1}) beats ({a0}, {a1})");
        }
    }

    /// Documents, their gold word ends, and the lexicon they were drawn from.
    pub(crate) type Planted = (Vec<Vec<u32>>, Vec<Vec<usize>>, Vec<Vec<u32>>);

    /// `n` distinct words of lengths in `lengths` over letters `0..letters`.
    fn random_lexicon(
        rng: &mut impl Rng,
        n: usize,
        lengths: std::ops::Range<usize>,
        letters: u32,
    ) -> Vec<Vec<u32>> {
        let mut lexicon: Vec<Vec<u32>> = Vec::new();
        while lexicon.len() < n {
            let len = rng.random_range(lengths.clone());
            let w: Vec<u32> = (0..len).map(|_| rng.random_range(0..letters)).collect();
            if !lexicon.contains(&w) {
                lexicon.push(w);
            }
        }
        lexicon
    }

    /// Documents of words drawn from a random lexicon, with the gold word ends.
    pub(crate) fn planted(seed: u64, n_words: usize, n_docs: usize) -> Planted {
        let mut rng = seeded(seed);
        let lexicon = random_lexicon(&mut rng, n_words, 2..6, 8);
        let (mut docs, mut gold) = (Vec::new(), Vec::new());
        for _ in 0..n_docs {
            let (mut doc, mut ends) = (Vec::new(), Vec::new());
            for _ in 0..rng.random_range(2..7) {
                doc.extend_from_slice(&lexicon[rng.random_range(0..n_words)]);
                ends.push(doc.len());
            }
            docs.push(doc);
            gold.push(ends);
        }
        (docs, gold, lexicon)
    }

    #[test]
    fn planted_lexicon_is_recovered() {
        let (docs, gold, _) = planted(3, 10, 300);
        let config = ChunkerConfig::default();
        let result = chunk_corpus(&docs, &config, &mut seeded(1));
        let t = token_prf(&gold, &result.word_ends);
        assert!(
            t.f >= 0.95,
            "token F {:.3} (P {:.3} R {:.3})",
            t.f,
            t.precision,
            t.recall
        );
        assert!(result.best_total < result.initial_total);
        // The trace has one point per sweep and the best is the minimum of it.
        assert_eq!(result.trace.len(), config.sweeps + config.greedy_sweeps);
        let min = result
            .trace
            .iter()
            .map(|p| p.dl_total)
            .fold(f64::INFINITY, f64::min);
        assert!((result.best_total - min).abs() < 1e-6 * min);
    }

    /// One document of planted units (words of 3 letters over letters 0-7), each followed by
    /// one background letter (8-13) that is a word of its own: the shape of a motion letter
    /// document, with the gold word ends.
    fn units_among_background(seed: u64, n_units: usize) -> (Vec<Vec<u32>>, Vec<Vec<usize>>) {
        let mut rng = seeded(seed);
        let units: Vec<Vec<u32>> = vec![vec![0, 1, 2], vec![3, 4, 5], vec![6, 7, 0], vec![2, 5, 7]];
        let (mut doc, mut ends) = (Vec::new(), Vec::new());
        for _ in 0..n_units {
            doc.extend_from_slice(&units[rng.random_range(0..units.len())]);
            ends.push(doc.len());
            doc.push(rng.random_range(8..14));
            ends.push(doc.len());
        }
        (vec![doc], vec![ends])
    }

    /// Utterances of one to three phrases over a lexicon of 16 words (10 letters), where word
    /// 2k is followed by word 2k + 1 half of the time: collocations that a unigram code
    /// prefers as single words, the shape of child-directed speech.
    fn collocations(seed: u64, n_docs: usize) -> (Vec<Vec<u32>>, Vec<Vec<usize>>) {
        let mut rng = seeded(seed);
        let lexicon = random_lexicon(&mut rng, 16, 2..5, 10);
        let (mut docs, mut gold) = (Vec::new(), Vec::new());
        for _ in 0..n_docs {
            let (mut doc, mut ends) = (Vec::new(), Vec::new());
            for _ in 0..rng.random_range(1..4) {
                let first = rng.random_range(0..lexicon.len());
                let pair = first % 2 == 0 && rng.random::<f64>() < 0.5;
                for w in if pair {
                    first..first + 2
                } else {
                    first..first + 1
                } {
                    doc.extend_from_slice(&lexicon[w]);
                    ends.push(doc.len());
                }
            }
            docs.push(doc);
            gold.push(ends);
        }
        (docs, gold)
    }

    /// The chain of one objective alone, with the defaults otherwise.
    fn chain_alone(docs: &[Vec<u32>], objective: ChunkObjective, seed: u64) -> ChunkResult {
        let config = ChunkerConfig {
            objective,
            ..ChunkerConfig::default()
        };
        chunk_corpus(docs, &config, &mut seeded(seed))
    }

    #[test]
    fn auto_keeps_units_that_the_bigram_chain_merges_with_background_letters() {
        for seed in [1, 2] {
            let (docs, gold) = units_among_background(seed, 80);
            let auto = chunk_corpus(&docs, &ChunkerConfig::default(), &mut seeded(3));
            let bigram = chain_alone(&docs, ChunkObjective::Bigram, 3);
            let f = |r: &ChunkResult| token_prf(&gold, &r.word_ends).f;
            assert_eq!(auto.objective, ChunkObjective::Unigram, "seed {seed}");
            assert!(f(&auto) > 0.99, "seed {seed}: auto F {:.3}", f(&auto));
            assert!(f(&bigram) < 0.5, "seed {seed}: bigram F {:.3}", f(&bigram));
        }
    }

    #[test]
    fn auto_keeps_the_bigram_chains_words_where_they_describe_the_corpus_shorter() {
        let (docs, gold) = collocations(2, 400);
        let auto = chunk_corpus(&docs, &ChunkerConfig::default(), &mut seeded(3));
        let unigram = chain_alone(&docs, ChunkObjective::Unigram, 3);
        let f = |r: &ChunkResult| token_prf(&gold, &r.word_ends).f;
        assert_eq!(auto.objective, ChunkObjective::Bigram);
        assert!(f(&auto) > 0.9, "auto F {:.3}", f(&auto));
        assert!(f(&unigram) < 0.75, "unigram F {:.3}", f(&unigram));
    }

    #[test]
    fn auto_is_the_chain_with_the_shorter_description_each_as_run_alone() {
        for (docs, _) in [units_among_background(4, 40), collocations(5, 120)] {
            let config = ChunkerConfig {
                sweeps: 30,
                ..ChunkerConfig::default()
            };
            let auto = chunk_corpus(&docs, &config, &mut seeded(7));
            // The unigram chain draws from the caller's generator, the bigram chain from a
            // child stream of its first draw.
            let first = seeded(7).random::<u64>();
            let rngs = [seeded(7), crate::rng::child(first, 1)];
            let alone: Vec<ChunkResult> = [ChunkObjective::Unigram, ChunkObjective::Bigram]
                .into_iter()
                .zip(rngs)
                .map(|(objective, mut rng)| {
                    let c = ChunkerConfig {
                        objective,
                        ..config.clone()
                    };
                    chunk_corpus(&docs, &c, &mut rng)
                })
                .collect();
            assert_eq!(auto.candidates.len(), 2);
            for (c, r) in auto.candidates.iter().zip(&alone) {
                assert_eq!(c.objective, r.objective);
                assert_eq!(
                    c.description,
                    select::describe(&docs, &r.word_ends, r.best_dl_dict)
                );
            }
            let lengths: Vec<f64> = auto
                .candidates
                .iter()
                .map(|c| c.description.length())
                .collect();
            let kept = usize::from(lengths[1] < lengths[0]);
            let expect = ChunkResult {
                candidates: auto.candidates.clone(),
                ..alone[kept].clone()
            };
            assert_eq!(auto, expect);
        }
    }

    #[test]
    fn same_seed_same_result_and_dictionary_is_sorted() {
        let (docs, _, _) = planted(5, 6, 60);
        let config = ChunkerConfig {
            sweeps: 20,
            restarts: 2,
            block_every: 5,
            ..ChunkerConfig::default()
        };
        let a = chunk_corpus(&docs, &config, &mut seeded(9));
        let b = chunk_corpus(&docs, &config, &mut seeded(9));
        assert_eq!(a, b);
        assert_eq!(a.trace.len(), 40);
        for pair in a.dictionary.windows(2) {
            assert!(
                pair[0].count > pair[1].count
                    || (pair[0].count == pair[1].count && pair[0].letters < pair[1].letters)
            );
        }
        let total: u64 = a.dictionary.iter().map(|e| e.count).sum();
        assert_eq!(
            total as usize,
            a.word_ends.iter().map(Vec::len).sum::<usize>()
        );
    }

    #[test]
    fn symbols_are_kept_and_empty_documents_allowed() {
        let docs = vec![vec![], vec![100, 7, 100, 7], vec![7]];
        let result = chunk_corpus(&docs, &ChunkerConfig::default(), &mut seeded(0));
        assert!(result.word_ends[0].is_empty());
        assert_eq!(result.word_ends[1].last(), Some(&4));
        assert_eq!(result.word_ends[2], vec![1]);
        assert!(
            result
                .dictionary
                .iter()
                .all(|e| e.letters.iter().all(|a| [7, 100].contains(a)))
        );
        let ranges: Vec<_> = result.words(2).collect();
        assert_eq!(ranges, vec![0..1]);
        for docs in [vec![], vec![vec![]]] {
            let r = chunk_corpus(&docs, &ChunkerConfig::default(), &mut seeded(0));
            assert_eq!(r.word_ends.len(), docs.len());
            assert!(r.dictionary.is_empty());
            assert_eq!(r.best_total, 0.0);
        }
    }

    #[test]
    fn sequential_scan_visits_left_to_right_after_a_block_sweep() {
        let (docs, gold, _) = planted(4, 6, 80);
        let mut rng = seeded(2);
        let mut seg = Segmenter::new(&docs, true, |_| rng.random_bool(0.5));
        let mut sites = seg.free_sites();
        type_sweep(&mut seg, &mut sites, 1.0, &mut rng);
        assert!(!sites.is_sorted());
        sweep(&mut seg, &mut sites, ScanOrder::Sequential, 1.0, &mut rng);
        assert!(sites.is_sorted());
        let config = ChunkerConfig {
            scan: ScanOrder::Sequential,
            ..ChunkerConfig::default()
        };
        let result = chunk_corpus(&docs, &config, &mut seeded(3));
        let t = token_prf(&gold, &result.word_ends);
        assert!(t.f >= 0.9, "sequential scan token F {:.3}", t.f);
    }

    #[test]
    fn annealing_schedule_is_geometric() {
        let config = ChunkerConfig {
            beta: 1.0,
            beta_start: 0.01,
            anneal_sweeps: 2,
            ..ChunkerConfig::default()
        };
        assert!((beta_at(&config, 0) - 0.01).abs() < 1e-12);
        assert!((beta_at(&config, 1) - 0.1).abs() < 1e-12);
        assert_eq!(beta_at(&config, 2), 1.0);
        assert_eq!(beta_at(&config, 50), 1.0);
    }
}
