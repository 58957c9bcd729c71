//! The game loop on a character: advancing by engine time, teleports, gain, vertex weights and
//! the level of detail (the Rust side: `crate::character::Character::advance` and its
//! controls), and the pose interpolation they use.

use super::args;
use super::character::{dsnet_character, frame_call};
use super::dsnet_status;
use super::handle::{self, with_mut};
use super::status::{guard, guard_value, Failure};

/// Advances `character` by `dt_seconds` of engine time to `pose` (`pose_len` = 3 J values) and
/// `transl` (3 values), at any frame rate: the model runs at its own rate
/// (`dsnet_model_frame_rate()`) as many times as the accumulated time allows, at most
/// `dsnet_model_params.max_steps_per_advance` per call (older excess time is dropped), each
/// model frame fed the pose of its instant (per joint, a shortest-arc slerp from the previous
/// call's pose, `dsnet_pose_interpolate()`; the translation linearly). The output is the body
/// at `pose` with the dynamic offsets interpolated between the last two model frames by the time
/// left over, so it lags the input by less than one model frame (no extrapolation).
///
/// The first call after `dsnet_character_new()`, `dsnet_character_reset()` or a teleport runs
/// one model frame at `pose` and starts the clock (`dt_seconds` is checked, not used). A
/// translation change of more than `dsnet_model_params.teleport_distance` per model frame is a
/// teleport (`dsnet_character_teleport()`). With `dt_seconds == 1 / dsnet_model_frame_rate()`
/// on every call, the results equal `dsnet_character_step()`'s bit for bit. Without dynamics it
/// just poses the body. Outputs, buffers and errors as `dsnet_character_step()`; `dt_seconds`
/// must be finite and > 0 (else `DSNET_STATUS_INVALID_ARGUMENT`). On failure nothing changes.
///
/// Thread safety: as `dsnet_character_step()` (one thread at a time per character). Allocates
/// nothing.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_advance(
    character: *mut dsnet_character,
    pose: *const f32,
    pose_len: usize,
    transl: *const f32,
    dt_seconds: f64,
    out_vertices: *mut f32,
    out_len: usize,
) -> dsnet_status {
    // SAFETY: forwarded from the caller.
    unsafe {
        frame_call(character, pose, pose_len, transl, out_vertices, out_len, |c, pose, transl| {
            c.advance(pose, transl, dt_seconds)
        })
    }
}

/// Restarts the dynamics of `character` at `pose` (`pose_len` = 3 J values) and `transl`, as if
/// it had just been made there (frame history, recurrent state, start-up ramp, clock; betas,
/// gain, decode interval and vertex weights stay), and runs its first model frame: a respawn or
/// a cut without a velocity spike. Read the outputs with the getters. On failure nothing
/// changes. Thread safety and allocation: as `dsnet_character_step()`.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_teleport(
    character: *mut dsnet_character,
    pose: *const f32,
    pose_len: usize,
    transl: *const f32,
) -> dsnet_status {
    // SAFETY: forwarded from the caller (no output buffer).
    unsafe {
        frame_call(character, pose, pose_len, transl, std::ptr::null_mut(), 0, |c, pose, transl| {
            c.teleport(pose, transl)
        })
    }
}

/// Sets the dynamics gain of `character`: 0 = plain SMPL, 1 = the model (the default), above 1
/// exaggerates, at most 10. A change moves linearly over `dsnet_model_params.transition_seconds`
/// of model frames (no pop); before the first dynamic frame it applies at once. A gain outside
/// 0..=10 or NaN is `DSNET_STATUS_INVALID_ARGUMENT` and changes nothing. Allocates nothing.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_set_gain(
    character: *mut dsnet_character,
    gain: f32,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe { with_mut(character, |c| Ok(c.set_gain(gain)?)) }
    })
}

/// The gain set on `character` (the target of a transition; 1 by default; 0 if `character` is
/// NULL).
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_gain(character: *const dsnet_character) -> f32 {
    guard_value(0.0, || {
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe { handle::query(character, 0.0, |c| c.gain_target()) }
    })
}

