//! The sliding window over one stream's reduced frames (docs/architecture.md, "The pipeline").
//!
//! Holds at most W frames (T x k row-major, contiguous so a sweep sees one `&[f64]`), their
//! labels, sequence numbers and capture times. Frames are numbered by arrival (`index`, from 0);
//! labels of frames more than `settle_frames` behind the newest are *settled*, each exactly once,
//! and only settled frames are ever evicted (so W must exceed `settle_frames`).
//!
//! For autoregressive states of lag order r the window also keeps the r frames evicted last
//! (its *history*, values only) just before its first frame, so the frames' inputs
//! ([`Window::inputs`]) are contiguous and the first window frame is explained from the frames
//! before it. Gaussian states (r = 0) keep none.

use crate::frame::{FrameIndex, frame_index, row};

/// One settled frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Settled {
    /// Arrival index within the stream.
    pub index: FrameIndex,
    /// The publisher's sequence number.
    pub sequence: FrameIndex,
    /// Capture time, ns.
    pub capture_ns: u64,
    /// The frame's final label.
    pub label: u32,
}

/// The sliding window (serialised whole in a daemon checkpoint: [`Window::check`] after reading).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Window {
    capacity: usize,
    n_dims: usize,
    /// r, the history frames kept before the first frame once there are that many.
    #[serde(default)]
    lags: usize,
    /// History frames kept now (r once r frames were evicted, fewer before).
    #[serde(default)]
    history: usize,
    /// The history's values, then the window's frames.
    data: Vec<f64>,
    labels: Vec<u32>,
    sequences: Vec<FrameIndex>,
    capture_ns: Vec<u64>,
    /// Arrival index of the window's first frame.
    first: FrameIndex,
    /// Arrival index of the first unsettled frame.
    settled_to: FrameIndex,
}

impl Window {
    /// An empty window of `capacity` (W) frames of `n_dims` (k) values.
    pub fn new(capacity: usize, n_dims: usize) -> Self {
        Self::with_lags(capacity, n_dims, 0)
    }

    /// An empty window that keeps `lags` frames of history before its first frame.
    pub fn with_lags(capacity: usize, n_dims: usize, lags: usize) -> Self {
        assert!(capacity >= 1 && n_dims >= 1, "window of 0 frames or dims");
        // Room for a tick's worth of frames beyond W before eviction, without reallocating.
        let room = capacity + capacity / 2 + 1 + lags;
        Self {
            capacity,
            n_dims,
            lags,
            history: 0,
            data: Vec::with_capacity(room * n_dims),
            labels: Vec::with_capacity(room),
            sequences: Vec::with_capacity(room),
            capture_ns: Vec::with_capacity(room),
            first: 0,
            settled_to: 0,
        }
    }

    /// Checks a window read from a checkpoint: W = `capacity` frames of `n_dims` values with
    /// `lags` frames of history, every per-frame vector of one length, settled frames within it,
    /// and reserves the room [`Window::new`] does (so pushing allocates nothing).
    pub fn check(mut self, capacity: usize, n_dims: usize, lags: usize) -> Result<Self, String> {
        let t = self.labels.len();
        if self.capacity != capacity || self.n_dims != n_dims || self.lags != lags {
            return Err(format!(
                "a window of {} frames of {} values with {} lags (the config and projection give {capacity} of {n_dims} with {lags})",
                self.capacity, self.n_dims, self.lags
            ));
        }
        if self.history > self.lags {
            return Err(format!(
                "{} history frames for {} lags",
                self.history, self.lags
            ));
        }
        let h = self.history;
        if self.data.len() != (h + t) * n_dims
            || self.sequences.len() != t
            || self.capture_ns.len() != t
        {
            return Err(format!("window vectors of unequal lengths for {t} frames"));
        }
        if !self.data.iter().all(|v| v.is_finite()) {
            return Err("a window value is not finite".into());
        }
        if self.settled_to < self.first || self.settled_to > self.n_pushed() {
            return Err(format!(
                "settled to frame {} outside the window's {}..{}",
                self.settled_to,
                self.first,
                self.n_pushed()
            ));
        }
        let room = self.capacity + self.capacity / 2 + 1;
        self.data
            .reserve((room + self.lags).saturating_sub(t + h) * n_dims);
        self.labels.reserve(room.saturating_sub(t));
        self.sequences.reserve(room.saturating_sub(t));
        self.capture_ns.reserve(room.saturating_sub(t));
        Ok(self)
    }

