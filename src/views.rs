//! `ndarray` views of a character's outputs (cargo feature `ndarray`, off by default), so that a
//! Rust caller gets the shapes without reshaping slices by hand. The views borrow the
//! character's buffers: no copy.

use crate::character::Character;
use ndarray::{ArrayView2, ArrayView3};

/// A `[rows, width]` view of a row-major buffer the character sized itself.
fn rows<const W: usize>(values: &[f32]) -> ArrayView2<'_, f32> {
    ArrayView2::from_shape((values.len() / W, W), values).expect("the buffer is whole rows")
}

impl Character {
    /// The posed vertices of the last step, shape `(V, 3)`.
    pub fn vertices_array(&self) -> ArrayView2<'_, f32> {
        rows::<3>(self.vertices())
    }
    /// The posed joints of the last step, shape `(J, 3)`.
    pub fn joints_array(&self) -> ArrayView2<'_, f32> {
        rows::<3>(self.joints())
    }
    /// The dynamic offsets of the last step (rest pose), shape `(V, 3)`.
    pub fn dynamic_offsets_array(&self) -> ArrayView2<'_, f32> {
        rows::<3>(self.dynamic_offsets())
    }
    /// The rest offsets of the last step (pose correctives plus dynamic offsets), shape `(V, 3)`.
    pub fn rest_offsets_array(&self) -> ArrayView2<'_, f32> {
        rows::<3>(self.rest_offsets())
    }
    /// The skinning transforms of the last step, shape `(J, 4, 4)`, row-major 4x4 matrices.
    pub fn skinning_transforms_array(&self) -> ArrayView3<'_, f32> {
        let t = self.skinning_transforms();
        ArrayView3::from_shape((t.len() / 16, 4, 4), t).expect("the buffer is whole 4x4 matrices")
    }
}

#[cfg(all(test, feature = "demo"))]
mod tests {
    use crate::character::Character;
    use crate::model::Model;
    use std::sync::Arc;

    #[test]
    fn views_have_the_output_shapes_and_values() {
        let model = Arc::new(Model::demo());
        let mut ch = Character::new(Arc::clone(&model), &[0.4]).unwrap();
        let pose: Vec<f32> = (0..72).map(|i| 0.1 * (i as f32 * 0.7).sin()).collect();
        ch.step(&pose, &[0.1, 0.2, 0.3]).unwrap();
        let (v, j) = (model.num_vertices(), model.num_joints());
        let verts = ch.vertices_array();
        assert_eq!(verts.dim(), (v, 3));
        assert_eq!(verts[[v - 1, 2]], ch.vertices()[3 * v - 1]);
        assert_eq!(verts[[10, 1]], ch.vertices()[31]);
        assert_eq!(ch.joints_array().dim(), (j, 3));
        assert_eq!(ch.joints_array()[[5, 0]], ch.joints()[15]);
        assert_eq!(ch.dynamic_offsets_array().dim(), (v, 3));
        assert_eq!(ch.rest_offsets_array()[[7, 2]], ch.rest_offsets()[23]);
        let t = ch.skinning_transforms_array();
        assert_eq!(t.dim(), (j, 4, 4));
        assert_eq!(t[[3, 1, 3]], ch.skinning_transforms()[3 * 16 + 4 + 3]);
        assert_eq!(t[[j - 1, 3, 3]], 1.0);
        // A transform maps a rest joint's position plus translation like the flat matrix does.
        let m = t.slice(ndarray::s![2, 0..3, 3]);
        assert_eq!(
            m.to_vec(),
            ch.skinning_transforms()[2 * 16..2 * 16 + 12]
                .iter()
                .skip(3)
                .step_by(4)
                .copied()
                .collect::<Vec<_>>()
        );
    }
}
