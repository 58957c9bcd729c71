//! SMPL alone at 6890 vertices on the embedded demo body (dense 207-row pose blend shapes,
//! sparse skinning): the whole step and each stage, at every kernel level this host runs and for
//! each pose blend shape storage; the memory-read ceiling of the pose blend shapes; the demo
//! body's build time and a body file's load time.
//!
//! - `smpl_step/{level}-{pbs}`: `Character::step` on a walk where every joint moves (all 207
//!   pose-feature entries non-zero, so every pose blend shape row counts), `pbs` the in-memory
//!   storage of the pose blend shapes (`ModelParams::pose_blend_shapes`: f32, f16, bf16).
//! - `smpl_stage/rotations_chain`: Rodrigues for 24 joints, the pose feature, the transform chain
//!   (f64, scalar at every level).
//! - `smpl_stage/pose_blend_shapes/{level}-{pbs}`: `Kernels::vecmat_acc`, 207 x 20670.
//! - `smpl_stage/lbs/{level}`: `Kernels::lbs` (the scalar level is the reference).
//! - `smpl_stage/normals/{level}`: `Kernels::vertex_normals` (13776 triangles).
//! - `memory_read/{f32,16bit}`: a plain read (sum) of as many bytes as the pose blend shapes
//!   hold (17.1 MB f32, 8.6 MB 16-bit, 4.3 MB 8-bit): the bandwidth ceiling of that product on
//!   this machine; `memory_read_2t/*` the same split over two cores.
//!
//! Run: `cargo bench --bench smpl` (filter, e.g. `cargo bench --bench smpl -- smpl_stage/lbs`).

mod common;

use common::{walk_cycle, CYCLE};
use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use dsnet::body::{rotation, skinning, BodyModel};
use dsnet::character::Character;
use dsnet::demo::body::build_demo_body;
use dsnet::kernels::{Isa, Kernels, WeightStorage};
use dsnet::model::{Model, ModelParams};
use std::sync::Arc;
use std::time::Duration;

/// Shape coefficients of the benchmarked character.
const BETAS: [f32; 4] = [0.5, -0.2, 0.1, 0.3];

fn config() -> Criterion {
    Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .sample_size(30)
}

/// Every kernel level this host supports, scalar first.
fn levels() -> Vec<Isa> {
    Isa::ALL.into_iter().filter(|isa| isa.is_available()).collect()
}

/// The pose blend shape storages benchmarked, with their labels.
const STORAGES: [(&str, WeightStorage); 4] = [
    ("f32", WeightStorage::F32),
    ("f16", WeightStorage::F16),
    ("bf16", WeightStorage::Bf16),
    ("int8", WeightStorage::Int8),
];

fn model(isa: Isa, pbs: WeightStorage) -> Arc<Model> {
    let params = ModelParams { isa: Some(isa), pose_blend_shapes: pbs, ..Default::default() };
    Arc::new(Model::from_body(dsnet::demo::body::demo_body(), &params).unwrap())
}

fn smpl_step(c: &mut Criterion) {
    let poses = walk_cycle(24);
    let mut g = c.benchmark_group("smpl_step");
    for isa in levels() {
        for (label, pbs) in STORAGES {
            let m = model(isa, pbs);
            assert_eq!(m.num_vertices(), 6890);
            let mut ch = Character::new(m, &BETAS).unwrap();
            let mut frame = 0usize;
            g.bench_function(BenchmarkId::from_parameter(format!("{isa}-{label}")), |b| {
                b.iter(|| {
                    frame += 1;
                    let transl = [0.0, 0.0, 0.02 * (frame % 1000) as f32];
                    let v = ch.step(black_box(&poses[frame % CYCLE]), &transl).unwrap();
                    black_box(v[0]);
                })
            });
        }
    }
    g.finish();
}

