//! The C API's dynamics surface called from Rust as C would call it: a model with dynamics streamed
//! through dsnet_character_step against the research code's reference (research_small), state save
//! and restore, the stage calls, and the network handle against Keras (keras_small).
//!
//! Tolerances: 1e-5 m on vertices and 1e-5 on latents and network outputs (the bounds for
//! an f32 runtime against float64 / float32 references).

use crate::capi_support;
use crate::dyn_support;

use capi_support::{
    assert_fails, last_error, CharacterHandle as Ch, ModelHandle as Model, NetworkHandle as Net,
};
use dyn_support::Fixture as Cases;
use std::ffi::CString;
use std::ptr::{null, null_mut};

use dsnet::capi::character::*;
use dsnet::capi::dsnet_status;
use dsnet::capi::model::*;
use dsnet::capi::network::*;

const TOLERANCE: f64 = 1e-5;

fn fixture(name: &str) -> String {
    format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn c_path(name: &str) -> CString {
    capi_support::fixture_c_path(name)
}

#[track_caller]
fn ok(status: dsnet_status) {
    assert_eq!(status, dsnet_status::Ok, "{}", last_error());
}

fn max_diff(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).abs()).fold(0.0, f64::max)
}

fn research_model() -> Model {
    let (body, dynamics) =
        (c_path("research_small.body.safetensors"), c_path("research_small.dsnet.safetensors"));
    let mut m = null_mut();
    // SAFETY: valid paths, NULL params, a valid out-pointer.
    ok(unsafe { dsnet_model_load_with_dynamics(body.as_ptr(), dynamics.as_ptr(), null(), &mut m) });
    Model(m)
}

fn new_character(m: &Model, betas: &[f32]) -> Ch {
    let mut c = null_mut();
    // SAFETY: a live model, betas with their length, a valid out-pointer.
    ok(unsafe { dsnet_character_new(m.0, betas.as_ptr(), betas.len(), &mut c) });
    Ch(c)
}

/// The research sequence: betas, poses [40, 72], transl [40, 3].
struct Sequence {
    betas: Vec<f32>,
    poses: Vec<f32>,
    transl: Vec<f32>,
}
impl Sequence {
    fn load(cases: &Cases) -> Sequence {
        Sequence {
            betas: cases.f32_with_shape("betas").0,
            poses: cases.f32_with_shape("poses").0,
            transl: cases.f32_with_shape("transl").0,
        }
    }
    fn step(&self, c: &Ch, frame: usize, out: &mut [f32]) -> dsnet_status {
        let pose = &self.poses[72 * frame..72 * frame + 72];
        let transl = &self.transl[3 * frame..3 * frame + 3];
        // SAFETY: a live character and buffers with their lengths.
        unsafe {
            dsnet_character_step(
                c.0,
                pose.as_ptr(),
                72,
                transl.as_ptr(),
                out.as_mut_ptr(),
                out.len(),
            )
        }
    }
}

fn get(
    c: &Ch,
    f: unsafe extern "C" fn(*const dsnet_character, *mut f32, usize) -> dsnet_status,
    n: usize,
) -> Vec<f32> {
    let mut v = vec![0.0f32; n];
    // SAFETY: a live character and a buffer with its length.
    ok(unsafe { f(c.0, v.as_mut_ptr(), n) });
    v
}

#[test]
fn model_queries_with_and_without_dynamics() {
    let m = research_model();
    // SAFETY: live handles or NULL.
    unsafe {
        assert_eq!(dsnet_model_has_dynamics(m.0), 1);
        assert_eq!(dsnet_model_feature_width(m.0), 204);
        assert_eq!(dsnet_model_latent_width(m.0), 8);
        assert_eq!(dsnet_model_frame_rate(m.0), 60.0);
        assert_eq!(dsnet_model_has_dynamics(null()), 0);
        assert_eq!(dsnet_model_feature_width(null()), 0);
        let mut plain = null_mut();
        ok(dsnet_model_load(null(), null(), &mut plain));
        let plain = Model(plain);
        assert_eq!(dsnet_model_has_dynamics(plain.0), 0);
        assert_eq!((dsnet_model_feature_width(plain.0), dsnet_model_latent_width(plain.0)), (0, 0));
        assert_eq!(dsnet_model_frame_rate(plain.0), 0.0);
    }
}

