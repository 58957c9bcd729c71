//! The C API's model and character functions called from Rust as C would call them: NULL
//! pointers, buffer sizes, struct versions, state left unchanged by failed calls, results equal to
//! the Rust API's.

use crate::capi_support;

use capi_support::{assert_fails, last_error, CharacterHandle, ModelHandle};
use std::ffi::{c_char, CStr, CString};
use std::ptr::{null, null_mut};
use std::sync::Arc;

use dsnet::capi::character::*;
use dsnet::capi::dsnet_status;
use dsnet::capi::model::*;
use dsnet::character::Character;
use dsnet::model::{Model, ModelParams};

const BODY: &str =
    concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/body_small.body.safetensors");

/// The body fixture's path as a C string.
fn body_c() -> CString {
    CString::new(BODY).unwrap()
}

fn load(path: Option<&CStr>) -> ModelHandle {
    let mut m = null_mut();
    // SAFETY: a valid path or NULL, NULL params, a valid out-pointer.
    let s = unsafe { dsnet_model_load(path.map_or(null(), |p| p.as_ptr()), null(), &mut m) };
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    ModelHandle(m)
}

fn character(m: &ModelHandle, betas: &[f32]) -> CharacterHandle {
    let mut c = null_mut();
    // SAFETY: a live model, `betas` with its length, a valid out-pointer.
    let s = unsafe { dsnet_character_new(m.0, betas.as_ptr(), betas.len(), &mut c) };
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    CharacterHandle(c)
}

fn pose(j: usize, scale: f32) -> Vec<f32> {
    (0..3 * j).map(|i| scale * ((i * 7 % 11) as f32 - 5.0) / 5.0).collect()
}

fn step(c: &CharacterHandle, pose: &[f32], transl: &[f32; 3], out: &mut [f32]) -> dsnet_status {
    // SAFETY: a live character and buffers with their lengths.
    unsafe {
        dsnet_character_step(
            c.0,
            pose.as_ptr(),
            pose.len(),
            transl.as_ptr(),
            out.as_mut_ptr(),
            out.len(),
        )
    }
}

fn vertices(c: &CharacterHandle, n: usize) -> Vec<f32> {
    let mut v = vec![0.0; n];
    // SAFETY: a live character and a buffer with its length.
    let s = unsafe { dsnet_character_get_vertices(c.0, v.as_mut_ptr(), v.len()) };
    assert_eq!(s, dsnet_status::Ok);
    v
}

#[test]
fn loads_from_path_memory_and_demo() {
    let demo = load(None);
    // SAFETY (queries below): live handles.
    unsafe {
        assert_eq!(dsnet_model_num_vertices(demo.0), 6890);
        assert_eq!(dsnet_model_num_faces(demo.0), 13776);
        assert_eq!(dsnet_model_num_joints(demo.0), 24);
        assert_eq!(dsnet_model_num_betas(demo.0), 10);
        assert_eq!(
            CStr::from_ptr(dsnet_model_joint_name(demo.0, 23)).to_str().unwrap(),
            "right_hand"
        );
        assert!(dsnet_model_joint_name(demo.0, 24).is_null());
        assert!(dsnet_model_joint_name(null(), 0).is_null());
        // The default level: DSNET_ISA if set, else the best this CPU has.
        let expected = dsnet::kernels::Kernels::select(None).unwrap().isa().name();
        assert_eq!(CStr::from_ptr(dsnet_model_isa(demo.0)).to_str().unwrap(), expected);
    }
    let from_path = load(Some(&body_c()));
    let bytes = std::fs::read(BODY).unwrap();
    let mut m = null_mut();
    // SAFETY: `bytes` with its length, NULL params, a valid out-pointer.
    let s = unsafe { dsnet_model_load_from_memory(bytes.as_ptr(), bytes.len(), null(), &mut m) };
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    let from_memory = ModelHandle(m);
    drop(bytes);
    for h in [&from_path, &from_memory] {
        // SAFETY: live handles.
        unsafe {
            assert_eq!(dsnet_model_num_vertices(h.0), 572);
            assert_eq!(dsnet_model_num_faces(h.0), 1140);
        }
    }
    // Faces and parents equal the Rust model's.
    let rust = Model::load_body(Some(std::path::Path::new(BODY)), &ModelParams::default()).unwrap();
    let mut faces = vec![0u32; 3 * 1140];
    let mut parents = vec![0i32; 24];
    // SAFETY: live handle, buffers with their lengths.
    unsafe {
        assert_eq!(
            dsnet_model_faces(from_memory.0, faces.as_mut_ptr(), faces.len()),
            dsnet_status::Ok
        );
        assert_eq!(
            dsnet_model_joint_parents(from_memory.0, parents.as_mut_ptr(), 24),
            dsnet_status::Ok
        );
    }
    assert_eq!(faces, rust.faces().iter().flatten().copied().collect::<Vec<u32>>());
    assert_eq!(parents, rust.body().parents);
}

