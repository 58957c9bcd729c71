//! A loaded dynamics model (`*.dsnet.safetensors`, docs/FORMAT.md section 2): input features or
//! raw input, input normalization, the recurrent network, the mesh decoder and output
//! denormalization, plus the body it was made for.
//!
//! [`DynamicsModel`] is immutable and shared by every character of a model; [`DynamicsState`]
//! holds one character's frame history, recurrent state and every buffer a step needs, so that a
//! step allocates nothing.
//!
//! The file is read by [`crate::format::dynamics_file`].

use crate::body::BodyModel;
use crate::decoder::{Decoder, DecoderScratch, Stage};
use crate::error::{check_input, Error, Result};
use crate::features::{FeatureSet, FrameHistory, Startup};
use crate::kernels::{Csr, Kernels, WeightStorage, Weights};
use crate::network::{Activation, BatchNorm, Dense, Gru, Layer, LayerStack, Lstm, NetworkState};
use crate::pool::Team;

/// Where a frame's decode runs ([`DynamicsModel::finish_frame_on`]).
pub(crate) enum DecodeOn<'a> {
    /// On the state's own decoder buffers, on the calling thread.
    Own,
    /// On given buffers (a batch worker's), on the calling thread.
    Scratch(&'a mut DecoderScratch),
    /// On the state's own buffers, split over a team (a single character's parallel frame,
    /// [`crate::decoder::Decoder::forward_on`]).
    Team(&'a Team<'a>),
}

/// The body a dynamics model was trained for (the `body` metadata).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BodySpec {
    /// Vertex count V.
    pub num_vertices: usize,
    /// Joint count J (the pose has J axis-angle triples).
    pub num_joints: usize,
    /// Topology fingerprint (16 lowercase hex digits, FORMAT.md section 1).
    pub topology: String,
    /// Rest-shape fingerprint, when the file records one.
    pub rest_shape: Option<String>,
}

/// What the network reads each frame.
#[derive(Clone, Debug, PartialEq)]
pub enum InputSpec {
    /// The caller supplies each frame's vector of this width.
    Raw {
        /// Input width.
        width: usize,
    },
    /// Features computed from the pose history (FORMAT.md section 2.2).
    Features(FeatureSet),
}

impl InputSpec {
    /// Width of the network's input vector.
    pub fn width(&self) -> usize {
        match self {
            InputSpec::Raw { width } => *width,
            InputSpec::Features(f) => f.width(),
        }
    }
}

/// A per-value affine normalization: `(x - mean) / std` (input) or `y * std + mean` (output).
#[derive(Clone, Debug, PartialEq)]
pub struct Normalization {
    /// Per-value mean.
    pub mean: Vec<f32>,
    /// Per-value standard deviation (non-zero).
    pub std: Vec<f32>,
}

/// A dynamics model loaded from a `*.dsnet.safetensors` file.
#[derive(Clone, Debug, PartialEq)]
pub struct DynamicsModel {
    pub(crate) frame_rate: f64,
    pub(crate) startup: Startup,
    pub(crate) body: Option<BodySpec>,
    pub(crate) input: InputSpec,
    pub(crate) input_norm: Option<Normalization>,
    pub(crate) network: LayerStack,
    pub(crate) decoder: Option<Decoder>,
    pub(crate) output_norm: Option<Normalization>,
    pub(crate) source: Option<String>,
}

impl DynamicsModel {
    /// The same model with its decoder's Chebyshev convolutions computing in `compute`
    /// ([`Decoder::with_compute`]; `ModelParams::decoder_compute`, applied at model load).
    pub fn with_decoder_compute(mut self, compute: crate::kernels::DecoderCompute) -> Self {
        self.decoder = self.decoder.map(|d| d.with_compute(compute));
        self
    }

