//! Simplification beside peers (issue 4, "Performance"), in one run:
//!
//!   cargo bench --bench simplify_vs_peers -- [MESH] [--faces N] [--runs N] [--peers PATH]
//!       [--threads N] [--tools a,b,...] [--keep DIR]
//!
//! MESH (default: horse.ply in $LAYERMESH_DATA or ../shared/data) is simplified to N triangles
//! (default 504) by
//!   - `layermesh-injective`: `simplify::injective`, the normal-volume constraint on;
//!   - `layermesh-qem`: the same call with `injective: false` (plain QEM through the same code);
//!   - `meshopt`: meshoptimizer's `simplify` through the `meshopt` crate (target error 1.0, so
//!     only the count stops it; no options);
//!   - `cgal_gh`, `openmesh_qnf`: CGAL edge_collapse with Garland-Heckbert plane policies and
//!     OpenMesh's Decimater with ModQuadric + ModNormalFlipping, run by the C++ program
//!     examples/cpp/simplify_peers.cpp given as `--peers PATH` (benches/simplify_vs_peers.sh
//!     builds it with CMake and passes it); without it those two are skipped, with a message.
//!
//! Time: the simplification call only (I/O, mesh conversion and our own evaluation excluded),
//! the median of N runs (default 3) with (min-max). layermesh runs with `metro: None` and
//! `fold_samples: 0`, so its own reporting is not timed. layermesh uses the rayon pool
//! (`--threads`, default all cores); the peers are single-threaded.
//!
//! Then every output is evaluated identically: `metro::metro(original, output)` with default
//! options (forward = samples on the original measured against the output; figures relative to
//! the original's bbox diagonal; `mean` = the mean over both directions' samples), and the
//! normal-volume check of the original over the output: `Param::build(output, original,
//! default)` and `check(original, default)` (mapped fraction, violations, eq 10, flipped, the
//! consistent fold test's exactly-once fraction). Last, the three goals.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use layermesh::Mesh;
use layermesh::metro::{MetroOptions, MetroReport, metro};
use layermesh::param::{CheckOptions, CheckReport, Param, ParamOptions, ParamReport};
use layermesh::simplify::{SimplifyOptions, SimplifyReport, injective};

const INJECTIVE: &str = "layermesh-injective";
const QEM: &str = "layermesh-qem";
const MESHOPT: &str = "meshopt";
const CGAL_GH: &str = "cgal_gh";
const OPENMESH: &str = "openmesh_qnf";
const ALL_TOOLS: [&str; 5] = [INJECTIVE, QEM, MESHOPT, CGAL_GH, OPENMESH];
/// The tools that are not layermesh.
const PEERS: [&str; 3] = [MESHOPT, CGAL_GH, OPENMESH];

struct Args {
    mesh: PathBuf,
    faces: usize,
    runs: usize,
    peers: Option<PathBuf>,
    threads: usize,
    tools: Vec<String>,
    keep: Option<PathBuf>,
}

fn usage(msg: &str) -> ! {
    eprintln!("simplify_vs_peers: {msg}");
    eprintln!(
        "usage: simplify_vs_peers [MESH] [--faces N] [--runs N] [--peers PATH_TO_simplify_peers] \
         [--threads N] [--tools {}] [--keep DIR]",
        ALL_TOOLS.join(",")
    );
    std::process::exit(2);
}

