use glam::DVec3;

use super::implicit::{Body, Detail, Proportions};
use super::mesher::{Cull, enclosed_volume, mesh_implicit, mesh_implicit_culled};
use super::*;
use crate::mesh::TopologyReport;
use crate::metro::{MetroOptions, metro};
use crate::parallel::with_threads;
use crate::skin::{Skinning, skin_positions};

fn closed_manifold(t: &TopologyReport) -> bool {
    t.boundary_edges == 0
        && t.non_manifold_edges == 0
        && t.non_manifold_vertices == 0
        && t.consistently_oriented
        && t.closed_components == t.components
}

/// Generalised winding number of the closed mesh around p (1 inside, 0 outside).
fn winding(mesh: &Mesh, p: DVec3) -> f64 {
    crate::skin::auto::winding_number(mesh, p)
}

/// Deterministic points in [lo, hi].
fn points(n: usize, lo: DVec3, hi: DVec3) -> Vec<DVec3> {
    let mut s = 0x1234_5678_u64;
    let mut next = || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n).map(|_| lo + (hi - lo) * DVec3::new(next(), next(), next())).collect()
}

#[test]
fn sphere_is_closed_genus_0_with_accurate_area_and_volume() {
    let r = 0.5;
    let f = |p: DVec3| p.length() - r;
    let mesh = mesh_implicit(&f, DVec3::splat(-0.6), DVec3::splat(0.6), 0.01).unwrap();
    let t = topology(&mesh);
    assert!(closed_manifold(&t), "{t:?}");
    assert_eq!((t.components, t.genus), (1, Some(0)));
    let area = 4.0 * std::f64::consts::PI * r * r;
    let volume = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
    let v = enclosed_volume(&mesh);
    assert!(v > 0.0, "inward orientation: {v}");
    assert!((t.area / area - 1.0).abs() < 0.01, "area {} vs {area}", t.area);
    assert!((v / volume - 1.0).abs() < 0.01, "volume {v} vs {volume}");
    eprintln!(
        "sphere: {} triangles, area error {:.3e}, volume error {:.3e}",
        mesh.triangle_count(),
        t.area / area - 1.0,
        v / volume - 1.0
    );
    // Every vertex is within a small fraction of a cell of the sphere.
    let worst = mesh.positions().iter().map(|p| f(p.as_dvec3()).abs()).fold(0.0, f64::max);
    assert!(worst < 0.001, "{worst}");
    // Normals point outward: each face normal agrees with the radial direction.
    let outward = (0..mesh.triangle_count())
        .filter(|&i| {
            let [a, b, c] = mesh.triangle_f64(i);
            mesh.triangle_cross(i).dot(a + b + c) > 0.0
        })
        .count();
    assert_eq!(outward, mesh.triangle_count());
    // Culling with the exact distance gives the same mesh bit for bit.
    let cull = Cull { distance: &f, lipschitz: 1.0, slack: 0.0 };
    let culled = mesh_implicit_culled(&f, &cull, DVec3::splat(-0.6), DVec3::splat(0.6), 0.01).unwrap();
    assert_eq!(culled, mesh);
}

#[test]
fn torus_has_genus_1() {
    let f = |p: DVec3| {
        let q = DVec3::new(p.x, 0.0, p.z).length() - 0.5;
        (q * q + p.y * p.y).sqrt() - 0.2
    };
    let mesh = mesh_implicit(&f, DVec3::new(-0.8, -0.3, -0.8), DVec3::new(0.8, 0.3, 0.8), 0.02).unwrap();
    let t = topology(&mesh);
    assert!(closed_manifold(&t), "{t:?}");
    assert_eq!((t.components, t.genus), (1, Some(1)));
    assert!(enclosed_volume(&mesh) > 0.0);
}

#[test]
fn exact_zeros_and_clipped_surfaces_stay_closed() {
    // A cube whose faces pass exactly through grid nodes.
    let cube = |p: DVec3| p.abs().max_element() - 0.5;
    let mesh = mesh_implicit(&cube, DVec3::splat(-1.0), DVec3::splat(1.0), 0.25).unwrap();
    let t = topology(&mesh);
    assert!(closed_manifold(&t), "{t:?}");
    assert_eq!((t.components, t.genus), (1, Some(0)));
    // Coarse cells chamfer the cube's edges and corners.
    assert!((0.8..1.0).contains(&enclosed_volume(&mesh)), "{}", enclosed_volume(&mesh));
    assert_eq!(mesh.weld(0.0).unwrap().1.merged_vertices, 0, "coincident vertices");
    // A sphere larger than the box is capped at the box.
    let big = |p: DVec3| p.length() - 2.0;
    let mesh = mesh_implicit(&big, DVec3::splat(-1.0), DVec3::splat(1.0), 0.1).unwrap();
    let t = topology(&mesh);
    assert!(closed_manifold(&t), "{t:?}");
    assert_eq!(t.genus, Some(0));
    assert!(mesh_implicit(&big, DVec3::ZERO, DVec3::ZERO, 0.1).is_err());
    assert!(mesh_implicit(&big, DVec3::ZERO, DVec3::ONE, 0.0).is_err());
}

