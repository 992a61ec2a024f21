//! The 5 M-triangle case (issue 20 item 4, "Scale"), every step run as a user would, through
//! the `layermesh` command line:
//!
//!   cargo bench --bench scale -- [--level K] [--runs N] [--dir DIR] [--threads N] [--no-trimesh]
//!                                [--pipeline]
//!
//! It makes its own data, the same bytes on every run: a control mesh, the icosphere of 5,120
//! triangles (radius 1), and a scan-like detail mesh, that control's level-K subdivision
//! (default K = 5: 5,242,880 triangles, 2,621,442 vertices) pushed onto the sphere and displaced
//! along the radius by a sum of 24 sine waves (wavelengths 0.02-0.6, amplitude 0.002-0.03 in
//! total), written as binary little-endian PLY (`scan.ply`, 99 MB, and `control.ply`) into DIR
//! (default target/scale-bench). Then, N times each (default 3), with the median wall time and
//! the largest peak RSS (the child's `ru_maxrss` from wait4) printed against the goals:
//!
//! - `load`: this bench binary re-run as `--load-only scan.ply`, which loads the scan with
//!   `layermesh::mesh::io::load` and prints the call's own time (the figure the goal is about;
//!   the process's wall time is printed beside it);
//! - `info`: `layermesh info scan.ply`;
//! - `metro`: `layermesh metro scan.ply control.ply` at its default sample counts;
//! - `param`: `layermesh param control.ply scan.ply` (the map, the injectivity check and the
//!   default fold test; no output file).
//!
//! `--threads N` is passed to the commands that take it (default 0: all cores). trimesh's load
//! of the same file (`trimesh.load(path)`, its defaults, timed inside Python) is printed
//! beside layermesh's when `python3 -c 'import trimesh'` works, unless `--no-trimesh`.
//!
//! `--pipeline` also runs the whole `layermesh pipeline --scan scan.ply` (no template, its
//! defaults) once into DIR/pipeline and prints its time and peak RSS against the 3-minute goal,
//! with each stage's seconds from its report.json. It is off by default: on this 2-core machine
//! the injective simplification of 5.2 M triangles alone takes tens of minutes (issue 18).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use glam::{DVec3, Vec3};
use layermesh::Mesh;
use layermesh::displacement::Subdivision;

const GIB: f64 = 1024.0 * 1024.0 * 1024.0;

struct Args {
    level: u32,
    runs: usize,
    dir: PathBuf,
    threads: usize,
    trimesh: bool,
    pipeline: bool,
}

fn usage(msg: &str) -> ! {
    eprintln!("scale: {msg}");
    eprintln!("usage: scale [--level K] [--runs N] [--dir DIR] [--threads N] [--no-trimesh] [--pipeline]");
    std::process::exit(2);
}

fn parse_args(raw: &[String]) -> Args {
    let mut a = Args {
        level: 5,
        runs: 3,
        dir: Path::new(env!("CARGO_MANIFEST_DIR")).join("target/scale-bench"),
        threads: 0,
        trimesh: true,
        pipeline: false,
    };
    let mut it = raw.iter();
    while let Some(flag) = it.next() {
        let mut value = || it.next().unwrap_or_else(|| usage(&format!("{flag} needs a value")));
        let number =
            |v: &String| v.parse::<usize>().unwrap_or_else(|_| usage(&format!("{flag} needs a number")));
        match flag.as_str() {
            "--level" => a.level = number(value()) as u32,
            "--runs" => a.runs = number(value()).max(1),
            "--dir" => a.dir = PathBuf::from(value()),
            "--threads" => a.threads = number(value()),
            "--no-trimesh" => a.trimesh = false,
            "--pipeline" => a.pipeline = true,
            other => usage(&format!("unknown argument '{other}'")),
        }
    }
    a
}

