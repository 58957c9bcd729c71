#![warn(missing_docs)]
//! libdsnet: a real-time CPU runtime for DSNet dynamic skin deformation.
//!
//! The module tree follows the pipeline of one frame:
//!
//! - [`mod@format`]: reading and writing the safetensors files (`*.body.safetensors`, `*.dsnet.safetensors`).
//! - [`body`]: the SMPL-family body model: shape and pose blend shapes, the transform chain, skinning.
//! - [`features`]: the per-frame input features of a dynamics model and the history they need.
//! - [`network`]: the recurrent network's layers (dense, LSTM, GRU, batch norm).
//! - [`decoder`]: the CoMA mesh decoder (up-sampling, Chebyshev graph convolutions).
//! - [`dynamics`]: a loaded dynamics model: features, network, decoder and (de)normalization.
//! - [`model`]: a body plus optional dynamics, shared between characters.
//! - [`character`]: the per-character streaming state.
//! - [`batch`]: batch steps of many characters of one model (batched products, worker threads).
//! - `demo` (cargo feature `demo`, on by default): the embedded demo body and dynamics.
//! - [`runner`]: a dynamics file run on given network inputs, without a body.
//! - `views` (cargo feature `ndarray`): `ndarray` views of a character's outputs.
//! - [`kernels`]: the numeric kernels every stage calls (scalar reference and SIMD levels).
//! - [`capi`]: the C ABI (`include/dsnet.h`).

pub mod batch;
pub mod body;
pub mod capi;
pub mod character;
pub mod decoder;
#[cfg(feature = "demo")]
pub mod demo;
pub mod dynamics;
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
