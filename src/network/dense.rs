//! Dense (fully connected) layer: `y = act(W x + b)`.

use super::activation::Activation;
use crate::error::{check_finite, Error, Result};
use crate::kernels::{Kernels, PackedGates, Weights};

/// A dense layer with weight `[outputs, inputs]` (row-major, f32 or 16-bit), optional bias and an
/// activation.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    inputs: usize,
    outputs: usize,
    weight: Weights,
    bias: Option<Vec<f32>>,
    activation: Activation,
    /// `W^T` and the bias packed input-major once at construction (the one-pass product).
    packed: PackedGates,
}

impl Dense {
    /// Checks the sizes (weight `outputs * inputs`, bias `outputs`) and that the bias is finite.
    pub fn new(
        inputs: usize,
        outputs: usize,
        weight: Weights,
        bias: Option<Vec<f32>>,
        activation: Activation,
    ) -> Result<Dense> {
        if inputs == 0 || outputs == 0 {
            return Err(Error::InvalidArgument(format!(
                "dense layer {inputs} -> {outputs}: widths must be positive"
            )));
        }
        if weight.len() != inputs * outputs {
            return Err(Error::tensor(
                "weight",
                format!(
                    "dense layer {inputs} -> {outputs} needs {} values, got {}",
                    inputs * outputs,
                    weight.len()
                ),
            ));
        }
        if let Some(b) = &bias {
            if b.len() != outputs {
                return Err(Error::tensor(
                    "bias",
                    format!("expected {outputs} values, got {}", b.len()),
                ));
            }
            check_finite("dense bias", b)?;
        }
        let packed = PackedGates::dense(inputs, outputs, &weight, bias.as_deref());
        Ok(Dense { inputs, outputs, weight, bias, activation, packed })
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.inputs
    }
    /// Output width.
    pub fn outputs(&self) -> usize {
        self.outputs
    }
    /// The weight `[outputs, inputs]`.
    pub fn weight(&self) -> &Weights {
        &self.weight
    }
    /// The bias, if any.
    pub fn bias(&self) -> Option<&[f32]> {
        self.bias.as_deref()
    }
    /// The weight and bias packed input-major for [`Kernels::dense_packed`].
    pub fn packed(&self) -> &PackedGates {
        &self.packed
    }
    /// The activation.
    pub fn activation(&self) -> Activation {
        self.activation
    }

    /// `y = act(W x + b)`: one input-major pass over the packed weights
    /// ([`Kernels::dense_packed`]: broadcast `x[j]`, fused multiply-adds across the outputs);
    /// tanh and sigmoid by [`Kernels::tanh`] / [`Kernels::sigmoid`].
    ///
    /// # Panics
    /// If `x` is not `inputs` long or `y` not `outputs` long.
    pub fn forward(&self, kernels: &Kernels, x: &[f32], y: &mut [f32]) {
        kernels.dense_packed(&self.packed, x, y);
        // tanh and sigmoid through the level's vector kernels (libm at scalar; within 1.5e-7
        // of the exact function elsewhere, docs/KERNELS.md): libm's scalar tanh over 60
        // outputs costs more than the whole product.
        match self.activation {
            Activation::Tanh => kernels.tanh(y),
            Activation::Sigmoid => kernels.sigmoid(y),
            a => a.apply(y),
        }
    }

    /// `y = act(W x + b)` on the row-major weight ([`Kernels::gemv`], then the bias, then
    /// [`Activation::apply`], libm): the reference [`Dense::forward`] is tested against.
    ///
    /// # Panics
    /// As [`Dense::forward`].
    pub fn forward_reference(&self, kernels: &Kernels, x: &[f32], y: &mut [f32]) {
        kernels.gemv(&self.weight, self.outputs, self.inputs, x, y);
        if let Some(b) = &self.bias {
            for (v, b) in y.iter_mut().zip(b) {
                *v += b;
            }
        }
        self.activation.apply(y);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dense_computes_w_x_plus_b_then_activation() {
        // W = [[1, 2], [3, -4], [0.5, 0]], b = [0.1, 0.2, -1].
        let w = Weights::F32(vec![1.0, 2.0, 3.0, -4.0, 0.5, 0.0]);
        let d = Dense::new(2, 3, w, Some(vec![0.1, 0.2, -1.0]), Activation::Relu).unwrap();
        let mut y = [0.0f32; 3];
        d.forward(&Kernels::scalar(), &[1.0, 0.5], &mut y);
        for (a, b) in y.iter().zip([2.1f32, 1.2, 0.0]) {
            assert!((a - b).abs() < 1e-6, "{y:?}");
        }
        assert!(Dense::new(2, 3, Weights::F32(vec![0.0; 5]), None, Activation::Linear).is_err());
        assert!(Dense::new(
            2,
            3,
            Weights::F32(vec![0.0; 6]),
            Some(vec![0.0; 2]),
            Activation::Linear
        )
        .is_err());
    }
}
