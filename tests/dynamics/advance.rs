//! The game-loop behaviour of a character (issue 10): `advance` at any frame rate, the state
//! blob's version 2 (and version 1 blobs of the previous library), the start-up ramp,
//! teleports, gain, vertex weights and the level of detail, on the demo dynamics (60 fps).
//!
//! Exactness claims are bit-for-bit (`assert_eq!` on f32 slices): `advance` runs the same stages
//! as `step` on the same inputs. The interpolated frames are checked against the documented
//! formula recomputed here.

use dsnet::body::rotation::{interpolate_pose, interpolate_translation, rodrigues};
use dsnet::character::Character;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::kernels::Isa;
use dsnet::model::{Model, ModelParams, PlaybackParams};
use std::sync::Arc;

const FPS: f64 = 60.0;

fn model_with(playback: PlaybackParams) -> Arc<Model> {
    let params = ModelParams { isa: Some(Isa::Scalar), playback, ..Default::default() };
    Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &params).unwrap())
}

fn model() -> Arc<Model> {
    model_with(PlaybackParams::default())
}

/// The walk of the v1-blob fixture (and a jump of the hips), at time `t` seconds.
fn walk_at(t: f64, j: usize) -> (Vec<f32>, [f32; 3]) {
    let t = t as f32;
    let mut p = vec![0.0f32; 3 * j];
    p[3] = 0.5 * (6.0 * t).sin();
    p[6] = -0.5 * (6.0 * t).sin();
    p[3 * 16 + 2] = -1.0 + 0.3 * (6.0 * t).cos();
    p[3 * 17 + 2] = 1.0 - 0.3 * (6.0 * t).cos();
    (p, [0.02 * (3.0 * t).sin(), 0.05 * (12.0 * t).sin().abs(), 1.2 * t])
}

/// The fixture's walk at model frame `f` (its own float expression, `f / 60` in f32).
fn walk(f: usize, j: usize) -> (Vec<f32>, [f32; 3]) {
    let t = f as f32 / 60.0;
    walk_at(f64::from(t), j)
}

fn outputs(c: &Character) -> (Vec<f32>, Vec<f32>) {
    (c.vertices().to_vec(), c.dynamic_offsets().to_vec())
}

fn largest(v: &[f32]) -> f32 {
    v.iter().fold(0.0f32, |m, x| m.max(x.abs()))
}

#[test]
fn advance_at_the_model_rate_is_step_bit_for_bit() {
    let m = model();
    let j = m.num_joints();
    let mut stepped = Character::new(Arc::clone(&m), &[0.3]).unwrap();
    let mut advanced = Character::new(Arc::clone(&m), &[0.3]).unwrap();
    for f in 0..40 {
        let (p, t) = walk(f, j);
        stepped.step(&p, &t).unwrap();
        advanced.advance(&p, &t, 1.0 / FPS).unwrap();
        assert_eq!(outputs(&stepped), outputs(&advanced), "frame {f}");
        assert_eq!(stepped.frame_index(), advanced.frame_index());
    }
    assert!(largest(advanced.dynamic_offsets()) > 1e-4, "the dynamics ran");
    assert_eq!(stepped.save_state(), advanced.save_state());
}

#[test]
fn advance_at_120_hz_lands_on_every_second_call() {
    let m = model();
    let j = m.num_joints();
    let mut stepped = Character::new(Arc::clone(&m), &[]).unwrap();
    let mut advanced = Character::new(Arc::clone(&m), &[]).unwrap();
    let mut prev = Vec::new();
    for call in 0..60usize {
        let (p, t) = walk_at(call as f64 / 120.0, j);
        advanced.advance(&p, &t, 1.0 / 120.0).unwrap();
        if call % 2 == 0 {
            prev = stepped.dynamic_offsets().to_vec();
            stepped.step(&p, &t).unwrap();
            assert_eq!(outputs(&stepped), outputs(&advanced), "call {call}");
        } else {
            // Half a model frame after the last one: halfway between the last two model frames.
            let cur = stepped.dynamic_offsets();
            let expected: Vec<f32> =
                prev.iter().zip(cur).map(|(&a, &b)| a + 0.5 * (b - a)).collect();
            assert_eq!(advanced.dynamic_offsets(), &expected[..], "call {call}");
            assert!((advanced.time_since_model_frame() - 1.0 / 120.0).abs() < 1e-12);
        }
    }
}

