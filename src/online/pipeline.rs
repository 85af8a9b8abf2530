//! The per-stream streaming pipeline a daemon worker runs (docs/architecture.md).
//!
//! reduce (PCA fitted on the stream's first `window.fit_s` seconds, or loaded) -> sliding window
//! of `window.seconds` ([`Window`]) -> every `window.tick_s`, `sweeps_per_tick` warm-started blocked
//! Gibbs sweeps of the sticky HDP-HMM over the window, conditioned on the rolling posterior's memory
//! of the frames that left it (`src/model/memory.rs`, docs/model.md), so states keep their
//! identities after their motions leave the window -> labels `window.settle_s` behind the newest
//! frame settled once -> runs collapsed into letters -> the streaming MDL chunker with its keyword
//! registry ([`StreamChunker`]) -> one occurrence per keyword occurrence, reported when its word is
//! decided (`chunker.settle_letters` letters after it; see [`StreamChunker`]). Lengths in seconds
//! become frames at `keywords.frame_rate_hz` ([`Config::window_frames`]).
//!
//! The model is created at the first tick with the stream's first `fit_s` seconds in the window
//! (nothing settles before; the window holds them all until then): priors from their per-dimension
//! variance, k-means++ start on them, `init_sweeps` sweeps of burn-in; once settled, frames beyond
//! the window go to memory. A stream continued from a checkpoint or started from a model file
//! ([`StreamModel::restore`]) keeps its projection and starts its saved model, with its memory, at
//! the first tick.
//! Frame indices handed to the chunker are the publisher's sequence numbers, so event spans are in
//! the publisher's numbering (input rows for `replay`). Memory is bounded: the window (W plus a
//! tick), the model's memory (per-state statistics), the chunker's history
//! (`chunker.history_letters`) and registry (`max_keywords`), and the capture-time lookup of the
//! letters the chunker can still report.

use std::collections::VecDeque;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::bouts::{EventContext, LiveBouts};
use super::refit::{BatchFit, Refit, RefitState};
use super::window::{Settled, Window};
use super::{FrameView, Occurrence, Stage, StageFactory, StageStats};
use crate::chunk::EventKind;
use crate::chunk::{Letter, StreamChunker, StreamChunkerState};
use crate::config::Config;
use crate::frame::{FrameIndex, frame_index};
use crate::model::{ModelSnapshot, Priors, StickyHdpHmm};
use crate::reduce::{Projection, ReduceError, column_variance};
use crate::rng::SeedRng;

/// The letter being settled (its run may still grow).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct OpenLetter {
    symbol: u32,
    start_frame: FrameIndex,
    end_frame: FrameIndex,
    start_ns: u64,
    last_ns: u64,
}

/// A letter's span in sequence numbers and capture time, for the events' timestamps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct LetterTimes {
    start_frame: FrameIndex,
    end_frame: FrameIndex,
    start_ns: u64,
    end_ns: u64,
}

/// What a stream continues from after a daemon restart (its checkpoint): the projection, the
/// model's parameters and the chunker's state. Frames in the window are not saved: a
/// checkpoint written at shutdown comes after they were all settled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StreamModelState {
    /// Values per frame of the stream.
    pub n_values: usize,
    /// The reduction in use.
    pub projection: Projection,
    /// Per-dimension variance of the window the model started on (its priors' scale).
    pub prior_variance: Option<Vec<f64>>,
    /// The model's current parameters, once it started.
    pub model: Option<ModelSnapshot>,
    /// The streaming chunker's state.
    pub chunker: StreamChunkerState,
}

/// Everything a stream is, for a daemon checkpoint that continues it exactly: restored with
/// [`StreamModel::resume`] and given the same frames, it reports the same occurrences as the
/// stream it was saved from would have (the window's frames, the open letter, the generator's
/// state and the young stream's refits included). [`StreamModelState`] is the lossy, portable
/// part a model file holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StreamCheckpoint {
    /// Values per frame.
    pub n_values: usize,
    /// The reduction, once fitted or loaded.
    pub projection: Option<Projection>,
    /// Frames (raw, row-major) buffered until the projection is fitted, and their sequence
    /// numbers and capture times.
    pub fit_buf: Vec<f64>,
    /// Sequence numbers and capture times of `fit_buf`'s frames.
    pub fit_meta: Vec<(FrameIndex, u64)>,
    /// The sliding window.
    pub window: Option<Window>,
    /// The running model's parameters and memory.
    pub model: Option<ModelSnapshot>,
    /// A restored model waiting for its first tick.
    pub restored: Option<ModelSnapshot>,
    /// The per-dimension variance the priors were made from.
    pub prior_variance: Option<Vec<f64>>,
    /// The sweep's labels.
    pub labels: Vec<Vec<u32>>,
    /// Frames since the last tick.
    pub since_tick: usize,
    /// Frames pushed when the next birth is proposed.
    pub next_birth: FrameIndex,
    open: Option<OpenLetter>,
    /// The chunker, with what continues it exactly.
    pub chunker: StreamChunkerState,
    /// Letters handed to the chunker since its last step.
    pub letters_pushed: usize,
    times: VecDeque<LetterTimes>,
    /// The bouts' state (none in a checkpoint that predates them).
    #[serde(default)]
    pub bouts: LiveBouts,
    /// Frames pushed when memory was last decayed.
    pub decayed_to: FrameIndex,
    /// The stream's generator.
    pub rng: SeedRng,
    /// The stage's totals.
    pub stats: StageStats,
    /// The refits still due.
    pub refit: Option<RefitState>,
}

/// The smallest per-channel scale a stream's projection may divide by. Frames are f32, so
/// |x - mean| < 2^129 and, with unit components and at most `MAX_VALUES` channels, a projected
/// value stays below 1e100 and its square (the model's sufficient statistics) finite; any
/// standard deviation of f32 values that is not 0 is far above it (the smallest f32 step is
/// 1.4e-45).
const MIN_STREAM_SCALE: f64 = 1e-60;

impl StreamModelState {
    /// Checks a saved state (a checkpoint or a model file) before a stream uses it, as strictly
    /// as a config is checked: a usable projection ([`Projection::check`]) of `n_values`
    /// channels whose mean and scale f32 frames can have (|mean| and scale at most `f32::MAX`,
    /// scale at least 1e-60), and, with a model, the per-dimension variance its priors are made
    /// from (one finite value >= 0 per reduced dimension, not all 0). The model's and chunker's
    /// own parts are checked as they are restored. Errors name the offending value.
    pub fn check(&self) -> crate::Result<()> {
        check_projection(&self.projection, self.n_values)?;
        match (&self.model, &self.prior_variance) {
            (Some(_), None) => Err(crate::model::ModelError::Snapshot {
                message: "a model without the variance of its priors".into(),
            }
            .into()),
            (_, Some(var)) => check_prior_variance(var, self.projection.dims_out),
            _ => Ok(()),
        }
    }
}

/// A saved projection a stream of `n_values` channels can use ([`Projection::check`]), with a
/// mean and scale f32 frames can have (|mean| and scale at most `f32::MAX`, scale at least
/// 1e-60).
fn check_projection(p: &Projection, n_values: usize) -> crate::Result<()> {
    p.check()?;
    if p.dims_in != n_values {
        return Err(ReduceError::Width {
            expected: n_values,
            found: p.dims_in,
        }
        .into());
    }
    let bad = |message: String| Err(ReduceError::Unusable { message }.into());
    let f32_max = f64::from(f32::MAX);
    if let Some(i) = p.mean.iter().position(|m| m.abs() > f32_max) {
        return bad(format!(
            "mean[{i}] = {:e} is beyond any f32 frame value",
            p.mean[i]
        ));
    }
    if let Some(i) = p
        .scale
        .iter()
        .position(|s| !(MIN_STREAM_SCALE..=f32_max).contains(s))
    {
        return bad(format!(
            "scale[{i}] = {:e} (must be in [{MIN_STREAM_SCALE:e}, {f32_max:e}])",
            p.scale[i]
        ));
    }
    Ok(())
}

