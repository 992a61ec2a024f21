//! The local shape parameterisation of a triangle mesh (paper section 2.2, Figure 3b).
//!
//! Every triangle f = (a, b, c) gets a *face frame*: the triangle (o0, o1, o2) whose corner k is
//! the vertex opposite edge k of f in the triangle across that edge (edge 0 = (b, c), edge 1 =
//! (c, a), edge 2 = (a, b)). A point q is expressed in a frame with corners p0, p1, p2 as
//!
//! ```text
//! q = p0 + alpha (p1 - p0) + beta (p2 - p0) + h s n,   n = e1 x e2 / |e1 x e2|,  s = sqrt(|e1 x e2|)
//! ```
//!
//! (e1 = p1 - p0, e2 = p2 - p0): (alpha, beta) are the in-plane affine coordinates of q's
//! projection and h its height over the frame plane in units of s, the square root of twice the
//! frame's area. All three are invariant to rigid motion and uniform scale (not to a stretch:
//! the projection is orthogonal), so they describe the local shape and nothing else.
//!
//! For each vertex i and each triangle f incident to it, the *default coordinates*
//! (alpha0, beta0, h0) are those of i in f's frame on the template (its rest shape); the
//! internal energy (eq 2) is the mean squared distance of each vertex from the positions its
//! frames reconstruct from those coordinates.
//!
//! Boundaries, non-manifold edges and low valence: a frame corner falls back to the triangle's
//! own vertex k when edge k has no single neighbour (boundary or non-manifold edge), or when the
//! opposite vertex belongs to f or repeats an earlier corner (a valence-3 vertex makes two of
//! its faces' opposite vertices coincide). A vertex that is itself a corner of the frame gets
//! no term from it (its reconstruction would be itself whatever the shape). A frame that is
//! degenerate on the template (its area below 1e-6 of its longest edge squared, e.g. collinear
//! opposite vertices) gives no terms at all. `N_i` in eq 2 is the number of terms vertex i has,
//! so every constrained vertex carries the same total weight.

use glam::DVec3;

use crate::mesh::Mesh;

/// Relative area below which a frame on the template is treated as degenerate.
const DEGENERATE_FRAME: f64 = 1e-6;

/// One term of eq 2: vertex `vertex` in the frame of triangle `face`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameTerm {
    pub vertex: u32,
    pub face: u32,
    pub alpha: f64,
    pub beta: f64,
    pub h: f64,
}

/// The template's local shape parameterisation: frames and default coordinates.
#[derive(Clone, Debug)]
pub struct ShapeParam {
    /// Frame corners per triangle.
    frames: Vec<[u32; 3]>,
    /// Terms grouped by vertex: those of vertex i are `terms[start[i]..start[i + 1]]`.
    terms: Vec<FrameTerm>,
    start: Vec<u32>,
    /// Frame corners that fell back to the triangle's own vertex.
    pub fallback_corners: usize,
    /// Frames degenerate on the template (no terms).
    pub degenerate_frames: usize,
}

/// Frame geometry at some positions.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Frame {
    pub p0: DVec3,
    pub e1: DVec3,
    pub e2: DVec3,
    /// s n = (e1 x e2) / sqrt(|e1 x e2|); zero for a collapsed frame.
    pub offset_dir: DVec3,
}

impl Frame {
    pub fn new(p0: DVec3, p1: DVec3, p2: DVec3) -> Frame {
        let (e1, e2) = (p1 - p0, p2 - p0);
        let c = e1.cross(e2);
        let len = c.length();
        let offset_dir = if len > 0.0 { c / len.sqrt() } else { DVec3::ZERO };
        Frame { p0, e1, e2, offset_dir }
    }

    /// The point with coordinates (alpha, beta, h).
    pub fn point(&self, alpha: f64, beta: f64, h: f64) -> DVec3 {
        self.p0 + alpha * self.e1 + beta * self.e2 + h * self.offset_dir
    }

