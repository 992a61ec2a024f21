//! Visual hull speed (issue 23, "Performance"):
//!
//!   cargo bench --bench hull -- [--size N] [--threads T] [--resolution R]...
//!
//! The silhouettes of smpl_human_man.obj ($LAYERMESH_DATA or ../shared/data) in the paper's six
//! views (`hull::testdata::PAPER_RIG`), N x N pixels (default 1024), rendered with the
//! library's renderer; the hull at each resolution (default 256 and 512), on T threads (default
//! all cores). Printed per run: seconds (carving, surface, reprojection), octree nodes visited
//! per second of carving, the mesh, the worst reprojection IoU, and the process's peak resident
//! memory (VmHWM) after the run. Goals: 1024^2 x 6 at 256 <= 1 s; at 512 <= 4 s and <= 1 GB.

use std::path::PathBuf;
use std::time::Instant;

use layermesh::hull::testdata::{PAPER_RIG, render_silhouettes, rig_around};
use layermesh::hull::{HullOptions, visual_hull};

fn peak_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse::<f64>().ok()))
        })
        .map_or(f64::NAN, |kib| kib / 1024.0)
}

fn main() {
    let raw: Vec<String> = std::env::args().skip(1).collect();
    let value =
        |name: &str| raw.iter().position(|a| a == name).and_then(|i| raw.get(i + 1)).map(String::as_str);
    let size: u32 = value("--size").map_or(1024, |v| v.parse().expect("--size N"));
    let threads: usize = value("--threads").map_or(0, |v| v.parse().expect("--threads T"));
    let mut resolutions: Vec<u32> = raw
        .iter()
        .enumerate()
        .filter(|(_, a)| *a == "--resolution")
        .map(|(i, _)| raw[i + 1].parse().expect("--resolution R"))
        .collect();
    if resolutions.is_empty() {
        resolutions = vec![256, 512];
    }
    let data =
        std::env::var_os("LAYERMESH_DATA").map(PathBuf::from).unwrap_or_else(|| "../shared/data".into());
    let path = data.join("smpl_human_man.obj");
    let body = layermesh::mesh::io::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).0;
    let t = Instant::now();
    let cameras = rig_around(&body, &PAPER_RIG, size, size);
    let silhouettes = render_silhouettes(&body, &cameras, size, size).expect("silhouettes");
    println!(
        "smpl_human_man.obj: {} views of {size} x {size} rendered in {:.3} s (peak {:.0} MiB)",
        cameras.len(),
        t.elapsed().as_secs_f64(),
        peak_mib()
    );
    for resolution in resolutions {
        let options = HullOptions { resolution, num_threads: threads, ..HullOptions::default() };
        let (mesh, r) = visual_hull(&cameras, &silhouettes, &options, None).expect("hull");
        let worst = r.per_view.iter().map(|v| v.reprojection_iou).fold(1.0, f64::min);
        println!(
            "resolution {resolution:4}: {:.3} s (carve {:.3}, surface {:.3}, reprojection {:.3}); grid {:?}, \
             {} occupied, {} nodes visited ({:.3e}/s); {} vertices, {} triangles; worst IoU {worst:.5}; peak {:.0} MiB",
            r.seconds,
            r.carve_seconds,
            r.surface_seconds,
            r.reprojection_seconds,
            r.grid,
            r.voxels_occupied,
            r.voxels_visited,
            r.voxels_visited_per_second(),
            mesh.vertex_count(),
            mesh.triangle_count(),
            peak_mib()
        );
    }
}
