//! The recurrent networks against independent references, built directly from the golden state
//! dicts (no file format involved): PyTorch GRU (float64), Keras LSTM stack with batch norm
//! (float32), and the research code's LSTM + head (float64) on its own features.
//!
//! Tolerance: 1e-5 absolute on every output (the golden README's bound for a float32 runtime).

use crate::dyn_support;

use dsnet::kernels::{Kernels, Weights};
use dsnet::network::{
    fold_batch_norms, Activation, BatchNorm, Dense, Gru, Layer, LayerStack, Lstm,
};
use dyn_support::Fixture;

/// Transposes a row-major `[rows, cols]` matrix (Keras kernels are `[in, out]`).
fn transpose(m: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0; m.len()];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = m[r * cols + c];
        }
    }
    t
}

/// Streams `seqs` sequences of `frames` inputs through `net` (state zero per sequence) and
/// returns the largest absolute difference to `expected`.
fn max_error(
    net: &LayerStack,
    inputs: &[f32],
    expected: &[f64],
    seqs: usize,
    frames: usize,
) -> f64 {
    let k = Kernels::scalar();
    let (wi, wo) = (net.input_width(), net.output_width());
    let mut state = net.new_state();
    let mut y = vec![0.0f32; wo];
    let mut worst = 0.0f64;
    for s in 0..seqs {
        state.reset();
        for f in 0..frames {
            let row = s * frames + f;
            net.step(&k, &mut state, &inputs[row * wi..(row + 1) * wi], &mut y).unwrap();
            let e = dyn_support::max_abs_diff(&y, &expected[row * wo..(row + 1) * wo]);
            worst = worst.max(e);
        }
    }
    worst
}

#[test]
fn torch_gru_small_matches_pytorch() {
    let sd = Fixture::open("torch_gru_small.state_dict.safetensors");
    let cases = Fixture::open("torch_gru_small.cases.safetensors");
    let (i, h) = (24, 20);
    let mut layers = Vec::new();
    for l in 0..2 {
        let inp = if l == 0 { i } else { h };
        layers.push(Layer::Gru(
            Gru::new(
                inp,
                h,
                Weights::F32(sd.f32(&format!("gru.weight_ih_l{l}"), &[3 * h, inp])),
                Weights::F32(sd.f32(&format!("gru.weight_hh_l{l}"), &[3 * h, h])),
                sd.f32(&format!("gru.bias_ih_l{l}"), &[3 * h]),
                sd.f32(&format!("gru.bias_hh_l{l}"), &[3 * h]),
            )
            .unwrap(),
        ));
    }
    layers.push(Layer::Dense(
        Dense::new(
            h,
            8,
            Weights::F32(sd.f32("head.weight", &[8, h])),
            Some(sd.f32("head.bias", &[8])),
            Activation::Linear,
        )
        .unwrap(),
    ));
    let net = LayerStack::new(i, layers).unwrap();
    let inputs = cases.f32("inputs", &[2, 25, 24]);
    let expected = cases.f64("outputs", &[2, 25, 8]);
    let e = max_error(&net, &inputs, &expected, 2, 25);
    println!("torch_gru_small: max abs error {e:.3e}");
    assert!(e <= 1e-5, "max abs error {e:e}");
}

fn keras_small_layers() -> Vec<Layer> {
    let w = Fixture::open("keras_small.weights.safetensors");
    let dense = |name: &str, i: usize, o: usize, act: Activation| {
        let kernel = w.f32(&format!("{name}/kernel"), &[i, o]);
        Layer::Dense(
            Dense::new(
                i,
                o,
                Weights::F32(transpose(&kernel, i, o)),
                Some(w.f32(&format!("{name}/bias"), &[o])),
                act,
            )
            .unwrap(),
        )
    };
    let (inp, h) = (64, 128);
    // Keras LSTM gate order i, f, c, o is PyTorch's i, f, g, o: transposing is all it takes.
    let lstm = Layer::Lstm(
        Lstm::new(
            inp,
            h,
            Weights::F32(transpose(&w.f32("lstm/lstm_cell/kernel", &[inp, 4 * h]), inp, 4 * h)),
            Weights::F32(transpose(
                &w.f32("lstm/lstm_cell/recurrent_kernel", &[h, 4 * h]),
                h,
                4 * h,
            )),
            w.f32("lstm/lstm_cell/bias", &[4 * h]),
        )
        .unwrap(),
    );
    let bn = Layer::BatchNorm(
        BatchNorm::new(
            &w.f32("bn/gamma", &[h]),
            &w.f32("bn/beta", &[h]),
            &w.f32("bn/moving_mean", &[h]),
            &w.f32("bn/moving_variance", &[h]),
            1e-3,
        )
        .unwrap(),
    );
    vec![
        dense("dense_in", 82, 64, Activation::Linear),
        lstm,
        bn,
        dense("dense_mid", h, 60, Activation::Tanh),
        dense("latent", 60, 100, Activation::Linear),
    ]
}

