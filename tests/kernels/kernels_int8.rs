//! int8 pose blend shapes (`WeightStorage::Int8`, `Weights::I8`): every SIMD level against the
//! scalar reference and, bit for bit, against the same level on the dequantized f32 matrix (odd
//! sizes and tails); their vertex error against f32 on the golden bodies and the demo walk,
//! bounded a priori (cannot flake) and by the documented measured bound (docs/KERNELS.md, *int8
//! pose blend shapes*); the error of the scale layouts not chosen; and the body file's int8
//! tensors (round trip, and every malformed variant refused with the tensor named).

use dsnet::body::BodyModel;
use dsnet::character::Character;
use dsnet::demo::body::demo_body;
use dsnet::kernels::{scalar, Int8Weights, Isa, Kernels, WeightStorage, Weights};
use dsnet::model::{Model, ModelParams};
use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::Arc;

/// Documented largest vertex errors vs f32 (micrometres, docs/KERNELS.md): the measured maximum
/// times 2, rounded up (as for the 16-bit modes in tests/dynamics/precision.rs); on the demo walk
/// the goal, 0.1 mm (measured 81.3 um: quantization dominates, levels differ by f32
/// rounding only).
const DOC_BODY_SMALL_UM: f64 = 580.0;
const DOC_DEMO_WALK_UM: f64 = 100.0;
const DOC_RESEARCH_UM: f64 = 440.0;
/// The hard limit for keeping the mode: 0.5 mm on the demo walk.
const KEEP_LIMIT_UM: f64 = 500.0;
/// f32 rounding allowance of two runs, metres (as in tests/dynamics/precision.rs).
const F32_ALLOWANCE_M: f64 = 1e-6;

/// Deterministic xorshift values in `[-scale, scale)`.
fn pseudo(seed: u64, n: usize, scale: f32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
        })
        .collect()
}

/// The scalar reference plus every SIMD level this host runs (printed).
fn levels() -> Vec<Kernels> {
    let mut out = vec![Kernels::scalar()];
    for isa in [Isa::Avx2, Isa::Avx512, Isa::Neon] {
        if isa.is_available() {
            out.push(Kernels::for_isa(isa).unwrap());
            eprintln!("kernels_int8: testing level {isa}");
        } else {
            eprintln!("kernels_int8: level {isa} not available on this host: skipped");
        }
    }
    out
}

const ODD_COLS: [usize; 21] =
    [1, 2, 3, 4, 5, 7, 8, 9, 15, 16, 17, 31, 32, 33, 37, 63, 64, 65, 204, 207, 1001];

#[test]
fn int8_vecmat_acc_matches_scalar_and_the_dequantized_f32_kernel() {
    let levels = levels();
    let mut shapes: Vec<(usize, usize)> = Vec::new();
    for &r in &[0usize, 1, 3, 4, 5, 7, 8, 9, 13, 17] {
        shapes.extend(ODD_COLS.iter().map(|&c| (r, c)));
    }
    shapes.push((207, 20670));
    for (seed, &(rows, cols)) in shapes.iter().enumerate() {
        // Columns of very different magnitude (as the pose blend shapes' vertices).
        let mut w32 = pseudo(seed as u64 + 3, rows * cols, 0.05);
        for (i, v) in w32.iter_mut().enumerate() {
            *v *= 1.0 + (i % cols % 11) as f32 * 3.0;
        }
        let mut x = pseudo(seed as u64 + 33, rows, 1.0);
        x.iter_mut().enumerate().filter(|(i, _)| i % 5 == 2).for_each(|(_, v)| *v = 0.0);
        let y0 = pseudo(seed as u64 + 333, cols, 1.0);
        let w = Weights::I8(Int8Weights::quantize(&w32, cols).unwrap());
        let wf = Weights::F32(w.to_f32_vec());
        let mut scale: Vec<f32> = y0.iter().map(|v| v.abs()).collect();
        for (r, &xr) in x.iter().enumerate() {
            for (c, s) in scale.iter_mut().enumerate() {
                *s += (xr * wf.get(r * cols + c)).abs();
            }
        }
        let mut want = y0.clone();
        scalar::vecmat_acc(&w, rows, cols, 0, &x, &mut want);
        for k in &levels {
            let what = format!("int8 vecmat_acc {} [{rows}, {cols}]", k.isa());
            let (mut got, mut got_f32) = (y0.clone(), y0.clone());
            k.vecmat_acc(&w, rows, cols, &x, &mut got);
            k.vecmat_acc(&wf, rows, cols, &x, &mut got_f32);
            // Dequantized in registers to the f32 products `get` gives: the same bits as the
            // level's f32 kernel on the widened matrix (what the batch path multiplies with).
            let same = got.iter().zip(&got_f32).all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "{what}: differs from the level's f32 kernel on the dequantized matrix");
            for i in 0..cols {
                let tol = (rows as f32 + 1.0) * f32::EPSILON * scale[i] + f32::MIN_POSITIVE;
                let err = (got[i] - want[i]).abs();
                assert!(
                    err <= tol,
                    "{what}: [{i}] {} vs {} (err {err:e} > {tol:e})",
                    got[i],
                    want[i]
                );
            }
        }
    }
}