    /// Frames in the window.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// k.
    pub fn n_dims(&self) -> usize {
        self.n_dims
    }

    /// Frames ever pushed.
    pub fn n_pushed(&self) -> FrameIndex {
        self.first + frame_index(self.len())
    }

    /// Appends a reduced frame with an initial label (e.g. the previous frame's).
    pub fn push(&mut self, y: &[f64], label: u32, sequence: FrameIndex, capture_ns: u64) {
        debug_assert_eq!(y.len(), self.n_dims);
        self.data.extend_from_slice(y);
        self.labels.push(label);
        self.sequences.push(sequence);
        self.capture_ns.push(capture_ns);
    }

    /// Drops the oldest frames beyond W, but never an unsettled one.
    pub fn evict(&mut self) {
        self.evict_with(|_, _| {});
    }

    /// [`evict`](Self::evict), handing each dropped frame's input (the r frames before it and
    /// the frame, (r + 1) k values) and its label to `f` first, oldest first (the rolling
    /// posterior's memory takes them). A frame with fewer than r frames before it (one of the
    /// stream's first r) is dropped without: like a recording's first r frames, it was
    /// conditioned on, not explained.
    pub fn evict_with(&mut self, mut f: impl FnMut(&[f64], u32)) {
        let over = self.len().saturating_sub(self.capacity);
        let settled_in_window = row(self.settled_to - self.first);
        let n = over.min(settled_in_window);
        if n > 0 {
            let (k, r, h) = (self.n_dims, self.lags, self.history);
            for (i, &z) in self.labels.iter().take(n).enumerate() {
                // Frame i of the window is stored frame h + i; its input starts r frames before.
                if h + i >= r {
                    f(&self.data[(h + i - r) * k..(h + i + 1) * k], z);
                }
            }
            // The newest r of the history and the dropped frames stay as history.
            let keep = r.min(h + n);
            self.data.drain(..(h + n - keep) * k);
            self.history = keep;
            self.labels.drain(..n);
            self.sequences.drain(..n);
            self.capture_ns.drain(..n);
            self.first += frame_index(n);
        }
    }

    /// The window's frames whose sequence numbers are in [start, end) (row-major; the part of
    /// that span still in the window).
    pub fn frames_of(&self, start: FrameIndex, end: FrameIndex) -> &[f64] {
        let a = self.sequences.partition_point(|&s| s < start);
        let b = self.sequences.partition_point(|&s| s < end).max(a);
        &self.data()[a * self.n_dims..b * self.n_dims]
    }

    /// The window's frames, T x k row-major.
    pub fn data(&self) -> &[f64] {
        &self.data[self.history * self.n_dims..]
    }

    /// The history frames then the window's ([`history`](Self::history) + T frames): what a
    /// sweep with autoregressive states runs over, the history conditioned on.
    pub fn inputs(&self) -> &[f64] {
        &self.data
    }

    /// History frames kept before the first frame now (at most r).
    pub fn history(&self) -> usize {
        self.history
    }

    /// The labels (resampled in place by the sweeps).
    pub fn labels(&self) -> &[u32] {
        &self.labels
    }

    /// The labels, mutable.
    pub fn labels_mut(&mut self) -> &mut [u32] {
        &mut self.labels
    }

    /// The newest label, if any.
    pub fn last_label(&self) -> Option<u32> {
        self.labels.last().copied()
    }

    /// Sequence number of the newest frame.
    pub fn last_sequence(&self) -> Option<FrameIndex> {
        self.sequences.last().copied()
    }

    /// Capture time of the newest frame.
    pub fn last_capture_ns(&self) -> Option<u64> {
        self.capture_ns.last().copied()
    }

