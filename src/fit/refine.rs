//! The fit's last stage: the surface, not only its vertices, is put on the data.
//!
//! Robust point matching pulls each vertex to a Gaussian-weighted mean of data points, which
//! lies on the data: every face is then a chord, inside the data on convex parts and outside on
//! concave ones, and the fitted mesh ends about twice as far from the scan (Metro mean) as a
//! quadric simplification with the same triangles, whose vertices sit off the surface where
//! that brings the faces closer. This stage minimises the point-to-plane distance from every
//! data point to its closest point on the fitted surface (as in Hoppe et al.'s mesh optimisation
//! and point-to-plane ICP): for data point p with normal n landing at barycentric b on triangle
//! t, the residual n . (sum_k b_k x_k - p). Each iteration re-finds the closest points and moves
//! every vertex by a damped Jacobi step of the linearised least squares, regularised by a
//! multiple of its own normal stiffness so that directions no normal constrains stay put. The
//! steps run along data normals only, so the template's layout on the surface (what the shape
//! constraints resolved) is kept.

use glam::{DMat3, DVec3};
use rayon::prelude::*;

use crate::error::Result;
use crate::spatial::{ClosestPoint, TriangleBvh};

/// Most data points used per iteration (an even stride over the data beyond it).
const MAX_POINTS: usize = 200_000;
/// Fraction of the Jacobi step taken (a vertex's neighbours move in the same iteration).
const DAMPING: f64 = 0.5;
/// Data normals and face normals must agree this well (cosine) for a point to count.
const NORMAL_AGREEMENT: f64 = 0.5;

/// What [`refine_to_data_planes`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RefineReport {
    pub iterations: u32,
    /// Data points within reach of the surface (and agreeing in normal) at the last iteration.
    pub points_used: usize,
    /// RMS point-to-plane distance over those points, before the first and after the last step.
    pub plane_rms_before: f64,
    pub plane_rms_after: f64,
}

pub(crate) struct RefineParams<'a> {
    pub triangles: &'a [[u32; 3]],
    pub points: &'a [DVec3],
    /// Unit data normals (zero = unknown); None uses the face's own normal.
    pub normals: Option<&'a [DVec3]>,
    /// Vertices that do not move: fixed, excluded (not attracted by the data) or landmarked.
    pub frozen: &'a [bool],
    pub iterations: u32,
    /// Data points farther than this from the surface are ignored (outliers, other parts).
    pub reach: f64,
    /// The regulariser, relative to a vertex's normal stiffness (or the median one if larger).
    pub stiffness: f64,
    /// The longest step a vertex takes in one iteration.
    pub max_step: f64,
}

/// Moves `x` (the fitted positions) so that the data lie on the surface; see the module.
/// `after_step` runs after every step (progress, cancellation).
pub(crate) fn refine_to_data_planes(
    x: &mut [DVec3],
    p: &RefineParams,
    after_step: &dyn Fn() -> Result<()>,
) -> Result<RefineReport> {
    let stride = p.points.len().div_ceil(MAX_POINTS).max(1);
    let used: Vec<usize> = (0..p.points.len()).step_by(stride).collect();
    let mut report = RefineReport::default();
    // One more pass than steps: the last only measures.
    for pass in 0..=p.iterations {
        let corners = |t: &[u32; 3]| [x[t[0] as usize], x[t[1] as usize], x[t[2] as usize]];
        let bvh = TriangleBvh::new(p.triangles.iter().map(corners).collect());
        let hits: Vec<Option<ClosestPoint>> =
            used.par_iter().map(|&i| bvh.closest_point_within(p.points[i], p.reach, None)).collect();
        let mut normal_stiffness = vec![DMat3::ZERO; x.len()];
        let mut gradient = vec![DVec3::ZERO; x.len()];
        let (mut count, mut sum_sq) = (0usize, 0.0);
        for (&i, hit) in used.iter().zip(&hits) {
            let Some(hit) = hit else { continue };
            let t = p.triangles[hit.triangle as usize];
            let [a, b, c] = corners(&t);
            let face_normal = (b - a).cross(c - a).normalize_or_zero();
            let data_normal = p.normals.map_or(DVec3::ZERO, |n| n[i]);
            let n = if data_normal == DVec3::ZERO {
                face_normal
            } else if data_normal.dot(face_normal) >= NORMAL_AGREEMENT {
                data_normal
            } else {
                continue;
            };
            if n == DVec3::ZERO {
                continue;
            }
            let r = n.dot(hit.point - p.points[i]);
            count += 1;
            sum_sq += r * r;
            let nn = DMat3::from_cols(n * n.x, n * n.y, n * n.z);
            for (k, &v) in t.iter().enumerate() {
                let w = hit.barycentric[k];
                normal_stiffness[v as usize] += nn * (w * w);
                gradient[v as usize] += n * (w * r);
            }
        }
        let rms = if count > 0 { (sum_sq / count as f64).sqrt() } else { 0.0 };
        if pass == 0 {
            report.plane_rms_before = rms;
        }
        report.plane_rms_after = rms;
        report.points_used = count;
        if pass == p.iterations {
            break;
        }
        report.iterations += 1;
        let trace = |a: &DMat3| a.x_axis.x + a.y_axis.y + a.z_axis.z;
        // A vertex that few points reach is held at least as firmly as a typical one: alone, a
        // point near the far edge of a face would ask its vertex for a step of r / b.
        let mut traces: Vec<f64> = normal_stiffness.iter().map(trace).filter(|&t| t > 0.0).collect();
        let typical = if traces.is_empty() {
            0.0
        } else {
            let mid = traces.len() / 2;
            *traces.select_nth_unstable_by(mid, f64::total_cmp).1
        };
        for (v, xv) in x.iter_mut().enumerate() {
            let a = normal_stiffness[v];
            if p.frozen[v] || trace(&a) <= 0.0 {
                continue;
            }
            let m = a + DMat3::IDENTITY * (p.stiffness * trace(&a).max(typical) / 3.0);
            let step = m.inverse() * gradient[v];
            // The chord error this corrects is a fraction of the final sigma; no step is longer.
            let step = step.clamp_length_max(p.max_step);
            if step.is_finite() {
                *xv -= DAMPING * step;
            }
        }
        after_step()?;
    }
    Ok(report)
}
