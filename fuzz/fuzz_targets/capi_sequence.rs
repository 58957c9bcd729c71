//! Fuzz target: bytes decode into a sequence of C API calls on characters of the embedded demo
//! model (body + `"demo"` dynamics): step, advance with odd `dt` (0, negative, NaN, infinite,
//! huge, tiny), set_betas, save/restore (also of a corrupted blob), clone, teleport, gain,
//! decode interval, dynamics on/off, vertex weights, reset, and batch step / batch advance with
//! some bad members (NULL, repeated, NaN pose).
//!
//! After every call it checks the C API's promises:
//! - a call that fails leaves every character it was given bit-identical: the state blob, the
//!   last outputs (vertices, joints, dynamic offsets, latent) and the playback controls (gain,
//!   decode interval, frame index, time since the last model frame);
//! - a batch call that reports `DSNET_STATUS_BATCH_PARTIAL` leaves each refused member as it was;
//! - after a call that succeeded with finite inputs, every output is finite.
//!
//! Input layout: each call takes one opcode byte and a few argument bytes (see [`Ops`]); poses
//! come from a small seeded generator so that one byte picks a whole 72-value pose. At most
//! [`MAX_CALLS`] calls per input (a demo step costs ~1 ms, more under AddressSanitizer).
#![no_main]

use dsnet::capi::batch::{dsnet_batch, dsnet_batch_advance, dsnet_batch_new, dsnet_batch_step};
use dsnet::capi::character::*;
use dsnet::capi::model::{dsnet_model_default_params, dsnet_model_load_demo};
use dsnet::capi::playback::*;
use dsnet::capi::{dsnet_model, dsnet_status};
use libfuzzer_sys::fuzz_target;
use std::ptr::{null, null_mut};
use std::sync::OnceLock;

/// Calls per input at most.
const MAX_CALLS: usize = 24;
/// Characters the sequence works on.
const CHARS: usize = 3;

/// The shared demo model and a batch of it (the model is immutable and `Sync`; the batch is only
/// used under the libFuzzer thread, one input at a time).
struct Shared {
    model: usize,
    batch: usize,
    joints: usize,
    vertices: usize,
    latent: usize,
}

fn shared() -> &'static Shared {
    static SHARED: OnceLock<Shared> = OnceLock::new();
    SHARED.get_or_init(|| {
        let mut params = dsnet_model_default_params();
        // The fuzzing machine is shared: one thread, unless DSNET_FUZZ_PARALLEL=1 asks for the
        // single character's parallel frame (2 threads, `parallel_step`: the decoder passes and
        // the pose blend shapes on the pool, also the batch calls).
        params.threads = 1;
        if std::env::var("DSNET_FUZZ_PARALLEL").is_ok_and(|v| v == "1") {
            params.threads = 2;
            params.parallel_step = 1;
        }
        let mut model: *mut dsnet_model = null_mut();
        // SAFETY: a NUL-terminated name, valid params and out pointer.
        let s = unsafe { dsnet_model_load_demo(c"demo".as_ptr(), &params, &mut model) };
        assert_eq!(s, dsnet_status::Ok, "the demo model loads");
        let mut batch: *mut dsnet_batch = null_mut();
        // SAFETY: a live model, a valid out pointer.
        assert_eq!(unsafe { dsnet_batch_new(model, 4, &mut batch) }, dsnet_status::Ok);
        // SAFETY: a live model.
        let (joints, vertices, latent) = unsafe {
            (
                dsnet::capi::model::dsnet_model_num_joints(model),
                dsnet::capi::model::dsnet_model_num_vertices(model),
                dsnet::capi::model::dsnet_model_latent_width(model),
            )
        };
        Shared { model: model as usize, batch: batch as usize, joints, vertices, latent }
    })
}

/// Everything observable about a character, for the bit-identity checks (floats compared as
/// bits, so a NaN compares equal to itself and -0 differs from 0).
#[derive(PartialEq, Debug)]
struct Snapshot {
    blob: Vec<u8>,
    outputs: Vec<u32>,
    controls: (u32, u32, u64, u64),
}

