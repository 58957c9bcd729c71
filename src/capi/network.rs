//! The network handle: a dynamics file run on given input vectors, one frame at a time, with its
//! recurrent state carried (for raw-input files, which fit no body).

use std::ffi::c_char;

use super::args;
use super::dsnet_status;
use super::handle::{self, opaque_handle, with_mut, with_ref, Handle};
use super::model::{dsnet_model_params, model_params};
use super::status::{guard, guard_value, Failure};
use crate::runner::NetworkRunner;

/// A dynamics file's network (and decoder, if any) with its recurrent state: the caller supplies
/// each frame's input vector. For raw-input files (a trained sequence network checked on its own);
/// any dynamics file may be run this way on its network input.
///
/// Per-stream state, like a character: use it from one thread at a time (it may move between
/// threads). Made by `dsnet_network_load()`, `dsnet_network_load_from_memory()` or
/// `dsnet_network_clone()`, released by `dsnet_network_free()`.
pub struct dsnet_network(Handle<NetworkRunner>);
opaque_handle!(dsnet_network(NetworkRunner), "network");

/// Loads the dynamics file at `path` (`*.dsnet.safetensors`) as a network with a zero state.
/// `params` may be NULL for the defaults. On success stores a new handle in `*out_network`;
/// on failure it is not written. Errors: `DSNET_STATUS_IO`, `DSNET_STATUS_MALFORMED_FILE`
/// (the message names the problem), `DSNET_STATUS_INVALID_ARGUMENT`, `DSNET_STATUS_UNSUPPORTED`.
#[no_mangle]
pub unsafe extern "C" fn dsnet_network_load(
    path: *const c_char,
    params: *const dsnet_model_params,
    out_network: *mut *mut dsnet_network,
) -> dsnet_status {
    guard(|| {
        let out = args::out_pointer("out_network", out_network)?;
        // SAFETY: the caller passes NULL or a NUL-terminated string.
        let path = unsafe { args::path("path", path) }?.ok_or_else(|| Failure::null("path"))?;
        // SAFETY: the caller passes NULL or a readable dsnet_model_params.
        let params = unsafe { model_params(params) }?;
        handle::store(out, NetworkRunner::load(path, &params)?);
        Ok(())
    })
}

/// Loads a network from the `len` bytes of a dynamics file at `bytes` (not NULL; copied, the
/// buffer may be released after the call). Otherwise as `dsnet_network_load()`.
#[no_mangle]
pub unsafe extern "C" fn dsnet_network_load_from_memory(
    bytes: *const u8,
    len: usize,
    params: *const dsnet_model_params,
    out_network: *mut *mut dsnet_network,
) -> dsnet_status {
    guard(|| {
        let out = args::out_pointer("out_network", out_network)?;
        if bytes.is_null() {
            return Err(Failure::null("bytes"));
        }
        // SAFETY: the caller guarantees `len` readable bytes at the non-null `bytes`.
        let bytes = unsafe { args::input("bytes", bytes, len) }?;
        // SAFETY: the caller passes NULL or a readable dsnet_model_params.
        let params = unsafe { model_params(params) }?;
        handle::store(out, NetworkRunner::from_bytes(bytes, &params)?);
        Ok(())
    })
}

/// Makes an independent copy of `network`, its recurrent state included. Stores the new handle
/// in `*out_network` on success.
#[no_mangle]
pub unsafe extern "C" fn dsnet_network_clone(
    network: *const dsnet_network,
    out_network: *mut *mut dsnet_network,
) -> dsnet_status {
    guard(|| {
        let out = args::out_pointer("out_network", out_network)?;
        // SAFETY: the caller passes NULL or a live network handle used by no other thread now.
        let copy = unsafe { with_ref(network, |n| Ok(n.clone())) }?;
        handle::store(out, copy);
        Ok(())
    })
}

/// Releases a network handle. NULL is accepted and ignored.
#[no_mangle]
pub unsafe extern "C" fn dsnet_network_free(network: *mut dsnet_network) {
    guard_value((), || {
        // SAFETY: NULL or a handle made by `handle::store`, freed once (the caller's contract).
        unsafe { handle::free(network) }
    })
}

/// Width of one frame's input vector (0 if `network` is NULL).
#[no_mangle]
pub unsafe extern "C" fn dsnet_network_input_width(network: *const dsnet_network) -> usize {
    // SAFETY: the caller passes NULL or a live network handle.
    guard_value(0, || unsafe { handle::query(network, 0, |n| n.input_width()) })
}

/// Width of one frame's output vector, after the decoder and denormalization if the file has them
/// (0 if `network` is NULL).
#[no_mangle]
pub unsafe extern "C" fn dsnet_network_output_width(network: *const dsnet_network) -> usize {
    // SAFETY: the caller passes NULL or a live network handle.
    guard_value(0, || unsafe { handle::query(network, 0, |n| n.output_width()) })
}

