//! Status codes, the thread-local last-error message, and the one panic boundary every exported
//! function body runs inside.

use std::cell::RefCell;
use std::ffi::{c_char, c_int, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

use crate::Error;

/// The result of a fallible call. Values are stable: they never change meaning between releases,
/// and new kinds get new values.
///
/// On any value but `DSNET_STATUS_OK`, `dsnet_last_error()` holds a message naming the problem.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum dsnet_status {
    /// Success.
    Ok = 0,
    /// A required pointer argument is NULL.
    NullPointer = 1,
    /// An argument is invalid (a bad `struct_size`, a misaligned or overlapping buffer, ...).
    InvalidArgument = 2,
    /// An input array has the wrong number of values (the message gives the number expected).
    WrongLength = 3,
    /// An output buffer is too small (the message gives the number of elements needed: values,
    /// or bytes for a byte buffer).
    BufferTooSmall = 4,
    /// An input contains NaN or infinity (the message gives the first bad index).
    NonFinite = 5,
    /// A file could not be read.
    Io = 6,
    /// Bytes are malformed: a file that is not safetensors, is truncated, or has a tensor or
    /// metadata entry missing or invalid; or a truncated or garbled state blob.
    MalformedFile = 7,
    /// Two things that must fit together do not (a dynamics file for another body, a raw-input
    /// dynamics file given to a model, a state blob of another model).
    Mismatch = 8,
    /// The request is valid but not supported by this build or machine (a kernel level the CPU
    /// lacks, a state blob of an unknown version).
    Unsupported = 9,
    /// An internal error (a Rust panic) was caught at the boundary. A handle that was in use is
    /// unusable afterwards: its calls return this status again; free it.
    Panic = 10,
    /// A batch step stepped some characters and refused others (a NaN pose, a character of
    /// another model, ...): the per-character statuses say which; the refused ones are unchanged.
    BatchPartial = 11,
}

impl dsnet_status {
    /// Every status, in value order.
    pub fn all() -> &'static [dsnet_status] {
        use dsnet_status::*;
        &[
            Ok,
            NullPointer,
            InvalidArgument,
            WrongLength,
            BufferTooSmall,
            NonFinite,
            Io,
            MalformedFile,
            Mismatch,
            Unsupported,
            Panic,
            BatchPartial,
        ]
    }

    /// The status with this numeric value, if any.
    pub fn from_code(code: c_int) -> Option<dsnet_status> {
        Self::all().iter().copied().find(|s| *s as c_int == code)
    }

    /// The C enumerator's name, e.g. `DSNET_STATUS_WRONG_LENGTH`.
    pub fn name(self) -> &'static CStr {
        use dsnet_status::*;
        match self {
            Ok => c"DSNET_STATUS_OK",
            NullPointer => c"DSNET_STATUS_NULL_POINTER",
            InvalidArgument => c"DSNET_STATUS_INVALID_ARGUMENT",
            WrongLength => c"DSNET_STATUS_WRONG_LENGTH",
            BufferTooSmall => c"DSNET_STATUS_BUFFER_TOO_SMALL",
            NonFinite => c"DSNET_STATUS_NON_FINITE",
            Io => c"DSNET_STATUS_IO",
            MalformedFile => c"DSNET_STATUS_MALFORMED_FILE",
            Mismatch => c"DSNET_STATUS_MISMATCH",
            Unsupported => c"DSNET_STATUS_UNSUPPORTED",
            Panic => c"DSNET_STATUS_PANIC",
            BatchPartial => c"DSNET_STATUS_BATCH_PARTIAL",
        }
    }

    /// A short human description, e.g. `wrong length`.
    pub fn description(self) -> &'static CStr {
        use dsnet_status::*;
        match self {
            Ok => c"ok",
            NullPointer => c"null pointer",
            InvalidArgument => c"invalid argument",
            WrongLength => c"wrong length",
            BufferTooSmall => c"buffer too small",
            NonFinite => c"non-finite input",
            Io => c"i/o error",
            MalformedFile => c"malformed file",
            Mismatch => c"mismatch",
            Unsupported => c"unsupported",
            Panic => c"internal error (panic)",
            BatchPartial => c"batch partly stepped",
        }
    }
}

