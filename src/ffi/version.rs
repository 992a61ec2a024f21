//! Compile-time and run-time versions.

use std::ffi::c_char;

/// Bumped on any incompatible ABI change (removed/changed signature, renumbered constant,
/// reordered or retyped struct field, changed meaning). Appending is compatible.
pub const LM_ABI_VERSION: u32 = 1;

pub const LM_VERSION_MAJOR: u32 = 0;
pub const LM_VERSION_MINOR: u32 = 1;
pub const LM_VERSION_PATCH: u32 = 0;

/// "layermesh X.Y.Z": a static string, never NULL, never freed.
#[unsafe(no_mangle)]
pub extern "C" fn lm_version() -> *const c_char {
    concat!("layermesh ", env!("CARGO_PKG_VERSION"), "\0").as_ptr() as *const c_char
}

/// The ABI version of the loaded library; compare with LM_ABI_VERSION from the header.
#[unsafe(no_mangle)]
pub extern "C" fn lm_abi_version() -> u32 {
    LM_ABI_VERSION
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn version_constants_match_the_package() {
        assert_eq!(LM_VERSION_MAJOR.to_string(), env!("CARGO_PKG_VERSION_MAJOR"));
        assert_eq!(LM_VERSION_MINOR.to_string(), env!("CARGO_PKG_VERSION_MINOR"));
        assert_eq!(LM_VERSION_PATCH.to_string(), env!("CARGO_PKG_VERSION_PATCH"));
        let v = unsafe { std::ffi::CStr::from_ptr(lm_version()) }.to_str().unwrap();
        assert_eq!(v, format!("layermesh {}", env!("CARGO_PKG_VERSION")));
        assert_eq!(lm_abi_version(), LM_ABI_VERSION);
    }
}
