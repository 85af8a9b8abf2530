//! The `articulate` command line.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod chunk;

/// Live unsupervised segmentation of human motion into unit motions.
#[derive(Parser, Debug)]
#[command(name = "articulate", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Chunk documents (one per line) into words (MDL Gibbs sampler).
    Chunk(chunk::ChunkArgs),
}

fn run() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Chunk(args) => chunk::run(args),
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
