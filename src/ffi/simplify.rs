//! lm_simplify_injective: control-mesh generation by injective edge collapse (paper section 2.5)
//! through the C ABI. Gives the control mesh, the normal-volume parameterisation of the input's
//! vertices over it (injective by construction) and a report.

use std::ffi::c_void;

use super::args::{alloc, read_u32s, require_aligned, require_out, write_out, zero_is_none};
use super::guard::entry;
use super::handle;
use super::mesh::LmMesh;
use super::metro::{LmDistanceStats, check_threads};
use super::options::{Versioned, c_option_error, read_options, report_size, write_report};
use super::param::LmParam;
use super::status::{FfiError, LmStatus};
use super::{CProgress, LmProgressFn};
use crate::metro::MetroOptions;
use crate::progress::Progress;
use crate::simplify::{SimplifyOptions, SimplifyReport, StopReason};

/// LmSimplifyOptions.flags: plain quadric-error simplification through the same code, without
/// the injectivity constraint (for comparison). The parameterisation and the report's check are
/// still computed, so its violations are measured, not prevented.
pub const LM_SIMPLIFY_UNCONSTRAINED: u32 = 1;
/// LmSimplifyOptions.flags: keep every boundary vertex of an open mesh where it is.
pub const LM_SIMPLIFY_PRESERVE_BOUNDARY: u32 = 2;
/// LmSimplifyOptions.flags: skip the Metro error of the result (the report's metro_* fields are
/// then 0 and metro_computed is 0).
pub const LM_SIMPLIFY_NO_METRO: u32 = 4;
const SIMPLIFY_KNOWN_FLAGS: u32 =
    LM_SIMPLIFY_UNCONSTRAINED | LM_SIMPLIFY_PRESERVE_BOUNDARY | LM_SIMPLIFY_NO_METRO;

/// LmSimplifyReport.stop_reason: the target triangle count was reached.
pub const LM_SIMPLIFY_STOP_TARGET_REACHED: u32 = 0;
/// LmSimplifyReport.stop_reason: every remaining collapse would exceed the error limit.
pub const LM_SIMPLIFY_STOP_MAX_ERROR: u32 = 1;
/// LmSimplifyReport.stop_reason: every remaining collapse is rejected by a constraint (the
/// rejected_* counts say which); the result is the smallest mesh reached.
pub const LM_SIMPLIFY_STOP_BLOCKED: u32 = 2;

/// Options for lm_simplify_injective. Initialise with lm_simplify_options_default(), then set
/// at least one stopping criterion: target_triangles, max_error or max_error_relative.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct LmSimplifyOptions {
    /// sizeof(LmSimplifyOptions); set by lm_simplify_options_default().
    pub size: u32,
    /// LM_SIMPLIFY_* bits; default 0 (injective, boundary free to move, Metro computed).
    /// Unknown bits are rejected.
    pub flags: u32,
    /// Stop once the mesh has at most this many triangles; 0 (default) = no target.
    pub target_triangles: u64,
    /// Never apply a collapse whose quadric error (a distance, in mesh units: the square root
    /// of the summed squared plane distances) exceeds this; finite and > 0, or 0 (default) =
    /// no limit.
    pub max_error: f64,
    /// The same limit as a fraction of the input's bounding-box diagonal (with max_error too,
    /// the smaller limit wins); finite and > 0, or 0 (default) = no limit.
    pub max_error_relative: f64,
    /// Largest change of a control triangle's normal in one collapse, in degrees (flip guard);
    /// default 90.
    pub max_normal_deviation_degrees: f64,
    /// Smallest allowed control-triangle quality 4 sqrt(3) area / (sum of squared edges), in
    /// [0, 1) (1 = equilateral), unless a collapse improves the worst quality around it;
    /// default 0.02.
    pub min_triangle_quality: f64,
    /// Envelope of the parameterisation: the largest |d| searched, in mesh units; finite and
    /// > 0, or 0 (default) for the input's bounding-box diagonal.
    pub max_abs_d: f64,
    /// Slack on the barycentric bounds of the normal-volumes (as LmParamOptions); in
    /// [0, 0.5), default 1e-9.
    pub barycentric_tolerance: f64,
    /// Samples of the consistent fold test in the report's final check; default 100000; **0
    /// skips the fold test**. At most LM_PARAM_MAX_FOLD_SAMPLES.
    pub fold_samples: u64,
    /// Face samples per direction of the report's Metro error; 0 (default) = 10 x the larger
    /// triangle count (Metro's default, at most LM_METRO_DEFAULT_SAMPLE_CAP; vertices and
    /// edges are sampled too, as lm_metro's defaults). At most LM_METRO_MAX_SAMPLES. Ignored with LM_SIMPLIFY_NO_METRO.
    pub metro_face_samples: u64,
    /// Vertices of the input that must survive unmoved: `locked_vertex_count` indices, each
    /// < lm_mesh_vertex_count(mesh); duplicates are allowed. Borrowed for the call, not
    /// modified. May be NULL when the count is 0.
    pub locked_vertices: *const u32,
    pub locked_vertex_count: usize,
    /// Edges of the input that must survive (neither collapsed nor moved): `locked_edge_count`
    /// pairs, i.e. 2 * locked_edge_count indices (a0, b0, a1, b1, ...), each pair an edge of
    /// some input triangle, in either order. Borrowed for the call, not modified. May be NULL
    /// when the count is 0.
    pub locked_edges: *const u32,
    pub locked_edge_count: usize,
    /// Worker threads; 0 (default) = all cores. Results do not depend on it.
    pub num_threads: u32,
    /// Reserved; must be 0.
    pub reserved0: u32,
    /// The fold guard (added after the first version; older callers get the default): also
    /// refuse a collapse after which the normal-volume map of some patch triangle folds
    /// (Jacobian <= 0) for some |d| up to this factor times the largest |d| of the input
    /// vertices mapped into that triangle or a patch triangle sharing a corner with it. It makes
    /// the consistent fold test exactly one on >= 99.99 % of the control, at the price of a coarser smallest mesh on some scans. Finite and > 0
    /// (default 1), or 0 = off. LM_SIMPLIFY_UNCONSTRAINED ignores it.
    pub fold_guard: f64,
}

