//! The paper's multiple-view experiment (section 4, Figure 13), measured on our data: the
//! silhouettes of smpl_human_man.obj (the "true" body) in the paper's six-camera studio
//! (`hull::testdata::PAPER_RIG`, 1024 x 1024), the visual hull, then CesiumMan.glb posed by its
//! skeleton and fitted to the hull, as the pipeline's template path does. Each fit is measured
//! against the true body and against the hull (Metro both ways, relative to the body's
//! diagonal): the shape-constrained fit (the pipeline's), closest-point matching, and both with
//! the shape term almost off, to show what the shape constraints do where the hull is ambiguous.
//! Writes the hull, the fitted models, their pictures and the front silhouette to OUT_DIR; with `--pipeline`,
//! also runs the whole pipeline (hull as the scan, CesiumMan, the CMU clip) into OUT_DIR/pipeline
//! for its pictures (control, animation frames). The views are also written as a rig file,
//! OUT_DIR/rig/rig.json with its PNGs, the input of `layermesh pipeline --views`; `--rig-only`
//! stops there.
//!
//! Usage: cargo run --release --example hull_experiment [DATA_DIR [OUT_DIR]] [--pipeline] [--rig-only]
//! (defaults: ../shared/data or $LAYERMESH_DATA, and target/hull-experiment).

use std::path::PathBuf;
use std::time::Instant;

use glam::DVec3;
use layermesh::Mesh;
use layermesh::fit::{FitData, FitOptions, Matching, PreAlign, fit, pose_to_data};
use layermesh::hull::testdata::{PAPER_RIG, render_silhouettes, rig_around};
use layermesh::hull::{HullOptions, visual_hull};
use layermesh::mesh::io::{load, save};
use layermesh::metro::{MetroOptions, MetroReport, metro};
use layermesh::pipeline::{self, Inputs, PipelineOptions};
use layermesh::render::{View, render};