#[test]
fn advance_at_30_hz_runs_two_model_frames_fed_the_mid_pose() {
    let m = model();
    let j = m.num_joints();
    let mut stepped = Character::new(Arc::clone(&m), &[]).unwrap();
    let mut advanced = Character::new(Arc::clone(&m), &[]).unwrap();
    let (mut last_p, mut last_t) = walk_at(0.0, j);
    stepped.step(&last_p, &last_t).unwrap();
    advanced.advance(&last_p, &last_t, 1.0 / 30.0).unwrap();
    let mut mid = vec![0.0f32; 3 * j];
    let mut mid_t = [0.0f32; 3];
    for call in 1..30usize {
        let (p, t) = walk_at(call as f64 / 30.0, j);
        let before = advanced.frame_index();
        advanced.advance(&p, &t, 1.0 / 30.0).unwrap();
        assert_eq!(advanced.frame_index(), before + 2, "two model frames per call");
        interpolate_pose(&last_p, &p, 0.5, &mut mid);
        interpolate_translation(&last_t, &t, 0.5, &mut mid_t);
        stepped.step(&mid, &mid_t).unwrap();
        stepped.step(&p, &t).unwrap();
        assert_eq!(outputs(&stepped), outputs(&advanced), "call {call}");
        (last_p, last_t) = (p, t);
    }
}

#[test]
fn variable_dt_stays_finite_and_within_the_fixed_rate_range() {
    // The margin: interpolated offsets lie between model frames, and model frames fed
    // resampled poses see the same motion; 10 % covers the different sampling of the peaks.
    const MARGIN: f32 = 1.10;
    let m = model();
    let j = m.num_joints();
    let mut fixed = Character::new(Arc::clone(&m), &[]).unwrap();
    let mut fixed_max = 0.0f32;
    for f in 0..240 {
        let (p, t) = walk_at(f as f64 / FPS, j);
        fixed.step(&p, &t).unwrap();
        fixed_max = fixed_max.max(largest(fixed.dynamic_offsets()));
    }
    let mut var = Character::new(Arc::clone(&m), &[]).unwrap();
    let mut rng = 0x1234_5678_u64;
    let (mut time, mut var_max) = (0.0f64, 0.0f32);
    while time < 4.0 {
        rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let u = (rng >> 11) as f64 / (1u64 << 53) as f64;
        let dt = 1.0 / 144.0 + u * (1.0 / 24.0 - 1.0 / 144.0);
        time += dt;
        let (p, t) = walk_at(time, j);
        let v = var.advance(&p, &t, dt).unwrap();
        assert!(v.iter().all(|x| x.is_finite()));
        var_max = var_max.max(largest(var.dynamic_offsets()));
    }
    assert!(var_max > 0.5 * fixed_max, "the variable run has dynamics ({var_max} vs {fixed_max})");
    assert!(var_max <= MARGIN * fixed_max, "variable dt {var_max} m vs fixed {fixed_max} m");
}

#[test]
fn one_advance_runs_at_most_max_steps_and_drops_the_rest() {
    let m = model_with(PlaybackParams { max_steps_per_advance: 3, ..Default::default() });
    let j = m.num_joints();
    let mut c = Character::new(Arc::clone(&m), &[]).unwrap();
    let (p, t) = walk(0, j);
    c.advance(&p, &t, 1.0 / FPS).unwrap();
    let (p, t) = walk(1, j);
    c.advance(&p, &t, 2.0).unwrap(); // 120 model frames due
    assert_eq!(c.frame_index(), 1 + 3);
    assert!(c.time_since_model_frame() < 1.0 / FPS);
}

#[test]
fn a_bad_dt_is_refused_and_changes_nothing() {
    let m = model();
    let j = m.num_joints();
    let mut c = Character::new(Arc::clone(&m), &[]).unwrap();
    for f in 0..5 {
        let (p, t) = walk(f, j);
        c.advance(&p, &t, 1.0 / 90.0).unwrap();
    }
    let blob = c.save_state();
    let before = outputs(&c);
    let (p, t) = walk(6, j);
    for dt in [0.0, -1.0 / 60.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let e = c.advance(&p, &t, dt).unwrap_err();
        assert!(e.to_string().contains("dt"), "{e}");
        assert_eq!(c.save_state(), blob);
        assert_eq!(outputs(&c), before);
    }
}

