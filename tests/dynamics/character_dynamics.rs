//! The streaming character with dynamics: research_small parity through `Character::step`
//! (the body file written by the converter and the dynamics file written by the exporter),
//! start-up frames, stage calls, reset, failed steps, and state blobs (save, restore into a new
//! character, refusal of foreign, truncated, unknown-version and garbled blobs).
//!
//! Tolerances: 1e-5 m on vertices, joints and offsets against the golden float64 reference
//! (the golden README's tolerance: the research code computed its features in float32, our
//! pipeline is f32 with f64 features and transforms; the observed errors are printed). Every
//! comparison between two runs of this library is bit for bit.

use crate::dyn_support;

use dsnet::character::{Character, STATE_HEADER_LEN, STATE_VERSION};
use dsnet::dynamics::DynamicsModel;
use dsnet::model::{Model, ModelParams};
use dsnet::runner::NetworkRunner;
use dsnet::Error;
use dyn_support::{max_abs_diff, Fixture};
use std::path::PathBuf;
use std::sync::Arc;

const V: usize = 572;
const J: usize = 24;

fn fixture_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

fn research_model() -> Arc<Model> {
    Arc::new(
        Model::load(
            Some(&fixture_path("research_small.body.safetensors")),
            Some(&fixture_path("research_small.dsnet.safetensors")),
            &ModelParams::default(),
        )
        .unwrap(),
    )
}

struct Sequence {
    poses: Vec<f32>,
    transl: Vec<f32>,
    betas: Vec<f32>,
}

impl Sequence {
    fn load() -> Sequence {
        let c = Fixture::open("research_small.cases.safetensors");
        Sequence {
            poses: c.f32("poses", &[40, 3 * J]),
            transl: c.f32("transl", &[40, 3]),
            betas: c.f32("betas", &[10]),
        }
    }
    fn pose(&self, n: usize) -> &[f32] {
        &self.poses[n * 3 * J..(n + 1) * 3 * J]
    }
    fn transl(&self, n: usize) -> &[f32] {
        &self.transl[n * 3..(n + 1) * 3]
    }
}

/// Everything observable about a character (outputs and streaming state), for bit-exact
/// comparisons.
#[derive(Debug, PartialEq)]
struct Snapshot {
    vertices: Vec<f32>,
    joints: Vec<f32>,
    rest_offsets: Vec<f32>,
    dynamic_offsets: Vec<f32>,
    transforms: Vec<f32>,
    latent: Vec<f32>,
    betas: Vec<f32>,
    pose: Vec<f32>,
    transl: [f32; 3],
    frame: u64,
    blob: Vec<u8>,
}

fn snapshot(c: &Character) -> Snapshot {
    Snapshot {
        vertices: c.vertices().to_vec(),
        joints: c.joints().to_vec(),
        rest_offsets: c.rest_offsets().to_vec(),
        dynamic_offsets: c.dynamic_offsets().to_vec(),
        transforms: c.skinning_transforms().to_vec(),
        latent: c.latent().to_vec(),
        betas: c.betas().to_vec(),
        pose: c.pose().to_vec(),
        transl: c.transl(),
        frame: c.frame_index(),
        blob: c.save_state(),
    }
}

/// Outputs of frames `range` streamed into `c`.
fn stream(c: &mut Character, seq: &Sequence, range: std::ops::Range<usize>) -> Vec<Snapshot> {
    range
        .map(|n| {
            c.step(seq.pose(n), seq.transl(n)).unwrap();
            snapshot(c)
        })
        .collect()
}

