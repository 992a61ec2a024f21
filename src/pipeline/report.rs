//! The run's report: per stage its time, key figures and warnings; Metro per level; sizes;
//! as JSON (report.json, `--json`) and Markdown (report.md).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::{Map, Value, json};

use crate::metro::{DistanceStats, MetroReport};

#[derive(Clone, Debug, PartialEq)]
pub struct StageReport {
    pub name: &'static str,
    pub seconds: f64,
    /// Key figures by name (numbers, strings, small objects).
    pub figures: Map<String, Value>,
    pub warnings: Vec<String>,
}

impl StageReport {
    pub(crate) fn new(name: &'static str) -> StageReport {
        StageReport { name, seconds: 0.0, figures: Map::new(), warnings: Vec::new() }
    }

    /// Adds a typed figures struct's entries (see `figures`).
    pub(crate) fn put(&mut self, figures: &impl serde::Serialize) {
        self.figures.extend(super::figures::entries(figures));
    }

    /// A figure as f64 (None when missing or not a number).
    pub fn number(&self, key: &str) -> Option<f64> {
        self.figures.get(key).and_then(Value::as_f64)
    }
}

/// The model rebuilt at one subdivision level, measured against the scan.
#[derive(Clone, Debug, PartialEq)]
pub struct LevelReport {
    pub level: u32,
    pub vertices: usize,
    pub triangles: usize,
    pub file: String,
    /// Forward: samples on the scan measured against the level mesh; backward the reverse.
    /// Relative figures divide by `metro.diagonal`, the scan's bbox diagonal.
    pub metro: MetroReport,
}

/// Sizes in bytes: the scan against the layered model (paper: 935 KB -> 34 KB).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Sizes {
    /// The scan file as given (None when the scan was not read from a file).
    pub scan_file: Option<u64>,
    /// The scan as binary PLY (positions and triangles only): a format-neutral comparison.
    pub scan_binary_ply: u64,
    pub control_obj: u64,
    pub displacement_png: u64,
    /// The PNG's sidecar (atlas UVs and quantisation).
    pub displacement_sidecar: u64,
    /// The layered model in one file: skeleton, skinned control mesh with its atlas, the map.
    pub layered_glb: u64,
    /// The skeleton and the skinned control mesh alone as .glb bytes (not written): the paper's
    /// comparison (its 34 KB is the control model and skeleton).
    pub control_skeleton_glb: u64,
    /// layered.glb plus the animation and the detail mesh at the top level.
    pub model_glb: u64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct PipelineReport {
    /// Where the results are.
    pub out_dir: PathBuf,
    pub scan: String,
    pub template: Option<String>,
    pub motion: Option<String>,
    /// `"template"` (paper 2.2: fit a generic model), `"no template"` (2.5: simplify) or
    /// `"views"` (section 4: the template fitted to the visual hull of multiple views).
    pub path: &'static str,
    /// The multiple-view input (the rig), for a `"views"` run.
    pub views: Option<String>,
    /// Why no displacement layer was built (None when it was: `param`, `displacement` and
    /// `levels` ran).
    pub displacement_skipped: Option<String>,
    pub options: Value,
    pub stages: Vec<StageReport>,
    pub levels: Vec<LevelReport>,
    pub sizes: Sizes,
    /// Every file written, relative to `out_dir`, with its size.
    pub files: Vec<(String, u64)>,
    pub seconds: f64,
}

fn stats(s: &DistanceStats, diagonal: f64) -> Value {
    json!({
        "max": s.max, "mean": s.mean, "rms": s.rms, "samples": s.samples,
        "max_relative": s.max / diagonal, "mean_relative": s.mean / diagonal, "rms_relative": s.rms / diagonal,
    })
}

impl PipelineReport {
    pub fn stage(&self, name: &str) -> Option<&StageReport> {
        self.stages.iter().find(|s| s.name == name)
    }

