use super::*;
use crate::mesh::topology::tests::torus;
use crate::param::tests::{bumpy, icosphere};
use glam::DQuat;

/// A closed shape with features large enough to pin correspondence (a lumpy ellipsoid).
fn lumpy(levels: u32) -> Mesh {
    let s = icosphere(levels, 1.0);
    let p = s
        .positions()
        .iter()
        .map(|v| {
            let r = 1.0 + 0.25 * (3.0 * v.x).sin() * (2.0 * v.y).cos() + 0.15 * (4.0 * v.z + 1.0).sin();
            *v * r * Vec3::new(1.5, 1.0, 0.8)
        })
        .collect();
    Mesh::new(p, s.triangles().to_vec()).unwrap()
}

fn positions(mesh: &Mesh) -> Vec<DVec3> {
    mesh.positions().iter().map(|p| p.as_dvec3()).collect()
}

/// A small deterministic generator in [-1, 1).
struct Noise(u64);

impl Noise {
    fn next(&mut self) -> f64 {
        self.0 = crate::sampling::splitmix(self.0);
        crate::sampling::unit(self.0) * 2.0 - 1.0
    }

    fn vec(&mut self) -> DVec3 {
        DVec3::new(self.next(), self.next(), self.next())
    }
}

/// Largest distance between `a` mapped by its best similarity onto `b`, and `b`.
fn residual_after_similarity(a: &[DVec3], b: &[DVec3]) -> f64 {
    let s = Similarity::fit(a.iter().zip(b).map(|(&x, &y)| (x, y, 1.0)), true).unwrap();
    a.iter().zip(b).map(|(&x, &y)| s.apply(x).distance(y)).fold(0.0, f64::max)
}

#[test]
fn coordinates_are_invariant_to_similarity_and_energy_is_zero_at_rest() {
    let mesh = bumpy(2);
    let param = ShapeParam::new(&mesh);
    let x = positions(&mesh);
    assert!(param.energy(&x) < 1e-20);
    let s = Similarity {
        scale: 3.7,
        rotation: DQuat::from_axis_angle(DVec3::new(1.0, 2.0, -0.5).normalize(), 1.1),
        translation: DVec3::new(10.0, -4.0, 2.0),
    };
    let moved: Vec<DVec3> = x.iter().map(|&p| s.apply(p)).collect();
    assert!(param.energy(&moved) < 1e-18, "S after a similarity: {}", param.energy(&moved));
    let drift = param.drift(&moved);
    assert!(drift.max < 1e-9, "drift {drift:?}");
    // Every vertex of a closed mesh with valence >= 5 has one term per incident face.
    for i in 0..mesh.vertex_count() {
        assert!(param.vertex_terms(i).len() >= 5);
    }
    assert_eq!(param.degenerate_frames, 0);
    // A non-uniform stretch changes the local shape.
    let stretched: Vec<DVec3> = x.iter().map(|p| *p * DVec3::new(1.5, 1.0, 1.0)).collect();
    let d = param.drift(&stretched);
    assert!(d.alpha_rms > 1e-3 && d.h_rms > 1e-3, "{d:?}");
    assert!(param.energy(&stretched) > 1e-4);
}

#[test]
fn frames_reconstruct_the_vertex_and_use_the_opposite_vertices() {
    let mesh = icosphere(1, 1.0);
    let param = ShapeParam::new(&mesh);
    let x = positions(&mesh);
    for t in param.terms() {
        assert!(param.reconstruct(t, &x).distance(x[t.vertex as usize]) < 1e-12);
        let tri = mesh.triangles()[t.face as usize];
        let corners = param.frame_corners(t.face as usize);
        // On a closed mesh of valence >= 5 no corner falls back to the face's own vertices.
        assert!(corners.iter().all(|c| !tri.contains(c)));
    }
    assert_eq!(param.fallback_corners, 0);
}