fn default_mesh() -> PathBuf {
    let data = std::env::var_os("LAYERMESH_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    data.join("horse.ply")
}

fn parse_args() -> Args {
    // cargo bench passes --bench; the harness-less binary ignores it.
    let raw: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    let mut a = Args {
        mesh: default_mesh(),
        faces: 504,
        runs: 3,
        peers: None,
        threads: 0,
        tools: ALL_TOOLS.iter().map(|s| s.to_string()).collect(),
        keep: None,
    };
    let mut mesh = None;
    let mut it = raw.into_iter();
    while let Some(arg) = it.next() {
        let mut value = |name: &str| it.next().unwrap_or_else(|| usage(&format!("{name} needs a value")));
        let number = |name: &str, v: String| -> usize {
            v.parse().unwrap_or_else(|_| usage(&format!("{name}: not a number: {v}")))
        };
        match arg.as_str() {
            "--faces" => a.faces = number("--faces", value("--faces")),
            "--runs" => a.runs = number("--runs", value("--runs")),
            "--threads" => a.threads = number("--threads", value("--threads")),
            "--peers" => a.peers = Some(PathBuf::from(value("--peers"))),
            "--keep" => a.keep = Some(PathBuf::from(value("--keep"))),
            "--tools" => {
                a.tools = value("--tools").split(',').map(str::to_string).collect();
                if let Some(t) = a.tools.iter().find(|t| !ALL_TOOLS.contains(&t.as_str())) {
                    usage(&format!("unknown tool {t}"));
                }
            }
            "-h" | "--help" => usage("help"),
            s if s.starts_with('-') => usage(&format!("unknown option {s}")),
            _ if mesh.is_none() => mesh = Some(PathBuf::from(arg)),
            _ => usage("more than one MESH"),
        }
    }
    if let Some(m) = mesh {
        a.mesh = m;
    }
    if a.faces == 0 || a.runs == 0 {
        usage("--faces and --runs must be at least 1");
    }
    a
}

/// One tool's timed runs and result.
struct Run {
    tool: String,
    /// Library and version, or settings.
    about: String,
    seconds: Vec<f64>,
    result: Result<Mesh, String>,
    /// layermesh only: the simplifier's report and parameterisation.
    layermesh: Option<(SimplifyReport, Param)>,
}

fn failed(tool: &str, about: &str, seconds: Vec<f64>, error: String) -> Run {
    Run { tool: tool.into(), about: about.into(), seconds, result: Err(error), layermesh: None }
}

fn run_layermesh(mesh: &Mesh, faces: usize, runs: usize, injective_mode: bool) -> Run {
    let tool = if injective_mode { INJECTIVE } else { QEM };
    let about = format!("simplify::injective, injective: {injective_mode}");
    let options = SimplifyOptions {
        target_triangles: Some(faces),
        injective: injective_mode,
        metro: None,
        fold_samples: 0,
        ..SimplifyOptions::default()
    };
    let mut seconds = Vec::new();
    let mut last = None;
    for _ in 0..runs {
        let start = Instant::now();
        let r = injective(mesh, &options, None);
        let t = start.elapsed().as_secs_f64();
        match r {
            Ok(out) => {
                seconds.push(t);
                last = Some(out);
            }
            Err(e) => return failed(tool, &about, seconds, format!("simplify::injective failed: {e}")),
        }
    }
    let (control, param, report) = last.expect("runs >= 1");
    Run { tool: tool.into(), about, seconds, result: Ok(control), layermesh: Some((report, param)) }
}

/// Keeps the vertices `indices` references, in order of first use.
fn compact(positions: &[glam::Vec3], indices: &[u32]) -> Result<Mesh, String> {
    let mut map = vec![u32::MAX; positions.len()];
    let mut kept = Vec::new();
    let tris = indices
        .chunks_exact(3)
        .map(|t| {
            [0, 1, 2].map(|k| {
                let v = t[k] as usize;
                if map[v] == u32::MAX {
                    map[v] = kept.len() as u32;
                    kept.push(positions[v]);
                }
                map[v]
            })
        })
        .collect();
    Mesh::new(kept, tris).map_err(|e| format!("invalid output mesh: {e}"))
}

fn run_meshopt(mesh: &Mesh, faces: usize, runs: usize) -> Run {
    let about = "meshopt 0.7 (meshoptimizer 1.3) simplify, target_error 1.0, no options".to_string();
    let flat: Vec<f32> = mesh.positions().iter().flat_map(|p| p.to_array()).collect();
    let indices: Vec<u32> = mesh.triangles().iter().flatten().copied().collect();
    let adapter = match meshopt::VertexDataAdapter::new(meshopt::typed_to_bytes(&flat), 12, 0) {
        Ok(a) => a,
        Err(e) => return failed(MESHOPT, &about, Vec::new(), format!("vertex adapter: {e:?}")),
    };
    let mut seconds = Vec::new();
    let mut out = Vec::new();
    for _ in 0..runs {
        let start = Instant::now();
        out = meshopt::simplify(&indices, &adapter, faces * 3, 1.0, meshopt::SimplifyOptions::None, None);
        seconds.push(start.elapsed().as_secs_f64());
    }
    let result = compact(mesh.positions(), &out);
    Run { tool: MESHOPT.into(), about, seconds, result, layermesh: None }
}

/// Runs the C++ program once for `tools`; one Run per tool.
fn run_cpp_peers(exe: &Path, mesh: &Mesh, faces: usize, runs: usize, tools: &[&str], dir: &Path) -> Vec<Run> {
    let fail_all = |msg: String| {
        tools.iter().map(|t| failed(t, "examples/cpp/simplify_peers", Vec::new(), msg.clone())).collect()
    };
    let input = dir.join("input.obj");
    if let Err(e) = layermesh::mesh::io::save(mesh, &input) {
        return fail_all(format!("writing {}: {e}", input.display()));
    }
    let output = Command::new(exe)
        .arg(&input)
        .args(["--faces", &faces.to_string(), "--runs", &runs.to_string(), "--tools", &tools.join(",")])
        .arg("--out")
        .arg(dir)
        .stderr(Stdio::inherit())
        .output();
    let output = match output {
        Ok(o) => o,
        Err(e) => return fail_all(format!("running {}: {e}", exe.display())),
    };
    let stdout = String::from_utf8_lossy(&output.stdout);
    let mut found: Vec<Run> = Vec::new();
    for line in stdout.lines().filter(|l| l.starts_with('{')) {
        let v: serde_json::Value = match serde_json::from_str(line) {
            Ok(v) => v,
            Err(e) => return fail_all(format!("bad JSON line from simplify_peers ({e}): {line}")),
        };
        let tool = v["tool"].as_str().unwrap_or("?").to_string();
        let about = v["library"].as_str().unwrap_or("?").to_string();
        let seconds: Vec<f64> = v["seconds"]
            .as_array()
            .map(|a| a.iter().filter_map(|s| s.as_f64()).collect())
            .unwrap_or_default();
        let result = match v["obj"].as_str() {
            Some(obj) => layermesh::mesh::io::load(obj.as_ref()).map(|(m, _)| m).map_err(|e| e.to_string()),
            None => Err("no obj in the JSON line".into()),
        };
        found.push(Run { tool, about, seconds, result, layermesh: None });
    }
    let status = if output.status.success() { String::new() } else { format!(" ({})", output.status) };
    tools
        .iter()
        .map(|t| match found.iter().position(|r| r.tool == *t) {
            Some(i) => found.swap_remove(i),
            None => failed(
                t,
                "examples/cpp/simplify_peers",
                Vec::new(),
                format!("simplify_peers gave no result{status}"),
            ),
        })
        .collect()
}

struct Eval {
    metro: MetroReport,
    param: ParamReport,
    check: CheckReport,
}

impl Eval {
    /// Mean over both directions' samples, relative to the diagonal.
    fn mean(&self) -> f64 {
        let (f, b) = (&self.metro.forward, &self.metro.backward);
        (f.mean * f.samples as f64 + b.mean * b.samples as f64)
            / (f.samples + b.samples) as f64
            / self.metro.diagonal
    }
    fn mapped_fraction(&self) -> f64 {
        self.param.mapped as f64 / self.param.points as f64
    }
    fn fold_once(&self) -> f64 {
        self.check.fold.exactly_once_fraction()
    }
    /// 0 violations, every vertex mapped, the consistent fold test exactly once everywhere.
    fn injective(&self) -> bool {
        self.check.violations == 0
            && self.param.outside == 0
            && self.check.fold.samples > 0
            && self.check.fold.exactly_once == self.check.fold.samples
    }
}

fn evaluate(original: &Mesh, output: &Mesh) -> Result<Eval, String> {
    let metro = metro(original, output, &MetroOptions::default(), None).map_err(|e| format!("metro: {e}"))?;
    let (param, report) =
        Param::build(output, original, &ParamOptions::default(), None).map_err(|e| format!("param: {e}"))?;
    let check = param.check(original, &CheckOptions::default(), None).map_err(|e| format!("check: {e}"))?;
    Ok(Eval { metro, param: report, check })
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 { s[n / 2] } else { 0.5 * (s[n / 2 - 1] + s[n / 2]) }
}

fn time_cell(v: &[f64]) -> String {
    if v.is_empty() {
        return "-".into();
    }
    let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| (l.min(x), h.max(x)));
    format!("{:.3} ({:.3}-{:.3})", median(v), lo, hi)
}

