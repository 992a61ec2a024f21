//! The whole pipeline in one call (paper Figure 2): a scan in, a layered, animated model out,
//! with a report of every stage and pictures of the results.
//!
//! Stages, in order (their names appear in progress, errors and the report):
//! - `hull` (multiple views only, [`run_views`]): the visual hull of the silhouettes
//!   ([`crate::hull::visual_hull`], paper section 4), written as `hull.ply`; it is the scan of
//!   the stages that follow.
//! - `load`: the scan (and template, motion) read and checked; the scan welded at identical
//!   positions.
//! - `control`: without a template (paper 2.5) the injective simplification makes the control
//!   mesh; with one (paper 2.2) the generic model is aligned and posed by its skeleton
//!   ([`crate::fit::pose_to_data`]), then fitted ([`crate::fit::fit`]).
//! - `param`: the normal-volume parameterisation of the scan over the control mesh (2.3) and
//!   its injectivity and fold tests.
//! - `displacement`: the atlas and the bake (2.4), written as a 16-bit PNG and a float EXR.
//! - `levels`: the model rebuilt at subdivision levels 0..L from the map, Metro per level.
//! - `skin`: the skeleton (the template's refitted into the control, or an automatic chain
//!   along the principal axis) and skin weights (the template's, or bone heat).
//! - `animation`: the clip (the given motion retargeted, the template's own, or a built-in
//!   sway cycle), the animated detail, and the glTF exports, read back to validate them.
//! - `pictures`: the scan, control, level L, error heat map, map and animation frames.
//! - `report`: report.json and report.md.
//!
//! From multiple views ([`run_views`], paper section 4) the template is required, it is fitted to
//! the hull by closest-point matching with the shape constraints (on hull data RPM wraps the
//! head in a hood: docs/hull.md), and the displacement layer (`param`, `displacement`,
//! `levels`) is skipped unless [`Views::displacement`] asks for it: the hull's extra volume
//! between the limbs is not detail (the paper animates hull data without one).
//!
//! Everything is written into a staging directory beside the output directory and moved into
//! place only when every stage has succeeded: a failed run leaves no files presented as results.

mod demo_run;
mod figures;
mod outdir;
mod pictures;
mod report;
mod stages;
mod tearing;
mod validate;

use std::fmt;
use std::path::{Path, PathBuf};

use crate::error::Error;
use crate::hull::{Camera, HullOptions, Silhouette};
use crate::mesh::Mesh;
use crate::skin::{Clip, GltfModel, Skeleton, SkinWeights};

pub use demo_run::{DemoReport, DemoRunOptions, run_demo};
pub(crate) use outdir::GENERATOR;
pub use report::{LevelReport, PipelineReport, Sizes, StageReport};

/// A generic model with a skeleton (paper 2.2): the mesh at its bind pose and its skin.
#[derive(Clone, Debug)]
pub struct Template {
    pub name: String,
    pub mesh: Mesh,
    pub skeleton: Skeleton,
    /// One entry per mesh vertex.
    pub weights: SkinWeights,
    /// The model's own animations; the first animates the result when no motion is given.
    pub clips: Vec<Clip>,
}

impl Template {
    pub fn from_gltf(name: impl Into<String>, model: GltfModel) -> Template {
        Template {
            name: name.into(),
            mesh: model.mesh,
            skeleton: model.skeleton,
            weights: model.weights,
            clips: model.clips,
        }
    }
}

/// A motion clip with the skeleton it was recorded on (retargeted onto the model's).
#[derive(Clone, Debug)]
pub struct Motion {
    pub name: String,
    pub skeleton: Skeleton,
    pub clip: Clip,
}

/// The pipeline's inputs.
#[derive(Clone, Copy, Debug)]
pub struct Inputs<'a> {
    pub scan: &'a Mesh,
    /// Shown in reports (a path or a description).
    pub scan_name: &'a str,
    /// The scan file's size, for the size comparison; None when it was not read from a file.
    pub scan_bytes: Option<u64>,
    pub template: Option<&'a Template>,
    pub motion: Option<&'a Motion>,
}

/// The multiple-view input of [`run_views`] (paper section 4): calibrated silhouettes, from which
/// the visual hull is carved.
#[derive(Clone, Copy, Debug)]
pub struct Views<'a> {
    pub cameras: &'a [Camera],
    /// One per camera.
    pub silhouettes: &'a [Silhouette],
    /// Shown in reports (the rig file's path or a description).
    pub name: &'a str,
    pub hull: &'a HullOptions,
    /// Build the displacement layer (parameterisation, map, levels) over the hull as over a
    /// scan; off by default: hull data is too noisy for one (paper section 4).
    pub displacement: bool,
}

