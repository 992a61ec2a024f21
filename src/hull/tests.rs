//! The visual hull against shapes whose silhouettes the tests render themselves: containment of
//! the true surface, convergence of the volume, reprojection, manifoldness by an independent
//! edge count, the octree against per-voxel brute force, the rig file and its errors.

use std::collections::HashMap;
use std::path::PathBuf;

use glam::DVec3;
use rayon::prelude::*;

use super::testdata::{PAPER_RIG, render_silhouettes, rig_around, ring};
use super::*;
use crate::demo::mesher::{enclosed_volume, mesh_implicit};
use crate::progress::Tracker;

const SIZE: u32 = 400;

fn sphere() -> Mesh {
    mesh_implicit(&|p: DVec3| p.length() - 0.5, DVec3::splat(-0.6), DVec3::splat(0.6), 0.02).unwrap()
}

/// Two ellipsoids in a cross (the union is not convex: the hull differs from the shape).
fn ellipsoids() -> Mesh {
    let e = |p: DVec3, r: DVec3| (p / r).length() - 1.0;
    let f = |p: DVec3| {
        e(p, DVec3::new(0.6, 0.2, 0.25)).min(e(p - DVec3::new(0.1, 0.2, 0.0), DVec3::new(0.2, 0.5, 0.2)))
    };
    mesh_implicit(&f, DVec3::splat(-0.8), DVec3::splat(0.8), 0.02).unwrap()
}

fn torus() -> Mesh {
    let f = |p: DVec3| DVec3::new((p.x * p.x + p.z * p.z).sqrt() - 0.4, p.y, 0.0).length() - 0.15;
    mesh_implicit(&f, DVec3::splat(-0.7), DVec3::splat(0.7), 0.02).unwrap()
}

fn views_of(mesh: &Mesh, angles: &[(f64, f64)]) -> (Vec<Camera>, Vec<Silhouette>) {
    let cameras = rig_around(mesh, angles, SIZE, SIZE);
    let silhouettes = render_silhouettes(mesh, &cameras, SIZE, SIZE).unwrap();
    (cameras, silhouettes)
}

fn hull(cameras: &[Camera], silhouettes: &[Silhouette], resolution: u32) -> (Mesh, HullReport) {
    let options = HullOptions { resolution, ..HullOptions::default() };
    visual_hull(cameras, silhouettes, &options, None).unwrap()
}

/// Independent check: every directed edge once and its reverse once (closed, manifold at the
/// edges, consistently oriented), no vertex with two fans, and a positive enclosed volume.
fn assert_closed_manifold_oriented(mesh: &Mesh) {
    let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
    for t in mesh.triangles() {
        for c in 0..3 {
            *directed.entry((t[c], t[(c + 1) % 3])).or_default() += 1;
        }
    }
    for (&(a, b), &n) in &directed {
        assert_eq!(n, 1, "directed edge {a}->{b} used {n} times");
        assert_eq!(directed.get(&(b, a)), Some(&1), "edge {a}->{b} has no opposite");
    }
    // Vertex links: the triangles around a vertex form one cycle.
    let mut next: HashMap<u32, HashMap<u32, u32>> = HashMap::new();
    for t in mesh.triangles() {
        for c in 0..3 {
            next.entry(t[c]).or_default().insert(t[(c + 1) % 3], t[(c + 2) % 3]);
        }
    }
    for (v, link) in &next {
        let start = *link.keys().next().unwrap();
        let (mut at, mut steps) = (start, 0);
        loop {
            at = link[&at];
            steps += 1;
            if at == start {
                break;
            }
            assert!(steps <= link.len(), "vertex {v}'s link is not a cycle");
        }
        assert_eq!(steps, link.len(), "vertex {v} has {} fans", link.len() as f64 / steps as f64);
    }
    assert!(enclosed_volume(mesh) > 0.0, "the mesh is inward oriented");
}

