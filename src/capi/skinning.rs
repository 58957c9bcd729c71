//! The model's skinning weights for skinning outside the library (a GPU shader): the influence
//! count, a padded fixed-width form and the sparse (CSR) form. With a character's rest shape and
//! skinning transforms they reproduce `dsnet_character_step()` (docs/C_API.md, "GPU skinning").

use super::args;
use super::dsnet_status;
use super::model::dsnet_model;
use super::status::{guard, guard_value, CResult, Failure};

/// Runs a count query on a model: 0 when `model` is NULL (or misaligned) or on a panic.
///
/// # Safety
/// `model` is NULL or a live model handle.
unsafe fn count(model: *const dsnet_model, f: impl FnOnce(&dsnet_model) -> usize) -> usize {
    guard_value(0, || {
        // SAFETY: forwarded from the caller.
        match unsafe { args::handle("model", model) } {
            Ok(m) => f(m),
            Err(_) => 0,
        }
    })
}

/// The largest number of skinning influences (stored non-zero weights) of any vertex of the
/// model's body, the `influences` at which `dsnet_model_get_skinning_weights()` keeps every
/// weight (at most 4 for the demo body); 0 if `model` is NULL.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_max_influences(model: *const dsnet_model) -> usize {
    // SAFETY: the caller passes NULL or a live model handle.
    unsafe { count(model, |m| m.model.body().max_influences()) }
}

/// Number of stored skinning weights of the model's body, over all vertices (the length of the
/// joints and weights of `dsnet_model_get_skinning_weights_sparse()`); 0 if `model` is NULL.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_num_skinning_weights(model: *const dsnet_model) -> usize {
    // SAFETY: the caller passes NULL or a live model handle.
    unsafe { count(model, |m| m.model.body().skinning.nnz()) }
}

/// Copies the skinning weights as `influences` (joint, weight) pairs per vertex, a GPU vertex
/// attribute layout: `out_joints` and `out_weights` each get V `influences` values, vertex by
/// vertex (vertex v's pairs at `v * influences ..`), and hold `joints_len` and `weights_len`
/// values. Joints are `uint32_t` joint indices (less than J): the type of the faces and of the
/// sparse form, with no limit on J; narrow them to 16 or 8 bits for a vertex format if J allows.
///
/// A vertex with fewer than `influences` weights gets them as the body stores them, then
/// padding pairs (joint 0, weight 0). With `influences` at least `dsnet_model_max_influences()`
/// every weight is kept and the weights skin exactly as `dsnet_character_step()` does. With
/// fewer, each vertex with more weights keeps its `influences` largest (ties: the lower joint
/// index), in the stored order, renormalized to sum to 1: an approximation that drops the
/// smallest influences, for a shader of fixed width (glTF's 4).
///
/// Errors: `influences` 0 (`DSNET_STATUS_INVALID_ARGUMENT`), a NULL `model` or buffer, a buffer of
/// fewer than V `influences` values (`DSNET_STATUS_BUFFER_TOO_SMALL`), overlapping buffers; on
/// failure neither buffer is written.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_get_skinning_weights(
    model: *const dsnet_model,
    influences: usize,
    out_joints: *mut u32,
    joints_len: usize,
    out_weights: *mut f32,
    weights_len: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller passes NULL or a live model handle.
        let m = unsafe { args::handle("model", model) }?;
        let body = m.model.body();
        if influences == 0 {
            return Err(Failure::invalid(format!(
                "influences is 0: at least 1 (joint, weight) pair per vertex (all of them: \
                 dsnet_model_max_influences() = {})",
                body.max_influences()
            )));
        }
        let v = body.num_vertices();
        let needed = v.checked_mul(influences).ok_or_else(|| {
            Failure::invalid(format!("influences {influences} is too large ({v} vertices)"))
        })?;
        non_null("out_joints", out_joints)?;
        non_null("out_weights", out_weights)?;
        // Over the values that would be written (a buffer too small is reported just below).
        let (nj, nw) = (joints_len.min(needed), weights_len.min(needed));
        args::check_disjoint("out_joints", out_joints, nj, "out_weights", out_weights, nw)?;
        // SAFETY: the caller guarantees `joints_len` writable values at `out_joints`.
        let joints = unsafe { args::output("out_joints", out_joints, joints_len, needed) }?;
        // SAFETY: as above for `out_weights`; the two do not overlap (checked).
        let weights = unsafe { args::output("out_weights", out_weights, weights_len, needed) }?;
        Ok(body.padded_skinning_weights(influences, joints, weights)?)
    })
}

/// Copies the skinning weights in the sparse (CSR) form the body stores and the step uses: the
/// weights of vertex v are entries `out_indptr[v] .. out_indptr[v + 1]` of `out_joints` (joint
/// indices, less than J) and `out_weights`, summing to 1. `out_indptr` gets V + 1 values, from 0
/// to N = `dsnet_model_num_skinning_weights()`, and holds `indptr_len`; `out_joints` and
/// `out_weights` get N values each and hold `joints_len` and `weights_len`.
///
/// Errors: a NULL `model` or buffer, a buffer too small (`DSNET_STATUS_BUFFER_TOO_SMALL`, the
/// message gives the values needed), overlapping buffers; on failure no buffer is written.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_get_skinning_weights_sparse(
    model: *const dsnet_model,
    out_indptr: *mut u32,
    indptr_len: usize,
    out_joints: *mut u32,
    joints_len: usize,
    out_weights: *mut f32,
    weights_len: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller passes NULL or a live model handle.
        let m = unsafe { args::handle("model", model) }?;
        let s = &m.model.body().skinning;
        let (rows, n) = (s.indptr.len(), s.nnz());
        non_null("out_indptr", out_indptr)?;
        non_null("out_joints", out_joints)?;
        non_null("out_weights", out_weights)?;
        // Over the values that would be written (a buffer too small is reported just below).
        let (ni, nj, nw) = (indptr_len.min(rows), joints_len.min(n), weights_len.min(n));
        disjoint3(out_indptr, ni, out_joints, nj, out_weights, nw)?;
        // SAFETY: the caller guarantees `indptr_len` writable values at `out_indptr`.
        let indptr = unsafe { args::output("out_indptr", out_indptr, indptr_len, rows) }?;
        // SAFETY: the caller guarantees `joints_len` writable values at `out_joints`; the
        // buffers do not overlap (checked).
        let joints = unsafe { args::output("out_joints", out_joints, joints_len, n) }?;
        // SAFETY: as above for `out_weights`.
        let weights = unsafe { args::output("out_weights", out_weights, weights_len, n) }?;
        indptr.copy_from_slice(&s.indptr);
        joints.copy_from_slice(&s.indices);
        weights.copy_from_slice(&s.values);
        Ok(())
    })
}

/// Fails with `DSNET_STATUS_NULL_POINTER` naming `what` if `ptr` is NULL (checked before the
/// buffers are compared for overlap, so that two NULLs are reported as NULL).
fn non_null<T>(what: &str, ptr: *mut T) -> CResult<()> {
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    Ok(())
}

/// Fails if any two of the sparse form's three output buffers overlap.
fn disjoint3(
    indptr: *const u32,
    ni: usize,
    joints: *const u32,
    nj: usize,
    weights: *const f32,
    nw: usize,
) -> CResult<()> {
    args::check_disjoint("out_indptr", indptr, ni, "out_joints", joints, nj)?;
    args::check_disjoint("out_indptr", indptr, ni, "out_weights", weights, nw)?;
    args::check_disjoint("out_joints", joints, nj, "out_weights", weights, nw)
}
