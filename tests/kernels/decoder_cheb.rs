//! The fused Chebyshev kernels (`dsnet::kernels::cheb`) at every level this host has, against
//! an f64 evaluation of the same formula, over odd vertex counts and every channel
//! specialization; the bf16 compute mode's dense products identical on every level; the layer's
//! fast paths (structure, Clenshaw, fused) against its plain recurrence on the demo's layers;
//! the up-sampled evaluation (dense products on the coarse mesh) against up-sampling first;
//! and the bf16 mode's offset error on the research_small golden and the demo model, within the
//! bounds documented in docs/KERNELS.md.

use crate::dyn_support;
use crate::rng_support;

use dsnet::character::Character;
use dsnet::decoder::{ChebConv, ChebOperator, Stage, Upsample, UpsampleOperator};
use dsnet::demo::dynamics::DemoLatent;
use dsnet::kernels::cheb::{self, DenseWeights, Subtract};
use dsnet::kernels::{Csr, DecoderCompute, Isa, Kernels};
use dsnet::model::{Model, ModelParams};
use dsnet::network::Activation;
use dyn_support::Fixture;
use std::path::PathBuf;
use std::sync::Arc;

fn levels() -> Vec<Kernels> {
    let ks: Vec<Kernels> = Isa::ALL.into_iter().filter_map(|i| Kernels::for_isa(i).ok()).collect();
    let names: Vec<_> = ks.iter().map(|k| k.isa().name()).collect();
    println!("levels run: {names:?}; avx512_bf16: {}", cheb::has_avx512_bf16());
    ks
}

/// Random operands in [-1, 1) from the tests' splitmix64.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f32 {
        let mut g = rng_support::SplitMix64(self.0);
        let x = g.signed_f32();
        self.0 = g.0;
        x
    }
    fn below(&mut self, n: usize) -> usize {
        ((self.next() + 1.0) * 0.5 * n as f32) as usize % n.max(1)
    }
    fn vec(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.next()).collect()
    }
}

/// A random square operator with 0..=12 entries per row (some rows empty), columns in any order.
fn random_operator(rng: &mut Rng, v: usize) -> Csr {
    let mut indptr = vec![0u32];
    let (mut indices, mut values) = (vec![], vec![]);
    for _ in 0..v {
        let d = if v == 0 { 0 } else { rng.below(13) };
        for _ in 0..d {
            indices.push(rng.below(v) as u32);
            values.push(rng.next() * 0.4);
        }
        indptr.push(indices.len() as u32);
    }
    Csr { rows: v, cols: v, indptr, indices, values }
}

/// `(L s)[r]` in f64 with the sum of |terms|.
fn sparse64(l: &Csr, s: &[f32], ch: usize, r: usize) -> (Vec<f64>, Vec<f64>) {
    let (mut o, mut m) = (vec![0.0; ch], vec![0.0; ch]);
    let (cols, vals) = l.row(r);
    for (&c, &v) in cols.iter().zip(vals) {
        for k in 0..ch {
            let t = v as f64 * s[c as usize * ch + k] as f64;
            o[k] += t;
            m[k] += t.abs();
        }
    }
    (o, m)
}

const EPS: f64 = f32::EPSILON as f64;

