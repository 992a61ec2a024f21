//! The hull's surface: marching tetrahedra over the voxel-centre labels, crossings placed on
//! their grid edges by bisection against the silhouettes, and smoothing inside the hull.

use glam::DVec3;
use rayon::prelude::*;

use super::carve::{Grid, Views};
use crate::demo::mesher::Cases;
use crate::error::{Error, Result, ensure_allocatable};
use crate::mesh::Mesh;
use crate::progress::Tracker;

/// Bisection rounds of a crossing: the vertex is within 1/256 of its grid edge of the hull's
/// boundary, on the inside.
const BISECTIONS: u32 = 8;
/// Crossing parameters stay this far from the grid nodes (relative to the edge), so distinct
/// edges never give the same vertex position.
const EDGE_CLAMP: f64 = 1e-3;

/// Whether a point is inside the hull clipped to the grid's box.
fn inside(views: &Views, grid: &Grid, p: DVec3) -> bool {
    grid.contains(p) && views.inside(p)
}

/// Whether the point as stored in a mesh (f32) is inside the hull: the test every output
/// vertex passes, so rounding never puts one outside.
fn stored_inside(views: &Views, grid: &Grid, p: DVec3) -> bool {
    inside(views, grid, p.as_vec3().as_dvec3())
}

/// `q`, or when its stored (f32) position is outside, the point nearest `q` towards `anchor`
/// (inside) whose stored position is inside, found in doubling steps.
fn stored_inside_towards(views: &Views, grid: &Grid, q: DVec3, anchor: DVec3) -> glam::Vec3 {
    if stored_inside(views, grid, q) {
        return q.as_vec3();
    }
    for s in 0..=40 {
        let c = q + (anchor - q) * 0.5f64.powi(40 - s);
        if stored_inside(views, grid, c) {
            return c.as_vec3();
        }
    }
    anchor.as_vec3()
}

/// The position of padded grid node (i, j, k): voxel centre (i - 1, j - 1, k - 1).
fn node(grid: &Grid, i: usize, j: usize, k: usize) -> DVec3 {
    grid.lo + (DVec3::new(i as f64, j as f64, k as f64) - 0.5) * grid.h
}

/// The triangles of one layer of cells (padded k), as global edge keys (node index * 8 +
/// direction bits).
fn layer(grid: &Grid, cases: &Cases, labels: &[u8], k: usize) -> Vec<[u64; 3]> {
    let m = grid.padded();
    let mut out = Vec::new();
    for j in 0..m[1] - 1 {
        let rows = [
            grid.padded_index(0, j, k),
            grid.padded_index(0, j + 1, k),
            grid.padded_index(0, j, k + 1),
            grid.padded_index(0, j + 1, k + 1),
        ];
        for i in 0..m[0] - 1 {
            let mut v = [0u8; 8];
            for (c, x) in v.iter_mut().enumerate() {
                *x = labels[rows[c >> 1] + i + (c & 1)];
            }
            let count: u8 = v.iter().sum();
            if count == 0 || count == 8 {
                continue;
            }
            let key = |c: u8, dir: u8| {
                let idx = grid.padded_index(
                    i + (c & 1) as usize,
                    j + ((c >> 1) & 1) as usize,
                    k + ((c >> 2) & 1) as usize,
                );
                idx as u64 * 8 + dir as u64
            };
            for (t, tet) in cases.tets.iter().enumerate() {
                let case = (0..4).fold(0usize, |a, q| a | ((v[tet[q] as usize] as usize) << q));
                for tri in &cases.tris[t * 16 + case] {
                    out.push(tri.map(|e| key(e.0, e.1)));
                }
            }
        }
    }
    out
}

