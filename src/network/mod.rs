//! The recurrent network of a dynamics model: an ordered list of layers (dense, LSTM, GRU, batch
//! norm, activation) run one time step at a time.
//!
//! The layers ([`LayerStack`]) are immutable and shared by every character of a model; everything a
//! step writes ([`NetworkState`]: the recurrent state and the scratch buffers) belongs to one
//! character and is allocated once, so [`LayerStack::step`] never allocates.

pub mod activation;
pub mod batch_norm;
pub mod dense;
pub mod gru;
pub mod lstm;

pub use activation::Activation;
pub use batch_norm::BatchNorm;
pub use dense::Dense;
pub use gru::Gru;
pub use lstm::Lstm;

use crate::error::{check_finite, Error, Result};
use crate::kernels::{Kernels, Weights};

/// One layer of a network.
#[derive(Clone, Debug, PartialEq)]
pub enum Layer {
    /// Fully connected layer with activation.
    Dense(Dense),
    /// One LSTM layer (a stacked LSTM is several).
    Lstm(Lstm),
    /// One GRU layer.
    Gru(Gru),
    /// Per-channel affine batch normalization (kept when it cannot be folded).
    BatchNorm(BatchNorm),
    /// An element-wise activation.
    Activation(Activation),
}

impl Layer {
    /// The layer's type name in a dynamics file.
    pub fn type_name(&self) -> &'static str {
        match self {
            Layer::Dense(_) => "dense",
            Layer::Lstm(_) => "lstm",
            Layer::Gru(_) => "gru",
            Layer::BatchNorm(_) => "batch_norm",
            Layer::Activation(_) => "activation",
        }
    }

    /// The input width the layer requires, `None` for width-agnostic layers (activation).
    pub fn input_width(&self) -> Option<usize> {
        match self {
            Layer::Dense(d) => Some(d.inputs()),
            Layer::Lstm(l) => Some(l.inputs()),
            Layer::Gru(g) => Some(g.inputs()),
            Layer::BatchNorm(b) => Some(b.features()),
            Layer::Activation(_) => None,
        }
    }

    /// The output width for an input of width `input`.
    pub fn output_width(&self, input: usize) -> usize {
        match self {
            Layer::Dense(d) => d.outputs(),
            Layer::Lstm(l) => l.hidden(),
            Layer::Gru(g) => g.hidden(),
            Layer::BatchNorm(_) | Layer::Activation(_) => input,
        }
    }

    /// Recurrent state values the layer carries between steps.
    pub fn state_len(&self) -> usize {
        match self {
            Layer::Lstm(l) => l.state_len(),
            Layer::Gru(g) => g.state_len(),
            _ => 0,
        }
    }

    fn scratch_len(&self) -> usize {
        match self {
            Layer::Lstm(l) => l.scratch_len(),
            Layer::Gru(g) => g.scratch_len(),
            _ => 0,
        }
    }

    /// One step of the layer: `x` (input width) to `y` (output width), reading and updating the
    /// layer's recurrent `state` (length [`Layer::state_len`]) with `scratch` space.
    fn forward(
        &self,
        kernels: &Kernels,
        x: &[f32],
        state: &mut [f32],
        scratch: &mut [f32],
        y: &mut [f32],
    ) {
        match self {
            Layer::Dense(d) => d.forward(kernels, x, y),
            Layer::Lstm(l) => l.forward(kernels, x, state, scratch, y),
            Layer::Gru(g) => g.forward(kernels, x, state, scratch, y),
            Layer::BatchNorm(b) => b.forward(x, y),
            Layer::Activation(a) => {
                y.copy_from_slice(x);
                a.apply(y);
            }
        }
    }
}

/// The construction checks shared by [`Lstm::new`] and [`Gru::new`]: both widths positive, then
/// the lengths of `weight_ih` (`gates * hidden * inputs`), `weight_hh` (`gates * hidden * hidden`)
/// and each named bias (`gates * hidden`), then every bias finite. `kind` (`"lstm"`, `"gru"`)
/// starts the messages and the bias names in non-finite errors (`"lstm bias"`).
fn check_gate_shapes(
    kind: &str,
    gates: usize,
    inputs: usize,
    hidden: usize,
    weight_ih: &Weights,
    weight_hh: &Weights,
    biases: &[(&str, &[f32])],
) -> Result<()> {
    if inputs == 0 || hidden == 0 {
        return Err(Error::InvalidArgument(format!(
            "{kind} layer {inputs} -> {hidden}: widths must be positive"
        )));
    }
    let g = gates * hidden;
    let check = |name: &str, got: usize, want: usize| -> Result<()> {
        if got == want {
            Ok(())
        } else {
            Err(Error::tensor(
                name,
                format!("{kind} {inputs} -> {hidden} needs {want} values, got {got}"),
            ))
        }
    };
    check("weight_ih", weight_ih.len(), g * inputs)?;
    check("weight_hh", weight_hh.len(), g * hidden)?;
    for (name, bias) in biases {
        check(name, bias.len(), g)?;
    }
    for (name, bias) in biases {
        check_finite(&format!("{kind} {name}"), bias)?;
    }
    Ok(())
}

