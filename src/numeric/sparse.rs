//! Sparse symmetric systems: compressed rows assembled from triplets, and (optionally
//! Jacobi-preconditioned) conjugate gradients over scalar or 3-lane right-hand sides.
//!
//! Every sum runs in a fixed order on one thread, so a solve gives the same digits whatever the
//! thread count; callers that solve many systems parallelise across them.

use std::ops::{Add, Div, Mul, Sub};

use glam::DVec3;

/// A square matrix in compressed rows.
#[derive(Clone, Debug)]
pub(crate) struct Csr {
    pub row_start: Vec<u32>,
    pub cols: Vec<u32>,
    pub vals: Vec<f64>,
}

impl Csr {
    /// `n` rows from (row, column, value) entries, duplicates summed in their given order (a
    /// stable sort: input already in (row, column) order costs one pass). Every row and column
    /// must be below `n`.
    pub fn from_triplets(n: usize, mut triplets: Vec<(u32, u32, f64)>) -> Csr {
        triplets.sort_by_key(|&(r, c, _)| (r, c));
        let mut row_start = vec![0u32; n + 1];
        let mut cols = Vec::new();
        let mut vals: Vec<f64> = Vec::new();
        let mut last = None;
        for (r, c, v) in triplets {
            if let (true, Some(sum)) = (last == Some((r, c)), vals.last_mut()) {
                *sum += v;
            } else {
                cols.push(c);
                vals.push(v);
                row_start[r as usize + 1] += 1;
                last = Some((r, c));
            }
        }
        for i in 0..n {
            row_start[i + 1] += row_start[i];
        }
        Csr { row_start, cols, vals }
    }

    pub fn rows(&self) -> usize {
        self.row_start.len() - 1
    }

    /// The entries of row `i`: (column, value).
    pub fn row(&self, i: usize) -> impl Iterator<Item = (u32, f64)> + '_ {
        let span = self.row_start[i] as usize..self.row_start[i + 1] as usize;
        self.cols[span.clone()].iter().copied().zip(self.vals[span].iter().copied())
    }

    /// The stored diagonal (0 where a row has no diagonal entry).
    pub fn diagonal(&self) -> Vec<f64> {
        (0..self.rows())
            .map(|i| self.row(i).find(|&(c, _)| c as usize == i).map_or(0.0, |(_, v)| v))
            .collect()
    }

    /// out = A x.
    pub fn multiply<V: CgLanes>(&self, x: &[V], out: &mut [V]) {
        for (i, o) in out.iter_mut().enumerate() {
            let mut acc = V::ZERO;
            for (c, v) in self.row(i) {
                acc = acc + x[c as usize] * v;
            }
            *o = acc;
        }
    }
}

/// The values conjugate gradients runs on: one system (f64) or three systems with the same
/// matrix solved in lockstep, each lane with its own step lengths (DVec3).
pub(crate) trait CgLanes:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
{
    const ZERO: Self;
    /// Lane-wise: num / den where den > 0, else 0 (a lane that cannot step stays put).
    fn ratio_where_positive(num: Self, den: Self) -> Self;
    /// True when some lane of the curvature p.Ap is positive and finite (else nothing moves).
    fn any_positive_finite(v: Self) -> bool;
    /// True when every lane of `norm` is within `tolerance` x that lane of `reference`.
    fn all_within(norm: Self, reference: Self, tolerance: f64) -> bool;
    fn sqrt(self) -> Self;
}

impl CgLanes for f64 {
    const ZERO: f64 = 0.0;
    fn ratio_where_positive(num: f64, den: f64) -> f64 {
        if den > 0.0 { num / den } else { 0.0 }
    }
    fn any_positive_finite(v: f64) -> bool {
        v > 0.0 && v.is_finite()
    }
    fn all_within(norm: f64, reference: f64, tolerance: f64) -> bool {
        norm <= tolerance * reference.max(f64::MIN_POSITIVE)
    }
    fn sqrt(self) -> f64 {
        f64::sqrt(self)
    }
}

impl CgLanes for DVec3 {
    const ZERO: DVec3 = DVec3::ZERO;
    fn ratio_where_positive(num: DVec3, den: DVec3) -> DVec3 {
        DVec3::select(den.cmpgt(DVec3::ZERO), num / den, DVec3::ZERO)
    }
    fn any_positive_finite(v: DVec3) -> bool {
        v.to_array().iter().any(|&x| f64::any_positive_finite(x))
    }
    fn all_within(norm: DVec3, reference: DVec3, tolerance: f64) -> bool {
        (0..3).all(|c| f64::all_within(norm[c], reference[c], tolerance))
    }
    fn sqrt(self) -> DVec3 {
        self.map(f64::sqrt)
    }
}

/// Lane-wise dot product, summed in index order.
fn dot<V: CgLanes>(a: &[V], b: &[V]) -> V {
    a.iter().zip(b).fold(V::ZERO, |acc, (x, y)| acc + *x * *y)
}

