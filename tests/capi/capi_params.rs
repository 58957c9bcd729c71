//! `dsnet_model_params` growth rules, exercised through raw bytes as callers compiled against
//! older and newer headers would pass them: any `struct_size` from the first version's size up to
//! this library's is accepted (missing fields take defaults), a larger one only with a zero tail;
//! the speed options reach the model (`dsnet_model_get_params`, `dsnet_model_isa`,
//! `dsnet_model_pose_blend_shapes_storage`).

use crate::capi_support;

use capi_support::{assert_status as assert_fails, last_error};
use std::ffi::{c_int, CStr};
use std::mem::{offset_of, size_of};
use std::ptr::{null, null_mut};

use dsnet::body::BodyModel;
use dsnet::capi::dsnet_status;
use dsnet::capi::model::*;
use dsnet::kernels::{Isa, Weights};

const BODY: &str =
    concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/body_small.body.safetensors");

/// The first published struct (libdsnet 0.1.0 before the speed options), as such a caller has it.
#[repr(C)]
#[derive(Clone, Copy)]
struct ParamsV1 {
    struct_size: usize,
    isa: c_int,
}

/// Caller memory of any size: a params struct of an older or newer header, as bytes.
#[repr(C, align(8))]
struct Raw([u8; 160]);

impl Raw {
    /// `size` bytes holding this library's defaults (as far as they fit), `struct_size = size`,
    /// the rest zero; bytes past `size` are 0xAB (never read by the library).
    fn new(size: usize) -> Raw {
        let mut raw = Raw([0xAB; 160]);
        let defaults = dsnet_model_default_params();
        // SAFETY: dsnet_model_params is a repr(C) struct of integers without implicit padding
        // (checked by `params_layout_has_no_implicit_padding`), so all its bytes are initialized.
        let bytes = unsafe {
            std::slice::from_raw_parts(
                (&defaults as *const dsnet_model_params).cast::<u8>(),
                size_of::<dsnet_model_params>(),
            )
        };
        raw.0[..size].fill(0);
        let n = size.min(bytes.len());
        raw.0[..n].copy_from_slice(&bytes[..n]);
        raw.0[..size_of::<usize>()].copy_from_slice(&size.to_ne_bytes());
        raw
    }
    fn set_i32(&mut self, offset: usize, value: i32) {
        self.0[offset..offset + 4].copy_from_slice(&value.to_ne_bytes());
    }
    fn as_params(&self) -> *const dsnet_model_params {
        (self as *const Raw).cast()
    }
}

/// Loads the body fixture with the params at `p`.
fn load_with(p: *const dsnet_model_params) -> (dsnet_status, *mut dsnet_model) {
    let path = std::ffi::CString::new(BODY).unwrap();
    let mut m = null_mut();
    // SAFETY: a valid path and out-pointer; `p` points to at least its struct_size bytes.
    let s = unsafe { dsnet_model_load(path.as_ptr(), p, &mut m) };
    (s, m)
}

/// The params a model reports, in this library's struct.
fn params_of(m: *const dsnet_model) -> dsnet_model_params {
    let mut out = dsnet_model_default_params();
    // SAFETY: a live model; `out` is a whole struct with struct_size set.
    assert_eq!(
        unsafe { dsnet_model_get_params(m, &mut out) },
        dsnet_status::Ok,
        "{}",
        last_error()
    );
    out
}

fn free(m: *mut dsnet_model) {
    // SAFETY: made by dsnet_model_load, freed once.
    unsafe { dsnet_model_free(m) }
}

