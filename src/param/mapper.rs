//! The point-to-(r, alpha, beta, d) search over one control mesh.
//!
//! The answer is defined globally (smallest |d| over every normal-volume within the envelope,
//! ties to the smaller triangle index), but found locally: a seed triangle (the previous
//! point's answer, else the closest triangle and its vertex neighbours) gives a first solution
//! with offset d0, and since |x - p| = |d| |n(alpha, beta)| <= |d| (the interpolated normal is a
//! convex blend of unit normals), every better solution lies on a triangle whose box, grown by
//! |d0|, contains x. Only when no seed solves does the search fall back to every prism box of
//! the envelope. Seeds change the work done, never the result.

use glam::DVec3;

use super::cubic;
use super::{PointParam, PointStatus};
use crate::mesh::Mesh;
use crate::spatial::{BoxBvh, TriangleBvh, closest_point_on_triangle};

/// A control triangle's corners and unit vertex normals, in f64.
#[derive(Clone, Copy)]
pub(crate) struct Corners {
    pub v: [DVec3; 3],
    pub n: [DVec3; 3],
}

impl Corners {
    /// Eq 6: the point at (alpha, beta, d).
    pub fn point(&self, alpha: f64, beta: f64, d: f64) -> DVec3 {
        let g = 1.0 - alpha - beta;
        (self.v[0] + self.n[0] * d) * alpha
            + (self.v[1] + self.n[1] * d) * beta
            + (self.v[2] + self.n[2] * d) * g
    }

    /// Eq 5: the point on the triangle at (alpha, beta).
    pub fn base(&self, alpha: f64, beta: f64) -> DVec3 {
        self.v[0] * alpha + self.v[1] * beta + self.v[2] * (1.0 - alpha - beta)
    }

    /// The interpolated (unnormalised) normal at (alpha, beta).
    pub fn normal(&self, alpha: f64, beta: f64) -> DVec3 {
        self.n[0] * alpha + self.n[1] * beta + self.n[2] * (1.0 - alpha - beta)
    }
}

/// Per-triangle corners of a control mesh with its unit area-weighted vertex normals.
pub(crate) fn control_corners(control: &Mesh) -> Vec<Corners> {
    let normals = control.vertex_normals();
    (0..control.triangle_count())
        .map(|t| {
            let [i, j, k] = control.triangles()[t];
            Corners {
                v: control.triangle_f64(t),
                n: [normals[i as usize], normals[j as usize], normals[k as usize]],
            }
        })
        .collect()
}

fn det(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    a.dot(b.cross(c))
}

/// Every solution (alpha, beta, d) of eq 6 on one triangle with |d| <= limit and barycentrics
/// in [-tol, 1 + tol], passed to `found`; those with |d| > within may be skipped.
pub(crate) fn solve_triangle(
    x: DVec3,
    c: &Corners,
    limit: f64,
    within: f64,
    tol: f64,
    mut found: impl FnMut(f64, f64, f64),
) {
    let (v, n) = (c.v, c.n);
    let u = [v[0] - x, v[1] - x, v[2] - x];
    // det[u_i + d n_i] expanded in powers of d.
    let k = [
        det(u[0], u[1], u[2]),
        det(n[0], u[1], u[2]) + det(u[0], n[1], u[2]) + det(u[0], u[1], n[2]),
        det(n[0], n[1], u[2]) + det(n[0], u[1], n[2]) + det(u[0], n[1], n[2]),
        det(n[0], n[1], n[2]),
    ];
    let scale = (v[1] - v[0]).length().max((v[2] - v[0]).length()).max(1e-300);
    cubic::roots_nearest(k, -limit, limit, 1e-12 * scale, within, |d| {
        let p = [u[0] + n[0] * d, u[1] + n[1] * d, u[2] + n[2] * d];
        let nn = (p[1] - p[0]).cross(p[2] - p[0]);
        let area2 = nn.length_squared();
        if area2 <= 0.0 || !area2.is_finite() {
            return false;
        }
        let a = p[1].cross(p[2]).dot(nn) / area2;
        let b = p[2].cross(p[0]).dot(nn) / area2;
        let g = 1.0 - a - b;
        let inside = a >= -tol && b >= -tol && g >= -tol;
        if inside {
            found(a, b, d);
        }
        inside
    });
}

