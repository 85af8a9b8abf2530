//! The batch segmentation pipeline: one reduction and one sticky HDP-HMM shared by all
//! recordings, `sweeps` blocked Gibbs sweeps, and the labels of the best sample.
//!
//! The reported sample is the one with the highest log joint density ln p(y, z, θ, π, β)
//! over the sweeps (a MAP-style summary of the chain; the trace shows every sweep).

use serde::Serialize;

use crate::config::Config;
use crate::frame::Recording;
use crate::model::{Priors, StickyHdpHmm, SweepTrace};
use crate::reduce::Projection;
use crate::rng::seeded;

/// The parameters of one sample, for output.
#[derive(Debug, Clone, Serialize)]
pub struct ModelSnapshot {
    /// L.
    pub truncation: usize,
    /// States with at least one frame in this sample, ascending.
    pub states_used: Vec<usize>,
    /// α, γ, κ of the sample.
    pub alpha: f64,
    /// γ.
    pub gamma: f64,
    /// κ.
    pub kappa: f64,
    /// β.
    pub beta: Vec<f64>,
    /// π, L rows of L.
    pub pi: Vec<Vec<f64>>,
    /// π₀.
    pub pi0: Vec<f64>,
    /// μ_k for every state.
    pub means: Vec<Vec<f64>>,
    /// Σ_k for every state (row-major D × D).
    pub covs: Vec<Vec<Vec<f64>>>,
}

impl ModelSnapshot {
    fn of(model: &StickyHdpHmm, labels: &[Vec<u32>]) -> Self {
        let l = model.n_states();
        let mut used = vec![false; l];
        for z in labels.iter().flatten() {
            used[*z as usize] = true;
        }
        let pi = model.transition_matrix();
        let (alpha, gamma, kappa) = model.hyperparameters();
        Self {
            truncation: l,
            states_used: (0..l).filter(|&k| used[k]).collect(),
            alpha,
            gamma,
            kappa,
            beta: model.beta().to_vec(),
            pi: pi.chunks(l).map(<[f64]>::to_vec).collect(),
            pi0: model.initial_distribution().to_vec(),
            means: model
                .states()
                .iter()
                .map(|g| g.mean.iter().copied().collect())
                .collect(),
            covs: model
                .states()
                .iter()
                .map(|g| {
                    g.cov
                        .row_iter()
                        .map(|r| r.iter().copied().collect())
                        .collect()
                })
                .collect(),
        }
    }
}

/// One sweep of the trace.
#[derive(Debug, Clone, Serialize)]
pub struct TraceRow {
    /// 1-based sweep number.
    pub sweep: usize,
    /// The sweep's report.
    #[serde(flatten)]
    pub trace: SweepTrace,
}

/// Everything `segment` produces.
#[derive(Debug, Clone, Serialize)]
pub struct Segmentation {
    /// The fitted reduction.
    pub reduction: Projection,
    /// Per recording: name and frame count.
    pub recordings: Vec<RecordingSummary>,
    /// The best sample's parameters.
    pub model: ModelSnapshot,
    /// Per-sweep trace.
    pub trace: Vec<TraceRow>,
    /// The sweep whose sample is reported (1-based).
    pub best_sweep: usize,
    /// Median wall time of a sweep.
    pub seconds_per_sweep: f64,
    /// The seed used.
    pub seed: u64,
    /// The best sample's state label per frame, per recording.
    #[serde(skip)]
    pub labels: Vec<Vec<u32>>,
}

/// A recording's line in the output.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingSummary {
    /// File stem.
    pub name: String,
    /// Source path.
    pub path: String,
    /// Frames.
    pub frames: usize,
}

/// Runs the pipeline; `on_sweep(i, trace)` is called after every sweep (progress display).
pub fn segment(
    recordings: &[Recording],
    config: &Config,
    mut on_sweep: impl FnMut(usize, &SweepTrace),
) -> crate::Result<Segmentation> {
    let n_dims = recordings.first().map_or(0, |r| r.n_dims);
    let blocks: Vec<&[f64]> = recordings.iter().map(|r| r.values.as_slice()).collect();
    let reduction = Projection::fit(&blocks, n_dims, &config.reduce)?;
    let reduced: Vec<Vec<f64>> = blocks
        .iter()
        .map(|b| reduction.project(b))
        .collect::<Result<_, _>>()?;
    let seqs: Vec<&[f64]> = reduced.iter().map(Vec::as_slice).collect();
    let priors = Priors::from_config(&config.model, &reduction.variances)?;
    let mut model = StickyHdpHmm::new(&config.model, priors)?;
    let mut rng = seeded(config.sampler.seed);
    model.initialize(&seqs, &mut rng)?;
    let mut labels: Vec<Vec<u32>> = vec![Vec::new(); seqs.len()];
    let mut trace = Vec::with_capacity(config.sampler.sweeps);
    let mut best: Option<(f64, usize, Vec<Vec<u32>>, ModelSnapshot)> = None;
    for i in 0..config.sampler.sweeps.max(1) {
        let t = model.sweep(&seqs, &mut labels, &mut rng)?;
        on_sweep(i + 1, &t);
        if best.as_ref().is_none_or(|b| t.ln_joint > b.0) {
            best = Some((
                t.ln_joint,
                i + 1,
                labels.clone(),
                ModelSnapshot::of(&model, &labels),
            ));
        }
        trace.push(TraceRow {
            sweep: i + 1,
            trace: t,
        });
    }
    let (_, best_sweep, labels, snapshot) = best.expect("at least one sweep");
    let mut secs: Vec<f64> = trace.iter().map(|r| r.trace.seconds).collect();
    secs.sort_by(f64::total_cmp);
    let seconds_per_sweep = secs[secs.len() / 2];
    Ok(Segmentation {
        reduction,
        recordings: recordings
            .iter()
            .map(|r| RecordingSummary {
                name: r.name.clone(),
                path: r.path.display().to_string(),
                frames: r.n_frames(),
            })
            .collect(),
        model: snapshot,
        trace,
        best_sweep,
        seconds_per_sweep,
        seed: config.sampler.seed,
        labels,
    })
}
