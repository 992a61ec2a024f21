//! Similarity fitting time (issue 19, item 3: nalgebra's symmetric eigen solver in place of the
//! hand-written Jacobi sweeps):
//!
//!   cargo bench --bench similarity -- [--runs R]
//!
//! `Similarity::fit` on 4 and on 1,000 weighted point pairs (xorshift-seeded, a known rotation,
//! scale and shift plus 1 % noise): with 4 pairs the 4x4 eigen problem dominates, with 1,000 the
//! sums do. Prints the median over R runs (default 7) of ns per call, and the largest error of
//! the recovered rotation against the known one, in degrees.

use std::time::Instant;

use glam::{DQuat, DVec3};
use layermesh::fit::Similarity;

mod common;
use common::flag;

fn pairs(n: usize, seed: u64) -> (Vec<(DVec3, DVec3, f64)>, Similarity) {
    let mut state = seed;
    let mut unit = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let axis = DVec3::new(unit() - 0.5, unit() - 0.5, unit() - 0.5).normalize();
    let truth = Similarity {
        scale: 0.5 + unit(),
        rotation: DQuat::from_axis_angle(axis, 3.0 * unit()),
        translation: DVec3::new(unit(), unit(), unit()),
    };
    let out = (0..n)
        .map(|_| {
            let x = DVec3::new(unit(), unit(), unit()) * 2.0 - 1.0;
            let noise = DVec3::new(unit(), unit(), unit()) * 0.02 - 0.01;
            (x, truth.apply(x) + noise, 0.5 + unit())
        })
        .collect();
    (out, truth)
}

fn main() {
    let raw: Vec<String> = std::env::args().collect();
    let runs: usize = flag(&raw, "--runs").and_then(|s| s.parse().ok()).unwrap_or(7);
    for n in [4usize, 1000] {
        let problems: Vec<_> = (0..256u64).map(|s| pairs(n, 0x9E37_79B9 + s)).collect();
        let calls = (200_000 / n).max(256);
        let mut worst = 0.0f64;
        let mut times = Vec::with_capacity(runs);
        for _ in 0..runs {
            let start = Instant::now();
            for c in 0..calls {
                let (p, truth) = &problems[c % problems.len()];
                let s = Similarity::fit(p.iter().copied(), true).expect("a well-posed fit");
                worst = worst.max(s.rotation.angle_between(truth.rotation).to_degrees());
            }
            times.push(start.elapsed().as_secs_f64() * 1e9 / calls as f64);
        }
        times.sort_by(f64::total_cmp);
        println!(
            "Similarity::fit, {n:>5} pairs: median {:>9.1} ns per call ({runs} runs of {calls}), worst rotation error {worst:.3} deg",
            times[runs / 2]
        );
    }
}