/// The two row-major gate products of a recurrent layer's unfused reference step (the
/// `forward_reference` of [`Lstm`] and [`Gru`]): `gx = W_ih x` and `gh = W_hh h` for a layer of
/// `gates` gates per hidden unit (`h` holds the H hidden values), each `gates * H` long, written to
/// the front of `scratch` and returned.
///
/// # Panics
/// If `scratch` is shorter than `2 * gates * H` or a weight's length does not match the shape.
fn gate_products<'s>(
    kernels: &Kernels,
    weight_ih: &Weights,
    weight_hh: &Weights,
    gates: usize,
    x: &[f32],
    h: &[f32],
    scratch: &'s mut [f32],
) -> (&'s mut [f32], &'s mut [f32]) {
    let g = gates * h.len();
    let (gx, rest) = scratch.split_at_mut(g);
    let gh = &mut rest[..g];
    kernels.gemv(weight_ih, g, x.len(), x, gx);
    kernels.gemv(weight_hh, g, h.len(), h, gh);
    (gx, gh)
}

/// Folds every batch norm into the next layer when it is a dense layer with f32 weights, else into
/// the previous one when that is a linear dense layer with f32 weights; a batch norm that fits
/// neither is kept as a layer. The result computes the same function (up to f32 rounding of the
/// folded weights, which are computed in f64).
pub fn fold_batch_norms(layers: Vec<Layer>) -> Vec<Layer> {
    let mut out: Vec<Layer> = Vec::with_capacity(layers.len());
    let mut iter = layers.into_iter().peekable();
    while let Some(layer) = iter.next() {
        let Layer::BatchNorm(bn) = layer else {
            out.push(layer);
            continue;
        };
        if let Some(Layer::Dense(next)) = iter.peek() {
            if let Some(folded) = bn.fold_into_next(next) {
                iter.next();
                out.push(Layer::Dense(folded));
                continue;
            }
        }
        if let Some(Layer::Dense(prev)) = out.last() {
            if let Some(folded) = bn.fold_into_previous(prev) {
                *out.last_mut().expect("checked above") = Layer::Dense(folded);
                continue;
            }
        }
        out.push(Layer::BatchNorm(bn));
    }
    out
}

/// An ordered list of layers with checked widths.
#[derive(Clone, Debug, PartialEq)]
pub struct LayerStack {
    layers: Vec<Layer>,
    input_width: usize,
    output_width: usize,
    /// Width flowing into each layer, then the output width (`layers.len() + 1` entries).
    widths: Vec<usize>,
    /// Start of each layer's recurrent state in the flat state (`layers.len() + 1` entries).
    state_offsets: Vec<usize>,
    scratch_len: usize,
}

impl LayerStack {
    /// Checks that each layer's input width equals the previous layer's output width (the first
    /// layer's equals `input_width`); a mismatch names the layer by index.
    pub fn new(input_width: usize, layers: Vec<Layer>) -> Result<LayerStack> {
        if input_width == 0 {
            return Err(Error::InvalidArgument("network input width must be positive".into()));
        }
        if layers.is_empty() {
            return Err(Error::InvalidArgument("network has no layers".into()));
        }
        let mut widths = vec![input_width];
        let mut state_offsets = vec![0];
        let mut width = input_width;
        for (i, layer) in layers.iter().enumerate() {
            if let Some(w) = layer.input_width() {
                if w != width {
                    let from = if i == 0 {
                        "the network input".to_string()
                    } else {
                        format!("layer {}", i - 1)
                    };
                    return Err(Error::Mismatch(format!(
                        "network layer {i} ({}) takes width {w}, but {from} gives {width}",
                        layer.type_name()
                    )));
                }
            }
            width = layer.output_width(width);
            widths.push(width);
            state_offsets.push(state_offsets[i] + layer.state_len());
        }
        let scratch_len = layers.iter().map(Layer::scratch_len).max().unwrap_or(0);
        Ok(LayerStack {
            layers,
            input_width,
            output_width: width,
            widths,
            state_offsets,
            scratch_len,
        })
    }

