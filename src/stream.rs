//! The per-stream streaming pipeline a daemon worker runs (DESIGN.md sec. 2-4):
//! reduce (PCA fitted on the stream's first `fit_frames` frames, or loaded) -> sliding window.
//!
//! This is the [`Stage`] the daemon makes for every new stream.

use std::sync::Arc;

use crate::config::Config;
use crate::daemon::{Stage, StageFactory, StageStats};
use crate::ipc::Occurrence;
use crate::ipc::ingest::RingFrame;
use crate::model::window::Window;
use crate::reduce::{Projection, ReduceError};

/// One stream's model state.
pub struct StreamModel {
    config: Arc<Config>,
    stream_id: u32,
    n_values: usize,
    projection: Option<Projection>,
    /// Frames (raw, row-major) buffered until the projection is fitted.
    fit_buf: Vec<f64>,
    fit_meta: Vec<(u64, u64)>,
    window: Option<Window>,
    y: Vec<f64>,
    stats: StageStats,
}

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
        let fit_frames = config.window.fit_frames;
        let mut model = Self {
            config,
            stream_id,
            n_values,
            projection: None,
            fit_buf: Vec::with_capacity(fit_frames * n_values),
            fit_meta: Vec::with_capacity(fit_frames),
            window: None,
            y: Vec::new(),
            stats: StageStats::default(),
        };
        if let Some(p) = projection {
            model.start(p);
        }
        Ok(model)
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
        self.window = Some(Window::new(self.config.window.frames, p.dims_out));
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

    fn add(&mut self, values: &[f64], sequence: u64, capture_ns: u64) -> crate::Result<()> {
        let (Some(p), Some(w)) = (&self.projection, &mut self.window) else {
            unreachable!("add runs after start");
        };
        p.project_into(values, &mut self.y)?;
        let label = w.last_label().unwrap_or(0);
        w.push(&self.y, label, sequence, capture_ns);
        w.evict();
        Ok(())
    }
}

impl Stage for StreamModel {
    fn push(&mut self, frame: &RingFrame, _out: &mut Vec<Occurrence>) -> crate::Result<()> {
        let values = frame.values();
        if values.len() != self.n_values {
            return Err(ReduceError::Width {
                expected: self.n_values,
                found: values.len(),
            }
            .into());
        }
        if self.projection.is_none() {
            self.fit_buf.extend_from_slice(values);
            self.fit_meta.push((frame.sequence, frame.capture_ns));
            if self.fit_meta.len() < self.config.window.fit_frames {
                return Ok(());
            }
            let p = Projection::fit(&[&self.fit_buf], self.n_values, &self.config.reduce)?;
            self.start(p);
            let buf = std::mem::take(&mut self.fit_buf);
            let meta = std::mem::take(&mut self.fit_meta);
            for (row, (seq, ts)) in buf.chunks_exact(self.n_values).zip(meta) {
                self.add(row, seq, ts)?;
            }
            return Ok(());
        }
        self.add(values, frame.sequence, frame.capture_ns)
    }

    fn finish(&mut self, _out: &mut Vec<Occurrence>) -> crate::Result<()> {
        Ok(())
    }

    fn stats(&self) -> StageStats {
        self.stats
    }
}

/// The daemon's stage factory: a [`StreamModel`] per stream, sharing a loaded projection if any.
pub fn factory(config: Arc<Config>, projection: Option<Projection>) -> StageFactory {
    Arc::new(move |id, n_values| {
        Ok(Box::new(StreamModel::new(
            config.clone(),
            id,
            n_values,
            projection.clone(),
        )?) as Box<dyn Stage>)
    })
}