/// Whether `p` is inside the closed mesh: crossings of a ray in a fixed generic direction.
fn inside_mesh(mesh: &Mesh, p: DVec3) -> bool {
    let d = DVec3::new(0.5377, 0.7243, 0.4312).normalize();
    let mut crossings = 0;
    for t in 0..mesh.triangle_count() {
        let [a, b, c] = mesh.triangle_f64(t);
        let (e1, e2) = (b - a, c - a);
        let q = d.cross(e2);
        let det = e1.dot(q);
        if det.abs() < 1e-18 {
            continue;
        }
        let s = p - a;
        let u = s.dot(q) / det;
        let r = s.cross(e1);
        let v = d.dot(r) / det;
        let w = e2.dot(r) / det;
        if u >= 0.0 && v >= 0.0 && u + v <= 1.0 && w > 0.0 {
            crossings += 1;
        }
    }
    crossings % 2 == 1
}

fn point_triangle_distance(p: DVec3, [a, b, c]: [DVec3; 3]) -> f64 {
    let n = (b - a).cross(c - a);
    let inside_edge = |x: DVec3, y: DVec3| (y - x).cross(p - x).dot(n) >= 0.0;
    if n.length_squared() > 0.0 && inside_edge(a, b) && inside_edge(b, c) && inside_edge(c, a) {
        return (p - a).dot(n).abs() / n.length();
    }
    let seg = |x: DVec3, y: DVec3| {
        let t = ((p - x).dot(y - x) / (y - x).length_squared().max(1e-300)).clamp(0.0, 1.0);
        (p - (x + t * (y - x))).length()
    };
    seg(a, b).min(seg(b, c)).min(seg(c, a))
}

/// The largest distance from a sample of about `count` of the true surface's vertices (an even
/// stride) to the inside of the hull (0 when every sample is inside), by brute force.
fn outside_distance(truth: &Mesh, hull: &Mesh, count: usize) -> f64 {
    let every = truth.vertex_count().div_ceil(count).max(1);
    let sample: Vec<u32> = (0..truth.vertex_count() as u32).step_by(every).collect();
    sample
        .into_par_iter()
        .map(|v| {
            let p = truth.position_f64(v);
            if inside_mesh(hull, p) {
                0.0
            } else {
                (0..hull.triangle_count())
                    .map(|t| point_triangle_distance(p, hull.triangle_f64(t)))
                    .fold(f64::MAX, f64::min)
            }
        })
        .reduce(|| 0.0, f64::max)
}

#[test]
fn sphere_hull_contains_the_sphere_and_reprojects_to_its_silhouettes() {
    let truth = sphere();
    let (cameras, silhouettes) = views_of(&truth, &PAPER_RIG);
    let (mesh, report) = hull(&cameras, &silhouettes, 256);
    assert_closed_manifold_oriented(&mesh);
    let gap = outside_distance(&truth, &mesh, 600);
    assert!(
        gap <= report.voxel_size,
        "a sphere point lies {gap} outside the hull (voxel {})",
        report.voxel_size
    );
    for (v, r) in report.per_view.iter().enumerate() {
        assert!(r.reprojection_iou >= 0.99, "view {v}: IoU {}", r.reprojection_iou);
        assert_eq!(r.silhouette_pixels, silhouettes[v].foreground_pixels());
    }
    assert_eq!(report.views, 6);
    assert_eq!(report.vertices, mesh.vertex_count());
    assert!(report.voxels_occupied > 0 && report.voxels_visited > 0);
    // Six views of a sphere: the hull is bigger than the sphere but not by much.
    let (v, v0) = (enclosed_volume(&mesh), enclosed_volume(&truth));
    assert!(v > v0 && v < 2.0 * v0, "hull volume {v} against the sphere's {v0}");
}

