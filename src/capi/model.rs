//! The model handle: a loaded body (and later its dynamics), immutable and shared between threads.

use std::ffi::{c_char, c_int, CString};
use std::sync::Arc;

use super::args;
use super::dsnet_status;
use super::status::{guard, guard_value, CResult, Failure};
#[cfg(feature = "demo")]
use crate::demo::dynamics::DemoLatent;
use crate::kernels::{DecoderCompute, Isa, WeightStorage};
use crate::model::{Model, ModelParams};

/// A loaded model: a body model (and, later, its dynamics). Immutable after loading, so one model
/// may be used from any number of threads at once, and shared by any number of characters.
///
/// Made by `dsnet_model_load()` or `dsnet_model_load_from_memory()`, released by
/// `dsnet_model_free()`. Each character holds its own reference to its model, so a model may be
/// freed while characters made from it live: it is released with the last of them.
pub struct dsnet_model {
    pub(crate) model: Arc<Model>,
    /// The parameters the model was loaded with, for `dsnet_model_get_params()`.
    params: ModelParams,
    /// NUL-terminated joint names, for `dsnet_model_joint_name()`.
    joint_names: Vec<CString>,
}

// The C API promises that a model is shareable between threads.
const _: () = {
    const fn shareable<T: Send + Sync>() {}
    shareable::<dsnet_model>()
};

impl dsnet_model {
    /// A handle of `model`, loaded with `params`.
    pub(crate) fn new(model: Model, params: ModelParams) -> dsnet_model {
        let joint_names = model
            .body()
            .joint_names
            .iter()
            .map(|n| CString::new(n.replace('\0', "?")).unwrap_or_default())
            .collect();
        dsnet_model { model: Arc::new(model), params, joint_names }
    }
}

/// Kernel instruction-set levels, for `dsnet_model_params.isa`. `dsnet_model_isa()` names the
/// level in use as its enumerator without `DSNET_ISA_`, in lower case (`DSNET_ISA_AVX2`: `"avx2"`),
/// the spelling `DSNET_ISA` takes too.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum dsnet_isa {
    /// The level the environment variable `DSNET_ISA` names (`scalar`, `avx2`, `avx512`, `neon`),
    /// else the best level the CPU supports (the default).
    Auto = 0,
    /// Portable scalar code, the reference all other levels are tested against.
    Scalar = 1,
    /// x86-64 AVX2 + FMA + F16C.
    Avx2 = 2,
    /// x86-64 AVX-512F + AVX-512BW + AVX-512VL (all three are required).
    Avx512 = 3,
    /// aarch64 NEON.
    Neon = 4,
}

/// How a large weight tensor is kept in memory after load, for `dsnet_model_params.pose_blend_shapes`
/// and `dsnet_model_params.dense_weights`. 16-bit storage halves the bytes a memory-bound product
/// reads; arithmetic stays 32-bit.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum dsnet_weight_storage {
    /// Keep the dtype the file stores (the default).
    AsStored = 0,
    /// 32-bit floats.
    F32 = 1,
    /// IEEE half precision (rounded to nearest even at load).
    F16 = 2,
    /// bfloat16 (rounded to nearest even at load).
    Bf16 = 3,
    /// Symmetric int8 with one 32-bit scale per output coordinate, dequantized in registers
    /// (quantized at load unless the file stores it). Pose blend shapes only:
    /// `dsnet_model_params.dense_weights` refuses it.
    Int8 = 4,
}

/// Arithmetic of the decoder's Chebyshev convolutions, for `dsnet_model_params.decoder_compute`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum dsnet_decoder_compute {
    /// 32-bit activations and weights (the default).
    F32 = 0,
    /// bfloat16 activations and weights with 32-bit accumulation (opt-in, faster, less precise).
    Bf16 = 1,
}

