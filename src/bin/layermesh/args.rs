//! The value parser, file readers and output checks the commands share, and the progress bar.

use std::io::IsTerminal;
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::{Mutex, OnceLock};
use std::time::Instant;

use glam::{DVec3, Vec3};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use layermesh::mesh::{self, Mesh};

/// clap's value parser for numbers: the number, or "'X' is not a valid number" (clap prefixes
/// the option).
pub(crate) fn number<T: std::str::FromStr>(value: &str) -> Result<T, String> {
    value.parse::<T>().map_err(|_| format!("'{value}' is not a valid number"))
}

/// clap's value parser for a word from a list: the list goes into the help and the shell
/// completions, and the word is taken as given, for the command to check with its own message
/// (`--outside: 'x' is not 'keep' or 'carve'`).
#[derive(Clone)]
pub(crate) struct Choices(pub(crate) &'static [&'static str]);

impl clap::builder::TypedValueParser for Choices {
    type Value = String;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<String, clap::Error> {
        clap::builder::StringValueParser::new().parse_ref(cmd, arg, value)
    }

    fn possible_values(&self) -> Option<Box<dyn Iterator<Item = clap::builder::PossibleValue> + '_>> {
        Some(Box::new(self.0.iter().map(|v| clap::builder::PossibleValue::new(*v))))
    }
}

/// `--threads N` and `--json`, flattened into every command that runs in parallel.
#[derive(clap::Args)]
pub(crate) struct CommonArgs {
    /// Worker threads (0: all cores)
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = number::<usize>)]
    pub(crate) threads: usize,
    #[command(flatten)]
    pub(crate) output: JsonArg,
}

/// `--json`, flattened into every command (through [`CommonArgs`] where it has `--threads`).
#[derive(clap::Args)]
pub(crate) struct JsonArg {
    /// One JSON object on stdout
    #[arg(long)]
    pub(crate) json: bool,
}

/// `--weld` of the commands that read a DETAIL mesh (`param`, `bake`).
#[derive(clap::Args)]
pub(crate) struct WeldDetailArg {
    /// Weld DETAIL's vertices at identical positions first
    #[arg(long)]
    pub(crate) weld: bool,
}

impl WeldDetailArg {
    /// DETAIL as read, or with --weld its vertices at identical positions merged.
    pub(crate) fn apply(&self, detail: Mesh) -> Result<Mesh, String> {
        match self.weld {
            true => detail.weld(0.0).map(|(w, _)| w).map_err(|e| e.to_string()),
            false => Ok(detail),
        }
    }
}

/// `--no-metro` of the commands that measure their result with metro (`simplify`, `fit`).
#[derive(clap::Args)]
pub(crate) struct NoMetroArg {
    /// Do not measure the result with metro
    #[arg(long)]
    pub(crate) no_metro: bool,
}

/// `--fold-guard K` / `--no-fold-guard` of the commands that simplify injectively (`simplify`,
/// `pipeline`): the guard is on by default (the library's `fold_guard`, 1).
#[derive(clap::Args)]
pub(crate) struct FoldGuardArgs {
    /// The fold guard's reach (> 0; default 1): reject collapses that fold the mapping
    #[arg(long, value_name = "K", value_parser = number::<f64>)]
    pub(crate) fold_guard: Option<f64>,
    /// Turn the fold guard off
    #[arg(long, conflicts_with = "fold_guard")]
    pub(crate) no_fold_guard: bool,
}

impl FoldGuardArgs {
    /// The guard asked for, over the library's `default`.
    pub(crate) fn resolve(&self, default: Option<f64>) -> Option<f64> {
        if self.no_fold_guard { None } else { self.fold_guard.or(default) }
    }
}

/// `--picture-size N` of the commands that draw the pipeline's pictures (`pipeline`, `demo`).
#[derive(clap::Args)]
pub(crate) struct PictureSizeArg {
    /// Size of the pictures in pixels
    #[arg(long, value_name = "N", value_parser = number::<u32>)]
    pub(crate) picture_size: Option<u32>,
}

pub(crate) fn load(path: &str) -> Result<Mesh, String> {
    mesh::io::load(Path::new(path)).map(|(m, _)| m).map_err(|e| e.to_string())
}

