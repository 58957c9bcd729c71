//! The batch handle: many characters of one model stepped together ([`crate::batch::Batch`]),
//! with a status per character.

use std::ffi::{c_char, CString};
use std::fmt::Write as _;
use std::sync::Arc;

use super::args;
use super::character::dsnet_character;
use super::dsnet_status;
use super::handle::{self, opaque_handle, with_mut, Handle, Opaque};
use super::model::dsnet_model;
use super::status::{guard, guard_value, CResult, Failure};
use crate::batch::Batch;
use crate::character::Character;
use crate::Error;

/// Buffers and prepared weights to step many characters of one model by one frame each with
/// `dsnet_batch_step()`: the matrix-vector products of single steps become matrix-matrix
/// products that read the weights once per batch, split over the model's `params.threads`.
/// Use a batch from one thread at a time; several batches of one model may step at once.
///
/// Made by `dsnet_batch_new()`, released by `dsnet_batch_free()`. It holds its own reference to
/// its model.
pub struct dsnet_batch(Handle<BatchState>);
opaque_handle!(dsnet_batch(BatchState), "batch");

/// What a batch handle holds.
pub(crate) struct BatchState {
    batch: Batch,
    /// The characters of the current step (reused, so a step allocates nothing once warm).
    slots: Vec<Slot>,
    /// Per character of the last step: why it was refused (`None`: stepped).
    errors: Vec<Option<Error>>,
    /// Per character of the last step: its message, for `dsnet_batch_error()`.
    messages: Vec<Option<CString>>,
    /// The refusals of the last step, for its message (reused).
    summary: String,
}

/// A character of a batch step: a live handle that `dsnet_batch_step()` has checked and marked
/// busy for the duration of the step, and that appears once in the step.
struct Slot(*mut dsnet_character);

// SAFETY: a `Slot` is only dereferenced during a step, for a handle that is in the step once
// (checked) and marked busy, so no other code touches it; `dsnet_character` is `Send`.
unsafe impl Send for Slot {}

impl AsMut<Character> for Slot {
    fn as_mut(&mut self) -> &mut Character {
        // SAFETY: see `Slot`: live, aligned (checked), and exclusively this slot's during the step.
        unsafe { (*self.0).handle().value_mut() }
    }
}

/// Makes a batch for stepping characters of `model`, with buffers for `capacity` characters (a
/// step with more grows them once, allocating). Stores the new handle in `*out_batch` on success.
#[no_mangle]
pub unsafe extern "C" fn dsnet_batch_new(
    model: *const dsnet_model,
    capacity: usize,
    out_batch: *mut *mut dsnet_batch,
) -> dsnet_status {
    guard(|| {
        let out = args::out_pointer("out_batch", out_batch)?;
        // SAFETY: the caller passes NULL or a live model handle.
        let model = unsafe { args::handle("model", model) }?;
        if capacity > isize::MAX as usize / 4 {
            return Err(Failure::invalid(format!("capacity {capacity} is too large")));
        }
        let batch = BatchState {
            batch: Batch::new(Arc::clone(&model.model), capacity),
            slots: Vec::with_capacity(capacity),
            errors: Vec::with_capacity(capacity),
            messages: Vec::with_capacity(capacity),
            summary: String::new(),
        };
        handle::store(out, batch);
        Ok(())
    })
}

/// Releases a batch handle (not the characters). NULL is accepted and ignored.
#[no_mangle]
pub unsafe extern "C" fn dsnet_batch_free(batch: *mut dsnet_batch) {
    guard_value((), || {
        // SAFETY: NULL or a handle made by `handle::store`, freed once (the caller's contract).
        unsafe { handle::free(batch) }
    })
}

