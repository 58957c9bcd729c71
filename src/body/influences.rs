//! The skinning weights in the layouts a GPU skinning shader takes: the largest influence count
//! of any vertex, and a fixed width of `K` (joint, weight) pairs per vertex, padded or cut down.
//!
//! The body keeps its weights as a [`Csr`] `[V, J]` ([`BodyModel::skinning`]): every stored
//! weight of every vertex, any number per vertex. The step skins with exactly those; these
//! accessors give them out for skinning elsewhere (docs/C_API.md, "GPU skinning").

use super::BodyModel;
use crate::error::{Error, Result};
use crate::kernels::Csr;

/// The largest number of stored weights (influences) of any row of `skinning`.
pub fn max_influences(skinning: &Csr) -> usize {
    skinning.indptr.windows(2).map(|w| (w[1] - w[0]) as usize).max().unwrap_or(0)
}

/// Writes `skinning` (`[V, J]`, rows summing to 1) as `influences` (joint, weight) pairs per
/// vertex into `joints` and `weights` (`[V, influences]` each, row-major).
///
/// A vertex with at most `influences` stored weights gets them unchanged, in the stored order,
/// then padding entries (joint 0, weight 0), which add nothing to a blend. A vertex with more
/// keeps its `influences` largest weights (ties: the lower joint index, then the earlier entry),
/// in the stored order, renormalized to sum to 1 (the sum taken in f64): an approximation of
/// the body's skinning, which drops the smallest influences. The kept sum is positive, since the
/// `K` largest of `n` weights summing to 1 sum to at least `K / n`.
///
/// Errors: `influences` 0 ([`Error::InvalidArgument`]), `joints` or `weights` not
/// `V * influences` values long ([`Error::Length`]); nothing is written then.
pub fn padded(
    skinning: &Csr,
    influences: usize,
    joints: &mut [u32],
    weights: &mut [f32],
) -> Result<()> {
    if influences == 0 {
        return Err(Error::InvalidArgument(
            "influences is 0: a vertex needs at least 1 (joint, weight) pair".into(),
        ));
    }
    let needed = skinning
        .rows
        .checked_mul(influences)
        .ok_or_else(|| Error::InvalidArgument(format!("influences {influences} is too large")))?;
    for (what, got) in [("joints", joints.len()), ("weights", weights.len())] {
        if got != needed {
            return Err(Error::Length { what: what.into(), expected: needed, got });
        }
    }
    let mut order: Vec<usize> = Vec::new();
    let rows = joints.chunks_exact_mut(influences).zip(weights.chunks_exact_mut(influences));
    for (v, (oj, ow)) in rows.enumerate() {
        let (j, w) = skinning.row(v);
        oj.fill(0);
        ow.fill(0.0);
        if j.len() <= influences {
            oj[..j.len()].copy_from_slice(j);
            ow[..w.len()].copy_from_slice(w);
            continue;
        }
        // The positions of the `influences` largest weights, then back in stored order.
        order.clear();
        order.extend(0..j.len());
        order.sort_by(|&a, &b| w[b].total_cmp(&w[a]).then(j[a].cmp(&j[b])).then(a.cmp(&b)));
        order.truncate(influences);
        order.sort_unstable();
        let sum: f64 = order.iter().map(|&k| w[k] as f64).sum();
        for (slot, &k) in order.iter().enumerate() {
            oj[slot] = j[k];
            ow[slot] = (w[k] as f64 / sum) as f32;
        }
    }
    Ok(())
}

impl BodyModel {
    /// The largest number of skinning influences (stored weights) of any vertex.
    pub fn max_influences(&self) -> usize {
        max_influences(&self.skinning)
    }

    /// The skinning weights as `influences` (joint, weight) pairs per vertex, padded with
    /// (joint 0, weight 0) or cut down to the largest weights and renormalized: see [`padded`].
    pub fn padded_skinning_weights(
        &self,
        influences: usize,
        joints: &mut [u32],
        weights: &mut [f32],
    ) -> Result<()> {
        padded(&self.skinning, influences, joints, weights)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three vertices: one influence, five (0.05 + 0.3 + 0.1 + 0.4 + 0.15; joints 0..5), two tied.
    fn weights() -> Csr {
        Csr {
            rows: 3,
            cols: 6,
            indptr: vec![0, 1, 6, 8],
            indices: vec![2, 0, 1, 3, 4, 5, 5, 1],
            values: vec![1.0, 0.05, 0.3, 0.1, 0.4, 0.15, 0.5, 0.5],
        }
    }

    #[test]
    fn the_max_is_the_longest_row() {
        assert_eq!(max_influences(&weights()), 5);
        let empty = Csr { rows: 0, cols: 1, indptr: vec![0], indices: vec![], values: vec![] };
        assert_eq!(max_influences(&empty), 0);
    }

    #[test]
    fn wide_enough_copies_and_pads() {
        let s = weights();
        let (mut j, mut w) = (vec![9; 18], vec![9.0; 18]);
        padded(&s, 6, &mut j, &mut w).unwrap();
        assert_eq!(j, [2, 0, 0, 0, 0, 0, 0, 1, 3, 4, 5, 0, 5, 1, 0, 0, 0, 0]);
        assert_eq!(w[..6], [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(w[6..12], [0.05, 0.3, 0.1, 0.4, 0.15, 0.0]);
        assert_eq!(w[12..], [0.5, 0.5, 0.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn narrower_keeps_the_largest_renormalized_in_stored_order() {
        let s = weights();
        let (mut j, mut w) = (vec![9; 6], vec![9.0; 6]);
        padded(&s, 2, &mut j, &mut w).unwrap();
        // Vertex 1: 0.3 (joint 1) and 0.4 (joint 4) kept, over 0.7; vertex 2: already 2 wide.
        assert_eq!(j, [2, 0, 1, 4, 5, 1]);
        let expected = [1.0, 0.0, 3.0 / 7.0, 4.0 / 7.0];
        for (got, want) in w[..4].iter().zip(expected) {
            assert!((got - want).abs() <= 1e-7, "{w:?}");
        }
        assert_eq!(w[4..], [0.5, 0.5]);
        // One influence: the largest weight, renormalized to exactly 1; a tie keeps the lower joint.
        let (mut j, mut w) = (vec![9; 3], vec![9.0; 3]);
        padded(&s, 1, &mut j, &mut w).unwrap();
        assert_eq!((j, w), (vec![2, 4, 1], vec![1.0, 1.0, 1.0]));
    }

    #[test]
    fn refusals_write_nothing() {
        let s = weights();
        let (mut j, mut w) = (vec![9; 6], vec![9.0; 6]);
        assert!(matches!(padded(&s, 0, &mut j, &mut w), Err(Error::InvalidArgument(_))));
        assert!(matches!(padded(&s, 2, &mut j, &mut w[..5]), Err(Error::Length { .. })));
        assert!(matches!(padded(&s, 3, &mut j, &mut w), Err(Error::Length { .. })));
        assert!(matches!(padded(&s, usize::MAX, &mut j, &mut w), Err(Error::InvalidArgument(_))));
        assert!(j.iter().all(|&x| x == 9) && w.iter().all(|&x| x == 9.0));
    }
}
