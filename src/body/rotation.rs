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

/// Per-joint interpolation of two poses (`a`, `b`: J axis-angle triples) at `t` in `[0, 1]`, the
/// pose resampling of [`crate::character::Character::advance`] and of motion files: each joint's
/// rotation is a quaternion slerp on the shortest arc (a normalized lerp when the two rotations are
/// within about 1.8 degrees), in f64, rounded to f32. `t == 0` gives `a` and `t == 1` gives `b`
/// exactly. Lengths: `a`, `b` and `out` equal, a multiple of 3 (checked by the callers).
///
/// **Which axis-angle.** A rotation by `theta` about unit axis `k` is also `(theta + 2 pi n) k`
/// for every integer `n`, and the research features read the numbers, not the rotation (a jump
/// between two of them is a velocity spike). The inputs' convention carries through: when both
/// inputs are principal (`|r| <= pi`, within [`PRINCIPAL_SLACK`]) so is the result, and
/// otherwise (a sequence written continuously past pi, such as an accumulated root yaw) the
/// result is the one nearest the componentwise lerp `(1 - t) a + t b`, so it stays on the
/// inputs' branch instead of jumping by 2 pi. Ties (within 1e-9 of a turn) go to the principal
/// vector.
pub fn interpolate_pose(a: &[f32], b: &[f32], t: f64, out: &mut [f32]) {
    debug_assert!(a.len() == b.len() && a.len() == out.len() && a.len().is_multiple_of(3));
    if t == 0.0 {
        out.copy_from_slice(a);
        return;
    }
    if t == 1.0 {
        out.copy_from_slice(b);
        return;
    }
    for ((ra, rb), o) in a.chunks_exact(3).zip(b.chunks_exact(3)).zip(out.chunks_exact_mut(3)) {
        let qa = quaternion(ra);
        let mut qb = quaternion(rb);
        let mut d: f64 = (0..4).map(|i| qa[i] * qb[i]).sum();
        if d < 0.0 {
            qb = qb.map(|v| -v);
            d = -d;
        }
        let d = d.min(1.0);
        let mut q = [0.0f64; 4];
        if d > 0.9995 {
            for i in 0..4 {
                q[i] = (1.0 - t) * qa[i] + t * qb[i];
            }
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            q = q.map(|v| v / n);
        } else {
            let w0 = d.acos();
            let (sa, sb, s) = (((1.0 - t) * w0).sin(), (t * w0).sin(), w0.sin());
            for i in 0..4 {
                q[i] = (sa * qa[i] + sb * qb[i]) / s;
            }
        }
        if q[0] < 0.0 {
            q = q.map(|v| -v);
        }
        let s = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        let near = (!(is_principal(ra) && is_principal(rb)))
            .then(|| std::array::from_fn(|i| (1.0 - t) * f64::from(ra[i]) + t * f64::from(rb[i])));
        let r = nearest_axis_angle([q[1], q[2], q[3]], s, 2.0 * s.atan2(q[0]), near);
        for i in 0..3 {
            o[i] = r[i] as f32;
        }
    }
}

/// How far past pi an input's angle may lie and still count as principal: 1e-6 rad, above the
/// f32 rounding of pi (8.7e-8 rad beyond it).
pub const PRINCIPAL_SLACK: f64 = 1e-6;

/// How close to half a turn between two branches counts as a tie (1e-9 turns, 6e-9 rad).
const TIE_TURNS: f64 = 1e-9;

/// Whether axis-angle `r` is principal: `|r| <= pi` (within [`PRINCIPAL_SLACK`]).
fn is_principal(r: &[f32]) -> bool {
    let n2: f64 = r.iter().map(|&x| f64::from(x) * f64::from(x)).sum();
    n2.sqrt() <= std::f64::consts::PI + PRINCIPAL_SLACK
}

/// The axis-angle vector of the rotation with quaternion vector part `v` (`|v| == s`, `w >= 0`,
/// principal angle `theta` in `[0, pi]`): the principal one without `near`, else the one nearest
/// `near`, `(theta + 2 pi n) v / s` for the integer `n` that brings it closest (0 on a tie,
/// within [`TIE_TURNS`]). The identity (`s == 0`) has no axis: it is `0`, or `2 pi n` times the
/// direction of `near` when that is nearer.
fn nearest_axis_angle(v: [f64; 3], s: f64, theta: f64, near: Option<[f64; 3]>) -> [f64; 3] {
    use std::f64::consts::TAU;
    // The principal vector, computed as before the branch rule existed (the same bits, also the
    // sign of a zero).
    let principal = || if s == 0.0 { v.map(|x| 0.0 * x) } else { v.map(|x| (theta / s) * x) };
    let Some(near) = near else { return principal() };
    let (axis, theta) = if s == 0.0 {
        let n = near.iter().map(|x| x * x).sum::<f64>().sqrt();
        if n == 0.0 {
            return principal();
        }
        (near.map(|x| x / n), 0.0)
    } else {
        (v.map(|x| x / s), theta)
    };
    // Along the axis, the candidates are theta + 2 pi n; `near` projects onto it at `along`.
    let along: f64 = (0..3).map(|i| near[i] * axis[i]).sum();
    let turns = (along - theta) / TAU;
    // Ties (and near ties: different libms, or f64 rounding, must not pick different branches for
    // the same inputs) keep the principal vector.
    if turns.abs() <= 0.5 + TIE_TURNS {
        return principal();
    }
    let angle = theta + TAU * turns.round();
    axis.map(|x| x * angle)
}

/// Linear interpolation of two translations (or any values) at `t` in `[0, 1]`, in f64, rounded
/// to f32; `t == 0` gives `a` and `t == 1` gives `b` exactly.
pub fn interpolate_translation(a: &[f32], b: &[f32], t: f64, out: &mut [f32]) {
    debug_assert!(a.len() == b.len() && a.len() == out.len());
    if t == 0.0 {
        out.copy_from_slice(a);
    } else if t == 1.0 {
        out.copy_from_slice(b);
    } else {
        for ((&x, &y), o) in a.iter().zip(b).zip(out.iter_mut()) {
            let (x, y) = (f64::from(x), f64::from(y));
            *o = (x + t * (y - x)) as f32;
        }
    }
}

/// The unit quaternion `(w, x, y, z)` of an axis-angle triple, in f64.
fn quaternion(r: &[f32]) -> [f64; 4] {
    let v = [f64::from(r[0]), f64::from(r[1]), f64::from(r[2])];
    let theta = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if theta == 0.0 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let (s, c) = (0.5 * theta).sin_cos();
    let k = s / theta;
    [c, k * v[0], k * v[1], k * v[2]]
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
