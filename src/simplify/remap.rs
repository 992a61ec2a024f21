//! The injectivity constraint: every original vertex's normal-volume parameters over the
//! current mesh, kept equal to `Param::build`'s global definition while the mesh collapses.
//!
//! A collapse changes the normal-volumes of a patch of triangles (the 2-neighbourhood) and no
//! others. A point's answer can then change only if it was mapped into the patch (P1), or if a
//! new patch normal-volume now holds it with a smaller |d| (P2). For P1 points the new answer is
//! the best over the new patch and, when that is worse than the old answer, over the unchanged
//! triangles within reach (which could not beat the old answer, so cannot beat a better new
//! one). P2 candidates are the points within reach of the patch: |x - p| <= |d| bounds how far
//! a solution lies from its base point.

use glam::DVec3;
use rayon::prelude::*;

use crate::mesh::vertex_rings;
use crate::param::check::triangle_flags;
use crate::param::mapper::{Corners, Prepared, better, solve_prepared};
use crate::param::{PointParam, PointStatus};
use crate::spatial::{BoxBvh, closest_point_on_triangle};

/// Why a collapse fails the constraint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Failure {
    Unmappable,
    Eq10,
    MappedFlip,
    Fold,
}

/// Does the normal-volume map of `c` fold (Jacobian <= 0) anywhere over the triangle for some
/// d in [lo, hi]? For a fixed d the Jacobian det(dx/dalpha, dx/dbeta, n(alpha, beta)) is linear
/// in the barycentrics (only n depends on them), so its minimum over the triangle is at a
/// corner, where it is a quadratic in d.
pub(crate) fn folds_within(c: &Corners, lo: f64, hi: f64) -> bool {
    let (a, b) = (c.v[0] - c.v[2], c.n[0] - c.n[2]);
    let (e, f) = (c.v[1] - c.v[2], c.n[1] - c.n[2]);
    let (q0, q1, q2) = (a.cross(e), a.cross(f) + b.cross(e), b.cross(f));
    c.n.iter().any(|n| {
        let (c0, c1, c2) = (q0.dot(*n), q1.dot(*n), q2.dot(*n));
        let at = |d: f64| c0 + d * (c1 + d * c2);
        let mut min = at(lo).min(at(hi)).min(c0);
        let vertex = -c1 / (2.0 * c2);
        if c2 > 0.0 && vertex > lo && vertex < hi {
            min = min.min(at(vertex));
        }
        // NaN (a degenerate corner) counts as folded.
        min.is_nan() || min <= 0.0
    })
}

/// A uniform grid over a box, cells of side `h`.
#[derive(Clone, Debug)]
struct Grid {
    lo: DVec3,
    inv_h: f64,
    dims: [usize; 3],
}

impl Grid {
    /// At most `max_cells` cells of side >= h over [lo, hi].
    fn new(lo: DVec3, hi: DVec3, h: f64, max_cells: usize) -> Grid {
        let ext = (hi - lo).max(DVec3::splat(1e-30));
        let mut h = h.max(1e-30);
        loop {
            let dims = [0, 1, 2].map(|a| ((ext[a] / h).ceil() as usize).max(1));
            if dims.iter().product::<usize>() <= max_cells {
                return Grid { lo, inv_h: 1.0 / h, dims };
            }
            h *= 1.25;
        }
    }

    fn h(&self) -> f64 {
        1.0 / self.inv_h
    }

    fn coord(&self, p: DVec3, axis: usize) -> usize {
        // For c >= 0 the cast truncates, which is floor; below 0 (and NaN) the cell is 0. (No
        // `floor` call: without SSE4.1 it is a libm call, 2 % of a run.)
        let c = (p[axis] - self.lo[axis]) * self.inv_h;
        if c > 0.0 { (c as usize).min(self.dims[axis] - 1) } else { 0 }
    }

    /// Cell coordinate ranges (inclusive) covering [lo, hi].
    fn range(&self, lo: DVec3, hi: DVec3) -> [[usize; 2]; 3] {
        [0, 1, 2].map(|a| [self.coord(lo, a), self.coord(hi, a)])
    }

    fn index(&self, x: usize, y: usize, z: usize) -> usize {
        (z * self.dims[1] + y) * self.dims[0] + x
    }

    fn cells(&self) -> usize {
        self.dims.iter().product()
    }

    fn for_cells(&self, r: [[usize; 2]; 3], mut f: impl FnMut(usize)) {
        for z in r[2][0]..=r[2][1] {
            for y in r[1][0]..=r[1][1] {
                for x in r[0][0]..=r[0][1] {
                    f(self.index(x, y, z));
                }
            }
        }
    }
}

/// The triangles' corners as a collapse under test leaves them: the patch's own, computed
/// for the test, over the working mesh's (which the test does not change, so that several
/// collapses can be tested side by side).
#[derive(Clone, Copy)]
pub(crate) struct Geometry<'a> {
    mesh: &'a [Corners],
    /// Per slot: 0 = as in `mesh`, k = `patch[k - 1]` (empty: no patch).
    patch_at: &'a [u32],
    patch: &'a [Corners],
}

impl<'a> Geometry<'a> {
    pub fn plain(mesh: &'a [Corners]) -> Geometry<'a> {
        Geometry { mesh, patch_at: &[], patch: &[] }
    }

    #[inline]
    fn get(&self, t: u32) -> &'a Corners {
        match self.patch_at.get(t as usize) {
            Some(&k) if k != 0 => &self.patch[k as usize - 1],
            _ => &self.mesh[t as usize],
        }
    }
}

/// A box: its lowest and highest corners.
type Bounds = (DVec3, DVec3);

