//! [`NetworkRunner`]: a dynamics file run on given network inputs, one frame at a time, without
//! a body (raw-input files, or any dynamics file checked on its own). The C API's
//! `dsnet_network` handle and Python's `dsnet.Network` wrap it.

use crate::dynamics::{DynamicsModel, DynamicsState};
use crate::error::{check_finite, Error, Result};
use crate::kernels::{Kernels, WeightStorage};
use crate::model::{check_params, kernels_for, ModelParams};
use std::path::Path;
use std::sync::Arc;

/// A dynamics file run on given inputs, one frame at a time, with its recurrent state carried:
/// for raw-input files (the caller supplies each frame's vector, e.g. a trained sequence network
/// checked on its own), and for any dynamics file fed its network input directly.
///
/// Each call validates its inputs before the state changes. `Send`; use from one thread at a time.
#[derive(Clone, Debug)]
pub struct NetworkRunner {
    dynamics: Arc<DynamicsModel>,
    state: DynamicsState,
    kernels: Kernels,
}

impl NetworkRunner {
    /// Loads the dynamics file at `path`.
    pub fn load(path: impl AsRef<Path>, params: &ModelParams) -> Result<NetworkRunner> {
        NetworkRunner::new(Arc::new(DynamicsModel::load(path)?), params)
    }

    /// A network of the bytes of a dynamics file (not kept).
    pub fn from_bytes(bytes: &[u8], params: &ModelParams) -> Result<NetworkRunner> {
        NetworkRunner::new(Arc::new(DynamicsModel::from_bytes(bytes)?), params)
    }

    /// A network of an already loaded dynamics model, with a fresh (zero) state.
    pub fn new(dynamics: Arc<DynamicsModel>, params: &ModelParams) -> Result<NetworkRunner> {
        check_params(params)?;
        let kernels = kernels_for(params)?;
        let dynamics = match params.dense_weights {
            WeightStorage::AsStored => dynamics,
            storage => Arc::new(DynamicsModel::clone(&dynamics).with_dense_weights(storage)?),
        };
        let state = dynamics.new_state();
        Ok(NetworkRunner { dynamics, state, kernels })
    }

    /// The dynamics model.
    pub fn dynamics(&self) -> &DynamicsModel {
        &self.dynamics
    }
    /// Width of one frame's input vector.
    pub fn input_width(&self) -> usize {
        self.dynamics.input_width()
    }
    /// Width of one frame's output vector (after the decoder and denormalization, if any).
    pub fn output_width(&self) -> usize {
        self.dynamics.output_width()
    }
    /// True for raw-input files.
    pub fn is_raw(&self) -> bool {
        self.dynamics.is_raw()
    }

    /// One frame: normalizes `x` (width [`NetworkRunner::input_width`]), runs the network (advancing
    /// its recurrent state) and the decoder, and writes the output to `y` (width
    /// [`NetworkRunner::output_width`]). Nothing changes on error.
    pub fn step(&mut self, x: &[f32], y: &mut [f32]) -> Result<()> {
        self.dynamics.step_raw(&self.kernels, &mut self.state, x, y)
    }

    /// Several frames: `xs` holds `n` input vectors back to back, `ys` receives the `n` output
    /// vectors. Continues from the current state (call [`NetworkRunner::reset`] first for a new
    /// sequence). Every input is validated before the first frame runs; nothing changes on error.
    /// Returns `n`.
    pub fn run(&mut self, xs: &[f32], ys: &mut [f32]) -> Result<usize> {
        let (wi, wo) = (self.input_width(), self.output_width());
        if !xs.len().is_multiple_of(wi) {
            return Err(Error::InvalidArgument(format!(
                "network inputs: {} values is not a whole number of frames of {wi}",
                xs.len()
            )));
        }
        let n = xs.len() / wi;
        if ys.len() != n * wo {
            return Err(Error::Length {
                what: format!("network outputs ({n} frames of {wo})"),
                expected: n * wo,
                got: ys.len(),
            });
        }
        check_finite("network inputs", xs)?;
        for (x, y) in xs.chunks_exact(wi).zip(ys.chunks_exact_mut(wo)) {
            self.dynamics.step_raw(&self.kernels, &mut self.state, x, y)?;
        }
        Ok(n)
    }

    /// Clears the recurrent state (and any feature history): the next step starts a sequence.
    pub fn reset(&mut self) {
        self.state.reset();
    }

    /// The recurrent state of all layers (flat, layer order).
    pub fn state_values(&self) -> &[f32] {
        self.state.network().values()
    }

    /// The latent of the last step (the network's output before the decoder).
    pub fn latent(&self) -> &[f32] {
        self.state.latent()
    }
}
