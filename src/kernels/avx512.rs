//! x86-64 AVX-512 level (F + BW + VL): 16 f32 lanes with masked tails; f16 weights widened by
//! `vcvtph2ps`, bf16 by a shift. On a Zen 4 the 512-bit FMAs are double-pumped (masked tails
//! and fewer instructions rather than FLOPs over AVX2); on this project's Intel Xeon machine two
//! ports run zmm FMAs (docs/KERNELS.md). The primitives (`zero`, `load`, `fma`, ...) are shared
//! with the Chebyshev kernels (`kernels::cheb`). Also the batched pose blend-shape product's
//! 8-row block ([`blend_matmul`]).
//!
//! Only reachable through [`super::Kernels`] after runtime detection of the three features.

use core::arch::x86_64::*;
use half::{bf16, f16};

pub(crate) type V = __m512;
pub(crate) const L: usize = 16;

#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
pub(crate) unsafe fn zero() -> V {
    _mm512_setzero_ps()
}
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
pub(crate) unsafe fn splat(v: f32) -> V {
    _mm512_set1_ps(v)
}
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
pub(crate) unsafe fn load(p: *const f32) -> V {
    _mm512_loadu_ps(p)
}
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
pub(crate) unsafe fn store(p: *mut f32, v: V) {
    _mm512_storeu_ps(p, v)
}
/// Mask of the first `n < 16` lanes.
#[inline]
fn mask(n: usize) -> __mmask16 {
    ((1u32 << n) - 1) as __mmask16
}
/// Masked load of `n < 16` lanes (masked-off lanes are not read, so no fault past the end).
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn load_part(p: *const f32, n: usize) -> V {
    _mm512_maskz_loadu_ps(mask(n), p)
}
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn store_part(p: *mut f32, n: usize, v: V) {
    _mm512_mask_storeu_ps(p, mask(n), v)
}
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
pub(crate) unsafe fn add(a: V, b: V) -> V {
    _mm512_add_ps(a, b)
}
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
pub(crate) unsafe fn sub(a: V, b: V) -> V {
    _mm512_sub_ps(a, b)
}
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
pub(crate) unsafe fn mul(a: V, b: V) -> V {
    _mm512_mul_ps(a, b)
}
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn div(a: V, b: V) -> V {
    _mm512_div_ps(a, b)
}
/// `a * b + c`, fused.
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
pub(crate) unsafe fn fma(a: V, b: V, c: V) -> V {
    _mm512_fmadd_ps(a, b, c)
}
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn min(a: V, b: V) -> V {
    _mm512_min_ps(a, b)
}
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
pub(crate) unsafe fn max(a: V, b: V) -> V {
    _mm512_max_ps(a, b)
}
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn hsum(v: V) -> f32 {
    _mm512_reduce_add_ps(v)
}
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn round(v: V) -> V {
    _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(v)
}
/// `2^n` for integral `n` in [-126, 127].
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn pow2(n: V) -> V {
    let e = _mm512_add_epi32(_mm512_cvtps_epi32(n), _mm512_set1_epi32(127));
    _mm512_castsi512_ps(_mm512_slli_epi32::<23>(e))
}
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn abs(v: V) -> V {
    _mm512_abs_ps(v)
}
/// `|mag|` with the sign of `s`.
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn copysign(mag: V, s: V) -> V {
    let m = _mm512_set1_epi32(i32::MIN);
    let (mag, s) = (_mm512_castps_si512(mag), _mm512_castps_si512(s));
    _mm512_castsi512_ps(_mm512_or_si512(_mm512_andnot_si512(m, mag), _mm512_and_si512(m, s)))
}
/// `a < b ? t : f` per lane.
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn blend_lt(a: V, b: V, t: V, f: V) -> V {
    _mm512_mask_blend_ps(_mm512_cmp_ps_mask::<_CMP_LT_OQ>(a, b), f, t)
}

