//! Checked conversion of the raw pointers C passes in: handles, input arrays, output buffers,
//! out-pointers and paths. Each check fails with a [`Failure`] naming the argument; slices are built
//! from raw parts only after the null, alignment and length checks.

use std::ffi::{c_char, CStr};
use std::mem::{align_of, size_of};
use std::path::Path;
use std::ptr::NonNull;

use super::dsnet_status;
use super::status::{CResult, Failure};

/// Checks that `len` values of `T` at `ptr` (non-null) are aligned and span at most `isize::MAX` bytes,
/// the requirements of `slice::from_raw_parts`.
fn check_layout<T>(what: &str, ptr: *const T, len: usize) -> CResult<()> {
    if !ptr.is_aligned() {
        return Err(Failure::invalid(format!(
            "{what} is not aligned to {} bytes",
            align_of::<T>()
        )));
    }
    match len.checked_mul(size_of::<T>()) {
        Some(bytes) if bytes <= isize::MAX as usize => Ok(()),
        _ => Err(Failure::invalid(format!("{what}: length {len} is too large"))),
    }
}

/// Borrows the handle `ptr` points to.
///
/// # Safety
/// A non-null `ptr` must point to a live `T` made by this library, not mutated elsewhere during `'a`.
pub(crate) unsafe fn handle<'a, T>(what: &str, ptr: *const T) -> CResult<&'a T> {
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    check_layout(what, ptr, 1)?;
    // SAFETY: non-null and aligned (checked); live and unaliased by the caller's contract.
    Ok(unsafe { &*ptr })
}

/// Borrows the handle `ptr` points to, element `index` of the caller's array `what`, as [`handle`]
/// does; the name `what[index]` is formatted only for the error message, so a check that passes
/// allocates nothing.
///
/// # Safety
/// As [`handle`].
pub(crate) unsafe fn element_handle<'a, T>(
    what: &str,
    index: usize,
    ptr: *const T,
) -> CResult<&'a T> {
    if ptr.is_null() || !ptr.is_aligned() {
        // SAFETY: forwarded from the caller; fails (NULL or misaligned), dereferencing nothing.
        return unsafe { handle(&format!("{what}[{index}]"), ptr) };
    }
    // A live handle spans one `T`, far below isize::MAX bytes: `check_layout` would pass.
    // SAFETY: non-null and aligned (checked); live and unaliased by the caller's contract.
    Ok(unsafe { &*ptr })
}

/// Borrows the caller's input array of `len` values. `ptr` may be NULL only when `len` is 0.
///
/// # Safety
/// When `len > 0` and `ptr` is non-null, `ptr` must point to `len` initialized values that are not
/// written during `'a`.
pub(crate) unsafe fn input<'a, T>(what: &str, ptr: *const T, len: usize) -> CResult<&'a [T]> {
    if len == 0 {
        return Ok(&[]);
    }
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    check_layout(what, ptr, len)?;
    // SAFETY: non-null, aligned, at most isize::MAX bytes (checked); readable by the caller's contract.
    Ok(unsafe { std::slice::from_raw_parts(ptr, len) })
}

/// An element type of the caller's output buffers, with the unit messages count it in.
pub(crate) trait Element {
    /// The plural the messages use: `values` (numbers, statuses), `bytes` (byte buffers).
    const UNIT: &'static str = "values";
}
impl Element for f32 {}
impl Element for u32 {}
impl Element for i32 {}
impl Element for super::dsnet_status {}
impl Element for u8 {
    const UNIT: &'static str = "bytes";
}

/// Borrows the first `needed` values of the caller's output buffer of `len` values. `ptr` may be
/// NULL only when `needed` is 0; `len` less than `needed` is `DSNET_STATUS_BUFFER_TOO_SMALL`.
///
/// # Safety
/// When `needed > 0` and `ptr` is non-null, `ptr` must point to `len` values writable and not
/// otherwise accessed during `'a`.
pub(crate) unsafe fn output<'a, T: Element>(
    what: &str,
    ptr: *mut T,
    len: usize,
    needed: usize,
) -> CResult<&'a mut [T]> {
    if needed == 0 {
        return Ok(&mut []);
    }
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    if len < needed {
        return Err(Failure::new(
            dsnet_status::BufferTooSmall,
            format!("{what}: buffer holds {len} {}, {needed} needed", T::UNIT),
        ));
    }
    check_layout(what, ptr.cast_const(), needed)?;
    // SAFETY: non-null, aligned, at most isize::MAX bytes (checked); `needed <= len` values are
    // writable and unaliased by the caller's contract.
    Ok(unsafe { std::slice::from_raw_parts_mut(ptr, needed) })
}

/// Fails with `DSNET_STATUS_WRONG_LENGTH` naming the caller's argument `what` unless its length
/// `got` is `expected` (checked here so that the message names the C argument, not the stage).
pub(crate) fn check_len(what: &str, got: usize, expected: usize) -> CResult<()> {
    if got == expected {
        Ok(())
    } else {
        Err(crate::Error::Length { what: what.into(), expected, got }.into())
    }
}

