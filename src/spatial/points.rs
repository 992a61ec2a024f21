//! A static kd-tree over f64 points (nearest, radius and k-nearest queries) and a deterministic
//! voxel-grid subsampler.
//!
//! The tree splits every node of more than `LEAF_SIZE` points at its median (the first
//! `n / 2` points by (coordinate, original index) go left) along the widest axis of the node's
//! tight bounding box. Its shape therefore depends on the point count alone, the nodes live in
//! one pre-order array, and the points are stored contiguously in leaf order. The two halves
//! of a large node are built in parallel; each half is built by the same sequential code
//! whichever thread runs it, so the tree is identical for any thread count.
//!
//! Queries are exact. A subtree is skipped only when the squared distance to its tight box,
//! computed with the same floating-point expression as point distances (and so never larger
//! than the distance of any point inside), cannot beat the current answer, and ties are broken
//! by the smaller original index. Results therefore equal a brute-force scan bit for bit.
//! Queries do not allocate: the traversal stack is a fixed array, and the only memory touched
//! is the caller's output vector.

use glam::DVec3;
use rayon::prelude::*;

/// Most points in a leaf; a split node's halves hold `n / 2` and `n - n / 2`.
const LEAF_SIZE: usize = 12;
/// Nodes with at least this many points build their two halves in parallel.
const PARALLEL_BUILD: usize = 1 << 14;
/// Traversal stack depth: at most one entry per tree level is pending (the tree of `u32::MAX`
/// points is 29 levels deep).
const STACK: usize = 64;

/// A node of the tree: one cache line.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(align(64))]
struct Node {
    /// Tight bounding box of the node's points.
    lo: DVec3,
    hi: DVec3,
    /// The node's points are slots `start..end`.
    start: u32,
    end: u32,
    /// Index of the right child (the left child is the next node); 0 for a leaf.
    right: u32,
    /// Smallest original index in the subtree (prunes subtrees that could only tie).
    min_id: u32,
}

/// A static kd-tree over points, for exact nearest, radius and k-nearest queries.
///
/// Squared distances are `p.distance_squared(q)` exactly, and every query breaks distance ties
/// by the smaller original index. The points must be finite (checked in debug builds only). A
/// query point with a NaN coordinate finds nothing.
#[derive(Clone)]
pub struct PointTree {
    /// Pre-order; empty for an empty tree.
    nodes: Vec<Node>,
    /// Points in leaf (slot) order.
    points: Vec<DVec3>,
    /// Original index per slot.
    ids: Vec<u32>,
    /// Slot per original index.
    slots: Vec<u32>,
}

/// `(leaves(n), leaves(n + 1))` for the tree shape of `build`: a node of `n` points is a leaf
/// when `n <= LEAF_SIZE`, and otherwise has children of `n / 2` and `n - n / 2` points.
fn leaf_pair(n: usize) -> (usize, usize) {
    if n < LEAF_SIZE {
        return (1, 1);
    }
    // n >= LEAF_SIZE, so n + 1 splits; n splits unless n == LEAF_SIZE.
    let (a, b) = leaf_pair(n / 2); // leaves(n / 2), leaves(n / 2 + 1)
    let at_n = if n == LEAF_SIZE {
        1
    } else if n.is_multiple_of(2) {
        2 * a
    } else {
        a + b
    };
    let at_n1 = if n.is_multiple_of(2) { a + b } else { 2 * b };
    (at_n, at_n1)
}

/// Number of nodes of the tree over `n >= 1` points.
fn node_count(n: usize) -> usize {
    2 * leaf_pair(n).0 - 1
}

