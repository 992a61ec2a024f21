//! The command line as read (flags and positionals), the file readers and output checks the
//! commands share, and the progress bar.

use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::Mutex;
use std::time::Instant;

use glam::{DVec3, Vec3};
use layermesh::mesh::{self, Mesh};

pub(crate) struct Args {
    pub(crate) positional: Vec<String>,
    pub(crate) flags: Vec<(String, Option<String>)>,
}

/// Options that take a value.
pub(crate) const VALUED: &[&str] = &[
    "--samples",
    "--edge-samples",
    "--seed",
    "--diagonal",
    "--threads",
    "-o",
    "--max-abs-d",
    "--fold-samples",
    "--fold-guard",
    "--faces",
    "--max-error",
    "--max-error-relative",
    "--lock-edges",
    "--lock-vertices",
    "--max-normal-deviation",
    "--min-quality",
    "--param",
    "--size",
    "--width",
    "--height",
    "--gutter",
    "--level",
    "--against",
    "--landmarks",
    "--exclude",
    "--fix",
    "--shape-weight",
    "--data-weight",
    "--landmark-weight",
    "--initial-sigma",
    "--final-sigma",
    "--anneal-rate",
    "--iterations",
    "--tolerance",
    "--refine",
    "--model",
    "--motion",
    "--clip",
    "--control",
    "--detail",
    "--displacement",
    "--map",
    "--map-step",
    "--scale",
    "--frames",
    "--step",
    "--scan",
    "--template",
    "--metro-samples",
    "--joints",
    "--picture-size",
    "--scan-triangles",
    "--up",
    "--resolution",
    "--bounds",
    "--threshold",
    "--outside",
    "--smooth",
    "--jobs",
    "--views",
];

pub(crate) fn parse_args(raw: &[String]) -> Result<Args, String> {
    parse_args_with_switches(raw, &[])
}

/// [`parse_args`], with `switches` taking no value in this command (`pipeline --displacement`,
/// where `animate --displacement DISP` takes one).
pub(crate) fn parse_args_with_switches(raw: &[String], switches: &[&str]) -> Result<Args, String> {
    let mut positional = Vec::new();
    let mut flags = Vec::new();
    let mut it = raw.iter();
    while let Some(a) = it.next() {
        if a.starts_with("--") || a == "-o" {
            let (name, inline) = match a.split_once('=') {
                Some((n, v)) => (n.to_string(), Some(v.to_string())),
                None => (a.clone(), None),
            };
            if VALUED.contains(&name.as_str()) && !switches.contains(&name.as_str()) {
                let v = match inline {
                    Some(v) => v,
                    None => it.next().cloned().ok_or_else(|| format!("{name} needs a value"))?,
                };
                flags.push((name, Some(v)));
            } else {
                flags.push((name, None));
            }
        } else {
            positional.push(a.clone());
        }
    }
    Ok(Args { positional, flags })
}

impl Args {
    pub(crate) fn has(&self, name: &str) -> bool {
        self.flags.iter().any(|(n, _)| n == name)
    }
    pub(crate) fn value(&self, name: &str) -> Option<&str> {
        self.flags.iter().rev().find(|(n, _)| n == name).and_then(|(_, v)| v.as_deref())
    }
    pub(crate) fn number<T: std::str::FromStr>(&self, name: &str) -> Result<Option<T>, String> {
        self.value(name)
            .map(|v| v.parse::<T>().map_err(|_| format!("{name}: '{v}' is not a valid number")))
            .transpose()
    }
    pub(crate) fn only(&self, allowed: &[&str]) -> Result<(), String> {
        for (n, _) in &self.flags {
            if !allowed.contains(&n.as_str()) {
                return Err(format!("unknown option {n}"));
            }
        }
        Ok(())
    }
}

pub(crate) fn load(path: &str) -> Result<Mesh, String> {
    mesh::io::load(Path::new(path)).map(|(m, _)| m).map_err(|e| e.to_string())
}

/// A one-line progress bar on stderr when it is a terminal; otherwise nothing, or with
/// [`Bar::with_lines`] a plain percentage line at most once a second.
pub(crate) struct Bar {
    pub(crate) label: &'static str,
    pub(crate) tty: bool,
    pub(crate) lines: bool,
    pub(crate) last: Mutex<i32>,
    /// Without a terminal: when the bar started or last printed a line.
    pub(crate) last_line: Mutex<Instant>,
}