#[test]
fn fused_kernels_match_an_f64_evaluation_on_every_level() {
    let mut rng = Rng(7);
    let sizes = [0usize, 1, 2, 15, 16, 17, 31, 37, 100];
    for kernels in levels() {
        for &v in &sizes {
            let l = random_operator(&mut rng, v);
            let op = ChebOperator::from_csr(&l).unwrap();
            for (ci, co) in [(16, 16), (16, 32), (32, 16), (32, 32)] {
                assert!(cheb::supports(ci, co));
                let w = rng.vec(ci * co);
                let (p1, p2, y0) = (rng.vec(v * ci), rng.vec(v * ci), rng.vec(v * co));
                for (with_p2, relu) in [(false, false), (true, false), (true, true)] {
                    // Input side: t = 2 (L p1) - p2, cur = t, y += t W.
                    let mut cur = vec![f32::NAN; v * ci];
                    let mut y = y0.clone();
                    let a: f32 = if with_p2 { 2.0 } else { 1.0 };
                    let a64 = a as f64;
                    cheb::recurrence_step(
                        &kernels,
                        &op,
                        ci,
                        co,
                        a,
                        &p1,
                        with_p2.then_some(&p2[..]),
                        Some(&mut cur),
                        DenseWeights::F32(&w),
                        &mut y,
                        relu,
                    );
                    for r in 0..v {
                        let (s, m) = sparse64(&l, &p1, ci, r);
                        let mut t = vec![0.0f64; ci];
                        for c in 0..ci {
                            t[c] = a64 * s[c] - if with_p2 { p2[r * ci + c] as f64 } else { 0.0 };
                            // Each entry: at most 13 rounded terms plus the subtraction.
                            let tol = 16.0 * EPS * (a64 * m[c] + p2[r * ci + c].abs() as f64);
                            let got = cur[r * ci + c] as f64;
                            assert!(
                                (got - t[c]).abs() <= tol,
                                "{} v={v} {ci}->{co} T",
                                kernels.isa()
                            );
                        }
                        for o in 0..co {
                            let (mut e, mut mag) =
                                (y0[r * co + o] as f64, y0[r * co + o].abs() as f64);
                            for c in 0..ci {
                                e += t[c] * w[c * co + o] as f64;
                                // |t| bound includes its own rounding (relative 16 eps).
                                mag += (t[c].abs() + 16.0 * EPS * (a64 * 2.0 + 1.0) * 13.0)
                                    * w[c * co + o].abs() as f64;
                            }
                            if relu {
                                e = e.max(0.0);
                            }
                            // ci + 4 rounded additions of terms bounded by `mag`, plus the
                            // propagated error of t.
                            let tol = (ci as f64 + 8.0) * EPS * mag + 1e-6 * mag;
                            let got = y[r * co + o] as f64;
                            assert!(
                                (got - e).abs() <= tol,
                                "{} v={v} {ci}->{co} p2={with_p2} relu={relu} row {r} out {o}: {got} vs {e}",
                                kernels.isa()
                            );
                        }
                    }
                    // Output side: out = a (L n1) - n2 + bias + x W.
                    let (n1, n2, bias, x) =
                        (rng.vec(v * co), rng.vec(v * co), rng.vec(co), rng.vec(v * ci));
                    let mut out = vec![f32::NAN; v * co];
                    cheb::series_step(
                        &kernels,
                        &op,
                        ci,
                        co,
                        a,
                        Some(&n1),
                        with_p2.then_some(&n2[..]),
                        Some(&bias),
                        &x,
                        DenseWeights::F32(&w),
                        &mut out,
                        relu,
                    );
                    for r in 0..v {
                        let (s, m) = sparse64(&l, &n1, co, r);
                        for o in 0..co {
                            let n2v = if with_p2 { n2[r * co + o] as f64 } else { 0.0 };
                            let mut e = a64 * s[o] - n2v + bias[o] as f64;
                            let mut mag = a64 * m[o] + n2v.abs() + bias[o].abs() as f64;
                            for c in 0..ci {
                                e += x[r * ci + c] as f64 * w[c * co + o] as f64;
                                mag += (x[r * ci + c] * w[c * co + o]).abs() as f64;
                            }
                            if relu {
                                e = e.max(0.0);
                            }
                            let tol = (ci as f64 + 20.0) * EPS * mag;
                            let got = out[r * co + o] as f64;
                            assert!(
                                (got - e).abs() <= tol,
                                "{} series v={v} {ci}->{co}: {got} vs {e}",
                                kernels.isa()
                            );
                        }
                    }
                }
            }
        }
    }
}

