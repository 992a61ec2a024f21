//! `layermesh demo`: the pipeline on the project's own procedural character ([`crate::demo`]),
//! down both paths: without a template (the scan simplified) and with the generic model fitted;
//! then from multiple views (paper section 4): the character's silhouettes rendered in an
//! 8-camera ring ([`crate::hull::testdata::ring`]), written as a rig file, and the generic
//! model fitted to their visual hull ([`super::run_views`]).

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::json;

use super::outdir::{GENERATOR, Staging};
use super::{
    Inputs, PipelineOptions, PipelineReport, PipelineResult, StageProgress, Template, Views, at, run,
    run_views,
};
use crate::demo::{DemoOptions, character};
use crate::error::Error;

#[derive(Clone, Debug, PartialEq)]
pub struct DemoRunOptions {
    /// Approximate triangles of the procedural scan.
    pub scan_triangles: usize,
    /// Side in pixels of the multiple-view run's silhouettes.
    pub silhouette_size: u32,
    /// The multiple-view run's hull resolution ([`crate::hull::HullOptions::resolution`]).
    pub hull_resolution: u32,
    pub pipeline: PipelineOptions,
}

impl Default for DemoRunOptions {
    fn default() -> Self {
        DemoRunOptions {
            scan_triangles: 300_000,
            silhouette_size: 1024,
            hull_resolution: 256,
            pipeline: PipelineOptions::default(),
        }
    }
}

