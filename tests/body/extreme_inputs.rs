//! Extreme but valid inputs (issue 13, section 4; documented in docs/RELIABILITY.md, "Extreme
//! but valid inputs"): rotations near pi and shifted by multiples of 2 pi, tiny and huge
//! translations, betas at +-5 sigma and beyond. What is checked, and why each bound:
//!
//! - **The same rotation written differently poses the same body.** `theta` and `theta + 2 pi k`
//!   about one axis, and `pi - e` about `a` against `pi + e` about `a` (= `pi - e` about `-a`),
//!   are one rotation. SMPL computes the rotation in f64 from the f32 axis-angle, so the bodies
//!   agree to the f32 rounding of the input angle: an f32 angle of about 2 pi k carries an error
//!   of up to half an ulp (2.4e-7 k rad at k <= 4), which moves a vertex at 1 m from the joint by
//!   as much; the bound is 1e-6 m per unit of k plus 1e-6 m for the posed sums.
//! - **The research features see the representation, by design.** The research code's angular
//!   velocity is `vec(dq) a / dt` of unit quaternions without sign correction (DSNET_REFERENCE):
//!   `theta + 2 pi` flips the quaternion's sign, so a pose sequence that jumps by 2 pi between
//!   frames (a wrapped exporter) gives another velocity than the continuous one. The test
//!   measures how much that changes the demo's dynamic offsets, and bounds only finiteness and
//!   the demo's saturation (its LSTM is bounded: offsets stay below 0.1 m): the documented
//!   remedy is to feed continuous poses (what `dsnet.motion`'s readers and resampling give).
//! - **Translations are positions in f32.** A body at 1e4 m has vertices with about 1 mm of f32
//!   resolution (ulp(1e4) = 9.8e-4), so against the same motion at the origin, shifted, the
//!   vertices agree within 2 ulp of the coordinate; tiny translations (1e-30, subnormal 1e-40)
//!   give the origin's body to the bit after the addition rounds them away.
//! - **Betas far outside the training range give a finite, smooth body**: +-5 and +-50 (the
//!   accepted range is +-1e3), with vertices that move linearly in the betas (shape blend
//!   shapes are linear: the body at 2 b minus the body at b equals the body at b minus the
//!   template, to f32 rounding of the sums).

use dsnet::character::Character;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::model::{Model, ModelParams};
use std::f32::consts::PI;
use std::sync::Arc;

fn body_only() -> Arc<Model> {
    Arc::new(Model::load_body(None, &ModelParams::default()).unwrap())
}

fn demo() -> Arc<Model> {
    Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &ModelParams::default()).unwrap())
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

fn all_finite(c: &Character) -> bool {
    c.vertices().iter().chain(c.joints()).chain(c.dynamic_offsets()).all(|v| v.is_finite())
}

/// A walk-like pose at frame `t`, every joint moving a little.
fn pose(t: usize) -> Vec<f32> {
    (0..72).map(|i| 0.25 * (0.09 * t as f32 + 0.7 * i as f32).sin()).collect()
}

/// Joint `j`'s axis-angle set to `angle` about the unit `axis`.
fn with_joint(mut p: Vec<f32>, j: usize, axis: [f32; 3], angle: f32) -> Vec<f32> {
    for (k, a) in axis.iter().enumerate() {
        p[3 * j + k] = a * angle;
    }
    p
}

