//! A dynamics character's per-frame work allocates nothing once it exists: `step` (history,
//! features, LSTM, decoder, SMPL with the dynamic offsets), the stage calls, `reset`, and saving
//! and restoring the state into preallocated buffers; likewise `runner::NetworkRunner::step`/`run`.
//! A counting global allocator (this test binary only) proves it.

use crate::alloc_support;

use dsnet::character::Character;
use dsnet::model::{Model, ModelParams};
use dsnet::runner::NetworkRunner;
use std::path::PathBuf;
use std::sync::Arc;

use alloc_support::on_this_thread as allocations;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

pub fn dynamics_character_steps_allocate_nothing() {
    let model = Arc::new(
        Model::load(
            Some(&fixture("research_small.body.safetensors")),
            Some(&fixture("research_small.dsnet.safetensors")),
            &ModelParams::default(),
        )
        .unwrap(),
    );
    let mut ch = Character::new(Arc::clone(&model), &[0.3, -0.2]).unwrap();
    let poses: Vec<Vec<f32>> = (0..40)
        .map(|t| (0..72).map(|i| 0.3 * ((t * 72 + i) as f32 * 0.37).sin()).collect())
        .collect();
    let mut blob = vec![0u8; ch.state_size()];
    let mut features = vec![0.0f32; model.feature_width()];
    let mut latent = vec![0.0f32; model.latent_width()];
    let mut offsets = vec![0.0f32; 3 * model.num_vertices()];
    // Warm-up: one step (nothing is lazily allocated, but measure from a running stream).
    ch.step(&poses[0], &[0.0; 3]).unwrap();
    let n = allocations(|| {
        for (t, pose) in poses.iter().enumerate().skip(1) {
            let v = ch.step(pose, &[0.0, 0.01 * t as f32, 0.0]).unwrap();
            assert!(v[0].is_finite());
        }
        assert!(ch.dynamic_offsets().iter().any(|&d| d != 0.0));
        assert_eq!(ch.save_state_into(&mut blob).unwrap(), blob.len());
        ch.features(&mut features).unwrap();
        ch.network_step(&features, &mut latent).unwrap();
        ch.decode(&latent, &mut offsets).unwrap();
        ch.pose_with_offsets(&poses[3], &[0.0; 3], &offsets).unwrap();
        ch.restore_state(&blob).unwrap();
        ch.set_betas(&[0.1]).unwrap();
        ch.reset();
        for pose in &poses[..4] {
            ch.step(pose, &[0.0; 3]).unwrap();
        }
        assert!(ch.normals()[0].is_finite());
    });
    assert_eq!(n, 0, "allocations during per-frame work of a dynamics character");
}

pub fn network_steps_allocate_nothing() {
    let mut net =
        NetworkRunner::load(fixture("keras_small.dsnet.safetensors"), &ModelParams::default())
            .unwrap();
    let (wi, wo) = (net.input_width(), net.output_width());
    let xs: Vec<f32> = (0..8 * wi).map(|i| (i as f32 * 0.11).sin()).collect();
    let mut ys = vec![0.0f32; 8 * wo];
    let mut y = vec![0.0f32; wo];
    net.step(&xs[..wi], &mut y).unwrap();
    let n = allocations(|| {
        net.step(&xs[wi..2 * wi], &mut y).unwrap();
        net.reset();
        assert_eq!(net.run(&xs, &mut ys).unwrap(), 8);
    });
    assert_eq!(n, 0, "allocations during Network steps");
}

/// The game-loop calls allocate nothing: `advance` at several rates (with level of detail, gain
/// transitions, dynamics off and on), `teleport`, and saving and restoring mid-accumulation.
pub fn advance_and_controls_allocate_nothing() {
    use dsnet::demo::dynamics::DemoLatent;
    let playback = dsnet::model::PlaybackParams { startup_ramp_seconds: 0.2, ..Default::default() };
    let params = ModelParams { playback, ..Default::default() };
    let model = Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &params).unwrap());
    let mut ch = Character::new(Arc::clone(&model), &[0.3]).unwrap();
    let pose = |t: usize| -> Vec<f32> {
        (0..72).map(|i| 0.3 * ((t * 72 + i) as f32 * 0.37).sin()).collect()
    };
    let poses: Vec<Vec<f32>> = (0..40).map(pose).collect();
    let mut blob = vec![0u8; ch.state_size()];
    ch.advance(&poses[0], &[0.0; 3], 1.0 / 60.0).unwrap();
    let n = allocations(|| {
        for (t, p) in poses.iter().enumerate().skip(1) {
            let dt = [1.0 / 144.0, 1.0 / 30.0, 1.0 / 60.0, 0.5][t % 4];
            match t {
                10 => ch.set_gain(1.5).unwrap(),
                15 => ch.set_decode_interval(3).unwrap(),
                20 => ch.set_dynamics_enabled(false),
                30 => ch.set_dynamics_enabled(true),
                _ => {}
            }
            let v = ch.advance(p, &[0.0, 0.01 * t as f32, 0.0], dt).unwrap();
            assert!(v[0].is_finite());
        }
        ch.teleport(&poses[2], &[50.0, 0.0, 0.0]).unwrap();
        ch.advance(&poses[3], &[50.0, 0.0, 0.0], 1.0 / 90.0).unwrap();
        assert_eq!(ch.save_state_into(&mut blob).unwrap(), blob.len());
        ch.restore_state(&blob).unwrap();
    });
    assert_eq!(n, 0, "allocations during advance and the game-loop controls");
}

/// One character's frame on two threads (`ModelParams::parallel_step`) allocates nothing on any
/// thread (the model's worker included): steps, advance calls at 144 Hz and 24 Hz, with f32 and
/// int8 pose blend shapes, on the demo dynamics.
pub fn parallel_frames_allocate_nothing() {
    use dsnet::demo::dynamics::DemoLatent;
    use dsnet::kernels::WeightStorage;
    for pbs in [WeightStorage::F32, WeightStorage::Int8] {
        let params = ModelParams {
            threads: 2,
            parallel_step: true,
            pose_blend_shapes: pbs,
            ..Default::default()
        };
        let model = Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &params).unwrap());
        assert!(model.parallel_step());
        let mut ch = Character::new(Arc::clone(&model), &[0.3, -0.2]).unwrap();
        let j = model.num_joints();
        let poses: Vec<Vec<f32>> = (0..30)
            .map(|t| (0..3 * j).map(|i| 0.3 * ((t * 72 + i) as f32 * 0.37).sin()).collect())
            .collect();
        for pose in &poses[..3] {
            ch.step(pose, &[0.0; 3]).unwrap();
        }
        let n = alloc_support::on_every_thread(|| {
            for (t, pose) in poses.iter().enumerate().skip(3) {
                let transl = [0.0, 0.01 * t as f32, 0.0];
                let v = match t % 3 {
                    0 => ch.step(pose, &transl).unwrap(),
                    1 => ch.advance(pose, &transl, 1.0 / 144.0).unwrap(),
                    _ => ch.advance(pose, &transl, 1.0 / 24.0).unwrap(),
                };
                assert!(v[0].is_finite());
            }
            assert!(ch.dynamic_offsets().iter().any(|&d| d != 0.0));
        });
        assert_eq!(n, 0, "allocations during parallel frames ({pbs:?} pose blend shapes)");
    }
}
