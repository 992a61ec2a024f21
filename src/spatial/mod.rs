//! Spatial queries: BVHs over triangles and over arbitrary boxes, exact f64 closest point,
//! ray and line queries. The only module that imports obvhs.
//!
//! obvhs builds the tree (f32 boxes, deterministic whatever the thread count); every query here
//! walks the tree itself with f64 arithmetic: box bounds are converted to f64 exactly and the
//! boxes are rounded outward when built, so pruning is conservative and the exact f64 test on
//! the original geometry decides. Ties are broken by the smaller primitive id, so results do not
//! depend on traversal order.

mod geometry;
mod points;

use std::time::Duration;

use glam::{DVec3, Vec3A};
use obvhs::BvhBuildParams;
use obvhs::aabb::Aabb;
use obvhs::bvh2::Bvh2;
use obvhs::bvh2::builder::build_bvh2;
use rayon::prelude::*;

use crate::mesh::Mesh;

pub use geometry::{
    closest_point_on_triangle, ray_triangle, segment_segment_distance_squared, triangle_triangle_distance,
};
pub use points::{PointTree, nearest_indices, voxel_subsample};

/// Result of a closest-point query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosestPoint {
    /// Triangle id (index in the triangle list the BVH was built from).
    pub triangle: u32,
    pub point: DVec3,
    /// Barycentric coordinates of `point` with respect to the triangle's corners 0, 1, 2.
    pub barycentric: DVec3,
    pub distance_squared: f64,
}

impl ClosestPoint {
    pub fn distance(&self) -> f64 {
        self.distance_squared.sqrt()
    }
}

/// A ray or line crossing a triangle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayHit {
    pub triangle: u32,
    /// Parameter along the direction (in units of the direction's length).
    pub t: f64,
    /// Barycentric coordinates of the hit point (corners 0, 1, 2).
    pub barycentric: DVec3,
}

fn outward_box(lo: DVec3, hi: DVec3) -> Aabb {
    let down = |x: f64| {
        let f = x as f32;
        if f as f64 > x { f.next_down() } else { f }
    };
    let up = |x: f64| {
        let f = x as f32;
        if (f as f64) < x { f.next_up() } else { f }
    };
    Aabb {
        min: Vec3A::new(down(lo.x), down(lo.y), down(lo.z)),
        max: Vec3A::new(up(hi.x), up(hi.y), up(hi.z)),
    }
}

#[inline]
fn box_lo_hi(b: &Aabb) -> (DVec3, DVec3) {
    (b.min.as_dvec3(), b.max.as_dvec3())
}

#[inline]
fn box_distance_squared(b: &Aabb, p: DVec3) -> f64 {
    let (lo, hi) = box_lo_hi(b);
    let d = (lo - p).max(p - hi).max(DVec3::ZERO);
    d.length_squared()
}

/// Entry and exit parameters of the line `origin + t dir` through the box, clipped to
/// [tmin, tmax]; None when it misses. Works for negative t (lines through both directions).
#[inline]
fn box_line_range(b: &Aabb, origin: DVec3, inv_dir: DVec3, tmin: f64, tmax: f64) -> Option<(f64, f64)> {
    let (lo, hi) = box_lo_hi(b);
    let t1 = (lo - origin) * inv_dir;
    let t2 = (hi - origin) * inv_dir;
    // NaN (0 * inf for an axis-parallel line on a slab plane) must not cull: treat as unbounded.
    let fix = |v: f64, inf: f64| if v.is_nan() { inf } else { v };
    let near = DVec3::new(
        fix(t1.x.min(t2.x), f64::NEG_INFINITY),
        fix(t1.y.min(t2.y), f64::NEG_INFINITY),
        fix(t1.z.min(t2.z), f64::NEG_INFINITY),
    );
    let far = DVec3::new(
        fix(t1.x.max(t2.x), f64::INFINITY),
        fix(t1.y.max(t2.y), f64::INFINITY),
        fix(t1.z.max(t2.z), f64::INFINITY),
    );
    let enter = near.max_element().max(tmin);
    let exit = far.min_element().min(tmax);
    (enter <= exit).then_some((enter, exit))
}

