//! Conservative voxel carving on an adaptive octree, and the point test of the hull.

use glam::{DVec2, DVec3};
use rayon::prelude::*;

use super::{Camera, OutsideRule, Silhouette, ViewReport};
use crate::error::{Error, Result, ensure_allocatable};
use crate::mesh::Mesh;
use crate::progress::Tracker;

/// A view ready for queries: its camera, mask and summed-area table.
pub struct View<'a> {
    pub camera: &'a Camera,
    pub silhouette: &'a Silhouette,
    /// sat[(x + 1) + (w + 1) (y + 1)] = foreground pixels in [0, x] x [0, y].
    sat: Vec<u64>,
    /// Pixels added around a box's projected corners for a distorted camera (whose box edges
    /// project to curves).
    pad: f64,
}

pub struct Views<'a> {
    pub views: Vec<View<'a>>,
    pub rule: OutsideRule,
}

/// A node's box as one view sees it.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Class {
    Outside,
    Inside,
    Partial,
}

impl View<'_> {
    fn count(&self, x0: i64, y0: i64, x1: i64, y1: i64) -> u64 {
        // Inclusive pixel rectangle already clipped to the image.
        let w = self.silhouette.width as usize + 1;
        let at = |x: i64, y: i64| self.sat[x as usize + w * y as usize];
        at(x1 + 1, y1 + 1) + at(x0, y0) - at(x0, y1 + 1) - at(x1 + 1, y0)
    }

    fn inside_point(&self, p: DVec3, rule: OutsideRule) -> bool {
        let keep = rule == OutsideRule::Keep;
        let Some(q) = self.camera.project(p) else { return keep };
        let (x, y) = ((q.x + 0.5).floor(), (q.y + 0.5).floor());
        let s = self.silhouette;
        if !(x >= 0.0 && y >= 0.0 && x < s.width as f64 && y < s.height as f64) {
            return keep;
        }
        s.mask[x as usize + s.width as usize * y as usize] != 0
    }

    fn classify(&self, lo: DVec3, hi: DVec3, rule: OutsideRule) -> Class {
        if lo == hi {
            return if self.inside_point(lo, rule) { Class::Inside } else { Class::Outside };
        }
        let keep = rule == OutsideRule::Keep;
        let (mut min, mut max) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
        let mut behind = 0;
        for c in 0..8 {
            let p = DVec3::new(
                if c & 1 == 0 { lo.x } else { hi.x },
                if c & 2 == 0 { lo.y } else { hi.y },
                if c & 4 == 0 { lo.z } else { hi.z },
            );
            match self.camera.project(p) {
                Some(q) => {
                    min = min.min(q);
                    max = max.max(q);
                }
                None => behind += 1,
            }
        }
        if behind == 8 {
            return if keep { Class::Inside } else { Class::Outside };
        }
        if behind > 0 || !(min.is_finite() && max.is_finite()) {
            return Class::Partial;
        }
        let lim = 1e9;
        let pix = |v: f64, d: f64| ((v + d + 0.5).floor()).clamp(-lim, lim) as i64;
        let (x0, y0) = (pix(min.x, -self.pad), pix(min.y, -self.pad));
        let (x1, y1) = (pix(max.x, self.pad), pix(max.y, self.pad));
        let area = ((x1 - x0 + 1) * (y1 - y0 + 1)) as u64;
        let s = self.silhouette;
        let (cx0, cy0) = (x0.max(0), y0.max(0));
        let (cx1, cy1) = (x1.min(s.width as i64 - 1), y1.min(s.height as i64 - 1));
        let (fg_in, area_in) = if cx0 <= cx1 && cy0 <= cy1 {
            (self.count(cx0, cy0, cx1, cy1), ((cx1 - cx0 + 1) * (cy1 - cy0 + 1)) as u64)
        } else {
            (0, 0)
        };
        let fg = fg_in + if keep { area - area_in } else { 0 };
        if fg == 0 {
            Class::Outside
        } else if fg == area {
            Class::Inside
        } else {
            Class::Partial
        }
    }
}