    /// The same model with the weight matrices of its dense, LSTM and GRU layers (network) and
    /// of its dense decoder stages kept in `storage` (`ModelParams::dense_weights`, applied at
    /// model load): [`WeightStorage::AsStored`] keeps each tensor's file dtype, F16/Bf16 round to
    /// nearest even ([`Weights::to_storage`]). Biases, normalizations and Chebyshev filters
    /// (kilobytes, compute bound) stay f32.
    ///
    /// # Errors
    /// A tensor error naming the layer when a weight does not fit the 16-bit range;
    /// [`Error::InvalidArgument`] for [`WeightStorage::Int8`].
    pub fn with_dense_weights(mut self, storage: WeightStorage) -> Result<DynamicsModel> {
        if storage == WeightStorage::AsStored {
            return Ok(self);
        }
        if storage == WeightStorage::Int8 {
            return Err(Error::InvalidArgument(
                "dense weights cannot be int8 (a pose-blend-shape storage only)".into(),
            ));
        }
        let convert = |name: String, w: &Weights| -> Result<Weights> {
            let c = w.to_storage(storage);
            crate::error::check_finite_tensor(&name, (0..c.len()).map(|i| c.get(i)))?;
            Ok(c)
        };
        let dense = |name: String, d: &Dense| -> Result<Dense> {
            let w = convert(name, d.weight())?;
            Dense::new(d.inputs(), d.outputs(), w, d.bias().map(<[f32]>::to_vec), d.activation())
        };
        let mut layers = Vec::with_capacity(self.network.layers().len());
        for (i, layer) in self.network.layers().iter().enumerate() {
            let name = |t: &str| format!("network.{i}.{t} (as {storage:?})");
            layers.push(match layer {
                Layer::Dense(d) => Layer::Dense(dense(name("weight"), d)?),
                Layer::Lstm(l) => Layer::Lstm(Lstm::new(
                    l.inputs(),
                    l.hidden(),
                    convert(name("weight_ih"), l.weight_ih())?,
                    convert(name("weight_hh"), l.weight_hh())?,
                    l.bias().to_vec(),
                )?),
                Layer::Gru(g) => Layer::Gru(Gru::new(
                    g.inputs(),
                    g.hidden(),
                    convert(name("weight_ih"), g.weight_ih())?,
                    convert(name("weight_hh"), g.weight_hh())?,
                    g.bias_ih().to_vec(),
                    g.bias_hh().to_vec(),
                )?),
                other => other.clone(),
            });
        }
        self.network = LayerStack::new(self.network.input_width(), layers)?;
        if let Some(decoder) = &self.decoder {
            let mut stages = Vec::with_capacity(decoder.stages().len());
            for (i, stage) in decoder.stages().iter().enumerate() {
                stages.push(match stage {
                    Stage::Dense(d) => {
                        Stage::Dense(dense(format!("decoder.{i}.weight (as {storage:?})"), d)?)
                    }
                    other => other.clone(),
                });
            }
            self.decoder = Some(Decoder::new(decoder.input_width(), stages)?);
        }
        Ok(self)
    }

    /// Frames per second the model was trained at.
    pub fn frame_rate(&self) -> f64 {
        self.frame_rate
    }
    /// The start-up policy of the feature history.
    pub fn startup(&self) -> Startup {
        self.startup
    }
    /// The body the model was made for (absent for raw-input files without one).
    pub fn body(&self) -> Option<&BodySpec> {
        self.body.as_ref()
    }
    /// What the network reads.
    pub fn input(&self) -> &InputSpec {
        &self.input
    }
    /// True for raw-input models (the caller supplies each frame's vector).
    pub fn is_raw(&self) -> bool {
        matches!(self.input, InputSpec::Raw { .. })
    }
    /// Width of the network's input (features or raw).
    pub fn input_width(&self) -> usize {
        self.input.width()
    }
    /// The input normalization, if any.
    pub fn input_normalization(&self) -> Option<&Normalization> {
        self.input_norm.as_ref()
    }
    /// The network (batch norms folded).
    pub fn network(&self) -> &LayerStack {
        &self.network
    }
    /// Width of the latent (the network's output, the decoder's input).
    pub fn latent_width(&self) -> usize {
        self.network.output_width()
    }
    /// The decoder, if the file has one.
    pub fn decoder(&self) -> Option<&Decoder> {
        self.decoder.as_ref()
    }
    /// The output normalization, if any.
    pub fn output_normalization(&self) -> Option<&Normalization> {
        self.output_norm.as_ref()
    }
    /// Width of the final output (3V for a model of dynamic offsets).
    pub fn output_width(&self) -> usize {
        self.decoder.as_ref().map_or(self.network.output_width(), Decoder::output_width)
    }
    /// The file's free-text `source`, if any.
    pub fn source(&self) -> Option<&str> {
        self.source.as_deref()
    }

