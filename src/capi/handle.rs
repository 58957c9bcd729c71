//! The one handle wrapper of the stateful C handles (`dsnet_character`, `dsnet_network`,
//! `dsnet_batch`): the Rust value, a busy flag that a caught panic leaves set (the value may be half
//! updated, so the handle is unusable afterwards), and the accessors every exported function goes
//! through. Each opaque C type is a plain (not `repr(C)`) struct around a [`Handle`], so cbindgen
//! emits it as an opaque struct of its own name; [`Opaque`] ties the C type to its value and kind.

use std::cell::UnsafeCell;
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU8, Ordering};

use super::args;
use super::dsnet_status;
use super::status::{CResult, Failure};

/// [`Handle::state`]: no call runs on the handle.
const IDLE: u8 = 0;
/// A call runs on the handle.
const BUSY: u8 = 1;
/// A panic interrupted a call on the handle: the value may be half updated.
const POISONED: u8 = 2;

/// A C handle's value and its state (idle, busy, poisoned).
///
/// The state is atomic, so that a second thread entering a handle another thread is using (the
/// misuse the C API forbids) is refused with an error instead of racing on the value: entering
/// takes the handle from idle to busy in one compare-and-swap, and only the thread that did so
/// touches the value until it leaves.
pub(crate) struct Handle<T> {
    value: UnsafeCell<T>,
    state: AtomicU8,
}

// SAFETY: the value is only reached by the thread that took `state` from IDLE to BUSY (or, for
// `value_mut`, by a caller holding that claim), so sharing `&Handle` between threads never shares
// the value; `T: Send` lets it move to the thread that holds the claim.
unsafe impl<T: Send> Sync for Handle<T> {}

impl<T> Handle<T> {
    /// A handle of `value`, idle.
    pub(crate) fn new(value: T) -> Self {
        Handle { value: UnsafeCell::new(value), state: AtomicU8::new(IDLE) }
    }
    /// True once a panic interrupted a call on the handle.
    pub(crate) fn is_poisoned(&self) -> bool {
        self.state.load(Ordering::Acquire) == POISONED
    }
    /// Claims the handle for a call (idle to busy); `what` names it in the error: poisoned, or
    /// in use by another call (another thread, which the C API forbids).
    pub(crate) fn enter(&self, what: &str) -> CResult<()> {
        match self.state.compare_exchange(IDLE, BUSY, Ordering::Acquire, Ordering::Acquire) {
            Ok(_) => Ok(()),
            Err(POISONED) => Err(poisoned(what)),
            Err(_) => Err(in_use(what)),
        }
    }
    /// Ends the call [`Handle::enter`] started: idle again, or poisoned while a panic unwinds.
    pub(crate) fn leave(&self) {
        let state = if std::thread::panicking() { POISONED } else { IDLE };
        self.state.store(state, Ordering::Release);
    }
    /// The value, mutably.
    ///
    /// # Safety
    /// The caller holds the claim of [`Handle::enter`] (or otherwise knows no other thread uses
    /// the handle) and makes no other reference to the value while this one lives.
    #[allow(clippy::mut_from_ref)]
    pub(crate) unsafe fn value_mut(&self) -> &mut T {
        // SAFETY: exclusive by the caller's contract.
        unsafe { &mut *self.value.get() }
    }
    /// The value.
    ///
    /// # Safety
    /// As [`Handle::value_mut`], except that other shared references may exist.
    pub(crate) unsafe fn value(&self) -> &T {
        // SAFETY: no mutable reference exists, by the caller's contract.
        unsafe { &*self.value.get() }
    }
}

/// Leaves a claimed handle when dropped (also while a panic unwinds, which poisons it).
struct Claim<'a, T>(&'a Handle<T>);

impl<T> Drop for Claim<'_, T> {
    fn drop(&mut self) {
        self.0.leave();
    }
}

/// The error of a call on a handle that another call (on another thread) is using: the C API
/// allows one thread at a time per character, network or batch.
pub(crate) fn in_use(what: &str) -> Failure {
    Failure::invalid(format!(
        "{what} is in use by another call (another thread?): a handle may be used by one thread \
         at a time"
    ))
}

/// The error of every call on a handle that a panic interrupted earlier; `what` names it as the
/// message does (`character`, `characters[3]`, ...).
pub(crate) fn poisoned(what: &str) -> Failure {
    Failure::new(
        dsnet_status::Panic,
        format!(
            "{what} is unusable: an internal error (panic) interrupted an earlier call on it; free it"
        ),
    )
}

/// An opaque C handle type wrapping a [`Handle`].
pub(crate) trait Opaque: Sized {
    /// The Rust value behind the handle.
    type Inner;
    /// The handle's kind as messages name it (`character`, `network`, `batch`).
    const KIND: &'static str;
    /// The C handle of `handle`.
    fn wrap(handle: Handle<Self::Inner>) -> Self;
    /// The wrapped handle.
    fn handle(&self) -> &Handle<Self::Inner>;
}

/// Implements [`Opaque`] for the C handle type `$name`, a tuple struct around a `Handle<$inner>`
/// declared by hand (cbindgen does not expand macros, so the struct itself must be written out
/// for the header to declare it), named `$kind` in messages; and checks it may move between
/// threads, as the C API promises.
macro_rules! opaque_handle {
    ($name:ident($inner:ty), $kind:literal) => {
        impl $crate::capi::handle::Opaque for $name {
            type Inner = $inner;
            const KIND: &'static str = $kind;
            fn wrap(handle: $crate::capi::handle::Handle<$inner>) -> Self {
                $name(handle)
            }
            fn handle(&self) -> &$crate::capi::handle::Handle<$inner> {
                &self.0
            }
        }

        const _: () = {
            const fn movable<T: Send>() {}
            movable::<$name>()
        };
    };
}
pub(crate) use opaque_handle;

