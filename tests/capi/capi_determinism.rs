//! Cross-level determinism as docs/C_API.md ("Determinism") states it: under each kernel level
//! this machine has, pinned with `dsnet_model_params.isa`, the golden sequence (the demo walk of a
//! character with dynamics, a save/restore, and a batch on 1 and 2 threads) gives the same bits in
//! two separate processes, also when the second runs with another `DSNET_ISA` in its environment
//! (the pin wins); and different levels give different bits (the pin reaches the kernels).
//!
//! The test re-runs its own binary as the child (as tests/kernels/kernels_isa.rs does): the child computes
//! the sequence's hash at the level `DSNET_DETERMINISM_CHILD` names and prints it.

use crate::capi_support;

use capi_support::{last_error, BatchCall, BatchHandle, CharacterHandle, ModelHandle};
use std::ffi::{c_int, CStr};
use std::process::Command;
use std::ptr::null_mut;

use dsnet::capi::batch::*;
use dsnet::capi::character::*;
use dsnet::capi::dsnet_status;
use dsnet::capi::model::*;
use dsnet::kernels::Isa;

const TEST_FN: &str = "pinned_levels_are_bit_identical_across_processes";

/// The harness name of [`TEST_FN`] (`capi_determinism::...` in the grouped binary).
fn test_name() -> String {
    match module_path!().split_once("::") {
        Some((_, module)) => format!("{module}::{TEST_FN}"),
        None => TEST_FN.to_string(),
    }
}

/// FNV-1a over the bits of floats and bytes.
struct Hash(u64);

impl Hash {
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 = (self.0 ^ u64::from(x)).wrapping_mul(0x100_0000_01b3);
        }
    }
    fn floats(&mut self, v: &[f32]) {
        for x in v {
            self.bytes(&x.to_bits().to_le_bytes());
        }
    }
}

/// The demo model with the demo dynamics at `isa`, on `threads` batch threads.
fn model(isa: dsnet_isa, threads: u32) -> ModelHandle {
    let p = dsnet_model_params { isa: isa as c_int, threads, ..dsnet_model_default_params() };
    let mut m = null_mut();
    // SAFETY: a static name, valid params and out-pointer.
    let s = unsafe { dsnet_model_load_demo(c"demo".as_ptr(), &p, &mut m) };
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    ModelHandle(m)
}

fn pose(j: usize, t: usize) -> Vec<f32> {
    let phase = std::f32::consts::TAU * (t % 60) as f32 / 60.0;
    (0..3 * j)
        .map(|i| {
            let a = if i < 3 { 0.08 } else { 0.15 + 0.25 * ((i % 7) as f32 / 6.0) };
            a * (phase + 0.9 * i as f32).sin() + 0.05 * (2.0 * phase + 0.4 * i as f32).cos()
        })
        .collect()
}

fn new_character(m: &ModelHandle, beta: f32) -> CharacterHandle {
    let betas = [beta, -0.2, 0.1];
    let mut c = null_mut();
    // SAFETY: a live model, betas with their length, a valid out-pointer.
    let s = unsafe { dsnet_character_new(m.0, betas.as_ptr(), betas.len(), &mut c) };
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    CharacterHandle(c)
}

/// The batch part: 4 characters, 12 frames, on `threads` threads; the hash of every frame's
/// vertices.
fn batch_hash(isa: dsnet_isa, threads: u32) -> u64 {
    let m = model(isa, threads);
    // SAFETY: a live model.
    let (j, v) = unsafe { (dsnet_model_num_joints(m.0), dsnet_model_num_vertices(m.0)) };
    let n = 4;
    let chars: Vec<_> = (0..n).map(|i| new_character(&m, 0.1 * i as f32)).collect();
    let handles: Vec<_> = chars.iter().map(|c| c.0).collect();
    let mut b = null_mut();
    // SAFETY: a live model and a valid out-pointer.
    assert_eq!(unsafe { dsnet_batch_new(m.0, n, &mut b) }, dsnet_status::Ok);
    let batch = BatchHandle(b);
    let mut h = Hash(0xcbf2_9ce4_8422_2325);
    let mut statuses = vec![dsnet_status::Panic; n];
    let mut out = vec![0.0f32; n * 3 * v];
    for t in 0..12 {
        let poses: Vec<f32> = (0..n).flat_map(|i| pose(j, t + 7 * i)).collect();
        let transls: Vec<f32> = (0..n).flat_map(|i| [0.0, 0.01 * i as f32, 0.0]).collect();
        let call = BatchCall {
            vertices: out.as_mut_ptr(),
            vertices_len: out.len(),
            ..BatchCall::new(batch.0, &handles, &poses, &transls, &mut statuses)
        };
        // SAFETY: live handles, each once; every buffer with its length, none overlapping.
        let s = unsafe { call.call() };
        assert_eq!(s, dsnet_status::Ok, "{}", last_error());
        h.floats(&out);
    }
    h.0
}

