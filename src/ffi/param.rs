//! LmParam: the normal-volume parameterisation (paper section 2.3, eq 5-6) through the C ABI.
//! Build it over a control mesh, copy the per-point (r, alpha, beta, d), rebuild positions,
//! check injectivity and folds, save and load `.lmp` files.

use std::ffi::{c_char, c_void};

use glam::DVec3;

use super::args::{
    alloc, copy_out, read_path, read_vec3s, require_aligned, require_capacity, require_out, write_out,
};
use super::guard::{entry, infallible};
use super::handle;
use super::mesh::LmMesh;
use super::metro::check_threads;
use super::options::{Versioned, read_options, report_size, write_report};
use super::status::{FfiError, LmStatus};
use super::{CProgress, LmProgressFn};
use crate::mesh::Mesh;
use crate::param::{CheckOptions, CheckReport, Param, ParamOptions, ParamReport, PointStatus, TriangleFlags};
use crate::progress::Progress;

/// Per-triangle flag bit (lm_param_check_triangles): eq 10 fails, i.e. the triangle's own
/// normal and the normal of its image on the control surface point apart (dot product <= 0).
pub const LM_PARAM_EQ10: u8 = 1;
/// Per-triangle flag bit: the triangle's image on the control surface is flipped against the
/// control surface's interpolated normal (an overhang eq 10 alone cannot see).
pub const LM_PARAM_FLIPPED: u8 = 2;
/// Per-triangle flag bit: a vertex of the triangle has status LM_PARAM_STATUS_OUTSIDE (the
/// other tests are then not evaluated for it).
pub const LM_PARAM_UNMAPPED_VERTEX: u8 = 4;
const _: () = assert!(
    LM_PARAM_EQ10 == TriangleFlags::EQ10
        && LM_PARAM_FLIPPED == TriangleFlags::FLIPPED
        && LM_PARAM_UNMAPPED_VERTEX == TriangleFlags::UNMAPPED_VERTEX
);

/// Per-point status (lm_param_copy): inside a normal-volume; eq 6 rebuilds the point exactly.
pub const LM_PARAM_STATUS_MAPPED: u8 = 0;
/// Per-point status: inside no normal-volume within the envelope (|d| <= max_abs_d). The point
/// gets the fallback mapping (closest point on the control surface, d along the interpolated
/// normal there), so rebuilding is still defined, but not exact.
pub const LM_PARAM_STATUS_OUTSIDE: u8 = 1;
const _: () = assert!(
    PointStatus::Mapped as u8 == LM_PARAM_STATUS_MAPPED
        && PointStatus::Outside as u8 == LM_PARAM_STATUS_OUTSIDE
);

/// Largest LmParamCheckOptions.fold_samples accepted.
pub const LM_PARAM_MAX_FOLD_SAMPLES: u64 = 4_294_967_296; // 2^32

/// A normal-volume parameterisation: the control mesh it was built on (a private copy) and, for
/// every detail point, the control triangle r and (alpha, beta, d) with
/// x = alpha (v_r + d n_r) + beta (v_s + d n_s) + (1 - alpha - beta) (v_t + d n_t) (eq 6), where
/// (v_r, v_s, v_t) are triangle r's corners in order (as lm_mesh_copy_triangles lists them) and
/// n their unit area-weighted vertex normals (lm_mesh_copy_vertex_normals).
/// Opaque; create with lm_param_build / lm_param_build_points / lm_param_load, free with
/// lm_param_destroy. Immutable and thread-safe: may be used from many threads at once.
pub struct LmParam {
    pub(crate) param: Param,
}

const _: fn() = || {
    fn send_sync<T: Send + Sync>() {}
    send_sync::<LmParam>();
};

