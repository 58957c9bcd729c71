//! Soak run: one character of the embedded demo model (demo body + `"demo"` dynamics) driven
//! through random but bounded motion for many frames with `Character::advance`, checking that
//! nothing drifts over a long session (docs/RELIABILITY.md "Soak").
//!
//! Motion: every joint's axis-angle components move within human joint limits ([`LIMITS`]),
//! each a phase-continuous oscillation whose frequency random-walks between 0.1 and 3 Hz (peak
//! angular speeds up to ~20 rad/s); the root runs at speeds up to a sprint (10 m/s) with
//! turning; engine time steps are random (240 to 20 fps, with occasional hitches up to 0.5 s);
//! about every 3,000 frames a random teleport (up to 10 km away, with the root yaw shifted by
//! a multiple of 2 pi) and new betas (up to +-5 sigma).
//!
//! Checks (the run fails with exit status 1 on any):
//! - every output (vertices, joints, dynamic offsets) is finite, every frame;
//! - every dynamic offset component is within [`OFFSET_BOUND`] metres;
//! - resident memory (`/proc/self/statm`, sampled every 10,000 frames) after the first window
//!   grows by at most [`RSS_SLACK_KB`];
//! - per-frame time does not drift: the median of the last window is at most [`DRIFT_RATIO`]
//!   times the smallest window median (loose: the machine may be shared).
//!
//! Run: `cargo run --release --example soak -- [FRAMES] [SEED]` (default 20,000 frames, seed 1).

use dsnet::character::Character;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::model::{Model, ModelParams};
use std::f32::consts::PI;
use std::sync::Arc;
use std::time::Instant;

/// Largest dynamic offset component accepted, metres (the demo's offsets are centimetres).
const OFFSET_BOUND: f32 = 0.25;
/// Resident-memory growth accepted after the first window, KiB.
const RSS_SLACK_KB: i64 = 1024;
/// Accepted ratio of the last window's median frame time to the smallest window median.
const DRIFT_RATIO: f64 = 3.0;
/// Frames per sample window.
const WINDOW: usize = 10_000;

/// Per SMPL joint: (centre, amplitude) of each axis-angle component, radians; the range is
/// centre +- amplitude. Roughly human: knees and elbows bend one way, the root yaws freely.
const LIMITS: [[(f32, f32); 3]; 24] = [
    [(0.0, 0.4), (0.0, PI), (0.0, 0.3)], // pelvis (root orientation)
    [(-0.5, 1.1), (0.0, 0.5), (0.1, 0.6)], // left hip
    [(-0.5, 1.1), (0.0, 0.5), (-0.1, 0.6)], // right hip
    [(0.1, 0.4), (0.0, 0.4), (0.0, 0.3)], // spine1
    [(1.2, 1.2), (0.0, 0.1), (0.0, 0.1)], // left knee (0 .. 2.4 flexion)
    [(1.2, 1.2), (0.0, 0.1), (0.0, 0.1)], // right knee
    [(0.1, 0.3), (0.0, 0.3), (0.0, 0.2)], // spine2
    [(0.1, 0.6), (0.0, 0.3), (0.0, 0.4)], // left ankle
    [(0.1, 0.6), (0.0, 0.3), (0.0, 0.4)], // right ankle
    [(0.1, 0.3), (0.0, 0.3), (0.0, 0.2)], // spine3
    [(0.0, 0.3), (0.0, 0.1), (0.0, 0.1)], // left foot
    [(0.0, 0.3), (0.0, 0.1), (0.0, 0.1)], // right foot
    [(0.0, 0.6), (0.0, 0.7), (0.0, 0.4)], // neck
    [(0.0, 0.3), (0.0, 0.3), (0.0, 0.3)], // left collar
    [(0.0, 0.3), (0.0, 0.3), (0.0, 0.3)], // right collar
    [(0.0, 0.5), (0.0, 0.6), (0.0, 0.4)], // head
    [(0.0, 1.2), (0.0, 1.2), (-0.6, 1.5)], // left shoulder
    [(0.0, 1.2), (0.0, 1.2), (0.6, 1.5)], // right shoulder
    [(0.0, 0.1), (-1.2, 1.2), (0.0, 0.1)], // left elbow (0 .. 2.4 flexion)
    [(0.0, 0.1), (1.2, 1.2), (0.0, 0.1)], // right elbow
    [(0.0, 0.8), (0.0, 0.4), (0.0, 0.8)], // left wrist
    [(0.0, 0.8), (0.0, 0.4), (0.0, 0.8)], // right wrist
    [(0.0, 0.3), (0.0, 0.3), (0.0, 0.3)], // left hand
    [(0.0, 0.3), (0.0, 0.3), (0.0, 0.3)], // right hand
];

/// splitmix64.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// Resident set size in KiB (Linux), 0 elsewhere.
fn rss_kb() -> i64 {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap_or_default();
    let pages: i64 = statm.split_whitespace().nth(1).and_then(|p| p.parse().ok()).unwrap_or(0);
    pages * 4
}

fn fail(msg: String) -> ! {
    eprintln!("soak: FAILED: {msg}");
    std::process::exit(1);
}

