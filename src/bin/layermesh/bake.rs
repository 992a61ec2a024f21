//! `layermesh bake` and `layermesh rebuild`: displacement maps baked over a control mesh, and
//! the surface rebuilt from one.

use std::path::Path;
use std::time::Instant;

use layermesh::displacement::image::{DisplacementImage, ImageFormat, read_displacement, write_displacement};
use layermesh::displacement::{Atlas, AtlasOptions, BakeOptions, bake_image, rebuild_image};
use layermesh::mesh::{self};
use layermesh::metro::MetroOptions;
use layermesh::param::{Param, ParamOptions};
use serde_json::json;

use crate::args::{Bar, CommonArgs, WeldDetailArg, check_mesh_output, check_output_dir, load, number};
use crate::metro::{metro_json, print_metro_lines};

/// `layermesh bake`.
#[derive(clap::Args)]
pub(crate) struct BakeArgs {
    /// The control mesh (its UVs are used when it has them)
    #[arg(value_name = "CONTROL")]
    pub(crate) control: String,
    /// The detail mesh
    #[arg(value_name = "DETAIL")]
    pub(crate) detail: String,
    /// The map written: 32-bit float OpenEXR (.exr) or 16-bit PNG (.png), with a .json sidecar
    #[arg(short = 'o', value_name = "DISP.exr|DISP.png")]
    pub(crate) out: String,
    /// Width and height of the map in texels
    #[arg(long, value_name = "N", default_value_t = 2048, value_parser = number::<u32>)]
    pub(crate) size: u32,
    /// Width of the map (default --size)
    #[arg(long, value_name = "W", value_parser = number::<u32>)]
    pub(crate) width: Option<u32>,
    /// Height of the map (default --size)
    #[arg(long, value_name = "H", value_parser = number::<u32>)]
    pub(crate) height: Option<u32>,
    /// Load DETAIL's parameterisation instead of building it
    #[arg(long, value_name = "P.lmp")]
    pub(crate) param: Option<String>,
    /// Gutter of a generated atlas, in texels
    #[arg(long, value_name = "G", default_value_t = 2.0, value_parser = number::<f64>)]
    pub(crate) gutter: f64,
    /// Leave holes unfilled
    #[arg(long)]
    pub(crate) no_fill: bool,
    /// Envelope of the parameterisation (default CONTROL's bbox diagonal)
    #[arg(long, value_name = "X", value_parser = number::<f64>)]
    pub(crate) max_abs_d: Option<f64>,
    #[command(flatten)]
    pub(crate) welding: WeldDetailArg,
    #[command(flatten)]
    pub(crate) common: CommonArgs,
}

pub(crate) fn bake_cmd(args: &BakeArgs) -> Result<(), String> {
    let (pc, pd, out) = (&args.control, &args.detail, &args.out);
    ImageFormat::from_path(Path::new(out)).map_err(|e| e.to_string())?;
    check_output_dir("-o", out)?;
    let size = args.size;
    let (width, height) = (args.width.unwrap_or(size), args.height.unwrap_or(size));
    let gutter = args.gutter;
    let threads = args.common.threads;
    let control = load(pc)?;
    let detail = args.welding.apply(load(pd)?)?;
    let start = Instant::now();
    let param = match &args.param {
        Some(p) => Param::load(p).map_err(|e| e.to_string())?,
        None => {
            let options = ParamOptions { max_abs_d: args.max_abs_d, ..Default::default() };
            let bar = Bar::new("param");
            let progress = |f: f32| bar.report(f);
            layermesh::parallel::with_threads(threads, || {
                Param::build(&control, &detail, &options, Some(&progress))
            })
            .and_then(|r| r)
            .map_err(|e| e.to_string())?
            .0
        }
    };
    let param_seconds = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let given = control.uvs().is_some();
    let atlas = if given {
        Atlas::from_mesh_uvs(&control).map_err(|e| format!("{pc}: {e}"))?
    } else {
        let o = AtlasOptions { width, height, gutter_texels: gutter };
        Atlas::generate(&control, &o).map_err(crate::option_flags::message)?.0
    };
    let atlas_report = atlas.report(&control, width, height);
    let atlas_seconds = start.elapsed().as_secs_f64();
    let options = BakeOptions {
        gutter_texels: gutter,
        fill_holes: !args.no_fill,
        max_abs_d: args.max_abs_d,
        ..Default::default()
    };
    let bar = Bar::new("bake");
    let progress = |f: f32| bar.report(f);
    let start = Instant::now();
    let baked = layermesh::parallel::with_threads(threads, || {
        bake_image(&param, &control, &detail, &atlas, width, height, &options, Some(&progress))
    })
    .and_then(|r| r)
    .map_err(crate::option_flags::message)?;
    let bake_seconds = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let image = DisplacementImage { width, height, values: baked.values };
    let written =
        write_displacement(Path::new(out), &image, &atlas, Some(&baked.mask)).map_err(|e| e.to_string())?;
    let write_seconds = start.elapsed().as_secs_f64();
    let r = &baked.report;
    let step = written.quantisation.as_ref().map(|q| q.scale);
    if args.common.output.json {
        let v = json!({
            "control": pc, "detail": pd, "output": out,
            "sidecar": written.sidecar_path.display().to_string(),
            "width": width, "height": height,
            "atlas": if given { "given" } else { "generated" },
            "charts": atlas_report.charts,
            "utilisation": atlas_report.utilisation,
            "coverage_fraction": r.coverage_fraction(),
            "chart_texels": r.samples,
            "gutter_texels": r.gutter,
            "covered_texels": r.covered,
            "fold_texels": r.fold,
            "filled_texels": r.filled(),
            "ray_filled_texels": r.ray_filled,
            "diffused_texels": r.diffused,
            "unfilled_texels": r.unfilled,
            "empty_texels": r.empty,
            "min_d": r.min_d, "max_d": r.max_d,
            "quantisation_step": step,
            "image_bytes": written.image_bytes,
            "sidecar_bytes": written.sidecar_bytes,
            "seconds": { "param": param_seconds, "atlas": atlas_seconds, "bake": bake_seconds, "write": write_seconds },
        });
        println!("{v}");
    } else {
        println!("bake {pd} over {pc} -> {out} ({width} x {height}, {bake_seconds:.3} s)");
        println!(
            "  atlas       {} ({} charts, utilisation {:.3})",
            if given { "the control's UVs" } else { "generated" },
            atlas_report.charts,
            atlas_report.utilisation
        );
        println!(
            "  texels      {} in charts ({} gutter), covered {:.4}, fold {}, filled {} ({} by the normal line, {} diffused), unfilled {}",
            r.samples,
            r.gutter,
            r.coverage_fraction(),
            r.fold,
            r.filled(),
            r.ray_filled,
            r.diffused,
            r.unfilled
        );
        println!("  d           {:.6e} .. {:.6e}", r.min_d, r.max_d);
        match step {
            Some(q) => println!("  png16       quantisation step {q:.4e}, {} bytes", written.image_bytes),
            None => println!("  exr         32-bit float, {} bytes", written.image_bytes),
        }
        println!("  sidecar     {}", written.sidecar_path.display());
    }
    Ok(())
}

