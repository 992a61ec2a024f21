//! Size-prefixed options and report structs, so they can grow without breaking the ABI.
//!
//! Options: NULL means defaults. Otherwise `size` is read: smaller than the first published
//! version or not a multiple of 4 is rejected (LM_STATUS_INVALID_ARGUMENT); larger than ours
//! (a caller built against a newer header) is LM_STATUS_UNSUPPORTED, since ignoring fields
//! would change meaning. The caller's `size` bytes are copied over our defaults, so fields an
//! older caller does not know keep their defaults.
//!
//! Reports: a NULL report is allowed ("not wanted"); otherwise `size` must be at least 4, and
//! min(size, ours) bytes are written on success.

use super::status::{FfiError, LM_STATUS_UNSUPPORTED};
use crate::options::OptionError;

/// A core option error in the C caller's words: every field named `options->field` (the C
/// structs keep the core's field names), and, for a refused value of a field whose 0 the C
/// struct reads as "none" (`zero_means`: field, meaning), what 0 would have meant.
pub(crate) fn c_option_error(e: &OptionError, zero_means: &[(&str, &str)]) -> FfiError {
    c_option_error_named(e, zero_means, &[])
}

/// As `c_option_error`, for a C struct that names some fields otherwise than the core
/// (`c_names`: core field, C field; e.g. the fit's `excluded` is `excluded_vertices`).
pub(crate) fn c_option_error_named(
    e: &OptionError,
    zero_means: &[(&str, &str)],
    c_names: &[(&str, &str)],
) -> FfiError {
    let c_name = |f: &str| c_names.iter().find(|(core, _)| *core == f).map_or(f, |(_, c)| c).to_string();
    let mut message = e.render(&|f| format!("options->{}", c_name(f)));
    if e.value.is_some()
        && let Some((_, meaning)) = zero_means.iter().find(|(f, _)| *f == e.field)
    {
        message.push_str(&format!(", or 0 for {meaning}"));
    }
    FfiError::invalid(message)
}

/// Implemented by every options/report struct (repr(C), first field `uint32_t size`).
///
/// # Safety
/// The type must be `repr(C)` with a leading `u32` size field and no invalid bit patterns for
/// any field (integers, floats, nullable function pointers, raw pointers).
pub(crate) unsafe trait Versioned: Copy {
    /// Size of the first published version of the struct.
    const MIN_SIZE: usize;
}

/// # Safety
/// `ptr` must be NULL or point to a struct whose first `size` bytes are readable.
pub(crate) unsafe fn read_options<T: Versioned>(
    ptr: *const T,
    defaults: T,
    name: &str,
) -> Result<T, FfiError> {
    if ptr.is_null() {
        return Ok(defaults);
    }
    if !(ptr as usize).is_multiple_of(std::mem::align_of::<T>()) {
        return Err(FfiError::invalid(format!("{name} is not aligned")));
    }
    // SAFETY: the leading u32 of a caller's struct.
    let size = unsafe { (ptr as *const u32).read() } as usize;
    let ours = std::mem::size_of::<T>();
    if size < T::MIN_SIZE || !size.is_multiple_of(4) {
        return Err(FfiError::invalid(format!(
            "{name}->size is {size}; initialise it with the matching _options_default() (sizeof is {ours})"
        )));
    }
    if size > ours {
        return Err(FfiError::new(
            LM_STATUS_UNSUPPORTED,
            format!(
                "{name}->size is {size} but this layermesh knows {ours} bytes: the struct is from a newer layermesh"
            ),
        ));
    }
    let mut value = defaults;
    // SAFETY: copy the caller's `size` bytes over our defaults; T has no invalid bit patterns.
    unsafe { std::ptr::copy_nonoverlapping(ptr as *const u8, &mut value as *mut T as *mut u8, size) };
    Ok(value)
}

/// Validates a report pointer before the work; returns the caller's size (None for NULL).
///
/// # Safety
/// `ptr` must be NULL or point to a writable struct whose leading u32 is readable.
pub(crate) unsafe fn report_size<T: Versioned>(ptr: *mut T, name: &str) -> Result<Option<usize>, FfiError> {
    if ptr.is_null() {
        return Ok(None);
    }
    if !(ptr as usize).is_multiple_of(std::mem::align_of::<T>()) {
        return Err(FfiError::invalid(format!("{name} is not aligned")));
    }
    let size = unsafe { (ptr as *const u32).read() } as usize;
    if size < 4 || !size.is_multiple_of(4) {
        return Err(FfiError::invalid(format!(
            "{name}->size is {size}; set it to sizeof the struct ({})",
            std::mem::size_of::<T>()
        )));
    }
    Ok(Some(size))
}

/// Writes min(size, ours) bytes of `value`, whose own size field is set to that count.
///
/// # Safety
/// `ptr` must be writable for `size` bytes (validated by `report_size`).
pub(crate) unsafe fn write_report<T: Versioned>(ptr: *mut T, size: Option<usize>, mut value: T) {
    let Some(size) = size else { return };
    let n = size.min(std::mem::size_of::<T>());
    // SAFETY: the leading field is the u32 size.
    unsafe { (&mut value as *mut T as *mut u32).write(n as u32) };
    unsafe { std::ptr::copy_nonoverlapping(&value as *const T as *const u8, ptr as *mut u8, n) };
}
