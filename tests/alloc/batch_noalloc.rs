//! A batch step allocates nothing after warm-up, on one thread and on two (the model's worker
//! thread included): a counting global allocator counts every allocation of EVERY thread while
//! the batch steps (this binary has a single test, so no other test runs meanwhile).

use crate::alloc_support;

use dsnet::batch::{Batch, NetworkProducts};
use dsnet::character::Character;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::model::{Model, ModelParams};
use dsnet::Error;
use std::path::PathBuf;
use std::sync::Arc;

use alloc_support::on_every_thread as allocations;

fn inputs(model: &Model, n: usize, t: usize) -> (Vec<f32>, Vec<f32>) {
    let j = model.num_joints();
    let poses = (0..n * 3 * j).map(|i| 0.3 * ((i as f32) * 0.37 + 0.1 * t as f32).sin()).collect();
    let transls = (0..n * 3).map(|i| 0.01 * (i + t) as f32).collect();
    (poses, transls)
}

pub fn batch_steps_allocate_nothing_after_warm_up() {
    let research = |threads| {
        let f = |name: &str| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
        };
        Model::load(
            Some(&f("research_small.body.safetensors")),
            Some(&f("research_small.dsnet.safetensors")),
            &ModelParams { threads, ..Default::default() },
        )
        .unwrap()
    };
    let demo = |threads| {
        Model::demo_with_dynamics(DemoLatent::Z8, &ModelParams { threads, ..Default::default() })
            .unwrap()
    };
    let cases: Vec<(&str, Model, NetworkProducts)> = vec![
        ("research_small, 1 thread", research(1), NetworkProducts::Auto),
        ("research_small, 2 threads", research(2), NetworkProducts::Auto),
        ("research_small, 2 threads, GEMM", research(2), NetworkProducts::Gemm),
        ("demo z8, 1 thread", demo(1), NetworkProducts::Auto),
        ("demo z8, 2 threads", demo(2), NetworkProducts::Auto),
    ];
    for (name, model, products) in cases {
        let model = Arc::new(model);
        let n = 8;
        let mut chars: Vec<Character> = (0..n)
            .map(|c| Character::new(Arc::clone(&model), &[0.1 * c as f32]).unwrap())
            .collect();
        let mut batch = Batch::with_network_products(Arc::clone(&model), n, products);
        let mut status: Vec<Option<Error>> = (0..n).map(|_| None).collect();
        let frames: Vec<_> = (0..8).map(|t| inputs(&model, n, t)).collect();
        // Warm-up: start-up frames and the first network frames.
        for (p, t) in &frames[..3] {
            batch.step(&mut chars, p, t, &mut status).unwrap();
        }
        let count = allocations(|| {
            for (p, t) in &frames[3..] {
                assert_eq!(batch.step(&mut chars, p, t, &mut status).unwrap(), n);
            }
        });
        assert_eq!(count, 0, "{name}: {count} allocations in 5 batch steps");
        // Batch advances at engine rates (several model frames per call, or none) after a
        // warm-up advance.
        batch.advance(&mut chars, &frames[0].0, &frames[0].1, 1.0 / 60.0, &mut status).unwrap();
        let count = allocations(|| {
            for (k, (p, t)) in frames.iter().enumerate() {
                let dt = [1.0 / 144.0, 1.0 / 30.0, 1.0 / 24.0, 1.0 / 60.0][k % 4];
                assert_eq!(batch.advance(&mut chars, p, t, dt, &mut status).unwrap(), n);
            }
        });
        assert_eq!(count, 0, "{name}: {count} allocations in 8 batch advances");
        // The counter sees a step that must allocate: a batch growing from capacity 0.
        let mut cold = Batch::with_network_products(Arc::clone(&model), 0, products);
        let (p, t) = &frames[3];
        assert!(allocations(|| drop(cold.step(&mut chars, p, t, &mut status))) > 0, "{name}");
        assert!(status.iter().all(Option::is_none));
    }
}