/// Options for loading a model (and a network). Get the defaults from
/// `dsnet_model_default_params()`, then change fields.
///
/// The struct grows in later versions, new fields at the end; `struct_size` says which version the
/// caller was compiled against. The library accepts any `struct_size` from that of the first version
/// (`struct_size` and `isa` only) up to its own `sizeof(dsnet_model_params)`: fields beyond the
/// caller's size take their defaults. A larger `struct_size` (a caller compiled against a newer
/// header) is accepted only if every byte beyond this library's struct is zero, that is, if the
/// caller left the newer fields at their defaults; otherwise the load fails with
/// `DSNET_STATUS_INVALID_ARGUMENT` naming the size.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct dsnet_model_params {
    /// `sizeof(dsnet_model_params)` of the header the caller was compiled with, as set by
    /// `dsnet_model_default_params()`.
    pub struct_size: usize,
    /// The kernel level, a `dsnet_isa` value (`DSNET_ISA_AUTO` by default). A level this build or
    /// CPU does not offer is `DSNET_STATUS_UNSUPPORTED` at load. [struct v1]
    pub isa: c_int,
    /// Ignored: the padding of the first version, which callers of that version may not have
    /// cleared. Set to 0.
    pub reserved0: c_int,
    /// Storage of the pose blend shapes (the memory-bound part of SMPL), a `dsnet_weight_storage`
    /// value (`DSNET_WEIGHT_STORAGE_AS_STORED` by default). [struct v2]
    pub pose_blend_shapes: c_int,
    /// Storage of the dense layers' weight matrices (network and decoder), a
    /// `dsnet_weight_storage` value (`DSNET_WEIGHT_STORAGE_AS_STORED` by default). [struct v2]
    pub dense_weights: c_int,
    /// Arithmetic of the decoder's Chebyshev convolutions, a `dsnet_decoder_compute` value
    /// (`DSNET_DECODER_COMPUTE_F32` by default). [struct v2]
    pub decoder_compute: c_int,
    /// Threads for batch steps (`dsnet_batch_step()`): 0 or 1 runs a batch on the calling thread;
    /// n > 1 on the calling thread and n - 1 persistent workers started once, at load (0 by
    /// default). At most `DSNET_MAX_THREADS` (256); more is `DSNET_STATUS_INVALID_ARGUMENT` at
    /// load, before any thread starts. [struct v2]
    pub threads: u32,
    /// Most model frames one `dsnet_character_advance()` runs, 1..=1000, 0 selecting the default
    /// (4); the engine time beyond them is dropped, the oldest first. [struct v3]
    pub max_steps_per_advance: u32,
    /// Seconds over which the dynamic offsets blend in from zero after a character's first
    /// dynamic frame, a reset or a teleport (0 by default: the exact model). [struct v3]
    pub startup_ramp_seconds: f32,
    /// Metres per model frame above which a root translation change is a teleport (the dynamics
    /// restart at the new pose); 0 turns detection off (0.5 by default). [struct v3]
    pub teleport_distance: f32,
    /// Seconds over which gain changes and switching dynamics off or on blend (0.1 by default).
    /// [struct v3]
    pub transition_seconds: f32,
    /// NULL (the default) or `vertex_weights_len` = V per-vertex weights in 0..=1 multiplying
    /// every character's dynamic offsets, copied at load (`dsnet_model_get_params()` reports
    /// NULL and 0: the model keeps its own copy). [struct v3]
    pub vertex_weights: *const f32,
    /// The number of values at `vertex_weights` (0 by default). [struct v3]
    pub vertex_weights_len: usize,
    /// 1: a single character's frame uses the `threads` workers too (latency for a hero
    /// character: the decode runs beside the pose blend shapes, which are split over the
    /// threads); bit-identical results. 0 (the default) or 1; needs `threads` > 1. [struct v4]
    pub parallel_step: u32,
    /// Ignored: keeps the struct free of implicit padding. Set to 0. [struct v4]
    pub reserved1: u32,
}

/// The first published `dsnet_model_params` (`struct_size`, `isa`), whose size is the smallest
/// `struct_size` accepted.
#[repr(C)]
struct ParamsFirstVersion {
    struct_size: usize,
    isa: c_int,
}

/// The smallest `struct_size` accepted: `sizeof` of the first published version.
pub const PARAMS_MIN_SIZE: usize = std::mem::size_of::<ParamsFirstVersion>();

/// A field of `dsnet_model_params` after `struct_size`: its name and byte range.
struct ParamsField {
    name: &'static str,
    start: usize,
    end: usize,
}

/// `size_of` the field `get` reads (a `const` way to size a field by its name).
const fn field_size<T>(_get: fn(&dsnet_model_params) -> &T) -> usize {
    std::mem::size_of::<T>()
}

/// The [`ParamsField`] of `dsnet_model_params.$name`.
macro_rules! params_field {
    ($name:ident) => {{
        let start = std::mem::offset_of!(dsnet_model_params, $name);
        ParamsField {
            name: stringify!($name),
            start,
            end: start + field_size(|p: &dsnet_model_params| &p.$name),
        }
    }};
}

/// Every field of `dsnet_model_params` after `struct_size`, in order: the one table the params
/// reader (which refuses a `struct_size` ending inside a field) and `dsnet_model_get_params()`
/// (which writes whole fields only) use. A unit test checks it covers the struct.
const PARAMS_FIELDS: [ParamsField; 14] = [
    params_field!(isa),
    params_field!(reserved0),
    params_field!(pose_blend_shapes),
    params_field!(dense_weights),
    params_field!(decoder_compute),
    params_field!(threads),
    params_field!(max_steps_per_advance),
    params_field!(startup_ramp_seconds),
    params_field!(teleport_distance),
    params_field!(transition_seconds),
    params_field!(vertex_weights),
    params_field!(vertex_weights_len),
    params_field!(parallel_step),
    params_field!(reserved1),
];

