//! Marching tetrahedra: a closed triangle mesh of the zero level set of an implicit function
//! sampled on a regular grid.
//!
//! Every grid cube is split into the six tetrahedra around its main diagonal (corner 0 to
//! corner 7, one per order of the three axes), so every cube face is cut along the diagonal from
//! its lowest to its highest corner and neighbouring cubes' tetrahedra meet face to face. Every
//! tetrahedron edge joins a grid node to a node above it on each axis (one of seven
//! directions), which keys it globally: one vertex per crossed edge, shared by every triangle
//! through it. The cases are derived below from the signs, not read from a table.

use std::collections::HashMap;

use glam::DVec3;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::mesh::Mesh;

/// Grid cells per block side: the unit of the far-from-surface culling.
const BLOCK: usize = 4;
/// Node values exactly zero become this, so the surface never passes through a node.
const NUDGE: f64 = 1e-300;
/// Crossing parameters stay this far (relative to the edge) from the nodes: distinct edges then
/// never give vertices at the same f32 position, and no triangle collapses to a point.
const EDGE_CLAMP: f64 = 1e-3;
/// Most grid nodes accepted (the keys and the per-slab buffers stay in range).
const MAX_NODES: f64 = 4e9;

/// Marching tetrahedra of the zero level set of `f` (negative inside) on a regular grid of cell
/// size `cell` over [min, max]. Triangles are counter-clockwise seen from outside (normals
/// towards positive `f`). The grid's outer layer of nodes counts as outside, so the result is
/// always closed; a surface cut by the box is capped there. Deterministic whatever the thread
/// count.
pub fn mesh_implicit(f: &(dyn Fn(DVec3) -> f64 + Sync), min: DVec3, max: DVec3, cell: f64) -> Result<Mesh> {
    mesh_grid(f, min, max, cell, None)
}

/// What lets [`mesh_implicit_culled`] skip grid blocks far from the surface: a function
/// `distance` with `|distance(p) - distance(q)| <= lipschitz |p - q|` and
/// `|f(p) - distance(p)| <= slack` everywhere (`distance` may be `f` itself with slack 0, or a
/// cheaper base shape that `f` perturbs by at most `slack`).
#[derive(Clone, Copy)]
pub struct Cull<'a> {
    pub distance: &'a (dyn Fn(DVec3) -> f64 + Sync),
    pub lipschitz: f64,
    pub slack: f64,
}

/// [`mesh_implicit`] skipping the blocks of 4^3 cells whose centre value under `cull` proves
/// that `f` keeps one sign over them. The result is the mesh [`mesh_implicit`] gives, bit for
/// bit, when the bounds hold.
pub fn mesh_implicit_culled(
    f: &(dyn Fn(DVec3) -> f64 + Sync),
    cull: &Cull,
    min: DVec3,
    max: DVec3,
    cell: f64,
) -> Result<Mesh> {
    if !(cull.lipschitz.is_finite() && cull.lipschitz > 0.0 && cull.slack.is_finite() && cull.slack >= 0.0) {
        return Err(Error::InvalidArgument(format!(
            "cull bounds must be finite, lipschitz > 0 and slack >= 0, got {} and {}",
            cull.lipschitz, cull.slack
        )));
    }
    mesh_grid(f, min, max, cell, Some(cull))
}

/// A tetrahedron edge inside the cube: the lower corner and the direction bits (corner_hi =
/// corner_lo | dir).
pub(crate) type CubeEdge = (u8, u8);

/// For each of the six tetrahedra and each of the 16 inside/outside patterns of its corners,
/// the triangles as triples of cube edges, oriented outward.
pub(crate) struct Cases {
    pub(crate) tets: [[u8; 4]; 6],
    pub(crate) tris: Vec<Vec<[CubeEdge; 3]>>,
}

