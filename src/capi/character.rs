//! The character handle: one body's streaming state, stepped frame by frame.

use std::sync::Arc;

use super::args;
use super::dsnet_status;
use super::handle::{self, opaque_handle, with_mut, with_ref, Handle};
use super::model::dsnet_model;
use super::status::{guard, guard_value, Failure};
use crate::character::Character;

/// One character: a shape, the outputs of its last step and (with dynamics) its frame history.
/// Use a character from one thread at a time (it may move between threads); different characters
/// may be stepped concurrently, also when they share a model.
///
/// Made by `dsnet_character_new()` or `dsnet_character_clone()`, released by
/// `dsnet_character_free()`. It holds its own reference to its model.
pub struct dsnet_character(Handle<Character>);
opaque_handle!(dsnet_character(Character), "character");

/// Makes a character of `model` with the shape coefficients `betas[0..num_betas]`, at most
/// `dsnet_model_num_betas()` of them; missing ones are zero (`betas` may be NULL when `num_betas` is
/// 0). Until its first step the character is in the rest pose (zero pose, zero translation).
///
/// On success stores a new handle in `*out_character` (release it with `dsnet_character_free()`);
/// on failure `*out_character` is not written. Errors: `DSNET_STATUS_WRONG_LENGTH` (too many betas),
/// `DSNET_STATUS_NON_FINITE`, `DSNET_STATUS_NULL_POINTER`.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_new(
    model: *const dsnet_model,
    betas: *const f32,
    num_betas: usize,
    out_character: *mut *mut dsnet_character,
) -> dsnet_status {
    guard(|| {
        let out = args::out_pointer("out_character", out_character)?;
        // SAFETY: the caller passes NULL or a live model handle.
        let model = unsafe { args::handle("model", model) }?;
        // SAFETY: the caller guarantees `num_betas` readable values at `betas`.
        let betas = unsafe { args::input("betas", betas, num_betas) }?;
        let character = Character::new(Arc::clone(&model.model), betas)?;
        handle::store(out, character);
        Ok(())
    })
}

/// Makes an independent copy of `character` (shape, last outputs and streaming state), e.g. to
/// warm one character up and start many from it. Stores the new handle in `*out_character` on
/// success.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_clone(
    character: *const dsnet_character,
    out_character: *mut *mut dsnet_character,
) -> dsnet_status {
    guard(|| {
        let out = args::out_pointer("out_character", out_character)?;
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        let copy = unsafe { with_ref(character, |c| Ok(c.clone())) }?;
        handle::store(out, copy);
        Ok(())
    })
}

/// Releases a character handle. NULL is accepted and ignored. The handle must not be used afterwards.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_free(character: *mut dsnet_character) {
    guard_value((), || {
        // SAFETY: NULL or a handle made by `handle::store`, freed once (the caller's contract).
        unsafe { handle::free(character) }
    })
}

/// Sets new shape coefficients `betas[0..num_betas]` (at most `dsnet_model_num_betas()`, missing
/// ones zero; each within +-1e3, else `DSNET_STATUS_INVALID_ARGUMENT`). The getters keep describing the last step until the next step. On failure the
/// character is unchanged.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_set_betas(
    character: *mut dsnet_character,
    betas: *const f32,
    num_betas: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller guarantees `num_betas` readable values at `betas`.
        let betas = unsafe { args::input("betas", betas, num_betas) }?;
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe { with_mut(character, |c| Ok(c.set_betas(betas)?)) }
    })
}

/// Poses the character for one frame. `pose` holds `pose_len` = 3 J values, the axis-angle
/// rotation of each joint (root first, radians, each within +-1e4); `transl` points to 3 values,
/// the global translation (metres, each within +-1e6). Values beyond those ranges are
/// `DSNET_STATUS_INVALID_ARGUMENT`; every accepted input gives finite outputs.
///
/// Copies the posed vertices (3 V values, translation included) into `out_vertices`, which holds
/// `out_len` values; `out_vertices` may be NULL with `out_len` 0 to skip the copy and read the
/// outputs with the getters instead. Buffers must not overlap.
///
/// Everything is checked before anything changes: on failure (`DSNET_STATUS_WRONG_LENGTH`,
/// `DSNET_STATUS_NON_FINITE`, `DSNET_STATUS_BUFFER_TOO_SMALL`, `DSNET_STATUS_NULL_POINTER`) the
/// character and `out_vertices` are unchanged.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_step(
    character: *mut dsnet_character,
    pose: *const f32,
    pose_len: usize,
    transl: *const f32,
    out_vertices: *mut f32,
    out_len: usize,
) -> dsnet_status {
    // SAFETY: forwarded from the caller.
    unsafe {
        frame_call(character, pose, pose_len, transl, out_vertices, out_len, |c, pose, transl| {
            c.step(pose, transl)
        })
    }
}