/// The status a library [`Error`] is reported as.
impl From<&Error> for dsnet_status {
    fn from(error: &Error) -> Self {
        // Exhaustive on purpose: a new error kind must be given its status here.
        match error {
            Error::Io { .. } => dsnet_status::Io,
            Error::Malformed(_) | Error::Tensor { .. } | Error::Metadata { .. } => {
                dsnet_status::MalformedFile
            }
            Error::Length { .. } => dsnet_status::WrongLength,
            Error::BufferTooSmall { .. } => dsnet_status::BufferTooSmall,
            Error::NonFinite { .. } => dsnet_status::NonFinite,
            Error::InvalidArgument(_) => dsnet_status::InvalidArgument,
            Error::Mismatch(_) => dsnet_status::Mismatch,
            Error::Unsupported(_) => dsnet_status::Unsupported,
        }
    }
}

/// A failed call as the boundary reports it: a status and the message for `dsnet_last_error()`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct Failure {
    /// The status returned to C.
    pub(crate) status: dsnet_status,
    /// The message stored as the thread's last error.
    pub(crate) message: String,
}

impl Failure {
    /// A failure with this status and message.
    pub(crate) fn new(status: dsnet_status, message: impl Into<String>) -> Self {
        Failure { status, message: message.into() }
    }
    /// `what` is NULL.
    pub(crate) fn null(what: &str) -> Self {
        Failure::new(dsnet_status::NullPointer, format!("{what} is NULL"))
    }
    /// An invalid argument.
    pub(crate) fn invalid(message: impl Into<String>) -> Self {
        Failure::new(dsnet_status::InvalidArgument, message)
    }
}

impl From<Error> for Failure {
    fn from(error: Error) -> Self {
        Failure { status: dsnet_status::from(&error), message: error.to_string() }
    }
}

/// What an exported function body returns.
pub(crate) type CResult<T> = Result<T, Failure>;

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

/// Stores `message` as this thread's last error (interior NULs are escaped) and sends the same
/// text to the log callback, if any, at `DSNET_LOG_ERROR`.
fn set_last_error(message: &str) {
    let c = CString::new(message.replace('\0', "\\0")).unwrap_or_default();
    // `try_with`: during thread teardown the slot may be gone; the status still reports the failure.
    let _ = LAST_ERROR.try_with(|slot| *slot.borrow_mut() = c);
    super::log::emit(super::log::dsnet_log_level::Error, message);
}

/// Text of a panic payload.
fn panic_message(payload: &(dyn std::any::Any + Send)) -> &str {
    if let Some(s) = payload.downcast_ref::<&str>() {
        s
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s
    } else {
        "(no message)"
    }
}

/// The panic boundary of a fallible exported function: runs `body`, catching any panic, and turns
/// the outcome into a status, storing the message of a failure as the thread's last error.
pub(crate) fn guard(body: impl FnOnce() -> CResult<()>) -> dsnet_status {
    // AssertUnwindSafe: state a panic may leave half-updated belongs to a handle, and the handle
    // modules mark a handle unusable when a panic interrupts a call on it.
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => dsnet_status::Ok,
        Ok(Err(failure)) => {
            set_last_error(&failure.message);
            failure.status
        }
        Err(payload) => {
            set_last_error(&format!("internal error (panic): {}", panic_message(&*payload)));
            dsnet_status::Panic
        }
    }
}

/// The panic boundary of an infallible exported function (a query returning a value): runs `body`,
/// and on a panic stores the last error and returns `on_panic`.
pub(crate) fn guard_value<T>(on_panic: T, body: impl FnOnce() -> T) -> T {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(value) => value,
        Err(payload) => {
            set_last_error(&format!("internal error (panic): {}", panic_message(&*payload)));
            on_panic
        }
    }
}

/// The message of the most recent failed call on the calling thread, NUL-terminated UTF-8; the empty
/// string if no call on this thread has failed. Successful calls leave it unchanged.
///
/// The pointer stays valid until the next failing call on the same thread (or the thread's exit); copy
/// the text to keep it longer. Never returns NULL.
#[no_mangle]
pub extern "C" fn dsnet_last_error() -> *const c_char {
    guard_value(c"".as_ptr(), || {
        LAST_ERROR.try_with(|slot| slot.borrow().as_ptr()).unwrap_or(c"".as_ptr())
    })
}

