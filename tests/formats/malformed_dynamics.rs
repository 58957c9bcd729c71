//! A deterministic corpus of malformed dynamics files, derived from the valid fixtures
//! (research_small, keras_small, keras_gru_small, torch_gru_small) and the embedded demo
//! dynamics, replayed through `DynamicsModel::from_bytes`, the model build against the body
//! (`Model::from_bytes` / `Model::from_parts`, `NetworkRunner::from_bytes`) and the C API's memory
//! loaders. Cases: truncations, bit flips and byte corruption across header and data, lying
//! header lengths and offsets, metadata JSON mutations (unknown layers, wrong widths, huge,
//! negative and fractional sizes, wrong types, missing keys, deep nesting, non-UTF-8), missing
//! tensors, dtype and shape swaps, non-finite weights, broken sparse operators.
//!
//! Nothing may panic. A case built to be invalid must be refused (and the C API must return a
//! non-OK, non-panic status with a message); a random corruption may happen to be harmless (a
//! float's low mantissa bit), and then the model must load and step.
//! The number of cases is bounded deterministically (seeded sampling) so the test runs in a few
//! seconds in the debug profile.

use crate::corpus_support;

use corpus_support::{assemble, split, Rng};
use dsnet::capi::model::{dsnet_model_free, dsnet_model_load_with_dynamics_from_memory};
use dsnet::capi::network::{dsnet_network_free, dsnet_network_load_from_memory};
use dsnet::capi::{dsnet_last_error, dsnet_status};
use dsnet::character::Character;
use dsnet::demo::dynamics::{demo_dynamics_bytes, DemoLatent};
use dsnet::dynamics::DynamicsModel;
use dsnet::format::Json;
use dsnet::model::{Model, ModelParams};
use dsnet::runner::NetworkRunner;
use safetensors::SafeTensors;
use std::ffi::CStr;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::ptr::{null, null_mut};
use std::sync::{Arc, OnceLock};

fn fixture(name: &str) -> Vec<u8> {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn research_body_bytes() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| fixture("research_small.body.safetensors"))
}

fn research_body() -> &'static dsnet::body::BodyModel {
    static B: OnceLock<dsnet::body::BodyModel> = OnceLock::new();
    B.get_or_init(|| dsnet::body::BodyModel::from_bytes(research_body_bytes()).unwrap())
}

/// What the corpus expects of a case.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Expect {
    /// Must be refused by the dynamics loader itself.
    Err,
    /// May load (then it must build and step) or be refused; never panic.
    Any,
    /// The dynamics file may load, but the model build against the body must refuse it.
    ModelErr,
}

/// Which body a feature-input case is built against.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Body {
    Research,
    Demo,
    Raw,
}

/// Outcome counts of one batch of cases.
#[derive(Default, Debug)]
struct Tally {
    cases: usize,
    loaded: usize,
    refused: usize,
}

fn c_message() -> String {
    // SAFETY: dsnet_last_error returns a NUL-terminated string, never NULL.
    unsafe { CStr::from_ptr(dsnet_last_error()) }.to_string_lossy().into_owned()
}

/// Builds a model (or network) of a dynamics model that loaded and streams a few frames.
fn build_and_step(case: &str, bytes: &[u8], dm: DynamicsModel, body: Body) -> dsnet::Result<()> {
    let params = ModelParams::default();
    if dm.is_raw() {
        let mut net = NetworkRunner::new(Arc::new(dm), &params)?;
        let x: Vec<f32> = (0..net.input_width()).map(|i| 0.01 * (i % 13) as f32).collect();
        let mut y = vec![0.0; net.output_width()];
        for _ in 0..2 {
            net.step(&x, &mut y)?;
        }
        // The byte route gives the same network.
        NetworkRunner::from_bytes(bytes, &params)?;
        return Ok(());
    }
    let model = match body {
        // Model::from_bytes parses the body again: only for the cases that load.
        Body::Research => Model::from_bytes(Some(research_body_bytes()), Some(bytes), &params)?,
        Body::Demo => Model::from_parts(dsnet::demo::body::demo_body(), Some(dm), &params)?,
        Body::Raw => panic!("case `{case}`: a feature-input file among the raw fixtures"),
    };
    let mut ch = Character::new(Arc::new(model), &[])?;
    let j = ch.model().num_joints();
    for f in 0..3 {
        let pose: Vec<f32> = (0..3 * j).map(|i| 0.02 * ((i + f) % 7) as f32).collect();
        ch.step(&pose, &[0.0, 0.01 * f as f32, 0.0])?;
    }
    Ok(())
}

