//! Baking a 60 s motion at 60 fps (3600 frames) on the demo model (latent 8, 6890 vertices):
//! [`Bake::run`] in chunks of 256 frames on 1 and 2 threads (`ModelParams::threads`), with and
//! without writing the frames to a PC2 file, against [`Character::step`] frame by frame (what a
//! bake replaces; bit-identical results, tests/dynamics/bake.rs).
//!
//! Benchmark ids are `bake_demo_z8_60s/{variant}`; one iteration is the whole 3600-frame motion,
//! and the throughput is 3600 elements, so criterion reports frames per second.
//!
//! Run: `cargo bench --bench bake` (filter, e.g. `cargo bench --bench bake -- t2`).

mod common;

use common::walk_pose;
use criterion::{black_box, criterion_group, criterion_main, Criterion, SamplingMode, Throughput};
use dsnet::bake::Bake;
use dsnet::character::Character;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::model::{Model, ModelParams};
use std::io::{Seek, SeekFrom, Write};
use std::sync::Arc;
use std::time::Duration;

const FRAMES: usize = 3600;
const CHUNK: usize = 256;

/// The motion: the benches' walk cycle, moving forward at 1.2 m/s.
fn motion(j: usize) -> (Vec<f32>, Vec<f32>) {
    let poses = (0..FRAMES).flat_map(|t| walk_pose(j, t)).collect();
    let transls = (0..FRAMES).flat_map(|t| [0.0, 0.0, 1.2 * t as f32 / 60.0]).collect();
    (poses, transls)
}

/// Bakes the whole motion; with `out`, appends every chunk's vertices to it as PC2 frames
/// (little-endian f32) after a 32-byte header, and writes the frame count at the end.
fn bake_all(
    bake: &mut Bake,
    poses: &[f32],
    transls: &[f32],
    bufs: &mut (Vec<f32>, Vec<f32>, Vec<u8>),
    out: Option<&mut std::fs::File>,
) {
    let (j, v) =
        (3 * bake.character().model().num_joints(), 3 * bake.character().model().num_vertices());
    let (verts, offs, bytes) = bufs;
    let mut out = out;
    if let Some(f) = out.as_deref_mut() {
        f.seek(SeekFrom::Start(0)).unwrap();
        f.set_len(0).unwrap();
        f.write_all(&[0u8; 32]).unwrap();
    }
    let mut done = 0;
    while done < FRAMES {
        let n = CHUNK.min(FRAMES - done);
        bake.run(
            &poses[done * j..(done + n) * j],
            &transls[3 * done..3 * (done + n)],
            n,
            &mut verts[..n * v],
            &mut offs[..n * v],
            None,
        )
        .unwrap();
        if let Some(f) = out.as_deref_mut() {
            for (b, x) in bytes.chunks_exact_mut(4).zip(&verts[..n * v]) {
                b.copy_from_slice(&x.to_le_bytes());
            }
            f.write_all(&bytes[..4 * n * v]).unwrap();
        }
        done += n;
    }
    if let Some(f) = out {
        f.seek(SeekFrom::Start(0)).unwrap();
        let mut head = Vec::with_capacity(32);
        head.extend_from_slice(b"POINTCACHE2\0");
        for x in [1i32, (v / 3) as i32] {
            head.extend_from_slice(&x.to_le_bytes());
        }
        head.extend_from_slice(&0f32.to_le_bytes());
        head.extend_from_slice(&1f32.to_le_bytes());
        head.extend_from_slice(&(FRAMES as i32).to_le_bytes());
        f.write_all(&head).unwrap();
    }
    black_box(&verts);
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("bake_demo_z8_60s");
    group.sampling_mode(SamplingMode::Flat);
    group.sample_size(10);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(20));
    group.throughput(Throughput::Elements(FRAMES as u64));
    let path = std::env::temp_dir().join(format!("dsnet_bench_bake_{}.pc2", std::process::id()));
    for threads in [1, 2] {
        let model = Arc::new(
            Model::demo_with_dynamics(
                DemoLatent::Z8,
                &ModelParams { threads, ..Default::default() },
            )
            .unwrap(),
        );
        let (j, v) = (model.num_joints(), 3 * model.num_vertices());
        let (poses, transls) = motion(j);
        let mut bufs = (vec![0.0; CHUNK * v], vec![0.0; CHUNK * v], vec![0u8; 4 * CHUNK * v]);
        group.bench_function(format!("bake_t{threads}"), |b| {
            b.iter(|| {
                let mut bake = Bake::new(Arc::clone(&model), &[0.8, -0.4], 1.0, CHUNK).unwrap();
                bake_all(&mut bake, &poses, &transls, &mut bufs, None);
            })
        });
        let mut file = std::fs::File::create(&path).unwrap();
        group.bench_function(format!("bake_pc2_t{threads}"), |b| {
            b.iter(|| {
                let mut bake = Bake::new(Arc::clone(&model), &[0.8, -0.4], 1.0, CHUNK).unwrap();
                bake_all(&mut bake, &poses, &transls, &mut bufs, Some(&mut file));
            })
        });
        if threads == 1 {
            group.bench_function("step_t1", |b| {
                b.iter(|| {
                    let mut ch = Character::new(Arc::clone(&model), &[0.8, -0.4]).unwrap();
                    for t in 0..FRAMES {
                        black_box(
                            ch.step(&poses[t * 3 * j..(t + 1) * 3 * j], &transls[3 * t..3 * t + 3])
                                .unwrap(),
                        );
                    }
                })
            });
        }
    }
    let _ = std::fs::remove_file(&path);
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
