//! `layermesh pipeline`: the whole pipeline from a scan or from multiple views.

use std::path::Path;
use std::sync::Mutex;

use layermesh::mesh::Mesh;
use layermesh::pipeline::{
    Inputs, Motion, PipelineError, PipelineOptions, PipelineReport, PipelineResult, StageProgress, Template,
    Views, load_motion, load_scan, load_template, load_views, run, run_views,
};
use serde_json::{Value, json};

use crate::args::{Bar, Choices, CommonArgs, FoldGuardArgs, PictureSizeArg, number};
use crate::hull::{CarveArgs, hull_options};

/// `--map-step`: a number, or `auto` for the step that follows the level.
fn map_step(value: &str) -> Result<f64, String> {
    match value {
        "auto" => Ok(layermesh::pipeline::MAP_STEP_AUTO),
        _ => number::<f64>(value),
    }
}

/// The options `pipeline` and `batch` share.
#[derive(clap::Args)]
pub(crate) struct RunArgs {
    /// A skinned glTF template, aligned, posed and fitted to the scan
    #[arg(long, value_name = "MODEL.glb")]
    pub(crate) template: Option<String>,
    /// A motion clip, retargeted (default: the template's own clip, else a sway cycle)
    #[arg(long, value_name = "CLIP.bvh|CLIP.glb")]
    pub(crate) motion: Option<String>,
    /// Triangles of the control mesh without a template (default 1500)
    #[arg(long, value_name = "N", value_parser = number::<usize>)]
    pub(crate) faces: Option<usize>,
    /// Displacement map size N x N (default 0: chosen from the scan's sampling)
    #[arg(long, value_name = "N", value_parser = number::<u32>)]
    pub(crate) map: Option<u32>,
    /// The 16-bit PNG's quantisation step relative to the diagonal (default auto: 6.4e-5 at
    /// level 3, halved per level above; 0: finest)
    #[arg(long, value_name = "REL|auto", value_parser = map_step)]
    pub(crate) map_step: Option<f64>,
    /// The model rebuilt at levels 0..L (default 3)
    #[arg(long, value_name = "L", value_parser = number::<u32>)]
    pub(crate) level: Option<u32>,
    /// Metro samples per direction (default 200000)
    #[arg(long, value_name = "N", value_parser = number::<u64>)]
    pub(crate) metro_samples: Option<u64>,
    /// Lines of the fold test
    #[arg(long, value_name = "N", value_parser = number::<u64>)]
    pub(crate) fold_samples: Option<u64>,
    #[command(flatten)]
    pub(crate) guard: FoldGuardArgs,
    /// Joints of the automatic chain without a template (default 6)
    #[arg(long, value_name = "N", value_parser = number::<usize>)]
    pub(crate) joints: Option<usize>,
    #[command(flatten)]
    pub(crate) pictures: PictureSizeArg,
    /// The scan's up axis, for the camera (default y)
    #[arg(long, value_name = "x|y|z", value_parser = Choices(&["x", "y", "z"]), hide_possible_values = true)]
    pub(crate) up: Option<String>,
    #[command(flatten)]
    pub(crate) common: CommonArgs,
}

/// `layermesh pipeline`.
#[derive(clap::Args)]
pub(crate) struct PipelineArgs {
    /// The scan
    #[arg(long, value_name = "SCAN")]
    pub(crate) scan: Option<String>,
    /// A rig of calibrated silhouettes instead of a scan (needs --template)
    #[arg(long, value_name = "RIG.json")]
    pub(crate) views: Option<String>,
    /// The results directory
    #[arg(short = 'o', value_name = "OUTDIR")]
    pub(crate) out: String,
    /// With --views: build the displacement layer over the hull all the same
    #[arg(long)]
    pub(crate) displacement: bool,
    #[command(flatten)]
    pub(crate) run: RunArgs,
    #[command(flatten)]
    pub(crate) carve: CarveArgs,
}

