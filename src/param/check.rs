//! Injectivity and fold tests of a mapped detail mesh (injectivity is more than eq 10: the
//! README's "Normal-volume parameterisation" says why).
//!
//! Per detail triangle (x_i, x_j, x_k) with base points p = (eq 5) on the control surface:
//! - unmapped vertex: a vertex with status `Outside` (the other tests are then not evaluated);
//! - eq 10: [(p_j - p_i) x (p_k - p_i)] . [(x_j - x_i) x (x_k - x_i)] > 0 is required;
//! - flipped: the mapped triangle's normal (p_j - p_i) x (p_k - p_i) must agree with the
//!   control surface's interpolated normal (summed over the three base points): a dot product
//!   <= 0 is a flip. Eq 10 alone cannot see an overhang over (nearly) parallel normals.
//!
//! Globally, the consistent fold test: stratified samples p on the control surface, the line
//! p + d n(p) for |d| <= min(envelope, 2 x the largest |d| of the mapped vertices), and its
//! crossings y of the detail surface whose own mapping lands back on p (no normal-volume holds
//! y with a smaller |d| at another base point). Exactly one such crossing means the displacement is single-valued at p;
//! none is a hole; more is a fold-over.

use glam::DVec3;
use rayon::prelude::*;

use crate::options::OptionError;

use super::mapper::{Mapper, Scratch, control_corners};
use super::{Param, PointStatus};
use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::progress::{Progress, Tracker};
use crate::sampling::FaceSamples;
use crate::spatial::TriangleBvh;

/// Bits of the per-triangle result.
pub struct TriangleFlags;

impl TriangleFlags {
    pub const EQ10: u8 = 1;
    pub const FLIPPED: u8 = 2;
    pub const UNMAPPED_VERTEX: u8 = 4;
}

#[derive(Clone, Debug, PartialEq)]
pub struct CheckOptions {
    /// Fold-test samples on the control surface (area-proportional, stratified); 0 skips it.
    pub fold_samples: u64,
    pub seed: u64,
}

impl Default for CheckOptions {
    fn default() -> Self {
        CheckOptions { fold_samples: 100_000, seed: 0x464f_4c44 }
    }
}

impl CheckOptions {
    /// At most [`MAX_FOLD_SAMPLES`] fold-test samples.
    pub fn validate(&self) -> std::result::Result<(), OptionError> {
        if self.fold_samples > MAX_FOLD_SAMPLES {
            return Err(OptionError::value(
                "fold_samples",
                self.fold_samples,
                format!(": at most {MAX_FOLD_SAMPLES} fold samples"),
            ));
        }
        Ok(())
    }
}

/// Largest fold-test sample count.
pub const MAX_FOLD_SAMPLES: u64 = 1 << 32;

/// Consistent fold-test counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FoldStats {
    pub samples: u64,
    pub exactly_once: u64,
    pub none: u64,
    pub multiple: u64,
    /// All crossings of the detail surface, consistent or not.
    pub crossings: u64,
    pub consistent_crossings: u64,
}