    /// Checks that `body` is the body this model was made for: vertex and joint counts, topology
    /// fingerprint, and the rest-shape fingerprint when the file records one. A raw-input model
    /// without a `body` entry fits no body (it produces no offsets).
    pub fn check_body(&self, body: &BodyModel) -> Result<()> {
        let Some(spec) = &self.body else {
            return Err(Error::Mismatch(
                "the dynamics model records no body (a raw-input network)".into(),
            ));
        };
        if spec.num_vertices != body.num_vertices() {
            return Err(Error::Mismatch(format!(
                "the dynamics model was made for a body of {} vertices, this body has {}",
                spec.num_vertices,
                body.num_vertices()
            )));
        }
        if spec.num_joints != body.num_joints() {
            return Err(Error::Mismatch(format!(
                "the dynamics model was made for a body of {} joints, this body has {}",
                spec.num_joints,
                body.num_joints()
            )));
        }
        let topology = body.fingerprint_topology();
        if spec.topology != topology {
            return Err(Error::Mismatch(format!(
                "the dynamics model was made for another mesh (topology fingerprint {}, this body's is {topology})",
                spec.topology
            )));
        }
        if let Some(rest) = &spec.rest_shape {
            let actual = body.fingerprint_rest_shape();
            if *rest != actual {
                return Err(Error::Mismatch(format!(
                    "the dynamics model was made for another rest shape (fingerprint {rest}, this body's is {actual})"
                )));
            }
        }
        Ok(())
    }

    /// Fresh per-character state: empty history, zero recurrent state, all buffers allocated.
    pub fn new_state(&self) -> DynamicsState {
        let history = match &self.input {
            InputSpec::Features(f) => Some(FrameHistory::new(f.num_joints(), self.startup)),
            InputSpec::Raw { .. } => None,
        };
        DynamicsState {
            history,
            network: self.network.new_state(),
            decoder: self.decoder.as_ref().map(Decoder::new_scratch),
            input: vec![0.0; self.input_width()],
            normalized: vec![0.0; self.input_width()],
            latent: vec![0.0; self.latent_width()],
        }
    }

    /// One frame of a feature-input model: pushes `pose` (3J axis-angle numbers) and `transl`
    /// into the history, then, when the features are complete, computes them (`betas`: the
    /// character's shape coefficients), runs the network and the decoder and writes the
    /// denormalized output (the dynamic offsets, `[V, 3]` vertex-major) to `out`, returning true.
    /// During a start-up frame that gives no output, `out` is zero-filled, the network does not
    /// advance, and it returns false. Lengths and finiteness are checked before the state changes.
    ///
    /// The three stages ([`DynamicsModel::begin_frame`], [`DynamicsModel::network_forward`],
    /// [`DynamicsModel::finish_frame`]) are the ones a character's and a batch's step run.
    pub fn step(
        &self,
        kernels: &Kernels,
        state: &mut DynamicsState,
        pose: &[f32],
        transl: &[f32],
        betas: &[f32],
        out: &mut [f32],
    ) -> Result<bool> {
        self.check_out(out)?;
        if !self.begin_frame(state, pose, transl, betas)? {
            out.fill(0.0);
            return Ok(false);
        }
        self.network_forward(kernels, state, out);
        self.finish_frame(kernels, state, None, out);
        Ok(true)
    }

