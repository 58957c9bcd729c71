//! The batched pose blend-shape product of one weight chunk at AVX-512: `Y += P W` with `P`
//! `[n, k]` (the characters' pose features), `W` `[k, w]` (the widened chunk) and `Y` `[n, w]`,
//! all row-major.
//!
//! The general [`Kernels::matmul_acc`] keeps 8 accumulators (4 rows x 2 vectors), just the FMA
//! latency x throughput product of current cores, so every stall shows: the 64-character
//! product ran at ~40% of the FMA peak. Here an 8-row x 2-vector block keeps 16 (per weight row
//! 2 loads and 8 broadcasts for 16 FMAs), with masked tails. Every output is still one FMA chain
//! over `k` in order, starting from `Y`, exactly as in [`Kernels::matmul_acc`] and the single
//! step's [`Kernels::vecmat_acc`]: the same bits. Other levels use [`Kernels::matmul_acc`].

use crate::kernels::{Isa, Kernels};

/// Columns per block (two AVX-512 vectors).
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(crate) const PANEL: usize = 32;

/// True when `kernels` computes the product here (else use [`Kernels::matmul_acc`]).
pub(crate) fn available(kernels: &Kernels) -> bool {
    cfg!(target_arch = "x86_64") && kernels.isa() == Isa::Avx512
}

/// `Y += X W` for row-major `X` `[n, k]`, `W` `[k, width]`, `Y` `[n, width]`: each output one
/// FMA chain from `Y` over `k` in order (from a zero `Y`, the same bits as
/// [`Kernels::matmul_acc`], which adds a chain from zero to `Y` for widths under a vector).
///
/// # Panics
/// If a length does not match the shape, or unless [`available`]`(kernels)`.
pub(crate) fn matmul_acc(
    kernels: &Kernels,
    x: &[f32],
    n: usize,
    k: usize,
    w: &[f32],
    width: usize,
    y: &mut [f32],
) {
    assert!(x.len() == n * k && w.len() == k * width && y.len() == n * width);
    assert!(available(kernels), "the batched product kernel needs the AVX-512 level");
    #[cfg(target_arch = "x86_64")]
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
            // SAFETY: `available` holds, so `kernels` is of level `Isa::Avx512`, made only after
            // AVX-512F/BW/VL were detected on this CPU (`Kernels::for_isa`). Rows `i .. i + r`
            // of `x` (`k` values each), columns `p0 .. p0 + pw` of the `k` rows of `w` and of
            // rows `i .. i + r` of `y` (rows `width` apart) lie inside the slices, whose
            // lengths are asserted above.
            unsafe {
                match r {
                    8 => avx512::block::<8>(xp, k, wp, width, pw, yp, width),
                    4 => avx512::block::<4>(xp, k, wp, width, pw, yp, width),
                    _ => avx512::block::<1>(xp, k, wp, width, pw, yp, width),
                }
            }
            i += r;
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::PANEL;
    use std::arch::x86_64::{
        __m512, __mmask16, _mm512_fmadd_ps, _mm512_mask_storeu_ps, _mm512_maskz_loadu_ps,
        _mm512_set1_ps, _mm512_setzero_ps,
    };

    const L: usize = 16;

    /// `Y[0..R, 0..pw] += X[0..R, 0..k] W[0..k, 0..pw]`: `X` rows `k` apart, `W` rows
    /// `w_stride` apart (`pw <= PANEL`), `Y` rows `y_stride` apart.
    ///
    /// # Safety
    /// AVX-512F/BW must be available; `x` must be valid for reads of `R` rows of `k`, `w` of
    /// `k` rows of `pw` (`w_stride` apart), `y` for reads and writes of `R` rows of `pw`.
    #[target_feature(enable = "avx512f,avx512bw")]
    pub(super) unsafe fn block<const R: usize>(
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
}

#[cfg(test)]
mod tests {
    use super::*;

    /// From zero (as the batch uses it), the same bits as `Kernels::matmul_acc` and as one
    /// `Kernels::vecmat_acc` per row (the single step's product).
    #[test]
    fn matmul_acc_equals_the_kernels_bit_for_bit() {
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
            let weights = crate::kernels::Weights::F32(w.clone());
            for n in [0, 1, 3, 4, 7, 8, 9, 13, 16, n_max] {
                let (mut a, mut b) = (vec![0.0; n * width], vec![0.0; n * width]);
                matmul_acc(&kernels, &x[..n * k], n, k, &w, width, &mut a);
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
