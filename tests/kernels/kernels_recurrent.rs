//! The fused input-major kernels (`Kernels::lstm_step`, `gru_step`, `dense_packed` over
//! `PackedGates`) at every level this host runs (scalar included), against an f64 reference
//! computed from the row-major weights, over odd sizes and every weight dtype.
//!
//! Tolerances (rigorous up to the measured activation bound, cannot flake):
//! - a gate pre-activation (or dense output) of `n` products plus a bias, summed in any order
//!   with or without fused multiply-adds, is within `E = (n + 1) eps S` of the exact sum
//!   (`eps = 2^-23`, `S` the sum of the absolute terms);
//! - sigmoid and tanh (libm at scalar, the vector approximations elsewhere) are within
//!   `A = 1.5e-7` of the exact function (measured, docs/KERNELS.md; asserted by
//!   tests/kernels/kernels_isa.rs); sigmoid' <= 1/4, tanh' <= 1 carry `E` into the cell;
//! - the cell's own roundings add a few `eps` of its magnitudes (see `lstm_bounds`,
//!   `gru_bound`).

use dsnet::kernels::{scalar, Isa, Kernels, PackedGates, PackedView, Weights, PACK_CHUNK};
use dsnet::model::ModelParams;
use dsnet::network::{Activation, Dense, Gru, Lstm};
use dsnet::runner::NetworkRunner;
use half::{bf16, f16};
use std::time::Instant;

const EPS: f64 = f32::EPSILON as f64;
/// Activation approximation bound (docs/KERNELS.md, asserted in tests/kernels/kernels_isa.rs).
const A: f64 = 1.5e-7;
const HIDDEN: [usize; 7] = [1, 3, 15, 16, 17, 37, 128];
const INPUTS: [usize; 4] = [0, 1, 82, 204];

/// Deterministic values in [-scale, scale].
fn pseudo(seed: u64, n: usize, scale: f32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
        })
        .collect()
}

fn levels() -> Vec<Kernels> {
    let ks: Vec<Kernels> = Isa::ALL.into_iter().filter_map(|i| Kernels::for_isa(i).ok()).collect();
    let names: Vec<&str> = ks.iter().map(|k| k.isa().name()).collect();
    eprintln!("levels run: {names:?}");
    ks
}

/// The same values in each dtype (16-bit ones rounded; the reference reads them back).
fn storages(v: &[f32]) -> [Weights; 3] {
    [
        Weights::F32(v.to_vec()),
        Weights::F16(v.iter().map(|&x| f16::from_f32(x)).collect()),
        Weights::Bf16(v.iter().map(|&x| bf16::from_f32(x)).collect()),
    ]
}

/// `(W v + b, sum |terms|, terms)` in f64 for row-major `W` `[rows, cols]`.
fn exact(w: &Weights, rows: usize, cols: usize, v: &[f32], b: &[f64]) -> Vec<(f64, f64, usize)> {
    (0..rows)
        .map(|r| {
            let (mut s, mut a) = (b[r], b[r].abs());
            for (c, &vc) in v.iter().enumerate().take(cols) {
                let t = w.get(r * cols + c) as f64 * vc as f64;
                s += t;
                a += t.abs();
            }
            (s, a, cols)
        })
        .collect()
}

/// Adds the recurrent products of `[rows, cols]` `W_hh` to an input-side exact sum.
fn plus(a: &mut [(f64, f64, usize)], b: &[(f64, f64, usize)]) {
    for (x, y) in a.iter_mut().zip(b) {
        x.0 += y.0;
        x.1 += y.1;
        x.2 += y.2;
    }
}

/// Summation bound `(n + 1) eps S` of one exact sum.
fn e(t: (f64, f64, usize)) -> f64 {
    (t.2 as f64 + 1.0) * EPS * t.1
}

