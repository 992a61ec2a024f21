//! The command line: clap's `Cli` and its `Command` enum (each command's arguments are in its
//! own file), the help text, and `completions`.

use clap::{CommandFactory, Parser, Subcommand};
use layermesh::fit::FitOptions;

use crate::animate::AnimateArgs;
use crate::bake::{BakeArgs, RebuildArgs};
use crate::batch::BatchArgs;
use crate::demo::DemoArgs;
use crate::fit::FitArgs;
use crate::hull::HullArgs;
use crate::info::InfoArgs;
use crate::metro::MetroArgs;
use crate::param::ParamArgs;
use crate::pipeline::PipelineArgs;
use crate::simplify::SimplifyArgs;

/// layermesh: captured 3D shape to layered animation models
#[derive(Parser)]
#[command(name = "layermesh", version, arg_required_else_help = true)]
pub(crate) struct Cli {
    #[command(subcommand)]
    pub(crate) command: Command,
}

#[derive(Subcommand)]
pub(crate) enum Command {
    /// Topology report of a mesh
    Info(InfoArgs),
    /// Metro-style surface distance between two meshes, both ways
    Metro(MetroArgs),
    /// Normal-volume parameterisation of a detail mesh over a control mesh, and its checks
    Param(ParamArgs),
    /// Injective edge-collapse simplification: the control mesh
    Simplify(SimplifyArgs),
    /// Displacement map of a detail mesh over a control mesh (.exr or .png)
    Bake(BakeArgs),
    /// A subdivided control mesh displaced by a baked map
    Rebuild(RebuildArgs),
    /// Shape-constrained fit of a template mesh to data
    Fit(FitArgs),
    /// A layered model driven by a motion clip, written as a skinned, animated .glb
    Animate(AnimateArgs),
    /// The whole pipeline on a scan, or from multiple views
    Pipeline(PipelineArgs),
    /// The pipeline on every scan in a directory
    Batch(BatchArgs),
    /// The visual hull of calibrated silhouettes
    Hull(HullArgs),
    /// The pipeline on a procedural character
    Demo(DemoArgs),
    /// Print a shell completion script on stdout
    #[command(
        after_help = "Bash: `layermesh completions bash > ~/.local/share/bash-completion/completions/layermesh`; \
                            zsh: write `_layermesh` into a directory of $fpath; fish: \
                            `layermesh completions fish > ~/.config/fish/completions/layermesh.fish`."
    )]
    Completions {
        /// The shell to complete for
        shell: clap_complete::Shell,
    },
}

/// What every command's help ends with.
const NOTES: &str = "\
Input meshes are .obj, .ply, .gltf or .glb files (glTF: the default scene's triangle primitives, \
skinned meshes in their bind pose); output meshes are .obj or .ply. --json prints one JSON object \
on stdout. Errors go to stderr with exit status 1 (usage errors too); fit exits with status 3 when \
the fit did not converge (its result is written all the same).";

/// A command's help: its synopsis, its description, its arguments, the common notes.
const COMMAND_TEMPLATE: &str = "Usage:\n  {usage}\n\n{before-help}{all-args}{after-help}";

/// The `fit` description; `@NAME@` are `FitOptions::default()` values.
const FIT_HELP: &str = "\
    shape-constrained fit of TEMPLATE (its topology, vertex order and UVs are kept) to DATA \
    (paper eq 1-4): robust point matching with an outlier slack and annealing (--closest-point: \
    nearest points instead; --symmetric: closest points both ways, as the pipeline fits a \
    template to a scan), vertices moved by a linear solve of E = P + S (--gradient-descent: \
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

/// fit's description with `FitOptions::default()`'s values filled in.
fn fit_description() -> String {
    let d = FitOptions::default();
    FIT_HELP
        .replace("@SHAPE_WEIGHT@", &d.shape_weight.to_string())
        .replace("@DATA_WEIGHT@", &d.data_weight.to_string())
        .replace("@LANDMARK_WEIGHT@", &d.landmark_weight.to_string())
        .replace("@ANNEAL_RATE@", &d.anneal_rate.to_string())
        .replace("@ITERATIONS@", &d.final_iterations.to_string())
        .replace("@TOLERANCE@", &format!("{:e}", d.tolerance))
        .replace("@REFINE@", &d.refine_iterations.to_string())
}

/// A synopsis as printed: a command's first line after "Usage:\n  ", its continuation lines
/// (starting with '[') indented under it.
fn synopsis(text: &str) -> String {
    let lines: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(i, l)| match (i, l.starts_with('[')) {
            (0, _) => l.to_string(),
            (_, true) => format!("{:22}{l}", ""),
            (_, false) => format!("  {l}"),
        })
        .collect();
    lines.join("\n")
}