/// Appends the ids of the slots whose box (`slot_box`) overlaps [lo, hi] (boundary inclusive),
/// ascending: the box query shared by both trees.
fn boxes_overlapping(
    bvh: &Bvh2,
    slot_ids: &[u32],
    slot_box: impl Fn(usize) -> (DVec3, DVec3),
    lo: DVec3,
    hi: DVec3,
    out: &mut Vec<u32>,
) {
    let start = out.len();
    if bvh.nodes.is_empty() {
        return;
    }
    let overlaps = |a: DVec3, b: DVec3| a.cmple(hi).all() && b.cmpge(lo).all();
    let mut stack: Vec<u32> = Vec::with_capacity(64);
    stack.push(0);
    while let Some(n) = stack.pop() {
        let node = &bvh.nodes[n as usize];
        let (a, b) = box_lo_hi(node.aabb());
        if !overlaps(a, b) {
            continue;
        }
        if node.is_leaf() {
            let first = node.first_index as usize;
            for (slot, &id) in slot_ids.iter().enumerate().skip(first).take(node.prim_count as usize) {
                let (a, b) = slot_box(slot);
                if overlaps(a, b) {
                    out.push(id);
                }
            }
        } else {
            stack.push(node.first_index);
            stack.push(node.first_index + 1);
        }
    }
    out[start..].sort_unstable();
}

fn build(boxes: &[Aabb]) -> Bvh2 {
    let mut params = BvhBuildParams::fast_build();
    params.max_prims_per_leaf = 4;
    build_bvh2(boxes, params, &mut Duration::default())
}

/// The indices of `points` in Morton order of their position in the points' bounding box
/// (10 bits per axis), ties by index: a space-filling-curve order, deterministic.
pub fn curve_order(points: &[DVec3]) -> Vec<u32> {
    let (lo, hi) =
        points.iter().fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(l, h), &p| (l.min(p), h.max(p)));
    let scale = 1023.0 / (hi - lo).max(DVec3::splat(f64::MIN_POSITIVE));
    // The curve's 30 bits above the index, so one u64 sorts (ids are u32 throughout).
    let key = |(j, &p): (usize, &DVec3)| {
        // Non-finite coordinates (not expected) land at 0 and only cost speed.
        let q = ((p - lo) * scale).clamp(DVec3::ZERO, DVec3::splat(1023.0));
        let curve = spread_bits(q.x as u64) | (spread_bits(q.y as u64) << 1) | (spread_bits(q.z as u64) << 2);
        (curve << 32) | j as u64
    };
    let mut keys: Vec<u64>;
    if points.len() >= PARALLEL_SORT {
        keys = points.par_iter().enumerate().map(key).collect();
        keys.par_sort_unstable();
    } else {
        keys = points.iter().enumerate().map(key).collect();
        keys.sort_unstable();
    }
    keys.into_iter().map(|k| k as u32).collect()
}

/// Inputs from this size on are keyed and sorted in parallel (the keys are unique, so the order
/// is the same).
const PARALLEL_SORT: usize = 1 << 16;

/// The low 10 bits of `x` spread to every third bit.
fn spread_bits(x: u64) -> u64 {
    let mut x = x & 0x3ff;
    x = (x | (x << 16)) & 0x0300_00ff;
    x = (x | (x << 8)) & 0x0300_f00f;
    x = (x | (x << 4)) & 0x030c_30c3;
    (x | (x << 2)) & 0x0924_9249
}

/// A BVH over triangles with exact f64 queries.
pub struct TriangleBvh {
    bvh: Bvh2,
    /// Triangles in BVH slot order (leaf ranges index this directly).
    slot_triangles: Vec<[DVec3; 3]>,
    /// Original triangle id per slot.
    slot_ids: Vec<u32>,
    /// Slot per original triangle id (for hints).
    id_slots: Vec<u32>,
}

