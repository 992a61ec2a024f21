use glam::{DVec2, Quat, Vec3};

use super::*;
use crate::mesh::Mesh;
use crate::mesh::topology::topology;
use crate::metro::tests::grid;
use crate::param::tests::{bumpy, icosphere};
use crate::param::{Param, ParamOptions};

/// The unit square's own planar UVs (one chart): u = x, v = y.
fn planar_atlas(control: &Mesh) -> Atlas {
    let p = control.positions();
    let uvs = control
        .triangles()
        .iter()
        .map(|t| t.map(|v| DVec2::new(p[v as usize].x as f64, p[v as usize].y as f64)))
        .collect();
    Atlas::from_corner_uvs(control, uvs).unwrap()
}

fn height(x: f64, y: f64) -> f64 {
    0.05 * (2.0 * x).sin() * (3.0 * y).cos() + 0.02 * x * y
}

fn param_of(control: &Mesh, detail: &Mesh) -> Param {
    Param::build(control, detail, &ParamOptions::default(), None).unwrap().0
}

/// Largest |z - height(x, y)| over a mesh's vertices.
fn height_error(mesh: &Mesh) -> f64 {
    mesh.positions().iter().map(|p| (p.z as f64 - height(p.x as f64, p.y as f64)).abs()).fold(0.0, f64::max)
}

#[test]
fn subdivision_is_the_lattice_and_watertight() {
    let control = icosphere(1, 1.0);
    for level in 0..=3 {
        let sub = Subdivision::new(&control, level).unwrap();
        let n = 1usize << level;
        let (v, e, t) = (control.vertex_count(), 120, control.triangle_count());
        assert_eq!(sub.vertex_count(), v + e * (n - 1) + t * (n - 1) * (n - 2) / 2);
        assert_eq!(sub.triangles.len(), t * n * n);
        let mesh = Mesh::new(vec![Vec3::ZERO; sub.vertex_count()], sub.triangles.clone()).unwrap();
        let topo = topology(&mesh);
        assert_eq!((topo.boundary_edges, topo.non_manifold_edges), (0, 0), "level {level}");
        assert!(topo.consistently_oriented);
        assert_eq!(topo.genus, Some(0));
        // Every face's lattice point is the same place as its vertex's owner sample, and the
        // owner is the smallest face holding the vertex.
        let base = |t: usize, a: f64, b: f64| {
            let c = control.triangle_f64(t);
            c[0] * a + c[1] * b + c[2] * (1.0 - a - b)
        };
        let mut smallest = vec![usize::MAX; sub.vertex_count()];
        for t in (0..control.triangle_count()).rev() {
            for j in 0..=n {
                for i in 0..=n - j {
                    let v = sub.face_vertices[t * samples_per_face(level) + lattice_index(n, i, j)] as usize;
                    smallest[v] = t;
                    let s = sub.samples[v];
                    let here = base(t, (n - i - j) as f64 / n as f64, i as f64 / n as f64);
                    assert!(here.distance(base(s.triangle as usize, s.alpha(), s.beta())) < 1e-12);
                }
            }
        }
        assert!(sub.samples.iter().zip(&smallest).all(|(s, &t)| s.triangle as usize == t));
    }
    assert!(Subdivision::new(&control, MAX_LEVEL + 1).is_err());
    assert_eq!(lattice_index(4, 0, 4), samples_per_face(2) - 1);
}

#[test]
fn height_field_over_a_plane_bakes_and_rebuilds_within_the_texel_bound() {
    // Over a flat control every normal is +z, so d is the height itself.
    let control = grid(2, |_, _| 0.0);
    let detail = grid(160, |x, y| height(x as f64, y as f64) as f32);
    let param = param_of(&control, &detail);
    let atlas = planar_atlas(&control);
    let mut last = f64::INFINITY;
    for size in [64u32, 256] {
        let baked =
            bake_image(&param, &control, &detail, &atlas, size, size, &BakeOptions::default(), None).unwrap();
        let r = &baked.report;
        assert_eq!(r.samples + r.empty, (size * size) as u64);
        // One chart filling the image: every texel is covered, none folds, none needs filling.
        assert_eq!(r.covered, r.samples, "{r:?}");
        assert_eq!((r.fold, r.filled(), r.pairs_skipped), (0, 0, 0));
        let rebuilt = rebuild_image(&control, &atlas, &baked.values, size, size, 5).unwrap();
        let err = height_error(&rebuilt);
        // Bilinear reconstruction of a smooth field: second order in the texel size, plus the
        // detail mesh's own piecewise-linear error (its grid step 1/160).
        let texel = 1.0 / size as f64;
        assert!(err < 0.2 * texel * texel + 2e-5 + 0.5 * texel * 0.12, "size {size}: {err}");
        assert!(err < last);
        last = err;
    }
    // Per-face arrays at level 6 sample the detail directly.
    let faces = bake_faces(&param, &control, &detail, 6, &BakeOptions::default(), None).unwrap();
    assert_eq!(faces.values.len(), control.triangle_count() * samples_per_face(6));
    assert_eq!(faces.report.covered, faces.report.samples);
    let rebuilt = rebuild_faces(&control, &faces.values, 6).unwrap();
    assert!(height_error(&rebuilt) < 2e-5, "{}", height_error(&rebuilt));
}