/// Keras computed in float32 too, so the difference is the two float32 computations' rounding
/// (different summation orders over 82, 64 and 128 terms, its own tanh/sigmoid, and for the folded
/// network the rounding of the folded weights): measured 2.7e-7 unfolded and 3.1e-7 folded, so the
/// README's 1e-5 bound that is asserted holds with a 30x margin; no wider tolerance is needed.
#[test]
fn keras_small_matches_keras_unfolded_and_folded() {
    let cases = Fixture::open("keras_small.cases.safetensors");
    let inputs = cases.f32("inputs", &[2, 30, 82]);
    let expected = cases.f64("outputs", &[2, 30, 100]);
    let layers = keras_small_layers();
    let unfolded = LayerStack::new(82, layers.clone()).unwrap();
    let folded_layers = fold_batch_norms(layers);
    assert_eq!(folded_layers.len(), 4, "the batch norm folds into Dense(60, tanh)");
    let folded = LayerStack::new(82, folded_layers).unwrap();
    let e_unfolded = max_error(&unfolded, &inputs, &expected, 2, 30);
    let e_folded = max_error(&folded, &inputs, &expected, 2, 30);
    println!("keras_small: max abs error {e_unfolded:.3e} unfolded, {e_folded:.3e} with the batch norm folded");
    assert!(e_unfolded <= 1e-5, "unfolded: {e_unfolded:e}");
    assert!(e_folded <= 1e-5, "folded: {e_folded:e}");
}

#[test]
fn research_small_lstm_and_head_give_the_latents() {
    let sd = Fixture::open("research_small.state_dict.safetensors");
    let cases = Fixture::open("research_small.cases.safetensors");
    let (i, h, z) = (204, 16, 8);
    let mut layers = Vec::new();
    for l in 0..2 {
        let inp = if l == 0 { i } else { h };
        // PyTorch adds both biases; sum them in f64 before narrowing.
        let b_ih = sd.f64(&format!("lstm.bias_ih_l{l}"), &[4 * h]);
        let b_hh = sd.f64(&format!("lstm.bias_hh_l{l}"), &[4 * h]);
        let bias = b_ih.iter().zip(&b_hh).map(|(a, b)| (a + b) as f32).collect();
        layers.push(Layer::Lstm(
            Lstm::new(
                inp,
                h,
                Weights::F32(sd.f32(&format!("lstm.weight_ih_l{l}"), &[4 * h, inp])),
                Weights::F32(sd.f32(&format!("lstm.weight_hh_l{l}"), &[4 * h, h])),
                bias,
            )
            .unwrap(),
        ));
    }
    layers.push(Layer::Dense(
        Dense::new(
            h,
            z,
            Weights::F32(sd.f32("feat_layer.weight", &[z, h])),
            Some(sd.f32("feat_layer.bias", &[z])),
            Activation::Linear,
        )
        .unwrap(),
    ));
    let net = LayerStack::new(i, layers).unwrap();
    let features = cases.f32("features", &[38, 204]);
    let latents = cases.f64("latents", &[38, 8]);
    let e = max_error(&net, &features, &latents, 1, 38);
    println!("research_small latents: max abs error {e:.3e}");
    assert!(e <= 1e-5, "max abs error {e:e}");
}