/// Runs `f` on the value of the live handle behind `ptr`, marking the handle unusable if `f`
/// panics (it stays claimed, poisoned). A handle another call is using is refused
/// ([`in_use`]), not entered.
///
/// # Safety
/// A non-null `ptr` must be a live handle of its type.
pub(crate) unsafe fn with_mut<H: Opaque, R>(
    ptr: *mut H,
    f: impl FnOnce(&mut H::Inner) -> CResult<R>,
) -> CResult<R> {
    // SAFETY: forwarded from the caller.
    unsafe { with_claim(ptr.cast_const(), |h| f(h.value_mut())) }
}

/// Runs `f` on the value of the live handle behind `ptr`, read-only (claiming the handle for the
/// call as [`with_mut`] does, so that no other thread changes it meanwhile).
///
/// # Safety
/// As [`with_mut`].
pub(crate) unsafe fn with_ref<H: Opaque, R>(
    ptr: *const H,
    f: impl FnOnce(&H::Inner) -> CResult<R>,
) -> CResult<R> {
    // SAFETY: forwarded from the caller.
    unsafe { with_claim(ptr, |h| f(h.value())) }
}

/// Claims the live handle behind `ptr` for the call `f` (which may then reach the value).
///
/// # Safety
/// As [`with_mut`]; `f` gets the handle claimed by this thread.
unsafe fn with_claim<H: Opaque, R>(
    ptr: *const H,
    f: impl FnOnce(&Handle<H::Inner>) -> CResult<R>,
) -> CResult<R> {
    // SAFETY: forwarded from the caller (a shared reference: other threads may hold one too; the
    // value itself is only reached under the claim).
    let handle = unsafe { args::handle(H::KIND, ptr) }?.handle();
    handle.enter(H::KIND)?;
    let _claim = Claim(handle);
    f(handle)
}

/// `f` of the handle's value, or `fallback` when `ptr` is NULL or the handle is unusable (for the
/// queries that return a value rather than a status).
///
/// # Safety
/// As [`with_mut`].
pub(crate) unsafe fn query<H: Opaque, R>(
    ptr: *const H,
    fallback: R,
    f: impl FnOnce(&H::Inner) -> R,
) -> R {
    // SAFETY: forwarded from the caller.
    match unsafe { with_ref(ptr, |v| Ok(f(v))) } {
        Ok(r) => r,
        Err(_) => fallback,
    }
}

/// Stores a new handle of `value` in `*out`.
pub(crate) fn store<H: Opaque>(out: NonNull<*mut H>, value: H::Inner) {
    let handle = Box::into_raw(Box::new(H::wrap(Handle::new(value))));
    // SAFETY: `out` was checked non-null and aligned by `args::out_pointer`, and the caller
    // guarantees it is writable.
    unsafe { out.as_ptr().write(handle) };
}

/// Releases a handle made by [`store`]; NULL is ignored.
///
/// # Safety
/// A non-null `ptr` was made by [`store`] and is not used afterwards (freed once).
pub(crate) unsafe fn free<H: Opaque>(ptr: *mut H) {
    if !ptr.is_null() {
        // SAFETY: made by Box::into_raw in `store`, freed once (the caller's contract).
        drop(unsafe { Box::from_raw(ptr) });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capi::status::guard;

    /// A handle of a number, for these tests.
    struct Counter(Handle<u32>);
    opaque_handle!(Counter(u32), "counter");

    #[test]
    fn a_panic_inside_a_call_poisons_the_handle() {
        let mut c = Counter::wrap(Handle::new(1));
        let ptr: *mut Counter = &mut c;
        // SAFETY (all calls below): `ptr` is a live handle used by this thread only.
        let status = guard(|| unsafe {
            with_mut(ptr, |v| {
                *v += 1;
                Ok(())
            })
        });
        assert_eq!(status, dsnet_status::Ok);
        assert_eq!(unsafe { query(ptr, 0, |v| *v) }, 2);
        let status = guard(|| unsafe { with_mut(ptr, |_| -> CResult<()> { panic!("inside") }) });
        assert_eq!(status, dsnet_status::Panic);
        let e = unsafe { with_ref(ptr, |v| Ok(*v)) }.unwrap_err();
        assert_eq!(e.status, dsnet_status::Panic);
        assert!(e.message.starts_with("counter is unusable"), "{}", e.message);
        assert_eq!(unsafe { query(ptr, 0, |v| *v) }, 0, "a poisoned handle answers the fallback");
        let e = unsafe { with_ref(std::ptr::null::<Counter>(), |v| Ok(*v)) }.unwrap_err();
        assert_eq!((e.status, e.message.as_str()), (dsnet_status::NullPointer, "counter is NULL"));
    }

    #[test]
    fn store_and_free() {
        let mut out: *mut Counter = std::ptr::null_mut();
        store(NonNull::from(&mut out), 7);
        // SAFETY: `out` was just made by `store`, used by this thread only, then freed once.
        unsafe {
            assert_eq!(query(out, 0, |v| *v), 7);
            free(out);
            free(std::ptr::null_mut::<Counter>());
        }
    }
}
