//! Baking d (eq 7-9) from a parameterisation onto sample points over the control surface:
//! the texels of an atlas image, or the lattice points of a level-k subdivision (per-face
//! arrays). Both are the same process over a different *domain*.
//!
//! Every sample belongs to one control triangle t (its owner) and lies in t's 2D frame (the
//! atlas's pixel coordinates, or lattice coordinates). A detail triangle is drawn into t's
//! frame by expressing its three vertices in t's normal-volume: a vertex mapped to t keeps
//! its (alpha, beta, d); any other is solved in t's *extended* normal-volume (eq 6 with alpha,
//! beta unbounded, the root nearest its own d). Eq 7 places the vertices in the frame and eq
//! 8-9 interpolate d at the samples the triangle covers. So a detail triangle straddling
//! control triangles is drawn whole into each of their frames and clipped to the samples each
//! owns, and texels in a chart's gutter (owned by the nearest triangle of the chart) are
//! filled from real data the same way.
//!
//! Rules (documented in the report and the mask):
//! - **Fold-over**: where several detail triangles with different d cover a sample, the
//!   smallest |d| wins (the surface nearest the control, as the parameterisation chooses),
//!   ties to the smaller detail triangle; such samples are counted and flagged. (Neighbours
//!   sharing the edge or vertex a sample lies on give it the same d: not a fold.)
//! - **Distortion**: a detail triangle is not drawn into a control triangle whose extended
//!   normal-volume stretches it to more than `MAX_STRETCH` times its own size (far from that
//!   triangle the extended volume no longer describes the surface); counted.
//! - **Holes**: a sample no detail triangle covers gets d from a line along the interpolated
//!   normal through its base point against the detail mesh (the crossing with the smallest
//!   |d|, within twice the largest |d| mapped around its control triangle); still uncovered
//!   samples are filled by diffusion (harmonic interpolation from their known neighbours,
//!   started from per-control-vertex means).

use std::collections::HashMap;

use glam::{DVec2, DVec3};
use rayon::prelude::*;

use super::subdivide::{Subdivision, lattice_index, samples_per_face};
use crate::error::{Error, Result};
use crate::mesh::{Mesh, vertex_rings};
use crate::numeric::conjugate_gradients;
use crate::param::mapper::{Corners, Prepared, control_corners, solve_extended};
use crate::param::{Param, PointParam};
use crate::progress::{Progress, Tracker};
use crate::spatial::{BoxBvh, TriangleBvh};

/// How much larger than itself a detail triangle may be drawn in another control triangle's
/// extended normal-volume (see `BakeReport::pairs_distorted`).
pub const MAX_STRETCH: f64 = 2.0;

/// Mask bits of a baked sample.
pub const MASK_CHART: u8 = 1;
/// Owned by a triangle it lies outside of: a chart's gutter.
pub const MASK_GUTTER: u8 = 2;
/// d from a detail triangle covering it.
pub const MASK_COVERED: u8 = 4;
/// Covered by more than one detail triangle (fold-over); the smallest |d| was kept.
pub const MASK_FOLD: u8 = 8;
/// Uncovered; d from the normal line's crossing with the detail mesh.
pub const MASK_RAY_FILLED: u8 = 16;
/// Uncovered and missed by the normal line; d by diffusion.
pub const MASK_DIFFUSED: u8 = 32;

#[derive(Clone, Debug, PartialEq)]
pub struct BakeOptions {
    /// Texels around every chart that are filled too (image bakes; per-face arrays need none).
    pub gutter_texels: f64,
    /// Fill uncovered samples (normal line, then diffusion); false leaves them at 0.
    pub fill_holes: bool,
    /// Largest |d| the hole-filling line searches; None = per control triangle, twice the
    /// largest |d| of the detail vertices mapped around it (capped by the envelope).
    pub max_abs_d: Option<f64>,
    /// Diffusion iterations at most (conjugate gradients; stops earlier once converged).
    pub diffusion_iterations: u32,
}

impl Default for BakeOptions {
    fn default() -> Self {
        BakeOptions { gutter_texels: 2.0, fill_holes: true, max_abs_d: None, diffusion_iterations: 2000 }
    }
}

/// What a bake did. Sample counts are texels for an image, lattice points for per-face arrays.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BakeReport {
    /// Samples owned by a control triangle (image: chart and gutter texels).
    pub samples: u64,
    /// Of those, in a gutter.
    pub gutter: u64,
    pub covered: u64,
    /// Covered more than once (fold-over).
    pub fold: u64,
    pub ray_filled: u64,
    pub diffused: u64,
    /// Left at 0: uncovered with `fill_holes` off.
    pub unfilled: u64,
    /// Image texels outside every chart and gutter (0 for per-face arrays).
    pub empty: u64,
    /// Over the owned samples.
    pub min_d: f64,
    pub max_d: f64,
    /// (detail triangle, control triangle) pairs drawn, and those a vertex of which could not
    /// be expressed in the control triangle's extended normal-volume within the envelope.
    pub pairs: u64,
    pub pairs_skipped: u64,
    /// Pairs not drawn because the detail triangle, expressed in the control triangle's
    /// extended normal-volume, would be stretched over more than `MAX_STRETCH` times its own
    /// size: far from that triangle, where its extended normal-volume no longer describes
    /// the surface (it would paint a sliver of made-up d over samples the detail does not
    /// reach there; those are filled as holes instead).
    pub pairs_distorted: u64,
}

impl BakeReport {
    /// covered / samples.
    pub fn coverage_fraction(&self) -> f64 {
        if self.samples == 0 { 0.0 } else { self.covered as f64 / self.samples as f64 }
    }
    /// ray_filled + diffused.
    pub fn filled(&self) -> u64 {
        self.ray_filled + self.diffused
    }
}

