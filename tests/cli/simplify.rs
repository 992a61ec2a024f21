//! `layermesh simplify`: the injective simplification, its locks and its errors.

use super::*;

#[test]
fn simplify_json_reaches_the_target_injectively_and_the_param_checks_out() {
    let (input, out, lmp) = (tmp("simp-sphere.obj"), tmp("simp-sphere-200.obj"), tmp("simp-sphere-200.lmp"));
    let sphere = icosphere(3);
    layermesh::mesh::io::save(&sphere, &input).unwrap();
    let args = [
        "simplify",
        s(&input),
        "--faces",
        "200",
        "-o",
        s(&out),
        "--param",
        s(&lmp),
        "--fold-samples",
        "5000",
        "--max-abs-d",
        "0.5",
    ];
    let v = json(&bin().args(args).arg("--json").output().unwrap());
    assert_eq!((v["input_triangles"].as_u64(), v["input_vertices"].as_u64()), (Some(1280), Some(642)));
    let tris = v["triangles"].as_u64().unwrap();
    assert!(tris <= 200 && tris > 100, "{tris}");
    assert_eq!(v["target_triangles"], 200);
    assert_eq!(v["target_reached"], true);
    assert_eq!(v["stop"], "target_reached");
    assert_eq!(v["injective"], true);
    // A closed genus-0 surface stays one: V - E + F = 2 with E = 3F / 2.
    assert_eq!(v["vertices"].as_u64().unwrap(), 2 + tris / 2);
    assert_eq!(v["mapped_fraction"], 1.0);
    for key in ["violations", "eq10_violations", "flipped", "triangles_with_unmapped_vertex", "outside"] {
        assert_eq!(v[key], 0, "{key}");
    }
    assert_eq!(v["fold_samples"], 5000);
    assert_eq!(v["fold_exactly_once_fraction"], 1.0);
    let rejected = v["rejected"].as_object().unwrap();
    let reasons = ["topology", "flip", "quality", "lock", "unmappable", "eq10", "mapped_flip", "fold"];
    assert_eq!(rejected.len(), reasons.len());
    assert_eq!(v["fold_guard"], 1.0, "the fold guard is on by default");
    let total: u64 = reasons.iter().map(|r| rejected[*r].as_u64().unwrap_or_else(|| panic!("{r}"))).sum();
    assert_eq!(v["rejected_total"], total);
    let (tried, applied) = (v["collapses_tried"].as_u64().unwrap(), v["collapses_applied"].as_u64().unwrap());
    assert!(applied >= (1280 - tris) / 2 && tried >= applied + total, "{tried} {applied} {total}");
    assert!(v["max_collapse_error"].as_f64().unwrap() > 0.0);
    let seconds = v["seconds"].as_f64().unwrap();
    let phases = &v["seconds_by_phase"];
    assert_eq!(phases["total"], v["seconds"]);
    for k in ["setup", "collapse", "check", "metro"] {
        let t = phases[k].as_f64().unwrap();
        assert!((0.0..=seconds).contains(&t), "{k} {t}");
    }

    // The files: the control as written, the parameterisation of every input vertex over it.
    let (control, _) = layermesh::mesh::io::load(&out).unwrap();
    assert_eq!(control.triangle_count() as u64, tris);
    let param = layermesh::param::Param::load(&lmp).unwrap();
    assert_eq!(param.points().len(), 642);
    assert_eq!(param.control().triangles(), control.triangles());

    // `metro` is exactly `layermesh metro MESH CONTROL --json` (same defaults), seconds aside.
    let mut m = json(&bin().args(["metro", s(&input), s(&out), "--json"]).output().unwrap());
    let mut sm = v["metro"].clone();
    assert!(sm["seconds"].as_f64().unwrap() >= 0.0);
    for x in [&mut m, &mut sm] {
        x.as_object_mut().unwrap().remove("seconds");
    }
    assert_eq!(sm, m);

    // The independent check: `layermesh param` on the written control rebuilds the same file.
    let lmp2 = tmp("simp-sphere-200-param.lmp");
    let p = json(
        &bin()
            .args([
                "param",
                s(&out),
                s(&input),
                "-o",
                s(&lmp2),
                "--max-abs-d",
                "0.5",
                "--fold-samples",
                "5000",
            ])
            .arg("--json")
            .output()
            .unwrap(),
    );
    assert_eq!((p["mapped_fraction"].as_f64(), p["violations"].as_u64()), (Some(1.0), Some(0)));
    assert_eq!(p["fold_exactly_once_fraction"], 1.0);
    assert!(std::fs::read(&lmp).unwrap() == std::fs::read(&lmp2).unwrap(), "simplify's .lmp != param's");

    // The text report names the outcome and the figures.
    let text = bin().args(&args[..6]).arg("--no-metro").output().unwrap();
    assert!(text.status.success(), "{}", String::from_utf8_lossy(&text.stderr));
    let text = String::from_utf8_lossy(&text.stdout);
    for needle in ["target 200 reached", "rejected", "violate", "fold test", "collapse"] {
        assert!(text.contains(needle), "{needle}: {text}");
    }
    assert!(!text.contains("hausdorff"), "{text}");

    // --no-fold-guard turns the guard off: no collapse is refused for a fold (it overwrites
    // the files, so it comes last).
    let off = json(&bin().args(args).args(["--no-fold-guard", "--no-metro", "--json"]).output().unwrap());
    assert_eq!((off["fold_guard"].is_null(), off["rejected"]["fold"].as_u64()), (true, Some(0)));
    assert_eq!(off["target_reached"], true);
}

