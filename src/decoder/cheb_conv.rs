//! Chebyshev graph convolution of order K with its own scaled Laplacian operator.
//!
//! At construction the layer analyses its operator and picks how to evaluate the series
//! (see docs/KERNELS.md, "Chebyshev convolution"):
//!
//! - **structure**: vertices the operator leaves isolated (an empty row and never referenced as
//!   a column) have `T_1 = 0` and `T_k = -T_{k-2}`, so there the layer is the per-vertex linear
//!   map `x W_eff` with `W_eff = W_0 - W_2 + W_4 - ...`; the graph recurrence runs only on the
//!   connected sub-graph (the research checkpoint's last layer: 27 of 6890 vertices). This is
//!   proved from the operator's pattern, not taken from a flag;
//! - **side**: with fewer output than input channels the series is evaluated by Clenshaw's
//!   recurrence on the output side, `b_k = x W_k + 2 L b_{k+1} - b_{k+2}`,
//!   `y = x W_0 + L b_1 - b_2`, so the sparse products run on the narrower signal;
//! - **up-sampled input**: when the layer's input is `x = U x_c`, an up-sampling of a coarser
//!   signal (the CoMA decoder's up-sampling stage before each convolution), the dense products
//!   move to the coarse mesh: `z_k = x_c W_k`, then Clenshaw with `U z_k` in place of `x W_k`
//!   ([`ChebConv::forward_upsampled`]; the decoder fuses the two stages when this does less
//!   work).
//!
//! [`ChebConv::forward_reference`] keeps the plain recurrence on the whole operator as the
//! reference the fast paths are tested against.

use super::operator::{ChebOperator, UpsampleOperator};
use super::upsample::check_csr;
use super::upsample::Upsample;
use crate::error::{check_finite, Error, Result};
use crate::kernels::cheb::{self, DenseWeights, SharedRows, Subtract};
use crate::kernels::{Csr, DecoderCompute, Kernels};
use crate::network::Activation;
use crate::pool::{Parts, Pool};

/// `y = act(sum_k T_k W_k + b)` on a signal `x` `[V, in]` (vertex-major), with `T_0 = x`,
/// `T_1 = L~ x`, `T_k = 2 L~ T_{k-1} - T_{k-2}`; `L~` is the layer's own `[V, V]` operator (for the
/// research code `-D^-1/2 A D^-1/2` of the level's graph), `W` is `[K, in, out]`.
#[derive(Clone, Debug, PartialEq)]
pub struct ChebConv {
    vertices: usize,
    inputs: usize,
    outputs: usize,
    order: usize,
    weight: Vec<f32>,
    bias: Option<Vec<f32>>,
    activation: Activation,
    laplacian: Csr,
    /// Boxed: keeps `Stage` small.
    plan: Box<Plan>,
}

/// How the series is evaluated, derived from the operator and the shapes at construction.
#[derive(Clone, Debug, PartialEq)]
struct Plan {
    /// The connected sub-graph when the operator leaves some vertices isolated.
    split: Option<Split>,
    /// The operator the recurrence runs on: `L~` itself, or `L~` restricted to the sub-graph.
    operator: Csr,
    /// Clenshaw's recurrence on the output side (fewer outputs than inputs).
    clenshaw: bool,
    /// `operator` laid out for the fused kernels, when they have this channel shape.
    fused: Option<ChebOperator>,
    /// bf16 compute mode: the weights as bf16 pairs of input channels, `[K, in / 2, out]`
    /// (only with `fused`).
    bf16_pairs: Option<Vec<u32>>,
}

/// The vertices a recurrence is needed for, and the per-vertex map for all others.
#[derive(Clone, Debug, PartialEq)]
struct Split {
    /// Sub-graph vertices (non-empty row or referenced as a column), ascending.
    active: Vec<u32>,
    /// `W_eff = W_0 - W_2 + W_4 - ...` `[in, out]`.
    w_eff: Vec<f32>,
    /// The runs `[start, end)` of isolated vertices, ascending, cut into pieces of at most
    /// [`PART_ROWS`] vertices, each from its run's start on (so a piece's vertices take the
    /// kernel path they take in the whole run): the per-vertex map's chunks, one after the
    /// other or split over a team ([`ChebConv::forward_with`]).
    pieces: Vec<(usize, usize)>,
}

/// Rows per chunk of a pass split over a team ([`ChebConv::forward_with`],
/// [`ChebConv::forward_upsampled_with`]): a multiple of 16 (the kernels' vertex blocks), about 14
/// chunks on the finest SMPL level.
const PART_ROWS: usize = 512;

