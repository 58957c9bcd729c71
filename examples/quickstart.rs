//! Quick start: the embedded demo body with the embedded demo dynamics (or files given on the
//! command line) through a short motion — a walk with a jump — printing per-frame timing of the
//! full step (SMPL + dynamics), the kernel level in use and the largest dynamic offset.
//!
//! Run: `cargo run --release --example quickstart [-- OPTIONS]`
//!
//! Options:
//! - `--body PATH`: a `*.body.safetensors` file (default: the embedded demo body);
//! - `--dynamics PATH|demo|demo-z100|none`: a `*.dsnet.safetensors` file made for the body, an
//!   embedded demo dynamics model (with the demo body), or none (plain SMPL); default `demo`;
//! - `--frames N`: frames to run (default 240, 4 s at 60 fps).
//!
//! The kernel level is the best the CPU has unless `DSNET_ISA` (scalar, avx2, avx512, neon) says
//! otherwise.

use dsnet::character::Character;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::model::{Model, ModelParams};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

const FPS: f32 = 60.0;

/// Where the jump happens (seconds): crouch, flight, landing.
const JUMP_START: f32 = 2.0;
const JUMP_FLIGHT: f32 = 2.25;
const JUMP_LAND: f32 = 2.75;
const JUMP_END: f32 = 3.0;
/// Jump height (metres).
const JUMP_HEIGHT: f32 = 0.35;

/// Command-line options.
struct Options {
    body: Option<PathBuf>,
    dynamics: Option<String>,
    frames: usize,
}

fn usage() -> String {
    "usage: quickstart [--body PATH] [--dynamics PATH|demo|demo-z100|none] [--frames N]".into()
}

fn parse_args() -> Result<Options, String> {
    let mut options = Options { body: None, dynamics: Some("demo".into()), frames: 240 };
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut value = || args.next().ok_or_else(|| format!("{arg} needs a value\n{}", usage()));
        match arg.as_str() {
            "--body" => options.body = Some(PathBuf::from(value()?)),
            "--dynamics" => {
                let v = value()?;
                options.dynamics = if v == "none" { None } else { Some(v) };
            }
            "--frames" => {
                let v = value()?;
                options.frames = v
                    .parse()
                    .ok()
                    .filter(|&n| n > 0)
                    .ok_or_else(|| format!("--frames {v}: expected a positive count"))?;
            }
            "-h" | "--help" => return Err(usage()),
            other => return Err(format!("unknown argument {other}\n{}", usage())),
        }
    }
    Ok(options)
}

/// Loads the model the options name.
fn load(options: &Options) -> dsnet::Result<Model> {
    let params = ModelParams::default();
    match (&options.body, options.dynamics.as_deref()) {
        (None, Some(name)) if DemoLatent::from_name(name).is_some() => Model::demo_with_dynamics(
            DemoLatent::from_name(name).unwrap_or(DemoLatent::Z8),
            &params,
        ),
        (body, dynamics) => {
            let dynamics = dynamics.map(PathBuf::from);
            Model::load(body.as_deref(), dynamics.as_deref(), &params)
        }
    }
}

