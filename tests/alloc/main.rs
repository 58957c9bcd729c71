//! Zero allocation per frame (a counting global allocator for this binary) and the release of the
//! demo cache. Counting on every thread, and live bytes, are only sound while nothing else
//! allocates, so this binary has its own harness (`harness = false` in Cargo.toml): the tests run
//! one after the other on the main thread, and a filter argument selects tests by name.
//!
//! One test binary per area (linking 39 binaries dominated `cargo test` on 2 cores); each
//! module below was a test file of its own.

#[path = "../alloc_support/mod.rs"]
mod alloc_support;
#[path = "../capi_support/mod.rs"]
mod capi_support;

mod bake_noalloc;
mod batch_noalloc;
mod body_noalloc;
mod capi_noalloc;
mod character_noalloc;
mod demo_release;
mod dynamics_noalloc;
mod engine_mesh_noalloc;
mod hostile_alloc;

/// Every test of this binary, by harness name.
const TESTS: &[(&str, fn())] = &[
    ("bake_noalloc::bake_chunks_allocate_nothing", bake_noalloc::bake_chunks_allocate_nothing),
    (
        "batch_noalloc::batch_steps_allocate_nothing_after_warm_up",
        batch_noalloc::batch_steps_allocate_nothing_after_warm_up,
    ),
    (
        "body_noalloc::step_set_betas_and_normals_allocate_nothing",
        body_noalloc::step_set_betas_and_normals_allocate_nothing,
    ),
    (
        "body_noalloc::int8_pose_blend_shape_steps_allocate_nothing",
        body_noalloc::int8_pose_blend_shape_steps_allocate_nothing,
    ),
    (
        "body_noalloc::model_and_character_are_send_and_sync",
        body_noalloc::model_and_character_are_send_and_sync,
    ),
    (
        "capi_noalloc::c_steps_allocate_nothing_when_warm",
        capi_noalloc::c_steps_allocate_nothing_when_warm,
    ),
    (
        "character_noalloc::dynamics_character_steps_allocate_nothing",
        character_noalloc::dynamics_character_steps_allocate_nothing,
    ),
    (
        "character_noalloc::advance_and_controls_allocate_nothing",
        character_noalloc::advance_and_controls_allocate_nothing,
    ),
    (
        "character_noalloc::parallel_frames_allocate_nothing",
        character_noalloc::parallel_frames_allocate_nothing,
    ),
    (
        "character_noalloc::network_steps_allocate_nothing",
        character_noalloc::network_steps_allocate_nothing,
    ),
    (
        "demo_release::freeing_the_last_demo_model_releases_the_demo_cache",
        demo_release::freeing_the_last_demo_model_releases_the_demo_cache,
    ),
    ("dynamics_noalloc::steps_do_not_allocate", dynamics_noalloc::steps_do_not_allocate),
    (
        "engine_mesh_noalloc::engine_mesh_writes_allocate_nothing",
        engine_mesh_noalloc::engine_mesh_writes_allocate_nothing,
    ),
    (
        "hostile_alloc::hostile_headers_are_refused_before_allocating",
        hostile_alloc::hostile_headers_are_refused_before_allocating,
    ),
];

fn main() {
    let filters: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    let selected: Vec<_> = TESTS
        .iter()
        .filter(|(name, _)| filters.is_empty() || filters.iter().any(|f| name.contains(f.as_str())))
        .collect();
    println!("\nrunning {} tests", selected.len());
    let mut failed = Vec::new();
    for (name, test) in &selected {
        let ok = std::panic::catch_unwind(test).is_ok();
        println!("test {name} ... {}", if ok { "ok" } else { "FAILED" });
        if !ok {
            failed.push(*name);
        }
    }
    let filtered = TESTS.len() - selected.len();
    let passed = selected.len() - failed.len();
    let verdict = if failed.is_empty() { "ok" } else { "FAILED" };
    println!(
        "\ntest result: {verdict}. {passed} passed; {} failed; 0 ignored; 0 measured; {filtered} filtered out\n",
        failed.len()
    );
    if !failed.is_empty() {
        println!("failures: {}", failed.join(", "));
        std::process::exit(101);
    }
}
