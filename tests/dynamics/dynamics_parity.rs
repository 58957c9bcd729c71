//! Parity through the dynamics file format: the exported `*.dsnet.safetensors` fixtures (written
//! by `python -m dsnet.export`) loaded with `DynamicsModel` and streamed one frame at a time,
//! against the independent golden references.
//!
//! Tolerances (golden README): 1e-5 absolute on latents and network outputs, 1e-5 m on offsets,
//! features within 1e-5 of each block's largest magnitude (the research code computed them in
//! float32).

use crate::dyn_support;

use dsnet::body::BodyModel;
use dsnet::dynamics::{DynamicsModel, DynamicsState, InputSpec};
use dsnet::features::Startup;
use dsnet::kernels::{Isa, Kernels};
use dyn_support::{max_abs_diff, Fixture};
use std::path::PathBuf;

/// The kernel levels this host has (scalar first).
fn levels() -> Vec<Kernels> {
    Isa::ALL.into_iter().filter_map(|i| Kernels::for_isa(i).ok()).collect()
}

fn fixture_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

#[test]
fn research_small_streams_frames_0_to_39() {
    let model = DynamicsModel::load(fixture_path("research_small.dsnet.safetensors")).unwrap();
    assert_eq!(model.startup(), Startup::Research);
    assert_eq!(model.input_width(), 204);
    assert_eq!(model.output_width(), 3 * 572);
    let body = BodyModel::load(fixture_path("research_small.body.safetensors")).unwrap();
    model.check_body(&body).unwrap();
    // Another rest shape with the same mesh, another mesh with the same vertex count, and a body
    // of another size are all refused with a message saying which.
    let mut moved = body.clone();
    moved.template[0] += 1e-3;
    let e = model.check_body(&moved).unwrap_err().to_string();
    assert!(e.contains("rest shape"), "{e}");
    let mut remeshed = body.clone();
    remeshed.triangles[0] =
        [remeshed.triangles[0][0], remeshed.triangles[1][1], remeshed.triangles[2][2]];
    let e = model.check_body(&remeshed).unwrap_err().to_string();
    assert!(e.contains("another mesh"), "{e}");
    let demo = dsnet::demo::body::demo_body();
    let e = model.check_body(&demo).unwrap_err().to_string();
    assert!(e.contains("572 vertices") && e.contains(&demo.num_vertices().to_string()), "{e}");

    let cases = Fixture::open("research_small.cases.safetensors");
    let poses = cases.f32("poses", &[40, 72]);
    let transl = cases.f32("transl", &[40, 3]);
    let betas = cases.f32("betas", &[10]);
    let features = cases.f64("features", &[38, 204]);
    let latents = cases.f64("latents", &[38, 8]);
    let offsets = cases.f64("offsets", &[38, 572, 3]);

    // Every kernel level this host has.
    for k in levels() {
        let mut state = model.new_state();
        let mut out = vec![1.0f32; 3 * 572];
        let mut feat = vec![0.0f32; 204];
        let (mut e_feat, mut e_lat, mut e_off) = (0.0f64, 0.0f64, 0.0f64);
        for n in 0..40 {
            let produced = model
                .step(
                    &k,
                    &mut state,
                    &poses[n * 72..(n + 1) * 72],
                    &transl[n * 3..(n + 1) * 3],
                    &betas,
                    &mut out,
                )
                .unwrap();
            assert_eq!(produced, n >= 2, "frame {n}");
            if n < 2 {
                assert!(out.iter().all(|&v| v == 0.0), "start-up frames give zero offsets");
                assert!(
                    state.network().values().iter().all(|&v| v == 0.0),
                    "the network does not advance"
                );
                continue;
            }
            let f = n - 2;
            model.features(&state, &betas, &mut feat).unwrap();
            assert_eq!(feat, state.last_input());
            // Relative to each block's largest magnitude, as in tests/dynamics/features_golden.rs.
            for r in [0..66, 66..72, 72..138, 138..204] {
                let block_max = (0..38)
                    .flat_map(|g| features[g * 204 + r.start..g * 204 + r.end].iter())
                    .fold(0.0f64, |m, v| m.max(v.abs()));
                let e =
                    max_abs_diff(&feat[r.clone()], &features[f * 204 + r.start..f * 204 + r.end]);
                e_feat = e_feat.max(e / block_max);
            }
            e_lat = e_lat.max(max_abs_diff(state.latent(), &latents[f * 8..(f + 1) * 8]));
            e_off = e_off.max(max_abs_diff(&out, &offsets[f * 1716..(f + 1) * 1716]));
        }
        println!("{} research_small via the dynamics file: features {e_feat:.3e} (of block max), latents {e_lat:.3e}, offsets {e_off:.3e} m", k.isa());
        assert!(
            e_feat <= 1e-5 && e_lat <= 1e-5 && e_off <= 1e-5,
            "{}: features {e_feat:e} latents {e_lat:e} offsets {e_off:e}",
            k.isa()
        );

        // reset(): the next step is frame 0 again, and the sequence reproduces exactly.
        let first_three = |state: &mut DynamicsState| {
            let mut out = vec![0.0f32; 1716];
            for n in 0..3 {
                let (pose, t) = (&poses[n * 72..(n + 1) * 72], &transl[n * 3..(n + 1) * 3]);
                model.step(&k, state, pose, t, &betas, &mut out).unwrap();
            }
            out
        };
        state.reset();
        let again = first_three(&mut state);
        let fresh = first_three(&mut model.new_state());
        assert_eq!(again, fresh);
    }
}

