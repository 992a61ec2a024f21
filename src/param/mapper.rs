//! The point-to-(r, alpha, beta, d) search over one control mesh.
//!
//! The answer is defined globally (smallest |d| over every normal-volume within the envelope,
//! ties to the smaller triangle index), but found locally. Since |x - p| = |d| |n(alpha, beta)|
//! <= |d| (the interpolated normal is a convex blend of unit normals), a solution with offset
//! d0 on triangle t bounds the search: every better solution lies on a triangle within |d0| of
//! x (up to the barycentric slack and rounding, see `reach` and `slack`).
//!
//! The common case costs one cubic solve and no tree query:
//! 1. Seed: the previous point's triangle when x lies over it (in-plane signed distances to
//!    its edges), else the seed grid's triangle for x's cell, walked across the edges x lies
//!    past; solve there, and when the roots fall outside, step across the edge they point past
//!    (a few times).
//! 2. Certificate: each triangle t stores a clearance, a lower bound on its distance to every
//!    triangle outside its vertex 1-ring. x lies within `near` of t, so when clearance > near +
//!    reach(d0), every better solution is on a 1-ring triangle.
//! 3. The 1-ring: per (t, u) entry, how far u lies beyond each of t's edge planes, so that most
//!    entries (usually all at once, via the per-plane minimum) are dismissed by three additions
//!    per point; the survivors face a cheap hull test of u's normal-volume before being solved.
//!
//! Otherwise (no seed solves, or the certificate fails) the search falls back to the closest
//! triangle and a tree query over every triangle box within reach, and with no solution at all,
//! every prism box of the envelope containing x. Seeds change the work done, never the result:
//! each pruning step is a lower bound on a distance that a winning solution cannot exceed.

use std::sync::OnceLock;

use glam::{DVec3, UVec3};
use rayon::prelude::*;

use super::cubic;
use super::{PointParam, PointStatus};
use crate::mesh::{Mesh, vertex_rings};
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

/// Every solution (alpha, beta, d) of eq 6 on one triangle with |d| <= limit and barycentrics
/// in [-tol, 1 + tol], passed to `found`; those with |d| > within may be skipped.
pub(crate) fn solve_triangle(
    x: DVec3,
    c: &Corners,
    limit: f64,
    within: f64,
    tol: f64,
    found: impl FnMut(f64, f64, f64),
) {
    solve_prepared(x, c, &Prepared::new(c), limit, within, tol, found)
}

/// The parts of `solve_triangle`'s arithmetic that do not depend on x, computed once per
/// triangle by exactly the same operations, so that `solve_prepared` gives the same bits.
#[derive(Clone, Copy)]
pub(crate) struct Prepared {
    /// n1 x n2, and det(n0, n1, n2) = n0 . (n1 x n2): the cubic's leading coefficient.
    n12: DVec3,
    k3: f64,
    /// The root tolerance: 1e-12 of the longer edge at corner 0.
    root_tol: f64,
}

impl Prepared {
    pub fn new(c: &Corners) -> Prepared {
        let (v, n) = (c.v, c.n);
        let n12 = n[1].cross(n[2]);
        let scale = (v[1] - v[0]).length().max((v[2] - v[0]).length()).max(1e-300);
        Prepared { n12, k3: n[0].dot(n12), root_tol: 1e-12 * scale }
    }
}

/// `solve_triangle` with the triangle's x-independent parts precomputed: bit-identical.
#[inline]
pub(crate) fn solve_prepared(
    x: DVec3,
    c: &Corners,
    pre: &Prepared,
    limit: f64,
    within: f64,
    tol: f64,
    mut found: impl FnMut(f64, f64, f64),
) {
    solve_probing(x, c, pre, limit, within, tol, |a, b, d, inside| {
        if inside {
            found(a, b, d)
        }
    })
}

/// As `solve_prepared`, also passing the roots whose barycentrics fall outside (inside =
/// false), nearest d = 0 first: they tell which way x lies off the triangle.
#[inline]
pub(crate) fn solve_probing(
    x: DVec3,
    c: &Corners,
    pre: &Prepared,
    limit: f64,
    within: f64,
    tol: f64,
    mut root: impl FnMut(f64, f64, f64, bool),
) {
    let (k, u) = cubic_of(x, c, pre);
    cubic::roots_nearest(k, -limit, limit, pre.root_tol, within, |d| {
        let Some((a, b)) = barycentric_at(&u, &c.n, d) else {
            return false;
        };
        let g = 1.0 - a - b;
        let inside = a >= -tol && b >= -tol && g >= -tol;
        root(a, b, d, inside);
        inside
    });
}

