//! Scalar reference kernels: plain loops, always compiled, the ground truth for the SIMD levels.

use super::{Csr, Weights};

/// `y = W x`, `W` row-major `[rows, cols]`.
pub fn gemv(w: &Weights, rows: usize, cols: usize, x: &[f32], y: &mut [f32]) {
    assert!(w.len() == rows * cols && x.len() == cols && y.len() == rows);
    match w {
        Weights::F32(w) => {
            for (r, yr) in y.iter_mut().enumerate() {
                let row = &w[r * cols..(r + 1) * cols];
                *yr = row.iter().zip(x).map(|(a, b)| a * b).sum();
            }
        }
        _ => {
            for (r, yr) in y.iter_mut().enumerate() {
                let mut acc = 0.0f32;
                for (c, xc) in x.iter().enumerate() {
                    acc += w.get(r * cols + c) * xc;
                }
                *yr = acc;
            }
        }
    }
}

/// `y += x W`, `W` row-major `[rows, cols]`.
pub fn vecmat_acc(w: &Weights, rows: usize, cols: usize, x: &[f32], y: &mut [f32]) {
    assert!(w.len() == rows * cols && x.len() == rows && y.len() == cols);
    for (r, &xr) in x.iter().enumerate() {
        if xr == 0.0 {
            continue;
        }
        match w {
            Weights::F32(w) => {
                for (yc, wc) in y.iter_mut().zip(&w[r * cols..(r + 1) * cols]) {
                    *yc += xr * wc;
                }
            }
            _ => {
                for (c, yc) in y.iter_mut().enumerate() {
                    *yc += xr * w.get(r * cols + c);
                }
            }
        }
    }
}

/// `Y = S X`, `S` sparse `[rows, cols]`, `X` row-major `[cols, channels]`, `Y` `[rows, channels]`.
pub fn csr_matmat(s: &Csr, x: &[f32], channels: usize, y: &mut [f32]) {
    assert!(x.len() == s.cols * channels && y.len() == s.rows * channels);
    for r in 0..s.rows {
        let out = &mut y[r * channels..(r + 1) * channels];
        out.fill(0.0);
        let (cols, vals) = s.row(r);
        for (&c, &v) in cols.iter().zip(vals) {
            let xin = &x[c as usize * channels..(c as usize + 1) * channels];
            for (o, xi) in out.iter_mut().zip(xin) {
                *o += v * xi;
            }
        }
    }
}

/// `Y += X W`, `X` `[n, k]`, `W` `[k, m]`, `Y` `[n, m]`, all row-major.
pub fn matmul_acc(x: &[f32], n: usize, k: usize, w: &[f32], m: usize, y: &mut [f32]) {
    assert!(x.len() == n * k && w.len() == k * m && y.len() == n * m);
    for i in 0..n {
        let yi = &mut y[i * m..(i + 1) * m];
        for p in 0..k {
            let a = x[i * k + p];
            for (yj, wj) in yi.iter_mut().zip(&w[p * m..(p + 1) * m]) {
                *yj += a * wj;
            }
        }
    }
}