    /// The coordinates (alpha, beta, h) of `q`; zeros for a collapsed frame.
    pub fn coordinates(&self, q: DVec3) -> (f64, f64, f64) {
        let r = q - self.p0;
        let (a11, a12, a22) = (self.e1.dot(self.e1), self.e1.dot(self.e2), self.e2.dot(self.e2));
        let det = a11 * a22 - a12 * a12;
        let s2 = self.offset_dir.length_squared(); // = |e1 x e2| = s^2
        if det.is_nan() || det <= 0.0 || s2 == 0.0 {
            return (0.0, 0.0, 0.0);
        }
        let (b1, b2) = (r.dot(self.e1), r.dot(self.e2));
        let alpha = (b1 * a22 - b2 * a12) / det;
        let beta = (b2 * a11 - b1 * a12) / det;
        // r . (s n) = s * (r . n); dividing by s^2 gives (r . n) / s.
        let h = r.dot(self.offset_dir) / s2;
        (alpha, beta, h)
    }
}

impl ShapeParam {
    /// Builds the frames and default coordinates of `mesh` (its current positions are the rest
    /// shape).
    pub fn new(mesh: &Mesh) -> ShapeParam {
        let tris = mesh.triangles();
        let n = mesh.vertex_count();
        let neighbours = edge_neighbours(tris);
        let mut fallback_corners = 0;
        let frames: Vec<[u32; 3]> = tris
            .iter()
            .enumerate()
            .map(|(f, tri)| {
                let mut corners = [u32::MAX; 3];
                for k in 0..3 {
                    let opposite = match neighbours[f][k] {
                        Some(g) => {
                            let (u, v) = (tri[(k + 1) % 3], tri[(k + 2) % 3]);
                            tris[g as usize].iter().copied().find(|&w| w != u && w != v)
                        }
                        None => None,
                    };
                    corners[k] = match opposite {
                        Some(o) if !tri.contains(&o) && !corners[..k].contains(&o) => o,
                        _ => {
                            fallback_corners += 1;
                            tri[k]
                        }
                    };
                }
                corners
            })
            .collect();

        let positions: Vec<DVec3> = mesh.positions().iter().map(|p| p.as_dvec3()).collect();
        let mut degenerate_frames = 0;
        let mut per_vertex: Vec<Vec<FrameTerm>> = vec![Vec::new(); n];
        for (f, (tri, corners)) in tris.iter().zip(&frames).enumerate() {
            let [p0, p1, p2] = corners.map(|c| positions[c as usize]);
            let (e1, e2) = (p1 - p0, p2 - p0);
            let longest = e1.length_squared().max(e2.length_squared()).max((p2 - p1).length_squared());
            let doubled_area = e1.cross(e2).length();
            if doubled_area.is_nan() || doubled_area <= DEGENERATE_FRAME * longest {
                degenerate_frames += 1;
                continue;
            }
            let frame = Frame::new(p0, p1, p2);
            for &v in tri {
                if corners.contains(&v) {
                    continue;
                }
                let (alpha, beta, h) = frame.coordinates(positions[v as usize]);
                per_vertex[v as usize].push(FrameTerm { vertex: v, face: f as u32, alpha, beta, h });
            }
        }
        let mut start = Vec::with_capacity(n + 1);
        let mut terms = Vec::new();
        start.push(0);
        for list in per_vertex {
            terms.extend(list);
            start.push(terms.len() as u32);
        }
        ShapeParam { frames, terms, start, fallback_corners, degenerate_frames }
    }

    pub fn vertex_count(&self) -> usize {
        self.start.len() - 1
    }

    /// Frame corners of triangle `f`.
    pub fn frame_corners(&self, f: usize) -> [u32; 3] {
        self.frames[f]
    }

    /// Every term, grouped by vertex.
    pub fn terms(&self) -> &[FrameTerm] {
        &self.terms
    }

    /// The terms of vertex `i` (N_i = their count).
    pub fn vertex_terms(&self, i: usize) -> &[FrameTerm] {
        &self.terms[self.start[i] as usize..self.start[i + 1] as usize]
    }

