//! The `articulate` command line.

mod convert;
mod input_args;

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
enum Command {
    /// Writes the feature matrix the model sees (a header row naming the channels).
    Convert(convert::ConvertArgs),
}

fn run() -> anyhow::Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Convert(args) => convert::run(args),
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
