//! Packing the atlas's charts into the image: each chart rasterised as a footprint of cell
//! runs (its triangles and a gutter around its outline), placed by a skyline strip packer at a
//! scale found by bisection, each chart turned by the quarter turn that fits best.

use std::f64::consts::PI;

use glam::DVec2;

use super::{BISECT_BELOW, Buckets, FEW_TRIANGLES, MAX_PACK_ATTEMPTS, ROWS_AIMED, SCALE_PRECISION, bounds};

/// A chart ready to pack.
pub(super) struct Shape {
    pub(super) tris: Vec<u32>,
    /// Per triangle, its corners in the packing frame: surface units (grid cells for a fixed
    /// chart), y down.
    pub(super) corners: Vec<[DVec2; 3]>,
    /// Per triangle edge, whether it is on the chart's outline.
    pub(super) outline: Vec<[bool; 3]>,
    /// A degenerate triangle's chart: its size is in grid cells, whatever the scale.
    pub(super) fixed: bool,
    pub(super) area: f64,
}

impl Shape {
    pub(super) fn scale_by(&self, scale: f64) -> f64 {
        if self.fixed { 1.0 } else { scale }
    }

    /// The chart's footprint at `scale` (grid cells per surface unit), turned by `turns`
    /// quarter turns: the cells whose centre is inside a triangle or within `reach` of an
    /// outline edge (so within `reach` of the chart), rasterised row by row as runs.
    pub(super) fn footprint(&self, scale: f64, reach: f64, turns: u8) -> Mask {
        let k = self.scale_by(scale);
        let place = |p: DVec2| turn(p * k, turns);
        let mut spans = Vec::new();
        for (t, outline) in self.corners.iter().zip(&self.outline) {
            let q = t.map(place);
            triangle_spans(&q, &mut spans);
            for e in (0..3).filter(|&e| outline[e]) {
                capsule_spans(q[e], q[(e + 1) % 3], reach, &mut spans);
            }
        }
        Mask::new(spans)
    }
}

/// p turned by `turns` quarter turns, (x, y) -> (-y, x) each (exact).
pub(super) fn turn(p: DVec2, turns: u8) -> DVec2 {
    match turns % 4 {
        0 => p,
        1 => DVec2::new(-p.y, p.x),
        2 => -p,
        _ => DVec2::new(p.y, -p.x),
    }
}

/// Slack of the inside tests, in cells: a centre on an edge shared by two triangles is inside
/// both, whatever the rounding.
pub(super) const RASTER_SLACK: f64 = 1e-9;

/// Pushes (row, first, last) for the cells whose centre is on the horizontal line y through
/// the centres and in [lo, hi].
pub(super) fn push_span(spans: &mut Vec<(i64, i64, i64)>, row: i64, lo: f64, hi: f64) {
    let (first, last) = ((lo - 0.5).ceil() as i64, (hi - 0.5).floor() as i64);
    if first <= last {
        spans.push((row, first, last));
    }
}

/// The cells whose centre is inside triangle q (inclusive).
pub(super) fn triangle_spans(q: &[DVec2; 3], spans: &mut Vec<(i64, i64, i64)>) {
    let (lo, hi) = bounds(q);
    for row in (lo.y - RASTER_SLACK - 0.5).ceil() as i64..=(hi.y + RASTER_SLACK - 0.5).floor() as i64 {
        let y = row as f64 + 0.5;
        let (mut xl, mut xr) = (f64::INFINITY, f64::NEG_INFINITY);
        // A convex polygon meets the line between the leftmost and rightmost edge crossing.
        for k in 0..3 {
            let (a, b) = (q[k], q[(k + 1) % 3]);
            if y < a.y.min(b.y) - RASTER_SLACK || y > a.y.max(b.y) + RASTER_SLACK {
                continue;
            }
            let (x0, x1) = if a.y == b.y {
                (a.x.min(b.x), a.x.max(b.x))
            } else {
                let x = a.x + (b.x - a.x) * ((y - a.y) / (b.y - a.y)).clamp(0.0, 1.0);
                (x, x)
            };
            xl = xl.min(x0);
            xr = xr.max(x1);
        }
        push_span(spans, row, xl - RASTER_SLACK, xr + RASTER_SLACK);
    }
}