/// Why [`run_views`] builds no displacement layer by default (in report.json and report.md).
pub(crate) const NO_LAYER_REASON: &str = "multiple-view data: the visual hull is too noisy for a displacement layer \
     (its extra volume between the limbs and the body, where no camera separates them, is not surface detail); \
     the paper animates hull data without one (section 4). --displacement builds one all the same";

/// [`PipelineOptions::map_step`]'s default: the step follows the level
/// ([`PipelineOptions::map_step_relative`]).
pub const MAP_STEP_AUTO: f64 = -1.0;
/// The automatic step at level 3, halved per level above (doubled per level below).
pub(crate) const AUTO_MAP_STEP_LEVEL3: f64 = 6.4e-5;

#[derive(Clone, Debug, PartialEq)]
pub struct PipelineOptions {
    /// Control-mesh triangles without a template (the injective simplification's target).
    pub faces: usize,
    /// Displacement map width and height; 0 (the default) chooses it from the scan: two texels
    /// per median scan edge (finer where the rebuilt level has more triangles than the scan),
    /// a power of two in 256..=4096.
    pub map_size: u32,
    /// The 16-bit PNG's quantisation step, relative to the scan's diagonal, in [0, 1e-3] (0 =
    /// the finest step the value range allows), or [`MAP_STEP_AUTO`] (the default): 6.4e-5 at
    /// level 3, halved per level above and doubled per level below, because each level's own
    /// error is about half the one below. At level 3 it rounds by at most 3.2e-5 of the
    /// diagonal (RMS 1.8e-5), which moved the level-3 Metro mean by 0.45 % on the horse and
    /// 0.56 % on the statue (each level vertex interpolates four texels) and made their maps
    /// 0.60x and 0.57x the bytes of 8e-6 (docs/displacement.md, with a table per level). The levels, `layered.glb` and
    /// `model.glb` use the rounded values; the EXR keeps them exact.
    pub map_step: f64,
    /// Highest subdivision level rebuilt (levels 0..=level).
    pub level: u32,
    /// Metro face samples (and as many edge samples) per direction and level.
    pub metro_samples: u64,
    /// Fold-test samples of the parameterisation check.
    pub fold_samples: u64,
    /// Joints of the automatic skeleton (no template).
    pub chain_joints: usize,
    /// The built-in cycle: length in seconds and largest joint rotation in degrees.
    pub cycle_seconds: f64,
    pub cycle_degrees: f64,
    /// Side of the square pictures, in pixels.
    pub picture_size: u32,
    /// The scan's up direction, for the pictures' camera (default +y).
    pub up: [f64; 3],
    /// Animation frames pictured.
    pub animation_pictures: usize,
    /// The injective simplification's fold guard (`SimplifyOptions::fold_guard`; no template
    /// only): `Some(1.0)` by default, None = off.
    pub fold_guard: Option<f64>,
}

/// The default of [`PipelineOptions::faces`]. With the fold guard (on by default) a control of a
/// given size is further from the scan than one simplified without it: the guard refuses cheap
/// collapses around thin parts, so others are taken instead, and the horse's guarded
/// simplification blocks at 1,000. Measured with `layermesh pipeline` (defaults otherwise),
/// Metro mean of the control / of level 3 (relative to the diagonal): the horse 4.6e-3 /
/// 2.05e-4 at 1,000, 3.2e-3 / 1.35e-4 at 1,200, 1.6e-3 / 8.0e-5 at 1,500 (1.4e-3 / 7.6e-5 at
/// 1,000 without the guard); the statue 2.9e-3 / 1.8e-4, 1.7e-3 / 1.3e-4, 1.05e-3 / 9.3e-5
/// (1.1e-3 / 1.0e-4 without). 1,500 is the first of these about as close as the unguarded 1,000.
pub(crate) const DEFAULT_FACES: usize = 1500;