impl FoldStats {
    fn fraction(&self, n: u64) -> f64 {
        if self.samples == 0 { 0.0 } else { n as f64 / self.samples as f64 }
    }
    pub fn exactly_once_fraction(&self) -> f64 {
        self.fraction(self.exactly_once)
    }
    pub fn none_fraction(&self) -> f64 {
        self.fraction(self.none)
    }
    pub fn multiple_fraction(&self) -> f64 {
        self.fraction(self.multiple)
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct CheckReport {
    /// `TriangleFlags` bits per detail triangle.
    pub flags: Vec<u8>,
    pub eq10_violations: usize,
    pub flipped: usize,
    pub triangles_with_unmapped_vertex: usize,
    /// Triangles failing the injectivity test: any flag set.
    pub violations: usize,
    pub fold: FoldStats,
    /// Control triangles with a fold-test sample not crossed exactly once (ascending): where
    /// the displacement is undefined or double-valued.
    pub fold_failures: Vec<u32>,
    /// Largest distance between a mapped detail vertex and its rebuild on the control mesh.
    pub roundtrip_max_error: f64,
}

impl CheckReport {
    /// The check's figures as one JSON object, the one serialiser of this report: `layermesh
    /// param --json`, `layermesh simplify --json` and the pipeline's `param` stage all print
    /// these keys. The fold fractions are null when the fold test was skipped (0 samples).
    pub fn to_json(&self) -> serde_json::Map<String, serde_json::Value> {
        let f = &self.fold;
        let fraction = |x: f64| if f.samples == 0 { serde_json::Value::Null } else { x.into() };
        let v = serde_json::json!({
            "eq10_violations": self.eq10_violations,
            "flipped": self.flipped,
            "violations": self.violations,
            "triangles_with_unmapped_vertex": self.triangles_with_unmapped_vertex,
            "fold_samples": f.samples,
            "fold_exactly_once_fraction": fraction(f.exactly_once_fraction()),
            "fold_none_fraction": fraction(f.none_fraction()),
            "fold_multiple_fraction": fraction(f.multiple_fraction()),
            "fold_crossings": f.crossings,
            "fold_consistent_crossings": f.consistent_crossings,
            "roundtrip_max_error": self.roundtrip_max_error,
        });
        match v {
            serde_json::Value::Object(m) => m,
            _ => serde_json::Map::new(),
        }
    }

    /// The triangles with any of the `mask` bits set, ascending.
    pub fn triangles_with(&self, mask: u8) -> Vec<u32> {
        (0..self.flags.len() as u32).filter(|&t| self.flags[t as usize] & mask != 0).collect()
    }
}

/// The EQ10 and FLIPPED bits of one mapped detail triangle with corners `x` whose vertices have
/// base points and interpolated normals `base` on the control surface.
pub(crate) fn triangle_flags(x: [DVec3; 3], base: [(DVec3, DVec3); 3]) -> u8 {
    let [(pi, ni), (pj, nj), (pk, nk)] = base;
    let mapped = (pj - pi).cross(pk - pi);
    let own = (x[1] - x[0]).cross(x[2] - x[0]);
    let mut f = 0;
    if mapped.dot(own) <= 0.0 {
        f |= TriangleFlags::EQ10;
    }
    if mapped.dot(ni + nj + nk) <= 0.0 {
        f |= TriangleFlags::FLIPPED;
    }
    f
}

/// The triangles of `mesh` that fail the injectivity test over `mesh` itself (each vertex at
/// d = 0 on its own normal-volume): those whose face normal points against the sum of their
/// vertex normals, folds in the surface that no displacement over any control maps one to one.
pub fn self_inverted_triangles(mesh: &Mesh) -> Vec<bool> {
    let normals = mesh.vertex_normals();
    mesh.triangles()
        .par_iter()
        .map(|t| {
            let x = t.map(|v| mesh.position_f64(v));
            let base = [0, 1, 2].map(|k| (x[k], normals[t[k] as usize]));
            triangle_flags(x, base) != 0
        })
        .collect()
}

/// Fold-test samples per unit of parallel work and progress.
const CHUNK: u64 = 1024;

/// Triangles per leaf run of the fold test's tree over a detail mesh with more than this many
/// triangles per sample.
const FOLD_TREE_RUN: usize = 16;

/// The fold test's tree over the detail surface for `samples` lines. Few lines over many
/// triangles: a tree over runs of triangles costs a fraction of one over single triangles to
/// build (the 5.2 M-triangle scan's check: 4.2 s -> 1.5 s) and answers every line the same.
pub(crate) fn fold_tree(detail: &Mesh, samples: u64) -> TriangleBvh {
    if detail.triangle_count() as u64 > FOLD_TREE_RUN as u64 * samples {
        TriangleBvh::from_mesh_clustered(detail, FOLD_TREE_RUN)
    } else {
        TriangleBvh::from_mesh(detail)
    }
}

impl Param {
    /// Tests `detail` (the mesh whose vertices this parameterisation maps, in order).
    pub fn check(
        &self,
        detail: &Mesh,
        options: &CheckOptions,
        progress: Option<&dyn Progress>,
    ) -> Result<CheckReport> {
        if detail.vertex_count() != self.points.len() {
            return Err(Error::InvalidArgument(format!(
                "the detail mesh has {} vertices; the parameterisation maps {} points",
                detail.vertex_count(),
                self.points.len()
            )));
        }
        options.validate()?;
        let tracker = Tracker::new(progress, detail.triangle_count() as u64 + options.fold_samples);
        let corners = control_corners(&self.control);
        let base = |i: u32| {
            let p = &self.points[i as usize];
            let c = &corners[p.triangle as usize];
            (c.base(p.alpha, p.beta), c.normal(p.alpha, p.beta))
        };
        let flags: Vec<u8> = detail
            .triangles()
            .par_iter()
            .map(|&[i, j, k]| {
                if [i, j, k].iter().any(|&v| self.points[v as usize].status != PointStatus::Mapped) {
                    return TriangleFlags::UNMAPPED_VERTEX;
                }
                let x = [detail.position_f64(i), detail.position_f64(j), detail.position_f64(k)];
                triangle_flags(x, [base(i), base(j), base(k)])
            })
            .collect();
        tracker.advance(detail.triangle_count() as u64)?;
        let count = |mask: u8| flags.iter().filter(|&&f| f & mask != 0).count();
        let rebuilt = self.rebuild(&self.control)?;
        let roundtrip_max_error = rebuilt
            .iter()
            .zip(detail.positions())
            .zip(&self.points)
            .filter(|(_, p)| p.status == PointStatus::Mapped)
            .fold(0.0f64, |m, ((r, x), _)| m.max(r.distance(x.as_dvec3())));
        let (fold, fold_failures) = self.fold_test(detail, options, &tracker)?;
        tracker.finish()?;
        Ok(CheckReport {
            eq10_violations: count(TriangleFlags::EQ10),
            flipped: count(TriangleFlags::FLIPPED),
            triangles_with_unmapped_vertex: count(TriangleFlags::UNMAPPED_VERTEX),
            violations: count(0xff),
            flags,
            fold,
            fold_failures,
            roundtrip_max_error,
        })
    }

    fn fold_test(
        &self,
        detail: &Mesh,
        options: &CheckOptions,
        tracker: &Tracker,
    ) -> Result<(FoldStats, Vec<u32>)> {
        let n = options.fold_samples;
        if n == 0 || detail.triangle_count() == 0 {
            return Ok((FoldStats::default(), Vec::new()));
        }
        self.fold_test_over(&fold_tree(detail, n), options, tracker)
    }

    /// The fold test with its lines crossing the detail surface through `surface`.
    pub(crate) fn fold_test_over(
        &self,
        surface: &TriangleBvh,
        options: &CheckOptions,
        tracker: &Tracker,
    ) -> Result<(FoldStats, Vec<u32>)> {
        let n = options.fold_samples;
        let mapper = Mapper::new(&self.control, self.max_abs_d, self.barycentric_tolerance);
        let samples = FaceSamples::new(&self.control, n, options.seed);
        let diag = self.control.bbox_diagonal();
        // A crossing maps back when its base point is this close to the sample's.
        let same_point = 1e-7 * diag;
        // Lines reach twice the largest |d| of the mapped vertices (a crossing that maps back
        // lies on a detail triangle whose vertices are all within that), at most the envelope.
        let max_d = self.report().max_abs_d;
        let limit = if max_d > 0.0 { self.max_abs_d.min(2.0 * max_d + 1e-9 * diag) } else { self.max_abs_d };
        // Integer counts and a sorted set of control triangles (at most one entry per control
        // triangle after each merge), so the reduction's order does not matter and nothing is
        // sized by fold_samples.
        (0..samples.len().div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                tracker.check()?;
                let (lo, hi) = (c * CHUNK, ((c + 1) * CHUNK).min(samples.len()));
                let mut scratch = Scratch::default();
                let mut s = FoldStats::default();
                let mut failed = Vec::new();
                for i in lo..hi {
                    let (t, w) = samples.get(i);
                    let corner = &mapper.corners[t];
                    let (p, dir) = (corner.base(w[0], w[1]), corner.normal(w[0], w[1]));
                    let hits = surface.line_hits(p, dir, -limit, limit);
                    // Hits on shared detail edges or vertices are one crossing.
                    let merge = 1e-9 * diag / dir.length().max(1e-300);
                    let mut consistent = 0u64;
                    let mut last_t = f64::NEG_INFINITY;
                    let mut last_consistent = false;
                    for h in &hits {
                        let y = p + dir * h.t;
                        let back = h.t.abs() <= limit
                            && mapper.maps_back(y, t as u32, h.t, p, same_point, &mut scratch);
                        if h.t - last_t <= merge {
                            // Same crossing: count it once, consistent if any copy is.
                            if back && !last_consistent {
                                consistent += 1;
                                last_consistent = true;
                            }
                        } else {
                            s.crossings += 1;
                            last_consistent = back;
                            consistent += back as u64;
                        }
                        last_t = h.t;
                    }
                    s.consistent_crossings += consistent;
                    s.samples += 1;
                    match consistent {
                        0 => s.none += 1,
                        1 => s.exactly_once += 1,
                        _ => s.multiple += 1,
                    }
                    if consistent != 1 && failed.last() != Some(&(t as u32)) {
                        failed.push(t as u32);
                    }
                }
                tracker.advance(hi - lo)?;
                Ok((s, failed))
            })
            .try_reduce(
                || (FoldStats::default(), Vec::new()),
                |(a, mut fa), (b, fb)| {
                    fa.extend(fb);
                    fa.sort_unstable();
                    fa.dedup();
                    let total = FoldStats {
                        samples: a.samples + b.samples,
                        exactly_once: a.exactly_once + b.exactly_once,
                        none: a.none + b.none,
                        multiple: a.multiple + b.multiple,
                        crossings: a.crossings + b.crossings,
                        consistent_crossings: a.consistent_crossings + b.consistent_crossings,
                    };
                    Ok((total, fa))
                },
            )
    }
}