/// Replays one case through the Rust loaders, catching panics. Returns whether the dynamics
/// file loaded.
fn replay(case: &str, bytes: &[u8], body: Body, expect: Expect) -> bool {
    let loaded = match catch_unwind(AssertUnwindSafe(|| DynamicsModel::from_bytes(bytes))) {
        Ok(r) => r,
        Err(_) => panic!("DynamicsModel::from_bytes panicked on case `{case}`"),
    };
    match loaded {
        Err(e) => {
            assert!(!e.to_string().is_empty(), "case `{case}`: empty error message");
            false
        }
        Ok(dm) => {
            assert!(expect != Expect::Err, "case `{case}` loaded but must be refused");
            let built =
                match catch_unwind(AssertUnwindSafe(|| build_and_step(case, bytes, dm, body))) {
                    Ok(r) => r,
                    Err(_) => panic!("building or stepping the model panicked on case `{case}`"),
                };
            match expect {
                Expect::ModelErr => {
                    assert!(built.is_err(), "case `{case}`: the model build must refuse it")
                }
                _ => {
                    if let Err(e) = built {
                        // A file that loads must build and step, except when the mutation
                        // hit the body's fingerprints or counts (refused as a mismatch at
                        // the build) or values that overflow to non-finite outputs (refused
                        // by the step's checks).
                        assert!(
                            matches!(e, dsnet::Error::Mismatch(_) | dsnet::Error::NonFinite { .. }),
                            "case `{case}` loaded but failed to build or step: {e}"
                        );
                    }
                }
            }
            true
        }
    }
}

/// The same bytes through the C API's memory loaders: never a panic status; when the Rust
/// loader refused them, a non-OK status with a message.
fn replay_c(case: &str, bytes: &[u8], body: Body, rust_loaded: bool) {
    let mut network = null_mut();
    let mut model = null_mut();
    // SAFETY: valid pointers and lengths of live buffers; out pointers to locals.
    let status = unsafe {
        match body {
            Body::Raw => {
                dsnet_network_load_from_memory(bytes.as_ptr(), bytes.len(), null(), &mut network)
            }
            Body::Research => dsnet_model_load_with_dynamics_from_memory(
                research_body_bytes().as_ptr(),
                research_body_bytes().len(),
                bytes.as_ptr(),
                bytes.len(),
                null(),
                &mut model,
            ),
            Body::Demo => dsnet_model_load_with_dynamics_from_memory(
                null(),
                0,
                bytes.as_ptr(),
                bytes.len(),
                null(),
                &mut model,
            ),
        }
    };
    assert_ne!(status, dsnet_status::Panic, "case `{case}`: C API panicked: {}", c_message());
    if status == dsnet_status::Ok {
        assert!(rust_loaded, "case `{case}`: the C API loaded what the Rust loader refused");
    } else {
        assert!(!c_message().is_empty(), "case `{case}`: status {status:?} without a message");
        if !rust_loaded {
            assert!(
                matches!(
                    status,
                    dsnet_status::MalformedFile
                        | dsnet_status::Mismatch
                        | dsnet_status::Unsupported
                        | dsnet_status::InvalidArgument
                        | dsnet_status::WrongLength
                        | dsnet_status::NonFinite
                ),
                "case `{case}`: unexpected status {status:?}: {}",
                c_message()
            );
        }
    }
    // SAFETY: handles made by the loaders above (or NULL), freed once.
    unsafe {
        dsnet_network_free(network);
        dsnet_model_free(model);
    }
}

/// Replays a batch; every `c_every`-th case (and every case that loaded) also through C.
fn replay_all(
    what: &str,
    cases: Vec<(String, Vec<u8>, Expect)>,
    body: Body,
    c_every: usize,
) -> Tally {
    let mut t = Tally::default();
    for (i, (case, bytes, expect)) in cases.iter().enumerate() {
        let case = format!("{what}: {case}");
        let loaded = replay(&case, bytes, body, *expect);
        t.cases += 1;
        if loaded {
            if std::env::var_os("DSNET_CORPUS_VERBOSE").is_some() {
                println!("loaded: {case}");
            }
            t.loaded += 1;
        } else {
            t.refused += 1;
        }
        if loaded || i % c_every == 0 {
            replay_c(&case, bytes, body, loaded);
        }
    }
    println!("{what}: {t:?}");
    t
}

// ---- An editable view of a safetensors file ---------------------------------------------------

#[derive(Clone)]
struct Tensor {
    name: String,
    dtype: String,
    shape: Vec<usize>,
    data: Vec<u8>,
}

/// Metadata (in file order) and tensors (in data order) of a safetensors file; `to_bytes`
/// writes a consistent file again, so mutations reach the dynamics validators.
#[derive(Clone)]
struct File {
    meta: Vec<(String, String)>,
    tensors: Vec<Tensor>,
}

