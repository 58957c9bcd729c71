//! Resource bounds of the loaders (docs/RELIABILITY.md "Limits"): a small hostile file whose
//! header claims something huge is refused with a typed error naming the problem before
//! anything of the claimed size is allocated. The counting allocator sums every byte the load
//! call requests on this thread; each must stay under [`BUDGET`].

use crate::alloc_support;

use dsnet::body::BodyModel;
use dsnet::character::Character;
use dsnet::dynamics::DynamicsModel;
use dsnet::error::Error;
use dsnet::format::json::MAX_DEPTH;
use dsnet::format::MAX_HEADER_BYTES;
use dsnet::model::Model;
use std::sync::Arc;

/// Bytes a refused load may request in all (a few MB; the claims below are 100 GB).
const BUDGET: usize = 4 << 20;
/// The claimed size: 100 GB.
const HUGE: u64 = 100_000_000_000;

/// A safetensors file: the 8-byte header length, then `json` (padded with spaces to `pad_to`
/// bytes in all).
fn file(json: &str, pad_to: usize) -> Vec<u8> {
    let mut body = json.as_bytes().to_vec();
    while body.len() + 8 < pad_to {
        body.push(b' ');
    }
    let mut f = (body.len() as u64).to_le_bytes().to_vec();
    f.extend(body);
    f
}

/// Runs `load` under the counting allocator; asserts it failed as `check` says, within budget.
#[track_caller]
fn refused<T: std::fmt::Debug>(
    what: &str,
    load: impl FnOnce() -> dsnet::error::Result<T>,
    check: impl Fn(&Error) -> bool,
) -> usize {
    let mut result = None;
    let bytes = alloc_support::bytes_on_this_thread(|| result = Some(load()));
    let err = result.unwrap().expect_err(what);
    assert!(check(&err), "{what}: unexpected error: {err}");
    assert!(bytes < BUDGET, "{what}: the refused load requested {bytes} bytes");
    bytes
}

pub fn hostile_headers_are_refused_before_allocating() {
    let mut report = Vec::new();

    // 64 bytes whose length field claims a 100 GB header.
    let mut claim = HUGE.to_le_bytes().to_vec();
    claim.extend(std::iter::repeat_n(b'{', 56));
    assert_eq!(claim.len(), 64);
    let limit = format!("exceeds the limit of {MAX_HEADER_BYTES} bytes");
    let is_limit = |e: &Error| matches!(e, Error::Malformed(m) if m.contains(&limit));
    report.push((
        "body, 100 GB header length",
        refused("body", || BodyModel::from_bytes(&claim), is_limit),
    ));
    report.push((
        "dynamics, 100 GB header length",
        refused("dynamics", || DynamicsModel::from_bytes(&claim), is_limit),
    ));
    report.push((
        "model, 100 GB header length",
        refused("model", || Model::from_bytes(Some(&claim), None, &Default::default()), is_limit),
    ));

    // A header of a few dozen bytes declaring one 100 GB tensor (25e9 f32 values).
    let tensor = file(
        &format!(
            r#"{{"v_template":{{"dtype":"F32","shape":[25000000000],"data_offsets":[0,{HUGE}]}}}}"#
        ),
        0,
    );
    assert!(tensor.len() < 100, "{} bytes", tensor.len());
    let is_bad = |e: &Error| matches!(e, Error::Malformed(_) | Error::Tensor { .. });
    report.push((
        "body, one 100 GB tensor",
        refused("body", || BodyModel::from_bytes(&tensor), is_bad),
    ));
    report.push((
        "dynamics, one 100 GB tensor",
        refused("dynamics", || DynamicsModel::from_bytes(&tensor), is_bad),
    ));
    // A shape whose element count overflows.
    let overflow =
        file(r#"{"w":{"dtype":"F32","shape":[4294967296,4294967296,16],"data_offsets":[0,0]}}"#, 0);
    report.push((
        "body, overflowing shape",
        refused("body", || BodyModel::from_bytes(&overflow), is_bad),
    ));

    // A nesting bomb in the metadata JSON (100,000 brackets in a 100 KB file).
    let bomb = "[".repeat(100_000);
    let nested =
        file(&format!(r#"{{"__metadata__":{{"format":"dsnet-dynamics","network":"{bomb}"}}}}"#), 0);
    report.push((
        "dynamics, 100,000-deep JSON",
        refused(
            "dynamics",
            || DynamicsModel::from_bytes(&nested),
            |e| {
                let m = e.to_string();
                m.contains("network") || m.contains("format")
            },
        ),
    ));

    // The same bomb straight into the metadata JSON parser: refused at its depth limit.
    let mut parsed = None;
    let bytes =
        alloc_support::bytes_on_this_thread(|| parsed = Some(dsnet::format::Json::parse(&bomb)));
    let e = parsed.unwrap().expect_err("a 100,000-deep JSON value");
    assert!(e.to_string().contains("nesting too deep"), "{e} (limit {MAX_DEPTH})");
    assert!(bytes < BUDGET, "the JSON parser requested {bytes} bytes");
    report.push(("JSON parser, 100,000-deep array", bytes));

    // A state blob of 64 bytes whose header claims 2^32 values per section.
    let model = Arc::new(Model::demo());
    let ch = Character::new(Arc::clone(&model), &[]).unwrap();
    let mut blob = ch.save_state();
    blob.truncate(64);
    for f in (32..56).step_by(4) {
        blob[f..f + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    }
    let mut target = ch.clone();
    report.push((
        "state blob, 64 bytes claiming 4e9 values",
        refused(
            "state blob",
            || target.restore_state(&blob),
            |e| matches!(e, Error::Malformed(_) | Error::Mismatch(_) | Error::Unsupported(_)),
        ),
    ));
    assert!(target.save_state() == ch.save_state(), "a refused restore changed the character");

    for (what, bytes) in report {
        println!("{what}: refused, {bytes} bytes requested (budget {BUDGET})");
    }
}
