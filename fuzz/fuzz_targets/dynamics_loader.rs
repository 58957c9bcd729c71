//! Fuzz target: arbitrary bytes through the dynamics loader (`DynamicsModel::from_bytes`) and,
//! when they load, through the model build that checks them against a body and one streamed
//! step (a `Character` for feature input, a `Network` for raw input). Nothing may panic.
//!
//! The first byte selects how the rest is used (so the fuzzer reaches the JSON validators
//! without having to keep a safetensors header consistent):
//! - `mode % 8 == 0`: the rest is a whole dynamics file;
//! - `mode % 8 == k` (1..=7): the rest, if UTF-8, replaces metadata key `KEYS[k - 1]` of the
//!   research_small dynamics file (tensors kept), and that file is loaded.
#![no_main]

use dsnet::body::BodyModel;
use dsnet::character::Character;
use dsnet::dynamics::DynamicsModel;
use dsnet::format::Json;
use dsnet::model::{Model, ModelParams};
use dsnet::runner::NetworkRunner;
use libfuzzer_sys::fuzz_target;
use std::sync::{Arc, OnceLock};

const RESEARCH_BODY: &[u8] = include_bytes!("../../tests/fixtures/research_small.body.safetensors");
const RESEARCH_DYNAMICS: &[u8] =
    include_bytes!("../../tests/fixtures/research_small.dsnet.safetensors");

/// Metadata keys the JSON modes replace.
const KEYS: [&str; 7] =
    ["network", "decoder", "input", "body", "frame_rate", "startup", "format_version"];

fn research_body() -> &'static BodyModel {
    static BODY: OnceLock<BodyModel> = OnceLock::new();
    BODY.get_or_init(|| BodyModel::from_bytes(RESEARCH_BODY).expect("the research_small body"))
}

/// The research_small file's header (parsed once) and its tensor data.
fn research_parts() -> &'static (Json, &'static [u8]) {
    static PARTS: OnceLock<(Json, &'static [u8])> = OnceLock::new();
    PARTS.get_or_init(|| {
        let n = u64::from_le_bytes(RESEARCH_DYNAMICS[..8].try_into().unwrap()) as usize;
        let text = std::str::from_utf8(&RESEARCH_DYNAMICS[8..8 + n]).unwrap();
        (Json::parse(text).unwrap(), &RESEARCH_DYNAMICS[8 + n..])
    })
}

/// The research_small file with metadata `key` replaced by `value`.
fn with_metadata(key: &str, value: &str) -> Vec<u8> {
    let (header, data) = research_parts();
    let Json::Object(entries) = header else { unreachable!() };
    let entries: Vec<(String, Json)> = entries
        .iter()
        .map(|(k, v)| {
            if k != "__metadata__" {
                return (k.clone(), v.clone());
            }
            let Json::Object(meta) = v else { unreachable!() };
            let mut meta: Vec<(String, Json)> =
                meta.iter().filter(|(m, _)| m != key).cloned().collect();
            meta.push((key.to_string(), Json::String(value.to_string())));
            (k.clone(), Json::Object(meta))
        })
        .collect();
    let text = Json::Object(entries).to_json_string();
    let mut out = (text.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(text.as_bytes());
    out.extend_from_slice(data);
    out
}

/// Loads `bytes` as a dynamics file; a file that loads is built into a model and stepped.
fn exercise(bytes: &[u8]) {
    let Ok(dynamics) = DynamicsModel::from_bytes(bytes) else { return };
    let params = ModelParams::default();
    if dynamics.is_raw() {
        let mut net = NetworkRunner::from_bytes(bytes, &params).expect("a raw file that loads");
        let x = vec![0.25f32; net.input_width()];
        let mut y = vec![0.0f32; net.output_width()];
        let _ = net.step(&x, &mut y);
        return;
    }
    let Some(spec) = dynamics.body() else { return };
    // The research_small body (cheap to clone), or the demo body for a 6890-vertex file.
    let body = if spec.num_vertices == 6890 {
        dsnet::demo::body::demo_body()
    } else {
        research_body().clone()
    };
    let Ok(model) = Model::from_parts(body, Some(dynamics), &params) else { return };
    let mut ch = Character::new(Arc::new(model), &[]).expect("a character of a valid model");
    let j = ch.model().num_joints();
    for f in 0..3 {
        let pose: Vec<f32> = (0..3 * j).map(|i| 0.02 * ((i + f) % 5) as f32).collect();
        let _ = ch.step(&pose, &[0.0, 0.0, 0.01 * f as f32]);
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else { return };
    match mode % 8 {
        0 => exercise(rest),
        k => {
            if let Ok(text) = std::str::from_utf8(rest) {
                exercise(&with_metadata(KEYS[k as usize - 1], text));
            }
        }
    }
});
