//! Reduced-precision storage (`ModelParams::pose_blend_shapes`, `ModelParams::dense_weights`):
//! the largest vertex error of each 16-bit mode against f32, measured on the `body_small` golden
//! cases (and against smplx's float64 reference), on `research_small` streamed through the
//! Character (against the golden vertices), and on the demo body over a walk; documented in
//! docs/KERNELS.md ("Reduced precision").
//!
//! Two kinds of assertions:
//! 1. A rigorous a-priori bound computed from the data (cannot flake): rounding a pose blend
//!    shape weight `w` to nearest even changes it by at most `u |w| + a`, with `u = 2^-11`, `a =
//!    2^-25` for f16 (11 significant bits; `a` covers f16's subnormal range, below 6.1e-5) and
//!    `u = 2^-8`, `a = 0` for bf16 (8 significant bits, f32's exponent range). So the rest offset
//!    of coordinate `c` moves by at most `e_c = sum_p |x_p| (u |w_pc| + a)` (`x` the pose
//!    feature), and the posed vertex by at most `sum_k |w_vk| |e|_2` (skinning blends rotations,
//!    each of norm 1), plus f32 rounding of both runs (1e-6 m allowance, 10x the f32-vs-float64
//!    error of the parity tests).
//! 2. The documented bound (docs/KERNELS.md) per mode: the measured maximum times a safety factor
//!    of 2 (other poses, kernel levels and summation orders move the worst case a little; the
//!    a-priori bound above is the hard limit, about 5x looser here).

use dsnet::body::BodyModel;
use dsnet::character::Character;
use dsnet::demo::body::demo_body;
use dsnet::kernels::{WeightStorage, Weights};
use dsnet::model::{Model, ModelParams};
use safetensors::tensor::Dtype;
use safetensors::SafeTensors;
use std::path::PathBuf;
use std::sync::Arc;

/// Documented largest vertex errors against f32, in micrometres (docs/KERNELS.md), each the
/// measured maximum times the safety factor 2 (see the module docs), rounded up.
const DOC_BODY_SMALL_F16_UM: f64 = 16.0;
const DOC_BODY_SMALL_BF16_UM: f64 = 150.0;
const DOC_DEMO_F16_UM: f64 = 3.0;
const DOC_DEMO_BF16_UM: f64 = 21.0;
const DOC_RESEARCH_F16_UM: f64 = 16.0;
const DOC_RESEARCH_BF16_UM: f64 = 150.0;

/// f32 rounding allowance of two runs (see the module docs), metres.
const F32_ALLOWANCE_M: f64 = 1e-6;

fn fixture_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

