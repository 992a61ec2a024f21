//! `layermesh pipeline` (scan and views) and `layermesh hull`.

use super::*;

/// A pipeline run that must fail: exit status 1, the stage named on stderr, nothing on stdout.
fn pipeline_fails(args: &[&str], stage: &str) -> String {
    let out = bin().arg("pipeline").args(args).output().unwrap();
    assert_eq!(out.status.code(), Some(1), "{args:?}");
    assert!(out.stdout.is_empty());
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(err.contains(&format!("stage '{stage}'")), "{args:?}: {err}");
    err
}

#[test]
fn pipeline_errors_name_the_stage_and_write_nothing() {
    let scan = tmp("pipeline-sphere.obj");
    layermesh::mesh::io::save(&icosphere(3), &scan).unwrap();
    let out = tmp("pipeline-out");
    let _ = std::fs::remove_dir_all(&out);
    let o = s(&out);

    let err = pipeline_fails(&["--scan", "/nonexistent/scan.ply", "-o", o], "load");
    assert!(err.contains("/nonexistent/scan.ply") && err.contains("nothing was written"), "{err}");
    // A template must be a skinned glTF.
    let err = pipeline_fails(&["--scan", s(&scan), "--template", s(&scan), "-o", o], "load");
    assert!(err.contains("pipeline-sphere.obj"), "{err}");
    let err = pipeline_fails(&["--scan", s(&scan), "--map", "8", "-o", o], "options");
    assert!(err.contains("--map is 8"), "{err}");
    let err = pipeline_fails(&["--scan", s(&scan), "--map-step", "0.01", "-o", o], "options");
    assert!(err.contains("--map-step is 0.01"), "{err}");
    let err = pipeline_fails(&["--scan", s(&scan), "--faces", "2", "-o", o], "options");
    assert!(err.contains("faces"), "{err}");
    assert!(!out.exists(), "no output directory after failed runs");

    // An existing directory that is not a pipeline result is refused, untouched.
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let err = pipeline_fails(&["--scan", s(&scan), "-o", o], "output");
    assert!(err.contains("not an earlier pipeline result"), "{err}");
    assert_eq!(std::fs::read_to_string(out.join("notes.txt")).unwrap(), "mine");
    std::fs::remove_dir_all(&out).unwrap();

    // Usage errors come before any stage.
    let bad = bin().args(["pipeline", "-o", o]).output().unwrap();
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("pipeline needs --scan SCAN"));
    let bad = bin().args(["pipeline", "--scan", s(&scan), "-o", o, "--up", "w"]).output().unwrap();
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--up w: expected x, y or z"));
}