impl TriangleBvh {
    /// [`TriangleBvh::new`] over the mesh's triangles, without the intermediate copy of them
    /// (the same tree: a box of f32 corners is exact in f32).
    pub fn from_mesh(mesh: &Mesh) -> TriangleBvh {
        let p = mesh.positions();
        let boxes: Vec<Aabb> = mesh
            .triangles()
            .par_iter()
            .map(|t| {
                let [a, b, c] = t.map(|v| p[v as usize]);
                Aabb { min: a.min(b).min(c).into(), max: a.max(b).max(c).into() }
            })
            .collect();
        Self::from_boxes(&boxes, |id| mesh.triangle_f64(id as usize))
    }

    /// The same queries as [`TriangleBvh::from_mesh`] (every answer is the same), from a tree
    /// built over runs of `run` triangles consecutive along a space-filling curve through their
    /// centroids instead of over single triangles. The build is about `run` times cheaper and
    /// each query dearer (a leaf holds a run): for a few queries over a big mesh, as the
    /// fold test's 100,000 lines over a multi-million-triangle scan.
    pub fn from_mesh_clustered(mesh: &Mesh, run: usize) -> TriangleBvh {
        let run = run.max(1);
        let p = mesh.positions();
        let triangles = mesh.triangles();
        let centroids: Vec<DVec3> = triangles
            .par_iter()
            .map(|t| t.iter().map(|&v| p[v as usize].as_dvec3()).sum::<DVec3>() / 3.0)
            .collect();
        let order = curve_order(&centroids);
        drop(centroids);
        let boxes: Vec<Aabb> = order
            .par_chunks(run)
            .map(|ids| {
                let (mut lo, mut hi) = (Vec3A::splat(f32::INFINITY), Vec3A::splat(f32::NEG_INFINITY));
                for &id in ids {
                    for &v in &triangles[id as usize] {
                        let q = Vec3A::from(p[v as usize]);
                        lo = lo.min(q);
                        hi = hi.max(q);
                    }
                }
                Aabb { min: lo, max: hi }
            })
            .collect();
        // One run a leaf: a leaf of several runs made each line test tens of triangles more
        // (the 5.2 M-triangle scan's check: 1.8 s with 4 runs a leaf, 1.4-1.5 s with one).
        let mut params = BvhBuildParams::fast_build();
        params.max_prims_per_leaf = 1;
        let mut bvh = build_bvh2(&boxes, params, &mut Duration::default());
        // Lay the runs' triangles out in the tree's run order and point each leaf at the
        // triangles of its runs, so the queries walk triangle slots as in any other tree.
        let run_slots = |r: u32| {
            let first = r as usize * run;
            first..(first + run).min(order.len())
        };
        let mut first_slot = Vec::with_capacity(bvh.primitive_indices.len() + 1);
        let mut slot_ids = Vec::with_capacity(order.len());
        for &r in &bvh.primitive_indices {
            first_slot.push(slot_ids.len() as u32);
            slot_ids.extend_from_slice(&order[run_slots(r)]);
        }
        first_slot.push(slot_ids.len() as u32);
        for node in bvh.nodes.iter_mut().filter(|n| n.is_leaf()) {
            let (a, b) = (node.first_index as usize, node.first_index as usize + node.prim_count as usize);
            node.first_index = first_slot[a];
            node.prim_count = first_slot[b] - first_slot[a];
        }
        bvh.primitive_indices.clone_from(&slot_ids);
        Self::from_tree(bvh, |id| mesh.triangle_f64(id as usize))
    }

