//! Rotations as smplx computes them: Rodrigues' formula with smplx's epsilon, and the pose feature.
//!
//! Per-joint math runs in f64 (it is 24 small matrices per frame); the per-vertex work that uses
//! it is f32.

/// smplx's epsilon, added to every component of an axis-angle vector before taking its norm.
pub const RODRIGUES_EPS: f64 = 1e-8;

/// A row-major 3x3 rotation matrix.
pub type Mat3 = [f64; 9];

/// The 3x3 identity.
pub const IDENTITY: Mat3 = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

/// The rotation matrix of axis-angle `r`, exactly as smplx's `batch_rodrigues`:
/// `theta = |r + eps|`, `k = r / theta`, `R = I + sin(theta) K + (1 - cos(theta)) K^2`.
///
/// (The epsilon keeps the zero rotation finite: then `k = 0` and `R = I`. Note that `k` is only a
/// unit vector up to that epsilon, which is what smplx computes.)
pub fn rodrigues(r: [f32; 3]) -> Mat3 {
    let (x, y, z) = (r[0] as f64, r[1] as f64, r[2] as f64);
    let (ex, ey, ez) = (x + RODRIGUES_EPS, y + RODRIGUES_EPS, z + RODRIGUES_EPS);
    let theta = (ex * ex + ey * ey + ez * ez).sqrt();
    let (kx, ky, kz) = (x / theta, y / theta, z / theta);
    let (s, c1) = (theta.sin(), 1.0 - theta.cos());
    // K = [[0, -kz, ky], [kz, 0, -kx], [-ky, kx, 0]]; K^2 = k k^T - |k|^2 I.
    let k = [0.0, -kz, ky, kz, 0.0, -kx, -ky, kx, 0.0];
    let kk = mat3_mul(&k, &k);
    let mut out = IDENTITY;
    for i in 0..9 {
        out[i] += s * k[i] + c1 * kk[i];
    }
    out
}

/// `a b` for row-major 3x3 matrices.
#[inline]
pub fn mat3_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [0.0; 9];
    for i in 0..3 {
        for j in 0..3 {
            out[i * 3 + j] = (0..3).map(|k| a[i * 3 + k] * b[k * 3 + j]).sum();
        }
    }
    out
}

/// Fills `rotations[j]` with the matrix of joint `j`'s axis-angle `pose[3j..3j+3]`.
pub fn pose_rotations(pose: &[f32], rotations: &mut [Mat3]) {
    for (rot, r) in rotations.iter_mut().zip(pose.chunks_exact(3)) {
        *rot = rodrigues([r[0], r[1], r[2]]);
    }
}

/// The pose feature: `(R_j - I)` for joints `1..J`, each flattened row-major, joint by joint
/// (`out.len() == 9 (J - 1)`).
pub fn pose_feature(rotations: &[Mat3], out: &mut [f32]) {
    for (o, rot) in out.chunks_exact_mut(9).zip(rotations.iter().skip(1)) {
        for i in 0..9 {
            o[i] = (rot[i] - IDENTITY[i]) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &Mat3, b: &Mat3, tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
    }

    #[test]
    fn zero_rotation_is_identity() {
        assert_eq!(rodrigues([0.0; 3]), IDENTITY);
    }

    #[test]
    fn quarter_turn_about_z() {
        let r = rodrigues([0.0, 0.0, std::f32::consts::FRAC_PI_2]);
        let expected = [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
        assert!(close(&r, &expected, 1e-7), "{r:?}");
    }

    #[test]
    fn is_orthonormal_for_large_angles() {
        for r in [[3.0f32, -1.0, 0.5], [0.0, 3.1, 0.0], [1e-6, 0.0, 0.0]] {
            let m = rodrigues(r);
            let mt = [m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8]];
            assert!(close(&mat3_mul(&m, &mt), &IDENTITY, 1e-6), "{r:?}");
        }
    }
}
