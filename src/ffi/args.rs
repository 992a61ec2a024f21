//! Validated readers for what arrives from C: pointers, counts, strides, paths; and writers for
//! outputs. Every reader returns core types or an `FfiError` naming the parameter.

use std::ffi::{CStr, c_char};
use std::path::PathBuf;

use glam::{Vec2, Vec3};

use crate::mesh::Mesh;
use crate::mesh::screen::{Kernel, copy_screened_positions, copy_screened_triangles};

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

/// Reads `count` records of `N` floats placed `stride_bytes` apart (0 = packed) as `T`s
/// (`make`), and says whether `accept` held for every record. Each record is screened as it is
/// copied, into a vector allocated once (`alloc`, fallible) and filled without being
/// zeroed first: one pass over the caller's array.
///
/// # Safety
/// When `count > 0`, `ptr` must point to `count` records of the given stride.
unsafe fn read_f32n<const N: usize, T>(
    ptr: *const f32,
    count: usize,
    stride_bytes: usize,
    name: &str,
    make: impl Fn([f32; N]) -> T,
    accept: impl Fn(&T) -> bool,
) -> Result<(Vec<T>, bool), FfiError> {
    check_count(count, name)?;
    let elem = N * 4;
    let stride = if stride_bytes == 0 { elem } else { stride_bytes };
    if stride < elem || stride % 4 != 0 {
        return Err(FfiError::invalid(format!(
            "{name} stride_bytes {stride_bytes} is invalid: must be 0 (packed) or a multiple of 4 that is at least {elem}"
        )));
    }
    if count == 0 {
        return Ok((Vec::new(), true));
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
    let mut all = true;
    let mut take = |r: [f32; N]| {
        let v = make(r);
        all &= accept(&v);
        v
    };
    // A trusted-length iterator: `extend` writes into the reserved room without a capacity
    // check per record.
    if stride == elem {
        // SAFETY: packed records: count * N floats (the checked span), 4-byte aligned.
        let flat = unsafe { std::slice::from_raw_parts(ptr, count * N) };
        out.extend(flat.as_chunks::<N>().0.iter().map(|&r| take(r)));
    } else {
        let base = ptr as *const u8;
        out.extend((0..count).map(|i| {
            // SAFETY: record i is within the caller's array (checked span), 4-byte aligned; only
            // its N floats are read, never the bytes between records.
            let rec = unsafe { base.add(i * stride) as *const f32 };
            take(std::array::from_fn(|c| unsafe { rec.add(c).read() }))
        }));
    }
    Ok((out, all))
}

/// # Safety
/// See `read_f32n`.
pub(crate) unsafe fn read_vec3s(
    ptr: *const f32,
    count: usize,
    stride_bytes: usize,
    name: &str,
) -> Result<Vec<Vec3>, FfiError> {
    Ok(unsafe { read_f32n::<3, _>(ptr, count, stride_bytes, name, Vec3::from_array, |_| true)? }.0)
}

/// `read_vec3s` that also says whether every position passed `Mesh::accepts_position` (for
/// `Mesh::from_screened_parts`). Packed positions are copied and screened in one pass by
/// `mesh::screen` (AVX2 when the CPU has it: each vector tested in registers between its load
/// and its store; else blocks copied with `memcpy` and screened while in cache): the caller's
/// array is read from memory once. Strided positions are screened inside the copy loop.
///
/// # Safety
/// See `read_f32n`.
pub(crate) unsafe fn read_positions_screened(
    ptr: *const f32,
    count: usize,
    stride_bytes: usize,
    name: &str,
) -> Result<(Vec<Vec3>, bool), FfiError> {
    let packed = stride_bytes == 0 || stride_bytes == 12;
    if !packed || count == 0 || count > MAX_COUNT || count > isize::MAX as usize / 12 || ptr.is_null() {
        // Strided, or an argument error (reported by read_f32n, in its order).
        return unsafe {
            read_f32n::<3, _>(ptr, count, stride_bytes, name, Vec3::from_array, |&p| {
                Mesh::accepts_position(p)
            })
        };
    }
    if !(ptr as usize).is_multiple_of(std::mem::align_of::<f32>()) {
        return Err(FfiError::invalid(format!("{name} is not 4-byte aligned")));
    }
    let mut out = alloc(count, name)?;
    // Vec3 is three packed f32 (glam's scalar Vec3, repr(C), size 12, align 4).
    const _: () = assert!(std::mem::size_of::<Vec3>() == 12 && std::mem::align_of::<Vec3>() == 4);
    // SAFETY: the caller's `count` packed float3 records (count * 12 <= 12 * u32::MAX bytes,
    // within the address space on 64-bit), 4-byte aligned (checked); any bits are a valid Vec3.
    let records = unsafe { std::slice::from_raw_parts(ptr as *const Vec3, count) };
    let all = copy_screened_positions(Kernel::best(), records, &mut out);
    Ok((out, all))
}

/// # Safety
/// See `read_f32n`.
pub(crate) unsafe fn read_vec2s(
    ptr: *const f32,
    count: usize,
    stride_bytes: usize,
    name: &str,
) -> Result<Vec<Vec2>, FfiError> {
    Ok(unsafe { read_f32n::<2, _>(ptr, count, stride_bytes, name, Vec2::from_array, |_| true)? }.0)
}

/// Reads `count` index triples, and says whether every one passed
/// `Mesh::accepts_triangles(_, vertex_count)`. Copied and screened in one pass by
/// `mesh::screen`, as `read_positions_screened`. Allocated once, fallibly, and never zeroed.
///
/// # Safety
/// When `count > 0`, `ptr` must point to `3 * count` uint32 values.
pub(crate) unsafe fn read_triangles_screened(
    ptr: *const u32,
    count: usize,
    name: &str,
    vertex_count: usize,
) -> Result<(Vec<[u32; 3]>, bool), FfiError> {
    check_count(count, name)?;
    if count == 0 {
        return Ok((Vec::new(), true));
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
    let all = copy_screened_triangles(Kernel::best(), flat.as_chunks::<3>().0, vertex_count, &mut out);
    Ok((out, all))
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

/// A C field coded "0 = none" (or "0 = the default"): None for 0 (or -0), else the value,
/// NaN included, for the core options' `validate()` to check.
pub(crate) fn zero_is_none(v: f64) -> Option<f64> {
    (v != 0.0).then_some(v)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::screen::{BLOCK, STREAM_BYTES};

    /// A strip of `n` triangles over `n + 2` vertices, more than one `BLOCK` of each.
    fn strip(n: usize) -> (Vec<f32>, Vec<u32>) {
        let p = (0..n + 2).flat_map(|i| [i as f32, (i % 2) as f32, 0.0]).collect();
        let t = (0..n as u32).flat_map(|i| [i, i + 1, i + 2]).collect();
        (p, t)
    }

    fn create(p: &[f32], count: usize, stride: usize, t: &[u32]) -> Result<Mesh, FfiError> {
        let (p, p_ok) = unsafe { read_positions_screened(p.as_ptr(), count, stride, "positions")? };
        let (t, t_ok) = unsafe { read_triangles_screened(t.as_ptr(), t.len() / 3, "triangles", p.len())? };
        Ok(Mesh::from_screened_parts(p, t, p_ok && t_ok)?)
    }

    #[test]
    fn screened_readers_match_mesh_new_across_blocks() {
        let n = 2 * BLOCK + 5;
        let (p, t) = strip(n);
        let vs: Vec<Vec3> = p.chunks_exact(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect();
        let ts: Vec<[u32; 3]> = t.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        assert_eq!(create(&p, n + 2, 0, &t).unwrap(), Mesh::new(vs.clone(), ts.clone()).unwrap());
        // The same positions 16 bytes apart (the strided copy loop).
        let wide: Vec<f32> = p.chunks_exact(3).flat_map(|c| [c[0], c[1], c[2], -1.0]).collect();
        assert_eq!(
            create(&wide[..wide.len() - 1], n + 2, 16, &t).unwrap(),
            Mesh::new(vs.clone(), ts.clone()).unwrap()
        );
        // An error anywhere (every lane of the first AVX2 steps, the blocks' edges, the tail)
        // names the same element, with the same message, as Mesh::new.
        let nv = n as u32 + 2;
        let at = (0..30).chain(BLOCK - 2..BLOCK + 9).chain(n - 12..n);
        let defects = at.flat_map(|k| {
            let [a, b, c] = t[3 * k..3 * k + 3].try_into().unwrap();
            [[a, b, a], [b, b, c], [a, c, c], [nv, b, c], [a, u32::MAX, c], [a, b, nv]].map(|bad| (k, bad))
        });
        for (k, bad) in defects.collect::<Vec<_>>() {
            let mut t2 = t.clone();
            t2[3 * k..3 * k + 3].copy_from_slice(&bad);
            let mut ts2 = ts.clone();
            ts2[k] = bad;
            let e = create(&p, n + 2, 0, &t2).unwrap_err();
            let want = FfiError::from(Mesh::new(vs.clone(), ts2).unwrap_err());
            assert_eq!((e.status, e.message), (want.status, want.message));
        }
        for stride in [0, 12, 16] {
            let mut p2 = if stride == 16 { wide[..wide.len() - 1].to_vec() } else { p.clone() };
            let w = if stride == 16 { 4 } else { 3 };
            p2[w * (BLOCK + 3) + 2] = f32::NAN;
            let e = create(&p2, n + 2, stride, &t).unwrap_err();
            assert_eq!(e.message, format!("positions[{}].z is not finite (NaN or Inf)", BLOCK + 3));
        }
    }

    /// Arrays past `STREAM_BYTES`, which the SIMD kernels write with streaming stores: the
    /// copy bit for bit, and a defect near the end still named as Mesh::new names it.
    #[test]
    fn screened_readers_stream_large_arrays_exactly() {
        let n = STREAM_BYTES / 12 + 1000;
        let (p, t) = strip(n);
        assert!(4 * p.len() >= STREAM_BYTES && 4 * t.len() >= STREAM_BYTES);
        let mesh = create(&p, n + 2, 0, &t).unwrap();
        assert!(mesh.positions().iter().flat_map(|v| v.to_array()).eq(p.iter().copied()));
        assert!(mesh.triangles().iter().flatten().eq(t.iter()));
        let mut t2 = t.clone();
        t2[3 * (n - 40) + 1] = t2[3 * (n - 40)];
        let e = create(&p, n + 2, 0, &t2).unwrap_err();
        let vs: Vec<Vec3> = p.chunks_exact(3).map(|c| Vec3::new(c[0], c[1], c[2])).collect();
        let ts2: Vec<[u32; 3]> = t2.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let want = FfiError::from(Mesh::new(vs, ts2).unwrap_err());
        assert_eq!((e.status, e.message), (want.status, want.message));
        let mut p2 = p.clone();
        p2[3 * (n - 7)] = f32::INFINITY;
        let e = create(&p2, n + 2, 0, &t).unwrap_err();
        assert_eq!(e.message, format!("positions[{}].x is not finite (NaN or Inf)", n - 7));
    }
}