/// Corner `c` of the unit cube (bit 0 = x, bit 1 = y, bit 2 = z).
fn corner(c: u8) -> DVec3 {
    DVec3::new((c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64)
}

fn edge_of(a: u8, b: u8) -> CubeEdge {
    let (lo, hi) = if a & b == a { (a, b) } else { (b, a) };
    debug_assert_eq!(lo & hi, lo, "tetrahedron edges join comparable corners");
    (lo, lo ^ hi)
}

impl Cases {
    pub(crate) fn derive() -> Cases {
        // The path 0 -> a -> a|b -> 7 along the axes in each of the 3! orders.
        let mut tets = [[0u8; 4]; 6];
        let orders = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]];
        for (t, o) in orders.iter().enumerate() {
            let a = 1u8 << o[0];
            let b = a | (1u8 << o[1]);
            tets[t] = [0, a, b, 7];
        }
        let mut tris = Vec::with_capacity(6 * 16);
        for tet in &tets {
            for case in 0..16u8 {
                let inside: Vec<u8> = (0..4).filter(|k| case & (1 << k) != 0).map(|k| tet[k]).collect();
                let outside: Vec<u8> = (0..4).filter(|k| case & (1 << k) == 0).map(|k| tet[k]).collect();
                let mut out = Vec::new();
                match (inside.len(), outside.len()) {
                    (1, 3) | (3, 1) => {
                        let (lone, others) =
                            if inside.len() == 1 { (inside[0], &outside) } else { (outside[0], &inside) };
                        out.push([
                            edge_of(lone, others[0]),
                            edge_of(lone, others[1]),
                            edge_of(lone, others[2]),
                        ]);
                    }
                    (2, 2) => {
                        // The crossing points form a cycle around the quad i0-o0, i0-o1, i1-o1, i1-o0.
                        let (i, o) = (&inside, &outside);
                        let q = [
                            edge_of(i[0], o[0]),
                            edge_of(i[0], o[1]),
                            edge_of(i[1], o[1]),
                            edge_of(i[1], o[0]),
                        ];
                        out.push([q[0], q[1], q[2]]);
                        out.push([q[0], q[2], q[3]]);
                    }
                    _ => {}
                }
                // Orient by the edge midpoints: the orientation of a triangle whose corners
                // slide along three fixed tetrahedron edges never degenerates, so it is the same
                // for every crossing position.
                let centroid = |s: &[u8]| s.iter().map(|&c| corner(c)).sum::<DVec3>() / s.len().max(1) as f64;
                let towards_outside = centroid(&outside) - centroid(&inside);
                let mid = |e: CubeEdge| 0.5 * (corner(e.0) + corner(e.0 | e.1));
                for tri in &mut out {
                    let n = (mid(tri[1]) - mid(tri[0])).cross(mid(tri[2]) - mid(tri[0]));
                    if n.dot(towards_outside) < 0.0 {
                        tri.swap(1, 2);
                    }
                }
                tris.push(out);
            }
        }
        Cases { tets, tris }
    }
}

/// The grid: node (i, j, k) at min + (i, j, k) * cell, `n` nodes per axis.
struct Grid {
    min: DVec3,
    cell: f64,
    n: [usize; 3],
}

impl Grid {
    fn node(&self, i: usize, j: usize, k: usize) -> DVec3 {
        self.min + DVec3::new(i as f64, j as f64, k as f64) * self.cell
    }
    fn index(&self, i: usize, j: usize, k: usize) -> u64 {
        (i + self.n[0] * (j + self.n[1] * k)) as u64
    }
    fn on_border(&self, i: usize, j: usize, k: usize) -> bool {
        i == 0 || j == 0 || k == 0 || i + 1 == self.n[0] || j + 1 == self.n[1] || k + 1 == self.n[2]
    }
}

/// One z-slab's share of the mesh: vertices keyed by global edge, triangles in local indices.
struct Slab {
    keys: Vec<u64>,
    positions: Vec<DVec3>,
    triangles: Vec<[u32; 3]>,
}

