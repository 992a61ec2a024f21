//! lm_metro: Metro-style surface distance through the C ABI.

use std::ffi::c_void;

use super::args::require_out;
use super::guard::entry;
use super::handle;
use super::mesh::LmMesh;
use super::options::{Versioned, read_options, report_size, write_report};
use super::status::{FfiError, LmStatus};
use super::{CProgress, LmProgressFn};
use crate::metro::{DiagonalMode, DistanceStats, MetroOptions, MetroReport, metro};
use crate::progress::Progress;

/// LmMetroOptions.flags: sample every referenced vertex.
pub const LM_METRO_SAMPLE_VERTICES: u32 = 1;
/// LmMetroOptions.flags: sample the faces (area-uniform, stratified).
pub const LM_METRO_SAMPLE_FACES: u32 = 2;
/// LmMetroOptions.flags: sample the edges (by length), where the largest distances of a
/// coarse mesh to a scan usually are.
pub const LM_METRO_SAMPLE_EDGES: u32 = 4;
const METRO_KNOWN_FLAGS: u32 = LM_METRO_SAMPLE_VERTICES | LM_METRO_SAMPLE_FACES | LM_METRO_SAMPLE_EDGES;

/// LmMetroOptions.diagonal: relative figures use the first mesh's bounding-box diagonal.
pub const LM_METRO_DIAGONAL_FIRST_MESH: u32 = 0;
/// LmMetroOptions.diagonal: Metro's convention, the union bounding box of both meshes
/// enlarged on every side by 2 % of its diagonal.
pub const LM_METRO_DIAGONAL_METRO: u32 = 1;

/// Largest face_samples or edge_samples accepted.
pub const LM_METRO_MAX_SAMPLES: u64 = 1_099_511_627_776; // 2^40
const _: () = assert!(LM_METRO_MAX_SAMPLES == crate::metro::MAX_SAMPLES);

/// The most face (and edge) samples per direction that a default count (0) takes: 10 per
/// triangle of the larger mesh up to 100,000 triangles, this many above. A count given is
/// used as it is.
pub const LM_METRO_DEFAULT_SAMPLE_CAP: u64 = 1_000_000;
const _: () = assert!(LM_METRO_DEFAULT_SAMPLE_CAP == crate::metro::DEFAULT_SAMPLE_CAP);

/// Largest thread count accepted.
pub const LM_MAX_THREADS: u32 = 1024;
const _: () = assert!(LM_MAX_THREADS as usize == crate::parallel::MAX_THREADS);

/// Options for lm_metro. Initialise with lm_metro_options_default().
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct LmMetroOptions {
    /// sizeof(LmMetroOptions); set by lm_metro_options_default().
    pub size: u32,
    /// LM_METRO_SAMPLE_* bits; default VERTICES | FACES | EDGES (as Metro). Unknown bits are
    /// rejected.
    pub flags: u32,
    /// Face samples per direction; 0 = 10 x the larger triangle count (Metro's default), at
    /// most LM_METRO_DEFAULT_SAMPLE_CAP. At most LM_METRO_MAX_SAMPLES.
    pub face_samples: u64,
    /// Samples spread over the edges per direction, by length; 0 (default) = as many as face
    /// samples (face_samples, or its default when that is 0; also when LM_METRO_SAMPLE_FACES
    /// is off). Ignored without LM_METRO_SAMPLE_EDGES.
    pub edge_samples: u64,
    /// Seed of the sampler; the same seed gives the same result.
    pub seed: u64,
    /// LM_METRO_DIAGONAL_*; default LM_METRO_DIAGONAL_FIRST_MESH.
    pub diagonal: u32,
    /// Worker threads; 0 (default) = all cores. Results do not depend on it.
    pub num_threads: u32,
    /// Optional progress callback (NULL = none); non-zero return cancels.
    pub progress: LmProgressFn,
    /// Passed to `progress`.
    pub progress_user: *mut c_void,
}

unsafe impl Versioned for LmMetroOptions {
    const MIN_SIZE: usize = std::mem::size_of::<LmMetroOptions>();
}

/// Distances from one mesh's samples to the other surface.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmDistanceStats {
    pub max: f64,
    pub mean: f64,
    pub rms: f64,
    pub samples: u64,
}

/// Result of lm_metro. Absolute distances in mesh units; divide by `diagonal` for relative ones.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmMetroReport {
    /// Set to sizeof(LmMetroReport) before the call.
    pub size: u32,
    pub reserved0: u32,
    /// Samples on `a` measured against `b`.
    pub forward: LmDistanceStats,
    /// Samples on `b` measured against `a`.
    pub backward: LmDistanceStats,
    /// Symmetric Hausdorff distance: max(forward.max, backward.max).
    pub hausdorff: f64,
    /// The diagonal selected by LmMetroOptions.diagonal.
    pub diagonal: f64,
}

