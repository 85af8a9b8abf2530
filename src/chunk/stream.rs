//! The streaming chunker of the daemon (docs/chunking.md, "Streaming").
//!
//! Settled letters arrive one at a time ([`StreamChunker::push`]) with their frame spans and join
//! a bounded history (`history_letters`), whose segmentation is one sample of the MDL posterior
//! (eq. 16 at β = `beta`), kept up to date as letters arrive. Each [`StreamChunker::step`]:
//!
//! 1. **resamples**: the new letters' separators start random and are swept `stream_sweeps`
//!    times together with the undecided ones (the last `settle_letters`); then
//!    `resample_budget` random separators anywhere in the history; every `block_every` steps one
//!    sweep of type-based block moves over the whole history ([`type_sweep`]); every
//!    `stream_restart_every` steps a restart of the undecided separators from random ones, kept
//!    only if it lowers L. The separator after the newest letter is held set, so the newest word
//!    is counted like the others. Old separators stay free: a lexicon that formed late (early
//!    on, MDL prefers one long word) re-segments the history it learnt from, instead of being
//!    outvoted by the words decided before it formed;
//! 2. **decides** each word whose closing separator is `settle_letters` or more letters behind
//!    the newest, and **reports** it if it is an occurrence of a keyword: its letter sequence
//!    meets the keyword criteria (sec. 3.3: count, r_τ, τ_min) over the history's current
//!    words. A word that is not reported when decided can still be reported later, while it
//!    ends at most `settle_letters + late_letters` letters behind the newest, when the current
//!    segmentation makes it a keyword occurrence (its word became a keyword, or the history was
//!    re-segmented). No letter is ever part of two reported occurrences, so each occurrence is
//!    reported at most once and never for a word that can still change before it is decided;
//! 3. drops the oldest letters, with their words' counts, once the history exceeds
//!    `history_letters`, and compacts the lexicon when dead entries pile up.
//!
//! **Keyword ids.** A [`BTreeMap`] from letter sequence to id, assigned in order of first
//! report and never changed or reused; at most `max_keywords` ids, further keywords are counted
//! in [`StreamChunker::dropped_keywords`] and not reported, as are occurrences of more than
//! [`MAX_KEYWORD_LETTERS`] letters (more than an event holds: in practice a whole recording
//! played in a loop, which recurs as one word).

use std::collections::{BTreeMap, VecDeque};

use rand::{Rng, RngExt};

use super::gibbs::{scan, type_sweep};
use super::keywords::{Occurrence, qualifies_durations};
use super::segmenter::Segmenter;
use super::{ChunkError, Letter};
use crate::config::{ChunkerConfig, KeywordsConfig, ScanOrder};
use crate::frame::FrameIndex;

/// The most letters a reported keyword occurrence has: what an event payload holds
/// (`ipc::payload::MAX_LETTERS`).
pub const MAX_KEYWORD_LETTERS: usize = 32;

/// Everything a [`StreamChunker`] needs to continue after a restart (a daemon checkpoint):
/// the history with its separators, the reporting state and the keyword registry.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StreamChunkerState {
    /// The history's letters, oldest first.
    pub letters: Vec<Letter>,
    /// `bounds[i]`: a separator after letter i.
    pub bounds: Vec<bool>,
    /// `doc_ends[i]`: letter i ends a document (a stream's end, its separator fixed).
    pub doc_ends: Vec<bool>,
    /// Stream index of the history's first letter.
    pub offset: u64,
    /// Letters pushed over the stream's life.
    pub n_pushed: u64,
    /// Words ending before this stream index are decided.
    pub decided: u64,
    /// Letter ranges `[start, end)` of reported occurrences still in the history.
    pub reported: Vec<(u64, u64)>,
    /// Keyword letter sequences and their ids.
    pub registry: Vec<(Vec<u32>, u32)>,
    /// Keywords not reported because the registry was full.
    pub dropped_keywords: u64,
    /// Steps taken.
    pub n_steps: u64,
    /// Reported occurrences still in the history: first letter, keyword id, frames.
    #[serde(default)]
    pub reported_keywords: Vec<(u64, u32, FrameIndex)>,
    /// The keywords' memory of their occurrences that left the history.
    #[serde(default)]
    pub keyword_memory: Vec<(u32, KeywordMemory)>,
    /// The lexicon's memory: word occurrences that left the history and still count in the
    /// description length (letters, remaining count).
    #[serde(default)]
    pub remembered_words: Vec<(Vec<u32>, u64)>,
    /// No new keyword gets an id below this (ids retired by a refit stay retired).
    #[serde(default)]
    pub next_id: u32,
    /// What continues the chunker exactly where it was ([`StreamChunker::resume_state`], a
    /// daemon checkpoint); absent in model files, whose chunker starts a new document.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resume: Option<ChunkerResume>,
}

/// The parts of a [`StreamChunker`] beyond its history and lexicon that its next steps depend
/// on: with them a restored chunker steps exactly as the saved one would have.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ChunkerResume {
    /// Every symbol seen, in the order they got their dense letters.
    pub symbols: Vec<u32>,
    /// Stream index of the first letter not yet resampled as new.
    pub new_from: u64,
    /// The end frame of the newest letter.
    pub last_end_frame: Option<FrameIndex>,
    /// Whether the newest letter's document is open.
    pub doc_open: bool,
    /// Frames of the letters pushed since the memory last decayed.
    pub frames_since_decay: FrameIndex,
    /// The decay the remembered words still owe.
    pub remembered_decay: f64,
}

/// What a keyword remembers of its reported occurrences that left the history: their decayed
/// count and the durations of the newest few. A registered keyword whose word comes back after
/// its occurrences left the history qualifies with them (count and durations), so it is reported
/// under its id from its first return.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct KeywordMemory {
    /// Occurrences that left the history, decayed like the model's memory.
    pub count: f64,
    /// Durations (frames) of the newest of them, oldest first.
    pub durations: Vec<FrameIndex>,
}

/// The remembered words' decay is applied once it has reached this factor (every 26 s of
/// frames at the default 30-minute half-life).
const LEXICON_DECAY_STEP: f64 = 0.99;

/// Durations a [`KeywordMemory`] keeps.
const REMEMBERED_DURATIONS: usize = 16;

/// The incremental chunker of one stream.
#[derive(Debug, Clone)]
pub struct StreamChunker {
    chunker: ChunkerConfig,
    keywords: KeywordsConfig,
    frame_rate_hz: f64,
    seg: Segmenter,
    /// Frame spans of the history's letters, aligned with `seg`'s letters.
    spans: VecDeque<(FrameIndex, FrameIndex)>,
    /// Dense letter index -> symbol, and back.
    symbols: Vec<u32>,
    dense: BTreeMap<u32, u32>,
    /// Stream index of the history's first letter.
    offset: u64,
    /// Letters pushed so far.
    n_pushed: u64,
    /// Stream index of the first letter not yet resampled as "new".
    new_from: u64,
    /// Words whose last letter has a stream index < this are decided.
    decided: u64,
    /// Stream letter ranges `[start, end)` of the reported occurrences still (partly) in the
    /// history, in stream order, disjoint.
    reported: VecDeque<(u64, u64)>,
    registry: BTreeMap<Vec<u32>, u32>,
    dropped_keywords: u64,
    last_end_frame: Option<FrameIndex>,
    /// Whether the newest letter's document is open (not ended by [`StreamChunker::flush`]).
    doc_open: bool,
    /// Steps taken (a block sweep every `block_every` steps).
    n_steps: u64,
    /// The id the next new keyword gets.
    next_id: u32,
    /// Scratch of [`StreamChunker::report`]: the history's words `(start, end)` (history
    /// indices, end exclusive).
    words: Vec<(usize, usize)>,
    /// Reported occurrences still in the history: first letter -> (keyword id, frames).
    reported_keywords: BTreeMap<u64, (u32, FrameIndex)>,
    /// Per keyword id, its memory of occurrences that left the history.
    keyword_memory: BTreeMap<u32, KeywordMemory>,
    /// Half-life of that memory, seconds of frames (`window.memory_half_life_s`; 0 = none).
    memory_half_life_s: f64,
    /// Frames of the letters pushed since the memory last decayed.
    frames_since_decay: FrameIndex,
    /// Word occurrences that left the history but stay counted in the lexicon, by dense
    /// letters: the lexicon's memory, thinned with the same half-life.
    remembered: BTreeMap<Vec<u32>, u64>,
    /// The decay the remembered words still owe (applied once it drops below
    /// [`LEXICON_DECAY_STEP`]).
    remembered_decay: f64,
    /// Scratch of [`StreamChunker::report`]: a word's symbols.
    letters_scratch: Vec<u32>,
}

