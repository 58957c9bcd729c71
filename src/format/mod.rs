//! Reading and writing the library's safetensors files (`docs/FORMAT.md`).
//!
//! [`TensorFile`] is a checked reader over a byte slice: the header length is checked against
//! [`MAX_HEADER_BYTES`] and the buffer before anything is parsed, every tensor's byte range is
//! checked, and every getter checks dtype, shape and finiteness, so that any bytes give either a
//! value or a typed [`Error`] naming the tensor or key, never a panic. [`TensorWriter`] writes
//! metadata and named tensors back to bytes (deterministically: keys sorted).

pub mod body_file;
pub mod dynamics_file;
pub mod json;
pub mod state_blob;

use crate::error::{check_finite_tensor, Error, Result};
use crate::kernels::{Csr, Weights};
use half::{bf16, f16};
use safetensors::tensor::{Dtype, SafeTensorError, SafeTensors};
use std::collections::{BTreeMap, HashMap};

pub use json::Json;

/// Largest JSON header a reader accepts (16 MiB).
pub const MAX_HEADER_BYTES: usize = 16 << 20;

/// A parsed, checked safetensors file borrowing its bytes.
pub struct TensorFile<'a> {
    tensors: SafeTensors<'a>,
    metadata: HashMap<String, String>,
}

impl std::fmt::Debug for TensorFile<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TensorFile")
            .field("tensors", &self.tensors.names())
            .field("metadata", &self.metadata)
            .finish()
    }
}

fn describe(e: SafeTensorError) -> String {
    match e {
        SafeTensorError::InvalidHeader => "header is not valid UTF-8".into(),
        SafeTensorError::InvalidHeaderStart => "header does not start with `{`".into(),
        SafeTensorError::InvalidHeaderDeserialization => {
            "header is not a valid safetensors JSON header".into()
        }
        SafeTensorError::HeaderTooLarge => "header too large".into(),
        SafeTensorError::HeaderTooSmall => "file shorter than the 8-byte header length".into(),
        SafeTensorError::InvalidHeaderLength => "header length exceeds the file".into(),
        SafeTensorError::InvalidOffset(name) => format!(
            "tensor `{name}`: data offsets are not contiguous (overlapping, unordered or with gaps)"
        ),
        SafeTensorError::TensorInvalidInfo => {
            "a tensor's byte range does not match its dtype and shape".into()
        }
        SafeTensorError::MetadataIncompleteBuffer => {
            "tensor data does not end exactly at the end of the file (truncated or trailing bytes)"
                .into()
        }
        SafeTensorError::ValidationOverflow => "a tensor's shape overflows".into(),
        other => format!("{other}"),
    }
}

fn dtype_name(d: Dtype) -> String {
    format!("{d:?}")
}

impl<'a> TensorFile<'a> {
    /// Parses and checks the header of `bytes` (length limit, byte ranges, truncation).
    pub fn parse(bytes: &'a [u8]) -> Result<Self> {
        if bytes.len() < 8 {
            return Err(Error::Malformed(format!(
                "file has {} bytes, shorter than the 8-byte header length",
                bytes.len()
            )));
        }
        let mut len8 = [0u8; 8];
        len8.copy_from_slice(&bytes[..8]);
        let n = u64::from_le_bytes(len8);
        if n > MAX_HEADER_BYTES as u64 {
            return Err(Error::Malformed(format!(
                "header length {n} exceeds the limit of {MAX_HEADER_BYTES} bytes"
            )));
        }
        let n = n as usize;
        if n > bytes.len() - 8 {
            return Err(Error::Malformed(format!(
                "header length {n} exceeds the file ({} bytes after the length): truncated file",
                bytes.len() - 8
            )));
        }
        if bytes.get(8) != Some(&b'{') {
            return Err(Error::Malformed("header does not start with `{`".into()));
        }
        let tensors = SafeTensors::deserialize(bytes).map_err(|e| Error::Malformed(describe(e)))?;
        let (_, meta) =
            SafeTensors::read_metadata(bytes).map_err(|e| Error::Malformed(describe(e)))?;
        let metadata = meta.metadata().clone().unwrap_or_default();
        Ok(TensorFile { tensors, metadata })
    }

    /// The metadata string of `key`; a [`Error::Metadata`] if absent.
    pub fn metadata(&self, key: &str) -> Result<&str> {
        self.metadata.get(key).map(|s| s.as_str()).ok_or_else(|| Error::metadata(key, "missing"))
    }

    /// The metadata string of `key`, if present.
    pub fn metadata_opt(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(|s| s.as_str())
    }

    /// The metadata of `key` parsed as a decimal non-negative integer.
    pub fn metadata_usize(&self, key: &str) -> Result<usize> {
        let s = self.metadata(key)?;
        s.trim()
            .parse::<usize>()
            .map_err(|_| Error::metadata(key, format!("`{s}` is not a non-negative integer")))
    }