#[test]
fn distance_bounds_hold() {
    let shape = ScanShape::new();
    let (lo, hi) = shape.body.bounds(0.02);
    let lipschitz = 1.0 + Detail::slope();
    let amplitude = Detail::max_amplitude();
    let mut worst_ratio = 0.0f64;
    let mut worst_body = 0.0f64;
    let mut worst_amplitude = 0.0f64;
    for p in points(20_000, lo, hi) {
        assert!(shape.detail.bands_at(p) <= 1, "wrinkle bands overlap at {p}");
        let q = p + DVec3::new(0.0013, -0.0021, 0.0017);
        let (fp, fq) = (shape.distance(p), shape.distance(q));
        worst_ratio = worst_ratio.max((fp - fq).abs() / (p - q).length());
        let body = shape.body.distance(p);
        worst_body = worst_body.max((body - shape.body.distance(q)).abs() / (p - q).length());
        worst_amplitude = worst_amplitude.max((fp - body).abs());
    }
    assert!(worst_ratio <= lipschitz, "{worst_ratio} > {lipschitz}");
    assert!(worst_body <= 1.0 + 1e-9, "{worst_body}");
    assert!(worst_amplitude <= amplitude && worst_amplitude > 0.5 * amplitude, "{worst_amplitude}");
}

#[test]
fn demo_character_is_valid() {
    let start = std::time::Instant::now();
    let c = character(&DemoOptions { scan_triangles: 60_000 }).unwrap();
    let seconds = start.elapsed().as_secs_f64();
    let (ts, tg) = (topology(&c.scan), topology(&c.generic));
    for t in [&ts, &tg] {
        assert!(closed_manifold(t), "{t:?}");
        assert_eq!((t.components, t.genus), (1, Some(0)));
    }
    let n = c.scan.triangle_count() as f64;
    assert!((n / 60_000.0 - 1.0).abs() < 0.1, "{n} scan triangles");
    assert!((2_000..=3_000).contains(&c.generic.triangle_count()), "{}", c.generic.triangle_count());
    for (t, what) in [(&ts, "scan"), (&tg, "generic")] {
        let height = t.bbox_max.y - t.bbox_min.y;
        assert!((1.70..1.80).contains(&height), "{what} height {height}");
        assert!(t.bbox_min.y.abs() < 0.01, "{what} feet at {}", t.bbox_min.y);
    }
    // The detail is millimetres; the scan differs from the generic model by its proportions.
    assert!((0.002..0.006).contains(&c.report.detail_max), "{}", c.report.detail_max);
    assert!((0.0005..0.003).contains(&c.report.detail_rms), "{}", c.report.detail_rms);
    let options =
        MetroOptions { face_samples: Some(50_000), edge_samples: Some(0), ..MetroOptions::default() };
    let m = metro(&c.scan, &c.generic, &options, None).unwrap();
    assert!(m.hausdorff < 0.15 && m.hausdorff > 0.03, "{m:?}");
    assert!(m.forward.mean < 0.03 && m.backward.mean < 0.03, "{m:?}");
    // Skeleton inside the generic model, weights per vertex.
    assert!((15..=19).contains(&c.skeleton.len()));
    assert_eq!(c.weights.len(), c.generic.vertex_count());
    for (j, w) in c.skeleton.bind_world().iter().enumerate() {
        let wn = winding(&c.generic, w.translation);
        assert!(wn > 0.5, "joint {} at {} has winding {wn}", c.skeleton.joints()[j].name, w.translation);
    }
    // The walk: valid, looping, 1 s at 30 fps; a mid-gait frame moves the feet.
    c.walk.check(&c.skeleton).unwrap();
    assert_eq!(c.walk.frames.len(), 31);
    assert_eq!(c.walk.frames[0], c.walk.frames[30]);
    assert!((c.walk.duration() - 1.0).abs() < 1e-12);
    let bind = c.skeleton.bind_pose();
    let root = c.skeleton.find("hips").unwrap();
    for f in &c.walk.frames {
        assert_eq!(
            (f.translations[root].x, f.translations[root].z),
            (bind.translations[root].x, bind.translations[root].z)
        );
    }
    let rest = c.generic.positions();
    let posed =
        skin_positions(&c.skeleton, &c.weights, rest, &c.walk.frames[7], Skinning::LinearBlend).unwrap();
    assert!(posed.iter().all(|p| p.is_finite()));
    let foot_motion = rest
        .iter()
        .zip(&posed)
        .filter(|(r, _)| r.y < 0.08)
        .map(|(r, p)| (r.as_dvec3() - *p).length())
        .fold(0.0, f64::max);
    assert!(foot_motion > 0.1, "feet moved {foot_motion}");
    let head_motion = rest
        .iter()
        .zip(&posed)
        .filter(|(r, _)| r.y > 1.6)
        .map(|(r, p)| (r.as_dvec3() - *p).length())
        .fold(0.0, f64::max);
    assert!(head_motion < 0.1, "head moved {head_motion}");
    eprintln!("heat: {:?}", c.report.heat);
    eprintln!(
        "demo 60K: {seconds:.2} s (scan {:.2} s, generic {:.2} s, weights {:.2} s); scan {} tris cell {:.4} m, zero-area {}, height {:.3}; generic {} tris (meshed {}), height {:.3}; detail max {:.4} rms {:.4}; metro scan->generic mean {:.4} max {:.4}, generic->scan mean {:.4} max {:.4}; feet moved {foot_motion:.3}",
        c.report.scan_seconds,
        c.report.generic_seconds,
        c.report.weights_seconds,
        c.scan.triangle_count(),
        c.report.scan_cell,
        ts.zero_area_triangles,
        ts.bbox_max.y - ts.bbox_min.y,
        c.generic.triangle_count(),
        c.report.generic_meshed_triangles,
        tg.bbox_max.y - tg.bbox_min.y,
        c.report.detail_max,
        c.report.detail_rms,
        m.forward.mean,
        m.forward.max,
        m.backward.mean,
        m.backward.max,
    );
}

