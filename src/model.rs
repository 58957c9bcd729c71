//! A loaded model: a body plus optional dynamics, immutable and shared between characters
//! through an `Arc`. (A dynamics file run on given inputs, without a body, is a
//! [`crate::runner::NetworkRunner`].)

use crate::body::fingerprint::{fnv1a, FNV_OFFSET};
use crate::body::BodyModel;
#[cfg(feature = "demo")]
use crate::demo::{dynamics::DemoLatent, DemoLease};
use crate::dynamics::DynamicsModel;
use crate::error::{Error, Result};
use crate::kernels::{DecoderCompute, Isa, Kernels, WeightStorage};
use std::path::Path;
use std::sync::Arc;

/// The message of a call that needs the embedded demo in a build without it.
pub const NO_DEMO: &str =
    "built without the embedded demo (cargo feature `demo`): give a body file (and a dynamics file)";

/// The lease a demo-body model keeps (nothing in a build without the demo).
#[cfg(feature = "demo")]
type DemoLeaseSlot = DemoLease;
#[cfg(not(feature = "demo"))]
type DemoLeaseSlot = std::convert::Infallible;

/// Options for loading a model. `Default` gives the usual choice. New fields get defaults, so
/// build it with `ModelParams { isa: .., ..Default::default() }`.
#[derive(Clone, Debug, Default, PartialEq)]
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
    /// started once, at load (they end when the model drops). Results do not depend on it. At
    /// most [`MAX_THREADS`]; more is an [`Error::InvalidArgument`] before any thread starts.
    pub threads: usize,
    /// A single character's frame uses the worker threads too (a hero character that wants
    /// latency, not throughput): the last model frame's decode runs beside the pose blend
    /// shapes, which are split in column blocks over every thread. The results are
    /// bit-identical to the one-thread frame (each column's products keep their order). Needs
    /// `threads > 1`; off by default. While another call holds the workers (a batch, or another
    /// character's frame), a frame runs on its own thread alone.
    pub parallel_step: bool,
    /// How characters behave in an engine's game loop: [`crate::character::Character::advance`],
    /// the start-up ramp, teleports, transitions and the vertex weight map.
    pub playback: PlaybackParams,
}

/// The game-loop behaviour of a model's characters ([`ModelParams::playback`]). `Default` gives
/// the exact model behaviour (no ramp, no weights) with a teleport threshold and a bound on the
/// work of one [`crate::character::Character::advance`].
#[derive(Clone, Debug, PartialEq)]
pub struct PlaybackParams {
    /// Most model frames one [`crate::character::Character::advance`] runs (at least 1, at most
    /// [`MAX_STEPS_PER_ADVANCE`]); time beyond them is dropped, the oldest first (default 4).
    pub max_steps_per_advance: usize,
    /// Seconds over which the dynamic offsets are blended in from zero (smoothstep) after the
    /// first dynamic frame of a character, a reset or a teleport; 0 (the default) is the exact
    /// model behaviour.
    pub startup_ramp_seconds: f32,
    /// A root translation change of more than this many metres per model frame is a teleport
    /// (the dynamics restart at the new pose); 0 turns detection off. Default
    /// [`DEFAULT_TELEPORT_DISTANCE`].
    pub teleport_distance: f32,
    /// Seconds over which a gain change or switching the dynamics off or on is blended (linear);
    /// 0 applies them at the next model frame. Default [`DEFAULT_TRANSITION_SECONDS`].
    pub transition_seconds: f32,
    /// Per-vertex weights (`[V]`, each in 0..=1) multiplying the dynamic offsets of every
    /// character of the model (a character may set its own); `None` (the default) weighs all 1.
    pub vertex_weights: Option<Arc<[f32]>>,
}

