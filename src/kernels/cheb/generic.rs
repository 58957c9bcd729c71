//! The generic bodies of the fused Chebyshev kernels, as macros that each level module
//! (`avx512`, `avx512bf16`, `avx2`, `neon`) expands with its own `#[target_feature]`
//! primitives: `cheb_level!` (the kernels), `emulated_dense_bf16!` (the bf16 pair step by
//! f32 FMAs) and `rowwise_dense_bf16_rows!`.

/// `body` 16 times with `$q` bound to 0, 1, .., 15 (a constant in each copy).
macro_rules! unroll16 {
    ($q:ident, $body:block) => {
        unroll16!(@ $q, $body, 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15)
    };
    (@ $q:ident, $body:block, $($n:literal)*) => {
        $({
            let $q: usize = $n;
            $body
        })*
    };
}

/// The fused kernels of one SIMD level; the level module imports `V`, `L`, `zero`, `splat`,
/// `load`, `store`, `fma`, `mul`, `sub`, `add`, `max` from the kernel level of the same ISA
/// (`kernels::avx512`, `avx2`, `neon`), defines `widen_pairs` and `dense_bf16` (the bf16 pair
/// step) and invokes this with its feature string.
macro_rules! cheb_level {
    ($feat:literal) => {
        use super::{DenseArgs, DenseWeights, RecArgs, SerArgs, UpArgs, MAX_CH, ROW_UNIT};

        /// Sparse row sum of `NV` vectors per row of `s` (`CH` channels); `offs` are the
        /// entries' row offsets (`column * ROW_UNIT`).
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn sparse<const CH: usize>(
            offs: *const u32,
            vals: *const f32,
            deg: usize,
            s: *const f32,
        ) -> [V; MAX_CH / L] {
            // Two partial sums (even and odd entries) halve the FMA latency chain.
            let mut acc = [zero(); MAX_CH / L];
            let mut odd = [zero(); MAX_CH / L];
            let mut e = 0;
            while e + 2 <= deg {
                let (u0, u1) = (*offs.add(e) as usize, *offs.add(e + 1) as usize);
                let (a0, a1) = (splat(*vals.add(e)), splat(*vals.add(e + 1)));
                let (r0, r1) = (s.add(u0 * (CH / ROW_UNIT)), s.add(u1 * (CH / ROW_UNIT)));
                for j in 0..CH / L {
                    acc[j] = fma(a0, load(r0.add(j * L)), acc[j]);
                    odd[j] = fma(a1, load(r1.add(j * L)), odd[j]);
                }
                e += 2;
            }
            if e < deg {
                let u = *offs.add(e) as usize;
                let a = splat(*vals.add(e));
                let row = s.add(u * (CH / ROW_UNIT));
                for j in 0..CH / L {
                    acc[j] = fma(a, load(row.add(j * L)), acc[j]);
                }
            }
            for j in 0..CH / L {
                acc[j] = add(acc[j], odd[j]);
            }
            acc
        }

        /// Weight vectors kept in registers across the rows (when they fit).
        const WREG: usize = 16;

        /// The dense weights, loaded into `WREG` vectors when `CI x CO` fits (f32: `CI CO / L`
        /// vectors, bf16 pairs: half that), else left in memory.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn preload<const CI: usize, const CO: usize>(w: DenseWeights<'_>) -> [V; WREG] {
            let mut r = [zero(); WREG];
            match w {
                DenseWeights::F32(w) if CI * CO / L <= WREG => {
                    for (i, v) in r.iter_mut().enumerate().take(CI * CO / L) {
                        *v = load(w.as_ptr().add(i * L));
                    }
                }
                DenseWeights::Bf16Pairs(w) if CI * CO / 2 / L <= WREG => {
                    for (i, v) in r.iter_mut().enumerate().take(CI * CO / 2 / L) {
                        *v = load(w.as_ptr().add(i * L) as *const f32);
                    }
                }
                _ => {}
            }
            r
        }

        /// `acc += t W` for one row (`t` in memory, `CI` values). f32: four accumulators by
        /// input channel modulo 4; bf16: the `vdpbf16ps` order (see the module docs).
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn dense<const CI: usize, const CO: usize, const BF: bool>(
            t: *const f32,
            w: DenseWeights<'_>,
            wreg: &[V; WREG],
            acc: &mut [V; MAX_CH / L],
        ) {
            // `BF` (fixed per instance) removes the other arm from each instance's loop.
            match (BF, w) {
                (false, DenseWeights::F32(w)) => {
                    let wp = w.as_ptr();
                    let mut part = [[zero(); MAX_CH / L]; 3];
                    for c4 in 0..CI / 4 {
                        for q in 0..4 {
                            let c = 4 * c4 + q;
                            let b = splat(*t.add(c));
                            for j in 0..CO / L {
                                let wv = if CI * CO / L <= WREG {
                                    wreg[c * (CO / L) + j]
                                } else {
                                    load(wp.add(c * CO + j * L))
                                };
                                if q == 0 {
                                    acc[j] = fma(b, wv, acc[j]);
                                } else {
                                    part[q - 1][j] = fma(b, wv, part[q - 1][j]);
                                }
                            }
                        }
                    }
                    for j in 0..CO / L {
                        acc[j] = add(add(acc[j], part[0][j]), add(part[1][j], part[2][j]));
                    }
                }
                (true, DenseWeights::Bf16Pairs(w)) => {
                    let mut part = [zero(); MAX_CH / L];
                    dense_bf16::<CI, CO>(t, w.as_ptr(), wreg, acc, &mut part);
                    for j in 0..CO / L {
                        acc[j] = add(acc[j], part[j]);
                    }
                }
                // Unreachable: the callers pick `BF` from the weights' variant.
                _ => {}
            }
        }

        /// `R` rows of one degree group at once, f32 weights (their sparse sums, `t` and dense
        /// products interleave: independent chains per row). `rows` are the row ids, `cols` /
        /// `vals` the rows' `R * deg` entries; `tbuf` holds `R * MAX_CH` values.
        #[target_feature(enable = $feat)]
        #[inline]
        #[allow(clippy::too_many_arguments)]
        unsafe fn rec_block<const CI: usize, const CO: usize, const R: usize, const D: usize>(
            rows: *const u32,
            offs: *const u32,
            vals: *const f32,
            deg: usize,
            p1: *const f32,
            p2: Option<*const f32>,
            cur: Option<*mut f32>,
            av: V,
            w: *const f32,
            wreg: &[V; WREG],
            tbuf: *mut f32,
            yp: *mut f32,
            relu: bool,
        ) {
            // A fixed degree (`D > 0`) unrolls the entry loop.
            let deg = if D > 0 { D } else { deg };
            let mut r = [0usize; R];
            for (i, ri) in r.iter_mut().enumerate() {
                *ri = *rows.add(i) as usize;
            }
            // Sparse sums, two partial sums (even and odd entries) per row.
            let mut s = [[zero(); MAX_CH / L]; R];
            let mut so = [[zero(); MAX_CH / L]; R];
            let mut e = 0;
            while e + 2 <= deg {
                for i in 0..R {
                    let (c, v) = (offs.add(i * deg + e), vals.add(i * deg + e));
                    let (u0, u1) =
                        (*c as usize * (CI / ROW_UNIT), *c.add(1) as usize * (CI / ROW_UNIT));
                    let (a0, a1) = (splat(*v), splat(*v.add(1)));
                    for j in 0..CI / L {
                        s[i][j] = fma(a0, load(p1.add(u0 + j * L)), s[i][j]);
                        so[i][j] = fma(a1, load(p1.add(u1 + j * L)), so[i][j]);
                    }
                }
                e += 2;
            }
            if e < deg {
                for i in 0..R {
                    let u = *offs.add(i * deg + e) as usize * (CI / ROW_UNIT);
                    let a = splat(*vals.add(i * deg + e));
                    for j in 0..CI / L {
                        s[i][j] = fma(a, load(p1.add(u + j * L)), s[i][j]);
                    }
                }
            }
            // t = a (L p1) - p2, stored to `cur` (or `tbuf`): the dense product broadcasts it
            // from memory.
            let mut tp = [tbuf; R];
            for i in 0..R {
                tp[i] = match cur {
                    Some(c) => c.add(r[i] * CI),
                    None => tbuf.add(i * MAX_CH),
                };
                for j in 0..CI / L {
                    let sum = add(s[i][j], so[i][j]);
                    let t = match p2 {
                        Some(p2) => fma(av, sum, sub(zero(), load(p2.add(r[i] * CI + j * L)))),
                        None => mul(av, sum),
                    };
                    if cur.is_some() {
                        store(tp[i].add(j * L), t);
                    } else {
                        // Volatile: LLVM would otherwise forward the buffer into shuffles
                        // (port 5, measured slower than broadcast loads). `tbuf` is a vector
                        // array and `i * MAX_CH` floats a whole number of vectors: aligned.
                        core::ptr::write_volatile(tp[i].add(j * L) as *mut V, t);
                    }
                }
            }
            // y += t W: two accumulators per row (even / odd input channels).
            let mut acc = [[zero(); MAX_CH / L]; R];
            let mut part = [[zero(); MAX_CH / L]; R];
            for i in 0..R {
                for j in 0..CO / L {
                    acc[i][j] = load(yp.add(r[i] * CO + j * L));
                }
            }
            for base in (0..CI).step_by(16) {
                // Unrolled by hand (LLVM keeps the loop otherwise, and `wreg` on the stack).
                unroll16!(q, {
                    let c = base + q;
                    for i in 0..R {
                        let b = splat(*tp[i].add(c));
                        for j in 0..CO / L {
                            let wv = if CI * CO / L <= WREG {
                                wreg[c * (CO / L) + j]
                            } else {
                                load(w.add(c * CO + j * L))
                            };
                            if q % 2 == 0 {
                                acc[i][j] = fma(b, wv, acc[i][j]);
                            } else {
                                part[i][j] = fma(b, wv, part[i][j]);
                            }
                        }
                    }
                });
            }
            for i in 0..R {
                for j in 0..CO / L {
                    let v = add(acc[i][j], part[i][j]);
                    let v = if relu { max(v, zero()) } else { v };
                    store(yp.add(r[i] * CO + j * L), v);
                }
            }
        }

        /// `recurrence` with f32 weights, `ROWS` rows per step (then one at a time).
        #[target_feature(enable = $feat)]
        unsafe fn recurrence_rows<const CI: usize, const CO: usize>(args: RecArgs<'_, '_>) {
            let RecArgs { op, a, p1, p2, cur, w, y, relu } = args;
            let DenseWeights::F32(w) = w else { return };
            let (p1, yp) = (p1.as_ptr(), y.as_mut_ptr());
            let p2 = p2.map(|p| p.as_ptr());
            let cur = cur.map(|c| c.as_mut_ptr());
            let (cols, vals, order) = (op.offs.as_ptr(), op.vals.as_ptr(), op.order.as_ptr());
            let av = splat(a);
            let wreg = preload::<CI, CO>(DenseWeights::F32(w));
            let w = w.as_ptr();
            // Vectors, so that each row's part is aligned for the volatile stores.
            let mut tbuf = [zero(); MAX_CH / L * ROWS];
            let tb = tbuf.as_mut_ptr() as *mut f32;
            for g in op.groups {
                let d = g.degree;
                let mut pos = g.start;
                macro_rules! blocks {
                    ($r:expr, $d:expr) => {
                        while g.end - pos >= $r {
                            let e = g.first + (pos - g.start) * d;
                            let (c, v) = (cols.add(e), vals.add(e));
                            rec_block::<CI, CO, { $r }, { $d }>(
                                order.add(pos),
                                c,
                                v,
                                d,
                                p1,
                                p2,
                                cur,
                                av,
                                w,
                                &wreg,
                                tb,
                                yp,
                                relu,
                            );
                            pos += $r;
                        }
                    };
                }
                // Mesh operators: mostly 5 to 7 entries per row (the diagonal included).
                match d {
                    5 => blocks!(ROWS, 5),
                    6 => blocks!(ROWS, 6),
                    7 => blocks!(ROWS, 7),
                    _ => blocks!(ROWS, 0),
                }
                blocks!(1, 0);
            }
        }

        /// See `super::recurrence_step`.
        #[target_feature(enable = $feat)]
        pub(super) unsafe fn recurrence<const CI: usize, const CO: usize>(args: RecArgs<'_, '_>) {
            match args.w {
                DenseWeights::F32(_) if ROWS > 1 => recurrence_rows::<CI, CO>(args),
                DenseWeights::F32(_) => recurrence_w::<CI, CO, false>(args),
                DenseWeights::Bf16Pairs(_) => recurrence_w::<CI, CO, true>(args),
            }
        }

        /// `recurrence` for one weight variant (`BF`: bf16 pairs).
        #[target_feature(enable = $feat)]
        unsafe fn recurrence_w<const CI: usize, const CO: usize, const BF: bool>(
            args: RecArgs<'_, '_>,
        ) {
            let RecArgs { op, a, p1, p2, cur, w, y, relu } = args;
            let (p1, yp) = (p1.as_ptr(), y.as_mut_ptr());
            let p2 = p2.map(|p| p.as_ptr());
            let cur = cur.map(|c| c.as_mut_ptr());
            let (cols, vals, order) = (op.offs.as_ptr(), op.vals.as_ptr(), op.order.as_ptr());
            let av = splat(a);
            let wreg = preload::<CI, CO>(w);
            let mut tbuf = [0.0f32; MAX_CH];
            for g in op.groups {
                for pos in g.start..g.end {
                    let r = *order.add(pos) as usize;
                    let e = g.first + (pos - g.start) * g.degree;
                    let s = sparse::<CI>(cols.add(e), vals.add(e), g.degree, p1);
                    let tp = match cur {
                        Some(c) => c.add(r * CI),
                        None => tbuf.as_mut_ptr(),
                    };
                    for j in 0..CI / L {
                        let t = match p2 {
                            Some(p2) => fma(av, s[j], sub(zero(), load(p2.add(r * CI + j * L)))),
                            None => mul(av, s[j]),
                        };
                        store(tp.add(j * L), t);
                    }
                    let yr = yp.add(r * CO);
                    let mut acc = [zero(); MAX_CH / L];
                    for j in 0..CO / L {
                        acc[j] = load(yr.add(j * L));
                    }
                    dense::<CI, CO, BF>(tp, w, &wreg, &mut acc);
                    for j in 0..CO / L {
                        let v = if relu { max(acc[j], zero()) } else { acc[j] };
                        store(yr.add(j * L), v);
                    }
                }
            }
        }

        /// See `super::series_step`.
        #[target_feature(enable = $feat)]
        pub(super) unsafe fn series<const CI: usize, const CO: usize>(args: SerArgs<'_, '_>) {
            match args.w {
                DenseWeights::F32(_) => series_w::<CI, CO, false>(args),
                DenseWeights::Bf16Pairs(_) => series_w::<CI, CO, true>(args),
            }
        }

        /// `series` for one weight variant (`BF`: bf16 pairs).
        #[target_feature(enable = $feat)]
        unsafe fn series_w<const CI: usize, const CO: usize, const BF: bool>(
            args: SerArgs<'_, '_>,
        ) {
            let SerArgs { op, a, n1, n2, bias, x, w, out, relu } = args;
            let (xp, op_out) = (x.as_ptr(), out.as_mut_ptr());
            let (n1, n2) = (n1.map(|p| p.as_ptr()), n2.map(|p| p.as_ptr()));
            let (cols, vals, order) = (op.offs.as_ptr(), op.vals.as_ptr(), op.order.as_ptr());
            let av = splat(a);
            let wreg = preload::<CI, CO>(w);
            let mut bv = [zero(); MAX_CH / L];
            if let Some(b) = bias {
                for j in 0..CO / L {
                    bv[j] = load(b.as_ptr().add(j * L));
                }
            }
            for g in op.groups {
                for pos in g.start..g.end {
                    let r = *order.add(pos) as usize;
                    let mut acc = match n1 {
                        Some(n1) => {
                            let e = g.first + (pos - g.start) * g.degree;
                            let mut s = sparse::<CO>(cols.add(e), vals.add(e), g.degree, n1);
                            for j in 0..CO / L {
                                s[j] = mul(av, s[j]);
                            }
                            s
                        }
                        None => [zero(); MAX_CH / L],
                    };
                    for j in 0..CO / L {
                        if let Some(n2) = n2 {
                            acc[j] = sub(acc[j], load(n2.add(r * CO + j * L)));
                        }
                        acc[j] = add(acc[j], bv[j]);
                    }
                    dense::<CI, CO, BF>(xp.add(r * CI), w, &wreg, &mut acc);
                    let orow = op_out.add(r * CO);
                    for j in 0..CO / L {
                        let v = if relu { max(acc[j], zero()) } else { acc[j] };
                        store(orow.add(j * L), v);
                    }
                }
            }
        }

        /// Rows per block of `dense_block`.
        const DENSE_ROWS: usize = 4;

        /// `y = x W` for `R` rows from zero, f32 weights: two accumulators per row (even and
        /// odd input channels) and `R` rows interleaved, so that `2 R` independent chains hide
        /// the FMA latency with one add per row (`dense`'s four accumulators need three).
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn dense_block<const CI: usize, const CO: usize, const R: usize>(
            x: *const f32,
            w: *const f32,
            wreg: &[V; WREG],
            y: *mut f32,
        ) {
            let mut acc = [[[zero(); MAX_CH / L]; 2]; R];
            for base in (0..CI).step_by(16) {
                // Unrolled by hand (LLVM keeps the loop otherwise, and `wreg` on the stack).
                unroll16!(q, {
                    let c = base + q;
                    for i in 0..R {
                        let b = splat(*x.add(i * CI + c));
                        for j in 0..CO / L {
                            let wv = if CI * CO / L <= WREG {
                                wreg[c * (CO / L) + j]
                            } else {
                                load(w.add(c * CO + j * L))
                            };
                            acc[i][q % 2][j] = fma(b, wv, acc[i][q % 2][j]);
                        }
                    }
                });
            }
            for i in 0..R {
                for j in 0..CO / L {
                    store(y.add(i * CO + j * L), add(acc[i][0][j], acc[i][1][j]));
                }
            }
        }

        /// See `super::dense_product`: f32 weights in registers, `DENSE_ROWS` rows per block
        /// (then one at a time); bf16 pairs by the level's `dense_bf16_rows`.
        #[target_feature(enable = $feat)]
        pub(super) unsafe fn dense_rows<const CI: usize, const CO: usize>(args: DenseArgs<'_, '_>) {
            let DenseArgs { x, n, w, y } = args;
            let (xp, yp) = (x.as_ptr(), y.as_mut_ptr());
            let wf = match w {
                DenseWeights::F32(wf) => wf,
                DenseWeights::Bf16Pairs(wb) => {
                    return dense_bf16_rows::<CI, CO>(xp, n, wb.as_ptr(), yp);
                }
            };
            let wreg = preload::<CI, CO>(w);
            let mut r = 0;
            while r + DENSE_ROWS <= n {
                dense_block::<CI, CO, DENSE_ROWS>(
                    xp.add(r * CI),
                    wf.as_ptr(),
                    &wreg,
                    yp.add(r * CO),
                );
                r += DENSE_ROWS;
            }
            for r in r..n {
                let mut acc = [zero(); MAX_CH / L];
                dense::<CI, CO, false>(xp.add(r * CI), w, &wreg, &mut acc);
                for j in 0..CO / L {
                    store(yp.add(r * CO + j * L), acc[j]);
                }
            }
        }

        /// `R` rows of one degree group of `upsampled_series`: `D` (fixed when > 0, else `deg`)
        /// operator entries and `DU` (likewise, else `du`) up-sampling entries per row.
        #[target_feature(enable = $feat)]
        #[inline]
        #[allow(clippy::too_many_arguments)]
        unsafe fn up_block<
            const CO: usize,
            const R: usize,
            const D: usize,
            const DU: usize,
            const ZS: bool,
        >(
            rows: *const u32,
            cols: *const u32,
            vals: *const f32,
            deg: usize,
            ucols: *const u32,
            uvals: *const f32,
            du: usize,
            n1: Option<*const f32>,
            n2: Option<*const f32>,
            z: *const f32,
            zs: usize,
            av: V,
            bv: &[V; MAX_CH / L],
            out: *mut f32,
            relu: bool,
        ) {
            let deg = if n1.is_none() {
                0
            } else if D > 0 {
                D
            } else {
                deg
            };
            let du = if DU > 0 { DU } else { du };
            let mut r = [0usize; R];
            for (i, ri) in r.iter_mut().enumerate() {
                *ri = *rows.add(i) as usize;
            }
            // Operator sums in two partial sums (even and odd entries), up-sampling in a third.
            let mut s = [[zero(); MAX_CH / L]; R];
            let mut so = [[zero(); MAX_CH / L]; R];
            let mut su = [[zero(); MAX_CH / L]; R];
            if let Some(n1) = n1 {
                let mut e = 0;
                while e + 2 <= deg {
                    for i in 0..R {
                        let (c, v) = (cols.add(i * deg + e), vals.add(i * deg + e));
                        let u0 = *c as usize * (CO / ROW_UNIT);
                        let u1 = *c.add(1) as usize * (CO / ROW_UNIT);
                        let (a0, a1) = (splat(*v), splat(*v.add(1)));
                        for j in 0..CO / L {
                            s[i][j] = fma(a0, load(n1.add(u0 + j * L)), s[i][j]);
                            so[i][j] = fma(a1, load(n1.add(u1 + j * L)), so[i][j]);
                        }
                    }
                    e += 2;
                }
                if e < deg {
                    for i in 0..R {
                        let u = *cols.add(i * deg + e) as usize * (CO / ROW_UNIT);
                        let a = splat(*vals.add(i * deg + e));
                        for j in 0..CO / L {
                            s[i][j] = fma(a, load(n1.add(u + j * L)), s[i][j]);
                        }
                    }
                }
            }
            for e in 0..du {
                for i in 0..R {
                    // `ZS`: rows of `z` are `CO` apart (the decoder's case), else `zs`.
                    let off = *ucols.add(i * du + e) as usize;
                    let u = if ZS { off * (CO / ROW_UNIT) } else { off / ROW_UNIT * zs };
                    let a = splat(*uvals.add(i * du + e));
                    for j in 0..CO / L {
                        su[i][j] = fma(a, load(z.add(u + j * L)), su[i][j]);
                    }
                }
            }
            for i in 0..R {
                let orow = out.add(r[i] * CO);
                for j in 0..CO / L {
                    let mut acc = mul(av, add(s[i][j], so[i][j]));
                    if let Some(n2) = n2 {
                        acc = sub(acc, load(n2.add(r[i] * CO + j * L)));
                    }
                    let v = add(add(acc, su[i][j]), bv[j]);
                    let v = if relu { max(v, zero()) } else { v };
                    store(orow.add(j * L), v);
                }
            }
        }

        /// See `super::upsampled_series_step`: `ROWS` rows per step (then one at a time).
        #[target_feature(enable = $feat)]
        pub(super) unsafe fn upsampled_series<const CO: usize>(args: UpArgs<'_, '_>) {
            let UpArgs { op, up, a, n1, n2, bias, z, z_stride, out, rows, relu, .. } = args;
            let (zp, op_out) = (z.as_ptr(), out);
            let n1 = n1.map(|p| p.as_ptr());
            // In place, each row's previous value is read before the row is stored.
            let n2 = match n2 {
                super::Subtract::Nothing => None,
                super::Subtract::Signal(p) => Some(p.as_ptr()),
                super::Subtract::InPlace => Some(op_out as *const f32),
            };
            let (cols, vals, order) = (op.offs.as_ptr(), op.vals.as_ptr(), op.order.as_ptr());
            let (ucols, uvals, du) = (up.offs.as_ptr(), up.vals.as_ptr(), up.degree);
            let av = splat(a);
            let mut bv = [zero(); MAX_CH / L];
            if let Some(b) = bias {
                for j in 0..CO / L {
                    bv[j] = load(b.as_ptr().add(j * L));
                }
            }
            for g in op.groups {
                let d = g.degree;
                // The group's positions within this call's `rows`.
                let (mut pos, end) = (g.start.max(rows.start), g.end.min(rows.end));
                if pos >= end {
                    continue;
                }
                macro_rules! blocks {
                    ($r:expr, $d:expr, $du:expr, $zs:expr) => {
                        while end - pos >= $r {
                            let e = g.first + (pos - g.start) * d;
                            up_block::<CO, { $r }, { $d }, { $du }, { $zs }>(
                                order.add(pos),
                                cols.add(e),
                                vals.add(e),
                                d,
                                ucols.add(pos * du),
                                uvals.add(pos * du),
                                du,
                                n1,
                                n2,
                                zp,
                                z_stride,
                                av,
                                &bv,
                                op_out,
                                relu,
                            );
                            pos += $r;
                        }
                    };
                }
                // Mesh operators: mostly 5 to 7 entries per row; barycentric up-sampling: 3;
                // the decoder's `z` rows are `CO` apart.
                if z_stride == CO {
                    match (d, du) {
                        (5, 3) => blocks!(ROWS, 5, 3, true),
                        (6, 3) => blocks!(ROWS, 6, 3, true),
                        (7, 3) => blocks!(ROWS, 7, 3, true),
                        _ => blocks!(ROWS, 0, 0, true),
                    }
                    blocks!(1, 0, 0, true);
                } else {
                    blocks!(ROWS, 0, 0, false);
                    blocks!(1, 0, 0, false);
                }
            }
        }
    };
}