#[test]
fn boundaries_and_valence_three_fall_back_to_the_faces_own_vertices() {
    // A tetrahedron: every opposite vertex is the fourth vertex, so two corners per frame fall
    // back; each face then constrains only its one vertex that is not a corner.
    let tet = Mesh::new(
        vec![Vec3::new(0.0, 0.0, 0.0), Vec3::X, Vec3::Y, Vec3::Z],
        vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]],
    )
    .unwrap();
    let param = ShapeParam::new(&tet);
    assert_eq!(param.fallback_corners, 8);
    assert_eq!(param.terms().len(), 4);
    assert!(param.energy(&positions(&tet)) < 1e-24);
    // An open grid: boundary edges have no neighbour.
    let grid = crate::metro::tests::grid(4, |x, y| 0.1 * (x * 3.0).sin() * y);
    let param = ShapeParam::new(&grid);
    assert!(param.fallback_corners > 0);
    assert!(param.energy(&positions(&grid)) < 1e-20);
    let corner_vertex_terms = param.vertex_terms(0).len();
    assert!(corner_vertex_terms <= 2);
    // A degenerate frame on the template gives no terms: a flat fan whose opposite vertices
    // are collinear.
    let flat = Mesh::new(
        vec![
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
        ],
        vec![[0, 1, 3], [1, 2, 3], [0, 4, 1], [1, 4, 2]],
    )
    .unwrap();
    let param = ShapeParam::new(&flat);
    assert!(param.degenerate_frames + param.fallback_corners > 0);
    assert!(param.energy(&positions(&flat)) < 1e-24);
}

/// Figure 4: a closed mesh with large random noise and a non-uniform stretch relaxes back to
/// its shape up to a similarity.
fn distorted(mesh: &Mesh, noise: f64, seed: u64) -> Vec<DVec3> {
    let diag = mesh.bbox_diagonal();
    let mut rng = Noise(seed);
    positions(mesh).iter().map(|&p| p * DVec3::new(1.6, 1.0, 0.7) + noise * diag * rng.vec()).collect()
}

#[test]
fn figure4_relaxation_restores_closed_meshes_up_to_a_similarity() {
    for (name, mesh) in [("bumpy sphere", bumpy(3)), ("torus", torus(24, 12))] {
        let start = distorted(&mesh, 0.03, 7);
        let rest = positions(&mesh);
        let diag = mesh.bbox_diagonal();
        let before = residual_after_similarity(&start, &rest) / diag;
        assert!(before > 0.05, "{name}: the distortion is severe ({before})");
        // Eq 4 moves each vertex by its own terms only (not the full gradient of S, which also
        // moves the frame corners): on the sphere it restores the shape, on the torus it
        // wanders off (measured: residual 0.26 after 2,000 steps), so only the linear solver,
        // which minimises the whole energy, is held to the bound there.
        let solvers: &[(Solver, u32)] = if name == "torus" {
            &[(Solver::Linear, 500)]
        } else {
            &[(Solver::Linear, 500), (Solver::GradientDescent, 2000)]
        };
        for &(solver, cap) in solvers {
            let (x, report) = relax(&mesh, &start, solver, cap, 1e-7).unwrap();
            let after = residual_after_similarity(&x, &rest) / diag;
            eprintln!(
                "{name}, {solver:?}: residual {before:.3e} -> {after:.3e} in {} iterations, S {:.3e} -> {:.3e}",
                report.iterations, report.initial_energy, report.final_energy
            );
            assert!(after <= 1e-3, "{name}, {solver:?}: residual {after} of the diagonal");
            assert!(report.final_energy < 1e-6 * report.initial_energy, "{name}, {solver:?}: {report:?}");
        }
    }
}

#[test]
fn gradient_descent_eq4_lowers_the_energy_monotonically_from_noise() {
    let mesh = bumpy(2);
    let start = distorted(&mesh, 0.01, 3);
    let param = ShapeParam::new(&mesh);
    let mut x = start.clone();
    let mut last = param.energy(&x);
    for _ in 0..20 {
        x = relax(&mesh, &x, Solver::GradientDescent, 5, 0.0).unwrap().0;
        let e = param.energy(&x);
        assert!(e < last, "S rose from {last} to {e}");
        last = e;
    }
    assert!(last < 0.05 * param.energy(&start));
}

