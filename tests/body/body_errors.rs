//! Every validation problem of a body file gives the right error kind with a message naming the
//! tensor or key and the problem; bad inputs to a character give errors and change nothing.

use dsnet::body::BodyModel;
use dsnet::character::Character;
use dsnet::format::TensorWriter;
use dsnet::kernels::Weights;
use dsnet::model::{Model, ModelParams};
use dsnet::Error;
use std::sync::Arc;

fn fixture_body() -> BodyModel {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/body_small.body.safetensors");
    BodyModel::load(path).unwrap()
}

/// Writes `b` like `write_body`, but without the tensors in `skip` and with metadata overrides
/// (`None` removes the key).
fn write(b: &BodyModel, skip: &[&str], meta: &[(&str, Option<&str>)]) -> Vec<u8> {
    let v = b.num_vertices();
    let mut w = TensorWriter::new();
    let names: Vec<String> = b.joint_names.iter().map(|n| format!("\"{n}\"")).collect();
    let parents: Vec<String> = b.parents.iter().map(|p| p.to_string()).collect();
    let mut m: Vec<(String, String)> = vec![
        ("format".into(), "dsnet-body".into()),
        ("format_version".into(), "1".into()),
        ("family".into(), b.family.name().into()),
        ("joint_names".into(), format!("[{}]", names.join(","))),
        ("parents".into(), format!("[{}]", parents.join(","))),
        ("num_betas".into(), b.num_betas.to_string()),
        ("num_expression".into(), b.num_expression.to_string()),
    ];
    for (k, val) in meta {
        m.retain(|(key, _)| key != k);
        if let Some(val) = val {
            m.push((k.to_string(), val.to_string()));
        }
    }
    for (k, val) in m {
        w.metadata(&k, val);
    }
    let mut t = TensorWriter::new();
    t.f32("template", &[v, 3], &b.template)
        .weights("shape_dirs", &[b.num_shape_coeffs(), 3 * v], &b.shape_dirs)
        .weights("pose_dirs", &[b.pose_feature_len(), 3 * v], &b.pose_dirs)
        .csr("joint_regressor", &b.joint_regressor)
        .csr_parts("skinning.indptr", "skinning.joints", "skinning.weights", &b.skinning);
    let tri: Vec<i32> = b.triangles.iter().flat_map(|t| t.map(|i| i as i32)).collect();
    t.i32("triangles", &[b.num_faces(), 3], &tri);
    // Re-add the tensors we keep to the writer with the metadata.
    let bytes = t.to_bytes();
    let file = dsnet::format::TensorFile::parse(&bytes).unwrap();
    for name in file.tensor_names() {
        if skip.contains(&name.as_str()) {
            continue;
        }
        let (dtype, shape) = file.tensor_info(&name).unwrap();
        match dtype.as_str() {
            "I32" => {
                w.i32(&name, &shape, &file.i32_tensor(&name, &shape).unwrap());
            }
            _ => {
                w.weights(&name, &shape, &file.weights_tensor(&name, &shape).unwrap());
            }
        }
    }
    w.to_bytes()
}

/// Asserts a tensor error naming `tensor` whose problem contains `problem`.
fn expect_tensor(r: Result<BodyModel, Error>, tensor: &str, problem: &str) {
    match r {
        Err(Error::Tensor { tensor: t, problem: p }) => {
            assert_eq!(t, tensor, "problem: {p}");
            assert!(p.contains(problem), "tensor `{t}`: `{p}` does not mention `{problem}`");
        }
        other => panic!("expected a Tensor error on `{tensor}` ({problem}), got {other:?}"),
    }
}

fn expect_metadata(r: Result<BodyModel, Error>, key: &str, problem: &str) {
    match r {
        Err(Error::Metadata { key: k, problem: p }) => {
            assert_eq!(k, key, "problem: {p}");
            assert!(p.contains(problem), "metadata `{k}`: `{p}` does not mention `{problem}`");
        }
        other => panic!("expected a Metadata error on `{key}` ({problem}), got {other:?}"),
    }
}

