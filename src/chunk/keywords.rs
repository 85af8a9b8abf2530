//! Keywords = unit motions (seed study sec. 3.3): words of the chunked corpus that
//!
//! 1. occur at least `min_count` times (the study: more than once),
//! 2. have `t_min / t_max > r_tau` over their occurrences' durations, and
//! 3. have `t_min > tau_min` seconds,
//!
//! with durations from the letters' frame spans and the frame rate. t_min and t_max are taken
//! after leaving out the shortest and the longest `floor(n * duration_trim)` of the n
//! occurrences (`duration_trim = 0`: the study's criteria exactly).

use std::collections::BTreeMap;

use super::{ChunkResult, Document};
use crate::config::KeywordsConfig;
use crate::frame::FrameIndex;

/// One occurrence of a keyword: a word whose letters are the keyword's, with the index of its
/// first letter and the frames its letters span. The chunker's one occurrence type: the batch
/// extraction ([`extract`], each in a [`DocOccurrence`]) and the streaming chunker
/// ([`StreamChunker::step`](super::StreamChunker::step)) report it, and a live stream's
/// [`online::Occurrence`](crate::online::Occurrence) holds it.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Occurrence {
    /// The keyword's id (batch: its index in [`extract`]'s list; stream: its registry id).
    pub keyword: u32,
    /// The word's letters (state labels): the keyword's, or, in a stream, a form of it with a
    /// letter of context that shares its id.
    pub letters: Vec<u32>,
    /// Index of the word's first letter in its document (batch), or in the stream from its
    /// first letter (stream).
    pub start_letter: u64,
    /// First frame of the word.
    pub start_frame: FrameIndex,
    /// One past its last frame.
    pub end_frame: FrameIndex,
}

impl Occurrence {
    /// Its length in frames.
    pub fn n_frames(&self) -> FrameIndex {
        self.end_frame - self.start_frame
    }
}

/// An occurrence in a batch corpus: the document (recording) it is in and its frames in
/// seconds. Serializes as the keywords JSON of `segment --out` has it:
/// `{doc, start_letter, start_frame, end_frame, start_s, end_s}` (the keyword's id and letters
/// are its [`Keyword`]'s).
#[derive(Debug, Clone, PartialEq)]
pub struct DocOccurrence {
    /// Index of the document (recording) in the corpus.
    pub doc: usize,
    /// The occurrence in the document.
    pub word: Occurrence,
    /// `start_frame` in seconds.
    pub start_s: f64,
    /// `end_frame` in seconds.
    pub end_s: f64,
}

impl serde::Serialize for DocOccurrence {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        /// The JSON record, fields in the file's order.
        #[derive(serde::Serialize)]
        struct Record {
            doc: usize,
            start_letter: u64,
            start_frame: FrameIndex,
            end_frame: FrameIndex,
            start_s: f64,
            end_s: f64,
        }
        Record {
            doc: self.doc,
            start_letter: self.word.start_letter,
            start_frame: self.word.start_frame,
            end_frame: self.word.end_frame,
            start_s: self.start_s,
            end_s: self.end_s,
        }
        .serialize(serializer)
    }
}

/// A keyword with every occurrence.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Keyword {
    /// Its index in the list [`extract`] returns (dictionary order: count, then letters).
    pub id: u32,
    /// Its letters (state labels).
    pub letters: Vec<u32>,
    /// Shortest occurrence, seconds (t_min).
    pub t_min_s: f64,
    /// Longest occurrence, seconds (t_max).
    pub t_max_s: f64,
    /// Every occurrence, in corpus order.
    pub occurrences: Vec<DocOccurrence>,
}

/// Whether occurrences with these durations (frames) make a keyword (the three criteria).
pub fn qualifies(
    durations_frames: impl IntoIterator<Item = FrameIndex>,
    config: &KeywordsConfig,
    frame_rate_hz: f64,
) -> bool {
    let mut d: Vec<FrameIndex> = durations_frames.into_iter().collect();
    qualifies_durations(&mut d, config, frame_rate_hz)
}

/// [`qualifies`] over a slice of durations (frames), which it sorts.
pub fn qualifies_durations(
    d: &mut [FrameIndex],
    config: &KeywordsConfig,
    frame_rate_hz: f64,
) -> bool {
    let n = d.len();
    if n == 0 || n < config.min_count {
        return false;
    }
    d.sort_unstable();
    let k = (n as f64 * config.duration_trim).floor() as usize;
    let (t_min, t_max) = (d[k], d[n - 1 - k]);
    t_max > 0
        && (t_min as f64 / t_max as f64) > config.r_tau
        && (t_min as f64 / frame_rate_hz) > config.tau_min_s
}