impl File {
    fn parse(bytes: &[u8]) -> File {
        let (header, _) = split(bytes);
        let meta = header
            .get("__metadata__")
            .and_then(Json::as_object)
            .unwrap()
            .iter()
            .map(|(k, v)| (k.clone(), v.as_str().unwrap().to_string()))
            .collect();
        let st = SafeTensors::deserialize(bytes).unwrap();
        let mut tensors: Vec<(usize, Tensor)> = header
            .as_object()
            .unwrap()
            .iter()
            .filter(|(k, _)| k != "__metadata__")
            .map(|(name, info)| {
                let start = info.get("data_offsets").unwrap().as_array().unwrap()[0].as_usize();
                let t = st.tensor(name).unwrap();
                let tensor = Tensor {
                    name: name.clone(),
                    dtype: info.get("dtype").unwrap().as_str().unwrap().to_string(),
                    shape: t.shape().to_vec(),
                    data: t.data().to_vec(),
                };
                (start.unwrap(), tensor)
            })
            .collect();
        tensors.sort_by_key(|(s, _)| *s);
        File { meta, tensors: tensors.into_iter().map(|(_, t)| t).collect() }
    }

    fn to_bytes(&self) -> Vec<u8> {
        let mut entries = vec![(
            "__metadata__".to_string(),
            Json::Object(
                self.meta.iter().map(|(k, v)| (k.clone(), Json::String(v.clone()))).collect(),
            ),
        )];
        let mut at = 0usize;
        for t in &self.tensors {
            let info = vec![
                ("dtype".to_string(), Json::String(t.dtype.clone())),
                ("shape".to_string(), nums(&t.shape.iter().map(|&d| d as f64).collect::<Vec<_>>())),
                ("data_offsets".to_string(), nums(&[at as f64, (at + t.data.len()) as f64])),
            ];
            entries.push((t.name.clone(), Json::Object(info)));
            at += t.data.len();
        }
        let data: Vec<u8> = self.tensors.iter().flat_map(|t| t.data.iter().copied()).collect();
        assemble(&Json::Object(entries).to_json_string(), &data)
    }

    fn meta_json(&self, key: &str) -> Json {
        Json::parse(&self.meta.iter().find(|(k, _)| k == key).unwrap().1).unwrap()
    }

    fn with_meta(&self, key: &str, value: Option<String>) -> File {
        let mut f = self.clone();
        f.meta.retain(|(k, _)| k != key);
        if let Some(v) = value {
            f.meta.push((key.to_string(), v));
        }
        f
    }

    fn tensor_mut(&mut self, name: &str) -> &mut Tensor {
        self.tensors.iter_mut().find(|t| t.name == name).unwrap()
    }
}

fn nums(v: &[f64]) -> Json {
    Json::Array(v.iter().map(|&x| Json::Number(x)).collect())
}

/// The raw-header offsets of one tensor.
fn offsets(header: &Json, tensor: &str) -> (f64, f64) {
    let o = header.get(tensor).unwrap().get("data_offsets").unwrap().as_array().unwrap();
    (o[0].as_f64().unwrap(), o[1].as_f64().unwrap())
}

/// Rewrites one field of one tensor's raw header entry (offsets kept as written).
fn edit_header(header: &Json, tensor: &str, field: &str, value: Json) -> String {
    let Json::Object(entries) = header else { panic!() };
    let entries = entries
        .iter()
        .map(|(k, v)| {
            if k != tensor {
                return (k.clone(), v.clone());
            }
            let Json::Object(fields) = v else { panic!() };
            let fields = fields
                .iter()
                .map(|(f, x)| (f.clone(), if f == field { value.clone() } else { x.clone() }))
                .collect();
            (k.clone(), Json::Object(fields))
        })
        .collect();
    Json::Object(entries).to_json_string()
}

/// Every path to an object field inside a JSON value: (path of array indices/keys, key).
fn field_paths(v: &Json, path: &mut Vec<Step>, out: &mut Vec<(Vec<Step>, String)>) {
    match v {
        Json::Object(fields) => {
            for (k, x) in fields {
                out.push((path.clone(), k.clone()));
                path.push(Step::Key(k.clone()));
                field_paths(x, path, out);
                path.pop();
            }
        }
        Json::Array(items) => {
            for (i, x) in items.iter().enumerate() {
                path.push(Step::Index(i));
                field_paths(x, path, out);
                path.pop();
            }
        }
        _ => {}
    }
}

#[derive(Clone, Debug)]
enum Step {
    Key(String),
    Index(usize),
}

/// `v` with field `key` of the object at `path` replaced (`Some`) or removed (`None`).
fn set_field(v: &Json, path: &[Step], key: &str, value: Option<&Json>) -> Json {
    match (v, path.first()) {
        (Json::Object(fields), None) => {
            let mut fields: Vec<(String, Json)> = fields.clone();
            match value {
                Some(x) => {
                    for (k, y) in fields.iter_mut() {
                        if k == key {
                            *y = x.clone();
                        }
                    }
                }
                None => fields.retain(|(k, _)| k != key),
            }
            Json::Object(fields)
        }
        (Json::Object(fields), Some(Step::Key(k))) => Json::Object(
            fields
                .iter()
                .map(|(f, x)| {
                    (
                        f.clone(),
                        if f == k { set_field(x, &path[1..], key, value) } else { x.clone() },
                    )
                })
                .collect(),
        ),
        (Json::Array(items), Some(Step::Index(i))) => Json::Array(
            items
                .iter()
                .enumerate()
                .map(
                    |(j, x)| if j == *i { set_field(x, &path[1..], key, value) } else { x.clone() },
                )
                .collect(),
        ),
        _ => panic!("bad path"),
    }
}