/// `o[0..3] = M [p; 1] + t` for the row-major 3x4 `M` in lanes 0..12 of `m[0]` (LBS): the
/// products with `[px, py, pz, 1]` in each 128-bit lane, two in-lane shuffles sum each row,
/// a compress gathers the three sums. Reads `p[0..3]`, writes `o[0..3]` only (masked).
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn affine_point(m: &[V; AFFINE_VECS], p: *const f32, t: &[f32; 3], o: *mut f32) {
    let q = _mm_mask_mov_ps(_mm_maskz_loadu_ps(0b0111, p), 0b1000, _mm_set1_ps(1.0));
    let prod = _mm512_mul_ps(m[0], _mm512_broadcast_f32x4(q));
    let s = _mm512_add_ps(prod, _mm512_permute_ps::<0b10_11_00_01>(prod));
    let s = _mm512_add_ps(s, _mm512_permute_ps::<0b01_00_11_10>(s));
    let rows = _mm512_castps512_ps128(_mm512_maskz_compress_ps(0x0111, s));
    let tv = _mm_maskz_loadu_ps(0b0111, t.as_ptr());
    _mm_mask_storeu_ps(o, 0b0111, _mm_add_ps(rows, tv));
}

/// `affine_point` for four consecutive points `p[0..12]` into `o[0..12]`: the products with
/// `[p_i; 1]` as above, then one 4x4 transpose-and-add per 128-bit lane (unpacks, shuffles)
/// gives every row sum of the four points at once, and one permute orders them as `o`. Each
/// row sum is `(x0 + x2) + (x1 + x3)` of its four products.
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn affine_points4(m: &[[V; AFFINE_VECS]; 4], p: *const f32, t: &[f32; 3], o: *mut f32) {
    let points = _mm512_maskz_loadu_ps(0x0fff, p);
    let ones = _mm512_set1_ps(1.0);
    // `[p_i; 1]` in every 128-bit lane.
    let point = |i: i32| {
        let (a, b, c) = (3 * i, 3 * i + 1, 3 * i + 2);
        let idx = _mm512_setr_epi32(a, b, c, 0, a, b, c, 0, a, b, c, 0, a, b, c, 0);
        _mm512_mask_permutexvar_ps(ones, 0x7777, idx, points)
    };
    let (pa, pb) = (_mm512_mul_ps(m[0][0], point(0)), _mm512_mul_ps(m[1][0], point(1)));
    let (pc, pd) = (_mm512_mul_ps(m[2][0], point(2)), _mm512_mul_ps(m[3][0], point(3)));
    // Per 128-bit lane (one row): [a0 + a2, b0 + b2, a1 + a3, b1 + b3], likewise c, d.
    let ab = _mm512_add_ps(_mm512_unpacklo_ps(pa, pb), _mm512_unpackhi_ps(pa, pb));
    let cd = _mm512_add_ps(_mm512_unpacklo_ps(pc, pd), _mm512_unpackhi_ps(pc, pd));
    // Row r's sums of a, b, c, d in lanes 4r..4r + 4.
    let rows = _mm512_add_ps(
        _mm512_shuffle_ps::<0b01_00_01_00>(ab, cd),
        _mm512_shuffle_ps::<0b11_10_11_10>(ab, cd),
    );
    let order = _mm512_setr_epi32(0, 4, 8, 1, 5, 9, 2, 6, 10, 3, 7, 11, 0, 0, 0, 0);
    let (tx, ty, tz) = (t[0], t[1], t[2]);
    let tv = _mm512_setr_ps(tx, ty, tz, tx, ty, tz, tx, ty, tz, tx, ty, tz, 0.0, 0.0, 0.0, 0.0);
    let res = _mm512_add_ps(_mm512_permutexvar_ps(order, rows), tv);
    _mm512_mask_storeu_ps(o, 0x0fff, res);
}

/// A weight element type widened to f32 lanes.
trait Elem: Copy {
    /// 16 values at `p`.
    unsafe fn loadw(p: *const Self) -> V;
    /// `n < 16` values at `p`, the rest zero.
    unsafe fn loadw_part(p: *const Self, n: usize) -> V;
}

impl Elem for f32 {
    #[target_feature(enable = "avx512f,avx512bw,avx512vl")]
    #[inline]
    unsafe fn loadw(p: *const f32) -> V {
        load(p)
    }
    #[target_feature(enable = "avx512f,avx512bw,avx512vl")]
    #[inline]
    unsafe fn loadw_part(p: *const f32, n: usize) -> V {
        load_part(p, n)
    }
}

impl Elem for f16 {
    #[target_feature(enable = "avx512f,avx512bw,avx512vl")]
    #[inline]
    unsafe fn loadw(p: *const f16) -> V {
        _mm512_cvtph_ps(_mm256_loadu_si256(p as *const __m256i))
    }
    #[target_feature(enable = "avx512f,avx512bw,avx512vl")]
    #[inline]
    unsafe fn loadw_part(p: *const f16, n: usize) -> V {
        _mm512_cvtph_ps(_mm256_maskz_loadu_epi16(mask(n), p as *const i16))
    }
}