/// The largest `struct_size` considered at all (a larger one is surely not a size).
const PARAMS_MAX_SIZE: usize = 4096;

/// The default model parameters, with `struct_size` set.
#[no_mangle]
pub extern "C" fn dsnet_model_default_params() -> dsnet_model_params {
    let defaults = dsnet_model_params {
        struct_size: std::mem::size_of::<dsnet_model_params>(),
        isa: dsnet_isa::Auto as c_int,
        reserved0: 0,
        pose_blend_shapes: dsnet_weight_storage::AsStored as c_int,
        dense_weights: dsnet_weight_storage::AsStored as c_int,
        decoder_compute: dsnet_decoder_compute::F32 as c_int,
        threads: 0,
        max_steps_per_advance: 4,
        startup_ramp_seconds: 0.0,
        teleport_distance: crate::model::DEFAULT_TELEPORT_DISTANCE,
        transition_seconds: crate::model::DEFAULT_TRANSITION_SECONDS,
        vertex_weights: std::ptr::null(),
        vertex_weights_len: 0,
        parallel_step: 0,
        reserved1: 0,
    };
    guard_value(defaults, || defaults)
}

/// The `dsnet_isa` value `code`.
fn isa_from_code(code: c_int) -> CResult<Option<Isa>> {
    Ok(match code {
        0 => None,
        1 => Some(Isa::Scalar),
        2 => Some(Isa::Avx2),
        3 => Some(Isa::Avx512),
        4 => Some(Isa::Neon),
        other => {
            return Err(Failure::invalid(format!("params.isa is {other}, not a dsnet_isa value")))
        }
    })
}

/// The `dsnet_isa` value of `isa`.
pub(crate) fn isa_code(isa: Option<Isa>) -> dsnet_isa {
    match isa {
        None => dsnet_isa::Auto,
        Some(Isa::Scalar) => dsnet_isa::Scalar,
        Some(Isa::Avx2) => dsnet_isa::Avx2,
        Some(Isa::Avx512) => dsnet_isa::Avx512,
        Some(Isa::Neon) => dsnet_isa::Neon,
    }
}

/// The `dsnet_weight_storage` value `code` of the field `what`.
fn storage_from_code(what: &str, code: c_int) -> CResult<WeightStorage> {
    Ok(match code {
        0 => WeightStorage::AsStored,
        1 => WeightStorage::F32,
        2 => WeightStorage::F16,
        3 => WeightStorage::Bf16,
        4 => WeightStorage::Int8,
        other => {
            return Err(Failure::invalid(format!(
                "params.{what} is {other}, not a dsnet_weight_storage value"
            )))
        }
    })
}

/// The `dsnet_weight_storage` value of `storage`.
pub(crate) fn storage_code(storage: WeightStorage) -> dsnet_weight_storage {
    match storage {
        WeightStorage::AsStored => dsnet_weight_storage::AsStored,
        WeightStorage::F32 => dsnet_weight_storage::F32,
        WeightStorage::F16 => dsnet_weight_storage::F16,
        WeightStorage::Bf16 => dsnet_weight_storage::Bf16,
        WeightStorage::Int8 => dsnet_weight_storage::Int8,
    }
}

/// The `dsnet_decoder_compute` value `code`.
fn compute_from_code(code: c_int) -> CResult<DecoderCompute> {
    Ok(match code {
        0 => DecoderCompute::F32,
        1 => DecoderCompute::Bf16,
        other => {
            return Err(Failure::invalid(format!(
                "params.decoder_compute is {other}, not a dsnet_decoder_compute value"
            )))
        }
    })
}

/// The `dsnet_decoder_compute` value of `compute`.
pub(crate) fn compute_code(compute: DecoderCompute) -> dsnet_decoder_compute {
    match compute {
        DecoderCompute::F32 => dsnet_decoder_compute::F32,
        DecoderCompute::Bf16 => dsnet_decoder_compute::Bf16,
    }
}

/// The C view of `params` (with this library's `struct_size`).
pub(crate) fn c_params(params: &ModelParams) -> dsnet_model_params {
    dsnet_model_params {
        isa: isa_code(params.isa) as c_int,
        pose_blend_shapes: storage_code(params.pose_blend_shapes) as c_int,
        dense_weights: storage_code(params.dense_weights) as c_int,
        decoder_compute: compute_code(params.decoder_compute) as c_int,
        threads: u32::try_from(params.threads).unwrap_or(u32::MAX),
        max_steps_per_advance: u32::try_from(params.playback.max_steps_per_advance)
            .unwrap_or(u32::MAX),
        startup_ramp_seconds: params.playback.startup_ramp_seconds,
        teleport_distance: params.playback.teleport_distance,
        transition_seconds: params.playback.transition_seconds,
        parallel_step: u32::from(params.parallel_step),
        ..dsnet_model_default_params()
    }
}