/// Options for lm_param_build and lm_param_build_points. Initialise with
/// lm_param_options_default().
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct LmParamOptions {
    /// sizeof(LmParamOptions); set by lm_param_options_default().
    pub size: u32,
    /// Reserved; must be 0.
    pub reserved0: u32,
    /// Envelope: the largest |d| searched, in mesh units; finite and > 0, or 0 (default) for the
    /// control mesh's bounding-box diagonal. Points farther away get LM_PARAM_STATUS_OUTSIDE.
    pub max_abs_d: f64,
    /// Slack on the barycentric bounds, so that points on shared edges and vertices map and
    /// neighbouring normal-volumes leave no gaps; in [0, 0.5), default 1e-9.
    pub barycentric_tolerance: f64,
    /// Worker threads; 0 (default) = all cores. Results do not depend on it.
    pub num_threads: u32,
    /// Reserved; must be 0.
    pub reserved1: u32,
    /// Optional progress callback (NULL = none); non-zero return cancels.
    pub progress: LmProgressFn,
    /// Passed to `progress`.
    pub progress_user: *mut c_void,
}

unsafe impl Versioned for LmParamOptions {
    const MIN_SIZE: usize = std::mem::size_of::<LmParamOptions>();
}

/// Counts and |d| statistics of a parameterisation (lm_param_build, lm_param_report).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmParamReport {
    /// Set to sizeof(LmParamReport) before the call.
    pub size: u32,
    /// Written as 0.
    pub reserved0: u32,
    /// Points parameterised (the detail mesh's vertex count, or point_count).
    pub points: u64,
    /// Points with status LM_PARAM_STATUS_MAPPED.
    pub mapped: u64,
    /// Points with status LM_PARAM_STATUS_OUTSIDE.
    pub outside: u64,
    /// The envelope used (LmParamOptions.max_abs_d, or the control mesh's bbox diagonal).
    pub max_abs_d_limit: f64,
    /// Largest |d| over the mapped points (0 when none is mapped).
    pub max_abs_d: f64,
    /// Mean |d| over the mapped points (0 when none is mapped).
    pub mean_abs_d: f64,
}

unsafe impl Versioned for LmParamReport {
    const MIN_SIZE: usize = std::mem::size_of::<LmParamReport>();
}

/// Options for lm_param_check and lm_param_check_triangles. Initialise with
/// lm_param_check_options_default().
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct LmParamCheckOptions {
    /// sizeof(LmParamCheckOptions); set by lm_param_check_options_default().
    pub size: u32,
    /// Reserved; must be 0.
    pub reserved0: u32,
    /// Samples of the consistent fold test on the control surface (area-proportional,
    /// stratified); default 100000; **0 skips the fold test**. At most
    /// LM_PARAM_MAX_FOLD_SAMPLES.
    pub fold_samples: u64,
    /// Seed of the fold-test sampler; the same seed gives the same result.
    pub seed: u64,
    /// Worker threads; 0 (default) = all cores. Results do not depend on it.
    pub num_threads: u32,
    /// Reserved; must be 0.
    pub reserved1: u32,
    /// Optional progress callback (NULL = none); non-zero return cancels.
    pub progress: LmProgressFn,
    /// Passed to `progress`.
    pub progress_user: *mut c_void,
}

unsafe impl Versioned for LmParamCheckOptions {
    const MIN_SIZE: usize = std::mem::size_of::<LmParamCheckOptions>();
}

