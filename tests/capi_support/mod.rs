//! Shared by the C API tests (`mod capi_support;`): the thread's last error message, status
//! assertions naming it, and handles that free themselves.
#![allow(dead_code)]

use dsnet::capi::batch::{dsnet_batch, dsnet_batch_free, dsnet_batch_step};
use dsnet::capi::character::{dsnet_character, dsnet_character_free};
use dsnet::capi::model::{dsnet_model, dsnet_model_free};
use dsnet::capi::network::{dsnet_network, dsnet_network_free};
use dsnet::capi::{dsnet_last_error, dsnet_status};
use std::ffi::{CStr, CString};
use std::ptr::null_mut;

/// The path of `tests/fixtures/<name>` as a C string, for the C API's loaders.
pub fn fixture_c_path(name: &str) -> CString {
    CString::new(format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// The calling thread's last error message.
pub fn last_error() -> String {
    // SAFETY: dsnet_last_error returns a NUL-terminated string, never NULL.
    unsafe { CStr::from_ptr(dsnet_last_error()) }.to_str().unwrap().to_owned()
}

/// Asserts `status` is `expected` and the message contains every needle.
#[track_caller]
pub fn assert_status(status: dsnet_status, expected: dsnet_status, needles: &[&str]) {
    assert_eq!(status, expected, "message: {}", last_error());
    for needle in needles {
        assert!(last_error().contains(needle), "message {:?} lacks {needle:?}", last_error());
    }
}

/// Asserts `status` is `expected` and the message contains `needle`.
#[track_caller]
pub fn assert_fails(status: dsnet_status, expected: dsnet_status, needle: &str) {
    assert_status(status, expected, &[needle]);
}

/// `$name`: a `$ty` handle that frees itself with `$free` (`$made` says what made it).
macro_rules! self_freeing {
    ($(#[$doc:meta])* $name:ident($ty:ty), $free:ident, $made:literal) => {
        $(#[$doc])*
        pub struct $name(pub *mut $ty);
        impl Drop for $name {
            fn drop(&mut self) {
                // SAFETY: the handle was made by `$made` and is freed once, here (the free
                // functions accept NULL).
                unsafe { $free(self.0) }
            }
        }
    };
}

self_freeing!(
    /// A model handle that frees itself.
    ModelHandle(dsnet_model), dsnet_model_free, "a dsnet_model_load* function"
);
self_freeing!(
    /// A character handle that frees itself.
    CharacterHandle(dsnet_character), dsnet_character_free, "dsnet_character_new/clone"
);
self_freeing!(
    /// A network handle that frees itself.
    NetworkHandle(dsnet_network), dsnet_network_free, "a dsnet_network_load* function"
);
self_freeing!(
    /// A batch handle that frees itself.
    BatchHandle(dsnet_batch), dsnet_batch_free, "dsnet_batch_new"
);

/// The twelve arguments of one `dsnet_batch_step` call, as C passes them, so that a call that
/// differs from another in one argument says just that (`BatchCall { statuses_len: 2, ..call }`).
#[derive(Clone, Copy)]
pub struct BatchCall {
    pub batch: *mut dsnet_batch,
    pub characters: *const *mut dsnet_character,
    pub count: usize,
    pub poses: *const f32,
    pub poses_len: usize,
    pub transls: *const f32,
    pub transls_len: usize,
    pub statuses: *mut dsnet_status,
    pub statuses_len: usize,
    pub vertices: *mut f32,
    pub vertices_len: usize,
    pub stepped: *mut usize,
}

impl BatchCall {
    /// A call on `b` with `chars`, `poses` and `transls` (their lengths given) writing `statuses`
    /// (its length given) and neither vertices nor a stepped count (NULL, 0).
    pub fn new(
        b: *mut dsnet_batch,
        chars: &[*mut dsnet_character],
        poses: &[f32],
        transls: &[f32],
        statuses: &mut [dsnet_status],
    ) -> BatchCall {
        BatchCall {
            batch: b,
            characters: chars.as_ptr(),
            count: chars.len(),
            poses: poses.as_ptr(),
            poses_len: poses.len(),
            transls: transls.as_ptr(),
            transls_len: transls.len(),
            statuses: statuses.as_mut_ptr(),
            statuses_len: statuses.len(),
            vertices: null_mut(),
            vertices_len: 0,
            stepped: null_mut(),
        }
    }

    /// Calls `dsnet_batch_step` with these arguments.
    ///
    /// # Safety
    /// As `dsnet_batch_step`: each pointer is NULL or valid for its length (the buffers the call
    /// was made from are still alive and not otherwise borrowed).
    pub unsafe fn call(self) -> dsnet_status {
        // SAFETY: the caller's promise.
        unsafe {
            dsnet_batch_step(
                self.batch,
                self.characters,
                self.count,
                self.poses,
                self.poses_len,
                self.transls,
                self.transls_len,
                self.statuses,
                self.statuses_len,
                self.vertices,
                self.vertices_len,
                self.stepped,
            )
        }
    }
}
