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
//! The operator is laid out at load (by the decoder's `ChebOperator`) and read here as
//! [`ChebRows`]: rows grouped by their number of entries, so that the inner loop over a row's
//! entries has the same trip count for a whole group (predictable branches) and rows are
//! handled in any order (each output row is independent). The kernels take these borrowed
//! layouts of plain slices ([`ChebRows`], [`UpRows`]; the entry points take anything that
//! converts into them, such as `&decoder::ChebOperator`); `kernels` never depends on `decoder`.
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

use super::{Isa, Kernels};
use crate::error::{Error, Result};
use half::bf16;
use scalar::{scalar_dense_rows, scalar_recurrence, scalar_series, scalar_upsampled_series};
use std::marker::PhantomData;

#[macro_use]
mod generic;
mod scalar;

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
#[cfg(target_arch = "x86_64")]
mod avx512bf16;
#[cfg(target_arch = "aarch64")]
mod neon;
#[cfg(test)]
mod tests;

/// The SIMD kernels address a signal's rows by offsets stored as `column * ROW_UNIT` floats
/// (the row's start in a 16-channel signal; doubled in registers for 32 channels), so that the
/// address is one scaled-index operand instead of a shift and an add per entry (measured ~7 %
/// of the sparse loop).
pub const ROW_UNIT: usize = 16;

/// Rows `order[start..end]` of a [`ChebRows`] have `degree` entries each, from entry `first`
/// on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RowGroup {
    /// Entries per row.
    pub degree: usize,
    /// First position in the row order.
    pub start: usize,
    /// One past the last position in the row order.
    pub end: usize,
    /// Index of the group's first entry.
    pub first: usize,
}

/// A square sparse operator `[rows, rows]` as the fused kernels read it, borrowed from its
/// owner (the decoder's `ChebOperator`): rows grouped by their number of entries, so that the
/// inner loop over a row's entries has the same trip count for a whole group; each row's
/// entries contiguous, stored as row offsets (`column * ROW_UNIT`) and values.
///
/// A value is either checked by [`ChebRows::new`] or vouched for by the caller of
/// [`ChebRows::new_unchecked`]: the SIMD kernels read the signals at these offsets without
/// further bounds checks.
#[derive(Clone, Copy, Debug)]
pub struct ChebRows<'a> {
    rows: usize,
    /// Row ids in processing order (a permutation of `0..rows`).
    order: &'a [u32],
    /// The groups of rows with the same entry count, one after the other, covering `order`.
    groups: &'a [RowGroup],
    /// Each entry's column times [`ROW_UNIT`] (columns `< rows`).
    offs: &'a [u32],
    /// Value of each entry.
    vals: &'a [f32],
}

/// Whether every offset is `column * ROW_UNIT` with `column < columns`.
fn offsets_in_range(offs: &[u32], columns: usize) -> bool {
    offs.iter().all(|&o| (o as usize).is_multiple_of(ROW_UNIT) && (o as usize) / ROW_UNIT < columns)
}

impl<'a> ChebRows<'a> {
    /// Checks the layout: `order` a permutation of `0..rows`; `groups` one after the other over
    /// all of `order`, their entries one after the other over all of `offs`; one value per
    /// offset; every offset `column * ROW_UNIT` with `column < rows`. O(rows + entries).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming the first violated condition.
    pub fn new(
        rows: usize,
        order: &'a [u32],
        groups: &'a [RowGroup],
        offs: &'a [u32],
        vals: &'a [f32],
    ) -> Result<ChebRows<'a>> {
        let bad = |what: &str| Err(Error::InvalidArgument(format!("Chebyshev rows: {what}")));
        let mut seen = vec![false; rows];
        for &r in order {
            match seen.get_mut(r as usize) {
                Some(s) if !*s => *s = true,
                _ => return bad("the row order is not a permutation"),
            }
        }
        if order.len() != rows {
            return bad("the row order is not a permutation");
        }
        let (mut pos, mut entry) = (0usize, 0usize);
        for g in groups {
            let entries = (g.end.checked_sub(g.start)).and_then(|n| n.checked_mul(g.degree));
            match entries {
                Some(n) if g.start == pos && g.first == entry => {
                    (pos, entry) = (g.end, entry.saturating_add(n));
                }
                _ => return bad("the groups do not cover the rows one after the other"),
            }
        }
        if pos != rows || entry != offs.len() {
            return bad("the groups do not cover the rows and entries");
        }
        if vals.len() != offs.len() {
            return bad("not one value per entry");
        }
        if !offsets_in_range(offs, rows) {
            return bad("an entry's row offset is not a column times ROW_UNIT in range");
        }
        Ok(ChebRows { rows, order, groups, offs, vals })
    }

    /// The layout without the checks of [`ChebRows::new`].
    ///
    /// # Safety
    /// [`ChebRows::new`] must accept the same arguments (for instance: it accepted them when
    /// the owner was built, and they have not changed since).
    pub unsafe fn new_unchecked(
        rows: usize,
        order: &'a [u32],
        groups: &'a [RowGroup],
        offs: &'a [u32],
        vals: &'a [f32],
    ) -> ChebRows<'a> {
        ChebRows { rows, order, groups, offs, vals }
    }

    /// Number of rows (= columns).
    pub fn rows(&self) -> usize {
        self.rows
    }
}

