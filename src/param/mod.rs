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
//! distance along the interpolated normal there), so rebuilding is always defined.
//!
//! (Work in progress for issue 3: build and rebuild. Injectivity/fold tests, serialisation and
//! the C ABI follow.)

mod cubic;

use glam::DVec3;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::spatial::{BoxBvh, TriangleBvh};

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
    /// Envelope: the largest |d| searched. None = 0.25 x the control mesh's bbox diagonal.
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

#[derive(Clone, Debug, PartialEq)]
pub struct Param {
    /// Triangle count of the control mesh it was built on (rebuild requires the same).
    control_triangles: usize,
    control_vertices: usize,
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

/// The control mesh's geometry as the mapping needs it.
struct Control<'a> {
    mesh: &'a Mesh,
    normals: Vec<DVec3>,
}

impl Control<'_> {
    fn corners(&self, t: usize) -> ([DVec3; 3], [DVec3; 3]) {
        let [i, j, k] = self.mesh.triangles()[t];
        (
            self.mesh.triangle_f64(t),
            [self.normals[i as usize], self.normals[j as usize], self.normals[k as usize]],
        )
    }
}

fn det(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    a.dot(b.cross(c))
}

/// All solutions (alpha, beta, d) of eq 6 for one triangle with |d| <= limit, barycentrics
/// within tolerance.
fn solve_triangle(x: DVec3, v: [DVec3; 3], n: [DVec3; 3], limit: f64, tol: f64) -> Vec<(f64, f64, f64)> {
    let u = [v[0] - x, v[1] - x, v[2] - x];
    let c = [
        det(u[0], u[1], u[2]),
        det(n[0], u[1], u[2]) + det(u[0], n[1], u[2]) + det(u[0], u[1], n[2]),
        det(n[0], n[1], u[2]) + det(n[0], u[1], n[2]) + det(u[0], n[1], n[2]),
        det(n[0], n[1], n[2]),
    ];
    let scale = (v[1] - v[0]).length().max((v[2] - v[0]).length()).max(1e-300);
    let mut out = Vec::new();
    for d in cubic::roots_in(c, -limit, limit, 1e-12 * scale) {
        let p = [v[0] + n[0] * d, v[1] + n[1] * d, v[2] + n[2] * d];
        let nn = (p[1] - p[0]).cross(p[2] - p[0]);
        let area2 = nn.length_squared();
        if area2 <= 0.0 || !area2.is_finite() {
            continue;
        }
        let a = (p[1] - x).cross(p[2] - x).dot(nn) / area2;
        let b = (p[2] - x).cross(p[0] - x).dot(nn) / area2;
        let g = 1.0 - a - b;
        if a >= -tol && b >= -tol && g >= -tol {
            out.push((a, b, d));
        }
    }
    out
}

impl Param {
    /// Parameterises bare points over `control`.
    pub fn build_points(
        control: &Mesh,
        points: &[DVec3],
        options: &ParamOptions,
    ) -> Result<(Param, ParamReport)> {
        if let Some(l) = options.max_abs_d
            && !(l.is_finite() && l > 0.0)
        {
            return Err(Error::InvalidArgument(format!("max_abs_d must be finite and > 0, got {l}")));
        }
        let tol = options.barycentric_tolerance;
        if !(tol.is_finite() && (0.0..0.5).contains(&tol)) {
            return Err(Error::InvalidArgument(format!(
                "barycentric_tolerance must be in [0, 0.5), got {tol}"
            )));
        }
        let limit = options.max_abs_d.unwrap_or(0.25 * control.bbox_diagonal());
        let ctl = Control { mesh: control, normals: control.vertex_normals() };
        // Prism bounds of every normal-volume within the envelope.
        let boxes: Vec<(DVec3, DVec3)> = (0..control.triangle_count())
            .map(|t| {
                let (v, n) = ctl.corners(t);
                let mut lo = DVec3::splat(f64::INFINITY);
                let mut hi = DVec3::splat(f64::NEG_INFINITY);
                for i in 0..3 {
                    for s in [-limit, limit] {
                        let p = v[i] + n[i] * s;
                        lo = lo.min(p);
                        hi = hi.max(p);
                    }
                }
                (lo, hi)
            })
            .collect();
        let prisms = BoxBvh::new(&boxes);
        let surface = TriangleBvh::from_mesh(control);
        let params: Vec<PointParam> = points
            .par_iter()
            .map(|&x| {
                let mut best: Option<PointParam> = None;
                for t in prisms.containing_point(x) {
                    let (v, n) = ctl.corners(t as usize);
                    for (a, b, d) in solve_triangle(x, v, n, limit, tol) {
                        // Candidates come in ascending t, so strict < keeps the smaller index.
                        if best.is_none_or(|p| d.abs() < p.d.abs()) {
                            best = Some(PointParam {
                                triangle: t,
                                alpha: a,
                                beta: b,
                                d,
                                status: PointStatus::Mapped,
                            });
                        }
                    }
                }
                best.unwrap_or_else(|| fallback(&ctl, &surface, x))
            })
            .collect();
        let mapped: Vec<&PointParam> = params.iter().filter(|p| p.status == PointStatus::Mapped).collect();
        let max_abs_d = mapped.iter().fold(0.0f64, |m, p| m.max(p.d.abs()));
        let mean_abs_d = if mapped.is_empty() {
            0.0
        } else {
            mapped.iter().map(|p| p.d.abs()).sum::<f64>() / mapped.len() as f64
        };
        let report = ParamReport {
            points: params.len(),
            mapped: mapped.len(),
            outside: params.len() - mapped.len(),
            max_abs_d_limit: limit,
            max_abs_d,
            mean_abs_d,
        };
        Ok((
            Param {
                control_triangles: control.triangle_count(),
                control_vertices: control.vertex_count(),
                points: params,
            },
            report,
        ))
    }

