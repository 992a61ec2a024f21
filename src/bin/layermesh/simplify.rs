//! `layermesh simplify`: the injective simplification.

use std::path::Path;

use layermesh::mesh::{self};
use layermesh::metro::MetroOptions;
use layermesh::simplify::{SimplifyOptions, StopReason};
use serde_json::{Value, json};

use layermesh::options::OptionError;
use layermesh::param::Param;
use layermesh::simplify::SimplifyReport;

use crate::args::{
    Bar, CommonArgs, FoldGuardArgs, NoMetroArg, check_mesh_output, check_output_dir, load, number,
    read_index_file,
};
use crate::metro::{metro_json, print_metro_lines};
use crate::option_flags::{flag, flag_message, message};

pub(crate) fn stop_name(stop: StopReason) -> &'static str {
    match stop {
        StopReason::TargetReached => "target_reached",
        StopReason::MaxError => "max_error",
        StopReason::Blocked => "blocked",
    }
}

/// `layermesh simplify`.
#[derive(clap::Args)]
#[command(group = clap::ArgGroup::new("target").required(true).multiple(true).args(["faces", "max_error", "max_error_relative"]))]
pub(crate) struct SimplifyArgs {
    /// The mesh to simplify
    #[arg(value_name = "MESH")]
    pub(crate) mesh: String,
    /// Target triangle count
    #[arg(long, value_name = "N", value_parser = number::<usize>)]
    pub(crate) faces: Option<usize>,
    /// Stop before a collapse whose error exceeds E (absolute)
    #[arg(long, value_name = "E", value_parser = number::<f64>)]
    pub(crate) max_error: Option<f64>,
    /// Stop before a collapse whose error exceeds R x MESH's bbox diagonal
    #[arg(long, value_name = "R", value_parser = number::<f64>)]
    pub(crate) max_error_relative: Option<f64>,
    /// The control mesh written (.obj or .ply)
    #[arg(short = 'o', value_name = "CONTROL.obj")]
    pub(crate) out: String,
    /// Also save the parameterisation (.lmp)
    #[arg(long, value_name = "OUT.lmp")]
    pub(crate) param: Option<String>,
    /// Edges kept: two 0-based vertex indices of MESH per line
    #[arg(long, value_name = "FILE")]
    pub(crate) lock_edges: Option<String>,
    /// Vertices kept: one 0-based vertex index of MESH per line
    #[arg(long, value_name = "FILE")]
    pub(crate) lock_vertices: Option<String>,
    /// Keep open borders
    #[arg(long)]
    pub(crate) preserve_boundary: bool,
    /// Plain QEM without the injectivity constraint, for comparison
    #[arg(long)]
    pub(crate) unconstrained: bool,
    /// Largest normal change of a collapse, in degrees (default 90)
    #[arg(long, value_name = "DEG", value_parser = number::<f64>)]
    pub(crate) max_normal_deviation: Option<f64>,
    /// Smallest triangle quality a collapse may leave (default 0.02)
    #[arg(long, value_name = "Q", value_parser = number::<f64>)]
    pub(crate) min_quality: Option<f64>,
    /// Envelope of the normal-volume mapping (default MESH's bbox diagonal)
    #[arg(long, value_name = "X", value_parser = number::<f64>)]
    pub(crate) max_abs_d: Option<f64>,
    #[command(flatten)]
    pub(crate) guard: FoldGuardArgs,
    /// Lines of the final fold test (default 100000; 0 skips it)
    #[arg(long, value_name = "N", value_parser = number::<u64>)]
    pub(crate) fold_samples: Option<u64>,
    #[command(flatten)]
    pub(crate) measure: NoMetroArg,
    /// Weld MESH's vertices at identical positions first
    #[arg(long)]
    pub(crate) weld: bool,
    #[command(flatten)]
    pub(crate) common: CommonArgs,
}

/// A lock as its file gave it: the line and the indices (as in MESH, before any weld).
type LockLine = (usize, Vec<u32>);

/// The locks read from the files, numbered as in the mesh simplified, and their file lines.
struct Locks {
    vertices: Vec<u32>,
    edges: Vec<[u32; 2]>,
    vertex_lines: Vec<LockLine>,
    edge_lines: Vec<LockLine>,
}

/// The locked vertices and edges of `--lock-vertices` and `--lock-edges`, numbered as in the
/// mesh simplified (MESH after the weld's `remap`, if any), in file order, with each lock's
/// file line to name it when the library refuses one (the library owns the rules).
fn read_locks(args: &SimplifyArgs, file_vertices: usize, remap: Option<&[u32]>) -> Result<Locks, String> {
    let renumber = |i: u32| remap.map_or(i, |r| r[i as usize]);
    let (mut locked_vertices, mut vertex_lines) = (Vec::new(), Vec::new());
    if let Some(path) = &args.lock_vertices {
        for (line, v) in read_index_file(path, Some(1), file_vertices)? {
            locked_vertices.push(renumber(v[0]));
            vertex_lines.push((line, v));
        }
    }
    let (mut locked_edges, mut edge_lines) = (Vec::new(), Vec::new());
    if let Some(path) = &args.lock_edges {
        for (line, v) in read_index_file(path, Some(2), file_vertices)? {
            let (a, b) = (renumber(v[0]), renumber(v[1]));
            locked_edges.push([a.min(b), a.max(b)]);
            edge_lines.push((line, v));
        }
    }
    Ok(Locks { vertices: locked_vertices, edges: locked_edges, vertex_lines, edge_lines })
}

