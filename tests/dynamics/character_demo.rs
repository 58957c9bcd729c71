//! Characters of the embedded demo model (demo body + demo dynamics at full size): the model
//! loads through the dynamics file bytes, its identity equals that of the written file, the
//! research start-up gives plain SMPL for frames 0 and 1, then centimetre-sized offsets that
//! stay bounded over a walk, and a state blob saved mid-walk continues bit for bit.

use dsnet::character::Character;
use dsnet::demo::dynamics::{demo_dynamics_bytes, DemoLatent};
use dsnet::model::{Model, ModelParams};
use std::sync::Arc;

/// A walk-like pose for frame `t` at 60 fps: every body joint sways (axis-angle, radians).
fn walk_pose(t: usize) -> Vec<f32> {
    let phase = t as f32 / 60.0 * std::f32::consts::TAU * 1.2;
    (0..72)
        .map(|i| {
            let joint = i / 3;
            let amp = if joint == 0 { 0.05 } else { 0.25 };
            amp * (phase + 0.7 * i as f32).sin()
        })
        .collect()
}

fn walk_transl(t: usize) -> [f32; 3] {
    [0.0, 0.02 * (t as f32 * 0.2).sin(), 1.4 * t as f32 / 60.0]
}

#[test]
fn demo_dynamics_character_walks() {
    let params = ModelParams::default();
    let model = Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &params).unwrap());
    assert!(model.has_dynamics());
    assert_eq!((model.num_vertices(), model.feature_width(), model.latent_width()), (6890, 204, 8));
    let from_file =
        Model::from_bytes(None, Some(&demo_dynamics_bytes(DemoLatent::Z8)), &params).unwrap();
    assert_eq!(from_file.identity(), model.identity());
    let plain = Arc::new(Model::demo());
    assert_ne!(plain.identity(), model.identity());

    let mut ch = Character::new(Arc::clone(&model), &[0.5, -0.5]).unwrap();
    let mut smpl = Character::new(plain, &[0.5, -0.5]).unwrap();
    let mut largest = 0.0f32;
    let mut saved = None;
    let mut expected = Vec::new();
    let mut stepping = std::time::Duration::ZERO;
    for t in 0..120 {
        let start = std::time::Instant::now();
        ch.step(&walk_pose(t), &walk_transl(t)).unwrap();
        stepping += start.elapsed();
        smpl.step(&walk_pose(t), &walk_transl(t)).unwrap();
        assert_eq!(ch.joints(), smpl.joints(), "frame {t}: joints from the shaped template");
        if t < 2 {
            assert_eq!(ch.vertices(), smpl.vertices(), "frame {t}: plain SMPL in start-up");
            continue;
        }
        let m = ch.dynamic_offsets().iter().fold(0.0f32, |m, d| m.max(d.abs()));
        assert!(m.is_finite() && m > 1e-4, "frame {t}: offsets {m}");
        largest = largest.max(m);
        if t == 60 {
            saved = Some(ch.save_state());
        }
        if t > 60 && t <= 70 {
            expected.push(ch.vertices().to_vec());
        }
    }
    // Informational only (this is not a benchmark: debug builds, a shared machine).
    println!(
        "demo dynamics: largest dynamic offset over the walk {largest:.4} m; mean step {:.3} ms ({:?})",
        stepping.as_secs_f64() * 1e3 / 120.0,
        model.kernels().isa()
    );
    assert!(largest < 0.2, "offsets stay bounded (centimetre-sized): {largest}");

    let mut restored = Character::new(Arc::clone(&model), &[]).unwrap();
    restored.restore_state(&saved.unwrap()).unwrap();
    for (i, t) in (61..=70).enumerate() {
        assert_eq!(restored.step(&walk_pose(t), &walk_transl(t)).unwrap(), &expected[i][..]);
    }

    // The z = 100 variant is another model: its blobs are not exchangeable.
    let z100 = Arc::new(Model::demo_with_dynamics(DemoLatent::Z100, &params).unwrap());
    assert_eq!(z100.latent_width(), 100);
    let mut other = Character::new(z100, &[]).unwrap();
    let e = other.restore_state(&restored.save_state()).unwrap_err().to_string();
    assert!(e.contains("another model"), "{e}");
}
