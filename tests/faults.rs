//! Faults (issue 20): processes killed mid-write, full disks, unwritable outputs, absurd sizes.
//! Every output of the CLI and of the library's save/export functions is written to a temporary
//! file beside it and renamed into place, so the final name never holds a partial file.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use glam::Vec3;
use layermesh::Mesh;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_layermesh"))
}

fn dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("faults")
        .join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// An octahedron subdivided `n` x `n` per face and pushed onto the sphere of radius `r(dir)`.
fn sphere(n: u32, r: impl Fn(Vec3) -> f32) -> Mesh {
    let axes = [Vec3::X, Vec3::NEG_X, Vec3::Y, Vec3::NEG_Y, Vec3::Z, Vec3::NEG_Z];
    let faces = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]];
    let (mut p, mut t) = (Vec::new(), Vec::new());
    for f in faces {
        let mut index = std::collections::HashMap::new();
        for j in 0..=n {
            for i in 0..=(n - j) {
                let q = (axes[f[0]] * (n - i - j) as f32 + axes[f[1]] * i as f32 + axes[f[2]] * j as f32)
                    / n as f32;
                let d = q.normalize();
                index.insert((i, j), p.len() as u32);
                p.push(d * r(d));
            }
        }
        for j in 0..n {
            for i in 0..(n - j) {
                let (a, b, c) = (index[&(i, j)], index[&(i + 1, j)], index[&(i, j + 1)]);
                t.push([a, b, c]);
                if i + j + 1 < n {
                    t.push([b, index[&(i + 1, j + 1)], c]);
                }
            }
        }
    }
    Mesh::new(p, t).unwrap().weld(0.0).unwrap().0
}

fn bumpy(d: Vec3) -> f32 {
    1.0 + 0.03 * (3.0 * d.x + 1.0).sin() * (2.0 * d.y).cos() + 0.02 * (4.0 * d.z).sin()
}

/// A control (2 x 2 per face), its displacement map (bake of a bumpy sphere) in `dir`.
fn control_and_map(dir: &Path) -> (PathBuf, PathBuf) {
    let control = dir.join("control.obj");
    let detail = dir.join("detail.obj");
    layermesh::mesh::io::save(&sphere(2, |_| 1.0), &control).unwrap();
    layermesh::mesh::io::save(&sphere(12, bumpy), &detail).unwrap();
    let map = dir.join("map.exr");
    let out = bin().args(["bake", s(&control), s(&detail), "-o", s(&map), "--size", "64"]).output().unwrap();
    assert!(out.status.success(), "bake: {}", String::from_utf8_lossy(&out.stderr));
    (control, map)
}

fn spawn_quiet(cmd: &mut Command) -> Child {
    cmd.stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap()
}

/// Files in `dir` whose name holds the temporary-file marker.
fn temporaries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".lm-tmp-"))
        .collect()
}

/// Issue 20 defect 1 (CLI): `metro A B --samples 2^40` aborted ("memory allocation of
/// 38654705736 bytes failed"). It now runs in bounded memory (here killed after 2 s).
#[test]
fn cli_metro_at_the_maximum_sample_count_runs_in_bounded_memory() {
    let d = dir("metro-max");
    let a = d.join("a.obj");
    layermesh::mesh::io::save(&sphere(2, |_| 1.0), &a).unwrap();
    let mut child =
        spawn_quiet(bin().args(["metro", s(&a), s(&a), "--samples", "1099511627776", "--threads", "1"]));
    std::thread::sleep(Duration::from_secs(2));
    let status = child.try_wait().unwrap();
    let rss_kib = std::fs::read_to_string(format!("/proc/{}/status", child.id()))
        .ok()
        .and_then(|t| t.lines().find(|l| l.starts_with("VmRSS:")).map(|l| l.to_string()))
        .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse::<u64>().ok()));
    let _ = child.kill();
    let _ = child.wait();
    assert!(status.is_none(), "the process ended: {status:?}");
    let rss = rss_kib.expect("VmRSS of the running process");
    assert!(rss < 200 * 1024, "resident {rss} KiB");
}

