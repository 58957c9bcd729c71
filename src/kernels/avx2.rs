//! x86-64 AVX2 + FMA + F16C level: 8 f32 lanes; f16 weights widened by F16C, bf16 by a shift.
//!
//! Only reachable through [`super::Kernels`] after runtime detection of all three features.

use core::arch::x86_64::*;
use half::{bf16, f16};

pub(crate) type V = __m256;
pub(crate) const L: usize = 8;

/// Sliding window of lane masks: `MASK[8 - n..]` enables the first `n` lanes.
static MASK: [i32; 16] = [-1, -1, -1, -1, -1, -1, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0];

#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
pub(crate) unsafe fn zero() -> V {
    _mm256_setzero_ps()
}
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
pub(crate) unsafe fn splat(v: f32) -> V {
    _mm256_set1_ps(v)
}
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
pub(crate) unsafe fn load(p: *const f32) -> V {
    _mm256_loadu_ps(p)
}
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
pub(crate) unsafe fn store(p: *mut f32, v: V) {
    _mm256_storeu_ps(p, v)
}
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn mask(n: usize) -> __m256i {
    _mm256_loadu_si256(MASK.as_ptr().add(8 - n) as *const __m256i)
}
/// Masked load of `n < 8` lanes (masked-off lanes are not touched, so no fault past the end).
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn load_part(p: *const f32, n: usize) -> V {
    _mm256_maskload_ps(p, mask(n))
}
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn store_part(p: *mut f32, n: usize, v: V) {
    _mm256_maskstore_ps(p, mask(n), v)
}
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
pub(crate) unsafe fn add(a: V, b: V) -> V {
    _mm256_add_ps(a, b)
}
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
pub(crate) unsafe fn sub(a: V, b: V) -> V {
    _mm256_sub_ps(a, b)
}
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
pub(crate) unsafe fn mul(a: V, b: V) -> V {
    _mm256_mul_ps(a, b)
}
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn div(a: V, b: V) -> V {
    _mm256_div_ps(a, b)
}
/// `a * b + c`, fused.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
pub(crate) unsafe fn fma(a: V, b: V, c: V) -> V {
    _mm256_fmadd_ps(a, b, c)
}
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn min(a: V, b: V) -> V {
    _mm256_min_ps(a, b)
}
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
pub(crate) unsafe fn max(a: V, b: V) -> V {
    _mm256_max_ps(a, b)
}
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn hsum(v: V) -> f32 {
    let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
    let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
    let s = _mm_add_ss(s, _mm_movehdup_ps(s));
    _mm_cvtss_f32(s)
}
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn round(v: V) -> V {
    _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(v)
}
/// `2^n` for integral `n` in [-126, 127].
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn pow2(n: V) -> V {
    let e = _mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127));
    _mm256_castsi256_ps(_mm256_slli_epi32::<23>(e))
}
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn abs(v: V) -> V {
    _mm256_andnot_ps(_mm256_set1_ps(-0.0), v)
}
/// `|mag|` with the sign of `s`.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn copysign(mag: V, s: V) -> V {
    let m = _mm256_set1_ps(-0.0);
    _mm256_or_ps(_mm256_andnot_ps(m, mag), _mm256_and_ps(m, s))
}
/// `a < b ? t : f` per lane.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn blend_lt(a: V, b: V, t: V, f: V) -> V {
    _mm256_blendv_ps(f, t, _mm256_cmp_ps::<_CMP_LT_OQ>(a, b))
}

/// `o[0..3] = M [p; 1] + t` for the row-major 3x4 `M` in `m[0]` (rows 0, 1) and lanes 0..4 of
/// `m[1]` (row 2) (LBS): products with `[px, py, pz, 1]`, two horizontal adds, an unpack.
/// Reads `p[0..3]`, writes `o[0..3]` only (masked).
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn affine_point(m: &[V; AFFINE_VECS], p: *const f32, t: &[f32; 3], o: *mut f32) {
    let m3 = _mm256_castsi256_si128(mask(3));
    let q = _mm_blend_ps::<0b1000>(_mm_maskload_ps(p, m3), _mm_set1_ps(1.0));
    let pq = _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(q), q);
    let h = _mm256_hadd_ps(_mm256_mul_ps(m[0], pq), _mm256_mul_ps(m[1], pq));
    let h = _mm256_hadd_ps(h, h);
    // Lane 0: row 0, lane 1: row 2 (low half); lane 4: row 1 (high half).
    let rows = _mm_unpacklo_ps(_mm256_castps256_ps128(h), _mm256_extractf128_ps::<1>(h));
    _mm_maskstore_ps(o, m3, _mm_add_ps(rows, _mm_maskload_ps(t.as_ptr(), m3)));
}

