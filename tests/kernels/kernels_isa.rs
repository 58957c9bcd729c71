//! Every SIMD level the host supports against the scalar reference kernels, over odd sizes
//! (empty, one, around the lane counts 4/8/16, 37, 204, 207, 1001) and the real stage shapes,
//! for every weight dtype; the vector sigmoid/tanh approximations against f64 libm over a dense
//! grid; level selection (`Kernels::for_isa`, `DSNET_ISA`).
//!
//! Tolerance of the linear kernels (justified): both sides compute the same f32 sums (16-bit
//! weights widen to f32 exactly) in different orders, some with fused multiply-adds. Recursive
//! summation of n products in any order is within `n u sum|terms|` of the exact sum
//! (`u = 2^-24`), so the two results differ by at most `2 (n + 1) u sum|terms|`, i.e.
//! `(n + 1) f32::EPSILON sum|terms|`. This bound is rigorous (cannot flake) and a wrong index,
//! stride or tail is far outside it.

use dsnet::kernels::{scalar, Csr, Isa, Kernels, Weights};
use dsnet::Error;
use half::{bf16, f16};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Deterministic xorshift values in `[-scale, scale)`.
fn pseudo(seed: u64, n: usize, scale: f32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
        })
        .collect()
}

/// The SIMD levels this host runs (printed, so the log says which ran and which were skipped).
fn simd_levels() -> Vec<Kernels> {
    let mut out = Vec::new();
    for isa in [Isa::Avx2, Isa::Avx512, Isa::Neon] {
        if isa.is_available() {
            out.push(Kernels::for_isa(isa).unwrap());
            eprintln!("kernels_isa: testing level {isa}");
        } else {
            eprintln!("kernels_isa: level {isa} not available on this host: skipped");
        }
    }
    out
}

/// Sizes around every lane count (4, 8, 16) plus the ones the stages use.
const ODD: [usize; 22] =
    [0, 1, 2, 3, 4, 5, 7, 8, 9, 15, 16, 17, 31, 32, 33, 37, 63, 64, 65, 204, 207, 1001];

fn all_dtypes(v: &[f32]) -> [Weights; 3] {
    [
        Weights::F32(v.to_vec()),
        Weights::F16(v.iter().map(|&x| f16::from_f32(x)).collect()),
        Weights::Bf16(v.iter().map(|&x| bf16::from_f32(x)).collect()),
    ]
}

/// Checks `got` against `want` elementwise with the summation bound `(n + 1) eps scale[i]`.
fn assert_close(what: &str, got: &[f32], want: &[f32], n: usize, scale: &[f32]) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for i in 0..got.len() {
        let tol = (n as f32 + 1.0) * f32::EPSILON * scale[i] + f32::MIN_POSITIVE;
        let err = (got[i] - want[i]).abs();
        assert!(err <= tol, "{what}: [{i}] {} vs {} (err {err:e} > tol {tol:e})", got[i], want[i]);
    }
}

#[test]
fn gemv_matches_scalar() {
    let levels = simd_levels();
    let mut shapes: Vec<(usize, usize)> = Vec::new();
    for &r in &[0usize, 1, 3, 4, 5, 9, 17] {
        for &c in &ODD {
            shapes.push((r, c));
        }
    }
    // LSTM gates (4H x inputs, 4H x H), GRU gates, the slides' dense layers.
    shapes.extend([(64, 204), (64, 16), (48, 204), (48, 16), (512, 64), (60, 128), (100, 60)]);
    for (seed, &(rows, cols)) in shapes.iter().enumerate() {
        let w32 = pseudo(seed as u64, rows * cols, 1.0);
        let x = pseudo(seed as u64 + 1000, cols, 2.0);
        for w in all_dtypes(&w32) {
            let wf = w.to_f32_vec();
            let scale: Vec<f32> = (0..rows)
                .map(|r| (0..cols).map(|c| (wf[r * cols + c] * x[c]).abs()).sum())
                .collect();
            let mut want = vec![0.0; rows];
            scalar::gemv(&w, rows, cols, &x, &mut want);
            for k in &levels {
                let mut got = vec![f32::NAN; rows];
                k.gemv(&w, rows, cols, &x, &mut got);
                let what = format!("gemv {} {} [{rows}, {cols}]", k.isa(), w.dtype_name());
                assert_close(&what, &got, &want, cols, &scale);
            }
        }
    }
}

