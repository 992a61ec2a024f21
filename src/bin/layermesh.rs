//! `layermesh`: command-line tool over the library, one subcommand per stage.

use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::path::Path;
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Instant;

use layermesh::mesh::{self, Mesh};
use layermesh::metro::{DiagonalMode, MetroOptions, MetroReport};
use layermesh::param::{CheckOptions, Param, ParamOptions};
use serde_json::{Value, json};

const USAGE: &str = "\
layermesh: captured 3D shape to layered animation models

Usage:
  layermesh info MESH [--weld] [--json]
  layermesh metro A B [--samples N] [--edge-samples N] [--no-edge-samples] [--no-vertex-samples]
                      [--seed S] [--diagonal first|metro] [--threads N] [--json]
  layermesh param CONTROL DETAIL [-o OUT.lmp] [--max-abs-d X] [--fold-samples N] [--seed S]
                      [--weld] [--threads N] [--json]
  layermesh --version | --help

info   topology report of an OBJ/PLY mesh (--weld: weld identical positions first)
metro  Metro-style surface distance between A and B, both ways (forward = samples on A
       measured against B). --samples: face samples per direction (default 10 x the larger
       triangle count); --edge-samples: samples over the edges (default: as many as
       --samples); every vertex is also sampled unless --no-vertex-samples.
       Relative figures are divided by A's bbox diagonal (--diagonal metro: Metro's union box
       enlarged by 2 %).
