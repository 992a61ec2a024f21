use super::*;
use glam::Vec3;

/// An icosphere of radius r subdivided `levels` times ([`crate::test_fixtures::icosphere_parts`]).
pub(crate) fn icosphere(levels: u32, r: f32) -> Mesh {
    let (p, f) = crate::test_fixtures::icosphere_parts(levels);
    Mesh::new(p.into_iter().map(|v| v * r).collect(), f).unwrap()
}

pub(crate) fn bumpy(levels: u32) -> Mesh {
    let s = icosphere(levels, 1.0);
    let p = s
        .positions()
        .iter()
        .map(|v| *v * (1.0 + 0.05 * (7.0 * v.x).sin() * (5.0 * v.y).cos() + 0.03 * (9.0 * v.z).sin()))
        .collect();
    Mesh::new(p, s.triangles().to_vec()).unwrap()
}

#[test]
fn bumpy_sphere_maps_completely_and_round_trips_exactly() {
    let control = icosphere(1, 1.0);
    let detail = bumpy(4);
    let (param, report) = Param::build(&control, &detail, &ParamOptions::default(), None).unwrap();
    assert_eq!(report.mapped, detail.vertex_count());
    assert_eq!(report.outside, 0);
    let rebuilt = param.rebuild(&control).unwrap();
    let diag = detail.bbox_diagonal();
    let max_err =
        rebuilt.iter().zip(detail.positions()).map(|(r, p)| r.distance(p.as_dvec3())).fold(0.0f64, f64::max);
    assert!(max_err <= 1e-9 * diag, "round trip error {max_err}");
    for p in param.points() {
        let g = 1.0 - p.alpha - p.beta;
        assert!(p.alpha >= -1e-9 && p.beta >= -1e-9 && g >= -1e-9);
    }
    assert!(report.max_abs_d < 0.2 && report.mean_abs_d > 0.0);
}

#[test]
fn points_on_shared_edges_and_vertices_map() {
    let control = icosphere(1, 1.0);
    // The control's own vertices and edge midpoints, pushed out along the normal.
    let n = control.vertex_normals();
    let mut pts: Vec<DVec3> =
        control.positions().iter().zip(&n).map(|(p, n)| p.as_dvec3() + *n * 0.01).collect();
    for t in control.triangles() {
        let (a, b) = (control.position_f64(t[0]), control.position_f64(t[1]));
        pts.push((a + b) * 0.5);
    }
    let (param, report) = Param::build_points(&control, &pts, &ParamOptions::default(), None).unwrap();
    assert_eq!(report.outside, 0);
    for (i, p) in param.points().iter().take(control.vertex_count()).enumerate() {
        assert!((p.d - 0.01).abs() < 1e-9, "vertex {i}: d = {}", p.d);
    }
}

#[test]
fn far_points_fall_back_and_are_counted() {
    let control = icosphere(1, 1.0);
    let pts = [DVec3::new(0.0, 0.0, 5.0), DVec3::new(0.0, 0.0, 1.05)];
    let (param, report) = Param::build_points(
        &control,
        &pts,
        &ParamOptions { max_abs_d: Some(0.5), ..Default::default() },
        None,
    )
    .unwrap();
    assert_eq!((report.mapped, report.outside), (1, 1));
    assert_eq!(param.points()[0].status, PointStatus::Outside);
    // The fallback rebuilds on the line through the closest point along the normal.
    let r = param.rebuild(&control).unwrap();
    assert!(r[0].x.abs() < 1e-6 && r[0].y.abs() < 1e-6 && r[0].z > 1.0);
    assert!((r[1] - pts[1]).length() < 1e-12);
}