unsafe impl Versioned for LmMetroReport {
    const MIN_SIZE: usize = std::mem::size_of::<LmMetroReport>();
}

/// Default options: vertex, edge and face sampling (10 face and 10 edge samples per triangle
/// of the larger mesh, each at most LM_METRO_DEFAULT_SAMPLE_CAP), first-mesh diagonal, all cores, no progress.
#[unsafe(no_mangle)]
pub extern "C" fn lm_metro_options_default() -> LmMetroOptions {
    let d = MetroOptions::default();
    LmMetroOptions {
        size: std::mem::size_of::<LmMetroOptions>() as u32,
        flags: LM_METRO_SAMPLE_VERTICES | LM_METRO_SAMPLE_FACES | LM_METRO_SAMPLE_EDGES,
        face_samples: 0,
        edge_samples: 0,
        seed: d.seed,
        diagonal: LM_METRO_DIAGONAL_FIRST_MESH,
        num_threads: 0,
        progress: None,
        progress_user: std::ptr::null_mut(),
    }
}

impl From<&DistanceStats> for LmDistanceStats {
    fn from(s: &DistanceStats) -> LmDistanceStats {
        LmDistanceStats { max: s.max, mean: s.mean, rms: s.rms, samples: s.samples }
    }
}

impl From<&MetroReport> for LmMetroReport {
    /// The report with its size field 0 (`write_report` sets it).
    fn from(r: &MetroReport) -> LmMetroReport {
        LmMetroReport {
            size: 0,
            reserved0: 0,
            forward: (&r.forward).into(),
            backward: (&r.backward).into(),
            hausdorff: r.hausdorff,
            diagonal: r.diagonal,
        }
    }
}

pub(crate) fn check_threads(n: u32) -> Result<usize, FfiError> {
    if n > LM_MAX_THREADS {
        return Err(FfiError::invalid(format!("num_threads {n} exceeds {LM_MAX_THREADS}")));
    }
    Ok(n as usize)
}

/// Measures the surface distance between `a` and `b` both ways (Metro, paper ref [1]).
///
/// - `a`, `b`: borrowed meshes.
/// - `options`: NULL for defaults; else initialised by lm_metro_options_default().
/// - `out_report`: required; set `out_report->size = sizeof(LmMetroReport)` first. Written
///   only on success.
///
/// Deterministic: the same inputs and seed give bit-identical results for any num_threads.
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (flags, diagonal, num_threads,
/// options/report size, no sampling enabled), _UNSUPPORTED (options from a newer header),
/// _CANCELLED, _INTERNAL. Thread-safe; reentrant.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_metro(
    a: *const LmMesh,
    b: *const LmMesh,
    options: *const LmMetroOptions,
    out_report: *mut LmMetroReport,
) -> LmStatus {
    entry("lm_metro", || {
        let a = unsafe { handle::borrow(a, "a")? };
        let b = unsafe { handle::borrow(b, "b")? };
        let o = unsafe { read_options(options, lm_metro_options_default(), "options")? };
        require_out(out_report, "out_report")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        if o.flags & !METRO_KNOWN_FLAGS != 0 {
            return Err(FfiError::invalid(format!(
                "options->flags has unknown bits 0x{:x}",
                o.flags & !METRO_KNOWN_FLAGS
            )));
        }
        let diagonal = match o.diagonal {
            LM_METRO_DIAGONAL_FIRST_MESH => DiagonalMode::FirstMesh,
            LM_METRO_DIAGONAL_METRO => DiagonalMode::MetroUnionBox,
            d => {
                return Err(FfiError::invalid(format!(
                    "options->diagonal {d} is not an LM_METRO_DIAGONAL_* value"
                )));
            }
        };
        let threads = check_threads(o.num_threads)?;
        let core = MetroOptions {
            face_samples: if o.flags & LM_METRO_SAMPLE_FACES == 0 {
                Some(0)
            } else if o.face_samples == 0 {
                None
            } else {
                Some(o.face_samples)
            },
            edge_samples: if o.flags & LM_METRO_SAMPLE_EDGES == 0 {
                Some(0)
            } else if o.edge_samples == 0 && o.face_samples != 0 {
                // As many as face_samples asks for, even with face sampling off.
                Some(o.face_samples)
            } else if o.edge_samples == 0 {
                None
            } else {
                Some(o.edge_samples)
            },
            sample_vertices: o.flags & LM_METRO_SAMPLE_VERTICES != 0,
            seed: o.seed,
            diagonal,
        };
        let progress = CProgress::new(o.progress, o.progress_user);
        let r = crate::parallel::with_threads(threads, || {
            metro(&a.mesh, &b.mesh, &core, progress.as_ref().map(|p| p as &dyn Progress))
        })??;
        unsafe { write_report(out_report, size, LmMetroReport::from(&r)) };
        Ok(())
    })
}