/// The per-dimension variance saved priors are made from: one finite value >= 0 per reduced
/// dimension (`dims`), not all 0.
fn check_prior_variance(var: &[f64], dims: usize) -> crate::Result<()> {
    let snapshot = |message: String| Err(crate::model::ModelError::Snapshot { message }.into());
    if var.len() != dims {
        snapshot(format!(
            "prior variance of {} dimensions, the projection has {dims}",
            var.len()
        ))
    } else if !var.iter().all(|v| v.is_finite() && *v >= 0.0) {
        snapshot(format!("prior variance {var:?} is not finite and >= 0"))
    } else if var.iter().all(|&v| v == 0.0) {
        snapshot("prior variance is 0 in every dimension".into())
    } else {
        Ok(())
    }
}

/// Memory and adaptation as `window` configures them, for a restored model and a new one alike.
fn configure(model: &mut StickyHdpHmm, window: &crate::config::WindowConfig) {
    if window.memory_half_life_s > 0.0 {
        model.enable_memory();
    } else {
        model.set_memory(None);
    }
    model.set_adapt(window.adapt);
    // A stream keeps no best sample, so its sweeps skip the log joint density.
    model.set_scored(false);
}

/// One stream's model state.
pub struct StreamModel {
    config: Arc<Config>,
    stream_id: u32,
    n_values: usize,
    projection: Option<Projection>,
    /// Frames (raw, row-major) buffered until the projection is fitted.
    fit_buf: Vec<f64>,
    fit_meta: Vec<(FrameIndex, u64)>,
    window: Option<Window>,
    y: Vec<f64>,
    /// The newest frame's values as f64.
    x: Vec<f64>,
    model: Option<StickyHdpHmm>,
    /// A restored model, waiting for a window's worth of frames before its first sweep.
    restored: Option<StickyHdpHmm>,
    /// The per-dimension variance the priors were made from.
    prior_variance: Option<Vec<f64>>,
    labels: Vec<Vec<u32>>,
    since_tick: usize,
    /// Frames pushed when the next birth is proposed.
    next_birth: FrameIndex,
    open: Option<OpenLetter>,
    chunker: StreamChunker,
    letters_pushed: usize,
    times: VecDeque<LetterTimes>,
    /// Repetition bouts of the keywords and periodic runs.
    bouts: LiveBouts,
    period_ns: f64,
    /// Frames pushed when memory was last decayed.
    decayed_to: FrameIndex,
    /// The window's lengths in frames.
    frames: crate::config::WindowFrames,
    rng: SeedRng,
    stats: StageStats,
    /// A new stream's refits (`window.refit_at_s`), until the last.
    refit: Option<Refit>,
}

/// Memory of a state decayed below this many frames is forgotten (when the state has no frames
/// in the window): its posterior is then its prior in all but name.
const MIN_MEMORY_FRAMES: f64 = 1.0;

impl StreamModel {
    /// A stream of `n_values` channels; with `projection`, no PCA is fitted.
    pub fn new(
        config: Arc<Config>,
        stream_id: u32,
        n_values: usize,
        projection: Option<Projection>,
    ) -> Result<Self, ReduceError> {
        if let Some(p) = &projection
            && p.dims_in != n_values
        {
            return Err(ReduceError::Width {
                expected: p.dims_in,
                found: n_values,
            });
        }
        let frames = config.window_frames();
        let fit_frames = frames.fit;
        let rate = config.keywords.frame_rate_hz;
        let mut chunker = StreamChunker::new(&config.chunker, &config.keywords, rate);
        chunker.set_memory_half_life(config.window.memory_half_life_s);
        let mut model = Self {
            chunker,
            rng: crate::rng::child(config.sampler.seed, u64::from(stream_id)),
            period_ns: 1e9 / rate,
            config,
            stream_id,
            n_values,
            projection: None,
            fit_buf: Vec::with_capacity(fit_frames * n_values),
            fit_meta: Vec::with_capacity(fit_frames),
            window: None,
            y: Vec::new(),
            x: Vec::with_capacity(n_values),
            model: None,
            restored: None,
            prior_variance: None,
            labels: vec![Vec::new()],
            since_tick: 0,
            next_birth: 0,
            open: None,
            letters_pushed: 0,
            times: VecDeque::new(),
            bouts: LiveBouts::default(),
            decayed_to: 0,
            frames,
            stats: StageStats::default(),
            refit: None,
        };
        if let Some(p) = projection {
            model.start(p);
        }
        Ok(model)
    }

    /// Refits the stream with `fit` at the ages of `window.refit_at_s` (a new stream only: a
    /// stream restored from a model file or a checkpoint has no frames to refit on).
    pub fn with_refit(mut self, fit: BatchFit) -> Self {
        if self.restored.is_none() && self.model.is_none() {
            self.refit = Refit::new(fit, &self.config, self.n_values);
        }
        self
    }

    /// Continues from a refit of every frame so far (see [`Refit::run`]): the refitted model is
    /// fed again the frames the old one had not reported, and reports them. A refit that fails
    /// is logged and the stream goes on with the model it has.
    fn refit_now(&mut self, out: &mut Vec<Occurrence>) -> crate::Result<()> {
        let Some(mut refit) = self.refit.take() else {
            return Ok(());
        };
        let name = format!("stream-{}", self.stream_id);
        let next_id = self.chunker.next_id();
        let started = std::time::Instant::now();
        let (state, from) = match refit.run(&self.config, name, next_id, self.frames.frames) {
            Ok(fit) => fit,
            Err(e) => {
                tracing::warn!(
                    stream = self.stream_id,
                    "refit failed, the stream goes on: {e}"
                );
                self.refit = (!refit.is_done()).then_some(refit);
                return Ok(());
            }
        };
        let mut next = Self::restore(self.config.clone(), self.stream_id, self.n_values, state)?;
        next.stats = self.stats;
        next.bouts = std::mem::take(&mut self.bouts);
        next.stats.refits += 1;
        tracing::info!(
            stream = self.stream_id,
            frames = refit.n_frames(),
            seconds = started.elapsed().as_secs_f64(),
            keywords = next.chunker.registry().len(),
            "refitted on the stream's frames"
        );
        let held = out.len();
        for frame in refit.frames_from(from) {
            next.push(frame, out)?;
        }
        for o in &out[held..] {
            refit.reported(o.word.start_frame, o.word.end_frame, o.word.keyword);
        }
        next.refit = (!refit.is_done()).then_some(refit);
        *self = next;
        Ok(())
    }

    /// A stream that continues from `state` (a checkpoint or a model file): its projection, its
    /// model (with memory: from the first tick; without: once `fit_s` seconds are in the window,
    /// then it sweeps on without a new start) and its chunker. The state is checked first
    /// ([`StreamModelState::check`]). Errors name what does not fit the stream or the config.
    pub fn restore(
        config: Arc<Config>,
        stream_id: u32,
        n_values: usize,
        state: StreamModelState,
    ) -> crate::Result<Self> {
        state.check()?;
        if state.n_values != n_values {
            return Err(ReduceError::Width {
                expected: state.n_values,
                found: n_values,
            }
            .into());
        }
        let rate = config.keywords.frame_rate_hz;
        let mut chunker =
            StreamChunker::restore(&config.chunker, &config.keywords, rate, state.chunker)?;
        chunker.set_memory_half_life(config.window.memory_half_life_s);
        let restored = match (&state.model, &state.prior_variance) {
            (Some(snapshot), Some(var)) => {
                let priors = Priors::from_config(&config.model, var)?;
                Some(snapshot.restore(&config.model, priors)?)
            }
            _ => None,
        };
        if let Some(m) = &restored
            && m.n_dims() != state.projection.dims_out
        {
            return Err(ReduceError::Width {
                expected: state.projection.dims_out,
                found: m.n_dims(),
            }
            .into());
        }
        let mut model = Self::new(config, stream_id, n_values, Some(state.projection))?;
        model.chunker = chunker;
        model.restored = restored;
        model.prior_variance = state.prior_variance;
        Ok(model)
    }