/// A misaligned, non-rigidly perturbed copy of `mesh`: rotation `degrees` about a tilted axis,
/// translation `shift` x the diagonal, scale `scale`, plus a smooth wave of `wave` x the diagonal.
fn misaligned(mesh: &Mesh, degrees: f64, shift: f64, scale: f64, wave: f64) -> Mesh {
    let diag = mesh.bbox_diagonal();
    let x = positions(mesh);
    let c = x.iter().sum::<DVec3>() / x.len() as f64;
    let rot = DQuat::from_axis_angle(DVec3::new(0.3, 1.0, 0.2).normalize(), degrees.to_radians());
    let moved = x
        .iter()
        .map(|&p| {
            let q = (p - c) / diag * 6.0;
            let p = p + wave
                * diag
                * DVec3::new((q.y * 1.3 + 0.4).sin(), (q.z * 1.7).sin(), (q.x * 1.1 + 1.0).cos());
            (c + scale * (rot * (p - c)) + shift * diag * DVec3::new(0.6, 0.5, -0.6)).as_vec3()
        })
        .collect();
    Mesh::new(moved, mesh.triangles().to_vec()).unwrap()
}

fn vertex_rms(a: &Mesh, b: &[DVec3]) -> f64 {
    (a.positions().iter().zip(b).map(|(p, q)| p.as_dvec3().distance_squared(*q)).sum::<f64>()
        / b.len() as f64)
        .sqrt()
}

#[test]
fn fits_a_perturbed_template_back_onto_its_surface() {
    let truth = lumpy(3);
    let data_mesh = lumpy(5);
    let diag = data_mesh.bbox_diagonal();
    let template = misaligned(&truth, 25.0, 0.2, 1.15, 0.01);
    for solver in [Solver::Linear, Solver::GradientDescent] {
        let options = FitOptions { solver, ..Default::default() };
        let (fitted, report) = fit(&template, &FitData::from_mesh(&data_mesh), &options, None).unwrap();
        let m = report.metro.unwrap();
        let err = vertex_rms(&fitted, &positions(&truth)) / diag;
        eprintln!(
            "{solver:?}: vertex rms {err:.2e}, metro {:.2e}/{:.2e}, drift {:.2e}, {} iterations, converged {} (last move {:.2e})",
            m.forward.mean / diag,
            m.backward.mean / diag,
            report.drift.rms,
            report.iterations,
            report.converged,
            report.last_move / diag
        );
        // On a closed smooth shape the vertices may slide along the surface (a few degrees of
        // rotation cost little): the surface distance and the drift are the measure here; the
        // horse test below checks vertex positions.
        assert!(m.forward.mean < 2e-3 * diag && m.backward.mean < 2e-3 * diag, "{solver:?}: {m:?}");
        assert!(
            report.drift.rms < 0.05 && err < 0.06,
            "{solver:?}: drift {:?}, vertex rms {err}",
            report.drift
        );
        assert_eq!(fitted.triangles(), template.triangles());
        assert_eq!(report.matched_vertices, template.vertex_count());
    }
}

