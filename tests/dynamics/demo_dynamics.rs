//! The embedded demo dynamics: its mesh hierarchy (sizes, connectivity, up-sampling rows,
//! Laplacian symmetry and spectrum), the file it is built as (loads through the real loader,
//! fits the demo body, shapes of the research architecture, deterministic bytes, round trip), and
//! its behaviour over a long vigorous motion (finite, centimetre-sized, bounded, dynamic).

use dsnet::decoder::Stage;
use dsnet::demo::body::demo_body;
use dsnet::demo::dynamics::{
    build_demo_dynamics_bytes, demo_dynamics, demo_dynamics_bytes, demo_hierarchy, DemoLatent,
    FEATURE_WIDTH, LEVEL_SIZES, ORDER,
};
use dsnet::demo::hierarchy::{count_components, scaled_laplacian, MeshHierarchy};
use dsnet::dynamics::{DynamicsModel, InputSpec};
use dsnet::features::{FrameHistory, Startup};
use dsnet::kernels::{Csr, Kernels};
use dsnet::network::Layer;

const BOTH: [DemoLatent; 2] = [DemoLatent::Z8, DemoLatent::Z100];

fn entry(m: &Csr, r: usize, c: usize) -> Option<f32> {
    let (cols, vals) = m.row(r);
    cols.iter().position(|&x| x as usize == c).map(|i| vals[i])
}

#[test]
fn hierarchy_levels_are_exact_connected_and_nested() {
    let h = demo_hierarchy().unwrap();
    assert_eq!(h.sizes(), LEVEL_SIZES.to_vec());
    let body = demo_body();
    for (l, level) in h.levels.iter().enumerate() {
        let n = level.num_vertices();
        assert_eq!(count_components(n, &level.edges), 1, "level {l} is not connected");
        assert!(level.edges.windows(2).all(|w| w[0] < w[1]), "level {l}: edges not sorted/unique");
        assert!(level.edges.iter().all(|&(a, b)| a < b && (b as usize) < n), "level {l}: bad edge");
        if l > 0 {
            let finer = &h.levels[l - 1];
            assert_eq!(level.sample_of.len(), n);
            assert_eq!(level.cluster_of_finer.len(), finer.num_vertices());
            for (k, &s) in level.sample_of.iter().enumerate() {
                // A coarse vertex keeps its sample's position and is its own cluster.
                assert_eq!(level.positions[k], finer.positions[s as usize]);
                assert_eq!(level.cluster_of_finer[s as usize] as usize, k);
            }
            // Every cluster is used.
            let mut used = vec![false; n];
            level.cluster_of_finer.iter().for_each(|&c| used[c as usize] = true);
            assert!(used.iter().all(|&u| u), "level {l}: an empty cluster");
        }
    }
    // Level 0 is the body's triangle graph (so the fingerprint of its edges is the body's).
    assert_eq!(h.levels[0].edges, dsnet::body::fingerprint::edges(&body.triangles));
}

