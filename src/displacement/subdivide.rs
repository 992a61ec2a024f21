//! Uniform 1-to-4 (quaternary) subdivision of a control mesh to level k, as a lattice.
//!
//! k rounds of midpoint subdivision of a flat triangle give the regular lattice of step
//! 1/N, N = 2^k, so the level-k mesh is built directly: every control triangle (c0, c1, c2)
//! holds the lattice points (i, j), i, j >= 0, i + j <= N, with barycentric weights
//! ((N - i - j)/N, i/N, j/N) on (c0, c1, c2) (alpha = the first, beta = the second, as in the
//! parameterisation). Points on a control edge or corner are one shared vertex, so the result
//! is watertight wherever the control mesh is.
//!
//! Vertex order: the control vertices; then, per control edge in order of (smaller, larger)
//! vertex index, its N - 1 inner points from the smaller vertex's end; then, per control
//! triangle, its inner points in lattice order. Every vertex has an owner: the smallest
//! control triangle containing it, whose (alpha, beta) it carries.
//!
//! Per-face sample arrays use the lattice order within each triangle: row j = 0..N, then
//! i = 0..N-j, at index `lattice_index(n, i, j)`.

use crate::error::{Error, Result};
use crate::mesh::Mesh;

/// Largest supported level (N = 64, 4096 triangles per control triangle).
pub const MAX_LEVEL: u32 = 6;

/// The lattice samples per control triangle at level k: (N + 1)(N + 2) / 2.
pub fn samples_per_face(level: u32) -> usize {
    let n = 1usize << level;
    (n + 1) * (n + 2) / 2
}

/// Index of lattice point (i, j) among a triangle's samples, N = 2^level.
#[inline]
pub fn lattice_index(n: usize, i: usize, j: usize) -> usize {
    j * (n + 1) - j * j.saturating_sub(1) / 2 + i
}

/// Where a subdivision vertex lies: its owner control triangle and its weights there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub triangle: u32,
    pub alpha: f64,
    pub beta: f64,
}

/// A control mesh's level-k subdivision: the topology, every vertex's owner sample, and per
/// control triangle the vertex of each of its lattice points.
#[derive(Clone, Debug)]
pub struct Subdivision {
    pub level: u32,
    pub samples: Vec<Sample>,
    pub triangles: Vec<[u32; 3]>,
    /// `face_vertices[t * samples_per_face + lattice_index]` = the vertex of that point.
    pub face_vertices: Vec<u32>,
}

pub(crate) fn check_level(level: u32) -> Result<()> {
    if level > MAX_LEVEL {
        return Err(Error::InvalidArgument(format!(
            "subdivision level {level} is out of range 0..={MAX_LEVEL}"
        )));
    }
    Ok(())
}

impl Subdivision {
    pub fn new(control: &Mesh, level: u32) -> Result<Subdivision> {
        check_level(level)?;
        let n = 1usize << level;
        let per_face = samples_per_face(level);
        let tris = control.triangles();
        let (v_count, t_count) = (control.vertex_count(), tris.len());
        let inner_edge = n - 1;
        let inner_face = per_face - 3 - 3 * inner_edge;

        // Unique edges, sorted by (smaller, larger) vertex.
        let mut corner_edges: Vec<(u32, u32)> = Vec::with_capacity(3 * t_count);
        for tri in tris {
            for e in 0..3 {
                let (a, b) = (tri[e], tri[(e + 1) % 3]);
                corner_edges.push((a.min(b), a.max(b)));
            }
        }
        corner_edges.sort_unstable();
        corner_edges.dedup();
        let edge_of = |a: u32, b: u32| -> usize {
            corner_edges.binary_search(&(a.min(b), a.max(b))).expect("every triangle edge is listed")
        };

        let total = v_count + corner_edges.len() * inner_edge + t_count * inner_face;
        if total > u32::MAX as usize || t_count * n * n > u32::MAX as usize {
            return Err(Error::TooLarge { what: "subdivided vertex", count: total });
        }
        let edge_base = v_count;
        let face_base = v_count + corner_edges.len() * inner_edge;

        // Unreferenced control vertices keep no owner (u32::MAX) and are left in place.
        let mut samples = vec![Sample { triangle: u32::MAX, alpha: 0.0, beta: 0.0 }; total];
        let mut face_vertices = vec![0u32; t_count * per_face];
        let inv = 1.0 / n as f64;
        // The point `s` steps from `from` towards `to` on their edge (stored from the smaller end).
        let edge_point = |from: u32, to: u32, s: usize| -> usize {
            let step = if from < to { s } else { n - s };
            edge_base + edge_of(from, to) * inner_edge + step - 1
        };
        for (t, tri) in tris.iter().enumerate() {
            let slots = &mut face_vertices[t * per_face..(t + 1) * per_face];
            let mut inner = face_base + t * inner_face;
            for j in 0..=n {
                for i in 0..=n - j {
                    let k = n - i - j;
                    // Corner weights (k, i, j) / N on (c0, c1, c2).
                    let id = match (k, i, j) {
                        (_, 0, 0) => tri[0] as usize,
                        (0, _, 0) => tri[1] as usize,
                        (0, 0, _) => tri[2] as usize,
                        (_, _, 0) => edge_point(tri[0], tri[1], i),
                        (0, _, _) => edge_point(tri[1], tri[2], j),
                        (_, 0, _) => edge_point(tri[2], tri[0], k),
                        _ => {
                            inner += 1;
                            inner - 1
                        }
                    };
                    slots[lattice_index(n, i, j)] = id as u32;
                    // Triangles come in order, so the first to reach a point is its owner.
                    if samples[id].triangle == u32::MAX {
                        samples[id] =
                            Sample { triangle: t as u32, alpha: k as f64 * inv, beta: i as f64 * inv };
                    }
                }
            }
        }

        let mut triangles = Vec::with_capacity(t_count * n * n);
        for t in 0..t_count {
            let slots = &face_vertices[t * per_face..(t + 1) * per_face];
            let at = |i: usize, j: usize| slots[lattice_index(n, i, j)];
            for j in 0..n {
                for i in 0..n - j {
                    triangles.push([at(i, j), at(i + 1, j), at(i, j + 1)]);
                    if i + j + 1 < n {
                        triangles.push([at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)]);
                    }
                }
            }
        }
        Ok(Subdivision { level, samples, triangles, face_vertices })
    }

    pub fn vertex_count(&self) -> usize {
        self.samples.len()
    }
}
