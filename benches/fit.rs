//! Shape-constrained fitting time and memory (issue 6, "Performance"):
//!
//!   cargo bench --bench fit -- [--points N,N,...] [--faces F] [--runs R]
//!
//! The template is horse.ply ($LAYERMESH_DATA or ../shared/data) simplified by plain QEM to F
//! triangles (default 5000: 2,502 vertices), rotated 20 degrees, moved 5 % of the diagonal,
//! scaled 10 % and bent by 1 %; the data are N points (default 100,000 and 1,000,000) sampled
//! area-uniformly on the scan, with their triangles' normals. Each size runs in a child process
//! and the peak resident memory (VmHWM, reset before fitting) is that of its fits. Per size: the median of R runs
//! (default 3) of `fit` with default options (robust point matching, linear solver, Metro
//! report included), with the closest-point matcher and the eq-4 gradient-descent solver side
//! by side, and the ratios. Goal (issue 6): <= 2 s for 100K points, <= 10 s for 1M.

use std::process::Command;
use std::time::Instant;

use glam::{DQuat, DVec3, Vec3};
use layermesh::Mesh;
use layermesh::fit::{FitData, FitOptions, FitReport, Matching, Solver, fit};
use layermesh::simplify::{SimplifyOptions, injective};

mod common;
use common::{data_dir, flag};

/// `n` area-uniform points on `mesh` with their triangles' unit normals (xorshift, seeded).
fn sample(mesh: &Mesh, n: usize, seed: u64) -> (Vec<Vec3>, Vec<Vec3>) {
    let mut cumulative = Vec::with_capacity(mesh.triangle_count());
    let mut total = 0.0;
    for t in 0..mesh.triangle_count() {
        total += mesh.triangle_area(t);
        cumulative.push(total);
    }
    let mut state = seed;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let (mut points, mut normals) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for _ in 0..n {
        let r = next() * total;
        let t = cumulative.partition_point(|&c| c < r).min(mesh.triangle_count() - 1);
        let [a, b, c] = mesh.triangle_f64(t);
        let (mut u, mut v) = (next(), next());
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        points.push((a + (b - a) * u + (c - a) * v).as_vec3());
        normals.push((b - a).cross(c - a).normalize_or_zero().as_vec3());
    }
    (points, normals)
}

fn template(scan: &Mesh, faces: usize) -> Mesh {
    let qem = SimplifyOptions {
        target_triangles: Some(faces),
        injective: false,
        metro: None,
        fold_samples: 0,
        ..Default::default()
    };
    let (control, _, _) = injective(scan, &qem, None).expect("simplify");
    let diag = scan.bbox_diagonal();
    let rest: Vec<DVec3> = control.positions().iter().map(|p| p.as_dvec3()).collect();
    let c = rest.iter().sum::<DVec3>() / rest.len() as f64;
    let rot = DQuat::from_axis_angle(DVec3::new(0.3, 1.0, 0.2).normalize(), 20f64.to_radians());
    let moved = rest
        .iter()
        .map(|&p| {
            let q = (p - c) / diag * 6.0;
            let bent = p + 0.01
                * diag
                * DVec3::new((q.y * 1.3 + 0.4).sin(), (q.z * 1.7).sin(), (q.x * 1.1 + 1.0).cos());
            (c + 1.1 * (rot * (bent - c)) + DVec3::splat(0.05 * diag)).as_vec3()
        })
        .collect();
    Mesh::new(moved, control.triangles().to_vec()).expect("template")
}

/// Resets the kernel's peak-RSS counter (VmHWM) to the current RSS (Linux `clear_refs` 5).
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Median seconds of `runs` fits, and the last report.
fn timed(runs: usize, mut f: impl FnMut() -> FitReport) -> (f64, FitReport) {
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..runs {
        let start = Instant::now();
        let report = f();
        times.push(start.elapsed().as_secs_f64());
        last = Some(report);
    }
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], last.expect("at least one run"))
}

fn one_size(points: usize, faces: usize, runs: usize) {
    let (scan, _) = layermesh::mesh::io::load(&data_dir().join("horse.ply")).expect("horse.ply");
    let diag = scan.bbox_diagonal();
    let template = template(&scan, faces);
    let (pts, normals) = sample(&scan, points, 0x5eed);
    let data = FitData::from_points_with_normals(&pts, &normals).expect("data");
    reset_peak_rss();
    let rss_before = peak_rss_mib();
    let run = |options: FitOptions| fit(&template, &data, &options, None).expect("fit").1;
    let (rpm_s, rpm) = timed(runs, || run(FitOptions::default()));
    let rss = peak_rss_mib();
    let (cp_s, cp) =
        timed(runs, || run(FitOptions { matching: Matching::ClosestPoint, ..Default::default() }));
    let (gd_s, gd) =
        timed(runs, || run(FitOptions { solver: Solver::GradientDescent, ..Default::default() }));
    let line = |name: &str, s: f64, r: &FitReport| {
        let m = r.metro.expect("metro");
        println!(
            "  {name:<28} {s:>6.2} s  {:>3} it  converged {:<5}  Metro mean {:.2e} / {:.2e}  drift {:.2e}  (matching {:.2} s, solving {:.2} s, Metro {:.2} s)",
            r.iterations,
            r.converged,
            m.forward.mean / diag,
            m.backward.mean / diag,
            r.drift.rms,
            r.seconds_matching,
            r.seconds_solving,
            r.seconds_metro
        );
    };
    println!("{} template vertices, {points} points (median of {runs}):", template.vertex_count());
    line("RPM + linear (default)", rpm_s, &rpm);
    line("closest point + linear", cp_s, &cp);
    line("RPM + gradient descent (eq 4)", gd_s, &gd);
    println!(
        "  peak RSS during the default fits {rss:.0} MiB ({rss_before:.0} MiB resident before: scan, template, points), so the fit's own peak is {:.0} MiB; ratios default / closest point {:.2}, default / gradient descent {:.2}",
        rss - rss_before,
        rpm_s / cp_s,
        rpm_s / gd_s
    );
}

fn main() {
    let raw: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let faces = flag(&raw, "--faces").map_or(5000, |v| v.parse().expect("--faces N"));
    let runs = flag(&raw, "--runs").map_or(3, |v| v.parse().expect("--runs N"));
    if let Some(n) = flag(&raw, "--child") {
        one_size(n.parse().expect("--child N"), faces, runs);
        return;
    }
    let sizes: Vec<usize> = flag(&raw, "--points")
        .unwrap_or("100000,1000000")
        .split(',')
        .map(|s| s.parse().expect("--points N,N"))
        .collect();
    let exe = std::env::current_exe().expect("current exe");
    for n in sizes {
        let status = Command::new(&exe)
            .args(["--child", &n.to_string(), "--faces", &faces.to_string(), "--runs", &runs.to_string()])
            .status()
            .expect("run child");
        assert!(status.success(), "the {n}-point run failed");
    }
}