#[test]
fn save_and_restore_mid_accumulation_continue_bit_for_bit() {
    let m = model();
    let j = m.num_joints();
    let mut a = Character::new(Arc::clone(&m), &[0.2, -0.1]).unwrap();
    a.set_decode_interval(3).unwrap();
    a.set_gain(1.5).unwrap();
    let mut time = 0.0;
    for _ in 0..38 {
        time += 1.0 / 144.0;
        let (p, t) = walk_at(time, j);
        a.advance(&p, &t, 1.0 / 144.0).unwrap();
    }
    assert!(a.time_since_model_frame() > 0.0);
    let mut b = Character::new(Arc::clone(&m), &[]).unwrap();
    b.restore_state(&a.save_state()).unwrap();
    assert_eq!(outputs(&a), outputs(&b));
    for _ in 0..30 {
        time += 1.0 / 144.0;
        let (p, t) = walk_at(time, j);
        a.advance(&p, &t, 1.0 / 144.0).unwrap();
        b.advance(&p, &t, 1.0 / 144.0).unwrap();
        assert_eq!(outputs(&a), outputs(&b));
    }
}

#[test]
fn a_version_1_blob_of_the_previous_library_restores_and_continues() {
    // Written by libdsnet 18f3f63 (state blob version 1): the demo z8 model on the scalar kernels,
    // betas [0.5, -0.3, 0.2], 30 frames of `walk`; then the offsets and vertices after 3 more.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let blob = std::fs::read(dir.join("state_v1_demo_z8.bin")).unwrap();
    assert_eq!(u32::from_le_bytes(blob[4..8].try_into().unwrap()), 1);
    let after: Vec<f32> = std::fs::read(dir.join("state_v1_demo_z8_after3.f32"))
        .unwrap()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    let m = model();
    let j = m.num_joints();
    let mut c = Character::new(Arc::clone(&m), &[]).unwrap();
    c.restore_state(&blob).unwrap();
    assert_eq!(c.frame_index(), 30);
    for f in 30..33 {
        let (p, t) = walk(f, j);
        c.step(&p, &t).unwrap();
    }
    let n = c.dynamic_offsets().len();
    assert_eq!(c.dynamic_offsets(), &after[..n]);
    assert_eq!(c.vertices(), &after[n..]);
    // And an advance continues from it as from a model frame.
    let (p, t) = walk(33, j);
    c.advance(&p, &t, 1.0 / FPS).unwrap();
    assert_eq!(c.frame_index(), 34);
}

/// Largest frame-to-frame change of the dynamic offsets over frames `range` of a 60 fps walk
/// with a jump (frames from `from` on).
fn largest_changes(m: &Arc<Model>, seconds: usize) -> Vec<f32> {
    let j = m.num_joints();
    let mut c = Character::new(Arc::clone(m), &[]).unwrap();
    let mut last = c.dynamic_offsets().to_vec();
    let mut per_second = vec![0.0f32; seconds];
    for f in 0..60 * seconds {
        let (p, t) = walk(f, j);
        c.step(&p, &t).unwrap();
        let d = c.dynamic_offsets();
        let change = d.iter().zip(&last).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        per_second[f / 60] = per_second[f / 60].max(change);
        last.copy_from_slice(d);
    }
    per_second
}

#[test]
fn the_start_up_ramp_removes_the_first_frame_pop() {
    let exact = largest_changes(&model(), 3);
    let ramped = largest_changes(
        &model_with(PlaybackParams { startup_ramp_seconds: 1.0, ..Default::default() }),
        3,
    );
    // Without the ramp the first dynamic frame jumps by the whole offset: the test can fail.
    assert!(exact[0] > exact[2], "no pop to remove? first second {} later {}", exact[0], exact[2]);
    assert!(ramped[0] <= ramped[2], "first second {} later second {}", ramped[0], ramped[2]);
    eprintln!(
        "largest offset change per frame (m) in seconds 1-3: exact {exact:?}, ramp 1 s {ramped:?}"
    );
}

