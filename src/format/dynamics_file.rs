//! Reading `*.dsnet.safetensors` dynamics files (docs/FORMAT.md section 2) into a
//! [`DynamicsModel`].
//!
//! Loading validates everything before anything is built: the format and version, every
//! metadata field (an unknown layer type or activation is named), the widths of consecutive
//! layers (named by index), the shapes of every weight and operator tensor, missing tensors, and
//! the body's vertex and joint counts. Batch norms are folded into a neighbouring dense layer of
//! the network at load where one fits.

use super::{Json, TensorFile};
use crate::decoder::{ChebConv, Decoder, Stage, Upsample};
use crate::dynamics::{BodySpec, DynamicsModel, InputSpec, Normalization};
use crate::error::{Error, Result};
use crate::features::{FeatureBlock, FeatureSet, Startup};
use crate::network::{
    fold_batch_norms, Activation, BatchNorm, Dense, Gru, Layer, LayerStack, Lstm,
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
        read_dynamics(bytes)
    }
}

/// Parses and validates a dynamics file ([`DynamicsModel::from_bytes`]).
pub fn read_dynamics(bytes: &[u8]) -> Result<DynamicsModel> {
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
    let (input, startup) = read_input(&file, body.as_ref(), frame_rate)?;
    let input_norm = parse_normalization(&file, "input", input.width())?;
    let network = read_network(&file, input.width())?;
    let decoder = read_decoder(&file, network.output_width())?;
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

/// The `input` metadata and the start-up policy: raw input of a width, or feature blocks.
fn read_input(
    file: &TensorFile<'_>,
    body: Option<&BodySpec>,
    frame_rate: f64,
) -> Result<(InputSpec, Startup)> {
    let input_json = file.metadata_json("input")?;
    let kind = input_json
        .get("kind")
        .and_then(Json::as_str)
        .ok_or_else(|| Error::metadata("input", "field `kind` missing or not a string"))?;
    let startup_name = file.metadata_opt("startup");
    Ok(match kind {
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
            let body = body.ok_or_else(|| {
                Error::metadata("body", "missing: feature input needs the body's joint count")
            })?;
            let blocks = input_json
                .get("blocks")
                .and_then(Json::as_array)
                .ok_or_else(|| Error::metadata("input", "feature input needs a `blocks` list"))?;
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
    })
}

/// The `network` metadata and its tensors: the layers, widths validated as written (indices
/// as in the file), then batch norms folded.
fn read_network(file: &TensorFile<'_>, input_width: usize) -> Result<LayerStack> {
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
        .map(|(i, l)| parse_network_layer(file, i, l))
        .collect::<Result<Vec<_>>>()?;
    // Validate widths on the layers as written (indices as in the file), then fold.
    LayerStack::new(input_width, layers.clone())?;
    LayerStack::new(input_width, fold_batch_norms(layers))
}

/// The `decoder` metadata and its tensors (an empty list: no decoder).
fn read_decoder(file: &TensorFile<'_>, latent_width: usize) -> Result<Option<Decoder>> {
    let dec_json = file.metadata_json("decoder")?;
    let dec_list = dec_json
        .as_array()
        .ok_or_else(|| Error::metadata("decoder", "must be a JSON list of layers"))?;
    if dec_list.is_empty() {
        Ok(None)
    } else {
        let stages = dec_list
            .iter()
            .enumerate()
            .map(|(i, l)| parse_decoder_stage(file, i, l))
            .collect::<Result<Vec<_>>>()?;
        Decoder::new(latent_width, stages).map(Some)
    }
}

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