#[test]
fn streaming_matches_the_research_reference() {
    let cases = Cases::open("research_small.cases.safetensors");
    let seq = Sequence::load(&cases);
    let (vertices, _) = cases.f32_with_shape("vertices");
    let (offsets, _) = cases.f32_with_shape("offsets");
    let (latents, _) = cases.f32_with_shape("latents");
    let (features, _) = cases.f32_with_shape("features");
    let m = research_model();
    let c = new_character(&m, &seq.betas);
    let v3 = 572 * 3;
    let (mut worst_v, mut worst_o, mut worst_z) = (0.0f64, 0.0f64, 0.0f64);
    let mut out = vec![0.0f32; v3];
    for frame in 0..40 {
        ok(seq.step(&c, frame, &mut out));
        let dynamic = get(&c, dsnet_character_get_dynamic_offsets, v3);
        if frame < 2 {
            // Research start-up: frames 0 and 1 only fill the history, no dynamic offsets.
            assert!(dynamic.iter().all(|&x| x == 0.0), "frame {frame}");
            let mut f = vec![0.0f32; 204];
            // SAFETY: a live character and a buffer with its length.
            let s = unsafe { dsnet_character_features(c.0, f.as_mut_ptr(), 204) };
            assert_eq!(
                s,
                dsnet_status::InvalidArgument,
                "features during start-up: {}",
                last_error()
            );
            continue;
        }
        let i = frame - 2;
        worst_v = worst_v.max(max_diff(&out, &vertices[i * v3..(i + 1) * v3]));
        worst_o = worst_o.max(max_diff(&dynamic, &offsets[i * v3..(i + 1) * v3]));
        worst_z = worst_z
            .max(max_diff(&get(&c, dsnet_character_get_latent, 8), &latents[i * 8..(i + 1) * 8]));
        // The stage call gives this frame's features (research float32 rounding: relative bound).
        let f = get_features(&c);
        let reference = &features[i * 204..(i + 1) * 204];
        let scale = reference.iter().fold(1.0f32, |a, &x| a.max(x.abs())) as f64;
        assert!(max_diff(&f, reference) <= 1e-4 * scale, "frame {frame} features");
    }
    println!("research_small via C API: vertices {worst_v:.2e} m, offsets {worst_o:.2e} m, latents {worst_z:.2e}");
    assert!(worst_v <= TOLERANCE, "{worst_v}");
    assert!(worst_o <= TOLERANCE, "{worst_o}");
    assert!(worst_z <= TOLERANCE, "{worst_z}");
    // rest offsets = pose correctives + dynamic offsets.
    let rest = get(&c, dsnet_character_get_rest_offsets, v3);
    let dynamic = get(&c, dsnet_character_get_dynamic_offsets, v3);
    assert!(max_diff(&rest, &dynamic) > 0.0);
}

fn get_features(c: &Ch) -> Vec<f32> {
    let mut f = vec![0.0f32; 204];
    // SAFETY: a live character and a buffer with its length.
    ok(unsafe { dsnet_character_features(c.0, f.as_mut_ptr(), 204) });
    f
}