    /// Parameterises the vertices of `detail` over `control`.
    pub fn build(control: &Mesh, detail: &Mesh, options: &ParamOptions) -> Result<(Param, ParamReport)> {
        let points: Vec<DVec3> = detail.positions().iter().map(|p| p.as_dvec3()).collect();
        Self::build_points(control, &points, options)
    }

    pub fn points(&self) -> &[PointParam] {
        &self.points
    }

    /// Positions from (r, alpha, beta, d) over `control_like`: the control mesh it was built on
    /// (an exact round trip for mapped points) or a deformed copy with the same topology, whose
    /// normals are recomputed from its positions.
    pub fn rebuild(&self, control_like: &Mesh) -> Result<Vec<DVec3>> {
        if control_like.triangle_count() != self.control_triangles
            || control_like.vertex_count() != self.control_vertices
        {
            return Err(Error::InvalidArgument(format!(
                "control mesh has {} vertices and {} triangles; the parameterisation was built on {} and {}",
                control_like.vertex_count(),
                control_like.triangle_count(),
                self.control_vertices,
                self.control_triangles
            )));
        }
        let ctl = Control { mesh: control_like, normals: control_like.vertex_normals() };
        Ok(self
            .points
            .par_iter()
            .map(|p| {
                let (v, n) = ctl.corners(p.triangle as usize);
                let g = 1.0 - p.alpha - p.beta;
                (v[0] + n[0] * p.d) * p.alpha + (v[1] + n[1] * p.d) * p.beta + (v[2] + n[2] * p.d) * g
            })
            .collect())
    }
}

/// Closest point on the control surface; d along the interpolated (unnormalised) normal there,
/// so that rebuilding lands on the line through x's projection.
fn fallback(ctl: &Control, surface: &TriangleBvh, x: DVec3) -> PointParam {
    let q = surface.closest_point(x).expect("control mesh has triangles");
    let (_, n) = ctl.corners(q.triangle as usize);
    let w = q.barycentric;
    let normal = n[0] * w.x + n[1] * w.y + n[2] * w.z;
    let len2 = normal.length_squared();
    let d = if len2 > 0.0 { (x - q.point).dot(normal) / len2 } else { 0.0 };
    PointParam { triangle: q.triangle, alpha: w.x, beta: w.y, d, status: PointStatus::Outside }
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
        let (param, report) = Param::build(&control, &detail, &ParamOptions::default()).unwrap();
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
        let (param, report) = Param::build_points(&control, &pts, &ParamOptions::default()).unwrap();
        assert_eq!(report.outside, 0);
        for (i, p) in param.points().iter().take(control.vertex_count()).enumerate() {
            assert!((p.d - 0.01).abs() < 1e-9, "vertex {i}: d = {}", p.d);
        }
    }

    #[test]
    fn far_points_fall_back_and_are_counted() {
        let control = icosphere(1, 1.0);
        let pts = [DVec3::new(0.0, 0.0, 5.0), DVec3::new(0.0, 0.0, 1.05)];
        let (param, report) =
            Param::build_points(&control, &pts, &ParamOptions { max_abs_d: Some(0.5), ..Default::default() })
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
        let (param, _) = Param::build(&control, &detail, &ParamOptions::default()).unwrap();
        // Scale the control by 2: the rebuilt detail scales about the origin too (normals are
        // unchanged by a uniform scale, positions double, offsets d stay in absolute units).
        let scaled =
            Mesh::new(control.positions().iter().map(|p| *p * 2.0).collect(), control.triangles().to_vec())
                .unwrap();
        let r = param.rebuild(&scaled).unwrap();
        for ((q, p), pp) in r.iter().zip(detail.positions()).zip(param.points()) {
            let expected = {
                let (v, n) =
                    Control { mesh: &scaled, normals: scaled.vertex_normals() }.corners(pp.triangle as usize);
                let g = 1.0 - pp.alpha - pp.beta;
                (v[0] + n[0] * pp.d) * pp.alpha + (v[1] + n[1] * pp.d) * pp.beta + (v[2] + n[2] * pp.d) * g
            };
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
            pool.install(|| Param::build(&control, &detail, &ParamOptions::default()).unwrap())
        };
        let one = run(1);
        assert_eq!(one, run(2));
        assert_eq!(one, run(4));
    }
}
