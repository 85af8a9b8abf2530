//! `articulate segment`: the batch pipeline over recordings sharing one model.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use articulate::config::{Config, ModelKind};
use articulate::formats::read_all_with;
use articulate::frame::Recording;
use articulate::offline::evaluate::{read_labels, score_recordings};
use articulate::offline::live_model::LiveModel;
use articulate::offline::report::{ChunkerReport, ReportInput, write_report};
use articulate::offline::segment::{Segmentation, segment};
use indicatif::{ProgressBar, ProgressStyle};

use crate::input_args::InputArgs;

/// Segment recordings into elemental motions with one sticky HDP-HMM shared by all files.
#[derive(clap::Args, Debug)]
pub struct SegmentArgs {
    /// Input recordings (CSV, BVH, or AMC with its ASF); all share one reduction and one model.
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Config file (keys not named keep their defaults; see config/default.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seed of the sampler (overrides sampler.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Blocked Gibbs sweeps (overrides sampler.sweeps).
    #[arg(long)]
    pub sweeps: Option<usize>,
    /// Weak-limit truncation L (overrides model.truncation).
    #[arg(long)]
    pub truncation: Option<usize>,
    /// The model: the sticky HDP-HMM, or the seed study's baselines (finite Bayes-HMM by blocked
    /// Gibbs, ML-HMM by Baum-Welch) [config: baseline.model].
    #[arg(long, value_enum)]
    pub model: Option<ModelKind>,
    /// K, the states of the finite baselines (overrides baseline.states).
    #[arg(long, value_name = "K")]
    pub states: Option<usize>,
    /// Write the result as JSON (reduction, parameters, per-sweep trace, seconds_per_sweep).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write DIR/<file stem>.labels: one state label per input frame.
    #[arg(long)]
    pub labels_dir: Option<PathBuf>,
    /// Write DIR/<file stem>.labels: per input frame, the keyword id of the repetition bout or
    /// keyword occurrence covering it, or -1 (behaviour-level labels, for `eval`).
    #[arg(long, value_name = "DIR")]
    pub behaviour_labels_dir: Option<PathBuf>,
    /// Write a self-contained HTML report (SVG plots: trace, transition matrix, timelines).
    #[arg(long, value_name = "REPORT.html")]
    pub report: Option<PathBuf>,
    /// A directory of true <stem>.labels: the report draws them beneath the states and the
    /// summary scores against them.
    #[arg(long, value_name = "DIR")]
    pub truth_dir: Option<PathBuf>,
    /// Write one unit-motion event per keyword occurrence and the start and end of each
    /// repetition bout (JSON Lines, the event format of docs/ipc.md).
    #[arg(long)]
    pub events_out: Option<PathBuf>,
    /// Write a live model for `daemon --model` (sticky-hdp only): the reduction, the fitted
    /// states with every frame in their memory, the lexicon and the keywords with their ids
    /// (the run then chunks under the streaming chunker's code: `[chunker] objective = "auto"`
    /// runs as "unigram").
    #[arg(long, value_name = "M.json")]
    pub save_model: Option<PathBuf>,
    /// How input files become frames.
    #[command(flatten)]
    pub input: InputArgs,
}

pub fn run(args: SegmentArgs) -> anyhow::Result<ExitCode> {
    let config = Config::load_with(args.config.as_deref(), |c| {
        if let Some(s) = args.seed {
            c.sampler.seed = s;
        }
        if let Some(s) = args.sweeps {
            c.sampler.sweeps = s;
        }
        if let Some(l) = args.truncation {
            c.model.truncation = l;
        }
        if let Some(m) = args.model {
            c.baseline.model = m;
        }
        if let Some(k) = args.states {
            c.baseline.states = k;
        }
        // A model file is what streams go on from: its words (and so the batch events' ids,
        // which are the model's) are found under the streaming chunker's code.
        if args.save_model.is_some() {
            c.chunker = c.chunker.for_stream();
        }
    })?;
    let recordings = read_all_with(&args.files, &args.input.read_options(&config.input))?;
    let result = segment_with_progress(&recordings, &config)?;
    write_outputs(&args, &recordings, &result, &config)?;
    let truth = read_truth(args.truth_dir.as_deref(), &recordings)?;
    let names: Vec<&str> = recordings.iter().map(|r| r.name.as_str()).collect();
    if let Some(path) = &args.report {
        write_html_report(path, &names, &result, &truth)?;
    }
    print_summary(&args, &recordings, &result, &names, &truth)?;
    Ok(ExitCode::SUCCESS)
}

/// Segments the `recordings` with a progress bar of the sweeps on stderr.
fn segment_with_progress(
    recordings: &[Recording],
    config: &Config,
) -> anyhow::Result<Segmentation> {
    let bar = ProgressBar::new(config.sampler.sweeps as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] sweep {pos}/{len} {msg}")
            .expect("static template")
            .progress_chars("=> "),
    );
    let result = segment(recordings, config, |_, t| {
        bar.set_message(format!("states {} ln_lik {:.1}", t.states_used, t.ln_lik));
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    Ok(result)
}

/// Writes DIR/<recording>.labels for each recording: one label per line.
fn write_label_files(
    dir: &std::path::Path,
    recordings: &[Recording],
    labels: impl Iterator<Item = Vec<i64>>,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for (rec, z) in recordings.iter().zip(labels) {
        let path = dir.join(format!("{}.labels", rec.name));
        let mut text = String::with_capacity(z.len() * 3);
        for s in z {
            text.push_str(&s.to_string());
            text.push('\n');
        }
        std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

/// Writes the files asked for: `--labels-dir`, `--behaviour-labels-dir`, `--out`,
/// `--events-out` and `--save-model`.
fn write_outputs(
    args: &SegmentArgs,
    recordings: &[Recording],
    result: &Segmentation,
    config: &Config,
) -> anyhow::Result<()> {
    if let Some(dir) = &args.labels_dir {
        let labels = result
            .labels
            .iter()
            .map(|z| z.iter().map(|&s| i64::from(s)).collect());
        write_label_files(dir, recordings, labels)?;
    }
    if let Some(dir) = &args.behaviour_labels_dir {
        let labels = (0..recordings.len()).map(|d| {
            result
                .chunking
                .behaviour_labels(d, recordings[d].n_frames())
        });
        write_label_files(dir, recordings, labels)?;
    }
    if let Some(out) = &args.out {
        let json = serde_json::to_string_pretty(result)?;
        std::fs::write(out, json).with_context(|| format!("cannot write {}", out.display()))?;
    }
    if let Some(path) = &args.events_out {
        std::fs::write(path, result.chunking.events_jsonl())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some(path) = &args.save_model {
        let mut rng = articulate::rng::child(config.sampler.seed, 2);
        LiveModel::of_fit(recordings, result, config, &mut rng)?.save(path)?;
    }
    Ok(())
}

/// Each recording's true labels, `<name>.labels` in `truth_dir` (one per frame), or none
/// without a directory.
fn read_truth(
    truth_dir: Option<&Path>,
    recordings: &[Recording],
) -> anyhow::Result<Vec<Option<Vec<i64>>>> {
    Ok(match truth_dir {
        Some(dir) => recordings
            .iter()
            .map(|r| {
                let path = dir.join(format!("{}.labels", r.name));
                let t = read_labels(&path)?;
                if t.len() != r.n_frames() {
                    anyhow::bail!(
                        "{} has {} labels but {} has {} frames",
                        path.display(),
                        t.len(),
                        r.path.display(),
                        r.n_frames()
                    );
                }
                Ok(Some(t))
            })
            .collect::<anyhow::Result<Vec<_>>>()?,
        None => vec![None; recordings.len()],
    })
}

/// Writes the HTML report of `result` (recordings `names`, with their `truth`) to `path`.
fn write_html_report(
    path: &Path,
    names: &[&str],
    result: &Segmentation,
    truth: &[Option<Vec<i64>>],
) -> anyhow::Result<()> {
    let input = ReportInput {
        title: format!("articulate segment: {}", names.join(", ")),
        segmentation: result,
        truth: truth.to_vec(),
        frame_rate_hz: Some(result.chunking.frame_rate_hz),
        chunker: Some(
            ChunkerReport::from_chunker(&result.chunking.result, &result.chunking.keywords)
                .with_bouts(&result.chunking.bouts.bouts),
        ),
    };
    let file =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    write_report(&input, &mut w)
        .and_then(|()| w.flush())
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

/// The summary on stderr: the model's fit, the chunking, and the scores against the truth
/// when there is one.
fn print_summary(
    args: &SegmentArgs,
    recordings: &[Recording],
    result: &Segmentation,
    names: &[&str],
    truth: &[Option<Vec<i64>>],
) -> anyhow::Result<()> {
    let mut err = std::io::stderr().lock();
    writeln!(
        err,
        "{}: segmented {} recording(s), {} frames, {} -> {} dims ({:.1}% variance): {} states used (best sweep {}), {:.3} ms/sweep",
        serde_json::to_value(result.kind)?
            .as_str()
            .unwrap_or("model"),
        recordings.len(),
        recordings.iter().map(|r| r.n_frames()).sum::<usize>(),
        result.reduction.dims_in,
        result.reduction.dims_out,
        100.0 * result.reduction.explained_total,
        result.model.states_used.len(),
        result.best_sweep,
        1e3 * result.seconds_per_sweep
    )?;
    let ch = &result.chunking;
    writeln!(
        err,
        "chunked {} letters into {} words ({} distinct), description length {:.1} -> {:.1} nats: {} keyword(s), {} occurrence(s)",
        ch.documents.iter().map(|d| d.len()).sum::<usize>(),
        ch.result.word_ends.iter().map(Vec::len).sum::<usize>(),
        ch.result.dictionary.len(),
        ch.result.initial_total,
        ch.result.best_total,
        ch.keywords.len(),
        ch.keywords
            .iter()
            .map(|k| k.occurrences.len())
            .sum::<usize>()
    )?;
    if let Some(report) = score_recordings(names, truth, &result.labels) {
        let s = report.pooled;
        writeln!(
            err,
            "against {}: Hamming {:.4}, many-to-one {:.4} ({} true labels, {} states)",
            args.truth_dir
                .as_ref()
                .map_or(String::new(), |d| d.display().to_string()),
            s.hamming,
            s.many_to_one,
            s.true_labels,
            s.pred_labels
        )?;
    }
    Ok(())
}
