//! `layermesh`: command-line tool over the library, one subcommand per stage.

use std::collections::HashSet;
use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::path::Path;
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Instant;

use layermesh::displacement::image::{DisplacementImage, ImageFormat, read_displacement, write_displacement};
use layermesh::displacement::{Atlas, AtlasOptions, BakeOptions, bake_image, rebuild_image};
use layermesh::mesh::{self, Mesh};
use layermesh::metro::{DiagonalMode, MetroOptions, MetroReport};
use layermesh::param::{CheckOptions, Param, ParamOptions};
use layermesh::simplify::{SimplifyOptions, StopReason};
use serde_json::{Value, json};

const USAGE: &str = "\
layermesh: captured 3D shape to layered animation models

Usage:
  layermesh info MESH [--weld] [--json]
  layermesh metro A B [--samples N] [--edge-samples N] [--no-edge-samples] [--no-vertex-samples]
                      [--seed S] [--diagonal first|metro] [--threads N] [--json]
  layermesh param CONTROL DETAIL [-o OUT.lmp] [--max-abs-d X] [--fold-samples N] [--seed S]
                      [--weld] [--threads N] [--json]
  layermesh simplify MESH --faces N [--max-error E] [--max-error-relative R] -o CONTROL.obj
                      [--param OUT.lmp] [--lock-edges FILE] [--lock-vertices FILE]
                      [--preserve-boundary] [--unconstrained] [--max-normal-deviation DEG]
                      [--min-quality Q] [--max-abs-d X] [--fold-samples N] [--no-metro]
                      [--weld] [--threads N] [--json]
  layermesh bake CONTROL DETAIL -o DISP.exr|DISP.png [--size N] [--width W --height H]
                      [--param P.lmp] [--gutter G] [--no-fill] [--max-abs-d X] [--weld]
                      [--threads N] [--json]
  layermesh rebuild CONTROL DISP --level K -o OUT.obj [--against SCAN] [--threads N] [--json]
  layermesh --version | --help

info   topology report of a mesh (--weld: weld identical positions first)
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
simplify  edge-collapse (quadric error) control mesh of MESH whose normal-volume mapping of
       MESH's vertices stays injective; writes CONTROL (.obj or .ply) and with --param the
       parameterisation. Stops at --faces triangles or before a collapse whose error exceeds
       --max-error (absolute) or --max-error-relative (of MESH's bbox diagonal); one of them is
       required. Where the constraint blocks the target, the smallest injective mesh reached is
       written and the rejected collapses are counted by reason. --lock-edges FILE: one edge
       per line, two 0-based vertex indices of MESH; --lock-vertices FILE: one index per line
       ('#' comments and blank lines allowed). --unconstrained: plain QEM, for comparison.
       --preserve-boundary keeps open borders; --max-normal-deviation (default 90) and
       --min-quality (default 0.02) guard flips and slivers. The result is checked (mapped,
       eq 10, flips, --fold-samples fold test, default 100000) and measured with metro
       (--no-metro skips it). --weld merges MESH's vertices at identical positions first.
bake   displacement map of DETAIL over CONTROL (paper eq 7-9): DETAIL's vertices are
       parameterised over CONTROL (or --param P.lmp is loaded), the map is baked over
       CONTROL's UVs (validated) or a generated atlas (--gutter texels, default 2) and written
       as 32-bit float OpenEXR (.exr) or 16-bit PNG with scale/offset (.png), each with the
       sidecar DISP.exr.json / DISP.png.json holding scale, offset, size and the atlas. --size N (default 2048)
       or --width/--height. Holes are filled (normal line, then diffusion) unless --no-fill.
rebuild  the level-K (0..6) uniform subdivision of CONTROL displaced by DISP (what bake wrote,
       either format, with its sidecar); CONTROL may be deformed (same topology). Writes OUT
       (.obj or .ply); --against SCAN measures it with metro (SCAN as A).
Input meshes are .obj, .ply, .gltf or .glb files (glTF: the default scene's triangle
primitives, skinned meshes in their bind pose); output meshes are .obj or .ply.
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
    "--faces",
    "--max-error",
    "--max-error-relative",
    "--lock-edges",
    "--lock-vertices",
    "--max-normal-deviation",
    "--min-quality",
    "--param",
    "--size",
    "--width",
    "--height",
    "--gutter",
    "--level",
    "--against",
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
        println!("{}", metro_json(pa, pb, &r, seconds));
    } else {
        println!("metro {pa} -> {pb}  (diagonal {:.6}, {seconds:.3} s)", r.diagonal);
        print_metro_lines(&r, "");
    }
    Ok(())
}