impl StreamChunker {
    /// A chunker with the given settings; durations use `frame_rate_hz`.
    pub fn new(chunker: &ChunkerConfig, keywords: &KeywordsConfig, frame_rate_hz: f64) -> Self {
        StreamChunker {
            chunker: chunker.clone(),
            keywords: keywords.clone(),
            frame_rate_hz,
            seg: Segmenter::new(&[], chunker.dict_end_marker, |_| false),
            spans: VecDeque::new(),
            symbols: Vec::new(),
            dense: BTreeMap::new(),
            offset: 0,
            n_pushed: 0,
            new_from: 0,
            decided: 0,
            reported: VecDeque::new(),
            registry: BTreeMap::new(),
            dropped_keywords: 0,
            last_end_frame: None,
            doc_open: false,
            n_steps: 0,
            next_id: 0,
            words: Vec::new(),
            reported_keywords: BTreeMap::new(),
            keyword_memory: BTreeMap::new(),
            remembered: BTreeMap::new(),
            remembered_decay: 1.0,
            memory_half_life_s: 0.0,
            frames_since_decay: 0,
            letters_scratch: Vec::new(),
        }
    }

    /// Keywords remember their occurrences that leave the history, decayed with this half-life
    /// (seconds of frames at the chunker's rate; 0 = no memory, the default).
    pub fn set_memory_half_life(&mut self, half_life_s: f64) {
        self.memory_half_life_s = half_life_s;
    }

    /// Appends a settled letter. Its frames must follow the previous letter's and it must
    /// differ from it (runs are collapsed before the chunker).
    pub fn push(&mut self, letter: Letter) -> Result<(), ChunkError> {
        let index = self.n_pushed;
        let bad = |message: String| Err(ChunkError::Stream { index, message });
        if letter.end_frame <= letter.start_frame {
            return bad(format!(
                "empty frame span {}..{}",
                letter.start_frame, letter.end_frame
            ));
        }
        if let Some(prev) = self.last_end_frame
            && letter.start_frame < prev
        {
            return bad(format!(
                "starts at frame {} before the previous letter's end {prev}",
                letter.start_frame
            ));
        }
        let a = self.intern(letter.symbol);
        if self.doc_open {
            if self.seg.letters().last() == Some(&a) {
                return bad(format!("repeats the previous letter {}", letter.symbol));
            }
            self.seg.unforce_last();
        }
        self.seg.extend(&[a], |_| false);
        self.doc_open = true;
        self.spans.push_back((letter.start_frame, letter.end_frame));
        self.frames_since_decay += letter.end_frame - letter.start_frame;
        self.last_end_frame = Some(letter.end_frame);
        self.n_pushed += 1;
        Ok(())
    }

    /// Resamples, decides and reports (see the module docs); returns the keyword occurrences
    /// reported by this step, in stream order.
    pub fn step(&mut self, rng: &mut impl Rng) -> Vec<Occurrence> {
        self.resample(rng);
        let decided = self
            .n_pushed
            .saturating_sub(self.chunker.settle_letters as u64);
        self.decided = self.decided.max(decided);
        self.finish_step(rng)
    }

    /// Ends the stream's current document: its newest letter ends a word, every word is decided
    /// and reported if it is a keyword occurrence. Later letters start a new document.
    pub fn flush(&mut self, rng: &mut impl Rng) -> Vec<Occurrence> {
        self.resample(rng);
        self.decided = self.n_pushed;
        self.doc_open = false;
        self.finish_step(rng)
    }

    fn finish_step(&mut self, rng: &mut impl Rng) -> Vec<Occurrence> {
        let factor = crate::model::memory::decay_factor(
            std::mem::take(&mut self.frames_since_decay),
            self.frame_rate_hz,
            self.memory_half_life_s,
        );
        for m in self.keyword_memory.values_mut() {
            m.count *= factor;
        }
        self.decay_remembered(factor, rng);
        let events = self.report();
        self.trim();
        self.seg.compact_if_sparse();
        events
    }

    /// Thins the remembered word occurrences by `factor` (each survives with that probability,
    /// so counts stay whole and decay as the model's memory does in expectation), in steps of
    /// at least [`LEXICON_DECAY_STEP`] so a step does not draw for every remembered word.
    fn decay_remembered(&mut self, factor: f64, rng: &mut impl Rng) {
        self.remembered_decay *= factor;
        if self.remembered_decay > LEXICON_DECAY_STEP || self.remembered.is_empty() {
            return;
        }
        let keep = std::mem::replace(&mut self.remembered_decay, 1.0);
        self.remembered.retain(|word, n| {
            let survivors = crate::model::hyper::binomial(*n, keep, rng);
            self.seg.forget(word, *n - survivors);
            *n = survivors;
            survivors > 0
        });
    }

    /// History indices of the free separators `[from, to)` (stream indices), clamped to the
    /// history.
    fn history_range(&self, from: u64, to: u64) -> std::ops::Range<usize> {
        let lo = from.max(self.offset) - self.offset;
        let hi = to.max(self.offset) - self.offset;
        lo as usize..(hi as usize).max(lo as usize)
    }

    fn resample(&mut self, rng: &mut impl Rng) {
        if self.n_pushed == self.offset {
            return;
        }
        let beta = self.chunker.beta;
        // The newest letter's separator stays set (it is the open end of the stream).
        let last = self.n_pushed - 1;
        let undecided_from = self
            .n_pushed
            .saturating_sub(self.chunker.settle_letters as u64)
            .min(self.new_from.saturating_sub(1));
        let mut sites: Vec<usize> = self
            .history_range(undecided_from, last)
            .filter(|&i| !self.seg.is_forced(i))
            .collect();
        // New letters start from random separators, as in the batch incremental init.
        let n_new = (self.n_pushed - self.new_from) as usize;
        self.redraw(&sites[sites.len().saturating_sub(n_new)..], rng);
        self.sweep_sites(&mut sites, rng);
        let all = self.history_range(self.offset, last);
        self.n_steps += 1;
        let every = self.chunker.block_every;
        if every > 0 && self.n_steps.is_multiple_of(every as u64) && !all.is_empty() {
            let mut open: Vec<usize> = all.clone().filter(|&i| !self.seg.is_forced(i)).collect();
            type_sweep(&mut self.seg, &mut open, beta, rng);
        }
        let restart = self.chunker.stream_restart_every;
        if restart > 0 && self.n_steps.is_multiple_of(restart as u64) && !all.is_empty() {
            self.propose_restart(rng);
        }
        if !all.is_empty() {
            for _ in 0..self.chunker.resample_budget {
                let i = rng.random_range(all.clone());
                if !self.seg.is_forced(i) {
                    self.seg.sample_site(i, beta, rng);
                }
            }
        }
        self.seg.refresh();
        self.new_from = self.n_pushed;
    }

