//! `dsnet_batch_step` called as C would: batched steps of the demo model with dynamics agree with
//! single steps, do not depend on the thread count, report refused characters one by one (the
//! others stepped, the refused unchanged), and fail as a whole, changing nothing, on bad calls.

use crate::capi_support;
use capi_support::BatchCall;

use capi_support::{
    assert_status, last_error, BatchHandle, CharacterHandle as Char, ModelHandle as Model,
};
use std::ffi::{c_char, CStr};
use std::ptr::{null, null_mut};

use dsnet::capi::batch::*;
use dsnet::capi::character::*;
use dsnet::capi::dsnet_status;
use dsnet::capi::model::*;

/// The demo body with the demo dynamics (z8) at `threads` batch threads.
fn demo(threads: u32) -> Model {
    let p = dsnet_model_params { threads, ..dsnet_model_default_params() };
    let mut m = null_mut();
    // SAFETY: a static name, valid params and out-pointer.
    let s = unsafe { dsnet_model_load_demo(c"demo".as_ptr(), &p, &mut m) };
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    Model(m)
}

fn characters(m: &Model, n: usize) -> Vec<Char> {
    (0..n)
        .map(|i| {
            let betas = [0.3 * i as f32 - 0.5, 0.2, -0.1 * i as f32];
            let mut c = null_mut();
            // SAFETY: a live model, betas with their length, a valid out-pointer.
            let s = unsafe { dsnet_character_new(m.0, betas.as_ptr(), betas.len(), &mut c) };
            assert_eq!(s, dsnet_status::Ok, "{}", last_error());
            Char(c)
        })
        .collect()
}

fn batch(m: &Model, capacity: usize) -> BatchHandle {
    let mut b = null_mut();
    // SAFETY: a live model and a valid out-pointer.
    assert_eq!(unsafe { dsnet_batch_new(m.0, capacity, &mut b) }, dsnet_status::Ok);
    BatchHandle(b)
}

const J: usize = 24;
const V: usize = 6890;

/// Frame `f` of character `i`'s motion: distinct per character, every joint moving.
fn motion(n: usize, f: usize) -> (Vec<f32>, Vec<f32>) {
    let mut poses = vec![0.0; n * 3 * J];
    let mut transls = vec![0.0; n * 3];
    for i in 0..n {
        for (k, p) in poses[i * 3 * J..(i + 1) * 3 * J].iter_mut().enumerate() {
            *p = 0.3 * (0.4 * f as f32 + 0.7 * k as f32 + 1.3 * i as f32).sin();
        }
        transls[3 * i..3 * i + 3].copy_from_slice(&[
            0.1 * i as f32,
            0.02 * f as f32,
            0.05 * f as f32,
        ]);
    }
    (poses, transls)
}

fn handles(chars: &[Char]) -> Vec<*mut dsnet_character> {
    chars.iter().map(|c| c.0).collect()
}

/// One batch step; returns (status, statuses, vertices, stepped).
fn step(
    b: &BatchHandle,
    chars: &[*mut dsnet_character],
    poses: &[f32],
    transls: &[f32],
) -> (dsnet_status, Vec<dsnet_status>, Vec<f32>, usize) {
    let n = chars.len();
    let mut statuses = vec![dsnet_status::Panic; n];
    let mut vertices = vec![-7.0f32; n * 3 * V];
    let mut stepped = usize::MAX;
    let call = BatchCall {
        vertices: vertices.as_mut_ptr(),
        vertices_len: vertices.len(),
        stepped: &mut stepped,
        ..BatchCall::new(b.0, chars, poses, transls, &mut statuses)
    };
    // SAFETY: live handles; arrays with their lengths; a valid out-pointer.
    let s = unsafe { call.call() };
    (s, statuses, vertices, stepped)
}

fn single_step(c: &Char, pose: &[f32], transl: &[f32]) -> Vec<f32> {
    let mut out = vec![0.0; 3 * V];
    // SAFETY: a live character, arrays with their lengths.
    let s = unsafe {
        dsnet_character_step(
            c.0,
            pose.as_ptr(),
            pose.len(),
            transl.as_ptr(),
            out.as_mut_ptr(),
            out.len(),
        )
    };
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    out
}

fn frame_index(c: &Char) -> u64 {
    // SAFETY: a live character.
    unsafe { dsnet_character_frame_index(c.0) }
}

fn vertices_of(c: &Char) -> Vec<f32> {
    let mut out = vec![0.0; 3 * V];
    // SAFETY: a live character and a buffer with its length.
    let s = unsafe { dsnet_character_get_vertices(c.0, out.as_mut_ptr(), out.len()) };
    assert_eq!(s, dsnet_status::Ok);
    out
}