unsafe impl Versioned for LmSimplifyOptions {
    // The first version ended before fold_guard.
    const MIN_SIZE: usize = std::mem::offset_of!(LmSimplifyOptions, fold_guard);
}

/// Result of lm_simplify_injective. The check_* and fold_* fields are the independent
/// parameterisation check (as lm_param_check) of the input over the control mesh; `points`,
/// `mapped`, `outside` and `mapped_fraction` describe the returned parameterisation (as
/// lm_param_report). The seconds_* fields are measured times: the only fields that vary between
/// runs.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmSimplifyReport {
    /// Set to sizeof(LmSimplifyReport) before the call.
    pub size: u32,
    /// LM_SIMPLIFY_STOP_*: why the simplification stopped.
    pub stop_reason: u32,
    /// The input's vertex and triangle counts.
    pub input_vertices: u64,
    pub input_triangles: u64,
    /// The control mesh's vertex and triangle counts (lm_mesh_vertex_count and
    /// lm_mesh_triangle_count of *out_control).
    pub vertices: u64,
    pub triangles: u64,
    /// LmSimplifyOptions.target_triangles (0 = none was given).
    pub target_triangles: u64,
    /// 1 if a target was given and reached, else 0.
    pub target_reached: u32,
    /// 1 if the metro_* fields were computed (LM_SIMPLIFY_NO_METRO not set), else 0.
    pub metro_computed: u32,
    /// Collapses taken from the queue and tested.
    pub collapses_tried: u64,
    /// Collapses applied.
    pub collapses_applied: u64,
    /// Collapses rejected, in total and by the first test that failed: topology (link
    /// condition, non-manifold result, valence, genus), flip (a control triangle would turn by
    /// more than max_normal_deviation_degrees), quality (below min_triangle_quality), lock (a
    /// locked vertex or edge, or a preserved boundary), unmappable (an input vertex would leave
    /// every normal-volume), eq10 (an input triangle would fail eq 10), mapped_flip (an input
    /// triangle would land flipped against the control's interpolated normal). The last three
    /// are 0 with LM_SIMPLIFY_UNCONSTRAINED. The total includes rejected_fold (at the end of
    /// the struct).
    pub rejected_total: u64,
    pub rejected_topology: u64,
    pub rejected_flip: u64,
    pub rejected_quality: u64,
    pub rejected_lock: u64,
    pub rejected_unmappable: u64,
    pub rejected_eq10: u64,
    pub rejected_mapped_flip: u64,
    /// Input triangles that already fail the injectivity test over the input itself
    /// (degenerate triangles): left out of the constraint, and reported here.
    pub initial_violations: u64,
    /// Largest quadric error (a distance, in mesh units) of an applied collapse.
    pub max_collapse_error: f64,
    /// Metro error between the control mesh and the input (as lm_metro with the input as `a`
    /// and the control as `b`; 0 when metro_computed is 0).
    pub metro_forward: LmDistanceStats,
    pub metro_backward: LmDistanceStats,
    /// max(metro_forward.max, metro_backward.max).
    pub metro_hausdorff: f64,
    /// The input's bounding-box diagonal, for relative figures.
    pub metro_diagonal: f64,
    /// Points of the parameterisation: the input's vertex count.
    pub points: u64,
    /// Points with status LM_PARAM_STATUS_MAPPED / LM_PARAM_STATUS_OUTSIDE.
    pub mapped: u64,
    pub outside: u64,
    /// mapped / points (1 when there are no points).
    pub mapped_fraction: f64,
    /// Input triangles tested by the check.
    pub check_triangles: u64,
    /// Input triangles with LM_PARAM_EQ10, LM_PARAM_FLIPPED, LM_PARAM_UNMAPPED_VERTEX set.
    pub eq10_violations: u64,
    pub flipped: u64,
    pub triangles_with_unmapped_vertex: u64,
    /// Input triangles failing the injectivity test (any flag). 0 means injective.
    pub violations: u64,
    /// The consistent fold test (as LmParamCheckReport; all 0 when fold_samples is 0).
    pub fold_samples: u64,
    pub fold_exactly_once: u64,
    pub fold_none: u64,
    pub fold_multiple: u64,
    pub fold_crossings: u64,
    pub fold_consistent_crossings: u64,
    pub fold_exactly_once_fraction: f64,
    pub fold_none_fraction: f64,
    pub fold_multiple_fraction: f64,
    /// Largest distance between a mapped input vertex and its rebuild (eq 6) over the control
    /// mesh, in mesh units.
    pub roundtrip_max_error: f64,
    /// Seconds per phase: setup (adjacency, quadrics, initial parameterisation, queue), the
    /// collapse loop, the final check, Metro, and the whole call.
    pub seconds_setup: f64,
    pub seconds_collapse: f64,
    pub seconds_check: f64,
    pub seconds_metro: f64,
    pub seconds_total: f64,
    /// Collapses rejected by the fold guard (LmSimplifyOptions.fold_guard; 0 when it is off).
    /// Added after the first version: a caller whose size ends before it does not get it.
    pub rejected_fold: u64,
}

