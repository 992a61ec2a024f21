//! The `layermesh` command line: JSON keys, numbers and errors.

use std::path::PathBuf;
use std::process::Command;

use glam::Vec3;
use layermesh::Mesh;

mod common;
use common::fixtures::data_dir;
use common::icosphere;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_layermesh"))
}

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cli");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A unit square grid at height z, n x n quads.
fn grid(n: u32, z: f32) -> Mesh {
    let (p, t) = common::fixtures::grid_parts(n, |_, _| z);
    Mesh::new(p, t).unwrap()
}

fn json(out: &std::process::Output) -> serde_json::Value {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("one JSON object on stdout")
}

#[test]
fn info_json_has_the_documented_keys() {
    let path = tmp("grid.ply");
    layermesh::mesh::io::save(&grid(4, 0.0), &path).unwrap();
    let v = json(&bin().args(["info", path.to_str().unwrap(), "--json"]).output().unwrap());
    assert_eq!(v["vertices"], 25);
    assert_eq!(v["triangles"], 32);
    assert_eq!(v["boundary_loops"], 1);
    assert_eq!(v["non_manifold_edges"], 0);
    assert_eq!(v["components"], 1);
    assert_eq!(v["genus"], 0);
    assert!((v["diagonal"].as_f64().unwrap() - 2f64.sqrt()).abs() < 1e-6);
}

/// Output into a closed pipe (`layermesh info X | head -0`) ends the process by SIGPIPE, as
/// for other Unix filters, not with a panic message.
#[cfg(unix)]
#[test]
fn a_closed_output_pipe_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let path = tmp("pipe.ply");
    layermesh::mesh::io::save(&grid(4, 0.0), &path).unwrap();
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = bin().args(["info", path.to_str().unwrap(), "--json"]).stdout(writer).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.signal(), Some(libc::SIGPIPE), "{:?}: {stderr}", out.status);
}

#[test]
fn metro_json_has_the_documented_keys_and_values() {
    let (a, b) = (tmp("a.obj"), tmp("b.obj"));
    layermesh::mesh::io::save(&grid(6, 0.0), &a).unwrap();
    layermesh::mesh::io::save(&grid(3, 0.5), &b).unwrap();
    let args = ["metro", a.to_str().unwrap(), b.to_str().unwrap(), "--samples", "5000", "--json"];
    let v = json(&bin().args(args).output().unwrap());
    for dir in ["forward", "backward"] {
        for k in ["max", "mean", "rms"] {
            assert!((v[dir][k].as_f64().unwrap() - 0.5).abs() < 1e-6, "{dir}.{k} = {}", v[dir][k]);
        }
    }
    // 49 vertices + 5000 edge + 5000 face samples on a; 16 + 5000 + 5000 on b.
    assert_eq!(v["forward"]["samples"], 10_049);
    assert_eq!(v["backward"]["samples"], 10_016);
    assert!((v["hausdorff"].as_f64().unwrap() - 0.5).abs() < 1e-6);
    assert!((v["diagonal"].as_f64().unwrap() - 2f64.sqrt()).abs() < 1e-6);
}

