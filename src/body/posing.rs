//! The SMPL forward pass of one character: the shape blend shapes once per set of betas
//! ([`ShapedBody`]), then per frame the pose blend shapes, the optional rest-pose offsets, the
//! transform chain and skinning ([`PosedBody`]).
//!
//! [`PosedBody::pose`] is the one entry point for a whole frame. It runs three stages, which a
//! batch step calls one by one so that it can compute the pose blend shapes of many characters as
//! one matrix product: [`PosedBody::set_pose`] (joint rotations and pose feature),
//! [`PosedBody::pose_correctives`] (the pose blend shapes, into [`PosedBody::rest_offsets_mut`])
//! and [`PosedBody::finish`] (plus the rest offsets, transform chain, skinning).
//!
//! Every buffer is allocated once in the constructors; posing allocates nothing. Inputs are
//! validated by the caller (the character): these functions only check lengths by assertion.

use super::rotation::{self, Mat3};
use super::{normals, skinning, BodyModel};
use crate::kernels::Kernels;

/// A body shaped by one set of shape coefficients: `v_shaped = T + shape_dirs . betas` and the
/// rest joints `J_regressor v_shaped`, cached until the betas change.
#[derive(Clone, Debug, PartialEq)]
pub struct ShapedBody {
    /// Shape coefficients, B + E, zero padded.
    betas: Vec<f32>,
    /// Shaped template, `[V, 3]`.
    v_shaped: Vec<f32>,
    /// Rest joints, `[J, 3]`.
    rest_joints: Vec<f32>,
}

impl ShapedBody {
    /// The buffers for `body`, shaped by `betas` (at most `body.num_shape_coeffs()` values,
    /// missing ones zero; finiteness is the caller's check).
    pub fn new(kernels: &Kernels, body: &BodyModel, betas: &[f32]) -> ShapedBody {
        let mut shaped = ShapedBody {
            betas: vec![0.0; body.num_shape_coeffs()],
            v_shaped: vec![0.0; 3 * body.num_vertices()],
            rest_joints: vec![0.0; 3 * body.num_joints()],
        };
        shaped.set_betas(kernels, body, betas);
        shaped
    }

    /// Reshapes with `betas` (at most B + E values, missing ones zero).
    ///
    /// # Panics
    /// If `betas` is longer than the body's shape coefficients.
    pub fn set_betas(&mut self, kernels: &Kernels, body: &BodyModel, betas: &[f32]) {
        self.betas.fill(0.0);
        self.betas[..betas.len()].copy_from_slice(betas);
        self.v_shaped.copy_from_slice(&body.template);
        kernels.vecmat_acc(
            &body.shape_dirs,
            self.betas.len(),
            self.v_shaped.len(),
            &self.betas,
            &mut self.v_shaped,
        );
        kernels.csr_matmat(&body.joint_regressor, &self.v_shaped, 3, &mut self.rest_joints);
    }

    /// The shape coefficients in use (B + E values, zero padded).
    pub fn betas(&self) -> &[f32] {
        &self.betas
    }
    /// The shaped template `[V, 3]` (rest pose, no offsets).
    pub fn template(&self) -> &[f32] {
        &self.v_shaped
    }
    /// The rest-pose joints `[J, 3]`.
    pub fn rest_joints(&self) -> &[f32] {
        &self.rest_joints
    }
}

/// One frame of a posed body: the per-frame buffers and the outputs of the last posing.
#[derive(Clone, Debug, PartialEq)]
pub struct PosedBody {
    rotations: Vec<Mat3>,
    pose_feature: Vec<f32>,
    /// Rest-pose offsets: pose correctives plus the given offsets, `[V, 3]`.
    rest_offsets: Vec<f32>,
    /// `v_shaped + rest_offsets`, `[V, 3]`.
    v_posed: Vec<f32>,
    globals: Vec<skinning::Affine>,
    skin_affine: Vec<skinning::Affine>,
    /// Skinning transforms as f32 3x4 without the translation, for LBS, `[J * 12]`.
    skin_f32: Vec<f32>,
    /// Skinning transforms, row-major 4x4 with the translation, `[J * 16]`.
    skinning_transforms: Vec<f32>,
    joints: Vec<f32>,
    vertices: Vec<f32>,
    normals: Vec<f32>,
    normals_valid: bool,
}

impl PosedBody {
    /// The buffers for `body`, all zero (call [`PosedBody::pose`] before reading outputs).
    pub fn new(body: &BodyModel) -> PosedBody {
        let (v, j) = (body.num_vertices(), body.num_joints());
        PosedBody {
            rotations: vec![rotation::IDENTITY; j],
            pose_feature: vec![0.0; body.pose_feature_len()],
            rest_offsets: vec![0.0; 3 * v],
            v_posed: vec![0.0; 3 * v],
            globals: vec![[0.0; 12]; j],
            skin_affine: vec![[0.0; 12]; j],
            skin_f32: vec![0.0; 12 * j],
            skinning_transforms: vec![0.0; 16 * j],
            joints: vec![0.0; 3 * j],
            vertices: vec![0.0; 3 * v],
            normals: vec![0.0; 3 * v],
            normals_valid: false,
        }
    }

    /// The whole SMPL forward pass: `pose` (J axis-angle triples, root first) with the global
    /// translation `transl`, rest-pose `offsets` (`[V, 3]`, e.g. dynamic offsets) added to the
    /// pose correctives when given. Returns the posed vertices `[V, 3]`.
    pub fn pose(
        &mut self,
        kernels: &Kernels,
        body: &BodyModel,
        shaped: &ShapedBody,
        pose: &[f32],
        transl: [f32; 3],
        offsets: Option<&[f32]>,
    ) -> &[f32] {
        self.set_pose(pose);
        self.pose_correctives(kernels, body);
        self.finish(kernels, body, shaped, offsets, transl);
        &self.vertices
    }

