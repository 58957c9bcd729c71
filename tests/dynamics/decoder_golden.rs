//! The research code's CoMA decoder, built directly from its state_dict and mesh hierarchy
//! (`research_small.state_dict.safetensors`, `research_small.graph.safetensors`), applied to the
//! golden latents and denormalized, against the golden offsets (float64 reference).
//!
//! Level assignment (from `research_small.json`: meshes of 572, 150, 40, 12 vertices, filters
//! [3, 16, 16, 32, 32]): dec_lin 8 -> 12 * 32 (ReLU), then coarse to fine
//! `upsample.2` (12 -> 40) + `cheb_dec.0` 32 -> 32 on graph 2 (40 vertices),
//! `upsample.1` (40 -> 150) + `cheb_dec.1` 32 -> 16 on graph 1 (150),
//! `upsample.0` (150 -> 572) + `cheb_dec.2` 16 -> 16 on graph 0 (572), all ReLU, and last
//! `cheb_dec.3` 16 -> 3 without bias or activation on the coarsest graph (12 vertices) embedded in
//! a 572 x 572 operator, as the research code applies it.
//!
//! Tolerance: 1e-5 m on every offset coordinate (the README's bound for a float32 runtime).

use crate::dyn_support;

use dsnet::decoder::{ChebConv, Decoder, Stage, Upsample};
use dsnet::kernels::{Csr, Isa, Kernels, Weights};
use dsnet::network::{Activation, Dense};
use dyn_support::{scaled_laplacian, upsample_matrix, Fixture};

fn upsample(graph: &Fixture, level: usize) -> Upsample {
    let m = upsample_matrix(graph, level);
    Upsample::new(m.cols, m.rows, m).unwrap()
}

fn cheb(
    sd: &Fixture,
    i: usize,
    vertices: usize,
    cin: usize,
    cout: usize,
    laplacian: Csr,
    last: bool,
) -> Stage {
    let k = 6;
    let weight = sd.f32(&format!("cheb_dec.{i}.weight"), &[k, cin, cout]);
    let (bias, act) = if last {
        assert!(!sd.has(&format!("cheb_dec.{i}.bias")), "the last ChebConv has no bias");
        (None, Activation::Linear)
    } else {
        (Some(sd.f32(&format!("cheb_dec.{i}.bias"), &[cout])), Activation::Relu)
    };
    Stage::ChebConv(ChebConv::new(vertices, cin, cout, k, weight, bias, act, laplacian).unwrap())
}

#[test]
fn research_small_decoder_gives_the_offsets() {
    let sd = Fixture::open("research_small.state_dict.safetensors");
    let graph = Fixture::open("research_small.graph.safetensors");
    let cases = Fixture::open("research_small.cases.safetensors");
    let (z, v) = (8, 572);
    let stages = vec![
        Stage::Dense(
            Dense::new(
                z,
                12 * 32,
                Weights::F32(sd.f32("dec_lin.weight", &[384, z])),
                Some(sd.f32("dec_lin.bias", &[384])),
                Activation::Relu,
            )
            .unwrap(),
        ),
        Stage::Reshape { vertices: 12, channels: 32 },
        Stage::Upsample(upsample(&graph, 2)),
        cheb(&sd, 0, 40, 32, 32, scaled_laplacian(&graph, 2, 40, 40), false),
        Stage::Upsample(upsample(&graph, 1)),
        cheb(&sd, 1, 150, 32, 16, scaled_laplacian(&graph, 1, 150, 150), false),
        Stage::Upsample(upsample(&graph, 0)),
        cheb(&sd, 2, v, 16, 16, scaled_laplacian(&graph, 0, v, v), false),
        cheb(&sd, 3, v, 16, 3, scaled_laplacian(&graph, 3, 12, v), true),
    ];
    let decoder = Decoder::new(z, stages).unwrap();
    assert_eq!(decoder.output_width(), 3 * v);
    let mean = graph.f64("mean", &[v, 3]);
    let std = graph.f64("std", &[v, 3]);
    let latents = cases.f32("latents", &[38, z]);
    let expected = cases.f64("offsets", &[38, v, 3]);

    // Every kernel level this host has (the fused up-sampled Chebyshev path included: the
    // research decoder fuses its up-sampling + convolution pairs, checked below).
    assert!(decoder.fused_upsamplings() > 0);
    for k in Isa::ALL.into_iter().filter_map(|i| Kernels::for_isa(i).ok()) {
        let mut scratch = decoder.new_scratch();
        let mut out = vec![0.0f32; 3 * v];
        let (mut worst, mut largest) = (0.0f64, 0.0f64);
        for f in 0..38 {
            decoder.forward(&k, &mut scratch, &latents[f * z..(f + 1) * z], &mut out).unwrap();
            for i in 0..3 * v {
                let offset = (out[i] * std[i] as f32 + mean[i] as f32) as f64;
                let e = expected[f * 3 * v + i];
                worst = worst.max((offset - e).abs());
                largest = largest.max(e.abs());
            }
        }
        println!(
            "{} research_small offsets: max abs error {worst:.3e} m (largest offset {largest:.4} m)",
            k.isa()
        );
        assert!(worst <= 1e-5, "{}: max abs error {worst:e} m", k.isa());
    }
}
