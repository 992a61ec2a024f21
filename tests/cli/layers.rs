//! `layermesh bake`, `rebuild`, `fit` and `animate`: the layers below the pipeline.

use super::*;

#[test]
fn bake_and_rebuild_round_trip_through_both_image_formats() {
    // A wavy height field over a flat 2 x 2 control: d is the height itself.
    let (control, detail) = (tmp("disp_control.obj"), tmp("disp_detail.ply"));
    layermesh::mesh::io::save(&grid(2, 0.0), &control).unwrap();
    layermesh::mesh::io::save(&wavy(60), &detail).unwrap();
    let height = |x: f32, y: f32| 0.05 * (6.0 * x).sin() * (4.0 * y).cos();
    for (name, png) in [("disp.png", true), ("disp.exr", false)] {
        let out = tmp(name);
        let v = json(
            &bin()
                .args(["bake", s(&control), s(&detail), "--size", "256", "-o", s(&out), "--json"])
                .output()
                .unwrap(),
        );
        for key in [
            "coverage_fraction",
            "fold_texels",
            "filled_texels",
            "utilisation",
            "quantisation_step",
            "chart_texels",
            "gutter_texels",
            "empty_texels",
        ] {
            assert!(v.get(key).is_some(), "{name}: missing {key}: {v}");
        }
        assert_eq!(v["atlas"], "generated");
        // The gutters beyond the square's open border have no detail: they are diffused.
        assert!(v["coverage_fraction"].as_f64().unwrap() > 0.95, "{v}");
        assert_eq!(
            v["filled_texels"].as_u64().unwrap(),
            v["chart_texels"].as_u64().unwrap() - v["covered_texels"].as_u64().unwrap()
        );
        assert_eq!(v["fold_texels"], 0);
        assert!(v["utilisation"].as_f64().unwrap() > 0.3);
        let step = v["quantisation_step"].as_f64();
        assert_eq!(step.is_some(), png, "{v}");
        if let Some(q) = step {
            // The range over 65535 codes: about 0.1 / 65535.
            assert!(q > 1e-6 && q < 3e-6, "{q}");
        }
        assert!(std::path::Path::new(&format!("{}.json", s(&out))).is_file());

        let rebuilt = tmp(&format!("{name}.l3.obj"));
        let v = json(
            &bin()
                .args([
                    "rebuild",
                    s(&control),
                    s(&out),
                    "--level",
                    "3",
                    "-o",
                    s(&rebuilt),
                    "--against",
                    s(&detail),
                ])
                .arg("--json")
                .output()
                .unwrap(),
        );
        assert_eq!(v["triangles"], 8 * 64);
        assert!(v["metro"]["forward"]["mean"].as_f64().unwrap() < 2e-3, "{v}");
        let (mesh, _) = layermesh::mesh::io::load(&rebuilt).unwrap();
        let worst = mesh.positions().iter().map(|p| (p.z - height(p.x, p.y)).abs()).fold(0.0, f32::max);
        // Level 3 samples the texels directly; the error is the bilinear texel error.
        assert!(worst < 2e-3, "{name}: {worst}");
    }
}