/// A random up-sampling `[v, coarse]` with 0..=`max` entries per row (some rows empty).
fn random_upsampling(rng: &mut Rng, v: usize, coarse: usize, max: usize) -> Csr {
    let mut indptr = vec![0u32];
    let (mut indices, mut values) = (vec![], vec![]);
    for _ in 0..v {
        for _ in 0..rng.below(max + 1) {
            indices.push(rng.below(coarse) as u32);
            values.push(rng.next());
        }
        indptr.push(indices.len() as u32);
    }
    Csr { rows: v, cols: coarse, indptr, indices, values }
}

#[test]
fn upsampled_kernel_matches_an_f64_evaluation_on_every_level() {
    // out = a (L n1) - n2 + (U z) + bias: operators with 0..=12 entries per row (the rows of
    // degree 5, 6, 7 take the unrolled blocks when U has at most 3 entries per row, the others
    // the generic ones), up-samplings with 0..=3 (padded to 3) and 0..=5 entries per row.
    let mut rng = Rng(19);
    for kernels in levels() {
        for v in [0usize, 1, 2, 3, 5, 15, 16, 17, 31, 37, 100] {
            let l = random_operator(&mut rng, v);
            let op = ChebOperator::from_csr(&l).unwrap();
            for (coarse, max_up) in [(1usize, 3usize), (v / 3 + 1, 3), (v / 2 + 2, 5)] {
                let u = random_upsampling(&mut rng, v, coarse, max_up);
                let up = UpsampleOperator::new(&op, &u).unwrap();
                assert_eq!((up.rows(), up.coarse(), up.nnz()), (v, coarse, u.nnz()));
                for co in [16usize, 32] {
                    let (n1, n2, bias) = (rng.vec(v * co), rng.vec(v * co), rng.vec(co));
                    // z as the second of two orders side by side (row stride 2 co).
                    let z_both = rng.vec(coarse * 2 * co);
                    let z: Vec<f32> =
                        z_both.chunks_exact(2 * co).flat_map(|row| row[co..].to_vec()).collect();
                    // n2: 0 none, 1 a separate signal, 2 `out` itself (in place).
                    for (with_n1, n2_kind, with_bias, relu) in [
                        (false, 0, false, false),
                        (true, 0, false, false),
                        (true, 1, false, false),
                        (true, 2, false, false),
                        (true, 1, true, true),
                        (false, 2, true, true),
                    ] {
                        let with_n2 = n2_kind > 0;
                        let a = if with_n2 { 2.0f32 } else { 1.0 };
                        let mut out =
                            if n2_kind == 2 { n2.clone() } else { vec![f32::NAN; v * co] };
                        let subtract = match n2_kind {
                            0 => Subtract::Nothing,
                            1 => Subtract::Signal(&n2),
                            _ => Subtract::InPlace,
                        };
                        cheb::upsampled_series_step(
                            &kernels,
                            &op,
                            &up,
                            co,
                            a,
                            with_n1.then_some(&n1[..]),
                            subtract,
                            with_bias.then_some(&bias[..]),
                            &z_both[co..],
                            2 * co,
                            &mut out,
                            relu,
                        );
                        for r in 0..v {
                            let (s, m) = if with_n1 {
                                sparse64(&l, &n1, co, r)
                            } else {
                                (vec![0.0; co], vec![0.0; co])
                            };
                            let (su, mu) = sparse64(&u, &z, co, r);
                            for o in 0..co {
                                let n2v = if with_n2 { n2[r * co + o] as f64 } else { 0.0 };
                                let b = if with_bias { bias[o] as f64 } else { 0.0 };
                                let mut e = a as f64 * s[o] - n2v + su[o] + b;
                                if relu {
                                    e = e.max(0.0);
                                }
                                // At most 12 + 5 rounded terms and 5 rounded additions.
                                let mag = a as f64 * m[o] + n2v.abs() + mu[o] + b.abs();
                                let tol = 24.0 * EPS * mag;
                                let got = out[r * co + o] as f64;
                                assert!(
                                    (got - e).abs() <= tol,
                                    "{} v={v} coarse={coarse} co={co} n1={with_n1} n2={with_n2} \
                                     row {r} out {o}: {got} vs {e}",
                                    kernels.isa()
                                );
                            }
                        }
                    }
                }
            }
        }
    }
}

