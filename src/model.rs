//! A loaded model: a body plus optional dynamics, immutable and shared between characters
//! through an `Arc`; and [`Network`], a handle that runs a dynamics file on given inputs (for
//! raw-input files, which fit no body).

use crate::body::fingerprint::{fnv1a, FNV_OFFSET};
use crate::body::BodyModel;
use crate::dynamics::demo::DemoLatent;
use crate::dynamics::{DynamicsModel, DynamicsState};
use crate::error::{check_finite, Error, Result};
use crate::kernels::{DecoderCompute, Isa, Kernels, WeightStorage};
use std::path::Path;
use std::sync::Arc;

/// Options for loading a model. `Default` gives the usual choice. New fields get defaults, so
/// build it with `ModelParams { isa: .., ..Default::default() }`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ModelParams {
    /// The instruction-set level of the kernels; `None` picks the best one available.
    pub isa: Option<Isa>,
    /// In-memory storage of the pose blend shapes (the memory-bound part of SMPL);
    /// [`WeightStorage::AsStored`] keeps the file's dtype.
    pub pose_blend_shapes: WeightStorage,
    /// In-memory storage of the dense layers' weight matrices (network and decoder);
    /// [`WeightStorage::AsStored`] keeps the file's dtype.
    pub dense_weights: WeightStorage,
    /// Arithmetic of the Chebyshev convolutions (the compute-bound part of the decoder).
    pub decoder_compute: DecoderCompute,
    /// Threads for batch steps ([`crate::batch::Batch`]): 0 or 1 runs a batch on the calling
    /// thread; `n > 1` splits it over the calling thread and `n - 1` persistent worker threads
    /// started once, at load (they end when the model drops). Results do not depend on it.
    pub threads: usize,
}

/// A body model, optionally with a dynamics model fitted to it, ready for characters:
/// validated, immutable, `Send + Sync`. Its `Debug` output is a summary (sizes, identity), not
/// the weights.
pub struct Model {
    body: BodyModel,
    dynamics: Option<Arc<DynamicsModel>>,
    kernels: Kernels,
    identity: u64,
    /// Worker threads of batch steps (none unless `ModelParams::threads > 1`).
    workers: crate::pool::Pool,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("family", &self.body.family)
            .field("num_vertices", &self.num_vertices())
            .field("num_joints", &self.num_joints())
            .field("num_betas", &self.num_betas())
            .field("dynamics", &self.dynamics().map(|d| (d.input_width(), d.latent_width())))
            .field("kernels", &self.kernels)
            .field("identity", &format_args!("{:016x}", self.identity))
            .field("threads", &self.threads())
            .finish()
    }
}

/// The kernels of `params.isa`, else of `DSNET_ISA`, else the best level available.
fn kernels_for(params: &ModelParams) -> Result<Kernels> {
    Kernels::select(params.isa)
}

/// `body` with its pose blend shapes (`pose_dirs`, the memory-bound per-frame product) kept in
/// `storage` (`ModelParams::pose_blend_shapes`; round to nearest even for 16 bits). The shape
/// directions stay as stored: they are read once per `set_betas`, not per frame, so 16 bits would
/// cost shape accuracy and save no frame time.
///
/// # Errors
/// A tensor error naming `pose_dirs` when a value does not fit the 16-bit range (f16 above
/// 65504 becomes infinite).
fn with_pose_blend_shape_storage(mut body: BodyModel, storage: WeightStorage) -> Result<BodyModel> {
    let converted = body.pose_dirs.to_storage(storage);
    if converted.dtype_name() != body.pose_dirs.dtype_name() {
        let name = format!("pose_dirs (as {})", converted.dtype_name());
        crate::format::check_finite_tensor(&name, (0..converted.len()).map(|i| converted.get(i)))?;
        body.pose_dirs = converted;
    }
    Ok(body)
}

/// Where a model's dynamics came from, for its identity (see [`Model::identity`]).
enum DynamicsOrigin<'a> {
    /// No dynamics.
    None,
    /// The dynamics file's bytes.
    File(&'a [u8]),
    /// A model built in memory (no file bytes): its content as given.
    InMemory(&'a DynamicsModel),
}

/// A 64-bit FNV-1a hasher that can also hash formatted text (`write!`) without allocating it.
struct Fnv(u64);

impl Fnv {
    fn bytes(&mut self, b: &[u8]) {
        self.0 = fnv1a(self.0, b);
    }
    /// A length-prefixed field, so that concatenations cannot collide.
    fn field(&mut self, b: &[u8]) {
        self.bytes(&(b.len() as u64).to_le_bytes());
        self.bytes(b);
    }
}

impl std::fmt::Write for Fnv {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        self.bytes(s.as_bytes());
        Ok(())
    }
}

