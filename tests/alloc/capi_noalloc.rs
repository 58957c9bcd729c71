//! The C calls of the per-frame loop allocate nothing once warm, as docs/C_API.md promises:
//! `dsnet_character_step` and `dsnet_batch_step` within the batch's capacity, on one thread and
//! on two (the model's worker thread included). A counting global allocator counts every
//! allocation of every thread while the calls run (this binary has a single test, so no other
//! test runs meanwhile).

use crate::alloc_support;
use crate::capi_support;

use alloc_support::on_every_thread as allocations;
use capi_support::{last_error, BatchCall, BatchHandle, CharacterHandle, ModelHandle};
use std::ptr::null_mut;

use dsnet::capi::batch::*;
use dsnet::capi::character::*;
use dsnet::capi::dsnet_status;
use dsnet::capi::model::*;

/// Poses and translations of `n` characters at frame `f`.
fn motion(j: usize, n: usize, f: usize) -> (Vec<f32>, Vec<f32>) {
    let poses = (0..n * 3 * j).map(|i| 0.3 * (0.37 * i as f32 + 0.1 * f as f32).sin()).collect();
    let transls = (0..n * 3).map(|i| 0.01 * (i + f) as f32).collect();
    (poses, transls)
}

pub fn c_steps_allocate_nothing_when_warm() {
    for threads in [1u32, 2] {
        let p = dsnet_model_params { threads, ..dsnet_model_default_params() };
        let mut m = null_mut();
        // SAFETY: a static name, valid params and out-pointer.
        let s = unsafe { dsnet_model_load_demo(c"demo".as_ptr(), &p, &mut m) };
        assert_eq!(s, dsnet_status::Ok, "{}", last_error());
        let model = ModelHandle(m);
        // SAFETY: a live model.
        let (j, v) =
            unsafe { (dsnet_model_num_joints(model.0), dsnet_model_num_vertices(model.0)) };
        let n = 6;
        let chars: Vec<CharacterHandle> = (0..n)
            .map(|i| {
                let betas = [0.1 * i as f32];
                let mut c = null_mut();
                // SAFETY: a live model, betas with their length, a valid out-pointer.
                let s = unsafe { dsnet_character_new(model.0, betas.as_ptr(), 1, &mut c) };
                assert_eq!(s, dsnet_status::Ok, "{}", last_error());
                CharacterHandle(c)
            })
            .collect();
        let handles: Vec<_> = chars.iter().map(|c| c.0).collect();
        let mut b = null_mut();
        // SAFETY: a live model and a valid out-pointer.
        assert_eq!(unsafe { dsnet_batch_new(model.0, n, &mut b) }, dsnet_status::Ok);
        let batch = BatchHandle(b);
        let frames: Vec<_> = (0..8).map(|f| motion(j, n, f)).collect();
        let mut statuses = vec![dsnet_status::Panic; n];
        let mut vertices = vec![0.0f32; n * 3 * v];
        let mut stepped = 0usize;
        let step = |(poses, transls): &(Vec<f32>, Vec<f32>),
                    statuses: &mut [dsnet_status],
                    vertices: &mut [f32],
                    stepped: &mut usize| {
            let call = BatchCall {
                vertices: vertices.as_mut_ptr(),
                vertices_len: vertices.len(),
                stepped,
                ..BatchCall::new(batch.0, &handles, poses, transls, statuses)
            };
            // SAFETY: live handles, each once; every buffer with its length, none overlapping.
            unsafe { call.call() }
        };
        // Warm-up: the start-up frames and the first network frames.
        for frame in &frames[..3] {
            let s = step(frame, &mut statuses, &mut vertices, &mut stepped);
            assert_eq!(s, dsnet_status::Ok, "{}", last_error());
        }
        let count = allocations(|| {
            for frame in &frames[3..] {
                let s = step(frame, &mut statuses, &mut vertices, &mut stepped);
                assert_eq!((s, stepped), (dsnet_status::Ok, n));
            }
        });
        assert_eq!(count, 0, "threads {threads}: {count} allocations in 5 dsnet_batch_step calls");
        assert!(statuses.iter().all(|&s| s == dsnet_status::Ok));

        // Single steps of a warm character through the C API.
        let one = &chars[0];
        let mut out = vec![0.0f32; 3 * v];
        let (poses, transls) = &frames[7];
        let count = allocations(|| {
            for _ in 0..3 {
                // SAFETY: a live handle; the pose, translation and output with their lengths.
                let s = unsafe {
                    dsnet_character_step(
                        one.0,
                        poses[..3 * j].as_ptr(),
                        3 * j,
                        transls.as_ptr(),
                        out.as_mut_ptr(),
                        out.len(),
                    )
                };
                assert_eq!(s, dsnet_status::Ok);
            }
        });
        assert_eq!(
            count, 0,
            "threads {threads}: {count} allocations in 3 dsnet_character_step calls"
        );

        // The counter sees a C step that must allocate: one beyond the batch's capacity.
        let mut cold = null_mut();
        // SAFETY: a live model and a valid out-pointer.
        assert_eq!(unsafe { dsnet_batch_new(model.0, 0, &mut cold) }, dsnet_status::Ok);
        let cold = BatchHandle(cold);
        let (poses, transls) = &frames[3];
        let count = allocations(|| {
            // SAFETY: as above, on the cold batch, without vertex output.
            let s = unsafe {
                dsnet_batch_step(
                    cold.0,
                    handles.as_ptr(),
                    n,
                    poses.as_ptr(),
                    poses.len(),
                    transls.as_ptr(),
                    transls.len(),
                    statuses.as_mut_ptr(),
                    statuses.len(),
                    null_mut(),
                    0,
                    null_mut(),
                )
            };
            assert_eq!(s, dsnet_status::Ok);
        });
        assert!(count > 0, "threads {threads}: a step beyond capacity must allocate");
    }
}