/// Checks the character handles of a step and claims them (busy) for it; on failure none is
/// left claimed. Allocates nothing unless it fails (the messages name `characters[i]`).
///
/// # Safety
/// Each non-null pointer of `characters` is a live character handle.
unsafe fn mark_busy(characters: &[*mut dsnet_character]) -> CResult<Marked<'_>> {
    for (i, &c) in characters.iter().enumerate() {
        // SAFETY: forwarded from the caller.
        let handle = unsafe { args::element_handle("characters", i, c.cast_const()) }?;
        if handle.handle().is_poisoned() {
            return Err(handle::poisoned(&format!("characters[{i}]")));
        }
    }
    for (i, &c) in characters.iter().enumerate() {
        // SAFETY: checked live and aligned above (a shared reference: the claim decides who
        // reaches the value).
        let handle = unsafe { (*c).handle() };
        if let Err(e) = handle.enter("") {
            for &d in &characters[..i] {
                // SAFETY: as above; claimed by this loop.
                unsafe { (*d).handle().leave() };
            }
            let name = format!("characters[{i}]");
            return Err(match characters[..i].iter().position(|&d| d == c) {
                // Claimed by this loop, so it is a repeated handle.
                Some(first) => Failure::invalid(format!(
                    "{name} is characters[{first}] again: a character can be stepped once per \
                     batch step"
                )),
                None if e.status == dsnet_status::Panic => handle::poisoned(&name),
                None => handle::in_use(&name),
            });
        }
    }
    Ok(Marked(characters))
}

/// The characters of a step claimed by [`mark_busy`]; dropping it leaves them (poisoned while a
/// panic unwinds).
struct Marked<'a>(&'a [*mut dsnet_character]);

impl Drop for Marked<'_> {
    fn drop(&mut self) {
        for &c in self.0 {
            // SAFETY: live (checked by `mark_busy`) and claimed by this step.
            unsafe { (*c).handle().leave() };
        }
    }
}

/// The outputs of a batch step: per character its status, its vertices when stepped (into
/// `vertices`, when not empty) or its message when refused (kept for `dsnet_batch_error()`), and
/// the summary of the refusals for the call's own message.
///
/// # Safety
/// Every pointer of `chars` must be a live character handle that only this thread uses.
unsafe fn write_outputs(
    b: &mut BatchState,
    chars: &[*mut dsnet_character],
    statuses: &mut [dsnet_status],
    vertices: &mut [f32],
) {
    let verts_len = 3 * b.batch.model().num_vertices();
    b.messages.clear();
    b.messages.resize_with(chars.len(), || None);
    b.summary.clear();
    for (i, error) in b.errors.iter().enumerate() {
        match error {
            None => {
                statuses[i] = dsnet_status::Ok;
                if !vertices.is_empty() {
                    // SAFETY: live by the caller's contract, and stepped.
                    let v = unsafe { (*chars[i]).handle().value().vertices() };
                    vertices[i * verts_len..(i + 1) * verts_len].copy_from_slice(v);
                }
            }
            Some(e) => {
                statuses[i] = dsnet_status::from(e);
                let message = e.to_string();
                let _ = write!(b.summary, "; characters[{i}]: {message}");
                b.messages[i] = CString::new(message.replace('\0', "\\0")).ok();
            }
        }
    }
}

/// OK when every character stepped, else `DSNET_STATUS_BATCH_PARTIAL` naming the refusals.
fn batch_result(count: usize, stepped: usize, summary: &str) -> CResult<()> {
    if stepped == count {
        Ok(())
    } else {
        Err(Failure::new(
            dsnet_status::BatchPartial,
            format!(
                "batch step: {} of {count} characters refused (unchanged), the others \
                 stepped{summary}",
                count - stepped
            ),
        ))
    }
}