/// A kill at any moment of `rebuild -o OUT.obj` leaves OUT either absent or complete (equal to
/// an uninterrupted run's), never a prefix.
#[test]
fn a_kill_mid_write_never_leaves_a_partial_output() {
    let d = dir("kill");
    let (control, map) = control_and_map(&d);
    let reference = d.join("reference.obj");
    let run = |out: &Path| {
        let mut c = bin();
        c.args(["rebuild", s(&control), s(&map), "--level", "6", "-o", s(out), "--threads", "1"]);
        c
    };
    let start = Instant::now();
    let status = run(&reference).stdout(Stdio::null()).status().unwrap();
    let full = start.elapsed();
    assert!(status.success());
    let expected = std::fs::read(&reference).unwrap();
    assert!(expected.len() > 1 << 20, "{} bytes", expected.len());
    let (mut absent, mut complete) = (0, 0);
    for k in 0..24u32 {
        let out = d.join(format!("out{k}.obj"));
        let mut child = spawn_quiet(&mut run(&out));
        // Spread the kills over the whole run, the write at its end included.
        std::thread::sleep(full.mul_f64(f64::from(k) / 20.0));
        let _ = child.kill();
        let _ = child.wait();
        match std::fs::read(&out) {
            Err(_) => absent += 1,
            Ok(bytes) => {
                assert!(
                    bytes == expected,
                    "kill {k}: {} bytes under the final name, expected {}",
                    bytes.len(),
                    expected.len()
                );
                complete += 1;
            }
        }
    }
    println!("24 kills over {full:?}: {absent} outputs absent, {complete} complete, 0 partial");
    assert!(absent > 0, "no kill landed before the rename");
}

/// Root may mount a 1 MB tmpfs; returns its mount point, or None (with a message) where the
/// mount is refused.
fn tiny_tmpfs(name: &str) -> Option<PathBuf> {
    let point = dir(name);
    let out = Command::new("mount").args(["-t", "tmpfs", "-o", "size=1m", "tmpfs", s(&point)]).output();
    match out {
        Ok(o) if o.status.success() => Some(point),
        Ok(o) => {
            println!("SKIPPED: cannot mount a 1 MB tmpfs: {}", String::from_utf8_lossy(&o.stderr).trim());
            None
        }
        Err(e) => {
            println!("SKIPPED: cannot run mount: {e}");
            None
        }
    }
}

struct Unmount(PathBuf);

impl Drop for Unmount {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// Writing to a full filesystem is IO naming the path, and leaves neither the output nor a
/// temporary file behind (CLI and library).
#[test]
fn a_full_disk_gives_io_and_leaves_nothing() {
    let Some(point) = tiny_tmpfs("full") else { return };
    let _guard = Unmount(point.clone());
    let d = dir("full-inputs");
    let (control, map) = control_and_map(&d);
    let out = point.join("big.obj");
    let o = bin().args(["rebuild", s(&control), s(&map), "--level", "6", "-o", s(&out)]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains(s(&out)) && err.contains("No space left"), "{err}");
    assert!(!out.exists(), "a partial output was left");
    assert!(temporaries(&point).is_empty(), "{:?}", temporaries(&point));

    // The library: a mesh too large for the disk, then a parameterisation.
    let big = sphere(160, bumpy);
    let path = point.join("lib.ply");
    match layermesh::mesh::io::save(&big, &path) {
        Err(layermesh::Error::Io { path: p, message }) => {
            assert!(p.ends_with("lib.ply") && message.contains("No space left"), "{p}: {message}")
        }
        other => panic!("expected Io, got {other:?}"),
    }
    assert!(!path.exists());
    assert!(temporaries(&point).is_empty(), "{:?}", temporaries(&point));
    // A small file still fits afterwards: the failed writes freed their space.
    layermesh::mesh::io::save(&sphere(2, |_| 1.0), &point.join("small.obj")).unwrap();
}

/// An output that cannot be created fails at once, with IO naming the path, before the work.
#[test]
fn an_unwritable_output_fails_before_the_work() {
    let d = dir("unwritable");
    let scan = d.join("scan.obj");
    layermesh::mesh::io::save(&sphere(40, bumpy), &scan).unwrap();
    let not_a_dir = d.join("file");
    std::fs::write(&not_a_dir, "x").unwrap();
    let outputs = [
        d.join("missing-dir").join("c.obj"),
        not_a_dir.join("c.obj"),
        d.clone(), // a directory
    ];
    for out in &outputs {
        let start = Instant::now();
        let o = bin().args(["simplify", s(&scan), "--faces", "20", "-o", s(out)]).output().unwrap();
        let took = start.elapsed();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success());
        assert!(err.contains(s(out)), "{err}");
        assert!(took < Duration::from_secs(2), "{took:?}: {err}");
        let o = bin().args(["param", s(&scan), s(&scan), "-o", s(out)]).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(s(out)), "{err}");
    }
}