/// A pass split into row positions (`upsampled_series_step_rows`, the parallel decoder's
/// chunks) writes exactly the rows of its positions, with the bits of the whole pass, on every
/// level: splits at every kind of boundary (inside a degree group, inside a block of rows, one
/// row, empty), also in place.
#[test]
fn upsampled_kernel_split_into_row_positions_equals_the_whole_pass() {
    let mut rng = Rng(29);
    for kernels in levels() {
        for v in [1usize, 17, 37, 100] {
            let l = random_operator(&mut rng, v);
            let op = ChebOperator::from_csr(&l).unwrap();
            let u = random_upsampling(&mut rng, v, v / 3 + 1, 3);
            let up = UpsampleOperator::new(&op, &u).unwrap();
            for co in [16usize, 32] {
                let (n1, n2, bias) = (rng.vec(v * co), rng.vec(v * co), rng.vec(co));
                let z = rng.vec((v / 3 + 1) * co);
                for in_place in [false, true] {
                    let subtract = if in_place { Subtract::InPlace } else { Subtract::Signal(&n2) };
                    let start = if in_place { n2.clone() } else { vec![f32::NAN; v * co] };
                    let mut whole = start.clone();
                    let b = Some(&bias[..]);
                    cheb::upsampled_series_step(
                        &kernels,
                        &op,
                        &up,
                        co,
                        2.0,
                        Some(&n1),
                        subtract,
                        b,
                        &z,
                        co,
                        &mut whole,
                        true,
                    );
                    // Rows at positions `rows` of the pass into `out`.
                    let part_into = |out: &mut Vec<f32>, rows: std::ops::Range<usize>| {
                        let shared = cheb::SharedRows::new(out);
                        // SAFETY: one call at a time on this thread.
                        unsafe {
                            cheb::upsampled_series_step_rows(
                                &kernels,
                                &op,
                                &up,
                                co,
                                2.0,
                                Some(&n1),
                                subtract,
                                b,
                                &z,
                                co,
                                shared,
                                rows,
                                true,
                            )
                        }
                    };
                    for cuts in [vec![0, v], vec![0, 0, 1, v], vec![0, v / 3, v / 2 + 1, v]] {
                        let mut split = start.clone();
                        for c in cuts.windows(2) {
                            part_into(&mut split, c[0]..c[1]);
                        }
                        let same =
                            split.iter().zip(&whole).all(|(a, b)| a.to_bits() == b.to_bits());
                        let what = format!("{} v={v} co={co} in_place={in_place}", kernels.isa());
                        assert!(same, "{what} cuts {cuts:?}");
                    }
                    // One part alone writes only its rows (the others keep their contents).
                    let mut part = start.clone();
                    let (lo, hi) = (v / 3, v / 2 + 1);
                    part_into(&mut part, lo..hi);
                    // Each row is either untouched (its start bits) or the whole pass's row, and
                    // exactly `hi - lo` rows hold the whole pass's values where they differ
                    // from the start (at most that many rows were written).
                    let row_bits = |a: &[f32], r: usize| -> Vec<u32> {
                        a[r * co..(r + 1) * co].iter().map(|x| x.to_bits()).collect()
                    };
                    let mut written = 0;
                    for r in 0..v {
                        let (p, s0, w) =
                            (row_bits(&part, r), row_bits(&start, r), row_bits(&whole, r));
                        assert!(p == s0 || p == w, "{} v={v}: row {r} is neither", kernels.isa());
                        written += usize::from(p != s0);
                    }
                    assert!(written <= hi - lo, "{} v={v}: {written} rows written", kernels.isa());
                }
            }
        }
    }
}

