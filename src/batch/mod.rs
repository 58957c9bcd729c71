//! Batch steps: many characters of one model stepped together.
//!
//! A [`Batch`] steps a slice of characters by one frame each. Every character is validated first;
//! one with bad input (a NaN pose, a character of another model, ...) gets its own error in the
//! status slice and keeps its state, the others are stepped. The matrix-vector products of a
//! single step become matrix-matrix products over the batch where the weights are worth sharing:
//!
//! - the network (dense layers, LSTM and GRU gate products): `X [B, in] W^T` for all characters
//!   at once, with the transposed f32 weights prepared once per batch object;
//! - the pose blend shapes: `P [B, 9(J-1)] pose_dirs [9(J-1), 3V]`, so the (17 MB for SMPL)
//!   weights are read once per batch instead of once per character. 16-bit weights are widened
//!   once per column chunk and applied to all characters.
//!
//! The per-character stages (features, decoder, skinning) run per character. With
//! [`crate::model::ModelParams::threads`] > 1 the model's persistent workers split every
//! parallel loop; the loops are cut into fixed pieces (one character, or one fixed column chunk
//! of the blend-shape product) that do not depend on the thread count, so results are
//! bit-identical on any thread count. Engines with their own job system can instead call
//! [`Character::step`] from their own threads: [`Model`] is `Sync`, [`Character`] is `Send`.
//!
//! After the first step at a batch size (warm-up), a step allocates nothing.

use crate::character::{check_dt, AdvancePlan, Character};
use crate::decoder::DecoderScratch;
use crate::error::{Error, Result};
use crate::kernels::{Kernels, Weights};
use crate::model::Model;
use crate::network::Layer;
use crate::pool::Parts;
use std::sync::Arc;

/// Columns of the pose blend-shape product per parallel chunk (a multiple of every SIMD level's
/// two-vector width). Fixed, so that the chunking never depends on the thread count.
pub const BLEND_CHUNK_COLUMNS: usize = 512;

/// Smallest batch whose pose blend shapes run as one batched product; smaller batches use the
/// single-step product per character (the weight chunks' widening would not pay). Both sum in
/// the same order, so the choice never changes a result.
pub const BLEND_MIN_BATCH: usize = 4;

impl AsMut<Character> for Character {
    fn as_mut(&mut self) -> &mut Character {
        self
    }
}

/// How a batch computes the network's weight products (dense layers, LSTM and GRU gates).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum NetworkProducts {
    /// [`NetworkProducts::Gemm`] for layers whose weights exceed
    /// [`GEMM_MIN_LAYER_BYTES`] (where reading them once per batch instead of once per character
    /// pays), [`NetworkProducts::PerCharacter`] for smaller ones (their weights stay in cache
    /// across the batch anyway).
    #[default]
    Auto,
    /// One matrix-vector product per character and layer, layer by layer over the batch (the
    /// weights are reused from cache): bit-identical to [`Character::step`].
    PerCharacter,
    /// One matrix-matrix product per layer for the whole batch, `X [B, in] W^T`, with the
    /// weights transposed and widened to f32 once when the batch is made. The summation order
    /// differs from a single step, so results agree to f32 rounding only; through the recurrent
    /// state these differences persist from frame to frame (see tests/dynamics/batch.rs).
    Gemm,
}

/// Weight bytes (as stored) above which [`NetworkProducts::Auto`] batches a layer's products
/// as a matrix-matrix product: about the per-core L2 cache of current x86-64 CPUs.
pub const GEMM_MIN_LAYER_BYTES: usize = 1 << 20;

/// A network layer's weights laid out for batched products: transposed, widened to f32.
#[derive(Clone, Debug)]
enum LayerPlan {
    /// `W^T` `[in, out]` of a dense layer.
    Dense(Vec<f32>),
    /// `W_ih^T` `[in, gates]` and `W_hh^T` `[H, gates]` of an LSTM or GRU layer.
    Recurrent(Vec<f32>, Vec<f32>),
    /// Per-character products (the layer's own forward), or no weights (batch norm,
    /// activation): applied row by row.
    RowWise,
}