#[test]
fn saved_state_continues_bit_identically() {
    let cases = Cases::open("research_small.cases.safetensors");
    let seq = Sequence::load(&cases);
    let m = research_model();
    let a = new_character(&m, &seq.betas);
    let mut out = vec![0.0f32; 1716];
    for frame in 0..17 {
        ok(seq.step(&a, frame, &mut out));
    }
    // SAFETY (all calls): live handles, buffers with their lengths.
    let size = unsafe { dsnet_character_state_size(a.0) };
    assert!(size > 56);
    assert_eq!(unsafe { dsnet_character_state_size(null()) }, 0);
    let mut blob = vec![0u8; size + 10];
    let mut written = 0usize;
    unsafe {
        assert_fails(
            dsnet_character_save_state(a.0, blob.as_mut_ptr(), size - 1, &mut written),
            dsnet_status::BufferTooSmall,
            &format!("{size} needed"),
        );
        assert_eq!(written, 0);
        ok(dsnet_character_save_state(a.0, blob.as_mut_ptr(), blob.len(), &mut written));
        ok(dsnet_character_save_state(a.0, blob.as_mut_ptr(), blob.len(), null_mut()));
    }
    assert_eq!(written, size);
    let blob = &blob[..size];
    let b = new_character(&m, &[]);
    // SAFETY: live handles, the blob with its length.
    ok(unsafe { dsnet_character_restore_state(b.0, blob.as_ptr(), blob.len()) });
    assert_eq!(
        get(&b, dsnet_character_get_vertices, 1716),
        get(&a, dsnet_character_get_vertices, 1716)
    );
    // SAFETY: live handles.
    unsafe { assert_eq!(dsnet_character_frame_index(b.0), 17) };
    let (mut va, mut vb) = (vec![0.0f32; 1716], vec![0.0f32; 1716]);
    for frame in 17..40 {
        ok(seq.step(&a, frame, &mut va));
        ok(seq.step(&b, frame, &mut vb));
        assert_eq!(va, vb, "frame {frame}: bit-identical after restore");
    }
    // Rewind: restoring into the original character replays the same frames.
    // SAFETY: as above.
    ok(unsafe { dsnet_character_restore_state(a.0, blob.as_ptr(), blob.len()) });
    ok(seq.step(&a, 17, &mut va));
    ok(seq.step(&b, 17, &mut vb)); // b is at frame 40 now: different input history
    let c = new_character(&m, &[]);
    // SAFETY: as above.
    ok(unsafe { dsnet_character_restore_state(c.0, blob.as_ptr(), blob.len()) });
    let mut vc = vec![0.0f32; 1716];
    ok(seq.step(&c, 17, &mut vc));
    assert_eq!(va, vc);
}

#[test]
fn bad_blobs_are_refused_and_change_nothing() {
    let cases = Cases::open("research_small.cases.safetensors");
    let seq = Sequence::load(&cases);
    let m = research_model();
    let a = new_character(&m, &seq.betas);
    let mut out = vec![0.0f32; 1716];
    for frame in 0..5 {
        ok(seq.step(&a, frame, &mut out));
    }
    // SAFETY (all calls): live handles, buffers with their lengths or NULL.
    let size = unsafe { dsnet_character_state_size(a.0) };
    let mut blob = vec![0u8; size];
    ok(unsafe { dsnet_character_save_state(a.0, blob.as_mut_ptr(), size, null_mut()) });
    let target = new_character(&m, &[0.5]);
    let before = get(&target, dsnet_character_get_vertices, 1716);
    unsafe {
        assert_fails(
            dsnet_character_restore_state(target.0, blob.as_ptr(), size - 1),
            dsnet_status::MalformedFile,
            "state blob",
        );
        let mut flipped = blob.clone();
        flipped[size / 2] ^= 0x40;
        assert_fails(
            dsnet_character_restore_state(target.0, flipped.as_ptr(), size),
            dsnet_status::MalformedFile,
            "checksum",
        );
        assert_fails(
            dsnet_character_restore_state(target.0, null(), 10),
            dsnet_status::NullPointer,
            "blob is NULL",
        );
        assert_fails(
            dsnet_character_restore_state(null_mut(), blob.as_ptr(), size),
            dsnet_status::NullPointer,
            "character",
        );
        // A blob of another model (the same body without dynamics).
        let body = c_path("research_small.body.safetensors");
        let mut plain = null_mut();
        ok(dsnet_model_load(body.as_ptr(), null(), &mut plain));
        let plain = Model(plain);
        let other = new_character(&plain, &[]);
        let mut other_blob = vec![0u8; dsnet_character_state_size(other.0)];
        ok(dsnet_character_save_state(
            other.0,
            other_blob.as_mut_ptr(),
            other_blob.len(),
            null_mut(),
        ));
        assert_fails(
            dsnet_character_restore_state(target.0, other_blob.as_ptr(), other_blob.len()),
            dsnet_status::Mismatch,
            "",
        );
        assert_eq!(dsnet_character_frame_index(target.0), 0);
    }
    assert_eq!(get(&target, dsnet_character_get_vertices, 1716), before);
}