#[test]
fn vecmat_acc_matches_scalar() {
    let levels = simd_levels();
    let mut shapes: Vec<(usize, usize)> = Vec::new();
    for &r in &[0usize, 1, 3, 4, 5, 7, 8, 9, 13, 17] {
        for &c in &ODD {
            shapes.push((r, c));
        }
    }
    // Pose blend shapes (207 x 3V), shape blend shapes (10 and 300 betas), at V = 6890.
    shapes.extend([(207, 20670), (10, 20670), (300, 20670)]);
    for (seed, &(rows, cols)) in shapes.iter().enumerate() {
        let w32 = pseudo(seed as u64 + 7, rows * cols, 0.05);
        let mut x = pseudo(seed as u64 + 77, rows, 1.0);
        // Zero coefficients are skipped (as at the rest pose); exercise the grouping around them.
        for (i, v) in x.iter_mut().enumerate() {
            if i % 5 == 2 {
                *v = 0.0;
            }
        }
        let y0 = pseudo(seed as u64 + 777, cols, 1.0);
        for w in all_dtypes(&w32) {
            let wf = w.to_f32_vec();
            let mut scale: Vec<f32> = y0.iter().map(|v| v.abs()).collect();
            for (r, &xr) in x.iter().enumerate() {
                for (c, s) in scale.iter_mut().enumerate() {
                    *s += (xr * wf[r * cols + c]).abs();
                }
            }
            let mut want = y0.clone();
            scalar::vecmat_acc(&w, rows, cols, 0, &x, &mut want);
            for k in &levels {
                let mut got = y0.clone();
                k.vecmat_acc(&w, rows, cols, &x, &mut got);
                let what = format!("vecmat_acc {} {} [{rows}, {cols}]", k.isa(), w.dtype_name());
                assert_close(&what, &got, &want, rows + 1, &scale);
            }
        }
    }
}

/// A column range of the product (a single character's pose blend shapes split over threads)
/// has the bits of the whole product's columns, on every level and storage, for ranges that
/// start and end anywhere (unaligned starts, widths shorter than a vector, tails).
#[test]
fn vecmat_acc_columns_equal_the_whole_product_bit_for_bit() {
    let mut levels = simd_levels();
    levels.push(Kernels::scalar());
    let (rows, cols) = (23, 301);
    let w32 = pseudo(5, rows * cols, 0.05);
    let mut x = pseudo(55, rows, 1.0);
    x[4] = 0.0;
    let y0 = pseudo(555, cols, 1.0);
    let mut storages: Vec<Weights> = all_dtypes(&w32).into();
    let int8 = Weights::F32(w32.clone()).to_storage_2d(dsnet::kernels::WeightStorage::Int8, cols);
    storages.push(int8.unwrap());
    for w in &storages {
        for k in &levels {
            let mut whole = y0.clone();
            k.vecmat_acc(w, rows, cols, &x, &mut whole);
            for cuts in [
                &[0usize, 301][..],
                &[0, 1, 2, 3, 301],
                &[0, 16, 17, 100, 257, 301],
                &[0, 7, 300, 301],
            ] {
                let mut parts = y0.clone();
                for c in cuts.windows(2) {
                    k.vecmat_acc_columns(w, rows, cols, c[0], &x, &mut parts[c[0]..c[1]]);
                }
                let what = format!("{} {} cuts {cuts:?}", k.isa(), w.dtype_name());
                assert!(
                    parts.iter().zip(&whole).all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{what}"
                );
            }
        }
    }
}

