//! SMPL forward parity against smplx's `lbs()` in float64 (golden fixture `body_small`).
//!
//! `body_small.body.safetensors` is the converter's output for the golden `body_small.npz`;
//! `body_small.cases.safetensors` holds six cases computed by smplx in float64 (case 0 the zero
//! pose, case 1 a 1e-9 rad root rotation, case 2 a rotation of pi - 1e-4 at joint 1).
//! Tolerance: 1e-5 m on every vertex and joint (the bound for an f32 runtime; the f32
//! rounding of the inputs and of the blend-shape sums is about 1e-6 m at this body's scale).

use dsnet::body::BodyModel;
use dsnet::character::Character;
use dsnet::model::{Model, ModelParams};
use safetensors::tensor::Dtype;
use safetensors::SafeTensors;
use std::sync::Arc;

const TOLERANCE_M: f64 = 1e-5;

fn fixture(name: &str) -> Vec<u8> {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn f64_array(st: &SafeTensors, name: &str) -> (Vec<f64>, Vec<usize>) {
    let t = st.tensor(name).unwrap();
    assert_eq!(t.dtype(), Dtype::F64, "{name}");
    let v = t.data().chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect();
    (v, t.shape().to_vec())
}

fn max_abs_diff(a: &[f32], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(&x, &y)| (x as f64 - y).abs()).fold(0.0, f64::max)
}

#[test]
fn body_small_matches_smplx_float64_reference() {
    check_body_small(&ModelParams::default());
}

/// The same parity at every kernel level this host runs (the pose blend shapes and LBS are
/// SIMD kernels; the 1e-5 m bound holds at each).
#[test]
fn body_small_parity_holds_at_every_kernel_level() {
    for isa in dsnet::kernels::Isa::ALL.into_iter().filter(|i| i.is_available()) {
        println!("level {isa}:");
        check_body_small(&ModelParams { isa: Some(isa), ..Default::default() });
    }
}

fn check_body_small(params: &ModelParams) {
    let body = BodyModel::from_bytes(&fixture("body_small.body.safetensors")).unwrap();
    assert_eq!((body.num_vertices(), body.num_joints(), body.num_betas), (572, 24, 10));
    let model = Arc::new(Model::from_body(body, params).unwrap());
    let cases_bytes = fixture("body_small.cases.safetensors");
    let cases = SafeTensors::deserialize(&cases_bytes).unwrap();
    let (betas, bs) = f64_array(&cases, "betas");
    let (poses, _) = f64_array(&cases, "poses");
    let (transl, _) = f64_array(&cases, "transl");
    let (verts, _) = f64_array(&cases, "vertices");
    let (joints, _) = f64_array(&cases, "joints");
    let n = bs[0];
    assert_eq!(n, 6);
    let (v3, j3) = (572 * 3, 24 * 3);
    let f32s = |x: &[f64]| x.iter().map(|&v| v as f32).collect::<Vec<f32>>();
    let (mut worst_v, mut worst_j) = (0.0f64, 0.0f64);
    for c in 0..n {
        let mut ch = Character::new(model.clone(), &f32s(&betas[c * 10..c * 10 + 10])).unwrap();
        let out = ch
            .step(&f32s(&poses[c * 72..c * 72 + 72]), &f32s(&transl[c * 3..c * 3 + 3]))
            .unwrap()
            .to_vec();
        let dv = max_abs_diff(&out, &verts[c * v3..(c + 1) * v3]);
        let dj = max_abs_diff(ch.joints(), &joints[c * j3..(c + 1) * j3]);
        println!("case {c}: max vertex error {dv:.3e} m, max joint error {dj:.3e} m");
        assert!(dv <= TOLERANCE_M, "case {c}: vertex error {dv:e} m > {TOLERANCE_M:e}");
        assert!(dj <= TOLERANCE_M, "case {c}: joint error {dj:e} m > {TOLERANCE_M:e}");
        worst_v = worst_v.max(dv);
        worst_j = worst_j.max(dj);
    }
    println!("all cases: max vertex error {worst_v:.3e} m, max joint error {worst_j:.3e} m");
}

/// The skinning transforms map the rest-pose points (shaped template + rest offsets) to the
/// posed vertices: blending them with the skinning weights reproduces the output (what a GPU
/// skinning shader does), and the joints are the transforms applied to the rest joints.
#[test]
fn skinning_transforms_reproduce_vertices_and_joints() {
    let body = BodyModel::from_bytes(&fixture("body_small.body.safetensors")).unwrap();
    let model = Arc::new(Model::from_body(body, &ModelParams::default()).unwrap());
    let cases_bytes = fixture("body_small.cases.safetensors");
    let cases = SafeTensors::deserialize(&cases_bytes).unwrap();
    let (poses, _) = f64_array(&cases, "poses");
    let (betas, _) = f64_array(&cases, "betas");
    let pose: Vec<f32> = poses[3 * 72..4 * 72].iter().map(|&v| v as f32).collect();
    let b: Vec<f32> = betas[30..40].iter().map(|&v| v as f32).collect();
    let mut ch = Character::new(model.clone(), &b).unwrap();
    ch.step(&pose, &[0.3, -1.0, 2.0]).unwrap();
    let a = ch.skinning_transforms();
    let rest: Vec<f32> =
        ch.shaped_template().iter().zip(ch.rest_offsets()).map(|(s, o)| s + o).collect();
    let sk = &model.body().skinning;
    let mut worst = 0.0f32;
    for v in 0..model.num_vertices() {
        let (js, ws) = sk.row(v);
        let mut p = [0.0f32; 3];
        for (&j, &w) in js.iter().zip(ws) {
            let m = &a[16 * j as usize..16 * j as usize + 16];
            assert_eq!(&m[12..], &[0.0, 0.0, 0.0, 1.0]);
            for i in 0..3 {
                p[i] += w
                    * (m[4 * i] * rest[3 * v]
                        + m[4 * i + 1] * rest[3 * v + 1]
                        + m[4 * i + 2] * rest[3 * v + 2]
                        + m[4 * i + 3]);
            }
        }
        for (pi, out) in p.iter().zip(&ch.vertices()[3 * v..3 * v + 3]) {
            worst = worst.max((pi - out).abs());
        }
    }
    // Weights sum to 1 within 1e-4 only, so the translation blends with that error (2 m * 1e-4).
    assert!(worst < 3e-4, "{worst}");
    for j in 0..model.num_joints() {
        let m = &a[16 * j..16 * j + 16];
        let r = &ch.rest_joints()[3 * j..3 * j + 3];
        for i in 0..3 {
            let p = m[4 * i] * r[0] + m[4 * i + 1] * r[1] + m[4 * i + 2] * r[2] + m[4 * i + 3];
            assert!((p - ch.joints()[3 * j + i]).abs() < 1e-5, "joint {j}");
        }
    }
}