/// Eq 6 on one triangle without barycentric bounds (its extended normal-volume, used where a
/// detail triangle straddles control triangles): the root with |d| <= limit nearest `near`,
/// with its (alpha, beta); None if no root is in the envelope. The cubic is re-expanded about
/// `near`, so only the pieces of the envelope nearest it are searched.
pub(crate) fn solve_extended(
    x: DVec3,
    c: &Corners,
    pre: &Prepared,
    limit: f64,
    near: f64,
) -> Option<(f64, f64, f64)> {
    let (k, u) = cubic_of(x, c, pre);
    let s = near.clamp(-limit, limit);
    // Taylor coefficients at s: p(s), p'(s), p''(s)/2, k3.
    let shifted = [
        k[0] + s * (k[1] + s * (k[2] + s * k[3])),
        k[1] + s * (2.0 * k[2] + 3.0 * s * k[3]),
        k[2] + 3.0 * s * k[3],
        k[3],
    ];
    let mut best = None;
    cubic::roots_nearest(shifted, -limit - s, limit - s, pre.root_tol, f64::INFINITY, |e| {
        let d = s + e;
        match barycentric_at(&u, &c.n, d) {
            Some((a, b)) => {
                // Later roots come only as near or nearer (roots_nearest narrows its bound);
                // on a tie the first stays.
                if best.is_none_or(|(_, _, bd): (f64, f64, f64)| (d - s).abs() < (bd - s).abs()) {
                    best = Some((a, b, d));
                }
                true
            }
            None => false,
        }
    });
    best
}

/// The cubic det[u_i + d n_i] = 0 of eq 6 for x (u_i = v_i - x), coefficients from d^0 up.
#[inline]
fn cubic_of(x: DVec3, c: &Corners, pre: &Prepared) -> ([f64; 4], [DVec3; 3]) {
    let (v, n) = (c.v, c.n);
    let u = [v[0] - x, v[1] - x, v[2] - x];
    // det(a, b, c) = a . (b x c), expanded in powers of d.
    let (u12, n1u2, u1n2) = (u[1].cross(u[2]), n[1].cross(u[2]), u[1].cross(n[2]));
    let k = [
        u[0].dot(u12),
        n[0].dot(u12) + u[0].dot(n1u2) + u[0].dot(u1n2),
        n[0].dot(n1u2) + n[0].dot(u1n2) + u[0].dot(pre.n12),
        pre.k3,
    ];
    (k, u)
}

/// x's barycentrics (alpha, beta) in the offset triangle T(d) (None when T(d) is degenerate).
#[inline]
fn barycentric_at(u: &[DVec3; 3], n: &[DVec3; 3], d: f64) -> Option<(f64, f64)> {
    let p = [u[0] + n[0] * d, u[1] + n[1] * d, u[2] + n[2] * d];
    let nn = (p[1] - p[0]).cross(p[2] - p[0]);
    let area2 = nn.length_squared();
    if area2 <= 0.0 || !area2.is_finite() {
        return None;
    }
    Some((p[1].cross(p[2]).dot(nn) / area2, p[2].cross(p[0]).dot(nn) / area2))
}

/// Is (d, t) a better candidate than the current best? Smallest |d|, then smallest t.
pub(crate) fn better(d: f64, t: u32, best: &Option<PointParam>) -> bool {
    match best {
        None => true,
        Some(b) => d.abs() < b.d.abs() || (d.abs() == b.d.abs() && t < b.triangle),
    }
}

/// No triangle (a border edge's missing neighbour, an empty grid cell).
const NONE: u32 = u32::MAX;
/// Walk steps from the previous point's triangle before trying the seed grid (0: only when x
/// lies over it; on a jump the grid is the better start), and from the seed grid's triangle.
const HINT_STEPS: usize = 0;
const GRID_STEPS: usize = 6;
/// Solves on the seed and on the neighbours its roots point to, before the slow path.
const PROBE_STEPS: usize = 3;

/// A triangle's planes: its unit normal n with n . y = on on the triangle, and per edge e
/// (facing corner e) the unit in-plane outward normal m_e with m_e . y <= om_e on the
/// triangle. All zero for a degenerate triangle (which then bounds nothing).
#[derive(Clone, Copy)]
struct Planes {
    n: DVec3,
    on: f64,
    m: [DVec3; 3],
    om: [f64; 3],
}

impl Planes {
    fn new(c: &Corners) -> Planes {
        let v = c.v;
        let n = (v[1] - v[0]).cross(v[2] - v[0]).normalize_or_zero();
        let m: [DVec3; 3] = std::array::from_fn(|i| {
            let (a, b) = (v[(i + 1) % 3], v[(i + 2) % 3]);
            let m = (b - a).cross(n).normalize_or_zero();
            if m.dot(v[i] - a) > 0.0 { -m } else { m }
        });
        let om = std::array::from_fn(|i| m[i].dot(v[(i + 1) % 3]).max(m[i].dot(v[(i + 2) % 3])));
        Planes { n, on: n.dot(v[0]), m, om }
    }

    /// Signed distances of x's in-plane position inside each edge (all >= 0: inside).
    #[inline]
    fn inside(&self, x: DVec3) -> [f64; 3] {
        [self.om[0] - self.m[0].dot(x), self.om[1] - self.m[1].dot(x), self.om[2] - self.m[2].dot(x)]
    }

    /// A lower bound on the distance from this triangle to the triangle w: how far w lies
    /// wholly beyond one of the planes bounding this triangle (0 when none separates).
    fn gap(&self, w: &[DVec3; 3]) -> f64 {
        let h = w.map(|p| self.n.dot(p) - self.on);
        let mut g = h[0].min(h[1]).min(h[2]).max(-h[0].max(h[1]).max(h[2])).max(0.0);
        for e in 0..3 {
            let h = w.map(|p| self.m[e].dot(p) - self.om[e]);
            g = g.max(h[0].min(h[1]).min(h[2]));
        }
        g
    }
}

