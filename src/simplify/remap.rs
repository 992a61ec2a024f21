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

use crate::param::check::triangle_flags;
use crate::param::mapper::{Corners, Prepared, better, solve_prepared, vertex_rings};
use crate::param::{PointParam, PointStatus};
use crate::spatial::closest_point_on_triangle;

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
        let c = ((p[axis] - self.lo[axis]) * self.inv_h).floor();
        if c.is_nan() || c < 0.0 { 0 } else { (c as usize).min(self.dims[axis] - 1) }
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

fn triangle_box(c: &Corners) -> (DVec3, DVec3) {
    (c.v[0].min(c.v[1]).min(c.v[2]), c.v[0].max(c.v[1]).max(c.v[2]))
}

fn box_distance(lo: DVec3, hi: DVec3, x: DVec3) -> f64 {
    (lo - x).max(x - hi).max(DVec3::ZERO).length()
}

/// A triangle slot with its corners and box, copied together for the inner loops.
struct Boxed {
    t: u32,
    c: Corners,
    pre: Prepared,
    lo: DVec3,
    hi: DVec3,
}

impl Boxed {
    fn new(t: u32, corners: &[Corners]) -> Boxed {
        let c = corners[t as usize];
        let (lo, hi) = triangle_box(&c);
        Boxed { t, c, pre: Prepared::new(&c), lo, hi }
    }

    /// Is the triangle farther than r from x? (Its box first, as a cheap lower bound.)
    fn farther_than(&self, x: DVec3, r: f64) -> bool {
        let c = &self.c;
        box_distance(self.lo, self.hi, x) > r
            || x.distance(closest_point_on_triangle(x, c.v[0], c.v[1], c.v[2]).0) > r
    }
}