fn smpl_stages(c: &mut Criterion) {
    let poses = walk_cycle(24);
    let body = dsnet::demo::body::demo_body();
    let (nj, nv) = (body.num_joints(), body.num_vertices());
    // A posed character supplies realistic stage inputs (rest joints, transforms, vertices).
    let mut ch = Character::new(model(Isa::Scalar, WeightStorage::F32), &BETAS).unwrap();
    ch.step(&poses[7], &[0.0; 3]).unwrap();
    let rest_joints = ch.rest_joints().to_vec();
    let v_posed: Vec<f32> =
        ch.shaped_template().iter().zip(ch.rest_offsets()).map(|(s, o)| s + o).collect();
    let vertices = ch.vertices().to_vec();
    let transforms: Vec<f32> =
        ch.skinning_transforms().chunks_exact(16).flat_map(|m| m[..12].to_vec()).collect();
    let mut g = c.benchmark_group("smpl_stage");

    let mut rotations = vec![rotation::IDENTITY; nj];
    let mut feature = vec![0.0f32; body.pose_feature_len()];
    let (mut globals, mut skin) = (vec![[0.0; 12]; nj], vec![[0.0; 12]; nj]);
    g.bench_function("rotations_chain", |b| {
        b.iter(|| {
            rotation::pose_rotations(black_box(&poses[3]), &mut rotations);
            rotation::pose_feature(&rotations, &mut feature);
            skinning::transform_chain(
                &body.parents,
                &rotations,
                &rest_joints,
                &mut globals,
                &mut skin,
            );
            black_box(skin[5][3]);
        })
    });

    rotation::pose_rotations(&poses[3], &mut rotations);
    rotation::pose_feature(&rotations, &mut feature);
    let mut offsets = vec![0.0f32; 3 * nv];
    for isa in levels() {
        let k = Kernels::for_isa(isa).unwrap();
        for (label, pbs) in STORAGES {
            let m = model(isa, pbs);
            let dirs = &m.body().pose_dirs;
            g.throughput(Throughput::Bytes(dirs.size_bytes() as u64));
            g.bench_function(
                BenchmarkId::new("pose_blend_shapes", format!("{isa}-{label}")),
                |b| {
                    b.iter(|| {
                        offsets.fill(0.0);
                        k.vecmat_acc(
                            dirs,
                            feature.len(),
                            3 * nv,
                            black_box(&feature),
                            &mut offsets,
                        );
                        black_box(offsets[0]);
                    })
                },
            );
        }
    }
    g.throughput(Throughput::Elements(nv as u64));
    let mut out = vec![0.0f32; 3 * nv];
    for isa in levels() {
        let k = Kernels::for_isa(isa).unwrap();
        g.bench_function(BenchmarkId::new("lbs", isa), |b| {
            b.iter(|| {
                k.lbs(&body.skinning, &transforms, black_box(&v_posed), [0.0, 0.1, 0.0], &mut out);
                black_box(out[0]);
            })
        });
        g.bench_function(BenchmarkId::new("normals", isa), |b| {
            b.iter(|| {
                k.vertex_normals(black_box(&vertices), &body.triangles, &mut out);
                black_box(out[0]);
            })
        });
    }
    g.finish();
}

/// Sum of `words` with 8 independent accumulators: a plain streaming read.
fn read_words(words: &[u64]) -> u64 {
    let mut acc = [0u64; 8];
    for ch in words.chunks_exact(8) {
        for (a, w) in acc.iter_mut().zip(ch) {
            *a = a.wrapping_add(*w);
        }
    }
    acc.iter().fold(0, |s, a| s.wrapping_add(*a))
}

fn memory_read(c: &mut Criterion) {
    let body = dsnet::demo::body::demo_body();
    let n = body.pose_dirs.len();
    let mut g = c.benchmark_group("memory_read");
    for (label, bytes) in [("f32", 4 * n), ("16bit", 2 * n), ("8bit", n)] {
        let words: Vec<u64> = (0..bytes / 8).map(|i| i as u64).collect();
        g.throughput(Throughput::Bytes(bytes as u64));
        g.bench_function(BenchmarkId::from_parameter(label), |b| {
            b.iter(|| black_box(read_words(black_box(&words))))
        });
    }
    g.finish();
}

/// `memory_read_2t/{f32,16bit,8bit}`: the same reads split over two threads (the calling thread
/// and one helper spinning on a job counter, so no thread start or wake-up is timed): the
/// bandwidth ceiling of a single character's pose blend shapes on two cores
/// (`ModelParams::parallel_step`).
fn memory_read_2t(c: &mut Criterion) {
    use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
    let body = dsnet::demo::body::demo_body();
    let n = body.pose_dirs.len();
    let mut g = c.benchmark_group("memory_read_2t");
    for (label, bytes) in [("f32", 4 * n), ("16bit", 2 * n), ("8bit", n)] {
        let words: Vec<u64> = (0..bytes / 8).map(|i| i as u64).collect();
        let (first, second) = words.split_at(words.len() / 2);
        let (jobs, done, stop, sink) =
            (AtomicUsize::new(0), AtomicUsize::new(0), AtomicBool::new(false), AtomicU64::new(0));
        g.throughput(Throughput::Bytes(bytes as u64));
        std::thread::scope(|s| {
            s.spawn(|| {
                let mut seen = 0;
                while !stop.load(Ordering::Acquire) {
                    if jobs.load(Ordering::Acquire) == seen {
                        std::hint::spin_loop();
                        continue;
                    }
                    seen += 1;
                    sink.fetch_add(read_words(second), Ordering::Relaxed);
                    done.store(seen, Ordering::Release);
                }
            });
            g.bench_function(BenchmarkId::from_parameter(label), |b| {
                b.iter(|| {
                    let job = jobs.fetch_add(1, Ordering::AcqRel) + 1;
                    let mine = read_words(black_box(first));
                    while done.load(Ordering::Acquire) != job {
                        std::hint::spin_loop();
                    }
                    black_box(mine)
                })
            });
            stop.store(true, Ordering::Release);
        });
        black_box(sink.load(Ordering::Relaxed));
    }
    g.finish();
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

criterion_group! {
    name = benches;
    config = config();
    targets = smpl_step, smpl_stages, memory_read, memory_read_2t, demo_body_load
}
criterion_main!(benches);
