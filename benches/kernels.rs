//! Every kernel at the sizes the stages use, at every SIMD level this host runs, for every weight
//! dtype: pose blend shapes (vecmat_acc 207 x 20670, memory bound), LSTM/GRU gate GEMVs, the
//! Chebyshev sparse operator (6890-vertex mesh Laplacian pattern from the demo body) and dense
//! per-order products, the recurrent cells, the vector activations.
//!
//! Run: `cargo bench --bench kernels` (filter e.g. `cargo bench --bench kernels -- vecmat`).
//! Benchmark ids are `kernel/shape/dtype/level`.

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use dsnet::kernels::{Csr, Isa, Kernels, Weights};
use half::{bf16, f16};
use std::time::Duration;

fn pseudo(seed: u64, n: usize, scale: f32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
        })
        .collect()
}

/// Scalar plus every SIMD level available here.
fn levels() -> Vec<Kernels> {
    Isa::ALL.into_iter().filter_map(|isa| Kernels::for_isa(isa).ok()).collect()
}

/// Every storage `vecmat_acc` reads (int8 with its per-column scales of a `cols`-column matrix).
fn dtypes(v: &[f32], cols: usize) -> [Weights; 4] {
    [
        Weights::F32(v.to_vec()),
        Weights::F16(v.iter().map(|&x| f16::from_f32(x)).collect()),
        Weights::Bf16(v.iter().map(|&x| bf16::from_f32(x)).collect()),
        Weights::I8(dsnet::kernels::Int8Weights::quantize(v, cols).unwrap()),
    ]
}

fn bytes_of(w: &Weights) -> u64 {
    w.size_bytes() as u64
}

/// The demo body's mesh Laplacian pattern (vertex plus its edge neighbours, about 7 entries a
/// row), normalized like a Chebyshev operator.
fn mesh_operator() -> Csr {
    let body = dsnet::demo::body::demo_body();
    let v = body.num_vertices();
    let mut nbrs: Vec<Vec<u32>> = (0..v as u32).map(|i| vec![i]).collect();
    for t in &body.triangles {
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            nbrs[a as usize].push(b);
            nbrs[b as usize].push(a);
        }
    }
    let mut indptr = vec![0u32];
    let (mut indices, mut values) = (Vec::new(), Vec::new());
    for mut n in nbrs {
        n.sort_unstable();
        n.dedup();
        let w = 1.0 / n.len() as f32;
        for c in n {
            indices.push(c);
            values.push(w);
        }
        indptr.push(indices.len() as u32);
    }
    Csr { rows: v, cols: v, indptr, indices, values }
}

fn config() -> Criterion {
    Criterion::default()
        .warm_up_time(Duration::from_millis(400))
        .measurement_time(Duration::from_millis(1500))
        .sample_size(30)
}

fn bench_gemv(c: &mut Criterion) {
    let mut g = c.benchmark_group("gemv");
    // LSTM 204 -> 16 (input and recurrent gates), slides' LSTM 64 -> 128, slides' Dense 128 -> 60.
    for (rows, cols) in [(64usize, 204usize), (64, 16), (512, 64), (512, 128), (60, 128)] {
        let x = pseudo(1, cols, 1.0);
        let mut y = vec![0.0; rows];
        // Dense layers: f32 and 16-bit only (int8 is a pose-blend-shape storage).
        for w in dtypes(&pseudo(2, rows * cols, 0.1), cols).into_iter().take(3) {
            g.throughput(Throughput::Bytes(bytes_of(&w)));
            for k in levels() {
                let id = BenchmarkId::new(format!("{rows}x{cols}/{}", w.dtype_name()), k.isa());
                g.bench_function(id, |b| b.iter(|| k.gemv(black_box(&w), rows, cols, &x, &mut y)));
            }
        }
    }
    g.finish();
}

fn bench_vecmat(c: &mut Criterion) {
    let mut g = c.benchmark_group("vecmat_acc");
    // Pose blend shapes (207 rows, 3 x 6890 columns) and shape blend shapes (10 betas).
    for rows in [207usize, 10] {
        let cols = 20670;
        let x = pseudo(3, rows, 1.0);
        let mut y = vec![0.0; cols];
        for w in dtypes(&pseudo(4, rows * cols, 0.01), cols) {
            g.throughput(Throughput::Bytes(bytes_of(&w)));
            for k in levels() {
                let id = BenchmarkId::new(format!("{rows}x{cols}/{}", w.dtype_name()), k.isa());
                g.bench_function(id, |b| {
                    b.iter(|| k.vecmat_acc(black_box(&w), rows, cols, &x, &mut y))
                });
            }
        }
    }
    g.finish();
}

