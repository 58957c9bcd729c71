//! AVX-512 (F + BW + VL) fused Chebyshev kernels, plus the AVX-512-only bf16 rounding,
//! coarse bf16 products and the 16 -> 3 per-vertex map.

use super::super::avx512::{add, fma, load, max, mul, splat, store, sub, zero, L, V};
use core::arch::x86_64::*;

/// `L` bf16 pairs (the bits of `v`) as (odd, even) f32 vectors.
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn widen_pairs(v: V) -> (V, V) {
    let v = _mm512_castps_si512(v);
    let hi = _mm512_and_si512(v, _mm512_set1_epi32(0xffff_0000u32 as i32));
    (_mm512_castsi512_ps(hi), _mm512_castsi512_ps(_mm512_slli_epi32::<16>(v)))
}
/// Rows per step of the f32 recurrence (1: the one-row loop).
const ROWS: usize = 4;
emulated_dense_bf16!("avx512f,avx512bw,avx512vl");
rowwise_dense_bf16_rows!("avx512f,avx512bw,avx512vl", dense_bf16_rowwise);
cheb_level!("avx512f,avx512bw,avx512vl");

/// `round_bf16` of every lane (nearest even; a NaN keeps its sign and top payload bits and
/// is made quiet), as f32 values with the low 16 bits zero.
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
pub(super) unsafe fn round_bf16_lanes(v: V) -> V {
    let b = _mm512_castps_si512(v);
    let lsb = _mm512_and_si512(_mm512_srli_epi32::<16>(b), _mm512_set1_epi32(1));
    let up = _mm512_add_epi32(_mm512_add_epi32(b, _mm512_set1_epi32(0x7fff)), lsb);
    // NaN lanes take `b | quiet bit` instead of the rounding sum.
    let nan = _mm512_cmp_ps_mask::<_CMP_UNORD_Q>(v, v);
    let up = _mm512_mask_or_epi32(up, nan, b, _mm512_set1_epi32(0x0040_0000));
    _mm512_castsi512_ps(_mm512_and_si512(up, _mm512_set1_epi32(0xffff_0000u32 as i32)))
}

/// Rows per block of `dense_bf16_rows`.
const BF16_ROWS: usize = 4;

/// `y = round_bf16(x) W` for `n` rows with `W` as bf16 pairs, emulated with f32 FMAs in
/// `dense_bf16`'s order per row (per pair the odd channel's product, then the even one's,
/// into the accumulator of the pair's parity; then the two summed): bit-identical to it,
/// but `BF16_ROWS` rows at a time (`2 BF16_ROWS` independent chains), the rows rounded by
/// vector, and the widened weights kept in registers when they fit.
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
pub(super) unsafe fn dense_bf16_rows<const CI: usize, const CO: usize>(
    x: *const f32,
    n: usize,
    w: *const u32,
    y: *mut f32,
) {
    const R: usize = BF16_ROWS;
    const MAX: usize = super::MAX_CH;
    // Widened weights (odd, even) per pair and output vector, when all fit in 16 vectors.
    let fits = CI * CO / L <= 16;
    let mut wide = [(zero(), zero()); 8];
    if fits {
        for (i, v) in wide.iter_mut().enumerate().take(CI * CO / 2 / L) {
            *v = widen_pairs(load(w.add(i * L) as *const f32));
        }
    }
    // The rounded rows, read back by broadcast loads (aligned vectors).
    let mut tb = [zero(); MAX / L * BF16_ROWS];
    let t = tb.as_mut_ptr() as *mut f32;
    let mut r = 0;
    while r + R <= n {
        for i in 0..R {
            for j in 0..CI / L {
                let v = round_bf16_lanes(load(x.add((r + i) * CI + j * L)));
                // Volatile: LLVM would otherwise forward the vector into shuffles.
                core::ptr::write_volatile(t.add(i * MAX + j * L) as *mut V, v);
            }
        }
        let mut acc = [[zero(); MAX / L]; R];
        let mut part = [[zero(); MAX / L]; R];
        macro_rules! pair {
            ($c2:expr) => {
                let c2: usize = $c2;
                if c2 < CI / 2 {
                    for i in 0..R {
                        let bo = splat(*t.add(i * MAX + 2 * c2 + 1));
                        let be = splat(*t.add(i * MAX + 2 * c2));
                        for j in 0..CO / L {
                            let (wo, we) = if fits {
                                wide[c2 * (CO / L) + j]
                            } else {
                                widen_pairs(load(w.add(c2 * CO + j * L) as *const f32))
                            };
                            if c2 % 2 == 0 {
                                acc[i][j] = fma(be, we, fma(bo, wo, acc[i][j]));
                            } else {
                                part[i][j] = fma(be, we, fma(bo, wo, part[i][j]));
                            }
                        }
                    }
                }
            };
        }
        // Unrolled by hand (constant indices keep `wide` in registers).
        pair!(0);
        pair!(1);
        pair!(2);
        pair!(3);
        pair!(4);
        pair!(5);
        pair!(6);
        pair!(7);
        pair!(8);
        pair!(9);
        pair!(10);
        pair!(11);
        pair!(12);
        pair!(13);
        pair!(14);
        pair!(15);
        for i in 0..R {
            for j in 0..CO / L {
                store(y.add((r + i) * CO + j * L), add(acc[i][j], part[i][j]));
            }
        }
        r += R;
    }
    dense_bf16_rowwise::<CI, CO>(x.add(r * CI), n - r, w, y.add(r * CO));
}

