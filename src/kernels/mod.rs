//! The numeric kernels every stage calls, behind one small interface.
//!
//! [`Kernels`] is chosen once per model (the SIMD level, [`Isa`]) and passed by reference into the
//! stages. Each method has a plain scalar reference in [`scalar`], which is always compiled and is
//! what the SIMD levels are tested against. The SIMD levels share one generic body (`simd.rs`)
//! expanded per level with that level's `#[target_feature]` primitives (`avx2.rs`, `avx512.rs`,
//! `neon.rs`); the decoder's fused Chebyshev kernels are in [`cheb`]. This module tree is the
//! only home of SIMD code, and `cpu.rs` the only place that detects CPU features; see
//! docs/KERNELS.md.

#[macro_use]
mod simd;
pub mod aligned;
pub mod cheb;
mod cpu;
pub mod int8;
mod packed;
pub mod scalar;

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
#[cfg(target_arch = "aarch64")]
mod neon;

use crate::error::{Error, Result};
use half::{bf16, f16};
pub use int8::Int8Weights;
pub use packed::{GateKind, PackedGates, PackedView, PACK_CHUNK};
use std::sync::OnceLock;

/// Storage of a weight matrix or blend-shape tensor: f32, 16-bit, or int8 with per-column
/// scales; always f32 accumulation.
#[derive(Clone, Debug, PartialEq)]
pub enum Weights {
    /// 32-bit floats.
    F32(Vec<f32>),
    /// IEEE half precision.
    F16(Vec<f16>),
    /// bfloat16.
    Bf16(Vec<bf16>),
    /// Symmetric int8 with one f32 scale per column (the pose blend shapes only; the dense layers
    /// refuse it at load). Kernels other than `vecmat_acc` run it through the scalar reference.
    I8(Int8Weights),
}