#[test]
fn bake_and_rebuild_refuse_bad_arguments() {
    let (control, detail) = (tmp("bad_control.obj"), tmp("bad_detail.ply"));
    layermesh::mesh::io::save(&grid(2, 0.0), &control).unwrap();
    layermesh::mesh::io::save(&wavy(10), &detail).unwrap();
    let e =
        stderr_of(&bin().args(["bake", s(&control), s(&detail), "-o", s(&tmp("x.tga"))]).output().unwrap());
    assert!(e.contains("tga"), "{e}");
    let e = stderr_of(&bin().args(["bake", s(&control), s(&detail)]).output().unwrap());
    assert!(e.contains("-o"), "{e}");
    let e = stderr_of(
        &bin()
            .args(["bake", s(&control), s(&detail), "--size", "0", "-o", s(&tmp("z.exr"))])
            .output()
            .unwrap(),
    );
    assert!(e.contains("width"), "{e}");
    // An image without its sidecar.
    let lone = tmp("lone.png");
    std::fs::write(&lone, b"not a png").unwrap();
    let _ = std::fs::remove_file(format!("{}.json", s(&lone)));
    let e = stderr_of(
        &bin()
            .args(["rebuild", s(&control), s(&lone), "--level", "2", "-o", s(&tmp("r.obj"))])
            .output()
            .unwrap(),
    );
    assert!(e.contains("sidecar") || e.contains(".json"), "{e}");
    let e = stderr_of(
        &bin()
            .args(["rebuild", s(&control), s(&lone), "--level", "9", "-o", s(&tmp("r.obj"))])
            .output()
            .unwrap(),
    );
    assert!(!e.is_empty());
    // A control mesh other than the one baked over.
    let out = tmp("mismatch.exr");
    json(
        &bin()
            .args(["bake", s(&control), s(&detail), "--size", "64", "-o", s(&out), "--json"])
            .output()
            .unwrap(),
    );
    let other = tmp("other_control.obj");
    layermesh::mesh::io::save(&grid(3, 0.0), &other).unwrap();
    let e = stderr_of(
        &bin()
            .args(["rebuild", s(&other), s(&out), "--level", "1", "-o", s(&tmp("r.obj"))])
            .output()
            .unwrap(),
    );
    assert!(e.contains("triangle"), "{e}");
}

/// A lumpy ellipsoid over `icosphere(levels)` (features that pin the correspondence), with
/// spherical UVs.
fn lumpy(levels: u32) -> Mesh {
    let sphere = icosphere(levels);
    let radius =
        |v: Vec3| 1.0 + 0.25 * (3.0 * v.x).sin() * (2.0 * v.y).cos() + 0.15 * (4.0 * v.z + 1.0).sin();
    let p = sphere.positions().iter().map(|&v| v * radius(v) * Vec3::new(1.5, 1.0, 0.8)).collect();
    let uv = sphere
        .positions()
        .iter()
        .map(|v| {
            glam::Vec2::new(
                0.5 + v.z.atan2(v.x) / std::f32::consts::TAU,
                0.5 + v.y.asin() / std::f32::consts::PI,
            )
        })
        .collect();
    Mesh::new(p, sphere.triangles().to_vec()).unwrap().with_uvs(uv).unwrap()
}

/// `mesh` rotated by `degrees` about a tilted axis through its centroid, scaled and shifted.
fn misaligned(mesh: &Mesh, degrees: f32, scale: f32, shift: Vec3) -> Mesh {
    let c = mesh.positions().iter().sum::<Vec3>() / mesh.vertex_count() as f32;
    let rot = glam::Quat::from_axis_angle(Vec3::new(0.3, 1.0, 0.2).normalize(), degrees.to_radians());
    let p = mesh.positions().iter().map(|&p| c + scale * (rot * (p - c)) + shift).collect();
    let mut m = Mesh::new(p, mesh.triangles().to_vec()).unwrap();
    if let Some(uvs) = mesh.uvs() {
        m = m.with_uvs(uvs.to_vec()).unwrap();
    }
    m
}

/// The fit test files: a misaligned coarse lumpy template (162 vertices) and its dense
/// version (2,562 vertices) as data, under `name`.
fn fit_files(name: &str) -> (PathBuf, PathBuf) {
    let (template, data) = (tmp(&format!("{name}-template.obj")), tmp(&format!("{name}-data.obj")));
    let t = misaligned(&lumpy(2), 20.0, 1.15, Vec3::new(0.3, 0.2, -0.25));
    layermesh::mesh::io::save(&t, &template).unwrap();
    layermesh::mesh::io::save(&lumpy(4), &data).unwrap();
    (template, data)
}

/// The last level's iteration cap for the synthetic fits (the default may stop just short).
const ITERATIONS: &str = "100";

