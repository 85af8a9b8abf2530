//! Scores the daemon's per-stream pipeline in process on a labelled recording.
//!
//! `cargo run --release --example stream_eval -- CONFIG CSV LABELS [BACKGROUND_LABEL] [MODEL]`:
//! (MODEL: a file of `segment --save-model` the stream starts from, as `daemon --model`) feeds the
//! CSV through `LiveModel::run_as_daemon` (as a daemon worker would, refits included, then ends the
//! stream), and scores the events against the runs of LABELS (one integer per frame) other
//! than BACKGROUND_LABEL (default 1, e.g. actrectut_gesture's NULL): one-to-one matching with
//! concordance >= 0.5, with any keyword and by identity (`metrics::labelled_unit_motion_scores`,
//! as `articulate eval --events --truth`).

use std::sync::Arc;

use articulate::config::Config;
use articulate::frame::Recording;
use articulate::metrics::{labelled_unit_motion_scores, unit_motion_runs};
use articulate::offline::evaluate::read_labels;
use articulate::offline::live_model::LiveModel;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // ARTICULATE_LOG=articulate::online=debug prints every sweep, =trace every settled letter.
    articulate::init_logging("warn");
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [config, csv, labels, rest @ ..] = args.as_slice() else {
        return Err("usage: stream_eval CONFIG CSV LABELS [BACKGROUND_LABEL]".into());
    };
    let background: i64 = rest.first().map_or(Ok(1), |s| s.parse())?;
    let from_model = match rest.get(1) {
        Some(path) => Some(LiveModel::load(path.as_ref())?.stream),
        None => None,
    };
    let config = if config.is_empty() {
        Config::default()
    } else {
        Config::load(config.as_ref())?
    };
    let rec = Recording::read(csv.as_ref())?;
    let truth = unit_motion_runs(&read_labels(labels.as_ref())?, Some(background));
    let run = LiveModel::run_as_daemon(Arc::new(config), 0, &rec, from_model)?;
    let events = run.identified();
    let labelled = labelled_unit_motion_scores(&truth, &events, 0.5);
    let sc = &labelled.any_keyword;
    eprintln!(
        "{} frames, {} letters, {} events of {} keywords, {} true segments: precision {:.3} recall {:.3} F {:.3} mean r_c {:.2}; {:.2} ms/sweep; {} states born, {} recycled",
        rec.n_frames(),
        run.stats.letters_settled,
        sc.events,
        labelled.n_keywords,
        sc.segments,
        sc.precision,
        sc.recall,
        sc.f,
        sc.mean_rc,
        run.stats.sweep_ns as f64 / run.stats.sweeps.max(1) as f64 / 1e6,
        run.stats.states_born,
        run.stats.states_recycled
    );
    let l = &labelled.labelled;
    eprintln!(
        "labelled (each keyword names its majority class): precision {:.3} recall {:.3} F {:.3}; purity {:.3}; classes covered {} of {}; {:.2} keywords per covered class",
        l.precision,
        l.recall,
        l.f,
        labelled.purity,
        labelled.n_classes_covered,
        labelled.n_classes,
        labelled.keywords_per_class
    );
    for c in &labelled.classes {
        eprintln!(
            "  class {:>3}: {:>2} of {:>2} runs, keywords {:?}",
            c.class, c.n_correct, c.n_runs, c.keywords
        );
    }
    Ok(())
}
