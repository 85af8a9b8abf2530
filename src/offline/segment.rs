//! The batch segmentation pipeline: one reduction and one model shared by all recordings,
//! `sweeps` iterations, and the labels of the best sample.
//!
//! The model is `baseline.model`: the sticky HDP-HMM, or one of the seed study's baselines
//! (sec. 5.3), the finite Bayes-HMM (the same blocked Gibbs sweep with β fixed) or the ML-HMM
//! (Baum-Welch). For the samplers the reported sample is the one with the highest log joint
//! density (see [`SweepTrace::ln_joint`]) over the sweeps (a MAP-style summary of the chain; the
//! trace shows every sweep); for the ML-HMM it is the last iteration's parameters with their
//! Viterbi labels. Its labels are then chunked (the second articulation, [`crate::chunk`]) into
//! words, and the keywords among them are the unit motions.

use serde::Serialize;

use crate::chunk::EventKind;
use crate::chunk::bouts::{CorpusBouts, corpus_bouts};
use crate::chunk::keywords::{self, Keyword};
use crate::chunk::{ChunkResult, Document, chunk_corpus};
use crate::config::{Config, InitMode, ModelKind};
use crate::frame::{FrameIndex, Recording};
pub use crate::model::ModelSnapshot;
use crate::model::kmeans::kmeans;
use crate::model::{MlHmm, Priors, StickyHdpHmm, SweepTrace};
use crate::reduce::Projection;
use crate::rng::{SeedRng, child, seeded};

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
    /// The model fitted (`baseline.model`).
    pub kind: ModelKind,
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
    /// Repetition bouts (`bouts`: keyword, count, period and spread, frames; `bout_units`: the
    /// ids of bout units that are no keywords), `src/chunk/bouts.rs`.
    #[serde(flatten)]
    pub bouts: CorpusBouts,
}

impl Chunking {
    /// Chunks per-recording label sequences, extracts keywords (seed study sec. 3) and finds
    /// their repetition bouts, periodic runs over `frames` (per recording, row-major, `n_dims`
    /// values each) included.
    pub fn of_labels(
        labels: &[Vec<u32>],
        frames: &[&[f64]],
        n_dims: usize,
        config: &Config,
        frame_rate_hz: f64,
        seed: u64,
    ) -> Self {
        let documents: Vec<Document> = labels.iter().map(|z| Document::from_labels(z)).collect();
        let symbols: Vec<Vec<u32>> = documents.iter().map(Document::symbols).collect();
        // A child stream, so the chunker's draws do not depend on how many the sampler made.
        let mut rng = child(seed, 1);
        let result = chunk_corpus(&symbols, &config.chunker, &mut rng);
        let keywords = keywords::extract(&documents, &result, &config.keywords, frame_rate_hz);
        let bouts = corpus_bouts(
            &documents,
            &keywords,
            frames,
            n_dims,
            &config.bouts,
            frame_rate_hz,
        );
        Self {
            frame_rate_hz,
            documents,
            result,
            keywords,
            bouts,
        }
    }

    /// Per frame of document `doc` (`n_frames` frames), the id of the keyword whose bout or
    /// occurrence covers it, or -1: a periodic run's bout over a keyword's bout over an
    /// occurrence (`segment --behaviour-labels-dir`).
    pub fn behaviour_labels(&self, doc: usize, n_frames: usize) -> Vec<i64> {
        let mut z = vec![-1i64; n_frames];
        let mut paint = |start: FrameIndex, end: FrameIndex, id: u32| {
            let end = (end as usize).min(n_frames);
            for v in z.iter_mut().take(end).skip(start as usize) {
                *v = i64::from(id);
            }
        };
        for k in &self.keywords {
            for o in k.occurrences.iter().filter(|o| o.doc == doc) {
                paint(o.word.start_frame, o.word.end_frame, k.id);
            }
        }
        for periodic in [false, true] {
            for b in &self.bouts.bouts {
                if b.doc == doc && b.periodic_run == periodic {
                    paint(b.bout.start_frame, b.bout.end_frame, b.bout.keyword);
                }
            }
        }
        z
    }

