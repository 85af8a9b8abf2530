//! f64 buffers aligned to 64 bytes (one cache line, one AVX-512 vector), so the kernels'
//! vector loads of padded state rows never straddle two cache lines (`Vec<f64>` is only
//! 16-byte aligned by the allocator, which made every second 64-byte load a split load).

use std::ops::{Deref, DerefMut};

#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[repr(C, align(64))]
struct Line([f64; 8]);

/// A zero-initialised, resizable f64 buffer whose start is 64-byte aligned.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AlignedVec {
    lines: Vec<Line>,
    len: usize,
}

impl AlignedVec {
    /// `len` zeros.
    pub fn zeros(len: usize) -> Self {
        Self {
            lines: vec![Line::default(); len.div_ceil(8)],
            len,
        }
    }

    /// Grows or shrinks to `len`; new entries are zero. Reallocates only when growing past the
    /// capacity.
    pub fn resize(&mut self, len: usize) {
        self.lines.resize(len.div_ceil(8), Line::default());
        if len > self.len {
            let old = self.len;
            self.len = len;
            self[old..].fill(0.0);
        } else {
            self.len = len;
        }
    }
}

impl Deref for AlignedVec {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        // SAFETY: `Line` is repr(C) over [f64; 8] with no padding (size 64 = 8 x 8), so the
        // lines are `8 * lines.len() >= len` contiguous, initialised f64 values.
        unsafe { std::slice::from_raw_parts(self.lines.as_ptr() as *const f64, self.len) }
    }
}

impl DerefMut for AlignedVec {
    fn deref_mut(&mut self) -> &mut [f64] {
        // SAFETY: as in `deref`, with unique access through `&mut self`.
        unsafe { std::slice::from_raw_parts_mut(self.lines.as_mut_ptr() as *mut f64, self.len) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aligned_zeroed_and_resizable() {
        let mut v = AlignedVec::zeros(13);
        assert_eq!(v.len(), 13);
        assert_eq!(v.as_ptr() as usize % 64, 0);
        v[12] = 3.0;
        v.resize(40);
        assert_eq!((v[12], v[39], v.len()), (3.0, 0.0, 40));
        assert_eq!(v.as_ptr() as usize % 64, 0);
        v.resize(5);
        v.resize(20);
        assert_eq!(v[12], 0.0, "entries past a shrink come back as zero");
    }
}
