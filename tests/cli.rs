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
