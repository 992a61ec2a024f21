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

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::numeric::edge_key;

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

/// Where a subdivision vertex lies: its owner control triangle and its weights there. The
/// weights are multiples of 1/N with N <= 64, exact in f32 (kept small: rebuilds read one per
/// vertex).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub triangle: u32,
    alpha: f32,
    beta: f32,
}

impl Sample {
    /// The weight of the owner's corner 0.
    pub fn alpha(&self) -> f64 {
        self.alpha as f64
    }
    /// The weight of the owner's corner 1.
    pub fn beta(&self) -> f64 {
        self.beta as f64
    }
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

        // Unique edges (smaller, larger vertex), each with its smallest triangle (its owner).
        let mut edges: Vec<(u32, u32, u32)> = tris
            .iter()
            .enumerate()
            .flat_map(|(t, tri)| (0..3).map(move |e| (tri[e], tri[(e + 1) % 3], t as u32)))
            .map(|(a, b, t)| (a.min(b), a.max(b), t))
            .collect();
        edges.par_sort_unstable();
        edges.dedup_by(|x, y| x.0 == y.0 && x.1 == y.1);
        let edge_of = |a: u32, b: u32| -> usize {
            let key = edge_key(a, b);
            edges.binary_search_by(|e| (e.0, e.1).cmp(&key)).expect("every triangle edge is listed")
        };
        let face_edges: Vec<[usize; 3]> = tris
            .par_iter()
            .map(|t| [edge_of(t[0], t[1]), edge_of(t[1], t[2]), edge_of(t[2], t[0])])
            .collect();

        let total = v_count + edges.len() * inner_edge + t_count * inner_face;
        if total > u32::MAX as usize || t_count * n * n > u32::MAX as usize {
            return Err(Error::TooLarge { what: "subdivided vertex", count: total });
        }
        let edge_base = v_count;
        let face_base = v_count + edges.len() * inner_edge;
        let inv = 1.0 / n as f64;

        // Every face's lattice points: corners, edge points (stored from the edge's smaller
        // vertex), then its inner points in lattice order.
        let mut face_vertices = vec![0u32; t_count * per_face];
        face_vertices.par_chunks_mut(per_face).enumerate().for_each(|(t, slots)| {
            let tri = tris[t];
            let fe = face_edges[t];
            let edge_point = |e: usize, from: u32, to: u32, s: usize| -> usize {
                let step = if from < to { s } else { n - s };
                edge_base + fe[e] * inner_edge + step - 1
            };
            let mut inner = face_base + t * inner_face;
            for j in 0..=n {
                for i in 0..=n - j {
                    // Corner weights (k, i, j) / N on (c0, c1, c2).
                    let id = match (n - i - j, i, j) {
                        (_, 0, 0) => tri[0] as usize,
                        (0, _, 0) => tri[1] as usize,
                        (0, 0, _) => tri[2] as usize,
                        (_, _, 0) => edge_point(0, tri[0], tri[1], i),
                        (0, _, _) => edge_point(1, tri[1], tri[2], j),
                        (k, 0, _) => edge_point(2, tri[2], tri[0], k),
                        _ => {
                            inner += 1;
                            inner - 1
                        }
                    };
                    slots[lattice_index(n, i, j)] = id as u32;
                }
            }
        });

        // Owners: a control vertex's smallest triangle, an edge's, a face's own.
        let mut samples = vec![Sample { triangle: u32::MAX, alpha: 0.0, beta: 0.0 }; total];
        for (t, tri) in tris.iter().enumerate().rev() {
            for (c, &v) in tri.iter().enumerate() {
                let w = [(c == 0) as u32 as f64, (c == 1) as u32 as f64];
                samples[v as usize] = Sample { triangle: t as u32, alpha: w[0] as f32, beta: w[1] as f32 };
            }
        }
        let (_, rest) = samples.split_at_mut(edge_base);
        let (edge_samples, face_samples) = rest.split_at_mut(face_base - edge_base);
        if inner_edge > 0 {
            edge_samples.par_chunks_mut(inner_edge).zip(edges.par_iter()).for_each(|(out, &(a, b, t))| {
                let tri = tris[t as usize];
                let l = (0..3).find(|&l| {
                    (tri[l] == a || tri[l] == b) && (tri[(l + 1) % 3] == a || tri[(l + 1) % 3] == b)
                });
                let l = l.expect("the owner holds its edge");
                for (step, sample) in out.iter_mut().enumerate() {
                    let s = step + 1;
                    // s steps from a (the smaller vertex); weight on the corner it leaves.
                    let toward = if tri[l] == a { s } else { n - s };
                    let mut w = [0usize; 3];
                    w[(l + 1) % 3] = toward;
                    w[l] = n - toward;
                    *sample = Sample {
                        triangle: t,
                        alpha: (w[0] as f64 * inv) as f32,
                        beta: (w[1] as f64 * inv) as f32,
                    };
                }
            });
        }
        if inner_face > 0 {
            face_samples.par_chunks_mut(inner_face).enumerate().for_each(|(t, out)| {
                let mut next = out.iter_mut();
                for j in 1..n {
                    for i in 1..n - j {
                        let k = n - i - j;
                        *next.next().expect("inner point count") = Sample {
                            triangle: t as u32,
                            alpha: (k as f64 * inv) as f32,
                            beta: (i as f64 * inv) as f32,
                        };
                    }
                }
            });
        }

        let mut triangles = vec![[0u32; 3]; t_count * n * n];
        triangles.par_chunks_mut(n * n).enumerate().for_each(|(t, out)| {
            let slots = &face_vertices[t * per_face..(t + 1) * per_face];
            let at = |i: usize, j: usize| slots[lattice_index(n, i, j)];
            let mut next = out.iter_mut();
            for j in 0..n {
                for i in 0..n - j {
                    *next.next().expect("n^2 triangles") = [at(i, j), at(i + 1, j), at(i, j + 1)];
                    if i + j + 1 < n {
                        *next.next().expect("n^2 triangles") = [at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)];
                    }
                }
            }
        });
        Ok(Subdivision { level, samples, triangles, face_vertices })
    }

    pub fn vertex_count(&self) -> usize {
        self.samples.len()
    }
}