impl Default for PipelineOptions {
    fn default() -> Self {
        PipelineOptions {
            faces: DEFAULT_FACES,
            map_size: 0,
            map_step: MAP_STEP_AUTO,
            level: 3,
            metro_samples: 200_000,
            fold_samples: 100_000,
            chain_joints: 6,
            cycle_seconds: 2.0,
            cycle_degrees: 15.0,
            picture_size: 640,
            up: [0.0, 1.0, 0.0],
            animation_pictures: 4,
            fold_guard: Some(1.0),
        }
    }
}

impl PipelineOptions {
    /// The checks [`run`] starts with (errors name the stage `options`), for a caller that runs
    /// many scans with the same options and would rather refuse bad ones once.
    pub fn check(&self) -> PipelineResult<()> {
        self.validate().map_err(options_error)
    }

    /// The PNG's quantisation step relative to the diagonal that a run uses: `map_step`, or
    /// for [`MAP_STEP_AUTO`] 6.4e-5 x 2^(3 - level), at most 1e-3.
    pub fn map_step_relative(&self) -> f64 {
        if self.map_step == MAP_STEP_AUTO {
            (AUTO_MAP_STEP_LEVEL3 * 2f64.powi(3 - self.level.min(64) as i32)).min(1e-3)
        } else {
            self.map_step
        }
    }
}

/// Progress by stage: `fraction` in [0, 1] of the named stage.
pub trait StageProgress: Sync {
    fn report(&self, stage: &'static str, fraction: f32);
    /// True once the caller wants the run to stop: it then fails with [`Error::Cancelled`] at
    /// the current stage's next checkpoint (at the latest when the stage ends), and nothing is
    /// written to the output directory. The default never cancels.
    fn cancelled(&self) -> bool {
        false
    }
}

/// The stages in the order they run (the names progress, errors and the report use).
pub const STAGES: [&str; 9] =
    ["load", "control", "param", "displacement", "levels", "skin", "animation", "pictures", "report"];

/// The stages of a multiple-view run ([`run_views`]) without the displacement layer, in order;
/// with [`Views::displacement`] `param`, `displacement` and `levels` follow `control`.
pub const VIEWS_STAGES: [&str; 7] = ["hull", "load", "control", "skin", "animation", "pictures", "report"];

/// Each stage's share of a whole run, in [`STAGES`] order: rough estimates (the control, param,
/// displacement and levels stages dominate); they only shape one overall progress bar.
const STAGE_WEIGHTS: [f32; 9] = [0.02, 0.25, 0.15, 0.15, 0.15, 0.05, 0.13, 0.08, 0.02];

/// The whole run's fraction done when `stage` is `fraction` done: monotone over the stages in
/// order, exactly 1.0 when the last stage ends.
pub fn overall_fraction(stage: &str, fraction: f32) -> f32 {
    let Some(i) = STAGES.iter().position(|s| *s == stage) else { return 0.0 };
    let total: f32 = STAGE_WEIGHTS.iter().sum();
    if i + 1 == STAGES.len() && fraction >= 1.0 {
        return 1.0;
    }
    let before: f32 = STAGE_WEIGHTS[..i].iter().sum();
    ((before + STAGE_WEIGHTS[i] * fraction.clamp(0.0, 1.0)) / total).min(1.0)
}

impl<F: Fn(&'static str, f32) + Sync> StageProgress for F {
    fn report(&self, stage: &'static str, fraction: f32) {
        self(stage, fraction)
    }
}

/// A failed run: the stage and the cause.
#[derive(Debug)]
pub struct PipelineError {
    pub stage: &'static str,
    pub error: Error,
}

impl fmt::Display for PipelineError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "stage '{}': {}", self.stage, self.error)
    }
}

impl std::error::Error for PipelineError {}

pub type PipelineResult<T> = std::result::Result<T, PipelineError>;

/// An option refused before any work: the stage `options`.
pub(crate) fn options_error(e: crate::options::OptionError) -> PipelineError {
    PipelineError { stage: "options", error: Error::Option(e) }
}

pub(crate) fn at(stage: &'static str) -> impl Fn(Error) -> PipelineError {
    move |error| PipelineError { stage, error }
}

/// Runs every stage on `inputs` and writes the results into `out_dir` (created; an existing
/// directory must be empty or hold an earlier pipeline result, which is replaced only once the
/// new run has succeeded).
pub fn run(
    inputs: &Inputs,
    options: &PipelineOptions,
    out_dir: &Path,
    progress: Option<&dyn StageProgress>,
) -> PipelineResult<PipelineReport> {
    options.validate().map_err(options_error)?;
    let staging = outdir::Staging::new(out_dir).map_err(at("output"))?;
    let report = stages::run_all(inputs, options, staging.path(), progress)?;
    staging.commit().map_err(at("output"))?;
    Ok(report.placed_in(out_dir))
}

