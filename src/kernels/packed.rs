//! Gate (and dense) weights packed once at load into the input-major layout of the fused
//! recurrent steps (`Kernels::lstm_step`, `gru_step`, `dense_packed`), in a 64-byte-aligned
//! buffer.

use super::Weights;
use half::{bf16, f16};

/// Hidden units (or dense outputs) per chunk of the input-major packed layouts of
/// [`PackedGates`]: the widest level's lane count, so every level loads whole vectors.
pub const PACK_CHUNK: usize = 16;

/// What a [`PackedGates`] computes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GateKind {
    /// LSTM gates i, f, g, o from `[x; h]` (4 slots per chunk in every row).
    Lstm,
    /// GRU gates r, z, n: input rows store r, z, n_x; recurrent rows r, z, n_h (3 slots each),
    /// accumulated into 4 slots (r, z, n_x, n_h) so that `r (U_n h + b_hn)` stays separate.
    Gru,
    /// A dense layer's outputs from `x` (1 slot per chunk).
    Dense,
}

/// Gate (or dense) weights packed once at load into an input-major layout for one fused pass:
/// the hidden units are grouped in chunks of [`PACK_CHUNK`] (zero-padded to whole chunks); per
/// chunk, row `j` of the concatenated input `[x; h]` holds the chunk's gate weights it
/// multiplies, contiguous, gate slots one after the other (`[i | f | g | o]` for an LSTM), and
/// a chunk's rows follow each other (chunk-major, so each chunk is one sequential stream). A step is
/// then `acc = bias; for j: acc += v[j] * row_j` — broadcast and fused multiply-adds across
/// the gate lanes, no horizontal reductions — followed by the cell in registers.
/// The storage keeps the source dtype (F32, F16, BF16); padding is zero.
#[derive(Clone, Debug, PartialEq)]
pub struct PackedGates {
    kind: GateKind,
    inputs: usize,
    hidden: usize,
    recurrent: usize,
    chunks: usize,
    weights: AlignedValues,
    bias: Vec<f32>,
}

/// One cache line of packed values (the unit of [`AlignedValues`]' buffer: 64-byte aligned).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C, align(64))]
struct Line([u32; 16]);

/// Packed values of one dtype in a 64-byte-aligned buffer, so that every full-vector load of a
/// packed chunk stays within one cache line (measured: the 128-unit LSTM step at AVX-512 takes
/// 2.9 us with the rows on a cache-line boundary, 4.3 us 32 bytes off it).
#[derive(Clone, Debug, PartialEq, Eq)]
struct AlignedValues {
    dtype: WeightDtype,
    len: usize,
    lines: Vec<Line>,
}

/// The element type of [`AlignedValues`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum WeightDtype {
    F32,
    F16,
    Bf16,
}

/// The packed values of a [`PackedGates`], as a slice of their dtype.
#[derive(Clone, Copy, Debug)]
pub enum PackedView<'a> {
    /// 32-bit floats.
    F32(&'a [f32]),
    /// IEEE half precision.
    F16(&'a [f16]),
    /// bfloat16.
    Bf16(&'a [bf16]),
}

impl PackedView<'_> {
    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            PackedView::F32(v) => v.len(),
            PackedView::F16(v) => v.len(),
            PackedView::Bf16(v) => v.len(),
        }
    }
    /// True when there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl AlignedValues {
    /// Copies `v` (f32, f16 or bf16: plain values, every bit pattern valid) into lines.
    fn new<T: Copy>(dtype: WeightDtype, v: &[T]) -> Self {
        let bytes = std::mem::size_of_val(v);
        let mut lines = vec![Line([0; 16]); bytes.div_ceil(64)];
        // SAFETY: `lines` holds at least `bytes` bytes (whole 64-byte lines), the regions do
        // not overlap (fresh allocation), and `T` is a plain value type copied bytewise.
        unsafe {
            std::ptr::copy_nonoverlapping(
                v.as_ptr() as *const u8,
                lines.as_mut_ptr() as *mut u8,
                bytes,
            )
        };
        AlignedValues { dtype, len: v.len(), lines }
    }

    /// The first `len` values as `T` (the caller names the `T` of `dtype`).
    fn slice<T>(&self) -> &[T] {
        debug_assert!(self.len * std::mem::size_of::<T>() <= self.lines.len() * 64);
        // SAFETY: the buffer holds `len` values of `T` written by `new` (the only constructor;
        // `view` picks `T` from `dtype`, so sizes match), it is 64-byte aligned (>= T's
        // alignment), and f32/f16/bf16 accept every bit pattern; the borrow ties it to `self`.
        unsafe { std::slice::from_raw_parts(self.lines.as_ptr() as *const T, self.len) }
    }

    fn view(&self) -> PackedView<'_> {
        match self.dtype {
            WeightDtype::F32 => PackedView::F32(self.slice()),
            WeightDtype::F16 => PackedView::F16(self.slice()),
            WeightDtype::Bf16 => PackedView::Bf16(self.slice()),
        }
    }
}

impl PackedGates {
    /// Stored gate slots per chunk in each row.
    fn row_slots(kind: GateKind) -> usize {
        match kind {
            GateKind::Lstm => 4,
            GateKind::Gru => 3,
            GateKind::Dense => 1,
        }
    }