/// A baked image: values row-major (row 0 at the top), the mask, the report.
#[derive(Clone, Debug, PartialEq)]
pub struct BakedImage {
    pub width: u32,
    pub height: u32,
    pub values: Vec<f32>,
    pub mask: Vec<u8>,
    pub report: BakeReport,
}

/// Per-face arrays: `values[t * samples_per_face(level) + lattice_index]`; samples shared by
/// neighbouring faces (edges, corners) hold identical values.
#[derive(Clone, Debug, PartialEq)]
pub struct BakedFaces {
    pub level: u32,
    pub values: Vec<f32>,
    pub mask: Vec<u8>,
    pub report: BakeReport,
}

/// Samples in one control triangle's frame.
trait Domain: Sync {
    fn sample_count(&self) -> usize;
    /// Triangle t's corners in the frame.
    fn frame(&self, t: usize) -> [DVec2; 3];
    /// The sample grid window [x0, x1) x [y0, y1) holding every sample t owns.
    fn window(&self, t: usize) -> [i64; 4];
    /// The sample at grid point (x, y): its frame position and its index if t owns it.
    fn sample(&self, t: usize, x: i64, y: i64) -> (DVec2, Option<usize>);
    /// Owner and weights (alpha, beta) of sample s.
    fn owner(&self, s: usize) -> Option<(u32, f64, f64)>;
    /// MASK_CHART for an owned sample, with MASK_GUTTER outside its owner; 0 if unowned.
    fn class(&self, s: usize) -> u8;
    /// For every listed sample, the samples next to it (diffusion's graph; symmetric).
    fn neighbours(&self, samples: &[usize]) -> Vec<Vec<usize>>;
    /// Frame distance around a triangle within which it may own samples, plus slack for the
    /// difference between neighbouring triangles' extended frames.
    fn margin(&self) -> f64;
}

fn barycentric2(f: &[DVec2; 3], p: DVec2) -> Option<(f64, f64)> {
    let (e1, e2, q) = (f[1] - f[0], f[2] - f[0], p - f[0]);
    let det = e1.perp_dot(e2);
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let b = q.perp_dot(e2) / det;
    let c = e1.perp_dot(q) / det;
    Some((1.0 - b - c, b))
}

fn point_segment_distance(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    let ab = b - a;
    let t =
        if ab.length_squared() > 0.0 { ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0) } else { 0.0 };
    p.distance(a + ab * t)
}

/// Corner c's distance to the opposite edge's line, per corner (0 for a degenerate frame).
fn frame_heights(f: &[DVec2; 3]) -> [f64; 3] {
    let area2 = (f[1] - f[0]).perp_dot(f[2] - f[0]).abs();
    std::array::from_fn(|c| {
        let len = f[(c + 1) % 3].distance(f[(c + 2) % 3]);
        if len > 0.0 { area2 / len } else { 0.0 }
    })
}

/// Distance from p to the triangle f (0 inside or on it).
fn point_triangle_distance(f: &[DVec2; 3], p: DVec2) -> f64 {
    let s = [
        (f[1] - f[0]).perp_dot(p - f[0]),
        (f[2] - f[1]).perp_dot(p - f[1]),
        (f[0] - f[2]).perp_dot(p - f[2]),
    ];
    if (s[0] >= 0.0 && s[1] >= 0.0 && s[2] >= 0.0) || (s[0] <= 0.0 && s[1] <= 0.0 && s[2] <= 0.0) {
        return 0.0;
    }
    point_segment_distance(p, f[0], f[1])
        .min(point_segment_distance(p, f[1], f[2]))
        .min(point_segment_distance(p, f[2], f[0]))
}

/// The texels of a width x height image over an atlas; each owned by the control triangle of
/// its chart nearest to its centre within the gutter (ties: the smaller triangle).
struct TexelDomain<'a> {
    width: usize,
    height: usize,
    frames: Vec<[DVec2; 3]>,
    owner: Vec<u32>,
    /// MASK_CHART (and MASK_GUTTER outside its owner triangle) per owned texel, else 0.
    class: Vec<u8>,
    gutter: f64,
    charts: &'a [u32],
}