/// `W^T` (`[cols, rows]`, f32) of a row-major `[rows, cols]` weight matrix.
fn transposed(w: &Weights, rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = w.get(r * cols + c);
        }
    }
    t
}

fn plan_layer(layer: &Layer, products: NetworkProducts) -> LayerPlan {
    let gemm = |bytes: usize| match products {
        NetworkProducts::Auto => bytes > GEMM_MIN_LAYER_BYTES,
        NetworkProducts::PerCharacter => false,
        NetworkProducts::Gemm => true,
    };
    match layer {
        Layer::Dense(d) if gemm(d.weight().size_bytes()) => {
            LayerPlan::Dense(transposed(d.weight(), d.outputs(), d.inputs()))
        }
        Layer::Lstm(l) if gemm(l.weight_ih().size_bytes() + l.weight_hh().size_bytes()) => {
            LayerPlan::Recurrent(
                transposed(l.weight_ih(), 4 * l.hidden(), l.inputs()),
                transposed(l.weight_hh(), 4 * l.hidden(), l.hidden()),
            )
        }
        Layer::Gru(g) if gemm(g.weight_ih().size_bytes() + g.weight_hh().size_bytes()) => {
            LayerPlan::Recurrent(
                transposed(g.weight_ih(), 3 * g.hidden(), g.inputs()),
                transposed(g.weight_hh(), 3 * g.hidden(), g.hidden()),
            )
        }
        _ => LayerPlan::RowWise,
    }
}

/// Everything a batch step of one model needs, allocated when the batch is made or grows:
/// prepared network weights and buffers for up to [`Batch::capacity`] characters.
///
/// `Send`; a batch is used by one thread at a time (several batches of one model may step
/// from several threads at once; the model's workers then serve one of them and the others
/// run on their own threads, with identical results).
#[derive(Debug)]
pub struct Batch {
    model: Arc<Model>,
    capacity: usize,
    plan: Vec<LayerPlan>,
    /// Width of the widest network layer boundary.
    max_width: usize,
    /// Widest gate vector (4H LSTM, 3H GRU) and widest hidden state of the network.
    max_gates: usize,
    max_hidden: usize,
    /// Per slot: validated (and not failed since).
    valid: Vec<bool>,
    /// Per slot: the network runs this frame (not a start-up frame).
    active: Vec<bool>,
    /// Per slot: the model frames of an advance.
    plans: Vec<AdvancePlan>,
    /// Normalized network inputs `[B, in]`.
    x: Vec<f32>,
    ping: Vec<f32>,
    pong: Vec<f32>,
    gx: Vec<f32>,
    gh: Vec<f32>,
    hidden: Vec<f32>,
    /// Pose features `[B, 9(J-1)]`.
    pose_feature: Vec<f32>,
    /// Pose correctives, chunk-major: chunk `c` holds `[B, width_c]` at `c * B * CHUNK`.
    blend: Vec<f32>,
    /// Widened weight chunks, one `[9(J-1), CHUNK]` buffer per thread.
    packed: Vec<f32>,
    /// Per thread (index: pool participant id): the decoder's buffers, made by
    /// `Decoder::new_scratch`. They hold nothing between frames, so every character a thread
    /// steps uses the thread's set (~2 MB that stays in its L2 cache) instead of its own
    /// (cold after the 63 other characters of a batch of 64).
    decoder_scratch: Vec<DecoderScratch>,
}

impl Batch {
    /// A batch of `model`'s characters with buffers for `capacity` characters (it grows, once,
    /// when a step gets more), network products [`NetworkProducts::Auto`].
    pub fn new(model: Arc<Model>, capacity: usize) -> Batch {
        Batch::with_network_products(model, capacity, NetworkProducts::Auto)
    }