fn get_field<'a>(v: &'a Json, path: &[Step], key: &str) -> &'a Json {
    let mut v = v;
    for s in path {
        v = match s {
            Step::Key(k) => v.get(k).unwrap(),
            Step::Index(i) => &v.as_array().unwrap()[*i],
        };
    }
    v.get(key).unwrap()
}

// ---- The corpus -------------------------------------------------------------------------------

/// The four fixtures: name, bytes, which body their cases are built against.
fn fixtures() -> Vec<(&'static str, Vec<u8>, Body)> {
    vec![
        ("research_small", fixture("research_small.dsnet.safetensors"), Body::Research),
        ("keras_small", fixture("keras_small.dsnet.safetensors"), Body::Raw),
        ("keras_gru_small", fixture("keras_gru_small.dsnet.safetensors"), Body::Raw),
        ("torch_gru_small", fixture("torch_gru_small.dsnet.safetensors"), Body::Raw),
    ]
}

#[test]
fn the_corpus_bases_are_valid() {
    for (name, bytes, body) in fixtures() {
        assert!(replay(name, &bytes, body, Expect::Any), "{name} must load");
        // Re-serializing through the editable view keeps it valid.
        let again = File::parse(&bytes).to_bytes();
        assert!(replay(name, &again, body, Expect::Any), "{name} rewritten must load");
        replay_c(name, &bytes, body, true);
    }
}

#[test]
fn truncations_fail() {
    for (name, bytes, body) in fixtures() {
        let header_end = 8 + u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let mut rng = Rng(11);
        let mut cases = Vec::new();
        // Every offset through the header and the first data bytes, then a sample of the data.
        for n in (0..header_end + 16).step_by(if header_end > 2000 { 3 } else { 1 }) {
            cases.push((format!("truncated to {n}"), bytes[..n].to_vec(), Expect::Err));
        }
        for _ in 0..48 {
            let n = header_end + rng.below(bytes.len() - header_end);
            cases.push((format!("truncated to {n}"), bytes[..n].to_vec(), Expect::Err));
        }
        cases.push(("one byte short".into(), bytes[..bytes.len() - 1].to_vec(), Expect::Err));
        let mut longer = bytes.clone();
        longer.extend_from_slice(&[0; 4]);
        cases.push(("4 trailing bytes".into(), longer, Expect::Err));
        let t = replay_all(name, cases, body, 37);
        assert_eq!(t.loaded, 0);
    }
}

#[test]
fn bit_flips_and_corruption_never_panic() {
    for (name, bytes, body) in fixtures() {
        let header_end = 8 + u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let mut rng = Rng(5);
        let mut cases = Vec::new();
        // Header bits (the length, the JSON) sampled densely, data bits sparsely.
        for _ in 0..250 {
            let bit = rng.below(header_end * 8);
            let mut m = bytes.clone();
            m[bit / 8] ^= 1 << (bit % 8);
            cases.push((format!("header bit {bit} flipped"), m, Expect::Any));
        }
        for _ in 0..40 {
            let bit = header_end * 8 + rng.below((bytes.len() - header_end) * 8);
            let mut m = bytes.clone();
            m[bit / 8] ^= 1 << (bit % 8);
            cases.push((format!("data bit {bit} flipped"), m, Expect::Any));
        }
        // Multi-byte corruption anywhere.
        for i in 0..80 {
            let mut m = bytes.clone();
            for _ in 0..1 + rng.below(8) {
                let at = rng.below(m.len());
                m[at] = rng.next() as u8;
            }
            cases.push((format!("random corruption {i}"), m, Expect::Any));
        }
        let t = replay_all(name, cases, body, 10);
        assert!(t.refused > t.loaded, "{name}: most corruptions must be refused: {t:?}");
    }
}

