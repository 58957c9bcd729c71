//! Persistent worker threads for batch steps: started once when a model loads, parked on a
//! condition variable between jobs, ended when the model drops.
//!
//! A job is a borrowed closure called once for every index `0..chunks`; the submitting thread
//! takes part and returns only when every index has run. Indices are claimed from an atomic
//! counter, so the thread count decides only WHO runs an index, never what an index computes:
//! callers that cut their work into fixed chunks get bit-identical results on any thread count.
//! Nothing is allocated per job.
//!
//! Workers and the submitter spin for a while before they sleep (a worker waiting for the next
//! job, the submitter waiting for the workers to finish), so that a caller running many short
//! jobs back to back (the passes of a single character's parallel decoder, tens of microseconds
//! each) does not pay a sleep and wake-up per job: [`SPIN`], or [`SPIN_PARALLEL_STEP`] for the
//! pool of a model whose single characters run their frames on it.

use std::marker::PhantomData;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a worker spins for the next job, and the submitter for the workers, before sleeping
/// on a condition variable: longer than the gaps between the passes of one parallel frame,
/// short against a 60 fps frame (a worker spins at most this long after each job: under 1 % of
/// a core at 60 jobs per second).
pub(crate) const SPIN: Duration = Duration::from_micros(100);

/// [`SPIN`] for a model with [`crate::model::ModelParams::parallel_step`]: also longer than the
/// serial parts between two parallel frames at engine rates (features, skinning, the caller's
/// own work between calls), because waking a sleeping worker on this kind of VM costs tens to
/// hundreds of microseconds (measured: a 2 ms spin made the two-core frame 13 % faster than a
/// 100 µs one, docs/KERNELS.md). A worker then spins up to 2 ms after each frame: about 12 % of
/// a core at 60 frames per second, the price of the opt-in latency mode.
pub(crate) const SPIN_PARALLEL_STEP: Duration = Duration::from_millis(2);

/// Spins until `done()` or `spin` has passed; returns whether `done()` held.
fn spin_until(spin: Duration, done: impl Fn() -> bool) -> bool {
    let start = Instant::now();
    let mut n = 0u32;
    loop {
        if done() {
            return true;
        }
        std::hint::spin_loop();
        n = n.wrapping_add(1);
        if n.is_multiple_of(64) && start.elapsed() > spin {
            return done();
        }
    }
}

/// The closure of a job: called with (participant id, chunk index).
type JobFn = dyn Fn(usize, usize) + Sync;

/// A job as the workers see it: the closure with its lifetime erased, and the chunk count.
#[derive(Clone, Copy)]
struct Job {
    f: *const JobFn,
    chunks: usize,
}

// SAFETY: the pointer is only dereferenced by workers while the submitting thread waits in
// `Pool::run` for them (see `Pool::run`), and the closure is `Sync`, so calling it from
// another thread is allowed.
unsafe impl Send for Job {}

struct State {
    /// Incremented for every job; a worker runs each generation once.
    generation: u64,
    job: Option<Job>,
    /// Workers that have not yet finished the current generation.
    running: usize,
    /// Workers that have started (see [`Pool::new`]).
    started: usize,
    shutdown: bool,
}

struct Shared {
    state: Mutex<State>,
    /// Signals a new generation (or shutdown) to the workers.
    wake: Condvar,
    /// Signals the submitter that `running` reached zero (and `Pool::new` that a worker started).
    done: Condvar,
    /// The next unclaimed chunk index of the current job.
    next: AtomicUsize,
    /// Set when a worker's part of the current job panicked.
    panicked: AtomicBool,
    /// `State::generation`, readable without the lock (written under it): what a spinning
    /// worker watches.
    generation: AtomicU64,
    /// `State::running`, readable without the lock (written under it, `Release` after the
    /// worker's part of the job): what a spinning submitter watches.
    running: AtomicUsize,
    /// How long to spin before sleeping ([`SPIN`] or [`SPIN_PARALLEL_STEP`]).
    spin: Duration,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic never happens while the lock is held (jobs run outside it), so poisoning
        // cannot leave the state inconsistent.
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Claims and runs chunks of `job` until none is left.
    fn claim_loop(&self, job: Job, participant: usize) {
        // SAFETY: `job.f` points at the closure borrowed by `Pool::run`, which does not return
        // (nor unwind past the borrow) before every worker has left this function for this job.
        let f = unsafe { &*job.f };
        loop {
            let i = self.next.fetch_add(1, Ordering::Relaxed);
            if i >= job.chunks {
                break;
            }
            f(participant, i);
        }
    }
}