/// The golden sequence at `isa`: 90 frames of the demo walk (vertices, dynamic offsets,
/// skinning transforms, joints), normals, the state blob, 30 frames after a restore of frame
/// 45's state, and the batch on 1 and 2 threads (which must agree bit for bit).
fn sequence_hash(isa: dsnet_isa) -> u64 {
    let m = model(isa, 0);
    // SAFETY: a live model.
    let (j, v) = unsafe { (dsnet_model_num_joints(m.0), dsnet_model_num_vertices(m.0)) };
    let c = new_character(&m, 0.5);
    let mut h = Hash(0xcbf2_9ce4_8422_2325);
    let mut verts = vec![0.0f32; 3 * v];
    let mut offsets = vec![0.0f32; 3 * v];
    let mut transforms = vec![0.0f32; 16 * j];
    let mut joints = vec![0.0f32; 3 * j];
    // SAFETY: a live character.
    let size = unsafe { dsnet_character_state_size(c.0) };
    let mut saved = vec![0u8; size];
    let mut written = 0;
    let step = |t: usize, verts: &mut [f32]| {
        let p = pose(j, t);
        let transl = [0.01 * t as f32, 0.0, 0.02];
        // SAFETY: a live character; pose, translation and output with their lengths.
        let s = unsafe {
            dsnet_character_step(
                c.0,
                p.as_ptr(),
                p.len(),
                transl.as_ptr(),
                verts.as_mut_ptr(),
                verts.len(),
            )
        };
        assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    };
    for t in 0..90 {
        step(t, &mut verts);
        // SAFETY (the getters): a live character, buffers with their lengths.
        unsafe {
            assert_eq!(
                dsnet_character_get_dynamic_offsets(c.0, offsets.as_mut_ptr(), offsets.len()),
                dsnet_status::Ok
            );
            assert_eq!(
                dsnet_character_get_skinning_transforms(
                    c.0,
                    transforms.as_mut_ptr(),
                    transforms.len()
                ),
                dsnet_status::Ok
            );
            assert_eq!(
                dsnet_character_get_joints(c.0, joints.as_mut_ptr(), joints.len()),
                dsnet_status::Ok
            );
        }
        h.floats(&verts);
        h.floats(&offsets);
        h.floats(&transforms);
        h.floats(&joints);
        if t == 45 {
            // SAFETY: a live character, the blob buffer with its length.
            let s =
                unsafe { dsnet_character_save_state(c.0, saved.as_mut_ptr(), size, &mut written) };
            assert_eq!(s, dsnet_status::Ok, "{}", last_error());
        }
    }
    // SAFETY: a live character, a buffer with its length.
    assert_eq!(
        unsafe { dsnet_character_get_normals(c.0, offsets.as_mut_ptr(), offsets.len()) },
        dsnet_status::Ok
    );
    h.floats(&offsets);
    h.bytes(&saved[..written]);
    // Rewind to frame 46 and replay 30 frames: they continue bit for bit (checked against the
    // first pass below) and are part of the hash.
    let mut first_pass = Vec::new();
    {
        let replay = new_character(&m, 0.5);
        // SAFETY: a live character and the blob with its length.
        assert_eq!(
            unsafe { dsnet_character_restore_state(replay.0, saved.as_ptr(), written) },
            dsnet_status::Ok
        );
        let mut again = vec![0.0f32; 3 * v];
        for t in 46..76 {
            let p = pose(j, t);
            let transl = [0.01 * t as f32, 0.0, 0.02];
            // SAFETY: as `step`, on the restored character.
            let s = unsafe {
                dsnet_character_step(
                    replay.0,
                    p.as_ptr(),
                    p.len(),
                    transl.as_ptr(),
                    again.as_mut_ptr(),
                    again.len(),
                )
            };
            assert_eq!(s, dsnet_status::Ok);
            first_pass.extend_from_slice(&again);
        }
    }
    let c2 = new_character(&m, 0.5);
    let mut original = Vec::new();
    for t in 0..76 {
        let p = pose(j, t);
        let transl = [0.01 * t as f32, 0.0, 0.02];
        // SAFETY: as `step`, on the second character.
        let s = unsafe {
            dsnet_character_step(
                c2.0,
                p.as_ptr(),
                p.len(),
                transl.as_ptr(),
                verts.as_mut_ptr(),
                verts.len(),
            )
        };
        assert_eq!(s, dsnet_status::Ok);
        if t >= 46 {
            original.extend_from_slice(&verts);
        }
    }
    assert!(
        first_pass.iter().zip(&original).all(|(a, b)| a.to_bits() == b.to_bits()),
        "a restored character does not continue bit for bit"
    );
    h.floats(&first_pass);
    let (one, two) = (batch_hash(isa, 1), batch_hash(isa, 2));
    assert_eq!(one, two, "batch steps differ between 1 and 2 threads");
    h.bytes(&one.to_le_bytes());
    h.0
}