fn bench_csr(c: &mut Criterion) {
    let mut g = c.benchmark_group("csr_matmat");
    let s = mesh_operator();
    for ch in [16usize, 32, 3] {
        let x = pseudo(5, s.cols * ch, 1.0);
        let mut y = vec![0.0; s.rows * ch];
        for k in levels() {
            let id = BenchmarkId::new(format!("{}v_nnz{}/ch{ch}", s.rows, s.nnz()), k.isa());
            g.bench_function(id, |b| b.iter(|| k.csr_matmat(black_box(&s), &x, ch, &mut y)));
        }
    }
    g.finish();
}

fn bench_matmul(c: &mut Criterion) {
    let mut g = c.benchmark_group("matmul_acc");
    for (n, kk, m) in [(6890usize, 16usize, 16usize), (6890, 16, 3), (1723, 32, 32), (1723, 16, 16)]
    {
        let x = pseudo(6, n * kk, 1.0);
        let w = pseudo(7, kk * m, 0.3);
        let mut y = vec![0.0; n * m];
        g.throughput(Throughput::Elements((n * kk * m) as u64));
        for k in levels() {
            let id = BenchmarkId::new(format!("{n}x{kk}x{m}"), k.isa());
            g.bench_function(id, |b| b.iter(|| k.matmul_acc(black_box(&x), n, kk, &w, m, &mut y)));
        }
    }
    g.finish();
}

fn bench_cells(c: &mut Criterion) {
    let mut g = c.benchmark_group("cells");
    for hidden in [16usize, 128] {
        let (gx, gh, bias) =
            (pseudo(8, 4 * hidden, 3.0), pseudo(9, 4 * hidden, 3.0), pseudo(10, 4 * hidden, 1.0));
        let (mut cs, mut h) = (pseudo(11, hidden, 1.0), pseudo(12, hidden, 1.0));
        for k in levels() {
            g.bench_function(BenchmarkId::new(format!("lstm_h{hidden}"), k.isa()), |b| {
                b.iter(|| k.lstm_cell(black_box(&gx), &gh, &bias, &mut cs, &mut h))
            });
            let n3 = 3 * hidden;
            g.bench_function(BenchmarkId::new(format!("gru_h{hidden}"), k.isa()), |b| {
                b.iter(|| {
                    k.gru_cell(black_box(&gx[..n3]), &gh[..n3], &bias[..n3], &bias[..n3], &mut h)
                })
            });
        }
    }
    let xs = pseudo(13, 1024, 8.0);
    let mut buf = xs.clone();
    for k in levels() {
        g.bench_function(BenchmarkId::new("tanh_1024", k.isa()), |b| {
            b.iter(|| {
                buf.copy_from_slice(&xs);
                k.tanh(black_box(&mut buf))
            })
        });
        g.bench_function(BenchmarkId::new("sigmoid_1024", k.isa()), |b| {
            b.iter(|| {
                buf.copy_from_slice(&xs);
                k.sigmoid(black_box(&mut buf))
            })
        });
    }
    g.finish();
}

/// The batch step's matrix products at their real shapes, at the best level: the network
/// layers `X [n, in] W [in, out]` (batch `NetworkProducts::Gemm`: `matmul_acc` onto a zeroed
/// `Y`) and the pose blend shapes `[n, 207] x [207, w]` (`blend_matmul`), one 512-column chunk
/// and the whole 20670 columns; `n` = 8 and 64 characters. Ids `gemm/n{n}_{in}x{out}/ours_{level}`
/// (docs/KERNELS.md compares them with `matrixmultiply::sgemm`, measured at a4ab77c).
fn bench_gemm(c: &mut Criterion) {
    let mut g = c.benchmark_group("gemm");
    let kernels = Kernels::detect();
    for n in [8usize, 64] {
        for (kk, m, blend) in [
            (204usize, 64usize, false),
            (16, 64, false),
            (16, 8, false),
            (207, 512, true),
            (207, 20670, true),
        ] {
            let x = pseudo(8, n * kk, 1.0);
            let w = pseudo(9, kk * m, 0.1);
            let mut y = vec![0.0; n * m];
            g.throughput(Throughput::Elements((n * kk * m) as u64));
            let shape = format!("n{n}_{kk}x{m}");
            let ours = format!("ours_{}", kernels.isa());
            g.bench_function(BenchmarkId::new(&shape, ours), |b| {
                b.iter(|| {
                    if blend {
                        kernels.blend_matmul(black_box(&x), n, kk, &w, m, &mut y);
                    } else {
                        y.fill(0.0);
                        kernels.matmul_acc(black_box(&x), n, kk, &w, m, &mut y);
                    }
                })
            });
        }
    }
    g.finish();
}