    /// Frame of triangle `f` at `positions`.
    pub(crate) fn frame(&self, f: usize, positions: &[DVec3]) -> Frame {
        let [a, b, c] = self.frames[f].map(|v| positions[v as usize]);
        Frame::new(a, b, c)
    }

    /// Where term `t`'s frame puts its vertex at `positions`.
    pub(crate) fn reconstruct(&self, t: &FrameTerm, positions: &[DVec3]) -> DVec3 {
        self.frame(t.face as usize, positions).point(t.alpha, t.beta, t.h)
    }

    /// The internal energy S (eq 2) at `positions`.
    pub fn energy(&self, positions: &[DVec3]) -> f64 {
        (0..self.vertex_count())
            .map(|i| {
                let terms = self.vertex_terms(i);
                let sum: f64 = terms
                    .iter()
                    .map(|t| (positions[i] - self.reconstruct(t, positions)).length_squared())
                    .sum();
                if terms.is_empty() { 0.0 } else { sum / terms.len() as f64 }
            })
            .sum()
    }

    /// How far the coordinates at `positions` have moved from the defaults.
    pub fn drift(&self, positions: &[DVec3]) -> Drift {
        let (mut sa, mut sb, mut sh, mut max) = (0.0, 0.0, 0.0, 0.0f64);
        let mut norms = Vec::with_capacity(self.terms.len());
        for t in &self.terms {
            let frame = self.frame(t.face as usize, positions);
            let (a, b, h) = frame.coordinates(positions[t.vertex as usize]);
            let (da, db, dh) = (a - t.alpha, b - t.beta, h - t.h);
            sa += da * da;
            sb += db * db;
            sh += dh * dh;
            let norm = (da * da + db * db + dh * dh).sqrt();
            max = max.max(norm);
            norms.push(norm);
        }
        let median = if norms.is_empty() {
            0.0
        } else {
            let mid = norms.len() / 2;
            *norms.select_nth_unstable_by(mid, f64::total_cmp).1
        };
        let n = self.terms.len().max(1) as f64;
        Drift {
            rms: ((sa + sb + sh) / n).sqrt(),
            alpha_rms: (sa / n).sqrt(),
            beta_rms: (sb / n).sqrt(),
            h_rms: (sh / n).sqrt(),
            median,
            max,
        }
    }
}

/// Parameterisation drift: RMS change of (alpha, beta, h) from their defaults over all terms.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Drift {
    /// sqrt(mean(d_alpha^2 + d_beta^2 + d_h^2)).
    pub rms: f64,
    pub alpha_rms: f64,
    pub beta_rms: f64,
    pub h_rms: f64,
    /// The median and the largest |(d_alpha, d_beta, d_h)| of one term (a few near-degenerate
    /// frames, whose affine coordinates are ill-conditioned, can dominate the RMS).
    pub median: f64,
    pub max: f64,
}

/// For each triangle and each of its edges k (opposite corner k), the single other triangle on
/// that edge, or None on a boundary or non-manifold edge.
fn edge_neighbours(tris: &[[u32; 3]]) -> Vec<[Option<u32>; 3]> {
    // (min, max, triangle, k), sorted: the triangles sharing an edge are adjacent.
    let mut edges: Vec<(u32, u32, u32, u8)> = Vec::with_capacity(tris.len() * 3);
    for (f, tri) in tris.iter().enumerate() {
        for k in 0..3 {
            let (u, v) = (tri[(k + 1) % 3], tri[(k + 2) % 3]);
            edges.push((u.min(v), u.max(v), f as u32, k as u8));
        }
    }
    edges.sort_unstable();
    let mut out = vec![[None; 3]; tris.len()];
    let mut i = 0;
    while i < edges.len() {
        let mut j = i + 1;
        while j < edges.len() && edges[j].0 == edges[i].0 && edges[j].1 == edges[i].1 {
            j += 1;
        }
        if j - i == 2 {
            let (a, b) = (edges[i], edges[i + 1]);
            out[a.2 as usize][a.3 as usize] = Some(b.2);
            out[b.2 as usize][b.3 as usize] = Some(a.2);
        }
        i = j;
    }
    out
}
