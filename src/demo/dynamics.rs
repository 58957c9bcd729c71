//! The embedded demo dynamics model: an untrained DSNet with the research code's architecture at
//! full size, made for the demo body ([`super::body::demo_body`]), with seeded weights.
//!
//! It is built the way an exporter would write it — as dynamics-file bytes
//! ([`demo_dynamics_bytes`]) — and loaded with [`DynamicsModel::from_bytes`], so the demo goes
//! through the real loader and can be written out as a `*.dsnet.safetensors` file.
//!
//! Architecture (docs/FORMAT.md section 2, DSNET_REFERENCE.md sections 3 to 5):
//!
//! - input: the research code's 204 features (angular velocity of joints 0..21, root terms with
//!   divisor 60, angular acceleration, axis-angle pose of joints 0..21), start-up policy
//!   `research`, 60 frames per second. The research code has no input normalization; the demo
//!   adds one (mean 0, a fixed scale per feature block, [`INPUT_SCALES`]) so that every block
//!   reaches the LSTM at about unit size, as trained weights would arrange;
//! - network: LSTM 204 -> 16, LSTM 16 -> 16, dense 16 -> z (linear), z = 8 or 100
//!   ([`DemoLatent`]);
//! - decoder: dense z -> 27 x 32 (relu), reshape [27, 32], then four times an up-sampling to the
//!   next finer level and a Chebyshev convolution (K = 6, relu, bias) on that level's graph:
//!   32 -> 32 on 108, 32 -> 16 on 431, 16 -> 16 on 1723, 16 -> 16 on 6890 vertices; last a
//!   Chebyshev convolution 16 -> 3 (no bias, linear) with the research code's operator: the
//!   coarsest (27-vertex) graph embedded in a 6890 x 6890 operator, so for all but the first 27
//!   vertices it is a per-vertex linear map;
//! - the mesh hierarchy 6890 -> 1723 -> 431 -> 108 -> 27 is built from the demo mesh by
//!   [`MeshHierarchy::build`];
//! - output denormalization `y * std + mean` per vertex coordinate: `std` is a smooth seeded
//!   field around [`OUTPUT_SCALE`] (centimetre-sized offsets), and `mean` cancels the decoder's
//!   output for a body standing still at the rest pose (plus a smooth seeded field of about
//!   half a millimetre), so that offsets come from motion, as with a trained model.
//!
//! Weights are drawn from splitmix64 with Box-Muller normals (seed [`DEMO_DYNAMICS_SEED`]),
//! scaled like the usual initializations (1/fan-in variance, He for relu layers). The hidden
//! ChebConvs are low-pass ([`LOW_PASS`] times a random channel mixing, plus 5 % noise), so the
//! offsets vary smoothly over the body; the last one is fully random, like its operator. The
//! LSTM's outputs are bounded whatever the motion, so the latent and the offsets are too.
//!
//! Measured (release, scalar kernels, this crate's tests): building the hierarchy takes about
//! 17 ms, the whole model (hierarchy, weights, calibration, two loads) about 35-40 ms; over
//! 2000 frames of a vigorous motion the largest |offset| is 0.8 cm (z = 8) and 2.5 cm (z = 100),
//! standing still about 1.5 mm.

use super::body::demo_body;
use super::cache::{Lease, Shared};
use super::hierarchy::{scaled_laplacian, MeshHierarchy};
use super::rng::SplitMix64;
use crate::body::BodyModel;
use crate::dynamics::DynamicsModel;
use crate::error::{Error, Result};
use crate::format::json::write_string;
use crate::format::TensorWriter;
use crate::kernels::{Csr, Kernels, Weights};

/// Seed of every random number of the demo dynamics.
pub const DEMO_DYNAMICS_SEED: u64 = 0x0d5e_7d3a_0c0a_2018;
/// Vertex counts of the mesh hierarchy, finest first (the research code's default).
pub const LEVEL_SIZES: [usize; 5] = [6890, 1723, 431, 108, 27];
/// Chebyshev order K of every convolution.
pub const ORDER: usize = 6;
/// The research code's filters (encoder order); the decoder runs them backwards.
pub const FILTERS: [usize; 5] = [16, 16, 16, 32, 32];
/// Hidden width of both LSTM layers.
pub const HIDDEN: usize = 16;
/// Number of LSTM layers.
pub const LSTM_LAYERS: usize = 2;
/// Pose joints the features read (joints 0..21: root and 21 body joints).
pub const FEATURE_JOINTS: usize = 22;
/// Width of the research features (9 x 22 + 6).
pub const FEATURE_WIDTH: usize = 9 * FEATURE_JOINTS + 6;
/// Frames per second.
pub const FRAME_RATE: f64 = 60.0;
/// The research code's root-term divisor.
pub const ROOT_DIVISOR: f64 = 60.0;
/// Input scale (`input.std`) of each feature block: angular velocity (rad/s), the root terms
/// `d / 60` and `2 d / 3600` (d in metres per frame), angular acceleration (rad/s²), pose (rad).
pub const INPUT_SCALES: [f32; 5] = [2.0, 3e-4, 1e-5, 40.0, 0.5];
/// Typical size (metres) of `output.std`: sets the offsets' scale.
pub const OUTPUT_SCALE: f32 = 0.025;