/// Result of lm_param_check: injectivity per detail triangle and the consistent fold test.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmParamCheckReport {
    /// Set to sizeof(LmParamCheckReport) before the call.
    pub size: u32,
    /// Written as 0.
    pub reserved0: u32,
    /// Detail triangles tested.
    pub triangles: u64,
    /// Triangles with LM_PARAM_EQ10 set.
    pub eq10_violations: u64,
    /// Triangles with LM_PARAM_FLIPPED set.
    pub flipped: u64,
    /// Triangles with LM_PARAM_UNMAPPED_VERTEX set.
    pub triangles_with_unmapped_vertex: u64,
    /// Triangles failing the injectivity test: any flag set. 0 means injective.
    pub violations: u64,
    /// Fold-test samples taken on the control surface (0 when skipped).
    pub fold_samples: u64,
    /// Samples whose normal line crosses the detail surface exactly once at a point that maps
    /// back to the sample: the displacement is single-valued there.
    pub fold_exactly_once: u64,
    /// Samples with no such crossing: a hole.
    pub fold_none: u64,
    /// Samples with more than one such crossing: a fold-over.
    pub fold_multiple: u64,
    /// All crossings of the detail surface by the samples' normal lines, consistent or not.
    pub fold_crossings: u64,
    /// Crossings that map back to their sample.
    pub fold_consistent_crossings: u64,
    /// fold_exactly_once / fold_samples (0 when fold_samples is 0).
    pub fold_exactly_once_fraction: f64,
    /// fold_none / fold_samples (0 when fold_samples is 0).
    pub fold_none_fraction: f64,
    /// fold_multiple / fold_samples (0 when fold_samples is 0).
    pub fold_multiple_fraction: f64,
    /// Largest distance between a mapped detail vertex and its rebuild (eq 6) over the control
    /// mesh, in mesh units.
    pub roundtrip_max_error: f64,
}

unsafe impl Versioned for LmParamCheckReport {
    const MIN_SIZE: usize = std::mem::size_of::<LmParamCheckReport>();
}

/// Default build options: envelope = the control mesh's bbox diagonal (max_abs_d 0),
/// barycentric_tolerance 1e-9, all cores, no progress.
#[unsafe(no_mangle)]
pub extern "C" fn lm_param_options_default() -> LmParamOptions {
    let d = ParamOptions::default();
    LmParamOptions {
        size: std::mem::size_of::<LmParamOptions>() as u32,
        reserved0: 0,
        max_abs_d: d.max_abs_d.unwrap_or(0.0),
        barycentric_tolerance: d.barycentric_tolerance,
        num_threads: 0,
        reserved1: 0,
        progress: None,
        progress_user: std::ptr::null_mut(),
    }
}

/// Default check options: 100000 fold-test samples, a fixed seed, all cores, no progress.
#[unsafe(no_mangle)]
pub extern "C" fn lm_param_check_options_default() -> LmParamCheckOptions {
    let d = CheckOptions::default();
    LmParamCheckOptions {
        size: std::mem::size_of::<LmParamCheckOptions>() as u32,
        reserved0: 0,
        fold_samples: d.fold_samples,
        seed: d.seed,
        num_threads: 0,
        reserved1: 0,
        progress: None,
        progress_user: std::ptr::null_mut(),
    }
}

fn check_reserved(r0: u32, r1: u32) -> Result<(), FfiError> {
    if r0 != 0 || r1 != 0 {
        return Err(FfiError::invalid(format!(
            "options->reserved0 ({r0}) and options->reserved1 ({r1}) must be 0"
        )));
    }
    Ok(())
}

/// Build options from C: core options, thread count, progress adapter.
///
/// # Safety
/// As for `read_options`.
unsafe fn read_param_options(
    ptr: *const LmParamOptions,
) -> Result<(ParamOptions, usize, Option<CProgress>), FfiError> {
    let o = unsafe { read_options(ptr, lm_param_options_default(), "options")? };
    check_reserved(o.reserved0, o.reserved1)?;
    let threads = check_threads(o.num_threads)?;
    // 0 (or -0) selects the default; anything else, NaN included, goes to the core's checks.
    let max_abs_d = if o.max_abs_d == 0.0 { None } else { Some(o.max_abs_d) };
    let core = ParamOptions { max_abs_d, barycentric_tolerance: o.barycentric_tolerance };
    Ok((core, threads, CProgress::new(o.progress, o.progress_user)))
}