/// The `dsnet_isa` of a level.
fn c_isa(level: Isa) -> dsnet_isa {
    match level {
        Isa::Scalar => dsnet_isa::Scalar,
        Isa::Avx2 => dsnet_isa::Avx2,
        Isa::Avx512 => dsnet_isa::Avx512,
        Isa::Neon => dsnet_isa::Neon,
    }
}

#[test]
fn pinned_levels_are_bit_identical_across_processes() {
    if let Ok(name) = std::env::var("DSNET_DETERMINISM_CHILD") {
        let level = Isa::from_name(&name).unwrap();
        let m = model(c_isa(level), 0);
        // SAFETY: a live model; dsnet_model_isa returns a static NUL-terminated string.
        let running = unsafe { CStr::from_ptr(dsnet_model_isa(m.0)) }.to_str().unwrap().to_owned();
        assert_eq!(running, name, "the pinned level is the one running");
        println!("HASH {name} {:016x}", sequence_hash(c_isa(level)));
        return;
    }
    let exe = std::env::current_exe().unwrap();
    let test = test_name();
    let probe = Command::new(&exe).args(["--exact", &test, "--list"]).output();
    let listed = probe
        .as_ref()
        .is_ok_and(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).contains(&test));
    // Natively re-running must work; only under user-mode emulation may it not (then say so).
    assert!(listed || !cfg!(target_arch = "x86_64"), "cannot re-run the test binary: {probe:?}");
    if !listed {
        eprintln!("capi_determinism: cannot re-run the test binary ({probe:?}): skipped");
        return;
    }
    let run = |level: Isa, environment: Option<&str>| -> String {
        let mut c = Command::new(&exe);
        c.args(["--exact", &test, "--nocapture", "--test-threads=1"]);
        c.env("DSNET_DETERMINISM_CHILD", level.name());
        match environment {
            Some(value) => c.env("DSNET_ISA", value),
            None => c.env_remove("DSNET_ISA"),
        };
        let out = c.output().expect("re-running the test binary");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{}: child failed:\n{stdout}\n{}",
            level.name(),
            String::from_utf8_lossy(&out.stderr)
        );
        let line = stdout
            .lines()
            .find_map(|l| l.split_once("HASH ").map(|(_, h)| h))
            .expect("the child hash");
        let (name, hash) = line.split_once(' ').unwrap();
        assert_eq!(name, level.name());
        hash.to_owned()
    };
    let levels: Vec<Isa> = Isa::ALL.into_iter().filter(|l| l.is_available()).collect();
    assert!(levels.contains(&Isa::Scalar));
    let mut hashes = Vec::new();
    for &level in &levels {
        // The second process has another level in its environment: the pinned one must win.
        let other = if level == Isa::Scalar { Isa::best() } else { Isa::Scalar };
        let (first, second) = (run(level, None), run(level, Some(other.name())));
        eprintln!("{}: {first} {second}", level.name());
        assert_eq!(first, second, "{}: two processes differ", level.name());
        hashes.push((level, first));
    }
    for (i, (a, ha)) in hashes.iter().enumerate() {
        for (b, hb) in &hashes[i + 1..] {
            assert_ne!(
                ha,
                hb,
                "{} and {} agree bit for bit: the pin did not reach the kernels",
                a.name(),
                b.name()
            );
        }
    }
    eprintln!(
        "capi_determinism: levels checked: {:?}",
        levels.iter().map(|l| l.name()).collect::<Vec<_>>()
    );
}
