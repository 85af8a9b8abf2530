//! `articulate daemon [--config F]`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context;
use articulate::config::Config;
use articulate::offline::live_model::LiveModel;
use articulate::reduce::Projection;

/// Runs the streaming daemon until SIGINT/SIGTERM.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Configuration file (keys not named keep their defaults; see config/default.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// A model file written by `segment --save-model`: every new stream starts from it
    /// (overrides daemon.model).
    #[arg(long, value_name = "M.json")]
    pub model: Option<PathBuf>,
}

/// Reads a projection written by `articulate fit`.
pub fn load_projection(path: &str) -> anyhow::Result<Projection> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {path}"))?;
    serde_json::from_str(&text).with_context(|| format!("{path} is not a projection file"))
}

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let mut config = Config::load_or_default(args.config.as_deref())?;
    if let Some(m) = &args.model {
        config.daemon.model = m.display().to_string();
    }
    let projection = match config.daemon.projection.as_str() {
        "" => None,
        path => Some(load_projection(path)?),
    };
    let start = match config.daemon.model.as_str() {
        "" => None,
        path => {
            let m = LiveModel::load(path.as_ref())?;
            tracing::info!(
                model = path,
                keywords = m.keywords.len(),
                "new streams start from the model"
            );
            Some(m.stream)
        }
    };
    let config = Arc::new(config);
    let factory = articulate::online::factory(config.clone(), projection, start);
    articulate::daemon::run(&config, factory, || {})?;
    Ok(ExitCode::SUCCESS)
}
