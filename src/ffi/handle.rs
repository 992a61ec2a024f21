//! Opaque handles: an `Arc<T>` behind a raw pointer. Handles are immutable, shareable across
//! threads, and a handle built from another holds an Arc clone of it, so destruction order
//! does not matter.

use std::sync::Arc;

use super::status::FfiError;

/// Hands a new handle to the caller.
pub(crate) fn into_raw<T>(value: T) -> *mut T {
    Arc::into_raw(Arc::new(value)) as *mut T
}

/// Borrows a caller's handle for the duration of a call.
///
/// # Safety
/// `ptr` must be NULL or a live handle of type `T` returned by this library.
pub(crate) unsafe fn borrow<'a, T>(ptr: *const T, name: &str) -> Result<&'a T, FfiError> {
    if ptr.is_null() {
        return Err(FfiError::null(name));
    }
    // SAFETY: per the contract, a live Arc-backed handle.
    Ok(unsafe { &*ptr })
}

/// A new strong reference to a caller's handle (for handles that keep others alive).
///
/// # Safety
/// As for [`borrow`].
#[allow(dead_code)]
pub(crate) unsafe fn share<T>(ptr: *const T, name: &str) -> Result<Arc<T>, FfiError> {
    if ptr.is_null() {
        return Err(FfiError::null(name));
    }
    // SAFETY: a live handle created by `into_raw`; bump then re-own one count.
    unsafe {
        Arc::increment_strong_count(ptr);
        Ok(Arc::from_raw(ptr))
    }
}

/// Releases a handle; NULL is a no-op.
///
/// # Safety
/// `ptr` must be NULL or a live handle not destroyed before.
pub(crate) unsafe fn destroy<T>(ptr: *mut T) {
    if !ptr.is_null() {
        // SAFETY: created by `into_raw`, destroyed once (caller contract).
        drop(unsafe { Arc::from_raw(ptr as *const T) });
    }
}
