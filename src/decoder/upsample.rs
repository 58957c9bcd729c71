//! Mesh up-sampling: `x_fine = U x_coarse` per channel, `U` a sparse `[fine, coarse]` matrix.

use crate::error::{Error, Result};
use crate::kernels::{Csr, Kernels};

/// Checks a CSR matrix's structure (shape, `indptr` from 0 to nnz and non-decreasing, column
/// indices in range, finite values); `what` names it in the error.
pub fn check_csr(what: &str, m: &Csr, rows: usize, cols: usize) -> Result<()> {
    let bad = |problem: String| Err(Error::tensor(what, problem));
    if m.rows != rows || m.cols != cols {
        return bad(format!("shape [{}, {}], expected [{rows}, {cols}]", m.rows, m.cols));
    }
    if m.indptr.len() != rows + 1 {
        return bad(format!("indptr has {} entries, expected {}", m.indptr.len(), rows + 1));
    }
    if m.indices.len() != m.values.len() {
        return bad(format!("{} indices but {} values", m.indices.len(), m.values.len()));
    }
    if m.indptr[0] != 0 || m.indptr[rows] as usize != m.values.len() {
        return bad(format!("indptr must run from 0 to nnz = {}", m.values.len()));
    }
    if let Some(r) = m.indptr.windows(2).position(|w| w[0] > w[1]) {
        return bad(format!("indptr decreases at row {r}"));
    }
    if let Some(i) = m.indices.iter().position(|&c| c as usize >= cols) {
        return bad(format!("entry {i} has column {} out of range (< {cols})", m.indices[i]));
    }
    if let Some(i) = m.values.iter().position(|v| !v.is_finite()) {
        return bad(format!("value {i} is not finite ({})", m.values[i]));
    }
    Ok(())
}

/// Up-sampling from `from` coarse vertices to `to` fine vertices by a sparse matrix
/// `[to, from]` (barycentric weights in the research code). Channel-agnostic.
#[derive(Clone, Debug, PartialEq)]
pub struct Upsample {
    matrix: Csr,
}

impl Upsample {
    /// Checks that `matrix` is a well-formed `[to, from]` CSR matrix.
    pub fn new(from: usize, to: usize, matrix: Csr) -> Result<Upsample> {
        if from == 0 || to == 0 {
            return Err(Error::InvalidArgument(format!(
                "upsample {from} -> {to}: vertex counts must be positive"
            )));
        }
        check_csr("upsample", &matrix, to, from)?;
        Ok(Upsample { matrix })
    }
    /// Coarse vertex count.
    pub fn from(&self) -> usize {
        self.matrix.cols
    }
    /// Fine vertex count.
    pub fn to(&self) -> usize {
        self.matrix.rows
    }
    /// The matrix `[to, from]`.
    pub fn matrix(&self) -> &Csr {
        &self.matrix
    }

    /// `y [to, channels] = U x [from, channels]`, both vertex-major.
    ///
    /// # Panics
    /// If `x` is not `from * channels` or `y` not `to * channels` long.
    pub fn forward(&self, kernels: &Kernels, x: &[f32], channels: usize, y: &mut [f32]) {
        kernels.csr_matmat(&self.matrix, x, channels, y);
    }
}