    /// The metadata of `key` parsed as a decimal number (finite).
    pub fn metadata_f64(&self, key: &str) -> Result<f64> {
        let s = self.metadata(key)?;
        match s.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(Error::metadata(key, format!("`{s}` is not a finite number"))),
        }
    }

    /// The metadata of `key` parsed as JSON.
    pub fn metadata_json(&self, key: &str) -> Result<Json> {
        let s = self.metadata(key)?;
        Json::parse(s).map_err(|e| Error::metadata(key, format!("invalid JSON: {e}")))
    }

    /// Checks `format` and `format_version` metadata against the expected format name and the
    /// supported versions.
    pub fn check_format(&self, format: &str, versions: &[&str]) -> Result<()> {
        let f = self.metadata("format")?;
        if f != format {
            return Err(Error::metadata("format", format!("is `{f}`, expected `{format}`")));
        }
        let v = self.metadata("format_version")?;
        if !versions.contains(&v) {
            return Err(Error::metadata(
                "format_version",
                format!("unknown version `{v}` (supported: {})", versions.join(", ")),
            ));
        }
        Ok(())
    }

    /// Whether a tensor of that name exists.
    pub fn has_tensor(&self, name: &str) -> bool {
        self.tensors.tensor(name).is_ok()
    }

    /// Names of all tensors (sorted).
    pub fn tensor_names(&self) -> Vec<String> {
        let mut v: Vec<String> = self.tensors.names().into_iter().cloned().collect();
        v.sort();
        v
    }

    /// The dtype name (`F32`, `I32`, ...) and shape of tensor `name`.
    pub fn tensor_info(&self, name: &str) -> Result<(String, Vec<usize>)> {
        let t = self.view(name)?;
        Ok((dtype_name(t.dtype()), t.shape().to_vec()))
    }

    /// The shape of tensor `name`.
    pub fn shape(&self, name: &str) -> Result<Vec<usize>> {
        Ok(self.tensor_info(name)?.1)
    }

    fn view(&self, name: &str) -> Result<safetensors::tensor::TensorView<'a>> {
        self.tensors.tensor(name).map_err(|_| Error::tensor(name, "missing"))
    }

    fn checked_view(
        &self,
        name: &str,
        allowed: &[Dtype],
        shape: &[usize],
    ) -> Result<safetensors::tensor::TensorView<'a>> {
        let t = self.view(name)?;
        if !allowed.contains(&t.dtype()) {
            let names: Vec<String> = allowed.iter().map(|d| dtype_name(*d)).collect();
            return Err(Error::tensor(
                name,
                format!("dtype is {}, expected {}", dtype_name(t.dtype()), names.join(" or ")),
            ));
        }
        if t.shape() != shape {
            return Err(Error::tensor(
                name,
                format!("shape is {:?}, expected {:?}", t.shape(), shape),
            ));
        }
        Ok(t)
    }

    /// An F32 tensor of exactly `shape`, every value finite.
    pub fn f32_tensor(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        let t = self.checked_view(name, &[Dtype::F32], shape)?;
        let v: Vec<f32> = t
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        check_finite_tensor(name, v.iter().copied())?;
        Ok(v)
    }

    /// An F32, F16 or BF16 tensor of exactly `shape`, kept as stored, every value finite.
    pub fn weights_tensor(&self, name: &str, shape: &[usize]) -> Result<Weights> {
        let t = self.checked_view(name, &[Dtype::F32, Dtype::F16, Dtype::BF16], shape)?;
        let w = match t.dtype() {
            Dtype::F16 => Weights::F16(
                t.data().chunks_exact(2).map(|c| f16::from_le_bytes([c[0], c[1]])).collect(),
            ),
            Dtype::BF16 => Weights::Bf16(
                t.data().chunks_exact(2).map(|c| bf16::from_le_bytes([c[0], c[1]])).collect(),
            ),
            _ => Weights::F32(
                t.data()
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
            ),
        };
        check_finite_tensor(name, (0..w.len()).map(|i| w.get(i)))?;
        Ok(w)
    }

    /// An I8 tensor of exactly `shape` (the int8 pose blend shapes; their scales are a tensor of
    /// their own, checked by the caller).
    pub fn i8_tensor(&self, name: &str, shape: &[usize]) -> Result<Vec<i8>> {
        let t = self.checked_view(name, &[Dtype::I8], shape)?;
        Ok(t.data().iter().map(|&b| b as i8).collect())
    }

    /// An I32 tensor of exactly `shape`.
    pub fn i32_tensor(&self, name: &str, shape: &[usize]) -> Result<Vec<i32>> {
        let t = self.checked_view(name, &[Dtype::I32], shape)?;
        Ok(t.data().chunks_exact(4).map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
    }

    /// The 1-D length of tensor `name` (an error if it is not 1-D).
    pub fn len_1d(&self, name: &str) -> Result<usize> {
        let s = self.shape(name)?;
        match s.as_slice() {
            [n] => Ok(*n),
            _ => Err(Error::tensor(name, format!("shape is {s:?}, expected one dimension"))),
        }
    }

    /// A sparse `[rows, cols]` matrix from `{prefix}.indptr`, `{prefix}.indices`, `{prefix}.values`.
    pub fn csr(&self, prefix: &str, rows: usize, cols: usize) -> Result<Csr> {
        self.csr_parts(
            &format!("{prefix}.indptr"),
            &format!("{prefix}.indices"),
            &format!("{prefix}.values"),
            rows,
            cols,
        )
    }

    /// A sparse `[rows, cols]` matrix from three named tensors, fully validated: `indptr` I32
    /// `[rows + 1]` starting at 0, non-decreasing, ending at nnz; `indices` I32 `[nnz]` in
    /// `0..cols`; `values` F32 `[nnz]`, finite.
    pub fn csr_parts(
        &self,
        indptr_name: &str,
        indices_name: &str,
        values_name: &str,
        rows: usize,
        cols: usize,
    ) -> Result<Csr> {
        let np1 =
            rows.checked_add(1).ok_or_else(|| Error::tensor(indptr_name, "row count overflows"))?;
        let indptr = self.i32_tensor(indptr_name, &[np1])?;
        let nnz = self.len_1d(indices_name)?;
        let indices = self.i32_tensor(indices_name, &[nnz])?;
        let values = self.f32_tensor(values_name, &[nnz])?;
        if indptr[0] != 0 {
            return Err(Error::tensor(indptr_name, format!("starts at {}, expected 0", indptr[0])));
        }
        for r in 0..rows {
            if indptr[r + 1] < indptr[r] {
                return Err(Error::tensor(
                    indptr_name,
                    format!("decreases at row {r} ({} then {})", indptr[r], indptr[r + 1]),
                ));
            }
        }
        if indptr[rows] as i64 != nnz as i64 {
            return Err(Error::tensor(
                indptr_name,
                format!("ends at {}, expected nnz = {nnz}", indptr[rows]),
            ));
        }
        if let Some(k) = indices.iter().position(|&i| i < 0 || i as i64 >= cols as i64) {
            return Err(Error::tensor(
                indices_name,
                format!("entry {k} is {}, out of range 0..{cols}", indices[k]),
            ));
        }
        Ok(Csr {
            rows,
            cols,
            indptr: indptr.iter().map(|&i| i as u32).collect(),
            indices: indices.iter().map(|&i| i as u32).collect(),
            values,
        })
    }
}