#[test]
fn lying_header_lengths_and_offsets_fail() {
    for (name, bytes, body) in fixtures() {
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap());
        let mut cases = Vec::new();
        for (what, len) in [
            ("u64::MAX", u64::MAX),
            ("2^63", 1 << 63),
            ("2^32", 1 << 32),
            ("16 MiB + 1", (16 << 20) + 1),
            ("the file length", bytes.len() as u64),
            ("one more", n + 1),
            ("one less", n - 1),
            ("half", n / 2),
            ("zero", 0),
            ("one", 1),
        ] {
            let mut m = bytes.clone();
            m[..8].copy_from_slice(&len.to_le_bytes());
            cases.push((format!("header length {what}"), m, Expect::Err));
        }
        let (header, data) = split(&bytes);
        let total = data.len() as f64;
        let file = File::parse(&bytes);
        let first = &file.tensors[0].name;
        let last = &file.tensors[file.tensors.len() - 1].name;
        let (s, e) = offsets(&header, last);
        let (s0, e0) = offsets(&header, first);
        for (what, tensor, o) in [
            ("end past the end", last, nums(&[s, total + 4.0])),
            ("start past the end", last, nums(&[total + 8.0, total + 8.0 + (e - s)])),
            ("huge", last, nums(&[1e15, 1e15 + (e - s)])),
            ("2^64", last, nums(&[s, 18446744073709551616.0])),
            ("end before start", first, nums(&[e0, s0])),
            ("shifted by 4", first, nums(&[s0 + 4.0, e0 + 4.0])),
            ("negative", first, nums(&[-(e0 - s0), 0.0])),
            ("fractional", first, nums(&[s0 + 0.5, e0])),
            ("one offset", first, nums(&[s0])),
            ("three offsets", first, nums(&[s0, e0, e0])),
            ("overlapping the next", first, nums(&[s0, e0 + 4.0])),
        ] {
            let h = edit_header(&header, tensor, "data_offsets", o);
            cases.push((format!("{tensor} offsets {what}"), assemble(&h, &data), Expect::Err));
        }
        let h = edit_header(&header, first, "data_offsets", Json::String("0,4".into()));
        cases.push(("offsets not a list".into(), assemble(&h, &data), Expect::Err));
        // Header JSON that is garbage, not UTF-8, not an object, or nested beyond any limit.
        for (what, h) in [
            ("garbage", b"hello world!".to_vec()),
            ("not utf-8", vec![b'{', 0xff, 0xfe, b'}']),
            ("a list", b"[1, 2, 3]".to_vec()),
            ("empty object", b"{}".to_vec()),
            ("deep", [b"{\"__metadata__\":".to_vec(), vec![b'['; 100_000]].concat()),
            ("deep objects", b"{\"a\":".repeat(20_000)),
        ] {
            cases.push((format!("header {what}"), assemble_raw(&h, &data), Expect::Err));
        }
        // A metadata value with bytes that are not UTF-8.
        let raw = String::from_utf8(bytes[8..8 + n as usize].to_vec()).unwrap();
        let at = raw.find("dsnet-dynamics").unwrap();
        let mut h = raw.as_bytes().to_vec();
        h[at] = 0xff;
        cases.push(("metadata not utf-8".into(), assemble_raw(&h, &data), Expect::Err));
        let t = replay_all(name, cases, body, 1);
        assert_eq!(t.loaded, 0);
    }
}

fn assemble_raw(header: &[u8], data: &[u8]) -> Vec<u8> {
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(header);
    out.extend_from_slice(data);
    out
}

/// Bad values for a field, with whether each must be refused. `optional` fields (FORMAT.md 2.4:
/// `alpha`, `dt`, `divisor`, `rest_shape`) and free-valued numbers (`epsilon`) may take odd
/// values and load; every required field refuses a wrong type.
fn bad_values(key: &str, v: &Json, optional: bool) -> Vec<(String, Json, Expect)> {
    let mut out = Vec::new();
    let sizes_keys = [
        "in",
        "out",
        "hidden",
        "vertices",
        "channels",
        "from",
        "to",
        "order",
        "features",
        "width",
        "joints",
        "count",
        "num_vertices",
        "num_joints",
    ];
    let types = [
        ("a string", Json::String("16".into())),
        ("null", Json::Null),
        ("true", Json::Bool(true)),
        ("a list", nums(&[16.0])),
        ("an object", Json::Object(vec![("n".into(), Json::Number(16.0))])),
    ];
    let e = if optional { Expect::Any } else { Expect::Err };
    for (what, x) in types {
        let same_kind = std::mem::discriminant(&x) == std::mem::discriminant(v);
        if !same_kind {
            out.push((what.to_string(), x, e));
        }
    }
    if let Some(n) = v.as_f64() {
        let e = if sizes_keys.contains(&key) { Expect::Err } else { Expect::Any };
        for (what, x) in [
            ("0", 0.0),
            ("-1", -1.0),
            ("-16", -16.0),
            ("1.5", 1.5),
            ("n + 0.5", n + 0.5),
            ("2^24 + 1", 16_777_217.0),
            ("1e12", 1e12),
            ("2^53", 9_007_199_254_740_992.0),
            ("2^64", 18_446_744_073_709_551_616.0),
            ("1e300", 1e300),
            ("n + 1", n + 1.0),
            ("n - 1", n - 1.0),
            ("2 n", 2.0 * n),
        ] {
            if x != n {
                out.push((what.to_string(), Json::Number(x), e));
            }
        }
    }
    if let Some(s) = v.as_str() {
        for (what, x) in [("unknown", "transformer"), ("empty", ""), ("upper case", "LSTM")] {
            if x != s {
                out.push((format!("{what} name"), Json::String(x.into()), e));
            }
        }
        if key == "type" {
            // Another known type in its place: fields or tensors no longer fit.
            for other in ["dense", "lstm", "gru", "cheb_conv", "upsample", "reshape"] {
                if other != s {
                    out.push((format!("type {other}"), Json::String(other.into()), Expect::Err));
                }
            }
        }
    }
    if let Some(b) = v.as_bool() {
        out.push(("flipped".into(), Json::Bool(!b), Expect::Any));
    }
    out
}

