//! Fused Chebyshev-convolution kernels (the decoder's hot spot), per SIMD level, with a plain
//! scalar reference.
//!
//! A Chebyshev convolution `y = sum_k T_k(L) x W_k` alternates sparse products with the operator
//! `L` and dense per-order products with `W_k` (`[in, out]`). These kernels do both in one pass
//! over the vertices: per row `v` the sparse sum `sum_u L[v, u] s[u]` is formed in registers and
//! immediately multiplied into the output row, while it is still in registers:
//!
//! - [`recurrence_step`] (input side): `t = a (L p1)[v] - p2[v]`, optionally stored as `T_k[v]`,
//!   and `y[v] += t W` (relu optional on the last order);
//! - [`series_step`] (output side, Clenshaw, and the `x W_0` term):
//!   `out[v] = a (L n1)[v] - n2[v] + bias + x[v] W` (each term optional);
//! - [`upsampled_series_step`] (output side of a convolution whose input is an up-sampled signal
//!   `x = U x_c`): `out[v] = a (L n1)[v] - n2[v] + (U z)[v] + bias` (`n2` may be `out` itself,
//!   updated in place), where `z = x_c W_k` was formed on the coarse mesh, so the dense products
//!   run on the coarse vertices
//!   (`sum_k T_k(L) U x_c W_k = sum_k T_k(L) U (x_c W_k)`).
//!
//! The operator is laid out at load as [`ChebOperator`]: rows grouped by their number of entries,
//! so that the inner loop over a row's entries has the same trip count for a whole group
//! (predictable branches) and rows are handled in any order (each output row is independent).
//! Channel counts are compile-time constants: 16 and 32 input and output channels (one AVX-512
//! vector, two AVX2 vectors, four NEON vectors per 16); [`supports`] says which shapes have a
//! kernel, the caller falls back to the generic kernels otherwise.
//!
//! Dense weights are f32 `[in, out]`, or for the bf16 compute mode bf16 pairs of input channels
//! ([`pack_bf16_pairs`]): entry `(c/2, o)` holds `W[c][o]` in its low and `W[c+1][o]` in its high
//! half. In bf16 mode the dense operand (`t` or `x`) is rounded to bf16 too, and per output
//! lane the products are added odd channel first, then even, in two accumulators (pairs with even
//! and odd index), which is what `vdpbf16ps` does; the other levels and CPUs without
//! `avx512_bf16` emulate exactly that with f32 FMAs of the bf16 values, so the dense products give
//! the same numbers everywhere (up to subnormals, which `vdpbf16ps` flushes). The f32 mode uses
//! the same order.

use super::{Csr, Isa, Kernels};
use crate::error::{Error, Result};
use half::bf16;

/// A square sparse operator laid out for the fused kernels: rows grouped by their number of
/// entries (ascending row index within a group), each row's entries contiguous.
#[derive(Clone, Debug, PartialEq)]
pub struct ChebOperator {
    rows: usize,
    /// Row ids in processing order.
    order: Vec<u32>,
    /// Groups of rows with the same entry count.
    groups: Vec<RowGroup>,
    /// Column of each entry (all `< rows`, checked at construction).
    cols: Vec<u32>,
    /// Each entry's column times [`ROW_UNIT`]: the SIMD kernels' row offsets (see there).
    offs: Vec<u32>,
    /// Value of each entry.
    vals: Vec<f32>,
}

/// The SIMD kernels address a signal's rows by offsets stored as `column * ROW_UNIT` floats
/// (the row's start in a 16-channel signal; doubled in registers for 32 channels), so that the
/// address is one scaled-index operand instead of a shift and an add per entry (measured ~7 %
/// of the sparse loop).
const ROW_UNIT: usize = 16;

/// Whether the rows of a signal with `n` vertices can be addressed by `u32` row offsets.
fn row_offsets_fit(n: usize) -> bool {
    n.checked_mul(ROW_UNIT).is_some_and(|m| m <= u32::MAX as usize)
}

/// `cols` times [`ROW_UNIT`] (the caller has checked [`row_offsets_fit`] for the columns).
fn row_offsets(cols: &[u32]) -> Vec<u32> {
    cols.iter().map(|&c| c * ROW_UNIT as u32).collect()
}

/// Rows `order[start..end]` have `degree` entries each, from entry `first` on.
#[derive(Clone, Copy, Debug, PartialEq)]
struct RowGroup {
    degree: usize,
    start: usize,
    end: usize,
    first: usize,
}

impl ChebOperator {
    /// Lays out a square CSR operator (entry order within a row is kept).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when the matrix is not square or malformed (`indptr` not
    /// running from 0 to nnz non-decreasing, a column out of range).
    pub fn from_csr(m: &Csr) -> Result<ChebOperator> {
        let bad = |what: &str| Err(Error::InvalidArgument(format!("Chebyshev operator: {what}")));
        if m.rows != m.cols {
            return bad(&format!("not square ([{}, {}])", m.rows, m.cols));
        }
        if !m.has_valid_structure() {
            return bad("malformed CSR structure");
        }
        if m.indices.iter().any(|&c| c as usize >= m.rows) {
            return bad("column out of range");
        }
        if !row_offsets_fit(m.rows) {
            return bad(&format!("{} rows is too many for 32-bit row offsets", m.rows));
        }
        let degree = |r: usize| (m.indptr[r + 1] - m.indptr[r]) as usize;
        let mut order: Vec<u32> = (0..m.rows as u32).collect();
        order.sort_by_key(|&r| (degree(r as usize), r));
        let (mut cols, mut vals) = (Vec::with_capacity(m.nnz()), Vec::with_capacity(m.nnz()));
        let mut groups: Vec<RowGroup> = Vec::new();
        for (pos, &r) in order.iter().enumerate() {
            let d = degree(r as usize);
            match groups.last_mut() {
                Some(g) if g.degree == d => g.end = pos + 1,
                _ => {
                    groups.push(RowGroup { degree: d, start: pos, end: pos + 1, first: cols.len() })
                }
            }
            let (c, v) = m.row(r as usize);
            cols.extend_from_slice(c);
            vals.extend_from_slice(v);
        }
        let offs = row_offsets(&cols);
        Ok(ChebOperator { rows: m.rows, order, groups, cols, offs, vals })
    }

    /// Number of rows (= columns).
    pub fn rows(&self) -> usize {
        self.rows
    }
    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.vals.len()
    }
}

/// An up-sampling matrix `U` `[rows, coarse]` laid out for [`upsampled_series_step`]: its rows
/// in the processing order of one [`ChebOperator`], every row padded to the same number of
/// entries (the longest row's; padding entries have value 0 and repeat a column of the row),
/// so that the kernels' entry loop has one trip count.
#[derive(Clone, Debug, PartialEq)]
pub struct UpsampleOperator {
    rows: usize,
    coarse: usize,
    /// Entries per row (after padding).
    degree: usize,
    /// Coarse column of each entry, `rows * degree` (all `< coarse`, checked at construction).
    cols: Vec<u32>,
    /// Each entry's column times [`ROW_UNIT`] (as for [`ChebOperator`]).
    offs: Vec<u32>,
    /// Value of each entry, `rows * degree`.
    vals: Vec<f32>,
    /// Stored entries before padding.
    nnz: usize,
}

impl UpsampleOperator {
    /// Lays out `u` (`[op.rows(), coarse]`) in `op`'s row order (entry order within a row is
    /// kept, padding appended).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when `u` does not have `op.rows()` rows or is malformed.
    pub fn new(op: &ChebOperator, u: &Csr) -> Result<UpsampleOperator> {
        let bad = |what: &str| Err(Error::InvalidArgument(format!("up-sampling operator: {what}")));
        if u.rows != op.rows {
            return bad(&format!("{} rows for a {}-vertex operator", u.rows, op.rows));
        }
        if !u.has_valid_structure() {
            return bad("malformed CSR structure");
        }
        if u.indices.iter().any(|&c| c as usize >= u.cols) {
            return bad("column out of range");
        }
        if !row_offsets_fit(u.cols) {
            return bad(&format!("{} coarse vertices is too many for 32-bit row offsets", u.cols));
        }
        let degree = u.indptr.windows(2).map(|w| (w[1] - w[0]) as usize).max().unwrap_or(0);
        let mut cols = Vec::with_capacity(u.rows * degree);
        let mut vals = Vec::with_capacity(u.rows * degree);
        for &r in &op.order {
            let (c, v) = u.row(r as usize);
            cols.extend_from_slice(c);
            vals.extend_from_slice(v);
            // Zero weights on a column the row already reads (column 0 for an empty row: some
            // row has an entry when `degree > 0`, so the matrix has columns).
            let pad = c.first().copied().unwrap_or(0);
            cols.extend(std::iter::repeat_n(pad, degree - c.len()));
            vals.extend(std::iter::repeat_n(0.0, degree - c.len()));
        }
        let offs = row_offsets(&cols);
        Ok(UpsampleOperator {
            rows: u.rows,
            coarse: u.cols,
            degree,
            cols,
            offs,
            vals,
            nnz: u.nnz(),
        })
    }

    /// Fine vertex count (rows).
    pub fn rows(&self) -> usize {
        self.rows
    }
    /// Coarse vertex count (columns).
    pub fn coarse(&self) -> usize {
        self.coarse
    }
    /// Stored entries of the matrix (padding not counted).
    pub fn nnz(&self) -> usize {
        self.nnz
    }
}