/// One frame call on a character (`dsnet_character_step()`, `_advance()`, `_teleport()`):
/// checks `pose` (`pose_len` values), `transl` (3 values), the optional output buffer
/// (`out_vertices` NULL with `out_len` 0 skips the copy) and their overlaps, runs `frame` and
/// copies the vertices it returns.
///
/// # Safety
/// The caller of the C function guarantees the pointers and lengths, as documented there.
pub(super) unsafe fn frame_call(
    character: *mut dsnet_character,
    pose: *const f32,
    pose_len: usize,
    transl: *const f32,
    out_vertices: *mut f32,
    out_len: usize,
    frame: impl for<'c> FnOnce(&'c mut Character, &[f32], &[f32]) -> crate::Result<&'c [f32]>,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller guarantees `pose_len` readable values at `pose`.
        let pose = unsafe { args::input("pose", pose, pose_len) }?;
        if transl.is_null() {
            return Err(Failure::null("transl"));
        }
        // SAFETY: the caller guarantees 3 readable values at the non-null `transl`.
        let transl = unsafe { args::input("transl", transl, 3) }?;
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe {
            with_mut(character, |c| {
                let needed =
                    if out_vertices.is_null() && out_len == 0 { 0 } else { c.vertices().len() };
                args::check_disjoint(
                    "pose",
                    pose.as_ptr(),
                    pose.len(),
                    "out_vertices",
                    out_vertices,
                    needed,
                )?;
                args::check_disjoint(
                    "transl",
                    transl.as_ptr(),
                    3,
                    "out_vertices",
                    out_vertices,
                    needed,
                )?;
                // SAFETY: the caller guarantees `out_len` writable values at `out_vertices`, and it
                // overlaps no input (checked).
                let out = args::output("out_vertices", out_vertices, out_len, needed)?;
                let vertices = frame(c, pose, transl)?;
                if needed > 0 {
                    out.copy_from_slice(vertices);
                }
                Ok(())
            })
        }
    })
}

/// Copies one output of the last step into the caller's buffer.
///
/// # Safety
/// As `with_character_ref`; a non-null `out` must point to `out_len` writable values.
unsafe fn copy_output(
    character: *const dsnet_character,
    what: &str,
    out: *mut f32,
    out_len: usize,
    get: impl FnOnce(&Character) -> &[f32],
) -> dsnet_status {
    guard(|| {
        // SAFETY: forwarded from the caller.
        unsafe {
            with_ref(character, |c| {
                let values = get(c);
                // SAFETY: forwarded from the caller.
                let out = args::output(what, out, out_len, values.len())?;
                out.copy_from_slice(values);
                Ok(())
            })
        }
    })
}

/// Copies the posed vertices of the last step (3 V values, translation included) into
/// `out_vertices`, which holds `out_len` values.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_get_vertices(
    character: *const dsnet_character,
    out_vertices: *mut f32,
    out_len: usize,
) -> dsnet_status {
    // SAFETY: the caller passes a live handle (or NULL) and a writable buffer (or NULL).
    unsafe { copy_output(character, "out_vertices", out_vertices, out_len, |c| c.vertices()) }
}

/// Copies the posed joints of the last step (3 J values, translation included) into `out_joints`,
/// which holds `out_len` values.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_get_joints(
    character: *const dsnet_character,
    out_joints: *mut f32,
    out_len: usize,
) -> dsnet_status {
    // SAFETY: the caller passes a live handle (or NULL) and a writable buffer (or NULL).
    unsafe { copy_output(character, "out_joints", out_joints, out_len, |c| c.joints()) }
}

/// Copies the rest-pose offsets of the last step (3 V values) into `out_offsets`, which holds
/// `out_len` values: the pose corrective blend shapes (plus, with dynamics, the dynamic offsets),
/// i.e. the posed rest shape minus the shaped template. For engines that apply only deltas.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_get_rest_offsets(
    character: *const dsnet_character,
    out_offsets: *mut f32,
    out_len: usize,
) -> dsnet_status {
    // SAFETY: the caller passes a live handle (or NULL) and a writable buffer (or NULL).
    unsafe { copy_output(character, "out_offsets", out_offsets, out_len, |c| c.rest_offsets()) }
}

