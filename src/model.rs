//! A loaded model: a body (plus, later, optional dynamics), immutable and shared between
//! characters through an `Arc`.

use crate::body::BodyModel;
use crate::error::{Error, Result};
use crate::kernels::{Isa, Kernels};
use std::path::Path;

/// Options for loading a model. `Default` gives the usual choice.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ModelParams {
    /// The instruction-set level of the kernels; `None` picks the best one available.
    pub isa: Option<Isa>,
}

/// A body model ready for characters: validated, immutable, `Send + Sync`.
#[derive(Debug)]
pub struct Model {
    body: BodyModel,
    kernels: Kernels,
}

fn kernels_for(params: &ModelParams) -> Result<Kernels> {
    match params.isa {
        None | Some(Isa::Scalar) => Ok(Kernels::scalar()),
        Some(isa) => Err(Error::Unsupported(format!("kernel level {isa:?} is not available"))),
    }
}

impl Model {
    /// A model of an already built body (validated here).
    pub fn from_body(body: BodyModel, params: &ModelParams) -> Result<Model> {
        body.validate()?;
        Ok(Model { body, kernels: kernels_for(params)? })
    }

    /// The embedded demo body ([`crate::body::demo::demo_body`]) with default parameters.
    pub fn demo() -> Model {
        Model { body: crate::body::demo::demo_body(), kernels: Kernels::scalar() }
    }

    /// Loads the body file at `body_path`, or the embedded demo body when `None`.
    pub fn load(body_path: Option<&Path>, params: &ModelParams) -> Result<Model> {
        let body = match body_path {
            Some(p) => BodyModel::load(p)?,
            None => crate::body::demo::demo_body(),
        };
        Model::from_body(body, params)
    }

    /// Loads the body file at `body_path` (the embedded demo body when `None`), without dynamics.
    pub fn load_body(body_path: Option<&Path>, params: &ModelParams) -> Result<Model> {
        Model::load(body_path, params)
    }

    /// A model of the bytes of a body file, without dynamics.
    pub fn from_body_bytes(body_bytes: &[u8], params: &ModelParams) -> Result<Model> {
        Model::from_bytes(body_bytes, params)
    }

    /// A model from the bytes of a body file.
    pub fn from_bytes(body_bytes: &[u8], params: &ModelParams) -> Result<Model> {
        Model::from_body(BodyModel::from_bytes(body_bytes)?, params)
    }

    /// The body model.
    pub fn body(&self) -> &BodyModel {
        &self.body
    }
    /// The kernels every stage of this model runs with.
    pub fn kernels(&self) -> &Kernels {
        &self.kernels
    }
    /// Number of vertices V.
    pub fn num_vertices(&self) -> usize {
        self.body.num_vertices()
    }
    /// Number of joints J (a pose has 3 J numbers).
    pub fn num_joints(&self) -> usize {
        self.body.num_joints()
    }
    /// Number of shape coefficients a character takes: betas plus expression coefficients (B + E).
    pub fn num_betas(&self) -> usize {
        self.body.num_shape_coeffs()
    }
    /// Number of triangles F.
    pub fn num_faces(&self) -> usize {
        self.body.num_faces()
    }
    /// The triangles, counter-clockwise.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.body.triangles
    }
}
