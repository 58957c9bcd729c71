//! A dynamics step allocates nothing once the state exists: a counting global allocator wraps the
//! system allocator, and the steps of a feature model (research_small: features, LSTM stack,
//! decoder with Chebyshev convolutions) and of a raw-input model (keras_small) are counted.
//! (One test function in this binary, so no other test allocates concurrently.)

use dsnet::dynamics::DynamicsModel;
use dsnet::kernels::Kernels;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards every call unchanged to the system allocator; only counts allocations.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn fixture(name: &str) -> String {
    format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn steps_do_not_allocate() {
    let k = Kernels::scalar();
    let at_start = ALLOCATIONS.load(Ordering::SeqCst);

    let model = DynamicsModel::load(fixture("research_small.dsnet.safetensors")).unwrap();
    let mut state = model.new_state();
    let mut out = vec![0.0f32; model.output_width()];
    assert!(
        ALLOCATIONS.load(Ordering::SeqCst) > at_start,
        "the counter sees the loader's allocations"
    );
    let mut pose = vec![0.0f32; 72];
    let transl = [0.0f32, 0.9, 0.0];
    let betas = [0.0f32; 10];
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    for n in 0..40 {
        pose[6 + 1] = 2.6 + 0.025 * n as f32;
        model.step(&k, &mut state, &pose, &transl, &betas, &mut out).unwrap();
    }
    state.reset();
    model.step(&k, &mut state, &pose, &transl, &betas, &mut out).unwrap();
    let feature_steps = ALLOCATIONS.load(Ordering::SeqCst) - before;

    let model = DynamicsModel::load(fixture("keras_small.dsnet.safetensors")).unwrap();
    let mut state = model.new_state();
    let x = vec![0.1f32; model.input_width()];
    let mut y = vec![0.0f32; model.output_width()];
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    for _ in 0..30 {
        model.step_raw(&k, &mut state, &x, &mut y).unwrap();
    }
    let raw_steps = ALLOCATIONS.load(Ordering::SeqCst) - before;

    assert_eq!(feature_steps, 0, "allocations during 41 feature-model steps");
    assert_eq!(raw_steps, 0, "allocations during 30 raw-model steps");
}