/// Reads and checks the caller's parameters (NULL: the defaults), following the growth rules of
/// `dsnet_model_params`: fields past the caller's `struct_size` take their defaults, and bytes past
/// this library's struct must be zero.
///
/// # Safety
/// A non-null `params` must point to a `dsnet_model_params` whose `struct_size` bytes are readable.
pub(crate) unsafe fn model_params(params: *const dsnet_model_params) -> CResult<ModelParams> {
    if params.is_null() {
        return Ok(ModelParams::default());
    }
    args::pointer("params", params)?;
    // Read the leading size alone first: a caller of another version has a struct of another size.
    // SAFETY: non-null and aligned (checked); every version's struct starts with this field.
    let struct_size = unsafe { std::ptr::addr_of!((*params).struct_size).read() };
    let ours = std::mem::size_of::<dsnet_model_params>();
    let sizes = format!(
        "from {PARAMS_MIN_SIZE} (the first version) to {ours} (this library's \
         sizeof(dsnet_model_params)); initialize params with dsnet_model_default_params()"
    );
    if !(PARAMS_MIN_SIZE..=PARAMS_MAX_SIZE).contains(&struct_size) {
        return Err(Failure::invalid(format!(
            "params.struct_size is {struct_size}: not a dsnet_model_params size (accepted: {sizes}, \
             or larger with the newer fields zero)"
        )));
    }
    // The caller's bytes, as many as it announced (at most PARAMS_MAX_SIZE).
    // SAFETY: non-null and aligned; the caller guarantees `struct_size` readable bytes.
    let bytes = unsafe { std::slice::from_raw_parts(params.cast::<u8>(), struct_size) };
    if let Some(extra) = bytes.get(ours..) {
        if let Some(at) = extra.iter().position(|&b| b != 0) {
            return Err(Failure::invalid(format!(
                "params.struct_size is {struct_size}, larger than this library's \
                 sizeof(dsnet_model_params) {ours}, and byte {} is not zero: the caller sets fields \
                 of a newer version this library does not know (it accepts {sizes})",
                ours + at
            )));
        }
    }
    // Our struct, with the fields the caller's struct holds wholly copied over the defaults.
    let mut p = dsnet_model_default_params();
    let n = struct_size.min(ours);
    {
        // SAFETY: `p` is a plain repr(C) struct of integers, floats and a raw pointer, every bit
        // pattern of which is valid (the pointer is only read through `args::input` below);
        // the slice covers its `ours` bytes and is dropped before `p` is read.
        let dst =
            unsafe { std::slice::from_raw_parts_mut(std::ptr::addr_of_mut!(p).cast::<u8>(), ours) };
        dst[..n].copy_from_slice(&bytes[..n]);
    }
    // A field cut by the caller's size takes its default, and so must be whole or absent: then
    // the fields past `n` still hold the defaults `p` started with.
    if let Some(cut) = PARAMS_FIELDS.iter().find(|f| f.start < n && n < f.end) {
        return Err(Failure::invalid(format!(
            "params.struct_size is {struct_size}: it ends inside field {} (bytes {}..{}); \
             accepted: {sizes}",
            cut.name, cut.start, cut.end
        )));
    }
    let isa = isa_from_code(p.isa)?;
    let pose_blend_shapes = storage_from_code("pose_blend_shapes", p.pose_blend_shapes)?;
    let dense_weights = storage_from_code("dense_weights", p.dense_weights)?;
    let decoder_compute = compute_from_code(p.decoder_compute)?;
    let threads = p.threads as usize;
    let parallel_step = match p.parallel_step {
        0 => false,
        1 => true,
        n => return Err(Failure::invalid(format!("params.parallel_step is {n}: expected 0 or 1"))),
    };
    let vertex_weights = if p.vertex_weights.is_null() && p.vertex_weights_len == 0 {
        None
    } else {
        // SAFETY: the caller guarantees `vertex_weights_len` readable values at `vertex_weights`.
        let w = unsafe {
            args::input("params.vertex_weights", p.vertex_weights, p.vertex_weights_len)
        }?;
        Some(Arc::from(w))
    };
    let playback = crate::model::PlaybackParams {
        max_steps_per_advance: match p.max_steps_per_advance {
            0 => crate::model::PlaybackParams::default().max_steps_per_advance,
            n => n as usize,
        },
        startup_ramp_seconds: p.startup_ramp_seconds,
        teleport_distance: p.teleport_distance,
        transition_seconds: p.transition_seconds,
        vertex_weights,
    };
    // `..Default::default()`: fields the C struct does not (yet) carry keep their defaults.
    #[allow(clippy::needless_update)]
    Ok(ModelParams {
        isa,
        pose_blend_shapes,
        dense_weights,
        decoder_compute,
        threads,
        parallel_step,
        playback,
        ..Default::default()
    })
}

