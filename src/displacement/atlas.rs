//! The control mesh's texture atlas: three UVs per control triangle (charts may share corners
//! inside a chart and are separate from each other), given by the caller or generated.
//!
//! Given UVs are validated ([`Atlas::from_corner_uvs`]). A generated atlas ([`Atlas::generate`])
//! is isometric: every chart is a piece of the surface unfolded flat across its shared edges,
//! so each triangle keeps its 3D shape up to one global scale and the texel density is uniform.
//! The charts are packed into the image with a gutter around each.

mod pack;

use std::cmp::Ordering;
use std::collections::{BinaryHeap, VecDeque};
use std::f64::consts::{FRAC_1_SQRT_2, SQRT_2};

use glam::{DVec2, DVec3};

use crate::error::{Error, Result};
use crate::mesh::Mesh;
use pack::{Packer, Packing, Shape};

/// Smallest |signed area| of a UV triangle, in units of the whole [0, 1]^2 square.
const MIN_UV_AREA: f64 = 1e-14;
/// Two UV triangles whose interiors overlap by at most this depth (u, v units) only touch:
/// 2^-23, one f32 step at 1, so layouts rounded to f32 are accepted.
const TOUCH_DEPTH: f64 = 1.0 / 8_388_608.0;
/// A control triangle with at most this fraction of the surface's area is degenerate: it
/// cannot be laid out isometrically and has no density.
const DEGENERATE_AREA: f64 = 1e-10;
/// Largest image side [`Atlas::generate`] accepts.
pub const MAX_ATLAS_SIZE: u32 = 32768;
/// Charts are packed on a grid of this many cells on the image's longer side: cells of
/// several texels above it (bounding the packing time), fractions of a texel below (so
/// placements and gutters waste little).
const MAX_PACK_GRID: u32 = 2048;
/// Largest angles between a triangle's normal and its chart's mean normal tried: nearly planar
/// charts leave few slits when unfolded, larger ones need less gutter. Both are grown and the
/// one packing better is kept.
const NORMAL_DEVIATIONS_DEGREES: [f64; 2] = [40.0, 90.0];
/// Weight of a candidate's normal deviation (1 - cos) against its distance from the seed
/// (relative to the largest chart radius) in the order charts grow.
const NORMAL_WEIGHT: f64 = 5.0;
/// Charts of at most this many triangles try only two quarter turns (one triangle: one): they
/// fit holes either way, and it shortens the searches that take longest, the last ones.
const FEW_TRIANGLES: usize = 8;
/// Largest chart diameter (twice the distance from the seed's centroid), as a fraction of the
/// image's shorter side at the first scale tried: large charts waste little on gutters, but
/// pack badly.
const MAX_CHART_EXTENT: f64 = 0.5;
/// The utilisation behind the first scale tried and the chart size limit.
const UTILISATION_GUESS: f64 = 0.7;
/// Packing attempts of the scale search, and the relative precision at which it stops.
const MAX_PACK_ATTEMPTS: usize = 16;
const SCALE_PRECISION: f64 = 1.01;
/// Below this ratio between the smallest scale that did not fit and the largest that did,
/// the search bisects.
const BISECT_BELOW: f64 = 1.03;
/// The share of the image's rows each predicted scale aims at: packings are noisy by about a
/// percent, so aiming just below the limit fits more often than not.
const ROWS_AIMED: f64 = 0.99;
/// Added to the required chart gap (texels) so rounding never takes it below 2 gutters + 1.
const GAP_MARGIN: f64 = 1e-6;

/// Per control triangle, its corners' UVs in [0, 1]^2, and the chart each triangle belongs to.
#[derive(Clone, Debug, PartialEq)]
pub struct Atlas {
    uvs: Vec<[DVec2; 3]>,
    chart_of: Vec<u32>,
    chart_count: u32,
}

/// Options of [`Atlas::generate`].
#[derive(Clone, Debug, PartialEq)]
pub struct AtlasOptions {
    /// The image size the atlas is laid out for (gutters are in texels of this size), each in
    /// [1, 32768].
    pub width: u32,
    pub height: u32,
    /// Empty texels kept around every chart, on every side (finite, >= 0; default 2). Charts
    /// are at least 2 gutters + 1 texels apart, and a gutter + half a texel from the border.
    pub gutter_texels: f64,
}

impl Default for AtlasOptions {
    fn default() -> Self {
        AtlasOptions { width: 2048, height: 2048, gutter_texels: 2.0 }
    }
}

/// Figures of an atlas at a given image size.
#[derive(Clone, Debug, PartialEq)]
pub struct AtlasReport {
    pub charts: u32,
    /// Fraction of the image's texels covered by the charts' triangles (gutters excluded).
    pub utilisation: f64,
    /// Texel density (texels per unit surface area) of the sparsest and densest triangle,
    /// relative to the atlas's overall density (total UV texel area / total surface area).
    /// Degenerate triangles (area at most 1e-10 of the surface's) are left out; NaN if all are.
    pub density_min_ratio: f64,
    pub density_max_ratio: f64,
    /// Smallest distance in texels between two different charts (infinite with one chart).
    pub min_chart_gap_texels: f64,
    pub width: u32,
    pub height: u32,
}