#[test]
fn rpm_converges_from_misalignment_where_closest_point_does_not() {
    // The paper's formulation (alternating assignment and vertex updates, no similarity steps)
    // on a real scan: a 2,500-triangle control mesh rotated 30 degrees, moved 20 % of the
    // diagonal, scaled 15 % and bent, fitted back without any pre-alignment.
    let Some(dir) = crate::mesh::io::test_data_dir() else { return };
    let (scan, _) = crate::mesh::io::load(&dir.join("horse.ply")).unwrap();
    let qem = crate::simplify::SimplifyOptions {
        target_triangles: Some(2500),
        injective: false,
        metro: None,
        fold_samples: 0,
        ..Default::default()
    };
    let (control, _, _) = crate::simplify::injective(&scan, &qem, None).unwrap();
    let diag = scan.bbox_diagonal();
    let template = misaligned(&control, 30.0, 0.2, 1.15, 0.02);
    let data = FitData::from_mesh(&scan);
    let mut errors = Vec::new();
    for matching in [Matching::Rpm, Matching::ClosestPoint] {
        let options =
            FitOptions { matching, prealign: PreAlign::None, similarity_steps: false, ..Default::default() };
        let (fitted, report) = fit(&template, &data, &options, None).unwrap();
        let m = report.metro.unwrap();
        let err = vertex_rms(&fitted, &positions(&control)) / diag;
        eprintln!(
            "{matching:?}: vertex rms {err:.3e}, metro mean {:.3e}/{:.3e}, hausdorff {:.3e}, drift {:.3e}",
            m.forward.mean / diag,
            m.backward.mean / diag,
            m.hausdorff / diag,
            report.drift.rms
        );
        errors.push((err, m.backward.mean / diag, m.hausdorff / diag));
    }
    let (rpm, closest) = (errors[0], errors[1]);
    assert!(rpm.0 < 1e-2 && rpm.1 < 1.5e-3 && rpm.2 < 3e-2, "RPM did not converge: {rpm:?}");
    assert!(closest.0 > 3e-2 && closest.2 > 0.1, "closest point converged after all: {closest:?}");

    // The default pipeline (pre-alignment and similarity steps) takes 30 degrees either way;
    // at 60 degrees closest points lock onto the wrong parts and RPM does not.
    let template = misaligned(&control, 60.0, 0.2, 1.15, 0.02);
    let mut errors = Vec::new();
    for matching in [Matching::Rpm, Matching::ClosestPoint] {
        let (fitted, report) =
            fit(&template, &data, &FitOptions { matching, ..Default::default() }, None).unwrap();
        let m = report.metro.unwrap();
        let err = vertex_rms(&fitted, &positions(&control)) / diag;
        eprintln!(
            "{matching:?}, defaults, 60 degrees: vertex rms {err:.3e}, hausdorff {:.3e}",
            m.hausdorff / diag
        );
        errors.push((err, m.hausdorff / diag));
    }
    assert!(errors[0].0 < 1e-2 && errors[0].1 < 3e-2, "RPM at 60 degrees: {:?}", errors[0]);
    assert!(errors[1].0 > 3e-2 && errors[1].1 > 0.1, "closest point at 60 degrees: {:?}", errors[1]);
}

fn mesh_points(mesh: &Mesh) -> Vec<Vec3> {
    mesh.positions().to_vec()
}

#[test]
fn fixed_excluded_and_landmarked_vertices_do_what_they_say() {
    let template = misaligned(&lumpy(2), 10.0, 0.05, 1.0, 0.01);
    let data_mesh = lumpy(4);
    let data = FitData::from_points(&mesh_points(&data_mesh)).unwrap();
    let fixed = vec![0u32, 5, 17];
    let excluded = vec![1u32, 2, 3, 4];
    // Landmark vertex 10 onto a point well off the surface: the spring must win over the data.
    let target = positions(&data_mesh)[10] * 1.05;
    let options = FitOptions {
        prealign: PreAlign::None,
        fixed: fixed.clone(),
        excluded: excluded.clone(),
        landmarks: vec![Landmark { vertex: 10, target }],
        landmark_weight: 100.0,
        ..Default::default()
    };
    let (fitted, report) = fit(&template, &data, &options, None).unwrap();
    for &v in &fixed {
        assert_eq!(fitted.positions()[v as usize], template.positions()[v as usize]);
    }
    assert_eq!(report.matched_vertices, template.vertex_count() - excluded.len());
    assert!(report.landmark_rms < 0.02 * data_mesh.bbox_diagonal(), "landmark rms {}", report.landmark_rms);
    assert!(fitted.positions()[10].as_dvec3().distance(target) < 0.02 * data_mesh.bbox_diagonal());
    // The excluded vertices still follow through the shape term.
    let diag = data_mesh.bbox_diagonal();
    for &v in &excluded {
        let p = fitted.positions()[v as usize].as_dvec3();
        let d = p.distance(positions(&lumpy(2))[v as usize]);
        assert!(d < 0.05 * diag, "excluded vertex {v} is {d} from its true place");
    }
}

