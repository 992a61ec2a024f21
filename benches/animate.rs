//! Animation frame times (issue 7, "Performance"):
//!
//!   cargo bench --bench animate -- [--faces N] [--level L] [--exact-faces M] [--frames F]
//!
//! The model is CesiumMan (skeleton, weights, walk cycle) from $LAYERMESH_DATA or
//! ../shared/data. Its welded mesh after two flat midpoint subdivisions is the "scan"; the
//! control mesh is that scan simplified (`simplify::injective`, `injective: false`) to N
//! triangles (default 2500), weighted by the nearest model vertex, and the scan is baked over
//! it into a 1024^2 map. Timed per frame, median (min-max) over F frames (default 240, the
//! walk cycle looped), on 1 and on 2 threads:
//! - skin the control mesh (linear blend), then rebuild level L (default 3) from the map on it
//!   (`LayeredModel::frame`): goal <= 4 ms; beside it the peer way of moving the same dense
//!   surface, linear-blend skinning of all its vertices with weights blended through the
//!   parameterisation (what a viewer does with the exported detail mesh), and the ratio;
//! - the exact rebuild through the parameterisation of a detail of about 100K vertices (the
//!   level-L rebuild over a control of M triangles, default 3125, parameterised over it):
//!   skin + eq 6 per detail vertex, goal <= 10 ms.

use std::time::Instant;

use layermesh::displacement::{Atlas, AtlasOptions, BakeOptions, bake_image, rebuild_image};
use layermesh::param::{Param, ParamOptions};
use layermesh::skin::{Detail, LayeredModel, Skinning, read_gltf_model, skin_positions};
use layermesh::spatial::nearest_indices;

mod common;
use common::{number_flag as flag, plain_qem as control_of, subdivided};

/// Median, min and max milliseconds of f over `frames` calls (frame index passed).
fn per_frame(frames: usize, mut f: impl FnMut(usize)) -> (f64, f64, f64) {
    let mut t: Vec<f64> = (0..frames)
        .map(|i| {
            let s = Instant::now();
            f(i);
            1000.0 * s.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    (t[t.len() / 2], t[0], t[t.len() - 1])
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("thread pool")
}

fn main() {
    let raw: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let (faces, level, exact_faces, frames) = (
        flag(&raw, "--faces", 2500),
        flag(&raw, "--level", 3) as u32,
        flag(&raw, "--exact-faces", 3125),
        flag(&raw, "--frames", 240),
    );
    let data = common::data_dir();
    let bytes = std::fs::read(data.join("CesiumMan.glb")).expect("CesiumMan.glb");
    let model = read_gltf_model(&bytes, "CesiumMan.glb", None).expect("read the model");
    let (welded, report) = model.mesh.weld(0.0).expect("weld");
    let welded_weights = model.weights.select(&report.first_members());
    let clip = &model.clips[0];
    let pose = |i: usize| &clip.frames[i % clip.frames.len()];
    let scan = subdivided(&welded, 2);

    // 1. Skin + level-L rebuild from the map.
    let control = control_of(&scan, faces);
    let weights = welded_weights.select(&nearest_indices(welded.positions(), control.positions()));
    let (param, _) = Param::build(&control, &scan, &ParamOptions::default(), None).expect("param");
    let ao = AtlasOptions { width: 1024, height: 1024, ..Default::default() };
    let (atlas, _) = Atlas::generate(&control, &ao).expect("atlas");
    let baked =
        bake_image(&param, &control, &scan, &atlas, 1024, 1024, &BakeOptions::default(), None).expect("bake");
    let detail =
        Detail::from_image(&control, &atlas, &baked.values, 1024, 1024, level).expect("level-L detail");
    let detail_weights = detail.weights(&weights).expect("detail weights");
    let layered = LayeredModel::new(model.skeleton.clone(), control.clone(), weights, Skinning::LinearBlend)
        .expect("layered model")
        .with_detail(detail.clone())
        .expect("detail");
    let detail_rest = detail.positions(&control).expect("rest detail");
    println!(
        "CesiumMan: scan {} triangles; control {} triangles ({} vertices); level {level}: {} triangles, {} vertices; {} frames of the walk",
        scan.triangle_count(),
        control.triangle_count(),
        control.vertex_count(),
        detail.triangles().len(),
        detail.vertex_count(),
        frames
    );
    for threads in [1, 2] {
        pool(threads).install(|| {
            let (m, lo, hi) = per_frame(frames, |i| drop(layered.frame(pose(i)).expect("frame")));
            let (c, _, _) = per_frame(frames, |i| drop(layered.pose_control(pose(i)).expect("skin")));
            let (p, plo, phi) = per_frame(frames, |i| {
                drop(skin_positions(&model.skeleton, &detail_weights, &detail_rest, pose(i), Skinning::LinearBlend).expect("lbs"))
            });
            println!(
                "{threads} thread(s): skin control + rebuild level {level}: {m:.3} ms ({lo:.3}-{hi:.3}), of which skinning {c:.3} ms  [goal <= 4 ms: {}]; \
                 peer LBS of all {} detail vertices {p:.3} ms ({plo:.3}-{phi:.3}); ratio peer/ours {:.2}",
                if m <= 4.0 { "met" } else { "NOT met" },
                detail.vertex_count(),
                p / m
            );
        });
    }

    // 2. The exact rebuild of a ~100K-vertex detail through its parameterisation.
    let control_b = control_of(&scan, exact_faces);
    let (param_b0, _) = Param::build(&control_b, &scan, &ParamOptions::default(), None).expect("param");
    let (atlas_b, _) = Atlas::generate(&control_b, &ao).expect("atlas");
    let baked_b =
        bake_image(&param_b0, &control_b, &scan, &atlas_b, 1024, 1024, &BakeOptions::default(), None)
            .expect("bake");
    let detail_mesh =
        rebuild_image(&control_b, &atlas_b, &baked_b.values, 1024, 1024, level).expect("rebuild");
    let s = Instant::now();
    let (param_b, report_b) =
        Param::build(&control_b, &detail_mesh, &ParamOptions::default(), None).expect("param");
    let build = s.elapsed().as_secs_f64();
    let exact = Detail::from_param(&param_b, detail_mesh.triangles().to_vec()).expect("exact detail");
    let weights_b = welded_weights.select(&nearest_indices(welded.positions(), control_b.positions()));
    let layered_b =
        LayeredModel::new(model.skeleton.clone(), control_b.clone(), weights_b, Skinning::LinearBlend)
            .expect("layered model")
            .with_detail(exact)
            .expect("detail");
    println!(
        "exact: control {} triangles, detail {} vertices ({} triangles), mapped fraction {:.4}; parameterisation built once in {build:.2} s",
        control_b.triangle_count(),
        detail_mesh.vertex_count(),
        detail_mesh.triangle_count(),
        report_b.mapped as f64 / report_b.points as f64
    );
    for threads in [1, 2] {
        pool(threads).install(|| {
            let (m, lo, hi) = per_frame(frames, |i| drop(layered_b.frame(pose(i)).expect("frame")));
            println!(
                "{threads} thread(s): skin control + exact rebuild of {} vertices: {m:.3} ms ({lo:.3}-{hi:.3})  [goal <= 10 ms: {}]",
                detail_mesh.vertex_count(),
                if m <= 10.0 { "met" } else { "NOT met" }
            );
        });
    }
}