impl Atlas {
    /// Every control triangle's corner UVs, in triangle order.
    pub fn uvs(&self) -> &[[DVec2; 3]] {
        &self.uvs
    }

    /// The chart of triangle t.
    pub fn chart_of(&self, t: usize) -> u32 {
        self.chart_of[t]
    }

    pub fn charts(&self) -> &[u32] {
        &self.chart_of
    }

    pub fn chart_count(&self) -> u32 {
        self.chart_count
    }

    pub fn triangle_count(&self) -> usize {
        self.uvs.len()
    }

    /// An atlas from per-corner UVs (one [uv; 3] per control triangle), validated: one entry
    /// per triangle; every coordinate finite and in [0, 1]; every triangle non-degenerate in UV
    /// (|signed area| > 1e-14); no two triangles overlapping (interiors intersecting deeper than
    /// 2^-23; sharing an edge or a corner, or touching, is fine).
    ///
    /// Charts are the connected groups of triangles sharing UV edges (two corners with the same
    /// mesh vertices and identical UVs), numbered in the order of their smallest triangle.
    /// Either orientation is accepted (a chart may be mirrored), but two triangles sharing a UV
    /// edge must lie on opposite sides of it (else the chart folds over): for a consistently
    /// wound mesh, the triangles of a chart all have the same orientation sign.
    pub fn from_corner_uvs(control: &Mesh, uvs: Vec<[DVec2; 3]>) -> Result<Atlas> {
        if uvs.len() != control.triangle_count() {
            return Err(Error::InvalidAtlas(format!(
                "{} triangle UV entries for a control mesh of {} triangles",
                uvs.len(),
                control.triangle_count()
            )));
        }
        for (t, uv) in uvs.iter().enumerate() {
            for (corner, p) in uv.iter().enumerate() {
                for (axis, value) in [("u", p.x), ("v", p.y)] {
                    if !(0.0..=1.0).contains(&value) {
                        return Err(Error::InvalidAtlas(format!(
                            "triangle {t} corner {corner}: {axis} = {value} is not in [0, 1]"
                        )));
                    }
                }
            }
            let area = signed_area(uv);
            if area.abs() <= MIN_UV_AREA {
                return Err(Error::InvalidAtlas(format!(
                    "triangle {t} is degenerate in UV: signed area {area:e} (|area| must exceed {MIN_UV_AREA:e})"
                )));
            }
        }
        let (chart_of, chart_count) = uv_charts(control, &uvs)?;
        if let Some((a, b, depth)) = first_overlap(&uvs) {
            return Err(Error::InvalidAtlas(format!(
                "triangles {a} and {b} overlap in UV (penetration depth {depth:e})"
            )));
        }
        Ok(Atlas { uvs, chart_of, chart_count })
    }

    /// The atlas of the control mesh's own per-vertex UVs, validated as in
    /// [`Atlas::from_corner_uvs`]; an error if it has none.
    pub fn from_mesh_uvs(control: &Mesh) -> Result<Atlas> {
        let Some(uv) = control.uvs() else {
            return Err(Error::InvalidAtlas("the control mesh has no UVs".into()));
        };
        let uvs = control.triangles().iter().map(|t| t.map(|v| uv[v as usize].as_dvec2())).collect();
        Self::from_corner_uvs(control, uvs)
    }