    /// Everything the stream is ([`StreamCheckpoint`]): [`StreamModel::resume`] continues it
    /// exactly.
    pub fn checkpoint_state(&self) -> StreamCheckpoint {
        StreamCheckpoint {
            n_values: self.n_values,
            projection: self.projection.clone(),
            fit_buf: self.fit_buf.clone(),
            fit_meta: self.fit_meta.clone(),
            window: self.window.clone(),
            model: self
                .model
                .as_ref()
                .map(|m| ModelSnapshot::of(m, &self.labels)),
            restored: self
                .restored
                .as_ref()
                .map(|m| ModelSnapshot::of(m, &self.labels)),
            prior_variance: self.prior_variance.clone(),
            labels: self.labels.clone(),
            since_tick: self.since_tick,
            next_birth: self.next_birth,
            open: self.open,
            chunker: self.chunker.resume_state(),
            letters_pushed: self.letters_pushed,
            times: self.times.clone(),
            bouts: self.bouts.clone(),
            decayed_to: self.decayed_to,
            rng: self.rng.clone(),
            stats: self.stats,
            refit: self.refit.as_ref().map(Refit::state),
        }
    }

    /// The stream saved in `cp` ([`StreamModel::checkpoint_state`]), checked as strictly as a
    /// config is: given the frames after it, it reports what the saved stream would have. Its
    /// refits still due continue with `fit` (without, they are dropped).
    pub fn resume(
        config: Arc<Config>,
        stream_id: u32,
        n_values: usize,
        cp: StreamCheckpoint,
        fit: Option<BatchFit>,
    ) -> crate::Result<Self> {
        let bad = |message: String| crate::Error::Checkpoint {
            message: format!("stream {stream_id}: {message}"),
        };
        if cp.n_values != n_values {
            return Err(ReduceError::Width {
                expected: cp.n_values,
                found: n_values,
            }
            .into());
        }
        if let Some(p) = &cp.projection {
            check_projection(p, n_values)?;
        }
        let mut model = Self::new(config.clone(), stream_id, n_values, cp.projection)?;
        let frames = model.frames;
        let fit_rows = cp.fit_meta.len();
        let fit_ok = match &model.projection {
            Some(_) => fit_rows == 0 && cp.fit_buf.is_empty(),
            None => fit_rows < frames.fit && cp.fit_buf.len() == fit_rows * n_values,
        };
        if !fit_ok || !cp.fit_buf.iter().all(|v| v.is_finite()) {
            return Err(bad(format!(
                "{fit_rows} buffered frames ({} values) with the projection {}",
                cp.fit_buf.len(),
                if model.projection.is_some() {
                    "fitted"
                } else {
                    "not fitted"
                }
            )));
        }
        model.fit_buf.extend_from_slice(&cp.fit_buf);
        model.fit_meta.extend_from_slice(&cp.fit_meta);
        model.window = match (cp.window, &model.projection) {
            (Some(w), Some(p)) => Some(
                w.check(frames.frames, p.dims_out, config.model.lags())
                    .map_err(bad)?,
            ),
            (None, None) => None,
            _ => return Err(bad("a window without a projection, or the reverse".into())),
        };
        let l = config.model.truncation;
        if cp.labels.len() != 1 || cp.labels[0].iter().any(|&z| z as usize >= l) {
            return Err(bad(format!("labels not of one sequence of {l} states")));
        }
        model.labels = cp.labels;
        let priors = |var: &Option<Vec<f64>>| -> crate::Result<Priors> {
            let dims = model.projection.as_ref().map_or(0, |p| p.dims_out);
            match var {
                Some(var) => {
                    check_prior_variance(var, dims)?;
                    Ok(Priors::from_config(&config.model, var)?)
                }
                None => Err(bad("a model without the variance of its priors".into())),
            }
        };
        if let Some(snapshot) = &cp.model {
            let mut m = snapshot.restore(&config.model, priors(&cp.prior_variance)?)?;
            configure(&mut m, &config.window);
            model.model = Some(m);
        }
        if let Some(snapshot) = &cp.restored {
            model.restored = Some(snapshot.restore(&config.model, priors(&cp.prior_variance)?)?);
        }
        model.prior_variance = cp.prior_variance;
        let rate = config.keywords.frame_rate_hz;
        model.chunker =
            StreamChunker::restore(&config.chunker, &config.keywords, rate, cp.chunker)?;
        model
            .chunker
            .set_memory_half_life(config.window.memory_half_life_s);
        if cp.since_tick >= frames.tick.max(1) {
            return Err(bad(format!(
                "{} frames since the last tick of {}",
                cp.since_tick, frames.tick
            )));
        }
        model.since_tick = cp.since_tick;
        model.next_birth = cp.next_birth;
        model.open = cp.open;
        model.letters_pushed = cp.letters_pushed;
        model.times = cp.times;
        model.bouts = cp.bouts;
        model.decayed_to = cp.decayed_to;
        model.rng = cp.rng;
        model.stats = cp.stats;
        model.refit = match (cp.refit, fit) {
            (Some(state), Some(fit)) => {
                Some(Refit::restore(fit, &config, n_values, state).map_err(bad)?)
            }
            _ => None,
        };
        Ok(model)
    }

    /// The state to continue from after a restart (`None` before the projection exists). With
    /// memory, the window's frames go into the saved memory with their current labels, so the
    /// next life's posterior has every frame this one had.
    pub fn state(&self) -> Option<StreamModelState> {
        let projection = self.projection.clone()?;
        let model = match (&self.model, &self.window) {
            (Some(m), Some(w)) if m.memory().is_some() => {
                let mut m = m.clone();
                // A seating stream of its own, so writing a checkpoint changes nothing live.
                let mut rng = crate::rng::child(self.config.sampler.seed ^ w.n_pushed(), 1 << 40);
                // The history frames' labels are never read (they are conditioned on).
                let mut labels = vec![0; w.history()];
                labels.extend_from_slice(w.labels());
                m.absorb_sequence(w.inputs(), &labels, &mut rng);
                Some(ModelSnapshot::of(&m, &self.labels))
            }
            (Some(m), _) => Some(ModelSnapshot::of(m, &self.labels)),
            (None, _) => self
                .restored
                .as_ref()
                .map(|m| ModelSnapshot::of(m, &self.labels)),
        };
        Some(StreamModelState {
            n_values: self.n_values,
            projection,
            prior_variance: self.prior_variance.clone(),
            model,
            chunker: self.chunker.state(),
        })
    }

    fn start(&mut self, p: Projection) {
        tracing::info!(
            stream = self.stream_id,
            dims_in = p.dims_in,
            dims_out = p.dims_out,
            explained = p.explained_total,
            "projection ready"
        );
        self.y = vec![0.0; p.dims_out];
        self.window = Some(Window::with_lags(
            self.frames.frames,
            p.dims_out,
            self.config.model.lags(),
        ));
        self.labels = vec![Vec::with_capacity(
            self.frames.frames.max(self.frames.fit) * 2,
        )];
        self.projection = Some(p);
    }

    /// The projection in use, once fitted or loaded.
    pub fn projection(&self) -> Option<&Projection> {
        self.projection.as_ref()
    }

    /// The window, once the projection exists.
    pub fn window(&self) -> Option<&Window> {
        self.window.as_ref()
    }

    fn add(
        &mut self,
        values: &[f64],
        sequence: FrameIndex,
        capture_ns: u64,
        out: &mut Vec<Occurrence>,
    ) -> crate::Result<()> {
        let (Some(p), Some(w)) = (&self.projection, &mut self.window) else {
            unreachable!("add runs after start");
        };
        p.project_into(values, &mut self.y)?;
        let label = w.last_label().unwrap_or(0);
        w.push(&self.y, label, sequence, capture_ns);
        self.since_tick += 1;
        if self.since_tick >= self.frames.tick {
            self.since_tick = 0;
            self.tick(out)?;
        }
        Ok(())
    }

    fn sweep(&mut self, n: usize) -> crate::Result<()> {
        let (Some(model), Some(w)) = (&mut self.model, &mut self.window) else {
            return Ok(());
        };
        if w.history() + w.len() <= model.lags() {
            // No frame is explained yet: all are conditioned on.
            return Ok(());
        }
        for _ in 0..n {
            let trace = model.sweep(&[w.inputs()], &mut self.labels, &mut self.rng)?;
            self.stats.sweeps += 1;
            tracing::debug!(
                stream = self.stream_id,
                ln_lik = trace.ln_lik,
                states = trace.states_used,
                t = w.len(),
                "sweep"
            );
            self.stats.sweep_ns += (trace.seconds * 1e9) as u64;
        }
        if n > 0 {
            let h = w.history();
            w.labels_mut().copy_from_slice(&self.labels[0][h..]);
        }
        Ok(())
    }