/// Steps `count` characters of the batch's model by one frame each, like `dsnet_character_step()`
/// on each: character `i` (`characters[i]`) takes the pose `poses[i*3J .. (i+1)*3J]`
/// (`poses_len` = `count * 3 J`) and the translation `transls[3i .. 3i+3]` (`transls_len` =
/// `count * 3`). Its status goes to `out_statuses[i]` (`statuses_len` >= `count`), and, unless
/// `out_vertices` is NULL with `out_len` 0, its posed vertices to `out_vertices[i*3V ..
/// (i+1)*3V]` (`out_len` >= `count * 3 V`). `*out_stepped` gets the number of characters stepped
/// unless `out_stepped` is NULL. Buffers must not overlap; a character may appear once.
///
/// Results agree with single steps to f32 rounding (the batched sums run in another order) and are
/// bit-identical whatever the model's thread count.
///
/// Returns `DSNET_STATUS_OK` when every character was stepped, and
/// `DSNET_STATUS_BATCH_PARTIAL` when some were refused (a NaN pose: `DSNET_STATUS_NON_FINITE`;
/// a character of another model: `DSNET_STATUS_MISMATCH`): the others were stepped, the statuses
/// say which is which, a refused character and its rows of `out_vertices` are unchanged,
/// `dsnet_batch_error()` gives each refused character's message and `dsnet_last_error()` lists
/// them. Any other status is a failure of the call (NULL or repeated handles, wrong lengths,
/// small buffers): nothing was stepped or written.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn dsnet_batch_step(
    batch: *mut dsnet_batch,
    characters: *const *mut dsnet_character,
    count: usize,
    poses: *const f32,
    poses_len: usize,
    transls: *const f32,
    transls_len: usize,
    out_statuses: *mut dsnet_status,
    statuses_len: usize,
    out_vertices: *mut f32,
    out_len: usize,
    out_stepped: *mut usize,
) -> dsnet_status {
    // SAFETY: forwarded from the caller.
    unsafe {
        batch_call(
            batch,
            characters,
            count,
            (poses, poses_len),
            (transls, transls_len),
            (out_statuses, statuses_len),
            (out_vertices, out_len),
            out_stepped,
            None,
        )
    }
}

/// Advances `count` characters of the batch's model by `dt_seconds` of engine time each, like
/// `dsnet_character_advance()` on each with the same time step (a crowd shares the frame
/// clock; the characters' own clocks may differ). Arguments, outputs, statuses and results as
/// `dsnet_batch_step()`; `dt_seconds` must be finite and > 0 (else
/// `DSNET_STATUS_INVALID_ARGUMENT`, nothing stepped). Each round of model frames is one batched
/// network step over the characters that have a frame in it. Allocates nothing after the first
/// call at a batch size.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn dsnet_batch_advance(
    batch: *mut dsnet_batch,
    characters: *const *mut dsnet_character,
    count: usize,
    poses: *const f32,
    poses_len: usize,
    transls: *const f32,
    transls_len: usize,
    dt_seconds: f64,
    out_statuses: *mut dsnet_status,
    statuses_len: usize,
    out_vertices: *mut f32,
    out_len: usize,
    out_stepped: *mut usize,
) -> dsnet_status {
    // SAFETY: forwarded from the caller.
    unsafe {
        batch_call(
            batch,
            characters,
            count,
            (poses, poses_len),
            (transls, transls_len),
            (out_statuses, statuses_len),
            (out_vertices, out_len),
            out_stepped,
            Some(dt_seconds),
        )
    }
}

