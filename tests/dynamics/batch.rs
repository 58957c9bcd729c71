//! Batch steps (`dsnet::batch::Batch`): agreement with single-character steps, bit-identical
//! results on 1, 2 and 3 threads, per-character errors that leave the failed character
//! untouched, start-up frames per character, research_small golden parity through the batch,
//! 16-bit pose blend shapes, body-only models, and engines stepping characters of one shared
//! model from their own threads.
//!
//! Agreement metric between a batch step and a single step of the same character: for every
//! output array (vertices, joints, rest offsets, dynamic offsets, latent, recurrent state), the
//! norm-wise relative error `max_i |a_i - b_i| / max_i |a_i|` (an all-zero reference must be
//! matched exactly). Norm-wise because the batched products only change the summation order:
//! each element's rounding error is relative to the magnitude of the terms summed, i.e. to the
//! array's scale, not to the element (a vertex coordinate or offset near zero has an absolute
//! error of the order of the array's largest value times f32 epsilon). Tolerance 1e-6 (issue 4);
//! the observed maxima are printed.
//!
//! Comparisons across thread counts and between engine threads and serial steps are bit for bit.

use crate::dyn_support;

use dsnet::batch::{Batch, NetworkProducts};
use dsnet::character::Character;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::kernels::Weights;
use dsnet::model::{Model, ModelParams};
use dsnet::Error;
use dyn_support::{max_abs_diff, Fixture};
use std::path::PathBuf;
use std::sync::Arc;

fn fixture_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

fn params(threads: usize) -> ModelParams {
    ModelParams { threads, ..Default::default() }
}

fn demo(threads: usize) -> Arc<Model> {
    Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &params(threads)).unwrap())
}

fn research(threads: usize) -> Arc<Model> {
    Arc::new(
        Model::load(
            Some(&fixture_path("research_small.body.safetensors")),
            Some(&fixture_path("research_small.dsnet.safetensors")),
            &params(threads),
        )
        .unwrap(),
    )
}

/// A smooth, character-specific motion: pose of character `c` at frame `t` (3J values).
fn pose(j: usize, c: usize, t: usize) -> Vec<f32> {
    (0..3 * j)
        .map(|i| {
            let phase = (c * 7 + i * 3) as f32 * 0.61;
            let amp = if i < 3 { 0.5 } else { 0.35 };
            amp * (0.11 * (t as f32) * (1.0 + 0.05 * c as f32) + phase).sin()
        })
        .collect()
}

fn transl(c: usize, t: usize) -> [f32; 3] {
    let s = t as f32 / 60.0;
    [0.4 * s + 0.1 * c as f32, 0.02 * (6.0 * s).sin(), -0.01 * c as f32]
}

fn betas(model: &Model, c: usize) -> Vec<f32> {
    (0..model.num_betas().min(10)).map(|k| 0.8 * ((c * 13 + k * 5) as f32 * 0.7).sin()).collect()
}

fn frame_inputs(model: &Model, n: usize, first: usize, t: usize) -> (Vec<f32>, Vec<f32>) {
    let j = model.num_joints();
    let poses = (0..n).flat_map(|c| pose(j, first + c, t)).collect();
    let transls = (0..n).flat_map(|c| transl(first + c, t)).collect();
    (poses, transls)
}

fn characters(model: &Arc<Model>, n: usize) -> Vec<Character> {
    (0..n).map(|c| Character::new(Arc::clone(model), &betas(model, c)).unwrap()).collect()
}

/// Norm-wise relative error (see the module doc).
fn rel(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = a.iter().fold(0.0f64, |m, &x| m.max((x as f64).abs()));
    let diff = a.iter().zip(b).fold(0.0f64, |m, (&x, &y)| m.max((x as f64 - y as f64).abs()));
    if scale == 0.0 {
        assert_eq!(diff, 0.0, "an all-zero reference must be matched exactly");
        0.0
    } else {
        diff / scale
    }
}