/// One of the embedded demo dynamics models: the trained one, and the two with generated
/// weights (by latent width) that exercise every kernel at the research architecture's size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DemoLatent {
    /// Generated weights, z = 8, the research code's default (`"demo-z8"`).
    Z8,
    /// Generated weights, z = 100, the slides' size (`"demo-z100"`).
    Z100,
    /// z = 8, trained on a soft-tissue simulation of the demo body (`"demo"`, docs/TRAINING.md):
    /// the research architecture exactly as [`DemoLatent::Z8`], with learned weights
    /// (`src/demo/trained_z8.dsnet.safetensors`, 1,080,764 bytes, exported by `dsnet.train`).
    Trained,
}

/// The trained demo dynamics file ([`DemoLatent::Trained`]).
const TRAINED_Z8: &[u8] = include_bytes!("trained_z8.dsnet.safetensors");

impl DemoLatent {
    /// The latent width z.
    pub fn width(self) -> usize {
        match self {
            DemoLatent::Z8 | DemoLatent::Trained => 8,
            DemoLatent::Z100 => 100,
        }
    }
    /// The name a user gives for this variant (`"demo"`, `"demo-z8"` or `"demo-z100"`).
    pub fn name(self) -> &'static str {
        match self {
            DemoLatent::Trained => "demo",
            DemoLatent::Z8 => "demo-z8",
            DemoLatent::Z100 => "demo-z100",
        }
    }
    /// The variant of a name given by a user (`"demo"`, `"demo-z8"` or `"demo-z100"`).
    pub fn from_name(name: &str) -> Option<DemoLatent> {
        match name {
            "demo" => Some(DemoLatent::Trained),
            "demo-z8" => Some(DemoLatent::Z8),
            "demo-z100" => Some(DemoLatent::Z100),
            _ => None,
        }
    }
    fn index(self) -> usize {
        match self {
            DemoLatent::Z8 => 0,
            DemoLatent::Z100 => 1,
            DemoLatent::Trained => 2,
        }
    }
}

/// The mesh hierarchy of the demo body ([`LEVEL_SIZES`]).
pub fn demo_hierarchy() -> Result<MeshHierarchy> {
    let body = demo_body();
    MeshHierarchy::build(&body.template, &body.triangles, &LEVEL_SIZES)
}

/// The caches of the demo dynamics files' bytes and models, per variant.
static BYTES: [Shared<Vec<u8>>; 3] = [Shared::new(), Shared::new(), Shared::new()];
static MODELS: [Shared<DynamicsModel>; 3] = [Shared::new(), Shared::new(), Shared::new()];

/// A lease of the demo dynamics file's bytes of `latent`: built on first use, released with the
/// last lease.
pub(crate) fn demo_dynamics_bytes_lease(latent: DemoLatent) -> Lease<Vec<u8>> {
    BYTES[latent.index()]
        .lease(|| build_demo_dynamics_bytes(latent))
        .expect("the demo dynamics is built from embedded data and always valid")
}

/// A lease of the loaded demo dynamics model of `latent`.
pub(crate) fn demo_dynamics_lease(latent: DemoLatent) -> Result<Lease<DynamicsModel>> {
    MODELS[latent.index()].lease(|| DynamicsModel::from_bytes(&demo_dynamics_bytes_lease(latent)))
}

/// The demo dynamics model (a copy of the cached one while a demo model keeps it alive).
pub fn demo_dynamics(latent: DemoLatent) -> Result<DynamicsModel> {
    let lease = demo_dynamics_lease(latent)?;
    Ok(DynamicsModel::clone(&lease))
}

/// The demo dynamics model's file bytes (the same bytes every time and on every machine: the
/// calibration uses the scalar kernels).
pub fn demo_dynamics_bytes(latent: DemoLatent) -> Vec<u8> {
    demo_dynamics_bytes_lease(latent).to_vec()
}

