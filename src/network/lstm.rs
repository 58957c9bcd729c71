//! LSTM layer (one layer of a stack), PyTorch gate order i, f, g, o with one combined bias.

use crate::error::{check_finite, Error, Result};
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
        if inputs == 0 || hidden == 0 {
            return Err(Error::InvalidArgument(format!(
                "lstm layer {inputs} -> {hidden}: widths must be positive"
            )));
        }
        let g = 4 * hidden;
        let check = |name: &str, got: usize, want: usize| -> Result<()> {
            if got == want {
                Ok(())
            } else {
                Err(Error::tensor(
                    name,
                    format!("lstm {inputs} -> {hidden} needs {want} values, got {got}"),
                ))
            }
        };
        check("weight_ih", weight_ih.len(), g * inputs)?;
        check("weight_hh", weight_hh.len(), g * hidden)?;
        check("bias", bias.len(), g)?;
        check_finite("lstm bias", &bias)?;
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
        let (n, g) = (self.hidden, 4 * self.hidden);
        let (gx, rest) = scratch.split_at_mut(g);
        let gh = &mut rest[..g];
        let (h, c) = state.split_at_mut(n);
        kernels.gemv(&self.weight_ih, g, self.inputs, x, gx);
        kernels.gemv(&self.weight_hh, g, n, h, gh);
        kernels.lstm_cell(gx, gh, &self.bias, c, h);
        y.copy_from_slice(h);
    }
}