    /// A batch as [`Batch::new`] with the given way of computing the network's products.
    pub fn with_network_products(
        model: Arc<Model>,
        capacity: usize,
        products: NetworkProducts,
    ) -> Batch {
        let (plan, max_width, max_gates, max_hidden) = match model.dynamics() {
            Some(d) => {
                let net = d.network();
                let plan = net.layers().iter().map(|l| plan_layer(l, products)).collect();
                // Widest gate buffer: 4H / 3H batched, 8H / 6H as per-character scratch.
                let mut gates = 0;
                let mut hidden = 0;
                for l in net.layers() {
                    match l {
                        Layer::Lstm(l) => {
                            (gates, hidden) = (gates.max(8 * l.hidden()), hidden.max(l.hidden()))
                        }
                        Layer::Gru(g) => {
                            (gates, hidden) = (gates.max(6 * g.hidden()), hidden.max(g.hidden()))
                        }
                        _ => {}
                    }
                }
                (plan, net.widths().iter().copied().max().unwrap_or(0), gates, hidden)
            }
            None => (Vec::new(), 0, 0, 0),
        };
        let packed =
            vec![0.0; model.threads() * model.body().pose_feature_len() * BLEND_CHUNK_COLUMNS];
        let decoder_scratch = match model.dynamics().and_then(|d| d.decoder()) {
            Some(d) => (0..model.threads()).map(|_| d.new_scratch()).collect(),
            None => Vec::new(),
        };
        let mut batch = Batch {
            model,
            capacity: 0,
            plan,
            max_width,
            max_gates,
            max_hidden,
            valid: Vec::new(),
            active: Vec::new(),
            plans: Vec::new(),
            x: Vec::new(),
            ping: Vec::new(),
            pong: Vec::new(),
            gx: Vec::new(),
            gh: Vec::new(),
            hidden: Vec::new(),
            pose_feature: Vec::new(),
            blend: Vec::new(),
            packed,
            decoder_scratch,
        };
        batch.reserve(capacity);
        batch
    }

    /// The model whose characters this batch steps.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// Characters a step can take without allocating.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Grows the buffers to hold `capacity` characters (no-op when they already do).
    pub fn reserve(&mut self, capacity: usize) {
        if capacity <= self.capacity {
            return;
        }
        let cols = 3 * self.model.num_vertices();
        let chunks = cols.div_ceil(BLEND_CHUNK_COLUMNS);
        let b = capacity;
        let input = self.model.feature_width();
        self.valid = vec![false; b];
        self.active = vec![false; b];
        self.plans = vec![AdvancePlan::default(); b];
        self.x = vec![0.0; b * input];
        self.ping = vec![0.0; b * self.max_width];
        self.pong = vec![0.0; b * self.max_width];
        self.gx = vec![0.0; b * self.max_gates];
        self.gh = vec![0.0; b * self.max_gates];
        self.hidden = vec![0.0; b * self.max_hidden];
        self.pose_feature = vec![0.0; b * self.model.body().pose_feature_len()];
        self.blend = vec![0.0; chunks * b * BLEND_CHUNK_COLUMNS];
        self.capacity = capacity;
    }

    /// Steps every character of `chars` by one frame, like [`Character::step`] on each:
    /// character `i` gets pose `poses[i * 3J .. (i + 1) * 3J]` and translation
    /// `transls[3i .. 3i + 3]`, and `status[i]` is set to `None` when it was stepped or to the
    /// error that kept it from stepping (its state is then unchanged). The characters must be of
    /// this batch's model (the same `Arc`), with any betas and frame counts (start-up frames are
    /// handled per character). Returns the number of characters stepped.
    ///
    /// Results agree with [`Character::step`] to f32 rounding (the batched products sum in
    /// another order) and do not depend on the model's thread count, bit for bit.
    ///
    /// # Errors
    /// When the lengths of `poses`, `transls` or `status` do not fit `chars` (then nothing is
    /// stepped and no status is written).
    pub fn step<C: AsMut<Character> + Send>(
        &mut self,
        chars: &mut [C],
        poses: &[f32],
        transls: &[f32],
        status: &mut [Option<Error>],
    ) -> Result<usize> {
        self.check_lengths(chars.len(), poses, transls, status)?;
        let n = chars.len();
        self.validate(chars, poses, transls, status);
        self.begin_frames(chars, poses, transls, status, Stage::Step);
        self.network(chars);
        let batched_blend = n >= BLEND_MIN_BATCH;
        if batched_blend {
            self.pose_correctives(n);
        }
        self.finish_frames(chars, batched_blend, Stage::Step);
        Ok(status.iter().filter(|s| s.is_none()).count())
    }