/// The JSON object `layermesh metro --json` prints (also `metro` in `simplify --json`).
fn metro_json(a: &str, b: &str, r: &MetroReport, seconds: f64) -> Value {
    json!({
        "a": a, "b": b,
        "forward": stats_json(&r.forward, r.diagonal),
        "backward": stats_json(&r.backward, r.diagonal),
        "hausdorff": r.hausdorff,
        "hausdorff_relative": r.hausdorff / r.diagonal,
        "diagonal": r.diagonal,
        "seconds": seconds,
    })
}

/// The forward, backward and Hausdorff lines of the text report, each after `indent`.
fn print_metro_lines(r: &MetroReport, indent: &str) {
    let d = r.diagonal;
    for (name, s) in [("forward ", &r.forward), ("backward", &r.backward)] {
        println!(
            "{indent}  {name} max {:.6e} ({:.3e})  mean {:.6e} ({:.3e})  rms {:.6e} ({:.3e})  samples {}",
            s.max,
            s.max / d,
            s.mean,
            s.mean / d,
            s.rms,
            s.rms / d,
            s.samples
        );
    }
    println!("{indent}  hausdorff {:.6e} ({:.3e} of diagonal)", r.hausdorff, r.hausdorff / d);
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

/// Reads a lock file: after removing `#` comments, every non-blank line holds exactly
/// `per_line` whitespace-separated 0-based vertex indices below `vertex_count`. Returns each
/// line's indices with its 1-based line number.
fn read_index_file(
    path: &str,
    per_line: usize,
    vertex_count: usize,
) -> Result<Vec<(usize, Vec<u32>)>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: cannot read file: {e}"))?;
    let what = if per_line == 1 { "one vertex index" } else { "two vertex indices" };
    let mut lines = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let bad = |message: String| format!("{path}: line {}: {message}", n + 1);
        let fields: Vec<&str> = line.split('#').next().unwrap_or("").split_whitespace().collect();
        if fields.is_empty() {
            continue;
        }
        if fields.len() != per_line {
            return Err(bad(format!(
                "expected {what}, found {} fields '{}'",
                fields.len(),
                fields.join(" ")
            )));
        }
        let mut indices = Vec::with_capacity(per_line);
        for f in fields {
            let i: u64 = f
                .parse()
                .map_err(|_| bad(format!("'{f}' is not a vertex index (a non-negative integer)")))?;
            if i >= vertex_count as u64 {
                return Err(bad(format!(
                    "vertex {i} is out of range: the mesh has {vertex_count} vertices (indices are 0-based)"
                )));
            }
            indices.push(i as u32);
        }
        lines.push((n + 1, indices));
    }
    Ok(lines)
}

/// Fails unless `path`'s directory exists (checked before a long run, not after it).
fn check_output_dir(option: &str, path: &str) -> Result<(), String> {
    match Path::new(path).parent() {
        Some(dir) if !dir.as_os_str().is_empty() && !dir.is_dir() => {
            Err(format!("{option} {path}: directory {} does not exist", dir.display()))
        }
        _ => Ok(()),
    }
}