#[test]
fn per_face_arrays_share_edge_and_corner_samples_and_rebuild_watertight() {
    let control = icosphere(1, 1.0);
    let detail = bumpy(4);
    let param = param_of(&control, &detail);
    let mut last = f64::INFINITY;
    for level in 1..=4 {
        let faces = bake_faces(&param, &control, &detail, level, &BakeOptions::default(), None).unwrap();
        let r = &faces.report;
        assert_eq!(r.covered + r.filled(), r.samples, "{r:?}");
        let sub = Subdivision::new(&control, level).unwrap();
        // Shared samples hold one value in every face.
        let mut seen = vec![None; sub.vertex_count()];
        for (slot, &v) in sub.face_vertices.iter().enumerate() {
            match seen[v as usize] {
                None => seen[v as usize] = Some(faces.values[slot].to_bits()),
                Some(b) => assert_eq!(b, faces.values[slot].to_bits()),
            }
        }
        let rebuilt = rebuild_faces(&control, &faces.values, level).unwrap();
        let topo = topology(&rebuilt);
        assert_eq!((topo.boundary_edges, topo.non_manifold_edges), (0, 0));
        let m = crate::metro::metro(&rebuilt, &detail, &crate::metro::MetroOptions::default(), None).unwrap();
        let mean = m.forward.mean.max(m.backward.mean);
        assert!(mean < last, "level {level}: {mean} !< {last}");
        last = mean;
    }
    assert!(last < 2e-3, "{last}");
}

#[test]
fn a_deformed_control_carries_the_detail() {
    let control = icosphere(1, 1.0);
    let detail = bumpy(3);
    let param = param_of(&control, &detail);
    let faces = bake_faces(&param, &control, &detail, 3, &BakeOptions::default(), None).unwrap();
    let rest = rebuild_faces(&control, &faces.values, 3).unwrap();
    // A rigid motion of the control moves the rebuilt surface with it.
    let q = Quat::from_axis_angle(Vec3::new(1.0, 2.0, 0.5).normalize(), 0.7);
    let shift = Vec3::new(0.3, -1.0, 2.0);
    let moved =
        Mesh::new(control.positions().iter().map(|&p| q * p + shift).collect(), control.triangles().to_vec())
            .unwrap();
    let posed = rebuild_faces(&moved, &faces.values, 3).unwrap();
    for (a, b) in rest.positions().iter().zip(posed.positions()) {
        assert!((q * *a + shift).distance(*b) < 1e-5);
    }
    // A non-rigid bend: the rebuilt surface follows the control, not the rest pose.
    let bent = Mesh::new(
        control.positions().iter().map(|&p| Vec3::new(p.x * 1.5, p.y, p.z + 0.3 * p.x * p.x)).collect(),
        control.triangles().to_vec(),
    )
    .unwrap();
    let posed = rebuild_faces(&bent, &faces.values, 3).unwrap();
    let corners = crate::param::mapper::control_corners(&bent);
    let sub = Subdivision::new(&control, 3).unwrap();
    for (v, s) in sub.samples.iter().enumerate() {
        let c = &corners[s.triangle as usize];
        let base = c.base(s.alpha(), s.beta());
        // d travels unchanged: the rebuilt point lies on the bent control's normal line.
        let off = posed.positions()[v].as_dvec3() - base;
        assert!(off.cross(c.normal(s.alpha(), s.beta())).length() < 1e-5 * (1.0 + off.length()));
    }
}

#[test]
fn folds_keep_the_smallest_displacement_and_are_counted() {
    // Two sheets over one plane: z = 0.1 and z = -0.3 over the left half (a fold-over).
    let control = grid(1, |_, _| 0.0);
    let upper = grid(20, |_, _| 0.1);
    let lower = grid(20, |_, _| -0.3);
    let mut positions = upper.positions().to_vec();
    let base = positions.len() as u32;
    let mut triangles = upper.triangles().to_vec();
    positions.extend(lower.positions().iter().map(|p| Vec3::new(p.x * 0.5, p.y, p.z)));
    triangles.extend(lower.triangles().iter().map(|t| t.map(|v| v + base)));
    let detail = Mesh::new(positions, triangles).unwrap();
    let param = param_of(&control, &detail);
    let atlas = planar_atlas(&control);
    let baked = bake_image(&param, &control, &detail, &atlas, 64, 64, &BakeOptions::default(), None).unwrap();
    let r = &baked.report;
    assert!(r.fold > 64 * 20 && r.fold < 64 * 40, "{r:?}");
    for (i, (&v, &m)) in baked.values.iter().zip(&baked.mask).enumerate() {
        assert!((v - 0.1).abs() < 1e-6, "texel {i}: {v}");
        let x = (i % 64) as f64 + 0.5;
        assert_eq!(m & bake::MASK_FOLD != 0, x < 32.0, "texel {i} mask {m}");
    }
}