#[test]
fn load_errors_leave_the_out_pointer_alone() {
    let sentinel = 0x10 as *mut dsnet_model;
    let mut m = sentinel;
    // SAFETY (all calls): valid strings or NULL, a valid out-pointer.
    unsafe {
        assert_fails(
            dsnet_model_load(c"/no/such.body.safetensors".as_ptr(), null(), &mut m),
            dsnet_status::Io,
            "/no/such.body.safetensors",
        );
        assert_fails(
            dsnet_model_load(c"".as_ptr(), null(), &mut m),
            dsnet_status::InvalidArgument,
            "empty",
        );
        assert_fails(
            dsnet_model_load(null(), null(), null_mut()),
            dsnet_status::NullPointer,
            "out_model",
        );
        let garbage = [0xffu8; 64];
        assert_fails(
            dsnet_model_load_from_memory(garbage.as_ptr(), garbage.len(), null(), &mut m),
            dsnet_status::MalformedFile,
            "header",
        );
        assert_fails(
            dsnet_model_load_from_memory(null(), 0, null(), &mut m),
            dsnet_status::NullPointer,
            "body_bytes",
        );
        // Truncated body file.
        let bytes = std::fs::read(BODY).unwrap();
        assert_fails(
            dsnet_model_load_from_memory(bytes.as_ptr(), bytes.len() - 100, null(), &mut m),
            dsnet_status::MalformedFile,
            "",
        );
    }
    assert_eq!(m, sentinel);
}

#[test]
fn params_are_versioned_by_struct_size() {
    let defaults = dsnet_model_default_params();
    assert_eq!(defaults.struct_size, std::mem::size_of::<dsnet_model_params>());
    assert_eq!(defaults.isa, dsnet_isa::Auto as i32);
    let mut m = null_mut();
    for bad_size in [0, 8] {
        let p = dsnet_model_params { struct_size: bad_size, ..defaults };
        // SAFETY: a valid params struct and out-pointer.
        let s = unsafe { dsnet_model_load(null(), &p, &mut m) };
        assert_fails(s, dsnet_status::InvalidArgument, &format!("struct_size is {bad_size}"));
    }
    let p = dsnet_model_params { isa: 17, ..defaults };
    // SAFETY: as above.
    assert_fails(
        unsafe { dsnet_model_load(null(), &p, &mut m) },
        dsnet_status::InvalidArgument,
        "isa is 17",
    );
    assert!(m.is_null());
    let p = dsnet_model_params { isa: dsnet_isa::Scalar as i32, ..defaults };
    // SAFETY: as above.
    assert_eq!(unsafe { dsnet_model_load(null(), &p, &mut m) }, dsnet_status::Ok);
    // SAFETY: made just above.
    unsafe { dsnet_model_free(m) };
}

