//! Garland-Heckbert error quadrics: Q(p) = p^T A p + 2 b.p + c, a weighted sum of squared
//! distances to planes.

use glam::{DMat3, DVec3};

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Quadric {
    /// Upper triangle of A: xx, xy, xz, yy, yz, zz.
    a: [f64; 6],
    b: DVec3,
    c: f64,
    /// Summed plane weights, so that Q(p) / weight is a mean squared distance.
    pub weight: f64,
}

impl Quadric {
    /// The plane through `point` with unit `normal`, scaled by `weight`.
    pub fn plane(normal: DVec3, point: DVec3, weight: f64) -> Quadric {
        let n = normal;
        let d = -n.dot(point);
        Quadric {
            a: [n.x * n.x, n.x * n.y, n.x * n.z, n.y * n.y, n.y * n.z, n.z * n.z].map(|v| v * weight),
            b: n * (d * weight),
            c: d * d * weight,
            weight,
        }
    }

    pub fn add(&self, o: &Quadric) -> Quadric {
        let mut a = self.a;
        for (x, y) in a.iter_mut().zip(o.a) {
            *x += y;
        }
        Quadric { a, b: self.b + o.b, c: self.c + o.c, weight: self.weight + o.weight }
    }

    fn matrix(&self) -> DMat3 {
        let a = self.a;
        DMat3::from_cols(
            DVec3::new(a[0], a[1], a[2]),
            DVec3::new(a[1], a[3], a[4]),
            DVec3::new(a[2], a[4], a[5]),
        )
    }

    /// Q(p), clamped at 0 (rounding can make it slightly negative).
    pub fn eval(&self, p: DVec3) -> f64 {
        let ap = self.matrix() * p;
        (p.dot(ap) + 2.0 * self.b.dot(p) + self.c).max(0.0)
    }

    /// Q(p) as a distance: the root mean squared plane distance.
    pub fn distance(&self, p: DVec3) -> f64 {
        if self.weight > 0.0 { (self.eval(p) / self.weight).sqrt() } else { 0.0 }
    }

    /// The minimiser of Q when A is well conditioned (relative to its own scale), else None.
    pub fn minimiser(&self) -> Option<DVec3> {
        let m = self.matrix();
        let scale = self.a[0] + self.a[3] + self.a[5];
        if scale.is_nan() || scale <= 0.0 {
            return None;
        }
        let det = m.determinant();
        // det / trace^3 is at most 1/27 (all eigenvalues equal); below 1e-9 the planes are
        // (nearly) parallel or share a line and the minimiser runs off along it.
        if det.abs() <= 1e-9 * scale * scale * scale {
            return None;
        }
        let p = m.inverse() * -self.b;
        p.is_finite().then_some(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_planes_meet_at_their_corner() {
        let corner = DVec3::new(1.0, -2.0, 0.5);
        let q = Quadric::plane(DVec3::X, corner, 1.0)
            .add(&Quadric::plane(DVec3::Y, corner, 2.0))
            .add(&Quadric::plane(DVec3::new(1.0, 1.0, 1.0).normalize(), corner, 0.5));
        let p = q.minimiser().unwrap();
        assert!(p.distance(corner) < 1e-12);
        assert!(q.eval(p) < 1e-20);
        // One unit off the X plane: weight 1 of 3.5 total, squared distance 1 (the other two
        // planes are also crossed: Y by 0, the diagonal by 1/sqrt(3)).
        let off = corner + DVec3::X;
        let expected = (1.0 + 0.5 / 3.0) / 3.5;
        assert!((q.distance(off).powi(2) - expected).abs() < 1e-12);
    }

    #[test]
    fn parallel_planes_have_no_unique_minimiser() {
        let q = Quadric::plane(DVec3::Z, DVec3::ZERO, 1.0).add(&Quadric::plane(DVec3::Z, DVec3::X, 3.0));
        assert_eq!(q.minimiser(), None);
        assert_eq!(q.eval(DVec3::new(5.0, 7.0, 0.0)), 0.0);
    }
}