/// bf16 is the high half of an f32: zero-extend to 32 bits and shift left by 16.
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn widen_bf16(h: __m256i) -> V {
    _mm512_castsi512_ps(_mm512_slli_epi32::<16>(_mm512_cvtepu16_epi32(h)))
}

impl Elem for bf16 {
    #[target_feature(enable = "avx512f,avx512bw,avx512vl")]
    #[inline]
    unsafe fn loadw(p: *const bf16) -> V {
        widen_bf16(_mm256_loadu_si256(p as *const __m256i))
    }
    #[target_feature(enable = "avx512f,avx512bw,avx512vl")]
    #[inline]
    unsafe fn loadw_part(p: *const bf16, n: usize) -> V {
        widen_bf16(_mm256_maskz_loadu_epi16(mask(n), p as *const i16))
    }
}

/// 16 int8 values at `p` widened exactly to f32 lanes (`vpmovsxbd`, `vcvtdq2ps`).
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn load_i8(p: *const i8) -> V {
    _mm512_cvtepi32_ps(_mm512_cvtepi8_epi32(_mm_loadu_si128(p as *const __m128i)))
}
/// `n < 16` int8 values at `p` by a byte-masked load (masked-off bytes are not read).
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[inline]
unsafe fn load_i8_part(p: *const i8, n: usize) -> V {
    _mm512_cvtepi32_ps(_mm512_cvtepi8_epi32(_mm_maskz_loadu_epi8(mask(n), p)))
}

simd_kernels!("avx512f,avx512bw,avx512vl");

/// Columns per block of [`blend_matmul`] (two vectors).
pub(crate) const PANEL: usize = 32;

/// `Y = X W` (overwritten) for row-major `X` `[n, k]`, `W` `[k, width]`, `Y` `[n, width]`: the
/// batched pose blend shapes ([`super::Kernels::blend_matmul`]). The general `matmul_acc`
/// keeps 8 accumulators (4 rows x 2 vectors), just the FMA latency x throughput product of
/// current cores, so every stall shows: the 64-character product ran at ~40% of the FMA peak.
/// Here an 8-row x 2-vector block keeps 16 (per weight row 2 loads and 8 broadcasts for 16
/// FMAs), with masked tails. Every output is still one FMA chain over `k` in order from zero,
/// exactly as in `matmul_acc` and the single step's `vecmat_acc`: the same bits.
///
/// # Safety
/// AVX-512F/BW/VL must be available (lengths are checked here).
///
/// # Panics
/// If a length does not match the shape.
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
pub(crate) unsafe fn blend_matmul(
    x: &[f32],
    n: usize,
    k: usize,
    w: &[f32],
    width: usize,
    y: &mut [f32],
) {
    let fits = |len: usize, a: usize, b: usize| a.checked_mul(b) == Some(len);
    assert!(fits(x.len(), n, k) && fits(w.len(), k, width) && fits(y.len(), n, width));
    y.fill(0.0);
    for p0 in (0..width).step_by(PANEL) {
        let pw = PANEL.min(width - p0);
        let mut i = 0;
        while i < n {
            let r = if i + 8 <= n {
                8
            } else if i + 4 <= n {
                4
            } else {
                1
            };
            let (xp, wp, yp) =
                (x[i * k..].as_ptr(), w[p0..].as_ptr(), y[i * width + p0..].as_mut_ptr());
            // SAFETY: the caller guarantees AVX-512F/BW/VL. Rows `i .. i + r` of `x` (`k`
            // values each), columns `p0 .. p0 + pw` of the `k` rows of `w` and of rows
            // `i .. i + r` of `y` (rows `width` apart) lie inside the slices, whose lengths are
            // asserted above.
            unsafe {
                match r {
                    8 => block::<8>(xp, k, wp, width, pw, yp, width),
                    4 => block::<4>(xp, k, wp, width, pw, yp, width),
                    _ => block::<1>(xp, k, wp, width, pw, yp, width),
                }
            }
            i += r;
        }
    }
}