impl<'a> Views<'a> {
    pub fn new(cameras: &'a [Camera], silhouettes: &'a [Silhouette], rule: OutsideRule) -> Result<Views<'a>> {
        let mut views = Vec::with_capacity(cameras.len());
        for (camera, silhouette) in cameras.iter().zip(silhouettes) {
            let (w, h) = (silhouette.width as usize, silhouette.height as usize);
            let cells = (w + 1) * (h + 1);
            let mut sat = Vec::new();
            sat.try_reserve_exact(cells)
                .map_err(|_| Error::OutOfMemory(format!("summed-area table of {w} x {h}")))?;
            sat.resize(cells, 0u64);
            for y in 0..h {
                let mut row = 0u64;
                for x in 0..w {
                    row += (silhouette.mask[x + w * y] != 0) as u64;
                    sat[(x + 1) + (w + 1) * (y + 1)] = sat[(x + 1) + (w + 1) * y] + row;
                }
            }
            let pad = if camera.has_distortion() { 2.0 } else { 0.0 };
            views.push(View { camera, silhouette, sat, pad });
        }
        Ok(Views { views, rule })
    }

    /// Whether the point projects into every silhouette (under the out-of-image rule).
    pub fn inside(&self, p: DVec3) -> bool {
        self.views.iter().all(|v| v.inside_point(p, self.rule))
    }

    fn classify(&self, lo: DVec3, hi: DVec3) -> Class {
        let mut all_inside = true;
        for v in &self.views {
            match v.classify(lo, hi, self.rule) {
                Class::Outside => return Class::Outside,
                Class::Partial => all_inside = false,
                Class::Inside => {}
            }
        }
        if all_inside { Class::Inside } else { Class::Partial }
    }

    /// The bounding box of the intersection of every view's silhouette pyramid (the rays
    /// through the silhouette's bounding rectangle, one pixel wider; under the keep rule a side
    /// where the silhouette touches the image border is open), closed by a box 10 times the
    /// camera centres' extent. Found by enumerating the vertices of the half-space
    /// intersection (every triple of planes).
    pub fn common_bounds(&self) -> Result<[f64; 6]> {
        let mut planes: Vec<(DVec3, f64)> = Vec::new();
        let (mut clo, mut chi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        for v in &self.views {
            let c = v.camera.centre();
            clo = clo.min(c);
            chi = chi.max(c);
            planes.extend(v.pyramid(self.rule));
        }
        let extent = (chi - clo).max_element().max(1e-9) * 10.0;
        let (mid, half) = ((clo + chi) * 0.5, DVec3::splat(extent));
        for a in 0..3 {
            let n = DVec3::AXES[a];
            planes.push((n, -(mid - half)[a]));
            planes.push((-n, (mid + half)[a]));
        }
        let scale = extent;
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        let m = planes.len();
        for i in 0..m {
            for j in i + 1..m {
                for k in j + 1..m {
                    let Some(p) = solve3(planes[i], planes[j], planes[k]) else { continue };
                    if planes.iter().all(|(n, d)| n.dot(p) + d >= -1e-9 * scale) {
                        lo = lo.min(p);
                        hi = hi.max(p);
                    }
                }
            }
        }
        if !(lo.cmplt(hi).all()) {
            return Err(Error::InvalidArgument(
                "the views' silhouette pyramids do not intersect: no region is seen by every camera".into(),
            ));
        }
        Ok([lo.x, lo.y, lo.z, hi.x, hi.y, hi.z])
    }

    /// Per view, the silhouette's pixel count and the IoU of the mesh's projection against it.
    pub fn reprojection(&self, mesh: &Mesh) -> Result<Vec<ViewReport>> {
        self.views
            .par_iter()
            .map(|v| {
                let s = v.silhouette;
                let cam = v.camera;
                let mask = crate::render::silhouette(mesh, &|p| cam.project(p), s.width, s.height)?;
                let (mut both, mut either) = (0u64, 0u64);
                for (&a, &b) in mask.iter().zip(&s.mask) {
                    let b = b != 0;
                    both += (a && b) as u64;
                    either += (a || b) as u64;
                }
                let iou = if either == 0 { 1.0 } else { both as f64 / either as f64 };
                Ok(ViewReport { silhouette_pixels: s.foreground_pixels(), reprojection_iou: iou })
            })
            .collect()
    }
}