#[test]
fn output_buffers_are_checked_and_untouched_on_failure() {
    let m = load(Some(&body_c()));
    let c = character(&m, &[]);
    let mut small = vec![-1.0f32; 3 * 572 - 1];
    let mut faces = vec![7u32; 3 * 1140 - 1];
    // SAFETY (all calls): live handles; buffers with their lengths, or NULL.
    unsafe {
        assert_fails(
            dsnet_model_faces(m.0, faces.as_mut_ptr(), faces.len()),
            dsnet_status::BufferTooSmall,
            "3420 needed",
        );
        assert_fails(
            dsnet_model_faces(m.0, null_mut(), 3420),
            dsnet_status::NullPointer,
            "out_faces",
        );
        assert_fails(
            dsnet_model_faces(null(), faces.as_mut_ptr(), 3420),
            dsnet_status::NullPointer,
            "model",
        );
        let getters: [(
            unsafe extern "C" fn(*const dsnet_character, *mut f32, usize) -> dsnet_status,
            usize,
        ); 6] = [
            (dsnet_character_get_vertices, 1716),
            (dsnet_character_get_joints, 72),
            (dsnet_character_get_rest_joints, 72),
            (dsnet_character_get_rest_offsets, 1716),
            (dsnet_character_get_shaped_template, 1716),
            (dsnet_character_get_skinning_transforms, 384),
        ];
        for (get, needed) in getters {
            assert_fails(
                get(c.0, small.as_mut_ptr(), needed - 1),
                dsnet_status::BufferTooSmall,
                &format!("{needed} needed"),
            );
            assert_fails(get(c.0, null_mut(), needed), dsnet_status::NullPointer, "NULL");
            assert_fails(
                get(null(), small.as_mut_ptr(), needed),
                dsnet_status::NullPointer,
                "character is NULL",
            );
            // A larger buffer is fine; only the needed prefix is written.
            let mut big = vec![-9.0f32; needed + 5];
            assert_eq!(get(c.0, big.as_mut_ptr(), big.len()), dsnet_status::Ok);
            assert_eq!(&big[needed..], &[-9.0; 5]);
        }
        assert_fails(
            dsnet_character_get_normals(c.0, small.as_mut_ptr(), small.len()),
            dsnet_status::BufferTooSmall,
            "1716 needed",
        );
        // Misaligned output.
        let mut raw = vec![0.0f32; 1717];
        let misaligned = raw.as_mut_ptr().cast::<u8>().add(1).cast::<f32>();
        assert_fails(
            dsnet_character_get_vertices(c.0, misaligned, 1716),
            dsnet_status::InvalidArgument,
            "aligned",
        );
    }
    assert!(faces.iter().all(|&f| f == 7));
    assert!(small.iter().all(|&v| v == -1.0));
}

#[test]
fn failed_steps_leave_the_character_unchanged() {
    let m = load(Some(&body_c()));
    let c = character(&m, &[0.5, -0.25]);
    let mut out = vec![0.0f32; 1716];
    assert_eq!(step(&c, &pose(24, 0.3), &[0.1, 0.0, -0.2], &mut out), dsnet_status::Ok);
    let before = vertices(&c, 1716);
    assert_eq!(before, out);
    let mut untouched = vec![-3.0f32; 1716];
    let mut bad = pose(24, 0.1);
    bad[40] = f32::NAN;
    assert_fails(
        step(&c, &bad, &[0.0; 3], &mut untouched),
        dsnet_status::NonFinite,
        "pose: value 40",
    );
    bad[40] = f32::NEG_INFINITY;
    assert_fails(step(&c, &bad, &[0.0; 3], &mut untouched), dsnet_status::NonFinite, "pose");
    assert_fails(
        step(&c, &pose(24, 0.1), &[0.0, f32::NAN, 0.0], &mut untouched),
        dsnet_status::NonFinite,
        "transl",
    );
    assert_fails(
        step(&c, &pose(24, 0.1)[..70], &[0.0; 3], &mut untouched),
        dsnet_status::WrongLength,
        "expected 72 values, got 70",
    );
    assert_fails(
        step(&c, &pose(24, 0.1), &[0.0; 3], &mut untouched[..1715]),
        dsnet_status::BufferTooSmall,
        "1716 needed",
    );
    let p = pose(24, 0.1);
    // SAFETY (all calls): live handles, buffers with their lengths or NULL.
    unsafe {
        assert_fails(
            dsnet_character_step(c.0, p.as_ptr(), 72, null(), untouched.as_mut_ptr(), 1716),
            dsnet_status::NullPointer,
            "transl is NULL",
        );
        assert_fails(
            dsnet_character_step(
                c.0,
                null(),
                72,
                [0.0f32; 3].as_ptr(),
                untouched.as_mut_ptr(),
                1716,
            ),
            dsnet_status::NullPointer,
            "pose is NULL",
        );
        assert_fails(
            dsnet_character_step(
                null_mut(),
                p.as_ptr(),
                72,
                [0.0f32; 3].as_ptr(),
                untouched.as_mut_ptr(),
                1716,
            ),
            dsnet_status::NullPointer,
            "character is NULL",
        );
        // The output overlapping the pose.
        let mut shared = vec![0.0f32; 1716];
        let s = dsnet_character_step(
            c.0,
            shared.as_ptr(),
            72,
            [0.0f32; 3].as_ptr(),
            shared.as_mut_ptr(),
            1716,
        );
        assert_fails(s, dsnet_status::InvalidArgument, "overlap");
        // Betas: too many, non-finite.
        assert_fails(
            dsnet_character_set_betas(c.0, [0.0f32; 11].as_ptr(), 11),
            dsnet_status::WrongLength,
            "10",
        );
        assert_fails(
            dsnet_character_set_betas(c.0, [f32::NAN].as_ptr(), 1),
            dsnet_status::NonFinite,
            "betas",
        );
        assert_fails(
            dsnet_character_set_betas(c.0, null(), 2),
            dsnet_status::NullPointer,
            "betas is NULL",
        );
        assert_eq!(dsnet_character_frame_index(c.0), 1);
    }
    assert!(untouched.iter().all(|&v| v == -3.0), "nothing written by failed calls");
    assert_eq!(vertices(&c, 1716), before, "state unchanged");
    // Same pose again gives the same result: the betas were not changed either.
    assert_eq!(step(&c, &pose(24, 0.3), &[0.1, 0.0, -0.2], &mut out), dsnet_status::Ok);
    assert_eq!(out, before);
}