    /// Generates an isometric atlas for `control` and reports it at the options' image size.
    ///
    /// Charts grow one after the other, each from a seed next to the previous charts,
    /// unfolding neighbours across shared edges (nearest the seed and closest to the chart's
    /// mean normal first) while the new triangle overlaps none of the chart, keeps its normal
    /// within a limit of the chart's mean and the chart within a diameter of half the image
    /// side. Charts are grown with a 40 and a 90 degree limit, and the set that promises the
    /// larger scale after a first packing is kept. Each chart is aligned with its minimum-area
    /// bounding rectangle and never mirrored (a consistently wound mesh gets counter-clockwise
    /// UV triangles). Largest first, each chart goes to the first free position, by rows then
    /// columns, of a grid of 2048 cells on the image's longer side, in the quarter turn whose
    /// bottom is highest; its footprint there (the cells whose centre is within a gutter plus
    /// half a texel plus half a cell diagonal of it) must be free. The scale is the largest
    /// found that packs, searched to 1 %. Degenerate triangles (area at most 1e-10 of the
    /// surface's) get a chart of their own: a right triangle with legs of half a cell.
    /// Deterministic and sequential.
    ///
    /// Errors: [`Error::Option`] for options out of range ([`AtlasOptions::validate`]),
    /// `InvalidArgument` when the charts cannot be packed
    /// at that size and gutter (too many triangles for the image).
    pub fn generate(control: &Mesh, options: &AtlasOptions) -> Result<(Atlas, AtlasReport)> {
        options.validate()?;
        let &AtlasOptions { width, height, gutter_texels: gutter } = options;
        // Texels per packing cell.
        let cell = width.max(height) as f64 / MAX_PACK_GRID as f64;
        let grid = [(width as f64 / cell) as usize, (height as f64 / cell) as usize];
        // Footprints are the cells whose centre lies within `reach` of a chart: two disjoint
        // footprints keep the charts a full gap apart, and the image border half a gap.
        let reach = (2.0 * gutter + 1.0 + GAP_MARGIN) / (2.0 * cell) + FRAC_1_SQRT_2;
        let surface = Surface::new(control);
        let cells = grid[0] * grid[1];
        let first_scale = if surface.total_area > 0.0 {
            (UTILISATION_GUESS * cells as f64 / surface.total_area).sqrt()
        } else {
            1.0
        };
        let radius = 0.5 * MAX_CHART_EXTENT * grid[0].min(grid[1]) as f64 / first_scale;
        // Even a point's footprint holds floor(reach sqrt 2)^2 cells.
        let least = ((reach * SQRT_2).floor().powi(2) as usize).max(1);
        // (packer, its packing at the first scale, the scale it predicts)
        let mut chosen: Option<(Packer, Packing, f64)> = None;
        let mut fewest = usize::MAX;
        for deviation in NORMAL_DEVIATIONS_DEGREES {
            let packer = Packer::new(surface.charts(radius, deviation), grid, reach);
            fewest = fewest.min(packer.shapes.len());
            if packer.shapes.len().saturating_mul(least) > cells {
                continue;
            }
            let packing = packer.at(first_scale);
            let promise = packer.predict(first_scale, &packing);
            if chosen.as_ref().is_none_or(|c| promise > c.2) {
                chosen = Some((packer, packing, promise));
            }
        }
        let placed = chosen.and_then(|(packer, packing, _)| {
            packer.search(first_scale, packing).map(|(scale, places)| (packer.shapes, scale, places))
        });
        let Some((shapes, scale, places)) = placed else {
            return Err(Error::InvalidArgument(format!(
                "the control mesh's {} triangles (at least {fewest} charts) do not fit a {width}x{height} atlas with a gutter of {gutter} texels",
                control.triangle_count()
            )));
        };
        let mut uvs = vec![[DVec2::ZERO; 3]; control.triangle_count()];
        for (shape, place) in shapes.iter().zip(&places) {
            for (&t, corners) in shape.tris.iter().zip(&shape.corners) {
                uvs[t as usize] = corners.map(|p| {
                    let g = place.grid_point(p * shape.scale_by(scale)) * cell;
                    DVec2::new(g.x / width as f64, 1.0 - g.y / height as f64)
                });
            }
        }
        let atlas = Atlas::from_corner_uvs(control, uvs)?;
        let report = atlas.report(control, width, height);
        Ok((atlas, report))
    }

    /// The atlas's figures at a `width` x `height` image. `control` is the mesh the atlas was
    /// made for (panics if its triangle count differs).
    pub fn report(&self, control: &Mesh, width: u32, height: u32) -> AtlasReport {
        assert_eq!(control.triangle_count(), self.uvs.len(), "the atlas is for another mesh");
        let uv_area: Vec<f64> = self.uvs.iter().map(|t| signed_area(t).abs()).collect();
        let area: Vec<f64> = (0..self.uvs.len()).map(|t| control.triangle_area(t)).collect();
        let total: f64 = area.iter().sum();
        let counted = |t: &usize| area[*t] > DEGENERATE_AREA * total;
        let (mut sum_uv, mut sum_3d) = (0.0, 0.0);
        for t in (0..area.len()).filter(counted) {
            sum_uv += uv_area[t];
            sum_3d += area[t];
        }
        let overall = sum_uv / sum_3d;
        let (mut lo, mut hi) = (f64::NAN, f64::NAN);
        for t in (0..area.len()).filter(counted) {
            let ratio = uv_area[t] / area[t] / overall;
            lo = lo.min(ratio);
            hi = hi.max(ratio);
        }
        AtlasReport {
            charts: self.chart_count,
            utilisation: uv_area.iter().sum(),
            density_min_ratio: lo,
            density_max_ratio: hi,
            min_chart_gap_texels: self.min_chart_gap(control, width, height),
            width,
            height,
        }
    }

