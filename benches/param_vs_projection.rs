//! Normal-volume mapping throughput against plain closest-point projection of the same points
//! onto the same control mesh, in the same process.
//!
//!   cargo bench --bench param_vs_projection -- CONTROL DETAIL [--subdivide K] [--runs N] [--map-only]
//!
//! DETAIL's vertices (after K midpoint subdivisions, default 0) are the point set. Prints the
//! median of N runs (default 5) of each (wall and CPU time), points per second, the ratio, and
//! peak memory. `--map-only` skips the projection (for profiling).
//! `benches/param_vs_projection.py` makes a ~5K-triangle control and a ~1M-point set from a
//! scan in ../shared/data and runs this.

use std::collections::HashMap;
use std::hash::{DefaultHasher, Hash, Hasher};
use std::time::Instant;

use glam::{DVec3, Vec3};
use layermesh::Mesh;
use layermesh::param::{Param, ParamOptions};
use layermesh::spatial::TriangleBvh;
use rayon::prelude::*;

fn subdivide(mesh: &Mesh) -> Mesh {
    let mut p: Vec<Vec3> = mesh.positions().to_vec();
    let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
    let mut tris = Vec::with_capacity(mesh.triangle_count() * 4);
    for &[a, b, c] in mesh.triangles() {
        let mut m = |i: u32, j: u32| {
            *mid.entry((i.min(j), i.max(j))).or_insert_with(|| {
                p.push((p[i as usize] + p[j as usize]) * 0.5);
                p.len() as u32 - 1
            })
        };
        let (ab, bc, ca) = (m(a, b), m(b, c), m(c, a));
        tris.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
    }
    Mesh::new(p, tris).expect("subdivision keeps a valid mesh")
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .map(|l| l[6..].trim().trim_end_matches(" kB").trim().to_string())
        })
        .and_then(|kb| kb.parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// CPU seconds (user + system) used by the process so far, over all threads.
fn cpu_seconds() -> f64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage fills the struct it is given.
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let mut files = Vec::new();
    let (mut subdivisions, mut runs) = (0u32, 5usize);
    let mut map_only = false;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--subdivide" => subdivisions = it.next().and_then(|s| s.parse().ok()).expect("--subdivide K"),
            "--runs" => runs = it.next().and_then(|s| s.parse().ok()).expect("--runs N"),
            "--map-only" => map_only = true,
            _ => files.push(a.clone()),
        }
    }
    let [control, detail] = &files[..] else {
        eprintln!("usage: param_vs_projection CONTROL DETAIL [--subdivide K] [--runs N]");
        std::process::exit(2);
    };
    let control = layermesh::mesh::io::load(control.as_ref()).expect("control").0;
    let mut detail = layermesh::mesh::io::load(detail.as_ref()).expect("detail").0;
    for _ in 0..subdivisions {
        detail = subdivide(&detail);
    }
    let points: Vec<DVec3> = detail.positions().iter().map(|p| p.as_dvec3()).collect();
    let rss_loaded = peak_rss_mib();
    println!(
        "control: {} triangles; points: {}; threads: {}",
        control.triangle_count(),
        points.len(),
        rayon::current_num_threads()
    );
    // (wall, CPU) seconds per run. CPU time (all threads) is the steadier figure on a shared
    // machine; wall time is the one the goal is stated in.
    let timed = |f: &mut dyn FnMut()| {
        let (start, cpu) = (Instant::now(), cpu_seconds());
        f();
        (start.elapsed().as_secs_f64(), cpu_seconds() - cpu)
    };
    let mut t_map = Vec::new();
    let mut t_proj = Vec::new();
    let mut report = None;
    let mut checksum = 0u64;
    for _ in 0..runs {
        if !map_only {
            // Projection: the same BVH type over the same control, the previous answer as hint.
            t_proj.push(timed(&mut || {
                let bvh = TriangleBvh::from_mesh(&control);
                let projected: Vec<u32> = points
                    .par_chunks(2048)
                    .flat_map_iter(|chunk| {
                        let mut hint = None;
                        chunk
                            .iter()
                            .map(|&p| {
                                let q = bvh.closest_point_within(p, f64::INFINITY, hint).unwrap();
                                hint = Some(q.triangle);
                                q.triangle
                            })
                            .collect::<Vec<_>>()
                    })
                    .collect();
                std::hint::black_box(projected);
            }));
        }
        drop(report.take());
        t_map.push(timed(&mut || {
            let (param, r) = Param::build_points(&control, &points, &ParamOptions::default(), None).unwrap();
            report = Some((r, std::hint::black_box(param)));
        }));
        // Outside the timing: a checksum of every point's exact parameters, so that a faster
        // search can be checked to give the same bits.
        let mut h = DefaultHasher::new();
        for p in report.as_ref().unwrap().1.points() {
            (p.triangle, p.alpha.to_bits(), p.beta.to_bits(), p.d.to_bits(), p.status as u8).hash(&mut h);
        }
        checksum = h.finish();
    }
    let r = report.unwrap().0;
    let n = points.len() as f64;
    println!(
        "mapped {} / {} (outside {}), max |d| {:.4e}, parameters checksum {checksum:016x}",
        r.mapped, r.points, r.outside, r.max_abs_d
    );
    let show = |name: &str, t: &[(f64, f64)]| {
        let (wall, cpu) = (median(t.iter().map(|t| t.0).collect()), median(t.iter().map(|t| t.1).collect()));
        let runs: Vec<f64> = t.iter().map(|t| t.0).collect();
        println!(
            "{name}: median {wall:.3} s over {} runs, {:.2} M points/s, CPU {cpu:.3} s (runs {runs:.3?})",
            t.len(),
            n / wall / 1e6
        );
        (wall, cpu)
    };
    let (map, map_cpu) = show("normal-volume map ", &t_map);
    if !map_only {
        let (proj, proj_cpu) = show("closest-point proj", &t_proj);
        println!("ratio map / projection: {:.2} (CPU time {:.2})", map / proj, map_cpu / proj_cpu);
    }
    println!(
        "peak RSS: {:.0} MiB (after loading {:.0} MiB; parameters {:.0} MiB)",
        peak_rss_mib(),
        rss_loaded,
        n * std::mem::size_of::<layermesh::param::PointParam>() as f64 / 1048576.0
    );
}