#[test]
fn int8_vecmat_acc_with_mismatched_scales_panics_on_every_level() {
    let w = Weights::I8(Int8Weights::quantize(&pseudo(1, 12, 1.0), 4).unwrap());
    for k in levels() {
        // 12 values as [2, 6]: the length matches, the 4 scales do not.
        let r = catch_unwind(AssertUnwindSafe(|| {
            k.vecmat_acc(&w, 2, 6, &[1.0, 1.0], &mut [0.0; 6]);
        }));
        assert!(
            r.is_err(),
            "{}: mismatched int8 scales must panic, not read out of bounds",
            k.isa()
        );
    }
}

// --------------------------------------------------------------------------------------------
// Error against f32
// --------------------------------------------------------------------------------------------

fn fixture_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

fn fixture(name: &str) -> Vec<u8> {
    let path = fixture_path(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn array(st: &SafeTensors, name: &str) -> Vec<f32> {
    let t = st.tensor(name).unwrap();
    match t.dtype() {
        Dtype::F64 => t
            .data()
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()) as f32)
            .collect(),
        Dtype::F32 => {
            t.data().chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()
        }
        d => panic!("{name}: dtype {d:?}"),
    }
}

fn int8_params() -> ModelParams {
    ModelParams { pose_blend_shapes: WeightStorage::Int8, ..Default::default() }
}

/// The pose feature (`R_j - I`, joints 1..) of `pose`.
fn pose_feature(pose: &[f32], joints: usize) -> Vec<f64> {
    let mut rot = vec![dsnet::body::rotation::IDENTITY; joints];
    dsnet::body::rotation::pose_rotations(pose, &mut rot);
    let mut f = vec![0.0f32; 9 * (joints - 1)];
    dsnet::body::rotation::pose_feature(&rot, &mut f);
    f.iter().map(|&v| v as f64).collect()
}

/// A-priori bound on each vertex's displacement (metres) by int8 pose blend shapes: a weight
/// moves by at most half its column's step, `s_c / 2` (plus the f32 rounding of `q s_c`, `2^-24
/// |w|`), so a rest offset coordinate by `e_c = sum_p |x_p| (s_c / 2 + 2^-24 |w_pc|)`, and the
/// posed vertex by `sum_k |w_vk| |e_v|` (skinning blends rotations of norm 1).
fn apriori_bounds(body: &BodyModel, q: &Int8Weights, pose: &[f32]) -> Vec<f64> {
    let x = pose_feature(pose, body.num_joints());
    let n3 = 3 * body.num_vertices();
    let mut e = vec![0.0f64; n3];
    for (p, &xp) in x.iter().enumerate() {
        let row = &q.values()[p * n3..(p + 1) * n3];
        for ((ec, &qc), &s) in e.iter_mut().zip(row).zip(q.scales()) {
            let (s, w) = (s as f64, (qc as f64 * s as f64).abs());
            *ec += xp.abs() * (0.5 * s + w * 2f64.powi(-24));
        }
    }
    (0..body.num_vertices())
        .map(|v| {
            let blend: f64 = body.skinning.row(v).1.iter().map(|w| (*w as f64).abs()).sum();
            blend * (e[3 * v].powi(2) + e[3 * v + 1].powi(2) + e[3 * v + 2].powi(2)).sqrt()
        })
        .collect()
}