/// Fails unless `path` ends in .obj or .ply and its directory exists.
fn check_mesh_output(option: &str, path: &str) -> Result<(), String> {
    let ext = Path::new(path).extension().and_then(|e| e.to_str()).unwrap_or("");
    if !(ext.eq_ignore_ascii_case("obj") || ext.eq_ignore_ascii_case("ply")) {
        return Err(format!("{option} {path}: unsupported mesh file; expected .obj or .ply"));
    }
    check_output_dir(option, path)
}

fn stop_name(stop: StopReason) -> &'static str {
    match stop {
        StopReason::TargetReached => "target_reached",
        StopReason::MaxError => "max_error",
        StopReason::Blocked => "blocked",
    }
}

fn simplify_cmd(args: &Args) -> Result<(), String> {
    args.only(&[
        "--json",
        "--faces",
        "--max-error",
        "--max-error-relative",
        "--lock-edges",
        "--lock-vertices",
        "--preserve-boundary",
        "--unconstrained",
        "--max-normal-deviation",
        "--min-quality",
        "--max-abs-d",
        "--fold-samples",
        "--no-metro",
        "--weld",
        "--threads",
        "-o",
        "--param",
    ])?;
    let [pm] = args.positional.as_slice() else {
        return Err("simplify takes exactly one MESH".into());
    };
    let target = args.number::<usize>("--faces")?;
    let max_error = args.number::<f64>("--max-error")?;
    let max_error_relative = args.number::<f64>("--max-error-relative")?;
    if target.is_none() && max_error.is_none() && max_error_relative.is_none() {
        return Err("give a target: --faces N and/or --max-error E or --max-error-relative R".into());
    }
    let out = args.value("-o").ok_or("-o CONTROL.obj (or .ply) is required")?;
    check_mesh_output("-o", out)?;
    let param_out = args.value("--param");
    if let Some(p) = param_out {
        check_output_dir("--param", p)?;
    }
    let defaults = SimplifyOptions::default();
    let threads = args.number::<usize>("--threads")?.unwrap_or(0);
    let (max_normal_deviation, min_quality, fold_samples) = (
        args.number::<f64>("--max-normal-deviation")?,
        args.number::<f64>("--min-quality")?,
        args.number::<u64>("--fold-samples")?,
    );
    let mut mesh = load(pm)?;
    let file_vertices = mesh.vertex_count();
    // Lock files index MESH as read; --weld renumbers, so they go through the weld's remap.
    let mut remap: Option<Vec<u32>> = None;
    let mut welded = 0;
    if args.has("--weld") {
        let (w, r) = mesh.weld(0.0).map_err(|e| e.to_string())?;
        welded = r.merged_vertices;
        remap = Some(r.remap);
        mesh = w;
    }
    let renumber = |i: u32| remap.as_ref().map_or(i, |r| r[i as usize]);
    let mut locked_vertices = Vec::new();
    if let Some(path) = args.value("--lock-vertices") {
        for (_, v) in read_index_file(path, 1, file_vertices)? {
            locked_vertices.push(renumber(v[0]));
        }
        locked_vertices.sort_unstable();
        locked_vertices.dedup();
    }
    let mut locked_edges = Vec::new();
    if let Some(path) = args.value("--lock-edges") {
        let edges: HashSet<[u32; 2]> = mesh
            .triangles()
            .iter()
            .flat_map(|t| [[t[0], t[1]], [t[1], t[2]], [t[2], t[0]]])
            .map(|[a, b]| [a.min(b), a.max(b)])
            .collect();
        for (line, v) in read_index_file(path, 2, file_vertices)? {
            let (a, b) = (renumber(v[0]), renumber(v[1]));
            let e = [a.min(b), a.max(b)];
            if a == b {
                return Err(if v[0] == v[1] {
                    format!("{path}: line {line}: an edge needs two different vertices, got {} twice", v[0])
                } else {
                    format!("{path}: line {line}: vertices {} and {} are welded into one", v[0], v[1])
                });
            }
            if !edges.contains(&e) {
                return Err(format!(
                    "{path}: line {line}: vertices {} and {} are not joined by an edge of {pm}",
                    v[0], v[1]
                ));
            }
            locked_edges.push(e);
        }
        locked_edges.sort_unstable();
        locked_edges.dedup();
    }
    let options = SimplifyOptions {
        target_triangles: target,
        max_error,
        max_error_relative,
        injective: !args.has("--unconstrained"),
        preserve_boundary: args.has("--preserve-boundary"),
        locked_vertices,
        locked_edges,
        max_normal_deviation_degrees: max_normal_deviation.unwrap_or(defaults.max_normal_deviation_degrees),
        min_triangle_quality: min_quality.unwrap_or(defaults.min_triangle_quality),
        max_abs_d: args.number::<f64>("--max-abs-d")?,
        barycentric_tolerance: defaults.barycentric_tolerance,
        metro: if args.has("--no-metro") { None } else { Some(MetroOptions::default()) },
        fold_samples: fold_samples.unwrap_or(defaults.fold_samples),
    };
    let bar = Bar::new("simplify");
    let progress = |f: f32| bar.report(f);
    let (control, param, report) = layermesh::parallel::with_threads(threads, || {
        layermesh::simplify::injective(&mesh, &options, Some(&progress))
    })
    .and_then(|r| r)
    .map_err(|e| e.to_string())?;
    mesh::io::save(&control, Path::new(out)).map_err(|e| e.to_string())?;
    if let Some(p) = param_out {
        param.save(p).map_err(|e| e.to_string())?;
    }
    let pr = param.report();
    let mapped_fraction = if pr.points == 0 { 0.0 } else { pr.mapped as f64 / pr.points as f64 };
    let (c, t, rj) = (&report.check, report.seconds, report.rejected);
    let f = c.fold;
    let diag = mesh.bbox_diagonal();
    if args.has("--json") {
        // Fold fractions are null when the fold test was skipped (--fold-samples 0).
        let fold = |x: f64| if f.samples == 0 { Value::Null } else { json!(x) };
        let v = json!({
            "mesh": pm, "output": out, "param": param_out,
            "injective": options.injective,
            "input_vertices": report.input_vertices,
            "input_triangles": report.input_triangles,
            "welded_vertices": welded,
            "vertices": report.vertices,
            "triangles": report.triangles,
            "target_triangles": report.target_triangles,
            "target_reached": report.target_reached,
            "stop": stop_name(report.stop),
            "max_error": options.max_error,
            "max_error_relative": options.max_error_relative,
            "locked_vertices": options.locked_vertices.len(),
            "locked_edges": options.locked_edges.len(),
            "collapses_tried": report.collapses_tried,
            "collapses_applied": report.collapses_applied,
            "rejected": {
                "topology": rj.topology, "flip": rj.flip, "quality": rj.quality, "lock": rj.lock,
                "unmappable": rj.unmappable, "eq10": rj.eq10, "mapped_flip": rj.mapped_flip,
            },
            "rejected_total": rj.total(),
            "initial_violations": report.initial_violations,
            "max_collapse_error": report.max_collapse_error,
            "max_collapse_error_relative": report.max_collapse_error / diag,
            "diagonal": diag,
        });
        // Two literals: one would exceed serde_json's macro recursion limit.
        let check = json!({
            "points": pr.points,
            "mapped": pr.mapped,
            "outside": pr.outside,
            "mapped_fraction": mapped_fraction,
            "max_abs_d": pr.max_abs_d,
            "max_abs_d_limit": pr.max_abs_d_limit,
            "mean_abs_d": pr.mean_abs_d,
            "eq10_violations": c.eq10_violations,
            "flipped": c.flipped,
            "violations": c.violations,
            "triangles_with_unmapped_vertex": c.triangles_with_unmapped_vertex,
            "fold_samples": f.samples,
            "fold_exactly_once_fraction": fold(f.exactly_once_fraction()),
            "fold_none_fraction": fold(f.none_fraction()),
            "fold_multiple_fraction": fold(f.multiple_fraction()),
            "fold_crossings": f.crossings,
            "fold_consistent_crossings": f.consistent_crossings,
            "roundtrip_max_error": c.roundtrip_max_error,
            "metro": report.metro.as_ref().map(|m| metro_json(pm, out, m, t.metro)),
            "seconds": t.total,
            "seconds_by_phase": {
                "setup": t.setup, "collapse": t.collapse, "check": t.check, "metro": t.metro, "total": t.total,
            },
        });
        let (Value::Object(mut v), Value::Object(check)) = (v, check) else { unreachable!() };
        v.extend(check);
        println!("{}", Value::Object(v));
    } else {
        let mode = if options.injective { "injective" } else { "unconstrained" };
        println!("simplify {pm} -> {out}  ({mode}, {:.3} s)", t.total);
        let outcome = match (report.target_triangles, report.stop) {
            (Some(n), StopReason::TargetReached) => format!("target {n} reached"),
            (target, stop) => {
                let why = match stop {
                    StopReason::MaxError => "every remaining collapse exceeds the error limit",
                    _ => "blocked: every remaining collapse is rejected",
                };
                match target {
                    Some(n) => format!("target {n} not reached: {why}"),
                    None => format!("stopped: {why}"),
                }
            }
        };
        println!("  triangles   {} -> {} ({outcome})", report.input_triangles, report.triangles);
        println!("  vertices    {} -> {}", report.input_vertices, report.vertices);
        println!(
            "  collapses   {} applied of {} tried; largest error {:.4e} ({:.3e} of the diagonal)",
            report.collapses_applied,
            report.collapses_tried,
            report.max_collapse_error,
            report.max_collapse_error / diag
        );
        println!(
            "  rejected    {}: topology {}, flip {}, quality {}, lock {}, unmappable {}, eq 10 {}, mapped flip {}",
            rj.total(),
            rj.topology,
            rj.flip,
            rj.quality,
            rj.lock,
            rj.unmappable,
            rj.eq10,
            rj.mapped_flip
        );
        if report.initial_violations > 0 {
            println!(
                "  input       {} triangles fail the injectivity test on the input itself (left out)",
                report.initial_violations
            );
        }
        if let Some(m) = &report.metro {
            println!("  metro       {pm} -> {out}  (diagonal {:.6})", m.diagonal);
            print_metro_lines(m, "  ");
        }
        println!(
            "  check       {} of {} vertices mapped ({:.4} %); {} triangles violate ({} eq 10, {} flipped, {} with an unmapped vertex)",
            pr.mapped,
            pr.points,
            100.0 * mapped_fraction,
            c.violations,
            c.eq10_violations,
            c.flipped,
            c.triangles_with_unmapped_vertex
        );
        if f.samples > 0 {
            println!(
                "  fold test   {} samples: exactly once {:.4}, none {:.4}, more {:.4}",
                f.samples,
                f.exactly_once_fraction(),
                f.none_fraction(),
                f.multiple_fraction()
            );
        }
        println!(
            "  time        setup {:.3} s, collapse {:.3} s, check {:.3} s, metro {:.3} s",
            t.setup, t.collapse, t.check, t.metro
        );
        match param_out {
            Some(p) => println!("  saved       {out}, {p}"),
            None => println!("  saved       {out}"),
        }
    }
    Ok(())
}