#[test]
fn hulls_of_non_convex_shapes_contain_them() {
    for (name, truth, angles) in
        [("ellipsoids", ellipsoids(), PAPER_RIG.to_vec()), ("torus", torus(), ring(8))]
    {
        let (cameras, silhouettes) = views_of(&truth, &angles);
        let (mesh, report) = hull(&cameras, &silhouettes, 256);
        assert_closed_manifold_oriented(&mesh);
        let gap = outside_distance(&truth, &mesh, 600);
        assert!(
            gap <= report.voxel_size,
            "{name}: a true point lies {gap} outside (voxel {})",
            report.voxel_size
        );
        for (v, r) in report.per_view.iter().enumerate() {
            assert!(r.reprojection_iou >= 0.98, "{name} view {v}: IoU {}", r.reprojection_iou);
        }
    }
}

/// The volume of the exact hull of the silhouettes (the point test), by the midpoint rule on
/// a grid unrelated to the carving grid.
fn reference_volume(views: &carve::Views, bounds: [f64; 6], n: usize) -> f64 {
    let lo = DVec3::new(bounds[0], bounds[1], bounds[2]);
    let size = DVec3::new(bounds[3], bounds[4], bounds[5]) - lo;
    let cell = size / n as f64;
    let mut count = 0u64;
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = lo + (DVec3::new(i as f64, j as f64, k as f64) + 0.5) * cell;
                count += views.inside(p) as u64;
            }
        }
    }
    count as f64 * cell.x * cell.y * cell.z
}

#[test]
fn hull_volume_converges_to_the_exact_hull_as_resolution_grows() {
    let truth = ellipsoids();
    let (cameras, silhouettes) = views_of(&truth, &PAPER_RIG);
    let views = carve::Views::new(&cameras, &silhouettes, OutsideRule::Keep).unwrap();
    let bounds = views.common_bounds().unwrap();
    let exact = reference_volume(&views, bounds, 200);
    let errors: Vec<f64> = [32, 64, 128, 256]
        .iter()
        .map(|&r| (enclosed_volume(&hull(&cameras, &silhouettes, r).0) - exact).abs() / exact)
        .collect();
    for w in errors.windows(2) {
        assert!(w[1] < w[0], "relative volume errors {errors:?} do not decrease");
    }
    assert!(errors[3] < 0.01, "relative volume errors {errors:?}");
}

#[test]
fn octree_labels_equal_the_per_voxel_test() {
    let truth = torus();
    let (cameras, mut silhouettes) = views_of(&truth, &ring(5));
    // Crop one view so that the shape leaves its image: the two rules then differ.
    silhouettes[1].mask.iter_mut().enumerate().for_each(|(i, m)| *m &= ((i % SIZE as usize) < 150) as u8);
    for rule in [OutsideRule::Keep, OutsideRule::Carve] {
        let views = carve::Views::new(&cameras, &silhouettes, rule).unwrap();
        let mut b = views.common_bounds().unwrap();
        // Wider than the common region, so that some voxels are outside some image.
        for a in 0..3 {
            let m = 0.3 * (b[a + 3] - b[a]);
            b[a] -= m;
            b[a + 3] += m;
        }
        let grid = carve::Grid::new(b, 48).unwrap();
        let carved = carve::carve(&views, &grid, &Tracker::new(None, 1)).unwrap();
        let mut occupied = 0;
        for k in 0..grid.n[2] {
            for j in 0..grid.n[1] {
                for i in 0..grid.n[0] {
                    let want = views.inside(grid.centre(i, j, k));
                    let got = carved.labels[grid.padded_index(i + 1, j + 1, k + 1)] != 0;
                    assert_eq!(got, want, "{rule:?}: voxel ({i}, {j}, {k})");
                    occupied += want as u64;
                }
            }
        }
        assert_eq!(carved.occupied, occupied);
        let cells = (grid.n[0] * grid.n[1] * grid.n[2]) as u64;
        assert!(carved.visited < cells / 2, "{rule:?}: the octree visited {} of {cells}", carved.visited);
    }
}

