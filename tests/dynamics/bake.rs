//! Baking (`dsnet::bake::Bake`): every frame bit-identical to `Character::step` (vertices,
//! dynamic offsets, joints), in chunks of any size, on 1 and 2 threads; the character's state
//! blob after each chunk equal to the stepped character's; the gain equal to multiplying the
//! stepped offsets (`offset * gain`, f32) and posing with them; a research-format model (other
//! features, a decoder, normalization) and a body-only model; bad frames refused with nothing
//! changed.

use dsnet::bake::Bake;
use dsnet::character::Character;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::model::{Model, ModelParams};
use dsnet::Error;
use std::path::PathBuf;
use std::sync::Arc;

fn params(threads: usize) -> ModelParams {
    ModelParams { threads, ..Default::default() }
}

fn demo(threads: usize) -> Arc<Model> {
    Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &params(threads)).unwrap())
}

/// A walk-like motion with some of every joint: `frames` poses (3J each) and translations.
fn motion(j: usize, frames: usize) -> (Vec<f32>, Vec<f32>) {
    let mut poses = Vec::with_capacity(frames * 3 * j);
    let mut transls = Vec::with_capacity(frames * 3);
    for t in 0..frames {
        let s = (t as f32 / 60.0 * std::f32::consts::TAU).sin();
        for i in 0..3 * j {
            poses.push(
                0.05 * (0.05 * t as f32 + 0.9 * i as f32).sin()
                    + if i == 3 { 0.5 * s } else { 0.0 },
            );
        }
        transls.extend_from_slice(&[0.0, 0.1 * s.abs(), 1.2 * t as f32 / 60.0]);
    }
    (poses, transls)
}

/// Bakes `frames` frames in chunks of `chunk` and checks every frame and the state after every
/// chunk against a stepped character (`gain` applied to its offsets, as `offset * gain`).
fn check_bake(model: Arc<Model>, betas: &[f32], gain: f32, frames: usize, chunk: usize) {
    let (v, j) = (3 * model.num_vertices(), 3 * model.num_joints());
    let (poses, transls) = motion(model.num_joints(), frames);
    let mut bake = Bake::new(Arc::clone(&model), betas, gain, chunk).unwrap();
    let mut reference = Character::new(Arc::clone(&model), betas).unwrap();
    let (mut verts, mut offs, mut joints) =
        (vec![0.0; chunk * v], vec![0.0; chunk * v], vec![0.0; chunk * j]);
    let mut done = 0;
    let mut largest = 0.0f32;
    while done < frames {
        let n = chunk.min(frames - done);
        bake.run(
            &poses[done * j..(done + n) * j],
            &transls[3 * done..3 * (done + n)],
            n,
            &mut verts[..n * v],
            &mut offs[..n * v],
            Some(&mut joints[..n * j]),
        )
        .unwrap();
        for f in 0..n {
            let (p, t) = (
                &poses[(done + f) * j..(done + f + 1) * j],
                &transls[3 * (done + f)..3 * (done + f) + 3],
            );
            let mut expected_v = reference.step(p, t).unwrap().to_vec();
            let mut expected_o = reference.dynamic_offsets().to_vec();
            if gain != 1.0 {
                expected_o.iter_mut().for_each(|o| *o *= gain);
                expected_v = reference.pose_with_offsets(p, t, &expected_o).unwrap().to_vec();
            }
            largest = largest.max(expected_o.iter().fold(0.0f32, |a, b| a.max(b.abs())));
            let frame = done + f;
            assert!(
                verts[f * v..(f + 1) * v] == expected_v[..],
                "vertices of frame {frame} differ"
            );
            assert!(offs[f * v..(f + 1) * v] == expected_o[..], "offsets of frame {frame} differ");
            assert!(
                joints[f * j..(f + 1) * j] == reference.joints()[..],
                "joints of frame {frame} differ"
            );
        }
        done += n;
        assert_eq!(bake.character().frame_index(), done as u64);
        if gain == 1.0 {
            assert!(
                bake.character().save_state() == reference.save_state(),
                "state after {done} frames differs"
            );
            assert!(bake.character().vertices() == reference.vertices());
        }
    }
    if model.has_dynamics() && gain != 0.0 {
        assert!(largest > 1e-4, "the motion gives offsets ({largest} m)");
    }
}

#[test]
fn bake_equals_stepping_on_one_and_two_threads() {
    for threads in [1, 2] {
        // 75 frames in chunks of 32: the start-up frames, a chunk boundary inside the motion,
        // a short last chunk.
        check_bake(demo(threads), &[0.8, -0.4], 1.0, 75, 32);
    }
}

#[test]
fn bake_chunk_of_one_frame_and_of_all_frames() {
    check_bake(demo(2), &[], 1.0, 9, 1);
    check_bake(demo(2), &[0.3], 1.0, 40, 40);
}

#[test]
fn bake_gain_multiplies_the_offsets() {
    check_bake(demo(2), &[0.5], 1.7, 50, 16);
    check_bake(demo(1), &[0.5], 0.0, 20, 16);
}

#[test]
fn bake_research_and_body_only_models() {
    let fixture =
        |n: &str| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(n);
    let research = Arc::new(
        Model::load(
            Some(&fixture("research_small.body.safetensors")),
            Some(&fixture("research_small.dsnet.safetensors")),
            &params(2),
        )
        .unwrap(),
    );
    check_bake(research, &[0.2], 1.0, 30, 8);
    check_bake(Arc::new(Model::demo()), &[0.1], 1.0, 12, 5);
}

#[test]
fn bake_refuses_bad_frames_and_changes_nothing() {
    let model = demo(2);
    let (v, j) = (3 * model.num_vertices(), 3 * model.num_joints());
    let (mut poses, transls) = motion(model.num_joints(), 10);
    let mut bake = Bake::new(Arc::clone(&model), &[], 1.0, 10).unwrap();
    let (mut verts, mut offs) = (vec![0.0; 10 * v], vec![0.0; 10 * v]);
    bake.run(&poses[..5 * j], &transls[..15], 5, &mut verts[..5 * v], &mut offs[..5 * v], None)
        .unwrap();
    let before = bake.character().save_state();
    poses[7 * j + 4] = f32::NAN;
    let e = bake.run(&poses, &transls, 10, &mut verts, &mut offs, None).unwrap_err();
    assert!(matches!(e, Error::NonFinite { .. }) && e.to_string().contains("bake frame 7"), "{e}");
    let e = bake.run(&poses, &transls, 11, &mut verts, &mut offs, None).unwrap_err();
    assert!(e.to_string().contains("at most 10"), "{e}");
    let e =
        bake.run(&poses[..j], &transls[..3], 1, &mut verts[..5], &mut offs[..v], None).unwrap_err();
    assert!(matches!(e, Error::Length { .. }) && e.to_string().contains("vertices"), "{e}");
    assert!(bake.character().save_state() == before, "a refused chunk changed the character");
    assert!(Bake::new(Arc::clone(&model), &[], f32::NAN, 4).is_err());
    assert!(Bake::new(model, &[], 1.0, 0).is_err());
}