/// The model identity (FORMAT.md section 3): FNV-1a over a tag, the body's topology and
/// rest-shape fingerprints and shape-coefficient count, and the dynamics' origin.
fn model_identity(body: &BodyModel, dynamics: DynamicsOrigin<'_>) -> u64 {
    let mut h = Fnv(FNV_OFFSET);
    h.field(b"libdsnet model identity 1");
    h.field(body.fingerprint_topology().as_bytes());
    h.field(body.fingerprint_rest_shape().as_bytes());
    h.field(&(body.num_shape_coeffs() as u64).to_le_bytes());
    match dynamics {
        DynamicsOrigin::None => h.field(b"no dynamics"),
        DynamicsOrigin::File(bytes) => {
            h.field(b"dynamics file");
            h.field(bytes);
        }
        DynamicsOrigin::InMemory(model) => {
            h.field(b"dynamics in memory");
            use std::fmt::Write;
            // Debug output of plain data (vectors, numbers, enums) is deterministic.
            let _ = write!(h, "{model:?}");
        }
    }
    h.0
}

/// Checks that `dynamics` can drive characters of `body`: a feature-input model made for it.
fn check_dynamics_for_body(dynamics: &DynamicsModel, body: &BodyModel) -> Result<()> {
    if dynamics.is_raw() {
        return Err(Error::Mismatch(
            "the dynamics model takes raw input (the caller supplies each frame's vector), so it cannot \
             drive a character: run it with dsnet::model::Network instead"
                .into(),
        ));
    }
    dynamics.check_body(body)?;
    if dynamics.output_width() != 3 * body.num_vertices() {
        return Err(Error::Mismatch(format!(
            "the dynamics model outputs {} values, offsets of the body's {} vertices need {}",
            dynamics.output_width(),
            body.num_vertices(),
            3 * body.num_vertices()
        )));
    }
    Ok(())
}

impl Model {
    /// Validates and assembles a model; `file` holds the dynamics file's bytes when there are.
    fn build(
        body: BodyModel,
        dynamics: Option<DynamicsModel>,
        file: Option<&[u8]>,
        params: &ModelParams,
    ) -> Result<Model> {
        body.validate()?;
        if let Some(d) = &dynamics {
            check_dynamics_for_body(d, &body)?;
        }
        let kernels = kernels_for(params)?;
        let dynamics = dynamics.map(|d| d.with_dense_weights(params.dense_weights)).transpose()?;
        let dynamics = dynamics.map(|d| d.with_decoder_compute(params.decoder_compute));
        // (The identity below covers topology, template and shape count: the storage of the
        // pose blend shapes does not change it, so state blobs move between precisions.)
        let body = with_pose_blend_shape_storage(body, params.pose_blend_shapes)?;
        let origin = match (&dynamics, file) {
            (None, _) => DynamicsOrigin::None,
            (Some(_), Some(bytes)) => DynamicsOrigin::File(bytes),
            (Some(d), None) => DynamicsOrigin::InMemory(d),
        };
        let identity = model_identity(&body, origin);
        let workers = crate::pool::Pool::new(params.threads).map_err(|e| {
            Error::Unsupported(format!(
                "cannot start {} batch worker threads: {e}",
                params.threads.saturating_sub(1)
            ))
        })?;
        Ok(Model { body, dynamics: dynamics.map(Arc::new), kernels, identity, workers })
    }

    /// A model of an already built body and, optionally, dynamics model (both validated here;
    /// the dynamics must fit the body, [`DynamicsModel::check_body`], and take feature input).
    ///
    /// Without file bytes, the model identity of a state blob is computed from the dynamics
    /// model's content as given, so blobs of a `from_parts` model restore into `from_parts`
    /// models of the same content, not into one loaded from the file (use [`Model::from_bytes`]
    /// or [`Model::load`] when blobs must travel between processes).
    pub fn from_parts(
        body: BodyModel,
        dynamics: Option<DynamicsModel>,
        params: &ModelParams,
    ) -> Result<Model> {
        Model::build(body, dynamics, None, params)
    }

    /// A body-only model of an already built body (validated here).
    pub fn from_body(body: BodyModel, params: &ModelParams) -> Result<Model> {
        Model::build(body, None, None, params)
    }

    /// The embedded demo body ([`crate::body::demo::demo_body`]) without dynamics, with default
    /// parameters (the kernel level of `DSNET_ISA`, else the best available; an invalid
    /// `DSNET_ISA` is ignored here, [`Model::load`] reports it).
    pub fn demo() -> Model {
        let body = crate::body::demo::demo_body();
        let identity = model_identity(&body, DynamicsOrigin::None);
        let kernels = Kernels::select(None).unwrap_or_else(|_| Kernels::detect());
        let workers = crate::pool::Pool::new(1).expect("a pool of one thread starts none");
        Model { body, dynamics: None, kernels, identity, workers }
    }