unsafe impl Versioned for LmSimplifyReport {
    // The first version ended before rejected_fold.
    const MIN_SIZE: usize = std::mem::offset_of!(LmSimplifyReport, rejected_fold);
}

/// Default options: injective, no stopping criterion (set one), boundary free, no locks,
/// normal deviation 90 degrees, triangle quality 0.02, envelope = the input's bbox diagonal,
/// barycentric tolerance 1e-9, 100000 fold-test samples, Metro with its default sampling, all
/// cores.
#[unsafe(no_mangle)]
pub extern "C" fn lm_simplify_options_default() -> LmSimplifyOptions {
    let d = SimplifyOptions::default();
    LmSimplifyOptions {
        size: std::mem::size_of::<LmSimplifyOptions>() as u32,
        flags: 0,
        target_triangles: 0,
        max_error: 0.0,
        max_error_relative: 0.0,
        max_normal_deviation_degrees: d.max_normal_deviation_degrees,
        min_triangle_quality: d.min_triangle_quality,
        max_abs_d: 0.0,
        barycentric_tolerance: d.barycentric_tolerance,
        fold_samples: d.fold_samples,
        metro_face_samples: 0,
        locked_vertices: std::ptr::null(),
        locked_vertex_count: 0,
        locked_edges: std::ptr::null(),
        locked_edge_count: 0,
        num_threads: 0,
        reserved0: 0,
        fold_guard: d.fold_guard.unwrap_or(0.0),
    }
}

/// The fields of LmSimplifyOptions whose 0 means "none" (or "off"), for the error messages.
const ZERO_MEANS: &[(&str, &str)] =
    &[("max_error", "none"), ("max_error_relative", "none"), ("max_abs_d", "none"), ("fold_guard", "off")];