fn load(bytes: &[u8]) -> Result<BodyModel, Error> {
    BodyModel::from_bytes(bytes)
}

#[test]
fn the_test_writer_writes_a_valid_file() {
    let mut b = fixture_body();
    b.source = None; // the test writer does not write the optional `source`
    assert!(load(&write(&b, &[], &[])).unwrap() == b);
}

#[test]
fn missing_tensors_are_named() {
    let b = fixture_body();
    for name in [
        "template",
        "shape_dirs",
        "pose_dirs",
        "joint_regressor.indptr",
        "joint_regressor.indices",
        "joint_regressor.values",
        "skinning.indptr",
        "skinning.joints",
        "skinning.weights",
        "triangles",
    ] {
        expect_tensor(load(&write(&b, &[name], &[])), name, "missing");
    }
}

#[test]
fn missing_or_bad_metadata_is_named() {
    let b = fixture_body();
    for key in [
        "format",
        "format_version",
        "family",
        "joint_names",
        "parents",
        "num_betas",
        "num_expression",
    ] {
        expect_metadata(load(&write(&b, &[], &[(key, None)])), key, "missing");
    }
    expect_metadata(
        load(&write(&b, &[], &[("format", Some("dsnet-dynamics"))])),
        "format",
        "expected `dsnet-body`",
    );
    expect_metadata(
        load(&write(&b, &[], &[("format_version", Some("2"))])),
        "format_version",
        "unknown version",
    );
    expect_metadata(load(&write(&b, &[], &[("family", Some("mano"))])), "family", "unknown family");
    expect_metadata(
        load(&write(&b, &[], &[("num_betas", Some("ten"))])),
        "num_betas",
        "not a non-negative integer",
    );
    expect_metadata(
        load(&write(&b, &[], &[("parents", Some("[-1, 0"))])),
        "parents",
        "invalid JSON",
    );
    expect_metadata(
        load(&write(&b, &[], &[("joint_names", Some("[1, 2]"))])),
        "joint_names",
        "not a string",
    );
    expect_metadata(
        load(&write(&b, &[], &[("joint_names", Some("[\"a\"]"))])),
        "joint_names",
        "has 1 names",
    );
}

#[test]
fn parents_must_form_a_tree_rooted_at_0_with_parent_before_child() {
    let b = fixture_body();
    let mut p: Vec<i32> = b.parents.clone();
    let with = |p: &[i32]| {
        let s: Vec<String> = p.iter().map(|x| x.to_string()).collect();
        format!("[{}]", s.join(","))
    };
    p[0] = 0;
    expect_metadata(
        load(&write(&b, &[], &[("parents", Some(&with(&p)))])),
        "parents",
        "parents[0] is 0",
    );
    let mut p = b.parents.clone();
    p[5] = 7;
    expect_metadata(
        load(&write(&b, &[], &[("parents", Some(&with(&p)))])),
        "parents",
        "parents[5] is 7",
    );
    let mut p = b.parents.clone();
    p[3] = -1; // a second root
    expect_metadata(
        load(&write(&b, &[], &[("parents", Some(&with(&p)))])),
        "parents",
        "parents[3] is -1",
    );
    let mut p = b.parents.clone();
    p[9] = 9; // a self loop
    expect_metadata(
        load(&write(&b, &[], &[("parents", Some(&with(&p)))])),
        "parents",
        "parent < child",
    );
}

