//! LSTM layer (one layer of a stack), PyTorch gate order i, f, g, o with one combined bias.

use crate::error::Result;
use crate::kernels::{Kernels, PackedGates, Weights};

/// One LSTM layer: `weight_ih` `[4H, inputs]`, `weight_hh` `[4H, H]`, `bias` `[4H]`
/// (`bias_ih + bias_hh` for PyTorch). Its state is `h` then `c` (`2H` values); its output is `h`.
#[derive(Clone, Debug, PartialEq)]
pub struct Lstm {
    inputs: usize,
    hidden: usize,
    weight_ih: Weights,
    weight_hh: Weights,
    bias: Vec<f32>,
    /// `[W_ih | W_hh]` and the bias packed input-major once at construction (the fused step).
    packed: PackedGates,
}

impl Lstm {
    /// Checks the sizes and that the bias is finite.
    pub fn new(
        inputs: usize,
        hidden: usize,
        weight_ih: Weights,
        weight_hh: Weights,
        bias: Vec<f32>,
    ) -> Result<Lstm> {
        let biases: [(&str, &[f32]); 1] = [("bias", &bias)];
        super::check_gate_shapes("lstm", 4, inputs, hidden, &weight_ih, &weight_hh, &biases)?;
        let packed = PackedGates::lstm(inputs, hidden, &weight_ih, &weight_hh, &bias);
        Ok(Lstm { inputs, hidden, weight_ih, weight_hh, bias, packed })
    }

    /// Input-to-gate weights `[4H, in]` (gate order i, f, g, o).
    pub fn weight_ih(&self) -> &Weights {
        &self.weight_ih
    }
    /// Hidden-to-gate weights `[4H, H]`.
    pub fn weight_hh(&self) -> &Weights {
        &self.weight_hh
    }
    /// Gate bias `[4H]` (input and recurrent biases summed).
    pub fn bias(&self) -> &[f32] {
        &self.bias
    }
    /// The gate weights and bias packed input-major for [`Kernels::lstm_step`].
    pub fn packed(&self) -> &PackedGates {
        &self.packed
    }
    /// Input width.
    pub fn inputs(&self) -> usize {
        self.inputs
    }
    /// Hidden (and output) width H.
    pub fn hidden(&self) -> usize {
        self.hidden
    }
    /// Recurrent state length: `h` and `c`, `2H`.
    pub fn state_len(&self) -> usize {
        2 * self.hidden
    }
    /// Scratch length needed by [`Lstm::forward`]: the two gate products, `8H`.
    pub fn scratch_len(&self) -> usize {
        8 * self.hidden
    }

    /// One time step: updates `state` (`h` then `c`) from input `x` and writes `h` to `y`:
    /// one fused pass over the packed `[W_ih | W_hh]` ([`Kernels::lstm_step`]). `scratch` is
    /// not used by this path (kept for [`Lstm::forward_reference`] and callers sizing it).
    ///
    /// # Panics
    /// If a slice has the wrong length (`x`: inputs, `state`: 2H, `scratch`: at least 8H, `y`: H).
    pub fn forward(
        &self,
        kernels: &Kernels,
        x: &[f32],
        state: &mut [f32],
        scratch: &mut [f32],
        y: &mut [f32],
    ) {
        let n = self.hidden;
        assert!(scratch.len() >= 8 * n, "lstm scratch length");
        let (h, c) = state.split_at_mut(n);
        kernels.lstm_step(&self.packed, x, h, c, y);
        h.copy_from_slice(y);
    }

    /// The unfused step on the row-major weights (two [`Kernels::gemv`] products, then
    /// [`Kernels::lstm_cell`]): the reference the fused step is tested against.
    ///
    /// # Panics
    /// As [`Lstm::forward`].
    pub fn forward_reference(
        &self,
        kernels: &Kernels,
        x: &[f32],
        state: &mut [f32],
        scratch: &mut [f32],
        y: &mut [f32],
    ) {
        let (h, c) = state.split_at_mut(self.hidden);
        let (gx, gh) =
            super::gate_products(kernels, &self.weight_ih, &self.weight_hh, 4, x, h, scratch);
        kernels.lstm_cell(gx, gh, &self.bias, c, h);
        y.copy_from_slice(h);
    }
}