/// Is (d, t) a better candidate than the current best? Smallest |d|, then smallest t.
fn better(d: f64, t: u32, best: &Option<PointParam>) -> bool {
    match best {
        None => true,
        Some(b) => d.abs() < b.d.abs() || (d.abs() == b.d.abs() && t < b.triangle),
    }
}

pub(crate) struct Mapper {
    pub corners: Vec<Corners>,
    /// Triangle boxes, grown by the barycentric slack.
    boxes: Vec<(DVec3, DVec3)>,
    box_bvh: BoxBvh,
    /// Normal-volume bounds for |d| <= limit.
    prisms: BoxBvh,
    surface: TriangleBvh,
    /// Triangles around each vertex (CSR).
    ring_start: Vec<u32>,
    ring: Vec<u32>,
    triangles: Vec<[u32; 3]>,
    pub limit: f64,
    tol: f64,
}

/// Scratch buffers reused across queries by one worker.
#[derive(Default)]
pub(crate) struct Scratch {
    ids: Vec<u32>,
    pub hint: Option<u32>,
}

impl Mapper {
    pub fn new(control: &Mesh, limit: f64, tol: f64) -> Mapper {
        let corners = control_corners(control);
        let grow = |lo: DVec3, hi: DVec3| {
            let pad = DVec3::splat((hi - lo).max_element() * tol * 8.0);
            (lo - pad, hi + pad)
        };
        let boxes: Vec<(DVec3, DVec3)> = corners
            .iter()
            .map(|c| grow(c.v[0].min(c.v[1]).min(c.v[2]), c.v[0].max(c.v[1]).max(c.v[2])))
            .collect();
        let prism_boxes: Vec<(DVec3, DVec3)> = corners
            .iter()
            .map(|c| {
                let mut lo = DVec3::splat(f64::INFINITY);
                let mut hi = DVec3::splat(f64::NEG_INFINITY);
                for i in 0..3 {
                    for s in [-limit, limit] {
                        lo = lo.min(c.v[i] + c.n[i] * s);
                        hi = hi.max(c.v[i] + c.n[i] * s);
                    }
                }
                grow(lo, hi)
            })
            .collect();
        let mut ring_start = vec![0u32; control.vertex_count() + 1];
        for t in control.triangles() {
            for &v in t {
                ring_start[v as usize + 1] += 1;
            }
        }
        for i in 0..control.vertex_count() {
            ring_start[i + 1] += ring_start[i];
        }
        let mut fill = ring_start.clone();
        let mut ring = vec![0u32; ring_start[control.vertex_count()] as usize];
        for (t, tri) in control.triangles().iter().enumerate() {
            for &v in tri {
                ring[fill[v as usize] as usize] = t as u32;
                fill[v as usize] += 1;
            }
        }
        Mapper {
            box_bvh: BoxBvh::new(&boxes),
            boxes,
            prisms: BoxBvh::new(&prism_boxes),
            surface: TriangleBvh::from_mesh(control),
            corners,
            ring_start,
            ring,
            triangles: control.triangles().to_vec(),
            limit,
            tol,
        }
    }

    fn consider(&self, x: DVec3, t: u32, best: &mut Option<PointParam>) {
        // Only roots that could beat the current best matter.
        let within = best.map_or(self.limit, |b| self.reach(b.d));
        solve_triangle(x, &self.corners[t as usize], self.limit, within, self.tol, |alpha, beta, d| {
            if better(d, t, best) {
                *best = Some(PointParam { triangle: t, alpha, beta, d, status: PointStatus::Mapped });
            }
        });
    }

    /// Is triangle t farther than r from x?
    fn farther_than(&self, x: DVec3, t: u32, r: f64) -> bool {
        let (lo, hi) = self.boxes[t as usize];
        if (lo - x).max(x - hi).max(DVec3::ZERO).length_squared() > r * r {
            return true;
        }
        let c = &self.corners[t as usize];
        x.distance(closest_point_on_triangle(x, c.v[0], c.v[1], c.v[2]).0) > r
    }

    /// How far from x a solution with offset d can lie (|x - p| <= |d| |n|, |n| <= 1 up to the
    /// barycentric slack), with rounding room.
    fn reach(&self, d: f64) -> f64 {
        d.abs() * (1.0 + 4.0 * self.tol) + 1e-12 * self.limit
    }