/// Builds the subtree over `items` (slots `start..start + items.len()`) into `nodes`, whose
/// first entry is the subtree's root, global node index `first`.
fn build(nodes: &mut [Node], first: usize, items: &mut [(DVec3, u32)], start: usize) {
    let n = items.len();
    debug_assert_eq!(nodes.len(), node_count(n));
    let (mut lo, mut hi, mut min_id) = (items[0].0, items[0].0, items[0].1);
    for &(p, id) in &items[1..] {
        lo = lo.min(p);
        hi = hi.max(p);
        min_id = min_id.min(id);
    }
    let mut node = Node { lo, hi, start: start as u32, end: (start + n) as u32, right: 0, min_id };
    if n <= LEAF_SIZE {
        nodes[0] = node;
        return;
    }
    let half = n / 2;
    let extent = hi - lo;
    let axis = if extent.x >= extent.y && extent.x >= extent.z {
        0
    } else if extent.y >= extent.z {
        1
    } else {
        2
    };
    // (coordinate, original index) is a total order, so the halves do not depend on the
    // input order; the order within each half does not matter to the result of any query.
    match axis {
        0 => items.select_nth_unstable_by(half, |a, b| a.0.x.total_cmp(&b.0.x).then(a.1.cmp(&b.1))),
        1 => items.select_nth_unstable_by(half, |a, b| a.0.y.total_cmp(&b.0.y).then(a.1.cmp(&b.1))),
        _ => items.select_nth_unstable_by(half, |a, b| a.0.z.total_cmp(&b.0.z).then(a.1.cmp(&b.1))),
    };
    let left_count = node_count(half);
    node.right = (first + 1 + left_count) as u32;
    nodes[0] = node;
    let (left_nodes, right_nodes) = nodes[1..].split_at_mut(left_count);
    let (left_items, right_items) = items.split_at_mut(half);
    let mut left = || build(left_nodes, first + 1, left_items, start);
    let mut right = || build(right_nodes, first + 1 + left_count, right_items, start + half);
    if n >= PARALLEL_BUILD {
        rayon::join(left, right);
    } else {
        left();
        right();
    }
}

/// Squared distance from `p` to the box [lo, hi]: a lower bound on `p.distance_squared(q)` for
/// every q in the box, in floating point too (same summation order, monotone rounding).
#[inline]
fn box_distance_squared(node: &Node, p: DVec3) -> f64 {
    (node.lo - p).max(p - node.hi).max(DVec3::ZERO).length_squared()
}

/// Squared distance from `p` to the farthest corner of the box [lo, hi]: an upper bound on
/// `p.distance_squared(q)` for every q in the box, in floating point too.
#[inline]
fn box_max_distance_squared(node: &Node, p: DVec3) -> f64 {
    (p - node.lo).abs().max((p - node.hi).abs()).length_squared()
}

/// Whether `(d2, id)` orders after `(bound_d2, bound_id)` (distance, then index).
#[inline]
fn after(d2: f64, id: u32, bound_d2: f64, bound_id: u32) -> bool {
    d2 > bound_d2 || (d2 == bound_d2 && id > bound_id)
}

/// Whether a subtree with box distance `lb` and smallest index `min_id` may hold a point
/// ordering before `(bound_d2, bound_id)`.
#[inline]
fn may_beat(lb: f64, min_id: u32, bound_d2: f64, bound_id: u32) -> bool {
    lb < bound_d2 || (lb == bound_d2 && min_id < bound_id)
}

/// Max-heap (by distance, then index) sift operations on a k-nearest candidate list.
fn sift_up(heap: &mut [(u32, f64)], mut i: usize) {
    while i > 0 {
        let parent = (i - 1) / 2;
        let (c, p) = (heap[i], heap[parent]);
        if !after(c.1, c.0, p.1, p.0) {
            break;
        }
        heap.swap(i, parent);
        i = parent;
    }
}

fn sift_down(heap: &mut [(u32, f64)], mut i: usize) {
    loop {
        let l = 2 * i + 1;
        if l >= heap.len() {
            break;
        }
        let r = l + 1;
        let c = if r < heap.len() && after(heap[r].1, heap[r].0, heap[l].1, heap[l].0) { r } else { l };
        if !after(heap[c].1, heap[c].0, heap[i].1, heap[i].0) {
            break;
        }
        heap.swap(i, c);
        i = c;
    }
}