    /// Accumulator slots per chunk (bias layout).
    fn acc_slots(kind: GateKind) -> usize {
        match kind {
            GateKind::Lstm | GateKind::Gru => 4,
            GateKind::Dense => 1,
        }
    }

    /// Packs `rows` source rows: `src(j, slot, unit)` is the index into `w` of the weight that
    /// input row `j` contributes to `(slot, unit)`, or `None` for zero.
    fn pack<T: Copy>(
        w: &[T],
        zero: T,
        rows: usize,
        chunks: usize,
        slots: usize,
        hidden: usize,
        src: impl Fn(usize, usize, usize) -> Option<usize>,
    ) -> Vec<T> {
        let rs = slots * PACK_CHUNK;
        let mut out = vec![zero; chunks * rows * rs];
        for (k, o) in out.iter_mut().enumerate() {
            let (chunk, rem) = (k / (rows * rs), k % (rows * rs));
            let (j, r2) = (rem / rs, rem % rs);
            let (slot, unit) = (r2 / PACK_CHUNK, chunk * PACK_CHUNK + r2 % PACK_CHUNK);
            if unit < hidden {
                if let Some(i) = src(j, slot, unit) {
                    *o = w[i];
                }
            }
        }
        out
    }

    /// Packs `src` over the storage of `w` (F32/F16/BF16 kept).
    fn pack_weights(
        w: &Weights,
        rows: usize,
        chunks: usize,
        slots: usize,
        hidden: usize,
        src: impl Fn(usize, usize, usize) -> Option<usize>,
    ) -> AlignedValues {
        match w {
            Weights::F32(v) => AlignedValues::new(
                WeightDtype::F32,
                &Self::pack(v, 0.0, rows, chunks, slots, hidden, src),
            ),
            Weights::F16(v) => AlignedValues::new(
                WeightDtype::F16,
                &Self::pack(v, f16::ZERO, rows, chunks, slots, hidden, src),
            ),
            Weights::Bf16(v) => AlignedValues::new(
                WeightDtype::Bf16,
                &Self::pack(v, bf16::ZERO, rows, chunks, slots, hidden, src),
            ),
            // Int8 is a pose-blend-shape storage only: dequantized to f32 if it ever reaches here.
            Weights::I8(_) => AlignedValues::new(
                WeightDtype::F32,
                &Self::pack(&w.to_f32_vec(), 0.0, rows, chunks, slots, hidden, src),
            ),
        }
    }

    /// The concatenation `[a; b]` of two weight tensors in `a`'s dtype (`b` converted exactly
    /// when the dtypes agree, which is how the loaders build them; otherwise widened first).
    fn concat(a: &Weights, b: &Weights) -> Weights {
        match (a, b) {
            (Weights::F32(a), Weights::F32(b)) => Weights::F32([&a[..], &b[..]].concat()),
            (Weights::F16(a), Weights::F16(b)) => Weights::F16([&a[..], &b[..]].concat()),
            (Weights::Bf16(a), Weights::Bf16(b)) => Weights::Bf16([&a[..], &b[..]].concat()),
            _ => {
                let mut v = a.to_f32_vec();
                v.extend(b.to_f32_vec());
                Weights::F32(v)
            }
        }
    }

    /// Bias in the accumulator layout: `bias(slot, unit)` (zero on padding).
    fn pack_bias(
        kind: GateKind,
        chunks: usize,
        hidden: usize,
        bias: impl Fn(usize, usize) -> f32,
    ) -> Vec<f32> {
        let slots = Self::acc_slots(kind);
        (0..chunks * slots * PACK_CHUNK)
            .map(|k| {
                let (chunk, rem) = (k / (slots * PACK_CHUNK), k % (slots * PACK_CHUNK));
                let (slot, unit) = (rem / PACK_CHUNK, chunk * PACK_CHUNK + rem % PACK_CHUNK);
                if unit < hidden {
                    bias(slot, unit)
                } else {
                    0.0
                }
            })
            .collect()
    }

    /// The chunk count and packed `[W_ih | W_hh]` of a recurrent layer with `gates` gate slots:
    /// `w_ih` `[gates H, inputs]`, `w_hh` `[gates H, H]`, row-major, gate-major rows.
    fn pack_gate_rows(
        inputs: usize,
        hidden: usize,
        gates: usize,
        w_ih: &Weights,
        w_hh: &Weights,
    ) -> (usize, AlignedValues) {
        let chunks = hidden.div_ceil(PACK_CHUNK);
        let both = Self::concat(w_ih, w_hh);
        let off = gates * hidden * inputs;
        let src = |j: usize, slot: usize, unit: usize| {
            let r = slot * hidden + unit;
            Some(if j < inputs { r * inputs + j } else { off + r * hidden + (j - inputs) })
        };
        (chunks, Self::pack_weights(&both, inputs + hidden, chunks, gates, hidden, src))
    }