/// Per triangle t: its planes, and the bounds used on the fast path.
struct Local {
    planes: Planes,
    /// The hull of t's normal-volume for |d| <= D (the corners v_i +- D n_i) lies in
    /// m_e . y <= om_e + D mu[e] and |n . y - on| <= D mu_n: mu the largest |m_e . n_i|,
    /// mu_n the largest |n . n_i| over the corners.
    mu: [f64; 3],
    mu_n: f64,
    /// Per edge plane e, the smallest ring bound (see `Mapper::ring_bounds`) among the 1-ring
    /// entries that lie farthest beyond e: when ring_min[e] + (om_e - m_e . x) > reach for
    /// every e, no 1-ring triangle can hold a better solution.
    ring_min: [f64; 3],
    /// A lower bound on the distance from t to every triangle outside its 1-ring, less the
    /// rounding margin, capped at half t's longest edge (the search for it stops there; the
    /// triangles just outside the ring usually lie about that far).
    clearance: f64,
    /// How far a solution's base point may lie outside t (barycentrics down to -tol, the root
    /// off by its tolerance), plus the rounding margin.
    slack: f64,
}

/// A uniform grid over the control's box: per cell, the triangle whose centroid is nearest the
/// cell's centre among those whose box meets the cell, or NONE.
struct SeedGrid {
    origin: DVec3,
    inv_cell: f64,
    dims: UVec3,
    cells: Vec<u32>,
}

impl SeedGrid {
    fn new(corners: &[Corners]) -> SeedGrid {
        let empty = SeedGrid { origin: DVec3::ZERO, inv_cell: 0.0, dims: UVec3::ZERO, cells: Vec::new() };
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        let mut edges = 0.0;
        for c in corners {
            lo = lo.min(c.v[0].min(c.v[1]).min(c.v[2]));
            hi = hi.max(c.v[0].max(c.v[1]).max(c.v[2]));
            edges += (c.v[1] - c.v[0]).length() + (c.v[2] - c.v[1]).length() + (c.v[0] - c.v[2]).length();
        }
        if corners.is_empty() || !(lo.is_finite() && hi.is_finite()) {
            return empty;
        }
        // Cells about one mean edge long, at most ~32 per triangle.
        let extent = hi - lo;
        let mut cell = (edges / (3 * corners.len()) as f64).max(extent.max_element() * 1e-4);
        let max_cells = 32.0 * corners.len() as f64 + 64.0;
        while cell > 0.0 && cell.is_finite() && ((extent / cell).floor() + 1.0).element_product() > max_cells
        {
            cell *= 1.25;
        }
        if !(cell > 0.0 && cell.is_finite()) {
            return empty;
        }
        let dims = ((extent / cell).floor() + 1.0).as_uvec3();
        let inv_cell = 1.0 / cell;
        let at = |c: UVec3| (c.z as usize * dims.y as usize + c.y as usize) * dims.x as usize + c.x as usize;
        let index =
            |p: DVec3| ((p - lo) * inv_cell).floor().clamp(DVec3::ZERO, (dims - 1).as_dvec3()).as_uvec3();
        let n = dims.x as usize * dims.y as usize * dims.z as usize;
        let mut cells = vec![NONE; n];
        let mut score = vec![f64::INFINITY; n];
        for (t, c) in corners.iter().enumerate() {
            let centroid = (c.v[0] + c.v[1] + c.v[2]) / 3.0;
            let (a, b) = (index(c.v[0].min(c.v[1]).min(c.v[2])), index(c.v[0].max(c.v[1]).max(c.v[2])));
            for k in a.z..=b.z {
                for j in a.y..=b.y {
                    for i in a.x..=b.x {
                        let cell_at = UVec3::new(i, j, k);
                        let d = (lo + (cell_at.as_dvec3() + 0.5) * cell).distance_squared(centroid);
                        let slot = at(cell_at);
                        if d < score[slot] {
                            score[slot] = d;
                            cells[slot] = t as u32;
                        }
                    }
                }
            }
        }
        SeedGrid { origin: lo, inv_cell, dims, cells }
    }

    /// The triangle for x's cell, if x's cell is near the surface.
    fn seed(&self, x: DVec3) -> Option<u32> {
        let c = ((x - self.origin) * self.inv_cell).floor();
        if !(c.cmpge(DVec3::ZERO).all() && c.cmplt(self.dims.as_dvec3()).all()) {
            return None;
        }
        let (i, j, k) = (c.x as usize, c.y as usize, c.z as usize);
        let t = self.cells[(k * self.dims.y as usize + j) * self.dims.x as usize + i];
        (t != NONE).then_some(t)
    }
}

/// Per triangle, the other triangles sharing a vertex with it (CSR, ascending).
fn triangle_rings(triangles: &[[u32; 3]], ring_start: &[u32], ring: &[u32]) -> (Vec<u32>, Vec<u32>) {
    let rings: Vec<Vec<u32>> = triangles
        .par_iter()
        .enumerate()
        .with_min_len(256)
        .map(|(t, tri)| {
            let mut buf = Vec::with_capacity(24);
            for &v in tri {
                buf.extend_from_slice(
                    &ring[ring_start[v as usize] as usize..ring_start[v as usize + 1] as usize],
                );
            }
            buf.sort_unstable();
            buf.dedup();
            buf.retain(|&u| u as usize != t);
            buf
        })
        .collect();
    let mut start = Vec::with_capacity(triangles.len() + 1);
    start.push(0u32);
    let mut out = Vec::with_capacity(rings.iter().map(Vec::len).sum());
    for r in &rings {
        out.extend_from_slice(r);
        start.push(out.len() as u32);
    }
    (start, out)
}