/// The largest [`PlaybackParams::max_steps_per_advance`].
pub const MAX_STEPS_PER_ADVANCE: usize = 1000;
/// The default [`PlaybackParams::teleport_distance`], in metres per model frame: 0.5 m per frame
/// is 30 m/s at 60 fps, 2.5 times a world-record sprint (about 12 m/s, 0.2 m per frame), 30
/// times the demo walk (1 m/s).
pub const DEFAULT_TELEPORT_DISTANCE: f32 = 0.5;
/// The default [`PlaybackParams::transition_seconds`] (6 frames at 60 fps).
pub const DEFAULT_TRANSITION_SECONDS: f32 = 0.1;
/// The longest accepted [`PlaybackParams::startup_ramp_seconds`] and
/// [`PlaybackParams::transition_seconds`].
pub const MAX_BLEND_SECONDS: f32 = 3600.0;

impl Default for PlaybackParams {
    fn default() -> Self {
        PlaybackParams {
            max_steps_per_advance: 4,
            startup_ramp_seconds: 0.0,
            teleport_distance: DEFAULT_TELEPORT_DISTANCE,
            transition_seconds: DEFAULT_TRANSITION_SECONDS,
            vertex_weights: None,
        }
    }
}

impl PlaybackParams {
    /// Checks every field (`num_vertices`: the body's, for the weight map's length).
    pub(crate) fn check(&self, num_vertices: usize) -> Result<()> {
        let n = self.max_steps_per_advance;
        if !(1..=MAX_STEPS_PER_ADVANCE).contains(&n) {
            return Err(Error::InvalidArgument(format!(
                "params.max_steps_per_advance is {n}, expected 1..={MAX_STEPS_PER_ADVANCE}"
            )));
        }
        let seconds = [
            ("params.startup_ramp_seconds", self.startup_ramp_seconds, MAX_BLEND_SECONDS),
            ("params.transition_seconds", self.transition_seconds, MAX_BLEND_SECONDS),
            ("params.teleport_distance", self.teleport_distance, f32::MAX),
        ];
        for (what, v, max) in seconds {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(Error::InvalidArgument(format!(
                    "{what} is {v}, expected a finite value in 0..={max:e}"
                )));
            }
        }
        if let Some(w) = &self.vertex_weights {
            check_vertex_weights("params.vertex_weights", w, num_vertices)?;
        }
        Ok(())
    }
}

/// Checks a per-vertex weight map: `num_vertices` values, each finite in 0..=1.
pub(crate) fn check_vertex_weights(what: &str, w: &[f32], num_vertices: usize) -> Result<()> {
    crate::error::check_input(what, w, num_vertices)?;
    match w.iter().position(|v| !(0.0..=1.0).contains(v)) {
        Some(i) => {
            Err(Error::InvalidArgument(format!("{what}: value {i} is {}, outside 0..=1", w[i])))
        }
        None => Ok(()),
    }
}

/// The largest [`ModelParams::threads`] (`DSNET_MAX_THREADS` in C): a fixed bound, the same on
/// every machine (a configuration valid on one is valid on all), above the core count of any
/// current machine, so that a typo (100000) fails at once instead of starting thousands of threads.
pub const MAX_THREADS: usize = 256;

/// Checks the load parameters: `params.threads` against [`MAX_THREADS`], and that `params.dense_weights` is not
/// [`WeightStorage::Int8`] (a pose-blend-shape storage only).
pub(crate) fn check_params(params: &ModelParams) -> Result<()> {
    if params.dense_weights == WeightStorage::Int8 {
        return Err(Error::InvalidArgument(
            "params.dense_weights is int8, which only the pose blend shapes support \
             (params.pose_blend_shapes)"
                .into(),
        ));
    }
    if params.threads > MAX_THREADS {
        return Err(Error::InvalidArgument(format!(
            "params.threads is {}, more than the maximum {MAX_THREADS} (DSNET_MAX_THREADS)",
            params.threads
        )));
    }
    Ok(())
}