    /// Every stage's warnings, prefixed by the stage name.
    pub fn warnings(&self) -> Vec<String> {
        self.stages.iter().flat_map(|s| s.warnings.iter().map(move |w| format!("{}: {w}", s.name))).collect()
    }

    pub(crate) fn placed_in(mut self, dir: &Path) -> PipelineReport {
        self.out_dir = dir.to_path_buf();
        self
    }

    pub fn to_json(&self) -> Value {
        let stages: Vec<Value> = self
            .stages
            .iter()
            .map(|s| json!({"name": s.name, "seconds": s.seconds, "figures": s.figures, "warnings": s.warnings}))
            .collect();
        let levels: Vec<Value> = self
            .levels
            .iter()
            .map(|l| {
                let d = l.metro.diagonal;
                json!({
                    "level": l.level, "vertices": l.vertices, "triangles": l.triangles, "file": l.file,
                    "metro": {
                        "forward": stats(&l.metro.forward, d), "backward": stats(&l.metro.backward, d),
                        "hausdorff": l.metro.hausdorff, "hausdorff_relative": l.metro.hausdorff / d,
                        "diagonal": d,
                    },
                })
            })
            .collect();
        let s = &self.sizes;
        let ratio = |b: u64| {
            if b > 0 {
                json!(s.scan_file.unwrap_or(s.scan_binary_ply) as f64 / b as f64)
            } else {
                Value::Null
            }
        };
        json!({
            "generator": format!("{} {}", super::outdir::GENERATOR, env!("CARGO_PKG_VERSION")),
            "scan": self.scan, "template": self.template, "motion": self.motion, "path": self.path,
            "views": self.views,
            "displacement_layer": {
                "built": self.displacement_skipped.is_none(), "skipped_because": self.displacement_skipped,
            },
            "options": self.options,
            "stages": stages,
            "levels": levels,
            "sizes": {
                "scan_file": s.scan_file, "scan_binary_ply": s.scan_binary_ply,
                "control_obj": s.control_obj, "displacement_png": s.displacement_png,
                "displacement_sidecar": s.displacement_sidecar,
                "layered_glb": s.layered_glb, "model_glb": s.model_glb,
                "control_skeleton_glb": s.control_skeleton_glb,
                "scan_to_layered_ratio": ratio(s.layered_glb),
                // The issue-17 figure: layered.glb against the scan as binary PLY.
                "layered_to_scan_ratio": s.layered_glb as f64 / s.scan_binary_ply.max(1) as f64,
            },
            "files": self.files.iter().map(|(f, b)| json!({"file": f, "bytes": b})).collect::<Vec<_>>(),
            "warnings": self.warnings(),
            "seconds": self.seconds,
        })
    }

