//! `articulate convert IN --to csv`: writes the feature matrix the model sees.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use articulate::config::Config;
use articulate::formats::write_csv;
use articulate::frame::Recording;
use clap::{Args, ValueEnum};

use crate::input_args::InputArgs;

/// Output formats of `convert`.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum To {
    /// A header row naming the channels, then one comma-separated row per frame.
    Csv,
}

/// Arguments of `convert`.
#[derive(Args, Debug)]
pub struct ConvertArgs {
    /// The input recording (.csv, .bvh or .amc).
    pub input: PathBuf,
    /// The output format.
    #[arg(long, value_enum)]
    pub to: To,
    /// Write here instead of standard output.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// A config file (its [input] section sets the defaults of the options below).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub input_args: InputArgs,
}

/// Runs `convert`.
pub fn run(args: ConvertArgs) -> anyhow::Result<ExitCode> {
    let config = Config::load_or_default(args.config.as_deref())?;
    let options = args.input_args.read_options(&config.input);
    let recording = Recording::read_with(&args.input, &options)?;
    let To::Csv = args.to;
    match &args.out {
        Some(path) => {
            let file =
                File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
            let mut w = BufWriter::new(file);
            write_csv(&recording, &mut w)
                .and_then(|()| w.flush())
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        None => {
            let mut w = BufWriter::new(std::io::stdout().lock());
            match write_csv(&recording, &mut w).and_then(|()| w.flush()) {
                // A reader that stops early (`| head`) is not an error.
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {}
                other => other.context("cannot write to standard output")?,
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