#[test]
fn errors_go_to_stderr_with_a_failing_exit_code() {
    let out = bin().args(["info", "/nonexistent/x.obj"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/x.obj") && err.contains("error"), "{err}");
    assert!(out.stdout.is_empty());

    let bad = tmp("bad.obj");
    std::fs::write(&bad, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n").unwrap();
    let out = bin().args(["info", bad.to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("line 4"));

    let out = bin().args(["metro", "a.obj"]).output().unwrap();
    assert!(!out.status.success());
    let out = bin().args(["info", bad.to_str().unwrap(), "--bogus"]).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("unexpected argument '--bogus'"));
    let out = bin().args(["metro", "a", "b", "--samples", "many"]).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("'many' is not a valid number"));
}

#[test]
fn param_json_has_the_documented_keys_and_saves_the_file() {
    let (c, d, out) = (tmp("param-control.ply"), tmp("param-detail.ply"), tmp("param.lmp"));
    layermesh::mesh::io::save(&grid(4, 0.0), &c).unwrap();
    // A height field over the flat control: injective, single-valued everywhere.
    let wavy = grid(40, 0.0);
    let p =
        wavy.positions().iter().map(|p| Vec3::new(p.x, p.y, 0.05 * (6.0 * p.x).sin() * (4.0 * p.y).cos()));
    layermesh::mesh::io::save(&Mesh::new(p.collect(), wavy.triangles().to_vec()).unwrap(), &d).unwrap();
    let args =
        [c.to_str().unwrap(), d.to_str().unwrap(), "-o", out.to_str().unwrap(), "--fold-samples", "5000"];
    let v = json(&bin().arg("param").args(args).arg("--json").output().unwrap());
    assert_eq!(v["mapped_fraction"], 1.0);
    assert_eq!(v["outside"], 0);
    for key in ["eq10_violations", "flipped", "violations", "triangles_with_unmapped_vertex"] {
        assert_eq!(v[key], 0, "{key}");
    }
    assert_eq!(v["fold_exactly_once_fraction"], 1.0);
    assert_eq!(
        (v["fold_none_fraction"].as_f64(), v["fold_multiple_fraction"].as_f64()),
        (Some(0.0), Some(0.0))
    );
    assert!(v["roundtrip_max_error"].as_f64().unwrap() < 1e-12);
    let max_d = v["max_abs_d"].as_f64().unwrap();
    assert!(max_d > 0.04 && max_d <= 0.05 + 1e-6, "{max_d}");
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[..8], b"LMPARAM\0");
    let param = layermesh::param::Param::load(&out).unwrap();
    assert_eq!(param.points().len(), 41 * 41);
    // The text report names the figures too.
    let text = bin().arg("param").args(&args[..2]).output().unwrap();
    assert!(String::from_utf8_lossy(&text.stdout).contains("fold test"));
    // Bad input: an unknown option and an invalid envelope fail with a message.
    let bad = bin().arg("param").args(&args[..2]).arg("--max-abs-d").arg("-1").output().unwrap();
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && err.contains("--max-abs-d is -1: must be finite and > 0"), "{err}");
    let bad = bin().arg("param").args(&args[..2]).arg("--frobnicate").output().unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("unexpected argument"));
}

/// The wavy height field of the param test, n x n quads.
fn wavy(n: u32) -> Mesh {
    let g = grid(n, 0.0);
    let p = g.positions().iter().map(|p| Vec3::new(p.x, p.y, 0.05 * (6.0 * p.x).sin() * (4.0 * p.y).cos()));
    Mesh::new(p.collect(), g.triangles().to_vec()).unwrap()
}

fn s(p: &std::path::Path) -> &str {
    p.to_str().unwrap()
}

fn stderr_of(out: &std::process::Output) -> String {
    assert!(!out.status.success(), "expected a failure; stdout: {}", String::from_utf8_lossy(&out.stdout));
    assert!(out.stdout.is_empty());
    String::from_utf8_lossy(&out.stderr).into_owned()
}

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
    assert_eq!(rejected["fold"], 0, "the fold guard is off by default");
    assert_eq!(v["fold_guard"], serde_json::Value::Null);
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
    assert!(!out.exists(), "nothing is written on an error");
    let help = bin().arg("--help").output().unwrap();
    assert!(String::from_utf8_lossy(&help.stdout).contains("layermesh simplify MESH --faces N"));
}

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

fn exit_code(out: &std::process::Output) -> Option<i32> {
    out.status.code()
}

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

#[test]
fn each_command_answers_help_with_its_own_usage() {
    for (cmd, synopsis, description) in [
        ("pipeline", "layermesh pipeline --scan SCAN -o OUTDIR", "the whole pipeline on SCAN"),
        ("batch", "layermesh batch DIR -o OUTDIR", "the pipeline on every scan in DIR"),
        ("fit", "layermesh fit TEMPLATE DATA -o FITTED.obj", "shape-constrained fit"),
        ("hull", "layermesh hull RIG.json -o HULL.ply", "the visual hull of calibrated"),
    ] {
        for flag in ["--help", "-h"] {
            let out = bin().args([cmd, flag]).output().unwrap();
            assert_eq!(exit_code(&out), Some(0), "{cmd} {flag}");
            let text = String::from_utf8_lossy(&out.stdout);
            assert!(text.starts_with("Usage:\n  ") && text.contains(synopsis), "{cmd}: {text}");
            assert!(text.contains(description) && text.contains("Input meshes are"), "{cmd}: {text}");
            // Only this command: no other command's synopsis or description (a command may have
            // several synopsis lines, as pipeline has for --scan and --views).
            let own = format!("  layermesh {cmd} ");
            let others =
                text.lines().filter(|l| l.starts_with("  layermesh ") && !l.starts_with(&own)).count();
            assert_eq!(others, 0, "{cmd}: {text}");
            assert!(!text.contains("Metro-style surface distance") || cmd == "metro", "{cmd}: {text}");
        }
    }
    // With other arguments, --help still wins; an unknown command stays an error.
    let out = bin().args(["metro", "a.ply", "--help"]).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).contains("layermesh metro A B"));
    let out = bin().args(["frobnicate", "--help"]).output().unwrap();
    assert_eq!(exit_code(&out), Some(1));
}

