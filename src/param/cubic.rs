//! Real roots of a polynomial of degree <= 3 inside an interval, robustly: the interval is split
//! at the derivative's real roots into monotone pieces, each bracketed root is found by
//! bisection polished with Newton steps, and a critical point where the polynomial touches zero
//! (a double root, no sign change) is reported too. Degenerate leading coefficients reduce the
//! degree naturally, so parallel normals (lower-degree equations) need no special case.

/// At most a handful of roots, without allocating.
#[derive(Clone, Copy, Debug, Default)]
pub struct Roots {
    vals: [f64; 6],
    len: usize,
}

impl Roots {
    fn push(&mut self, x: f64) {
        if self.len < self.vals.len() {
            self.vals[self.len] = x;
            self.len += 1;
        }
    }

    pub fn as_slice(&self) -> &[f64] {
        &self.vals[..self.len]
    }

    #[cfg(test)]
    fn sort_dedup(&mut self, tol: f64) {
        let v = &mut self.vals[..self.len];
        v.sort_by(f64::total_cmp);
        let mut n = 0;
        for i in 0..v.len() {
            if n == 0 || (v[i] - v[n - 1]).abs() > tol {
                v[n] = v[i];
                n += 1;
            }
        }
        self.len = n;
    }
}

/// Roots of c[0] + c[1] d + c[2] d^2 + c[3] d^3 in [lo, hi], ascending, within `tol` of each
/// other merged. `tol` is an absolute tolerance on d.
#[cfg(test)]
pub fn roots_in(c: [f64; 4], lo: f64, hi: f64, tol: f64) -> Roots {
    roots_within(c, lo, hi, tol, f64::INFINITY)
}

/// As `roots_in`, skipping the monotone pieces of [lo, hi] that hold no d with |d| <= within.
/// A root found is bit-identical to `roots_in`'s: the pieces depend on [lo, hi] only.
#[cfg(test)]
pub fn roots_within(c: [f64; 4], lo: f64, hi: f64, tol: f64, within: f64) -> Roots {
    let mut out = Roots::default();
    let Some(p) = Pieces::new(c, lo, hi) else {
        return out;
    };
    for w in p.cuts[..p.n].windows(2) {
        if w[0] <= within && w[1] >= -within {
            p.solve(w[0], w[1], tol, &mut out);
        }
    }
    out.sort_dedup(tol);
    out
}

/// The roots nearest d = 0 first: pieces are visited by their distance from 0, and once
/// `accept` takes a root r, pieces farther than |r| are skipped. Each root's value is the one
/// `roots_in` gives (same pieces, same iteration).
pub fn roots_nearest(
    c: [f64; 4],
    lo: f64,
    hi: f64,
    tol: f64,
    within: f64,
    mut accept: impl FnMut(f64) -> bool,
) {
    let Some(p) = Pieces::new(c, lo, hi) else {
        return;
    };
    let gap = |a: f64, b: f64| {
        if a > 0.0 {
            a
        } else if b < 0.0 {
            -b
        } else {
            0.0
        }
    };
    let mut order: [(f64, usize); 3] = [(f64::INFINITY, 0); 3];
    for (i, o) in order.iter_mut().enumerate().take(p.n - 1) {
        *o = (gap(p.cuts[i], p.cuts[i + 1]), i);
    }
    // Pieces by (gap, index), a strict order: the insertion sort gives what any sort would.
    insertion_sort(&mut order[..p.n - 1], |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).is_lt());
    let mut within = within;
    for &(g, i) in &order[..p.n - 1] {
        if g > within {
            break;
        }
        let mut r = Roots::default();
        p.solve(p.cuts[i], p.cuts[i + 1], tol, &mut r);
        // By |x|, then x (equal keys are equal values): stable, as sort_by was.
        insertion_sort(&mut r.vals[..r.len], |a, b| a.abs().total_cmp(&b.abs()).then(a.total_cmp(b)).is_lt());
        for &x in r.as_slice() {
            if x.abs() <= within && accept(x) {
                within = within.min(x.abs());
            }
        }
    }
}

/// Stable insertion sort of a handful of elements by the strict `less`.
#[inline]
fn insertion_sort<T: Copy>(v: &mut [T], less: impl Fn(&T, &T) -> bool) {
    for i in 1..v.len() {
        let x = v[i];
        let mut j = i;
        while j > 0 && less(&x, &v[j - 1]) {
            v[j] = v[j - 1];
            j -= 1;
        }
        v[j] = x;
    }
}

/// A cubic split at its critical points into monotone pieces of [lo, hi].
struct Pieces {
    c: [f64; 4],
    cuts: [f64; 4],
    n: usize,
    hi: f64,
}