/// Largest vertex distance (metres) of `got` from `want`, after checking every vertex against
/// its a-priori bound.
fn check_frame(what: &str, got: &[f32], want: &[f32], bounds: Option<&[f64]>) -> f64 {
    let mut worst = 0.0f64;
    for v in 0..want.len() / 3 {
        let d = (0..3)
            .map(|c| (got[3 * v + c] as f64 - want[3 * v + c] as f64).powi(2))
            .sum::<f64>()
            .sqrt();
        if let Some(b) = bounds {
            assert!(
                d <= b[v] + F32_ALLOWANCE_M,
                "{what} vertex {v}: moved {d:e} m, a-priori bound {:e} m",
                b[v]
            );
        }
        worst = worst.max(d);
    }
    worst
}

fn report(what: &str, worst_m: f64, doc_um: f64) {
    let um = worst_m * 1e6;
    println!("{what} int8: largest vertex error vs f32 {um:.3} um (documented <= {doc_um} um)");
    assert!(um <= doc_um, "{what} int8: {um:.3} um exceeds the documented {doc_um} um");
}

fn held_int8(m: &Model) -> &Int8Weights {
    match &m.body().pose_dirs {
        Weights::I8(q) => q,
        other => panic!("int8 pose blend shapes expected, held as {}", other.dtype_name()),
    }
}

#[test]
fn int8_pose_blend_shapes_on_body_small_golden_cases() {
    let bytes = fixture("body_small.body.safetensors");
    let body = BodyModel::from_bytes(&bytes).unwrap();
    let cases_bytes = fixture("body_small.cases.safetensors");
    let cases = SafeTensors::deserialize(&cases_bytes).unwrap();
    let (betas, poses, transl) =
        (array(&cases, "betas"), array(&cases, "poses"), array(&cases, "transl"));
    let m32 = Arc::new(Model::from_body_bytes(&bytes, &ModelParams::default()).unwrap());
    let m8 = Arc::new(Model::from_body_bytes(&bytes, &int8_params()).unwrap());
    let mut worst = 0.0f64;
    for c in 0..betas.len() / 10 {
        let (b, pose, t) =
            (&betas[c * 10..c * 10 + 10], &poses[c * 72..c * 72 + 72], &transl[c * 3..c * 3 + 3]);
        let mut ch32 = Character::new(m32.clone(), b).unwrap();
        let mut ch8 = Character::new(m8.clone(), b).unwrap();
        let want = ch32.step(pose, t).unwrap().to_vec();
        let got = ch8.step(pose, t).unwrap().to_vec();
        let bounds = apriori_bounds(&body, held_int8(&m8), pose);
        worst = worst.max(check_frame("body_small", &got, &want, Some(&bounds)));
    }
    report("body_small", worst, DOC_BODY_SMALL_UM);
}

/// A walk where every joint moves (all 207 pose-feature entries non-zero), as in
/// tests/dynamics/precision.rs and benches/common.
fn walk_pose(t: usize) -> Vec<f32> {
    let phase = std::f32::consts::TAU * (t % 60) as f32 / 60.0;
    (0..72)
        .map(|i| {
            let amplitude = if i < 3 { 0.08 } else { 0.15 + 0.25 * ((i % 7) as f32 / 6.0) };
            amplitude * (phase + 0.9 * i as f32).sin() + 0.05 * (2.0 * phase + 0.4 * i as f32).cos()
        })
        .collect()
}

