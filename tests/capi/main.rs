//! The C ABI: handles, statuses, params, messages, determinism, the C and C++ programs, the header drift check and the module layering of the source tree.
//!
//! One test binary per area (linking 39 binaries dominated `cargo test` on 2 cores); each
//! module below was a test file of its own.

#[path = "../capi_support/mod.rs"]
mod capi_support;
#[path = "../dyn_support/mod.rs"]
mod dyn_support;

mod capi_batch;
mod capi_c;
mod capi_determinism;
mod capi_dynamics;
mod capi_handles;
mod capi_messages;
mod capi_params;
mod capi_regressions;
mod capi_status;
mod capi_threads;
mod header;
mod layers;