#[test]
fn pipeline_json_reports_every_stage_and_level() {
    let scan = tmp("pipeline-json-sphere.obj");
    layermesh::mesh::io::save(&icosphere(4), &scan).unwrap();
    let out = tmp("pipeline-json-out");
    let _ = std::fs::remove_dir_all(&out);
    let args = ["--faces", "100", "--map", "128", "--level", "2", "--metro-samples", "5000"];
    let result = bin()
        .args(["pipeline", "--scan", s(&scan), "-o", s(&out), "--picture-size", "96", "--json"])
        .args(args)
        .output()
        .unwrap();
    let v = json(&result);
    let names: Vec<&str> =
        v["stages"].as_array().unwrap().iter().map(|s| s["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        ["load", "control", "param", "displacement", "levels", "skin", "animation", "pictures", "report"]
    );
    assert_eq!(v["path"], "no template");
    assert_eq!(v["out_dir"], s(&out));
    assert_eq!(v["levels"].as_array().unwrap().len(), 3);
    let mean = |l: usize| v["levels"][l]["metro"]["forward"]["mean_relative"].as_f64().unwrap();
    assert!(mean(2) < mean(1) && mean(1) < mean(0), "{} {} {}", mean(0), mean(1), mean(2));
    assert!(v["sizes"]["layered_glb"].as_u64().unwrap() > 0);
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(written["levels"], v["levels"]);
    // Progress to a log (stderr is a pipe here): at most one line a second per stage.
    let stderr = String::from_utf8_lossy(&result.stderr);
    for stage in v["stages"].as_array().unwrap() {
        let (name, seconds) = (stage["name"].as_str().unwrap(), stage["seconds"].as_f64().unwrap());
        let lines =
            stderr.lines().filter(|l| l.starts_with(&format!("{name}: ")) && l.ends_with('%')).count();
        assert!(lines as f64 <= seconds.floor(), "{lines} lines for {name} in {seconds} s:\n{stderr}");
    }
    std::fs::remove_dir_all(&out).unwrap();
}

fn sphere_rig(dir: &std::path::Path) -> PathBuf {
    use layermesh::hull::{rig, testdata};
    std::fs::create_dir_all(dir).unwrap();
    let sphere = layermesh::demo::mesher::mesh_implicit(
        &|p: glam::DVec3| p.length() - 0.5,
        glam::DVec3::splat(-0.6),
        glam::DVec3::splat(0.6),
        0.03,
    )
    .unwrap();
    let cameras = testdata::rig_around(&sphere, &testdata::ring(4), 200, 160);
    let silhouettes = testdata::render_silhouettes(&sphere, &cameras, 200, 160).unwrap();
    rig::write_rig(dir, &cameras, &silhouettes).unwrap()
}

#[test]
fn hull_json_has_the_documented_keys_and_a_closed_mesh() {
    let dir = tmp("hull-rig");
    let rig = sphere_rig(&dir);
    let out = tmp("hull.ply");
    let _ = std::fs::remove_file(&out);
    let v = json(
        &bin()
            .args([
                "hull",
                rig.to_str().unwrap(),
                "-o",
                out.to_str().unwrap(),
                "--resolution",
                "64",
                "--json",
            ])
            .output()
            .unwrap(),
    );
    for key in ["vertices", "triangles", "voxels_occupied", "views", "resolution", "seconds", "bounds"] {
        assert!(!v[key].is_null(), "no '{key}' in {v}");
    }
    assert_eq!(v["resolution"], 64);
    let views = v["views"].as_array().unwrap();
    assert_eq!(views.len(), 4);
    for view in views {
        assert!(view["silhouette_pixels"].as_u64().unwrap() > 1000);
        assert!(view["reprojection_iou"].as_f64().unwrap() > 0.95, "{view}");
    }
    let hull = layermesh::mesh::io::load(&out).unwrap().0;
    assert_eq!(hull.vertex_count() as u64, v["vertices"].as_u64().unwrap());
    let t = layermesh::mesh::topology(&hull);
    assert!(t.boundary_edges == 0 && t.non_manifold_edges == 0 && t.consistently_oriented, "{t:?}");
    assert_eq!(v["bounds"].as_array().unwrap().len(), 6);
}

#[test]
fn hull_errors_name_the_view_and_write_nothing() {
    let dir = tmp("hull-bad");
    let rig = sphere_rig(&dir);
    let good: serde_json::Value = serde_json::from_slice(&std::fs::read(&rig).unwrap()).unwrap();
    // An all-background image and a 100 x 100 one (the rig's K has its principal point at
    // (99.5, 79.5) of 200 x 160).
    let png = |name: &str, w: u32, h: u32, value: u8| {
        let mut bytes = Vec::new();
        let mut e = png::Encoder::new(&mut bytes, w, h);
        e.set_color(png::ColorType::Grayscale);
        let mut writer = e.write_header().unwrap();
        writer.write_image_data(&vec![value; (w * h) as usize]).unwrap();
        writer.finish().unwrap();
        std::fs::write(dir.join(name), bytes).unwrap();
    };
    png("empty.png", 200, 160, 0);
    png("small.png", 60, 60, 255);
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(Edit, [&str; 2])> = vec![
        (Box::new(|r| r["views"][3]["image"] = "missing.png".into()), ["views[3]", "missing.png"]),
        (
            Box::new(|r| {
                r["views"][2].as_object_mut().unwrap().retain(|k, _| k != "width" && k != "height");
                r["views"][2]["image"] = "small.png".into();
            }),
            ["views[2]", "principal point"],
        ),
        (Box::new(|r| r["views"][1]["K"][1][1] = 0.0.into()), ["views[1]", "singular"]),
        (Box::new(|r| r["views"][0]["R"][2][0] = 0.5.into()), ["views[0]", "not orthonormal"]),
        (Box::new(|r| r["views"][2]["image"] = "empty.png".into()), ["views[2]", "empty"]),
        (Box::new(|r| r["views"].as_array_mut().unwrap().truncate(1)), ["at least 2 views", "got 1"]),
    ];
    let out = tmp("hull-bad.ply");
    let _ = std::fs::remove_file(&out);
    for (edit, wants) in &cases {
        let mut text = good.clone();
        edit(&mut text);
        let bad = dir.join("bad.json");
        std::fs::write(&bad, text.to_string()).unwrap();
        let r = bin().args(["hull", bad.to_str().unwrap(), "-o", out.to_str().unwrap()]).output().unwrap();
        assert!(!r.status.success());
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(wants.iter().all(|w| err.contains(w)), "{wants:?}: {err}");
        assert!(!out.exists(), "{wants:?}: {} was written", out.display());
    }
    for (flag, value, want) in [
        ("--bounds", "1,2,3", "six comma-separated"),
        ("--outside", "maybe", "keep"),
        ("--resolution", "2", "resolution"),
        ("--threshold", "2", "threshold"),
    ] {
        let r = bin()
            .args(["hull", rig.to_str().unwrap(), "-o", out.to_str().unwrap(), flag, value])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success() && err.contains(want), "{flag} {value}: {err}");
        assert!(!out.exists());
    }
}

