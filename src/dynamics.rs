//! A loaded dynamics model (`*.dsnet.safetensors`, docs/FORMAT.md section 2): input features or
//! raw input, input normalization, the recurrent network, the mesh decoder and output
//! denormalization, plus the body it was made for.
//!
//! [`DynamicsModel`] is immutable and shared by every character of a model; [`DynamicsState`]
//! holds one character's frame history, recurrent state and every buffer a step needs, so that a
//! step allocates nothing.
//!
//! Loading validates everything before anything is built: the format and version, every
//! metadata field (an unknown layer type or activation is named), the widths of consecutive
//! layers (named by index), the shapes of every weight and operator tensor, missing tensors, and
//! the body's vertex and joint counts. Batch norms are folded into a neighbouring dense layer of
//! the network at load where one fits.

pub mod demo;

use crate::body::BodyModel;
use crate::decoder::{ChebConv, Decoder, DecoderScratch, Stage, Upsample};
use crate::error::{check_input, Error, Result};
use crate::features::{FeatureBlock, FeatureSet, FrameHistory, Startup};
use crate::format::{Json, TensorFile};
use crate::kernels::{Kernels, WeightStorage, Weights};
use crate::network::{
    fold_batch_norms, Activation, BatchNorm, Dense, Gru, Layer, Lstm, Network, NetworkState,
};
use std::path::Path;

/// The `format` metadata value of a dynamics file.
pub const FORMAT_NAME: &str = "dsnet-dynamics";
/// The `format_version` values this reader understands.
pub const FORMAT_VERSIONS: &[&str] = &["1"];

/// Lowest `frame_rate` a dynamics file may declare (frames per second).
pub const MIN_FRAME_RATE: f64 = 1e-3;
/// Highest `frame_rate` a dynamics file may declare (frames per second).
pub const MAX_FRAME_RATE: f64 = 1e5;

/// Largest size a layer field (`in`, `out`, `hidden`, `vertices`, ...) may give, so that products
/// of sizes cannot overflow.
pub const MAX_DIM: usize = 1 << 24;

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
    frame_rate: f64,
    startup: Startup,
    body: Option<BodySpec>,
    input: InputSpec,
    input_norm: Option<Normalization>,
    network: Network,
    decoder: Option<Decoder>,
    output_norm: Option<Normalization>,
    source: Option<String>,
}

impl DynamicsModel {
    /// Reads a dynamics file from disk (see [`DynamicsModel::from_bytes`]).
    pub fn load(path: impl AsRef<Path>) -> Result<DynamicsModel> {
        let path = path.as_ref();
        let bytes = std::fs::read(path)
            .map_err(|source| Error::Io { path: path.display().to_string(), source })?;
        DynamicsModel::from_bytes(&bytes)
    }