    /// The layers, in order.
    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }
    /// Width of the input vector.
    pub fn input_width(&self) -> usize {
        self.input_width
    }
    /// Width of the output vector.
    pub fn output_width(&self) -> usize {
        self.output_width
    }
    /// Total recurrent state values (all layers, in layer order; LSTM: `h` then `c`).
    pub fn state_len(&self) -> usize {
        *self.state_offsets.last().expect("at least one entry")
    }

    /// Widths flowing between the layers: the input width, then each layer's output width
    /// (`layers().len() + 1` entries).
    pub fn widths(&self) -> &[usize] {
        &self.widths
    }
    /// Where layer `i`'s recurrent state lies in the flat state ([`NetworkState::values`]).
    pub fn state_range(&self, i: usize) -> std::ops::Range<usize> {
        self.state_offsets[i]..self.state_offsets[i + 1]
    }

    /// Fresh per-character state (recurrent state zero) with every buffer a step needs.
    pub fn new_state(&self) -> NetworkState {
        let max_width = self.widths.iter().copied().max().unwrap_or(0);
        NetworkState {
            recurrent: vec![0.0; self.state_len()],
            ping: vec![0.0; max_width],
            pong: vec![0.0; max_width],
            scratch: vec![0.0; self.scratch_len],
        }
    }

    /// Runs one time step: `x` (input width) to `y` (output width), carrying `state`. Fails without
    /// touching anything when a length is wrong or `state` was made by another network. Does not
    /// check `x` for NaN (the caller validates its inputs).
    pub fn step(
        &self,
        kernels: &Kernels,
        state: &mut NetworkState,
        x: &[f32],
        y: &mut [f32],
    ) -> Result<()> {
        if x.len() != self.input_width {
            return Err(Error::Length {
                what: "network input".into(),
                expected: self.input_width,
                got: x.len(),
            });
        }
        if y.len() != self.output_width {
            return Err(Error::Length {
                what: "network output".into(),
                expected: self.output_width,
                got: y.len(),
            });
        }
        let max_width = self.widths.iter().copied().max().unwrap_or(0);
        if state.recurrent.len() != self.state_len()
            || state.scratch.len() < self.scratch_len
            || state.ping.len() < max_width
            || state.pong.len() < max_width
        {
            return Err(Error::Mismatch("network state was made for another network".into()));
        }
        let NetworkState { recurrent, ping, pong, scratch } = state;
        let (mut a, mut b) = (&mut ping[..], &mut pong[..]);
        a[..self.input_width].copy_from_slice(x);
        for (i, layer) in self.layers.iter().enumerate() {
            let (win, wout) = (self.widths[i], self.widths[i + 1]);
            let st = &mut recurrent[self.state_offsets[i]..self.state_offsets[i + 1]];
            layer.forward(kernels, &a[..win], st, scratch, &mut b[..wout]);
            std::mem::swap(&mut a, &mut b);
        }
        y.copy_from_slice(&a[..self.output_width]);
        Ok(())
    }
}

/// The per-character state of a [`LayerStack`]: the recurrent state of every layer (one flat f32
/// slice, for state blobs) and preallocated scratch buffers.
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkState {
    recurrent: Vec<f32>,
    ping: Vec<f32>,
    pong: Vec<f32>,
    scratch: Vec<f32>,
}

