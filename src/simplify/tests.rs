use std::ops::ControlFlow;

use glam::Vec3;

use super::*;
use crate::error::Error;
use crate::mesh::Mesh;
use crate::mesh::topology::tests::torus;
use crate::mesh::topology::topology;
use crate::metro::tests::grid;
use crate::param::tests::bumpy;
use crate::param::{CheckOptions, Param, ParamOptions};

fn options(target: usize) -> SimplifyOptions {
    SimplifyOptions {
        target_triangles: Some(target),
        metro: None,
        fold_samples: 20_000,
        ..Default::default()
    }
}

/// `options` without the fold guard: eq 10 and the orientation test alone.
fn unguarded(target: usize) -> SimplifyOptions {
    SimplifyOptions { fold_guard: None, ..options(target) }
}

/// A fresh `Param::build` of `mesh` over `control` with `param`'s envelope, asserted
/// bit-identical to `param`.
fn definition(mesh: &Mesh, control: &Mesh, param: &Param) -> Param {
    let fresh = Param::build(
        control,
        mesh,
        &ParamOptions { max_abs_d: Some(param.max_abs_d()), ..Default::default() },
        None,
    )
    .unwrap()
    .0;
    assert!(fresh.points() == param.points(), "the returned parameterisation is not the definition's");
    fresh
}

/// The guarantees, checked independently of the simplifier's bookkeeping: a fresh
/// parameterisation of the input over the result is bit-identical to the returned one, and
/// its check finds every point mapped and no violation.
fn assert_injective(mesh: &Mesh, control: &Mesh, param: &Param) -> crate::param::CheckReport {
    let fresh = definition(mesh, control, param);
    let check =
        fresh.check(mesh, &CheckOptions { fold_samples: 20_000, ..Default::default() }, None).unwrap();
    assert_eq!(fresh.report().outside, 0);
    assert_eq!(check.violations, 0, "eq10 {} flipped {}", check.eq10_violations, check.flipped);
    check
}

fn brief(r: &SimplifyReport) -> String {
    format!(
        "{} -> {} triangles, {:?}, tried {} applied {}, rejected {:?}, violations {}",
        r.input_triangles,
        r.triangles,
        r.stop,
        r.collapses_tried,
        r.collapses_applied,
        r.rejected,
        r.check.violations
    )
}

fn has_position(mesh: &Mesh, p: Vec3) -> bool {
    mesh.positions().contains(&p)
}

#[test]
fn bumpy_sphere_simplifies_injectively_and_keeps_genus() {
    let mesh = bumpy(4);
    let (control, param, report) = injective(&mesh, &options(200), None).unwrap();
    assert!(report.target_reached && control.triangle_count() <= 200, "{}", brief(&report));
    assert_eq!(report.stop, StopReason::TargetReached);
    assert_eq!(report.initial_violations, 0);
    assert_eq!(report.check.violations, 0);
    let check = assert_injective(&mesh, &control, &param);
    assert!(check.fold.exactly_once_fraction() >= 0.9999, "{:?}", check.fold);
    let t = topology(&control);
    assert_eq!((t.genus, t.boundary_edges, t.non_manifold_edges, t.components), (Some(0), 0, 0, 1));
    assert_eq!(report.collapses_applied as usize, (mesh.triangle_count() - control.triangle_count()) / 2);
    // Every collapse tried is applied or rejected for exactly one reason.
    assert_eq!(report.collapses_tried, report.collapses_applied + report.rejected.total());
}

/// A sphere with deep bumps (radius 1 +- 0.3).
fn deep_bumps() -> Mesh {
    let s = crate::param::tests::icosphere(4, 1.0);
    let p = s.positions().iter().map(|v| *v * (1.0 + 0.3 * (7.0 * v.x).sin() * (5.0 * v.y).cos())).collect();
    Mesh::new(p, s.triangles().to_vec()).unwrap()
}