#[test]
fn fit_json_has_the_documented_keys_and_fits_a_misaligned_template() {
    let (template, data) = fit_files("fit");
    let out = tmp("fit-out.obj");
    let _ = std::fs::remove_file(&out);
    let run = bin()
        .args(["fit", s(&template), s(&data), "-o", s(&out), "--json", "--iterations", ITERATIONS])
        .output()
        .unwrap();
    let v = json(&run);
    for key in [
        "iterations",
        "converged",
        "metro",
        "drift_rms",
        "seconds",
        "levels",
        "last_move",
        "initial_sigma",
        "final_sigma",
        "data_energy",
        "shape_energy",
        "landmark_rms",
        "matched_vertices",
        "points_used",
        "drift",
        "similarity",
        "template_vertices",
        "data_points",
        "welded_vertices",
        "output",
    ] {
        assert!(v.get(key).is_some(), "missing {key}: {v}");
    }
    assert_eq!(v["converged"], true, "{v}");
    assert_eq!(exit_code(&run), Some(0));
    assert_eq!((v["template_vertices"].as_u64(), v["data_points"].as_u64()), (Some(162), Some(2562)));
    assert_eq!((v["welded_vertices"].as_u64(), v["matched_vertices"].as_u64()), (Some(0), Some(162)));
    assert_eq!((v["matching"].as_str(), v["solver"].as_str()), (Some("rpm"), Some("linear")));
    assert_eq!(v["output"], s(&out));
    let iterations = v["iterations"].as_u64().unwrap();
    assert!(iterations >= v["levels"].as_u64().unwrap() && iterations > 1, "{v}");
    assert!(v["final_sigma"].as_f64().unwrap() < v["initial_sigma"].as_f64().unwrap());
    assert!(v["last_move"].as_f64().unwrap() <= 1e-4 * v["data_diagonal"].as_f64().unwrap());
    // The coarse template cannot follow the dense surface closer than its own chords do: the
    // fit's surface distances are measured against the true coarse shape's.
    let truth = tmp("fit-truth.obj");
    layermesh::mesh::io::save(&lumpy(2), &truth).unwrap();
    let own = json(&bin().args(["metro", s(&truth), s(&data), "--json"]).output().unwrap());
    let m = &v["metro"];
    for dir in ["forward", "backward"] {
        let (mean, floor) =
            (m[dir]["mean_relative"].as_f64().unwrap(), own[dir]["mean_relative"].as_f64().unwrap());
        assert!(
            mean < 1e-2 && mean < 2.0 * floor,
            "{dir} mean {mean} of the diagonal (the true shape's {floor}): {m}"
        );
    }
    assert_eq!(m["a"], s(&out));
    assert_eq!(m["b"], s(&data));
    let drift = v["drift_rms"].as_f64().unwrap();
    assert!(drift.is_finite() && drift < 0.1, "drift {drift}");
    assert_eq!(v["drift"]["rms"], v["drift_rms"]);
    for k in ["alpha_rms", "beta_rms", "h_rms", "max"] {
        assert!(v["drift"][k].as_f64().unwrap().is_finite(), "drift.{k}");
    }
    // The similarity undoes the misalignment: 1 / 1.15 and 20 degrees.
    let sim = &v["similarity"];
    let scale = sim["scale"].as_f64().unwrap();
    assert!((scale - 1.0 / 1.15).abs() < 0.03, "scale {scale}");
    let angle = sim["angle_degrees"].as_f64().unwrap();
    assert!((angle - 20.0).abs() < 5.0, "angle {angle}");
    assert_eq!(sim["rotation"].as_array().unwrap().len(), 4);
    assert_eq!(sim["translation"].as_array().unwrap().len(), 3);
    assert!(v["seconds"].as_f64().unwrap() > 0.0);

    // The file: the template's topology and UVs, moved onto the data.
    let (fitted, _) = layermesh::mesh::io::load(&out).unwrap();
    let (t, _) = layermesh::mesh::io::load(&template).unwrap();
    assert_eq!((fitted.vertex_count(), fitted.triangle_count()), (162, 320));
    assert_eq!(fitted.triangles(), t.triangles());
    assert_eq!(fitted.uvs(), t.uvs());

    // The text report, on one thread.
    let text = bin()
        .args(["fit", s(&template), s(&data), "-o", s(&out), "--threads", "1"])
        .args(["--iterations", ITERATIONS])
        .output()
        .unwrap();
    assert_eq!(exit_code(&text), Some(0), "{}", String::from_utf8_lossy(&text.stderr));
    let text = String::from_utf8_lossy(&text.stdout);
    for needle in ["converged after", "similarity", "drift", "hausdorff", "saved"] {
        assert!(text.contains(needle), "{needle}: {text}");
    }
    let help = bin().arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(help.contains("layermesh fit TEMPLATE DATA -o FITTED.obj [--landmarks FILE]"), "{help}");
    assert!(help.contains("exit status") && help.contains("is 3"), "{help}");
    assert!(!help.contains('@'), "an unfilled default: {help}");
}

