//! GRU layer (one layer of a stack) with PyTorch semantics, gate order r, z, n.

use crate::error::Result;
use crate::kernels::{Kernels, PackedGates, Weights};

/// One GRU layer: `weight_ih` `[3H, inputs]`, `weight_hh` `[3H, H]`, `bias_ih`, `bias_hh` `[3H]`;
/// `n = tanh(W_n x + b_in + r (U_n h + b_hn))`, `h' = (1 - z) n + z h`. Keras `reset_after=True`
/// GRUs are the same after reordering their gates (z, r, h) to r, z, n. State `h` (`H`), output `h`.
#[derive(Clone, Debug, PartialEq)]
pub struct Gru {
    inputs: usize,
    hidden: usize,
    weight_ih: Weights,
    weight_hh: Weights,
    bias_ih: Vec<f32>,
    bias_hh: Vec<f32>,
    /// `[W_ih | W_hh]` and the biases packed input-major once at construction (the fused
    /// step; n's recurrent part accumulated apart).
    packed: PackedGates,
}

impl Gru {
    /// Checks the sizes and that the biases are finite.
    pub fn new(
        inputs: usize,
        hidden: usize,
        weight_ih: Weights,
        weight_hh: Weights,
        bias_ih: Vec<f32>,
        bias_hh: Vec<f32>,
    ) -> Result<Gru> {
        let biases: [(&str, &[f32]); 2] = [("bias_ih", &bias_ih), ("bias_hh", &bias_hh)];
        super::check_gate_shapes("gru", 3, inputs, hidden, &weight_ih, &weight_hh, &biases)?;
        let packed = PackedGates::gru(inputs, hidden, &weight_ih, &weight_hh, &bias_ih, &bias_hh);
        Ok(Gru { inputs, hidden, weight_ih, weight_hh, bias_ih, bias_hh, packed })
    }

    /// Input-to-gate weights `[3H, in]` (gate order r, z, n).
    pub fn weight_ih(&self) -> &Weights {
        &self.weight_ih
    }
    /// Hidden-to-gate weights `[3H, H]`.
    pub fn weight_hh(&self) -> &Weights {
        &self.weight_hh
    }
    /// Input-side gate bias `[3H]`.
    pub fn bias_ih(&self) -> &[f32] {
        &self.bias_ih
    }
    /// Hidden-side gate bias `[3H]`.
    pub fn bias_hh(&self) -> &[f32] {
        &self.bias_hh
    }
    /// The gate weights and biases packed input-major for [`Kernels::gru_step`].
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
    /// Recurrent state length: `h`, `H`.
    pub fn state_len(&self) -> usize {
        self.hidden
    }
    /// Scratch length needed by [`Gru::forward`]: the two gate products, `6H`.
    pub fn scratch_len(&self) -> usize {
        6 * self.hidden
    }

    /// One time step: updates `state` (`h`) from input `x` and writes `h` to `y`: one fused
    /// pass over the packed `[W_ih | W_hh]` ([`Kernels::gru_step`]). `scratch` is not used by
    /// this path (kept for [`Gru::forward_reference`] and callers sizing it).
    ///
    /// # Panics
    /// If a slice has the wrong length (`x`: inputs, `state`: H, `scratch`: at least 6H, `y`: H).
    pub fn forward(
        &self,
        kernels: &Kernels,
        x: &[f32],
        state: &mut [f32],
        scratch: &mut [f32],
        y: &mut [f32],
    ) {
        assert!(scratch.len() >= 6 * self.hidden, "gru scratch length");
        kernels.gru_step(&self.packed, x, state, y);
        state.copy_from_slice(y);
    }

    /// The unfused step on the row-major weights (two [`Kernels::gemv`] products, then
    /// [`Kernels::gru_cell`]): the reference the fused step is tested against.
    ///
    /// # Panics
    /// As [`Gru::forward`].
    pub fn forward_reference(
        &self,
        kernels: &Kernels,
        x: &[f32],
        state: &mut [f32],
        scratch: &mut [f32],
        y: &mut [f32],
    ) {
        let (gx, gh) =
            super::gate_products(kernels, &self.weight_ih, &self.weight_hh, 3, x, state, scratch);
        kernels.gru_cell(gx, gh, &self.bias_ih, &self.bias_hh, state);
        y.copy_from_slice(state);
    }
}