/// The keywords of a chunked corpus with every occurrence.
///
/// # Panics
/// If `docs` is not the corpus `result` was computed from (different numbers of documents or
/// letters).
pub fn extract(
    docs: &[Document],
    result: &ChunkResult,
    config: &KeywordsConfig,
    frame_rate_hz: f64,
) -> Vec<Keyword> {
    assert_eq!(
        docs.len(),
        result.word_ends.len(),
        "keywords::extract: documents and chunk result differ"
    );
    let mut by_word: BTreeMap<Vec<u32>, Vec<DocOccurrence>> = BTreeMap::new();
    for (d, doc) in docs.iter().enumerate() {
        assert_eq!(
            result.word_ends[d].last().copied().unwrap_or(0),
            doc.len(),
            "keywords::extract: document {d} has another length than in the chunk result"
        );
        for range in result.words(d) {
            let letters = &doc.letters[range.clone()];
            let (start_frame, end_frame) =
                (letters[0].start_frame, letters[letters.len() - 1].end_frame);
            let symbols: Vec<u32> = letters.iter().map(|l| l.symbol).collect();
            let word = Occurrence {
                // Ids are assigned once the keywords are known and sorted.
                keyword: 0,
                letters: symbols.clone(),
                start_letter: range.start as u64,
                start_frame,
                end_frame,
            };
            by_word.entry(symbols).or_default().push(DocOccurrence {
                doc: d,
                word,
                start_s: start_frame as f64 / frame_rate_hz,
                end_s: end_frame as f64 / frame_rate_hz,
            });
        }
    }
    let mut keywords: Vec<Keyword> = by_word
        .into_iter()
        .filter(|(_, occ)| qualifies(occ.iter().map(|o| o.word.n_frames()), config, frame_rate_hz))
        .map(|(letters, occurrences)| {
            let dur = |o: &DocOccurrence| o.end_s - o.start_s;
            Keyword {
                id: 0,
                t_min_s: occurrences.iter().map(dur).fold(f64::INFINITY, f64::min),
                t_max_s: occurrences.iter().map(dur).fold(0.0, f64::max),
                letters,
                occurrences,
            }
        })
        .collect();
    keywords.sort_by(|a, b| {
        b.occurrences
            .len()
            .cmp(&a.occurrences.len())
            .then_with(|| a.letters.cmp(&b.letters))
    });
    for (k, kw) in keywords.iter_mut().enumerate() {
        kw.id = k as u32;
        for o in &mut kw.occurrences {
            o.word.keyword = kw.id;
        }
    }
    keywords
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chunk::{Letter, chunk_corpus};
    use crate::config::ChunkerConfig;
    use crate::rng::seeded;

    fn doc(spans: &[(u32, FrameIndex)]) -> Document {
        // (symbol, duration in frames), laid end to end from frame 0.
        let mut t = 0;
        let letters = spans
            .iter()
            .map(|&(symbol, n)| {
                t += n;
                Letter {
                    symbol,
                    start_frame: t - n,
                    end_frame: t,
                }
            })
            .collect();
        Document { letters }
    }

    fn result_of(word_ends: Vec<Vec<usize>>) -> ChunkResult {
        ChunkResult {
            word_ends,
            dictionary: vec![],
            trace: vec![],
            best_total: 0.0,
            best_dl_doc: 0.0,
            best_dl_dict: 0.0,
            initial_total: 0.0,
            bigram_alphas: None,
            objective: crate::config::ChunkObjective::Unigram,
            candidates: Vec::new(),
        }
    }

    #[test]
    fn duration_trim_leaves_out_the_extremes_only_of_many_occurrences() {
        let config = |duration_trim| KeywordsConfig {
            duration_trim,
            ..KeywordsConfig::default()
        };
        // 19 occurrences of 90 frames and one of 50 (0.83 s < tau_min; ratio 0.56).
        let mut d = vec![90; 19];
        d.push(50);
        assert!(!qualifies(d.iter().copied(), &config(0.0), 60.0));
        // floor(20 * 0.05) = 1 left out at each end: the 50 goes.
        assert!(qualifies(d.iter().copied(), &config(0.05), 60.0));
        // With 19 occurrences nothing is left out at 0.05.
        assert!(!qualifies(d[1..].iter().copied(), &config(0.05), 60.0));
        // Two short ones are too many for 0.05 of 20, not for 0.1.
        d[0] = 40;
        assert!(!qualifies(d.iter().copied(), &config(0.05), 60.0));
        assert!(qualifies(d.iter().copied(), &config(0.1), 60.0));
        // The count still counts every occurrence.
        let c = KeywordsConfig {
            min_count: 3,
            duration_trim: 0.4,
            ..KeywordsConfig::default()
        };
        assert!(!qualifies([90, 90], &c, 60.0));
        assert!(qualifies([90, 90, 90], &c, 60.0));
    }

    #[test]
    fn the_three_criteria_by_hand() {
        let config = KeywordsConfig {
            min_count: 2,
            r_tau: 0.5,
            tau_min_s: 1.0,
            duration_trim: 0.0,
            frame_rate_hz: 10.0,
        };
        // Words [1 2] (durations 20 and 30 frames = 2 s, 3 s: ratio 0.67 > 0.5, t_min 2 s > 1 s:
        // a keyword), [3] (5 and 50 frames: ratio 0.1, fails r_tau), [4] (8 and 9 frames: 0.8 s
        // fails tau_min), [5] once (fails the count).
        let docs = vec![
            doc(&[(1, 10), (2, 10), (3, 5), (4, 8), (5, 40)]),
            doc(&[(4, 9), (1, 15), (2, 15), (3, 50)]),
        ];
        let result = result_of(vec![vec![2, 3, 4, 5], vec![1, 3, 4]]);
        let kws = extract(&docs, &result, &config, 10.0);
        assert_eq!(kws.len(), 1);
        let kw = &kws[0];
        assert_eq!(kw.letters, vec![1, 2]);
        assert_eq!((kw.t_min_s, kw.t_max_s), (2.0, 3.0));
        let occ: Vec<_> = kw
            .occurrences
            .iter()
            .map(|o| {
                (
                    o.doc,
                    o.word.start_letter,
                    o.word.start_frame,
                    o.word.end_frame,
                )
            })
            .collect();
        assert_eq!(occ, vec![(0, 0, 0, 20), (1, 1, 9, 39)]);
        assert_eq!(kw.occurrences[1].start_s, 0.9);
        assert!(
            kw.occurrences
                .iter()
                .all(|o| o.word.keyword == kw.id && o.word.letters == kw.letters)
        );
        // The keywords JSON of an occurrence: its place, not its keyword (the keyword's own).
        insta::assert_snapshot!(
            serde_json::to_string(&kw.occurrences[1]).unwrap(),
            @r#"{"doc":1,"start_letter":1,"start_frame":9,"end_frame":39,"start_s":0.9,"end_s":3.9}"#
        );
        // Loosening each criterion admits the word it rejected.
        let loose = KeywordsConfig {
            r_tau: 0.05,
            tau_min_s: 0.1,
            min_count: 1,
            ..config
        };
        let all: Vec<_> = extract(&docs, &result, &loose, 10.0)
            .into_iter()
            .map(|k| k.letters)
            .collect();
        assert_eq!(all, vec![vec![1, 2], vec![3], vec![4], vec![5]]);
    }

    #[test]
    fn keywords_of_a_chunked_motion_like_corpus() {
        // A unit motion [10 7 14] of ~1.5 s repeated between varying filler states.
        let mut labels = Vec::new();
        for k in 0..12u32 {
            for (s, n) in [(10, 30), (7, 30), (14, 30), (20 + k % 4, 20)] {
                labels.extend(std::iter::repeat_n(s, n + (k as usize % 3)));
            }
        }
        let docs = vec![Document::from_labels(&labels)];
        let result = chunk_corpus(
            &[docs[0].symbols()],
            &ChunkerConfig::default(),
            &mut seeded(2),
        );
        let config = KeywordsConfig::default();
        let kws = extract(&docs, &result, &config, 60.0);
        assert!(
            kws.iter()
                .any(|k| k.letters.windows(3).any(|w| w == [10, 7, 14])),
            "{:?}",
            kws.iter().map(|k| &k.letters).collect::<Vec<_>>()
        );
        for k in &kws {
            assert!(k.occurrences.len() >= 2 && k.t_min_s > 1.0 && k.t_min_s / k.t_max_s > 0.5);
        }
    }
}