#[test]
fn rebuild_follows_a_deformed_control_and_checks_topology() {
    let control = icosphere(1, 1.0);
    let detail = bumpy(3);
    let (param, _) = Param::build(&control, &detail, &ParamOptions::default(), None).unwrap();
    // Scale the control by 2: the rebuilt detail scales about the origin too (normals are
    // unchanged by a uniform scale, positions double, offsets d stay in absolute units).
    let scaled =
        Mesh::new(control.positions().iter().map(|p| *p * 2.0).collect(), control.triangles().to_vec())
            .unwrap();
    let r = param.rebuild(&scaled).unwrap();
    for ((q, p), pp) in r.iter().zip(detail.positions()).zip(param.points()) {
        let expected = control_corners(&scaled)[pp.triangle as usize].point(pp.alpha, pp.beta, pp.d);
        assert!((*q - expected).length() < 1e-12);
        assert!(q.length() > 1.5 * p.length() as f64);
    }
    let other = icosphere(0, 1.0);
    assert!(matches!(param.rebuild(&other), Err(Error::InvalidArgument(_))));
}

#[test]
fn deterministic_across_thread_counts() {
    let control = icosphere(1, 1.0);
    let detail = bumpy(3);
    let run = |n: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
        pool.install(|| Param::build(&control, &detail, &ParamOptions::default(), None).unwrap())
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(4));
}

/// Every (r, alpha, beta, d) by trying every triangle: the definition the seeded search must
/// reproduce exactly.
fn brute_force(control: &Mesh, x: DVec3, limit: f64, tol: f64) -> Option<PointParam> {
    let corners = control_corners(control);
    let mut best: Option<PointParam> = None;
    for (t, c) in corners.iter().enumerate() {
        mapper::solve_triangle(x, c, limit, limit, tol, |alpha, beta, d| {
            if best.is_none_or(|b| d.abs() < b.d.abs()) {
                best = Some(PointParam { triangle: t as u32, alpha, beta, d, status: PointStatus::Mapped });
            }
        });
    }
    best
}

#[test]
fn seeded_search_equals_the_exhaustive_definition() {
    // A bumpy, concave-in-places control and points around it at many heights, in an order
    // that makes seeds both good and bad.
    let control = bumpy(1);
    let mut pts: Vec<DVec3> = bumpy(3).positions().iter().map(|p| p.as_dvec3() * 1.02).collect();
    let mut s = 7u64;
    for _ in 0..1500 {
        s = crate::sampling::splitmix(s);
        let dir = DVec3::new(
            crate::sampling::unit(s) - 0.5,
            crate::sampling::unit(s ^ 1) - 0.5,
            crate::sampling::unit(s ^ 2) - 0.5,
        );
        pts.push(dir.normalize_or_zero() * (0.3 + 1.5 * crate::sampling::unit(s ^ 3)));
    }
    let options = ParamOptions { max_abs_d: Some(0.5), ..Default::default() };
    let (param, report) = Param::build_points(&control, &pts, &options, None).unwrap();
    assert!(report.outside > 0 && report.mapped > 1000, "{report:?}");
    for (x, p) in pts.iter().zip(param.points()) {
        match brute_force(&control, *x, 0.5, 1e-9) {
            Some(b) => assert_eq!(*p, b, "at {x}"),
            None => assert_eq!(p.status, PointStatus::Outside, "at {x}"),
        }
    }
}

/// A flat n x n grid control on [0,1]^2 at z = 0, normals +z.
fn flat_grid(n: u32) -> Mesh {
    crate::metro::tests::grid(n, |_, _| 0.0)
}

/// A sheet swept along y over [y0, y1] from a curve in the xz-plane.
fn swept_sheet(curve: &[(f64, f64)], rows: u32, y0: f64, y1: f64) -> Mesh {
    let m = curve.len() as u32;
    let mut p = Vec::new();
    for j in 0..=rows {
        let y = y0 + (y1 - y0) * j as f64 / rows as f64;
        p.extend(curve.iter().map(|&(x, z)| Vec3::new(x as f32, y as f32, z as f32)));
    }
    let mut t = Vec::new();
    for j in 0..rows {
        for i in 0..m - 1 {
            let (a, b, c, d) = (j * m + i, j * m + i + 1, (j + 1) * m + i + 1, (j + 1) * m + i);
            t.push([a, b, c]);
            t.push([a, c, d]);
        }
    }
    Mesh::new(p, t).unwrap()
}

