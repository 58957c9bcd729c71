//! A deterministic corpus of malformed body files replayed through the loader: truncations at
//! every offset, bit flips, lying headers (huge or wrong lengths, offsets past the end,
//! overlapping or unordered offsets, wrong dtypes, shape mismatches, overflowing shapes, garbage).
//! The loader must never panic; every file that cannot be a valid body must give an `Err`.

use crate::corpus_support;

use corpus_support::{assemble, split, Rng};
use dsnet::body::{BodyModel, Family};
use dsnet::format::Json;
use dsnet::kernels::{Csr, Weights};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// A valid two-joint tetrahedron body (small, so every offset and bit can be tried).
fn tiny_body() -> BodyModel {
    BodyModel {
        template: vec![1.0, 1.0, 1.0, -1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0, -1.0],
        shape_dirs: Weights::F32((0..12).map(|i| 0.01 * i as f32).collect()),
        pose_dirs: Weights::F32((0..9 * 12).map(|i| 1e-3 * (i % 7) as f32 + 1e-4).collect()),
        joint_regressor: Csr {
            rows: 2,
            cols: 4,
            indptr: vec![0, 2, 4],
            indices: vec![0, 1, 2, 3],
            values: vec![0.5; 4],
        },
        skinning: Csr {
            rows: 4,
            cols: 2,
            indptr: vec![0, 1, 3, 4, 6],
            indices: vec![0, 0, 1, 1, 0, 1],
            values: vec![1.0, 0.25, 0.75, 1.0, 0.5, 0.5],
        },
        triangles: vec![[0, 1, 3], [0, 2, 1], [0, 3, 2], [1, 2, 3]],
        parents: vec![-1, 0],
        joint_names: vec!["root".into(), "child".into()],
        family: Family::Custom,
        num_betas: 1,
        num_expression: 0,
        source: None,
    }
}

/// Loads without letting a panic escape; a panic fails the test with the case's name.
fn load(case: &str, bytes: &[u8]) -> Result<BodyModel, dsnet::Error> {
    match catch_unwind(AssertUnwindSafe(|| BodyModel::from_bytes(bytes))) {
        Ok(r) => r,
        Err(_) => panic!("the loader panicked on case `{case}`"),
    }
}

fn must_fail(case: &str, bytes: &[u8]) {
    assert!(load(case, bytes).is_err(), "case `{case}` loaded");
}

/// Rewrites one field of one tensor's header entry.
fn edit(header: &Json, tensor: &str, field: &str, value: Json) -> String {
    let Json::Object(entries) = header else { panic!() };
    let entries = entries
        .iter()
        .map(|(k, v)| {
            if k != tensor {
                return (k.clone(), v.clone());
            }
            let Json::Object(fields) = v else { panic!() };
            let fields =
                fields
                    .iter()
                    .map(|(f, x)| {
                        if f == field {
                            (f.clone(), value.clone())
                        } else {
                            (f.clone(), x.clone())
                        }
                    })
                    .collect();
            (k.clone(), Json::Object(fields))
        })
        .collect();
    Json::Object(entries).to_json_string()
}

fn offsets(header: &Json, tensor: &str) -> (usize, usize) {
    let o = header.get(tensor).unwrap().get("data_offsets").unwrap().as_array().unwrap();
    (o[0].as_usize().unwrap(), o[1].as_usize().unwrap())
}

fn nums(v: &[f64]) -> Json {
    Json::Array(v.iter().map(|&x| Json::Number(x)).collect())
}

#[test]
fn the_corpus_base_is_valid() {
    let b = tiny_body();
    assert!(load("base", &b.to_bytes()).unwrap() == b);
}

#[test]
fn every_truncation_fails() {
    let bytes = tiny_body().to_bytes();
    for n in 0..bytes.len() {
        must_fail(&format!("truncated to {n} bytes"), &bytes[..n]);
    }
    // Trailing garbage is not a valid file either.
    let mut longer = bytes.clone();
    longer.extend_from_slice(&[0, 0, 0, 0]);
    must_fail("4 trailing bytes", &longer);
}