/// A fixed set of persistent worker threads (possibly none).
pub(crate) struct Pool {
    shared: Arc<Shared>,
    workers: Vec<JoinHandle<()>>,
    /// Held for the duration of a job: one job at a time; a second submitter runs its job
    /// alone on its own thread instead of waiting.
    busy: Mutex<()>,
}

impl std::fmt::Debug for Pool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pool").field("workers", &self.workers.len()).finish()
    }
}

impl Pool {
    /// A pool for `threads` threads in all: the submitting thread plus `threads - 1` workers
    /// (none for 0 or 1), spinning [`SPIN`] before they sleep.
    #[cfg(test)]
    pub(crate) fn new(threads: usize) -> std::io::Result<Pool> {
        Pool::with_spin(threads, SPIN)
    }

    /// [`Pool::new`] spinning `spin` before sleeping.
    pub(crate) fn with_spin(threads: usize, spin: Duration) -> std::io::Result<Pool> {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                generation: 0,
                job: None,
                running: 0,
                started: 0,
                shutdown: false,
            }),
            wake: Condvar::new(),
            done: Condvar::new(),
            next: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
            generation: AtomicU64::new(0),
            running: AtomicUsize::new(0),
            spin,
        });
        let mut pool = Pool { shared, workers: Vec::new(), busy: Mutex::new(()) };
        for id in 1..threads.max(1) {
            let shared = Arc::clone(&pool.shared);
            let handle = std::thread::Builder::new()
                .name(format!("dsnet-batch-{id}"))
                .spawn(move || worker(&shared, id))?;
            // On an error above, dropping `pool` shuts down the workers started so far.
            pool.workers.push(handle);
        }
        // Wait until every worker runs: a thread's start-up allocates (e.g. the standard
        // library's thread-local bookkeeping), and it must not happen later, during a step,
        // where "no allocation after warm-up" is promised (and tested by counting all threads).
        let mut st = pool.shared.lock();
        while st.started < pool.workers.len() {
            st = pool.shared.done.wait(st).unwrap_or_else(PoisonError::into_inner);
        }
        drop(st);
        Ok(pool)
    }

    /// Threads that run a job: the submitter plus the workers.
    pub(crate) fn threads(&self) -> usize {
        1 + self.workers.len()
    }

    /// Calls `f(participant, i)` once for every `i` in `0..chunks`, spread over the submitting
    /// thread (participant 0) and the workers (1..[`Pool::threads`]); returns when all calls
    /// have returned. Runs everything on the calling thread when the pool has no workers, when
    /// there is a single chunk, or when another job is running. A panic in any call is re-raised
    /// here after every participant has stopped.
    pub(crate) fn run(&self, chunks: usize, f: &(dyn Fn(usize, usize) + Sync)) {
        let busy =
            if self.workers.is_empty() || chunks <= 1 { None } else { self.busy.try_lock().ok() };
        let Some(_busy) = busy else {
            (0..chunks).for_each(|i| f(0, i));
            return;
        };
        // SAFETY: only the lifetime is erased (same fat-pointer layout). The erased pointer
        // lives in `State::job` and is used by the workers only until `running` drops to zero;
        // `Finish` below waits for that before this function returns or unwinds, so the
        // closure outlives every use.
        let erased: *const JobFn = unsafe {
            std::mem::transmute::<*const (dyn Fn(usize, usize) + Sync + '_), *const JobFn>(f)
        };
        let job = Job { f: erased, chunks };
        self.shared.next.store(0, Ordering::Relaxed);
        self.shared.panicked.store(false, Ordering::Relaxed);
        {
            let mut st = self.shared.lock();
            st.job = Some(job);
            st.generation = st.generation.wrapping_add(1);
            st.running = self.workers.len();
            self.shared.running.store(st.running, Ordering::Relaxed);
            self.shared.generation.store(st.generation, Ordering::Release);
        }
        self.shared.wake.notify_all();

        /// Waits for the workers when dropped (normal return or unwinding).
        struct Finish<'a>(&'a Shared);
        impl Drop for Finish<'_> {
            fn drop(&mut self) {
                // `Acquire` pairs with the workers' `Release` store of `running`: their writes
                // are visible once it reads zero (the lock below orders them too).
                spin_until(self.0.spin, || self.0.running.load(Ordering::Acquire) == 0);
                let mut st = self.0.lock();
                while st.running > 0 {
                    st = self.0.done.wait(st).unwrap_or_else(PoisonError::into_inner);
                }
                st.job = None;
            }
        }
        let finish = Finish(&self.shared);
        self.shared.claim_loop(job, 0);
        drop(finish);
        if self.shared.panicked.load(Ordering::Relaxed) {
            panic!("a dsnet batch worker thread panicked");
        }
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        self.shared.lock().shutdown = true;
        self.shared.wake.notify_all();
        for w in self.workers.drain(..) {
            // A worker that panicked outside a job has nothing left to report.
            let _ = w.join();
        }
    }
}