    /// Parses and validates a dynamics file. Any bytes give a model or an [`Error`] naming the
    /// problem, never a panic.
    pub fn from_bytes(bytes: &[u8]) -> Result<DynamicsModel> {
        let file = TensorFile::parse(bytes)?;
        file.check_format(FORMAT_NAME, FORMAT_VERSIONS)?;
        let frame_rate = file.metadata_f64("frame_rate")?;
        if !(MIN_FRAME_RATE..=MAX_FRAME_RATE).contains(&frame_rate) {
            return Err(Error::metadata(
                "frame_rate",
                format!(
                    "{} is outside [{MIN_FRAME_RATE}, {MAX_FRAME_RATE}] frames per second",
                    file.metadata("frame_rate")?.trim()
                ),
            ));
        }
        let body = match file.metadata_opt("body") {
            Some(_) => Some(parse_body(&file.metadata_json("body")?)?),
            None => None,
        };
        let input_json = file.metadata_json("input")?;
        let kind = input_json
            .get("kind")
            .and_then(Json::as_str)
            .ok_or_else(|| Error::metadata("input", "field `kind` missing or not a string"))?;
        let startup_name = file.metadata_opt("startup");
        let (input, startup) = match kind {
            "raw" => {
                let width = input_json
                    .get("width")
                    .and_then(Json::as_usize)
                    .filter(|&w| w > 0 && w <= MAX_DIM)
                    .ok_or_else(|| {
                        Error::metadata("input", "raw input needs a positive integer `width`")
                    })?;
                // The start-up policy only matters for feature input; when present it must be valid.
                let startup = match startup_name {
                    Some(s) => parse_startup(s)?,
                    None => Startup::RepeatFirst,
                };
                (InputSpec::Raw { width }, startup)
            }
            "features" => {
                let startup = parse_startup(file.metadata("startup")?)?;
                let body = body.as_ref().ok_or_else(|| {
                    Error::metadata("body", "missing: feature input needs the body's joint count")
                })?;
                let blocks =
                    input_json.get("blocks").and_then(Json::as_array).ok_or_else(|| {
                        Error::metadata("input", "feature input needs a `blocks` list")
                    })?;
                let blocks = blocks
                    .iter()
                    .enumerate()
                    .map(|(i, b)| parse_block(i, b, 1.0 / frame_rate))
                    .collect::<Result<Vec<_>>>()?;
                let set = FeatureSet::new(blocks, body.num_joints)
                    .map_err(|e| Error::metadata("input", message(e)))?;
                (InputSpec::Features(set), startup)
            }
            other => {
                return Err(Error::metadata(
                    "input",
                    format!("unknown kind `{other}` (expected `raw` or `features`)"),
                ))
            }
        };
        let input_norm = parse_normalization(&file, "input", input.width())?;

        let net_json = file.metadata_json("network")?;
        let net_list = net_json
            .as_array()
            .ok_or_else(|| Error::metadata("network", "must be a JSON list of layers"))?;
        if net_list.is_empty() {
            return Err(Error::metadata("network", "has no layers"));
        }
        let layers = net_list
            .iter()
            .enumerate()
            .map(|(i, l)| parse_network_layer(&file, i, l))
            .collect::<Result<Vec<_>>>()?;
        // Validate widths on the layers as written (indices as in the file), then fold.
        Network::new(input.width(), layers.clone())?;
        let network = Network::new(input.width(), fold_batch_norms(layers))?;

        let dec_json = file.metadata_json("decoder")?;
        let dec_list = dec_json
            .as_array()
            .ok_or_else(|| Error::metadata("decoder", "must be a JSON list of layers"))?;
        let decoder = if dec_list.is_empty() {
            None
        } else {
            let stages = dec_list
                .iter()
                .enumerate()
                .map(|(i, l)| parse_decoder_stage(&file, i, l))
                .collect::<Result<Vec<_>>>()?;
            Some(Decoder::new(network.output_width(), stages)?)
        };
        let output_width = decoder.as_ref().map_or(network.output_width(), Decoder::output_width);
        let output_norm = parse_normalization(&file, "output", output_width)?;
        if let Some(b) = &body {
            let feature_input = matches!(input, InputSpec::Features(_));
            if (feature_input || decoder.is_some()) && output_width != 3 * b.num_vertices {
                return Err(Error::Mismatch(format!(
                    "the model's output width is {output_width}, but offsets of the body's {} vertices need {}",
                    b.num_vertices,
                    3 * b.num_vertices
                )));
            }
        }
        let source = file.metadata_opt("source").map(str::to_string);
        Ok(DynamicsModel {
            frame_rate,
            startup,
            body,
            input,
            input_norm,
            network,
            decoder,
            output_norm,
            source,
        })
    }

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
    /// A tensor error naming the layer when a weight does not fit the 16-bit range.
    pub fn with_dense_weights(mut self, storage: WeightStorage) -> Result<DynamicsModel> {
        if storage == WeightStorage::AsStored {
            return Ok(self);
        }
        let convert = |name: String, w: &Weights| -> Result<Weights> {
            let c = w.to_storage(storage);
            crate::format::check_finite_tensor(&name, (0..c.len()).map(|i| c.get(i)))?;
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
        self.network = Network::new(self.network.input_width(), layers)?;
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
    pub fn network(&self) -> &Network {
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
    pub fn step(
        &self,
        kernels: &Kernels,
        state: &mut DynamicsState,
        pose: &[f32],
        transl: &[f32],
        betas: &[f32],
        out: &mut [f32],
    ) -> Result<bool> {
        let InputSpec::Features(features) = &self.input else {
            return Err(Error::InvalidArgument(
                "this dynamics model takes raw input: call step_raw with each frame's vector"
                    .into(),
            ));
        };
        self.check_out(out)?;
        self.check_state(state)?;
        crate::error::check_finite("betas", betas)?;
        let history = state.history.as_mut().expect("feature models have a history (checked)");
        if !history.push(pose, transl)? {
            out.fill(0.0);
            return Ok(false);
        }
        features.compute(history, betas, &mut state.input)?;
        let DynamicsState { network, decoder, input, normalized, latent, .. } = state;
        self.run(kernels, network, decoder.as_mut(), input, normalized, latent, out)?;
        Ok(true)
    }

    /// Batch step, first stage (crate-internal): pushes the frame into the history (`pose` and
    /// `transl` validated by the caller, the history validates them again before changing) and,
    /// when the features are complete, writes the NORMALIZED network input to `x` and returns
    /// true; in a start-up frame returns false (the network must not run).
    pub(crate) fn batch_push_features(
        &self,
        state: &mut DynamicsState,
        pose: &[f32],
        transl: &[f32],
        betas: &[f32],
        x: &mut [f32],
    ) -> Result<bool> {
        let InputSpec::Features(features) = &self.input else {
            return Err(Error::InvalidArgument(
                "this dynamics model takes raw input: it cannot drive a character".into(),
            ));
        };
        if x.len() != self.input_width() {
            return Err(Error::Length {
                what: "batched network input row".into(),
                expected: self.input_width(),
                got: x.len(),
            });
        }
        self.check_state(state)?;
        crate::error::check_finite("betas", betas)?;
        let history = state.history.as_mut().expect("feature models have a history (checked)");
        if !history.push(pose, transl)? {
            return Ok(false);
        }
        features.compute(history, betas, &mut state.input)?;
        self.normalize_input(&state.input, x);
        Ok(true)
    }

    /// Batch step, last stage (crate-internal): the network output `z` of this frame (computed
    /// batched) through the decoder and the output denormalization into `out`, exactly as
    /// [`DynamicsModel::step`] continues; the latent is kept in the state when there is a decoder.
    /// The decoder runs on `scratch` (made by this model's `Decoder::new_scratch`, e.g. one per
    /// batch worker thread) when given, instead of the state's own buffers (they hold nothing
    /// between frames).
    pub(crate) fn batch_decode(
        &self,
        kernels: &Kernels,
        state: &mut DynamicsState,
        scratch: Option<&mut DecoderScratch>,
        z: &[f32],
        out: &mut [f32],
    ) -> Result<()> {
        self.decode_on(kernels, state, scratch, z, out)?;
        if self.decoder.is_some() {
            state.latent.copy_from_slice(z);
        }
        Ok(())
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
        let DynamicsState { network, decoder, normalized, latent, .. } = state;
        self.run(kernels, network, decoder.as_mut(), x, normalized, latent, out)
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
        self.decode_on(kernels, state, None, latent, out)
    }

    /// [`DynamicsModel::decode`] on `scratch` (made by this model's `Decoder::new_scratch`) when
    /// given, else on the state's own decoder buffers (they hold nothing between frames).
    fn decode_on(
        &self,
        kernels: &Kernels,
        state: &mut DynamicsState,
        scratch: Option<&mut DecoderScratch>,
        latent: &[f32],
        out: &mut [f32],
    ) -> Result<()> {
        check_input("latent", latent, self.latent_width())?;
        self.check_out(out)?;
        self.check_state(state)?;
        match (&self.decoder, scratch.or(state.decoder.as_mut())) {
            (Some(d), Some(scratch)) => d.forward(kernels, scratch, latent, out)?,
            _ => out.copy_from_slice(latent),
        }
        self.denormalize_output(out);
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    fn run(
        &self,
        kernels: &Kernels,
        network: &mut NetworkState,
        decoder: Option<&mut DecoderScratch>,
        x: &[f32],
        normalized: &mut [f32],
        latent: &mut [f32],
        out: &mut [f32],
    ) -> Result<()> {
        self.normalize_input(x, normalized);
        match (&self.decoder, decoder) {
            (Some(d), Some(scratch)) => {
                self.network.step(kernels, network, normalized, latent)?;
                d.forward(kernels, scratch, latent, out)?;
            }
            _ => self.network.step(kernels, network, normalized, out)?,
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
}

// ---------------------------------------------------------------------------------------------
// Metadata parsing.

fn parse_startup(name: &str) -> Result<Startup> {
    Startup::from_name(name).ok_or_else(|| {
        Error::metadata(
            "startup",
            format!("unknown policy `{name}` (expected `research` or `repeat_first`)"),
        )
    })
}

fn is_hex16(s: &str) -> bool {
    s.len() == 16 && s.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

fn parse_body(j: &Json) -> Result<BodySpec> {
    let bad = |p: String| Error::metadata("body", p);
    if j.as_object().is_none() {
        return Err(bad("must be a JSON object".into()));
    }
    let count = |key: &str| {
        j.get(key)
            .and_then(Json::as_usize)
            .filter(|&n| n > 0)
            .ok_or_else(|| bad(format!("field `{key}` missing or not a positive integer")))
    };
    let hex = |key: &str, required: bool| -> Result<Option<String>> {
        match j.get(key) {
            None if !required => Ok(None),
            None => Err(bad(format!("field `{key}` missing"))),
            Some(v) => match v.as_str() {
                Some(s) if is_hex16(s) => Ok(Some(s.to_string())),
                _ => Err(bad(format!("field `{key}` must be 16 lowercase hex digits"))),
            },
        }
    };
    Ok(BodySpec {
        num_vertices: count("num_vertices")?,
        num_joints: count("num_joints")?,
        topology: hex("topology", true)?.expect("required"),
        rest_shape: hex("rest_shape", false)?,
    })
}

/// Reads the fields of one JSON object (a layer or feature block), naming it in every error.
struct Fields<'a> {
    json: &'a Json,
    key: &'static str,
    what: String,
}

impl<'a> Fields<'a> {
    fn new(key: &'static str, what: String, json: &'a Json) -> Result<Fields<'a>> {
        if json.as_object().is_none() {
            return Err(Error::metadata(key, format!("{what} must be a JSON object")));
        }
        Ok(Fields { json, key, what })
    }
    fn err(&self, problem: impl std::fmt::Display) -> Error {
        Error::metadata(self.key, format!("{}: {problem}", self.what))
    }
    fn get(&self, name: &str) -> Option<&'a Json> {
        self.json.get(name)
    }
    fn str(&self, name: &str) -> Result<&'a str> {
        self.get(name)
            .and_then(Json::as_str)
            .ok_or_else(|| self.err(format!("field `{name}` missing or not a string")))
    }
    fn count(&self, name: &str) -> Result<usize> {
        self.get(name).and_then(Json::as_usize).filter(|&n| n > 0 && n <= MAX_DIM).ok_or_else(
            || self.err(format!("field `{name}` missing or not an integer in 1..={MAX_DIM}")),
        )
    }
    fn flag(&self, name: &str) -> Result<bool> {
        self.get(name)
            .and_then(Json::as_bool)
            .ok_or_else(|| self.err(format!("field `{name}` missing or not a boolean")))
    }
    fn number_opt(&self, name: &str) -> Result<Option<f64>> {
        match self.get(name) {
            None => Ok(None),
            Some(v) => match v.as_f64() {
                Some(x) if x.is_finite() => Ok(Some(x)),
                _ => Err(self.err(format!("field `{name}` is not a finite number"))),
            },
        }
    }
    fn joint_list(&self, name: &str) -> Result<Vec<usize>> {
        let list = self
            .get(name)
            .and_then(Json::as_array)
            .ok_or_else(|| self.err(format!("field `{name}` missing or not a list")))?;
        list.iter()
            .map(|v| {
                v.as_usize().ok_or_else(|| {
                    self.err(format!("field `{name}` holds a non-integer joint index"))
                })
            })
            .collect()
    }
    fn activation(&self) -> Result<Activation> {
        let name = self.str("activation")?;
        let alpha = self.number_opt("alpha")?;
        Activation::from_name(name, alpha).map_err(|e| self.err(message(e)))
    }
}

fn parse_block(index: usize, j: &Json, default_dt: f64) -> Result<FeatureBlock> {
    let f = Fields::new("input", format!("feature block {index}"), j)?;
    let ty = f.str("type")?;
    let f = Fields { what: format!("feature block {index} ({ty})"), ..f };
    let dt = || -> Result<f64> {
        match f.number_opt("dt")? {
            None => Ok(default_dt),
            Some(dt) if dt > 0.0 => Ok(dt),
            Some(dt) => Err(f.err(format!("dt {dt} must be positive"))),
        }
    };
    Ok(match ty {
        "research_angular_velocity" => {
            FeatureBlock::ResearchAngularVelocity { joints: f.count("joints")?, dt: dt()? }
        }
        "research_root_terms" => {
            let divisor = f.number_opt("divisor")?.unwrap_or(60.0);
            if !(divisor.is_finite() && divisor > 0.0) {
                return Err(f.err(format!("divisor {divisor} must be positive")));
            }
            FeatureBlock::ResearchRootTerms { divisor }
        }
        "research_angular_acceleration" => {
            FeatureBlock::ResearchAngularAcceleration { joints: f.count("joints")?, dt: dt()? }
        }
        "pose_axis_angle" => FeatureBlock::PoseAxisAngle { joints: f.joint_list("joints")? },
        "pose_feature" => FeatureBlock::PoseFeature,
        "betas" => FeatureBlock::Betas { count: f.count("count")? },
        "root_velocity" => FeatureBlock::RootVelocity { dt: dt()? },
        "root_acceleration" => FeatureBlock::RootAcceleration { dt: dt()? },
        "angular_velocity" => {
            FeatureBlock::AngularVelocity { joints: f.joint_list("joints")?, dt: dt()? }
        }
        "angular_acceleration" => {
            FeatureBlock::AngularAcceleration { joints: f.joint_list("joints")?, dt: dt()? }
        }
        other => return Err(f.err(format!("unknown feature block type `{other}`"))),
    })
}

/// Optional `{prefix}.mean` / `{prefix}.std` of `width` values; both or neither, std non-zero.
fn parse_normalization(
    file: &TensorFile<'_>,
    prefix: &str,
    width: usize,
) -> Result<Option<Normalization>> {
    let (mean_name, std_name) = (format!("{prefix}.mean"), format!("{prefix}.std"));
    match (file.has_tensor(&mean_name), file.has_tensor(&std_name)) {
        (false, false) => Ok(None),
        (true, false) => {
            Err(Error::tensor(std_name, format!("missing (`{mean_name}` is present)")))
        }
        (false, true) => {
            Err(Error::tensor(mean_name, format!("missing (`{std_name}` is present)")))
        }
        (true, true) => {
            let mean = file.f32_tensor(&mean_name, &[width])?;
            let std = file.f32_tensor(&std_name, &[width])?;
            if let Some(i) = std.iter().position(|&s| s == 0.0) {
                return Err(Error::tensor(std_name, format!("value {i} is zero")));
            }
            Ok(Some(Normalization { mean, std }))
        }
    }
}

/// The message of an error without its kind prefix (for re-wrapping with more context).
fn message(e: Error) -> String {
    match e {
        Error::InvalidArgument(m)
        | Error::Unsupported(m)
        | Error::Mismatch(m)
        | Error::Malformed(m) => m,
        other => other.to_string(),
    }
}

/// Maps a layer constructor's error onto the file's tensor names (`{prefix}.{tensor}`).
fn in_layer(prefix: &str, e: Error) -> Error {
    match e {
        Error::Tensor { tensor, problem } => Error::tensor(format!("{prefix}.{tensor}"), problem),
        other => Error::InvalidArgument(format!("{prefix}: {}", message(other))),
    }
}

/// The bias of a layer whose `"bias"` field says whether it has one; a bias tensor in the file
/// that the layer would ignore is refused (it means the exporter and the metadata disagree).
fn optional_bias(
    file: &TensorFile<'_>,
    f: &Fields<'_>,
    prefix: &str,
    width: usize,
) -> Result<Option<Vec<f32>>> {
    let name = format!("{prefix}.bias");
    if f.flag("bias")? {
        Ok(Some(file.f32_tensor(&name, &[width])?))
    } else if file.has_tensor(&name) {
        Err(Error::tensor(name, "present, but the layer declares \"bias\": false"))
    } else {
        Ok(None)
    }
}

fn parse_dense(file: &TensorFile<'_>, f: &Fields<'_>, prefix: &str) -> Result<Dense> {
    let (i, o) = (f.count("in")?, f.count("out")?);
    let activation = f.activation()?;
    let weight = file.weights_tensor(&format!("{prefix}.weight"), &[o, i])?;
    let bias = optional_bias(file, f, prefix, o)?;
    Dense::new(i, o, weight, bias, activation).map_err(|e| in_layer(prefix, e))
}

fn parse_batch_norm(file: &TensorFile<'_>, f: &Fields<'_>, prefix: &str) -> Result<BatchNorm> {
    let n = f.count("features")?;
    let eps = f.number_opt("epsilon")?.ok_or_else(|| f.err("field `epsilon` missing"))?;
    if !(0.0..=1.0).contains(&eps) {
        return Err(f.err(format!("epsilon {eps} is outside [0, 1]")));
    }
    let t = |name: &str| file.f32_tensor(&format!("{prefix}.{name}"), &[n]);
    BatchNorm::new(&t("gamma")?, &t("beta")?, &t("mean")?, &t("var")?, eps)
        .map_err(|e| in_layer(prefix, e))
}

fn parse_network_layer(file: &TensorFile<'_>, index: usize, j: &Json) -> Result<Layer> {
    let f = Fields::new("network", format!("layer {index}"), j)?;
    let ty = f.str("type")?;
    let f = Fields { what: format!("layer {index} ({ty})"), ..f };
    let prefix = format!("network.{index}");
    let w = |name: &str, shape: &[usize]| file.weights_tensor(&format!("{prefix}.{name}"), shape);
    let b = |name: &str, n: usize| file.f32_tensor(&format!("{prefix}.{name}"), &[n]);
    Ok(match ty {
        "dense" => Layer::Dense(parse_dense(file, &f, &prefix)?),
        "lstm" => {
            let (i, h) = (f.count("in")?, f.count("hidden")?);
            let lstm = Lstm::new(i, h, w("weight_ih", &[4 * h, i])?, w("weight_hh", &[4 * h, h])?, b("bias", 4 * h)?);
            Layer::Lstm(lstm.map_err(|e| in_layer(&prefix, e))?)
        }
        "gru" => {
            let (i, h) = (f.count("in")?, f.count("hidden")?);
            let gru = Gru::new(
                i,
                h,
                w("weight_ih", &[3 * h, i])?,
                w("weight_hh", &[3 * h, h])?,
                b("bias_ih", 3 * h)?,
                b("bias_hh", 3 * h)?,
            );
            Layer::Gru(gru.map_err(|e| in_layer(&prefix, e))?)
        }
        "batch_norm" => Layer::BatchNorm(parse_batch_norm(file, &f, &prefix)?),
        "activation" => Layer::Activation(f.activation()?),
        "reshape" | "upsample" | "cheb_conv" => {
            return Err(Error::Unsupported(format!(
                "network layer {index}: `{ty}` is a decoder stage, not a network layer"
            )))
        }
        other => {
            return Err(Error::Unsupported(format!(
                "network layer {index}: unknown layer type `{other}` (known: dense, lstm, gru, batch_norm, activation)"
            )))
        }
    })
}

fn parse_decoder_stage(file: &TensorFile<'_>, index: usize, j: &Json) -> Result<Stage> {
    let f = Fields::new("decoder", format!("stage {index}"), j)?;
    let ty = f.str("type")?;
    let f = Fields { what: format!("stage {index} ({ty})"), ..f };
    let prefix = format!("decoder.{index}");
    Ok(match ty {
        "dense" => Stage::Dense(parse_dense(file, &f, &prefix)?),
        "activation" => Stage::Activation(f.activation()?),
        "batch_norm" => Stage::BatchNorm(parse_batch_norm(file, &f, &prefix)?),
        "reshape" => Stage::Reshape { vertices: f.count("vertices")?, channels: f.count("channels")? },
        "upsample" => {
            let (from, to) = (f.count("from")?, f.count("to")?);
            let m = file.csr(&prefix, to, from)?;
            Stage::Upsample(Upsample::new(from, to, m).map_err(|e| in_layer(&prefix, e))?)
        }
        "cheb_conv" => {
            let (v, i, o, k) = (f.count("vertices")?, f.count("in")?, f.count("out")?, f.count("order")?);
            let activation = f.activation()?;
            let weight = file.weights_tensor(&format!("{prefix}.weight"), &[k, i, o])?.to_f32_vec();
            let bias = optional_bias(file, &f, &prefix, o)?;
            let laplacian = file.csr(&format!("{prefix}.laplacian"), v, v)?;
            let conv = ChebConv::new(v, i, o, k, weight, bias, activation, laplacian);
            Stage::ChebConv(conv.map_err(|e| in_layer(&prefix, e))?)
        }
        "lstm" | "gru" => {
            return Err(Error::Unsupported(format!(
                "decoder stage {index}: `{ty}` is a recurrent layer, not allowed in the decoder"
            )))
        }
        other => {
            return Err(Error::Unsupported(format!(
                "decoder stage {index}: unknown layer type `{other}` (known: dense, activation, batch_norm, reshape, upsample, cheb_conv)"
            )))
        }
    })
}