    /// Advances every character of `chars` by `dt` seconds of engine time, like
    /// [`Character::advance`] on each with the same `dt` (a crowd shares the frame clock), with
    /// the arguments and statuses of [`Batch::step`]. Each round of model frames runs as one
    /// batched network step over the characters that have a frame in it (characters may have
    /// different clocks: created or teleported at other times), then the outputs are posed
    /// together. Results agree with [`Character::advance`] as [`Batch::step`]'s agree with
    /// [`Character::step`]; zero allocation after warm-up.
    ///
    /// # Errors
    /// As [`Batch::step`], and when `dt` is not finite and > 0 (then nothing is stepped).
    pub fn advance<C: AsMut<Character> + Send>(
        &mut self,
        chars: &mut [C],
        poses: &[f32],
        transls: &[f32],
        dt: f64,
        status: &mut [Option<Error>],
    ) -> Result<usize> {
        self.check_lengths(chars.len(), poses, transls, status)?;
        check_dt(dt)?;
        let n = chars.len();
        self.validate(chars, poses, transls, status);
        let pose_len = 3 * self.model.num_joints();
        for (i, c) in chars.iter_mut().enumerate() {
            if self.valid[i] {
                let (pose, transl) =
                    (&poses[i * pose_len..(i + 1) * pose_len], &transls[3 * i..3 * i + 3]);
                match c.as_mut().plan_advance(pose, transl, dt) {
                    Ok(plan) => self.plans[i] = plan,
                    Err(e) => {
                        self.valid[i] = false;
                        status[i] = Some(e);
                    }
                }
            }
        }
        let rounds = (0..n).filter(|&i| self.valid[i]).map(|i| self.plans[i].frames()).max();
        for round in 0..rounds.unwrap_or(0) {
            self.begin_frames(chars, poses, transls, status, Stage::ModelFrame(round));
            self.network(chars);
            self.finish_model_frames(chars, round);
        }
        self.begin_frames(chars, poses, transls, status, Stage::Output);
        let batched_blend = n >= BLEND_MIN_BATCH;
        if batched_blend {
            self.pose_correctives(n);
        }
        self.finish_frames(chars, batched_blend, Stage::Output);
        Ok(status.iter().filter(|s| s.is_none()).count())
    }

    /// Checks the lengths of a step's arguments against `n` characters and makes room for them.
    fn check_lengths(
        &mut self,
        n: usize,
        poses: &[f32],
        transls: &[f32],
        status: &[Option<Error>],
    ) -> Result<()> {
        let pose_len = 3 * self.model.num_joints();
        let check_len = |what: &str, expected: usize, got: usize| {
            if expected == got {
                Ok(())
            } else {
                Err(Error::Length { what: format!("batch {what} ({n} characters)"), expected, got })
            }
        };
        check_len("poses", n * pose_len, poses.len())?;
        check_len("translations", n * 3, transls.len())?;
        check_len("statuses", n, status.len())?;
        self.reserve(n);
        Ok(())
    }

    /// Frame stage 2 for every active character (nothing when none is or without dynamics).
    fn network<C: AsMut<Character>>(&mut self, chars: &mut [C]) {
        let n = chars.len();
        if self.model.has_dynamics() && self.active[..n].iter().any(|&a| a) {
            let model = Arc::clone(&self.model);
            self.run_network(model.kernels(), chars, n);
        }
    }

