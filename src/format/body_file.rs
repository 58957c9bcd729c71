//! Reading and writing `*.body.safetensors` files (docs/FORMAT.md section 1).

use super::{Json, TensorFile, TensorWriter};
use crate::body::{BodyModel, Family};
use crate::error::{Error, Result};
use crate::kernels::{Int8Weights, Weights};

/// The `format` metadata value of a body file.
pub const BODY_FORMAT: &str = "dsnet-body";
/// The body format versions this reader understands.
pub const BODY_FORMAT_VERSIONS: &[&str] = &["1"];

fn json_string_list(file: &TensorFile, key: &str) -> Result<Vec<String>> {
    let v = file.metadata_json(key)?;
    let items = v.as_array().ok_or_else(|| Error::metadata(key, "is not a JSON list"))?;
    items
        .iter()
        .enumerate()
        .map(|(i, x)| {
            x.as_str()
                .map(str::to_string)
                .ok_or_else(|| Error::metadata(key, format!("entry {i} is not a string")))
        })
        .collect()
}

fn json_int_list(file: &TensorFile, key: &str) -> Result<Vec<i32>> {
    let v = file.metadata_json(key)?;
    let items = v.as_array().ok_or_else(|| Error::metadata(key, "is not a JSON list"))?;
    items
        .iter()
        .enumerate()
        .map(|(i, x)| {
            x.as_i64()
                .and_then(|n| i32::try_from(n).ok())
                .ok_or_else(|| Error::metadata(key, format!("entry {i} is not an integer")))
        })
        .collect()
}

impl BodyModel {
    /// Reads a body from the bytes of a `*.body.safetensors` file, validating everything
    /// ([`read_body`]).
    pub fn from_bytes(bytes: &[u8]) -> Result<BodyModel> {
        read_body(bytes)
    }

    /// Reads a body file from `path`.
    pub fn load(path: impl AsRef<std::path::Path>) -> Result<BodyModel> {
        let path = path.as_ref();
        let bytes = std::fs::read(path)
            .map_err(|source| Error::Io { path: path.display().to_string(), source })?;
        read_body(&bytes)
    }

    /// Writes this body as a `*.body.safetensors` file ([`write_body`]).
    pub fn to_bytes(&self) -> Vec<u8> {
        write_body(self)
    }
}

/// Reads and validates a body model from the bytes of a body file.
pub fn read_body(bytes: &[u8]) -> Result<BodyModel> {
    let file = TensorFile::parse(bytes)?;
    file.check_format(BODY_FORMAT, BODY_FORMAT_VERSIONS)?;
    let family_name = file.metadata("family")?;
    let family = Family::from_name(family_name).ok_or_else(|| {
        Error::metadata(
            "family",
            format!("unknown family `{family_name}` (expected smpl, smplh, smplx or custom)"),
        )
    })?;
    let parents = json_int_list(&file, "parents")?;
    crate::body::validate_parents(&parents)?;
    let joint_names = json_string_list(&file, "joint_names")?;
    let j = parents.len();
    if joint_names.len() != j {
        return Err(Error::metadata(
            "joint_names",
            format!("has {} names, but `parents` has {j} joints", joint_names.len()),
        ));
    }
    let num_betas = file.metadata_usize("num_betas")?;
    let num_expression = file.metadata_usize("num_expression")?;
    let source = file.metadata_opt("source").map(str::to_string);

    let tshape = file.shape("template")?;
    let v = match tshape.as_slice() {
        [v, 3] if *v > 0 => *v,
        _ => {
            return Err(Error::tensor(
                "template",
                format!("shape is {tshape:?}, expected [V, 3] with V > 0"),
            ))
        }
    };
    let nv3 = v.checked_mul(3).ok_or_else(|| Error::tensor("template", "too many vertices"))?;
    let template = file.f32_tensor("template", &[v, 3])?;
    let b = num_betas
        .checked_add(num_expression)
        .ok_or_else(|| Error::metadata("num_betas", "num_betas + num_expression overflows"))?;
    let shape_dirs = file.weights_tensor("shape_dirs", &[b, nv3])?;
    let pose_dirs = read_pose_dirs(&file, 9 * (j - 1), nv3)?;
    let joint_regressor = file.csr("joint_regressor", j, v)?;
    let skinning =
        file.csr_parts("skinning.indptr", "skinning.joints", "skinning.weights", v, j)?;
    let fshape = file.shape("triangles")?;
    let f = match fshape.as_slice() {
        [f, 3] if *f > 0 => *f,
        _ => {
            return Err(Error::tensor(
                "triangles",
                format!("shape is {fshape:?}, expected [F, 3] with F > 0"),
            ))
        }
    };
    let tri = file.i32_tensor("triangles", &[f, 3])?;
    if let Some(k) = tri.iter().position(|&i| i < 0 || i as usize >= v) {
        return Err(Error::tensor(
            "triangles",
            format!("triangle {} uses vertex {}, out of range 0..{v}", k / 3, tri[k]),
        ));
    }
    let triangles = tri.chunks_exact(3).map(|t| [t[0] as u32, t[1] as u32, t[2] as u32]).collect();
    let body = BodyModel {
        template,
        shape_dirs,
        pose_dirs,
        joint_regressor,
        skinning,
        triangles,
        parents,
        joint_names,
        family,
        num_betas,
        num_expression,
        source,
    };
    body.validate()?;
    Ok(body)
}