#[test]
fn results_equal_the_rust_api() {
    let m = load(Some(&body_c()));
    let rust_model = Arc::new(
        Model::load_body(Some(std::path::Path::new(BODY)), &ModelParams::default()).unwrap(),
    );
    let betas = [0.3f32, -0.7, 0.2];
    let c = character(&m, &betas);
    let mut r = Character::new(rust_model, &betas).unwrap();
    for frame in 0..3 {
        let p = pose(24, 0.2 * frame as f32);
        let t = [0.01 * frame as f32, 0.5, 0.0];
        let mut out = vec![0.0f32; 1716];
        assert_eq!(step(&c, &p, &t, &mut out), dsnet_status::Ok);
        assert_eq!(out, r.step(&p, &t).unwrap());
        let get =
            |f: unsafe extern "C" fn(*const dsnet_character, *mut f32, usize) -> dsnet_status,
             n: usize| {
                let mut v = vec![0.0f32; n];
                // SAFETY: a live character and a buffer with its length.
                assert_eq!(unsafe { f(c.0, v.as_mut_ptr(), n) }, dsnet_status::Ok);
                v
            };
        assert_eq!(get(dsnet_character_get_joints, 72), r.joints());
        assert_eq!(get(dsnet_character_get_rest_joints, 72), r.rest_joints());
        assert_eq!(get(dsnet_character_get_rest_offsets, 1716), r.rest_offsets());
        assert_eq!(get(dsnet_character_get_shaped_template, 1716), r.shaped_template());
        assert_eq!(get(dsnet_character_get_skinning_transforms, 384), r.skinning_transforms());
        let mut normals = vec![0.0f32; 1716];
        // SAFETY: a live character and a buffer with its length.
        assert_eq!(
            unsafe { dsnet_character_get_normals(c.0, normals.as_mut_ptr(), 1716) },
            dsnet_status::Ok
        );
        assert_eq!(normals, r.normals());
    }
    // set_betas with fewer values pads with zeros.
    let c2 = character(&m, &[0.3, -0.7, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let c3 = character(&m, &[]);
    // SAFETY: a live character and betas with their length.
    assert_eq!(unsafe { dsnet_character_set_betas(c3.0, betas.as_ptr(), 3) }, dsnet_status::Ok);
    let (mut a, mut b) = (vec![0.0f32; 1716], vec![0.0f32; 1716]);
    assert_eq!(step(&c2, &pose(24, 0.5), &[0.0; 3], &mut a), dsnet_status::Ok);
    assert_eq!(step(&c3, &pose(24, 0.5), &[0.0; 3], &mut b), dsnet_status::Ok);
    assert_eq!(a, b);
}

#[test]
fn characters_outlive_their_model_and_clones_are_independent() {
    let m = load(Some(&body_c()));
    let c = character(&m, &[0.1]);
    drop(m); // dsnet_model_free while the character lives
    let mut first = vec![0.0f32; 1716];
    assert_eq!(step(&c, &pose(24, 0.2), &[0.0; 3], &mut first), dsnet_status::Ok);
    let mut copy = null_mut();
    // SAFETY: a live character, a valid out-pointer.
    assert_eq!(unsafe { dsnet_character_clone(c.0, &mut copy) }, dsnet_status::Ok);
    let copy = CharacterHandle(copy);
    let mut second = vec![0.0f32; 1716];
    assert_eq!(step(&c, &pose(24, -0.4), &[0.0; 3], &mut second), dsnet_status::Ok);
    assert_ne!(first, second);
    assert_eq!(vertices(&copy, 1716), first);
    // SAFETY (all calls): live handles or NULL.
    unsafe {
        assert_eq!(dsnet_character_frame_index(copy.0), 1);
        assert_eq!(dsnet_character_frame_index(c.0), 2);
        assert_eq!(dsnet_character_reset(c.0), dsnet_status::Ok);
        assert_eq!(dsnet_character_frame_index(c.0), 0);
        assert_eq!(vertices(&c, 1716), second, "reset keeps the last outputs");
        assert_fails(
            dsnet_character_clone(null(), &mut null_mut()),
            dsnet_status::NullPointer,
            "character",
        );
        assert_fails(
            dsnet_character_clone(c.0, null_mut()),
            dsnet_status::NullPointer,
            "out_character",
        );
        assert_fails(dsnet_character_reset(null_mut()), dsnet_status::NullPointer, "character");
        dsnet_character_free(null_mut());
        dsnet_model_free(null_mut());
    }
}

#[test]
fn character_new_checks_its_arguments() {
    let m = load(Some(&body_c()));
    let sentinel = 0x20 as *mut dsnet_character;
    let mut out = sentinel;
    // SAFETY (all calls): live handles, buffers with their lengths or NULL, a valid out-pointer.
    unsafe {
        assert_fails(
            dsnet_character_new(null(), null(), 0, &mut out),
            dsnet_status::NullPointer,
            "model is NULL",
        );
        assert_fails(
            dsnet_character_new(m.0, null(), 0, null_mut()),
            dsnet_status::NullPointer,
            "out_character",
        );
        assert_fails(
            dsnet_character_new(m.0, null(), 4, &mut out),
            dsnet_status::NullPointer,
            "betas is NULL",
        );
        assert_fails(
            dsnet_character_new(m.0, [0.0f32; 11].as_ptr(), 11, &mut out),
            dsnet_status::WrongLength,
            "got 11",
        );
        assert_fails(
            dsnet_character_new(m.0, [f32::INFINITY].as_ptr(), 1, &mut out),
            dsnet_status::NonFinite,
            "betas",
        );
    }
    assert_eq!(out, sentinel);
}

#[test]
fn one_model_shared_by_threads() {
    let m = load(Some(&body_c()));
    let address = m.0 as usize; // dsnet_model is Sync: share the pointer
    let expected: Vec<Vec<f32>> = (0..4)
        .map(|t| {
            let c = character(&m, &[0.1 * t as f32]);
            let mut out = vec![0.0f32; 1716];
            assert_eq!(step(&c, &pose(24, 0.1 * t as f32), &[0.0; 3], &mut out), dsnet_status::Ok);
            out
        })
        .collect();
    let threads: Vec<_> = (0..4)
        .map(|t| {
            std::thread::spawn(move || {
                let model = address as *mut dsnet_model;
                let mut c = null_mut();
                let betas = [0.1 * t as f32];
                let p = pose(24, 0.1 * t as f32);
                let mut out = vec![0.0f32; 1716];
                // SAFETY: the model outlives the threads (joined below); the character is this thread's.
                unsafe {
                    assert_eq!(
                        dsnet_character_new(model, betas.as_ptr(), 1, &mut c),
                        dsnet_status::Ok
                    );
                    for _ in 0..10 {
                        let s = dsnet_character_step(
                            c,
                            p.as_ptr(),
                            72,
                            [0.0f32; 3].as_ptr(),
                            out.as_mut_ptr(),
                            1716,
                        );
                        assert_eq!(s, dsnet_status::Ok);
                    }
                    dsnet_character_free(c);
                }
                out
            })
        })
        .collect();
    for (t, h) in threads.into_iter().enumerate() {
        assert_eq!(h.join().unwrap(), expected[t]);
    }
}

/// The paths C passes are bytes: a non-UTF-8 file name works on Unix.
#[cfg(unix)]
#[test]
fn non_utf8_paths_are_accepted() {
    use std::os::unix::ffi::OsStrExt;
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let name = std::ffi::OsStr::from_bytes(b"body-\xff.body.safetensors");
    let path = dir.join(name);
    std::fs::copy(BODY, &path).unwrap();
    let mut bytes = path.as_os_str().as_bytes().to_vec();
    bytes.push(0);
    let mut m = null_mut();
    // SAFETY: a NUL-terminated path, a valid out-pointer.
    let s = unsafe { dsnet_model_load(bytes.as_ptr().cast::<c_char>(), null(), &mut m) };
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    drop(ModelHandle(m));
    std::fs::remove_file(path).unwrap();
}