#[test]
fn the_constraint_blocks_what_plain_qem_breaks() {
    // At 24 triangles plain QEM folds the deep bumps over (27 violating triangles, measured);
    // the constrained run refuses those collapses, takes others, and stays injective.
    let mesh = deep_bumps();
    let plain = SimplifyOptions { injective: false, ..options(24) };
    let (pc, pp, pr) = injective(&mesh, &plain, None).unwrap();
    assert!(pr.target_reached && pc.triangle_count() <= 24);
    assert!(pr.check.violations > 0, "plain QEM at 24 triangles stayed injective");
    assert_eq!(pr.rejected.eq10 + pr.rejected.mapped_flip + pr.rejected.unmappable, 0);
    assert_eq!(pp.points().len(), mesh.vertex_count());
    let (c, p, r) = injective(&mesh, &unguarded(24), None).unwrap();
    assert!(r.target_reached, "{}", brief(&r));
    assert!(r.rejected.eq10 + r.rejected.mapped_flip + r.rejected.unmappable > 0, "{}", brief(&r));
    assert_injective(&mesh, &c, &p);
    // A tetrahedron cannot carry the bumps one-to-one: the run stops at the smallest
    // injective mesh it reaches and says why.
    let (c, p, r) = injective(&mesh, &unguarded(4), None).unwrap();
    assert!(!r.target_reached && c.triangle_count() > 4, "{}", brief(&r));
    assert_eq!(r.stop, StopReason::Blocked);
    assert!(r.rejected.eq10 + r.rejected.mapped_flip + r.rejected.unmappable > 0);
    assert_injective(&mesh, &c, &p);
}

#[test]
fn torus_keeps_genus_one() {
    let mesh = torus(40, 16);
    let (control, param, report) = injective(&mesh, &options(120), None).unwrap();
    assert!(report.target_reached, "{}", brief(&report));
    let t = topology(&control);
    assert_eq!((t.genus, t.boundary_edges, t.non_manifold_edges), (Some(1), 0, 0));
    assert_injective(&mesh, &control, &param);
}

fn wavy_sheet() -> Mesh {
    grid(24, |x, y| 0.05 * (6.0 * x).sin() * (4.0 * y).cos())
}

#[test]
fn open_sheet_keeps_its_border_when_asked() {
    let mesh = wavy_sheet();
    let border: Vec<Vec3> = mesh
        .positions()
        .iter()
        .copied()
        .filter(|p| p.x == 0.0 || p.y == 0.0 || p.x == 1.0 || p.y == 1.0)
        .collect();
    let o = SimplifyOptions { preserve_boundary: true, ..options(150) };
    let (control, param, report) = injective(&mesh, &o, None).unwrap();
    assert!(report.target_reached, "{}", brief(&report));
    assert!(border.iter().all(|&p| has_position(&control, p)), "a border vertex moved");
    let t = topology(&control);
    assert_eq!((t.boundary_loops, t.genus), (1, Some(0)));
    assert_injective(&mesh, &control, &param);
    // Without the option the border is simplified too (some border vertex goes).
    let (free, _, _) = injective(&mesh, &options(150), None).unwrap();
    assert!(border.iter().any(|&p| !has_position(&free, p)));
}

#[test]
fn locked_vertices_and_edges_survive() {
    let mesh = bumpy(3);
    let locked_vertices = vec![0, 17, 301];
    // Two edges of the input (taken from its triangles).
    let [a, b, c] = mesh.triangles()[100];
    let locked_edges = vec![[a, b], [b, c]];
    let o = SimplifyOptions {
        locked_vertices: locked_vertices.clone(),
        locked_edges: locked_edges.clone(),
        ..options(80)
    };
    let (control, param, report) = injective(&mesh, &o, None).unwrap();
    assert!(report.target_reached, "{}", brief(&report));
    assert!(report.rejected.lock > 0);
    let index = |v: u32| control.positions().iter().position(|&p| p == mesh.positions()[v as usize]);
    for &v in &locked_vertices {
        assert!(index(v).is_some(), "locked vertex {v} moved or went");
    }
    for [a, b] in locked_edges {
        let (ia, ib) = (index(a).unwrap() as u32, index(b).unwrap() as u32);
        assert!(control.triangles().iter().any(|t| t.contains(&ia) && t.contains(&ib)), "edge lost");
    }
    assert_injective(&mesh, &control, &param);
}

#[test]
fn max_error_stops_early() {
    let mesh = bumpy(4);
    let o = SimplifyOptions { target_triangles: None, max_error_relative: Some(2e-3), ..options(0) };
    let (control, _, report) = injective(&mesh, &o, None).unwrap();
    assert_eq!(report.stop, StopReason::MaxError);
    assert!(!report.target_reached);
    assert!(report.max_collapse_error <= 2e-3 * mesh.bbox_diagonal());
    assert!(control.triangle_count() < mesh.triangle_count() && control.triangle_count() > 24);
}

