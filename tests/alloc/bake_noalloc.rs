//! A bake chunk allocates nothing once the bake exists (every buffer is made by `Bake::new`),
//! on one thread and on two (the model's worker thread included), through chunks that hold
//! start-up frames, batched pose blend shapes (>= 4 frames) and single ones (< 4).

use crate::alloc_support;

use dsnet::bake::Bake;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::model::{Model, ModelParams};
use std::sync::Arc;

use alloc_support::on_every_thread as allocations;

pub fn bake_chunks_allocate_nothing() {
    for threads in [1, 2] {
        let model = Arc::new(
            Model::demo_with_dynamics(
                DemoLatent::Z8,
                &ModelParams { threads, ..Default::default() },
            )
            .unwrap(),
        );
        let (j, v) = (3 * model.num_joints(), 3 * model.num_vertices());
        let frames = 40;
        let poses: Vec<f32> = (0..frames * j).map(|i| 0.3 * (i as f32 * 0.37).sin()).collect();
        let transls: Vec<f32> = (0..frames * 3).map(|i| 0.01 * i as f32).collect();
        let mut bake = Bake::new(Arc::clone(&model), &[0.2], 1.5, 16).unwrap();
        let (mut verts, mut offs, mut joints) =
            (vec![0.0; 16 * v], vec![0.0; 16 * v], vec![0.0; 16 * j]);
        let count = allocations(|| {
            let mut done = 0;
            for n in [16, 3, 16, 5] {
                bake.run(
                    &poses[done * j..(done + n) * j],
                    &transls[3 * done..3 * (done + n)],
                    n,
                    &mut verts[..n * v],
                    &mut offs[..n * v],
                    Some(&mut joints[..n * j]),
                )
                .unwrap();
                done += n;
            }
        });
        assert_eq!(count, 0, "bake chunks on {threads} thread(s) allocated {count} times");
        assert_eq!(bake.character().frame_index(), 40);
    }
}