#[test]
fn stage_calls_reproduce_a_step() {
    let cases = Cases::open("research_small.cases.safetensors");
    let seq = Sequence::load(&cases);
    let m = research_model();
    let streamed = new_character(&m, &seq.betas);
    let staged = new_character(&m, &seq.betas);
    let mut out = vec![0.0f32; 1716];
    for frame in 0..3 {
        ok(seq.step(&streamed, frame, &mut out));
    }
    for frame in 0..2 {
        ok(seq.step(&staged, frame, &mut out));
    }
    // Frame 2 by hand on a copy that has seen frames 0..2: features, network, decoder, body.
    let mut copy = null_mut();
    // SAFETY: a live character, a valid out-pointer.
    ok(unsafe { dsnet_character_clone(streamed.0, &mut copy) });
    let copy = Ch(copy);
    let features = get_features(&copy);
    let mut latent = vec![0.0f32; 8];
    let mut offsets = vec![0.0f32; 1716];
    let mut vertices = vec![0.0f32; 1716];
    let pose = &seq.poses[2 * 72..3 * 72];
    let transl = &seq.transl[6..9];
    // SAFETY (all calls): live handles, buffers with their lengths.
    unsafe {
        // The staged character's network has not run yet: run it on frame 2's features.
        ok(dsnet_character_network_step(staged.0, features.as_ptr(), 204, latent.as_mut_ptr(), 8));
        assert_eq!(latent, get(&streamed, dsnet_character_get_latent, 8));
        ok(dsnet_character_decode(staged.0, latent.as_ptr(), 8, offsets.as_mut_ptr(), 1716));
        assert_eq!(offsets, get(&streamed, dsnet_character_get_dynamic_offsets, 1716));
        ok(dsnet_character_pose_with_offsets(
            staged.0,
            pose.as_ptr(),
            72,
            transl.as_ptr(),
            offsets.as_ptr(),
            1716,
            vertices.as_mut_ptr(),
            1716,
        ));
        assert_eq!(vertices, get(&streamed, dsnet_character_get_vertices, 1716));
        // Bad stage inputs.
        assert_fails(
            dsnet_character_network_step(staged.0, features.as_ptr(), 203, latent.as_mut_ptr(), 8),
            dsnet_status::WrongLength,
            "204",
        );
        assert_fails(
            dsnet_character_network_step(staged.0, features.as_ptr(), 204, latent.as_mut_ptr(), 7),
            dsnet_status::BufferTooSmall,
            "8 needed",
        );
        assert_fails(
            dsnet_character_decode(staged.0, latent.as_ptr(), 8, offsets.as_mut_ptr(), 100),
            dsnet_status::BufferTooSmall,
            "1716 needed",
        );
        assert_fails(
            dsnet_character_pose_with_offsets(
                staged.0,
                pose.as_ptr(),
                72,
                transl.as_ptr(),
                offsets.as_ptr(),
                1715,
                null_mut(),
                0,
            ),
            dsnet_status::WrongLength,
            "offsets",
        );
        // Without dynamics the network stages fail; the body stage works.
        let mut plain = null_mut();
        ok(dsnet_model_load(
            c_path("research_small.body.safetensors").as_ptr(),
            null(),
            &mut plain,
        ));
        let plain = Model(plain);
        let p = new_character(&plain, &seq.betas);
        assert_fails(
            dsnet_character_features(p.0, latent.as_mut_ptr(), 8),
            dsnet_status::InvalidArgument,
            "no dynamics",
        );
        ok(dsnet_character_pose_with_offsets(
            p.0,
            pose.as_ptr(),
            72,
            transl.as_ptr(),
            offsets.as_ptr(),
            1716,
            null_mut(),
            0,
        ));
        assert_eq!(get(&p, dsnet_character_get_vertices, 1716), vertices);
    }
}