impl PointTree {
    /// Builds over `points`; queries return indices into this slice. The points must be finite
    /// (checked in debug builds only) and at most `u32::MAX` in number.
    pub fn new(points: &[DVec3]) -> PointTree {
        assert!(points.len() < u32::MAX as usize, "PointTree: at most u32::MAX - 1 points");
        debug_assert!(points.iter().all(|p| p.is_finite()), "PointTree: non-finite point");
        if points.is_empty() {
            return PointTree { nodes: Vec::new(), points: Vec::new(), ids: Vec::new(), slots: Vec::new() };
        }
        let mut items: Vec<(DVec3, u32)> =
            points.par_iter().enumerate().map(|(i, &p)| (p, i as u32)).collect();
        let mut nodes = vec![Node::default(); node_count(points.len())];
        build(&mut nodes, 0, &mut items, 0);
        let (points, ids): (Vec<DVec3>, Vec<u32>) = items.into_par_iter().unzip();
        let mut slots = vec![0u32; ids.len()];
        for (slot, &id) in ids.iter().enumerate() {
            slots[id as usize] = slot as u32;
        }
        PointTree { nodes, points, ids, slots }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The original point `index`. Panics when `index >= len()`.
    pub fn point(&self, index: u32) -> DVec3 {
        self.points[self.slots[index as usize] as usize]
    }

    /// The nearest point as (original index, squared distance); None when the tree is empty.
    /// Ties: the smallest original index.
    pub fn nearest(&self, p: DVec3) -> Option<(u32, f64)> {
        let (d2, id) = self.nearest_from(p, f64::INFINITY, u32::MAX);
        (id != u32::MAX).then_some((id, d2))
    }

    /// The nearest point with squared distance `< max_dist2` (strictly), else None. Ties: the
    /// smallest original index.
    pub fn nearest_within(&self, p: DVec3, max_dist2: f64) -> Option<(u32, f64)> {
        // The bound (max_dist2, 0) admits only points strictly nearer than max_dist2.
        let (d2, id) = self.nearest_from(p, max_dist2, 0);
        (d2 < max_dist2).then_some((id, d2))
    }

    /// The point ordering first by (squared distance, index) among those ordering before
    /// `(bound_d2, bound_id)`, as (squared distance, index); the bound itself when none does.
    fn nearest_from(&self, p: DVec3, bound_d2: f64, bound_id: u32) -> (f64, u32) {
        let mut best = (bound_d2, bound_id);
        self.branch_and_bound(p, best, |points, ids| {
            for (&q, &id) in points.iter().zip(ids) {
                let d2 = p.distance_squared(q);
                if d2 < best.0 || (d2 == best.0 && id < best.1) {
                    best = (d2, id);
                }
            }
            best
        });
        best
    }

    /// Depth-first search, nearer child first, of the subtrees that may hold a point ordering
    /// before the bound (squared distance, index). `leaf(points, ids)` scans a leaf and
    /// returns the new bound.
    #[inline]
    fn branch_and_bound(
        &self,
        p: DVec3,
        mut bound: (f64, u32),
        mut leaf: impl FnMut(&[DVec3], &[u32]) -> (f64, u32),
    ) {
        if self.nodes.is_empty() || p.is_nan() {
            return;
        }
        let nodes = &self.nodes[..];
        let mut stack = [(0u32, 0.0f64); STACK];
        let mut top = 0;
        let mut current = (0u32, box_distance_squared(&nodes[0], p));
        loop {
            let (n, lb) = current;
            let node = &nodes[n as usize];
            if may_beat(lb, node.min_id, bound.0, bound.1) {
                if node.right == 0 {
                    let range = node.start as usize..node.end as usize;
                    bound = leaf(&self.points[range.clone()], &self.ids[range]);
                } else {
                    let (l, r) = (n + 1, node.right);
                    let (bl, br) = (
                        box_distance_squared(&nodes[l as usize], p),
                        box_distance_squared(&nodes[r as usize], p),
                    );
                    let (near, far) = if bl <= br { ((l, bl), (r, br)) } else { ((r, br), (l, bl)) };
                    if may_beat(far.1, nodes[far.0 as usize].min_id, bound.0, bound.1) {
                        stack[top] = far;
                        top += 1;
                    }
                    current = near;
                    continue;
                }
            }
            if top == 0 {
                break;
            }
            top -= 1;
            current = stack[top];
        }
    }

    /// Appends to `out` every point with squared distance `<= radius2`, as (original index,
    /// squared distance), sorted by original index. Does not clear `out`; the entries already
    /// there are left as they are.
    pub fn within(&self, p: DVec3, radius2: f64, out: &mut Vec<(u32, f64)>) {
        if self.nodes.is_empty() || p.is_nan() || radius2.is_nan() || radius2 < 0.0 {
            return;
        }
        let start = out.len();
        let nodes = &self.nodes[..];
        let mut stack = [0u32; STACK];
        let mut top = 0;
        if box_distance_squared(&nodes[0], p) <= radius2 {
            stack[0] = 0;
            top = 1;
        }
        while top > 0 {
            top -= 1;
            let n = stack[top];
            let node = &nodes[n as usize];
            let range = node.start as usize..node.end as usize;
            if box_max_distance_squared(node, p) <= radius2 {
                // The whole subtree is inside the ball.
                let (points, ids) = (&self.points[range.clone()], &self.ids[range]);
                out.extend(points.iter().zip(ids).map(|(&q, &id)| (id, p.distance_squared(q))));
            } else if node.right == 0 {
                for (&q, &id) in self.points[range.clone()].iter().zip(&self.ids[range]) {
                    let d2 = p.distance_squared(q);
                    if d2 <= radius2 {
                        out.push((id, d2));
                    }
                }
            } else {
                // The left child is pushed last so that it is visited first (slot order).
                for child in [node.right, n + 1] {
                    if box_distance_squared(&nodes[child as usize], p) <= radius2 {
                        stack[top] = child;
                        top += 1;
                    }
                }
            }
        }
        out[start..].sort_unstable_by_key(|e| e.0);
    }

    /// The `k` nearest points (all of them when `k >= len()`) as (original index, squared
    /// distance), sorted by (squared distance, index); `out` is cleared first. Ties at the
    /// k-th distance keep the smallest indices.
    pub fn k_nearest(&self, p: DVec3, k: usize, out: &mut Vec<(u32, f64)>) {
        out.clear();
        let k = k.min(self.len());
        if k == 0 {
            return;
        }
        // `out` is a max-heap of the best candidates so far; the bound is its top once full.
        let none = (f64::INFINITY, u32::MAX);
        self.branch_and_bound(p, none, |points, ids| {
            for (&q, &id) in points.iter().zip(ids) {
                let d2 = p.distance_squared(q);
                if out.len() < k {
                    out.push((id, d2));
                    let last = out.len() - 1;
                    sift_up(out, last);
                } else if !after(d2, id, out[0].1, out[0].0) {
                    out[0] = (id, d2);
                    sift_down(out, 0);
                }
            }
            if out.len() < k { none } else { (out[0].1, out[0].0) }
        });
        out.sort_unstable_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    }
}

/// Deterministic voxel-grid subsampling. Space is partitioned into cubes of side `cell` with
/// the origin at the points' bounding-box minimum `lo` (point `p` is in the cube
/// `floor((p - lo) / cell)`), and for every occupied cube the index of its point nearest to the
/// centroid of its points (summed in index order, then divided by their count) is kept, ties
/// going to the smallest index. Returns the kept indices in increasing order; all indices when
/// `cell` is not a positive finite number.
///
/// The points must be finite (checked in debug builds only). Cube indices saturate at
/// `u64::MAX` per axis, which only matters when the extent is more than 1.8e19 cells.
pub fn voxel_subsample(points: &[DVec3], cell: f64) -> Vec<u32> {
    assert!(points.len() <= u32::MAX as usize, "voxel_subsample: at most u32::MAX points");
    debug_assert!(points.iter().all(|p| p.is_finite()), "voxel_subsample: non-finite point");
    if !(cell > 0.0 && cell.is_finite()) || points.len() < 2 {
        return (0..points.len() as u32).collect();
    }
    let lo = points.par_iter().copied().reduce(|| DVec3::INFINITY, DVec3::min);
    let hi = points.par_iter().copied().reduce(|| DVec3::NEG_INFINITY, DVec3::max);
    // `(p - lo) / cell` is never negative, so the conversions to u64 below are floors.
    let cube = move |p: DVec3| (p - lo) / cell;
    // The cube index is monotone in the coordinate, so `cube(hi)` bounds every index.
    if cube(hi).max_element() < (1u64 << 21) as f64 {
        subsample_by_key(points, |p| {
            let c = cube(p);
            ((c.x as u64) << 42) | ((c.y as u64) << 21) | c.z as u64
        })
    } else {
        subsample_by_key(points, |p| {
            let c = cube(p);
            [c.x as u64, c.y as u64, c.z as u64]
        })
    }
}

/// `voxel_subsample` with the cube of a point given as an ordered key.
fn subsample_by_key<K: Ord + Copy + Send + Sync>(
    points: &[DVec3],
    key: impl Fn(DVec3) -> K + Sync,
) -> Vec<u32> {
    let mut keyed: Vec<(K, u32)> = points.par_iter().enumerate().map(|(i, &p)| (key(p), i as u32)).collect();
    // (key, index) pairs are distinct, so the unstable sort's order is unique.
    keyed.par_sort_unstable();
    // Runs of one cube, in index order; the cubes are split into parts processed in parallel
    // (a part boundary never falls inside a run, and the result is sorted at the end, so the
    // parts do not change it).
    let parts = 4 * rayon::current_num_threads();
    let mut bounds = vec![0];
    for t in 1..parts {
        let mut i = (t * keyed.len() / parts).max(bounds[t - 1]);
        while i > 0 && i < keyed.len() && keyed[i].0 == keyed[i - 1].0 {
            i += 1;
        }
        bounds.push(i);
    }
    bounds.push(keyed.len());
    let pick = |run: &[(K, u32)]| {
        let sum = run.iter().fold(DVec3::ZERO, |s, &(_, i)| s + points[i as usize]);
        let centroid = sum / run.len() as f64;
        let mut best = (f64::INFINITY, u32::MAX);
        for &(_, i) in run {
            let d2 = centroid.distance_squared(points[i as usize]);
            if d2 < best.0 || best.1 == u32::MAX {
                best = (d2, i);
            }
        }
        best.1
    };
    let mut kept: Vec<u32> = bounds
        .par_windows(2)
        .flat_map_iter(|w| keyed[w[0]..w[1]].chunk_by(|a, b| a.0 == b.0).map(pick))
        .collect();
    kept.par_sort_unstable();
    kept
}

const _: fn() = || {
    fn send_sync<T: Send + Sync>() {}
    send_sync::<PointTree>();
};

/// For each target, the index of its nearest `source` point (ties to the smaller index); 0
/// for every target when `source` is empty.
pub fn nearest_indices(source: &[glam::Vec3], targets: &[glam::Vec3]) -> Vec<u32> {
    let points: Vec<DVec3> = source.iter().map(|p| p.as_dvec3()).collect();
    let tree = PointTree::new(&points);
    targets.iter().map(|p| tree.nearest(p.as_dvec3()).map(|(i, _)| i).unwrap_or(0)).collect()
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use super::*;

    /// splitmix64.
    struct Rng(u64);
    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }
        /// Uniform in [0, 1).
        fn unit(&mut self) -> f64 {
            (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
        }
        fn below(&mut self, n: usize) -> usize {
            (self.next_u64() % n as u64) as usize
        }
        /// Uniform in the cube [-s, s]^3.
        fn point(&mut self, s: f64) -> DVec3 {
            DVec3::new(self.unit() * 2.0 - 1.0, self.unit() * 2.0 - 1.0, self.unit() * 2.0 - 1.0) * s
        }
    }