/// The bf16 pair step emulated with f32 FMAs (identical numbers to `vdpbf16ps` for normal
/// values): per pair `c2`, the odd channel's product first, then the even one's, into the
/// accumulator of the pair's parity. `round` rounds one lane vector of `t` to bf16.
macro_rules! emulated_dense_bf16 {
    ($feat:literal) => {
        /// `acc`/`part` `+= round_bf16(t) W` with `W` as bf16 pairs, emulated.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn dense_bf16<const CI: usize, const CO: usize>(
            t: *const f32,
            w: *const u32,
            wreg: &[V; 16],
            acc: &mut [V; MAX_CH / L],
            part: &mut [V; MAX_CH / L],
        ) {
            let mut tb = [0.0f32; MAX_CH];
            for c in 0..CI {
                tb[c] = super::round_bf16(*t.add(c));
            }
            for c2 in 0..CI / 2 {
                let (bo, be) = (splat(tb[2 * c2 + 1]), splat(tb[2 * c2]));
                for j in 0..CO / L {
                    let (wo, we) = if CI * CO / 2 / L <= 16 {
                        widen_pairs(wreg[c2 * (CO / L) + j])
                    } else {
                        widen_pairs(load(w.add(c2 * CO + j * L) as *const f32))
                    };
                    if c2 % 2 == 0 {
                        acc[j] = fma(be, we, fma(bo, wo, acc[j]));
                    } else {
                        part[j] = fma(be, we, fma(bo, wo, part[j]));
                    }
                }
            }
        }
    };
}

/// A level's `dense_bf16` row by row over `n` rows, as a function `$name` (the default
/// `dense_bf16_rows`).
macro_rules! rowwise_dense_bf16_rows {
    ($feat:literal, $name:ident) => {
        /// `y = round_bf16(x) W` for `n` rows (`dense_product`'s bf16 case), row by row.
        #[target_feature(enable = $feat)]
        unsafe fn $name<const CI: usize, const CO: usize>(
            x: *const f32,
            n: usize,
            w: *const u32,
            y: *mut f32,
        ) {
            let mut wreg = [zero(); 16];
            if CI * CO / 2 / L <= 16 {
                for (i, v) in wreg.iter_mut().enumerate().take(CI * CO / 2 / L) {
                    *v = load(w.add(i * L) as *const f32);
                }
            }
            for r in 0..n {
                let (mut acc, mut part) = ([zero(); MAX_CH / L], [zero(); MAX_CH / L]);
                dense_bf16::<CI, CO>(x.add(r * CI), w, &wreg, &mut acc, &mut part);
                for j in 0..CO / L {
                    store(y.add(r * CO + j * L), add(acc[j], part[j]));
                }
            }
        }
    };
}