/// /proc/loadavg's first three fields (timings on a busy machine are noisy).
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

fn main() {
    let args = parse_args();
    if args.threads > 0 {
        rayon::ThreadPoolBuilder::new().num_threads(args.threads).build_global().expect("rayon pool");
    }
    let (loaded, _) = layermesh::mesh::io::load(&args.mesh).unwrap_or_else(|e| {
        eprintln!("simplify_vs_peers: {e}");
        std::process::exit(1)
    });
    // Bit-identical duplicates (split vertices) would let the peers tear the surface open.
    let (original, weld) = loaded.weld(0.0).expect("weld");
    println!(
        "input: {} ({} vertices, {} triangles{}); target {} triangles; {} runs each; layermesh threads: {}",
        args.mesh.display(),
        original.vertex_count(),
        original.triangle_count(),
        if weld.merged_vertices > 0 {
            format!(", {} duplicate vertices welded", weld.merged_vertices)
        } else {
            String::new()
        },
        args.faces,
        args.runs,
        rayon::current_num_threads()
    );
    let load_start = load_average();
    let want = |t: &str| args.tools.iter().any(|x| x == t);
    let mut runs: Vec<Run> = Vec::new();
    for (tool, mode) in [(INJECTIVE, true), (QEM, false)] {
        if want(tool) {
            eprintln!("simplify_vs_peers: {tool} ...");
            runs.push(run_layermesh(&original, args.faces, args.runs, mode));
        }
    }
    if want(MESHOPT) {
        eprintln!("simplify_vs_peers: {MESHOPT} ...");
        runs.push(run_meshopt(&original, args.faces, args.runs));
    }
    let cpp: Vec<&str> = [CGAL_GH, OPENMESH].into_iter().filter(|t| want(t)).collect();
    let mut skipped = None;
    let tmp = std::env::temp_dir().join(format!("layermesh-simplify-vs-peers-{}", std::process::id()));
    if !cpp.is_empty() {
        match &args.peers {
            None => {
                skipped = Some(format!(
                    "{} skipped: no --peers PATH_TO_simplify_peers (benches/simplify_vs_peers.sh builds it and passes it)",
                    cpp.join(", ")
                ))
            }
            Some(p) if !p.is_file() => {
                skipped = Some(format!("{} skipped: --peers {}: no such file", cpp.join(", "), p.display()))
            }
            Some(p) => {
                eprintln!("simplify_vs_peers: {} (C++, {}) ...", cpp.join(", "), p.display());
                let dir = args.keep.clone().unwrap_or_else(|| tmp.clone());
                match std::fs::create_dir_all(&dir) {
                    Ok(()) => runs.extend(run_cpp_peers(p, &original, args.faces, args.runs, &cpp, &dir)),
                    Err(e) => skipped = Some(format!("{} skipped: {}: {e}", cpp.join(", "), dir.display())),
                }
            }
        }
    }
    if let Some(msg) = &skipped {
        println!("{msg}");
    }

    let load_end = load_average();
    eprintln!("simplify_vs_peers: evaluating (Metro, normal-volume check) ...");
    let evals: Vec<Result<Eval, String>> = runs
        .iter()
        .map(|r| match &r.result {
            Ok(m) => evaluate(&original, m),
            Err(e) => Err(e.clone()),
        })
        .collect();
    if let Some(dir) = &args.keep {
        std::fs::create_dir_all(dir).ok();
        for r in &runs {
            if let (Ok(m), false) = (&r.result, r.tool == CGAL_GH || r.tool == OPENMESH) {
                let path = dir.join(format!("{}.obj", r.tool));
                if let Err(e) = layermesh::mesh::io::save(m, &path) {
                    eprintln!("simplify_vs_peers: {}: {e}", path.display());
                }
            }
        }
    } else {
        std::fs::remove_dir_all(&tmp).ok();
    }

    println!("load average: {load_start} at the start of the timed runs, {load_end} after them");
    println!();
    println!(
        "Metro: layermesh::metro::metro(original, output), default options; relative to the original's bbox \
         diagonal {:.6}; fwd = original -> output, bwd = output -> original, mean = over both directions' samples.",
        original.bbox_diagonal()
    );
    println!(
        "Check: Param::build(output, original) + check(original), defaults ({} fold samples); fold once = the \
         consistent fold test's exactly-once fraction.",
        CheckOptions::default().fold_samples
    );
    println!();
    println!(
        "| tool | triangles | time s, median (min-max) | fwd max | fwd mean | bwd max | bwd mean | Hausdorff | mean | \
         mapped | violations | eq10 | flipped | fold once |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (r, e) in runs.iter().zip(&evals) {
        let tris = r.result.as_ref().map_or("-".into(), |m| m.triangle_count().to_string());
        match e {
            Ok(e) => {
                let d = e.metro.diagonal;
                println!(
                    "| {} | {} | {} | {:.3e} | {:.3e} | {:.3e} | {:.3e} | {:.3e} | {:.3e} | {:.4} | {} | {} | {} | {:.4} |",
                    r.tool,
                    tris,
                    time_cell(&r.seconds),
                    e.metro.forward.max / d,
                    e.metro.forward.mean / d,
                    e.metro.backward.max / d,
                    e.metro.backward.mean / d,
                    e.metro.hausdorff / d,
                    e.mean(),
                    e.mapped_fraction(),
                    e.check.violations,
                    e.check.eq10_violations,
                    e.check.flipped,
                    e.fold_once(),
                )
            }
            Err(msg) => {
                println!("| {} | {} | {} | failed: {} |||||||||||", r.tool, tris, time_cell(&r.seconds), msg)
            }
        }
    }
    println!();
    for (r, e) in runs.iter().zip(&evals) {
        let mut line = format!("{}: {}", r.tool, r.about);
        if let Ok(e) = e {
            let f = &e.check.fold;
            line += &format!(
                "; fold once/none/multiple {}/{}/{} of {}; unmapped-vertex triangles {}; max |d| {:.4e} of the diagonal",
                f.exactly_once,
                f.none,
                f.multiple,
                f.samples,
                e.check.triangles_with_unmapped_vertex,
                e.param.max_abs_d / e.metro.diagonal
            );
        }
        if let Some((rep, param)) = &r.layermesh {
            line += &format!(
                "; target reached {}, stop {:?}; collapses tried {} applied {}; rejected {:?}; own phases setup {:.3} s \
                 collapse {:.3} s",
                rep.target_reached,
                rep.stop,
                rep.collapses_tried,
                rep.collapses_applied,
                rep.rejected,
                rep.seconds.setup,
                rep.seconds.collapse
            );
            let c = &rep.check;
            line += &format!(
                "; its own check (of the param it returned): violations {}, eq10 {}, flipped {}, unmapped-vertex \
                 triangles {}",
                c.violations, c.eq10_violations, c.flipped, c.triangles_with_unmapped_vertex
            );
            if let Ok(m) = &r.result
                && let Ok((rebuilt, _)) = Param::build(m, &original, &ParamOptions::default(), None)
            {
                let pairs = || rebuilt.points().iter().zip(param.points());
                let differ = pairs().filter(|(a, b)| a != b).count();
                line += &if differ == 0 && rebuilt.points().len() == param.points().len() {
                    "; returned param bit-identical to Param::build on the returned mesh".to_string()
                } else {
                    format!(
                        "; returned param differs from Param::build on the returned mesh at {differ} points \
                         ({} in another triangle or status, max |d difference| {:.3e} of the diagonal)",
                        pairs().filter(|(a, b)| a.triangle != b.triangle || a.status != b.status).count(),
                        pairs().map(|(a, b)| (a.d - b.d).abs()).fold(0.0, f64::max)
                            / original.bbox_diagonal()
                    )
                };
            }
        }
        println!("{line}");
    }
    println!();
    print_goals(&runs, &evals);
}

