//! Vertex updates for the fitting energy E = P + S (eq 1), for a fixed assignment.
//!
//! For a fixed assignment the data term is sum_i w_i |x_i - y_i|^2 (y_i the assignment-weighted
//! mean of vertex i's data points, w_i its total weight, see `matching`), plus landmark springs.
//! Two ways to move the vertices:
//!
//! - [`gradient_step`]: the paper's eq 4, dx_i/dt = w_i (y_i - x_i) - sum_f (x_i - x(a0, b0,
//!   h0)) / N_i, integrated by explicit steps whose length is `step` over the vertex's total
//!   spring stiffness (so `step` = 1 moves each vertex to the weighted mean of its targets).
//! - [`LinearSolver`]: with the frames' offset directions (s n) frozen at the current shape,
//!   every reconstruction x(a0, b0, h0) is linear in the positions, S is quadratic, and the
//!   minimiser of P + S is one sparse symmetric positive definite solve (conjugate gradients with
//!   a Jacobi preconditioner, three right-hand sides). It minimises the same energy as eq 4 but
//!   couples a vertex to every frame it is a corner of, so global modes (bending, stretch)
//!   relax in a few steps instead of thousands. A small proximal term mu |x - x_k|^2 keeps the
//!   system definite where nothing else pins translation.
//!
//! Fixed vertices keep their positions in both.

use glam::DVec3;

use super::frames::ShapeParam;
use crate::numeric::{Csr, conjugate_gradients};

/// Per-vertex springs other than the shape term: `weight * |x_i - target|^2`, summed into one
/// (weight, weighted target sum) per vertex.
#[derive(Clone, Debug)]
pub(crate) struct Springs {
    pub weight: Vec<f64>,
    /// sum of weight * target over the vertex's springs.
    pub weighted_target: Vec<DVec3>,
}

impl Springs {
    pub fn new(n: usize) -> Springs {
        Springs { weight: vec![0.0; n], weighted_target: vec![DVec3::ZERO; n] }
    }

    pub fn add(&mut self, i: usize, weight: f64, target: DVec3) {
        self.weight[i] += weight;
        self.weighted_target[i] += weight * target;
    }
}

/// One explicit step of eq 4 from `x` (Jacobi style: every vertex from the same old positions).
pub(crate) fn gradient_step(
    param: &ShapeParam,
    shape_weight: f64,
    springs: &Springs,
    fixed: &[bool],
    step: f64,
    x: &[DVec3],
) -> Vec<DVec3> {
    (0..x.len())
        .map(|i| {
            if fixed[i] {
                return x[i];
            }
            let terms = param.vertex_terms(i);
            let mut force = springs.weighted_target[i] - springs.weight[i] * x[i];
            let mut stiffness = springs.weight[i];
            if !terms.is_empty() {
                let mean: DVec3 =
                    terms.iter().map(|t| x[i] - param.reconstruct(t, x)).sum::<DVec3>() / terms.len() as f64;
                force -= shape_weight * mean;
                stiffness += shape_weight;
            }
            if stiffness > 0.0 { x[i] + (step / stiffness) * force } else { x[i] }
        })
        .collect()
}

/// The scalars of one linear solve: the shape weight, the proximal weight mu and the relative
/// CG residual to stop at.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SolveWeights {
    pub shape_weight: f64,
    pub proximal: f64,
    pub tolerance: f64,
}

/// The shape term's normal matrix, assembled once per template (its pattern and values depend
/// on the default coordinates only).
pub(crate) struct LinearSolver {
    n: usize,
    /// M = sum_t a_t a_t^T / N_i (full symmetric storage).
    matrix: Csr,
    diag: Vec<f64>,
    /// Per term: the four vertices of a_t (the vertex, then the frame corners) and a_t / N_i.
    term_vertices: Vec<[u32; 4]>,
    term_coeffs: Vec<[f64; 4]>,
}