    /// 20K points: uniform, tight clusters, points on an integer lattice (many equal
    /// coordinates and equidistant neighbours) and exact duplicates of earlier points.
    fn cloud(seed: u64, n: usize) -> Vec<DVec3> {
        let mut rng = Rng(seed);
        let centres: Vec<DVec3> = (0..8).map(|_| rng.point(8.0)).collect();
        let mut points: Vec<DVec3> = Vec::with_capacity(n);
        while points.len() < n {
            let p = match rng.below(10) {
                0..=2 => rng.point(10.0),
                3..=5 => centres[rng.below(centres.len())] + rng.point(0.05),
                6 | 7 => {
                    DVec3::new(rng.below(9) as f64 - 4.0, rng.below(9) as f64 - 4.0, rng.below(3) as f64)
                }
                _ if !points.is_empty() => points[rng.below(points.len())],
                _ => continue,
            };
            points.push(p);
        }
        points
    }

    /// Queries: random, outside the cloud, on data points (zero distance, duplicates) and on
    /// lattice half-steps (equidistant ties).
    fn queries(rng: &mut Rng, points: &[DVec3], count: usize) -> Vec<DVec3> {
        (0..count)
            .map(|i| match i % 4 {
                0 => rng.point(11.0),
                1 => rng.point(3.0) + DVec3::new(0.0, 0.0, 30.0),
                2 => points[rng.below(points.len())],
                _ => DVec3::new(
                    rng.below(9) as f64 - 4.5,
                    rng.below(9) as f64 - 4.0,
                    rng.below(3) as f64 + 0.5,
                ),
            })
            .collect()
    }