/// The number of elements of `shape`, or an error naming `name` on overflow.
pub fn checked_numel(name: &str, shape: &[usize]) -> Result<usize> {
    shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(|| Error::tensor(name, format!("shape {shape:?} overflows")))
}

/// Builds a safetensors file: metadata strings plus named tensors, written deterministically.
#[derive(Default, Debug)]
pub struct TensorWriter {
    metadata: BTreeMap<String, String>,
    tensors: BTreeMap<String, (&'static str, Vec<usize>, Vec<u8>)>,
}

impl TensorWriter {
    /// An empty file.
    pub fn new() -> Self {
        Self::default()
    }
    /// Sets a metadata string.
    pub fn metadata(&mut self, key: &str, value: impl Into<String>) -> &mut Self {
        self.metadata.insert(key.to_string(), value.into());
        self
    }
    fn put(&mut self, name: &str, dtype: &'static str, shape: &[usize], bytes: Vec<u8>, n: usize) {
        assert_eq!(
            shape.iter().product::<usize>(),
            n,
            "TensorWriter: tensor `{name}` has {n} values for shape {shape:?}"
        );
        self.tensors.insert(name.to_string(), (dtype, shape.to_vec(), bytes));
    }
    /// Adds an F32 tensor (panics if `values.len()` does not match `shape`: a programming error).
    pub fn f32(&mut self, name: &str, shape: &[usize], values: &[f32]) -> &mut Self {
        let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.put(name, "F32", shape, bytes, values.len());
        self
    }
    /// Adds an I32 tensor.
    pub fn i32(&mut self, name: &str, shape: &[usize], values: &[i32]) -> &mut Self {
        let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.put(name, "I32", shape, bytes, values.len());
        self
    }
    /// Adds a weights tensor in its own storage (F32, F16, BF16, or I8: the int8 values only,
    /// the caller writes their scales as a tensor of its own).
    pub fn weights(&mut self, name: &str, shape: &[usize], w: &Weights) -> &mut Self {
        let bytes: Vec<u8> = match w {
            Weights::F32(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Weights::F16(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Weights::Bf16(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Weights::I8(q) => q.values().iter().flat_map(|x| x.to_le_bytes()).collect(),
        };
        self.put(name, w.dtype_name(), shape, bytes, w.len());
        self
    }
    /// Adds a sparse matrix as `{indptr_name}`, `{indices_name}` (I32) and `{values_name}` (F32).
    pub fn csr_parts(
        &mut self,
        indptr_name: &str,
        indices_name: &str,
        values_name: &str,
        m: &Csr,
    ) -> &mut Self {
        let indptr: Vec<i32> = m.indptr.iter().map(|&i| i as i32).collect();
        let indices: Vec<i32> = m.indices.iter().map(|&i| i as i32).collect();
        self.i32(indptr_name, &[indptr.len()], &indptr);
        self.i32(indices_name, &[indices.len()], &indices);
        self.f32(values_name, &[m.values.len()], &m.values);
        self
    }
    /// Adds a sparse matrix as `{prefix}.indptr`, `{prefix}.indices`, `{prefix}.values`.
    pub fn csr(&mut self, prefix: &str, m: &Csr) -> &mut Self {
        self.csr_parts(
            &format!("{prefix}.indptr"),
            &format!("{prefix}.indices"),
            &format!("{prefix}.values"),
            m,
        )
    }

    /// The file's bytes: 8-byte length, JSON header padded with spaces to 8 bytes, tensor data
    /// in name order.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut header = String::from("{");
        let mut first = true;
        if !self.metadata.is_empty() {
            header.push_str("\"__metadata__\":{");
            for (i, (k, v)) in self.metadata.iter().enumerate() {
                if i > 0 {
                    header.push(',');
                }
                json::write_string(k, &mut header);
                header.push(':');
                json::write_string(v, &mut header);
            }
            header.push('}');
            first = false;
        }
        let mut offset = 0usize;
        for (name, (dtype, shape, bytes)) in &self.tensors {
            if !first {
                header.push(',');
            }
            first = false;
            json::write_string(name, &mut header);
            let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
            header.push_str(&format!(
                ":{{\"dtype\":\"{dtype}\",\"shape\":[{}],\"data_offsets\":[{},{}]}}",
                dims.join(","),
                offset,
                offset + bytes.len()
            ));
            offset += bytes.len();
        }
        header.push('}');
        while header.len() % 8 != 0 {
            header.push(' ');
        }
        let mut out = Vec::with_capacity(8 + header.len() + offset);
        out.extend_from_slice(&(header.len() as u64).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        for (_, _, bytes) in self.tensors.values() {
            out.extend_from_slice(bytes);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<u8> {
        let mut w = TensorWriter::new();
        w.metadata("format", "test").metadata("format_version", "1");
        w.f32("a", &[2, 2], &[1.0, 2.0, 3.0, 4.0]);
        w.i32("b", &[3], &[0, 1, 2]);
        w.weights("c", &[2], &Weights::F16(vec![f16::from_f32(0.5), f16::from_f32(-1.0)]));
        let m = Csr {
            rows: 2,
            cols: 3,
            indptr: vec![0, 1, 3],
            indices: vec![2, 0, 1],
            values: vec![1.0, 2.0, 3.0],
        };
        w.csr("s", &m);
        w.to_bytes()
    }

    #[test]
    fn round_trip() {
        let bytes = sample();
        let f = TensorFile::parse(&bytes).unwrap();
        f.check_format("test", &["1"]).unwrap();
        assert_eq!(f.f32_tensor("a", &[2, 2]).unwrap(), vec![1.0, 2.0, 3.0, 4.0]);
        assert_eq!(f.i32_tensor("b", &[3]).unwrap(), vec![0, 1, 2]);
        assert_eq!(f.weights_tensor("c", &[2]).unwrap().to_f32_vec(), vec![0.5, -1.0]);
        let m = f.csr("s", 2, 3).unwrap();
        assert_eq!(m.indptr, vec![0, 1, 3]);
        assert!(matches!(f.f32_tensor("a", &[4]), Err(Error::Tensor { .. })));
        assert!(matches!(f.f32_tensor("b", &[3]), Err(Error::Tensor { .. })));
        assert!(matches!(f.f32_tensor("zz", &[3]), Err(Error::Tensor { .. })));
        assert!(matches!(f.csr("s", 2, 2), Err(Error::Tensor { .. })));
        assert!(matches!(f.metadata("nope"), Err(Error::Metadata { .. })));
        // deterministic
        assert_eq!(sample(), bytes);
    }

    #[test]
    fn truncations_never_panic() {
        let bytes = sample();
        for n in 0..bytes.len() {
            assert!(TensorFile::parse(&bytes[..n]).is_err());
        }
        let mut big = bytes.clone();
        big[..8].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(matches!(TensorFile::parse(&big), Err(Error::Malformed(_))));
    }
}
