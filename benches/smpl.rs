//! SMPL forward at 6890 vertices on the embedded demo body (dense 207-row pose blend shapes,
//! sparse skinning), plus the demo body's build time and a body file's load time.
//!
//! Run: `cargo bench --bench smpl`.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use dsnet::body::demo::build_demo_body;
use dsnet::body::BodyModel;
use dsnet::character::Character;
use dsnet::model::Model;
use std::sync::Arc;

/// A smooth walking-like pose at frame `t` (all 24 joints move, like real motion).
fn pose_at(t: usize, out: &mut [f32]) {
    for (i, p) in out.iter_mut().enumerate() {
        *p = 0.3 * ((t as f32) * 0.05 + i as f32 * 0.7).sin();
    }
}

fn smpl_forward(c: &mut Criterion) {
    let model = Arc::new(Model::demo());
    assert_eq!(model.num_vertices(), 6890);
    let mut ch = Character::new(model.clone(), &[0.5, -0.2, 0.1]).unwrap();
    let mut poses = vec![vec![0.0f32; 72]; 64];
    for (t, p) in poses.iter_mut().enumerate() {
        pose_at(t, p);
    }
    let mut frame = 0usize;
    c.bench_function("smpl_forward_6890v (step: pose blend shapes + chain + LBS)", |b| {
        b.iter(|| {
            frame = (frame + 1) % poses.len();
            let v = ch.step(black_box(&poses[frame]), black_box(&[0.0, 0.1, 0.0])).unwrap();
            black_box(v[0]);
        })
    });
    c.bench_function("smpl_step_plus_normals_6890v", |b| {
        b.iter(|| {
            ch.step(&poses[1], &[0.0; 3]).unwrap();
            black_box(ch.normals()[0]);
        })
    });
}

fn demo_body_load(c: &mut Criterion) {
    let mut g = c.benchmark_group("demo_body");
    g.sample_size(10);
    g.bench_function("build (procedural, from the seed)", |b| {
        b.iter(|| black_box(build_demo_body()))
    });
    let bytes = build_demo_body().to_bytes();
    g.bench_function("load from body file bytes (validated)", |b| {
        b.iter(|| black_box(BodyModel::from_bytes(black_box(&bytes)).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, smpl_forward, demo_body_load);
criterion_main!(benches);