/// Check options from C: core options, thread count, progress adapter.
///
/// # Safety
/// As for `read_options`.
unsafe fn read_check_options(
    ptr: *const LmParamCheckOptions,
) -> Result<(CheckOptions, usize, Option<CProgress>), FfiError> {
    let o = unsafe { read_options(ptr, lm_param_check_options_default(), "options")? };
    check_reserved(o.reserved0, o.reserved1)?;
    let threads = check_threads(o.num_threads)?;
    let core = CheckOptions { fold_samples: o.fold_samples, seed: o.seed };
    Ok((core, threads, CProgress::new(o.progress, o.progress_user)))
}

fn c_report(r: &ParamReport) -> LmParamReport {
    LmParamReport {
        size: 0,
        reserved0: 0,
        points: r.points as u64,
        mapped: r.mapped as u64,
        outside: r.outside as u64,
        max_abs_d_limit: r.max_abs_d_limit,
        max_abs_d: r.max_abs_d,
        mean_abs_d: r.mean_abs_d,
    }
}

/// The check's figures for C: the one conversion, used by lm_param_check and (its fields
/// copied into the flat C struct) lm_simplify_injective's report.
pub(crate) fn c_check_report(r: &CheckReport) -> LmParamCheckReport {
    LmParamCheckReport {
        size: 0,
        reserved0: 0,
        triangles: r.flags.len() as u64,
        eq10_violations: r.eq10_violations as u64,
        flipped: r.flipped as u64,
        triangles_with_unmapped_vertex: r.triangles_with_unmapped_vertex as u64,
        violations: r.violations as u64,
        fold_samples: r.fold.samples,
        fold_exactly_once: r.fold.exactly_once,
        fold_none: r.fold.none,
        fold_multiple: r.fold.multiple,
        fold_crossings: r.fold.crossings,
        fold_consistent_crossings: r.fold.consistent_crossings,
        fold_exactly_once_fraction: r.fold.exactly_once_fraction(),
        fold_none_fraction: r.fold.none_fraction(),
        fold_multiple_fraction: r.fold.multiple_fraction(),
        roundtrip_max_error: r.roundtrip_max_error,
    }
}

fn give(out: *mut *mut LmParam, param: Param) {
    // SAFETY: `out` checked non-NULL by the caller before the work.
    unsafe { write_out(out, handle::into_raw(LmParam { param })) };
}

/// Runs a build with the options' threads and progress, then hands out the handle and report.
///
/// # Safety
/// `out_param` checked non-NULL; `out_report` validated by `report_size` (giving `size`).
unsafe fn finish_build(
    threads: usize,
    progress: Option<CProgress>,
    out_param: *mut *mut LmParam,
    out_report: *mut LmParamReport,
    size: Option<usize>,
    build: impl FnOnce(Option<&dyn Progress>) -> crate::Result<(Param, ParamReport)> + Send,
) -> Result<(), FfiError> {
    let (param, report) =
        crate::parallel::with_threads(threads, || build(progress.as_ref().map(|p| p as &dyn Progress)))??;
    give(out_param, param);
    unsafe { write_report(out_report, size, c_report(&report)) };
    Ok(())
}

