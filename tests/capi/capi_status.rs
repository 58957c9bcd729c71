//! The C API's status codes, last-error message and version, called from Rust as C would call them.

use std::ffi::{c_int, CStr};

use dsnet::capi::*;
use dsnet::Error;

fn cstr(p: *const std::ffi::c_char) -> String {
    assert!(!p.is_null());
    // SAFETY: the API returns NUL-terminated strings (checked non-null above).
    unsafe { CStr::from_ptr(p) }.to_str().unwrap().to_owned()
}

fn last_error() -> String {
    cstr(dsnet_last_error())
}

/// A failing call on this thread: a NULL out-pointer.
fn fail_with_null_out() -> dsnet_status {
    // SAFETY: NULL arguments are checked and reported.
    unsafe { model::dsnet_model_load(std::ptr::null(), std::ptr::null(), std::ptr::null_mut()) }
}

#[test]
fn every_error_kind_has_its_status() {
    let io = std::io::Error::new(std::io::ErrorKind::NotFound, "gone");
    let cases = [
        (Error::Io { path: "p".into(), source: io }, dsnet_status::Io),
        (Error::Malformed("m".into()), dsnet_status::MalformedFile),
        (Error::tensor("t", "bad"), dsnet_status::MalformedFile),
        (Error::metadata("k", "bad"), dsnet_status::MalformedFile),
        (Error::Length { what: "pose".into(), expected: 72, got: 3 }, dsnet_status::WrongLength),
        (
            Error::BufferTooSmall { what: "o".into(), needed: 9, got: 1 },
            dsnet_status::BufferTooSmall,
        ),
        (
            Error::NonFinite { what: "pose".into(), index: 1, value: f32::NAN },
            dsnet_status::NonFinite,
        ),
        (Error::InvalidArgument("x".into()), dsnet_status::InvalidArgument),
        (Error::Mismatch("x".into()), dsnet_status::Mismatch),
        (Error::Unsupported("x".into()), dsnet_status::Unsupported),
    ];
    for (error, status) in &cases {
        assert_eq!(dsnet_status::from(error), *status, "{error}");
    }
}

/// The values are the ABI: pinned here so that a change is a deliberate, visible edit.
#[test]
fn status_values_are_stable() {
    use dsnet_status::*;
    let pinned = [
        (Ok, 0),
        (NullPointer, 1),
        (InvalidArgument, 2),
        (WrongLength, 3),
        (BufferTooSmall, 4),
        (NonFinite, 5),
        (Io, 6),
        (MalformedFile, 7),
        (Mismatch, 8),
        (Unsupported, 9),
        (Panic, 10),
        (BatchPartial, 11),
    ];
    assert_eq!(pinned.len(), dsnet_status::all().len());
    for (status, value) in pinned {
        assert_eq!(status as c_int, value, "{status:?}");
    }
}

/// Every `DSNET_STATUS_X = N` of the committed header is what dsnet_status_name(N) says, and every
/// status appears in the header.
#[test]
fn header_enumerators_match_status_names() {
    let header =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/include/dsnet.h")).unwrap();
    let mut seen = 0;
    for line in header.lines() {
        let line = line.trim().trim_end_matches(',');
        if let Some((name, value)) = line.split_once(" = ") {
            if name.starts_with("DSNET_STATUS_") {
                let value: c_int = value.parse().unwrap();
                assert_eq!(cstr(dsnet_status_name(value)), name);
                seen += 1;
            }
        }
    }
    assert_eq!(seen, dsnet_status::all().len());
}

#[test]
fn status_strings() {
    let mut descriptions = std::collections::HashSet::new();
    for s in dsnet_status::all() {
        let d = cstr(dsnet_status_str(*s as c_int));
        assert!(!d.is_empty() && d != "unknown status");
        assert!(descriptions.insert(d), "descriptions are distinct");
    }
    assert_eq!(cstr(dsnet_status_str(dsnet_status::WrongLength as c_int)), "wrong length");
    assert_eq!(cstr(dsnet_status_str(-3)), "unknown status");
    assert_eq!(cstr(dsnet_status_str(c_int::MAX)), "unknown status");
    assert_eq!(cstr(dsnet_status_name(12)), "DSNET_STATUS_UNKNOWN");
}

#[test]
fn last_error_is_per_thread_and_kept_by_successes() {
    assert_eq!(fail_with_null_out(), dsnet_status::NullPointer);
    assert_eq!(last_error(), "out_model is NULL");
    // A success leaves the message in place.
    assert!(dsnet_version_number() > 0);
    assert_eq!(last_error(), "out_model is NULL");
    // Another thread's failure and message are its own.
    std::thread::spawn(|| {
        assert_eq!(last_error(), "");
        let mut out = std::ptr::null_mut();
        // SAFETY: a valid out-pointer, NULL params, a path that does not exist.
        let s = unsafe {
            model::dsnet_model_load(c"/no/such/file".as_ptr(), std::ptr::null(), &mut out)
        };
        assert_eq!(s, dsnet_status::Io);
        assert!(last_error().contains("/no/such/file"), "{}", last_error());
        assert!(out.is_null());
    })
    .join()
    .unwrap();
    assert_eq!(last_error(), "out_model is NULL");
}

#[test]
fn last_error_copy_truncates_like_snprintf() {
    fail_with_null_out();
    let message = "out_model is NULL";
    // SAFETY (all calls): buffers are NULL with length 0, or local arrays with their lengths.
    assert_eq!(unsafe { dsnet_last_error_copy(std::ptr::null_mut(), 0) }, message.len());
    assert_eq!(unsafe { dsnet_last_error_copy(std::ptr::null_mut(), 100) }, message.len());
    let mut small = [0x55 as std::ffi::c_char; 4];
    assert_eq!(unsafe { dsnet_last_error_copy(small.as_mut_ptr(), small.len()) }, message.len());
    assert_eq!(cstr(small.as_ptr()), "out");
    let mut exact = [0x55 as std::ffi::c_char; 18];
    assert_eq!(unsafe { dsnet_last_error_copy(exact.as_mut_ptr(), exact.len()) }, message.len());
    assert_eq!(cstr(exact.as_ptr()), message);
    let mut one = [0x55 as std::ffi::c_char; 1];
    unsafe { dsnet_last_error_copy(one.as_mut_ptr(), 1) };
    assert_eq!(one[0], 0);
    assert_eq!(last_error(), message, "copying never changes the last error");
}

#[test]
fn version_matches_cargo_toml() {
    assert_eq!(cstr(dsnet_version()), env!("CARGO_PKG_VERSION"));
    let part = |s: &str| s.parse::<u32>().unwrap();
    let expected = part(env!("CARGO_PKG_VERSION_MAJOR")) * 10000
        + part(env!("CARGO_PKG_VERSION_MINOR")) * 100
        + part(env!("CARGO_PKG_VERSION_PATCH"));
    assert_eq!(dsnet_version_number(), expected);
}
