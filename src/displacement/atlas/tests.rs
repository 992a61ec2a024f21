use super::*;
use glam::Vec3;

// Utilisation floors, a little under what was measured.
const FLOOR_SPHERE_1024: f64 = 0.58;
const FLOOR_SPHERE_256: f64 = 0.50;
const FLOOR_GRID_2048: f64 = 0.53;
const FLOOR_GRID_512: f64 = 0.43;
const FLOOR_FLAT: f64 = 0.56;
const FLOOR_STRIP: f64 = 0.75;
const FLOOR_HORSE_2048: f64 = 0.62;
const FLOOR_HORSE_512: f64 = 0.49;

fn mesh(p: &[[f32; 3]], t: &[[u32; 3]]) -> Mesh {
    Mesh::new(p.iter().map(|&v| Vec3::from(v)).collect(), t.to_vec()).unwrap()
}

fn tri(p: [[f64; 2]; 3]) -> [DVec2; 3] {
    p.map(|q| DVec2::new(q[0], q[1]))
}

fn refused(r: Result<Atlas>) -> String {
    match r {
        Err(Error::InvalidAtlas(m)) => m,
        other => panic!("expected InvalidAtlas, got {other:?}"),
    }
}

/// A unit square of two triangles sharing edge 0-2, and a third triangle apart.
fn square_and_triangle() -> Mesh {
    mesh(
        &[[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.], [3., 0., 0.], [4., 0., 0.], [3., 1., 0.]],
        &[[0, 1, 2], [0, 2, 3], [4, 5, 6]],
    )
}

/// UVs for `square_and_triangle`: the square in [0, 0.5]^2, the triangle at u >= 0.6.
fn good_uvs() -> Vec<[DVec2; 3]> {
    vec![
        tri([[0.0, 0.0], [0.5, 0.0], [0.5, 0.5]]),
        tri([[0.0, 0.0], [0.5, 0.5], [0.0, 0.5]]),
        tri([[0.6, 0.0], [0.9, 0.0], [0.6, 0.3]]),
    ]
}

#[test]
fn valid_uvs_give_charts_over_shared_uv_edges() {
    let m = square_and_triangle();
    let atlas = Atlas::from_corner_uvs(&m, good_uvs()).unwrap();
    assert_eq!((atlas.chart_count(), atlas.charts()), (2, &[0, 0, 1][..]));
    assert_eq!(atlas.triangle_count(), 3);
    // The same square split at a seam (the shared edge's UVs differ): two charts.
    let mut seam = good_uvs();
    seam[1] = tri([[0.0, 0.0], [0.5, 0.5000001], [0.0, 0.5]]);
    assert_eq!(Atlas::from_corner_uvs(&m, seam).unwrap().charts(), &[0, 1, 2]);
}

#[test]
fn charts_are_numbered_by_their_smallest_triangle() {
    // Triangles 0 and 2 share UV edge 1-2 and triangles 1 and 3 share UV edge 5-6.
    let m = mesh(
        &[
            [0., 0., 0.],
            [1., 0., 0.],
            [0., 1., 0.],
            [1., 1., 0.],
            [3., 0., 0.],
            [4., 0., 0.],
            [3., 1., 0.],
            [4., 1., 0.],
        ],
        &[[0, 1, 2], [4, 5, 6], [1, 3, 2], [5, 7, 6]],
    );
    let uvs = vec![
        tri([[0.0, 0.0], [0.4, 0.0], [0.0, 0.4]]),
        tri([[0.5, 0.0], [0.9, 0.0], [0.5, 0.4]]),
        tri([[0.4, 0.0], [0.4, 0.4], [0.0, 0.4]]),
        tri([[0.9, 0.0], [0.9, 0.4], [0.5, 0.4]]),
    ];
    let atlas = Atlas::from_corner_uvs(&m, uvs).unwrap();
    assert_eq!((atlas.chart_count(), atlas.charts()), (2, &[0, 1, 0, 1][..]));
    assert_eq!(atlas.chart_of(3), 1);
}