/// The icosphere: the icosahedron's triangles split into four `levels` times, every vertex
/// pushed onto the sphere of radius 1.
fn icosphere(levels: u32) -> Mesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut p: Vec<DVec3> = [
        (-1.0, t, 0.0),
        (1.0, t, 0.0),
        (-1.0, -t, 0.0),
        (1.0, -t, 0.0),
        (0.0, -1.0, t),
        (0.0, 1.0, t),
        (0.0, -1.0, -t),
        (0.0, 1.0, -t),
        (t, 0.0, -1.0),
        (t, 0.0, 1.0),
        (-t, 0.0, -1.0),
        (-t, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| DVec3::new(x, y, z).normalize())
    .collect();
    let mut tris: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid = std::collections::HashMap::new();
        let mut next = Vec::with_capacity(tris.len() * 4);
        for &[a, b, c] in &tris {
            let mut m = |i: u32, j: u32| {
                *mid.entry((i.min(j), i.max(j))).or_insert_with(|| {
                    p.push(((p[i as usize] + p[j as usize]) * 0.5).normalize());
                    p.len() as u32 - 1
                })
            };
            let (ab, bc, ca) = (m(a, b), m(b, c), m(c, a));
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        tris = next;
    }
    Mesh::new(p.iter().map(|v| v.as_vec3()).collect(), tris).expect("icosphere")
}

/// The radial displacement at direction `u` (unit): 24 plane waves over the sphere, fixed
/// directions, wavelengths from 0.6 down to 0.02 and amplitudes falling with them.
fn relief(u: DVec3) -> f64 {
    let mut h = 0.0;
    for k in 0..24 {
        let kf = k as f64;
        // Directions spread by the golden angle; frequencies grow geometrically.
        let z = 1.0 - 2.0 * (kf + 0.5) / 24.0;
        let phi = kf * 2.399_963_229_728_653;
        let r = (1.0 - z * z).sqrt();
        let dir = DVec3::new(r * phi.cos(), r * phi.sin(), z);
        let wavelength = 0.6 * (0.02f64 / 0.6).powf(kf / 23.0);
        let amplitude = 0.006 * wavelength.powf(0.7);
        h += amplitude * (std::f64::consts::TAU * dir.dot(u) / wavelength + kf).sin();
    }
    h
}

