//! A recording: a T x D matrix of frames (row-major f64) with its source. Files become
//! recordings in [`crate::formats`] (CSV, BVH, CMU ASF/AMC; `Recording::read`).

use std::path::PathBuf;

/// One recording: frames x channels, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The file's stem (names outputs such as `<stem>.labels`).
    pub name: String,
    /// Where it came from.
    pub path: PathBuf,
    /// Channels per frame, D.
    pub n_dims: usize,
    /// T x D values, row-major.
    pub values: Vec<f64>,
    /// Channel names from a header row, if any.
    pub channels: Option<Vec<String>>,
    /// Frame rate given by the file itself (CSV carries none).
    pub frame_rate_hz: Option<f64>,
}

impl Recording {
    /// T, the number of frames.
    pub fn n_frames(&self) -> usize {
        self.values.len().checked_div(self.n_dims).unwrap_or(0)
    }

    /// Frame `t` as a slice of D values.
    pub fn frame(&self, t: usize) -> &[f64] {
        &self.values[t * self.n_dims..(t + 1) * self.n_dims]
    }
}