/// f64 to f32, rounded down (a lower bound stays one).
fn f32_down(x: f64) -> f32 {
    let f = x as f32;
    if f as f64 > x { f.next_down() } else { f }
}

pub(crate) struct Mapper {
    pub corners: Vec<Corners>,
    prepared: Vec<Prepared>,
    local: Vec<Local>,
    /// Triangle boxes, grown by the barycentric slack (by at most `pad_max`).
    boxes: Vec<(DVec3, DVec3)>,
    pad_max: f64,
    /// Normal-volume bounds for |d| <= limit, built when first needed (a point no seed solves).
    prisms: OnceLock<BoxBvh>,
    surface: TriangleBvh,
    /// Triangles around each vertex (CSR).
    ring_start: Vec<u32>,
    ring: Vec<u32>,
    /// Per triangle t, its 1-ring: the other triangles sharing a vertex with t (CSR,
    /// ascending), and per entry (t, u) and edge plane e of t, min over u's corners w of
    /// m_e . w - om_e, less u's slack, rounded down: x is at least that plus om_e - m_e . x
    /// from anywhere a solution on u can lie.
    tri_ring_start: Vec<u32>,
    tri_ring: Vec<u32>,
    ring_bounds: Vec<[f32; 3]>,
    /// Per triangle, the neighbour across the edge facing each corner (NONE on a border).
    adjacent: Vec<[u32; 3]>,
    grid: SeedGrid,
    slack_max: f64,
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
        let triangles = control.triangles().to_vec();
        let boxes: Vec<(DVec3, DVec3)> = corners
            .iter()
            .map(|c| grow(c.v[0].min(c.v[1]).min(c.v[2]), c.v[0].max(c.v[1]).max(c.v[2]), tol))
            .collect();
        // How far the grown boxes reach past the triangles' own (twice, for rounding room).
        let pad_max = 2.0
            * corners.iter().zip(&boxes).fold(0.0f64, |m, (c, &(glo, ghi))| {
                let (lo, hi) = (c.v[0].min(c.v[1]).min(c.v[2]), c.v[0].max(c.v[1]).max(c.v[2]));
                m.max((lo - glo).max(ghi - hi).max_element())
            });
        let surface = TriangleBvh::from_mesh(control);
        let (ring_start, ring) = vertex_rings(&triangles, control.vertex_count());
        let (tri_ring_start, tri_ring) = triangle_rings(&triangles, &ring_start, &ring);
        let ring_of = |t: usize| &tri_ring[tri_ring_start[t] as usize..tri_ring_start[t + 1] as usize];

        // Rounding room for distances measured in the control's coordinates.
        let (lo, hi) = boxes.iter().fold((DVec3::ZERO, DVec3::ZERO), |(a, b), &(l, h)| (a.min(l), b.max(h)));
        let margin = 1e-9 * (lo.abs().max(hi.abs()).max_element() + (hi - lo).length());
        let diameter = |c: &Corners| {
            (c.v[1] - c.v[0]).length().max((c.v[2] - c.v[1]).length()).max((c.v[0] - c.v[2]).length())
        };
        let slack: Vec<f64> =
            corners.par_iter().map(|c| (8.0 * tol + 1e-10) * diameter(c) + margin).collect();
        let slack_max = slack.iter().fold(0.0f64, |m, &s| m.max(s));
        let planes: Vec<Planes> = corners.par_iter().map(Planes::new).collect();