unsafe fn snapshot(c: *mut dsnet_character, s: &Shared) -> Snapshot {
    let mut blob = vec![0u8; unsafe { dsnet_character_state_size(c) }];
    let mut written = 0usize;
    let st = unsafe { dsnet_character_save_state(c, blob.as_mut_ptr(), blob.len(), &mut written) };
    assert_eq!(st, dsnet_status::Ok, "save_state of a live character");
    blob.truncate(written);
    let mut v = vec![0f32; 3 * s.vertices];
    let mut j = vec![0f32; 3 * s.joints];
    let mut o = vec![0f32; 3 * s.vertices];
    let mut z = vec![0f32; s.latent];
    unsafe {
        assert_eq!(dsnet_character_get_vertices(c, v.as_mut_ptr(), v.len()), dsnet_status::Ok);
        assert_eq!(dsnet_character_get_joints(c, j.as_mut_ptr(), j.len()), dsnet_status::Ok);
        // Offsets and latent may be refused before the first dynamic frame: keep the status.
        let so = dsnet_character_get_dynamic_offsets(c, o.as_mut_ptr(), o.len());
        let sz = dsnet_character_get_latent(c, z.as_mut_ptr(), z.len());
        o.push(so as i32 as f32);
        z.push(sz as i32 as f32);
    }
    let outputs = v.iter().chain(&j).chain(&o).chain(&z).map(|x| x.to_bits()).collect();
    // SAFETY: a live character.
    let controls = unsafe {
        (
            dsnet_character_gain(c).to_bits(),
            dsnet_character_decode_interval(c),
            dsnet_character_frame_index(c),
            dsnet_character_time_since_model_frame(c).to_bits(),
        )
    };
    Snapshot { blob, outputs, controls }
}

/// Checks that vertices and joints of `c` are finite (after a successful call with finite input).
unsafe fn assert_finite(c: *mut dsnet_character, s: &Shared, call: &str) {
    let mut v = vec![0f32; 3 * s.vertices];
    let mut j = vec![0f32; 3 * s.joints];
    unsafe {
        assert_eq!(dsnet_character_get_vertices(c, v.as_mut_ptr(), v.len()), dsnet_status::Ok);
        assert_eq!(dsnet_character_get_joints(c, j.as_mut_ptr(), j.len()), dsnet_status::Ok);
    }
    assert!(v.iter().chain(&j).all(|x| x.is_finite()), "{call}: non-finite output");
}

/// The argument bytes of the sequence.
struct Ops<'a> {
    bytes: &'a [u8],
}

impl Ops<'_> {
    fn byte(&mut self) -> u8 {
        match self.bytes.split_first() {
            Some((&b, rest)) => {
                self.bytes = rest;
                b
            }
            None => 0,
        }
    }
    /// A pose: seed byte and amplitude byte; amplitude 255 plants a NaN or an out-of-range value.
    fn pose(&mut self, joints: usize) -> (Vec<f32>, bool) {
        let seed = self.byte() as u32;
        let amp = self.byte();
        let mut x = 0x9e37_79b9u32 ^ seed.wrapping_mul(0x85eb_ca6b);
        let scale = match amp {
            0..=199 => amp as f32 * 0.02,          // up to 4 rad
            200..=239 => (amp - 199) as f32 * 1.6, // large angles, many turns
            240..=254 => 9_999.0,                  // at the limit
            255 => 0.0,
        };
        let mut p: Vec<f32> = (0..3 * joints)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                ((x >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0) * scale
            })
            .collect();
        if amp == 255 {
            let at = seed as usize % p.len();
            p[at] = [f32::NAN, f32::INFINITY, 2e4, -1e30][(seed as usize / 7) % 4];
            return (p, false);
        }
        (p, true)
    }
    fn transl(&mut self) -> ([f32; 3], bool) {
        let b = self.byte();
        let t = match b {
            0..=199 => [(b as f32 - 100.0) * 0.05, 0.9, (b % 17) as f32 * 0.1],
            200..=239 => [(b - 199) as f32 * 2.5e4, -1e4, 3.0], // far, still within 1e6
            240..=252 => [1e-7 * (b - 239) as f32, 0.0, 0.0],
            253 => return ([f32::NAN, 0.0, 0.0], false),
            254 => return ([2e6, 0.0, 0.0], false),
            255 => return ([0.0, f32::NEG_INFINITY, 0.0], false),
        };
        (t, true)
    }
    fn dt(&mut self) -> (f64, bool) {
        let b = self.byte();
        let dt = match b % 16 {
            0 => 0.0,
            1 => f64::NAN,
            2 => -1.0 / 60.0,
            3 => f64::INFINITY,
            4 => 1e300,
            5 => 1e-12,
            6 => 1.0 / 60.0,
            7 => 1.0 / 30.0,
            8 => 1.0 / 144.0,
            9 => 0.5,
            10 => 10.0,
            11 => f64::MIN_POSITIVE,
            _ => (b as f64) * 1e-3,
        };
        (dt, dt.is_finite() && dt > 0.0)
    }
}