/// Dense per-order weights of a fused kernel.
#[derive(Clone, Copy, Debug)]
pub enum DenseWeights<'a> {
    /// f32 `[in, out]`, row-major.
    F32(&'a [f32]),
    /// bf16 pairs of input channels `[in / 2, out]` ([`pack_bf16_pairs`]); the dense operand
    /// is rounded to bf16 too.
    Bf16Pairs(&'a [u32]),
}

impl DenseWeights<'_> {
    fn check(&self, ci: usize, co: usize) {
        match self {
            DenseWeights::F32(w) => assert!(w.len() == ci * co, "fused cheb: f32 weight length"),
            DenseWeights::Bf16Pairs(w) => {
                assert!(
                    ci.is_multiple_of(2) && w.len() == ci / 2 * co,
                    "fused cheb: bf16 weight length"
                )
            }
        }
    }
}

/// Packs `w` `[in, out]` (`in` even) as bf16 pairs of input channels, rounded to nearest even:
/// entry `(c, o)` of the result (`[in / 2, out]`) is `bf16(w[2c][o]) | bf16(w[2c+1][o]) << 16`.
///
/// # Panics
/// If `in` is odd or `w` is not `in * out` long.
pub fn pack_bf16_pairs(w: &[f32], inputs: usize, outputs: usize) -> Vec<u32> {
    assert!(inputs.is_multiple_of(2) && w.len() == inputs * outputs, "pack_bf16_pairs: shape");
    let mut out = Vec::with_capacity(w.len() / 2);
    for c in (0..inputs).step_by(2) {
        for o in 0..outputs {
            let lo = bf16::from_f32(w[c * outputs + o]).to_bits() as u32;
            let hi = bf16::from_f32(w[(c + 1) * outputs + o]).to_bits() as u32;
            out.push(lo | (hi << 16));
        }
    }
    out
}

/// `x` rounded to bf16 (nearest even) and widened back, as `_mm512_cvtneps_pbh` rounds finite
/// normal values.
#[inline]
pub fn round_bf16(x: f32) -> f32 {
    bf16::from_f32(x).to_f32()
}

/// True when the fused kernels have a specialization for `inputs -> outputs` channels.
pub fn supports(inputs: usize, outputs: usize) -> bool {
    matches!(inputs, 16 | 32) && matches!(outputs, 16 | 32)
}

/// True when this CPU has `avx512_bf16` (detected once), which the bf16 mode uses at the
/// AVX-512 level (`vdpbf16ps`); elsewhere the mode is emulated with the same numbers.
pub fn has_avx512_bf16() -> bool {
    super::cpu::has_avx512_bf16()
}

/// Runs `$go!(level)` for the level module of `kernels` (`avx512bf16` when `$bf16` holds and
/// the CPU has `avx512_bf16`), or `$scalar` at the scalar level. The callers check every length
/// and shape first.
macro_rules! by_level {
    ($kernels:expr, $bf16:expr, $go:ident, $scalar:expr) => {
        match $kernels.isa() {
            // SAFETY (all arms): a `Kernels` holds a level only after runtime detection of its
            // features (`Kernels::for_isa`: AVX-512F/BW/VL, AVX2/FMA/F16C, NEON) and
            // `has_avx512_bf16` detected avx512_bf16; the callers checked every length against
            // the shapes, and `ChebOperator` / `UpsampleOperator` guarantee their columns are in
            // range, so the kernels' pointer reads and writes stay inside the slices.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 if $bf16 && has_avx512_bf16() => unsafe { $go!(avx512bf16) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { $go!(avx512) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { $go!(avx2) },
            // SAFETY: as above.
            #[cfg(target_arch = "aarch64")]
            Isa::Neon => unsafe { $go!(neon) },
            _ => $scalar,
        }
    };
}

/// The input side of one Chebyshev order, fused: for every row `v`,
/// `t = a (L p1)[v] - p2[v]` (`p2` optional), stored to `cur[v]` when given, and
/// `y[v] += t W`; with `relu`, `y[v] = max(y[v], 0)` afterwards. `p1`, `p2`, `cur` are
/// `[V, in]`, `y` `[V, out]`.
///
/// # Panics
/// If the shape has no specialization ([`supports`]) or a length does not match.
#[allow(clippy::too_many_arguments)]
pub fn recurrence_step(
    kernels: &Kernels,
    op: &ChebOperator,
    inputs: usize,
    outputs: usize,
    a: f32,
    p1: &[f32],
    p2: Option<&[f32]>,
    cur: Option<&mut [f32]>,
    w: DenseWeights<'_>,
    y: &mut [f32],
    relu: bool,
) {
    let v = op.rows;
    assert!(supports(inputs, outputs), "fused cheb: no kernel for {inputs} -> {outputs}");
    assert!(p1.len() == v * inputs && y.len() == v * outputs, "fused cheb: p1 or y length");
    assert!(p2.is_none_or(|p| p.len() == v * inputs), "fused cheb: p2 length");
    assert!(cur.as_ref().is_none_or(|c| c.len() == v * inputs), "fused cheb: cur length");
    w.check(inputs, outputs);
    let args = RecArgs { op, a, p1, p2, cur, w, y, relu };
    macro_rules! go {
        ($m:ident) => {
            match (inputs, outputs) {
                (16, 16) => $m::recurrence::<16, 16>(args),
                (16, 32) => $m::recurrence::<16, 32>(args),
                (32, 16) => $m::recurrence::<32, 16>(args),
                _ => $m::recurrence::<32, 32>(args),
            }
        };
    }
    by_level!(
        kernels,
        matches!(w, DenseWeights::Bf16Pairs(_)),
        go,
        scalar_recurrence(args, inputs, outputs)
    )
}

/// One term-by-term output-side pass, fused: for every row `v`,
/// `out[v] = a (L n1)[v] - n2[v] + bias + x[v] W` (`n1`, `n2`, `bias` optional; without `n1`
/// the operator only fixes the row order); with `relu`, clamped at 0. `n1`, `n2`, `out` are
/// `[V, out]`, `x` `[V, in]`.
///
/// # Panics
/// If the shape has no specialization ([`supports`]) or a length does not match.
#[allow(clippy::too_many_arguments)]
pub fn series_step(
    kernels: &Kernels,
    op: &ChebOperator,
    inputs: usize,
    outputs: usize,
    a: f32,
    n1: Option<&[f32]>,
    n2: Option<&[f32]>,
    bias: Option<&[f32]>,
    x: &[f32],
    w: DenseWeights<'_>,
    out: &mut [f32],
    relu: bool,
) {
    let v = op.rows;
    assert!(supports(inputs, outputs), "fused cheb: no kernel for {inputs} -> {outputs}");
    assert!(x.len() == v * inputs && out.len() == v * outputs, "fused cheb: x or out length");
    assert!(n1.is_none_or(|p| p.len() == v * outputs), "fused cheb: n1 length");
    assert!(n2.is_none_or(|p| p.len() == v * outputs), "fused cheb: n2 length");
    assert!(bias.is_none_or(|b| b.len() == outputs), "fused cheb: bias length");
    w.check(inputs, outputs);
    let args = SerArgs { op, a, n1, n2, bias, x, w, out, relu };
    macro_rules! go {
        ($m:ident) => {
            match (inputs, outputs) {
                (16, 16) => $m::series::<16, 16>(args),
                (16, 32) => $m::series::<16, 32>(args),
                (32, 16) => $m::series::<32, 16>(args),
                _ => $m::series::<32, 32>(args),
            }
        };
    }
    by_level!(
        kernels,
        matches!(w, DenseWeights::Bf16Pairs(_)),
        go,
        scalar_series(args, inputs, outputs)
    )
}

/// What [`upsampled_series_step`] subtracts per row.
#[derive(Clone, Copy, Debug)]
pub enum Subtract<'a> {
    /// Nothing.
    Nothing,
    /// A separate `[V, out]` signal.
    Signal(&'a [f32]),
    /// `out`'s own previous contents (the update runs in place: Clenshaw's `b_k` can replace
    /// `b_{k+2}`, so two fine buffers suffice).
    InPlace,
}

/// One output-side pass of a convolution whose input is up-sampled, fused: for every row `v`,
/// `out[v] = a (L n1)[v] - n2[v] + (U z)[v] + bias` (`n1`, `bias` optional, `n2` per
/// [`Subtract`]), clamped at 0 with `relu`. `n1`, `n2`, `out` are `[V, out]`; `z` holds
/// `x_c W_k` on the coarse mesh, coarse vertex `u`'s row at `z[u * z_stride..][..out]` (all
/// orders' products can share one `[coarse, K out]` buffer); `up` must be laid out for `op`
/// ([`UpsampleOperator::new`]).
///
/// # Panics
/// If `outputs` has no specialization (16 or 32), `up` has another row count than `op`, or a
/// length does not match.
#[allow(clippy::too_many_arguments)]
pub fn upsampled_series_step(
    kernels: &Kernels,
    op: &ChebOperator,
    up: &UpsampleOperator,
    outputs: usize,
    a: f32,
    n1: Option<&[f32]>,
    n2: Subtract<'_>,
    bias: Option<&[f32]>,
    z: &[f32],
    z_stride: usize,
    out: &mut [f32],
    relu: bool,
) {
    let v = op.rows;
    assert!(matches!(outputs, 16 | 32), "fused cheb: no up-sampled kernel for {outputs} outputs");
    assert!(up.rows == v && up.cols.len() == v * up.degree, "fused cheb: up-sampling rows");
    assert!(z_stride >= outputs && out.len() == v * outputs, "fused cheb: z stride or out");
    assert!(
        up.coarse == 0 || z.len() >= (up.coarse - 1) * z_stride + outputs,
        "fused cheb: z length"
    );
    assert!(n1.is_none_or(|p| p.len() == v * outputs), "fused cheb: n1 length");
    if let Subtract::Signal(p) = n2 {
        assert!(p.len() == v * outputs, "fused cheb: n2 length");
    }
    assert!(bias.is_none_or(|b| b.len() == outputs), "fused cheb: bias length");
    let args = UpArgs { op, up, a, n1, n2, bias, z, z_stride, out, relu };
    macro_rules! go {
        ($m:ident) => {
            match outputs {
                16 => $m::upsampled_series::<16>(args),
                _ => $m::upsampled_series::<32>(args),
            }
        };
    }
    by_level!(kernels, false, go, scalar_upsampled_series(args, outputs))
}

