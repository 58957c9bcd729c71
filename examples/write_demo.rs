//! Writes the embedded demo body and the demo dynamics model as files, so that other tools (the
//! Python binding, the C API, an engine) can load them by path.
//!
//! Run: `cargo run --release --example write_demo -- BODY_OUT DYNAMICS_OUT [demo|demo-z100]`
//! (defaults: `demo.body.safetensors`, `demo.dsnet.safetensors`, `demo`).

use dsnet::demo::body::demo_body;
use dsnet::demo::dynamics::{demo_dynamics_bytes, demo_hierarchy, DemoLatent};
use dsnet::dynamics::DynamicsModel;
use std::process::ExitCode;
use std::time::Instant;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() > 3 || args.iter().any(|a| a == "-h" || a == "--help") {
        eprintln!("usage: write_demo [BODY_OUT [DYNAMICS_OUT [demo|demo-z100]]]");
        return ExitCode::FAILURE;
    }
    let body_path = args.first().map_or("demo.body.safetensors", String::as_str);
    let dyn_path = args.get(1).map_or("demo.dsnet.safetensors", String::as_str);
    let variant = args.get(2).map_or("demo", String::as_str);
    let Some(latent) = DemoLatent::from_name(variant) else {
        eprintln!("write_demo: unknown demo dynamics `{variant}` (expected demo or demo-z100)");
        return ExitCode::FAILURE;
    };

    let start = Instant::now();
    let body = demo_body();
    let body_bytes = body.to_bytes();
    let body_time = start.elapsed();
    // Timings (the body is cached by now, so these are the hierarchy and the whole dynamics).
    let mut hierarchy_time = std::time::Duration::MAX;
    for _ in 0..5 {
        let start = Instant::now();
        let hierarchy = demo_hierarchy();
        hierarchy_time = hierarchy_time.min(start.elapsed());
        if let Err(e) = hierarchy {
            eprintln!("write_demo: the demo mesh hierarchy failed: {e}");
            return ExitCode::FAILURE;
        }
    }
    let start = Instant::now();
    let dyn_bytes = demo_dynamics_bytes(latent);
    let dyn_time = start.elapsed();
    println!(
        "mesh hierarchy {:.1} ms (best of 5); demo dynamics ({}) built in {:.1} ms (hierarchy, weights, calibration, two loads)",
        hierarchy_time.as_secs_f64() * 1e3,
        latent.name(),
        dyn_time.as_secs_f64() * 1e3
    );

    // Check what is written loads and fits, as a user's loader will see it.
    if let Err(e) = DynamicsModel::from_bytes(&dyn_bytes).and_then(|m| m.check_body(&body)) {
        eprintln!("write_demo: the demo dynamics does not load: {e}");
        return ExitCode::FAILURE;
    }
    for (path, bytes) in [(body_path, &body_bytes), (dyn_path, &dyn_bytes)] {
        if let Err(e) = std::fs::write(path, bytes) {
            eprintln!("write_demo: cannot write {path}: {e}");
            return ExitCode::FAILURE;
        }
    }
    println!(
        "wrote {body_path} ({} bytes, built in {:.1} ms) and {dyn_path} ({} bytes)",
        body_bytes.len(),
        body_time.as_secs_f64() * 1e3,
        dyn_bytes.len()
    );
    ExitCode::SUCCESS
}
