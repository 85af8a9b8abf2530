//! A live model started from a batch fit: what `segment --save-model` writes and `daemon
//! --model` starts every new stream from (docs/model.md, "A live model from a batch fit").
//!
//! The file holds a stream's whole state as a checkpoint would ([`StreamModelState`]): the
//! batch reduction; the best sample's parameters with every batch frame in the rolling
//! posterior's memory (labels fixed at the sample's); the chunker's history (the newest
//! `chunker.history_letters` letters of the batch documents with the batch segmentation, all
//! decided and none to be reported again) and its keyword registry (letters -> the batch
//! keyword ids). A stream started from it labels from its first tick with the batch states,
//! segments with the batch lexicon and reports the batch keywords under their batch ids. The
//! keywords are listed as well, for `articulate keywords`.

use serde::{Deserialize, Serialize};

use super::segment::Segmentation;
use crate::chunk::{KeywordMemory, StreamChunkerState};
use crate::config::Config;
use crate::frame::{FrameIndex, Recording};
use crate::model::{Priors, StickyHdpHmm};
use crate::online::{Refitted, StreamModelState};

/// Version of the model file layout.
pub const MODEL_FILE_SCHEMA: u32 = 1;

/// Occurrences of each keyword listed in the file.
const LISTED_OCCURRENCES: usize = 5;

/// Durations of each keyword's newest batch occurrences its memory keeps.
const REMEMBERED: usize = 16;

/// A saved live model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LiveModel {
    /// [`MODEL_FILE_SCHEMA`].
    pub schema: u32,
    /// Frame rate the keyword durations use, Hz.
    pub frame_rate_hz: f64,
    /// The recordings fitted: name and frame count.
    pub recordings: Vec<(String, usize)>,
    /// The batch keywords with their ids.
    pub keywords: Vec<KeywordSummary>,
    /// The state every new stream starts from.
    pub stream: StreamModelState,
}

/// One keyword of a saved model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeywordSummary {
    /// The id a stream reports it under.
    pub id: u32,
    /// Its letters (state labels).
    pub letters: Vec<u32>,
    /// Occurrences in the batch fit.
    pub count: usize,
    /// Shortest and longest occurrence, seconds.
    pub duration_s: (f64, f64),
    /// A few occurrences: recording index, first frame, one past the last frame.
    pub examples: Vec<(usize, FrameIndex, FrameIndex)>,
}

/// Errors of a model file.
#[derive(Debug, thiserror::Error)]
pub enum LiveModelError {
    /// Not a model of the sticky HDP-HMM.
    #[error("only a sticky-hdp fit can start live streams (this one is {0})")]
    Kind(String),
    /// The file's layout is another version.
    #[error("{path}: model file schema {found}, this build reads {MODEL_FILE_SCHEMA}")]
    Schema {
        /// The file.
        path: std::path::PathBuf,
        /// Found.
        found: u32,
    },
    /// The file cannot be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: std::path::PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not a model file.
    #[error("{path} is not a model file: {message}")]
    Parse {
        /// The file.
        path: std::path::PathBuf,
        /// What the parser said.
        message: String,
    },
}

impl LiveModel {
    /// The live model of a batch fit of `recordings` with `config`. The stream goes on from the
    /// fit's words with its streaming (unigram) chunker, so a fit meant for a model file is best
    /// chunked with [`crate::config::ChunkerConfig::for_stream`] (as `segment --save-model`
    /// does): an `auto` fit that kept the bigram code's words hands the stream words chosen
    /// under another code (docs/chunking.md, "Streams stay unigram").
    pub fn of_fit(
        recordings: &[Recording],
        seg: &Segmentation,
        config: &Config,
        rng: &mut impl rand::Rng,
    ) -> crate::Result<Self> {
        Self::of_fit_remembering(recordings, seg, config, rng, usize::MAX)
    }

    /// [`LiveModel::of_fit`] whose memory holds only the first `remembered` rows of each
    /// recording (a refit: the stream feeds the model the rest again).
    fn of_fit_remembering(
        recordings: &[Recording],
        seg: &Segmentation,
        config: &Config,
        rng: &mut impl rand::Rng,
        remembered: usize,
    ) -> crate::Result<Self> {
        if seg.kind != crate::config::ModelKind::StickyHdp {
            return Err(LiveModelError::Kind(format!("{:?}", seg.kind)).into());
        }
        let variance = seg.reduction.variances.clone();
        let priors = Priors::from_config(&config.model, &variance)?;
        let mut model: StickyHdpHmm = seg.model.restore(&config.model, priors)?;
        model.enable_memory();
        for (rec, z) in recordings.iter().zip(&seg.labels) {
            let rows = remembered.min(rec.n_frames());
            let y = seg.reduction.project(&rec.values[..rows * rec.n_dims])?;
            model.absorb_sequence(&y, z, rng);
            model.end_memory_sequence();
        }
        let n_values = seg.reduction.dims_in;
        let chunker = chunker_state(seg, config.chunker.history_letters);
        let c = &seg.chunking;
        let keywords = c
            .keywords
            .iter()
            .map(|k| KeywordSummary {
                id: k.id,
                letters: k.letters.clone(),
                count: k.occurrences.len(),
                duration_s: (k.t_min_s, k.t_max_s),
                examples: k
                    .occurrences
                    .iter()
                    .take(LISTED_OCCURRENCES)
                    .map(|o| (o.doc, o.word.start_frame, o.word.end_frame))
                    .collect(),
            })
            .collect();
        Ok(Self {
            schema: MODEL_FILE_SCHEMA,
            frame_rate_hz: c.frame_rate_hz,
            recordings: seg
                .recordings
                .iter()
                .map(|r| (r.name.clone(), r.frames))
                .collect(),
            keywords,
            stream: StreamModelState {
                n_values,
                projection: seg.reduction.clone(),
                prior_variance: Some(variance),
                model: Some(crate::model::ModelSnapshot::of(&model, &seg.labels)),
                chunker,
            },
        })
    }

