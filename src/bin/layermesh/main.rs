//! `layermesh`: command-line tool over the library, one subcommand per stage.

mod animate;
mod args;
mod bake;
mod batch;
mod demo;
mod fit;
mod hull;
mod info;
mod metro;
mod option_flags;
mod param;
mod pipeline;
mod simplify;

use std::process::ExitCode;

use layermesh::fit::FitOptions;

use crate::animate::animate_cmd;
use crate::args::{parse_args, parse_args_with_switches};
use crate::bake::{bake_cmd, rebuild_cmd};
use crate::batch::batch_cmd;
use crate::demo::demo_cmd;
use crate::fit::fit_cmd;
use crate::hull::hull_cmd;
use crate::info::info;
use crate::metro::metro_cmd;
use crate::param::param_cmd;
use crate::pipeline::pipeline_cmd;
use crate::simplify::simplify_cmd;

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
                      [--min-quality Q] [--max-abs-d X] [--fold-guard K] [--fold-samples N]
                      [--no-metro] [--weld] [--threads N] [--json]
  layermesh bake CONTROL DETAIL -o DISP.exr|DISP.png [--size N] [--width W --height H]
                      [--param P.lmp] [--gutter G] [--no-fill] [--max-abs-d X] [--weld]
                      [--threads N] [--json]
  layermesh rebuild CONTROL DISP --level K -o OUT.obj [--against SCAN] [--threads N] [--json]
  layermesh fit TEMPLATE DATA -o FITTED.obj [--landmarks FILE] [--exclude FILE] [--fix FILE]
                      [--closest-point] [--gradient-descent] [--no-prealign]
                      [--no-similarity-steps] [--no-vertex-slack] [--shape-weight W]
                      [--data-weight W] [--landmark-weight W] [--initial-sigma S]
                      [--final-sigma S] [--anneal-rate R] [--iterations N] [--tolerance T]
                      [--refine N] [--weld-template] [--as-points] [--no-metro] [--threads N] [--json]
  layermesh animate --model MODEL.glb --motion CLIP.bvh|CLIP.glb -o OUT.glb [--clip N]
                      [--control CONTROL] [--detail DETAIL --param P.lmp]
                      [--displacement DISP --level K] [--map MAP.txt] [--scale S]
                      [--frames FIRST:END] [--step N] [--dqs] [--auto-weights]
                      [--no-detail-mesh] [--threads N] [--json]
  layermesh pipeline --scan SCAN -o OUTDIR [--template MODEL.glb] [--motion CLIP.bvh|CLIP.glb]
                      [--faces N] [--map N] [--map-step REL] [--level L] [--metro-samples N]
                      [--fold-samples N] [--fold-guard K] [--joints N] [--picture-size N] [--up x|y|z]
                      [--threads N] [--json]
  layermesh pipeline --views RIG.json --template MODEL.glb -o OUTDIR [--motion CLIP.bvh|CLIP.glb]
                      [--displacement] [--resolution N] [--bounds XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX]
                      [--threshold T] [--outside keep|carve] [--smooth N] [the options above]
  layermesh batch DIR -o OUTDIR [--jobs N] [the pipeline's options but --scan] [--json]
  layermesh hull RIG.json -o HULL.ply [--resolution N] [--bounds XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX]
                      [--threshold T] [--outside keep|carve] [--smooth N] [--threads N] [--json]
  layermesh demo [-o OUTDIR] [--quick] [--scan-triangles N] [--picture-size N] [--threads N]
                      [--json]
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
@FIT_HELP@
animate  the layered model driven by a motion clip, written as one skinned, animated .glb. The
       skeleton and skin weights come from MODEL (a skinned glTF; weights renormalised, the
       repairs reported); the control mesh is MODEL's mesh, or --control (same topology: the
       model's weights; another topology: each vertex takes its nearest model vertex's;
       --auto-weights: bone-heat weights), welded. A --control mesh reshaped from the model
       (e.g. by fit) carries the skeleton along: each joint moves by the similarity that best
       maps its weighted vertices, and the clip is retargeted onto the moved skeleton. The detail: --detail DETAIL --param P.lmp
       (exact, through the parameterisation; its control mesh is used) or --displacement DISP
       --level K (the map rebuilt at level K; the map is stored in the file with its atlas as
       the control mesh's TEXCOORD_0); DETAIL is welded when the .lmp maps welded vertices. The clip (--clip N of a glTF, or a BVH) is retargeted
       onto the model's skeleton unless it is the same skeleton: joint map guessed from the
       humanoid structure, or --map MAP.txt ('SOURCE TARGET' joint names per line), root motion
       scaled by leg lengths (--scale S). --frames FIRST:END and --step N pick frames; --dqs
       measures dual-quaternion skinning (the file itself is skinned by the viewer).
pipeline  the whole pipeline on SCAN, results in OUTDIR (see docs/pipeline.md). Without
       --template the injective simplification makes the control mesh (--faces, default
       1000); with a skinned glTF template it is aligned, posed by its skeleton and fitted.
       Then the parameterisation, the displacement map (--map N x N; default 0 chooses N
       from the scan's sampling; --map-step: the 16-bit PNG's quantisation step relative to
       the diagonal, default 8e-6, 0 for the finest), the model rebuilt at levels 0..L (--level, default 3),
       measured with metro
       (--metro-samples per direction, default 200000), skin weights (the template's, or bone
       heat on an automatic --joints chain, default 6), the animation (--motion retargeted,
       else the template's own clip, else a built-in sway cycle), model.glb and layered.glb,
       pictures (--up: the scan's up axis for the camera, default y) and
       report.json/report.md. A stage that fails stops the run with its name
       and cause; OUTDIR is only written when every stage succeeded.
       --views RIG.json (instead of --scan; paper section 4, docs/hull.md): the visual hull
       of the rig's silhouettes, carved as by hull (--resolution, --bounds, --threshold,
       --outside, --smooth) and written as hull.ply, is the data: --template is required,
       posed onto the hull and fitted by closest point with the shape constraints (on hull
       data RPM hoods the head), then skinned and animated; the fitted control's Metro
       against the hull is in the report. No displacement layer (no param.lmp, map or
       levels: the hull is too noisy for one, as in the paper); --displacement builds it
       over the hull all the same.
batch  the pipeline on every scan in DIR (its .obj, .ply, .gltf and .glb files, in name order,
       not recursive), each into OUTDIR/<file stem> (a stem already taken gets -2, -3, ...),
       with the pipeline's options (--template and --motion apply to every scan; keep them out
       of DIR). --jobs N scans run at a time (default 1: each run already uses every thread)
       and share one pool of --threads workers (default all cores); the results do not depend
       on either. A failing scan is reported and the others go on. A line per finished scan on
       stderr; OUTDIR/batch.json lists every scan (status ok or failed, error, stage, seconds,
       output directory); the exit status is 1 when any scan failed (see docs/batch.md).
hull   the visual hull of calibrated silhouettes (paper section 4; docs/hull.md): RIG.json lists
       the views (OpenCV K, R, t or a 3x4 P, optional distortion; image paths relative to the
       rig file). A pixel is foreground when its value (grey, the largest of R, G, B, or the
       alpha) exceeds --threshold (a fraction of the range, default 0.5). Conservative carving
       on an octree of --resolution cells along the longest side (default 256) of --bounds
       (default: the region every view sees its silhouette in); --outside: what a view says of
       a point outside its image or behind it (keep, the default, or carve). The surface is
       closed, manifold and outward oriented, its vertices on the silhouette boundaries;
       --smooth N rounds of smoothing that never leave the hull. Writes HULL (.obj or .ply).
demo   the pipeline on a procedural character (a detailed scan of about --scan-triangles,
       default 300000, and a generic model with a skeleton), both without and with the
       template, then from multiple views (its silhouettes in a ring of 8 cameras, written
       to OUTDIR/rig/, through pipeline --views with the generic model); results in OUTDIR
       (default layermesh-demo). --quick: a reduced size.
Input meshes are .obj, .ply, .gltf or .glb files (glTF: the default scene's triangle
primitives, skinned meshes in their bind pose); output meshes are .obj or .ply.
--json prints one JSON object on stdout. Errors go to stderr with exit status 1; fit exits
with status 3 when the fit did not converge (its result is written all the same).";

/// The `fit` paragraph of the usage text; `@NAME@` are `FitOptions::default()` values.
const FIT_HELP: &str = "\
    shape-constrained fit of TEMPLATE (its topology, vertex order and UVs are kept) to DATA \
    (paper eq 1-4): robust point matching with an outlier slack and annealing (--closest-point: \
    nearest points instead), vertices moved by a linear solve of E = P + S (--gradient-descent: \
    eq 4's descent). DATA is a mesh and distances go to its surface; --as-points uses only its \
    vertices as points (with the file's normals, if any). TEMPLATE is first placed by a \
    similarity (least squares on >= 3 landmarks, otherwise centroids and sizes; --no-prealign: \
    as given), and similarity steps move it as a whole during the fit (--no-similarity-steps: \
    not). --landmarks FILE: one 'VERTEX X Y Z' per line (a TEMPLATE vertex and its target in \
    DATA's units); --exclude FILE: vertices the data do not attract (holes, free regions); --fix \
    FILE: vertices that keep their pre-aligned place (whitespace-separated indices); all 0-based \
    indices of TEMPLATE as read, '#' comments and blank lines allowed. Weights: --shape-weight \
    (S, default @SHAPE_WEIGHT@), --data-weight (P, default @DATA_WEIGHT@), --landmark-weight \
    (each landmark, default @LANDMARK_WEIGHT@). Annealing: the Gaussian width sigma goes from \
    --initial-sigma (default 0.1 x DATA's diagonal) to --final-sigma (default from the \
    template's edge length and DATA's point spacing), times --anneal-rate (default \
    @ANNEAL_RATE@) per level; the last level runs up to --iterations (default @ITERATIONS@) and \
    converges when the RMS vertex move is at most --tolerance (default @TOLERANCE@) x DATA's \
    diagonal. --refine N: steps of the last stage, which moves the vertices along DATA's \
    normals until DATA lies on the fitted surface (default @REFINE@; 0 ends with the paper's \
    fit). --no-vertex-slack: template vertices must match. --weld-template merges coincident \
    template vertices for the fit (glTF models come split at UV seams); FITTED still has \
    TEMPLATE's vertices as read. FITTED (.obj or .ply) is measured with metro against DATA \
    (--no-metro skips it). If the fit does not converge, FITTED is written all the same, a \
    warning goes to stderr and the exit status is 3.";

/// The usage text, with fit's paragraph filled in from `FitOptions::default()` and wrapped.
fn usage() -> String {
    let d = FitOptions::default();
    let fit = FIT_HELP
        .replace("@SHAPE_WEIGHT@", &d.shape_weight.to_string())
        .replace("@DATA_WEIGHT@", &d.data_weight.to_string())
        .replace("@LANDMARK_WEIGHT@", &d.landmark_weight.to_string())
        .replace("@ANNEAL_RATE@", &d.anneal_rate.to_string())
        .replace("@ITERATIONS@", &d.final_iterations.to_string())
        .replace("@TOLERANCE@", &format!("{:e}", d.tolerance))
        .replace("@REFINE@", &d.refine_iterations.to_string());
    let mut lines = vec![String::from("fit   ")];
    for word in fit.split_whitespace() {
        let line = lines.last_mut().expect("one line");
        if line.len() + 1 + word.len() > 95 {
            lines.push(format!("       {word}"));
        } else {
            line.push(' ');
            line.push_str(word);
        }
    }
    USAGE.replace("@FIT_HELP@", &lines.join("\n"))
}

/// Rust ignores SIGPIPE, so printing to a closed pipe (`layermesh info X | head -1`) would
/// panic in println!; restore the default so the tool ends quietly like other Unix filters.
#[cfg(unix)]
fn default_sigpipe() {
    // SAFETY: setting a signal's disposition to the default at start-up, before any thread.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(not(unix))]
fn default_sigpipe() {}

/// `layermesh CMD --help`: CMD's lines of the usage, its description and the notes that apply
/// to every command, cut from [`usage`]; None for an unknown command.
fn command_help(cmd: &str) -> Option<String> {
    let text = usage();
    let (usage_start, description_start) = (format!("  layermesh {cmd} "), format!("{cmd} "));
    let (mut synopsis, mut description) = (Vec::new(), Vec::new());
    let mut into: Option<&mut Vec<&str>> = None;
    let mut notes = false;
    let mut common = Vec::new();
    for line in text.lines() {
        // Continuation lines are indented by seven spaces or more; a command's first lines are
        // "  layermesh CMD ..." in the synopsis and "CMD  ..." in the descriptions.
        if line.starts_with("       ") {
            if let Some(v) = into.as_mut() {
                v.push(line);
            }
            continue;
        }
        into = None;
        if line.starts_with(&usage_start) {
            synopsis.push(line);
            into = Some(&mut synopsis);
        } else if line.starts_with(&description_start) {
            description.push(line);
            into = Some(&mut description);
        } else if line.starts_with("Input meshes") {
            notes = true;
        }
        if notes {
            common.push(line);
        }
    }
    if synopsis.is_empty() {
        return None;
    }
    Some(format!("Usage:\n{}\n\n{}\n\n{}", synopsis.join("\n"), description.join("\n"), common.join("\n")))
}

fn main() -> ExitCode {
    default_sigpipe();
    let raw: Vec<String> = std::env::args().skip(1).collect();
    let Some(cmd) = raw.first() else {
        eprintln!("{}", usage());
        return ExitCode::from(2);
    };
    let result = match cmd.as_str() {
        "--help" | "-h" | "help" => {
            println!("{}", usage());
            return ExitCode::SUCCESS;
        }
        "--version" | "-V" => {
            println!("layermesh {}", env!("CARGO_PKG_VERSION"));
            return ExitCode::SUCCESS;
        }
        _ if raw[1..].iter().any(|a| a == "--help" || a == "-h") && command_help(cmd).is_some() => {
            println!("{}", command_help(cmd).unwrap_or_default());
            return ExitCode::SUCCESS;
        }
        "info" => parse_args(&raw[1..]).and_then(|a| info(&a)).map(|()| ExitCode::SUCCESS),
        "metro" => parse_args(&raw[1..]).and_then(|a| metro_cmd(&a)).map(|()| ExitCode::SUCCESS),
        "param" => parse_args(&raw[1..]).and_then(|a| param_cmd(&a)).map(|()| ExitCode::SUCCESS),
        "simplify" => parse_args(&raw[1..]).and_then(|a| simplify_cmd(&a)).map(|()| ExitCode::SUCCESS),
        "bake" => parse_args(&raw[1..]).and_then(|a| bake_cmd(&a)).map(|()| ExitCode::SUCCESS),
        "rebuild" => parse_args(&raw[1..]).and_then(|a| rebuild_cmd(&a)).map(|()| ExitCode::SUCCESS),
        "fit" => parse_args(&raw[1..]).and_then(|a| fit_cmd(&a)),
        "animate" => parse_args(&raw[1..]).and_then(|a| animate_cmd(&a)).map(|()| ExitCode::SUCCESS),
        "pipeline" => parse_args_with_switches(&raw[1..], &["--displacement"])
            .and_then(|a| pipeline_cmd(&a))
            .map(|()| ExitCode::SUCCESS),
        "batch" => parse_args(&raw[1..]).and_then(|a| batch_cmd(&a)).map(|()| ExitCode::SUCCESS),
        "hull" => parse_args(&raw[1..]).and_then(|a| hull_cmd(&a)).map(|()| ExitCode::SUCCESS),
        "demo" => parse_args(&raw[1..]).and_then(|a| demo_cmd(&a)).map(|()| ExitCode::SUCCESS),
        other => Err(format!("unknown command '{other}' (try --help)")),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("layermesh {cmd}: error: {e}");
            ExitCode::FAILURE
        }
    }
}