#[test]
fn deterministic_across_thread_counts() {
    let mesh = bumpy(4);
    let run =
        |n| crate::parallel::with_threads(n, || injective(&mesh, &options(300), None).unwrap()).unwrap();
    let (c1, p1, _) = run(1);
    for n in [2, 4] {
        let (c, p, _) = run(n);
        assert_eq!(c, c1);
        assert!(p.points() == p1.points());
    }
}

/// Collapses tested ahead of their turn (side by side, against the mesh before the ones ahead
/// of them are applied) must give exactly the one-at-a-time result: a verdict that an earlier
/// collapse could have changed is tested again. A wide window makes such verdicts common.
#[test]
fn collapses_tested_ahead_give_the_one_at_a_time_result() {
    // A flat shape too: its two sides come within reach of each other's normal-volumes, so
    // collapses far apart on the surface change each other's points.
    let round = bumpy(4);
    let flat: Vec<Vec3> = round.positions().iter().map(|v| Vec3::new(v.x, v.y, 0.08 * v.z)).collect();
    let flat = Mesh::new(flat, round.triangles().to_vec()).unwrap();
    for (mesh, target, guard) in [(&round, 100, None), (&round, 300, Some(1.0)), (&flat, 60, None)] {
        let o = SimplifyOptions { fold_guard: guard, ..options(target) };
        let run = |w| {
            crate::parallel::with_threads(2, || injective_windowed(mesh, &o, None, Some(w)).unwrap()).unwrap()
        };
        let (c1, p1, r1) = run(1);
        for w in [3, 32] {
            let (c, p, r) = run(w);
            assert_eq!(c, c1, "window {w}, target {target}");
            assert!(p.points() == p1.points());
            assert_eq!(
                (r.collapses_tried, r.collapses_applied, r.rejected),
                (r1.collapses_tried, r1.collapses_applied, r1.rejected)
            );
        }
    }
}

#[test]
fn cancellation_returns_cancelled() {
    let mesh = bumpy(4);
    let stop = |f: f32| if f > 0.2 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) };
    match injective(&mesh, &options(100), Some(&stop)) {
        Err(Error::Cancelled) => {}
        other => panic!("expected Cancelled, got {:?}", other.map(|r| r.2)),
    }
    // The final check is 0.8-0.9 of the work: a cancel there is honoured too.
    let late = |f: f32| if f > 0.85 && f < 1.0 { ControlFlow::Break(()) } else { ControlFlow::Continue(()) };
    match injective(&mesh, &options(100), Some(&late)) {
        Err(Error::Cancelled) => {}
        other => panic!("expected Cancelled in the check, got {:?}", other.map(|r| brief(&r.2))),
    }
}

#[test]
fn bad_options_are_rejected_with_reasons() {
    let mesh = bumpy(2);
    let err = |o: SimplifyOptions| match injective(&mesh, &o, None) {
        Err(Error::Option(e)) => e.to_string(),
        other => panic!("expected an option error, got {:?}", other.map(|r| r.2)),
    };
    assert!(err(SimplifyOptions { target_triangles: None, ..options(0) }).contains("target"));
    assert!(
        err(SimplifyOptions { locked_vertices: vec![100_000], ..options(10) })
            .contains("locked_vertices[0] is 100000, out of range")
    );
    let [a, _, _] = mesh.triangles()[0];
    let far = (0..mesh.vertex_count() as u32)
        .find(|&v| !mesh.triangles().iter().any(|t| t.contains(&a) && t.contains(&v)))
        .unwrap();
    assert!(err(SimplifyOptions { locked_edges: vec![[a, far]], ..options(10) }).contains("not an edge"));
    assert!(err(SimplifyOptions { max_error: Some(f64::NAN), ..options(10) }).contains("max_error"));
    assert!(err(SimplifyOptions { min_triangle_quality: 1.0, ..options(10) }).contains("quality"));
    assert!(err(SimplifyOptions { max_normal_deviation_degrees: 0.0, ..options(10) }).contains("deviation"));
    assert!(err(SimplifyOptions { fold_guard: Some(0.0), ..options(10) }).contains("fold_guard"));
    // Plain QEM has no map to guard: the default guard is no error there.
    let plain = SimplifyOptions { injective: false, ..options(10) };
    assert!(plain.check().is_ok() && plain.fold_guard_in_use().is_none());
    assert_eq!(options(10).fold_guard_in_use(), Some(1.0));
}

