//! The sliding window over one stream's reduced frames (docs/architecture.md, "The pipeline").
//!
//! Holds at most W frames (T x k row-major, contiguous so a sweep sees one `&[f64]`), their
//! labels, sequence numbers and capture times. Frames are numbered by arrival (`index`, from 0);
//! labels of frames more than `settle_frames` behind the newest are *settled*, each exactly once,
//! and only settled frames are ever evicted (so W must exceed `settle_frames`).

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
        assert!(capacity >= 1 && n_dims >= 1, "window of 0 frames or dims");
        // Room for a tick's worth of frames beyond W before eviction, without reallocating.
        let room = capacity + capacity / 2 + 1;
        Self {
            capacity,
            n_dims,
            data: Vec::with_capacity(room * n_dims),
            labels: Vec::with_capacity(room),
            sequences: Vec::with_capacity(room),
            capture_ns: Vec::with_capacity(room),
            first: 0,
            settled_to: 0,
        }
    }

    /// Checks a window read from a checkpoint: W = `capacity` frames of `n_dims` values, every
    /// per-frame vector of one length, settled frames within it, and reserves the room
    /// [`Window::new`] does (so pushing allocates nothing).
    pub fn check(mut self, capacity: usize, n_dims: usize) -> Result<Self, String> {
        let t = self.labels.len();
        if self.capacity != capacity || self.n_dims != n_dims {
            return Err(format!(
                "a window of {} frames of {} values (the config and projection give {capacity} of {n_dims})",
                self.capacity, self.n_dims
            ));
        }
        if self.data.len() != t * n_dims || self.sequences.len() != t || self.capture_ns.len() != t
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
        self.data.reserve(room.saturating_sub(t) * n_dims);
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

    /// [`evict`](Self::evict), handing each dropped frame and its label to `f` first, oldest
    /// first (the rolling posterior's memory takes them).
    pub fn evict_with(&mut self, mut f: impl FnMut(&[f64], u32)) {
        let over = self.len().saturating_sub(self.capacity);
        let settled_in_window = row(self.settled_to - self.first);
        let n = over.min(settled_in_window);
        if n > 0 {
            for (y, &z) in self
                .data
                .chunks_exact(self.n_dims)
                .zip(&self.labels)
                .take(n)
            {
                f(y, z);
            }
            self.data.drain(..n * self.n_dims);
            self.labels.drain(..n);
            self.sequences.drain(..n);
            self.capture_ns.drain(..n);
            self.first += frame_index(n);
        }
    }

    /// The window's frames, T x k row-major.
    pub fn data(&self) -> &[f64] {
        &self.data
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