/// The scan: `control`'s level-`level` subdivision on the unit sphere, displaced by `relief`.
fn scan(control: &Mesh, level: u32) -> Mesh {
    let sub = Subdivision::new(control, level).expect("subdivision");
    let positions: Vec<Vec3> = sub
        .samples
        .iter()
        .enumerate()
        .map(|(v, s)| {
            let x = if s.triangle == u32::MAX {
                control.position_f64(v as u32)
            } else {
                let c = control.triangle_f64(s.triangle as usize);
                c[0] * s.alpha() + c[1] * s.beta() + c[2] * (1.0 - s.alpha() - s.beta())
            };
            let u = x.normalize();
            (u * (1.0 + relief(u))).as_vec3()
        })
        .collect();
    Mesh::new(positions, sub.triangles).expect("scan")
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// One child run: wall seconds, peak RSS in bytes, stdout. The child is reaped by wait4 (for
/// its rusage), which clippy cannot see.
#[allow(clippy::zombie_processes)]
fn run(cmd: &mut Command) -> (f64, f64, String) {
    let start = Instant::now();
    let child = cmd.stdout(Stdio::piped()).stderr(Stdio::inherit()).spawn().expect("spawn");
    let pid = child.id() as libc::pid_t;
    // Read stdout before waiting so that a chatty child cannot block on a full pipe.
    let mut stdout = child.stdout.expect("stdout");
    let mut out = String::new();
    std::io::Read::read_to_string(&mut stdout, &mut out).expect("read stdout");
    let mut status = 0;
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: pid is our child, not yet reaped; status and usage are valid for writing.
    let r = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    let wall = start.elapsed().as_secs_f64();
    assert_eq!(r, pid, "wait4");
    if !(libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0) {
        eprintln!("{cmd:?} failed (status {status}); its output:\n{out}");
        std::process::exit(1);
    }
    // ru_maxrss is in KiB on Linux.
    (wall, usage.ru_maxrss as f64 * 1024.0, out)
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

struct Step {
    name: &'static str,
    goal_seconds: f64,
    /// The times the goal is measured on (for `load`, the call itself).
    seconds: Vec<f64>,
    /// Whole-process wall times.
    wall: Vec<f64>,
    peak_rss: f64,
    note: String,
}

fn main() {
    let raw: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    if raw.first().map(String::as_str) == Some("--load-only") {
        let path = raw.get(1).unwrap_or_else(|| usage("--load-only needs a path"));
        let start = Instant::now();
        let (mesh, _) = layermesh::mesh::io::load(Path::new(path)).expect("load");
        let seconds = start.elapsed().as_secs_f64();
        println!("{seconds} {} {}", mesh.vertex_count(), mesh.triangle_count());
        return;
    }
    let args = parse_args(&raw);
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_layermesh"));
    std::fs::create_dir_all(&args.dir).expect("create the scratch directory");
    let (scan_path, control_path) = (args.dir.join("scan.ply"), args.dir.join("control.ply"));

    println!("load average at the start: {}", load_average());
    let start = Instant::now();
    let control = icosphere(4);
    let detail = scan(&control, args.level);
    layermesh::mesh::io::save(&control, &control_path).expect("write control.ply");
    layermesh::mesh::io::save(&detail, &scan_path).expect("write scan.ply");
    let bytes = std::fs::metadata(&scan_path).map_or(0, |m| m.len());
    println!(
        "generated in {:.1} s: scan {} triangles, {} vertices ({:.1} MB binary PLY); control {} triangles",
        start.elapsed().as_secs_f64(),
        detail.triangle_count(),
        detail.vertex_count(),
        bytes as f64 / 1e6,
        control.triangle_count()
    );
    drop(detail);
    let threads = args.threads.to_string();
    let this = std::env::current_exe().expect("current exe");

    let mut steps = Vec::new();
    let mut measure = |name: &'static str, goal_seconds: f64, make: &dyn Fn() -> Command, inner: bool| {
        let mut step = Step {
            name,
            goal_seconds,
            seconds: Vec::new(),
            wall: Vec::new(),
            peak_rss: 0.0,
            note: String::new(),
        };
        for _ in 0..args.runs {
            let (wall, rss, out) = run(&mut make());
            step.wall.push(wall);
            step.peak_rss = step.peak_rss.max(rss);
            step.seconds.push(if inner {
                out.split_whitespace().next().and_then(|s| s.parse().ok()).expect("the load time")
            } else {
                wall
            });
            if step.note.is_empty() {
                step.note = out.lines().find(|l| l.contains("forward")).unwrap_or("").trim().to_string();
            }
        }
        eprintln!("{name}: runs {:.3?} s", step.seconds);
        steps.push(step);
    };
    measure(
        "load",
        1.0,
        &|| {
            let mut c = Command::new(&this);
            c.arg("--load-only").arg(&scan_path);
            c
        },
        true,
    );
    measure(
        "info",
        2.0,
        &|| {
            let mut c = Command::new(&exe);
            c.arg("info").arg(&scan_path);
            c
        },
        false,
    );
    measure(
        "metro",
        15.0,
        &|| {
            let mut c = Command::new(&exe);
            c.args(["metro", "--threads", &threads]).arg(&scan_path).arg(&control_path);
            c
        },
        false,
    );
    measure(
        "param",
        3.0,
        &|| {
            let mut c = Command::new(&exe);
            c.args(["param", "--threads", &threads]).arg(&control_path).arg(&scan_path);
            c
        },
        false,
    );

    let trimesh = args.trimesh.then(|| trimesh_load(&scan_path, args.runs)).flatten();
    let pipeline =
        args.pipeline.then(|| pipeline_run(&exe, &scan_path, &args.dir.join("pipeline"), &threads));

    println!();
    println!(
        "{:<7} {:>8} {:>12} {:>22} {:>10} {:>8} {:>6}",
        "step", "goal s", "median s", "runs s", "wall s", "peak GB", "pass"
    );
    let mut all = true;
    for s in &steps {
        let t = median(s.seconds.clone());
        let pass = t <= s.goal_seconds && s.peak_rss <= 4.0 * GIB;
        all &= pass;
        let runs: Vec<String> = s.seconds.iter().map(|x| format!("{x:.2}")).collect();
        println!(
            "{:<7} {:>8.1} {:>12.3} {:>22} {:>10.3} {:>8.2} {:>6}",
            s.name,
            s.goal_seconds,
            t,
            runs.join(" "),
            median(s.wall.clone()),
            s.peak_rss / GIB,
            if pass { "yes" } else { "NO" }
        );
    }
    println!(
        "(goal: every step's peak RSS <= 4 GB as well; `wall s` is the whole process's median wall time)"
    );
    if let Some(m) = steps.iter().find(|s| s.name == "metro") {
        println!("metro: {}", m.note);
    }
    if let Some(t) = trimesh {
        let ours = median(steps[0].seconds.clone());
        println!("trimesh.load: median {t:.3} s; layermesh load / trimesh = {:.2}", ours / t);
    }
    match pipeline {
        Some((wall, rss, stages)) => {
            let pass = wall <= 180.0 && rss <= 4.0 * GIB;
            all &= pass;
            println!(
                "pipeline (no template, one run): {wall:.1} s (goal 180 s), peak {:.2} GB, pass {}; stages: {stages}",
                rss / GIB,
                if pass { "yes" } else { "NO" }
            );
        }
        None => {
            println!("pipeline (no template): not run (--pipeline runs it; tens of minutes here, issue 18)")
        }
    }
    println!("load average at the end: {}", load_average());
    println!("all goals measured here met: {}", if all { "yes" } else { "no" });
}

/// One `layermesh pipeline` run on the scan into `out` (removed first): wall seconds, peak RSS
/// and each stage's seconds from its report.json.
fn pipeline_run(exe: &Path, scan: &Path, out: &Path, threads: &str) -> (f64, f64, String) {
    if out.exists() {
        std::fs::remove_dir_all(out).expect("remove the previous pipeline output");
    }
    let mut c = Command::new(exe);
    c.args(["pipeline", "--threads", threads, "--scan"]).arg(scan).arg("-o").arg(out);
    let (wall, rss, _) = run(&mut c);
    let report: serde_json::Value = std::fs::read_to_string(out.join("report.json"))
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or_default();
    let stages: Vec<String> = report["stages"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|s| {
                    format!(
                        "{} {:.1} s",
                        s["name"].as_str().unwrap_or("?"),
                        s["seconds"].as_f64().unwrap_or(0.0)
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    eprintln!("pipeline: {wall:.1} s");
    (wall, rss, stages.join(", "))
}

/// The median of `runs` trimesh loads of `path`, timed inside Python, or None when trimesh
/// cannot be imported.
fn trimesh_load(path: &Path, runs: usize) -> Option<f64> {
    let script = "import sys, time, trimesh\n\
                  t = time.perf_counter()\n\
                  m = trimesh.load(sys.argv[1])\n\
                  print(time.perf_counter() - t, len(m.faces))\n";
    let mut times = Vec::new();
    for _ in 0..runs {
        let out =
            Command::new("python3").arg("-c").arg(script).arg(path).stderr(Stdio::null()).output().ok()?;
        if !out.status.success() {
            println!("trimesh: not importable, skipped");
            return None;
        }
        let text = String::from_utf8_lossy(&out.stdout).to_string();
        times.push(text.split_whitespace().next()?.parse().ok()?);
    }
    Some(median(times))
}