/// One line of the table: mean / RMS both ways and the Hausdorff distance, of the diagonal.
fn figures(m: &MetroReport, diagonal: f64) -> String {
    format!(
        "{:.2e} / {:.2e} | {:.2e} / {:.2e} | {:.2e}",
        m.forward.mean / diagonal,
        m.backward.mean / diagonal,
        m.forward.rms / diagonal,
        m.backward.rms / diagonal,
        m.hausdorff / diagonal
    )
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    let run_pipeline = std::env::args().any(|a| a == "--pipeline");
    let rig_only = std::env::args().any(|a| a == "--rig-only");
    let data = args.first().map(PathBuf::from).unwrap_or_else(|| {
        std::env::var_os("LAYERMESH_DATA").map(PathBuf::from).unwrap_or_else(|| "../shared/data".into())
    });
    let out = args.get(1).map(PathBuf::from).unwrap_or_else(|| "target/hull-experiment".into());
    std::fs::create_dir_all(&out)?;

    let (body, _) = load(&data.join("smpl_human_man.obj"))?;
    let template = pipeline::load_template(&data.join("CesiumMan.glb"))?;
    let diagonal = body.bbox_diagonal();
    let metro_options = MetroOptions { face_samples: Some(200_000), ..Default::default() };
    let measure = |a: &Mesh, b: &Mesh| metro(a, b, &metro_options, None);

    // The views and the hull (default options: resolution 256, voxels seen by no camera kept).
    let size = 1024;
    let cameras = rig_around(&body, &PAPER_RIG, size, size);
    let silhouettes = render_silhouettes(&body, &cameras, size, size)?;
    std::fs::create_dir_all(out.join("rig"))?;
    let rig = layermesh::hull::rig::write_rig(&out.join("rig"), &cameras, &silhouettes)?;
    println!("rig: {}", rig.display());
    if rig_only {
        return Ok(());
    }
    let t = Instant::now();
    let (hull, report) = visual_hull(&cameras, &silhouettes, &HullOptions::default(), None)?;
    let worst_iou = report.per_view.iter().map(|v| v.reprojection_iou).fold(1.0, f64::min);
    println!(
        "hull: {} views of {size} x {size}, resolution {}, {} triangles, worst reprojection IoU {worst_iou:.4}, {:.2} s",
        report.views,
        report.resolution,
        hull.triangle_count(),
        t.elapsed().as_secs_f64()
    );
    save(&hull, &out.join("hull.ply"))?;
    render(&hull, None, &View::default(), 480, 480)?.save_png(&out.join("hull.png"))?;
    render(&body, None, &View::default(), 480, 480)?.save_png(&out.join("body.png"))?;
    let front = &silhouettes[2];
    let picture = layermesh::render::Image {
        width: front.width,
        height: front.height,
        pixels: front.mask.iter().map(|&m| if m != 0 { [255; 3] } else { [0; 3] }).collect(),
    };
    picture.save_png(&out.join("silhouette_front.png"))?;

    println!(
        "\nMetro against the true body (first: the row's mesh -> body; relative to the body's diagonal {diagonal:.3})"
    );
    println!("| model | mean -> / <- | RMS -> / <- | Hausdorff |");
    println!("|---|---|---|---|");
    println!("| visual hull | {} |", figures(&measure(&hull, &body)?, diagonal));

    // The template as the pipeline poses it: welded (glTF splits vertices at UV seams), then
    // posed by its skeleton onto the hull's points.
    let (welded, weld) = template.mesh.weld(0.0)?;
    let mesh = Mesh::new(welded.positions().to_vec(), welded.triangles().to_vec())?;
    let weights = template.weights.select(&weld.first_members());
    let points: Vec<DVec3> = hull.positions().iter().map(|v| v.as_dvec3()).collect();
    let (posed, _, _) = pose_to_data(&mesh, &template.skeleton, &weights, &points, &Default::default())?;
    println!("| CesiumMan posed, not fitted | {} |", figures(&measure(&posed, &body)?, diagonal));

    let pipeline_fit = FitOptions {
        prealign: PreAlign::None,
        initial_sigma: Some(0.03 * hull.bbox_diagonal()),
        metro: None,
        ..Default::default()
    };
    let weak_shape = FitOptions { shape_weight: 1e-3, anneal_shape_weight: false, ..pipeline_fit.clone() };
    let variants = [
        ("fitted: shape-constrained RPM (the pipeline's)", "fit_rpm_shape.obj", pipeline_fit.clone()),
        (
            "fitted: closest point, shape-constrained",
            "fit_closest_shape.obj",
            FitOptions { matching: Matching::ClosestPoint, ..pipeline_fit.clone() },
        ),
        ("fitted: RPM, shape weight 1e-3", "fit_rpm_weak.obj", weak_shape.clone()),
        (
            "fitted: closest point, shape weight 1e-3",
            "fit_closest_weak.obj",
            FitOptions { matching: Matching::ClosestPoint, ..weak_shape },
        ),
    ];
    let mut against_hull = Vec::new();
    for (name, file, options) in &variants {
        let t = Instant::now();
        let (fitted, f) = fit(&posed, &FitData::from_mesh(&hull), options, None)?;
        let seconds = t.elapsed().as_secs_f64();
        save(&fitted, &out.join(file))?;
        let picture = render(&fitted, None, &View::default(), 480, 480)?;
        picture.save_png(&out.join(file.replace(".obj", ".png")))?;
        println!("| {name} | {} |", figures(&measure(&fitted, &body)?, diagonal));
        against_hull.push((name, measure(&fitted, &hull)?, f.iterations, f.converged, seconds));
    }
    println!("\nThe fits against the hull they were fitted to (first: fitted -> hull)");
    println!("| model | mean -> / <- | RMS -> / <- | Hausdorff | iterations (converged) | seconds |");
    println!("|---|---|---|---|---|---|");
    for (name, m, iterations, converged, seconds) in &against_hull {
        println!("| {name} | {} | {iterations} ({converged}) | {seconds:.1} |", figures(m, diagonal));
    }

    // The same four fits onto the true body itself (the template path on a scan), posed the
    // same way: what the matching does where the data is exact.
    let points: Vec<DVec3> = body.positions().iter().map(|v| v.as_dvec3()).collect();
    let (posed_on_body, _, _) =
        pose_to_data(&mesh, &template.skeleton, &weights, &points, &Default::default())?;
    println!("\nThe same fits onto the true body itself (first: fitted -> body)");
    println!("| model | mean -> / <- | RMS -> / <- | Hausdorff |");
    println!("|---|---|---|---|");
    for (name, file, options) in &variants {
        let options = FitOptions { initial_sigma: Some(0.03 * diagonal), ..options.clone() };
        let (fitted, _) = fit(&posed_on_body, &FitData::from_mesh(&body), &options, None)?;
        let file = file.replace("fit_", "body_fit_");
        save(&fitted, &out.join(&file))?;
        render(&fitted, None, &View::default(), 480, 480)?
            .save_png(&out.join(file.replace(".obj", ".png")))?;
        println!("| {name} | {} |", figures(&measure(&fitted, &body)?, diagonal));
    }

    if run_pipeline {
        let motion = pipeline::load_motion(&data.join("cmu_01_01.bvh"))?;
        let inputs = Inputs {
            scan: &hull,
            scan_name: "visual hull of smpl_human_man.obj (6 views)",
            scan_bytes: None,
            template: Some(&template),
            motion: Some(&motion),
        };
        let t = Instant::now();
        let r = pipeline::run(&inputs, &PipelineOptions::default(), &out.join("pipeline"), None)?;
        println!(
            "\npipeline on the hull: {:.1} s, pictures in {}",
            t.elapsed().as_secs_f64(),
            r.out_dir.display()
        );
    }
    Ok(())
}