/// An up-sampling matrix `U` `[rows, coarse]` as [`upsampled_series_step`] reads it, borrowed
/// from its owner (the decoder's `UpsampleOperator`): its rows in the processing order of one
/// [`ChebRows`], every row with the same number of entries (`degree`; the owner pads), each
/// entry as a row offset (`coarse column * ROW_UNIT`) and a value.
///
/// Checked by [`UpRows::new`] or vouched for by the caller of [`UpRows::new_unchecked`], as
/// for [`ChebRows`].
#[derive(Clone, Copy, Debug)]
pub struct UpRows<'a> {
    rows: usize,
    coarse: usize,
    /// Entries per row.
    degree: usize,
    /// Each entry's coarse column times [`ROW_UNIT`], `rows * degree` (columns `< coarse`).
    offs: &'a [u32],
    /// Value of each entry, `rows * degree`.
    vals: &'a [f32],
}

impl<'a> UpRows<'a> {
    /// Checks the layout: `rows * degree` offsets and values, every offset
    /// `column * ROW_UNIT` with `column < coarse`. O(entries).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming the first violated condition.
    pub fn new(
        rows: usize,
        coarse: usize,
        degree: usize,
        offs: &'a [u32],
        vals: &'a [f32],
    ) -> Result<UpRows<'a>> {
        let bad = |what: &str| Err(Error::InvalidArgument(format!("up-sampling rows: {what}")));
        if rows.checked_mul(degree) != Some(offs.len()) || vals.len() != offs.len() {
            return bad("not `rows * degree` entries and values");
        }
        if !offsets_in_range(offs, coarse) {
            return bad("an entry's row offset is not a coarse column times ROW_UNIT in range");
        }
        Ok(UpRows { rows, coarse, degree, offs, vals })
    }

    /// The layout without the checks of [`UpRows::new`].
    ///
    /// # Safety
    /// [`UpRows::new`] must accept the same arguments.
    pub unsafe fn new_unchecked(
        rows: usize,
        coarse: usize,
        degree: usize,
        offs: &'a [u32],
        vals: &'a [f32],
    ) -> UpRows<'a> {
        UpRows { rows, coarse, degree, offs, vals }
    }

    /// Fine vertex count (rows).
    pub fn rows(&self) -> usize {
        self.rows
    }
    /// Coarse vertex count (columns).
    pub fn coarse(&self) -> usize {
        self.coarse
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
            // the shapes, and `ChebRows` / `UpRows` guarantee (checked by their constructors)
            // their row order, groups and columns are in range, so the kernels' pointer reads
            // and writes stay inside the slices.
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
pub fn recurrence_step<'a>(
    kernels: &Kernels,
    op: impl Into<ChebRows<'a>>,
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
    let op = op.into();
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
pub fn series_step<'a>(
    kernels: &Kernels,
    op: impl Into<ChebRows<'a>>,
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
    let op = op.into();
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
/// (the decoder's `UpsampleOperator::new`).
///
/// # Panics
/// If `outputs` has no specialization (16 or 32), `up` has another row count than `op`, or a
/// length does not match.
#[allow(clippy::too_many_arguments)]
pub fn upsampled_series_step<'a>(
    kernels: &Kernels,
    op: impl Into<ChebRows<'a>>,
    up: impl Into<UpRows<'a>>,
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
    let v = out.len() / outputs.max(1);
    let shared = SharedRows::new(out);
    // SAFETY: `out` is borrowed mutably for the call, so no other thread touches it; `n1`, `n2`
    // and `z` are shared borrows, so nobody writes them. (A wrong length panics inside.)
    unsafe {
        upsampled_series_step_rows(
            kernels,
            op,
            up,
            outputs,
            a,
            n1,
            n2,
            bias,
            z,
            z_stride,
            shared,
            0..v,
            relu,
        )
    }
}