    /// Creates the model on the window (first tick), or runs the tick's warm-started sweeps;
    /// then settles, chunks and reports.
    fn tick(&mut self, out: &mut Vec<Occurrence>) -> crate::Result<()> {
        if self.model.is_none() {
            let w = self.window.as_ref().expect("ticks run after start");
            // Nothing settles before the model has labelled a window's worth of frames, unless
            // a restored model remembers the frames it learnt from.
            let remembers = self.restored.as_ref().is_some_and(|m| m.memory().is_some());
            if !remembers && w.len() < self.frames.fit {
                return Ok(());
            }
            self.start_model()?;
        }
        self.sweep(self.config.window.sweeps_per_tick)?;
        self.tidy_memory();
        self.propose_birth()?;
        self.settle(self.frames.settle, out)?;
        self.step_chunker(false, out);
        self.evict();
        Ok(())
    }

    /// Evicts the window's settled frames beyond W into the model's memory (with their labels
    /// fixed), after decaying memory by the frames since the last tick.
    fn evict(&mut self) {
        let (Some(w), Some(model)) = (&mut self.window, &mut self.model) else {
            return;
        };
        let frames = w.n_pushed() - self.decayed_to;
        self.decayed_to = w.n_pushed();
        let wc = &self.config.window;
        model.decay_memory(crate::model::memory::decay_factor(
            frames,
            self.config.keywords.frame_rate_hz,
            wc.memory_half_life_s,
        ));
        let rng = &mut self.rng;
        w.evict_with(|y, z| model.absorb(y, z, rng));
    }

    /// Keeps a state free for new motions (see [`StickyHdpHmm::tidy_memory`]).
    fn tidy_memory(&mut self) {
        let Some(model) = &mut self.model else {
            return;
        };
        if let Some((state, mass)) = model.tidy_memory(MIN_MEMORY_FRAMES) {
            self.stats.states_recycled += 1;
            tracing::info!(
                stream = self.stream_id,
                state,
                mass,
                "every state holds memory: recycled the one with the least"
            );
        }
    }

    /// Every `birth_s` seconds of frames, proposes a state for what the window's states explain
    /// worst (see [`StickyHdpHmm::propose_birth`]).
    fn propose_birth(&mut self) -> crate::Result<()> {
        let (Some(model), Some(w)) = (&mut self.model, &mut self.window) else {
            return Ok(());
        };
        if self.frames.birth == 0 || w.n_pushed() < self.next_birth || w.is_empty() {
            return Ok(());
        }
        self.next_birth = w.n_pushed() + frame_index(self.frames.birth);
        let span = self.frames.birth_span;
        if let Some(b) =
            model.propose_birth(w.inputs(), &mut self.labels[0], span, &mut self.rng)?
        {
            let h = w.history();
            w.labels_mut().copy_from_slice(&self.labels[0][h..]);
            self.stats.states_born += 1;
            tracing::info!(
                stream = self.stream_id,
                state = b.state,
                frames = b.frames,
                gain = b.gain,
                "a state was born for frames no state explained"
            );
        }
        Ok(())
    }

    /// Starts the model on the window: the restored one if the stream continues from a
    /// checkpoint (its parameters label the window at the first sweep), else a new one (priors
    /// from the window's variance, k-means++ start, `init_sweeps` of burn-in).
    fn start_model(&mut self) -> crate::Result<()> {
        let w = self
            .window
            .as_ref()
            .expect("the model starts after the projection");
        let wc = &self.config.window;
        if let Some(mut model) = self.restored.take() {
            configure(&mut model, wc);
            self.model = Some(model);
            tracing::info!(stream = self.stream_id, frames = w.len(), "model restored");
            return Ok(());
        }
        let var = column_variance(w.data(), w.n_dims());
        let model_config = self
            .config
            .model
            .at_rate(self.config.keywords.frame_rate_hz);
        let priors = Priors::from_config(&model_config, &var)?;
        let mut model = StickyHdpHmm::from_config(&model_config, priors, &var, &[w.data()])?;
        configure(&mut model, wc);
        model.init_from_data(&[w.data()], &mut self.rng)?;
        let frames = w.len();
        self.model = Some(model);
        self.prior_variance = Some(var);
        self.sweep(self.config.window.init_sweeps)?;
        tracing::info!(
            stream = self.stream_id,
            frames,
            states = self.config.model.truncation,
            "model started"
        );
        Ok(())
    }

    /// Fits the projection on the buffered frames and feeds them to the window.
    fn fit_projection(&mut self, out: &mut Vec<Occurrence>) -> crate::Result<()> {
        let p = Projection::fit(&[&self.fit_buf], self.n_values, &self.config.reduce)?;
        self.start(p);
        let buf = std::mem::take(&mut self.fit_buf);
        let meta = std::mem::take(&mut self.fit_meta);
        for (row, (seq, ts)) in buf.chunks_exact(self.n_values).zip(meta) {
            self.add(row, seq, ts, out)?;
        }
        Ok(())
    }

    /// Settles the window's labels at least `settle_frames` behind the newest into letters.
    fn settle(&mut self, settle_frames: usize, out: &mut Vec<Occurrence>) -> crate::Result<()> {
        let Some(w) = &mut self.window else {
            return Ok(());
        };
        let mut done: Vec<Settled> = Vec::new();
        w.settle(settle_frames, |s| done.push(s));
        let any = !done.is_empty();
        for s in done {
            match &mut self.open {
                Some(l) if l.symbol == s.label => {
                    l.end_frame = s.sequence + 1;
                    l.last_ns = s.capture_ns;
                }
                _ => {
                    self.close_letter(out)?;
                    self.open = Some(OpenLetter {
                        symbol: s.label,
                        start_frame: s.sequence,
                        end_frame: s.sequence + 1,
                        start_ns: s.capture_ns,
                        last_ns: s.capture_ns,
                    });
                }
            }
        }
        if any && let Some(l) = self.open {
            self.watch_run(&l, false, out);
        }
        Ok(())
    }

    /// Watches the letter being settled for a cycle within its run (`closed`: it just ended).
    fn watch_run(&mut self, l: &OpenLetter, closed: bool, out: &mut Vec<Occurrence>) {
        let period_ns = self.period_ns;
        let open = *l;
        // The run's frames are not in the letters' times yet: times from its first frame's at
        // the stream's frame period.
        let span_ns = move |a: FrameIndex, b: FrameIndex| {
            let at = |f: FrameIndex| {
                open.start_ns + (f.saturating_sub(open.start_frame) as f64 * period_ns) as u64
            };
            (at(a), at(b.max(a)))
        };
        let ctx = EventContext {
            stream_id: self.stream_id,
            decided_frame: self.decided_frame(),
            period_ns,
            times: &span_ns,
            letter_spans: &|_, _| None,
        };
        self.bouts.watch_run(
            l.symbol,
            l.start_frame,
            l.end_frame,
            closed,
            self.window.as_ref(),
            &mut self.chunker,
            &self.config,
            &ctx,
            out,
        );
    }

    /// Sequence number of the newest frame (the one whose processing decides what is reported
    /// now).
    fn decided_frame(&self) -> FrameIndex {
        self.window
            .as_ref()
            .and_then(Window::last_sequence)
            .unwrap_or(0)
    }

    /// Hands the open letter to the chunker.
    fn close_letter(&mut self, out: &mut Vec<Occurrence>) -> crate::Result<()> {
        let Some(l) = self.open.take() else {
            return Ok(());
        };
        self.watch_run(&l, true, out);
        {
            let times = &self.times;
            let ctx = EventContext {
                stream_id: self.stream_id,
                decided_frame: self.decided_frame(),
                period_ns: self.period_ns,
                times: &|a, b| {
                    // The letter closing now is not in the times yet: its end from its last frame.
                    let (start, end) = span_ns(times, a, b, self.period_ns);
                    let end = if b == l.end_frame {
                        l.last_ns + self.period_ns as u64
                    } else {
                        end
                    };
                    (start, end.max(start))
                },
                letter_spans: &|_, _| None,
            };
            self.bouts.on_letter(
                (l.symbol, l.start_frame, l.end_frame),
                &mut self.chunker,
                &self.config,
                &ctx,
                out,
            );
        }
        self.chunker.push(Letter {
            symbol: l.symbol,
            start_frame: l.start_frame,
            end_frame: l.end_frame,
        })?;
        self.letters_pushed += 1;
        self.stats.letters_settled += 1;
        tracing::trace!(
            stream = self.stream_id,
            symbol = l.symbol,
            start = l.start_frame,
            end = l.end_frame,
            "letter"
        );
        self.times.push_back(LetterTimes {
            start_frame: l.start_frame,
            end_frame: l.end_frame,
            start_ns: l.start_ns,
            end_ns: l.last_ns + self.period_ns as u64,
        });
        let keep = self.config.chunker.history_letters + self.config.chunker.settle_letters + 64;
        while self.times.len() > keep {
            self.times.pop_front();
        }
        Ok(())
    }

