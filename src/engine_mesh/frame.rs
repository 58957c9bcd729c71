//! Output frames: SMPL's axes and units and those of the engines that render the body.
//!
//! SMPL is y up, right-handed, metres; the body faces +z with its left side towards +x. Each
//! [`OutputFrame`] is a signed axis permutation times a scale, `C = s P`: engine coordinate `i` is
//! `s * sign_i * smpl[axis_i]`. So every conversion is exact in the signs and the permutation
//! (only the scale rounds), and the same formula serves points, directions (no scale), skinning
//! transforms (`T' = C T C^-1`) and the root transform helpers.
//!
//! A frame with the other handedness (`det P = -1`: Unity, Unreal) mirrors the mesh, which turns
//! counter-clockwise triangles clockwise: [`OutputFrame::engine_faces`] gives the faces with the
//! winding reversed, so that `(v1 - v0) x (v2 - v0)` of the converted positions points out of the
//! body again, which is the front-face rule of a left-handed engine (clockwise seen from the
//! camera) as it is of SMPL's (counter-clockwise).

use crate::body::rotation::{mat3_mul, rodrigues, Mat3};
use crate::error::{check_finite, Error, Result};

/// The coordinate frame of an engine's vertex data.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum OutputFrame {
    /// SMPL's own: y up, right-handed, metres (the body faces +z, its left towards +x).
    #[default]
    Smpl,
    /// Unity: y up, left-handed, metres (forward +z, right +x): `(x, y, z) -> (-x, y, z)`.
    Unity,
    /// Unreal: z up, left-handed, centimetres (forward +X, right +Y):
    /// `X = 100 z, Y = -100 x, Z = 100 y`.
    Unreal,
}

impl OutputFrame {
    /// Every frame, in the order of the C enumerators.
    pub const ALL: [OutputFrame; 3] = [OutputFrame::Smpl, OutputFrame::Unity, OutputFrame::Unreal];

