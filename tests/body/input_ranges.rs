//! The accepted input ranges (src/character.rs: `MAX_POSE_ANGLE`, `MAX_TRANSLATION`, `MAX_BETA`):
//! values at the limits give finite outputs (single step, batch, demo dynamics with its
//! features and LSTM), values beyond are refused with a message naming the argument and the
//! range, and the refused call changes nothing (state blob and outputs compared bit for bit).

use dsnet::batch::Batch;
use dsnet::body::fingerprint::{fnv1a, FNV_OFFSET};
use dsnet::character::{
    Character, MAX_BETA, MAX_POSE_ANGLE, MAX_TRANSLATION, STATE_CHECKSUM_LEN, STATE_HEADER_LEN,
};
use dsnet::demo::dynamics::DemoLatent;
use dsnet::model::{Model, ModelParams, PlaybackParams};
use dsnet::Error;
use std::sync::Arc;

/// The demo dynamics with teleport detection off: the frames below jump 2e6 m, which would
/// otherwise restart the dynamics every frame instead of feeding the network those velocities.
fn demo() -> Arc<Model> {
    let playback = PlaybackParams { teleport_distance: 0.0, ..Default::default() };
    let params = ModelParams { playback, ..Default::default() };
    Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &params).unwrap())
}

/// Frame `t` at the limits: every pose component and translation at +-max, the sign
/// alternating frame to frame (the largest velocities and accelerations the features can see).
fn extreme_frame(t: usize) -> (Vec<f32>, [f32; 3]) {
    let s = if t.is_multiple_of(2) { 1.0 } else { -1.0 };
    let pose = (0..72).map(|i| if i % 3 == 1 { -s } else { s } * MAX_POSE_ANGLE).collect();
    (pose, [s * MAX_TRANSLATION, -s * MAX_TRANSLATION, s * MAX_TRANSLATION])
}

fn assert_finite(ch: &mut Character, what: &str) {
    let outputs = [
        ("vertices", ch.vertices().to_vec()),
        ("joints", ch.joints().to_vec()),
        ("dynamic offsets", ch.dynamic_offsets().to_vec()),
        ("rest offsets", ch.rest_offsets().to_vec()),
        ("skinning transforms", ch.skinning_transforms().to_vec()),
        ("normals", ch.normals().to_vec()),
    ];
    for (name, values) in outputs {
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            panic!("{what}: {name}[{i}] = {}", values[i]);
        }
    }
}

#[test]
fn inputs_at_the_limits_give_finite_outputs() {
    let model = demo();
    let betas: Vec<f32> =
        (0..10usize).map(|i| if i.is_multiple_of(2) { MAX_BETA } else { -MAX_BETA }).collect();
    let mut ch = Character::new(Arc::clone(&model), &betas).unwrap();
    for t in 0..8 {
        let (pose, transl) = extreme_frame(t);
        ch.step(&pose, &transl).unwrap();
        assert_finite(&mut ch, &format!("single step, frame {t}"));
    }
    assert!(ch.dynamic_offsets().iter().any(|&v| v != 0.0), "the dynamics ran");

    let mut chars: Vec<Character> =
        (0..5).map(|i| Character::new(Arc::clone(&model), &betas[..i]).unwrap()).collect();
    let mut batch = Batch::new(Arc::clone(&model), chars.len());
    for t in 0..6 {
        let (mut poses, mut transls) = (Vec::new(), Vec::new());
        for i in 0..chars.len() {
            let (p, tr) = extreme_frame(t + i);
            poses.extend(p);
            transls.extend(tr);
        }
        let mut status: Vec<Option<Error>> = (0..chars.len()).map(|_| None).collect();
        assert_eq!(batch.step(&mut chars, &poses, &transls, &mut status).unwrap(), chars.len());
        for (i, c) in chars.iter_mut().enumerate() {
            assert_finite(c, &format!("batch, frame {t}, character {i}"));
        }
    }
}

/// `f` fails with an invalid-argument error naming `what` and the range, and `ch` is unchanged.
fn refused(ch: &mut Character, what: &str, f: impl FnOnce(&mut Character) -> dsnet::Result<()>) {
    let (blob, vertices) = (ch.save_state(), ch.vertices().to_vec());
    let e = f(ch).expect_err(what);
    let text = e.to_string();
    assert!(matches!(e, Error::InvalidArgument(_)), "{what}: {text}");
    assert!(text.contains(what) && text.contains("accepted range"), "{what}: {text}");
    assert_eq!(ch.save_state(), blob, "{what}: the state changed");
    assert_eq!(ch.vertices(), &vertices[..], "{what}: the outputs changed");
}

#[test]
fn inputs_beyond_the_limits_are_refused_and_change_nothing() {
    let model = demo();
    let mut ch = Character::new(Arc::clone(&model), &[0.5]).unwrap();
    let walk: Vec<f32> = (0..72).map(|i| 0.1 * (i as f32).sin()).collect();
    for _ in 0..4 {
        ch.step(&walk, &[0.0, 0.9, 0.0]).unwrap();
    }
    let mut pose = walk.clone();
    pose[40] = MAX_POSE_ANGLE * 1.001;
    refused(&mut ch, "pose", |c| c.step(&pose, &[0.0; 3]).map(drop));
    pose[40] = -3e38;
    refused(&mut ch, "pose", |c| c.step(&pose, &[0.0; 3]).map(drop));
    refused(&mut ch, "transl", |c| c.step(&walk, &[0.0, 3e38, 0.0]).map(drop));
    refused(&mut ch, "transl", |c| c.step(&walk, &[-MAX_TRANSLATION * 1.01, 0.0, 0.0]).map(drop));
    refused(&mut ch, "betas", |c| c.set_betas(&[0.0, 1e30]));
    refused(&mut ch, "betas", |c| c.set_betas(&[MAX_BETA * 1.01]));
    refused(&mut ch, "transl", |c| {
        c.pose_with_offsets(&walk, &[2e6, 0.0, 0.0], &vec![0.0; 3 * 6890]).map(drop)
    });
    assert!(Character::new(Arc::clone(&model), &[1e30]).is_err());

    // A state blob whose betas are out of range (checksum valid) is refused too.
    let mut blob = ch.save_state();
    blob[STATE_HEADER_LEN..STATE_HEADER_LEN + 4].copy_from_slice(&1e30f32.to_le_bytes());
    let end = blob.len() - STATE_CHECKSUM_LEN;
    let sum = fnv1a(FNV_OFFSET, &blob[..end]);
    blob[end..].copy_from_slice(&sum.to_le_bytes());
    refused(&mut ch, "state blob betas", |c| c.restore_state(&blob));

    // In a batch, the member out of range gets its error and keeps its state; the others step.
    let mut chars: Vec<Character> = (0..4).map(|_| ch.clone()).collect();
    let before = chars[2].save_state();
    let mut poses: Vec<f32> = walk.iter().cycle().take(4 * 72).copied().collect();
    poses[2 * 72 + 5] = 5e4;
    let mut status: Vec<Option<Error>> = (0..4).map(|_| None).collect();
    let stepped = Batch::new(model, 4).step(&mut chars, &poses, &[0.0; 12], &mut status).unwrap();
    assert_eq!(stepped, 3);
    let e = status[2].as_ref().expect("member 2 refused").to_string();
    assert!(e.contains("pose") && e.contains("accepted range"), "{e}");
    assert_eq!(chars[2].save_state(), before);
}