#[test]
fn outliers_and_holes_in_the_data_do_not_break_the_fit() {
    let truth = lumpy(3);
    let data_mesh = lumpy(5);
    let diag = data_mesh.bbox_diagonal();
    let surface = crate::spatial::TriangleBvh::from_mesh(&data_mesh);
    let mut rng = Noise(99);
    // A hole (no data above z = 0.5), and separately 10 % outliers scattered through a box twice
    // the shape's size (voxel subsampling keeps isolated outliers, so at fine levels they are
    // far more than 10 % of the subsample).
    let all = mesh_points(&data_mesh);
    let holed: Vec<Vec3> = all.iter().copied().filter(|p| p.z < 0.5).collect();
    let mut noisy = all.clone();
    for _ in 0..all.len() / 10 {
        noisy.push((2.0 * rng.vec()).as_vec3());
    }
    let template = misaligned(&truth, 20.0, 0.1, 1.1, 0.01);
    for (name, pts, bound) in [("hole", holed, 5e-3), ("outliers", noisy, 2.5e-3)] {
        let data = FitData::from_points(&pts).unwrap();
        // The paper's fit, then the default with the point-to-plane refinement after it: the
        // refinement must not undo the robustness (it only moves vertices with data in reach).
        let mut means = Vec::new();
        for refine_iterations in [0, FitOptions::default().refine_iterations] {
            let options = FitOptions { refine_iterations, ..Default::default() };
            let (fitted, report) = fit(&template, &data, &options, None).unwrap();
            let m = crate::metro::metro(&fitted, &data_mesh, &crate::metro::MetroOptions::default(), None)
                .unwrap();
            eprintln!(
                "{name}, refine {refine_iterations}: metro to the clean surface {:.3e}/{:.3e}, drift {:.3e}",
                m.forward.mean / diag,
                m.backward.mean / diag,
                report.drift.rms
            );
            assert!(m.forward.mean < bound * diag && m.backward.mean < bound * diag, "{name}: {m:?}");
            // Fitting the data's finer lumps bends the template's frames: drift rises with the
            // refinement (measured 0.049 -> 0.053 with the hole, 0.065 -> 0.091 with outliers).
            let drift_bound = if refine_iterations == 0 { 0.08 } else { 0.12 };
            assert!(report.drift.rms < drift_bound, "{name}: drift {:?}", report.drift);
            // Vertices over the hole are carried by the shape term onto the missing surface.
            let worst = fitted
                .positions()
                .iter()
                .filter(|p| p.z > 0.6)
                .map(|p| surface.closest_point(p.as_dvec3()).unwrap().distance() / diag)
                .fold(0.0, f64::max);
            assert!(worst < 0.05, "{name}: a vertex over the hole is {worst} of the diagonal off");
            means.push((m.forward.mean, m.backward.mean));
        }
        assert!(
            means[1].0 < means[0].0 && means[1].1 < means[0].1,
            "{name}: refinement did not help: {means:?}"
        );
    }
}

