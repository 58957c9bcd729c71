//! The SMPL kernels (`Kernels::lbs`, `Kernels::vertex_normals`) at every SIMD level this host
//! runs against the scalar references, over odd vertex counts (around the lane counts 4, 8, 16),
//! any number of influences per vertex (0 to 11, so every stored weight must count), joint
//! counts of 1, 3, 24 (SMPL) and 55 (SMPL-X), degenerate and isolated geometry, and the demo body.
//!
//! Tolerances (justified):
//! - LBS: each output is a sum of `n = 4 k + 4` products (k influences, the blended 3x4 row
//!   times `[p; 1]`, plus the translation) evaluated in a different order, partly with fused
//!   multiply-adds. Any evaluation order of such a sum is within `(n + 1) u sum|terms|` of the
//!   exact value (`u = 2^-24`, recursive summation bound), so the two sides differ by at most
//!   `(n + 1) eps sum|terms|` (`eps = 2^-23`). Rigorous, cannot flake; a wrong joint, weight or
//!   lane is far outside it.
//! - Normals: every level performs the same IEEE operations in the same order (no fused
//!   multiply-add, correctly rounded sqrt and division), so results must be bit-identical.

use dsnet::kernels::{scalar, Csr, Isa, Kernels};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Deterministic xorshift generator.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    /// Uniform in `[-scale, scale)`.
    fn signed(&mut self, scale: f32) -> f32 {
        ((self.next() >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// The SIMD levels this host runs (printed, so the log says which ran and which were skipped).
fn simd_levels() -> Vec<Kernels> {
    let mut out = Vec::new();
    for isa in [Isa::Avx2, Isa::Avx512, Isa::Neon] {
        if isa.is_available() {
            out.push(Kernels::for_isa(isa).unwrap());
            eprintln!("kernels_body: testing level {isa}");
        } else {
            eprintln!("kernels_body: level {isa} not available on this host: skipped");
        }
    }
    out
}

/// Vertex counts around every lane count plus a few larger ones.
const ODD: [usize; 18] = [0, 1, 2, 3, 4, 5, 7, 8, 9, 15, 16, 17, 31, 32, 33, 37, 207, 1001];

/// A random skinning matrix `[v, j]`: per vertex 0 to `max_k` distinct joints, random weights
/// (not normalized: the kernel must not assume a partition of unity).
fn skinning(rng: &mut Rng, v: usize, j: usize, max_k: usize) -> Csr {
    let mut indptr = vec![0u32];
    let (mut indices, mut values) = (Vec::new(), Vec::new());
    for _ in 0..v {
        let k = rng.below(max_k.min(j) + 1);
        let mut joints: Vec<u32> = Vec::new();
        while joints.len() < k {
            let c = rng.below(j) as u32;
            if !joints.contains(&c) {
                joints.push(c);
            }
        }
        joints.sort_unstable();
        for c in joints {
            indices.push(c);
            values.push(rng.signed(1.0));
        }
        indptr.push(indices.len() as u32);
    }
    Csr { rows: v, cols: j, indptr, indices, values }
}

/// Checks LBS of `k` against the scalar reference with the bound in the module docs.
fn check_lbs(k: &Kernels, s: &Csr, transforms: &[f32], rest: &[f32], transl: [f32; 3]) {
    let mut want = vec![0.0f32; rest.len()];
    let mut got = vec![f32::NAN; rest.len()];
    scalar::lbs(s, transforms, rest, transl, &mut want);
    k.lbs(s, transforms, rest, transl, &mut got);
    for v in 0..s.rows {
        let (joints, weights) = s.row(v);
        let p = &rest[3 * v..3 * v + 3];
        let n = 4 * joints.len() + 4;
        for i in 0..3 {
            let mut terms = transl[i].abs();
            for (&j, &w) in joints.iter().zip(weights) {
                let a = &transforms[12 * j as usize + 4 * i..12 * j as usize + 4 * i + 4];
                terms += w.abs()
                    * (a[0].abs() * p[0].abs()
                        + a[1].abs() * p[1].abs()
                        + a[2].abs() * p[2].abs()
                        + a[3].abs());
            }
            let tol = (n as f32 + 1.0) * f32::EPSILON * terms + f32::MIN_POSITIVE;
            let (g, w) = (got[3 * v + i], want[3 * v + i]);
            let err = (g - w).abs();
            assert!(
                err <= tol,
                "{} lbs V={} J={} vertex {v} row {i}: {g} vs {w} (err {err:e} > tol {tol:e})",
                k.isa(),
                s.rows,
                s.cols
            );
        }
    }
}

#[test]
fn lbs_matches_scalar_on_odd_sizes_and_influence_counts() {
    let levels = simd_levels();
    let mut rng = Rng(0x05EE_D1B5);
    for &j in &[1usize, 3, 24, 55] {
        for &v in &ODD {
            for &max_k in &[1usize, 4, 11] {
                let s = skinning(&mut rng, v, j, max_k);
                let transforms: Vec<f32> = (0..12 * j).map(|_| rng.signed(1.5)).collect();
                let rest: Vec<f32> = (0..3 * v).map(|_| rng.signed(1.0)).collect();
                let transl = [rng.signed(3.0), rng.signed(3.0), rng.signed(3.0)];
                for k in &levels {
                    check_lbs(k, &s, &transforms, &rest, transl);
                }
            }
        }
    }
}

#[test]
fn lbs_matches_scalar_on_the_demo_body() {
    let body = dsnet::demo::body::demo_body();
    let mut rng = Rng(77);
    let j = body.num_joints();
    // Rotation-like 3x4 blocks (entries within [-1, 1], translations of decimetres).
    let transforms: Vec<f32> =
        (0..12 * j).map(|i| if i % 4 == 3 { rng.signed(0.3) } else { rng.signed(1.0) }).collect();
    for k in &simd_levels() {
        check_lbs(k, &body.skinning, &transforms, &body.template, [0.1, -0.2, 1.5]);
    }
}

/// A random mesh on `v` vertices with `f` triangles, including degenerate ones (repeated
/// corners), and vertices in no triangle (indices drawn from the first `v - v / 4` only).
fn mesh(rng: &mut Rng, v: usize, f: usize) -> (Vec<f32>, Vec<[u32; 3]>) {
    let pos: Vec<f32> = (0..3 * v).map(|_| rng.signed(2.0)).collect();
    let used = (v - v / 4).max(1);
    let tris = (0..if v == 0 { 0 } else { f })
        .map(|t| {
            let a = rng.below(used) as u32;
            let b = if t % 17 == 5 { a } else { rng.below(used) as u32 };
            [a, b, rng.below(used) as u32]
        })
        .collect();
    (pos, tris)
}

fn check_normals(k: &Kernels, pos: &[f32], tris: &[[u32; 3]]) {
    let mut want = vec![0.0f32; pos.len()];
    let mut got = vec![f32::NAN; pos.len()];
    scalar::vertex_normals(pos, tris, &mut want);
    k.vertex_normals(pos, tris, &mut got);
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        assert_eq!(
            g.to_bits(),
            w.to_bits(),
            "{} normals V={} F={}: [{i}] {g} vs {w}",
            k.isa(),
            pos.len() / 3,
            tris.len()
        );
    }
}

#[test]
fn normals_are_bit_identical_to_scalar() {
    let levels = simd_levels();
    let mut rng = Rng(0xA11CE);
    for &v in &ODD {
        for &f in &[0usize, 1, 3, 7, 16, 17, 33, 2 * v + 1] {
            let (pos, tris) = mesh(&mut rng, v, f);
            for k in &levels {
                check_normals(k, &pos, &tris);
            }
        }
    }
    // Cancelling normals (a triangle and its reverse) and huge coordinates whose squared
    // length overflows to infinity: both give zero normals, on every level.
    let pos = vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 3e19, 0.0, 0.0, 0.0, 3e19, 0.0];
    let tris = vec![[0, 1, 2], [0, 2, 1], [0, 3, 4]];
    let mut n = vec![0.0f32; pos.len()];
    scalar::vertex_normals(&pos, &tris, &mut n);
    assert!(n.iter().all(|x| *x == 0.0), "{n:?}");
    for k in &levels {
        check_normals(k, &pos, &tris);
    }
    let body = dsnet::demo::body::demo_body();
    for k in &levels {
        check_normals(k, &body.template, &body.triangles);
    }
}

/// A kernel call expected to panic.
type Case<'a> = Box<dyn Fn() + 'a>;

#[test]
fn bad_inputs_panic_on_every_level() {
    let mut levels = simd_levels();
    levels.insert(0, Kernels::scalar());
    let good =
        Csr { rows: 2, cols: 2, indptr: vec![0, 1, 2], indices: vec![0, 1], values: vec![1.0; 2] };
    let bad_joint =
        Csr { rows: 2, cols: 2, indptr: vec![0, 1, 2], indices: vec![0, 7], values: vec![1.0; 2] };
    let short_indptr =
        Csr { rows: 2, cols: 2, indptr: vec![0, 1], indices: vec![0], values: vec![1.0] };
    for k in &levels {
        let t = [0.0f32; 24];
        let cases: Vec<(&str, Case)> = vec![
            ("lbs out", Box::new(|| k.lbs(&good, &t, &[0.0; 6], [0.0; 3], &mut [0.0; 5]))),
            ("lbs rest", Box::new(|| k.lbs(&good, &t, &[0.0; 3], [0.0; 3], &mut [0.0; 3]))),
            (
                "lbs transforms",
                Box::new(|| k.lbs(&good, &t[..23], &[0.0; 6], [0.0; 3], &mut [0.0; 6])),
            ),
            ("lbs joint", Box::new(|| k.lbs(&bad_joint, &t, &[0.0; 6], [0.0; 3], &mut [0.0; 6]))),
            (
                "lbs indptr",
                Box::new(|| k.lbs(&short_indptr, &t, &[0.0; 6], [0.0; 3], &mut [0.0; 6])),
            ),
            ("normals len", Box::new(|| k.vertex_normals(&[0.0; 6], &[[0, 1, 1]], &mut [0.0; 3]))),
            (
                "normals index",
                Box::new(|| k.vertex_normals(&[0.0; 6], &[[0, 1, 2]], &mut [0.0; 6])),
            ),
        ];
        for (what, f) in cases {
            let r = catch_unwind(AssertUnwindSafe(f));
            assert!(r.is_err(), "{} {what}: accepted", k.isa());
        }
    }
}