/// The scans of ../shared/data at the paper's targets and at 1 % of their triangles: the
/// guarantees, checked by an independent parameterisation of the scan over the result. The
/// only violating triangles allowed are the scan's own folds: triangles that already fail the
/// test over the scan itself (face normal against its vertex normals), which no displacement
/// over any control surface can map one-to-one. `guard`: the fold guard. Returns the reports.
fn real_scan(
    name: &str,
    guard: Option<f64>,
    targets: &[usize],
    reachable: &[bool],
    fold_once: f64,
) -> Vec<SimplifyReport> {
    let mut reports = Vec::new();
    let Some(dir) = crate::mesh::io::test_data_dir() else { return reports };
    let (mesh, _) = crate::mesh::io::load(&dir.join(name)).unwrap();
    let own = Param::build(&mesh, &mesh, &ParamOptions::default(), None).unwrap().0;
    let folds = own.check(&mesh, &CheckOptions { fold_samples: 0, ..Default::default() }, None).unwrap();
    for (&target, &reach) in targets.iter().zip(reachable) {
        let o = SimplifyOptions { fold_samples: 100_000, fold_guard: guard, ..options(target) };
        let (control, param, report) = injective(&mesh, &o, None).unwrap();
        eprintln!("{name} -> {target}: {}", brief(&report));
        assert_eq!(report.target_reached, reach, "{name} -> {target}: {}", brief(&report));
        if !reach {
            assert_eq!(report.stop, StopReason::Blocked);
            let r = report.rejected;
            assert!(r.eq10 + r.mapped_flip + r.unmappable + r.fold > 0);
        }
        assert_eq!(report.initial_violations, folds.violations);
        let fresh = definition(&mesh, &control, &param);
        let check = fresh.check(&mesh, &CheckOptions::default(), None).unwrap();
        // Every vertex of a triangle is mapped (the bunny's unreferenced vertices are free).
        assert_eq!(check.triangles_with_unmapped_vertex, 0, "{name}: unmapped vertices");
        let bad = check.triangles_with(0xff);
        assert!(
            bad.iter().all(|&t| folds.flags[t as usize] != 0),
            "{name} -> {target}: violations beyond the scan's own folds: {bad:?}"
        );
        assert!(check.fold.exactly_once_fraction() >= fold_once, "{name}: fold test {:?}", check.fold);
        let t = topology(&control);
        assert_eq!(t.genus, topology(&mesh).genus, "{name}: genus changed");
        assert_eq!(t.non_manifold_edges, 0);
        reports.push(report);
    }
    reports
}

/// Issue 18: the guarantees on a million triangles, checked against the definition: the demo's
/// character scanned at about 1 M triangles, to 10,000 with the default options (the fold guard
/// on). Takes minutes, so it is left out of the suite; `python3 benches/simplify_scale.py
/// --million` runs it (`cargo test --release --lib simplify::tests::a_million_triangles --
/// --ignored --nocapture`).
#[test]
#[ignore]
fn a_million_triangles_to_10000() {
    let (mesh, _) = crate::demo::scan(1_000_000).unwrap();
    assert!(mesh.triangle_count() > 900_000, "{}", mesh.triangle_count());
    let start = std::time::Instant::now();
    let o = SimplifyOptions { fold_samples: 100_000, ..options(10_000) };
    let (control, param, r) = injective(&mesh, &o, None).unwrap();
    eprintln!("{} in {:.1} s (fold test {:?})", brief(&r), start.elapsed().as_secs_f64(), r.check.fold);
    assert!(r.target_reached, "{}", brief(&r));
    let fresh = definition(&mesh, &control, &param);
    let check = fresh.check(&mesh, &CheckOptions::default(), None).unwrap();
    assert_eq!(fresh.report().outside, 0);
    let own = Param::build(&mesh, &mesh, &ParamOptions::default(), None).unwrap().0;
    let folds = own.check(&mesh, &CheckOptions { fold_samples: 0, ..Default::default() }, None).unwrap();
    let bad = check.triangles_with(0xff);
    assert!(bad.iter().all(|&t| folds.flags[t as usize] != 0), "violations beyond the scan's own folds");
    assert!(check.fold.exactly_once_fraction() >= 0.9999, "{:?}", check.fold);
    assert_eq!(topology(&control).genus, topology(&mesh).genus);
}

