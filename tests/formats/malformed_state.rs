//! Malformed character state blobs (FORMAT.md section 3) restored into warmed-up characters:
//! every truncation, every single bit flip (the research_small blob; a seeded sample of the
//! demo's, which holds 6890 x 3 offsets), wrong magic, version and model identity, lying length
//! fields (huge, zero, off by one, resized to match), inconsistent frame counters, non-finite
//! payloads in every region, blobs of other models; in Rust and through the C API.
//!
//! Every refused blob must leave the character exactly as it was: the same blob when saved
//! again, the same outputs, and the same next step (bit for bit) as an untouched copy.
//! Mutations behind the checksum are re-signed (the checksum recomputed) so that they reach the
//! validation after it.

use crate::corpus_support;

use corpus_support::Rng;
use dsnet::capi::character::{
    dsnet_character, dsnet_character_free, dsnet_character_new, dsnet_character_restore_state,
    dsnet_character_save_state, dsnet_character_state_size, dsnet_character_step,
};
use dsnet::capi::model::{dsnet_model_free, dsnet_model_load_with_dynamics_from_memory};
use dsnet::capi::{dsnet_last_error, dsnet_status};
use dsnet::character::{Character, STATE_CHECKSUM_LEN, STATE_HEADER_LEN, STATE_VERSION};
use dsnet::demo::dynamics::DemoLatent;
use dsnet::model::{Model, ModelParams};
use std::ffi::CStr;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::ptr::{null, null_mut};
use std::sync::Arc;