    /// Frame stage 1 of a feature-input model: validates the state and `betas`, pushes `pose`
    /// and `transl` into the history (which validates them before it changes) and, when the
    /// features are complete, computes them and their normalization
    /// ([`DynamicsState::network_input`]) and returns true; in a start-up frame returns false
    /// (the network must not run).
    pub fn begin_frame(
        &self,
        state: &mut DynamicsState,
        pose: &[f32],
        transl: &[f32],
        betas: &[f32],
    ) -> Result<bool> {
        let InputSpec::Features(features) = &self.input else {
            return Err(Error::InvalidArgument(
                "this dynamics model takes raw input: call step_raw with each frame's vector"
                    .into(),
            ));
        };
        self.check_state(state)?;
        crate::error::check_finite("betas", betas)?;
        let history = state.history.as_mut().expect("feature models have a history (checked)");
        if !history.push(pose, transl)? {
            return Ok(false);
        }
        features.compute(history, betas, &mut state.input)?;
        self.normalize_input(&state.input, &mut state.normalized);
        Ok(true)
    }

    /// Frame stage 2, one character: the network on the state's normalized input, advancing the
    /// recurrent state; its output goes to the state's latent when there is a decoder, else to
    /// `out` (`[output width]`, the model's output before denormalization). A batch computes
    /// this stage for many characters at once and writes each output where this one would.
    pub fn network_forward(&self, kernels: &Kernels, state: &mut DynamicsState, out: &mut [f32]) {
        let DynamicsState { network, normalized, latent, .. } = state;
        let y = if self.decoder.is_some() { latent } else { out };
        self.network.step(kernels, network, normalized, y).expect("lengths checked at load");
    }

    /// Frame stage 3: the decoder on the state's latent (on `scratch`, made by this model's
    /// `Decoder::new_scratch`, when given, e.g. one per batch worker thread; else on the state's
    /// own decoder buffers, which hold nothing between frames) into `out`, then the output
    /// denormalization of `out`.
    pub fn finish_frame(
        &self,
        kernels: &Kernels,
        state: &mut DynamicsState,
        scratch: Option<&mut DecoderScratch>,
        out: &mut [f32],
    ) {
        let on = scratch.map_or(DecodeOn::Own, DecodeOn::Scratch);
        self.finish_frame_on(kernels, state, on, out);
    }

    /// [`DynamicsModel::finish_frame`] with the decode where `on` says (the same bits
    /// everywhere).
    pub(crate) fn finish_frame_on(
        &self,
        kernels: &Kernels,
        state: &mut DynamicsState,
        on: DecodeOn<'_>,
        out: &mut [f32],
    ) {
        if let Some(d) = &self.decoder {
            let own = state.decoder.as_mut().expect("a decoder has a scratch");
            let z = &state.latent;
            match on {
                DecodeOn::Own => d.forward(kernels, own, z, out),
                DecodeOn::Scratch(scratch) => d.forward(kernels, scratch, z, out),
                DecodeOn::Team(team) => d.forward_on(kernels, own, z, out, team),
            }
            .expect("lengths checked at load");
        }
        self.denormalize_output(out);
    }

    /// One frame of a raw-input model (or any model given its network input directly): normalizes
    /// `x`, runs the network (carrying its state) and the decoder, and writes the denormalized
    /// output to `out`. Lengths and finiteness are checked before the state changes.
    pub fn step_raw(
        &self,
        kernels: &Kernels,
        state: &mut DynamicsState,
        x: &[f32],
        out: &mut [f32],
    ) -> Result<()> {
        check_input("network input", x, self.input_width())?;
        self.check_out(out)?;
        self.check_state(state)?;
        self.normalize_input(x, &mut state.normalized);
        self.network_forward(kernels, state, out);
        self.finish_frame(kernels, state, None, out);
        Ok(())
    }

    /// The features of the history's newest frame (stage call): fails when the model takes raw
    /// input or the history is not complete under the start-up policy.
    pub fn features(&self, state: &DynamicsState, betas: &[f32], out: &mut [f32]) -> Result<()> {
        let (InputSpec::Features(features), Some(history)) = (&self.input, &state.history) else {
            return Err(Error::InvalidArgument(
                "this dynamics model takes raw input, it has no features".into(),
            ));
        };
        features.compute(history, betas, out)
    }