fn bake_cmd(args: &Args) -> Result<(), String> {
    args.only(&[
        "--json",
        "-o",
        "--size",
        "--width",
        "--height",
        "--param",
        "--gutter",
        "--no-fill",
        "--max-abs-d",
        "--weld",
        "--threads",
    ])?;
    let [pc, pd] = args.positional.as_slice() else {
        return Err("bake takes two meshes CONTROL DETAIL".into());
    };
    let out = args.value("-o").ok_or("bake needs -o DISP.exr or -o DISP.png")?;
    ImageFormat::from_path(Path::new(out)).map_err(|e| e.to_string())?;
    check_output_dir("-o", out)?;
    let size = args.number::<u32>("--size")?.unwrap_or(2048);
    let (width, height) =
        (args.number::<u32>("--width")?.unwrap_or(size), args.number::<u32>("--height")?.unwrap_or(size));
    let gutter = args.number::<f64>("--gutter")?.unwrap_or(2.0);
    let threads = args.number::<usize>("--threads")?.unwrap_or(0);
    let control = load(pc)?;
    let mut detail = load(pd)?;
    if args.has("--weld") {
        detail = detail.weld(0.0).map_err(|e| e.to_string())?.0;
    }
    let start = Instant::now();
    let param = match args.value("--param") {
        Some(p) => Param::load(p).map_err(|e| e.to_string())?,
        None => {
            let options =
                ParamOptions { max_abs_d: args.number::<f64>("--max-abs-d")?, ..Default::default() };
            let bar = Bar::new("param");
            let progress = |f: f32| bar.report(f);
            layermesh::parallel::with_threads(threads, || {
                Param::build(&control, &detail, &options, Some(&progress))
            })
            .and_then(|r| r)
            .map_err(|e| e.to_string())?
            .0
        }
    };
    let param_seconds = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let given = control.uvs().is_some();
    let atlas = if given {
        Atlas::from_mesh_uvs(&control).map_err(|e| format!("{pc}: {e}"))?
    } else {
        let o = AtlasOptions { width, height, gutter_texels: gutter };
        Atlas::generate(&control, &o).map_err(|e| e.to_string())?.0
    };
    let atlas_report = atlas.report(&control, width, height);
    let atlas_seconds = start.elapsed().as_secs_f64();
    let options = BakeOptions {
        gutter_texels: gutter,
        fill_holes: !args.has("--no-fill"),
        max_abs_d: args.number::<f64>("--max-abs-d")?,
        ..Default::default()
    };
    let bar = Bar::new("bake");
    let progress = |f: f32| bar.report(f);
    let start = Instant::now();
    let baked = layermesh::parallel::with_threads(threads, || {
        bake_image(&param, &control, &detail, &atlas, width, height, &options, Some(&progress))
    })
    .and_then(|r| r)
    .map_err(|e| e.to_string())?;
    let bake_seconds = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let image = DisplacementImage { width, height, values: baked.values };
    let written =
        write_displacement(Path::new(out), &image, &atlas, Some(&baked.mask)).map_err(|e| e.to_string())?;
    let write_seconds = start.elapsed().as_secs_f64();
    let r = &baked.report;
    let step = written.quantisation.as_ref().map(|q| q.scale);
    if args.has("--json") {
        let v = json!({
            "control": pc, "detail": pd, "output": out,
            "sidecar": written.sidecar_path.display().to_string(),
            "width": width, "height": height,
            "atlas": if given { "given" } else { "generated" },
            "charts": atlas_report.charts,
            "utilisation": atlas_report.utilisation,
            "coverage_fraction": r.coverage_fraction(),
            "chart_texels": r.samples,
            "gutter_texels": r.gutter,
            "covered_texels": r.covered,
            "fold_texels": r.fold,
            "filled_texels": r.filled(),
            "ray_filled_texels": r.ray_filled,
            "diffused_texels": r.diffused,
            "unfilled_texels": r.unfilled,
            "empty_texels": r.empty,
            "min_d": r.min_d, "max_d": r.max_d,
            "quantisation_step": step,
            "image_bytes": written.image_bytes,
            "sidecar_bytes": written.sidecar_bytes,
            "seconds": { "param": param_seconds, "atlas": atlas_seconds, "bake": bake_seconds, "write": write_seconds },
        });
        println!("{v}");
    } else {
        println!("bake {pd} over {pc} -> {out} ({width} x {height}, {bake_seconds:.3} s)");
        println!(
            "  atlas       {} ({} charts, utilisation {:.3})",
            if given { "the control's UVs" } else { "generated" },
            atlas_report.charts,
            atlas_report.utilisation
        );
        println!(
            "  texels      {} in charts ({} gutter), covered {:.4}, fold {}, filled {} ({} by the normal line, {} diffused), unfilled {}",
            r.samples,
            r.gutter,
            r.coverage_fraction(),
            r.fold,
            r.filled(),
            r.ray_filled,
            r.diffused,
            r.unfilled
        );
        println!("  d           {:.6e} .. {:.6e}", r.min_d, r.max_d);
        match step {
            Some(q) => println!("  png16       quantisation step {q:.4e}, {} bytes", written.image_bytes),
            None => println!("  exr         32-bit float, {} bytes", written.image_bytes),
        }
        println!("  sidecar     {}", written.sidecar_path.display());
    }
    Ok(())
}