    /// All points by (squared distance, index).
    fn brute_sorted(points: &[DVec3], p: DVec3) -> Vec<(u32, f64)> {
        let mut all: Vec<(u32, f64)> =
            points.iter().enumerate().map(|(i, &q)| (i as u32, p.distance_squared(q))).collect();
        all.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        all
    }

    fn brute_nearest(points: &[DVec3], p: DVec3) -> Option<(u32, f64)> {
        let mut best: Option<(u32, f64)> = None;
        for (i, &q) in points.iter().enumerate() {
            let d2 = p.distance_squared(q);
            if best.is_none_or(|b| d2 < b.1) {
                best = Some((i as u32, d2));
            }
        }
        best
    }

    /// Checks the tree's invariants: pre-order layout, tight boxes, leaf sizes, slot maps.
    fn check_structure(tree: &PointTree, points: &[DVec3]) {
        assert_eq!(tree.len(), points.len());
        if points.is_empty() {
            assert!(tree.nodes.is_empty());
            return;
        }
        assert_eq!(tree.nodes.len(), node_count(points.len()));
        let mut seen = vec![false; points.len()];
        for (slot, &id) in tree.ids.iter().enumerate() {
            assert!(!seen[id as usize]);
            seen[id as usize] = true;
            assert_eq!(tree.points[slot].to_array(), points[id as usize].to_array());
            assert_eq!(tree.slots[id as usize], slot as u32);
        }
        for (i, node) in tree.nodes.iter().enumerate() {
            let range = node.start as usize..node.end as usize;
            let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
            for &q in &tree.points[range.clone()] {
                (lo, hi) = (lo.min(q), hi.max(q));
            }
            assert_eq!((node.lo, node.hi), (lo, hi), "node {i}: box not tight");
            assert_eq!(node.min_id, *tree.ids[range.clone()].iter().min().unwrap());
            if node.right == 0 {
                assert!(range.len() <= LEAF_SIZE && !range.is_empty());
            } else {
                let (l, r) = (&tree.nodes[i + 1], &tree.nodes[node.right as usize]);
                assert_eq!((l.start, l.end, r.start, r.end), (node.start, r.start, l.end, node.end));
                assert_eq!(l.end - l.start, (node.end - node.start) / 2);
            }
        }
    }

