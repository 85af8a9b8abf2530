//! `articulate keywords M.json`: the keywords of a live model, so a user can tell a controller
//! what each id means.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use articulate::offline::live_model::LiveModel;

/// Lists the keywords of a model file (`segment --save-model`): id, letters, count, duration
/// range, and the recordings and frame spans of a few occurrences.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The model file.
    pub model: PathBuf,
    /// Print one JSON object per keyword (JSON Lines) instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let m = LiveModel::load(&args.model)?;
    let mut out = std::io::stdout().lock();
    if args.json {
        for k in &m.keywords {
            writeln!(out, "{}", serde_json::to_string(k)?)?;
        }
        return Ok(ExitCode::SUCCESS);
    }
    let frames: usize = m.recordings.iter().map(|r| r.1).sum();
    writeln!(
        out,
        "{} keywords from {} recordings ({frames} frames at {} Hz)",
        m.keywords.len(),
        m.recordings.len(),
        m.frame_rate_hz
    )?;
    writeln!(
        out,
        "{:>4}  {:>5}  {:>13}  {:<24}  occurrences (recording: frames)",
        "id", "count", "duration s", "letters"
    )?;
    for k in &m.keywords {
        let letters = k
            .letters
            .iter()
            .map(u32::to_string)
            .collect::<Vec<_>>()
            .join(" ");
        let examples = k
            .examples
            .iter()
            .map(|&(doc, start, end)| {
                let name = m.recordings.get(doc).map_or("?", |r| r.0.as_str());
                format!("{name}: {start}-{end}")
            })
            .collect::<Vec<_>>()
            .join(", ");
        writeln!(
            out,
            "{:>4}  {:>5}  {:>5.2}-{:<6.2}  {letters:<24}  {examples}",
            k.id, k.count, k.duration_s.0, k.duration_s.1
        )?;
    }
    Ok(ExitCode::SUCCESS)
}