    /// Sets each of `sites` to a separator with probability `init_boundary_prob`.
    fn redraw(&mut self, sites: &[usize], rng: &mut impl Rng) {
        for &i in sites {
            let b = rng.random::<f64>() < self.chunker.init_boundary_prob;
            self.seg.set(i, b);
        }
    }

    /// `stream_sweeps` Gibbs sweeps over `sites` in random order.
    fn sweep_sites(&mut self, sites: &mut [usize], rng: &mut impl Rng) {
        for _ in 0..self.chunker.stream_sweeps {
            scan(
                &mut self.seg,
                sites,
                ScanOrder::Random,
                self.chunker.beta,
                rng,
            );
        }
    }

    /// A fresh segmentation of the whole history as a proposal: separators drawn at random
    /// (`init_boundary_prob` each), `stream_restart_sweeps` Gibbs sweeps at β (a type-based
    /// block sweep every `block_every`), and the lowest-L sample of that chain replaces the
    /// current segmentation only if it has a lower L. This is the move that lets the stream
    /// leave states single flips cannot: while the history is short MDL rightly prefers a few
    /// long words, and once those are long, no single separator pays for itself, although the
    /// longer history has a far shorter description in recurring words.
    fn propose_restart(&mut self, rng: &mut impl Rng) {
        let current: Vec<bool> = self.seg.bounds().to_vec();
        let l_current = self.seg.lexicon().dl_total();
        let mut sites = self.seg.free_sites();
        self.redraw(&sites, rng);
        let (mut best, mut l_best) = (Vec::new(), f64::INFINITY);
        let beta = self.chunker.beta;
        let every = self.chunker.block_every;
        for s in 0..self.chunker.stream_restart_sweeps {
            scan(&mut self.seg, &mut sites, ScanOrder::Random, beta, rng);
            if every > 0 && (s + 1).is_multiple_of(every) {
                type_sweep(&mut self.seg, &mut sites, beta, rng);
            }
            let l = self.seg.lexicon().dl_total();
            if l < l_best {
                l_best = l;
                best.clear();
                best.extend_from_slice(self.seg.bounds());
            }
        }
        if l_best < l_current {
            self.seg.restore(&best);
        } else {
            self.seg.restore(&current);
        }
    }

    /// Reports the decided words of the reporting horizon that are keyword occurrences under the
    /// current segmentation and share no letter with a reported occurrence.
    fn report(&mut self) -> Vec<Occurrence> {
        let n = self.seg.letters().len();
        // The history's closed words (the newest is open while the document is).
        self.words.clear();
        let mut start = 0;
        for i in 0..n {
            if self.seg.bounds()[i] {
                self.words.push((start, i + 1));
                start = i + 1;
            }
        }
        if self.doc_open {
            self.words.pop();
        }
        // Durations (frames) of each word type's occurrences in the history, by its dense
        // letters; whether it is a keyword is decided once per type, when a word of it is a
        // candidate.
        let dense = self.seg.letters();
        let mut durations: BTreeMap<&[u32], (Vec<FrameIndex>, Option<bool>)> = BTreeMap::new();
        for &(s, e) in &self.words {
            let d = self.spans[e - 1].1 - self.spans[s].0;
            durations.entry(&dense[s..e]).or_default().0.push(d);
        }
        let horizon = self
            .n_pushed
            .saturating_sub((self.chunker.settle_letters + self.chunker.late_letters) as u64);
        let mut events = Vec::new();
        let mut letters = std::mem::take(&mut self.letters_scratch);
        let mut p = 0; // first reported range that may overlap the current word
        for k in 0..self.words.len() {
            let (s, e) = self.words[k];
            let (a, b) = (self.offset + s as u64, self.offset + e as u64);
            if b > self.decided {
                break;
            }
            // Decided before this step and past the late horizon: reported already or never.
            if b < horizon {
                continue;
            }
            while p < self.reported.len() && self.reported[p].1 <= a {
                p += 1;
            }
            if p < self.reported.len() && self.reported[p].0 < b {
                continue;
            }
            letters.clear();
            letters.extend(dense[s..e].iter().map(|&a| self.symbols[a as usize]));
            let known = self.registry.get(&letters).copied();
            let mut reported = Reported {
                ranges: &mut self.reported,
                keywords: &mut self.reported_keywords,
                spans: &self.spans,
                offset: self.offset,
                p: &mut p,
                events: &mut events,
            };
            let (d, is_keyword) = durations
                .get_mut(&dense[s..e])
                .expect("every word is counted");
            let memory = known.and_then(|id| self.keyword_memory.get(&id));
            let is_keyword = *is_keyword.get_or_insert_with(|| {
                // A known keyword also counts its occurrences that left the history.
                if let Some(m) = memory.filter(|m| m.count >= 1.0) {
                    d.extend_from_slice(&m.durations);
                }
                qualifies_durations(d, &self.keywords, self.frame_rate_hz)
            });
            if !is_keyword {
                continue;
            }
            if letters.len() > MAX_KEYWORD_LETTERS {
                self.dropped_keywords += 1;
                continue;
            }
            let id = match known {
                Some(id) => id,
                None if self.registry.len() < self.chunker.max_keywords => {
                    let id = context_of(&self.registry, &letters).unwrap_or_else(|| {
                        self.next_id += 1;
                        self.next_id - 1
                    });
                    self.registry.insert(letters.clone(), id);
                    id
                }
                None => {
                    self.dropped_keywords += 1;
                    continue;
                }
            };
            reported.add(s, e, id, &letters);
        }
        self.letters_scratch = letters;
        events
    }

    /// The symbols of dense letters.
    #[cfg(test)]
    fn symbols_of(&self, dense: &[u32]) -> Vec<u32> {
        dense.iter().map(|&a| self.symbols[a as usize]).collect()
    }

    /// The dense letter of `symbol`, a new one if it was never seen.
    fn intern(&mut self, symbol: u32) -> u32 {
        let next = self.symbols.len() as u32;
        let a = *self.dense.entry(symbol).or_insert(next);
        if a == next {
            self.symbols.push(symbol);
        }
        a
    }

    /// Drops the oldest letters once the history exceeds `history_letters` (by a slack of an
    /// eighth, so the front is not moved every step); a word cut by the drop loses its front.
    fn trim(&mut self) {
        let cap = self.chunker.history_letters;
        let n = self.seg.letters().len();
        if n <= cap + cap / 8 {
            return;
        }
        let drop = n - cap;
        if !self.seg.is_forced(drop - 1) {
            self.seg.set(drop - 1, true);
        }
        let remember = self.memory_half_life_s > 0.0 && self.chunker.lexicon_memory;
        let remembered = &mut self.remembered;
        self.seg.drain_front(drop, |w| {
            if remember {
                *remembered.entry(w.to_vec()).or_default() += 1;
            }
            remember
        });
        self.spans.drain(..drop);
        self.offset += drop as u64;
        if self.memory_half_life_s > 0.0 {
            let kept = self.reported_keywords.split_off(&self.offset);
            for (_, (id, frames)) in std::mem::replace(&mut self.reported_keywords, kept) {
                let m = self.keyword_memory.entry(id).or_default();
                m.count += 1.0;
                m.durations.push(frames);
                if m.durations.len() > REMEMBERED_DURATIONS {
                    m.durations.remove(0);
                }
            }
        } else {
            self.reported_keywords = self.reported_keywords.split_off(&self.offset);
        }
        while self.reported.front().is_some_and(|r| r.1 <= self.offset) {
            self.reported.pop_front();
        }
        self.seg.refresh();
    }

