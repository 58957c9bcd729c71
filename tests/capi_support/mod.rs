//! Shared by the C API tests (`mod capi_support;`): the thread's last error message, status
//! assertions naming it, and handles that free themselves.
#![allow(dead_code)]

use dsnet::capi::batch::{dsnet_batch, dsnet_batch_free};
use dsnet::capi::character::{dsnet_character, dsnet_character_free};
use dsnet::capi::model::{dsnet_model, dsnet_model_free};
use dsnet::capi::network::{dsnet_network, dsnet_network_free};
use dsnet::capi::{dsnet_last_error, dsnet_status};
use std::ffi::CStr;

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
