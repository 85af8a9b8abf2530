//! The `articulate` command line.
//!
//! Exit codes: 0 success, 2 error (bad input, bad config, I/O), printed as `error: ...`.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod chunk;
mod convert;
mod eval;
mod input_args;
mod segment;

/// Live unsupervised segmentation of human motion into unit motions.
#[derive(Parser, Debug)]
#[command(name = "articulate", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Segment recordings into elemental motions (batch sticky HDP-HMM over files).
    Segment(segment::SegmentArgs),
    /// Writes the feature matrix the model sees (a header row naming the channels).
    Convert(convert::ConvertArgs),
    /// Chunk documents (one per line) into words (MDL Gibbs sampler).
    Chunk(chunk::ChunkArgs),
    /// Score a segmentation against ground truth (labels, unit-motion events, words).
    Eval(eval::EvalArgs),
}

fn run() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Segment(args) => segment::run(args),
        Command::Convert(args) => convert::run(args),
        Command::Chunk(args) => chunk::run(args),
        Command::Eval(args) => eval::run(args),
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