impl DemoRunOptions {
    /// A reduced size for tests and quick looks (a few seconds).
    pub fn quick() -> DemoRunOptions {
        DemoRunOptions {
            scan_triangles: 40_000,
            silhouette_size: 512,
            // Measured on the quick character: worst reprojection IoU 0.9912 at 128 (0.9961 at
            // 256), the views run 5.8 s against 9.7 s on the loaded 2-core machine.
            hull_resolution: 128,
            pipeline: PipelineOptions {
                faces: 400,
                map_size: 512,
                level: 2,
                metro_samples: 50_000,
                fold_samples: 20_000,
                picture_size: 320,
                ..PipelineOptions::default()
            },
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct DemoReport {
    pub out_dir: PathBuf,
    /// Seconds to generate the scan and the generic model.
    pub generate_seconds: f64,
    pub scan_triangles: usize,
    /// The run without a template (`no-template/`), then with one (`template/`).
    pub no_template: PipelineReport,
    pub template: PipelineReport,
    /// The run from the character's silhouettes (`views/`; the rig in `rig/`).
    pub views: PipelineReport,
    pub seconds: f64,
}

/// Cameras of the multiple-view run.
const DEMO_CAMERAS: usize = 8;

/// Generates the character, writes it (`scan.ply`, `generic.glb`) and runs the pipeline on it
/// both ways into `out_dir/no-template` and `out_dir/template`; then renders its silhouettes in
/// a ring of cameras (`out_dir/rig/rig.json` and `cam*.png`) and runs the multiple-view path
/// with the generic model into `out_dir/views`.
pub fn run_demo(
    out_dir: &Path,
    options: &DemoRunOptions,
    progress: Option<&dyn StageProgress>,
) -> PipelineResult<DemoReport> {
    let start = Instant::now();
    options.pipeline.validate().map_err(super::options_error)?;
    if !(64..=4096).contains(&options.silhouette_size) {
        return Err(at("options")(Error::InvalidArgument(format!(
            "the silhouette size must be in 64..=4096 pixels, got {}",
            options.silhouette_size
        ))));
    }
    let staging = Staging::new(out_dir).map_err(at("output"))?;
    let dir = staging.path().to_path_buf();
    if let Some(p) = progress {
        p.report("generate", 0.0);
    }
    let c = character(&DemoOptions { scan_triangles: options.scan_triangles }).map_err(at("generate"))?;
    let generate_seconds = start.elapsed().as_secs_f64();
    crate::mesh::io::save(&c.scan, &dir.join("scan.ply")).map_err(at("generate"))?;
    let generic =
        c.generic_glb(concat!("layermesh ", env!("CARGO_PKG_VERSION"), " demo")).map_err(at("generate"))?;
    std::fs::write(dir.join("generic.glb"), &generic)
        .map_err(|e| Error::Io { path: "generic.glb".into(), message: format!("cannot write file: {e}") })
        .map_err(at("generate"))?;
    if let Some(p) = progress {
        p.report("generate", 1.0);
    }

    let scan_name = "the demo's procedural scan (scan.ply)";
    let inputs = Inputs { scan: &c.scan, scan_name, scan_bytes: None, template: None, motion: None };
    let template = Template {
        name: "the demo's generic model (generic.glb)".into(),
        mesh: c.generic.clone(),
        skeleton: c.skeleton.clone(),
        weights: c.weights.clone(),
        clips: vec![c.walk.clone()],
    };
    // The injective simplification keeps about one core busy (the demo ran at 119 % CPU on two
    // cores), so the template and multiple-view runs go beside it; each run's output does not
    // depend on the threads it gets. Only the first run shows progress; all three cancel.
    let quiet = Quiet(progress);
    let (no_template, others) = rayon::join(
        || run(&inputs, &options.pipeline, &dir.join("no-template"), progress),
        || -> PipelineResult<(PipelineReport, PipelineReport)> {
            let inputs = Inputs { template: Some(&template), ..inputs };
            let with_template = run(&inputs, &options.pipeline, &dir.join("template"), Some(&quiet))?;
            let from_views = run_demo_views(&c.scan, &template, options, &dir, &quiet)?;
            Ok((with_template, from_views))
        },
    );
    let no_template = no_template?;
    let (with_template, from_views) = others?;

    let seconds = start.elapsed().as_secs_f64();
    let summary = json!({
        "generator": format!("{GENERATOR} {} (demo)", env!("CARGO_PKG_VERSION")),
        "scan_triangles": c.scan.triangle_count(),
        "generic_triangles": c.generic.triangle_count(),
        "generate_seconds": generate_seconds,
        "no_template": no_template.to_json(),
        "template": with_template.to_json(),
        "views": from_views.to_json(),
        "seconds": seconds,
    });
    let text = serde_json::to_string_pretty(&summary).unwrap_or_default();
    std::fs::write(dir.join("report.json"), text)
        .map_err(|e| Error::Io { path: "report.json".into(), message: format!("cannot write file: {e}") })
        .map_err(at("report"))?;
    staging.commit().map_err(at("output"))?;
    Ok(DemoReport {
        out_dir: out_dir.to_path_buf(),
        generate_seconds,
        scan_triangles: c.scan.triangle_count(),
        no_template: no_template.placed_in(&out_dir.join("no-template")),
        template: with_template.placed_in(&out_dir.join("template")),
        views: from_views.placed_in(&out_dir.join("views")),
        seconds,
    })
}

/// Forwards cancellation but not progress: for the runs beside the one whose progress is shown.
struct Quiet<'a>(Option<&'a dyn StageProgress>);

impl StageProgress for Quiet<'_> {
    fn report(&self, _: &'static str, _: f32) {}

    fn cancelled(&self) -> bool {
        self.0.is_some_and(|p| p.cancelled())
    }
}

/// Multiple views: the scan's silhouettes in a ring of cameras, written as a rig (the files
/// `layermesh pipeline --views` reads) into `dir/rig`, then `template` fitted to their hull
/// into `dir/views`.
fn run_demo_views(
    scan: &crate::mesh::Mesh,
    template: &Template,
    options: &DemoRunOptions,
    dir: &Path,
    progress: &dyn StageProgress,
) -> PipelineResult<PipelineReport> {
    let size = options.silhouette_size;
    let cameras =
        crate::hull::testdata::rig_around(scan, &crate::hull::testdata::ring(DEMO_CAMERAS), size, size);
    let silhouettes =
        crate::hull::testdata::render_silhouettes(scan, &cameras, size, size).map_err(at("generate"))?;
    let rig_dir = dir.join("rig");
    std::fs::create_dir_all(&rig_dir)
        .map_err(|e| Error::Io { path: "rig".into(), message: format!("cannot create directory: {e}") })
        .map_err(at("generate"))?;
    crate::hull::rig::write_rig(&rig_dir, &cameras, &silhouettes).map_err(at("generate"))?;
    let hull_options = crate::hull::HullOptions { resolution: options.hull_resolution, ..Default::default() };
    let views = Views {
        cameras: &cameras,
        silhouettes: &silhouettes,
        name: "the demo's silhouettes (rig/rig.json)",
        hull: &hull_options,
        displacement: false,
    };
    run_views(&views, template, None, &options.pipeline, &dir.join("views"), Some(progress))
}
