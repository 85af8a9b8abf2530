//! `articulate eval`: scores a segmentation against ground truth.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::bail;
use articulate::chunk::TextFormat;
use articulate::metrics::LabelledUnitMotionScore;
use articulate::offline::evaluate::{
    LabelPair, evaluate_events, evaluate_labelled_events, evaluate_labels, evaluate_words,
    pair_dirs,
};

use crate::chunk::Format;

/// Score a segmentation: frame labels (Hamming after optimal one-to-one matching, many-to-one),
/// unit-motion events (precision/recall/F by concordance rate; against a labels file also by
/// keyword identity), or words (boundary/token P/R/F). Exactly one of the three kinds per call;
/// the `--help` text is the `Eval` command's doc in main.rs.
#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// True labels (one integer per line); pair each with a --pred, in order. Repeatable. With
    /// --events (once, no --pred): the true unit motions are its maximal runs of equal labels
    /// other than --background, each classed by its label.
    #[arg(long, value_name = "T.labels")]
    pub truth: Vec<PathBuf>,
    /// Predicted labels for the same frames as the --truth at the same position. Repeatable.
    #[arg(long, value_name = "P.labels")]
    pub pred: Vec<PathBuf>,
    /// A directory of true <stem>.labels, paired by stem with --pred-dir.
    #[arg(long, value_name = "DIR", requires = "pred_dir")]
    pub truth_dir: Option<PathBuf>,
    /// A directory of predicted <stem>.labels (e.g. `segment --labels-dir`).
    #[arg(long, value_name = "DIR", requires = "truth_dir")]
    pub pred_dir: Option<PathBuf>,
    /// True unit-motion segments: {"segments":[{"start":..,"end":..}]} (frames, end exclusive), or
    /// a synthetic recording's truth file (its "planted" occurrences).
    #[arg(long, value_name = "S.json", requires = "events")]
    pub truth_segments: Option<PathBuf>,
    /// Unit-motion events, JSON Lines with start_frame and end_frame (`segment --events-out`,
    /// the daemon's events_jsonl), scored against --truth-segments, or against one --truth
    /// labels file (then each event needs its keyword id, `keyword`).
    #[arg(long, value_name = "EV.jsonl")]
    pub events: Option<PathBuf>,
    /// The background label of --truth with --events (e.g. NULL): its runs are no unit motions.
    /// Without it every run is one.
    #[arg(
        long,
        value_name = "B",
        requires = "events",
        allow_negative_numbers = true
    )]
    pub background: Option<i64>,
    /// An event matches an unused true segment when their concordance rate r_c reaches this
    /// (in [0, 1]).
    #[arg(long, default_value_t = 0.5, value_name = "R", value_parser = crate::bounds::fraction)]
    pub min_rc: f64,
    /// Gold words, one document per line (e.g. Brent: words separated by spaces).
    #[arg(long, value_name = "G.txt", requires = "pred_words")]
    pub gold_words: Option<PathBuf>,
    /// Predicted words for the same documents (`articulate chunk` output).
    #[arg(long, value_name = "P.txt", requires = "gold_words")]
    pub pred_words: Option<PathBuf>,
    /// How the words files write documents: `chars` (each character a letter, spaces between
    /// words) or `tokens` (space-separated letters, `|` between words).
    #[arg(long, value_enum, default_value_t = Format::Chars)]
    pub words_format: Format,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: EvalArgs) -> anyhow::Result<ExitCode> {
    let events_mode = args.events.is_some();
    // With --events, a lone --truth is the labelled events' truth, not a labels pair.
    let labels_mode = !args.pred.is_empty()
        || args.truth_dir.is_some()
        || (!args.truth.is_empty() && !events_mode);
    let mut out = std::io::stdout().lock();
    if let (Some(g), Some(p)) = (&args.gold_words, &args.pred_words) {
        if labels_mode || events_mode {
            bail!("score one kind per call: words (--gold-words/--pred-words) or labels or events");
        }
        score_words(&args, g, p, &mut out)?;
        return Ok(ExitCode::SUCCESS);
    }
    match (labels_mode, events_mode) {
        (true, true) => bail!(
            "score one kind per call: labels (--truth/--pred, --truth-dir/--pred-dir) or events (--events with --truth-segments or one --truth)"
        ),
        (false, false) => bail!(
            "nothing to score: give --truth/--pred, --truth-dir/--pred-dir, --events with --truth-segments or --truth, or --gold-words/--pred-words"
        ),
        (true, false) => score_labels(&args, &mut out)?,
        (false, true) => score_events(&args, &mut out)?,
    }
    Ok(ExitCode::SUCCESS)
}

/// Scores the words of `pred` against the `gold` words: boundary and token P/R/F.
fn score_words(
    args: &EvalArgs,
    gold: &Path,
    pred: &Path,
    out: &mut impl Write,
) -> anyhow::Result<()> {
    let format = match args.words_format {
        Format::Chars => TextFormat::Chars,
        Format::Tokens => TextFormat::Tokens,
    };
    let score = evaluate_words(gold, pred, format)?;
    if args.json {
        writeln!(out, "{}", serde_json::to_string(&score)?)?;
    } else {
        writeln!(out, "{} documents", score.documents)?;
        for (name, s) in [("boundary", &score.boundary), ("token", &score.token)] {
            writeln!(
                out,
                "{name:<8}  precision {:.4}  recall {:.4}  F {:.4}  ({} correct, {} predicted, {} gold)",
                s.precision, s.recall, s.f, s.correct, s.predicted, s.gold
            )?;
        }
    }
    Ok(())
}

