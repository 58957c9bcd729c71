//! The one generic body of the SIMD kernels, expanded once per level.
//!
//! A level module (`avx2`, `avx512`, `neon`) defines its vector type `V`, its lane count `L` and a
//! handful of `#[target_feature]` primitives (`zero`, `splat`, `load`, `store`, `load_part`,
//! `store_part`, `add`, `sub`, `mul`, `div`, `fma`, `min`, `max`, `hsum`, `round`, `pow2`, `abs`,
//! `copysign`, `blend_lt`) plus an `Elem` trait that widens f32/f16/bf16 weights to `V`; then it
//! invokes [`simd_kernels!`] with its feature string. Every function the macro generates has the
//! level's `#[target_feature]`, so the primitives inline into it.
//!
//! Safety contract of every generated `pub unsafe fn`: the CPU supports the level's features.
//! Nothing else: all lengths are checked here (with overflow-checked products) before any raw
//! pointer is formed, and sparse indices go through checked slicing.

/// Coefficients of the exp, sigmoid and tanh approximations (Cephes `expf`/`tanhf`).
pub(crate) mod coef {
    /// exp: inputs are clamped to this range so that `2^n` stays a normal f32.
    pub const EXP_LO: f32 = -87.3;
    /// exp: upper clamp (exp(88.3) = 2.2e38 < f32::MAX).
    pub const EXP_HI: f32 = 88.3;
    /// log2(e).
    pub const LOG2E: f32 = std::f32::consts::LOG2_E;
    /// ln 2 split in a part exact in few bits and the remainder (Cody-Waite).
    pub const LN2_HI: f32 = 0.693_359_4;
    /// ln 2 minus [`LN2_HI`].
    pub const LN2_LO: f32 = -2.121_944_4e-4;
    /// exp(r) - 1 - r = r^2 P(r) on |r| <= ln2/2.
    pub const EXP_P: [f32; 6] =
        [1.987_569_1e-4, 1.398_199_9e-3, 8.333_452e-3, 4.166_579_6e-2, 0.166_666_66, 0.5];
    /// tanh: below this |x| the odd polynomial is used, above it 1 - 2 / (exp(2|x|) + 1).
    pub const TANH_SMALL: f32 = 0.625;
    /// tanh: |x| is clamped here (tanh(10) rounds to 1.0 in f32).
    pub const TANH_CLAMP: f32 = 10.0;
    /// tanh(x) = x + x^3 Q(x^2) on |x| < 0.625.
    pub const TANH_Q: [f32; 5] =
        [-0.005_704_988_7, 0.020_639_088, -0.053_739_715, 0.133_314_42, -0.333_332_8];
}

