//! Exact f64 primitives: closest point on a triangle, line/triangle intersection.

use glam::DVec3;

/// Closest point on segment ab to p, with its parameter in [0, 1].
fn closest_on_segment(p: DVec3, a: DVec3, b: DVec3) -> (DVec3, f64) {
    let ab = b - a;
    let len2 = ab.length_squared();
    let t = if len2 > 0.0 { ((p - a).dot(ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (a + ab * t, t)
}

/// Closest point on triangle abc to p and its barycentric coordinates (wa, wb, wc), by the
/// Voronoi-region method (Ericson, Real-Time Collision Detection, 5.1.5). Degenerate
/// (zero-area) triangles fall back to the closest of their three edges.
pub fn closest_point_on_triangle(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> (DVec3, DVec3) {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, DVec3::X);
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (b, DVec3::Y);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 && d1 - d3 > 0.0 {
        let v = d1 / (d1 - d3);
        return (a + ab * v, DVec3::new(1.0 - v, v, 0.0));
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (c, DVec3::Z);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 && d2 - d6 > 0.0 {
        let w = d2 / (d2 - d6);
        return (a + ac * w, DVec3::new(1.0 - w, 0.0, w));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 && (d4 - d3) + (d5 - d6) > 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (b + (c - b) * w, DVec3::new(0.0, 1.0 - w, w));
    }
    let sum = va + vb + vc;
    if sum > 0.0 && sum.is_finite() {
        let v = vb / sum;
        let w = vc / sum;
        return (a + ab * v + ac * w, DVec3::new(1.0 - v - w, v, w));
    }
    // Degenerate triangle: closest of the edges.
    let (q0, t0) = closest_on_segment(p, a, b);
    let (q1, t1) = closest_on_segment(p, b, c);
    let (q2, t2) = closest_on_segment(p, c, a);
    let (d0, e1, e2) = (q0.distance_squared(p), q1.distance_squared(p), q2.distance_squared(p));
    if d0 <= e1 && d0 <= e2 {
        (q0, DVec3::new(1.0 - t0, t0, 0.0))
    } else if e1 <= e2 {
        (q1, DVec3::new(0.0, 1.0 - t1, t1))
    } else {
        (q2, DVec3::new(t2, 0.0, 1.0 - t2))
    }
}

/// Intersection of the line `origin + t dir` with triangle abc (both sides, any t), by
/// Moeller-Trumbore in f64. Returns (t, barycentric) when the crossing lies in the closed
/// triangle; None for a miss or a line parallel to the triangle's plane.
pub fn ray_triangle(origin: DVec3, dir: DVec3, a: DVec3, b: DVec3, c: DVec3) -> Option<(f64, DVec3)> {
    let e1 = b - a;
    let e2 = c - a;
    let pv = dir.cross(e2);
    let det = e1.dot(pv);
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let inv = 1.0 / det;
    let tv = origin - a;
    let u = tv.dot(pv) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let qv = tv.cross(e1);
    let v = dir.dot(qv) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(qv) * inv;
    Some((t, DVec3::new(1.0 - u - v, u, v)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference: dense barycentric grid search.
    fn brute(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> f64 {
        let n = 400;
        let mut best = f64::INFINITY;
        for i in 0..=n {
            for j in 0..=(n - i) {
                let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                let q = a * (1.0 - u - v) + b * u + c * v;
                best = best.min(q.distance(p));
            }
        }
        best
    }

    #[test]
    fn closest_point_matches_brute_force_in_every_region() {
        let (a, b, c) = (DVec3::new(0.0, 0.0, 0.0), DVec3::new(2.0, 0.0, 0.3), DVec3::new(0.5, 1.5, -0.2));
        let mut state = 12345u64;
        let mut rnd = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 6.0 - 3.0
        };
        for _ in 0..300 {
            let p = DVec3::new(rnd(), rnd(), rnd());
            let (q, w) = closest_point_on_triangle(p, a, b, c);
            let d = q.distance(p);
            assert!(d <= brute(p, a, b, c) + 1e-9);
            assert!(brute(p, a, b, c) - d < 0.02);
            assert!((w.x + w.y + w.z - 1.0).abs() < 1e-12 && w.min_element() >= -1e-12);
            assert!((a * w.x + b * w.y + c * w.z - q).length() < 1e-12);
        }
        // Degenerate (collinear) triangle falls back to its edges.
        let (q, _) = closest_point_on_triangle(DVec3::new(1.0, 1.0, 0.0), a, DVec3::X, DVec3::X * 2.0);
        assert!((q - DVec3::X).length() < 1e-12);
    }

    #[test]
    fn line_hits_both_sides() {
        let (a, b, c) = (DVec3::ZERO, DVec3::X, DVec3::Y);
        let (t, w) = ray_triangle(DVec3::new(0.25, 0.25, 1.0), DVec3::NEG_Z, a, b, c).unwrap();
        assert!((t - 1.0).abs() < 1e-15 && (w - DVec3::new(0.5, 0.25, 0.25)).length() < 1e-15);
        let (t, _) = ray_triangle(DVec3::new(0.25, 0.25, 1.0), DVec3::Z, a, b, c).unwrap();
        assert!((t + 1.0).abs() < 1e-15);
        assert!(ray_triangle(DVec3::new(0.8, 0.8, 1.0), DVec3::Z, a, b, c).is_none());
        assert!(ray_triangle(DVec3::new(0.2, 0.2, 1.0), DVec3::X, a, b, c).is_none());
    }
}