/// The tensor of the int8 pose blend shapes' per-column scales (FORMAT.md section 1).
pub const POSE_DIRS_SCALES: &str = "pose_dirs.scales";

/// `pose_dirs` `[p, nv3]`: F32, F16 or BF16 as stored, or I8 with its scales
/// (`pose_dirs.scales`, F32 `[nv3]`, finite and positive), which only an I8 `pose_dirs` may have.
fn read_pose_dirs(file: &TensorFile, p: usize, nv3: usize) -> Result<Weights> {
    let (dtype, _) = file.tensor_info("pose_dirs")?;
    let has_scales = file.tensor_info(POSE_DIRS_SCALES).is_ok();
    if dtype != "I8" {
        if has_scales {
            return Err(Error::tensor(
                POSE_DIRS_SCALES,
                format!("is present but pose_dirs is {dtype}, not I8"),
            ));
        }
        return file.weights_tensor("pose_dirs", &[p, nv3]);
    }
    let values = file.i8_tensor("pose_dirs", &[p, nv3])?;
    if !has_scales {
        return Err(Error::tensor(POSE_DIRS_SCALES, "missing (pose_dirs is I8)"));
    }
    let scales = file.f32_tensor(POSE_DIRS_SCALES, &[nv3])?;
    Ok(Weights::I8(Int8Weights::from_parts(POSE_DIRS_SCALES, values, scales)?))
}

/// Writes a body model as a body file (FORMAT.md section 1).
pub fn write_body(body: &BodyModel) -> Vec<u8> {
    let (v, f) = (body.num_vertices(), body.num_faces());
    let mut w = TensorWriter::new();
    let names = Json::Array(body.joint_names.iter().map(|n| Json::String(n.clone())).collect());
    let parents = Json::Array(body.parents.iter().map(|&p| Json::Number(p as f64)).collect());
    w.metadata("format", BODY_FORMAT)
        .metadata("format_version", BODY_FORMAT_VERSIONS[0])
        .metadata("family", body.family.name())
        .metadata("joint_names", names.to_json_string())
        .metadata("parents", parents.to_json_string())
        .metadata("num_betas", body.num_betas.to_string())
        .metadata("num_expression", body.num_expression.to_string());
    if let Some(s) = &body.source {
        w.metadata("source", s.clone());
    }
    w.f32("template", &[v, 3], &body.template)
        .weights("shape_dirs", &[body.num_shape_coeffs(), 3 * v], &body.shape_dirs)
        .weights("pose_dirs", &[body.pose_feature_len(), 3 * v], &body.pose_dirs);
    if let Weights::I8(q) = &body.pose_dirs {
        w.f32(POSE_DIRS_SCALES, &[3 * v], q.scales());
    }
    w.csr("joint_regressor", &body.joint_regressor).csr_parts(
        "skinning.indptr",
        "skinning.joints",
        "skinning.weights",
        &body.skinning,
    );
    let tri: Vec<i32> = body.triangles.iter().flat_map(|t| t.map(|i| i as i32)).collect();
    w.i32("triangles", &[f, 3], &tri);
    w.to_bytes()
}