    /// Hands every not yet settled frame at least `settle_frames` behind the newest to `f`,
    /// oldest first, each exactly once over the window's life. `settle_frames = 0` settles all.
    pub fn settle(&mut self, settle_frames: usize, mut f: impl FnMut(Settled)) {
        let upto = self.n_pushed().saturating_sub(frame_index(settle_frames));
        while self.settled_to < upto {
            let i = row(self.settled_to - self.first);
            f(Settled {
                index: self.settled_to,
                sequence: self.sequences[i],
                capture_ns: self.capture_ns[i],
                label: self.labels[i],
            });
            self.settled_to += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_frame_settles_once_in_order_and_only_settled_frames_are_evicted() {
        let mut w = Window::new(10, 2);
        let mut settled = Vec::new();
        for t in 0..50u64 {
            w.push(&[t as f64, -(t as f64)], (t % 3) as u32, 100 + t, 1000 * t);
            if t % 4 == 3 {
                w.settle(6, |s| settled.push(s));
                w.evict();
                assert!(w.len() <= 10 + 4, "bounded");
                assert_eq!(w.data().len(), w.len() * 2);
                // The newest 6 are never settled yet, so still in the window.
                assert!(w.len() as u64 >= 6.min(t + 1));
            }
        }
        w.settle(0, |s| settled.push(s));
        let idx: Vec<u64> = settled.iter().map(|s| s.index).collect();
        assert_eq!(idx, (0..50).collect::<Vec<_>>());
        assert!(
            settled
                .iter()
                .all(|s| s.sequence == 100 + s.index && s.label == (s.index % 3) as u32)
        );
        // The window's first row is the oldest kept frame.
        w.evict();
        assert_eq!(w.len(), 10);
        assert_eq!(w.data()[0], 40.0);
    }

    #[test]
    fn a_window_with_lags_keeps_the_frames_before_its_first_and_evicts_inputs() {
        // Frames t = 0, 1, … of one value t; W = 4, r = 2.
        let mut w = Window::with_lags(4, 1, 2);
        let mut evicted = Vec::new();
        for t in 0..12u64 {
            w.push(&[t as f64], t as u32, t, t);
            if t % 3 == 2 {
                w.settle(1, |_| {});
                w.evict_with(|u, z| evicted.push((u.to_vec(), z)));
                assert_eq!(w.inputs().len(), (w.history() + w.len()));
                let first = w.data()[0];
                // The history is the frames just before the first.
                let h = w.history();
                let want: Vec<f64> = (0..h).map(|i| first - (h - i) as f64).collect();
                assert_eq!(&w.inputs()[..h], &want[..]);
            }
        }
        // Frames 0 and 1 had no two frames before them: dropped without an input.
        assert_eq!(evicted[0], (vec![0.0, 1.0, 2.0], 2));
        for (u, z) in &evicted {
            let t = f64::from(*z);
            assert_eq!(u, &vec![t - 2.0, t - 1.0, t]);
        }
        assert_eq!(w.history(), 2);
        // A checkpoint's window round-trips and is checked against the lags.
        let json = serde_json::to_string(&w).unwrap();
        let back: Window = serde_json::from_str(&json).unwrap();
        assert_eq!(back.clone().check(4, 1, 2).unwrap(), w);
        assert!(back.clone().check(4, 1, 1).unwrap_err().contains("lags"));
        let mut bad: serde_json::Value = serde_json::from_str(&json).unwrap();
        bad["history"] = 3.into();
        let bad: Window = serde_json::from_value(bad).unwrap();
        assert!(bad.check(4, 1, 2).unwrap_err().contains("history"));
    }

    #[test]
    fn unsettled_frames_stay_even_beyond_capacity() {
        let mut w = Window::new(3, 1);
        for t in 0..8u64 {
            w.push(&[t as f64], 0, t, t);
        }
        w.settle(6, |_| {});
        w.evict();
        // 2 settled, 6 unsettled: only the 2 settled may go, leaving 6 > W.
        assert_eq!(w.len(), 6);
        assert_eq!(w.data()[0], 2.0);
    }
}