    /// The embedded demo body with the embedded demo dynamics
    /// ([`crate::dynamics::demo::demo_dynamics`], latent 8 or 100). Its identity is that of the
    /// demo dynamics file's bytes ([`crate::dynamics::demo::demo_dynamics_bytes`]), so it equals
    /// the identity of `Model::from_bytes(None, Some(&bytes), ..)` with those bytes.
    pub fn demo_with_dynamics(latent: DemoLatent, params: &ModelParams) -> Result<Model> {
        let bytes = crate::dynamics::demo::demo_dynamics_bytes(latent);
        let dynamics = crate::dynamics::demo::demo_dynamics(latent)?;
        Model::build(crate::body::demo::demo_body(), Some(dynamics), Some(&bytes), params)
    }

    /// Loads a model: the body file at `body` (the embedded demo body when `None`) and, when
    /// given, the dynamics file at `dynamics` (checked against the body).
    pub fn load(
        body: Option<&Path>,
        dynamics: Option<&Path>,
        params: &ModelParams,
    ) -> Result<Model> {
        let body = match body {
            Some(p) => BodyModel::load(p)?,
            None => crate::body::demo::demo_body(),
        };
        match dynamics {
            None => Model::from_body(body, params),
            Some(p) => {
                let bytes = std::fs::read(p)
                    .map_err(|source| Error::Io { path: p.display().to_string(), source })?;
                Model::with_dynamics_bytes(body, &bytes, params)
            }
        }
    }

    /// A model from the bytes of a body file (the embedded demo body when `None`) and,
    /// optionally, of a dynamics file (checked against the body). The bytes are not kept.
    pub fn from_bytes(
        body: Option<&[u8]>,
        dynamics: Option<&[u8]>,
        params: &ModelParams,
    ) -> Result<Model> {
        let body = match body {
            Some(b) => BodyModel::from_bytes(b)?,
            None => crate::body::demo::demo_body(),
        };
        match dynamics {
            None => Model::from_body(body, params),
            Some(bytes) => Model::with_dynamics_bytes(body, bytes, params),
        }
    }

    fn with_dynamics_bytes(body: BodyModel, bytes: &[u8], params: &ModelParams) -> Result<Model> {
        let dynamics = DynamicsModel::from_bytes(bytes)?;
        Model::build(body, Some(dynamics), Some(bytes), params)
    }

    /// Loads the body file at `body_path` (the embedded demo body when `None`), without dynamics.
    pub fn load_body(body_path: Option<&Path>, params: &ModelParams) -> Result<Model> {
        Model::load(body_path, None, params)
    }

    /// A model of the bytes of a body file, without dynamics.
    pub fn from_body_bytes(body_bytes: &[u8], params: &ModelParams) -> Result<Model> {
        Model::from_bytes(Some(body_bytes), None, params)
    }

    /// The body model.
    pub fn body(&self) -> &BodyModel {
        &self.body
    }
    /// The dynamics model, if the model has one.
    pub fn dynamics(&self) -> Option<&DynamicsModel> {
        self.dynamics.as_deref()
    }
    /// The dynamics model as a shared handle (for a [`Network`] of the same model).
    pub fn dynamics_arc(&self) -> Option<&Arc<DynamicsModel>> {
        self.dynamics.as_ref()
    }
    /// True when characters of this model get dynamic offsets.
    pub fn has_dynamics(&self) -> bool {
        self.dynamics.is_some()
    }
    /// The kernels every stage of this model runs with.
    pub fn kernels(&self) -> &Kernels {
        &self.kernels
    }
    /// The model identity written into state blobs (FORMAT.md section 3): a 64-bit FNV-1a hash
    /// of the body's fingerprints and the dynamics file's bytes. It does not depend on the
    /// kernel level or other load parameters, so a blob restores on any of them.
    pub fn identity(&self) -> u64 {
        self.identity
    }
    /// Threads a batch step of this model runs on (the calling thread plus the persistent
    /// workers; [`ModelParams::threads`], at least 1).
    pub fn threads(&self) -> usize {
        self.workers.threads()
    }
    /// The batch workers (crate-internal).
    pub(crate) fn workers(&self) -> &crate::pool::Pool {
        &self.workers
    }
    /// Number of vertices V.
    pub fn num_vertices(&self) -> usize {
        self.body.num_vertices()
    }
    /// Number of joints J (a pose has 3 J numbers).
    pub fn num_joints(&self) -> usize {
        self.body.num_joints()
    }
    /// Number of shape coefficients a character takes: betas plus expression coefficients (B + E).
    pub fn num_betas(&self) -> usize {
        self.body.num_shape_coeffs()
    }
    /// Number of triangles F.
    pub fn num_faces(&self) -> usize {
        self.body.num_faces()
    }
    /// The triangles, counter-clockwise.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.body.triangles
    }
    /// Width of the dynamics model's input features (0 without dynamics).
    pub fn feature_width(&self) -> usize {
        self.dynamics().map_or(0, DynamicsModel::input_width)
    }
    /// Width of the dynamics model's latent (0 without dynamics).
    pub fn latent_width(&self) -> usize {
        self.dynamics().map_or(0, DynamicsModel::latent_width)
    }
}