#[test]
fn research_small_parity_through_the_character() {
    let model = research_model();
    assert!(model.has_dynamics());
    assert_eq!((model.feature_width(), model.latent_width()), (204, 8));
    let body_only = Arc::new(
        Model::load_body(
            Some(&fixture_path("research_small.body.safetensors")),
            &ModelParams::default(),
        )
        .unwrap(),
    );
    let seq = Sequence::load();
    let golden = Fixture::open("research_small.cases.safetensors");
    let vertices = golden.f64("vertices", &[38, V, 3]);
    let joints = golden.f64("joints", &[38, J, 3]);
    let offsets = golden.f64("offsets", &[38, V, 3]);
    let latents = golden.f64("latents", &[38, 8]);

    let mut ch = Character::new(Arc::clone(&model), &seq.betas).unwrap();
    let mut plain = Character::new(body_only, &seq.betas).unwrap();
    let (mut e_v, mut e_j, mut e_o, mut e_z) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for n in 0..40 {
        assert_eq!(ch.frame_index(), n as u64);
        ch.step(seq.pose(n), seq.transl(n)).unwrap();
        plain.step(seq.pose(n), seq.transl(n)).unwrap();
        // Joints come from the shaped template alone: the same as plain SMPL, every frame.
        assert_eq!(ch.joints(), plain.joints(), "frame {n}");
        assert_eq!(ch.skinning_transforms(), plain.skinning_transforms(), "frame {n}");
        // rest_offsets = pose correctives + dynamic offsets (same operation order: exact).
        for i in 0..3 * V {
            assert_eq!(ch.rest_offsets()[i], plain.rest_offsets()[i] + ch.dynamic_offsets()[i]);
        }
        if n < 2 {
            // Research start-up: frames 0 and 1 only fill the history.
            assert!(ch.dynamic_offsets().iter().all(|&d| d == 0.0), "frame {n}");
            assert!(ch.latent().iter().all(|&z| z == 0.0), "frame {n}");
            assert_eq!(ch.vertices(), plain.vertices(), "frame {n}: plain SMPL");
            assert!(ch.features(&mut [0.0; 204]).is_err(), "features incomplete at frame {n}");
            continue;
        }
        let f = n - 2;
        e_v = e_v.max(max_abs_diff(ch.vertices(), &vertices[f * 3 * V..(f + 1) * 3 * V]));
        e_j = e_j.max(max_abs_diff(ch.joints(), &joints[f * 3 * J..(f + 1) * 3 * J]));
        e_o = e_o.max(max_abs_diff(ch.dynamic_offsets(), &offsets[f * 3 * V..(f + 1) * 3 * V]));
        e_z = e_z.max(max_abs_diff(ch.latent(), &latents[f * 8..(f + 1) * 8]));
        // The offsets are real: the mesh differs from plain SMPL.
        let plain_v: Vec<f64> = plain.vertices().iter().map(|&x| x as f64).collect();
        assert!(max_abs_diff(ch.vertices(), &plain_v) > 1e-4, "frame {n}");
    }
    println!(
        "research_small through Character: vertices {e_v:.3e} m, joints {e_j:.3e} m, offsets {e_o:.3e} m, latents {e_z:.3e}"
    );
    assert!(e_v <= 1e-5 && e_j <= 1e-5 && e_o <= 1e-5 && e_z <= 1e-5);
}

#[test]
fn stage_calls_compose_to_a_step() {
    let model = research_model();
    let seq = Sequence::load();
    let mut ch = Character::new(Arc::clone(&model), &seq.betas).unwrap();
    stream(&mut ch, &seq, 0..10);
    // `staged` runs frame 10 stage by stage from the same state; `ch` runs it in one step.
    let mut staged = ch.clone();
    ch.step(seq.pose(10), seq.transl(10)).unwrap();
    let mut features = vec![0.0f32; 204];
    ch.features(&mut features).unwrap();
    assert_eq!(features, ch.dynamics_state().unwrap().last_input());
    let blob_before = staged.save_state();
    let mut latent = vec![0.0f32; 8];
    staged.network_step(&features, &mut latent).unwrap();
    assert_eq!(latent, ch.latent());
    assert_ne!(staged.save_state(), blob_before, "network_step advances the recurrent state");
    let mut offsets = vec![0.0f32; 3 * V];
    let blob_before = staged.save_state();
    staged.decode(&latent, &mut offsets).unwrap();
    assert_eq!(staged.save_state(), blob_before, "decode changes no state");
    assert_eq!(offsets, ch.dynamic_offsets());
    let frame = staged.frame_index();
    staged.pose_with_offsets(seq.pose(10), seq.transl(10), &offsets).unwrap();
    assert_eq!(staged.frame_index(), frame, "pose_with_offsets counts no frame");
    assert_eq!(staged.vertices(), ch.vertices());
    assert_eq!(staged.joints(), ch.joints());
    assert_eq!(staged.rest_offsets(), ch.rest_offsets());
    assert_eq!(staged.dynamic_offsets(), ch.dynamic_offsets());

    // Bad stage inputs are refused and change nothing.
    let before = snapshot(&staged);
    assert!(matches!(staged.network_step(&features[..10], &mut latent), Err(Error::Length { .. })));
    assert!(matches!(staged.decode(&latent, &mut offsets[..5]), Err(Error::Length { .. })));
    let mut nan = offsets.clone();
    nan[7] = f32::NAN;
    assert!(matches!(
        staged.pose_with_offsets(seq.pose(11), seq.transl(11), &nan),
        Err(Error::NonFinite { .. })
    ));
    assert_eq!(snapshot(&staged), before);

    // Body-only characters: stage calls of the dynamics are refused; the body stage works.
    let mut plain = Character::new(Arc::new(Model::demo()), &[]).unwrap();
    assert!(!plain.has_dynamics() && plain.latent().is_empty());
    let e = plain.features(&mut features).unwrap_err().to_string();
    assert!(e.contains("no dynamics"), "{e}");
    assert!(plain.network_step(&features, &mut latent).is_err());
    let zero = vec![0.0f32; plain.dynamic_offsets().len()];
    let mut bump = zero.clone();
    bump[0] = 0.01;
    plain.pose_with_offsets(&[0.0; 72], &[0.0; 3], &bump).unwrap();
    let moved = plain.vertices()[0];
    plain.pose_with_offsets(&[0.0; 72], &[0.0; 3], &zero).unwrap();
    assert!(
        (moved - plain.vertices()[0] - 0.01).abs() < 1e-6,
        "the offset is added in the rest pose"
    );
}