/// Streams `seqs` sequences of a raw-input file (state reset per sequence) and returns the
/// largest absolute difference to the expected outputs.
fn raw_max_error(file: &str, cases: &str, seqs: usize, frames: usize) -> f64 {
    let model = DynamicsModel::load(fixture_path(file)).unwrap();
    assert!(matches!(model.input(), InputSpec::Raw { .. }));
    let cases = Fixture::open(cases);
    let (wi, wo) = (model.input_width(), model.output_width());
    let inputs = cases.f32("inputs", &[seqs, frames, wi]);
    let expected = cases.f64("outputs", &[seqs, frames, wo]);
    let mut worst = 0.0f64;
    // Every kernel level this host has.
    for k in levels() {
        let mut state = model.new_state();
        let mut y = vec![0.0f32; wo];
        for s in 0..seqs {
            state.reset();
            for f in 0..frames {
                let row = s * frames + f;
                model.step_raw(&k, &mut state, &inputs[row * wi..(row + 1) * wi], &mut y).unwrap();
                worst = worst.max(max_abs_diff(&y, &expected[row * wo..(row + 1) * wo]));
            }
        }
    }
    worst
}

#[test]
fn torch_gru_small_through_the_file() {
    let e = raw_max_error(
        "torch_gru_small.dsnet.safetensors",
        "torch_gru_small.cases.safetensors",
        2,
        25,
    );
    println!("torch_gru_small via the dynamics file: max abs error {e:.3e}");
    assert!(e <= 1e-5, "{e:e}");
}

#[test]
fn keras_small_through_the_file() {
    // Keras computed in float32: the difference is two float32 computations' rounding.
    let e = raw_max_error("keras_small.dsnet.safetensors", "keras_small.cases.safetensors", 2, 30);
    println!(
        "keras_small via the dynamics file (batch norm folded at load): max abs error {e:.3e}"
    );
    assert!(e <= 1e-5, "{e:e}");
}

#[test]
fn keras_gru_small_through_the_file() {
    let e = raw_max_error(
        "keras_gru_small.dsnet.safetensors",
        "keras_gru_small.cases.safetensors",
        2,
        25,
    );
    println!("keras_gru_small via the dynamics file: max abs error {e:.3e}");
    assert!(e <= 1e-5, "{e:e}");
}