    fn step_chunker(&mut self, flush: bool, out: &mut Vec<Occurrence>) {
        if self.letters_pushed == 0 && !flush {
            return;
        }
        self.letters_pushed = 0;
        let events = if flush {
            self.chunker.flush(&mut self.rng)
        } else {
            self.chunker.step(&mut self.rng)
        };
        let decided_frame = self.decided_frame();
        let first = out.len();
        for word in events {
            let (start, end) = (word.start_frame, word.end_frame);
            let (start_ns, end_ns) = span_ns(&self.times, start, end, self.period_ns);
            if let Some(r) = &mut self.refit {
                r.reported(start, end, word.keyword);
            }
            out.push(Occurrence {
                stream_id: self.stream_id,
                word,
                start_ns,
                end_ns,
                decided_frame,
                kind: EventKind::Occurrence,
                count: 1,
                period_ns: 0,
                period_spread_ns: 0,
            });
        }
        let (times, period_ns) = (&self.times, self.period_ns);
        let ctx = EventContext {
            stream_id: self.stream_id,
            decided_frame,
            period_ns,
            times: &|a, b| span_ns(times, a, b, period_ns),
            letter_spans: &|start, n| {
                let i = times.iter().position(|t| t.start_frame == start)?;
                let spans: Vec<(FrameIndex, FrameIndex)> = times
                    .iter()
                    .skip(i)
                    .take(n)
                    .map(|t| (t.start_frame, t.end_frame))
                    .collect();
                (spans.len() == n).then_some(spans)
            },
        };
        let horizon = self.chunker.decided_end_frame();
        let bouts = self.bouts.on_occurrences(
            &out[first..],
            &mut self.chunker,
            horizon,
            flush,
            &self.config,
            &ctx,
        );
        out.extend(bouts);
    }
}

/// Capture times of the frames [start, end) from the letters' times: the start of the letter
/// that starts at `start` and the end of the letter that ends at `end`. A frame no kept letter
/// starts or ends at (a bout that reaches back past the letters kept) is placed from the
/// nearest kept letter at the frame period (`period_ns`); 0 when no letter is kept. Capture
/// times never run backwards in a stream (the daemon's ingest sees to it), but an event's span
/// must not, whatever the frames said.
fn span_ns(
    times: &VecDeque<LetterTimes>,
    start: FrameIndex,
    end: FrameIndex,
    period_ns: f64,
) -> (u64, u64) {
    let from = |frame: FrameIndex, at_frame: FrameIndex, at_ns: u64| {
        (at_ns as f64 + (frame as f64 - at_frame as f64) * period_ns).max(0.0) as u64
    };
    let start_ns = match times.iter().find(|t| t.start_frame == start) {
        Some(t) => t.start_ns,
        None => times
            .iter()
            .rev()
            .find(|t| t.start_frame <= start)
            .or(times.front())
            .map_or(0, |t| from(start, t.start_frame, t.start_ns)),
    };
    let end_ns = match times.iter().rev().find(|t| t.end_frame == end) {
        Some(t) => t.end_ns,
        None => times
            .iter()
            .find(|t| t.end_frame >= end)
            .or(times.back())
            .map_or(0, |t| from(end, t.end_frame, t.end_ns)),
    };
    (start_ns, end_ns.max(start_ns))
}

/// The result of [`run_recording`].
#[derive(Debug, Clone)]
pub struct RecordingRun {
    /// Every occurrence, in the order the stream reported them.
    pub occurrences: Vec<Occurrence>,
    /// Every bout event (`bout_started`, `bout_ended`), in the order the stream reported them.
    pub bouts: Vec<Occurrence>,
    /// How many of them came while frames arrived (the rest at the stream's end).
    pub live: usize,
    /// The stage's totals.
    pub stats: StageStats,
}

impl RecordingRun {
    /// Each occurrence's frames and keyword id, in order (what the identity scores take).
    pub fn identified(&self) -> Vec<(crate::metrics::Span, u32)> {
        self.occurrences
            .iter()
            .map(|o| (o.span(), o.word.keyword))
            .collect()
    }
}

/// Feeds a recording through the per-stream pipeline in this process as a daemon worker does
/// (values as the f32 of the payload, sequence numbers = rows, capture times at
/// `keywords.frame_rate_hz`), then ends the stream as a shutdown does, but without refits: the
/// daemon's run, refits included, is `offline::live_model::LiveModel::run_as_daemon`. For tests.
pub fn run_recording(
    config: Arc<Config>,
    stream_id: u32,
    rec: &crate::frame::Recording,
) -> crate::Result<RecordingRun> {
    run_recording_from(config, stream_id, rec, None, None)
}

/// [`run_recording`] for a stream that starts from `start` (a model file's state, as `daemon
/// --model` starts its streams), or new with `None`; a new stream refits with `refit` (the
/// daemon's `offline::live_model::refit`) at the ages of `window.refit_at_s`.
pub fn run_recording_from(
    config: Arc<Config>,
    stream_id: u32,
    rec: &crate::frame::Recording,
    start: Option<StreamModelState>,
    refit: Option<BatchFit>,
) -> crate::Result<RecordingRun> {
    let period_ns = 1e9 / config.keywords.frame_rate_hz;
    let mut model = match start {
        Some(state) => StreamModel::restore(config, stream_id, rec.n_dims, state)?,
        None => StreamModel::new(config, stream_id, rec.n_dims, None)?,
    };
    if let Some(fit) = refit {
        model = model.with_refit(fit);
    }
    let (mut out, mut values) = (Vec::new(), vec![0f32; rec.n_dims]);
    for t in 0..rec.n_frames() {
        for (v, x) in values.iter_mut().zip(rec.frame(t)) {
            *v = *x as f32;
        }
        let frame = FrameView {
            sequence: frame_index(t),
            capture_ns: (t as f64 * period_ns) as u64,
            values: &values,
        };
        model.push(frame, &mut out)?;
    }
    let live = out
        .iter()
        .filter(|o| o.kind == EventKind::Occurrence)
        .count();
    model.finish(&mut out)?;
    let (occurrences, bouts) = out
        .into_iter()
        .partition(|o| o.kind == EventKind::Occurrence);
    Ok(RecordingRun {
        occurrences,
        bouts,
        live,
        stats: model.stats(),
    })
}

impl Stage for StreamModel {
    fn push(&mut self, frame: FrameView<'_>, out: &mut Vec<Occurrence>) -> crate::Result<()> {
        let values = frame.values;
        if values.len() != self.n_values {
            return Err(ReduceError::Width {
                expected: self.n_values,
                found: values.len(),
            }
            .into());
        }
        if let Some(r) = &mut self.refit {
            r.record(&frame);
        }
        if self.projection.is_none() {
            self.fit_buf.extend(values.iter().map(|&v| f64::from(v)));
            self.fit_meta.push((frame.sequence, frame.capture_ns));
            if self.fit_meta.len() < self.frames.fit {
                return Ok(());
            }
            return self.fit_projection(out);
        }
        // The one f32 -> f64 conversion of the pipeline, into a buffer reused frame to frame.
        let mut x = std::mem::take(&mut self.x);
        x.clear();
        x.extend(values.iter().map(|&v| f64::from(v)));
        let r = self.add(&x, frame.sequence, frame.capture_ns, out);
        self.x = x;
        r?;
        if self.refit.as_ref().is_some_and(Refit::is_due) {
            self.refit_now(out)?;
        }
        Ok(())
    }

