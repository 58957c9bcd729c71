//! The allocator hook (`dsnet_set_allocator`): the C library's every allocation goes through the
//! engine's functions once they are set.
//!
//! Rust allocates through one global allocator per program. The C artifacts (libdsnet.so and
//! libdsnet.a) are built with the cargo feature `allocator-hook`, which installs
//! `HookAllocator` as that global allocator; the Rust library (rlib) is built without it by
//! default, so a Rust program keeps its own global allocator. Without the feature,
//! `dsnet_set_allocator()` reports `DSNET_STATUS_UNSUPPORTED`.
//!
//! Each block carries a small header in front of it saying which allocator made it (the
//! system's, before a hook was set, or the hook), so a block is always freed by the allocator that
//! made it, whenever the hook is set and on whichever thread.

use std::ffi::c_void;

use super::dsnet_status;
use super::status::{guard, Failure};

/// An allocation function: returns `size` bytes aligned to `align` (a power of two, at least 16),
/// or NULL when out of memory (the library then aborts the process, as Rust does on allocation
/// failure). Called from any thread that is inside a dsnet call, possibly concurrently.
pub type dsnet_alloc_fn =
    Option<unsafe extern "C" fn(size: usize, align: usize, user_data: *mut c_void) -> *mut c_void>;

/// The matching free function: releases a block `dsnet_alloc_fn` returned, given the same `size`
/// and `align`. Called from any thread, possibly concurrently.
pub type dsnet_free_fn = Option<
    unsafe extern "C" fn(ptr: *mut c_void, size: usize, align: usize, user_data: *mut c_void),
>;

/// Routes every later allocation of the library through `alloc_fn` and `free_fn` (both required), with
/// `user_data` passed back to each call. Call it once, before the first load: memory allocated
/// earlier stays with the system allocator and is freed there. Steps allocate nothing, so once
/// handles exist the functions are called only by loads, `*_new`, `*_clone`, `*_free`, state
/// saves into library buffers and failing calls (their messages).
///
/// Errors: `DSNET_STATUS_NULL_POINTER` (a NULL function), `DSNET_STATUS_INVALID_ARGUMENT` (a hook
/// is already set: it cannot be changed, blocks made by it may still be live),
/// `DSNET_STATUS_UNSUPPORTED` (a library built without the cargo feature `allocator-hook`).
#[no_mangle]
pub extern "C" fn dsnet_set_allocator(
    alloc_fn: dsnet_alloc_fn,
    free_fn: dsnet_free_fn,
    user_data: *mut c_void,
) -> dsnet_status {
    guard(|| {
        let alloc = alloc_fn.ok_or_else(|| Failure::null("dsnet_set_allocator: alloc_fn"))?;
        let free = free_fn.ok_or_else(|| Failure::null("dsnet_set_allocator: free_fn"))?;
        install(Hook { alloc, free, user_data: user_data as usize })
    })
}

/// An engine's allocation functions and their user data (an address, so the value is `Send`).
#[derive(Clone, Copy)]
#[cfg_attr(not(feature = "allocator-hook"), allow(dead_code))]
struct Hook {
    alloc: unsafe extern "C" fn(usize, usize, *mut c_void) -> *mut c_void,
    free: unsafe extern "C" fn(*mut c_void, usize, usize, *mut c_void),
    user_data: usize,
}

#[cfg(not(feature = "allocator-hook"))]
fn install(_hook: Hook) -> super::status::CResult<()> {
    Err(Failure::new(
        dsnet_status::Unsupported,
        "dsnet_set_allocator: this libdsnet was built without the cargo feature `allocator-hook` \
         (cargo build --release --lib --features allocator-hook)",
    ))
}

#[cfg(feature = "allocator-hook")]
fn install(hook: Hook) -> super::status::CResult<()> {
    imp::HOOK.set(hook).map_err(|_| {
        Failure::invalid("dsnet_set_allocator: an allocator is already set; it cannot be changed")
    })
}

#[cfg(feature = "allocator-hook")]
pub use imp::HookAllocator;

#[cfg(feature = "allocator-hook")]
mod imp {
    use super::Hook;
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::ffi::c_void;
    use std::sync::OnceLock;

    /// The hook, set at most once.
    pub(super) static HOOK: OnceLock<Hook> = OnceLock::new();

    /// The global allocator of the C library: the system allocator until a hook is set, the hook
    /// afterwards; each block's header names the one that made it.
    pub struct HookAllocator;

    #[global_allocator]
    static GLOBAL: HookAllocator = HookAllocator;

    /// Header tags (the 8 bytes just before each block).
    const FROM_SYSTEM: u64 = 0x6473_6e65_7453_5953; // "dsnetSYS"
    const FROM_HOOK: u64 = 0x6473_6e65_7448_4f4b; // "dsnetHOK"

    /// The layout of the whole block for `layout`: a header of `align` bytes (at least 16) in
    /// front; `None` on overflow.
    fn outer(layout: Layout) -> Option<(Layout, usize)> {
        let pad = layout.align().max(16);
        let size = layout.size().checked_add(pad)?;
        Layout::from_size_align(size, pad).ok().map(|l| (l, pad))
    }

    /// Writes `tag` in front of the user block of the outer block `base`; returns the user block.
    ///
    /// # Safety
    /// `base` is null or an outer block of at least `pad` + 0 bytes, aligned to `pad` >= 16.
    unsafe fn finish(base: *mut u8, pad: usize, tag: u64) -> *mut u8 {
        if base.is_null() {
            return base;
        }
        // SAFETY: `pad >= 16` bytes lie in front of the user block, so its 8 bytes before are in
        // the outer block, and aligned to 8 since `base + pad` is aligned to `pad`.
        unsafe {
            let user = base.add(pad);
            user.cast::<u64>().sub(1).write(tag);
            user
        }
    }

