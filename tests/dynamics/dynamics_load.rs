//! Dynamics files written here in Rust from the golden research state dict and graph
//! (independently of the Python exporter), loaded with `DynamicsModel`, and a corpus of malformed
//! variants of that file, each refused at load with an error naming the problem.

use crate::dyn_support;

use dsnet::body::BodyModel;
use dsnet::dynamics::DynamicsModel;
use dsnet::format::TensorWriter;
use dsnet::kernels::{Csr, Kernels};
use dyn_support::{max_abs_diff, scaled_laplacian, upsample_matrix, Fixture};
use std::collections::BTreeMap;

/// An editable dynamics file: metadata strings and named tensors.
#[derive(Clone)]
struct Spec {
    meta: BTreeMap<String, String>,
    f32s: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    i32s: BTreeMap<String, (Vec<usize>, Vec<i32>)>,
}

impl Spec {
    fn f32(&mut self, name: &str, shape: &[usize], v: Vec<f32>) {
        self.f32s.insert(name.into(), (shape.to_vec(), v));
    }
    fn csr(&mut self, prefix: &str, m: &Csr) {
        let indptr: Vec<i32> = m.indptr.iter().map(|&i| i as i32).collect();
        let indices: Vec<i32> = m.indices.iter().map(|&i| i as i32).collect();
        self.i32s.insert(format!("{prefix}.indptr"), (vec![indptr.len()], indptr));
        self.i32s.insert(format!("{prefix}.indices"), (vec![indices.len()], indices));
        self.f32(&format!("{prefix}.values"), &[m.values.len()], m.values.clone());
    }
    fn remove(&mut self, name: &str) {
        assert!(self.f32s.remove(name).is_some() || self.i32s.remove(name).is_some(), "{name}");
    }
    fn bytes(&self) -> Vec<u8> {
        let mut w = TensorWriter::new();
        for (k, v) in &self.meta {
            w.metadata(k, v.clone());
        }
        for (k, (s, v)) in &self.f32s {
            w.f32(k, s, v);
        }
        for (k, (s, v)) in &self.i32s {
            w.i32(k, s, v);
        }
        w.to_bytes()
    }
    fn load(&self) -> dsnet::Result<DynamicsModel> {
        DynamicsModel::from_bytes(&self.bytes())
    }
    /// Replaces `from` by `to` in metadata `key` (which must contain it).
    fn edit(&mut self, key: &str, from: &str, to: &str) {
        let v = self.meta.get_mut(key).unwrap();
        assert!(v.contains(from), "{key}: {from} not in {v}");
        *v = v.replacen(from, to, 1);
    }
}

/// FNV-1a 64 as FORMAT.md section 1 defines it.
fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    let mut h = 0xcbf29ce484222325u64;
    for b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