fn print_goals(runs: &[Run], evals: &[Result<Eval, String>]) {
    let find = |tool: &str| runs.iter().position(|r| r.tool == tool);
    let ok_eval = |i: usize| evals[i].as_ref().ok();
    // 1. Speed against CGAL GH in this run.
    let inj = find(INJECTIVE);
    let inj_ok = inj.filter(|&i| runs[i].result.is_ok());
    match (inj_ok, find(CGAL_GH).filter(|&i| runs[i].result.is_ok())) {
        (Some(i), Some(c)) => {
            let ratio = median(&runs[i].seconds) / median(&runs[c].seconds);
            println!(
                "goal 1: injective time / CGAL GH time = {:.3} / {:.3} = {ratio:.2} (goal <= 1): {}",
                median(&runs[i].seconds),
                median(&runs[c].seconds),
                if ratio <= 1.0 { "met" } else { "NOT met" }
            );
        }
        (i, c) => println!(
            "goal 1: injective time / CGAL GH time: n/a ({})",
            if i.is_none() {
                "no layermesh-injective result"
            } else if c.is_none() {
                "no cgal_gh result"
            } else {
                ""
            }
        ),
    }
    // 2. Error against the best peer.
    let best = PEERS
        .iter()
        .filter_map(|t| find(t))
        .filter_map(|i| ok_eval(i).map(|e| (i, e.mean())))
        .min_by(|a, b| a.1.total_cmp(&b.1));
    match (inj.and_then(ok_eval), best) {
        (Some(e), Some((b, m))) => {
            let ratio = e.mean() / m;
            println!(
                "goal 2: injective Metro mean / best peer's ({}) = {:.3e} / {:.3e} = {ratio:.2} (goal <= 1.25): {}",
                runs[b].tool,
                e.mean(),
                m,
                if ratio <= 1.25 { "met" } else { "NOT met" }
            );
        }
        (e, _) => println!(
            "goal 2: injective Metro mean / best peer's: n/a ({})",
            if e.is_none() { "no layermesh-injective result" } else { "no peer result" }
        ),
    }
    // 3. Who is injective.
    let good: Vec<&str> = runs
        .iter()
        .zip(evals)
        .filter(|(_, e)| e.as_ref().is_ok_and(Eval::injective))
        .map(|(r, _)| r.tool.as_str())
        .collect();
    let only_ours = good == [INJECTIVE];
    println!(
        "goal 3: 0 violations + 100% mapped + fold exactly once: {} (goal: only {INJECTIVE}): {}",
        if good.is_empty() { "none".to_string() } else { good.join(", ") },
        if only_ours { "met" } else { "NOT met" }
    );
}