#[test]
fn params_layout_has_no_implicit_padding() {
    // Growth relies on it: v1 callers' padding became `reserved0` (ignored), new fields start at
    // the first version's size, and the struct has no padding a caller could leave uncleared.
    assert_eq!(PARAMS_MIN_SIZE, size_of::<ParamsV1>());
    assert_eq!(offset_of!(dsnet_model_params, isa), offset_of!(ParamsV1, isa));
    assert!(offset_of!(dsnet_model_params, pose_blend_shapes) >= PARAMS_MIN_SIZE);
    let fields = [
        (offset_of!(dsnet_model_params, struct_size), size_of::<usize>()),
        (offset_of!(dsnet_model_params, isa), 4),
        (offset_of!(dsnet_model_params, reserved0), 4),
        (offset_of!(dsnet_model_params, pose_blend_shapes), 4),
        (offset_of!(dsnet_model_params, dense_weights), 4),
        (offset_of!(dsnet_model_params, decoder_compute), 4),
        (offset_of!(dsnet_model_params, threads), 4),
        (offset_of!(dsnet_model_params, max_steps_per_advance), 4),
        (offset_of!(dsnet_model_params, startup_ramp_seconds), 4),
        (offset_of!(dsnet_model_params, teleport_distance), 4),
        (offset_of!(dsnet_model_params, transition_seconds), 4),
        (offset_of!(dsnet_model_params, vertex_weights), size_of::<*const f32>()),
        (offset_of!(dsnet_model_params, vertex_weights_len), size_of::<usize>()),
        (offset_of!(dsnet_model_params, parallel_step), 4),
        (offset_of!(dsnet_model_params, reserved1), 4),
    ];
    let mut end = 0;
    for (offset, size) in fields {
        assert_eq!(offset, end, "implicit padding before offset {offset}");
        end = offset + size;
    }
    assert_eq!(end, size_of::<dsnet_model_params>());
}

#[test]
fn defaults_are_the_rust_defaults() {
    let d = dsnet_model_default_params();
    assert_eq!(d.struct_size, size_of::<dsnet_model_params>());
    assert_eq!(d.isa, dsnet_isa::Auto as c_int);
    assert_eq!(d.reserved0, 0);
    assert_eq!(d.pose_blend_shapes, dsnet_weight_storage::AsStored as c_int);
    assert_eq!(d.dense_weights, dsnet_weight_storage::AsStored as c_int);
    assert_eq!(d.decoder_compute, dsnet_decoder_compute::F32 as c_int);
    assert_eq!(d.threads, 0);
    assert_eq!((d.parallel_step, d.reserved1), (0, 0));
    // Stable values: C code compiled against any header keeps meaning the same thing.
    assert_eq!(
        [
            dsnet_weight_storage::AsStored as i32,
            dsnet_weight_storage::F32 as i32,
            dsnet_weight_storage::F16 as i32,
            dsnet_weight_storage::Bf16 as i32
        ],
        [0, 1, 2, 3]
    );
    assert_eq!([dsnet_decoder_compute::F32 as i32, dsnet_decoder_compute::Bf16 as i32], [0, 1]);
}

#[test]
fn first_version_callers_get_defaults_for_the_new_fields() {
    // A v1 caller: struct_size 16 (on LP64), garbage in its padding where reserved0 now is.
    let mut raw = Raw::new(PARAMS_MIN_SIZE);
    raw.set_i32(offset_of!(ParamsV1, isa), dsnet_isa::Scalar as c_int);
    if offset_of!(dsnet_model_params, reserved0) + 4 <= PARAMS_MIN_SIZE {
        raw.set_i32(offset_of!(dsnet_model_params, reserved0), 0x5555_5555);
    }
    // Bytes past the caller's struct hold 0xAB: values no field accepts, so reading them would fail.
    let (s, m) = load_with(raw.as_params());
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    let p = params_of(m);
    assert_eq!(p.isa, dsnet_isa::Scalar as c_int);
    assert_eq!(p.pose_blend_shapes, dsnet_weight_storage::AsStored as c_int);
    assert_eq!(p.dense_weights, dsnet_weight_storage::AsStored as c_int);
    assert_eq!(p.decoder_compute, dsnet_decoder_compute::F32 as c_int);
    assert_eq!(p.threads, 0);
    free(m);

    // The real v1 struct, by value.
    let v1 = ParamsV1 { struct_size: size_of::<ParamsV1>(), isa: dsnet_isa::Scalar as c_int };
    let (s, m) = load_with((&v1 as *const ParamsV1).cast());
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    free(m);
}

