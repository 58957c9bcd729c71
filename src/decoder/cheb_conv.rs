//! Chebyshev graph convolution of order K with its own scaled Laplacian operator.

use super::upsample::check_csr;
use crate::error::{check_finite, Error, Result};
use crate::kernels::{Csr, Kernels};
use crate::network::Activation;

/// `y = act(sum_k T_k W_k + b)` on a signal `x` `[V, in]` (vertex-major), with `T_0 = x`,
/// `T_1 = L~ x`, `T_k = 2 L~ T_{k-1} - T_{k-2}`; `L~` is the layer's own `[V, V]` operator (for the
/// research code `-D^-1/2 A D^-1/2` of the level's graph), `W` is `[K, in, out]`.
#[derive(Clone, Debug, PartialEq)]
pub struct ChebConv {
    vertices: usize,
    inputs: usize,
    outputs: usize,
    order: usize,
    weight: Vec<f32>,
    bias: Option<Vec<f32>>,
    activation: Activation,
    laplacian: Csr,
}

impl ChebConv {
    /// Checks the sizes (weight `K * in * out`, bias `out`, operator `[V, V]`) and finiteness.
    /// 16-bit weights are widened to f32 by the caller (the weights are small).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        vertices: usize,
        inputs: usize,
        outputs: usize,
        order: usize,
        weight: Vec<f32>,
        bias: Option<Vec<f32>>,
        activation: Activation,
        laplacian: Csr,
    ) -> Result<ChebConv> {
        if vertices == 0 || inputs == 0 || outputs == 0 || order == 0 {
            return Err(Error::InvalidArgument(format!(
                "cheb_conv on {vertices} vertices {inputs} -> {outputs} of order {order}: all must be positive"
            )));
        }
        let need = order * inputs * outputs;
        if weight.len() != need {
            return Err(Error::tensor(
                "weight",
                format!(
                    "cheb_conv [K={order}, {inputs}, {outputs}] needs {need} values, got {}",
                    weight.len()
                ),
            ));
        }
        check_finite("cheb_conv weight", &weight)?;
        if let Some(b) = &bias {
            if b.len() != outputs {
                return Err(Error::tensor(
                    "bias",
                    format!("expected {outputs} values, got {}", b.len()),
                ));
            }
            check_finite("cheb_conv bias", b)?;
        }
        check_csr("laplacian", &laplacian, vertices, vertices)?;
        Ok(ChebConv { vertices, inputs, outputs, order, weight, bias, activation, laplacian })
    }

    /// Vertex count V.
    pub fn vertices(&self) -> usize {
        self.vertices
    }
    /// Input channels.
    pub fn inputs(&self) -> usize {
        self.inputs
    }
    /// Output channels.
    pub fn outputs(&self) -> usize {
        self.outputs
    }
    /// Chebyshev order K (number of terms).
    pub fn order(&self) -> usize {
        self.order
    }
    /// The operator `L~` `[V, V]`.
    pub fn laplacian(&self) -> &Csr {
        &self.laplacian
    }
    /// Scratch length [`ChebConv::forward`] needs: three `T` buffers of `V * in`.
    pub fn scratch_len(&self) -> usize {
        3 * self.vertices * self.inputs
    }

    /// `y [V, out] = act(sum_k T_k W_k + b)` for `x` `[V, in]`, with `scratch` holding at least
    /// [`ChebConv::scratch_len`] values.
    ///
    /// # Panics
    /// If a slice has the wrong length.
    pub fn forward(&self, kernels: &Kernels, x: &[f32], scratch: &mut [f32], y: &mut [f32]) {
        let (v, cin, cout) = (self.vertices, self.inputs, self.outputs);
        let n = v * cin;
        assert!(x.len() == n && y.len() == v * cout && scratch.len() >= 3 * n);
        match &self.bias {
            Some(b) => y.chunks_exact_mut(cout).for_each(|row| row.copy_from_slice(b)),
            None => y.fill(0.0),
        }
        let block = cin * cout;
        // T_0 = x.
        kernels.matmul_acc(x, v, cin, &self.weight[..block], cout, y);
        if self.order > 1 {
            let (t0, rest) = scratch[..3 * n].split_at_mut(n);
            let (t1, t2) = rest.split_at_mut(n);
            let mut slots: [&mut [f32]; 3] = [t0, t1, t2];
            slots[0].copy_from_slice(x);
            // T_1 = L~ T_0.
            {
                let [s0, s1, _] = &mut slots;
                kernels.csr_matmat(&self.laplacian, s0, cin, s1);
            }
            kernels.matmul_acc(slots[1], v, cin, &self.weight[block..2 * block], cout, y);
            for k in 2..self.order {
                // Slots hold T_{k-2}, T_{k-1}; T_k goes into the slot of T_{k-3}.
                let (cur, prev1, prev2) = pick(&mut slots, k % 3, (k - 1) % 3, (k - 2) % 3);
                kernels.csr_matmat(&self.laplacian, prev1, cin, cur);
                for (c, p) in cur.iter_mut().zip(prev2.iter()) {
                    *c = 2.0 * *c - p;
                }
                kernels.matmul_acc(cur, v, cin, &self.weight[k * block..(k + 1) * block], cout, y);
            }
        }
        self.activation.apply(y);
    }
}