impl<'a> TexelDomain<'a> {
    fn new(atlas: &'a super::Atlas, width: u32, height: u32, gutter: f64) -> TexelDomain<'a> {
        let (w, h) = (width as usize, height as usize);
        let frames: Vec<[DVec2; 3]> = atlas
            .uvs()
            .iter()
            .map(|uv| uv.map(|p| DVec2::new(p.x * width as f64, (1.0 - p.y) * height as f64)))
            .collect();
        // Rows in bands, each band's triangles listed, so the bands fill in parallel.
        const BAND: usize = 32;
        let bands = h.div_ceil(BAND);
        let mut in_band: Vec<Vec<u32>> = vec![Vec::new(); bands];
        let mut windows = Vec::with_capacity(frames.len());
        for (t, f) in frames.iter().enumerate() {
            let win = texel_window(f, gutter, w, h);
            windows.push(win);
            if win[1] > win[0] && win[3] > win[2] {
                for band in
                    in_band.iter_mut().take((win[3] as usize - 1) / BAND + 1).skip(win[2] as usize / BAND)
                {
                    band.push(t as u32);
                }
            }
        }
        let mut owner = vec![u32::MAX; w * h];
        let mut class = vec![0u8; w * h];
        owner
            .par_chunks_mut(BAND * w)
            .zip(class.par_chunks_mut(BAND * w))
            .zip(in_band.par_iter())
            .enumerate()
            .for_each(|(band, ((rows, classes), tris))| {
                let y0 = band * BAND;
                let mut best = vec![f64::INFINITY; rows.len()];
                for &t in tris {
                    let win = windows[t as usize];
                    let f = &frames[t as usize];
                    for y in (win[2] as usize).max(y0)..(win[3] as usize).min(y0 + rows.len() / w) {
                        for x in win[0] as usize..win[1] as usize {
                            let p = DVec2::new(x as f64 + 0.5, y as f64 + 0.5);
                            let dist = point_triangle_distance(f, p);
                            let slot = (y - y0) * w + x;
                            if dist <= gutter && dist < best[slot] {
                                best[slot] = dist;
                                rows[slot] = t;
                            }
                        }
                    }
                }
                for ((c, &o), &d) in classes.iter_mut().zip(rows.iter()).zip(&best) {
                    if o != u32::MAX {
                        *c = if d > 0.0 { MASK_CHART | MASK_GUTTER } else { MASK_CHART };
                    }
                }
            });
        TexelDomain { width: w, height: h, frames, owner, class, gutter, charts: atlas.charts() }
    }
}

/// Texel window [x0, x1) x [y0, y1) of the texels within `gutter` of frame f.
fn texel_window(f: &[DVec2; 3], gutter: f64, w: usize, h: usize) -> [i64; 4] {
    let lo = f[0].min(f[1]).min(f[2]) - gutter;
    let hi = f[0].max(f[1]).max(f[2]) + gutter;
    // Texel x has its centre at x + 0.5: centres in [lo, hi].
    let x0 = ((lo.x - 0.5).ceil().max(0.0)) as i64;
    let y0 = ((lo.y - 0.5).ceil().max(0.0)) as i64;
    let x1 = (((hi.x - 0.5).floor() + 1.0).min(w as f64)) as i64;
    let y1 = (((hi.y - 0.5).floor() + 1.0).min(h as f64)) as i64;
    [x0, x1.max(x0), y0, y1.max(y0)]
}

impl Domain for TexelDomain<'_> {
    fn sample_count(&self) -> usize {
        self.width * self.height
    }
    fn frame(&self, t: usize) -> [DVec2; 3] {
        self.frames[t]
    }
    fn window(&self, t: usize) -> [i64; 4] {
        texel_window(&self.frames[t], self.gutter, self.width, self.height)
    }
    fn sample(&self, t: usize, x: i64, y: i64) -> (DVec2, Option<usize>) {
        let s = y as usize * self.width + x as usize;
        (DVec2::new(x as f64 + 0.5, y as f64 + 0.5), (self.owner[s] == t as u32).then_some(s))
    }
    fn class(&self, s: usize) -> u8 {
        self.class[s]
    }
    fn owner(&self, s: usize) -> Option<(u32, f64, f64)> {
        let t = self.owner[s];
        if t == u32::MAX {
            return None;
        }
        let p = DVec2::new((s % self.width) as f64 + 0.5, (s / self.width) as f64 + 0.5);
        let (a, b) = barycentric2(&self.frames[t as usize], p)?;
        Some((t, a, b))
    }
    fn neighbours(&self, samples: &[usize]) -> Vec<Vec<usize>> {
        samples
            .iter()
            .map(|&s| {
                let chart = self.charts[self.owner[s] as usize];
                let (x, y) = (s % self.width, s / self.width);
                let mut out = Vec::with_capacity(4);
                let mut push = |n: usize| {
                    let o = self.owner[n];
                    if o != u32::MAX && self.charts[o as usize] == chart {
                        out.push(n);
                    }
                };
                if x > 0 {
                    push(s - 1);
                }
                if x + 1 < self.width {
                    push(s + 1);
                }
                if y > 0 {
                    push(s - self.width);
                }
                if y + 1 < self.height {
                    push(s + self.width);
                }
                out
            })
            .collect()
    }
    fn margin(&self) -> f64 {
        self.gutter + 0.75
    }
}

/// The vertices of a level-k subdivision; lattice point (i, j) of a triangle sits at (i, j)
/// in its frame [(0, 0), (N, 0), (0, N)].
struct LatticeDomain {
    sub: Subdivision,
    n: usize,
    per_face: usize,
}

impl LatticeDomain {
    fn new(control: &Mesh, level: u32) -> Result<LatticeDomain> {
        let sub = Subdivision::new(control, level)?;
        Ok(LatticeDomain { n: 1 << level, per_face: samples_per_face(level), sub })
    }
}

impl Domain for LatticeDomain {
    fn sample_count(&self) -> usize {
        self.sub.vertex_count()
    }
    fn frame(&self, _t: usize) -> [DVec2; 3] {
        let n = self.n as f64;
        [DVec2::ZERO, DVec2::new(n, 0.0), DVec2::new(0.0, n)]
    }
    fn window(&self, _t: usize) -> [i64; 4] {
        [0, self.n as i64 + 1, 0, self.n as i64 + 1]
    }
    fn sample(&self, t: usize, x: i64, y: i64) -> (DVec2, Option<usize>) {
        let p = DVec2::new(x as f64, y as f64);
        let (i, j) = (x as usize, y as usize);
        if i + j > self.n {
            return (p, None);
        }
        let v = self.sub.face_vertices[t * self.per_face + lattice_index(self.n, i, j)] as usize;
        (p, (self.sub.samples[v].triangle == t as u32).then_some(v))
    }
    fn class(&self, s: usize) -> u8 {
        if self.sub.samples[s].triangle == u32::MAX { 0 } else { MASK_CHART }
    }
    fn owner(&self, s: usize) -> Option<(u32, f64, f64)> {
        let smp = self.sub.samples[s];
        (smp.triangle != u32::MAX).then_some((smp.triangle, smp.alpha(), smp.beta()))
    }
    fn neighbours(&self, samples: &[usize]) -> Vec<Vec<usize>> {
        // One pass over the subdivided triangles collects the edges at the listed vertices.
        let mut slot = vec![u32::MAX; self.sub.vertex_count()];
        for (i, &s) in samples.iter().enumerate() {
            slot[s] = i as u32;
        }
        let mut out = vec![Vec::new(); samples.len()];
        for t in &self.sub.triangles {
            for e in 0..3 {
                let (a, b) = (t[e] as usize, t[(e + 1) % 3] as usize);
                if slot[a] != u32::MAX {
                    out[slot[a] as usize].push(b);
                }
                if slot[b] != u32::MAX {
                    out[slot[b] as usize].push(a);
                }
            }
        }
        for list in &mut out {
            list.sort_unstable();
            list.dedup();
        }
        out
    }
    fn margin(&self) -> f64 {
        // Samples lie in their owner; only a detail triangle reaching a shared edge or corner
        // can cover a neighbour's sample there.
        1e-6 * self.n as f64
    }
}