/// Sets per-vertex weights (`weights_len` = V values, each 0..=1) multiplying the dynamic
/// offsets of `character` from its next model frame on (e.g. 0 on the face and hands to keep
/// them still); `weights` NULL with `weights_len` 0 goes back to the model's
/// (`dsnet_model_params.vertex_weights`, else none). The weights are copied (this call
/// allocates; frames do not). On failure (a wrong length, a value outside 0..=1 naming its
/// index) nothing changes.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_set_vertex_weights(
    character: *mut dsnet_character,
    weights: *const f32,
    weights_len: usize,
) -> dsnet_status {
    guard(|| {
        let weights = if weights.is_null() && weights_len == 0 {
            None
        } else {
            // SAFETY: the caller guarantees `weights_len` readable values at `weights`.
            Some(unsafe { args::input("weights", weights, weights_len) }?)
        };
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe { with_mut(character, |c| Ok(c.set_vertex_weights(weights)?)) }
    })
}

/// Level of detail: the decoder of `character` runs every `interval`-th model frame (1..=64; 1,
/// the default, every frame); the network still steps every frame (its state stays exact) and
/// the frames between show the last two decodes interpolated (lagging up to `interval - 1`
/// model frames). The next model frame decodes. No effect on a model without a decoder. Out of
/// range: `DSNET_STATUS_INVALID_ARGUMENT`, nothing changes. Allocates nothing.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_set_decode_interval(
    character: *mut dsnet_character,
    interval: u32,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe { with_mut(character, |c| Ok(c.set_decode_interval(interval)?)) }
    })
}

/// The decode interval of `character` (1 by default; 0 if `character` is NULL).
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_decode_interval(character: *const dsnet_character) -> u32 {
    guard_value(0, || {
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe { handle::query(character, 0, |c| c.decode_interval()) }
    })
}

/// Switches the dynamic offsets of `character` off (`enabled` 0: they fade out over
/// `dsnet_model_params.transition_seconds`, then the decoder is skipped: the cheapest level of
/// detail, the network keeps stepping) or on again (non-zero: they fade back in, no restart).
/// Allocates nothing.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_set_dynamics_enabled(
    character: *mut dsnet_character,
    enabled: i32,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe {
            with_mut(character, |c| {
                c.set_dynamics_enabled(enabled != 0);
                Ok(())
            })
        }
    })
}

/// Seconds of engine time `dsnet_character_advance()` has accumulated since the last model
/// frame of `character` (less than one model frame; 0 if `character` is NULL).
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_time_since_model_frame(
    character: *const dsnet_character,
) -> f64 {
    guard_value(0.0, || {
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe { handle::query(character, 0.0, |c| c.time_since_model_frame()) }
    })
}

/// Interpolates two poses `a` and `b` (`len` values each, J axis-angle triples) at `t` in 0..=1
/// into `out` (`out_len` >= `len`): per joint, a quaternion slerp on the shortest arc in double
/// precision (a normalized lerp within about 1.8 degrees), rounded to float; `t` 0 gives `a`
/// and 1 gives `b` exactly. The axis-angle written keeps the inputs' convention: principal
/// (`|r| <= pi`) when both inputs are, else of `(theta + 2 pi n) axis` the vector nearest the
/// lerp of `a` and `b`, so a sequence written continuously past pi stays continuous. The
/// resampling `dsnet_character_advance()` uses, for resampling motions the same way. `len` must be a multiple of 3 and the values finite; `out` must not
/// overlap the inputs. Any thread; allocates nothing.
#[no_mangle]
pub unsafe extern "C" fn dsnet_pose_interpolate(
    a: *const f32,
    b: *const f32,
    len: usize,
    t: f64,
    out: *mut f32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        if !len.is_multiple_of(3) {
            return Err(Failure::invalid(format!(
                "dsnet_pose_interpolate(): len is {len}, not a multiple of 3 (axis-angle triples)"
            )));
        }
        if !(0.0..=1.0).contains(&t) {
            return Err(Failure::invalid(format!(
                "dsnet_pose_interpolate(): t is {t}, expected 0..=1"
            )));
        }
        // SAFETY: the caller guarantees `len` readable values at `a` and at `b`.
        let (a, b) = unsafe { (args::input("a", a, len)?, args::input("b", b, len)?) };
        crate::error::check_finite("a", a)?;
        crate::error::check_finite("b", b)?;
        args::check_disjoint("a", a.as_ptr(), len, "out", out, len)?;
        args::check_disjoint("b", b.as_ptr(), len, "out", out, len)?;
        // SAFETY: the caller guarantees `out_len` writable values at `out`, disjoint (checked).
        let out = unsafe { args::output("out", out, out_len, len) }?;
        crate::body::rotation::interpolate_pose(a, b, t, &mut out[..len]);
        Ok(())
    })
}