/// 1 if the file declares raw input (the caller supplies each frame's vector), 0 if it declares
/// feature blocks (it can also drive characters) or `network` is NULL.
#[no_mangle]
pub unsafe extern "C" fn dsnet_network_is_raw(network: *const dsnet_network) -> std::ffi::c_int {
    // SAFETY: the caller passes NULL or a live network handle.
    guard_value(0, || unsafe { handle::query(network, 0, |n| std::ffi::c_int::from(n.is_raw())) })
}

/// Width of the latent, the network's output before the decoder (equal to the output width for a
/// file without decoder; 0 if `network` is NULL).
#[no_mangle]
pub unsafe extern "C" fn dsnet_network_latent_width(network: *const dsnet_network) -> usize {
    // SAFETY: the caller passes NULL or a live network handle.
    guard_value(0, || unsafe { handle::query(network, 0, |n| n.dynamics().latent_width()) })
}

/// Runs one frame: `input` holds `input_len` = `dsnet_network_input_width()` values; the output
/// (`dsnet_network_output_width()` values) is written to `out_output`, which holds `out_len`
/// values. Advances the recurrent state. On failure (`DSNET_STATUS_WRONG_LENGTH`,
/// `DSNET_STATUS_NON_FINITE`, `DSNET_STATUS_BUFFER_TOO_SMALL`, ...) nothing changes.
#[no_mangle]
pub unsafe extern "C" fn dsnet_network_step(
    network: *mut dsnet_network,
    input: *const f32,
    input_len: usize,
    out_output: *mut f32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller guarantees `input_len` readable values at `input`.
        let x = unsafe { args::input("input", input, input_len) }?;
        // SAFETY: the caller passes NULL or a live network handle used by no other thread now.
        unsafe {
            with_mut(network, |n| {
                args::check_len("input", x.len(), n.input_width())?;
                let needed = n.output_width();
                args::check_disjoint(
                    "input",
                    x.as_ptr(),
                    x.len(),
                    "out_output",
                    out_output,
                    needed,
                )?;
                // SAFETY: the caller guarantees `out_len` writable values at `out_output`, and it
                // overlaps no input (checked).
                let y = args::output("out_output", out_output, out_len, needed)?;
                Ok(n.step(x, y)?)
            })
        }
    })
}

/// Runs `num_frames` frames in order, continuing from the current state (call
/// `dsnet_network_reset()` first for a new sequence): `inputs` holds `inputs_len` =
/// `num_frames * dsnet_network_input_width()` values, frame after frame; the outputs
/// (`num_frames * dsnet_network_output_width()` values) are written to `out_outputs`, which holds
/// `out_len` values. Every input is checked before the first frame runs; on failure nothing
/// changes.
#[no_mangle]
pub unsafe extern "C" fn dsnet_network_run(
    network: *mut dsnet_network,
    inputs: *const f32,
    inputs_len: usize,
    num_frames: usize,
    out_outputs: *mut f32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller guarantees `inputs_len` readable values at `inputs`.
        let xs = unsafe { args::input("inputs", inputs, inputs_len) }?;
        // SAFETY: the caller passes NULL or a live network handle used by no other thread now.
        unsafe {
            with_mut(network, |n| {
                let (wi, wo) = (n.input_width(), n.output_width());
                let expected = num_frames
                    .checked_mul(wi)
                    .ok_or_else(|| Failure::invalid("num_frames is too large"))?;
                if xs.len() != expected {
                    return Err(crate::Error::Length {
                        what: format!("inputs ({num_frames} frames of {wi})"),
                        expected,
                        got: xs.len(),
                    }
                    .into());
                }
                let needed = num_frames
                    .checked_mul(wo)
                    .ok_or_else(|| Failure::invalid("num_frames is too large"))?;
                args::check_disjoint(
                    "inputs",
                    xs.as_ptr(),
                    xs.len(),
                    "out_outputs",
                    out_outputs,
                    needed,
                )?;
                // SAFETY: the caller guarantees `out_len` writable values at `out_outputs`, and
                // it overlaps no input (checked).
                let ys = args::output("out_outputs", out_outputs, out_len, needed)?;
                n.run(xs, ys)?;
                Ok(())
            })
        }
    })
}

/// Copies the latent of the last frame (the network's output before the decoder) into
/// `out_latent`, which holds `out_len` values.
#[no_mangle]
pub unsafe extern "C" fn dsnet_network_get_latent(
    network: *const dsnet_network,
    out_latent: *mut f32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller passes NULL or a live network handle used by no other thread now.
        unsafe {
            with_ref(network, |n| {
                let latent = n.latent();
                // SAFETY: the caller guarantees `out_len` writable values at `out_latent`.
                let out = args::output("out_latent", out_latent, out_len, latent.len())?;
                out.copy_from_slice(latent);
                Ok(())
            })
        }
    })
}

/// Clears the recurrent state: the next step starts a new sequence.
#[no_mangle]
pub unsafe extern "C" fn dsnet_network_reset(network: *mut dsnet_network) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller passes NULL or a live network handle used by no other thread now.
        unsafe {
            with_mut(network, |n| {
                n.reset();
                Ok(())
            })
        }
    })
}