/// A sample's best cover so far, and whether another cover had a different d (a fold).
#[derive(Clone, Copy)]
struct Cover {
    d: f64,
    detail: u32,
    covered: bool,
    fold: bool,
}

/// What drawing into one control triangle gives: the covers of the samples it owns, and the
/// pairs skipped and found too distorted.
type Tile = (Vec<(usize, Cover)>, u64, u64);

const NO_COVER: Cover = Cover { d: 0.0, detail: u32::MAX, covered: false, fold: false };

/// The edge function of segment (a, b) at p with a sign that depends only on the segment as a
/// set, not on its direction: shared detail edges then split samples exactly.
#[inline]
fn edge(a: DVec2, b: DVec2, p: DVec2) -> f64 {
    if (a.x, a.y) < (b.x, b.y) { (b - a).perp_dot(p - a) } else { (a - b).perp_dot(p - b) }
}

/// Is p inside or on the triangle q (edge function values e, opposite-corner values o)? A
/// sample on a shared detail edge is taken by both triangles, with the same d; only covers
/// whose d differ make a fold.
#[inline]
fn inside(e: [f64; 3], o: [f64; 3]) -> bool {
    (0..3).all(|i| e[i] == 0.0 || (e[i] > 0.0) == (o[i] > 0.0))
}

struct Context<'a> {
    corners: Vec<Corners>,
    prepared: Vec<Prepared>,
    points: &'a [PointParam],
    positions: Vec<DVec3>,
    detail_triangles: &'a [[u32; 3]],
    limit: f64,
    /// Per control triangle, frame units per unit of surface length: sqrt(frame area / area).
    scales: Vec<f64>,
    /// Per control triangle, its frame heights: corner c's distance to the opposite edge.
    heights: Vec<[f64; 3]>,
    /// Covers of one sample whose d differ by no more than this are one surface (a shared
    /// detail edge or vertex), not a fold: far above the rounding of eq 9, far below detail.
    same_d: f64,
}

/// Bakes d over `domain`: returns per-sample values and mask bits, and the report.
fn bake_domain(
    domain: &dyn Domain,
    param: &Param,
    control: &Mesh,
    detail: &Mesh,
    options: &BakeOptions,
    tracker: &Tracker,
) -> Result<(Vec<f32>, Vec<u8>, BakeReport)> {
    let corners = control_corners(control);
    let ctx = Context {
        prepared: corners.iter().map(Prepared::new).collect(),
        corners,
        points: param.points(),
        positions: detail.positions().iter().map(|p| p.as_dvec3()).collect(),
        detail_triangles: detail.triangles(),
        limit: param.max_abs_d(),
        same_d: 1e-9 * control.bbox_diagonal(),
        heights: (0..control.triangle_count()).map(|t| frame_heights(&domain.frame(t))).collect(),
        scales: (0..control.triangle_count())
            .map(|t| {
                let f = domain.frame(t);
                let area = control.triangle_area(t);
                if area > 0.0 { ((f[1] - f[0]).perp_dot(f[2] - f[0]).abs() / 2.0 / area).sqrt() } else { 0.0 }
            })
            .collect(),
    };
    let t_count = control.triangle_count();
    let (ring_start, ring_ids) = vertex_rings(control.triangles(), control.vertex_count());
    let ring = |v: u32| &ring_ids[ring_start[v as usize] as usize..ring_start[v as usize + 1] as usize];
    let frames: Vec<[DVec2; 3]> = (0..t_count).map(|t| domain.frame(t)).collect();

    // 1. (control triangle, detail triangle) pairs to draw, sorted.
    let pairs = pairs_to_draw(&ctx, control, &frames, &ring, domain.margin());
    tracker.advance(1)?;

    // 2. Draw each control triangle's detail triangles into the samples it owns.
    let (cover, mut report) = draw_tiles(domain, &ctx, &pairs, t_count);
    tracker.advance(1)?;

    // 3. Masks, and the samples left uncovered.
    let (mut values, mut mask, uncovered) = classify_samples(domain, cover, &mut report);

    // 4. Holes: first along the sample's normal line, then by diffusion.
    if options.fill_holes && !uncovered.is_empty() {
        let reach = hole_line_reach(param, control, &ring, options.max_abs_d);
        let hits = hole_line_hits(domain, &ctx, &reach, &uncovered);
        let mut still = Vec::new();
        for (&s, hit) in uncovered.iter().zip(hits) {
            match hit {
                Some(d) => {
                    values[s] = d;
                    mask[s] |= MASK_RAY_FILLED;
                    report.ray_filled += 1;
                }
                None => still.push(s),
            }
        }
        tracker.advance(1)?;
        if !still.is_empty() {
            diffuse(domain, control, &ring, &still, &mask, &mut values, options.diffusion_iterations);
            for &s in &still {
                mask[s] |= MASK_DIFFUSED;
            }
            report.diffused = still.len() as u64;
        }
    } else {
        report.unfilled = uncovered.len() as u64;
    }
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in 0..domain.sample_count() {
        if mask[s] != 0 {
            lo = lo.min(values[s]);
            hi = hi.max(values[s]);
        }
    }
    (report.min_d, report.max_d) = if lo <= hi { (lo, hi) } else { (0.0, 0.0) };
    Ok((values.into_iter().map(|v| v as f32).collect(), mask, report))
}