/// Runs the pipeline from multiple views (paper section 4): the visual hull of `views` (stage
/// `hull`, written as `hull.ply`), then the template posed and fitted to it by closest point with
/// the shape constraints, skinned and animated (by `motion`, else the template's own clip); no
/// displacement layer unless [`Views::displacement`]. Writes into `out_dir` as [`run`] does.
pub fn run_views(
    views: &Views,
    template: &Template,
    motion: Option<&Motion>,
    options: &PipelineOptions,
    out_dir: &Path,
    progress: Option<&dyn StageProgress>,
) -> PipelineResult<PipelineReport> {
    options.validate().map_err(options_error)?;
    views.hull.validate().map_err(options_error)?;
    crate::hull::validate_views(views.cameras, views.silhouettes).map_err(at("hull"))?;
    let staging = outdir::Staging::new(out_dir).map_err(at("output"))?;
    let report = stages::run_views(views, template, motion, options, staging.path(), progress)?;
    staging.commit().map_err(at("output"))?;
    Ok(report.placed_in(out_dir))
}

/// Reads a rig file and its silhouettes ([`crate::hull::rig::load_views`]; a pixel is foreground
/// above `threshold` of the range); errors name the stage `load`.
pub fn load_views(path: &Path, threshold: f64) -> PipelineResult<(Vec<Camera>, Vec<Silhouette>)> {
    let (_, cameras, silhouettes) = crate::hull::rig::load_views(path, threshold).map_err(at("load"))?;
    Ok((cameras, silhouettes))
}

/// Reads a scan (OBJ, PLY, glTF); errors name the stage `load`.
pub fn load_scan(path: &Path) -> PipelineResult<(Mesh, u64)> {
    let bytes = std::fs::metadata(path)
        .map_err(|e| Error::Io {
            path: path.display().to_string(),
            message: format!("cannot read file: {e}"),
        })
        .map_err(at("load"))?
        .len();
    let (mesh, _) = crate::mesh::io::load(path).map_err(at("load"))?;
    Ok((mesh, bytes))
}

/// Reads a skinned glTF template; errors name the stage `load`.
pub fn load_template(path: &Path) -> PipelineResult<Template> {
    let name = path.display().to_string();
    let bytes = crate::files::read(path).map_err(at("load"))?;
    let model = crate::skin::read_gltf_model(&bytes, &name, path.parent()).map_err(at("load"))?;
    Ok(Template::from_gltf(name, model))
}

/// Reads a motion clip: BVH, or the first animation of a glTF; errors name the stage `load`.
pub fn load_motion(path: &Path) -> PipelineResult<Motion> {
    let name = path.display().to_string();
    let bytes = crate::files::read(path).map_err(at("load"))?;
    if name.to_ascii_lowercase().ends_with(".bvh") {
        let (skeleton, clip, _) = crate::skin::read_bvh(&bytes, &name).map_err(at("load"))?;
        return Ok(Motion { name, skeleton, clip });
    }
    let model = crate::skin::read_gltf_model(&bytes, &name, path.parent()).map_err(at("load"))?;
    let clip = model.clips.into_iter().next().ok_or_else(|| PipelineError {
        stage: "load",
        error: Error::InvalidArgument(format!("{name}: the file has no animation to use as the motion")),
    })?;
    Ok(Motion { name, skeleton: model.skeleton, clip })
}

/// The files a multiple-view run without the displacement layer writes ([`run_views`]),
/// relative to the output directory.
pub fn views_output_files() -> Vec<PathBuf> {
    ["hull.ply", "control.obj", "model.glb", "layered.glb", "report.json", "report.md"]
        .iter()
        .map(PathBuf::from)
        .collect()
}

/// The files a run writes, relative to the output directory.
pub fn output_files(level: u32) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = [
        "control.obj",
        "param.lmp",
        "displacement.png",
        "displacement.png.json",
        "displacement.exr",
        "displacement.exr.json",
        "model.glb",
        "layered.glb",
        "report.json",
        "report.md",
    ]
    .iter()
    .map(PathBuf::from)
    .collect();
    files.extend((0..=level).map(|l| PathBuf::from(format!("level{l}.obj"))));
    files
}

#[cfg(test)]
mod tests;