fn fixture(name: &str) -> Vec<u8> {
    let path = fixture_path(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn array(st: &SafeTensors, name: &str) -> Vec<f64> {
    let t = st.tensor(name).unwrap();
    match t.dtype() {
        Dtype::F64 => {
            t.data().chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()
        }
        Dtype::F32 => t
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64)
            .collect(),
        d => panic!("{name}: dtype {d:?}"),
    }
}

fn f32s(x: &[f64]) -> Vec<f32> {
    x.iter().map(|&v| v as f32).collect()
}

/// Largest Euclidean distance between corresponding vertices of two `[V, 3]` arrays.
fn max_vertex_dist(a: &[f32], b: impl Fn(usize) -> f64) -> f64 {
    a.chunks_exact(3)
        .enumerate()
        .map(|(v, p)| (0..3).map(|c| (p[c] as f64 - b(3 * v + c)).powi(2)).sum::<f64>().sqrt())
        .fold(0.0, f64::max)
}

fn params(pbs: WeightStorage, dense: WeightStorage) -> ModelParams {
    ModelParams { pose_blend_shapes: pbs, dense_weights: dense, ..Default::default() }
}

/// `(u, a)` of the a-priori rounding bound of a 16-bit storage (module docs).
fn rounding(storage: WeightStorage) -> (f64, f64) {
    match storage {
        WeightStorage::F16 => (2f64.powi(-11), 2f64.powi(-25)),
        WeightStorage::Bf16 => (2f64.powi(-8), 0.0),
        _ => (0.0, 0.0),
    }
}

/// The a-priori bound on each vertex's displacement (metres) when the pose blend shapes of
/// `body` are rounded to `storage`, for the pose feature of `ch`'s last step.
fn apriori_bounds(body: &BodyModel, ch: &Character, storage: WeightStorage) -> Vec<f64> {
    let (u, a) = rounding(storage);
    let Weights::F32(w) = &body.pose_dirs else { panic!("f32 reference body expected") };
    let x = pose_feature(ch.pose(), body.num_joints());
    let n3 = 3 * body.num_vertices();
    let mut e = vec![0.0f64; n3];
    for (p, &xp) in x.iter().enumerate() {
        let row = &w[p * n3..(p + 1) * n3];
        for (ec, &wc) in e.iter_mut().zip(row) {
            *ec += xp.abs() * (u * (wc as f64).abs() + a);
        }
    }
    (0..body.num_vertices())
        .map(|v| {
            let (_, ws) = body.skinning.row(v);
            let blend: f64 = ws.iter().map(|w| (*w as f64).abs()).sum();
            blend * (e[3 * v].powi(2) + e[3 * v + 1].powi(2) + e[3 * v + 2].powi(2)).sqrt()
        })
        .collect()
}

/// The pose feature (`R_j - I` for joints 1.., row-major) recomputed from axis-angles with
/// smplx's Rodrigues (via the crate's public rotation module).
fn pose_feature(pose: &[f32], joints: usize) -> Vec<f64> {
    let mut rot = vec![dsnet::body::rotation::IDENTITY; joints];
    dsnet::body::rotation::pose_rotations(pose, &mut rot);
    let mut f = vec![0.0f32; 9 * (joints - 1)];
    dsnet::body::rotation::pose_feature(&rot, &mut f);
    f.iter().map(|&v| v as f64).collect()
}

/// Checks the 16-bit run `got` against the f32 run `want` of the same step with the a-priori
/// bound; returns the largest vertex distance (metres).
fn check_step(body: &BodyModel, ch32: &Character, got: &[f32], storage: WeightStorage) -> f64 {
    let want = ch32.vertices();
    let bounds = apriori_bounds(body, ch32, storage);
    let mut worst = 0.0f64;
    for (v, b) in bounds.iter().enumerate() {
        let d = (0..3)
            .map(|c| (got[3 * v + c] as f64 - want[3 * v + c] as f64).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(
            d <= b + F32_ALLOWANCE_M,
            "{storage:?} vertex {v}: moved {d:e} m, a-priori bound {b:e} m + f32 allowance"
        );
        worst = worst.max(d);
    }
    let loosest = bounds.iter().copied().fold(0.0, f64::max);
    println!("  step: moved {:.3} um, largest a-priori bound {:.3} um", worst * 1e6, loosest * 1e6);
    worst
}

fn report(what: &str, storage: WeightStorage, worst_m: f64, doc_um: f64) {
    let um = worst_m * 1e6;
    println!(
        "{what} {storage:?}: largest vertex error vs f32 {um:.3} um (documented <= {doc_um} um)"
    );
    assert!(um <= doc_um, "{what} {storage:?}: {um:.3} um exceeds the documented {doc_um} um");
}

#[test]
fn pose_blend_shapes_16bit_on_body_small_golden_cases() {
    let bytes = fixture("body_small.body.safetensors");
    let body = BodyModel::from_bytes(&bytes).unwrap();
    let cases_bytes = fixture("body_small.cases.safetensors");
    let cases = SafeTensors::deserialize(&cases_bytes).unwrap();
    let (betas, poses, transl, verts) = (
        array(&cases, "betas"),
        array(&cases, "poses"),
        array(&cases, "transl"),
        array(&cases, "vertices"),
    );
    let n = betas.len() / 10;
    let v3 = 3 * body.num_vertices();
    let m32 = Arc::new(Model::from_body_bytes(&bytes, &ModelParams::default()).unwrap());
    for (storage, doc) in
        [(WeightStorage::F16, DOC_BODY_SMALL_F16_UM), (WeightStorage::Bf16, DOC_BODY_SMALL_BF16_UM)]
    {
        let m16 = Arc::new(
            Model::from_body_bytes(&bytes, &params(storage, WeightStorage::AsStored)).unwrap(),
        );
        assert_eq!(
            m16.body().pose_dirs.dtype_name(),
            if storage == WeightStorage::F16 { "F16" } else { "BF16" }
        );
        let (mut worst, mut worst_ref) = (0.0f64, 0.0f64);
        for c in 0..n {
            let b = f32s(&betas[c * 10..c * 10 + 10]);
            let (pose, t) = (f32s(&poses[c * 72..c * 72 + 72]), f32s(&transl[c * 3..c * 3 + 3]));
            let mut ch32 = Character::new(m32.clone(), &b).unwrap();
            let mut ch16 = Character::new(m16.clone(), &b).unwrap();
            ch32.step(&pose, &t).unwrap();
            let got = ch16.step(&pose, &t).unwrap().to_vec();
            worst = worst.max(check_step(&body, &ch32, &got, storage));
            let r = &verts[c * v3..(c + 1) * v3];
            worst_ref = worst_ref.max(max_vertex_dist(&got, |i| r[i]));
        }
        println!(
            "body_small {storage:?}: vs smplx float64 {:.3} um (the 1e-5 m parity bound holds: {})",
            worst_ref * 1e6,
            worst_ref <= 1e-5
        );
        report("body_small", storage, worst, doc);
    }
}

/// A walk where every joint moves (all 207 pose-feature entries non-zero).
fn walk_pose(t: usize) -> Vec<f32> {
    let phase = std::f32::consts::TAU * (t % 60) as f32 / 60.0;
    (0..72)
        .map(|i| {
            let amplitude = if i < 3 { 0.08 } else { 0.15 + 0.25 * ((i % 7) as f32 / 6.0) };
            amplitude * (phase + 0.9 * i as f32).sin() + 0.05 * (2.0 * phase + 0.4 * i as f32).cos()
        })
        .collect()
}

#[test]
fn pose_blend_shapes_16bit_on_the_demo_body_over_a_walk() {
    let body = demo_body();
    let m32 = Arc::new(Model::from_body(body.clone(), &ModelParams::default()).unwrap());
    let betas = [0.5, -0.2, 0.1, 0.3];
    for (storage, doc) in
        [(WeightStorage::F16, DOC_DEMO_F16_UM), (WeightStorage::Bf16, DOC_DEMO_BF16_UM)]
    {
        let m16 = Arc::new(
            Model::from_body(body.clone(), &params(storage, WeightStorage::AsStored)).unwrap(),
        );
        let mut ch32 = Character::new(m32.clone(), &betas).unwrap();
        let mut ch16 = Character::new(m16, &betas).unwrap();
        let mut worst = 0.0f64;
        // Every 4th frame of two walk cycles (the a-priori bound costs a 207 x 20670 pass).
        for t in (0..120).step_by(4) {
            let pose = walk_pose(t);
            let tr = [0.0, 0.0, 0.02 * t as f32];
            ch32.step(&pose, &tr).unwrap();
            let got = ch16.step(&pose, &tr).unwrap().to_vec();
            worst = worst.max(check_step(&body, &ch32, &got, storage));
        }
        report("demo walk", storage, worst, doc);
    }
}

/// research_small's golden poses, translations, betas and vertices.
fn research_golden() -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f64>) {
    let golden_bytes = fixture("research_small.cases.safetensors");
    let golden = SafeTensors::deserialize(&golden_bytes).unwrap();
    (
        f32s(&array(&golden, "poses")),
        f32s(&array(&golden, "transl")),
        f32s(&array(&golden, "betas")),
        array(&golden, "vertices"),
    )
}

/// research_small's body and dynamics loaded with `params`.
fn research_model(params: &ModelParams) -> Arc<Model> {
    let body_path = fixture_path("research_small.body.safetensors");
    let dyn_path = fixture_path("research_small.dsnet.safetensors");
    Arc::new(Model::load(Some(&body_path), Some(&dyn_path), params).unwrap())
}

#[test]
fn pose_blend_shapes_16bit_on_research_small_through_the_character() {
    let (poses, transl, betas, verts) = research_golden();
    let v3 = 572 * 3;
    let load = research_model;
    let m32 = load(&ModelParams::default());
    for (storage, doc) in
        [(WeightStorage::F16, DOC_RESEARCH_F16_UM), (WeightStorage::Bf16, DOC_RESEARCH_BF16_UM)]
    {
        let m16 = load(&params(storage, WeightStorage::AsStored));
        let mut ch32 = Character::new(m32.clone(), &betas).unwrap();
        let mut ch16 = Character::new(m16, &betas).unwrap();
        let (mut worst, mut worst_golden) = (0.0f64, 0.0f64);
        for n in 0..40 {
            let (pose, t) = (&poses[n * 72..(n + 1) * 72], &transl[n * 3..(n + 1) * 3]);
            let a = ch32.step(pose, t).unwrap().to_vec();
            let b = ch16.step(pose, t).unwrap().to_vec();
            // Same dynamics in both: the difference is the pose blend shapes' rounding only.
            assert_eq!(ch32.dynamic_offsets(), ch16.dynamic_offsets(), "frame {n}");
            worst = worst.max(max_vertex_dist(&b, |i| a[i] as f64));
            if n >= 2 {
                let g = &verts[(n - 2) * v3..(n - 1) * v3];
                worst_golden = worst_golden.max(max_vertex_dist(&b, |i| g[i]));
            }
        }
        println!("research_small {storage:?}: vs golden {:.3} um", worst_golden * 1e6);
        report("research_small (pose blend shapes)", storage, worst, doc);
    }
}

/// Documented largest vertex errors (micrometres) of the dense-weight modes and the combined
/// modes (pose blend shapes and dense weights both 16-bit), measured maximum times 2 (module
/// docs). There is no simple a-priori bound through the recurrent network, so only these hold.
const DOC_DENSE: [(&str, WeightStorage, WeightStorage, f64, f64); 4] = [
    // (label, pose blend shapes, dense weights, research_small um, demo walk um)
    ("dense f16", WeightStorage::AsStored, WeightStorage::F16, 0.6, 37.0),
    ("dense bf16", WeightStorage::AsStored, WeightStorage::Bf16, 1.2, 180.0),
    ("f16 pose blend shapes + dense f16", WeightStorage::F16, WeightStorage::F16, 16.0, 37.0),
    ("bf16 pose blend shapes + dense bf16", WeightStorage::Bf16, WeightStorage::Bf16, 150.0, 180.0),
];

#[test]
fn dense_weights_and_combined_16bit_on_research_small() {
    let (poses, transl, betas, verts) = research_golden();
    let v3 = 572 * 3;
    let load = research_model;
    let m32 = load(&ModelParams::default());
    for (label, pbs, dense, doc, _) in DOC_DENSE {
        let m16 = load(&params(pbs, dense));
        let mut ch32 = Character::new(m32.clone(), &betas).unwrap();
        let mut ch16 = Character::new(m16, &betas).unwrap();
        let (mut worst, mut worst_golden) = (0.0f64, 0.0f64);
        for n in 0..40 {
            let (pose, t) = (&poses[n * 72..(n + 1) * 72], &transl[n * 3..(n + 1) * 3]);
            let a = ch32.step(pose, t).unwrap().to_vec();
            let b = ch16.step(pose, t).unwrap().to_vec();
            worst = worst.max(max_vertex_dist(&b, |i| a[i] as f64));
            if n >= 2 {
                let g = &verts[(n - 2) * v3..(n - 1) * v3];
                worst_golden = worst_golden.max(max_vertex_dist(&b, |i| g[i]));
            }
        }
        println!("research_small {label}: vs golden {:.3} um", worst_golden * 1e6);
        let um = worst * 1e6;
        println!("research_small {label}: largest vertex error vs f32 {um:.3} um (documented <= {doc} um)");
        assert!(um <= doc, "research_small {label}: {um:.3} um exceeds the documented {doc} um");
    }
}

#[test]
fn dense_weights_and_combined_16bit_on_the_demo_model_over_a_walk() {
    use dsnet::demo::dynamics::DemoLatent;
    let m32 = Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &ModelParams::default()).unwrap());
    let betas = [0.5, -0.2, 0.1, 0.3];
    for (label, pbs, dense, _, doc) in DOC_DENSE {
        let m16 = Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &params(pbs, dense)).unwrap());
        let mut ch32 = Character::new(m32.clone(), &betas).unwrap();
        let mut ch16 = Character::new(m16, &betas).unwrap();
        let (mut worst, mut worst_offsets) = (0.0f64, 0.0f64);
        for t in 0..90 {
            let pose = walk_pose(t);
            let tr = [0.0, 0.03 * (t as f32 * 0.2).sin(), 0.02 * t as f32];
            let a = ch32.step(&pose, &tr).unwrap().to_vec();
            let b = ch16.step(&pose, &tr).unwrap().to_vec();
            worst = worst.max(max_vertex_dist(&b, |i| a[i] as f64));
            let o = ch32.dynamic_offsets();
            worst_offsets =
                worst_offsets.max(max_vertex_dist(ch16.dynamic_offsets(), |i| o[i] as f64));
        }
        let um = worst * 1e6;
        println!(
            "demo z8 walk {label}: largest vertex error vs f32 {um:.3} um (dynamic offsets {:.3} um; documented <= {doc} um)",
            worst_offsets * 1e6
        );
        assert!(um <= doc, "demo walk {label}: {um:.3} um exceeds the documented {doc} um");
    }
}