/// A deterministic sparse matrix: about `per_row` entries a row, some rows empty, columns
/// ascending.
fn sparse(seed: u64, rows: usize, cols: usize, per_row: usize) -> Csr {
    let r = pseudo(seed, rows * (per_row + 1) + 1, 1.0);
    let mut indptr = vec![0u32];
    let (mut indices, mut values) = (Vec::new(), Vec::new());
    let mut t = 0;
    for row in 0..rows {
        if cols > 0 && row % 7 != 3 {
            let mut cs: Vec<u32> = (0..per_row)
                .map(|j| ((r[(t + j) % r.len()].abs() * cols as f32) as usize).min(cols - 1) as u32)
                .collect();
            cs.sort_unstable();
            cs.dedup();
            for c in cs {
                indices.push(c);
                values.push(r[(t + c as usize) % r.len()]);
            }
        }
        t += per_row;
        indptr.push(indices.len() as u32);
    }
    Csr { rows, cols, indptr, indices, values }
}

#[test]
fn csr_matmat_matches_scalar() {
    let levels = simd_levels();
    let mut cases: Vec<(usize, usize, usize, usize)> = Vec::new(); // rows, cols, per_row, channels
    for &ch in &ODD {
        cases.push((23, 19, 5, ch));
    }
    cases.extend([(0, 5, 3, 16), (5, 0, 3, 16), (1, 1, 1, 1)]);
    // Chebyshev operators (about 7 entries a row) at 6890 and 1723 vertices, 16 and 32 channels;
    // the joint regressor (24 x 6890, dense-ish rows) on xyz.
    cases.extend([
        (6890, 6890, 7, 16),
        (1723, 1723, 7, 16),
        (1723, 1723, 7, 32),
        (24, 6890, 40, 3),
    ]);
    for (seed, &(rows, cols, per_row, ch)) in cases.iter().enumerate() {
        let s = sparse(seed as u64 + 3, rows, cols, per_row);
        let x = pseudo(seed as u64 + 33, cols * ch, 1.0);
        let mut scale = vec![0.0f32; rows * ch];
        for r in 0..rows {
            let (cs, vs) = s.row(r);
            for (&c, &v) in cs.iter().zip(vs) {
                for j in 0..ch {
                    scale[r * ch + j] += (v * x[c as usize * ch + j]).abs();
                }
            }
        }
        let mut want = vec![0.0; rows * ch];
        scalar::csr_matmat(&s, &x, ch, &mut want);
        for k in &levels {
            let mut got = vec![f32::NAN; rows * ch];
            k.csr_matmat(&s, &x, ch, &mut got);
            let what = format!("csr_matmat {} [{rows}, {cols}] x {ch}", k.isa());
            assert_close(&what, &got, &want, per_row, &scale);
        }
    }
}

#[test]
fn matmul_acc_matches_scalar() {
    let levels = simd_levels();
    let mut cases: Vec<(usize, usize, usize)> = Vec::new();
    for &m in &ODD[..19] {
        for &(n, k) in &[(0usize, 3usize), (1, 1), (3, 5), (5, 16), (9, 0), (7, 37)] {
            cases.push((n, k, m));
        }
    }
    // Chebyshev dense products: 16 -> 16, 32 -> 32, 16 -> 3 (last layer), at 6890/1723 vertices.
    cases.extend([(6890, 16, 16), (1723, 16, 16), (1723, 32, 32), (6890, 16, 3), (431, 64, 32)]);
    for (seed, &(n, k, m)) in cases.iter().enumerate() {
        let x = pseudo(seed as u64 + 11, n * k, 1.0);
        let w = pseudo(seed as u64 + 111, k * m, 0.5);
        let y0 = pseudo(seed as u64 + 1111, n * m, 1.0);
        let mut scale: Vec<f32> = y0.iter().map(|v| v.abs()).collect();
        for i in 0..n {
            for p in 0..k {
                for j in 0..m {
                    scale[i * m + j] += (x[i * k + p] * w[p * m + j]).abs();
                }
            }
        }
        let mut want = y0.clone();
        scalar::matmul_acc(&x, n, k, &w, m, &mut want);
        for kern in &levels {
            let mut got = y0.clone();
            kern.matmul_acc(&x, n, k, &w, m, &mut got);
            let what = format!("matmul_acc {} [{n}, {k}] x [{k}, {m}]", kern.isa());
            assert_close(&what, &got, &want, k + 1, &scale);
        }
    }
}