impl Plan {
    fn new(laplacian: &Csr, inputs: usize, outputs: usize, order: usize, weight: &[f32]) -> Plan {
        let v = laplacian.rows;
        let mut touched = vec![false; v];
        for r in 0..v {
            let (cols, _) = laplacian.row(r);
            if !cols.is_empty() {
                touched[r] = true;
            }
            for &c in cols {
                touched[c as usize] = true;
            }
        }
        let active: Vec<u32> = (0..v as u32).filter(|&r| touched[r as usize]).collect();
        let clenshaw = outputs < inputs;
        // Splitting pays only when it removes vertices (and an order-1 layer has no recurrence).
        let fused = |op: &Csr| {
            if cheb::supports(inputs, outputs) {
                ChebOperator::from_csr(op).ok()
            } else {
                None
            }
        };
        if active.len() == v || order == 1 {
            let f = fused(laplacian);
            let operator = laplacian.clone();
            return Plan { split: None, operator, clenshaw, fused: f, bf16_pairs: None };
        }
        let mut isolated = Vec::new();
        let mut r = 0;
        while r < v {
            if touched[r] {
                r += 1;
                continue;
            }
            let start = r;
            while r < v && !touched[r] {
                r += 1;
            }
            isolated.push((start, r));
        }
        // Renumber the sub-graph: position of each active vertex.
        let mut position = vec![u32::MAX; v];
        for (i, &a) in active.iter().enumerate() {
            position[a as usize] = i as u32;
        }
        let mut indptr = Vec::with_capacity(active.len() + 1);
        let (mut indices, mut values) = (Vec::new(), Vec::new());
        indptr.push(0u32);
        for &a in &active {
            let (cols, vals) = laplacian.row(a as usize);
            indices.extend(cols.iter().map(|&c| position[c as usize]));
            values.extend_from_slice(vals);
            indptr.push(indices.len() as u32);
        }
        let operator = Csr { rows: active.len(), cols: active.len(), indptr, indices, values };
        // T_0 = x, T_1 = 0, T_k = -T_{k-2}: the even orders alternate in sign.
        let block = inputs * outputs;
        let mut w_eff = vec![0.0f32; block];
        for k in (0..order).step_by(2) {
            let sign = if k % 4 == 0 { 1.0 } else { -1.0 };
            for (e, w) in w_eff.iter_mut().zip(&weight[k * block..(k + 1) * block]) {
                *e += sign * w;
            }
        }
        let f = fused(&operator);
        let pieces = isolated
            .iter()
            .flat_map(|&(s, e)| (s..e).step_by(PART_ROWS).map(move |a| (a, (a + PART_ROWS).min(e))))
            .collect();
        Plan {
            split: Some(Split { active, w_eff, pieces }),
            operator,
            clenshaw,
            fused: f,
            bf16_pairs: None,
        }
    }

    /// Vertices the recurrence runs on.
    fn recurrence_vertices(&self) -> usize {
        self.operator.rows
    }
}