    /// One event per keyword occurrence and two per bout (its start and its end) in the event
    /// format (docs/ipc.md; JSON Lines), in the order a live stream decides them per recording
    /// (an occurrence at its end, a bout's start at its second repetition's end): `stream` is the
    /// recording's index, times are ns from its start.
    pub fn events_jsonl(&self) -> String {
        let ns = |frames: f64| (frames / self.frame_rate_hz * 1e9).round() as u64;
        // (document, the frame it is decided at, order, record): an occurrence at its end, a
        // bout's start at its second repetition's end, its end at its last one's.
        // An occurrence's record; a bout's adds its kind, count and periods.
        let record = |doc: usize, keyword: u32, letters: &[u32], start: FrameIndex, end| {
            crate::online::EventRecord {
                stream: doc as u32,
                kind: EventKind::Occurrence,
                keyword,
                letters: letters.to_vec(),
                start_frame: start,
                end_frame: end,
                start_ns: ns(start as f64),
                end_ns: ns(end as f64),
                count: None,
                period_ns: None,
                period_spread_ns: None,
                event: None,
                publish_ns: None,
                decided_frame: None,
            }
        };
        let mut rows: Vec<(usize, FrameIndex, u32, crate::online::EventRecord)> = Vec::new();
        for o in self.keywords.iter().flat_map(|k| &k.occurrences) {
            let w = &o.word;
            let row = record(o.doc, w.keyword, &w.letters, w.start_frame, w.end_frame);
            rows.push((o.doc, w.end_frame, 0, row));
        }
        for (doc, kind, b) in &self.bouts.events {
            let row = crate::online::EventRecord {
                kind: *kind,
                count: Some(b.count),
                period_ns: Some(ns(b.period_frames)),
                period_spread_ns: Some(ns(b.period_spread_frames)),
                ..record(*doc, b.keyword, &b.letters, b.start_frame, b.end_frame)
            };
            rows.push((*doc, b.end_frame, 1 + kind.code(), row));
        }
        rows.sort_by_key(|(doc, at, order, r)| (*doc, *at, *order, r.start_frame, r.keyword));
        let mut out = String::new();
        for (_, _, _, row) in rows {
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
    let frame_rate_hz = recordings
        .first()
        .and_then(|r| r.frame_rate_hz)
        .unwrap_or(config.keywords.frame_rate_hz);
    // The model's stickiness is a duration in seconds: κ is fixed here at the frames' rate.
    let config = &Config {
        model: config.model.at_rate(frame_rate_hz),
        ..config.clone()
    };
    let mut rng = seeded(config.sampler.seed);
    let kind = config.baseline.model;
    let input = FitInput {
        config,
        reduction: &reduction,
        seqs: &seqs,
    };
    let Fit {
        trace,
        best_sweep,
        labels,
        snapshot,
    } = if let ModelKind::MlHmm = kind {
        fit_ml_hmm(&input, &mut rng, &mut on_sweep)?
    } else {
        fit_sampler(&input, &mut rng, &mut on_sweep)?
    };
    let chunking = Chunking::of_labels(
        &labels,
        &seqs,
        reduction.dims_out,
        config,
        frame_rate_hz,
        config.sampler.seed,
    );
    let mut secs: Vec<f64> = trace.iter().map(|r| r.trace.seconds).collect();
    secs.sort_by(f64::total_cmp);
    let seconds_per_sweep = secs[secs.len() / 2];
    Ok(Segmentation {
        kind,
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

/// What a fit runs on: the config, the reduction and the reduced recordings.
#[derive(Clone, Copy)]
struct FitInput<'a> {
    config: &'a Config,
    reduction: &'a Projection,
    seqs: &'a [&'a [f64]],
}

impl FitInput<'_> {
    /// Empty labels (one sequence per recording) and an empty trace, for `sampler.sweeps`.
    fn empty_results(&self) -> (Vec<Vec<u32>>, Vec<TraceRow>) {
        let labels = vec![Vec::new(); self.seqs.len()];
        (labels, Vec::with_capacity(self.config.sampler.sweeps))
    }
}

/// What fitting a model to the reduced recordings leaves: the trace of every sweep, and the
/// reported sample (its sweep, labels and model).
struct Fit {
    /// Every sweep's report.
    trace: Vec<TraceRow>,
    /// The 1-based sweep of the reported sample.
    best_sweep: usize,
    /// The reported labels, per recording.
    labels: Vec<Vec<u32>>,
    /// The reported model.
    snapshot: ModelSnapshot,
}

/// Fits the ML-HMM by Baum-Welch from k-means (`sampler.sweeps` iterations, at least one):
/// the reported parameters are the last iteration's, labels their Viterbi path.
fn fit_ml_hmm(
    fit: &FitInput<'_>,
    rng: &mut SeedRng,
    on_sweep: &mut impl FnMut(usize, &SweepTrace),
) -> crate::Result<Fit> {
    let (mut labels, mut trace) = fit.empty_results();
    let seqs = fit.seqs;
    let n_sweeps = fit.config.sampler.sweeps.max(1);
    let b = &fit.config.baseline;
    let mut model = MlHmm::new(fit.reduction.dims_out, b.states, b.epsilon)?;
    model.init_kmeans(seqs, b.kmeans_iterations, b.kmeans_restarts, rng)?;
    for i in 0..n_sweeps {
        let t = model.iterate(seqs)?;
        on_sweep(i + 1, &t);
        trace.push(TraceRow {
            sweep: i + 1,
            trace: t,
        });
    }
    for (data, z) in seqs.iter().zip(labels.iter_mut()) {
        model.viterbi(data, z)?;
    }
    let snapshot = ModelSnapshot::of_ml(&model, &labels);
    Ok(Fit {
        trace,
        best_sweep: n_sweeps,
        labels,
        snapshot,
    })
}

/// Fits the sticky HDP-HMM, or the finite Bayes-HMM, by blocked Gibbs (`sampler.sweeps`
/// sweeps, at least one): the reported sample is the sweep with the highest log joint density.
fn fit_sampler(
    fit: &FitInput<'_>,
    rng: &mut SeedRng,
    on_sweep: &mut impl FnMut(usize, &SweepTrace),
) -> crate::Result<Fit> {
    let FitInput {
        config,
        reduction,
        seqs,
    } = *fit;
    let (mut labels, mut trace) = fit.empty_results();
    let mut best: Option<(f64, usize, Vec<Vec<u32>>, ModelSnapshot)> = None;
    let n_sweeps = config.sampler.sweeps.max(1);
    let kind = config.baseline.model;
    let priors = Priors::from_config(&config.model, &reduction.variances)?;
    let mut model = match kind {
        ModelKind::BayesHmm => StickyHdpHmm::finite(
            &config.model,
            priors,
            config.baseline.states,
            config.baseline.row_concentration,
        )?,
        _ => StickyHdpHmm::from_config(&config.model, priors, &reduction.variances, seqs)?,
    };
    let b = &config.baseline;
    if kind == ModelKind::BayesHmm && config.model.init == InitMode::Kmeans {
        // K states and K clusters: a seeding alone often leaves two clusters to one state,
        // a mode the sampler rarely leaves; start from refined k-means centres instead.
        let frames: Vec<&[f64]> = seqs
            .iter()
            .flat_map(|s| s.chunks_exact(reduction.dims_out))
            .collect();
        let (centres, _) = kmeans(
            &frames,
            b.states,
            b.kmeans_iterations,
            b.kmeans_restarts,
            rng,
        );
        for (k, c) in centres.into_iter().enumerate() {
            let mut g = model.states()[k].clone();
            g.mean = nalgebra::DVector::from_vec(c);
            model.set_state(k, g);
        }
    } else {
        model.initialize(seqs, rng)?;
    }
    for i in 0..n_sweeps {
        let t = model.sweep(seqs, &mut labels, rng)?;
        on_sweep(i + 1, &t);
        // A model made here scores every sweep (`StickyHdpHmm::set_scored` defaults to on).
        let score = t.ln_joint.unwrap_or(f64::NEG_INFINITY);
        if best.as_ref().is_none_or(|b| score > b.0) {
            best = Some((
                score,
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
    Ok(Fit {
        trace,
        best_sweep,
        labels,
        snapshot,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::config::Kappa;
    use crate::metrics::hamming_error;
    use crate::model::baum_welch::planted_hmm;

    /// Two recordings of one planted 4-state HMM in 3 dimensions, and the true labels of both.
    pub(crate) fn recordings() -> (Vec<Recording>, Vec<i64>) {
        let means = vec![
            vec![0.0, 0.0, 0.0],
            vec![4.0, 0.0, 1.0],
            vec![0.0, 4.0, -1.0],
            vec![3.0, 3.0, 3.0],
        ];
        let mut pi = vec![0.01; 16];
        for k in 0..4 {
            pi[k * 4 + k] = 0.97;
        }
        let (data, truth) = planted_hmm(11, 1200, &means, 0.7, &pi);
        let rec = |name: &str, values: &[f64]| Recording {
            name: name.into(),
            path: format!("{name}.csv").into(),
            n_dims: 3,
            channels: None,
            frame_rate_hz: None,
            values: values.to_vec(),
        };
        (
            vec![rec("a", &data[..700 * 3]), rec("b", &data[700 * 3..])],
            truth,
        )
    }

    pub(crate) fn run(kind: ModelKind, states: usize) -> (Segmentation, f64) {
        let (recs, truth) = recordings();
        let mut config = Config::default();
        config.reduce.dims = std::num::NonZeroUsize::new(3);
        config.sampler.sweeps = 40;
        config.sampler.seed = 3;
        config.model.truncation = 10;
        config.baseline.model = kind;
        config.baseline.states = states;
        let s = segment(&recs, &config, |_, _| {}).unwrap();
        let pred: Vec<i64> = s.labels.iter().flatten().map(|&z| z as i64).collect();
        let h = hamming_error(&truth, &pred);
        (s, h)
    }

    /// Hamming errors of the defaults on one smooth motion captured at 120 Hz and at 30 Hz
    /// (every 4th frame), sampler seeds 1-3, each with `edit` applied to the config: (against
    /// the truth at 120 Hz, at 30 Hz, between the two after matching), each the mean of the seeds.
    fn two_rates(edit: impl Fn(&mut Config)) -> (f64, f64, f64) {
        let chain = crate::synth::smooth_pose_chain(1, 120.0, 240.0, 6, 6);
        let d = chain.n_dims;
        let at = |step: usize, rate: f64| Recording {
            name: format!("r{rate}"),
            path: format!("r{rate}.csv").into(),
            n_dims: d,
            channels: None,
            frame_rate_hz: Some(rate),
            values: chain
                .data
                .chunks_exact(d)
                .step_by(step)
                .flatten()
                .copied()
                .collect(),
        };
        let (hi, lo) = (at(1, 120.0), at(4, 30.0));
        let truth: Vec<i64> = chain.labels.iter().map(|&l| i64::from(l)).collect();
        let truth_lo: Vec<i64> = truth.iter().step_by(4).copied().collect();
        let mut sums = (0.0, 0.0, 0.0);
        for seed in 1..=3 {
            let mut config = Config::default();
            config.sampler.seed = seed;
            edit(&mut config);
            let labels = |r: &Recording| -> Vec<i64> {
                let seg = segment(std::slice::from_ref(r), &config, |_, _| {}).unwrap();
                seg.labels[0].iter().map(|&l| i64::from(l)).collect()
            };
            let (z_hi, z_lo) = (labels(&hi), labels(&lo));
            let z_lo_up: Vec<i64> = (0..z_hi.len()).map(|t| z_lo[t / 4]).collect();
            sums.0 += hamming_error(&truth, &z_hi) / 3.0;
            sums.1 += hamming_error(&truth_lo, &z_lo) / 3.0;
            sums.2 += hamming_error(&z_hi, &z_lo_up) / 3.0;
        }
        sums
    }

    #[test]
    fn the_same_motion_at_120_and_30_hz_segments_alike() {
        // Measured: defaults 0.024 / 0.032 / 0.039; a stickiness blind to the rate (the study's
        // kappa = 1: a stay of 11 frames, 0.09 s at 120 Hz against 0.37 s at 30 Hz) 0.168 /
        // 0.031 / 0.177; untempered emissions 0.683 / 0.214 / 0.615. docs/results.md has the
        // real-data counterpart (CMU mocap at 120 and 30 fps).
        let alike =
            |(hi, lo, between): (f64, f64, f64)| hi <= 0.12 && lo <= 0.12 && between <= 0.12;
        let defaults = two_rates(|_| {});
        let blind = two_rates(|c| c.model.kappa = Kappa::Fixed(1.0));
        let raw =
            two_rates(|c| c.model.emission_weight = crate::config::EmissionWeight::Fixed(1.0));
        eprintln!(
            "Hamming at 120 Hz / 30 Hz / between: defaults {defaults:.3?}; kappa 1 {blind:.3?}; \
             untempered {raw:.3?}"
        );
        assert!(alike(defaults), "defaults {defaults:?}");
        assert!(!alike(blind), "kappa 1 {blind:?}");
        assert!(!alike(raw), "untempered {raw:?}");
    }

    #[test]
    fn finite_baselines_recover_planted_states_from_every_seed() {
        // The k-means start (best of 5 restarts) keeps K = 4 states off the local mode where
        // two true states share one: checked over five seeds, not one.
        for seed in 0..5 {
            for kind in [ModelKind::BayesHmm, ModelKind::MlHmm] {
                let (recs, truth) = recordings();
                let mut config = Config::default();
                config.reduce.dims = std::num::NonZeroUsize::new(3);
                config.sampler.sweeps = 20;
                config.sampler.seed = seed;
                config.baseline.model = kind;
                config.baseline.states = 4;
                let s = segment(&recs, &config, |_, _| {}).unwrap();
                let pred: Vec<i64> = s.labels.iter().flatten().map(|&z| z as i64).collect();
                let h = hamming_error(&truth, &pred);
                assert!(h < 0.02, "seed {seed} {kind:?}: Hamming {h}");
            }
        }
    }

    #[test]
    fn bayes_hmm_recovers_planted_states() {
        let (s, h) = run(ModelKind::BayesHmm, 4);
        assert!(h < 0.02, "Hamming {h}");
        assert_eq!(s.kind, ModelKind::BayesHmm);
        assert_eq!(s.model.truncation, 4);
        // β stays uniform and κ = 0 in the finite model.
        assert!(s.model.beta.iter().all(|&b| (b - 0.25).abs() < 1e-15));
        assert_eq!(s.model.kappa, 0.0);
        // π_j ~ Dir(αβ + n_j) with αβ_k = a = row_concentration (1): α = aK.
        assert_eq!(s.model.alpha, 4.0);
        assert_eq!(s.trace.len(), 40);
    }

    #[test]
    fn every_model_kind_segments_planted_data() {
        let (s, h) = run(ModelKind::MlHmm, 4);
        assert!(h < 0.02, "ML-HMM Hamming {h}");
        assert_eq!((s.best_sweep, s.model.states_used.len()), (40, 4));
        let rows: Vec<f64> = s.model.pi.iter().map(|r| r.iter().sum()).collect();
        assert!(rows.iter().all(|r| (r - 1.0).abs() < 1e-9), "{rows:?}");
        let (s, h) = run(ModelKind::StickyHdp, 4);
        assert!(h < 0.02, "sticky Hamming {h}");
        assert_eq!(s.model.truncation, 10);
        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["kind"], "sticky-hdp");
        assert!(json["trace"][0]["ln_lik"].is_f64());
    }
}