/// The cells whose centre is within `reach` of segment ab: on each row, the union of the
/// capsule's two end discs and its rectangle, which is one interval as the capsule is convex.
pub(super) fn capsule_spans(a: DVec2, b: DVec2, reach: f64, spans: &mut Vec<(i64, i64, i64)>) {
    let d = b - a;
    let len = d.length();
    let (u, n) = (d / len, (d / len).perp());
    // The x where lo <= s x + c <= hi, for a line through the centres.
    let solve = |s: f64, c: f64, lo: f64, hi: f64| {
        if s > 0.0 {
            ((lo - c) / s, (hi - c) / s)
        } else if s < 0.0 {
            ((hi - c) / s, (lo - c) / s)
        } else if (lo..=hi).contains(&c) {
            (f64::NEG_INFINITY, f64::INFINITY)
        } else {
            (f64::INFINITY, f64::NEG_INFINITY)
        }
    };
    let (ylo, yhi) = (a.y.min(b.y) - reach, a.y.max(b.y) + reach);
    for row in (ylo - 0.5).ceil() as i64..=(yhi - 0.5).floor() as i64 {
        let y = row as f64 + 0.5;
        let (mut xl, mut xr) = (f64::INFINITY, f64::NEG_INFINITY);
        for c in [a, b] {
            let dy = y - c.y;
            if dy.abs() <= reach {
                let half = (reach * reach - dy * dy).sqrt();
                xl = xl.min(c.x - half);
                xr = xr.max(c.x + half);
            }
        }
        let along = solve(u.x, u.y * (y - a.y) - u.x * a.x, 0.0, len);
        let across = solve(n.x, n.y * (y - a.y) - n.x * a.x, -reach, reach);
        let (l, h) = (along.0.max(across.0), along.1.min(across.1));
        if l <= h {
            xl = xl.min(l);
            xr = xr.max(h);
        }
        push_span(spans, row, xl, xr);
    }
}

/// A footprint as runs of cells per row, relative to its bounding box.
pub(super) struct Mask {
    pub(super) w: u32,
    pub(super) h: usize,
    /// The cell of the chart's frame at the mask's (0, 0).
    pub(super) origin: [i64; 2],
    /// Row j's runs [start, end) are `runs[row_start[j]..row_start[j + 1]]`.
    pub(super) row_start: Vec<u32>,
    pub(super) runs: Vec<(u32, u32)>,
    /// Per row, its longest run.
    pub(super) longest: Vec<u32>,
    /// The rows in the order the fit test takes them: the widest first.
    pub(super) order: Vec<usize>,
    /// A few of them, bottom first, whose longest runs a row position must pass to be tried.
    pub(super) probes: Vec<usize>,
    /// Its cells.
    pub(super) count: usize,
}

impl Mask {
    /// The mask of spans (row, first, last) in any order, overlapping or not.
    pub(super) fn new(spans: Vec<(i64, i64, i64)>) -> Mask {
        let y0 = spans.iter().map(|s| s.0).min().expect("spans");
        let y1 = spans.iter().map(|s| s.0).max().expect("spans");
        let x0 = spans.iter().map(|s| s.1).min().expect("spans");
        let x1 = spans.iter().map(|s| s.2).max().expect("spans");
        let rows =
            Buckets::new((y1 - y0 + 1) as usize, spans.iter().map(|s| std::iter::once((s.0 - y0) as usize)));
        let mut row_start = vec![0];
        let mut runs: Vec<(u32, u32)> = Vec::new();
        let mut row: Vec<(u32, u32)> = Vec::new();
        for j in 0..=(y1 - y0) as usize {
            row.clear();
            row.extend(rows.get(j).iter().map(|&i| {
                let s = spans[i as usize];
                ((s.1 - x0) as u32, (s.2 - x0 + 1) as u32)
            }));
            row.sort_unstable();
            let start = runs.len();
            for &(a, b) in &row {
                // Sorted by start: a span overlapping or touching the last run extends it.
                let len = runs.len();
                match runs.last_mut() {
                    Some(run) if len > start && a <= run.1 => run.1 = run.1.max(b),
                    _ => runs.push((a, b)),
                }
            }
            row_start.push(runs.len() as u32);
        }
        Mask::from_runs((x1 - x0 + 1) as u32, [x0, y0], row_start, runs)
    }

