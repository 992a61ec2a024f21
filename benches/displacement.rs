//! Displacement bake and rebuild throughput (issue 5, "Performance"):
//!
//!   cargo bench --bench displacement -- [MESH] [--faces N] [--subdivide K] [--size S]
//!       [--level L] [--runs N]
//!
//! MESH (default horse.ply in $LAYERMESH_DATA or ../shared/data), welded, is the scan; its
//! control is `simplify::injective` with `injective: false` to N triangles (default 5000); the
//! detail is the scan after K flat midpoint subdivisions (default 2: horse 1.55M triangles).
//! Timed, median of N runs (default 11) with (min-max), on the rayon pool (all cores):
//! - atlas generation for S x S (default 2048);
//! - `bake_image` of the detail's parameterisation into S x S (the parameterisation is built
//!   once beforehand and not timed; its time is printed);
//! - `bake_faces` at level L (default 3);
//! - `rebuild_image` and `rebuild_faces` at level L and at level 5, in displaced vertices per
//!   second. Goals (issue 5): bake <= 1 s, rebuild >= 20M displaced vertices/s.

use std::path::PathBuf;
use std::time::Instant;

use layermesh::displacement::{
    Atlas, AtlasOptions, BakeOptions, bake_faces, bake_image, rebuild_faces, rebuild_image,
};
use layermesh::param::{Param, ParamOptions};

/// Median, min and max seconds of `runs` calls of f; what f returns is dropped after the clock
/// stops (freeing a large result is not part of the call).
fn median<T>(runs: usize, mut f: impl FnMut() -> T) -> (f64, f64, f64) {
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            let out = f();
            let e = s.elapsed().as_secs_f64();
            drop(out);
            e
        })
        .collect();
    t.sort_by(f64::total_cmp);
    (t[t.len() / 2], t[0], t[t.len() - 1])
}

mod common;
use common::number_flag as flag;

fn main() {
    let raw: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let mesh_path = raw
        .first()
        .filter(|a| !a.starts_with("--"))
        .map(PathBuf::from)
        .unwrap_or_else(|| common::data_dir().join("horse.ply"));
    let (faces, subdivide, size) =
        (flag(&raw, "--faces", 5000), flag(&raw, "--subdivide", 2), flag(&raw, "--size", 2048));
    let (level, runs) = (flag(&raw, "--level", 3) as u32, flag(&raw, "--runs", 11));

    let (scan, _) = layermesh::mesh::io::load(&mesh_path).expect("load the scan");
    let (scan, _) = scan.weld(0.0).expect("weld");
    let detail = common::subdivided(&scan, subdivide as u32);
    let control = common::plain_qem(&scan, faces);
    println!(
        "scan {} ({} triangles) -> detail {} triangles, {} vertices; control {} triangles; {} threads",
        mesh_path.display(),
        scan.triangle_count(),
        detail.triangle_count(),
        detail.vertex_count(),
        control.triangle_count(),
        rayon::current_num_threads()
    );
    let s = Instant::now();
    let (param, _) = Param::build(&control, &detail, &ParamOptions::default(), None).expect("param");
    println!("parameterisation (not timed below): {:.3} s", s.elapsed().as_secs_f64());

    let ao = AtlasOptions { width: size as u32, height: size as u32, ..Default::default() };
    let mut atlas: Option<Atlas> = None;
    let (m, lo, hi) = median(runs, || atlas = Some(Atlas::generate(&control, &ao).expect("atlas").0));
    let atlas = atlas.unwrap();
    let report = atlas.report(&control, size as u32, size as u32);
    println!(
        "atlas {size}^2: {m:.3} s ({lo:.3}-{hi:.3}), {} charts, utilisation {:.3}",
        report.charts, report.utilisation
    );

    let bo = BakeOptions::default();
    let mut baked = None;
    let (m, lo, hi) = median(runs, || {
        baked = Some(
            bake_image(&param, &control, &detail, &atlas, size as u32, size as u32, &bo, None).expect("bake"),
        )
    });
    let baked = baked.unwrap();
    let r = &baked.report;
    println!(
        "bake_image {size}^2: {m:.3} s ({lo:.3}-{hi:.3}); coverage {:.4}, fold {}, ray-filled {}, diffused {}, pairs {}  [goal <= 1 s: {}]",
        r.coverage_fraction(),
        r.fold,
        r.ray_filled,
        r.diffused,
        r.pairs,
        if m <= 1.0 { "met" } else { "NOT met" }
    );
    let mut faces_baked = None;
    let (m, lo, hi) = median(runs, || {
        faces_baked = Some(bake_faces(&param, &control, &detail, level, &bo, None).expect("bake faces"))
    });
    let faces_baked = faces_baked.unwrap();
    println!(
        "bake_faces level {level}: {m:.3} s ({lo:.3}-{hi:.3}); coverage {:.4}",
        faces_baked.report.coverage_fraction()
    );

    for l in [level, 5] {
        let mut verts = 0;
        let (m, lo, hi) = median(runs, || {
            verts = rebuild_image(&control, &atlas, &baked.values, size as u32, size as u32, l)
                .expect("rebuild")
                .vertex_count()
        });
        println!(
            "rebuild_image level {l}: {verts} vertices, {m:.4} s ({lo:.4}-{hi:.4}) = {:.1}M vertices/s  [goal >= 20M/s: {}]",
            verts as f64 / m / 1e6,
            if verts as f64 / m >= 20e6 { "met" } else { "NOT met" }
        );
        if l <= 5 {
            let fb = bake_faces(&param, &control, &detail, l, &bo, None).expect("bake faces");
            let (m, lo, hi) = median(runs, || {
                verts = rebuild_faces(&control, &fb.values, l).expect("rebuild").vertex_count()
            });
            println!(
                "rebuild_faces level {l}: {verts} vertices, {m:.4} s ({lo:.4}-{hi:.4}) = {:.1}M vertices/s",
                verts as f64 / m / 1e6
            );
        }
    }
}