fn triangle_box(c: &Corners) -> Bounds {
    (c.v[0].min(c.v[1]).min(c.v[2]), c.v[0].max(c.v[1]).max(c.v[2]))
}

/// Triangle slots with their boxes side by side: a point's search tests every box of a patch
/// but solves on few of its triangles, so the pruning loop touches boxes only (48 bytes a slot)
/// and reads a triangle's corners when its box is within reach.
struct Slots {
    t: Vec<u32>,
    lo: Vec<DVec3>,
    hi: Vec<DVec3>,
    /// A small grid over the slots' boxes (`Slots::indexed`), for the patches that many points
    /// search: late in a run a patch holds thousands of points and tens of triangles.
    index: Option<LocalGrid>,
}

/// The slots (indices into a `Slots`) overlapping each cell of a uniform grid (CSR).
struct LocalGrid {
    grid: Grid,
    start: Vec<u32>,
    ids: Vec<u32>,
}

/// Below this many slots a point tests every box (measured on the horse: the index pays from
/// about a dozen).
const INDEXED_SLOTS: usize = 12;

impl Slots {
    fn new(ts: &[u32], geo: &Geometry) -> Slots {
        let (lo, hi) = ts.iter().map(|&t| triangle_box(geo.get(t))).unzip();
        Slots { t: ts.to_vec(), lo, hi, index: None }
    }

    /// Slots outside the patch under test, whose stored boxes are current.
    fn stored(ts: &[u32], boxes: &[(DVec3, DVec3)]) -> Slots {
        let (lo, hi) = ts.iter().map(|&t| boxes[t as usize]).unzip();
        Slots { t: ts.to_vec(), lo, hi, index: None }
    }