#[test]
fn upsampling_rows_have_three_entries_summing_to_one() {
    let h = demo_hierarchy().unwrap();
    for (l, u) in h.upsample.iter().enumerate() {
        assert_eq!((u.rows, u.cols), (LEVEL_SIZES[l], LEVEL_SIZES[l + 1]));
        assert_eq!(u.indptr.len(), u.rows + 1);
        for r in 0..u.rows {
            let (cols, vals) = u.row(r);
            assert_eq!(cols.len(), 3, "upsample {l} row {r}");
            assert!(cols.windows(2).all(|w| w[0] < w[1]), "upsample {l} row {r}: columns");
            assert!(vals.iter().all(|&v| v > 0.0 && v <= 1.0), "upsample {l} row {r}: {vals:?}");
            // f32 sum of three weights: exact to a few ulps.
            let sum: f32 = vals.iter().sum();
            assert!((sum - 1.0).abs() <= 1e-6, "upsample {l} row {r} sums to {sum}");
        }
        // A vertex kept in the coarse level is (almost) its own coarse vertex.
        for (k, &s) in h.levels[l + 1].sample_of.iter().enumerate() {
            let w = entry(u, s as usize, k).expect("a sample interpolates from itself");
            assert!(w > 0.999, "upsample {l}: sample {s} has weight {w} on itself");
        }
        // Interpolation from nearby vertices: every fine vertex lies within a few coarse edge
        // lengths of the vertices it is interpolated from.
        let coarse = &h.levels[l + 1];
        let mean_edge = coarse
            .edges
            .iter()
            .map(|&(a, b)| dist(coarse.positions[a as usize], coarse.positions[b as usize]))
            .sum::<f32>()
            / coarse.edges.len() as f32;
        for r in 0..u.rows {
            for &c in u.row(r).0 {
                let d = dist(h.levels[l].positions[r], coarse.positions[c as usize]);
                assert!(d < 4.0 * mean_edge, "upsample {l} row {r}: coarse vertex {c} at {d} m");
            }
        }
    }
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Checks `L~ = -D^-1/2 A D^-1/2` of `edges`: symmetric, the right values, and spectrum within
/// [-1, 1]: Gershgorin on the similar matrix `D^-1/2 L~ D^1/2 = -D^-1 A` (absolute row sums
/// exactly 1), and power iteration, which must find the eigenvalue -1 of the eigenvector
/// `D^1/2 1` (the largest magnitude) without exceeding it.
fn check_laplacian(what: &str, l: &Csr, n: usize, edges: &[(u32, u32)]) {
    assert_eq!(l.nnz(), 2 * edges.len(), "{what}");
    let degree: Vec<f64> = (0..l.rows).map(|r| l.row(r).0.len() as f64).collect();
    for r in 0..l.rows {
        let (cols, vals) = l.row(r);
        assert!(cols.iter().all(|&c| (c as usize) != r), "{what}: self loop at {r}");
        assert!(cols.windows(2).all(|w| w[0] < w[1]), "{what}: row {r} unsorted");
        let mut gershgorin = 0.0f64;
        for (&c, &v) in cols.iter().zip(vals) {
            let c = c as usize;
            assert!(r < n && c < n, "{what}: entry outside the graph");
            assert_eq!(entry(l, c, r), Some(v), "{what}: not symmetric at ({r}, {c})");
            let expect = -1.0 / (degree[r] * degree[c]).sqrt();
            assert!(
                (v as f64 - expect).abs() < 1e-6,
                "{what}: ({r}, {c}) = {v}, expected {expect}"
            );
            gershgorin += (v as f64 * (degree[c] / degree[r]).sqrt()).abs();
        }
        if !cols.is_empty() {
            // f32 values: the similar row's absolute sum is 1 to f32 rounding.
            assert!(gershgorin <= 1.0 + 1e-5, "{what}: Gershgorin radius {gershgorin} at row {r}");
        }
    }
    // Power iteration (f64) for the spectral radius.
    let apply = |x: &[f64], y: &mut [f64]| {
        for (r, yr) in y.iter_mut().enumerate() {
            let (cols, vals) = l.row(r);
            *yr = cols.iter().zip(vals).map(|(&c, &v)| v as f64 * x[c as usize]).sum();
        }
    };
    let mut x: Vec<f64> = (0..l.rows).map(|i| 1.0 + ((i * 7919) % 13) as f64 * 0.01).collect();
    let mut y = vec![0.0; l.rows];
    let mut radius = 0.0;
    for _ in 0..300 {
        apply(&x, &mut y);
        let norm = y.iter().map(|v| v * v).sum::<f64>().sqrt();
        let xnorm = x.iter().map(|v| v * v).sum::<f64>().sqrt();
        radius = norm / xnorm;
        x.iter_mut().zip(&y).for_each(|(a, b)| *a = b / norm);
    }
    assert!(radius <= 1.0 + 1e-5, "{what}: spectral radius estimate {radius}");
    // The eigenvector D^1/2 1 with eigenvalue -1 (connected graph).
    let v: Vec<f64> = degree.iter().map(|d| d.sqrt()).collect();
    apply(&v, &mut y);
    for i in 0..n {
        assert!(
            (y[i] + v[i]).abs() < 1e-5 * v[i].max(1.0),
            "{what}: L~ D^1/2 1 != -D^1/2 1 at {i}"
        );
    }
}

#[test]
fn laplacians_are_symmetric_with_spectrum_in_unit_interval() {
    let h = demo_hierarchy().unwrap();
    for (l, level) in h.levels.iter().enumerate() {
        let lap = h.laplacian(l);
        assert_eq!((lap.rows, lap.cols), (level.num_vertices(), level.num_vertices()));
        check_laplacian(&format!("level {l}"), &lap, level.num_vertices(), &level.edges);
    }
    // The research code's last operator: the coarsest graph embedded in the full size.
    let last = &h.levels[4];
    let embedded = scaled_laplacian(27, 6890, &last.edges).unwrap();
    assert_eq!((embedded.rows, embedded.cols), (6890, 6890));
    assert!((27..6890).all(|r| embedded.row(r).0.is_empty()));
    check_laplacian("embedded", &embedded, 27, &last.edges);
}

#[test]
fn hierarchy_build_is_deterministic() {
    let body = demo_body();
    let a = MeshHierarchy::build(&body.template, &body.triangles, &LEVEL_SIZES).unwrap();
    let b = MeshHierarchy::build(&body.template, &body.triangles, &LEVEL_SIZES).unwrap();
    assert_eq!(a, b);
}

#[test]
fn loads_fits_the_demo_body_and_has_the_research_shapes() {
    let body = demo_body();
    for latent in BOTH {
        let m = demo_dynamics(latent).unwrap();
        m.check_body(&body).unwrap();
        assert_eq!(m.frame_rate(), 60.0);
        assert_eq!(m.startup(), Startup::Research);
        let spec = m.body().unwrap();
        assert_eq!((spec.num_vertices, spec.num_joints), (6890, 24));
        assert_eq!(spec.topology, body.fingerprint_topology());
        assert_eq!(spec.rest_shape.as_deref(), Some(body.fingerprint_rest_shape().as_str()));
        assert_eq!(m.input_width(), FEATURE_WIDTH);
        assert_eq!(FEATURE_WIDTH, 204);
        let InputSpec::Features(f) = m.input() else { panic!("feature input expected") };
        let names: Vec<&str> = f.blocks().iter().map(|b| b.type_name()).collect();
        assert_eq!(
            names,
            [
                "research_angular_velocity",
                "research_root_terms",
                "research_angular_acceleration",
                "pose_axis_angle"
            ]
        );
        assert!(m.input_normalization().is_some());
        // Network: LSTM 204 -> 16, LSTM 16 -> 16, dense 16 -> z.
        let layers = m.network().layers();
        assert_eq!(layers.len(), 3);
        match (&layers[0], &layers[1], &layers[2]) {
            (Layer::Lstm(a), Layer::Lstm(b), Layer::Dense(d)) => {
                assert_eq!((a.inputs(), a.hidden()), (204, 16));
                assert_eq!((b.inputs(), b.hidden()), (16, 16));
                assert_eq!((d.inputs(), d.outputs()), (16, latent.width()));
            }
            other => panic!("unexpected network {other:?}"),
        }
        assert_eq!(m.latent_width(), latent.width());
        // Decoder: dense, reshape, 4 x (upsample, cheb_conv), cheb_conv.
        let stages = m.decoder().unwrap().stages();
        let types: Vec<&str> = stages.iter().map(Stage::type_name).collect();
        let mut expect = vec!["dense", "reshape"];
        for _ in 0..4 {
            expect.extend(["upsample", "cheb_conv"]);
        }
        expect.push("cheb_conv");
        assert_eq!(types, expect);
        let Stage::Dense(d) = &stages[0] else { unreachable!() };
        assert_eq!((d.inputs(), d.outputs()), (latent.width(), 27 * 32));
        assert!(matches!(stages[1], Stage::Reshape { vertices: 27, channels: 32 }));
        let convs: Vec<_> = stages
            .iter()
            .filter_map(|s| match s {
                Stage::ChebConv(c) => Some((c.vertices(), c.inputs(), c.outputs(), c.order())),
                _ => None,
            })
            .collect();
        assert_eq!(
            convs,
            [
                (108, 32, 32, ORDER),
                (431, 32, 16, ORDER),
                (1723, 16, 16, ORDER),
                (6890, 16, 16, ORDER),
                (6890, 16, 3, ORDER)
            ]
        );
        let ups: Vec<_> = stages
            .iter()
            .filter_map(|s| match s {
                Stage::Upsample(u) => Some((u.from(), u.to())),
                _ => None,
            })
            .collect();
        assert_eq!(ups, [(27, 108), (108, 431), (431, 1723), (1723, 6890)]);
        // The last ChebConv's operator is the coarsest graph embedded in 6890 x 6890.
        let Stage::ChebConv(last) = stages.last().unwrap() else { unreachable!() };
        let lap = last.laplacian();
        assert!(lap.nnz() > 0 && lap.indices.iter().all(|&c| c < 27));
        assert!((27..6890).all(|r| lap.row(r).0.is_empty()));
        assert_eq!(m.output_width(), 3 * 6890);
        assert!(m.output_normalization().is_some());
    }
}

#[test]
fn another_body_is_refused() {
    let m = demo_dynamics(DemoLatent::Z8).unwrap();
    let mut body = demo_body();
    body.template[0] += 1e-3;
    let e = m.check_body(&body).unwrap_err();
    assert!(e.to_string().contains("rest shape"), "{e}");
    // Same vertex count, another mesh: triangle 0 gets a vertex of the far side of the body.
    let mut body = demo_body();
    body.triangles[0][0] = (body.triangles[0][0] + 3000) % 6890;
    let e = m.check_body(&body).unwrap_err();
    assert!(e.to_string().contains("topology"), "{e}");
}

#[test]
fn bytes_are_deterministic_and_round_trip() {
    for latent in BOTH {
        let cached = demo_dynamics_bytes(latent);
        let fresh = build_demo_dynamics_bytes(latent).unwrap();
        assert_eq!(cached, fresh, "{latent:?}: two builds differ");
        let loaded = DynamicsModel::from_bytes(&fresh).unwrap();
        assert_eq!(loaded, demo_dynamics(latent).unwrap());
    }
    assert_ne!(demo_dynamics_bytes(DemoLatent::Z8), demo_dynamics_bytes(DemoLatent::Z100));
    // Through a file on disk.
    let dir = std::env::temp_dir().join(format!("dsnet-demo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("demo.dsnet.safetensors");
    std::fs::write(&path, demo_dynamics_bytes(DemoLatent::Z8)).unwrap();
    let loaded = DynamicsModel::load(&path).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(loaded, demo_dynamics(DemoLatent::Z8).unwrap());
    assert_eq!(DemoLatent::from_name("demo"), Some(DemoLatent::Trained));
    assert_eq!(DemoLatent::from_name("demo-z8"), Some(DemoLatent::Z8));
    assert_eq!(DemoLatent::from_name("demo-z100"), Some(DemoLatent::Z100));
    assert_eq!(DemoLatent::from_name("demo-z7"), None);
}

/// A vigorous synthetic motion at 60 fps: jumping (the root bounces 25 cm at 2 Hz with a hard
/// landing), arm swings (shoulders +-1.2 rad, elbows), kicks (hips, knees), a twisting spine and
/// a turning root, with a change of tempo every 250 frames and a still rest-pose stand every
/// 500 frames.
fn motion(frame: usize) -> ([f32; 72], [f32; 3]) {
    let mut pose = [0.0f32; 72];
    let mut transl = [0.0f32; 3];
    let segment = frame / 250;
    if segment % 2 == 1 && (frame % 250) < 60 {
        return (pose, [0.0, 0.0, 0.0]); // standing still at the rest pose
    }
    let tempo = [1.0, 1.6, 0.7, 2.2][segment % 4];
    let t = frame as f32 / 60.0 * tempo;
    let tau = std::f32::consts::TAU;
    let set = |p: &mut [f32; 72], j: usize, v: [f32; 3]| p[3 * j..3 * j + 3].copy_from_slice(&v);
    set(&mut pose, 0, [0.1 * (tau * 0.5 * t).sin(), 0.8 * (tau * 0.2 * t).sin(), 0.0]);
    let swing = (tau * 1.5 * t).sin();
    set(&mut pose, 16, [0.3 * swing, 0.4, -1.2 * swing]); // left shoulder
    set(&mut pose, 17, [-0.3 * swing, -0.4, -1.2 * swing]); // right shoulder
    set(&mut pose, 18, [0.0, -(0.5 + 0.5 * swing), 0.0]); // left elbow
    set(&mut pose, 19, [0.0, 1.0 * (0.5 - 0.5 * swing), 0.0]); // right elbow
    let kick = (tau * 2.0 * t).sin();
    set(&mut pose, 1, [-0.7 * kick.max(0.0), 0.0, 0.1]); // hips
    set(&mut pose, 2, [-0.7 * (-kick).max(0.0), 0.0, -0.1]);
    set(&mut pose, 4, [1.2 * kick.max(0.0), 0.0, 0.0]); // knees
    set(&mut pose, 5, [1.2 * (-kick).max(0.0), 0.0, 0.0]);
    for (j, a) in [(3usize, 0.2f32), (6, 0.15), (9, 0.15), (12, 0.2), (15, 0.3)] {
        set(&mut pose, j, [0.1 * (tau * t).cos(), a * (tau * 0.7 * t).sin(), 0.05 * swing]);
    }
    transl[0] = 0.5 * (tau * 0.1 * t).sin();
    transl[1] = 0.25 * (tau * 1.0 * t).sin().abs(); // bounce: hard landing at each zero
    transl[2] = 0.3 * t.sin();
    (pose, transl)
}

/// How often the long-motion tests run the (full-size) decoder: every frame in an optimized
/// build; the unoptimized test build runs the decoder about 0.3 s a frame on the CI machine, so
/// there the features and the network still run on every frame (the recurrent state, the only
/// thing that carries over, is exactly as in a full run) and every 80th frame is decoded.
fn decode_every() -> usize {
    if cfg!(debug_assertions) {
        80
    } else {
        1
    }
}

/// Streams `frames` frames of `pose_of` the way [`DynamicsModel::step`] does (frame history,
/// features, network, decoder as separate stage calls, so that decoding can be thinned out:
/// `decode_every`). The first 8 frames are also streamed through `step` on a second state and
/// must agree bit for bit. Returns the decoded frames' max |offset| (metres), in order, and the
/// largest change of any offset coordinate between two decoded frames.
fn stream(
    latent: DemoLatent,
    frames: usize,
    decode_every: usize,
    pose_of: impl Fn(usize) -> ([f32; 72], [f32; 3]),
) -> (Vec<f32>, f32) {
    let m = demo_dynamics(latent).unwrap();
    let kernels = Kernels::scalar();
    let InputSpec::Features(features) = m.input() else { panic!("feature input expected") };
    let mut history = FrameHistory::new(24, m.startup());
    let mut state = m.new_state();
    let mut check_state = m.new_state();
    let mut x = vec![0.0f32; m.input_width()];
    let mut z = vec![0.0f32; m.latent_width()];
    let mut out = vec![0.0f32; m.output_width()];
    let mut check_out = vec![0.0f32; m.output_width()];
    let mut first: Option<Vec<f32>> = None;
    let mut max_change = 0.0f32;
    let mut maxima = Vec::new();
    for frame in 0..frames {
        let (pose, transl) = pose_of(frame);
        let complete = history.push(&pose, &transl).unwrap();
        assert_eq!(complete, frame >= 2, "research start-up at frame {frame}");
        let decode = !complete || frame < 8 || frame % decode_every == 0 || frame + 1 == frames;
        if complete {
            features.compute(&history, &[], &mut x).unwrap();
            m.network_step(&kernels, &mut state, &x, &mut z).unwrap();
            if decode {
                m.decode(&kernels, &mut state, &z, &mut out).unwrap();
            }
        } else {
            out.fill(0.0);
        }
        if frame < 8 {
            let produced =
                m.step(&kernels, &mut check_state, &pose, &transl, &[], &mut check_out).unwrap();
            assert_eq!(produced, complete);
            assert!(out == check_out, "{latent:?}: stage calls differ from step at frame {frame}");
        }
        if !decode {
            continue;
        }
        assert!(out.iter().all(|v| v.is_finite()), "{latent:?}: non-finite offset at {frame}");
        maxima.push(out.iter().fold(0.0f32, |a, v| a.max(v.abs())));
        if complete {
            match &first {
                None => first = Some(out.clone()),
                Some(f) => {
                    let change = f.iter().zip(&out).fold(0.0f32, |a, (x, y)| a.max((x - y).abs()));
                    max_change = max_change.max(change);
                }
            }
        }
    }
    (maxima, max_change)
}

#[test]
fn long_vigorous_motion_gives_bounded_centimetre_dynamic_offsets() {
    const FRAMES: usize = 2000;
    for latent in BOTH {
        let (maxima, change) = stream(latent, FRAMES, decode_every(), motion);
        // Frames 0 and 1 give no offsets (research start-up).
        assert_eq!(&maxima[..2], &[0.0, 0.0]);
        let moving = &maxima[2..];
        let peak = moving.iter().fold(0.0f32, |a, &b| a.max(b));
        let typical = {
            let mut s = moving.to_vec();
            s.sort_by(f32::total_cmp);
            s[s.len() / 2]
        };
        eprintln!(
            "{latent:?}: {FRAMES} frames ({} decoded), max |offset| peak {:.2} cm, median frame {:.2} cm, largest change {:.2} cm",
            moving.len(),
            peak * 100.0,
            typical * 100.0,
            change * 100.0
        );
        // Bounded: no frame beyond 5 cm. Centimetre-sized: the peak is at least 4 mm (measured:
        // 8 mm for z = 8 and 25 mm for z = 100 over all frames, 6 and 18 mm over the frames the
        // debug build decodes).
        assert!(peak <= 0.05, "{latent:?}: offsets reach {peak} m");
        assert!(peak >= 0.004, "{latent:?}: offsets peak at only {peak} m");
        // Dynamic: offsets change over time by millimetres at least.
        assert!(change >= 0.002, "{latent:?}: offsets barely change ({change} m)");
    }
}

#[test]
fn standing_still_gives_small_offsets() {
    // The output mean cancels the decoder's rest output: a character standing still at the rest
    // pose has offsets of about a millimetre (the seeded mean field), far below the motion's.
    for latent in BOTH {
        let (maxima, _) = stream(latent, 300, 100, |_| ([0.0; 72], [0.0; 3]));
        let last = *maxima.last().unwrap();
        eprintln!("{latent:?}: standing still, max |offset| {:.3} cm", last * 100.0);
        assert!(last < 0.003, "{latent:?}: standing still, offsets {last} m");
    }
}