/// `Y[0..R, 0..pw] += X[0..R, 0..k] W[0..k, 0..pw]`: `X` rows `k` apart, `W` rows
/// `w_stride` apart (`pw <= PANEL`), `Y` rows `y_stride` apart.
///
/// # Safety
/// AVX-512F/BW must be available; `x` must be valid for reads of `R` rows of `k`, `w` of
/// `k` rows of `pw` (`w_stride` apart), `y` for reads and writes of `R` rows of `pw`.
#[target_feature(enable = "avx512f,avx512bw")]
unsafe fn block<const R: usize>(
    x: *const f32,
    k: usize,
    w: *const f32,
    w_stride: usize,
    pw: usize,
    y: *mut f32,
    y_stride: usize,
) {
    debug_assert!(pw <= PANEL);
    let lanes = |n: usize| -> __mmask16 { ((1u32 << n.min(L)) - 1) as __mmask16 };
    let (m0, m1) = (lanes(pw), lanes(pw.saturating_sub(L)));
    // SAFETY (whole body): masked loads and stores touch only the lanes below `pw` of each
    // row, which the caller guarantees valid (the second vector's address is formed with
    // wrapping arithmetic: with `pw <= 16` it may lie past the row and is fully masked,
    // which suppresses any access); `x` reads stay in its `R` rows of `k`.
    unsafe {
        let mut acc: [[__m512; 2]; R] = [[_mm512_setzero_ps(); 2]; R];
        for (r, a) in acc.iter_mut().enumerate() {
            let yr = y.add(r * y_stride);
            a[0] = _mm512_maskz_loadu_ps(m0, yr);
            a[1] = _mm512_maskz_loadu_ps(m1, yr.wrapping_add(L));
        }
        for p in 0..k {
            let wr = w.add(p * w_stride);
            let w0 = _mm512_maskz_loadu_ps(m0, wr);
            let w1 = _mm512_maskz_loadu_ps(m1, wr.wrapping_add(L));
            for (r, a) in acc.iter_mut().enumerate() {
                let xb = _mm512_set1_ps(*x.add(r * k + p));
                a[0] = _mm512_fmadd_ps(xb, w0, a[0]);
                a[1] = _mm512_fmadd_ps(xb, w1, a[1]);
            }
        }
        for (r, a) in acc.iter().enumerate() {
            let yr = y.add(r * y_stride);
            _mm512_mask_storeu_ps(yr, m0, a[0]);
            _mm512_mask_storeu_ps(yr.wrapping_add(L), m1, a[1]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::PANEL;
    use crate::kernels::{Isa, Kernels, Weights};

    /// `Kernels::blend_matmul` at AVX-512 (the 8-row block): the same bits as
    /// `Kernels::matmul_acc` from zero and as one `Kernels::vecmat_acc` per row (the single
    /// step's product).
    #[test]
    fn blend_matmul_equals_the_kernels_bit_for_bit() {
        let Ok(kernels) = Kernels::for_isa(Isa::Avx512) else {
            println!("AVX-512 unavailable: the batched product kernel is not tested");
            return;
        };
        let (k, n_max) = (37, 19);
        let mut x: Vec<f32> =
            (0..n_max * k).map(|i| ((i * 7919) % 113) as f32 / 57.0 - 1.0).collect();
        x[5] = 0.0; // vecmat_acc skips zero coefficients
        for width in [1, 5, 16, 31, PANEL, 33, 70, 190, 512] {
            let w: Vec<f32> =
                (0..k * width).map(|i| ((i * 104729) % 97) as f32 / 41.0 - 1.2).collect();
            let weights = Weights::F32(w.clone());
            for n in [0, 1, 3, 4, 7, 8, 9, 13, 16, n_max] {
                let (mut a, mut b) = (vec![f32::NAN; n * width], vec![0.0; n * width]);
                kernels.blend_matmul(&x[..n * k], n, k, &w, width, &mut a);
                kernels.matmul_acc(&x[..n * k], n, k, &w, width, &mut b);
                let mut c = vec![0.0; n * width];
                for (xi, ci) in x[..n * k].chunks_exact(k).zip(c.chunks_exact_mut(width)) {
                    kernels.vecmat_acc(&weights, k, width, xi, ci);
                }
                for (name, other) in [("matmul_acc", &b), ("vecmat_acc", &c)] {
                    assert!(
                        a.iter().zip(other).all(|(p, q)| p.to_bits() == q.to_bits()),
                        "{name}: n {n} width {width}"
                    );
                }
            }
        }
    }
}