impl Weights {
    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            Weights::F32(v) => v.len(),
            Weights::F16(v) => v.len(),
            Weights::Bf16(v) => v.len(),
            Weights::I8(q) => q.len(),
        }
    }
    /// True when there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The storage's name as in safetensors (`F32`, `F16`, `BF16`, `I8`).
    pub fn dtype_name(&self) -> &'static str {
        match self {
            Weights::F32(_) => "F32",
            Weights::F16(_) => "F16",
            Weights::Bf16(_) => "BF16",
            Weights::I8(_) => "I8",
        }
    }
    /// Value `i` widened to f32.
    #[inline]
    pub fn get(&self, i: usize) -> f32 {
        match self {
            Weights::F32(v) => v[i],
            Weights::F16(v) => v[i].to_f32(),
            Weights::Bf16(v) => v[i].to_f32(),
            Weights::I8(q) => q.get(i),
        }
    }
    /// Columns `c0 .. c0 + w` of these weights as a row-major `[rows, cols]` matrix, widened to
    /// f32 into `out` (`[rows, w]` row-major, `rows = out.len() / w`): the column pieces of the
    /// batched blend-shape products. Int8 values are widened to the products `value * scale` the
    /// single step's int8 kernel forms, so batched products stay bit-identical to single steps.
    pub fn widen_columns(&self, cols: usize, c0: usize, w: usize, out: &mut [f32]) {
        use half::slice::HalfFloatSliceExt;
        for (r, o) in out.chunks_exact_mut(w).enumerate() {
            let at = r * cols + c0;
            match self {
                Weights::F32(v) => o.copy_from_slice(&v[at..at + w]),
                Weights::F16(v) => v[at..at + w].convert_to_f32_slice(o),
                Weights::Bf16(v) => v[at..at + w].convert_to_f32_slice(o),
                Weights::I8(q) => {
                    let s = &q.scales()[c0..c0 + w];
                    for ((o, &v), &s) in o.iter_mut().zip(&q.values()[at..at + w]).zip(s) {
                        *o = f32::from(v) * s;
                    }
                }
            }
        }
    }
    /// All values widened to f32.
    pub fn to_f32_vec(&self) -> Vec<f32> {
        (0..self.len()).map(|i| self.get(i)).collect()
    }
    /// The same values in `storage`: [`WeightStorage::AsStored`] keeps this dtype (a copy);
    /// F32 widens exactly (int8: dequantizes); F16 and Bf16 round each value (widened to f32
    /// first) to nearest even with the `half` crate. A value beyond the 16-bit range becomes
    /// infinite (IEEE rounding), so callers check the result for finiteness.
    /// [`WeightStorage::Int8`] needs the matrix shape for its scales, so it is not a per-value
    /// conversion: here it returns an unchanged copy; use [`Weights::to_storage_2d`].
    pub fn to_storage(&self, storage: WeightStorage) -> Weights {
        match (storage, self) {
            (WeightStorage::AsStored, _)
            | (WeightStorage::Int8, _)
            | (WeightStorage::F32, Weights::F32(_))
            | (WeightStorage::F16, Weights::F16(_))
            | (WeightStorage::Bf16, Weights::Bf16(_)) => self.clone(),
            (WeightStorage::F32, _) => Weights::F32(self.to_f32_vec()),
            (WeightStorage::F16, _) => {
                Weights::F16((0..self.len()).map(|i| f16::from_f32(self.get(i))).collect())
            }
            (WeightStorage::Bf16, _) => {
                Weights::Bf16((0..self.len()).map(|i| bf16::from_f32(self.get(i))).collect())
            }
        }
    }
    /// [`Weights::to_storage`] for a row-major matrix of `cols` columns, where
    /// [`WeightStorage::Int8`] quantizes with one scale per column ([`Int8Weights::quantize`],
    /// from the values widened to f32; int8 weights with other columns are requantized).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for int8 when `cols` does not divide the length or a value is
    /// not finite.
    pub fn to_storage_2d(&self, storage: WeightStorage, cols: usize) -> Result<Weights> {
        match (storage, self) {
            (WeightStorage::Int8, Weights::I8(q)) if q.cols() == cols => Ok(self.clone()),
            (WeightStorage::Int8, _) => {
                Ok(Weights::I8(Int8Weights::quantize(&self.to_f32_vec(), cols)?))
            }
            _ => Ok(self.to_storage(storage)),
        }
    }
    /// Bytes the values occupy (4 per f32 value, 2 per 16-bit value, 1 per int8 value plus 4
    /// per scale).
    pub fn size_bytes(&self) -> usize {
        match self {
            Weights::F32(v) => 4 * v.len(),
            Weights::F16(v) => 2 * v.len(),
            Weights::Bf16(v) => 2 * v.len(),
            Weights::I8(q) => q.size_bytes(),
        }
    }
}

/// How a weight tensor is kept in memory after load. 16-bit storage halves the bytes a
/// memory-bound product reads; arithmetic stays f32.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum WeightStorage {
    /// Keep the dtype the file stores.
    #[default]
    AsStored,
    /// 32-bit floats.
    F32,
    /// IEEE half precision (rounded to nearest even at load).
    F16,
    /// bfloat16 (rounded to nearest even at load).
    Bf16,
    /// Symmetric int8 with one f32 scale per output coordinate (column), quantized at load
    /// ([`Int8Weights::quantize`]); dequantized in registers, f32 accumulation. Pose blend
    /// shapes only (a quarter of f32's bytes); the dense layers refuse it.
    Int8,
}

/// Arithmetic of a compute-bound stage.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum DecoderCompute {
    /// f32 activations and weights.
    #[default]
    F32,
    /// bf16 activations and weights with f32 accumulation (opt-in; `avx512_bf16` dot products
    /// where the CPU has them).
    Bf16,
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
    /// Whether the row structure is sound: `indptr` has `rows + 1` entries running from 0 to
    /// nnz without decreasing, and there is one column per value (the columns' range is not
    /// checked).
    pub fn has_valid_structure(&self) -> bool {
        self.indptr.len() == self.rows + 1
            && self.indptr[0] == 0
            && self.indptr[self.rows] as usize == self.values.len()
            && self.indices.len() == self.values.len()
            && self.indptr.windows(2).all(|w| w[0] <= w[1])
    }
}

/// The instruction-set level the kernels run at.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Isa {
    /// Portable scalar code, the reference.
    Scalar,
    /// x86-64 AVX2 + FMA + F16C (8 lanes).
    Avx2,
    /// x86-64 AVX-512F + BW + VL (16 lanes, masked tails).
    Avx512,
    /// aarch64 NEON (4 lanes).
    Neon,
}

