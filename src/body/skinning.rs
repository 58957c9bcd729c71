//! The transform chain and sparse linear blend skinning (smplx's `batch_rigid_transform` and `lbs`).

use super::rotation::{mat3_mul, Mat3};
use crate::kernels::Csr;

/// A row-major 3x4 affine transform `[R | t]`.
pub type Affine = [f64; 12];

/// Walks the kinematic tree: `globals[j] = globals[parent] * [R_j | J_j - J_parent]` (the root
/// uses `J_0` itself), then turns each into the skinning transform `[R_g | t_g - R_g J_j]` that
/// maps rest-pose points to posed points (without the global translation).
///
/// `parents` must be validated (`parents[j] < j`); `rest_joints` is `[J, 3]`.
pub fn transform_chain(
    parents: &[i32],
    rotations: &[Mat3],
    rest_joints: &[f32],
    globals: &mut [Affine],
    skinning: &mut [Affine],
) {
    let joint = |j: usize| {
        [rest_joints[3 * j] as f64, rest_joints[3 * j + 1] as f64, rest_joints[3 * j + 2] as f64]
    };
    for j in 0..parents.len() {
        let r = &rotations[j];
        let jj = joint(j);
        let g = if parents[j] < 0 {
            [r[0], r[1], r[2], jj[0], r[3], r[4], r[5], jj[1], r[6], r[7], r[8], jj[2]]
        } else {
            let p = parents[j] as usize;
            let jp = joint(p);
            let t = [jj[0] - jp[0], jj[1] - jp[1], jj[2] - jp[2]];
            let pg = globals[p];
            let pr = [pg[0], pg[1], pg[2], pg[4], pg[5], pg[6], pg[8], pg[9], pg[10]];
            let rg = mat3_mul(&pr, r);
            let mut g = [0.0; 12];
            for i in 0..3 {
                g[4 * i..4 * i + 3].copy_from_slice(&rg[3 * i..3 * i + 3]);
                g[4 * i + 3] =
                    pr[3 * i] * t[0] + pr[3 * i + 1] * t[1] + pr[3 * i + 2] * t[2] + pg[4 * i + 3];
            }
            g
        };
        globals[j] = g;
        let mut a = g;
        for i in 0..3 {
            a[4 * i + 3] -= g[4 * i] * jj[0] + g[4 * i + 1] * jj[1] + g[4 * i + 2] * jj[2];
        }
        skinning[j] = a;
    }
}

/// Sparse linear blend skinning (scalar reference, [`crate::kernels::scalar::lbs`]): for each
/// vertex `v`, `out_v = (sum_k w_vk A_{j_vk}) [rest_v; 1] + transl`, with `transforms` the J
/// skinning transforms as row-major 3x4 f32 (`[J * 12]`), `rest` and `out` `[V, 3]`. The step
/// uses [`crate::kernels::Kernels::lbs`], the SIMD version of the same.
pub fn lbs(skinning: &Csr, transforms: &[f32], rest: &[f32], transl: [f32; 3], out: &mut [f32]) {
    crate::kernels::scalar::lbs(skinning, transforms, rest, transl, out)
}