/// Documented bound (docs/KERNELS.md) of the vector sigmoid and tanh, absolute, vs f64 libm.
const ACTIVATION_ABS_BOUND: f64 = 1.5e-7;

/// Recurrent cells: SIMD (vector sigmoid/tanh) against scalar (libm). Each activation is within
/// `ACTIVATION_ABS_BOUND` (measured below); `c' = f c + i g` then differs by at most
/// `(|c| + 2) bound` plus a few f32 roundings of `|c'|`, and `h' = o tanh(c')` by about
/// `2 bound + |c' - c'_ref|`; `4 * (2 + |c|) * bound + 4 eps (1 + |c'|)` covers both with margin.
#[test]
fn recurrent_cells_match_scalar() {
    let levels = simd_levels();
    let b = ACTIVATION_ABS_BOUND as f32;
    for (seed, &hidden) in ODD.iter().chain(&[128usize]).enumerate() {
        let seed = seed as u64 * 10;
        // Pre-activations over [-12, 12]: both saturated and linear regions.
        let (gx, gh, bias) = (
            pseudo(seed, 4 * hidden, 6.0),
            pseudo(seed + 1, 4 * hidden, 5.0),
            pseudo(seed + 2, 4 * hidden, 1.0),
        );
        let (c0, h0) = (pseudo(seed + 3, hidden, 3.0), pseudo(seed + 4, hidden, 1.0));
        let (mut cw, mut hw) = (c0.clone(), h0.clone());
        scalar::lstm_cell(&gx, &gh, &bias, &mut cw, &mut hw);
        for k in &levels {
            let (mut c, mut h) = (c0.clone(), h0.clone());
            k.lstm_cell(&gx, &gh, &bias, &mut c, &mut h);
            for j in 0..hidden {
                let tol = 4.0 * (2.0 + c0[j].abs()) * b + 4.0 * f32::EPSILON * (1.0 + cw[j].abs());
                assert!((c[j] - cw[j]).abs() <= tol, "lstm {} H={hidden} c[{j}]", k.isa());
                assert!((h[j] - hw[j]).abs() <= tol, "lstm {} H={hidden} h[{j}]", k.isa());
            }
        }
        let (gx, gh) = (pseudo(seed + 5, 3 * hidden, 6.0), pseudo(seed + 6, 3 * hidden, 5.0));
        let (bi, bh) = (pseudo(seed + 7, 3 * hidden, 1.0), pseudo(seed + 8, 3 * hidden, 1.0));
        let mut hw = h0.clone();
        scalar::gru_cell(&gx, &gh, &bi, &bh, &mut hw);
        for k in &levels {
            let mut h = h0.clone();
            k.gru_cell(&gx, &gh, &bi, &bh, &mut h);
            for j in 0..hidden {
                // r error scaled by |gh_n + b_hn| (< 7) inside tanh, z error by |h - n| (< 2).
                let tol = 12.0 * b + 4.0 * f32::EPSILON;
                assert!(
                    (h[j] - hw[j]).abs() <= tol,
                    "gru {} H={hidden} h[{j}]: {} vs {}",
                    k.isa(),
                    h[j],
                    hw[j]
                );
            }
        }
    }
}

/// Max absolute and relative error of `f` (in place) against `reference` on `xs`.
fn measure(
    f: impl Fn(&mut [f32]),
    reference: fn(f64) -> f64,
    xs: &[f32],
    lo: f32,
    hi: f32,
) -> (f64, f64, f32) {
    let mut buf = xs.to_vec();
    f(&mut buf);
    let (mut abs_err, mut rel_err, mut worst_x) = (0.0f64, 0.0f64, 0.0f32);
    for (&x, &y) in xs.iter().zip(&buf) {
        assert!(!y.is_nan() && (lo..=hi).contains(&y), "f({x}) = {y} out of [{lo}, {hi}]");
        let want = reference(x as f64);
        let e = (y as f64 - want).abs();
        if e > abs_err {
            abs_err = e;
            worst_x = x;
        }
        if want.abs() > 1e-30 {
            rel_err = rel_err.max(e / want.abs());
        }
    }
    (abs_err, rel_err, worst_x)
}