#[test]
fn inconsistent_shapes_are_named() {
    let b = fixture_body();
    // num_betas says 11 but shape_dirs has 10 rows.
    expect_tensor(
        load(&write(&b, &[], &[("num_betas", Some("11"))])),
        "shape_dirs",
        "shape is [10, 1716], expected [11, 1716]",
    );
    // pose_dirs for another skeleton: drop the last joint.
    let mut c = b.clone();
    c.parents.pop();
    c.joint_names.pop();
    let bytes = write(
        &b,
        &[],
        &[
            (
                "parents",
                Some(&format!(
                    "[{}]",
                    c.parents.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",")
                )),
            ),
            (
                "joint_names",
                Some(&format!(
                    "[{}]",
                    c.joint_names.iter().map(|x| format!("\"{x}\"")).collect::<Vec<_>>().join(",")
                )),
            ),
        ],
    );
    expect_tensor(load(&bytes), "pose_dirs", "expected [198, 1716]");
    // A template of the wrong rank.
    let mut w = TensorWriter::new();
    let good = b.to_bytes();
    let file = dsnet::format::TensorFile::parse(&good).unwrap();
    for k in [
        "format",
        "format_version",
        "family",
        "joint_names",
        "parents",
        "num_betas",
        "num_expression",
    ] {
        w.metadata(k, file.metadata(k).unwrap());
    }
    w.f32("template", &[572 * 3], &b.template);
    expect_tensor(load(&w.to_bytes()), "template", "expected [V, 3]");
    let mut c = b.clone();
    c.template.truncate(3 * 571);
    // (Validation of a body built in code catches it too.)
    assert!(matches!(c.validate(), Err(Error::Tensor { .. })));
    assert!(matches!(Model::from_body(c, &ModelParams::default()), Err(Error::Tensor { .. })));
}

#[test]
fn indices_out_of_range_are_named() {
    let b = fixture_body();
    let v = b.num_vertices() as u32;
    let mut c = b.clone();
    c.triangles[7][1] = v;
    expect_tensor(load(&c.to_bytes()), "triangles", "out of range 0..572");
    let mut c = b.clone();
    c.skinning.indices[3] = 24;
    expect_tensor(load(&c.to_bytes()), "skinning.joints", "out of range 0..24");
    let mut c = b.clone();
    c.joint_regressor.indices[0] = v + 5;
    expect_tensor(load(&c.to_bytes()), "joint_regressor.indices", "out of range 0..572");
    let mut c = b.clone();
    c.joint_regressor.indices[0] = u32::MAX; // written as -1
    expect_tensor(load(&c.to_bytes()), "joint_regressor.indices", "is -1");
}

#[test]
fn bad_indptr_is_named() {
    let b = fixture_body();
    let mut c = b.clone();
    c.skinning.indptr.swap(10, 11);
    expect_tensor(load(&c.to_bytes()), "skinning.indptr", "decreases at row");
    let mut c = b.clone();
    *c.joint_regressor.indptr.last_mut().unwrap() -= 1;
    expect_tensor(load(&c.to_bytes()), "joint_regressor.indptr", "expected nnz");
    let mut c = b.clone();
    c.joint_regressor.indptr[0] = 1;
    expect_tensor(load(&c.to_bytes()), "joint_regressor.indptr", "starts at 1");
}

#[test]
fn non_finite_values_are_named() {
    let b = fixture_body();
    let mut c = b.clone();
    c.template[100] = f32::NAN;
    expect_tensor(load(&c.to_bytes()), "template", "value 100 is not finite");
    let mut c = b.clone();
    if let Weights::F32(w) = &mut c.shape_dirs {
        w[5] = f32::INFINITY;
    }
    expect_tensor(load(&c.to_bytes()), "shape_dirs", "value 5 is not finite");
    let mut c = b.clone();
    if let Weights::F32(w) = &mut c.pose_dirs {
        w[9] = f32::NEG_INFINITY;
    }
    expect_tensor(load(&c.to_bytes()), "pose_dirs", "value 9 is not finite");
    let mut c = b.clone();
    c.pose_dirs =
        Weights::F16(c.pose_dirs.to_f32_vec().iter().map(|&x| half::f16::from_f32(x)).collect());
    if let Weights::F16(w) = &mut c.pose_dirs {
        w[2] = half::f16::NAN;
    }
    expect_tensor(load(&c.to_bytes()), "pose_dirs", "value 2 is not finite");
    let mut c = b.clone();
    c.joint_regressor.values[1] = f32::NAN;
    expect_tensor(load(&c.to_bytes()), "joint_regressor.values", "value 1 is not finite");
    let mut c = b.clone();
    c.skinning.values[4] = f32::NAN;
    expect_tensor(load(&c.to_bytes()), "skinning.weights", "value 4 is not finite");
}