#[test]
fn save_mid_sequence_restore_into_a_new_character_continues_bit_identically() {
    let model = research_model();
    let seq = Sequence::load();
    let mut whole = Character::new(Arc::clone(&model), &seq.betas).unwrap();
    let expected = stream(&mut whole, &seq, 0..40);

    let mut first = Character::new(Arc::clone(&model), &seq.betas).unwrap();
    stream(&mut first, &seq, 0..18); // frames 0..=17
    let blob = first.save_state();
    assert_eq!(blob.len(), first.state_size());
    assert_eq!(&blob[..4], b"DSNS");
    let mut exact = vec![0u8; blob.len()];
    assert_eq!(first.save_state_into(&mut exact).unwrap(), blob.len());
    assert_eq!(exact, blob);
    let mut small = vec![0u8; blob.len() - 1];
    assert!(matches!(first.save_state_into(&mut small), Err(Error::BufferTooSmall { .. })));

    // A new character with other betas, at another frame: restore makes it the saved one.
    let mut second = Character::new(Arc::clone(&model), &[0.5, -0.3]).unwrap();
    stream(&mut second, &seq, 30..33);
    second.restore_state(&blob).unwrap();
    assert_eq!(snapshot(&second), snapshot(&first), "outputs right after restore");
    let continued = stream(&mut second, &seq, 18..40);
    assert_eq!(continued, expected[18..40], "continued run equals the uninterrupted one");

    // Restoring a state saved at the start (frame 0, before start-up) also works.
    let fresh = Character::new(Arc::clone(&model), &seq.betas).unwrap();
    second.restore_state(&fresh.save_state()).unwrap();
    assert_eq!(stream(&mut second, &seq, 0..5), expected[0..5]);

    // Body-only characters save and restore too (no history, no recurrent state).
    let demo = Arc::new(Model::demo());
    let mut a = Character::new(Arc::clone(&demo), &[0.2]).unwrap();
    a.step(&[0.1; 72], &[0.0, 1.0, 0.0]).unwrap();
    let mut b = Character::new(demo, &[]).unwrap();
    b.restore_state(&a.save_state()).unwrap();
    assert_eq!(snapshot(&b), snapshot(&a));
}

/// Restoring `blob` fails with an error whose text contains `needle`, and changes nothing.
fn refused(c: &mut Character, blob: &[u8], needle: &str) -> Error {
    let before = snapshot(c);
    let e = c.restore_state(blob).unwrap_err();
    assert!(e.to_string().contains(needle), "expected `{needle}` in: {e}");
    assert_eq!(snapshot(c), before, "a refused blob changed the character ({e})");
    e
}