fn recurrent(c: &Character) -> &[f32] {
    c.dynamics_state().map_or(&[], |s| s.network().values())
}

/// Largest relative error of every output of `b` against the single-step character `a` (the
/// recurrent state is checked apart).
fn agreement(a: &Character, b: &Character) -> f64 {
    assert_eq!(a.frame_index(), b.frame_index());
    assert_eq!(a.pose(), b.pose());
    assert_eq!(a.transl(), b.transl());
    [
        rel(a.vertices(), b.vertices()),
        rel(a.joints(), b.joints()),
        rel(a.rest_offsets(), b.rest_offsets()),
        rel(a.dynamic_offsets(), b.dynamic_offsets()),
        rel(a.latent(), b.latent()),
        rel(a.skinning_transforms(), b.skinning_transforms()),
    ]
    .into_iter()
    .fold(0.0, f64::max)
}

/// Steps `batch_chars` batched and `single_chars` one by one for `frames` frames, checking
/// agreement every frame; characters first get `i % 4` single frames each (the same on both
/// sides), so that a batch mixes start-up and running characters.
///
/// `exact`: the batch must equal the single steps bit for bit (per-character network products);
/// `tol`: the bound on the relative error of every output.
fn check_agreement(
    model: &Arc<Model>,
    products: NetworkProducts,
    n: usize,
    frames: usize,
    exact: bool,
    tol: f64,
) -> (f64, f64) {
    let j = model.num_joints();
    let mut single = characters(model, n);
    let mut batched = characters(model, n);
    for (i, (a, b)) in single.iter_mut().zip(&mut batched).enumerate() {
        for t in 0..i % 4 {
            a.step(&pose(j, i, t), &transl(i, t)).unwrap();
            b.step(&pose(j, i, t), &transl(i, t)).unwrap();
        }
    }
    let mut batch = Batch::with_network_products(Arc::clone(model), n, products);
    let mut status: Vec<Option<Error>> = (0..n).map(|_| None).collect();
    let mut worst = 0.0f64;
    let mut worst_state = 0.0f64;
    for t in 4..4 + frames {
        let (poses, transls) = frame_inputs(model, n, 0, t);
        assert_eq!(batch.step(&mut batched, &poses, &transls, &mut status).unwrap(), n);
        assert!(status.iter().all(Option::is_none), "{status:?}");
        for (i, a) in single.iter_mut().enumerate() {
            a.step(&poses[i * 3 * j..(i + 1) * 3 * j], &transls[3 * i..3 * i + 3]).unwrap();
        }
        for (i, (a, b)) in single.iter().zip(&batched).enumerate() {
            let e = agreement(a, b);
            assert!(e <= tol, "batch {n}, frame {t}, character {i}: relative error {e:e}");
            // The recurrent state (LSTM c can saturate gates whose pre-activations sum hundreds
            // of terms) gets 10x the tolerance; bit-identical in `exact` mode anyway.
            let es = rel(recurrent(a), recurrent(b));
            assert!(es <= 10.0 * tol, "batch {n}, frame {t}, character {i}: state {es:e}");
            worst_state = worst_state.max(es);
            // The mesh itself stays within 1e-6 of its scale in every mode.
            let ev = rel(a.vertices(), b.vertices());
            assert!(ev <= 1e-6, "batch {n}, frame {t}, character {i}: vertices {ev:e}");
            if exact {
                assert!(snapshot(std::slice::from_ref(a)) == snapshot(std::slice::from_ref(b)));
                // Not in the blob: the dynamics state's own copy of the latent.
                let latent = |c: &Character| c.dynamics_state().map(|s| s.latent().to_vec());
                assert_eq!(latent(a), latent(b), "batch {n}, frame {t}, character {i}");
            }
            worst = worst.max(e);
        }
    }
    // The batch did something: offsets are non-zero past start-up.
    assert!(batched.iter().all(|c| c.dynamic_offsets().iter().any(|&d| d != 0.0)));
    (worst, worst_state)
}

