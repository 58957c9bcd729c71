//! Symmetric 8-bit weights with one f32 scale per column (the pose blend shapes' int8 storage).
//!
//! A matrix `W` `[rows, cols]` is held as `q` (`i8`, row-major, in `-127..=127`) and `scale`
//! (`cols` finite positive f32 values): `W[r][c] = q[r][c] * scale[c]`, the product rounded to
//! f32. Every kernel dequantizes that way, in registers, and accumulates in f32, so a widened
//! copy ([`Int8Weights::get`]) has the same bits as what the kernels multiply with. The scale is
//! per output coordinate (column) because the pose blend shapes' magnitude varies by vertex far
//! more than by pose-feature row (measured alternatives: docs/KERNELS.md, *int8 pose blend
//! shapes*).

use crate::error::{Error, Result};

/// The largest magnitude of a quantized value (symmetric: -127..=127, -128 unused).
pub const INT8_MAX_Q: i8 = 127;

/// An int8 matrix with one scale per column; see the module docs.
#[derive(Clone, Debug, PartialEq)]
pub struct Int8Weights {
    values: Vec<i8>,
    scales: Vec<f32>,
}

impl Int8Weights {
    /// Quantizes `w` (row-major `[w.len() / cols, cols]`): per column `scale = max |w| / 127`
    /// (1.0 for a column of zeros or one whose scale would underflow to zero), `q = round(w /
    /// scale)` to nearest, ties away from zero, clamped to `-127..=127`.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when `cols` is zero or does not divide `w.len()`, or a value is
    /// not finite.
    pub fn quantize(w: &[f32], cols: usize) -> Result<Int8Weights> {
        if cols == 0 || !w.len().is_multiple_of(cols) {
            return Err(Error::InvalidArgument(format!(
                "int8 quantization: {} values are not rows of {cols} columns",
                w.len()
            )));
        }
        if let Some(i) = w.iter().position(|v| !v.is_finite()) {
            return Err(Error::InvalidArgument(format!(
                "int8 quantization: value {i} is {} (not finite)",
                w[i]
            )));
        }
        let mut max = vec![0.0f32; cols];
        for row in w.chunks_exact(cols) {
            for (m, v) in max.iter_mut().zip(row) {
                *m = m.max(v.abs());
            }
        }
        let scales: Vec<f32> = max
            .iter()
            .map(|&m| {
                let s = m / f32::from(INT8_MAX_Q);
                if s > 0.0 && s.is_normal() {
                    s
                } else {
                    1.0
                }
            })
            .collect();
        let q = f32::from(INT8_MAX_Q);
        let values = w
            .chunks_exact(cols)
            .flat_map(|row| {
                row.iter().zip(&scales).map(|(v, s)| (v / s).round().clamp(-q, q) as i8)
            })
            .collect();
        Ok(Int8Weights { values, scales })
    }

    /// Takes stored parts as they are, after checking them: `scales` non-empty, dividing
    /// `values` into whole rows, every scale finite and positive, no value `-128`.
    ///
    /// # Errors
    /// [`Error::Tensor`] naming `name` (or `{name}` scales) and the problem.
    pub fn from_parts(name: &str, values: Vec<i8>, scales: Vec<f32>) -> Result<Int8Weights> {
        if scales.is_empty() || !values.len().is_multiple_of(scales.len()) {
            return Err(Error::tensor(
                name,
                format!("{} int8 values are not rows of {} scales", values.len(), scales.len()),
            ));
        }
        if let Some(c) = scales.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(Error::tensor(
                name,
                format!("scale of column {c} is {}, expected finite and positive", scales[c]),
            ));
        }
        if let Some(i) = values.iter().position(|&v| v == i8::MIN) {
            return Err(Error::tensor(
                name,
                format!("int8 value {i} is -128, outside the symmetric range -127..=127"),
            ));
        }
        Ok(Int8Weights { values, scales })
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        self.values.len()
    }
    /// True when there are no values.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }
    /// Number of columns (one scale each).
    pub fn cols(&self) -> usize {
        self.scales.len()
    }
    /// The quantized values, row-major.
    pub fn values(&self) -> &[i8] {
        &self.values
    }
    /// The per-column scales.
    pub fn scales(&self) -> &[f32] {
        &self.scales
    }
    /// Value `i` dequantized: `q[i] * scale[i mod cols]` rounded to f32.
    #[inline]
    pub fn get(&self, i: usize) -> f32 {
        f32::from(self.values[i]) * self.scales[i % self.scales.len()]
    }
    /// Bytes held: one per value plus four per scale.
    pub fn size_bytes(&self) -> usize {
        self.values.len() + 4 * self.scales.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantize_round_trips_within_half_a_step() {
        let cols = 5;
        let w: Vec<f32> =
            (0..35).map(|i| ((i * 37 % 23) as f32 - 11.0) * 0.01 * (1 + i % cols) as f32).collect();
        let q = Int8Weights::quantize(&w, cols).unwrap();
        assert_eq!(q.cols(), cols);
        for (i, &v) in w.iter().enumerate() {
            let s = q.scales()[i % cols];
            assert!((q.get(i) - v).abs() <= 0.5 * s * (1.0 + 1e-6), "{i}: {} vs {v}", q.get(i));
        }
        // The largest magnitude of each column maps to +-127 exactly.
        for c in 0..cols {
            assert!((0..7).any(|r| q.values()[r * cols + c].unsigned_abs() == 127));
        }
    }

    #[test]
    fn zero_columns_get_a_positive_scale_and_bad_input_is_refused() {
        let q = Int8Weights::quantize(&[0.0, 1.0, 0.0, -2.0], 2).unwrap();
        assert_eq!(q.scales()[0], 1.0);
        assert_eq!((q.values()[0], q.values()[2], q.values()[3]), (0, 0, -127));
        assert!((63..=64).contains(&q.values()[1]));
        assert!(Int8Weights::quantize(&[1.0; 5], 2).is_err());
        assert!(Int8Weights::quantize(&[1.0; 4], 0).is_err());
        assert!(Int8Weights::quantize(&[f32::NAN; 4], 2).is_err());
        for bad in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            let e = Int8Weights::from_parts("pose_dirs", vec![1; 4], vec![1.0, bad]).unwrap_err();
            assert!(e.to_string().contains("column 1"), "{e}");
        }
        assert!(Int8Weights::from_parts("p", vec![1; 5], vec![1.0, 1.0]).is_err());
        assert!(Int8Weights::from_parts("p", vec![-128, 0], vec![1.0, 1.0]).is_err());
    }
}