/// Scores the frame labels of the --truth/--pred pairs and the --truth-dir/--pred-dir pairs:
/// a row per file and the pooled score.
fn score_labels(args: &EvalArgs, out: &mut impl Write) -> anyhow::Result<()> {
    if args.truth.len() != args.pred.len() {
        bail!(
            "{} --truth but {} --pred: give them in pairs",
            args.truth.len(),
            args.pred.len()
        );
    }
    let mut pairs: Vec<LabelPair> = args
        .truth
        .iter()
        .zip(&args.pred)
        .map(|(t, p)| LabelPair::new(t.clone(), p.clone()))
        .collect();
    if let (Some(t), Some(p)) = (&args.truth_dir, &args.pred_dir) {
        pairs.extend(pair_dirs(t, p)?);
    }
    let report = evaluate_labels(&pairs)?;
    if args.json {
        writeln!(out, "{}", serde_json::to_string(&report)?)?;
    } else {
        let width = report
            .per_file
            .iter()
            .map(|f| f.name.len())
            .max()
            .unwrap_or(0)
            .max(6);
        writeln!(
            out,
            "{:<width$}  {:>7}  {:>4}  {:>4}  {:>7}  {:>11}",
            "file", "frames", "true", "pred", "hamming", "many_to_one"
        )?;
        let rows = report
            .per_file
            .iter()
            .map(|f| (f.name.as_str(), &f.score))
            .chain(std::iter::once(("pooled", &report.pooled)));
        for (name, s) in rows {
            writeln!(
                out,
                "{name:<width$}  {:>7}  {:>4}  {:>4}  {:>7.4}  {:>11.4}",
                s.frames, s.true_labels, s.pred_labels, s.hamming, s.many_to_one
            )?;
        }
    }
    Ok(())
}

/// Scores the --events against --truth-segments, or against one --truth labels file (then
/// also by keyword identity).
fn score_events(args: &EvalArgs, out: &mut impl Write) -> anyhow::Result<()> {
    let Some(e) = &args.events else {
        bail!("--truth-segments needs --events");
    };
    match (&args.truth_segments, args.truth.as_slice()) {
        (Some(s), []) => {
            if args.background.is_some() {
                bail!("--background goes with --truth L.labels, not --truth-segments");
            }
            let score = evaluate_events(s, e, args.min_rc)?;
            if args.json {
                writeln!(out, "{}", serde_json::to_string(&score)?)?;
            } else {
                writeln!(
                    out,
                    "unit motions: {} events, {} true segments, {} matched (r_c >= {})",
                    score.events, score.segments, score.matched, score.min_rc
                )?;
                writeln!(
                    out,
                    "precision {:.4}  recall {:.4}  F {:.4}  mean r_c {:.4}",
                    score.precision, score.recall, score.f, score.mean_rc
                )?;
            }
        }
        (None, [labels]) => {
            let score = evaluate_labelled_events(labels, args.background, e, args.min_rc)?;
            if args.json {
                writeln!(out, "{}", serde_json::to_string(&score)?)?;
            } else {
                write_labelled(out, &score)?;
            }
        }
        (None, []) => bail!("--events needs --truth-segments S.json or --truth L.labels"),
        (None, _) => bail!(
            "--events takes one --truth labels file, not {}",
            args.truth.len()
        ),
        (Some(_), _) => bail!("--events takes --truth-segments or --truth, not both"),
    }
    Ok(())
}

/// The table of a labelled score: both scores' P/R/F, then identity and per class.
fn write_labelled(out: &mut impl Write, s: &LabelledUnitMotionScore) -> std::io::Result<()> {
    let any = &s.any_keyword;
    writeln!(
        out,
        "unit motions: {} events of {} keywords, {} true runs of {} classes, {} matched (r_c >= {}), mean r_c {:.4}",
        any.events, s.n_keywords, any.segments, s.n_classes, any.matched, any.min_rc, any.mean_rc
    )?;
    writeln!(
        out,
        "{:<11}  {:>9}  {:>6}  {:>6}  {:>7}",
        "score", "precision", "recall", "F", "correct"
    )?;
    writeln!(
        out,
        "{:<11}  {:>9.4}  {:>6.4}  {:>6.4}  {:>7}",
        "any keyword", any.precision, any.recall, any.f, any.matched
    )?;
    let l = &s.labelled;
    writeln!(
        out,
        "{:<11}  {:>9.4}  {:>6.4}  {:>6.4}  {:>7}",
        "labelled", l.precision, l.recall, l.f, l.correct
    )?;
    writeln!(
        out,
        "purity {:.4} ({} of {} matches on their keyword's class); classes covered {} of {}; keywords per covered class {:.2} ({} of {} keywords matched)",
        s.purity,
        l.correct,
        any.matched,
        s.n_classes_covered,
        s.n_classes,
        s.keywords_per_class,
        s.n_keywords_mapped,
        s.n_keywords
    )?;
    writeln!(
        out,
        "{:>5}  {:>4}  {:>7}  keywords",
        "class", "runs", "correct"
    )?;
    for c in &s.classes {
        let keywords: Vec<String> = c.keywords.iter().map(u32::to_string).collect();
        writeln!(
            out,
            "{:>5}  {:>4}  {:>7}  {}",
            c.class,
            c.n_runs,
            c.n_correct,
            if keywords.is_empty() {
                "-".to_string()
            } else {
                keywords.join(" ")
            }
        )?;
    }
    Ok(())
}
