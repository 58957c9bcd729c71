//! The SMPL-family body model: shape and pose blend shapes, the transform chain, skinning.
//!
//! [`BodyModel`] holds the arrays of a `*.body.safetensors` file (docs/FORMAT.md section 1), laid
//! out for the hot path. The per-frame math lives in [`rotation`] (smplx's Rodrigues and the pose
//! feature), [`skinning`] (transform chain and sparse linear blend skinning) and [`normals`]; the
//! per-character state that drives them is [`crate::character::Character`].

pub mod fingerprint;
pub mod influences;
pub mod normals;
pub mod posing;
pub mod rotation;
pub mod skinning;

use crate::error::{Error, Result};
use crate::kernels::{Csr, Weights};

/// SMPL's joint names, in SMPL's order.
pub const SMPL_JOINT_NAMES: [&str; 24] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hand",
    "right_hand",
];

/// SMPL's kinematic tree.
pub const SMPL_PARENTS: [i32; 24] =
    [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21];

/// Largest deviation from 1 allowed for the sum of one vertex's skinning weights.
pub const SKINNING_SUM_TOLERANCE: f32 = 1e-4;

/// The model family a body file declares.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Family {
    /// SMPL (24 joints).
    Smpl,
    /// SMPL+H (52 joints).
    Smplh,
    /// SMPL-X (55 joints, expression directions).
    Smplx,
    /// Any other skeleton with the same algorithm.
    Custom,
}

impl Family {
    /// The name used in files (`smpl`, `smplh`, `smplx`, `custom`).
    pub fn name(self) -> &'static str {
        match self {
            Family::Smpl => "smpl",
            Family::Smplh => "smplh",
            Family::Smplx => "smplx",
            Family::Custom => "custom",
        }
    }
    /// Parses a file's family name.
    pub fn from_name(name: &str) -> Option<Family> {
        Some(match name {
            "smpl" => Family::Smpl,
            "smplh" => Family::Smplh,
            "smplx" => Family::Smplx,
            "custom" => Family::Custom,
            _ => return None,
        })
    }
}

/// A body model: V vertices, J joints, F triangles; immutable once validated.
///
/// Fields are public so that a body can be built in code (see `crate::demo::body`); [`BodyModel::validate`]
/// checks every invariant the runtime relies on and is run by every constructor of a model.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyModel {
    /// Rest-pose template `[V, 3]` flattened, metres.
    pub template: Vec<f32>,
    /// Shape directions `[B + E, 3V]`: betas first, then expression directions.
    pub shape_dirs: Weights,
    /// Pose blend shapes `[9 (J - 1), 3V]` (f32, 16-bit, or int8 with one scale per column).
    pub pose_dirs: Weights,
    /// Joint regressor `[J, V]`.
    pub joint_regressor: Csr,
    /// Skinning weights `[V, J]`, every non-zero weight.
    pub skinning: Csr,
    /// Counter-clockwise triangles.
    pub triangles: Vec<[u32; 3]>,
    /// Parent of each joint; `-1` for the root, `0 <= parents[j] < j` otherwise.
    pub parents: Vec<i32>,
    /// Name of each joint.
    pub joint_names: Vec<String>,
    /// The model family.
    pub family: Family,
    /// Number of shape coefficients proper (B).
    pub num_betas: usize,
    /// Number of expression coefficients (E), after the betas.
    pub num_expression: usize,
    /// Free text naming where the body came from.
    pub source: Option<String>,
}

impl BodyModel {
    /// Number of vertices V.
    pub fn num_vertices(&self) -> usize {
        self.template.len() / 3
    }
    /// Number of joints J.
    pub fn num_joints(&self) -> usize {
        self.parents.len()
    }
    /// Number of triangles F.
    pub fn num_faces(&self) -> usize {
        self.triangles.len()
    }
    /// Number of shape coefficients a character takes (B + E).
    pub fn num_shape_coeffs(&self) -> usize {
        self.num_betas + self.num_expression
    }
    /// Length of the pose feature, 9 (J - 1).
    pub fn pose_feature_len(&self) -> usize {
        9 * self.num_joints().saturating_sub(1)
    }
    /// The parent of joint `j`, `None` for the root.
    pub fn parent(&self, j: usize) -> Option<usize> {
        usize::try_from(self.parents[j]).ok()
    }

    /// The topology fingerprint (FORMAT.md): FNV-1a over the sorted undirected edges.
    pub fn fingerprint_topology(&self) -> String {
        fingerprint::hex(fingerprint::topology(&self.triangles))
    }

    /// The rest-shape fingerprint (FORMAT.md): FNV-1a over the template's f32 bytes.
    pub fn fingerprint_rest_shape(&self) -> String {
        fingerprint::hex(fingerprint::rest_shape(&self.template))
    }

