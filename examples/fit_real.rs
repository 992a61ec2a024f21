//! The real fits of the fitting issue, reproducible: writes OBJ files and prints a table.
//!
//! (a) horse.ply: a 2,500-triangle control mesh (plain QEM), rotated 30 degrees, moved 20 % of
//!     the diagonal, scaled 15 % and bent, is fitted back onto the scan.
//! (b) CesiumMan.glb (welded; its mesh in the bind pose) is fitted onto smpl_human_man.obj with
//!     the similarity pre-alignment from five landmarks (head top, hand tips, toe tips, found
//!     as extreme points of each mesh; written to `cesium_smpl_landmarks.txt` for the CLI, in
//!     the vertex numbering of the file as read).
//!
//! Usage: cargo run --release --example fit_real [DATA_DIR [OUT_DIR]]
//! (defaults: ../shared/data or $LAYERMESH_DATA, and target/fit-real).

use std::path::{Path, PathBuf};

use glam::{DQuat, DVec3, Vec3};
use layermesh::Mesh;
use layermesh::fit::{FitData, FitOptions, FitReport, Landmark, fit};
use layermesh::mesh::io::{load, save};
use layermesh::simplify::{SimplifyOptions, injective};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let data_dir = args.get(1).map(PathBuf::from).unwrap_or_else(|| {
        std::env::var_os("LAYERMESH_DATA").map(PathBuf::from).unwrap_or_else(|| "../shared/data".into())
    });
    let out = args.get(2).map(PathBuf::from).unwrap_or_else(|| "target/fit-real".into());
    std::fs::create_dir_all(&out)?;
    horse(&data_dir, &out)?;
    cesium_to_smpl(&data_dir, &out)?;
    Ok(())
}

fn horse(data: &Path, out: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let (scan, _) = load(&data.join("horse.ply"))?;
    let qem = SimplifyOptions {
        target_triangles: Some(2500),
        injective: false,
        metro: None,
        fold_samples: 0,
        ..Default::default()
    };
    let (control, _, _) = injective(&scan, &qem, None)?;
    let diag = scan.bbox_diagonal();
    let rest: Vec<DVec3> = control.positions().iter().map(|p| p.as_dvec3()).collect();
    let c = rest.iter().sum::<DVec3>() / rest.len() as f64;
    let rot = DQuat::from_axis_angle(DVec3::new(0.3, 1.0, 0.2).normalize(), 30f64.to_radians());
    let moved: Vec<Vec3> = rest
        .iter()
        .map(|&p| {
            let q = (p - c) / diag * 6.0;
            let bent = p + 0.02
                * diag
                * DVec3::new((q.y * 1.3 + 0.4).sin(), (q.z * 1.7).sin(), (q.x * 1.1 + 1.0).cos());
            (c + 1.15 * (rot * (bent - c)) + 0.2 * diag * DVec3::new(0.6, 0.5, -0.6)).as_vec3()
        })
        .collect();
    let template = Mesh::new(moved, control.triangles().to_vec())?;
    save(&control, &out.join("horse_control.obj"))?;
    save(&template, &out.join("horse_template_misaligned.obj"))?;
    let (fitted, report) = fit(&template, &FitData::from_mesh(&scan), &FitOptions::default(), None)?;
    save(&fitted, &out.join("horse_fitted.obj"))?;
    let vertex_rms =
        (fitted.positions().iter().zip(&rest).map(|(p, q)| p.as_dvec3().distance_squared(*q)).sum::<f64>()
            / rest.len() as f64)
            .sqrt();
    println!("(a) horse: {} vertices, {} triangles", template.vertex_count(), template.triangle_count());
    print_report(&report, diag);
    println!(
        "    vertex RMS distance from the unperturbed control mesh: {:.3e} of the diagonal",
        vertex_rms / diag
    );
    let control_metro =
        layermesh::metro::metro(&control, &scan, &FitOptions::default().metro.unwrap(), None)?;
    println!(
        "    (the unperturbed control mesh itself: Metro mean {:.3e} / {:.3e})",
        control_metro.forward.mean / diag,
        control_metro.backward.mean / diag
    );
    Ok(())
}