/// Stores a new model handle in `*out_model`.
fn store_model(out_model: std::ptr::NonNull<*mut dsnet_model>, model: Model, params: ModelParams) {
    super::log::model_loaded(&model, &params);
    let handle = Box::into_raw(Box::new(dsnet_model::new(model, params)));
    // SAFETY: `out_model` was checked non-null and aligned by `args::out_pointer`, and the caller
    // guarantees it is writable.
    unsafe { out_model.as_ptr().write(handle) };
}

/// Loads a model from the body file at `body_path` (a `*.body.safetensors` file, see docs/FORMAT.md),
/// or the embedded demo body when `body_path` is NULL, without dynamics. `params` may be NULL for
/// the defaults.
///
/// On success stores a new handle in `*out_model` (release it with `dsnet_model_free()`); on failure
/// `*out_model` is not written. Errors: `DSNET_STATUS_IO` (unreadable file),
/// `DSNET_STATUS_MALFORMED_FILE` (the message names the tensor or key and the problem),
/// `DSNET_STATUS_INVALID_ARGUMENT` (bad params), `DSNET_STATUS_UNSUPPORTED` (kernel level).
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_load(
    body_path: *const c_char,
    params: *const dsnet_model_params,
    out_model: *mut *mut dsnet_model,
) -> dsnet_status {
    // SAFETY: forwarded from the caller.
    unsafe { dsnet_model_load_with_dynamics(body_path, std::ptr::null(), params, out_model) }
}

/// Loads a model from the body file at `body_path` (the embedded demo body when NULL) and the
/// dynamics file at `dynamics_path` (a `*.dsnet.safetensors` file; NULL: no dynamics). The
/// dynamics must be made for this body (vertex and joint counts, topology and rest-shape
/// fingerprints) and take feature input; a raw-input file is run with `dsnet_network_load()`.
///
/// Errors as `dsnet_model_load()`, plus `DSNET_STATUS_MISMATCH` (dynamics for another body, or
/// a raw-input file; the message says which).
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_load_with_dynamics(
    body_path: *const c_char,
    dynamics_path: *const c_char,
    params: *const dsnet_model_params,
    out_model: *mut *mut dsnet_model,
) -> dsnet_status {
    guard(|| {
        let out = args::out_pointer("out_model", out_model)?;
        // SAFETY: the caller passes NULL or NUL-terminated strings.
        let body = unsafe { args::path("body_path", body_path) }?;
        // SAFETY: as above.
        let dynamics = unsafe { args::path("dynamics_path", dynamics_path) }?;
        // SAFETY: the caller passes NULL or a readable dsnet_model_params.
        let params = unsafe { model_params(params) }?;
        let model = Model::load(body, dynamics, &params)?;
        store_model(out, model, params);
        Ok(())
    })
}

/// Loads the embedded demo body with the embedded demo dynamics named `dynamics`: `"demo"` (the
/// research code's architecture at full size, latent 8, trained on a soft-tissue simulation of
/// the demo body), `"demo-z8"` (the same architecture with generated weights) or `"demo-z100"`
/// (generated, latent 100); NULL gives the demo body without dynamics (as `dsnet_model_load(NULL, ...)`). Needs no
/// file. An unknown name is `DSNET_STATUS_INVALID_ARGUMENT`; a library built without the demo
/// (cargo feature `demo`) gives `DSNET_STATUS_UNSUPPORTED` here and wherever the demo body is
/// asked for (a NULL body path). Otherwise as `dsnet_model_load()`.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_load_demo(
    dynamics: *const c_char,
    params: *const dsnet_model_params,
    out_model: *mut *mut dsnet_model,
) -> dsnet_status {
    guard(|| {
        let out = args::out_pointer("out_model", out_model)?;
        // SAFETY: forwarded from the caller (NULL or a NUL-terminated name).
        let latent = unsafe { demo_latent(dynamics) }?;
        // SAFETY: the caller passes NULL or a readable dsnet_model_params.
        let params = unsafe { model_params(params) }?;
        let model = match latent {
            None => Model::load_body(None, &params)?,
            #[cfg(feature = "demo")]
            Some(latent) => Model::demo_with_dynamics(latent, &params)?,
        };
        store_model(out, model, params);
        Ok(())
    })
}