/// The lock arrays from C (pointers, counts and alignment checked; the core checks the indices).
///
/// # Safety
/// As for `read_u32s`, for both arrays of `o`.
unsafe fn read_locks(o: &LmSimplifyOptions) -> Result<(Vec<u32>, Vec<[u32; 2]>), FfiError> {
    let vertices = unsafe {
        read_u32s(
            o.locked_vertices,
            o.locked_vertex_count,
            1,
            "options->locked_vertices",
            "options->locked_vertex_count",
        )?
    };
    let flat = unsafe {
        read_u32s(
            o.locked_edges,
            o.locked_edge_count,
            2,
            "options->locked_edges",
            "options->locked_edge_count",
        )?
    };
    let mut edges: Vec<[u32; 2]> = alloc(o.locked_edge_count, "options->locked_edges")?;
    edges.extend(flat.chunks_exact(2).map(|c| [c[0], c[1]]));
    Ok((vertices, edges))
}

/// The core options and thread count from C, validated against `mesh` by
/// `SimplifyOptions::validate`.
///
/// # Safety
/// As for `read_options` and `read_locks`.
unsafe fn read_simplify_options(
    ptr: *const LmSimplifyOptions,
    mesh: &crate::mesh::Mesh,
) -> Result<(SimplifyOptions, usize), FfiError> {
    let o = unsafe { read_options(ptr, lm_simplify_options_default(), "options")? };
    if o.flags & !SIMPLIFY_KNOWN_FLAGS != 0 {
        return Err(FfiError::invalid(format!(
            "options->flags has unknown bits 0x{:x}",
            o.flags & !SIMPLIFY_KNOWN_FLAGS
        )));
    }
    if o.reserved0 != 0 {
        return Err(FfiError::invalid(format!("options->reserved0 ({}) must be 0", o.reserved0)));
    }
    let threads = check_threads(o.num_threads)?;
    let target_triangles = match o.target_triangles {
        0 => None,
        n => Some(usize::try_from(n).map_err(|_| {
            FfiError::invalid(format!("options->target_triangles {n} exceeds this platform's size_t"))
        })?),
    };
    let (locked_vertices, locked_edges) = unsafe { read_locks(&o)? };
    let metro = (o.flags & LM_SIMPLIFY_NO_METRO == 0).then(|| MetroOptions {
        face_samples: (o.metro_face_samples != 0).then_some(o.metro_face_samples),
        ..MetroOptions::default()
    });
    let core = SimplifyOptions {
        target_triangles,
        max_error: zero_is_none(o.max_error),
        max_error_relative: zero_is_none(o.max_error_relative),
        injective: o.flags & LM_SIMPLIFY_UNCONSTRAINED == 0,
        preserve_boundary: o.flags & LM_SIMPLIFY_PRESERVE_BOUNDARY != 0,
        locked_vertices,
        locked_edges,
        max_normal_deviation_degrees: o.max_normal_deviation_degrees,
        min_triangle_quality: o.min_triangle_quality,
        max_abs_d: zero_is_none(o.max_abs_d),
        barycentric_tolerance: o.barycentric_tolerance,
        metro,
        fold_samples: o.fold_samples,
        fold_guard: zero_is_none(o.fold_guard),
    };
    core.validate(mesh).map_err(|e| {
        if ptr.is_null() {
            // The defaults fail on one rule only: they set no stopping criterion.
            FfiError::invalid(
                "options is NULL, and the defaults set no stopping criterion: pass options with \
                 target_triangles, max_error or max_error_relative set",
            )
        } else {
            c_option_error(&e, ZERO_MEANS)
        }
    })?;
    Ok((core, threads))
}