/// A quadric simplification of `scan` to `triangles`, perturbed as the issue describes, fitted
/// back with and without the refinement: (quadric, paper's fit, default fit) Metro means, each
/// the average of both directions, relative to the diagonal.
fn fit_against_quadric(scan: &Mesh, triangles: usize) -> (f64, f64, f64) {
    let qem = crate::simplify::SimplifyOptions {
        target_triangles: Some(triangles),
        injective: false,
        metro: None,
        fold_samples: 0,
        ..Default::default()
    };
    let (control, _, _) = crate::simplify::injective(scan, &qem, None).unwrap();
    let diag = scan.bbox_diagonal();
    let metro_options = FitOptions::default().metro.unwrap();
    let mean = |m: &Mesh| {
        let r = crate::metro::metro(m, scan, &metro_options, None).unwrap();
        (r.forward.mean + r.backward.mean) / 2.0 / diag
    };
    // 25 degrees, 15 % of the diagonal, 10 % larger, a 3 % bend.
    let template = misaligned(&control, 25.0, 0.15, 1.10, 0.03);
    let data = FitData::from_mesh(scan);
    let fitted = |refine_iterations| {
        let options = FitOptions { refine_iterations, metro: None, ..Default::default() };
        let (m, r) = fit(&template, &data, &options, None).unwrap();
        assert!(r.converged);
        assert_eq!(m.triangles(), control.triangles());
        if refine_iterations > 0 {
            assert!(r.refine.plane_rms_after < 0.5 * r.refine.plane_rms_before, "{:?}", r.refine);
        }
        mean(&m)
    };
    (mean(&control), fitted(0), fitted(FitOptions::default().refine_iterations))
}

#[test]
fn the_refined_fit_is_as_close_as_a_quadric_simplification() {
    // Generated: the lumpy shape at 20,480 triangles, its 1,000-triangle quadric control.
    let (quadric, paper, refined) = fit_against_quadric(&lumpy(5), 1000);
    eprintln!("lumpy: quadric {quadric:.3e}, paper's fit {paper:.3e}, refined {refined:.3e}");
    assert!(refined <= 1.5 * quadric && refined < paper, "lumpy: {quadric} {paper} {refined}");
    // A real scan: the horse's 2,500-triangle control (measured 3.55e-4 quadric, 8.1e-4 for
    // the paper's fit, 3.1e-4 refined).
    let Some(dir) = crate::mesh::io::test_data_dir() else { return };
    let (scan, _) = crate::mesh::io::load(&dir.join("horse.ply")).unwrap();
    let (quadric, paper, refined) = fit_against_quadric(&scan, 2500);
    eprintln!("horse: quadric {quadric:.3e}, paper's fit {paper:.3e}, refined {refined:.3e}");
    assert!(paper > 1.5 * quadric, "the paper's fit is already close: {quadric} {paper}");
    assert!(refined <= 1.5 * quadric, "horse: {quadric} {paper} {refined}");
}

#[test]
fn the_result_does_not_depend_on_the_thread_count() {
    let template = misaligned(&lumpy(2), 15.0, 0.1, 1.1, 0.01);
    let data_mesh = lumpy(4);
    let data = FitData::from_mesh(&data_mesh);
    for matching in [Matching::Rpm, Matching::Symmetric] {
        let options = FitOptions { matching, ..Default::default() };
        let run = |threads| {
            crate::parallel::with_threads(threads, || fit(&template, &data, &options, None).unwrap()).unwrap()
        };
        let (a, ra) = run(1);
        let (b, rb) = run(2);
        assert_eq!(
            crate::mesh::io::test_util::bits3(a.positions()),
            crate::mesh::io::test_util::bits3(b.positions()),
            "{matching:?}"
        );
        assert_eq!(ra.iterations, rb.iterations);
        assert_eq!(ra.data_energy.to_bits(), rb.data_energy.to_bits());
    }
}

