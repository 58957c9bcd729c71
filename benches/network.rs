//! The slides' network alone, one step per iteration, at every kernel level this host runs:
//! Dense 82 -> 64 (linear) -> LSTM 64 -> 128 -> batch norm (folded into the next dense at load)
//! -> Dense 128 -> 60 (tanh) -> Dense 60 -> 100 (linear). It is the Keras model of
//! `tests/fixtures/keras_small.keras`, exported to `tests/fixtures/keras_small.dsnet.safetensors`
//! (raw input, no decoder), run through `dsnet::runner::NetworkRunner`.
//!
//! Benchmark ids are `slides_network/step/variant`: the variant names the kernel level (f32, every
//! level the host runs) or the best level with a 16-bit dense-weight suffix (`-f16dense`,
//! `-bf16dense`; see [`variants`]).
//!
//! Run: `cargo bench --bench network`.

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion};
use dsnet::kernels::{Isa, WeightStorage};
use dsnet::model::ModelParams;
use dsnet::network::Layer;
use dsnet::runner::NetworkRunner;
use std::time::Duration;

/// Frames of input cycled through (distinct inputs, so the recurrent state keeps changing).
const FRAMES: usize = 64;

fn config() -> Criterion {
    Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3))
        .sample_size(30)
}

/// One way of loading the network: a label for the benchmark id and the load parameters.
struct Variant {
    label: String,
    params: ModelParams,
}

/// The 16-bit dense-weight storages (`ModelParams::dense_weights`: every dense and LSTM weight
/// matrix rounded at load, f32 arithmetic), benchmarked at the best kernel level; ids
/// `slides_network/step/{level}-{suffix}`.
const DENSE_STORAGES: [(&str, WeightStorage); 2] =
    [("f16dense", WeightStorage::F16), ("bf16dense", WeightStorage::Bf16)];

/// Every kernel level this host supports (scalar always, `Isa::ALL` order) in f32, then the
/// 16-bit dense-weight modes of [`DENSE_STORAGES`] at the best level.
fn variants() -> Vec<Variant> {
    let levels = Isa::ALL.into_iter().filter(|isa| isa.is_available()).map(|isa| Variant {
        label: isa.name().to_string(),
        params: ModelParams { isa: Some(isa), ..Default::default() },
    });
    let best = Isa::best();
    let modes = DENSE_STORAGES.into_iter().map(move |(suffix, storage)| Variant {
        label: format!("{}-{suffix}", best.name()),
        params: ModelParams { isa: Some(best), dense_weights: storage, ..Default::default() },
    });
    levels.chain(modes).collect()
}

/// Panics unless every LSTM and dense weight matrix of `net` is stored as `params` asks (a mode
/// the loader ignored must not be timed as f32 under another name).
fn check_storage(net: &NetworkRunner, params: &ModelParams) {
    let want = match params.dense_weights {
        WeightStorage::AsStored => return,
        WeightStorage::F32 => "F32",
        WeightStorage::F16 => "F16",
        WeightStorage::Int8 => unreachable!("the loader refuses int8 dense weights"),
        WeightStorage::Bf16 => "BF16",
    };
    let mut checked = 0;
    for layer in net.dynamics().network().layers() {
        let stored = match layer {
            Layer::Lstm(l) => vec![l.weight_ih().dtype_name(), l.weight_hh().dtype_name()],
            Layer::Dense(d) => vec![d.weight().dtype_name()],
            _ => continue,
        };
        assert!(stored.iter().all(|&s| s == want), "dense_weights {want} not applied: {stored:?}");
        checked += 1;
    }
    assert!(checked >= 4, "the slides' network has an LSTM and three dense layers");
}

fn slides_network(c: &mut Criterion) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/keras_small.dsnet.safetensors");
    let mut g = c.benchmark_group("slides_network");
    for v in variants() {
        let mut net = NetworkRunner::load(path, &v.params).unwrap();
        check_storage(&net, &v.params);
        let (wi, wo) = (net.input_width(), net.output_width());
        assert_eq!((wi, wo), (82, 100), "the slides' network takes 82 values and gives 100");
        // Smooth, bounded inputs of unit size, a different one each frame.
        let xs: Vec<f32> = (0..FRAMES * wi)
            .map(|i| ((i % wi) as f32 * 0.37 + (i / wi) as f32 * 0.11).sin())
            .collect();
        let mut y = vec![0.0; wo];
        let mut frame = 0usize;
        g.bench_function(BenchmarkId::new("step", &v.label), |b| {
            b.iter(|| {
                frame = (frame + 1) % FRAMES;
                net.step(black_box(&xs[frame * wi..(frame + 1) * wi]), &mut y).unwrap();
                black_box(y[0]);
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = network;
    config = config();
    targets = slides_network
}
criterion_main!(network);
