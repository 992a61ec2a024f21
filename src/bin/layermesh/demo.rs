//! `layermesh demo`: the pipeline on the project's own procedural character.

use std::path::Path;

use serde_json::json;

use crate::args::Args;
use crate::pipeline::{StageBars, print_pipeline, report_json};

pub(crate) fn demo_cmd(args: &Args) -> Result<(), String> {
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
