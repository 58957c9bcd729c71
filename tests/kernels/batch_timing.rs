//! Batch timing (ignored by default; run in release on an idle machine):
//! `cargo test --release --test kernels batch_timing -- --ignored --nocapture`.
//! Prints the median time per batch step of the demo model (z8, full size) for batches of 8 and
//! 64 characters on 1 and 2 threads, characters per second and the per-character cost; it asserts
//! nothing about speed (benches/ hold the criterion numbers).

use dsnet::batch::Batch;
use dsnet::character::Character;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::model::{Model, ModelParams};
use dsnet::Error;
use std::sync::Arc;
use std::time::Instant;

#[test]
#[ignore = "timing; run in release with --ignored --nocapture"]
fn batch_timing_demo() {
    let threads_list: Vec<usize> = std::env::var("DSNET_BATCH_THREADS")
        .map(|v| v.split(',').filter_map(|s| s.trim().parse().ok()).collect())
        .unwrap_or_else(|_| vec![1, 2]);
    for &threads in &threads_list {
        let params = ModelParams { threads, ..Default::default() };
        let model = Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &params).unwrap());
        let j = model.num_joints();
        // DSNET_BATCH_SIZES="1,8" limits the sizes (e.g. for profiling).
        let sizes: Vec<usize> = std::env::var("DSNET_BATCH_SIZES")
            .map(|v| v.split(',').filter_map(|s| s.trim().parse().ok()).collect())
            .unwrap_or_else(|_| vec![1, 8, 64]);
        for &n in &sizes {
            let mut chars: Vec<Character> = (0..n)
                .map(|c| Character::new(Arc::clone(&model), &[0.1 * c as f32]).unwrap())
                .collect();
            let mut batch = Batch::new(Arc::clone(&model), n);
            let mut status: Vec<Option<Error>> = (0..n).map(|_| None).collect();
            let frame = |t: usize| {
                let p: Vec<f32> = (0..n * 3 * j)
                    .map(|i| 0.3 * ((i as f32) * 0.37 + 0.05 * t as f32).sin())
                    .collect();
                let tr: Vec<f32> = (0..n * 3).map(|i| 0.001 * (i + t) as f32).collect();
                (p, tr)
            };
            let frames: Vec<_> = (0..16).map(frame).collect();
            for (p, t) in &frames[..4] {
                batch.step(&mut chars, p, t, &mut status).unwrap();
            }
            // Interleaved with the same frames stepped one character at a time (other characters
            // of the same model), so that a shared, loaded machine slows both alike.
            let mut singles: Vec<Character> = (0..n)
                .map(|c| Character::new(Arc::clone(&model), &[0.1 * c as f32]).unwrap())
                .collect();
            for (p, t) in &frames[..4] {
                for (i, c) in singles.iter_mut().enumerate() {
                    c.step(&p[i * 3 * j..(i + 1) * 3 * j], &t[3 * i..3 * i + 3]).unwrap();
                }
            }
            let reps = if n == 64 { 12 } else { 40 };
            let (mut times, mut single_times) = (Vec::new(), Vec::new());
            for r in 0..reps {
                let (p, t) = &frames[4 + r % 12];
                let start = Instant::now();
                batch.step(&mut chars, p, t, &mut status).unwrap();
                times.push(start.elapsed().as_secs_f64());
                let start = Instant::now();
                for (i, c) in singles.iter_mut().enumerate() {
                    c.step(&p[i * 3 * j..(i + 1) * 3 * j], &t[3 * i..3 * i + 3]).unwrap();
                }
                single_times.push(start.elapsed().as_secs_f64());
            }
            times.sort_by(f64::total_cmp);
            single_times.sort_by(f64::total_cmp);
            let med = times[times.len() / 2];
            let single = single_times[single_times.len() / 2];
            println!(
                "demo z8, {threads} thread(s), batch {n:>2}: {:8.3} ms per step, {:6.3} ms per character (wall; {:6.3} ms of core time), {:6.0} characters/s = {:5.1} at 60 fps; {n} single steps {:8.3} ms ({:6.3} ms each)",
                med * 1e3,
                med * 1e3 / n as f64,
                med * 1e3 * threads as f64 / n as f64,
                n as f64 / med,
                n as f64 / med / 60.0,
                single * 1e3,
                single * 1e3 / n as f64
            );
        }
    }
}