#[test]
fn storage_is_applied_at_load_and_overflow_is_refused() {
    use dsnet::demo::dynamics::DemoLatent;
    use dsnet::network::Layer;
    let m =
        Model::demo_with_dynamics(DemoLatent::Z8, &params(WeightStorage::Bf16, WeightStorage::F16))
            .unwrap();
    assert_eq!(m.body().pose_dirs.dtype_name(), "BF16");
    assert_eq!(m.body().shape_dirs.dtype_name(), "F32", "shape directions stay as stored");
    let d = m.dynamics().unwrap();
    let mut seen = 0;
    for layer in d.network().layers() {
        match layer {
            Layer::Dense(x) => assert_eq!(x.weight().dtype_name(), "F16"),
            Layer::Lstm(x) => {
                assert_eq!((x.weight_ih().dtype_name(), x.weight_hh().dtype_name()), ("F16", "F16"))
            }
            _ => continue,
        }
        seen += 1;
    }
    assert!(seen >= 2, "the demo network has LSTM and dense layers");
    // AsStored keeps the file's dtype; F32 widens a 16-bit file back.
    let m = Model::demo_with_dynamics(DemoLatent::Z8, &ModelParams::default()).unwrap();
    assert_eq!(m.body().pose_dirs.dtype_name(), "F32");
    let mut body = demo_body();
    body.pose_dirs = body.pose_dirs.to_storage(WeightStorage::F16);
    let m = Model::from_body(body.clone(), &ModelParams::default()).unwrap();
    assert_eq!(m.body().pose_dirs.dtype_name(), "F16");
    let m = Model::from_body(body, &params(WeightStorage::F32, WeightStorage::AsStored)).unwrap();
    assert_eq!(m.body().pose_dirs.dtype_name(), "F32");
    // A weight beyond f16's range (65504) is refused with an error naming the tensor; bf16 has
    // f32's range and keeps it.
    let mut body = demo_body();
    let Weights::F32(w) = &mut body.pose_dirs else { unreachable!() };
    w[5] = 1e5;
    let e = Model::from_body(body.clone(), &params(WeightStorage::F16, WeightStorage::AsStored))
        .unwrap_err();
    assert!(e.to_string().contains("pose_dirs"), "{e}");
    assert!(Model::from_body(body, &params(WeightStorage::Bf16, WeightStorage::AsStored)).is_ok());
}