#[test]
fn fit_reads_landmarks_and_welds_a_split_template() {
    let (template, data) = fit_files("fit-marks");
    // The template as a triangle soup: every triangle with its own three vertices, as glTF
    // models come split at their UV seams. Landmarks number the soup's vertices.
    let (t, _) = layermesh::mesh::io::load(&template).unwrap();
    let corners: Vec<u32> = t.triangles().iter().flatten().copied().collect();
    let soup_positions = corners.iter().map(|&v| t.positions()[v as usize]).collect();
    let soup_uvs = corners.iter().map(|&v| t.uvs().unwrap()[v as usize]).collect();
    let soup_triangles = (0..t.triangle_count() as u32).map(|f| [3 * f, 3 * f + 1, 3 * f + 2]).collect();
    let soup = Mesh::new(soup_positions, soup_triangles).unwrap().with_uvs(soup_uvs).unwrap();
    let soup_path = tmp("fit-soup.obj");
    layermesh::mesh::io::save(&soup, &soup_path).unwrap();
    // Landmarks on three soup vertices, onto where the template's vertices belong on the data
    // (lumpy(4) starts with lumpy(2)'s vertices).
    let truth = lumpy(4);
    let picks = [0usize, 77, 500];
    let mut text = String::from("# soup vertex, target x y z\n\n");
    for &k in &picks {
        let p = truth.positions()[corners[k] as usize];
        text += &format!("{k}  {} {} {}   # corner {k}\n", p.x, p.y, p.z);
    }
    let marks = tmp("fit-marks.txt");
    std::fs::write(&marks, text).unwrap();
    let out = tmp("fit-marks-out.obj");
    let v = json(
        &bin()
            .args(["fit", s(&soup_path), s(&data), "-o", s(&out), "--weld-template", "--json"])
            .args(["--iterations", ITERATIONS])
            .args(["--landmarks", s(&marks)])
            .output()
            .unwrap(),
    );
    assert_eq!(v["converged"], true, "{v}");
    assert_eq!((v["template_vertices"].as_u64(), v["welded_vertices"].as_u64()), (Some(960), Some(798)));
    assert_eq!((v["fitted_vertices"].as_u64(), v["landmarks"].as_u64()), (Some(162), Some(3)));
    let diag = v["data_diagonal"].as_f64().unwrap();
    assert!(v["landmark_rms"].as_f64().unwrap() < 0.01 * diag, "{v}");
    assert!(v["metro"]["backward"]["mean_relative"].as_f64().unwrap() < 1e-2, "{v}");
    // The output has the soup's vertices again (with their UVs); coincident ones stay together.
    let (fitted, _) = layermesh::mesh::io::load(&out).unwrap();
    assert_eq!((fitted.vertex_count(), fitted.triangle_count()), (960, 320));
    assert_eq!(fitted.uvs(), soup.uvs());
    for (k, &v) in corners.iter().enumerate() {
        let first = corners.iter().position(|&w| w == v).unwrap();
        assert_eq!(fitted.positions()[k], fitted.positions()[first]);
    }
    for &k in &picks {
        let d = fitted.positions()[k].distance(truth.positions()[corners[k] as usize]);
        assert!((d as f64) < 0.02 * diag, "landmark {k} is {d} off");
    }

    // Bad landmark files: `FILE: line N` errors, exit 1, nothing written.
    let _ = std::fs::remove_file(&out);
    let base = ["fit", s(&template), s(&data), "-o", s(&out)];
    let run_with = |option: &str, name: &str, contents: &str| {
        let file = tmp(name);
        std::fs::write(&file, contents).unwrap();
        let run = bin().args(base).args([option, s(&file)]).output().unwrap();
        assert_eq!(exit_code(&run), Some(1));
        stderr_of(&run)
    };
    let err = run_with("--landmarks", "fit-bad1.txt", "# header\n0 1 2 3\n\n5 0.5 0.5\n");
    assert!(err.contains("fit-bad1.txt: line 4") && err.contains("VERTEX X Y Z"), "{err}");
    let err = run_with("--landmarks", "fit-bad2.txt", "3 0.1 y 0.2\n");
    assert!(err.contains("fit-bad2.txt: line 1") && err.contains("'y'"), "{err}");
    let err = run_with("--landmarks", "fit-bad3.txt", "1 0 0 0\n162 0 0 0\n");
    assert!(err.contains("line 2") && err.contains("out of range") && err.contains("162 vertices"), "{err}");
    let err = run_with("--landmarks", "fit-bad4.txt", "-1 0 0 0\n");
    assert!(err.contains("line 1") && err.contains("'-1'"), "{err}");
    let err = run_with("--landmarks", "fit-bad5.txt", "1 0 nan 0\n");
    assert!(err.contains("line 1") && err.contains("'nan'"), "{err}");
    let err = run_with("--exclude", "fit-bad6.txt", "1 2 3\n4 five\n");
    assert!(err.contains("fit-bad6.txt: line 2") && err.contains("'five'"), "{err}");
    let err = run_with("--fix", "fit-bad7.txt", "# none\n170\n");
    assert!(err.contains("fit-bad7.txt: line 2") && err.contains("out of range"), "{err}");
    assert!(!out.exists(), "nothing is written on an error");
}