/// Without a terminal, a bar prints at most one line per this many seconds (logs stay short:
/// a stage shorter than this prints none).
pub(crate) const LINE_INTERVAL_SECONDS: f64 = 1.0;

impl Bar {
    pub(crate) fn new(label: &'static str) -> Bar {
        Bar {
            label,
            tty: std::io::stderr().is_terminal(),
            lines: false,
            last: Mutex::new(-1),
            last_line: Mutex::new(Instant::now()),
        }
    }
    pub(crate) fn with_lines(label: &'static str) -> Bar {
        Bar { lines: true, ..Bar::new(label) }
    }
    pub(crate) fn report(&self, f: f32) -> ControlFlow<()> {
        if !self.tty && self.lines {
            let pct = (f * 100.0) as i32;
            let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
            let mut last_line = self.last_line.lock().unwrap_or_else(|e| e.into_inner());
            if pct > *last && last_line.elapsed().as_secs_f64() >= LINE_INTERVAL_SECONDS {
                *last = pct;
                *last_line = Instant::now();
                eprintln!("{}: {pct:3}%", self.label);
            }
        }
        if self.tty {
            let pct = (f * 100.0) as i32;
            let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
            if pct != *last {
                *last = pct;
                let filled = (pct / 4) as usize;
                eprint!("\r{} [{}{}] {pct:3}%", self.label, "#".repeat(filled), " ".repeat(25 - filled));
                if f >= 1.0 {
                    eprintln!();
                }
            }
        }
        ControlFlow::Continue(())
    }
}

/// Reads a vertex index file (layermesh::simplify::locks): after removing `#` comments, every
/// non-blank line holds exactly `per_line` (None: any number of) whitespace-separated 0-based
/// vertex indices below `vertex_count`. Returns each line's indices with its 1-based line number.
pub(crate) fn read_index_file(
    path: &str,
    per_line: Option<usize>,
    vertex_count: usize,
) -> Result<Vec<(usize, Vec<u32>)>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: cannot read file: {e}"))?;
    layermesh::simplify::locks::parse_index_lines(&text, path, per_line, vertex_count)
}

/// Reads a text file line by line (layermesh::simplify::locks::parse_fields_lines).
pub(crate) fn read_fields_file<T>(
    path: &str,
    parse: impl FnMut(&dyn Fn(String) -> String, &[&str]) -> Result<T, String>,
) -> Result<Vec<(usize, T)>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: cannot read file: {e}"))?;
    layermesh::simplify::locks::parse_fields_lines(&text, path, parse)
}

/// Fails unless `path`'s directory exists and a file can be created there (checked before a
/// long run, not after it). Outputs are written to a temporary file renamed into place.
pub(crate) fn check_output_dir(option: &str, path: &str) -> Result<(), String> {
    match Path::new(path).parent() {
        Some(dir) if !dir.as_os_str().is_empty() && !dir.is_dir() => {
            Err(format!("{option} {path}: directory {} does not exist", dir.display()))
        }
        _ => layermesh::files::check_writable(Path::new(path)).map_err(|e| format!("{option} {e}")),
    }
}

/// Fails unless `path` ends in .obj or .ply and its directory exists.
pub(crate) fn check_mesh_output(option: &str, path: &str) -> Result<(), String> {
    let ext = Path::new(path).extension().and_then(|e| e.to_str()).unwrap_or("");
    if !(ext.eq_ignore_ascii_case("obj") || ext.eq_ignore_ascii_case("ply")) {
        return Err(format!("{option} {path}: unsupported mesh file; expected .obj or .ply"));
    }
    check_output_dir(option, path)
}

/// Bounding-box diagonal of the points the fit sees (what its tolerance is relative to).
pub(crate) fn points_diagonal(points: impl Iterator<Item = Vec3>) -> f64 {
    let (lo, hi) = points
        .fold((DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)), |(lo, hi), p| {
            (lo.min(p.as_dvec3()), hi.max(p.as_dvec3()))
        });
    (hi - lo).length()
}

pub(crate) fn median_ms(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() { 0.0 } else { 1000.0 * v[v.len() / 2] }
}

/// What a panic carried, for a failed scan's error message.
pub(crate) fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    match (panic.downcast_ref::<&str>(), panic.downcast_ref::<String>()) {
        (Some(s), _) => s.to_string(),
        (_, Some(s)) => s.clone(),
        _ => "unknown panic".into(),
    }
}
