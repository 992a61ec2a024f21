//! `layermesh`: command-line tool over the library, one subcommand per stage.

use std::collections::HashSet;
use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use glam::{DVec3, Vec3};
use layermesh::displacement::image::{DisplacementImage, ImageFormat, read_displacement, write_displacement};
use layermesh::displacement::{Atlas, AtlasOptions, BakeOptions, bake_image, rebuild_image};
use layermesh::fit::{FitData, FitOptions, FitReport, Landmark, Matching, PreAlign, Similarity, Solver};
use layermesh::mesh::{self, Mesh};
use layermesh::metro::{DiagonalMode, MetroOptions, MetroReport};
use layermesh::param::{CheckOptions, Param, ParamOptions};
use layermesh::pipeline::{
    Inputs, Motion, PipelineError, PipelineOptions, PipelineReport, PipelineResult, StageProgress, Template,
    Views, load_motion, load_scan, load_template, load_views, run, run_views,
};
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
    "--fold-guard",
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
    "--landmarks",
    "--exclude",
    "--fix",
    "--shape-weight",
    "--data-weight",
    "--landmark-weight",
    "--initial-sigma",
    "--final-sigma",
    "--anneal-rate",
    "--iterations",
    "--tolerance",
    "--refine",
    "--model",
    "--motion",
    "--clip",
    "--control",
    "--detail",
    "--displacement",
    "--map",
    "--map-step",
    "--scale",
    "--frames",
    "--step",
    "--scan",
    "--template",
    "--metro-samples",
    "--joints",
    "--picture-size",
    "--scan-triangles",
    "--up",
    "--resolution",
    "--bounds",
    "--threshold",
    "--outside",
    "--smooth",
    "--jobs",
    "--views",
];

fn parse_args(raw: &[String]) -> Result<Args, String> {
    parse_args_with_switches(raw, &[])
}