    /// The smallest texel distance between two charts' outline edges (where different charts
    /// come closest), by bucketing the edges in grids of growing cells: a grid finds every
    /// pair closer than its cell, so the first level with an answer below its cell is exact.
    fn min_chart_gap(&self, control: &Mesh, width: u32, height: u32) -> f64 {
        if self.chart_count < 2 {
            return f64::INFINITY;
        }
        let size = DVec2::new(width as f64, height as f64);
        let pixel = |p: DVec2| DVec2::new(p.x * size.x, (1.0 - p.y) * size.y);
        let segments: Vec<([DVec2; 2], u32)> = uv_edges(control, &self.uvs)
            .chunk_by(|a, b| a.key == b.key)
            .filter(|run| run.len() == 1)
            .map(|run| {
                let (t, e) = (run[0].tri as usize, run[0].edge as usize);
                ([pixel(self.uvs[t][e]), pixel(self.uvs[t][(e + 1) % 3])], self.chart_of[t])
            })
            .collect();
        let mut cell = 8.0;
        loop {
            let n = [(size.x / cell).ceil().max(1.0) as usize, (size.y / cell).ceil().max(1.0) as usize];
            let index = |p: DVec2| {
                let i = |v: f64, n: usize| ((v / cell).floor().max(0.0) as usize).min(n - 1);
                [i(p.x, n[0]), i(p.y, n[1])]
            };
            let buckets = Buckets::new(
                n[0] * n[1],
                segments.iter().map(|(s, _)| {
                    let (lo, hi) = (index(s[0].min(s[1])), index(s[0].max(s[1])));
                    (lo[1]..=hi[1]).flat_map(move |y| (lo[0]..=hi[0]).map(move |x| y * n[0] + x))
                }),
            );
            let mut best = f64::INFINITY;
            let mut test = |i: u32, j: u32| {
                let ((a, ca), (b, cb)) = (&segments[i as usize], &segments[j as usize]);
                if ca != cb {
                    best = best.min(segment_distance(a, b));
                }
            };
            for y in 0..n[1] {
                for x in 0..n[0] {
                    let here = buckets.get(y * n[0] + x);
                    for (k, &i) in here.iter().enumerate() {
                        for &j in &here[k + 1..] {
                            test(i, j);
                        }
                    }
                    for (dx, dy) in [(1, 0), (-1, 1), (0, 1), (1, 1)] {
                        let (nx, ny) = (x as isize + dx, y + dy);
                        if nx < 0 || nx as usize >= n[0] || ny >= n[1] {
                            continue;
                        }
                        for &i in here {
                            for &j in buckets.get(ny * n[0] + nx as usize) {
                                test(i, j);
                            }
                        }
                    }
                }
            }
            if best < cell || n == [1, 1] {
                return best;
            }
            cell *= 4.0;
        }
    }
}

fn signed_area(t: &[DVec2; 3]) -> f64 {
    0.5 * (t[1] - t[0]).perp_dot(t[2] - t[0])
}

fn bounds(t: &[DVec2; 3]) -> (DVec2, DVec2) {
    (t[0].min(t[1]).min(t[2]), t[0].max(t[1]).max(t[2]))
}

fn centroid(t: &[DVec2; 3]) -> DVec2 {
    (t[0] + t[1] + t[2]) / 3.0
}

/// Penetration depth of two triangles: the smallest overlap of their projections on the six
/// edge normals, <= 0 when an edge's line separates them. Convex interiors intersect exactly
/// when it is positive, and it is then the shortest translation that separates them.
fn penetration(a: &[DVec2; 3], b: &[DVec2; 3]) -> f64 {
    let project = |t: &[DVec2; 3], n: DVec2| {
        let d = [t[0].dot(n), t[1].dot(n), t[2].dot(n)];
        (d[0].min(d[1]).min(d[2]), d[0].max(d[1]).max(d[2]))
    };
    let mut depth = f64::INFINITY;
    for t in [a, b] {
        for k in 0..3 {
            let n = (t[(k + 1) % 3] - t[k]).perp().normalize();
            let ((a0, a1), (b0, b1)) = (project(a, n), project(b, n));
            depth = depth.min(a1.min(b1) - a0.max(b0));
        }
    }
    depth
}

