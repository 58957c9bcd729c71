#![warn(missing_docs)]
//! libdsnet: a real-time CPU runtime for DSNet dynamic skin deformation.
//!
//! The module tree follows the pipeline of one frame; each module uses only the ones listed
//! before it (tests/capi/layers.rs checks it):
//!
//! - [`error`]: the error type and the input checks.
//! - [`kernels`]: the numeric kernels every stage calls (scalar references and SIMD levels).
//! - [`body`]: the SMPL-family body model and its forward pass ([`body::posing`]).
//! - [`network`]: the recurrent network's layers (dense, LSTM, GRU, batch norm).
//! - [`features`]: the per-frame input features of a dynamics model and the history they need.
//! - [`decoder`]: the CoMA mesh decoder (up-sampling, Chebyshev graph convolutions).
//! - [`dynamics`]: a dynamics model: features, network, decoder and (de)normalization.
//! - [`mod@format`]: every file format (body and dynamics files, state blobs).
//! - `demo` (cargo feature `demo`, on by default): the embedded demo body and dynamics.
//! - [`model`]: a body plus optional dynamics, shared between characters.
//! - [`character`]: the per-character streaming state; [`runner`]: a dynamics file run on
//!   given network inputs.
//! - [`batch`]: batch steps of many characters of one model; `views` (cargo feature
//!   `ndarray`): `ndarray` views of a character's outputs; [`engine_mesh`]: a character's
//!   outputs in an engine's mesh layout and frame (vertex remap, vertex buffers, output frames);
//!   [`bake`]: a whole motion through one character, decoding and posing frames in parallel.
//! - [`capi`]: the C ABI (`include/dsnet.h`).

pub mod bake;
pub mod batch;
pub mod body;
pub mod capi;
pub mod character;
pub mod decoder;
#[cfg(feature = "demo")]
pub mod demo;
pub mod dynamics;
pub mod engine_mesh;
pub mod error;
pub mod features;
pub mod format;
pub mod kernels;
pub mod model;
pub mod network;
mod pool;
pub mod runner;
#[cfg(feature = "ndarray")]
pub mod views;

pub use error::{Error, Result};
