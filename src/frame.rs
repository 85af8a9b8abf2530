//! A recording: a T x D matrix of frames (row-major f64) with its source. Files become
//! recordings in [`crate::formats`] (CSV, BVH, CMU ASF/AMC; `Recording::read`). Also the type
//! of a frame's index, [`FrameIndex`], which every module above this one uses.

use std::path::PathBuf;

/// The index of a frame, and the one type of every frame index and sequence number in the
/// crate: a row of a recording (from 0) in the batch pipeline, the publisher's sequence number
/// in a live stream and on the wire (`Frame`, `UnitMotionEvent`). A span's end is one past its
/// last frame, so `end - start` is its length in frames, of the same type.
pub type FrameIndex = u64;

/// The most channels (values per frame) a recording may have, after feature extraction. The
/// reduction's covariance is D x D and its SVD costs O(D³): at 1024 channels a fit takes a few
/// seconds, at 2000 about 20 s and at 9000 far longer; real motion capture has at most a few
/// hundred (a 60-joint skeleton as quaternions: 240).
pub const MAX_CHANNELS: usize = 1024;

/// The most joints a BVH hierarchy or ASF skeleton may declare (each joint a few channels at
/// most; real skeletons have under a hundred).
pub const MAX_JOINTS: usize = 1024;

/// The deepest a BVH hierarchy may nest its joints (a human chain, hips to fingertip, is under
/// 30 deep).
pub const MAX_DEPTH: usize = 256;

/// The slowest frame rate accepted anywhere, in Hz (a file's, `--rate`, `--file-rate`,
/// `keywords.frame_rate_hz`): a frame every 1000 s. Bounding the rate bounds every duration made
/// from it (a frame's period, a replay's schedule).
pub const MIN_RATE_HZ: f64 = 1e-3;

/// The fastest frame rate accepted anywhere, in Hz (a BVH `Frame Time` of 10 µs).
pub const MAX_RATE_HZ: f64 = 1e5;

/// True if `rate_hz` is a frame rate in [[`MIN_RATE_HZ`], [`MAX_RATE_HZ`]] (NaN is not).
pub fn rate_in_range(rate_hz: f64) -> bool {
    (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&rate_hz)
}

/// Frame `t` as the index of its row in a slice that starts at frame 0 (a recording's labels,
/// a window's buffers counted from its first frame). The one place a frame index becomes a
/// slice index: such a slice is in memory, so its rows fit in `usize`.
pub fn row(t: FrameIndex) -> usize {
    debug_assert!(usize::try_from(t).is_ok(), "frame {t} beyond usize");
    t as usize
}

/// Row `i` of a frame slice (or a count of frames, such as a slice's length) as a
/// [`FrameIndex`].
pub fn frame_index(i: usize) -> FrameIndex {
    // usize is at most 64 bits on every target Rust supports.
    i as FrameIndex
}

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
