//! `articulate fit FILE... --out proj.json`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use articulate::config::Config;
use articulate::formats::read_all_with;
use articulate::reduce::Projection;

use crate::input_args::InputArgs;

/// Fits the SVD/PCA reduction on recordings and saves it for the daemon (`[daemon] projection`).
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Recordings sharing one projection (same channels; CSV, BVH or AMC).
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Where to write the projection (JSON).
    #[arg(long)]
    pub out: PathBuf,
    /// Configuration file (for `[reduce]` and `[input]`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// How input files become frames.
    #[command(flatten)]
    pub input: InputArgs,
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let config = Config::load_or_default(args.config.as_deref())?;
    let recs = read_all_with(&args.files, &args.input.read_options(&config.input))?;
    let blocks: Vec<&[f64]> = recs.iter().map(|r| r.values.as_slice()).collect();
    let p = Projection::fit(&blocks, recs[0].n_dims, &config.reduce)?;
    let text = serde_json::to_string_pretty(&p).expect("a projection serializes");
    std::fs::write(&args.out, text + "\n")
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    let n_frames: usize = recs.iter().map(|r| r.n_frames()).sum();
    println!(
        "fitted {} -> {} dims on {n_frames} frames ({:.1} % of the variance) -> {}",
        p.dims_in,
        p.dims_out,
        100.0 * p.explained_total,
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