    /// Stage 1: the joint rotations and the pose feature (`R_j - I` of the non-root joints) of
    /// `pose`.
    pub fn set_pose(&mut self, pose: &[f32]) {
        rotation::pose_rotations(pose, &mut self.rotations);
        rotation::pose_feature(&self.rotations, &mut self.pose_feature);
    }

    /// The pose feature of the last [`PosedBody::set_pose`], `[9 (J - 1)]`.
    pub fn pose_feature(&self) -> &[f32] {
        &self.pose_feature
    }

    /// Stage 2: the pose correctives (pose blend shapes `pose_feature . pose_dirs`) into the rest
    /// offsets. A batch writes them into [`PosedBody::rest_offsets_mut`] itself instead.
    pub fn pose_correctives(&mut self, kernels: &Kernels, body: &BodyModel) {
        self.rest_offsets.fill(0.0);
        kernels.vecmat_acc(
            &body.pose_dirs,
            self.pose_feature.len(),
            self.rest_offsets.len(),
            &self.pose_feature,
            &mut self.rest_offsets,
        );
    }

    /// The pose feature `[9 (J - 1)]` and the rest offsets `[V, 3]` at once, for a caller that
    /// computes the pose correctives in parts (a parallel single-character frame).
    pub fn correctives_parts_mut(&mut self) -> (&[f32], &mut [f32]) {
        (&self.pose_feature, &mut self.rest_offsets)
    }

    /// The rest offsets `[V, 3]`, for a batch to write the pose correctives into (stage 2).
    pub fn rest_offsets_mut(&mut self) -> &mut [f32] {
        &mut self.rest_offsets
    }

    /// Stage 3, once the rest offsets hold the pose correctives: adds `offsets` (when given),
    /// forms the posed rest shape, runs the transform chain and skins with `transl`.
    pub fn finish(
        &mut self,
        kernels: &Kernels,
        body: &BodyModel,
        shaped: &ShapedBody,
        offsets: Option<&[f32]>,
        transl: [f32; 3],
    ) {
        // The posed rest shape, with the given offsets added in the same pass.
        let posed = self.v_posed.iter_mut().zip(&shaped.v_shaped);
        match offsets {
            Some(offsets) => {
                for ((o, d), (p, s)) in self.rest_offsets.iter_mut().zip(offsets).zip(posed) {
                    *o += d;
                    *p = s + *o;
                }
            }
            None => {
                for (o, (p, s)) in self.rest_offsets.iter().zip(posed) {
                    *p = s + *o;
                }
            }
        }
        skinning::transform_chain(
            &body.parents,
            &self.rotations,
            &shaped.rest_joints,
            &mut self.globals,
            &mut self.skin_affine,
        );
        let t = transl;
        for (j, (g, a)) in self.globals.iter().zip(&self.skin_affine).enumerate() {
            for i in 0..3 {
                self.joints[3 * j + i] = (g[4 * i + 3] + t[i] as f64) as f32;
            }
            let f = &mut self.skin_f32[12 * j..12 * j + 12];
            for (fi, ai) in f.iter_mut().zip(a) {
                *fi = *ai as f32;
            }
            let m = &mut self.skinning_transforms[16 * j..16 * j + 16];
            for i in 0..3 {
                for c in 0..4 {
                    m[4 * i + c] = a[4 * i + c] as f32;
                }
                m[4 * i + 3] = (a[4 * i + 3] + t[i] as f64) as f32;
            }
            m[12..16].copy_from_slice(&[0.0, 0.0, 0.0, 1.0]);
        }
        kernels.lbs(&body.skinning, &self.skin_f32, &self.v_posed, t, &mut self.vertices);
        self.normals_valid = false;
    }

    /// Posed vertices, `[V, 3]` (translation included).
    pub fn vertices(&self) -> &[f32] {
        &self.vertices
    }
    /// Posed joints, `[J, 3]` (translation included).
    pub fn joints(&self) -> &[f32] {
        &self.joints
    }
    /// Rest-pose offsets: the pose correctives plus the given offsets, `[V, 3]`.
    pub fn rest_offsets(&self) -> &[f32] {
        &self.rest_offsets
    }
    /// Per-joint skinning transforms, `[J * 16]`: row-major 4x4 matrices mapping rest-pose points
    /// (shaped template plus rest offsets) to posed points, translation included.
    pub fn skinning_transforms(&self) -> &[f32] {
        &self.skinning_transforms
    }
    /// Area-weighted unit vertex normals of the posed vertices, `[V, 3]`, computed on first
    /// request after posing into a preallocated buffer.
    pub fn normals(&mut self, body: &BodyModel) -> &[f32] {
        if !self.normals_valid {
            normals::vertex_normals(&self.vertices, &body.triangles, &mut self.normals);
            self.normals_valid = true;
        }
        &self.normals
    }
    /// Writes the normals of the posed vertices into `out` (`[V, 3]`, checked by the caller)
    /// without changing the body.
    pub fn write_normals(&self, body: &BodyModel, out: &mut [f32]) {
        if self.normals_valid {
            out.copy_from_slice(&self.normals);
        } else {
            normals::vertex_normals(&self.vertices, &body.triangles, out);
        }
    }
}