/// The S profile in the xz-plane: three straight runs (20 segments each) joined by half-circle
/// turns (16 segments, an even count, so no segment is exactly vertical).
fn s_curve() -> Vec<(f64, f64)> {
    let mut c = Vec::new();
    let run = |c: &mut Vec<(f64, f64)>, x0: f64, x1: f64, z: f64| {
        for k in 0..20 {
            c.push((x0 + (x1 - x0) * k as f64 / 20.0, z));
        }
    };
    let turn = |c: &mut Vec<(f64, f64)>, cx: f64, cz: f64, right: bool| {
        for k in 0..16 {
            let a = -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * k as f64 / 16.0;
            let x = if right { cx + 0.05 * a.cos() } else { cx - 0.05 * a.cos() };
            c.push((x, cz + 0.05 * a.sin()));
        }
    };
    run(&mut c, 0.1, 0.7, 0.10);
    turn(&mut c, 0.7, 0.15, true);
    run(&mut c, 0.7, 0.3, 0.20);
    turn(&mut c, 0.3, 0.25, false);
    run(&mut c, 0.3, 0.9, 0.30);
    c.push((0.9, 0.30));
    c
}

#[test]
fn bumpy_sphere_is_injective_and_single_valued() {
    let control = icosphere(1, 1.0);
    let detail = bumpy(4);
    let (param, _) = Param::build(&control, &detail, &ParamOptions::default(), None).unwrap();
    let check =
        param.check(&detail, &CheckOptions { fold_samples: 20_000, ..Default::default() }, None).unwrap();
    assert_eq!(check.eq10_violations, 0);
    assert_eq!(check.flipped, 0);
    assert_eq!(check.triangles_with_unmapped_vertex, 0);
    assert_eq!(check.violations, 0);
    assert_eq!(check.fold.samples, 20_000);
    assert_eq!(check.fold.exactly_once, 20_000, "{:?}", check.fold);
    assert!(check.roundtrip_max_error <= 1e-9 * detail.bbox_diagonal());
    // fold_samples = 0 skips the fold test and leaves the per-triangle flags as they were.
    let c = param.check(&detail, &CheckOptions { fold_samples: 0, ..Default::default() }, None).unwrap();
    assert_eq!(c.fold, FoldStats::default());
    assert_eq!(c.flags, check.flags);
}

#[test]
fn s_sheet_overhang_passes_eq10_but_not_the_flip_and_fold_tests() {
    let control = flat_grid(4);
    let detail = swept_sheet(&s_curve(), 40, 0.1, 0.9);
    let (param, report) = Param::build(&control, &detail, &ParamOptions::default(), None).unwrap();
    assert_eq!(report.outside, 0);
    let check =
        param.check(&detail, &CheckOptions { fold_samples: 20_000, ..Default::default() }, None).unwrap();
    // Parallel normals: the mapping is an orthogonal projection, and eq 10 reduces to n_z^2.
    assert_eq!(check.eq10_violations, 0);
    // The middle layer (and half of each turn) lands upside down.
    let tris = detail.triangle_count();
    assert!(check.flipped > tris / 4 && check.flipped < tris / 2, "{} of {tris}", check.flipped);
    assert_eq!(check.violations, check.flipped);
    assert_eq!(check.triangles_with(TriangleFlags::FLIPPED).len(), check.flipped);
    // Three layers over x in [0.3, 0.7] (plus the turns), y in [0.1, 0.9]: about 0.32 + 0.08
    // of the unit control; one layer elsewhere under the sheet; nothing outside it.
    let f = check.fold;
    assert!((0.33..0.45).contains(&f.multiple_fraction()), "{f:?}");
    assert!(f.exactly_once_fraction() > 0.15 && f.none_fraction() > 0.2, "{f:?}");
    assert_eq!(f.exactly_once + f.none + f.multiple, f.samples);
}