/// The research_small model as a dynamics file, built from the golden state dict and graph.
fn research_spec() -> Spec {
    let sd = Fixture::open("research_small.state_dict.safetensors");
    let graph = Fixture::open("research_small.graph.safetensors");
    let mut s = Spec { meta: BTreeMap::new(), f32s: BTreeMap::new(), i32s: BTreeMap::new() };
    // Topology fingerprint from the level-0 graph's edges (FORMAT.md: equal to the mesh's edge
    // set), rest-shape fingerprint from the body's template bytes.
    let (shape, idx) = graph.indices("adjacency.0");
    let e = shape[1];
    let mut edges: Vec<(u32, u32)> =
        (0..e).map(|k| (idx[k].min(idx[e + k]) as u32, idx[k].max(idx[e + k]) as u32)).collect();
    edges.sort();
    edges.dedup();
    let topology =
        fnv1a(edges.iter().flat_map(|(a, b)| a.to_le_bytes().into_iter().chain(b.to_le_bytes())));
    let body = BodyModel::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/research_small.body.safetensors"
    ))
    .unwrap();
    let rest = fnv1a(body.template.iter().flat_map(|v| v.to_le_bytes()));
    assert_eq!(format!("{topology:016x}"), body.fingerprint_topology());
    let m = &mut s.meta;
    m.insert("format".into(), "dsnet-dynamics".into());
    m.insert("format_version".into(), "1".into());
    m.insert("frame_rate".into(), "60".into());
    m.insert("startup".into(), "research".into());
    m.insert(
        "body".into(),
        format!(r#"{{"num_vertices": 572, "num_joints": 24, "topology": "{topology:016x}", "rest_shape": "{rest:016x}"}}"#),
    );
    // dt and divisor left to their defaults (1 / frame_rate, 60).
    m.insert(
        "input".into(),
        r#"{"kind": "features", "blocks": [
            {"type": "research_angular_velocity", "joints": 22},
            {"type": "research_root_terms"},
            {"type": "research_angular_acceleration", "joints": 22},
            {"type": "pose_axis_angle", "joints": [0,1,2,3,4,5,6,7,8,9,10,11,12,13,14,15,16,17,18,19,20,21]}]}"#
            .into(),
    );
    m.insert(
        "network".into(),
        r#"[{"type": "lstm", "in": 204, "hidden": 16}, {"type": "lstm", "in": 16, "hidden": 16},
            {"type": "dense", "in": 16, "out": 8, "activation": "linear", "bias": true}]"#
            .into(),
    );
    m.insert(
        "decoder".into(),
        r#"[{"type": "dense", "in": 8, "out": 384, "activation": "relu", "bias": true},
            {"type": "reshape", "vertices": 12, "channels": 32},
            {"type": "upsample", "from": 12, "to": 40},
            {"type": "cheb_conv", "vertices": 40, "in": 32, "out": 32, "order": 6, "bias": true, "activation": "relu"},
            {"type": "upsample", "from": 40, "to": 150},
            {"type": "cheb_conv", "vertices": 150, "in": 32, "out": 16, "order": 6, "bias": true, "activation": "relu"},
            {"type": "upsample", "from": 150, "to": 572},
            {"type": "cheb_conv", "vertices": 572, "in": 16, "out": 16, "order": 6, "bias": true, "activation": "relu"},
            {"type": "cheb_conv", "vertices": 572, "in": 16, "out": 3, "order": 6, "bias": false, "activation": "linear"}]"#
            .into(),
    );
    for l in 0..2 {
        let i = if l == 0 { 204 } else { 16 };
        s.f32(
            &format!("network.{l}.weight_ih"),
            &[64, i],
            sd.f32(&format!("lstm.weight_ih_l{l}"), &[64, i]),
        );
        s.f32(
            &format!("network.{l}.weight_hh"),
            &[64, 16],
            sd.f32(&format!("lstm.weight_hh_l{l}"), &[64, 16]),
        );
        let (bi, bh) = (
            sd.f64(&format!("lstm.bias_ih_l{l}"), &[64]),
            sd.f64(&format!("lstm.bias_hh_l{l}"), &[64]),
        );
        s.f32(
            &format!("network.{l}.bias"),
            &[64],
            bi.iter().zip(&bh).map(|(a, b)| (a + b) as f32).collect(),
        );
    }
    s.f32("network.2.weight", &[8, 16], sd.f32("feat_layer.weight", &[8, 16]));
    s.f32("network.2.bias", &[8], sd.f32("feat_layer.bias", &[8]));
    s.f32("decoder.0.weight", &[384, 8], sd.f32("dec_lin.weight", &[384, 8]));
    s.f32("decoder.0.bias", &[384], sd.f32("dec_lin.bias", &[384]));
    for (stage, level) in [(2, 2), (4, 1), (6, 0)] {
        s.csr(&format!("decoder.{stage}"), &upsample_matrix(&graph, level));
    }
    for (stage, cheb, level, v, cin, cout) in
        [(3, 0, 2, 40, 32, 32), (5, 1, 1, 150, 32, 16), (7, 2, 0, 572, 16, 16)]
    {
        s.f32(
            &format!("decoder.{stage}.weight"),
            &[6, cin, cout],
            sd.f32(&format!("cheb_dec.{cheb}.weight"), &[6, cin, cout]),
        );
        s.f32(
            &format!("decoder.{stage}.bias"),
            &[cout],
            sd.f32(&format!("cheb_dec.{cheb}.bias"), &[cout]),
        );
        s.csr(&format!("decoder.{stage}.laplacian"), &scaled_laplacian(&graph, level, v, v));
    }
    s.f32("decoder.8.weight", &[6, 16, 3], sd.f32("cheb_dec.3.weight", &[6, 16, 3]));
    s.csr("decoder.8.laplacian", &scaled_laplacian(&graph, 3, 12, 572));
    s.f32("output.mean", &[1716], graph.f32("mean", &[572, 3]));
    s.f32("output.std", &[1716], graph.f32("std", &[572, 3]));
    s
}