#[test]
fn holes_are_filled_and_reported() {
    // A detail plane with a square hole in the middle over a flat control.
    let control = grid(2, |_, _| 0.0);
    let full = grid(40, |x, y| 0.02 * (x + y));
    let keep: Vec<[u32; 3]> = full
        .triangles()
        .iter()
        .copied()
        .filter(|t| {
            let c = t.iter().map(|&v| full.positions()[v as usize]).fold(Vec3::ZERO, |a, p| a + p) / 3.0;
            !((0.3..0.6).contains(&c.x) && (0.3..0.6).contains(&c.y))
        })
        .collect();
    let detail = Mesh::new(full.positions().to_vec(), keep).unwrap();
    let param = param_of(&control, &detail);
    let atlas = planar_atlas(&control);
    let baked =
        bake_image(&param, &control, &detail, &atlas, 100, 100, &BakeOptions::default(), None).unwrap();
    let r = &baked.report;
    assert_eq!(r.covered + r.filled(), r.samples);
    // The hole is about 0.3 x 0.3 of the square: ~900 texels, none hit by a normal line.
    assert!((800..1000).contains(&r.diffused), "{r:?}");
    assert_eq!(r.ray_filled, 0);
    let diffused: Vec<usize> =
        (0..baked.mask.len()).filter(|&i| baked.mask[i] & bake::MASK_DIFFUSED != 0).collect();
    assert_eq!(diffused.len() as u64, r.diffused);
    // Harmonic fill of a linear field is the field itself.
    for &i in &diffused {
        let (x, y) = (((i % 100) as f64 + 0.5) / 100.0, 1.0 - ((i / 100) as f64 + 0.5) / 100.0);
        assert!((baked.values[i] as f64 - 0.02 * (x + y)).abs() < 2e-4, "texel {i}: {}", baked.values[i]);
    }
    let unfilled = bake_image(
        &param,
        &control,
        &detail,
        &atlas,
        100,
        100,
        &BakeOptions { fill_holes: false, ..Default::default() },
        None,
    )
    .unwrap();
    assert_eq!(unfilled.report.unfilled, r.diffused);
    assert_eq!(unfilled.report.coverage_fraction(), r.coverage_fraction());
}