    /// x's parameters: the normal-volume solution with the smallest |d|, or the fallback.
    pub fn map(&self, x: DVec3, scratch: &mut Scratch) -> PointParam {
        let mut best = None;
        if let Some(h) = scratch.hint {
            self.consider(x, h, &mut best);
        }
        // A seed solution far from the seed triangle's closest point is a poor bound: look at
        // the closest triangle too.
        let loose = |b: &PointParam| {
            let c = &self.corners[b.triangle as usize];
            let foot = closest_point_on_triangle(x, c.v[0], c.v[1], c.v[2]).0;
            x.distance(c.base(b.alpha, b.beta)) > 1.5 * x.distance(foot) + 1e-12 * self.limit
        };
        let mut closest = None;
        if best.as_ref().is_none_or(loose) {
            let q = self
                .surface
                .closest_point_within(x, f64::INFINITY, scratch.hint)
                .expect("control has triangles");
            // |d| >= |x - p| >= the distance to the surface: nothing maps within the envelope.
            if best.is_none() && q.distance() > self.limit {
                let p = self.fallback(x, q.triangle, q.barycentric);
                scratch.hint = Some(p.triangle);
                return p;
            }
            self.consider(x, q.triangle, &mut best);
            if best.is_none() {
                for &v in &self.triangles[q.triangle as usize] {
                    let ring = self.ring_start[v as usize] as usize..self.ring_start[v as usize + 1] as usize;
                    for &t in &self.ring[ring] {
                        self.consider(x, t, &mut best);
                    }
                }
            }
            closest = Some(q);
        }
        scratch.ids.clear();
        match best {
            Some(b) => {
                // Any better solution lies within |d0| of x (see the module comment).
                let r = DVec3::splat(self.reach(b.d));
                self.box_bvh.overlapping_into(x - r, x + r, &mut scratch.ids);
            }
            None => self.prisms.overlapping_into(x, x, &mut scratch.ids),
        }
        for &t in &scratch.ids {
            if let Some(b) = &best {
                // A triangle farther from x than the best |d| cannot hold a better solution
                // (its box first, as a cheap lower bound).
                if t == b.triangle || self.farther_than(x, t, self.reach(b.d)) {
                    continue;
                }
            }
            self.consider(x, t, &mut best);
        }
        let p = best.unwrap_or_else(|| {
            let q = closest.unwrap_or_else(|| self.surface.closest_point(x).expect("control has triangles"));
            self.fallback(x, q.triangle, q.barycentric)
        });
        scratch.hint = Some(p.triangle);
        p
    }

    /// Does the point y = (triangle t's point at alpha, beta, d) map back to base point `p`,
    /// i.e. does no other normal-volume hold y with a smaller |d| (ties to the smaller index)
    /// at a base point away from p? The fold test's question, answered without a full search:
    /// t's own solution is the seed, and the first better solution elsewhere ends it.
    pub fn maps_back(
        &self,
        y: DVec3,
        t: u32,
        d: f64,
        p: DVec3,
        same_point: f64,
        scratch: &mut Scratch,
    ) -> bool {
        scratch.ids.clear();
        let r = DVec3::splat(self.reach(d));
        self.box_bvh.overlapping_into(y - r, y + r, &mut scratch.ids);
        let mut back = true;
        for &u in &scratch.ids {
            // t itself too: beyond a focal point its own normal-volume holds y twice.
            if self.farther_than(y, u, self.reach(d)) {
                continue;
            }
            let c = &self.corners[u as usize];
            solve_triangle(y, c, self.limit, self.reach(d), self.tol, |alpha, beta, e| {
                let wins = e.abs() < d.abs() || (e.abs() == d.abs() && u < t);
                if wins && c.base(alpha, beta).distance(p) > same_point {
                    back = false;
                }
            });
            if !back {
                return false;
            }
        }
        true
    }

    /// The closest point on the control surface, with d along the interpolated normal there,
    /// so rebuilding lands on the line through x's projection.
    fn fallback(&self, x: DVec3, t: u32, w: DVec3) -> PointParam {
        let c = &self.corners[t as usize];
        let normal = c.normal(w.x, w.y);
        let len2 = normal.length_squared();
        let d = if len2 > 0.0 { (x - c.base(w.x, w.y)).dot(normal) / len2 } else { 0.0 };
        PointParam { triangle: t, alpha: w.x, beta: w.y, d, status: PointStatus::Outside }
    }
}