#[test]
fn an_unconverged_fit_says_so_and_bad_input_is_rejected() {
    let template = misaligned(&lumpy(2), 15.0, 0.1, 1.1, 0.01);
    let data_mesh = lumpy(4);
    let data = FitData::from_mesh(&data_mesh);
    let short = FitOptions { iterations_per_level: 1, final_iterations: 1, ..Default::default() };
    let (_, report) = fit(&template, &data, &short, None).unwrap();
    assert!(!report.converged && report.last_move > 0.0);

    let too_few = FitData::from_points(&mesh_points(&data_mesh)[..10]).unwrap();
    assert!(matches!(fit(&template, &too_few, &FitOptions::default(), None), Err(Error::InvalidArgument(_))));
    let closest = FitOptions { matching: Matching::ClosestPoint, ..Default::default() };
    assert!(fit(&template, &too_few, &closest, None).is_ok());
    let mut nan = mesh_points(&data_mesh);
    nan[7].y = f32::NAN;
    assert!(matches!(
        FitData::from_points(&nan),
        Err(Error::NonFinite { element: Element::Point, index: 7, component: 1 })
    ));
    let n = template.vertex_count() as u32;
    let bad = [
        (
            FitOptions { landmarks: vec![Landmark { vertex: n, target: DVec3::ZERO }], ..Default::default() },
            "landmarks",
        ),
        (
            FitOptions { landmarks: vec![Landmark { vertex: 0, target: DVec3::NAN }], ..Default::default() },
            "landmarks",
        ),
        (FitOptions { fixed: vec![n], ..Default::default() }, "fixed"),
        (FitOptions { excluded: vec![n + 5], ..Default::default() }, "excluded"),
        (FitOptions { anneal_rate: 1.0, ..Default::default() }, "anneal_rate"),
        (FitOptions { shape_weight: -1.0, ..Default::default() }, "shape_weight"),
        (FitOptions { final_sigma: Some(0.0), ..Default::default() }, "final_sigma"),
        (FitOptions { support: f64::NAN, ..Default::default() }, "support"),
        (FitOptions { final_iterations: 0, ..Default::default() }, "final_iterations"),
    ];
    for (options, field) in bad {
        match fit(&template, &data, &options, None) {
            Err(Error::Option(e)) => assert_eq!(e.field, field, "{e}"),
            other => {
                panic!("expected an option error naming {field}, got {:?}", other.map(|r| r.1.iterations))
            }
        }
    }
    let e = fit(&template, &data, &FitOptions { fixed: vec![n], ..Default::default() }, None).unwrap_err();
    assert_eq!(e.to_string(), format!("fixed[0] is {n}, out of range: the template has {n} vertices"));
    // Cancelling through the progress sink.
    let cancel = |_: f32| std::ops::ControlFlow::Break(());
    assert!(matches!(fit(&template, &data, &FitOptions::default(), Some(&cancel)), Err(Error::Cancelled)));
}

/// Sphere points and a thin finger sticking out of it along +x (radius 0.12, to x = 1.8):
/// a part of the data that no vertex of a sphere template is close to.
fn sphere_with_finger() -> Vec<Vec3> {
    let mut points = icosphere(4, 1.0)
        .positions()
        .iter()
        .copied()
        .filter(|p| p.y * p.y + p.z * p.z > 0.0144 || p.x < 0.0)
        .collect::<Vec<_>>();
    for i in 0..60 {
        for k in 0..16 {
            let a = k as f32 * std::f32::consts::TAU / 16.0;
            points.push(Vec3::new(0.99 + 0.8 * i as f32 / 59.0, 0.12 * a.cos(), 0.12 * a.sin()));
        }
    }
    points
}

#[test]
fn symmetric_matching_reaches_data_that_no_vertex_is_close_to() {
    let template = icosphere(3, 1.0);
    let points = sphere_with_finger();
    let data = FitData::from_points(&points).unwrap();
    let tip = DVec3::new(1.79, 0.0, 0.0);
    let mut reach = Vec::new();
    for matching in [Matching::ClosestPoint, Matching::Symmetric] {
        let options = FitOptions { matching, prealign: PreAlign::None, metro: None, ..Default::default() };
        let (fitted, report) = fit(&template, &data, &options, None).unwrap();
        // How far the fitted surface's farthest vertex along the finger got, and how far the
        // finger's tip is from the nearest vertex (brute force).
        let x_max = fitted.positions().iter().map(|p| p.x as f64).fold(f64::MIN, f64::max);
        let gap = fitted.positions().iter().map(|p| p.as_dvec3().distance(tip)).fold(f64::MAX, f64::min);
        eprintln!("{matching:?}: x max {x_max:.3}, tip gap {gap:.3}, drift {:.3}", report.drift.rms);
        assert_eq!(fitted.triangles(), template.triangles());
        reach.push((x_max, gap));
    }
    let (one_way, both) = (reach[0], reach[1]);
    // Closest points one way leave most of the finger alone (measured: the farthest vertex at
    // x = 1.33, 0.46 from the tip); the data's pull draws the sphere out along it (0.17).
    assert!(one_way.0 < 1.45, "closest point reached into the finger: {one_way:?}");
    assert!(
        both.0 > one_way.0 + 0.3 && both.1 < 0.5 * one_way.1,
        "symmetric: {both:?}, one way: {one_way:?}"
    );
}

