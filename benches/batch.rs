//! Batch steps of the demo model (latent 8, full size: the research architecture on the
//! 6890-vertex demo body): [`Batch::step`] over 8 and 64 characters, on 1 and 2 threads
//! (`ModelParams::threads`), at the best kernel level this host runs, for f32 and the
//! reduced-precision modes of [`PRECISIONS`] (f16 pose blend shapes, int8 pose blend shapes, and
//! f16 plus the bf16 decoder compute).
//!
//! Every character has its own shape (betas) and walks the walk of `benches/pipeline.rs` with
//! its own phase offset and its own lane, so the characters' features, network states and pose
//! blend shape inputs all differ, as in a crowd.
//!
//! Benchmark ids are `batch_demo_z8/b{characters}_t{threads}/{level}{precision}`, e.g.
//! `batch_demo_z8/b64_t2/avx512-f16pbs`; one iteration is one batch step (every character one
//! frame). The throughput is the batch size, so criterion also reports characters per second;
//! time per character = time per step / batch size.
//!
//! Run: `cargo bench --bench batch` (filter, e.g. `cargo bench --bench batch -- b64_t2`).

mod common;

use common::{check_precision, walk_cycle, CYCLE};
use criterion::{
    black_box, criterion_group, criterion_main, BenchmarkId, Criterion, SamplingMode, Throughput,
};
use dsnet::batch::Batch;
use dsnet::character::Character;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::kernels::{DecoderCompute, Isa, WeightStorage};
use dsnet::model::{Model, ModelParams};
use dsnet::Error;
use std::sync::Arc;
use std::time::Duration;

/// Batch sizes (characters per step).
const SIZES: [usize; 2] = [8, 64];
/// Thread counts (`ModelParams::threads`: the calling thread plus `threads - 1` workers).
const THREADS: [usize; 2] = [1, 2];

/// A batch of 64 takes ~100 ms per step on one thread: few samples of one step each
/// (flat sampling), a short measurement, so the whole set runs in about a minute.
fn config() -> Criterion {
    Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5))
        .sample_size(10)
}

/// A precision mode: a label suffix (empty for f32) and the load parameters it sets.
struct Precision {
    suffix: &'static str,
    pose_blend_shapes: WeightStorage,
    decoder_compute: DecoderCompute,
}

/// The precision modes benchmarked for batches: f32; 16-bit (f16) pose blend shapes, the mode
/// that matters most for a batch (the batch reads the pose blend shapes once per step, so their
/// bytes are the main memory traffic); and the fast mode, f16 pose blend shapes plus the bf16
/// decoder compute.
const PRECISIONS: &[Precision] = &[
    Precision {
        suffix: "",
        pose_blend_shapes: WeightStorage::AsStored,
        decoder_compute: DecoderCompute::F32,
    },
    Precision {
        suffix: "-f16pbs",
        pose_blend_shapes: WeightStorage::F16,
        decoder_compute: DecoderCompute::F32,
    },
    Precision {
        suffix: "-int8pbs",
        pose_blend_shapes: WeightStorage::Int8,
        decoder_compute: DecoderCompute::F32,
    },
    Precision {
        suffix: "-f16pbs-bf16dec",
        pose_blend_shapes: WeightStorage::F16,
        decoder_compute: DecoderCompute::Bf16,
    },
];

/// Shape coefficients of character `c`: every character a different body.
fn betas(c: usize) -> [f32; 4] {
    let s = c as f32;
    [
        0.8 * (0.7 * s).sin(),
        0.5 * (1.3 * s + 0.4).cos(),
        0.3 * (0.45 * s + 1.0).sin(),
        0.2 * (2.1 * s).cos(),
    ]
}

/// The walk of `benches/pipeline.rs` for a crowd: frame `t` of character `c` is the walk pose at
/// phase `t + 7c` of the cycle (per-character phase offsets), and each character walks forward
/// in its own lane (0.5 m apart) with a small vertical bob.
struct CrowdWalk {
    /// Per frame of the cycle: the batch's poses, `[characters, 3J]`.
    poses: Vec<Vec<f32>>,
    transls: Vec<f32>,
    characters: usize,
    frame: usize,
}

impl CrowdWalk {
    fn new(num_joints: usize, characters: usize) -> CrowdWalk {
        let cycle = walk_cycle(num_joints);
        let poses = (0..CYCLE)
            .map(|t| (0..characters).flat_map(|c| cycle[(t + 7 * c) % CYCLE].clone()).collect())
            .collect();
        CrowdWalk { poses, transls: vec![0.0; 3 * characters], characters, frame: 0 }
    }

    /// Advances one frame and returns the batch's poses and translations.
    fn next(&mut self) -> (&[f32], &[f32]) {
        self.frame += 1;
        let t = self.frame;
        for c in 0..self.characters {
            let phase = std::f32::consts::TAU * ((t + 7 * c) % CYCLE) as f32 / CYCLE as f32;
            // Forward 0.02 m per frame; wraps every 1000 frames (10 m) to keep f32 precision.
            self.transls[3 * c..3 * c + 3].copy_from_slice(&[
                0.5 * c as f32,
                0.03 * (2.0 * phase).sin(),
                0.02 * ((t + 13 * c) % 1000) as f32,
            ]);
        }
        (&self.poses[t % CYCLE], &self.transls)
    }
}

fn batch_demo_z8(c: &mut Criterion) {
    let isa = Isa::best();
    let mut g = c.benchmark_group("batch_demo_z8");
    g.sampling_mode(SamplingMode::Flat);
    for p in PRECISIONS {
        for threads in THREADS {
            let params = ModelParams {
                isa: Some(isa),
                pose_blend_shapes: p.pose_blend_shapes,
                decoder_compute: p.decoder_compute,
                threads,
                ..Default::default()
            };
            let model = Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &params).unwrap());
            assert_eq!(model.num_vertices(), 6890);
            assert_eq!(model.threads(), threads);
            check_precision(&model, &params);
            for n in SIZES {
                let mut chars: Vec<Character> = (0..n)
                    .map(|c| Character::new(Arc::clone(&model), &betas(c)).unwrap())
                    .collect();
                let mut batch = Batch::new(Arc::clone(&model), n);
                let mut status: Vec<Option<Error>> = (0..n).map(|_| None).collect();
                let mut walk = CrowdWalk::new(model.num_joints(), n);
                // Past the start-up frames: every character's history is complete and its
                // network runs each step.
                for _ in 0..3 {
                    let (poses, transls) = walk.next();
                    batch.step(&mut chars, poses, transls, &mut status).unwrap();
                }
                assert!(status.iter().all(Option::is_none), "a character was refused: {status:?}");
                g.throughput(Throughput::Elements(n as u64));
                let id = BenchmarkId::new(
                    format!("b{n}_t{threads}"),
                    format!("{}{}", isa.name(), p.suffix),
                );
                g.bench_function(id, |b| {
                    b.iter(|| {
                        let (poses, transls) = walk.next();
                        let stepped =
                            batch.step(&mut chars, black_box(poses), transls, &mut status).unwrap();
                        debug_assert_eq!(stepped, n);
                        black_box(chars[n - 1].vertices()[0]);
                    })
                });
            }
        }
    }
    g.finish();
}

criterion_group! {
    name = batch;
    config = config();
    targets = batch_demo_z8
}
criterion_main!(batch);