/// The demo character's silhouettes in a ring of 8 cameras (`dir/rig.json`), and its generic
/// model as a skinned template (`dir/generic.glb`).
fn character_rig(dir: &std::path::Path) -> (PathBuf, PathBuf) {
    use layermesh::hull::testdata::{render_silhouettes, rig_around, ring};
    std::fs::create_dir_all(dir).unwrap();
    let c = layermesh::demo::character(&layermesh::demo::DemoOptions { scan_triangles: 20_000 }).unwrap();
    let cameras = rig_around(&c.scan, &ring(8), 256, 256);
    let silhouettes = render_silhouettes(&c.scan, &cameras, 256, 256).unwrap();
    let rig = layermesh::hull::rig::write_rig(dir, &cameras, &silhouettes).unwrap();
    let glb = c.generic_glb("layermesh test").unwrap();
    let template = dir.join("generic.glb");
    std::fs::write(&template, glb).unwrap();
    (rig, template)
}

#[test]
fn pipeline_views_flag_errors_are_clear_and_write_nothing() {
    let dir = tmp("views-flags");
    let rig = sphere_rig(&dir);
    let scan = tmp("views-flags-sphere.obj");
    layermesh::mesh::io::save(&icosphere(3), &scan).unwrap();
    let out = tmp("views-flags-out");
    let _ = std::fs::remove_dir_all(&out);
    let o = s(&out);
    let fails = |args: &[&str], words: &str| {
        let r = bin().arg("pipeline").args(args).output().unwrap();
        assert_eq!(r.status.code(), Some(1), "{args:?}");
        assert!(r.stdout.is_empty(), "{args:?}");
        let err = stderr_of(&r);
        assert!(err.contains(words), "{args:?}: '{err}' should say '{words}'");
        assert!(!out.exists(), "{args:?} wrote {o}");
    };
    let template = "/nonexistent/model.glb";
    fails(
        &["--views", s(&rig), "--scan", s(&scan), "--template", template, "-o", o],
        "--scan SCAN or --views RIG.json, not both",
    );
    fails(&["--views", s(&rig), "-o", o], "pipeline --views needs --template MODEL.glb");
    fails(&["--views", s(&rig), "--displacement", "-o", o], "pipeline --views needs --template MODEL.glb");
    let missing = tmp("views-flags-missing/rig.json");
    fails(&["--views", s(&missing), "--template", template, "-o", o], "stage 'load'");
    fails(&["--views", s(&missing), "--template", template, "-o", o], "views-flags-missing/rig.json");
    fails(
        &["--scan", s(&scan), "--resolution", "64", "-o", o],
        "--resolution applies to pipeline --views only",
    );
    fails(
        &["--scan", s(&scan), "--displacement", "-o", o],
        "--displacement applies to pipeline --views only",
    );
    fails(&["--views", s(&rig), "--template", template, "--outside", "x", "-o", o], "--outside: 'x'");
}

#[test]
fn pipeline_views_writes_the_hull_and_no_layer_unless_asked() {
    let dir = tmp("views-run");
    let (rig, template) = character_rig(&dir);
    let small = [
        "--resolution",
        "96",
        "--picture-size",
        "64",
        "--metro-samples",
        "5000",
        "--level",
        "1",
        "--map",
        "128",
    ];
    let run = |name: &str, extra: &[&str]| {
        let out = tmp(name);
        let _ = std::fs::remove_dir_all(&out);
        let mut args = vec!["pipeline", "--views", s(&rig), "--template", s(&template)];
        args.extend(extra);
        args.extend(small);
        args.extend(["-o", s(&out), "--json"]);
        let v = json(&bin().args(&args).output().unwrap());
        (out, v)
    };
    let (out, v) = run("views-run-out", &[]);
    assert_eq!(v["path"], "views");
    assert_eq!(v["displacement_layer"]["built"], false);
    let names: Vec<&str> =
        v["stages"].as_array().unwrap().iter().map(|s| s["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["hull", "load", "control", "skin", "animation", "pictures", "report"]);
    let hull = &v["stages"][0]["figures"];
    assert_eq!(hull["resolution"], 96);
    assert_eq!(hull["views"].as_array().unwrap().len(), 8);
    let (mesh, _) = layermesh::mesh::io::load(&out.join("hull.ply")).unwrap();
    assert_eq!(hull["triangles"].as_u64(), Some(mesh.triangle_count() as u64));
    assert!(v["stages"][2]["figures"]["metro_to_data"]["forward_mean_relative"].as_f64().unwrap() > 0.0);
    assert!(
        out.join("model.glb").is_file()
            && !out.join("displacement.png").exists()
            && !out.join("param.lmp").exists()
    );

    // `--displacement` takes no value here (animate's does): `-o` after it is still the output.
    let (out, v) = run("views-run-layer", &["--displacement"]);
    assert_eq!(v["displacement_layer"]["built"], true);
    assert_eq!(v["levels"].as_array().unwrap().len(), 2);
    assert!(out.join("displacement.png").is_file() && out.join("level1.obj").is_file());
}