#[test]
fn upsampled_layer_matches_upsampling_first() {
    // Random layers (every fused channel shape, K = 1..6, relu and linear) and the demo's
    // up-sampling + convolution pairs: the up-sampled evaluation against up-sampling first and
    // the plain recurrence, both at the scalar level.
    let mut rng = Rng(23);
    let mut cases: Vec<(Upsample, ChebConv)> = Vec::new();
    for (v, coarse) in [(1usize, 1usize), (17, 6), (40, 12), (100, 31)] {
        for (ci, co) in [(16, 16), (16, 32), (32, 16), (32, 32)] {
            for order in [1usize, 2, 3, 6] {
                let mut l = random_operator(&mut rng, v);
                // Every vertex connected (a self entry), so the layer has no isolated part.
                for r in 0..v {
                    let at = l.indptr[r] as usize + (r % 2);
                    if at <= l.indptr[r + 1] as usize {
                        l.indices.insert(at, r as u32);
                        l.values.insert(at, 0.2);
                        l.indptr[r + 1..].iter_mut().for_each(|p| *p += 1);
                    }
                }
                let u =
                    Upsample::new(coarse, v, random_upsampling(&mut rng, v, coarse, 3)).unwrap();
                let act = if order % 2 == 0 { Activation::Relu } else { Activation::Linear };
                let w = rng.vec(order * ci * co).iter().map(|x| x * 0.3).collect();
                let conv = ChebConv::new(v, ci, co, order, w, Some(rng.vec(co)), act, l).unwrap();
                cases.push((u, conv));
            }
        }
    }
    let model = Model::demo_with_dynamics(DemoLatent::Z8, &ModelParams::default()).unwrap();
    let dec = model.dynamics().unwrap().decoder().unwrap();
    for pair in dec.stages().windows(2) {
        if let (Stage::Upsample(u), Stage::ChebConv(c)) = (&pair[0], &pair[1]) {
            cases.push((u.clone(), c.clone()));
        }
    }
    // The demo decoder fuses all four of its up-sampling + convolution pairs.
    assert_eq!(dec.fused_upsamplings(), 4);
    let mut fused = 0;
    for kernels in levels() {
        for (u, c) in &cases {
            let Some(op) = c.upsampled_operator(u) else { continue };
            fused += 1;
            let xc = rng.vec(u.from() * c.inputs());
            let mut y = vec![f32::NAN; c.vertices() * c.outputs()];
            let mut s = vec![0.0; c.upsampled_scratch_len(&op)];
            c.forward_upsampled(&kernels, &op, &xc, &mut s, &mut y);
            let mut xf = vec![0.0; u.to() * c.inputs()];
            u.forward(&Kernels::scalar(), &xc, c.inputs(), &mut xf);
            let mut y_ref = vec![0.0; c.vertices() * c.outputs()];
            let mut s = vec![0.0; c.reference_scratch_len()];
            c.forward_reference(&Kernels::scalar(), &xf, &mut s, &mut y_ref);
            let (err, scale) = max_difference_and_scale(&y, &y_ref);
            // Another association of the same sums (~K (in + 7 + 3) terms per value, f32)
            // through a recurrence whose terms stay O(|x|): relative 1e-5 of the output scale.
            assert!(
                err <= 1e-5 * scale.max(1.0),
                "{} {}x{}->{} K={}: {err:e} (scale {scale:e})",
                kernels.isa(),
                c.vertices(),
                c.inputs(),
                c.outputs(),
                c.order()
            );
        }
    }
    assert!(fused > 40, "only {fused} cases took the up-sampled path");
}