/// Copies the shaped template of the current betas (3 V values, rest pose, no offsets) into
/// `out_template`, which holds `out_len` values. Shaped template plus rest offsets, transformed by
/// the skinning transforms and blended by the skinning weights, gives the posed vertices.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_get_shaped_template(
    character: *const dsnet_character,
    out_template: *mut f32,
    out_len: usize,
) -> dsnet_status {
    // SAFETY: the caller passes a live handle (or NULL) and a writable buffer (or NULL).
    unsafe {
        copy_output(character, "out_template", out_template, out_len, |c| c.shaped_template())
    }
}

/// Copies the rest-pose joints of the current betas (3 J values, the joint regressor applied to the
/// shaped template; no translation) into `out_joints`, which holds `out_len` values. The skinning
/// transform of joint j maps rest joint j to posed joint j.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_get_rest_joints(
    character: *const dsnet_character,
    out_joints: *mut f32,
    out_len: usize,
) -> dsnet_status {
    // SAFETY: the caller passes a live handle (or NULL) and a writable buffer (or NULL).
    unsafe { copy_output(character, "out_joints", out_joints, out_len, |c| c.rest_joints()) }
}

/// Copies the per-joint skinning transforms of the last step (16 J values: one row-major 4x4
/// matrix per joint, mapping rest-pose points to posed points, translation included; what a GPU
/// skinning shader needs) into `out_transforms`, which holds `out_len` values.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_get_skinning_transforms(
    character: *const dsnet_character,
    out_transforms: *mut f32,
    out_len: usize,
) -> dsnet_status {
    // SAFETY: the caller passes a live handle (or NULL) and a writable buffer (or NULL).
    unsafe {
        copy_output(character, "out_transforms", out_transforms, out_len, |c| {
            c.skinning_transforms()
        })
    }
}

/// Copies the area-weighted unit vertex normals of the last step's vertices (3 V values) into
/// `out_normals`, which holds `out_len` values. Computed on the first request after a step (and
/// cached until the next step), hence the non-const character.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_get_normals(
    character: *mut dsnet_character,
    out_normals: *mut f32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe {
            with_mut(character, |c| {
                let needed = c.vertices().len();
                // SAFETY: the caller guarantees `out_len` writable values at `out_normals`.
                let out = args::output("out_normals", out_normals, out_len, needed)?;
                out.copy_from_slice(c.normals());
                Ok(())
            })
        }
    })
}

/// Copies the dynamic offsets of the last step (3 V values, rest pose; zero without dynamics and
/// in start-up frames) into `out_offsets`, which holds `out_len` values. They are part of the
/// rest offsets (`dsnet_character_get_rest_offsets()`).
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_get_dynamic_offsets(
    character: *const dsnet_character,
    out_offsets: *mut f32,
    out_len: usize,
) -> dsnet_status {
    // SAFETY: the caller passes a live handle (or NULL) and a writable buffer (or NULL).
    unsafe { copy_output(character, "out_offsets", out_offsets, out_len, |c| c.dynamic_offsets()) }
}

/// Copies the latent of the last dynamics step (`dsnet_model_latent_width()` values; none
/// without dynamics) into `out_latent`, which holds `out_len` values.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_get_latent(
    character: *const dsnet_character,
    out_latent: *mut f32,
    out_len: usize,
) -> dsnet_status {
    // SAFETY: the caller passes a live handle (or NULL) and a writable buffer (or NULL).
    unsafe { copy_output(character, "out_latent", out_latent, out_len, |c| c.latent()) }
}

/// Size in bytes of the character's state blob (`dsnet_character_save_state()`); the same for
/// every character of a model. 0 if `character` is NULL.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_state_size(character: *const dsnet_character) -> usize {
    guard_value(0, || {
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe { handle::query(character, 0, |c| c.state_size()) }
    })
}