/// `y = x W + b` for `blocks` blocks of 16 vertices, `x` `[16 blocks, 16]`, `W` `[16, 3]`,
/// `y` `[16 blocks, 3]`: each block's 16x16 values are transposed in registers (channel `c`
/// of the 16 vertices in one vector), the three outputs accumulated per vertex lane in
/// channel order, and interleaved back to `[vertex, 3]`.
///
/// # Safety
/// AVX-512F/BW/VL must be available; `x` must hold `256 blocks`, `y` `48 blocks` values and
/// `w` 48.
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
pub(super) unsafe fn vertex_map_16x3(
    x: *const f32,
    blocks: usize,
    w: *const f32,
    b: [f32; 3],
    y: *mut f32,
) {
    // Output vector q, lane l holds flat value f = 16 q + l = 3 v + o: vertex v of output
    // o. First pick outputs 0 and 1 (acc0 lane v, acc1 lane 16 + v), then output 2.
    let mut first = [[0i32; 16]; 3];
    let mut second = [[0i32; 16]; 3];
    for q in 0..3 {
        for l in 0..16 {
            let f = 16 * q + l;
            let (v, o) = ((f / 3) as i32, f % 3);
            first[q][l] = if o == 1 { 16 + v } else { v };
            second[q][l] = if o == 2 { 16 + v } else { l as i32 };
        }
    }
    let load_idx = |a: &[i32; 16]| _mm512_loadu_si512(a.as_ptr() as *const _);
    let (f0, f1, f2) = (load_idx(&first[0]), load_idx(&first[1]), load_idx(&first[2]));
    let (s0, s1, s2) = (load_idx(&second[0]), load_idx(&second[1]), load_idx(&second[2]));
    for blk in 0..blocks {
        let xb = x.add(blk * 256);
        let mut r = [_mm512_setzero_ps(); 16];
        for (i, ri) in r.iter_mut().enumerate() {
            *ri = _mm512_loadu_ps(xb.add(16 * i));
        }
        // Stage 1-2: within 128-bit lanes; t2[4g + m] lane k = column 4k + m of rows
        // 4g .. 4g + 3.
        let mut t1 = [_mm512_setzero_ps(); 16];
        for i in 0..8 {
            t1[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
            t1[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
        }
        let mut t2 = [_mm512_setzero_ps(); 16];
        for g in 0..4 {
            let pd = |v: __m512| _mm512_castps_pd(v);
            let (a0, a1) = (pd(t1[4 * g]), pd(t1[4 * g + 1]));
            let (a2, a3) = (pd(t1[4 * g + 2]), pd(t1[4 * g + 3]));
            t2[4 * g] = _mm512_castpd_ps(_mm512_unpacklo_pd(a0, a2));
            t2[4 * g + 1] = _mm512_castpd_ps(_mm512_unpackhi_pd(a0, a2));
            t2[4 * g + 2] = _mm512_castpd_ps(_mm512_unpacklo_pd(a1, a3));
            t2[4 * g + 3] = _mm512_castpd_ps(_mm512_unpackhi_pd(a1, a3));
        }
        // Stage 3-4: across 128-bit lanes; col[c] = channel c of the 16 vertices.
        let mut col = [_mm512_setzero_ps(); 16];
        for m in 0..4 {
            let e01_02 = _mm512_shuffle_f32x4::<0x88>(t2[m], t2[4 + m]);
            let e01_13 = _mm512_shuffle_f32x4::<0xdd>(t2[m], t2[4 + m]);
            let e23_02 = _mm512_shuffle_f32x4::<0x88>(t2[8 + m], t2[12 + m]);
            let e23_13 = _mm512_shuffle_f32x4::<0xdd>(t2[8 + m], t2[12 + m]);
            col[m] = _mm512_shuffle_f32x4::<0x88>(e01_02, e23_02);
            col[8 + m] = _mm512_shuffle_f32x4::<0xdd>(e01_02, e23_02);
            col[4 + m] = _mm512_shuffle_f32x4::<0x88>(e01_13, e23_13);
            col[12 + m] = _mm512_shuffle_f32x4::<0xdd>(e01_13, e23_13);
        }
        let mut acc = [_mm512_set1_ps(b[0]), _mm512_set1_ps(b[1]), _mm512_set1_ps(b[2])];
        for (c, cv) in col.iter().enumerate() {
            for (o, a) in acc.iter_mut().enumerate() {
                *a = _mm512_fmadd_ps(*cv, _mm512_set1_ps(*w.add(3 * c + o)), *a);
            }
        }
        let yb = y.add(blk * 48);
        let out = |fi, si| {
            let p = _mm512_permutex2var_ps(acc[0], fi, acc[1]);
            _mm512_permutex2var_ps(p, si, acc[2])
        };
        _mm512_storeu_ps(yb, out(f0, s0));
        _mm512_storeu_ps(yb.add(16), out(f1, s1));
        _mm512_storeu_ps(yb.add(32), out(f2, s2));
    }
}