/// Largest vertex error (metres) of `m` against `m32` over every `step`-th frame of two walk
/// cycles, each frame checked against the a-priori bound when `q` is given.
fn demo_walk_error(m32: &Arc<Model>, m: &Arc<Model>, q: Option<&Int8Weights>, step: usize) -> f64 {
    let betas = [0.5, -0.2, 0.1, 0.3];
    let mut ch32 = Character::new(m32.clone(), &betas).unwrap();
    let mut ch = Character::new(m.clone(), &betas).unwrap();
    let mut worst = 0.0f64;
    for t in (0..120).step_by(step) {
        let pose = walk_pose(t);
        let tr = [0.0, 0.0, 0.02 * t as f32];
        let want = ch32.step(&pose, &tr).unwrap().to_vec();
        let got = ch.step(&pose, &tr).unwrap().to_vec();
        let bounds = q.map(|q| apriori_bounds(m32.body(), q, &pose));
        worst = worst.max(check_frame("demo walk", &got, &want, bounds.as_deref()));
    }
    worst
}

#[test]
fn int8_pose_blend_shapes_on_the_demo_walk() {
    let body = demo_body();
    let m32 = Arc::new(Model::from_body(body.clone(), &ModelParams::default()).unwrap());
    let m8 = Arc::new(Model::from_body(body, &int8_params()).unwrap());
    assert_eq!(m8.body().pose_dirs.size_bytes(), 207 * 20670 + 4 * 20670);
    let worst = demo_walk_error(&m32, &m8, Some(held_int8(&m8)), 4);
    report("demo walk", worst, DOC_DEMO_WALK_UM);
    assert!(worst * 1e6 <= KEEP_LIMIT_UM);
}

#[test]
fn int8_pose_blend_shapes_on_research_small_through_the_character() {
    let cases_bytes = fixture("research_small.cases.safetensors");
    let golden = SafeTensors::deserialize(&cases_bytes).unwrap();
    let (poses, transl, betas) =
        (array(&golden, "poses"), array(&golden, "transl"), array(&golden, "betas"));
    let body_path = fixture_path("research_small.body.safetensors");
    let dyn_path = fixture_path("research_small.dsnet.safetensors");
    let load =
        |p: &ModelParams| Arc::new(Model::load(Some(&body_path), Some(&dyn_path), p).unwrap());
    let (m32, m8) = (load(&ModelParams::default()), load(&int8_params()));
    let mut ch32 = Character::new(m32.clone(), &betas).unwrap();
    let mut ch8 = Character::new(m8.clone(), &betas).unwrap();
    let mut worst = 0.0f64;
    for n in 0..40 {
        let (pose, t) = (&poses[n * 72..(n + 1) * 72], &transl[n * 3..(n + 1) * 3]);
        let want = ch32.step(pose, t).unwrap().to_vec();
        let got = ch8.step(pose, t).unwrap().to_vec();
        // Same dynamics in both: the difference is the pose blend shapes' quantization only.
        assert_eq!(ch32.dynamic_offsets(), ch8.dynamic_offsets(), "frame {n}");
        worst = worst.max(check_frame("research_small", &got, &want, None));
    }
    report("research_small", worst, DOC_RESEARCH_UM);
}

