//! `articulate daemon [--config F]`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context;
use articulate::config::Config;
use articulate::offline::live_model::LiveModel;
use articulate::reduce::Projection;

/// Runs the streaming daemon until SIGINT/SIGTERM (exit codes: `Command::Daemon`'s help).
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

/// Reads a projection written by `articulate fit`, checked ([`Projection::check`]).
pub fn load_projection(path: &Path) -> anyhow::Result<Projection> {
    let shown = path.display();
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {shown}"))?;
    let p: Projection =
        serde_json::from_str(&text).with_context(|| format!("{shown} is not a projection file"))?;
    p.check().with_context(|| format!("{shown}"))?;
    Ok(p)
}

/// The exit code of a daemon that stopped with some streams failed.
const EXIT_STREAMS_FAILED: u8 = 3;

pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let config = Config::load_with(args.config.as_deref(), |c| {
        if let Some(m) = &args.model {
            c.daemon.model = Some(m.clone());
        }
    })?;
    let projection = match &config.daemon.projection {
        None => None,
        Some(path) => Some(load_projection(path)?),
    };
    let start = match &config.daemon.model {
        None => None,
        Some(path) => {
            let m = LiveModel::load(path)?;
            m.stream
                .check()
                .with_context(|| format!("{}", path.display()))?;
            tracing::info!(
                model = %path.display(),
                keywords = m.keywords.len(),
                "new streams start from the model"
            );
            Some(m.stream)
        }
    };
    let config = Arc::new(config);
    let refit = Some(LiveModel::refit as articulate::online::BatchFit);
    let factory = articulate::online::factory(config.clone(), projection, start, refit);
    let stats = articulate::daemon::run(&config, factory, || {})?;
    Ok(if stats.streams_failed > 0 {
        ExitCode::from(EXIT_STREAMS_FAILED)
    } else {
        ExitCode::SUCCESS
    })
}