    /// Frame stage 3 of round `round` of an advance: each character with a model frame in it
    /// decodes ([`Character::finish_model_frame`]).
    fn finish_model_frames<C: AsMut<Character> + Send>(&mut self, chars: &mut [C], round: u64) {
        let n = chars.len();
        let model = Arc::clone(&self.model);
        let (active, valid, plans) = (&self.active[..n], &self.valid[..n], &self.plans[..n]);
        let chars_p = Parts::new(chars, 1);
        let scratch_p = Parts::new(&mut self.decoder_scratch, 1);
        model.workers().run(n, &|participant, i| {
            if !valid[i] || plans[i].frames() <= round {
                return;
            }
            // SAFETY: the pool runs each index `i` exactly once, and a participant id belongs
            // to one thread during a run (no scratch without a decoder: empty).
            let (ch, scratch) =
                unsafe { (&mut chars_p.get(i)[0], scratch_p.get(participant).first_mut()) };
            ch.as_mut().finish_model_frame(active[i], scratch);
        });
    }

    /// Validates every character before any changes (stage 0): its model, its pose and
    /// translation. `status[i]` gets the error of a character that is not stepped.
    fn validate<C: AsMut<Character>>(
        &mut self,
        chars: &mut [C],
        poses: &[f32],
        transls: &[f32],
        status: &mut [Option<Error>],
    ) {
        let pose_len = 3 * self.model.num_joints();
        for (i, c) in chars.iter_mut().enumerate() {
            let c = c.as_mut();
            let r = if !Arc::ptr_eq(c.model(), &self.model) {
                Err(Error::Mismatch(format!(
                    "batch character {i} belongs to another model than the batch's"
                )))
            } else {
                c.check_frame(&poses[i * pose_len..(i + 1) * pose_len], &transls[3 * i..3 * i + 3])
            };
            self.valid[i] = r.is_ok();
            status[i] = r.err();
        }
    }

    /// Frame stage 1, per character, of `stage`: history and features ([`Stage::Step`],
    /// [`Stage::ModelFrame`]), pose and pose feature ([`Stage::Step`], [`Stage::Output`]),
    /// gathered into the batch's network-input and pose-feature rows.
    fn begin_frames<C: AsMut<Character> + Send>(
        &mut self,
        chars: &mut [C],
        poses: &[f32],
        transls: &[f32],
        status: &mut [Option<Error>],
        stage: Stage,
    ) {
        let n = chars.len();
        let pose_len = 3 * self.model.num_joints();
        let (input, pdim) = (self.model.feature_width(), self.model.body().pose_feature_len());
        let pool = self.model.workers();
        {
            let chars_p = Parts::new(chars, 1);
            let status_p = Parts::new(status, 1);
            let valid_p = Parts::new(&mut self.valid[..n], 1);
            let active_p = Parts::new(&mut self.active[..n], 1);
            let x_p = Parts::new(&mut self.x[..n * input], input);
            let pf_p = Parts::new(&mut self.pose_feature[..n * pdim], pdim);
            let plans = &self.plans[..n];
            pool.run(n, &|_, i| {
                // SAFETY: the pool runs each index `i` exactly once, so these parts are
                // borrowed by this call alone.
                let (ch, st, valid, active, x, pf) = unsafe {
                    (
                        &mut chars_p.get(i)[0],
                        &mut status_p.get(i)[0],
                        &mut valid_p.get(i)[0],
                        &mut active_p.get(i)[0],
                        x_p.get(i),
                        pf_p.get(i),
                    )
                };
                *active = false;
                if !*valid {
                    x.fill(0.0);
                    pf.fill(0.0);
                    return;
                }
                let pose = &poses[i * pose_len..(i + 1) * pose_len];
                let transl = &transls[3 * i..3 * i + 3];
                let ch = ch.as_mut();
                let begun = match stage {
                    Stage::Step => ch.begin_frame(pose, transl),
                    Stage::ModelFrame(round) => {
                        let plan = &plans[i];
                        if plan.frames() <= round {
                            x.fill(0.0);
                            return;
                        }
                        ch.begin_planned_frame(plan, plan.first + round, pose, transl)
                    }
                    Stage::Output => {
                        ch.begin_output(pose, transl);
                        Ok(false)
                    }
                };
                match begun {
                    Ok(a) => {
                        *active = a;
                        if a {
                            x.copy_from_slice(ch.network_input());
                        } else {
                            x.fill(0.0);
                        }
                        pf.copy_from_slice(ch.pose_feature());
                    }
                    Err(e) => {
                        *valid = false;
                        *st = Some(e);
                        x.fill(0.0);
                        pf.fill(0.0);
                    }
                }
            });
        }
    }