    /// Builds over triangles given by their corners; ids are indices into `triangles`.
    pub fn new(triangles: Vec<[DVec3; 3]>) -> TriangleBvh {
        let boxes: Vec<Aabb> = triangles
            .iter()
            .map(|t| outward_box(t[0].min(t[1]).min(t[2]), t[0].max(t[1]).max(t[2])))
            .collect();
        Self::from_boxes(&boxes, |id| triangles[id as usize])
    }

    fn from_boxes(boxes: &[Aabb], corners: impl Fn(u32) -> [DVec3; 3] + Sync) -> TriangleBvh {
        Self::from_tree(build(boxes), corners)
    }

    /// The tree's leaves index `primitive_indices`, which holds triangle ids.
    fn from_tree(bvh: Bvh2, corners: impl Fn(u32) -> [DVec3; 3] + Sync) -> TriangleBvh {
        let slot_ids = bvh.primitive_indices.clone();
        let slot_triangles = slot_ids.par_iter().map(|&i| corners(i)).collect();
        let mut id_slots = vec![0u32; slot_ids.len()];
        for (slot, &id) in slot_ids.iter().enumerate() {
            id_slots[id as usize] = slot as u32;
        }
        TriangleBvh { bvh, slot_triangles, slot_ids, id_slots }
    }

    pub fn triangle_count(&self) -> usize {
        self.slot_ids.len()
    }

    /// Ids of the triangles whose bounding box overlaps the box `[lo, hi]` (boundary
    /// inclusive), appended to `out` in ascending order.
    pub fn overlapping_into(&self, lo: DVec3, hi: DVec3, out: &mut Vec<u32>) {
        let slot_box = |slot: usize| {
            let t = &self.slot_triangles[slot];
            (t[0].min(t[1]).min(t[2]), t[0].max(t[1]).max(t[2]))
        };
        boxes_overlapping(&self.bvh, &self.slot_ids, slot_box, lo, hi, out);
    }

    /// Branch and bound over the tree: `bound(lo, hi)` is a lower bound on what any triangle
    /// inside the box [lo, hi] can give; subtrees whose bound is >= the current limit are
    /// skipped, nearer children first, and `visit(id, limit)` is called for every triangle of
    /// the leaves reached and returns the new limit. Returns the final limit.
    pub fn branch_and_bound(
        &self,
        mut limit: f64,
        bound: impl Fn(DVec3, DVec3) -> f64,
        mut visit: impl FnMut(u32, f64) -> f64,
    ) -> f64 {
        let nodes = &self.bvh.nodes;
        if nodes.is_empty() {
            return limit;
        }
        let node_bound = |n: u32| {
            let (a, b) = box_lo_hi(nodes[n as usize].aabb());
            bound(a, b)
        };
        let mut stack: Vec<(u32, f64)> = Vec::with_capacity(64);
        stack.push((0, node_bound(0)));
        while let Some((n, lb)) = stack.pop() {
            if lb >= limit {
                continue;
            }
            let node = &nodes[n as usize];
            if node.is_leaf() {
                let first = node.first_index as usize;
                for slot in first..first + node.prim_count as usize {
                    limit = visit(self.slot_ids[slot], limit);
                }
            } else {
                let c = node.first_index;
                let (l0, l1) = (node_bound(c), node_bound(c + 1));
                let (near, far) = if l0 <= l1 { ((c, l0), (c + 1, l1)) } else { ((c + 1, l1), (c, l0)) };
                if far.1 < limit {
                    stack.push(far);
                }
                if near.1 < limit {
                    stack.push(near);
                }
            }
        }
        limit
    }

    /// The exact closest point on any triangle; None only for an empty BVH.
    pub fn closest_point(&self, p: DVec3) -> Option<ClosestPoint> {
        self.closest_point_within(p, f64::INFINITY, None)
    }