/// Phase 1: every (control triangle, detail triangle) pair to draw, as `t << 32 | f`, sorted
/// (so each control triangle's list is contiguous and in detail order).
fn pairs_to_draw<'r>(
    ctx: &Context,
    control: &Mesh,
    frames: &[[DVec2; 3]],
    ring: &(impl Fn(u32) -> &'r [u32] + Sync),
    margin: f64,
) -> Vec<u64> {
    let mut pairs: Vec<u64> = ctx
        .detail_triangles
        .par_chunks(4096)
        .enumerate()
        .flat_map_iter(|(chunk, tris)| {
            let mut out = Vec::new();
            let mut cands: Vec<u32> = Vec::new();
            for (k, tri) in tris.iter().enumerate() {
                let f = (chunk * 4096 + k) as u32;
                cands.clear();
                candidates(ctx, control, frames, ring, tri, margin, &mut cands);
                out.extend(cands.iter().map(|&t| ((t as u64) << 32) | f as u64));
            }
            out
        })
        .collect();
    pairs.par_sort_unstable();
    pairs
}

/// Phase 2: each control triangle's detail triangles drawn into the samples it owns, in
/// parallel per triangle, then gathered into one cover per sample. Starts the report with
/// the pair counts.
fn draw_tiles(domain: &dyn Domain, ctx: &Context, pairs: &[u64], t_count: usize) -> (Vec<Cover>, BakeReport) {
    let mut starts = vec![0usize; t_count + 1];
    for &p in pairs {
        starts[(p >> 32) as usize + 1] += 1;
    }
    for t in 0..t_count {
        starts[t + 1] += starts[t];
    }
    let tiles: Vec<Tile> = (0..t_count)
        .into_par_iter()
        .map(|t| {
            let list = &pairs[starts[t]..starts[t + 1]];
            draw(domain, ctx, t, list.iter().map(|&p| p as u32))
        })
        .collect();
    let n = domain.sample_count();
    let mut cover = vec![NO_COVER; n];
    let mut report = BakeReport { pairs: pairs.len() as u64, ..BakeReport::default() };
    for (tile, skipped, distorted) in tiles {
        report.pairs_skipped += skipped;
        report.pairs_distorted += distorted;
        for (s, c) in tile {
            cover[s] = c;
        }
    }
    (cover, report)
}

/// Phase 3: each sample's value and mask from its cover, the mask counts in the report, and
/// the chart samples no detail triangle covered.
fn classify_samples(
    domain: &dyn Domain,
    cover: Vec<Cover>,
    report: &mut BakeReport,
) -> (Vec<f64>, Vec<u8>, Vec<usize>) {
    let n = domain.sample_count();
    let (values, mask): (Vec<f64>, Vec<u8>) = cover
        .par_iter()
        .enumerate()
        .with_min_len(4096)
        .map(|(s, c)| {
            let mut m = domain.class(s);
            if m == 0 {
                return (0.0, 0);
            }
            if c.covered {
                m |= MASK_COVERED;
                if c.fold {
                    m |= MASK_FOLD;
                }
            }
            (if c.covered { c.d } else { 0.0 }, m)
        })
        .unzip();
    let count = |bit: u8| mask.par_iter().filter(|&&m| m & bit != 0).count() as u64;
    report.samples = count(MASK_CHART);
    report.empty = n as u64 - report.samples;
    report.gutter = count(MASK_GUTTER);
    report.covered = count(MASK_COVERED);
    report.fold = count(MASK_FOLD);
    let uncovered: Vec<usize> =
        (0..n).into_par_iter().filter(|&s| mask[s] & (MASK_CHART | MASK_COVERED) == MASK_CHART).collect();
    drop(cover);
    (values, mask, uncovered)
}

/// Phase 4's first fill: for each uncovered sample, the signed distance along its normal line
/// (|d| <= its triangle's reach) to the nearest detail surface crossing, if any.
fn hole_line_hits(
    domain: &dyn Domain,
    ctx: &Context,
    reach: &[f64],
    uncovered: &[usize],
) -> Vec<Option<f64>> {
    // The line segments |d| <= reach, and a tree over the detail triangles near them only.
    let lines: Vec<Option<(DVec3, DVec3, f64)>> = uncovered
        .par_iter()
        .map(|&s| {
            let (t, a, b) = domain.owner(s)?;
            let c = &ctx.corners[t as usize];
            (reach[t as usize] > 0.0).then(|| (c.base(a, b), c.normal(a, b), reach[t as usize]))
        })
        .collect();
    let boxes: Vec<(DVec3, DVec3)> = lines
        .iter()
        .flatten()
        .map(|&(p, n, limit)| {
            let (a, b) = (p - n * limit, p + n * limit);
            (a.min(b), a.max(b))
        })
        .collect();
    let near = BoxBvh::new(&boxes);
    let nearby: Vec<[DVec3; 3]> = ctx
        .detail_triangles
        .par_iter()
        .map_init(Vec::new, |hits, t| {
            let c = t.map(|v| ctx.positions[v as usize]);
            let (lo, hi) = (c[0].min(c[1]).min(c[2]), c[0].max(c[1]).max(c[2]));
            hits.clear();
            near.overlapping_into(lo, hi, hits);
            (!hits.is_empty()).then_some(c)
        })
        .flatten()
        .collect();
    let bvh = TriangleBvh::new(nearby);
    lines
        .par_iter()
        .map(|line| {
            let (p, dir, limit) = (*line)?;
            let hits = bvh.line_hits(p, dir, -limit, limit);
            hits.iter().map(|h| h.t).min_by(|x, y| x.abs().total_cmp(&y.abs()).then(x.total_cmp(y)))
        })
        .collect()
}