impl View<'_> {
    /// Half-spaces n . X + d >= 0 bounding the rays through the silhouette's pixels.
    fn pyramid(&self, rule: OutsideRule) -> Vec<(DVec3, f64)> {
        let s = self.silhouette;
        let (w, h) = (s.width as usize, s.height as usize);
        let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
        for y in 0..h {
            for x in 0..w {
                if s.mask[x + w * y] != 0 {
                    (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
                }
            }
        }
        let keep = rule == OutsideRule::Keep;
        let (px0, py0) = (x0 as f64 - 1.5 - self.pad, y0 as f64 - 1.5 - self.pad);
        let (px1, py1) = (x1 as f64 + 1.5 + self.pad, y1 as f64 + 1.5 + self.pad);
        // The normalised bounding rectangle of the pixel rectangle's outline.
        let (mut a, mut b) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
        let steps = if self.camera.has_distortion() { 64 } else { 1 };
        for i in 0..=steps {
            let f = i as f64 / steps as f64;
            for p in [
                DVec2::new(px0 + f * (px1 - px0), py0),
                DVec2::new(px0 + f * (px1 - px0), py1),
                DVec2::new(px0, py0 + f * (py1 - py0)),
                DVec2::new(px1, py0 + f * (py1 - py0)),
            ] {
                let n = self.camera.pixel_to_normalised(p);
                a = a.min(n);
                b = b.max(n);
            }
        }
        let mut sides = Vec::new();
        let open = |touch: bool| keep && touch;
        if !open(x0 == 0) {
            sides.push(DVec3::new(1.0, 0.0, -a.x));
        }
        if !open(x1 + 1 == w) {
            sides.push(DVec3::new(-1.0, 0.0, b.x));
        }
        if !open(y0 == 0) {
            sides.push(DVec3::new(0.0, 1.0, -a.y));
        }
        if !open(y1 + 1 == h) {
            sides.push(DVec3::new(0.0, -1.0, b.y));
        }
        sides.push(DVec3::Z);
        // Camera coordinates c = R X + t: n_c . c = (R^T n_c) . X + n_c . t.
        sides
            .into_iter()
            .map(|nc| {
                let n = self.camera.direction_to_world(nc);
                (n, nc.dot(DVec3::from_array(self.camera.t)))
            })
            .collect()
    }
}

fn solve3(a: (DVec3, f64), b: (DVec3, f64), c: (DVec3, f64)) -> Option<DVec3> {
    let det = a.0.dot(b.0.cross(c.0));
    let scale = a.0.length() * b.0.length() * c.0.length();
    if det.abs() <= 1e-12 * scale {
        return None;
    }
    // n_i . X = -d_i by Cramer's rule in cross-product form.
    Some((b.0.cross(c.0) * -a.1 + c.0.cross(a.0) * -b.1 + a.0.cross(b.0) * -c.1) / det)
}

/// The voxel grid: centre (i, j, k) at lo + (i + 1/2, j + 1/2, k + 1/2) h.
pub struct Grid {
    pub lo: DVec3,
    pub h: f64,
    pub n: [usize; 3],
    /// The carved box.
    pub hi: DVec3,
}

impl Grid {
    pub fn new(bounds: [f64; 6], resolution: u32) -> Result<Grid> {
        let lo = DVec3::new(bounds[0], bounds[1], bounds[2]);
        let hi = DVec3::new(bounds[3], bounds[4], bounds[5]);
        let h = (hi - lo).max_element() / resolution as f64;
        if !(h.is_finite() && h > 0.0) {
            return Err(Error::InvalidArgument(format!("bounds {bounds:?} give no voxel size")));
        }
        let n = ((hi - lo) / h).to_array().map(|e| ((e - 1e-9).ceil() as usize).max(1));
        Ok(Grid { lo, h, n, hi: lo + DVec3::new(n[0] as f64, n[1] as f64, n[2] as f64) * h })
    }

    pub fn centre(&self, i: usize, j: usize, k: usize) -> DVec3 {
        self.lo + (DVec3::new(i as f64, j as f64, k as f64) + 0.5) * self.h
    }