#[test]
fn every_whole_field_prefix_is_accepted_and_cut_fields_are_refused() {
    let ours = size_of::<dsnet_model_params>();
    let ends = [
        PARAMS_MIN_SIZE,
        offset_of!(dsnet_model_params, pose_blend_shapes) + 4,
        offset_of!(dsnet_model_params, dense_weights) + 4,
        offset_of!(dsnet_model_params, decoder_compute) + 4,
        offset_of!(dsnet_model_params, threads) + 4,
        offset_of!(dsnet_model_params, max_steps_per_advance) + 4,
        offset_of!(dsnet_model_params, startup_ramp_seconds) + 4,
        offset_of!(dsnet_model_params, teleport_distance) + 4,
        offset_of!(dsnet_model_params, transition_seconds) + 4,
        offset_of!(dsnet_model_params, vertex_weights) + size_of::<*const f32>(),
        offset_of!(dsnet_model_params, vertex_weights_len) + size_of::<usize>(),
        offset_of!(dsnet_model_params, parallel_step) + 4,
        ours,
    ];
    for size in PARAMS_MIN_SIZE..=ours {
        let mut raw = Raw::new(size);
        // Ask for f16 pose blend shapes, bf16 dense weights and compute, 2 threads, where they fit.
        let mut set = |field: usize, value: i32| {
            if field + 4 <= size {
                raw.set_i32(field, value);
            }
        };
        set(offset_of!(dsnet_model_params, pose_blend_shapes), 2);
        set(offset_of!(dsnet_model_params, dense_weights), 3);
        set(offset_of!(dsnet_model_params, decoder_compute), 1);
        set(offset_of!(dsnet_model_params, threads), 2);
        let (s, m) = load_with(raw.as_params());
        if ends.contains(&size) {
            assert_eq!(s, dsnet_status::Ok, "struct_size {size}: {}", last_error());
            let p = params_of(m);
            let has = |field: usize| field + 4 <= size;
            let expect = |field: usize, value: i32| if has(field) { value } else { 0 };
            assert_eq!(
                p.pose_blend_shapes,
                expect(offset_of!(dsnet_model_params, pose_blend_shapes), 2)
            );
            assert_eq!(p.dense_weights, expect(offset_of!(dsnet_model_params, dense_weights), 3));
            assert_eq!(
                p.decoder_compute,
                expect(offset_of!(dsnet_model_params, decoder_compute), 1)
            );
            assert_eq!(p.threads as i32, expect(offset_of!(dsnet_model_params, threads), 2));
            free(m);
        } else {
            assert_fails(
                s,
                dsnet_status::InvalidArgument,
                &[&format!("struct_size is {size}"), "ends inside field"],
            );
            assert!(m.is_null());
        }
    }
}

#[test]
fn newer_callers_are_accepted_when_the_unknown_fields_are_zero() {
    let ours = size_of::<dsnet_model_params>();
    for extra in [4, 8, 24, 64] {
        let size = ours + extra;
        let mut raw = Raw::new(size);
        raw.set_i32(offset_of!(dsnet_model_params, isa), dsnet_isa::Scalar as c_int);
        raw.set_i32(offset_of!(dsnet_model_params, threads), 3);
        let (s, m) = load_with(raw.as_params());
        assert_eq!(s, dsnet_status::Ok, "struct_size {size}: {}", last_error());
        let p = params_of(m);
        assert_eq!((p.isa, p.threads), (dsnet_isa::Scalar as c_int, 3));
        free(m);

        // A non-zero byte anywhere in the unknown tail: refused, naming the size and the byte.
        for at in [ours, size - 1] {
            let mut raw = Raw::new(size);
            raw.0[at] = 1;
            let (s, m) = load_with(raw.as_params());
            assert_fails(
                s,
                dsnet_status::InvalidArgument,
                &[&format!("struct_size is {size}"), &format!("byte {at} is not zero"), "newer"],
            );
            assert!(m.is_null());
        }
    }
}

#[test]
fn sizes_outside_every_version_are_refused() {
    for size in [0, 1, 8, PARAMS_MIN_SIZE - 1, 1 << 20, usize::MAX] {
        let mut raw = Raw::new(PARAMS_MIN_SIZE);
        raw.0[..size_of::<usize>()].copy_from_slice(&size.to_ne_bytes());
        let (s, m) = load_with(raw.as_params());
        assert_fails(s, dsnet_status::InvalidArgument, &[&format!("struct_size is {size}")]);
        assert!(m.is_null());
    }
}

