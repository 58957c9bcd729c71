//! The embedded demo is cached while a model uses it and released with the last model (an
//! engine that hot-reloads a plugin must get its memory back): the live bytes of this process,
//! counted by the counting allocator, return to what they were before the first demo model.
//! One test in this binary, so that no other test allocates meanwhile.

use crate::alloc_support;

use dsnet::character::Character;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::model::{Model, ModelParams};
use std::sync::Arc;

pub fn freeing_the_last_demo_model_releases_the_demo_cache() {
    // Printing allocates (the harness captures the output), so the numbers are printed at the end.
    let mut report = Vec::with_capacity(4);
    let before = alloc_support::live_bytes();
    for _round in 0..2 {
        let a =
            Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &ModelParams::default()).unwrap());
        // A second model while the first lives shares the cache (nothing is built twice).
        let b = Model::load(None, None, &ModelParams::default()).unwrap();
        let mut ch = Character::new(Arc::clone(&a), &[0.2]).unwrap();
        for t in 0..4 {
            ch.step(&[0.01 * t as f32; 72], &[0.0; 3]).unwrap();
        }
        let held = alloc_support::live_bytes() - before;
        drop((ch, a, b));
        let left = alloc_support::live_bytes() - before;
        report.push((held, left));
    }
    for (round, (held, left)) in report.iter().enumerate() {
        println!(
            "round {round}: {:.1} MB live with two demo models, {left} bytes after",
            *held as f64 / 1e6
        );
    }
    for (held, left) in report {
        assert!(held > 20_000_000, "the models and the demo cache hold {held} bytes");
        assert!(left <= 0, "{left} bytes stay allocated after the last demo model is freed");
    }
}