#[test]
fn the_fold_test_counts_the_same_over_a_clustered_tree() {
    // Few samples over many triangles take the clustered tree; forced both ways, the counts and
    // the failing control triangles are the same, on an overhang (none, once and more) and on
    // a bumpy sphere (once nearly everywhere).
    let cases = [(flat_grid(4), swept_sheet(&s_curve(), 40, 0.1, 0.9)), (icosphere(1, 1.0), bumpy(4))];
    for (control, detail) in cases {
        let (param, _) = Param::build(&control, &detail, &ParamOptions::default(), None).unwrap();
        let samples = (detail.triangle_count() / 20) as u64;
        let options = CheckOptions { fold_samples: samples, ..Default::default() };
        let tracker = crate::progress::Tracker::new(None, samples);
        let single =
            param.fold_test_over(&crate::spatial::TriangleBvh::from_mesh(&detail), &options, &tracker);
        let clustered = param.fold_test_over(&super::check::fold_tree(&detail, samples), &options, &tracker);
        let (single, clustered) = (single.unwrap(), clustered.unwrap());
        assert_eq!(single, clustered);
        assert_eq!(single.0.samples, samples);
        assert!(single.0.exactly_once > 0 && single.0.crossings >= single.0.exactly_once, "{:?}", single.0);
        // The check itself takes the clustered tree here and gives the same.
        assert_eq!(param.check(&detail, &options, None).unwrap().fold, single.0);
    }
    let (control, detail) = (flat_grid(4), swept_sheet(&s_curve(), 40, 0.1, 0.9));
    let (param, _) = Param::build(&control, &detail, &ParamOptions::default(), None).unwrap();
    let options = CheckOptions { fold_samples: (detail.triangle_count() / 20) as u64, ..Default::default() };
    let f = param.check(&detail, &options, None).unwrap().fold;
    assert!(f.multiple > 0 && f.none > 0, "the overhang has every outcome: {f:?}");
}

/// A thin fin of height `fin` rising from a V-shaped valley (faces at 30 degrees), as a sheet
/// swept along y, with two controls: the coarse valley alone (its normals converge over the
/// fin), and the same profile at half resolution (a control that follows the fold).
fn valley_with_fin(fin: f64) -> (Mesh, Mesh, Mesh) {
    let s = 30f64.to_radians().tan();
    let mut p = Vec::new();
    for y in [0.0f32, 0.5, 1.0] {
        for x in [-1.0f32, 0.0, 1.0] {
            p.push(Vec3::new(x, y, (x.abs() as f64 * s) as f32));
        }
    }
    let t = vec![[0, 1, 4], [0, 4, 3], [1, 2, 4], [2, 5, 4], [3, 4, 7], [3, 7, 6], [4, 5, 7], [5, 8, 7]];
    let coarse = Mesh::new(p, t).unwrap();
    let mut curve = Vec::new();
    let w = 0.02;
    for k in 0..=40 {
        let x = -1.0 + (1.0 - w) * k as f64 / 40.0;
        curve.push((x * 0.95, x.abs() * s + 0.05));
    }
    for k in 1..40 {
        curve.push((-w * 0.95, w * s + 0.05 + fin * k as f64 / 40.0));
    }
    for k in 0..=8 {
        let a = std::f64::consts::PI * (1.0 - k as f64 / 8.0);
        curve.push((w * 0.95 * a.cos(), w * s + 0.05 + fin + w * a.sin()));
    }
    for k in (1..40).rev() {
        curve.push((w * 0.95, w * s + 0.05 + fin * k as f64 / 40.0));
    }
    for k in 0..=40 {
        let x = w + (1.0 - w) * k as f64 / 40.0;
        curve.push((x * 0.95, x * s + 0.05));
    }
    let detail = swept_sheet(&curve, 20, 0.05, 0.95);
    let half: Vec<(f64, f64)> =
        curve.iter().step_by(2).copied().chain(std::iter::once(*curve.last().unwrap())).collect();
    let following = swept_sheet(&half, 4, 0.0, 1.0);
    (coarse, following, detail)
}