impl Isa {
    /// Every level, from the reference to the widest.
    pub const ALL: [Isa; 4] = [Isa::Scalar, Isa::Avx2, Isa::Avx512, Isa::Neon];

    /// The level's name as `DSNET_ISA` spells it: `scalar`, `avx2`, `avx512`, `neon`.
    pub fn name(self) -> &'static str {
        self.c_name().to_str().expect("the names are ASCII")
    }

    /// The level's name as a NUL-terminated string (the one definition of the names; the C
    /// API's `dsnet_model_isa()` returns it).
    pub fn c_name(self) -> &'static std::ffi::CStr {
        match self {
            Isa::Scalar => c"scalar",
            Isa::Avx2 => c"avx2",
            Isa::Avx512 => c"avx512",
            Isa::Neon => c"neon",
        }
    }

    /// Parses a level name (ASCII case-insensitive, surrounding spaces ignored).
    ///
    /// # Errors
    /// [`Error::Unsupported`] naming the unknown value and the accepted names.
    pub fn from_name(name: &str) -> Result<Isa> {
        let n = name.trim();
        Isa::ALL.into_iter().find(|isa| isa.name().eq_ignore_ascii_case(n)).ok_or_else(|| {
            Error::Unsupported(format!(
                "unknown kernel level `{n}` (expected scalar, avx2, avx512 or neon)"
            ))
        })
    }

    /// The CPU features the level needs, as a human-readable list.
    pub fn required_features(self) -> &'static str {
        match self {
            Isa::Scalar => "none",
            Isa::Avx2 => "x86-64 AVX2, FMA and F16C",
            Isa::Avx512 => "x86-64 AVX-512F, AVX-512BW and AVX-512VL",
            Isa::Neon => "aarch64 NEON",
        }
    }

    /// True when this build and this CPU can run the level (detected at run time, in
    /// `kernels::cpu`).
    pub fn is_available(self) -> bool {
        match self {
            Isa::Scalar => true,
            Isa::Avx2 => cpu::has_avx2(),
            Isa::Avx512 => cpu::has_avx512(),
            Isa::Neon => cpu::has_neon(),
        }
    }

    /// The widest level available here (cached after the first call).
    pub fn best() -> Isa {
        static BEST: OnceLock<Isa> = OnceLock::new();
        *BEST.get_or_init(|| {
            [Isa::Avx512, Isa::Avx2, Isa::Neon]
                .into_iter()
                .find(|isa| isa.is_available())
                .unwrap_or(Isa::Scalar)
        })
    }
}

impl std::fmt::Display for Isa {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The environment variable that forces a kernel level (`scalar`, `avx2`, `avx512`, `neon`).
pub const ISA_ENV: &str = "DSNET_ISA";

/// The kernels of one SIMD level. Cheap to copy; chosen once per model.
///
/// A value holding a SIMD level can only be built by the constructors below, which check at run
/// time that the CPU has the level's features; that check is what makes the dispatch sound.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Kernels {
    isa: Isa,
}

impl Default for Kernels {
    fn default() -> Self {
        Kernels::scalar()
    }
}

/// Calls `$f` of the level module `self.isa` selects (the scalar reference for `Scalar`).
macro_rules! dispatch {
    ($self:ident, $f:ident($($arg:expr),*)) => {
        match $self.isa {
            // SAFETY: a `Kernels` holds `Isa::Avx2` only after `Isa::is_available` detected AVX2,
            // FMA and F16C on this CPU (see `Kernels::for_isa`); the kernel checks all lengths.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { avx2::$f($($arg),*) },
            // SAFETY: as above, after detection of AVX-512F, AVX-512BW and AVX-512VL.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { avx512::$f($($arg),*) },
            // SAFETY: as above, after detection of NEON.
            #[cfg(target_arch = "aarch64")]
            Isa::Neon => unsafe { neon::$f($($arg),*) },
            _ => scalar::$f($($arg),*),
        }
    };
}

impl Kernels {
    /// The scalar reference kernels.
    pub const fn scalar() -> Self {
        Kernels { isa: Isa::Scalar }
    }

