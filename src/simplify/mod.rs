//! Control-mesh generation (paper section 2.5): edge-collapse simplification prioritised by the
//! quadric error metric, constrained so that the normal-volume mapping of every original vertex
//! onto the current mesh stays injective (eq 10 plus the orientation test: `param::check`, and the
//! README's "Normal-volume parameterisation").
//!
//! Variant: Garland-Heckbert plane quadrics, area-weighted, with optimal placement (the
//! minimiser of the summed quadric when its 3x3 system is well conditioned, else the best of the
//! two endpoints and the midpoint). Boundary edges add perpendicular constraint planes (weight
//! `BOUNDARY_WEIGHT`) so open borders do not shrink. Every candidate position is rounded to f32
//! before it is tested, so the mesh that is checked is exactly the mesh that is returned.
//!
//! The injectivity constraint keeps, for every original vertex, its normal-volume parameters
//! over the current mesh, defined exactly as `Param::build` defines them (smallest |d| over
//! every normal-volume within the envelope, ties to the smaller triangle index). A collapse
//! changes the vertex normals of the new vertex's ring, hence the normal-volumes of every
//! triangle touching the ring (the 2-neighbourhood). Before a collapse is applied, the original
//! vertices whose answer can change are re-mapped: those mapped into the 2-neighbourhood, and
//! those elsewhere that a new normal-volume would now hold with a smaller |d|. The collapse is
//! applied only if every one of them is mapped and every original triangle touching them
//! passes eq 10 and the orientation test (and, with `fold_guard`, on by default, no
//! normal-volume of the patch folds within the offsets in use around it). The returned parameterisation is therefore
//! injective by construction (but for triangles that already fail over the input itself, the
//! scan's own folds, which are left out and counted) and bit-identical to `Param::build` on
//! the returned mesh with the same envelope.

mod collapse;
pub mod locks;
mod quadric;
mod remap;
#[cfg(test)]
mod tests;
mod validate;

use crate::metro::{MetroOptions, MetroReport};
use crate::param::CheckReport;

pub use collapse::injective;
#[cfg(test)]
use collapse::injective_windowed;
pub use locks::parse_index_lines;

/// Options of [`injective`]. At least one of `target_triangles`, `max_error` and
/// `max_error_relative` must be set.
#[derive(Clone, Debug, PartialEq)]
pub struct SimplifyOptions {
    /// Stop once the mesh has at most this many triangles.
    pub target_triangles: Option<usize>,
    /// Never apply a collapse whose quadric error (a distance: the square root of the summed
    /// squared plane distances) exceeds this.
    pub max_error: Option<f64>,
    /// The same limit as a fraction of the input's bbox diagonal (the smaller limit wins).
    pub max_error_relative: Option<f64>,
    /// false: plain QEM through the same code (no injectivity constraint), for comparison.
    pub injective: bool,
    /// Keep every boundary vertex where it is (open meshes).
    pub preserve_boundary: bool,
    /// Vertices that must survive unmoved.
    pub locked_vertices: Vec<u32>,
    /// Edges (index pairs of the input) that must survive: neither collapsed nor moved.
    pub locked_edges: Vec<[u32; 2]>,
    /// Largest change of a triangle's normal in one collapse, in degrees (flip guard).
    pub max_normal_deviation_degrees: f64,
    /// Smallest allowed triangle quality 4 sqrt(3) area / (sum of squared edges), in [0, 1)
    /// (1 = equilateral), unless the collapse improves the worst quality around it.
    pub min_triangle_quality: f64,
    /// The parameterisation's envelope; None = the input's bbox diagonal.
    pub max_abs_d: Option<f64>,
    pub barycentric_tolerance: f64,
    /// Metro error of the result against the input, in the report; None skips it.
    pub metro: Option<MetroOptions>,
    /// Fold-test samples of the final parameterisation check in the report; 0 skips the fold test.
    pub fold_samples: u64,
    /// The fold guard (default `Some(1.0)`; None = off): also refuse a collapse after which
    /// the normal-volume map of some patch triangle folds (Jacobian <= 0) for some |d| <= this
    /// factor times the largest |d| of the points mapped into that triangle or a patch triangle
    /// sharing a corner with it. Eq 10 and the orientation test are per scan triangle and
    /// cannot see a normal-volume that folds over itself or over its neighbour between the
    /// scan's vertices, which is where the consistent fold test finds "none"; with the guard it
    /// is exactly one on >= 99.99 % of the control, at the price of stopping at a coarser mesh
    /// on some scans (docs/simplify.md). Plain QEM (`injective: false`) ignores it.
    pub fold_guard: Option<f64>,
}

