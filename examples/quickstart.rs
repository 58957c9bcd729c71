//! Quick start: pose the embedded demo body (or a body file given as the first argument) through
//! a short motion and print per-frame timing.
//!
//! Run: `cargo run --release --example quickstart [-- path/to/body.safetensors]`.

use dsnet::character::Character;
use dsnet::model::{Model, ModelParams};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

const FRAMES: usize = 120;
const FPS: f32 = 60.0;

/// A simple walk cycle on SMPL's joint indices: hips and knees swing, arms counter-swing.
fn walk_pose(t: f32, num_joints: usize, pose: &mut [f32]) {
    // Every joint sways a little, as in captured motion (so every pose blend shape row is used).
    for (i, p) in pose.iter_mut().enumerate() {
        *p = 0.05 * (3.0 * t + 0.9 * i as f32).sin();
    }
    let s = (2.0 * std::f32::consts::PI * t).sin();
    let set = |pose: &mut [f32], j: usize, axis: usize, v: f32| {
        if j < num_joints {
            pose[3 * j + axis] += v;
        }
    };
    set(pose, 1, 0, 0.5 * s); // left_hip about x
    set(pose, 2, 0, -0.5 * s); // right_hip
    set(pose, 4, 0, 0.6 * (0.5 + 0.5 * s)); // left_knee bends
    set(pose, 5, 0, 0.6 * (0.5 - 0.5 * s)); // right_knee
    set(pose, 16, 0, -0.4 * s); // left_shoulder counter-swing
    set(pose, 17, 0, 0.4 * s); // right_shoulder
    set(pose, 18, 1, -0.3); // elbows slightly bent
    set(pose, 19, 1, 0.3);
    set(pose, 3, 1, 0.1 * s); // spine twist
    set(pose, 15, 1, -0.05 * s); // head counter-twist
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let body_path = std::env::args().nth(1).map(PathBuf::from);
    let t0 = Instant::now();
    let model = Arc::new(Model::load_body(body_path.as_deref(), &ModelParams::default())?);
    let load_time = t0.elapsed();
    println!(
        "body: {} ({} vertices, {} joints, {} triangles, {} shape coefficients), loaded in {:.1} ms",
        body_path.as_ref().map_or("embedded demo body".to_string(), |p| p.display().to_string()),
        model.num_vertices(),
        model.num_joints(),
        model.num_faces(),
        model.num_betas(),
        load_time.as_secs_f64() * 1e3
    );
    let mut character = Character::new(model.clone(), &[0.8, -0.4])?;
    let mut pose = vec![0.0f32; 3 * model.num_joints()];
    let mut times = Vec::with_capacity(FRAMES);
    let mut lowest = f32::INFINITY;
    for frame in 0..FRAMES {
        let t = frame as f32 / FPS;
        walk_pose(t, model.num_joints(), &mut pose);
        let transl = [0.0, 0.0, 1.2 * t]; // walking forward at 1.2 m/s
        let start = Instant::now();
        let vertices = character.step(&pose, &transl)?;
        times.push(start.elapsed().as_secs_f64() * 1e6);
        lowest =
            lowest.min(vertices.iter().skip(1).step_by(3).copied().fold(f32::INFINITY, f32::min));
    }
    let normals = character.normals();
    let n0 = [normals[0], normals[1], normals[2]];
    times.sort_by(|a, b| a.total_cmp(b));
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    let pct = |p: f64| times[((times.len() - 1) as f64 * p).round() as usize];
    println!(
        "{FRAMES} frames: per-frame SMPL forward  mean {mean:.1} us, median {:.1} us, p95 {:.1} us, min {:.1} us, max {:.1} us",
        pct(0.5),
        pct(0.95),
        times[0],
        times[times.len() - 1]
    );
    println!(
        "last frame: root joint at {:?}, lowest vertex y over the motion {lowest:.3} m, normal of vertex 0 {n0:?}",
        &character.joints()[..3]
    );
    Ok(())
}