#[test]
fn simplify_is_deterministic_across_thread_counts() {
    let input = tmp("simp-det.ply");
    layermesh::mesh::io::save(&icosphere(3), &input).unwrap();
    let run = |threads: &str| {
        let (out, lmp) = (tmp(&format!("simp-det-{threads}.obj")), tmp(&format!("simp-det-{threads}.lmp")));
        let args = ["simplify", s(&input), "--faces", "300", "-o", s(&out), "--param", s(&lmp)];
        let v =
            json(&bin().args(args).args(["--threads", threads, "--json", "--no-metro"]).output().unwrap());
        assert_eq!(v["metro"], serde_json::Value::Null);
        (std::fs::read(out).unwrap(), std::fs::read(lmp).unwrap(), v["rejected"].clone())
    };
    let one = run("1");
    assert!(one == run("3"), "the results differ between 1 and 3 threads");
}

#[test]
fn simplify_unconstrained_and_error_limited_runs() {
    let (input, out) = (tmp("simp-plain.obj"), tmp("simp-plain-out.ply"));
    layermesh::mesh::io::save(&icosphere(3), &input).unwrap();
    let v = json(
        &bin()
            .args(["simplify", s(&input), "--faces", "100", "--unconstrained", "-o", s(&out)])
            .args(["--fold-samples", "0", "--json"])
            .output()
            .unwrap(),
    );
    assert_eq!(v["injective"], false);
    assert_eq!(v["fold_guard"], serde_json::Value::Null, "plain QEM guards no map");
    assert!(v["triangles"].as_u64().unwrap() <= 100);
    assert_eq!(v["target_reached"], true);
    // No fold test: the fractions are null, not zero.
    assert_eq!(v["fold_samples"], 0);
    assert_eq!(v["fold_exactly_once_fraction"], serde_json::Value::Null);
    let (control, _) = layermesh::mesh::io::load(&out).unwrap();
    assert_eq!(control.triangle_count() as u64, v["triangles"].as_u64().unwrap());

    // An error limit alone: no target; every applied collapse within the limit.
    let v = json(
        &bin()
            .args(["simplify", s(&input), "--max-error-relative", "0.005", "-o", s(&out), "--json"])
            .output()
            .unwrap(),
    );
    assert_eq!(v["target_triangles"], serde_json::Value::Null);
    assert_eq!(v["stop"], "max_error");
    let tris = v["triangles"].as_u64().unwrap();
    assert!(tris < 1280 && tris > 20, "{tris}");
    let limit = 0.005 * v["diagonal"].as_f64().unwrap();
    assert!(v["max_collapse_error"].as_f64().unwrap() <= limit);
    assert_eq!((v["violations"].as_u64(), v["mapped_fraction"].as_f64()), (Some(0), Some(1.0)));
}