/// Asserts `y` (`[n, co]`) is `x W + bias` (`x` `[n, ci]`, `W` `[ci, co]`) within the rounding
/// of `ci + 1` additions in any order: `(ci + 2) eps` of the sum of |terms|.
#[allow(clippy::too_many_arguments)]
fn assert_dense_product(
    kernels: &Kernels,
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    n: usize,
    ci: usize,
    co: usize,
    y: &[f32],
) {
    for r in 0..n {
        for o in 0..co {
            let bo = bias.map_or(0.0, |b| b[o] as f64);
            let (mut e, mut mag) = (bo, bo.abs());
            for c in 0..ci {
                let t = x[r * ci + c] as f64 * w[c * co + o] as f64;
                e += t;
                mag += t.abs();
            }
            let tol = (ci as f64 + 2.0) * EPS * mag;
            let got = y[r * co + o] as f64;
            assert!(
                (got - e).abs() <= tol,
                "{} n={n} {ci}->{co} row {r} out {o}: {got} vs {e}",
                kernels.isa()
            );
        }
    }
}

#[test]
fn dense_product_matches_an_f64_evaluation_on_every_level() {
    // y = x W with the fused kernels' dense step (every channel specialization) or matmul_acc
    // (other shapes), over odd row counts.
    let mut rng = Rng(31);
    for kernels in levels() {
        for n in [0usize, 1, 3, 17, 100] {
            for (ci, co) in [(16usize, 16usize), (16, 32), (32, 16), (32, 32), (8, 16), (16, 3)] {
                let (x, w) = (rng.vec(n * ci), rng.vec(ci * co));
                let mut y = vec![f32::NAN; n * co];
                cheb::dense_product(&kernels, &x, n, ci, DenseWeights::F32(&w), co, &mut y);
                if cheb::supports(ci, co) {
                    // bf16 pairs: the same numbers as the scalar emulation, to the bit.
                    let pairs = cheb::pack_bf16_pairs(&w, ci, co);
                    let run = |k: &Kernels| {
                        let mut out = vec![f32::NAN; n * co];
                        let dw = DenseWeights::Bf16Pairs(&pairs);
                        cheb::dense_product(k, &x, n, ci, dw, co, &mut out);
                        out
                    };
                    let (got, reference) = (run(&kernels), run(&Kernels::scalar()));
                    assert!(
                        got.iter().zip(&reference).all(|(a, b)| a.to_bits() == b.to_bits()),
                        "{} bf16 dense_product {ci}->{co} n={n}: not bit-identical to scalar",
                        kernels.isa()
                    );
                }
                assert_dense_product(&kernels, &x, &w, None, n, ci, co, &y);
            }
        }
    }
}

#[test]
fn vertex_map_matches_an_f64_evaluation_on_every_level() {
    // y = x W + b: the 16 -> 3 shape has an AVX-512 block kernel (16 vertices at a time, the
    // rest through matmul_acc), the others go through matmul_acc everywhere.
    let mut rng = Rng(29);
    for kernels in levels() {
        for n in [0usize, 1, 15, 16, 17, 32, 33, 100, 6890] {
            for (ci, co) in [(16usize, 3usize), (16, 16), (4, 3), (32, 3)] {
                let (x, w, b) = (rng.vec(n * ci), rng.vec(ci * co), rng.vec(co));
                for bias in [None, Some(&b[..])] {
                    let mut y = vec![f32::NAN; n * co];
                    cheb::vertex_map(&kernels, &x, n, ci, &w, co, bias, &mut y);
                    assert_dense_product(&kernels, &x, &w, bias, n, ci, co, &y);
                }
            }
        }
    }
}

