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

/// Squared distance between segments p0p1 and q0q1 (Ericson, Real-Time Collision Detection,
/// 5.1.9), measured between two points on the segments.
pub fn segment_segment_distance_squared(p0: DVec3, p1: DVec3, q0: DVec3, q1: DVec3) -> f64 {
    let (d1, d2, r) = (p1 - p0, q1 - q0, p0 - q0);
    let (a, e, f) = (d1.length_squared(), d2.length_squared(), d2.dot(r));
    let (s, t) = if a <= 0.0 && e <= 0.0 {
        (0.0, 0.0)
    } else if a <= 0.0 {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(r);
        if e <= 0.0 {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(d2);
            let denom = a * e - b * b;
            let s = if denom > 0.0 { ((b * f - c * e) / denom).clamp(0.0, 1.0) } else { 0.0 };
            let t = (b * s + f) / e;
            if t < 0.0 {
                ((-c / a).clamp(0.0, 1.0), 0.0)
            } else if t > 1.0 {
                (((b - c) / a).clamp(0.0, 1.0), 1.0)
            } else {
                (s, t)
            }
        }
    };
    (p0 + d1 * s).distance_squared(q0 + d2 * t)
}

/// Distance between two closed triangles: 0 when they intersect (an edge of one crosses the
/// other), else the smallest vertex-triangle or edge-edge distance. Every candidate is measured
/// between two points of the triangles, so it is exact up to rounding (callers needing a lower
/// bound subtract a margin).
pub fn triangle_triangle_distance(a: &[DVec3; 3], b: &[DVec3; 3]) -> f64 {
    for (s, t) in [(a, b), (b, a)] {
        for i in 0..3 {
            let (p, q) = (s[i], s[(i + 1) % 3]);
            if ray_triangle(p, q - p, t[0], t[1], t[2]).is_some_and(|(h, _)| (0.0..=1.0).contains(&h)) {
                return 0.0;
            }
        }
    }
    let mut best = f64::INFINITY;
    for (s, t) in [(a, b), (b, a)] {
        for &p in s {
            best = best.min(closest_point_on_triangle(p, t[0], t[1], t[2]).0.distance_squared(p));
        }
    }
    for i in 0..3 {
        for j in 0..3 {
            let d = segment_segment_distance_squared(a[i], a[(i + 1) % 3], b[j], b[(j + 1) % 3]);
            best = best.min(d);
        }
    }
    best.sqrt()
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
    fn triangle_distances_match_dense_sampling() {
        let mut state = 777u64;
        let mut rnd = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for k in 0..300 {
            let mut v = || DVec3::new(rnd(), rnd(), rnd());
            let a = [v(), v(), v()];
            let off = if k % 3 == 0 { DVec3::ZERO } else { DVec3::new(1.5, 0.0, 0.0) };
            let b = [v() + off, v() + off, v() + off];
            let got = triangle_triangle_distance(&a, &b);
            // Dense sampling of a against b: an upper bound, close to the true distance.
            let mut sampled = f64::INFINITY;
            let n = 60;
            for i in 0..=n {
                for j in 0..=(n - i) {
                    let (u, w) = (i as f64 / n as f64, j as f64 / n as f64);
                    let p = a[0] * (1.0 - u - w) + a[1] * u + a[2] * w;
                    sampled = sampled.min(closest_point_on_triangle(p, b[0], b[1], b[2]).0.distance(p));
                }
            }
            assert!(got <= sampled + 1e-12, "{got} > {sampled}");
            assert!(sampled - got < 0.05, "{got} vs {sampled}");
            // Segment distance against sampling.
            let s = segment_segment_distance_squared(a[0], a[1], b[0], b[1]).sqrt();
            let mut ss = f64::INFINITY;
            for i in 0..=200 {
                let p = a[0].lerp(a[1], i as f64 / 200.0);
                for j in 0..=200 {
                    ss = ss.min(p.distance(b[0].lerp(b[1], j as f64 / 200.0)));
                }
            }
            assert!(s <= ss + 1e-12 && ss - s < 0.03, "{s} vs {ss}");
        }
        // Crossing triangles are at distance 0; parallel segments and points are handled.
        let a = [DVec3::new(-1.0, -1.0, 0.0), DVec3::new(1.0, -1.0, 0.0), DVec3::new(0.0, 1.0, 0.0)];
        let b = [DVec3::new(0.0, 0.0, -1.0), DVec3::new(0.0, 0.0, 1.0), DVec3::new(5.0, 0.0, 1.0)];
        assert_eq!(triangle_triangle_distance(&a, &b), 0.0);
        let d = segment_segment_distance_squared(DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::Y + DVec3::X * 3.0);
        assert!((d - 1.0).abs() < 1e-15);
        assert_eq!(segment_segment_distance_squared(DVec3::Z, DVec3::Z, DVec3::ZERO, DVec3::ZERO), 1.0);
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
