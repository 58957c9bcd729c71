//! The bake handle: a whole motion stepped through one character in chunks of frames, decoding
//! and posing the frames of a chunk in parallel on the model's threads.

use std::sync::Arc;

use super::args;
use super::dsnet_status;
use super::handle::{self, opaque_handle, with_mut, with_ref, Handle};
use super::model::dsnet_model;
use super::status::{guard, guard_value};
use crate::bake::Bake;

/// A bake: one character stepped through chunks of frames by `dsnet_bake_run()`, each frame
/// bit-identical to `dsnet_character_step()` on a character made with the same betas. Only the
/// features and the recurrent network run in frame order; the decoder and the SMPL forward pass
/// of a chunk's frames run in parallel on the model's `params.threads`. Use a bake from one
/// thread at a time.
///
/// Made by `dsnet_bake_new()`, released by `dsnet_bake_free()`. It holds its own reference to
/// its model.
pub struct dsnet_bake(Handle<Bake>);
opaque_handle!(dsnet_bake(Bake), "bake");

/// Makes a bake of a new character of `model` with the shape coefficients `betas[0..num_betas]`
/// (as `dsnet_character_new()`), for chunks of up to `max_frames` frames (at least 1), every
/// dynamic offset multiplied by `gain` (f32, `offset * gain`; 1 leaves them as they are). All
/// buffers are allocated here (per frame of a chunk: the network output; per thread: a posed
/// body and decoder buffers): `dsnet_bake_run()` allocates nothing.
///
/// Stores the new handle in `*out_bake` on success. Errors: `DSNET_STATUS_INVALID_ARGUMENT` (a
/// non-finite gain, `max_frames` 0), those of `dsnet_character_new()`.
#[no_mangle]
pub unsafe extern "C" fn dsnet_bake_new(
    model: *const dsnet_model,
    betas: *const f32,
    num_betas: usize,
    gain: f32,
    max_frames: usize,
    out_bake: *mut *mut dsnet_bake,
) -> dsnet_status {
    guard(|| {
        let out = args::out_pointer("out_bake", out_bake)?;
        // SAFETY: the caller passes NULL or a live model handle.
        let model = unsafe { args::handle("model", model) }?;
        // SAFETY: the caller guarantees `num_betas` readable values at `betas`.
        let betas = unsafe { args::input("betas", betas, num_betas) }?;
        let bake = Bake::new(Arc::clone(&model.model), betas, gain, max_frames)?;
        handle::store(out, bake);
        Ok(())
    })
}

/// Releases a bake handle. NULL is accepted and ignored.
#[no_mangle]
pub unsafe extern "C" fn dsnet_bake_free(bake: *mut dsnet_bake) {
    guard_value((), || {
        // SAFETY: NULL or a handle made by `handle::store`, freed once (the caller's contract).
        unsafe { handle::free(bake) }
    })
}

