//! Test support for the DYN golden tests: reading the golden safetensors fixtures copied into
//! `tests/fixtures/` (float64 and float32 tensors widened or narrowed as asked, int64 index tensors).

#![allow(dead_code)]

use safetensors::{Dtype, SafeTensors};
use std::path::PathBuf;

/// A fixture file's bytes, kept alive for its tensors.
pub struct Fixture {
    bytes: Vec<u8>,
    name: String,
}

/// A tensor read from a fixture, as f64 values with its shape.
pub struct Tensor {
    pub shape: Vec<usize>,
    pub values: Vec<f64>,
}

impl Tensor {
    /// The values narrowed to f32.
    pub fn f32(&self) -> Vec<f32> {
        self.values.iter().map(|&v| v as f32).collect()
    }
}

impl Fixture {
    /// Reads `tests/fixtures/<name>`.
    pub fn open(name: &str) -> Fixture {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        Fixture { bytes, name: name.into() }
    }

    fn view(&self) -> SafeTensors<'_> {
        SafeTensors::deserialize(&self.bytes).unwrap_or_else(|e| panic!("{}: {e}", self.name))
    }

    /// True when the file holds tensor `name`.
    pub fn has(&self, name: &str) -> bool {
        self.view().tensor(name).is_ok()
    }

    /// Tensor `name` (F64, F32 or I64) as f64 values.
    pub fn tensor(&self, name: &str) -> Tensor {
        let st = self.view();
        let t = st.tensor(name).unwrap_or_else(|e| panic!("{}: {name}: {e}", self.name));
        let data = t.data();
        let values: Vec<f64> = match t.dtype() {
            Dtype::F64 => {
                data.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()
            }
            Dtype::F32 => data
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().unwrap()) as f64)
                .collect(),
            Dtype::I64 => data
                .chunks_exact(8)
                .map(|c| i64::from_le_bytes(c.try_into().unwrap()) as f64)
                .collect(),
            d => panic!("{}: {name}: unexpected dtype {d:?}", self.name),
        };
        Tensor { shape: t.shape().to_vec(), values }
    }

    /// Tensor `name` narrowed to f32, with its shape.
    pub fn f32_with_shape(&self, name: &str) -> (Vec<f32>, Vec<usize>) {
        let t = self.tensor(name);
        (t.f32(), t.shape)
    }

    /// Tensor `name` narrowed to f32, checking its shape.
    pub fn f32(&self, name: &str, shape: &[usize]) -> Vec<f32> {
        let t = self.tensor(name);
        assert_eq!(t.shape, shape, "{}: {name}: shape", self.name);
        t.f32()
    }

    /// Tensor `name` as f64, checking its shape.
    pub fn f64(&self, name: &str, shape: &[usize]) -> Vec<f64> {
        let t = self.tensor(name);
        assert_eq!(t.shape, shape, "{}: {name}: shape", self.name);
        t.values
    }

    /// An integer tensor `name` (I64) as usize values with its shape.
    pub fn indices(&self, name: &str) -> (Vec<usize>, Vec<usize>) {
        let t = self.tensor(name);
        (t.shape.clone(), t.values.iter().map(|&v| v as usize).collect())
    }
}

/// Largest absolute difference between two equally long slices.
pub fn max_abs_diff(a: &[f32], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(&x, &y)| (x as f64 - y).abs()).fold(0.0, f64::max)
}

/// CSR from COO triplets (row-sorted, stable within a row).
pub fn csr_from_coo(
    rows: usize,
    cols: usize,
    entries: &[(usize, usize, f64)],
) -> dsnet::kernels::Csr {
    let mut order: Vec<usize> = (0..entries.len()).collect();
    order.sort_by_key(|&i| entries[i].0);
    let mut indptr = vec![0u32; rows + 1];
    for &(r, _, _) in entries {
        indptr[r + 1] += 1;
    }
    for r in 0..rows {
        indptr[r + 1] += indptr[r];
    }
    let indices = order.iter().map(|&i| entries[i].1 as u32).collect();
    let values = order.iter().map(|&i| entries[i].2 as f32).collect();
    dsnet::kernels::Csr { rows, cols, indptr, indices, values }
}

/// `L~ = -D^-1/2 A D^-1/2` of graph `adjacency.{level}` of a research graph file (a symmetric
/// edge list without self loops) as a `[size, size]` operator; when `size` exceeds the graph's
/// `graph_vertices`, the graph is embedded in the first vertices (the research code's last
/// ChebConv).
pub fn scaled_laplacian(
    graph: &Fixture,
    level: usize,
    graph_vertices: usize,
    size: usize,
) -> dsnet::kernels::Csr {
    let (shape, idx) = graph.indices(&format!("adjacency.{level}"));
    assert_eq!(shape[0], 2);
    let e = shape[1];
    let (src, dst) = (&idx[..e], &idx[e..]);
    let mut degree = vec![0usize; graph_vertices];
    for &s in src {
        degree[s] += 1;
    }
    let entries: Vec<(usize, usize, f64)> = src
        .iter()
        .zip(dst)
        .map(|(&i, &j)| {
            assert!(i != j && i < graph_vertices && j < graph_vertices);
            (i, j, -1.0 / ((degree[i] * degree[j]) as f64).sqrt())
        })
        .collect();
    csr_from_coo(size, size, &entries)
}

/// The up-sampling matrix `upsample.{level}` of a research graph file as CSR `[fine, coarse]`.
pub fn upsample_matrix(graph: &Fixture, level: usize) -> dsnet::kernels::Csr {
    let (_, shape) = graph.indices(&format!("upsample.{level}.shape"));
    let (ishape, idx) = graph.indices(&format!("upsample.{level}.indices"));
    let values = graph.tensor(&format!("upsample.{level}.values")).values;
    let nnz = ishape[1];
    let entries: Vec<(usize, usize, f64)> =
        (0..nnz).map(|k| (idx[k], idx[nnz + k], values[k])).collect();
    csr_from_coo(shape[0], shape[1], &entries)
}