impl Pieces {
    fn new(c: [f64; 4], lo: f64, hi: f64) -> Option<Pieces> {
        let scale = c.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        if scale == 0.0 || !scale.is_finite() || lo > hi {
            return None;
        }
        let c = c.map(|x| x / scale);
        // Critical points: roots of 3 c3 d^2 + 2 c2 d + c1.
        let mut cuts = [lo; 4];
        let mut n = 1;
        let mut cut = |x: f64| {
            if x > lo && x < hi {
                cuts[n] = x;
                n += 1;
            }
        };
        let (a, b, k) = (3.0 * c[3], 2.0 * c[2], c[1]);
        if a.abs() > 1e-14 {
            let disc = b * b - 4.0 * a * k;
            if disc >= 0.0 {
                let q = -0.5 * (b + b.signum() * disc.sqrt());
                let mut r = [q / a, if q != 0.0 { k / q } else { -b / (2.0 * a) }];
                r.sort_by(f64::total_cmp);
                r.into_iter().for_each(&mut cut);
            }
        } else if b.abs() > 1e-14 {
            cut(-k / b);
        }
        cuts[n] = hi;
        Some(Pieces { c, cuts, n: n + 1, hi })
    }

    fn f(&self, d: f64) -> f64 {
        let c = &self.c;
        ((c[3] * d + c[2]) * d + c[1]) * d + c[0]
    }

    fn df(&self, d: f64) -> f64 {
        let c = &self.c;
        (3.0 * c[3] * d + 2.0 * c[2]) * d + c[1]
    }

