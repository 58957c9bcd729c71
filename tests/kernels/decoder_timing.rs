//! Timing of the full-size demo decoder, per stage and whole (`Character::decode`), at every
//! kernel level the host has. Not a pass/fail test (timings are never asserted): run it with
//!
//! ```text
//! cargo test --release --test kernels decoder_timing -- --ignored --nocapture
//! ```
//!
//! Medians of many repetitions on one thread; see docs/KERNELS.md for recorded numbers.

use dsnet::character::Character;
use dsnet::decoder::Stage;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::kernels::aligned::AlignedVec;
use dsnet::kernels::{DecoderCompute, Isa, Kernels};
use dsnet::model::{Model, ModelParams};
use std::sync::Arc;
use std::time::Instant;

/// Median wall time of `f` in microseconds over `reps` calls (after a warm-up).
fn median_us(reps: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..reps.div_ceil(10) {
        f();
    }
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    t.sort_by(|a, b| a.total_cmp(b));
    t[t.len() / 2]
}

#[test]
#[ignore = "timing report, run explicitly with --release --ignored --nocapture"]
fn demo_decoder_timing() {
    let computes = [DecoderCompute::F32, DecoderCompute::Bf16];
    for isa in Isa::ALL.into_iter().filter(|i| i.is_available()) {
        for compute in computes {
            let params =
                ModelParams { isa: Some(isa), decoder_compute: compute, ..Default::default() };
            let model = match Model::demo_with_dynamics(DemoLatent::Z8, &params) {
                Ok(m) => Arc::new(m),
                Err(e) => {
                    println!("{isa} {compute:?}: not available ({e})");
                    continue;
                }
            };
            let kernels = Kernels::for_isa(isa).unwrap();
            let mut ch = Character::new(model.clone(), &[0.0; 10]).unwrap();
            let latent: Vec<f32> = (0..8).map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.2).collect();
            let mut out = vec![0.0; 3 * 6890];
            let whole = median_us(400, || ch.decode(&latent, &mut out).unwrap());
            let mut line = format!("{isa:>6} {compute:?}: decode {whole:8.1} us |");
            let dec = model.dynamics().unwrap().decoder().unwrap();
            for stage in dec.stages() {
                if let Stage::ChebConv(c) = stage {
                    let x: Vec<f32> = (0..c.vertices() * c.inputs())
                        .map(|i| ((i * 7919 % 1013) as f32 / 1013.0) - 0.5)
                        .collect();
                    let mut y = vec![0.0; c.vertices() * c.outputs()];
                    let mut scratch = vec![0.0; c.scratch_len()];
                    let t = median_us(200, || c.forward(&kernels, &x, &mut scratch, &mut y));
                    line +=
                        &format!(" cheb {}x{}->{} {t:.1} |", c.vertices(), c.inputs(), c.outputs());
                }
            }
            println!("{line}");
            // Each up-sampling + convolution pair: up-sampled first, then the layer, against
            // the fused evaluation on the coarse signal (when the layer takes it).
            let mut line = format!("{isa:>6} {compute:?}: up+cheb separate / fused (us) |");
            for pair in dec.stages().windows(2) {
                let (Stage::Upsample(u), Stage::ChebConv(c)) = (&pair[0], &pair[1]) else {
                    continue;
                };
                let mut xc = AlignedVec::zeros(u.from() * c.inputs());
                xc.iter_mut()
                    .enumerate()
                    .for_each(|(i, v)| *v = ((i * 7919 % 1013) as f32 / 1013.0) - 0.5);
                let mut xf = AlignedVec::zeros(u.to() * c.inputs());
                let mut y = AlignedVec::zeros(c.vertices() * c.outputs());
                let mut scratch = AlignedVec::zeros(c.scratch_len());
                let separate = median_us(200, || {
                    u.forward(&kernels, &xc, c.inputs(), &mut xf);
                    c.forward(&kernels, &xf, &mut scratch, &mut y);
                });
                let fused = match c.upsampled_operator(u) {
                    Some(op) => {
                        let mut scratch = AlignedVec::zeros(c.upsampled_scratch_len(&op));
                        let t = median_us(200, || {
                            c.forward_upsampled(&kernels, &op, &xc, &mut scratch, &mut y)
                        });
                        format!("{t:.1}")
                    }
                    None => "-".into(),
                };
                line += &format!(
                    " {}->{} {}->{} {separate:.1} / {fused} |",
                    u.from(),
                    u.to(),
                    c.inputs(),
                    c.outputs()
                );
            }
            println!("{line}");
        }
    }
}

/// Runs one Chebyshev layer of the demo decoder (`DSNET_TIMING_LAYER`, default the 6890-vertex
/// 16 -> 16 one) many times at the best level, for `perf stat` / `perf record`.
#[test]
#[ignore = "profiling loop, run explicitly"]
fn demo_decoder_layer_loop() {
    let compute = match std::env::var("DSNET_TIMING_BF16") {
        Ok(_) => DecoderCompute::Bf16,
        Err(_) => DecoderCompute::F32,
    };
    let params = ModelParams { decoder_compute: compute, ..Default::default() };
    let model = Model::demo_with_dynamics(DemoLatent::Z8, &params).unwrap();
    let kernels = *model.kernels();
    let which: usize =
        std::env::var("DSNET_TIMING_LAYER").ok().and_then(|s| s.parse().ok()).unwrap_or(3);
    let dec = model.dynamics().unwrap().decoder().unwrap();
    let convs: Vec<_> = dec
        .stages()
        .iter()
        .filter_map(|s| if let Stage::ChebConv(c) = s { Some(c) } else { None })
        .collect();
    let c = convs[which];
    let fill = |n: usize| {
        let mut v = AlignedVec::zeros(n);
        v.iter_mut().enumerate().for_each(|(i, x)| *x = ((i * 7919 % 1013) as f32 / 1013.0) - 0.5);
        v
    };
    let x = fill(c.vertices() * c.inputs());
    let mut y = AlignedVec::zeros(c.vertices() * c.outputs());
    // DSNET_TIMING_FUSED: the layer fused with the up-sampling before it, from the coarse signal.
    let upsample = dec.stages().windows(2).find_map(|p| match (&p[0], &p[1]) {
        (Stage::Upsample(u), Stage::ChebConv(cc)) if std::ptr::eq(cc, c) => Some(u),
        _ => None,
    });
    let fused = std::env::var("DSNET_TIMING_FUSED").is_ok();
    let t = match upsample.and_then(|u| c.upsampled_operator(u).map(|op| (u, op))) {
        Some((u, op)) if fused => {
            let xc = fill(u.from() * c.inputs());
            let mut scratch = AlignedVec::zeros(c.upsampled_scratch_len(&op));
            median_us(2000, || c.forward_upsampled(&kernels, &op, &xc, &mut scratch, &mut y))
        }
        _ => {
            let mut scratch = AlignedVec::zeros(c.scratch_len());
            median_us(2000, || c.forward(&kernels, &x, &mut scratch, &mut y))
        }
    };
    println!(
        "{} {}x{}->{} K={} nnz={} {compute:?} fused={fused}: {t:.1} us",
        kernels.isa(),
        c.vertices(),
        c.inputs(),
        c.outputs(),
        c.order(),
        c.laplacian().nnz()
    );
}