    /// The frame's name (`smpl`, `unity`, `unreal`).
    pub fn name(self) -> &'static str {
        match self {
            OutputFrame::Smpl => "smpl",
            OutputFrame::Unity => "unity",
            OutputFrame::Unreal => "unreal",
        }
    }

    /// Engine units per metre (1, or 100 for Unreal's centimetres).
    pub fn scale(self) -> f32 {
        match self {
            OutputFrame::Unreal => 100.0,
            _ => 1.0,
        }
    }

    /// For each engine axis `i`: the SMPL axis it takes and its sign (`P[i][axis] = sign`).
    pub fn axes(self) -> [(usize, f32); 3] {
        match self {
            OutputFrame::Smpl => [(0, 1.0), (1, 1.0), (2, 1.0)],
            OutputFrame::Unity => [(0, -1.0), (1, 1.0), (2, 1.0)],
            OutputFrame::Unreal => [(2, 1.0), (0, -1.0), (1, 1.0)],
        }
    }

    /// True when the frame's handedness differs from SMPL's (so the winding must be reversed).
    pub fn flips_handedness(self) -> bool {
        !matches!(self, OutputFrame::Smpl)
    }

    /// The factors `s * sign_i` (points) or `sign_i` (directions) with their source axes.
    #[inline]
    pub(crate) fn factors(self, scaled: bool) -> [(usize, f32); 3] {
        let s = if scaled { self.scale() } else { 1.0 };
        self.axes().map(|(a, sign)| (a, sign * s))
    }

    /// A point (metres, SMPL frame) in this frame's axes and units.
    #[inline]
    pub fn point(self, p: [f32; 3]) -> [f32; 3] {
        self.factors(true).map(|(a, f)| f * p[a])
    }

    /// A direction (a normal, a velocity's direction) in this frame's axes: mirrored and
    /// permuted, not scaled (unit normals stay unit).
    #[inline]
    pub fn direction(self, d: [f32; 3]) -> [f32; 3] {
        self.factors(false).map(|(a, f)| f * d[a])
    }

    /// A point of this frame (engine units) back in SMPL's frame (metres): `C^-1 p`.
    pub fn point_to_smpl(self, p: [f32; 3]) -> [f32; 3] {
        let mut out = [0.0; 3];
        for (i, (a, sign)) in self.axes().into_iter().enumerate() {
            out[a] = sign * p[i] / self.scale();
        }
        out
    }

    /// A direction of this frame back in SMPL's frame: `P^T d`.
    pub fn direction_to_smpl(self, d: [f32; 3]) -> [f32; 3] {
        let mut out = [0.0; 3];
        for (i, (a, sign)) in self.axes().into_iter().enumerate() {
            out[a] = sign * d[i];
        }
        out
    }

    /// Converts points `[N, 3]` (SMPL frame, metres) into `out` (`[N, 3]`, this frame).
    pub fn convert_points(self, points: &[f32], out: &mut [f32]) -> Result<()> {
        convert_rows(self, points, out, true)
    }

    /// Converts directions `[N, 3]` (normals, offsets' directions) into `out` (`[N, 3]`).
    pub fn convert_directions(self, directions: &[f32], out: &mut [f32]) -> Result<()> {
        convert_rows(self, directions, out, false)
    }

    /// Converts row-major 4x4 transforms `[N, 16]` (skinning transforms: rest-pose points to
    /// posed points, SMPL frame) into `out`: `T' = C T C^-1`, so `T'` maps rest points converted
    /// with [`OutputFrame::point`] to posed points converted the same way. The rotation block
    /// becomes `P R P^T` (the scale cancels), the translation `s P t`.
    pub fn convert_transforms(self, transforms: &[f32], out: &mut [f32]) -> Result<()> {
        check_rows("transforms", transforms, out, 16)?;
        let axes = self.axes();
        let s = self.scale();
        for (t, o) in transforms.chunks_exact(16).zip(out.chunks_exact_mut(16)) {
            for (i, &(ai, si)) in axes.iter().enumerate() {
                for (j, &(aj, sj)) in axes.iter().enumerate() {
                    o[4 * i + j] = si * sj * t[4 * ai + aj];
                }
                o[4 * i + 3] = si * s * t[4 * ai + 3];
            }
            o[12..16].copy_from_slice(&t[12..16]);
        }
        Ok(())
    }

    /// The faces `[F, 3]` in this frame's winding: each triangle `(a, b, c)` becomes `(a, c, b)`
    /// when the frame flips handedness, else it is copied. Converted positions with these faces
    /// have `(v1 - v0) x (v2 - v0)` pointing out of the body, along the converted normals.
    pub fn engine_faces(self, faces: &[u32], out: &mut [u32]) -> Result<()> {
        if !faces.len().is_multiple_of(3) {
            return Err(Error::InvalidArgument(format!(
                "faces: {} indices, not whole triangles (a multiple of 3)",
                faces.len()
            )));
        }
        if out.len() < faces.len() {
            return Err(Error::BufferTooSmall {
                what: "faces out".into(),
                needed: faces.len(),
                got: out.len(),
            });
        }
        for (f, o) in faces.chunks_exact(3).zip(out.chunks_exact_mut(3)) {
            o.copy_from_slice(f);
            if self.flips_handedness() {
                o.swap(1, 2);
            }
        }
        Ok(())
    }

    /// A rotation matrix (row-major, acting on column vectors) of this frame's axes in SMPL's:
    /// `P^T R P`.
    fn rotation_to_smpl(self, r: &Mat3) -> Mat3 {
        let axes = self.axes();
        let mut out = [0.0; 9];
        for (i, &(ai, si)) in axes.iter().enumerate() {
            for (j, &(aj, sj)) in axes.iter().enumerate() {
                out[3 * ai + aj] = (si * sj) as f64 * r[3 * i + j];
            }
        }
        out
    }

    /// A rotation matrix of SMPL's axes in this frame's: `P R P^T`.
    fn rotation_from_smpl(self, r: &Mat3) -> Mat3 {
        let axes = self.axes();
        let mut out = [0.0; 9];
        for (i, &(ai, si)) in axes.iter().enumerate() {
            for (j, &(aj, sj)) in axes.iter().enumerate() {
                out[3 * i + j] = (si * sj) as f64 * r[3 * ai + aj];
            }
        }
        out
    }
}