/// The demo dynamics a `dsnet_model_load_demo()` name asks for (`None` for NULL).
///
/// # Safety
/// A non-null `name` must be NUL-terminated.
#[cfg(feature = "demo")]
unsafe fn demo_latent(name: *const c_char) -> CResult<Option<DemoLatent>> {
    if name.is_null() {
        return Ok(None);
    }
    // SAFETY: a non-null `name` is NUL-terminated by the caller's contract.
    let name = unsafe { std::ffi::CStr::from_ptr(name) };
    let latent = name.to_str().ok().and_then(DemoLatent::from_name).ok_or_else(|| {
        Failure::invalid(format!(
            "dynamics {:?} is not a demo dynamics model (expected \"demo\", \"demo-z8\" or \"demo-z100\")",
            name.to_string_lossy()
        ))
    })?;
    Ok(Some(latent))
}

/// In a build without the demo, every `dsnet_model_load_demo()` call is
/// `DSNET_STATUS_UNSUPPORTED` ("built without the embedded demo").
///
/// # Safety
/// None needed: `name` is not read.
#[cfg(not(feature = "demo"))]
unsafe fn demo_latent(_name: *const c_char) -> CResult<Option<std::convert::Infallible>> {
    Err(crate::Error::Unsupported(crate::model::NO_DEMO.into()).into())
}

/// Loads a model from the `body_len` bytes of a body file at `body_bytes` (which must not be NULL;
/// the bytes are copied, the buffer may be released after the call). `params` may be NULL for the
/// defaults. Otherwise as `dsnet_model_load()`.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_load_from_memory(
    body_bytes: *const u8,
    body_len: usize,
    params: *const dsnet_model_params,
    out_model: *mut *mut dsnet_model,
) -> dsnet_status {
    guard(|| {
        let out = args::out_pointer("out_model", out_model)?;
        if body_bytes.is_null() {
            return Err(Failure::null("body_bytes"));
        }
        // SAFETY: the caller guarantees `body_len` readable bytes at the non-null `body_bytes`.
        let bytes = unsafe { args::input("body_bytes", body_bytes, body_len) }?;
        // SAFETY: the caller passes NULL or a readable dsnet_model_params.
        let params = unsafe { model_params(params) }?;
        let model = Model::from_body_bytes(bytes, &params)?;
        store_model(out, model, params);
        Ok(())
    })
}

/// Loads a model from file bytes in memory: the `body_len` bytes of a body file at `body_bytes`
/// (NULL with `body_len` 0: the embedded demo body) and the `dynamics_len` bytes of a dynamics file
/// at `dynamics_bytes` (NULL with `dynamics_len` 0: no dynamics). The bytes are copied; the buffers
/// may be released after the call. Otherwise as `dsnet_model_load_with_dynamics()`.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_load_with_dynamics_from_memory(
    body_bytes: *const u8,
    body_len: usize,
    dynamics_bytes: *const u8,
    dynamics_len: usize,
    params: *const dsnet_model_params,
    out_model: *mut *mut dsnet_model,
) -> dsnet_status {
    guard(|| {
        let out = args::out_pointer("out_model", out_model)?;
        // SAFETY: the caller guarantees `body_len` readable bytes at a non-null `body_bytes`.
        let body = unsafe { optional_bytes("body_bytes", body_bytes, body_len) }?;
        // SAFETY: as above, for the dynamics.
        let dynamics = unsafe { optional_bytes("dynamics_bytes", dynamics_bytes, dynamics_len) }?;
        // SAFETY: the caller passes NULL or a readable dsnet_model_params.
        let params = unsafe { model_params(params) }?;
        let model = Model::from_bytes(body, dynamics, &params)?;
        store_model(out, model, params);
        Ok(())
    })
}

/// `None` for (NULL, 0), the bytes otherwise; NULL with a length is an error.
///
/// # Safety
/// A non-null `ptr` must point to `len` readable bytes.
unsafe fn optional_bytes<'a>(what: &str, ptr: *const u8, len: usize) -> CResult<Option<&'a [u8]>> {
    if ptr.is_null() && len == 0 {
        return Ok(None);
    }
    // SAFETY: forwarded from the caller.
    unsafe { args::input(what, ptr, len) }.map(Some)
}

/// Releases a model handle. Characters made from it stay valid (they hold their own reference).
/// NULL is accepted and ignored. The handle must not be used afterwards.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_free(model: *mut dsnet_model) {
    guard_value((), || {
        if !model.is_null() {
            // SAFETY: a non-null `model` was made by Box::into_raw in `store_model` and, by the
            // caller's contract, is freed once.
            drop(unsafe { Box::from_raw(model) });
        }
    })
}

/// Runs a query on a model; `on_null` when `model` is NULL.
///
/// # Safety
/// `model` is NULL or a live model handle.
unsafe fn query<T: Copy>(
    model: *const dsnet_model,
    on_null: T,
    f: impl FnOnce(&dsnet_model) -> T,
) -> T {
    guard_value(on_null, || {
        // SAFETY: forwarded from the caller.
        match unsafe { args::handle("model", model) } {
            Ok(m) => f(m),
            Err(_) => on_null,
        }
    })
}

