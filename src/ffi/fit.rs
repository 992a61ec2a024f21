//! lm_fit, lm_fit_mesh: shape-constrained fitting of a template (control model) to captured
//! data (paper section 2.2, eq 1-4) through the C ABI. Gives the fitted mesh (the template's
//! topology, vertex order and UVs) and a report.

use std::ffi::c_void;

use glam::Vec3;

use super::args::{alloc, read_u32s, read_vec3s, require_aligned, require_out, write_out, zero_is_none};
use super::guard::entry;
use super::handle;
use super::mesh::LmMesh;
use super::metro::{LmMetroReport, check_threads};
use super::options::{Versioned, c_option_error_named, read_options, report_size, write_report};
use super::status::{FfiError, LM_STATUS_NOT_CONVERGED, LmStatus};
use super::{CProgress, LmProgressFn};
use crate::fit::{FitData, FitOptions, FitReport, Landmark, Matching, PreAlign, Solver};
use crate::metro::MetroOptions;
use crate::progress::Progress;

/// LmFitOptions.matching: robust point matching (softassign with outlier slack and
/// deterministic annealing; the default).
pub const LM_FIT_MATCHING_RPM: u32 = 0;
/// LmFitOptions.matching: the nearest data point (the closest surface point for lm_fit_mesh),
/// rejected beyond the support.
pub const LM_FIT_MATCHING_CLOSEST_POINT: u32 = 1;
/// LmFitOptions.matching: closest point both ways (each vertex to its closest data point, and
/// each data point pulling its nearest vertex), which keeps the template's layout on the
/// surface where robust point matching folds it; the template path of lm_pipeline_run uses it.
pub const LM_FIT_MATCHING_SYMMETRIC: u32 = 2;

/// LmFitOptions.solver: a sparse linear solve of the energy with the frames' normals frozen
/// (fast; the default).
pub const LM_FIT_SOLVER_LINEAR: u32 = 0;
/// LmFitOptions.solver: explicit gradient descent (eq 4).
pub const LM_FIT_SOLVER_GRADIENT_DESCENT: u32 = 1;

/// LmFitOptions.prealign: the template as given.
pub const LM_FIT_PREALIGN_NONE: u32 = 0;
/// LmFitOptions.prealign: a similarity first (the default): least squares from the landmarks
/// when there are at least 3, otherwise matching centroids and RMS radii (translation and
/// scale, no rotation).
pub const LM_FIT_PREALIGN_SIMILARITY: u32 = 1;

/// LmFitOptions.flags: no similarity steps (by default, before every vertex update the whole
/// template moves by the similarity that best maps it onto its current matches; the steps are
/// skipped anyway when vertices are fixed).
pub const LM_FIT_NO_SIMILARITY_STEPS: u32 = 1;
/// LmFitOptions.flags: a constant shape weight (by default it is annealed with the
/// temperature: shape_weight x (sigma / final_sigma)^2).
pub const LM_FIT_NO_SHAPE_ANNEALING: u32 = 2;
/// LmFitOptions.flags: no outlier slack for template vertices (the paper's constraints
/// exactly; by default vertices over holes in the data are not forced onto far points).
pub const LM_FIT_NO_VERTEX_SLACK: u32 = 4;
/// LmFitOptions.flags: skip the Metro error of the result (the report's has_metro is then 0
/// and its metro fields 0).
pub const LM_FIT_NO_METRO: u32 = 8;
/// LmFitOptions.flags: end with the paper's fit, without the last stage that moves the
/// vertices along the data's normals until the data lie on the fitted surface (by default 10
/// point-to-plane steps; docs/fit.md).
pub const LM_FIT_NO_REFINE: u32 = 16;
const FIT_KNOWN_FLAGS: u32 = LM_FIT_NO_SIMILARITY_STEPS
    | LM_FIT_NO_SHAPE_ANNEALING
    | LM_FIT_NO_VERTEX_SLACK
    | LM_FIT_NO_METRO
    | LM_FIT_NO_REFINE;