/// Saves the character's whole streaming state (betas, frame counter, frame history, recurrent
/// state, latent, last pose and offsets) as a versioned byte blob (docs/FORMAT.md section 3) into
/// `out_blob`, which holds `out_len` bytes (at least `dsnet_character_state_size()`). Stores the
/// number of bytes written in `*out_written` unless it is NULL.
///
/// `dsnet_character_restore_state()` on any character of the same model, at any kernel level,
/// makes it continue exactly as this one: to rewind, or to warm one character and copy it.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_save_state(
    character: *const dsnet_character,
    out_blob: *mut u8,
    out_len: usize,
    out_written: *mut usize,
) -> dsnet_status {
    guard(|| {
        if !out_written.is_null() {
            args::pointer("out_written", out_written.cast_const())?;
        }
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        let written = unsafe {
            with_ref(character, |c| {
                let size = c.state_size();
                // SAFETY: the caller guarantees `out_len` writable bytes at `out_blob`.
                let out = args::output("out_blob", out_blob, out_len, size)?;
                Ok(c.save_state_into(out)?)
            })
        }?;
        if !out_written.is_null() {
            // SAFETY: checked non-null and aligned above; writable by the caller's contract.
            unsafe { out_written.write(written) };
        }
        Ok(())
    })
}

/// Restores a state blob saved by `dsnet_character_save_state()` from a character of the same
/// model (`blob_len` bytes at `blob`). Everything is checked before the character changes: a
/// truncated or garbled blob is `DSNET_STATUS_MALFORMED_FILE`, an unknown blob version
/// `DSNET_STATUS_UNSUPPORTED`, a blob of another model `DSNET_STATUS_MISMATCH`; the character is
/// then unchanged.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_restore_state(
    character: *mut dsnet_character,
    blob: *const u8,
    blob_len: usize,
) -> dsnet_status {
    guard(|| {
        if blob.is_null() {
            return Err(Failure::null("blob"));
        }
        // SAFETY: the caller guarantees `blob_len` readable bytes at the non-null `blob`.
        let blob = unsafe { args::input("blob", blob, blob_len) }?;
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe { with_mut(character, |c| Ok(c.restore_state(blob)?)) }
    })
}

/// Stage call, no state change: the input features of the character's newest frame
/// (`dsnet_model_feature_width()` values) into `out_features`, which holds `out_len` values. Fails
/// (`DSNET_STATUS_INVALID_ARGUMENT`) without dynamics or while the frame history is still
/// incomplete under the model's start-up policy.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_features(
    character: *const dsnet_character,
    out_features: *mut f32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe {
            with_ref(character, |c| {
                let needed = c.model().feature_width();
                // SAFETY: the caller guarantees `out_len` writable values at `out_features`.
                let out = args::output("out_features", out_features, out_len, needed)?;
                Ok(c.features(out)?)
            })
        }
    })
}

/// Stage call that advances the recurrent state: runs the network alone on `features`
/// (`features_len` = `dsnet_model_feature_width()` values, before normalization) and writes the
/// latent (`dsnet_model_latent_width()` values) into `out_latent`, which holds `out_len` values.
/// The frame history, frame counter and body outputs are not touched.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_network_step(
    character: *mut dsnet_character,
    features: *const f32,
    features_len: usize,
    out_latent: *mut f32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller guarantees `features_len` readable values at `features`.
        let x = unsafe { args::input("features", features, features_len) }?;
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe {
            with_mut(character, |c| {
                args::check_len("features", x.len(), c.model().feature_width())?;
                let needed = c.model().latent_width();
                args::check_disjoint(
                    "features",
                    x.as_ptr(),
                    x.len(),
                    "out_latent",
                    out_latent,
                    needed,
                )?;
                // SAFETY: the caller guarantees `out_len` writable values at `out_latent`, and
                // it overlaps no input (checked).
                let out = args::output("out_latent", out_latent, out_len, needed)?;
                Ok(c.network_step(x, out)?)
            })
        }
    })
}

/// Stage call, no state change: the decoder alone on `latent` (`latent_len` =
/// `dsnet_model_latent_width()` values), denormalized into the dynamic offsets (3 V values, rest
/// pose) in `out_offsets`, which holds `out_len` values.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_decode(
    character: *mut dsnet_character,
    latent: *const f32,
    latent_len: usize,
    out_offsets: *mut f32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller guarantees `latent_len` readable values at `latent`.
        let z = unsafe { args::input("latent", latent, latent_len) }?;
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe {
            with_mut(character, |c| {
                let needed = c.vertices().len();
                args::check_disjoint(
                    "latent",
                    z.as_ptr(),
                    z.len(),
                    "out_offsets",
                    out_offsets,
                    needed,
                )?;
                // SAFETY: the caller guarantees `out_len` writable values at `out_offsets`, and
                // it overlaps no input (checked).
                let out = args::output("out_offsets", out_offsets, out_len, needed)?;
                Ok(c.decode(z, out)?)
            })
        }
    })
}