    fn finish(&mut self, out: &mut Vec<Occurrence>) -> crate::Result<()> {
        // A stream that ends before `fit_frames` is fitted and modelled on what it has, as
        // one batch (a PCA needs 2 frames).
        if self.projection.is_none() && self.fit_meta.len() >= 2 {
            self.fit_projection(out)?;
        }
        if self.window.as_ref().is_none_or(|w| w.is_empty()) {
            return Ok(());
        }
        if self.model.is_none() {
            self.start_model()?;
            self.since_tick = 1;
        }
        // The frames since the last tick get their sweeps, then everything settles.
        if self.since_tick > 0 {
            self.sweep(self.config.window.sweeps_per_tick)?;
        }
        self.settle(0, out)?;
        self.close_letter(out)?;
        self.step_chunker(true, out);
        tracing::debug!(
            stream = self.stream_id,
            letters = self.chunker.n_pushed(),
            history = self.chunker.history_len(),
            keywords = self.chunker.registry().len(),
            "stream finished"
        );
        Ok(())
    }

    fn stats(&self) -> StageStats {
        self.stats
    }

    fn checkpoint(&self) -> Option<serde_json::Value> {
        let state = Resumable {
            resume: self.checkpoint_state(),
        };
        match serde_json::to_value(state) {
            Ok(v) => Some(v),
            Err(e) => {
                tracing::error!(stream = self.stream_id, "checkpoint not serialised: {e}");
                None
            }
        }
    }
}

/// What [`Stage::checkpoint`] of a [`StreamModel`] saves: `{"resume": StreamCheckpoint}`, so a
/// daemon tells it from the lossy [`StreamModelState`] older checkpoints hold.
#[derive(Serialize)]
struct Resumable {
    resume: StreamCheckpoint,
}