/// A sphere's silhouettes in four generated views, as a rig file in `dir`.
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

#[test]
fn completions_print_a_script_naming_the_commands_and_their_options() {
    for shell in ["bash", "zsh", "fish", "powershell", "elvish"] {
        let out = bin().args(["completions", shell]).output().unwrap();
        assert_eq!(exit_code(&out), Some(0), "{shell}: {}", String::from_utf8_lossy(&out.stderr));
        let script = String::from_utf8_lossy(&out.stdout);
        // fish names long options without their dashes.
        for word in ["simplify", "pipeline", "fold-guard", "max-error-relative", "views"] {
            assert!(script.contains(word), "{shell} completions lack {word}");
        }
    }
    // The words an option takes are completed (bash lists them for --outside).
    let bash = bin().args(["completions", "bash"]).output().unwrap();
    let bash = String::from_utf8_lossy(&bash.stdout);
    assert!(bash.contains("keep carve") && bash.contains("first metro"), "{bash}");
    let out = bin().args(["completions", "tcsh"]).output().unwrap();
    assert_eq!(exit_code(&out), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("invalid value 'tcsh'"));
}

#[test]
fn version_help_and_usage_errors_behave_as_documented() {
    for args in [&["--version"][..], &["-V"]] {
        let out = bin().args(args).output().unwrap();
        assert_eq!(exit_code(&out), Some(0));
        assert_eq!(
            String::from_utf8_lossy(&out.stdout).trim(),
            format!("layermesh {}", env!("CARGO_PKG_VERSION"))
        );
    }
    // `help CMD` is `CMD --help`; the top-level help lists every command.
    let help = bin().args(["help", "simplify"]).output().unwrap();
    assert_eq!(exit_code(&help), Some(0));
    assert_eq!(help.stdout, bin().args(["simplify", "--help"]).output().unwrap().stdout);
    let top = String::from_utf8_lossy(&bin().arg("--help").output().unwrap().stdout).into_owned();
    for cmd in [
        "info",
        "metro",
        "param",
        "simplify",
        "bake",
        "rebuild",
        "fit",
        "animate",
        "pipeline",
        "batch",
        "hull",
        "demo",
        "completions",
    ] {
        assert!(top.lines().any(|l| l.trim_start().starts_with(&format!("{cmd} "))), "{cmd}: {top}");
    }
    // No command: the help on stderr, exit status 2 (as before clap).
    let none = bin().output().unwrap();
    assert_eq!(exit_code(&none), Some(2));
    assert!(none.stdout.is_empty() && String::from_utf8_lossy(&none.stderr).contains("Usage:"));
    // Usage errors: clap's message and usage on stderr, exit status 1 as documented.
    for args in [&["info"][..], &["info", "a.obj", "b.obj"], &["frobnicate"], &["metro", "a", "b", "--seed"]]
    {
        let out = bin().args(args).output().unwrap();
        assert_eq!(exit_code(&out), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.starts_with("error: ") && out.stdout.is_empty(), "{args:?}: {err}");
    }
}

#[test]
fn every_option_of_a_synopsis_is_an_option_of_its_command() {
    // The synopses are written by hand (they show the value syntax): each --flag they name
    // must be one clap knows for that command, and each option clap knows must be named.
    for cmd in [
        "info", "metro", "param", "simplify", "bake", "rebuild", "fit", "animate", "pipeline", "batch",
        "hull", "demo",
    ] {
        let text =
            String::from_utf8_lossy(&bin().args([cmd, "--help"]).output().unwrap().stdout).into_owned();
        let (usage, rest) = text.split_once("\n\n").unwrap();
        let options = &rest[rest.find("Options:").unwrap()..];
        let flags = |s: &str| -> std::collections::BTreeSet<String> {
            s.split(|c: char| !(c.is_ascii_alphanumeric() || c == '-'))
                .filter(|w| w.starts_with("--") && w.len() > 2)
                .map(str::to_string)
                .collect()
        };
        // batch's synopsis says "[the pipeline's options but --scan]".
        let (named, known) = (flags(&usage.replace("but --scan", "")), flags(options));
        let known_in_options: std::collections::BTreeSet<String> = options
            .lines()
            .filter_map(|l| {
                l.trim_start().split([' ', '<', ',']).find(|w| w.starts_with("--")).map(str::to_string)
            })
            .filter(|f| f != "--help")
            .collect();
        for f in &named {
            assert!(known.contains(f), "{cmd}: the synopsis names {f}, which is not an option");
        }
        if cmd != "batch" && cmd != "pipeline" {
            for f in &known_in_options {
                assert!(named.contains(f), "{cmd}: option {f} is missing from the synopsis");
            }
        }
    }
}
