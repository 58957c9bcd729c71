//! A character's per-frame work allocates nothing once it exists: `step` (pose blend shapes,
//! transform chain, LBS) and `normals` run on the buffers preallocated by `Character::new`.
//! A counting global allocator (this test binary only) proves it.

use dsnet::character::Character;
use dsnet::model::Model;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;

struct Counting;

thread_local! {
    /// Counting is on only in the measuring thread (the harness's other threads may allocate).
    static ACTIVE: Cell<bool> = const { Cell::new(false) };
    /// Allocations counted on this thread: the tests of this file run in parallel, and a shared
    /// counter would see the other test's allocations.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    if ACTIVE.try_with(|a| a.get()).unwrap_or(false) {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
    }
}

// SAFETY: forwards every call unchanged to the system allocator; only counts allocations.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System` with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_set_betas_and_normals_allocate_nothing() {
    let model = Arc::new(Model::demo());
    let mut ch = Character::new(model.clone(), &[0.3]).unwrap();
    let poses: Vec<Vec<f32>> = (0..8)
        .map(|t| (0..72).map(|i| 0.2 * ((t * 72 + i) as f32 * 0.37).sin()).collect())
        .collect();
    let mut out = vec![0.0f32; 3 * model.num_vertices()];
    // The counter sees allocations of this thread.
    ACTIVE.with(|a| a.set(true));
    let probe = ALLOCATIONS.with(Cell::get);
    drop(std::hint::black_box(vec![0u8; 16]));
    assert!(ALLOCATIONS.with(Cell::get) > probe, "the counting allocator is not active");
    let before = ALLOCATIONS.with(Cell::get);
    for (t, pose) in poses.iter().enumerate() {
        let v = ch.step(pose, &[0.0, 0.01 * t as f32, 0.0]).unwrap();
        assert!(v[0].is_finite());
        assert!(ch.normals()[0].is_finite());
        ch.write_normals(&mut out).unwrap();
    }
    ch.set_betas(&[0.1, 0.2]).unwrap();
    ch.reset();
    ACTIVE.with(|a| a.set(false));
    let after = ALLOCATIONS.with(Cell::get);
    assert_eq!(after - before, 0, "allocations during per-frame work");
}

#[test]
fn model_and_character_are_send_and_sync() {
    fn check<T: Send + Sync>() {}
    check::<Model>();
    check::<Character>();
    check::<dsnet::body::BodyModel>();
}
