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

/// A model handle that frees itself.
pub struct ModelHandle(pub *mut dsnet_model);
impl Drop for ModelHandle {
    fn drop(&mut self) {
        // SAFETY: made by a dsnet_model_load* function, freed once.
        unsafe { dsnet_model_free(self.0) }
    }
}

/// A character handle that frees itself.
pub struct CharacterHandle(pub *mut dsnet_character);
impl Drop for CharacterHandle {
    fn drop(&mut self) {
        // SAFETY: made by dsnet_character_new/clone, freed once.
        unsafe { dsnet_character_free(self.0) }
    }
}

/// A network handle that frees itself.
pub struct NetworkHandle(pub *mut dsnet_network);
impl Drop for NetworkHandle {
    fn drop(&mut self) {
        // SAFETY: made by a dsnet_network_load* function, freed once.
        unsafe { dsnet_network_free(self.0) }
    }
}

/// A batch handle that frees itself.
pub struct BatchHandle(pub *mut dsnet_batch);
impl Drop for BatchHandle {
    fn drop(&mut self) {
        // SAFETY: made by dsnet_batch_new, freed once.
        unsafe { dsnet_batch_free(self.0) }
    }
}
