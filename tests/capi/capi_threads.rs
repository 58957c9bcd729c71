//! Threads, as docs/C_API.md states the rules: one model shared by 8 threads, each stepping and
//! advancing its own characters with random poses (plus a 9th thread advancing a batch of the
//! same model, whose steps run on the model's worker threads), gives bit-identical outputs to
//! the same work done serially; and the misuse the docs forbid, one character used by two
//! threads at once, is refused with an error by the handle's busy flag (an atomic claim), not
//! a data race.
//!
//! `DSNET_THREADS_FRAMES` sets the frames per character (default 24, CI-sized).
//! `DSNET_THREADS_MODEL=research_small` runs the 8 + 1 threads test on the small research fixture
//! (572 vertices against the demo's 6,890; the same C API, handles, busy flags, batch and
//! worker pool as the demo model): `.ci/sanitize rust-thread` runs it for 10,000 frames
//! under ThreadSanitizer, where the demo model's frames would take hours on a 2-core machine.

use crate::capi_support;

use capi_support::{last_error, BatchHandle, CharacterHandle, ModelHandle};
use std::ptr::null_mut;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use dsnet::capi::batch::*;
use dsnet::capi::character::*;
use dsnet::capi::dsnet_status;
use dsnet::capi::model::*;
use dsnet::capi::playback::*;

const THREADS: usize = 8;
const CHARS_PER_THREAD: usize = 2;
const BATCH: usize = 3;

/// A raw handle moved to another thread (each handle is used by one thread at a time, except in
/// the misuse test, which is about the library refusing exactly that).
struct Shared<T>(*mut T);
impl<T> Clone for Shared<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Shared<T> {}
// SAFETY: the C API lets handles move between threads; models are immutable and shared.
unsafe impl<T> Send for Shared<T> {}
// SAFETY: as above.
unsafe impl<T> Sync for Shared<T> {}

