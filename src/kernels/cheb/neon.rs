//! aarch64 NEON fused Chebyshev kernels.

use super::super::neon::{add, fma, load, max, mul, splat, store, sub, zero, L, V};
use core::arch::aarch64::*;

/// `L` bf16 pairs (the bits of `v`) as (odd, even) f32 vectors.
#[target_feature(enable = "neon")]
#[inline]
unsafe fn widen_pairs(v: V) -> (V, V) {
    let v = vreinterpretq_u32_f32(v);
    let hi = vandq_u32(v, vdupq_n_u32(0xffff_0000));
    (vreinterpretq_f32_u32(hi), vreinterpretq_f32_u32(vshlq_n_u32::<16>(v)))
}
/// Rows per step of the f32 recurrence (1: the one-row loop).
const ROWS: usize = 1;
emulated_dense_bf16!("neon");
rowwise_dense_bf16_rows!("neon", dense_bf16_rows);
cheb_level!("neon");