    /// The network alone on a given input (stage call): normalizes `x`, advances the recurrent
    /// state and writes the latent (width [`DynamicsModel::latent_width`]).
    pub fn network_step(
        &self,
        kernels: &Kernels,
        state: &mut DynamicsState,
        x: &[f32],
        latent: &mut [f32],
    ) -> Result<()> {
        check_input("network input", x, self.input_width())?;
        if latent.len() != self.latent_width() {
            return Err(Error::Length {
                what: "latent".into(),
                expected: self.latent_width(),
                got: latent.len(),
            });
        }
        self.check_state(state)?;
        self.normalize_input(x, &mut state.normalized);
        self.network.step(kernels, &mut state.network, &state.normalized, latent)
    }

    /// The decoder alone on a given latent (stage call), denormalized into `out` (width
    /// [`DynamicsModel::output_width`]); the recurrent state is not touched.
    pub fn decode(
        &self,
        kernels: &Kernels,
        state: &mut DynamicsState,
        latent: &[f32],
        out: &mut [f32],
    ) -> Result<()> {
        self.decode_on(kernels, state, DecodeOn::Own, latent, out)
    }

    /// [`DynamicsModel::decode`] with the decode where `on` says (the state's own decoder
    /// buffers hold nothing between frames).
    pub(crate) fn decode_on(
        &self,
        kernels: &Kernels,
        state: &mut DynamicsState,
        on: DecodeOn<'_>,
        latent: &[f32],
        out: &mut [f32],
    ) -> Result<()> {
        check_input("latent", latent, self.latent_width())?;
        self.check_out(out)?;
        self.check_state(state)?;
        match (&self.decoder, state.decoder.as_mut(), on) {
            (Some(d), _, DecodeOn::Scratch(scratch)) => d.forward(kernels, scratch, latent, out)?,
            (Some(d), Some(own), DecodeOn::Own) => d.forward(kernels, own, latent, out)?,
            (Some(d), Some(own), DecodeOn::Team(team)) => {
                d.forward_on(kernels, own, latent, out, team)?
            }
            _ => out.copy_from_slice(latent),
        }
        self.denormalize_output(out);
        Ok(())
    }

    fn normalize_input(&self, x: &[f32], y: &mut [f32]) {
        match &self.input_norm {
            Some(n) => {
                for (((yi, xi), m), s) in y.iter_mut().zip(x).zip(&n.mean).zip(&n.std) {
                    *yi = (xi - m) / s;
                }
            }
            None => y.copy_from_slice(x),
        }
    }

    fn denormalize_output(&self, y: &mut [f32]) {
        if let Some(n) = &self.output_norm {
            for ((yi, m), s) in y.iter_mut().zip(&n.mean).zip(&n.std) {
                *yi = *yi * s + m;
            }
        }
    }

    fn check_out(&self, out: &[f32]) -> Result<()> {
        if out.len() != self.output_width() {
            return Err(Error::Length {
                what: "dynamics output".into(),
                expected: self.output_width(),
                got: out.len(),
            });
        }
        Ok(())
    }

    fn check_state(&self, state: &DynamicsState) -> Result<()> {
        let fits = state.input.len() == self.input_width()
            && state.normalized.len() == self.input_width()
            && state.latent.len() == self.latent_width()
            && state.network.values().len() == self.network.state_len()
            && state.decoder.is_some() == self.decoder.is_some()
            && match (&self.input, &state.history) {
                (InputSpec::Features(f), Some(h)) => h.num_joints() == f.num_joints(),
                (InputSpec::Raw { .. }, None) => true,
                _ => false,
            };
        if fits {
            Ok(())
        } else {
            Err(Error::Mismatch("the dynamics state was made for another model".into()))
        }
    }
}

/// One character's dynamics state: the frame history (feature models), the network's recurrent
/// state, and preallocated buffers.
#[derive(Clone, Debug, PartialEq)]
pub struct DynamicsState {
    history: Option<FrameHistory>,
    network: NetworkState,
    decoder: Option<DecoderScratch>,
    input: Vec<f32>,
    normalized: Vec<f32>,
    latent: Vec<f32>,
}