#[test]
fn wrong_count_is_refused() {
    let m = square_and_triangle();
    let mut uvs = good_uvs();
    uvs.pop();
    assert!(
        refused(Atlas::from_corner_uvs(&m, uvs)).contains("2 triangle UV entries for a control mesh of 3")
    );
}

#[test]
fn coordinates_outside_the_unit_square_or_not_finite_are_refused() {
    let m = square_and_triangle();
    for (t, c, axis, value, shown) in [
        (1, 2, 0, 1.5, "triangle 1 corner 2: u = 1.5"),
        (2, 0, 1, -0.25, "triangle 2 corner 0: v = -0.25"),
        (0, 1, 0, f64::NAN, "triangle 0 corner 1: u = NaN"),
        (2, 1, 1, f64::INFINITY, "triangle 2 corner 1: v = inf"),
    ] {
        let mut uvs = good_uvs();
        uvs[t][c][axis] = value;
        let message = refused(Atlas::from_corner_uvs(&m, uvs));
        assert!(message.contains(shown), "{message}");
    }
    // 0 and 1 themselves are inside.
    let mut uvs = good_uvs();
    uvs[2] = tri([[0.6, 0.0], [1.0, 0.0], [1.0, 1.0]]);
    Atlas::from_corner_uvs(&m, uvs).unwrap();
}

#[test]
fn degenerate_uv_triangles_are_refused() {
    let m = square_and_triangle();
    let mut uvs = good_uvs();
    uvs[2] = tri([[0.6, 0.0], [0.7, 0.1], [0.8, 0.2]]);
    let message = refused(Atlas::from_corner_uvs(&m, uvs));
    assert!(message.contains("triangle 2 is degenerate"), "{message}");
    let mut uvs = good_uvs();
    uvs[0][2] = uvs[0][1];
    assert!(refused(Atlas::from_corner_uvs(&m, uvs)).contains("triangle 0 is degenerate"));
}

#[test]
fn overlapping_triangles_are_refused_touching_ones_are_not() {
    let m = square_and_triangle();
    let mut uvs = good_uvs();
    uvs[2] = tri([[0.4, 0.1], [0.9, 0.1], [0.4, 0.4]]);
    let message = refused(Atlas::from_corner_uvs(&m, uvs));
    assert!(message.contains("triangles 0 and 2 overlap"), "{message}");
    // One inside another, sharing no edge.
    let mut uvs = good_uvs();
    uvs[2] = tri([[0.3, 0.05], [0.45, 0.05], [0.45, 0.2]]);
    assert!(refused(Atlas::from_corner_uvs(&m, uvs)).contains("triangles 0 and 2 overlap"));
    // Touching along an edge (different mesh vertices) and at a corner: fine.
    for third in [[[0.5, 0.0], [0.9, 0.0], [0.5, 0.5]], [[0.5, 0.5], [0.9, 0.5], [0.5, 0.9]]] {
        let mut uvs = good_uvs();
        uvs[2] = tri(third);
        let atlas = Atlas::from_corner_uvs(&m, uvs).unwrap();
        assert_eq!(atlas.charts(), &[0, 0, 1]);
        assert_eq!(atlas.report(&m, 100, 100).min_chart_gap_texels, 0.0);
    }
}

#[test]
fn folded_charts_are_refused() {
    let m = square_and_triangle();
    let mut uvs = good_uvs();
    // Triangle 1 flipped onto triangle 0's side of their shared UV edge.
    uvs[1] = tri([[0.0, 0.0], [0.5, 0.5], [0.45, 0.05]]);
    let message = refused(Atlas::from_corner_uvs(&m, uvs));
    assert!(message.contains("triangles 0 and 1 share the UV edge of vertices 0-2"), "{message}");
    // A whole chart mirrored is fine.
    let mirrored = good_uvs().into_iter().map(|t| t.map(|p| DVec2::new(1.0 - p.x, p.y))).collect();
    Atlas::from_corner_uvs(&m, mirrored).unwrap();
}