#[test]
fn dynamics_for_another_body_or_raw_input_is_refused() {
    let sentinel = 0x30 as *mut dsnet_model;
    let mut m = sentinel;
    // SAFETY (all calls): valid paths or NULL, a valid out-pointer.
    unsafe {
        // A body with the same vertex count and mesh but another rest shape.
        let mut body = dsnet::body::BodyModel::from_bytes(
            &std::fs::read(fixture("research_small.body.safetensors")).unwrap(),
        )
        .unwrap();
        body.template[7] += 1e-3;
        let bytes = body.to_bytes();
        let dynamics = std::fs::read(fixture("research_small.dsnet.safetensors")).unwrap();
        let s = dsnet_model_load_with_dynamics_from_memory(
            bytes.as_ptr(),
            bytes.len(),
            dynamics.as_ptr(),
            dynamics.len(),
            null(),
            &mut m,
        );
        assert_fails(s, dsnet_status::Mismatch, "rest shape");
        // The demo body has another vertex count.
        let s = dsnet_model_load_with_dynamics(
            null(),
            c_path("research_small.dsnet.safetensors").as_ptr(),
            null(),
            &mut m,
        );
        assert_fails(s, dsnet_status::Mismatch, "572");
        // A raw-input file cannot drive characters.
        let s = dsnet_model_load_with_dynamics(
            c_path("research_small.body.safetensors").as_ptr(),
            c_path("keras_small.dsnet.safetensors").as_ptr(),
            null(),
            &mut m,
        );
        assert_fails(s, dsnet_status::Mismatch, "raw");
        let s = dsnet_model_load_with_dynamics(
            null(),
            c"/no/such.dsnet.safetensors".as_ptr(),
            null(),
            &mut m,
        );
        assert_fails(s, dsnet_status::Io, "/no/such.dsnet.safetensors");
        let garbage = [1u8; 40];
        let s = dsnet_model_load_with_dynamics_from_memory(
            null(),
            0,
            garbage.as_ptr(),
            40,
            null(),
            &mut m,
        );
        assert_fails(s, dsnet_status::MalformedFile, "");
        let s = dsnet_model_load_with_dynamics_from_memory(null(), 5, null(), 0, null(), &mut m);
        assert_fails(s, dsnet_status::NullPointer, "body_bytes");
    }
    assert_eq!(m, sentinel);
}

#[test]
fn loading_from_memory_equals_loading_from_files() {
    let body = std::fs::read(fixture("research_small.body.safetensors")).unwrap();
    let dynamics = std::fs::read(fixture("research_small.dsnet.safetensors")).unwrap();
    let mut m = null_mut();
    // SAFETY: buffers with their lengths, a valid out-pointer.
    ok(unsafe {
        dsnet_model_load_with_dynamics_from_memory(
            body.as_ptr(),
            body.len(),
            dynamics.as_ptr(),
            dynamics.len(),
            null(),
            &mut m,
        )
    });
    let from_memory = Model(m);
    let from_files = research_model();
    let cases = Cases::open("research_small.cases.safetensors");
    let seq = Sequence::load(&cases);
    let (a, b) = (new_character(&from_memory, &seq.betas), new_character(&from_files, &seq.betas));
    let (mut va, mut vb) = (vec![0.0f32; 1716], vec![0.0f32; 1716]);
    for frame in 0..6 {
        ok(seq.step(&a, frame, &mut va));
        ok(seq.step(&b, frame, &mut vb));
        assert_eq!(va, vb);
    }
    // Same model identity: blobs travel between the two.
    // SAFETY: live handles, buffers with their lengths.
    unsafe {
        let mut blob = vec![0u8; dsnet_character_state_size(a.0)];
        ok(dsnet_character_save_state(a.0, blob.as_mut_ptr(), blob.len(), null_mut()));
        ok(dsnet_character_restore_state(b.0, blob.as_ptr(), blob.len()));
    }
}