    /// The roots in the monotone piece [w0, w1]: a sign change, a zero at w0 (or at hi), or a
    /// double root touching zero at an interior critical point w1.
    fn solve(&self, w0: f64, w1: f64, tol: f64, out: &mut Roots) {
        let (mut a, mut b) = (w0, w1);
        let (fa, fb) = (self.f(a), self.f(b));
        if fa == 0.0 {
            out.push(a);
        }
        // Value tolerance for "touches zero": |f| below what a d-error of tol can explain.
        let touch = |d: f64| self.f(d).abs() <= tol * self.df(d).abs().max(1e-12) + 1e-13;
        if fa.signum() * fb.signum() < 0.0 {
            // Safeguarded Newton: a Newton step when it stays inside the shrinking bracket,
            // bisection otherwise. The function is monotone on the piece.
            let mut fa = fa;
            // Start at the end nearest d = 0: the roots that matter are the small ones.
            let mut r = 0.0f64.clamp(a, b);
            for _ in 0..100 {
                // At d = 0 the polynomial and its derivative are c0 and c1, exactly the values
                // Horner's rule gives there (0 times a finite number, plus c, is c unless c is
                // zero, and a zero is treated alike either way).
                let at_zero = r == 0.0;
                let fr = if at_zero { self.c[0] } else { self.f(r) };
                if fr == 0.0 {
                    break;
                }
                if fr.signum() == fa.signum() {
                    a = r;
                    fa = fr;
                } else {
                    b = r;
                }
                let d = if at_zero { self.c[1] } else { self.df(r) };
                let newton = if d != 0.0 { r - fr / d } else { f64::NAN };
                let next = if newton >= a && newton <= b { newton } else { 0.5 * (a + b) };
                let step = (next - r).abs();
                r = next;
                // Newton converges quadratically: a step below tol leaves an error far below it.
                if step <= tol || b - a <= 1e-15 * (1.0 + r.abs()) {
                    break;
                }
            }
            out.push(r);
        } else if fb != 0.0 && w1 < self.hi && touch(w1) {
            out.push(w1);
        }
        if w1 == self.hi && fb == 0.0 {
            out.push(w1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `Pieces::solve` as first written (the definition the faster loop must match bit for bit).
    fn solve_reference(p: &Pieces, w0: f64, w1: f64, tol: f64, out: &mut Roots) {
        let (mut a, mut b) = (w0, w1);
        let (fa, fb) = (p.f(a), p.f(b));
        if fa == 0.0 {
            out.push(a);
        }
        let touch = |d: f64| p.f(d).abs() <= tol * p.df(d).abs().max(1e-12) + 1e-13;
        if fa.signum() * fb.signum() < 0.0 {
            let mut fa = fa;
            let mut r = 0.0f64.clamp(a, b);
            for _ in 0..100 {
                let fr = p.f(r);
                if fr == 0.0 {
                    break;
                }
                if fr.signum() == fa.signum() {
                    a = r;
                    fa = fr;
                } else {
                    b = r;
                }
                let d = p.df(r);
                let newton = if d != 0.0 { r - fr / d } else { f64::NAN };
                let next = if newton >= a && newton <= b { newton } else { 0.5 * (a + b) };
                let step = (next - r).abs();
                r = next;
                if step <= tol || b - a <= 1e-15 * (1.0 + r.abs()) {
                    break;
                }
            }
            out.push(r);
        } else if fb != 0.0 && w1 < p.hi && touch(w1) {
            out.push(w1);
        }
        if w1 == p.hi && fb == 0.0 {
            out.push(w1);
        }
    }

    #[test]
    fn the_solve_loop_matches_its_definition_bit_for_bit() {
        let mut s = 5u64;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let mut roots = 0;
        for i in 0..200_000 {
            let mut c = [rnd(), rnd(), rnd(), rnd()].map(|x| x * 10f64.powf(rnd() * 3.0));
            // Exact zeros (a root at 0, a flat start, lower degrees) and signed zeros.
            match i % 7 {
                0 => c[0] = 0.0,
                1 => c[1] = -0.0,
                2 => c[3] = 0.0,
                3 => (c[0], c[1]) = (-0.0, 0.0),
                _ => {}
            }
            let lim = 10f64.powf(rnd() * 2.0);
            let (lo, hi) = if i % 5 == 0 { (0.1 * lim, lim) } else { (-lim, lim * (0.5 + rnd().abs())) };
            let Some(p) = Pieces::new(c, lo, hi) else { continue };
            let tol = 1e-12 * 10f64.powf(rnd() * 3.0);
            for w in p.cuts[..p.n].windows(2) {
                let (mut a, mut b) = (Roots::default(), Roots::default());
                p.solve(w[0], w[1], tol, &mut a);
                solve_reference(&p, w[0], w[1], tol, &mut b);
                let bits = |r: &Roots| r.as_slice().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&a), bits(&b), "{c:?} on [{}, {}]", w[0], w[1]);
                roots += a.len;
            }
        }
        assert!(roots > 100_000, "{roots}");
    }

    fn roots_in_vec(c: [f64; 4], lo: f64, hi: f64, tol: f64) -> Vec<f64> {
        roots_in(c, lo, hi, tol).as_slice().to_vec()
    }

    fn poly(roots: &[f64], lead: f64) -> [f64; 4] {
        // lead * prod (d - r_i), padded to degree 3.
        let mut c = vec![lead];
        for &r in roots {
            let mut n = vec![0.0; c.len() + 1];
            for (i, &ci) in c.iter().enumerate() {
                n[i + 1] += ci;
                n[i] -= r * ci;
            }
            c = n;
        }
        let mut out = [0.0; 4];
        out[..c.len()].copy_from_slice(&c);
        out
    }

    #[test]
    fn simple_double_and_degenerate_cases() {
        let r = roots_in_vec(poly(&[-0.5, 0.1, 2.0], 3.0), -1.0, 1.0, 1e-12);
        assert_eq!(r.len(), 2);
        assert!((r[0] + 0.5).abs() < 1e-12 && (r[1] - 0.1).abs() < 1e-12);
        // Double root at 0.3 (touching) plus a simple root at -0.2.
        let r = roots_in_vec(poly(&[0.3, 0.3, -0.2], 1.0), -1.0, 1.0, 1e-9);
        assert_eq!(r.len(), 2, "{r:?}");
        assert!((r[1] - 0.3).abs() < 1e-6);
        // Parallel normals: linear equation 2 d - 0.4 = 0.
        let r = roots_in_vec([-0.4, 2.0, 0.0, 0.0], -1.0, 1.0, 1e-12);
        assert_eq!(r, vec![0.2]);
        // Quadratic with two roots; tiny cubic term.
        let mut c = poly(&[-0.25, 0.75], 1.0);
        c[3] = 1e-18;
        let r = roots_in_vec(c, -1.0, 1.0, 1e-12);
        assert!(r.len() == 2 && (r[0] + 0.25).abs() < 1e-9 && (r[1] - 0.75).abs() < 1e-9);
        assert!(roots_in_vec([1.0, 0.0, 0.0, 0.0], -1.0, 1.0, 1e-12).is_empty());
        assert!(roots_in_vec([0.0; 4], -1.0, 1.0, 1e-12).is_empty());
    }

    #[test]
    fn random_cubics_match_their_roots() {
        let mut s = 99u64;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for _ in 0..2000 {
            let roots = [rnd() * 1.5, rnd() * 1.5, rnd() * 1.5];
            let lead = rnd() * 10.0 + 0.01;
            let found = roots_in_vec(poly(&roots, lead), -1.0, 1.0, 1e-10);
            let mut inside: Vec<f64> = roots.iter().copied().filter(|r| r.abs() <= 1.0).collect();
            inside.sort_by(f64::total_cmp);
            inside.dedup_by(|a, b| (*a - *b).abs() <= 1e-6);
            // Every true root in the interval is found (close pairs may merge).
            for r in &inside {
                assert!(found.iter().any(|f| (f - r).abs() < 1e-6), "{r} not in {found:?} for {roots:?}");
            }
        }
    }
}