/// Parameterises the vertices of `detail` over the normal-volumes of `control` (eq 5-6).
///
/// Every vertex gets a control triangle r and (alpha, beta, d): among the normal-volumes
/// containing it within the envelope |d| <= max_abs_d, the one with the smallest |d| (ties: the
/// smaller triangle index). A vertex inside none gets status LM_PARAM_STATUS_OUTSIDE and the
/// fallback mapping; it is counted, never dropped.
///
/// - `control`, `detail`: borrowed meshes. The parameterisation keeps its own copy of
///   `control`; both meshes may be destroyed right after the call.
/// - `options`: NULL for defaults; else initialised by lm_param_options_default().
/// - `out_param`: receives a new handle on success (free with lm_param_destroy); untouched on
///   failure.
/// - `out_report`: may be NULL; else set its `size` first. Written only on success.
///
/// Deterministic: bit-identical results for any num_threads.
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (max_abs_d negative or not finite,
/// barycentric_tolerance outside [0, 0.5), num_threads, reserved fields, options/report size),
/// _UNSUPPORTED (options from a newer header), _CANCELLED, _OUT_OF_MEMORY, _INTERNAL.
/// Thread-safe; reentrant.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_param_build(
    control: *const LmMesh,
    detail: *const LmMesh,
    options: *const LmParamOptions,
    out_param: *mut *mut LmParam,
    out_report: *mut LmParamReport,
) -> LmStatus {
    entry("lm_param_build", || {
        let control = unsafe { handle::borrow(control, "control")? };
        let detail = unsafe { handle::borrow(detail, "detail")? };
        let (core, threads, progress) = unsafe { read_param_options(options)? };
        require_out(out_param, "out_param")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        unsafe {
            finish_build(threads, progress, out_param, out_report, size, |p| {
                Param::build(&control.mesh, &detail.mesh, &core, p)
            })
        }
    })
}

/// As lm_param_build, for bare points instead of a mesh's vertices.
///
/// - `points`: `point_count` float3 records, `stride_bytes` apart (0 = packed, else a multiple
///   of 4 that is >= 12); 4-byte aligned; copied. May be NULL when `point_count` is 0 (an empty
///   parameterisation).
///
/// Returns as lm_param_build; also LM_STATUS_INVALID_ARGUMENT for a bad stride, a misaligned
/// pointer, a count above 2^32-1 or a NaN/Inf coordinate ("points[7].y is not finite").
/// Thread-safe; reentrant.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_param_build_points(
    control: *const LmMesh,
    points: *const f32,
    point_count: usize,
    stride_bytes: usize,
    options: *const LmParamOptions,
    out_param: *mut *mut LmParam,
    out_report: *mut LmParamReport,
) -> LmStatus {
    entry("lm_param_build_points", || {
        let control = unsafe { handle::borrow(control, "control")? };
        let (core, threads, progress) = unsafe { read_param_options(options)? };
        require_out(out_param, "out_param")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        let p = unsafe { read_vec3s(points, point_count, stride_bytes, "points")? };
        let mut points: Vec<DVec3> = alloc(p.len(), "points")?;
        points.extend(p.iter().map(|v| v.as_dvec3()));
        drop(p);
        unsafe {
            finish_build(threads, progress, out_param, out_report, size, |pr| {
                Param::build_points(&control.mesh, &points, &core, pr)
            })
        }
    })
}

/// Releases a parameterisation. NULL is a no-op. Must not be called twice on the same handle,
/// nor while another thread uses it.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_param_destroy(param: *mut LmParam) {
    infallible((), || unsafe { handle::destroy(param) })
}

/// Number of parameterised points (0 for NULL): the capacity lm_param_copy needs. Thread-safe.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_param_point_count(param: *const LmParam) -> usize {
    infallible(0, || unsafe { param.as_ref() }.map_or(0, |p| p.param.points().len()))
}

/// Shared body of lm_param_copy and lm_param_copy_f64: validates every output, then writes.
///
/// # Safety
/// Each non-NULL pointer must be valid for `capacity` writes of its type.
#[allow(clippy::too_many_arguments)] // the C signature's arguments
unsafe fn copy_points<F: Copy>(
    param: *const LmParam,
    triangle: *mut u32,
    alpha: *mut F,
    beta: *mut F,
    d: *mut F,
    status: *mut u8,
    capacity: usize,
    convert: impl Fn(f64) -> F,
) -> Result<(), FfiError> {
    let p = unsafe { handle::borrow(param, "param")? };
    let points = p.param.points();
    require_aligned(triangle, "triangle")?;
    require_aligned(alpha, "alpha")?;
    require_aligned(beta, "beta")?;
    require_aligned(d, "d")?;
    let any = !(triangle.is_null() && alpha.is_null() && beta.is_null() && d.is_null() && status.is_null());
    if !any {
        return Ok(());
    }
    require_capacity(capacity, points.len(), "the output arrays'", "points")?;
    let put = |out: *mut F, i: usize, v: f64| {
        if !out.is_null() {
            // SAFETY: i < points.len() <= capacity; aligned (checked).
            unsafe { out.add(i).write(convert(v)) };
        }
    };
    for (i, q) in points.iter().enumerate() {
        if !triangle.is_null() {
            unsafe { triangle.add(i).write(q.triangle) };
        }
        put(alpha, i, q.alpha);
        put(beta, i, q.beta);
        put(d, i, q.d);
        if !status.is_null() {
            unsafe { status.add(i).write(q.status as u8) };
        }
    }
    Ok(())
}

