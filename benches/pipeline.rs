//! The whole per-frame pipeline and each of its stages, one character on one thread, at every
//! kernel level this host runs:
//!
//! - `demo_z8/*` and `demo_z100/*`: the embedded demo model at full size (the research
//!   architecture on the 6890-vertex demo body, latent 8 and 100). Stages: `features` (the 204
//!   research features of the newest frame), `network_step` (LSTM 204 -> 16 x 2, dense 16 -> z),
//!   `decoder` (dense z -> 27 x 32, four up-samplings and Chebyshev convolutions, the last
//!   Chebyshev convolution and the denormalization, on a fixed latent), `body_with_offsets` (SMPL
//!   with given dynamic offsets: pose blend shapes, transform chain, LBS), and `step`, the whole
//!   frame as an engine calls it.
//! - `smpl/step`: the demo body without dynamics (SMPL alone).
//!
//! The motion is a walk with every joint moving (all 207 pose-feature entries are non-zero, so
//! every pose blend shape row counts) and the root travelling forward, so the features change
//! each frame as in real use.
//!
//! Benchmark ids are `group/stage/variant`; the variant names the kernel level (f32, every level
//! the host runs) or the best level with a reduced-precision suffix (see [`PRECISIONS`]: e.g.
//! `demo_z8/step/avx512-f16pbs`), the latter only for the stages whose work the mode changes.
//! Batches (8 and 64 characters on 1 and 2 threads) are in `benches/batch.rs`.
//!
//! Run: `cargo bench --bench pipeline` (filter, e.g. `cargo bench --bench pipeline -- demo_z8/step`).

mod common;

use common::{check_precision, walk_cycle, CYCLE};
use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion};
use dsnet::character::Character;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::kernels::{DecoderCompute, Isa, WeightStorage};
use dsnet::model::{Model, ModelParams};
use std::sync::Arc;
use std::time::Duration;

/// Shape coefficients of the benchmarked character (any non-trivial shape).
const BETAS: [f32; 4] = [0.5, -0.2, 0.1, 0.3];

/// Modest measurement times: the whole set must run in a few minutes on 2 shared cores.
fn config() -> Criterion {
    Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .sample_size(30)
}

/// One way of loading the model: a label for the benchmark id, the load parameters and the
/// stages it is benchmarked for.
struct Variant {
    label: String,
    params: ModelParams,
    /// Stages (and `smpl`) timed for this variant; `None` for all of them.
    stages: Option<&'static [&'static str]>,
}

impl Variant {
    fn times(&self, stage: &str) -> bool {
        self.stages.is_none_or(|s| s.contains(&stage))
    }
}

/// A precision mode: a label suffix and the load parameters it sets, and the stages whose work
/// it changes (only those are timed for it, so the whole bench stays within a few minutes).
struct Precision {
    suffix: &'static str,
    pose_blend_shapes: WeightStorage,
    dense_weights: WeightStorage,
    decoder_compute: DecoderCompute,
    stages: &'static [&'static str],
    /// One character on two threads (`threads: 2`, `parallel_step`).
    parallel: bool,
}

/// Stages that read the pose blend shapes: SMPL with offsets, the full step and SMPL alone.
const PBS_STAGES: &[&str] = &["body_with_offsets", "step", "smpl"];
/// Stages that run the Chebyshev convolutions: the decoder and the full step.
const DECODER_STAGES: &[&str] = &["decoder", "step"];
/// Stages a parallel frame changes: the decoder alone, the full step and SMPL alone.
const PARALLEL_STAGES: &[&str] = &["decoder", "step", "smpl"];
/// Both (SMPL alone with 16-bit pose blend shapes is the `-f16pbs` row).
const FAST_STAGES: &[&str] = &["decoder", "body_with_offsets", "step"];