#[test]
fn bad_enum_values_name_the_field() {
    type Edit = fn(&mut dsnet_model_params);
    let cases: [(Edit, &str); 5] = [
        (|p| p.isa = 17, "params.isa is 17"),
        (|p| p.pose_blend_shapes = 5, "params.pose_blend_shapes is 5, not a dsnet_weight_storage"),
        // DSNET_WEIGHT_STORAGE_INT8 is a pose-blend-shape storage only.
        (|p| p.dense_weights = 4, "params.dense_weights is int8"),
        (|p| p.dense_weights = -1, "params.dense_weights is -1, not a dsnet_weight_storage"),
        (|p| p.decoder_compute = 2, "params.decoder_compute is 2, not a dsnet_decoder_compute"),
    ];
    for (set, needle) in cases {
        let mut p = dsnet_model_default_params();
        set(&mut p);
        let (s, m) = load_with(&p);
        assert_fails(s, dsnet_status::InvalidArgument, &[needle]);
        assert!(m.is_null());
    }
    // reserved0 is ignored whatever it holds (v1 callers' padding).
    let p = dsnet_model_params { reserved0: -7, ..dsnet_model_default_params() };
    let (s, m) = load_with(&p);
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    free(m);
}

#[test]
fn get_params_reports_the_level_in_use_and_respects_the_callers_size() {
    let p = dsnet_model_params {
        dense_weights: dsnet_weight_storage::F16 as c_int,
        decoder_compute: dsnet_decoder_compute::Bf16 as c_int,
        threads: 2,
        ..dsnet_model_default_params()
    };
    let (s, m) = load_with(&p);
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    let got = params_of(m);
    // Auto resolves to the level the kernels run at, which dsnet_model_isa names too.
    let isa = Isa::ALL.iter().copied().find(|i| {
        // SAFETY: a live model; dsnet_model_isa returns a static NUL-terminated name.
        unsafe { CStr::from_ptr(dsnet_model_isa(m)) }.to_str().unwrap() == i.name()
    });
    let code = match isa.expect("dsnet_model_isa names a level") {
        Isa::Scalar => dsnet_isa::Scalar,
        Isa::Avx2 => dsnet_isa::Avx2,
        Isa::Avx512 => dsnet_isa::Avx512,
        Isa::Neon => dsnet_isa::Neon,
    };
    assert_eq!(got.isa, code as c_int);
    assert_eq!(got.dense_weights, dsnet_weight_storage::F16 as c_int);
    assert_eq!(got.decoder_compute, dsnet_decoder_compute::Bf16 as c_int);
    assert_eq!(got.threads, 2);

    // A v1 caller's struct: only isa is written; the bytes after it are untouched.
    let mut raw = Raw::new(PARAMS_MIN_SIZE);
    raw.0[PARAMS_MIN_SIZE..].fill(0xCD);
    let before = raw.0;
    // SAFETY: a live model; `raw` holds PARAMS_MIN_SIZE writable bytes (and more).
    let s = unsafe { dsnet_model_get_params(m, (&mut raw as *mut Raw).cast()) };
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    let isa_at = offset_of!(dsnet_model_params, isa);
    assert_eq!(i32::from_ne_bytes(raw.0[isa_at..isa_at + 4].try_into().unwrap()), code as c_int);
    assert_eq!(raw.0[..isa_at], before[..isa_at], "struct_size is left alone");
    assert_eq!(
        raw.0[PARAMS_MIN_SIZE..],
        before[PARAMS_MIN_SIZE..],
        "nothing past the v1 struct is written"
    );

    // Too small, and NULLs.
    let mut raw = Raw::new(PARAMS_MIN_SIZE);
    raw.0[..size_of::<usize>()].copy_from_slice(&4usize.to_ne_bytes());
    // SAFETY: a live model and writable memory / NULLs, which are reported.
    unsafe {
        assert_fails(
            dsnet_model_get_params(m, (&mut raw as *mut Raw).cast()),
            dsnet_status::InvalidArgument,
            &["struct_size is 4"],
        );
        assert_fails(
            dsnet_model_get_params(m, null_mut()),
            dsnet_status::NullPointer,
            &["out_params"],
        );
        let mut out = dsnet_model_default_params();
        assert_fails(
            dsnet_model_get_params(null(), &mut out),
            dsnet_status::NullPointer,
            &["model"],
        );
    }
    free(m);
}