    /// Letters currently in the history.
    pub fn history_len(&self) -> usize {
        self.seg.letters().len()
    }

    /// The history's current words (letter sequences in stream order; the newest may be open).
    pub fn history_words(&self) -> Vec<Vec<u32>> {
        self.seg
            .words()
            .map(|w| w.iter().map(|&a| self.symbols[a as usize]).collect())
            .collect()
    }

    /// The state to continue from after a restart ([`StreamChunker::restore`]).
    pub fn state(&self) -> StreamChunkerState {
        let n = self.seg.letters().len();
        StreamChunkerState {
            letters: self.history_letters(),
            bounds: self.seg.bounds().to_vec(),
            doc_ends: (0..n).map(|i| self.seg.is_forced(i)).collect(),
            offset: self.offset,
            n_pushed: self.n_pushed,
            decided: self.decided,
            reported: self.reported.iter().copied().collect(),
            registry: self.registry.iter().map(|(k, &v)| (k.clone(), v)).collect(),
            dropped_keywords: self.dropped_keywords,
            n_steps: self.n_steps,
            reported_keywords: self
                .reported_keywords
                .iter()
                .map(|(&a, &(id, f))| (a, id, f))
                .collect(),
            keyword_memory: self
                .keyword_memory
                .iter()
                .map(|(&id, m)| (id, m.clone()))
                .collect(),
            remembered_words: self
                .remembered
                .iter()
                .map(|(w, &n)| (w.iter().map(|&a| self.symbols[a as usize]).collect(), n))
                .collect(),
            next_id: self.next_id,
            resume: None,
        }
    }

    /// [`StreamChunker::state`] with what continues the chunker exactly
    /// ([`ChunkerResume`]): restored, it steps as this one would.
    pub fn resume_state(&self) -> StreamChunkerState {
        StreamChunkerState {
            resume: Some(ChunkerResume {
                symbols: self.symbols.clone(),
                new_from: self.new_from,
                last_end_frame: self.last_end_frame,
                doc_open: self.doc_open,
                frames_since_decay: self.frames_since_decay,
                remembered_decay: self.remembered_decay,
            }),
            ..self.state()
        }
    }

    /// A chunker that continues from `state` (written by [`StreamChunker::state`], possibly by
    /// an earlier process). The stream's current document ends with the restored history: the
    /// next letter starts a new one, and may start at any frame (a restarted publisher may
    /// number its frames from 0 again). Errors name what is inconsistent.
    pub fn restore(
        chunker: &ChunkerConfig,
        keywords: &KeywordsConfig,
        frame_rate_hz: f64,
        state: StreamChunkerState,
    ) -> Result<Self, ChunkError> {
        let bad = |message: String| Err(ChunkError::State { message });
        let n = state.letters.len();
        if state.bounds.len() != n || state.doc_ends.len() != n {
            return bad(format!(
                "{n} letters but {} separators and {} document ends",
                state.bounds.len(),
                state.doc_ends.len()
            ));
        }
        if state.offset + n as u64 != state.n_pushed || state.decided > state.n_pushed {
            return bad(format!(
                "history of {n} letters from {} does not end at letter {} (decided {})",
                state.offset, state.n_pushed, state.decided
            ));
        }
        for (i, l) in state.letters.iter().enumerate() {
            if l.end_frame <= l.start_frame {
                return bad(format!("letter {i} has an empty frame span"));
            }
            if i > 0 && !state.doc_ends[i - 1] {
                let p = &state.letters[i - 1];
                if p.symbol == l.symbol || l.start_frame < p.end_frame {
                    return bad(format!(
                        "letter {i} repeats or overlaps the letter before it"
                    ));
                }
            }
        }
        let mut sc = StreamChunker::new(chunker, keywords, frame_rate_hz);
        if let Some(r) = &state.resume {
            // The dense letters in the order the saved chunker gave them.
            for &symbol in &r.symbols {
                if sc.dense.contains_key(&symbol) {
                    return bad(format!("symbol {symbol} listed twice"));
                }
                sc.intern(symbol);
            }
        }
        let mut docs: Vec<Vec<u32>> = vec![Vec::new()];
        for (i, l) in state.letters.iter().enumerate() {
            let a = sc.intern(l.symbol);
            docs.last_mut().expect("one document at least").push(a);
            if state.doc_ends[i] && i + 1 < n {
                docs.push(Vec::new());
            }
        }
        docs.retain(|d| !d.is_empty());
        sc.seg = Segmenter::new(&docs, chunker.dict_end_marker, |i| state.bounds[i]);
        sc.spans = state
            .letters
            .iter()
            .map(|l| (l.start_frame, l.end_frame))
            .collect();
        sc.offset = state.offset;
        sc.n_pushed = state.n_pushed;
        sc.new_from = state.n_pushed;
        sc.decided = state.decided;
        let mut reported = state.reported;
        reported.sort_unstable();
        if reported.windows(2).any(|w| w[1].0 < w[0].1) || reported.iter().any(|r| r.1 <= r.0) {
            return bad("reported occurrences overlap or are empty".into());
        }
        sc.reported = reported.into();
        sc.dropped_keywords = state.dropped_keywords;
        sc.n_steps = state.n_steps;
        sc.reported_keywords = state
            .reported_keywords
            .iter()
            .map(|&(a, id, f)| (a, (id, f)))
            .collect();
        if let Some((_, m)) = state
            .keyword_memory
            .iter()
            .find(|(_, m)| !(m.count.is_finite() && m.count >= 0.0))
        {
            return bad(format!("a keyword memory count of {}", m.count));
        }
        sc.keyword_memory = state.keyword_memory.into_iter().collect();
        for (word, n) in state.remembered_words {
            if word.is_empty() || word.windows(2).any(|p| p[0] == p[1]) {
                return bad(format!(
                    "a remembered word {word:?} is empty or repeats a letter"
                ));
            }
            if !chunker.lexicon_memory {
                continue;
            }
            let dense: Vec<u32> = word.iter().map(|&s| sc.intern(s)).collect();
            sc.seg.remember(&dense, n);
            *sc.remembered.entry(dense).or_default() += n;
        }
        sc.remembered.retain(|_, n| *n > 0);
        sc.seg.refresh();
        let registry: BTreeMap<Vec<u32>, u32> = state.registry.into_iter().collect();
        sc.restore_registry(registry)?;
        sc.next_id = sc.next_id.max(state.next_id);
        if let Some(r) = state.resume {
            sc.resume(r)?;
        }
        Ok(sc)
    }

    /// Takes over a saved chunker's [`ChunkerResume`] (its dense letters are already interned).
    fn resume(&mut self, r: ChunkerResume) -> Result<(), ChunkError> {
        let bad = |message: String| Err(ChunkError::State { message });
        if r.symbols.len() != self.symbols.len() {
            return bad(format!(
                "{} symbols listed, the history and memory have {}",
                r.symbols.len(),
                self.symbols.len()
            ));
        }
        if r.new_from > self.n_pushed {
            return bad(format!(
                "letters new from {} of {}",
                r.new_from, self.n_pushed
            ));
        }
        let newest = self.spans.back().map(|s| s.1);
        if newest.is_some() && r.last_end_frame != newest {
            return bad(format!(
                "newest letter ends at {:?}, the history's at {newest:?}",
                r.last_end_frame
            ));
        }
        if !(r.remembered_decay > 0.0 && r.remembered_decay <= 1.0) {
            return bad(format!("a remembered decay of {}", r.remembered_decay));
        }
        self.new_from = r.new_from;
        self.last_end_frame = r.last_end_frame;
        self.doc_open = r.doc_open && newest.is_some();
        self.frames_since_decay = r.frames_since_decay;
        self.remembered_decay = r.remembered_decay;
        Ok(())
    }