/// The grid: 1e7 evenly spaced points over [-20, 20] (in 40 chunks, to bound memory) plus
/// extremes; returns the max errors over all chunks.
/// A level's in-place activation.
type Apply = fn(&Kernels, &mut [f32]);

fn sweep(k: &Kernels, which: &str) -> (f64, f64, f32) {
    let f64_sigmoid: fn(f64) -> f64 = |x| 1.0 / (1.0 + (-x).exp());
    let (f, reference, lo): (Apply, fn(f64) -> f64, f32) = match which {
        "sigmoid" => (|k, v| k.sigmoid(v), f64_sigmoid, 0.0),
        _ => (|k, v| k.tanh(v), f64::tanh, -1.0),
    };
    let extremes = [
        0.0f32,
        -0.0,
        1e-30,
        -1e-30,
        1e-40,
        -1e-40,
        0.625,
        -0.625,
        0.624_999_94,
        9.0,
        10.0,
        11.0,
        30.0,
        87.0,
        -87.0,
        88.5,
        -88.5,
        89.0,
        -89.0,
        100.0,
        -100.0,
        1e30,
        -1e30,
        f32::MAX,
        f32::MIN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::MIN_POSITIVE,
        -f32::MIN_POSITIVE,
    ];
    let mut worst = measure(|v| f(k, v), reference, &extremes, lo, 1.0);
    let (points, chunks) = (10_000_000usize, 40usize);
    let per = points / chunks;
    for ch in 0..chunks {
        let xs: Vec<f32> = (0..per)
            .map(|i| (-20.0 + 40.0 * (ch * per + i) as f64 / (points - 1) as f64) as f32)
            .collect();
        let m = measure(|v| f(k, v), reference, &xs, lo, 1.0);
        if m.0 > worst.0 {
            worst.0 = m.0;
            worst.2 = m.2;
        }
        worst.1 = worst.1.max(m.1);
    }
    worst
}

#[test]
fn activation_approximations_error_is_measured_and_bounded() {
    let mut levels = simd_levels();
    levels.insert(0, Kernels::scalar());
    for k in &levels {
        for which in ["sigmoid", "tanh"] {
            let (abs_err, rel_err, at) = sweep(k, which);
            eprintln!(
                "kernels_isa: {} {which}: max abs error {abs_err:.3e} (at x = {at}), max rel error {rel_err:.3e} \
                 over 1e7 points in [-20, 20] + extremes",
                k.isa()
            );
            assert!(abs_err <= ACTIVATION_ABS_BOUND, "{} {which}: {abs_err:e}", k.isa());
            // Relative: a few ulp (tanh keeps relative accuracy near 0 thanks to the polynomial).
            assert!(rel_err <= 5e-7, "{} {which}: relative {rel_err:e}", k.isa());
        }
    }
}

/// Every one of the 65536 f16 and bf16 bit patterns (subnormals, infinities, NaNs, signed zeros)
/// widens exactly like `half`'s conversion, on every level and in every lane position: `y = 1 w`.
#[test]
fn f16_and_bf16_widening_is_exact_for_every_bit_pattern() {
    let mut levels = simd_levels();
    levels.insert(0, Kernels::scalar());
    // 65536 + 5 columns so the masked tail sees patterns too.
    let bits: Vec<u16> = (0..=u16::MAX).chain(0x7bff..0x7c04).collect();
    let n = bits.len();
    let weights = [
        Weights::F16(bits.iter().map(|&b| f16::from_bits(b)).collect()),
        Weights::Bf16(bits.iter().map(|&b| bf16::from_bits(b)).collect()),
    ];
    for w in &weights {
        let want = w.to_f32_vec();
        for k in &levels {
            let mut got = vec![0.0f32; n];
            k.vecmat_acc(w, 1, n, &[1.0], &mut got);
            for i in 0..n {
                let ok = (got[i].is_nan() && want[i].is_nan()) || got[i] == want[i];
                assert!(
                    ok,
                    "{} {} bits {:#06x}: {} vs {}",
                    k.isa(),
                    w.dtype_name(),
                    bits[i],
                    got[i],
                    want[i]
                );
            }
        }
    }
}