#[test]
fn scan_is_identical_whatever_the_thread_count() {
    let one = with_threads(1, || scan(60_000)).unwrap().unwrap();
    let two = with_threads(2, || scan(60_000)).unwrap().unwrap();
    assert_eq!(one.1.to_bits(), two.1.to_bits());
    assert_eq!(one.0, two.0);
    let one = with_threads(1, generic).unwrap().unwrap();
    let two = with_threads(2, generic).unwrap().unwrap();
    assert_eq!(one.1, two.1);
}

#[test]
#[ignore]
fn scan_triangles_by_cell() {
    let shape = ScanShape::new();
    for cell in [0.03, 0.012, 0.0071] {
        let t = std::time::Instant::now();
        let m = shape.mesh(cell).unwrap();
        eprintln!("cell {cell}: scan {} tris ({:.2} s)", m.triangle_count(), t.elapsed().as_secs_f64());
    }
    for n in [20_000, 1_000_000] {
        let (m, cell) = scan(n).unwrap();
        let t = topology(&m);
        eprintln!(
            "target {n}: {} tris, cell {cell:.4}, genus {:?}, components {}",
            m.triangle_count(),
            t.genus,
            t.components
        );
    }
}

#[test]
fn generic_and_scan_proportions_differ() {
    let (g, s) = (Body::new(&Proportions::generic()), Body::new(&Proportions::scanned()));
    let at = |b: &Body, name: &str| b.joints.iter().find(|j| j.name == name).unwrap().position;
    assert!(at(&s, "left_shoulder").x / at(&g, "left_shoulder").x > 1.07);
    assert!(at(&s, "left_hip").y > at(&g, "left_hip").y + 0.03);
    assert!(at(&s, "left_wrist").y > at(&g, "left_wrist").y + 0.05);
}

/// The default 300K character: timings and topology, and pictures in the temp directory
/// (`cargo test --release --lib demo::tests::default_character -- --ignored --nocapture`).
#[test]
#[ignore]
fn default_character() {
    use crate::render::{View, render};
    let start = std::time::Instant::now();
    let c = character(&DemoOptions::default()).unwrap();
    let seconds = start.elapsed().as_secs_f64();
    let t = topology(&c.scan);
    assert!(closed_manifold(&t) && t.components == 1 && t.genus == Some(0), "{t:?}");
    eprintln!(
        "demo 300K: {seconds:.2} s (scan {:.2} s, generic {:.2} s, weights {:.2} s); scan {} tris, cell {:.4} m, zero-area {}; detail max {:.4} rms {:.4}",
        c.report.scan_seconds,
        c.report.generic_seconds,
        c.report.weights_seconds,
        c.scan.triangle_count(),
        c.report.scan_cell,
        t.zero_area_triangles,
        c.report.detail_max,
        c.report.detail_rms
    );
    let dir = std::env::temp_dir();
    let front = View { direction: DVec3::new(0.3, 0.15, 1.0), ..View::default() };
    render(&c.scan, None, &front, 600, 800).unwrap().save_png(&dir.join("demo_scan.png")).unwrap();
    render(&c.generic, None, &front, 600, 800).unwrap().save_png(&dir.join("demo_generic.png")).unwrap();
    let posed = skin_positions(
        &c.skeleton,
        &c.weights,
        c.generic.positions(),
        &c.walk.frames[7],
        Skinning::LinearBlend,
    )
    .unwrap();
    let posed =
        Mesh::new(posed.iter().map(|p| p.as_vec3()).collect(), c.generic.triangles().to_vec()).unwrap();
    let side = View { direction: DVec3::new(1.0, 0.1, 0.2), ..View::default() };
    render(&posed, None, &side, 600, 800).unwrap().save_png(&dir.join("demo_walk7.png")).unwrap();
}