impl ChebConv {
    /// Checks the sizes (weight `K * in * out`, bias `out`, operator `[V, V]`) and finiteness,
    /// and analyses the operator (isolated vertices, evaluation side).
    /// 16-bit weights are widened to f32 by the caller (the weights are small).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        vertices: usize,
        inputs: usize,
        outputs: usize,
        order: usize,
        weight: Vec<f32>,
        bias: Option<Vec<f32>>,
        activation: Activation,
        laplacian: Csr,
    ) -> Result<ChebConv> {
        if vertices == 0 || inputs == 0 || outputs == 0 || order == 0 {
            return Err(Error::InvalidArgument(format!(
                "cheb_conv on {vertices} vertices {inputs} -> {outputs} of order {order}: all must be positive"
            )));
        }
        let need = order
            .checked_mul(inputs)
            .and_then(|n| n.checked_mul(outputs))
            .ok_or_else(|| Error::tensor("weight", "cheb_conv weight shape overflows"))?;
        if weight.len() != need {
            return Err(Error::tensor(
                "weight",
                format!(
                    "cheb_conv [K={order}, {inputs}, {outputs}] needs {need} values, got {}",
                    weight.len()
                ),
            ));
        }
        check_finite("cheb_conv weight", &weight)?;
        if let Some(b) = &bias {
            if b.len() != outputs {
                return Err(Error::tensor(
                    "bias",
                    format!("expected {outputs} values, got {}", b.len()),
                ));
            }
            check_finite("cheb_conv bias", b)?;
        }
        check_csr("laplacian", &laplacian, vertices, vertices)?;
        let plan = Box::new(Plan::new(&laplacian, inputs, outputs, order, &weight));
        Ok(ChebConv { vertices, inputs, outputs, order, weight, bias, activation, laplacian, plan })
    }

    /// Vertex count V.
    pub fn vertices(&self) -> usize {
        self.vertices
    }
    /// Input channels.
    pub fn inputs(&self) -> usize {
        self.inputs
    }
    /// Output channels.
    pub fn outputs(&self) -> usize {
        self.outputs
    }
    /// Chebyshev order K (number of terms).
    pub fn order(&self) -> usize {
        self.order
    }
    /// The filter weights `[K, in, out]` (f32).
    pub fn weight(&self) -> &[f32] {
        &self.weight
    }
    /// The bias `[out]`, if the layer has one.
    pub fn bias(&self) -> Option<&[f32]> {
        self.bias.as_deref()
    }
    /// The activation after the series.
    pub fn activation(&self) -> Activation {
        self.activation
    }
    /// The operator `L~` `[V, V]`.
    pub fn laplacian(&self) -> &Csr {
        &self.laplacian
    }
    /// Number of vertices the graph recurrence runs on: V, or the size of the connected
    /// sub-graph when the operator leaves the other vertices isolated (then a per-vertex linear
    /// map covers them).
    pub fn recurrence_vertices(&self) -> usize {
        self.plan.recurrence_vertices()
    }
    /// True when the series is evaluated by Clenshaw's recurrence on the output side (chosen
    /// when there are fewer output than input channels).
    pub fn uses_clenshaw(&self) -> bool {
        self.plan.clenshaw
    }

    /// The same layer computing in `compute`: [`DecoderCompute::Bf16`] packs the weights as
    /// bf16 pairs of input channels for the fused kernels (bf16 dense products, f32
    /// accumulation; see `kernels::cheb`). Shapes without a fused kernel, and the per-vertex map
    /// of isolated vertices, stay f32.
    pub fn with_compute(mut self, compute: DecoderCompute) -> ChebConv {
        self.plan.bf16_pairs = match compute {
            DecoderCompute::Bf16 if self.plan.fused.is_some() => {
                let block = self.inputs * self.outputs;
                Some(
                    self.weight
                        .chunks_exact(block)
                        .flat_map(|w| cheb::pack_bf16_pairs(w, self.inputs, self.outputs))
                        .collect(),
                )
            }
            _ => None,
        };
        self
    }

    /// The arithmetic the layer's fused kernels use.
    pub fn compute(&self) -> DecoderCompute {
        if self.plan.bf16_pairs.is_some() {
            DecoderCompute::Bf16
        } else {
            DecoderCompute::F32
        }
    }

    /// True when the series runs in the fused kernels (`kernels::cheb`), i.e. the channel
    /// shape has a specialization.
    pub fn is_fused(&self) -> bool {
        self.plan.fused.is_some()
    }

    /// Scratch length [`ChebConv::forward`] needs: three recurrence buffers (of the narrower
    /// side under Clenshaw), plus gathered input and output when the layer is split.
    pub fn scratch_len(&self) -> usize {
        let a = self.plan.recurrence_vertices();
        let side = if self.plan.clenshaw { self.outputs } else { self.inputs };
        let gather = if self.plan.split.is_some() { a * (self.inputs + self.outputs) } else { 0 };
        3 * a * side + gather
    }

    /// Scratch length [`ChebConv::forward_reference`] needs: three `T` buffers of `V * in`.
    pub fn reference_scratch_len(&self) -> usize {
        3 * self.vertices * self.inputs
    }

    /// `y [V, out] = act(sum_k T_k W_k + b)` for `x` `[V, in]`, with `scratch` holding at least
    /// [`ChebConv::scratch_len`] values; uses the evaluation chosen at construction.
    ///
    /// # Panics
    /// If a slice has the wrong length.
    pub fn forward(&self, kernels: &Kernels, x: &[f32], scratch: &mut [f32], y: &mut [f32]) {
        self.forward_with(kernels, x, scratch, y, None);
    }

    /// [`ChebConv::forward`], the per-vertex map of the isolated vertices on the calling thread
    /// or split over `pool` (the recurrence on the sub-graph runs on the calling thread first);
    /// the same bits either way.
    pub(crate) fn forward_with(
        &self,
        kernels: &Kernels,
        x: &[f32],
        scratch: &mut [f32],
        y: &mut [f32],
        pool: Option<&Pool>,
    ) {
        let (v, cin, cout) = (self.vertices, self.inputs, self.outputs);
        assert!(x.len() == v * cin && y.len() == v * cout && scratch.len() >= self.scratch_len());
        let Some(split) = &self.plan.split else {
            if !self.series(kernels, x, &mut scratch[..self.scratch_len()], y) {
                self.activation.apply(y);
            }
            return;
        };
        self.forward_sub_graph(kernels, split, x, scratch, y);
        let bias = self.bias.as_deref();
        let piece = |(s, e): (usize, usize), yr: &mut [f32]| {
            cheb::vertex_map(
                kernels,
                &x[s * cin..e * cin],
                e - s,
                cin,
                &split.w_eff,
                cout,
                bias,
                yr,
            );
            self.activation.apply(yr);
        };
        let Some(pool) = pool else {
            for &(s, e) in &split.pieces {
                piece((s, e), &mut y[s * cout..e * cout]);
            }
            return;
        };
        let parts = Parts::new(y, cout);
        pool.run(split.pieces.len(), &|_, i| {
            let (s, e) = split.pieces[i];
            // SAFETY: the pool runs each index once and the pieces are disjoint vertex ranges
            // of isolated vertices (the sub-graph's rows were written above, before the run).
            piece((s, e), unsafe { parts.range(s * cout..e * cout) });
        });
    }

    /// The series on the connected sub-graph of a layer with isolated vertices: gathers its
    /// vertices' inputs into `scratch`, runs the recurrence there and scatters the outputs into
    /// their rows of `y` (the isolated rows are left to the per-vertex map).
    fn forward_sub_graph(
        &self,
        kernels: &Kernels,
        split: &Split,
        x: &[f32],
        scratch: &mut [f32],
        y: &mut [f32],
    ) {
        let (cin, cout, a) = (self.inputs, self.outputs, split.active.len());
        let (xs, rest) = scratch.split_at_mut(a * cin);
        let (ys, rest) = rest.split_at_mut(a * cout);
        for (dst, &src) in xs.chunks_exact_mut(cin).zip(&split.active) {
            let s = src as usize * cin;
            dst.copy_from_slice(&x[s..s + cin]);
        }
        if !self.series(kernels, xs, rest, ys) {
            self.activation.apply(ys);
        }
        for (src, &dst) in ys.chunks_exact(cout).zip(&split.active) {
            let d = dst as usize * cout;
            y[d..d + cout].copy_from_slice(src);
        }
    }

    /// True when the layer has isolated vertices (a decode on a team of threads, a single
    /// character's parallel frame, splits their per-vertex map by vertices).
    pub fn has_isolated_vertices(&self) -> bool {
        self.plan.split.is_some()
    }

    /// The up-sampling `up` laid out for [`ChebConv::forward_upsampled`], when this layer can
    /// take its input that way and it does fewer multiply-adds than up-sampling first: `up`
    /// maps to this layer's vertices, the operator has no isolated vertices and the channel
    /// shape has a fused kernel (in the bf16 compute mode the coarse products are the bf16
    /// ones). Counted per frame: dense
    /// `V_c in out K` + sparse `(K - 1) nnz(L) out + K nnz(U) out`, against the layer's own
    /// plan plus the up-sampling `nnz(U) in`.
    pub fn upsampled_operator(&self, up: &Upsample) -> Option<UpsampleOperator> {
        let plan = &self.plan;
        let op = plan.fused.as_ref()?;
        if up.to() != self.vertices || plan.split.is_some() || !matches!(self.outputs, 16 | 32) {
            return None;
        }
        let (v, vc, ci, co, k) = (self.vertices, up.from(), self.inputs, self.outputs, self.order);
        let (nnz_l, nnz_u) = (self.laplacian.nnz(), up.matrix().nnz());
        let side = if plan.clenshaw { co } else { ci };
        let direct = v * ci * co * k + (k - 1) * nnz_l * side + nnz_u * ci;
        let upsampled = vc * ci * co * k + (k - 1) * nnz_l * co + k * nnz_u * co;
        if upsampled >= direct {
            return None;
        }
        UpsampleOperator::new(op, up.matrix()).ok()
    }

    /// Scratch length [`ChebConv::forward_upsampled`] needs with `up`: one coarse product
    /// `x_c W_k` and two Clenshaw buffers `[V, out]`.
    pub fn upsampled_scratch_len(&self, up: &UpsampleOperator) -> usize {
        up.coarse() * self.outputs + 2 * self.vertices * self.outputs
    }

    /// `y [V, out] = act(sum_k T_k (U x_c) W_k + b)` for the coarse signal `x_c` `[V_c, in]`,
    /// without forming `U x_c`: per order `z_k = x_c W_k` on the coarse mesh, then
    /// `b_k = U z_k + 2 L b_{k+1} - b_{k+2}` (in place over `b_{k+2}`: two fine buffers),
    /// `y = U z_0 + L b_1 - b_2 + b`. `up` comes from [`ChebConv::upsampled_operator`] of this
    /// layer; `scratch` holds at least [`ChebConv::upsampled_scratch_len`] values.
    ///
    /// # Panics
    /// If `up` does not fit this layer or a slice has the wrong length.
    pub fn forward_upsampled(
        &self,
        kernels: &Kernels,
        up: &UpsampleOperator,
        coarse: &[f32],
        scratch: &mut [f32],
        y: &mut [f32],
    ) {
        self.forward_upsampled_with(kernels, up, coarse, scratch, y, None);
    }

    /// [`ChebConv::forward_upsampled`], each pass on the calling thread or split over `pool`:
    /// the coarse products by coarse rows, the fine passes by positions of the operator's row
    /// order ([`cheb::upsampled_series_step_rows`]), [`PART_ROWS`] rows per chunk. Each row is
    /// computed as in the one-thread pass: the same bits.
    pub(crate) fn forward_upsampled_with(
        &self,
        kernels: &Kernels,
        up: &UpsampleOperator,
        coarse: &[f32],
        scratch: &mut [f32],
        y: &mut [f32],
        pool: Option<&Pool>,
    ) {
        let op = self.plan.fused.as_ref().expect("forward_upsampled: layer has no fused kernel");
        let (v, vc, ci, co, kk) =
            (self.vertices, up.coarse(), self.inputs, self.outputs, self.order);
        assert!(
            up.rows() == v,
            "forward_upsampled: up-sampling to {} vertices, not {v}",
            up.rows()
        );
        assert!(coarse.len() == vc * ci && y.len() == v * co, "forward_upsampled: lengths");
        assert!(scratch.len() >= self.upsampled_scratch_len(up), "forward_upsampled: scratch");
        let (z, rest) = scratch.split_at_mut(vc * co);
        let coarse_product = |k: usize, z: &mut [f32]| {
            let w = self.dense_weights(k);
            let Some(pool) = pool else {
                return cheb::dense_product(kernels, coarse, vc, ci, w, co, z);
            };
            let parts = Parts::new(z, PART_ROWS * co);
            pool.run(vc.div_ceil(PART_ROWS), &|_, c| {
                // SAFETY: the pool runs each index once, so each part is taken once.
                let zc = unsafe { parts.get(c) };
                let (r0, n) = (c * PART_ROWS, zc.len() / co);
                cheb::dense_product(kernels, &coarse[r0 * ci..(r0 + n) * ci], n, ci, w, co, zc);
            });
        };
        let pass = |a: f32, n1: Option<&[f32]>, n2, bias, z: &[f32], out: &mut [f32], relu| {
            let Some(pool) = pool else {
                return cheb::upsampled_series_step(
                    kernels, op, up, co, a, n1, n2, bias, z, co, out, relu,
                );
            };
            let shared = SharedRows::new(out);
            pool.run(v.div_ceil(PART_ROWS), &|_, c| {
                let rows = c * PART_ROWS..((c + 1) * PART_ROWS).min(v);
                // SAFETY: the pool runs each index once and the chunks' positions are
                // disjoint, so no two calls touch the same row of `out`; `n1`, `n2` and `z`
                // are other buffers, only read during the run (`n2` may be `out` itself in
                // place: each call reads its own rows only).
                unsafe {
                    cheb::upsampled_series_step_rows(
                        kernels, op, up, co, a, n1, n2, bias, z, co, shared, rows, relu,
                    )
                };
            });
        };
        let n = v * co;
        let (s0, s1) = rest[..2 * n].split_at_mut(n);
        // b_k lives in slot k % 2 and overwrites b_{k+2} there.
        let mut slots: [&mut [f32]; 2] = [s0, s1];
        for k in (1..kk).rev() {
            coarse_product(k, z);
            let [e, o] = &mut slots;
            let (cur, next): (&mut [f32], &[f32]) = if k % 2 == 0 { (e, o) } else { (o, e) };
            let n1 = (k + 1 < kk).then_some(next);
            let n2 = if k + 2 < kk { Subtract::InPlace } else { Subtract::Nothing };
            pass(2.0, n1, n2, None, z, cur, false);
        }
        coarse_product(0, z);
        let [b2, b1] = &slots;
        let n1 = (kk > 1).then_some(&b1[..]);
        let n2 = if kk > 2 { Subtract::Signal(b2) } else { Subtract::Nothing };
        let relu = self.activation == Activation::Relu;
        pass(1.0, n1, n2, self.bias.as_deref(), z, y, relu);
        if !relu {
            self.activation.apply(y);
        }
    }

    /// Fills `y` (`[n, out]`) with the bias (zero without one).
    fn init_bias(&self, y: &mut [f32]) {
        match &self.bias {
            Some(b) => y.chunks_exact_mut(self.outputs).for_each(|row| row.copy_from_slice(b)),
            None => y.fill(0.0),
        }
    }

    /// The series (bias included) on the plan's operator; returns true when the activation
    /// was applied too (the fused kernels apply relu in their last pass).
    fn series(&self, kernels: &Kernels, x: &[f32], scratch: &mut [f32], y: &mut [f32]) -> bool {
        match &self.plan.fused {
            Some(op) => {
                let relu = self.activation == Activation::Relu;
                let linear = self.activation == Activation::Linear;
                if self.plan.clenshaw {
                    self.fused_clenshaw(kernels, op, relu, x, scratch, y);
                } else {
                    self.fused_recurrence(kernels, op, relu, x, scratch, y);
                }
                relu || linear
            }
            None => {
                if self.plan.clenshaw {
                    self.clenshaw(kernels, &self.plan.operator, x, scratch, y);
                } else {
                    self.recurrence(kernels, &self.plan.operator, x, scratch, y);
                }
                false
            }
        }
    }

    /// Dense weights of order `k` for the fused kernels (f32, or bf16 pairs).
    fn dense_weights(&self, k: usize) -> DenseWeights<'_> {
        let block = self.inputs * self.outputs;
        match &self.plan.bf16_pairs {
            Some(p) => DenseWeights::Bf16Pairs(&p[k * block / 2..(k + 1) * block / 2]),
            None => DenseWeights::F32(&self.weight[k * block..(k + 1) * block]),
        }
    }

    /// Input side, fused: `y = b + x W_0`, then per order `T_k` and `y += T_k W_k` in one pass.
    fn fused_recurrence(
        &self,
        kernels: &Kernels,
        op: &ChebOperator,
        relu: bool,
        x: &[f32],
        scratch: &mut [f32],
        y: &mut [f32],
    ) {
        let (v, cin, cout, kk) = (op.rows(), self.inputs, self.outputs, self.order);
        let n = v * cin;
        let bias = self.bias.as_deref();
        let w0 = self.dense_weights(0);
        cheb::series_step(kernels, op, cin, cout, 1.0, None, None, bias, x, w0, y, relu && kk == 1);
        let (s0, rest) = scratch[..3 * n].split_at_mut(n);
        let (s1, s2) = rest.split_at_mut(n);
        let mut slots: [&mut [f32]; 3] = [s0, s1, s2];
        for k in 1..kk {
            let last = k + 1 == kk;
            let (cur, p1, p2) = pick(&mut slots, k % 3, (k + 2) % 3, (k + 1) % 3);
            let (a, p1, p2) = match k {
                1 => (1.0, x, None),
                2 => (2.0, p1, Some(x)),
                _ => (2.0, p1, Some(p2)),
            };
            let cur = if last { None } else { Some(cur) };
            let w = self.dense_weights(k);
            cheb::recurrence_step(kernels, op, cin, cout, a, p1, p2, cur, w, y, relu && last);
        }
    }

    /// Output side (Clenshaw), fused: `b_k = x W_k + 2 L b_{k+1} - b_{k+2}`, each in one pass,
    /// then `y = b + x W_0 + L b_1 - b_2`.
    fn fused_clenshaw(
        &self,
        kernels: &Kernels,
        op: &ChebOperator,
        relu: bool,
        x: &[f32],
        scratch: &mut [f32],
        y: &mut [f32],
    ) {
        let (v, cin, cout, kk) = (op.rows(), self.inputs, self.outputs, self.order);
        let n = v * cout;
        let (s0, rest) = scratch[..3 * n].split_at_mut(n);
        let (s1, s2) = rest.split_at_mut(n);
        let mut slots: [&mut [f32]; 3] = [s0, s1, s2];
        for k in (1..kk).rev() {
            let (cur, next1, next2) = pick(&mut slots, k % 3, (k + 1) % 3, (k + 2) % 3);
            let n1 = (k + 1 < kk).then_some(next1);
            let n2 = (k + 2 < kk).then_some(next2);
            let w = self.dense_weights(k);
            cheb::series_step(kernels, op, cin, cout, 2.0, n1, n2, None, x, w, cur, false);
        }
        let (_, b1, b2) = pick(&mut slots, 0, 1, 2);
        let n1 = (kk > 1).then_some(b1);
        let n2 = (kk > 2).then_some(b2);
        let (bias, w0) = (self.bias.as_deref(), self.dense_weights(0));
        cheb::series_step(kernels, op, cin, cout, 1.0, n1, n2, bias, x, w0, y, relu);
    }

    /// Input side: `T_k = 2 L T_{k-1} - T_{k-2}`, `y += T_k W_k`.
    fn recurrence(
        &self,
        kernels: &Kernels,
        op: &Csr,
        x: &[f32],
        scratch: &mut [f32],
        y: &mut [f32],
    ) {
        let (v, cin, cout) = (op.rows, self.inputs, self.outputs);
        let n = v * cin;
        self.init_bias(y);
        let block = cin * cout;
        // T_0 = x.
        kernels.matmul_acc(x, v, cin, &self.weight[..block], cout, y);
        if self.order > 1 {
            let (t0, rest) = scratch[..3 * n].split_at_mut(n);
            let (t1, t2) = rest.split_at_mut(n);
            let mut slots: [&mut [f32]; 3] = [t0, t1, t2];
            slots[0].copy_from_slice(x);
            // T_1 = L~ T_0.
            {
                let [s0, s1, _] = &mut slots;
                kernels.csr_matmat(op, s0, cin, s1);
            }
            kernels.matmul_acc(slots[1], v, cin, &self.weight[block..2 * block], cout, y);
            for k in 2..self.order {
                // Slots hold T_{k-2}, T_{k-1}; T_k goes into the slot of T_{k-3}.
                let (cur, prev1, prev2) = pick(&mut slots, k % 3, (k - 1) % 3, (k - 2) % 3);
                kernels.csr_matmat(op, prev1, cin, cur);
                for (c, p) in cur.iter_mut().zip(prev2.iter()) {
                    *c = 2.0 * *c - p;
                }
                kernels.matmul_acc(cur, v, cin, &self.weight[k * block..(k + 1) * block], cout, y);
            }
        }
    }

    /// Output side (Clenshaw): `b_k = x W_k + 2 L b_{k+1} - b_{k+2}` for `k = K-1 .. 1`,
    /// `y = x W_0 + L b_1 - b_2` (+ bias).
    fn clenshaw(&self, kernels: &Kernels, op: &Csr, x: &[f32], scratch: &mut [f32], y: &mut [f32]) {
        let (v, cin, cout) = (op.rows, self.inputs, self.outputs);
        let n = v * cout;
        let block = cin * cout;
        let w = |k: usize| &self.weight[k * block..(k + 1) * block];
        let (s0, rest) = scratch[..3 * n].split_at_mut(n);
        let (s1, s2) = rest.split_at_mut(n);
        let mut slots: [&mut [f32]; 3] = [s0, s1, s2];
        let kk = self.order;
        // b_k lives in slot k % 3; b_K = b_{K+1} = 0 are implicit.
        for k in (1..kk).rev() {
            let (cur, next1, next2) = pick(&mut slots, k % 3, (k + 1) % 3, (k + 2) % 3);
            if k + 1 < kk {
                kernels.csr_matmat(op, next1, cout, cur);
                if k + 2 < kk {
                    for (c, p) in cur.iter_mut().zip(next2.iter()) {
                        *c = 2.0 * *c - p;
                    }
                } else {
                    cur.iter_mut().for_each(|c| *c *= 2.0);
                }
            } else {
                cur.fill(0.0);
            }
            kernels.matmul_acc(x, v, cin, w(k), cout, cur);
        }
        if kk > 1 {
            let (_, b1, b2) = pick(&mut slots, 0, 1, 2);
            kernels.csr_matmat(op, b1, cout, y);
            if kk > 2 {
                for (o, p) in y.iter_mut().zip(b2.iter()) {
                    *o -= p;
                }
            }
            if let Some(b) = &self.bias {
                for row in y.chunks_exact_mut(cout) {
                    row.iter_mut().zip(b).for_each(|(o, b)| *o += b);
                }
            }
        } else {
            self.init_bias(y);
        }
        kernels.matmul_acc(x, v, cin, w(0), cout, y);
    }

    /// The plain recurrence on the whole operator, input side, no structural shortcut: the
    /// reference [`ChebConv::forward`] is tested against. `scratch` holds at least
    /// [`ChebConv::reference_scratch_len`] values.
    ///
    /// # Panics
    /// If a slice has the wrong length.
    pub fn forward_reference(
        &self,
        kernels: &Kernels,
        x: &[f32],
        scratch: &mut [f32],
        y: &mut [f32],
    ) {
        let (v, cin, cout) = (self.vertices, self.inputs, self.outputs);
        assert!(x.len() == v * cin && y.len() == v * cout);
        assert!(scratch.len() >= self.reference_scratch_len());
        self.recurrence(kernels, &self.laplacian, x, scratch, y);
        self.activation.apply(y);
    }
}

