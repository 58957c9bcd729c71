//! What several benches share: the walk cycle they step characters through, and the check that
//! a model really holds the precision a benchmark id names. Included with `mod common;` (each
//! bench uses part of it).
#![allow(dead_code)]

use dsnet::decoder::Stage;
use dsnet::kernels::{DecoderCompute, WeightStorage};
use dsnet::model::{Model, ModelParams};

/// Frames of one walk cycle.
pub const CYCLE: usize = 60;

/// The pose of frame `t` of the walk cycle for `num_joints` joints: every joint swings with its
/// own amplitude and phase, periodic over [`CYCLE`] frames so the cycle repeats smoothly.
pub fn walk_pose(num_joints: usize, t: usize) -> Vec<f32> {
    let phase = std::f32::consts::TAU * (t % CYCLE) as f32 / CYCLE as f32;
    (0..3 * num_joints)
        .map(|i| {
            let amplitude = if i < 3 { 0.08 } else { 0.15 + 0.25 * ((i % 7) as f32 / 6.0) };
            amplitude * (phase + 0.9 * i as f32).sin() + 0.05 * (2.0 * phase + 0.4 * i as f32).cos()
        })
        .collect()
}

/// The [`CYCLE`] poses of one walk cycle.
pub fn walk_cycle(num_joints: usize) -> Vec<Vec<f32>> {
    (0..CYCLE).map(|t| walk_pose(num_joints, t)).collect()
}

/// Panics unless `model` holds its pose blend shapes and computes its decoder as `params` asks
/// (a mode the loader ignored must not be timed as f32 under another name).
pub fn check_precision(model: &Model, params: &ModelParams) {
    assert_eq!(
        model.parallel_step(),
        params.parallel_step,
        "parallel_step was not applied at load"
    );
    if params.decoder_compute == DecoderCompute::Bf16 {
        let decoder = model.dynamics().and_then(|d| d.decoder()).expect("a decoder");
        let bf16 = decoder
            .stages()
            .iter()
            .filter(|s| matches!(s, Stage::ChebConv(c) if c.compute() == DecoderCompute::Bf16))
            .count();
        assert!(bf16 > 0, "ModelParams::decoder_compute = Bf16 was not applied at load");
    }
    let want = match params.pose_blend_shapes {
        WeightStorage::AsStored => return,
        WeightStorage::F32 => "F32",
        WeightStorage::F16 => "F16",
        WeightStorage::Bf16 => "BF16",
        WeightStorage::Int8 => "I8",
    };
    assert_eq!(
        model.body().pose_dirs.dtype_name(),
        want,
        "ModelParams::pose_blend_shapes = {:?} was not applied at load",
        params.pose_blend_shapes
    );
}