/// Borrows slot `a` mutably and slots `b`, `c` shared (all three distinct).
fn pick<'s>(
    slots: &'s mut [&mut [f32]; 3],
    a: usize,
    b: usize,
    c: usize,
) -> (&'s mut [f32], &'s [f32], &'s [f32]) {
    let [s0, s1, s2] = slots;
    match (a, b, c) {
        (0, 1, 2) => (s0, s1, s2),
        (0, 2, 1) => (s0, s2, s1),
        (1, 0, 2) => (s1, s0, s2),
        (1, 2, 0) => (s1, s2, s0),
        (2, 0, 1) => (s2, s0, s1),
        (2, 1, 0) => (s2, s1, s0),
        _ => unreachable!("slot indices are a permutation of 0, 1, 2"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct f64 evaluation of the Chebyshev recurrence with a dense operator.
    fn reference(
        l: &[f64],
        v: usize,
        x: &[f64],
        cin: usize,
        w: &[f64],
        cout: usize,
        k: usize,
    ) -> Vec<f64> {
        let apply = |t: &[f64]| -> Vec<f64> {
            let mut o = vec![0.0; v * cin];
            for i in 0..v {
                for j in 0..v {
                    for c in 0..cin {
                        o[i * cin + c] += l[i * v + j] * t[j * cin + c];
                    }
                }
            }
            o
        };
        let mut ts = vec![x.to_vec()];
        if k > 1 {
            ts.push(apply(x));
        }
        for kk in 2..k {
            let lt = apply(&ts[kk - 1]);
            ts.push(lt.iter().zip(&ts[kk - 2]).map(|(a, b)| 2.0 * a - b).collect());
        }
        let mut y = vec![0.0; v * cout];
        for (kk, t) in ts.iter().enumerate() {
            for i in 0..v {
                for c in 0..cin {
                    for o in 0..cout {
                        y[i * cout + o] += t[i * cin + c] * w[kk * cin * cout + c * cout + o];
                    }
                }
            }
        }
        y
    }

    #[test]
    fn chebyshev_recurrence_matches_a_dense_reference() {
        // A 4-cycle graph: L~ = -D^-1/2 A D^-1/2 with degree 2 everywhere.
        let v = 4;
        let edges = [(0, 1), (1, 2), (2, 3), (3, 0)];
        let mut dense = vec![0.0f64; v * v];
        for &(a, b) in &edges {
            dense[a * v + b] = -0.5;
            dense[b * v + a] = -0.5;
        }
        let mut indptr = vec![0u32];
        let (mut indices, mut values) = (vec![], vec![]);
        for i in 0..v {
            for j in 0..v {
                if dense[i * v + j] != 0.0 {
                    indices.push(j as u32);
                    values.push(dense[i * v + j] as f32);
                }
            }
            indptr.push(indices.len() as u32);
        }
        let l = Csr { rows: v, cols: v, indptr, indices, values };
        let (cin, cout) = (2, 3);
        for order in 1..=6 {
            let w: Vec<f32> =
                (0..order * cin * cout).map(|i| ((i * 7 % 11) as f32 - 5.0) * 0.1).collect();
            let x: Vec<f32> = (0..v * cin).map(|i| ((i * 5 % 7) as f32 - 3.0) * 0.3).collect();
            let conv = ChebConv::new(
                v,
                cin,
                cout,
                order,
                w.clone(),
                Some(vec![0.1, -0.2, 0.3]),
                Activation::Linear,
                l.clone(),
            )
            .unwrap();
            let mut scratch = vec![0.0; conv.scratch_len()];
            let mut y = vec![0.0; v * cout];
            conv.forward(&Kernels::scalar(), &x, &mut scratch, &mut y);
            let wide = |s: &[f32]| s.iter().map(|&a| a as f64).collect::<Vec<_>>();
            let expected = reference(&dense, v, &wide(&x), cin, &wide(&w), cout, order);
            for i in 0..v * cout {
                let e = expected[i] + [0.1f32, -0.2, 0.3][i % cout] as f64;
                assert!((y[i] as f64 - e).abs() < 1e-5, "order {order} value {i}: {} vs {e}", y[i]);
            }
        }
    }

    #[test]
    fn bad_sizes_are_refused() {
        let l = Csr {
            rows: 2,
            cols: 2,
            indptr: vec![0, 1, 2],
            indices: vec![1, 0],
            values: vec![-1.0, -1.0],
        };
        assert!(ChebConv::new(2, 1, 1, 2, vec![1.0], None, Activation::Linear, l.clone()).is_err());
        assert!(ChebConv::new(3, 1, 1, 1, vec![1.0], None, Activation::Linear, l.clone()).is_err());
        let bad = Csr { indices: vec![1, 2], ..l };
        let e = ChebConv::new(2, 1, 1, 1, vec![1.0], None, Activation::Linear, bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("laplacian") && e.contains("column 2"), "{e}");
    }
}