/// Copies the calling thread's last-error message (see `dsnet_last_error()`) into `buffer`, as
/// `snprintf` does: at most `buffer_len - 1` bytes and a terminating NUL.
///
/// Returns the message's full length in bytes, without the NUL: the text was truncated if that is
/// `>= buffer_len`. `buffer` may be NULL when `buffer_len` is 0 (to ask for the length); a NULL `buffer`
/// is treated as `buffer_len` 0. This function never changes the last error.
#[no_mangle]
pub unsafe extern "C" fn dsnet_last_error_copy(buffer: *mut c_char, buffer_len: usize) -> usize {
    guard_value(0, || {
        LAST_ERROR
            .try_with(|slot| {
                let message = slot.borrow();
                let bytes = message.as_bytes();
                if !buffer.is_null() && buffer_len > 0 {
                    let n = bytes.len().min(buffer_len - 1);
                    // SAFETY: the caller guarantees `buffer` points to `buffer_len` writable bytes;
                    // `n + 1 <= buffer_len`; the message is our own allocation, so they do not overlap.
                    unsafe {
                        std::ptr::copy_nonoverlapping(bytes.as_ptr(), buffer.cast::<u8>(), n);
                        *buffer.add(n) = 0;
                    }
                }
                bytes.len()
            })
            .unwrap_or(0)
    })
}

/// A static, NUL-terminated description of a status value, e.g. `"wrong length"`;
/// `"unknown status"` for a value that is not a `dsnet_status`. Never returns NULL.
#[no_mangle]
pub extern "C" fn dsnet_status_str(status: c_int) -> *const c_char {
    guard_value(c"unknown status".as_ptr(), || match dsnet_status::from_code(status) {
        Some(s) => s.description().as_ptr(),
        None => c"unknown status".as_ptr(),
    })
}

/// A static, NUL-terminated name of a status value as in this header, e.g.
/// `"DSNET_STATUS_WRONG_LENGTH"`; `"DSNET_STATUS_UNKNOWN"` for a value that is not a `dsnet_status`.
/// Never returns NULL.
#[no_mangle]
pub extern "C" fn dsnet_status_name(status: c_int) -> *const c_char {
    guard_value(c"DSNET_STATUS_UNKNOWN".as_ptr(), || match dsnet_status::from_code(status) {
        Some(s) => s.name().as_ptr(),
        None => c"DSNET_STATUS_UNKNOWN".as_ptr(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn last_error() -> String {
        // SAFETY: dsnet_last_error never returns NULL and its string is NUL-terminated.
        unsafe { CStr::from_ptr(dsnet_last_error()) }.to_str().unwrap().to_owned()
    }

    #[test]
    fn panic_is_caught_and_reported() {
        let status = guard(|| panic!("boom {}", 42));
        assert_eq!(status, dsnet_status::Panic);
        assert_eq!(last_error(), "internal error (panic): boom 42");
        let value = guard_value(7usize, || panic!("static message"));
        assert_eq!(value, 7);
        assert_eq!(last_error(), "internal error (panic): static message");
    }

    #[test]
    fn failure_sets_message_and_success_keeps_it() {
        let status = guard(|| Err(Failure::null("model")));
        assert_eq!(status, dsnet_status::NullPointer);
        assert_eq!(last_error(), "model is NULL");
        assert_eq!(guard(|| Ok(())), dsnet_status::Ok);
        assert_eq!(last_error(), "model is NULL");
    }

    #[test]
    fn interior_nul_is_escaped() {
        guard(|| Err(Failure::invalid("a\0b")));
        assert_eq!(last_error(), "a\\0b");
    }

    #[test]
    fn names_and_values_are_consistent() {
        for (i, s) in dsnet_status::all().iter().enumerate() {
            assert_eq!(*s as c_int, i as c_int, "values are dense and in order");
            assert_eq!(dsnet_status::from_code(i as c_int), Some(*s));
            assert!(s.name().to_str().unwrap().starts_with("DSNET_STATUS_"));
        }
        assert_eq!(dsnet_status::from_code(-1), None);
        assert_eq!(dsnet_status::from_code(dsnet_status::all().len() as c_int), None);
    }
}