fn mesh_grid(
    f: &(dyn Fn(DVec3) -> f64 + Sync),
    min: DVec3,
    max: DVec3,
    cell: f64,
    cull: Option<&Cull>,
) -> Result<Mesh> {
    if !(cell.is_finite() && cell > 0.0) {
        return Err(Error::InvalidArgument(format!("cell size must be finite and > 0, got {cell}")));
    }
    if !(min.is_finite() && max.is_finite() && min.cmplt(max).all()) {
        return Err(Error::InvalidArgument(format!("the box [{min}, {max}] is empty or not finite")));
    }
    let cells = ((max - min) / cell).ceil();
    if cells.x * cells.y * cells.z > MAX_NODES {
        return Err(Error::InvalidArgument(format!(
            "a grid of {} x {} x {} cells is too large",
            cells.x, cells.y, cells.z
        )));
    }
    // At least two cells per axis so that an inside node can exist.
    let c = |x: f64| (x as usize).max(2);
    let grid = Grid { min, cell, n: [c(cells.x) + 1, c(cells.y) + 1, c(cells.z) + 1] };
    let cases = Cases::derive();
    let slabs = (grid.n[2] - 1).div_ceil(BLOCK);
    let parts: Vec<Slab> = (0..slabs).into_par_iter().map(|s| mesh_slab(f, &grid, &cases, s, cull)).collect();
    // Concatenate in slab order; vertices shared across a slab boundary keep their first index.
    let total_vertices: usize = parts.iter().map(|p| p.keys.len()).sum();
    let total_triangles: usize = parts.iter().map(|p| p.triangles.len()).sum();
    if total_triangles == 0 {
        return Err(Error::EmptyMesh { vertices: 0, triangles: 0 });
    }
    if total_vertices > u32::MAX as usize {
        return Err(Error::TooLarge { what: "vertex", count: total_vertices });
    }
    let mut global: HashMap<u64, u32> = HashMap::with_capacity(total_vertices);
    let mut positions = Vec::with_capacity(total_vertices);
    let mut triangles = Vec::with_capacity(total_triangles);
    for part in &parts {
        let local: Vec<u32> = part
            .keys
            .iter()
            .zip(&part.positions)
            .map(|(&key, p)| {
                *global.entry(key).or_insert_with(|| {
                    positions.push(p.as_vec3());
                    (positions.len() - 1) as u32
                })
            })
            .collect();
        triangles.extend(part.triangles.iter().map(|t| t.map(|v| local[v as usize])));
    }
    Mesh::new(positions, triangles)
}