impl DynamicsState {
    /// Clears the history and the recurrent state: the next step is frame 0 again.
    pub fn reset(&mut self) {
        if let Some(h) = &mut self.history {
            h.reset();
        }
        self.network.reset();
    }
    /// The frame history (absent for raw-input models).
    pub fn history(&self) -> Option<&FrameHistory> {
        self.history.as_ref()
    }
    /// The frame history, mutable (for restoring a saved state).
    pub fn history_mut(&mut self) -> Option<&mut FrameHistory> {
        self.history.as_mut()
    }
    /// The network's recurrent state.
    pub fn network(&self) -> &NetworkState {
        &self.network
    }
    /// The network's recurrent state, mutable (for restoring a saved state).
    pub fn network_mut(&mut self) -> &mut NetworkState {
        &mut self.network
    }
    /// The latent of the last network step (zero before the first).
    pub fn latent(&self) -> &[f32] {
        &self.latent
    }
    /// The network input of the last feature step (the features before normalization).
    pub fn last_input(&self) -> &[f32] {
        &self.input
    }
    /// The recurrent state (flat, layer order) and where frame stage 2 leaves the network's
    /// output (the latent when `model` has a decoder, else `out`): for a batch that computes
    /// stage 2 for many characters at once.
    pub(crate) fn recurrent_and_output_mut<'a>(
        &'a mut self,
        model: &DynamicsModel,
        out: &'a mut [f32],
    ) -> (&'a mut [f32], &'a mut [f32]) {
        let y = if model.decoder.is_some() { &mut self.latent[..] } else { out };
        (self.network.values_mut(), y)
    }
    /// The normalized network input of the last feature step (what the network reads).
    pub fn network_input(&self) -> &[f32] {
        &self.normalized
    }
}

// ---------------------------------------------------------------------------------------------
// Content hash (the identity of a model built in memory).

/// Feeds a model's content to a hasher as bytes: sizes and names as little-endian numbers and
/// UTF-8, every tensor as the bytes of its stored values (f32, f16 or bf16, little-endian), in
/// the order of the file layout. Two models hash alike exactly when they compute alike.
struct ContentHasher<'a> {
    write: &'a mut dyn FnMut(&[u8]),
}