/// Number of vertices V of the model's body (0 if `model` is NULL).
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_num_vertices(model: *const dsnet_model) -> usize {
    // SAFETY: the caller passes NULL or a live model handle.
    unsafe { query(model, 0, |m| m.model.num_vertices()) }
}

/// Number of joints J of the model's body (0 if `model` is NULL). A pose has 3 J values.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_num_joints(model: *const dsnet_model) -> usize {
    // SAFETY: the caller passes NULL or a live model handle.
    unsafe { query(model, 0, |m| m.model.num_joints()) }
}

/// Number of shape coefficients a character takes (betas, then SMPL-X expression coefficients;
/// 0 if `model` is NULL).
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_num_betas(model: *const dsnet_model) -> usize {
    // SAFETY: the caller passes NULL or a live model handle.
    unsafe { query(model, 0, |m| m.model.num_betas()) }
}

/// Number of triangles F of the model's body (0 if `model` is NULL).
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_num_faces(model: *const dsnet_model) -> usize {
    // SAFETY: the caller passes NULL or a live model handle.
    unsafe { query(model, 0, |m| m.model.num_faces()) }
}

/// 1 if characters of the model get dynamic offsets (it was loaded with dynamics), else 0 (also
/// for NULL).
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_has_dynamics(model: *const dsnet_model) -> c_int {
    // SAFETY: the caller passes NULL or a live model handle.
    unsafe { query(model, 0, |m| c_int::from(m.model.has_dynamics())) }
}

/// Width of the dynamics model's input features per frame (`dsnet_character_features()`; 0
/// without dynamics or for NULL).
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_feature_width(model: *const dsnet_model) -> usize {
    // SAFETY: the caller passes NULL or a live model handle.
    unsafe { query(model, 0, |m| m.model.feature_width()) }
}

/// Width of the dynamics model's latent per frame (`dsnet_character_network_step()`; 0 without
/// dynamics or for NULL).
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_latent_width(model: *const dsnet_model) -> usize {
    // SAFETY: the caller passes NULL or a live model handle.
    unsafe { query(model, 0, |m| m.model.latent_width()) }
}

/// The frame rate (frames per second) the dynamics model was trained at, at which characters
/// should be stepped; 0 without dynamics or for NULL.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_frame_rate(model: *const dsnet_model) -> f64 {
    // SAFETY: the caller passes NULL or a live model handle.
    unsafe { query(model, 0.0, |m| m.model.dynamics().map_or(0.0, |d| d.frame_rate())) }
}

/// Copies the triangles, 3 F vertex indices (counter-clockwise), into `out_faces`, which holds
/// `out_len` values (at least 3 F).
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_faces(
    model: *const dsnet_model,
    out_faces: *mut u32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller passes NULL or a live model handle.
        let m = unsafe { args::handle("model", model) }?;
        let faces = m.model.faces();
        // SAFETY: the caller guarantees `out_len` writable values at `out_faces`.
        let out = unsafe { args::output("out_faces", out_faces, out_len, 3 * faces.len()) }?;
        for (o, f) in out.chunks_exact_mut(3).zip(faces) {
            o.copy_from_slice(f);
        }
        Ok(())
    })
}

/// Copies each joint's parent, J values (-1 for the root joint 0, otherwise less than the joint's
/// own index), into `out_parents`, which holds `out_len` values (at least J).
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_joint_parents(
    model: *const dsnet_model,
    out_parents: *mut i32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller passes NULL or a live model handle.
        let m = unsafe { args::handle("model", model) }?;
        let parents = &m.model.body().parents;
        // SAFETY: the caller guarantees `out_len` writable values at `out_parents`.
        let out = unsafe { args::output("out_parents", out_parents, out_len, parents.len()) }?;
        out.copy_from_slice(parents);
        Ok(())
    })
}

/// The name of joint `joint` (NUL-terminated, valid as long as the model), or NULL if `model` is
/// NULL or `joint >= J`.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_joint_name(
    model: *const dsnet_model,
    joint: usize,
) -> *const c_char {
    // SAFETY: the caller passes NULL or a live model handle.
    unsafe {
        query(model, std::ptr::null(), |m| {
            m.joint_names.get(joint).map_or(std::ptr::null(), |n| n.as_ptr())
        })
    }
}

/// The kernel level the model runs at, as a static NUL-terminated name: that of its `dsnet_isa`
/// value (`DSNET_ISA_SCALAR`: `"scalar"`, `_AVX2`: `"avx2"`, `_AVX512`: `"avx512"`, `_NEON`:
/// `"neon"`; `dsnet_model_get_params()` gives the value), or NULL if `model` is NULL.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_isa(model: *const dsnet_model) -> *const c_char {
    // SAFETY: the caller passes NULL or a live model handle.
    unsafe { query(model, std::ptr::null(), |m| m.model.kernels().isa().c_name().as_ptr()) }
}