/// Marching tetrahedra of the padded labels (1 inside). The outer layer is outside, so the
/// mesh is closed; triangles are counter-clockwise seen from outside.
pub fn isosurface(views: &Views, grid: &Grid, labels: &[u8], tracker: &Tracker) -> Result<Mesh> {
    let m = grid.padded();
    let cases = Cases::derive();
    let layers: Vec<Vec<[u64; 3]>> =
        (0..m[2] - 1).into_par_iter().map(|k| layer(grid, &cases, labels, k)).collect();
    tracker.check()?;
    let count: usize = layers.iter().map(|l| l.len()).sum();
    if count == 0 {
        // Not the caller's mesh that is empty: no part of the region is in every silhouette.
        return Err(Error::InvalidArgument(
            "the hull is empty: no voxel centre of the bounds projects into every silhouette (check the \
             calibration and the bounds)"
                .into(),
        ));
    }
    ensure_allocatable(count * 3 * 8 * 3, "the hull's surface")?;
    let tris: Vec<[u64; 3]> = layers.into_iter().flatten().collect();
    let mut keys: Vec<u64> = tris.iter().flatten().copied().collect();
    keys.par_sort_unstable();
    keys.dedup();
    if keys.len() > u32::MAX as usize || tris.len() > u32::MAX as usize {
        return Err(Error::TooLarge { what: "vertex", count: keys.len() });
    }
    let triangles: Vec<[u32; 3]> =
        tris.par_iter().map(|t| t.map(|key| keys.binary_search(&key).unwrap_or(0) as u32)).collect();
    let (mx, my) = (m[0] as u64, m[1] as u64);
    let positions: Vec<glam::Vec3> = keys
        .par_iter()
        .map(|&key| {
            let (idx, dir) = (key / 8, key % 8);
            let (i, j, k) = ((idx % mx) as usize, ((idx / mx) % my) as usize, (idx / (mx * my)) as usize);
            let (bi, bj, bk) =
                (i + (dir & 1) as usize, j + ((dir >> 1) & 1) as usize, k + ((dir >> 2) & 1) as usize);
            let (a, b) = (node(grid, i, j, k), node(grid, bi, bj, bk));
            let a_in = labels[grid.padded_index(i, j, k)] != 0;
            let (from, to) = if a_in { (a, b) } else { (b, a) };
            let (mut t_in, mut t_out) = (0.0, 1.0);
            for _ in 0..BISECTIONS {
                let t = 0.5 * (t_in + t_out);
                if inside(views, grid, from + t * (to - from)) {
                    t_in = t;
                } else {
                    t_out = t;
                }
            }
            let t = t_in.clamp(EDGE_CLAMP, 1.0 - EDGE_CLAMP);
            stored_inside_towards(views, grid, from + t * (to - from), from)
        })
        .collect();
    Mesh::new(positions, triangles)
}

/// `iterations` rounds of Laplacian smoothing (each vertex half-way to its neighbours'
/// average, all at once) where a move that would leave the hull is cut back by bisection to
/// its last inside point, so vertices inside the hull stay inside.
pub fn smooth(views: &Views, grid: &Grid, mesh: &Mesh, iterations: u32) -> Result<Mesh> {
    let nv = mesh.vertex_count();
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); nv];
    for t in mesh.triangles() {
        for c in 0..3 {
            neighbours[t[c] as usize].push(t[(c + 1) % 3]);
            neighbours[t[c] as usize].push(t[(c + 2) % 3]);
        }
    }
    for n in &mut neighbours {
        n.sort_unstable();
        n.dedup();
    }
    let mut p: Vec<DVec3> = mesh.positions().iter().map(|v| v.as_dvec3()).collect();
    for _ in 0..iterations {
        p = (0..nv)
            .into_par_iter()
            .map(|v| {
                let nb = &neighbours[v];
                if nb.is_empty() {
                    return p[v];
                }
                let avg = nb.iter().map(|&u| p[u as usize]).sum::<DVec3>() / nb.len() as f64;
                let (old, new) = (p[v], p[v] + 0.5 * (avg - p[v]));
                if stored_inside(views, grid, new) {
                    return new;
                }
                if !stored_inside(views, grid, old) {
                    return old;
                }
                let (mut t_in, mut t_out) = (0.0, 1.0);
                for _ in 0..BISECTIONS {
                    let t = 0.5 * (t_in + t_out);
                    if stored_inside(views, grid, old + t * (new - old)) {
                        t_in = t;
                    } else {
                        t_out = t;
                    }
                }
                old + t_in * (new - old)
            })
            .collect();
    }
    Mesh::new(p.iter().map(|v| v.as_vec3()).collect(), mesh.triangles().to_vec())
}