/// CPU time of this process so far (all threads), in ms, from /proc (Linux; `None` elsewhere).
/// On a shared, loaded machine the CPU time a step takes is much steadier than its wall time.
fn process_cpu_ms() -> Option<f64> {
    let mut total = 0u64;
    for task in std::fs::read_dir("/proc/self/task").ok()? {
        let stat = std::fs::read_to_string(task.ok()?.path().join("schedstat")).ok()?;
        total += stat.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(total as f64 * 1e-6)
}

/// Batch steps only, for profilers and A/B runs of two builds:
/// `DSNET_BATCH_SIZES=64 DSNET_BATCH_THREADS=1 DSNET_BATCH_STEPS=60 cargo test --release
/// --test kernels batch_timing -- --ignored --nocapture batch_steps_only` prints, per size and thread
/// count, the median, quartiles and minimum wall time per step (per character) and the median
/// CPU time per character (all threads; on a loaded machine the steadier number for A/B runs).
#[test]
#[ignore = "timing; run in release with --ignored --nocapture"]
fn batch_steps_only() {
    let list = |var: &str, default: &[usize]| -> Vec<usize> {
        std::env::var(var)
            .map(|v| v.split(',').filter_map(|s| s.trim().parse().ok()).collect())
            .unwrap_or_else(|_| default.to_vec())
    };
    let steps = list("DSNET_BATCH_STEPS", &[40])[0].max(1);
    for &threads in &list("DSNET_BATCH_THREADS", &[1, 2]) {
        let params = ModelParams { threads, ..Default::default() };
        let model = Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &params).unwrap());
        let j = model.num_joints();
        for &n in &list("DSNET_BATCH_SIZES", &[64]) {
            let mut chars: Vec<Character> = (0..n)
                .map(|c| Character::new(Arc::clone(&model), &[0.1 * c as f32]).unwrap())
                .collect();
            let mut batch = Batch::new(Arc::clone(&model), n);
            let mut status: Vec<Option<Error>> = (0..n).map(|_| None).collect();
            let frames: Vec<(Vec<f32>, Vec<f32>)> = (0..16)
                .map(|t| {
                    let p = (0..n * 3 * j)
                        .map(|i| 0.3 * ((i as f32) * 0.37 + 0.05 * t as f32).sin())
                        .collect();
                    (p, (0..n * 3).map(|i| 0.001 * (i + t) as f32).collect())
                })
                .collect();
            for (p, t) in &frames[..4] {
                batch.step(&mut chars, p, t, &mut status).unwrap();
            }
            let (mut wall, mut cpu) = (Vec::new(), Vec::new());
            for r in 0..steps {
                let (p, t) = &frames[4 + r % 12];
                let cpu0 = process_cpu_ms();
                let start = Instant::now();
                batch.step(&mut chars, p, t, &mut status).unwrap();
                wall.push(start.elapsed().as_secs_f64() * 1e3 / n as f64);
                if let (Some(a), Some(b)) = (cpu0, process_cpu_ms()) {
                    cpu.push((b - a) / n as f64);
                }
            }
            wall.sort_by(f64::total_cmp);
            cpu.sort_by(f64::total_cmp);
            let q = |v: &[f64], f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
            println!(
                "steps-only demo z8, {threads} thread(s), batch {n:>2}, per character: wall median {:6.3} ms (q1 {:6.3}, q3 {:6.3}, min {:6.3}); CPU median {:6.3} ms",
                q(&wall, 0.5),
                q(&wall, 0.25),
                q(&wall, 0.75),
                q(&wall, 0.0),
                if cpu.is_empty() { f64::NAN } else { q(&cpu, 0.5) },
            );
        }
    }
}