/// The clap command with the help text filled in: each command's synopsis as its usage, its
/// description, and the notes. Every command reads a repeated option's last value (as the
/// hand-written parser did) and takes negative numbers as values (`--fold-guard -1`).
pub(crate) fn command() -> clap::Command {
    let see = "`layermesh help COMMAND` (or `layermesh COMMAND --help`) shows a command's synopsis, \
               description and options; `layermesh completions SHELL` prints a completion script.";
    let mut reference = String::from("Every command (`-h` for the short help):\n");
    let mut cmd = Cli::command();
    for &(name, usage, description) in COMMAND_HELP {
        let description = if name == "fit" { fit_description() } else { description.to_string() };
        reference.push_str(&format!("\n  {}\n{}\n", synopsis(usage), indented(&description, 6, 100)));
        cmd = cmd.mut_subcommand(name, |c| {
            c.override_usage(synopsis(usage))
                .before_help(description)
                .after_help(NOTES)
                .help_template(COMMAND_TEMPLATE)
                .args_override_self(true)
                .allow_negative_numbers(true)
        });
    }
    cmd.after_help(format!("{NOTES}\n\n{see}")).after_long_help(format!("{reference}\n{NOTES}\n\n{see}"))
}

/// `text` wrapped into lines of at most `width` characters, each after `indent` spaces.
fn indented(text: &str, indent: usize, width: usize) -> String {
    let mut lines = vec![String::new()];
    for word in text.split_whitespace() {
        let line = lines.last_mut().expect("one line");
        if !line.is_empty() && indent + line.len() + 1 + word.len() > width {
            lines.push(word.to_string());
        } else {
            if !line.is_empty() {
                line.push(' ');
            }
            line.push_str(word);
        }
    }
    lines.iter().map(|l| format!("{:indent$}{l}", "")).collect::<Vec<_>>().join("\n")
}