#[test]
fn batch_equals_single_steps_demo() {
    // The demo's network weights are small (LSTM 204 -> 16 x 2, ~70 KB): Auto computes them per
    // character, and the pose blend shapes' batched product sums in the order of a single step,
    // so the batch gives the single steps' results bit for bit.
    let model = demo(1);
    let frames = if cfg!(debug_assertions) { [12, 12, 4] } else { [36, 36, 24] };
    for (n, f) in [5, 8, 64].into_iter().zip(frames) {
        let (worst, state) = check_agreement(&model, NetworkProducts::Auto, n, f, true, 1e-6);
        println!(
            "demo z8, batch of {n}, {f} frames: max relative error {worst:.3e} (state {state:.3e})"
        );
    }
}

#[test]
fn batch_equals_single_steps_research_small_two_threads() {
    let model = research(2);
    for n in [5, 8, 64] {
        let (worst, state) = check_agreement(&model, NetworkProducts::Auto, n, 36, true, 1e-6);
        println!("research_small, 2 threads, batch {n}, 36 frames: max relative error {worst:.3e} (state {state:.3e})");
    }
}

#[test]
fn gemm_network_products_agree_to_rounding() {
    // Matrix-matrix gate products sum in another order than the per-character ones; the
    // difference (a few f32 ulps per product) is carried by the recurrent state from frame to
    // frame and amplified by the decoder, so the outputs are bounded by 1e-5 and the recurrent
    // state by 1e-4 here (measured maxima printed), while the vertices stay within 1e-6 of the
    // mesh scale. (Auto, the default, uses per-character products for these small layers.)
    for (name, model) in [("research_small", research(2)), ("demo z8", demo(2))] {
        let frames = if name == "demo z8" && cfg!(debug_assertions) { 8 } else { 36 };
        for n in [5, 8, 64] {
            let (worst, state) =
                check_agreement(&model, NetworkProducts::Gemm, n, frames, false, 1e-5);
            println!(
                "{name}, GEMM products, batch {n}, {frames} frames: max relative error {worst:.3e} (state {state:.3e})"
            );
        }
    }
}

/// Every output and the whole streaming state (blob) of each character, for bit-exact checks.
type Snapshot = (Vec<f32>, Vec<f32>, Vec<f32>, Vec<u8>);

fn snapshot(chars: &[Character]) -> Vec<Snapshot> {
    chars
        .iter()
        .map(|c| {
            (c.vertices().to_vec(), c.joints().to_vec(), c.rest_offsets().to_vec(), c.save_state())
        })
        .collect()
}

#[test]
fn thread_counts_give_bit_identical_batches() {
    let frames = if cfg!(debug_assertions) { 5 } else { 20 };
    let models = [demo(1), demo(2), demo(3)];
    assert_eq!(models.iter().map(|m| m.threads()).collect::<Vec<_>>(), [1, 2, 3]);
    for n in [8, 64] {
        let mut runs = Vec::new();
        for model in &models {
            let mut chars = characters(model, n);
            let mut batch = Batch::new(Arc::clone(model), 0);
            let mut status: Vec<Option<Error>> = (0..n).map(|_| None).collect();
            let mut snaps = Vec::new();
            for t in 0..frames {
                let (poses, transls) = frame_inputs(model, n, 0, t);
                batch.step(&mut chars, &poses, &transls, &mut status).unwrap();
                assert!(status.iter().all(Option::is_none));
                snaps.push(snapshot(&chars));
            }
            runs.push(snaps);
        }
        // Blobs hold the model identity, equal for the three models (same demo bytes).
        assert!(runs[1] == runs[0], "2 threads differ from 1 (batch {n})");
        assert!(runs[2] == runs[0], "3 threads differ from 1 (batch {n})");
    }
}

