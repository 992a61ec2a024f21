//! Normal-volume parameterisation (paper section 2.3, eq 5-6): every detail point x is
//! expressed over a control triangle r = (v_r, v_s, v_t) with unit area-weighted vertex normals
//! (n_r, n_s, n_t) as
//!
//!   x = a (v_r + d n_r) + b (v_s + d n_s) + (1 - a - b) (v_t + d n_t)        (eq 6)
//!
//! For a fixed d the right side is the offset triangle T(d); x lies in T(d)'s plane exactly when
//! det[P_r(d) - x, P_s(d) - x, P_t(d) - x] = 0, a cubic in d (lower degree when the normals are
//! parallel). Every real root within the envelope |d| <= max_abs_d is tried; (a, b) are x's
//! barycentric coordinates in T(d). Among candidates with a, b, 1-a-b in [-tol, 1+tol] the
//! smallest |d| wins, ties broken by the smaller triangle index.
//!
//! A point inside no normal-volume is never dropped: it gets status `Outside` and the fallback
//! mapping (closest point on the control surface, r and (a, b) of that point, and d the signed
//! distance along the interpolated normal there, divided by that normal's squared length so
//! that eq 6 rebuilds a point on the normal line), so rebuilding is always defined.
//!
//! `check` tests a mapped mesh for injectivity (eq 10, orientation against the interpolated
//! normal, unmapped vertices) and runs the consistent fold test; `io` is the `.lmp` file format.

pub(crate) mod check;
mod cubic;
mod io;
pub(crate) mod mapper;

pub use check::{CheckOptions, CheckReport, FoldStats, TriangleFlags, self_inverted_triangles};

use glam::DVec3;
use rayon::prelude::*;

use crate::options::OptionError;

use crate::error::{Element, Error, Result};
use crate::mesh::Mesh;
use crate::progress::{Progress, Tracker};
use mapper::{Mapper, Scratch, control_corners};

/// How a point was parameterised.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum PointStatus {
    /// Inside a normal-volume: eq 6 holds exactly.
    Mapped = 0,
    /// Inside no normal-volume within the envelope: fallback (closest point) mapping.
    Outside = 1,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ParamOptions {
    /// Envelope: the largest |d| searched. None = the control mesh's bbox diagonal.
    pub max_abs_d: Option<f64>,
    /// Slack on the barycentric bounds, so points on shared edges and vertices map and
    /// neighbouring normal-volumes leave no gaps.
    pub barycentric_tolerance: f64,
}

impl Default for ParamOptions {
    fn default() -> Self {
        ParamOptions { max_abs_d: None, barycentric_tolerance: 1e-9 }
    }
}

/// One point's parameters (r, alpha, beta, d).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointParam {
    pub triangle: u32,
    pub alpha: f64,
    pub beta: f64,
    pub d: f64,
    pub status: PointStatus,
}

/// A parameterisation: the control mesh it was built on and every point's (r, alpha, beta, d).
#[derive(Clone, Debug, PartialEq)]
pub struct Param {
    control: Mesh,
    /// The envelope and barycentric slack used to build it (kept for checks and files).
    max_abs_d: f64,
    barycentric_tolerance: f64,
    points: Vec<PointParam>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ParamReport {
    pub points: usize,
    pub mapped: usize,
    pub outside: usize,
    /// The envelope used.
    pub max_abs_d_limit: f64,
    /// Over mapped points.
    pub max_abs_d: f64,
    pub mean_abs_d: f64,
}

/// Points per unit of parallel work and progress; the previous point's triangle seeds the next.
const CHUNK: usize = 2048;

impl ParamOptions {
    /// The envelope, if given, finite and > 0; the barycentric tolerance in [0, 0.5).
    pub fn validate(&self) -> std::result::Result<(), OptionError> {
        crate::options::positive("max_abs_d", self.max_abs_d)?;
        let tol = self.barycentric_tolerance;
        if !(tol.is_finite() && (0.0..0.5).contains(&tol)) {
            return Err(OptionError::value("barycentric_tolerance", tol, ": must be in [0, 0.5)"));
        }
        Ok(())
    }
}

fn validate_options(control: &Mesh, options: &ParamOptions) -> Result<(f64, f64)> {
    options.validate()?;
    let tol = options.barycentric_tolerance;
    let limit = options.max_abs_d.unwrap_or(control.bbox_diagonal());
    if !(limit.is_finite() && limit > 0.0) {
        return Err(Error::InvalidArgument(format!(
            "the control mesh's bbox diagonal is {limit}; give max_abs_d explicitly"
        )));
    }
    Ok((limit, tol))
}

impl Param {
    /// Parameterises bare points over `control`.
    pub fn build_points(
        control: &Mesh,
        points: &[DVec3],
        options: &ParamOptions,
        progress: Option<&dyn Progress>,
    ) -> Result<(Param, ParamReport)> {
        let (limit, tol) = validate_options(control, options)?;
        if let Some(i) = points.iter().position(|p| !p.is_finite()) {
            let component = (0..3).find(|&c| !points[i][c].is_finite()).unwrap_or(0);
            return Err(Error::NonFinite { element: Element::Point, index: i, component });
        }
        let tracker = Tracker::new(progress, points.len() as u64);
        let mapper = Mapper::new(control, limit, tol);
        let chunks: Vec<Result<Vec<PointParam>>> = points
            .par_chunks(CHUNK)
            .map(|chunk| {
                tracker.check()?;
                let mut scratch = Scratch::default();
                let out = chunk.iter().map(|&x| mapper.map(x, &mut scratch)).collect();
                tracker.advance(chunk.len() as u64)?;
                Ok(out)
            })
            .collect();
        let mut params = Vec::with_capacity(points.len());
        for c in chunks {
            params.extend(c?);
        }
        tracker.finish()?;
        let param =
            Param { control: control.clone(), max_abs_d: limit, barycentric_tolerance: tol, points: params };
        let report = param.report();
        Ok((param, report))
    }