#[test]
fn bf16_dense_products_are_identical_on_every_level() {
    // Dense-only passes (no sparse term) take their operand straight from memory, so the bf16
    // products must agree to the bit between the scalar emulation, the SIMD emulations and
    // `vdpbf16ps` (values are normal, so flushing subnormals cannot matter).
    let mut rng = Rng(11);
    for v in [1usize, 15, 17, 37] {
        let op = ChebOperator::from_csr(&random_operator(&mut rng, v)).unwrap();
        for (ci, co) in [(16, 16), (16, 32), (32, 16), (32, 32)] {
            let w = rng.vec(ci * co);
            let pairs = cheb::pack_bf16_pairs(&w, ci, co);
            let (x, bias) = (rng.vec(v * ci), rng.vec(co));
            let run = |k: &Kernels| {
                let mut out = vec![0.0; v * co];
                let dw = DenseWeights::Bf16Pairs(&pairs);
                cheb::series_step(
                    k,
                    &op,
                    ci,
                    co,
                    1.0,
                    None,
                    None,
                    Some(&bias),
                    &x,
                    dw,
                    &mut out,
                    false,
                );
                out
            };
            let reference = run(&Kernels::scalar());
            // And the bf16 result is within bf16 rounding of the f32 product: each of x and W
            // is off by at most 2^-9 relative.
            for r in 0..v {
                for o in 0..co {
                    let mut e = bias[o] as f64;
                    let mut mag = bias[o].abs() as f64;
                    for c in 0..ci {
                        e += x[r * ci + c] as f64 * w[c * co + o] as f64;
                        mag += (x[r * ci + c] * w[c * co + o]).abs() as f64;
                    }
                    let got = reference[r * co + o] as f64;
                    let tol =
                        (2.0 * 2f64.powi(-9) + 2f64.powi(-18) + (ci as f64 + 4.0) * EPS) * mag;
                    assert!((got - e).abs() <= tol, "bf16 {ci}->{co}: {got} vs {e}");
                }
            }
            for k in levels() {
                let got = run(&k);
                assert!(
                    got.iter().zip(&reference).all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{} bf16 {ci}->{co} v={v}: not bit-identical to the scalar emulation",
                    k.isa()
                );
            }
        }
    }
}

fn demo_convs(params: &ModelParams) -> Vec<ChebConv> {
    let model = Model::demo_with_dynamics(DemoLatent::Z8, params).unwrap();
    let dec = model.dynamics().unwrap().decoder().unwrap();
    dec.stages()
        .iter()
        .filter_map(|s| if let Stage::ChebConv(c) = s { Some(c.clone()) } else { None })
        .collect()
}

#[test]
fn fast_paths_match_the_plain_recurrence_on_the_demo_layers() {
    let convs = demo_convs(&ModelParams::default());
    // Structure as the plan proves it: the last layer runs its recurrence on 27 vertices,
    // the 32 -> 16 and 16 -> 3 layers use Clenshaw, the 16/32-channel layers are fused.
    let shape: Vec<_> = convs
        .iter()
        .map(|c| (c.vertices(), c.recurrence_vertices(), c.uses_clenshaw(), c.is_fused()))
        .collect();
    assert_eq!(
        shape,
        vec![
            (108, 108, false, true),
            (431, 431, true, true),
            (1723, 1723, false, true),
            (6890, 6890, false, true),
            (6890, 27, true, false),
        ]
    );
    let mut rng = Rng(3);
    for kernels in levels() {
        for c in &convs {
            let x: Vec<f32> = rng.vec(c.vertices() * c.inputs());
            let mut y = vec![0.0; c.vertices() * c.outputs()];
            let mut s = vec![0.0; c.scratch_len()];
            c.forward(&kernels, &x, &mut s, &mut y);
            let mut y_ref = vec![0.0; c.vertices() * c.outputs()];
            let mut s = vec![0.0; c.reference_scratch_len()];
            c.forward_reference(&Kernels::scalar(), &x, &mut s, &mut y_ref);
            let (err, scale) = max_difference_and_scale(&y, &y_ref);
            println!(
                "{} {}x{}->{}: max |fast - plain| {err:.2e} (max |y| {scale:.2e})",
                kernels.isa(),
                c.vertices(),
                c.inputs(),
                c.outputs()
            );
            // Different summation orders of ~6 x (16 + 7) terms per value in f32, through a
            // 6-term recurrence whose T_k stay O(|x|): relative 1e-5 of the output scale.
            assert!(err <= 1e-5 * scale.max(1.0), "{}: {err}", kernels.isa());
        }
    }
}

