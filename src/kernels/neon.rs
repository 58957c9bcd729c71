//! aarch64 NEON level: 4 f32 lanes; tails through a small stack buffer; f16 weights widened by
//! integer bit manipulation (no `fp16` extension needed), bf16 by a shift.
//!
//! Only reachable through [`super::Kernels`] after runtime detection of NEON.

use core::arch::aarch64::*;
use half::{bf16, f16};

pub(crate) type V = float32x4_t;
pub(crate) const L: usize = 4;

#[target_feature(enable = "neon")]
#[inline]
pub(crate) unsafe fn zero() -> V {
    vdupq_n_f32(0.0)
}
#[target_feature(enable = "neon")]
#[inline]
pub(crate) unsafe fn splat(v: f32) -> V {
    vdupq_n_f32(v)
}
#[target_feature(enable = "neon")]
#[inline]
pub(crate) unsafe fn load(p: *const f32) -> V {
    vld1q_f32(p)
}
#[target_feature(enable = "neon")]
#[inline]
pub(crate) unsafe fn store(p: *mut f32, v: V) {
    vst1q_f32(p, v)
}
/// Loads `n < 4` lanes through a zeroed buffer (nothing past `p + n` is read).
#[target_feature(enable = "neon")]
#[inline]
unsafe fn load_part(p: *const f32, n: usize) -> V {
    let mut buf = [0f32; 4];
    core::ptr::copy_nonoverlapping(p, buf.as_mut_ptr(), n);
    vld1q_f32(buf.as_ptr())
}
#[target_feature(enable = "neon")]
#[inline]
unsafe fn store_part(p: *mut f32, n: usize, v: V) {
    let mut buf = [0f32; 4];
    vst1q_f32(buf.as_mut_ptr(), v);
    core::ptr::copy_nonoverlapping(buf.as_ptr(), p, n);
}
#[target_feature(enable = "neon")]
#[inline]
pub(crate) unsafe fn add(a: V, b: V) -> V {
    vaddq_f32(a, b)
}
#[target_feature(enable = "neon")]
#[inline]
pub(crate) unsafe fn sub(a: V, b: V) -> V {
    vsubq_f32(a, b)
}
#[target_feature(enable = "neon")]
#[inline]
pub(crate) unsafe fn mul(a: V, b: V) -> V {
    vmulq_f32(a, b)
}
#[target_feature(enable = "neon")]
#[inline]
unsafe fn div(a: V, b: V) -> V {
    vdivq_f32(a, b)
}
/// `a * b + c`, fused.
#[target_feature(enable = "neon")]
#[inline]
pub(crate) unsafe fn fma(a: V, b: V, c: V) -> V {
    vfmaq_f32(c, a, b)
}
#[target_feature(enable = "neon")]
#[inline]
unsafe fn min(a: V, b: V) -> V {
    vminq_f32(a, b)
}
#[target_feature(enable = "neon")]
#[inline]
pub(crate) unsafe fn max(a: V, b: V) -> V {
    vmaxq_f32(a, b)
}
#[target_feature(enable = "neon")]
#[inline]
unsafe fn hsum(v: V) -> f32 {
    vaddvq_f32(v)
}
#[target_feature(enable = "neon")]
#[inline]
unsafe fn round(v: V) -> V {
    vrndnq_f32(v)
}
/// `2^n` for integral `n` in [-126, 127].
#[target_feature(enable = "neon")]
#[inline]
unsafe fn pow2(n: V) -> V {
    let e = vaddq_s32(vcvtq_s32_f32(n), vdupq_n_s32(127));
    vreinterpretq_f32_s32(vshlq_n_s32::<23>(e))
}
#[target_feature(enable = "neon")]
#[inline]
unsafe fn abs(v: V) -> V {
    vabsq_f32(v)
}
/// `|mag|` with the sign of `s`.
#[target_feature(enable = "neon")]
#[inline]
unsafe fn copysign(mag: V, s: V) -> V {
    vbslq_f32(vdupq_n_u32(0x8000_0000), s, vabsq_f32(mag))
}
/// `a < b ? t : f` per lane.
#[target_feature(enable = "neon")]
#[inline]
unsafe fn blend_lt(a: V, b: V, t: V, f: V) -> V {
    vbslq_f32(vcltq_f32(a, b), t, f)
}

/// `o[0..3] = M [p; 1] + t` for the row-major 3x4 `M`, one row per vector of `m` (LBS).
#[target_feature(enable = "neon")]
#[inline]
unsafe fn affine_point(m: &[V; AFFINE_VECS], p: *const f32, t: &[f32; 3], o: *mut f32) {
    let q = [*p, *p.add(1), *p.add(2), 1.0];
    let qv = vld1q_f32(q.as_ptr());
    for (i, row) in m.iter().enumerate() {
        *o.add(i) = vaddvq_f32(vmulq_f32(*row, qv)) + t[i];
    }
}