#[test]
fn bad_input_fails_only_its_character() {
    for threads in [1, 2] {
        let model = research(threads);
        let other = research(1);
        let j = model.num_joints();
        let n = 7;
        let mut single = characters(&model, n);
        let mut batched = characters(&model, n);
        // Character 5 belongs to another (identical) model: refused, not stepped.
        batched[5] = Character::new(Arc::clone(&other), &betas(&model, 5)).unwrap();
        let mut batch = Batch::new(Arc::clone(&model), n);
        let mut status: Vec<Option<Error>> = (0..n).map(|_| None).collect();
        for t in 0..6 {
            let (mut poses, mut transls) = frame_inputs(&model, n, 0, t);
            if t >= 3 {
                poses[2 * 3 * j + 7] = f32::NAN; // character 2: NaN pose
                transls[3 * 4 + 1] = f32::INFINITY; // character 4: infinite translation
            }
            let before: Vec<_> =
                batched.iter().map(|c| (c.save_state(), c.vertices().to_vec())).collect();
            let stepped = batch.step(&mut batched, &poses, &transls, &mut status).unwrap();
            for (i, a) in single.iter_mut().enumerate() {
                let failing = i == 5 || (t >= 3 && (i == 2 || i == 4));
                let r = a.step(&poses[i * 3 * j..(i + 1) * 3 * j], &transls[3 * i..3 * i + 3]);
                assert_eq!(r.is_err(), failing && i != 5);
                let b = &batched[i];
                if failing {
                    let e = status[i]
                        .as_ref()
                        .unwrap_or_else(|| panic!("character {i} frame {t}: no error"));
                    match i {
                        2 => assert!(
                            matches!(e, Error::NonFinite { .. }) && e.to_string().contains("pose"),
                            "{e}"
                        ),
                        4 => assert!(
                            matches!(e, Error::NonFinite { .. })
                                && e.to_string().contains("transl"),
                            "{e}"
                        ),
                        _ => assert!(
                            matches!(e, Error::Mismatch(_))
                                && e.to_string().contains("another model"),
                            "{e}"
                        ),
                    }
                    assert_eq!(b.save_state(), before[i].0, "character {i}'s state changed");
                    assert_eq!(b.vertices(), &before[i].1[..], "character {i}'s outputs changed");
                } else {
                    assert!(status[i].is_none(), "character {i}: {:?}", status[i]);
                    assert!(agreement(a, b) <= 1e-6);
                }
            }
            assert_eq!(stepped, if t >= 3 { n - 3 } else { n - 1 });
        }
        // A length mismatch steps nothing and writes no status.
        let (poses, transls) = frame_inputs(&model, n, 0, 9);
        let before: Vec<_> = batched.iter().map(Character::save_state).collect();
        status.iter_mut().for_each(|s| *s = None);
        let e = batch.step(&mut batched, &poses[1..], &transls, &mut status).unwrap_err();
        assert!(matches!(e, Error::Length { .. }) && e.to_string().contains("poses"), "{e}");
        let e = batch.step(&mut batched, &poses, &transls, &mut status[1..]).unwrap_err();
        assert!(e.to_string().contains("statuses"), "{e}");
        assert!(status.iter().all(Option::is_none));
        assert_eq!(batched.iter().map(Character::save_state).collect::<Vec<_>>(), before);
    }
}