#[test]
fn mesh_uvs_are_validated() {
    let m = square_and_triangle();
    assert!(refused(Atlas::from_mesh_uvs(&m)).contains("no UVs"));
    let uv = [[0.0, 0.0], [0.5, 0.0], [0.5, 0.5], [0.0, 0.5], [0.6, 0.0], [0.9, 0.0], [0.6, 0.3]];
    let with = m.clone().with_uvs(uv.iter().map(|&[u, v]| glam::Vec2::new(u, v)).collect()).unwrap();
    assert_eq!(Atlas::from_mesh_uvs(&with).unwrap().charts(), &[0, 0, 1]);
    let mut bad = uv;
    bad[6] = [0.2, 0.2];
    let with = m.with_uvs(bad.iter().map(|&[u, v]| glam::Vec2::new(u, v)).collect()).unwrap();
    assert!(refused(Atlas::from_mesh_uvs(&with)).contains("overlap"));
}

#[test]
fn report_figures() {
    let m = square_and_triangle();
    let atlas = Atlas::from_corner_uvs(&m, good_uvs()).unwrap();
    let r = atlas.report(&m, 200, 100);
    assert_eq!((r.charts, r.width, r.height), (2, 200, 100));
    assert!((r.utilisation - (0.25 + 0.045)).abs() < 1e-12, "{r:?}");
    // Square: 0.25 UV per 1 unit; triangle: 0.045 per 0.5 (overall 0.295 / 1.5).
    let overall = 0.295 / 1.5;
    assert!((r.density_max_ratio - 0.25 / overall).abs() < 1e-12, "{r:?}");
    assert!((r.density_min_ratio - 0.09 / overall).abs() < 1e-12, "{r:?}");
    // Nearest points: the square's edge u = 0.5 and the triangle's corner at u = 0.6:
    // 0.1 * 200 texels.
    assert!((r.min_chart_gap_texels - 20.0).abs() < 1e-9, "{r:?}");
}

/// Issue 20 defect 1: a finite but huge gutter (1e20) allocated footprints without bound
/// and aborted the process; it is refused, as every gutter wider than the image.
#[test]
fn huge_finite_gutter_is_invalid_not_an_abort() {
    let m = square_and_triangle();
    for g in [1e19, 1e20, 1e300, f64::MAX, 32.0] {
        let options = AtlasOptions { width: 64, height: 64, gutter_texels: g };
        match Atlas::generate(&m, &options) {
            // AtlasOptions::validate's rules: an option error naming the field.
            Err(e @ Error::Option(_)) => assert!(e.to_string().contains("gutter"), "{e}"),
            other => panic!("gutter {g}: {other:?}"),
        }
    }
    // The largest gutter that fits is still accepted.
    let options = AtlasOptions { width: 512, height: 512, gutter_texels: 20.0 };
    assert!(Atlas::generate(&m, &options).is_ok());
}