fuzz_target!(|data: &[u8]| {
    let s = shared();
    let model = s.model as *const dsnet_model;
    let batch = s.batch as *mut dsnet_batch;
    let mut ops = Ops { bytes: data };
    let mut chars = [null_mut::<dsnet_character>(); CHARS];
    for (i, c) in chars.iter_mut().enumerate() {
        let betas = [0.5 * i as f32, -0.3];
        // SAFETY: a live model, 2 readable betas, a valid out pointer.
        let st = unsafe { dsnet_character_new(model, betas.as_ptr(), 2, c) };
        assert_eq!(st, dsnet_status::Ok);
    }
    let mut saved: Vec<u8> = Vec::new();
    let mut verts = vec![0f32; 3 * s.vertices];
    for _ in 0..MAX_CALLS {
        if ops.bytes.is_empty() {
            break;
        }
        let op = ops.byte();
        let who = (op as usize >> 4) % CHARS;
        let c = chars[who];
        // SAFETY (every call below): live handles, arrays of the lengths passed, used by this
        // thread only.
        let before = unsafe { snapshot(c, s) };
        let (name, status, finite_input): (&str, dsnet_status, bool) = unsafe {
            match op % 16 {
                0 | 1 => {
                    let (p, pok) = ops.pose(s.joints);
                    let (t, tok) = ops.transl();
                    let cut = ops.byte();
                    let len = if cut < 250 { p.len() } else { p.len() - 1 - (cut as usize % 3) };
                    let out_len = if cut == 249 { verts.len() - 1 } else { verts.len() };
                    let st = dsnet_character_step(
                        c,
                        p.as_ptr(),
                        len,
                        t.as_ptr(),
                        verts.as_mut_ptr(),
                        out_len,
                    );
                    ("step", st, pok && tok)
                }
                2..=4 => {
                    let (p, pok) = ops.pose(s.joints);
                    let (t, tok) = ops.transl();
                    let (dt, dok) = ops.dt();
                    let st = dsnet_character_advance(
                        c,
                        p.as_ptr(),
                        p.len(),
                        t.as_ptr(),
                        dt,
                        null_mut(),
                        0,
                    );
                    ("advance", st, pok && tok && dok)
                }
                5 => {
                    let n = ops.byte() as usize % 14; // the demo has 10 betas
                    let v = ops.byte();
                    let betas: Vec<f32> = (0..n)
                        .map(|i| match v {
                            250 => f32::NAN,
                            251 => 2e3,
                            _ => (v as f32 - 125.0) * 0.04 * if i % 2 == 0 { 1.0 } else { -1.0 },
                        })
                        .collect();
                    let st = dsnet_character_set_betas(c, betas.as_ptr(), n);
                    ("set_betas", st, true)
                }
                6 => {
                    saved = before.blob.clone();
                    ("save", dsnet_status::Ok, true)
                }
                7 => {
                    // Restore the saved blob (or this character's own), possibly corrupted.
                    let mut blob =
                        if saved.is_empty() { before.blob.clone() } else { saved.clone() };
                    let how = ops.byte();
                    let at = ops.byte() as usize * 37 % blob.len().max(1);
                    match how % 5 {
                        0 | 1 => {}
                        2 => blob[at] ^= 1 << (how % 8),
                        3 => blob.truncate(at),
                        _ => blob.push(how),
                    }
                    let st = dsnet_character_restore_state(c, blob.as_ptr(), blob.len());
                    ("restore", st, true)
                }
                8 => {
                    let target = (who + 1) % CHARS;
                    let mut copy = null_mut();
                    let st = dsnet_character_clone(c, &mut copy);
                    assert_eq!(st, dsnet_status::Ok, "clone of a live character");
                    assert_eq!(snapshot(copy, s), before, "a clone equals its original");
                    dsnet_character_free(chars[target]);
                    chars[target] = copy;
                    ("clone", st, true)
                }
                9 => {
                    let (p, pok) = ops.pose(s.joints);
                    let (t, tok) = ops.transl();
                    (
                        "teleport",
                        dsnet_character_teleport(c, p.as_ptr(), p.len(), t.as_ptr()),
                        pok && tok,
                    )
                }
                10 => {
                    let b = ops.byte();
                    let g = match b {
                        250 => f32::NAN,
                        251 => -0.5,
                        252 => 10.5,
                        253 => f32::INFINITY,
                        _ => b as f32 * 0.04,
                    };
                    ("set_gain", dsnet_character_set_gain(c, g), true)
                }
                11 => {
                    let k = ops.byte() as u32;
                    let k = if k > 200 { k * 1000 } else { k % 70 };
                    ("set_decode_interval", dsnet_character_set_decode_interval(c, k), true)
                }
                12 => {
                    let on = ops.byte() as i32 - 128;
                    ("set_dynamics_enabled", dsnet_character_set_dynamics_enabled(c, on), true)
                }
                13 => {
                    let b = ops.byte();
                    let mut w: Vec<f32> = (0..s.vertices)
                        .map(|i| ((i * 31 + b as usize) % 101) as f32 / 100.0)
                        .collect();
                    let st = match b % 8 {
                        0 => dsnet_character_set_vertex_weights(c, null(), 0),
                        1 => dsnet_character_set_vertex_weights(c, w.as_ptr(), w.len() - 1),
                        2 => {
                            w[b as usize * 17 % s.vertices] = 1.5;
                            dsnet_character_set_vertex_weights(c, w.as_ptr(), w.len())
                        }
                        3 => {
                            w[b as usize * 29 % s.vertices] = f32::NAN;
                            dsnet_character_set_vertex_weights(c, w.as_ptr(), w.len())
                        }
                        _ => dsnet_character_set_vertex_weights(c, w.as_ptr(), w.len()),
                    };
                    ("set_vertex_weights", st, true)
                }
                14 => ("reset", dsnet_character_reset(c), true),
                _ => {
                    // Batch step or advance over up to 4 members, some bad.
                    let spec = ops.byte();
                    let n = 1 + spec as usize % 4;
                    let mut members: Vec<*mut dsnet_character> =
                        (0..n).map(|i| chars[(who + i) % CHARS]).collect();
                    match (spec >> 2) % 8 {
                        0 => members[n - 1] = null_mut(),
                        1 if n > 1 => members[n - 1] = members[0],
                        _ => {}
                    }
                    let mut poses = Vec::new();
                    let mut finite = true;
                    for _ in 0..n {
                        let (p, ok) = ops.pose(s.joints);
                        finite &= ok;
                        poses.extend(p);
                    }
                    let transls: Vec<f32> =
                        (0..n).flat_map(|i| [0.1 * i as f32, 0.9, 0.0]).collect();
                    let before_all: Vec<Option<Snapshot>> = members
                        .iter()
                        .map(|&m| if m.is_null() { None } else { Some(snapshot(m, s)) })
                        .collect();
                    let mut statuses = vec![dsnet_status::Ok; n];
                    let mut stepped = 0usize;
                    let (st, what, dok) = if spec & 0x80 == 0 {
                        let st = dsnet_batch_step(
                            batch,
                            members.as_ptr(),
                            n,
                            poses.as_ptr(),
                            poses.len(),
                            transls.as_ptr(),
                            transls.len(),
                            statuses.as_mut_ptr(),
                            n,
                            null_mut(),
                            0,
                            &mut stepped,
                        );
                        (st, "batch_step", true)
                    } else {
                        let (dt, dok) = ops.dt();
                        let st = dsnet_batch_advance(
                            batch,
                            members.as_ptr(),
                            n,
                            poses.as_ptr(),
                            poses.len(),
                            transls.as_ptr(),
                            transls.len(),
                            dt,
                            statuses.as_mut_ptr(),
                            n,
                            null_mut(),
                            0,
                            &mut stepped,
                        );
                        (st, "batch_advance", dok)
                    };
                    let distinct = {
                        let mut m = members.clone();
                        m.sort();
                        m.dedup();
                        m.len() == n && !m.contains(&null_mut())
                    };
                    if finite && dok && distinct {
                        assert_eq!(st, dsnet_status::Ok, "{what}: valid members refused");
                    }
                    for (i, (&m, b)) in members.iter().zip(&before_all).enumerate() {
                        let Some(b) = b else { continue };
                        let refused = match st {
                            dsnet_status::Ok => false,
                            dsnet_status::BatchPartial => statuses[i] != dsnet_status::Ok,
                            _ => true,
                        };
                        if refused {
                            assert_eq!(&snapshot(m, s), b, "{what}: refused member {i} changed");
                        } else if finite && dok {
                            assert_finite(m, s, what);
                        }
                    }
                    // The per-character checks below are about `c`; done above for batches.
                    continue;
                }
            }
        };
        if status != dsnet_status::Ok {
            // SAFETY: as above.
            let after = unsafe { snapshot(c, s) };
            assert!(after == before, "{name} failed ({status:?}) and changed the character");
        } else if finite_input {
            // SAFETY: as above.
            unsafe { assert_finite(c, s, name) };
        }
    }
    for c in chars {
        // SAFETY: live handles, freed once.
        unsafe { dsnet_character_free(c) };
    }
});