/// Builds the demo dynamics file from scratch (what [`demo_dynamics_bytes`] does the first
/// time): the hierarchy, the weights, and the calibration of `output.mean`; the trained one is
/// the embedded file.
pub fn build_demo_dynamics_bytes(latent: DemoLatent) -> Result<Vec<u8>> {
    if latent == DemoLatent::Trained {
        return Ok(TRAINED_Z8.to_vec());
    }
    let body = demo_body();
    let hierarchy = MeshHierarchy::build(&body.template, &body.triangles, &LEVEL_SIZES)?;
    let parts = DemoParts::new(&body, &hierarchy, latent)?;
    // Calibration: the decoder's output for a body standing still at the rest pose (all
    // features zero, the LSTM run to its fixed point) with mean 0, then subtract it.
    let uncalibrated = DynamicsModel::from_bytes(&parts.to_bytes(None))?;
    let rest = rest_output(&uncalibrated)?;
    let mean: Vec<f32> = rest.iter().zip(&parts.mean_field).map(|(&y, &m)| m - y).collect();
    Ok(parts.to_bytes(Some(&mean)))
}

/// The model's output after 240 frames of all-zero features (a body standing still at the rest
/// pose, after the research start-up), with the scalar kernels.
fn rest_output(model: &DynamicsModel) -> Result<Vec<f32>> {
    let kernels = Kernels::scalar();
    let mut state = model.new_state();
    let zero = vec![0.0f32; model.input_width()];
    let mut latent = vec![0.0f32; model.latent_width()];
    for _ in 0..240 {
        model.network_step(&kernels, &mut state, &zero, &mut latent)?;
    }
    let mut out = vec![0.0f32; model.output_width()];
    model.decode(&kernels, &mut state, &latent, &mut out)?;
    Ok(out)
}

