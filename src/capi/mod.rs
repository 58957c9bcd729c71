//! The C ABI of the library, declared in `include/dsnet.h` (generated from this module by cbindgen).
//!
//! The conventions every exported function follows (handles and threads, statuses and the
//! last error, buffers, panics, coordinates and layouts, determinism, versions) are stated once,
//! in the header's overview: the `header` text of `cbindgen.toml`, at the top of
//! `include/dsnet.h`. docs/C_API.md is the guide.
//!
//! # Safety
//!
//! The exported functions taking pointers are `unsafe`: they rely on C's side of the contract,
//! which is the same for all of them and is the header overview's (so it is not repeated on every
//! function): a handle argument is NULL or a live handle of its type (a per-stream handle used by
//! one thread at a time); a `(pointer, length)` array is NULL (where allowed) or points to
//! `length` readable (inputs) or writable (outputs) elements; a string is NULL (where allowed) or
//! NUL-terminated. NULL, misalignment, wrong lengths and overlapping buffers are detected and
//! reported. A panic never crosses the boundary: every exported function body runs inside
//! `status::guard` (or `guard_value`), and `handle` marks a handle a panic interrupted unusable.
//!
//! Layout: [`status`] (status codes, last error, the panic boundary), `args` (checked conversion of
//! raw pointers), `handle` (the busy/poisoned wrapper of the per-stream handles), [`version`], and
//! the handles: [`model`] (`dsnet_model`, shared, immutable) and
//! [`character`] (`dsnet_character`, per-character streaming state), [`skinning`] (the model's
//! skinning weights, for skinning on a GPU), [`network`]
//! (`dsnet_network`, a dynamics file run on given inputs), [`batch`] (`dsnet_batch`, many
//! characters of one model stepped together), [`engine_mesh`] (`dsnet_vertex_remap`, engine
//! vertex buffers, output frames) and [`bake`] (`dsnet_bake`, a motion baked through one
//! character, frames decoded and posed in parallel); the engine hooks: [`log`] (the diagnostic
//! callback) and [`allocator`] (the allocator hook, cargo feature `allocator-hook`).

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

pub mod playback;

pub mod skinning;

pub mod network;

pub mod batch;

pub mod bake;
pub mod engine_mesh;

pub mod log;

pub mod allocator;

pub(crate) mod args;

pub(crate) mod handle;

pub use bake::dsnet_bake;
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