/// The fold guard's Jacobian, against finite differences of eq 6 itself on random triangles
/// with random unit normals: its corner quadratics give the minimum over the triangle.
#[test]
fn fold_guard_jacobian_matches_finite_differences() {
    use crate::param::mapper::Corners;
    use crate::simplify::remap::folds_within;
    use glam::DVec3;
    let mut seed = 0x5eed_u64;
    let mut unit = || {
        seed = crate::sampling::splitmix(seed);
        crate::sampling::unit(seed) * 2.0 - 1.0
    };
    let (mut folded, mut clear) = (0, 0);
    for _ in 0..300 {
        let v = [DVec3::new(0.0, 0.0, 0.0), DVec3::new(1.0, 0.0, 0.0), DVec3::new(0.2, 1.0, 0.0)]
            .map(|p| p + DVec3::new(unit(), unit(), unit()) * 0.1);
        let n = [0; 3].map(|_| (DVec3::Z + DVec3::new(unit(), unit(), unit()) * 0.8).normalize());
        let c = Corners { v, n };
        let (lo, hi) = (-1.5 * unit().abs(), 1.5 * unit().abs());
        // Sampled: J = det(dx/dalpha, dx/dbeta, dx/dd) by central differences, on a
        // barycentric lattice (corners included) times a fine d grid.
        let h = 1e-6;
        let jac = |a: f64, b: f64, d: f64| {
            let da = (c.point(a + h, b, d) - c.point(a - h, b, d)) / (2.0 * h);
            let db = (c.point(a, b + h, d) - c.point(a, b - h, d)) / (2.0 * h);
            let dd = (c.point(a, b, d + h) - c.point(a, b, d - h)) / (2.0 * h);
            da.cross(db).dot(dd)
        };
        let mut min = f64::INFINITY;
        for i in 0..=8 {
            for j in 0..=8 - i {
                for k in 0..=200 {
                    let d = lo + (hi - lo) * k as f64 / 200.0;
                    min = min.min(jac(i as f64 / 8.0, j as f64 / 8.0, d));
                }
            }
        }
        // Sampling can only miss a fold; a clear margin either way must agree.
        if min < -1e-6 {
            assert!(folds_within(&c, lo, hi), "sampled J {min} but no fold reported");
            folded += 1;
        } else if min > 1e-6 {
            assert!(!folds_within(&c, lo, hi), "sampled J >= {min} but a fold reported");
            clear += 1;
        }
    }
    assert!(folded > 30 && clear > 30, "{folded} folded, {clear} clear: the cases are one-sided");
}

/// The fold guard on a real scan: the statue to 2,000 triangles (about 3 %). Without it some
/// fold-test lines find no crossing that maps back (measured: exactly once 0.99896, none
/// 0.00101 of 100,000); with it the issue's >= 0.9999 holds (measured: 0.99999, one line of
/// 100,000 with none), the target is still reached, and the other guarantees hold.
#[test]
fn fold_guard_makes_the_fold_test_exactly_one() {
    let Some(dir) = crate::mesh::io::test_data_dir() else { return };
    let (mesh, _) = crate::mesh::io::load(&dir.join("nefertiti-lowres.obj")).unwrap();
    let plain = SimplifyOptions { fold_samples: 100_000, fold_guard: None, ..options(2000) };
    let (_, _, r) = injective(&mesh, &plain, None).unwrap();
    assert!(r.target_reached && r.rejected.fold == 0, "{}", brief(&r));
    assert!(
        r.check.fold.exactly_once_fraction() < 0.9999,
        "the unguarded run already holds: {:?}",
        r.check.fold
    );
    let guarded = SimplifyOptions { fold_guard: Some(1.0), ..plain };
    let (control, param, r) = injective(&mesh, &guarded, None).unwrap();
    assert!(r.target_reached && r.rejected.fold > 0, "{}", brief(&r));
    assert_eq!(r.initial_violations, 3);
    let fresh = definition(&mesh, &control, &param);
    let check = fresh.check(&mesh, &CheckOptions::default(), None).unwrap();
    assert!(check.fold.exactly_once_fraction() >= 0.9999, "{:?}", check.fold);
    assert_eq!(fresh.report().outside, 0);
    assert!(check.violations <= r.initial_violations, "violations {}", check.violations);
}

