//! `articulate daemon [--config F]`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context;
use articulate::config::Config;
use articulate::reduce::Projection;

/// Runs the streaming daemon until SIGINT/SIGTERM.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Configuration file (keys not named keep their defaults; see config/default.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Reads a projection written by `articulate fit`.
pub fn load_projection(path: &str) -> anyhow::Result<Projection> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {path}"))?;
    serde_json::from_str(&text).with_context(|| format!("{path} is not a projection file"))
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let config = Config::load_or_default(args.config.as_deref())?;
    let projection = match config.daemon.projection.as_str() {
        "" => None,
        path => Some(load_projection(path)?),
    };
    let config = Arc::new(config);
    let factory = articulate::stream::factory(config.clone(), projection);
    articulate::daemon::run(&config, factory, || {})?;
    Ok(ExitCode::SUCCESS)
}