/// A progress bar on stderr: indicatif's when stderr is a terminal; otherwise nothing, or with
/// [`Bar::with_lines`] a plain percentage line at most once a second.
pub(crate) struct Bar {
    pub(crate) label: &'static str,
    pub(crate) tty: bool,
    pub(crate) lines: bool,
    /// Without a terminal: the last percentage printed.
    pub(crate) last: Mutex<i32>,
    /// Without a terminal: when the bar started or last printed a line.
    pub(crate) last_line: Mutex<Instant>,
    /// On a terminal: the bar, made at the first report (a stage that reports nothing draws
    /// nothing).
    pub(crate) bar: OnceLock<ProgressBar>,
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
            bar: OnceLock::new(),
        }
    }
    pub(crate) fn with_lines(label: &'static str) -> Bar {
        let mut bar = Bar::new(label);
        bar.lines = true;
        bar
    }
    pub(crate) fn report(&self, f: f32) -> ControlFlow<()> {
        if self.tty {
            self.draw(f);
        } else if self.lines {
            self.line(f, Instant::now());
        }
        ControlFlow::Continue(())
    }

    /// The terminal bar at fraction `f` (indicatif limits the redraws), finished at 1.
    fn draw(&self, f: f32) {
        let bar = self.bar.get_or_init(|| {
            let style =
                ProgressStyle::with_template("{prefix:>12} [{bar:30}] {percent:>3}%  {elapsed} (eta {eta})")
                    .unwrap_or_else(|_| ProgressStyle::default_bar())
                    .progress_chars("#>-");
            ProgressBar::with_draw_target(Some(1000), ProgressDrawTarget::stderr())
                .with_style(style)
                .with_prefix(self.label)
        });
        bar.set_position((f.clamp(0.0, 1.0) * 1000.0) as u64);
        if f >= 1.0 && !bar.is_finished() {
            bar.finish();
            // indicatif leaves the cursor after the bar: what follows starts a line of its own.
            eprintln!();
        }
    }

    /// Without a terminal: "LABEL:  NN%" when the percentage grew and `LINE_INTERVAL_SECONDS`
    /// passed since the start or the last line; true when a line was printed.
    pub(crate) fn line(&self, f: f32, now: Instant) -> bool {
        let pct = (f * 100.0) as i32;
        let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
        let mut last_line = self.last_line.lock().unwrap_or_else(|e| e.into_inner());
        if pct > *last && now.saturating_duration_since(*last_line).as_secs_f64() >= LINE_INTERVAL_SECONDS {
            *last = pct;
            *last_line = now;
            eprintln!("{}: {pct:3}%", self.label);
            return true;
        }
        false
    }
}

impl Drop for Bar {
    /// A terminal bar left unfinished (a stage that failed or ended early) stays as drawn, and
    /// the next output starts on a line of its own.
    fn drop(&mut self) {
        if let Some(bar) = self.bar.get().filter(|b| !b.is_finished()) {
            bar.abandon();
            eprintln!();
        }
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

#[cfg(test)]
mod tests {
    use std::time::{Duration, Instant};

    use super::{Bar, LINE_INTERVAL_SECONDS};

    #[test]
    fn plain_lines_come_at_most_once_a_second_and_only_when_the_percentage_grows() {
        let mut bar = Bar::with_lines("stage");
        bar.tty = false;
        let t0 = *bar.last_line.lock().unwrap();
        let at = |s: f64| t0 + Duration::from_secs_f64(s);
        // Reports every 10 ms for 3.5 s, the fraction growing steadily: one line a second.
        let printed = (0..350).filter(|&k| bar.line(k as f32 / 350.0, at(k as f64 * 0.01))).count();
        assert_eq!(printed, (3.5 / LINE_INTERVAL_SECONDS) as usize);
        // A second later, but no progress: no line; then progress: a line.
        assert!(!bar.line(3.0 / 350.0, at(10.0)));
        assert!(bar.line(0.999, at(10.0)));
        // A clock that goes backwards (or a stage shorter than the interval) prints nothing.
        let fresh = Bar::with_lines("short");
        assert!(!fresh.line(1.0, Instant::now() - Duration::from_secs(5)));
    }

    #[test]
    fn the_command_line_definition_is_consistent() {
        crate::cli::command().debug_assert();
    }
}