/// Without the fold guard the horse reaches the paper's 504; with it (the default) it stops at
/// 1,000 (measured; it stopped at 1,306 with the band over the whole patch), and the fold test
/// is exactly once on >= 99.99 % of the control (measured 0.99994; the rest lie on the scan's
/// own inverted triangles).
#[test]
fn horse_to_504_with_and_without_the_fold_guard() {
    real_scan("horse.ply", None, &[504], &[true], 0.995);
    for r in real_scan("horse.ply", Some(1.0), &[504], &[false], 0.9999) {
        assert!(r.triangles <= 1000 && r.rejected.fold > 0, "{}", brief(&r));
    }
}

#[test]
fn bunny_with_holes_to_500_and_one_percent() {
    // Lines from the control near the scan's holes can miss the scan: a lower floor.
    real_scan("bun_zipper.ply", None, &[500, 695], &[true, true], 0.99);
}

/// The statue stops above the paper's 84 either way: at 316 without the guard, at 798 with it
/// (measured; 1,146 with the band over the whole patch).
#[test]
fn statue_to_84_is_blocked_with_and_without_the_fold_guard() {
    for r in real_scan("nefertiti-lowres.obj", None, &[84], &[false], 0.99) {
        assert!(r.triangles <= 316, "{}", brief(&r));
    }
    for r in real_scan("nefertiti-lowres.obj", Some(1.0), &[84], &[false], 0.9999) {
        assert!(r.triangles <= 800 && r.rejected.fold > 0, "{}", brief(&r));
    }
}

/// Issue 20 defect 3: NOT_MANIFOLD was documented, but an octahedron with a fin, one with a
/// duplicated triangle and two octahedra sharing a vertex were simplified (OK) and their
/// non-manifold edges or vertex survived into the control mesh.
#[test]
fn non_manifold_input_is_refused_with_the_element() {
    use crate::mesh::topology::tests::octahedron;
    let oct = octahedron();
    let (p, t) = (oct.positions().to_vec(), oct.triangles().to_vec());
    // A fin on edge (0, 2): a third triangle (0, 2, 6).
    let mut fin_p = p.clone();
    fin_p.push(Vec3::new(1.0, 1.0, 0.0));
    let mut fin_t = t.clone();
    fin_t.push([0, 2, 6]);
    // The first face twice.
    let mut dup_t = t.clone();
    dup_t.push(t[0]);
    // Two octahedra sharing vertex 0 (+X): the second is moved by +2X and its -X corner is 0.
    let mut two_p = p.clone();
    two_p.extend(p.iter().map(|&q| q + Vec3::new(2.0, 0.0, 0.0)));
    let remap = |v: u32| if v == 1 { 0 } else { v + 6 };
    let mut two_t = t.clone();
    two_t.extend(t.iter().map(|f| f.map(remap)));
    let cases = [
        (Mesh::new(fin_p, fin_t).unwrap(), "edge (0, 2) is not manifold: used by 3 triangles"),
        (Mesh::new(p.clone(), dup_t).unwrap(), "edge (0, 2) is not manifold: used by 3 triangles"),
        (Mesh::new(two_p, two_t).unwrap(), "vertex 0 is not manifold: its triangles form 2 separate fans"),
    ];
    for (mesh, says) in cases {
        for injective in [true, false] {
            match injective_simplify(&mesh, &SimplifyOptions { injective, ..options(4) }) {
                Err(Error::NotManifold(m)) => assert!(m.contains(says), "{m}"),
                Err(e) => panic!("{says}: {e}"),
                Ok(_) => panic!("{says}: accepted"),
            }
        }
    }
    // The octahedron itself still simplifies.
    assert!(injective_simplify(&oct, &options(6)).is_ok());
}

fn injective_simplify(
    mesh: &Mesh,
    o: &SimplifyOptions,
) -> crate::error::Result<(Mesh, Param, SimplifyReport)> {
    injective(mesh, o, None)
}
