//! Scalar reference kernels: plain loops, always compiled, the ground truth for the SIMD levels.

use super::{Csr, GateKind, PackedGates, PackedView, Weights, PACK_CHUNK};
use half::{bf16, f16};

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

/// `y += x W[:, c0..c0 + y.len()]`, `W` row-major `[rows, cols]`.
pub fn vecmat_acc(w: &Weights, rows: usize, cols: usize, c0: usize, x: &[f32], y: &mut [f32]) {
    assert!(w.len() == rows * cols && x.len() == rows && c0 + y.len() <= cols);
    let (a, b) = (c0, c0 + y.len());
    for (r, &xr) in x.iter().enumerate() {
        if xr == 0.0 {
            continue;
        }
        match w {
            Weights::F32(w) => {
                for (yc, wc) in y.iter_mut().zip(&w[r * cols + a..r * cols + b]) {
                    *yc += xr * wc;
                }
            }
            Weights::I8(q) => {
                assert!(q.cols() == cols, "vecmat_acc: int8 scales for {} columns", q.cols());
                let row = &q.values()[r * cols + a..r * cols + b];
                for ((yc, &qc), &sc) in y.iter_mut().zip(row).zip(&q.scales()[a..b]) {
                    *yc += xr * (f32::from(qc) * sc);
                }
            }
            _ => {
                for (c, yc) in y.iter_mut().enumerate() {
                    *yc += xr * w.get(r * cols + a + c);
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

/// Logistic sigmoid `1 / (1 + exp(-x))` (saturates cleanly: no NaN for large `|x|`).
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// In-place sigmoid of every value (libm `exp`).
pub fn sigmoid_slice(v: &mut [f32]) {
    v.iter_mut().for_each(|x| *x = sigmoid(*x));
}

/// In-place tanh of every value (libm `tanh`).
pub fn tanh_slice(v: &mut [f32]) {
    v.iter_mut().for_each(|x| *x = x.tanh());
}

/// One LSTM cell update from the gate pre-activations (gate order i, f, g, o, each `H` long):
/// `gates = gx + gh + bias`, `c' = s(f) c + s(i) tanh(g)`, `h' = s(o) tanh(c')`.
/// `gx = W_ih x`, `gh = W_hh h` (both `4H`), `c` and `h` (`H`) are updated in place.
pub fn lstm_cell(gx: &[f32], gh: &[f32], bias: &[f32], c: &mut [f32], h: &mut [f32]) {
    let n = h.len();
    assert!(c.len() == n && gx.len() == 4 * n && gh.len() == 4 * n && bias.len() == 4 * n);
    let pre = |k: usize| gx[k] + gh[k] + bias[k];
    for j in 0..n {
        let i = sigmoid(pre(j));
        let f = sigmoid(pre(n + j));
        let g = pre(2 * n + j).tanh();
        let o = sigmoid(pre(3 * n + j));
        let cj = f * c[j] + i * g;
        c[j] = cj;
        h[j] = o * cj.tanh();
    }
}

/// One GRU cell update with PyTorch semantics (gate order r, z, n, each `H` long):
/// `r = s(gx_r + b_ir + gh_r + b_hr)`, `z = s(gx_z + b_iz + gh_z + b_hz)`,
/// `n = tanh(gx_n + b_in + r (gh_n + b_hn))`, `h' = (1 - z) n + z h`.
/// `gx = W_ih x`, `gh = W_hh h` (both `3H`); `h` (`H`) is updated in place.
pub fn gru_cell(gx: &[f32], gh: &[f32], bias_ih: &[f32], bias_hh: &[f32], h: &mut [f32]) {
    let n = h.len();
    assert!(
        gx.len() == 3 * n && gh.len() == 3 * n && bias_ih.len() == 3 * n && bias_hh.len() == 3 * n
    );
    for j in 0..n {
        let r = sigmoid(gx[j] + bias_ih[j] + gh[j] + bias_hh[j]);
        let z = sigmoid(gx[n + j] + bias_ih[n + j] + gh[n + j] + bias_hh[n + j]);
        let cand =
            (gx[2 * n + j] + bias_ih[2 * n + j] + r * (gh[2 * n + j] + bias_hh[2 * n + j])).tanh();
        h[j] = (1.0 - z) * cand + z * h[j];
    }
}

/// Gate pre-activations of chunk `chunk` of a packed layer into `acc` (`acc_slots * PACK_CHUNK`
/// values, slot-major): bias, then every input row in order (`x` then `h`), plain multiply and
/// add. `slot_of(stored slot, recurrent row)` maps a row's stored slot to its accumulator slot.
fn packed_chunk(
    p: &PackedGates,
    chunk: usize,
    x: &[f32],
    h: &[f32],
    acc: &mut [f32],
    slot_of: impl Fn(usize, bool) -> usize,
) {
    let stride = p.row_stride();
    let slots = stride / PACK_CHUNK;
    let nacc = acc.len() / PACK_CHUNK;
    acc.copy_from_slice(&p.bias()[chunk * nacc * PACK_CHUNK..(chunk + 1) * nacc * PACK_CHUNK]);
    match p.values() {
        PackedView::F32(w) => packed_rows(w, |v| v, p, slots, chunk, x, h, acc, slot_of),
        PackedView::F16(w) => packed_rows(w, f16::to_f32, p, slots, chunk, x, h, acc, slot_of),
        PackedView::Bf16(w) => packed_rows(w, bf16::to_f32, p, slots, chunk, x, h, acc, slot_of),
    }
}

/// The row loop of [`packed_chunk`] over one storage type (`widen` to f32).
#[allow(clippy::too_many_arguments)]
fn packed_rows<T: Copy>(
    w: &[T],
    widen: impl Fn(T) -> f32,
    p: &PackedGates,
    slots: usize,
    chunk: usize,
    x: &[f32],
    h: &[f32],
    acc: &mut [f32],
    slot_of: impl Fn(usize, bool) -> usize,
) {
    for (j, &v) in x.iter().chain(h).enumerate() {
        let base = chunk * p.chunk_len() + j * p.row_stride();
        for s in 0..slots {
            let a = slot_of(s, j >= x.len()) * PACK_CHUNK;
            let row = &w[base + s * PACK_CHUNK..base + (s + 1) * PACK_CHUNK];
            for (o, &wu) in acc[a..a + PACK_CHUNK].iter_mut().zip(row) {
                *o += v * widen(wu);
            }
        }
    }
}

/// One fused LSTM step from packed gates (see `Kernels::lstm_step`): per chunk of
/// [`PACK_CHUNK`] hidden units, the gates accumulated in order (bias, then `[x; h]`), then
/// the cell with libm sigmoid and tanh; `c` updated, the new `h` written to `h_out`.
pub fn lstm_step(p: &PackedGates, x: &[f32], h: &[f32], c: &mut [f32], h_out: &mut [f32]) {
    p.check(GateKind::Lstm);
    let n = p.hidden();
    assert!(x.len() == p.inputs() && h.len() == n && c.len() == n && h_out.len() == n);
    let mut acc = [0.0f32; 4 * PACK_CHUNK];
    for chunk in 0..p.chunks() {
        packed_chunk(p, chunk, x, h, &mut acc, |s, _| s);
        for u in 0..PACK_CHUNK.min(n - chunk * PACK_CHUNK) {
            let j = chunk * PACK_CHUNK + u;
            let i = sigmoid(acc[u]);
            let f = sigmoid(acc[PACK_CHUNK + u]);
            let g = acc[2 * PACK_CHUNK + u].tanh();
            let o = sigmoid(acc[3 * PACK_CHUNK + u]);
            let cj = f * c[j] + i * g;
            c[j] = cj;
            h_out[j] = o * cj.tanh();
        }
    }
}

/// One fused GRU step from packed gates (see `Kernels::gru_step`): per chunk, r, z, n_x and
/// n_h accumulated in order, then `n = tanh(n_x + r n_h)`, `h_out = (1 - z) n + z h`.
pub fn gru_step(p: &PackedGates, x: &[f32], h: &[f32], h_out: &mut [f32]) {
    p.check(GateKind::Gru);
    let n = p.hidden();
    assert!(x.len() == p.inputs() && h.len() == n && h_out.len() == n);
    let mut acc = [0.0f32; 4 * PACK_CHUNK];
    for chunk in 0..p.chunks() {
        packed_chunk(p, chunk, x, h, &mut acc, |s, rec| if rec && s == 2 { 3 } else { s });
        for u in 0..PACK_CHUNK.min(n - chunk * PACK_CHUNK) {
            let j = chunk * PACK_CHUNK + u;
            let r = sigmoid(acc[u]);
            let z = sigmoid(acc[PACK_CHUNK + u]);
            let cand = (acc[2 * PACK_CHUNK + u] + r * acc[3 * PACK_CHUNK + u]).tanh();
            h_out[j] = (1.0 - z) * cand + z * h[j];
        }
    }
}

/// `y = W x + b` from a packed dense layer: per chunk of outputs, bias then `x` in order.
pub fn dense_packed(p: &PackedGates, x: &[f32], y: &mut [f32]) {
    p.check(GateKind::Dense);
    let n = p.hidden();
    assert!(x.len() == p.inputs() && y.len() == n);
    let mut acc = [0.0f32; PACK_CHUNK];
    for chunk in 0..p.chunks() {
        packed_chunk(p, chunk, x, &[], &mut acc, |s, _| s);
        let u0 = chunk * PACK_CHUNK;
        let m = PACK_CHUNK.min(n - u0);
        y[u0..u0 + m].copy_from_slice(&acc[..m]);
    }
}

/// Sparse linear blend skinning: for each vertex `v`, `out_v = (sum_k w_vk A_{j_vk}) [rest_v; 1]
/// + transl`, with `transforms` the J skinning transforms as row-major 3x4 (`[J * 12]`), `rest` and
/// `out` `[V, 3]`, `skinning` `[V, J]` (every stored weight is used, any number per vertex).
pub fn lbs(skinning: &Csr, transforms: &[f32], rest: &[f32], transl: [f32; 3], out: &mut [f32]) {
    assert!(rest.len() == skinning.rows * 3 && out.len() == rest.len(), "lbs: rest or out length");
    assert!(transforms.len() == skinning.cols * 12, "lbs: transforms length");
    for (v, (p, o)) in rest.chunks_exact(3).zip(out.chunks_exact_mut(3)).enumerate() {
        let (joints, weights) = skinning.row(v);
        let mut m = [0.0f32; 12];
        for (&j, &w) in joints.iter().zip(weights) {
            let a = &transforms[j as usize * 12..j as usize * 12 + 12];
            for k in 0..12 {
                m[k] += w * a[k];
            }
        }
        for i in 0..3 {
            o[i] = m[4 * i] * p[0]
                + m[4 * i + 1] * p[1]
                + m[4 * i + 2] * p[2]
                + m[4 * i + 3]
                + transl[i];
        }
    }
}

/// Area-weighted unit vertex normals of `positions` (`[V, 3]`) into `out` (`[V, 3]`): each
/// triangle's unnormalized normal `(b - a) x (c - a)` (its length is twice the area) is added to
/// its three vertices in triangle order, then every vertex normal is normalized; a vertex in no
/// triangle, or whose normals cancel, gets zero.
///
/// # Panics
/// If the lengths differ, are not a multiple of 3, or a triangle index is `>= V`.
pub fn vertex_normals(positions: &[f32], triangles: &[[u32; 3]], out: &mut [f32]) {
    assert!(positions.len() == out.len() && positions.len().is_multiple_of(3), "normals: lengths");
    out.fill(0.0);
    let p = |i: u32| {
        let i = i as usize * 3;
        [positions[i], positions[i + 1], positions[i + 2]]
    };
    for t in triangles {
        let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
        let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let n = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        for &i in t {
            let o = &mut out[i as usize * 3..i as usize * 3 + 3];
            for k in 0..3 {
                o[k] += n[k];
            }
        }
    }
    for o in out.chunks_exact_mut(3) {
        normalize3(o);
    }
}

/// Scales `o` (3 values) to unit length; zero when its length is zero or not finite.
#[inline]
pub fn normalize3(o: &mut [f32]) {
    let len = (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt();
    if len > 0.0 && len.is_finite() {
        for x in o.iter_mut() {
            *x /= len;
        }
    } else {
        o.fill(0.0);
    }
}

#[cfg(test)]
mod recurrent_cell_tests {
    use super::*;

    /// f64 LSTM cell written from the equations, independent of the f32 kernel.
    fn lstm_f64(gates: &[f64], c: &mut [f64], h: &mut [f64]) {
        let n = h.len();
        let s = |x: f64| 1.0 / (1.0 + (-x).exp());
        for j in 0..n {
            let (i, f, g, o) =
                (s(gates[j]), s(gates[n + j]), gates[2 * n + j].tanh(), s(gates[3 * n + j]));
            c[j] = f * c[j] + i * g;
            h[j] = o * c[j].tanh();
        }
    }

    fn pseudo(seed: u32, n: usize, scale: f32) -> Vec<f32> {
        let mut s = seed.wrapping_mul(2654435761).wrapping_add(12345);
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                (s as f32 / u32::MAX as f32 * 2.0 - 1.0) * scale
            })
            .collect()
    }

    #[test]
    fn lstm_cell_matches_the_equations() {
        let n = 7;
        let (gx, gh, b) = (pseudo(1, 4 * n, 3.0), pseudo(2, 4 * n, 3.0), pseudo(3, 4 * n, 1.0));
        let (mut c, mut h) = (pseudo(4, n, 1.0), pseudo(5, n, 1.0));
        let gates: Vec<f64> =
            (0..4 * n).map(|k| gx[k] as f64 + gh[k] as f64 + b[k] as f64).collect();
        let mut c64: Vec<f64> = c.iter().map(|&v| v as f64).collect();
        let mut h64: Vec<f64> = h.iter().map(|&v| v as f64).collect();
        lstm_cell(&gx, &gh, &b, &mut c, &mut h);
        lstm_f64(&gates, &mut c64, &mut h64);
        for j in 0..n {
            assert!((c[j] as f64 - c64[j]).abs() < 1e-6 && (h[j] as f64 - h64[j]).abs() < 1e-6);
        }
    }

    #[test]
    fn gru_cell_matches_the_equations() {
        let n = 5;
        let (gx, gh) = (pseudo(6, 3 * n, 3.0), pseudo(7, 3 * n, 3.0));
        let (bi, bh) = (pseudo(8, 3 * n, 1.0), pseudo(9, 3 * n, 1.0));
        let mut h = pseudo(10, n, 1.0);
        let h0: Vec<f64> = h.iter().map(|&v| v as f64).collect();
        gru_cell(&gx, &gh, &bi, &bh, &mut h);
        let s = |x: f64| 1.0 / (1.0 + (-x).exp());
        let wide = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
        let (gx, gh, bi, bh) = (wide(&gx), wide(&gh), wide(&bi), wide(&bh));
        for j in 0..n {
            let r = s(gx[j] + bi[j] + gh[j] + bh[j]);
            let z = s(gx[n + j] + bi[n + j] + gh[n + j] + bh[n + j]);
            let cand = (gx[2 * n + j] + bi[2 * n + j] + r * (gh[2 * n + j] + bh[2 * n + j])).tanh();
            let expected = (1.0 - z) * cand + z * h0[j];
            assert!((h[j] as f64 - expected).abs() < 1e-6, "{j}: {} vs {expected}", h[j]);
        }
    }

    #[test]
    fn sigmoid_saturates_without_nan() {
        assert_eq!(sigmoid(-1000.0), 0.0);
        assert_eq!(sigmoid(1000.0), 1.0);
        assert!((sigmoid(0.0) - 0.5).abs() < 1e-7);
    }
}
