//! AVX-512 with `vdpbf16ps` for the bf16 mode (the f32 mode never reaches this module).

use super::super::avx512::{add, fma, load, max, mul, splat, store, sub, zero, L, V};
use core::arch::x86_64::*;

/// `acc`/`part` `+= bf16(t) W` by `vdpbf16ps` (pairs of input channels).
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
#[inline]
unsafe fn dense_bf16<const CI: usize, const CO: usize>(
    t: *const f32,
    w: *const u32,
    wreg: &[V; 16],
    acc: &mut [V; super::MAX_CH / L],
    part: &mut [V; super::MAX_CH / L],
) {
    // t rounded to bf16 (nearest even), CI / 2 pairs.
    let mut pairs = [0u32; super::MAX_CH / 2];
    for j in 0..CI / L {
        let h = _mm512_cvtneps_pbh(_mm512_loadu_ps(t.add(j * L)));
        // SAFETY: `__m256bh` and `__m256i` are both 256 bits of plain data.
        let h: __m256i = core::mem::transmute(h);
        _mm256_storeu_si256(pairs.as_mut_ptr().add(j * L / 2) as *mut __m256i, h);
    }
    for c2 in 0..CI / 2 {
        // SAFETY: `__m512i` and `__m512bh` are both 512 bits of plain data.
        let a: __m512bh = core::mem::transmute(_mm512_set1_epi32(pairs[c2] as i32));
        for j in 0..CO / L {
            let wv = if CI * CO / 2 / L <= 16 {
                _mm512_castps_si512(wreg[c2 * (CO / L) + j])
            } else {
                _mm512_loadu_si512(w.add(c2 * CO + j * L) as *const _)
            };
            // SAFETY: as above.
            let b: __m512bh = core::mem::transmute(wv);
            if c2 % 2 == 0 {
                acc[j] = _mm512_dpbf16_ps(acc[j], a, b);
            } else {
                part[j] = _mm512_dpbf16_ps(part[j], a, b);
            }
        }
    }
}
/// Rows per step of the f32 recurrence (1: the one-row loop).
const ROWS: usize = 1;
// The coarse products take the emulation: `vdpbf16ps` (32 multiply-adds) issues at about
// 0.47 per cycle here against 1.9 f32 FMAs (16), so two FMAs per pair are twice as fast
// (docs/KERNELS.md), with the same numbers (normal values).
use super::avx512::dense_bf16_rows;
cheb_level!("avx512f,avx512bw,avx512vl,avx512bf16");