/// A refused option as the CLI names it: a lock by its file and line, anything else by its flag.
fn option_message(e: &OptionError, args: &SimplifyArgs, locks: &Locks, welded: bool) -> String {
    let (path, lines) = match e.field {
        "locked_vertices" => (&args.lock_vertices, &locks.vertex_lines),
        "locked_edges" => (&args.lock_edges, &locks.edge_lines),
        _ => return flag_message(e),
    };
    let (Some(i), Some(path)) = (e.index, path) else { return flag_message(e) };
    let (line, v) = &lines[i];
    let what = match v.as_slice() {
        [a, b] => format!("vertices {a} and {b}"),
        v => format!("vertex {}", v[0]),
    };
    let welded = if welded { " (after --weld)" } else { "" };
    format!("{path}: line {line}: {what}{}{welded}", e.problem_with(&flag))
}

pub(crate) fn simplify_cmd(args: &SimplifyArgs) -> Result<(), String> {
    let pm = &args.mesh;
    let out = &args.out;
    check_mesh_output("-o", out)?;
    if let Some(p) = &args.param {
        check_output_dir("--param", p)?;
    }
    if args.unconstrained && args.guard.fold_guard.is_some() {
        // Plain QEM keeps no map to guard; asking for both is a mistake worth naming.
        return Err("--fold-guard needs the injective mode (leave out --unconstrained)".into());
    }
    let defaults = SimplifyOptions::default();
    let mut mesh = load(pm)?;
    let file_vertices = mesh.vertex_count();
    // Lock files index MESH as read; --weld renumbers, so they go through the weld's remap.
    let mut remap: Option<Vec<u32>> = None;
    let mut welded = 0;
    if args.weld {
        let (w, r) = mesh.weld(0.0).map_err(|e| e.to_string())?;
        welded = r.merged_vertices;
        remap = Some(r.remap);
        mesh = w;
    }
    let locks = read_locks(args, file_vertices, remap.as_deref())?;
    let mut options = SimplifyOptions {
        target_triangles: args.faces,
        max_error: args.max_error,
        max_error_relative: args.max_error_relative,
        injective: !args.unconstrained,
        preserve_boundary: args.preserve_boundary,
        locked_vertices: locks.vertices.clone(),
        locked_edges: locks.edges.clone(),
        max_normal_deviation_degrees: args
            .max_normal_deviation
            .unwrap_or(defaults.max_normal_deviation_degrees),
        min_triangle_quality: args.min_quality.unwrap_or(defaults.min_triangle_quality),
        max_abs_d: args.max_abs_d,
        barycentric_tolerance: defaults.barycentric_tolerance,
        metro: if args.measure.no_metro { None } else { Some(MetroOptions::default()) },
        fold_samples: args.fold_samples.unwrap_or(defaults.fold_samples),
        fold_guard: args.guard.resolve(defaults.fold_guard),
    };
    options.validate(&mesh).map_err(|e| option_message(&e, args, &locks, remap.is_some()))?;
    // Duplicate locks lock nothing more; the report counts each lock once.
    options.locked_vertices.sort_unstable();
    options.locked_vertices.dedup();
    options.locked_edges.sort_unstable();
    options.locked_edges.dedup();
    let bar = Bar::new("simplify");
    let progress = |f: f32| bar.report(f);
    let (control, param, report) = layermesh::parallel::with_threads(args.common.threads, || {
        layermesh::simplify::injective(&mesh, &options, Some(&progress))
    })
    .and_then(|r| r)
    .map_err(message)?;
    mesh::io::save(&control, Path::new(out)).map_err(|e| e.to_string())?;
    if let Some(p) = &args.param {
        param.save(p).map_err(|e| e.to_string())?;
    }
    let run =
        Run { args, options: &options, param: &param, report: &report, welded, diag: mesh.bbox_diagonal() };
    if args.common.output.json {
        println!("{}", simplify_json(&run));
    } else {
        print_simplify(&run);
    }
    Ok(())
}

/// A finished simplification, for its report.
struct Run<'a> {
    args: &'a SimplifyArgs,
    options: &'a SimplifyOptions,
    param: &'a Param,
    report: &'a SimplifyReport,
    welded: usize,
    diag: f64,
}

/// The object `simplify --json` prints.
fn simplify_json(run: &Run) -> Value {
    let Run { args, options, param, report, welded, diag } = *run;
    let (pm, out, param_out) = (&args.mesh, &args.out, &args.param);
    let pr = param.report();
    let mapped_fraction = if pr.points == 0 { 0.0 } else { pr.mapped as f64 / pr.points as f64 };
    let (c, t, rj) = (&report.check, report.seconds, report.rejected);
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
        "fold_guard": options.fold_guard_in_use(),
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
    Value::Object(v)
}

/// The text report of `simplify`.
fn print_simplify(run: &Run) {
    let Run { args, options, param, report, diag, .. } = *run;
    let (pm, out, param_out) = (&args.mesh, &args.out, &args.param);
    let pr = param.report();
    let mapped_fraction = if pr.points == 0 { 0.0 } else { pr.mapped as f64 / pr.points as f64 };
    let (c, t, rj) = (&report.check, report.seconds, report.rejected);
    let f = c.fold;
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
        crate::param::print_fold_line(&f);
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