#[test]
fn simplify_keeps_locked_edges_locked_vertices_and_the_boundary() {
    let n = 16;
    let mesh = wavy(n);
    let (input, out) = (tmp("simp-wavy.obj"), tmp("simp-wavy-out.obj"));
    layermesh::mesh::io::save(&mesh, &input).unwrap();
    let id = |i: u32, j: u32| j * (n + 1) + i;
    // A crease along y = 0.5 (interior edges) and two loose vertices.
    let edges: Vec<[u32; 2]> = (3..n - 3).map(|i| [id(i, n / 2), id(i + 1, n / 2)]).collect();
    let mut text = String::from("# locked crease\n\n");
    for [a, b] in &edges {
        text += &format!("{a}\t{b}   # y = 0.5\n");
    }
    let (edge_file, vertex_file) = (tmp("simp-wavy.edges"), tmp("simp-wavy.vertices"));
    std::fs::write(&edge_file, text).unwrap();
    let vertices = [id(4, 3), id(12, 13)];
    std::fs::write(&vertex_file, format!("{}\n# second\n{}\n", vertices[0], vertices[1])).unwrap();
    let v = json(
        &bin()
            .args(["simplify", s(&input), "--faces", "60", "-o", s(&out), "--json"])
            .args(["--lock-edges", s(&edge_file), "--lock-vertices", s(&vertex_file), "--preserve-boundary"])
            .output()
            .unwrap(),
    );
    assert_eq!(
        (v["locked_edges"].as_u64(), v["locked_vertices"].as_u64()),
        (Some(edges.len() as u64), Some(2))
    );
    assert_eq!((v["violations"].as_u64(), v["mapped_fraction"].as_f64()), (Some(0), Some(1.0)));
    assert!(v["triangles"].as_u64().unwrap() < mesh.triangle_count() as u64 / 2);

    // Check by positions: every locked vertex and edge endpoint is still there, unmoved, and
    // every locked edge is an edge of the output.
    let (control, _) = layermesh::mesh::io::load(&out).unwrap();
    let key = |p: Vec3| p.to_array().map(f32::to_bits);
    let at: std::collections::HashMap<_, u32> =
        control.positions().iter().enumerate().map(|(i, &p)| (key(p), i as u32)).collect();
    let out_edges: std::collections::HashSet<(u32, u32)> = control
        .triangles()
        .iter()
        .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
        .map(|(a, b)| (a.min(b), a.max(b)))
        .collect();
    let find = |i: u32| at.get(&key(mesh.positions()[i as usize])).copied();
    for [a, b] in &edges {
        let (Some(x), Some(y)) = (find(*a), find(*b)) else { panic!("edge {a}-{b}: an endpoint moved") };
        assert!(out_edges.contains(&(x.min(y), x.max(y))), "edge {a}-{b} is gone");
    }
    for i in vertices {
        assert!(find(i).is_some(), "vertex {i} moved");
    }
    for i in 0..=n {
        for b in [id(i, 0), id(i, n), id(0, i), id(n, i)] {
            assert!(find(b).is_some(), "boundary vertex {b} moved");
        }
    }
}