    #[test]
    fn node_count_matches_the_recursive_definition() {
        fn naive(n: usize) -> usize {
            if n <= LEAF_SIZE { 1 } else { 1 + naive(n / 2) + naive(n - n / 2) }
        }
        for n in (1..3000).chain([12_345, 65_536, 100_001, 1 << 20]) {
            assert_eq!(node_count(n), naive(n), "n = {n}");
        }
    }

    #[test]
    fn queries_equal_brute_force() {
        let points = cloud(1, 20_000);
        let tree = PointTree::new(&points);
        check_structure(&tree, &points);
        for i in [0u32, 1, 777, 19_999] {
            assert_eq!(tree.point(i), points[i as usize]);
        }
        let mut rng = Rng(2);
        let mut out = Vec::new();
        let mut ties = 0;
        for p in queries(&mut rng, &points, 400) {
            let sorted = brute_sorted(&points, p);
            let best = brute_nearest(&points, p).unwrap();
            assert_eq!(best, sorted[0]);
            if sorted[1].1 == best.1 {
                ties += 1;
            }
            assert_eq!(tree.nearest(p), Some(best), "nearest to {p}");

            // nearest_within is strict.
            assert_eq!(tree.nearest_within(p, best.1), None);
            assert_eq!(tree.nearest_within(p, best.1.next_up()), Some(best));
            assert_eq!(tree.nearest_within(p, f64::INFINITY), Some(best));
            let r2 = rng.unit() * 4.0;
            assert_eq!(tree.nearest_within(p, r2), (best.1 < r2).then_some(best));

            // within: inclusive, sorted by index, appended after what `out` holds.
            for r2 in [rng.unit() * 2.0, sorted[57].1, 0.0, sorted[3].1.next_down()] {
                let mut expected: Vec<(u32, f64)> = sorted.iter().copied().filter(|e| e.1 <= r2).collect();
                expected.sort_by_key(|e| e.0);
                out.clear();
                out.push((u32::MAX, -1.0));
                tree.within(p, r2, &mut out);
                assert_eq!(out[0], (u32::MAX, -1.0));
                assert_eq!(&out[1..], &expected[..], "within {r2} of {p}");
            }

            for k in [1, 7, 100, points.len() + 5] {
                out.push((3, 3.0));
                tree.k_nearest(p, k, &mut out);
                assert_eq!(&out[..], &sorted[..k.min(points.len())], "{k} nearest to {p}");
            }
        }
        assert!(ties > 50, "the queries must exercise the tie rule ({ties} ties)");
    }

