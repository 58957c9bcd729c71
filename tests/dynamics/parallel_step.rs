//! One character's frame on two threads (`ModelParams::parallel_step`): bit-identical to the
//! one-thread frame for `step`, `advance` at engine rates (including calls that run no model
//! frame and calls that run several), `teleport`, a decode interval, gain and dynamics off, on
//! every kernel level this CPU has, with f32, f16 and int8 pose blend shapes. The comparison is
//! bit for bit on vertices, joints, rest and dynamic offsets, latent and the state blob: the split
//! only decides which thread computes a column block, never the order of a column's products.

use dsnet::character::Character;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::kernels::{Isa, WeightStorage};
use dsnet::model::{Model, ModelParams};
use std::sync::Arc;

fn model(isa: Isa, pbs: WeightStorage, threads: usize, parallel_step: bool) -> Arc<Model> {
    let params = ModelParams {
        isa: Some(isa),
        pose_blend_shapes: pbs,
        threads,
        parallel_step,
        ..Default::default()
    };
    Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &params).unwrap())
}

/// A walk-like motion with every joint moving, frame `t`.
fn pose(j: usize, t: usize) -> Vec<f32> {
    (0..3 * j).map(|i| 0.3 * (0.13 * t as f32 + 0.7 * i as f32).sin()).collect()
}

fn transl(t: usize) -> [f32; 3] {
    [0.02 * t as f32, 0.01 * (0.2 * t as f32).sin(), 0.0]
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Everything a frame leaves behind, as bits.
fn snapshot(c: &Character) -> Vec<Vec<u32>> {
    let blob: Vec<u32> = c.save_state().into_iter().map(u32::from).collect();
    vec![
        bits(c.vertices()),
        bits(c.joints()),
        bits(c.rest_offsets()),
        bits(c.dynamic_offsets()),
        bits(c.latent()),
        blob,
    ]
}

/// Drives `c` through every kind of call; returns the snapshot after each.
fn drive(c: &mut Character) -> Vec<Vec<Vec<u32>>> {
    let j = c.model().num_joints();
    let mut out = Vec::new();
    let mut t = 0;
    let frame = |c: &mut Character, what: &str, t: usize| match what {
        "step" => drop(c.step(&pose(j, t), &transl(t)).unwrap()),
        // 144 Hz: most calls run no model frame, some one.
        "advance144" => drop(c.advance(&pose(j, t), &transl(t), 1.0 / 144.0).unwrap()),
        // 24 Hz: several model frames per call (the last one's decode runs in parallel).
        "advance24" => drop(c.advance(&pose(j, t), &transl(t), 1.0 / 24.0).unwrap()),
        "teleport" => drop(c.teleport(&pose(j, t), &[5.0, 0.0, 1.0]).unwrap()),
        _ => unreachable!(),
    };
    for _ in 0..12 {
        frame(c, "step", t);
        out.push(snapshot(c));
        t += 1;
    }
    for _ in 0..10 {
        frame(c, "advance144", t);
        out.push(snapshot(c));
        t += 1;
    }
    for _ in 0..4 {
        frame(c, "advance24", t);
        out.push(snapshot(c));
        t += 1;
    }
    c.set_decode_interval(3).unwrap();
    c.set_gain(1.7).unwrap();
    for _ in 0..7 {
        frame(c, "step", t);
        out.push(snapshot(c));
        t += 1;
    }
    c.set_dynamics_enabled(false);
    for _ in 0..9 {
        frame(c, "step", t);
        out.push(snapshot(c));
        t += 1;
    }
    frame(c, "teleport", t);
    out.push(snapshot(c));
    for _ in 0..3 {
        t += 1;
        frame(c, "step", t);
        out.push(snapshot(c));
    }
    out
}

#[test]
fn a_parallel_frame_is_bit_identical_to_the_one_thread_frame() {
    let betas = [0.4, -1.1, 0.3];
    for isa in Isa::ALL.into_iter().filter(|i| i.is_available()) {
        for pbs in [WeightStorage::F32, WeightStorage::F16, WeightStorage::Int8] {
            let serial = model(isa, pbs, 1, false);
            let parallel = model(isa, pbs, 2, true);
            assert!(!serial.parallel_step() && parallel.parallel_step());
            // The two finest Chebyshev convolutions (1723 vertices fused with its up-sampling,
            // 6890 fused, 6890 with isolated vertices) split over the threads.
            let decoder = parallel.dynamics().and_then(|d| d.decoder()).unwrap();
            assert_eq!(decoder.parallel_stages(), 3, "{isa} {pbs:?}");
            let mut a = Character::new(Arc::clone(&serial), &betas).unwrap();
            let mut b = Character::new(Arc::clone(&parallel), &betas).unwrap();
            let (sa, sb) = (drive(&mut a), drive(&mut b));
            assert_eq!(sa.len(), sb.len());
            for (call, (x, y)) in sa.iter().zip(&sb).enumerate() {
                for (what, (u, v)) in
                    ["vertices", "joints", "rest offsets", "dynamic offsets", "latent", "blob"]
                        .iter()
                        .zip(x.iter().zip(y))
                {
                    assert!(u == v, "{isa} {pbs:?}: call {call}: {what} differ");
                }
            }
            // The decoder stage call alone (on the threads for the parallel model).
            let z: Vec<f32> = (0..a.latent().len()).map(|i| 0.3 * (i as f32).sin()).collect();
            let (mut da, mut db) =
                (vec![0.0; a.dynamic_offsets().len()], vec![1.0; a.dynamic_offsets().len()]);
            a.decode(&z, &mut da).unwrap();
            b.decode(&z, &mut db).unwrap();
            assert!(bits(&da) == bits(&db), "{isa} {pbs:?}: decode stage calls differ");
            // The dynamics did something (a test of zeros would pass trivially).
            let moved = a.dynamic_offsets().iter().any(|&o| o != 0.0);
            let ran = sa.iter().any(|s| s[3].iter().any(|&o| o != 0));
            assert!(ran || moved, "{isa} {pbs:?}: the dynamics never produced offsets");
        }
    }
}

#[test]
fn parallel_step_needs_more_than_one_thread_and_is_off_by_default() {
    assert!(!model(Isa::Scalar, WeightStorage::F32, 2, false).parallel_step());
    assert!(!model(Isa::Scalar, WeightStorage::F32, 1, true).parallel_step());
    assert!(!ModelParams::default().parallel_step);
}

/// Two characters of one parallel-step model stepped from two threads at once: the second
/// finds the workers busy and runs its frame alone; both stay bit-identical to serial frames.
#[test]
fn concurrent_parallel_frames_fall_back_and_stay_exact() {
    let serial = model(Isa::best(), WeightStorage::F32, 1, false);
    let parallel = model(Isa::best(), WeightStorage::F32, 2, true);
    let j = serial.num_joints();
    let run = |m: &Arc<Model>, c: usize| {
        let mut ch = Character::new(Arc::clone(m), &[0.2 * c as f32]).unwrap();
        let mut last = Vec::new();
        for t in 0..25 {
            ch.step(&pose(j, t + 3 * c), &transl(t)).unwrap();
            last = snapshot(&ch);
        }
        last
    };
    let want: Vec<_> = (0..2).map(|c| run(&serial, c)).collect();
    let got: Vec<_> = std::thread::scope(|s| {
        let h: Vec<_> = (0..2)
            .map(|c| {
                s.spawn({
                    let p = &parallel;
                    move || run(p, c)
                })
            })
            .collect();
        h.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(want == got, "concurrent parallel frames differ from serial ones");
}