/// A call expected to panic.
type Case<'a> = Box<dyn Fn() + 'a>;

#[test]
fn bad_lengths_panic_on_every_level() {
    let mut levels = simd_levels();
    levels.insert(0, Kernels::scalar());
    for k in &levels {
        let w = Weights::F32(vec![0.0; 6]);
        let cases: Vec<(&str, Case)> = vec![
            ("gemv x", Box::new(|| k.gemv(&w, 2, 3, &[0.0; 2], &mut [0.0; 2]))),
            ("gemv shape", Box::new(|| k.gemv(&w, 3, 3, &[0.0; 3], &mut [0.0; 3]))),
            // rows * cols overflows usize: must be refused, not wrapped.
            ("gemv overflow", Box::new(|| k.gemv(&w, usize::MAX / 2 + 1, 2, &[0.0; 2], &mut []))),
            ("vecmat y", Box::new(|| k.vecmat_acc(&w, 2, 3, &[0.0; 2], &mut [0.0; 4]))),
            ("matmul w", Box::new(|| k.matmul_acc(&[0.0; 4], 2, 2, &[0.0; 3], 2, &mut [0.0; 4]))),
            (
                "lstm c",
                Box::new(|| {
                    k.lstm_cell(&[0.0; 8], &[0.0; 8], &[0.0; 8], &mut [0.0; 1], &mut [0.0; 2])
                }),
            ),
            (
                "gru bias",
                Box::new(|| k.gru_cell(&[0.0; 6], &[0.0; 6], &[0.0; 5], &[0.0; 6], &mut [0.0; 2])),
            ),
        ];
        for (what, f) in cases {
            let r = catch_unwind(AssertUnwindSafe(f));
            assert!(r.is_err(), "{} {what}: accepted", k.isa());
        }
        // A sparse index past the columns must panic (checked slicing), never read out of bounds.
        let bad = Csr { rows: 1, cols: 2, indptr: vec![0, 1], indices: vec![5], values: vec![1.0] };
        let r =
            catch_unwind(AssertUnwindSafe(|| k.csr_matmat(&bad, &[0.0; 32], 16, &mut [0.0; 16])));
        assert!(r.is_err(), "{} csr index out of range accepted", k.isa());
    }
}

#[test]
fn level_selection_and_names() {
    for isa in Isa::ALL {
        assert_eq!(Isa::from_name(isa.name()).unwrap(), isa);
        assert_eq!(Isa::from_name(&format!(" {} ", isa.name().to_uppercase())).unwrap(), isa);
        match Kernels::for_isa(isa) {
            Ok(k) => assert!(isa.is_available() && k.isa() == isa),
            Err(Error::Unsupported(m)) => {
                assert!(!isa.is_available() && m.contains(isa.name()), "{m}");
                eprintln!("kernels_isa: for_isa({isa}) -> {m}");
            }
            Err(e) => panic!("unexpected error {e}"),
        }
    }
    assert!(matches!(Isa::from_name("sse9"), Err(Error::Unsupported(m)) if m.contains("sse9")));
    assert!(Isa::Scalar.is_available());
    assert!(Isa::best().is_available());
    assert_eq!(Kernels::detect().isa(), Isa::best());
    assert_eq!(Kernels::scalar().isa(), Isa::Scalar);
    assert_eq!(Kernels::select(Some(Isa::Scalar)).unwrap(), Kernels::scalar());
    #[cfg(target_arch = "x86_64")]
    assert!(
        matches!(Kernels::for_isa(Isa::Neon), Err(Error::Unsupported(m)) if m.contains("neon"))
    );
    #[cfg(target_arch = "aarch64")]
    assert!(Kernels::for_isa(Isa::Avx2).is_err());
    // DSNET_ISA values, parsed without touching the process environment.
    assert_eq!(Kernels::from_setting(None).unwrap(), Kernels::detect());
    assert_eq!(Kernels::from_setting(Some("  ")).unwrap(), Kernels::detect());
    assert_eq!(Kernels::from_setting(Some("Scalar")).unwrap(), Kernels::scalar());
    match Kernels::from_setting(Some("fast")) {
        Err(Error::Unsupported(m)) => {
            assert!(m.contains("DSNET_ISA=fast") && m.contains("avx512"), "{m}")
        }
        other => panic!("{other:?}"),
    }
    for isa in Isa::ALL {
        assert_eq!(Kernels::from_setting(Some(isa.name())).is_ok(), isa.is_available());
    }
}