/// A body model, optionally with a dynamics model fitted to it, ready for characters:
/// validated, immutable, `Send + Sync`. Its `Debug` output is a summary (sizes, identity), not
/// the weights.
pub struct Model {
    body: BodyModel,
    dynamics: Option<Arc<DynamicsModel>>,
    kernels: Kernels,
    identity: u64,
    /// [`ModelParams::parallel_step`], with more than one thread.
    parallel_step: bool,
    /// Worker threads of batch steps (none unless `ModelParams::threads > 1`).
    workers: crate::pool::Pool,
    /// The game-loop behaviour of its characters.
    playback: PlaybackParams,
    /// Keeps the embedded demo's cache alive while this model uses it.
    #[cfg(feature = "demo")]
    _demo: Option<DemoLease>,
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
pub(crate) fn kernels_for(params: &ModelParams) -> Result<Kernels> {
    Kernels::select(params.isa)
}

/// `body` with its pose blend shapes (`pose_dirs`, the memory-bound per-frame product) kept in
/// `storage` (`ModelParams::pose_blend_shapes`; round to nearest even for 16 bits). The shape
/// directions stay as stored: they are read once per `set_betas`, not per frame, so 16 bits would
/// cost shape accuracy and save no frame time.
///
/// # Errors
/// A tensor error naming `pose_dirs` when a value does not fit the 16-bit range (f16 above
/// 65504 becomes infinite). [`WeightStorage::Int8`] quantizes with one scale per output
/// coordinate ([`crate::kernels::Int8Weights::quantize`]).
fn with_pose_blend_shape_storage(mut body: BodyModel, storage: WeightStorage) -> Result<BodyModel> {
    let cols = 3 * body.num_vertices();
    let converted = body.pose_dirs.to_storage_2d(storage, cols)?;
    if converted.dtype_name() != body.pose_dirs.dtype_name() {
        let name = format!("pose_dirs (as {})", converted.dtype_name());
        crate::error::check_finite_tensor(&name, (0..converted.len()).map(|i| converted.get(i)))?;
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

/// A 64-bit FNV-1a hasher.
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
            model.write_content(&mut |b| h.bytes(b));
        }
    }
    h.0
}