/// Options for lm_fit and lm_fit_mesh. Initialise with lm_fit_options_default(). Every length
/// is in data units.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct LmFitOptions {
    /// sizeof(LmFitOptions); set by lm_fit_options_default().
    pub size: u32,
    /// LM_FIT_* flag bits; default 0 (similarity steps, shape annealing, vertex slack, Metro).
    /// Unknown bits are rejected.
    pub flags: u32,
    /// LM_FIT_MATCHING_*; default LM_FIT_MATCHING_RPM. Robust point matching needs at least
    /// as many data points as template vertices.
    pub matching: u32,
    /// LM_FIT_SOLVER_*; default LM_FIT_SOLVER_LINEAR.
    pub solver: u32,
    /// LM_FIT_PREALIGN_*; default LM_FIT_PREALIGN_SIMILARITY.
    pub prealign: u32,
    /// Assignment/update iterations at each annealing level before the last; default 6.
    pub iterations_per_level: u32,
    /// Iteration cap at the last level, at least 1; default 40. The fit converges when an
    /// iteration moves the vertices by at most tolerance x the data's bounding-box diagonal
    /// (RMS over the vertices).
    pub final_iterations: u32,
    /// Row/column normalisation passes per assignment (robust point matching); default 3.
    pub sinkhorn_iterations: u32,
    /// Gradient descent: steps per assignment; default 10 (0 counts as 1).
    pub gradient_steps: u32,
    /// Worker threads; 0 (default) = all cores. Results do not depend on it.
    pub num_threads: u32,
    /// Weight of the internal (shape) energy S (eq 2) at the last level; finite and >= 0;
    /// default 1 (the paper's E = P + S).
    pub shape_weight: f64,
    /// Weight of the data energy P (eq 3); finite and >= 0; default 1.
    pub data_weight: f64,
    /// Weight of each landmark spring, relative to one vertex's data weight; finite and >= 0;
    /// default 10.
    pub landmark_weight: f64,
    /// Annealing start, a Gaussian width; finite and > 0, or 0 (default) for 0.1 x the data's
    /// bounding-box diagonal.
    pub initial_sigma: f64,
    /// Annealing end; finite and > 0, or 0 (default) for 0.1 x the template's mean edge length
    /// after pre-alignment or the data's point spacing (median nearest-neighbour distance),
    /// whichever is larger.
    pub final_sigma: f64,
    /// sigma is multiplied by this at each level; in (0, 1); default 0.7.
    pub anneal_rate: f64,
    /// Convergence tolerance, relative to the data's diagonal (see final_iterations); finite
    /// and >= 0; default 1e-4.
    pub tolerance: f64,
    /// Gaussian truncation and outlier slack, in sigmas; finite and > 0; default 3.
    pub support: f64,
    /// With data normals (point_normals, or lm_fit_mesh): pairs whose unit normals' dot
    /// product is below this are not matched; in [-1, 1], -1 disables the test; default 0.
    pub normal_agreement: f64,
    /// Gradient descent: step length, in (0, 1] (1 = to the targets' mean); default 0.5.
    pub gradient_step: f64,
    /// Face samples per direction of the report's Metro error; default 50000; 0 = Metro's
    /// default (10 x the larger triangle count, at most LM_METRO_DEFAULT_SAMPLE_CAP). At most
    /// LM_METRO_MAX_SAMPLES. The vertices
    /// are sampled too. Ignored with LM_FIT_NO_METRO.
    pub metro_face_samples: u64,
    /// Edge samples per direction of the report's Metro error; default 50000; 0 = as many as
    /// face samples. At most LM_METRO_MAX_SAMPLES. Ignored with LM_FIT_NO_METRO.
    pub metro_edge_samples: u64,
    /// Landmarks (user correspondences): template vertex landmark_vertices[k] (< the
    /// template's vertex count) should land on data position (landmark_points[3k],
    /// [3k + 1], [3k + 2]), finite. With at least 3 (not collinear) landmarks the
    /// pre-alignment is fitted to them. Borrowed for the call, not modified. Both may be NULL
    /// when landmark_count is 0.
    pub landmark_vertices: *const u32,
    pub landmark_points: *const f32,
    pub landmark_count: usize,
    /// Template vertices not attracted by the data ("free" regions: mouth, eye sockets); the
    /// shape term still carries them. Indices < the template's vertex count; duplicates are
    /// allowed. May be NULL when excluded_count is 0.
    pub excluded_vertices: *const u32,
    pub excluded_count: usize,
    /// Template vertices that keep their (pre-aligned) positions: with LM_FIT_PREALIGN_NONE
    /// they are bit-identical to the template's in the result. Indices < the template's
    /// vertex count; duplicates are allowed. May be NULL when fixed_count is 0.
    pub fixed_vertices: *const u32,
    pub fixed_count: usize,
    /// lm_fit only: one normal per data point (x, y, z; zero normals are ignored, the others
    /// normalised), records point_normal_stride_bytes apart (0 = packed), used to keep front
    /// and back apart; NULL (default) = no normals. Must be NULL for lm_fit_mesh, which uses
    /// the data mesh's vertex normals.
    pub point_normals: *const f32,
    pub point_normal_stride_bytes: usize,
}

unsafe impl Versioned for LmFitOptions {
    const MIN_SIZE: usize = std::mem::size_of::<LmFitOptions>();
}

/// A similarity transform x -> scale * R x + translation, R the rotation by the unit
/// quaternion `rotation` = (x, y, z, w).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmSimilarity {
    pub scale: f64,
    /// Unit quaternion (x, y, z, w); the identity is (0, 0, 0, 1).
    pub rotation: [f64; 4],
    pub translation: [f64; 3],
}

/// How far the fitted mesh's local shape coordinates (alpha, beta, h of every face-frame term
/// of the internal energy S) moved from the template's, in the coordinates' own units
/// (edge-length relative, so 0.01 is 1 %).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmFitDrift {
    /// sqrt(mean(d_alpha^2 + d_beta^2 + d_h^2)).
    pub rms: f64,
    pub alpha_rms: f64,
    pub beta_rms: f64,
    pub h_rms: f64,
    /// The median and the largest |(d_alpha, d_beta, d_h)| of one term (a few near-degenerate
    /// frames, whose affine coordinates are ill-conditioned, can dominate the RMS).
    pub median: f64,
    pub max: f64,
}

