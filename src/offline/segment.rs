//! The batch segmentation pipeline: one reduction and one sticky HDP-HMM shared by all
//! recordings, `sweeps` blocked Gibbs sweeps, and the labels of the best sample.
//!
//! The reported sample is the one with the highest log joint density (see
//! [`SweepTrace::ln_joint`]) over the sweeps (a MAP-style summary of the chain; the trace shows
//! every sweep). Its labels are then chunked (the second articulation, [`crate::chunk`]) into
//! words, and the keywords among them are the unit motions.

use serde::Serialize;

use crate::chunk::keywords::{self, Keyword};
use crate::chunk::{ChunkResult, Document, chunk_corpus};
use crate::config::Config;
use crate::frame::Recording;
use crate::model::{Priors, StickyHdpHmm, SweepTrace};
use crate::reduce::Projection;
use crate::rng::{child, seeded};

/// The parameters of one sample, for output.
#[derive(Debug, Clone, Serialize)]
pub struct ModelSnapshot {
    /// L.
    pub truncation: usize,
    /// States with at least one frame in this sample, ascending.
    pub states_used: Vec<usize>,
    /// α, γ, κ of the sample.
    pub alpha: f64,
    /// γ.
    pub gamma: f64,
    /// κ.
    pub kappa: f64,
    /// β.
    pub beta: Vec<f64>,
    /// π, L rows of L.
    pub pi: Vec<Vec<f64>>,
    /// π₀.
    pub pi0: Vec<f64>,
    /// μ_k for every state.
    pub means: Vec<Vec<f64>>,
    /// Σ_k for every state (row-major D × D).
    pub covs: Vec<Vec<Vec<f64>>>,
}

impl ModelSnapshot {
    fn of(model: &StickyHdpHmm, labels: &[Vec<u32>]) -> Self {
        let l = model.n_states();
        let mut used = vec![false; l];
        for z in labels.iter().flatten() {
            used[*z as usize] = true;
        }
        let pi = model.transition_matrix();
        let (alpha, gamma, kappa) = model.hyperparameters();
        Self {
            truncation: l,
            states_used: (0..l).filter(|&k| used[k]).collect(),
            alpha,
            gamma,
            kappa,
            beta: model.beta().to_vec(),
            pi: pi.chunks(l).map(<[f64]>::to_vec).collect(),
            pi0: model.initial_distribution().to_vec(),
            means: model
                .states()
                .iter()
                .map(|g| g.mean.iter().copied().collect())
                .collect(),
            covs: model
                .states()
                .iter()
                .map(|g| {
                    g.cov
                        .row_iter()
                        .map(|r| r.iter().copied().collect())
                        .collect()
                })
                .collect(),
        }
    }
}

/// One sweep of the trace.
#[derive(Debug, Clone, Serialize)]
pub struct TraceRow {
    /// 1-based sweep number.
    pub sweep: usize,
    /// The sweep's report.
    #[serde(flatten)]
    pub trace: SweepTrace,
}

/// Everything `segment` produces.
#[derive(Debug, Clone, Serialize)]
pub struct Segmentation {
    /// The fitted reduction.
    pub reduction: Projection,
    /// Per recording: name and frame count.
    pub recordings: Vec<RecordingSummary>,
    /// The best sample's parameters.
    pub model: ModelSnapshot,
    /// Per-sweep trace.
    pub trace: Vec<TraceRow>,
    /// The sweep whose sample is reported (1-based).
    pub best_sweep: usize,
    /// Median wall time of a sweep.
    pub seconds_per_sweep: f64,
    /// The seed used.
    pub seed: u64,
    /// The second articulation: documents, dictionary, description lengths, keywords.
    pub chunking: Chunking,
    /// The best sample's state label per frame, per recording.
    #[serde(skip)]
    pub labels: Vec<Vec<u32>>,
}

/// One line of `--events-out`, keys in the contract's order (DESIGN.md sec. 5).
#[derive(Serialize)]
struct OfflineEvent<'a> {
    stream: usize,
    keyword: u32,
    letters: &'a [u32],
    start_frame: usize,
    end_frame: usize,
    start_ns: u64,
    end_ns: u64,
}

/// The labels chunked into words and the keywords (unit motions) found among them.
#[derive(Debug, Clone, Serialize)]
pub struct Chunking {
    /// Frame rate the durations use (Hz).
    pub frame_rate_hz: f64,
    /// Per recording, its document: the labels with runs collapsed, each letter with its frames.
    pub documents: Vec<Document>,
    /// The chunker's best sample: word ends per document, dictionary with counts, the
    /// description-length trace per sweep and the best L(d) + L(dict).
    pub result: ChunkResult,
    /// Keywords with every occurrence (`doc` = recording index; frames end-exclusive).
    pub keywords: Vec<Keyword>,
}

