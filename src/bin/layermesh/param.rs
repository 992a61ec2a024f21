//! `layermesh param`: the normal-volume parameterisation of a detail mesh over a control mesh.

use std::time::Instant;

use layermesh::param::{CheckOptions, FoldStats, Param, ParamOptions};
use serde_json::{Value, json};

use crate::args::{Bar, CommonArgs, WeldDetailArg, check_output_dir, load, number};
use crate::option_flags::message;

/// `layermesh param`.
#[derive(clap::Args)]
pub(crate) struct ParamArgs {
    /// The control mesh
    #[arg(value_name = "CONTROL")]
    pub(crate) control: String,
    /// The detail mesh whose vertices are parameterised
    #[arg(value_name = "DETAIL")]
    pub(crate) detail: String,
    /// Save the parameterisation (.lmp)
    #[arg(short = 'o', value_name = "OUT.lmp")]
    pub(crate) out: Option<String>,
    /// Envelope: the largest |d| mapped (default CONTROL's bbox diagonal)
    #[arg(long, value_name = "X", value_parser = number::<f64>)]
    pub(crate) max_abs_d: Option<f64>,
    /// Lines of the fold test (default 100000; 0 skips it)
    #[arg(long, value_name = "N", value_parser = number::<u64>)]
    pub(crate) fold_samples: Option<u64>,
    /// Random seed of the fold test
    #[arg(long, value_name = "S", value_parser = number::<u64>)]
    pub(crate) seed: Option<u64>,
    #[command(flatten)]
    pub(crate) welding: WeldDetailArg,
    #[command(flatten)]
    pub(crate) common: CommonArgs,
}

pub(crate) fn param_cmd(args: &ParamArgs) -> Result<(), String> {
    let (pc, pd) = (&args.control, &args.detail);
    if let Some(out) = &args.out {
        check_output_dir("-o", out)?;
    }
    let options = ParamOptions { max_abs_d: args.max_abs_d, ..Default::default() };
    let defaults = CheckOptions::default();
    let check_options = CheckOptions {
        fold_samples: args.fold_samples.unwrap_or(defaults.fold_samples),
        seed: args.seed.unwrap_or(defaults.seed),
    };
    let threads = args.common.threads;
    let control = load(pc)?;
    let detail = args.welding.apply(load(pd)?)?;
    let (build_bar, check_bar) = (Bar::new("param"), Bar::new("check"));
    let (build_progress, check_progress) = (|f: f32| build_bar.report(f), |f: f32| check_bar.report(f));
    let start = Instant::now();
    let (param, report) = layermesh::parallel::with_threads(threads, || {
        Param::build(&control, &detail, &options, Some(&build_progress))
    })
    .and_then(|r| r)
    .map_err(message)?;
    let build_seconds = start.elapsed().as_secs_f64();
    if let Some(out) = &args.out {
        param.save(out).map_err(|e| e.to_string())?;
    }
    let start = Instant::now();
    let check = layermesh::parallel::with_threads(threads, || {
        param.check(&detail, &check_options, Some(&check_progress))
    })
    .and_then(|r| r)
    .map_err(message)?;
    let check_seconds = start.elapsed().as_secs_f64();
    let (cdiag, ddiag) = (control.bbox_diagonal(), detail.bbox_diagonal());
    let f = check.fold;
    let mapped_fraction = if report.points == 0 { 0.0 } else { report.mapped as f64 / report.points as f64 };
    if args.common.output.json {
        let v = json!({
            "control": pc, "detail": pd, "output": args.out,
            "points": report.points, "mapped": report.mapped,
            "mapped_fraction": mapped_fraction,
            "outside": report.outside,
            "max_abs_d": report.max_abs_d,
            "max_abs_d_relative": report.max_abs_d / cdiag,
            "mean_abs_d": report.mean_abs_d,
            "max_abs_d_limit": report.max_abs_d_limit,
            "control_diagonal": cdiag,
            "detail_triangles": detail.triangle_count(),
            "roundtrip_max_error_relative": check.roundtrip_max_error / ddiag,
            "build_seconds": build_seconds,
            "check_seconds": check_seconds,
        });
        let Value::Object(mut v) = v else { unreachable!() };
        v.extend(check.to_json());
        println!("{}", Value::Object(v));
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
        print_fold_line(&f);
        println!(
            "  round trip  max error {:.3e} ({:.3e} of the detail diagonal)",
            check.roundtrip_max_error,
            check.roundtrip_max_error / ddiag
        );
        if let Some(out) = &args.out {
            println!("  saved       {out}");
        }
    }
    Ok(())
}

/// The fold test's line of the text reports (`param`, `simplify`).
pub(crate) fn print_fold_line(f: &FoldStats) {
    println!(
        "  fold test   {} samples: exactly once {:.4}, none {:.4}, more {:.4}",
        f.samples,
        f.exactly_once_fraction(),
        f.none_fraction(),
        f.multiple_fraction()
    );
}