/// Arguments of [`upsampled_series_step`] after the checks.
struct UpArgs<'a, 'b> {
    op: &'a ChebOperator,
    up: &'a UpsampleOperator,
    a: f32,
    n1: Option<&'a [f32]>,
    n2: Subtract<'a>,
    bias: Option<&'a [f32]>,
    z: &'a [f32],
    z_stride: usize,
    out: &'b mut [f32],
    relu: bool,
}

/// `y = x W` for `x` `[n, in]`, `W` `[in, out]`, `y` `[n, out]` (overwritten): the dense
/// per-order step of the fused kernels on its own, with `W` in registers (the coarse products
/// `x_c W_k` of an up-sampled convolution). f32 weights, or bf16 pairs for the bf16 compute
/// mode (then `x` is rounded to bf16 too, and the numbers are the same on every level, as for
/// [`series_step`]). f32 shapes without a fused kernel ([`supports`]) go through the level's
/// `matmul_acc`.
///
/// # Panics
/// If a length does not match the shape, or bf16 pairs come with a shape without a kernel.
pub fn dense_product(
    kernels: &Kernels,
    x: &[f32],
    n: usize,
    inputs: usize,
    w: DenseWeights<'_>,
    outputs: usize,
    y: &mut [f32],
) {
    assert!(x.len() == n * inputs && y.len() == n * outputs, "dense_product: x or y length");
    if !supports(inputs, outputs) {
        let DenseWeights::F32(w) = w else {
            panic!("dense_product: no bf16 kernel for this shape")
        };
        assert!(w.len() == inputs * outputs, "dense_product: weight length");
        y.fill(0.0);
        kernels.matmul_acc(x, n, inputs, w, outputs, y);
        return;
    }
    w.check(inputs, outputs);
    let args = DenseArgs { x, n, w, y };
    macro_rules! go {
        ($m:ident) => {
            match (inputs, outputs) {
                (16, 16) => $m::dense_rows::<16, 16>(args),
                (16, 32) => $m::dense_rows::<16, 32>(args),
                (32, 16) => $m::dense_rows::<32, 16>(args),
                _ => $m::dense_rows::<32, 32>(args),
            }
        };
    }
    by_level!(
        kernels,
        matches!(w, DenseWeights::Bf16Pairs(_)),
        go,
        scalar_dense_rows(args, inputs, outputs)
    )
}

fn scalar_dense_rows(args: DenseArgs<'_, '_>, ci: usize, co: usize) {
    let DenseArgs { x, w, y, .. } = args;
    for (xr, yr) in x.chunks_exact(ci).zip(y.chunks_exact_mut(co)) {
        yr.fill(0.0);
        scalar_dense(xr, w, ci, co, yr);
    }
}

/// Arguments of [`dense_product`] after the checks.
struct DenseArgs<'a, 'b> {
    x: &'a [f32],
    n: usize,
    w: DenseWeights<'a>,
    y: &'b mut [f32],
}

/// The per-vertex linear map of a layer's isolated vertices: `y = x W + bias` for `x` `[n, in]`,
/// `W` `[in, out]`, `y` `[n, out]` (overwritten; zero bias without one). With 16 inputs and 3
/// outputs (a mesh decoder's last layer) the AVX-512 level transposes blocks of 16 vertices so
/// that each vector holds one channel of 16 vertices (no lanes wasted on a 3-wide output);
/// elsewhere (and for the last `n mod 16` vertices) the level's `matmul_acc` onto the bias.
/// The AVX-512 block adds the products in channel order onto the bias.
///
/// # Panics
/// If a length does not match the shape.
#[allow(clippy::too_many_arguments)]
pub fn vertex_map(
    kernels: &Kernels,
    x: &[f32],
    n: usize,
    inputs: usize,
    w: &[f32],
    outputs: usize,
    bias: Option<&[f32]>,
    y: &mut [f32],
) {
    assert!(x.len() == n * inputs && y.len() == n * outputs, "vertex_map: x or y length");
    assert!(w.len() == inputs * outputs, "vertex_map: weight length");
    assert!(bias.is_none_or(|b| b.len() == outputs), "vertex_map: bias length");
    // Vertices done by the AVX-512 block kernel (whole blocks of 16).
    #[cfg(target_arch = "x86_64")]
    let done = if kernels.isa() == Isa::Avx512 && inputs == 16 && outputs == 3 {
        let b = bias.map_or([0.0; 3], |b| [b[0], b[1], b[2]]);
        let blocks = n / 16;
        // SAFETY: `Isa::Avx512` is only held after detection of AVX-512F/BW/VL; `x` holds
        // `256 blocks` and `y` `48 blocks` values (checked above), `w` 48.
        unsafe { avx512::vertex_map_16x3(x.as_ptr(), blocks, w.as_ptr(), b, y.as_mut_ptr()) };
        blocks * 16
    } else {
        0
    };
    #[cfg(not(target_arch = "x86_64"))]
    let done = 0;
    let (x, y) = (&x[done * inputs..], &mut y[done * outputs..]);
    match bias {
        Some(b) => y.chunks_exact_mut(outputs).for_each(|row| row.copy_from_slice(b)),
        None => y.fill(0.0),
    }
    kernels.matmul_acc(x, n - done, inputs, w, outputs, y);
}

/// Arguments of [`recurrence_step`] after the checks.
struct RecArgs<'a, 'b> {
    op: &'a ChebOperator,
    a: f32,
    p1: &'a [f32],
    p2: Option<&'a [f32]>,
    cur: Option<&'b mut [f32]>,
    w: DenseWeights<'a>,
    y: &'b mut [f32],
    relu: bool,
}

/// Arguments of [`series_step`] after the checks.
struct SerArgs<'a, 'b> {
    op: &'a ChebOperator,
    a: f32,
    n1: Option<&'a [f32]>,
    n2: Option<&'a [f32]>,
    bias: Option<&'a [f32]>,
    x: &'a [f32],
    w: DenseWeights<'a>,
    out: &'b mut [f32],
    relu: bool,
}

/// Largest channel count of a specialization.
const MAX_CH: usize = 32;

/// Sparse row sum `sum_e val_e s[col_e]` of `ch` channels into `acc` (scalar reference).
fn scalar_sparse(
    op: &ChebOperator,
    first: usize,
    deg: usize,
    s: &[f32],
    ch: usize,
    acc: &mut [f32],
) {
    acc[..ch].fill(0.0);
    for e in first..first + deg {
        let (u, val) = (op.cols[e] as usize, op.vals[e]);
        for (o, si) in acc[..ch].iter_mut().zip(&s[u * ch..(u + 1) * ch]) {
            *o += val * si;
        }
    }
}

/// `acc[..co] += t W` in the kernels' order (pairs of input channels, odd first, two
/// accumulators by pair parity, summed at the end); bf16 mode rounds `t` first.
fn scalar_dense(t: &[f32], w: DenseWeights<'_>, ci: usize, co: usize, acc: &mut [f32]) {
    let mut part = [[0.0f32; MAX_CH]; 2];
    part[0][..co].copy_from_slice(&acc[..co]);
    for c2 in 0..ci / 2 {
        let p = &mut part[c2 % 2];
        for c in [2 * c2 + 1, 2 * c2] {
            match w {
                DenseWeights::F32(w) => {
                    let tc = t[c];
                    for (o, wv) in p[..co].iter_mut().zip(&w[c * co..(c + 1) * co]) {
                        *o += tc * wv;
                    }
                }
                DenseWeights::Bf16Pairs(w) => {
                    let tc = round_bf16(t[c]);
                    let shift = if c % 2 == 1 { 0 } else { 16 };
                    for (o, &pair) in p[..co].iter_mut().zip(&w[c2 * co..(c2 + 1) * co]) {
                        let wv = f32::from_bits((pair << shift) & 0xffff_0000);
                        // Exact product of two bf16 values: the same as a fused multiply-add.
                        *o += tc * wv;
                    }
                }
            }
        }
    }
    for (o, (a, b)) in acc[..co].iter_mut().zip(part[0].iter().zip(&part[1])) {
        *o = a + b;
    }
}

fn scalar_recurrence(args: RecArgs<'_, '_>, ci: usize, co: usize) {
    let RecArgs { op, a, p1, p2, mut cur, w, y, relu } = args;
    let (mut t, mut acc) = ([0.0f32; MAX_CH], [0.0f32; MAX_CH]);
    for g in &op.groups {
        for (i, &r) in op.order[g.start..g.end].iter().enumerate() {
            let r = r as usize;
            scalar_sparse(op, g.first + i * g.degree, g.degree, p1, ci, &mut t);
            for (c, tv) in t[..ci].iter_mut().enumerate() {
                *tv = match p2 {
                    Some(p2) => a * *tv - p2[r * ci + c],
                    None => a * *tv,
                };
            }
            if let Some(cur) = cur.as_deref_mut() {
                cur[r * ci..(r + 1) * ci].copy_from_slice(&t[..ci]);
            }
            let yr = &mut y[r * co..(r + 1) * co];
            acc[..co].copy_from_slice(yr);
            scalar_dense(&t, w, ci, co, &mut acc);
            for (o, v) in yr.iter_mut().zip(&acc[..co]) {
                *o = if relu { v.max(0.0) } else { *v };
            }
        }
    }
}