fn rebuild_cmd(args: &Args) -> Result<(), String> {
    args.only(&["--json", "-o", "--level", "--against", "--threads"])?;
    let [pc, pdisp] = args.positional.as_slice() else {
        return Err("rebuild takes CONTROL DISP".into());
    };
    let out = args.value("-o").ok_or("rebuild needs -o OUT.obj")?;
    check_mesh_output("-o", out)?;
    let level = args.number::<u32>("--level")?.ok_or("rebuild needs --level K")?;
    let threads = args.number::<usize>("--threads")?.unwrap_or(0);
    let control = load(pc)?;
    let read = read_displacement(Path::new(pdisp)).map_err(|e| e.to_string())?;
    let atlas = Atlas::from_corner_uvs(&control, read.uvs).map_err(|e| format!("{pdisp}: {e}"))?;
    let start = Instant::now();
    let img = &read.image;
    let mesh = layermesh::parallel::with_threads(threads, || {
        rebuild_image(&control, &atlas, &img.values, img.width, img.height, level)
    })
    .and_then(|r| r)
    .map_err(|e| e.to_string())?;
    let seconds = start.elapsed().as_secs_f64();
    mesh::io::save(&mesh, Path::new(out)).map_err(|e| e.to_string())?;
    let metro = match args.value("--against") {
        Some(scan_path) => {
            let scan = load(scan_path)?;
            let start = Instant::now();
            let r = layermesh::parallel::with_threads(threads, || {
                layermesh::metro::metro(&scan, &mesh, &MetroOptions::default(), None)
            })
            .and_then(|r| r)
            .map_err(|e| e.to_string())?;
            Some((scan_path, r, start.elapsed().as_secs_f64()))
        }
        None => None,
    };
    if args.has("--json") {
        let v = json!({
            "control": pc, "displacement": pdisp, "output": out, "level": level,
            "width": img.width, "height": img.height,
            "triangles": mesh.triangle_count(), "vertices": mesh.vertex_count(),
            "seconds": seconds,
            "metro": metro.as_ref().map(|(a, r, s)| metro_json(a, out, r, *s)),
        });
        println!("{v}");
    } else {
        println!(
            "rebuild {pc} + {pdisp} level {level} -> {out}: {} triangles, {} vertices ({seconds:.3} s)",
            mesh.triangle_count(),
            mesh.vertex_count()
        );
        if let Some((a, r, _)) = &metro {
            println!("  metro against {a}:");
            print_metro_lines(r, "  ");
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
        "simplify" => parse_args(&raw[1..]).and_then(|a| simplify_cmd(&a)),
        "bake" => parse_args(&raw[1..]).and_then(|a| bake_cmd(&a)),
        "rebuild" => parse_args(&raw[1..]).and_then(|a| rebuild_cmd(&a)),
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