/// `affine_point` for four consecutive points (`p[0..12]` into `o[0..12]`), one at a time.
#[target_feature(enable = "neon")]
#[inline]
unsafe fn affine_points4(m: &[[V; AFFINE_VECS]; 4], p: *const f32, t: &[f32; 3], o: *mut f32) {
    for (i, m) in m.iter().enumerate() {
        affine_point(m, p.add(3 * i), t, o.add(3 * i));
    }
}

/// A weight element type widened to f32 lanes.
trait Elem: Copy {
    /// 4 values at `p`.
    unsafe fn loadw(p: *const Self) -> V;
    /// `n < 4` values at `p`, the rest zero.
    unsafe fn loadw_part(p: *const Self, n: usize) -> V;
}

impl Elem for f32 {
    #[target_feature(enable = "neon")]
    #[inline]
    unsafe fn loadw(p: *const f32) -> V {
        load(p)
    }
    #[target_feature(enable = "neon")]
    #[inline]
    unsafe fn loadw_part(p: *const f32, n: usize) -> V {
        load_part(p, n)
    }
}

/// Copies `n < 4` 16-bit values into a zeroed buffer and zero-extends them to 32 bits.
#[target_feature(enable = "neon")]
#[inline]
unsafe fn load_u16_part(p: *const u16, n: usize) -> uint32x4_t {
    let mut buf = [0u16; 4];
    core::ptr::copy_nonoverlapping(p, buf.as_mut_ptr(), n);
    vmovl_u16(vld1_u16(buf.as_ptr()))
}

/// IEEE half bits (zero-extended in 32-bit lanes) to f32: shift the exponent and mantissa into
/// place and rescale by 2^112 (exact, also for subnormal halves); infinities and NaNs get the
/// all-ones f32 exponent; the sign is moved to bit 31.
#[target_feature(enable = "neon")]
#[inline]
unsafe fn widen_f16(h: uint32x4_t) -> V {
    let em = vshlq_n_u32::<13>(vandq_u32(h, vdupq_n_u32(0x7fff)));
    let sign = vshlq_n_u32::<16>(vandq_u32(h, vdupq_n_u32(0x8000)));
    let scaled = vreinterpretq_u32_f32(vmulq_f32(
        vreinterpretq_f32_u32(em),
        vreinterpretq_f32_u32(vdupq_n_u32(0x7780_0000)),
    ));
    let inf_nan = vceqq_u32(vandq_u32(h, vdupq_n_u32(0x7c00)), vdupq_n_u32(0x7c00));
    let special = vorrq_u32(em, vdupq_n_u32(0x7f80_0000));
    vreinterpretq_f32_u32(vorrq_u32(sign, vbslq_u32(inf_nan, special, scaled)))
}

impl Elem for f16 {
    #[target_feature(enable = "neon")]
    #[inline]
    unsafe fn loadw(p: *const f16) -> V {
        widen_f16(vmovl_u16(vld1_u16(p as *const u16)))
    }
    #[target_feature(enable = "neon")]
    #[inline]
    unsafe fn loadw_part(p: *const f16, n: usize) -> V {
        widen_f16(load_u16_part(p as *const u16, n))
    }
}

impl Elem for bf16 {
    #[target_feature(enable = "neon")]
    #[inline]
    unsafe fn loadw(p: *const bf16) -> V {
        vreinterpretq_f32_u32(vshlq_n_u32::<16>(vmovl_u16(vld1_u16(p as *const u16))))
    }
    #[target_feature(enable = "neon")]
    #[inline]
    unsafe fn loadw_part(p: *const bf16, n: usize) -> V {
        vreinterpretq_f32_u32(vshlq_n_u32::<16>(load_u16_part(p as *const u16, n)))
    }
}

/// 4 int8 values at `p` widened exactly to f32 lanes (one 32-bit load, two sign extensions).
#[target_feature(enable = "neon")]
#[inline]
unsafe fn load_i8(p: *const i8) -> V {
    let bytes = (p as *const u32).read_unaligned();
    vcvtq_f32_s32(vmovl_s16(vget_low_s16(vmovl_s8(vreinterpret_s8_u32(vdup_n_u32(bytes))))))
}
/// `n < 4` int8 values at `p` (copied into a zeroed buffer: nothing past `p + n` is read).
#[target_feature(enable = "neon")]
#[inline]
unsafe fn load_i8_part(p: *const i8, n: usize) -> V {
    let mut buf = [0i8; 4];
    core::ptr::copy_nonoverlapping(p, buf.as_mut_ptr(), n);
    load_i8(buf.as_ptr())
}

simd_kernels!("neon");