    /// The exact closest point within `max_distance` (inclusive), or None. `hint` is a triangle
    /// id likely to be close (e.g. the previous query's answer); it speeds the search up and
    /// never changes the result.
    pub fn closest_point_within(
        &self,
        p: DVec3,
        max_distance: f64,
        hint: Option<u32>,
    ) -> Option<ClosestPoint> {
        let nodes = &self.bvh.nodes;
        if nodes.is_empty() {
            return None;
        }
        let mut best_d2 = max_distance * max_distance;
        let mut best: Option<ClosestPoint> = None;
        let consider = |slot: usize, best_d2: &mut f64, best: &mut Option<ClosestPoint>| {
            let tri = &self.slot_triangles[slot];
            let (q, bary) = closest_point_on_triangle(p, tri[0], tri[1], tri[2]);
            let d2 = q.distance_squared(p);
            let id = self.slot_ids[slot];
            let better = match best {
                None => d2 <= *best_d2,
                Some(b) => d2 < b.distance_squared || (d2 == b.distance_squared && id < b.triangle),
            };
            if better {
                *best_d2 = d2;
                *best =
                    Some(ClosestPoint { triangle: id, point: q, barycentric: bary, distance_squared: d2 });
            }
        };
        if let Some(&slot) = hint.and_then(|h| self.id_slots.get(h as usize)) {
            consider(slot as usize, &mut best_d2, &mut best);
        }
        let mut stack: Vec<(u32, f64)> = Vec::with_capacity(64);
        let root_lb = box_distance_squared(nodes[0].aabb(), p);
        if root_lb <= best_d2 {
            stack.push((0, root_lb));
        }
        while let Some((n, lb)) = stack.pop() {
            if lb > best_d2 {
                continue;
            }
            let node = &nodes[n as usize];
            if node.is_leaf() {
                let first = node.first_index as usize;
                for slot in first..first + node.prim_count as usize {
                    consider(slot, &mut best_d2, &mut best);
                }
            } else {
                let c = node.first_index;
                let l0 = box_distance_squared(nodes[c as usize].aabb(), p);
                let l1 = box_distance_squared(nodes[c as usize + 1].aabb(), p);
                // Push the farther first so the nearer is searched first.
                let (near, far) = if l0 <= l1 { ((c, l0), (c + 1, l1)) } else { ((c + 1, l1), (c, l0)) };
                if far.1 <= best_d2 {
                    stack.push(far);
                }
                if near.1 <= best_d2 {
                    stack.push(near);
                }
            }
        }
        best
    }

    /// Every triangle crossed by the line `origin + t dir` with t in [tmin, tmax] (tmin may be
    /// negative: a line searched in both directions), sorted by (t, triangle). Hits on shared
    /// edges are reported once per triangle touched (barycentric bounds are inclusive).
    pub fn line_hits(&self, origin: DVec3, dir: DVec3, tmin: f64, tmax: f64) -> Vec<RayHit> {
        let mut hits = Vec::new();
        let nodes = &self.bvh.nodes;
        if nodes.is_empty() || dir == DVec3::ZERO {
            return hits;
        }
        let inv = dir.recip();
        let mut stack: Vec<u32> = vec![0];
        while let Some(n) = stack.pop() {
            let node = &nodes[n as usize];
            if box_line_range(node.aabb(), origin, inv, tmin, tmax).is_none() {
                continue;
            }
            if node.is_leaf() {
                let first = node.first_index as usize;
                for slot in first..first + node.prim_count as usize {
                    let tri = &self.slot_triangles[slot];
                    if let Some((t, bary)) = ray_triangle(origin, dir, tri[0], tri[1], tri[2])
                        && t >= tmin
                        && t <= tmax
                    {
                        hits.push(RayHit { triangle: self.slot_ids[slot], t, barycentric: bary });
                    }
                }
            } else {
                stack.push(node.first_index);
                stack.push(node.first_index + 1);
            }
        }
        hits.sort_by(|a, b| a.t.total_cmp(&b.t).then(a.triangle.cmp(&b.triangle)));
        hits
    }