        // Per triangle, in parallel: the clearance, by branch and bound over the tree, nearest
        // first, with two lower bounds on the distance between triangles t and u (their boxes'
        // gap, and the gap across any plane bounding one of them); the 1-ring bounds; the rest.
        let per_triangle: Vec<(Local, Vec<[f32; 3]>)> = (0..corners.len())
            .into_par_iter()
            .with_min_len(64)
            .map(|t| {
                let (c, p, (lo, hi), ring) = (&corners[t], &planes[t], boxes[t], ring_of(t));
                let gap2 = |ul: DVec3, uh: DVec3| (ul - hi).max(lo - uh).max(DVec3::ZERO).length_squared();
                let cap = 0.5 * diameter(c);
                let clear2 = surface.branch_and_bound(cap * cap, gap2, |u, clear2| {
                    if u as usize == t || ring.binary_search(&u).is_ok() {
                        return clear2;
                    }
                    let (ul, uh) = boxes[u as usize];
                    let g2 = gap2(ul, uh);
                    if g2 >= clear2 {
                        return clear2;
                    }
                    let g = p.gap(&corners[u as usize].v).max(planes[u as usize].gap(&c.v));
                    clear2.min(g2.max(g * g))
                });
                let bounds: Vec<[f32; 3]> = ring
                    .iter()
                    .map(|&u| {
                        std::array::from_fn(|e| {
                            let h = corners[u as usize].v.map(|w| p.m[e].dot(w) - p.om[e]);
                            f32_down(h[0].min(h[1]).min(h[2]) - slack[u as usize])
                        })
                    })
                    .collect();
                // Each ring entry counts on the plane it lies farthest beyond.
                let mut ring_min = [f64::INFINITY; 3];
                for h in &bounds {
                    let e = if h[0] >= h[1] && h[0] >= h[2] {
                        0
                    } else if h[1] >= h[2] {
                        1
                    } else {
                        2
                    };
                    ring_min[e] = ring_min[e].min(h[e] as f64);
                }
                let mu_of = |a: DVec3| c.n.iter().fold(0.0f64, |m, n| m.max(a.dot(*n).abs()));
                let local = Local {
                    planes: *p,
                    mu: p.m.map(mu_of),
                    mu_n: mu_of(p.n),
                    ring_min,
                    clearance: (clear2.sqrt() - margin).max(0.0),
                    slack: slack[t],
                };
                (local, bounds)
            })
            .collect();
        let mut ring_bounds = Vec::with_capacity(tri_ring.len());
        let local = per_triangle
            .into_iter()
            .map(|(local, bounds)| {
                ring_bounds.extend_from_slice(&bounds);
                local
            })
            .collect();
        let adjacent = triangles
            .par_iter()
            .enumerate()
            .with_min_len(256)
            .map(|(t, tri)| {
                std::array::from_fn(|i| {
                    let (a, b) = (tri[(i + 1) % 3] as usize, tri[(i + 2) % 3] as usize);
                    let rb = &ring[ring_start[b] as usize..ring_start[b + 1] as usize];
                    ring[ring_start[a] as usize..ring_start[a + 1] as usize]
                        .iter()
                        .copied()
                        .filter(|&u| u as usize != t && rb.contains(&u))
                        .min()
                        .unwrap_or(NONE)
                })
            })
            .collect();
        Mapper {
            prepared: corners.iter().map(Prepared::new).collect(),
            grid: SeedGrid::new(&corners),
            local,
            boxes,
            pad_max,
            prisms: OnceLock::new(),
            surface,
            corners,
            ring_start,
            ring,
            tri_ring_start,
            tri_ring,
            ring_bounds,
            adjacent,
            slack_max,
            triangles,
            limit,
            tol,
        }
    }

    /// The prism BVH: every triangle's normal-volume box for |d| <= limit.
    fn prisms(&self) -> &BoxBvh {
        self.prisms.get_or_init(|| {
            let boxes: Vec<(DVec3, DVec3)> = self
                .corners
                .iter()
                .map(|c| {
                    let mut lo = DVec3::splat(f64::INFINITY);
                    let mut hi = DVec3::splat(f64::NEG_INFINITY);
                    for i in 0..3 {
                        for s in [-self.limit, self.limit] {
                            lo = lo.min(c.v[i] + c.n[i] * s);
                            hi = hi.max(c.v[i] + c.n[i] * s);
                        }
                    }
                    grow(lo, hi, self.tol)
                })
                .collect();
            BoxBvh::new(&boxes)
        })
    }

    /// x's parameters: the normal-volume solution with the smallest |d|, or the fallback.
    pub fn map(&self, x: DVec3, scratch: &mut Scratch) -> PointParam {
        let p = self.search(x, scratch);
        scratch.hint = Some(p.triangle);
        p
    }

    fn search(&self, x: DVec3, scratch: &mut Scratch) -> PointParam {
        let mut best = None;
        if let Some(seed) = self.seed(x, scratch.hint) {
            // When the seed's roots fall outside it, step across the edge they point past.
            let mut t = seed;
            for _ in 0..PROBE_STEPS {
                let off = self.consider_probing(x, t, &mut best);
                if best.is_some() {
                    break;
                }
                match off.map(|corner| self.adjacent[t as usize][corner]) {
                    Some(n) if n != NONE => t = n,
                    _ => break,
                }
            }
            // The common case: the seed solves and every competitor lies in its 1-ring.
            if let Some(b) = best
                && self.ring_suffices(x, &b)
            {
                self.search_ring(x, b.triangle, &mut best);
                return best.expect("seeded");
            }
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
                return self.fallback(x, q.triangle, q.barycentric);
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
        if let Some(b) = best
            && self.ring_suffices(x, &b)
        {
            self.search_ring(x, b.triangle, &mut best);
            return best.expect("seeded");
        }
        scratch.ids.clear();
        match best {
            Some(b) => {
                // Any better solution lies within reach of x (see the module comment).
                let r = DVec3::splat(self.reach(b.d) + self.slack_max + self.pad_max);
                self.surface.overlapping_into(x - r, x + r, &mut scratch.ids);
            }
            None => self.prisms().overlapping_into(x, x, &mut scratch.ids),
        }
        for &t in &scratch.ids {
            if let Some(b) = &best
                && (t == b.triangle || self.beyond(x, t, b.d))
            {
                continue;
            }
            self.consider(x, t, &mut best);
        }
        best.unwrap_or_else(|| {
            let q = closest.unwrap_or_else(|| self.surface.closest_point(x).expect("control has triangles"));
            self.fallback(x, q.triangle, q.barycentric)
        })
    }

    /// A triangle likely to hold x: the hint, walked a few steps, else the seed grid's, walked.
    fn seed(&self, x: DVec3, hint: Option<u32>) -> Option<u32> {
        if let Some(h) = hint {
            let (t, inside) = self.walk(x, h, HINT_STEPS);
            if inside {
                return Some(t);
            }
        }
        match self.grid.seed(x) {
            Some(g) => Some(self.walk(x, g, GRID_STEPS).0),
            None => hint,
        }
    }

    /// From triangle `start`, steps across the edge x lies farthest past (in-plane) while it
    /// lies outside, at most `steps` times; also says whether x ended inside.
    fn walk(&self, x: DVec3, start: u32, steps: usize) -> (u32, bool) {
        let mut t = start;
        for _ in 0..=steps {
            let s = self.local[t as usize].planes.inside(x);
            let e = if s[0] <= s[1] && s[0] <= s[2] {
                0
            } else if s[1] <= s[2] {
                1
            } else {
                2
            };
            if s[e] >= 0.0 {
                return (t, true);
            }
            match self.adjacent[t as usize][e] {
                NONE => return (t, false),
                n => t = n,
            }
        }
        (t, false)
    }

    /// Does every triangle that could beat b (a solution on t = b.triangle) lie in t's 1-ring?
    /// x is within `near` of t, so a triangle outside the ring is at least clearance - near
    /// from x: beyond reach when that exceeds reach(d) plus any triangle's slack.
    fn ring_suffices(&self, x: DVec3, b: &PointParam) -> bool {
        let (t, l) = (b.triangle as usize, &self.local[b.triangle as usize]);
        let near = x.distance(self.corners[t].base(b.alpha, b.beta)) + l.slack;
        l.clearance > near + self.reach(b.d) + self.slack_max
    }

    /// The best solution over t's 1-ring, given that `best` (on t) is certified by
    /// `ring_suffices`.
    fn search_ring(&self, x: DVec3, t: u32, best: &mut Option<PointParam>) {
        let l = &self.local[t as usize];
        let s = l.planes.inside(x);
        let mut d = best.as_ref().expect("a certified seed").d;
        let mut r = self.reach(d);
        // x deep inside t: every ring triangle lies beyond reach across one of t's planes.
        let q = &l.ring_min;
        if q[0] + s[0] > r && q[1] + s[1] > r && q[2] + s[2] > r {
            return;
        }
        let entries = self.tri_ring_start[t as usize] as usize..self.tri_ring_start[t as usize + 1] as usize;
        for (&u, h) in self.tri_ring[entries.clone()].iter().zip(&self.ring_bounds[entries]) {
            // A plane of t with u wholly beyond it, farther from x than reach: u cannot win.
            if h[0] as f64 + s[0] > r || h[1] as f64 + s[1] > r || h[2] as f64 + s[2] > r {
                continue;
            }
            if self.beyond(x, u, d) {
                continue;
            }
            self.consider(x, u, best);
            d = best.as_ref().expect("a certified seed").d;
            r = self.reach(d);
        }
    }

    /// Can triangle u hold no solution with |e| <= |d|? True when x lies outside u's grown box
    /// by more than reach(d), outside the hull of u's normal-volume for |e| <= |d|, or farther
    /// than reach(d) from u, each with u's slack.
    fn beyond(&self, x: DVec3, u: u32, d: f64) -> bool {
        let l = &self.local[u as usize];
        let r = self.reach(d) + l.slack;
        let (lo, hi) = self.boxes[u as usize];
        if (lo - x).max(x - hi).max(DVec3::ZERO).length_squared() > r * r {
            return true;
        }
        // Barycentrics down to -tol reach 2 tol (diameter + 2 |d|) past the hull; the
        // diameter part is in the slack.
        let (p, d) = (&l.planes, d.abs());
        let spill = 4.0 * self.tol * d + l.slack;
        if (p.n.dot(x) - p.on).abs() > d * l.mu_n + spill
            || p.m[0].dot(x) - p.om[0] > d * l.mu[0] + spill
            || p.m[1].dot(x) - p.om[1] > d * l.mu[1] + spill
            || p.m[2].dot(x) - p.om[2] > d * l.mu[2] + spill
        {
            return true;
        }
        let c = &self.corners[u as usize];
        x.distance(closest_point_on_triangle(x, c.v[0], c.v[1], c.v[2]).0) > r
    }

    fn consider(&self, x: DVec3, t: u32, best: &mut Option<PointParam>) {
        // Only roots that could beat the current best matter.
        let within = best.map_or(self.limit, |b| self.reach(b.d));
        let (c, pre) = (&self.corners[t as usize], &self.prepared[t as usize]);
        solve_prepared(x, c, pre, self.limit, within, self.tol, |alpha, beta, d| {
            if better(d, t, best) {
                *best = Some(PointParam { triangle: t, alpha, beta, d, status: PointStatus::Mapped });
            }
        });
    }

    /// As `consider`; when t gives no solution, also the corner whose barycentric is most
    /// negative at the root nearest d = 0 (x lies past the edge facing it).
    fn consider_probing(&self, x: DVec3, t: u32, best: &mut Option<PointParam>) -> Option<usize> {
        let within = best.map_or(self.limit, |b| self.reach(b.d));
        let (c, pre) = (&self.corners[t as usize], &self.prepared[t as usize]);
        let mut off = None;
        solve_probing(x, c, pre, self.limit, within, self.tol, |alpha, beta, d, inside| {
            if inside {
                if better(d, t, best) {
                    *best = Some(PointParam { triangle: t, alpha, beta, d, status: PointStatus::Mapped });
                }
            } else if off.is_none() {
                let g = 1.0 - alpha - beta;
                off = Some(if alpha <= beta && alpha <= g {
                    0
                } else if beta <= g {
                    1
                } else {
                    2
                });
            }
        });
        off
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
        // Every triangle whose grown box is within reach (and a few more, dropped below).
        let r = DVec3::splat(self.reach(d) + self.pad_max);
        self.surface.overlapping_into(y - r, y + r, &mut scratch.ids);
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

/// A box grown by the barycentric slack (8 tol of its largest extent).
fn grow(lo: DVec3, hi: DVec3, tol: f64) -> (DVec3, DVec3) {
    let pad = DVec3::splat((hi - lo).max_element() * tol * 8.0);
    (lo - pad, hi + pad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::topology::tests::torus;
    use crate::sampling::{splitmix, unit};
    use crate::spatial::triangle_triangle_distance;
    use glam::Vec3;

    struct Rng(u64);
    impl Rng {
        fn f(&mut self) -> f64 {
            self.0 = splitmix(self.0);
            unit(self.0)
        }
        fn v(&mut self, s: f64) -> DVec3 {
            DVec3::new(self.f() * 2.0 - 1.0, self.f() * 2.0 - 1.0, self.f() * 2.0 - 1.0) * s
        }
    }

    /// `solve_triangle` as it was first written (the definition `solve_prepared` must match).
    fn reference_solve(
        x: DVec3,
        c: &Corners,
        limit: f64,
        within: f64,
        tol: f64,
        mut found: impl FnMut(f64, f64, f64),
    ) {
        let det = |a: DVec3, b: DVec3, c: DVec3| a.dot(b.cross(c));
        let (v, n) = (c.v, c.n);
        let u = [v[0] - x, v[1] - x, v[2] - x];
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

    #[test]
    fn prepared_solves_are_bit_identical_to_the_definition() {
        let mut rng = Rng(1);
        let mut solutions = 0;
        for i in 0..20_000 {
            let v = [rng.v(1.0), rng.v(1.0), rng.v(1.0)];
            // Nearly parallel normals half the time (lower-degree equations), random else.
            let base = rng.v(1.0).normalize_or(DVec3::Z);
            let n = std::array::from_fn(|_| {
                let s = if i % 2 == 0 { 0.05 } else { 1.0 };
                (base + rng.v(s)).normalize_or(DVec3::Z)
            });
            let c = Corners { v, n };
            let x = (v[0] + v[1] + v[2]) / 3.0 + rng.v(0.8);
            let (limit, within) = (0.1 + rng.f(), if i % 3 == 0 { f64::INFINITY } else { rng.f() });
            let mut a = Vec::new();
            reference_solve(x, &c, limit, within, 1e-9, |p, q, d| a.push([p, q, d].map(f64::to_bits)));
            let mut b = Vec::new();
            solve_triangle(x, &c, limit, within, 1e-9, |p, q, d| b.push([p, q, d].map(f64::to_bits)));
            let mut probed = Vec::new();
            solve_probing(x, &c, &Prepared::new(&c), limit, within, 1e-9, |p, q, d, inside| {
                if inside {
                    probed.push([p, q, d].map(f64::to_bits))
                }
            });
            assert_eq!(a, b);
            assert_eq!(a, probed);
            solutions += a.len();
        }
        assert!(solutions > 1000, "{solutions}");
    }

    /// Every (r, alpha, beta, d) by trying every triangle: smallest |d|, then smallest index.
    fn exhaustive(corners: &[Corners], x: DVec3, limit: f64, tol: f64) -> Option<PointParam> {
        let mut best: Option<PointParam> = None;
        for (t, c) in corners.iter().enumerate() {
            solve_triangle(x, c, limit, limit, tol, |alpha, beta, d| {
                if best.is_none_or(|b| d.abs() < b.d.abs()) {
                    best =
                        Some(PointParam { triangle: t as u32, alpha, beta, d, status: PointStatus::Mapped });
                }
            });
        }
        best
    }

    /// Two bumpy sheets 0.03 apart (close triangles that share no vertex) and a torus.
    fn controls() -> Vec<Mesh> {
        let a = crate::metro::tests::grid(12, |x, y| 0.02 * (9.0 * x).sin() * (7.0 * y).cos());
        let mut p: Vec<Vec3> = a.positions().to_vec();
        let mut t = a.triangles().to_vec();
        let off = p.len() as u32;
        p.extend(a.positions().iter().map(|q| *q + Vec3::new(0.013, -0.021, 0.03)));
        t.extend(a.triangles().iter().map(|f| f.map(|i| i + off)));
        vec![Mesh::new(p, t).unwrap(), torus(20, 10)]
    }

    #[test]
    fn the_fast_paths_give_the_exhaustive_answer_in_any_order() {
        for (k, control) in controls().into_iter().enumerate() {
            let (lo, hi) = control.bbox();
            let (lo, hi) = (lo - 0.2, hi + 0.2);
            let limit = if k == 0 { 0.05 } else { 0.6 };
            let mapper = Mapper::new(&control, limit, 1e-9);
            let mut rng = Rng(k as u64 + 10);
            // Points anywhere in the grown box (seeds poor or absent), at any height over
            // random triangles (often on or near an edge or corner, where neighbours compete),
            // and small steps from the previous point (seeds good).
            let mut pts = Vec::new();
            let mut x = (lo + hi) * 0.5;
            for i in 0..8000 {
                let c =
                    &mapper.corners[(rng.f() * mapper.corners.len() as f64) as usize % mapper.corners.len()];
                let (a, b) = (rng.f(), rng.f());
                let (a, b) = if a + b > 1.0 { (1.0 - a, 1.0 - b) } else { (a, b) };
                let (a, b) = match i % 4 {
                    0 => (a, 1e-7 * (rng.f() - 0.5)),
                    1 => (1.0 - 1e-7 * rng.f(), 1e-7 * (rng.f() - 0.5)),
                    _ => (a, b),
                };
                x = match i % 25 {
                    0 => lo + (hi - lo) * DVec3::new(rng.f(), rng.f(), rng.f()),
                    1..=12 => c.point(a, b, (rng.f() * 2.0 - 1.0) * limit * 0.9),
                    _ => x + rng.v(0.01),
                };
                pts.push(x);
            }
            let mut scratch = Scratch::default();
            let (mut mapped, mut outside) = (0, 0);
            for x in &pts {
                let got = mapper.map(*x, &mut scratch);
                match exhaustive(&mapper.corners, *x, limit, 1e-9) {
                    Some(e) => {
                        assert_eq!(got, e, "control {k} at {x}");
                        mapped += 1;
                    }
                    None => {
                        assert_eq!(got.status, PointStatus::Outside, "control {k} at {x}");
                        outside += 1;
                    }
                }
            }
            assert!(mapped > 3000 && outside > 50, "control {k}: {mapped} mapped, {outside} outside");
        }
    }

    #[test]
    fn clearances_and_ring_bounds_are_lower_bounds() {
        for control in controls() {
            let mapper = Mapper::new(&control, 0.1, 1e-9);
            let n = mapper.corners.len();
            let mut rng = Rng(5);
            let mut positive = 0;
            for t in 0..n {
                let ring = &mapper.tri_ring
                    [mapper.tri_ring_start[t] as usize..mapper.tri_ring_start[t + 1] as usize];
                let clear = mapper.local[t].clearance;
                positive += (clear > 0.0) as usize;
                for u in 0..n {
                    if u != t && ring.binary_search(&(u as u32)).is_err() {
                        let d = triangle_triangle_distance(&mapper.corners[t].v, &mapper.corners[u].v);
                        assert!(d >= clear, "triangles {t} and {u}: distance {d} < clearance {clear}");
                    }
                }
                // Ring bounds: x's distance to u is at least h_e + (om_e - m_e . x) - slack.
                let c = &mapper.corners[t];
                let entries = mapper.tri_ring_start[t] as usize..mapper.tri_ring_start[t + 1] as usize;
                for _ in 0..20 {
                    let x = c.point(rng.f(), rng.f() * 0.5, rng.f() * 0.1 - 0.05) + rng.v(0.05);
                    let s = mapper.local[t].planes.inside(x);
                    let (q, mut lowest) = (mapper.local[t].ring_min, f64::INFINITY);
                    for (&u, h) in
                        mapper.tri_ring[entries.clone()].iter().zip(&mapper.ring_bounds[entries.clone()])
                    {
                        let w = &mapper.corners[u as usize].v;
                        let dist = x.distance(closest_point_on_triangle(x, w[0], w[1], w[2]).0);
                        let bound = (0..3).map(|e| h[e] as f64 + s[e]).fold(f64::NEG_INFINITY, f64::max);
                        assert!(bound <= dist, "ring entry ({t}, {u}): bound {bound} > distance {dist}");
                        lowest = lowest.min(dist);
                    }
                    let all = (0..3).map(|e| q[e] + s[e]).fold(f64::INFINITY, f64::min);
                    assert!(all <= lowest, "triangle {t}: ring bound {all} > nearest ring distance {lowest}");
                }
            }
            assert!(positive > n / 2, "{positive} of {n} clearances positive");
        }
    }

    #[test]
    fn solutions_never_lie_beyond_their_triangles_bounds() {
        // Every point of a normal-volume with |e| <= |d| (barycentrics down to -tol) passes
        // `beyond` for that d: the hull and distance tests only drop triangles that cannot win.
        for control in controls() {
            let tol = 1e-9;
            let mapper = Mapper::new(&control, 0.2, tol);
            let mut rng = Rng(9);
            for _ in 0..20_000 {
                let u = (rng.f() * mapper.corners.len() as f64) as usize % mapper.corners.len();
                let (a, b) = (rng.f() * (1.0 + 3.0 * tol) - tol, rng.f() * (1.0 + 3.0 * tol) - tol);
                let (a, b) = if a + b > 1.0 + tol { (1.0 - a, 1.0 - b) } else { (a, b) };
                let d = (rng.f() * 2.0 - 1.0) * 0.1;
                let e = d * rng.f().powi(4);
                let x = mapper.corners[u].point(a, b, e);
                assert!(!mapper.beyond(x, u as u32, d), "triangle {u} at ({a}, {b}, {e}) with |d| {d}");
            }
        }
    }
}