fn worker(shared: &Shared, id: usize) {
    shared.lock().started += 1;
    shared.done.notify_all();
    let mut seen = 0u64;
    loop {
        spin_until(shared.spin, || shared.generation.load(Ordering::Acquire) != seen);
        let job = {
            let mut st = shared.lock();
            while st.generation == seen && !st.shutdown {
                st = shared.wake.wait(st).unwrap_or_else(PoisonError::into_inner);
            }
            if st.shutdown {
                return;
            }
            seen = st.generation;
            st.job
        };
        if let Some(job) = job {
            if catch_unwind(AssertUnwindSafe(|| shared.claim_loop(job, id))).is_err() {
                shared.panicked.store(true, Ordering::Relaxed);
            }
        }
        let mut st = shared.lock();
        st.running -= 1;
        shared.running.store(st.running, Ordering::Release);
        if st.running == 0 {
            shared.done.notify_all();
        }
    }
}

/// The threads of one character's parallel frame ([`crate::model::ModelParams::parallel_step`]):
/// the pool, and the work that runs beside the frame's serial stages (the pose blend shapes, in
/// `side_chunks` chunks), which runs exactly once: inside [`Team::run_beside`] when a decode
/// starts, else in [`Team::finish`].
pub(crate) struct Team<'a> {
    pool: &'a Pool,
    side_chunks: usize,
    side: &'a (dyn Fn(usize) + Sync),
    side_done: std::cell::Cell<bool>,
}

impl<'a> Team<'a> {
    /// A team on `pool` with `side(i)` for `i` in `0..side_chunks` to run once.
    pub(crate) fn new(
        pool: &'a Pool,
        side_chunks: usize,
        side: &'a (dyn Fn(usize) + Sync),
    ) -> Self {
        Team { pool, side_chunks, side, side_done: std::cell::Cell::new(false) }
    }

    /// The pool, for the passes of the parallel stages.
    pub(crate) fn pool(&self) -> &Pool {
        self.pool
    }

    /// Runs `first` on one thread while the others run side chunks (and that thread too, once
    /// `first` is done); the side chunks run here only the first time.
    pub(crate) fn run_beside(&self, first: impl FnOnce() + Send) {
        let side = if self.side_done.replace(true) { 0 } else { self.side_chunks };
        let first = Mutex::new(Some(first));
        let side_fn = self.side;
        self.pool.run(1 + side, &|_, i| {
            if i == 0 {
                // Index 0 runs once: the lock never waits, and `first` is there.
                let f = first.lock().unwrap_or_else(PoisonError::into_inner).take();
                f.expect("index 0 runs once")();
            } else {
                side_fn(i - 1);
            }
        });
    }

    /// Runs the side chunks if [`Team::run_beside`] has not.
    pub(crate) fn finish(&self) {
        if !self.side_done.replace(true) {
            let side_fn = self.side;
            self.pool.run(self.side_chunks, &|_, i| side_fn(i));
        }
    }
}

/// A slice handed out in disjoint fixed-size parts to the participants of a pool run (the batch
/// and the bake split their buffers with it).
pub(crate) struct Parts<'a, T> {
    ptr: *mut T,
    len: usize,
    part: usize,
    _borrow: PhantomData<&'a mut [T]>,
}

// SAFETY: `Parts` gives threads `&mut` access to disjoint parts of a slice it borrows mutably
// (see `Parts::get`), which is what sending `&mut [T]` to other threads requires: `T: Send`.
unsafe impl<T: Send> Sync for Parts<'_, T> {}

impl<'a, T> Parts<'a, T> {
    pub(crate) fn new(slice: &'a mut [T], part: usize) -> Self {
        Parts { ptr: slice.as_mut_ptr(), len: slice.len(), part, _borrow: PhantomData }
    }