#[test]
fn fit_keeps_fixed_vertices_and_leaves_excluded_ones_to_the_shape() {
    let (template, data) = fit_files("fit-fix");
    let (fix, exclude) = (tmp("fit-fix.txt"), tmp("fit-exclude.txt"));
    std::fs::write(&fix, "# fixed\n0 5\n17\t# one more\n5\n").unwrap();
    std::fs::write(&exclude, "1 2\n3 4 # the cap\n\n").unwrap();
    let out = tmp("fit-fix-out.ply");
    let run = bin()
        .args(["fit", s(&template), s(&data), "-o", s(&out), "--json", "--no-prealign"])
        .args(["--fix", s(&fix), "--exclude", s(&exclude), "--no-metro"])
        .output()
        .unwrap();
    // Fixed vertices stop the similarity steps: the fit may need more iterations; either way
    // it reports and writes.
    assert!(matches!(exit_code(&run), Some(0 | 3)), "{}", String::from_utf8_lossy(&run.stderr));
    let v: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!((v["fixed_vertices"].as_u64(), v["excluded_vertices"].as_u64()), (Some(3), Some(4)));
    // The excluded vertices are never matched (the outlier slack may leave a few more out).
    let matched = v["matched_vertices"].as_u64().unwrap();
    assert!(matched <= 162 - 4 && matched > 150, "{matched}");
    assert_eq!(v["metro"], serde_json::Value::Null);
    let (fitted, _) = layermesh::mesh::io::load(&out).unwrap();
    let (t, _) = layermesh::mesh::io::load(&template).unwrap();
    for i in [0, 5, 17] {
        assert_eq!(fitted.positions()[i], t.positions()[i], "fixed vertex {i} moved");
    }
    for i in [1, 2, 3, 4] {
        assert_ne!(fitted.positions()[i], t.positions()[i], "excluded vertex {i} did not follow");
    }
}

#[test]
fn an_unconverged_fit_writes_its_result_warns_and_exits_3() {
    let (template, data) = fit_files("fit-short");
    let out = tmp("fit-short-out.obj");
    let _ = std::fs::remove_file(&out);
    // No move is within a zero tolerance: the single last-level iteration cannot converge.
    let run = bin()
        .args(["fit", s(&template), s(&data), "-o", s(&out), "--iterations", "1", "--tolerance", "0"])
        .args(["--json", "--no-metro"])
        .output()
        .unwrap();
    assert_eq!(exit_code(&run), Some(3), "{}", String::from_utf8_lossy(&run.stderr));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("warning: the fit did not converge"), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&run.stdout).expect("JSON even when unconverged");
    assert_eq!(v["converged"], false);
    assert!(v["last_move"].as_f64().unwrap() > 0.0);
    let (fitted, _) = layermesh::mesh::io::load(&out).unwrap();
    assert_eq!(fitted.vertex_count(), 162);
    let text = bin()
        .args(["fit", s(&template), s(&data), "-o", s(&out), "--iterations=1", "--tolerance=0", "--no-metro"])
        .output()
        .unwrap();
    assert_eq!(exit_code(&text), Some(3));
    assert!(String::from_utf8_lossy(&text.stdout).contains("NOT converged"));
}