fn scalar_series(args: SerArgs<'_, '_>, ci: usize, co: usize) {
    let SerArgs { op, a, n1, n2, bias, x, w, out, relu } = args;
    let mut acc = [0.0f32; MAX_CH];
    for g in &op.groups {
        for (i, &r) in op.order[g.start..g.end].iter().enumerate() {
            let r = r as usize;
            match n1 {
                Some(n1) => {
                    scalar_sparse(op, g.first + i * g.degree, g.degree, n1, co, &mut acc);
                    acc[..co].iter_mut().for_each(|v| *v *= a);
                }
                None => acc[..co].fill(0.0),
            }
            if let Some(n2) = n2 {
                for (v, p) in acc[..co].iter_mut().zip(&n2[r * co..(r + 1) * co]) {
                    *v -= p;
                }
            }
            if let Some(b) = bias {
                for (v, p) in acc[..co].iter_mut().zip(b) {
                    *v += p;
                }
            }
            scalar_dense(&x[r * ci..(r + 1) * ci], w, ci, co, &mut acc);
            for (o, v) in out[r * co..(r + 1) * co].iter_mut().zip(&acc[..co]) {
                *o = if relu { v.max(0.0) } else { *v };
            }
        }
    }
}

fn scalar_upsampled_series(args: UpArgs<'_, '_>, co: usize) {
    let UpArgs { op, up, a, n1, n2, bias, z, z_stride, out, relu } = args;
    let (mut acc, mut lifted) = ([0.0f32; MAX_CH], [0.0f32; MAX_CH]);
    for g in &op.groups {
        for (i, &r) in op.order[g.start..g.end].iter().enumerate() {
            let (r, pos) = (r as usize, g.start + i);
            match n1 {
                Some(n1) => {
                    scalar_sparse(op, g.first + i * g.degree, g.degree, n1, co, &mut acc);
                    acc[..co].iter_mut().for_each(|v| *v *= a);
                }
                None => acc[..co].fill(0.0),
            }
            let n2row = match n2 {
                Subtract::Nothing => None,
                Subtract::Signal(n2) => Some(&n2[r * co..(r + 1) * co]),
                Subtract::InPlace => Some(&out[r * co..(r + 1) * co]),
            };
            if let Some(n2row) = n2row {
                for (v, p) in acc[..co].iter_mut().zip(n2row) {
                    *v -= p;
                }
            }
            lifted[..co].fill(0.0);
            for e in pos * up.degree..(pos + 1) * up.degree {
                let (u, val) = (up.cols[e] as usize, up.vals[e]);
                for (o, zi) in lifted[..co].iter_mut().zip(&z[u * z_stride..u * z_stride + co]) {
                    *o += val * zi;
                }
            }
            for (v, l) in acc[..co].iter_mut().zip(&lifted[..co]) {
                *v += l;
            }
            if let Some(b) = bias {
                for (v, p) in acc[..co].iter_mut().zip(b) {
                    *v += p;
                }
            }
            for (o, v) in out[r * co..(r + 1) * co].iter_mut().zip(&acc[..co]) {
                *o = if relu { v.max(0.0) } else { *v };
            }
        }
    }
}

/// `body` 16 times with `$q` bound to 0, 1, .., 15 (a constant in each copy).
macro_rules! unroll16 {
    ($q:ident, $body:block) => {
        unroll16!(@ $q, $body, 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15)
    };
    (@ $q:ident, $body:block, $($n:literal)*) => {
        $({
            let $q: usize = $n;
            $body
        })*
    };
}

