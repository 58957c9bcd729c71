//! Fuzz target: arbitrary bytes restored as a state blob into a warmed-up character of the
//! research_small model (body + dynamics). `Character::restore_state` must never panic; on an
//! error the character must be unchanged (same state blob, same outputs); after a successful
//! restore the character must step without panicking and save a blob that restores again.
//!
//! The first byte selects how the rest is used (the checksum gate would stop almost every
//! mutation otherwise):
//! - `mode % 4 == 0`: the rest is the blob;
//! - `1`: the rest with its last 8 bytes replaced by the correct FNV-1a checksum;
//! - `2` and `3`: the warmed character's valid blob, XORed from byte offset
//!   `u16(rest[0..2]) % len` with `rest[2..]`, then re-checksummed (mode 2) or not (mode 3).
#![no_main]

use dsnet::character::{Character, STATE_CHECKSUM_LEN};
use dsnet::model::{Model, ModelParams};
use libfuzzer_sys::fuzz_target;
use std::sync::{Arc, OnceLock};

const RESEARCH_BODY: &[u8] = include_bytes!("../../tests/fixtures/research_small.body.safetensors");
const RESEARCH_DYNAMICS: &[u8] =
    include_bytes!("../../tests/fixtures/research_small.dsnet.safetensors");

/// A character of research_small stepped past the start-up frames, and its blob.
fn warmed() -> &'static (Character, Vec<u8>) {
    static WARMED: OnceLock<(Character, Vec<u8>)> = OnceLock::new();
    WARMED.get_or_init(|| {
        let model = Model::from_bytes(
            Some(RESEARCH_BODY),
            Some(RESEARCH_DYNAMICS),
            &ModelParams::default(),
        )
        .expect("research_small loads");
        let mut ch = Character::new(Arc::new(model), &[0.5, -0.25]).expect("a character");
        let j = ch.model().num_joints();
        for f in 0..5 {
            let pose: Vec<f32> = (0..3 * j).map(|i| 0.03 * ((i * 7 + f) % 11) as f32).collect();
            ch.step(&pose, &[0.01 * f as f32, 0.0, 0.0]).expect("a valid step");
        }
        let blob = ch.save_state();
        (ch, blob)
    })
}

/// FNV-1a 64 (FORMAT.md section 3's checksum).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

fn resign(blob: &mut [u8]) {
    if blob.len() >= STATE_CHECKSUM_LEN {
        let end = blob.len() - STATE_CHECKSUM_LEN;
        let sum = fnv1a(&blob[..end]);
        blob[end..].copy_from_slice(&sum.to_le_bytes());
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else { return };
    let (base, valid) = warmed();
    let blob = match mode % 4 {
        0 => rest.to_vec(),
        1 => {
            let mut b = rest.to_vec();
            resign(&mut b);
            b
        }
        m => {
            let mut b = valid.clone();
            if rest.len() >= 2 {
                let at = u16::from_le_bytes([rest[0], rest[1]]) as usize % b.len();
                for (x, y) in b[at..].iter_mut().zip(&rest[2..]) {
                    *x ^= y;
                }
            }
            if m == 2 {
                resign(&mut b);
            }
            b
        }
    };
    let mut ch = base.clone();
    match ch.restore_state(&blob) {
        Err(_) => {
            assert!(ch.save_state() == *valid, "a failed restore changed the state");
            assert!(ch.vertices() == base.vertices(), "a failed restore changed the vertices");
            assert!(ch.dynamic_offsets() == base.dynamic_offsets(), "... the dynamic offsets");
            assert!(ch.latent() == base.latent(), "... the latent");
        }
        Ok(()) => {
            let again = ch.save_state();
            let j = ch.model().num_joints();
            let _ = ch.step(&vec![0.1f32; 3 * j], &[0.0, 0.0, 0.0]);
            let mut other = base.clone();
            other.restore_state(&again).expect("a saved blob restores");
        }
    }
});