/// `layermesh rebuild`.
#[derive(clap::Args)]
pub(crate) struct RebuildArgs {
    /// The control mesh (may be deformed: same topology)
    #[arg(value_name = "CONTROL")]
    pub(crate) control: String,
    /// The map bake wrote (either format, with its sidecar)
    #[arg(value_name = "DISP")]
    pub(crate) displacement: String,
    /// Subdivision level (0..6)
    #[arg(long, value_name = "K", value_parser = number::<u32>)]
    pub(crate) level: u32,
    /// The mesh written (.obj or .ply)
    #[arg(short = 'o', value_name = "OUT.obj")]
    pub(crate) out: String,
    /// Measure the result with metro against SCAN (SCAN as A)
    #[arg(long, value_name = "SCAN")]
    pub(crate) against: Option<String>,
    #[command(flatten)]
    pub(crate) common: CommonArgs,
}

pub(crate) fn rebuild_cmd(args: &RebuildArgs) -> Result<(), String> {
    let (pc, pdisp, out) = (&args.control, &args.displacement, &args.out);
    check_mesh_output("-o", out)?;
    let level = args.level;
    let threads = args.common.threads;
    let control = load(pc)?;
    let read = read_displacement(Path::new(pdisp)).map_err(|e| e.to_string())?;
    let atlas = Atlas::from_corner_uvs(&control, read.uvs).map_err(|e| format!("{pdisp}: {e}"))?;
    let start = Instant::now();
    let img = &read.image;
    let mesh = layermesh::parallel::with_threads(threads, || {
        rebuild_image(&control, &atlas, &img.values, img.width, img.height, level)
    })
    .and_then(|r| r)
    .map_err(|e| e.to_string())?;
    let seconds = start.elapsed().as_secs_f64();
    mesh::io::save(&mesh, Path::new(out)).map_err(|e| e.to_string())?;
    let metro = match &args.against {
        Some(scan_path) => {
            let scan = load(scan_path)?;
            let start = Instant::now();
            let r = layermesh::parallel::with_threads(threads, || {
                layermesh::metro::metro(&scan, &mesh, &MetroOptions::default(), None)
            })
            .and_then(|r| r)
            .map_err(|e| e.to_string())?;
            Some((scan_path, r, start.elapsed().as_secs_f64()))
        }
        None => None,
    };
    if args.common.output.json {
        let v = json!({
            "control": pc, "displacement": pdisp, "output": out, "level": level,
            "width": img.width, "height": img.height,
            "triangles": mesh.triangle_count(), "vertices": mesh.vertex_count(),
            "seconds": seconds,
            "metro": metro.as_ref().map(|(a, r, s)| metro_json(a, out, r, *s)),
        });
        println!("{v}");
    } else {
        println!(
            "rebuild {pc} + {pdisp} level {level} -> {out}: {} triangles, {} vertices ({seconds:.3} s)",
            mesh.triangle_count(),
            mesh.vertex_count()
        );
        if let Some((a, r, _)) = &metro {
            println!("  metro against {a}:");
            print_metro_lines(r, "  ");
        }
    }
    Ok(())
}