/// The control triangles whose samples the detail triangle `tri` may cover: those its vertices
/// map to; for every edge of those that it comes within `margin` of in their frame, the
/// triangles sharing that edge; for every corner it comes within `margin` of, the triangles
/// around that corner.
fn candidates<'r>(
    ctx: &Context,
    control: &Mesh,
    frames: &[[DVec2; 3]],
    ring: &impl Fn(u32) -> &'r [u32],
    tri: &[u32; 3],
    margin: f64,
    out: &mut Vec<u32>,
) {
    for &v in tri {
        out.push(ctx.points[v as usize].triangle);
    }
    out.sort_unstable();
    out.dedup();
    let mapped = out.len();
    for k in 0..mapped {
        let r = out[k] as usize;
        let f = &frames[r];
        // The detail triangle's corners in r's frame.
        let mut q = [DVec2::ZERO; 3];
        let mut ok = true;
        for (c, &v) in tri.iter().enumerate() {
            match express(ctx, v, r) {
                Some((a, b, _)) => q[c] = f[0] * a + f[1] * b + f[2] * (1.0 - a - b),
                None => ok = false,
            }
        }
        // Fast path: every vertex mapped to r and farther than the margin from r's edge lines.
        if ok && tri.iter().all(|&v| ctx.points[v as usize].triangle as usize == r) {
            let far = (0..3).all(|c| {
                tri.iter().all(|&v| {
                    let p = &ctx.points[v as usize];
                    [p.alpha, p.beta, 1.0 - p.alpha - p.beta][c] * ctx.heights[r][c] >= margin
                })
            });
            if far {
                continue;
            }
        }
        let rt = control.triangles()[r];
        for c in 0..3 {
            if !ok || point_triangle_distance(&q, f[c]) < margin {
                out.extend_from_slice(ring(rt[c]));
                continue;
            }
            let (i, j) = ((c + 1) % 3, (c + 2) % 3);
            if q.iter().any(|&p| point_segment_distance(p, f[i], f[j]) < margin)
                || segment_crosses(&q, f[i], f[j])
            {
                let (a, b) = (rt[i], rt[j]);
                out.extend(ring(a).iter().copied().filter(|&t| control.triangles()[t as usize].contains(&b)));
            }
        }
    }
    out.sort_unstable();
    out.dedup();
}

/// Does segment (a, b) meet triangle q (an edge of q crossing it, or it lying inside q)?
fn segment_crosses(q: &[DVec2; 3], a: DVec2, b: DVec2) -> bool {
    if point_triangle_distance(q, a) == 0.0 {
        return true;
    }
    (0..3).any(|i| {
        let (c, d) = (q[i], q[(i + 1) % 3]);
        let s1 = (b - a).perp_dot(c - a);
        let s2 = (b - a).perp_dot(d - a);
        let s3 = (d - c).perp_dot(a - c);
        let s4 = (d - c).perp_dot(b - c);
        (s1 * s2 <= 0.0) && (s3 * s4 <= 0.0)
    })
}

/// Detail vertex v in control triangle t's (extended) normal-volume: its own parameters when
/// it is mapped to t, else eq 6 solved on t without barycentric bounds.
fn express(ctx: &Context, v: u32, t: usize) -> Option<(f64, f64, f64)> {
    let p = &ctx.points[v as usize];
    if p.triangle as usize == t {
        return Some((p.alpha, p.beta, p.d));
    }
    solve_extended(ctx.positions[v as usize], &ctx.corners[t], &ctx.prepared[t], ctx.limit, p.d)
}

