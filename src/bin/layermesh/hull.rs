//! `layermesh hull`: the visual hull of a rig's silhouettes, and the hull options that
//! `pipeline --views` shares.

use std::path::Path;
use std::time::Instant;

use layermesh::mesh::{self};
use serde_json::json;

use crate::args::{Args, Bar};

/// The options of `hull` that `pipeline --views` shares (how the hull is carved).
pub(crate) const HULL_FLAGS: &[&str] = &["--resolution", "--bounds", "--threshold", "--outside", "--smooth"];

/// The hull options (`HULL_FLAGS` and `--threads`) and the silhouette threshold.
pub(crate) fn hull_options(args: &Args) -> Result<(layermesh::hull::HullOptions, f64), String> {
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

pub(crate) fn hull_cmd(args: &Args) -> Result<(), String> {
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
