//! `layermesh batch DIR -o OUT`: every scan of DIR through the pipeline, the same results as
//! `layermesh pipeline` whatever --jobs, a failing scan reported without losing the others.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use glam::Vec3;
use layermesh::Mesh;

mod common;
use common::icosphere;
use serde_json::Value;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_layermesh"))
}

fn tmp(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cli-batch").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A lumpy sphere: `icosphere(levels)`, radius 1 + `bump` * a few waves.
fn lumpy(levels: u32, bump: f32) -> Mesh {
    let sphere = icosphere(levels);
    let bumped = |v: Vec3| v * (1.0 + bump * (3.0 * v.x).sin() * (2.0 * v.y).cos());
    Mesh::new(sphere.positions().iter().map(|&v| bumped(v)).collect(), sphere.triangles().to_vec()).unwrap()
}

/// Small, fast pipeline options.
const OPTIONS: [&str; 12] = [
    "--faces",
    "80",
    "--map",
    "128",
    "--level",
    "1",
    "--metro-samples",
    "4000",
    "--fold-samples",
    "4000",
    "--picture-size",
    "64",
];

/// Three scans (two sharing a stem), a corrupt one and a file that is not a scan.
fn scan_dir(name: &str) -> PathBuf {
    let dir = tmp(name);
    layermesh::mesh::io::save(&lumpy(3, 0.05), &dir.join("ball.obj")).unwrap();
    layermesh::mesh::io::save(&lumpy(3, 0.1), &dir.join("ball.ply")).unwrap();
    layermesh::mesh::io::save(&lumpy(2, 0.08), &dir.join("pebble.ply")).unwrap();
    std::fs::write(dir.join("broken.ply"), "ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
        .unwrap();
    std::fs::write(dir.join("notes.txt"), "not a scan").unwrap();
    dir
}

fn batch(dir: &Path, out: &Path, extra: &[&str]) -> (Output, Value) {
    let output =
        bin().args(["batch", s(dir), "-o", s(out), "--json"]).args(OPTIONS).args(extra).output().unwrap();
    let stdout: Value = serde_json::from_slice(&output.stdout).expect("one JSON object on stdout");
    let file: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("batch.json")).unwrap()).unwrap();
    assert_eq!(stdout, file, "--json prints batch.json");
    (output, file)
}

/// Every file under `dir` but the reports (they hold wall times), with its bytes.
fn outputs(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                todo.push(p);
            } else if !p.file_name().unwrap().to_str().unwrap().starts_with("report.") {
                files.push((p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap()));
            }
        }
    }
    files.sort();
    files
}

/// report.json without its wall times (the top-level and per-stage "seconds").
fn report_without_times(dir: &Path) -> Value {
    let mut v: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("seconds");
    for stage in v["stages"].as_array_mut().unwrap() {
        stage.as_object_mut().unwrap().remove("seconds");
    }
    v
}

#[test]
fn batch_runs_every_scan_like_pipeline_and_reports_the_failing_one() {
    let dir = scan_dir("scans");
    let out1 = tmp("out-jobs1");
    let (output, v) = batch(&dir, &out1, &["--threads", "2"]);
    assert_eq!(output.status.code(), Some(1), "a failed scan makes the exit status 1");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("1 of 4 scans failed"), "{stderr}");
    assert_eq!(stderr.matches("batch: [").count(), 4, "a progress line per scan: {stderr}");
    assert_eq!((v["ok"].as_u64(), v["failed"].as_u64(), v["jobs"].as_u64()), (Some(3), Some(1), Some(1)));
    let scans = v["scans"].as_array().unwrap();
    let names: Vec<&str> = scans.iter().map(|r| r["scan"].as_str().unwrap()).collect();
    let d = s(&dir);
    assert_eq!(
        names,
        [
            format!("{d}/ball.obj"),
            format!("{d}/ball.ply"),
            format!("{d}/broken.ply"),
            format!("{d}/pebble.ply")
        ]
    );
    let outs: Vec<&str> = scans.iter().map(|r| r["out_dir"].as_str().unwrap()).collect();
    let o = s(&out1);
    assert_eq!(
        outs,
        [format!("{o}/ball"), format!("{o}/ball-2"), format!("{o}/broken"), format!("{o}/pebble")]
    );
    let broken = &scans[2];
    assert_eq!((broken["status"].as_str(), broken["stage"].as_str()), (Some("failed"), Some("load")));
    assert!(broken["error"].as_str().unwrap().contains("broken.ply"), "{broken}");
    assert!(!out1.join("broken").exists(), "a failed scan writes nothing");
    for r in [&scans[0], &scans[1], &scans[3]] {
        assert_eq!(r["status"], "ok", "{r}");
        assert!(r["error"].is_null() && r["stage"].is_null() && r["seconds"].as_f64().unwrap() > 0.0);
        assert!(Path::new(r["out_dir"].as_str().unwrap()).join("model.glb").is_file());
    }

    // Two at a time, on one thread: the same files, the same reports but for wall times.
    let out2 = tmp("out-jobs2");
    let (output, v2) = batch(&dir, &out2, &["--jobs", "2", "--threads", "1"]);
    assert_eq!(output.status.code(), Some(1));
    assert_eq!(v2["jobs"], 2);
    assert_eq!(outputs(&out1).len(), outputs(&out2).len());
    for name in ["ball", "ball-2", "pebble"] {
        assert!(outputs(&out1.join(name)) == outputs(&out2.join(name)), "{name}: files differ");
        assert_eq!(report_without_times(&out1.join(name)), report_without_times(&out2.join(name)));
    }

    // And what `layermesh pipeline` makes of the same scan.
    let single = tmp("single").join("pebble");
    let scan = format!("{d}/pebble.ply");
    let output = bin().args(["pipeline", "--scan", &scan, "-o", s(&single)]).args(OPTIONS).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(outputs(&single) == outputs(&out1.join("pebble")), "batch and pipeline files differ");
    assert_eq!(report_without_times(&single), report_without_times(&out1.join("pebble")));
}

#[test]
fn batch_usage_errors() {
    let err = |args: &[&str]| {
        let out = bin().arg("batch").args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let empty = tmp("empty");
    let out = tmp("usage-out");
    assert!(err(&["-o", s(&out)]).contains("<DIR>"));
    assert!(err(&[s(&empty)]).contains("-o <OUTDIR>"));
    assert!(err(&[s(&empty), "-o", s(&out)]).contains("no scan files"));
    assert!(err(&[s(&empty), "-o", s(&out), "--jobs", "0"]).contains("--jobs must be at least 1"));
    assert!(err(&[s(&empty), "-o", s(&out), "--scan", "x.ply"]).contains("unexpected argument '--scan'"));
    assert!(err(&[s(&empty), "-o", s(&out), "--up", "w"]).contains("--up w: expected x, y or z"));
    // Bad pipeline options are refused once, before any scan runs.
    let dir = scan_dir("bad-options");
    let e = err(&[s(&dir), "-o", s(&out), "--faces", "2"]);
    assert!(e.contains("stage 'options'") && !e.contains("batch: ["), "{e}");
    assert!(!out.join("batch.json").exists());
    assert!(err(&["/nonexistent-dir", "-o", s(&out)]).contains("cannot read directory"));
}