    /// Frame stage 3, fixed column chunks: the pose blend shapes of all `n` characters at once,
    /// `P [n, 9(J-1)] pose_dirs`, into `blend` (chunk-major).
    fn pose_correctives(&mut self, n: usize) {
        let model = Arc::clone(&self.model);
        let (kernels, pool, body) = (model.kernels(), model.workers(), model.body());
        let pdim = body.pose_feature_len();
        let cols = 3 * model.num_vertices();
        let chunks = cols.div_ceil(BLEND_CHUNK_COLUMNS);
        let chunk_stride = n * BLEND_CHUNK_COLUMNS;
        let packed_p = Parts::new(&mut self.packed, pdim * BLEND_CHUNK_COLUMNS);
        let blend_p = Parts::new(&mut self.blend[..chunks * chunk_stride], chunk_stride);
        let pf = &self.pose_feature[..n * pdim];
        pool.run(chunks, &|participant, c| {
            let c0 = c * BLEND_CHUNK_COLUMNS;
            let w = BLEND_CHUNK_COLUMNS.min(cols - c0);
            // SAFETY: a participant id belongs to one thread during a run, and the pool
            // runs each chunk index once.
            let (buf, y) = unsafe { (packed_p.get(participant), blend_p.get(c)) };
            let (buf, y) = (&mut buf[..pdim * w], &mut y[..n * w]);
            body.pose_dirs.widen_columns(cols, c0, w, buf);
            kernels.blend_matmul(pf, n, pdim, buf, w, y);
        });
    }

    /// Frame stage 4, per character ([`Character::finish_frame`]): the pose correctives into its
    /// rest offsets (from `blend`, or its own product for a small batch), then the decoder, the
    /// dynamic offsets and skinning.
    fn finish_frames<C: AsMut<Character> + Send>(
        &mut self,
        chars: &mut [C],
        batched_blend: bool,
        stage: Stage,
    ) {
        let n = chars.len();
        let model = Arc::clone(&self.model);
        let (kernels, pool, body) = (model.kernels(), model.workers(), model.body());
        let pdim = body.pose_feature_len();
        let cols = 3 * model.num_vertices();
        let chunks = cols.div_ceil(BLEND_CHUNK_COLUMNS);
        let chunk_stride = n * BLEND_CHUNK_COLUMNS;
        {
            let blend = &self.blend[..chunks * chunk_stride];
            let pose_features = &self.pose_feature[..n * pdim];
            let active = &self.active[..n];
            let valid = &self.valid[..n];
            let plans = &self.plans[..n];
            let chars_p = Parts::new(chars, 1);
            let scratch_p = Parts::new(&mut self.decoder_scratch, 1);
            pool.run(n, &|participant, i| {
                if !valid[i] {
                    return;
                }
                // SAFETY: the pool runs each index `i` exactly once, and a participant id
                // belongs to one thread during a run (no scratch without a decoder: empty).
                let (ch, scratch) =
                    unsafe { (&mut chars_p.get(i)[0], scratch_p.get(participant).first_mut()) };
                let ch = ch.as_mut();
                let rest = ch.rest_offsets_mut();
                if batched_blend {
                    for c in 0..chunks {
                        let c0 = c * BLEND_CHUNK_COLUMNS;
                        let w = BLEND_CHUNK_COLUMNS.min(cols - c0);
                        let at = c * chunk_stride + i * w;
                        rest[c0..c0 + w].copy_from_slice(&blend[at..at + w]);
                    }
                } else {
                    rest.fill(0.0);
                    let pf = &pose_features[i * pdim..(i + 1) * pdim];
                    kernels.vecmat_acc(&body.pose_dirs, pdim, cols, pf, rest);
                }
                match stage {
                    Stage::Output => ch.finish_output(&plans[i]),
                    _ => ch.finish_frame(active[i], scratch),
                }
            });
        }
    }