/// The scale layouts not chosen, measured as dequantized f32 matrices on the demo walk (the
/// quantization error is the whole difference): one scale per row (pose-feature entry); a row
/// scale times a column scale (two levels, 207 + 20670 scales); one scale per column and block of
/// 9 or 3 rows (one joint's rotation entries or a third of them: 23 or 69 x the scales). Printed
/// for docs/KERNELS.md; asserted: the order the table reports (blocks beat the single-scale
/// layouts, the chosen per-column layout is within 1.3x of per-row and meets the 0.1 mm goal).
#[test]
fn int8_scale_layouts_compared_on_the_demo_walk() {
    let body = demo_body();
    let m32 = Arc::new(Model::from_body(body.clone(), &ModelParams::default()).unwrap());
    let w = body.pose_dirs.to_f32_vec();
    let (rows, cols) = (body.pose_feature_len(), 3 * body.num_vertices());
    // Symmetric int8 of `w` with the scale `scale(r, c)` (of the group's largest magnitude / 127).
    let dequantized = |scale: &dyn Fn(usize, usize) -> f32| -> Vec<f32> {
        (0..w.len())
            .map(|i| {
                let s = scale(i / cols, i % cols);
                (w[i] / s).round().clamp(-127.0, 127.0) * s
            })
            .collect()
    };
    let positive = |m: f32| if m > 0.0 { m / 127.0 } else { 1.0 };
    let mut col_max = vec![0.0f32; cols];
    let mut row_max = vec![0.0f32; rows];
    for (i, v) in w.iter().enumerate() {
        col_max[i % cols] = col_max[i % cols].max(v.abs());
        row_max[i / cols] = row_max[i / cols].max(v.abs());
    }
    let mut row_of_normalized = vec![0.0f32; rows];
    for (i, v) in w.iter().enumerate() {
        if col_max[i % cols] > 0.0 {
            let r = &mut row_of_normalized[i / cols];
            *r = r.max(v.abs() / col_max[i % cols]);
        }
    }
    let block_max = |block: usize| {
        let mut m = vec![0.0f32; rows.div_ceil(block) * cols];
        for (i, v) in w.iter().enumerate() {
            let k = (i / cols / block) * cols + i % cols;
            m[k] = m[k].max(v.abs());
        }
        m
    };
    let (b9, b3) = (block_max(9), block_max(3));
    let error_of = |dequantized: Vec<f32>| {
        let mut b = body.clone();
        b.pose_dirs = Weights::F32(dequantized);
        let m = Arc::new(Model::from_body(b, &ModelParams::default()).unwrap());
        demo_walk_error(&m32, &m, None, 8) * 1e6
    };
    let m8 = Arc::new(Model::from_body(body.clone(), &int8_params()).unwrap());
    let column = demo_walk_error(&m32, &m8, None, 8) * 1e6;
    let row = error_of(dequantized(&|r, _| positive(row_max[r])));
    let two_level =
        error_of(dequantized(&|r, c| positive(col_max[c]) * row_of_normalized[r].max(1e-30)));
    let block9 = error_of(dequantized(&|r, c| positive(b9[(r / 9) * cols + c])));
    let block3 = error_of(dequantized(&|r, c| positive(b3[(r / 3) * cols + c])));
    println!("int8 scale layouts, demo walk (every 8th frame), largest vertex error vs f32 (um):");
    println!("  per column (chosen, {cols} scales): {column:.2}");
    println!("  per row ({rows} scales): {row:.2}");
    println!("  row x column ({} scales): {two_level:.2}", rows + cols);
    println!("  per column and 9-row block ({} scales): {block9:.2}", b9.len());
    println!("  per column and 3-row block ({} scales): {block3:.2}", b3.len());
    assert!(block3 < column && block9 < column, "row blocks should beat one scale per column");
    assert!(
        column <= 1.3 * row && column <= DOC_DEMO_WALK_UM,
        "per column {column} um, per row {row} um"
    );
}

// --------------------------------------------------------------------------------------------
// Load parameters and the body file
// --------------------------------------------------------------------------------------------

#[test]
fn int8_is_a_pose_blend_shape_storage_only_and_converts_back() {
    let e = Model::from_body(
        demo_body(),
        &ModelParams { dense_weights: WeightStorage::Int8, ..Default::default() },
    )
    .unwrap_err();
    assert!(e.to_string().contains("params.dense_weights"), "{e}");
    // Held int8 -> f32 dequantizes exactly to the values the kernels multiply with.
    let m8 = Model::from_body(demo_body(), &int8_params()).unwrap();
    let mut b = m8.body().clone();
    let f32s = b.pose_dirs.to_storage(WeightStorage::F32);
    assert_eq!(f32s.to_f32_vec(), b.pose_dirs.to_f32_vec());
    b.pose_dirs = f32s;
    let again = Model::from_body(b, &int8_params()).unwrap();
    assert_eq!(
        again.body().pose_dirs,
        m8.body().pose_dirs,
        "requantizing dequantized int8 changes nothing"
    );
}