/// The reduced-precision modes, benchmarked at the best kernel level only (f32 runs at every
/// level). Ids get the suffix, e.g. `demo_z8/step/avx512-f16pbs`. Every mode is checked at load
/// (see [`check_precision`]): a mode the loader does not honour fails instead of timing f32
/// under another name.
const PRECISIONS: &[Precision] = &[
    Precision {
        suffix: "-f16pbs",
        pose_blend_shapes: WeightStorage::F16,
        dense_weights: WeightStorage::AsStored,
        decoder_compute: DecoderCompute::F32,
        stages: PBS_STAGES,
        parallel: false,
    },
    Precision {
        suffix: "-bf16pbs",
        pose_blend_shapes: WeightStorage::Bf16,
        dense_weights: WeightStorage::AsStored,
        decoder_compute: DecoderCompute::F32,
        stages: PBS_STAGES,
        parallel: false,
    },
    Precision {
        suffix: "-int8pbs",
        pose_blend_shapes: WeightStorage::Int8,
        dense_weights: WeightStorage::AsStored,
        decoder_compute: DecoderCompute::F32,
        stages: PBS_STAGES,
        parallel: false,
    },
    Precision {
        suffix: "-bf16dec",
        pose_blend_shapes: WeightStorage::AsStored,
        dense_weights: WeightStorage::AsStored,
        decoder_compute: DecoderCompute::Bf16,
        stages: DECODER_STAGES,
        parallel: false,
    },
    // The fast mode of issue 4: 16-bit pose blend shapes and the bf16 decoder compute.
    Precision {
        suffix: "-f16pbs-bf16dec",
        pose_blend_shapes: WeightStorage::F16,
        dense_weights: WeightStorage::AsStored,
        decoder_compute: DecoderCompute::Bf16,
        stages: FAST_STAGES,
        parallel: false,
    },
    // One character on the machine's two cores (issue 14, section 3): f32, f16 and int8 pose
    // blend shapes with the f32 decoder.
    Precision {
        suffix: "-2t",
        pose_blend_shapes: WeightStorage::AsStored,
        dense_weights: WeightStorage::AsStored,
        decoder_compute: DecoderCompute::F32,
        stages: PARALLEL_STAGES,
        parallel: true,
    },
    Precision {
        suffix: "-f16pbs-2t",
        pose_blend_shapes: WeightStorage::F16,
        dense_weights: WeightStorage::AsStored,
        decoder_compute: DecoderCompute::F32,
        stages: PARALLEL_STAGES,
        parallel: true,
    },
    Precision {
        suffix: "-int8pbs-2t",
        pose_blend_shapes: WeightStorage::Int8,
        dense_weights: WeightStorage::AsStored,
        decoder_compute: DecoderCompute::F32,
        stages: PARALLEL_STAGES,
        parallel: true,
    },
];

/// Every kernel level this host supports (scalar always, `Isa::ALL` order) in f32, then every
/// mode of [`PRECISIONS`] at the best level; one thread (two for the `-2t` modes).
fn variants() -> Vec<Variant> {
    let f32_levels = Isa::ALL.into_iter().filter(|isa| isa.is_available()).map(|isa| Variant {
        label: isa.name().to_string(),
        // threads: the default (the calling thread); fields added later default too.
        params: ModelParams { isa: Some(isa), ..Default::default() },
        stages: None,
    });
    let best = Isa::best();
    let modes = PRECISIONS.iter().map(move |p| Variant {
        label: format!("{}{}", best.name(), p.suffix),
        params: ModelParams {
            isa: Some(best),
            pose_blend_shapes: p.pose_blend_shapes,
            dense_weights: p.dense_weights,
            decoder_compute: p.decoder_compute,
            threads: if p.parallel { 2 } else { 1 },
            parallel_step: p.parallel,
            ..Default::default()
        },
        stages: Some(p.stages),
    });
    f32_levels.chain(modes).collect()
}

/// A walk: one cycle of [`CYCLE`] frames of poses (every joint swings, each with its own
/// amplitude and phase, periodic so the cycle repeats smoothly) and a root moving forward at
/// 1.2 m/s with a small vertical bob.
struct Walk {
    poses: Vec<Vec<f32>>,
    frame: usize,
}

impl Walk {
    fn new(num_joints: usize) -> Walk {
        Walk { poses: walk_cycle(num_joints), frame: 0 }
    }