    pub(super) fn from_runs(w: u32, origin: [i64; 2], row_start: Vec<u32>, runs: Vec<(u32, u32)>) -> Mask {
        let h = row_start.len() - 1;
        let row = |j: usize| &runs[row_start[j] as usize..row_start[j + 1] as usize];
        let longest: Vec<u32> = (0..h).map(|j| row(j).iter().map(|r| r.1 - r.0).max().unwrap_or(0)).collect();
        let count = runs.iter().map(|r| (r.1 - r.0) as usize).sum();
        let widest = (0..h).fold(0, |b, j| if longest[j] > longest[b] { j } else { b });
        // Then spread out (first, last, middle, quarters, ...): far-apart rows refuse
        // different positions, so the candidate set empties sooner.
        let mut seen = vec![false; h];
        seen[widest] = true;
        let mut order = vec![widest];
        let mut step = h.next_power_of_two();
        while step > 0 {
            for j in (0..h).step_by(step).chain(std::iter::once(h - 1)) {
                if !seen[j] {
                    seen[j] = true;
                    order.push(j);
                }
            }
            step /= 2;
        }
        let mut probes = order[..order.len().min(8)].to_vec();
        probes.sort_unstable_by(|a, b| b.cmp(a));
        Mask { w, h, origin, row_start, runs, longest, order, probes, count }
    }

    /// The footprint of the chart turned by half a turn: (x, y) -> (-x, -y) maps cell centres
    /// to cell centres and keeps distances, so it is this mask turned.
    pub(super) fn half_turned(&self) -> Mask {
        let mut row_start = vec![0];
        let mut runs = Vec::with_capacity(self.runs.len());
        for j in (0..self.h).rev() {
            runs.extend(self.row(j).iter().rev().map(|&(a, b)| (self.w - b, self.w - a)));
            row_start.push(runs.len() as u32);
        }
        let origin = [-self.origin[0] - self.w as i64, -self.origin[1] - self.h as i64];
        Mask::from_runs(self.w, origin, row_start, runs)
    }

    pub(super) fn row(&self, j: usize) -> &[(u32, u32)] {
        &self.runs[self.row_start[j] as usize..self.row_start[j + 1] as usize]
    }
}

/// The packing area: per row, its free runs [start, end) in order.
pub(super) struct Strip {
    pub(super) width: u32,
    pub(super) free: Vec<Vec<(u32, u32)>>,
    /// Per row, its longest free run.
    pub(super) longest: Vec<u32>,
    pub(super) used: usize,
}

impl Strip {
    pub(super) fn new(width: usize, rows: usize) -> Strip {
        Strip {
            width: width as u32,
            free: vec![vec![(0, width as u32)]; rows],
            longest: vec![width as u32; rows],
            used: 0,
        }
    }

    /// The first x where the mask fits with its top at row y: the intersection over the
    /// mask's runs of the positions putting the run inside a free run of its row. Rows are
    /// taken from `hint` (the row that refused the last y, likely to refuse this one), then
    /// in the mask's order; Err names the row that refused.
    pub(super) fn fit_in_row(
        &self,
        m: &Mask,
        y: usize,
        hint: usize,
        xs: &mut Vec<(i64, i64)>,
        next: &mut Vec<(i64, i64)>,
    ) -> std::result::Result<u32, usize> {
        xs.clear();
        xs.push((0, (self.width - m.w) as i64 + 1));
        for j in std::iter::once(hint).chain(m.order.iter().copied().filter(|&j| j != hint)) {
            let free = &self.free[y + j];
            for &(a, b) in m.row(j) {
                let (a, b) = (a as i64, b as i64);
                next.clear();
                for &(l, h) in xs.iter() {
                    // Free run (s, e) allows [s - a, e - b + 1): those meeting [l, h) start
                    // at the first with e - b + 1 > l.
                    let first = free.partition_point(|f| (f.1 as i64) - b < l);
                    for &(s, e) in free[first..].iter().take_while(|f| (f.0 as i64) - a < h) {
                        let (lo, hi) = ((s as i64 - a).max(l), (e as i64 - b + 1).min(h));
                        if lo < hi {
                            next.push((lo, hi));
                        }
                    }
                }
                std::mem::swap(xs, next);
                if xs.is_empty() {
                    return Err(j);
                }
            }
        }
        Ok(xs[0].0 as u32)
    }