/// Checks that `dynamics` can drive characters of `body`: a feature-input model made for it.
fn check_dynamics_for_body(dynamics: &DynamicsModel, body: &BodyModel) -> Result<()> {
    if dynamics.is_raw() {
        return Err(Error::Mismatch(
            "the dynamics model takes raw input (the caller supplies each frame's vector), so it cannot \
             drive a character: run it with dsnet_network_load() (C) or NetworkRunner (Rust) instead"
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
        check_params(params)?;
        body.validate()?;
        params.playback.check(body.num_vertices())?;
        if let Some(d) = &dynamics {
            check_dynamics_for_body(d, &body)?;
        }
        let kernels = kernels_for(params)?;
        // The identity covers topology, template and shape count and the dynamics as given
        // (file bytes, or content before the load parameters convert it): the precisions and
        // kernel level do not change it, so state blobs move between them.
        let origin = match (&dynamics, file) {
            (None, _) => DynamicsOrigin::None,
            (Some(_), Some(bytes)) => DynamicsOrigin::File(bytes),
            (Some(d), None) => DynamicsOrigin::InMemory(d),
        };
        let identity = model_identity(&body, origin);
        let dynamics = dynamics.map(|d| d.with_dense_weights(params.dense_weights)).transpose()?;
        let dynamics = dynamics.map(|d| d.with_decoder_compute(params.decoder_compute));
        let body = with_pose_blend_shape_storage(body, params.pose_blend_shapes)?;
        let spin = match params.parallel_step {
            true => crate::pool::SPIN_PARALLEL_STEP,
            false => crate::pool::SPIN,
        };
        let workers = crate::pool::Pool::with_spin(params.threads, spin).map_err(|e| {
            Error::Unsupported(format!(
                "cannot start {} batch worker threads: {e}",
                params.threads.saturating_sub(1)
            ))
        })?;
        Ok(Model {
            body,
            dynamics: dynamics.map(Arc::new),
            kernels,
            identity,
            workers,
            parallel_step: params.parallel_step,
            playback: params.playback.clone(),
            #[cfg(feature = "demo")]
            _demo: None,
        })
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

    /// The embedded demo body ([`crate::demo::body::demo_body`]) without dynamics, with default
    /// parameters (the kernel level of `DSNET_ISA`, else the best available; an invalid
    /// `DSNET_ISA` is ignored here, [`Model::load`] reports it).
    #[cfg(feature = "demo")]
    pub fn demo() -> Model {
        let (lease, (body, _)) = DemoLease::take(None).expect("the demo body is always valid");
        let identity = model_identity(&body, DynamicsOrigin::None);
        let kernels = Kernels::select(None).unwrap_or_else(|_| Kernels::detect());
        let workers = crate::pool::Pool::with_spin(1, crate::pool::SPIN)
            .expect("a pool of one thread starts none");
        let playback = PlaybackParams::default();
        let parallel_step = false;
        let _demo = Some(lease);
        Model { body, dynamics: None, kernels, identity, workers, parallel_step, playback, _demo }
    }

    /// The embedded demo body with the embedded demo dynamics
    /// ([`crate::demo::dynamics::demo_dynamics`], latent 8 or 100). Its identity is that of the
    /// demo dynamics file's bytes ([`crate::demo::dynamics::demo_dynamics_bytes`]), so it equals
    /// the identity of `Model::from_bytes(None, Some(&bytes), ..)` with those bytes.
    #[cfg(feature = "demo")]
    pub fn demo_with_dynamics(latent: DemoLatent, params: &ModelParams) -> Result<Model> {
        let (lease, (body, dynamics)) = DemoLease::take(Some(latent))?;
        let (dynamics, bytes) = dynamics.expect("asked for with a latent");
        let model = Model::build(body, Some(dynamics), Some(&bytes), params)?;
        Ok(Model { _demo: Some(lease), ..model })
    }

    /// The body of a load call: the one given, else the embedded demo body (with the lease that
    /// keeps the demo cached while the model lives), or an error in a build without the demo.
    fn body_or_demo(body: Option<BodyModel>) -> Result<(BodyModel, Option<DemoLeaseSlot>)> {
        match body {
            Some(b) => Ok((b, None)),
            #[cfg(feature = "demo")]
            None => {
                let (lease, (body, _)) = DemoLease::take(None)?;
                Ok((body, Some(lease)))
            }
            #[cfg(not(feature = "demo"))]
            None => Err(Error::Unsupported(NO_DEMO.into())),
        }
    }

    /// The model with `lease` kept (a demo body's).
    #[cfg_attr(not(feature = "demo"), allow(clippy::needless_pass_by_value, unused_mut))]
    fn with_lease(mut self, lease: Option<DemoLeaseSlot>) -> Model {
        #[cfg(feature = "demo")]
        {
            self._demo = lease;
        }
        #[cfg(not(feature = "demo"))]
        let _ = lease;
        self
    }

    /// Loads a model: the body file at `body` (the embedded demo body when `None`) and, when
    /// given, the dynamics file at `dynamics` (checked against the body).
    pub fn load(
        body: Option<&Path>,
        dynamics: Option<&Path>,
        params: &ModelParams,
    ) -> Result<Model> {
        let (body, lease) = Model::body_or_demo(body.map(BodyModel::load).transpose()?)?;
        let model = match dynamics {
            None => Model::from_body(body, params)?,
            Some(p) => {
                let bytes = std::fs::read(p)
                    .map_err(|source| Error::Io { path: p.display().to_string(), source })?;
                Model::with_dynamics_bytes(body, &bytes, params)?
            }
        };
        Ok(model.with_lease(lease))
    }

    /// A model from the bytes of a body file (the embedded demo body when `None`) and,
    /// optionally, of a dynamics file (checked against the body). The bytes are not kept.
    pub fn from_bytes(
        body: Option<&[u8]>,
        dynamics: Option<&[u8]>,
        params: &ModelParams,
    ) -> Result<Model> {
        let (body, lease) = Model::body_or_demo(body.map(BodyModel::from_bytes).transpose()?)?;
        let model = match dynamics {
            None => Model::from_body(body, params)?,
            Some(bytes) => Model::with_dynamics_bytes(body, bytes, params)?,
        };
        Ok(model.with_lease(lease))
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
    /// The dynamics model as a shared handle (for a [`crate::runner::NetworkRunner`] of the same
    /// model).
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
    /// True when a single character's frame uses the worker threads
    /// ([`ModelParams::parallel_step`] with [`Model::threads`] above 1).
    pub fn parallel_step(&self) -> bool {
        self.parallel_step && self.workers.threads() > 1
    }
    /// The game-loop behaviour of this model's characters (its load parameters').
    pub fn playback(&self) -> &PlaybackParams {
        &self.playback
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

#[cfg(all(test, feature = "demo"))]
mod identity_tests {
    use super::*;
    use crate::demo::dynamics::{demo_dynamics, DemoLatent};
    use crate::kernels::WeightStorage;

    /// A model built in memory is identified by its content's bytes: the same content gives the
    /// same identity (also across load parameters), one changed weight another.
    #[test]
    fn in_memory_identity_follows_the_weights_bytes() {
        let body = crate::demo::body::demo_body();
        let dynamics = demo_dynamics(DemoLatent::Z8).unwrap();
        let params = ModelParams::default();
        let a = Model::from_parts(body.clone(), Some(dynamics.clone()), &params).unwrap();
        let b = Model::from_parts(body.clone(), Some(dynamics.clone()), &params).unwrap();
        assert_eq!(a.identity(), b.identity());
        let f16 = ModelParams { dense_weights: WeightStorage::F16, ..ModelParams::default() };
        let c = Model::from_parts(body.clone(), Some(dynamics.clone()), &f16).unwrap();
        assert_eq!(a.identity(), c.identity(), "load parameters do not change the identity");
        let mut changed = dynamics.clone();
        let Some(crate::decoder::Stage::Dense(d)) =
            changed.decoder.as_ref().and_then(|d| d.stages().first().cloned())
        else {
            panic!("the demo decoder starts with a dense stage")
        };
        let mut w = d.weight().to_f32_vec();
        w[3] = f32::from_bits(w[3].to_bits() ^ 1);
        let d2 = crate::network::Dense::new(
            d.inputs(),
            d.outputs(),
            crate::kernels::Weights::F32(w),
            d.bias().map(<[f32]>::to_vec),
            d.activation(),
        )
        .unwrap();
        let mut stages = changed.decoder.as_ref().unwrap().stages().to_vec();
        stages[0] = crate::decoder::Stage::Dense(d2);
        changed.decoder =
            Some(crate::decoder::Decoder::new(changed.latent_width(), stages).unwrap());
        let e = Model::from_parts(body.clone(), Some(changed), &params).unwrap();
        assert_ne!(a.identity(), e.identity(), "one bit of one weight changes the identity");
        let file = Model::demo_with_dynamics(DemoLatent::Z8, &params).unwrap();
        assert_ne!(a.identity(), file.identity(), "in memory and file models are told apart");
    }
}

#[cfg(all(test, not(feature = "demo")))]
mod no_demo_tests {
    use super::*;

    /// A build without the demo refuses every call that needs it, with a message that says so
    /// (`cargo test --no-default-features --lib` runs this).
    #[test]
    fn calls_that_need_the_demo_body_are_refused_without_it() {
        let e = Model::load(None, None, &ModelParams::default()).unwrap_err();
        assert!(
            matches!(e, Error::Unsupported(_))
                && e.to_string().contains("without the embedded demo"),
            "{e}"
        );
        let e = Model::from_bytes(None, None, &ModelParams::default()).unwrap_err();
        assert!(e.to_string().contains("without the embedded demo"), "{e}");
    }
}