    /// An LSTM layer's `weight_ih` `[4H, inputs]`, `weight_hh` `[4H, H]` (row-major, gate order
    /// i, f, g, o) and combined bias `[4H]`.
    ///
    /// # Panics
    /// If a length does not match the shape.
    pub fn lstm(
        inputs: usize,
        hidden: usize,
        w_ih: &Weights,
        w_hh: &Weights,
        bias: &[f32],
    ) -> Self {
        let g = 4 * hidden;
        assert!(w_ih.len() == g * inputs && w_hh.len() == g * hidden && bias.len() == g);
        let (chunks, weights) = Self::pack_gate_rows(inputs, hidden, 4, w_ih, w_hh);
        let bias = Self::pack_bias(GateKind::Lstm, chunks, hidden, |s, u| bias[s * hidden + u]);
        PackedGates {
            kind: GateKind::Lstm,
            inputs,
            hidden,
            recurrent: hidden,
            chunks,
            weights,
            bias,
        }
    }

    /// A GRU layer's `weight_ih` `[3H, inputs]`, `weight_hh` `[3H, H]` (gate order r, z, n) and
    /// biases `[3H]`; the bias slots are `b_ir + b_hr`, `b_iz + b_hz`, `b_in`, `b_hn`.
    ///
    /// # Panics
    /// If a length does not match the shape.
    pub fn gru(
        inputs: usize,
        hidden: usize,
        w_ih: &Weights,
        w_hh: &Weights,
        bias_ih: &[f32],
        bias_hh: &[f32],
    ) -> Self {
        let g = 3 * hidden;
        assert!(w_ih.len() == g * inputs && w_hh.len() == g * hidden);
        assert!(bias_ih.len() == g && bias_hh.len() == g);
        let (chunks, weights) = Self::pack_gate_rows(inputs, hidden, 3, w_ih, w_hh);
        let bias = Self::pack_bias(GateKind::Gru, chunks, hidden, |s, u| match s {
            0 | 1 => bias_ih[s * hidden + u] + bias_hh[s * hidden + u],
            2 => bias_ih[2 * hidden + u],
            _ => bias_hh[2 * hidden + u],
        });
        PackedGates {
            kind: GateKind::Gru,
            inputs,
            hidden,
            recurrent: hidden,
            chunks,
            weights,
            bias,
        }
    }

    /// A dense layer's weight `[outputs, inputs]` (row-major) and optional bias `[outputs]`.
    ///
    /// # Panics
    /// If a length does not match the shape.
    pub fn dense(inputs: usize, outputs: usize, w: &Weights, bias: Option<&[f32]>) -> Self {
        assert!(w.len() == inputs * outputs && bias.is_none_or(|b| b.len() == outputs));
        let chunks = outputs.div_ceil(PACK_CHUNK);
        let src = |j: usize, _slot: usize, unit: usize| Some(unit * inputs + j);
        let weights = Self::pack_weights(w, inputs, chunks, 1, outputs, src);
        let bias =
            Self::pack_bias(GateKind::Dense, chunks, outputs, |_, u| bias.map_or(0.0, |b| b[u]));
        PackedGates {
            kind: GateKind::Dense,
            inputs,
            hidden: outputs,
            recurrent: 0,
            chunks,
            weights,
            bias,
        }
    }

    /// What the pack computes.
    pub fn kind(&self) -> GateKind {
        self.kind
    }
    /// Length of `x`.
    pub fn inputs(&self) -> usize {
        self.inputs
    }
    /// Hidden units (LSTM, GRU) or outputs (dense).
    pub fn hidden(&self) -> usize {
        self.hidden
    }
    /// Chunks of [`PACK_CHUNK`] units (`ceil(hidden / PACK_CHUNK)`).
    pub fn chunks(&self) -> usize {
        self.chunks
    }
    /// Values per input row within one chunk: `slots * PACK_CHUNK`.
    pub fn row_stride(&self) -> usize {
        Self::row_slots(self.kind) * PACK_CHUNK
    }
    /// Values per chunk: `(inputs + recurrent) * row_stride`.
    pub fn chunk_len(&self) -> usize {
        (self.inputs + self.recurrent) * self.row_stride()
    }
    /// The packed weights, chunk-major: chunk `k`'s rows (`inputs + recurrent` of
    /// [`PackedGates::row_stride`] values) are contiguous, so a register block streams them.
    pub fn values(&self) -> PackedView<'_> {
        self.weights.view()
    }
    /// The bias in accumulator layout (`chunks * acc_slots * PACK_CHUNK`).
    pub fn bias(&self) -> &[f32] {
        &self.bias
    }

    /// Panics unless the pack is of `kind` and its buffers have the lengths its shape implies.
    pub(crate) fn check(&self, kind: GateKind) {
        assert!(self.kind == kind, "packed gates: {:?} used as {kind:?}", self.kind);
        let rows = self.inputs + self.recurrent;
        let len = self.chunks * rows * self.row_stride();
        assert!(self.weights.len == len, "packed gates: weights length");
        let acc = self.chunks * Self::acc_slots(kind) * PACK_CHUNK;
        assert!(self.bias.len() == acc, "packed gates: bias length");
        assert!(self.chunks * PACK_CHUNK >= self.hidden, "packed gates: chunks");
    }
}