fn fnv1a(bytes: &[u8]) -> u64 {
    // Independent of the library: the published 64-bit FNV-1a.
    bytes
        .iter()
        .fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

/// `blob` with its trailing checksum recomputed (to get past the checksum to later checks).
fn resealed(mut blob: Vec<u8>) -> Vec<u8> {
    let n = blob.len() - 8;
    let sum = fnv1a(&blob[..n]);
    blob[n..].copy_from_slice(&sum.to_le_bytes());
    blob
}

#[test]
fn bad_blobs_are_refused_and_change_nothing() {
    let model = research_model();
    let seq = Sequence::load();
    let mut ch = Character::new(Arc::clone(&model), &seq.betas).unwrap();
    stream(&mut ch, &seq, 0..12);
    let good = ch.save_state();
    // The checksum is the published FNV-1a of everything before it.
    assert_eq!(fnv1a(&good[..good.len() - 8]).to_le_bytes(), good[good.len() - 8..]);

    let mut target = Character::new(Arc::clone(&model), &seq.betas).unwrap();
    stream(&mut target, &seq, 0..5);

    // Another model: the same dynamics built in memory (same sizes, another identity), and a
    // body-only model of the same body.
    let in_memory = Arc::new(
        Model::from_parts(
            dsnet::body::BodyModel::load(fixture_path("research_small.body.safetensors")).unwrap(),
            Some(DynamicsModel::load(fixture_path("research_small.dsnet.safetensors")).unwrap()),
            &ModelParams::default(),
        )
        .unwrap(),
    );
    assert_ne!(in_memory.identity(), model.identity());
    let mut other = Character::new(in_memory, &seq.betas).unwrap();
    stream(&mut other, &seq, 0..12);
    assert_eq!(other.vertices(), ch.vertices(), "same numbers, different identity");
    let e = refused(&mut target, &other.save_state(), "another model");
    assert!(matches!(e, Error::Mismatch(_)));
    let body_only = Arc::new(
        Model::load_body(
            Some(&fixture_path("research_small.body.safetensors")),
            &ModelParams::default(),
        )
        .unwrap(),
    );
    let plain = Character::new(body_only, &seq.betas).unwrap();
    refused(&mut target, &plain.save_state(), "another model");
    // ... and the other way round.
    let mut plain = plain;
    refused(&mut plain, &good, "another model");

    // Truncated: by one byte, to the header, to nothing.
    for len in [good.len() - 1, good.len() - 100, STATE_HEADER_LEN, 3, 0] {
        let e = refused(&mut target, &good[..len], "truncated");
        assert!(matches!(e, Error::Malformed(_)));
    }
    // Trailing bytes.
    let mut long = good.clone();
    long.push(0);
    refused(&mut target, &long, "trailing");

    // Unknown version.
    let mut v2 = good.clone();
    v2[4..8].copy_from_slice(&(STATE_VERSION + 1).to_le_bytes());
    let e = refused(&mut target, &resealed(v2), &format!("version {}", STATE_VERSION + 1));
    assert!(matches!(e, Error::Unsupported(_)));

    // Not a blob at all.
    let mut magic = good.clone();
    magic[0] = b'X';
    refused(&mut target, &magic, "magic");

    // Garbled: a flipped bit anywhere after the magic and version is caught by the checksum
    // (or, in the header's lengths, by the size check).
    for at in [9, 20, 33, STATE_HEADER_LEN + 5, good.len() / 2, good.len() - 9, good.len() - 1] {
        let mut g = good.clone();
        g[at] ^= 0x10;
        let e = target.restore_state(&g).unwrap_err().to_string();
        assert!(
            e.contains("checksum") || e.contains("truncated") || e.contains("announces"),
            "byte {at}: {e}"
        );
    }
    refused(
        &mut target,
        &{
            let mut g = good.clone();
            g[STATE_HEADER_LEN + 40] ^= 0x01;
            g
        },
        "checksum",
    );

    // A consistent blob (checksum recomputed) with a non-finite value or an impossible length.
    let mut nan = good.clone();
    nan[STATE_HEADER_LEN + 4 * 3..STATE_HEADER_LEN + 4 * 4]
        .copy_from_slice(&f32::NAN.to_le_bytes());
    let e = refused(&mut target, &resealed(nan), "not finite");
    assert!(matches!(e, Error::NonFinite { .. }));
    let mut lengths = good.clone();
    lengths[32..36].copy_from_slice(&u32::MAX.to_le_bytes());
    refused(&mut target, &resealed(lengths), "announces");
    let mut frames = good.clone();
    frames[16..24].copy_from_slice(&0u64.to_le_bytes());
    refused(&mut target, &resealed(frames), "frame counter");

    // After all that, the good blob restores, and the target continues like `ch`.
    target.restore_state(&good).unwrap();
    assert_eq!(stream(&mut target, &seq, 12..20), stream(&mut ch, &seq, 12..20));
}

#[test]
fn reset_then_replay_equals_a_fresh_character() {
    let model = research_model();
    let seq = Sequence::load();
    let mut used = Character::new(Arc::clone(&model), &seq.betas).unwrap();
    stream(&mut used, &seq, 10..35);
    used.reset();
    assert_eq!(used.frame_index(), 0);
    assert!(used.latent().iter().all(|&z| z == 0.0));
    let state = used.dynamics_state().unwrap();
    assert_eq!(state.history().unwrap().frames_pushed(), 0);
    assert!(state.network().values().iter().all(|&h| h == 0.0));
    let mut fresh = Character::new(Arc::clone(&model), &seq.betas).unwrap();
    assert_eq!(stream(&mut used, &seq, 0..40), stream(&mut fresh, &seq, 0..40));
}

#[test]
fn a_failed_step_changes_nothing() {
    let model = research_model();
    let seq = Sequence::load();
    let mut ch = Character::new(Arc::clone(&model), &seq.betas).unwrap();
    stream(&mut ch, &seq, 0..6);
    let twin = ch.clone();
    let before = snapshot(&ch);
    let mut nan = seq.pose(6).to_vec();
    nan[40] = f32::NAN;
    assert!(matches!(ch.step(&nan, seq.transl(6)), Err(Error::NonFinite { .. })));
    assert!(matches!(
        ch.step(seq.pose(6), &[0.0, f32::INFINITY, 0.0]),
        Err(Error::NonFinite { .. })
    ));
    assert!(matches!(ch.step(&seq.pose(6)[..70], seq.transl(6)), Err(Error::Length { .. })));
    assert!(matches!(ch.step(seq.pose(6), &[0.0; 2]), Err(Error::Length { .. })));
    assert_eq!(snapshot(&ch), before);
    let mut twin = twin;
    assert_eq!(stream(&mut ch, &seq, 6..20), stream(&mut twin, &seq, 6..20));
}

#[test]
fn models_refuse_dynamics_that_do_not_fit() {
    let params = ModelParams::default();
    let research_body = fixture_path("research_small.body.safetensors");
    // A raw-input network is no character dynamics.
    let e = Model::load(
        Some(&research_body),
        Some(&fixture_path("keras_small.dsnet.safetensors")),
        &params,
    )
    .unwrap_err();
    assert!(matches!(e, Error::Mismatch(_)) && e.to_string().contains("raw input"), "{e}");
    // research_small dynamics on the demo body (6890 vertices), and on its own body with the
    // rest shape moved by a millimetre (same mesh, another rest shape).
    let dsnet = std::fs::read(fixture_path("research_small.dsnet.safetensors")).unwrap();
    let e = Model::from_bytes(None, Some(&dsnet), &params).unwrap_err();
    assert!(matches!(e, Error::Mismatch(_)) && e.to_string().contains("572 vertices"), "{e}");
    let mut moved = dsnet::body::BodyModel::load(&research_body).unwrap();
    moved.template[5] += 1e-3;
    let dynamics = DynamicsModel::from_bytes(&dsnet).unwrap();
    let e = Model::from_parts(moved, Some(dynamics), &params).unwrap_err();
    assert!(matches!(e, Error::Mismatch(_)) && e.to_string().contains("rest shape"), "{e}");
    // Garbage dynamics bytes: a load error, not a panic.
    let body = std::fs::read(&research_body).unwrap();
    assert!(Model::from_bytes(Some(&body), Some(&dsnet[..dsnet.len() / 2]), &params).is_err());
    // The same files give the same identity whichever way they are loaded.
    let a = Model::from_bytes(Some(&body), Some(&dsnet), &params).unwrap();
    let b = research_model();
    assert_eq!(a.identity(), b.identity());
    assert_ne!(a.identity(), Model::from_body_bytes(&body, &params).unwrap().identity());
}

#[test]
fn network_handle_runs_raw_input_files() {
    for (file, cases, seqs) in [
        ("keras_small.dsnet.safetensors", "keras_small.cases.safetensors", 2),
        ("keras_gru_small.dsnet.safetensors", "keras_gru_small.cases.safetensors", 2),
        ("torch_gru_small.dsnet.safetensors", "torch_gru_small.cases.safetensors", 2),
    ] {
        let mut net = NetworkRunner::load(fixture_path(file), &ModelParams::default()).unwrap();
        assert!(net.is_raw());
        let (wi, wo) = (net.input_width(), net.output_width());
        let c = Fixture::open(cases);
        let inputs = c.tensor("inputs");
        assert_eq!(inputs.shape[0], seqs);
        let t = inputs.shape[1];
        let xs = inputs.f32();
        let expected = c.f64("outputs", &[seqs, t, wo]);
        let mut worst = 0.0f64;
        for s in 0..seqs {
            net.reset();
            let mut ys = vec![0.0f32; t * wo];
            assert_eq!(net.run(&xs[s * t * wi..(s + 1) * t * wi], &mut ys).unwrap(), t);
            worst = worst.max(max_abs_diff(&ys, &expected[s * t * wo..(s + 1) * t * wo]));
            // step() frame by frame gives the same numbers as run().
            net.reset();
            let mut y = vec![0.0f32; wo];
            for f in 0..t {
                net.step(&xs[(s * t + f) * wi..(s * t + f + 1) * wi], &mut y).unwrap();
                assert_eq!(y, ys[f * wo..(f + 1) * wo]);
            }
        }
        println!("{file} through Network: max error {worst:.3e}");
        assert!(worst <= 1e-5, "{file}: {worst:e}");

        // Bad input changes nothing: a NaN in the last frame of a run refuses the whole run.
        let state = net.state_values().to_vec();
        let mut bad = xs[..2 * wi].to_vec();
        bad[2 * wi - 1] = f32::NAN;
        let mut ys = vec![0.0f32; 2 * wo];
        assert!(matches!(net.run(&bad, &mut ys), Err(Error::NonFinite { .. })));
        assert!(net.run(&xs[..wi + 1], &mut ys).is_err());
        assert!(net.run(&xs[..2 * wi], &mut ys[..wo]).is_err());
        assert!(net.step(&xs[..wi - 1], &mut ys[..wo]).is_err());
        assert_eq!(net.state_values(), state);
    }
}

#[test]
fn characters_are_send_and_models_send_sync() {
    fn send<T: Send>() {}
    fn send_sync<T: Send + Sync>() {}
    send::<Character>();
    send::<NetworkRunner>();
    send_sync::<Model>();
}

#[test]
fn a_blob_restores_on_another_kernel_level() {
    let load = |isa| {
        Arc::new(
            Model::load(
                Some(&fixture_path("research_small.body.safetensors")),
                Some(&fixture_path("research_small.dsnet.safetensors")),
                &ModelParams { isa: Some(isa), ..Default::default() },
            )
            .unwrap(),
        )
    };
    let scalar = load(dsnet::kernels::Isa::Scalar);
    let best = load(dsnet::kernels::Isa::best());
    assert_eq!(scalar.identity(), best.identity(), "the identity ignores the kernel level");
    let seq = Sequence::load();
    let mut a = Character::new(Arc::clone(&scalar), &seq.betas).unwrap();
    stream(&mut a, &seq, 0..18);
    let mut b = Character::new(Arc::clone(&best), &[]).unwrap();
    b.restore_state(&a.save_state()).unwrap();
    assert_eq!(b.dynamic_offsets(), a.dynamic_offsets());
    assert_eq!(b.latent(), a.latent());
    // Continuing on another level: the same numbers within the kernels' rounding.
    for n in 18..40 {
        a.step(seq.pose(n), seq.transl(n)).unwrap();
        b.step(seq.pose(n), seq.transl(n)).unwrap();
        let av: Vec<f64> = a.vertices().iter().map(|&x| x as f64).collect();
        let e = max_abs_diff(b.vertices(), &av);
        assert!(e <= 1e-5, "frame {n}: {e:e}");
    }
}