fn point_segment_distance(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    let ab = b - a;
    let len2 = ab.length_squared();
    let t = if len2 > 0.0 { ((p - a).dot(ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
    p.distance(a + ab * t)
}

fn segment_distance(a: &[DVec2; 2], b: &[DVec2; 2]) -> f64 {
    let side = |p: DVec2, q: DVec2, r: DVec2| (q - p).perp_dot(r - p);
    let crossing = side(a[0], a[1], b[0]) * side(a[0], a[1], b[1]) < 0.0
        && side(b[0], b[1], a[0]) * side(b[0], b[1], a[1]) < 0.0;
    if crossing {
        return 0.0;
    }
    point_segment_distance(a[0], b[0], b[1])
        .min(point_segment_distance(a[1], b[0], b[1]))
        .min(point_segment_distance(b[0], a[0], a[1]))
        .min(point_segment_distance(b[1], a[0], a[1]))
}

/// Items in buckets, stored compactly (bucket b's items are `items[start[b]..start[b + 1]]`,
/// in item order).
struct Buckets {
    start: Vec<u32>,
    items: Vec<u32>,
}

impl Buckets {
    fn new<I: Iterator<Item = usize>>(count: usize, of: impl Iterator<Item = I> + Clone) -> Buckets {
        let mut start = vec![0u32; count + 1];
        for b in of.clone().flatten() {
            start[b + 1] += 1;
        }
        for b in 0..count {
            start[b + 1] += start[b];
        }
        let mut fill = start.clone();
        let mut items = vec![0u32; start[count] as usize];
        for (i, bs) in of.enumerate() {
            for b in bs {
                items[fill[b] as usize] = i as u32;
                fill[b] += 1;
            }
        }
        Buckets { start, items }
    }

    fn get(&self, b: usize) -> &[u32] {
        &self.items[self.start[b] as usize..self.start[b + 1] as usize]
    }
}

/// One triangle edge in UV: its mesh vertices (smaller first) with their UVs' bits. Two
/// triangles share a UV edge exactly when their edges have the same key.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct UvEdge {
    key: (u32, u32, [u64; 4]),
    tri: u32,
    edge: u8,
}

/// Every triangle edge in UV, sorted by key (then triangle), so shared edges are runs.
fn uv_edges(control: &Mesh, uvs: &[[DVec2; 3]]) -> Vec<UvEdge> {
    // + 0.0 makes -0 and 0 the same UV.
    let bits = |p: DVec2| [(p.x + 0.0).to_bits(), (p.y + 0.0).to_bits()];
    let mut edges = Vec::with_capacity(3 * uvs.len());
    for (t, (tri, uv)) in control.triangles().iter().zip(uvs).enumerate() {
        for e in 0..3 {
            let (i, j) = if tri[e] < tri[(e + 1) % 3] { (e, (e + 1) % 3) } else { ((e + 1) % 3, e) };
            let ([a, b], [c, d]) = (bits(uv[i]), bits(uv[j]));
            edges.push(UvEdge { key: (tri[i], tri[j], [a, b, c, d]), tri: t as u32, edge: e as u8 });
        }
    }
    edges.sort_unstable();
    edges
}

/// The charts (connected components over shared UV edges, numbered by smallest triangle) and
/// their count; an error if two triangles sharing a UV edge lie on the same side of it.
fn uv_charts(control: &Mesh, uvs: &[[DVec2; 3]]) -> Result<(Vec<u32>, u32)> {
    // Which side of the edge, from its smaller vertex to its larger, the third corner is on.
    let side = |x: &UvEdge| {
        let (t, e) = (x.tri as usize, x.edge as usize);
        let tri = control.triangles()[t];
        let (i, j) = if tri[e] < tri[(e + 1) % 3] { (e, (e + 1) % 3) } else { ((e + 1) % 3, e) };
        let uv = &uvs[t];
        (uv[j] - uv[i]).perp_dot(uv[(e + 2) % 3] - uv[i])
    };
    let mut parent: Vec<u32> = (0..uvs.len() as u32).collect();
    let find = |parent: &mut Vec<u32>, mut i: u32| {
        while parent[i as usize] != i {
            parent[i as usize] = parent[parent[i as usize] as usize];
            i = parent[i as usize];
        }
        i
    };
    for run in uv_edges(control, uvs).chunk_by(|a, b| a.key == b.key) {
        for (k, x) in run.iter().enumerate() {
            for y in &run[k + 1..] {
                if side(x) * side(y) > 0.0 {
                    return Err(Error::InvalidAtlas(format!(
                        "triangles {} and {} share the UV edge of vertices {}-{} and lie on the same side of it (the chart folds over)",
                        x.tri, y.tri, x.key.0, x.key.1
                    )));
                }
            }
            let (a, b) = (find(&mut parent, run[0].tri), find(&mut parent, x.tri));
            parent[a.max(b) as usize] = a.min(b);
        }
    }
    let mut chart_of = vec![u32::MAX; uvs.len()];
    let mut count = 0;
    for t in 0..uvs.len() {
        let root = find(&mut parent, t as u32) as usize;
        if chart_of[root] == u32::MAX {
            chart_of[root] = count;
            count += 1;
        }
        chart_of[t] = chart_of[root];
    }
    Ok((chart_of, count))
}

/// The first pair (smallest indices) of UV triangles overlapping deeper than `TOUCH_DEPTH`,
/// with its depth. Triangles are bucketed by bounding box in a uniform grid of about their
/// size; each pair is tested only in the bucket holding the low corner of its boxes' overlap.
fn first_overlap(uvs: &[[DVec2; 3]]) -> Option<(usize, usize, f64)> {
    let boxes: Vec<(DVec2, DVec2)> = uvs.iter().map(bounds).collect();
    let mean_extent =
        boxes.iter().map(|(lo, hi)| (*hi - *lo).max_element()).sum::<f64>() / boxes.len() as f64;
    let most = (2.0 * (uvs.len() as f64).sqrt()).ceil().min(4096.0);
    let n = (1.0 / mean_extent).floor().clamp(1.0, most) as usize;
    let cell = |p: DVec2| [((p.x * n as f64) as usize).min(n - 1), ((p.y * n as f64) as usize).min(n - 1)];
    let buckets = Buckets::new(
        n * n,
        boxes.iter().map(|(lo, hi)| {
            let (lo, hi) = (cell(*lo), cell(*hi));
            (lo[1]..=hi[1]).flat_map(move |y| (lo[0]..=hi[0]).map(move |x| y * n + x))
        }),
    );
    let mut found: Option<(usize, usize, f64)> = None;
    for b in 0..n * n {
        let here = buckets.get(b);
        for (k, &i) in here.iter().enumerate() {
            for &j in &here[k + 1..] {
                let (i, j) = (i as usize, j as usize);
                let (lo, hi) = (boxes[i].0.max(boxes[j].0), boxes[i].1.min(boxes[j].1));
                if hi.x <= lo.x || hi.y <= lo.y {
                    continue;
                }
                let [x, y] = cell(lo);
                if y * n + x != b || found.is_some_and(|(a, c, _)| (a, c) < (i, j)) {
                    continue;
                }
                let depth = penetration(&uvs[i], &uvs[j]);
                if depth > TOUCH_DEPTH {
                    found = Some((i, j, depth));
                }
            }
        }
    }
    found
}

/// The control surface as chart growth sees it.
struct Surface<'a> {
    mesh: &'a Mesh,
    area: Vec<f64>,
    /// Unit normal of each triangle, in its own winding.
    normal: Vec<DVec3>,
    degenerate: Vec<bool>,
    /// Every triangle edge as (smaller vertex, larger vertex, triangle, edge), sorted: the
    /// triangles across an edge are its run.
    edges: Vec<(u32, u32, u32, u8)>,
    /// Per triangle edge (3 t + e), its run in `edges`.
    run: Vec<(u32, u32)>,
    total_area: f64,
    mean_edge: f64,
}

/// A candidate for a growing chart: triangle `tri` unfolded across `parent`'s edge `edge`.
struct Candidate {
    cost: f64,
    tri: u32,
    parent: u32,
    edge: u8,
}

impl Ord for Candidate {
    /// Reversed, so that `BinaryHeap` pops the cheapest (ties: smallest indices).
    fn cmp(&self, o: &Self) -> Ordering {
        o.cost
            .total_cmp(&self.cost)
            .then(o.tri.cmp(&self.tri))
            .then(o.parent.cmp(&self.parent))
            .then(o.edge.cmp(&self.edge))
    }
}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

impl PartialEq for Candidate {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}

impl Eq for Candidate {}

/// A uniform grid over the disc a chart may grow in, listing its triangles by bounding box.
struct ChartGrid {
    n: usize,
    cell: f64,
    origin: DVec2,
    cells: Vec<Vec<u32>>,
}

impl ChartGrid {
    /// Cells about an edge long, at most 64 a side.
    fn new(radius: f64, mean_edge: f64) -> ChartGrid {
        let n = (2.0 * radius / mean_edge).ceil().clamp(1.0, 64.0) as usize;
        ChartGrid { n, cell: 2.0 * radius / n as f64, origin: DVec2::ZERO, cells: vec![Vec::new(); n * n] }
    }

    fn reset(&mut self, centre: DVec2) {
        self.origin = centre - DVec2::splat(0.5 * self.n as f64 * self.cell);
        self.cells.iter_mut().for_each(Vec::clear);
    }

    fn range(&self, t: &[DVec2; 3]) -> impl Iterator<Item = usize> + use<> {
        let (lo, hi) = bounds(t);
        let n = self.n;
        let index = |v: f64| ((v / self.cell).floor().max(0.0) as usize).min(n - 1);
        let (x0, x1) = (index(lo.x - self.origin.x), index(hi.x - self.origin.x));
        let (y0, y1) = (index(lo.y - self.origin.y), index(hi.y - self.origin.y));
        (y0..=y1).flat_map(move |y| (x0..=x1).map(move |x| y * n + x))
    }

    fn insert(&mut self, id: u32, t: &[DVec2; 3]) {
        for c in self.range(t) {
            self.cells[c].push(id);
        }
    }

    /// Whether `t` overlaps a listed triangle deeper than `tolerance`.
    fn overlaps(&self, t: &[DVec2; 3], pos: &[[DVec2; 3]], tolerance: f64) -> bool {
        let (lo, hi) = bounds(t);
        self.range(t).any(|c| {
            self.cells[c].iter().any(|&u| {
                let (ulo, uhi) = bounds(&pos[u as usize]);
                let (a, b) = (lo.max(ulo), hi.min(uhi));
                a.x < b.x && a.y < b.y && penetration(t, &pos[u as usize]) > tolerance
            })
        })
    }
}

impl<'a> Surface<'a> {
    fn new(mesh: &'a Mesh) -> Surface<'a> {
        let n = mesh.triangle_count();
        let area: Vec<f64> = (0..n).map(|t| mesh.triangle_area(t)).collect();
        let total_area: f64 = area.iter().sum();
        let degenerate: Vec<bool> = area.iter().map(|&a| a <= DEGENERATE_AREA * total_area).collect();
        let normal = (0..n).map(|t| mesh.triangle_cross(t).normalize_or_zero()).collect();
        let mut edges = Vec::with_capacity(3 * n);
        for (t, tri) in mesh.triangles().iter().enumerate() {
            for e in 0..3 {
                let (a, b) = (tri[e], tri[(e + 1) % 3]);
                edges.push((a.min(b), a.max(b), t as u32, e as u8));
            }
        }
        edges.sort_unstable();
        let mut run = vec![(0, 0); 3 * n];
        let mut start = 0;
        for group in edges.chunk_by(|a, b| (a.0, a.1) == (b.0, b.1)) {
            let end = start + group.len() as u32;
            for &(_, _, t, e) in group {
                run[3 * t as usize + e as usize] = (start, end);
            }
            start = end;
        }
        let (mut length, mut count) = (0.0, 0);
        for t in (0..n).filter(|&t| !degenerate[t]) {
            let p = mesh.triangle_f64(t);
            length += p[0].distance(p[1]) + p[1].distance(p[2]) + p[2].distance(p[0]);
            count += 3;
        }
        let mean_edge = if count > 0 { length / count as f64 } else { 1.0 };
        Surface { mesh, area, normal, degenerate, edges, run, total_area, mean_edge }
    }

    /// The triangles across edge e of t.
    fn neighbours(&self, t: u32, e: usize) -> impl Iterator<Item = u32> + '_ {
        let (a, b) = self.run[3 * t as usize + e];
        self.edges[a as usize..b as usize].iter().map(|x| x.2).filter(move |&u| u != t)
    }

    /// Triangle t laid flat with its first edge along +x, counter-clockwise.
    fn flat(&self, t: u32) -> [DVec2; 3] {
        let [a, b, c] = self.mesh.triangle_f64(t as usize);
        let (e, f) = (b - a, c - a);
        let len = e.length();
        [DVec2::ZERO, DVec2::new(len, 0.0), DVec2::new(f.dot(e) / len, f.cross(e).length() / len)]
    }

    /// Triangle t unfolded across edge `edge` of the placed triangle `parent`: the shared
    /// corners copied exactly, the third one on the other side of the edge, isometrically.
    fn unfold(&self, pos: &[[DVec2; 3]], parent: u32, edge: usize, t: u32) -> [DVec2; 3] {
        let tris = self.mesh.triangles();
        let tp = tris[parent as usize];
        let pp = pos[parent as usize];
        let (pa, pb, pc) = (pp[edge], pp[(edge + 1) % 3], pp[(edge + 2) % 3]);
        let tt = tris[t as usize];
        let corner = |v: u32| tt.iter().position(|&w| w == v).expect("t shares the edge");
        let (ia, ib) = (corner(tp[edge]), corner(tp[(edge + 1) % 3]));
        let ic = 3 - ia - ib;
        let x = self.mesh.triangle_f64(t as usize);
        let (e, f) = (x[ib] - x[ia], x[ic] - x[ia]);
        let along = f.dot(e) / e.length_squared();
        let height = f.cross(e).length() / e.length();
        let edge2 = pb - pa;
        let side = if edge2.perp_dot(pc - pa) > 0.0 { -1.0 } else { 1.0 };
        let mut out = [DVec2::ZERO; 3];
        out[ia] = pa;
        out[ib] = pb;
        out[ic] = pa + edge2 * along + edge2.perp() * (side * height / edge2.length());
        out
    }

    /// t's normal on the chart's side: flipped where the unfolding mirrors its winding.
    fn chart_normal(&self, t: u32, p: &[DVec2; 3]) -> DVec3 {
        self.normal[t as usize] * signed_area(p).signum()
    }

    /// The charts, grown one after the other from seeds next to the previous charts (so the
    /// leftovers between charts stay few), within `radius` of their seed's centroid and
    /// `deviation` degrees of their mean normal. Then one chart per degenerate triangle.
    fn charts(&self, radius: f64, deviation: f64) -> Vec<Shape> {
        const FREE: u32 = u32::MAX;
        let n = self.mesh.triangle_count();
        let mut chart_of = vec![FREE; n];
        let mut pos = vec![[DVec2::ZERO; 3]; n];
        let mut charts: Vec<Vec<u32>> = Vec::new();
        let mut front = VecDeque::new();
        let mut next_unseen = 0;
        let cos_max = deviation.to_radians().cos();
        let tolerance = 1e-9 * self.mean_edge;
        let mut grid = ChartGrid::new(radius, self.mean_edge);
        let mut heap = BinaryHeap::new();
        loop {
            let seed = loop {
                match front.pop_front() {
                    Some(t) if chart_of[t as usize] == FREE => break Some(t),
                    Some(_) => continue,
                    None => {
                        while next_unseen < n
                            && (chart_of[next_unseen] != FREE || self.degenerate[next_unseen])
                        {
                            next_unseen += 1;
                        }
                        break (next_unseen < n).then_some(next_unseen as u32);
                    }
                }
            };
            let Some(seed) = seed else { break };
            let id = charts.len() as u32;
            pos[seed as usize] = self.flat(seed);
            let centre = centroid(&pos[seed as usize]);
            grid.reset(centre);
            grid.insert(seed, &pos[seed as usize]);
            chart_of[seed as usize] = id;
            let mut tris = vec![seed];
            let mut normal_sum = self.normal[seed as usize] * self.area[seed as usize];
            let mut placed = seed;
            loop {
                let mean = normal_sum.normalize_or_zero();
                for e in 0..3 {
                    for u in self.neighbours(placed, e) {
                        if chart_of[u as usize] == FREE && !self.degenerate[u as usize] {
                            let p = self.unfold(&pos, placed, e, u);
                            let cost = centroid(&p).distance(centre) / radius
                                + NORMAL_WEIGHT * (1.0 - self.chart_normal(u, &p).dot(mean));
                            heap.push(Candidate { cost, tri: u, parent: placed, edge: e as u8 });
                        }
                    }
                }
                let accepted = loop {
                    let Some(c) = heap.pop() else { break None };
                    if chart_of[c.tri as usize] != FREE {
                        continue;
                    }
                    let p = self.unfold(&pos, c.parent, c.edge as usize, c.tri);
                    if self.chart_normal(c.tri, &p).dot(normal_sum.normalize_or_zero()) >= cos_max
                        && p.iter().all(|q| q.distance(centre) <= radius)
                        && !grid.overlaps(&p, &pos, tolerance)
                    {
                        break Some((c.tri, p));
                    }
                };
                let Some((t, p)) = accepted else { break };
                pos[t as usize] = p;
                chart_of[t as usize] = id;
                grid.insert(t, &p);
                normal_sum += self.chart_normal(t, &p) * self.area[t as usize];
                tris.push(t);
                placed = t;
            }
            for &t in &tris {
                for e in 0..3 {
                    front.extend(
                        self.neighbours(t, e)
                            .filter(|&u| chart_of[u as usize] == FREE && !self.degenerate[u as usize]),
                    );
                }
            }
            charts.push(tris);
        }
        let mut shapes: Vec<Shape> =
            charts.into_iter().map(|tris| self.shape(tris, &pos, &chart_of)).collect();
        for t in (0..n as u32).filter(|&t| self.degenerate[t as usize]) {
            let corners = vec![[DVec2::ZERO, DVec2::new(0.5, 0.0), DVec2::new(0.0, -0.5)]];
            shapes.push(Shape { tris: vec![t], corners, outline: vec![[true; 3]], fixed: true, area: 0.0 });
        }
        shapes
    }

    /// A grown chart ready to pack: y mirrored (rows grow downwards, and v = 1 - y keeps the
    /// chart's orientation), aligned with its minimum-area bounding rectangle, and its outline
    /// edges: those not shared exactly with another triangle of the chart.
    fn shape(&self, tris: Vec<u32>, pos: &[[DVec2; 3]], chart_of: &[u32]) -> Shape {
        let mirrored: Vec<[DVec2; 3]> =
            tris.iter().map(|&t| pos[t as usize].map(|p| DVec2::new(p.x, -p.y))).collect();
        let d = rectangle_direction(mirrored.iter().flatten().copied().collect());
        let corners = mirrored.iter().map(|t| t.map(|p| DVec2::new(p.dot(d), d.perp_dot(p)))).collect();
        let tri = self.mesh.triangles();
        let outline = tris
            .iter()
            .map(|&t| {
                let shared = |e: usize| {
                    self.neighbours(t, e).any(|u| {
                        let at = |v: u32| {
                            let k = tri[u as usize].iter().position(|&w| w == v).expect("shared edge");
                            pos[u as usize][k]
                        };
                        let (a, b) = (tri[t as usize][e], tri[t as usize][(e + 1) % 3]);
                        chart_of[u as usize] == chart_of[t as usize]
                            && at(a) == pos[t as usize][e]
                            && at(b) == pos[t as usize][(e + 1) % 3]
                    })
                };
                [!shared(0), !shared(1), !shared(2)]
            })
            .collect();
        let area = tris.iter().map(|&t| self.area[t as usize]).sum();
        Shape { tris, corners, outline, fixed: false, area }
    }
}

/// The direction of the edge of the points' convex hull whose bounding rectangle has the
/// least area (x axis for fewer than two distinct points).
fn rectangle_direction(mut p: Vec<DVec2>) -> DVec2 {
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    // Andrew's monotone chain: lower hull, then upper hull.
    let mut hull: Vec<DVec2> = Vec::with_capacity(p.len() + 1);
    for pass in 0..2 {
        let start = hull.len();
        let points: Box<dyn Iterator<Item = &DVec2>> =
            if pass == 0 { Box::new(p.iter()) } else { Box::new(p.iter().rev()) };
        for &q in points {
            while hull.len() >= start + 2 {
                let (a, b) = (hull[hull.len() - 2], hull[hull.len() - 1]);
                if (b - a).perp_dot(q - a) > 0.0 {
                    break;
                }
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    let mut best = (f64::INFINITY, DVec2::X);
    for k in 0..hull.len() {
        let d = (hull[(k + 1) % hull.len()] - hull[k]).normalize_or_zero();
        if d == DVec2::ZERO {
            continue;
        }
        let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
        for q in &hull {
            let r = DVec2::new(q.dot(d), d.perp_dot(*q));
            lo = lo.min(r);
            hi = hi.max(r);
        }
        let area = (hi - lo).element_product();
        if area < best.0 {
            best = (area, d);
        }
    }
    best.1
}

#[cfg(test)]
mod tests;
