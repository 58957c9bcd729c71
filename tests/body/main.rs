//! The SMPL body: the demo body, body-file errors, smplx parity, input ranges.
//!
//! One test binary per area (linking 39 binaries dominated `cargo test` on 2 cores); each
//! module below was a test file of its own.

mod body_demo;
mod body_errors;
mod body_parity;
mod extreme_inputs;
mod input_ranges;