#[test]
fn fit_errors_name_the_problem_and_write_nothing() {
    let (template, data) = fit_files("fit-err");
    let out = tmp("fit-err-out.obj");
    let _ = std::fs::remove_file(&out);
    let fails = |extra: &[&str]| {
        let run = bin().arg("fit").args(extra).output().unwrap();
        assert_eq!(exit_code(&run), Some(1), "{extra:?}");
        stderr_of(&run)
    };
    let err = fails(&[s(&template), "/nonexistent/data.obj", "-o", s(&out)]);
    assert!(err.contains("/nonexistent/data.obj") && err.contains("error"), "{err}");
    let err = fails(&[s(&template), s(&data)]);
    assert!(err.contains("-o"), "{err}");
    let err = fails(&[s(&template), "-o", s(&out)]);
    assert!(err.contains("TEMPLATE DATA"), "{err}");
    let err = fails(&[s(&template), s(&data), "-o", "fit.stl"]);
    assert!(err.contains(".obj or .ply"), "{err}");
    let err = fails(&[s(&template), s(&data), "-o", s(&out), "--iterations", "0"]);
    assert!(err.contains("--iterations is 0: must be at least 1"), "{err}");
    let err = fails(&[s(&template), s(&data), "-o", s(&out), "--anneal-rate", "1.5"]);
    assert!(err.contains("--anneal-rate is 1.5: must be in (0, 1)"), "{err}");
    let err = fails(&[s(&template), s(&data), "-o", s(&out), "--shape-weight", "heavy"]);
    assert!(err.contains("'heavy' is not a valid number"), "{err}");
    let err = fails(&[s(&template), s(&data), "-o", s(&out), "--weld"]);
    assert!(err.contains("unexpected argument '--weld'"), "{err}");
    // Robust matching needs at least as many points as template vertices.
    let err = fails(&[s(&data), s(&template), "-o", s(&out)]);
    assert!(err.contains("closest-point"), "{err}");
    assert!(!out.exists(), "nothing is written on an error");
}

#[test]
fn fit_with_closest_points_gradient_descent_and_point_data() {
    let (template, data) = fit_files("fit-cp");
    let out = tmp("fit-cp-out.obj");
    // A milder misalignment: closest points need a start near the answer.
    let near = misaligned(&lumpy(2), 5.0, 1.05, Vec3::new(0.05, 0.0, 0.0));
    layermesh::mesh::io::save(&near, &template).unwrap();
    let v = json(
        &bin()
            .args(["fit", s(&template), s(&data), "-o", s(&out), "--closest-point", "--json"])
            .args(["--iterations", ITERATIONS])
            .output()
            .unwrap(),
    );
    assert_eq!(
        (v["matching"].as_str(), v["converged"].as_bool()),
        (Some("closest_point"), Some(true)),
        "{v}"
    );
    assert!(v["metro"]["backward"]["mean_relative"].as_f64().unwrap() < 5e-3, "{v}");
    let v = json(
        &bin()
            .args([
                "fit",
                s(&template),
                s(&data),
                "-o",
                s(&out),
                "--gradient-descent",
                "--as-points",
                "--json",
            ])
            .args(["--iterations", ITERATIONS])
            .output()
            .unwrap(),
    );
    assert_eq!((v["solver"].as_str(), v["data_as"].as_str()), (Some("gradient_descent"), Some("points")));
    assert_eq!(v["data_points"], 2562);
    assert!(v["metro"]["backward"]["mean_relative"].as_f64().unwrap() < 5e-3, "{v}");
}