fn c_report(r: &SimplifyReport, param: &crate::param::Param) -> LmSimplifyReport {
    let p = param.report();
    // The check's figures converted once, as lm_param_check reports them.
    let c = super::param::c_check_report(&r.check);
    let m = r.metro.as_ref();
    let zero = LmDistanceStats::default();
    LmSimplifyReport {
        size: 0,
        stop_reason: match r.stop {
            StopReason::TargetReached => LM_SIMPLIFY_STOP_TARGET_REACHED,
            StopReason::MaxError => LM_SIMPLIFY_STOP_MAX_ERROR,
            StopReason::Blocked => LM_SIMPLIFY_STOP_BLOCKED,
        },
        input_vertices: r.input_vertices as u64,
        input_triangles: r.input_triangles as u64,
        vertices: r.vertices as u64,
        triangles: r.triangles as u64,
        target_triangles: r.target_triangles.unwrap_or(0) as u64,
        target_reached: r.target_reached as u32,
        metro_computed: m.is_some() as u32,
        collapses_tried: r.collapses_tried,
        collapses_applied: r.collapses_applied,
        rejected_total: r.rejected.total(),
        rejected_topology: r.rejected.topology,
        rejected_flip: r.rejected.flip,
        rejected_quality: r.rejected.quality,
        rejected_lock: r.rejected.lock,
        rejected_unmappable: r.rejected.unmappable,
        rejected_eq10: r.rejected.eq10,
        rejected_mapped_flip: r.rejected.mapped_flip,
        rejected_fold: r.rejected.fold,
        initial_violations: r.initial_violations as u64,
        max_collapse_error: r.max_collapse_error,
        metro_forward: m.map_or(zero, |m| (&m.forward).into()),
        metro_backward: m.map_or(zero, |m| (&m.backward).into()),
        metro_hausdorff: m.map_or(0.0, |m| m.hausdorff),
        metro_diagonal: m.map_or(0.0, |m| m.diagonal),
        points: p.points as u64,
        mapped: p.mapped as u64,
        outside: p.outside as u64,
        mapped_fraction: if p.points == 0 { 1.0 } else { p.mapped as f64 / p.points as f64 },
        check_triangles: c.triangles,
        eq10_violations: c.eq10_violations,
        flipped: c.flipped,
        triangles_with_unmapped_vertex: c.triangles_with_unmapped_vertex,
        violations: c.violations,
        fold_samples: c.fold_samples,
        fold_exactly_once: c.fold_exactly_once,
        fold_none: c.fold_none,
        fold_multiple: c.fold_multiple,
        fold_crossings: c.fold_crossings,
        fold_consistent_crossings: c.fold_consistent_crossings,
        fold_exactly_once_fraction: c.fold_exactly_once_fraction,
        fold_none_fraction: c.fold_none_fraction,
        fold_multiple_fraction: c.fold_multiple_fraction,
        roundtrip_max_error: c.roundtrip_max_error,
        seconds_setup: r.seconds.setup,
        seconds_collapse: r.seconds.collapse,
        seconds_check: r.seconds.check,
        seconds_metro: r.seconds.metro,
        seconds_total: r.seconds.total,
    }
}