/// Draws the listed detail triangles into the samples t owns: the best cover per sample, and
/// the numbers of triangles skipped (a vertex not expressible in t) and too distorted in t.
fn draw(domain: &dyn Domain, ctx: &Context, t: usize, details: impl Iterator<Item = u32>) -> Tile {
    let win = domain.window(t);
    let (wx, wy) = ((win[1] - win[0]) as usize, (win[3] - win[2]) as usize);
    if wx == 0 || wy == 0 {
        return (Vec::new(), 0, 0);
    }
    let f = domain.frame(t);
    // The samples t owns in its window.
    let mut owned: Vec<Option<usize>> = Vec::with_capacity(wx * wy);
    let mut pos: Vec<DVec2> = Vec::with_capacity(wx * wy);
    for y in win[2]..win[3] {
        for x in win[0]..win[1] {
            let (p, s) = domain.sample(t, x, y);
            owned.push(s);
            pos.push(p);
        }
    }
    let mut tile = vec![NO_COVER; wx * wy];
    let mut cache: HashMap<u32, Option<(DVec2, f64)>> = HashMap::new();
    let (mut skipped, mut distorted) = (0, 0);
    for fi in details {
        let tri = ctx.detail_triangles[fi as usize];
        let mut q = [DVec2::ZERO; 3];
        let mut d = [0.0; 3];
        let mut ok = true;
        for c in 0..3 {
            let to_frame = |(a, b, d): (f64, f64, f64)| (f[0] * a + f[1] * b + f[2] * (1.0 - a - b), d);
            let p = &ctx.points[tri[c] as usize];
            // Vertices mapped to t need no solve; the others are solved once per t.
            let e = if p.triangle as usize == t {
                Some(to_frame((p.alpha, p.beta, p.d)))
            } else {
                *cache.entry(tri[c]).or_insert_with(|| express(ctx, tri[c], t).map(to_frame))
            };
            match e {
                Some((p, dv)) => (q[c], d[c]) = (p, dv),
                None => ok = false,
            }
        }
        if !ok {
            skipped += 1;
            continue;
        }
        if !tri.iter().all(|&v| ctx.points[v as usize].triangle as usize == t) {
            let p = tri.map(|v| ctx.positions[v as usize]);
            let size = p[0].distance(p[1]).max(p[1].distance(p[2])).max(p[2].distance(p[0]));
            let drawn = q[0].distance(q[1]).max(q[1].distance(q[2])).max(q[2].distance(q[0]));
            if drawn > MAX_STRETCH * ctx.scales[t] * size + 1.0 {
                distorted += 1;
                continue;
            }
        }
        let area = (q[1] - q[0]).perp_dot(q[2] - q[0]);
        if area == 0.0 || !area.is_finite() {
            continue;
        }
        let lo = q[0].min(q[1]).min(q[2]);
        let hi = q[0].max(q[1]).max(q[2]);
        // Sample (x, y) of the window sits at pos[(y - y0) wx + (x - x0)]; the grid step is 1
        // and its offset that of the first sample.
        let off = pos[0] - DVec2::new(win[0] as f64, win[2] as f64);
        let x0 = ((lo.x - off.x).ceil() as i64).max(win[0]);
        let x1 = ((hi.x - off.x).floor() as i64).min(win[1] - 1);
        let y0 = ((lo.y - off.y).ceil() as i64).max(win[2]);
        let y1 = ((hi.y - off.y).floor() as i64).min(win[3] - 1);
        let o = [edge(q[1], q[2], q[0]), edge(q[2], q[0], q[1]), edge(q[0], q[1], q[2])];
        for y in y0..=y1 {
            for x in x0..=x1 {
                let slot = (y - win[2]) as usize * wx + (x - win[0]) as usize;
                if owned[slot].is_none() {
                    continue;
                }
                let p = pos[slot];
                let e = [edge(q[1], q[2], p), edge(q[2], q[0], p), edge(q[0], q[1], p)];
                if !inside(e, o) {
                    continue;
                }
                // Eq 8-9: p's barycentrics in the drawn triangle weight the vertices' d.
                let w0 = e[0] / o[0];
                let w1 = e[1] / o[1];
                let dv = w0 * d[0] + w1 * d[1] + (1.0 - w0 - w1) * d[2];
                let cell = &mut tile[slot];
                if cell.covered && (dv - cell.d).abs() > ctx.same_d {
                    cell.fold = true;
                }
                if !cell.covered || dv.abs() < cell.d.abs() || (dv.abs() == cell.d.abs() && fi < cell.detail)
                {
                    cell.d = dv;
                    cell.detail = fi;
                }
                cell.covered = true;
            }
        }
    }
    let out =
        owned.iter().zip(tile).filter_map(|(s, c)| s.map(|s| (s, c))).filter(|(_, c)| c.covered).collect();
    (out, skipped, distorted)
}

/// Fills `holes` by harmonic interpolation from their known neighbours: starting values from
/// the control vertices (the mean of the known samples of each vertex's triangles, spread over
/// the vertex graph where there are none), then conjugate gradients on the graph Laplacian.
/// A group of holes touching no known sample keeps its starting values.
fn diffuse<'r>(
    domain: &dyn Domain,
    control: &Mesh,
    ring: &impl Fn(u32) -> &'r [u32],
    holes: &[usize],
    mask: &[u8],
    values: &mut [f64],
    iterations: u32,
) {
    let t_count = control.triangle_count();
    let mut sum = vec![(0.0f64, 0u64); t_count];
    for (s, &m) in mask.iter().enumerate() {
        if m & (MASK_COVERED | MASK_RAY_FILLED) != 0
            && let Some((t, _, _)) = domain.owner(s)
        {
            sum[t as usize].0 += values[s];
            sum[t as usize].1 += 1;
        }
    }
    let nv = control.vertex_count();
    let mut vertex: Vec<Option<f64>> = (0..nv as u32)
        .map(|v| {
            let (s, c) =
                ring(v).iter().fold((0.0, 0), |(s, c), &t| (s + sum[t as usize].0, c + sum[t as usize].1));
            (c > 0).then(|| s / c as f64)
        })
        .collect();
    // Spread to vertices with no data, ring by ring (deterministic: a pass reads the previous).
    loop {
        let next: Vec<Option<f64>> = (0..nv as u32)
            .map(|v| {
                vertex[v as usize].or_else(|| {
                    let mut acc = (0.0, 0);
                    for &t in ring(v) {
                        for &u in &control.triangles()[t as usize] {
                            if let Some(x) = vertex[u as usize] {
                                acc = (acc.0 + x, acc.1 + 1);
                            }
                        }
                    }
                    (acc.1 > 0).then(|| acc.0 / acc.1 as f64)
                })
            })
            .collect();
        let changed = next.iter().zip(&vertex).any(|(a, b)| a.is_some() != b.is_some());
        vertex = next;
        if !changed {
            break;
        }
    }
    let vertex: Vec<f64> = vertex.into_iter().map(|v| v.unwrap_or(0.0)).collect();
    for &s in holes {
        if let Some((t, a, b)) = domain.owner(s) {
            let tri = control.triangles()[t as usize];
            values[s] = a * vertex[tri[0] as usize]
                + b * vertex[tri[1] as usize]
                + (1.0 - a - b) * vertex[tri[2] as usize];
        }
    }
    // The graph Laplacian over the holes, known neighbours on the right side, solved by
    // conjugate gradients (sequential sums: the same result whatever the thread count).
    let mut index = HashMap::with_capacity(holes.len());
    for (i, &s) in holes.iter().enumerate() {
        index.insert(s, i);
    }
    let graph = domain.neighbours(holes);
    let mut start = vec![0usize; holes.len() + 1];
    let mut unknown = Vec::new();
    let mut degree = vec![0.0f64; holes.len()];
    let mut rhs = vec![0.0f64; holes.len()];
    for (i, nb) in graph.iter().enumerate() {
        degree[i] = nb.len() as f64;
        for &n in nb {
            match index.get(&n) {
                Some(&j) => unknown.push(j),
                None => rhs[i] += values[n],
            }
        }
        start[i + 1] = unknown.len();
    }
    let apply = |x: &[f64], out: &mut [f64]| {
        for i in 0..x.len() {
            out[i] = degree[i] * x[i] - unknown[start[i]..start[i + 1]].iter().map(|&j| x[j]).sum::<f64>();
        }
    };
    let mut x: Vec<f64> = holes.iter().map(|&s| values[s]).collect();
    conjugate_gradients(apply, None, &rhs, &mut x, 1e-12, iterations as usize);
    for (&s, v) in holes.iter().zip(x) {
        values[s] = v;
    }
}

