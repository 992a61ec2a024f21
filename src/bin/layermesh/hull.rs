//! `layermesh hull`: the visual hull of a rig's silhouettes, and the hull options that
//! `pipeline --views` shares.

use std::path::Path;
use std::time::Instant;

use layermesh::mesh::{self};
use serde_json::json;

use crate::args::{Bar, Choices, CommonArgs, number};

/// The options of `hull` that `pipeline --views` shares (how the hull is carved).
#[derive(clap::Args)]
pub(crate) struct CarveArgs {
    /// Octree cells along the longest side of the bounds (default 256)
    #[arg(long, value_name = "N", value_parser = number::<u32>)]
    pub(crate) resolution: Option<u32>,
    /// The box carved (default: the region every view sees its silhouette in)
    #[arg(long, value_name = "XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX", allow_hyphen_values = true)]
    pub(crate) bounds: Option<String>,
    /// Foreground: a pixel value above T (a fraction of the range; default 0.5)
    #[arg(long, value_name = "T", value_parser = number::<f64>)]
    pub(crate) threshold: Option<f64>,
    /// What a view says of a point outside its image or behind it (default keep)
    #[arg(long, value_name = "keep|carve", value_parser = Choices(&["keep", "carve"]), hide_possible_values = true)]
    pub(crate) outside: Option<String>,
    /// Rounds of smoothing that never leave the hull (default 0)
    #[arg(long, value_name = "N", value_parser = number::<u32>)]
    pub(crate) smooth: Option<u32>,
}

impl CarveArgs {
    /// The first of these options given, in the order of the help (for "applies to ... only").
    pub(crate) fn first_given(&self) -> Option<&'static str> {
        [
            ("--resolution", self.resolution.is_some()),
            ("--bounds", self.bounds.is_some()),
            ("--threshold", self.threshold.is_some()),
            ("--outside", self.outside.is_some()),
            ("--smooth", self.smooth.is_some()),
        ]
        .into_iter()
        .find_map(|(name, given)| given.then_some(name))
    }
}

/// `layermesh hull`.
#[derive(clap::Args)]
pub(crate) struct HullArgs {
    /// The rig: calibrated views and their silhouette images
    #[arg(value_name = "RIG.json")]
    pub(crate) rig: String,
    /// The hull written (.obj or .ply)
    #[arg(short = 'o', value_name = "HULL.ply")]
    pub(crate) out: String,
    #[command(flatten)]
    pub(crate) carve: CarveArgs,
    #[command(flatten)]
    pub(crate) common: CommonArgs,
}

/// The hull options (`args` and `threads`) and the silhouette threshold.
pub(crate) fn hull_options(
    args: &CarveArgs,
    threads: usize,
) -> Result<(layermesh::hull::HullOptions, f64), String> {
    use layermesh::hull::{HullOptions, OutsideRule};
    let bounds = match &args.bounds {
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
    let outside = match args.outside.as_deref() {
        None | Some("keep") => OutsideRule::Keep,
        Some("carve") => OutsideRule::Carve,
        Some(o) => return Err(format!("--outside: '{o}' is not 'keep' or 'carve'")),
    };
    let d = HullOptions::default();
    let options = HullOptions {
        resolution: args.resolution.unwrap_or(d.resolution),
        bounds,
        outside,
        smoothing_iterations: args.smooth.unwrap_or(0),
        num_threads: threads,
    };
    let threshold = args.threshold.unwrap_or(0.5);
    Ok((options, threshold))
}

pub(crate) fn hull_cmd(args: &HullArgs) -> Result<(), String> {
    use layermesh::hull::{rig, visual_hull};
    let (rig_path, out) = (&args.rig, &args.out);
    let (options, threshold) = hull_options(&args.carve, args.common.threads)?;
    let start = Instant::now();
    let (_, cameras, silhouettes) =
        rig::load_views(Path::new(rig_path), threshold).map_err(|e| e.to_string())?;
    let load_seconds = start.elapsed().as_secs_f64();
    let bar = Bar::new("hull");
    let progress = |f: f32| bar.report(f);
    let (hull, report) = visual_hull(&cameras, &silhouettes, &options, Some(&progress))
        .map_err(|e| format!("{}; nothing was written", crate::option_flags::message(e)))?;
    mesh::io::save(&hull, Path::new(out)).map_err(|e| e.to_string())?;
    if args.common.output.json {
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
