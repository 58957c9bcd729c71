//! AVX2 (+ FMA, F16C) fused Chebyshev kernels.

use super::super::avx2::{add, fma, load, max, mul, splat, store, sub, zero, L, V};
use core::arch::x86_64::*;

/// `L` bf16 pairs (the bits of `v`) as (odd, even) f32 vectors.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
unsafe fn widen_pairs(v: V) -> (V, V) {
    let v = _mm256_castps_si256(v);
    let hi = _mm256_and_si256(v, _mm256_set1_epi32(0xffff_0000u32 as i32));
    (_mm256_castsi256_ps(hi), _mm256_castsi256_ps(_mm256_slli_epi32::<16>(v)))
}
/// Rows per step of the f32 recurrence and the up-sampled series (1: the one-row loop). Three:
/// measured against two and four on an AMD EPYC (AVX2), docs/KERNELS.md; bit-identical (each
/// row keeps its own accumulators and order).
const ROWS: usize = 3;
emulated_dense_bf16!("avx2,fma,f16c");
rowwise_dense_bf16_rows!("avx2,fma,f16c", dense_bf16_rows);
cheb_level!("avx2,fma,f16c");