/// Stage call: the body alone with given dynamic offsets (`offsets_len` = 3 V values, rest pose)
/// for `pose` (3 J values) and `transl` (3 values); works without dynamics too. Sets the outputs
/// (read them with the getters) and copies the posed vertices into `out_vertices` as
/// `dsnet_character_step()` does (NULL with `out_len` 0 skips the copy), but neither the frame
/// history, the recurrent state nor the frame counter changes.
#[no_mangle]
#[allow(clippy::too_many_arguments)] // a C signature: each buffer is (pointer, length)
pub unsafe extern "C" fn dsnet_character_pose_with_offsets(
    character: *mut dsnet_character,
    pose: *const f32,
    pose_len: usize,
    transl: *const f32,
    offsets: *const f32,
    offsets_len: usize,
    out_vertices: *mut f32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller guarantees `pose_len` readable values at `pose`.
        let pose = unsafe { args::input("pose", pose, pose_len) }?;
        if transl.is_null() {
            return Err(Failure::null("transl"));
        }
        // SAFETY: the caller guarantees 3 readable values at the non-null `transl`.
        let transl = unsafe { args::input("transl", transl, 3) }?;
        // SAFETY: the caller guarantees `offsets_len` readable values at `offsets`.
        let offsets = unsafe { args::input("offsets", offsets, offsets_len) }?;
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe {
            with_mut(character, |c| {
                args::check_len("offsets", offsets.len(), c.vertices().len())?;
                let needed =
                    if out_vertices.is_null() && out_len == 0 { 0 } else { c.vertices().len() };
                for (what, input) in [("pose", pose), ("transl", transl), ("offsets", offsets)] {
                    args::check_disjoint(
                        what,
                        input.as_ptr(),
                        input.len(),
                        "out_vertices",
                        out_vertices,
                        needed,
                    )?;
                }
                // SAFETY: the caller guarantees `out_len` writable values at `out_vertices`, and
                // it overlaps no input (checked).
                let out = args::output("out_vertices", out_vertices, out_len, needed)?;
                let vertices = c.pose_with_offsets(pose, transl, offsets)?;
                if needed > 0 {
                    out.copy_from_slice(vertices);
                }
                Ok(())
            })
        }
    })
}

/// Forgets the streaming history: the next step is frame 0 again (with dynamics: the start-up
/// policy applies again and the recurrent state is zero). Betas and the outputs of the last step
/// are kept.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_reset(character: *mut dsnet_character) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe {
            with_mut(character, |c| {
                c.reset();
                Ok(())
            })
        }
    })
}

/// Number of steps since the character was made or last reset (0 if `character` is NULL).
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_frame_index(character: *const dsnet_character) -> u64 {
    guard_value(0, || {
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe { handle::query(character, 0, |c| c.frame_index()) }
    })
}

#[cfg(all(test, feature = "demo"))]
mod tests {
    use super::*;
    use crate::capi::status::CResult;
    use crate::model::Model;

    #[test]
    fn a_panic_inside_a_call_makes_the_character_unusable() {
        let model = Arc::new(Model::demo());
        let mut handle = dsnet_character(Handle::new(Character::new(model, &[]).unwrap()));
        let ptr: *mut dsnet_character = &mut handle;
        // SAFETY: `ptr` is a live handle used by this thread only.
        let status = guard(|| unsafe { with_mut(ptr, |_| -> CResult<()> { panic!("inside") }) });
        assert_eq!(status, dsnet_status::Panic);
        // SAFETY: as above.
        let status = unsafe { dsnet_character_reset(ptr) };
        assert_eq!(status, dsnet_status::Panic);
        // SAFETY: dsnet_last_error returns a NUL-terminated string.
        let message = unsafe { std::ffi::CStr::from_ptr(crate::capi::dsnet_last_error()) };
        assert!(message.to_str().unwrap().starts_with("character is unusable"));
        let mut out = [0.0f32; 72];
        // SAFETY: as above, `out` with its length.
        let status = unsafe { dsnet_character_get_joints(ptr, out.as_mut_ptr(), 72) };
        assert_eq!(status, dsnet_status::Panic);
    }
}