#[test]
fn rust_built_research_file_reproduces_the_offsets() {
    let model = research_spec().load().unwrap();
    let cases = Fixture::open("research_small.cases.safetensors");
    let poses = cases.f32("poses", &[40, 72]);
    let transl = cases.f32("transl", &[40, 3]);
    let latents = cases.f64("latents", &[38, 8]);
    let offsets = cases.f64("offsets", &[38, 572, 3]);
    let k = Kernels::scalar();
    let mut state = model.new_state();
    let mut out = vec![0.0f32; 1716];
    let (mut e_lat, mut e_off) = (0.0f64, 0.0f64);
    for n in 0..40 {
        let p = &poses[n * 72..(n + 1) * 72];
        if model.step(&k, &mut state, p, &transl[n * 3..(n + 1) * 3], &[], &mut out).unwrap() {
            let f = n - 2;
            e_lat = e_lat.max(max_abs_diff(state.latent(), &latents[f * 8..(f + 1) * 8]));
            e_off = e_off.max(max_abs_diff(&out, &offsets[f * 1716..(f + 1) * 1716]));
        }
    }
    println!("Rust-built research file: latents {e_lat:.3e}, offsets {e_off:.3e} m");
    assert!(e_lat <= 1e-5 && e_off <= 1e-5);

    // The stage calls give the same as the full step.
    let mut s2 = model.new_state();
    let mut feat = vec![0.0f32; 204];
    let mut z = vec![0.0f32; 8];
    let mut out2 = vec![0.0f32; 1716];
    let mut zeros = vec![0.0f32; 1716];
    let mut s3 = model.new_state();
    for n in 0..5 {
        let (p, t) = (&poses[n * 72..(n + 1) * 72], &transl[n * 3..(n + 1) * 3]);
        if model.step(&k, &mut s3, p, t, &[], &mut zeros).unwrap() {
            s2.history_mut().unwrap().push(p, t).unwrap();
            model.features(&s2, &[], &mut feat).unwrap();
            model.network_step(&k, &mut s2, &feat, &mut z).unwrap();
            model.decode(&k, &mut s2, &z, &mut out2).unwrap();
            assert_eq!(out2, zeros, "frame {n}");
        } else {
            s2.history_mut().unwrap().push(p, t).unwrap();
        }
    }
}

/// Loads `spec` expecting an error whose message contains every one of `words`.
#[track_caller]
fn refused(spec: &Spec, words: &[&str]) {
    match spec.load() {
        Ok(_) => panic!("loaded, expected an error mentioning {words:?}"),
        Err(e) => {
            let msg = e.to_string();
            println!("refused: {msg}");
            for w in words {
                assert!(msg.contains(w), "error `{msg}` does not mention `{w}`");
            }
        }
    }
}

