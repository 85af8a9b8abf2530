//! Scores the daemon's per-stream pipeline in process on seeded synthetic recordings.
//!
//! `cargo run --release --example stream_quality -- [CONFIG.toml] [SEEDS] [N_FRAMES]`
//! (default: built-in config, seeds 0..29, 4800 frames). For each seed it feeds the frames of
//! `Synthetic::generate` through `LiveModel::run_as_daemon` (the per-stream pipeline exactly as a
//! daemon worker runs it, refits included; the stream finished as a shutdown does),
//! and prints precision/recall of the events' spans against the planted unit motions
//! (one-to-one, concordance >= 0.5, `metrics::unit_motion_scores`), events per planted unit and the mean sweep time.

use std::sync::Arc;

use articulate::config::Config;
use articulate::metrics::{Span, unit_motion_scores};
use articulate::offline::live_model::LiveModel;
use articulate::synth::{SynthSpec, Synthetic};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // ARTICULATE_LOG=articulate::online=trace prints every settled letter.
    articulate::init_logging("warn");
    let mut args = std::env::args().skip(1);
    let config = match args.next().filter(|a| !a.is_empty()) {
        Some(path) => Config::load(path.as_ref())?,
        None => Config::default(),
    };
    let seeds: Vec<u64> = match args.next() {
        Some(s) => s.split(',').map(str::parse).collect::<Result<_, _>>()?,
        None => (0..30).collect(),
    };
    let n_frames: usize = args.next().map_or(Ok(4800), |s| s.parse())?;
    let config = Arc::new(config);
    eprintln!("seed  planted  events  precision  recall  events/planted  live  ms/sweep");
    for seed in seeds {
        let s = Synthetic::generate(&SynthSpec {
            seed,
            n_frames,
            ..SynthSpec::default()
        });
        let run = LiveModel::run_as_daemon(config.clone(), 0, &s.recording, None)?;
        let (out, live, st) = (run.occurrences, run.live, run.stats);
        let detected: Vec<Span> = out.iter().map(|e| e.span()).collect();
        let sc = unit_motion_scores(&s.planted_spans(), &detected, 0.5);
        eprintln!(
            "{seed:>4}  {:>7}  {:>6}  {:>9.2}  {:>6.2}  {:>14.2}  {live:>4}  {:>8.3}",
            sc.segments,
            sc.events,
            sc.precision,
            sc.recall,
            sc.events as f64 / sc.segments.max(1) as f64,
            st.sweep_ns as f64 / st.sweeps.max(1) as f64 / 1e6
        );
    }
    Ok(())
}