/// Per control triangle, how far the hole-filling line searches: twice the largest |d| of
/// the detail vertices mapped to the triangles around it (its corners' rings), so a line
/// finds the surface this part of the control carries, not another part of the scan seen
/// across a hole; `max_abs_d` overrides it. 0 (no mapped vertex near): diffusion only.
fn hole_line_reach<'r>(
    param: &Param,
    control: &Mesh,
    ring: &impl Fn(u32) -> &'r [u32],
    max_abs_d: Option<f64>,
) -> Vec<f64> {
    let t_count = control.triangle_count();
    if let Some(limit) = max_abs_d {
        return vec![limit; t_count];
    }
    let mut own = vec![0.0f64; t_count];
    for p in param.points() {
        if p.status == crate::param::PointStatus::Mapped {
            own[p.triangle as usize] = own[p.triangle as usize].max(p.d.abs());
        }
    }
    let slack = 1e-9 * control.bbox_diagonal();
    (0..t_count)
        .map(|t| {
            let around = control.triangles()[t]
                .iter()
                .flat_map(|&v| ring(v))
                .fold(0.0f64, |m, &u| m.max(own[u as usize]));
            if around > 0.0 { (2.0 * around + slack).min(param.max_abs_d()) } else { 0.0 }
        })
        .collect()
}

fn check_inputs(param: &Param, control: &Mesh, detail: &Mesh) -> Result<()> {
    if param.control().triangles() != control.triangles()
        || param.control().positions() != control.positions()
    {
        return Err(Error::InvalidArgument(
            "the control mesh is not the one the parameterisation was built on (positions or triangles differ)"
                .into(),
        ));
    }
    if param.points().len() != detail.vertex_count() {
        return Err(Error::InvalidArgument(format!(
            "the parameterisation has {} points but the detail mesh has {} vertices",
            param.points().len(),
            detail.vertex_count()
        )));
    }
    Ok(())
}

/// Largest image side accepted.
pub const MAX_IMAGE_SIDE: u32 = 32768;

/// Bakes the parameterisation's d into a width x height image over `atlas`.
#[allow(clippy::too_many_arguments)] // the C signature's arguments
pub fn bake_image(
    param: &Param,
    control: &Mesh,
    detail: &Mesh,
    atlas: &super::Atlas,
    width: u32,
    height: u32,
    options: &BakeOptions,
    progress: Option<&dyn Progress>,
) -> Result<BakedImage> {
    check_inputs(param, control, detail)?;
    options.validate()?;
    if atlas.triangle_count() != control.triangle_count() {
        return Err(Error::InvalidAtlas(format!(
            "the atlas has {} triangles, the control mesh {}",
            atlas.triangle_count(),
            control.triangle_count()
        )));
    }
    if !(1..=MAX_IMAGE_SIDE).contains(&width) || !(1..=MAX_IMAGE_SIDE).contains(&height) {
        return Err(Error::InvalidArgument(format!(
            "image size {width} x {height} is out of range 1..={MAX_IMAGE_SIDE}"
        )));
    }
    // The texel buffers (owner, class, cover, values, mask and the f32 copies) take about
    // 48 bytes per texel at their peak.
    let texels = width as usize * height as usize;
    crate::error::ensure_allocatable(texels.saturating_mul(48), &format!("a {width} x {height} bake"))?;
    let tracker = Tracker::new(progress, 4);
    let domain = TexelDomain::new(atlas, width, height, options.gutter_texels);
    let (values, mask, report) = bake_domain(&domain, param, control, detail, options, &tracker)?;
    tracker.finish()?;
    Ok(BakedImage { width, height, values, mask, report })
}

/// Bakes the parameterisation's d at the lattice points of every control triangle's level-k
/// subdivision (per-face arrays, no UVs needed).
pub fn bake_faces(
    param: &Param,
    control: &Mesh,
    detail: &Mesh,
    level: u32,
    options: &BakeOptions,
    progress: Option<&dyn Progress>,
) -> Result<BakedFaces> {
    check_inputs(param, control, detail)?;
    options.validate()?;
    let tracker = Tracker::new(progress, 4);
    let domain = LatticeDomain::new(control, level)?;
    let (values, mask, report) = bake_domain(&domain, param, control, detail, options, &tracker)?;
    tracker.finish()?;
    // Scatter the per-vertex values to per-face arrays: shared samples are one value.
    let faces = domain.sub.face_vertices.iter().map(|&v| values[v as usize]).collect();
    let face_mask = domain.sub.face_vertices.iter().map(|&v| mask[v as usize]).collect();
    Ok(BakedFaces { level, values: faces, mask: face_mask, report })
}