/// A `[V, out]` output signal whose rows several threads write at once, each its own rows (the
/// passes of [`upsampled_series_step_rows`]); made from the mutable borrow it holds.
#[derive(Clone, Copy, Debug)]
pub struct SharedRows<'a> {
    ptr: *mut f32,
    len: usize,
    _borrow: PhantomData<&'a mut [f32]>,
}

// SAFETY: a `SharedRows` is only written through `upsampled_series_step_rows`, whose contract
// makes the threads' rows disjoint; the values are plain `f32`.
unsafe impl Send for SharedRows<'_> {}
// SAFETY: as above.
unsafe impl Sync for SharedRows<'_> {}

impl<'a> SharedRows<'a> {
    /// Shares `out` for the duration of the borrow.
    pub fn new(out: &'a mut [f32]) -> SharedRows<'a> {
        SharedRows { ptr: out.as_mut_ptr(), len: out.len(), _borrow: PhantomData }
    }
}

/// [`upsampled_series_step`] for the rows at positions `rows` of the operator's row order only
/// (one part of a pass split over threads; positions, not row ids: `op`'s grouping order). Each
/// row is computed exactly as in the whole pass, so any split gives the same bits.
///
/// # Safety
/// While this runs, no other thread reads or writes `out`'s rows at these positions (other
/// calls may write rows at other positions), and nobody writes `n1`, `n2` or `z`.
///
/// # Panics
/// As [`upsampled_series_step`], and if `rows` is not within `0..=V`.
#[allow(clippy::too_many_arguments)]
pub unsafe fn upsampled_series_step_rows<'a>(
    kernels: &Kernels,
    op: impl Into<ChebRows<'a>>,
    up: impl Into<UpRows<'a>>,
    outputs: usize,
    a: f32,
    n1: Option<&[f32]>,
    n2: Subtract<'_>,
    bias: Option<&[f32]>,
    z: &[f32],
    z_stride: usize,
    out: SharedRows<'_>,
    rows: std::ops::Range<usize>,
    relu: bool,
) {
    let (op, up) = (op.into(), up.into());
    let v = op.rows;
    assert!(matches!(outputs, 16 | 32), "fused cheb: no up-sampled kernel for {outputs} outputs");
    assert!(up.rows == v, "fused cheb: up-sampling rows");
    assert!(z_stride >= outputs && out.len == v * outputs, "fused cheb: z stride or out");
    assert!(
        up.coarse == 0 || z.len() >= (up.coarse - 1) * z_stride + outputs,
        "fused cheb: z length"
    );
    assert!(n1.is_none_or(|p| p.len() == v * outputs), "fused cheb: n1 length");
    if let Subtract::Signal(p) = n2 {
        assert!(p.len() == v * outputs, "fused cheb: n2 length");
    }
    assert!(bias.is_none_or(|b| b.len() == outputs), "fused cheb: bias length");
    assert!(rows.start <= rows.end && rows.end <= v, "fused cheb: row positions");
    let out = out.ptr;
    let args = UpArgs { op, up, a, n1, n2, bias, z, z_stride, out, rows, relu, _out: PhantomData };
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

/// Arguments of [`upsampled_series_step`] after the checks: `out` holds `[V, out]` values that
/// this call may write at the rows of the positions `rows` (all of them for a whole pass).
struct UpArgs<'a, 'b> {
    op: ChebRows<'a>,
    up: UpRows<'a>,
    a: f32,
    n1: Option<&'a [f32]>,
    n2: Subtract<'a>,
    bias: Option<&'a [f32]>,
    z: &'a [f32],
    z_stride: usize,
    out: *mut f32,
    rows: std::ops::Range<usize>,
    relu: bool,
    _out: PhantomData<&'b mut [f32]>,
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
    op: ChebRows<'a>,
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
    op: ChebRows<'a>,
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
