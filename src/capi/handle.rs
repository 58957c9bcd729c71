//! The one handle wrapper of the stateful C handles (`dsnet_character`, `dsnet_network`,
//! `dsnet_batch`): the Rust value, a busy flag that a caught panic leaves set (the value may be half
//! updated, so the handle is unusable afterwards), and the accessors every exported function goes
//! through. Each opaque C type is a plain (not `repr(C)`) struct around a [`Handle`], so cbindgen
//! emits it as an opaque struct of its own name; [`Opaque`] ties the C type to its value and kind.

use std::ptr::NonNull;

use super::args;
use super::dsnet_status;
use super::status::{CResult, Failure};

/// A C handle's value and its busy flag.
pub(crate) struct Handle<T> {
    value: T,
    /// Set while a call is inside the Rust code; still set after a caught panic, which marks the
    /// handle unusable.
    busy: bool,
}

impl<T> Handle<T> {
    /// A handle of `value`, not busy.
    pub(crate) fn new(value: T) -> Self {
        Handle { value, busy: false }
    }
    /// True while a call runs on the handle, and for ever after a panic interrupted one.
    pub(crate) fn is_busy(&self) -> bool {
        self.busy
    }
    /// Marks the handle busy (a call runs on it) or not.
    pub(crate) fn set_busy(&mut self, busy: bool) {
        self.busy = busy;
    }
    /// The value.
    pub(crate) fn value(&self) -> &T {
        &self.value
    }
    /// The value, mutably (the caller keeps the busy flag up to date).
    pub(crate) fn value_mut(&mut self) -> &mut T {
        &mut self.value
    }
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
    /// The wrapped handle, mutably.
    fn handle_mut(&mut self) -> &mut Handle<Self::Inner>;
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
            fn handle_mut(&mut self) -> &mut $crate::capi::handle::Handle<$inner> {
                &mut self.0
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
/// panics (the busy flag stays set).
///
/// # Safety
/// A non-null `ptr` must be a live handle of its type not used by another thread during the call.
pub(crate) unsafe fn with_mut<H: Opaque, R>(
    ptr: *mut H,
    f: impl FnOnce(&mut H::Inner) -> CResult<R>,
) -> CResult<R> {
    // SAFETY: forwarded from the caller.
    let handle = unsafe { args::handle_mut(H::KIND, ptr) }?.handle_mut();
    if handle.busy {
        return Err(poisoned(H::KIND));
    }
    handle.busy = true;
    let result = f(&mut handle.value);
    handle.busy = false;
    result
}

/// Runs `f` on the value of the live handle behind `ptr`, read-only.
///
/// # Safety
/// As [`with_mut`].
pub(crate) unsafe fn with_ref<H: Opaque, R>(
    ptr: *const H,
    f: impl FnOnce(&H::Inner) -> CResult<R>,
) -> CResult<R> {
    // SAFETY: forwarded from the caller.
    let handle = unsafe { args::handle(H::KIND, ptr) }?.handle();
    if handle.busy {
        return Err(poisoned(H::KIND));
    }
    f(&handle.value)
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