    /// The kernels of `isa`.
    ///
    /// # Errors
    /// [`Error::Unsupported`] when this CPU (or this build's architecture) lacks the level.
    pub fn for_isa(isa: Isa) -> Result<Kernels> {
        if isa.is_available() {
            Ok(Kernels { isa })
        } else {
            Err(Error::Unsupported(format!(
                "kernel level `{isa}` needs {}, which this CPU lacks (best available: `{}`)",
                isa.required_features(),
                Isa::best()
            )))
        }
    }

    /// The widest level this CPU supports, detected once and cached. Ignores `DSNET_ISA`
    /// (use [`Kernels::from_env`] or [`Kernels::select`] to honour it).
    pub fn detect() -> Kernels {
        Kernels { isa: Isa::best() }
    }

    /// The level a `DSNET_ISA` value asks for: `None` or an empty value gives [`Kernels::detect`].
    ///
    /// # Errors
    /// [`Error::Unsupported`] for an unknown name or a level this CPU lacks.
    pub fn from_setting(value: Option<&str>) -> Result<Kernels> {
        match value.map(str::trim) {
            None | Some("") => Ok(Kernels::detect()),
            Some(name) => Isa::from_name(name).and_then(Kernels::for_isa).map_err(|e| {
                Error::Unsupported(format!("{ISA_ENV}={name}: {}", unsupported_text(e)))
            }),
        }
    }

    /// The level the environment variable `DSNET_ISA` forces, else the best available.
    ///
    /// # Errors
    /// [`Error::Unsupported`] for an unknown name, a non-UTF-8 value or a level this CPU lacks.
    pub fn from_env() -> Result<Kernels> {
        match std::env::var(ISA_ENV) {
            Ok(v) => Kernels::from_setting(Some(&v)),
            Err(std::env::VarError::NotPresent) => Ok(Kernels::detect()),
            Err(std::env::VarError::NotUnicode(_)) => {
                Err(Error::Unsupported(format!("{ISA_ENV} is not valid UTF-8")))
            }
        }
    }

    /// The choice at model load: `requested` (a load parameter) if given, else `DSNET_ISA`,
    /// else the best level available.
    ///
    /// # Errors
    /// [`Error::Unsupported`] when the requested or forced level is unknown or unavailable.
    pub fn select(requested: Option<Isa>) -> Result<Kernels> {
        match requested {
            Some(isa) => Kernels::for_isa(isa),
            None => Kernels::from_env(),
        }
    }

    /// The level these kernels run at.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// `y = W x` for a row-major `W` of shape `[rows, cols]` (a dense layer without bias).
    ///
    /// # Panics
    /// If a length does not match the shape.
    #[inline]
    pub fn gemv(&self, w: &Weights, rows: usize, cols: usize, x: &[f32], y: &mut [f32]) {
        dispatch!(self, gemv(w, rows, cols, x, y))
    }

    /// `y += x W` for a row-major `W` of shape `[rows, cols]`, `x` of length `rows`:
    /// the blend-shape product (`rows` coefficients, `cols` = 3V outputs). Rows whose
    /// coefficient is exactly zero are skipped.
    ///
    /// # Panics
    /// If a length does not match the shape.
    #[inline]
    pub fn vecmat_acc(&self, w: &Weights, rows: usize, cols: usize, x: &[f32], y: &mut [f32]) {
        dispatch!(self, vecmat_acc(w, rows, cols, 0, x, y))
    }

    /// [`Kernels::vecmat_acc`] for the columns `c0..c0 + y.len()` of `W` only: each column is
    /// the same chain of products in row order as in the whole product, so any split of the
    /// columns gives the bits of [`Kernels::vecmat_acc`] (a single character's pose blend
    /// shapes split over threads, [`crate::model::ModelParams::parallel_step`]).
    ///
    /// # Panics
    /// If a length does not match the shape or the columns pass `cols`.
    #[inline]
    pub fn vecmat_acc_columns(
        &self,
        w: &Weights,
        rows: usize,
        cols: usize,
        c0: usize,
        x: &[f32],
        y: &mut [f32],
    ) {
        dispatch!(self, vecmat_acc(w, rows, cols, c0, x, y))
    }

