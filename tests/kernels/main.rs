//! The numeric kernels: every SIMD level against the scalar reference (body, recurrent, Chebyshev), level selection, and the ignored timing probes.
//!
//! One test binary per area (linking 39 binaries dominated `cargo test` on 2 cores); each
//! module below was a test file of its own.

#[path = "../dyn_support/mod.rs"]
mod dyn_support;
#[path = "../rng_support/mod.rs"]
mod rng_support;

mod batch_timing;
mod decoder_cheb;
mod decoder_timing;
mod kernels_body;
mod kernels_int8;
mod kernels_isa;
mod kernels_recurrent;