/// The body of `dsnet_batch_step()` (`dt` None) and `dsnet_batch_advance()` (`dt` the time step).
///
/// # Safety
/// The caller of the C function guarantees the pointers and lengths, as documented there.
#[allow(clippy::too_many_arguments)]
unsafe fn batch_call(
    batch: *mut dsnet_batch,
    characters: *const *mut dsnet_character,
    count: usize,
    (poses, poses_len): (*const f32, usize),
    (transls, transls_len): (*const f32, usize),
    (out_statuses, statuses_len): (*mut dsnet_status, usize),
    (out_vertices, out_len): (*mut f32, usize),
    out_stepped: *mut usize,
    dt: Option<f64>,
) -> dsnet_status {
    // The step on the batch's state, run by `with_mut` (which keeps the busy flag).
    let step = |b: &mut BatchState| {
        // SAFETY: the caller guarantees `count` readable pointers at `characters`.
        let chars = unsafe { args::input("characters", characters, count) }?;
        // SAFETY: the caller guarantees the lengths of the arrays.
        let poses = unsafe { args::input("poses", poses, poses_len) }?;
        // SAFETY: as above.
        let transls = unsafe { args::input("transls", transls, transls_len) }?;
        let model = Arc::clone(b.batch.model());
        let (pose_len, verts_len) = (3 * model.num_joints(), 3 * model.num_vertices());
        let expect = |what: &str, expected: usize, got: usize| {
            if expected == got {
                Ok(())
            } else {
                Err(Failure::from(Error::Length {
                    what: format!("{what} ({count} characters)"),
                    expected,
                    got,
                }))
            }
        };
        expect("poses", count.saturating_mul(pose_len), poses.len())?;
        expect("transls", count.saturating_mul(3), transls.len())?;
        // SAFETY: the caller guarantees `statuses_len` writable statuses at `out_statuses`.
        let statuses = unsafe { args::output("out_statuses", out_statuses, statuses_len, count) }?;
        let vertices_needed = if out_vertices.is_null() && out_len == 0 {
            0
        } else {
            count.saturating_mul(verts_len)
        };
        // SAFETY: the caller guarantees `out_len` writable values at `out_vertices`.
        let vertices =
            unsafe { args::output("out_vertices", out_vertices, out_len, vertices_needed) }?;
        let stepped_out = if out_stepped.is_null() {
            None
        } else {
            Some(args::out_pointer("out_stepped", out_stepped)?)
        };
        let vp = vertices.as_ptr();
        let vn = vertices.len();
        args::check_disjoint("poses", poses.as_ptr(), poses.len(), "out_vertices", vp, vn)?;
        args::check_disjoint("transls", transls.as_ptr(), transls.len(), "out_vertices", vp, vn)?;
        let sp = statuses.as_ptr();
        args::check_disjoint("out_statuses", sp, count, "out_vertices", vp, vn)?;
        args::check_disjoint("out_statuses", sp, count, "poses", poses.as_ptr(), poses.len())?;

        // SAFETY: the caller passes live character handles.
        let marked = unsafe { mark_busy(chars) }?;
        b.slots.clear();
        b.slots.extend(chars.iter().map(|&c| Slot(c)));
        b.errors.clear();
        b.errors.resize_with(count, || None);
        let result = match dt {
            None => b.batch.step(&mut b.slots, poses, transls, &mut b.errors),
            Some(dt) => b.batch.advance(&mut b.slots, poses, transls, dt, &mut b.errors),
        };
        let stepped = result?;

        // SAFETY: the handles are live and claimed by this step (`marked`).
        unsafe { write_outputs(b, chars, statuses, vertices) };
        drop(marked);
        if let Some(out) = stepped_out {
            // SAFETY: checked non-null and aligned; writable by the caller's contract.
            unsafe { out.as_ptr().write(stepped) };
        }
        batch_result(count, stepped, &b.summary)
    };
    guard(|| {
        // SAFETY: the caller passes NULL or a live batch handle used by no other thread now.
        unsafe { with_mut(batch, step) }
    })
}

/// The message of character `index` of the batch's last `dsnet_batch_step()` (NUL-terminated,
/// valid until the next step or the batch's release), or NULL when that character was stepped,
/// `index` is out of range, `batch` is NULL or unusable.
#[no_mangle]
pub unsafe extern "C" fn dsnet_batch_error(
    batch: *const dsnet_batch,
    index: usize,
) -> *const c_char {
    guard_value(std::ptr::null(), || {
        // SAFETY: the caller passes NULL or a live batch handle.
        unsafe {
            handle::query(batch, std::ptr::null(), |b| {
                b.messages
                    .get(index)
                    .and_then(|m| m.as_ref())
                    .map_or(std::ptr::null(), |m| m.as_ptr())
            })
        }
    })
}

/// Number of characters a step of this batch takes without allocating (0 for NULL).
#[no_mangle]
pub unsafe extern "C" fn dsnet_batch_capacity(batch: *const dsnet_batch) -> usize {
    guard_value(0, || {
        // SAFETY: the caller passes NULL or a live batch handle.
        unsafe { handle::query(batch, 0, |b| b.batch.capacity()) }
    })
}