fn fixture(name: &str) -> Vec<u8> {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// A pose of `j` joints that moves with the frame number.
fn pose(j: usize, frame: usize) -> Vec<f32> {
    (0..3 * j).map(|i| 0.04 * (((i * 7 + frame * 3) % 11) as f32 - 5.0) / 5.0).collect()
}

/// A character stepped `frames` times (past the research start-up frames).
fn warmed(model: Model, frames: usize) -> Character {
    let betas: Vec<f32> = (0..model.num_betas().min(3)).map(|i| 0.3 - 0.2 * i as f32).collect();
    let mut ch = Character::new(Arc::new(model), &betas).unwrap();
    let j = ch.model().num_joints();
    for f in 0..frames {
        ch.step(&pose(j, f), &[0.01 * f as f32, 0.0, -0.005 * f as f32]).unwrap();
    }
    ch
}

fn research_model() -> Model {
    Model::from_bytes(
        Some(&fixture("research_small.body.safetensors")),
        Some(&fixture("research_small.dsnet.safetensors")),
        &ModelParams::default(),
    )
    .unwrap()
}

/// FNV-1a 64 as FORMAT.md section 3 defines the checksum.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

/// Recomputes the trailing checksum, so a mutation reaches the checks behind it.
fn resign(mut blob: Vec<u8>) -> Vec<u8> {
    let end = blob.len() - STATE_CHECKSUM_LEN;
    let sum = fnv1a(&blob[..end]);
    blob[end..].copy_from_slice(&sum.to_le_bytes());
    blob
}

fn put_u32(blob: &mut [u8], at: usize, v: u32) {
    blob[at..at + 4].copy_from_slice(&v.to_le_bytes());
}
fn put_u64(blob: &mut [u8], at: usize, v: u64) {
    blob[at..at + 8].copy_from_slice(&v.to_le_bytes());
}
fn get_u32(blob: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(blob[at..at + 4].try_into().unwrap())
}

/// The regions of a blob's f32 data (FORMAT.md 3), as (name, first byte, bytes).
fn regions(blob: &[u8]) -> Vec<(&'static str, usize, usize)> {
    let n = |i: usize| 4 * get_u32(blob, 32 + 4 * i) as usize;
    let (nb, np, no, nz, nh, nr) = (n(0), n(1), n(2), n(3), n(4), n(5));
    let mut at = STATE_HEADER_LEN;
    let mut out = Vec::new();
    for (name, len) in [
        ("betas", nb),
        ("pose", np),
        ("transl", 12),
        ("latent", nz),
        ("history", nh),
        ("recurrent", nr),
        ("offsets", no),
        ("previous offsets", no),
        ("decoded", no),
        ("previous decoded", no),
    ] {
        out.push((name, at, len));
        at += len;
    }
    assert_eq!(at, blob.len() - STATE_CHECKSUM_LEN);
    out
}

/// Everything observable of a character, to compare before and after a failed restore.
#[derive(PartialEq, Debug)]
struct Snapshot {
    blob: Vec<u8>,
    vertices: Vec<f32>,
    joints: Vec<f32>,
    rest_offsets: Vec<f32>,
    dynamic_offsets: Vec<f32>,
    latent: Vec<f32>,
    transforms: Vec<f32>,
    shaped_template: Vec<f32>,
    frame: u64,
}

fn snapshot(ch: &Character) -> Snapshot {
    Snapshot {
        blob: ch.save_state(),
        vertices: ch.vertices().to_vec(),
        joints: ch.joints().to_vec(),
        rest_offsets: ch.rest_offsets().to_vec(),
        dynamic_offsets: ch.dynamic_offsets().to_vec(),
        latent: ch.latent().to_vec(),
        transforms: ch.skinning_transforms().to_vec(),
        shaped_template: ch.shaped_template().to_vec(),
        frame: ch.frame_index(),
    }
}

/// A cheap check of the same: the saved blob and the vertices.
fn quick_unchanged(case: &str, ch: &Character, before: &Snapshot) {
    assert!(ch.save_state() == before.blob, "case `{case}`: a failed restore changed the state");
    assert!(ch.vertices() == &before.vertices[..], "case `{case}`: ... changed the vertices");
}

/// Restores `blob` into `ch`, catching panics.
fn restore(case: &str, ch: &mut Character, blob: &[u8]) -> dsnet::Result<()> {
    match catch_unwind(AssertUnwindSafe(|| ch.restore_state(blob))) {
        Ok(r) => r,
        Err(_) => panic!("restore_state panicked on case `{case}`"),
    }
}

/// The refusal of `blob` by `ch`, whose state must be unchanged afterwards. `full` compares
/// every output and the next step against an untouched copy.
#[track_caller]
fn must_refuse(
    case: &str,
    ch: &mut Character,
    before: &Snapshot,
    blob: &[u8],
    full: bool,
) -> dsnet::Error {
    let e = match restore(case, ch, blob) {
        Ok(()) => panic!("case `{case}`: the blob was accepted"),
        Err(e) => e,
    };
    assert!(!e.to_string().is_empty(), "case `{case}`: empty message");
    if full {
        assert_eq!(snapshot(ch), *before, "case `{case}`: a failed restore changed the character");
        assert_next_step_unchanged(case, ch, &before.blob);
    } else {
        quick_unchanged(case, ch, before);
    }
    e
}

/// The next step of `ch` equals that of a character restored from the blob it had.
fn assert_next_step_unchanged(case: &str, ch: &Character, blob: &[u8]) {
    let mut a = ch.clone();
    let mut b = Character::new(Arc::clone(ch.model()), &[]).unwrap();
    b.restore_state(blob).unwrap();
    let j = a.model().num_joints();
    let p = pose(j, 99);
    let va = a.step(&p, &[0.1, 0.0, 0.0]).unwrap().to_vec();
    let vb = b.step(&p, &[0.1, 0.0, 0.0]).unwrap().to_vec();
    assert!(va == vb, "case `{case}`: the next step differs from an untouched character's");
    assert_eq!(a.save_state(), b.save_state(), "case `{case}`: the next state differs");
}

/// A blob that restores: the character must step without panicking and save a blob that
/// restores again.
fn accepted_must_work(case: &str, ch: &mut Character) {
    let again = ch.save_state();
    let j = ch.model().num_joints();
    let stepped = catch_unwind(AssertUnwindSafe(|| {
        let _ = ch.step(&pose(j, 7), &[0.0, 0.0, 0.0]);
    }));
    assert!(stepped.is_ok(), "case `{case}`: stepping after the restore panicked");
    let mut other = Character::new(Arc::clone(ch.model()), &[]).unwrap();
    other.restore_state(&again).unwrap_or_else(|e| panic!("case `{case}`: re-save refused: {e}"));
}

#[test]
fn the_valid_blob_restores_bit_identically() {
    let ch = warmed(research_model(), 6);
    let blob = ch.save_state();
    let mut other = Character::new(Arc::clone(ch.model()), &[]).unwrap();
    other.restore_state(&blob).unwrap();
    assert_eq!(snapshot(&other), snapshot(&ch));
    assert_next_step_unchanged("valid", &ch, &blob);
    // resign() of an intact blob changes nothing.
    assert_eq!(resign(blob.clone()), blob);
}

#[test]
fn every_truncation_is_refused() {
    let mut ch = warmed(research_model(), 6);
    let before = snapshot(&ch);
    let blob = before.blob.clone();
    for n in 0..blob.len() {
        let e =
            must_refuse(&format!("truncated to {n}"), &mut ch, &before, &blob[..n], n % 997 == 0);
        assert!(e.to_string().contains("truncated"), "truncated to {n}: {e}");
    }
    for extra in [1usize, 4, 8, blob.len()] {
        let mut longer = blob.clone();
        longer.extend((0..extra).map(|i| i as u8));
        must_refuse(&format!("{extra} trailing bytes"), &mut ch, &before, &longer, true);
        // Trailing bytes re-signed are still refused (the size no longer fits the header).
        must_refuse(
            &format!("{extra} trailing bytes, re-signed"),
            &mut ch,
            &before,
            &resign(longer),
            false,
        );
    }
    assert_eq!(snapshot(&ch), before);
}

#[test]
fn every_single_bit_flip_is_refused() {
    // FNV-1a changes on any single-byte change (each step is a bijection of the running hash),
    // so every flip of data or checksum is caught; flips of the header fail earlier checks.
    let mut ch = warmed(research_model(), 6);
    let before = snapshot(&ch);
    let blob = before.blob.clone();
    let mut m = blob.clone();
    let mut saved = vec![0u8; blob.len()];
    for bit in 0..blob.len() * 8 {
        m[bit / 8] ^= 1 << (bit % 8);
        let case = || format!("bit {bit} flipped");
        if bit % 4099 == 0 {
            must_refuse(&case(), &mut ch, &before, &m, true);
        } else {
            // The cheap form of must_refuse (no allocation per case): refused, same blob.
            assert!(restore(&case(), &mut ch, &m).is_err(), "case `{}` accepted", case());
            ch.save_state_into(&mut saved).unwrap();
            assert!(saved == blob, "case `{}`: a failed restore changed the state", case());
        }
        m[bit / 8] ^= 1 << (bit % 8);
    }
    println!("{} single bit flips refused ({} byte blob)", blob.len() * 8, blob.len());
    assert_eq!(snapshot(&ch), before);
}

#[test]
fn header_fields_are_checked() {
    let mut ch = warmed(research_model(), 6);
    let before = snapshot(&ch);
    let blob = before.blob.clone();
    let mut cases: Vec<(String, Vec<u8>, &str)> = Vec::new();
    // Magic and version (also re-signed: the checksum is not what refuses them).
    for magic in [*b"DSNT", *b"dsns", [0; 4], *b"SNSD"] {
        let mut m = blob.clone();
        m[..4].copy_from_slice(&magic);
        cases.push((format!("magic {magic:?}"), m.clone(), "magic"));
        cases.push((format!("magic {magic:?}, re-signed"), resign(m), "magic"));
    }
    for v in [0, STATE_VERSION + 1, 0x0100_0000, u32::MAX] {
        let mut m = blob.clone();
        put_u32(&mut m, 4, v);
        cases.push((format!("version {v}, re-signed"), resign(m), "version"));
    }
    // Model identity: any other value is another model.
    for bit in [0, 17, 63] {
        let mut m = blob.clone();
        m[8 + bit / 8] ^= 1 << (bit % 8);
        cases.push((format!("identity bit {bit}, re-signed"), resign(m), "another model"));
    }
    // Frame counters: fewer frames than the history holds.
    let mut m = blob.clone();
    put_u64(&mut m, 16, 1);
    cases.push(("frame counter 1 < history frames, re-signed".into(), resign(m), "frame counter"));
    let mut m = blob.clone();
    put_u64(&mut m, 24, u64::MAX);
    cases.push(("history frames u64::MAX, re-signed".into(), resign(m), "frame counter"));
    // Lengths lying without a resize: the announced size no longer fits.
    let names = ["nb", "np", "no", "nz", "nh", "nr"];
    for (i, name) in names.iter().enumerate() {
        let at = 32 + 4 * i;
        let n = get_u32(&blob, at);
        let mut values = vec![0, 1, n.wrapping_add(1), u32::MAX, u32::MAX / 4, 1 << 30];
        if n > 0 {
            values.push(n - 1);
        }
        for v in values {
            if v == n {
                continue;
            }
            let mut m = blob.clone();
            put_u32(&mut m, at, v);
            cases.push((format!("{name} = {v}"), m.clone(), "announces"));
            cases.push((format!("{name} = {v}, re-signed"), resign(m), "announces"));
        }
    }
    // Lengths lying with the blob resized to match (and re-signed): another character's sizes.
    let regions = regions(&blob);
    let region_of = ["betas", "pose", "offsets", "latent", "history", "recurrent"];
    for (i, name) in names.iter().enumerate() {
        let at = 32 + 4 * i;
        let n = get_u32(&blob, at);
        // `no` sizes the four offset sections of a version-2 blob: change all of them, the last
        // first (so earlier regions keep their places).
        let mut ranges: Vec<(usize, usize)> = regions
            .iter()
            .filter(|r| {
                r.0 == region_of[i]
                    || (region_of[i] == "offsets"
                        && r.0.contains("offsets") | r.0.contains("decoded"))
            })
            .map(|r| (r.1, r.2))
            .collect();
        ranges.sort_by_key(|r| std::cmp::Reverse(r.0));
        // One value more (inserted at each region's end), one less (removed), none at all.
        let mut more = blob.clone();
        for &(start, len) in &ranges {
            more.splice(start + len..start + len, 0f32.to_le_bytes());
        }
        put_u32(&mut more, at, n + 1);
        cases.push((format!("{name} + 1 with the data"), resign(more), "do not fit"));
        if n > 0 {
            let mut less = blob.clone();
            let mut none = blob.clone();
            for &(start, len) in &ranges {
                less.drain(start + len - 4..start + len);
                none.drain(start..start + len);
            }
            put_u32(&mut less, at, n - 1);
            cases.push((format!("{name} - 1 with the data"), resign(less), "do not fit"));
            put_u32(&mut none, at, 0);
            cases.push((format!("{name} = 0 with the data"), resign(none), "do not fit"));
        }
    }
    // Two lengths trading values (the total size unchanged).
    let mut m = blob.clone();
    put_u32(&mut m, 32, get_u32(&blob, 32) + 1);
    put_u32(&mut m, 36, get_u32(&blob, 36) - 1);
    cases.push(("nb + 1, np - 1, re-signed".into(), resign(m), "do not fit"));
    // Non-finite payloads in every region (re-signed): the first value, the middle, the last.
    for (name, start, len) in &regions {
        if *len == 0 {
            continue;
        }
        for (what, x) in [
            ("NaN", f32::NAN),
            ("signalling NaN", f32::from_bits(0x7f80_0001)),
            ("negative NaN", f32::from_bits(0xffc0_0000)),
            ("+inf", f32::INFINITY),
            ("-inf", f32::NEG_INFINITY),
        ] {
            for at in [*start, start + 4 * (len / 8), start + len - 4] {
                let mut m = blob.clone();
                m[at..at + 4].copy_from_slice(&x.to_le_bytes());
                cases.push((format!("{what} in {name} at byte {at}"), resign(m), "non-finite"));
            }
        }
    }
    let total = cases.len();
    for (i, (case, m, needle)) in cases.into_iter().enumerate() {
        let e = must_refuse(&case, &mut ch, &before, &m, i % 5 == 0);
        let text = e.to_string().to_lowercase();
        assert!(
            text.contains(needle) || (needle == "non-finite" && text.contains("finite")),
            "case `{case}`: message {text:?} lacks {needle:?}"
        );
    }
    println!("{total} header and payload cases refused");
    assert_eq!(snapshot(&ch), before);
}

#[test]
fn odd_but_consistent_blobs_restore_and_step() {
    // Re-signed blobs whose values pass every check: they restore, and the character must
    // then step without panicking and save again.
    let base = warmed(research_model(), 6);
    let blob = base.save_state();
    let regions = regions(&blob);
    let mut cases: Vec<(String, Vec<u8>)> = Vec::new();
    let mut m = blob.clone();
    put_u64(&mut m, 24, 0);
    cases.push(("history frames 0".into(), resign(m)));
    let mut m = blob.clone();
    put_u64(&mut m, 24, 1);
    cases.push(("history frames 1 (mid start-up)".into(), resign(m)));
    let mut m = blob.clone();
    put_u64(&mut m, 16, 1 << 40);
    put_u64(&mut m, 24, 1 << 40);
    cases.push(("2^40 frames".into(), resign(m)));
    for (name, start, len) in &regions {
        for (what, x) in [("1e30", 1e30f32), ("-3e38", -3e38), ("subnormal", 1e-45), ("-0", -0.0)] {
            if *len == 0 {
                continue;
            }
            let mut m = blob.clone();
            m[*start..*start + 4].copy_from_slice(&x.to_le_bytes());
            cases.push((format!("{what} in {name}"), resign(m)));
        }
    }
    for (case, m) in cases {
        let mut ch = base.clone();
        // Either refused (unchanged) or accepted (and usable); never a panic.
        match restore(&case, &mut ch, &m) {
            Ok(()) => accepted_must_work(&case, &mut ch),
            Err(_) => assert_eq!(ch.save_state(), blob, "case `{case}`"),
        }
    }
}

#[test]
fn a_frame_counter_at_the_limit_does_not_panic_the_next_step() {
    // Regression case (found by the corpus, reachable by the fuzz target `state_blob`'s
    // re-sign modes): a consistent blob whose frame counter (and history count) is u64::MAX
    // passes every check of restore_state; the next step must then not overflow the counter
    // (before 08bc784 `frames += 1` panicked in debug builds, and through the C API the step
    // returned the panic status and poisoned the handle; the counter saturates now).
    let base = warmed(research_model(), 6);
    for (frames, history) in [(u64::MAX, u64::MAX), (u64::MAX, 3), (u64::MAX - 1, 3)] {
        let case = format!("frames {frames}, history {history}");
        let mut m = base.save_state();
        put_u64(&mut m, 16, frames);
        put_u64(&mut m, 24, history);
        let m = resign(m);
        let mut ch = base.clone();
        match restore(&case, &mut ch, &m) {
            Ok(()) => accepted_must_work(&case, &mut ch),
            Err(_) => assert_eq!(ch.save_state(), base.save_state(), "case `{case}`"),
        }
    }
    // The same through the C API: restoring, then stepping, never gives the panic status.
    let (model, ch) = c_research_character();
    let mut m = c_blob(ch);
    put_u64(&mut m, 16, u64::MAX);
    put_u64(&mut m, 24, u64::MAX);
    let m = resign(m);
    let p = pose(24, 1);
    // SAFETY: live handles and buffers with their lengths; handles freed once.
    unsafe {
        let s = dsnet_character_restore_state(ch, m.as_ptr(), m.len());
        assert_ne!(s, dsnet_status::Panic, "{}", c_message());
        let s = dsnet_character_step(ch, p.as_ptr(), p.len(), [0f32; 3].as_ptr(), null_mut(), 0);
        assert_ne!(s, dsnet_status::Panic, "step after the restore: {}", c_message());
        dsnet_character_free(ch);
        dsnet_model_free(model);
    }
}

#[test]
fn blobs_of_other_models_are_refused() {
    let research = warmed(research_model(), 6);
    let body_only = warmed(Model::demo(), 2);
    let demo8 =
        warmed(Model::demo_with_dynamics(DemoLatent::Z8, &ModelParams::default()).unwrap(), 4);
    let demo100 = Character::new(
        Arc::new(Model::demo_with_dynamics(DemoLatent::Z100, &ModelParams::default()).unwrap()),
        &[],
    )
    .unwrap();
    let all = [
        ("research_small", research),
        ("demo body only", body_only),
        ("demo z8", demo8),
        ("demo z100", demo100),
    ];
    for (i, (a, ca)) in all.iter().enumerate() {
        for (j, (b, cb)) in all.iter().enumerate() {
            if i == j {
                continue;
            }
            let mut target = cb.clone();
            let before = snapshot(&target);
            let e = must_refuse(
                &format!("{a} blob into {b}"),
                &mut target,
                &before,
                &ca.save_state(),
                true,
            );
            assert!(matches!(e, dsnet::Error::Mismatch(_)), "{a} into {b}: {e}");
        }
    }
}

#[test]
fn demo_blob_sampled_corruption_is_refused() {
    // The demo blob holds 6890 x 3 offsets: a seeded sample of bit flips and truncations.
    let model = Model::demo_with_dynamics(DemoLatent::Z8, &ModelParams::default()).unwrap();
    let mut ch = warmed(model, 4);
    let before = snapshot(&ch);
    let blob = before.blob.clone();
    let mut rng = Rng(23);
    let mut m = blob.clone();
    for i in 0..400 {
        let bit = if i < 100 { rng.below(STATE_HEADER_LEN * 8) } else { rng.below(blob.len() * 8) };
        m[bit / 8] ^= 1 << (bit % 8);
        must_refuse(&format!("demo bit {bit} flipped"), &mut ch, &before, &m, i % 97 == 0);
        m[bit / 8] ^= 1 << (bit % 8);
    }
    for _ in 0..100 {
        let n = rng.below(blob.len());
        must_refuse(&format!("demo truncated to {n}"), &mut ch, &before, &blob[..n], false);
    }
    // NaN in the offsets, re-signed.
    let (_, start, len) = *regions(&blob).iter().find(|r| r.0 == "offsets").unwrap();
    for _ in 0..20 {
        let at = start + 4 * rng.below(len / 4);
        let mut m = blob.clone();
        m[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        must_refuse(&format!("demo NaN at {at}"), &mut ch, &before, &resign(m), false);
    }
    assert_eq!(snapshot(&ch), before);
}

// ---- Through the C API ------------------------------------------------------------------------

fn c_message() -> String {
    // SAFETY: dsnet_last_error returns a NUL-terminated string, never NULL.
    unsafe { CStr::from_ptr(dsnet_last_error()) }.to_string_lossy().into_owned()
}

/// The character's blob saved through the C API.
fn c_blob(ch: *const dsnet_character) -> Vec<u8> {
    // SAFETY: a live character handle; the buffer holds state_size bytes.
    unsafe {
        let mut out = vec![0u8; dsnet_character_state_size(ch)];
        let mut written = 0usize;
        let s = dsnet_character_save_state(ch, out.as_mut_ptr(), out.len(), &mut written);
        assert_eq!(s, dsnet_status::Ok, "{}", c_message());
        assert_eq!(written, out.len());
        out
    }
}

/// A research_small model and a character stepped 6 frames, made through the C API.
fn c_research_character() -> (*mut dsnet::capi::dsnet_model, *mut dsnet_character) {
    let body = fixture("research_small.body.safetensors");
    let dynamics = fixture("research_small.dsnet.safetensors");
    let mut model = null_mut();
    let mut ch = null_mut();
    // SAFETY: live buffers with their lengths; out pointers to locals.
    unsafe {
        let s = dsnet_model_load_with_dynamics_from_memory(
            body.as_ptr(),
            body.len(),
            dynamics.as_ptr(),
            dynamics.len(),
            null(),
            &mut model,
        );
        assert_eq!(s, dsnet_status::Ok, "{}", c_message());
        assert_eq!(dsnet_character_new(model, null(), 0, &mut ch), dsnet_status::Ok);
        for f in 0..6 {
            let p = pose(24, f);
            let t = [0.01 * f as f32, 0.0, 0.0];
            let s = dsnet_character_step(ch, p.as_ptr(), p.len(), t.as_ptr(), null_mut(), 0);
            assert_eq!(s, dsnet_status::Ok, "{}", c_message());
        }
    }
    (model, ch)
}

#[test]
fn c_api_refuses_malformed_blobs_and_keeps_the_character() {
    let (model, ch) = c_research_character();
    let blob = c_blob(ch);
    let mut rng = Rng(31);
    let mut cases: Vec<(String, Vec<u8>, dsnet_status)> = Vec::new();
    for _ in 0..64 {
        let n = rng.below(blob.len());
        cases.push((format!("truncated to {n}"), blob[..n].to_vec(), dsnet_status::MalformedFile));
    }
    for _ in 0..128 {
        let bit = rng.below(blob.len() * 8);
        let mut m = blob.clone();
        m[bit / 8] ^= 1 << (bit % 8);
        // A flip in the version field is refused as an unknown version, elsewhere as malformed.
        let expect = if (32..64).contains(&bit) {
            dsnet_status::Unsupported
        } else {
            dsnet_status::MalformedFile
        };
        cases.push((format!("bit {bit} flipped"), m, expect));
    }
    let mut m = blob.clone();
    m[8] ^= 1;
    cases.push(("identity, re-signed".into(), resign(m), dsnet_status::Mismatch));
    let mut m = blob.clone();
    put_u32(&mut m, 4, STATE_VERSION + 1);
    cases.push(("an unknown version".into(), resign(m), dsnet_status::Unsupported));
    let mut m = blob.clone();
    put_u32(&mut m, 32 + 4 * 5, u32::MAX);
    cases.push(("nr = u32::MAX".into(), resign(m), dsnet_status::MalformedFile));
    let at = STATE_HEADER_LEN + 8;
    let mut m = blob.clone();
    m[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    cases.push(("NaN, re-signed".into(), resign(m), dsnet_status::NonFinite));
    cases.push(("empty".into(), Vec::new(), dsnet_status::MalformedFile));
    for (case, m, expect) in &cases {
        // SAFETY: a live character handle and a live buffer with its length.
        let s = unsafe {
            dsnet_character_restore_state(
                ch,
                if m.is_empty() { [0u8].as_ptr() } else { m.as_ptr() },
                m.len(),
            )
        };
        assert_ne!(s, dsnet_status::Panic, "case `{case}`: {}", c_message());
        assert_eq!(s, *expect, "case `{case}`: {}", c_message());
        assert!(!c_message().is_empty(), "case `{case}`: no message");
        assert!(c_blob(ch) == blob, "case `{case}`: a failed restore changed the character");
    }
    // SAFETY: a live character handle; a NULL blob is refused.
    let s = unsafe { dsnet_character_restore_state(ch, null(), 8) };
    assert_eq!(s, dsnet_status::NullPointer);
    assert!(c_blob(ch) == blob);
    // SAFETY: the valid blob restores; the handles are freed once.
    unsafe {
        assert_eq!(dsnet_character_restore_state(ch, blob.as_ptr(), blob.len()), dsnet_status::Ok);
        dsnet_character_free(ch);
        dsnet_model_free(model);
    }
    println!("{} C API cases refused", cases.len());
}
