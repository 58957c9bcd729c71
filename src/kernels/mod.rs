//! The numeric kernels every stage calls, behind one small interface.
//!
//! [`Kernels`] is chosen once per model (the SIMD level) and passed by reference into the stages.
//! Each method has a plain scalar reference in [`scalar`], which is always compiled and is what the
//! SIMD levels are tested against.

pub mod scalar;

use half::{bf16, f16};

/// Storage of a weight matrix or blend-shape tensor: f32, or 16-bit with f32 accumulation.
#[derive(Clone, Debug, PartialEq)]
pub enum Weights {
    /// 32-bit floats.
    F32(Vec<f32>),
    /// IEEE half precision.
    F16(Vec<f16>),
    /// bfloat16.
    Bf16(Vec<bf16>),
}

impl Weights {
    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            Weights::F32(v) => v.len(),
            Weights::F16(v) => v.len(),
            Weights::Bf16(v) => v.len(),
        }
    }
    /// True when there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The storage's name as in safetensors (`F32`, `F16`, `BF16`).
    pub fn dtype_name(&self) -> &'static str {
        match self {
            Weights::F32(_) => "F32",
            Weights::F16(_) => "F16",
            Weights::Bf16(_) => "BF16",
        }
    }
    /// Value `i` widened to f32.
    #[inline]
    pub fn get(&self, i: usize) -> f32 {
        match self {
            Weights::F32(v) => v[i],
            Weights::F16(v) => v[i].to_f32(),
            Weights::Bf16(v) => v[i].to_f32(),
        }
    }
    /// All values widened to f32.
    pub fn to_f32_vec(&self) -> Vec<f32> {
        (0..self.len()).map(|i| self.get(i)).collect()
    }
}

/// A sparse matrix in compressed-row form (row `r` holds entries `indptr[r]..indptr[r + 1]`).
#[derive(Clone, Debug, PartialEq)]
pub struct Csr {
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// Row starts, `rows + 1` entries, from 0 to `nnz`, non-decreasing.
    pub indptr: Vec<u32>,
    /// Column of each entry, `< cols`.
    pub indices: Vec<u32>,
    /// Value of each entry.
    pub values: Vec<f32>,
}

impl Csr {
    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.values.len()
    }
    /// Entries of row `r` as `(columns, values)`.
    #[inline]
    pub fn row(&self, r: usize) -> (&[u32], &[f32]) {
        let (a, b) = (self.indptr[r] as usize, self.indptr[r + 1] as usize);
        (&self.indices[a..b], &self.values[a..b])
    }
}

/// The instruction-set level the kernels run at.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Isa {
    /// Portable scalar code, the reference.
    Scalar,
    /// x86-64 AVX2 + FMA.
    Avx2,
    /// x86-64 AVX-512F.
    Avx512,
    /// aarch64 NEON.
    Neon,
}

/// The kernels of one SIMD level. Cheap to copy; chosen once per model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Kernels {
    isa: Isa,
}

impl Default for Kernels {
    fn default() -> Self {
        Kernels::scalar()
    }
}

impl Kernels {
    /// The scalar reference kernels.
    pub const fn scalar() -> Self {
        Kernels { isa: Isa::Scalar }
    }
    /// The level these kernels run at.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// `y = W x` for a row-major `W` of shape `[rows, cols]` (a dense layer without bias).
    #[inline]
    pub fn gemv(&self, w: &Weights, rows: usize, cols: usize, x: &[f32], y: &mut [f32]) {
        scalar::gemv(w, rows, cols, x, y)
    }

    /// `y += x W` for a row-major `W` of shape `[rows, cols]`, `x` of length `rows`:
    /// the blend-shape product (`rows` coefficients, `cols` = 3V outputs).
    #[inline]
    pub fn vecmat_acc(&self, w: &Weights, rows: usize, cols: usize, x: &[f32], y: &mut [f32]) {
        scalar::vecmat_acc(w, rows, cols, x, y)
    }

    /// `Y = S X` for a sparse `S` `[rows, cols]` and a row-major `X` `[cols, channels]`.
    #[inline]
    pub fn csr_matmat(&self, s: &Csr, x: &[f32], channels: usize, y: &mut [f32]) {
        scalar::csr_matmat(s, x, channels, y)
    }

    /// `Y += X W` for row-major `X` `[n, k]`, `W` `[k, m]`, `Y` `[n, m]`.
    #[inline]
    pub fn matmul_acc(&self, x: &[f32], n: usize, k: usize, w: &[f32], m: usize, y: &mut [f32]) {
        scalar::matmul_acc(x, n, k, w, m, y)
    }

    /// One LSTM cell update (gate order i, f, g, o): gate pre-activations `gx + gh + bias`
    /// (`gx = W_ih x`, `gh = W_hh h`, each `4H`), cell `c` and hidden `h` (`H`) updated in place.
    #[inline]
    pub fn lstm_cell(&self, gx: &[f32], gh: &[f32], bias: &[f32], c: &mut [f32], h: &mut [f32]) {
        scalar::lstm_cell(gx, gh, bias, c, h)
    }

    /// One GRU cell update with PyTorch semantics (gate order r, z, n): `gx = W_ih x`,
    /// `gh = W_hh h` (each `3H`), biases kept apart because `n` uses `r * (W_hn h + b_hn)`;
    /// hidden `h` (`H`) updated in place.
    #[inline]
    pub fn gru_cell(
        &self,
        gx: &[f32],
        gh: &[f32],
        bias_ih: &[f32],
        bias_hh: &[f32],
        h: &mut [f32],
    ) {
        scalar::gru_cell(gx, gh, bias_ih, bias_hh, h)
    }
}