/// Copies every point's parameters into caller arrays of `capacity` elements each
/// (>= lm_param_point_count): `triangle` (control triangle r), `alpha`, `beta`, `d` (rounded to
/// float; use lm_param_copy_f64 for the exact values) and `status` (LM_PARAM_STATUS_*). Each
/// pointer may be NULL to skip that array; with all five NULL nothing is done.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT (param), _INVALID_ARGUMENT (a misaligned array),
/// _BUFFER_TOO_SMALL (nothing written), _INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_param_copy(
    param: *const LmParam,
    triangle: *mut u32,
    alpha: *mut f32,
    beta: *mut f32,
    d: *mut f32,
    status: *mut u8,
    capacity: usize,
) -> LmStatus {
    entry("lm_param_copy", || unsafe {
        copy_points(param, triangle, alpha, beta, d, status, capacity, |v| v as f32)
    })
}

/// As lm_param_copy, with `alpha`, `beta` and `d` as double: the exact values the library
/// stores (and saves in .lmp files), so that eq 6 rebuilds mapped points to full precision.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_param_copy_f64(
    param: *const LmParam,
    triangle: *mut u32,
    alpha: *mut f64,
    beta: *mut f64,
    d: *mut f64,
    status: *mut u8,
    capacity: usize,
) -> LmStatus {
    entry("lm_param_copy_f64", || unsafe {
        copy_points(param, triangle, alpha, beta, d, status, capacity, |v| v)
    })
}

/// Fills `out_report` (required; set its `size` first) with the parameterisation's counts and
/// |d| statistics: the same report lm_param_build gives, also after lm_param_load.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (size), _INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_param_report(param: *const LmParam, out_report: *mut LmParamReport) -> LmStatus {
    entry("lm_param_report", || {
        let p = unsafe { handle::borrow(param, "param")? };
        require_out(out_report, "out_report")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        unsafe { write_report(out_report, size, c_report(&p.param.report())) };
        Ok(())
    })
}

/// Gives a new mesh handle holding a copy of the control mesh the parameterisation was built
/// on (e.g. after lm_param_load, to rebuild or to deform it). Free it with lm_mesh_destroy.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _OUT_OF_MEMORY, _INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_param_control(param: *const LmParam, out_mesh: *mut *mut LmMesh) -> LmStatus {
    entry("lm_param_control", || {
        let p = unsafe { handle::borrow(param, "param")? };
        require_out(out_mesh, "out_mesh")?;
        let mesh: Mesh = p.param.control().clone();
        unsafe { write_out(out_mesh, handle::into_raw(LmMesh { mesh })) };
        Ok(())
    })
}