    /// The first triangle crossed by the ray `origin + t dir`, t in [tmin, tmax] (smallest t,
    /// then smallest id).
    pub fn ray_first_hit(&self, origin: DVec3, dir: DVec3, tmin: f64, tmax: f64) -> Option<RayHit> {
        let nodes = &self.bvh.nodes;
        if nodes.is_empty() || dir == DVec3::ZERO {
            return None;
        }
        let inv = dir.recip();
        let mut best: Option<RayHit> = None;
        let mut limit = tmax;
        let mut stack: Vec<(u32, f64)> = vec![(0, tmin)];
        while let Some((n, enter)) = stack.pop() {
            if enter > limit {
                continue;
            }
            let node = &nodes[n as usize];
            if node.is_leaf() {
                let first = node.first_index as usize;
                for slot in first..first + node.prim_count as usize {
                    let tri = &self.slot_triangles[slot];
                    if let Some((t, bary)) = ray_triangle(origin, dir, tri[0], tri[1], tri[2]) {
                        let id = self.slot_ids[slot];
                        let better = t >= tmin
                            && t <= limit
                            && best.is_none_or(|b| t < b.t || (t == b.t && id < b.triangle));
                        if better {
                            limit = t;
                            best = Some(RayHit { triangle: id, t, barycentric: bary });
                        }
                    }
                }
            } else {
                let c = node.first_index;
                let r0 = box_line_range(nodes[c as usize].aabb(), origin, inv, tmin, limit);
                let r1 = box_line_range(nodes[c as usize + 1].aabb(), origin, inv, tmin, limit);
                match (r0, r1) {
                    (Some(a), Some(b)) => {
                        let (near, far) =
                            if a.0 <= b.0 { ((c, a.0), (c + 1, b.0)) } else { ((c + 1, b.0), (c, a.0)) };
                        stack.push(far);
                        stack.push(near);
                    }
                    (Some(a), None) => stack.push((c, a.0)),
                    (None, Some(b)) => stack.push((c + 1, b.0)),
                    (None, None) => {}
                }
            }
        }
        best
    }
}

/// A BVH over arbitrary axis-aligned boxes (e.g. normal-volume prisms), for candidate queries.
pub struct BoxBvh {
    bvh: Bvh2,
    slot_boxes: Vec<(DVec3, DVec3)>,
    slot_ids: Vec<u32>,
}

impl BoxBvh {
    /// Builds over `(min, max)` boxes; ids are indices into `boxes`.
    pub fn new(boxes: &[(DVec3, DVec3)]) -> BoxBvh {
        let aabbs: Vec<Aabb> = boxes.iter().map(|&(lo, hi)| outward_box(lo, hi)).collect();
        let bvh = build(&aabbs);
        let slot_ids = bvh.primitive_indices.clone();
        let slot_boxes = slot_ids.iter().map(|&i| boxes[i as usize]).collect();
        BoxBvh { bvh, slot_boxes, slot_ids }
    }

    /// Ids of the boxes containing `p` (boundary inclusive), in ascending order.
    pub fn containing_point(&self, p: DVec3) -> Vec<u32> {
        self.overlapping(p, p)
    }

    /// Ids of the boxes overlapping the box `[lo, hi]` (boundary inclusive), ascending.
    pub fn overlapping(&self, lo: DVec3, hi: DVec3) -> Vec<u32> {
        let mut out = Vec::new();
        self.overlapping_into(lo, hi, &mut out);
        out
    }

    /// As `overlapping`, appending to `out` (a buffer reused across queries).
    pub fn overlapping_into(&self, lo: DVec3, hi: DVec3, out: &mut Vec<u32>) {
        boxes_overlapping(&self.bvh, &self.slot_ids, |slot| self.slot_boxes[slot], lo, hi, out);
    }
}

