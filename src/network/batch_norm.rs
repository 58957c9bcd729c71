//! Batch normalization in inference (an affine map per channel) and its folding into a
//! neighbouring dense layer.

use super::activation::Activation;
use super::dense::Dense;
use crate::error::{Error, Result};
use crate::kernels::Weights;

/// Inference batch normalization as `y = scale x + shift` per channel, with
/// `scale = gamma / sqrt(var + eps)`, `shift = beta - mean * scale` (computed in f64).
#[derive(Clone, Debug, PartialEq)]
pub struct BatchNorm {
    scale: Vec<f32>,
    shift: Vec<f32>,
}

impl BatchNorm {
    /// From the four per-channel tensors and epsilon; every value must be finite and
    /// `var + eps > 0`.
    pub fn new(
        gamma: &[f32],
        beta: &[f32],
        mean: &[f32],
        var: &[f32],
        epsilon: f64,
    ) -> Result<BatchNorm> {
        let n = gamma.len();
        if n == 0 {
            return Err(Error::InvalidArgument("batch_norm: no features".into()));
        }
        for (name, t) in [("beta", beta), ("mean", mean), ("var", var)] {
            if t.len() != n {
                return Err(Error::tensor(
                    name,
                    format!("batch_norm of {n} features: got {} values", t.len()),
                ));
            }
        }
        if !epsilon.is_finite() || epsilon < 0.0 {
            return Err(Error::InvalidArgument(format!(
                "batch_norm: epsilon {epsilon} must be a non-negative number"
            )));
        }
        let mut scale = Vec::with_capacity(n);
        let mut shift = Vec::with_capacity(n);
        for i in 0..n {
            let v = var[i] as f64 + epsilon;
            if v.is_nan() || v <= 0.0 || !v.is_finite() {
                return Err(Error::tensor(
                    "var",
                    format!("var + epsilon of feature {i} is {v}, must be positive"),
                ));
            }
            let s = gamma[i] as f64 / v.sqrt();
            let t = beta[i] as f64 - mean[i] as f64 * s;
            if !s.is_finite() || !t.is_finite() {
                return Err(Error::tensor(
                    "gamma",
                    format!("feature {i}: batch_norm parameters are not finite"),
                ));
            }
            scale.push(s as f32);
            shift.push(t as f32);
        }
        Ok(BatchNorm { scale, shift })
    }

    /// Number of channels.
    pub fn features(&self) -> usize {
        self.scale.len()
    }
    /// Per-channel scale.
    pub fn scale(&self) -> &[f32] {
        &self.scale
    }
    /// Per-channel shift.
    pub fn shift(&self) -> &[f32] {
        &self.shift
    }

    /// `y = scale x + shift` for a flat `x` whose length is a multiple of the channel count
    /// (channel `i % features` for value `i`, so `[V, C]` vertex-major data works too).
    ///
    /// # Panics
    /// If `x` and `y` differ in length.
    pub fn forward(&self, x: &[f32], y: &mut [f32]) {
        assert_eq!(x.len(), y.len());
        let f = self.scale.len();
        for (i, (yi, xi)) in y.iter_mut().zip(x).enumerate() {
            let c = i % f;
            *yi = self.scale[c] * xi + self.shift[c];
        }
    }

    /// Folds this batch norm into the dense layer that follows it: `W' = W diag(scale)`,
    /// `b' = b + W shift`. `None` when the widths differ or the dense weights are 16-bit
    /// (folding would round the file's weights a second time; the layer is kept instead).
    pub fn fold_into_next(&self, next: &Dense) -> Option<Dense> {
        let (rows, cols) = (next.outputs(), next.inputs());
        let Weights::F32(w) = next.weight() else { return None };
        if cols != self.features() {
            return None;
        }
        let mut w2 = vec![0.0f32; rows * cols];
        let mut b2 = vec![0.0f32; rows];
        for r in 0..rows {
            let mut acc = next.bias().map_or(0.0, |b| b[r] as f64);
            for c in 0..cols {
                let wrc = w[r * cols + c];
                w2[r * cols + c] = (wrc as f64 * self.scale[c] as f64) as f32;
                acc += wrc as f64 * self.shift[c] as f64;
            }
            b2[r] = acc as f32;
        }
        Dense::new(cols, rows, Weights::F32(w2), Some(b2), next.activation()).ok()
    }

    /// Folds this batch norm into the dense layer before it: `W' = diag(scale) W`,
    /// `b' = scale b + shift`. `None` unless that layer's activation is linear, its width matches
    /// and its weights are f32.
    pub fn fold_into_previous(&self, prev: &Dense) -> Option<Dense> {
        let (rows, cols) = (prev.outputs(), prev.inputs());
        let Weights::F32(w) = prev.weight() else { return None };
        if rows != self.features() || prev.activation() != Activation::Linear {
            return None;
        }
        let mut w2 = vec![0.0f32; rows * cols];
        let mut b2 = vec![0.0f32; rows];
        for r in 0..rows {
            let s = self.scale[r] as f64;
            for c in 0..cols {
                w2[r * cols + c] = (w[r * cols + c] as f64 * s) as f32;
            }
            b2[r] = (prev.bias().map_or(0.0, |b| b[r] as f64) * s + self.shift[r] as f64) as f32;
        }
        Dense::new(cols, rows, Weights::F32(w2), Some(b2), Activation::Linear).ok()
    }
}