/// One tensor of a layer: name suffix, shape, values.
type Tensor = (&'static str, Vec<usize>, Vec<f32>);
/// One decoder stage: its JSON, its dense tensors, its sparse tensors (name suffix, matrix).
type StageParts = (String, Vec<Tensor>, Vec<(&'static str, Csr)>);

/// The `body` metadata of the demo dynamics: the demo body's counts and fingerprints.
fn body_json(body: &BodyModel) -> String {
    let mut body_json = String::new();
    body_json.push_str(&format!(
        r#"{{"num_vertices":{},"num_joints":{},"topology":"#,
        body.num_vertices(),
        body.num_joints()
    ));
    write_string(&body.fingerprint_topology(), &mut body_json);
    body_json.push_str(r#","rest_shape":"#);
    write_string(&body.fingerprint_rest_shape(), &mut body_json);
    body_json.push('}');
    body_json
}

/// The demo network's layers (JSON and tensors), drawn from `rng`.
fn network_parts(rng: &mut SplitMix64, z: usize) -> Vec<(String, Vec<Tensor>)> {
    // Network: two LSTMs (1/fan-in variance, forget-gate bias 1) and the dense head.
    let mut network = Vec::new();
    let mut width = FEATURE_WIDTH;
    for _ in 0..LSTM_LAYERS {
        let g = 4 * HIDDEN;
        let w_ih = rng.normals(g * width, (1.0 / width as f64).sqrt());
        let w_hh = rng.normals(g * HIDDEN, 0.8 / (HIDDEN as f64).sqrt());
        let mut bias = rng.normals(g, 0.1);
        bias[HIDDEN..2 * HIDDEN].iter_mut().for_each(|b| *b += 1.0);
        network.push((
            format!(r#"{{"type":"lstm","in":{width},"hidden":{HIDDEN}}}"#),
            vec![
                ("weight_ih", vec![g, width], w_ih),
                ("weight_hh", vec![g, HIDDEN], w_hh),
                ("bias", vec![g], bias),
            ],
        ));
        width = HIDDEN;
    }
    network.push((
        dense_json(HIDDEN, z, "linear"),
        vec![
            ("weight", vec![z, HIDDEN], rng.normals(z * HIDDEN, 2.0 / (HIDDEN as f64).sqrt())),
            ("bias", vec![z], rng.normals(z, 0.1)),
        ],
    ));
    network
}

/// The demo decoder's stages (JSON, tensors, sparse tensors), drawn from `rng`.
fn decoder_parts(rng: &mut SplitMix64, h: &MeshHierarchy, z: usize) -> Result<Vec<StageParts>> {
    // Decoder: dense to the coarsest level, then up-sampling + ChebConv per level.
    let coarsest = LEVEL_SIZES[LEVEL_SIZES.len() - 1];
    let top = FILTERS[FILTERS.len() - 1];
    let mut decoder: Vec<StageParts> = Vec::new();
    decoder.push((
        dense_json(z, coarsest * top, "relu"),
        vec![
            (
                "weight",
                vec![coarsest * top, z],
                rng.normals(coarsest * top * z, (2.0 / z as f64).sqrt()),
            ),
            ("bias", vec![coarsest * top], rng.normals(coarsest * top, 0.1)),
        ],
        vec![],
    ));
    decoder.push((
        format!(r#"{{"type":"reshape","vertices":{coarsest},"channels":{top}}}"#),
        vec![],
        vec![],
    ));
    let mut channels = top;
    for level in (0..LEVEL_SIZES.len() - 1).rev() {
        let u = h.upsample[level].clone();
        decoder.push((
            format!(r#"{{"type":"upsample","from":{},"to":{}}}"#, u.cols, u.rows),
            vec![],
            vec![("", u)],
        ));
        let out = FILTERS[level];
        let v = LEVEL_SIZES[level];
        let std = (2.0 / channels as f64).sqrt();
        decoder.push((
            cheb_json(v, channels, out, true, "relu"),
            vec![
                ("weight", vec![ORDER, channels, out], low_pass_cheb(rng, channels, out, std)),
                ("bias", vec![out], rng.normals(out, 0.05)),
            ],
            vec![("laplacian", h.laplacian(level))],
        ));
        channels = out;
    }
    let full = LEVEL_SIZES[0];
    let last = h.levels.len() - 1;
    let embedded = scaled_laplacian(coarsest, full, &h.levels[last].edges)?;
    let std = (1.0 / (ORDER * channels) as f64).sqrt();
    decoder.push((
        cheb_json(full, channels, 3, false, "linear"),
        vec![("weight", vec![ORDER, channels, 3], rng.normals(ORDER * channels * 3, std))],
        vec![("laplacian", embedded)],
    ));
    Ok(decoder)
}

/// Everything of the demo file but the output mean, so it can be written twice (calibration).
struct DemoParts {
    latent: DemoLatent,
    body_json: String,
    input_std: Vec<f32>,
    network: Vec<(String, Vec<Tensor>)>,
    decoder: Vec<StageParts>,
    output_std: Vec<f32>,
    mean_field: Vec<f32>,
}

fn dense_json(i: usize, o: usize, activation: &str) -> String {
    format!(r#"{{"type":"dense","in":{i},"out":{o},"activation":"{activation}","bias":true}}"#)
}

fn cheb_json(v: usize, i: usize, o: usize, bias: bool, activation: &str) -> String {
    format!(
        r#"{{"type":"cheb_conv","vertices":{v},"in":{i},"out":{o},"order":{ORDER},"bias":{bias},"activation":"{activation}"}}"#
    )
}

/// Chebyshev coefficients of the low-pass response `((1 - λ)/2)²` (1 for the smoothest signals,
/// λ = -1 under `L~ = -D^-1/2 A D^-1/2`; 0 for the roughest, λ = 1).
pub const LOW_PASS: [f32; 3] = [0.375, -0.5, 0.125];

/// Seeded ChebConv weights `[K, in, out]`: a random channel mixing `M` (`std`) times the
/// [`LOW_PASS`] response, plus 5 % independent noise on every `W_k`, so that the hidden layers
/// smooth over the mesh instead of amplifying the up-sampling's roughness as fully random
/// filters do.
fn low_pass_cheb(rng: &mut SplitMix64, cin: usize, cout: usize, std: f64) -> Vec<f32> {
    let mixing = rng.normals(cin * cout, std);
    let mut w = rng.normals(ORDER * cin * cout, 0.05 * std);
    for (k, wk) in w.chunks_exact_mut(cin * cout).enumerate() {
        let c = LOW_PASS.get(k).copied().unwrap_or(0.0);
        wk.iter_mut().zip(&mixing).for_each(|(x, m)| *x += c * m);
    }
    w
}

/// A smooth seeded field on the full mesh: normal values on level `level`, up-sampled to level 0.
fn smooth_field(
    h: &MeshHierarchy,
    level: usize,
    channels: usize,
    rng: &mut SplitMix64,
) -> Vec<f32> {
    let mut x = rng.normals(h.levels[level].num_vertices() * channels, 1.0);
    for u in h.upsample[..level].iter().rev() {
        let mut y = vec![0.0f32; u.rows * channels];
        Kernels::scalar().csr_matmat(u, &x, channels, &mut y);
        x = y;
    }
    x
}

impl DemoParts {
    fn new(body: &BodyModel, h: &MeshHierarchy, latent: DemoLatent) -> Result<DemoParts> {
        let sizes = h.sizes();
        if sizes != LEVEL_SIZES || body.num_joints() < FEATURE_JOINTS {
            return Err(Error::Mismatch(format!(
                "the demo dynamics needs the demo body (levels {LEVEL_SIZES:?}, >= {FEATURE_JOINTS} joints)"
            )));
        }
        let mut rng = SplitMix64::new(DEMO_DYNAMICS_SEED ^ latent.width() as u64);
        let z = latent.width();
        let body_json = body_json(body);
        let j3 = 3 * FEATURE_JOINTS;
        let input_std: Vec<f32> = std::iter::repeat_n(INPUT_SCALES[0], j3)
            .chain([INPUT_SCALES[1]; 3])
            .chain([INPUT_SCALES[2]; 3])
            .chain(std::iter::repeat_n(INPUT_SCALES[3], j3))
            .chain(std::iter::repeat_n(INPUT_SCALES[4], j3))
            .collect();

        let network = network_parts(&mut rng, z);
        let decoder = decoder_parts(&mut rng, h, z)?;
        // Output denormalization: smooth fields over the mesh.
        let scale = smooth_field(h, 3, 3, &mut rng);
        let output_std: Vec<f32> =
            scale.iter().map(|&s| OUTPUT_SCALE * (1.0 + 0.3 * s.clamp(-2.0, 2.0))).collect();
        let mean_field: Vec<f32> =
            smooth_field(h, 3, 3, &mut rng).iter().map(|&m| 5e-4 * m.clamp(-3.0, 3.0)).collect();
        Ok(DemoParts { latent, body_json, input_std, network, decoder, output_std, mean_field })
    }

    /// The file's bytes with `output.mean` (zero when `None`).
    fn to_bytes(&self, mean: Option<&[f32]>) -> Vec<u8> {
        let mut w = TensorWriter::new();
        let dt = 1.0 / FRAME_RATE;
        let j = FEATURE_JOINTS;
        let joints: Vec<String> = (0..j).map(|i| i.to_string()).collect();
        let input = format!(
            concat!(
                r#"{{"kind":"features","blocks":["#,
                r#"{{"type":"research_angular_velocity","joints":{j},"dt":{dt}}},"#,
                r#"{{"type":"research_root_terms","divisor":{div}}},"#,
                r#"{{"type":"research_angular_acceleration","joints":{j},"dt":{dt}}},"#,
                r#"{{"type":"pose_axis_angle","joints":[{list}]}}]}}"#
            ),
            j = j,
            dt = dt,
            div = ROOT_DIVISOR,
            list = joints.join(",")
        );
        let list = |items: Vec<&String>| {
            format!("[{}]", items.into_iter().cloned().collect::<Vec<_>>().join(","))
        };
        w.metadata("format", crate::format::dynamics_file::FORMAT_NAME)
            .metadata("format_version", "1")
            .metadata("frame_rate", format!("{FRAME_RATE}"))
            .metadata("startup", "research")
            .metadata("body", self.body_json.clone())
            .metadata("input", input)
            .metadata("network", list(self.network.iter().map(|l| &l.0).collect()))
            .metadata("decoder", list(self.decoder.iter().map(|l| &l.0).collect()))
            .metadata(
                "source",
                format!(
                    "libdsnet demo dynamics (untrained, seeded weights, seed {DEMO_DYNAMICS_SEED:#x}; latent {}; hierarchy {LEVEL_SIZES:?}, K {ORDER})",
                    self.latent.width()
                ),
            );
        for (i, (_, tensors)) in self.network.iter().enumerate() {
            for (name, shape, values) in tensors {
                w.weights(&format!("network.{i}.{name}"), shape, &Weights::F32(values.clone()));
            }
        }
        for (i, (_, tensors, sparse)) in self.decoder.iter().enumerate() {
            for (name, shape, values) in tensors {
                if *name == "weight" {
                    w.weights(&format!("decoder.{i}.{name}"), shape, &Weights::F32(values.clone()));
                } else {
                    w.f32(&format!("decoder.{i}.{name}"), shape, values);
                }
            }
            for (name, m) in sparse {
                let prefix = if name.is_empty() {
                    format!("decoder.{i}")
                } else {
                    format!("decoder.{i}.{name}")
                };
                w.csr(&prefix, m);
            }
        }
        let width = self.input_std.len();
        w.f32("input.mean", &[width], &vec![0.0; width]);
        w.f32("input.std", &[width], &self.input_std);
        let out = self.output_std.len();
        let zeros = vec![0.0; out];
        w.f32("output.mean", &[out], mean.unwrap_or(&zeros));
        w.f32("output.std", &[out], &self.output_std);
        w.to_bytes()
    }
}