    /// Advances one frame and returns its pose and translation.
    fn next(&mut self) -> (&[f32], [f32; 3]) {
        self.frame += 1;
        let t = self.frame;
        let phase = std::f32::consts::TAU * (t % CYCLE) as f32 / CYCLE as f32;
        // Forward 0.02 m per frame; wraps every 1000 frames (10 m) to keep f32 precision.
        let transl = [0.0, 0.03 * (2.0 * phase).sin(), 0.02 * (t % 1000) as f32];
        (&self.poses[t % CYCLE], transl)
    }
}

/// The demo model with dynamics (latent 8 or 100): every stage and the full step.
fn bench_demo(c: &mut Criterion, latent: DemoLatent) {
    let mut g = c.benchmark_group(format!("demo_z{}", latent.width()));
    for v in variants() {
        let model = Arc::new(Model::demo_with_dynamics(latent, &v.params).unwrap());
        assert_eq!(model.num_vertices(), 6890);
        check_precision(&model, &v.params);
        let mut ch = Character::new(Arc::clone(&model), &BETAS).unwrap();
        let mut walk = Walk::new(model.num_joints());
        // Past the start-up frames, so the history is complete and the network has run.
        for _ in 0..2 * CYCLE {
            let (pose, transl) = walk.next();
            ch.step(pose, &transl).unwrap();
        }
        let mut x = vec![0.0; model.feature_width()];
        let mut z = vec![0.0; model.latent_width()];
        let mut offsets = vec![0.0; 3 * model.num_vertices()];
        ch.features(&mut x).unwrap();
        z.copy_from_slice(ch.latent());

        if v.times("features") {
            g.bench_function(BenchmarkId::new("features", &v.label), |b| {
                b.iter(|| ch.features(black_box(&mut x)).unwrap())
            });
        }
        // Advances the recurrent state each iteration; the LSTM keeps it bounded.
        let mut z_out = vec![0.0; z.len()];
        if v.times("network_step") {
            g.bench_function(BenchmarkId::new("network_step", &v.label), |b| {
                b.iter(|| ch.network_step(black_box(&x), &mut z_out).unwrap())
            });
        }
        if v.times("decoder") {
            g.bench_function(BenchmarkId::new("decoder", &v.label), |b| {
                b.iter(|| ch.decode(black_box(&z), &mut offsets).unwrap())
            });
        }
        if v.times("body_with_offsets") {
            g.bench_function(BenchmarkId::new("body_with_offsets", &v.label), |b| {
                b.iter(|| {
                    let (pose, transl) = walk.next();
                    black_box(ch.pose_with_offsets(pose, &transl, &offsets).unwrap()[0]);
                })
            });
        }
        if v.times("step") {
            g.bench_function(BenchmarkId::new("step", &v.label), |b| {
                b.iter(|| {
                    let (pose, transl) = walk.next();
                    black_box(ch.step(black_box(pose), &transl).unwrap()[0]);
                })
            });
        }
    }
    g.finish();
}

fn demo_z8(c: &mut Criterion) {
    bench_demo(c, DemoLatent::Z8);
}

fn demo_z100(c: &mut Criterion) {
    bench_demo(c, DemoLatent::Z100);
}

/// SMPL alone: the demo body without dynamics, a full step of the walk.
fn smpl(c: &mut Criterion) {
    let mut g = c.benchmark_group("smpl");
    for v in variants().into_iter().filter(|v| v.times("smpl")) {
        let model = Arc::new(Model::from_body(dsnet::demo::body::demo_body(), &v.params).unwrap());
        check_precision(&model, &v.params);
        let mut ch = Character::new(Arc::clone(&model), &BETAS).unwrap();
        let mut walk = Walk::new(model.num_joints());
        g.bench_function(BenchmarkId::new("step", &v.label), |b| {
            b.iter(|| {
                let (pose, transl) = walk.next();
                black_box(ch.step(black_box(pose), &transl).unwrap()[0]);
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = pipeline;
    config = config();
    targets = demo_z8, demo_z100, smpl
}
criterion_main!(pipeline);
