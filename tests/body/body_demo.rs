//! The embedded demo body: SMPL's sizes, a closed outward-oriented genus-0 surface, plausible
//! proportions, joints inside the body, skinning and blend-shape structure, file round trip.

use dsnet::body::BodyModel;
use dsnet::body::{SMPL_JOINT_NAMES, SMPL_PARENTS};
use dsnet::character::Character;
use dsnet::demo::body::{build_demo_body, demo_body};
use dsnet::model::Model;
use std::collections::HashMap;
use std::sync::Arc;

#[test]
fn has_smpl_sizes_and_tree() {
    let b = demo_body();
    b.validate().unwrap();
    assert_eq!(b.num_vertices(), 6890);
    assert_eq!(b.num_faces(), 13776);
    assert_eq!(b.num_joints(), 24);
    assert_eq!(b.parents, SMPL_PARENTS);
    assert_eq!(b.joint_names, SMPL_JOINT_NAMES);
    assert_eq!((b.num_betas, b.num_expression), (10, 0));
    assert_eq!(b.pose_feature_len(), 207);
}

#[test]
fn is_a_closed_consistently_oriented_genus_0_surface() {
    let b = demo_body();
    // Every directed edge appears once, and its reverse once: closed, manifold, consistent.
    let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
    for t in &b.triangles {
        assert!(t[0] != t[1] && t[1] != t[2] && t[0] != t[2], "degenerate triangle {t:?}");
        for (a, c) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            *directed.entry((a, c)).or_default() += 1;
        }
    }
    for (&(a, c), &n) in &directed {
        assert_eq!(n, 1, "edge {a}-{c} used twice in the same direction");
        assert_eq!(directed.get(&(c, a)), Some(&1), "edge {a}-{c} is a border");
    }
    let edges = directed.len() / 2;
    let euler = b.num_vertices() as i64 - edges as i64 + b.num_faces() as i64;
    assert_eq!(euler, 2, "V - E + F");
    // Outward orientation: positive signed volume (divergence theorem).
    let p = |i: u32| {
        let i = i as usize * 3;
        [b.template[i] as f64, b.template[i + 1] as f64, b.template[i + 2] as f64]
    };
    let volume: f64 = b
        .triangles
        .iter()
        .map(|t| {
            let (a, bb, c) = (p(t[0]), p(t[1]), p(t[2]));
            (a[0] * (bb[1] * c[2] - bb[2] * c[1]) - a[1] * (bb[0] * c[2] - bb[2] * c[0])
                + a[2] * (bb[0] * c[1] - bb[1] * c[0]))
                / 6.0
        })
        .sum();
    // A 1.7 m adult is roughly 0.06 - 0.1 m^3.
    assert!(volume > 0.03 && volume < 0.15, "volume {volume} m^3");
}

#[test]
fn has_human_proportions_y_up() {
    let b = demo_body();
    let axis = |k: usize| {
        let vals = b.template.iter().skip(k).step_by(3);
        let min = vals.clone().copied().fold(f32::INFINITY, f32::min);
        let max = vals.copied().fold(f32::NEG_INFINITY, f32::max);
        (min, max)
    };
    let (x, y, z) = (axis(0), axis(1), axis(2));
    assert!((y.1 - y.0 - 1.70).abs() < 0.02, "height {y:?}");
    assert!(y.0.abs() < 1e-6, "feet on the ground: {y:?}");
    assert!(x.1 - x.0 > 0.5 && x.1 - x.0 < 0.8, "width {x:?}");
    assert!(z.1 - z.0 > 0.2 && z.1 - z.0 < 0.4, "depth {z:?}");
}

/// Generalized winding number of a closed mesh around `q` (1 inside, 0 outside).
fn winding_number(b: &BodyModel, q: [f64; 3]) -> f64 {
    let p = |i: u32| {
        let i = i as usize * 3;
        [
            b.template[i] as f64 - q[0],
            b.template[i + 1] as f64 - q[1],
            b.template[i + 2] as f64 - q[2],
        ]
    };
    let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let dot = |a: [f64; 3], c: [f64; 3]| a[0] * c[0] + a[1] * c[1] + a[2] * c[2];
    let total: f64 = b
        .triangles
        .iter()
        .map(|t| {
            let (a, bb, c) = (p(t[0]), p(t[1]), p(t[2]));
            let det = a[0] * (bb[1] * c[2] - bb[2] * c[1]) - a[1] * (bb[0] * c[2] - bb[2] * c[0])
                + a[2] * (bb[0] * c[1] - bb[1] * c[0]);
            let (la, lb, lc) = (norm(a), norm(bb), norm(c));
            let den = la * lb * lc + dot(a, bb) * lc + dot(bb, c) * la + dot(c, a) * lb;
            2.0 * det.atan2(den)
        })
        .sum();
    total / (4.0 * std::f64::consts::PI)
}