    /// A parameterisation from parts already computed by the definition above (the simplifier
    /// keeps one up to date while it collapses).
    pub(crate) fn from_parts(
        control: Mesh,
        max_abs_d: f64,
        barycentric_tolerance: f64,
        points: Vec<PointParam>,
    ) -> Param {
        Param { control, max_abs_d, barycentric_tolerance, points }
    }

    /// Parameterises the vertices of `detail` over `control`.
    pub fn build(
        control: &Mesh,
        detail: &Mesh,
        options: &ParamOptions,
        progress: Option<&dyn Progress>,
    ) -> Result<(Param, ParamReport)> {
        let points: Vec<DVec3> = detail.positions().iter().map(|p| p.as_dvec3()).collect();
        Self::build_points(control, &points, options, progress)
    }

    /// Counts and |d| statistics of the points.
    pub fn report(&self) -> ParamReport {
        let mapped: Vec<&PointParam> =
            self.points.iter().filter(|p| p.status == PointStatus::Mapped).collect();
        let max_abs_d = mapped.iter().fold(0.0f64, |m, p| m.max(p.d.abs()));
        let mean_abs_d = if mapped.is_empty() {
            0.0
        } else {
            mapped.iter().map(|p| p.d.abs()).sum::<f64>() / mapped.len() as f64
        };
        ParamReport {
            points: self.points.len(),
            mapped: mapped.len(),
            outside: self.points.len() - mapped.len(),
            max_abs_d_limit: self.max_abs_d,
            max_abs_d,
            mean_abs_d,
        }
    }

    pub fn points(&self) -> &[PointParam] {
        &self.points
    }

    /// The control mesh it was built on.
    pub fn control(&self) -> &Mesh {
        &self.control
    }

    /// The envelope (largest |d| searched) it was built with.
    pub fn max_abs_d(&self) -> f64 {
        self.max_abs_d
    }

    /// Positions from (r, alpha, beta, d) over `control_like`: the control mesh it was built on
    /// (an exact round trip for mapped points) or a deformed copy with the same topology, whose
    /// normals are recomputed from its positions.
    pub fn rebuild(&self, control_like: &Mesh) -> Result<Vec<DVec3>> {
        if control_like.triangles() != self.control.triangles()
            || control_like.vertex_count() != self.control.vertex_count()
        {
            return Err(Error::InvalidArgument(format!(
                "the control mesh ({} vertices, {} triangles) does not have the topology the \
                 parameterisation was built on ({} vertices, {} triangles, same triangle list)",
                control_like.vertex_count(),
                control_like.triangle_count(),
                self.control.vertex_count(),
                self.control.triangle_count()
            )));
        }
        let corners = control_corners(control_like);
        let out: Vec<DVec3> = self
            .points
            .par_iter()
            .map(|p| corners[p.triangle as usize].point(p.alpha, p.beta, p.d))
            .collect();
        if let Some(i) = out.iter().position(|x| !x.as_vec3().is_finite()) {
            return Err(Error::InvalidArgument(format!(
                "point {i} rebuilds to {} over this control mesh, outside the f32 range",
                out[i]
            )));
        }
        Ok(out)
    }

    /// The first point whose position rebuilt over `control_like` (same topology) is not finite
    /// in f32.
    pub(crate) fn first_unrepresentable(&self, control_like: &Mesh) -> Option<usize> {
        let corners = control_corners(control_like);
        self.points
            .iter()
            .position(|p| !corners[p.triangle as usize].point(p.alpha, p.beta, p.d).as_vec3().is_finite())
    }
}

#[cfg(test)]
pub(crate) mod tests;
