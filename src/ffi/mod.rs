//! The C ABI. Thin wrappers only: validate, convert, call the core, copy out. Every exported
//! function runs inside `guard::entry`, so no panic crosses the boundary.
//!
//! Rust names of C-visible items are the C names (`lm_*`, `Lm*`, `LM_*`).

#![deny(unsafe_op_in_unsafe_fn)]

pub mod args;
pub mod guard;
pub mod handle;
pub mod mesh;
pub mod metro;
pub mod options;
pub mod status;
pub mod version;

pub use mesh::*;
pub use metro::*;
pub use status::*;
pub use version::*;

use std::ffi::{c_int, c_void};

/// Progress callback: `fraction` is in [0, 1], monotone, and the last call on success is
/// exactly 1.0. **Return non-zero to cancel** (the operation then returns LM_STATUS_CANCELLED
/// with its outputs untouched). Calls are serialized but may come from any thread; the callback
/// must not unwind (no C++ exceptions, no longjmp) and may call other lm_* functions.
pub type LmProgressFn = Option<unsafe extern "C" fn(user: *mut c_void, fraction: f32) -> c_int>;

/// Adapts a C progress callback to the core's `Progress` trait.
pub(crate) struct CProgress {
    f: unsafe extern "C" fn(*mut c_void, f32) -> c_int,
    user: *mut c_void,
}

// SAFETY: the callback and its `user` pointer are the caller's responsibility (documented in
// the header); the tracker serializes the calls.
unsafe impl Sync for CProgress {}
unsafe impl Send for CProgress {}

impl CProgress {
    pub(crate) fn new(f: LmProgressFn, user: *mut c_void) -> Option<CProgress> {
        f.map(|f| CProgress { f, user })
    }
}

impl crate::progress::Progress for CProgress {
    fn report(&self, fraction: f32) -> std::ops::ControlFlow<()> {
        // SAFETY: a callback supplied by the caller for the duration of this call.
        if unsafe { (self.f)(self.user, fraction) } != 0 {
            std::ops::ControlFlow::Break(())
        } else {
            std::ops::ControlFlow::Continue(())
        }
    }
}
