//! The `articulate` command line.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Live unsupervised segmentation of human motion into unit motions.
#[derive(Parser, Debug)]
#[command(name = "articulate", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {}

fn run() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {}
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