    /// The history's letters (symbols and frame spans), oldest first.
    pub fn history_letters(&self) -> Vec<Letter> {
        self.seg
            .letters()
            .iter()
            .zip(&self.spans)
            .map(|(&a, &(start_frame, end_frame))| Letter {
                symbol: self.symbols[a as usize],
                start_frame,
                end_frame,
            })
            .collect()
    }

    /// Letters pushed so far.
    pub fn n_pushed(&self) -> u64 {
        self.n_pushed
    }

    /// The keyword registry: letter sequence -> stable id.
    pub fn registry(&self) -> &BTreeMap<Vec<u32>, u32> {
        &self.registry
    }

    /// Restores a registry saved from [`StreamChunker::registry`] (a daemon checkpoint), so the
    /// same letter sequences keep their ids across restarts; new keywords get ids above the
    /// largest restored one. An id names one keyword: the letter sequences sharing it are its
    /// shortest and that one with a letter of context (see `context_of`).
    pub fn restore_registry(
        &mut self,
        registry: BTreeMap<Vec<u32>, u32>,
    ) -> Result<(), ChunkError> {
        let mut by_id: BTreeMap<u32, Vec<&[u32]>> = BTreeMap::new();
        for (letters, &id) in &registry {
            by_id.entry(id).or_default().push(letters);
        }
        for (id, group) in &by_id {
            if !names_one_keyword(group) {
                return Err(ChunkError::Registry {
                    message: format!("keyword id {id} names unrelated letter sequences"),
                });
            }
        }
        self.next_id = by_id.keys().next_back().map_or(0, |&m| m + 1);
        self.registry = registry;
        Ok(())
    }

    /// The id of the unit named by `letters` (a cycle of keywords or a periodic run's letter,
    /// `src/chunk/bouts.rs`): its registered id, or a new one registered for it (so a word of
    /// those letters that becomes a keyword later shares it); `None` when the registry is full.
    pub fn unit_id(&mut self, letters: &[u32]) -> Option<u32> {
        if let Some(&id) = self.registry.get(letters) {
            return Some(id);
        }
        if self.registry.len() >= self.chunker.max_keywords {
            self.dropped_keywords += 1;
            return None;
        }
        let id = self.next_id;
        self.next_id += 1;
        self.registry.insert(letters.to_vec(), id);
        Some(id)
    }

    /// The end frame of the newest letter whose words are all decided (`None` before one is).
    pub fn decided_end_frame(&self) -> Option<FrameIndex> {
        let k = self.decided.checked_sub(1)?.checked_sub(self.offset)?;
        self.spans.get(k as usize).map(|s| s.1)
    }

    /// The id the next new keyword gets.
    pub fn next_id(&self) -> u32 {
        self.next_id
    }

    /// Keywords that qualified after the registry was full, and occurrences longer than
    /// [`MAX_KEYWORD_LETTERS`] (not reported).
    pub fn dropped_keywords(&self) -> u64 {
        self.dropped_keywords
    }

    /// Word types interned in the lexicon (bounded by compaction).
    pub fn n_interned_words(&self) -> usize {
        self.seg.lexicon().n_interned()
    }

    /// L(d) + L(dict) of the history's current words, nats.
    pub fn dl_total(&self) -> f64 {
        self.seg.lexicon().dl_total()
    }
}

/// A stream names bout units in its keyword registry: the same letters keep one id.
impl super::bouts::Names for StreamChunker {
    fn known(&self, letters: &[u32]) -> Option<u32> {
        self.registry.get(letters).copied()
    }

    fn name(&mut self, letters: &[u32]) -> Option<u32> {
        self.unit_id(letters)
    }
}

/// What [`StreamChunker::report`] records of a reported occurrence: its letter range among the
/// reported ones (at `p`, which moves past it), its keyword and frames, and the event.
struct Reported<'a> {
    ranges: &'a mut VecDeque<(u64, u64)>,
    keywords: &'a mut BTreeMap<u64, (u32, FrameIndex)>,
    spans: &'a VecDeque<(FrameIndex, FrameIndex)>,
    offset: u64,
    p: &'a mut usize,
    events: &'a mut Vec<Occurrence>,
}

impl Reported<'_> {
    /// Reports the history's letters `s..e` as keyword `id` (`letters` their symbols).
    fn add(&mut self, s: usize, e: usize, id: u32, letters: &[u32]) {
        let (a, b) = (self.offset + s as u64, self.offset + e as u64);
        let (start_frame, end_frame) = (self.spans[s].0, self.spans[e - 1].1);
        self.ranges.insert(*self.p, (a, b));
        *self.p += 1;
        self.keywords.insert(a, (id, end_frame - start_frame));
        self.events.push(Occurrence {
            keyword: id,
            letters: letters.to_vec(),
            start_letter: a,
            start_frame,
            end_frame,
        });
    }
}

/// The id a new keyword `letters` shares with a registered one it differs from by one letter of
/// context at either end (two letters or more in the shorter): the same unit motion, registered
/// first with a neighbouring letter joined to it or without one. Only an id whose letter
/// sequences, with `letters` added, stay one keyword ([`names_one_keyword`]) is shared; the
/// lowest if several.
fn context_of(registry: &BTreeMap<Vec<u32>, u32>, letters: &[u32]) -> Option<u32> {
    let context = |k: &[u32]| {
        let (short, long) = if k.len() < letters.len() {
            (k, letters)
        } else {
            (letters, k)
        };
        short.len() >= 2 && with_one_letter_of_context(short, long)
    };
    let candidates: std::collections::BTreeSet<u32> = registry
        .iter()
        .filter(|(k, _)| context(k))
        .map(|(_, &id)| id)
        .collect();
    candidates.into_iter().find(|&id| {
        let mut group: Vec<&[u32]> = registry
            .iter()
            .filter(|&(_, &i)| i == id)
            .map(|(k, _)| k.as_slice())
            .collect();
        group.push(letters);
        names_one_keyword(&group)
    })
}

/// Whether `long` is `short` with one letter of context before or after it.
fn with_one_letter_of_context(short: &[u32], long: &[u32]) -> bool {
    let n = short.len();
    long.len() == n + 1 && (long[1..] == *short || long[..n] == *short)
}