/// Progress bars for the pipeline: one per stage, in the order the stages run.
pub(crate) struct StageBars {
    pub(crate) current: Mutex<Option<(&'static str, Bar)>>,
}

impl StageBars {
    pub(crate) fn new() -> StageBars {
        StageBars { current: Mutex::new(None) }
    }
    pub(crate) fn report(&self, stage: &'static str, fraction: f32) {
        let mut current = self.current.lock().unwrap_or_else(|e| e.into_inner());
        if current.as_ref().is_none_or(|(s, _)| *s != stage) {
            *current = Some((stage, Bar::with_lines(stage)));
        }
        if let Some((_, bar)) = current.as_ref() {
            let _ = bar.report(fraction);
        }
    }
}

pub(crate) fn pipeline_options(args: &RunArgs, mut o: PipelineOptions) -> Result<PipelineOptions, String> {
    o.faces = args.faces.unwrap_or(o.faces);
    o.map_size = args.map.unwrap_or(o.map_size);
    o.map_step = args.map_step.unwrap_or(o.map_step);
    o.level = args.level.unwrap_or(o.level);
    o.metro_samples = args.metro_samples.unwrap_or(o.metro_samples);
    o.fold_samples = args.fold_samples.unwrap_or(o.fold_samples);
    o.chain_joints = args.joints.unwrap_or(o.chain_joints);
    o.picture_size = args.pictures.picture_size.unwrap_or(o.picture_size);
    o.fold_guard = args.guard.resolve(o.fold_guard);
    if let Some(up) = args.up.as_deref() {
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
pub(crate) fn print_pipeline(report: &PipelineReport, indent: &str) {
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

pub(crate) fn report_json(report: &PipelineReport) -> Value {
    let mut v = report.to_json();
    if let Value::Object(m) = &mut v {
        m.insert("out_dir".into(), json!(report.out_dir.display().to_string()));
    }
    v
}

/// `--template` and `--motion`, loaded.
pub(crate) fn load_template_motion(args: &RunArgs) -> PipelineResult<(Option<Template>, Option<Motion>)> {
    let template = args.template.as_ref().map(|t| load_template(Path::new(t))).transpose()?;
    let motion = args.motion.as_ref().map(|m| load_motion(Path::new(m))).transpose()?;
    Ok((template, motion))
}

/// The pipeline on a loaded scan (`scan_path` names it in the report) into `out`.
pub(crate) fn run_loaded(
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

pub(crate) fn pipeline_cmd(args: &PipelineArgs) -> Result<(), String> {
    let views = args.views.as_deref();
    match (args.scan.as_deref(), views) {
        (Some(_), Some(_)) => {
            return Err("pipeline takes --scan SCAN or --views RIG.json, not both".into());
        }
        (None, None) => return Err("pipeline needs --scan SCAN or --views RIG.json".into()),
        (None, Some(_)) if args.run.template.is_none() => {
            return Err("pipeline --views needs --template MODEL.glb: hull data is fitted by a generic \
                        model with a skeleton (paper section 4)"
                .into());
        }
        (Some(_), None) => {
            if let Some(f) = args.carve.first_given().or(args.displacement.then_some("--displacement")) {
                return Err(format!("{f} applies to pipeline --views only"));
            }
        }
        _ => {}
    }
    let out = &args.out;
    let options = pipeline_options(&args.run, PipelineOptions::default())?;
    let threads = args.run.common.threads;
    let hull = match views {
        Some(_) => Some(hull_options(&args.carve, threads)?),
        None => None,
    };
    let bars = StageBars::new();
    let progress = |stage: &'static str, f: f32| bars.report(stage, f);
    let report = layermesh::parallel::with_threads(threads, || match (views, &hull) {
        (Some(rig), Some((hull, threshold))) => {
            let (cameras, silhouettes) = load_views(Path::new(rig), *threshold)?;
            let (template, motion) = load_template_motion(&args.run)?;
            let template = template.ok_or_else(|| PipelineError {
                stage: "load",
                error: layermesh::Error::InvalidArgument("--views needs --template".into()),
            })?;
            let views = Views {
                cameras: &cameras,
                silhouettes: &silhouettes,
                name: rig,
                hull,
                displacement: args.displacement,
            };
            run_views(&views, &template, motion.as_ref(), &options, Path::new(out), Some(&progress))
        }
        _ => {
            let scan_path = args.scan.as_deref().unwrap_or_default();
            let scan = load_scan(Path::new(scan_path))?;
            let extras = load_template_motion(&args.run)?;
            run_loaded(scan_path, scan, &extras, &options, Path::new(out), Some(&progress))
        }
    })
    .map_err(|e| e.to_string())?
    .map_err(|e| format!("{}; nothing was written to {out}", crate::option_flags::pipeline_message(e)))?;
    if args.run.common.output.json {
        println!("{}", report_json(&report));
    } else {
        print_pipeline(&report, "");
    }
    Ok(())
}