/// Conjugate-gradient iteration cap (the relative-residual tolerance is the caller's: fitting
/// iterates the solve anyway and needs little, relaxation wants the exact minimiser).
const CG_MAX_ITERATIONS: usize = 1000;

impl LinearSolver {
    pub fn new(param: &ShapeParam) -> LinearSolver {
        let n = param.vertex_count();
        let mut triplets: Vec<(u32, u32, f64)> = Vec::with_capacity(param.terms().len() * 16);
        let mut term_vertices = Vec::with_capacity(param.terms().len());
        let mut term_coeffs = Vec::with_capacity(param.terms().len());
        for i in 0..n {
            let terms = param.vertex_terms(i);
            if terms.is_empty() {
                continue;
            }
            let weight = 1.0 / terms.len() as f64;
            for t in terms {
                let c = param.frame_corners(t.face as usize);
                let verts = [t.vertex, c[0], c[1], c[2]];
                let coeffs = [1.0, -(1.0 - t.alpha - t.beta), -t.alpha, -t.beta];
                for (r, cr) in verts.iter().zip(&coeffs) {
                    for (col, cc) in verts.iter().zip(&coeffs) {
                        triplets.push((*r, *col, weight * cr * cc));
                    }
                }
                term_vertices.push(verts);
                term_coeffs.push(coeffs.map(|c| c * weight));
            }
        }
        // Sorted here, unstably, as the fit's figures were measured: the annealed fit amplifies
        // a change in the order duplicates are summed into centimetres on a body.
        triplets.sort_unstable_by_key(|&(r, c, _)| (r, c));
        let matrix = Csr::from_triplets(n, triplets);
        let diag = matrix.diagonal();
        LinearSolver { n, matrix, diag, term_vertices, term_coeffs }
    }

    /// The mean diagonal of M (to scale the proximal weight).
    pub fn mean_diagonal(&self) -> f64 {
        self.diag.iter().sum::<f64>() / self.n.max(1) as f64
    }

    /// Minimises shape_weight * S(x) (offsets frozen at `x`) + springs + mu |x - x_k|^2 from
    /// `x`; returns the new positions and the CG iterations used.
    pub fn solve(
        &self,
        param: &ShapeParam,
        springs: &Springs,
        fixed: &[bool],
        x: &[DVec3],
        weights: &SolveWeights,
    ) -> (Vec<DVec3>, usize) {
        let SolveWeights { shape_weight, proximal: mu, tolerance } = *weights;
        let n = self.n;
        // Right-hand side: shape_weight * sum_t a_t d_t / N_i + springs + mu x_k, with d_t the
        // frozen offset h0 s n of term t.
        let mut b: Vec<DVec3> = (0..n).map(|i| springs.weighted_target[i] + mu * x[i]).collect();
        for (k, t) in param.terms().iter().enumerate() {
            let d = t.h * param.frame(t.face as usize, x).offset_dir;
            for (v, c) in self.term_vertices[k].iter().zip(&self.term_coeffs[k]) {
                b[*v as usize] += shape_weight * c * d;
            }
        }
        let diag: Vec<f64> = (0..n).map(|i| shape_weight * self.diag[i] + springs.weight[i] + mu).collect();
        // Serial products: a row has a few dozen entries and templates a few thousand rows, too
        // little work per product to pay for a parallel split (measured slower).
        let apply = |v: &[DVec3], out: &mut [DVec3]| {
            self.matrix.multiply(v, out);
            for i in 0..n {
                out[i] = if fixed[i] {
                    DVec3::ZERO
                } else {
                    shape_weight * out[i] + (springs.weight[i] + mu) * v[i]
                };
            }
        };
        // Fixed rows take no part: zero right-hand side and residual.
        for (bi, &f) in b.iter_mut().zip(fixed) {
            if f {
                *bi = DVec3::ZERO;
            }
        }
        let mut xs = x.to_vec();
        let iterations = conjugate_gradients(apply, Some(&diag), &b, &mut xs, tolerance, CG_MAX_ITERATIONS);
        (xs, iterations)
    }
}