    #[test]
    fn empty_single_and_identical_points() {
        let mut out = vec![(9, 9.0)];
        let empty = PointTree::new(&[]);
        assert!(empty.is_empty());
        assert_eq!(empty.len(), 0);
        assert_eq!(empty.nearest(DVec3::ZERO), None);
        assert_eq!(empty.nearest_within(DVec3::ZERO, 1.0), None);
        empty.within(DVec3::ZERO, 1e300, &mut out);
        assert_eq!(out, [(9, 9.0)]);
        empty.k_nearest(DVec3::ZERO, 3, &mut out);
        assert!(out.is_empty());

        let p = DVec3::new(1.0, -2.0, 0.5);
        let single = PointTree::new(&[p]);
        assert_eq!((single.len(), single.is_empty()), (1, false));
        assert_eq!(single.point(0), p);
        assert_eq!(single.nearest(DVec3::ZERO), Some((0, 5.25)));
        assert_eq!(single.nearest_within(DVec3::ZERO, 5.25), None);
        assert_eq!(single.nearest_within(DVec3::ZERO, 5.26), Some((0, 5.25)));
        single.within(DVec3::ZERO, 5.25, &mut out);
        assert_eq!(out, [(0, 5.25)]);
        single.k_nearest(p, 4, &mut out);
        assert_eq!(out, [(0, 0.0)]);
        single.k_nearest(p, 0, &mut out);
        assert!(out.is_empty());
        // A NaN query point or radius finds nothing.
        assert_eq!(single.nearest(DVec3::new(f64::NAN, 0.0, 0.0)), None);
        single.within(p, f64::NAN, &mut out);
        single.k_nearest(DVec3::NAN, 1, &mut out);
        assert!(out.is_empty());

        let same = vec![p; 1000];
        let tree = PointTree::new(&same);
        check_structure(&tree, &same);
        let q = p + DVec3::new(0.25, 0.0, 0.0);
        assert_eq!(tree.nearest(q), Some((0, 0.0625)));
        assert_eq!(tree.nearest(p), Some((0, 0.0)));
        tree.k_nearest(q, 7, &mut out);
        assert_eq!(out, (0..7).map(|i| (i, 0.0625)).collect::<Vec<_>>());
        out.clear();
        tree.within(q, 0.0625, &mut out);
        assert_eq!(out, (0..1000).map(|i| (i, 0.0625)).collect::<Vec<_>>());
        out.clear();
        tree.within(q, 0.0624, &mut out);
        assert!(out.is_empty());
    }

    /// A point far away overflows the squared distance to infinity; it is still found.
    #[test]
    fn infinite_squared_distances() {
        let points = [DVec3::new(1e200, 0.0, 0.0), DVec3::new(-1e200, 0.0, 0.0)];
        let tree = PointTree::new(&points);
        assert_eq!(tree.nearest(DVec3::ZERO), Some((0, f64::INFINITY)));
        assert_eq!(tree.nearest_within(DVec3::ZERO, f64::INFINITY), None);
        let mut out = Vec::new();
        tree.k_nearest(DVec3::ZERO, 2, &mut out);
        assert_eq!(out, [(0, f64::INFINITY), (1, f64::INFINITY)]);
    }