/// Each command's synopsis (clap's usage line, hand-written to show the value syntax) and its
/// description (the paragraph above the options); fit's is [`fit_description`].
pub(crate) const COMMAND_HELP: &[(&str, &str, &str)] = &[
    (
        "info",
        "layermesh info MESH [--weld] [--json]",
        "\
    topology report of a mesh (--weld: weld identical positions first)",
    ),
    (
        "metro",
        "layermesh metro A B [--samples N] [--edge-samples N] [--no-edge-samples] [--no-vertex-samples]\n\
[--seed S] [--diagonal first|metro] [--threads N] [--json]",
        "\
    Metro-style surface distance between A and B, both ways (forward = samples on A measured against \
    B). --samples: face samples per direction (default 10 x the larger triangle count, at most \
    1,000,000: see docs/metro.md for the accuracy of the cap; a count given is used as it is); \
    --edge-samples: samples over the edges (default: as many as --samples); every vertex is also \
    sampled unless --no-vertex-samples. Relative figures are divided by A's bbox diagonal \
    (--diagonal metro: Metro's union box enlarged by 2 %).",
    ),
    (
        "param",
        "layermesh param CONTROL DETAIL [-o OUT.lmp] [--max-abs-d X] [--fold-samples N] [--seed S]\n\
[--weld] [--threads N] [--json]",
        "\
    normal-volume parameterisation of DETAIL's vertices over CONTROL (paper eq 5-6), then the \
    injectivity tests (eq 10, flips against the interpolated normal, unmapped vertices) and the \
    consistent fold test (--fold-samples lines from the control surface, default 100000; 0 skips \
    it). --max-abs-d: envelope (default CONTROL's bbox diagonal). --weld merges DETAIL's vertices at \
    identical positions first. -o saves the .lmp file.",
    ),
    (
        "simplify",
        "layermesh simplify MESH --faces N [--max-error E] [--max-error-relative R] -o CONTROL.obj\n\
[--param OUT.lmp] [--lock-edges FILE] [--lock-vertices FILE]\n\
[--preserve-boundary] [--unconstrained] [--max-normal-deviation DEG]\n\
[--min-quality Q] [--max-abs-d X] [--fold-guard K | --no-fold-guard]\n\
[--fold-samples N] [--no-metro] [--weld] [--threads N] [--json]",
        "\
    edge-collapse (quadric error) control mesh of MESH whose normal-volume mapping of MESH's \
    vertices stays injective; writes CONTROL (.obj or .ply) and with --param the parameterisation. \
    Stops at --faces triangles or before a collapse whose error exceeds --max-error (absolute) or \
    --max-error-relative (of MESH's bbox diagonal); one of them is required. Where the constraint \
    blocks the target, the smallest injective mesh reached is written and the rejected collapses are \
    counted by reason. --lock-edges FILE: one edge per line, two 0-based vertex indices of MESH; \
    --lock-vertices FILE: one index per line ('#' comments and blank lines allowed). \
    --unconstrained: plain QEM, for comparison. --preserve-boundary keeps open borders; \
    --max-normal-deviation (default 90) and --min-quality (default 0.02) guard flips and slivers. \
    The fold guard (on; --fold-guard K sets its reach, default 1, --no-fold-guard turns it off) also \
    refuses collapses that would fold the normal-volume map within the depths the scan uses there. \
    The result is checked (mapped, eq 10, flips, --fold-samples fold test, default 100000) and \
    measured with metro (--no-metro skips it). --weld merges MESH's vertices at identical positions \
    first.",
    ),
    (
        "bake",
        "layermesh bake CONTROL DETAIL -o DISP.exr|DISP.png [--size N] [--width W --height H]\n\
[--param P.lmp] [--gutter G] [--no-fill] [--max-abs-d X] [--weld]\n\
[--threads N] [--json]",
        "\
    displacement map of DETAIL over CONTROL (paper eq 7-9): DETAIL's vertices are parameterised over \
    CONTROL (or --param P.lmp is loaded), the map is baked over CONTROL's UVs (validated) or a \
    generated atlas (--gutter texels, default 2) and written as 32-bit float OpenEXR (.exr) or \
    16-bit PNG with scale/offset (.png), each with the sidecar DISP.exr.json / DISP.png.json holding \
    scale, offset, size and the atlas. --size N (default 2048) or --width/--height. Holes are filled \
    (normal line, then diffusion) unless --no-fill.",
    ),
    (
        "rebuild",
        "layermesh rebuild CONTROL DISP --level K -o OUT.obj [--against SCAN] [--threads N] [--json]",
        "\
    the level-K (0..6) uniform subdivision of CONTROL displaced by DISP (what bake wrote, either \
    format, with its sidecar); CONTROL may be deformed (same topology). Writes OUT (.obj or .ply); \
    --against SCAN measures it with metro (SCAN as A).",
    ),
    (
        "fit",
        "layermesh fit TEMPLATE DATA -o FITTED.obj [--landmarks FILE] [--exclude FILE] [--fix FILE]\n\
[--closest-point | --symmetric] [--gradient-descent] [--no-prealign]\n\
[--no-similarity-steps] [--no-vertex-slack] [--shape-weight W]\n\
[--data-weight W] [--landmark-weight W] [--initial-sigma S]\n\
[--final-sigma S] [--anneal-rate R] [--iterations N] [--tolerance T]\n\
[--refine N] [--weld-template] [--as-points] [--no-metro] [--threads N] [--json]",
        "",
    ),
    (
        "animate",
        "layermesh animate --model MODEL.glb --motion CLIP.bvh|CLIP.glb -o OUT.glb [--clip N]\n\
[--control CONTROL] [--detail DETAIL --param P.lmp]\n\
[--displacement DISP --level K] [--map MAP.txt] [--scale S]\n\
[--frames FIRST:END] [--step N] [--dqs] [--auto-weights]\n\
[--no-detail-mesh] [--threads N] [--json]",
        "\
    the layered model driven by a motion clip, written as one skinned, animated .glb. The skeleton \
    and skin weights come from MODEL (a skinned glTF; weights renormalised, the repairs reported); \
    the control mesh is MODEL's mesh, or --control (same topology: the model's weights; another \
    topology: each vertex takes its nearest model vertex's; --auto-weights: bone-heat weights), \
    welded. A --control mesh reshaped from the model (e.g. by fit) carries the skeleton along: each \
    joint moves by the similarity that best maps its weighted vertices, and the clip is retargeted \
    onto the moved skeleton. The detail: --detail DETAIL --param P.lmp (exact, through the \
    parameterisation; its control mesh is used) or --displacement DISP --level K (the map rebuilt at \
    level K; the map is stored in the file with its atlas as the control mesh's TEXCOORD_0); DETAIL \
    is welded when the .lmp maps welded vertices. The clip (--clip N of a glTF, or a BVH) is \
    retargeted onto the model's skeleton unless it is the same skeleton: joint map guessed from the \
    humanoid structure, or --map MAP.txt ('SOURCE TARGET' joint names per line), root motion scaled \
    by leg lengths (--scale S). --frames FIRST:END and --step N pick frames; --dqs measures \
    dual-quaternion skinning (the file itself is skinned by the viewer).",
    ),
    (
        "pipeline",
        "layermesh pipeline --scan SCAN -o OUTDIR [--template MODEL.glb] [--motion CLIP.bvh|CLIP.glb]\n\
[--faces N] [--map N] [--map-step REL|auto] [--level L] [--metro-samples N]\n\
[--fold-samples N] [--fold-guard K | --no-fold-guard] [--joints N] [--picture-size N]\n\
[--up x|y|z] [--threads N] [--json]\n\
layermesh pipeline --views RIG.json --template MODEL.glb -o OUTDIR [--motion CLIP.bvh|CLIP.glb]\n\
[--displacement] [--resolution N] [--bounds XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX]\n\
[--threshold T] [--outside keep|carve] [--smooth N] [the options above]",
        "\
    the whole pipeline on SCAN, results in OUTDIR (see docs/pipeline.md). Without --template the \
    injective simplification makes the control mesh (--faces, default 1500; with the fold guard \
    of simplify unless --no-fold-guard); with a skinned glTF \
    template it is aligned, posed by its skeleton and fitted. Then the parameterisation, the \
    displacement map (--map N x N; default 0 chooses N from the scan's sampling; --map-step: the \
    16-bit PNG's quantisation step relative to the diagonal, default auto: 6.4e-5 at level 3, \
    halved per level above, doubled per level below; 0 for the finest), the \
    model rebuilt at levels 0..L (--level, default 3), measured with metro (--metro-samples per \
    direction, default 200000), skin weights (the template's, or bone heat on an automatic --joints \
    chain, default 6), the animation (--motion retargeted, else the template's own clip, else a \
    built-in sway cycle), model.glb and layered.glb, pictures (--up: the scan's up axis for the \
    camera, default y) and report.json/report.md. A stage that fails stops the run with its name and \
    cause; OUTDIR is only written when every stage succeeded. --views RIG.json (instead of --scan; \
    paper section 4, docs/hull.md): the visual hull of the rig's silhouettes, carved as by hull \
    (--resolution, --bounds, --threshold, --outside, --smooth) and written as hull.ply, is the data: \
    --template is required, posed onto the hull and fitted by closest point with the shape \
    constraints (on hull data RPM hoods the head), then skinned and animated; the fitted control's \
    Metro against the hull is in the report. No displacement layer (no param.lmp, map or levels: the \
    hull is too noisy for one, as in the paper); --displacement builds it over the hull all the \
    same.",
    ),
    (
        "batch",
        "layermesh batch DIR -o OUTDIR [--jobs N] [the pipeline's options but --scan] [--json]",
        "\
    the pipeline on every scan in DIR (its .obj, .ply, .gltf and .glb files, in name order, not \
    recursive), each into OUTDIR/<file stem> (a stem already taken gets -2, -3, ...), with the \
    pipeline's options (--template and --motion apply to every scan; keep them out of DIR). --jobs N \
    scans run at a time (default 1: each run already uses every thread) and share one pool of \
    --threads workers (default all cores); the results do not depend on either. A failing scan is \
    reported and the others go on. A line per finished scan on stderr; OUTDIR/batch.json lists every \
    scan (status ok or failed, error, stage, seconds, output directory); the exit status is 1 when \
    any scan failed (see docs/batch.md).",
    ),
    (
        "hull",
        "layermesh hull RIG.json -o HULL.ply [--resolution N] [--bounds XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX]\n\
[--threshold T] [--outside keep|carve] [--smooth N] [--threads N] [--json]",
        "\
    the visual hull of calibrated silhouettes (paper section 4; docs/hull.md): RIG.json lists the \
    views (OpenCV K, R, t or a 3x4 P, optional distortion; image paths relative to the rig file). A \
    pixel is foreground when its value (grey, the largest of R, G, B, or the alpha) exceeds \
    --threshold (a fraction of the range, default 0.5). Conservative carving on an octree of \
    --resolution cells along the longest side (default 256) of --bounds (default: the region every \
    view sees its silhouette in); --outside: what a view says of a point outside its image or behind \
    it (keep, the default, or carve). The surface is closed, manifold and outward oriented, its \
    vertices on the silhouette boundaries; --smooth N rounds of smoothing that never leave the hull. \
    Writes HULL (.obj or .ply).",
    ),
    (
        "demo",
        "layermesh demo [-o OUTDIR] [--quick] [--scan-triangles N] [--picture-size N] [--threads N]\n\
[--json]",
        "\
    the pipeline on a procedural character (a detailed scan of about --scan-triangles, default \
    300000, and a generic model with a skeleton), both without and with the template, then from \
    multiple views (its silhouettes in a ring of 8 cameras, written to OUTDIR/rig/, through pipeline \
    --views with the generic model); results in OUTDIR (default layermesh-demo). --quick: a reduced \
    size.",
    ),
];
