//! Every failure a C caller can meet reports a message for C users: it names C things (argument
//! names, `dsnet_*` functions, fields as `params.x`), never a Rust path (no `::`), and counts byte
//! buffers in bytes, not "values". The test walks the C error paths: NULL pointers, short
//! buffers (the state blob's byte buffers included), wrong lengths, non-finite input, bad
//! params, bad and foreign state blobs, a raw-input file given to a model, bad files, misuse of
//! the batch and network handles.

use crate::capi_support;

use capi_support::{last_error, BatchHandle, CharacterHandle, ModelHandle, NetworkHandle};
use std::ffi::CString;
use std::ptr::{null, null_mut};

use dsnet::capi::batch::*;
use dsnet::capi::character::*;
use dsnet::capi::dsnet_status;
use dsnet::capi::model::*;
use dsnet::capi::network::*;

fn fixture(name: &str) -> CString {
    capi_support::fixture_c_path(name)
}

/// The failures seen so far, with their messages, for one report at the end.
#[derive(Default)]
struct Walk {
    checked: usize,
    problems: Vec<String>,
}

impl Walk {
    /// Records the failure of the call `what`: it must fail with `expected`, and its message must
    /// be non-empty and name no Rust path; `bytes` says the call's buffer in question holds bytes
    /// (then the message must not say "values").
    fn check(&mut self, what: &str, status: dsnet_status, expected: dsnet_status, bytes: bool) {
        self.checked += 1;
        let message = last_error();
        if status != expected {
            self.problems
                .push(format!("{what}: status {status:?}, expected {expected:?} ({message})"));
            return;
        }
        if message.is_empty() {
            self.problems.push(format!("{what}: empty message"));
        }
        if message.contains("::") {
            self.problems.push(format!("{what}: names a Rust path: {message:?}"));
        }
        if bytes && message.contains("values") {
            self.problems.push(format!("{what}: counts a byte buffer in values: {message:?}"));
        }
        if bytes && expected == dsnet_status::BufferTooSmall && !message.contains(" bytes") {
            self.problems
                .push(format!("{what}: a short byte buffer not counted in bytes: {message:?}"));
        }
    }

    fn finish(self) {
        assert!(self.checked > 40, "only {} paths walked", self.checked);
        assert!(
            self.problems.is_empty(),
            "messages unfit for C users:\n{}",
            self.problems.join("\n")
        );
    }
}

fn demo(dynamics: bool) -> ModelHandle {
    let mut m = null_mut();
    let name = if dynamics { c"demo".as_ptr() } else { null() };
    // SAFETY: a static name or NULL, NULL params, a valid out-pointer.
    assert_eq!(unsafe { dsnet_model_load_demo(name, null(), &mut m) }, dsnet_status::Ok);
    ModelHandle(m)
}

fn character(m: &ModelHandle) -> CharacterHandle {
    let mut c = null_mut();
    // SAFETY: a live model, no betas, a valid out-pointer.
    assert_eq!(unsafe { dsnet_character_new(m.0, null(), 0, &mut c) }, dsnet_status::Ok);
    CharacterHandle(c)
}