fn sig(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

#[test]
fn dense_packed_matches_exact_at_every_level() {
    let ks = levels();
    for (seed, &cols) in INPUTS.iter().enumerate() {
        for &rows in HIDDEN.iter().chain(&[60, 64, 100]) {
            let seed = seed as u64 * 1000 + rows as u64;
            let w = pseudo(seed, rows * cols, 0.5);
            let x = pseudo(seed + 1, cols, 1.5);
            let b = pseudo(seed + 2, rows, 0.3);
            for wt in storages(&w) {
                for bias in [Some(&b[..]), None] {
                    let p = PackedGates::dense(cols, rows, &wt, bias);
                    assert_eq!(p.chunks(), rows.div_ceil(PACK_CHUNK));
                    let b64: Vec<f64> =
                        (0..rows).map(|r| bias.map_or(0.0, |b| b[r] as f64)).collect();
                    let want = exact(&wt, rows, cols, &x, &b64);
                    for k in &ks {
                        let mut y = vec![f32::NAN; rows];
                        k.dense_packed(&p, &x, &mut y);
                        for (r, (&got, &t)) in y.iter().zip(&want).enumerate() {
                            assert!(
                                (got as f64 - t.0).abs() <= e(t),
                                "dense {} {} {cols}->{rows} y[{r}] = {got}, exact {}",
                                k.isa(),
                                wt.dtype_name(),
                                t.0
                            );
                        }
                    }
                }
            }
        }
    }
}

/// Bounds on `(c', h')` of one LSTM unit from the exact gate sums `g[0..4]` (i, f, g, o) and
/// the old cell `c0`.
fn lstm_bounds(g: [(f64, f64, usize); 4], c0: f64) -> (f64, f64) {
    let tc = c0.abs() * (e(g[1]) / 4.0 + A)
        + (e(g[0]) / 4.0 + A)
        + (e(g[2]) + A)
        + 4.0 * EPS * (c0.abs() + 1.0);
    let th = e(g[3]) / 4.0 + A + tc + A + 2.0 * EPS;
    (tc, th)
}

#[test]
fn lstm_step_matches_exact_at_every_level() {
    let ks = levels();
    for (si, &inputs) in INPUTS.iter().enumerate() {
        for &hidden in &HIDDEN {
            let seed = 7 + si as u64 * 1000 + hidden as u64;
            let g = 4 * hidden;
            // Weights scaled so that pre-activations span saturated and linear regions.
            let (sx, sh) = (2.0 / (inputs as f32 + 1.0).sqrt(), 2.0 / (hidden as f32).sqrt());
            let wih = pseudo(seed, g * inputs, sx);
            let whh = pseudo(seed + 1, g * hidden, sh);
            let bias = pseudo(seed + 2, g, 1.0);
            let x = pseudo(seed + 3, inputs, 2.0);
            let h0 = pseudo(seed + 4, hidden, 1.0);
            let c0 = pseudo(seed + 5, hidden, 3.0);
            for (wi, wh) in storages(&wih).into_iter().zip(storages(&whh)) {
                let p = PackedGates::lstm(inputs, hidden, &wi, &wh, &bias);
                let b64: Vec<f64> = bias.iter().map(|&b| b as f64).collect();
                let mut sums = exact(&wi, g, inputs, &x, &b64);
                plus(&mut sums, &exact(&wh, g, hidden, &h0, &vec![0.0; g]));
                for k in &ks {
                    let mut c = c0.clone();
                    let mut h = vec![f32::NAN; hidden];
                    k.lstm_step(&p, &x, &h0, &mut c, &mut h);
                    for j in 0..hidden {
                        let t =
                            [sums[j], sums[hidden + j], sums[2 * hidden + j], sums[3 * hidden + j]];
                        let (i, f, gg, o) = (sig(t[0].0), sig(t[1].0), t[2].0.tanh(), sig(t[3].0));
                        let cw = f * c0[j] as f64 + i * gg;
                        let hw = o * cw.tanh();
                        let (tc, th) = lstm_bounds(t, c0[j] as f64);
                        let what = format!(
                            "lstm {} {} {inputs}->{hidden} unit {j}",
                            k.isa(),
                            wi.dtype_name()
                        );
                        assert!((c[j] as f64 - cw).abs() <= tc, "{what}: c {} vs {cw}", c[j]);
                        assert!((h[j] as f64 - hw).abs() <= th, "{what}: h {} vs {hw}", h[j]);
                    }
                }
            }
        }
    }
}

#[test]
fn gru_step_matches_exact_at_every_level() {
    let ks = levels();
    for (si, &inputs) in INPUTS.iter().enumerate() {
        for &hidden in &HIDDEN {
            let seed = 11 + si as u64 * 1000 + hidden as u64;
            let g = 3 * hidden;
            let (sx, sh) = (2.0 / (inputs as f32 + 1.0).sqrt(), 2.0 / (hidden as f32).sqrt());
            let wih = pseudo(seed, g * inputs, sx);
            let whh = pseudo(seed + 1, g * hidden, sh);
            let (bi, bh) = (pseudo(seed + 2, g, 1.0), pseudo(seed + 3, g, 1.0));
            let x = pseudo(seed + 4, inputs, 2.0);
            let h0 = pseudo(seed + 5, hidden, 1.0);
            for (wi, wh) in storages(&wih).into_iter().zip(storages(&whh)) {
                let p = PackedGates::gru(inputs, hidden, &wi, &wh, &bi, &bh);
                let bi64: Vec<f64> = bi.iter().map(|&b| b as f64).collect();
                let bh64: Vec<f64> = bh.iter().map(|&b| b as f64).collect();
                let sx = exact(&wi, g, inputs, &x, &bi64);
                let sh = exact(&wh, g, hidden, &h0, &bh64);
                for k in &ks {
                    let mut h = vec![f32::NAN; hidden];
                    k.gru_step(&p, &x, &h0, &mut h);
                    for j in 0..hidden {
                        let mut tr = sx[j];
                        plus(std::slice::from_mut(&mut tr), &[sh[j]]);
                        let mut tz = sx[hidden + j];
                        plus(std::slice::from_mut(&mut tz), &[sh[hidden + j]]);
                        let (tnx, tnh) = (sx[2 * hidden + j], sh[2 * hidden + j]);
                        let (r, z) = (sig(tr.0), sig(tz.0));
                        let n = (tnx.0 + r * tnh.0).tanh();
                        let hp = h0[j] as f64;
                        let hw = (1.0 - z) * n + z * hp;
                        let er = e(tr) / 4.0 + A;
                        let ez = e(tz) / 4.0 + A;
                        let arg = e(tnx)
                            + e(tnh)
                            + tnh.0.abs() * er
                            + 2.0 * EPS * (tnx.0.abs() + tnh.0.abs());
                        let en = arg + A;
                        let tol = en + (hp - n).abs() * ez + 4.0 * EPS * (hp.abs() + 1.0);
                        let what = format!(
                            "gru {} {} {inputs}->{hidden} unit {j}",
                            k.isa(),
                            wi.dtype_name()
                        );
                        assert!(
                            (h[j] as f64 - hw).abs() <= tol,
                            "{what}: h {} vs {hw} (tol {tol:e})",
                            h[j]
                        );
                    }
                }
            }
        }
    }
}

/// The layers' fused forward against their unfused reference (row-major gemv + cell) on the
/// same level: the tolerance is the sum of both paths' bounds, so 2x a cell bound at the
/// scale of these inputs (|pre-activation| sums below 20: 2 (n + 1) eps 20 + 4 A, n <= 333).
#[test]
fn layers_fused_forward_matches_reference_forward() {
    let ks = levels();
    let (inputs, hidden) = (204, 128);
    let lstm = Lstm::new(
        inputs,
        hidden,
        Weights::F32(pseudo(1, 4 * hidden * inputs, 0.1)),
        Weights::F32(pseudo(2, 4 * hidden * hidden, 0.1)),
        pseudo(3, 4 * hidden, 0.5),
    )
    .unwrap();
    let gru = Gru::new(
        inputs,
        hidden,
        Weights::F32(pseudo(4, 3 * hidden * inputs, 0.1)),
        Weights::F32(pseudo(5, 3 * hidden * hidden, 0.1)),
        pseudo(6, 3 * hidden, 0.5),
        pseudo(7, 3 * hidden, 0.5),
    )
    .unwrap();
    let dense = Dense::new(
        inputs,
        60,
        Weights::F32(pseudo(8, 60 * inputs, 0.1)),
        Some(pseudo(9, 60, 0.5)),
        Activation::Tanh,
    )
    .unwrap();
    let tol = 2.0 * (334.0 * EPS * 20.0) + 4.0 * A;
    let mut scratch = vec![0.0; 8 * hidden];
    for k in &ks {
        let mut s1 = pseudo(10, 2 * hidden, 1.0);
        let mut s2 = s1.clone();
        let (mut y1, mut y2) = (vec![0.0; hidden], vec![0.0; hidden]);
        for frame in 0..20 {
            let x = pseudo(100 + frame, inputs, 1.0);
            lstm.forward(k, &x, &mut s1, &mut scratch, &mut y1);
            lstm.forward_reference(k, &x, &mut s2, &mut scratch, &mut y2);
            for (a, b) in y1.iter().zip(&y2) {
                assert!(((a - b).abs() as f64) <= tol * (frame as f64 + 1.0), "lstm {}", k.isa());
            }
            // Same state for the next frame, so differences do not compound.
            s2.copy_from_slice(&s1);
        }
        let mut s1 = pseudo(11, hidden, 1.0);
        let mut s2 = s1.clone();
        for frame in 0..20 {
            let x = pseudo(200 + frame, inputs, 1.0);
            gru.forward(k, &x, &mut s1, &mut scratch, &mut y1);
            gru.forward_reference(k, &x, &mut s2, &mut scratch, &mut y2);
            for (a, b) in y1.iter().zip(&y2) {
                assert!(((a - b).abs() as f64) <= tol, "gru {}", k.isa());
            }
            s2.copy_from_slice(&s1);
        }
        let x = pseudo(300, inputs, 1.0);
        let (mut d1, mut d2) = (vec![0.0; 60], vec![0.0; 60]);
        dense.forward(k, &x, &mut d1);
        dense.forward_reference(k, &x, &mut d2);
        for (a, b) in d1.iter().zip(&d2) {
            assert!(((a - b).abs() as f64) <= tol, "dense {}", k.isa());
        }
    }
    // The scalar packed reference and the scalar row-major reference agree to rounding too.
    let p = dense.packed();
    let x = pseudo(301, inputs, 1.0);
    let (mut a, mut b) = (vec![0.0; 60], vec![0.0; 60]);
    scalar::dense_packed(p, &x, &mut a);
    scalar::gemv(dense.weight(), 60, inputs, &x, &mut b);
    for ((a, b), bias) in a.iter().zip(&b).zip(dense.bias().unwrap()) {
        assert!(((a - (b + bias)).abs() as f64) <= tol);
    }
}

#[test]
#[should_panic(expected = "used as")]
fn a_pack_of_another_kind_is_refused() {
    let p = PackedGates::dense(2, 3, &Weights::F32(vec![0.0; 6]), None);
    let mut c = [0.0; 3];
    let mut h = [0.0; 3];
    Kernels::detect().lstm_step(&p, &[0.0; 2], &[0.0; 3], &mut c, &mut h);
}

#[test]
#[should_panic]
fn a_wrong_input_length_panics() {
    let p = PackedGates::dense(2, 3, &Weights::F32(vec![0.0; 6]), None);
    let mut y = [0.0; 3];
    Kernels::detect().dense_packed(&p, &[0.0; 3], &mut y);
}

/// Min over repeats of the mean time of `iters` calls, in nanoseconds.
fn time(iters: usize, mut f: impl FnMut()) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..30 {
        let t = Instant::now();
        for _ in 0..iters {
            f();
        }
        best = best.min(t.elapsed().as_nanos() as f64 / iters as f64);
    }
    best
}