    /// The first position (by row, then column) where the mask fits with y <= y_max.
    pub(super) fn first_fit(&self, m: &Mask, y_max: usize) -> Option<(u32, usize)> {
        if m.w > self.width || m.h > self.free.len() {
            return None;
        }
        let (mut xs, mut next) = (Vec::new(), Vec::new());
        let last = y_max.min(self.free.len() - m.h);
        let (mut y, mut hint) = (0, m.order[0]);
        'rows: while y <= last {
            for &j in &m.probes {
                let r = y + j;
                if self.longest[r] < m.longest[j] {
                    // Row r refuses every mask row of the block around j too long for it:
                    // skip each y that would put one of the block's rows on it.
                    let mut top = j;
                    while top > 0 && m.longest[top - 1] > self.longest[r] {
                        top -= 1;
                    }
                    y = r - top + 1;
                    continue 'rows;
                }
            }
            match self.fit_in_row(m, y, hint, &mut xs, &mut next) {
                Ok(x) => return Some((x, y)),
                Err(j) => hint = j,
            }
            y += 1;
        }
        None
    }

    pub(super) fn blit(&mut self, m: &Mask, x: u32, y: usize) {
        for j in 0..m.h {
            let free = &mut self.free[y + j];
            for &(a, b) in m.row(j) {
                let (a, b) = (x + a, x + b);
                let k = free.partition_point(|f| f.0 <= a) - 1;
                let (s, e) = free[k];
                debug_assert!(s <= a && b <= e, "the run lands on a free run");
                free.splice(k..=k, [(s, a), (b, e)].into_iter().filter(|p| p.0 < p.1));
            }
            self.longest[y + j] = free.iter().map(|f| f.1 - f.0).max().unwrap_or(0);
        }
        self.used = self.used.max(y + m.h);
    }
}

/// Where a chart went: turned by `turns` quarter turns, its mask's (0, 0) at cell (x, y).
pub(super) struct Place {
    pub(super) turns: u8,
    pub(super) origin: [i64; 2],
    pub(super) x: u32,
    pub(super) y: usize,
}

impl Place {
    /// A point of the chart's frame (already scaled) in grid cells.
    pub(super) fn grid_point(&self, p: DVec2) -> DVec2 {
        let q = turn(p, self.turns);
        q - DVec2::new(self.origin[0] as f64, self.origin[1] as f64)
            + DVec2::new(self.x as f64, self.y as f64)
    }
}

/// The outcome of packing at one scale: the rows it took, in a strip twice the image's height
/// (estimated from the share placed if that ran out), and the places if they fit the image.
pub(super) struct Packing {
    pub(super) rows: f64,
    /// The footprints' cells.
    pub(super) cells: usize,
    pub(super) places: Option<Vec<Place>>,
}

/// Packs charts into the grid.
pub(super) struct Packer {
    pub(super) shapes: Vec<Shape>,
    /// The packing order: largest area first.
    pub(super) order: Vec<usize>,
    pub(super) grid: [usize; 2],
    pub(super) reach: f64,
    /// The charts' total area.
    pub(super) area: f64,
}

impl Packer {
    pub(super) fn new(shapes: Vec<Shape>, grid: [usize; 2], reach: f64) -> Packer {
        let mut order: Vec<usize> = (0..shapes.len()).collect();
        order.sort_by(|&a, &b| shapes[b].area.total_cmp(&shapes[a].area).then(a.cmp(&b)));
        let area = shapes.iter().map(|s| s.area).sum();
        Packer { shapes, order, grid, reach, area }
    }