/// Result of lm_fit and lm_fit_mesh (written on LM_STATUS_OK and on LM_STATUS_NOT_CONVERGED).
/// The seconds_* fields are measured times: the only fields that vary between runs.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmFitReport {
    /// Set to sizeof(LmFitReport) before the call.
    pub size: u32,
    /// 1 if the last level ended with an RMS vertex move within the tolerance, else 0 (then
    /// the call returned LM_STATUS_NOT_CONVERGED and the fitted mesh is the last iterate).
    pub converged: u32,
    /// Assignment/update iterations in all levels.
    pub iterations: u32,
    /// Annealing levels run.
    pub levels: u32,
    /// 1 if `metro` was computed (LM_FIT_NO_METRO not set), else 0.
    pub has_metro: u32,
    pub reserved0: u32,
    /// RMS vertex move of the last iteration, in data units.
    pub last_move: f64,
    /// The data's bounding-box diagonal (the unit of `tolerance`).
    pub diagonal: f64,
    /// The annealing schedule's first and last sigma (the defaults resolved).
    pub initial_sigma: f64,
    pub final_sigma: f64,
    /// The pre-alignment applied to the template (the identity with LM_FIT_PREALIGN_NONE).
    pub prealign: LmSimilarity,
    /// The pre-alignment and all similarity steps together.
    pub similarity: LmSimilarity,
    /// At the result: the data energy P (eq 3) with the last assignment, the shape energy S
    /// (eq 2) and the landmark term.
    pub data_energy: f64,
    pub shape_energy: f64,
    pub landmark_energy: f64,
    /// RMS distance of the landmark vertices from their targets (0 without landmarks).
    pub landmark_rms: f64,
    /// Template vertices with a data match in the last assignment.
    pub matched_vertices: u64,
    /// Data points used at the last level (after subsampling).
    pub points_used: u64,
    /// Matched pairs at the last level (robust point matching; 0 for closest points).
    pub pairs: u64,
    /// Change of the local shape coordinates from the template's.
    pub drift: LmFitDrift,
    /// Metro between the fitted mesh (`a`) and the data (`b`), when has_metro is 1 (else all
    /// 0 but `size`). For point data, forward distances go from the fitted surface's samples
    /// to the nearest data point and backward ones from every data point to the fitted
    /// surface. metro.size is sizeof(LmMetroReport).
    pub metro: LmMetroReport,
    /// Frame corners of the shape parameterisation that fell back to the face's own vertices
    /// (boundaries, valence 3), and degenerate frames.
    pub fallback_corners: u64,
    pub degenerate_frames: u64,
    /// Conjugate-gradient iterations of the linear solver, in total.
    pub cg_iterations: u64,
    /// Seconds: the whole call, matching, solving, Metro.
    pub seconds: f64,
    pub seconds_matching: f64,
    pub seconds_solving: f64,
    pub seconds_metro: f64,
}

unsafe impl Versioned for LmFitReport {
    const MIN_SIZE: usize = std::mem::size_of::<LmFitReport>();
}

/// The default Metro sample counts of the fit report.
fn default_metro() -> MetroOptions {
    FitOptions::default().metro.unwrap_or_default()
}

/// Default options (those of the Rust API): robust point matching, linear solver, similarity
/// pre-alignment and steps, shape weight 1 annealed, data weight 1, landmark weight 10, sigmas
/// from the data, anneal rate 0.7, 6 iterations per level, at most 40 at the last, tolerance
/// 1e-4, support 3, vertex slack, 3 Sinkhorn passes, normal agreement 0, gradient descent 10
/// steps of 0.5, Metro with 50000 face and 50000 edge samples, no landmarks, excluded or fixed
/// vertices, no point normals, all cores.
#[unsafe(no_mangle)]
pub extern "C" fn lm_fit_options_default() -> LmFitOptions {
    let d = FitOptions::default();
    let m = default_metro();
    let flag = |off: bool, bit: u32| if off { bit } else { 0 };
    LmFitOptions {
        size: std::mem::size_of::<LmFitOptions>() as u32,
        flags: flag(!d.similarity_steps, LM_FIT_NO_SIMILARITY_STEPS)
            | flag(!d.anneal_shape_weight, LM_FIT_NO_SHAPE_ANNEALING)
            | flag(!d.vertex_slack, LM_FIT_NO_VERTEX_SLACK)
            | flag(d.metro.is_none(), LM_FIT_NO_METRO)
            | flag(d.refine_iterations == 0, LM_FIT_NO_REFINE),
        matching: match d.matching {
            Matching::Rpm => LM_FIT_MATCHING_RPM,
            Matching::ClosestPoint => LM_FIT_MATCHING_CLOSEST_POINT,
            Matching::Symmetric => LM_FIT_MATCHING_SYMMETRIC,
        },
        solver: match d.solver {
            Solver::Linear => LM_FIT_SOLVER_LINEAR,
            Solver::GradientDescent => LM_FIT_SOLVER_GRADIENT_DESCENT,
        },
        prealign: match d.prealign {
            PreAlign::None => LM_FIT_PREALIGN_NONE,
            PreAlign::Similarity => LM_FIT_PREALIGN_SIMILARITY,
        },
        iterations_per_level: d.iterations_per_level,
        final_iterations: d.final_iterations,
        sinkhorn_iterations: d.sinkhorn_iterations,
        gradient_steps: d.gradient_steps,
        num_threads: 0,
        shape_weight: d.shape_weight,
        data_weight: d.data_weight,
        landmark_weight: d.landmark_weight,
        initial_sigma: d.initial_sigma.unwrap_or(0.0),
        final_sigma: d.final_sigma.unwrap_or(0.0),
        anneal_rate: d.anneal_rate,
        tolerance: d.tolerance,
        support: d.support,
        normal_agreement: d.normal_agreement,
        gradient_step: d.gradient_step,
        metro_face_samples: m.face_samples.unwrap_or(0),
        metro_edge_samples: m.edge_samples.unwrap_or(0),
        landmark_vertices: std::ptr::null(),
        landmark_points: std::ptr::null(),
        landmark_count: 0,
        excluded_vertices: std::ptr::null(),
        excluded_count: 0,
        fixed_vertices: std::ptr::null(),
        fixed_count: 0,
        point_normals: std::ptr::null(),
        point_normal_stride_bytes: 0,
    }
}