/// The `dsnet_weight_storage` value of weights held as `w` (never `AS_STORED`).
fn held_as(w: &crate::kernels::Weights) -> dsnet_weight_storage {
    match w {
        crate::kernels::Weights::F32(_) => dsnet_weight_storage::F32,
        crate::kernels::Weights::F16(_) => dsnet_weight_storage::F16,
        crate::kernels::Weights::Bf16(_) => dsnet_weight_storage::Bf16,
        crate::kernels::Weights::I8(_) => dsnet_weight_storage::Int8,
    }
}

/// How the model holds its pose blend shapes in memory: `DSNET_WEIGHT_STORAGE_F32`, `_F16` or
/// `_BF16` (the file's dtype, or the one `params.pose_blend_shapes` asked for; never `_AS_STORED`).
/// `DSNET_WEIGHT_STORAGE_AS_STORED` for NULL.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_pose_blend_shapes_storage(
    model: *const dsnet_model,
) -> dsnet_weight_storage {
    // SAFETY: the caller passes NULL or a live model handle.
    unsafe { query(model, dsnet_weight_storage::AsStored, |m| held_as(&m.model.body().pose_dirs)) }
}

/// Threads a batch step of the model runs on: the calling thread plus the persistent workers
/// `params.threads` started (at least 1; 0 for NULL).
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_threads(model: *const dsnet_model) -> usize {
    // SAFETY: the caller passes NULL or a live model handle.
    unsafe { query(model, 0, |m| m.model.threads()) }
}

/// Copies the parameters `model` was loaded with into `*out_params`, whose `struct_size` the
/// caller sets first (as `dsnet_model_default_params()` does): the fields that fit in
/// `out_params->struct_size` bytes are written, `struct_size` itself is left as it is. `isa` is the
/// kernel level the model runs at (never `DSNET_ISA_AUTO`); the other fields are as requested at
/// load (`dsnet_model_pose_blend_shapes_storage()` tells what the weights are held as).
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_get_params(
    model: *const dsnet_model,
    out_params: *mut dsnet_model_params,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller passes NULL or a live model handle.
        let m = unsafe { args::handle("model", model) }?;
        args::pointer("out_params", out_params.cast_const())?;
        // SAFETY: non-null and aligned (checked); every version's struct starts with this field.
        let size = unsafe { std::ptr::addr_of!((*out_params).struct_size).read() };
        if size < PARAMS_MIN_SIZE {
            return Err(Failure::invalid(format!(
                "out_params->struct_size is {size}, less than {PARAMS_MIN_SIZE} (the first \
                 version's size); set it with dsnet_model_default_params()"
            )));
        }
        let mut p = c_params(&m.params);
        p.isa = isa_code(Some(m.model.kernels().isa())) as c_int;
        // Whole fields only, after struct_size: a partly covered field is left alone.
        let n = PARAMS_FIELDS.iter().map(|f| f.end).filter(|&end| end <= size).max().unwrap_or(0);
        let start = std::mem::size_of::<usize>();
        if n > start {
            // SAFETY: `p` is a local repr(C) struct of at least `n` bytes (`n` is the end of one
            // of its fields); the caller guarantees
            // `size >= n` writable bytes at `out_params`; the two do not overlap.
            unsafe {
                std::ptr::copy_nonoverlapping(
                    std::ptr::addr_of!(p).cast::<u8>().add(start),
                    out_params.cast::<u8>().add(start),
                    n - start,
                )
            };
        }
        Ok(())
    })
}

#[cfg(all(test, not(feature = "demo")))]
mod no_demo_tests {
    use super::*;

    /// A build without the demo answers the demo load with `DSNET_STATUS_UNSUPPORTED`
    /// (`cargo test --no-default-features --lib` runs this).
    #[test]
    fn the_demo_load_is_unsupported_without_the_demo() {
        let mut out = std::ptr::null_mut();
        // SAFETY: a NULL name and params, a valid out pointer.
        let status = unsafe { dsnet_model_load_demo(std::ptr::null(), std::ptr::null(), &mut out) };
        assert_eq!(status, dsnet_status::Unsupported);
        assert!(out.is_null());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_field_table_covers_the_params_struct() {
        let mut end = std::mem::size_of::<usize>();
        for f in &PARAMS_FIELDS {
            assert_eq!(f.start, end, "field {} does not follow the one before", f.name);
            end = f.end;
        }
        assert_eq!(end, std::mem::size_of::<dsnet_model_params>(), "fields missing from the table");
        // The first version's size covers isa and its padding, which became reserved0.
        assert_eq!(PARAMS_FIELDS[1].end, PARAMS_MIN_SIZE);
    }
}