    /// Packs at `scale`: each chart at the first free position (rows, then columns) in each
    /// of its quarter turns, keeping the turn that ends highest up.
    pub(super) fn at(&self, scale: f64) -> Packing {
        let [columns, rows] = self.grid;
        let masks: Vec<[Mask; 4]> = self
            .order
            .iter()
            .map(|&k| {
                let [m0, m1] = [0, 1].map(|turns| self.shapes[k].footprint(scale, self.reach, turns));
                let (m2, m3) = (m0.half_turned(), m1.half_turned());
                [m0, m1, m2, m3]
            })
            .collect();
        let total: usize = masks.iter().map(|m| m[0].count).sum();
        let strip_rows = 2 * rows;
        // A chart too big in every turn: the rows if it were scaled down to fit.
        let worst = masks
            .iter()
            .map(|m| {
                let fit = |m: &Mask| (m.w as f64 / columns as f64).max(m.h as f64 / strip_rows as f64);
                fit(&m[0]).min(fit(&m[1]))
            })
            .fold(0.0, f64::max);
        if worst > 1.0 {
            return Packing { rows: rows as f64 * worst * worst, cells: total, places: None };
        }
        let mut strip = Strip::new(columns, strip_rows);
        let mut places: Vec<Option<Place>> = (0..self.shapes.len()).map(|_| None).collect();
        let mut placed = 0;
        for (&k, turned) in self.order.iter().zip(&masks) {
            let turns = match self.shapes[k].tris.len() {
                1 => 1,
                n if n <= FEW_TRIANGLES => 2,
                _ => 4,
            };
            // (bottom row, turns, x, y) of the best so far.
            let mut best: Option<(usize, usize, u32, usize)> = None;
            for (t, m) in turned.iter().enumerate().take(turns) {
                let limit = match best {
                    Some((bottom, ..)) if bottom <= m.h => continue,
                    Some((bottom, ..)) => bottom - m.h - 1,
                    None => usize::MAX,
                };
                if let Some((x, y)) = strip.first_fit(m, limit) {
                    best = Some((y + m.h, t, x, y));
                }
            }
            let Some((_, t, x, y)) = best else {
                let rows = strip_rows as f64 * total as f64 / placed.max(1) as f64;
                return Packing { rows, cells: total, places: None };
            };
            let m = &turned[t];
            strip.blit(m, x, y);
            placed += m.count;
            places[k] = Some(Place { turns: t as u8, origin: m.origin, x, y });
        }
        let places = (strip.used <= rows).then(|| places.into_iter().map(|p| p.expect("placed")).collect());
        Packing { rows: strip.used as f64, cells: total, places }
    }

    /// The scale at which the charts' footprints would fill `ROWS_AIMED` of the image at the
    /// density of `packing` (done at `scale`), with footprints of a s^2 + b s + c cells: a the
    /// charts' area, c a disc of `reach` per chart, and b (outlines times reach, less slits)
    /// fitted to `packing`.
    pub(super) fn predict(&self, scale: f64, packing: &Packing) -> f64 {
        let a = self.area;
        let c = self.shapes.len() as f64 * PI * self.reach * self.reach;
        let cells = packing.cells as f64;
        let b = (cells - a * scale * scale - c) / scale;
        let target = cells * ROWS_AIMED * self.grid[1] as f64 / packing.rows;
        let discriminant = b * b + 4.0 * a * (target - c);
        if a > 0.0 && discriminant >= 0.0 { (-b + discriminant.sqrt()) / (2.0 * a) } else { 0.5 * scale }
    }

    /// The largest scale found at which the charts pack, with their places, from `packing` at
    /// `scale`: predicted scales while far, bisection between the largest scale that fitted
    /// and the smallest that did not once they are close (packings are too noisy to predict
    /// finely), until they are within `SCALE_PRECISION`.
    pub(super) fn search(&self, mut scale: f64, mut packing: Packing) -> Option<(f64, Vec<Place>)> {
        let mut best: Option<(f64, Vec<Place>)> = None;
        let mut fail = f64::INFINITY;
        for attempt in 1.. {
            let guess = self.predict(scale, &packing);
            match packing.places {
                Some(places) if best.as_ref().is_none_or(|b| b.0 < scale) => best = Some((scale, places)),
                Some(_) => {}
                None => fail = fail.min(scale),
            }
            let lo = best.as_ref().map_or(0.0, |b| b.0);
            // Charts of degenerate triangles only have no scale to search.
            if fail / lo < SCALE_PRECISION || attempt == MAX_PACK_ATTEMPTS || (self.area == 0.0 && lo > 0.0) {
                break;
            }
            // At least a precision step away from the last scale, the way it points.
            let step = if lo == scale {
                guess.max(lo * SCALE_PRECISION)
            } else {
                guess.min(scale / SCALE_PRECISION)
            };
            scale = if lo == 0.0
                || fail == f64::INFINITY
                || (step > lo && step < fail && fail / lo > BISECT_BELOW)
            {
                step
            } else {
                (lo * fail).sqrt()
            };
            packing = self.at(scale);
        }
        best
    }
}
