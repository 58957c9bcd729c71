//! The library's version at run time. The header's `DSNET_VERSION_*` macros give the version the
//! caller was compiled against; both come from `Cargo.toml` (tests/capi/header.rs checks
//! it).

use std::ffi::c_char;

use super::status::guard_value;

/// The version string, NUL-terminated, from Cargo.toml.
const VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "\0");

/// Parses a decimal version component at compile time (a non-digit is a compile error).
const fn parse_component(s: &str) -> u32 {
    let bytes = s.as_bytes();
    let mut value = 0u32;
    let mut i = 0;
    while i < bytes.len() {
        assert!(bytes[i].is_ascii_digit(), "version component is not a decimal number");
        value = value * 10 + (bytes[i] - b'0') as u32;
        i += 1;
    }
    value
}

/// The library's version as one number, `major * 10000 + minor * 100 + patch`.
const VERSION_NUMBER: u32 = parse_component(env!("CARGO_PKG_VERSION_MAJOR")) * 10000
    + parse_component(env!("CARGO_PKG_VERSION_MINOR")) * 100
    + parse_component(env!("CARGO_PKG_VERSION_PATCH"));

// The encoding needs minor and patch below 100.
const _: () = assert!(
    parse_component(env!("CARGO_PKG_VERSION_MINOR")) < 100
        && parse_component(env!("CARGO_PKG_VERSION_PATCH")) < 100
);

/// The version of the loaded library, e.g. `"0.1.0"` (static, NUL-terminated, never NULL). Compare it
/// with `DSNET_VERSION_STRING`, the version of the header the caller was compiled against.
#[no_mangle]
pub extern "C" fn dsnet_version() -> *const c_char {
    guard_value(VERSION.as_ptr().cast(), || VERSION.as_ptr().cast())
}

/// The version of the loaded library as `major * 10000 + minor * 100 + patch` (0.1.0 is 100), the same
/// encoding as `DSNET_VERSION_NUMBER`.
#[no_mangle]
pub extern "C" fn dsnet_version_number() -> u32 {
    guard_value(VERSION_NUMBER, || VERSION_NUMBER)
}
