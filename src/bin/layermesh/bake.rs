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

use crate::args::{Args, Bar, check_mesh_output, check_output_dir, load};
use crate::metro::{metro_json, print_metro_lines};

pub(crate) fn bake_cmd(args: &Args) -> Result<(), String> {
    args.only(&[
        "--json",
        "-o",
        "--size",
        "--width",
        "--height",
        "--param",
        "--gutter",
        "--no-fill",
        "--max-abs-d",
        "--weld",
        "--threads",
    ])?;
    let [pc, pd] = args.positional.as_slice() else {
        return Err("bake takes two meshes CONTROL DETAIL".into());
    };
    let out = args.value("-o").ok_or("bake needs -o DISP.exr or -o DISP.png")?;
    ImageFormat::from_path(Path::new(out)).map_err(|e| e.to_string())?;
    check_output_dir("-o", out)?;
    let size = args.number::<u32>("--size")?.unwrap_or(2048);
    let (width, height) =
        (args.number::<u32>("--width")?.unwrap_or(size), args.number::<u32>("--height")?.unwrap_or(size));
    let gutter = args.number::<f64>("--gutter")?.unwrap_or(2.0);
    let threads = args.number::<usize>("--threads")?.unwrap_or(0);
    let control = load(pc)?;
    let mut detail = load(pd)?;
    if args.has("--weld") {
        detail = detail.weld(0.0).map_err(|e| e.to_string())?.0;
    }
    let start = Instant::now();
    let param = match args.value("--param") {
        Some(p) => Param::load(p).map_err(|e| e.to_string())?,
        None => {
            let options =
                ParamOptions { max_abs_d: args.number::<f64>("--max-abs-d")?, ..Default::default() };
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
        Atlas::generate(&control, &o).map_err(|e| e.to_string())?.0
    };
    let atlas_report = atlas.report(&control, width, height);
    let atlas_seconds = start.elapsed().as_secs_f64();
    let options = BakeOptions {
        gutter_texels: gutter,
        fill_holes: !args.has("--no-fill"),
        max_abs_d: args.number::<f64>("--max-abs-d")?,
        ..Default::default()
    };
    let bar = Bar::new("bake");
    let progress = |f: f32| bar.report(f);
    let start = Instant::now();
    let baked = layermesh::parallel::with_threads(threads, || {
        bake_image(&param, &control, &detail, &atlas, width, height, &options, Some(&progress))
    })
    .and_then(|r| r)
    .map_err(|e| e.to_string())?;
    let bake_seconds = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let image = DisplacementImage { width, height, values: baked.values };
    let written =
        write_displacement(Path::new(out), &image, &atlas, Some(&baked.mask)).map_err(|e| e.to_string())?;
    let write_seconds = start.elapsed().as_secs_f64();
    let r = &baked.report;
    let step = written.quantisation.as_ref().map(|q| q.scale);
    if args.has("--json") {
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

pub(crate) fn rebuild_cmd(args: &Args) -> Result<(), String> {
    args.only(&["--json", "-o", "--level", "--against", "--threads"])?;
    let [pc, pdisp] = args.positional.as_slice() else {
        return Err("rebuild takes CONTROL DISP".into());
    };
    let out = args.value("-o").ok_or("rebuild needs -o OUT.obj")?;
    check_mesh_output("-o", out)?;
    let level = args.number::<u32>("--level")?.ok_or("rebuild needs --level K")?;
    let threads = args.number::<usize>("--threads")?.unwrap_or(0);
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
    let metro = match args.value("--against") {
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
    if args.has("--json") {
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
