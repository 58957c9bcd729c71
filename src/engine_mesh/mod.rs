//! Engine meshes and output frames: a character's outputs in the layout a game engine renders.
//!
//! - [`VertexRemap`]: an engine mesh's vertices (split at UV seams and hard edges) as copies of
//!   the model's, for writing any per-vertex output in the engine's vertex order.
//! - [`write_vertex_buffer`] / [`EngineMeshWriter`]: positions and normals straight into an
//!   interleaved engine vertex buffer ([`VertexLayout`]: stride, byte offsets, f32 or f16), with
//!   the optional remap, in an [`OutputFrame`], without an intermediate copy.
//! - [`OutputFrame`]: SMPL's frame (y up, right-handed, metres) and Unity's and Unreal's, with
//!   the conversions of points, directions, skinning transforms and face winding, and
//!   [`root_from_engine`]: an engine root transform as SMPL's root pose and translation (the
//!   model must see the world motion, so the engine's root motion goes in through the pose).
//!
//! Everything here reads a [`crate::character::Character`]'s public outputs; nothing changes a
//! character.

pub(crate) mod buffer;
mod frame;
mod remap;
#[cfg(all(test, feature = "demo"))]
mod tests;

pub use buffer::{
    write_vertex_buffer, Attribute, EngineMeshWriter, ScalarFormat, VertexLayout, MAX_STRIDE,
};
pub use frame::{
    root_from_engine, root_from_engine_quaternion, root_to_engine, OutputFrame, SmplRoot,
    ROTATION_TOLERANCE,
};
pub use remap::VertexRemap;