/// `bytes` with tensor `name` replaced by `(dtype, shape, data)`, or removed (`None`).
fn rewrite(bytes: &[u8], name: &str, new: Option<(Dtype, Vec<usize>, Vec<u8>)>) -> Vec<u8> {
    let st = SafeTensors::deserialize(bytes).unwrap();
    let (_, meta) = SafeTensors::read_metadata(bytes).unwrap();
    let mut owned: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .filter(|(n, _)| n != name)
        .map(|(n, t)| (n, t.dtype(), t.shape().to_vec(), t.data().to_vec()))
        .collect();
    if let Some((d, s, data)) = new {
        owned.push((name.to_string(), d, s, data));
    }
    let views: Vec<(String, TensorView)> = owned
        .iter()
        .map(|(n, d, s, data)| (n.clone(), TensorView::new(*d, s.clone(), data).unwrap()))
        .collect();
    safetensors::serialize(views, meta.metadata()).unwrap()
}

#[test]
fn body_file_int8_round_trip_and_malformed_tensors() {
    let m8 = Model::from_body(demo_body(), &int8_params()).unwrap();
    let bytes = m8.body().to_bytes();
    let back = BodyModel::from_bytes(&bytes).unwrap();
    assert_eq!(back.pose_dirs, m8.body().pose_dirs, "int8 values and scales survive the file");
    let as_stored = Model::from_body_bytes(&bytes, &ModelParams::default()).unwrap();
    assert_eq!(as_stored.body().pose_dirs.dtype_name(), "I8");
    let q = held_int8(&m8);
    let nv3 = q.cols();
    let scales = |f: &dyn Fn(usize, f32) -> f32| -> Vec<u8> {
        q.scales().iter().enumerate().flat_map(|(i, &s)| f(i, s).to_le_bytes()).collect()
    };
    let err = |b: Vec<u8>| BodyModel::from_bytes(&b).unwrap_err().to_string();
    for (bad, want) in [
        (-1.0f32, "expected finite and positive"),
        (0.0, "expected finite and positive"),
        (f32::NAN, "pose_dirs.scales"),
        (f32::INFINITY, "pose_dirs.scales"),
    ] {
        let data = scales(&|i, s| if i == 17 { bad } else { s });
        let e = err(rewrite(&bytes, "pose_dirs.scales", Some((Dtype::F32, vec![nv3], data))));
        assert!(e.contains("pose_dirs.scales") && e.contains(want), "{bad}: {e}");
    }
    let short = scales(&|_, s| s)[4..].to_vec();
    let e = err(rewrite(&bytes, "pose_dirs.scales", Some((Dtype::F32, vec![nv3 - 1], short))));
    assert!(e.contains("pose_dirs.scales") && e.contains("shape"), "{e}");
    let as_f16: Vec<u8> =
        q.scales().iter().flat_map(|&s| half::f16::from_f32(s).to_le_bytes()).collect();
    let e = err(rewrite(&bytes, "pose_dirs.scales", Some((Dtype::F16, vec![nv3], as_f16))));
    assert!(e.contains("pose_dirs.scales") && e.contains("dtype"), "{e}");
    let e = err(rewrite(&bytes, "pose_dirs.scales", None));
    assert!(e.contains("pose_dirs.scales") && e.contains("missing"), "{e}");
    // -128 is outside the symmetric range.
    let mut values: Vec<u8> = q.values().iter().map(|&v| v as u8).collect();
    values[5] = 0x80;
    let e = err(rewrite(&bytes, "pose_dirs", Some((Dtype::I8, vec![207, nv3], values))));
    assert!(e.contains("-128"), "{e}");
    // Scales next to f32 pose blend shapes are a contradiction, not ignored.
    let f32_bytes = demo_body().to_bytes();
    let data = scales(&|_, s| s);
    let e = err(rewrite(&f32_bytes, "pose_dirs.scales", Some((Dtype::F32, vec![nv3], data))));
    assert!(e.contains("pose_dirs.scales") && e.contains("not I8"), "{e}");
    // Only the pose blend shapes may be int8.
    let (_, shape) =
        dsnet::format::TensorFile::parse(&f32_bytes).unwrap().tensor_info("shape_dirs").unwrap();
    let n: usize = shape.iter().product();
    let e = err(rewrite(&f32_bytes, "shape_dirs", Some((Dtype::I8, shape, vec![1; n]))));
    assert!(e.contains("shape_dirs") && e.contains("dtype"), "{e}");
}