#[test]
fn pose_blend_shapes_storage_reports_what_the_model_holds() {
    // The fixture stores f32; a copy of it with f16 pose blend shapes is held as f16 as stored.
    let bytes = std::fs::read(BODY).unwrap();
    let mut body = BodyModel::from_bytes(&bytes).unwrap();
    let (s, m) = load_with(null());
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    // SAFETY: a live model, then NULL.
    unsafe {
        assert_eq!(dsnet_model_pose_blend_shapes_storage(m), dsnet_weight_storage::F32);
        assert_eq!(dsnet_model_pose_blend_shapes_storage(null()), dsnet_weight_storage::AsStored);
    }
    free(m);
    let f16: Vec<half::f16> =
        body.pose_dirs.to_f32_vec().into_iter().map(half::f16::from_f32).collect();
    body.pose_dirs = Weights::F16(f16);
    let f16_file = body.to_bytes();
    let mut m = null_mut();
    // SAFETY: the file's bytes with their length, NULL params, a valid out-pointer.
    let s =
        unsafe { dsnet_model_load_from_memory(f16_file.as_ptr(), f16_file.len(), null(), &mut m) };
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    // SAFETY: a live model.
    assert_eq!(unsafe { dsnet_model_pose_blend_shapes_storage(m) }, dsnet_weight_storage::F16);
    free(m);
}

/// Largest Euclidean vertex distance (m) between the generated demo-z8 model (whose precision
/// bounds docs/KERNELS.md records) loaded with
/// `params` and with the defaults, over a 30-frame motion through the C API.
fn demo_walk_difference(params: &dsnet_model_params) -> f64 {
    let walk = |p: *const dsnet_model_params| -> Vec<Vec<f32>> {
        let mut m = null_mut();
        // SAFETY: a static name, valid params (or NULL) and out-pointer.
        let s = unsafe { dsnet_model_load_demo(c"demo-z8".as_ptr(), p, &mut m) };
        assert_eq!(s, dsnet_status::Ok, "{}", last_error());
        let mut c = null_mut();
        let betas = [0.5f32, -0.2];
        // SAFETY: a live model; betas with their length; a valid out-pointer.
        let s =
            unsafe { dsnet::capi::character::dsnet_character_new(m, betas.as_ptr(), 2, &mut c) };
        assert_eq!(s, dsnet_status::Ok, "{}", last_error());
        let mut frames = Vec::new();
        for f in 0..30 {
            let pose: Vec<f32> =
                (0..72).map(|k| 0.3 * (0.2 * f as f32 + 0.7 * k as f32).sin()).collect();
            let transl = [0.0, 0.0, 0.02 * f as f32];
            let mut out = vec![0.0f32; 3 * 6890];
            // SAFETY: a live character; arrays with their lengths.
            let s = unsafe {
                dsnet::capi::character::dsnet_character_step(
                    c,
                    pose.as_ptr(),
                    pose.len(),
                    transl.as_ptr(),
                    out.as_mut_ptr(),
                    out.len(),
                )
            };
            assert_eq!(s, dsnet_status::Ok, "{}", last_error());
            frames.push(out);
        }
        // SAFETY: made above, freed once.
        unsafe {
            dsnet::capi::character::dsnet_character_free(c);
            dsnet_model_free(m);
        }
        frames
    };
    let (reference, variant) = (walk(null()), walk(params));
    let mut worst = 0.0f64;
    for (a, b) in reference.iter().zip(&variant) {
        for (p, q) in a.chunks_exact(3).zip(b.chunks_exact(3)) {
            let d: f64 =
                p.iter().zip(q).map(|(x, y)| (f64::from(*x) - f64::from(*y)).powi(2)).sum();
            worst = worst.max(d.sqrt());
        }
    }
    worst
}

