//! `layermesh`: command-line tool over the library, one subcommand per stage.

use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::path::Path;
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Instant;

use layermesh::mesh::{self, Mesh};
use layermesh::metro::{DiagonalMode, MetroOptions, MetroReport};
use serde_json::{Value, json};

const USAGE: &str = "\
layermesh: captured 3D shape to layered animation models

Usage:
  layermesh info MESH [--weld] [--json]
  layermesh metro A B [--samples N] [--edge-samples N] [--no-edge-samples] [--no-vertex-samples]
                      [--seed S] [--diagonal first|metro] [--threads N] [--json]
  layermesh --version | --help

info   topology report of an OBJ/PLY mesh (--weld: weld identical positions first)
metro  Metro-style surface distance between A and B, both ways (forward = samples on A
       measured against B). --samples: face samples per direction (default 10 x the larger
       triangle count); --edge-samples: samples over the edges (default: as many as
       --samples); every vertex is also sampled unless --no-vertex-samples.
       Relative figures are divided by A's bbox diagonal (--diagonal metro: Metro's union box
       enlarged by 2 %).
--json prints one JSON object on stdout. Errors go to stderr with a non-zero exit code.";

struct Args {
    positional: Vec<String>,
    flags: Vec<(String, Option<String>)>,
}

/// Options that take a value.
const VALUED: &[&str] = &["--samples", "--edge-samples", "--seed", "--diagonal", "--threads"];

fn parse_args(raw: &[String]) -> Result<Args, String> {
    let mut positional = Vec::new();
    let mut flags = Vec::new();
    let mut it = raw.iter();
    while let Some(a) = it.next() {
        if a.starts_with("--") {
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
