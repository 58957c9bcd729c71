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