/// The motion at time `t`: a walk on SMPL's joint indices (hips and knees swing, arms
/// counter-swing, every joint sways a little as in captured motion, so every pose blend shape
/// row is used), with a jump: a crouch, a flight along a parabola and a landing.
fn motion(t: f32, num_joints: usize, pose: &mut [f32], transl: &mut [f32; 3]) {
    for (i, p) in pose.iter_mut().enumerate() {
        *p = 0.05 * (3.0 * t + 0.9 * i as f32).sin();
    }
    let set = |pose: &mut [f32], j: usize, axis: usize, v: f32| {
        if j < num_joints {
            pose[3 * j + axis] += v;
        }
    };
    let jumping = (JUMP_START..JUMP_END).contains(&t);
    // Walk: its swing fades out during the jump.
    let swing = if jumping { 0.0 } else { 1.0 };
    let s = swing * (2.0 * std::f32::consts::PI * t).sin();
    set(pose, 1, 0, 0.5 * s); // left_hip about x
    set(pose, 2, 0, -0.5 * s); // right_hip
    set(pose, 4, 0, 0.6 * (0.5 + 0.5 * s) * swing); // left_knee bends
    set(pose, 5, 0, 0.6 * (0.5 - 0.5 * s) * swing); // right_knee
    set(pose, 16, 0, -0.4 * s); // left_shoulder counter-swing
    set(pose, 17, 0, 0.4 * s); // right_shoulder
    set(pose, 18, 1, -0.3); // elbows slightly bent
    set(pose, 19, 1, 0.3);
    set(pose, 3, 1, 0.1 * s); // spine twist
    set(pose, 15, 1, -0.05 * s); // head counter-twist

    // Jump: crouch (hips and knees bend, the root sinks), fly (legs extend, arms up), land (bend
    // again), stand up.
    let mut height = 0.0;
    if jumping {
        let crouch = if t < JUMP_FLIGHT {
            ((t - JUMP_START) / (JUMP_FLIGHT - JUMP_START)).min(1.0)
        } else if t >= JUMP_LAND {
            1.0 - (t - JUMP_LAND) / (JUMP_END - JUMP_LAND)
        } else {
            0.0
        };
        let bend = 0.9 * crouch;
        for hip in [1, 2] {
            set(pose, hip, 0, -bend);
        }
        for knee in [4, 5] {
            set(pose, knee, 0, 2.0 * bend);
        }
        for ankle in [7, 8] {
            set(pose, ankle, 0, -bend);
        }
        if (JUMP_FLIGHT..JUMP_LAND).contains(&t) {
            let u = (t - JUMP_FLIGHT) / (JUMP_LAND - JUMP_FLIGHT);
            height = 4.0 * JUMP_HEIGHT * u * (1.0 - u);
            set(pose, 16, 2, -1.2 * (1.0 - (2.0 * u - 1.0).abs())); // arms swing up
            set(pose, 17, 2, 1.2 * (1.0 - (2.0 * u - 1.0).abs()));
        }
        height -= 0.25 * bend;
    }
    // Forward at 1.2 m/s while walking, slower through the jump.
    let forward = 1.2 * t.min(JUMP_START)
        + 0.8 * (t.clamp(JUMP_START, JUMP_END) - JUMP_START)
        + 1.2 * (t - JUMP_END).max(0.0);
    *transl = [0.0, height, forward];
}

/// The `p` quantile (0..=1) of sorted values.
fn quantile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let options = match parse_args() {
        Ok(options) => options,
        Err(message) => {
            eprintln!("{message}");
            std::process::exit(2);
        }
    };
    let t0 = Instant::now();
    let model = Arc::new(load(&options)?);
    let load_time = t0.elapsed();
    println!(
        "body: {} ({} vertices, {} joints, {} triangles, {} shape coefficients)",
        options.body.as_ref().map_or("embedded demo body".into(), |p| p.display().to_string()),
        model.num_vertices(),
        model.num_joints(),
        model.num_faces(),
        model.num_betas(),
    );
    println!(
        "dynamics: {} (latent {}, {} input features), loaded in {:.1} ms; kernels: {}",
        options.dynamics.as_deref().unwrap_or("none (plain SMPL)"),
        model.latent_width(),
        model.feature_width(),
        load_time.as_secs_f64() * 1e3,
        model.kernels().isa(),
    );

    let mut character = Character::new(model.clone(), &[0.8, -0.4])?;
    let mut pose = vec![0.0f32; 3 * model.num_joints()];
    let mut transl = [0.0f32; 3];
    let frames = options.frames;
    let mut times = Vec::with_capacity(frames);
    let mut largest = (0.0f32, 0usize, 0usize); // (|offset| m, frame, vertex)
    let mut lowest = f32::INFINITY;
    for frame in 0..frames {
        let t = frame as f32 / FPS;
        motion(t, model.num_joints(), &mut pose, &mut transl);
        let start = Instant::now();
        let vertices = character.step(&pose, &transl)?;
        times.push(start.elapsed().as_secs_f64() * 1e6);
        lowest =
            lowest.min(vertices.iter().skip(1).step_by(3).fold(f32::INFINITY, |a, &b| a.min(b)));
        for (v, d) in character.dynamic_offsets().chunks_exact(3).enumerate() {
            let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            if norm > largest.0 {
                largest = (norm, frame, v);
            }
        }
    }
    times.sort_by(|a, b| a.total_cmp(b));
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    let what = if frames as f32 / FPS > JUMP_START {
        format!("a walk with a {JUMP_HEIGHT} m jump at {JUMP_START} s")
    } else {
        "a walk".to_string()
    };
    println!(
        "{frames} frames at {FPS} fps ({what}): per-frame full step median {:.1} us, p95 {:.1} us, \
         mean {mean:.1} us, min {:.1} us, max {:.1} us (first frame included)",
        quantile(&times, 0.5),
        quantile(&times, 0.95),
        times[0],
        times[times.len() - 1],
    );
    if model.has_dynamics() {
        println!(
            "largest dynamic offset: {:.2} cm (vertex {}, frame {}, t = {:.2} s)",
            100.0 * largest.0,
            largest.2,
            largest.1,
            largest.1 as f32 / FPS
        );
    }
    println!(
        "last frame: root joint at {:?}, lowest vertex y over the motion {lowest:.3} m",
        &character.joints()[..3]
    );
    Ok(())
}
