//! The `layermesh` command line: JSON keys, numbers and errors.

use std::path::PathBuf;
use std::process::Command;

use glam::Vec3;
use layermesh::Mesh;

#[path = "../common/mod.rs"]
mod common;
mod layers;
mod pipeline;
mod simplify;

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

fn exit_code(out: &std::process::Output) -> Option<i32> {
    out.status.code()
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
