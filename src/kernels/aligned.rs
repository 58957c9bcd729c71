//! A zero-initialised f32 buffer whose first value sits on a 64-byte boundary.
//!
//! Per-vertex signals of 16 channels are one 64-byte cache line per vertex, and the kernels load
//! them a vector at a time: with the buffer on a cache-line boundary every AVX-512 load touches
//! one line (a plain `Vec<f32>` from malloc is only 16-byte aligned, which makes every such load
//! straddle two lines).

use std::ops::{Deref, DerefMut};

/// One cache line of f32 values.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
struct Line([f32; 16]);

/// `len` f32 values, zero-initialised, starting on a 64-byte boundary; derefs to `[f32]`.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct AlignedVec {
    lines: Vec<Line>,
    len: usize,
}

impl AlignedVec {
    /// `len` zeros.
    pub fn zeros(len: usize) -> AlignedVec {
        AlignedVec { lines: vec![Line([0.0; 16]); len.div_ceil(16)], len }
    }
}

impl Deref for AlignedVec {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        // SAFETY: `lines` holds `len.div_ceil(16) * 16 >= len` initialised f32 values laid out
        // contiguously (`Line` is `repr(C)` over `[f32; 16]`, size 64, no padding); the borrow
        // is tied to `self`.
        unsafe { std::slice::from_raw_parts(self.lines.as_ptr() as *const f32, self.len) }
    }
}

impl DerefMut for AlignedVec {
    fn deref_mut(&mut self) -> &mut [f32] {
        // SAFETY: as in `deref`, and the unique borrow of `self` makes the slice unique.
        unsafe { std::slice::from_raw_parts_mut(self.lines.as_mut_ptr() as *mut f32, self.len) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_on_a_cache_line_and_has_its_length() {
        for len in [0, 1, 15, 16, 17, 1000] {
            let mut v = AlignedVec::zeros(len);
            assert_eq!(v.len(), len);
            assert_eq!(v.as_ptr() as usize % 64, 0);
            assert!(v.iter().all(|&x| x == 0.0));
            v.iter_mut().enumerate().for_each(|(i, x)| *x = i as f32);
            assert_eq!(v.last().copied(), len.checked_sub(1).map(|l| l as f32));
        }
    }
}
