//! Writes the seed corpora of the fuzz targets into `fuzz/corpus/<target>/` (or the directory
//! given as the first argument): valid files and blobs prefixed with the targets' mode bytes,
//! so that the fuzzer starts from inputs that reach the deep validators.

use dsnet::character::Character;
use dsnet::format::Json;
use dsnet::model::{Model, ModelParams};
use std::path::{Path, PathBuf};
use std::sync::Arc;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures");

/// The metadata keys of `dynamics_loader`'s JSON modes 1..=7 (same order as the target).
const KEYS: [&str; 7] =
    ["network", "decoder", "input", "body", "frame_rate", "startup", "format_version"];

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!("{FIXTURES}/{name}")).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn write(dir: &Path, name: &str, mode: u8, bytes: &[u8]) {
    std::fs::create_dir_all(dir).unwrap();
    let mut v = vec![mode];
    v.extend_from_slice(bytes);
    std::fs::write(dir.join(name), &v).unwrap();
    println!("{:>9} bytes  {}", v.len(), dir.join(name).display());
}

fn metadata(file: &[u8]) -> Vec<(String, String)> {
    let n = u64::from_le_bytes(file[..8].try_into().unwrap()) as usize;
    let header = Json::parse(std::str::from_utf8(&file[8..8 + n]).unwrap()).unwrap();
    header
        .get("__metadata__")
        .and_then(Json::as_object)
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.as_str().unwrap().to_string()))
        .collect()
}

fn main() {
    let root = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../corpus")));

    // body_loader: raw body files (no mode byte).
    capi_sequence_seeds(&root);

    let dir = root.join("body_loader");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("body_small"), fixture("body_small.body.safetensors")).unwrap();
    println!("body_loader: body_small.body.safetensors");

    // dynamics_loader: whole files (mode 0) and every metadata value the JSON modes replace.
    let dir = root.join("dynamics_loader");
    for name in ["research_small", "keras_small", "keras_gru_small", "torch_gru_small"] {
        let file = fixture(&format!("{name}.dsnet.safetensors"));
        write(&dir, &format!("file_{name}"), 0, &file);
        for (key, value) in metadata(&file) {
            if let Some(k) = KEYS.iter().position(|&x| x == key) {
                write(&dir, &format!("meta_{name}_{key}"), k as u8 + 1, value.as_bytes());
            }
        }
    }

    // state_blob: the blob of the target's warmed character (same betas and poses as
    // fuzz_targets/state_blob.rs), raw (mode 0), to re-sign (1), and edits of it (2, 3).
    let model = Model::from_bytes(
        Some(&fixture("research_small.body.safetensors")),
        Some(&fixture("research_small.dsnet.safetensors")),
        &ModelParams::default(),
    )
    .unwrap();
    let mut ch = Character::new(Arc::new(model), &[0.5, -0.25]).unwrap();
    let j = ch.model().num_joints();
    for f in 0..5 {
        let pose: Vec<f32> = (0..3 * j).map(|i| 0.03 * ((i * 7 + f) % 11) as f32).collect();
        ch.step(&pose, &[0.01 * f as f32, 0.0, 0.0]).unwrap();
    }
    let blob = ch.save_state();
    let dir = root.join("state_blob");
    write(&dir, "blob", 0, &blob);
    write(&dir, "blob_resign", 1, &blob);
    // XOR edits at each header field (magic, version, identity, frames, history frames,
    // the six lengths) and at the first data value.
    for at in [0u16, 4, 8, 16, 24, 32, 36, 40, 44, 48, 52, 56] {
        let mut edit = at.to_le_bytes().to_vec();
        edit.extend_from_slice(&[1, 0, 0, 0]);
        write(&dir, &format!("edit_{at}"), 2, &edit);
        write(&dir, &format!("edit_{at}_unsigned"), 3, &edit);
    }
}

/// capi_sequence: call sequences (opcode byte + argument bytes, see
/// fuzz_targets/capi_sequence.rs): each call alone, and a game loop mixing them.
fn capi_sequence_seeds(root: &Path) {
    let dir = root.join("capi_sequence");
    std::fs::create_dir_all(&dir).unwrap();
    // (name, bytes): step, advance, set_betas, save, restore, clone, teleport, gain, decode
    // interval, dynamics off, vertex weights, reset, batch step, batch advance.
    let calls: [(&str, &[u8]); 14] = [
        ("step", &[0x00, 5, 50, 100, 0]),
        ("advance", &[0x02, 7, 80, 100, 6]),
        ("set_betas", &[0x05, 10, 140]),
        ("save", &[0x06]),
        ("restore_flip", &[0x06, 0x07, 2, 9]),
        ("clone", &[0x08]),
        ("teleport", &[0x09, 3, 60, 120]),
        ("gain", &[0x0a, 50]),
        ("decode_interval", &[0x0b, 4]),
        ("dynamics_off", &[0x0c, 128]),
        ("vertex_weights", &[0x0d, 4]),
        ("reset", &[0x0e]),
        ("batch_step", &[0x0f, 0x0b, 1, 30, 2, 40, 3, 50]),
        ("batch_advance", &[0x0f, 0x8b, 1, 30, 2, 40, 3, 50, 7]),
    ];
    let mut game_loop = Vec::new();
    for (name, bytes) in calls {
        std::fs::write(dir.join(name), bytes).unwrap();
        game_loop.extend_from_slice(&[0x02, game_loop.len() as u8, 60, 100, 6]);
        game_loop.extend_from_slice(bytes);
    }
    std::fs::write(dir.join("game_loop"), &game_loop).unwrap();
    println!("capi_sequence: {} seeds", calls.len() + 1);
}
