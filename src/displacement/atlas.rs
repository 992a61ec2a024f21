//! The control mesh's texture atlas: three UVs per control triangle (charts may share corners
//! inside a chart and are separate from each other), given by the caller or generated.
//!
//! Given UVs are validated ([`Atlas::from_corner_uvs`]). A generated atlas ([`Atlas::generate`])
//! is isometric: every chart is a piece of the surface unfolded flat across its shared edges,
//! so each triangle keeps its 3D shape up to one global scale and the texel density is uniform.
//! The charts are packed into the image with a gutter around each.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, VecDeque};
use std::f64::consts::{FRAC_1_SQRT_2, PI, SQRT_2};

use glam::{DVec2, DVec3};

use crate::error::{Error, Result};
use crate::mesh::Mesh;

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
    /// Errors: `InvalidArgument` for options out of range, or when the charts cannot be packed
    /// at that size and gutter (too many triangles for the image).
    pub fn generate(control: &Mesh, options: &AtlasOptions) -> Result<(Atlas, AtlasReport)> {
        let &AtlasOptions { width, height, gutter_texels: gutter } = options;
        for (name, v) in [("width", width), ("height", height)] {
            if !(1..=MAX_ATLAS_SIZE).contains(&v) {
                return Err(Error::InvalidArgument(format!(
                    "atlas {name} must be in [1, {MAX_ATLAS_SIZE}], got {v}"
                )));
            }
        }
        if !(gutter.is_finite() && gutter >= 0.0) {
            return Err(Error::InvalidArgument(format!(
                "atlas gutter_texels must be finite and >= 0, got {gutter}"
            )));
        }
        // A chart lies a gutter plus half a texel inside the border on every side, so a gutter
        // wider than the image leaves no room; refused before footprints sized by it are made
        // (1e20 used to allocate without bound: issue 20).
        if 2.0 * gutter + 1.0 > width.min(height) as f64 {
            return Err(Error::InvalidArgument(format!(
                "atlas gutter_texels {gutter} is too wide: the charts do not fit a {width}x{height} atlas (2 gutters + 1 texel must fit its shorter side)"
            )));
        }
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

/// A chart ready to pack.
struct Shape {
    tris: Vec<u32>,
    /// Per triangle, its corners in the packing frame: surface units (grid cells for a fixed
    /// chart), y down.
    corners: Vec<[DVec2; 3]>,
    /// Per triangle edge, whether it is on the chart's outline.
    outline: Vec<[bool; 3]>,
    /// A degenerate triangle's chart: its size is in grid cells, whatever the scale.
    fixed: bool,
    area: f64,
}

impl Shape {
    fn scale_by(&self, scale: f64) -> f64 {
        if self.fixed { 1.0 } else { scale }
    }

    /// The chart's footprint at `scale` (grid cells per surface unit), turned by `turns`
    /// quarter turns: the cells whose centre is inside a triangle or within `reach` of an
    /// outline edge (so within `reach` of the chart), rasterised row by row as runs.
    fn footprint(&self, scale: f64, reach: f64, turns: u8) -> Mask {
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
fn turn(p: DVec2, turns: u8) -> DVec2 {
    match turns % 4 {
        0 => p,
        1 => DVec2::new(-p.y, p.x),
        2 => -p,
        _ => DVec2::new(p.y, -p.x),
    }
}

/// Slack of the inside tests, in cells: a centre on an edge shared by two triangles is inside
/// both, whatever the rounding.
const RASTER_SLACK: f64 = 1e-9;

/// Pushes (row, first, last) for the cells whose centre is on the horizontal line y through
/// the centres and in [lo, hi].
fn push_span(spans: &mut Vec<(i64, i64, i64)>, row: i64, lo: f64, hi: f64) {
    let (first, last) = ((lo - 0.5).ceil() as i64, (hi - 0.5).floor() as i64);
    if first <= last {
        spans.push((row, first, last));
    }
}

/// The cells whose centre is inside triangle q (inclusive).
fn triangle_spans(q: &[DVec2; 3], spans: &mut Vec<(i64, i64, i64)>) {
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
fn capsule_spans(a: DVec2, b: DVec2, reach: f64, spans: &mut Vec<(i64, i64, i64)>) {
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
struct Mask {
    w: u32,
    h: usize,
    /// The cell of the chart's frame at the mask's (0, 0).
    origin: [i64; 2],
    /// Row j's runs [start, end) are `runs[row_start[j]..row_start[j + 1]]`.
    row_start: Vec<u32>,
    runs: Vec<(u32, u32)>,
    /// Per row, its longest run.
    longest: Vec<u32>,
    /// The rows in the order the fit test takes them: the widest first.
    order: Vec<usize>,
    /// A few of them, bottom first, whose longest runs a row position must pass to be tried.
    probes: Vec<usize>,
    /// Its cells.
    count: usize,
}

impl Mask {
    /// The mask of spans (row, first, last) in any order, overlapping or not.
    fn new(spans: Vec<(i64, i64, i64)>) -> Mask {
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

    fn from_runs(w: u32, origin: [i64; 2], row_start: Vec<u32>, runs: Vec<(u32, u32)>) -> Mask {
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
    fn half_turned(&self) -> Mask {
        let mut row_start = vec![0];
        let mut runs = Vec::with_capacity(self.runs.len());
        for j in (0..self.h).rev() {
            runs.extend(self.row(j).iter().rev().map(|&(a, b)| (self.w - b, self.w - a)));
            row_start.push(runs.len() as u32);
        }
        let origin = [-self.origin[0] - self.w as i64, -self.origin[1] - self.h as i64];
        Mask::from_runs(self.w, origin, row_start, runs)
    }

    fn row(&self, j: usize) -> &[(u32, u32)] {
        &self.runs[self.row_start[j] as usize..self.row_start[j + 1] as usize]
    }
}

/// The packing area: per row, its free runs [start, end) in order.
struct Strip {
    width: u32,
    free: Vec<Vec<(u32, u32)>>,
    /// Per row, its longest free run.
    longest: Vec<u32>,
    used: usize,
}

impl Strip {
    fn new(width: usize, rows: usize) -> Strip {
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
    fn fit_in_row(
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
    fn first_fit(&self, m: &Mask, y_max: usize) -> Option<(u32, usize)> {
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

    fn blit(&mut self, m: &Mask, x: u32, y: usize) {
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
struct Place {
    turns: u8,
    origin: [i64; 2],
    x: u32,
    y: usize,
}

impl Place {
    /// A point of the chart's frame (already scaled) in grid cells.
    fn grid_point(&self, p: DVec2) -> DVec2 {
        let q = turn(p, self.turns);
        q - DVec2::new(self.origin[0] as f64, self.origin[1] as f64)
            + DVec2::new(self.x as f64, self.y as f64)
    }
}

/// The outcome of packing at one scale: the rows it took, in a strip twice the image's height
/// (estimated from the share placed if that ran out), and the places if they fit the image.
struct Packing {
    rows: f64,
    /// The footprints' cells.
    cells: usize,
    places: Option<Vec<Place>>,
}

/// Packs charts into the grid.
struct Packer {
    shapes: Vec<Shape>,
    /// The packing order: largest area first.
    order: Vec<usize>,
    grid: [usize; 2],
    reach: f64,
    /// The charts' total area.
    area: f64,
}

impl Packer {
    fn new(shapes: Vec<Shape>, grid: [usize; 2], reach: f64) -> Packer {
        let mut order: Vec<usize> = (0..shapes.len()).collect();
        order.sort_by(|&a, &b| shapes[b].area.total_cmp(&shapes[a].area).then(a.cmp(&b)));
        let area = shapes.iter().map(|s| s.area).sum();
        Packer { shapes, order, grid, reach, area }
    }

    /// Packs at `scale`: each chart at the first free position (rows, then columns) in each
    /// of its quarter turns, keeping the turn that ends highest up.
    fn at(&self, scale: f64) -> Packing {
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
    fn predict(&self, scale: f64, packing: &Packing) -> f64 {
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
    fn search(&self, mut scale: f64, mut packing: Packing) -> Option<(f64, Vec<Place>)> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    // Utilisation floors, a little under what was measured.
    const FLOOR_SPHERE_1024: f64 = 0.58;
    const FLOOR_SPHERE_256: f64 = 0.50;
    const FLOOR_GRID_2048: f64 = 0.53;
    const FLOOR_GRID_512: f64 = 0.43;
    const FLOOR_FLAT: f64 = 0.56;
    const FLOOR_STRIP: f64 = 0.75;
    const FLOOR_HORSE_2048: f64 = 0.62;
    const FLOOR_HORSE_512: f64 = 0.49;

    fn mesh(p: &[[f32; 3]], t: &[[u32; 3]]) -> Mesh {
        Mesh::new(p.iter().map(|&v| Vec3::from(v)).collect(), t.to_vec()).unwrap()
    }

    fn tri(p: [[f64; 2]; 3]) -> [DVec2; 3] {
        p.map(|q| DVec2::new(q[0], q[1]))
    }

    fn refused(r: Result<Atlas>) -> String {
        match r {
            Err(Error::InvalidAtlas(m)) => m,
            other => panic!("expected InvalidAtlas, got {other:?}"),
        }
    }

    /// A unit square of two triangles sharing edge 0-2, and a third triangle apart.
    fn square_and_triangle() -> Mesh {
        mesh(
            &[
                [0., 0., 0.],
                [1., 0., 0.],
                [1., 1., 0.],
                [0., 1., 0.],
                [3., 0., 0.],
                [4., 0., 0.],
                [3., 1., 0.],
            ],
            &[[0, 1, 2], [0, 2, 3], [4, 5, 6]],
        )
    }

    /// UVs for `square_and_triangle`: the square in [0, 0.5]^2, the triangle at u >= 0.6.
    fn good_uvs() -> Vec<[DVec2; 3]> {
        vec![
            tri([[0.0, 0.0], [0.5, 0.0], [0.5, 0.5]]),
            tri([[0.0, 0.0], [0.5, 0.5], [0.0, 0.5]]),
            tri([[0.6, 0.0], [0.9, 0.0], [0.6, 0.3]]),
        ]
    }

    #[test]
    fn valid_uvs_give_charts_over_shared_uv_edges() {
        let m = square_and_triangle();
        let atlas = Atlas::from_corner_uvs(&m, good_uvs()).unwrap();
        assert_eq!((atlas.chart_count(), atlas.charts()), (2, &[0, 0, 1][..]));
        assert_eq!(atlas.triangle_count(), 3);
        // The same square split at a seam (the shared edge's UVs differ): two charts.
        let mut seam = good_uvs();
        seam[1] = tri([[0.0, 0.0], [0.5, 0.5000001], [0.0, 0.5]]);
        assert_eq!(Atlas::from_corner_uvs(&m, seam).unwrap().charts(), &[0, 1, 2]);
    }

    #[test]
    fn charts_are_numbered_by_their_smallest_triangle() {
        // Triangles 0 and 2 share UV edge 1-2 and triangles 1 and 3 share UV edge 5-6.
        let m = mesh(
            &[
                [0., 0., 0.],
                [1., 0., 0.],
                [0., 1., 0.],
                [1., 1., 0.],
                [3., 0., 0.],
                [4., 0., 0.],
                [3., 1., 0.],
                [4., 1., 0.],
            ],
            &[[0, 1, 2], [4, 5, 6], [1, 3, 2], [5, 7, 6]],
        );
        let uvs = vec![
            tri([[0.0, 0.0], [0.4, 0.0], [0.0, 0.4]]),
            tri([[0.5, 0.0], [0.9, 0.0], [0.5, 0.4]]),
            tri([[0.4, 0.0], [0.4, 0.4], [0.0, 0.4]]),
            tri([[0.9, 0.0], [0.9, 0.4], [0.5, 0.4]]),
        ];
        let atlas = Atlas::from_corner_uvs(&m, uvs).unwrap();
        assert_eq!((atlas.chart_count(), atlas.charts()), (2, &[0, 1, 0, 1][..]));
        assert_eq!(atlas.chart_of(3), 1);
    }

    #[test]
    fn wrong_count_is_refused() {
        let m = square_and_triangle();
        let mut uvs = good_uvs();
        uvs.pop();
        assert!(
            refused(Atlas::from_corner_uvs(&m, uvs))
                .contains("2 triangle UV entries for a control mesh of 3")
        );
    }

    #[test]
    fn coordinates_outside_the_unit_square_or_not_finite_are_refused() {
        let m = square_and_triangle();
        for (t, c, axis, value, shown) in [
            (1, 2, 0, 1.5, "triangle 1 corner 2: u = 1.5"),
            (2, 0, 1, -0.25, "triangle 2 corner 0: v = -0.25"),
            (0, 1, 0, f64::NAN, "triangle 0 corner 1: u = NaN"),
            (2, 1, 1, f64::INFINITY, "triangle 2 corner 1: v = inf"),
        ] {
            let mut uvs = good_uvs();
            uvs[t][c][axis] = value;
            let message = refused(Atlas::from_corner_uvs(&m, uvs));
            assert!(message.contains(shown), "{message}");
        }
        // 0 and 1 themselves are inside.
        let mut uvs = good_uvs();
        uvs[2] = tri([[0.6, 0.0], [1.0, 0.0], [1.0, 1.0]]);
        Atlas::from_corner_uvs(&m, uvs).unwrap();
    }

    #[test]
    fn degenerate_uv_triangles_are_refused() {
        let m = square_and_triangle();
        let mut uvs = good_uvs();
        uvs[2] = tri([[0.6, 0.0], [0.7, 0.1], [0.8, 0.2]]);
        let message = refused(Atlas::from_corner_uvs(&m, uvs));
        assert!(message.contains("triangle 2 is degenerate"), "{message}");
        let mut uvs = good_uvs();
        uvs[0][2] = uvs[0][1];
        assert!(refused(Atlas::from_corner_uvs(&m, uvs)).contains("triangle 0 is degenerate"));
    }

    #[test]
    fn overlapping_triangles_are_refused_touching_ones_are_not() {
        let m = square_and_triangle();
        let mut uvs = good_uvs();
        uvs[2] = tri([[0.4, 0.1], [0.9, 0.1], [0.4, 0.4]]);
        let message = refused(Atlas::from_corner_uvs(&m, uvs));
        assert!(message.contains("triangles 0 and 2 overlap"), "{message}");
        // One inside another, sharing no edge.
        let mut uvs = good_uvs();
        uvs[2] = tri([[0.3, 0.05], [0.45, 0.05], [0.45, 0.2]]);
        assert!(refused(Atlas::from_corner_uvs(&m, uvs)).contains("triangles 0 and 2 overlap"));
        // Touching along an edge (different mesh vertices) and at a corner: fine.
        for third in [[[0.5, 0.0], [0.9, 0.0], [0.5, 0.5]], [[0.5, 0.5], [0.9, 0.5], [0.5, 0.9]]] {
            let mut uvs = good_uvs();
            uvs[2] = tri(third);
            let atlas = Atlas::from_corner_uvs(&m, uvs).unwrap();
            assert_eq!(atlas.charts(), &[0, 0, 1]);
            assert_eq!(atlas.report(&m, 100, 100).min_chart_gap_texels, 0.0);
        }
    }

    #[test]
    fn folded_charts_are_refused() {
        let m = square_and_triangle();
        let mut uvs = good_uvs();
        // Triangle 1 flipped onto triangle 0's side of their shared UV edge.
        uvs[1] = tri([[0.0, 0.0], [0.5, 0.5], [0.45, 0.05]]);
        let message = refused(Atlas::from_corner_uvs(&m, uvs));
        assert!(message.contains("triangles 0 and 1 share the UV edge of vertices 0-2"), "{message}");
        // A whole chart mirrored is fine.
        let mirrored = good_uvs().into_iter().map(|t| t.map(|p| DVec2::new(1.0 - p.x, p.y))).collect();
        Atlas::from_corner_uvs(&m, mirrored).unwrap();
    }

    #[test]
    fn mesh_uvs_are_validated() {
        let m = square_and_triangle();
        assert!(refused(Atlas::from_mesh_uvs(&m)).contains("no UVs"));
        let uv = [[0.0, 0.0], [0.5, 0.0], [0.5, 0.5], [0.0, 0.5], [0.6, 0.0], [0.9, 0.0], [0.6, 0.3]];
        let with = m.clone().with_uvs(uv.iter().map(|&[u, v]| glam::Vec2::new(u, v)).collect()).unwrap();
        assert_eq!(Atlas::from_mesh_uvs(&with).unwrap().charts(), &[0, 0, 1]);
        let mut bad = uv;
        bad[6] = [0.2, 0.2];
        let with = m.with_uvs(bad.iter().map(|&[u, v]| glam::Vec2::new(u, v)).collect()).unwrap();
        assert!(refused(Atlas::from_mesh_uvs(&with)).contains("overlap"));
    }

    #[test]
    fn report_figures() {
        let m = square_and_triangle();
        let atlas = Atlas::from_corner_uvs(&m, good_uvs()).unwrap();
        let r = atlas.report(&m, 200, 100);
        assert_eq!((r.charts, r.width, r.height), (2, 200, 100));
        assert!((r.utilisation - (0.25 + 0.045)).abs() < 1e-12, "{r:?}");
        // Square: 0.25 UV per 1 unit; triangle: 0.045 per 0.5 (overall 0.295 / 1.5).
        let overall = 0.295 / 1.5;
        assert!((r.density_max_ratio - 0.25 / overall).abs() < 1e-12, "{r:?}");
        assert!((r.density_min_ratio - 0.09 / overall).abs() < 1e-12, "{r:?}");
        // Nearest points: the square's edge u = 0.5 and the triangle's corner at u = 0.6:
        // 0.1 * 200 texels.
        assert!((r.min_chart_gap_texels - 20.0).abs() < 1e-9, "{r:?}");
    }

    /// Issue 20 defect 1: a finite but huge gutter (1e20) allocated footprints without bound
    /// and aborted the process; it is refused, as every gutter wider than the image.
    #[test]
    fn huge_finite_gutter_is_invalid_not_an_abort() {
        let m = square_and_triangle();
        for g in [1e19, 1e20, 1e300, f64::MAX, 32.0] {
            let options = AtlasOptions { width: 64, height: 64, gutter_texels: g };
            match Atlas::generate(&m, &options) {
                Err(Error::InvalidArgument(message)) => assert!(message.contains("gutter"), "{message}"),
                other => panic!("gutter {g}: {other:?}"),
            }
        }
        // The largest gutter that fits is still accepted.
        let options = AtlasOptions { width: 512, height: 512, gutter_texels: 20.0 };
        assert!(Atlas::generate(&m, &options).is_ok());
    }

    #[test]
    fn generate_refuses_bad_options() {
        let m = square_and_triangle();
        for (w, h, g, says) in [
            (0, 64, 2.0, "width"),
            (64, 40_000, 2.0, "height"),
            (64, 64, f64::NAN, "gutter"),
            (64, 64, -1.0, "gutter"),
            (64, 64, f64::INFINITY, "gutter"),
        ] {
            let options = AtlasOptions { width: w, height: h, gutter_texels: g };
            match Atlas::generate(&m, &options) {
                Err(Error::InvalidArgument(message)) => assert!(message.contains(says), "{message}"),
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn a_mesh_too_large_for_the_image_is_an_error() {
        // 1000 separate triangles: each needs a chart of its own and a gutter around it.
        let (mut p, mut t) = (Vec::new(), Vec::new());
        for i in 0..1000u32 {
            let (x, y) = ((i % 40) as f32 * 2.0, (i / 40) as f32 * 2.0);
            p.extend([Vec3::new(x, y, 0.0), Vec3::new(x + 1.0, y, 0.0), Vec3::new(x, y + 1.0, 0.3)]);
            t.push([3 * i, 3 * i + 1, 3 * i + 2]);
        }
        let soup = Mesh::new(p, t).unwrap();
        for size in [1, 16, 64, 128] {
            let start = std::time::Instant::now();
            let options = AtlasOptions { width: size, height: size, gutter_texels: 2.0 };
            match Atlas::generate(&soup, &options) {
                Err(Error::InvalidArgument(message)) => assert!(message.contains("do not fit"), "{message}"),
                other => panic!("{size}: {other:?}"),
            }
            eprintln!("{size}: refused in {:?}", start.elapsed());
        }
        // At 256 the same triangles fit.
        check_generated(&soup, &AtlasOptions { width: 256, height: 256, gutter_texels: 2.0 }, 0.05);
    }

    /// Generates twice (the same bits) and checks the atlas independently: it validates, every
    /// triangle keeps its shape at one scale, charts are 2 gutters + 1 texels apart and a
    /// gutter + half a texel inside the border, and the utilisation reaches `floor`.
    fn check_generated(m: &Mesh, options: &AtlasOptions, floor: f64) -> (Atlas, AtlasReport) {
        let start = std::time::Instant::now();
        let (atlas, report) = Atlas::generate(m, options).unwrap();
        let took = start.elapsed();
        assert_eq!(
            Atlas::generate(m, options).unwrap(),
            (atlas.clone(), report.clone()),
            "not deterministic"
        );
        assert_eq!(Atlas::from_corner_uvs(m, atlas.uvs().to_vec()).unwrap(), atlas);
        assert_eq!(atlas.report(m, options.width, options.height), report);
        let &AtlasOptions { width, height, gutter_texels: g } = options;
        let pixel = |p: DVec2| DVec2::new(p.x * width as f64, (1.0 - p.y) * height as f64);
        let total: f64 = (0..m.triangle_count()).map(|t| m.triangle_area(t)).sum();
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for (t, uv) in atlas.uvs().iter().enumerate() {
            let q = uv.map(pixel);
            for p in q {
                let margin = p.x.min(p.y).min(width as f64 - p.x).min(height as f64 - p.y);
                assert!(margin >= g + 0.5 - 1e-9, "triangle {t} is {margin} texels from the border");
            }
            if m.triangle_area(t) > DEGENERATE_AREA * total {
                let x = m.triangle_f64(t);
                for k in 0..3 {
                    let ratio = q[k].distance(q[(k + 1) % 3]) / x[k].distance(x[(k + 1) % 3]);
                    lo = lo.min(ratio);
                    hi = hi.max(ratio);
                }
            }
        }
        assert!(hi / lo < 1.0 + 1e-6, "not isometric: texels per unit {lo} to {hi}");
        assert!(report.density_min_ratio >= 0.99 && report.density_max_ratio <= 1.01, "{report:?}");
        assert!(report.min_chart_gap_texels >= 2.0 * g + 1.0, "{report:?}");
        assert!(report.utilisation >= floor, "{report:?}");
        assert_eq!(report.charts, atlas.chart_count());
        eprintln!("{} triangles at {width}x{height}: {report:?} in {took:?}", m.triangle_count());
        (atlas, report)
    }

    #[test]
    fn generated_atlas_of_a_sphere() {
        let m = crate::param::tests::icosphere(3, 1.0);
        check_generated(
            &m,
            &AtlasOptions { width: 1024, height: 1024, gutter_texels: 2.0 },
            FLOOR_SPHERE_1024,
        );
        check_generated(&m, &AtlasOptions { width: 256, height: 128, gutter_texels: 1.0 }, FLOOR_SPHERE_256);
    }

    #[test]
    fn generated_atlas_of_a_wavy_grid() {
        let m = crate::metro::tests::grid(30, |x, y| 0.2 * (6.0 * x).sin() * (5.0 * y).cos());
        check_generated(&m, &AtlasOptions::default(), FLOOR_GRID_2048);
        check_generated(&m, &AtlasOptions { width: 512, height: 512, gutter_texels: 4.0 }, FLOOR_GRID_512);
    }

    #[test]
    fn flat_pieces() {
        // A lone triangle: one chart, no gap to report.
        let lone = mesh(&[[0., 0., 0.], [1., 0., 0.], [0., 2., 1.]], &[[0, 1, 2]]);
        let (_, r) = check_generated(&lone, &AtlasOptions { width: 64, height: 32, gutter_texels: 2.0 }, 0.3);
        assert_eq!(r.charts, 1);
        assert_eq!(r.min_chart_gap_texels, f64::INFINITY);
        // A large flat piece is cut to pack (charts span at most half the image).
        let flat = crate::metro::tests::grid(20, |_, _| 0.0);
        let (_, r) =
            check_generated(&flat, &AtlasOptions { width: 512, height: 512, gutter_texels: 2.0 }, FLOOR_FLAT);
        assert!(r.charts > 1);
    }

    #[test]
    fn degenerate_triangles_get_small_charts_of_their_own() {
        // A grid plus a zero-area triangle (three collinear points) and a repeated triangle.
        let g = crate::metro::tests::grid(10, |x, _| 0.3 * x * x);
        let mut p = g.positions().to_vec();
        let mut t = g.triangles().to_vec();
        let n = p.len() as u32;
        p.extend([Vec3::new(2.0, 0.0, 0.0), Vec3::new(2.5, 0.0, 0.0), Vec3::new(3.0, 0.0, 0.0)]);
        t.push([n, n + 1, n + 2]);
        t.push(t[0]);
        let m = Mesh::new(p, t).unwrap();
        let (atlas, r) =
            check_generated(&m, &AtlasOptions { width: 512, height: 512, gutter_texels: 2.0 }, 0.55);
        let zero = m.triangle_count() - 2;
        let alone = (0..m.triangle_count()).filter(|&k| atlas.chart_of(k) == atlas.chart_of(zero)).count();
        assert_eq!(alone, 1, "the zero-area triangle has its own chart");
        assert!(signed_area(&atlas.uvs()[zero]).abs() > MIN_UV_AREA);
        assert!(r.charts >= 2);
    }

    #[test]
    fn a_mesh_of_degenerate_triangles_only() {
        let m = mesh(&[[0., 0., 0.], [1., 0., 0.], [2., 0., 0.], [3., 0., 0.]], &[[0, 1, 2], [1, 2, 3]]);
        let (atlas, r) =
            Atlas::generate(&m, &AtlasOptions { width: 64, height: 64, gutter_texels: 2.0 }).unwrap();
        assert_eq!(r.charts, 2);
        assert!(r.density_min_ratio.is_nan() && r.density_max_ratio.is_nan(), "{r:?}");
        assert!(r.min_chart_gap_texels >= 5.0, "{r:?}");
        assert_eq!(Atlas::from_corner_uvs(&m, atlas.uvs().to_vec()).unwrap(), atlas);
    }

    #[test]
    fn a_long_thin_strip_is_cut_to_fit() {
        // 200 x 1 quads: far longer than the image is wide at any useful scale.
        let (n, mut p, mut t) = (200u32, Vec::new(), Vec::new());
        for i in 0..=n {
            p.push(Vec3::new(i as f32, 0.0, 0.0));
            p.push(Vec3::new(i as f32, 1.0, 0.0));
        }
        for i in 0..n {
            let (a, b) = (2 * i, 2 * i + 2);
            t.push([a, b, b + 1]);
            t.push([a, b + 1, a + 1]);
        }
        let m = Mesh::new(p, t).unwrap();
        let (_, r) =
            check_generated(&m, &AtlasOptions { width: 1024, height: 1024, gutter_texels: 2.0 }, FLOOR_STRIP);
        assert!(r.charts > 1);
    }

    /// A ~5000-triangle control of the horse scan (plain QEM: fast).
    #[test]
    fn generated_atlas_of_the_horse_control() {
        // Missing data: skipped, or a failure when $CI is set.
        let Some(dir) = crate::mesh::io::test_data_dir() else { return };
        let (scan, _) = crate::mesh::io::load(&dir.join("horse.ply")).unwrap();
        let options = crate::simplify::SimplifyOptions {
            target_triangles: Some(5000),
            injective: false,
            metro: None,
            fold_samples: 0,
            ..Default::default()
        };
        let control = crate::simplify::injective(&scan, &options, None).unwrap().0;
        for (size, floor) in [(2048, FLOOR_HORSE_2048), (512, FLOOR_HORSE_512)] {
            check_generated(&control, &AtlasOptions { width: size, height: size, gutter_texels: 2.0 }, floor);
        }
    }
}