/// [`parse_args`], with `switches` taking no value in this command (`pipeline --displacement`,
/// where `animate --displacement DISP` takes one).
fn parse_args_with_switches(raw: &[String], switches: &[&str]) -> Result<Args, String> {
    let mut positional = Vec::new();
    let mut flags = Vec::new();
    let mut it = raw.iter();
    while let Some(a) = it.next() {
        if a.starts_with("--") || a == "-o" {
            let (name, inline) = match a.split_once('=') {
                Some((n, v)) => (n.to_string(), Some(v.to_string())),
                None => (a.clone(), None),
            };
            if VALUED.contains(&name.as_str()) && !switches.contains(&name.as_str()) {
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

/// A one-line progress bar on stderr when it is a terminal; otherwise nothing, or with
/// [`Bar::with_lines`] a plain percentage line at most once a second.
struct Bar {
    label: &'static str,
    tty: bool,
    lines: bool,
    last: Mutex<i32>,
    /// Without a terminal: when the bar started or last printed a line.
    last_line: Mutex<Instant>,
}

/// Without a terminal, a bar prints at most one line per this many seconds (logs stay short:
/// a stage shorter than this prints none).
const LINE_INTERVAL_SECONDS: f64 = 1.0;

impl Bar {
    fn new(label: &'static str) -> Bar {
        Bar {
            label,
            tty: std::io::stderr().is_terminal(),
            lines: false,
            last: Mutex::new(-1),
            last_line: Mutex::new(Instant::now()),
        }
    }
    fn with_lines(label: &'static str) -> Bar {
        Bar { lines: true, ..Bar::new(label) }
    }
    fn report(&self, f: f32) -> ControlFlow<()> {
        if !self.tty && self.lines {
            let pct = (f * 100.0) as i32;
            let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
            let mut last_line = self.last_line.lock().unwrap_or_else(|e| e.into_inner());
            if pct > *last && last_line.elapsed().as_secs_f64() >= LINE_INTERVAL_SECONDS {
                *last = pct;
                *last_line = Instant::now();
                eprintln!("{}: {pct:3}%", self.label);
            }
        }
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
    if let Some(out) = args.value("-o") {
        check_output_dir("-o", out)?;
    }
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

/// Reads a vertex index file (layermesh::simplify::locks): after removing `#` comments, every
/// non-blank line holds exactly `per_line` (None: any number of) whitespace-separated 0-based
/// vertex indices below `vertex_count`. Returns each line's indices with its 1-based line number.
fn read_index_file(
    path: &str,
    per_line: Option<usize>,
    vertex_count: usize,
) -> Result<Vec<(usize, Vec<u32>)>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: cannot read file: {e}"))?;
    layermesh::simplify::locks::parse_index_lines(&text, path, per_line, vertex_count)
}

/// Reads a text file line by line (layermesh::simplify::locks::parse_fields_lines).
fn read_fields_file<T>(
    path: &str,
    parse: impl FnMut(&dyn Fn(String) -> String, &[&str]) -> Result<T, String>,
) -> Result<Vec<(usize, T)>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: cannot read file: {e}"))?;
    layermesh::simplify::locks::parse_fields_lines(&text, path, parse)
}

/// Fails unless `path`'s directory exists and a file can be created there (checked before a
/// long run, not after it). Outputs are written to a temporary file renamed into place.
fn check_output_dir(option: &str, path: &str) -> Result<(), String> {
    match Path::new(path).parent() {
        Some(dir) if !dir.as_os_str().is_empty() && !dir.is_dir() => {
            Err(format!("{option} {path}: directory {} does not exist", dir.display()))
        }
        _ => layermesh::files::check_writable(Path::new(path)).map_err(|e| format!("{option} {e}")),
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
        for (_, v) in read_index_file(path, Some(1), file_vertices)? {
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
        for (line, v) in read_index_file(path, Some(2), file_vertices)? {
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
        fold_guard: args.number::<f64>("--fold-guard")?,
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

/// The options of `hull` that `pipeline --views` shares (how the hull is carved).
const HULL_FLAGS: &[&str] = &["--resolution", "--bounds", "--threshold", "--outside", "--smooth"];

/// The hull options (`HULL_FLAGS` and `--threads`) and the silhouette threshold.
fn hull_options(args: &Args) -> Result<(layermesh::hull::HullOptions, f64), String> {
    use layermesh::hull::{HullOptions, OutsideRule};
    let bounds = match args.value("--bounds") {
        None => None,
        Some(b) => {
            let v: Vec<f64> = b
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|_| format!("--bounds: '{b}' is not six comma-separated numbers"))?;
            Some(
                <[f64; 6]>::try_from(v)
                    .map_err(|_| format!("--bounds: '{b}' is not six comma-separated numbers"))?,
            )
        }
    };
    let outside = match args.value("--outside") {
        None | Some("keep") => OutsideRule::Keep,
        Some("carve") => OutsideRule::Carve,
        Some(o) => return Err(format!("--outside: '{o}' is not 'keep' or 'carve'")),
    };
    let d = HullOptions::default();
    let options = HullOptions {
        resolution: args.number::<u32>("--resolution")?.unwrap_or(d.resolution),
        bounds,
        outside,
        smoothing_iterations: args.number::<u32>("--smooth")?.unwrap_or(0),
        num_threads: args.number::<usize>("--threads")?.unwrap_or(0),
    };
    let threshold = args.number::<f64>("--threshold")?.unwrap_or(0.5);
    Ok((options, threshold))
}

fn hull_cmd(args: &Args) -> Result<(), String> {
    use layermesh::hull::{rig, visual_hull};
    args.only(&[HULL_FLAGS, &["--json", "-o", "--threads"]].concat())?;
    let [rig_path] = args.positional.as_slice() else {
        return Err("hull takes exactly one RIG.json".into());
    };
    let out = args.value("-o").ok_or("hull needs -o HULL.ply")?;
    let (options, threshold) = hull_options(args)?;
    let start = Instant::now();
    let (_, cameras, silhouettes) =
        rig::load_views(Path::new(rig_path), threshold).map_err(|e| e.to_string())?;
    let load_seconds = start.elapsed().as_secs_f64();
    let bar = Bar::new("hull");
    let progress = |f: f32| bar.report(f);
    let (hull, report) = visual_hull(&cameras, &silhouettes, &options, Some(&progress))
        .map_err(|e| format!("{e}; nothing was written"))?;
    mesh::io::save(&hull, Path::new(out)).map_err(|e| e.to_string())?;
    if args.has("--json") {
        let mut v = report.to_json();
        v["rig"] = json!(rig_path);
        v["output"] = json!(out);
        v["load_seconds"] = json!(load_seconds);
        println!("{v}");
    } else {
        let b = report.bounds;
        println!(
            "hull {rig_path} -> {out}  ({} views, {:.3} s, images read in {load_seconds:.3} s)",
            report.views, report.seconds
        );
        println!(
            "  grid                {} x {} x {} (resolution {}, voxel {:.6}), bounds [{:.4}, {:.4}, {:.4}] - [{:.4}, {:.4}, {:.4}]",
            report.grid[0],
            report.grid[1],
            report.grid[2],
            report.resolution,
            report.voxel_size,
            b[0],
            b[1],
            b[2],
            b[3],
            b[4],
            b[5]
        );
        println!(
            "  carving             {} voxels occupied, {} octree nodes visited in {:.3} s ({:.3e} per second), outside rule {}",
            report.voxels_occupied,
            report.voxels_visited,
            report.carve_seconds,
            report.voxels_visited_per_second(),
            report.outside.name()
        );
        println!(
            "  surface             {} vertices, {} triangles in {:.3} s",
            report.vertices, report.triangles, report.surface_seconds
        );
        for (i, v) in report.per_view.iter().enumerate() {
            println!(
                "  view {i:<3}            {} silhouette pixels, reprojection IoU {:.5}",
                v.silhouette_pixels, v.reprojection_iou
            );
        }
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

/// Reads a landmark file: after removing `#` comments, every non-blank line is
/// `VERTEX X Y Z`, a 0-based vertex index below `vertex_count` and its target position.
fn read_landmarks(path: &str, vertex_count: usize) -> Result<Vec<(usize, Landmark)>, String> {
    read_fields_file(path, |bad, fields| {
        if fields.len() != 4 {
            return Err(bad(format!(
                "expected a landmark 'VERTEX X Y Z', found {} fields '{}'",
                fields.len(),
                fields.join(" ")
            )));
        }
        let vertex = layermesh::simplify::locks::parse_vertex(fields[0], vertex_count).map_err(bad)?;
        let mut target = [0.0; 3];
        for (c, f) in target.iter_mut().zip(&fields[1..]) {
            *c = f
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| bad(format!("'{f}' is not a coordinate (a finite number)")))?;
        }
        Ok(Landmark { vertex, target: DVec3::from_array(target) })
    })
}

/// `fitted`, the fit of `template` welded with `remap`, on `template`'s own vertices: each takes
/// its welded vertex's position (and normal); the triangles and UVs are `template`'s.
fn unweld(template: &Mesh, fitted: &Mesh, remap: &[u32]) -> layermesh::Result<Mesh> {
    let take = |v: &[Vec3]| remap.iter().map(|&r| v[r as usize]).collect::<Vec<_>>();
    let mut mesh = Mesh::new(take(fitted.positions()), template.triangles().to_vec())?;
    if let Some(uvs) = template.uvs() {
        mesh = mesh.with_uvs(uvs.to_vec())?;
    }
    if let Some(normals) = fitted.normals() {
        mesh = mesh.with_normals(take(normals))?;
    }
    Ok(mesh)
}

fn similarity_json(s: &Similarity) -> Value {
    json!({
        "scale": s.scale,
        "rotation": s.rotation.to_array(),
        "translation": s.translation.to_array(),
        "angle_degrees": s.angle_degrees(),
    })
}

/// Bounding-box diagonal of the points the fit sees (what its tolerance is relative to).
fn points_diagonal(points: impl Iterator<Item = Vec3>) -> f64 {
    let (lo, hi) = points
        .fold((DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)), |(lo, hi), p| {
            (lo.min(p.as_dvec3()), hi.max(p.as_dvec3()))
        });
    (hi - lo).length()
}

/// Exit status of a fit that ran but did not converge (the result is still written).
const EXIT_UNCONVERGED: u8 = 3;

fn fit_cmd(args: &Args) -> Result<ExitCode, String> {
    args.only(&[
        "--json",
        "-o",
        "--landmarks",
        "--exclude",
        "--fix",
        "--closest-point",
        "--gradient-descent",
        "--no-prealign",
        "--no-similarity-steps",
        "--no-vertex-slack",
        "--shape-weight",
        "--data-weight",
        "--landmark-weight",
        "--initial-sigma",
        "--final-sigma",
        "--anneal-rate",
        "--iterations",
        "--tolerance",
        "--refine",
        "--weld-template",
        "--as-points",
        "--no-metro",
        "--threads",
    ])?;
    let [pt, pd] = args.positional.as_slice() else {
        return Err("fit takes two meshes TEMPLATE DATA".into());
    };
    let out = args.value("-o").ok_or("fit needs -o FITTED.obj (or .ply)")?;
    check_mesh_output("-o", out)?;
    let d = FitOptions::default();
    let threads = args.number::<usize>("--threads")?.unwrap_or(0);
    let final_iterations = args.number::<u32>("--iterations")?.unwrap_or(d.final_iterations);
    if final_iterations == 0 {
        return Err("--iterations must be at least 1".into());
    }
    let (shape_weight, data_weight, landmark_weight) = (
        args.number::<f64>("--shape-weight")?.unwrap_or(d.shape_weight),
        args.number::<f64>("--data-weight")?.unwrap_or(d.data_weight),
        args.number::<f64>("--landmark-weight")?.unwrap_or(d.landmark_weight),
    );
    let (initial_sigma, final_sigma) =
        (args.number::<f64>("--initial-sigma")?, args.number::<f64>("--final-sigma")?);
    let anneal_rate = args.number::<f64>("--anneal-rate")?.unwrap_or(d.anneal_rate);
    let tolerance = args.number::<f64>("--tolerance")?.unwrap_or(d.tolerance);
    let refine_iterations = args.number::<u32>("--refine")?.unwrap_or(d.refine_iterations);
    let as_points = args.has("--as-points");

    let template_read = load(pt)?;
    let file_vertices = template_read.vertex_count();
    // Index files number TEMPLATE as read; --weld-template renumbers, so they go through the
    // weld's remap.
    let welded = match args.has("--weld-template") {
        true => Some(template_read.weld(0.0).map_err(|e| format!("{pt}: {e}"))?),
        false => None,
    };
    let template = welded.as_ref().map_or(&template_read, |(m, _)| m);
    let renumber = |i: u32| welded.as_ref().map_or(i, |(_, r)| r.remap[i as usize]);
    let landmarks: Vec<Landmark> = match args.value("--landmarks") {
        Some(path) => read_landmarks(path, file_vertices)?
            .into_iter()
            .map(|(_, l)| Landmark { vertex: renumber(l.vertex), ..l })
            .collect(),
        None => Vec::new(),
    };
    let vertex_list = |option: &str| -> Result<Vec<u32>, String> {
        let Some(path) = args.value(option) else { return Ok(Vec::new()) };
        let mut list: Vec<u32> = read_index_file(path, None, file_vertices)?
            .into_iter()
            .flat_map(|(_, v)| v)
            .map(renumber)
            .collect();
        list.sort_unstable();
        list.dedup();
        Ok(list)
    };
    let (excluded, fixed) = (vertex_list("--exclude")?, vertex_list("--fix")?);

    let data_mesh = load(pd)?;
    let (data, data_diagonal) = if as_points {
        let data = match data_mesh.normals() {
            Some(normals) => FitData::from_points_with_normals(data_mesh.positions(), normals),
            None => FitData::from_points(data_mesh.positions()),
        }
        .map_err(|e| format!("{pd}: {e}"))?;
        (data, data_mesh.bbox_diagonal())
    } else {
        let mut used = vec![false; data_mesh.vertex_count()];
        data_mesh.triangles().iter().flatten().for_each(|&v| used[v as usize] = true);
        let referenced = data_mesh.positions().iter().zip(&used).filter(|(_, u)| **u).map(|(p, _)| *p);
        (FitData::from_mesh(&data_mesh), points_diagonal(referenced))
    };
    let options = FitOptions {
        matching: if args.has("--closest-point") { Matching::ClosestPoint } else { Matching::Rpm },
        solver: if args.has("--gradient-descent") { Solver::GradientDescent } else { Solver::Linear },
        prealign: if args.has("--no-prealign") { PreAlign::None } else { PreAlign::Similarity },
        similarity_steps: !args.has("--no-similarity-steps"),
        vertex_slack: !args.has("--no-vertex-slack"),
        shape_weight,
        data_weight,
        landmark_weight,
        landmarks,
        excluded,
        fixed,
        initial_sigma,
        final_sigma,
        anneal_rate,
        final_iterations,
        tolerance,
        refine_iterations,
        metro: if args.has("--no-metro") { None } else { d.metro.clone() },
        ..d
    };
    let bar = Bar::with_lines("fit");
    let progress = |f: f32| bar.report(f);
    let (fitted, report): (Mesh, FitReport) = layermesh::parallel::with_threads(threads, || {
        layermesh::fit::fit(template, &data, &options, Some(&progress))
    })
    .and_then(|r| r)
    .map_err(|e| e.to_string())?;
    let output = match &welded {
        Some((_, w)) => unweld(&template_read, &fitted, &w.remap).map_err(|e| e.to_string())?,
        None => fitted,
    };
    mesh::io::save(&output, Path::new(out)).map_err(|e| e.to_string())?;

    let r = &report;
    // An empty f64 sum is -0.0: no landmarks print as 0.
    let landmark_energy = r.landmark_energy + 0.0;
    let welded_vertices = welded.as_ref().map_or(0, |(_, w)| w.merged_vertices);
    let matching = match options.matching {
        Matching::Rpm => "rpm",
        Matching::ClosestPoint => "closest_point",
    };
    let solver = match options.solver {
        Solver::Linear => "linear",
        Solver::GradientDescent => "gradient_descent",
    };
    if args.has("--json") {
        let v = json!({
            "template": pt, "data": pd, "output": out,
            "template_vertices": file_vertices,
            "template_triangles": template_read.triangle_count(),
            "welded_vertices": welded_vertices,
            "fitted_vertices": template.vertex_count(),
            "output_vertices": output.vertex_count(),
            "output_triangles": output.triangle_count(),
            "data_points": data.len(),
            "data_as": if as_points { "points" } else { "mesh" },
            "data_diagonal": data_diagonal,
            "matching": matching,
            "solver": solver,
            "landmarks": options.landmarks.len(),
            "excluded_vertices": options.excluded.len(),
            "fixed_vertices": options.fixed.len(),
            "iterations": r.iterations,
            "levels": r.levels,
            "converged": r.converged,
            "last_move": r.last_move,
            "last_move_relative": r.last_move / data_diagonal,
            "tolerance": options.tolerance,
            "initial_sigma": r.initial_sigma,
            "final_sigma": r.final_sigma,
        });
        // Two literals: one would exceed serde_json's macro recursion limit.
        let result = json!({
            "data_energy": r.data_energy,
            "shape_energy": r.shape_energy,
            "landmark_energy": landmark_energy,
            "landmark_rms": r.landmark_rms,
            "matched_vertices": r.matched_vertices,
            "points_used": r.points_used,
            "pairs": r.pairs,
            "drift_rms": r.drift.rms,
            "drift": {
                "rms": r.drift.rms, "alpha_rms": r.drift.alpha_rms, "beta_rms": r.drift.beta_rms,
                "h_rms": r.drift.h_rms, "median": r.drift.median, "max": r.drift.max,
            },
            "prealign": similarity_json(&r.prealign),
            "similarity": similarity_json(&r.similarity),
            "fallback_corners": r.fallback_corners,
            "degenerate_frames": r.degenerate_frames,
            "cg_iterations": r.cg_iterations,
            "refine": {
                "iterations": r.refine.iterations, "points_used": r.refine.points_used,
                "plane_rms_before": r.refine.plane_rms_before, "plane_rms_after": r.refine.plane_rms_after,
            },
            "metro": r.metro.as_ref().map(|m| metro_json(out, pd, m, r.seconds_metro)),
            "seconds": r.seconds,
            "seconds_by_phase": {
                "matching": r.seconds_matching, "solving": r.seconds_solving, "metro": r.seconds_metro,
                "total": r.seconds,
            },
        });
        let (Value::Object(mut v), Value::Object(result)) = (v, result) else { unreachable!() };
        v.extend(result);
        println!("{}", Value::Object(v));
    } else {
        println!("fit {pt} to {pd} -> {out}  ({:.3} s)", r.seconds);
        let outcome = if r.converged { "converged" } else { "NOT converged" };
        println!(
            "  result      {outcome} after {} iterations in {} levels (last move {:.3e}, {:.2e} of the diagonal)",
            r.iterations,
            r.levels,
            r.last_move,
            r.last_move / data_diagonal
        );
        let weld_note = match welded_vertices {
            0 => String::new(),
            w => format!(", {w} coincident vertices welded for the fit"),
        };
        println!(
            "  template    {} vertices, {} triangles{weld_note}",
            file_vertices,
            template_read.triangle_count()
        );
        let kind = match (as_points, data_mesh.normals().is_some()) {
            (false, _) => "mesh surface",
            (true, true) => "points with normals",
            (true, false) => "points",
        };
        println!("  data        {} points ({kind}), {} used at the last level", data.len(), r.points_used);
        println!(
            "  matching    {}, {} solve; sigma {:.4e} -> {:.4e}",
            if options.matching == Matching::Rpm { "robust point matching" } else { "closest point" },
            if options.solver == Solver::Linear { "linear" } else { "gradient-descent" },
            r.initial_sigma,
            r.final_sigma
        );
        let marks = match options.landmarks.len() {
            0 => "no landmarks".to_string(),
            k => format!("{k} landmarks (rms {:.4e})", r.landmark_rms),
        };
        println!(
            "  vertices    {} of {} matched; {marks}, {} excluded, {} fixed",
            r.matched_vertices,
            template.vertex_count(),
            options.excluded.len(),
            options.fixed.len()
        );
        let t = r.similarity.translation;
        println!(
            "  similarity  scale {:.6}, rotation {:.3} degrees, translation ({:.6e}, {:.6e}, {:.6e})",
            r.similarity.scale,
            r.similarity.angle_degrees(),
            t.x,
            t.y,
            t.z
        );
        println!(
            "  energy      data {:.6e}, shape {:.6e}, landmarks {:.6e}",
            r.data_energy, r.shape_energy, landmark_energy
        );
        println!(
            "  drift       rms {:.4e} (alpha {:.4e}, beta {:.4e}, h {:.4e}), median {:.4e}, max {:.4e}",
            r.drift.rms, r.drift.alpha_rms, r.drift.beta_rms, r.drift.h_rms, r.drift.median, r.drift.max
        );
        if let Some(m) = &r.metro {
            println!("  metro       {out} -> {pd}  (diagonal {:.6})", m.diagonal);
            print_metro_lines(m, "  ");
        }
        println!("  saved       {out}");
    }
    if r.converged {
        return Ok(ExitCode::SUCCESS);
    }
    eprintln!(
        "layermesh fit: warning: the fit did not converge: the last of {} iterations moved the vertices by {:.3e} (RMS), more than the tolerance {:.3e} ({:e} x the data's diagonal); {out} holds the last iterate (raise --iterations or --tolerance)",
        r.iterations,
        r.last_move,
        options.tolerance * data_diagonal,
        options.tolerance
    );
    Ok(ExitCode::from(EXIT_UNCONVERGED))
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

/// The skinned control mesh for `animate`: the model's mesh (or `--control`, or the param's
/// control mesh) welded, with weights from the model by vertex index when the counts agree,
/// else from the nearest model vertex; `rest` is the model position each control vertex
/// corresponds to (for refitting the skeleton into a reshaped control mesh).
struct AnimateControl {
    mesh: Mesh,
    weights: layermesh::skin::SkinWeights,
    weights_from: &'static str,
    rest: Vec<Vec3>,
}

fn animate_control(
    model: &layermesh::skin::GltfModel,
    control: Option<Mesh>,
) -> Result<AnimateControl, String> {
    let (model_welded, model_report) = model.mesh.weld(0.0).map_err(|e| e.to_string())?;
    let welded_weights = model.weights.select(&model_report.first_members());
    let given = control.is_some();
    let raw = control.unwrap_or_else(|| model.mesh.clone());
    let (welded, report) = raw.weld(0.0).map_err(|e| e.to_string())?;
    // Welding keeps one copy's uvs across seams: without the model's texture they mean nothing.
    let mesh =
        Mesh::new(welded.positions().to_vec(), welded.triangles().to_vec()).map_err(|e| e.to_string())?;
    if mesh.vertex_count() == model_welded.vertex_count() {
        let rest = model_welded.positions().to_vec();
        return Ok(AnimateControl { mesh, weights: welded_weights, weights_from: "model", rest });
    }
    if given && raw.vertex_count() == model.mesh.vertex_count() {
        let first = report.first_members();
        let rest = first.iter().map(|&v| model.mesh.positions()[v as usize]).collect();
        return Ok(AnimateControl {
            mesh,
            weights: model.weights.select(&first),
            weights_from: "model",
            rest,
        });
    }
    // Another topology: each vertex takes the weights of the nearest model vertex.
    let nearest = layermesh::spatial::nearest_indices(model_welded.positions(), mesh.positions());
    let rest = nearest.iter().map(|&v| model_welded.positions()[v as usize]).collect();
    Ok(AnimateControl {
        mesh,
        weights: welded_weights.select(&nearest),
        weights_from: "nearest model vertex",
        rest,
    })
}

/// A joint map file: one 'SOURCE TARGET' pair of joint names per line.
fn read_joint_map(path: &str) -> Result<Vec<(String, String)>, String> {
    let lines = read_fields_file(path, |bad, fields| match fields {
        [s, t] => Ok((s.to_string(), t.to_string())),
        _ => Err(bad(format!("expected 'SOURCE TARGET' joint names, found {} fields", fields.len()))),
    })?;
    Ok(lines.into_iter().map(|(_, p)| p).collect())
}

fn median_ms(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() { 0.0 } else { 1000.0 * v[v.len() / 2] }
}

fn animate_cmd(args: &Args) -> Result<(), String> {
    use layermesh::skin::{
        Clip, Detail, LayeredExport, LayeredModel, MapLayer, RetargetOptions, Skinning, read_bvh,
        read_gltf_model, retarget,
    };
    args.only(&[
        "--json",
        "-o",
        "--model",
        "--motion",
        "--clip",
        "--control",
        "--detail",
        "--param",
        "--displacement",
        "--level",
        "--map",
        "--scale",
        "--frames",
        "--step",
        "--dqs",
        "--auto-weights",
        "--no-detail-mesh",
        "--threads",
    ])?;
    if !args.positional.is_empty() {
        return Err(format!("animate takes options only, found '{}'", args.positional[0]));
    }
    let model_path = args.value("--model").ok_or("animate needs --model MODEL.glb")?;
    let motion_path = args.value("--motion").ok_or("animate needs --motion CLIP.bvh|CLIP.glb")?;
    let out = args.value("-o").ok_or("animate needs -o OUT.glb")?;
    if !out.to_ascii_lowercase().ends_with(".glb") {
        return Err(format!("-o {out}: animate writes binary glTF; use a .glb name"));
    }
    check_output_dir("-o", out)?;
    let threads = args.number::<usize>("--threads")?.unwrap_or(0);
    let step = args.number::<usize>("--step")?.unwrap_or(1);
    if step == 0 {
        return Err("--step must be at least 1".into());
    }
    let clip_index = args.number::<usize>("--clip")?.unwrap_or(0);
    let scale = args.number::<f64>("--scale")?;
    let skinning = if args.has("--dqs") { Skinning::DualQuaternion } else { Skinning::LinearBlend };
    if args.has("--detail") != args.has("--param") {
        return Err("--detail DETAIL and --param P.lmp go together (the exact detail layer)".into());
    }
    if args.has("--param") && args.has("--displacement") {
        return Err(
            "give either --detail/--param (exact) or --displacement/--level (the map), not both".into()
        );
    }
    let start = Instant::now();

    let read = |path: &str| layermesh::files::read(Path::new(path)).map_err(|e| e.to_string());
    let base = |path: &str| Path::new(path).parent().map(Path::to_path_buf);
    let model = read_gltf_model(&read(model_path)?, model_path, base(model_path).as_deref())
        .map_err(|e| e.to_string())?;

    // The control mesh, its weights, and the detail layer.
    let param = args.value("--param").map(|p| Param::load(p).map_err(|e| e.to_string())).transpose()?;
    let displacement = args.value("--displacement");
    let control_input = match (&param, args.value("--control")) {
        (Some(p), None) => Some(p.control().clone()),
        (Some(_), Some(_)) => {
            return Err("--control is not needed with --param: its control mesh is in the .lmp".into());
        }
        (None, Some(c)) => Some(load(c)?),
        (None, None) => None,
    };
    let reshaped = control_input.is_some();
    let mut control = animate_control(&model, control_input)?;
    // A reshaped control mesh (e.g. the model fitted to a scan) carries its skeleton along.
    let (skeleton, refit_rms) = if reshaped {
        let (s, rms) = layermesh::skin::refit_skeleton(
            &model.skeleton,
            &control.weights,
            &control.rest,
            control.mesh.positions(),
        )
        .map_err(|e| e.to_string())?;
        (s, Some(rms))
    } else {
        (model.skeleton.clone(), None)
    };
    if args.has("--auto-weights") {
        let (w, _) = layermesh::skin::bone_heat(&control.mesh, &skeleton, &Default::default())
            .map_err(|e| e.to_string())?;
        control.weights = w;
        control.weights_from = "bone heat";
    }
    let mut detail_kind = Value::Null;
    let mut map_data = None;
    let detail = if let Some(p) = &param {
        let detail_path = args.value("--detail").unwrap_or_default();
        let mut detail_mesh = load(detail_path)?;
        if detail_mesh.vertex_count() != p.points().len() {
            // A .lmp made with --weld maps the welded vertices.
            let (welded, _) = detail_mesh.weld(0.0).map_err(|e| e.to_string())?;
            if welded.vertex_count() == p.points().len() {
                detail_mesh = welded;
            }
        }
        if detail_mesh.vertex_count() != p.points().len() {
            return Err(format!(
                "{detail_path} has {} vertices, the parameterisation {} points: give the mesh it was built from",
                detail_mesh.vertex_count(),
                p.points().len()
            ));
        }
        if p.control().vertex_count() != control.mesh.vertex_count() {
            return Err(
                "the parameterisation's control mesh is not welded (build it over a welded control mesh)"
                    .into(),
            );
        }
        detail_kind = json!("param");
        Some(Detail::from_param(p, detail_mesh.triangles().to_vec()).map_err(|e| e.to_string())?)
    } else if let Some(d) = displacement {
        let level = args.number::<u32>("--level")?.ok_or("--displacement needs --level K")?;
        let read = read_displacement(Path::new(d)).map_err(|e| e.to_string())?;
        let atlas = Atlas::from_corner_uvs(&control.mesh, read.uvs).map_err(|e| format!("{d}: {e}"))?;
        let img = read.image;
        let detail = Detail::from_image(&control.mesh, &atlas, &img.values, img.width, img.height, level)
            .map_err(|e| e.to_string())?;
        detail_kind = json!({"displacement": d, "level": level});
        // A PNG's own step, so that the export holds the same codes.
        let step = read.quantisation.map_or(0.0, |q| q.scale);
        map_data = Some((atlas, img, step));
        Some(detail)
    } else {
        None
    };
    let mut layered =
        LayeredModel::new(skeleton.clone(), control.mesh.clone(), control.weights.clone(), skinning)
            .map_err(|e| e.to_string())?;
    if let Some(d) = detail {
        layered = layered.with_detail(d).map_err(|e| e.to_string())?;
    }

    // The motion, retargeted when its skeleton is not the model's.
    let (source, clips) = if motion_path.to_ascii_lowercase().ends_with(".bvh") {
        let (s, c, _) = read_bvh(&read(motion_path)?, motion_path).map_err(|e| e.to_string())?;
        (s, vec![c])
    } else {
        let m = read_gltf_model(&read(motion_path)?, motion_path, base(motion_path).as_deref())
            .map_err(|e| e.to_string())?;
        (m.skeleton, m.clips)
    };
    let clip: &Clip = clips.get(clip_index).ok_or_else(|| {
        format!("{motion_path}: --clip {clip_index}, but the file has {} clips", clips.len())
    })?;
    let (first, last) = match args.value("--frames") {
        Some(r) => {
            let (a, b) = r.split_once(':').ok_or_else(|| format!("--frames '{r}': expected FIRST:END"))?;
            let a: usize =
                if a.is_empty() { 0 } else { a.parse().map_err(|_| format!("--frames '{r}': bad FIRST"))? };
            let b: usize = if b.is_empty() {
                clip.frames.len()
            } else {
                b.parse().map_err(|_| format!("--frames '{r}': bad END"))?
            };
            if a >= b || b > clip.frames.len() {
                return Err(format!("--frames {a}:{b} is not inside the clip's 0:{}", clip.frames.len()));
            }
            (a, b)
        }
        None => (0, clip.frames.len()),
    };
    let clip = clip.subclip(first, last, step);
    let same_skeleton = source == skeleton;
    let map = args.value("--map").map(read_joint_map).transpose()?;
    let (clip, retarget_json) = if same_skeleton && map.is_none() {
        (clip, Value::Null)
    } else {
        let options = RetargetOptions { map, scale, ..Default::default() };
        let (c, r) = retarget(&source, &clip, &skeleton, &options).map_err(|e| e.to_string())?;
        let j = json!({
            "method": r.method, "pairs": r.pairs.len(), "scale": r.scale,
            "frame_rotation_degrees": r.frame_rotation_degrees, "sides": r.sides,
            "unmapped_target_joints": r.unmapped_target_joints,
            "map": r.pairs.iter().map(|(s, t)| json!([s, t])).collect::<Vec<_>>(),
        });
        (c, j)
    };

    // Per-frame cost, measured on up to 60 frames spread over the clip.
    let samples: Vec<usize> = (0..60.min(clip.frames.len()))
        .map(|k| k * clip.frames.len() / 60.min(clip.frames.len()).max(1))
        .collect();
    let (mut skin_times, mut frame_times) = (Vec::new(), Vec::new());
    layermesh::parallel::with_threads(threads, || -> Result<(), String> {
        for &f in &samples {
            let t0 = Instant::now();
            let posed = layered.pose_control(&clip.frames[f]).map_err(|e| e.to_string())?;
            skin_times.push(t0.elapsed().as_secs_f64());
            if let Some(d) = &layered.detail {
                d.positions(&posed).map_err(|e| e.to_string())?;
                frame_times.push(t0.elapsed().as_secs_f64());
            }
        }
        Ok(())
    })
    .map_err(|e| e.to_string())??;

    let map_layer = map_data.as_ref().map(|(atlas, img, step)| MapLayer {
        atlas,
        values: &img.values,
        width: img.width,
        height: img.height,
        step: *step,
    });
    let with_detail = layered.detail.is_some() && !args.has("--no-detail-mesh");
    let bytes = layered
        .to_glb(&LayeredExport { clip: Some(&clip), map: map_layer, detail: with_detail })
        .map_err(|e| e.to_string())?;
    layermesh::files::write_atomic(Path::new(out), &bytes).map_err(|e| e.to_string())?;
    let seconds = start.elapsed().as_secs_f64();
    let r = &model.repairs;
    if args.has("--json") {
        let v = json!({
            "model": model_path, "motion": motion_path, "output": out, "bytes": bytes.len(),
            "joints": model.skeleton.len(), "frames": clip.frames.len(), "frame_time": clip.frame_time,
            "duration": clip.duration(),
            "skinning": if skinning == Skinning::DualQuaternion { "dual_quaternion" } else { "linear_blend" },
            "control_vertices": control.mesh.vertex_count(), "control_triangles": control.mesh.triangle_count(),
            "weights_from": control.weights_from,
            "skeleton_refit_rms": refit_rms,
            "detail": detail_kind,
            "detail_vertices": layered.detail.as_ref().map(|d| d.vertex_count()),
            "detail_triangles": layered.detail.as_ref().map(|d| d.triangles().len()),
            "retarget": retarget_json,
            "repairs": {"renormalized": r.renormalized, "min_sum": r.min_sum, "max_sum": r.max_sum,
                        "truncated": r.truncated, "merged_duplicates": r.merged_duplicates},
            "notes": model.notes,
            "skin_ms_median": median_ms(skin_times),
            "frame_ms_median": if frame_times.is_empty() { Value::Null } else { json!(median_ms(frame_times)) },
            "seconds": seconds,
        });
        println!("{v}");
    } else {
        println!(
            "animate {model_path} with {motion_path} -> {out}: {} joints, {} frames at {:.1} fps, control {} vertices (weights: {}){}",
            model.skeleton.len(),
            clip.frames.len(),
            1.0 / clip.frame_time,
            control.mesh.vertex_count(),
            control.weights_from,
            layered
                .detail
                .as_ref()
                .map(|d| format!(", detail {} vertices", d.vertex_count()))
                .unwrap_or_default()
        );
        for n in &model.notes {
            println!("  note: {n}");
        }
        if let Some(p) = retarget_json.get("pairs") {
            println!(
                "  retargeted ({}): {p} joints mapped, scale {:.4}",
                retarget_json["method"], retarget_json["scale"]
            );
        }
        println!("  per frame: skinning {:.3} ms (median)", median_ms(skin_times.clone()));
        if !frame_times.is_empty() {
            println!(
                "  per frame: skinning + detail rebuild {:.3} ms (median)",
                median_ms(frame_times.clone())
            );
        }
    }
    Ok(())
}

/// Progress bars for the pipeline: one per stage, in the order the stages run.
struct StageBars {
    current: Mutex<Option<(&'static str, Bar)>>,
}

impl StageBars {
    fn new() -> StageBars {
        StageBars { current: Mutex::new(None) }
    }
    fn report(&self, stage: &'static str, fraction: f32) {
        let mut current = self.current.lock().unwrap_or_else(|e| e.into_inner());
        if current.as_ref().is_none_or(|(s, _)| *s != stage) {
            *current = Some((stage, Bar::with_lines(stage)));
        }
        if let Some((_, bar)) = current.as_ref() {
            let _ = bar.report(fraction);
        }
    }
}

fn pipeline_options(args: &Args, mut o: PipelineOptions) -> Result<PipelineOptions, String> {
    o.faces = args.number::<usize>("--faces")?.unwrap_or(o.faces);
    o.map_size = args.number::<u32>("--map")?.unwrap_or(o.map_size);
    o.map_step = args.number::<f64>("--map-step")?.unwrap_or(o.map_step);
    o.level = args.number::<u32>("--level")?.unwrap_or(o.level);
    o.metro_samples = args.number::<u64>("--metro-samples")?.unwrap_or(o.metro_samples);
    o.fold_samples = args.number::<u64>("--fold-samples")?.unwrap_or(o.fold_samples);
    o.chain_joints = args.number::<usize>("--joints")?.unwrap_or(o.chain_joints);
    o.picture_size = args.number::<u32>("--picture-size")?.unwrap_or(o.picture_size);
    o.fold_guard = args.number::<f64>("--fold-guard")?.or(o.fold_guard);
    if let Some(up) = args.value("--up") {
        o.up = match up {
            "x" => [1.0, 0.0, 0.0],
            "y" => [0.0, 1.0, 0.0],
            "z" => [0.0, 0.0, 1.0],
            other => return Err(format!("--up {other}: expected x, y or z")),
        };
    }
    Ok(o)
}

/// The report's main figures, a line each.
fn print_pipeline(report: &PipelineReport, indent: &str) {
    println!("{indent}{} ({}), {:.2} s", report.scan, report.path, report.seconds);
    for s in &report.stages {
        let figures: Vec<String> = s
            .figures
            .iter()
            .filter(|(_, v)| v.is_number() || v.is_boolean())
            .take(6)
            .map(|(k, v)| match v.as_f64() {
                Some(x) if v.is_f64() => format!("{k} {x:.4e}"),
                _ => format!("{k} {v}"),
            })
            .collect();
        println!("{indent}  {:<13} {:>7.2} s  {}", s.name, s.seconds, figures.join(", "));
        for w in &s.warnings {
            println!("{indent}  {:<13}   warning: {w}", "");
        }
    }
    if let Some(why) = &report.displacement_skipped {
        println!("{indent}  no displacement layer: {why}");
    }
    for l in &report.levels {
        let (f, b, d) = (&l.metro.forward, &l.metro.backward, l.metro.diagonal);
        println!(
            "{indent}  level {}  {:>8} triangles  mean {:.3e}  rms {:.3e}  max {:.3e} (scan -> model, of the diagonal); back: mean {:.3e}  max {:.3e}",
            l.level,
            l.triangles,
            f.mean / d,
            f.rms / d,
            f.max / d,
            b.mean / d,
            b.max / d
        );
    }
    let s = &report.sizes;
    let scan = s.scan_file.unwrap_or(s.scan_binary_ply);
    println!(
        "{indent}  sizes         scan {:.1} KB -> layered.glb {:.1} KB ({:.1}x smaller; control.obj {:.1} KB, map {:.1} KB); model.glb {:.1} KB",
        scan as f64 / 1e3,
        s.layered_glb as f64 / 1e3,
        scan as f64 / s.layered_glb.max(1) as f64,
        s.control_obj as f64 / 1e3,
        s.displacement_png as f64 / 1e3,
        s.model_glb as f64 / 1e3
    );
    println!("{indent}  results       {} (report.md, model.glb, pictures/)", report.out_dir.display());
}

fn report_json(report: &PipelineReport) -> Value {
    let mut v = report.to_json();
    if let Value::Object(m) = &mut v {
        m.insert("out_dir".into(), json!(report.out_dir.display().to_string()));
    }
    v
}

/// The options `pipeline` and `batch` share: what [`pipeline_options`] and
/// [`load_template_motion`] read, `--threads` and `--json`.
const PIPELINE_FLAGS: &[&str] = &[
    "--template",
    "--motion",
    "--faces",
    "--map",
    "--map-step",
    "--level",
    "--metro-samples",
    "--fold-samples",
    "--fold-guard",
    "--joints",
    "--picture-size",
    "--up",
    "--threads",
    "--json",
];

/// `--template` and `--motion`, loaded.
fn load_template_motion(args: &Args) -> PipelineResult<(Option<Template>, Option<Motion>)> {
    let template = args.value("--template").map(|t| load_template(Path::new(t))).transpose()?;
    let motion = args.value("--motion").map(|m| load_motion(Path::new(m))).transpose()?;
    Ok((template, motion))
}

/// The pipeline on a loaded scan (`scan_path` names it in the report) into `out`.
fn run_loaded(
    scan_path: &str,
    (scan, bytes): (Mesh, u64),
    extras: &(Option<Template>, Option<Motion>),
    options: &PipelineOptions,
    out: &Path,
    progress: Option<&dyn StageProgress>,
) -> PipelineResult<PipelineReport> {
    let inputs = Inputs {
        scan: &scan,
        scan_name: scan_path,
        scan_bytes: Some(bytes),
        template: extras.0.as_ref(),
        motion: extras.1.as_ref(),
    };
    run(&inputs, options, out, progress)
}

fn pipeline_cmd(args: &Args) -> Result<(), String> {
    args.only(&[PIPELINE_FLAGS, HULL_FLAGS, &["-o", "--scan", "--views", "--displacement"]].concat())?;
    if !args.positional.is_empty() {
        return Err(format!("pipeline takes options only, found '{}'", args.positional[0]));
    }
    let views = args.value("--views");
    match (args.value("--scan"), views) {
        (Some(_), Some(_)) => {
            return Err("pipeline takes --scan SCAN or --views RIG.json, not both".into());
        }
        (None, None) => return Err("pipeline needs --scan SCAN or --views RIG.json".into()),
        (None, Some(_)) if !args.has("--template") => {
            return Err("pipeline --views needs --template MODEL.glb: hull data is fitted by a generic \
                        model with a skeleton (paper section 4)"
                .into());
        }
        (Some(_), None) => {
            if let Some(f) = [HULL_FLAGS, &["--displacement"]].concat().iter().find(|f| args.has(f)) {
                return Err(format!("{f} applies to pipeline --views only"));
            }
        }
        _ => {}
    }
    let out = args.value("-o").ok_or("pipeline needs -o OUTDIR")?;
    let options = pipeline_options(args, PipelineOptions::default())?;
    let threads = args.number::<usize>("--threads")?.unwrap_or(0);
    let hull = match views {
        Some(_) => Some(hull_options(args)?),
        None => None,
    };
    let bars = StageBars::new();
    let progress = |stage: &'static str, f: f32| bars.report(stage, f);
    let report = layermesh::parallel::with_threads(threads, || match (views, &hull) {
        (Some(rig), Some((hull, threshold))) => {
            let (cameras, silhouettes) = load_views(Path::new(rig), *threshold)?;
            let (template, motion) = load_template_motion(args)?;
            let template = template.ok_or_else(|| PipelineError {
                stage: "load",
                error: layermesh::Error::InvalidArgument("--views needs --template".into()),
            })?;
            let views = Views {
                cameras: &cameras,
                silhouettes: &silhouettes,
                name: rig,
                hull,
                displacement: args.has("--displacement"),
            };
            run_views(&views, &template, motion.as_ref(), &options, Path::new(out), Some(&progress))
        }
        _ => {
            let scan_path = args.value("--scan").unwrap_or_default();
            let scan = load_scan(Path::new(scan_path))?;
            let extras = load_template_motion(args)?;
            run_loaded(scan_path, scan, &extras, &options, Path::new(out), Some(&progress))
        }
    })
    .map_err(|e| e.to_string())?
    .map_err(|e| format!("{e}; nothing was written to {out}"))?;
    if args.has("--json") {
        println!("{}", report_json(&report));
    } else {
        print_pipeline(&report, "");
    }
    Ok(())
}

/// The scan files of a batch directory (mesh extensions, not hidden, not recursive) in name
/// order.
fn batch_scans(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let entries =
        std::fs::read_dir(dir).map_err(|e| format!("{}: cannot read directory: {e}", dir.display()))?;
    let mut scans = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| format!("{}: cannot read directory: {e}", dir.display()))?.path();
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
        if !name.starts_with('.') && ["obj", "ply", "gltf", "glb"].contains(&ext.as_str()) && path.is_file() {
            scans.push(path);
        }
    }
    scans.sort();
    Ok(scans)
}

/// Each scan's output directory name, in order: its file stem, or stem-2, stem-3, ... when an
/// earlier scan has it (horse.obj and horse.ply go to horse and horse-2).
fn batch_names(scans: &[PathBuf]) -> Vec<String> {
    let mut taken = HashSet::new();
    scans
        .iter()
        .map(|p| {
            let stem = p.file_stem().map_or("scan".into(), |s| s.to_string_lossy().into_owned());
            let mut name = stem.clone();
            let mut k = 2;
            while !taken.insert(name.clone()) {
                name = format!("{stem}-{k}");
                k += 1;
            }
            name
        })
        .collect()
}

/// What a panic carried, for a failed scan's error message.
fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    match (panic.downcast_ref::<&str>(), panic.downcast_ref::<String>()) {
        (Some(s), _) => s.to_string(),
        (_, Some(s)) => s.clone(),
        _ => "unknown panic".into(),
    }
}

/// How one scan of a batch ended.
struct BatchRecord {
    scan: String,
    out_dir: String,
    seconds: f64,
    /// The stage that failed (None outside a stage) and the message; None when it succeeded.
    failure: Option<(Option<&'static str>, String)>,
}

impl BatchRecord {
    /// The scan's entry in batch.json.
    fn json(&self) -> Value {
        let (stage, error) = match &self.failure {
            Some((stage, error)) => (*stage, Some(error)),
            None => (None, None),
        };
        let status = if self.failure.is_none() { "ok" } else { "failed" };
        json!({
            "scan": self.scan, "status": status, "stage": stage, "error": error,
            "seconds": self.seconds, "out_dir": self.out_dir,
        })
    }

    /// "SCAN: ok in 1.23 s -> OUT/a" or "SCAN: failed after 0.01 s: stage 'load': ...".
    fn line(&self) -> String {
        match &self.failure {
            None => format!("{}: ok in {:.2} s -> {}", self.scan, self.seconds, self.out_dir),
            Some((_, error)) => format!("{}: failed after {:.2} s: {error}", self.scan, self.seconds),
        }
    }
}

/// `batch DIR -o OUT`: the pipeline on every scan in DIR, `--jobs` at a time; OUT/batch.json.
fn batch_cmd(args: &Args) -> Result<(), String> {
    args.only(&[PIPELINE_FLAGS, &["-o", "--jobs"]].concat())?;
    let [dir] = args.positional.as_slice() else {
        return Err("batch takes one directory of scans: layermesh batch DIR -o OUTDIR".into());
    };
    let out = args.value("-o").ok_or("batch needs -o OUTDIR")?;
    let options = pipeline_options(args, PipelineOptions::default())?;
    options.check().map_err(|e| e.to_string())?;
    let threads = args.number::<usize>("--threads")?.unwrap_or(0);
    let jobs = args.number::<usize>("--jobs")?.unwrap_or(1);
    if jobs == 0 {
        return Err("--jobs must be at least 1".into());
    }
    let scans = batch_scans(Path::new(dir))?;
    if scans.is_empty() {
        return Err(format!("{dir}: no scan files (.obj, .ply, .gltf, .glb) in it"));
    }
    let names = batch_names(&scans);
    let extras = layermesh::parallel::with_threads(threads, || load_template_motion(args))
        .map_err(|e| e.to_string())?
        .map_err(|e| e.to_string())?;
    std::fs::create_dir_all(out).map_err(|e| format!("{out}: cannot create directory: {e}"))?;

    eprintln!("batch: {} scans in {dir}, {jobs} at a time", scans.len());
    let start = Instant::now();
    let run_one = |i: usize| {
        let scan = scans[i].display().to_string();
        let scan_out = Path::new(out).join(&names[i]);
        let t0 = Instant::now();
        // Every scan's jobs share the pool of `threads` workers (one pool per count).
        let result = std::panic::catch_unwind(AssertUnwindSafe(|| {
            layermesh::parallel::with_threads(threads, || {
                let loaded = load_scan(&scans[i])?;
                run_loaded(&scan, loaded, &extras, &options, &scan_out, None)
            })
        }));
        let failure = match result {
            Ok(Ok(Ok(_))) => None,
            Ok(Ok(Err(e))) => Some((Some(e.stage), e.to_string())),
            Ok(Err(e)) => Some((None, e.to_string())),
            Err(panic) => Some((None, format!("internal error: {}", panic_message(&*panic)))),
        };
        let seconds = t0.elapsed().as_secs_f64();
        BatchRecord { scan, out_dir: scan_out.display().to_string(), seconds, failure }
    };
    let next = AtomicUsize::new(0);
    let finished = AtomicUsize::new(0);
    let records: Vec<Mutex<Option<BatchRecord>>> = scans.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..jobs.min(scans.len()) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= scans.len() {
                        break;
                    }
                    let record = run_one(i);
                    let done = finished.fetch_add(1, Ordering::Relaxed) + 1;
                    eprintln!("batch: [{done}/{}] {}", scans.len(), record.line());
                    *records[i].lock().unwrap_or_else(|e| e.into_inner()) = Some(record);
                }
            });
        }
    });
    let records: Vec<BatchRecord> = records
        .into_iter()
        .map(|r| r.into_inner().unwrap_or_else(|e| e.into_inner()).expect("every scan ran"))
        .collect();

    let failed = records.iter().filter(|r| r.failure.is_some()).count();
    let seconds = start.elapsed().as_secs_f64();
    let summary = json!({
        "generator": format!("layermesh batch {}", env!("CARGO_PKG_VERSION")),
        "dir": dir, "out_dir": out, "jobs": jobs, "threads": threads,
        "scans": records.iter().map(BatchRecord::json).collect::<Vec<_>>(),
        "ok": records.len() - failed, "failed": failed, "seconds": seconds,
    });
    let path = Path::new(out).join("batch.json");
    let staged = Path::new(out).join(".batch.json.partial");
    let text = serde_json::to_string_pretty(&summary).expect("JSON values serialise");
    std::fs::write(&staged, text + "\n")
        .and_then(|()| std::fs::rename(&staged, &path))
        .map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
    if args.has("--json") {
        println!("{summary}");
    } else {
        for r in &records {
            println!("{}", r.line());
        }
        println!(
            "{} scans, {} ok, {failed} failed, in {seconds:.2} s; summary in {}",
            records.len(),
            records.len() - failed,
            path.display()
        );
    }
    if failed > 0 {
        return Err(format!("{failed} of {} scans failed (see {})", records.len(), path.display()));
    }
    Ok(())
}

fn demo_cmd(args: &Args) -> Result<(), String> {
    use layermesh::pipeline::{DemoRunOptions, run_demo};
    args.only(&["--json", "-o", "--quick", "--scan-triangles", "--picture-size", "--threads"])?;
    if !args.positional.is_empty() {
        return Err(format!("demo takes options only, found '{}'", args.positional[0]));
    }
    let out = args.value("-o").unwrap_or("layermesh-demo");
    let mut options = if args.has("--quick") { DemoRunOptions::quick() } else { DemoRunOptions::default() };
    options.scan_triangles = args.number::<usize>("--scan-triangles")?.unwrap_or(options.scan_triangles);
    options.pipeline.picture_size =
        args.number::<u32>("--picture-size")?.unwrap_or(options.pipeline.picture_size);
    let threads = args.number::<usize>("--threads")?.unwrap_or(0);
    let bars = StageBars::new();
    let progress = |stage: &'static str, f: f32| bars.report(stage, f);
    let report =
        layermesh::parallel::with_threads(threads, || run_demo(Path::new(out), &options, Some(&progress)))
            .map_err(|e| e.to_string())?
            .map_err(|e| format!("{e}; nothing was written to {out}"))?;
    if args.has("--json") {
        let v = json!({
            "out_dir": out, "scan_triangles": report.scan_triangles,
            "generate_seconds": report.generate_seconds, "seconds": report.seconds,
            "no_template": report_json(&report.no_template), "template": report_json(&report.template),
            "views": report_json(&report.views),
        });
        println!("{v}");
    } else {
        println!(
            "demo: a procedural character scan of {} triangles (generated in {:.2} s) and a generic model with a skeleton",
            report.scan_triangles, report.generate_seconds
        );
        print_pipeline(&report.no_template, "  ");
        print_pipeline(&report.template, "  ");
        print_pipeline(&report.views, "  ");
        println!(
            "demo finished in {:.1} s; results in {out}/ (scan.ply, generic.glb, no-template/, template/, rig/, views/)",
            report.seconds
        );
    }
    Ok(())
}