/// The fused kernels of one SIMD level; the level module imports `V`, `L`, `zero`, `splat`,
/// `load`, `store`, `fma`, `mul`, `sub`, `add`, `max` from the kernel level of the same ISA
/// (`kernels::avx512`, `avx2`, `neon`), defines `widen_pairs` and `dense_bf16` (the bf16 pair
/// step) and invokes this with its feature string.
macro_rules! cheb_level {
    ($feat:literal) => {
        use super::{DenseArgs, DenseWeights, RecArgs, SerArgs, UpArgs, MAX_CH, ROW_UNIT};

        /// Sparse row sum of `NV` vectors per row of `s` (`CH` channels); `offs` are the
        /// entries' row offsets (`column * ROW_UNIT`).
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn sparse<const CH: usize>(
            offs: *const u32,
            vals: *const f32,
            deg: usize,
            s: *const f32,
        ) -> [V; MAX_CH / L] {
            // Two partial sums (even and odd entries) halve the FMA latency chain.
            let mut acc = [zero(); MAX_CH / L];
            let mut odd = [zero(); MAX_CH / L];
            let mut e = 0;
            while e + 2 <= deg {
                let (u0, u1) = (*offs.add(e) as usize, *offs.add(e + 1) as usize);
                let (a0, a1) = (splat(*vals.add(e)), splat(*vals.add(e + 1)));
                let (r0, r1) = (s.add(u0 * (CH / ROW_UNIT)), s.add(u1 * (CH / ROW_UNIT)));
                for j in 0..CH / L {
                    acc[j] = fma(a0, load(r0.add(j * L)), acc[j]);
                    odd[j] = fma(a1, load(r1.add(j * L)), odd[j]);
                }
                e += 2;
            }
            if e < deg {
                let u = *offs.add(e) as usize;
                let a = splat(*vals.add(e));
                let row = s.add(u * (CH / ROW_UNIT));
                for j in 0..CH / L {
                    acc[j] = fma(a, load(row.add(j * L)), acc[j]);
                }
            }
            for j in 0..CH / L {
                acc[j] = add(acc[j], odd[j]);
            }
            acc
        }

        /// Weight vectors kept in registers across the rows (when they fit).
        const WREG: usize = 16;

        /// The dense weights, loaded into `WREG` vectors when `CI x CO` fits (f32: `CI CO / L`
        /// vectors, bf16 pairs: half that), else left in memory.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn preload<const CI: usize, const CO: usize>(w: DenseWeights<'_>) -> [V; WREG] {
            let mut r = [zero(); WREG];
            match w {
                DenseWeights::F32(w) if CI * CO / L <= WREG => {
                    for (i, v) in r.iter_mut().enumerate().take(CI * CO / L) {
                        *v = load(w.as_ptr().add(i * L));
                    }
                }
                DenseWeights::Bf16Pairs(w) if CI * CO / 2 / L <= WREG => {
                    for (i, v) in r.iter_mut().enumerate().take(CI * CO / 2 / L) {
                        *v = load(w.as_ptr().add(i * L) as *const f32);
                    }
                }
                _ => {}
            }
            r
        }

        /// `acc += t W` for one row (`t` in memory, `CI` values). f32: four accumulators by
        /// input channel modulo 4; bf16: the `vdpbf16ps` order (see the module docs).
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn dense<const CI: usize, const CO: usize, const BF: bool>(
            t: *const f32,
            w: DenseWeights<'_>,
            wreg: &[V; WREG],
            acc: &mut [V; MAX_CH / L],
        ) {
            // `BF` (fixed per instance) removes the other arm from each instance's loop.
            match (BF, w) {
                (false, DenseWeights::F32(w)) => {
                    let wp = w.as_ptr();
                    let mut part = [[zero(); MAX_CH / L]; 3];
                    for c4 in 0..CI / 4 {
                        for q in 0..4 {
                            let c = 4 * c4 + q;
                            let b = splat(*t.add(c));
                            for j in 0..CO / L {
                                let wv = if CI * CO / L <= WREG {
                                    wreg[c * (CO / L) + j]
                                } else {
                                    load(wp.add(c * CO + j * L))
                                };
                                if q == 0 {
                                    acc[j] = fma(b, wv, acc[j]);
                                } else {
                                    part[q - 1][j] = fma(b, wv, part[q - 1][j]);
                                }
                            }
                        }
                    }
                    for j in 0..CO / L {
                        acc[j] = add(add(acc[j], part[0][j]), add(part[1][j], part[2][j]));
                    }
                }
                (true, DenseWeights::Bf16Pairs(w)) => {
                    let mut part = [zero(); MAX_CH / L];
                    dense_bf16::<CI, CO>(t, w.as_ptr(), wreg, acc, &mut part);
                    for j in 0..CO / L {
                        acc[j] = add(acc[j], part[j]);
                    }
                }
                // Unreachable: the callers pick `BF` from the weights' variant.
                _ => {}
            }
        }

        /// `R` rows of one degree group at once, f32 weights (their sparse sums, `t` and dense
        /// products interleave: independent chains per row). `rows` are the row ids, `cols` /
        /// `vals` the rows' `R * deg` entries; `tbuf` holds `R * MAX_CH` values.
        #[target_feature(enable = $feat)]
        #[inline]
        #[allow(clippy::too_many_arguments)]
        unsafe fn rec_block<const CI: usize, const CO: usize, const R: usize, const D: usize>(
            rows: *const u32,
            offs: *const u32,
            vals: *const f32,
            deg: usize,
            p1: *const f32,
            p2: Option<*const f32>,
            cur: Option<*mut f32>,
            av: V,
            w: *const f32,
            wreg: &[V; WREG],
            tbuf: *mut f32,
            yp: *mut f32,
            relu: bool,
        ) {
            // A fixed degree (`D > 0`) unrolls the entry loop.
            let deg = if D > 0 { D } else { deg };
            let mut r = [0usize; R];
            for (i, ri) in r.iter_mut().enumerate() {
                *ri = *rows.add(i) as usize;
            }
            // Sparse sums, two partial sums (even and odd entries) per row.
            let mut s = [[zero(); MAX_CH / L]; R];
            let mut so = [[zero(); MAX_CH / L]; R];
            let mut e = 0;
            while e + 2 <= deg {
                for i in 0..R {
                    let (c, v) = (offs.add(i * deg + e), vals.add(i * deg + e));
                    let (u0, u1) =
                        (*c as usize * (CI / ROW_UNIT), *c.add(1) as usize * (CI / ROW_UNIT));
                    let (a0, a1) = (splat(*v), splat(*v.add(1)));
                    for j in 0..CI / L {
                        s[i][j] = fma(a0, load(p1.add(u0 + j * L)), s[i][j]);
                        so[i][j] = fma(a1, load(p1.add(u1 + j * L)), so[i][j]);
                    }
                }
                e += 2;
            }
            if e < deg {
                for i in 0..R {
                    let u = *offs.add(i * deg + e) as usize * (CI / ROW_UNIT);
                    let a = splat(*vals.add(i * deg + e));
                    for j in 0..CI / L {
                        s[i][j] = fma(a, load(p1.add(u + j * L)), s[i][j]);
                    }
                }
            }
            // t = a (L p1) - p2, stored to `cur` (or `tbuf`): the dense product broadcasts it
            // from memory.
            let mut tp = [tbuf; R];
            for i in 0..R {
                tp[i] = match cur {
                    Some(c) => c.add(r[i] * CI),
                    None => tbuf.add(i * MAX_CH),
                };
                for j in 0..CI / L {
                    let sum = add(s[i][j], so[i][j]);
                    let t = match p2 {
                        Some(p2) => fma(av, sum, sub(zero(), load(p2.add(r[i] * CI + j * L)))),
                        None => mul(av, sum),
                    };
                    if cur.is_some() {
                        store(tp[i].add(j * L), t);
                    } else {
                        // Volatile: LLVM would otherwise forward the buffer into shuffles
                        // (port 5, measured slower than broadcast loads). `tbuf` is a vector
                        // array and `i * MAX_CH` floats a whole number of vectors: aligned.
                        core::ptr::write_volatile(tp[i].add(j * L) as *mut V, t);
                    }
                }
            }
            // y += t W: two accumulators per row (even / odd input channels).
            let mut acc = [[zero(); MAX_CH / L]; R];
            let mut part = [[zero(); MAX_CH / L]; R];
            for i in 0..R {
                for j in 0..CO / L {
                    acc[i][j] = load(yp.add(r[i] * CO + j * L));
                }
            }
            for base in (0..CI).step_by(16) {
                // Unrolled by hand (LLVM keeps the loop otherwise, and `wreg` on the stack).
                unroll16!(q, {
                    let c = base + q;
                    for i in 0..R {
                        let b = splat(*tp[i].add(c));
                        for j in 0..CO / L {
                            let wv = if CI * CO / L <= WREG {
                                wreg[c * (CO / L) + j]
                            } else {
                                load(w.add(c * CO + j * L))
                            };
                            if q % 2 == 0 {
                                acc[i][j] = fma(b, wv, acc[i][j]);
                            } else {
                                part[i][j] = fma(b, wv, part[i][j]);
                            }
                        }
                    }
                });
            }
            for i in 0..R {
                for j in 0..CO / L {
                    let v = add(acc[i][j], part[i][j]);
                    let v = if relu { max(v, zero()) } else { v };
                    store(yp.add(r[i] * CO + j * L), v);
                }
            }
        }

        /// `recurrence` with f32 weights, `ROWS` rows per step (then one at a time).
        #[target_feature(enable = $feat)]
        unsafe fn recurrence_rows<const CI: usize, const CO: usize>(args: RecArgs<'_, '_>) {
            let RecArgs { op, a, p1, p2, cur, w, y, relu } = args;
            let DenseWeights::F32(w) = w else { return };
            let (p1, yp) = (p1.as_ptr(), y.as_mut_ptr());
            let p2 = p2.map(|p| p.as_ptr());
            let cur = cur.map(|c| c.as_mut_ptr());
            let (cols, vals, order) = (op.offs.as_ptr(), op.vals.as_ptr(), op.order.as_ptr());
            let av = splat(a);
            let wreg = preload::<CI, CO>(DenseWeights::F32(w));
            let w = w.as_ptr();
            // Vectors, so that each row's part is aligned for the volatile stores.
            let mut tbuf = [zero(); MAX_CH / L * ROWS];
            let tb = tbuf.as_mut_ptr() as *mut f32;
            for g in &op.groups {
                let d = g.degree;
                let mut pos = g.start;
                macro_rules! blocks {
                    ($r:expr, $d:expr) => {
                        while g.end - pos >= $r {
                            let e = g.first + (pos - g.start) * d;
                            let (c, v) = (cols.add(e), vals.add(e));
                            rec_block::<CI, CO, { $r }, { $d }>(
                                order.add(pos),
                                c,
                                v,
                                d,
                                p1,
                                p2,
                                cur,
                                av,
                                w,
                                &wreg,
                                tb,
                                yp,
                                relu,
                            );
                            pos += $r;
                        }
                    };
                }
                // Mesh operators: mostly 5 to 7 entries per row (the diagonal included).
                match d {
                    5 => blocks!(ROWS, 5),
                    6 => blocks!(ROWS, 6),
                    7 => blocks!(ROWS, 7),
                    _ => blocks!(ROWS, 0),
                }
                blocks!(1, 0);
            }
        }

        /// See `super::recurrence_step`.
        #[target_feature(enable = $feat)]
        pub(super) unsafe fn recurrence<const CI: usize, const CO: usize>(args: RecArgs<'_, '_>) {
            match args.w {
                DenseWeights::F32(_) if ROWS > 1 => recurrence_rows::<CI, CO>(args),
                DenseWeights::F32(_) => recurrence_w::<CI, CO, false>(args),
                DenseWeights::Bf16Pairs(_) => recurrence_w::<CI, CO, true>(args),
            }
        }

        /// `recurrence` for one weight variant (`BF`: bf16 pairs).
        #[target_feature(enable = $feat)]
        unsafe fn recurrence_w<const CI: usize, const CO: usize, const BF: bool>(
            args: RecArgs<'_, '_>,
        ) {
            let RecArgs { op, a, p1, p2, cur, w, y, relu } = args;
            let (p1, yp) = (p1.as_ptr(), y.as_mut_ptr());
            let p2 = p2.map(|p| p.as_ptr());
            let cur = cur.map(|c| c.as_mut_ptr());
            let (cols, vals, order) = (op.offs.as_ptr(), op.vals.as_ptr(), op.order.as_ptr());
            let av = splat(a);
            let wreg = preload::<CI, CO>(w);
            let mut tbuf = [0.0f32; MAX_CH];
            for g in &op.groups {
                for pos in g.start..g.end {
                    let r = *order.add(pos) as usize;
                    let e = g.first + (pos - g.start) * g.degree;
                    let s = sparse::<CI>(cols.add(e), vals.add(e), g.degree, p1);
                    let tp = match cur {
                        Some(c) => c.add(r * CI),
                        None => tbuf.as_mut_ptr(),
                    };
                    for j in 0..CI / L {
                        let t = match p2 {
                            Some(p2) => fma(av, s[j], sub(zero(), load(p2.add(r * CI + j * L)))),
                            None => mul(av, s[j]),
                        };
                        store(tp.add(j * L), t);
                    }
                    let yr = yp.add(r * CO);
                    let mut acc = [zero(); MAX_CH / L];
                    for j in 0..CO / L {
                        acc[j] = load(yr.add(j * L));
                    }
                    dense::<CI, CO, BF>(tp, w, &wreg, &mut acc);
                    for j in 0..CO / L {
                        let v = if relu { max(acc[j], zero()) } else { acc[j] };
                        store(yr.add(j * L), v);
                    }
                }
            }
        }

        /// See `super::series_step`.
        #[target_feature(enable = $feat)]
        pub(super) unsafe fn series<const CI: usize, const CO: usize>(args: SerArgs<'_, '_>) {
            match args.w {
                DenseWeights::F32(_) => series_w::<CI, CO, false>(args),
                DenseWeights::Bf16Pairs(_) => series_w::<CI, CO, true>(args),
            }
        }

        /// `series` for one weight variant (`BF`: bf16 pairs).
        #[target_feature(enable = $feat)]
        unsafe fn series_w<const CI: usize, const CO: usize, const BF: bool>(
            args: SerArgs<'_, '_>,
        ) {
            let SerArgs { op, a, n1, n2, bias, x, w, out, relu } = args;
            let (xp, op_out) = (x.as_ptr(), out.as_mut_ptr());
            let (n1, n2) = (n1.map(|p| p.as_ptr()), n2.map(|p| p.as_ptr()));
            let (cols, vals, order) = (op.offs.as_ptr(), op.vals.as_ptr(), op.order.as_ptr());
            let av = splat(a);
            let wreg = preload::<CI, CO>(w);
            let mut bv = [zero(); MAX_CH / L];
            if let Some(b) = bias {
                for j in 0..CO / L {
                    bv[j] = load(b.as_ptr().add(j * L));
                }
            }
            for g in &op.groups {
                for pos in g.start..g.end {
                    let r = *order.add(pos) as usize;
                    let mut acc = match n1 {
                        Some(n1) => {
                            let e = g.first + (pos - g.start) * g.degree;
                            let mut s = sparse::<CO>(cols.add(e), vals.add(e), g.degree, n1);
                            for j in 0..CO / L {
                                s[j] = mul(av, s[j]);
                            }
                            s
                        }
                        None => [zero(); MAX_CH / L],
                    };
                    for j in 0..CO / L {
                        if let Some(n2) = n2 {
                            acc[j] = sub(acc[j], load(n2.add(r * CO + j * L)));
                        }
                        acc[j] = add(acc[j], bv[j]);
                    }
                    dense::<CI, CO, BF>(xp.add(r * CI), w, &wreg, &mut acc);
                    let orow = op_out.add(r * CO);
                    for j in 0..CO / L {
                        let v = if relu { max(acc[j], zero()) } else { acc[j] };
                        store(orow.add(j * L), v);
                    }
                }
            }
        }

        /// Rows per block of `dense_block`.
        const DENSE_ROWS: usize = 4;

        /// `y = x W` for `R` rows from zero, f32 weights: two accumulators per row (even and
        /// odd input channels) and `R` rows interleaved, so that `2 R` independent chains hide
        /// the FMA latency with one add per row (`dense`'s four accumulators need three).
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn dense_block<const CI: usize, const CO: usize, const R: usize>(
            x: *const f32,
            w: *const f32,
            wreg: &[V; WREG],
            y: *mut f32,
        ) {
            let mut acc = [[[zero(); MAX_CH / L]; 2]; R];
            for base in (0..CI).step_by(16) {
                // Unrolled by hand (LLVM keeps the loop otherwise, and `wreg` on the stack).
                unroll16!(q, {
                    let c = base + q;
                    for i in 0..R {
                        let b = splat(*x.add(i * CI + c));
                        for j in 0..CO / L {
                            let wv = if CI * CO / L <= WREG {
                                wreg[c * (CO / L) + j]
                            } else {
                                load(w.add(c * CO + j * L))
                            };
                            acc[i][q % 2][j] = fma(b, wv, acc[i][q % 2][j]);
                        }
                    }
                });
            }
            for i in 0..R {
                for j in 0..CO / L {
                    store(y.add(i * CO + j * L), add(acc[i][0][j], acc[i][1][j]));
                }
            }
        }

        /// See `super::dense_product`: f32 weights in registers, `DENSE_ROWS` rows per block
        /// (then one at a time); bf16 pairs by the level's `dense_bf16_rows`.
        #[target_feature(enable = $feat)]
        pub(super) unsafe fn dense_rows<const CI: usize, const CO: usize>(args: DenseArgs<'_, '_>) {
            let DenseArgs { x, n, w, y } = args;
            let (xp, yp) = (x.as_ptr(), y.as_mut_ptr());
            let wf = match w {
                DenseWeights::F32(wf) => wf,
                DenseWeights::Bf16Pairs(wb) => {
                    return dense_bf16_rows::<CI, CO>(xp, n, wb.as_ptr(), yp);
                }
            };
            let wreg = preload::<CI, CO>(w);
            let mut r = 0;
            while r + DENSE_ROWS <= n {
                dense_block::<CI, CO, DENSE_ROWS>(
                    xp.add(r * CI),
                    wf.as_ptr(),
                    &wreg,
                    yp.add(r * CO),
                );
                r += DENSE_ROWS;
            }
            for r in r..n {
                let mut acc = [zero(); MAX_CH / L];
                dense::<CI, CO, false>(xp.add(r * CI), w, &wreg, &mut acc);
                for j in 0..CO / L {
                    store(yp.add(r * CO + j * L), acc[j]);
                }
            }
        }

        /// `R` rows of one degree group of `upsampled_series`: `D` (fixed when > 0, else `deg`)
        /// operator entries and `DU` (likewise, else `du`) up-sampling entries per row.
        #[target_feature(enable = $feat)]
        #[inline]
        #[allow(clippy::too_many_arguments)]
        unsafe fn up_block<
            const CO: usize,
            const R: usize,
            const D: usize,
            const DU: usize,
            const ZS: bool,
        >(
            rows: *const u32,
            cols: *const u32,
            vals: *const f32,
            deg: usize,
            ucols: *const u32,
            uvals: *const f32,
            du: usize,
            n1: Option<*const f32>,
            n2: Option<*const f32>,
            z: *const f32,
            zs: usize,
            av: V,
            bv: &[V; MAX_CH / L],
            out: *mut f32,
            relu: bool,
        ) {
            let deg = if n1.is_none() {
                0
            } else if D > 0 {
                D
            } else {
                deg
            };
            let du = if DU > 0 { DU } else { du };
            let mut r = [0usize; R];
            for (i, ri) in r.iter_mut().enumerate() {
                *ri = *rows.add(i) as usize;
            }
            // Operator sums in two partial sums (even and odd entries), up-sampling in a third.
            let mut s = [[zero(); MAX_CH / L]; R];
            let mut so = [[zero(); MAX_CH / L]; R];
            let mut su = [[zero(); MAX_CH / L]; R];
            if let Some(n1) = n1 {
                let mut e = 0;
                while e + 2 <= deg {
                    for i in 0..R {
                        let (c, v) = (cols.add(i * deg + e), vals.add(i * deg + e));
                        let u0 = *c as usize * (CO / ROW_UNIT);
                        let u1 = *c.add(1) as usize * (CO / ROW_UNIT);
                        let (a0, a1) = (splat(*v), splat(*v.add(1)));
                        for j in 0..CO / L {
                            s[i][j] = fma(a0, load(n1.add(u0 + j * L)), s[i][j]);
                            so[i][j] = fma(a1, load(n1.add(u1 + j * L)), so[i][j]);
                        }
                    }
                    e += 2;
                }
                if e < deg {
                    for i in 0..R {
                        let u = *cols.add(i * deg + e) as usize * (CO / ROW_UNIT);
                        let a = splat(*vals.add(i * deg + e));
                        for j in 0..CO / L {
                            s[i][j] = fma(a, load(n1.add(u + j * L)), s[i][j]);
                        }
                    }
                }
            }
            for e in 0..du {
                for i in 0..R {
                    // `ZS`: rows of `z` are `CO` apart (the decoder's case), else `zs`.
                    let off = *ucols.add(i * du + e) as usize;
                    let u = if ZS { off * (CO / ROW_UNIT) } else { off / ROW_UNIT * zs };
                    let a = splat(*uvals.add(i * du + e));
                    for j in 0..CO / L {
                        su[i][j] = fma(a, load(z.add(u + j * L)), su[i][j]);
                    }
                }
            }
            for i in 0..R {
                let orow = out.add(r[i] * CO);
                for j in 0..CO / L {
                    let mut acc = mul(av, add(s[i][j], so[i][j]));
                    if let Some(n2) = n2 {
                        acc = sub(acc, load(n2.add(r[i] * CO + j * L)));
                    }
                    let v = add(add(acc, su[i][j]), bv[j]);
                    let v = if relu { max(v, zero()) } else { v };
                    store(orow.add(j * L), v);
                }
            }
        }

        /// See `super::upsampled_series_step`: `ROWS` rows per step (then one at a time).
        #[target_feature(enable = $feat)]
        pub(super) unsafe fn upsampled_series<const CO: usize>(args: UpArgs<'_, '_>) {
            let UpArgs { op, up, a, n1, n2, bias, z, z_stride, out, relu } = args;
            let (zp, op_out) = (z.as_ptr(), out.as_mut_ptr());
            let n1 = n1.map(|p| p.as_ptr());
            // In place, each row's previous value is read before the row is stored.
            let n2 = match n2 {
                super::Subtract::Nothing => None,
                super::Subtract::Signal(p) => Some(p.as_ptr()),
                super::Subtract::InPlace => Some(op_out as *const f32),
            };
            let (cols, vals, order) = (op.offs.as_ptr(), op.vals.as_ptr(), op.order.as_ptr());
            let (ucols, uvals, du) = (up.offs.as_ptr(), up.vals.as_ptr(), up.degree);
            let av = splat(a);
            let mut bv = [zero(); MAX_CH / L];
            if let Some(b) = bias {
                for j in 0..CO / L {
                    bv[j] = load(b.as_ptr().add(j * L));
                }
            }
            for g in &op.groups {
                let d = g.degree;
                let mut pos = g.start;
                macro_rules! blocks {
                    ($r:expr, $d:expr, $du:expr, $zs:expr) => {
                        while g.end - pos >= $r {
                            let e = g.first + (pos - g.start) * d;
                            up_block::<CO, { $r }, { $d }, { $du }, { $zs }>(
                                order.add(pos),
                                cols.add(e),
                                vals.add(e),
                                d,
                                ucols.add(pos * du),
                                uvals.add(pos * du),
                                du,
                                n1,
                                n2,
                                zp,
                                z_stride,
                                av,
                                &bv,
                                op_out,
                                relu,
                            );
                            pos += $r;
                        }
                    };
                }
                // Mesh operators: mostly 5 to 7 entries per row; barycentric up-sampling: 3;
                // the decoder's `z` rows are `CO` apart.
                if z_stride == CO {
                    match (d, du) {
                        (5, 3) => blocks!(ROWS, 5, 3, true),
                        (6, 3) => blocks!(ROWS, 6, 3, true),
                        (7, 3) => blocks!(ROWS, 7, 3, true),
                        _ => blocks!(ROWS, 0, 0, true),
                    }
                    blocks!(1, 0, 0, true);
                } else {
                    blocks!(ROWS, 0, 0, false);
                    blocks!(1, 0, 0, false);
                }
            }
        }
    };
}

