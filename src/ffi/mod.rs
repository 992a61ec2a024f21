//! The C ABI. Thin wrappers only: validate, convert, call the core, copy out. Every exported
//! function runs inside `guard::entry`, so no panic crosses the boundary.
//!
//! Rust names of C-visible items are the C names (`lm_*`, `Lm*`, `LM_*`).

#![deny(unsafe_op_in_unsafe_fn)]

pub mod args;
pub mod displacement;
pub mod fit;
pub mod guard;
pub mod handle;
pub mod hull;
pub mod mesh;
pub mod metro;
pub mod options;
pub mod param;
pub mod pipeline;
pub mod simplify;
pub mod skin;
pub mod status;
#[cfg(test)]
mod test_support;
pub mod version;

pub use hull::*;
pub use mesh::*;
pub use metro::*;
pub use param::*;
pub use pipeline::*;
pub use simplify::*;
pub use skin::*;
pub use status::*;
pub use version::*;

use std::ffi::{c_int, c_void};

/// Progress callback: `fraction` is in [0, 1], monotone (non-decreasing), and the last call on
/// success is exactly 1.0. It is called at every 1 % of the work and also whenever 50 ms have
/// passed since the previous call (at the operation's next checkpoint), so that a long
/// operation reports, and a cancel lands, quickly whatever its size (lm_metro: within a few ms
/// at LM_METRO_MAX_SAMPLES). **Return non-zero to cancel** (the operation then returns LM_STATUS_CANCELLED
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

#[cfg(test)]
mod tests {
    /// Every name the committed header declares is in the C ABI's namespace: macros `LM_*`,
    /// types `Lm*`, functions `lm_*`. Catches core items leaking through cbindgen (extend the
    /// [export] exclude list in cbindgen.toml; tests/header.rs keeps the header current).
    #[test]
    fn header_declares_only_prefixed_names() {
        let header = include_str!("../../include/layermesh.h");
        let ident = |s: &str| {
            s.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).next().unwrap_or("").to_string()
        };
        let mut bad = Vec::new();
        for line in header.lines() {
            let line = line.trim_start();
            if let Some(rest) = line.strip_prefix("#define ") {
                let name = ident(rest);
                if !(name.starts_with("LM_") || name == "LAYERMESH_H") {
                    bad.push(name);
                }
            } else if let Some(rest) = line.strip_prefix("typedef struct ") {
                bad.extend(Some(ident(rest)).filter(|n| !n.starts_with("Lm")));
            } else if let Some(rest) = line.strip_prefix("} ") {
                bad.extend(Some(ident(rest)).filter(|n| !n.is_empty() && !n.starts_with("Lm")));
            } else if line.starts_with("typedef ") {
                // `typedef int32_t LmStatus;` or a function pointer `typedef int (*LmProgressFn)(...)`.
                let name = match line.split_once("(*") {
                    Some((_, rest)) => ident(rest),
                    None => ident(line.trim_end_matches(';').rsplit([' ', '*']).next().unwrap_or("")),
                };
                if !name.starts_with("Lm") {
                    bad.push(name);
                }
            } else if !line.starts_with(['*', '/', '#']) && line.contains('(') && line.ends_with([';', ',']) {
                // A function declaration's first line: the identifier before the '('.
                let before = &line[..line.find('(').unwrap_or(0)];
                let name = ident(before.rsplit([' ', '*']).next().unwrap_or(""));
                if !name.is_empty() && !name.starts_with("lm_") && !line.starts_with("typedef") {
                    bad.push(name);
                }
            }
        }
        assert!(bad.is_empty(), "include/layermesh.h declares names outside LM_/Lm/lm_: {bad:?}");
    }
}
