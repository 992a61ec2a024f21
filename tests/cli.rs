//! The `layermesh` command line: JSON keys, numbers and errors.

use std::path::PathBuf;
use std::process::Command;

use glam::Vec3;
use layermesh::Mesh;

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
    let mut p = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            p.push(Vec3::new(i as f32 / n as f32, j as f32 / n as f32, z));
        }
    }
    let id = |i: u32, j: u32| j * (n + 1) + i;
    let mut t = Vec::new();
    for j in 0..n {
        for i in 0..n {
            t.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            t.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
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
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown option --bogus"));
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
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("max_abs_d"));
    let bad = bin().arg("param").args(&args[..2]).arg("--frobnicate").output().unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("unknown option"));
}