    /// `new` with the local grid (about four cells a slot along the patch's longest side).
    fn indexed(ts: &[u32], geo: &Geometry) -> Slots {
        let mut s = Slots::new(ts, geo);
        if s.len() < INDEXED_SLOTS {
            return s;
        }
        let (lo, hi) = s.bounds();
        let per_axis = ((4 * s.len()) as f64).cbrt().ceil();
        let grid = Grid::new(lo, hi, (hi - lo).max_element() / per_axis, 4096);
        let mut start = vec![0u32; grid.cells() + 1];
        for k in 0..s.len() {
            grid.for_cells(grid.range(s.lo[k], s.hi[k]), |c| start[c + 1] += 1);
        }
        for c in 0..grid.cells() {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut ids = vec![0u32; start[grid.cells()] as usize];
        for k in 0..s.len() {
            grid.for_cells(grid.range(s.lo[k], s.hi[k]), |c| {
                ids[fill[c] as usize] = k as u32;
                fill[c] += 1;
            });
        }
        s.index = Some(LocalGrid { grid, start, ids });
        s
    }

    fn len(&self) -> usize {
        self.t.len()
    }

    /// Calls `f` with the slots whose boxes may lie within r of x, ascending: all of them
    /// without an index (a superset either way; `f`'s distance test decides).
    fn for_near(&self, x: DVec3, r: f64, mut f: impl FnMut(usize)) {
        let Some(g) = &self.index else {
            return (0..self.len()).for_each(f);
        };
        let range = g.grid.range(x - DVec3::splat(r), x + DVec3::splat(r));
        let cell = |c: usize| &g.ids[g.start[c] as usize..g.start[c + 1] as usize];
        if range.iter().all(|[a, b]| a == b) {
            // One cell (most points: their reach is small): its list is ascending already.
            let c = g.grid.index(range[0][0], range[1][0], range[2][0]);
            return cell(c).iter().for_each(|&k| f(k as usize));
        }
        with_scratch(|near| {
            g.grid.for_cells(range, |c| near.extend_from_slice(cell(c)));
            near.sort_unstable();
            near.dedup();
            near.iter().for_each(|&k| f(k as usize));
        });
    }

    /// The union of the boxes.
    fn bounds(&self) -> (DVec3, DVec3) {
        let lo = self.lo.iter().fold(DVec3::splat(f64::INFINITY), |a, b| a.min(*b));
        let hi = self.hi.iter().fold(DVec3::splat(f64::NEG_INFINITY), |a, b| a.max(*b));
        (lo, hi)
    }
}

thread_local! {
    /// A candidate list per thread, reused by every point's search (cleared before use).
    static SCRATCH: std::cell::RefCell<Vec<u32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Runs `f` with this thread's scratch list, empty. A nested call (none today) gets a fresh one.
fn with_scratch<R>(f: impl FnOnce(&mut Vec<u32>) -> R) -> R {
    SCRATCH.with(|cell| match cell.try_borrow_mut() {
        Ok(mut list) => {
            list.clear();
            f(&mut list)
        }
        Err(_) => f(&mut Vec::new()),
    })
}

/// The squared distance from x to the box [lo, hi].
#[inline]
fn box_distance2(lo: DVec3, hi: DVec3, x: DVec3) -> f64 {
    (lo - x).max(x - hi).max(DVec3::ZERO).length_squared()
}

/// Points above this many per evaluation are re-mapped in parallel (measured: below a few
/// hundred, waking the pool costs more than the work).
const PARALLEL_POINTS: usize = 1024;

/// The grids' cells at most, for a scan of `points` points: about four a point, from 2^18 to
/// 2^24. A surface fills a small part of a dense grid, so at a fixed 2^18 the cells of a
/// multi-million-point scan held hundreds of points each, and every collapse scanned them all
/// for candidates from outside its patch (82 % of the 5.2 M-triangle scan's samples). The
/// horse after two subdivisions (775,730 points) to 10,000: 307 s at 2^18, 236 s at 2^20,
/// 198 s at 2^22 (this rule), the same control byte for byte. The 5.2 M-triangle scan's
/// pipeline, with 2^24 cells, peaked at 3.60 GB.
fn max_cells(points: usize) -> usize {
    points.saturating_mul(4).next_power_of_two().clamp(1 << 18, 1 << 24)
}

/// The first stage of an evaluation re-maps this many points nearest the collapse, the
/// second eight times as many, the third the rest.
const STAGE_POINTS: usize = 64;

/// Per-evaluation marks (`Injectivity::evaluate`), all clear between evaluations; one set per
/// evaluation running at a time.
#[derive(Default)]
pub(crate) struct Marks {
    /// Per triangle slot of the old patch: 1 + its index in the new patch, or `DEAD`.
    patch_at: Vec<u32>,
    /// Per point: 1 + its index in the evaluation's changed list (0 = unchanged).
    changed_at: Vec<u32>,
    /// Per point: to be re-mapped, answer not final yet.
    pending: Vec<bool>,
    /// Per original triangle: tested.
    checked: Vec<bool>,
    /// The points and original triangles marked, to clear.
    points: Vec<u32>,
    tris: Vec<u32>,
    /// Original triangles around settled points that wait for a pending vertex (kept empty).
    waiting: Vec<u32>,
}

/// `Marks::patch_at` of a slot of the old patch that the collapse removes.
const DEAD: u32 = u32::MAX;

/// What an evaluation read of the constraint's state, beyond the collapse's own patch: if a
/// later-applied collapse changed none of it (`Writes::conflicts`), the verdict still holds.
#[derive(Clone, Debug, Default)]
pub(crate) struct Reads {
    /// Off (`Default`): nothing is listed, for a verdict used at once.
    record: bool,
    /// Triangle slots whose corners or points it read.
    tris: Vec<u32>,
    /// Points whose answers it read.
    points: Vec<u32>,
    /// The new patch's box: points within their reach of it were candidates.
    patch_box: Option<Bounds>,
    /// The union of the boxes in which contested points searched unchanged triangles.
    settle_box: Option<Bounds>,
}

/// What an applied collapse changed in the constraint's state.
#[derive(Clone, Debug, Default)]
pub(crate) struct Writes {
    /// Slots whose corners, grid cells or points changed.
    pub tris: Vec<u32>,
    /// Points whose answers changed, with their positions and new reach.
    pub points: Vec<(u32, DVec3, f64)>,
    /// The union of the changed slots' boxes, before and after.
    tri_box: Option<Bounds>,
}

impl Reads {
    /// Lists what is read, starting with the mesh's topology around these slots.
    pub fn recording(slots: &[u32]) -> Reads {
        Reads { record: true, tris: slots.to_vec(), ..Reads::default() }
    }
}

fn union(a: Option<Bounds>, b: Bounds) -> Option<Bounds> {
    Some(a.map_or(b, |(lo, hi)| (lo.min(b.0), hi.max(b.1))))
}

fn boxes_overlap(a: Bounds, b: Bounds) -> bool {
    a.0.cmple(b.1).all() && b.0.cmple(a.1).all()
}

impl Writes {
    /// A collapse's writes without the constraint: its patch's slots.
    pub fn of_slots(slots: &[u32]) -> Writes {
        Writes { tris: slots.to_vec(), ..Writes::default() }
    }

    /// Could these changes alter an evaluation that read `reads`? The slots and points are
    /// compared by the caller's marks (`tri_marked`, `point_marked`: this write's, set).
    pub fn conflicts(&self, reads: &Reads, tri_marked: &[bool], point_marked: &[bool]) -> bool {
        reads.tris.iter().any(|&t| tri_marked[t as usize])
            || reads.points.iter().any(|&i| point_marked[i as usize])
            || matches!((self.tri_box, reads.settle_box), (Some(a), Some(b)) if boxes_overlap(a, b))
            || reads.patch_box.is_some_and(|(lo, hi)| {
                self.points.iter().any(|&(_, x, r)| box_distance2(lo, hi, x) <= r * r)
            })
    }
}

pub(crate) struct Injectivity {
    points: Vec<DVec3>,
    /// Points under the constraint (referenced by a triangle and mapped on the input).
    constrained: Vec<bool>,
    pub assign: Vec<PointParam>,
    /// Constrained points mapped into each triangle slot.
    bucket: Vec<Vec<u32>>,
    /// Original triangles and, per point, the original triangles around it (CSR).
    orig: Vec<[u32; 3]>,
    orig_start: Vec<u32>,
    orig_of: Vec<u32>,
    /// Original triangles that fail the test on the input itself: left out.
    pub excluded: Vec<bool>,
    limit: f64,
    tol: f64,
    /// `SimplifyOptions::fold_guard`.
    fold_guard: Option<f64>,
    /// Every constrained point with |d| > wide_d is in `wide` (maybe with stale entries).
    wide_d: f64,
    wide: Vec<u32>,
    in_wide: Vec<bool>,
    /// The reach boxes of `wide`'s points when the tree was built (ids index
    /// `wide_tree_ids`), and the wide points that joined or whose |d| grew since: candidates
    /// from `wide` are the tree's boxes that meet a patch, and these.
    wide_tree: BoxBvh,
    wide_tree_ids: Vec<u32>,
    wide_recent: Vec<u32>,
    grid: Grid,
    /// Triangle slots per cell (by triangle box) and each slot's cell range.
    tri_cells: Vec<Vec<u32>>,
    tri_range: Vec<Option<[[usize; 2]; 3]>>,
    /// Each slot's box, as inserted (current for every slot outside a patch under test).
    tri_box: Vec<(DVec3, DVec3)>,
    /// Constrained points sorted by cell (CSR), and their positions in the same order.
    point_start: Vec<u32>,
    point_ids: Vec<u32>,
    point_pos: Vec<DVec3>,
}

impl Injectivity {
    /// The constraint over the input itself: `corners` are its triangles (slot = index).
    pub fn new(
        points: Vec<DVec3>,
        orig: Vec<[u32; 3]>,
        corners: &[Corners],
        limit: f64,
        tol: f64,
        fold_guard: Option<f64>,
    ) -> Injectivity {
        let n = points.len();
        let geo = &Geometry::plain(corners);
        let (orig_start, orig_of) = vertex_rings(&orig, n);
        let unmapped =
            PointParam { triangle: 0, alpha: 0.0, beta: 0.0, d: 0.0, status: PointStatus::Outside };
        let mut s = Injectivity {
            points,
            constrained: vec![false; n],
            assign: vec![unmapped; n],
            bucket: vec![Vec::new(); corners.len()],
            excluded: Vec::new(),
            orig,
            orig_start,
            orig_of,
            limit,
            tol,
            fold_guard,
            wide_d: 0.0,
            wide: Vec::new(),
            in_wide: vec![false; n],
            wide_tree: BoxBvh::new(&[]),
            wide_tree_ids: Vec::new(),
            wide_recent: Vec::new(),
            grid: Grid::new(DVec3::ZERO, DVec3::ONE, 1.0, 1),
            tri_cells: Vec::new(),
            tri_range: vec![None; corners.len()],
            tri_box: vec![(DVec3::ZERO, DVec3::ZERO); corners.len()],
            point_start: Vec::new(),
            point_ids: Vec::new(),
            point_pos: Vec::new(),
        };
        let alive: Vec<u32> = (0..corners.len() as u32).collect();
        s.rebuild_grid(&alive, corners);
        // A vertex solves at d = 0 on its own triangles; only triangles within reach(0) of it
        // can tie, so the grid around it settles the definition's answer.
        let initial: Vec<Option<PointParam>> = (0..n)
            .into_par_iter()
            .map(|i| {
                let x = s.points[i];
                let mut best = None;
                let own = Slots::stored(s.triangles_of(i as u32), &s.tri_box);
                for k in 0..own.len() {
                    s.consider(x, &own, k, geo, &mut best);
                }
                let b = best?;
                let r = DVec3::splat(s.reach(b.d));
                let mut near = Vec::new();
                s.triangles_near(x - r, x + r, &mut near);
                let near = Slots::stored(&near, &s.tri_box);
                for k in 0..near.len() {
                    s.consider(x, &near, k, geo, &mut best);
                }
                best
            })
            .collect();
        for (i, p) in initial.into_iter().enumerate() {
            // Unreferenced points, and points none of whose triangles holds them (degenerate
            // triangles), are not constrained; they get the definition's answer at the end.
            if let Some(p) = p {
                s.assign[i] = p;
                s.constrained[i] = true;
                s.bucket[p.triangle as usize].push(i as u32);
            }
        }
        s.excluded = (0..s.orig.len()).map(|t| s.flags(t, &|i| s.assign[i as usize], geo) != 0).collect();
        s.rebuild_grid(&alive, corners);
        s.rebuild_wide();
        s
    }

    /// The original triangles around point i.
    fn triangles_of(&self, i: u32) -> &[u32] {
        &self.orig_of[self.orig_start[i as usize] as usize..self.orig_start[i as usize + 1] as usize]
    }

    /// The flags of original triangle t with point parameters from `param`.
    fn flags(&self, t: usize, param: &impl Fn(u32) -> PointParam, geo: &Geometry) -> u8 {
        let tri = self.orig[t];
        let mut base = [(DVec3::ZERO, DVec3::ZERO); 3];
        for (b, &v) in base.iter_mut().zip(&tri) {
            let p = param(v);
            if p.status != PointStatus::Mapped {
                return crate::param::TriangleFlags::UNMAPPED_VERTEX;
            }
            let c = geo.get(p.triangle);
            *b = (c.base(p.alpha, p.beta), c.normal(p.alpha, p.beta));
        }
        triangle_flags(tri.map(|v| self.points[v as usize]), base)
    }

    /// Cell side of the current grid.
    pub fn cell_size(&self) -> f64 {
        self.grid.h()
    }

    /// Rebuilds the grids for the triangles `alive` (cells of about the mean triangle size).
    pub fn rebuild_grid(&mut self, alive: &[u32], corners: &[Corners]) {
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        let mut size = 0.0;
        for &t in alive {
            let (a, b) = triangle_box(&corners[t as usize]);
            lo = lo.min(a);
            hi = hi.max(b);
            size += (b - a).max_element();
        }
        for p in &self.points {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        let h = (size / alive.len().max(1) as f64).max((hi - lo).max_element() * 1e-6);
        self.grid = Grid::new(lo, hi, h, max_cells(self.points.len()));
        self.tri_cells = vec![Vec::new(); self.grid.cells()];
        self.tri_range.iter_mut().for_each(|r| *r = None);
        for &t in alive {
            self.insert_triangle(t, &corners[t as usize]);
        }
        let cell_of: Vec<usize> = self
            .points
            .iter()
            .map(|&p| self.grid.index(self.grid.coord(p, 0), self.grid.coord(p, 1), self.grid.coord(p, 2)))
            .collect();
        let mut start = vec![0u32; self.grid.cells() + 1];
        for (i, &c) in cell_of.iter().enumerate() {
            if self.constrained[i] {
                start[c + 1] += 1;
            }
        }
        for c in 0..self.grid.cells() {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut ids = vec![0u32; start[self.grid.cells()] as usize];
        for (i, &c) in cell_of.iter().enumerate() {
            if self.constrained[i] {
                ids[fill[c] as usize] = i as u32;
                fill[c] += 1;
            }
        }
        self.point_pos = ids.iter().map(|&i| self.points[i as usize]).collect();
        self.point_start = start;
        self.point_ids = ids;
    }

    fn insert_triangle(&mut self, t: u32, c: &Corners) {
        let (lo, hi) = triangle_box(c);
        let r = self.grid.range(lo, hi);
        let cells = &mut self.tri_cells;
        self.grid.for_cells(r, |i| cells[i].push(t));
        self.tri_range[t as usize] = Some(r);
        self.tri_box[t as usize] = (lo, hi);
    }

    fn remove_triangle(&mut self, t: u32) {
        if let Some(r) = self.tri_range[t as usize].take() {
            let cells = &mut self.tri_cells;
            self.grid.for_cells(r, |i| {
                if let Some(k) = cells[i].iter().position(|&u| u == t) {
                    cells[i].swap_remove(k);
                }
            });
        }
    }

    fn rebuild_wide(&mut self) {
        let n = self.points.len();
        loop {
            self.wide.clear();
            self.in_wide.iter_mut().for_each(|w| *w = false);
            for i in 0..n {
                if self.constrained[i] && self.assign[i].d.abs() > self.wide_d {
                    self.wide.push(i as u32);
                    self.in_wide[i] = true;
                }
            }
            if self.wide.len() <= (n / 100).max(64) {
                return self.rebuild_wide_tree();
            }
            self.wide_d = if self.wide_d > 0.0 { self.wide_d * 2.0 } else { self.grid.h() * 1e-3 };
        }
    }

    fn rebuild_wide_tree(&mut self) {
        let boxes: Vec<(DVec3, DVec3)> = self
            .wide
            .iter()
            .map(|&i| {
                let (x, r) = (self.points[i as usize], self.reach(self.assign[i as usize].d));
                // Widened past the rounding of x -/+ r: within reach, a point's box meets the
                // patch's whatever the rounding (the exact test decides).
                let r = DVec3::splat(r + 1e-9 * (x.abs().max_element() + r));
                (x - r, x + r)
            })
            .collect();
        self.wide_tree = BoxBvh::new(&boxes);
        self.wide_tree_ids.clone_from(&self.wide);
        self.wide_recent.clear();
    }

    /// Triangles whose boxes overlap [lo, hi], ascending.
    fn triangles_near(&self, lo: DVec3, hi: DVec3, out: &mut Vec<u32>) {
        out.clear();
        let range = self.grid.range(lo, hi);
        self.grid.for_cells(range, |i| out.extend(&self.tri_cells[i]));
        out.sort_unstable();
        out.dedup();
    }

    fn reach(&self, d: f64) -> f64 {
        d.abs() * (1.0 + 4.0 * self.tol) + 1e-12 * self.limit
    }

    /// Solves x on slot `k` of `slots` (see `consider_box`).
    #[inline]
    fn consider(&self, x: DVec3, slots: &Slots, k: usize, geo: &Geometry, best: &mut Option<PointParam>) {
        self.consider_box(x, slots.t[k], (slots.lo[k], slots.hi[k]), geo, best)
    }

    /// Solves x on triangle slot t, whose box is (lo, hi), unless the box or the triangle lies
    /// beyond the reach of the current best answer (squared distances: the reach's slack
    /// covers the rounding).
    #[inline]
    fn consider_box(
        &self,
        x: DVec3,
        t: u32,
        (lo, hi): (DVec3, DVec3),
        geo: &Geometry,
        best: &mut Option<PointParam>,
    ) {
        let c = geo.get(t);
        let within = best.map_or(self.limit, |b| self.reach(b.d));
        if best.is_some() {
            let r2 = within * within;
            if box_distance2(lo, hi, x) > r2
                || x.distance_squared(closest_point_on_triangle(x, c.v[0], c.v[1], c.v[2]).0) > r2
            {
                return;
            }
        }
        solve_prepared(x, c, &Prepared::new(c), self.limit, within, self.tol, |alpha, beta, d| {
            if better(d, t, best) {
                *best = Some(PointParam { triangle: t, alpha, beta, d, status: PointStatus::Mapped });
            }
        });
    }

    /// The best answer of a point mapped into the old patch over the new patch, and whether
    /// unchanged triangles could still beat it. None if no new patch normal-volume holds it.
    fn remap_inside(&self, i: u32, patch: &Slots, geo: &Geometry) -> Option<(PointParam, bool)> {
        let x = self.points[i as usize];
        let was = self.assign[i as usize];
        let mut best = None;
        // The old triangle first (if it survives) for a tight bound.
        let own = patch.t.binary_search(&was.triangle).ok();
        if let Some(k) = own {
            self.consider(x, patch, k, geo, &mut best);
        }
        if let Some(b) = best {
            patch.for_near(x, self.reach(b.d), |k| {
                if Some(k) != own {
                    self.consider(x, patch, k, geo, &mut best);
                }
            });
        } else {
            // The point left its triangle: its new one is most likely the nearest, and once
            // that one holds it the bound prunes the rest. The minimum does not depend on the
            // order, but for points within the barycentric slack of an edge at |d| near 0,
            // where the reach bound can prune a neighbour in one order and not in another.
            let mut order: Vec<(f64, usize)> =
                (0..patch.len()).map(|k| (box_distance2(patch.lo[k], patch.hi[k], x), k)).collect();
            order.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            for (_, k) in order {
                if Some(k) != own {
                    self.consider(x, patch, k, geo, &mut best);
                }
            }
        }
        // Unchanged triangles lost to the old answer, so they cannot beat a better new one.
        best.map(|b| (b, !better(b.d, b.triangle, &Some(was))))
    }

    /// The new answer of a point mapped outside the patch, if a new patch normal-volume beats
    /// its current one.
    fn remap_outside(&self, i: u32, patch: &Slots, geo: &Geometry) -> Option<PointParam> {
        let x = self.points[i as usize];
        let was = self.assign[i as usize];
        let mut best = Some(was);
        patch.for_near(x, self.reach(was.d), |k| self.consider(x, patch, k, geo, &mut best));
        best.filter(|b| b.triangle != was.triangle)
    }

    /// Clear marks for `evaluate`.
    pub fn marks(&self) -> Marks {
        Marks {
            patch_at: vec![0; self.bucket.len()],
            changed_at: vec![0; self.points.len()],
            pending: vec![false; self.points.len()],
            checked: vec![false; self.orig.len()],
            points: Vec::new(),
            tris: Vec::new(),
            waiting: Vec::new(),
        }
    }

    /// Tests a collapse: `old` are the triangle slots whose normal-volumes changed or vanished
    /// (ascending), `new` the surviving ones among them (ascending), `patch` their corners
    /// after the collapse (in `new`'s order) and `mesh` every other slot's, `focus` where it
    /// moved a vertex to. Returns every point whose answer changes, with its new answer, by
    /// point; lists in `reads` what else of the constraint's state the verdict depends on.
    /// Read-only but for `marks`, which it leaves clear.
    #[allow(clippy::too_many_arguments)]
    pub fn evaluate(
        &self,
        marks: &mut Marks,
        old: &[u32],
        new: &[u32],
        mesh: &[Corners],
        patch: &[Corners],
        corner_ids: &[[u32; 3]],
        focus: DVec3,
        reads: &mut Reads,
    ) -> Result<Vec<(u32, PointParam)>, Failure> {
        let mut patch_at = std::mem::take(&mut marks.patch_at);
        for &t in old {
            patch_at[t as usize] = DEAD;
        }
        for (k, &t) in new.iter().enumerate() {
            patch_at[t as usize] = k as u32 + 1;
        }
        let geo = Geometry { mesh, patch_at: &patch_at, patch };
        let result = self.evaluate_marked(old, new, corner_ids, &geo, focus, marks, reads);
        for &t in old {
            patch_at[t as usize] = 0;
        }
        marks.patch_at = patch_at;
        for i in marks.points.drain(..) {
            marks.changed_at[i as usize] = 0;
            marks.pending[i as usize] = false;
        }
        for t in marks.tris.drain(..) {
            marks.checked[t as usize] = false;
        }
        marks.waiting.clear();
        result
    }

    /// `evaluate` with the old patch marked in `geo`; leaves its other marks listed in
    /// `marks.points` and `marks.tris` for the caller to clear.
    ///
    /// Most collapses late in a run are refused, and each of those would re-map thousands of
    /// points, so the points are settled in stages, nearest `focus` first (where a collapse
    /// fails), and every original triangle is tested as soon as its three answers are final:
    /// a refused collapse usually stops in the first stage. Accept or refuse, the verdict is
    /// the one all the points together give; only which failure is counted can differ.
    #[allow(clippy::too_many_arguments)]
    fn evaluate_marked(
        &self,
        old: &[u32],
        new: &[u32],
        corner_ids: &[[u32; 3]],
        geo: &Geometry,
        focus: DVec3,
        marks: &mut Marks,
        reads: &mut Reads,
    ) -> Result<Vec<(u32, PointParam)>, Failure> {
        let in_old = geo.patch_at;
        // The points mapped into the old patch, by distance to `focus`: each stage is sorted
        // only when it is reached (most refusals stop in the first), and since the order is
        // total, the stages hold what a sort of them all would put there.
        let mut by_distance: Vec<(f64, u32)> = old
            .iter()
            .flat_map(|&t| self.bucket[t as usize].iter())
            .map(|&i| (self.points[i as usize].distance_squared(focus), i))
            .collect();
        let inside_count = by_distance.len();
        let patch = Slots::indexed(new, geo);
        // Candidates from elsewhere: within reach of the new patch's box.
        let (lo, hi) = patch.bounds();
        let mut outside = Vec::new();
        if !new.is_empty() {
            let pad = DVec3::splat(self.reach(self.wide_d));
            let range = self.grid.range(lo - pad, hi + pad);
            let in_reach = |i: u32| {
                let a = &self.assign[i as usize];
                let r = self.reach(a.d);
                in_old[a.triangle as usize] == 0 && box_distance2(lo, hi, self.points[i as usize]) <= r * r
            };
            // A point outside `wide` has |d| <= wide_d, so its reach is within the pad: the
            // cell's own copy of the positions (read in order) rules most points out before
            // their answers are read (at random: on a 5 M-triangle scan those reads were most
            // of the run).
            let pad2 = pad.x * pad.x;
            self.grid.for_cells(range, |c| {
                let cell = self.point_start[c] as usize..self.point_start[c + 1] as usize;
                for (&i, &x) in self.point_ids[cell.clone()].iter().zip(&self.point_pos[cell]) {
                    if box_distance2(lo, hi, x) <= pad2 && !self.in_wide[i as usize] && in_reach(i) {
                        outside.push(i);
                    }
                }
            });
            // Points of `wide` (up to 2 % of a scan's, too many to test every one at every
            // collapse): a point within its reach of the patch has its reach box meet the
            // patch's box, in the tree unless its |d| grew since, and then it is recent.
            let wide_ids =
                self.wide_tree.overlapping(lo, hi).into_iter().map(|k| self.wide_tree_ids[k as usize]);
            let wide = wide_ids.chain(self.wide_recent.iter().copied());
            outside.extend(wide.filter(|&i| self.in_wide[i as usize] && in_reach(i)));
            outside.sort_unstable();
            outside.dedup();
        }
        for i in by_distance.iter().map(|p| p.1).chain(outside.iter().copied()) {
            marks.pending[i as usize] = true;
            marks.points.push(i);
        }
        if reads.record {
            reads.tris.extend_from_slice(old);
            reads.points.extend(by_distance.iter().map(|p| p.1).chain(outside.iter().copied()));
            if !new.is_empty() {
                reads.patch_box = union(reads.patch_box, (lo, hi));
            }
        }
        // A point mapped into the old patch: its best over the new patch and, when that is
        // worse than its old answer, over the unchanged triangles within its reach.
        let map_inside = |&i: &u32| {
            let (p, open) = self.remap_inside(i, &patch, geo)?;
            Some(if open { self.settle(i, p, in_old, geo) } else { (p, None) })
        };
        let mut changed: Vec<(u32, PointParam)> = Vec::with_capacity(inside_count);
        let mut inside: Vec<u32> = Vec::with_capacity(inside_count);
        let nearer = |a: &(f64, u32), b: &(f64, u32)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
        let mut start = 0;
        for end in [STAGE_POINTS, 8 * STAGE_POINTS, usize::MAX] {
            let rest = &mut by_distance[start..];
            let len = end.min(inside_count) - start;
            if len == 0 {
                break;
            }
            if len < rest.len() {
                rest.select_nth_unstable_by(len - 1, nearer);
            }
            rest[..len].sort_unstable_by(nearer);
            inside.extend(rest[..len].iter().map(|p| p.1));
            let stage = &inside[start..];
            start += len;
            let results: Vec<Option<(PointParam, Option<Bounds>)>> = if stage.len() >= PARALLEL_POINTS {
                stage.par_iter().map(map_inside).collect()
            } else {
                stage.iter().map(map_inside).collect()
            };
            for (&i, r) in stage.iter().zip(results) {
                let (p, searched) = r.ok_or(Failure::Unmappable)?;
                if let Some(b) = searched.filter(|_| reads.record) {
                    reads.settle_box = union(reads.settle_box, b);
                }
                changed.push((i, p));
                marks.changed_at[i as usize] = changed.len() as u32;
                marks.pending[i as usize] = false;
            }
            self.check_final(stage, &changed, geo, marks, reads)?;
            // Bands only grow as points are added, so a fold within them now is a fold at the
            // end: most collapses the guard refuses stop here, in the first stage.
            self.check_folds(new, corner_ids, &changed, geo)?;
        }
        let results: Vec<Option<PointParam>> = if outside.len() >= PARALLEL_POINTS {
            outside.par_iter().map(|&i| self.remap_outside(i, &patch, geo)).collect()
        } else {
            outside.iter().map(|&i| self.remap_outside(i, &patch, geo)).collect()
        };
        for (&i, r) in outside.iter().zip(results) {
            if let Some(p) = r {
                changed.push((i, p));
                marks.changed_at[i as usize] = changed.len() as u32;
            }
            marks.pending[i as usize] = false;
        }
        // What is left: the triangles around the outside points that moved, and those around
        // inside points that waited for an outside point.
        let moved: Vec<u32> = changed[inside_count..].iter().map(|c| c.0).collect();
        let mut waiting = std::mem::take(&mut marks.waiting);
        self.check_final(&moved, &changed, geo, marks, reads)?;
        let tested = self.check_triangles(waiting.drain(..), &changed, geo, marks, reads);
        marks.waiting = waiting;
        tested?;
        self.check_folds(new, corner_ids, &changed, geo)?;
        changed.sort_unstable_by_key(|c| c.0);
        Ok(changed)
    }

    /// The fold guard: no normal-volume of the new patch folds within its band, k x the
    /// largest |d| of the points `changed` maps into it or into a patch triangle sharing a
    /// corner with it (the scan crosses a normal-volume at the depths of its neighbours' points
    /// too). `corner_ids`: each new slot's corners, numbered within the patch.
    fn check_folds(
        &self,
        new: &[u32],
        corner_ids: &[[u32; 3]],
        changed: &[(u32, PointParam)],
        geo: &Geometry,
    ) -> Result<(), Failure> {
        let Some(k) = self.fold_guard else { return Ok(()) };
        let mut depth = vec![0.0f64; new.len()];
        for (_, p) in changed {
            if let Ok(a) = new.binary_search(&p.triangle) {
                depth[a] = depth[a].max(p.d.abs());
            }
        }
        let corners = corner_ids.iter().flatten().max().map_or(0, |&c| c as usize + 1);
        let mut around = vec![0.0f64; corners];
        for (ids, &d) in corner_ids.iter().zip(&depth) {
            for &c in ids {
                around[c as usize] = around[c as usize].max(d);
            }
        }
        for (&t, ids) in new.iter().zip(corner_ids) {
            let band = k * ids.iter().fold(0.0f64, |m, &c| m.max(around[c as usize]));
            if folds_within(geo.get(t), -band, band) {
                return Err(Failure::Fold);
            }
        }
        Ok(())
    }

    /// A contested answer `p` of point i against the unchanged triangles within its reach
    /// (one query a point: late in a run the contested points of a patch spread over much of
    /// the mesh, and one query for all of them would test each against most triangles). Also
    /// returns the box searched: triangles whose boxes lie outside it cannot win.
    fn settle(&self, i: u32, p: PointParam, in_old: &[u32], geo: &Geometry) -> (PointParam, Option<Bounds>) {
        let x = self.points[i as usize];
        let r = DVec3::splat(self.reach(p.d));
        let mut best = Some(p);
        with_scratch(|near| {
            self.grid.for_cells(self.grid.range(x - r, x + r), |c| {
                near.extend(self.tri_cells[c].iter().copied().filter(|&t| in_old[t as usize] == 0))
            });
            near.sort_unstable();
            near.dedup();
            for &t in near.iter() {
                self.consider_box(x, t, self.tri_box[t as usize], geo, &mut best);
            }
        });
        (best.unwrap_or(p), Some((x - r, x + r)))
    }

    /// Tests the original triangles around `points` whose three answers are final (no vertex
    /// pending) and not yet tested; lists in `marks.waiting` those with a vertex pending.
    fn check_final(
        &self,
        points: &[u32],
        changed: &[(u32, PointParam)],
        geo: &Geometry,
        marks: &mut Marks,
        reads: &mut Reads,
    ) -> Result<(), Failure> {
        let mut ready = Vec::new();
        for &i in points {
            for &t in self.triangles_of(i) {
                if self.excluded[t as usize] || marks.checked[t as usize] {
                    continue;
                }
                if self.orig[t as usize].iter().any(|&v| marks.pending[v as usize]) {
                    marks.waiting.push(t);
                } else {
                    ready.push(t);
                }
            }
        }
        self.check_triangles(ready.into_iter(), changed, geo, marks, reads)
    }

    /// Tests the original triangles `tris` not yet tested (all their answers final): eq 10
    /// first, whichever triangle shows it (the bits are OR-ed, so any order gives the same
    /// answer).
    fn check_triangles(
        &self,
        tris: impl Iterator<Item = u32>,
        changed: &[(u32, PointParam)],
        geo: &Geometry,
        marks: &mut Marks,
        reads: &mut Reads,
    ) -> Result<(), Failure> {
        let mut todo = Vec::new();
        for t in tris {
            if !marks.checked[t as usize] {
                marks.checked[t as usize] = true;
                marks.tris.push(t);
                todo.push(t);
                // The answers it reads that this evaluation did not compute.
                for v in self.orig[t as usize] {
                    if reads.record && marks.changed_at[v as usize] == 0 {
                        reads.points.push(v);
                        reads.tris.push(self.assign[v as usize].triangle);
                    }
                }
            }
        }
        let changed_at = &marks.changed_at;
        let param = |v: u32| match changed_at[v as usize] {
            0 => self.assign[v as usize],
            k => changed[k as usize - 1].1,
        };
        let flags = |&t: &u32| self.flags(t as usize, &param, geo);
        let any = if todo.len() >= 2 * PARALLEL_POINTS {
            todo.par_iter().map(flags).reduce(|| 0, |a, b| a | b)
        } else {
            todo.iter().map(flags).fold(0, |a, b| a | b)
        };
        if any & crate::param::TriangleFlags::EQ10 != 0 {
            Err(Failure::Eq10)
        } else if any != 0 {
            Err(Failure::MappedFlip)
        } else {
            Ok(())
        }
    }

    /// Applies an accepted collapse: the new answers, and the new patch's triangles in the grid
    /// (`corners` are the mesh's after it). Returns what it changed, if `record`.
    pub fn apply(
        &mut self,
        old: &[u32],
        new: &[u32],
        corners: &[Corners],
        changed: &[(u32, PointParam)],
        record: bool,
    ) -> Writes {
        let mut writes = Writes::default();
        for &t in old.iter().filter(|_| record) {
            writes.tris.push(t);
            writes.tri_box = union(writes.tri_box, self.tri_box[t as usize]);
        }
        for &t in old {
            self.bucket[t as usize].clear();
            self.remove_triangle(t);
        }
        for &(i, p) in changed {
            let was = self.assign[i as usize].triangle;
            if record {
                writes.tris.extend([was, p.triangle]);
                writes.points.push((i, self.points[i as usize], self.reach(p.d)));
            }
            if old.binary_search(&was).is_err() {
                let b = &mut self.bucket[was as usize];
                if let Some(k) = b.iter().position(|&j| j == i) {
                    b.swap_remove(k);
                }
            }
            let grew = p.d.abs() > self.assign[i as usize].d.abs();
            self.assign[i as usize] = p;
            self.bucket[p.triangle as usize].push(i);
            if self.in_wide[i as usize] {
                if grew {
                    self.wide_recent.push(i);
                }
            } else if p.d.abs() > self.wide_d {
                self.in_wide[i as usize] = true;
                self.wide.push(i);
                self.wide_recent.push(i);
            }
        }
        for &t in new {
            self.insert_triangle(t, &corners[t as usize]);
            if record {
                writes.tri_box = union(writes.tri_box, self.tri_box[t as usize]);
            }
        }
        if self.wide.len() > (self.points.len() / 100).max(64) * 2 {
            self.rebuild_wide();
        } else if self.wide_recent.len() > (self.wide.len() / 8).max(64) {
            self.rebuild_wide_tree();
        }
        writes
    }

    pub fn is_constrained(&self, i: usize) -> bool {
        self.constrained[i]
    }
}
