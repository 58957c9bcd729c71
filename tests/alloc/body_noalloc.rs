//! A character's per-frame work allocates nothing once it exists: `step` (pose blend shapes,
//! transform chain, LBS) and `normals` run on the buffers preallocated by `Character::new`.
//! A counting global allocator (this test binary only) proves it.

use crate::alloc_support;

use dsnet::character::Character;
use dsnet::model::Model;
use std::sync::Arc;

pub fn step_set_betas_and_normals_allocate_nothing() {
    let model = Arc::new(Model::demo());
    let mut ch = Character::new(model.clone(), &[0.3]).unwrap();
    let poses: Vec<Vec<f32>> = (0..8)
        .map(|t| (0..72).map(|i| 0.2 * ((t * 72 + i) as f32 * 0.37).sin()).collect())
        .collect();
    let mut out = vec![0.0f32; 3 * model.num_vertices()];
    // The counter sees allocations of this thread.
    let n = alloc_support::on_this_thread(|| {
        for (t, pose) in poses.iter().enumerate() {
            let v = ch.step(pose, &[0.0, 0.01 * t as f32, 0.0]).unwrap();
            assert!(v[0].is_finite());
            assert!(ch.normals()[0].is_finite());
            ch.write_normals(&mut out).unwrap();
        }
        ch.set_betas(&[0.1, 0.2]).unwrap();
        ch.reset();
    });
    assert_eq!(n, 0, "allocations during per-frame work");
}

pub fn model_and_character_are_send_and_sync() {
    fn check<T: Send + Sync>() {}
    check::<Model>();
    check::<Character>();
    check::<dsnet::body::BodyModel>();
}

/// The same with int8 pose blend shapes (`WeightStorage::Int8`), alone and with the demo
/// dynamics, at every kernel level this host runs: the int8 kernel dequantizes in registers.
pub fn int8_pose_blend_shape_steps_allocate_nothing() {
    use dsnet::demo::dynamics::DemoLatent;
    use dsnet::kernels::{Isa, WeightStorage};
    use dsnet::model::ModelParams;
    for isa in Isa::ALL.into_iter().filter(|i| i.is_available()) {
        let params = ModelParams {
            isa: Some(isa),
            pose_blend_shapes: WeightStorage::Int8,
            ..Default::default()
        };
        let body = Model::from_body(dsnet::demo::body::demo_body(), &params).unwrap();
        let with_dynamics = Model::demo_with_dynamics(DemoLatent::Z8, &params).unwrap();
        for model in [Arc::new(body), Arc::new(with_dynamics)] {
            assert_eq!(model.body().pose_dirs.dtype_name(), "I8");
            let mut ch = Character::new(model.clone(), &[0.3]).unwrap();
            let poses: Vec<Vec<f32>> = (0..6)
                .map(|t| (0..72).map(|i| 0.2 * ((t * 72 + i) as f32 * 0.37).sin()).collect())
                .collect();
            ch.step(&poses[0], &[0.0; 3]).unwrap();
            let n = alloc_support::on_this_thread(|| {
                for (t, pose) in poses.iter().enumerate() {
                    let v = ch.step(pose, &[0.0, 0.01 * t as f32, 0.0]).unwrap();
                    assert!(v[0].is_finite());
                }
            });
            assert_eq!(n, 0, "allocations during int8 steps at {isa}");
        }
    }
}