#[test]
fn fit_cesium_man_onto_the_smpl_body() {
    let Some(dir) = data_dir() else { return };
    let (template, data) = (dir.join("CesiumMan.glb"), dir.join("smpl_human_man.obj"));
    let out = tmp("fit-cesium-smpl.obj");
    let _ = std::fs::remove_file(&out);
    let run = bin()
        .args(["fit", s(&template), s(&data), "-o", s(&out), "--weld-template", "--json"])
        .output()
        .unwrap();
    let code = exit_code(&run);
    assert!(matches!(code, Some(0 | 3)), "{code:?}: {}", String::from_utf8_lossy(&run.stderr));
    let v: serde_json::Value = serde_json::from_slice(&run.stdout).expect("one JSON object on stdout");
    assert_eq!(v["converged"].as_bool(), Some(code == Some(0)));
    assert_eq!((v["template_vertices"].as_u64(), v["welded_vertices"].as_u64()), (Some(3273), Some(935)));
    assert_eq!(v["data_points"], 6890);
    for dir in ["forward", "backward"] {
        assert!(v["metro"][dir]["mean"].as_f64().unwrap().is_finite(), "{v}");
    }
    assert!(v["drift_rms"].as_f64().unwrap().is_finite());
    let (fitted, _) = layermesh::mesh::io::load(&out).unwrap();
    assert_eq!((fitted.vertex_count(), fitted.triangle_count()), (3273, 4672));
    assert!(fitted.uvs().is_some());
}

#[test]
fn animate_retargets_the_cmu_clip_onto_cesium_man_and_writes_a_glb() {
    let Some(dir) = data_dir() else { return };
    let model = dir.join("CesiumMan.glb");
    let out = tmp("animate_cmu.glb");
    let o = bin()
        .args([
            "animate",
            "--model",
            s(&model),
            "--motion",
            s(&dir.join("cmu_01_01.bvh")),
            "--step",
            "4",
            "-o",
            s(&out),
            "--json",
        ])
        .output()
        .unwrap();
    let v = json(&o);
    for key in [
        "model",
        "motion",
        "output",
        "bytes",
        "joints",
        "frames",
        "frame_time",
        "duration",
        "skinning",
        "control_vertices",
        "control_triangles",
        "weights_from",
        "skeleton_refit_rms",
        "detail",
        "detail_vertices",
        "retarget",
        "repairs",
        "notes",
        "skin_ms_median",
        "frame_ms_median",
        "seconds",
    ] {
        assert!(v.get(key).is_some(), "missing key {key}: {v}");
    }
    assert_eq!(v["joints"], 19);
    assert_eq!(v["frames"], 688, "2752 frames, every 4th");
    assert!((v["frame_time"].as_f64().unwrap() - 4.0 / 120.0).abs() < 1e-6);
    assert_eq!(v["control_vertices"], 2338);
    assert_eq!(v["weights_from"], "model");
    assert_eq!(v["retarget"]["method"], "structure");
    assert_eq!(v["retarget"]["pairs"], 19);
    assert_eq!(v["repairs"]["renormalized"], 210);
    assert!(v["detail"].is_null() && v["skeleton_refit_rms"].is_null());
    // The file reads back as a skinned model with the clip.
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(bytes.len() as u64, v["bytes"].as_u64().unwrap());
    let back = layermesh::skin::read_gltf_model(&bytes, "animate_cmu.glb", None).unwrap();
    assert_eq!((back.skeleton.len(), back.mesh.vertex_count(), back.clips.len()), (19, 2338, 1));
    assert_eq!(back.clips[0].frames.len(), 688);
    assert_eq!(back.repairs.renormalized, 0, "our weights sum to 1");

    // Errors name the problem.
    let err = |args: &[&str]| {
        let o = bin().args(args).output().unwrap();
        assert!(!o.status.success());
        stderr_of(&o)
    };
    let m = s(&model);
    assert!(err(&["animate", "--model", m, "-o", s(&out)]).contains("--motion <CLIP.bvh|CLIP.glb>"));
    assert!(err(&["animate", "--model", m, "--motion", m, "-o", "x.obj"]).contains("use a .glb name"));
    assert!(
        err(&["animate", "--model", m, "--motion", m, "-o", s(&out), "--frames", "9:3"])
            .contains("--frames 9:3")
    );
    assert!(
        err(&["animate", "--model", m, "--motion", m, "-o", s(&out), "--param", "p.lmp"])
            .contains("go together")
    );
    assert!(
        err(&["animate", "--model", s(&dir.join("horse.ply")), "--motion", m, "-o", s(&out)])
            .contains("horse.ply")
    );
}