/// A dynamics file run on given inputs, one frame at a time, with its recurrent state carried:
/// for raw-input files (the caller supplies each frame's vector, e.g. a trained sequence network
/// checked on its own), and for any dynamics file fed its network input directly.
///
/// Each call validates its inputs before the state changes. `Send`; use from one thread at a time.
#[derive(Clone, Debug)]
pub struct Network {
    dynamics: Arc<DynamicsModel>,
    state: DynamicsState,
    kernels: Kernels,
}

impl Network {
    /// Loads the dynamics file at `path`.
    pub fn load(path: impl AsRef<Path>, params: &ModelParams) -> Result<Network> {
        Network::new(Arc::new(DynamicsModel::load(path)?), params)
    }

    /// A network of the bytes of a dynamics file (not kept).
    pub fn from_bytes(bytes: &[u8], params: &ModelParams) -> Result<Network> {
        Network::new(Arc::new(DynamicsModel::from_bytes(bytes)?), params)
    }

    /// A network of an already loaded dynamics model, with a fresh (zero) state.
    pub fn new(dynamics: Arc<DynamicsModel>, params: &ModelParams) -> Result<Network> {
        let kernels = kernels_for(params)?;
        let dynamics = match params.dense_weights {
            WeightStorage::AsStored => dynamics,
            storage => Arc::new(DynamicsModel::clone(&dynamics).with_dense_weights(storage)?),
        };
        let state = dynamics.new_state();
        Ok(Network { dynamics, state, kernels })
    }

    /// The dynamics model.
    pub fn dynamics(&self) -> &DynamicsModel {
        &self.dynamics
    }
    /// Width of one frame's input vector.
    pub fn input_width(&self) -> usize {
        self.dynamics.input_width()
    }
    /// Width of one frame's output vector (after the decoder and denormalization, if any).
    pub fn output_width(&self) -> usize {
        self.dynamics.output_width()
    }
    /// True for raw-input files.
    pub fn is_raw(&self) -> bool {
        self.dynamics.is_raw()
    }

    /// One frame: normalizes `x` (width [`Network::input_width`]), runs the network (advancing
    /// its recurrent state) and the decoder, and writes the output to `y` (width
    /// [`Network::output_width`]). Nothing changes on error.
    pub fn step(&mut self, x: &[f32], y: &mut [f32]) -> Result<()> {
        self.dynamics.step_raw(&self.kernels, &mut self.state, x, y)
    }

    /// Several frames: `xs` holds `n` input vectors back to back, `ys` receives the `n` output
    /// vectors. Continues from the current state (call [`Network::reset`] first for a new
    /// sequence). Every input is validated before the first frame runs; nothing changes on error.
    /// Returns `n`.
    pub fn run(&mut self, xs: &[f32], ys: &mut [f32]) -> Result<usize> {
        let (wi, wo) = (self.input_width(), self.output_width());
        if !xs.len().is_multiple_of(wi) {
            return Err(Error::InvalidArgument(format!(
                "network inputs: {} values is not a whole number of frames of {wi}",
                xs.len()
            )));
        }
        let n = xs.len() / wi;
        if ys.len() != n * wo {
            return Err(Error::Length {
                what: format!("network outputs ({n} frames of {wo})"),
                expected: n * wo,
                got: ys.len(),
            });
        }
        check_finite("network inputs", xs)?;
        for (x, y) in xs.chunks_exact(wi).zip(ys.chunks_exact_mut(wo)) {
            self.dynamics.step_raw(&self.kernels, &mut self.state, x, y)?;
        }
        Ok(n)
    }

    /// Clears the recurrent state (and any feature history): the next step starts a sequence.
    pub fn reset(&mut self) {
        self.state.reset();
    }

    /// The recurrent state of all layers (flat, layer order).
    pub fn state_values(&self) -> &[f32] {
        self.state.network().values()
    }

    /// The latent of the last step (the network's output before the decoder).
    pub fn latent(&self) -> &[f32] {
        self.state.latent()
    }
}