/// The daemon's stage factory: a [`StreamModel`] per stream, continuing exactly from a
/// checkpoint's [`StreamCheckpoint`] (or from an older checkpoint's [`StreamModelState`]), else starting from `start` (a model file, `daemon --model`) if given,
/// else new with the loaded projection if any, refitting with `refit` at the ages of
/// `window.refit_at_s`.
pub fn factory(
    config: Arc<Config>,
    projection: Option<Projection>,
    start: Option<StreamModelState>,
    refit: Option<BatchFit>,
) -> StageFactory {
    Arc::new(move |id, n_values, saved| {
        let model = match (saved, &start) {
            (Some(serde_json::Value::Object(mut map)), _) if map.contains_key("resume") => {
                let value = map.remove("resume").unwrap_or_default();
                let cp: StreamCheckpoint =
                    serde_json::from_value(value).map_err(|e| crate::Error::Checkpoint {
                        message: format!("stream {id}: not a stream checkpoint: {e}"),
                    })?;
                StreamModel::resume(config.clone(), id, n_values, cp, refit)?
            }
            (Some(value), _) => {
                let state: StreamModelState =
                    serde_json::from_value(value).map_err(|e| crate::Error::Checkpoint {
                        message: format!("stream {id}: not a stream state: {e}"),
                    })?;
                StreamModel::restore(config.clone(), id, n_values, state)?
            }
            (None, Some(state)) => {
                StreamModel::restore(config.clone(), id, n_values, state.clone())?
            }
            (None, None) => {
                let model = StreamModel::new(config.clone(), id, n_values, projection.clone())?;
                match refit {
                    Some(fit) => model.with_refit(fit),
                    None => model,
                }
            }
        };
        Ok(Box::new(model) as Box<dyn Stage>)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{SynthSpec, Synthetic};

    #[test]
    fn a_span_past_the_letters_kept_is_placed_from_the_nearest_at_the_frame_period() {
        // Letters [100, 110) and [110, 130), frames 1 ms apart from 1 s.
        let letter = |a: FrameIndex, b: FrameIndex| LetterTimes {
            start_frame: a,
            end_frame: b,
            start_ns: 1_000_000_000 + a * 1_000_000,
            end_ns: 1_000_000_000 + b * 1_000_000,
        };
        let times: VecDeque<LetterTimes> = [letter(100, 110), letter(110, 130)].into();
        let ns = |a, b| span_ns(&times, a, b, 1e6);
        assert_eq!(ns(110, 130), (1_110_000_000, 1_130_000_000));
        // A bout reaching back 40 frames before the oldest letter kept, and one beyond the last.
        assert_eq!(ns(60, 110), (1_060_000_000, 1_110_000_000));
        assert_eq!(ns(100, 150), (1_100_000_000, 1_150_000_000));
        assert_eq!(span_ns(&VecDeque::new(), 60, 110, 1e6), (0, 0));
    }

    /// The seeded synthetic recording of `SynthSpec::default()` with `seed` and `n_frames`.
    fn synthetic(seed: u64, n_frames: usize) -> Synthetic {
        Synthetic::generate(&SynthSpec {
            seed,
            n_frames,
            ..SynthSpec::default()
        })
    }

    /// Feeds rows `rows` of `rec` to `model` as a daemon worker would; the occurrences reported.
    fn feed(
        model: &mut (impl Stage + ?Sized),
        rec: &crate::frame::Recording,
        rows: std::ops::Range<usize>,
    ) -> Vec<Occurrence> {
        let mut out = Vec::new();
        let mut values = vec![0f32; rec.n_dims];
        for t in rows {
            for (v, x) in values.iter_mut().zip(rec.frame(t)) {
                *v = *x as f32;
            }
            let frame = FrameView {
                sequence: frame_index(t),
                capture_ns: t as u64 * 16_666_667,
                values: &values,
            };
            model.push(frame, &mut out).unwrap();
        }
        out
    }

    #[test]
    fn a_checkpoint_keeps_the_memory_bit_for_bit() {
        let s = Synthetic::generate(&SynthSpec {
            seed: 4,
            ..SynthSpec::default()
        });
        let config = Arc::new(Config::default());
        let mut model = StreamModel::new(config.clone(), 0, s.recording.n_dims, None).unwrap();
        feed(&mut model, &s.recording, 0..3000);
        let state = model.state().unwrap();
        let memory = state.model.as_ref().unwrap().memory.as_ref().unwrap();
        // Every frame so far is in the saved memory, the evicted ones decayed by at most 50 s of
        // the 1800 s half-life, the window's at full weight.
        let mass: f64 = memory.n.iter().sum();
        let oldest = (-50.0f64 / 1800.0).exp2();
        assert!(mass <= 3000.0 && mass >= 3000.0 * oldest, "{mass}");
        let json = serde_json::to_string(&state).unwrap();
        let back: StreamModelState = serde_json::from_str(&json).unwrap();
        assert_eq!(back, state);
        let restored = StreamModel::restore(config, 0, s.recording.n_dims, back).unwrap();
        let again = restored.state().unwrap();
        let (a, b) = (again.model.unwrap(), state.model.clone().unwrap());
        assert_eq!(a.memory, b.memory);
        assert_eq!(
            (a.beta, a.pi, a.means, a.covs),
            (b.beta, b.pi, b.means, b.covs)
        );
        assert_eq!(again.chunker, state.chunker);
        assert_eq!(again.projection, state.projection);
    }

    #[test]
    fn a_saved_state_is_checked_before_a_stream_restores_it() {
        // A real stream's state restores; each corruption a checkpoint or model file may carry
        // is refused by `restore` with an error naming it, before any frame could meet it.
        let s = synthetic(2, 1500);
        let config = Arc::new(Config::default());
        let n = s.recording.n_dims;
        let mut model = StreamModel::new(config.clone(), 0, n, None).unwrap();
        feed(&mut model, &s.recording, 0..1500);
        let state = model.state().unwrap();
        assert!(state.model.is_some());
        StreamModel::restore(config.clone(), 0, n, state.clone()).unwrap();
        let refused = |f: &dyn Fn(&mut StreamModelState)| {
            let mut bad = state.clone();
            f(&mut bad);
            match StreamModel::restore(config.clone(), 0, n, bad) {
                Ok(_) => panic!("a corrupted state was restored"),
                Err(e) => e.to_string(),
            }
        };
        // The projection of the wrong length that made a worker panic in `project_into`.
        let msg = refused(&|st| {
            st.projection.mean.pop();
        });
        assert!(msg.contains("mean has"), "{msg}");
        let msg = refused(&|st| st.projection.scale[0] = 0.0);
        assert!(msg.contains("scale[0] = 0"), "{msg}");
        // Finite, but every sweep's statistics would overflow.
        let msg = refused(&|st| st.projection.mean[2] = 1e308);
        assert!(
            msg.contains("mean[2] = 1e308 is beyond any f32 frame value"),
            "{msg}"
        );
        let msg = refused(&|st| st.projection.scale[1] = 1e-300);
        assert!(msg.contains("scale[1] = 1e-300"), "{msg}");
        let msg = refused(&|st| st.projection.components[0] = f64::INFINITY);
        assert!(msg.contains("components[0] = inf"), "{msg}");
        let msg = refused(&|st| st.projection.dims_in = n + 1);
        assert!(msg.contains("has"), "{msg}");
        let msg = refused(&|st| st.prior_variance.as_mut().unwrap().push(1.0));
        assert!(msg.contains("prior variance of"), "{msg}");
        let msg = refused(&|st| st.prior_variance.as_mut().unwrap()[0] = f64::NAN);
        assert!(msg.contains("not finite"), "{msg}");
        let msg = refused(&|st| st.prior_variance = None);
        assert!(msg.contains("without the variance"), "{msg}");
        let msg = refused(&|st| {
            let m = st.model.as_mut().unwrap();
            m.means[0].push(0.0);
        });
        assert!(msg.contains("invalid model snapshot"), "{msg}");
    }

    #[test]
    fn a_stream_started_from_a_batch_fit_reports_the_batch_keywords_from_its_first_seconds() {
        // The batch pipeline fits the first half of a recording; a stream started from its model
        // file gets the second half and reports from its first seconds (no fit_frames wait),
        // almost only under the batch keyword ids, and finds the planted units. With Gaussian
        // states (at least 90% of the events under batch ids) and with autoregressive ones
        // (measured 32 of 40, so at least 75%: their live states drift more from the batch's).
        started_from_a_batch_fit(Config::default(), 0.9);
        let mut config = Config::default();
        config.model.emission = crate::config::EmissionKind::Ar;
        started_from_a_batch_fit(config, 0.75);
    }

    fn started_from_a_batch_fit(config: Config, batch_share: f64) {
        let s = synthetic(5, 9600);
        let half = crate::frame::Recording {
            values: s.recording.values[..4800 * s.recording.n_dims].to_vec(),
            ..s.recording.clone()
        };
        let seg = crate::offline::segment::segment(std::slice::from_ref(&half), &config, |_, _| {})
            .unwrap();
        let mut rng = crate::rng::seeded(1);
        let live = crate::offline::live_model::LiveModel::of_fit(
            std::slice::from_ref(&half),
            &seg,
            &config,
            &mut rng,
        )
        .unwrap();
        let batch_ids: std::collections::BTreeSet<u32> =
            live.keywords.iter().map(|k| k.id).collect();
        assert!(!batch_ids.is_empty());
        let mut model =
            StreamModel::restore(Arc::new(config), 0, s.recording.n_dims, live.stream).unwrap();
        let mut out = Vec::new();
        let mut first_event_at = None;
        for t in 4800..9600 {
            out.extend(feed(&mut model, &s.recording, t..t + 1));
            if first_event_at.is_none() && !out.is_empty() {
                first_event_at = Some(t - 4800);
            }
        }
        model.finish(&mut out).unwrap();
        // The occurrences (bouts of them are scored elsewhere).
        out.retain(|o| o.kind == EventKind::Occurrence);
        let first = first_event_at.expect("events while frames arrive");
        assert!(first < 600, "first event after {first} frames");
        let batch = out
            .iter()
            .filter(|o| batch_ids.contains(&o.word.keyword))
            .count();
        assert!(
            batch as f64 >= batch_share * out.len() as f64,
            "{batch} of {}",
            out.len()
        );
        let planted: Vec<crate::metrics::Span> = s
            .planted_spans()
            .into_iter()
            .filter(|p| p.start >= 4800)
            .collect();
        let events: Vec<crate::metrics::Span> = out.iter().map(Occurrence::span).collect();
        let score = crate::metrics::unit_motion_scores(&planted, &events, 0.5);
        assert!(score.precision >= 0.8 && score.recall >= 0.8, "{score:?}");
    }

    #[test]
    fn a_stream_shorter_than_fit_frames_is_modelled_when_it_ends() {
        // 900 frames < fit_frames = 1200: nothing while it plays, then one batch at its end.
        // Fifteen seconds hold about seven occurrences, two or three of each unit, so the
        // chunker makes a keyword of a unit on about a third of the seeds (0, 4 and 11 of 0-11);
        // what it reports must be right.
        let s = synthetic(0, 900);
        let config = Arc::new(Config::default());
        assert!(config.window_frames().fit > 900);
        let run = run_recording(config, 0, &s.recording).unwrap();
        assert_eq!(run.live, 0);
        assert!(run.stats.letters_settled > 20, "{:?}", run.stats);
        assert!(!run.occurrences.is_empty());
        let events: Vec<crate::metrics::Span> =
            run.occurrences.iter().map(Occurrence::span).collect();
        let score = crate::metrics::unit_motion_scores(&s.planted_spans(), &events, 0.5);
        assert_eq!(score.precision, 1.0, "{score:?}");
    }

    #[test]
    fn an_autoregressive_stream_identifies_the_planted_units() {
        // The live pipeline with `emission = "ar"` (a window that keeps the frame before its
        // first, memory of AR statistics, births scored by the MNIW marginal): on synthetic
        // seeds 1-3 it reports the planted units under stable ids about as well as with
        // Gaussian states (measured: recall 0.92 / 0.98 / 0.92, Gaussian 0.90 / 1.0 / 1.0).
        let mut config = Config::default();
        config.model.emission = crate::config::EmissionKind::Ar;
        let config = Arc::new(config);
        let mut born = 0;
        for seed in [1u64, 2, 3] {
            let s = synthetic(seed, 6000);
            let run = run_recording(config.clone(), 0, &s.recording).unwrap();
            let id = s.phase_identity(&run.identified(), 0.5);
            assert!(id.recall[0] >= 0.85, "seed {seed}: {id:?}");
            assert!(id.keywords_per_unit <= 2.0, "seed {seed}: {id:?}");
            born += run.stats.states_born;
        }
        assert!(born >= 1, "no state was born");
    }

    #[test]
    fn a_motion_first_seen_long_after_the_model_started_gets_a_state_of_its_own() {
        // Unit 2 first appears at 60 s, 40 s after the model started on units 0 and 1. On these
        // seeds the sampler alone leaves it inside the states of units 0 and 1 (recall of its
        // phase 0.21-0.47 without births); with births it is found. Seeds 0-29: mean recall of
        // the phase 0.94 with births, 0.83 without; births find it on 5 of the 6 seeds where
        // the sampler alone gets under 0.5 (seed 22 stays at 0.07: two of its letters are
        // born, but no keyword spells them in that phase).
        let with = Arc::new(Config::default());
        let mut without = Config::default();
        without.window.birth_s = 0.0;
        let without = Arc::new(without);
        let (mut sum_with, mut sum_without) = (0.0, 0.0);
        for seed in [3, 17, 27] {
            let s = Synthetic::generate(&SynthSpec::returning(seed, 0.0));
            let recall = |config: &Arc<Config>| {
                let run = run_recording(config.clone(), 0, &s.recording).unwrap();
                let events = run.identified();
                (s.phase_identity(&events, 0.5).recall[1], run.stats)
            };
            let (r, stats) = recall(&with);
            assert!(r >= 0.9, "seed {seed}: recall {r} of the new unit's phase");
            assert!(stats.states_born >= 1, "seed {seed}: {stats:?}");
            sum_with += r;
            sum_without += recall(&without).0;
        }
        assert!(
            sum_without < sum_with - 1.0,
            "without births {sum_without} vs {sum_with}"
        );
    }

    #[test]
    fn after_a_refit_every_frame_counts_once_in_memory_or_window() {
        // The refit's live model remembers the frames before the row it feeds again, and the
        // window holds (or memory took over) those fed again: with memory that never decays,
        // memory mass + window frames = frames received, right after the refit and later.
        let mut config = Config::default();
        config.window.refit_at_s = vec![40.0];
        config.window.memory_half_life_s = f64::INFINITY;
        let s = synthetic(3, 4800);
        let mut model = StreamModel::new(Arc::new(config), 0, s.recording.n_dims, None)
            .unwrap()
            .with_refit(crate::offline::live_model::LiveModel::refit);
        let rate = model.config.keywords.frame_rate_hz;
        let refit_at = (40.0 * rate) as usize;
        let mut checked = 0;
        for t in 0..4800 {
            feed(&mut model, &s.recording, t..t + 1);
            if t + 1 < refit_at || !(t + 1 - refit_at).is_multiple_of(200) {
                continue;
            }
            assert_eq!(model.stats.refits, 1, "frame {t}");
            let (Some(m), Some(w)) = (&model.model, &model.window) else {
                panic!("no model at frame {t}");
            };
            let remembered = m.memory().expect("memory").total_mass();
            let counted = remembered + w.len() as f64;
            assert!(
                (counted - (t + 1) as f64).abs() < 1e-6,
                "frame {t}: {remembered} remembered + {} in the window",
                w.len()
            );
            checked += 1;
        }
        assert!(checked >= 10);
    }

    #[test]
    fn a_refit_keeps_the_ids_its_units_had_before_it() {
        // Units 0 and 1 for 60 s, unit 2 for 60 s, 0 and 1 again: the stream refits at 90 s on
        // all it has had, and the units coming back are still reported under their first ids
        // (each seed), with few ids per unit on average (seeds 0-4: 1.47 measured; over seeds
        // 0-9 it spreads from 1.0 to 2.3, so one seed's count is no test).
        let mut config = Config::default();
        config.window.refit_at_s = vec![90.0];
        let config = Arc::new(config);
        let mut ids_per_unit = 0.0;
        for seed in 0..5 {
            let s = Synthetic::generate(&SynthSpec::returning(seed, 0.0));
            let refit = crate::offline::live_model::LiveModel::refit;
            let run =
                run_recording_from(config.clone(), 0, &s.recording, None, Some(refit)).unwrap();
            assert_eq!(run.stats.refits, 1, "seed {seed}");
            let events = run.identified();
            let id = s.phase_identity(&events, 0.5);
            assert!(id.returning > 0, "seed {seed}: {id:?}");
            assert!(id.returning_with_first_id >= 0.9, "seed {seed}: {id:?}");
            assert!(id.recall.iter().all(|&r| r >= 0.8), "seed {seed}: {id:?}");
            ids_per_unit += id.keywords_per_unit / 5.0;
        }
        assert!(ids_per_unit <= 1.6, "{ids_per_unit} keyword ids per unit");
    }

    /// Feeds `rows` of `rec` to a stage from [`factory`] that continues from `saved`.
    fn resumed_tail(
        config: &Arc<Config>,
        rec: &crate::frame::Recording,
        saved: &str,
        rows: std::ops::Range<usize>,
    ) -> Vec<Occurrence> {
        let refit = Some(crate::offline::live_model::LiveModel::refit as BatchFit);
        let make = factory(config.clone(), None, None, refit);
        let value: serde_json::Value = serde_json::from_str(saved).unwrap();
        let mut stage = make(0, rec.n_dims, Some(value)).unwrap();
        feed(stage.as_mut(), rec, rows)
    }

    #[test]
    fn a_stream_resumed_from_its_checkpoint_reports_exactly_what_the_unbroken_stream_reports() {
        // A daemon killed after a checkpoint continues from it with the frames after it: the
        // stream must report the same occurrences (ids, spans, letters, deciding frames, times)
        // as if it had never stopped, wherever the checkpoint fell: while the projection's
        // frames are buffered, before the model's first sweep, mid-tick, between and after
        // refits, with a letter open. With Gaussian states and with autoregressive ones (whose
        // window keeps the frames before its first).
        let mut config = Config::default();
        config.window.refit_at_s = vec![30.0, 60.0];
        resumes_exactly(config.clone());
        config.model.emission = crate::config::EmissionKind::Ar;
        config.model.ar_lags = 2;
        resumes_exactly(config);
    }

    fn resumes_exactly(config: Config) {
        let config = Arc::new(config);
        // Units performed 2-4 times back to back, so bouts open and close across the cuts.
        let s = Synthetic::generate(&SynthSpec {
            seed: 5,
            n_frames: 6000,
            repetitions: [2, 4],
            ..SynthSpec::default()
        });
        let rec = &s.recording;
        let n = rec.n_frames();
        let mut model = StreamModel::new(config.clone(), 0, rec.n_dims, None)
            .unwrap()
            .with_refit(crate::offline::live_model::LiveModel::refit);
        let frames = config.window_frames();
        let mut cuts = vec![
            frames.fit / 2,
            frames.fit + 1,
            frames.fit + frames.tick / 2,
            1800 - 1,
            1800 + 7,
            2500,
            3600 + 1,
            5000,
        ];
        cuts.retain(|&k| k < n);
        let (mut events, mut saved, mut at) = (Vec::new(), Vec::new(), 0);
        for &k in &cuts {
            events.extend(feed(&mut model, rec, at..k));
            at = k;
            let cp = model.checkpoint().expect("a checkpoint");
            saved.push((k, events.len(), serde_json::to_string(&cp).unwrap()));
        }
        events.extend(feed(&mut model, rec, at..n));
        assert_eq!(model.stats.refits, 2);
        assert!(events.len() >= 20, "{} events", events.len());
        let bouts = events
            .iter()
            .filter(|e| e.kind == EventKind::BoutEnded)
            .count();
        assert!(bouts >= 3, "{bouts} bouts ended");
        let lags = config.model.lags();
        assert_eq!(model.window.as_ref().unwrap().history(), lags);
        for (k, before, json) in &saved {
            let tail = resumed_tail(&config, rec, json, *k..n);
            assert_eq!(tail.len(), events.len() - before, "resumed at frame {k}");
            for (i, (a, b)) in tail.iter().zip(&events[*before..]).enumerate() {
                assert_eq!(a, b, "resumed at frame {k}: event {i} after the cut");
            }
        }
    }

    /// An edit of a checkpoint's JSON.
    type Edit = fn(&mut serde_json::Value);

    #[test]
    fn a_corrupted_stream_checkpoint_is_refused_with_the_part_it_names() {
        // Each edit a hostile or damaged checkpoint file may carry is refused by the factory
        // with an error naming it, before a frame meets it (a window sized from the file, not
        // the config, would be allocated before anything else could object).
        let mut config = Config::default();
        config.window.refit_at_s = vec![30.0, 60.0];
        let config = Arc::new(config);
        let s = synthetic(2, 1500);
        let n = s.recording.n_dims;
        let mut model = StreamModel::new(config.clone(), 0, n, None)
            .unwrap()
            .with_refit(crate::offline::live_model::LiveModel::refit);
        feed(&mut model, &s.recording, 0..1500);
        let saved = model.checkpoint().unwrap();
        let refit = Some(crate::offline::live_model::LiveModel::refit as BatchFit);
        let make = factory(config.clone(), None, None, refit);
        assert!(make(0, n, Some(saved.clone())).is_ok());
        let refused = |edit: &dyn Fn(&mut serde_json::Value)| {
            let mut bad = saved.clone();
            edit(&mut bad["resume"]);
            match make(0, n, Some(bad)) {
                Ok(_) => panic!("a corrupted checkpoint was restored"),
                Err(e) => e.to_string(),
            }
        };
        let cases: [(&str, Edit); 8] = [
            ("a window of 1000000000000 frames", |v| {
                v["window"]["capacity"] = 1_000_000_000_000u64.into()
            }),
            ("unequal lengths", |v| {
                v["window"]["sequences"].as_array_mut().unwrap().pop();
            }),
            ("settled to frame", |v| {
                v["window"]["settled_to"] = u64::MAX.into()
            }),
            ("labels not of one sequence", |v| {
                v["labels"][0][3] = 1000.into()
            }),
            ("frames since the last tick", |v| {
                v["since_tick"] = 1_000_000.into()
            }),
            ("kept for refits is NaN", |v| {
                v["refit"]["value_bits"][0] = f32::NAN.to_bits().into()
            }),
            ("refits due at frames", |v| {
                v["refit"]["due_at"] = serde_json::json!([5])
            }),
            ("listed twice", |v| {
                let symbols = v["chunker"]["resume"]["symbols"].as_array_mut().unwrap();
                let first = symbols[0].clone();
                symbols.push(first);
            }),
        ];
        for (what, edit) in cases {
            let msg = refused(&edit);
            assert!(msg.contains(what), "{what}: {msg}");
        }
    }
}
