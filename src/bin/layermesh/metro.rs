//! `layermesh metro`: the surface distance between two meshes, and the report lines other
//! commands share.

use std::time::Instant;

use layermesh::metro::{DiagonalMode, MetroOptions, MetroReport};
use serde_json::{Value, json};

use crate::args::{Args, Bar, load};

pub(crate) fn stats_json(s: &layermesh::metro::DistanceStats, diag: f64) -> Value {
    json!({
        "max": s.max, "mean": s.mean, "rms": s.rms, "samples": s.samples,
        "max_relative": s.max / diag, "mean_relative": s.mean / diag, "rms_relative": s.rms / diag,
        "max_at": s.max_at.to_array(),
    })
}

pub(crate) fn metro_cmd(args: &Args) -> Result<(), String> {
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