/// Field mutations of one metadata JSON key: every field removed, every field given bad values.
fn json_cases(
    file: &File,
    key: &str,
    rng: &mut Rng,
    limit: usize,
) -> Vec<(String, Vec<u8>, Expect)> {
    let root = file.meta_json(key);
    let mut paths = Vec::new();
    field_paths(&root, &mut Vec::new(), &mut paths);
    let mut cases = Vec::new();
    for (path, field) in &paths {
        let value = get_field(&root, path, field);
        let optional = ["alpha", "dt", "divisor", "rest_shape"].contains(&field.as_str());
        // The body's fields are checked against the body when the model is built (a file
        // for another body may be a valid file).
        let at_model =
            |e: Expect| if key == "body" && e == Expect::Err { Expect::ModelErr } else { e };
        let removed = set_field(&root, path, field, None);
        cases.push((
            format!("{key}{path:?}.{field} removed"),
            file.with_meta(key, Some(removed.to_json_string())).to_bytes(),
            at_model(if optional { Expect::Any } else { Expect::Err }),
        ));
        for (what, x, e) in bad_values(field, value, optional) {
            let e = if key == "body" && !optional { Expect::ModelErr } else { e };
            let m = set_field(&root, path, field, Some(&x));
            cases.push((
                format!("{key}{path:?}.{field} = {what}"),
                file.with_meta(key, Some(m.to_json_string())).to_bytes(),
                at_model(e),
            ));
        }
    }
    // Keep the number of cases bounded: a seeded sample when there are more than `limit`.
    while cases.len() > limit {
        let i = rng.below(cases.len());
        cases.swap_remove(i);
    }
    cases
}

#[test]
fn metadata_json_mutations_are_refused() {
    for (name, bytes, body) in fixtures() {
        let file = File::parse(&bytes);
        let mut rng = Rng(3);
        let mut cases = Vec::new();
        let keys: Vec<String> = file.meta.iter().map(|(k, _)| k.clone()).collect();
        for key in &keys {
            let v = &file.meta.iter().find(|(k, _)| k == key).unwrap().1;
            if v.starts_with('{') || v.starts_with('[') {
                cases.extend(json_cases(&file, key, &mut rng, 250));
                // Deep nesting, truncated and non-JSON text.
                for (what, text) in [
                    ("deeply nested", "[".repeat(100_000)),
                    ("nested 63", format!("{}{}", "[".repeat(63), "]".repeat(63))),
                    ("nested objects", "{\"a\":".repeat(5000)),
                    ("truncated", v[..v.len() / 2].to_string()),
                    ("not JSON", "layers please".to_string()),
                    ("empty", String::new()),
                    ("a number", "1e12".to_string()),
                    ("infinite number", "[1e400]".to_string()),
                    ("lone surrogate", "[\"\\ud800\"]".to_string()),
                    ("nul", "[\"\\u0000\"]".to_string()),
                ] {
                    let expect = if key == "body" { Expect::Any } else { Expect::Err };
                    let expect =
                        if key == "decoder" && what == "nested 63" { Expect::Err } else { expect };
                    cases.push((
                        format!("{key} {what}"),
                        file.with_meta(key, Some(text)).to_bytes(),
                        expect,
                    ));
                }
            }
            // The key missing altogether.
            let expect = match key.as_str() {
                "source" => Expect::Any,
                "startup" if body == Body::Raw => Expect::Any,
                "body" if body == Body::Raw => Expect::Any,
                _ => Expect::Err,
            };
            cases.push((format!("{key} missing"), file.with_meta(key, None).to_bytes(), expect));
        }
        // Plain-string keys with wrong values.
        for (key, value, expect) in [
            ("format", "dsnet-body", Expect::Err),
            ("format", "", Expect::Err),
            ("format_version", "2", Expect::Err),
            ("format_version", "1.0", Expect::Err),
            ("frame_rate", "0", Expect::Err),
            ("frame_rate", "-60", Expect::Err),
            ("frame_rate", "nan", Expect::Err),
            ("frame_rate", "inf", Expect::Err),
            ("frame_rate", "1e400", Expect::Err),
            ("frame_rate", "sixty", Expect::Err),
            ("frame_rate", "1e-300", Expect::Any),
            ("startup", "sometimes", Expect::Err),
            ("source", "\u{0}\u{ffff}", Expect::Any),
        ] {
            cases.push((
                format!("{key} = {value:?}"),
                file.with_meta(key, Some(value.into())).to_bytes(),
                expect,
            ));
        }
        // A metadata value that is not a string, and metadata that is not an object.
        let (header, data) = split(&bytes);
        let Json::Object(entries) = &header else { panic!() };
        for (what, m) in [
            ("a number value", Json::Object(vec![("format".into(), Json::Number(1.0))])),
            ("a list", nums(&[1.0])),
            ("null", Json::Null),
        ] {
            let mut e = entries.clone();
            e.retain(|(k, _)| k != "__metadata__");
            e.push(("__metadata__".into(), m));
            cases.push((
                format!("metadata {what}"),
                assemble(&Json::Object(e).to_json_string(), &data),
                Expect::Err,
            ));
        }
        let t = replay_all(name, cases, body, 6);
        println!("{name}: {} json mutations, {} loaded", t.cases, t.loaded);
    }
}