const _: fn() = || {
    fn send_sync<T: Send + Sync>() {}
    send_sync::<TriangleBvh>();
    send_sync::<BoxBvh>();
};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::topology::tests::torus;

    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn point(&mut self, s: f64) -> DVec3 {
            DVec3::new(self.next() * 2.0 - 1.0, self.next() * 2.0 - 1.0, self.next() * 2.0 - 1.0) * s
        }
    }

    /// The tree over single triangles and clustered trees of several run lengths (one run, a
    /// length that does not divide the triangle count, a long one): every query must give the
    /// same answer over each.
    fn trees(mesh: &Mesh) -> Vec<TriangleBvh> {
        let mut trees = vec![TriangleBvh::from_mesh(mesh)];
        trees.extend([1, 5, 16].map(|run| TriangleBvh::from_mesh_clustered(mesh, run)));
        trees
    }

    #[test]
    fn the_curve_order_is_a_permutation_in_morton_order() {
        let naive = |x: u64| (0..10).fold(0u64, |k, b| k | (((x >> b) & 1) << (3 * b)));
        for x in [0u64, 1, 2, 3, 0x155, 0x2aa, 0x3ff, 123, 1000] {
            assert_eq!(spread_bits(x), naive(x), "{x:#x}");
        }
        let points: Vec<DVec3> =
            (0..1000).map(|i| DVec3::new((i * 7 % 31) as f64, (i % 13) as f64, 0.5)).collect();
        let order = curve_order(&points);
        let mut sorted = order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..1000).collect::<Vec<u32>>());
        // Along the order the Morton keys never decrease (the box is [0, 30] x [0, 12] x 0.5).
        let top = 1023.0;
        let key =
            |p: DVec3| spread_bits((p.x / 30.0 * top) as u64) | (spread_bits((p.y / 12.0 * top) as u64) << 1);
        assert!(order.windows(2).all(|w| key(points[w[0] as usize]) <= key(points[w[1] as usize])));
    }

    #[test]
    fn a_clustered_tree_is_identical_across_thread_counts() {
        // 72,000 triangles: the curve order is keyed and sorted in parallel.
        let mesh = torus(300, 120);
        let signature = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let bvh = pool.install(|| TriangleBvh::from_mesh_clustered(&mesh, 16));
            let nodes: Vec<(u32, u32)> =
                bvh.bvh.nodes.iter().map(|n| (n.prim_count, n.first_index)).collect();
            (nodes, bvh.slot_ids.clone())
        };
        let one = signature(1);
        assert_eq!(one.1.len(), mesh.triangle_count());
        assert_eq!(one, signature(2));
    }

    #[test]
    fn closest_point_equals_brute_force() {
        let mesh = torus(24, 12);
        for bvh in trees(&mesh) {
            let mut rng = Lcg(7);
            for i in 0..500 {
                let p = rng.point(3.5);
                let mut best = (f64::INFINITY, u32::MAX);
                for t in 0..mesh.triangle_count() {
                    let [a, b, c] = mesh.triangle_f64(t);
                    let d2 = closest_point_on_triangle(p, a, b, c).0.distance_squared(p);
                    if d2 < best.0 {
                        best = (d2, t as u32);
                    }
                }
                let hint = Some((i * 37 % mesh.triangle_count()) as u32);
                for h in [None, hint] {
                    let got = bvh.closest_point_within(p, f64::INFINITY, h).unwrap();
                    assert_eq!((got.distance_squared, got.triangle), best, "point {p}");
                }
                // Within a radius smaller than the distance: nothing.
                assert!(bvh.closest_point_within(p, best.0.sqrt() * 0.999, None).is_none());
            }
        }
    }

    #[test]
    fn box_queries_and_branch_and_bound_over_triangles_equal_brute_force() {
        let mesh = torus(24, 12);
        for bvh in trees(&mesh) {
            let tris: Vec<[DVec3; 3]> = (0..mesh.triangle_count()).map(|t| mesh.triangle_f64(t)).collect();
            let mut rng = Lcg(13);
            for _ in 0..300 {
                let (p, r) = (rng.point(3.0), rng.next() * 0.6);
                let (lo, hi) = (p - r, p + r);
                let brute: Vec<u32> = (0..tris.len() as u32)
                    .filter(|&t| {
                        let v = &tris[t as usize];
                        v[0].min(v[1]).min(v[2]).cmple(hi).all() && v[0].max(v[1]).max(v[2]).cmpge(lo).all()
                    })
                    .collect();
                let mut got = vec![7];
                bvh.overlapping_into(lo, hi, &mut got);
                assert_eq!(got[0], 7);
                assert_eq!(&got[1..], &brute[..]);
                // The nearest triangle's squared distance by branch and bound over box distances.
                let nearest = bvh.branch_and_bound(
                    f64::INFINITY,
                    |a, b| (a - p).max(p - b).max(DVec3::ZERO).length_squared(),
                    |t, limit| {
                        let v = &tris[t as usize];
                        limit.min(closest_point_on_triangle(p, v[0], v[1], v[2]).0.distance_squared(p))
                    },
                );
                assert_eq!(nearest, bvh.closest_point(p).unwrap().distance_squared);
            }
        }
    }

    #[test]
    fn lines_cross_a_closed_surface_an_even_number_of_times() {
        let mesh = torus(24, 12);
        for bvh in trees(&mesh) {
            let mut rng = Lcg(11);
            for _ in 0..200 {
                let o = rng.point(3.0);
                let d = rng.point(1.0);
                let hits = bvh.line_hits(o, d, -100.0, 100.0);
                let brute: usize = (0..mesh.triangle_count())
                    .filter(|&t| {
                        let [a, b, c] = mesh.triangle_f64(t);
                        ray_triangle(o, d, a, b, c).is_some_and(|(t, _)| t.abs() <= 100.0)
                    })
                    .count();
                assert_eq!(hits.len(), brute);
                assert_eq!(hits.len() % 2, 0, "a generic line enters and leaves");
                let forward: Vec<_> = hits.iter().filter(|h| h.t >= 0.0).collect();
                let first = bvh.ray_first_hit(o, d, 0.0, 100.0);
                assert_eq!(first.map(|h| h.triangle), forward.first().map(|h| h.triangle));
            }
        }
    }

    #[test]
    fn box_queries_equal_brute_force() {
        let mut rng = Lcg(3);
        let boxes: Vec<(DVec3, DVec3)> = (0..2000)
            .map(|_| {
                let c = rng.point(10.0);
                let e = DVec3::new(rng.next(), rng.next(), rng.next());
                (c - e, c + e)
            })
            .collect();
        let bvh = BoxBvh::new(&boxes);
        for _ in 0..300 {
            let p = rng.point(10.0);
            let brute: Vec<u32> = (0..boxes.len() as u32)
                .filter(|&i| {
                    let (lo, hi) = boxes[i as usize];
                    p.cmpge(lo).all() && p.cmple(hi).all()
                })
                .collect();
            assert_eq!(bvh.containing_point(p), brute);
        }
        assert!(BoxBvh::new(&[]).containing_point(DVec3::ZERO).is_empty());
    }

    #[test]
    fn build_is_identical_across_thread_counts() {
        let mut rng = Lcg(5);
        let tris: Vec<[DVec3; 3]> = (0..50_000)
            .map(|_| {
                let c = rng.point(100.0);
                [c, c + rng.point(1.0), c + rng.point(1.0)]
            })
            .collect();
        let signature = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let bvh = pool.install(|| TriangleBvh::new(tris.clone()));
            let nodes: Vec<(u32, u32, [f32; 6])> = bvh
                .bvh
                .nodes
                .iter()
                .map(|n| {
                    let b = n.aabb();
                    (n.prim_count, n.first_index, [b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z])
                })
                .collect();
            (nodes, bvh.slot_ids.clone())
        };
        let one = signature(1);
        assert_eq!(one, signature(2));
        assert_eq!(one, signature(4));
    }
}
