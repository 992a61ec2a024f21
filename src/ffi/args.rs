//! Validated readers for what arrives from C: pointers, counts, strides, paths; and writers for
//! outputs. Every reader returns core types or an `FfiError` naming the parameter.

use std::ffi::{CStr, c_char};
use std::path::PathBuf;

use glam::{Vec2, Vec3};

use super::status::{FfiError, LM_STATUS_BUFFER_TOO_SMALL, LM_STATUS_OUT_OF_MEMORY};

/// Largest element count accepted anywhere (indices are u32).
const MAX_COUNT: usize = u32::MAX as usize;

fn check_count(count: usize, name: &str) -> Result<(), FfiError> {
    if count > MAX_COUNT {
        return Err(FfiError::invalid(format!("{name} count {count} exceeds the limit {MAX_COUNT}")));
    }
    Ok(())
}

/// An empty vector with room for `count` elements, or LM_STATUS_OUT_OF_MEMORY.
pub(crate) fn alloc<T>(count: usize, name: &str) -> Result<Vec<T>, FfiError> {
    let mut v = Vec::new();
    v.try_reserve_exact(count).map_err(|_| {
        FfiError::new(LM_STATUS_OUT_OF_MEMORY, format!("cannot allocate {count} elements for {name}"))
    })?;
    Ok(v)
}

/// Reads `count` records of `N` floats placed `stride_bytes` apart (0 = packed).
///
/// # Safety
/// When `count > 0`, `ptr` must point to `count` records of the given stride.
unsafe fn read_f32n<const N: usize>(
    ptr: *const f32,
    count: usize,
    stride_bytes: usize,
    name: &str,
) -> Result<Vec<[f32; N]>, FfiError> {
    check_count(count, name)?;
    let elem = N * 4;
    let stride = if stride_bytes == 0 { elem } else { stride_bytes };
    if stride < elem || stride % 4 != 0 {
        return Err(FfiError::invalid(format!(
            "{name} stride_bytes {stride_bytes} is invalid: must be 0 (packed) or a multiple of 4 that is at least {elem}"
        )));
    }
    if count == 0 {
        return Ok(Vec::new());
    }
    if ptr.is_null() {
        return Err(FfiError::null(name));
    }
    if !(ptr as usize).is_multiple_of(std::mem::align_of::<f32>()) {
        return Err(FfiError::invalid(format!("{name} is not 4-byte aligned")));
    }
    let span = (count - 1).checked_mul(stride).and_then(|s| s.checked_add(elem));
    if span.is_none_or(|s| s > isize::MAX as usize) {
        return Err(FfiError::invalid(format!(
            "{name}: {count} records of stride {stride} overflow the address space"
        )));
    }
    let mut out = alloc(count, name)?;
    let base = ptr as *const u8;
    for i in 0..count {
        // SAFETY: within the caller's array (checked span), 4-byte aligned.
        let rec = unsafe { base.add(i * stride) as *const f32 };
        let mut v = [0f32; N];
        for (c, x) in v.iter_mut().enumerate() {
            *x = unsafe { rec.add(c).read() };
        }
        out.push(v);
    }
    Ok(out)
}

/// # Safety
/// See `read_f32n`.
pub(crate) unsafe fn read_vec3s(
    ptr: *const f32,
    count: usize,
    stride_bytes: usize,
    name: &str,
) -> Result<Vec<Vec3>, FfiError> {
    Ok(unsafe { read_f32n::<3>(ptr, count, stride_bytes, name)? }.into_iter().map(Vec3::from_array).collect())
}

/// # Safety
/// See `read_f32n`.
pub(crate) unsafe fn read_vec2s(
    ptr: *const f32,
    count: usize,
    stride_bytes: usize,
    name: &str,
) -> Result<Vec<Vec2>, FfiError> {
    Ok(unsafe { read_f32n::<2>(ptr, count, stride_bytes, name)? }.into_iter().map(Vec2::from_array).collect())
}