/// The SMPL root of an engine root transform: the pose's root triple (axis-angle, radians) and
/// the translation (metres), see [`root_from_engine`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SmplRoot {
    /// The root joint's axis-angle rotation: `pose[0..3]`.
    pub axis_angle: [f32; 3],
    /// The global translation: `transl`.
    pub transl: [f32; 3],
}

/// Largest deviation of `R^T R` from the identity (and of `det R` from 1) accepted for an engine
/// rotation matrix: a rotation stored in f32 is orthonormal to about 1e-6.
pub const ROTATION_TOLERANCE: f64 = 1e-3;

/// Converts an engine root transform into SMPL's root pose and translation, so that the model
/// sees the root motion in its own frame (the dynamics depend on the world velocity and
/// orientation of the body: an engine must pass the world motion in, not move a standing body
/// rigidly afterwards).
///
/// `rotation` (row-major 3x3, acting on column vectors: `v' = R v`; Unreal's `FMatrix` is the
/// transpose) is the pelvis's world orientation relative to the rest pose, in `frame`'s axes;
/// `position` is the pelvis's world position in `frame`'s units; `rest_root` is the character's
/// rest-pose root joint (metres, [`crate::character::Character::rest_joints`]`[0..3]`). SMPL rotates
/// the root about that joint, so the pelvis lands at `rest_root + transl`: the result has
/// `axis_angle = log(P^T R P)` and `transl = C^-1 position - rest_root`. Stepping with them puts
/// the character's pelvis at `position` with orientation `rotation` (converted to `frame` with
/// [`OutputFrame::point`] and [`OutputFrame::convert_transforms`]): [`root_to_engine`] is the
/// inverse.
pub fn root_from_engine(
    frame: OutputFrame,
    rotation: &[f32; 9],
    position: [f32; 3],
    rest_root: [f32; 3],
) -> Result<SmplRoot> {
    check_finite("rotation", rotation)?;
    check_finite("position", &position)?;
    check_finite("rest_root", &rest_root)?;
    let r: Mat3 = rotation.map(|x| x as f64);
    check_rotation(&r)?;
    let p = frame.point_to_smpl(position);
    let axis_angle = axis_angle_of(&frame.rotation_to_smpl(&r));
    let transl = [0, 1, 2].map(|k| p[k] - rest_root[k]);
    Ok(SmplRoot { axis_angle, transl })
}

/// As [`root_from_engine`] with the rotation as a unit quaternion `(x, y, z, w)` in `frame`'s
/// axes (rotating `v` to `q v q^-1`: Unity's `Quaternion * Vector3`, Unreal's
/// `FQuat::RotateVector`); it is normalized first, and must not be zero.
pub fn root_from_engine_quaternion(
    frame: OutputFrame,
    quaternion: [f32; 4],
    position: [f32; 3],
    rest_root: [f32; 3],
) -> Result<SmplRoot> {
    check_finite("quaternion", &quaternion)?;
    let q = quaternion.map(|x| x as f64);
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if n < 1e-6 {
        return Err(Error::InvalidArgument(format!(
            "quaternion: length {n}, not a rotation (a unit quaternion (x, y, z, w) is expected)"
        )));
    }
    let [x, y, z, w] = q.map(|c| c / n);
    let r: [f32; 9] = [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - z * w),
        2.0 * (x * z + y * w),
        2.0 * (x * y + z * w),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - x * w),
        2.0 * (x * z - y * w),
        2.0 * (y * z + x * w),
        1.0 - 2.0 * (x * x + y * y),
    ]
    .map(|v| v as f32);
    root_from_engine(frame, &r, position, rest_root)
}

