//! The scalar reference of the fused Chebyshev kernels, which the SIMD levels are tested
//! against; its dense step adds in the bf16 mode's order (pairs of input channels, odd channel
//! first, two accumulators by pair parity) in both modes.

use super::{
    round_bf16, ChebRows, DenseArgs, DenseWeights, RecArgs, SerArgs, Subtract, UpArgs, MAX_CH,
    ROW_UNIT,
};

pub(super) fn scalar_dense_rows(args: DenseArgs<'_, '_>, ci: usize, co: usize) {
    let DenseArgs { x, w, y, .. } = args;
    for (xr, yr) in x.chunks_exact(ci).zip(y.chunks_exact_mut(co)) {
        yr.fill(0.0);
        scalar_dense(xr, w, ci, co, yr);
    }
}

/// Sparse row sum `sum_e val_e s[col_e]` of `ch` channels into `acc` (scalar reference).
fn scalar_sparse(
    op: ChebRows<'_>,
    first: usize,
    deg: usize,
    s: &[f32],
    ch: usize,
    acc: &mut [f32],
) {
    acc[..ch].fill(0.0);
    for e in first..first + deg {
        let (u, val) = (op.offs[e] as usize / ROW_UNIT, op.vals[e]);
        for (o, si) in acc[..ch].iter_mut().zip(&s[u * ch..(u + 1) * ch]) {
            *o += val * si;
        }
    }
}

/// `acc[..co] += t W` in the kernels' order (pairs of input channels, odd first, two
/// accumulators by pair parity, summed at the end); bf16 mode rounds `t` first.
fn scalar_dense(t: &[f32], w: DenseWeights<'_>, ci: usize, co: usize, acc: &mut [f32]) {
    let mut part = [[0.0f32; MAX_CH]; 2];
    part[0][..co].copy_from_slice(&acc[..co]);
    for c2 in 0..ci / 2 {
        let p = &mut part[c2 % 2];
        for c in [2 * c2 + 1, 2 * c2] {
            match w {
                DenseWeights::F32(w) => {
                    let tc = t[c];
                    for (o, wv) in p[..co].iter_mut().zip(&w[c * co..(c + 1) * co]) {
                        *o += tc * wv;
                    }
                }
                DenseWeights::Bf16Pairs(w) => {
                    let tc = round_bf16(t[c]);
                    let shift = if c % 2 == 1 { 0 } else { 16 };
                    for (o, &pair) in p[..co].iter_mut().zip(&w[c2 * co..(c2 + 1) * co]) {
                        let wv = f32::from_bits((pair << shift) & 0xffff_0000);
                        // Exact product of two bf16 values: the same as a fused multiply-add.
                        *o += tc * wv;
                    }
                }
            }
        }
    }
    for (o, (a, b)) in acc[..co].iter_mut().zip(part[0].iter().zip(&part[1])) {
        *o = a + b;
    }
}

pub(super) fn scalar_recurrence(args: RecArgs<'_, '_>, ci: usize, co: usize) {
    let RecArgs { op, a, p1, p2, mut cur, w, y, relu } = args;
    let (mut t, mut acc) = ([0.0f32; MAX_CH], [0.0f32; MAX_CH]);
    for g in op.groups {
        for (i, &r) in op.order[g.start..g.end].iter().enumerate() {
            let r = r as usize;
            scalar_sparse(op, g.first + i * g.degree, g.degree, p1, ci, &mut t);
            for (c, tv) in t[..ci].iter_mut().enumerate() {
                *tv = match p2 {
                    Some(p2) => a * *tv - p2[r * ci + c],
                    None => a * *tv,
                };
            }
            if let Some(cur) = cur.as_deref_mut() {
                cur[r * ci..(r + 1) * ci].copy_from_slice(&t[..ci]);
            }
            let yr = &mut y[r * co..(r + 1) * co];
            acc[..co].copy_from_slice(yr);
            scalar_dense(&t, w, ci, co, &mut acc);
            for (o, v) in yr.iter_mut().zip(&acc[..co]) {
                *o = if relu { v.max(0.0) } else { *v };
            }
        }
    }
}

pub(super) fn scalar_series(args: SerArgs<'_, '_>, ci: usize, co: usize) {
    let SerArgs { op, a, n1, n2, bias, x, w, out, relu } = args;
    let mut acc = [0.0f32; MAX_CH];
    for g in op.groups {
        for (i, &r) in op.order[g.start..g.end].iter().enumerate() {
            let r = r as usize;
            match n1 {
                Some(n1) => {
                    scalar_sparse(op, g.first + i * g.degree, g.degree, n1, co, &mut acc);
                    acc[..co].iter_mut().for_each(|v| *v *= a);
                }
                None => acc[..co].fill(0.0),
            }
            if let Some(n2) = n2 {
                for (v, p) in acc[..co].iter_mut().zip(&n2[r * co..(r + 1) * co]) {
                    *v -= p;
                }
            }
            if let Some(b) = bias {
                for (v, p) in acc[..co].iter_mut().zip(b) {
                    *v += p;
                }
            }
            scalar_dense(&x[r * ci..(r + 1) * ci], w, ci, co, &mut acc);
            for (o, v) in out[r * co..(r + 1) * co].iter_mut().zip(&acc[..co]) {
                *o = if relu { v.max(0.0) } else { *v };
            }
        }
    }
}

pub(super) fn scalar_upsampled_series(args: UpArgs<'_, '_>, co: usize) {
    let UpArgs { op, up, a, n1, n2, bias, z, z_stride, out, rows, relu, .. } = args;
    let (mut acc, mut lifted) = ([0.0f32; MAX_CH], [0.0f32; MAX_CH]);
    for g in op.groups {
        let (start, end) = (g.start.max(rows.start), g.end.min(rows.end));
        for pos in start..end {
            let (r, i) = (op.order[pos] as usize, pos - g.start);
            // SAFETY: `r < V` (a `ChebRows` order is a permutation of `0..V`) and `out` holds
            // `V * co` values; this call alone touches row `r` (the `UpArgs` contract).
            let out_row = unsafe { std::slice::from_raw_parts_mut(out.add(r * co), co) };
            match n1 {
                Some(n1) => {
                    scalar_sparse(op, g.first + i * g.degree, g.degree, n1, co, &mut acc);
                    acc[..co].iter_mut().for_each(|v| *v *= a);
                }
                None => acc[..co].fill(0.0),
            }
            let n2row = match n2 {
                Subtract::Nothing => None,
                Subtract::Signal(n2) => Some(&n2[r * co..(r + 1) * co]),
                Subtract::InPlace => Some(&*out_row),
            };
            if let Some(n2row) = n2row {
                for (v, p) in acc[..co].iter_mut().zip(n2row) {
                    *v -= p;
                }
            }
            lifted[..co].fill(0.0);
            for e in pos * up.degree..(pos + 1) * up.degree {
                let (u, val) = (up.offs[e] as usize / ROW_UNIT, up.vals[e]);
                for (o, zi) in lifted[..co].iter_mut().zip(&z[u * z_stride..u * z_stride + co]) {
                    *o += val * zi;
                }
            }
            for (v, l) in acc[..co].iter_mut().zip(&lifted[..co]) {
                *v += l;
            }
            if let Some(b) = bias {
                for (v, p) in acc[..co].iter_mut().zip(b) {
                    *v += p;
                }
            }
            for (o, v) in out_row.iter_mut().zip(&acc[..co]) {
                *o = if relu { v.max(0.0) } else { *v };
            }
        }
    }
}