#[test]
fn outside_rule_keep_is_conservative_and_carve_cuts_what_a_view_does_not_see() {
    let truth = sphere();
    let mut cameras = rig_around(&truth, &PAPER_RIG, SIZE, SIZE);
    // View 2's principal point moves 150 pixels left: the sphere leaves its image on the left.
    cameras[2].k[0][2] -= 150.0;
    let silhouettes = render_silhouettes(&truth, &cameras, SIZE, SIZE).unwrap();
    let (lo, hi) = truth.bbox();
    let bounds = Some([lo.x - 0.1, lo.y - 0.1, lo.z - 0.1, hi.x + 0.1, hi.y + 0.1, hi.z + 0.1]);
    let run = |outside| {
        let options = HullOptions { resolution: 64, bounds, outside, ..HullOptions::default() };
        visual_hull(&cameras, &silhouettes, &options, None).unwrap()
    };
    let (keep, report) = run(OutsideRule::Keep);
    let (carve, _) = run(OutsideRule::Carve);
    assert_closed_manifold_oriented(&keep);
    assert_closed_manifold_oriented(&carve);
    let gap = outside_distance(&truth, &keep, 600);
    assert!(
        gap <= report.voxel_size,
        "keep: a sphere point lies {gap} outside (voxel {})",
        report.voxel_size
    );
    assert!(enclosed_volume(&carve) < 0.9 * enclosed_volume(&keep));
    // Under "carve" the points that project left of view 2's image are gone.
    let left = |p: DVec3| cameras[2].project(p).is_some_and(|q| q.x < -10.0 && (150.0..250.0).contains(&q.y));
    let p = (0..truth.vertex_count() as u32).map(|v| truth.position_f64(v) * 0.98).find(|&p| left(p));
    let p = p.expect("a sphere point left of view 2's image");
    assert!(!inside_mesh(&carve, p) && inside_mesh(&keep, p));
}

#[test]
fn hull_is_the_same_for_any_thread_count() {
    let truth = ellipsoids();
    let (cameras, silhouettes) = views_of(&truth, &ring(8));
    let run = |num_threads| {
        let options =
            HullOptions { resolution: 96, num_threads, smoothing_iterations: 3, ..HullOptions::default() };
        visual_hull(&cameras, &silhouettes, &options, None).unwrap().0
    };
    let one = run(1);
    assert_eq!(one.positions(), run(2).positions());
    assert_eq!(one.triangles(), run(3).triangles());
}