#[test]
fn tensor_mutations_are_refused() {
    for (name, bytes, body) in fixtures() {
        let file = File::parse(&bytes);
        let mut cases = Vec::new();
        for (i, t) in file.tensors.iter().enumerate() {
            let tn = &t.name;
            // Missing.
            let mut f = file.clone();
            f.tensors.remove(i);
            cases.push((format!("{tn} missing"), f.to_bytes(), Expect::Err));
            // Dtype swaps with the byte length kept consistent (the loader, not safetensors,
            // must refuse them): same-width swaps keep the data, others resize it.
            for dtype in ["I32", "U32", "F64", "I64", "F16", "BF16", "U8", "BOOL"] {
                if dtype == t.dtype {
                    continue;
                }
                let width = match dtype {
                    "F64" | "I64" => 8,
                    "F16" | "BF16" => 2,
                    "U8" | "BOOL" => 1,
                    _ => 4,
                };
                let count: usize = t.shape.iter().product();
                let mut f = file.clone();
                let m = f.tensor_mut(tn);
                m.dtype = dtype.into();
                m.data = (0..count * width).map(|k| (k % 3) as u8).collect();
                // F16/BF16 are legal storage for weight tensors (FORMAT.md 2.1).
                let weight = tn.ends_with(".weight")
                    || tn.ends_with(".weight_ih")
                    || tn.ends_with(".weight_hh");
                let expect = if weight && (dtype == "F16" || dtype == "BF16") {
                    Expect::Any
                } else {
                    Expect::Err
                };
                cases.push((format!("{tn} as {dtype}"), f.to_bytes(), expect));
            }
            // Shape swaps, data resized to match.
            let mut shapes: Vec<Vec<usize>> = vec![
                t.shape.iter().rev().copied().collect(),
                [t.shape.clone(), vec![1]].concat(),
                [vec![1], t.shape.clone()].concat(),
                vec![t.shape.iter().product()],
                vec![],
            ];
            let mut plus = t.shape.clone();
            plus[0] += 1;
            shapes.push(plus);
            if t.shape[0] > 1 {
                let mut minus = t.shape.clone();
                minus[0] -= 1;
                shapes.push(minus);
            }
            let width = t.data.len() / t.shape.iter().product::<usize>().max(1);
            for s in shapes {
                if s == t.shape {
                    continue;
                }
                let mut f = file.clone();
                let m = f.tensor_mut(tn);
                let count: usize = s.iter().product();
                m.data = (0..count * width).map(|k| m.data.get(k).copied().unwrap_or(0)).collect();
                m.shape = s.clone();
                cases.push((format!("{tn} shape {s:?}"), f.to_bytes(), Expect::Err));
            }
            // Non-finite values (F32 tensors) and out-of-range sparse indices (I32).
            if t.dtype == "F32" {
                for (what, x) in
                    [("NaN", f32::NAN), ("+inf", f32::INFINITY), ("-inf", f32::NEG_INFINITY)]
                {
                    let mut f = file.clone();
                    let m = f.tensor_mut(tn);
                    let at = 4 * ((m.data.len() / 4) / 2);
                    m.data[at..at + 4].copy_from_slice(&x.to_le_bytes());
                    cases.push((format!("{tn} with {what}"), f.to_bytes(), Expect::Err));
                }
                if tn.ends_with(".std") {
                    let mut f = file.clone();
                    f.tensor_mut(tn).data[..4].copy_from_slice(&0f32.to_le_bytes());
                    cases.push((format!("{tn} with a zero"), f.to_bytes(), Expect::Err));
                }
            }
            if t.dtype == "I32" {
                let n = t.data.len() / 4;
                for (what, at, x) in [
                    ("first = -1", 0, -1),
                    ("middle = 2^31 - 1", n / 2, i32::MAX),
                    ("middle = -2^31", n / 2, i32::MIN),
                    ("last = 1e9", n - 1, 1_000_000_000),
                ] {
                    let mut f = file.clone();
                    let m = f.tensor_mut(tn);
                    m.data[4 * at..4 * at + 4].copy_from_slice(&x.to_le_bytes());
                    cases.push((format!("{tn} {what}"), f.to_bytes(), Expect::Err));
                }
                if tn.ends_with("indptr") {
                    // The last entry no longer the number of stored values.
                    let mut f = file.clone();
                    let m = f.tensor_mut(tn);
                    let last = read_i32(&m.data, n - 1) + 1;
                    m.data[4 * (n - 1)..].copy_from_slice(&last.to_le_bytes());
                    cases.push((format!("{tn} last + 1"), f.to_bytes(), Expect::Err));
                }
                if tn.ends_with("indptr") && n > 3 {
                    // Not monotone (two interior entries swapped, unless equal).
                    let mut f = file.clone();
                    let m = f.tensor_mut(tn);
                    let (a, b) = (read_i32(&m.data, 1), read_i32(&m.data, 2));
                    if a != b {
                        m.data[4..8].copy_from_slice(&b.to_le_bytes());
                        m.data[8..12].copy_from_slice(&a.to_le_bytes());
                        cases.push((format!("{tn} not monotone"), f.to_bytes(), Expect::Err));
                    }
                }
            }
        }
        // Two tensors of different shapes swapping names.
        let pair =
            (1..file.tensors.len()).find(|&j| file.tensors[j].shape != file.tensors[0].shape);
        if let Some(j) = pair {
            let mut f = file.clone();
            let (a, b) = (f.tensors[0].name.clone(), f.tensors[j].name.clone());
            f.tensors[0].name = b;
            f.tensors[j].name = a;
            cases.push(("two names swapped".into(), f.to_bytes(), Expect::Err));
        }
        let t = replay_all(name, cases, body, 4);
        println!("{name}: {} tensor mutations, {} loaded", t.cases, t.loaded);
    }
}