    /// Whether the point lies in the grid's box (outside it counts as outside the hull).
    pub fn contains(&self, p: DVec3) -> bool {
        p.cmpge(self.lo).all() && p.cmple(self.hi).all()
    }

    /// Padded label grid size: one layer of outside labels around the voxel centres.
    pub fn padded(&self) -> [usize; 3] {
        self.n.map(|e| e + 2)
    }

    pub fn padded_index(&self, i: usize, j: usize, k: usize) -> usize {
        let m = self.padded();
        i + m[0] * (j + m[1] * k)
    }
}

pub struct Carved {
    /// 1 inside, 0 outside, on the padded grid (padded index (i + 1, j + 1, k + 1) is centre (i, j, k)).
    pub labels: Vec<u8>,
    pub occupied: u64,
    pub visited: u64,
}

/// An octree node: level (side 2^level voxels) and its first voxel.
type Node = (u8, [usize; 3]);

/// Levels at and above which a node's children are visited in parallel.
const PARALLEL_LEVELS: u8 = 3;

pub fn carve(views: &Views, grid: &Grid, tracker: &Tracker) -> Result<Carved> {
    let m = grid.padded();
    let cells = m[0] * m[1] * m[2];
    ensure_allocatable(cells, "the voxel labels")?;
    let levels = grid.n.iter().map(|&e| e.next_power_of_two().trailing_zeros()).max().unwrap_or(0) as u8;
    let (inside, visited) = visit(views, grid, (levels, [0, 0, 0]), levels, tracker)?;
    let mut labels = vec![0u8; cells];
    let mut occupied = 0u64;
    for (level, [i0, j0, k0]) in inside {
        let s = 1usize << level;
        let (i1, j1, k1) = ((i0 + s).min(grid.n[0]), (j0 + s).min(grid.n[1]), (k0 + s).min(grid.n[2]));
        for k in k0..k1 {
            for j in j0..j1 {
                let row = grid.padded_index(i0 + 1, j + 1, k + 1);
                labels[row..row + (i1 - i0)].fill(1);
            }
        }
        occupied += ((i1 - i0) * (j1 - j0) * (k1 - k0)) as u64;
    }
    Ok(Carved { labels, occupied, visited })
}

/// The inside nodes under `node` (in a fixed order) and the nodes classified.
fn visit(views: &Views, grid: &Grid, node: Node, top: u8, tracker: &Tracker) -> Result<(Vec<Node>, u64)> {
    let (level, [i0, j0, k0]) = node;
    let s = 1usize << level;
    if i0 >= grid.n[0] || j0 >= grid.n[1] || k0 >= grid.n[2] {
        return Ok((Vec::new(), 0));
    }
    let last = [(i0 + s).min(grid.n[0]) - 1, (j0 + s).min(grid.n[1]) - 1, (k0 + s).min(grid.n[2]) - 1];
    let lo = grid.centre(i0, j0, k0);
    let hi = grid.centre(last[0], last[1], last[2]);
    match views.classify(lo, hi) {
        Class::Outside => return Ok((Vec::new(), 1)),
        Class::Inside => return Ok((vec![node], 1)),
        Class::Partial if level == 0 => return Ok((vec![node], 1)),
        Class::Partial => {}
    }
    let half = s / 2;
    let child = |c: usize| -> Node {
        (level - 1, [i0 + (c & 1) * half, j0 + ((c >> 1) & 1) * half, k0 + ((c >> 2) & 1) * half])
    };
    let parts: Vec<Result<(Vec<Node>, u64)>> = if level + PARALLEL_LEVELS > top {
        (0..8).into_par_iter().map(|c| visit(views, grid, child(c), top, tracker)).collect()
    } else {
        (0..8).map(|c| visit(views, grid, child(c), top, tracker)).collect()
    };
    if level + PARALLEL_LEVELS == top {
        tracker.check()?;
    }
    let mut inside = Vec::new();
    let mut visited = 1;
    for p in parts {
        let (n, v) = p?;
        inside.extend(n);
        visited += v;
    }
    Ok((inside, visited))
}