/// Rebuilds every point from its (r, alpha, beta, d) by eq 6 over `control_like`: the control
/// mesh the parameterisation was built on (mapped points come back to within float rounding)
/// or a deformed copy with the same topology, whose vertex normals are recomputed from its
/// positions.
///
/// - `out_positions`: packed xyz, `out_capacity_floats` >= 3 * lm_param_point_count; 4-byte
///   aligned.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (`control_like` has a different
/// vertex count or triangle list, a misaligned buffer), _BUFFER_TOO_SMALL (nothing written),
/// _INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_param_rebuild(
    param: *const LmParam,
    control_like: *const LmMesh,
    out_positions: *mut f32,
    out_capacity_floats: usize,
) -> LmStatus {
    entry("lm_param_rebuild", || {
        let p = unsafe { handle::borrow(param, "param")? };
        let c = unsafe { handle::borrow(control_like, "control_like")? };
        require_out(out_positions, "out_positions")?;
        require_aligned(out_positions, "out_positions")?;
        let needed = p.param.points().len().saturating_mul(3);
        require_capacity(out_capacity_floats, needed, "out_positions", "floats")?;
        let rebuilt = crate::parallel::with_threads(0, || p.param.rebuild(&c.mesh))??;
        for (i, x) in rebuilt.iter().enumerate() {
            for (k, v) in x.to_array().into_iter().enumerate() {
                // SAFETY: 3 * i + k < needed <= capacity; aligned (checked).
                unsafe { out_positions.add(3 * i + k).write(v as f32) };
            }
        }
        Ok(())
    })
}

/// Runs the core check with the options' threads and progress.
fn run_check(
    p: &LmParam,
    detail: &LmMesh,
    core: &CheckOptions,
    threads: usize,
    progress: Option<CProgress>,
) -> Result<CheckReport, FfiError> {
    Ok(crate::parallel::with_threads(threads, || {
        p.param.check(&detail.mesh, core, progress.as_ref().map(|p| p as &dyn Progress))
    })??)
}

/// Tests the parameterisation of `detail` (the mesh whose vertices it maps, in order) for
/// injectivity and folds: per triangle eq 10, orientation against the control surface's
/// interpolated normal, and unmapped vertices (see LM_PARAM_EQ10, _FLIPPED, _UNMAPPED_VERTEX);
/// then the consistent fold test (options->fold_samples normal lines of the control surface,
/// each of which should cross the detail surface exactly once at a point mapping back to it);
/// and the round-trip error of the mapped vertices.
///
/// - `detail`: the same vertex count as the parameterisation's points (normally the mesh given
///   to lm_param_build).
/// - `options`: NULL for defaults; else initialised by lm_param_check_options_default().
/// - `out_report`: required; set its `size` first. Written only on success.
///
/// Deterministic: the same inputs and seed give bit-identical results for any num_threads.
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (detail vertex count differs,
/// fold_samples above LM_PARAM_MAX_FOLD_SAMPLES, num_threads, reserved fields, options/report
/// size), _UNSUPPORTED (options from a newer header), _CANCELLED, _INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_param_check(
    param: *const LmParam,
    detail: *const LmMesh,
    options: *const LmParamCheckOptions,
    out_report: *mut LmParamCheckReport,
) -> LmStatus {
    entry("lm_param_check", || {
        let p = unsafe { handle::borrow(param, "param")? };
        let detail = unsafe { handle::borrow(detail, "detail")? };
        let (core, threads, progress) = unsafe { read_check_options(options)? };
        require_out(out_report, "out_report")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        let r = run_check(p, detail, &core, threads, progress)?;
        unsafe { write_report(out_report, size, c_check_report(&r)) };
        Ok(())
    })
}

/// The per-triangle part of lm_param_check: writes each detail triangle's LM_PARAM_* flag bits
/// (0 = passes) into `out_flags`, `capacity` >= lm_mesh_triangle_count(detail). The fold test
/// is not run: options->fold_samples and seed are ignored; num_threads and progress are used.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (as lm_param_check),
/// _BUFFER_TOO_SMALL (nothing written), _UNSUPPORTED, _CANCELLED, _INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_param_check_triangles(
    param: *const LmParam,
    detail: *const LmMesh,
    options: *const LmParamCheckOptions,
    out_flags: *mut u8,
    capacity: usize,
) -> LmStatus {
    entry("lm_param_check_triangles", || {
        let p = unsafe { handle::borrow(param, "param")? };
        let detail = unsafe { handle::borrow(detail, "detail")? };
        let (mut core, threads, progress) = unsafe { read_check_options(options)? };
        require_out(out_flags, "out_flags")?;
        require_capacity(capacity, detail.mesh.triangle_count(), "out_flags", "triangles")?;
        core.fold_samples = 0;
        let r = run_check(p, detail, &core, threads, progress)?;
        // SAFETY: flags.len() is the detail triangle count <= capacity.
        unsafe { copy_out(out_flags, &r.flags) };
        Ok(())
    })
}