/// Whether the letter sequences sharing one id are one keyword: a single sequence, or a shortest
/// one (two letters or more) and forms of it with one letter of context.
fn names_one_keyword(group: &[&[u32]]) -> bool {
    let Some(&short) = group.iter().min_by_key(|l| l.len()) else {
        return true;
    };
    group.len() == 1
        || (short.len() >= 2
            && group
                .iter()
                .all(|&l| l == short || with_one_letter_of_context(short, l)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::frame_index;
    use crate::rng::seeded;
    use std::collections::BTreeSet;

    /// A stream of letters: words of a small lexicon (each letter held 20-27 frames) between
    /// random filler letters, so the lexicon's words recur with stable durations.
    fn letters(seed: u64, n_words: usize) -> Vec<Letter> {
        let lexicon: [&[u32]; 3] = [&[1, 2, 3], &[4, 5, 6, 7], &[8, 9]];
        words_then_filler(&lexicon, |rng| rng.random_range(10..14), n_words, seed, 0)
    }

    fn run(seed: u64, input: &[Letter], every: usize) -> (Vec<Occurrence>, StreamChunker) {
        let config = ChunkerConfig {
            history_letters: 400,
            settle_letters: 30,
            ..ChunkerConfig::default()
        };
        let mut sc = StreamChunker::new(&config, &KeywordsConfig::default(), 60.0);
        let mut rng = seeded(seed);
        let mut events = Vec::new();
        for (k, &l) in input.iter().enumerate() {
            sc.push(l).unwrap();
            if (k + 1) % every == 0 {
                events.extend(sc.step(&mut rng));
                assert!(
                    sc.history_len() <= 400 + 400 / 8,
                    "history {} pushed {} offset {}",
                    sc.history_len(),
                    sc.n_pushed,
                    sc.offset
                );
            }
        }
        events.extend(sc.flush(&mut rng));
        (events, sc)
    }

    /// Pushes `input`, a step every `every` letters, then flushes; the events reported.
    fn feed(
        sc: &mut StreamChunker,
        input: &[Letter],
        every: usize,
        rng: &mut crate::rng::SeedRng,
    ) -> Vec<Occurrence> {
        let mut events = Vec::new();
        for (k, &l) in input.iter().enumerate() {
            sc.push(l).unwrap();
            if (k + 1) % every == 0 {
                events.extend(sc.step(rng));
            }
        }
        events.extend(sc.flush(rng));
        events
    }

    /// Words of `lexicon` (letters of 20-27 frames) with a filler letter from `fillers` after
    /// about a third, starting at frame `t0`.
    fn words_of(
        lexicon: &[&[u32]],
        fillers: [u32; 2],
        n_words: usize,
        seed: u64,
        t0: FrameIndex,
    ) -> Vec<Letter> {
        let filler = |rng: &mut crate::rng::SeedRng| fillers[rng.random_range(0..2)];
        words_then_filler(lexicon, filler, n_words, seed, t0)
    }

    /// Words of `lexicon` (letters of 20-27 frames, `n` drawn as a usize: its draws are the
    /// pinned input), each followed with probability 0.3 by a 15-frame letter `filler` draws,
    /// starting at frame `t0`; a letter repeating the one before it is left out.
    fn words_then_filler(
        lexicon: &[&[u32]],
        filler: impl Fn(&mut crate::rng::SeedRng) -> u32,
        n_words: usize,
        seed: u64,
        t0: FrameIndex,
    ) -> Vec<Letter> {
        let mut rng = seeded(seed);
        let (mut out, mut t) = (Vec::<Letter>::new(), t0);
        let mut push = |out: &mut Vec<Letter>, symbol: u32, n: usize| {
            if out.last().map(|l| l.symbol) != Some(symbol) {
                let n = frame_index(n);
                out.push(Letter {
                    symbol,
                    start_frame: t,
                    end_frame: t + n,
                });
                t += n;
            }
        };
        for _ in 0..n_words {
            for &a in lexicon[rng.random_range(0..lexicon.len())] {
                let n = rng.random_range(20..28);
                push(&mut out, a, n);
            }
            if rng.random_bool(0.3) {
                let f = filler(&mut rng);
                push(&mut out, f, 15);
            }
        }
        out
    }

    #[test]
    fn a_keyword_whose_occurrences_left_the_history_is_reported_under_its_id_when_it_returns() {
        // [1 2 3] recurs, then 700 letters of other words push it out of a 400-letter history,
        // then it comes back once: it is reported at once under its first id, its keyword
        // remembering the occurrences that left (decayed); without memory nothing is remembered.
        let a = words_of(&[&[1, 2, 3], &[4, 5, 6, 7]], [10, 11], 120, 1, 0);
        let b = words_of(
            &[&[20, 21, 22], &[23, 24, 25, 26]],
            [30, 31],
            220,
            2,
            a.last().unwrap().end_frame,
        );
        let mut input = a;
        input.extend(b);
        let t = input.last().unwrap().end_frame;
        for (k, sym) in (0..).zip([1u32, 2, 3, 30]) {
            input.push(Letter {
                symbol: sym,
                start_frame: t + 24 * k,
                end_frame: t + 24 * (k + 1),
            });
        }
        input.extend(words_of(&[&[20, 21, 22]], [30, 31], 20, 3, t + 96));
        let config = ChunkerConfig {
            history_letters: 400,
            settle_letters: 30,
            ..ChunkerConfig::default()
        };
        let returned = |half_life_s: f64| {
            let mut sc = StreamChunker::new(&config, &KeywordsConfig::default(), 60.0);
            sc.set_memory_half_life(half_life_s);
            let events = feed(&mut sc, &input, 3, &mut seeded(4));
            let first = events
                .iter()
                .find(|e| e.letters == [1, 2, 3])
                .map(|e| e.keyword);
            let back = events
                .iter()
                .find(|e| e.start_frame == t && e.letters == [1, 2, 3])
                .map(|e| e.keyword);
            let n_first = events.iter().filter(|e| e.letters == [1, 2, 3]).count();
            (first, back, n_first, sc.state().keyword_memory)
        };
        let (first, back, n, memory) = returned(1800.0);
        let first = first.expect("[1 2 3] is a keyword");
        assert_eq!(back, Some(first), "the returning occurrence keeps its id");
        let m = &memory
            .iter()
            .find(|(id, _)| *id == first)
            .expect("remembered")
            .1;
        // Every earlier occurrence left the history; 300 letters of ~24 frames (~2 min at 60 Hz)
        // of an 1800 s half-life decayed them by a few percent at most.
        assert!(
            m.count < (n - 1) as f64 && m.count > 0.9 * (n - 1) as f64,
            "{m:?} of {n}"
        );
        assert!(!m.durations.is_empty() && m.durations.len() <= REMEMBERED_DURATIONS);
        let (_, _, _, memory) = returned(0.0);
        assert!(memory.is_empty(), "without memory nothing is remembered");
    }

    #[test]
    fn the_lexicon_remembers_the_words_that_left_the_history_and_forgets_them_with_the_half_life() {
        // 340 words through a 400-letter history: the words that left stay counted in the
        // lexicon (N = the history's words + the remembered ones), then 60 minutes of frames of
        // other words (two half-lives of 30 minutes) thin them to about a quarter.
        let config = ChunkerConfig {
            history_letters: 400,
            settle_letters: 30,
            lexicon_memory: true,
            ..ChunkerConfig::default()
        };
        let a = words_of(&[&[1, 2, 3], &[4, 5, 6, 7]], [10, 11], 340, 1, 0);
        let t = a.last().unwrap().end_frame;
        let mut sc = StreamChunker::new(&config, &KeywordsConfig::default(), 60.0);
        sc.set_memory_half_life(1800.0);
        let mut rng = seeded(5);
        feed(&mut sc, &a, 3, &mut rng);
        let remembered = |sc: &StreamChunker| sc.remembered.values().sum::<u64>();
        let history_words = |sc: &StreamChunker| sc.seg.words().count() as u64;
        let r0 = remembered(&sc);
        assert!(r0 > 200, "{r0} remembered");
        let n_a = sc.seg.lexicon().n_tokens();
        assert_eq!(n_a, history_words(&sc) + r0);
        // The remembered words are the letter sequences the history had.
        assert!(sc.remembered.keys().any(|w| sc.symbols_of(w) == [1, 2, 3]));
        // A checkpoint keeps them: the restored lexicon has the same code length.
        let restored =
            StreamChunker::restore(&config, &KeywordsConfig::default(), 60.0, sc.state()).unwrap();
        assert_eq!(remembered(&restored), r0);
        let (l0, l1) = (
            sc.seg.lexicon().dl_total(),
            restored.seg.lexicon().dl_total(),
        );
        assert!((l0 - l1).abs() < 1e-6 * l0, "{l0} vs {l1}");
        // Two half-lives of other words: ~r0/4 left of the first words (binomial thinning).
        let mut b = Vec::new();
        let mut t0 = t;
        while t0 < t + 60 * 60 * 60 {
            let part = words_of(&[&[20, 21, 22], &[23, 24, 25, 26]], [30, 31], 50, t0, t0);
            t0 = part.last().unwrap().end_frame;
            b.extend(part);
        }
        feed(&mut sc, &b, 3, &mut rng);
        let old: u64 = sc
            .remembered
            .iter()
            .filter(|(w, _)| sc.symbols_of(w).iter().all(|&s| s < 20))
            .map(|(_, &n)| n)
            .sum();
        // Every first word has left by now (the last within 3 minutes of the second phase's
        // start), so about a quarter of all n_a of them is left.
        let expected = n_a as f64 / 4.0;
        assert!(
            (old as f64 - expected).abs() < 0.2 * expected + 10.0,
            "{old} of {n_a} left after two half-lives"
        );
        assert_eq!(
            sc.seg.lexicon().n_tokens(),
            history_words(&sc) + remembered(&sc)
        );
        // Without memory (or with the lexicon's off), words leave the lexicon with the history.
        let off = ChunkerConfig {
            lexicon_memory: false,
            ..config.clone()
        };
        for (chunker, half_life_s) in [(&config, 0.0), (&off, 1800.0)] {
            let mut plain = StreamChunker::new(chunker, &KeywordsConfig::default(), 60.0);
            plain.set_memory_half_life(half_life_s);
            feed(&mut plain, &a, 3, &mut seeded(5));
            assert_eq!(remembered(&plain), 0);
            assert_eq!(plain.seg.lexicon().n_tokens(), history_words(&plain));
        }
    }

    #[test]
    fn a_new_keyword_one_letter_of_context_from_a_registered_one_shares_its_id() {
        // A new keyword that a registered one holds with one letter of context shares its id.
        let registry: BTreeMap<Vec<u32>, u32> = [(vec![6, 1, 2, 3], 7), (vec![4, 5, 6], 8)]
            .into_iter()
            .collect();
        assert_eq!(context_of(&registry, &[1, 2, 3]), Some(7));
        assert_eq!(context_of(&registry, &[4, 5]), Some(8));
        assert_eq!(context_of(&registry, &[1, 2]), None, "two letters short");
        assert_eq!(context_of(&registry, &[5]), None, "one letter");
        // And one that is a registered keyword with one letter of context joined to it.
        let registry: BTreeMap<Vec<u32>, u32> = [(vec![1, 2, 3], 7), (vec![4, 5], 8), (vec![6], 9)]
            .into_iter()
            .collect();
        assert_eq!(context_of(&registry, &[1, 2, 3, 6]), Some(7));
        assert_eq!(context_of(&registry, &[6, 4, 5]), Some(8));
        assert_eq!(
            context_of(&registry, &[6, 1, 2, 3, 6]),
            None,
            "two letters of context"
        );
        assert_eq!(context_of(&registry, &[6, 6]), None, "a one-letter keyword");
        // Never a chain: 1 2 3 already has a form with context, so 1 2 3 4 joins, but 0 1 2 3 4
        // (two letters from 1 2 3) does not join 1 2 3 4's id.
        let registry: BTreeMap<Vec<u32>, u32> = [(vec![1, 2, 3], 7), (vec![1, 2, 3, 4], 7)]
            .into_iter()
            .collect();
        assert_eq!(context_of(&registry, &[0, 1, 2, 3]), Some(7));
        assert_eq!(context_of(&registry, &[0, 1, 2, 3, 4]), None);
        // Nor a shorter form under a keyword whose forms would then differ by two letters.
        assert_eq!(context_of(&registry, &[1, 2]), None);
    }

    #[test]
    fn same_input_same_seed_same_events() {
        let input = letters(1, 300);
        let (a, _) = run(4, &input, 5);
        let (b, _) = run(4, &input, 5);
        assert_eq!(a, b);
        assert!(!a.is_empty());
    }

    #[test]
    fn no_occurrence_longer_than_an_event_holds_is_reported() {
        // One 40-letter motion (a recording played in a loop recurs as one long word) and a
        // short one between filler letters.
        let long: Vec<u32> = (100..140).collect();
        let lexicon: [&[u32]; 2] = [&long, &[1, 2, 3]];
        let input = words_then_filler(&lexicon, |rng| rng.random_range(10..14), 300, 4, 0);
        let (events, sc) = run(3, &input, 3);
        assert!(!events.is_empty());
        assert!(
            events
                .iter()
                .all(|e| e.letters.len() <= MAX_KEYWORD_LETTERS)
        );
        assert!(sc.dropped_keywords() > 0, "the long word never qualified");
    }

    #[test]
    fn every_occurrence_reported_once_and_ids_stable() {
        let input = letters(2, 600);
        let (events, sc) = run(7, &input, 3);
        let mut seen = BTreeSet::new();
        let mut ids: BTreeMap<Vec<u32>, u32> = BTreeMap::new();
        for e in &events {
            assert!(
                seen.insert(e.start_letter),
                "occurrence at {} twice",
                e.start_letter
            );
            assert_eq!(
                *ids.entry(e.letters.clone()).or_insert(e.keyword),
                e.keyword
            );
            assert_eq!(sc.registry()[&e.letters], e.keyword);
            // The event's frames are the span of its letters in the input.
            let s = e.start_letter as usize;
            let n = e.letters.len();
            assert_eq!(e.start_frame, input[s].start_frame);
            assert_eq!(e.end_frame, input[s + n - 1].end_frame);
            let symbols: Vec<u32> = input[s..s + n].iter().map(|l| l.symbol).collect();
            assert_eq!(symbols, e.letters);
            assert!((e.end_frame - e.start_frame) as f64 / 60.0 > 1.0);
        }
        // The planted words are found as keywords.
        assert!(
            sc.registry().contains_key(&vec![4, 5, 6, 7]),
            "{:?}",
            sc.registry()
        );
    }

    #[test]
    fn default_settings_report_the_planted_unit_motions() {
        // [1 2 3] and [4 5 6 7] last 60-81 frames = 1-1.35 s at 60 Hz; [8 9] is too short for
        // tau_min = 1 s. Occurrence recall and precision of the two, with the default settings
        // (without the restart move, this seed falls into ever-longer unique words: 0 events).
        let input = letters(1, 3000);
        let symbols: Vec<u32> = input.iter().map(|l| l.symbol).collect();
        let planted = symbols.windows(3).filter(|w| *w == [1, 2, 3]).count()
            + symbols.windows(4).filter(|w| *w == [4, 5, 6, 7]).count();
        let mut sc =
            StreamChunker::new(&ChunkerConfig::default(), &KeywordsConfig::default(), 60.0);
        let events = feed(&mut sc, &input, 3, &mut seeded(11));
        let hits = events
            .iter()
            .filter(|e| e.letters == [1, 2, 3] || e.letters == [4, 5, 6, 7])
            .count();
        let (recall, precision) = (
            hits as f64 / planted as f64,
            hits as f64 / events.len() as f64,
        );
        assert!(
            recall >= 0.9 && precision >= 0.9,
            "recall {recall:.2} precision {precision:.2}"
        );
    }

    #[test]
    fn memory_stays_bounded_on_a_long_stream() {
        let input = letters(3, 20_000);
        let (events, sc) = run(1, &input, 8);
        assert!(sc.n_pushed() > 40_000);
        assert!(sc.history_len() <= 400 + 400 / 8);
        assert!(
            sc.n_interned_words() < 4 * 450 + 1024 + 450,
            "{} interned words",
            sc.n_interned_words()
        );
        assert!(sc.registry().len() <= ChunkerConfig::default().max_keywords);
        assert!(events.len() > 1000);
        // Counts stay consistent with the history after all the dropping.
        let (dl_doc, dl_dict) = crate::chunk::mdl::description_length(sc.seg.words(), true);
        assert!((sc.dl_total() - dl_doc - dl_dict).abs() < 1e-6 * (1.0 + dl_doc));
    }

    #[test]
    fn history_stays_bounded_without_any_recurring_word() {
        // Random letters from a large alphabet: nothing recurs, MDL makes long unique words, and
        // the history is still trimmed (cutting a word) and nothing is reported.
        let mut rng = seeded(11);
        let config = ChunkerConfig {
            history_letters: 300,
            settle_letters: 20,
            late_letters: 40,
            ..ChunkerConfig::default()
        };
        let mut sc = StreamChunker::new(&config, &KeywordsConfig::default(), 60.0);
        let mut prev = u32::MAX;
        let mut events = 0;
        for t in 0..5000 {
            let mut a = rng.random_range(0..500u32);
            if a == prev {
                a += 1;
            }
            prev = a;
            sc.push(Letter {
                symbol: a,
                start_frame: 30 * t,
                end_frame: 30 * t + 30,
            })
            .unwrap();
            if t % 4 == 3 {
                events += sc.step(&mut rng).len();
                assert!(
                    sc.history_len() <= 300 + 300 / 8,
                    "history {}",
                    sc.history_len()
                );
            }
        }
        assert_eq!(events, 0);
        let (dl_doc, dl_dict) = crate::chunk::mdl::description_length(sc.seg.words(), true);
        assert!((sc.dl_total() - dl_doc - dl_dict).abs() < 1e-6 * (1.0 + dl_doc));
    }

    #[test]
    fn a_restored_registry_keeps_ids_and_new_ids_do_not_collide() {
        let input = letters(2, 300);
        let (_, first) = run(7, &input, 3);
        let saved = first.registry().clone();
        assert!(saved.len() >= 2);
        // A second life of the daemon: same sequences, same ids, on different input.
        let config = ChunkerConfig {
            history_letters: 400,
            settle_letters: 30,
            ..ChunkerConfig::default()
        };
        let mut sc = StreamChunker::new(&config, &KeywordsConfig::default(), 60.0);
        let mut shifted = saved.clone();
        for v in shifted.values_mut() {
            *v += 100;
        }
        sc.restore_registry(shifted.clone()).unwrap();
        let mut rng = seeded(99);
        let mut events = Vec::new();
        for &l in &letters(5, 300) {
            sc.push(l).unwrap();
            events.extend(sc.step(&mut rng));
        }
        let top = *shifted.values().max().unwrap();
        for e in &events {
            match shifted.get(&e.letters) {
                Some(&id) => assert_eq!(e.keyword, id),
                // A new keyword: a new id, or a restored keyword's when it is that one with a
                // letter of context more or less.
                None if e.keyword > top => {}
                None => {
                    let forms: Vec<&[u32]> = shifted
                        .iter()
                        .filter(|&(_, &id)| id == e.keyword)
                        .map(|(k, _)| k.as_slice())
                        .chain([e.letters.as_slice()])
                        .collect();
                    assert!(
                        names_one_keyword(&forms),
                        "{:?} under {}",
                        e.letters,
                        e.keyword
                    );
                }
            }
        }
        let mut dup = BTreeMap::new();
        dup.insert(vec![1], 3);
        dup.insert(vec![2], 3);
        let err = sc.restore_registry(dup).unwrap_err();
        insta::assert_snapshot!(err.to_string(), @"invalid keyword registry: keyword id 3 names unrelated letter sequences");
        // A keyword and its form with one letter of context share an id.
        let mut alias = BTreeMap::new();
        alias.insert(vec![1, 2, 3], 4);
        alias.insert(vec![9, 1, 2, 3], 4);
        alias.insert(vec![5, 6], 2);
        sc.restore_registry(alias).unwrap();
        assert_eq!(sc.next_id, 5);
    }

    #[test]
    fn a_restored_state_continues_the_history_registry_and_reports() {
        let input = letters(2, 400);
        let (half, rest) = input.split_at(input.len() / 2);
        let config = ChunkerConfig {
            history_letters: 400,
            settle_letters: 30,
            ..ChunkerConfig::default()
        };
        let kw = KeywordsConfig::default();
        let mut sc = StreamChunker::new(&config, &kw, 60.0);
        let mut rng = seeded(5);
        for &l in half {
            sc.push(l).unwrap();
            sc.step(&mut rng);
        }
        assert!(!sc.registry().is_empty());
        let json = serde_json::to_string(&sc.state()).unwrap();
        let state: StreamChunkerState = serde_json::from_str(&json).unwrap();
        let mut back = StreamChunker::restore(&config, &kw, 60.0, state.clone()).unwrap();
        assert_eq!(back.registry(), sc.registry());
        assert_eq!(back.n_pushed(), sc.n_pushed());
        assert_eq!(back.history_words().len(), sc.history_words().len());
        assert!((back.dl_total() - sc.dl_total()).abs() < 1e-9);
        // The restored chunker ended its document: the next letter may repeat the last symbol
        // and start at frame 0 (a publisher that restarted).
        let shift = rest[0].start_frame;
        let mut events = Vec::new();
        for &l in rest {
            back.push(Letter {
                start_frame: l.start_frame - shift,
                end_frame: l.end_frame - shift,
                ..l
            })
            .unwrap();
            events.extend(back.step(&mut rng));
        }
        events.extend(back.flush(&mut rng));
        assert!(events.len() > 20, "{} events", events.len());
        for e in &events {
            assert!(e.start_letter >= state.decided.min(state.offset));
            if let Some(&id) = sc.registry().get(&e.letters) {
                assert_eq!(e.keyword, id, "a restored keyword keeps its id");
            }
        }
        // Inconsistent states are errors naming the problem.
        let mut broken = state.clone();
        broken.bounds.pop();
        insta::assert_snapshot!(
            StreamChunker::restore(&config, &kw, 60.0, broken).unwrap_err(),
            @"invalid saved chunker state: 408 letters but 407 separators and 408 document ends"
        );
        let mut broken = state.clone();
        broken.n_pushed += 1;
        assert!(StreamChunker::restore(&config, &kw, 60.0, broken).is_err());
        let mut broken = state;
        broken.reported.push((0, 0));
        assert!(StreamChunker::restore(&config, &kw, 60.0, broken).is_err());
    }

    #[test]
    fn bad_letters_are_errors() {
        let mut sc =
            StreamChunker::new(&ChunkerConfig::default(), &KeywordsConfig::default(), 60.0);
        let l = |symbol, start_frame, end_frame| Letter {
            symbol,
            start_frame,
            end_frame,
        };
        sc.push(l(1, 0, 10)).unwrap();
        let err = sc.push(l(2, 5, 12)).unwrap_err();
        insta::assert_snapshot!(err.to_string(), @"stream letter 1: starts at frame 5 before the previous letter's end 10");
        assert!(sc.push(l(1, 10, 12)).is_err());
        assert!(sc.push(l(3, 12, 12)).is_err());
        sc.push(l(2, 10, 12)).unwrap();
        assert_eq!(sc.n_pushed(), 2);
    }
}