#[test]
fn truncations_of_a_real_sized_file_fail() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/body_small.body.safetensors");
    let bytes = std::fs::read(path).unwrap();
    let mut rng = Rng(7);
    for _ in 0..64 {
        let n = (rng.next() % bytes.len() as u64) as usize;
        must_fail(&format!("body_small truncated to {n}"), &bytes[..n]);
    }
}

#[test]
fn bit_flips_never_panic() {
    let bytes = tiny_body().to_bytes();
    let (mut ok, mut err) = (0, 0);
    // Every bit of the file (header and data): a flip may still give a valid body (a float's
    // low mantissa bit), but it must never panic, and most give an error.
    for bit in 0..bytes.len() * 8 {
        let mut m = bytes.clone();
        m[bit / 8] ^= 1 << (bit % 8);
        match load(&format!("bit {bit} flipped"), &m) {
            Ok(_) => ok += 1,
            Err(_) => err += 1,
        }
    }
    // Seeded multi-byte corruption.
    let mut rng = Rng(42);
    for i in 0..2000 {
        let mut m = bytes.clone();
        for _ in 0..1 + rng.next() % 8 {
            let at = (rng.next() % m.len() as u64) as usize;
            m[at] = rng.next() as u8;
        }
        match load(&format!("random corruption {i}"), &m) {
            Ok(_) => ok += 1,
            Err(_) => err += 1,
        }
    }
    println!("bit flips and corruptions: {ok} still valid, {err} rejected");
    assert!(err > ok, "most corruptions must be rejected");
}

#[test]
fn lying_header_lengths_fail() {
    let bytes = tiny_body().to_bytes();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap());
    for (what, len) in [
        ("u64::MAX", u64::MAX),
        ("2^63", 1 << 63),
        ("16 MiB + 1", (16 << 20) + 1),
        ("past the end", bytes.len() as u64),
        ("one more", n + 1),
        ("one less", n - 1),
        ("zero", 0),
        ("one", 1),
    ] {
        let mut m = bytes.clone();
        m[..8].copy_from_slice(&len.to_le_bytes());
        must_fail(&format!("header length {what}"), &m);
    }
    // A header that is not JSON, not UTF-8, or does not start with `{`.
    let data = split(&bytes).1;
    for (what, h) in [
        ("garbage", b"hello world!".to_vec()),
        ("not utf-8", vec![b'{', 0xff, 0xfe, b'}']),
        ("a list", b"[1, 2, 3]".to_vec()),
        ("empty object", b"{}".to_vec()),
        ("spaces", b"        ".to_vec()),
        ("deep", [vec![b'{'; 1], b"\"__metadata__\":".to_vec(), vec![b'['; 5000]].concat()),
    ] {
        let mut m = (h.len() as u64).to_le_bytes().to_vec();
        m.extend_from_slice(&h);
        m.extend_from_slice(&data);
        must_fail(&format!("header {what}"), &m);
    }
}