/// Simplifies `mesh` by edge collapse into a control mesh whose normal-volume mapping of
/// `mesh`'s vertices is injective by construction (paper section 2.5, eq 10), and returns that
/// mapping. Collapses are ordered by quadric error (Garland-Heckbert, optimal placement) and
/// applied only if topology (link condition, manifoldness, genus), the flip and quality limits,
/// the locks and, unless LM_SIMPLIFY_UNCONSTRAINED, the injectivity constraint allow them.
/// When the constraints block the target, the result is the smallest mesh reached and
/// stop_reason says so (LM_STATUS_OK; compare triangles with target_triangles).
///
/// - `mesh`: borrowed, not modified; may be destroyed right after the call.
/// - `options`: initialised by lm_simplify_options_default(), with a stopping criterion set
///   (NULL means the defaults, which set none, so it fails).
/// - `progress`, `user`: optional progress callback (NULL = none) and its argument; a non-zero
///   return cancels.
/// - `out_control`: required; receives the control mesh (free with lm_mesh_destroy).
/// - `out_param`: may be NULL (parameterisation not wanted); else receives the
///   parameterisation of `mesh`'s vertices over the control mesh (lm_param_point_count =
///   lm_mesh_vertex_count(mesh); free with lm_param_destroy). It is bit-identical to
///   lm_param_build of the control mesh over `mesh` with the same barycentric_tolerance and
///   max_abs_d set to the envelope used (lm_param_report's max_abs_d_limit: options->max_abs_d,
///   or `mesh`'s bounding-box diagonal, not the control's).
/// - `out_report`: may be NULL; else set its `size` first.
///
/// Outputs are written only on success; on failure or cancel *out_control, *out_param and
/// *out_report are untouched. Deterministic: bit-identical outputs for any num_threads (the
/// report's seconds_* aside).
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT (mesh, out_control, a lock array NULL with a non-zero
/// count), _INVALID_ARGUMENT (no stopping criterion, a limit negative or not finite, unknown
/// flags, a locked vertex out of range, a locked edge that is not an edge of the mesh, a
/// misaligned lock array, num_threads, reserved fields, options/report size, and the ranges
/// documented in LmSimplifyOptions), _INVALID_MESH, _NOT_MANIFOLD, _UNSUPPORTED (options from a
/// newer header), _CANCELLED, _OUT_OF_MEMORY, _INTERNAL. Thread-safe; reentrant.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_simplify_injective(
    mesh: *const LmMesh,
    options: *const LmSimplifyOptions,
    progress: LmProgressFn,
    user: *mut c_void,
    out_control: *mut *mut LmMesh,
    out_param: *mut *mut LmParam,
    out_report: *mut LmSimplifyReport,
) -> LmStatus {
    entry("lm_simplify_injective", || {
        let mesh = unsafe { handle::borrow(mesh, "mesh")? };
        require_out(out_control, "out_control")?;
        require_aligned(out_control, "out_control")?;
        require_aligned(out_param, "out_param")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        let (core, threads) = unsafe { read_simplify_options(options, &mesh.mesh)? };
        let progress = CProgress::new(progress, user);
        let (control, param, report) = crate::parallel::with_threads(threads, || {
            crate::simplify::injective(&mesh.mesh, &core, progress.as_ref().map(|p| p as &dyn Progress))
        })??;
        let c = c_report(&report, &param);
        // Outputs last, once nothing can fail.
        unsafe { write_out(out_control, handle::into_raw(LmMesh { mesh: control })) };
        if !out_param.is_null() {
            unsafe { write_out(out_param, handle::into_raw(LmParam { param })) };
        }
        unsafe { write_report(out_report, size, c) };
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ffi::status::{LM_STATUS_INVALID_ARGUMENT, LM_STATUS_NULL_ARGUMENT};
    use crate::ffi::test_support::{last, square};

    #[test]
    fn defaults_mirror_the_core() {
        let o = lm_simplify_options_default();
        let d = SimplifyOptions::default();
        assert_eq!(o.size as usize, std::mem::size_of::<LmSimplifyOptions>());
        assert_eq!(o.max_normal_deviation_degrees, d.max_normal_deviation_degrees);
        assert_eq!(o.min_triangle_quality, d.min_triangle_quality);
        assert_eq!(o.barycentric_tolerance, d.barycentric_tolerance);
        assert_eq!(o.fold_samples, d.fold_samples);
        assert!(d.injective && !d.preserve_boundary && d.metro == Some(MetroOptions::default()));
        assert!(d.target_triangles.is_none() && d.max_error.is_none() && d.max_error_relative.is_none());
        assert!(d.max_abs_d.is_none() && d.locked_vertices.is_empty() && d.locked_edges.is_empty());
    }

    #[test]
    fn options_convert_to_the_core() {
        let m = square();
        let lv = [3u32, 1];
        let le = [2u32, 0, 1, 2];
        let mut o = lm_simplify_options_default();
        o.flags = LM_SIMPLIFY_UNCONSTRAINED | LM_SIMPLIFY_PRESERVE_BOUNDARY;
        o.target_triangles = 1;
        o.max_error_relative = 0.5;
        o.metro_face_samples = 77;
        o.locked_vertices = lv.as_ptr();
        o.locked_vertex_count = 2;
        o.locked_edges = le.as_ptr();
        o.locked_edge_count = 2;
        o.num_threads = 3;
        let (c, threads) = unsafe { read_simplify_options(&o, &m) }.unwrap();
        assert_eq!(threads, 3);
        assert_eq!((c.target_triangles, c.max_error, c.max_error_relative), (Some(1), None, Some(0.5)));
        assert!(!c.injective && c.preserve_boundary);
        assert_eq!(c.locked_vertices, [3, 1]);
        assert_eq!(c.locked_edges, [[2, 0], [1, 2]]);
        assert_eq!(c.metro.unwrap().face_samples, Some(77));
        assert_eq!(c.max_abs_d, None);
        o.flags = LM_SIMPLIFY_NO_METRO;
        o.max_abs_d = 2.5;
        let (c, _) = unsafe { read_simplify_options(&o, &m) }.unwrap();
        assert!(c.injective && !c.preserve_boundary && c.metro.is_none());
        assert_eq!(c.max_abs_d, Some(2.5));
    }

    #[test]
    fn fold_guard_converts_and_older_structs_still_read() {
        let m = square();
        let mut o = lm_simplify_options_default();
        o.target_triangles = 1;
        assert_eq!(unsafe { read_simplify_options(&o, &m) }.unwrap().0.fold_guard, Some(1.0));
        o.fold_guard = 0.0;
        assert_eq!(unsafe { read_simplify_options(&o, &m) }.unwrap().0.fold_guard, None);
        o.fold_guard = 1.5;
        assert_eq!(unsafe { read_simplify_options(&o, &m) }.unwrap().0.fold_guard, Some(1.5));
        // A caller built against the first header: its struct ends before fold_guard, which
        // then keeps its default (on, 1) whatever lies beyond the caller's size.
        let mut old = o;
        old.size = std::mem::offset_of!(LmSimplifyOptions, fold_guard) as u32;
        assert_eq!(unsafe { read_simplify_options(&old, &m) }.unwrap().0.fold_guard, Some(1.0));
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            o.fold_guard = bad;
            let e = unsafe { read_simplify_options(&o, &m) }.unwrap_err();
            assert!(e.message.contains("options->fold_guard"), "{}", e.message);
        }
        // Plain QEM has no map to guard: the default guard is no error there.
        o.fold_guard = 1.0;
        o.flags = LM_SIMPLIFY_UNCONSTRAINED;
        let core = unsafe { read_simplify_options(&o, &m) }.unwrap().0;
        assert_eq!(core.fold_guard_in_use(), None);
        // The report's first version ends before rejected_fold.
        assert_eq!(
            <LmSimplifyReport as Versioned>::MIN_SIZE,
            std::mem::offset_of!(LmSimplifyReport, rejected_fold)
        );
    }

    #[test]
    fn locks_are_validated_against_the_mesh() {
        let m = square();
        let fails = |o: &LmSimplifyOptions, status, text: &str| {
            let e = unsafe { read_simplify_options(o, &m) }.unwrap_err();
            assert_eq!(e.status, status, "{}", e.message);
            assert!(e.message.contains(text), "{}", e.message);
        };
        let mut o = lm_simplify_options_default();
        o.target_triangles = 1;
        let bad_v = [0u32, 4];
        o.locked_vertices = bad_v.as_ptr();
        o.locked_vertex_count = 2;
        fails(&o, LM_STATUS_INVALID_ARGUMENT, "options->locked_vertices[1] is 4, out of range");
        o.locked_vertices = std::ptr::null();
        fails(&o, LM_STATUS_NULL_ARGUMENT, "options->locked_vertices");
        o.locked_vertex_count = 0;
        let diagonal = [1u32, 3]; // opposite corners: not an edge
        o.locked_edges = diagonal.as_ptr();
        o.locked_edge_count = 1;
        fails(&o, LM_STATUS_INVALID_ARGUMENT, "options->locked_edges[0] is (1, 3): not an edge of the mesh");
        let same = [2u32, 2];
        o.locked_edges = same.as_ptr();
        fails(&o, LM_STATUS_INVALID_ARGUMENT, "same vertex");
        let far = [0u32, 9];
        o.locked_edges = far.as_ptr();
        fails(&o, LM_STATUS_INVALID_ARGUMENT, "out of range");
        let shared = [2u32, 0]; // the shared diagonal, reversed
        o.locked_edges = shared.as_ptr();
        assert!(unsafe { read_simplify_options(&o, &m) }.is_ok());
        o.locked_edge_count = u32::MAX as usize + 1;
        fails(&o, LM_STATUS_INVALID_ARGUMENT, "options->locked_edge_count 4294967296 exceeds");
    }

    #[test]
    fn no_stopping_criterion_is_rejected() {
        let m = handle::into_raw(LmMesh { mesh: square() });
        let mut out: *mut LmMesh = std::ptr::null_mut();
        let null = std::ptr::null_mut();
        unsafe {
            let s =
                lm_simplify_injective(m, std::ptr::null(), None, null, &mut out, null.cast(), null.cast());
            assert_eq!(s, LM_STATUS_INVALID_ARGUMENT);
            assert!(last().contains("options is NULL"), "{}", last());
            let o = lm_simplify_options_default();
            let s = lm_simplify_injective(m, &o, None, null, &mut out, null.cast(), null.cast());
            assert_eq!(s, LM_STATUS_INVALID_ARGUMENT);
            assert!(last().contains("options->target_triangles is not set"), "{}", last());
            assert!(out.is_null());
            crate::ffi::lm_mesh_destroy(m);
        }
    }
}
