//! The vertex remap: an engine mesh's vertices as copies of the model's.
//!
//! Engine meshes split vertices at UV seams and hard edges, so an engine mesh has more vertices
//! than the model, each a copy of one model vertex. A [`VertexRemap`] holds the map engine vertex
//! -> model vertex, validated once, and writes any per-vertex output (`[V, 3]`) in the engine's
//! vertex order (`[E, 3]`).

use crate::character::Character;
use crate::error::{Error, Result};
use crate::model::Model;

/// The map engine vertex -> model vertex of an engine mesh. Immutable once made: share it
/// between threads and characters (`Send + Sync`; wrap it in an `Arc`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VertexRemap {
    /// Model vertex of each engine vertex, each `< model_vertices`.
    indices: Vec<u32>,
    /// V of the model the map was made for.
    model_vertices: usize,
}

impl VertexRemap {
    /// The remap of an engine mesh of `model`: `indices[e]` is the model vertex engine vertex `e`
    /// copies. Fails if `indices` is empty or an index is not a vertex of the model.
    pub fn new(model: &Model, indices: &[u32]) -> Result<VertexRemap> {
        VertexRemap::for_vertices(model.num_vertices(), indices)
    }

    /// As [`VertexRemap::new`] for a model of `model_vertices` vertices.
    pub fn for_vertices(model_vertices: usize, indices: &[u32]) -> Result<VertexRemap> {
        if indices.is_empty() {
            return Err(Error::InvalidArgument(
                "vertex remap indices: empty (one model vertex per engine vertex is needed)".into(),
            ));
        }
        if let Some(e) = indices.iter().position(|&i| i as usize >= model_vertices) {
            return Err(Error::InvalidArgument(format!(
                "vertex remap indices: engine vertex {e} maps to model vertex {}, out of range \
                 0..{model_vertices}",
                indices[e]
            )));
        }
        Ok(VertexRemap { indices: indices.to_vec(), model_vertices })
    }

    /// Number of engine vertices E.
    pub fn len(&self) -> usize {
        self.indices.len()
    }

    /// False: a remap has at least one engine vertex.
    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }

    /// Number of model vertices V the map was made for.
    pub fn num_model_vertices(&self) -> usize {
        self.model_vertices
    }

    /// The model vertex of each engine vertex.
    pub fn indices(&self) -> &[u32] {
        &self.indices
    }

    /// Fails unless `v`, a model's vertex count, is the one the map was made for.
    pub fn check_model(&self, v: usize) -> Result<()> {
        if v != self.model_vertices {
            return Err(Error::Mismatch(format!(
                "vertex remap: made for a model of {} vertices, used with one of {v}",
                self.model_vertices
            )));
        }
        Ok(())
    }

    /// Writes the rows of `values` (`[V, 3]`, a model's per-vertex output) in engine order into
    /// `out` (at least `[E, 3]`): `out[e] = values[indices[e]]`. Does not allocate.
    pub fn gather(&self, values: &[f32], out: &mut [f32]) -> Result<()> {
        if values.len() != 3 * self.model_vertices {
            return Err(Error::Length {
                what: "vertex remap input ([V, 3])".into(),
                expected: 3 * self.model_vertices,
                got: values.len(),
            });
        }
        let n = 3 * self.len();
        if out.len() < n {
            return Err(Error::BufferTooSmall {
                what: "remapped out".into(),
                needed: n,
                got: out.len(),
            });
        }
        for (o, &m) in out[..n].chunks_exact_mut(3).zip(&self.indices) {
            let m = 3 * m as usize;
            o.copy_from_slice(&values[m..m + 3]);
        }
        Ok(())
    }

    /// The posed vertices of `character`'s last step in engine order, into `out` (`[E, 3]`).
    pub fn vertices(&self, character: &Character, out: &mut [f32]) -> Result<()> {
        self.check_model(character.model().num_vertices())?;
        self.gather(character.vertices(), out)
    }

    /// The dynamic offsets of `character`'s last step in engine order, into `out` (`[E, 3]`).
    pub fn dynamic_offsets(&self, character: &Character, out: &mut [f32]) -> Result<()> {
        self.check_model(character.model().num_vertices())?;
        self.gather(character.dynamic_offsets(), out)
    }

    /// The normals of `character`'s last step in engine order, into `out` (`[E, 3]`): the model
    /// mesh's normals (smooth across the engine's seams), computed or taken from the
    /// character's cache. Needs `&mut` for that cache; [`crate::engine_mesh::EngineMeshWriter`]
    /// does the same from a `&Character` with its own scratch.
    pub fn normals(&self, character: &mut Character, out: &mut [f32]) -> Result<()> {
        self.check_model(character.model().num_vertices())?;
        self.gather(character.normals(), out)
    }
}