    /// Allocates the outer block of `layout` from the hook if set, else from the system.
    ///
    /// # Safety
    /// As [`GlobalAlloc::alloc`].
    unsafe fn allocate(layout: Layout, zeroed: bool) -> *mut u8 {
        let Some((whole, pad)) = outer(layout) else { return std::ptr::null_mut() };
        match HOOK.get() {
            Some(hook) => {
                // SAFETY: the hook's contract (dsnet_set_allocator).
                let base = unsafe {
                    (hook.alloc)(whole.size(), whole.align(), hook.user_data as *mut c_void)
                }
                .cast::<u8>();
                if base.is_null() || !(base as usize).is_multiple_of(whole.align()) {
                    return std::ptr::null_mut();
                }
                if zeroed {
                    // SAFETY: the hook returned `whole.size()` writable bytes.
                    unsafe { base.write_bytes(0, whole.size()) };
                }
                // SAFETY: `base` is an aligned outer block of `whole.size()` bytes.
                unsafe { finish(base, pad, FROM_HOOK) }
            }
            None => {
                // SAFETY: `whole` has a non-zero size (it includes the header).
                let base = unsafe {
                    if zeroed {
                        System.alloc_zeroed(whole)
                    } else {
                        System.alloc(whole)
                    }
                };
                // SAFETY: as above.
                unsafe { finish(base, pad, FROM_SYSTEM) }
            }
        }
    }

    // SAFETY: blocks are aligned and sized as asked (the header lies in front of them), and each is
    // released by the allocator that made it, which its header names.
    unsafe impl GlobalAlloc for HookAllocator {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            // SAFETY: forwarded.
            unsafe { allocate(layout, false) }
        }

        unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
            // SAFETY: forwarded.
            unsafe { allocate(layout, true) }
        }

        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            let (whole, pad) = outer(layout).expect("the layout was allocated, so it fits");
            // SAFETY: `ptr` came from `allocate` with this layout: its header is 8 bytes before
            // it, and the outer block starts `pad` bytes before it.
            let (tag, base) = unsafe { (ptr.cast::<u64>().sub(1).read(), ptr.sub(pad)) };
            match (tag, HOOK.get()) {
                // SAFETY: a block the hook made, with the size and alignment it was made with.
                (FROM_HOOK, Some(hook)) => unsafe {
                    (hook.free)(
                        base.cast(),
                        whole.size(),
                        whole.align(),
                        hook.user_data as *mut c_void,
                    )
                },
                // SAFETY: a block the system allocator made with `whole`.
                (FROM_SYSTEM, _) => unsafe { System.dealloc(base, whole) },
                _ => std::process::abort(), // a corrupted header: never free memory of unknown origin
            }
        }

        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            // SAFETY: as in `dealloc`.
            let tag = unsafe { ptr.cast::<u64>().sub(1).read() };
            if tag == FROM_SYSTEM {
                let (whole, pad) = outer(layout).expect("the layout was allocated, so it fits");
                let Some(new_whole) = new_size.checked_add(pad) else {
                    return std::ptr::null_mut();
                };
                // SAFETY: a system block of layout `whole`; the header moves with the contents.
                let base = unsafe { System.realloc(ptr.sub(pad), whole, new_whole) };
                // SAFETY: `base` is null or the moved outer block, header included.
                return unsafe { finish(base, pad, FROM_SYSTEM) };
            }
            let Ok(new_layout) = Layout::from_size_align(new_size, layout.align()) else {
                return std::ptr::null_mut();
            };
            // SAFETY: a fresh block from the hook, then the old one's contents and release.
            unsafe {
                let new = allocate(new_layout, false);
                if !new.is_null() {
                    std::ptr::copy_nonoverlapping(ptr, new, layout.size().min(new_size));
                    self.dealloc(ptr, layout);
                }
                new
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    unsafe extern "C" fn never_alloc(
        _size: usize,
        _align: usize,
        _user: *mut c_void,
    ) -> *mut c_void {
        std::ptr::null_mut()
    }
    unsafe extern "C" fn never_free(
        _ptr: *mut c_void,
        _size: usize,
        _align: usize,
        _user: *mut c_void,
    ) {
    }

    #[test]
    fn null_functions_are_refused_by_name() {
        assert_eq!(
            dsnet_set_allocator(None, Some(never_free), std::ptr::null_mut()),
            dsnet_status::NullPointer
        );
        assert_eq!(
            dsnet_set_allocator(Some(never_alloc), None, std::ptr::null_mut()),
            dsnet_status::NullPointer
        );
    }

    /// The test binary is built without the feature (it would replace the test harness's
    /// allocator): the hook is refused, saying how to get it.
    #[cfg(not(feature = "allocator-hook"))]
    #[test]
    fn without_the_feature_the_hook_is_unsupported() {
        let status = dsnet_set_allocator(Some(never_alloc), Some(never_free), std::ptr::null_mut());
        assert_eq!(status, dsnet_status::Unsupported);
        // SAFETY: dsnet_last_error never returns NULL and is NUL-terminated.
        let message = unsafe { std::ffi::CStr::from_ptr(crate::capi::dsnet_last_error()) };
        assert!(message.to_str().unwrap().contains("--features allocator-hook"));
    }
}