#[test]
fn skinning_weights_must_sum_to_one() {
    let b = fixture_body();
    let mut c = b.clone();
    let start = c.skinning.indptr[17] as usize;
    c.skinning.values[start] -= 0.1;
    expect_tensor(load(&c.to_bytes()), "skinning.weights", "vertex 17 sum to");
    // Within 1e-4 is accepted.
    let mut c = b.clone();
    c.skinning.values[start] += 5e-5;
    load(&c.to_bytes()).unwrap();
}

#[test]
fn wrong_dtypes_are_named() {
    let b = fixture_body();
    let bytes = write(&b, &["template"], &[]);
    let file = dsnet::format::TensorFile::parse(&bytes).unwrap();
    let mut w = TensorWriter::new();
    for k in [
        "format",
        "format_version",
        "family",
        "joint_names",
        "parents",
        "num_betas",
        "num_expression",
    ] {
        w.metadata(k, file.metadata(k).unwrap());
    }
    for name in file.tensor_names() {
        let (dtype, shape) = file.tensor_info(&name).unwrap();
        if dtype == "I32" {
            w.i32(&name, &shape, &file.i32_tensor(&name, &shape).unwrap());
        } else {
            w.weights(&name, &shape, &file.weights_tensor(&name, &shape).unwrap());
        }
    }
    // template as F16 (only blend shapes may be 16-bit).
    let t16: Vec<half::f16> = b.template.iter().map(|&x| half::f16::from_f32(x)).collect();
    w.weights("template", &[572, 3], &Weights::F16(t16));
    expect_tensor(load(&w.to_bytes()), "template", "dtype is F16, expected F32");
}

#[test]
fn half_precision_blend_shapes_load_as_stored() {
    let b = fixture_body();
    let mut c = b.clone();
    c.shape_dirs =
        Weights::Bf16(b.shape_dirs.to_f32_vec().iter().map(|&x| half::bf16::from_f32(x)).collect());
    c.pose_dirs =
        Weights::F16(b.pose_dirs.to_f32_vec().iter().map(|&x| half::f16::from_f32(x)).collect());
    let d = load(&c.to_bytes()).unwrap();
    assert_eq!(d.shape_dirs.dtype_name(), "BF16");
    assert_eq!(d.pose_dirs.dtype_name(), "F16");
    assert!(d == c);
}