fn main() {
    let mut args = std::env::args().skip(1);
    let frames: usize = args.next().map_or(20_000, |a| a.parse().expect("FRAMES"));
    let seed: u64 = args.next().map_or(1, |a| a.parse().expect("SEED"));
    let mut rng = Rng(seed);

    let model =
        Model::demo_with_dynamics(DemoLatent::Z8, &ModelParams::default()).expect("the demo model");
    let model = Arc::new(model);
    let j = model.num_joints();
    assert_eq!(j, LIMITS.len(), "the demo body has the SMPL joints");
    let mut ch = Character::new(Arc::clone(&model), &[0.0; 10]).expect("a character");

    // Motion state: a phase and a frequency per pose component; the root's position, heading
    // and speed.
    let mut phase: Vec<f64> = (0..3 * j).map(|_| rng.range(0.0, 6.3)).collect();
    let mut freq: Vec<f64> = (0..3 * j).map(|_| rng.range(0.1, 3.0)).collect();
    let (mut pos, mut heading, mut speed) = ([0.0f64, 0.9, 0.0], 0.0f64, 1.5f64);
    let mut yaw_turns = 0.0f32;
    let mut pose = vec![0f32; 3 * j];
    let mut times = vec![0f64; WINDOW];
    let (mut rss_first, mut medians) = (None::<i64>, Vec::new());
    let (mut max_offset, mut teleports, mut hitches) = (0f32, 0usize, 0usize);
    let start = Instant::now();
    println!(
        "soak: {frames} frames of the demo model (kernel level {}), seed {seed}",
        model.kernels().isa().name()
    );
    println!(
        "{:>9} {:>10} {:>12} {:>12} {:>14}",
        "frame", "rss KiB", "median us", "p99 us", "max |offset| m"
    );

    for f in 0..frames {
        let dt = if rng.unit() < 0.002 {
            hitches += 1;
            rng.range(0.1, 0.5)
        } else {
            [1.0 / 240.0, 1.0 / 144.0, 1.0 / 90.0, 1.0 / 60.0, 1.0 / 30.0, 1.0 / 20.0]
                [(rng.next() % 6) as usize]
                * rng.range(0.9, 1.1)
        };
        for (i, p) in pose.iter_mut().enumerate() {
            freq[i] = (freq[i] + rng.range(-0.05, 0.05)).clamp(0.1, 3.0);
            phase[i] = (phase[i] + 2.0 * std::f64::consts::PI * freq[i] * dt) % 1e6;
            let (c, a) = LIMITS[i / 3][i % 3];
            *p = c + a * phase[i].sin() as f32;
        }
        pose[1] += yaw_turns * 2.0 * PI; // the same rotation, many turns away
        heading += rng.range(-1.0, 1.0) * dt;
        speed = (speed + rng.range(-4.0, 4.0) * dt).clamp(0.0, 10.0);
        pos[0] += speed * heading.cos() * dt;
        pos[2] += speed * heading.sin() * dt;
        pos[1] = 0.9 + 0.05 * (phase[0] * 2.0).sin();

        let t0 = Instant::now();
        let result = if rng.unit() < 1.0 / 3000.0 {
            teleports += 1;
            pos = [rng.range(-1e4, 1e4), 0.9, rng.range(-1e4, 1e4)];
            yaw_turns = (rng.next() % 5) as f32 - 2.0;
            let betas: Vec<f32> = (0..10).map(|_| rng.range(-5.0, 5.0) as f32).collect();
            ch.set_betas(&betas).expect("betas within +-5");
            let transl = pos.map(|x| x as f32);
            ch.teleport(&pose, &transl).map(|_| ())
        } else {
            ch.advance(&pose, &pos.map(|x| x as f32), dt).map(|_| ())
        };
        times[f % WINDOW] = t0.elapsed().as_secs_f64();
        if let Err(e) = result {
            fail(format!("frame {f}: {e}"));
        }
        if !ch.vertices().iter().chain(ch.joints()).all(|x| x.is_finite()) {
            fail(format!("frame {f}: a non-finite vertex or joint"));
        }
        for &o in ch.dynamic_offsets() {
            if !o.is_finite() || o.abs() > OFFSET_BOUND {
                fail(format!("frame {f}: dynamic offset {o} beyond {OFFSET_BOUND} m"));
            }
            max_offset = max_offset.max(o.abs());
        }

        if (f + 1) % WINDOW == 0 || f + 1 == frames {
            let n = f % WINDOW + 1;
            let w = &mut times[..n];
            w.sort_unstable_by(f64::total_cmp);
            let (median, p99) = (w[n / 2] * 1e6, w[(n * 99 / 100).min(n - 1)] * 1e6);
            let rss = rss_kb();
            println!("{:>9} {rss:>10} {median:>12.0} {p99:>12.0} {max_offset:>14.4}", f + 1);
            if n == WINDOW {
                medians.push(median);
            }
            match rss_first {
                None => rss_first = Some(rss),
                Some(first) if rss - first > RSS_SLACK_KB => fail(format!(
                    "resident memory grew by {} KiB since frame {WINDOW}",
                    rss - first
                )),
                Some(_) => {}
            }
        }
    }
    let secs = start.elapsed().as_secs_f64();
    println!(
        "soak: {frames} frames in {secs:.1} s ({:.0} us/frame incl. checks), {teleports} teleports, \
         {hitches} hitches, max |offset| {max_offset:.4} m (bound {OFFSET_BOUND} m)",
        secs * 1e6 / frames as f64
    );
    if let (Some(&last), Some(&best)) =
        (medians.last(), medians.iter().min_by(|a, b| a.total_cmp(b)))
    {
        if last > DRIFT_RATIO * best {
            fail(format!("per-frame time drifted: last median {last:.0} us vs best {best:.0} us"));
        }
    }
    println!("soak: passed");
}