fn read_i32(data: &[u8], i: usize) -> i32 {
    i32::from_le_bytes(data[4 * i..4 * i + 4].try_into().unwrap())
}

#[test]
fn a_dynamics_file_for_another_body_is_refused() {
    // research_small (572 vertices) against the demo body, and the demo dynamics against the
    // research_small body: both refused at the model build, naming the vertex counts.
    let research = fixture("research_small.dsnet.safetensors");
    let e = Model::from_bytes(None, Some(&research), &ModelParams::default()).unwrap_err();
    assert!(e.to_string().contains("572"), "{e}");
    let demo = demo_dynamics_bytes(DemoLatent::Z8);
    let e = Model::from_bytes(Some(research_body_bytes()), Some(&demo), &ModelParams::default())
        .unwrap_err();
    assert!(e.to_string().contains("6890"), "{e}");
    replay_c("research_small on the demo body", &research, Body::Demo, true);
    let _ = research_body();
}

#[test]
fn demo_dynamics_mutations_are_refused() {
    // The full-size demo file (6890 vertices): its load is the slow one, so a small sample.
    let bytes = demo_dynamics_bytes(DemoLatent::Z8);
    assert!(replay("demo", &bytes, Body::Demo, Expect::Any));
    let file = File::parse(&bytes);
    let header_end = 8 + u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut rng = Rng(17);
    let mut cases = Vec::new();
    for _ in 0..6 {
        let n = rng.below(bytes.len());
        cases.push((format!("truncated to {n}"), bytes[..n].to_vec(), Expect::Err));
    }
    for _ in 0..12 {
        let bit = rng.below(header_end * 8);
        let mut m = bytes.clone();
        m[bit / 8] ^= 1 << (bit % 8);
        cases.push((format!("header bit {bit} flipped"), m, Expect::Any));
    }
    let mut cases_json = json_cases(&file, "decoder", &mut rng, 8);
    cases_json.extend(json_cases(&file, "network", &mut rng, 5));
    cases_json.extend(json_cases(&file, "input", &mut rng, 4));
    cases.extend(cases_json);
    let body = file.meta_json("body");
    let huge = set_field(&body, &[], "num_vertices", Some(&Json::Number(1e12)));
    cases.push((
        "body.num_vertices = 1e12".into(),
        file.with_meta("body", Some(huge.to_json_string())).to_bytes(),
        Expect::Err,
    ));
    for name in ["input.std", "output.mean"] {
        let mut f = file.clone();
        f.tensors.retain(|t| t.name != name);
        cases.push((format!("{name} missing"), f.to_bytes(), Expect::Err));
    }
    let t = replay_all("demo", cases, Body::Demo, 8);
    assert!(t.refused > t.loaded, "{t:?}");
}