    /// Part `i`: `part` elements from `i * part` (fewer at the end, none past it).
    ///
    /// # Safety
    /// While the result lives, no other call may obtain part `i`. A pool run gives each chunk
    /// index to exactly one call and each participant id to one thread.
    #[allow(clippy::mut_from_ref)]
    pub(crate) unsafe fn get(&self, i: usize) -> &mut [T] {
        let a = i.saturating_mul(self.part).min(self.len);
        let b = a.saturating_add(self.part).min(self.len);
        // SAFETY: `a..b` lies inside the mutably borrowed slice; exclusive access to the part
        // is the caller's contract.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(a), b - a) }
    }

    /// Elements `range` (clamped to the slice), whatever the part size.
    ///
    /// # Safety
    /// While the result lives, no other call may obtain an overlapping range or part.
    #[allow(clippy::mut_from_ref)]
    pub(crate) unsafe fn range(&self, range: std::ops::Range<usize>) -> &mut [T] {
        let b = range.end.min(self.len);
        let a = range.start.min(b);
        // SAFETY: `a..b` lies inside the mutably borrowed slice; exclusive access to the range
        // is the caller's contract.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(a), b - a) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU64;

    #[test]
    fn every_chunk_runs_once_on_any_thread_count() {
        for threads in [0, 1, 2, 3] {
            let pool = Pool::new(threads).unwrap();
            assert_eq!(pool.threads(), threads.max(1));
            for chunks in [0, 1, 2, 7, 100] {
                let hits: Vec<AtomicU64> = (0..chunks).map(|_| AtomicU64::new(0)).collect();
                let max_participant = AtomicUsize::new(0);
                pool.run(chunks, &|p, i| {
                    hits[i].fetch_add(1, Ordering::Relaxed);
                    max_participant.fetch_max(p, Ordering::Relaxed);
                });
                assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 1));
                assert!(max_participant.load(Ordering::Relaxed) < pool.threads());
            }
        }
    }

    #[test]
    fn a_panicking_chunk_is_reraised_and_the_pool_keeps_working() {
        let pool = Pool::new(2).unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| {
            pool.run(8, &|_, i| {
                if i == 5 {
                    panic!("chunk 5");
                }
            })
        }));
        assert!(r.is_err());
        let count = AtomicUsize::new(0);
        pool.run(16, &|_, _| {
            count.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(count.load(Ordering::Relaxed), 16);
    }

    #[test]
    fn a_team_runs_its_side_chunks_exactly_once() {
        for threads in [1, 2, 3] {
            let pool = Pool::new(threads).unwrap();
            let hits: Vec<AtomicU64> = (0..9).map(|_| AtomicU64::new(0)).collect();
            let side = |i: usize| {
                hits[i].fetch_add(1, Ordering::Relaxed);
            };
            // Beside a first job, then again (no side work the second time), then finish (none).
            let team = Team::new(&pool, hits.len(), &side);
            let mut first = 0;
            team.run_beside(|| first += 1);
            team.run_beside(|| first += 10);
            team.finish();
            assert_eq!(first, 11);
            assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 1), "{threads} threads");
            // Without a job beside: finish runs them.
            let team = Team::new(&pool, hits.len(), &side);
            team.finish();
            team.finish();
            assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 2), "{threads} threads");
        }
    }

    #[test]
    fn parts_ranges_are_the_slices_they_name() {
        let mut v: Vec<u32> = (0..10).collect();
        let parts = Parts::new(&mut v, 4);
        // SAFETY: the parts and ranges taken below do not overlap.
        let (a, b, c) = unsafe { (parts.get(0), parts.range(4..7), parts.range(9..20)) };
        assert_eq!((&a[..], &b[..], &c[..]), (&[0, 1, 2, 3][..], &[4, 5, 6][..], &[9][..]));
        // SAFETY: nothing else is borrowed from `parts` any more.
        assert!(unsafe { parts.range(12..15) }.is_empty());
    }

    #[test]
    fn concurrent_submitters_each_complete() {
        let pool = Pool::new(2).unwrap();
        std::thread::scope(|s| {
            for _ in 0..3 {
                s.spawn(|| {
                    for _ in 0..50 {
                        let count = AtomicUsize::new(0);
                        pool.run(9, &|_, _| {
                            count.fetch_add(1, Ordering::Relaxed);
                        });
                        assert_eq!(count.load(Ordering::Relaxed), 9);
                    }
                });
            }
        });
    }
}