/// Reads `count` index triples.
///
/// # Safety
/// When `count > 0`, `ptr` must point to `3 * count` uint32 values.
pub(crate) unsafe fn read_triangles(
    ptr: *const u32,
    count: usize,
    name: &str,
) -> Result<Vec<[u32; 3]>, FfiError> {
    check_count(count, name)?;
    if count == 0 {
        return Ok(Vec::new());
    }
    if ptr.is_null() {
        return Err(FfiError::null(name));
    }
    if !(ptr as usize).is_multiple_of(std::mem::align_of::<u32>()) {
        return Err(FfiError::invalid(format!("{name} is not 4-byte aligned")));
    }
    let mut out = alloc(count, name)?;
    // SAFETY: caller's array of 3 * count u32 (count <= u32::MAX, so no overflow on 64-bit).
    let flat = unsafe { std::slice::from_raw_parts(ptr, count * 3) };
    out.extend(flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
    Ok(out)
}

/// Reads a NUL-terminated UTF-8 path.
///
/// # Safety
/// `ptr` must be NULL or a NUL-terminated string.
pub(crate) unsafe fn read_path(ptr: *const c_char, name: &str) -> Result<PathBuf, FfiError> {
    if ptr.is_null() {
        return Err(FfiError::null(name));
    }
    let s = unsafe { CStr::from_ptr(ptr) }
        .to_str()
        .map_err(|_| FfiError::invalid(format!("{name} is not valid UTF-8")))?;
    if s.is_empty() {
        return Err(FfiError::invalid(format!("{name} is empty")));
    }
    Ok(PathBuf::from(s))
}

/// Fails if a required output pointer is NULL (checked before doing any work).
pub(crate) fn require_out<T>(ptr: *mut T, name: &str) -> Result<(), FfiError> {
    if ptr.is_null() { Err(FfiError::null(name)) } else { Ok(()) }
}

/// Fails unless an output buffer of `capacity` elements can hold `needed`.
pub(crate) fn require_capacity(
    capacity: usize,
    needed: usize,
    name: &str,
    unit: &str,
) -> Result<(), FfiError> {
    if capacity < needed {
        return Err(FfiError::new(
            LM_STATUS_BUFFER_TOO_SMALL,
            format!("{name} capacity is {capacity} {unit}, {needed} needed; nothing was written"),
        ));
    }
    Ok(())
}

/// Copies `values` into the caller's buffer (capacity already checked).
///
/// # Safety
/// `out` must be valid for `values.len()` writes.
pub(crate) unsafe fn copy_out<T: Copy>(out: *mut T, values: &[T]) {
    // SAFETY: the caller's buffer holds at least values.len() elements.
    unsafe { std::ptr::copy_nonoverlapping(values.as_ptr(), out, values.len()) };
}

/// Writes a value through a non-NULL output pointer.
///
/// # Safety
/// `out` must be valid for a write of T.
pub(crate) unsafe fn write_out<T>(out: *mut T, value: T) {
    unsafe { out.write(value) };
}

/// Fails if a non-NULL output array is not aligned for its element type (writing through it
/// would be undefined behaviour).
pub(crate) fn require_aligned<T>(ptr: *mut T, name: &str) -> Result<(), FfiError> {
    if !(ptr as usize).is_multiple_of(std::mem::align_of::<T>()) {
        return Err(FfiError::invalid(format!("{name} is not {}-byte aligned", std::mem::align_of::<T>())));
    }
    Ok(())
}

/// An optional positive value coded as 0: None, Some(finite > 0), or an error naming `name`;
/// `zero_means` says what 0 stands for in the message ("none", "the default").
pub(crate) fn optional_positive(value: f64, name: &str, zero_means: &str) -> Result<Option<f64>, FfiError> {
    if value == 0.0 {
        Ok(None)
    } else if value.is_finite() && value > 0.0 {
        Ok(Some(value))
    } else {
        Err(FfiError::invalid(format!(
            "options->{name} is {value}: must be finite and > 0, or 0 for {zero_means}"
        )))
    }
}

/// Reads a caller's u32 array of `count * width` values named `name` (count named `count_name`).
///
/// # Safety
/// When `count > 0`, `ptr` must point to `count * width` readable u32 values.
pub(crate) unsafe fn read_u32s(
    ptr: *const u32,
    count: usize,
    width: usize,
    name: &str,
    count_name: &str,
) -> Result<Vec<u32>, FfiError> {
    if count > u32::MAX as usize {
        return Err(FfiError::invalid(format!("{count_name} {count} exceeds the limit {}", u32::MAX)));
    }
    if count == 0 {
        return Ok(Vec::new());
    }
    if ptr.is_null() {
        return Err(FfiError::null(&format!("{name} (with {count_name} {count})")));
    }
    require_aligned(ptr as *mut u32, name)?;
    let n = count * width; // count <= u32::MAX and width <= 2: no overflow on 64-bit
    let mut out = alloc(n, name)?;
    // SAFETY: the caller's array of n u32 (contract above), aligned (checked).
    out.extend_from_slice(unsafe { std::slice::from_raw_parts(ptr, n) });
    Ok(out)
}