fn cesium_to_smpl(data: &Path, out: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let (model, _) = load(&data.join("CesiumMan.glb"))?;
    let (model, weld) = model.weld(0.0)?;
    let (scan, _) = load(&data.join("smpl_human_man.obj"))?;
    let diag = scan.bbox_diagonal();
    let landmarks = landmarks(&model, &scan);
    // For the CLI (`--weld-template` numbers TEMPLATE as read): each welded vertex's first
    // vertex in the file.
    let mut text = String::from("# CesiumMan.glb vertex (as read) -> smpl_human_man.obj position\n");
    for l in &landmarks {
        let as_read =
            weld.remap.iter().position(|&w| w == l.vertex).expect("every welded vertex has a source");
        text += &format!("{as_read} {} {} {}\n", l.target.x, l.target.y, l.target.z);
    }
    std::fs::write(out.join("cesium_smpl_landmarks.txt"), text)?;
    let options = FitOptions { landmarks, ..Default::default() };
    let (fitted, report) = fit(&model, &FitData::from_mesh(&scan), &options, None)?;
    save(&model, &out.join("cesium_welded.obj"))?;
    save(&fitted, &out.join("cesium_fitted_to_smpl.obj"))?;
    println!(
        "(b) CesiumMan -> SMPL: {} vertices ({} merged by welding), {} triangles",
        model.vertex_count(),
        weld.merged_vertices,
        model.triangle_count()
    );
    print_report(&report, diag);
    Ok(())
}

/// Head top, right and left hand tips, right and left toe tips. CesiumMan (Y-up after its
/// node transform) faces +x with its arms along z; SMPL faces +z with its arms along x.
fn landmarks(model: &Mesh, scan: &Mesh) -> Vec<Landmark> {
    let extreme = |m: &Mesh, key: &dyn Fn(Vec3) -> f32| {
        (0..m.vertex_count())
            .max_by(|&a, &b| key(m.positions()[a]).total_cmp(&key(m.positions()[b])))
            .unwrap()
    };
    let low = |v: Vec3| if v.y < 0.05 { 1.0 } else { -1e9 };
    // The model's right is +z, the scan's right is -x.
    let model_points = [
        extreme(model, &|v| v.y),
        extreme(model, &|v| v.z),
        extreme(model, &|v| -v.z),
        extreme(model, &|v| low(v) * 1.0 + if v.z > 0.0 { v.x } else { -1e9 }),
        extreme(model, &|v| low(v) * 1.0 + if v.z < 0.0 { v.x } else { -1e9 }),
    ];
    let scan_points = [
        extreme(scan, &|v| v.y),
        extreme(scan, &|v| -v.x),
        extreme(scan, &|v| v.x),
        extreme(scan, &|v| low(v) * 1.0 + if v.x < 0.0 { v.z } else { -1e9 }),
        extreme(scan, &|v| low(v) * 1.0 + if v.x > 0.0 { v.z } else { -1e9 }),
    ];
    model_points
        .iter()
        .zip(&scan_points)
        .map(|(&m, &s)| Landmark { vertex: m as u32, target: scan.positions()[s].as_dvec3() })
        .collect()
}

fn print_report(r: &FitReport, diag: f64) {
    let m = r.metro.expect("metro is on by default");
    println!(
        "    converged {} in {} iterations ({} levels), {:.2} s; pre-alignment scale {:.3}, rotation {:.1} deg",
        r.converged,
        r.iterations,
        r.levels,
        r.seconds,
        r.prealign.scale,
        r.prealign.angle_degrees()
    );
    println!(
        "    Metro mean fitted->scan {:.3e}, scan->fitted {:.3e}, RMS {:.3e} / {:.3e}, Hausdorff {:.3e} (of the scan's diagonal)",
        m.forward.mean / diag,
        m.backward.mean / diag,
        m.forward.rms / diag,
        m.backward.rms / diag,
        m.hausdorff / diag
    );
    println!(
        "    drift RMS {:.3e} (alpha {:.3e}, beta {:.3e}, h {:.3e}), median {:.3e}, landmark RMS {:.3e}, matched {}",
        r.drift.rms,
        r.drift.alpha_rms,
        r.drift.beta_rms,
        r.drift.h_rms,
        r.drift.median,
        r.landmark_rms / diag,
        r.matched_vertices
    );
}