fn keras_network() -> Net {
    let mut n = null_mut();
    // SAFETY: a valid path, NULL params, a valid out-pointer.
    ok(unsafe {
        dsnet_network_load(c_path("keras_small.dsnet.safetensors").as_ptr(), null(), &mut n)
    });
    Net(n)
}

#[test]
fn network_handle_matches_keras() {
    let cases = Cases::open("keras_small.cases.safetensors");
    let (inputs, shape) = cases.f32_with_shape("inputs");
    let (outputs, _) = cases.f32_with_shape("outputs");
    let (seqs, frames, wi) = (shape[0], shape[1], shape[2]);
    let net = keras_network();
    // SAFETY (all calls): live handles, buffers with their lengths.
    unsafe {
        assert_eq!(
            (dsnet_network_input_width(net.0), dsnet_network_output_width(net.0)),
            (82, 100)
        );
        assert_eq!(dsnet_network_is_raw(net.0), 1);
        assert_eq!(dsnet_network_input_width(null()), 0);
    }
    let wo = 100;
    let mut worst = 0.0f64;
    for s in 0..seqs {
        let xs = &inputs[s * frames * wi..(s + 1) * frames * wi];
        let expected = &outputs[s * frames * wo..(s + 1) * frames * wo];
        let mut ys = vec![0.0f32; frames * wo];
        // SAFETY: as above.
        unsafe {
            ok(dsnet_network_reset(net.0));
            ok(dsnet_network_run(net.0, xs.as_ptr(), xs.len(), frames, ys.as_mut_ptr(), ys.len()));
        }
        worst = worst.max(max_diff(&ys, expected));
        // Frame by frame gives the same numbers.
        let mut y = vec![0.0f32; wo];
        // SAFETY: as above.
        unsafe { ok(dsnet_network_reset(net.0)) };
        for f in 0..frames {
            // SAFETY: as above.
            ok(unsafe { dsnet_network_step(net.0, xs[f * wi..].as_ptr(), wi, y.as_mut_ptr(), wo) });
            assert_eq!(&y[..], &ys[f * wo..(f + 1) * wo]);
        }
    }
    println!("keras_small via dsnet_network: max output error {worst:.2e}");
    assert!(worst <= TOLERANCE, "{worst}");
}