/// Borrows slot `a` mutably and slots `b`, `c` shared (all three distinct).
fn pick<'s>(
    slots: &'s mut [&mut [f32]; 3],
    a: usize,
    b: usize,
    c: usize,
) -> (&'s mut [f32], &'s [f32], &'s [f32]) {
    let [s0, s1, s2] = slots;
    match (a, b, c) {
        (0, 1, 2) => (s0, s1, s2),
        (0, 2, 1) => (s0, s2, s1),
        (1, 0, 2) => (s1, s0, s2),
        (1, 2, 0) => (s1, s2, s0),
        (2, 0, 1) => (s2, s0, s1),
        (2, 1, 0) => (s2, s1, s0),
        _ => unreachable!("slot indices are a permutation of 0, 1, 2"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct f64 evaluation of the Chebyshev recurrence with a dense operator.
    fn reference(
        l: &[f64],
        v: usize,
        x: &[f64],
        cin: usize,
        w: &[f64],
        cout: usize,
        k: usize,
    ) -> Vec<f64> {
        let apply = |t: &[f64]| -> Vec<f64> {
            let mut o = vec![0.0; v * cin];
            for i in 0..v {
                for j in 0..v {
                    for c in 0..cin {
                        o[i * cin + c] += l[i * v + j] * t[j * cin + c];
                    }
                }
            }
            o
        };
        let mut ts = vec![x.to_vec()];
        if k > 1 {
            ts.push(apply(x));
        }
        for kk in 2..k {
            let lt = apply(&ts[kk - 1]);
            ts.push(lt.iter().zip(&ts[kk - 2]).map(|(a, b)| 2.0 * a - b).collect());
        }
        let mut y = vec![0.0; v * cout];
        for (kk, t) in ts.iter().enumerate() {
            for i in 0..v {
                for c in 0..cin {
                    for o in 0..cout {
                        y[i * cout + o] += t[i * cin + c] * w[kk * cin * cout + c * cout + o];
                    }
                }
            }
        }
        y
    }

    #[test]
    fn chebyshev_recurrence_matches_a_dense_reference() {
        // A 4-cycle graph: L~ = -D^-1/2 A D^-1/2 with degree 2 everywhere.
        let v = 4;
        let (l, dense) = ring_in(v, 0, v);
        let (cin, cout) = (2, 3);
        for order in 1..=6 {
            let w: Vec<f32> =
                (0..order * cin * cout).map(|i| ((i * 7 % 11) as f32 - 5.0) * 0.1).collect();
            let x: Vec<f32> = (0..v * cin).map(|i| ((i * 5 % 7) as f32 - 3.0) * 0.3).collect();
            let conv = ChebConv::new(
                v,
                cin,
                cout,
                order,
                w.clone(),
                Some(vec![0.1, -0.2, 0.3]),
                Activation::Linear,
                l.clone(),
            )
            .unwrap();
            let mut scratch = vec![0.0; conv.scratch_len()];
            let mut y = vec![0.0; v * cout];
            conv.forward(&Kernels::scalar(), &x, &mut scratch, &mut y);
            let wide = |s: &[f32]| s.iter().map(|&a| a as f64).collect::<Vec<_>>();
            let expected = reference(&dense, v, &wide(&x), cin, &wide(&w), cout, order);
            for i in 0..v * cout {
                let e = expected[i] + [0.1f32, -0.2, 0.3][i % cout] as f64;
                assert!((y[i] as f64 - e).abs() < 1e-5, "order {order} value {i}: {} vs {e}", y[i]);
            }
        }
    }

    /// A ring on `n` of `v` vertices (`first` ..), `-1/2` off-diagonal, the rest isolated.
    fn ring_in(v: usize, first: usize, n: usize) -> (Csr, Vec<f64>) {
        let mut dense = vec![0.0f64; v * v];
        for i in 0..n {
            let (a, b) = (first + i, first + (i + 1) % n);
            dense[a * v + b] = -0.5;
            dense[b * v + a] = -0.5;
        }
        let mut indptr = vec![0u32];
        let (mut indices, mut values) = (vec![], vec![]);
        for i in 0..v {
            for j in 0..v {
                if dense[i * v + j] != 0.0 {
                    indices.push(j as u32);
                    values.push(dense[i * v + j] as f32);
                }
            }
            indptr.push(indices.len() as u32);
        }
        (Csr { rows: v, cols: v, indptr, indices, values }, dense)
    }

    #[test]
    fn structure_and_clenshaw_match_the_dense_reference() {
        // 11 vertices, a 4-ring on 3..7, the others isolated (two runs): the split path; and
        // both sides (cin < cout: recurrence, cin > cout: Clenshaw).
        let v = 11;
        let (l, dense) = ring_in(v, 3, 4);
        for (cin, cout) in [(2, 3), (3, 2), (4, 1)] {
            for order in 1..=6 {
                let w: Vec<f32> =
                    (0..order * cin * cout).map(|i| ((i * 7 % 11) as f32 - 5.0) * 0.1).collect();
                let x: Vec<f32> = (0..v * cin).map(|i| ((i * 5 % 7) as f32 - 3.0) * 0.3).collect();
                let bias: Vec<f32> = (0..cout).map(|i| 0.1 * i as f32 - 0.2).collect();
                let conv = ChebConv::new(
                    v,
                    cin,
                    cout,
                    order,
                    w.clone(),
                    Some(bias.clone()),
                    Activation::Linear,
                    l.clone(),
                )
                .unwrap();
                assert_eq!(conv.uses_clenshaw(), cout < cin);
                assert_eq!(conv.recurrence_vertices(), if order > 1 { 4 } else { v });
                let mut scratch = vec![0.0; conv.scratch_len()];
                let mut y = vec![0.0; v * cout];
                conv.forward(&Kernels::scalar(), &x, &mut scratch, &mut y);
                let mut scratch = vec![0.0; conv.reference_scratch_len()];
                let mut y_ref = vec![0.0; v * cout];
                conv.forward_reference(&Kernels::scalar(), &x, &mut scratch, &mut y_ref);
                let wide = |s: &[f32]| s.iter().map(|&a| a as f64).collect::<Vec<_>>();
                let expected = reference(&dense, v, &wide(&x), cin, &wide(&w), cout, order);
                for i in 0..v * cout {
                    let e = expected[i] + bias[i % cout] as f64;
                    // f32 sums of at most ~30 terms of size <= 3: well inside 1e-5.
                    assert!(
                        (y[i] as f64 - e).abs() < 1e-5,
                        "{cin}->{cout} K={order} {i}: {} vs {e}",
                        y[i]
                    );
                    assert!((y_ref[i] as f64 - e).abs() < 1e-5, "reference {i}");
                }
            }
        }
    }

    #[test]
    fn bad_sizes_are_refused() {
        let l = Csr {
            rows: 2,
            cols: 2,
            indptr: vec![0, 1, 2],
            indices: vec![1, 0],
            values: vec![-1.0, -1.0],
        };
        assert!(ChebConv::new(2, 1, 1, 2, vec![1.0], None, Activation::Linear, l.clone()).is_err());
        assert!(ChebConv::new(3, 1, 1, 1, vec![1.0], None, Activation::Linear, l.clone()).is_err());
        let bad = Csr { indices: vec![1, 2], ..l };
        let e = ChebConv::new(2, 1, 1, 1, vec![1.0], None, Activation::Linear, bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("laplacian") && e.contains("column 2"), "{e}");
    }
}