#[test]
fn data_pulls_merge_into_each_vertex_as_a_weighted_mean() {
    // Against a brute-force definition: each data point pulls its nearest vertex within the
    // reach with weight DATA_PULL_MASS x total vertex mass / points; the vertex's target is the
    // weighted mean of its own match and its pulls, and the spread their weighted variance.
    let x: Vec<DVec3> = (0..7).map(|i| DVec3::new(i as f64, (i * i % 3) as f64 * 0.5, 0.0)).collect();
    let mut noise = Noise(7);
    let points: Vec<DVec3> =
        (0..300).map(|_| noise.vec() * DVec3::new(4.0, 2.0, 0.5) + DVec3::new(3.0, 0.5, 0.0)).collect();
    let data = matching::DataSet {
        points: &points,
        normals: None,
        tree: crate::spatial::PointTree::new(&points),
        surface: None,
    };
    let mass: Vec<f64> = (0..7).map(|i| 0.5 + 0.1 * i as f64).collect();
    let excluded = vec![false, false, true, false, false, false, false];
    let params = matching::MatchParams {
        sigma: 0.4,
        support: 3.0,
        sinkhorn_iterations: 0,
        normal_agreement: None,
        excluded: &excluded,
        vertex_mass: &mass,
        vertex_slack: false,
    };
    let own: Vec<matching::Assignment> = (0..7)
        .map(|i| match i {
            5 => matching::Assignment::default(),
            _ => matching::Assignment {
                weight: mass[i],
                target: x[i] + DVec3::new(0.0, 0.0, 0.1),
                spread: 0.0,
            },
        })
        .collect();
    let mut merged = own.clone();
    matching::add_data_pulls(&data, &x, &params, &mut merged);
    let w = matching::DATA_PULL_MASS * mass.iter().sum::<f64>() / points.len() as f64;
    let reach = 3.0 * 0.4;
    for i in 0..7 {
        let mut ys: Vec<(f64, DVec3)> = Vec::new();
        if own[i].weight > 0.0 {
            ys.push((own[i].weight, own[i].target));
        }
        for p in &points {
            let (nearest, d) =
                (0..7).map(|j| (j, x[j].distance(*p))).min_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
            if nearest == i && d <= reach && !excluded[i] {
                ys.push((w, *p));
            }
        }
        let total: f64 = ys.iter().map(|y| y.0).sum();
        let a = &merged[i];
        assert!((a.weight - total).abs() <= 1e-12 * total.max(1.0), "vertex {i}: {} vs {total}", a.weight);
        if total == 0.0 {
            continue;
        }
        let mean = ys.iter().map(|y| y.1 * y.0).sum::<DVec3>() / total;
        let spread: f64 = ys.iter().map(|y| y.0 * y.1.distance_squared(mean)).sum();
        assert!(a.target.distance(mean) < 1e-12, "vertex {i}: {} vs {mean}", a.target);
        assert!((a.spread - spread).abs() < 1e-9 * spread.max(1.0), "vertex {i}: {} vs {spread}", a.spread);
    }
    // The excluded vertex is not pulled, and a vertex without its own match still is.
    assert_eq!(merged[2].weight, own[2].weight);
    assert!(merged[5].weight > 0.0);
}