/// Saves the parameterisation with its control mesh as a self-contained `.lmp` file (binary,
/// little-endian, content hash; see src/param/io.rs). Values are stored exactly.
///
/// The file is written to a temporary file beside `path` and renamed into place, so `path`
/// never holds a partial file.
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (path empty or not UTF-8), _IO,
/// _INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_param_save(param: *const LmParam, path: *const c_char) -> LmStatus {
    entry("lm_param_save", || {
        let p = unsafe { handle::borrow(param, "param")? };
        let path = unsafe { read_path(path, "path")? };
        p.param.save(&path)?;
        Ok(())
    })
}

/// Loads a `.lmp` file written by lm_param_save; the result equals the saved parameterisation
/// (lm_param_copy_f64 gives identical arrays; lm_param_control the same control mesh).
///
/// - `out_param`: receives a new handle on success; untouched on failure.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (path empty or not UTF-8), _IO
/// (cannot open or read, e.g. a missing file), _PARSE (truncated or corrupt: bad magic or
/// version, sizes, hash, or an out-of-range value; the message says which), _OUT_OF_MEMORY,
/// _INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_param_load(path: *const c_char, out_param: *mut *mut LmParam) -> LmStatus {
    entry("lm_param_load", || {
        require_out(out_param, "out_param")?;
        let path = unsafe { read_path(path, "path")? };
        give(out_param, Param::load(&path)?);
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ffi::status::{LM_STATUS_INVALID_ARGUMENT, LM_STATUS_OK};
    use crate::ffi::test_support::last;

    fn mesh(p: &[[f32; 3]], t: &[[u32; 3]]) -> *mut LmMesh {
        handle::into_raw(LmMesh {
            mesh: Mesh::new(p.iter().map(|&v| v.into()).collect(), t.to_vec()).unwrap(),
        })
    }

    /// LM_PARAM_MAX_FOLD_SAMPLES is the core's limit: one above it is rejected by the core,
    /// whose message names the limit. (The core constant lives in a private module.)
    #[test]
    fn max_fold_samples_matches_the_core() {
        let p = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let control = mesh(&p, &[[0, 1, 2]]);
        let mut param: *mut LmParam = std::ptr::null_mut();
        unsafe {
            assert_eq!(
                lm_param_build(control, control, std::ptr::null(), &mut param, std::ptr::null_mut()),
                0
            );
            let mut o = lm_param_check_options_default();
            o.fold_samples = LM_PARAM_MAX_FOLD_SAMPLES + 1;
            let mut r = LmParamCheckReport {
                size: std::mem::size_of::<LmParamCheckReport>() as u32,
                ..Default::default()
            };
            assert_eq!(lm_param_check(param, control, &o, &mut r), LM_STATUS_INVALID_ARGUMENT);
            assert!(
                last().contains(&format!("at most {LM_PARAM_MAX_FOLD_SAMPLES} fold samples")),
                "{}",
                last()
            );
            o.fold_samples = 100;
            assert_eq!(lm_param_check(param, control, &o, &mut r), LM_STATUS_OK);
            assert_eq!((r.triangles, r.violations, r.fold_samples), (1, 0, 100));
            lm_param_destroy(param);
            crate::ffi::lm_mesh_destroy(control);
        }
    }
}