/// Steps `frames` frames (at most the bake's `max_frames`): frame f has the pose
/// `poses[f * 3J .. (f + 1) * 3J]` (`poses_len` = frames * 3 J) and the translation
/// `transls[3f .. 3f + 3]` (`transls_len` = frames * 3), with the ranges of
/// `dsnet_character_step()`. Writes the posed vertices of every frame (frames * 3 V values) to
/// `out_vertices`, the dynamic offsets times the gain (rest pose, frames * 3 V) to `out_offsets`
/// and, unless `out_joints` is NULL with `joints_len` 0, the posed joints (frames * 3 J) to
/// `out_joints`. Buffers must not overlap.
///
/// Afterwards the bake's character is in the state of having stepped these frames
/// (`dsnet_bake_save_state()`). Every length and every frame is checked first: on failure
/// (`DSNET_STATUS_WRONG_LENGTH`, `DSNET_STATUS_NON_FINITE` and `DSNET_STATUS_INVALID_ARGUMENT`
/// naming the frame, `DSNET_STATUS_BUFFER_TOO_SMALL`, `DSNET_STATUS_NULL_POINTER`) nothing has
/// changed.
#[no_mangle]
pub unsafe extern "C" fn dsnet_bake_run(
    bake: *mut dsnet_bake,
    poses: *const f32,
    poses_len: usize,
    transls: *const f32,
    transls_len: usize,
    frames: usize,
    out_vertices: *mut f32,
    vertices_len: usize,
    out_offsets: *mut f32,
    offsets_len: usize,
    out_joints: *mut f32,
    joints_len: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller guarantees `poses_len` readable values at `poses`.
        let poses = unsafe { args::input("poses", poses, poses_len) }?;
        // SAFETY: the caller guarantees `transls_len` readable values at `transls`.
        let transls = unsafe { args::input("transls", transls, transls_len) }?;
        // SAFETY: the caller passes NULL or a live bake handle used by no other thread now.
        unsafe {
            with_mut(bake, |b| {
                let m = b.character().model();
                let (v, j) = (frames * 3 * m.num_vertices(), frames * 3 * m.num_joints());
                args::check_len("poses_len", poses_len, frames * 3 * m.num_joints())?;
                args::check_len("transls_len", transls_len, frames * 3)?;
                let want_joints = !(out_joints.is_null() && joints_len == 0);
                let jn = if want_joints { j } else { 0 };
                let outs: [(&str, *const f32, usize); 3] = [
                    ("out_vertices", out_vertices.cast_const(), v),
                    ("out_offsets", out_offsets.cast_const(), v),
                    ("out_joints", out_joints.cast_const(), jn),
                ];
                for (i, &(name, ptr, len)) in outs.iter().enumerate() {
                    args::check_disjoint("poses", poses.as_ptr(), poses.len(), name, ptr, len)?;
                    args::check_disjoint(
                        "transls",
                        transls.as_ptr(),
                        transls.len(),
                        name,
                        ptr,
                        len,
                    )?;
                    for &(other, optr, olen) in &outs[i + 1..] {
                        args::check_disjoint(name, ptr, len, other, optr, olen)?;
                    }
                }
                // SAFETY: the caller guarantees the writable buffers; they overlap nothing (checked).
                let verts = args::output("out_vertices", out_vertices, vertices_len, v)?;
                // SAFETY: as above.
                let offs = args::output("out_offsets", out_offsets, offsets_len, v)?;
                // SAFETY: as above.
                let joints = args::output("out_joints", out_joints, joints_len, jn)?;
                let joints = if want_joints { Some(joints) } else { None };
                Ok(b.run(poses, transls, frames, verts, offs, joints)?)
            })
        }
    })
}

/// Size in bytes of the bake character's state blob (as `dsnet_character_state_size()`); 0 if
/// `bake` is NULL.
#[no_mangle]
pub unsafe extern "C" fn dsnet_bake_state_size(bake: *const dsnet_bake) -> usize {
    guard_value(0, || {
        // SAFETY: the caller passes NULL or a live bake handle used by no other thread now.
        unsafe { handle::query(bake, 0, |b| b.character().state_size()) }
    })
}

/// Saves the state of the bake's character (having stepped every frame baked so far) as a state
/// blob (docs/FORMAT.md section 3) into `out_blob` (`out_len` bytes, at least
/// `dsnet_bake_state_size()`); `dsnet_character_restore_state()` continues from it. Stores the
/// number of bytes written in `*out_written` unless it is NULL.
#[no_mangle]
pub unsafe extern "C" fn dsnet_bake_save_state(
    bake: *const dsnet_bake,
    out_blob: *mut u8,
    out_len: usize,
    out_written: *mut usize,
) -> dsnet_status {
    guard(|| {
        if !out_written.is_null() {
            args::pointer("out_written", out_written.cast_const())?;
        }
        // SAFETY: the caller passes NULL or a live bake handle used by no other thread now.
        let written = unsafe {
            with_ref(bake, |b| {
                let c = b.character();
                // SAFETY: the caller guarantees `out_len` writable bytes at `out_blob`.
                let out = args::output("out_blob", out_blob, out_len, c.state_size())?;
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