#[test]
fn research_small_golden_parity_through_the_batch() {
    const V: usize = 572;
    const J: usize = 24;
    let model = research(2);
    let seq = Fixture::open("research_small.cases.safetensors");
    let poses = seq.f32("poses", &[40, 3 * J]);
    let trans = seq.f32("transl", &[40, 3]);
    let golden_betas = seq.f32("betas", &[10]);
    let vertices = seq.f64("vertices", &[38, V, 3]);
    let offsets = seq.f64("offsets", &[38, V, 3]);
    let latents = seq.f64("latents", &[38, 8]);
    // Characters 0 and 2 play the golden sequence, 1 and 3 other motions and shapes.
    let mut chars = vec![
        Character::new(Arc::clone(&model), &golden_betas).unwrap(),
        Character::new(Arc::clone(&model), &betas(&model, 1)).unwrap(),
        Character::new(Arc::clone(&model), &golden_betas).unwrap(),
        Character::new(Arc::clone(&model), &betas(&model, 3)).unwrap(),
    ];
    let mut batch = Batch::new(Arc::clone(&model), 4);
    let mut status: Vec<Option<Error>> = (0..4).map(|_| None).collect();
    let (mut e_v, mut e_o, mut e_z) = (0.0f64, 0.0f64, 0.0f64);
    for t in 0..40 {
        let g = (&poses[t * 3 * J..(t + 1) * 3 * J], &trans[t * 3..t * 3 + 3]);
        let mut p = Vec::new();
        let mut tr = Vec::new();
        for c in 0..4 {
            if c % 2 == 0 {
                p.extend_from_slice(g.0);
                tr.extend_from_slice(g.1);
            } else {
                p.extend(pose(J, c, t));
                tr.extend(transl(c, t));
            }
        }
        assert_eq!(batch.step(&mut chars, &p, &tr, &mut status).unwrap(), 4);
        if t < 2 {
            assert!(chars.iter().all(|c| c.dynamic_offsets().iter().all(|&d| d == 0.0)));
            continue;
        }
        let f = t - 2;
        for c in [0, 2] {
            let ch = &chars[c];
            e_v = e_v.max(max_abs_diff(ch.vertices(), &vertices[f * 3 * V..(f + 1) * 3 * V]));
            e_o = e_o.max(max_abs_diff(ch.dynamic_offsets(), &offsets[f * 3 * V..(f + 1) * 3 * V]));
            e_z = e_z.max(max_abs_diff(ch.latent(), &latents[f * 8..(f + 1) * 8]));
        }
        assert_eq!(
            chars[0].vertices(),
            chars[2].vertices(),
            "same inputs, same slot-independent result"
        );
    }
    println!("research_small through the batch: vertices {e_v:.2e} m, offsets {e_o:.2e} m, latents {e_z:.2e}");
    assert!(e_v < 1e-5 && e_o < 1e-5, "vertices {e_v:e} m, offsets {e_o:e} m");
    assert!(e_z < 1e-5, "latents {e_z:e}");
}

#[test]
fn sixteen_bit_pose_blend_shapes_and_body_only_models() {
    let mut body = dsnet::demo::body::demo_body();
    let f32_dirs = body.pose_dirs.to_f32_vec();
    for (name, dirs) in [
        ("f32", Weights::F32(f32_dirs.clone())),
        ("f16", Weights::F16(f32_dirs.iter().map(|&v| half::f16::from_f32(v)).collect())),
        ("bf16", Weights::Bf16(f32_dirs.iter().map(|&v| half::bf16::from_f32(v)).collect())),
        ("int8", Weights::I8(dsnet::kernels::Int8Weights::quantize(&f32_dirs, 3 * 6890).unwrap())),
    ] {
        body.pose_dirs = dirs;
        for threads in [1, 2] {
            let model = Arc::new(Model::from_body(body.clone(), &params(threads)).unwrap());
            let n = 9;
            let j = model.num_joints();
            let mut single = characters(&model, n);
            let mut batched = characters(&model, n);
            let mut batch = Batch::new(Arc::clone(&model), n);
            let mut status: Vec<Option<Error>> = (0..n).map(|_| None).collect();
            let mut worst = 0.0f64;
            for t in 0..4 {
                let (poses, transls) = frame_inputs(&model, n, 0, t);
                assert_eq!(batch.step(&mut batched, &poses, &transls, &mut status).unwrap(), n);
                for (i, (a, b)) in single.iter_mut().zip(&batched).enumerate() {
                    a.step(&poses[i * 3 * j..(i + 1) * 3 * j], &transls[3 * i..3 * i + 3]).unwrap();
                    let e = agreement(a, b);
                    assert!(e <= 1e-6, "{name}, {threads} threads, character {i}: {e:e}");
                    worst = worst.max(e);
                }
            }
            println!("body only, {name} pose blend shapes, {threads} threads: max relative error {worst:.3e}");
        }
    }
}