#[test]
fn dense_weight_storage_reaches_the_model() {
    // 16-bit dense weights change the demo's dynamic offsets a little: not at all would mean the
    // option was dropped on the way; the bounds are docs/KERNELS.md's (demo z8 walk, measured x 2,
    // checked by tests/dynamics/precision.rs over 90 frames; this shorter walk stays inside them).
    for (storage, bound_um) in
        [(dsnet_weight_storage::F16, 37.0), (dsnet_weight_storage::Bf16, 180.0)]
    {
        let p =
            dsnet_model_params { dense_weights: storage as c_int, ..dsnet_model_default_params() };
        let d = demo_walk_difference(&p) * 1e6;
        eprintln!("{storage:?} dense weights: largest vertex difference {d:.2} um");
        assert!(
            d > 0.0,
            "{storage:?} dense weights changed nothing: the option did not reach the model"
        );
        assert!(d <= bound_um, "{storage:?} dense weights: {d} um > {bound_um} um");
    }
}

#[test]
fn bf16_decoder_compute_reaches_the_model() {
    // bf16 Chebyshev convolutions move the demo's dynamic offsets by at most 200 um per coordinate
    // (tests/kernels/decoder_cheb.rs, measured over a vigorous motion); skinning rotates them, so a
    // vertex moves by at most sqrt(3) x 200 um.
    let p = dsnet_model_params {
        decoder_compute: dsnet_decoder_compute::Bf16 as c_int,
        ..dsnet_model_default_params()
    };
    let d = demo_walk_difference(&p) * 1e6;
    eprintln!("bf16 decoder compute: largest vertex difference {d:.2} um");
    assert!(d > 0.0, "bf16 decoder compute changed nothing: the option did not reach the model");
    assert!(d <= 200.0 * 3f64.sqrt(), "bf16 decoder compute: {d} um");
}
#[test]
fn pose_blend_shape_storage_reaches_the_model() {
    // The demo body stores f32; asking for 16 bits converts at load (dsnet_model_pose_blend_shapes_storage
    // reports it) and moves the walk's vertices by f16/bf16 rounding of the pose blend shapes, within
    // docs/KERNELS.md's demo-walk bounds (measured x 2: f16 3 um, bf16 21 um).
    for (storage, bound_um) in
        [(dsnet_weight_storage::F16, 3.0), (dsnet_weight_storage::Bf16, 21.0)]
    {
        let p = dsnet_model_params {
            pose_blend_shapes: storage as c_int,
            ..dsnet_model_default_params()
        };
        let mut m = null_mut();
        // SAFETY: NULL (the demo body alone), valid params and out-pointer.
        assert_eq!(unsafe { dsnet_model_load_demo(null(), &p, &mut m) }, dsnet_status::Ok);
        // SAFETY: a live model.
        assert_eq!(unsafe { dsnet_model_pose_blend_shapes_storage(m) }, storage);
        free(m);
        let d = demo_walk_difference(&p) * 1e6;
        eprintln!("{storage:?} pose blend shapes: largest vertex difference {d:.2} um");
        assert!(d > 0.0, "{storage:?} pose blend shapes changed nothing");
        assert!(d <= bound_um, "{storage:?} pose blend shapes: {d} um > {bound_um} um");
    }
}