    /// A stream's refit (`window.refit_at_s`, the daemon's [`crate::online::BatchFit`]): the
    /// batch pipeline over its frames `rec`, the live model of that fit remembering the first
    /// `remembered` rows (the stream feeds it the rest), and every keyword occurrence in rows of
    /// `rec`. The fit's words are found under the streaming chunker's code (with `[chunker]
    /// objective = "auto"`, the unigram one: the stream goes on from them).
    pub fn refit(rec: &Recording, remembered: usize, config: &Config) -> crate::Result<Refitted> {
        let config = &Config {
            chunker: config.chunker.for_stream(),
            ..config.clone()
        };
        let recordings = std::slice::from_ref(rec);
        let seg = crate::offline::segment::segment(recordings, config, |_, _| {})?;
        let mut rng = crate::rng::child(config.sampler.seed, 2);
        let live = Self::of_fit_remembering(recordings, &seg, config, &mut rng, remembered)?;
        let occurrences = seg
            .chunking
            .keywords
            .iter()
            .flat_map(|k| {
                k.occurrences
                    .iter()
                    .map(move |o| (k.id, o.word.start_frame, o.word.end_frame))
            })
            .collect();
        Ok(Refitted {
            state: live.stream,
            occurrences,
        })
    }

    /// A recording through the per-stream pipeline as the daemon runs it
    /// ([`crate::online::run_recording_from`] with the daemon's refits, [`LiveModel::refit`]):
    /// new with `None`, else from `start` (a model file's state, as `daemon --model`).
    pub fn run_as_daemon(
        config: std::sync::Arc<Config>,
        stream_id: u32,
        rec: &Recording,
        start: Option<StreamModelState>,
    ) -> crate::Result<crate::online::RecordingRun> {
        crate::online::run_recording_from(config, stream_id, rec, start, Some(Self::refit))
    }

    /// Reads a model file; errors name the file and what is wrong with it.
    pub fn load(path: &std::path::Path) -> Result<Self, LiveModelError> {
        let text = std::fs::read_to_string(path).map_err(|source| LiveModelError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let model: LiveModel = serde_json::from_str(&text).map_err(|e| LiveModelError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        if model.schema != MODEL_FILE_SCHEMA {
            return Err(LiveModelError::Schema {
                path: path.to_path_buf(),
                found: model.schema,
            });
        }
        Ok(model)
    }

    /// Writes the model file (pretty JSON).
    pub fn save(&self, path: &std::path::Path) -> crate::Result<()> {
        let json = serde_json::to_string(self).expect("a model serialises");
        std::fs::write(path, json).map_err(|source| crate::Error::Write {
            path: path.to_path_buf(),
            source,
        })
    }
}

/// The streaming chunker's state after the batch documents: the newest `history_letters`
/// letters with the batch segmentation, each recording a document of its own, all decided and
/// marked reported (a stream reports only what it sees), the words before it remembered by the
/// lexicon, the registry = the batch keywords.
fn chunker_state(seg: &Segmentation, history_letters: usize) -> StreamChunkerState {
    let c = &seg.chunking;
    let (mut letters, mut bounds, mut doc_ends) = (Vec::new(), Vec::new(), Vec::new());
    for (d, doc) in c.documents.iter().enumerate() {
        let ends: std::collections::BTreeSet<usize> =
            c.result.word_ends[d].iter().copied().collect();
        for (i, l) in doc.letters.iter().enumerate() {
            letters.push(*l);
            bounds.push(ends.contains(&(i + 1)) || i + 1 == doc.letters.len());
            doc_ends.push(i + 1 == doc.letters.len());
        }
    }
    let n = letters.len();
    let drop = n.saturating_sub(history_letters);
    // Start the kept history at a word boundary, so no word is cut.
    let drop = (drop..n).find(|&i| i == 0 || bounds[i - 1]).unwrap_or(n);
    let n_pushed = n as u64;
    let offset = drop as u64;
    // The batch words before the kept history are the lexicon's memory.
    let mut remembered = std::collections::BTreeMap::<Vec<u32>, u64>::new();
    let mut start = 0;
    for i in 0..drop {
        if bounds[i] {
            let word = letters[start..=i].iter().map(|l| l.symbol).collect();
            *remembered.entry(word).or_default() += 1;
            start = i + 1;
        }
    }
    StreamChunkerState {
        letters: letters.split_off(drop),
        bounds: bounds.split_off(drop),
        doc_ends: doc_ends.split_off(drop),
        offset,
        n_pushed,
        decided: n_pushed,
        reported: if n_pushed > offset {
            vec![(offset, n_pushed)]
        } else {
            Vec::new()
        },
        registry: c
            .keywords
            .iter()
            .map(|k| (k.letters.clone(), k.id))
            .collect(),
        dropped_keywords: 0,
        n_steps: 0,
        resume: None,
        reported_keywords: Vec::new(),
        // Every batch occurrence is remembered, so the batch keywords stay keywords once the
        // stream's own letters have replaced the batch history.
        keyword_memory: c
            .keywords
            .iter()
            .map(|k| {
                let n = k.occurrences.len();
                let durations = k.occurrences[n.saturating_sub(REMEMBERED)..]
                    .iter()
                    .map(|o| o.word.n_frames())
                    .collect();
                (
                    k.id,
                    KeywordMemory {
                        count: n as f64,
                        durations,
                    },
                )
            })
            .collect(),
        remembered_words: remembered.into_iter().collect(),
        next_id: 0,
    }
}
