//! The level of detail of crowds (issue 10, section 5), one demo z8 character on one thread at
//! the best kernel level: the per-character cost of a model frame with the decoder every frame
//! (`k1`), every 2nd and 4th frame (`k2`, `k4`, the frames in between interpolate) and with the
//! dynamics off (`off`: the network steps, the decoder is skipped), each measured over a whole
//! cycle of frames so that decode and non-decode frames are averaged; plus `advance/144hz`, the
//! engine-rate call (one model frame every 2.4 calls).
//!
//! Before timing, prints the largest vertex difference of each level against `k1` over the same
//! walk (the price of the cheaper level), in millimetres.
//!
//! Run: `cargo bench --bench playback`.

mod common;

use common::{walk_cycle, CYCLE};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use dsnet::character::Character;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::model::{Model, ModelParams};
use std::sync::Arc;
use std::time::Duration;

fn config() -> Criterion {
    Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4))
        .sample_size(20)
}

/// Frames per measured iteration: a multiple of 4, so each level decodes the same share.
const FRAMES: usize = 8;

fn character(model: &Arc<Model>, level: &str) -> Character {
    let mut c = Character::new(Arc::clone(model), &[0.5, -0.2]).unwrap();
    match level {
        "k2" => c.set_decode_interval(2).unwrap(),
        "k4" => c.set_decode_interval(4).unwrap(),
        "off" => c.set_dynamics_enabled(false),
        _ => {}
    }
    c
}

fn levels(crit: &mut Criterion) {
    let model =
        Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &ModelParams::default()).unwrap());
    let cycle = walk_cycle(model.num_joints());
    let frames = 4 * CYCLE;
    // The price of each level on the walk: largest vertex difference against k = 1.
    let mut reference = character(&model, "k1");
    let mut others: Vec<(&str, Character)> =
        ["k2", "k4", "off"].iter().map(|&l| (l, character(&model, l))).collect();
    let mut worst = [0.0f32; 3];
    for f in 0..frames {
        let pose = &cycle[f % CYCLE];
        let transl = [0.0, 0.0, 0.02 * f as f32];
        let r = reference.step(pose, &transl).unwrap().to_vec();
        for (w, (_, c)) in worst.iter_mut().zip(others.iter_mut()) {
            let v = c.step(pose, &transl).unwrap();
            *w = w.max(v.iter().zip(&r).fold(0.0f32, |m, (a, b)| m.max((a - b).abs())));
        }
    }
    println!(
        "playback levels on {} frames of the demo walk ({}): largest vertex difference vs k1: k2 {:.3} mm, k4 {:.3} mm, off {:.3} mm",
        frames,
        model.kernels().isa().c_name().to_string_lossy(),
        1e3 * worst[0],
        1e3 * worst[1],
        1e3 * worst[2]
    );

    let mut g = crit.benchmark_group("playback");
    for level in ["k1", "k2", "k4", "off"] {
        let mut c = character(&model, level);
        let mut f = 0usize;
        g.bench_function(BenchmarkId::new("frame", level), |b| {
            b.iter(|| {
                for _ in 0..FRAMES {
                    let pose = &cycle[f % CYCLE];
                    c.step(pose, &[0.0, 0.0, 0.02 * f as f32]).unwrap();
                    f += 1;
                }
            })
        });
    }
    let mut c = character(&model, "k1");
    let mut f = 0usize;
    g.bench_function(BenchmarkId::new("advance", "144hz"), |b| {
        b.iter(|| {
            for _ in 0..FRAMES {
                let pose = &cycle[f % CYCLE];
                c.advance(pose, &[0.0, 0.0, 0.008 * f as f32], 1.0 / 144.0).unwrap();
                f += 1;
            }
        })
    });
    g.finish();
}

criterion_group! { name = benches; config = config(); targets = levels }
criterion_main!(benches);