/// The inverse of [`root_from_engine`]: the engine root transform (pelvis world rotation,
/// row-major 3x3 in `frame`'s axes, and pelvis world position in `frame`'s units) of SMPL's root
/// pose triple `axis_angle` and translation `transl` for a character whose rest root joint is
/// `rest_root`.
pub fn root_to_engine(
    frame: OutputFrame,
    axis_angle: [f32; 3],
    transl: [f32; 3],
    rest_root: [f32; 3],
) -> Result<([f32; 9], [f32; 3])> {
    check_finite("axis_angle", &axis_angle)?;
    check_finite("transl", &transl)?;
    check_finite("rest_root", &rest_root)?;
    let r = frame.rotation_from_smpl(&rodrigues(axis_angle));
    let pelvis = [0, 1, 2].map(|k| rest_root[k] + transl[k]);
    Ok((r.map(|x| x as f32), frame.point(pelvis)))
}

/// Fails unless `r` is a rotation (orthonormal, determinant +1) within [`ROTATION_TOLERANCE`].
fn check_rotation(r: &Mat3) -> Result<()> {
    let rt = [r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8]];
    let rtr = mat3_mul(&rt, r);
    let off =
        (0..9).map(|i| (rtr[i] - if i % 4 == 0 { 1.0 } else { 0.0 }).abs()).fold(0.0f64, f64::max);
    let det = r[0] * (r[4] * r[8] - r[5] * r[7]) - r[1] * (r[3] * r[8] - r[5] * r[6])
        + r[2] * (r[3] * r[7] - r[4] * r[6]);
    if off > ROTATION_TOLERANCE || (det - 1.0).abs() > ROTATION_TOLERANCE {
        return Err(Error::InvalidArgument(format!(
            "rotation: not a rotation matrix (|R^T R - I| = {off:.2e}, det = {det:.6}; a \
             row-major orthonormal 3x3 with determinant +1 is expected, within {ROTATION_TOLERANCE})"
        )));
    }
    Ok(())
}

/// The axis-angle vector (radians, angle in `0..=pi`) of a rotation matrix.
pub(crate) fn axis_angle_of(r: &Mat3) -> [f32; 3] {
    // The skew part: 2 sin(angle) * axis; the trace: 1 + 2 cos(angle).
    let v = [r[7] - r[5], r[2] - r[6], r[3] - r[1]];
    let s = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let cos = (r[0] + r[4] + r[8] - 1.0) / 2.0;
    let angle = (s / 2.0).atan2(cos);
    if angle < 1e-7 {
        // Near the identity, axis * angle = v / 2 to first order.
        return v.map(|x| (x / 2.0) as f32);
    }
    if cos > -0.9 {
        return v.map(|x| (x / s * angle) as f32);
    }
    // Angle near pi, where v is small: the axis from the largest diagonal of
    // (R + R^T) / 2 = cos I + (1 - cos) a a^T, its sign from v.
    let k = (0..3).max_by(|&a, &b| r[4 * a].total_cmp(&r[4 * b])).unwrap_or(0);
    let mut axis = [0.0; 3];
    axis[k] = ((r[4 * k] - cos) / (1.0 - cos)).max(0.0).sqrt();
    for j in 0..3 {
        if j != k {
            axis[j] = (r[3 * k + j] + r[3 * j + k]) / (2.0 * (1.0 - cos) * axis[k]);
        }
    }
    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    let sign = if axis[0] * v[0] + axis[1] * v[1] + axis[2] * v[2] < 0.0 { -1.0 } else { 1.0 };
    axis.map(|x| (sign * x / n * angle) as f32)
}

fn check_rows(what: &str, input: &[f32], out: &[f32], width: usize) -> Result<()> {
    if !input.len().is_multiple_of(width) {
        return Err(Error::InvalidArgument(format!(
            "{what}: {} values, not whole rows of {width}",
            input.len()
        )));
    }
    if out.len() < input.len() {
        return Err(Error::BufferTooSmall {
            what: format!("{what} out"),
            needed: input.len(),
            got: out.len(),
        });
    }
    Ok(())
}

fn convert_rows(frame: OutputFrame, input: &[f32], out: &mut [f32], scaled: bool) -> Result<()> {
    check_rows(if scaled { "points" } else { "directions" }, input, out, 3)?;
    let f = frame.factors(scaled);
    for (p, o) in input.chunks_exact(3).zip(out.chunks_exact_mut(3)) {
        for (o, &(a, k)) in o.iter_mut().zip(&f) {
            *o = k * p[a];
        }
    }
    Ok(())
}