#[test]
fn every_c_error_message_names_c_things_in_the_right_units() {
    use dsnet_status::*;
    let mut w = Walk::default();
    let model = demo(true);
    let body_only = demo(false);
    let ch = character(&model);
    // SAFETY (every call below): handles are live or NULL, and every (pointer, length) pair
    // describes a live buffer of at least that length, or is NULL, as each case says.
    unsafe {
        let (j, v) = (dsnet_model_num_joints(model.0), dsnet_model_num_vertices(model.0));
        let pose = vec![0.1f32; 3 * j];
        let transl = [0.0f32; 3];
        let mut verts = vec![0.0f32; 3 * v];
        assert_eq!(
            dsnet_character_step(ch.0, pose.as_ptr(), 3 * j, transl.as_ptr(), null_mut(), 0),
            Ok
        );

        // Loading: NULL out-pointers and paths, bad files, bad params, a raw-input file.
        let mut m = null_mut();
        w.check(
            "model_load NULL out",
            dsnet_model_load(null(), null(), null_mut()),
            NullPointer,
            false,
        );
        let missing = c"/nonexistent/dsnet.body.safetensors";
        w.check(
            "model_load missing",
            dsnet_model_load(missing.as_ptr(), null(), &mut m),
            Io,
            false,
        );
        let garbage = [7u8; 64];
        let s = dsnet_model_load_from_memory(garbage.as_ptr(), garbage.len(), null(), &mut m);
        w.check("model_load_from_memory garbage", s, MalformedFile, true);
        let s = dsnet_model_load_from_memory(null(), 10, null(), &mut m);
        w.check("model_load_from_memory NULL", s, NullPointer, true);
        let s = dsnet_model_load_demo(c"demo-z7".as_ptr(), null(), &mut m);
        w.check("model_load_demo unknown", s, InvalidArgument, false);
        let raw = fixture("keras_small.dsnet.safetensors");
        let s = dsnet_model_load_with_dynamics(null(), raw.as_ptr(), null(), &mut m);
        w.check("raw-input file as character dynamics", s, Mismatch, false);
        let research = fixture("research_small.dsnet.safetensors");
        let s = dsnet_model_load_with_dynamics(null(), research.as_ptr(), null(), &mut m);
        w.check("dynamics of another body", s, Mismatch, false);
        type Spoil = fn(&mut dsnet_model_params);
        let bad_params: [(&str, Spoil); 7] = [
            ("struct_size 3", |p| p.struct_size = 3),
            ("struct_size inside a field", |p| p.struct_size = 30),
            ("isa 99", |p| p.isa = 99),
            ("pose_blend_shapes 9", |p| p.pose_blend_shapes = 9),
            ("dense_weights -1", |p| p.dense_weights = -1),
            ("decoder_compute 5", |p| p.decoder_compute = 5),
            ("threads 100000", |p| p.threads = 100_000),
        ];
        for (what, set) in bad_params {
            let mut p = dsnet_model_default_params();
            set(&mut p);
            w.check(what, dsnet_model_load(null(), &p, &mut m), InvalidArgument, false);
            let s = dsnet_network_load(raw.as_ptr(), &p, &mut null_mut());
            w.check(&format!("network_load {what}"), s, InvalidArgument, false);
        }
        assert!(m.is_null(), "no failed load writes the out-pointer");

        // Model queries with NULL or short buffers.
        let mut faces = [0u32; 3];
        w.check(
            "faces NULL model",
            dsnet_model_faces(null(), faces.as_mut_ptr(), 3),
            NullPointer,
            false,
        );
        w.check(
            "faces short",
            dsnet_model_faces(model.0, faces.as_mut_ptr(), 3),
            BufferTooSmall,
            false,
        );
        let mut parents = [0i32; 2];
        let s = dsnet_model_joint_parents(model.0, parents.as_mut_ptr(), 2);
        w.check("joint_parents short", s, BufferTooSmall, false);
        let mut p = dsnet_model_default_params();
        p.struct_size = 4;
        w.check(
            "get_params struct_size",
            dsnet_model_get_params(model.0, &mut p),
            InvalidArgument,
            false,
        );
        w.check("get_params NULL", dsnet_model_get_params(model.0, null_mut()), NullPointer, false);

        // Characters: construction, steps, getters.
        let mut c = null_mut();
        w.check(
            "character_new NULL model",
            dsnet_character_new(null(), null(), 0, &mut c),
            NullPointer,
            false,
        );
        let betas = vec![0.0f32; 1000];
        let s = dsnet_character_new(model.0, betas.as_ptr(), betas.len(), &mut c);
        w.check("character_new too many betas", s, WrongLength, false);
        let nan = [f32::NAN];
        w.check(
            "character_new NaN beta",
            dsnet_character_new(model.0, nan.as_ptr(), 1, &mut c),
            NonFinite,
            false,
        );
        let s =
            dsnet_character_step(null_mut(), pose.as_ptr(), 3 * j, transl.as_ptr(), null_mut(), 0);
        w.check("step NULL character", s, NullPointer, false);
        let s = dsnet_character_step(ch.0, null(), 3 * j, transl.as_ptr(), null_mut(), 0);
        w.check("step NULL pose", s, NullPointer, false);
        let s = dsnet_character_step(ch.0, pose.as_ptr(), 3 * j, null(), null_mut(), 0);
        w.check("step NULL transl", s, NullPointer, false);
        let s =
            dsnet_character_step(ch.0, pose.as_ptr(), 3 * j - 1, transl.as_ptr(), null_mut(), 0);
        w.check("step short pose", s, WrongLength, false);
        let mut bad = pose.clone();
        bad[5] = f32::INFINITY;
        let s = dsnet_character_step(ch.0, bad.as_ptr(), 3 * j, transl.as_ptr(), null_mut(), 0);
        w.check("step infinite pose", s, NonFinite, false);
        let s = dsnet_character_step(
            ch.0,
            pose.as_ptr(),
            3 * j,
            transl.as_ptr(),
            verts.as_mut_ptr(),
            10,
        );
        w.check("step short out_vertices", s, BufferTooSmall, false);
        let misaligned = verts.as_ptr().cast::<u8>().add(1).cast::<f32>();
        let s = dsnet_character_step(ch.0, misaligned, 3 * j, transl.as_ptr(), null_mut(), 0);
        w.check("step misaligned pose", s, InvalidArgument, false);
        let overlapping = verts.as_mut_ptr();
        let s = dsnet_character_step(ch.0, overlapping, 3 * j, transl.as_ptr(), overlapping, 3 * v);
        w.check("step overlapping buffers", s, InvalidArgument, false);
        type Getter = unsafe extern "C" fn(*const dsnet_character, *mut f32, usize) -> dsnet_status;
        let getters: [(&str, Getter); 7] = [
            ("get_vertices", dsnet_character_get_vertices),
            ("get_joints", dsnet_character_get_joints),
            ("get_rest_offsets", dsnet_character_get_rest_offsets),
            ("get_shaped_template", dsnet_character_get_shaped_template),
            ("get_skinning_transforms", dsnet_character_get_skinning_transforms),
            ("get_dynamic_offsets", dsnet_character_get_dynamic_offsets),
            ("get_latent", dsnet_character_get_latent),
        ];
        for (what, get) in getters {
            w.check(
                &format!("{what} short"),
                get(ch.0, verts.as_mut_ptr(), 1),
                BufferTooSmall,
                false,
            );
            w.check(&format!("{what} NULL out"), get(ch.0, null_mut(), 3 * v), NullPointer, false);
            w.check(
                &format!("{what} NULL character"),
                get(null(), verts.as_mut_ptr(), 3 * v),
                NullPointer,
                false,
            );
        }
        let s = dsnet_character_get_normals(ch.0, verts.as_mut_ptr(), 5);
        w.check("get_normals short", s, BufferTooSmall, false);

        // Stage calls.
        let plain = character(&body_only);
        let s = dsnet_character_features(plain.0, verts.as_mut_ptr(), verts.len());
        w.check("features without dynamics", s, InvalidArgument, false);
        let s =
            dsnet_character_network_step(ch.0, pose.as_ptr(), 2, verts.as_mut_ptr(), verts.len());
        w.check("network_step short features", s, WrongLength, false);
        assert!(
            last_error().starts_with("features: expected"),
            "network_step short features names its C argument: {}",
            last_error()
        );
        let s = dsnet_character_decode(ch.0, pose.as_ptr(), 3, verts.as_mut_ptr(), verts.len());
        w.check("decode short latent", s, WrongLength, false);
        assert!(
            last_error().starts_with("latent: expected"),
            "decode short latent names its C argument: {}",
            last_error()
        );
        let s = dsnet_character_pose_with_offsets(
            ch.0,
            pose.as_ptr(),
            3 * j,
            transl.as_ptr(),
            pose.as_ptr(),
            4,
            null_mut(),
            0,
        );
        w.check("pose_with_offsets short offsets", s, WrongLength, false);
        assert!(
            last_error().starts_with("offsets: expected"),
            "pose_with_offsets short offsets names its C argument: {}",
            last_error()
        );

        // State blobs: the byte buffers.
        let size = dsnet_character_state_size(ch.0);
        let mut blob = vec![0u8; size];
        let mut written = 0usize;
        let s = dsnet_character_save_state(ch.0, blob.as_mut_ptr(), size - 1, &mut written);
        w.check("save_state short out_blob", s, BufferTooSmall, true);
        let s = dsnet_character_save_state(ch.0, null_mut(), size, &mut written);
        w.check("save_state NULL out_blob", s, NullPointer, true);
        assert_eq!(dsnet_character_save_state(ch.0, blob.as_mut_ptr(), size, &mut written), Ok);
        let s = dsnet_character_restore_state(ch.0, null(), size);
        w.check("restore_state NULL blob", s, NullPointer, true);
        let s = dsnet_character_restore_state(ch.0, blob.as_ptr(), 10);
        w.check("restore_state truncated", s, MalformedFile, true);
        let s = dsnet_character_restore_state(ch.0, blob.as_ptr(), size - 1);
        w.check("restore_state one byte short", s, MalformedFile, true);
        let mut garbled = blob.clone();
        garbled[size / 2] ^= 0x40;
        let s = dsnet_character_restore_state(ch.0, garbled.as_ptr(), size);
        w.check("restore_state garbled", s, MalformedFile, true);
        let mut longer = blob.clone();
        longer.push(0);
        let s = dsnet_character_restore_state(ch.0, longer.as_ptr(), longer.len());
        w.check("restore_state extended", s, MalformedFile, true);
        let s = dsnet_character_restore_state(plain.0, blob.as_ptr(), size);
        w.check("restore_state of another model", s, Mismatch, true);

        // Batches.
        let mut b = null_mut();
        w.check("batch_new NULL model", dsnet_batch_new(null(), 4, &mut b), NullPointer, false);
        assert_eq!(dsnet_batch_new(model.0, 2, &mut b), Ok);
        let batch = BatchHandle(b);
        let chars = [ch.0, ch.0];
        let poses = [pose.clone(), pose.clone()].concat();
        let transls = [0.0f32; 6];
        let mut statuses = [Ok; 2];
        let mut out = vec![0.0f32; 2 * 3 * v];
        let step = |chars: &[*mut dsnet_character],
                    poses_len: usize,
                    statuses_len: usize,
                    out_len: usize,
                    statuses: &mut [dsnet_status],
                    out: &mut [f32]| {
            dsnet_batch_step(
                batch.0,
                chars.as_ptr(),
                chars.len(),
                poses.as_ptr(),
                poses_len,
                transls.as_ptr(),
                3 * chars.len(),
                statuses.as_mut_ptr(),
                statuses_len,
                out.as_mut_ptr(),
                out_len,
                null_mut(),
            )
        };
        let other = character(&model);
        let two = [ch.0, other.0];
        let s = step(&chars, poses.len(), 2, out.len(), &mut statuses, &mut out);
        w.check("batch_step repeated character", s, InvalidArgument, false);
        let s = step(&[ch.0, null_mut()], poses.len(), 2, out.len(), &mut statuses, &mut out);
        w.check("batch_step NULL character", s, NullPointer, false);
        let s = step(&two, poses.len() - 1, 2, out.len(), &mut statuses, &mut out);
        w.check("batch_step short poses", s, WrongLength, false);
        let s = step(&two, poses.len(), 1, out.len(), &mut statuses, &mut out);
        w.check("batch_step short out_statuses", s, BufferTooSmall, false);
        let s = step(&two, poses.len(), 2, 10, &mut statuses, &mut out);
        w.check("batch_step short out_vertices", s, BufferTooSmall, false);
        let foreign = character(&demo(true));
        let s = step(&[ch.0, foreign.0], poses.len(), 2, out.len(), &mut statuses, &mut out);
        w.check("batch_step character of another model", s, BatchPartial, false);
        let s = dsnet_batch_step(
            null_mut(),
            two.as_ptr(),
            2,
            poses.as_ptr(),
            poses.len(),
            transls.as_ptr(),
            6,
            statuses.as_mut_ptr(),
            2,
            null_mut(),
            0,
            null_mut(),
        );
        w.check("batch_step NULL batch", s, NullPointer, false);

        // Networks.
        let mut n = null_mut();
        w.check(
            "network_load NULL path",
            dsnet_network_load(null(), null(), &mut n),
            NullPointer,
            false,
        );
        w.check(
            "network_load missing",
            dsnet_network_load(missing.as_ptr(), null(), &mut n),
            Io,
            false,
        );
        let s = dsnet_network_load_from_memory(garbage.as_ptr(), garbage.len(), null(), &mut n);
        w.check("network_load_from_memory garbage", s, MalformedFile, true);
        assert_eq!(dsnet_network_load(raw.as_ptr(), null(), &mut n), Ok);
        let net = NetworkHandle(n);
        let (wi, wo) = (dsnet_network_input_width(net.0), dsnet_network_output_width(net.0));
        let x = vec![0.5f32; 3 * wi];
        let mut y = vec![0.0f32; 3 * wo];
        let s = dsnet_network_step(net.0, x.as_ptr(), wi - 1, y.as_mut_ptr(), wo);
        w.check("network_step short input", s, WrongLength, false);
        assert!(
            last_error().starts_with("input: expected"),
            "network_step short input names its C argument: {}",
            last_error()
        );
        let s = dsnet_network_step(net.0, x.as_ptr(), wi, y.as_mut_ptr(), wo - 1);
        w.check("network_step short output", s, BufferTooSmall, false);
        let s = dsnet_network_run(net.0, x.as_ptr(), 3 * wi, 2, y.as_mut_ptr(), y.len());
        w.check("network_run frames disagree", s, WrongLength, false);
        let s = dsnet_network_run(net.0, x.as_ptr(), 3 * wi, 3, y.as_mut_ptr(), 2 * wo);
        w.check("network_run short outputs", s, BufferTooSmall, false);
        let s = dsnet_network_get_latent(net.0, y.as_mut_ptr(), 0);
        w.check("network_get_latent short", s, BufferTooSmall, false);
        w.check("network_reset NULL", dsnet_network_reset(null_mut()), NullPointer, false);
    }
    w.finish();
}
