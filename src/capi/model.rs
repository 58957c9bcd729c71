//! The model handle: a loaded body (and later its dynamics), immutable and shared between threads.

use std::ffi::{c_char, c_int, CStr, CString};
use std::sync::Arc;

use super::args;
use super::dsnet_status;
use super::status::{guard, guard_value, CResult, Failure};
use crate::dynamics::demo::DemoLatent;
use crate::kernels::Isa;
use crate::model::{Model, ModelParams};

/// A loaded model: a body model (and, later, its dynamics). Immutable after loading, so one model
/// may be used from any number of threads at once, and shared by any number of characters.
///
/// Made by `dsnet_model_load()` or `dsnet_model_load_from_memory()`, released by
/// `dsnet_model_free()`. Each character holds its own reference to its model, so a model may be
/// freed while characters made from it live: it is released with the last of them.
pub struct dsnet_model {
    pub(crate) model: Arc<Model>,
    /// NUL-terminated joint names, for `dsnet_model_joint_name()`.
    joint_names: Vec<CString>,
}

// The C API promises that a model is shareable between threads.
const _: () = {
    const fn shareable<T: Send + Sync>() {}
    shareable::<dsnet_model>()
};

impl dsnet_model {
    /// A handle of `model`.
    pub(crate) fn new(model: Model) -> dsnet_model {
        let joint_names = model
            .body()
            .joint_names
            .iter()
            .map(|n| CString::new(n.replace('\0', "?")).unwrap_or_default())
            .collect();
        dsnet_model { model: Arc::new(model), joint_names }
    }
}

/// Kernel instruction-set levels, for `dsnet_model_params.isa`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum dsnet_isa {
    /// The level the environment variable `DSNET_ISA` names (`scalar`, `avx2`, `avx512`, `neon`),
    /// else the best level the CPU supports (the default).
    Auto = 0,
    /// Portable scalar code, the reference all other levels are tested against.
    Scalar = 1,
    /// x86-64 AVX2 + FMA.
    Avx2 = 2,
    /// x86-64 AVX-512F.
    Avx512 = 3,
    /// aarch64 NEON.
    Neon = 4,
}

/// Options for loading a model. Get the defaults from `dsnet_model_default_params()`, then change
/// fields: the struct may grow in later versions (new fields at the end), and `struct_size` tells the
/// library which version the caller was compiled against.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct dsnet_model_params {
    /// `sizeof(dsnet_model_params)`, as set by `dsnet_model_default_params()`; any other value is
    /// `DSNET_STATUS_INVALID_ARGUMENT`.
    pub struct_size: usize,
    /// The kernel level, a `dsnet_isa` value (`DSNET_ISA_AUTO` by default). A level this build or
    /// CPU does not offer is `DSNET_STATUS_UNSUPPORTED` at load.
    pub isa: c_int,
}

/// The default model parameters, with `struct_size` set.
#[no_mangle]
pub extern "C" fn dsnet_model_default_params() -> dsnet_model_params {
    let defaults = dsnet_model_params {
        struct_size: std::mem::size_of::<dsnet_model_params>(),
        isa: dsnet_isa::Auto as c_int,
    };
    guard_value(defaults, || defaults)
}

/// Reads and checks the caller's parameters (NULL: the defaults).
///
/// # Safety
/// A non-null `params` must point to a `dsnet_model_params` whose `struct_size` bytes are readable.
pub(crate) unsafe fn model_params(params: *const dsnet_model_params) -> CResult<ModelParams> {
    if params.is_null() {
        return Ok(ModelParams::default());
    }
    args::pointer("params", params)?;
    // Read the leading size alone first: a caller of another version may have a struct of another size.
    // SAFETY: non-null and aligned (checked); the caller guarantees the struct's first field is readable.
    let struct_size = unsafe { std::ptr::addr_of!((*params).struct_size).read() };
    let expected = std::mem::size_of::<dsnet_model_params>();
    if struct_size != expected {
        return Err(Failure::invalid(format!(
            "params.struct_size is {struct_size}, expected {expected} (sizeof(dsnet_model_params) of \
             this library; initialize params with dsnet_model_default_params())"
        )));
    }
    // SAFETY: as above, and the caller's struct has this library's size, so all of it is readable.
    let p = unsafe { params.read() };
    let isa = match p.isa {
        0 => None,
        1 => Some(Isa::Scalar),
        2 => Some(Isa::Avx2),
        3 => Some(Isa::Avx512),
        4 => Some(Isa::Neon),
        other => {
            return Err(Failure::invalid(format!("params.isa is {other}, not a dsnet_isa value")))
        }
    };
    Ok(ModelParams { isa, ..Default::default() })
}

/// Stores a new model handle in `*out_model`.
fn store_model(out_model: std::ptr::NonNull<*mut dsnet_model>, model: Model) {
    let handle = Box::into_raw(Box::new(dsnet_model::new(model)));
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
        store_model(out, model);
        Ok(())
    })
}

/// Loads the embedded demo body with the embedded demo dynamics named `dynamics`: `"demo"` (or
/// `"demo-z8"`, latent 8, the research code's architecture at full size) or `"demo-z100"` (latent
/// 100); NULL gives the demo body without dynamics (as `dsnet_model_load(NULL, ...)`). Needs no
/// file. An unknown name is `DSNET_STATUS_INVALID_ARGUMENT`. Otherwise as `dsnet_model_load()`.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_load_demo(
    dynamics: *const c_char,
    params: *const dsnet_model_params,
    out_model: *mut *mut dsnet_model,
) -> dsnet_status {
    guard(|| {
        let out = args::out_pointer("out_model", out_model)?;
        let latent = if dynamics.is_null() {
            None
        } else {
            // SAFETY: a non-null `dynamics` is NUL-terminated by the caller's contract.
            let name = unsafe { CStr::from_ptr(dynamics) };
            let name = name.to_str().ok().and_then(DemoLatent::from_name).ok_or_else(|| {
                Failure::invalid(format!(
                    "dynamics {:?} is not a demo dynamics model (expected \"demo\", \"demo-z8\" or \"demo-z100\")",
                    name.to_string_lossy()
                ))
            })?;
            Some(name)
        };
        // SAFETY: the caller passes NULL or a readable dsnet_model_params.
        let params = unsafe { model_params(params) }?;
        let model = match latent {
            None => Model::load_body(None, &params)?,
            Some(latent) => {
                let bytes = crate::dynamics::demo::demo_dynamics_bytes(latent);
                Model::from_bytes(None, Some(&bytes), &params)?
            }
        };
        store_model(out, model);
        Ok(())
    })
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
        store_model(out, model);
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
        store_model(out, model);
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

/// The name of `isa`'s level, for messages.
fn isa_name(isa: Isa) -> &'static CStr {
    match isa {
        Isa::Scalar => c"scalar",
        Isa::Avx2 => c"avx2",
        Isa::Avx512 => c"avx512",
        Isa::Neon => c"neon",
    }
}

/// The kernel level the model runs at, as a static NUL-terminated name (`"scalar"`, `"avx2"`,
/// `"avx512"`, `"neon"`), or NULL if `model` is NULL.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_isa(model: *const dsnet_model) -> *const c_char {
    // SAFETY: the caller passes NULL or a live model handle.
    unsafe { query(model, std::ptr::null(), |m| isa_name(m.model.kernels().isa()).as_ptr()) }
}
