//! Similarity transforms (scale, rotation, translation) fitted to weighted point pairs.
//!
//! The rotation is Horn's closed form (1987): the unit quaternion maximising sum w (y - my) . R
//! (x - mx) is the top eigenvector of a symmetric 4x4 matrix built from the cross-covariance,
//! found here by cyclic Jacobi sweeps; it is always a proper rotation (no reflection). The
//! scale is then the least-squares one for that rotation (Umeyama 1991).

use glam::{DQuat, DVec3};

/// x -> scale * rotation * x + translation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity {
    pub scale: f64,
    pub rotation: DQuat,
    pub translation: DVec3,
}

impl Default for Similarity {
    fn default() -> Self {
        Similarity::IDENTITY
    }
}

impl Similarity {
    pub const IDENTITY: Similarity =
        Similarity { scale: 1.0, rotation: DQuat::IDENTITY, translation: DVec3::ZERO };

    pub fn apply(&self, x: DVec3) -> DVec3 {
        self.scale * (self.rotation * x) + self.translation
    }

    /// `self` after `first`.
    pub fn compose(&self, first: &Similarity) -> Similarity {
        Similarity {
            scale: self.scale * first.scale,
            rotation: (self.rotation * first.rotation).normalize(),
            translation: self.apply(first.translation),
        }
    }

    /// The rotation angle in degrees.
    pub fn angle_degrees(&self) -> f64 {
        self.rotation.to_axis_angle().1.to_degrees()
    }

    /// The similarity minimising sum w |s R x + t - y|^2 over pairs (x, y, w). With
    /// `with_scale` false the scale stays 1 (a rigid fit). Fewer than three pairs of positive
    /// weight, or all x at one point: None.
    pub fn fit(
        pairs: impl Iterator<Item = (DVec3, DVec3, f64)> + Clone,
        with_scale: bool,
    ) -> Option<Similarity> {
        let (mut wsum, mut mx, mut my, mut count) = (0.0, DVec3::ZERO, DVec3::ZERO, 0usize);
        for (x, y, w) in pairs.clone() {
            if w > 0.0 {
                wsum += w;
                mx += w * x;
                my += w * y;
                count += 1;
            }
        }
        if count < 3 || wsum.is_nan() || wsum <= 0.0 {
            return None;
        }
        mx /= wsum;
        my /= wsum;
        // Cross-covariance M = sum w (x - mx)(y - my)^T, and the spread of x.
        let mut m = [[0.0f64; 3]; 3];
        let mut var_x = 0.0;
        for (x, y, w) in pairs.clone() {
            if w > 0.0 {
                let (a, b) = (x - mx, y - my);
                var_x += w * a.length_squared();
                for (r, ar) in a.to_array().into_iter().enumerate() {
                    for (c, bc) in b.to_array().into_iter().enumerate() {
                        m[r][c] += w * ar * bc;
                    }
                }
            }
        }
        if var_x.is_nan() || var_x <= 0.0 {
            return None;
        }
        let rotation = horn_rotation(&m);
        let scale = if with_scale {
            let mut num = 0.0;
            for (x, y, w) in pairs {
                if w > 0.0 {
                    num += w * (y - my).dot(rotation * (x - mx));
                }
            }
            let s = num / var_x;
            if s.is_nan() || s <= 0.0 {
                return None;
            }
            s
        } else {
            1.0
        };
        let translation = my - scale * (rotation * mx);
        Some(Similarity { scale, rotation, translation })
    }
}

/// Horn's quaternion for the cross-covariance `m` (rows: x components, columns: y components).
fn horn_rotation(m: &[[f64; 3]; 3]) -> DQuat {
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = *m;
    let n = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let (values, vectors) = jacobi_eigen4(n);
    let mut best = 0;
    for k in 1..4 {
        if values[k] > values[best] {
            best = k;
        }
    }
    let q = [vectors[0][best], vectors[1][best], vectors[2][best], vectors[3][best]];
    // Horn's quaternion is (w, x, y, z).
    let quat = DQuat::from_xyzw(q[1], q[2], q[3], q[0]);
    if quat.length_squared() > 0.0 { quat.normalize() } else { DQuat::IDENTITY }
}