    #[test]
    fn build_and_queries_are_identical_across_thread_counts() {
        // Large enough for the parallel build.
        let points = cloud(3, 150_000);
        let mut rng = Rng(4);
        let qs = queries(&mut rng, &points, 200);
        let run = |threads: usize| {
            crate::parallel::with_threads(threads, || {
                let tree = PointTree::new(&points);
                let mut answers = Vec::new();
                let mut out = Vec::new();
                for &p in &qs {
                    answers.push(tree.nearest(p));
                    out.clear();
                    tree.within(p, 0.01, &mut out);
                    answers.extend(out.iter().map(|&e| Some(e)));
                    tree.k_nearest(p, 9, &mut out);
                    answers.extend(out.iter().map(|&e| Some(e)));
                }
                (tree.nodes, tree.points.iter().map(|p| p.to_array()).collect::<Vec<_>>(), tree.ids, answers)
            })
            .unwrap()
        };
        assert!(points.len() > 4 * PARALLEL_BUILD);
        let one = run(1);
        assert!(one == run(2), "the tree differs between 1 and 2 threads");
        assert!(one == run(3), "the tree differs between 1 and 3 threads");
    }

    fn brute_voxel(points: &[DVec3], cell: f64) -> (Vec<u32>, HashMap<[i64; 3], Vec<u32>>) {
        let lo = points.iter().fold(DVec3::INFINITY, |a, &p| a.min(p));
        let key = |p: DVec3| {
            let c = ((p - lo) / cell).floor();
            [c.x as i64, c.y as i64, c.z as i64]
        };
        let mut cells: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
        for (i, &p) in points.iter().enumerate() {
            cells.entry(key(p)).or_default().push(i as u32);
        }
        let mut kept: Vec<u32> = cells
            .values()
            .map(|ids| {
                let sum = ids.iter().fold(DVec3::ZERO, |s, &i| s + points[i as usize]);
                let c = sum / ids.len() as f64;
                *ids.iter()
                    .min_by(|&&a, &&b| {
                        let (da, db) =
                            (c.distance_squared(points[a as usize]), c.distance_squared(points[b as usize]));
                        da.total_cmp(&db).then(a.cmp(&b))
                    })
                    .unwrap()
            })
            .collect();
        kept.sort_unstable();
        let cell_of: HashMap<[i64; 3], Vec<u32>> = kept.iter().fold(HashMap::new(), |mut m, &i| {
            m.entry(key(points[i as usize])).or_default().push(i);
            m
        });
        assert_eq!(cell_of.len(), cells.len());
        (kept, cell_of)
    }

    #[test]
    fn voxel_subsample_equals_brute_force() {
        let points = cloud(5, 20_000);
        for cell in [0.013, 0.1, 0.5, 1.0, 3.0, 100.0] {
            let kept = voxel_subsample(&points, cell);
            let (expected, kept_per_cell) = brute_voxel(&points, cell);
            assert!(kept.windows(2).all(|w| w[0] < w[1]), "sorted and distinct");
            assert!(kept_per_cell.values().all(|ids| ids.len() == 1), "one point per occupied cell");
            assert_eq!(kept, expected, "cell {cell}");
            if cell == 100.0 {
                assert_eq!(kept.len(), 1);
            }
        }
        // A grid too fine for the packed key (more than 2^21 cells along an axis).
        let kept = voxel_subsample(&points, 1e-6);
        assert_eq!(kept, brute_voxel(&points, 1e-6).0);
        let all: Vec<u32> = (0..points.len() as u32).collect();
        for cell in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(voxel_subsample(&points, cell), all);
        }
        assert!(voxel_subsample(&[], 1.0).is_empty());
        assert_eq!(voxel_subsample(&[DVec3::ONE], 1.0), [0]);
        // Identical points: one cell, the smallest index.
        assert_eq!(voxel_subsample(&[DVec3::ONE; 5], 1.0), [0]);
        let run = |threads| crate::parallel::with_threads(threads, || voxel_subsample(&points, 0.2)).unwrap();
        assert_eq!(run(1), run(2));
    }
}