impl Chunking {
    /// Chunks per-recording label sequences and extracts keywords (seed study sec. 3).
    pub fn of_labels(labels: &[Vec<u32>], config: &Config, frame_rate_hz: f64, seed: u64) -> Self {
        let documents: Vec<Document> = labels.iter().map(|z| Document::from_labels(z)).collect();
        let symbols: Vec<Vec<u32>> = documents.iter().map(Document::symbols).collect();
        // A child stream, so the chunker's draws do not depend on how many the sampler made.
        let mut rng = child(seed, 1);
        let result = chunk_corpus(&symbols, &config.chunker, &mut rng);
        let keywords = keywords::extract(&documents, &result, &config.keywords, frame_rate_hz);
        Self {
            frame_rate_hz,
            documents,
            result,
            keywords,
        }
    }

    /// One event per keyword occurrence in the DESIGN.md event format (JSON Lines), in time
    /// order per recording: `stream` is the recording's index, times are ns from its start.
    pub fn events_jsonl(&self) -> String {
        let mut rows: Vec<(usize, usize, &Keyword, usize)> = Vec::new();
        for k in &self.keywords {
            for o in &k.occurrences {
                rows.push((o.doc, o.start_frame, k, o.end_frame));
            }
        }
        rows.sort_by_key(|&(doc, start, k, _)| (doc, start, k.id));
        let ns = |frame: usize| (frame as f64 / self.frame_rate_hz * 1e9).round() as u64;
        let mut out = String::new();
        for (doc, start, k, end) in rows {
            let row = OfflineEvent {
                stream: doc,
                keyword: k.id,
                letters: &k.letters,
                start_frame: start,
                end_frame: end,
                start_ns: ns(start),
                end_ns: ns(end),
            };
            out.push_str(&serde_json::to_string(&row).expect("plain numbers serialise"));
            out.push('\n');
        }
        out
    }
}

/// A recording's line in the output.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingSummary {
    /// File stem.
    pub name: String,
    /// Source path.
    pub path: String,
    /// Frames.
    pub frames: usize,
}

/// Runs the pipeline; `on_sweep(i, trace)` is called after every sweep (progress display).
pub fn segment(
    recordings: &[Recording],
    config: &Config,
    mut on_sweep: impl FnMut(usize, &SweepTrace),
) -> crate::Result<Segmentation> {
    let n_dims = recordings.first().map_or(0, |r| r.n_dims);
    let blocks: Vec<&[f64]> = recordings.iter().map(|r| r.values.as_slice()).collect();
    let reduction = Projection::fit(&blocks, n_dims, &config.reduce)?;
    let reduced: Vec<Vec<f64>> = blocks
        .iter()
        .map(|b| reduction.project(b))
        .collect::<Result<_, _>>()?;
    let seqs: Vec<&[f64]> = reduced.iter().map(Vec::as_slice).collect();
    let priors = Priors::from_config(&config.model, &reduction.variances)?;
    let mut model = StickyHdpHmm::new(&config.model, priors)?;
    let mut rng = seeded(config.sampler.seed);
    model.initialize(&seqs, &mut rng)?;
    let mut labels: Vec<Vec<u32>> = vec![Vec::new(); seqs.len()];
    let mut trace = Vec::with_capacity(config.sampler.sweeps);
    let mut best: Option<(f64, usize, Vec<Vec<u32>>, ModelSnapshot)> = None;
    for i in 0..config.sampler.sweeps.max(1) {
        let t = model.sweep(&seqs, &mut labels, &mut rng)?;
        on_sweep(i + 1, &t);
        if best.as_ref().is_none_or(|b| t.ln_joint > b.0) {
            best = Some((
                t.ln_joint,
                i + 1,
                labels.clone(),
                ModelSnapshot::of(&model, &labels),
            ));
        }
        trace.push(TraceRow {
            sweep: i + 1,
            trace: t,
        });
    }
    let (_, best_sweep, labels, snapshot) = best.expect("at least one sweep");
    let frame_rate_hz = recordings
        .first()
        .and_then(|r| r.frame_rate_hz)
        .unwrap_or(config.keywords.frame_rate_hz);
    let chunking = Chunking::of_labels(&labels, config, frame_rate_hz, config.sampler.seed);
    let mut secs: Vec<f64> = trace.iter().map(|r| r.trace.seconds).collect();
    secs.sort_by(f64::total_cmp);
    let seconds_per_sweep = secs[secs.len() / 2];
    Ok(Segmentation {
        reduction,
        recordings: recordings
            .iter()
            .map(|r| RecordingSummary {
                name: r.name.clone(),
                path: r.path.display().to_string(),
                frames: r.n_frames(),
            })
            .collect(),
        model: snapshot,
        trace,
        best_sweep,
        seconds_per_sweep,
        seed: config.sampler.seed,
        chunking,
        labels,
    })
}