/// Eigenvalues and eigenvectors (columns) of a symmetric 4x4 matrix by cyclic Jacobi rotations.
pub(crate) fn jacobi_eigen4(mut a: [[f64; 4]; 4]) -> ([f64; 4], [[f64; 4]; 4]) {
    let mut v = [[0.0; 4]; 4];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..50 {
        let off: f64 =
            (0..4).flat_map(|p| (p + 1..4).map(move |q| (p, q))).map(|(p, q)| a[p][q] * a[p][q]).sum();
        let diag: f64 = (0..4).map(|i| a[i][i] * a[i][i]).sum();
        if off <= 1e-30 * diag.max(1e-300) {
            break;
        }
        for p in 0..4 {
            for q in p + 1..4 {
                if a[p][q] == 0.0 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let sign = if theta >= 0.0 { 1.0 } else { -1.0 };
                let t = sign / (theta.abs() + (theta * theta + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for row in a.iter_mut() {
                    let (akp, akq) = (row[p], row[q]);
                    row[p] = c * akp - s * akq;
                    row[q] = s * akp + c * akq;
                }
                let (row_p, row_q) = (a[p], a[q]);
                for k in 0..4 {
                    a[p][k] = c * row_p[k] - s * row_q[k];
                    a[q][k] = s * row_p[k] + c * row_q[k];
                }
                for row in v.iter_mut() {
                    let (vkp, vkq) = (row[p], row[q]);
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ([a[0][0], a[1][1], a[2][2], a[3][3]], v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DMat3;

    #[test]
    fn recovers_a_similarity_exactly() {
        let truth = Similarity {
            scale: 1.37,
            rotation: DQuat::from_axis_angle(DVec3::new(0.3, -0.8, 0.5).normalize(), 2.1),
            translation: DVec3::new(0.5, -2.0, 3.0),
        };
        let xs: Vec<DVec3> = (0..20)
            .map(|i| {
                let f = i as f64;
                DVec3::new((f * 0.7).sin(), (f * 1.3).cos(), (f * 0.37).sin() * 2.0)
            })
            .collect();
        let pairs = xs.iter().map(|&x| (x, truth.apply(x), 1.0));
        let got = Similarity::fit(pairs, true).unwrap();
        for &x in &xs {
            assert!((got.apply(x) - truth.apply(x)).length() < 1e-9);
        }
        assert!((got.scale - 1.37).abs() < 1e-10);
        let rigid = Similarity::fit(xs.iter().map(|&x| (x, truth.apply(x), 1.0)), false).unwrap();
        assert_eq!(rigid.scale, 1.0);
        assert!(rigid.rotation.angle_between(truth.rotation) < 1e-9);
    }

    #[test]
    fn a_reflection_gives_a_proper_rotation_and_too_few_pairs_give_none() {
        let xs = [DVec3::X, DVec3::Y, DVec3::Z, DVec3::ONE];
        let mirrored = xs.map(|x| DVec3::new(-x.x, x.y, x.z));
        let fit = Similarity::fit(xs.iter().zip(&mirrored).map(|(&x, &y)| (x, y, 1.0)), true).unwrap();
        assert!((DMat3::from_quat(fit.rotation).determinant() - 1.0).abs() < 1e-12);
        assert!(Similarity::fit(xs[..2].iter().map(|&x| (x, x, 1.0)), true).is_none());
        assert!(Similarity::fit(xs.iter().map(|&x| (x, x, 0.0)), true).is_none());
        let same = [DVec3::ONE; 4];
        assert!(Similarity::fit(same.iter().map(|&x| (x, x, 1.0)), true).is_none());
    }
}