#[test]
fn oversized_header_and_truncation_are_malformed() {
    let bytes = fixture_body().to_bytes();
    let mut big = bytes.clone();
    big[..8].copy_from_slice(&(17u64 << 20).to_le_bytes());
    match load(&big) {
        Err(Error::Malformed(m)) => assert!(m.contains("exceeds the limit"), "{m}"),
        other => panic!("{other:?}"),
    }
    match load(&bytes[..bytes.len() - 1]) {
        Err(Error::Malformed(m)) => assert!(m.contains("truncated"), "{m}"),
        other => panic!("{other:?}"),
    }
    match load(&bytes[..100]) {
        Err(Error::Malformed(m)) => assert!(m.contains("truncated"), "{m}"),
        other => panic!("{other:?}"),
    }
    match load(&bytes[..5]) {
        Err(Error::Malformed(m)) => assert!(m.contains("shorter than"), "{m}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn missing_file_is_an_io_error_naming_the_path() {
    let r = BodyModel::load("/nonexistent/dir/x.body.safetensors");
    match r {
        Err(e @ Error::Io { .. }) => {
            assert!(e.to_string().contains("/nonexistent/dir/x.body.safetensors"))
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        Model::load_body(
            Some(std::path::Path::new("/nonexistent.body.safetensors")),
            &ModelParams::default()
        ),
        Err(Error::Io { .. })
    ));
}

/// Everything observable about a character, to check that a failed call changed nothing.
fn snapshot(c: &mut Character) -> Vec<Vec<f32>> {
    vec![
        c.vertices().to_vec(),
        c.joints().to_vec(),
        c.rest_offsets().to_vec(),
        c.skinning_transforms().to_vec(),
        c.normals().to_vec(),
        c.betas().to_vec(),
        c.shaped_template().to_vec(),
        c.rest_joints().to_vec(),
        c.pose().to_vec(),
        c.transl().to_vec(),
        vec![c.frame_index() as f32],
    ]
}

#[test]
fn bad_character_inputs_are_errors_and_change_nothing() {
    let model = Arc::new(Model::from_body(fixture_body(), &ModelParams::default()).unwrap());
    let mut ch = Character::new(model.clone(), &[0.5, -0.3]).unwrap();
    let pose: Vec<f32> = (0..72).map(|i| 0.01 * i as f32).collect();
    ch.step(&pose, &[0.1, 0.2, 0.3]).unwrap();
    let before = snapshot(&mut ch);

    let mut nan_pose = pose.clone();
    nan_pose[40] = f32::NAN;
    match ch.step(&nan_pose, &[0.0; 3]) {
        Err(e @ Error::NonFinite { index: 40, .. }) => assert!(e.to_string().contains("pose")),
        other => panic!("{other:?}"),
    }
    let mut inf_pose = pose.clone();
    inf_pose[0] = f32::INFINITY;
    assert!(matches!(ch.step(&inf_pose, &[0.0; 3]), Err(Error::NonFinite { .. })));
    match ch.step(&pose[..69], &[0.0; 3]) {
        Err(Error::Length { what, expected: 72, got: 69 }) => assert_eq!(what, "pose"),
        other => panic!("{other:?}"),
    }
    match ch.step(&pose, &[0.0; 2]) {
        Err(Error::Length { what, expected: 3, got: 2 }) => assert_eq!(what, "transl"),
        other => panic!("{other:?}"),
    }
    match ch.step(&pose, &[0.0, f32::NAN, 0.0]) {
        Err(e @ Error::NonFinite { index: 1, .. }) => assert!(e.to_string().contains("transl")),
        other => panic!("{other:?}"),
    }
    match ch.set_betas(&[0.0; 11]) {
        Err(e @ Error::Length { expected: 10, got: 11, .. }) => {
            assert!(e.to_string().contains("betas"))
        }
        other => panic!("{other:?}"),
    }
    match ch.set_betas(&[0.0, f32::NAN]) {
        Err(e @ Error::NonFinite { index: 1, .. }) => assert!(e.to_string().contains("betas")),
        other => panic!("{other:?}"),
    }
    assert_eq!(snapshot(&mut ch), before, "a failed call changed the character");

    assert!(matches!(Character::new(model.clone(), &[f32::NAN]), Err(Error::NonFinite { .. })));
    assert!(matches!(Character::new(model.clone(), &[0.0; 12]), Err(Error::Length { .. })));
    let mut buf = vec![0.0f32; 10];
    assert!(matches!(
        ch.write_normals(&mut buf),
        Err(Error::BufferTooSmall { needed: 1716, got: 10, .. })
    ));

    // Valid calls still work afterwards, and set_betas takes effect at the next step.
    ch.set_betas(&[1.0]).unwrap();
    assert_eq!(ch.vertices(), &before[0][..], "outputs describe the last step until the next one");
    ch.step(&pose, &[0.1, 0.2, 0.3]).unwrap();
    assert_ne!(ch.vertices(), &before[0][..]);
    assert_eq!(ch.frame_index(), 2);
    ch.reset();
    assert_eq!(ch.frame_index(), 0);
}