    /// `Y = S X` for a sparse `S` `[rows, cols]` and a row-major `X` `[cols, channels]`.
    ///
    /// # Panics
    /// If a length does not match the shape or `S` is malformed.
    #[inline]
    pub fn csr_matmat(&self, s: &Csr, x: &[f32], channels: usize, y: &mut [f32]) {
        dispatch!(self, csr_matmat(s, x, channels, y))
    }

    /// `Y += X W` for row-major `X` `[n, k]`, `W` `[k, m]`, `Y` `[n, m]`.
    ///
    /// # Panics
    /// If a length does not match the shape.
    #[inline]
    pub fn matmul_acc(&self, x: &[f32], n: usize, k: usize, w: &[f32], m: usize, y: &mut [f32]) {
        dispatch!(self, matmul_acc(x, n, k, w, m, y))
    }

    /// `Y = X W` (overwritten) for row-major `X` `[n, k]`, `W` `[k, m]`, `Y` `[n, m]`: the
    /// batched pose blend shapes (`n` characters' pose features times a widened weight chunk).
    /// Every output is one FMA chain over `k` in order from zero, so the result has the same
    /// bits as [`Kernels::matmul_acc`] from a zero `Y` and as one [`Kernels::vecmat_acc`] per
    /// row (the single step's product). At AVX-512 an 8-row x 2-vector register block (16
    /// accumulators, `avx512::blend_matmul`); elsewhere the level's `matmul_acc`.
    ///
    /// # Panics
    /// If a length does not match the shape.
    #[inline]
    pub fn blend_matmul(&self, x: &[f32], n: usize, k: usize, w: &[f32], m: usize, y: &mut [f32]) {
        match self.isa {
            // SAFETY: a `Kernels` holds `Isa::Avx512` only after `Isa::is_available` detected
            // AVX-512F, AVX-512BW and AVX-512VL (see `Kernels::for_isa`); the kernel checks all
            // lengths.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { avx512::blend_matmul(x, n, k, w, m, y) },
            _ => {
                y.fill(0.0);
                self.matmul_acc(x, n, k, w, m, y);
            }
        }
    }

    /// One LSTM cell update (gate order i, f, g, o): gate pre-activations `gx + gh + bias`
    /// (`gx = W_ih x`, `gh = W_hh h`, each `4H`), cell `c` and hidden `h` (`H`) updated in place.
    /// SIMD levels use the vector sigmoid/tanh approximations (see [`Kernels::sigmoid`]).
    ///
    /// # Panics
    /// If a length does not match `H`.
    #[inline]
    pub fn lstm_cell(&self, gx: &[f32], gh: &[f32], bias: &[f32], c: &mut [f32], h: &mut [f32]) {
        dispatch!(self, lstm_cell(gx, gh, bias, c, h))
    }

    /// One GRU cell update with PyTorch semantics (gate order r, z, n): `gx = W_ih x`,
    /// `gh = W_hh h` (each `3H`), biases kept apart because `n` uses `r * (W_hn h + b_hn)`;
    /// hidden `h` (`H`) updated in place. SIMD levels use the vector sigmoid/tanh approximations.
    ///
    /// # Panics
    /// If a length does not match `H`.
    #[inline]
    pub fn gru_cell(
        &self,
        gx: &[f32],
        gh: &[f32],
        bias_ih: &[f32],
        bias_hh: &[f32],
        h: &mut [f32],
    ) {
        dispatch!(self, gru_cell(gx, gh, bias_ih, bias_hh, h))
    }

    /// One fused LSTM step from packed gates ([`PackedGates::lstm`]): all 4H gate
    /// pre-activations in one input-major pass over `[x; h]` (bias first, then
    /// `v[j] * row_j` accumulated across the gate lanes), then the cell: `c` is updated in
    /// place and the new hidden state written to `h_out` (`h` is only read, so the caller
    /// copies `h_out` back). SIMD levels use the vector sigmoid/tanh of [`Kernels::sigmoid`].
    ///
    /// # Panics
    /// If the pack is not an LSTM pack or a length does not match it.
    #[inline]
    pub fn lstm_step(
        &self,
        p: &PackedGates,
        x: &[f32],
        h: &[f32],
        c: &mut [f32],
        h_out: &mut [f32],
    ) {
        dispatch!(self, lstm_step(p, x, h, c, h_out))
    }

