//! Status codes, the thread-local last error message, and the mapping from core errors.

use std::cell::RefCell;
use std::ffi::{CString, c_char};

use crate::error::Error;

/// Result of every fallible lm_* function. Values never change; new codes are appended.
pub type LmStatus = i32;

/// Success.
pub const LM_STATUS_OK: LmStatus = 0;
/// A required pointer argument was NULL.
pub const LM_STATUS_NULL_ARGUMENT: LmStatus = 1;
/// A count, stride, enum, flag or option value is invalid, or a float is NaN/Inf.
pub const LM_STATUS_INVALID_ARGUMENT: LmStatus = 2;
/// The mesh is invalid: empty, index out of range, a triangle repeating a vertex.
pub const LM_STATUS_INVALID_MESH: LmStatus = 3;
/// The operation needs a manifold mesh.
pub const LM_STATUS_NOT_MANIFOLD: LmStatus = 4;
/// An output buffer's capacity is smaller than required; nothing was written.
pub const LM_STATUS_BUFFER_TOO_SMALL: LmStatus = 5;
/// The progress callback returned non-zero.
pub const LM_STATUS_CANCELLED: LmStatus = 6;
/// An iterative stage did not converge (where the stage treats that as failure).
pub const LM_STATUS_NOT_CONVERGED: LmStatus = 7;
/// Valid but unsupported request (e.g. an options struct from a newer header, a file variant).
pub const LM_STATUS_UNSUPPORTED: LmStatus = 8;
/// An allocation sized by the input failed.
pub const LM_STATUS_OUT_OF_MEMORY: LmStatus = 9;
/// A file could not be opened, read or written.
pub const LM_STATUS_IO: LmStatus = 10;
/// A file's contents are malformed; the message names the line or element.
pub const LM_STATUS_PARSE: LmStatus = 11;
/// A texture atlas is unusable (UVs outside [0, 1], degenerate or overlapping triangles, wrong
/// count); the message names the triangle.
pub const LM_STATUS_INVALID_ATLAS: LmStatus = 12;
/// A contained panic or broken invariant: a bug in layermesh. Please report it.
pub const LM_STATUS_INTERNAL: LmStatus = 99;

/// An error on its way to the C caller: status plus message (without the function name).
#[derive(Debug)]
pub struct FfiError {
    pub status: LmStatus,
    pub message: String,
}

impl FfiError {
    pub fn new(status: LmStatus, message: impl Into<String>) -> FfiError {
        FfiError { status, message: message.into() }
    }
    pub fn null(name: &str) -> FfiError {
        FfiError::new(LM_STATUS_NULL_ARGUMENT, format!("{name} is NULL"))
    }
    pub fn invalid(message: impl Into<String>) -> FfiError {
        FfiError::new(LM_STATUS_INVALID_ARGUMENT, message)
    }
}

impl From<Error> for FfiError {
    fn from(e: Error) -> FfiError {
        let status = match &e {
            Error::EmptyMesh { .. }
            | Error::IndexOutOfRange { .. }
            | Error::RepeatedIndex { .. }
            | Error::AttributeLength { .. } => LM_STATUS_INVALID_MESH,
            Error::NonFinite { .. } | Error::InvalidArgument(_) | Error::TooLarge { .. } => {
                LM_STATUS_INVALID_ARGUMENT
            }
            Error::NotManifold(_) => LM_STATUS_NOT_MANIFOLD,
            Error::Io { .. } => LM_STATUS_IO,
            Error::Parse { .. } => LM_STATUS_PARSE,
            Error::Cancelled => LM_STATUS_CANCELLED,
            Error::OutOfMemory(_) => LM_STATUS_OUT_OF_MEMORY,
            Error::Unsupported(_) => LM_STATUS_UNSUPPORTED,
            Error::InvalidAtlas(_) => LM_STATUS_INVALID_ATLAS,
            Error::Option(o) => return super::options::c_option_error(o, &[]),
        };
        FfiError { status, message: e.to_string() }
    }
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

/// Sets the calling thread's last error to "function: message".
pub(crate) fn set_last_error(function: &str, message: &str) {
    // Interior NULs cannot appear in a C string; replace them.
    let text = format!("{function}: {message}").replace('\0', "\\0");
    let c = CString::new(text).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

pub(crate) fn clear_last_error() {
    LAST_ERROR.with(|e| {
        let mut e = e.borrow_mut();
        if !e.as_bytes().is_empty() {
            *e = CString::default();
        }
    });
}

/// The calling thread's message for its most recent failed lm_* call: UTF-8, never NULL, empty
/// after a successful call. Owned by the library; valid until the next lm_* call on this thread.
#[unsafe(no_mangle)]
pub extern "C" fn lm_last_error_message() -> *const c_char {
    LAST_ERROR.try_with(|e| e.borrow().as_ptr()).unwrap_or(c"".as_ptr())
}

/// The name of a status code ("LM_STATUS_OK", ...), or "LM_STATUS_UNKNOWN" for other values.
/// A static string; never NULL, never freed.
#[unsafe(no_mangle)]
pub extern "C" fn lm_status_name(status: LmStatus) -> *const c_char {
    let s: &'static std::ffi::CStr = match status {
        LM_STATUS_OK => c"LM_STATUS_OK",
        LM_STATUS_NULL_ARGUMENT => c"LM_STATUS_NULL_ARGUMENT",
        LM_STATUS_INVALID_ARGUMENT => c"LM_STATUS_INVALID_ARGUMENT",
        LM_STATUS_INVALID_MESH => c"LM_STATUS_INVALID_MESH",
        LM_STATUS_NOT_MANIFOLD => c"LM_STATUS_NOT_MANIFOLD",
        LM_STATUS_BUFFER_TOO_SMALL => c"LM_STATUS_BUFFER_TOO_SMALL",
        LM_STATUS_CANCELLED => c"LM_STATUS_CANCELLED",
        LM_STATUS_NOT_CONVERGED => c"LM_STATUS_NOT_CONVERGED",
        LM_STATUS_UNSUPPORTED => c"LM_STATUS_UNSUPPORTED",
        LM_STATUS_OUT_OF_MEMORY => c"LM_STATUS_OUT_OF_MEMORY",
        LM_STATUS_IO => c"LM_STATUS_IO",
        LM_STATUS_PARSE => c"LM_STATUS_PARSE",
        LM_STATUS_INVALID_ATLAS => c"LM_STATUS_INVALID_ATLAS",
        LM_STATUS_INTERNAL => c"LM_STATUS_INTERNAL",
        _ => c"LM_STATUS_UNKNOWN",
    };
    s.as_ptr()
}