#[test]
fn a_control_too_coarse_for_a_deep_fold_reports_violations() {
    let options = ParamOptions { max_abs_d: Some(5.0), ..Default::default() };
    let fold_options = CheckOptions { fold_samples: 20_000, ..Default::default() };
    let (coarse, following, detail) = valley_with_fin(1.5);
    // Over the coarse valley the fin's walls are nearly parallel to converging normals: they
    // land flipped, and lines from the valley cross the fin more than once.
    let (param, report) = Param::build(&coarse, &detail, &options, None).unwrap();
    assert_eq!(report.outside, 0);
    let check = param.check(&detail, &fold_options, None).unwrap();
    let walls = 2 * 39 * 2 * 20;
    assert!(check.flipped >= walls / 2 && check.violations >= check.flipped, "flipped {}", check.flipped);
    assert!(check.fold.multiple > 0, "{:?}", check.fold);
    // A control that follows the fold maps it injectively.
    let (param, report) = Param::build(&following, &detail, &options, None).unwrap();
    assert_eq!(report.outside, 0);
    let check = param.check(&detail, &fold_options, None).unwrap();
    assert_eq!((check.violations, check.fold.multiple), (0, 0), "{:?}", check.fold);
}

fn twist(p: Vec3, k: f32) -> Vec3 {
    let (s, c) = (k * p.z).sin_cos();
    Vec3::new(c * p.x - s * p.y, s * p.x + c * p.y, p.z)
}

#[test]
fn twisting_the_control_carries_the_detail_smoothly_and_boundedly() {
    let control = icosphere(2, 1.0);
    let detail = bumpy(4);
    let (param, report) = Param::build(&control, &detail, &ParamOptions::default(), None).unwrap();
    assert_eq!(report.outside, 0);
    let k = 0.8;
    let twisted =
        Mesh::new(control.positions().iter().map(|&p| twist(p, k)).collect(), control.triangles().to_vec())
            .unwrap();
    let rebuilt = param.rebuild(&twisted).unwrap();
    // Bound: x = sum w_i (v_i + d n_i) with convex w, so |x' - x| <= max_i |v_i' - v_i| + |d| max_i
    // |n_i' - n_i| over the vertices of x's own triangle.
    let (n0, n1) = (control.vertex_normals(), twisted.vertex_normals());
    for ((x, r), p) in detail.positions().iter().zip(&rebuilt).zip(param.points()) {
        let tri = control.triangles()[p.triangle as usize];
        let dv = tri
            .iter()
            .map(|&v| control.position_f64(v).distance(twisted.position_f64(v)))
            .fold(0.0, f64::max);
        let dn = tri.iter().map(|&v| n0[v as usize].distance(n1[v as usize])).fold(0.0, f64::max);
        let moved = r.distance(x.as_dvec3());
        assert!(moved <= dv + p.d.abs() * dn + 1e-9, "moved {moved} > bound {}", dv + p.d.abs() * dn);
    }
    // It follows the twist: close to twisting the detail itself, and no triangle turns over.
    let analytic: Vec<DVec3> = detail.positions().iter().map(|&p| twist(p, k).as_dvec3()).collect();
    let n = rebuilt.len() as f64;
    let mean_gap = rebuilt.iter().zip(&analytic).map(|(a, b)| a.distance(*b)).sum::<f64>() / n;
    let mean_motion =
        detail.positions().iter().zip(&analytic).map(|(a, b)| a.as_dvec3().distance(*b)).sum::<f64>() / n;
    assert!(mean_gap < 0.05 * mean_motion, "gap {mean_gap} vs motion {mean_motion}");
    for &[a, b, c] in detail.triangles() {
        let (a, b, c) = (a as usize, b as usize, c as usize);
        let nr = (rebuilt[b] - rebuilt[a]).cross(rebuilt[c] - rebuilt[a]);
        let na = (analytic[b] - analytic[a]).cross(analytic[c] - analytic[a]);
        assert!(nr.dot(na) > 0.0);
    }
    // Same triangles, so the rebuilt surface stays closed and manifold.
    let out = Mesh::new(rebuilt.iter().map(|p| p.as_vec3()).collect(), detail.triangles().to_vec()).unwrap();
    let topo = crate::mesh::topology::topology(&out);
    assert_eq!((topo.boundary_edges, topo.non_manifold_edges), (0, 0));
}