    /// One fused GRU step (PyTorch semantics) from packed gates ([`PackedGates::gru`]): r, z
    /// and the input and recurrent parts of n accumulated in one pass over `[x; h]`, then
    /// `n = tanh(n_x + r n_h)`, `h_out = (1 - z) n + z h`.
    ///
    /// # Panics
    /// If the pack is not a GRU pack or a length does not match it.
    #[inline]
    pub fn gru_step(&self, p: &PackedGates, x: &[f32], h: &[f32], h_out: &mut [f32]) {
        dispatch!(self, gru_step(p, x, h, h_out))
    }

    /// `y = W x + b` from a packed dense layer ([`PackedGates::dense`]): one input-major pass
    /// (broadcast `x[j]`, fused multiply-adds across the outputs).
    ///
    /// # Panics
    /// If the pack is not a dense pack or a length does not match it.
    #[inline]
    pub fn dense_packed(&self, p: &PackedGates, x: &[f32], y: &mut [f32]) {
        dispatch!(self, dense_packed(p, x, y))
    }

    /// In-place logistic sigmoid. Scalar: libm `exp`. SIMD levels: Cephes-style `expf`
    /// (Cody-Waite reduction, degree-5 polynomial) and an IEEE division; measured maximum error
    /// against f64 over 1e7 points in [-20, 20] plus extremes: see docs/KERNELS.md (about 1e-7
    /// absolute). Saturates to 0 and 1 without NaN, also for infinite input.
    #[inline]
    pub fn sigmoid(&self, v: &mut [f32]) {
        dispatch!(self, sigmoid_slice(v))
    }

    /// In-place tanh. Scalar: libm `tanh`. SIMD levels: an odd degree-11 polynomial for
    /// |x| < 0.625, `1 - 2 / (exp(2|x|) + 1)` above (|x| clamped at 10); measured maximum error:
    /// see docs/KERNELS.md (about 1e-7 absolute). Saturates to ±1 without NaN.
    #[inline]
    pub fn tanh(&self, v: &mut [f32]) {
        dispatch!(self, tanh_slice(v))
    }

    /// Sparse linear blend skinning (the SMPL skinning step): for each vertex `v`,
    /// `out_v = (sum_k w_vk A_{j_vk}) [rest_v; 1] + transl` with `transforms` the J skinning
    /// transforms as row-major 3x4 (`[J * 12]`), `rest` and `out` `[V, 3]` and `skinning`
    /// `[V, J]`; every stored weight counts, any number per vertex. SIMD levels blend the 12
    /// values of a transform in vectors (fused multiply-adds), so they differ from the scalar
    /// reference by rounding only.
    ///
    /// # Panics
    /// If a length does not match or a joint index is out of range.
    #[inline]
    pub fn lbs(
        &self,
        skinning: &Csr,
        transforms: &[f32],
        rest: &[f32],
        transl: [f32; 3],
        out: &mut [f32],
    ) {
        dispatch!(self, lbs(skinning, transforms, rest, transl, out))
    }

    /// Area-weighted unit vertex normals of `positions` (`[V, 3]`) into `out` (`[V, 3]`):
    /// triangle cross products `(b - a) x (c - a)` summed at their vertices in triangle order,
    /// then normalized (zero for a vertex in no triangle or whose normals cancel). Every level
    /// runs the scalar loop for now (vector variants measured slower, see docs/KERNELS.md), so
    /// results are bit-identical across levels.
    ///
    /// # Panics
    /// If the lengths differ or are not a multiple of 3, or a triangle index is `>= V`.
    #[inline]
    pub fn vertex_normals(&self, positions: &[f32], triangles: &[[u32; 3]], out: &mut [f32]) {
        dispatch!(self, vertex_normals(positions, triangles, out))
    }
}

/// The message of an `Unsupported` error (other variants as displayed).
fn unsupported_text(e: Error) -> String {
    match e {
        Error::Unsupported(m) => m,
        other => other.to_string(),
    }
}