/// Accumulators of the FMA-peak loops: enough independent chains to cover the FMA latency
/// times the FMA ports of the cores seen here (4 cycles x 2 ports, with margin).
const FMA_CHAINS: usize = 12;

/// Independent FMA chains of [`FMA_CHAINS`] accumulators, `iters` rounds: the core's f32 FMA
/// throughput (`fma_peak/avx2_flop`: 8 lanes x 2 FLOP x chains x iters per iteration; the roofline
/// of the decoder). benches/peers/run_peers.py reads it for its fraction-of-peak tables.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_chains_avx2(iters: usize, seed: f32) -> f32 {
    use std::arch::x86_64::*;
    let (a, b) = (_mm256_set1_ps(0.999_9), _mm256_set1_ps(1e-4));
    let mut acc = [_mm256_set1_ps(seed); FMA_CHAINS];
    for _ in 0..iters {
        for v in acc.iter_mut() {
            *v = _mm256_fmadd_ps(*v, a, b);
        }
    }
    let mut out = [0.0f32; 8];
    let mut sum = _mm256_setzero_ps();
    for v in acc {
        sum = _mm256_add_ps(sum, v);
    }
    _mm256_storeu_ps(out.as_mut_ptr(), sum);
    out.iter().sum()
}

/// [`fma_chains_avx2`] on zmm registers (`fma_peak/avx512_flop`: 16 lanes): the AVX-512 peak,
/// which on cores that run 512-bit FMAs as two halves (Zen 4) or on one port is no higher
/// than the AVX2 one.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma_chains_avx512(iters: usize, seed: f32) -> f32 {
    use std::arch::x86_64::*;
    let (a, b) = (_mm512_set1_ps(0.999_9), _mm512_set1_ps(1e-4));
    let mut acc = [_mm512_set1_ps(seed); FMA_CHAINS];
    for _ in 0..iters {
        for v in acc.iter_mut() {
            *v = _mm512_fmadd_ps(*v, a, b);
        }
    }
    let mut sum = _mm512_setzero_ps();
    for v in acc {
        sum = _mm512_add_ps(sum, v);
    }
    _mm512_reduce_add_ps(sum)
}

fn bench_fma_peak(c: &mut Criterion) {
    let mut g = c.benchmark_group("fma_peak");
    let iters = 100_000;
    #[cfg(target_arch = "x86_64")]
    if Isa::Avx2.is_available() {
        // Chains x 8 lanes x 2 FLOP per round.
        g.throughput(Throughput::Elements((iters * FMA_CHAINS * 8 * 2) as u64));
        g.bench_function("avx2_flop", |b| {
            // SAFETY: AVX2 and FMA were detected just above.
            b.iter(|| unsafe { fma_chains_avx2(black_box(iters), 0.5) })
        });
    }
    #[cfg(target_arch = "x86_64")]
    if Isa::Avx512.is_available() {
        g.throughput(Throughput::Elements((iters * FMA_CHAINS * 16 * 2) as u64));
        g.bench_function("avx512_flop", |b| {
            // SAFETY: AVX-512F was detected just above.
            b.iter(|| unsafe { fma_chains_avx512(black_box(iters), 0.5) })
        });
    }
    g.finish();
}

criterion_group! {
    name = kernels;
    config = config();
    targets = bench_fma_peak, bench_vecmat, bench_gemv, bench_csr, bench_matmul, bench_cells, bench_gemm
}
criterion_main!(kernels);
