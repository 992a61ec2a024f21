//! `layermesh pipeline`: the whole pipeline from a scan or from multiple views.

use std::path::Path;
use std::sync::Mutex;

use layermesh::mesh::Mesh;
use layermesh::pipeline::{
    Inputs, Motion, PipelineError, PipelineOptions, PipelineReport, PipelineResult, StageProgress, Template,
    Views, load_motion, load_scan, load_template, load_views, run, run_views,
};
use serde_json::{Value, json};

use crate::args::{Args, Bar};
use crate::hull::{HULL_FLAGS, hull_options};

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

pub(crate) fn pipeline_options(args: &Args, mut o: PipelineOptions) -> Result<PipelineOptions, String> {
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

/// The options `pipeline` and `batch` share: what [`pipeline_options`] and
/// [`load_template_motion`] read, `--threads` and `--json`.
pub(crate) const PIPELINE_FLAGS: &[&str] = &[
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
pub(crate) fn load_template_motion(args: &Args) -> PipelineResult<(Option<Template>, Option<Motion>)> {
    let template = args.value("--template").map(|t| load_template(Path::new(t))).transpose()?;
    let motion = args.value("--motion").map(|m| load_motion(Path::new(m))).transpose()?;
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

pub(crate) fn pipeline_cmd(args: &Args) -> Result<(), String> {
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
    .map_err(|e| format!("{}; nothing was written to {out}", crate::option_flags::pipeline_message(e)))?;
    if args.has("--json") {
        println!("{}", report_json(&report));
    } else {
        print_pipeline(&report, "");
    }
    Ok(())
}