#[test]
fn lmp_files_round_trip_and_reject_corruption() {
    let control = icosphere(1, 1.0);
    let detail = bumpy(2);
    let (param, _) = Param::build(&control, &detail, &ParamOptions::default(), None).unwrap();
    let bytes = param.to_bytes();
    assert_eq!(&bytes[..8], b"LMPARAM\0");
    assert_eq!(Param::from_bytes(&bytes, "mem").unwrap(), param);
    let dir = std::env::temp_dir().join(format!("lm-param-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("p.lmp");
    param.save(&path).unwrap();
    assert_eq!(Param::load(&path).unwrap(), param);
    let parse = |b: &[u8]| match Param::from_bytes(b, "mem") {
        Err(Error::Parse { location, .. }) => location,
        other => panic!("expected a parse error, got {other:?}"),
    };
    assert_eq!(parse(&bytes[..bytes.len() - 1]), "header");
    assert_eq!(parse(&bytes[..20]), "header");
    let mut flipped = bytes.clone();
    flipped[100] ^= 1;
    assert_eq!(parse(&flipped), "checksum");
    let mut magic = bytes.clone();
    magic[0] = b'X';
    assert_eq!(parse(&magic), "header");
    assert!(matches!(Param::load(dir.join("missing.lmp")), Err(Error::Io { .. })));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Issue 20 defect 4: a file with a correct hash but alpha = 2, -5 or 1e300, beta = -1e308, or
/// d = 10x the envelope or 1e300 for a mapped point loaded OK and rebuilt to Inf. Each is a
/// parse error naming the point.
#[test]
fn lmp_values_out_of_range_are_parse_errors() {
    let control = icosphere(1, 1.0);
    let detail = bumpy(2);
    let (param, _) = Param::build(&control, &detail, &ParamOptions::default(), None).unwrap();
    let i = param.points.iter().position(|p| p.status == PointStatus::Mapped).unwrap();
    let envelope = param.max_abs_d;
    type Edit = Box<dyn Fn(&mut PointParam)>;
    let edits: [(&str, Edit); 8] = [
        ("alpha 2", Box::new(|p| p.alpha = 2.0)),
        ("alpha -5", Box::new(|p| p.alpha = -5.0)),
        ("alpha 1e300", Box::new(|p| p.alpha = 1e300)),
        ("beta -1e308", Box::new(|p| p.beta = -1e308)),
        ("d 10x", Box::new(move |p| p.d = 10.0 * envelope)),
        ("d 1e300", Box::new(|p| p.d = 1e300)),
        (
            "outside d 1e300",
            Box::new(|p| {
                p.status = PointStatus::Outside;
                p.d = 1e300;
            }),
        ),
        (
            "outside alpha 2",
            Box::new(|p| {
                p.status = PointStatus::Outside;
                p.alpha = 2.0;
            }),
        ),
    ];
    for (what, edit) in edits {
        let mut bad = param.clone();
        edit(&mut bad.points[i]);
        match Param::from_bytes(&bad.to_bytes(), "mem") {
            Err(Error::Parse { location, message, .. }) => {
                assert_eq!(location, format!("point {i}"), "{what}: {message}")
            }
            other => panic!("{what}: expected a parse error, got {other:?}"),
        }
    }
    // In range: the envelope's edge and an Outside point far (but representably) away load.
    let mut edge = param.clone();
    edge.points[i].d = envelope;
    assert!(Param::from_bytes(&edge.to_bytes(), "mem").is_ok());
    let mut far = param.clone();
    far.points[i].status = PointStatus::Outside;
    far.points[i].d = 1e6;
    assert!(Param::from_bytes(&far.to_bytes(), "mem").is_ok());
}