    pub fn to_markdown(&self) -> String {
        let mut md = String::new();
        let _ = writeln!(md, "# layermesh pipeline report\n");
        let _ = writeln!(md, "- scan: `{}`", self.scan);
        let _ = writeln!(md, "- path: {}", self.path);
        if let Some(v) = &self.views {
            let _ = writeln!(md, "- views: `{v}`");
        }
        if let Some(t) = &self.template {
            let _ = writeln!(md, "- template: `{t}`");
        }
        let _ = writeln!(
            md,
            "- motion: {}",
            self.motion.as_deref().map_or("built in".into(), |m| format!("`{m}`"))
        );
        let _ = writeln!(md, "- total time: {:.2} s\n", self.seconds);

        let _ = writeln!(md, "## Stages\n\n| stage | seconds | key figures | warnings |\n|---|---:|---|---|");
        for s in &self.stages {
            let figures: Vec<String> = s.figures.iter().map(|(k, v)| format!("{k} {}", short(v))).collect();
            let warnings = if s.warnings.is_empty() { "-".to_string() } else { s.warnings.join("; ") };
            let _ = writeln!(md, "| {} | {:.2} | {} | {} |", s.name, s.seconds, figures.join(", "), warnings);
        }

        if let Some(why) = &self.displacement_skipped {
            let _ = writeln!(
                md,
                "\n## Displacement layer\n\nNot built (no map, no levels): {why}.\n\n\
                 Sizes below count the control model alone."
            );
        }
        if !self.levels.is_empty() {
            let _ = writeln!(
                md,
                "\n## Surface error per level (Metro, relative to the scan's diagonal)\n\n\
             Forward: samples on the scan measured against the rebuilt model; backward: the reverse.\n\n\
             | level | triangles | forward mean | forward rms | forward max | backward mean | backward rms | backward max |\n\
             |---:|---:|---:|---:|---:|---:|---:|---:|"
            );
            for l in &self.levels {
                let (f, b, d) = (&l.metro.forward, &l.metro.backward, l.metro.diagonal);
                let _ = writeln!(
                    md,
                    "| {} | {} | {:.3e} | {:.3e} | {:.3e} | {:.3e} | {:.3e} | {:.3e} |",
                    l.level,
                    l.triangles,
                    f.mean / d,
                    f.rms / d,
                    f.max / d,
                    b.mean / d,
                    b.rms / d,
                    b.max / d
                );
            }
        }
        if let Some(l) = self.levels.first() {
            let _ = writeln!(md, "\nScan diagonal: {:.6}.", l.metro.diagonal);
        }

        let s = &self.sizes;
        let kb = |b: u64| format!("{:.1} KB", b as f64 / 1000.0);
        let _ = writeln!(md, "\n## Sizes\n\n| what | size |\n|---|---:|");
        if let Some(f) = s.scan_file {
            let _ = writeln!(md, "| scan file | {} |", kb(f));
        }
        let _ = writeln!(md, "| scan as binary PLY | {} |", kb(s.scan_binary_ply));
        let _ = writeln!(md, "| control.obj | {} |", kb(s.control_obj));
        let _ = writeln!(
            md,
            "| displacement.png (+ sidecar) | {} (+ {}) |",
            kb(s.displacement_png),
            kb(s.displacement_sidecar)
        );
        let _ = writeln!(
            md,
            "| skeleton + skinned control mesh as .glb (the paper's 34 KB figure) | {} |",
            kb(s.control_skeleton_glb)
        );
        let _ =
            writeln!(md, "| layered.glb (skeleton, skinned control, atlas, map) | {} |", kb(s.layered_glb));
        let _ = writeln!(
            md,
            "| layered.glb / scan as binary PLY | {:.3} |",
            s.layered_glb as f64 / s.scan_binary_ply.max(1) as f64
        );
        let _ = writeln!(md, "| model.glb (+ animation and level-L detail mesh) | {} |", kb(s.model_glb));

        let _ = writeln!(md, "\n## Pictures\n");
        for (f, _) in self.files.iter().filter(|(f, _)| f.ends_with(".png") && f.starts_with("pictures/")) {
            let _ = writeln!(md, "![{f}]({f})");
        }
        let _ = writeln!(md, "\n## Files\n\n| file | bytes |\n|---|---:|");
        for (f, b) in &self.files {
            let _ = writeln!(md, "| {f} | {b} |");
        }
        md
    }
}

/// A figure for the Markdown table: numbers to 4 significant digits.
fn short(v: &Value) -> String {
    match v {
        Value::Number(n) if n.is_f64() => {
            let x = n.as_f64().unwrap_or(f64::NAN);
            if x != 0.0 && (x.abs() < 1e-2 || x.abs() >= 1e5) {
                format!("{x:.3e}")
            } else {
                format!("{x:.4}")
            }
        }
        Value::String(s) => s.clone(),
        Value::Object(m) => {
            let parts: Vec<String> = m.iter().map(|(k, v)| format!("{k} {}", short(v))).collect();
            format!("({})", parts.join(", "))
        }
        // Long lists (triangle indices) stay in report.json; the table shows their start.
        Value::Array(a) if a.len() > 8 => {
            let head: Vec<String> = a.iter().take(8).map(short).collect();
            format!("[{}, ... {} in all, see report.json]", head.join(", "), a.len())
        }
        other => other.to_string(),
    }
}