/// The landmarks from C (pointers and finiteness checked; the core checks the vertices).
///
/// # Safety
/// When `o.landmark_count > 0`, `o.landmark_vertices` must point to that many u32 and
/// `o.landmark_points` to three times as many floats.
unsafe fn read_landmarks(o: &LmFitOptions) -> Result<Vec<Landmark>, FfiError> {
    let count = o.landmark_count;
    let vertices = unsafe {
        read_u32s(o.landmark_vertices, count, 1, "options->landmark_vertices", "options->landmark_count")?
    };
    if count == 0 {
        return Ok(Vec::new());
    }
    if o.landmark_points.is_null() {
        return Err(FfiError::null(&format!(
            "options->landmark_points (with options->landmark_count {count})"
        )));
    }
    let points = unsafe { read_vec3s(o.landmark_points, count, 0, "options->landmark_points")? };
    let mut out = alloc(count, "options->landmark_points")?;
    for (k, (&vertex, p)) in vertices.iter().zip(&points).enumerate() {
        if !p.is_finite() {
            return Err(FfiError::invalid(format!(
                "options->landmark_points[{k}] ({}, {}, {}) is not finite",
                p.x, p.y, p.z
            )));
        }
        out.push(Landmark { vertex, target: p.as_dvec3() });
    }
    Ok(out)
}

/// The core options and thread count from C, validated against `template`. The raw struct
/// (defaults filled in) comes back too, for the point normals.
///
/// # Safety
/// As for `read_options`, `read_u32s` and `read_landmarks`.
/// The fields of LmFitOptions whose 0 means the default, for the error messages.
const FIT_ZERO_MEANS: &[(&str, &str)] = &[("initial_sigma", "the default"), ("final_sigma", "the default")];

/// The FitOptions fields LmFitOptions names otherwise.
const FIT_C_NAMES: &[(&str, &str)] =
    &[("excluded", "excluded_vertices"), ("fixed", "fixed_vertices"), ("landmarks", "landmark_vertices")];

unsafe fn read_fit_options(
    ptr: *const LmFitOptions,
    template: &crate::mesh::Mesh,
) -> Result<(FitOptions, usize, LmFitOptions), FfiError> {
    let o = unsafe { read_options(ptr, lm_fit_options_default(), "options")? };
    if o.flags & !FIT_KNOWN_FLAGS != 0 {
        return Err(FfiError::invalid(format!(
            "options->flags has unknown bits 0x{:x}",
            o.flags & !FIT_KNOWN_FLAGS
        )));
    }
    let matching = match o.matching {
        LM_FIT_MATCHING_RPM => Matching::Rpm,
        LM_FIT_MATCHING_CLOSEST_POINT => Matching::ClosestPoint,
        LM_FIT_MATCHING_SYMMETRIC => Matching::Symmetric,
        m => {
            return Err(FfiError::invalid(format!(
                "options->matching {m} is not an LM_FIT_MATCHING_* value"
            )));
        }
    };
    let solver = match o.solver {
        LM_FIT_SOLVER_LINEAR => Solver::Linear,
        LM_FIT_SOLVER_GRADIENT_DESCENT => Solver::GradientDescent,
        s => return Err(FfiError::invalid(format!("options->solver {s} is not an LM_FIT_SOLVER_* value"))),
    };
    let prealign = match o.prealign {
        LM_FIT_PREALIGN_NONE => PreAlign::None,
        LM_FIT_PREALIGN_SIMILARITY => PreAlign::Similarity,
        p => {
            return Err(FfiError::invalid(format!(
                "options->prealign {p} is not an LM_FIT_PREALIGN_* value"
            )));
        }
    };
    let threads = check_threads(o.num_threads)?;
    let landmarks = unsafe { read_landmarks(&o)? };
    let excluded = unsafe {
        read_u32s(
            o.excluded_vertices,
            o.excluded_count,
            1,
            "options->excluded_vertices",
            "options->excluded_count",
        )?
    };
    let fixed = unsafe {
        read_u32s(o.fixed_vertices, o.fixed_count, 1, "options->fixed_vertices", "options->fixed_count")?
    };
    let metro = (o.flags & LM_FIT_NO_METRO == 0).then(|| MetroOptions {
        face_samples: (o.metro_face_samples != 0).then_some(o.metro_face_samples),
        edge_samples: (o.metro_edge_samples != 0).then_some(o.metro_edge_samples),
        ..default_metro()
    });
    let core = FitOptions {
        matching,
        solver,
        prealign,
        similarity_steps: o.flags & LM_FIT_NO_SIMILARITY_STEPS == 0,
        shape_weight: o.shape_weight,
        anneal_shape_weight: o.flags & LM_FIT_NO_SHAPE_ANNEALING == 0,
        data_weight: o.data_weight,
        landmark_weight: o.landmark_weight,
        landmarks,
        excluded,
        fixed,
        initial_sigma: zero_is_none(o.initial_sigma),
        final_sigma: zero_is_none(o.final_sigma),
        anneal_rate: o.anneal_rate,
        iterations_per_level: o.iterations_per_level,
        final_iterations: o.final_iterations,
        tolerance: o.tolerance,
        support: o.support,
        vertex_slack: o.flags & LM_FIT_NO_VERTEX_SLACK == 0,
        sinkhorn_iterations: o.sinkhorn_iterations,
        normal_agreement: o.normal_agreement,
        gradient_steps: o.gradient_steps,
        gradient_step: o.gradient_step,
        refine_iterations: if o.flags & LM_FIT_NO_REFINE == 0 {
            FitOptions::default().refine_iterations
        } else {
            0
        },
        refine_stiffness: FitOptions::default().refine_stiffness,
        metro,
    };
    core.validate(template.vertex_count())
        .map_err(|e| c_option_error_named(&e, FIT_ZERO_MEANS, FIT_C_NAMES))?;
    Ok((core, threads, o))
}