impl NetworkState {
    /// The recurrent state of all layers, in layer order (LSTM: `h` then `c`; GRU: `h`).
    pub fn values(&self) -> &[f32] {
        &self.recurrent
    }
    /// The recurrent state of all layers, mutable (crate-internal: batch steps update it in place).
    pub(crate) fn values_mut(&mut self) -> &mut [f32] {
        &mut self.recurrent
    }
    /// Sets the recurrent state to zero (the start of a sequence).
    pub fn reset(&mut self) {
        self.recurrent.fill(0.0);
    }
    /// Restores a state saved with [`NetworkState::values`]; the length and finiteness are
    /// checked before anything changes.
    pub fn restore(&mut self, values: &[f32]) -> Result<()> {
        crate::error::check_input("network state", values, self.recurrent.len())?;
        self.recurrent.copy_from_slice(values);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::Weights;

    fn pseudo(seed: u32, n: usize, scale: f32) -> Vec<f32> {
        let mut s = seed.wrapping_mul(2654435761).wrapping_add(12345) | 1;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 17;
                s ^= s << 5;
                (s as f32 / u32::MAX as f32 * 2.0 - 1.0) * scale
            })
            .collect()
    }

    fn dense(seed: u32, i: usize, o: usize, act: Activation) -> Layer {
        Layer::Dense(
            Dense::new(
                i,
                o,
                Weights::F32(pseudo(seed, i * o, 0.5)),
                Some(pseudo(seed + 1, o, 0.5)),
                act,
            )
            .unwrap(),
        )
    }

    fn bn(seed: u32, n: usize) -> Layer {
        let var: Vec<f32> = pseudo(seed + 3, n, 1.0).iter().map(|v| v.abs() + 0.1).collect();
        Layer::BatchNorm(
            BatchNorm::new(
                &pseudo(seed, n, 2.0),
                &pseudo(seed + 1, n, 1.0),
                &pseudo(seed + 2, n, 1.0),
                &var,
                1e-3,
            )
            .unwrap(),
        )
    }

    fn run(net: &LayerStack, xs: &[Vec<f32>]) -> Vec<Vec<f32>> {
        let mut st = net.new_state();
        xs.iter()
            .map(|x| {
                let mut y = vec![0.0; net.output_width()];
                net.step(&Kernels::scalar(), &mut st, x, &mut y).unwrap();
                y
            })
            .collect()
    }

    #[test]
    fn folding_batch_norm_keeps_the_function() {
        let lstm = Layer::Lstm(
            Lstm::new(
                6,
                4,
                Weights::F32(pseudo(20, 96, 0.5)),
                Weights::F32(pseudo(21, 64, 0.5)),
                pseudo(22, 16, 0.5),
            )
            .unwrap(),
        );
        // BN after an LSTM folds into the next dense; BN after a linear dense (last) folds back.
        let layers = vec![
            dense(1, 5, 6, Activation::Tanh),
            lstm,
            bn(30, 4),
            dense(40, 4, 3, Activation::Tanh),
            dense(50, 3, 3, Activation::Linear),
            bn(60, 3),
        ];
        let unfolded = LayerStack::new(5, layers.clone()).unwrap();
        let folded_layers = fold_batch_norms(layers);
        assert_eq!(folded_layers.len(), 4);
        assert!(folded_layers.iter().all(|l| !matches!(l, Layer::BatchNorm(_))));
        let folded = LayerStack::new(5, folded_layers).unwrap();
        let xs: Vec<Vec<f32>> = (0..6).map(|t| pseudo(100 + t, 5, 1.0)).collect();
        for (a, b) in run(&unfolded, &xs).iter().zip(run(&folded, &xs)) {
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).abs() < 1e-5, "{a:?} vs {b:?}");
            }
        }
        // A BN between two non-linear layers with no dense neighbour it can enter stays.
        let kept = fold_batch_norms(vec![
            dense(1, 5, 4, Activation::Relu),
            bn(2, 4),
            Layer::Activation(Activation::Tanh),
        ]);
        assert!(matches!(kept[1], Layer::BatchNorm(_)));
    }

    #[test]
    fn width_mismatch_names_the_layer() {
        let e = LayerStack::new(
            5,
            vec![dense(1, 5, 6, Activation::Relu), dense(2, 7, 3, Activation::Linear)],
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("layer 1") && e.contains("layer 0") && e.contains('7') && e.contains('6'),
            "{e}"
        );
        let e = LayerStack::new(4, vec![dense(1, 5, 6, Activation::Relu)]).unwrap_err().to_string();
        assert!(e.contains("layer 0") && e.contains("network input"), "{e}");
    }

    #[test]
    fn state_is_carried_reset_and_restored() {
        let gru = Layer::Gru(
            Gru::new(
                3,
                4,
                Weights::F32(pseudo(1, 36, 0.7)),
                Weights::F32(pseudo(2, 48, 0.7)),
                pseudo(3, 12, 0.3),
                pseudo(4, 12, 0.3),
            )
            .unwrap(),
        );
        let net = LayerStack::new(3, vec![gru, dense(5, 4, 2, Activation::Sigmoid)]).unwrap();
        assert_eq!(net.state_len(), 4);
        let k = Kernels::scalar();
        let mut st = net.new_state();
        let x = [0.3, -0.2, 0.9];
        let (mut y1, mut y2) = ([0.0f32; 2], [0.0f32; 2]);
        net.step(&k, &mut st, &x, &mut y1).unwrap();
        let saved = st.values().to_vec();
        net.step(&k, &mut st, &x, &mut y2).unwrap();
        assert_ne!(y1, y2, "the state must change the output");
        let mut other = net.new_state();
        other.restore(&saved).unwrap();
        let mut y3 = [0.0f32; 2];
        net.step(&k, &mut other, &x, &mut y3).unwrap();
        assert_eq!(y2, y3);
        st.reset();
        net.step(&k, &mut st, &x, &mut y3).unwrap();
        assert_eq!(y1, y3);
        assert!(net.step(&k, &mut st, &x[..2], &mut y3).is_err());
        assert!(other.restore(&saved[..3]).is_err());
    }
}