#[test]
fn network_bad_input_changes_nothing() {
    let cases = Cases::open("keras_small.cases.safetensors");
    let (inputs, _) = cases.f32_with_shape("inputs");
    let net = keras_network();
    let mut y = vec![0.0f32; 100];
    let mut y2 = vec![0.0f32; 100];
    // SAFETY (all calls): live handles, buffers with their lengths or NULL.
    unsafe {
        ok(dsnet_network_step(net.0, inputs.as_ptr(), 82, y.as_mut_ptr(), 100));
        let mut copy = null_mut();
        ok(dsnet_network_clone(net.0, &mut copy));
        let copy = Net(copy);
        let mut bad = inputs[82..164].to_vec();
        bad[5] = f32::NAN;
        let mut untouched = vec![-2.0f32; 100];
        assert_fails(
            dsnet_network_step(net.0, bad.as_ptr(), 82, untouched.as_mut_ptr(), 100),
            dsnet_status::NonFinite,
            "5",
        );
        assert_fails(
            dsnet_network_step(net.0, bad.as_ptr(), 81, untouched.as_mut_ptr(), 100),
            dsnet_status::WrongLength,
            "82",
        );
        assert_fails(
            dsnet_network_step(net.0, inputs.as_ptr(), 82, untouched.as_mut_ptr(), 99),
            dsnet_status::BufferTooSmall,
            "100 needed",
        );
        assert_fails(
            dsnet_network_step(null_mut(), inputs.as_ptr(), 82, untouched.as_mut_ptr(), 100),
            dsnet_status::NullPointer,
            "network",
        );
        let mut ys = vec![-2.0f32; 300];
        assert_fails(
            dsnet_network_run(net.0, inputs.as_ptr(), 3 * 82, 2, ys.as_mut_ptr(), 300),
            dsnet_status::WrongLength,
            "2 frames",
        );
        let mut seq = inputs[82..3 * 82].to_vec();
        seq[100] = f32::INFINITY; // in the second frame: the first must not run either
        assert_fails(
            dsnet_network_run(net.0, seq.as_ptr(), 2 * 82, 2, ys.as_mut_ptr(), 300),
            dsnet_status::NonFinite,
            "",
        );
        assert!(untouched.iter().all(|&v| v == -2.0) && ys.iter().all(|&v| v == -2.0));
        // The state did not move: the next frame equals the copy's.
        ok(dsnet_network_step(net.0, inputs[82..].as_ptr(), 82, y.as_mut_ptr(), 100));
        ok(dsnet_network_step(copy.0, inputs[82..].as_ptr(), 82, y2.as_mut_ptr(), 100));
        assert_eq!(y, y2);
        let mut latent = vec![0.0f32; 100];
        ok(dsnet_network_get_latent(net.0, latent.as_mut_ptr(), 100));
        // Loading errors.
        let mut n = 0x40 as *mut dsnet_network;
        assert_fails(dsnet_network_load(null(), null(), &mut n), dsnet_status::NullPointer, "path");
        assert_fails(
            dsnet_network_load(c"/no/such.dsnet".as_ptr(), null(), &mut n),
            dsnet_status::Io,
            "/no/such.dsnet",
        );
        assert_fails(
            dsnet_network_load_from_memory([0u8; 16].as_ptr(), 16, null(), &mut n),
            dsnet_status::MalformedFile,
            "",
        );
        assert_eq!(n, 0x40 as *mut dsnet_network);
        dsnet_network_free(null_mut());
    }
}

#[test]
fn demo_dynamics_by_name() {
    // SAFETY (all calls): names are NUL-terminated or NULL, out-pointers valid.
    unsafe {
        for (name, latent) in [(c"demo", 8), (c"demo-z8", 8), (c"demo-z100", 100)] {
            let mut m = null_mut();
            ok(dsnet_model_load_demo(name.as_ptr(), null(), &mut m));
            let m = Model(m);
            assert_eq!(dsnet_model_has_dynamics(m.0), 1);
            assert_eq!(dsnet_model_latent_width(m.0), latent);
            assert_eq!(dsnet_model_num_vertices(m.0), 6890);
            let c = new_character(&m, &[]);
            let mut out = vec![0.0f32; 3 * 6890];
            for frame in 0..3 {
                let pose = vec![0.05 * frame as f32; 72];
                // SAFETY: a live character and buffers with their lengths.
                ok(dsnet_character_step(
                    c.0,
                    pose.as_ptr(),
                    72,
                    [0.0f32; 3].as_ptr(),
                    out.as_mut_ptr(),
                    out.len(),
                ));
            }
            assert!(out.iter().all(|v| v.is_finite()));
        }
        let mut m = null_mut();
        ok(dsnet_model_load_demo(null(), null(), &mut m));
        let plain = Model(m);
        assert_eq!(dsnet_model_has_dynamics(plain.0), 0);
        let mut untouched = 0x50 as *mut dsnet_model;
        assert_fails(
            dsnet_model_load_demo(c"demo-z7".as_ptr(), null(), &mut untouched),
            dsnet_status::InvalidArgument,
            "demo-z7",
        );
        assert_eq!(untouched, 0x50 as *mut dsnet_model);
        assert_fails(
            dsnet_model_load_demo(c"demo".as_ptr(), null(), null_mut()),
            dsnet_status::NullPointer,
            "out_model",
        );
    }
}