#[test]
fn engines_step_characters_of_a_shared_model_from_their_own_threads() {
    let model = research(2);
    let j = model.num_joints();
    let n = 8;
    let frames = 12;
    // Serial reference.
    let mut serial = characters(&model, n);
    for t in 0..frames {
        for (i, c) in serial.iter_mut().enumerate() {
            c.step(&pose(j, i, t), &transl(i, t)).unwrap();
        }
    }
    // Two engine threads, each stepping its own characters with Character::step.
    let mut threaded = characters(&model, n);
    std::thread::scope(|s| {
        for (half_index, part) in threaded.chunks_mut(n / 2).enumerate() {
            s.spawn(move || {
                for t in 0..frames {
                    for (k, c) in part.iter_mut().enumerate() {
                        let i = half_index * (n / 2) + k;
                        c.step(&pose(j, i, t), &transl(i, t)).unwrap();
                    }
                }
            });
        }
    });
    assert!(snapshot(&threaded) == snapshot(&serial));
    // Two engine threads, each with its own Batch of the same 2-thread model, at once: the
    // model's workers serve one batch at a time, the other runs on its own thread; both give
    // the results of a batch stepped alone.
    let mut alone = characters(&model, n);
    let mut batch = Batch::new(Arc::clone(&model), n);
    let mut status: Vec<Option<Error>> = (0..n).map(|_| None).collect();
    for t in 0..frames {
        let (poses, transls) = frame_inputs(&model, n, 0, t);
        batch.step(&mut alone, &poses, &transls, &mut status).unwrap();
    }
    let mut together = characters(&model, n);
    std::thread::scope(|s| {
        for (half_index, part) in together.chunks_mut(n / 2).enumerate() {
            let model = Arc::clone(&model);
            s.spawn(move || {
                let mut batch = Batch::new(Arc::clone(&model), n / 2);
                let mut status: Vec<Option<Error>> = (0..n / 2).map(|_| None).collect();
                for t in 0..frames {
                    let (poses, transls) = frame_inputs(&model, n / 2, half_index * (n / 2), t);
                    batch.step(part, &poses, &transls, &mut status).unwrap();
                    assert!(status.iter().all(Option::is_none));
                }
            });
        }
    });
    // Batch results do not depend on how characters are grouped into batches.
    assert!(snapshot(&together) == snapshot(&alone));
}

#[test]
fn batches_of_references_and_growth() {
    let model = research(1);
    let n = 6;
    let mut chars = characters(&model, n);
    let mut reference = characters(&model, n);
    let mut batch = Batch::new(Arc::clone(&model), 2);
    assert_eq!(batch.capacity(), 2);
    let mut status: Vec<Option<Error>> = (0..n).map(|_| None).collect();
    for t in 0..5 {
        let (poses, transls) = frame_inputs(&model, n, 0, t);
        // A slice of references (as an engine keeping characters elsewhere would pass).
        let mut refs: Vec<&mut Character> = chars.iter_mut().collect();
        assert_eq!(batch.step(&mut refs, &poses, &transls, &mut status).unwrap(), n);
        batch.step(&mut reference, &poses, &transls, &mut status).unwrap();
    }
    assert_eq!(batch.capacity(), n);
    assert!(snapshot(&chars) == snapshot(&reference));
    // An empty batch is fine.
    let mut none: Vec<Character> = Vec::new();
    assert_eq!(batch.step(&mut none, &[], &[], &mut []).unwrap(), 0);
}