fn c_similarity(s: &crate::fit::Similarity) -> LmSimilarity {
    LmSimilarity {
        scale: s.scale,
        rotation: [s.rotation.x, s.rotation.y, s.rotation.z, s.rotation.w],
        translation: s.translation.to_array(),
    }
}

fn c_report(r: &FitReport) -> LmFitReport {
    let metro = r.metro.as_ref().map_or(LmMetroReport::default(), LmMetroReport::from);
    LmFitReport {
        size: 0,
        converged: r.converged as u32,
        iterations: r.iterations,
        levels: r.levels,
        has_metro: r.metro.is_some() as u32,
        reserved0: 0,
        last_move: r.last_move,
        diagonal: r.diagonal,
        initial_sigma: r.initial_sigma,
        final_sigma: r.final_sigma,
        prealign: c_similarity(&r.prealign),
        similarity: c_similarity(&r.similarity),
        data_energy: r.data_energy,
        shape_energy: r.shape_energy,
        landmark_energy: r.landmark_energy,
        landmark_rms: r.landmark_rms,
        matched_vertices: r.matched_vertices as u64,
        points_used: r.points_used as u64,
        pairs: r.pairs as u64,
        drift: LmFitDrift {
            rms: r.drift.rms,
            alpha_rms: r.drift.alpha_rms,
            beta_rms: r.drift.beta_rms,
            h_rms: r.drift.h_rms,
            median: r.drift.median,
            max: r.drift.max,
        },
        metro: LmMetroReport { size: std::mem::size_of::<LmMetroReport>() as u32, ..metro },
        fallback_corners: r.fallback_corners as u64,
        degenerate_frames: r.degenerate_frames as u64,
        cg_iterations: r.cg_iterations,
        seconds: r.seconds,
        seconds_matching: r.seconds_matching,
        seconds_solving: r.seconds_solving,
        seconds_metro: r.seconds_metro,
    }
}

/// Where lm_fit and lm_fit_mesh write their results (validated before any work).
struct Outputs {
    /// Non-NULL and aligned.
    fitted: *mut *mut LmMesh,
    /// Validated by `report_size`, whose result `size` is.
    report: *mut LmFitReport,
    size: Option<usize>,
}

/// The shared body of lm_fit and lm_fit_mesh once the data are read: fit, then write the
/// outputs (also when not converged, which is then the returned error).
///
/// # Safety
/// `out` as documented on `Outputs`.
unsafe fn run_fit(
    template: &crate::mesh::Mesh,
    data: &FitData,
    core: &FitOptions,
    threads: usize,
    progress: Option<CProgress>,
    out: Outputs,
) -> Result<(), FfiError> {
    let (fitted, report) = crate::parallel::with_threads(threads, || {
        crate::fit::fit(template, data, core, progress.as_ref().map(|p| p as &dyn Progress))
    })??;
    let c = c_report(&report);
    // Outputs last, once nothing can fail.
    unsafe { write_out(out.fitted, handle::into_raw(LmMesh { mesh: fitted })) };
    unsafe { write_report(out.report, out.size, c) };
    if !report.converged {
        return Err(FfiError::new(
            LM_STATUS_NOT_CONVERGED,
            format!(
                "the fit did not converge: after {} iterations the last one moved the vertices by {:e} \
                 (RMS), above options->tolerance x the data's diagonal; *out_fitted holds the last iterate \
                 (destroy it) and the report is filled",
                report.iterations, report.last_move
            ),
        ));
    }
    Ok(())
}