#[test]
fn smoothing_keeps_the_hull_closed_and_inside() {
    let truth = sphere();
    let (cameras, silhouettes) = views_of(&truth, &PAPER_RIG);
    let options = HullOptions { resolution: 64, smoothing_iterations: 10, ..HullOptions::default() };
    let (mesh, _) = visual_hull(&cameras, &silhouettes, &options, None).unwrap();
    assert_closed_manifold_oriented(&mesh);
    let views = carve::Views::new(&cameras, &silhouettes, OutsideRule::Keep).unwrap();
    for (i, p) in mesh.positions().iter().enumerate() {
        assert!(views.inside(p.as_dvec3()), "smoothed vertex {i} left the hull");
    }
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("layermesh-hull-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn rig_file_round_trips_cameras_and_silhouettes() {
    let truth = sphere();
    let (mut cameras, silhouettes) = views_of(&truth, &PAPER_RIG[..3]);
    cameras[1].distortion = [-0.1, 0.01, 0.001, -0.001, 0.0];
    let dir = scratch("roundtrip");
    let path = rig::write_rig(&dir, &cameras, &silhouettes).unwrap();
    let (loaded, cams, sils) = rig::load_views(&path, 0.5).unwrap();
    assert_eq!(cams, cameras);
    assert_eq!(sils, silhouettes);
    assert_eq!(loaded.units, "m");
    assert_eq!(loaded.views[2].image, dir.join("cam2.png"));
    let _ = std::fs::remove_dir_all(&dir);
}

fn png(width: u32, height: u32, colour: png::ColorType, depth: png::BitDepth, data: &[u8]) -> Vec<u8> {
    let mut bytes = Vec::new();
    let mut encoder = png::Encoder::new(&mut bytes, width, height);
    encoder.set_color(colour);
    encoder.set_depth(depth);
    let mut writer = encoder.write_header().unwrap();
    writer.write_image_data(data).unwrap();
    writer.finish().unwrap();
    bytes
}

#[test]
fn silhouettes_decode_from_every_png_kind_with_the_threshold() {
    use png::{BitDepth, ColorType};
    // Two pixels: 0.25 and 0.75 of the range.
    let cases: [(ColorType, BitDepth, Vec<u8>); 5] = [
        (ColorType::Grayscale, BitDepth::Eight, vec![64, 191]),
        (ColorType::Grayscale, BitDepth::Sixteen, vec![0x40, 0x00, 0xbf, 0xff]),
        (ColorType::Rgb, BitDepth::Eight, vec![10, 64, 0, 0, 0, 191]),
        (ColorType::Rgba, BitDepth::Eight, vec![255, 255, 255, 64, 0, 0, 0, 191]),
        (ColorType::Rgba, BitDepth::Sixteen, vec![0, 0, 0, 0, 0, 0, 0x40, 0, 0, 0, 0, 0, 0, 0, 0xbf, 0xff]),
    ];
    for (colour, depth, data) in cases {
        let bytes = png(2, 1, colour, depth, &data);
        let at = |t| rig::decode_silhouette(&bytes, "x.png", t).unwrap().mask;
        assert_eq!(at(0.5), vec![0, 1], "{colour:?} {depth:?}");
        assert_eq!(at(0.1), vec![1, 1], "{colour:?} {depth:?}");
        assert_eq!(at(0.9), vec![0, 0], "{colour:?} {depth:?}");
    }
    assert!(rig::decode_silhouette(b"not a png", "x.png", 0.5).unwrap_err().to_string().contains("x.png"));
    assert!(
        rig::decode_silhouette(&png(1, 1, ColorType::Grayscale, BitDepth::Eight, &[9]), "x", 1.5).is_err()
    );
}

#[test]
fn a_projection_matrix_rig_gives_the_camera_of_its_k_r_t() {
    let truth = sphere();
    let (cameras, silhouettes) = views_of(&truth, &PAPER_RIG[..2]);
    let dir = scratch("pform");
    let path = rig::write_rig(&dir, &cameras, &silhouettes).unwrap();
    let mut rig: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let c = &cameras[0];
    let m = |i: usize, j: usize| (0..3).map(|l| c.k[i][l] * c.r[l][j]).sum::<f64>();
    let p: Vec<Vec<f64>> =
        (0..3).map(|i| vec![m(i, 0), m(i, 1), m(i, 2), (0..3).map(|l| c.k[i][l] * c.t[l]).sum()]).collect();
    let v = rig["views"][0].as_object_mut().unwrap();
    for k in ["K", "R", "t"] {
        v.remove(k);
    }
    v.insert("P".into(), serde_json::json!(p));
    std::fs::write(&path, rig.to_string()).unwrap();
    let (_, cams, _) = rig::load_views(&path, 0.5).unwrap();
    for (a, b) in cams[0]
        .k
        .iter()
        .flatten()
        .chain(cams[0].r.iter().flatten())
        .chain(&cams[0].t)
        .zip(c.k.iter().flatten().chain(c.r.iter().flatten()).chain(&c.t))
    {
        assert!((a - b).abs() < 1e-6 * b.abs().max(1.0), "{cams:?} against {c:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_rigs_give_errors_naming_the_view_and_the_fault() {
    let truth = sphere();
    let (cameras, silhouettes) = views_of(&truth, &PAPER_RIG[..3]);
    let dir = scratch("bad");
    let path = rig::write_rig(&dir, &cameras, &silhouettes).unwrap();
    let good: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let try_rig = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut rig = good.clone();
        edit(&mut rig);
        let bad = dir.join("bad.json");
        std::fs::write(&bad, rig.to_string()).unwrap();
        rig::load_views(&bad, 0.5).map(|_| ()).unwrap_err().to_string()
    };
    let empty =
        png(SIZE, SIZE, png::ColorType::Grayscale, png::BitDepth::Eight, &vec![0; (SIZE * SIZE) as usize]);
    std::fs::write(dir.join("empty.png"), empty).unwrap();
    let small = png(100, 100, png::ColorType::Grayscale, png::BitDepth::Eight, &[255; 10000]);
    std::fs::write(dir.join("small.png"), small).unwrap();
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let image =
        |v: usize, file: &'static str| -> Edit { Box::new(move |r| r["views"][v]["image"] = file.into()) };
    let cases: Vec<(&str, Edit, &[&str])> = vec![
        ("missing image", image(1, "nowhere.png"), &["views[1]", "nowhere.png"]),
        ("size against the rig", image(2, "small.png"), &["views[2]", "100 x 100", "400 x 400"]),
        (
            "size against K",
            Box::new(|r| {
                r["views"][2].as_object_mut().unwrap().retain(|k, _| k != "width" && k != "height");
                r["views"][2]["image"] = "small.png".into();
            }),
            &["views[2]", "principal point"],
        ),
        ("singular K", Box::new(|r| r["views"][0]["K"][0][0] = 0.0.into()), &["views[0]", "singular"]),
        ("R", Box::new(|r| r["views"][1]["R"][0][1] = 0.3.into()), &["views[1]", "not orthonormal"]),
        ("empty", image(2, "empty.png"), &["views[2]", "empty"]),
        ("one view", Box::new(|r| r["views"].as_array_mut().unwrap().truncate(1)), &["at least 2 views"]),
        (
            "no t",
            Box::new(|r| drop(r["views"][1].as_object_mut().unwrap().remove("t"))),
            &["views[1]", "\"t\""],
        ),
        ("K shape", Box::new(|r| r["views"][0]["K"] = serde_json::json!([1, 2])), &["views[0]", "3x3"]),
        (
            "distortion",
            Box::new(|r| r["views"][0]["distortion"] = serde_json::json!([0.1])),
            &["views[0]", "distortion"],
        ),
        ("not JSON", Box::new(|r| *r = "views".into()), &["\"views\""]),
    ];
    for (what, edit, wants) in &cases {
        let message = try_rig(edit.as_ref());
        for want in *wants {
            assert!(message.contains(want), "{what}: '{message}' does not name {want}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn options_and_views_are_validated() {
    let truth = sphere();
    let (cameras, silhouettes) = views_of(&truth, &PAPER_RIG[..2]);
    let run = |o: HullOptions| visual_hull(&cameras, &silhouettes, &o, None).unwrap_err().to_string();
    assert!(run(HullOptions { resolution: 4, ..HullOptions::default() }).contains("resolution"));
    assert!(
        run(HullOptions { bounds: Some([0.0, 0.0, 0.0, 1.0, -1.0, 1.0]), ..HullOptions::default() })
            .contains("bounds")
    );
    let err = visual_hull(&cameras[..1], &silhouettes[..1], &HullOptions::default(), None).unwrap_err();
    assert!(err.to_string().contains("at least 2 views"));
    let mut empty = silhouettes.clone();
    empty[1].mask.fill(0);
    let err = visual_hull(&cameras, &empty, &HullOptions::default(), None).unwrap_err();
    assert!(err.to_string().contains("views[1]") && err.to_string().contains("empty"), "{err}");
    // Bounds that no view sees, under "carve": no part of the hull (under "keep" the whole box).
    let far = Some([10.0, 10.0, 10.0, 11.0, 11.0, 11.0]);
    let options = HullOptions { bounds: far, outside: OutsideRule::Carve, ..HullOptions::default() };
    let err = visual_hull(&cameras, &silhouettes, &options, None);
    assert!(err.unwrap_err().to_string().contains("the hull is empty"));
}