#[test]
fn lying_offsets_fail() {
    let bytes = tiny_body().to_bytes();
    let (header, data) = split(&bytes);
    let total = data.len() as f64;
    let (s, e) = offsets(&header, "template");
    let (s2, e2) = offsets(&header, "triangles");
    let cases = [
        (
            "offsets past the end",
            edit(&header, "template", "data_offsets", nums(&[s as f64, total + 4.0])),
        ),
        (
            "start past the end",
            edit(&header, "template", "data_offsets", nums(&[total + 8.0, total + 56.0])),
        ),
        ("huge offsets", edit(&header, "template", "data_offsets", nums(&[1e15, 1e15 + 48.0]))),
        (
            "end before start",
            edit(&header, "template", "data_offsets", nums(&[e as f64, s as f64])),
        ),
        (
            "overlapping",
            edit(
                &header,
                "triangles",
                "data_offsets",
                nums(&[s as f64, s as f64 + (e2 - s2) as f64]),
            ),
        ),
        (
            "shifted by 4",
            edit(&header, "template", "data_offsets", nums(&[s as f64 + 4.0, e as f64 + 4.0])),
        ),
        ("negative", edit(&header, "template", "data_offsets", nums(&[-48.0, 0.0]))),
        (
            "fractional",
            edit(&header, "template", "data_offsets", nums(&[s as f64 + 0.5, e as f64])),
        ),
        ("one offset", edit(&header, "template", "data_offsets", nums(&[s as f64]))),
        ("not a list", edit(&header, "template", "data_offsets", Json::String("0,48".into()))),
    ];
    for (what, h) in cases {
        must_fail(what, &assemble(&h, &data));
    }
    // Two tensors swapping their ranges (unordered relative to their sizes).
    let (a, b) = (offsets(&header, "template"), offsets(&header, "skinning.weights"));
    let h = edit(&header, "template", "data_offsets", nums(&[b.0 as f64, b.1 as f64]));
    let h = Json::parse(&h).unwrap();
    let h = edit(&h, "skinning.weights", "data_offsets", nums(&[a.0 as f64, a.1 as f64]));
    must_fail("swapped ranges", &assemble(&h, &data));
}

#[test]
fn wrong_dtypes_and_shapes_fail() {
    let bytes = tiny_body().to_bytes();
    let (header, data) = split(&bytes);
    let mut cases = Vec::new();
    for (tensor, dtype) in [
        ("template", "F64"),
        ("template", "I32"),
        ("template", "U32"),
        ("template", "F16"),
        ("triangles", "F32"),
        ("triangles", "U32"),
        ("skinning.weights", "I32"),
        ("skinning.joints", "F32"),
        ("joint_regressor.indptr", "I64"),
        ("shape_dirs", "I32"),
        ("pose_dirs", "BOOL"),
        ("pose_dirs", "NOPE"),
    ] {
        cases.push((
            format!("{tensor} as {dtype}"),
            edit(&header, tensor, "dtype", Json::String(dtype.into())),
        ));
    }
    for (tensor, shape) in [
        ("template", vec![3.0, 4.0]),
        ("template", vec![12.0]),
        ("template", vec![2.0, 6.0]),
        ("template", vec![4.0, 3.0, 1.0]),
        ("triangles", vec![3.0, 4.0]),
        ("shape_dirs", vec![12.0, 1.0]),
        ("pose_dirs", vec![12.0, 9.0]),
        ("skinning.indptr", vec![5.0, 1.0]),
        ("template", vec![4294967296.0, 4294967296.0, 4294967296.0]),
        ("template", vec![-4.0, -3.0]),
        ("template", vec![]),
    ] {
        cases.push((
            format!("{tensor} shape {shape:?}"),
            edit(&header, tensor, "shape", nums(&shape)),
        ));
    }
    // Metadata that is not a string map.
    let Json::Object(entries) = &header else { panic!() };
    let mut e = entries.clone();
    e.retain(|(k, _)| k != "__metadata__");
    e.push(("__metadata__".into(), Json::Object(vec![("format".into(), Json::Number(1.0))])));
    cases.push(("metadata value not a string".into(), Json::Object(e.clone()).to_json_string()));
    e.retain(|(k, _)| k != "__metadata__");
    cases.push(("no metadata".into(), Json::Object(e).to_json_string()));
    for (what, h) in cases {
        must_fail(&what, &assemble(&h, &data));
    }
}

#[test]
fn garbage_and_empty_inputs_fail() {
    must_fail("empty", &[]);
    let mut rng = Rng(1);
    for len in [1usize, 7, 8, 9, 16, 100, 1000, 4096] {
        let bytes: Vec<u8> = (0..len).map(|_| rng.next() as u8).collect();
        must_fail(&format!("{len} random bytes"), &bytes);
        // Random bytes behind a plausible length.
        let mut m = ((len as u64).saturating_sub(8)).to_le_bytes().to_vec();
        m.extend_from_slice(&bytes);
        must_fail(&format!("{len} random bytes behind a length"), &m);
    }
}