#[test]
fn simplify_rejects_bad_lock_files_and_missing_options() {
    let input = tmp("simp-bad.obj");
    let mesh = grid(4, 0.0);
    layermesh::mesh::io::save(&mesh, &input).unwrap();
    let out = tmp("simp-bad-out.obj");
    let base = ["simplify", s(&input), "--faces", "8", "-o", s(&out)];
    let run_with = |option: &str, name: &str, contents: &str| {
        let file = tmp(name);
        std::fs::write(&file, contents).unwrap();
        stderr_of(&bin().args(base).args([option, s(&file)]).output().unwrap())
    };
    let err = run_with("--lock-edges", "bad1.edges", "# header\n\n0 1\n5 x\n");
    assert!(err.contains("bad1.edges: line 4") && err.contains("'x'"), "{err}");
    let err = run_with("--lock-edges", "bad2.edges", "0 1 2\n");
    assert!(err.contains("line 1") && err.contains("two vertex indices"), "{err}");
    let err = run_with("--lock-edges", "bad3.edges", "0 1\n1 25\n");
    assert!(err.contains("line 2") && err.contains("out of range") && err.contains("25 vertices"), "{err}");
    let err = run_with("--lock-edges", "bad4.edges", "0 24\n");
    assert!(err.contains("line 1: vertices 0 and 24: not an edge of the mesh"), "{err}");
    let err = run_with("--lock-edges", "bad5.edges", "\n3 3\n");
    assert!(err.contains("line 2: vertices 3 and 3: not an edge (both ends are the same vertex)"), "{err}");
    let err = run_with("--lock-vertices", "bad6.vertices", "1\n2\n-3\n");
    assert!(err.contains("bad6.vertices: line 3") && err.contains("'-3'"), "{err}");
    let err = run_with("--lock-vertices", "bad7.vertices", "1 2\n");
    assert!(err.contains("line 1") && err.contains("one vertex index"), "{err}");
    let err = stderr_of(&bin().args(base).args(["--lock-edges", "/nonexistent/e.txt"]).output().unwrap());
    assert!(err.contains("/nonexistent/e.txt") && err.contains("cannot read"), "{err}");

    // No target, no output, a bad output extension, an unknown option, a bad number.
    let err = stderr_of(&bin().args(["simplify", s(&input), "-o", s(&out)]).output().unwrap());
    assert!(err.contains("--faces") && err.contains("--max-error"), "{err}");
    let err = stderr_of(&bin().args(["simplify", s(&input), "--faces", "8"]).output().unwrap());
    assert!(err.contains("-o"), "{err}");
    let err =
        stderr_of(&bin().args(["simplify", s(&input), "--faces", "8", "-o", "x.stl"]).output().unwrap());
    assert!(err.contains("x.stl") && err.contains(".obj or .ply"), "{err}");
    let err = stderr_of(&bin().args(base).args(["--param", "/nonexistent/dir/x.lmp"]).output().unwrap());
    assert!(err.contains("--param") && err.contains("/nonexistent/dir does not exist"), "{err}");
    let err = stderr_of(&bin().args(base).arg("--frobnicate").output().unwrap());
    assert!(err.contains("unexpected argument '--frobnicate'"), "{err}");
    let err =
        stderr_of(&bin().args(["simplify", s(&input), "--faces", "few", "-o", s(&out)]).output().unwrap());
    assert!(err.contains("'few' is not a valid number"), "{err}");
    let err = stderr_of(&bin().args(["simplify", "--faces", "8", "-o", s(&out)]).output().unwrap());
    assert!(err.contains("<MESH>"), "{err}");
    let err = stderr_of(&bin().args(base).args(["--fold-guard", "-1"]).output().unwrap());
    assert!(err.contains("--fold-guard is -1: must be finite and > 0"), "{err}");
    let err = stderr_of(&bin().args(base).args(["--fold-guard", "1", "--unconstrained"]).output().unwrap());
    assert!(err.contains("--fold-guard needs the injective mode"), "{err}");
    let err = stderr_of(&bin().args(base).args(["--fold-guard", "1", "--no-fold-guard"]).output().unwrap());
    assert!(err.contains("the argument '--fold-guard <K>' cannot be used with '--no-fold-guard'"), "{err}");
    assert!(!out.exists(), "nothing is written on an error");
    let help = bin().arg("--help").output().unwrap();
    assert!(String::from_utf8_lossy(&help.stdout).contains("layermesh simplify MESH --faces N"));
}
