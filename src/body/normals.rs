//! Per-vertex normals: area-weighted, unit length.

/// Writes the area-weighted unit normal of every vertex of `positions` (`[V, 3]`) into `out`
/// (`[V, 3]`): the sum of the (unnormalized, so area-weighted) face normals of the triangles
/// around the vertex, normalized. A vertex in no triangle, or whose normals cancel, gets zero.
///
/// Triangles are counter-clockwise, so normals point outwards; indices must be `< V`.
pub fn vertex_normals(positions: &[f32], triangles: &[[u32; 3]], out: &mut [f32]) {
    assert_eq!(positions.len(), out.len());
    out.fill(0.0);
    let p = |i: u32| {
        let i = i as usize * 3;
        [positions[i], positions[i + 1], positions[i + 2]]
    };
    for t in triangles {
        let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
        let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let n = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        for &i in t {
            let o = &mut out[i as usize * 3..i as usize * 3 + 3];
            for k in 0..3 {
                o[k] += n[k];
            }
        }
    }
    for o in out.chunks_exact_mut(3) {
        let len = (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt();
        if len > 0.0 && len.is_finite() {
            for x in o.iter_mut() {
                *x /= len;
            }
        } else {
            o.fill(0.0);
        }
    }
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