    /// Checks every invariant: sizes consistent, parents a tree rooted at 0 with parent < child,
    /// indices in range, finite values, each vertex's skinning weights summing to 1 (within
    /// [`SKINNING_SUM_TOLERANCE`]). The error names the tensor or key and the problem.
    pub fn validate(&self) -> Result<()> {
        let t = &self.template;
        if t.is_empty() || !t.len().is_multiple_of(3) {
            return Err(Error::tensor(
                "template",
                format!("has {} values, expected a non-empty [V, 3]", t.len()),
            ));
        }
        crate::error::check_finite_tensor("template", t.iter().copied())?;
        let v = self.num_vertices();
        let j = self.num_joints();
        validate_parents(&self.parents)?;
        if self.joint_names.len() != j {
            return Err(Error::metadata(
                "joint_names",
                format!("has {} names for {j} joints", self.joint_names.len()),
            ));
        }
        let nv3 = v.checked_mul(3).ok_or_else(|| Error::tensor("template", "too large"))?;
        let b = self.num_shape_coeffs();
        check_weights("shape_dirs", &self.shape_dirs, b, nv3)?;
        check_weights("pose_dirs", &self.pose_dirs, self.pose_feature_len(), nv3)?;
        check_csr("joint_regressor", &self.joint_regressor, j, v)?;
        check_csr("skinning", &self.skinning, v, j)?;
        check_skinning_sums(&self.skinning)?;
        if self.triangles.is_empty() {
            return Err(Error::tensor("triangles", "is empty"));
        }
        for (f, tri) in self.triangles.iter().enumerate() {
            if let Some(&i) = tri.iter().find(|&&i| i as usize >= v) {
                return Err(Error::tensor(
                    "triangles",
                    format!("triangle {f} uses vertex {i}, out of range 0..{v}"),
                ));
            }
        }
        Ok(())
    }
}

/// Checks that `parents` is a tree rooted at joint 0: `parents[0] == -1`, `0 <= parents[j] < j`.
pub fn validate_parents(parents: &[i32]) -> Result<()> {
    if parents.is_empty() {
        return Err(Error::metadata("parents", "is empty: a body needs at least one joint"));
    }
    if parents[0] != -1 {
        return Err(Error::metadata(
            "parents",
            format!("parents[0] is {}, expected -1 (joint 0 is the root)", parents[0]),
        ));
    }
    for (j, &p) in parents.iter().enumerate().skip(1) {
        if p < 0 || p as usize >= j {
            return Err(Error::metadata(
                "parents",
                format!(
                    "parents[{j}] is {p}: not a tree rooted at joint 0 with parent < child \
                     (need 0 <= parent < {j})"
                ),
            ));
        }
    }
    Ok(())
}

fn check_weights(name: &str, w: &Weights, rows: usize, cols: usize) -> Result<()> {
    let n = rows.checked_mul(cols).ok_or_else(|| Error::tensor(name, "too large"))?;
    if w.len() != n {
        return Err(Error::tensor(
            name,
            format!("has {} values, expected [{rows}, {cols}] = {n}", w.len()),
        ));
    }
    if let Weights::I8(q) = w {
        if q.cols() != cols {
            return Err(Error::tensor(
                name,
                format!("int8 with {} scales, expected one per column ({cols})", q.cols()),
            ));
        }
    }
    crate::error::check_finite_tensor(name, (0..w.len()).map(|i| w.get(i)))
}

fn check_csr(name: &str, m: &Csr, rows: usize, cols: usize) -> Result<()> {
    if m.rows != rows || m.cols != cols {
        return Err(Error::tensor(
            name,
            format!("is [{}, {}], expected [{rows}, {cols}]", m.rows, m.cols),
        ));
    }
    if m.indptr.len() != rows + 1 || m.indptr[0] != 0 {
        return Err(Error::tensor(format!("{name}.indptr"), "must have rows + 1 entries from 0"));
    }
    if m.indptr.windows(2).any(|w| w[1] < w[0]) {
        return Err(Error::tensor(format!("{name}.indptr"), "decreases"));
    }
    let nnz = m.indptr[rows] as usize;
    if m.indices.len() != nnz || m.values.len() != nnz {
        return Err(Error::tensor(format!("{name}.indptr"), "does not end at nnz"));
    }
    if let Some(k) = m.indices.iter().position(|&i| i as usize >= cols) {
        return Err(Error::tensor(
            name,
            format!("entry {k} has index {}, out of range 0..{cols}", m.indices[k]),
        ));
    }
    crate::error::check_finite_tensor(name, m.values.iter().copied())
}

fn check_skinning_sums(s: &Csr) -> Result<()> {
    for v in 0..s.rows {
        let (_, w) = s.row(v);
        let sum: f64 = w.iter().map(|&x| x as f64).sum();
        if (sum - 1.0).abs() > SKINNING_SUM_TOLERANCE as f64 {
            return Err(Error::tensor(
                "skinning.weights",
                format!(
                    "the weights of vertex {v} sum to {sum}, not 1 (tolerance {SKINNING_SUM_TOLERANCE})"
                ),
            ));
        }
    }
    Ok(())
}