/// The bf16 pair step emulated with f32 FMAs (identical numbers to `vdpbf16ps` for normal
/// values): per pair `c2`, the odd channel's product first, then the even one's, into the
/// accumulator of the pair's parity. `round` rounds one lane vector of `t` to bf16.
macro_rules! emulated_dense_bf16 {
    ($feat:literal) => {
        /// `acc`/`part` `+= round_bf16(t) W` with `W` as bf16 pairs, emulated.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn dense_bf16<const CI: usize, const CO: usize>(
            t: *const f32,
            w: *const u32,
            wreg: &[V; 16],
            acc: &mut [V; MAX_CH / L],
            part: &mut [V; MAX_CH / L],
        ) {
            let mut tb = [0.0f32; MAX_CH];
            for c in 0..CI {
                tb[c] = super::round_bf16(*t.add(c));
            }
            for c2 in 0..CI / 2 {
                let (bo, be) = (splat(tb[2 * c2 + 1]), splat(tb[2 * c2]));
                for j in 0..CO / L {
                    let (wo, we) = if CI * CO / 2 / L <= 16 {
                        widen_pairs(wreg[c2 * (CO / L) + j])
                    } else {
                        widen_pairs(load(w.add(c2 * CO + j * L) as *const f32))
                    };
                    if c2 % 2 == 0 {
                        acc[j] = fma(be, we, fma(bo, wo, acc[j]));
                    } else {
                        part[j] = fma(be, we, fma(bo, wo, part[j]));
                    }
                }
            }
        }
    };
}