impl Default for SimplifyOptions {
    fn default() -> Self {
        SimplifyOptions {
            target_triangles: None,
            max_error: None,
            max_error_relative: None,
            injective: true,
            preserve_boundary: false,
            locked_vertices: Vec::new(),
            locked_edges: Vec::new(),
            max_normal_deviation_degrees: 90.0,
            min_triangle_quality: 0.02,
            max_abs_d: None,
            barycentric_tolerance: 1e-9,
            metro: Some(MetroOptions::default()),
            fold_samples: 100_000,
            fold_guard: Some(1.0),
        }
    }
}

impl SimplifyOptions {
    /// The fold guard as the run applies it: None in plain QEM, which has no map to guard.
    pub fn fold_guard_in_use(&self) -> Option<f64> {
        self.fold_guard.filter(|_| self.injective)
    }
}

/// Why the simplification stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// The target triangle count was reached.
    TargetReached,
    /// Every remaining collapse would exceed the error limit.
    MaxError,
    /// Every remaining collapse is rejected by a constraint (see `Rejections`).
    Blocked,
}

/// Collapses rejected, by the first test that failed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Rejections {
    /// Link condition, non-manifold result, valence, genus.
    pub topology: u64,
    /// A control triangle would turn by more than `max_normal_deviation_degrees`.
    pub flip: u64,
    /// A control triangle would fall below `min_triangle_quality`.
    pub quality: u64,
    /// A locked vertex or edge (or a preserved boundary) is in the way.
    pub lock: u64,
    /// An original vertex would leave every normal-volume.
    pub unmappable: u64,
    /// An original triangle would fail eq 10.
    pub eq10: u64,
    /// An original triangle would land flipped against the control's interpolated normal.
    pub mapped_flip: u64,
    /// A patch normal-volume would fold within the offsets in use (`fold_guard` only).
    pub fold: u64,
}

impl Rejections {
    pub fn total(&self) -> u64 {
        self.topology
            + self.flip
            + self.quality
            + self.lock
            + self.unmappable
            + self.eq10
            + self.mapped_flip
            + self.fold
    }
}

/// Seconds per phase.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timings {
    /// Adjacency, quadrics, the initial parameterisation and the queue.
    pub setup: f64,
    /// The collapse loop.
    pub collapse: f64,
    /// The final parameterisation check (flags, round trip, fold test).
    pub check: f64,
    pub metro: f64,
    pub total: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct SimplifyReport {
    pub input_vertices: usize,
    pub input_triangles: usize,
    pub vertices: usize,
    pub triangles: usize,
    pub target_triangles: Option<usize>,
    pub target_reached: bool,
    pub stop: StopReason,
    /// Collapses popped from the queue and tested.
    pub collapses_tried: u64,
    pub collapses_applied: u64,
    pub rejected: Rejections,
    /// Original triangles that fail the injectivity test already on the input itself
    /// (degenerate triangles); they are left out of the constraint and reported.
    pub initial_violations: usize,
    /// Largest quadric error (a distance) of an applied collapse.
    pub max_collapse_error: f64,
    /// Metro error of the result against the input (None when skipped).
    pub metro: Option<MetroReport>,
    /// The independent parameterisation check of the input over the result.
    pub check: CheckReport,
    pub seconds: Timings,
}