/// Solves A x = b for a symmetric positive (semi)definite A given as `apply` (out = A v),
/// starting from `x` and overwriting it; returns the iterations used. Preconditioned by the
/// diagonal `jacobi` where given (entries <= 0 act as 1). Stops when every lane's residual norm
/// is at most `tolerance` x that lane's |b|, after `max_iterations`, or when no lane can step.
pub(crate) fn conjugate_gradients<V: CgLanes>(
    apply: impl Fn(&[V], &mut [V]),
    jacobi: Option<&[f64]>,
    b: &[V],
    x: &mut [V],
    tolerance: f64,
    max_iterations: usize,
) -> usize {
    let n = b.len();
    let precondition = |r: &[V], z: &mut [V]| match jacobi {
        Some(d) => {
            for i in 0..n {
                z[i] = if d[i] > 0.0 { r[i] / d[i] } else { r[i] };
            }
        }
        None => z.copy_from_slice(r),
    };
    let mut r = vec![V::ZERO; n];
    apply(x, &mut r);
    for i in 0..n {
        r[i] = b[i] - r[i];
    }
    let b_norm = dot(b, b).sqrt();
    let mut z = vec![V::ZERO; n];
    precondition(&r, &mut z);
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let mut ap = vec![V::ZERO; n];
    let mut iterations = 0;
    while iterations < max_iterations && !V::all_within(dot(&r, &r).sqrt(), b_norm, tolerance) {
        apply(&p, &mut ap);
        let pap = dot(&p, &ap);
        if !V::any_positive_finite(pap) {
            break;
        }
        let alpha = V::ratio_where_positive(rz, pap);
        for i in 0..n {
            x[i] = x[i] + alpha * p[i];
            r[i] = r[i] - alpha * ap[i];
        }
        precondition(&r, &mut z);
        let rz_new = dot(&r, &z);
        let beta = V::ratio_where_positive(rz_new, rz);
        for i in 0..n {
            p[i] = z[i] + beta * p[i];
        }
        rz = rz_new;
        iterations += 1;
    }
    iterations
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The 1-D Laplacian with Dirichlet ends: tridiagonal (2, -1), solved exactly by hand.
    fn laplacian(n: usize) -> Csr {
        let mut t = Vec::new();
        for i in 0..n as u32 {
            t.push((i, i, 1.0));
            t.push((i, i, 1.0)); // duplicates are summed
            if i > 0 {
                t.push((i, i - 1, -1.0));
            }
            if (i as usize) + 1 < n {
                t.push((i, i + 1, -1.0));
            }
        }
        Csr::from_triplets(n, t)
    }

    #[test]
    fn triplets_assemble_with_duplicates_summed() {
        let a = laplacian(4);
        assert_eq!(a.row_start, [0, 2, 5, 8, 10]);
        assert_eq!(a.cols, [0, 1, 0, 1, 2, 1, 2, 3, 2, 3]);
        assert_eq!(a.diagonal(), [2.0; 4]);
    }

    #[test]
    fn cg_solves_the_laplacian_against_the_closed_form() {
        // A x = e_0 has x_i = (n - i) / (n + 1).
        let n = 50;
        let a = laplacian(n);
        let mut b = vec![0.0; n];
        b[0] = 1.0;
        let diag = a.diagonal();
        for jacobi in [None, Some(diag.as_slice())] {
            let mut x = vec![0.0; n];
            let it = conjugate_gradients(
                |v: &[f64], o: &mut [f64]| a.multiply(v, o),
                jacobi,
                &b,
                &mut x,
                1e-12,
                500,
            );
            assert!(it <= n + 1, "{it} iterations");
            for (i, xi) in x.iter().enumerate() {
                assert!((xi - (n - i) as f64 / (n + 1) as f64).abs() < 1e-10);
            }
        }
    }

    #[test]
    fn three_lanes_solve_three_systems_and_a_zero_lane_stays_put() {
        let n = 20;
        let a = laplacian(n);
        let b: Vec<DVec3> = (0..n).map(|i| DVec3::new(1.0, i as f64, 0.0)).collect();
        let mut x = vec![DVec3::ZERO; n];
        conjugate_gradients(|v: &[DVec3], o: &mut [DVec3]| a.multiply(v, o), None, &b, &mut x, 1e-13, 500);
        for lane in 0..2 {
            let bl: Vec<f64> = b.iter().map(|v| v[lane]).collect();
            let mut xl = vec![0.0; n];
            conjugate_gradients(|v: &[f64], o: &mut [f64]| a.multiply(v, o), None, &bl, &mut xl, 1e-13, 500);
            let mut check = vec![0.0; n];
            a.multiply(&xl, &mut check);
            for i in 0..n {
                assert!((x[i][lane] - xl[i]).abs() < 1e-9);
                assert!((check[i] - bl[i]).abs() < 1e-9);
            }
        }
        assert!(x.iter().all(|v| v.z == 0.0));
    }
}