/// A level's `dense_bf16` row by row over `n` rows, as a function `$name` (the default
/// `dense_bf16_rows`).
macro_rules! rowwise_dense_bf16_rows {
    ($feat:literal, $name:ident) => {
        /// `y = round_bf16(x) W` for `n` rows (`dense_product`'s bf16 case), row by row.
        #[target_feature(enable = $feat)]
        unsafe fn $name<const CI: usize, const CO: usize>(
            x: *const f32,
            n: usize,
            w: *const u32,
            y: *mut f32,
        ) {
            let mut wreg = [zero(); 16];
            if CI * CO / 2 / L <= 16 {
                for (i, v) in wreg.iter_mut().enumerate().take(CI * CO / 2 / L) {
                    *v = load(w.add(i * L) as *const f32);
                }
            }
            for r in 0..n {
                let (mut acc, mut part) = ([zero(); MAX_CH / L], [zero(); MAX_CH / L]);
                dense_bf16::<CI, CO>(x.add(r * CI), w, &wreg, &mut acc, &mut part);
                for j in 0..CO / L {
                    store(y.add(r * CO + j * L), add(acc[j], part[j]));
                }
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::super::avx512::{add, fma, load, max, mul, splat, store, sub, zero, L, V};
    use core::arch::x86_64::*;

    /// `L` bf16 pairs (the bits of `v`) as (odd, even) f32 vectors.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl")]
    #[inline]
    unsafe fn widen_pairs(v: V) -> (V, V) {
        let v = _mm512_castps_si512(v);
        let hi = _mm512_and_si512(v, _mm512_set1_epi32(0xffff_0000u32 as i32));
        (_mm512_castsi512_ps(hi), _mm512_castsi512_ps(_mm512_slli_epi32::<16>(v)))
    }
    /// Rows per step of the f32 recurrence (1: the one-row loop).
    const ROWS: usize = 4;
    emulated_dense_bf16!("avx512f,avx512bw,avx512vl");
    rowwise_dense_bf16_rows!("avx512f,avx512bw,avx512vl", dense_bf16_rowwise);
    cheb_level!("avx512f,avx512bw,avx512vl");

    /// `round_bf16` of every lane (nearest even; a NaN keeps its sign and top payload bits and
    /// is made quiet), as f32 values with the low 16 bits zero.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl")]
    #[inline]
    pub(super) unsafe fn round_bf16_lanes(v: V) -> V {
        let b = _mm512_castps_si512(v);
        let lsb = _mm512_and_si512(_mm512_srli_epi32::<16>(b), _mm512_set1_epi32(1));
        let up = _mm512_add_epi32(_mm512_add_epi32(b, _mm512_set1_epi32(0x7fff)), lsb);
        // NaN lanes take `b | quiet bit` instead of the rounding sum.
        let nan = _mm512_cmp_ps_mask::<_CMP_UNORD_Q>(v, v);
        let up = _mm512_mask_or_epi32(up, nan, b, _mm512_set1_epi32(0x0040_0000));
        _mm512_castsi512_ps(_mm512_and_si512(up, _mm512_set1_epi32(0xffff_0000u32 as i32)))
    }

    /// Rows per block of `dense_bf16_rows`.
    const BF16_ROWS: usize = 4;

    /// `y = round_bf16(x) W` for `n` rows with `W` as bf16 pairs, emulated with f32 FMAs in
    /// `dense_bf16`'s order per row (per pair the odd channel's product, then the even one's,
    /// into the accumulator of the pair's parity; then the two summed): bit-identical to it,
    /// but `BF16_ROWS` rows at a time (`2 BF16_ROWS` independent chains), the rows rounded by
    /// vector, and the widened weights kept in registers when they fit.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl")]
    pub(super) unsafe fn dense_bf16_rows<const CI: usize, const CO: usize>(
        x: *const f32,
        n: usize,
        w: *const u32,
        y: *mut f32,
    ) {
        const R: usize = BF16_ROWS;
        const MAX: usize = super::MAX_CH;
        // Widened weights (odd, even) per pair and output vector, when all fit in 16 vectors.
        let fits = CI * CO / L <= 16;
        let mut wide = [(zero(), zero()); 8];
        if fits {
            for (i, v) in wide.iter_mut().enumerate().take(CI * CO / 2 / L) {
                *v = widen_pairs(load(w.add(i * L) as *const f32));
            }
        }
        // The rounded rows, read back by broadcast loads (aligned vectors).
        let mut tb = [zero(); MAX / L * BF16_ROWS];
        let t = tb.as_mut_ptr() as *mut f32;
        let mut r = 0;
        while r + R <= n {
            for i in 0..R {
                for j in 0..CI / L {
                    let v = round_bf16_lanes(load(x.add((r + i) * CI + j * L)));
                    // Volatile: LLVM would otherwise forward the vector into shuffles.
                    core::ptr::write_volatile(t.add(i * MAX + j * L) as *mut V, v);
                }
            }
            let mut acc = [[zero(); MAX / L]; R];
            let mut part = [[zero(); MAX / L]; R];
            macro_rules! pair {
                ($c2:expr) => {
                    let c2: usize = $c2;
                    if c2 < CI / 2 {
                        for i in 0..R {
                            let bo = splat(*t.add(i * MAX + 2 * c2 + 1));
                            let be = splat(*t.add(i * MAX + 2 * c2));
                            for j in 0..CO / L {
                                let (wo, we) = if fits {
                                    wide[c2 * (CO / L) + j]
                                } else {
                                    widen_pairs(load(w.add(c2 * CO + j * L) as *const f32))
                                };
                                if c2 % 2 == 0 {
                                    acc[i][j] = fma(be, we, fma(bo, wo, acc[i][j]));
                                } else {
                                    part[i][j] = fma(be, we, fma(bo, wo, part[i][j]));
                                }
                            }
                        }
                    }
                };
            }
            // Unrolled by hand (constant indices keep `wide` in registers).
            pair!(0);
            pair!(1);
            pair!(2);
            pair!(3);
            pair!(4);
            pair!(5);
            pair!(6);
            pair!(7);
            pair!(8);
            pair!(9);
            pair!(10);
            pair!(11);
            pair!(12);
            pair!(13);
            pair!(14);
            pair!(15);
            for i in 0..R {
                for j in 0..CO / L {
                    store(y.add((r + i) * CO + j * L), add(acc[i][j], part[i][j]));
                }
            }
            r += R;
        }
        dense_bf16_rowwise::<CI, CO>(x.add(r * CI), n - r, w, y.add(r * CO));
    }

    /// `y = x W + b` for `blocks` blocks of 16 vertices, `x` `[16 blocks, 16]`, `W` `[16, 3]`,
    /// `y` `[16 blocks, 3]`: each block's 16x16 values are transposed in registers (channel `c`
    /// of the 16 vertices in one vector), the three outputs accumulated per vertex lane in
    /// channel order, and interleaved back to `[vertex, 3]`.
    ///
    /// # Safety
    /// AVX-512F/BW/VL must be available; `x` must hold `256 blocks`, `y` `48 blocks` values and
    /// `w` 48.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl")]
    pub(super) unsafe fn vertex_map_16x3(
        x: *const f32,
        blocks: usize,
        w: *const f32,
        b: [f32; 3],
        y: *mut f32,
    ) {
        // Output vector q, lane l holds flat value f = 16 q + l = 3 v + o: vertex v of output
        // o. First pick outputs 0 and 1 (acc0 lane v, acc1 lane 16 + v), then output 2.
        let mut first = [[0i32; 16]; 3];
        let mut second = [[0i32; 16]; 3];
        for q in 0..3 {
            for l in 0..16 {
                let f = 16 * q + l;
                let (v, o) = ((f / 3) as i32, f % 3);
                first[q][l] = if o == 1 { 16 + v } else { v };
                second[q][l] = if o == 2 { 16 + v } else { l as i32 };
            }
        }
        let load_idx = |a: &[i32; 16]| _mm512_loadu_si512(a.as_ptr() as *const _);
        let (f0, f1, f2) = (load_idx(&first[0]), load_idx(&first[1]), load_idx(&first[2]));
        let (s0, s1, s2) = (load_idx(&second[0]), load_idx(&second[1]), load_idx(&second[2]));
        for blk in 0..blocks {
            let xb = x.add(blk * 256);
            let mut r = [_mm512_setzero_ps(); 16];
            for (i, ri) in r.iter_mut().enumerate() {
                *ri = _mm512_loadu_ps(xb.add(16 * i));
            }
            // Stage 1-2: within 128-bit lanes; t2[4g + m] lane k = column 4k + m of rows
            // 4g .. 4g + 3.
            let mut t1 = [_mm512_setzero_ps(); 16];
            for i in 0..8 {
                t1[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
                t1[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
            }
            let mut t2 = [_mm512_setzero_ps(); 16];
            for g in 0..4 {
                let pd = |v: __m512| _mm512_castps_pd(v);
                let (a0, a1) = (pd(t1[4 * g]), pd(t1[4 * g + 1]));
                let (a2, a3) = (pd(t1[4 * g + 2]), pd(t1[4 * g + 3]));
                t2[4 * g] = _mm512_castpd_ps(_mm512_unpacklo_pd(a0, a2));
                t2[4 * g + 1] = _mm512_castpd_ps(_mm512_unpackhi_pd(a0, a2));
                t2[4 * g + 2] = _mm512_castpd_ps(_mm512_unpacklo_pd(a1, a3));
                t2[4 * g + 3] = _mm512_castpd_ps(_mm512_unpackhi_pd(a1, a3));
            }
            // Stage 3-4: across 128-bit lanes; col[c] = channel c of the 16 vertices.
            let mut col = [_mm512_setzero_ps(); 16];
            for m in 0..4 {
                let e01_02 = _mm512_shuffle_f32x4::<0x88>(t2[m], t2[4 + m]);
                let e01_13 = _mm512_shuffle_f32x4::<0xdd>(t2[m], t2[4 + m]);
                let e23_02 = _mm512_shuffle_f32x4::<0x88>(t2[8 + m], t2[12 + m]);
                let e23_13 = _mm512_shuffle_f32x4::<0xdd>(t2[8 + m], t2[12 + m]);
                col[m] = _mm512_shuffle_f32x4::<0x88>(e01_02, e23_02);
                col[8 + m] = _mm512_shuffle_f32x4::<0xdd>(e01_02, e23_02);
                col[4 + m] = _mm512_shuffle_f32x4::<0x88>(e01_13, e23_13);
                col[12 + m] = _mm512_shuffle_f32x4::<0xdd>(e01_13, e23_13);
            }
            let mut acc = [_mm512_set1_ps(b[0]), _mm512_set1_ps(b[1]), _mm512_set1_ps(b[2])];
            for (c, cv) in col.iter().enumerate() {
                for (o, a) in acc.iter_mut().enumerate() {
                    *a = _mm512_fmadd_ps(*cv, _mm512_set1_ps(*w.add(3 * c + o)), *a);
                }
            }
            let yb = y.add(blk * 48);
            let out = |fi, si| {
                let p = _mm512_permutex2var_ps(acc[0], fi, acc[1]);
                _mm512_permutex2var_ps(p, si, acc[2])
            };
            _mm512_storeu_ps(yb, out(f0, s0));
            _mm512_storeu_ps(yb.add(16), out(f1, s1));
            _mm512_storeu_ps(yb.add(32), out(f2, s2));
        }
    }
}

/// AVX-512 with `vdpbf16ps` for the bf16 mode (the f32 mode never reaches this module).
#[cfg(target_arch = "x86_64")]
mod avx512bf16 {
    use super::super::avx512::{add, fma, load, max, mul, splat, store, sub, zero, L, V};
    use core::arch::x86_64::*;

    /// `acc`/`part` `+= bf16(t) W` by `vdpbf16ps` (pairs of input channels).
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
    #[inline]
    unsafe fn dense_bf16<const CI: usize, const CO: usize>(
        t: *const f32,
        w: *const u32,
        wreg: &[V; 16],
        acc: &mut [V; super::MAX_CH / L],
        part: &mut [V; super::MAX_CH / L],
    ) {
        // t rounded to bf16 (nearest even), CI / 2 pairs.
        let mut pairs = [0u32; super::MAX_CH / 2];
        for j in 0..CI / L {
            let h = _mm512_cvtneps_pbh(_mm512_loadu_ps(t.add(j * L)));
            // SAFETY: `__m256bh` and `__m256i` are both 256 bits of plain data.
            let h: __m256i = core::mem::transmute(h);
            _mm256_storeu_si256(pairs.as_mut_ptr().add(j * L / 2) as *mut __m256i, h);
        }
        for c2 in 0..CI / 2 {
            // SAFETY: `__m512i` and `__m512bh` are both 512 bits of plain data.
            let a: __m512bh = core::mem::transmute(_mm512_set1_epi32(pairs[c2] as i32));
            for j in 0..CO / L {
                let wv = if CI * CO / 2 / L <= 16 {
                    _mm512_castps_si512(wreg[c2 * (CO / L) + j])
                } else {
                    _mm512_loadu_si512(w.add(c2 * CO + j * L) as *const _)
                };
                // SAFETY: as above.
                let b: __m512bh = core::mem::transmute(wv);
                if c2 % 2 == 0 {
                    acc[j] = _mm512_dpbf16_ps(acc[j], a, b);
                } else {
                    part[j] = _mm512_dpbf16_ps(part[j], a, b);
                }
            }
        }
    }
    /// Rows per step of the f32 recurrence (1: the one-row loop).
    const ROWS: usize = 1;
    // The coarse products take the emulation: `vdpbf16ps` (32 multiply-adds) issues at about
    // 0.47 per cycle here against 1.9 f32 FMAs (16), so two FMAs per pair are twice as fast
    // (docs/KERNELS.md), with the same numbers (normal values).
    use super::avx512::dense_bf16_rows;
    cheb_level!("avx512f,avx512bw,avx512vl,avx512bf16");
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::super::avx2::{add, fma, load, max, mul, splat, store, sub, zero, L, V};
    use core::arch::x86_64::*;

    /// `L` bf16 pairs (the bits of `v`) as (odd, even) f32 vectors.
    #[target_feature(enable = "avx2,fma,f16c")]
    #[inline]
    unsafe fn widen_pairs(v: V) -> (V, V) {
        let v = _mm256_castps_si256(v);
        let hi = _mm256_and_si256(v, _mm256_set1_epi32(0xffff_0000u32 as i32));
        (_mm256_castsi256_ps(hi), _mm256_castsi256_ps(_mm256_slli_epi32::<16>(v)))
    }
    /// Rows per step of the f32 recurrence (1: the one-row loop).
    const ROWS: usize = 2;
    emulated_dense_bf16!("avx2,fma,f16c");
    rowwise_dense_bf16_rows!("avx2,fma,f16c", dense_bf16_rows);
    cheb_level!("avx2,fma,f16c");
}

#[cfg(target_arch = "aarch64")]
mod neon {
    use super::super::neon::{add, fma, load, max, mul, splat, store, sub, zero, L, V};
    use core::arch::aarch64::*;

    /// `L` bf16 pairs (the bits of `v`) as (odd, even) f32 vectors.
    #[target_feature(enable = "neon")]
    #[inline]
    unsafe fn widen_pairs(v: V) -> (V, V) {
        let v = vreinterpretq_u32_f32(v);
        let hi = vandq_u32(v, vdupq_n_u32(0xffff_0000));
        (vreinterpretq_f32_u32(hi), vreinterpretq_f32_u32(vshlq_n_u32::<16>(v)))
    }
    /// Rows per step of the f32 recurrence (1: the one-row loop).
    const ROWS: usize = 1;
    emulated_dense_bf16!("neon");
    rowwise_dense_bf16_rows!("neon", dense_bf16_rows);
    cheb_level!("neon");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx512_bf16_rounding_matches_round_bf16() {
        if !Isa::Avx512.is_available() {
            return;
        }
        let mut values = vec![
            0.0f32,
            -0.0,
            1.0,
            f32::MAX,
            f32::MIN,
            f32::MIN_POSITIVE,
            1e-40,
            -1e-45,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
            f32::from_bits(0x7f80_0001),
            f32::from_bits(0xff81_2345),
            f32::from_bits(0x3f80_8000),
            f32::from_bits(0x3f81_8000),
            f32::from_bits(0x3f80_8001),
            f32::from_bits(0x3f80_7fff),
            f32::from_bits(0x7f7f_8000),
        ];
        let mut x = 0x1234_5678u32;
        while values.len() % 16 != 0 || values.len() < 4096 {
            x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            values.push(f32::from_bits(x));
        }
        for chunk in values.chunks_exact(16) {
            let mut got = [0.0f32; 16];
            // SAFETY: the features were detected above; 16 values are read and written.
            unsafe {
                use core::arch::x86_64::*;
                let v = avx512::round_bf16_lanes(_mm512_loadu_ps(chunk.as_ptr()));
                _mm512_storeu_ps(got.as_mut_ptr(), v);
            }
            for (g, &v) in got.iter().zip(chunk) {
                assert_eq!(g.to_bits(), round_bf16(v).to_bits(), "{v:e} ({:#010x})", v.to_bits());
            }
        }
    }

    #[test]
    fn layouts_refuse_malformed_structure() {
        let good = Csr {
            rows: 2,
            cols: 2,
            indptr: vec![0, 1, 2],
            indices: vec![1, 0],
            values: vec![0.5, 0.5],
        };
        let op = ChebOperator::from_csr(&good).unwrap();
        assert!(UpsampleOperator::new(&op, &good).is_ok());
        let broken = [
            Csr { indptr: vec![0, 2, 1], ..good.clone() },
            Csr { indptr: vec![1, 1, 2], ..good.clone() },
            Csr { indptr: vec![0, 2], ..good.clone() },
            Csr { indices: vec![1], ..good.clone() },
        ];
        for m in &broken {
            let op_err = ChebOperator::from_csr(m).err().map(|e| e.to_string());
            let up_err = UpsampleOperator::new(&op, m).err().map(|e| e.to_string());
            for err in [op_err, up_err] {
                assert!(err.unwrap_or_default().contains("malformed CSR structure"), "{m:?}");
            }
        }
    }

    #[test]
    fn row_offsets_fit_u32_exactly() {
        let last = u32::MAX as usize / ROW_UNIT;
        assert!(row_offsets_fit(0) && row_offsets_fit(6890) && row_offsets_fit(last));
        assert!(!row_offsets_fit(last + 1) && !row_offsets_fit(usize::MAX));
        assert_eq!(row_offsets(&[0, 1, last as u32]), [0, 16, (last * ROW_UNIT) as u32]);
    }
}
