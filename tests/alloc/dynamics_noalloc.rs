//! A dynamics step allocates nothing once the state exists: a counting global allocator wraps the
//! system allocator, and the steps of a feature model (research_small: features, LSTM stack,
//! decoder with Chebyshev convolutions) and of a raw-input model (keras_small) are counted.
//! (One test function in this binary, so no other test allocates concurrently.)

use crate::alloc_support;

use dsnet::dynamics::DynamicsModel;
use dsnet::kernels::Kernels;

fn fixture(name: &str) -> String {
    format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

pub fn steps_do_not_allocate() {
    let k = Kernels::scalar();
    let mut loaded = None;
    let load = alloc_support::on_every_thread(|| {
        let model = DynamicsModel::load(fixture("research_small.dsnet.safetensors")).unwrap();
        let (state, out) = (model.new_state(), vec![0.0f32; model.output_width()]);
        loaded = Some((model, state, out));
    });
    assert!(load > 0, "the counter sees the loader's allocations");
    let (model, mut state, mut out) = loaded.unwrap();
    let mut pose = vec![0.0f32; 72];
    let transl = [0.0f32, 0.9, 0.0];
    let betas = [0.0f32; 10];
    let feature_steps = alloc_support::on_every_thread(|| {
        for n in 0..40 {
            pose[6 + 1] = 2.6 + 0.025 * n as f32;
            model.step(&k, &mut state, &pose, &transl, &betas, &mut out).unwrap();
        }
        state.reset();
        model.step(&k, &mut state, &pose, &transl, &betas, &mut out).unwrap();
    });

    let model = DynamicsModel::load(fixture("keras_small.dsnet.safetensors")).unwrap();
    let mut state = model.new_state();
    let x = vec![0.1f32; model.input_width()];
    let mut y = vec![0.0f32; model.output_width()];
    let raw_steps = alloc_support::on_every_thread(|| {
        for _ in 0..30 {
            model.step_raw(&k, &mut state, &x, &mut y).unwrap();
        }
    });

    assert_eq!(feature_steps, 0, "allocations during 41 feature-model steps");
    assert_eq!(raw_steps, 0, "allocations during 30 raw-model steps");
}
