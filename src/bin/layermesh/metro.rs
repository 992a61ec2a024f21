//! `layermesh metro`: the surface distance between two meshes, and the report lines other
//! commands share.

use std::time::Instant;

use layermesh::metro::{DiagonalMode, MetroOptions, MetroReport};
use serde_json::{Value, json};

use crate::args::{Bar, Choices, CommonArgs, load, number};

pub(crate) fn stats_json(s: &layermesh::metro::DistanceStats, diag: f64) -> Value {
    json!({
        "max": s.max, "mean": s.mean, "rms": s.rms, "samples": s.samples,
        "max_relative": s.max / diag, "mean_relative": s.mean / diag, "rms_relative": s.rms / diag,
        "max_at": s.max_at.to_array(),
    })
}

/// `layermesh metro`.
#[derive(clap::Args)]
pub(crate) struct MetroArgs {
    /// The first mesh (forward distances are from its samples)
    #[arg(value_name = "A")]
    pub(crate) a: String,
    /// The second mesh
    #[arg(value_name = "B")]
    pub(crate) b: String,
    /// Face samples per direction (default 10 x the larger triangle count, at most 1000000)
    #[arg(long, value_name = "N", value_parser = number::<u64>)]
    pub(crate) samples: Option<u64>,
    /// Samples over the edges (default: as many as --samples)
    #[arg(long, value_name = "N", value_parser = number::<u64>)]
    pub(crate) edge_samples: Option<u64>,
    /// No edge samples
    #[arg(long)]
    pub(crate) no_edge_samples: bool,
    /// Do not sample every vertex
    #[arg(long)]
    pub(crate) no_vertex_samples: bool,
    /// Random seed of the sampling
    #[arg(long, value_name = "S", value_parser = number::<u64>)]
    pub(crate) seed: Option<u64>,
    /// What relative figures are divided by: A's bbox diagonal (first) or Metro's union box
    /// enlarged by 2 % (metro)
    #[arg(long, value_name = "first|metro", value_parser = Choices(&["first", "metro"]), hide_possible_values = true)]
    pub(crate) diagonal: Option<String>,
    #[command(flatten)]
    pub(crate) common: CommonArgs,
}

pub(crate) fn metro_cmd(args: &MetroArgs) -> Result<(), String> {
    let (pa, pb) = (&args.a, &args.b);
    let diagonal = match args.diagonal.as_deref() {
        None | Some("first") => DiagonalMode::FirstMesh,
        Some("metro") => DiagonalMode::MetroUnionBox,
        Some(d) => return Err(format!("--diagonal: '{d}' is not 'first' or 'metro'")),
    };
    let defaults = MetroOptions::default();
    let opts = MetroOptions {
        face_samples: args.samples,
        edge_samples: if args.no_edge_samples { Some(0) } else { args.edge_samples },
        sample_vertices: !args.no_vertex_samples,
        seed: args.seed.unwrap_or(defaults.seed),
        diagonal,
    };
    let threads = args.common.threads;
    let a = load(pa)?;
    let b = load(pb)?;
    let bar = Bar::new("metro");
    let progress = |f: f32| bar.report(f);
    let start = Instant::now();
    let r: MetroReport = layermesh::parallel::with_threads(threads, || {
        layermesh::metro::metro(&a, &b, &opts, Some(&progress))
    })
    .and_then(|r| r)
    .map_err(crate::option_flags::message)?;
    let seconds = start.elapsed().as_secs_f64();
    if args.common.output.json {
        println!("{}", metro_json(pa, pb, &r, seconds));
    } else {
        println!("metro {pa} -> {pb}  (diagonal {:.6}, {seconds:.3} s)", r.diagonal);
        print_metro_lines(&r, "");
    }
    Ok(())
}

/// The JSON object `layermesh metro --json` prints (also `metro` in `simplify --json`).
pub(crate) fn metro_json(a: &str, b: &str, r: &MetroReport, seconds: f64) -> Value {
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
pub(crate) fn print_metro_lines(r: &MetroReport, indent: &str) {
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
