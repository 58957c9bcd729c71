//! The dynamics pipeline: loading, golden parity against the research code, torch and Keras, the demo dynamics, characters and batches, reduced precision.
//!
//! One test binary per area (linking 39 binaries dominated `cargo test` on 2 cores); each
//! module below was a test file of its own.

#[path = "../dyn_support/mod.rs"]
mod dyn_support;

mod advance;
mod bake;
mod batch;
mod character_demo;
mod character_dynamics;
mod decoder_golden;
mod demo_dynamics;
mod dynamics_load;
mod dynamics_parity;
mod features_golden;
mod network_golden;
mod parallel_step;
mod precision;