impl ContentHasher<'_> {
    fn bytes(&mut self, b: &[u8]) {
        (self.write)(&(b.len() as u64).to_le_bytes());
        (self.write)(b);
    }
    fn tag(&mut self, s: &str) {
        self.bytes(s.as_bytes());
    }
    fn size(&mut self, n: usize) {
        (self.write)(&(n as u64).to_le_bytes());
    }
    fn number(&mut self, x: f64) {
        (self.write)(&x.to_le_bytes());
    }
    fn f32s(&mut self, v: &[f32]) {
        self.size(v.len());
        for x in v {
            (self.write)(&x.to_le_bytes());
        }
    }
    fn optional(&mut self, v: Option<&[f32]>) {
        match v {
            Some(v) => self.f32s(v),
            None => self.tag("none"),
        }
    }
    fn weights(&mut self, w: &Weights) {
        self.tag(w.dtype_name());
        self.size(w.len());
        match w {
            Weights::F32(v) => v.iter().for_each(|x| (self.write)(&x.to_le_bytes())),
            Weights::F16(v) => v.iter().for_each(|x| (self.write)(&x.to_le_bytes())),
            Weights::Bf16(v) => v.iter().for_each(|x| (self.write)(&x.to_le_bytes())),
            Weights::I8(q) => {
                q.values().iter().for_each(|x| (self.write)(&x.to_le_bytes()));
                self.f32s(q.scales());
            }
        }
    }
    fn csr(&mut self, m: &Csr) {
        self.size(m.rows);
        self.size(m.cols);
        self.size(m.indptr.len());
        m.indptr.iter().for_each(|x| (self.write)(&x.to_le_bytes()));
        self.size(m.indices.len());
        m.indices.iter().for_each(|x| (self.write)(&x.to_le_bytes()));
        self.f32s(&m.values);
    }
    fn activation(&mut self, a: Activation) {
        self.tag(a.name());
        match a {
            Activation::LeakyRelu { alpha } | Activation::Elu { alpha } => {
                self.number(alpha as f64)
            }
            _ => {}
        }
    }
    fn dense(&mut self, d: &Dense) {
        self.size(d.inputs());
        self.size(d.outputs());
        self.weights(d.weight());
        self.optional(d.bias());
        self.activation(d.activation());
    }
    fn batch_norm(&mut self, b: &BatchNorm) {
        self.f32s(b.scale());
        self.f32s(b.shift());
    }
    fn normalization(&mut self, n: Option<&Normalization>) {
        match n {
            Some(n) => {
                self.f32s(&n.mean);
                self.f32s(&n.std);
            }
            None => self.tag("none"),
        }
    }
    fn layer(&mut self, layer: &Layer) {
        self.tag(layer.type_name());
        match layer {
            Layer::Dense(d) => self.dense(d),
            Layer::Lstm(l) => {
                self.size(l.inputs());
                self.size(l.hidden());
                self.weights(l.weight_ih());
                self.weights(l.weight_hh());
                self.f32s(l.bias());
            }
            Layer::Gru(g) => {
                self.size(g.inputs());
                self.size(g.hidden());
                self.weights(g.weight_ih());
                self.weights(g.weight_hh());
                self.f32s(g.bias_ih());
                self.f32s(g.bias_hh());
            }
            Layer::BatchNorm(b) => self.batch_norm(b),
            Layer::Activation(a) => self.activation(*a),
        }
    }
    fn stage(&mut self, stage: &Stage) {
        match stage {
            Stage::Dense(d) => {
                self.tag("dense");
                self.dense(d);
            }
            Stage::Activation(a) => {
                self.tag("activation");
                self.activation(*a);
            }
            Stage::BatchNorm(b) => {
                self.tag("batch_norm");
                self.batch_norm(b);
            }
            Stage::Reshape { vertices, channels } => {
                self.tag("reshape");
                self.size(*vertices);
                self.size(*channels);
            }
            Stage::Upsample(u) => {
                self.tag("upsample");
                self.csr(u.matrix());
            }
            Stage::ChebConv(c) => {
                self.tag("cheb_conv");
                for n in [c.vertices(), c.inputs(), c.outputs(), c.order()] {
                    self.size(n);
                }
                self.f32s(c.weight());
                self.optional(c.bias());
                self.activation(c.activation());
                self.csr(c.laplacian());
            }
        }
    }
}

impl DynamicsModel {
    /// Feeds this model's whole content to `write` as bytes: every size, name and parameter, and
    /// every weight tensor as the little-endian bytes of its stored values (the dtype included),
    /// in file order. What [`crate::model::Model`] hashes into the identity of a model built in
    /// memory, before the load parameters convert anything (one loaded from a file hashes the
    /// file's bytes instead).
    pub fn write_content(&self, write: &mut dyn FnMut(&[u8])) {
        let mut h = ContentHasher { write };
        h.tag("libdsnet dynamics content 1");
        h.number(self.frame_rate);
        h.tag(self.startup.name());
        match &self.body {
            Some(b) => {
                h.size(b.num_vertices);
                h.size(b.num_joints);
                h.tag(&b.topology);
                h.tag(b.rest_shape.as_deref().unwrap_or("none"));
            }
            None => h.tag("no body"),
        }
        match &self.input {
            InputSpec::Raw { width } => {
                h.tag("raw");
                h.size(*width);
            }
            InputSpec::Features(f) => {
                h.tag("features");
                h.size(f.num_joints());
                for block in f.blocks() {
                    // A block is a type and a few parameters (joint lists, dt, divisor): no
                    // weights, and its Debug text lists them exactly.
                    h.tag(&format!("{block:?}"));
                }
            }
        }
        h.normalization(self.input_norm.as_ref());
        h.size(self.network.input_width());
        self.network.layers().iter().for_each(|l| h.layer(l));
        match &self.decoder {
            Some(d) => {
                h.size(d.input_width());
                d.stages().iter().for_each(|s| h.stage(s));
            }
            None => h.tag("no decoder"),
        }
        h.normalization(self.output_norm.as_ref());
    }
}