#[test]
fn one_rotation_written_differently_poses_the_same_body() {
    let model = body_only();
    let mut a = Character::new(Arc::clone(&model), &[0.5, -1.0]).unwrap();
    let mut b = Character::new(Arc::clone(&model), &[0.5, -1.0]).unwrap();
    let axis = [0.6, 0.0, 0.8];
    for (j, theta) in [(0usize, 0.7f32), (1, 2.9), (16, -1.3), (18, 0.0)] {
        for k in 1..=4 {
            let shifted = theta + 2.0 * PI * k as f32;
            let va = a.step(&with_joint(pose(3), j, axis, theta), &[0.0; 3]).unwrap().to_vec();
            let vb = b.step(&with_joint(pose(3), j, axis, shifted), &[0.0; 3]).unwrap().to_vec();
            let d = max_diff(&va, &vb);
            assert!(d <= 1e-6 * (k as f32 + 1.0), "joint {j}, {theta} + 2 pi {k}: {d} m");
        }
    }
    // Near pi: pi - e about `axis` is the rotation by pi + e about `-axis` (= -(pi + e) about
    // `axis` = 2 pi - (pi + e)); the two writings of one rotation.
    for e in [1e-1f32, 1e-3, 1e-6, 0.0] {
        let neg = [-axis[0], -axis[1], -axis[2]];
        let va = a.step(&with_joint(pose(5), 17, axis, PI - e), &[0.0; 3]).unwrap().to_vec();
        let vb = b.step(&with_joint(pose(5), 17, neg, PI + e), &[0.0; 3]).unwrap().to_vec();
        let d = max_diff(&va, &vb);
        // PI + e rounds in f32 (ulp(pi) = 2.4e-7): the same half-ulp bound as above.
        assert!(d <= 2e-6, "near pi, e = {e}: {d} m");
        assert!(va.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn a_wrapped_pose_sequence_changes_the_research_velocity_but_stays_finite_and_bounded() {
    let model = demo();
    let mut continuous = Character::new(Arc::clone(&model), &[]).unwrap();
    let mut wrapped = Character::new(Arc::clone(&model), &[]).unwrap();
    // The left hip turns steadily through pi (0.05 rad a frame); the wrapped writing jumps from
    // pi - to -pi + (a 2 pi change of the axis-angle), as an exporter that wraps at pi gives.
    let axis = [0.0, 0.0, 1.0];
    let (mut largest, mut largest_diff) = (0.0f32, 0.0f32);
    for t in 0..90 {
        let angle = 2.5 + 0.05 * t as f32;
        let w = if angle > PI { angle - 2.0 * PI } else { angle };
        let tr = [0.0, 0.0, 0.01 * t as f32];
        continuous.step(&with_joint(pose(t), 1, axis, angle), &tr).unwrap();
        wrapped.step(&with_joint(pose(t), 1, axis, w), &tr).unwrap();
        assert!(all_finite(&continuous) && all_finite(&wrapped), "frame {t}");
        let d = max_diff(continuous.dynamic_offsets(), wrapped.dynamic_offsets());
        largest_diff = largest_diff.max(d);
        largest = largest.max(continuous.dynamic_offsets().iter().fold(0.0, |m, v| m.max(v.abs())));
        // The posed bodies differ only by the dynamic offsets (SMPL sees one rotation).
    }
    println!(
        "wrapped vs continuous hip through pi: largest dynamic-offset difference {:.2} mm \
         (largest offset {:.2} mm)",
        1e3 * largest_diff,
        1e3 * largest
    );
    assert!(largest_diff < 0.1 && largest < 0.1, "{largest_diff} {largest}");
}

#[test]
fn huge_and_tiny_translations_keep_the_body_to_f32_resolution() {
    let model = demo();
    let far = [1e4f32, -1e4, 1e4];
    let mut origin = Character::new(Arc::clone(&model), &[]).unwrap();
    let mut away = Character::new(Arc::clone(&model), &[]).unwrap();
    let mut tiny = Character::new(Arc::clone(&model), &[]).unwrap();
    let mut worst_offsets = 0.0f32;
    for t in 0..40 {
        let step = [0.0, 0.02 * (0.3 * t as f32).sin(), 0.015 * t as f32];
        let shifted = [far[0] + step[0], far[1] + step[1], far[2] + step[2]];
        let small = [step[0] + 1e-30, step[1] + 1e-40, step[2]];
        let vo = origin.step(&pose(t), &step).unwrap().to_vec();
        let va = away.step(&pose(t), &shifted).unwrap().to_vec();
        let vt = tiny.step(&pose(t), &small).unwrap().to_vec();
        assert!(all_finite(&away) && all_finite(&tiny), "frame {t}");
        // Tiny translations round away: the origin's body bit for bit.
        assert!(vo == vt, "frame {t}: tiny translations changed the body");
        // Far away: the same body shifted, to 2 ulp of a 1e4 m coordinate; the dynamics see
        // velocities from f32 positions with 1 mm resolution there, so their offsets may differ.
        // The skinning transforms (near rotations, blended) carry an offset difference into
        // the vertex at most about its size: bound 3 x the largest offset difference.
        let ulp = 1e4f32.next_up() - 1e4;
        let dyn_d = max_diff(origin.dynamic_offsets(), away.dynamic_offsets());
        for (i, (o, a)) in vo.iter().zip(&va).enumerate() {
            let d = (a - far[i % 3] - o).abs();
            assert!(d <= 2.0 * ulp + 3.0 * dyn_d + 1e-5, "frame {t} value {i}: {d} m");
        }
        worst_offsets = worst_offsets.max(dyn_d);
    }
    println!(
        "1e4 m from the origin: dynamic offsets differ by up to {:.3} mm",
        1e3 * worst_offsets
    );
    assert!(worst_offsets < 0.01, "{worst_offsets}");
}

#[test]
fn betas_far_outside_the_training_range_give_a_finite_linear_body() {
    let model = body_only();
    let template = Character::new(Arc::clone(&model), &[]).unwrap().vertices().to_vec();
    for scale in [5.0f32, -5.0, 50.0, -50.0] {
        let b: Vec<f32> = (0..10).map(|i| scale * if i % 2 == 0 { 1.0 } else { -0.5 }).collect();
        let b2: Vec<f32> = b.iter().map(|v| 2.0 * v).collect();
        let one = Character::new(Arc::clone(&model), &b).unwrap().vertices().to_vec();
        let two = Character::new(Arc::clone(&model), &b2).unwrap().vertices().to_vec();
        assert!(one.iter().chain(&two).all(|v| v.is_finite()), "betas {scale}");
        // Linear in the betas: two - one == one - template, to the f32 rounding of the sums
        // (relative to the largest shape displacement).
        let disp = max_diff(&one, &template);
        let lin = one
            .iter()
            .zip(&two)
            .zip(&template)
            .map(|((o, t2), t)| ((t2 - o) - (o - t)).abs())
            .fold(0.0, f32::max);
        assert!(lin <= 1e-5 * disp.max(1.0), "betas {scale}: {lin} m off linear ({disp} m)");
    }
}