fn mesh_slab(
    f: &(dyn Fn(DVec3) -> f64 + Sync),
    grid: &Grid,
    cases: &Cases,
    slab: usize,
    cull: Option<&Cull>,
) -> Slab {
    let [nx, ny, nz] = grid.n;
    let k0 = slab * BLOCK;
    let k1 = (k0 + BLOCK).min(nz - 1);
    let (bx, by) = ((nx - 1).div_ceil(BLOCK), (ny - 1).div_ceil(BLOCK));
    // Which blocks of the slab may hold surface: a block is skipped when its centre value
    // exceeds what the function can change over the ball around the block (the ball of a
    // clipped block at the grid's end still contains it).
    let active: Vec<bool> = match cull {
        None => vec![true; bx * by],
        Some(cull) => {
            let radius = 0.5 * (BLOCK as f64) * grid.cell * 3f64.sqrt();
            let mut a = Vec::with_capacity(bx * by);
            let reach = (cull.lipschitz * radius + cull.slack) * (1.0 + 1e-9) + f64::MIN_POSITIVE;
            for b in 0..by {
                for a_ in 0..bx {
                    let lo = grid.node(a_ * BLOCK, b * BLOCK, k0);
                    let centre = lo + DVec3::splat(0.5 * BLOCK as f64 * grid.cell);
                    let v = (cull.distance)(centre);
                    // A block on the border must also cap an inside region the box cuts.
                    let border =
                        a_ == 0 || b == 0 || slab == 0 || a_ + 1 == bx || b + 1 == by || k1 + 1 == nz;
                    let certain = if border { v > reach } else { v.abs() > reach };
                    a.push(!certain);
                }
            }
            a
        }
    };
    let layers = k1 - k0 + 1;
    let mut values = vec![f64::NAN; nx * ny * layers];
    let at = |i: usize, j: usize, k: usize| i + nx * (j + ny * (k - k0));
    let evaluate = |i: usize, j: usize, k: usize, values: &mut Vec<f64>| {
        let idx = at(i, j, k);
        if values[idx].is_nan() {
            let mut v = f(grid.node(i, j, k));
            if grid.on_border(i, j, k) {
                v = v.max(NUDGE);
            }
            if v == 0.0 || v.is_nan() {
                v = NUDGE;
            }
            values[idx] = v;
        }
    };
    for b in 0..by {
        for a in 0..bx {
            if !active[a + bx * b] {
                continue;
            }
            for k in k0..=k1 {
                for j in b * BLOCK..=((b + 1) * BLOCK).min(ny - 1) {
                    for i in a * BLOCK..=((a + 1) * BLOCK).min(nx - 1) {
                        evaluate(i, j, k, &mut values);
                    }
                }
            }
        }
    }
    let mut out = Slab { keys: Vec::new(), positions: Vec::new(), triangles: Vec::new() };
    let mut local: HashMap<u64, u32> = HashMap::new();
    for b in 0..by {
        for a in 0..bx {
            if !active[a + bx * b] {
                continue;
            }
            for k in k0..k1 {
                for j in b * BLOCK..((b + 1) * BLOCK).min(ny - 1) {
                    for i in a * BLOCK..((a + 1) * BLOCK).min(nx - 1) {
                        let mut v = [0.0; 8];
                        for (c, x) in v.iter_mut().enumerate() {
                            *x = values[at(i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1))];
                        }
                        let negative = v.iter().filter(|x| **x < 0.0).count();
                        if negative == 0 || negative == 8 {
                            continue;
                        }
                        march_cube(grid, cases, [i, j, k], &v, &mut local, &mut out);
                    }
                }
            }
        }
    }
    out
}

fn march_cube(
    grid: &Grid,
    cases: &Cases,
    [i, j, k]: [usize; 3],
    v: &[f64; 8],
    local: &mut HashMap<u64, u32>,
    out: &mut Slab,
) {
    let node_of = |c: u8| (i + (c & 1) as usize, j + ((c >> 1) & 1) as usize, k + ((c >> 2) & 1) as usize);
    let mut vertex = |e: CubeEdge, out: &mut Slab| -> u32 {
        let (lo, hi) = (e.0, e.0 | e.1);
        let (ai, aj, ak) = node_of(lo);
        let key = grid.index(ai, aj, ak) * 8 + e.1 as u64;
        *local.entry(key).or_insert_with(|| {
            // Always interpolated from the lower node, so both slabs sharing it agree exactly.
            let (fa, fb) = (v[lo as usize], v[hi as usize]);
            let t = (fa / (fa - fb)).clamp(EDGE_CLAMP, 1.0 - EDGE_CLAMP);
            let (bi, bj, bk) = node_of(hi);
            let (pa, pb) = (grid.node(ai, aj, ak), grid.node(bi, bj, bk));
            out.keys.push(key);
            out.positions.push(pa + t * (pb - pa));
            (out.keys.len() - 1) as u32
        })
    };
    for (t, tet) in cases.tets.iter().enumerate() {
        let mut case = 0usize;
        for (q, &c) in tet.iter().enumerate() {
            if v[c as usize] < 0.0 {
                case |= 1 << q;
            }
        }
        for tri in &cases.tris[t * 16 + case] {
            let a = vertex(tri[0], out);
            let b = vertex(tri[1], out);
            let c = vertex(tri[2], out);
            out.triangles.push([a, b, c]);
        }
    }
}

/// Signed volume enclosed by a closed mesh (positive when outward oriented).
pub fn enclosed_volume(mesh: &Mesh) -> f64 {
    (0..mesh.triangle_count())
        .map(|t| {
            let [a, b, c] = mesh.triangle_f64(t);
            a.dot(b.cross(c)) / 6.0
        })
        .sum()
}