/// Checks that `ptr` is non-null and aligned.
pub(crate) fn pointer<T>(what: &str, ptr: *const T) -> CResult<()> {
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    check_layout(what, ptr, 1)
}

/// Checks an out-pointer (where a result is stored on success) is non-null and aligned; the caller
/// writes through it only once the call has succeeded.
pub(crate) fn out_pointer<T>(what: &str, ptr: *mut T) -> CResult<NonNull<T>> {
    pointer(what, ptr.cast_const())?;
    NonNull::new(ptr).ok_or_else(|| Failure::null(what))
}

/// Fails if the byte ranges of two caller arrays overlap (Rust may not alias an output with an input).
pub(crate) fn check_disjoint<T, U>(
    what_a: &str,
    a: *const T,
    len_a: usize,
    what_b: &str,
    b: *const U,
    len_b: usize,
) -> CResult<()> {
    let (a0, b0) = (a as usize, b as usize);
    let a1 = a0.saturating_add(len_a.saturating_mul(size_of::<T>()));
    let b1 = b0.saturating_add(len_b.saturating_mul(size_of::<U>()));
    if len_a > 0 && len_b > 0 && a0 < b1 && b0 < a1 {
        return Err(Failure::invalid(format!("{what_a} and {what_b} overlap")));
    }
    Ok(())
}

/// The path a NUL-terminated C string names; NULL gives `None`. On Unix any bytes are accepted (paths
/// are bytes there); elsewhere the path must be UTF-8.
///
/// # Safety
/// A non-null `ptr` must point to a NUL-terminated string that is not written during `'a`.
pub(crate) unsafe fn path<'a>(what: &str, ptr: *const c_char) -> CResult<Option<&'a Path>> {
    if ptr.is_null() {
        return Ok(None);
    }
    // SAFETY: non-null and NUL-terminated by the caller's contract.
    let bytes = unsafe { CStr::from_ptr(ptr) }.to_bytes();
    if bytes.is_empty() {
        return Err(Failure::invalid(format!("{what} is the empty string")));
    }
    #[cfg(unix)]
    {
        use std::os::unix::ffi::OsStrExt;
        Ok(Some(Path::new(std::ffi::OsStr::from_bytes(bytes))))
    }
    #[cfg(not(unix))]
    {
        let s = std::str::from_utf8(bytes)
            .map_err(|_| Failure::invalid(format!("{what} is not UTF-8")))?;
        Ok(Some(Path::new(s)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn input_checks_null_and_alignment() {
        // SAFETY (all calls below): pointers are NULL, or into `data`, with lengths within it.
        let data = [1.0f32, 2.0, 3.0, 4.0];
        assert_eq!(unsafe { input("x", std::ptr::null::<f32>(), 0) }.unwrap(), &[] as &[f32]);
        let e = unsafe { input("pose", std::ptr::null::<f32>(), 3) }.unwrap_err();
        assert_eq!((e.status, e.message.as_str()), (dsnet_status::NullPointer, "pose is NULL"));
        let misaligned = unsafe { data.as_ptr().cast::<u8>().add(1) }.cast::<f32>();
        let e = unsafe { input("pose", misaligned, 2) }.unwrap_err();
        assert_eq!(e.status, dsnet_status::InvalidArgument);
        assert_eq!(unsafe { input("pose", data.as_ptr(), 4) }.unwrap(), &data);
        let e = unsafe { input("pose", data.as_ptr(), usize::MAX / 2) }.unwrap_err();
        assert_eq!(e.status, dsnet_status::InvalidArgument);
    }

    #[test]
    fn output_checks_size_and_borrows_only_what_is_needed() {
        let mut data = [0.0f32; 4];
        // SAFETY: a pointer into `data` with its length.
        let e = unsafe { output("out_joints", data.as_mut_ptr(), 4, 72) }.unwrap_err();
        assert_eq!(e.status, dsnet_status::BufferTooSmall);
        assert_eq!(e.message, "out_joints: buffer holds 4 values, 72 needed");
        // SAFETY: as above.
        let s = unsafe { output("out", data.as_mut_ptr(), 4, 3) }.unwrap();
        assert_eq!(s.len(), 3);
        // SAFETY: NULL is checked before use.
        let e = unsafe { output("out", std::ptr::null_mut::<f32>(), 4, 3) }.unwrap_err();
        assert_eq!(e.status, dsnet_status::NullPointer);
        let mut bytes = [0u8; 4];
        // SAFETY: a pointer into `bytes` with its length.
        let e = unsafe { output("out_blob", bytes.as_mut_ptr(), 4, 100) }.unwrap_err();
        assert_eq!(e.status, dsnet_status::BufferTooSmall);
        assert_eq!(e.message, "out_blob: buffer holds 4 bytes, 100 needed");
    }

    #[test]
    fn disjointness() {
        let data = [0.0f32; 8];
        let p = data.as_ptr();
        // SAFETY: offsets within `data`.
        let q = unsafe { p.add(4) };
        assert!(check_disjoint("a", p, 4, "b", q, 4).is_ok());
        assert!(check_disjoint("a", p, 5, "b", q, 4).is_err());
        assert!(check_disjoint("a", p, 0, "b", p, 4).is_ok());
    }
}
