//! The C ABI of the library, declared in `include/dsnet.h` (generated from this module by cbindgen).
//!
//! Conventions, which the header repeats for C users:
//!
//! - Handles are opaque pointers made by a `*_new` / `*_load*` function and released by the matching
//!   `*_free`, which accepts NULL.
//! - Every fallible function returns a [`dsnet_status`] (`DSNET_STATUS_OK` = 0). On failure the
//!   thread's last-error message ([`dsnet_last_error`]) says what went wrong, and no output is written:
//!   out-pointers and caller buffers are touched only on success, and a character's state is unchanged.
//! - Every buffer is passed as `(pointer, length in elements)`; the length is checked against the size
//!   needed and the error message states that size. Buffers passed to one call must not overlap.
//! - A Rust panic never crosses the boundary: every exported function body runs inside one helper
//!   (`status::guard`) that catches it and reports `DSNET_STATUS_PANIC`.
//!
//! # Safety
//!
//! The exported functions taking pointers are `unsafe`: they rely on C's side of the contract,
//! which is the same for all of them and is stated once here and in the header rather than on every
//! function: a handle argument is NULL or a live handle of its type (a character used by one thread
//! at a time); a `(pointer, length)` array is NULL (where allowed) or points to `length` readable
//! (inputs) or writable (outputs) elements; a string is NULL (where allowed) or NUL-terminated.
//! NULL, misalignment, wrong lengths and overlapping buffers are detected and reported.
//!
//! Layout: [`status`] (status codes, last error, the panic boundary), `args` (checked conversion of
//! raw pointers), [`version`], and the handles: [`model`] (`dsnet_model`, shared, immutable) and
//! [`character`] (`dsnet_character`, per-character streaming state), [`network`]
//! (`dsnet_network`, a dynamics file run on given inputs) and [`batch`] (`dsnet_batch`, many
//! characters of one model stepped together).

// The C names (`dsnet_status`, `dsnet_model`, ...) are the ABI; keep them verbatim in Rust too, so that
// the Rust source, the header and C code all read the same.
#![allow(non_camel_case_types)]
// The common safety contract is documented above, once (see "Safety").
#![allow(clippy::missing_safety_doc)]
#![deny(unsafe_op_in_unsafe_fn)]

// Declared in the order the header presents them (cbindgen follows the parse order).
pub mod status;

pub mod version;

pub mod model;

pub mod character;

pub mod network;

pub mod batch;

pub(crate) mod args;

pub(crate) mod handle;

pub use batch::dsnet_batch;
pub use character::dsnet_character;
pub use model::{
    dsnet_decoder_compute, dsnet_isa, dsnet_model, dsnet_model_params, dsnet_weight_storage,
};
pub use network::dsnet_network;

pub use status::{
    dsnet_last_error, dsnet_last_error_copy, dsnet_status, dsnet_status_name, dsnet_status_str,
};
pub use version::{dsnet_version, dsnet_version_number};