/// Fits `template_mesh` to the data points (paper section 2.2): the template is deformed to
/// minimise E = P + S (eq 1), the internal energy S (eq 2) preserving its local shape (up to a
/// similarity) while the data energy P (eq 3) pulls its vertices to the points through an
/// assignment found by robust point matching with deterministic annealing (or closest
/// points). The result has the template's topology, vertex order and UVs; normals, if the
/// template has them, are recomputed.
///
/// - `template_mesh`: borrowed, not modified.
/// - `points`, `point_count`, `point_stride_bytes`: the data, `point_count` (> 0) records of 3
///   floats (x, y, z; finite) placed `point_stride_bytes` apart (0 = packed; else a multiple
///   of 4 that is at least 12). Borrowed for the call. Robust point matching needs at least
///   as many points as template vertices. Optional per-point normals go in
///   options->point_normals.
/// - `options`: NULL for defaults; else initialised by lm_fit_options_default().
/// - `progress`, `user`: optional progress callback (NULL = none) and its argument; a non-zero
///   return cancels.
/// - `out_fitted`: required; receives the fitted mesh (free with lm_mesh_destroy).
/// - `out_report`: may be NULL; else set its `size` first.
///
/// **Not converging is not a failure of the outputs**: when the last level's iteration cap
/// (options->final_iterations) is reached without the vertices settling within the
/// tolerance, the call returns LM_STATUS_NOT_CONVERGED *and still writes* *out_fitted (the
/// last iterate, which the caller must free with lm_mesh_destroy) and *out_report (with
/// converged = 0); lm_last_error_message() says so. On every other failure, and on cancel,
/// *out_fitted and *out_report are untouched. Deterministic: bit-identical outputs for any
/// num_threads (the report's seconds_* aside).
///
/// Returns LM_STATUS_OK, _NOT_CONVERGED (outputs written, see above), _NULL_ARGUMENT
/// (template_mesh, points, out_fitted, an options array NULL with a non-zero count),
/// _INVALID_ARGUMENT (point_count 0, a stride, a non-finite point, normal or landmark point,
/// an index out of range, unknown flags or enum values, the ranges documented in
/// LmFitOptions, fewer points than template vertices with robust point matching, all points
/// at one place, a diverging fit, misaligned arrays, options/report size), _UNSUPPORTED
/// (options from a newer header), _CANCELLED, _OUT_OF_MEMORY, _INTERNAL. Thread-safe;
/// reentrant.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_fit(
    template_mesh: *const LmMesh,
    points: *const f32,
    point_count: usize,
    point_stride_bytes: usize,
    options: *const LmFitOptions,
    progress: LmProgressFn,
    user: *mut c_void,
    out_fitted: *mut *mut LmMesh,
    out_report: *mut LmFitReport,
) -> LmStatus {
    entry("lm_fit", || {
        let template = unsafe { handle::borrow(template_mesh, "template_mesh")? };
        if point_count == 0 {
            return Err(FfiError::invalid("point_count is 0: at least one data point is required"));
        }
        if points.is_null() {
            return Err(FfiError::null("points"));
        }
        require_out(out_fitted, "out_fitted")?;
        require_aligned(out_fitted, "out_fitted")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        let (core, threads, o) = unsafe { read_fit_options(options, &template.mesh)? };
        let pts: Vec<Vec3> = unsafe { read_vec3s(points, point_count, point_stride_bytes, "points")? };
        let data = if o.point_normals.is_null() {
            FitData::from_points(&pts)?
        } else {
            let normals = unsafe {
                read_vec3s(
                    o.point_normals,
                    point_count,
                    o.point_normal_stride_bytes,
                    "options->point_normals",
                )?
            };
            if let Some(i) = normals.iter().position(|n| !n.is_finite()) {
                let n = normals[i];
                return Err(FfiError::invalid(format!(
                    "options->point_normals[{i}] ({}, {}, {}) is not finite",
                    n.x, n.y, n.z
                )));
            }
            FitData::from_points_with_normals(&pts, &normals)?
        };
        drop(pts);
        let out = Outputs { fitted: out_fitted, report: out_report, size };
        let progress = CProgress::new(progress, user);
        unsafe { run_fit(&template.mesh, &data, &core, threads, progress, out) }
    })
}