/// Frames 60..90 of a walk that jumps 100 m sideways at frame 60: the largest dynamic offset of
/// each frame and the largest frame-to-frame offset change after the jump frame, for the
/// character (teleported by detection, or by `teleport()` when `explicit`) and for a fresh
/// character started at frame 60 of the jumped walk.
fn teleport_run(m: &Arc<Model>, explicit: bool) -> ((Vec<f32>, f32), (Vec<f32>, f32)) {
    let j = m.num_joints();
    let moved = |f: usize| {
        let (p, mut t) = walk(f, j);
        if f >= 60 {
            t[0] += 100.0;
        }
        (p, t)
    };
    let mut c = Character::new(Arc::clone(m), &[]).unwrap();
    let mut fresh = Character::new(Arc::clone(m), &[]).unwrap();
    let (mut got, mut want) = ((Vec::new(), 0.0f32), (Vec::new(), 0.0f32));
    let change =
        |a: &[f32], b: &[f32]| a.iter().zip(b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
    for f in 0..90 {
        let (p, t) = moved(f);
        let (before, before_fresh) =
            (c.dynamic_offsets().to_vec(), fresh.dynamic_offsets().to_vec());
        if explicit && f == 60 {
            c.teleport(&p, &t).unwrap();
        } else {
            c.step(&p, &t).unwrap();
        }
        if f >= 60 {
            fresh.step(&p, &t).unwrap();
            got.0.push(largest(c.dynamic_offsets()));
            want.0.push(largest(fresh.dynamic_offsets()));
        }
        if f > 60 {
            got.1 = got.1.max(change(c.dynamic_offsets(), &before));
            want.1 = want.1.max(change(fresh.dynamic_offsets(), &before_fresh));
        }
    }
    (got, want)
}

#[test]
fn a_teleport_restarts_the_dynamics_like_a_fresh_character() {
    let (got, fresh) = teleport_run(&model(), false);
    assert_eq!(got, fresh, "detected teleport");
    let (got, fresh) = teleport_run(&model(), true);
    assert_eq!(got, fresh, "explicit teleport");
    // Without detection the network sees a 6000 m/s velocity spike: after the jump (with the
    // start-up ramp smoothing the restart) the offsets change faster than a fresh start's.
    let ramp = PlaybackParams { startup_ramp_seconds: 1.0, ..Default::default() };
    let detected = model_with(ramp.clone());
    let off = model_with(PlaybackParams { teleport_distance: 0.0, ..ramp });
    let ((_, restarted), _) = teleport_run(&detected, false);
    let ((_, spiked), _) = teleport_run(&off, false);
    eprintln!("after a 100 m jump, largest offset change per frame: {spiked} m without detection, {restarted} m detected");
    assert!(spiked > 1.5 * restarted, "no spike without detection: {spiked} m vs {restarted} m");
}

#[test]
fn gain_scales_the_offsets_and_changes_without_a_pop() {
    let m = model();
    let j = m.num_joints();
    let body_only = Arc::new(
        Model::load_body(None, &ModelParams { isa: Some(Isa::Scalar), ..Default::default() })
            .unwrap(),
    );
    let mut one = Character::new(Arc::clone(&m), &[]).unwrap();
    let mut two = Character::new(Arc::clone(&m), &[]).unwrap();
    let mut zero = Character::new(Arc::clone(&m), &[]).unwrap();
    let mut plain = Character::new(body_only, &[]).unwrap();
    two.set_gain(2.0).unwrap();
    zero.set_gain(0.0).unwrap();
    for f in 0..30 {
        let (p, t) = walk(f, j);
        one.step(&p, &t).unwrap();
        two.step(&p, &t).unwrap();
        zero.step(&p, &t).unwrap();
        plain.step(&p, &t).unwrap();
        let doubled: Vec<f32> = one.dynamic_offsets().iter().map(|o| o * 2.0).collect();
        assert_eq!(two.dynamic_offsets(), &doubled[..]);
        assert_eq!(zero.vertices(), plain.vertices(), "gain 0 is plain SMPL");
    }
    // A change mid-run moves 1 -> 2 linearly over the transition (0.1 s = 6 frames).
    let mut reference = one.clone();
    one.set_gain(2.0).unwrap();
    let mut last_ratio = 1.0;
    for f in 30..40 {
        let (p, t) = walk(f, j);
        one.step(&p, &t).unwrap();
        reference.step(&p, &t).unwrap();
        let (a, b) = (one.dynamic_offsets(), reference.dynamic_offsets());
        let i = (0..a.len()).max_by(|&x, &y| b[x].abs().total_cmp(&b[y].abs())).unwrap();
        let ratio = a[i] / b[i];
        assert!(
            ratio - last_ratio <= 1.0 / 6.0 + 1e-4,
            "frame {f}: gain jumped {last_ratio} -> {ratio}"
        );
        last_ratio = ratio;
    }
    assert!((last_ratio - 2.0).abs() < 1e-5, "reaches the target: {last_ratio}");
    assert!(Character::new(Arc::clone(&m), &[]).unwrap().set_gain(f32::NAN).is_err());
    assert!(Character::new(Arc::clone(&m), &[]).unwrap().set_gain(-1.0).is_err());
}

#[test]
fn vertex_weights_keep_weighted_vertices_still() {
    let m = model();
    let j = m.num_joints();
    let v = m.num_vertices();
    let w: Vec<f32> = (0..v).map(|i| if i < v / 2 { 0.0 } else { 1.0 }).collect();
    let by_model =
        model_with(PlaybackParams { vertex_weights: Some(w.clone().into()), ..Default::default() });
    let mut plain = Character::new(Arc::clone(&m), &[]).unwrap();
    let mut own = Character::new(Arc::clone(&m), &[]).unwrap();
    own.set_vertex_weights(Some(&w)).unwrap();
    let mut from_model = Character::new(by_model, &[]).unwrap();
    for f in 0..20 {
        let (p, t) = walk(f, j);
        plain.step(&p, &t).unwrap();
        own.step(&p, &t).unwrap();
        from_model.step(&p, &t).unwrap();
    }
    let (a, b) = (plain.dynamic_offsets(), own.dynamic_offsets());
    assert!(b[..3 * (v / 2)].iter().all(|&o| o == 0.0));
    assert_eq!(&a[3 * (v / 2)..], &b[3 * (v / 2)..]);
    assert_eq!(own.dynamic_offsets(), from_model.dynamic_offsets());
    let mut bad = w.clone();
    bad[7] = 1.5;
    let e = own.set_vertex_weights(Some(&bad)).unwrap_err();
    assert!(e.to_string().contains("value 7"), "{e}");
    assert!(own.set_vertex_weights(Some(&w[1..])).is_err());
}

#[test]
fn decode_interval_keeps_the_network_exact_and_lags_the_offsets() {
    let m = model();
    let j = m.num_joints();
    let mut every = Character::new(Arc::clone(&m), &[]).unwrap();
    let mut second = Character::new(Arc::clone(&m), &[]).unwrap();
    second.set_decode_interval(2).unwrap();
    let mut history: Vec<Vec<f32>> = Vec::new();
    let mut worst = 0.0f32;
    for f in 0..60 {
        let (p, t) = walk(f, j);
        every.step(&p, &t).unwrap();
        second.step(&p, &t).unwrap();
        assert_eq!(every.latent(), second.latent(), "the network steps every frame");
        history.push(every.dynamic_offsets().to_vec());
        worst = worst.max(
            every
                .dynamic_offsets()
                .iter()
                .zip(second.dynamic_offsets())
                .fold(0.0, |m, (a, b)| m.max((a - b).abs())),
        );
    }
    // Every second frame shows the decode of the frame before exactly (the interpolation
    // reached it); the one between shows the two decodes interpolated.
    let mut c = Character::new(Arc::clone(&m), &[]).unwrap();
    c.set_decode_interval(2).unwrap();
    let mut exact = 0;
    for f in 0..60 {
        let (p, t) = walk(f, j);
        c.step(&p, &t).unwrap();
        if f >= 3 && c.dynamic_offsets() == &history[f - 1][..] {
            exact += 1;
        }
    }
    assert!(exact >= 28, "every second frame shows the last decode ({exact} of 57)");
    assert!(worst > 0.0 && worst < 0.5 * largest(every.dynamic_offsets()).max(1e-3));
}

#[test]
fn dynamics_off_fades_out_skips_and_fades_back_in() {
    let m = model();
    let j = m.num_joints();
    let mut on = Character::new(Arc::clone(&m), &[]).unwrap();
    let mut c = Character::new(Arc::clone(&m), &[]).unwrap();
    for f in 0..20 {
        let (p, t) = walk(f, j);
        on.step(&p, &t).unwrap();
        c.step(&p, &t).unwrap();
    }
    c.set_dynamics_enabled(false);
    let mut sizes = Vec::new();
    for f in 20..40 {
        let (p, t) = walk(f, j);
        on.step(&p, &t).unwrap();
        c.step(&p, &t).unwrap();
        sizes.push(largest(c.dynamic_offsets()) / largest(on.dynamic_offsets()));
        assert_eq!(on.latent(), c.latent(), "the network keeps stepping");
    }
    assert!(sizes.windows(2).all(|w| w[1] <= w[0] + 1e-6), "fades out: {sizes:?}");
    assert!(
        sizes[..5].iter().all(|&s| s > 0.0) && sizes[6..].iter().all(|&s| s == 0.0),
        "{sizes:?}"
    );
    c.set_dynamics_enabled(true);
    for f in 40..50 {
        let (p, t) = walk(f, j);
        on.step(&p, &t).unwrap();
        c.step(&p, &t).unwrap();
    }
    assert_eq!(on.dynamic_offsets(), c.dynamic_offsets(), "back on after the fade");
}

#[test]
fn interpolate_pose_is_the_shortest_arc_slerp() {
    // Independent check on rotation matrices: the interpolated rotation lies on the geodesic,
    // at angle t * theta from a and (1 - t) * theta from b.
    let angle = |a: [[f64; 3]; 3], b: [[f64; 3]; 3]| {
        let tr: f64 = (0..3).map(|i| (0..3).map(|k| a[k][i] * b[k][i]).sum::<f64>()).sum();
        ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
    };
    let mat = |r: &[f32]| {
        let m = rodrigues([r[0], r[1], r[2]]);
        let mut o = [[0.0f64; 3]; 3];
        for (i, row) in o.iter_mut().enumerate() {
            for (k, v) in row.iter_mut().enumerate() {
                *v = m[3 * i + k];
            }
        }
        o
    };
    let cases: [([f32; 3], [f32; 3]); 4] = [
        ([0.3, -0.2, 0.1], [1.2, 0.4, -0.7]),
        ([0.0, 0.0, 0.0], [0.0, 2.5, 0.0]),
        ([0.0, 3.0, 0.0], [0.0, -3.0, 0.0]), // 0.28 rad apart the short way
        ([0.1, 0.1, 0.1], [0.1001, 0.1, 0.1]),
    ];
    for (a, b) in cases {
        let (ma, mb) = (mat(&a), mat(&b));
        let theta = angle(ma, mb);
        assert!(theta < std::f64::consts::PI);
        for t in [0.25, 0.5, 0.9] {
            let mut out = [0.0f32; 3];
            interpolate_pose(&a, &b, t, &mut out);
            let mo = mat(&out);
            assert!((angle(ma, mo) - t * theta).abs() < 1e-5, "{a:?} {b:?} {t}");
            assert!((angle(mo, mb) - (1.0 - t) * theta).abs() < 1e-5, "{a:?} {b:?} {t}");
        }
        let mut out = [0.0f32; 3];
        interpolate_pose(&a, &b, 0.0, &mut out);
        assert_eq!(out, a);
        interpolate_pose(&a, &b, 1.0, &mut out);
        assert_eq!(out, b);
    }
}

/// `r` rounded through f32, as a vector of f64.
fn v64(r: &[f32]) -> [f64; 3] {
    [f64::from(r[0]), f64::from(r[1]), f64::from(r[2])]
}

#[test]
fn interpolate_pose_keeps_the_inputs_axis_angle_convention() {
    // One axis, angles that wind past pi (or start beyond it): the slerp is the angle's lerp, and
    // the vector stays on the inputs' branch instead of jumping by 2 pi to the principal one.
    // Tolerance: 4 f32 ulps of angles up to 8.3 rad (the f64 result is rounded to f32 once).
    let axes: [[f64; 3]; 3] = [[0.0, 1.0, 0.0], [0.6, 0.0, -0.8], [0.36, -0.48, 0.8]];
    let winding = [(3.0, 3.4), (2.9, 3.3), (-3.0, -3.4), (8.0, 8.3), (6.2, 6.35), (3.3, 3.0)];
    for axis in axes {
        for (ta, tb) in winding {
            let a = axis.map(|k| (k * ta) as f32);
            let b = axis.map(|k| (k * tb) as f32);
            for t in [0.25, 0.5, 0.9] {
                let mut out = [0.0f32; 3];
                interpolate_pose(&a, &b, t, &mut out);
                let want: [f64; 3] =
                    std::array::from_fn(|i| (1.0 - t) * v64(&a)[i] + t * v64(&b)[i]);
                for i in 0..3 {
                    assert!(
                        (f64::from(out[i]) - want[i]).abs() <= 4.0 * 8.3 * f64::from(f32::EPSILON),
                        "{axis:?} {ta} -> {tb} at {t}: {out:?}, want {want:?}"
                    );
                }
            }
        }
    }
    // Inputs within [0, pi] keep giving the principal vector, also across the wrap (3 rad about
    // +y and about -y are 0.28 rad apart the short way, through pi).
    let principal: [([f32; 3], [f32; 3]); 4] = [
        ([0.0, 3.0, 0.0], [0.0, -3.0, 0.0]),
        ([3.1, 0.0, 0.0], [-3.1, 0.0, 0.0]),
        ([0.3, -0.2, 0.1], [1.2, 0.4, -0.7]),
        ([0.0, 0.0, 0.0], [0.0, 0.0, 3.1]),
    ];
    // And 2,000 random pairs, half of them within 0.2 rad of pi (the slerp of far-apart
    // rotations crosses pi often; the lerp of such inputs is no guide to a branch).
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut uniform = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut random_principal = || {
        let v: [f64; 3] = std::array::from_fn(|_| uniform() - 0.5);
        let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let u = uniform();
        let angle = if u < 0.5 {
            2.0 * u * std::f64::consts::PI
        } else {
            std::f64::consts::PI - 0.4 * (u - 0.5)
        };
        v.map(|x| (x / n * angle) as f32)
    };
    let random: Vec<([f32; 3], [f32; 3])> =
        (0..2000).map(|_| (random_principal(), random_principal())).collect();
    for (a, b) in principal.into_iter().chain(random) {
        for t in [0.1, 0.25, 0.5, 0.75, 0.9] {
            let mut out = [0.0f32; 3];
            interpolate_pose(&a, &b, t, &mut out);
            let n = v64(&out).iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!(n <= std::f64::consts::PI + 1e-6, "{a:?} {b:?} at {t}: |{out:?}| = {n}");
        }
    }
}

#[test]
fn advance_keeps_a_winding_root_continuous() {
    // A turning character whose root yaw is written continuously (2.6 -> 4.2 rad about y, past
    // pi), advanced at 30 Hz: the mid-call model frames must be fed the mid angle on the same
    // branch. Reference: `step` fed the mean of the two calls' poses, computed here (every joint
    // of this motion turns about one fixed axis, so the slerp is the lerp of the angles). The
    // reference's pose can differ from the slerp's f32 rounding by an ulp, so outputs agree within
    // 1e-5 m, not bit for bit; a model frame fed the principal vector instead (the jump of 2 pi
    // that the research features read as a spin) moves the offsets by millimetres.
    let m = model();
    let j = m.num_joints();
    let pose_at = |t: f64| {
        let (mut p, tr) = walk_at(t, j);
        p[1] = (2.6 + 1.6 * t) as f32;
        (p, tr)
    };
    let mut advanced = Character::new(Arc::clone(&m), &[]).unwrap();
    let mut stepped = Character::new(Arc::clone(&m), &[]).unwrap();
    let mut wrapped = Character::new(Arc::clone(&m), &[]).unwrap();
    let (mut last_p, mut last_t) = pose_at(0.0);
    advanced.advance(&last_p, &last_t, 1.0 / 30.0).unwrap();
    stepped.step(&last_p, &last_t).unwrap();
    wrapped.step(&last_p, &last_t).unwrap();
    let (mut worst, mut wrap_effect) = (0.0f32, 0.0f32);
    for call in 1..30usize {
        let (p, t) = pose_at(call as f64 / 30.0);
        advanced.advance(&p, &t, 1.0 / 30.0).unwrap();
        let mid: Vec<f32> = last_p
            .iter()
            .zip(&p)
            .map(|(&x, &y)| (0.5 * (f64::from(x) + f64::from(y))) as f32)
            .collect();
        let mut mid_t = [0.0f32; 3];
        interpolate_translation(&last_t, &t, 0.5, &mut mid_t);
        stepped.step(&mid, &mid_t).unwrap();
        stepped.step(&p, &t).unwrap();
        let mut principal = mid.clone();
        if principal[1] > std::f32::consts::PI {
            principal[1] -= std::f32::consts::TAU;
        }
        wrapped.step(&principal, &mid_t).unwrap();
        wrapped.step(&p, &t).unwrap();
        let diff = |a: &Character, b: &Character| {
            a.vertices().iter().zip(b.vertices()).fold(0.0f32, |w, (x, y)| w.max((x - y).abs()))
        };
        worst = worst.max(diff(&advanced, &stepped));
        wrap_effect = wrap_effect.max(diff(&wrapped, &stepped));
        (last_p, last_t) = (p, t);
    }
    assert!(worst <= 1e-5, "advance fed another branch: {worst} m");
    assert!(
        wrap_effect > 1e-3,
        "the test's motion must be sensitive to the branch: {wrap_effect} m"
    );
}

#[test]
fn batch_advance_agrees_with_single_advances() {
    use dsnet::batch::Batch;
    // Tolerance 1e-6 m: the batched network products sum in another order (as for Batch::step).
    let m = model();
    let j = m.num_joints();
    let n = 5;
    let mut singles: Vec<Character> =
        (0..n).map(|i| Character::new(Arc::clone(&m), &[0.1 * i as f32]).unwrap()).collect();
    // Different clocks: some characters start earlier.
    for (i, c) in singles.iter_mut().enumerate() {
        for f in 0..i {
            let (p, t) = walk(f, j);
            c.advance(&p, &t, 1.0 / 50.0).unwrap();
        }
    }
    let mut batched = singles.clone();
    let mut batch = Batch::new(Arc::clone(&m), n);
    let mut status: Vec<Option<dsnet::Error>> = (0..n).map(|_| None).collect();
    let mut time = 0.0;
    for call in 0..40 {
        let dt = [1.0 / 144.0, 1.0 / 30.0, 1.0 / 90.0][call % 3];
        time += dt;
        let (mut poses, mut transls) = (Vec::new(), Vec::new());
        for i in 0..n {
            let (p, t) = walk_at(time + 0.05 * i as f64, j);
            poses.extend_from_slice(&p);
            transls.extend_from_slice(&t);
        }
        assert_eq!(batch.advance(&mut batched, &poses, &transls, dt, &mut status).unwrap(), n);
        for (i, c) in singles.iter_mut().enumerate() {
            c.advance(&poses[i * 3 * j..(i + 1) * 3 * j], &transls[3 * i..3 * i + 3], dt).unwrap();
            let b = &batched[i];
            assert_eq!(c.frame_index(), b.frame_index());
            let e = c
                .vertices()
                .iter()
                .zip(b.vertices())
                .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
            assert!(e <= 1e-6, "call {call}, character {i}: {e:e}");
        }
    }
    let e = batch.advance(
        &mut batched,
        &vec![0.0; n * 3 * j],
        &vec![0.0; 3 * n],
        f64::NAN,
        &mut status,
    );
    assert!(e.unwrap_err().to_string().contains("dt"));
}

#[test]
fn without_dynamics_advance_just_poses_the_body() {
    let params = ModelParams { isa: Some(Isa::Scalar), ..Default::default() };
    let m = Arc::new(Model::load_body(None, &params).unwrap());
    let j = m.num_joints();
    let mut stepped = Character::new(Arc::clone(&m), &[0.2]).unwrap();
    let mut advanced = Character::new(Arc::clone(&m), &[0.2]).unwrap();
    advanced.set_gain(3.0).unwrap();
    advanced.set_decode_interval(4).unwrap();
    for (k, dt) in [1.0 / 144.0, 1.0 / 30.0, 0.7, 1.0 / 60.0].into_iter().enumerate() {
        let (p, t) = walk(k, j);
        stepped.step(&p, &t).unwrap();
        advanced.advance(&p, &t, dt).unwrap();
        assert_eq!(outputs(&stepped), outputs(&advanced));
        assert!(advanced.dynamic_offsets().iter().all(|&o| o == 0.0));
    }
}