/// Expands the kernel bodies for one level; see the module docs for what must be in scope.
macro_rules! simd_kernels {
    ($feat:literal) => {
        use super::simd::coef;
        use $crate::kernels::{Csr, GateKind, PackedGates, PackedView, Weights, PACK_CHUNK};

        /// Loads `n <= L` values of `p` (a full vector when `n == L`), zero-filled.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn ld(p: *const f32, n: usize) -> V {
            if n == L {
                load(p)
            } else {
                load_part(p, n)
            }
        }

        /// Stores the first `n <= L` lanes of `v` to `p`.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn st(p: *mut f32, n: usize, v: V) {
            if n == L {
                store(p, v)
            } else {
                store_part(p, n, v)
            }
        }

        /// Loads `n <= L` weights of `p` widened to f32.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn ldw<T: Elem>(p: *const T, n: usize) -> V {
            if n == L {
                T::loadw(p)
            } else {
                T::loadw_part(p, n)
            }
        }

        /// Vector exp (Cephes expf: Cody-Waite reduction, degree-5 polynomial), inputs clamped
        /// to [-87.3, 88.3].
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn exp_v(x: V) -> V {
            let x = min(max(x, splat(coef::EXP_LO)), splat(coef::EXP_HI));
            let n = round(mul(x, splat(coef::LOG2E)));
            let r = fma(n, splat(-coef::LN2_HI), x);
            let r = fma(n, splat(-coef::LN2_LO), r);
            let p = coef::EXP_P;
            let mut y = splat(p[0]);
            for &c in &p[1..] {
                y = fma(y, r, splat(c));
            }
            let y = fma(mul(y, r), r, add(r, splat(1.0)));
            mul(y, pow2(n))
        }

        /// Vector logistic sigmoid `1 / (1 + exp(-x))`; never NaN for non-NaN input.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn sigmoid_v(x: V) -> V {
            div(splat(1.0), add(splat(1.0), exp_v(sub(zero(), x))))
        }

        /// Vector tanh: odd polynomial below |x| = 0.625, `1 - 2 / (exp(2|x|) + 1)` above.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn tanh_v(x: V) -> V {
            let a = abs(x);
            let z = mul(x, x);
            let q = coef::TANH_Q;
            let mut p = splat(q[0]);
            for &c in &q[1..] {
                p = fma(p, z, splat(c));
            }
            let small = fma(mul(p, z), x, x);
            let e = exp_v(mul(min(a, splat(coef::TANH_CLAMP)), splat(2.0)));
            let large = sub(splat(1.0), div(splat(2.0), add(e, splat(1.0))));
            blend_lt(a, splat(coef::TANH_SMALL), small, copysign(large, x))
        }

        /// In-place vector sigmoid over a slice.
        #[target_feature(enable = $feat)]
        pub unsafe fn sigmoid_slice(v: &mut [f32]) {
            let p = v.as_mut_ptr();
            let mut i = 0;
            while i < v.len() {
                let n = L.min(v.len() - i);
                st(p.add(i), n, sigmoid_v(ld(p.add(i), n)));
                i += n;
            }
        }

        /// In-place vector tanh over a slice.
        #[target_feature(enable = $feat)]
        pub unsafe fn tanh_slice(v: &mut [f32]) {
            let p = v.as_mut_ptr();
            let mut i = 0;
            while i < v.len() {
                let n = L.min(v.len() - i);
                st(p.add(i), n, tanh_v(ld(p.add(i), n)));
                i += n;
            }
        }

        fn check_dims(what: &str, len: usize, a: usize, b: usize) {
            assert!(a.checked_mul(b) == Some(len), "{what}: length {len} is not {a} x {b}");
        }

        /// `y = W x`, `W` row-major `[rows, cols]`.
        #[target_feature(enable = $feat)]
        pub unsafe fn gemv(w: &Weights, rows: usize, cols: usize, x: &[f32], y: &mut [f32]) {
            check_dims("gemv weights", w.len(), rows, cols);
            assert!(x.len() == cols && y.len() == rows, "gemv: x or y length");
            match w {
                Weights::F32(w) => gemv_t(w, rows, cols, x, y),
                Weights::F16(w) => gemv_t(w, rows, cols, x, y),
                Weights::Bf16(w) => gemv_t(w, rows, cols, x, y),
                // Int8 is a pose-blend-shape storage only; no dense layer holds it.
                Weights::I8(_) => $crate::kernels::scalar::gemv(w, rows, cols, x, y),
            }
        }

        /// Dot products of `R` consecutive rows starting at `r` with `x`.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn gemv_rows<T: Elem, const R: usize>(
            w: *const T,
            r: usize,
            cols: usize,
            x: *const f32,
            y: *mut f32,
        ) {
            let mut acc = [zero(); R];
            let mut c = 0;
            while c < cols {
                let n = L.min(cols - c);
                let xv = ld(x.add(c), n);
                for (i, a) in acc.iter_mut().enumerate() {
                    *a = fma(ldw(w.add((r + i) * cols + c), n), xv, *a);
                }
                c += n;
            }
            for (i, a) in acc.iter().enumerate() {
                *y.add(r + i) = hsum(*a);
            }
        }

        #[target_feature(enable = $feat)]
        unsafe fn gemv_t<T: Elem>(w: &[T], rows: usize, cols: usize, x: &[f32], y: &mut [f32]) {
            let (wp, xp, yp) = (w.as_ptr(), x.as_ptr(), y.as_mut_ptr());
            let mut r = 0;
            while r + 4 <= rows {
                gemv_rows::<T, 4>(wp, r, cols, xp, yp);
                r += 4;
            }
            while r < rows {
                gemv_rows::<T, 1>(wp, r, cols, xp, yp);
                r += 1;
            }
        }

        /// `y += x W[:, c0..c0 + y.len()]`, `W` row-major `[rows, cols]`; rows with
        /// `x[r] == 0` are skipped. Each column is one FMA chain over the rows in order, the
        /// same wherever the column range starts.
        #[target_feature(enable = $feat)]
        pub unsafe fn vecmat_acc(
            w: &Weights,
            rows: usize,
            cols: usize,
            c0: usize,
            x: &[f32],
            y: &mut [f32],
        ) {
            check_dims("vecmat_acc weights", w.len(), rows, cols);
            assert!(x.len() == rows, "vecmat_acc: x length");
            assert!(c0.checked_add(y.len()).is_some_and(|e| e <= cols), "vecmat_acc: columns");
            match w {
                Weights::F32(w) => vecmat_t(w, &[], cols, c0, x, y),
                Weights::F16(w) => vecmat_t(w, &[], cols, c0, x, y),
                Weights::Bf16(w) => vecmat_t(w, &[], cols, c0, x, y),
                Weights::I8(q) => {
                    assert!(q.cols() == cols, "vecmat_acc: int8 scales for {} columns", q.cols());
                    vecmat_t(q.values(), &q.scales()[c0..], cols, c0, x, y)
                }
            }
        }

        /// A weight element of `vecmat_acc`, widened to f32 lanes: f32, f16 and bf16 as they
        /// are (`Elem`), int8 times its column's scale (`q * scale`, the f32 product
        /// `Int8Weights::get` gives, so int8 has the bits of `vecmat_acc` over the dequantized
        /// f32 matrix). `s` points at the scales of the loaded columns (unused but for int8).
        trait RowElem: Copy {
            unsafe fn row_load(p: *const Self, s: *const f32) -> V;
            unsafe fn row_load_part(p: *const Self, s: *const f32, n: usize) -> V;
        }

        impl<T: Elem> RowElem for T {
            #[target_feature(enable = $feat)]
            #[inline]
            unsafe fn row_load(p: *const T, _: *const f32) -> V {
                T::loadw(p)
            }
            #[target_feature(enable = $feat)]
            #[inline]
            unsafe fn row_load_part(p: *const T, _: *const f32, n: usize) -> V {
                T::loadw_part(p, n)
            }
        }

        impl RowElem for i8 {
            #[target_feature(enable = $feat)]
            #[inline]
            unsafe fn row_load(p: *const i8, s: *const f32) -> V {
                mul(load_i8(p), load(s))
            }
            #[target_feature(enable = $feat)]
            #[inline]
            unsafe fn row_load_part(p: *const i8, s: *const f32, n: usize) -> V {
                mul(load_i8_part(p, n), load_part(s, n))
            }
        }

        /// Rows per pass over `y` in `vecmat_acc` (each pass streams that many weight rows).
        const VECMAT_ROWS: usize = 8;

        /// `vecmat_acc`'s passes: the rows with a non-zero coefficient, [`VECMAT_ROWS`] (then 4,
        /// then 1) at a time, in order. `scales`: int8's column scales from `c0` (else empty).
        #[target_feature(enable = $feat)]
        unsafe fn vecmat_t<T: RowElem>(
            w: &[T],
            scales: &[f32],
            cols: usize,
            c0: usize,
            x: &[f32],
            y: &mut [f32],
        ) {
            let mut idx = [0usize; VECMAT_ROWS];
            let mut cnt = 0;
            let sp = scales.as_ptr();
            for (r, &xr) in x.iter().enumerate() {
                if xr != 0.0 {
                    idx[cnt] = r;
                    cnt += 1;
                    if cnt == VECMAT_ROWS {
                        vecmat_rows::<T, VECMAT_ROWS>(w, sp, cols, c0, x, &idx, y);
                        cnt = 0;
                    }
                }
            }
            let mut i = 0;
            while i + 4 <= cnt {
                let four = [idx[i], idx[i + 1], idx[i + 2], idx[i + 3]];
                vecmat_rows::<T, 4>(w, sp, cols, c0, x, &four, y);
                i += 4;
            }
            while i < cnt {
                vecmat_rows::<T, 1>(w, sp, cols, c0, x, &[idx[i]], y);
                i += 1;
            }
        }

        /// One pass over `y` adding `R` rows (in order, so the sum order matches the scalar one).
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn vecmat_rows<T: RowElem, const R: usize>(
            w: &[T],
            sp: *const f32,
            cols: usize,
            c0: usize,
            x: &[f32],
            idx: &[usize; R],
            y: &mut [f32],
        ) {
            let mut rows = [w.as_ptr(); R];
            let mut coefs = [zero(); R];
            for i in 0..R {
                rows[i] = w.as_ptr().add(idx[i] * cols + c0);
                coefs[i] = splat(x[idx[i]]);
            }
            let yp = y.as_mut_ptr();
            let width = y.len();
            let mut c = 0;
            while c + L <= width {
                let mut acc = load(yp.add(c));
                for i in 0..R {
                    acc = fma(coefs[i], T::row_load(rows[i].add(c), sp.wrapping_add(c)), acc);
                }
                store(yp.add(c), acc);
                c += L;
            }
            if c < width {
                let n = width - c;
                let mut acc = load_part(yp.add(c), n);
                for i in 0..R {
                    let wv = T::row_load_part(rows[i].add(c), sp.wrapping_add(c), n);
                    acc = fma(coefs[i], wv, acc);
                }
                store_part(yp.add(c), n, acc);
            }
        }

        /// `Y = S X`, `S` sparse `[rows, cols]`, `X` row-major `[cols, channels]`.
        #[target_feature(enable = $feat)]
        pub unsafe fn csr_matmat(s: &Csr, x: &[f32], channels: usize, y: &mut [f32]) {
            check_dims("csr_matmat x", x.len(), s.cols, channels);
            check_dims("csr_matmat y", y.len(), s.rows, channels);
            if channels == 0 {
                return;
            }
            for r in 0..s.rows {
                let (cols, vals) = s.row(r);
                let out = &mut y[r * channels..(r + 1) * channels];
                let mut c0 = 0;
                while c0 < channels {
                    let left = channels - c0;
                    c0 += if left >= 4 * L {
                        csr_row_chunk::<4>(cols, vals, x, channels, c0, L, out)
                    } else if left >= 2 * L {
                        csr_row_chunk::<2>(cols, vals, x, channels, c0, L, out)
                    } else {
                        csr_row_chunk::<1>(cols, vals, x, channels, c0, left.min(L), out)
                    };
                }
            }
        }

        /// One output row's channels `c0 .. c0 + (N - 1) L + last`; returns how many it wrote.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn csr_row_chunk<const N: usize>(
            cols: &[u32],
            vals: &[f32],
            x: &[f32],
            channels: usize,
            c0: usize,
            last: usize,
            out: &mut [f32],
        ) -> usize {
            let mut acc = [zero(); N];
            for (&c, &v) in cols.iter().zip(vals) {
                let start = c as usize * channels;
                // Checked: a malformed index panics instead of reading out of bounds.
                let xr = x[start..start + channels].as_ptr().add(c0);
                let vv = splat(v);
                for (j, a) in acc.iter_mut().enumerate() {
                    let n = if j + 1 == N { last } else { L };
                    *a = fma(vv, ld(xr.add(j * L), n), *a);
                }
            }
            let op = out.as_mut_ptr().add(c0);
            for (j, a) in acc.iter().enumerate() {
                let n = if j + 1 == N { last } else { L };
                st(op.add(j * L), n, *a);
            }
            (N - 1) * L + last
        }

        /// `Y += X W`, `X` `[n, k]`, `W` `[k, m]`, `Y` `[n, m]`, all row-major.
        #[target_feature(enable = $feat)]
        pub unsafe fn matmul_acc(
            x: &[f32],
            n: usize,
            k: usize,
            w: &[f32],
            m: usize,
            y: &mut [f32],
        ) {
            check_dims("matmul_acc x", x.len(), n, k);
            check_dims("matmul_acc w", w.len(), k, m);
            check_dims("matmul_acc y", y.len(), n, m);
            let mut j0 = 0;
            while j0 < m {
                let width = (2 * L).min(m - j0);
                let mut i = 0;
                // Enough independent accumulators to hide the FMA latency: 8 rows x 1 vector
                // (e.g. 16 -> 3 or 16 -> 16 at 16 lanes) or 4 rows x 2 vectors.
                if width <= L {
                    while i + 8 <= n {
                        matmul_block::<8>(x, i, k, w, m, j0, width, y);
                        i += 8;
                    }
                }
                while i + 4 <= n {
                    matmul_block::<4>(x, i, k, w, m, j0, width, y);
                    i += 4;
                }
                while i < n {
                    matmul_block::<1>(x, i, k, w, m, j0, width, y);
                    i += 1;
                }
                j0 += width;
            }
        }

        /// Rows `i .. i + R`, columns `j0 .. j0 + width` (`width <= 2L`) of `Y += X W`.
        #[target_feature(enable = $feat)]
        #[inline]
        #[allow(clippy::too_many_arguments)]
        unsafe fn matmul_block<const R: usize>(
            x: &[f32],
            i: usize,
            k: usize,
            w: &[f32],
            m: usize,
            j0: usize,
            width: usize,
            y: &mut [f32],
        ) {
            let (n0, n1) = (width.min(L), width.saturating_sub(L));
            let (xp, wp, yp) = (x.as_ptr(), w.as_ptr(), y.as_mut_ptr());
            // A chunk narrower than a vector (e.g. 16 -> 3) accumulates from zero and is added
            // to `y` through a stack buffer: masked loads/stores of `y` rows that share a vector
            // width with the previous rows' pending stores would stall store forwarding.
            let narrow = n0 < L;
            let mut acc0 = [zero(); R];
            let mut acc1 = [zero(); R];
            for r in 0..R {
                if narrow {
                    break;
                }
                let yr = yp.add((i + r) * m + j0);
                acc0[r] = ld(yr, n0);
                if n1 > 0 {
                    acc1[r] = ld(yr.add(L), n1);
                }
            }
            for p in 0..k {
                let wr = wp.add(p * m + j0);
                let w0 = ld(wr, n0);
                if n1 > 0 {
                    let w1 = ld(wr.add(L), n1);
                    for r in 0..R {
                        let xb = splat(*xp.add((i + r) * k + p));
                        acc0[r] = fma(xb, w0, acc0[r]);
                        acc1[r] = fma(xb, w1, acc1[r]);
                    }
                } else {
                    for r in 0..R {
                        acc0[r] = fma(splat(*xp.add((i + r) * k + p)), w0, acc0[r]);
                    }
                }
            }
            if narrow {
                let mut buf = [0.0f32; L];
                for (r, a) in acc0.iter().enumerate() {
                    store(buf.as_mut_ptr(), *a);
                    let yr = &mut y[(i + r) * m + j0..(i + r) * m + j0 + n0];
                    for (yj, b) in yr.iter_mut().zip(&buf) {
                        *yj += b;
                    }
                }
                return;
            }
            for r in 0..R {
                let yr = yp.add((i + r) * m + j0);
                st(yr, n0, acc0[r]);
                if n1 > 0 {
                    st(yr.add(L), n1, acc1[r]);
                }
            }
        }

        /// `a[o..] + b[o..] + c[o..]` for `cnt` lanes.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn sum3(a: *const f32, b: *const f32, c: *const f32, o: usize, cnt: usize) -> V {
            add(add(ld(a.add(o), cnt), ld(b.add(o), cnt)), ld(c.add(o), cnt))
        }

        /// LSTM cell (gate order i, f, g, o) with the vector sigmoid and tanh.
        #[target_feature(enable = $feat)]
        pub unsafe fn lstm_cell(
            gx: &[f32],
            gh: &[f32],
            bias: &[f32],
            c: &mut [f32],
            h: &mut [f32],
        ) {
            let n = h.len();
            assert!(c.len() == n, "lstm_cell: c length");
            check_dims("lstm_cell gx", gx.len(), 4, n);
            check_dims("lstm_cell gh", gh.len(), 4, n);
            check_dims("lstm_cell bias", bias.len(), 4, n);
            let (px, ph, pb) = (gx.as_ptr(), gh.as_ptr(), bias.as_ptr());
            let (pc, phid) = (c.as_mut_ptr(), h.as_mut_ptr());
            let mut j = 0;
            while j < n {
                let cnt = L.min(n - j);
                let i = sigmoid_v(sum3(px, ph, pb, j, cnt));
                let f = sigmoid_v(sum3(px, ph, pb, n + j, cnt));
                let g = tanh_v(sum3(px, ph, pb, 2 * n + j, cnt));
                let o = sigmoid_v(sum3(px, ph, pb, 3 * n + j, cnt));
                let cj = fma(f, ld(pc.add(j), cnt), mul(i, g));
                st(pc.add(j), cnt, cj);
                st(phid.add(j), cnt, mul(o, tanh_v(cj)));
                j += cnt;
            }
        }

        /// GRU cell (PyTorch semantics, gate order r, z, n) with the vector sigmoid and tanh.
        #[target_feature(enable = $feat)]
        pub unsafe fn gru_cell(
            gx: &[f32],
            gh: &[f32],
            bias_ih: &[f32],
            bias_hh: &[f32],
            h: &mut [f32],
        ) {
            let n = h.len();
            check_dims("gru_cell gx", gx.len(), 3, n);
            check_dims("gru_cell gh", gh.len(), 3, n);
            check_dims("gru_cell bias_ih", bias_ih.len(), 3, n);
            check_dims("gru_cell bias_hh", bias_hh.len(), 3, n);
            let (px, ph, pbi, pbh) = (gx.as_ptr(), gh.as_ptr(), bias_ih.as_ptr(), bias_hh.as_ptr());
            let phid = h.as_mut_ptr();
            let mut j = 0;
            while j < n {
                let cnt = L.min(n - j);
                let r = sigmoid_v(add(sum3(px, pbi, ph, j, cnt), ld(pbh.add(j), cnt)));
                let z = sigmoid_v(add(sum3(px, pbi, ph, n + j, cnt), ld(pbh.add(n + j), cnt)));
                let o = 2 * n + j;
                let hn = add(ld(ph.add(o), cnt), ld(pbh.add(o), cnt));
                let cand = tanh_v(fma(r, hn, add(ld(px.add(o), cnt), ld(pbi.add(o), cnt))));
                let hj = ld(phid.add(j), cnt);
                // (1 - z) n + z h = n + z (h - n)
                st(phid.add(j), cnt, fma(z, sub(hj, cand), cand));
                j += cnt;
            }
        }

        /// Vectors per [`PACK_CHUNK`] units.
        const CV: usize = PACK_CHUNK / L;
        /// Accumulator vectors per register block of the packed kernels (16 zmm of 32 at
        /// AVX-512, 8 ymm of 16 at AVX2, 16 q of 32 at NEON).
        const PACK_VECS: usize = if L == 8 { 8 } else { 16 };
        /// Chunks per register block of the LSTM/GRU kernels (4 accumulator slots per chunk).
        const GATE_CB: usize = if PACK_VECS / (4 * CV) == 0 { 1 } else { PACK_VECS / (4 * CV) };

        /// `acc += v[j] * row_j` over the packed rows at `w` (this block's first chunk, the
        /// segment's first row; chunks `cs` values apart, rows `G * PACK_CHUNK`), `G` stored slots per chunk mapped to
        /// accumulator slots `0..G` (slot 2 to 3 when `NH`: a GRU's recurrent n part), `AS`
        /// accumulator slots per chunk. Small blocks (fewer than 8 vectors) accumulate even and
        /// odd rows in two sets to hide the FMA latency.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn packed_acc<
            T: Elem,
            const NV: usize,
            const AS: usize,
            const G: usize,
            const NH: bool,
        >(
            acc: &mut [V; NV],
            w: *const T,
            cs: usize,
            v: &[f32],
        ) {
            let stride = G * PACK_CHUNK;
            let cb = NV / (AS * CV);
            let slot = |s: usize| if NH && s == 2 { 3 } else { s };
            let mut b = [zero(); NV];
            let split = NV < 8;
            let n = v.len();
            let vp = v.as_ptr();
            let mut j = 0;
            if split {
                while j + 2 <= n {
                    let (xa, xb) = (splat(*vp.add(j)), splat(*vp.add(j + 1)));
                    let (ra, rb) = (w.add(j * stride), w.add((j + 1) * stride));
                    for c in 0..cb {
                        for s in 0..G {
                            for t in 0..CV {
                                let k = (c * AS + slot(s)) * CV + t;
                                let o = c * cs + s * PACK_CHUNK + t * L;
                                acc[k] = fma(xa, T::loadw(ra.add(o)), acc[k]);
                                b[k] = fma(xb, T::loadw(rb.add(o)), b[k]);
                            }
                        }
                    }
                    j += 2;
                }
            }
            while j < n {
                let xa = splat(*vp.add(j));
                let ra = w.add(j * stride);
                for c in 0..cb {
                    for s in 0..G {
                        for t in 0..CV {
                            let k = (c * AS + slot(s)) * CV + t;
                            let o = c * cs + s * PACK_CHUNK + t * L;
                            acc[k] = fma(xa, T::loadw(ra.add(o)), acc[k]);
                        }
                    }
                }
                j += 1;
            }
            if split {
                for (a, b) in acc.iter_mut().zip(&b) {
                    *a = add(*a, *b);
                }
            }
        }

        /// Loads `NV` accumulator vectors of the packed bias starting at value `o`.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn packed_bias<const NV: usize>(bias: *const f32, o: usize) -> [V; NV] {
            let mut acc = [zero(); NV];
            for (k, a) in acc.iter_mut().enumerate() {
                *a = load(bias.add(o + k * L));
            }
            acc
        }

        /// Fused LSTM step (see `Kernels::lstm_step`).
        #[target_feature(enable = $feat)]
        pub unsafe fn lstm_step(
            p: &PackedGates,
            x: &[f32],
            h: &[f32],
            c: &mut [f32],
            h_out: &mut [f32],
        ) {
            p.check(GateKind::Lstm);
            let n = p.hidden();
            assert!(x.len() == p.inputs() && h.len() == n && c.len() == n && h_out.len() == n);
            match p.values() {
                PackedView::F32(w) => lstm_step_t(p, w, x, h, c, h_out),
                PackedView::F16(w) => lstm_step_t(p, w, x, h, c, h_out),
                PackedView::Bf16(w) => lstm_step_t(p, w, x, h, c, h_out),
            }
        }

        #[target_feature(enable = $feat)]
        unsafe fn lstm_step_t<T: Elem>(
            p: &PackedGates,
            w: &[T],
            x: &[f32],
            h: &[f32],
            c: &mut [f32],
            h_out: &mut [f32],
        ) {
            let mut c0 = 0;
            while c0 < p.chunks() {
                let cb = (p.chunks() - c0).min(GATE_CB);
                match cb {
                    4 => lstm_block::<T, { 4 * 4 * CV }>(p, w, c0, x, h, c, h_out),
                    3 => lstm_block::<T, { 3 * 4 * CV }>(p, w, c0, x, h, c, h_out),
                    2 => lstm_block::<T, { 2 * 4 * CV }>(p, w, c0, x, h, c, h_out),
                    _ => lstm_block::<T, { 4 * CV }>(p, w, c0, x, h, c, h_out),
                }
                c0 += cb.clamp(1, 4);
            }
        }

        /// Chunks `c0 .. c0 + NV / (4 CV)` of an LSTM step: gates in registers, then the cell.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn lstm_block<T: Elem, const NV: usize>(
            p: &PackedGates,
            w: &[T],
            c0: usize,
            x: &[f32],
            h: &[f32],
            c: &mut [f32],
            h_out: &mut [f32],
        ) {
            let (n, cs) = (p.hidden(), p.chunk_len());
            let mut acc = packed_bias::<NV>(p.bias().as_ptr(), c0 * 4 * PACK_CHUNK);
            let wp = w.as_ptr().add(c0 * cs);
            packed_acc::<T, NV, 4, 4, false>(&mut acc, wp, cs, x);
            packed_acc::<T, NV, 4, 4, false>(&mut acc, wp.add(x.len() * p.row_stride()), cs, h);
            let (pc, po) = (c.as_mut_ptr(), h_out.as_mut_ptr());
            for q in 0..NV / (4 * CV) {
                for t in 0..CV {
                    let u = (c0 + q) * PACK_CHUNK + t * L;
                    if u >= n {
                        break;
                    }
                    let cnt = L.min(n - u);
                    let k = q * 4 * CV + t;
                    let i = sigmoid_v(acc[k]);
                    let f = sigmoid_v(acc[k + CV]);
                    let g = tanh_v(acc[k + 2 * CV]);
                    let o = sigmoid_v(acc[k + 3 * CV]);
                    let cj = fma(f, ld(pc.add(u), cnt), mul(i, g));
                    st(pc.add(u), cnt, cj);
                    st(po.add(u), cnt, mul(o, tanh_v(cj)));
                }
            }
        }

        /// Fused GRU step (see `Kernels::gru_step`).
        #[target_feature(enable = $feat)]
        pub unsafe fn gru_step(p: &PackedGates, x: &[f32], h: &[f32], h_out: &mut [f32]) {
            p.check(GateKind::Gru);
            let n = p.hidden();
            assert!(x.len() == p.inputs() && h.len() == n && h_out.len() == n);
            match p.values() {
                PackedView::F32(w) => gru_step_t(p, w, x, h, h_out),
                PackedView::F16(w) => gru_step_t(p, w, x, h, h_out),
                PackedView::Bf16(w) => gru_step_t(p, w, x, h, h_out),
            }
        }

        #[target_feature(enable = $feat)]
        unsafe fn gru_step_t<T: Elem>(
            p: &PackedGates,
            w: &[T],
            x: &[f32],
            h: &[f32],
            h_out: &mut [f32],
        ) {
            let mut c0 = 0;
            while c0 < p.chunks() {
                let cb = (p.chunks() - c0).min(GATE_CB);
                match cb {
                    4 => gru_block::<T, { 4 * 4 * CV }>(p, w, c0, x, h, h_out),
                    3 => gru_block::<T, { 3 * 4 * CV }>(p, w, c0, x, h, h_out),
                    2 => gru_block::<T, { 2 * 4 * CV }>(p, w, c0, x, h, h_out),
                    _ => gru_block::<T, { 4 * CV }>(p, w, c0, x, h, h_out),
                }
                c0 += cb.clamp(1, 4);
            }
        }

        /// Chunks `c0 .. c0 + NV / (4 CV)` of a GRU step: r, z, n_x, n_h in registers, then
        /// the update.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn gru_block<T: Elem, const NV: usize>(
            p: &PackedGates,
            w: &[T],
            c0: usize,
            x: &[f32],
            h: &[f32],
            h_out: &mut [f32],
        ) {
            let (n, cs) = (p.hidden(), p.chunk_len());
            let mut acc = packed_bias::<NV>(p.bias().as_ptr(), c0 * 4 * PACK_CHUNK);
            let wp = w.as_ptr().add(c0 * cs);
            packed_acc::<T, NV, 4, 3, false>(&mut acc, wp, cs, x);
            packed_acc::<T, NV, 4, 3, true>(&mut acc, wp.add(x.len() * p.row_stride()), cs, h);
            let (ph, po) = (h.as_ptr(), h_out.as_mut_ptr());
            for q in 0..NV / (4 * CV) {
                for t in 0..CV {
                    let u = (c0 + q) * PACK_CHUNK + t * L;
                    if u >= n {
                        break;
                    }
                    let cnt = L.min(n - u);
                    let k = q * 4 * CV + t;
                    let r = sigmoid_v(acc[k]);
                    let z = sigmoid_v(acc[k + CV]);
                    let cand = tanh_v(fma(r, acc[k + 3 * CV], acc[k + 2 * CV]));
                    let hj = ld(ph.add(u), cnt);
                    // (1 - z) n + z h = n + z (h - n)
                    st(po.add(u), cnt, fma(z, sub(hj, cand), cand));
                }
            }
        }

        /// Packed dense product (see `Kernels::dense_packed`).
        #[target_feature(enable = $feat)]
        pub unsafe fn dense_packed(p: &PackedGates, x: &[f32], y: &mut [f32]) {
            p.check(GateKind::Dense);
            assert!(x.len() == p.inputs() && y.len() == p.hidden());
            match p.values() {
                PackedView::F32(w) => dense_packed_t(p, w, x, y),
                PackedView::F16(w) => dense_packed_t(p, w, x, y),
                PackedView::Bf16(w) => dense_packed_t(p, w, x, y),
            }
        }

        #[target_feature(enable = $feat)]
        unsafe fn dense_packed_t<T: Elem>(p: &PackedGates, w: &[T], x: &[f32], y: &mut [f32]) {
            // Blocks of PACK_VECS vectors, then halves down to one chunk.
            const FULL: usize = PACK_VECS / CV;
            let mut c0 = 0;
            while c0 < p.chunks() {
                let left = p.chunks() - c0;
                let cb = if left >= FULL {
                    dense_block::<T, { FULL * CV }>(p, w, c0, x, y);
                    FULL
                } else if FULL >= 16 && left >= 8 {
                    dense_block::<T, { 8 * CV }>(p, w, c0, x, y);
                    8
                } else if FULL >= 8 && left >= 4 {
                    dense_block::<T, { 4 * CV }>(p, w, c0, x, y);
                    4
                } else if FULL >= 4 && left >= 2 {
                    dense_block::<T, { 2 * CV }>(p, w, c0, x, y);
                    2
                } else {
                    dense_block::<T, CV>(p, w, c0, x, y);
                    1
                };
                c0 += cb;
            }
        }

        /// Outputs of chunks `c0 .. c0 + NV / CV` of a packed dense product.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn dense_block<T: Elem, const NV: usize>(
            p: &PackedGates,
            w: &[T],
            c0: usize,
            x: &[f32],
            y: &mut [f32],
        ) {
            let (n, cs) = (p.hidden(), p.chunk_len());
            let col = c0 * PACK_CHUNK;
            let mut acc = packed_bias::<NV>(p.bias().as_ptr(), col);
            packed_acc::<T, NV, 1, 1, false>(&mut acc, w.as_ptr().add(c0 * cs), cs, x);
            let py = y.as_mut_ptr();
            for (k, a) in acc.iter().enumerate() {
                let u = col + k * L;
                if u >= n {
                    break;
                }
                st(py.add(u), L.min(n - u), *a);
            }
        }

        /// Vectors holding one 3x4 transform (12 values): 1 at 16 lanes, 2 at 8, 3 at 4.
        const AFFINE_VECS: usize = 12_usize.div_ceil(L);

        /// Sparse linear blend skinning: per vertex, the weighted sum of its joints' 3x4
        /// transforms (every stored weight, any count) in [`AFFINE_VECS`] vectors, then applied
        /// to the rest point in registers, plus `transl`: four vertices at a time by the level's
        /// `affine_points4` (AVX-512 shares one transpose among them), the rest by `affine_point`.
        #[target_feature(enable = $feat)]
        pub unsafe fn lbs(
            skinning: &Csr,
            transforms: &[f32],
            rest: &[f32],
            transl: [f32; 3],
            out: &mut [f32],
        ) {
            check_dims("lbs rest", rest.len(), skinning.rows, 3);
            assert!(out.len() == rest.len(), "lbs: out length");
            check_dims("lbs transforms", transforms.len(), skinning.cols, 12);
            let n = skinning.rows;
            let (rp, op) = (rest.as_ptr(), out.as_mut_ptr());
            // Four vertices at a time: the level's `affine_points4` may share its shuffles.
            let mut v = 0;
            while v + 4 <= n {
                let mut m = [[zero(); AFFINE_VECS]; 4];
                for (i, m) in m.iter_mut().enumerate() {
                    *m = blend(skinning, transforms, v + i);
                }
                // `rest` and `out` hold `3 n` values (checked above), so `3 v + 12 <= 3 n`.
                affine_points4(&m, rp.add(3 * v), &transl, op.add(3 * v));
                v += 4;
            }
            for v in v..n {
                // In registers (a store and scalar reloads would stall store forwarding).
                affine_point(
                    &blend(skinning, transforms, v),
                    rp.add(3 * v),
                    &transl,
                    op.add(3 * v),
                );
            }
        }

        /// Vertex `v`'s blended 3x4 transform: the weighted sum of its joints' transforms.
        #[target_feature(enable = $feat)]
        #[inline]
        unsafe fn blend(skinning: &Csr, transforms: &[f32], v: usize) -> [V; AFFINE_VECS] {
            let (joints, weights) = skinning.row(v);
            let mut acc = [zero(); AFFINE_VECS];
            for (&j, &w) in joints.iter().zip(weights) {
                let j = j as usize * 12;
                // Checked: a joint index out of range panics instead of reading past the end.
                let a = transforms[j..j + 12].as_ptr();
                let wv = splat(w);
                for (q, acc) in acc.iter_mut().enumerate() {
                    *acc = fma(wv, ld(a.add(q * L), (12 - q * L).min(L)), *acc);
                }
            }
            acc
        }

        /// Area-weighted unit vertex normals: the scalar reference at every level (bit-identical
        /// by construction). Measured on the 6890-vertex demo body, vector variants were slower
        /// than the scalar loop (63 us): staging L triangles for vector cross products (75 us)
        /// and a vector normalization through a staging buffer (68-75 us) lose more to the
        /// staging stores (which cannot forward to vector loads) than the 15 flops per triangle
        /// and the divisions gain; the pass is bound by its scattered read-modify-writes.
        #[target_feature(enable = $feat)]
        pub unsafe fn vertex_normals(positions: &[f32], triangles: &[[u32; 3]], out: &mut [f32]) {
            $crate::kernels::scalar::vertex_normals(positions, triangles, out)
        }
    };
}