fn batch_error(b: &BatchHandle, i: usize) -> Option<String> {
    // SAFETY: a live batch; the result is NULL or NUL-terminated.
    let p: *const c_char = unsafe { dsnet_batch_error(b.0, i) };
    // SAFETY: as above.
    (!p.is_null()).then(|| unsafe { CStr::from_ptr(p) }.to_str().unwrap().to_owned())
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn batched_steps_agree_with_single_steps_and_with_any_thread_count() {
    const N: usize = 5;
    const FRAMES: usize = 5; // frames 0 and 1 are start-up frames; the network runs from frame 2
    let m1 = demo(1);
    let m3 = demo(3);
    // SAFETY: live models.
    assert_eq!(unsafe { (dsnet_model_threads(m1.0), dsnet_model_threads(m3.0)) }, (1, 3));
    assert_eq!(unsafe { dsnet_model_threads(null()) }, 0);
    let single = characters(&m1, N);
    let batched1 = characters(&m1, N);
    let batched3 = characters(&m3, N);
    let b1 = batch(&m1, 2); // grows on the first step
    let b3 = batch(&m3, N);
    // SAFETY: live batches.
    assert_eq!(unsafe { dsnet_batch_capacity(b3.0) }, N);
    let mut worst = 0.0f32;
    for f in 0..FRAMES {
        let (poses, transls) = motion(N, f);
        let (s1, st1, v1, n1) = step(&b1, &handles(&batched1), &poses, &transls);
        let (s3, st3, v3, n3) = step(&b3, &handles(&batched3), &poses, &transls);
        assert_eq!(
            (s1, s3, n1, n3),
            (dsnet_status::Ok, dsnet_status::Ok, N, N),
            "{}",
            last_error()
        );
        assert!(st1.iter().chain(&st3).all(|&s| s == dsnet_status::Ok));
        // Splitting the batch over threads changes no bit.
        assert!(v1 == v3, "frame {f}: 1 and 3 threads differ by {}", max_abs_diff(&v1, &v3));
        for i in 0..N {
            let reference = single_step(
                &single[i],
                &poses[i * 3 * J..(i + 1) * 3 * J],
                &transls[3 * i..3 * i + 3],
            );
            let row = &v1[i * 3 * V..(i + 1) * 3 * V];
            assert_eq!(
                row,
                &vertices_of(&batched1[i])[..],
                "out_vertices row = the character's vertices"
            );
            worst = worst.max(max_abs_diff(row, &reference));
            assert_eq!(frame_index(&batched1[i]), f as u64 + 1);
        }
    }
    // The batched products sum in another order than single steps: f32 rounding only. 1e-6 of
    // the body's ~1.7 m extent (1.7e-6 m) is the "1e-6 relative".
    eprintln!("largest batched vs single difference: {worst:e} m");
    assert!(worst <= 1.7e-6, "batched steps differ from single steps by {worst} m");
}

#[test]
fn refused_characters_are_reported_and_unchanged_while_the_others_step() {
    const N: usize = 4;
    let m = demo(2);
    let other = demo(1);
    let mut chars = characters(&m, N);
    let stranger = characters(&other, 1).pop().unwrap();
    let b = batch(&m, N);
    // Two good frames first, so the characters have history and outputs.
    for f in 0..2 {
        let (poses, transls) = motion(N, f);
        assert_eq!(step(&b, &handles(&chars), &poses, &transls).0, dsnet_status::Ok);
    }
    // Character 1 gets a NaN pose; slot 3 holds a character of another model.
    chars[3] = stranger;
    let before: Vec<(Vec<f32>, u64)> =
        chars.iter().map(|c| (vertices_of(c), frame_index(c))).collect();
    let (mut poses, transls) = motion(N, 2);
    poses[3 * J + 5] = f32::NAN;
    let (s, statuses, vertices, stepped) = step(&b, &handles(&chars), &poses, &transls);
    assert_status(
        s,
        dsnet_status::BatchPartial,
        &["2 of 4 characters refused", "characters[1]: pose", "characters[3]", "another model"],
    );
    assert_eq!(stepped, 2);
    assert_eq!(
        statuses,
        [dsnet_status::Ok, dsnet_status::NonFinite, dsnet_status::Ok, dsnet_status::Mismatch]
    );
    for i in [1, 3] {
        assert_eq!(
            (vertices_of(&chars[i]), frame_index(&chars[i])),
            before[i],
            "character {i} changed"
        );
        assert!(vertices[i * 3 * V..(i + 1) * 3 * V].iter().all(|&x| x == -7.0), "row {i} written");
    }
    for i in [0, 2] {
        assert_eq!(frame_index(&chars[i]), before[i].1 + 1);
        assert_eq!(&vertices[i * 3 * V..(i + 1) * 3 * V], &vertices_of(&chars[i])[..]);
        assert_eq!(batch_error(&b, i), None);
    }
    assert!(batch_error(&b, 1).unwrap().contains("pose"));
    assert!(batch_error(&b, 3).unwrap().contains("another model"));
    assert_eq!(batch_error(&b, 4), None);
    // SAFETY: NULL is reported as no message.
    assert!(unsafe { dsnet_batch_error(null(), 0) }.is_null());
    // The refused character still steps on its own; the next batch step clears the messages.
    let (poses, transls) = motion(N, 3);
    let _ = single_step(&chars[1], &poses[3 * J..6 * J], &transls[3..6]);
    let (s, ..) = step(&b, &handles(&chars[..3]), &poses[..3 * 3 * J], &transls[..9]);
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    assert_eq!(batch_error(&b, 1), None);
}

#[test]
fn bad_calls_fail_whole_and_change_nothing() {
    const N: usize = 3;
    let m = demo(1);
    let chars = characters(&m, N);
    let b = batch(&m, N);
    let (poses, transls) = motion(N, 0);
    let frames = |chars: &[Char]| chars.iter().map(frame_index).collect::<Vec<_>>();
    let untouched =
        |(s, statuses, vertices, stepped): (dsnet_status, Vec<dsnet_status>, Vec<f32>, usize)| {
            assert!(statuses.iter().all(|&s| s == dsnet_status::Panic), "statuses written");
            assert!(vertices.iter().all(|&x| x == -7.0), "vertices written");
            assert_eq!(stepped, usize::MAX, "out_stepped written");
            s
        };
    let h = handles(&chars);
    // A repeated handle: refused, and no character is left marked busy.
    let repeated = [h[0], h[1], h[0]];
    let s = untouched(step(&b, &repeated, &poses, &transls));
    assert_status(s, dsnet_status::InvalidArgument, &["characters[2] is characters[0] again"]);
    // A NULL handle.
    let with_null = [h[0], null_mut(), h[2]];
    let s = untouched(step(&b, &with_null, &poses, &transls));
    assert_status(s, dsnet_status::NullPointer, &["characters[1] is NULL"]);
    // Wrong lengths.
    let s = untouched(step(&b, &h, &poses[1..], &transls));
    assert_status(s, dsnet_status::WrongLength, &["poses (3 characters)", "216"]);
    let s = untouched(step(&b, &h, &poses, &transls[..6]));
    assert_status(s, dsnet_status::WrongLength, &["transls (3 characters)", "9"]);
    assert_eq!(frames(&chars), [0, 0, 0]);

    // Small output buffers, NULL batch, NULL array.
    let mut statuses = [dsnet_status::Panic; N];
    let mut vertices = vec![0.0f32; N * 3 * V - 1];
    let valid = BatchCall::new(b.0, &h, &poses, &transls, &mut statuses);
    // SAFETY: live handles; arrays with their (too small) lengths; NULLs are reported.
    unsafe {
        let s = BatchCall { statuses_len: N - 1, ..valid }.call();
        assert_status(s, dsnet_status::BufferTooSmall, &["out_statuses", "3 needed"]);
        let s =
            BatchCall { vertices: vertices.as_mut_ptr(), vertices_len: vertices.len(), ..valid }
                .call();
        assert_status(
            s,
            dsnet_status::BufferTooSmall,
            &["out_vertices", &format!("{} needed", N * 3 * V)],
        );
        let s = BatchCall { batch: null_mut(), ..valid }.call();
        assert_status(s, dsnet_status::NullPointer, &["batch is NULL"]);
        let s = BatchCall { characters: null(), ..valid }.call();
        assert_status(s, dsnet_status::NullPointer, &["characters is NULL"]);
        // Without vertex output or a stepped count: fine, read the getters.
        let s = valid.call();
        assert_eq!(s, dsnet_status::Ok, "{}", last_error());
        // An empty batch is a no-op.
        let s = BatchCall {
            characters: null(),
            count: 0,
            poses: null(),
            poses_len: 0,
            transls: null(),
            transls_len: 0,
            statuses: null_mut(),
            statuses_len: 0,
            ..valid
        }
        .call();
        assert_eq!(s, dsnet_status::Ok, "{}", last_error());
        let mut out = null_mut();
        assert_status(dsnet_batch_new(null(), 4, &mut out), dsnet_status::NullPointer, &["model"]);
        assert!(out.is_null());
        dsnet_batch_free(null_mut());
    }
    assert_eq!(frames(&chars), [1, 1, 1]);
}