/// `DSNET_ISA` through the real environment: the test re-runs itself in a child process with the
/// variable set (so no thread of this process ever sees a changing environment).
#[test]
fn dsnet_isa_environment_variable() {
    if let Ok(expect) = std::env::var("DSNET_KERNELS_TEST_CHILD") {
        let (env, sel) = (Kernels::from_env(), Kernels::select(None));
        match expect.as_str() {
            "err" => assert!(matches!(
                (env, sel),
                (Err(Error::Unsupported(_)), Err(Error::Unsupported(_)))
            )),
            name => {
                assert_eq!(env.unwrap().isa().name(), name);
                assert_eq!(sel.unwrap().isa().name(), name);
                // An explicit request wins over the environment.
                assert_eq!(Kernels::select(Some(Isa::Scalar)).unwrap(), Kernels::scalar());
            }
        }
        return;
    }
    let exe = std::env::current_exe().unwrap();
    let child = || {
        let mut c = std::process::Command::new(&exe);
        c.args(["--exact", &test_name("dsnet_isa_environment_variable"), "--test-threads=1"]);
        c
    };
    // Probe: can this process re-run its own binary? Not under user-mode emulation without
    // binfmt (qemu-aarch64 on x86); say so instead of failing for a reason unrelated to the code.
    let probe = child().arg("--list").output();
    let listed = probe.as_ref().is_ok_and(|o| {
        o.status.success()
            && String::from_utf8_lossy(&o.stdout)
                .contains(&format!("{}: test", test_name("dsnet_isa_environment_variable")))
    });
    // Natively (no emulation) re-running must work: a failed probe there is a real failure.
    assert!(listed || !cfg!(target_arch = "x86_64"), "cannot re-run the test binary: {probe:?}");
    if !listed {
        eprintln!("kernels_isa: cannot re-run the test binary ({probe:?}): DSNET_ISA child checks skipped");
        return;
    }
    let avx2 = if Isa::Avx2.is_available() { "avx2" } else { "err" };
    let neon = if Isa::Neon.is_available() { "neon" } else { "err" };
    for (value, expect) in [
        ("bogus", "err"),
        ("scalar", "scalar"),
        (" AVX2 ", avx2),
        ("neon", neon),
        ("", Isa::best().name()),
    ] {
        let out = child()
            .env("DSNET_ISA", value)
            .env("DSNET_KERNELS_TEST_CHILD", expect)
            .output()
            .expect("re-running the test binary");
        assert!(
            out.status.success(),
            "DSNET_ISA={value:?} expected {expect}: {}",
            String::from_utf8_lossy(&out.stdout)
        );
    }
}

/// The harness name of test function `f` of this module (`kernels_isa::f` in the grouped
/// binary), for re-running one test of this binary in a child process.
fn test_name(f: &str) -> String {
    match module_path!().split_once("::") {
        Some((_, module)) => format!("{module}::{f}"),
        None => f.to_string(),
    }
}
