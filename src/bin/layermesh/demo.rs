//! `layermesh demo`: the pipeline on the project's own procedural character.

use std::path::Path;

use serde_json::json;

use crate::args::{CommonArgs, PictureSizeArg, number};
use crate::pipeline::{StageBars, print_pipeline, report_json};

/// `layermesh demo`.
#[derive(clap::Args)]
pub(crate) struct DemoArgs {
    /// The results directory
    #[arg(short = 'o', value_name = "OUTDIR", default_value = "layermesh-demo")]
    pub(crate) out: String,
    /// A reduced size
    #[arg(long)]
    pub(crate) quick: bool,
    /// Triangles of the procedural scan, about (default 300000)
    #[arg(long, value_name = "N", value_parser = number::<usize>)]
    pub(crate) scan_triangles: Option<usize>,
    #[command(flatten)]
    pub(crate) pictures: PictureSizeArg,
    #[command(flatten)]
    pub(crate) common: CommonArgs,
}

pub(crate) fn demo_cmd(args: &DemoArgs) -> Result<(), String> {
    use layermesh::pipeline::{DemoRunOptions, run_demo};
    let out = args.out.as_str();
    let mut options = if args.quick { DemoRunOptions::quick() } else { DemoRunOptions::default() };
    options.scan_triangles = args.scan_triangles.unwrap_or(options.scan_triangles);
    options.pipeline.picture_size = args.pictures.picture_size.unwrap_or(options.pipeline.picture_size);
    let threads = args.common.threads;
    let bars = StageBars::new();
    let progress = |stage: &'static str, f: f32| bars.report(stage, f);
    let report =
        layermesh::parallel::with_threads(threads, || run_demo(Path::new(out), &options, Some(&progress)))
            .map_err(|e| e.to_string())?
            .map_err(|e| format!("{e}; nothing was written to {out}"))?;
    if args.common.output.json {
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
