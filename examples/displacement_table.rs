//! Prints the docs/displacement.md tables (issue 5): the error of the surface rebuilt from a
//! displacement map against the scan, by subdivision level and map size (the paper's Figure
//! 11), and the bytes of scan vs control mesh + 16-bit PNG map (the paper's 935 KB -> 34 KB).
//!
//!     cargo run --release --example displacement_table [-- SCAN...]
//!
//! Per scan (default horse.ply and nefertiti-lowres.obj in $LAYERMESH_DATA or ../shared/data):
//! the control is `simplify::injective` to 1 % of the scan's triangles; the scan's vertices
//! are parameterised over it; maps of 512, 1024 and 2048 texels a side over a generated atlas
//! and per-face arrays are baked; the surface is rebuilt at levels 0-4 and measured with
//! `metro::metro(scan, rebuilt)` (default options; figures relative to the scan's bbox
//! diagonal; mean and RMS over both directions' samples, max = Hausdorff). The PNG figures are
//! the map as written by `write_displacement` (16-bit, scale/offset over the chart texels).

use std::path::PathBuf;

use layermesh::Mesh;
use layermesh::displacement::image::{DisplacementImage, write_displacement};
use layermesh::displacement::{
    Atlas, AtlasOptions, BakeOptions, bake_faces, bake_image, rebuild_faces, rebuild_image,
};
use layermesh::mesh::io;
use layermesh::metro::{MetroOptions, MetroReport, metro};
use layermesh::param::{Param, ParamOptions};
use layermesh::simplify::{SimplifyOptions, injective};

const LEVELS: [u32; 5] = [0, 1, 2, 3, 4];
const SIZES: [u32; 3] = [512, 1024, 2048];

/// Mean and RMS over both directions' samples, and the Hausdorff distance, relative.
fn figures(m: &MetroReport) -> (f64, f64, f64) {
    let (f, b) = (&m.forward, &m.backward);
    let n = (f.samples + b.samples) as f64;
    let mean = (f.mean * f.samples as f64 + b.mean * b.samples as f64) / n;
    let rms = ((f.rms * f.rms * f.samples as f64 + b.rms * b.rms * b.samples as f64) / n).sqrt();
    (mean / m.diagonal, rms / m.diagonal, m.hausdorff / m.diagonal)
}

fn file_bytes(mesh: &Mesh, dir: &std::path::Path, name: &str) -> u64 {
    let path = dir.join(name);
    io::save(mesh, &path).expect("save");
    std::fs::metadata(&path).expect("size").len()
}

fn main() {
    let data = std::env::var_os("LAYERMESH_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    let args: Vec<PathBuf> = std::env::args().skip(1).map(PathBuf::from).collect();
    let scans =
        if args.is_empty() { vec![data.join("horse.ply"), data.join("nefertiti-lowres.obj")] } else { args };
    let tmp = std::env::temp_dir().join(format!("layermesh-displacement-table-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).expect("temp dir");
    let mut sizes = Vec::new();
    println!(
        "| scan (control) | map | level 0 | level 1 | level 2 | level 3 | level 4 | bake s | utilisation | coverage / fold / filled texels |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for path in &scans {
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let (scan, _) = io::load(path).expect("scan");
        let target = scan.triangle_count() / 100;
        let o = SimplifyOptions {
            target_triangles: Some(target),
            metro: None,
            fold_samples: 0,
            ..Default::default()
        };
        let (control, _, _) = injective(&scan, &o, None).expect("simplify");
        let (param, _) = Param::build(&control, &scan, &ParamOptions::default(), None).expect("param");
        let mo = MetroOptions::default();
        let label = format!("{name} ({} tri)", control.triangle_count());
        // Both meshes as binary PLY (f32 positions, u32 indices), so the sizes compare.
        let scan_ply = file_bytes(&scan, &tmp, "scan.ply");
        let control_ply = file_bytes(&control, &tmp, "control.ply");
        for size in SIZES {
            let (atlas, ar) =
                Atlas::generate(&control, &AtlasOptions { width: size, height: size, ..Default::default() })
                    .expect("atlas");
            let s = std::time::Instant::now();
            let baked =
                bake_image(&param, &control, &scan, &atlas, size, size, &BakeOptions::default(), None)
                    .expect("bake");
            let bake_s = s.elapsed().as_secs_f64();
            let image = DisplacementImage { width: size, height: size, values: baked.values.clone() };
            let png = tmp.join(format!("disp{size}.png"));
            let written = write_displacement(&png, &image, &atlas, Some(&baked.mask)).expect("png");
            let mut cells = Vec::new();
            let mut means = Vec::new();
            for level in LEVELS {
                let rebuilt =
                    rebuild_image(&control, &atlas, &baked.values, size, size, level).expect("rebuild");
                let (mean, rms, max) = figures(&metro(&scan, &rebuilt, &mo, None).expect("metro"));
                cells.push(format!("{mean:.2e} / {rms:.2e} / {max:.2e}"));
                means.push(format!("{mean:.2e}"));
            }
            let step = written.quantisation.as_ref().map(|q| q.scale).unwrap_or(0.0);
            sizes.push(format!(
                "| {label} | {size}^2 | {scan_ply} | {control_ply} | {} | {} | {:.1}x | {} | {step:.3e} ({:.1e}) |",
                written.image_bytes,
                written.sidecar_bytes,
                scan_ply as f64 / (control_ply + written.image_bytes) as f64,
                means.join(" / "),
                step / scan.bbox_diagonal()
            ));
            let r = &baked.report;
            println!(
                "| {label} | {size}^2 | {} | {bake_s:.2} | {:.3} | {:.4} / {} / {} |",
                cells.join(" | "),
                ar.utilisation,
                r.coverage_fraction(),
                r.fold,
                r.filled()
            );
        }
        let mut cells = Vec::new();
        for level in LEVELS {
            let faces = bake_faces(&param, &control, &scan, level, &BakeOptions::default(), None)
                .expect("bake faces");
            let rebuilt = rebuild_faces(&control, &faces.values, level).expect("rebuild");
            let (mean, rms, max) = figures(&metro(&scan, &rebuilt, &mo, None).expect("metro"));
            cells.push(format!("{mean:.2e} / {rms:.2e} / {max:.2e}"));
        }
        println!("| {label} | per-face | {} | | | |", cells.join(" | "));
    }
    println!();
    println!(
        "| scan (control) | PNG-16 map | scan PLY bytes | control PLY bytes | PNG bytes | atlas sidecar bytes | scan / (control + PNG) | Metro mean (diag) at levels 0 / 1 / 2 / 3 / 4 | quantisation step (of diag) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for row in sizes {
        println!("{row}");
    }
    let _ = std::fs::remove_dir_all(&tmp);
}
