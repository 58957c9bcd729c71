//! Per-vertex normals: area-weighted, unit length.

/// Writes the area-weighted unit normal of every vertex of `positions` (`[V, 3]`) into `out`
/// (`[V, 3]`): the sum of the (unnormalized, so area-weighted) face normals of the triangles
/// around the vertex, normalized. A vertex in no triangle, or whose normals cancel, gets zero.
///
/// Triangles are counter-clockwise, so normals point outwards; indices must be `< V`. This is
/// the scalar reference ([`crate::kernels::scalar::vertex_normals`]);
/// [`crate::kernels::Kernels::vertex_normals`] is the SIMD version (bit-identical).
pub fn vertex_normals(positions: &[f32], triangles: &[[u32; 3]], out: &mut [f32]) {
    crate::kernels::scalar::vertex_normals(positions, triangles, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tetrahedron_normals_point_outwards() {
        // A CCW (outward) tetrahedron around its centroid.
        let p = [1.0, 1.0, 1.0, -1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0, -1.0];
        let t = [[0, 1, 3], [0, 2, 1], [0, 3, 2], [1, 2, 3]];
        let mut n = [0.0f32; 12];
        vertex_normals(&p, &t, &mut n);
        for v in 0..4 {
            let (nv, pv) = (&n[3 * v..3 * v + 3], &p[3 * v..3 * v + 3]);
            let len: f32 = nv.iter().map(|x| x * x).sum::<f32>().sqrt();
            assert!((len - 1.0).abs() < 1e-6);
            // Regular tetrahedron: the vertex normal is the direction of the vertex.
            for k in 0..3 {
                assert!((nv[k] - pv[k] / 3f32.sqrt()).abs() < 1e-6, "{n:?}");
            }
        }
    }
}