/// Fits `template_mesh` to `data_mesh`: as lm_fit, with the data mesh's referenced vertices
/// and their normals as the points, and distances (closest-point matching, the report's Metro)
/// measured to its surface. options->point_normals must be NULL.
///
/// Outputs, LM_STATUS_NOT_CONVERGED (outputs still written: *out_fitted is the last iterate,
/// free it; the report has converged = 0) and the other statuses as lm_fit (with data_mesh
/// NULL giving LM_STATUS_NULL_ARGUMENT). Thread-safe; reentrant.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_fit_mesh(
    template_mesh: *const LmMesh,
    data_mesh: *const LmMesh,
    options: *const LmFitOptions,
    progress: LmProgressFn,
    user: *mut c_void,
    out_fitted: *mut *mut LmMesh,
    out_report: *mut LmFitReport,
) -> LmStatus {
    entry("lm_fit_mesh", || {
        let template = unsafe { handle::borrow(template_mesh, "template_mesh")? };
        let data_mesh = unsafe { handle::borrow(data_mesh, "data_mesh")? };
        require_out(out_fitted, "out_fitted")?;
        require_aligned(out_fitted, "out_fitted")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        let (core, threads, o) = unsafe { read_fit_options(options, &template.mesh)? };
        if !o.point_normals.is_null() {
            return Err(FfiError::invalid(
                "options->point_normals must be NULL for lm_fit_mesh (the data mesh's vertex normals are used)",
            ));
        }
        let data = FitData::from_mesh(&data_mesh.mesh);
        let out = Outputs { fitted: out_fitted, report: out_report, size };
        let progress = CProgress::new(progress, user);
        unsafe { run_fit(&template.mesh, &data, &core, threads, progress, out) }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ffi::metro::LM_METRO_MAX_SAMPLES;
    use crate::ffi::status::{LM_STATUS_INVALID_ARGUMENT, LM_STATUS_NULL_ARGUMENT};
    use crate::ffi::test_support::square;
    use glam::DVec3;

    fn dvec(p: [f32; 3]) -> DVec3 {
        Vec3::from_array(p).as_dvec3()
    }

    #[test]
    fn defaults_mirror_the_core() {
        let o = lm_fit_options_default();
        assert_eq!(o.size as usize, std::mem::size_of::<LmFitOptions>());
        // The C defaults read back are exactly the core's defaults.
        let (c, threads, _) = unsafe { read_fit_options(&o, &square()) }.unwrap();
        assert_eq!(c, FitOptions::default());
        assert_eq!(threads, 0);
        let (c, _, _) = unsafe { read_fit_options(std::ptr::null(), &square()) }.unwrap();
        assert_eq!(c, FitOptions::default());
        let d = FitOptions::default();
        assert_eq!((o.flags, o.matching, o.solver, o.prealign), (0, 0, 0, 1));
        assert_eq!(
            (o.shape_weight, o.data_weight, o.landmark_weight),
            (d.shape_weight, d.data_weight, d.landmark_weight)
        );
        assert_eq!((o.initial_sigma, o.final_sigma), (0.0, 0.0));
        assert!(d.initial_sigma.is_none() && d.final_sigma.is_none());
        assert_eq!((o.anneal_rate, o.tolerance, o.support), (d.anneal_rate, d.tolerance, d.support));
        assert_eq!(
            (o.iterations_per_level, o.final_iterations),
            (d.iterations_per_level, d.final_iterations)
        );
        assert_eq!((o.sinkhorn_iterations, o.normal_agreement), (d.sinkhorn_iterations, d.normal_agreement));
        assert_eq!((o.gradient_steps, o.gradient_step), (d.gradient_steps, d.gradient_step));
        let m = d.metro.unwrap();
        assert_eq!(
            (Some(o.metro_face_samples), Some(o.metro_edge_samples)),
            (m.face_samples, m.edge_samples)
        );
        assert!(o.landmark_vertices.is_null() && o.landmark_points.is_null() && o.landmark_count == 0);
        assert!(o.excluded_vertices.is_null() && o.excluded_count == 0);
        assert!(o.fixed_vertices.is_null() && o.fixed_count == 0);
        assert!(o.point_normals.is_null() && o.point_normal_stride_bytes == 0);
    }

    #[test]
    fn options_convert_to_the_core() {
        let m = square();
        let lv = [3u32, 1];
        let lp = [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0];
        let ex = [2u32];
        let fx = [0u32, 0];
        let mut o = lm_fit_options_default();
        o.flags = LM_FIT_NO_SIMILARITY_STEPS | LM_FIT_NO_SHAPE_ANNEALING | LM_FIT_NO_VERTEX_SLACK;
        o.matching = LM_FIT_MATCHING_CLOSEST_POINT;
        o.solver = LM_FIT_SOLVER_GRADIENT_DESCENT;
        o.prealign = LM_FIT_PREALIGN_NONE;
        o.initial_sigma = 0.5;
        o.final_sigma = 0.01;
        o.metro_face_samples = 0;
        o.metro_edge_samples = 77;
        o.landmark_vertices = lv.as_ptr();
        o.landmark_points = lp.as_ptr();
        o.landmark_count = 2;
        o.excluded_vertices = ex.as_ptr();
        o.excluded_count = 1;
        o.fixed_vertices = fx.as_ptr();
        o.fixed_count = 2;
        o.num_threads = 3;
        let (c, threads, _) = unsafe { read_fit_options(&o, &m) }.unwrap();
        assert_eq!(threads, 3);
        assert_eq!(
            (c.matching, c.solver, c.prealign),
            (Matching::ClosestPoint, Solver::GradientDescent, PreAlign::None)
        );
        assert!(!c.similarity_steps && !c.anneal_shape_weight && !c.vertex_slack);
        assert_eq!((c.initial_sigma, c.final_sigma), (Some(0.5), Some(0.01)));
        let metro = c.metro.unwrap();
        assert_eq!((metro.face_samples, metro.edge_samples), (None, Some(77)));
        assert_eq!(
            c.landmarks,
            [
                Landmark { vertex: 3, target: dvec([1.0, 2.0, 3.0]) },
                Landmark { vertex: 1, target: dvec([4.0, 5.0, 6.0]) }
            ]
        );
        assert_eq!((c.excluded, c.fixed), (vec![2], vec![0, 0]));
        o.flags = LM_FIT_NO_METRO;
        let (c, _, _) = unsafe { read_fit_options(&o, &m) }.unwrap();
        assert!(c.metro.is_none() && c.similarity_steps && c.anneal_shape_weight && c.vertex_slack);
        assert_eq!(c.refine_iterations, FitOptions::default().refine_iterations);
        o.flags = LM_FIT_NO_REFINE;
        let (c, _, _) = unsafe { read_fit_options(&o, &m) }.unwrap();
        assert_eq!(c.refine_iterations, 0);
    }

    #[test]
    fn bad_options_are_rejected_with_their_c_names() {
        let m = square();
        let fails = |o: &LmFitOptions, status, text: &str| {
            let e = unsafe { read_fit_options(o, &m) }.unwrap_err();
            assert_eq!(e.status, status, "{}", e.message);
            assert!(e.message.contains(text), "{}", e.message);
        };
        let d = lm_fit_options_default;
        fails(&LmFitOptions { flags: 32, ..d() }, LM_STATUS_INVALID_ARGUMENT, "unknown bits 0x20");
        fails(&LmFitOptions { matching: 3, ..d() }, LM_STATUS_INVALID_ARGUMENT, "options->matching 3");
        fails(&LmFitOptions { solver: 2, ..d() }, LM_STATUS_INVALID_ARGUMENT, "options->solver 2");
        fails(&LmFitOptions { prealign: 2, ..d() }, LM_STATUS_INVALID_ARGUMENT, "options->prealign 2");
        fails(
            &LmFitOptions { anneal_rate: 1.0, ..d() },
            LM_STATUS_INVALID_ARGUMENT,
            "options->anneal_rate is 1",
        );
        fails(
            &LmFitOptions { data_weight: -1.0, ..d() },
            LM_STATUS_INVALID_ARGUMENT,
            "options->data_weight is -1",
        );
        fails(
            &LmFitOptions { final_sigma: -1.0, ..d() },
            LM_STATUS_INVALID_ARGUMENT,
            "options->final_sigma is -1",
        );
        fails(
            &LmFitOptions { initial_sigma: f64::NAN, ..d() },
            LM_STATUS_INVALID_ARGUMENT,
            "initial_sigma is NaN",
        );
        fails(&LmFitOptions { support: 0.0, ..d() }, LM_STATUS_INVALID_ARGUMENT, "options->support is 0");
        fails(&LmFitOptions { normal_agreement: 1.5, ..d() }, LM_STATUS_INVALID_ARGUMENT, "normal_agreement");
        fails(&LmFitOptions { gradient_step: 0.0, ..d() }, LM_STATUS_INVALID_ARGUMENT, "gradient_step");
        fails(
            &LmFitOptions { final_iterations: 0, ..d() },
            LM_STATUS_INVALID_ARGUMENT,
            "final_iterations is 0",
        );
        fails(&LmFitOptions { num_threads: 5000, ..d() }, LM_STATUS_INVALID_ARGUMENT, "num_threads");
        fails(
            &LmFitOptions { metro_face_samples: LM_METRO_MAX_SAMPLES + 1, ..d() },
            LM_STATUS_INVALID_ARGUMENT,
            "metro_face_samples",
        );
        let bad = [1u32, 4];
        let pts = [0.0f32; 6];
        let o = LmFitOptions { fixed_vertices: bad.as_ptr(), fixed_count: 2, ..d() };
        fails(&o, LM_STATUS_INVALID_ARGUMENT, "options->fixed_vertices[1] is 4, out of range");
        let o = LmFitOptions { excluded_count: 1, ..d() };
        fails(
            &o,
            LM_STATUS_NULL_ARGUMENT,
            "options->excluded_vertices (with options->excluded_count 1) is NULL",
        );
        let o = LmFitOptions { landmark_vertices: bad.as_ptr(), landmark_count: 1, ..d() };
        fails(&o, LM_STATUS_NULL_ARGUMENT, "options->landmark_points (with options->landmark_count 1)");
        let o = LmFitOptions {
            landmark_vertices: bad.as_ptr(),
            landmark_points: pts.as_ptr(),
            landmark_count: 2,
            ..d()
        };
        fails(&o, LM_STATUS_INVALID_ARGUMENT, "options->landmark_vertices[1] is vertex 4, out of range");
        let nan = [0.0f32, f32::NAN, 0.0];
        let o = LmFitOptions {
            landmark_vertices: bad.as_ptr(),
            landmark_points: nan.as_ptr(),
            landmark_count: 1,
            ..d()
        };
        fails(&o, LM_STATUS_INVALID_ARGUMENT, "options->landmark_points[0]");
    }
}
