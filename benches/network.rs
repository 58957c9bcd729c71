//! The slides' network alone, one step per iteration, at every kernel level this host runs:
//! Dense 82 -> 64 (linear) -> LSTM 64 -> 128 -> batch norm (folded into the next dense at load)
//! -> Dense 128 -> 60 (tanh) -> Dense 60 -> 100 (linear). It is the Keras model of
//! `tests/fixtures/keras_small.keras`, exported to `tests/fixtures/keras_small.dsnet.safetensors`
//! (raw input, no decoder), run through `dsnet::model::Network`.
//!
//! Benchmark ids are `slides_network/step/variant` (the variant names the kernel level and, as
//! they land, the other load parameters: see [`variants`]).
//!
//! Run: `cargo bench --bench network`.

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion};
use dsnet::kernels::Isa;
use dsnet::model::{ModelParams, Network};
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
/// New load-time dimensions (weight precision, ...) become further loops here.
struct Variant {
    label: String,
    params: ModelParams,
}

/// Every kernel level this host supports (scalar always), in `Isa::ALL` order.
fn variants() -> Vec<Variant> {
    Isa::ALL
        .into_iter()
        .filter(|isa| isa.is_available())
        .map(|isa| Variant {
            label: isa.name().to_string(),
            params: ModelParams { isa: Some(isa), ..Default::default() },
        })
        .collect()
}

fn slides_network(c: &mut Criterion) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/keras_small.dsnet.safetensors");
    let mut g = c.benchmark_group("slides_network");
    for v in variants() {
        let mut net = Network::load(path, &v.params).unwrap();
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
