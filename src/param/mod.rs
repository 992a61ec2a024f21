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

mod check;
mod cubic;
mod io;
mod mapper;

pub use check::{CheckOptions, CheckReport, FoldStats, TriangleFlags};

use glam::DVec3;
use rayon::prelude::*;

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

fn validate_options(control: &Mesh, options: &ParamOptions) -> Result<(f64, f64)> {
    if let Some(l) = options.max_abs_d
        && !(l.is_finite() && l > 0.0)
    {
        return Err(Error::InvalidArgument(format!("max_abs_d must be finite and > 0, got {l}")));
    }
    let tol = options.barycentric_tolerance;
    if !(tol.is_finite() && (0.0..0.5).contains(&tol)) {
        return Err(Error::InvalidArgument(format!("barycentric_tolerance must be in [0, 0.5), got {tol}")));
    }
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
        Ok(self.points.par_iter().map(|p| corners[p.triangle as usize].point(p.alpha, p.beta, p.d)).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// An icosphere of radius r subdivided `levels` times.
    pub(crate) fn icosphere(levels: u32, r: f32) -> Mesh {
        let t = (1.0 + 5f32.sqrt()) / 2.0;
        let mut p: Vec<Vec3> = [
            (-1.0, t, 0.0),
            (1.0, t, 0.0),
            (-1.0, -t, 0.0),
            (1.0, -t, 0.0),
            (0.0, -1.0, t),
            (0.0, 1.0, t),
            (0.0, -1.0, -t),
            (0.0, 1.0, -t),
            (t, 0.0, -1.0),
            (t, 0.0, 1.0),
            (-t, 0.0, -1.0),
            (-t, 0.0, 1.0),
        ]
        .iter()
        .map(|&(x, y, z)| Vec3::new(x, y, z).normalize())
        .collect();
        let mut f: Vec<[u32; 3]> = vec![
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        for _ in 0..levels {
            let mut mid = std::collections::BTreeMap::new();
            let mut nf = Vec::new();
            let mut m = |a: u32, b: u32, p: &mut Vec<Vec3>| {
                *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    p.push(((p[a as usize] + p[b as usize]) * 0.5).normalize());
                    p.len() as u32 - 1
                })
            };
            for [a, b, c] in f {
                let (ab, bc, ca) = (m(a, b, &mut p), m(b, c, &mut p), m(c, a, &mut p));
                nf.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
            }
            f = nf;
        }
        Mesh::new(p.into_iter().map(|v| v * r).collect(), f).unwrap()
    }

    fn bumpy(levels: u32) -> Mesh {
        let s = icosphere(levels, 1.0);
        let p = s
            .positions()
            .iter()
            .map(|v| *v * (1.0 + 0.05 * (7.0 * v.x).sin() * (5.0 * v.y).cos() + 0.03 * (9.0 * v.z).sin()))
            .collect();
        Mesh::new(p, s.triangles().to_vec()).unwrap()
    }

    #[test]
    fn bumpy_sphere_maps_completely_and_round_trips_exactly() {
        let control = icosphere(1, 1.0);
        let detail = bumpy(4);
        let (param, report) = Param::build(&control, &detail, &ParamOptions::default(), None).unwrap();
        assert_eq!(report.mapped, detail.vertex_count());
        assert_eq!(report.outside, 0);
        let rebuilt = param.rebuild(&control).unwrap();
        let diag = detail.bbox_diagonal();
        let max_err = rebuilt
            .iter()
            .zip(detail.positions())
            .map(|(r, p)| r.distance(p.as_dvec3()))
            .fold(0.0f64, f64::max);
        assert!(max_err <= 1e-9 * diag, "round trip error {max_err}");
        for p in param.points() {
            let g = 1.0 - p.alpha - p.beta;
            assert!(p.alpha >= -1e-9 && p.beta >= -1e-9 && g >= -1e-9);
        }
        assert!(report.max_abs_d < 0.2 && report.mean_abs_d > 0.0);
    }

    #[test]
    fn points_on_shared_edges_and_vertices_map() {
        let control = icosphere(1, 1.0);
        // The control's own vertices and edge midpoints, pushed out along the normal.
        let n = control.vertex_normals();
        let mut pts: Vec<DVec3> =
            control.positions().iter().zip(&n).map(|(p, n)| p.as_dvec3() + *n * 0.01).collect();
        for t in control.triangles() {
            let (a, b) = (control.position_f64(t[0]), control.position_f64(t[1]));
            pts.push((a + b) * 0.5);
        }
        let (param, report) = Param::build_points(&control, &pts, &ParamOptions::default(), None).unwrap();
        assert_eq!(report.outside, 0);
        for (i, p) in param.points().iter().take(control.vertex_count()).enumerate() {
            assert!((p.d - 0.01).abs() < 1e-9, "vertex {i}: d = {}", p.d);
        }
    }

    #[test]
    fn far_points_fall_back_and_are_counted() {
        let control = icosphere(1, 1.0);
        let pts = [DVec3::new(0.0, 0.0, 5.0), DVec3::new(0.0, 0.0, 1.05)];
        let (param, report) = Param::build_points(
            &control,
            &pts,
            &ParamOptions { max_abs_d: Some(0.5), ..Default::default() },
            None,
        )
        .unwrap();
        assert_eq!((report.mapped, report.outside), (1, 1));
        assert_eq!(param.points()[0].status, PointStatus::Outside);
        // The fallback rebuilds on the line through the closest point along the normal.
        let r = param.rebuild(&control).unwrap();
        assert!(r[0].x.abs() < 1e-6 && r[0].y.abs() < 1e-6 && r[0].z > 1.0);
        assert!((r[1] - pts[1]).length() < 1e-12);
    }

    #[test]
    fn rebuild_follows_a_deformed_control_and_checks_topology() {
        let control = icosphere(1, 1.0);
        let detail = bumpy(3);
        let (param, _) = Param::build(&control, &detail, &ParamOptions::default(), None).unwrap();
        // Scale the control by 2: the rebuilt detail scales about the origin too (normals are
        // unchanged by a uniform scale, positions double, offsets d stay in absolute units).
        let scaled =
            Mesh::new(control.positions().iter().map(|p| *p * 2.0).collect(), control.triangles().to_vec())
                .unwrap();
        let r = param.rebuild(&scaled).unwrap();
        for ((q, p), pp) in r.iter().zip(detail.positions()).zip(param.points()) {
            let expected = control_corners(&scaled)[pp.triangle as usize].point(pp.alpha, pp.beta, pp.d);
            assert!((*q - expected).length() < 1e-12);
            assert!(q.length() > 1.5 * p.length() as f64);
        }
        let other = icosphere(0, 1.0);
        assert!(matches!(param.rebuild(&other), Err(Error::InvalidArgument(_))));
    }

    #[test]
    fn deterministic_across_thread_counts() {
        let control = icosphere(1, 1.0);
        let detail = bumpy(3);
        let run = |n: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
            pool.install(|| Param::build(&control, &detail, &ParamOptions::default(), None).unwrap())
        };
        let one = run(1);
        assert_eq!(one, run(2));
        assert_eq!(one, run(4));
    }
}