fn fixture_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// Largest offset error of the bf16 mode on research_small, measured: see docs/KERNELS.md.
const BF16_RESEARCH_BOUND_M: f64 = 10e-6;
/// Largest offset error of the bf16 mode on the demo model over a motion, measured.
const BF16_DEMO_BOUND_M: f64 = 200e-6;

#[test]
fn bf16_mode_error_on_research_small_and_the_demo_motion() {
    let golden = Fixture::open("research_small.cases.safetensors");
    let latents = golden.f64("latents", &[38, 8]);
    let offsets = golden.f64("offsets", &[38, 572, 3]);
    for kernels in levels() {
        let mut worst = [0.0f64; 2];
        for (m, compute) in [DecoderCompute::F32, DecoderCompute::Bf16].into_iter().enumerate() {
            let params = ModelParams {
                isa: Some(kernels.isa()),
                decoder_compute: compute,
                ..Default::default()
            };
            let model = Arc::new(
                Model::load(
                    Some(&fixture_path("research_small.body.safetensors")),
                    Some(&fixture_path("research_small.dsnet.safetensors")),
                    &params,
                )
                .unwrap(),
            );
            let mut ch = Character::new(model, &[0.0; 10]).unwrap();
            let mut out = vec![0.0; 3 * 572];
            for f in 0..38 {
                let z: Vec<f32> = latents[f * 8..(f + 1) * 8].iter().map(|&v| v as f32).collect();
                ch.decode(&z, &mut out).unwrap();
                let e = dyn_support::max_abs_diff(&out, &offsets[f * 1716..(f + 1) * 1716]);
                worst[m] = worst[m].max(e);
            }
        }
        println!(
            "{} research_small offsets vs golden: f32 {:.2e} m, bf16 {:.2e} m",
            kernels.isa(),
            worst[0],
            worst[1]
        );
        assert!(worst[0] <= 1e-5);
        assert!(worst[1] <= BF16_RESEARCH_BOUND_M, "bf16 research_small {:.3e} m", worst[1]);
    }

    // The demo model over a vigorous motion: dynamic offsets of bf16 vs f32 characters.
    let frames = if cfg!(debug_assertions) { 40 } else { 240 };
    for kernels in levels() {
        let make = |compute| {
            let params = ModelParams {
                isa: Some(kernels.isa()),
                decoder_compute: compute,
                ..Default::default()
            };
            let model = Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &params).unwrap());
            Character::new(model, &[0.0; 10]).unwrap()
        };
        let (mut a, mut b) = (make(DecoderCompute::F32), make(DecoderCompute::Bf16));
        let j = a.model().num_joints();
        let (mut worst, mut largest) = (0.0f32, 0.0f32);
        for n in 0..frames {
            let t = n as f32 / 60.0;
            let pose: Vec<f32> =
                (0..3 * j).map(|i| 0.6 * (3.0 * t + i as f32 * 0.7).sin()).collect();
            let transl = [0.3 * (2.0 * t).sin(), 0.0, 0.5 * t];
            a.step(&pose, &transl).unwrap();
            b.step(&pose, &transl).unwrap();
            for (x, y) in a.dynamic_offsets().iter().zip(b.dynamic_offsets()) {
                worst = worst.max((x - y).abs());
                largest = largest.max(x.abs());
            }
        }
        println!(
            "{} demo z8, {frames} frames: bf16 vs f32 dynamic offsets max {:.2} um (largest offset {:.2} mm)",
            kernels.isa(),
            worst * 1e6,
            largest * 1e3
        );
        assert!(largest > 1e-3, "the motion must produce offsets");
        assert!((worst as f64) <= BF16_DEMO_BOUND_M, "bf16 demo {worst:.3e} m");
    }
}

/// Largest `|y - y_ref|` and largest `|y_ref|`.
fn max_difference_and_scale(y: &[f32], y_ref: &[f32]) -> (f32, f32) {
    let scale = y_ref.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let err = y.iter().zip(y_ref).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
    (err, scale)
}