fn frames() -> usize {
    std::env::var("DSNET_THREADS_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(24)
}

/// splitmix64 over (stream, frame): the same random pose whichever thread asks.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn pose(stream: u64, frame: usize, joints: usize) -> (Vec<f32>, [f32; 3], f64) {
    let mut s = mix(stream << 32 | frame as u64);
    let mut next = || {
        s = mix(s);
        (s >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    };
    let p = (0..3 * joints).map(|_| 1.2 * next()).collect();
    let t = [0.05 * frame as f32 + next(), 0.9, 0.2 * next()];
    let dt = [1.0 / 60.0, 1.0 / 24.0, 1.0 / 144.0, 0.1][(mix(s) % 4) as usize];
    (p, t, dt)
}

/// FNV-1a over the bits of `values`.
fn hash(h: &mut u64, values: &[f32]) {
    for v in values {
        for b in v.to_bits().to_le_bytes() {
            *h = (*h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3);
        }
    }
}

/// The model of the 8 + 1 threads test: the demo (default) or, with
/// `DSNET_THREADS_MODEL=research_small`, the small research fixture.
fn threads_model(threads: u32) -> ModelHandle {
    match std::env::var("DSNET_THREADS_MODEL").as_deref() {
        Err(_) | Ok("demo") => demo_model(threads),
        Ok("research_small") => {
            let body = capi_support::fixture_c_path("research_small.body.safetensors");
            let dynamics = capi_support::fixture_c_path("research_small.dsnet.safetensors");
            let mut params = dsnet_model_default_params();
            params.threads = threads;
            let mut m = null_mut();
            // SAFETY: NUL-terminated paths, valid params and out pointer.
            let s = unsafe {
                dsnet_model_load_with_dynamics(body.as_ptr(), dynamics.as_ptr(), &params, &mut m)
            };
            assert_eq!(s, dsnet_status::Ok, "{}", last_error());
            ModelHandle(m)
        }
        Ok(other) => panic!("DSNET_THREADS_MODEL={other:?}: expected demo or research_small"),
    }
}

fn demo_model(threads: u32) -> ModelHandle {
    let mut params = dsnet_model_default_params();
    params.threads = threads;
    let mut m = null_mut();
    // SAFETY: a NUL-terminated name, valid params and out pointer.
    let s = unsafe { dsnet_model_load_demo(c"demo".as_ptr(), &params, &mut m) };
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    ModelHandle(m)
}

fn new_character(model: *const dsnet_model, stream: u64) -> CharacterHandle {
    let betas = [0.3 * (stream % 5) as f32 - 0.6, 0.2];
    let mut c = null_mut();
    // SAFETY: a live model, 2 betas, a valid out pointer.
    let s = unsafe { dsnet_character_new(model, betas.as_ptr(), 2, &mut c) };
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    CharacterHandle(c)
}

/// The work of one stream on its own character: steps, advances at odd rates and teleports,
/// hashing every frame's vertices.
fn character_work(model: *const dsnet_model, stream: u64, frames: usize) -> u64 {
    // SAFETY: a live model.
    let (joints, verts) =
        unsafe { (dsnet_model_num_joints(model), dsnet_model_num_vertices(model)) };
    let c = new_character(model, stream);
    let mut out = vec![0f32; 3 * verts];
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for f in 0..frames {
        let (p, t, dt) = pose(stream, f, joints);
        // SAFETY: a live character used by this thread only; arrays of the lengths passed.
        let s = unsafe {
            match f % 7 {
                0 | 3 => dsnet_character_step(c.0, p.as_ptr(), p.len(), t.as_ptr(), null_mut(), 0),
                6 if f % 21 == 20 => dsnet_character_teleport(c.0, p.as_ptr(), p.len(), t.as_ptr()),
                _ => {
                    dsnet_character_advance(c.0, p.as_ptr(), p.len(), t.as_ptr(), dt, null_mut(), 0)
                }
            }
        };
        assert_eq!(s, dsnet_status::Ok, "stream {stream} frame {f}: {}", last_error());
        // SAFETY: as above.
        let s = unsafe { dsnet_character_get_vertices(c.0, out.as_mut_ptr(), out.len()) };
        assert_eq!(s, dsnet_status::Ok);
        hash(&mut h, &out);
    }
    h
}

/// A batch of [`BATCH`] characters advanced together (the model's worker threads run its steps).
fn batch_work(model: *const dsnet_model, frames: usize) -> u64 {
    // SAFETY: a live model.
    let (joints, verts) =
        unsafe { (dsnet_model_num_joints(model), dsnet_model_num_vertices(model)) };
    let chars: Vec<CharacterHandle> =
        (0..BATCH).map(|i| new_character(model, 100 + i as u64)).collect();
    let ptrs: Vec<*mut dsnet_character> = chars.iter().map(|c| c.0).collect();
    let mut b = null_mut();
    // SAFETY: a live model, a valid out pointer.
    assert_eq!(unsafe { dsnet_batch_new(model, BATCH, &mut b) }, dsnet_status::Ok);
    let b = BatchHandle(b);
    let mut out = vec![0f32; BATCH * 3 * verts];
    let mut statuses = [dsnet_status::Ok; BATCH];
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for f in 0..frames {
        let mut poses = Vec::new();
        let mut transls = Vec::new();
        for i in 0..BATCH {
            let (p, t, _) = pose(100 + i as u64, f, joints);
            poses.extend(p);
            transls.extend(t);
        }
        let dt = pose(99, f, joints).2;
        // SAFETY: live handles used by this thread only; arrays of the lengths passed.
        let s = unsafe {
            dsnet_batch_advance(
                b.0,
                ptrs.as_ptr(),
                BATCH,
                poses.as_ptr(),
                poses.len(),
                transls.as_ptr(),
                transls.len(),
                dt,
                statuses.as_mut_ptr(),
                BATCH,
                out.as_mut_ptr(),
                out.len(),
                null_mut(),
            )
        };
        assert_eq!(s, dsnet_status::Ok, "batch frame {f}: {}", last_error());
        hash(&mut h, &out);
    }
    h
}

#[test]
fn eight_threads_on_one_model_match_the_serial_run() {
    let frames = frames();
    let model = threads_model(2);
    let m = Shared(model.0);
    let streams: Vec<u64> = (0..(THREADS * CHARS_PER_THREAD) as u64).collect();

    // Serial: every stream, then the batch, on this thread.
    let serial: Vec<u64> = streams.iter().map(|&s| character_work(m.0, s, frames)).collect();
    let serial_batch = batch_work(m.0, frames);

    // Concurrent: 8 threads with 2 streams each (interleaved frame by frame), and the batch.
    let start = Arc::new(Barrier::new(THREADS + 1));
    let workers: Vec<_> = (0..THREADS)
        .map(|t| {
            let start = Arc::clone(&start);
            std::thread::spawn(move || {
                let m = m;
                start.wait();
                (0..CHARS_PER_THREAD)
                    .map(|k| character_work(m.0, (t * CHARS_PER_THREAD + k) as u64, frames))
                    .collect::<Vec<u64>>()
            })
        })
        .collect();
    let batch = std::thread::spawn(move || {
        let m = m;
        batch_work(m.0, frames)
    });
    start.wait();
    let concurrent: Vec<u64> = workers.into_iter().flat_map(|w| w.join().unwrap()).collect();
    assert_eq!(concurrent, serial, "threads changed the characters' outputs");
    assert_eq!(batch.join().unwrap(), serial_batch, "threads changed the batch's outputs");
}

#[test]
fn one_character_from_two_threads_is_refused_not_raced() {
    let model = demo_model(1);
    // SAFETY: a live model.
    let joints = unsafe { dsnet_model_num_joints(model.0) };
    let c = new_character(model.0, 7);
    let shared = Shared(c.0);
    let refused = Arc::new(AtomicUsize::new(0));
    let done = Arc::new(AtomicBool::new(false));
    let deadline = Instant::now() + Duration::from_secs(20);
    let callers: Vec<_> = (0..2)
        .map(|t| {
            let (refused, done) = (Arc::clone(&refused), Arc::clone(&done));
            std::thread::spawn(move || {
                let c = shared;
                let mut f = 0;
                // Until both threads have seen a refusal (or the deadline).
                while !done.load(Ordering::Relaxed) && Instant::now() < deadline {
                    let (p, tr, dt) = pose(t, f, joints);
                    f += 1;
                    // SAFETY: a live character (the misuse under test is the second thread).
                    let s = unsafe {
                        if f % 2 == 0 {
                            dsnet_character_step(
                                c.0,
                                p.as_ptr(),
                                p.len(),
                                tr.as_ptr(),
                                null_mut(),
                                0,
                            )
                        } else {
                            dsnet_character_advance(
                                c.0,
                                p.as_ptr(),
                                p.len(),
                                tr.as_ptr(),
                                dt,
                                null_mut(),
                                0,
                            )
                        }
                    };
                    match s {
                        dsnet_status::Ok => {}
                        dsnet_status::InvalidArgument => {
                            let m = last_error();
                            assert!(m.contains("character is in use by another call"), "{m}");
                            if refused.fetch_add(1, Ordering::Relaxed) >= 8 {
                                done.store(true, Ordering::Relaxed);
                            }
                        }
                        other => panic!("thread {t}: {other:?}: {}", last_error()),
                    }
                }
            })
        })
        .collect();
    for t in callers {
        t.join().unwrap();
    }
    assert!(refused.load(Ordering::Relaxed) > 0, "no concurrent call was refused in 20 s");
    // The handle is usable afterwards (not poisoned) and still gives finite outputs.
    let (p, t, _) = pose(9, 0, joints);
    // SAFETY: a live character, now used by this thread only.
    let s = unsafe { dsnet_character_step(c.0, p.as_ptr(), p.len(), t.as_ptr(), null_mut(), 0) };
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    let mut v = vec![0f32; 3 * unsafe { dsnet_model_num_vertices(model.0) }];
    // SAFETY: as above.
    assert_eq!(
        unsafe { dsnet_character_get_vertices(c.0, v.as_mut_ptr(), v.len()) },
        dsnet_status::Ok
    );
    assert!(v.iter().all(|x| x.is_finite()));
}

#[test]
fn a_character_in_a_running_batch_is_refused_to_another_thread() {
    // A batch step claims its characters; a single step on one of them from another thread
    // meanwhile is refused (and a batch given a character another thread is stepping refuses
    // that member's whole call, naming it).
    let model = demo_model(1);
    // SAFETY: a live model.
    let (joints, verts) =
        unsafe { (dsnet_model_num_joints(model.0), dsnet_model_num_vertices(model.0)) };
    let c = new_character(model.0, 3);
    let shared = Shared(c.0);
    let mut b = null_mut();
    // SAFETY: a live model, a valid out pointer.
    assert_eq!(unsafe { dsnet_batch_new(model.0, 1, &mut b) }, dsnet_status::Ok);
    let b = BatchHandle(b);
    let bs = Shared(b.0);
    let seen = Arc::new(AtomicUsize::new(0));
    let done = Arc::new(AtomicBool::new(false));
    let deadline = Instant::now() + Duration::from_secs(20);
    let (seen2, done2) = (Arc::clone(&seen), Arc::clone(&done));
    let batcher = std::thread::spawn(move || {
        let (c, b) = (shared, bs);
        let chars = [c.0];
        let mut statuses = [dsnet_status::Ok; 1];
        let mut f = 0;
        while !done2.load(Ordering::Relaxed) && Instant::now() < deadline {
            let (p, t, _) = pose(1, f, joints);
            f += 1;
            // SAFETY: live handles; arrays of the lengths passed.
            let s = unsafe {
                dsnet_batch_step(
                    b.0,
                    chars.as_ptr(),
                    1,
                    p.as_ptr(),
                    p.len(),
                    t.as_ptr(),
                    3,
                    statuses.as_mut_ptr(),
                    1,
                    null_mut(),
                    0,
                    null_mut(),
                )
            };
            match s {
                dsnet_status::Ok => {}
                dsnet_status::InvalidArgument => {
                    let m = last_error();
                    assert!(m.contains("characters[0] is in use by another call"), "{m}");
                    seen2.fetch_add(1, Ordering::Relaxed);
                }
                other => panic!("batch: {other:?}: {}", last_error()),
            }
        }
    });
    let mut out = vec![0f32; 3 * verts];
    let mut f = 0;
    while !done.load(Ordering::Relaxed) && Instant::now() < deadline {
        let (p, t, _) = pose(2, f, joints);
        f += 1;
        // SAFETY: a live character (shared with the batch thread: the misuse under test).
        let s = unsafe {
            dsnet_character_step(c.0, p.as_ptr(), p.len(), t.as_ptr(), out.as_mut_ptr(), out.len())
        };
        match s {
            dsnet_status::Ok => assert!(out.iter().all(|x| x.is_finite())),
            dsnet_status::InvalidArgument => {
                assert!(
                    last_error().contains("character is in use by another call"),
                    "{}",
                    last_error()
                );
                seen.fetch_add(1, Ordering::Relaxed);
            }
            other => panic!("step: {other:?}: {}", last_error()),
        }
        if seen.load(Ordering::Relaxed) >= 8 {
            done.store(true, Ordering::Relaxed);
        }
    }
    done.store(true, Ordering::Relaxed);
    batcher.join().unwrap();
    assert!(seen.load(Ordering::Relaxed) > 0, "no concurrent call was refused in 20 s");
}