    /// The network of every active character, batched: layer by layer, `ping` holds the rows
    /// `[n, width]` flowing into the layer; at the end it holds the network outputs.
    fn run_network<C: AsMut<Character>>(&mut self, kernels: &Kernels, chars: &mut [C], n: usize) {
        let model = Arc::clone(&self.model);
        let net = model.dynamics().expect("checked by the caller").network();
        let widths = net.widths();
        let w0 = widths[0];
        self.ping[..n * w0].copy_from_slice(&self.x[..n * w0]);
        for (li, (layer, plan)) in net.layers().iter().zip(&self.plan).enumerate() {
            let (win, wout) = (widths[li], widths[li + 1]);
            let src = &self.ping[..n * win];
            let dst = &mut self.pong[..n * wout];
            match (layer, plan) {
                (Layer::Dense(d), LayerPlan::Dense(wt)) => {
                    dst.fill(0.0);
                    kernels.matmul_acc(src, n, win, wt, wout, dst);
                    for row in dst.chunks_exact_mut(wout) {
                        if let Some(b) = d.bias() {
                            row.iter_mut().zip(b).for_each(|(v, b)| *v += b);
                        }
                        d.activation().apply(row);
                    }
                }
                (Layer::Lstm(_) | Layer::Gru(_), LayerPlan::Recurrent(wih, whh)) => {
                    let gates = GateProducts {
                        hidden: &mut self.hidden,
                        gx: &mut self.gx,
                        gh: &mut self.gh,
                    };
                    let range = net.state_range(li);
                    let active = &self.active[..n];
                    recurrent_gemm(
                        kernels,
                        layer,
                        range,
                        (wih, whh),
                        (src, win),
                        dst,
                        chars,
                        active,
                        gates,
                    );
                }
                (Layer::Dense(d), LayerPlan::RowWise) => {
                    for (x, y) in src.chunks_exact(win).zip(dst.chunks_exact_mut(wout)) {
                        d.forward(kernels, x, y);
                    }
                }
                (Layer::Lstm(_) | Layer::Gru(_), LayerPlan::RowWise) => {
                    let range = net.state_range(li);
                    let scratch = &mut self.gx[..];
                    for (i, c) in chars.iter_mut().enumerate().take(n) {
                        let (x, y) =
                            (&src[i * win..(i + 1) * win], &mut dst[i * wout..(i + 1) * wout]);
                        let Some(state) = recurrent_state(c.as_mut(), self.active[i], &range)
                        else {
                            y.fill(0.0);
                            continue;
                        };
                        match layer {
                            Layer::Lstm(l) => l.forward(kernels, x, state, scratch, y),
                            Layer::Gru(g) => g.forward(kernels, x, state, scratch, y),
                            _ => unreachable!("matched above"),
                        }
                    }
                }
                (Layer::BatchNorm(b), _) => {
                    for (x, y) in src.chunks_exact(win).zip(dst.chunks_exact_mut(wout)) {
                        b.forward(x, y);
                    }
                }
                (Layer::Activation(a), _) => {
                    dst.copy_from_slice(src);
                    for row in dst.chunks_exact_mut(wout) {
                        a.apply(row);
                    }
                }
                _ => unreachable!("the plan is made from these layers"),
            }
            std::mem::swap(&mut self.ping, &mut self.pong);
        }
        // Each active character's network output where its own step would leave it.
        let wout = net.output_width();
        for (i, c) in chars.iter_mut().enumerate().take(n) {
            if let (true, Some((_, y))) = (self.active[i], c.as_mut().network_parts_mut()) {
                y.copy_from_slice(&self.ping[i * wout..(i + 1) * wout]);
            }
        }
    }
}