#[test]
fn malformed_files_are_refused_with_the_problem_named() {
    let base = research_spec();

    let mut s = base.clone();
    s.edit("network", r#""type": "lstm", "in": 16"#, r#""type": "conv1d", "in": 16"#);
    refused(&s, &["layer 1", "unknown layer type `conv1d`"]);

    let mut s = base.clone();
    s.edit("decoder", r#""activation": "relu""#, r#""activation": "swish""#);
    refused(&s, &["stage 0", "swish"]);

    // Consecutive widths: a second LSTM reading 12 values after one giving 16.
    let mut s = base.clone();
    s.edit("network", r#""in": 16, "hidden": 16"#, r#""in": 12, "hidden": 16"#);
    s.f32("network.1.weight_ih", &[64, 12], vec![0.0; 64 * 12]);
    refused(&s, &["layer 1", "12", "layer 0", "16"]);

    // The decoder's first stage against the network's output.
    let mut s = base.clone();
    s.edit("decoder", r#""in": 8, "out": 384"#, r#""in": 9, "out": 384"#);
    s.f32("decoder.0.weight", &[384, 9], vec![0.0; 384 * 9]);
    refused(&s, &["stage 0", "9", "8"]);

    // Reshape, up-sampling and convolution sizes.
    let mut s = base.clone();
    s.edit("decoder", r#""vertices": 12, "channels": 32"#, r#""vertices": 12, "channels": 31"#);
    refused(&s, &["stage 1", "reshape"]);
    let mut s = base.clone();
    s.edit("decoder", r#""vertices": 40, "in": 32"#, r#""vertices": 41, "in": 32"#);
    refused(&s, &["decoder.3.laplacian.indptr", "shape"]);

    // The last convolution's operator not embedded in the full mesh (12 x 12 instead of 572 x 572).
    let graph = Fixture::open("research_small.graph.safetensors");
    let mut s = base.clone();
    s.csr("decoder.8.laplacian", &scaled_laplacian(&graph, 3, 12, 12));
    refused(&s, &["decoder.8.laplacian.indptr"]);

    // An operator entry out of range.
    let mut s = base.clone();
    s.i32s.get_mut("decoder.3.laplacian.indices").unwrap().1[5] = 40;
    refused(&s, &["decoder.3.laplacian.indices", "out of range"]);

    // Missing tensors.
    for name in [
        "network.0.weight_ih",
        "network.2.bias",
        "decoder.5.laplacian.values",
        "decoder.8.weight",
        "decoder.4.indptr",
    ] {
        let mut s = base.clone();
        s.remove(name);
        refused(&s, &[name, "missing"]);
    }
    let mut s = base.clone();
    s.remove("output.std");
    refused(&s, &["output.std", "missing"]);

    // Wrong weight shape, non-finite weight, zero std.
    let mut s = base.clone();
    s.f32("network.0.weight_ih", &[64, 203], vec![0.0; 64 * 203]);
    refused(&s, &["network.0.weight_ih", "shape"]);
    let mut s = base.clone();
    s.f32s.get_mut("decoder.7.weight").unwrap().1[3] = f32::NAN;
    refused(&s, &["decoder.7.weight", "not finite"]);
    let mut s = base.clone();
    s.f32s.get_mut("output.std").unwrap().1[10] = 0.0;
    refused(&s, &["output.std", "zero"]);

    // A file for another body size, and bad body metadata.
    let mut s = base.clone();
    s.edit("body", r#""num_vertices": 572"#, r#""num_vertices": 6890"#);
    refused(&s, &["6890", "1716"]);
    let mut s = base.clone();
    s.edit("body", r#""topology": ""#, r#""topology": "zz"#);
    refused(&s, &["body", "topology"]);
    let mut s = base.clone();
    s.meta.remove("body");
    refused(&s, &["body", "missing"]);

    // Feature blocks.
    let mut s = base.clone();
    s.edit("input", r#""joints": [0,1,"#, r#""joints": [30,1,"#);
    refused(&s, &["feature block 3", "joint 30"]);
    let mut s = base.clone();
    s.edit("input", r#"{"type": "research_root_terms"}"#, r#"{"type": "root_jerk"}"#);
    refused(&s, &["feature block 1", "root_jerk"]);
    let mut s = base.clone();
    s.edit("input", r#""joints": 22}"#, r#""joints": 22, "dt": -1}"#);
    refused(&s, &["feature block 0", "dt"]);

    // Metadata.
    let mut s = base.clone();
    s.meta.insert("format_version".into(), "2".into());
    refused(&s, &["format_version", "2"]);
    let mut s = base.clone();
    s.meta.insert("format".into(), "dsnet-body".into());
    refused(&s, &["format", "dsnet-body"]);
    let mut s = base.clone();
    s.meta.insert("startup".into(), "warm".into());
    refused(&s, &["startup", "warm"]);
    let mut s = base.clone();
    s.meta.insert("frame_rate".into(), "-60".into());
    refused(&s, &["frame_rate"]);
    for absurd in ["1e-300", "1e9"] {
        let mut s = base.clone();
        s.meta.insert("frame_rate".into(), absurd.into());
        refused(&s, &["frame_rate", absurd]);
    }
    for divisor in ["-1", "0"] {
        let mut s = base.clone();
        s.edit(
            "input",
            r#"{"type": "research_root_terms"}"#,
            &format!(r#"{{"type": "research_root_terms", "divisor": {divisor}}}"#),
        );
        refused(&s, &["feature block 1", "divisor"]);
    }
    // A bias tensor the layer would ignore means the metadata and the tensors disagree.
    let mut s = base.clone();
    s.f32("decoder.8.bias", &[3], vec![0.0; 3]);
    refused(&s, &["decoder.8.bias", "\"bias\": false"]);
    let mut s = base.clone();
    s.meta.remove("network");
    refused(&s, &["network", "missing"]);
    let mut s = base.clone();
    s.meta.insert("network".into(), "[{\"type\": \"lstm\", \"in\": 204".into());
    refused(&s, &["network", "JSON"]);
    let mut s = base.clone();
    s.edit("network", r#""type": "lstm", "in": 204, "hidden": 16"#, r#""type": "lstm", "in": 204"#);
    refused(&s, &["layer 0", "hidden"]);
    let mut s = base.clone();
    s.edit("network", r#"{"type": "dense", "in": 16"#, r#"{"type": "upsample", "in": 16"#);
    refused(&s, &["layer 2", "decoder stage"]);
}

#[test]
fn arbitrary_bytes_never_panic() {
    let bytes = research_spec().bytes();
    // Every truncation in the header and a spread of truncations in the data.
    let header_end = 8 + u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    for n in (0..header_end + 64).chain((header_end..bytes.len()).step_by(997)) {
        assert!(DynamicsModel::from_bytes(&bytes[..n]).is_err(), "truncated at {n}");
    }
    // Byte substitutions across the header: each gives a model or an error, never a panic.
    let mut loaded = 0;
    for pos in (8..header_end).step_by(5) {
        for b in [b'0', b'9', b'"', b'{', b']', b'-', 0xff] {
            let mut m = bytes.clone();
            m[pos] = b;
            if DynamicsModel::from_bytes(&m).is_ok() {
                loaded += 1;
            }
        }
    }
    println!("{loaded} header mutations still loaded (changed values that stay valid)");
}

#[test]
fn state_saved_mid_sequence_restores_bit_identically() {
    let model = research_spec().load().unwrap();
    let cases = Fixture::open("research_small.cases.safetensors");
    let poses = cases.f32("poses", &[40, 72]);
    let transl = cases.f32("transl", &[40, 3]);
    let k = Kernels::scalar();
    let frame = |n: usize| (&poses[n * 72..(n + 1) * 72], &transl[n * 3..(n + 1) * 3]);
    let mut a = model.new_state();
    let mut out_a = vec![0.0f32; 1716];
    for n in 0..17 {
        let (p, t) = frame(n);
        model.step(&k, &mut a, p, t, &[], &mut out_a).unwrap();
    }
    // Save: frames pushed, history values, recurrent state.
    let h = a.history().unwrap();
    let (frames, history) = (h.frames_pushed(), h.values().to_vec());
    let recurrent = a.network().values().to_vec();
    let mut b = model.new_state();
    b.history_mut().unwrap().restore(frames, &history).unwrap();
    b.network_mut().restore(&recurrent).unwrap();
    let mut out_b = vec![0.0f32; 1716];
    for n in 17..40 {
        let (p, t) = frame(n);
        assert!(model.step(&k, &mut a, p, t, &[], &mut out_a).unwrap());
        assert!(model.step(&k, &mut b, p, t, &[], &mut out_b).unwrap());
        assert_eq!(out_a, out_b, "frame {n}");
        assert_eq!(a.latent(), b.latent());
    }
    // A failed step (bad pose) leaves the state untouched.
    let before = a.clone();
    assert!(model.step(&k, &mut a, &poses[..71], &transl[..3], &[], &mut out_a).is_err());
    let mut nan_pose = poses[..72].to_vec();
    nan_pose[5] = f32::NAN;
    assert!(model.step(&k, &mut a, &nan_pose, &transl[..3], &[], &mut out_a).is_err());
    assert!(model.step(&k, &mut a, &poses[..72], &transl[..3], &[], &mut out_a[..10]).is_err());
    assert!(a == before, "a failed step changed the state");
}