#[test]
fn threads_above_the_maximum_are_refused_before_any_thread_starts() {
    use dsnet::model::{Model, ModelParams, MAX_THREADS};
    assert_eq!(MAX_THREADS, 256, "docs/C_API.md and DSNET_MAX_THREADS state 256");
    // The Rust API: refused at once (starting 100000 threads took seconds before failing).
    for threads in [MAX_THREADS + 1, 1000, 100_000, usize::MAX] {
        let started = std::time::Instant::now();
        let e =
            Model::load(None, None, &ModelParams { threads, ..Default::default() }).unwrap_err();
        let elapsed = started.elapsed();
        assert!(matches!(e, dsnet::Error::InvalidArgument(_)), "{threads}: {e}");
        let m = e.to_string();
        assert!(m.contains(&format!("params.threads is {threads}")) && m.contains("256"), "{m}");
        assert!(elapsed.as_secs_f64() < 1.0, "{threads} threads refused after {elapsed:?}");
    }
    let e = dsnet::runner::NetworkRunner::load(
        concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/keras_small.dsnet.safetensors"),
        &ModelParams { threads: MAX_THREADS + 1, ..Default::default() },
    )
    .unwrap_err();
    assert!(matches!(e, dsnet::Error::InvalidArgument(_)), "{e}");
    // The C API: the same limit, for models and networks.
    for threads in [MAX_THREADS as u32 + 1, 100_000, u32::MAX] {
        let p = dsnet_model_params { threads, ..dsnet_model_default_params() };
        let started = std::time::Instant::now();
        let (s, m) = load_with(&p);
        assert_fails(
            s,
            dsnet_status::InvalidArgument,
            &[&format!("params.threads is {threads}"), "maximum 256", "DSNET_MAX_THREADS"],
        );
        assert!(m.is_null());
        assert!(started.elapsed().as_secs_f64() < 1.0, "{threads}: {:?}", started.elapsed());
        let mut n = null_mut();
        let raw = std::ffi::CString::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/keras_small.dsnet.safetensors"
        ))
        .unwrap();
        // SAFETY: a valid path, params and out-pointer.
        let s = unsafe { dsnet::capi::network::dsnet_network_load(raw.as_ptr(), &p, &mut n) };
        assert_fails(s, dsnet_status::InvalidArgument, &["params.threads", "256"]);
        assert!(n.is_null());
    }
    // The maximum itself is accepted (its workers start and end with the model).
    let p = dsnet_model_params { threads: MAX_THREADS as u32, ..dsnet_model_default_params() };
    let (s, m) = load_with(&p);
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    // SAFETY: a live model.
    assert_eq!(unsafe { dsnet_model_threads(m) }, MAX_THREADS);
    free(m);
}

#[test]
fn dsnet_model_isa_names_the_dsnet_isa_value_in_use() {
    // Every level's dsnet_isa value, its name as dsnet_model_isa() returns it (the enumerator's
    // name without DSNET_ISA_, in lower case) and as DSNET_ISA spells it.
    let levels = [
        (dsnet_isa::Scalar, 1, "scalar", Isa::Scalar),
        (dsnet_isa::Avx2, 2, "avx2", Isa::Avx2),
        (dsnet_isa::Avx512, 3, "avx512", Isa::Avx512),
        (dsnet_isa::Neon, 4, "neon", Isa::Neon),
    ];
    assert_eq!(dsnet_isa::Auto as c_int, 0);
    let header = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/include/dsnet.h"))
        .expect("read include/dsnet.h");
    for (isa, value, name, level) in levels {
        assert_eq!(isa as c_int, value, "{name}");
        assert_eq!(level.name(), name, "DSNET_ISA spells {name} so");
        let enumerator = format!("DSNET_ISA_{} = {value},", name.to_uppercase());
        assert!(header.contains(&enumerator), "include/dsnet.h lacks {enumerator}");
        let p = dsnet_model_params { isa: value, ..dsnet_model_default_params() };
        let (s, m) = load_with(&p);
        if !level.is_available() {
            assert_eq!(s, dsnet_status::Unsupported, "{name}: {}", last_error());
            continue;
        }
        assert_eq!(s, dsnet_status::Ok, "{name}: {}", last_error());
        // SAFETY: a live model; dsnet_model_isa returns a static NUL-terminated string.
        let got = unsafe { CStr::from_ptr(dsnet_model_isa(m)) }.to_str().unwrap().to_owned();
        assert_eq!(got, name, "dsnet_model_isa at DSNET_ISA_{}", name.to_uppercase());
        assert_eq!(params_of(m).isa, value, "dsnet_model_get_params().isa at {name}");
        free(m);
    }
    // The default picks a level and reports it both ways, consistently.
    let (s, m) = load_with(null());
    assert_eq!(s, dsnet_status::Ok);
    // SAFETY: as above.
    let got = unsafe { CStr::from_ptr(dsnet_model_isa(m)) }.to_str().unwrap().to_owned();
    let code = params_of(m).isa;
    assert_eq!(levels.iter().find(|l| l.1 == code).map(|l| l.2), Some(got.as_str()));
    free(m);
}