/// Which part of a frame a parallel per-character stage runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stage {
    /// A step: one model frame and its output.
    Step,
    /// Round `r` of an advance's model frames (for characters with more than `r` frames).
    ModelFrame(u64),
    /// The output of an advance.
    Output,
}

/// The recurrent state of one layer (`range` of the flat state) of an active character.
fn recurrent_state<'a>(
    c: &'a mut Character,
    active: bool,
    range: &std::ops::Range<usize>,
) -> Option<&'a mut [f32]> {
    let (state, _) = c.network_parts_mut().filter(|_| active)?;
    Some(&mut state[range.clone()])
}

/// The batch's buffers of one recurrent layer's batched products.
struct GateProducts<'a> {
    /// Hidden states `[n, H]`.
    hidden: &'a mut [f32],
    /// Input gate products `[n, gates]`.
    gx: &'a mut [f32],
    /// Recurrent gate products `[n, gates]`.
    gh: &'a mut [f32],
}

/// One LSTM or GRU layer of the batched network as two matrix products: `X W_ih^T` and
/// `H W_hh^T` for all `n` characters (transposed weights `wt`), then each active character's
/// cell on its own state; inactive rows of `dst` are zero.
#[allow(clippy::too_many_arguments)]
fn recurrent_gemm<C: AsMut<Character>>(
    kernels: &Kernels,
    layer: &Layer,
    range: std::ops::Range<usize>,
    (wih, whh): (&[f32], &[f32]),
    (src, win): (&[f32], usize),
    dst: &mut [f32],
    chars: &mut [C],
    active: &[bool],
    bufs: GateProducts<'_>,
) {
    let n = active.len();
    let (h, g) = match layer {
        Layer::Lstm(l) => (l.hidden(), 4 * l.hidden()),
        Layer::Gru(l) => (l.hidden(), 3 * l.hidden()),
        _ => unreachable!("a recurrent layer"),
    };
    let hm = &mut bufs.hidden[..n * h];
    for (i, c) in chars.iter_mut().enumerate().take(n) {
        let row = &mut hm[i * h..(i + 1) * h];
        match recurrent_state(c.as_mut(), active[i], &range) {
            Some(state) => row.copy_from_slice(&state[..h]),
            None => row.fill(0.0),
        }
    }
    let (gx, gh) = (&mut bufs.gx[..n * g], &mut bufs.gh[..n * g]);
    gx.fill(0.0);
    gh.fill(0.0);
    kernels.matmul_acc(src, n, win, wih, g, gx);
    kernels.matmul_acc(hm, n, h, whh, g, gh);
    for (i, c) in chars.iter_mut().enumerate().take(n) {
        let y = &mut dst[i * h..(i + 1) * h];
        let Some(state) = recurrent_state(c.as_mut(), active[i], &range) else {
            y.fill(0.0);
            continue;
        };
        let (gxi, ghi) = (&gx[i * g..(i + 1) * g], &gh[i * g..(i + 1) * g]);
        match layer {
            Layer::Lstm(l) => {
                let (hs, cs) = state.split_at_mut(h);
                kernels.lstm_cell(gxi, ghi, l.bias(), cs, hs);
                y.copy_from_slice(hs);
            }
            Layer::Gru(l) => {
                kernels.gru_cell(gxi, ghi, l.bias_ih(), l.bias_hh(), state);
                y.copy_from_slice(state);
            }
            _ => unreachable!("a recurrent layer"),
        }
    }
}