/// Points above this many per evaluation are re-mapped in parallel (measured: below a few
/// hundred, waking the pool costs more than the work).
const PARALLEL_POINTS: usize = 1024;
const MAX_CELLS: usize = 1 << 18;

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
    grid: Grid,
    /// Triangle slots per cell (by triangle box) and each slot's cell range.
    tri_cells: Vec<Vec<u32>>,
    tri_range: Vec<Option<[[usize; 2]; 3]>>,
    /// Constrained points sorted by cell (CSR).
    point_start: Vec<u32>,
    point_ids: Vec<u32>,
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
            grid: Grid::new(DVec3::ZERO, DVec3::ONE, 1.0, 1),
            tri_cells: Vec::new(),
            tri_range: vec![None; corners.len()],
            point_start: Vec::new(),
            point_ids: Vec::new(),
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
                for &t in s.triangles_of(i as u32) {
                    s.consider(x, &Boxed::new(t, corners), &mut best);
                }
                let b = best?;
                let r = DVec3::splat(s.reach(b.d));
                let mut near = Vec::new();
                s.triangles_near(x - r, x + r, &[], &mut near);
                for &t in &near {
                    s.consider(x, &Boxed::new(t, corners), &mut best);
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
        s.excluded = (0..s.orig.len()).map(|t| s.flags(t, &|i| s.assign[i as usize], corners) != 0).collect();
        s.rebuild_grid(&alive, corners);
        s.rebuild_wide();
        s
    }

    /// The original triangles around point i.
    fn triangles_of(&self, i: u32) -> &[u32] {
        &self.orig_of[self.orig_start[i as usize] as usize..self.orig_start[i as usize + 1] as usize]
    }

    /// The flags of original triangle t with point parameters from `param`.
    fn flags(&self, t: usize, param: &impl Fn(u32) -> PointParam, corners: &[Corners]) -> u8 {
        let tri = self.orig[t];
        let mut base = [(DVec3::ZERO, DVec3::ZERO); 3];
        for (b, &v) in base.iter_mut().zip(&tri) {
            let p = param(v);
            if p.status != PointStatus::Mapped {
                return crate::param::TriangleFlags::UNMAPPED_VERTEX;
            }
            let c = &corners[p.triangle as usize];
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
        self.grid = Grid::new(lo, hi, h, MAX_CELLS);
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
        self.point_start = start;
        self.point_ids = ids;
    }

    fn insert_triangle(&mut self, t: u32, c: &Corners) {
        let (lo, hi) = triangle_box(c);
        let r = self.grid.range(lo, hi);
        let cells = &mut self.tri_cells;
        self.grid.for_cells(r, |i| cells[i].push(t));
        self.tri_range[t as usize] = Some(r);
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
                return;
            }
            self.wide_d = if self.wide_d > 0.0 { self.wide_d * 2.0 } else { self.grid.h() * 1e-3 };
        }
    }

    /// Triangles whose boxes overlap [lo, hi], ascending, excluding those in `skip`.
    fn triangles_near(&self, lo: DVec3, hi: DVec3, skip: &[u32], out: &mut Vec<u32>) {
        out.clear();
        let range = self.grid.range(lo, hi);
        self.grid.for_cells(range, |i| out.extend(&self.tri_cells[i]));
        out.sort_unstable();
        out.dedup();
        out.retain(|t| skip.binary_search(t).is_err());
    }

    fn reach(&self, d: f64) -> f64 {
        d.abs() * (1.0 + 4.0 * self.tol) + 1e-12 * self.limit
    }

    fn consider(&self, x: DVec3, b: &Boxed, best: &mut Option<PointParam>) {
        let within = best.map_or(self.limit, |b| self.reach(b.d));
        if best.is_some() && b.farther_than(x, within) {
            return;
        }
        let t = b.t;
        solve_prepared(x, &b.c, &b.pre, self.limit, within, self.tol, |alpha, beta, d| {
            if better(d, t, best) {
                *best = Some(PointParam { triangle: t, alpha, beta, d, status: PointStatus::Mapped });
            }
        });
    }

    /// The best answer of a point mapped into the old patch over the new patch, and whether
    /// unchanged triangles could still beat it. None if no new patch normal-volume holds it.
    fn remap_inside(&self, i: u32, patch: &[Boxed]) -> Option<(PointParam, bool)> {
        let x = self.points[i as usize];
        let was = self.assign[i as usize];
        let mut best = None;
        // The old triangle first (if it survives) for a tight bound.
        if let Ok(k) = patch.binary_search_by_key(&was.triangle, |b| b.t) {
            self.consider(x, &patch[k], &mut best);
        }
        if best.is_some() {
            for b in patch {
                if b.t != was.triangle {
                    self.consider(x, b, &mut best);
                }
            }
        } else {
            // The point left its triangle: its new one is most likely the nearest, and once
            // that one holds it the bound prunes the rest. The minimum does not depend on the
            // order, but for points within the barycentric slack of an edge at |d| near 0,
            // where the reach bound can prune a neighbour in one order and not in another.
            let mut order: Vec<(f64, usize)> =
                patch.iter().enumerate().map(|(k, b)| (box_distance(b.lo, b.hi, x), k)).collect();
            order.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            for (_, k) in order {
                if patch[k].t != was.triangle {
                    self.consider(x, &patch[k], &mut best);
                }
            }
        }
        // Unchanged triangles lost to the old answer, so they cannot beat a better new one.
        best.map(|b| (b, !better(b.d, b.triangle, &Some(was))))
    }

    /// The new answer of a point mapped outside the patch, if a new patch normal-volume beats
    /// its current one.
    fn remap_outside(&self, i: u32, patch: &[Boxed]) -> Option<PointParam> {
        let x = self.points[i as usize];
        let was = self.assign[i as usize];
        let mut best = Some(was);
        for b in patch {
            self.consider(x, b, &mut best);
        }
        best.filter(|b| b.triangle != was.triangle)
    }

    /// Tests a collapse: `old` are the triangle slots whose normal-volumes changed or vanished
    /// (ascending), `new` the surviving ones among them (ascending), `corners` the mesh after
    /// the collapse. Returns every point whose answer changes, with its new answer.
    pub fn evaluate(
        &self,
        old: &[u32],
        new: &[u32],
        corners: &[Corners],
    ) -> Result<Vec<(u32, PointParam)>, Failure> {
        let mut inside: Vec<u32> =
            old.iter().flat_map(|&t| self.bucket[t as usize].iter().copied()).collect();
        inside.sort_unstable();
        let patch: Vec<Boxed> = new.iter().map(|&t| Boxed::new(t, corners)).collect();
        // Candidates from elsewhere: within reach of the new patch's box.
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        for b in &patch {
            lo = lo.min(b.lo);
            hi = hi.max(b.hi);
        }
        let mut outside = Vec::new();
        if !new.is_empty() {
            let pad = DVec3::splat(self.reach(self.wide_d));
            let range = self.grid.range(lo - pad, hi + pad);
            let in_reach = |i: u32| {
                let a = &self.assign[i as usize];
                old.binary_search(&a.triangle).is_err()
                    && box_distance(lo, hi, self.points[i as usize]) <= self.reach(a.d)
            };
            self.grid.for_cells(range, |c| {
                let ids = &self.point_ids[self.point_start[c] as usize..self.point_start[c + 1] as usize];
                outside.extend(ids.iter().copied().filter(|&i| !self.in_wide[i as usize] && in_reach(i)));
            });
            outside.extend(self.wide.iter().copied().filter(|&i| self.in_wide[i as usize] && in_reach(i)));
            outside.sort_unstable();
            outside.dedup();
        }
        let map_inside = |&i: &u32| self.remap_inside(i, &patch);
        let inside_results: Vec<Option<(PointParam, bool)>> = if inside.len() >= PARALLEL_POINTS {
            inside.par_iter().map(map_inside).collect()
        } else {
            inside.iter().map(map_inside).collect()
        };
        let mut changed = Vec::with_capacity(inside.len());
        let mut contested = Vec::new();
        for (&i, r) in inside.iter().zip(inside_results) {
            let (p, open) = r.ok_or(Failure::Unmappable)?;
            if open {
                contested.push(changed.len());
            }
            changed.push((i, p));
        }
        // Answers unchanged triangles may still beat: every unchanged triangle within reach
        // of one of them, found once for all.
        if !contested.is_empty() {
            let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
            for &k in &contested {
                let (i, p) = changed[k];
                let r = DVec3::splat(self.reach(p.d));
                lo = lo.min(self.points[i as usize] - r);
                hi = hi.max(self.points[i as usize] + r);
            }
            let mut ids = Vec::new();
            self.triangles_near(lo, hi, old, &mut ids);
            let near: Vec<Boxed> = ids.iter().map(|&t| Boxed::new(t, corners)).collect();
            let settle = |&k: &usize| {
                let (i, p) = changed[k];
                let x = self.points[i as usize];
                let mut best = Some(p);
                for b in &near {
                    self.consider(x, b, &mut best);
                }
                best.unwrap_or(p)
            };
            let settled: Vec<PointParam> = if contested.len() >= PARALLEL_POINTS {
                contested.par_iter().map(settle).collect()
            } else {
                contested.iter().map(settle).collect()
            };
            for (&k, p) in contested.iter().zip(settled) {
                changed[k].1 = p;
            }
        }
        let outside_results: Vec<Option<PointParam>> = if outside.len() >= PARALLEL_POINTS {
            outside.par_iter().map(|&i| self.remap_outside(i, &patch)).collect()
        } else {
            outside.iter().map(|&i| self.remap_outside(i, &patch)).collect()
        };
        changed.extend(outside.iter().zip(outside_results).filter_map(|(&i, r)| r.map(|p| (i, p))));
        changed.sort_unstable_by_key(|c| c.0);
        // Every original triangle touching a changed point must pass.
        let mut tris: Vec<u32> = changed
            .iter()
            .flat_map(|&(i, _)| self.triangles_of(i).iter().copied())
            .filter(|&t| !self.excluded[t as usize])
            .collect();
        tris.sort_unstable();
        tris.dedup();
        let param = |v: u32| match changed.binary_search_by_key(&v, |c| c.0) {
            Ok(k) => changed[k].1,
            Err(_) => self.assign[v as usize],
        };
        // Eq 10 first, whichever triangle shows it (the bits are OR-ed, so any order gives
        // the same answer).
        let flags = |&t: &u32| self.flags(t as usize, &param, corners);
        let any = if tris.len() >= 2 * PARALLEL_POINTS {
            tris.par_iter().map(flags).reduce(|| 0, |a, b| a | b)
        } else {
            tris.iter().map(flags).fold(0, |a, b| a | b)
        };
        if any & crate::param::TriangleFlags::EQ10 != 0 {
            return Err(Failure::Eq10);
        } else if any != 0 {
            return Err(Failure::MappedFlip);
        }
        // The fold guard: no normal-volume of the patch folds within the offsets its points use.
        if let Some(k) = self.fold_guard {
            let band = k * changed
                .iter()
                .filter(|(_, p)| new.binary_search(&p.triangle).is_ok())
                .fold(0.0f64, |m, (_, p)| m.max(p.d.abs()));
            if new.iter().any(|&t| folds_within(&corners[t as usize], -band, band)) {
                return Err(Failure::Fold);
            }
        }
        Ok(changed)
    }

    /// Applies an accepted collapse: the new answers, and the new patch's triangles in the grid.
    pub fn apply(&mut self, old: &[u32], new: &[u32], corners: &[Corners], changed: &[(u32, PointParam)]) {
        for &t in old {
            self.bucket[t as usize].clear();
            self.remove_triangle(t);
        }
        for &(i, p) in changed {
            let was = self.assign[i as usize].triangle;
            if old.binary_search(&was).is_err() {
                let b = &mut self.bucket[was as usize];
                if let Some(k) = b.iter().position(|&j| j == i) {
                    b.swap_remove(k);
                }
            }
            self.assign[i as usize] = p;
            self.bucket[p.triangle as usize].push(i);
            if p.d.abs() > self.wide_d && !self.in_wide[i as usize] {
                self.in_wide[i as usize] = true;
                self.wide.push(i);
            }
        }
        for &t in new {
            self.insert_triangle(t, &corners[t as usize]);
        }
        if self.wide.len() > (self.points.len() / 100).max(64) * 2 {
            self.rebuild_wide();
        }
    }

    pub fn is_constrained(&self, i: usize) -> bool {
        self.constrained[i]
    }
}