#[test]
fn generate_refuses_bad_options() {
    let m = square_and_triangle();
    for (w, h, g, says) in [
        (0, 64, 2.0, "width"),
        (64, 40_000, 2.0, "height"),
        (64, 64, f64::NAN, "gutter"),
        (64, 64, -1.0, "gutter"),
        (64, 64, f64::INFINITY, "gutter"),
    ] {
        let options = AtlasOptions { width: w, height: h, gutter_texels: g };
        match Atlas::generate(&m, &options) {
            // AtlasOptions::validate's rules: an option error naming the field.
            Err(e @ Error::Option(_)) => assert!(e.to_string().contains(says), "{e}"),
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn a_mesh_too_large_for_the_image_is_an_error() {
    // 1000 separate triangles: each needs a chart of its own and a gutter around it.
    let (mut p, mut t) = (Vec::new(), Vec::new());
    for i in 0..1000u32 {
        let (x, y) = ((i % 40) as f32 * 2.0, (i / 40) as f32 * 2.0);
        p.extend([Vec3::new(x, y, 0.0), Vec3::new(x + 1.0, y, 0.0), Vec3::new(x, y + 1.0, 0.3)]);
        t.push([3 * i, 3 * i + 1, 3 * i + 2]);
    }
    let soup = Mesh::new(p, t).unwrap();
    for size in [1, 16, 64, 128] {
        let start = std::time::Instant::now();
        let options = AtlasOptions { width: size, height: size, gutter_texels: 2.0 };
        match Atlas::generate(&soup, &options) {
            // The options rules are option errors, the packing an invalid argument.
            Err(e @ (Error::InvalidArgument(_) | Error::Option(_))) => {
                assert!(e.to_string().contains("do not fit"), "{e}")
            }
            other => panic!("{size}: {other:?}"),
        }
        eprintln!("{size}: refused in {:?}", start.elapsed());
    }
    // At 256 the same triangles fit.
    check_generated(&soup, &AtlasOptions { width: 256, height: 256, gutter_texels: 2.0 }, 0.05);
}

/// Generates twice (the same bits) and checks the atlas independently: it validates, every
/// triangle keeps its shape at one scale, charts are 2 gutters + 1 texels apart and a
/// gutter + half a texel inside the border, and the utilisation reaches `floor`.
fn check_generated(m: &Mesh, options: &AtlasOptions, floor: f64) -> (Atlas, AtlasReport) {
    let start = std::time::Instant::now();
    let (atlas, report) = Atlas::generate(m, options).unwrap();
    let took = start.elapsed();
    assert_eq!(Atlas::generate(m, options).unwrap(), (atlas.clone(), report.clone()), "not deterministic");
    assert_eq!(Atlas::from_corner_uvs(m, atlas.uvs().to_vec()).unwrap(), atlas);
    assert_eq!(atlas.report(m, options.width, options.height), report);
    let &AtlasOptions { width, height, gutter_texels: g } = options;
    let pixel = |p: DVec2| DVec2::new(p.x * width as f64, (1.0 - p.y) * height as f64);
    let total: f64 = (0..m.triangle_count()).map(|t| m.triangle_area(t)).sum();
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for (t, uv) in atlas.uvs().iter().enumerate() {
        let q = uv.map(pixel);
        for p in q {
            let margin = p.x.min(p.y).min(width as f64 - p.x).min(height as f64 - p.y);
            assert!(margin >= g + 0.5 - 1e-9, "triangle {t} is {margin} texels from the border");
        }
        if m.triangle_area(t) > DEGENERATE_AREA * total {
            let x = m.triangle_f64(t);
            for k in 0..3 {
                let ratio = q[k].distance(q[(k + 1) % 3]) / x[k].distance(x[(k + 1) % 3]);
                lo = lo.min(ratio);
                hi = hi.max(ratio);
            }
        }
    }
    assert!(hi / lo < 1.0 + 1e-6, "not isometric: texels per unit {lo} to {hi}");
    assert!(report.density_min_ratio >= 0.99 && report.density_max_ratio <= 1.01, "{report:?}");
    assert!(report.min_chart_gap_texels >= 2.0 * g + 1.0, "{report:?}");
    assert!(report.utilisation >= floor, "{report:?}");
    assert_eq!(report.charts, atlas.chart_count());
    eprintln!("{} triangles at {width}x{height}: {report:?} in {took:?}", m.triangle_count());
    (atlas, report)
}

#[test]
fn generated_atlas_of_a_sphere() {
    let m = crate::param::tests::icosphere(3, 1.0);
    check_generated(&m, &AtlasOptions { width: 1024, height: 1024, gutter_texels: 2.0 }, FLOOR_SPHERE_1024);
    check_generated(&m, &AtlasOptions { width: 256, height: 128, gutter_texels: 1.0 }, FLOOR_SPHERE_256);
}

#[test]
fn generated_atlas_of_a_wavy_grid() {
    let m = crate::metro::tests::grid(30, |x, y| 0.2 * (6.0 * x).sin() * (5.0 * y).cos());
    check_generated(&m, &AtlasOptions::default(), FLOOR_GRID_2048);
    check_generated(&m, &AtlasOptions { width: 512, height: 512, gutter_texels: 4.0 }, FLOOR_GRID_512);
}

#[test]
fn flat_pieces() {
    // A lone triangle: one chart, no gap to report.
    let lone = mesh(&[[0., 0., 0.], [1., 0., 0.], [0., 2., 1.]], &[[0, 1, 2]]);
    let (_, r) = check_generated(&lone, &AtlasOptions { width: 64, height: 32, gutter_texels: 2.0 }, 0.3);
    assert_eq!(r.charts, 1);
    assert_eq!(r.min_chart_gap_texels, f64::INFINITY);
    // A large flat piece is cut to pack (charts span at most half the image).
    let flat = crate::metro::tests::grid(20, |_, _| 0.0);
    let (_, r) =
        check_generated(&flat, &AtlasOptions { width: 512, height: 512, gutter_texels: 2.0 }, FLOOR_FLAT);
    assert!(r.charts > 1);
}

#[test]
fn degenerate_triangles_get_small_charts_of_their_own() {
    // A grid plus a zero-area triangle (three collinear points) and a repeated triangle.
    let g = crate::metro::tests::grid(10, |x, _| 0.3 * x * x);
    let mut p = g.positions().to_vec();
    let mut t = g.triangles().to_vec();
    let n = p.len() as u32;
    p.extend([Vec3::new(2.0, 0.0, 0.0), Vec3::new(2.5, 0.0, 0.0), Vec3::new(3.0, 0.0, 0.0)]);
    t.push([n, n + 1, n + 2]);
    t.push(t[0]);
    let m = Mesh::new(p, t).unwrap();
    let (atlas, r) = check_generated(&m, &AtlasOptions { width: 512, height: 512, gutter_texels: 2.0 }, 0.55);
    let zero = m.triangle_count() - 2;
    let alone = (0..m.triangle_count()).filter(|&k| atlas.chart_of(k) == atlas.chart_of(zero)).count();
    assert_eq!(alone, 1, "the zero-area triangle has its own chart");
    assert!(signed_area(&atlas.uvs()[zero]).abs() > MIN_UV_AREA);
    assert!(r.charts >= 2);
}

#[test]
fn a_mesh_of_degenerate_triangles_only() {
    let m = mesh(&[[0., 0., 0.], [1., 0., 0.], [2., 0., 0.], [3., 0., 0.]], &[[0, 1, 2], [1, 2, 3]]);
    let (atlas, r) =
        Atlas::generate(&m, &AtlasOptions { width: 64, height: 64, gutter_texels: 2.0 }).unwrap();
    assert_eq!(r.charts, 2);
    assert!(r.density_min_ratio.is_nan() && r.density_max_ratio.is_nan(), "{r:?}");
    assert!(r.min_chart_gap_texels >= 5.0, "{r:?}");
    assert_eq!(Atlas::from_corner_uvs(&m, atlas.uvs().to_vec()).unwrap(), atlas);
}

#[test]
fn a_long_thin_strip_is_cut_to_fit() {
    // 200 x 1 quads: far longer than the image is wide at any useful scale.
    let (n, mut p, mut t) = (200u32, Vec::new(), Vec::new());
    for i in 0..=n {
        p.push(Vec3::new(i as f32, 0.0, 0.0));
        p.push(Vec3::new(i as f32, 1.0, 0.0));
    }
    for i in 0..n {
        let (a, b) = (2 * i, 2 * i + 2);
        t.push([a, b, b + 1]);
        t.push([a, b + 1, a + 1]);
    }
    let m = Mesh::new(p, t).unwrap();
    let (_, r) =
        check_generated(&m, &AtlasOptions { width: 1024, height: 1024, gutter_texels: 2.0 }, FLOOR_STRIP);
    assert!(r.charts > 1);
}

/// A ~5000-triangle control of the horse scan (plain QEM: fast).
#[test]
fn generated_atlas_of_the_horse_control() {
    // Missing data: skipped, or a failure when $CI is set.
    let Some(dir) = crate::mesh::io::test_data_dir() else { return };
    let (scan, _) = crate::mesh::io::load(&dir.join("horse.ply")).unwrap();
    let options = crate::simplify::SimplifyOptions {
        target_triangles: Some(5000),
        injective: false,
        metro: None,
        fold_samples: 0,
        ..Default::default()
    };
    let control = crate::simplify::injective(&scan, &options, None).unwrap().0;
    for (size, floor) in [(2048, FLOOR_HORSE_2048), (512, FLOOR_HORSE_512)] {
        check_generated(&control, &AtlasOptions { width: size, height: size, gutter_texels: 2.0 }, floor);
    }
}
