//! Similarity transforms (scale, rotation, translation) fitted to weighted point pairs.
//!
//! The rotation is Horn's closed form (1987): the unit quaternion maximising sum w (y - my) . R
//! (x - mx) is the top eigenvector of a symmetric 4x4 matrix built from the cross-covariance
//! (nalgebra's symmetric eigen solver); it is always a proper rotation (no reflection). The
//! scale is then the least-squares one for that rotation (Umeyama 1991).

use glam::{DQuat, DVec3};
use nalgebra::allocator::Allocator;
use nalgebra::{DefaultAllocator, DimDiff, DimSub, Matrix4, OMatrix, OVector, SymmetricEigen, U1};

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
        let rotation = horn_rotation(&m)?;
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
/// None if the eigen solver does not converge (non-finite input).
fn horn_rotation(m: &[[f64; 3]; 3]) -> Option<DQuat> {
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = *m;
    #[rustfmt::skip]
    let n = Matrix4::new(
        sxx + syy + szz, syz - szy, szx - sxz, sxy - syx,
        syz - szy, sxx - syy - szz, sxy + syx, szx + sxz,
        szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy,
        sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz,
    );
    let (values, vectors) = symmetric_eigen(n)?;
    let best = values.imax();
    let q = vectors.column(best);
    // Horn's quaternion is (w, x, y, z).
    let quat = DQuat::from_xyzw(q[1], q[2], q[3], q[0]);
    Some(if quat.length_squared() > 0.0 { quat.normalize() } else { DQuat::IDENTITY })
}

/// Eigenvalues, and eigenvectors as the columns of a matrix.
pub(crate) type EigenPairs<D> = (OVector<f64, D>, OMatrix<f64, D, D>);

/// Eigenvalues and eigenvectors (columns) of a small symmetric matrix (nalgebra's implicit QR).
/// The iteration count is bounded so that a non-finite matrix gives None instead of spinning.
pub(crate) fn symmetric_eigen<D>(a: OMatrix<f64, D, D>) -> Option<EigenPairs<D>>
where
    D: DimSub<U1>,
    DefaultAllocator: Allocator<D, D> + Allocator<D> + Allocator<DimDiff<D, U1>>,
{
    if !a.iter().all(|x| x.is_finite()) {
        return None;
    }
    let eigen = SymmetricEigen::try_new(a, f64::EPSILON, 200)?;
    Some((eigen.eigenvalues, eigen.eigenvectors))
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

    #[test]
    fn eigen_pairs_of_a_rotated_diagonal_are_recovered_and_non_finite_input_gives_none() {
        // A = Q diag(4, -1, 2.5, 0) Q^T with Q from a quaternion's left-multiplication matrix
        // (orthogonal): the eigenvalues are the diagonal's, the eigenvectors Q's columns.
        let [x, y, z, w] = DQuat::from_axis_angle(DVec3::new(1.0, 2.0, -0.5).normalize(), 0.9).to_array();
        #[rustfmt::skip]
        let q = Matrix4::new(
            w, -x, -y, -z,
            x, w, -z, y,
            y, z, w, -x,
            z, -y, x, w,
        );
        let diag = [4.0, -1.0, 2.5, 0.0];
        let a = q * Matrix4::from_diagonal(&diag.into()) * q.transpose();
        let (values, vectors) = symmetric_eigen(a).unwrap();
        for (k, &expected) in diag.iter().enumerate() {
            let found =
                (0..4).min_by(|&i, &j| (values[i] - expected).abs().total_cmp(&(values[j] - expected).abs()));
            let found = found.unwrap();
            assert!((values[found] - expected).abs() < 1e-12, "{values}");
            // The same line (either sign).
            assert!((vectors.column(found).dot(&q.column(k)).abs() - 1.0).abs() < 1e-12);
        }
        let mut bad = a;
        bad[(1, 2)] = f64::NAN;
        assert!(symmetric_eigen(bad).is_none());
        let nan = [DVec3::X, DVec3::Y, DVec3::Z, DVec3::new(f64::NAN, 0.0, 0.0)];
        assert!(Similarity::fit(nan.iter().map(|&x| (x, x, 1.0)), true).is_none());
        let inf = [DVec3::X, DVec3::Y, DVec3::Z, DVec3::new(0.0, f64::INFINITY, 0.0)];
        assert!(
            Similarity::fit(
                inf.iter().zip(&[DVec3::X, DVec3::Y, DVec3::Z, DVec3::ONE]).map(|(&y, &x)| (x, y, 1.0)),
                false
            )
            .is_none()
        );
    }
}