/// Per-layer timings of the slides' network shapes, fused vs unfused, at every level:
/// `cargo test --release --test kernels_recurrent -- --ignored --nocapture`.
#[test]
#[ignore]
fn timing_fused_vs_reference() {
    for k in &levels() {
        let lstm = Lstm::new(
            64,
            128,
            Weights::F32(pseudo(1, 512 * 64, 0.1)),
            Weights::F32(pseudo(2, 512 * 128, 0.1)),
            pseudo(3, 512, 0.5),
        )
        .unwrap();
        let x = pseudo(4, 204, 1.0);
        let mut s = pseudo(5, 256, 1.0);
        let mut scratch = vec![0.0; 1024];
        let mut y = vec![0.0; 128];
        let f = time(2000, || lstm.forward(k, &x[..64], &mut s, &mut scratch, &mut y));
        let r = time(2000, || lstm.forward_reference(k, &x[..64], &mut s, &mut scratch, &mut y));
        let PackedView::F32(pw) = lstm.packed().values() else { unreachable!() };
        let align = pw.as_ptr() as usize % 64;
        eprintln!(
            "{:>6} lstm 64->128: fused {f:7.0} ns, reference {r:7.0} ns (packed at {align} mod 64)",
            k.isa()
        );
        for (i, o) in [(82, 64), (128, 60), (60, 100), (204, 16)] {
            let d = Dense::new(
                i,
                o,
                Weights::F32(pseudo(6, i * o, 0.1)),
                Some(pseudo(7, o, 0.1)),
                Activation::Linear,
            )
            .unwrap();
            let mut y = vec![0.0; o];
            let f = time(5000, || d.forward(k, &x[..i], &mut y));
            let r = time(5000, || d.forward_reference(k, &x[..i], &mut y));
            eprintln!("{:>6} dense {i}->{o}: fused {f:7.0} ns, reference {r:7.0} ns", k.isa());
        }
        let d = Dense::new(128, 60, Weights::F32(pseudo(6, 7680, 0.1)), None, Activation::Tanh)
            .unwrap();
        let mut y = vec![0.0; 60];
        let f = time(5000, || d.forward(k, &x[..128], &mut y));
        eprintln!("{:>6} dense 128->60 tanh: fused {f:7.0} ns", k.isa());
        let path =
            concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/keras_small.dsnet.safetensors");
        let params = ModelParams { isa: Some(k.isa()), ..Default::default() };
        let mut net = NetworkRunner::load(path, &params).unwrap();
        let mut y = vec![0.0; 100];
        let f = time(2000, || net.step(&x[..82], &mut y).unwrap());
        eprintln!("{:>6} slides network step: {f:7.0} ns", k.isa());
    }
}