param  normal-volume parameterisation of DETAIL's vertices over CONTROL (paper eq 5-6), then
       the injectivity tests (eq 10, flips against the interpolated normal, unmapped
       vertices) and the consistent fold test (--fold-samples lines from the control surface,
       default 100000; 0 skips it). --max-abs-d: envelope (default CONTROL's bbox diagonal).
       --weld merges DETAIL's vertices at identical positions first. -o saves the .lmp file.
--json prints one JSON object on stdout. Errors go to stderr with a non-zero exit code.";

struct Args {
    positional: Vec<String>,
    flags: Vec<(String, Option<String>)>,
}

/// Options that take a value.
const VALUED: &[&str] = &[
    "--samples",
    "--edge-samples",
    "--seed",
    "--diagonal",
    "--threads",
    "-o",
    "--max-abs-d",
    "--fold-samples",
];

fn parse_args(raw: &[String]) -> Result<Args, String> {
    let mut positional = Vec::new();
    let mut flags = Vec::new();
    let mut it = raw.iter();
    while let Some(a) = it.next() {
        if a.starts_with("--") || a == "-o" {
            let (name, inline) = match a.split_once('=') {
                Some((n, v)) => (n.to_string(), Some(v.to_string())),
                None => (a.clone(), None),
            };
            if VALUED.contains(&name.as_str()) {
                let v = match inline {
                    Some(v) => v,
                    None => it.next().cloned().ok_or_else(|| format!("{name} needs a value"))?,
                };
                flags.push((name, Some(v)));
            } else {
                flags.push((name, None));
            }
        } else {
            positional.push(a.clone());
        }
    }
    Ok(Args { positional, flags })
}

impl Args {
    fn has(&self, name: &str) -> bool {
        self.flags.iter().any(|(n, _)| n == name)
    }
    fn value(&self, name: &str) -> Option<&str> {
        self.flags.iter().rev().find(|(n, _)| n == name).and_then(|(_, v)| v.as_deref())
    }
    fn number<T: std::str::FromStr>(&self, name: &str) -> Result<Option<T>, String> {
        self.value(name)
            .map(|v| v.parse::<T>().map_err(|_| format!("{name}: '{v}' is not a valid number")))
            .transpose()
    }
    fn only(&self, allowed: &[&str]) -> Result<(), String> {
        for (n, _) in &self.flags {
            if !allowed.contains(&n.as_str()) {
                return Err(format!("unknown option {n}"));
            }
        }
        Ok(())
    }
}

fn load(path: &str) -> Result<Mesh, String> {
    mesh::io::load(Path::new(path)).map(|(m, _)| m).map_err(|e| e.to_string())
}

fn info(args: &Args) -> Result<(), String> {
    args.only(&["--json", "--weld"])?;
    let [path] = args.positional.as_slice() else {
        return Err("info takes exactly one MESH".into());
    };
    let (mut m, load_report) = mesh::io::load(Path::new(path)).map_err(|e| e.to_string())?;
    let mut merged = 0;
    if args.has("--weld") {
        let (w, r) = m.weld(0.0).map_err(|e| e.to_string())?;
        merged = r.merged_vertices;
        m = w;
    }
    let t = mesh::topology(&m);
    if args.has("--json") {
        let v = json!({
            "path": path,
            "vertices": t.vertices,
            "triangles": t.triangles,
            "unreferenced_vertices": t.unreferenced_vertices,
            "edges": t.edges,
            "boundary_edges": t.boundary_edges,
            "boundary_loops": t.boundary_loops,
            "non_manifold_edges": t.non_manifold_edges,
            "non_manifold_vertices": t.non_manifold_vertices,
            "inconsistent_edges": t.inconsistent_edges,
            "consistently_oriented": t.consistently_oriented,
            "orientable": t.orientable,
            "zero_area_triangles": t.zero_area_triangles,
            "duplicate_triangles": t.duplicate_triangles,
            "components": t.components,
            "closed_components": t.closed_components,
            "euler_characteristic": t.euler_characteristic,
            "genus": t.genus,
            "bbox_min": t.bbox_min.to_array(),
            "bbox_max": t.bbox_max.to_array(),
            "diagonal": t.diagonal,
            "area": t.area,
            "has_uvs": m.uvs().is_some(),
            "has_normals": m.normals().is_some(),
            "dropped_triangles": load_report.dropped_triangles,
            "triangulated_polygons": load_report.triangulated_polygons,
            "welded_vertices": merged,
        });
        println!("{v}");
    } else {
        println!("{path}");
        println!("  vertices            {} ({} unreferenced)", t.vertices, t.unreferenced_vertices);
        println!(
            "  triangles           {} ({} zero-area, {} duplicate)",
            t.triangles, t.zero_area_triangles, t.duplicate_triangles
        );
        println!(
            "  edges               {} ({} boundary, {} non-manifold)",
            t.edges, t.boundary_edges, t.non_manifold_edges
        );
        println!("  boundary loops      {}", t.boundary_loops);
        println!("  non-manifold verts  {}", t.non_manifold_vertices);
        println!("  components          {} ({} closed)", t.components, t.closed_components);
        println!(
            "  orientation         {}",
            if t.consistently_oriented {
                "consistent"
            } else if t.orientable {
                "inconsistent but orientable"
            } else {
                "non-orientable"
            }
        );
        println!(
            "  euler / genus       {} / {}",
            t.euler_characteristic,
            t.genus.map_or("undefined".into(), |g| g.to_string())
        );
        println!("  bbox diagonal       {:.6}", t.diagonal);
        println!("  area                {:.6}", t.area);
        if load_report.dropped_triangles + load_report.triangulated_polygons > 0 {
            println!(
                "  loader              {} triangles dropped, {} polygons triangulated",
                load_report.dropped_triangles, load_report.triangulated_polygons
            );
        }
        if merged > 0 {
            println!("  welded              {merged} vertices merged");
        }
    }
    Ok(())
}

/// A one-line progress bar on stderr when it is a terminal; nothing otherwise.
struct Bar {
    label: &'static str,
    tty: bool,
    last: Mutex<i32>,
}

impl Bar {
    fn new(label: &'static str) -> Bar {
        Bar { label, tty: std::io::stderr().is_terminal(), last: Mutex::new(-1) }
    }
    fn report(&self, f: f32) -> ControlFlow<()> {
        if self.tty {
            let pct = (f * 100.0) as i32;
            let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
            if pct != *last {
                *last = pct;
                let filled = (pct / 4) as usize;
                eprint!("\r{} [{}{}] {pct:3}%", self.label, "#".repeat(filled), " ".repeat(25 - filled));
                if f >= 1.0 {
                    eprintln!();
                }
            }
        }
        ControlFlow::Continue(())
    }
}

fn stats_json(s: &layermesh::metro::DistanceStats, diag: f64) -> Value {
    json!({
        "max": s.max, "mean": s.mean, "rms": s.rms, "samples": s.samples,
        "max_relative": s.max / diag, "mean_relative": s.mean / diag, "rms_relative": s.rms / diag,
        "max_at": s.max_at.to_array(),
    })
}

fn metro_cmd(args: &Args) -> Result<(), String> {
    args.only(&[
        "--json",
        "--samples",
        "--edge-samples",
        "--no-vertex-samples",
        "--no-edge-samples",
        "--seed",
        "--diagonal",
        "--threads",
    ])?;
    let [pa, pb] = args.positional.as_slice() else {
        return Err("metro takes two meshes A B".into());
    };
    let diagonal = match args.value("--diagonal") {
        None | Some("first") => DiagonalMode::FirstMesh,
        Some("metro") => DiagonalMode::MetroUnionBox,
        Some(d) => return Err(format!("--diagonal: '{d}' is not 'first' or 'metro'")),
    };
    let defaults = MetroOptions::default();
    let opts = MetroOptions {
        face_samples: args.number::<u64>("--samples")?,
        edge_samples: if args.has("--no-edge-samples") {
            Some(0)
        } else {
            args.number::<u64>("--edge-samples")?
        },
        sample_vertices: !args.has("--no-vertex-samples"),
        seed: args.number::<u64>("--seed")?.unwrap_or(defaults.seed),
        diagonal,
    };
    let threads = args.number::<usize>("--threads")?.unwrap_or(0);
    let a = load(pa)?;
    let b = load(pb)?;
    let bar = Bar::new("metro");
    let progress = |f: f32| bar.report(f);
    let start = Instant::now();
    let r: MetroReport = layermesh::parallel::with_threads(threads, || {
        layermesh::metro::metro(&a, &b, &opts, Some(&progress))
    })
    .and_then(|r| r)
    .map_err(|e| e.to_string())?;
    let seconds = start.elapsed().as_secs_f64();
    if args.has("--json") {
        let v = json!({
            "a": pa, "b": pb,
            "forward": stats_json(&r.forward, r.diagonal),
            "backward": stats_json(&r.backward, r.diagonal),
            "hausdorff": r.hausdorff,
            "hausdorff_relative": r.hausdorff / r.diagonal,
            "diagonal": r.diagonal,
            "seconds": seconds,
        });
        println!("{v}");
    } else {
        let d = r.diagonal;
        println!("metro {pa} -> {pb}  (diagonal {d:.6}, {seconds:.3} s)");
        for (name, s) in [("forward ", &r.forward), ("backward", &r.backward)] {
            println!(
                "  {name} max {:.6e} ({:.3e})  mean {:.6e} ({:.3e})  rms {:.6e} ({:.3e})  samples {}",
                s.max,
                s.max / d,
                s.mean,
                s.mean / d,
                s.rms,
                s.rms / d,
                s.samples
            );
        }
        println!("  hausdorff {:.6e} ({:.3e} of diagonal)", r.hausdorff, r.hausdorff / d);
    }
    Ok(())
}

fn param_cmd(args: &Args) -> Result<(), String> {
    args.only(&["--json", "-o", "--max-abs-d", "--fold-samples", "--seed", "--weld", "--threads"])?;
    let [pc, pd] = args.positional.as_slice() else {
        return Err("param takes two meshes CONTROL DETAIL".into());
    };
    let options = ParamOptions { max_abs_d: args.number::<f64>("--max-abs-d")?, ..Default::default() };
    let defaults = CheckOptions::default();
    let check_options = CheckOptions {
        fold_samples: args.number::<u64>("--fold-samples")?.unwrap_or(defaults.fold_samples),
        seed: args.number::<u64>("--seed")?.unwrap_or(defaults.seed),
    };
    let threads = args.number::<usize>("--threads")?.unwrap_or(0);
    let control = load(pc)?;
    let mut detail = load(pd)?;
    if args.has("--weld") {
        detail = detail.weld(0.0).map_err(|e| e.to_string())?.0;
    }
    let (build_bar, check_bar) = (Bar::new("param"), Bar::new("check"));
    let (build_progress, check_progress) = (|f: f32| build_bar.report(f), |f: f32| check_bar.report(f));
    let start = Instant::now();
    let (param, report) = layermesh::parallel::with_threads(threads, || {
        Param::build(&control, &detail, &options, Some(&build_progress))
    })
    .and_then(|r| r)
    .map_err(|e| e.to_string())?;
    let build_seconds = start.elapsed().as_secs_f64();
    if let Some(out) = args.value("-o") {
        param.save(out).map_err(|e| e.to_string())?;
    }
    let start = Instant::now();
    let check = layermesh::parallel::with_threads(threads, || {
        param.check(&detail, &check_options, Some(&check_progress))
    })
    .and_then(|r| r)
    .map_err(|e| e.to_string())?;
    let check_seconds = start.elapsed().as_secs_f64();
    let (cdiag, ddiag) = (control.bbox_diagonal(), detail.bbox_diagonal());
    let f = check.fold;
    let mapped_fraction = if report.points == 0 { 0.0 } else { report.mapped as f64 / report.points as f64 };
    if args.has("--json") {
        let v = json!({
            "control": pc, "detail": pd, "output": args.value("-o"),
            "points": report.points, "mapped": report.mapped,
            "mapped_fraction": mapped_fraction,
            "outside": report.outside,
            "max_abs_d": report.max_abs_d,
            "max_abs_d_relative": report.max_abs_d / cdiag,
            "mean_abs_d": report.mean_abs_d,
            "max_abs_d_limit": report.max_abs_d_limit,
            "control_diagonal": cdiag,
            "detail_triangles": detail.triangle_count(),
            "eq10_violations": check.eq10_violations,
            "flipped": check.flipped,
            "violations": check.violations,
            "triangles_with_unmapped_vertex": check.triangles_with_unmapped_vertex,
            "fold_samples": f.samples,
            "fold_exactly_once_fraction": f.exactly_once_fraction(),
            "fold_none_fraction": f.none_fraction(),
            "fold_multiple_fraction": f.multiple_fraction(),
            "fold_crossings": f.crossings,
            "fold_consistent_crossings": f.consistent_crossings,
            "roundtrip_max_error": check.roundtrip_max_error,
            "roundtrip_max_error_relative": check.roundtrip_max_error / ddiag,
            "build_seconds": build_seconds,
            "check_seconds": check_seconds,
        });
        println!("{v}");
    } else {
        let tris = detail.triangle_count().max(1) as f64;
        println!("param {pd} over {pc}  ({build_seconds:.3} s, check {check_seconds:.3} s)");
        println!(
            "  points      {} mapped of {} ({:.4} %), {} outside the envelope {:.4e}",
            report.mapped,
            report.points,
            100.0 * mapped_fraction,
            report.outside,
            report.max_abs_d_limit
        );
        println!(
            "  |d|         max {:.4e} ({:.3e} of the control diagonal), mean {:.4e}",
            report.max_abs_d,
            report.max_abs_d / cdiag,
            report.mean_abs_d
        );
        println!(
            "  injectivity {} triangles violate ({} eq 10, {} flipped, {} with an unmapped vertex) of {} ({:.3} %)",
            check.violations,
            check.eq10_violations,
            check.flipped,
            check.triangles_with_unmapped_vertex,
            detail.triangle_count(),
            100.0 * check.violations as f64 / tris
        );
        println!(
            "  fold test   {} samples: exactly once {:.4}, none {:.4}, more {:.4}",
            f.samples,
            f.exactly_once_fraction(),
            f.none_fraction(),
            f.multiple_fraction()
        );
        println!(
            "  round trip  max error {:.3e} ({:.3e} of the detail diagonal)",
            check.roundtrip_max_error,
            check.roundtrip_max_error / ddiag
        );
        if let Some(out) = args.value("-o") {
            println!("  saved       {out}");
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let raw: Vec<String> = std::env::args().skip(1).collect();
    let Some(cmd) = raw.first() else {
        eprintln!("{USAGE}");
        return ExitCode::from(2);
    };
    let result = match cmd.as_str() {
        "--help" | "-h" | "help" => {
            println!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        "--version" | "-V" => {
            println!("layermesh {}", env!("CARGO_PKG_VERSION"));
            return ExitCode::SUCCESS;
        }
        "info" => parse_args(&raw[1..]).and_then(|a| info(&a)),
        "metro" => parse_args(&raw[1..]).and_then(|a| metro_cmd(&a)),
        "param" => parse_args(&raw[1..]).and_then(|a| param_cmd(&a)),
        other => Err(format!("unknown command '{other}' (try --help)")),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("layermesh {cmd}: error: {e}");
            ExitCode::FAILURE
        }
    }
}
