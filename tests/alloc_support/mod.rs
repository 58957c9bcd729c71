//! The counting global allocator of the zero-allocation tests (`mod alloc_support;` installs it
//! for that test binary): it forwards every call to the system allocator and counts allocations
//! and reallocations, per thread (for tests that run in parallel with others) or on every thread
//! (for work spread over worker threads; only sound in a binary with a single test).
#![allow(dead_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicIsize, AtomicUsize, Ordering};

/// The counting allocator.
pub struct Counting;

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations on every thread while [`EVERY_THREAD`] is on.
static ALL: AtomicUsize = AtomicUsize::new(0);
static EVERY_THREAD: AtomicBool = AtomicBool::new(false);
/// Bytes allocated and not yet freed, on every thread.
static LIVE: AtomicIsize = AtomicIsize::new(0);

thread_local! {
    /// Counting on this thread only (the harness's other threads may allocate).
    static ACTIVE: Cell<bool> = const { Cell::new(false) };
    /// Allocations counted on this thread.
    static MINE: Cell<usize> = const { Cell::new(0) };
    /// Bytes requested by the allocations counted on this thread (reallocations: the new size).
    static MINE_BYTES: Cell<usize> = const { Cell::new(0) };
}

fn count_bytes(n: usize) {
    if ACTIVE.try_with(|a| a.get()).unwrap_or(false) {
        let _ = MINE_BYTES.try_with(|b| b.set(b.get().saturating_add(n)));
    }
}

fn count() {
    if EVERY_THREAD.load(Ordering::SeqCst) {
        ALL.fetch_add(1, Ordering::SeqCst);
    }
    if ACTIVE.try_with(|a| a.get()).unwrap_or(false) {
        let _ = MINE.try_with(|n| n.set(n.get() + 1));
    }
}

// SAFETY: forwards every call unchanged to the system allocator; only counts allocations.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        count_bytes(layout.size());
        LIVE.fetch_add(layout.size() as isize, Ordering::SeqCst);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size() as isize, Ordering::SeqCst);
        // SAFETY: `ptr` was allocated by `System` with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        count_bytes(new_size);
        LIVE.fetch_add(new_size as isize - layout.size() as isize, Ordering::SeqCst);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Allocations `f` makes on the calling thread (after checking, with a probe allocation, that
/// the counter is live).
pub fn on_this_thread(f: impl FnOnce()) -> usize {
    ACTIVE.with(|a| a.set(true));
    let probe = MINE.with(Cell::get);
    drop(std::hint::black_box(vec![0u8; 16]));
    assert!(MINE.with(Cell::get) > probe, "the counting allocator is not active");
    let before = MINE.with(Cell::get);
    f();
    let after = MINE.with(Cell::get);
    ACTIVE.with(|a| a.set(false));
    after - before
}

/// Bytes `f` requests from the allocator on the calling thread, summed over its allocations and
/// reallocations (an upper bound of what it holds at any time).
pub fn bytes_on_this_thread(f: impl FnOnce()) -> usize {
    ACTIVE.with(|a| a.set(true));
    let before = MINE_BYTES.with(Cell::get);
    f();
    let after = MINE_BYTES.with(Cell::get);
    ACTIVE.with(|a| a.set(false));
    after - before
}

/// Allocations on every thread while `f` runs (a probe allocation checks the counter is live
/// and is not counted).
pub fn on_every_thread(f: impl FnOnce()) -> usize {
    let before = ALL.load(Ordering::SeqCst);
    EVERY_THREAD.store(true, Ordering::SeqCst);
    drop(std::hint::black_box(vec![0u8; 16]));
    f();
    EVERY_THREAD.store(false, Ordering::SeqCst);
    let n = ALL.load(Ordering::SeqCst) - before;
    assert!(n >= 1, "the counting allocator is not active");
    n - 1
}

/// Bytes allocated and not yet freed on every thread (sound to compare only in a binary with a
/// single test, where no other test allocates meanwhile).
pub fn live_bytes() -> isize {
    LIVE.load(Ordering::SeqCst)
}
