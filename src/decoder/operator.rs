//! The decoder's sparse operators laid out for the fused Chebyshev kernels
//! ([`crate::kernels::cheb`]): built once at load, read by the kernels through the borrowed
//! layouts [`ChebRows`] and [`UpRows`].

use crate::error::{Error, Result};
use crate::kernels::cheb::{ChebRows, RowGroup, UpRows, ROW_UNIT};
use crate::kernels::Csr;

/// A square sparse operator laid out for the fused kernels: rows grouped by their number of
/// entries (ascending row index within a group), each row's entries contiguous.
#[derive(Clone, Debug, PartialEq)]
pub struct ChebOperator {
    rows: usize,
    /// Row ids in processing order.
    order: Vec<u32>,
    /// Groups of rows with the same entry count.
    groups: Vec<RowGroup>,
    /// Each entry's column times [`ROW_UNIT`]: the SIMD kernels' row offsets (see there).
    offs: Vec<u32>,
    /// Value of each entry.
    vals: Vec<f32>,
}

/// Whether the rows of a signal with `n` vertices can be addressed by `u32` row offsets.
fn row_offsets_fit(n: usize) -> bool {
    n.checked_mul(ROW_UNIT).is_some_and(|m| m <= u32::MAX as usize)
}

/// `cols` times [`ROW_UNIT`] (the caller has checked [`row_offsets_fit`] for the columns).
fn row_offsets(cols: &[u32]) -> Vec<u32> {
    cols.iter().map(|&c| c * ROW_UNIT as u32).collect()
}

impl ChebOperator {
    /// Lays out a square CSR operator (entry order within a row is kept).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when the matrix is not square or malformed (`indptr` not
    /// running from 0 to nnz non-decreasing, a column out of range).
    pub fn from_csr(m: &Csr) -> Result<ChebOperator> {
        let bad = |what: &str| Err(Error::InvalidArgument(format!("Chebyshev operator: {what}")));
        if m.rows != m.cols {
            return bad(&format!("not square ([{}, {}])", m.rows, m.cols));
        }
        if !m.has_valid_structure() {
            return bad("malformed CSR structure");
        }
        if m.indices.iter().any(|&c| c as usize >= m.rows) {
            return bad("column out of range");
        }
        if !row_offsets_fit(m.rows) {
            return bad(&format!("{} rows is too many for 32-bit row offsets", m.rows));
        }
        let degree = |r: usize| (m.indptr[r + 1] - m.indptr[r]) as usize;
        let mut order: Vec<u32> = (0..m.rows as u32).collect();
        order.sort_by_key(|&r| (degree(r as usize), r));
        let (mut cols, mut vals) = (Vec::with_capacity(m.nnz()), Vec::with_capacity(m.nnz()));
        let mut groups: Vec<RowGroup> = Vec::new();
        for (pos, &r) in order.iter().enumerate() {
            let d = degree(r as usize);
            match groups.last_mut() {
                Some(g) if g.degree == d => g.end = pos + 1,
                _ => {
                    groups.push(RowGroup { degree: d, start: pos, end: pos + 1, first: cols.len() })
                }
            }
            let (c, v) = m.row(r as usize);
            cols.extend_from_slice(c);
            vals.extend_from_slice(v);
        }
        let offs = row_offsets(&cols);
        ChebRows::new(m.rows, &order, &groups, &offs, &vals)?;
        Ok(ChebOperator { rows: m.rows, order, groups, offs, vals })
    }

    /// Number of rows (= columns).
    pub fn rows(&self) -> usize {
        self.rows
    }
    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.vals.len()
    }

    /// The layout as the kernels read it.
    pub fn kernel_rows(&self) -> ChebRows<'_> {
        // SAFETY: the fields are private and set only by `from_csr`, after `ChebRows::new`
        // accepted exactly these values; nothing changes them afterwards.
        unsafe {
            ChebRows::new_unchecked(self.rows, &self.order, &self.groups, &self.offs, &self.vals)
        }
    }
}

impl<'a> From<&'a ChebOperator> for ChebRows<'a> {
    fn from(op: &'a ChebOperator) -> ChebRows<'a> {
        op.kernel_rows()
    }
}

/// An up-sampling matrix `U` `[rows, coarse]` laid out for
/// [`crate::kernels::cheb::upsampled_series_step`]: its rows in the processing order of one
/// [`ChebOperator`], every row padded to the same number of entries (the longest row's; padding
/// entries have value 0 and repeat a column of the row), so that the kernels' entry loop has
/// one trip count.
#[derive(Clone, Debug, PartialEq)]
pub struct UpsampleOperator {
    rows: usize,
    coarse: usize,
    /// Entries per row (after padding).
    degree: usize,
    /// Each entry's coarse column times [`ROW_UNIT`] (as for [`ChebOperator`]), `rows * degree`.
    offs: Vec<u32>,
    /// Value of each entry, `rows * degree`.
    vals: Vec<f32>,
    /// Stored entries before padding.
    nnz: usize,
}

