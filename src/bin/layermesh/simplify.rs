//! `layermesh simplify`: the injective simplification.

use std::path::Path;

use layermesh::mesh::{self};
use layermesh::metro::MetroOptions;
use layermesh::simplify::{SimplifyOptions, StopReason};
use serde_json::{Value, json};

use crate::args::{Args, Bar, check_mesh_output, check_output_dir, load, read_index_file};
use crate::metro::{metro_json, print_metro_lines};
use crate::option_flags::{flag, flag_message, message};

pub(crate) fn stop_name(stop: StopReason) -> &'static str {
    match stop {
        StopReason::TargetReached => "target_reached",
        StopReason::MaxError => "max_error",
        StopReason::Blocked => "blocked",
    }
}

pub(crate) fn simplify_cmd(args: &Args) -> Result<(), String> {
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
        "--fold-guard",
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
    // Each lock's file line and indices as read, to name them when the library refuses one.
    let mut vertex_lines = Vec::new();
    let mut locked_vertices = Vec::new();
    if let Some(path) = args.value("--lock-vertices") {
        for (line, v) in read_index_file(path, Some(1), file_vertices)? {
            locked_vertices.push(renumber(v[0]));
            vertex_lines.push((line, v));
        }
    }
    let mut edge_lines = Vec::new();
    let mut locked_edges = Vec::new();
    if let Some(path) = args.value("--lock-edges") {
        for (line, v) in read_index_file(path, Some(2), file_vertices)? {
            let (a, b) = (renumber(v[0]), renumber(v[1]));
            locked_edges.push([a.min(b), a.max(b)]);
            edge_lines.push((line, v));
        }
    }
    let mut options = SimplifyOptions {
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
        fold_guard: args.number::<f64>("--fold-guard")?,
    };
    options.validate(&mesh).map_err(|e| {
        let (option, lines) = match e.field {
            "locked_vertices" => ("--lock-vertices", &vertex_lines),
            "locked_edges" => ("--lock-edges", &edge_lines),
            _ => return flag_message(&e),
        };
        let (Some(i), Some(path)) = (e.index, args.value(option)) else { return flag_message(&e) };
        let (line, v) = &lines[i];
        let what = match v.as_slice() {
            [a, b] => format!("vertices {a} and {b}"),
            v => format!("vertex {}", v[0]),
        };
        let welded = if remap.is_some() { " (after --weld)" } else { "" };
        format!("{path}: line {line}: {what}{}{welded}", e.problem_with(&flag))
    })?;
    // Duplicate locks lock nothing more; the report counts each lock once.
    options.locked_vertices.sort_unstable();
    options.locked_vertices.dedup();
    options.locked_edges.sort_unstable();
    options.locked_edges.dedup();
    let bar = Bar::new("simplify");
    let progress = |f: f32| bar.report(f);
    let (control, param, report) = layermesh::parallel::with_threads(threads, || {
        layermesh::simplify::injective(&mesh, &options, Some(&progress))
    })
    .and_then(|r| r)
    .map_err(message)?;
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
                "fold": rj.fold,
            },
            "fold_guard": options.fold_guard,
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
            "metro": report.metro.as_ref().map(|m| metro_json(pm, out, m, t.metro)),
            "seconds": t.total,
            "seconds_by_phase": {
                "setup": t.setup, "collapse": t.collapse, "check": t.check, "metro": t.metro, "total": t.total,
            },
        });
        let (Value::Object(mut v), Value::Object(check)) = (v, check) else { unreachable!() };
        v.extend(check);
        v.extend(c.to_json());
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
            "  rejected    {}: topology {}, flip {}, quality {}, lock {}, unmappable {}, eq 10 {}, mapped flip {}, fold {}",
            rj.total(),
            rj.topology,
            rj.flip,
            rj.quality,
            rj.lock,
            rj.unmappable,
            rj.eq10,
            rj.mapped_flip,
            rj.fold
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