#[test]
fn bakes_are_identical_whatever_the_thread_count() {
    let control = icosphere(1, 1.0);
    let detail = bumpy(4);
    let param = param_of(&control, &detail);
    let run = |threads| {
        crate::parallel::with_threads(threads, || {
            bake_faces(&param, &control, &detail, 3, &BakeOptions::default(), None).unwrap()
        })
        .unwrap()
    };
    let (a, b) = (run(1), run(2));
    assert!(a.values.iter().zip(&b.values).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert_eq!(a.mask, b.mask);
    assert_eq!(a.report, b.report);
}

#[test]
fn bad_inputs_are_refused() {
    let control = grid(2, |_, _| 0.0);
    let detail = grid(10, |_, _| 0.1);
    let param = param_of(&control, &detail);
    let atlas = planar_atlas(&control);
    let other = grid(3, |_, _| 0.0);
    let o = BakeOptions::default();
    assert!(bake_image(&param, &other, &detail, &atlas, 8, 8, &o, None).is_err());
    assert!(bake_image(&param, &control, &other, &atlas, 8, 8, &o, None).is_err());
    assert!(bake_image(&param, &control, &detail, &atlas, 0, 8, &o, None).is_err());
    let bad = BakeOptions { gutter_texels: f64::NAN, ..Default::default() };
    assert!(bake_image(&param, &control, &detail, &atlas, 8, 8, &bad, None).is_err());
    assert!(bake_faces(&param, &control, &detail, 7, &o, None).is_err());
    assert!(rebuild_faces(&control, &[0.0; 3], 1).is_err());
    assert!(rebuild_image(&control, &atlas, &[0.0; 3], 2, 2, 1).is_err());
    assert!(rebuild_image(&control, &atlas, &[f32::NAN; 4], 2, 2, 1).is_err());
    // A NaN texel fails the rebuild only where a vertex reads it.
    let mut values = vec![0.0f32; 64 * 64];
    values[10 * 64 + 10] = f32::NAN;
    rebuild_image(&control, &atlas, &values, 64, 64, 1).unwrap();
    values[0] = f32::NAN;
    assert!(rebuild_image(&control, &atlas, &values, 64, 64, 1).is_err());
}

#[test]
fn a_generated_atlas_bakes_a_closed_surface_that_rebuilds_watertight_and_converges() {
    let control = icosphere(1, 1.0);
    let detail = bumpy(5);
    let param = param_of(&control, &detail);
    let mut last = f64::INFINITY;
    for size in [128u32, 512] {
        let (atlas, ar) =
            Atlas::generate(&control, &AtlasOptions { width: size, height: size, ..Default::default() })
                .unwrap();
        assert!(ar.min_chart_gap_texels >= 5.0, "{ar:?}");
        let baked =
            bake_image(&param, &control, &detail, &atlas, size, size, &BakeOptions::default(), None).unwrap();
        let r = &baked.report;
        // A closed detail over a closed control: every chart texel, gutters included, is
        // covered by the detail (no hole to fill), and there is no fold.
        assert_eq!(r.covered + r.filled(), r.samples, "{r:?}");
        assert!(r.coverage_fraction() > 0.999, "{r:?}");
        assert!(r.gutter > 0 && r.fold == 0, "{r:?}");
        let rebuilt = rebuild_image(&control, &atlas, &baked.values, size, size, 4).unwrap();
        let topo = topology(&rebuilt);
        assert_eq!((topo.boundary_edges, topo.non_manifold_edges), (0, 0), "no crack at any chart seam");
        let m = crate::metro::metro(&rebuilt, &detail, &crate::metro::MetroOptions::default(), None).unwrap();
        let mean = m.forward.mean.max(m.backward.mean);
        assert!(mean < last, "size {size}: {mean} !< {last}");
        last = mean;
    }
    assert!(last < 2e-3, "{last}");
}

#[test]
fn a_scan_with_holes_gets_masks_and_counts_that_agree() {
    let Some(dir) = crate::mesh::io::test_data_dir() else { return };
    let (scan, _) = crate::mesh::io::load(&dir.join("bun_zipper.ply")).unwrap();
    let options = crate::simplify::SimplifyOptions {
        target_triangles: Some(800),
        injective: false,
        metro: None,
        fold_samples: 0,
        ..Default::default()
    };
    let (control, _, _) = crate::simplify::injective(&scan, &options, None).unwrap();
    let param = param_of(&control, &scan);
    let (atlas, _) =
        Atlas::generate(&control, &AtlasOptions { width: 512, height: 512, ..Default::default() }).unwrap();
    let baked = bake_image(&param, &control, &scan, &atlas, 512, 512, &BakeOptions::default(), None).unwrap();
    let r = &baked.report;
    let count = |bit: u8| baked.mask.iter().filter(|&&m| m & bit != 0).count() as u64;
    assert_eq!(count(bake::MASK_CHART), r.samples);
    assert_eq!(count(bake::MASK_GUTTER), r.gutter);
    assert_eq!(count(bake::MASK_COVERED), r.covered);
    assert_eq!(count(bake::MASK_FOLD), r.fold);
    assert_eq!(count(bake::MASK_RAY_FILLED), r.ray_filled);
    assert_eq!(count(bake::MASK_DIFFUSED), r.diffused);
    assert_eq!(r.covered + r.ray_filled + r.diffused, r.samples);
    assert_eq!(r.samples + r.empty, 512 * 512);
    // The bunny's open borders and holes leave gutter texels no detail covers and no normal
    // line reaches: they are diffused.
    assert!(r.diffused > 0 && r.ray_filled > 0, "{r:?}");
    assert!(r.coverage_fraction() > 0.95, "{r:?}");
    assert!(baked.values.iter().zip(&baked.mask).all(|(v, &m)| v.is_finite() && (m != 0 || *v == 0.0)));
    // Rebuilt, the open borders stay open (2^k edges per control border edge) and close to
    // the scan.
    let rebuilt = rebuild_image(&control, &atlas, &baked.values, 512, 512, 2).unwrap();
    assert_eq!(topology(&rebuilt).boundary_edges, 4 * topology(&control).boundary_edges);
    let m = crate::metro::metro(&scan, &rebuilt, &crate::metro::MetroOptions::default(), None).unwrap();
    assert!(m.forward.mean < 1e-3 * m.diagonal, "{:?}", m.forward);
    let unfilled = bake_image(
        &param,
        &control,
        &scan,
        &atlas,
        512,
        512,
        &BakeOptions { fill_holes: false, ..Default::default() },
        None,
    )
    .unwrap();
    assert_eq!(unfilled.report.unfilled, r.ray_filled + r.diffused);
}