/// `affine_point` for four consecutive points (`p[0..12]` into `o[0..12]`), one at a time.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn affine_points4(m: &[[V; AFFINE_VECS]; 4], p: *const f32, t: &[f32; 3], o: *mut f32) {
    for (i, m) in m.iter().enumerate() {
        affine_point(m, p.add(3 * i), t, o.add(3 * i));
    }
}

/// A weight element type widened to f32 lanes.
trait Elem: Copy {
    /// 8 values at `p`.
    unsafe fn loadw(p: *const Self) -> V;
    /// `n < 8` values at `p`, the rest zero.
    unsafe fn loadw_part(p: *const Self, n: usize) -> V;
}

impl Elem for f32 {
    #[target_feature(enable = "avx2,fma,f16c")]
    #[inline]
    unsafe fn loadw(p: *const f32) -> V {
        load(p)
    }
    #[target_feature(enable = "avx2,fma,f16c")]
    #[inline]
    unsafe fn loadw_part(p: *const f32, n: usize) -> V {
        load_part(p, n)
    }
}

/// Copies `n < 8` 16-bit values into a zeroed 8-lane buffer.
#[inline]
unsafe fn load_u16_part(p: *const u16, n: usize) -> __m128i {
    let mut buf = [0u16; 8];
    core::ptr::copy_nonoverlapping(p, buf.as_mut_ptr(), n);
    // SAFETY: `buf` holds 8 u16 = 16 bytes.
    unsafe { _mm_loadu_si128(buf.as_ptr() as *const __m128i) }
}

impl Elem for f16 {
    #[target_feature(enable = "avx2,fma,f16c")]
    #[inline]
    unsafe fn loadw(p: *const f16) -> V {
        _mm256_cvtph_ps(_mm_loadu_si128(p as *const __m128i))
    }
    #[target_feature(enable = "avx2,fma,f16c")]
    #[inline]
    unsafe fn loadw_part(p: *const f16, n: usize) -> V {
        _mm256_cvtph_ps(load_u16_part(p as *const u16, n))
    }
}

/// bf16 is the high half of an f32: zero-extend to 32 bits and shift left by 16.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn widen_bf16(h: __m128i) -> V {
    _mm256_castsi256_ps(_mm256_slli_epi32::<16>(_mm256_cvtepu16_epi32(h)))
}

impl Elem for bf16 {
    #[target_feature(enable = "avx2,fma,f16c")]
    #[inline]
    unsafe fn loadw(p: *const bf16) -> V {
        widen_bf16(_mm_loadu_si128(p as *const __m128i))
    }
    #[target_feature(enable = "avx2,fma,f16c")]
    #[inline]
    unsafe fn loadw_part(p: *const bf16, n: usize) -> V {
        widen_bf16(load_u16_part(p as *const u16, n))
    }
}

/// 8 int8 values at `p` widened exactly to f32 lanes (`vpmovsxbd`, `vcvtdq2ps`).
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn load_i8(p: *const i8) -> V {
    _mm256_cvtepi32_ps(_mm256_cvtepi8_epi32(_mm_loadl_epi64(p as *const __m128i)))
}
/// `n < 8` int8 values at `p` (copied into a zeroed buffer: nothing past `p + n` is read).
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn load_i8_part(p: *const i8, n: usize) -> V {
    let mut buf = [0i8; 8];
    core::ptr::copy_nonoverlapping(p, buf.as_mut_ptr(), n);
    load_i8(buf.as_ptr())
}

simd_kernels!("avx2,fma,f16c");