#[test]
fn rest_joints_lie_inside_the_body_in_smpl_order() {
    let model = Arc::new(Model::demo());
    let ch = Character::new(model.clone(), &[]).unwrap();
    let j = ch.rest_joints();
    let b = model.body();
    for k in 0..24 {
        let q = [j[3 * k] as f64, j[3 * k + 1] as f64, j[3 * k + 2] as f64];
        let w = winding_number(b, q);
        assert!(
            (w - 1.0).abs() < 1e-3,
            "joint {} at {q:?}: winding number {w}",
            SMPL_JOINT_NAMES[k]
        );
    }
    // Anatomy: left is +x, the head is above the neck above the pelvis above the knees.
    let y = |k: usize| j[3 * k + 1];
    assert!(j[3] > 0.05 && j[6] < -0.05, "hips");
    assert!(y(15) > y(12) && y(12) > y(9) && y(9) > y(0) && y(0) > y(4) && y(4) > y(7));
    assert!(y(16) > y(18) && y(18) > y(20), "arms hang down");
    // A shape coefficient changes the joints (height: direction 0).
    let tall = Character::new(model, &[2.0]).unwrap();
    assert!(tall.rest_joints()[3 * 15 + 1] > y(15) + 0.05);
}

#[test]
fn skinning_and_blend_shapes_have_smpl_structure() {
    let b = demo_body();
    let mut max_influences = 0;
    for v in 0..b.num_vertices() {
        let (js, ws) = b.skinning.row(v);
        max_influences = max_influences.max(js.len());
        assert!(!js.is_empty() && ws.iter().all(|&w| w > 0.0 && w <= 1.0));
        let sum: f32 = ws.iter().sum();
        assert!((sum - 1.0).abs() < 1e-5, "vertex {v}: {sum}");
    }
    assert!((2..=4).contains(&max_influences));
    // Every joint drives some vertices, and the regressor is sparse.
    for j in 0..24u32 {
        assert!(b.skinning.indices.contains(&j), "joint {j} skins nothing");
    }
    assert!(b.joint_regressor.nnz() < 24 * 200);
    // Dense pose blend shapes: every entry non-zero, small.
    let pose = b.pose_dirs.to_f32_vec();
    assert_eq!(pose.len(), 207 * 3 * 6890);
    assert!(pose.iter().all(|&x| x != 0.0 && x.abs() < 0.01));
    let shape = b.shape_dirs.to_f32_vec();
    assert!(shape.iter().all(|x| x.abs() < 0.2));
}

#[test]
fn is_deterministic_and_round_trips_through_a_body_file() {
    let a = build_demo_body();
    let b = demo_body();
    assert!(a == b);
    let bytes = b.to_bytes();
    assert_eq!(bytes, a.to_bytes(), "deterministic bytes");
    let c = BodyModel::from_bytes(&bytes).unwrap();
    assert!(c == b);
    assert_eq!(c.fingerprint_topology(), b.fingerprint_topology());
    assert_eq!(c.fingerprint_rest_shape(), b.fingerprint_rest_shape());
    assert_eq!(b.fingerprint_topology().len(), 16);
    // Through a file on disk as well.
    let path =
        std::env::temp_dir().join(format!("dsnet_demo_{}.body.safetensors", std::process::id()));
    std::fs::write(&path, &bytes).unwrap();
    let d = BodyModel::load(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert!(d == b);
}

#[test]
fn build_time_is_small() {
    let t = std::time::Instant::now();
    let b = build_demo_body();
    let dt = t.elapsed();
    println!("demo body built in {dt:?} ({} vertices)", b.num_vertices());
    // Generous bound for an unoptimized build on a loaded machine; the release build is ~10x faster.
    assert!(dt.as_secs_f64() < 20.0);
}