impl UpsampleOperator {
    /// Lays out `u` (`[op.rows(), coarse]`) in `op`'s row order (entry order within a row is
    /// kept, padding appended).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when `u` does not have `op.rows()` rows or is malformed.
    pub fn new(op: &ChebOperator, u: &Csr) -> Result<UpsampleOperator> {
        let bad = |what: &str| Err(Error::InvalidArgument(format!("up-sampling operator: {what}")));
        if u.rows != op.rows {
            return bad(&format!("{} rows for a {}-vertex operator", u.rows, op.rows));
        }
        if !u.has_valid_structure() {
            return bad("malformed CSR structure");
        }
        if u.indices.iter().any(|&c| c as usize >= u.cols) {
            return bad("column out of range");
        }
        if !row_offsets_fit(u.cols) {
            return bad(&format!("{} coarse vertices is too many for 32-bit row offsets", u.cols));
        }
        let degree = u.indptr.windows(2).map(|w| (w[1] - w[0]) as usize).max().unwrap_or(0);
        let mut cols = Vec::with_capacity(u.rows * degree);
        let mut vals = Vec::with_capacity(u.rows * degree);
        for &r in &op.order {
            let (c, v) = u.row(r as usize);
            cols.extend_from_slice(c);
            vals.extend_from_slice(v);
            // Zero weights on a column the row already reads (column 0 for an empty row: some
            // row has an entry when `degree > 0`, so the matrix has columns).
            let pad = c.first().copied().unwrap_or(0);
            cols.extend(std::iter::repeat_n(pad, degree - c.len()));
            vals.extend(std::iter::repeat_n(0.0, degree - c.len()));
        }
        let offs = row_offsets(&cols);
        UpRows::new(u.rows, u.cols, degree, &offs, &vals)?;
        Ok(UpsampleOperator { rows: u.rows, coarse: u.cols, degree, offs, vals, nnz: u.nnz() })
    }

    /// Fine vertex count (rows).
    pub fn rows(&self) -> usize {
        self.rows
    }
    /// Coarse vertex count (columns).
    pub fn coarse(&self) -> usize {
        self.coarse
    }
    /// Stored entries of the matrix (padding not counted).
    pub fn nnz(&self) -> usize {
        self.nnz
    }

    /// The layout as the kernels read it.
    pub fn kernel_rows(&self) -> UpRows<'_> {
        // SAFETY: the fields are private and set only by `new`, after `UpRows::new` accepted
        // exactly these values; nothing changes them afterwards.
        unsafe {
            UpRows::new_unchecked(self.rows, self.coarse, self.degree, &self.offs, &self.vals)
        }
    }
}

impl<'a> From<&'a UpsampleOperator> for UpRows<'a> {
    fn from(up: &'a UpsampleOperator) -> UpRows<'a> {
        up.kernel_rows()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_refuse_malformed_structure() {
        let good = Csr {
            rows: 2,
            cols: 2,
            indptr: vec![0, 1, 2],
            indices: vec![1, 0],
            values: vec![0.5, 0.5],
        };
        let op = ChebOperator::from_csr(&good).unwrap();
        assert!(UpsampleOperator::new(&op, &good).is_ok());
        let broken = [
            Csr { indptr: vec![0, 2, 1], ..good.clone() },
            Csr { indptr: vec![1, 1, 2], ..good.clone() },
            Csr { indptr: vec![0, 2], ..good.clone() },
            Csr { indices: vec![1], ..good.clone() },
        ];
        for m in &broken {
            let op_err = ChebOperator::from_csr(m).err().map(|e| e.to_string());
            let up_err = UpsampleOperator::new(&op, m).err().map(|e| e.to_string());
            for err in [op_err, up_err] {
                assert!(err.unwrap_or_default().contains("malformed CSR structure"), "{m:?}");
            }
        }
    }

    #[test]
    fn row_offsets_fit_u32_exactly() {
        let last = u32::MAX as usize / ROW_UNIT;
        assert!(row_offsets_fit(0) && row_offsets_fit(6890) && row_offsets_fit(last));
        assert!(!row_offsets_fit(last + 1) && !row_offsets_fit(usize::MAX));
        assert_eq!(row_offsets(&[0, 1, last as u32]), [0, 16, (last * ROW_UNIT) as u32]);
    }
}
