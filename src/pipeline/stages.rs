//! The stages of [`super::run`], in order; each fills its [`StageReport`].

use std::ops::ControlFlow;
use std::path::Path;
use std::time::Instant;

use glam::DVec3;
use serde_json::json;

use super::figures::{
    AnimationFigures, AutoSkinFigures, BakeFigures, FileFigures, FitFigures, FoldGuardFigures, HullFigures,
    LevelFigures, LoadFigures, MetroToData, MotionCounts, ParamFigures, ReportFigures, RetargetFigures,
    SimplifyFigures, SkinFigures, TemplateCounts,
};
use super::report::{LevelReport, PipelineReport, Sizes, StageReport};
use super::{Inputs, Motion, PipelineOptions, PipelineResult, StageProgress, Template, Views, at};
use crate::displacement::image::{DisplacementImage, write_displacement, write_displacement_with_step};
use crate::displacement::{Atlas, AtlasOptions, BakeOptions, bake_image, rebuild_image};
use crate::error::{Error, Result};
use crate::fit::{FitData, FitOptions, Matching, PreAlign, Similarity};
use crate::mesh::Mesh;
use crate::metro::MetroOptions;
use crate::options::OptionError;
use crate::param::{CheckOptions, CheckReport, Param, ParamOptions};
use crate::progress::Progress;
use crate::simplify::{SimplifyOptions, StopReason};
use crate::skin::{
    Clip, Detail, LayeredExport, LayeredModel, MapLayer, RetargetOptions, Skeleton, SkinWeights, Skinning,
    WeightFormat,
};

/// Times the stages, reports their progress and collects their reports.
struct Runner<'a> {
    progress: Option<&'a dyn StageProgress>,
    stages: Vec<StageReport>,
}

impl Runner<'_> {
    fn stage<T>(
        &mut self,
        name: &'static str,
        f: impl FnOnce(&mut StageReport, &dyn Progress) -> Result<T>,
    ) -> PipelineResult<T> {
        let start = Instant::now();
        let sink = self.progress;
        let cancelled = move || sink.is_some_and(|s| s.cancelled());
        let progress = move |x: f32| {
            if let Some(s) = sink {
                s.report(name, x.clamp(0.0, 1.0));
            }
            if cancelled() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
        };
        let stop =
            |flow: ControlFlow<()>| if flow.is_break() { Err(at(name)(Error::Cancelled)) } else { Ok(()) };
        stop(progress(0.0))?;
        let mut report = StageReport::new(name);
        let out = f(&mut report, &progress).map_err(at(name))?;
        stop(progress(1.0))?;
        report.seconds = start.elapsed().as_secs_f64();
        self.stages.push(report);
        Ok(out)
    }
}

/// Progress of a part of a stage: `[from, from + span]` of the stage's bar.
fn part(progress: &dyn Progress, from: f32, span: f32) -> impl Progress + '_ {
    move |f: f32| progress.report(from + span * f)
}

/// Writes a file of the output and records it.
struct Files<'a> {
    dir: &'a Path,
    list: Vec<(String, u64)>,
}

impl Files<'_> {
    fn path(&self, name: &str) -> std::path::PathBuf {
        self.dir.join(name)
    }
    fn write(&mut self, name: &str, bytes: &[u8]) -> Result<u64> {
        let path = self.path(name);
        std::fs::write(&path, bytes).map_err(|e| Error::Io {
            path: path.display().to_string(),
            message: format!("cannot write file: {e}"),
        })?;
        self.list.push((name.to_string(), bytes.len() as u64));
        Ok(bytes.len() as u64)
    }
    /// Records a file something else wrote.
    fn written(&mut self, name: &str) -> Result<u64> {
        let path = self.path(name);
        let bytes = std::fs::metadata(&path)
            .map_err(|e| Error::Io {
                path: path.display().to_string(),
                message: format!("cannot read file: {e}"),
            })?
            .len();
        self.list.push((name.to_string(), bytes));
        Ok(bytes)
    }
    fn mesh(&mut self, name: &str, mesh: &Mesh) -> Result<u64> {
        crate::mesh::io::save(mesh, &self.path(name))?;
        self.written(name)
    }
}

/// The control mesh and what its stage already knows.
struct Control {
    mesh: Mesh,
    /// The parameterisation and its check, when the simplification made them.
    param: Option<(Param, CheckReport)>,
    /// The template's rig carried into the control mesh.
    skin: Option<Rig>,
}

/// A template's skeleton after the control stage: posed and aligned by `similarity`, then
/// refitted into the fitted control mesh, and back at the template's bind pose; the weights.
struct Rig {
    similarity: Similarity,
    posed: Skeleton,
    /// The posed skeleton refitted into the fitted control mesh.
    refitted: Skeleton,
    /// The template's skeleton at its own bind pose, with the refit's bone offsets.
    rest: Skeleton,
    /// The fitted control mesh carried to `rest`'s bind pose by the template's weights.
    rest_control: Mesh,
    weights: SkinWeights,
}

/// How the stages after `load` run: from a scan, or from the visual hull of multiple views.
#[derive(Clone, Copy)]
struct Mode {
    /// How a template is fitted: symmetric closest point (scans), closest point (hull data).
    matching: Matching,
    /// Build the displacement layer (`param`, `displacement`, `levels`).
    layer: bool,
    /// The report's `path`.
    path: &'static str,
    /// Measure the fitted control against the data (Metro, in the control stage).
    metro_control: bool,
}

pub(crate) fn run_all(
    inputs: &Inputs,
    options: &PipelineOptions,
    dir: &Path,
    progress: Option<&dyn StageProgress>,
) -> PipelineResult<PipelineReport> {
    let start = Instant::now();
    let run = Runner { progress, stages: Vec::new() };
    let files = Files { dir, list: Vec::new() };
    let mode = Mode {
        matching: Matching::Symmetric,
        layer: true,
        path: if inputs.template.is_some() { "template" } else { "no template" },
        metro_control: false,
    };
    run_stages(inputs, options, mode, None, run, files, start)
}

/// The multiple-view run: the `hull` stage, then the stages of [`run_all`] on the hull with
/// the template fitted by closest point, and no displacement layer unless asked for.
pub(crate) fn run_views(
    views: &Views,
    template: &Template,
    motion: Option<&Motion>,
    options: &PipelineOptions,
    dir: &Path,
    progress: Option<&dyn StageProgress>,
) -> PipelineResult<PipelineReport> {
    let start = Instant::now();
    let mut run = Runner { progress, stages: Vec::new() };
    let mut files = Files { dir, list: Vec::new() };
    let hull = run.stage("hull", |r, p| {
        let (hull, h) = crate::hull::visual_hull(views.cameras, views.silhouettes, views.hull, Some(p))?;
        if let serde_json::Value::Object(figures) = h.to_json() {
            r.figures.extend(figures);
        }
        let worst = h.per_view.iter().map(|v| v.reprojection_iou).fold(1.0, f64::min);
        let bytes = files.mesh("hull.ply", &hull)?;
        r.put(&HullFigures { min_reprojection_iou: worst, file: FileFigures { file: "hull.ply", bytes } });
        if worst < 0.95 {
            r.warnings.push(format!(
                "the hull's projection matches a silhouette by IoU {worst:.3} only: check the calibration"
            ));
        }
        Ok(hull)
    })?;
    let scan_name = format!("visual hull of {} ({} views)", views.name, views.cameras.len());
    let inputs =
        Inputs { scan: &hull, scan_name: &scan_name, scan_bytes: None, template: Some(template), motion };
    let mode = Mode {
        matching: Matching::ClosestPoint,
        layer: views.displacement,
        path: "views",
        metro_control: true,
    };
    run_stages(&inputs, options, mode, Some(views), run, files, start)
}

#[allow(clippy::too_many_arguments)]
fn run_stages(
    inputs: &Inputs,
    options: &PipelineOptions,
    mode: Mode,
    views: Option<&Views>,
    mut run: Runner,
    mut files: Files,
    start: Instant,
) -> PipelineResult<PipelineReport> {
    let dir = files.dir;
    let scan = run.stage("load", |r, _| load(inputs, r))?;
    let control = run.stage("control", |r, p| {
        let control = match inputs.template {
            None => simplify(&scan, options, r, p)?,
            Some(t) => fit_template(&scan, t, mode.matching, r, p)?,
        };
        let bytes = files.mesh("control.obj", &control.mesh)?;
        r.put(&FileFigures { file: "control.obj", bytes });
        if mode.metro_control {
            metro_to_data(&control.mesh, &scan, options, r)?;
        }
        Ok(control)
    })?;
    let Control { mesh: control, param, skin } = control;
    let (layer, levels) = match mode.layer {
        true => {
            let param =
                run.stage("param", |r, p| parameterise(&scan, &control, param, options, &mut files, r, p))?;
            let (atlas, map) =
                run.stage("displacement", |r, p| bake(&scan, &control, &param, options, &mut files, r, p))?;
            let levels =
                run.stage("levels", |r, p| levels(&scan, &control, &atlas, &map, options, &mut files, r, p))?;
            (Some((atlas, map)), levels)
        }
        false => (None, Vec::new()),
    };
    let carry = skin.as_ref().map(|rig| (rig.similarity, rig.posed.clone(), rig.refitted.clone()));
    let (skeleton, weights, bind_control) =
        run.stage("skin", |r, p| skin_stage(&scan, &control, skin, options, r, p))?;
    let (layered, clip, (glb_sizes, worst_frame)) = run.stage("animation", |r, p| {
        let mut layered = LayeredModel::new(skeleton, bind_control, weights, Skinning::LinearBlend)?;
        if let Some((atlas, map)) = &layer {
            layered = layered.with_detail(Detail::from_image(
                &control,
                atlas,
                &map.values,
                map.width,
                map.height,
                options.level,
            )?)?;
        }
        let (clip, template_clip, source) = clip_for(inputs, &layered.skeleton, carry.as_ref(), options)?;
        let step = options.map_step_relative() * scan.bbox_diagonal();
        let reference = match (inputs.template, template_clip.as_ref()) {
            (Some(t), Some(clip)) => Some(super::tearing::Reference {
                mesh: &t.mesh,
                skeleton: &t.skeleton,
                weights: &t.weights,
                clip,
            }),
            _ => None,
        };
        let map = layer.as_ref().map(|(a, m)| (a, m));
        // A template's weights are the animator's and are written as given (f32); computed
        // ones in half the bytes (16-bit codes, each within 1.6e-5): they were 28 % of the
        // layered model's mesh data, and issue 17 asks for a compact model.
        let weights = if inputs.template.is_some() { WeightFormat::F32 } else { WeightFormat::Unorm16 };
        let sizes =
            animate(&layered, &clip, source, reference.as_ref(), map, step, weights, &mut files, r, p)?;
        Ok((layered, clip, sizes))
    })?;
    let level_mesh = levels.last().map(|(m, _)| m);
    run.stage("pictures", |r, p| {
        let dir = files.path("pictures");
        std::fs::create_dir_all(&dir).map_err(|e| Error::Io {
            path: dir.display().to_string(),
            message: format!("cannot create directory: {e}"),
        })?;
        if mode.layer && level_mesh.is_none() {
            return Err(Error::InvalidArgument("no level was rebuilt".into()));
        }
        super::pictures::draw(
            &super::pictures::Subjects {
                scan: &scan,
                control: &control,
                level: level_mesh,
                level_number: options.level,
                map: layer.as_ref().map(|(_, m)| m),
                layered: &layered,
                clip: &clip,
                worst_frame,
            },
            options,
            &mut |name, image| {
                let path = files.path(name);
                image.save_png(&path)?;
                files.written(name).map(|_| ())
            },
            r,
            p,
        )
    })?;

    let sizes = sizes(inputs, &scan, &files, glb_sizes)?;
    let options_json = options_json(options, views);
    let mut report = PipelineReport {
        out_dir: dir.to_path_buf(),
        scan: inputs.scan_name.to_string(),
        template: inputs.template.map(|t| t.name.clone()),
        motion: inputs.motion.map(|m| m.name.clone()),
        path: mode.path,
        views: None,
        displacement_skipped: (!mode.layer).then(|| super::NO_LAYER_REASON.to_string()),
        options: options_json,
        stages: Vec::new(),
        levels: levels.into_iter().map(|(_, l)| l).collect(),
        sizes,
        files: Vec::new(),
        seconds: 0.0,
    };
    run.stage("report", |r, _| {
        r.put(&ReportFigures { files: files.list.len() });
        Ok(())
    })?;
    report.stages = run.stages;
    report.files = files.list;
    report.seconds = start.elapsed().as_secs_f64();
    if let Some(v) = views {
        report.views = Some(v.name.to_string());
    }
    let json = serde_json::to_string_pretty(&report.to_json()).unwrap_or_default();
    let md = report.to_markdown();
    let mut files = Files { dir, list: report.files.clone() };
    files.write("report.json", json.as_bytes()).map_err(at("report"))?;
    files.write("report.md", md.as_bytes()).map_err(at("report"))?;
    Ok(report)
}

/// The sizes of the report: the scan as given and as binary PLY, the files written, the glTF
/// sizes of the animation stage (layered, model, control and skeleton).
fn sizes(inputs: &Inputs, scan: &Mesh, files: &Files, glb_sizes: (u64, u64, u64)) -> PipelineResult<Sizes> {
    // The scan as loaded has positions and triangles only (load drops the rest).
    let mut scan_ply = Vec::new();
    crate::mesh::io::write_ply(scan, crate::mesh::io::Format::PlyBinaryLittleEndian, &mut scan_ply)
        .map_err(|e| at("report")(Error::Io { path: "scan.ply (memory)".into(), message: e.to_string() }))?;
    let size_of = |name: &str| files.list.iter().find(|(f, _)| f == name).map_or(0, |(_, b)| *b);
    Ok(Sizes {
        scan_file: inputs.scan_bytes,
        scan_binary_ply: scan_ply.len() as u64,
        control_obj: size_of("control.obj"),
        displacement_png: size_of("displacement.png"),
        displacement_sidecar: size_of("displacement.png.json"),
        layered_glb: glb_sizes.0,
        model_glb: glb_sizes.1,
        control_skeleton_glb: glb_sizes.2,
    })
}

/// The report's `options`: the pipeline's, and a multiple-view run's hull options.
fn options_json(options: &PipelineOptions, views: Option<&Views>) -> serde_json::Value {
    let mut options_json = json!({
        "faces": options.faces, "map_size": options.map_size, "level": options.level,
        "metro_samples": options.metro_samples, "fold_samples": options.fold_samples,
        "chain_joints": options.chain_joints, "cycle_seconds": options.cycle_seconds,
        "cycle_degrees": options.cycle_degrees, "picture_size": options.picture_size,
        "animation_pictures": options.animation_pictures, "up": options.up,
        "fold_guard": options.fold_guard,
    });
    if let Some(v) = views {
        let h = v.hull;
        options_json["hull"] = json!({
            "resolution": h.resolution, "bounds": h.bounds, "outside": h.outside.name(),
            "smoothing_iterations": h.smoothing_iterations,
        });
        options_json["displacement"] = json!(v.displacement);
    }
    options_json
}

/// Metro between the fitted control and the data it was fitted to (forward: samples on the
/// control), relative to the data's diagonal, as the control stage's `metro_to_data`.
fn metro_to_data(control: &Mesh, data: &Mesh, options: &PipelineOptions, r: &mut StageReport) -> Result<()> {
    let o = MetroOptions {
        face_samples: Some(options.metro_samples),
        edge_samples: Some(options.metro_samples),
        ..Default::default()
    };
    let m = crate::metro::metro(control, data, &o, None)?;
    let d = data.bbox_diagonal();
    #[derive(serde::Serialize)]
    struct Figures {
        metro_to_data: MetroToData,
    }
    r.put(&Figures {
        metro_to_data: MetroToData {
            forward_mean_relative: m.forward.mean / d,
            forward_rms_relative: m.forward.rms / d,
            forward_max_relative: m.forward.max / d,
            backward_mean_relative: m.backward.mean / d,
            backward_rms_relative: m.backward.rms / d,
            backward_max_relative: m.backward.max / d,
            hausdorff_relative: m.hausdorff / d,
            diagonal: d,
        },
    });
    Ok(())
}

fn load(inputs: &Inputs, r: &mut StageReport) -> Result<Mesh> {
    let scan = inputs.scan;
    let (welded, weld) = scan.weld(0.0)?;
    let topo = crate::mesh::topology::topology(&welded);
    if topo.unreferenced_vertices > 0 {
        r.warnings.push(format!(
            "{} scan vertices that no triangle uses were dropped (scanners leave them; only surface vertices are parameterised)",
            topo.unreferenced_vertices
        ));
    }
    if topo.boundary_loops > 0 {
        r.warnings.push(format!("the scan has {} holes (boundary loops)", topo.boundary_loops));
    }
    if topo.non_manifold_edges + topo.non_manifold_vertices > 0 {
        r.warnings.push(format!(
            "the scan has {} non-manifold edges and {} non-manifold vertices",
            topo.non_manifold_edges, topo.non_manifold_vertices
        ));
    }
    if topo.components > 1 {
        r.warnings.push(format!("the scan has {} separate pieces", topo.components));
    }
    if let Some(t) = inputs.template
        && t.weights.len() != t.mesh.vertex_count()
    {
        return Err(Error::InvalidArgument(format!(
            "the template {} has {} skin weights for {} vertices",
            t.name,
            t.weights.len(),
            t.mesh.vertex_count()
        )));
    }
    if let Some(m) = inputs.motion {
        m.clip.check(&m.skeleton)?;
    }
    r.put(&LoadFigures {
        vertices: scan.vertex_count(),
        triangles: scan.triangle_count(),
        welded_vertices: weld.merged_vertices,
        boundary_loops: topo.boundary_loops,
        non_manifold_edges: topo.non_manifold_edges,
        non_manifold_vertices: topo.non_manifold_vertices,
        components: topo.components,
        diagonal: welded.bbox_diagonal(),
        bytes: inputs.scan_bytes,
        template: inputs.template.map(|t| TemplateCounts {
            template_vertices: t.mesh.vertex_count(),
            template_triangles: t.mesh.triangle_count(),
            template_joints: t.skeleton.len(),
            template_clips: t.clips.len(),
        }),
        motion: inputs
            .motion
            .map(|m| MotionCounts { motion_frames: m.clip.frames.len(), motion_joints: m.skeleton.len() }),
    });
    Ok(surface_only(&welded))
}

/// The mesh's positions and triangles only, without the vertices no triangle uses (the pipeline
/// needs nothing else; welding would have mixed up the other attributes anyway).
fn surface_only(mesh: &Mesh) -> Mesh {
    let mut index = vec![u32::MAX; mesh.vertex_count()];
    let mut positions = Vec::new();
    let triangles = mesh
        .triangles()
        .iter()
        .map(|t| {
            t.map(|v| {
                if index[v as usize] == u32::MAX {
                    index[v as usize] = positions.len() as u32;
                    positions.push(mesh.positions()[v as usize]);
                }
                index[v as usize]
            })
        })
        .collect();
    Mesh::from_valid_parts(positions, triangles)
}

/// The simplifier's options of a pipeline run: `faces` triangles, no Metro (the pipeline
/// measures the levels itself), the run's fold samples and fold guard.
pub(super) fn simplify_options(options: &PipelineOptions) -> SimplifyOptions {
    SimplifyOptions {
        target_triangles: Some(options.faces),
        metro: None,
        fold_samples: options.fold_samples,
        fold_guard: options.fold_guard,
        ..Default::default()
    }
}

/// A simplifier option error named as the pipeline's options name the field.
pub(super) fn pipeline_field(mut e: OptionError) -> OptionError {
    if e.field == "target_triangles" {
        e.field = "faces";
    }
    e
}

fn simplify(
    scan: &Mesh,
    options: &PipelineOptions,
    r: &mut StageReport,
    p: &dyn Progress,
) -> Result<Control> {
    let o = simplify_options(options);
    let (mesh, param, s) = crate::simplify::injective(scan, &o, Some(p)).map_err(|e| match e {
        Error::Option(e) => Error::Option(pipeline_field(e)),
        e => e,
    })?;
    r.put(&SimplifyFigures {
        method: "injective simplification (paper 2.5)",
        input_triangles: s.input_triangles,
        target_triangles: options.faces,
        triangles: s.triangles,
        vertices: s.vertices,
        collapses_applied: s.collapses_applied,
        collapses_rejected: s.rejected.total(),
        fold_guard: options
            .fold_guard
            .map(|k| FoldGuardFigures { fold_guard: k, collapses_rejected_fold: s.rejected.fold }),
        max_collapse_error_relative: s.max_collapse_error / scan.bbox_diagonal(),
    });
    if !s.target_reached {
        let why = match s.stop {
            StopReason::Blocked => {
                "every further collapse would break the injectivity of the scan's mapping or another constraint"
            }
            StopReason::MaxError => "every further collapse exceeds the error limit",
            StopReason::TargetReached => "",
        };
        let guard = if options.fold_guard.is_some() && s.rejected.fold > 0 {
            "; the fold guard ({fold_guard}) refused some of them, so without it the simplification may \
             go further"
        } else {
            ""
        };
        return Err(Error::Option(OptionError::value(
            "faces",
            options.faces,
            format!(
                ": the injective simplification stopped at {} triangles, above it: {why}; \
                 give {{faces}} {} or more{guard}",
                s.triangles, s.triangles
            ),
        )));
    }
    Ok(Control { mesh, param: Some((param, s.check)), skin: None })
}

fn fit_template(
    scan: &Mesh,
    t: &Template,
    matching: Matching,
    r: &mut StageReport,
    p: &dyn Progress,
) -> Result<Control> {
    // The template welded (glTF splits vertices along UV seams); its weights follow.
    let (welded, weld) = t.mesh.weld(0.0)?;
    let mesh = Mesh::from_valid_parts(welded.positions().to_vec(), welded.triangles().to_vec());
    let weights = t.weights.select(&weld.first_members());
    let data: Vec<DVec3> = scan.positions().iter().map(|v| v.as_dvec3()).collect();
    let _ = p.report(0.0);
    let (posed, posed_skeleton, pose) =
        crate::fit::pose_to_data(&mesh, &t.skeleton, &weights, &data, &Default::default())?;
    let _ = p.report(0.1);
    // Scans are matched by symmetric closest point: RPM's competition for points folds a strip
    // of CesiumMan's chest over itself on SMPL (the shelf of issue 17; fold test exactly once on
    // 0.81 of the control against 0.96, docs/fit.md). Hull data by closest point one way: the
    // data's pull would drag the template into the hull's extra volume between the limbs, and
    // RPM wraps its head and shoulders round it (docs/hull.md: 7.73e-3 of the body's diagonal
    // from the true body against 3.64e-3 by closest point).
    // The first Gaussian width bounds the first matches' reach (3 sigmas). Posed, the template is
    // already close; for closest point one way 3 % of the diagonal keeps each limb on its own.
    // The symmetric fit needs a longer reach for the data to pull the template's feet and hands
    // out to the scan's: 15 % (measured on SMPL with CesiumMan: 451 violations beyond the scan's
    // at 15 %, 491 at 10 %; glb detail/control stretch 1.73 against 1.96).
    let initial_sigma = match matching {
        Matching::Symmetric => 0.15,
        _ => 0.03,
    };
    let fit_options = FitOptions {
        matching,
        prealign: PreAlign::None,
        initial_sigma: Some(initial_sigma * scan.bbox_diagonal()),
        metro: None,
        ..Default::default()
    };
    let (fitted, f) =
        crate::fit::fit(&posed, &FitData::from_mesh(scan), &fit_options, Some(&part(p, 0.1, 0.9)))?;
    let (skeleton, refit_rms) =
        crate::skin::refit_skeleton(&posed_skeleton, &weights, posed.positions(), fitted.positions())?;
    let diagonal = scan.bbox_diagonal();
    if !f.converged {
        r.warnings.push(format!(
            "the fit did not converge in {} iterations (last move {:.3e} of the diagonal); the last iterate is used",
            f.iterations,
            f.last_move / diagonal
        ));
    }
    // The animator's rig is the template's: its bind pose, its weights. The fitted control is
    // carried back to that bind pose (the skeleton keeps the template's joint rotations and
    // takes the refit's bone offsets), so a clip deforms it as it deforms the template; the
    // same weights re-bound at the posed rest would blend far-apart transforms twice and tear.
    let rest = rest_skeleton(&t.skeleton, &pose.similarity, &posed_skeleton, &skeleton)?;
    let (rest_positions, fallbacks) =
        crate::skin::unskin_linear(&rest, &weights, fitted.positions(), &skeleton.bind_pose())?;
    r.put(&FitFigures {
        method: "pose by the skeleton, then shape-constrained fit (paper 2.2)",
        fit_matching: match matching {
            Matching::Rpm => "robust point matching",
            Matching::ClosestPoint => "closest point",
            Matching::Symmetric => "symmetric closest point",
        },
        template_vertices_welded: mesh.vertex_count(),
        triangles: fitted.triangle_count(),
        vertices: fitted.vertex_count(),
        pose_scale: pose.similarity.scale,
        pose_joints_posed: pose.joints_posed,
        pose_max_rotation_degrees: pose.max_rotation_degrees,
        pose_seconds: pose.seconds,
        fit_seconds: f.seconds,
        pose_distance_before_relative: pose.distance_before / diagonal,
        pose_distance_after_relative: pose.distance_after / diagonal,
        fit_iterations: f.iterations,
        fit_converged: f.converged,
        fit_drift_rms: f.drift.rms,
        fit_matched_vertices: f.matched_vertices,
        skeleton_refit_rms_relative: refit_rms / diagonal,
        unposed_fallback_vertices: fallbacks,
    });
    let rig = Rig {
        similarity: pose.similarity,
        posed: posed_skeleton,
        refitted: skeleton,
        rest,
        rest_control: Mesh::from_valid_parts(rest_positions, fitted.triangles().to_vec()),
        weights,
    };
    Ok(Control { mesh: fitted, param: None, skin: Some(rig) })
}

fn parameterise(
    scan: &Mesh,
    control: &Mesh,
    given: Option<(Param, CheckReport)>,
    options: &PipelineOptions,
    files: &mut Files,
    r: &mut StageReport,
    p: &dyn Progress,
) -> Result<Param> {
    let (param, check, source) = match given {
        Some((param, check)) => (param, check, "the simplification's own"),
        None => {
            let (first, pr) =
                Param::build(control, scan, &ParamOptions::default(), Some(&part(p, 0.0, 0.3)))?;
            // A fitted control is not injective everywhere: within the default envelope (the
            // control's diagonal) the bake's extended normal-volumes reach across the body and
            // paint spikes of d (48 cm on SMPL). The envelope is tightened to 1.5 x the largest
            // |d| actually mapped, which keeps every mapped point (its own solution is inside).
            let envelope = 1.5 * pr.max_abs_d;
            let tight = ParamOptions { max_abs_d: Some(envelope), ..Default::default() };
            let param = match envelope > 0.0 {
                true => match Param::build(control, scan, &tight, Some(&part(p, 0.3, 0.3)))? {
                    (param, r) if r.mapped == pr.mapped => param,
                    _ => first,
                },
                false => first,
            };
            let o = CheckOptions { fold_samples: options.fold_samples, ..Default::default() };
            let check = param.check(scan, &o, Some(&part(p, 0.6, 0.4)))?;
            (param, check, "built over the fitted control mesh")
        }
    };
    let pr = param.report();
    let mapped_fraction = pr.mapped as f64 / pr.points.max(1) as f64;
    r.figures.extend(check.to_json());
    // Where the map is not one-to-one, beyond the folds the scan has itself: the control
    // triangles holding a violating scan vertex or failing the fold test.
    let inverted = crate::param::self_inverted_triangles(scan);
    let mut failing: Vec<u32> = check.fold_failures.clone();
    let mut beyond = 0;
    for (t, tri) in scan.triangles().iter().enumerate() {
        if check.flags[t] != 0 && !inverted[t] {
            beyond += 1;
            failing
                .extend(tri.iter().map(|&v| param.points()[v as usize].triangle).filter(|&c| c != u32::MAX));
        }
    }
    failing.sort_unstable();
    failing.dedup();
    r.put(&ParamFigures {
        source,
        points: pr.points,
        mapped: pr.mapped,
        mapped_fraction,
        max_abs_d_relative: pr.max_abs_d / scan.bbox_diagonal(),
        envelope_relative: param.max_abs_d() / scan.bbox_diagonal(),
        scan_inverted_triangles: inverted.iter().filter(|&&i| i).count(),
        violations_beyond_scan: beyond,
        fold_failed_control_triangles: check.fold_failures.len(),
        non_injective_control_triangles: failing.len(),
        non_injective_control_triangle_list: failing.iter().take(MAX_LISTED).copied().collect(),
    });
    if pr.mapped < pr.points {
        r.warnings.push(format!(
            "{} of {} scan vertices lie in no normal volume of the control mesh (their detail is filled in)",
            pr.points - pr.mapped,
            pr.points
        ));
    }
    if check.violations > 0 {
        r.warnings.push(format!(
            "{} scan triangles fail the injectivity test: the map cannot hold their detail exactly",
            check.violations
        ));
    }
    param.save(files.path("param.lmp"))?;
    files.written("param.lmp")?;
    Ok(param)
}

/// Smallest and largest automatic map side.
const AUTO_MAP_RANGE: (u32, u32) = (256, 4096);
/// Texels along one median edge. One texel per edge stores as many samples as the scan
/// has vertices, but bilinear reads of it blur what lies between them (horse, 1,000 faces:
/// level-3 Metro mean 1.19e-4 at 256, 7.6e-5 at 512); two per edge is where the level-3 error
/// stops falling with the map (docs/displacement.md, map size table).
const TEXELS_PER_EDGE: f64 = 2.0;

/// The automatic map side and what chose it.
pub(super) struct AutoMapSize {
    pub side: u32,
    /// The scan's median edge length.
    pub scan_spacing: f64,
    /// The same for the rebuilt level, estimated from the triangle counts over the same
    /// surface: the scan's median edge x sqrt(scan triangles / level triangles).
    pub level_spacing: f64,
    /// Control area / chart utilisation of a probe atlas: texel = extent / side.
    pub extent: f64,
}

impl AutoMapSize {
    pub fn decided_by(&self) -> &'static str {
        if self.level_spacing < self.scan_spacing {
            "the rebuilt level's triangle count (automatic)"
        } else {
            "the scan's median edge length (automatic)"
        }
    }
}

/// The map side at which [`TEXELS_PER_EDGE`] texels span the scan's median edge length on the
/// control's charts, rounded to the nearest power of two (in log scale) within
/// [`AUTO_MAP_RANGE`]: finer texels would store more than the scan holds. When the rebuilt
/// level has more triangles than the scan, the spacing shrinks with it (by the square root of
/// the ratio): a coarse scan (SMPL's 13,776 triangles under a 4,672-triangle control at level
/// 3, 299,008 triangles) is flat facets that the level reproduces only as far as the map
/// resolves them (level-3 Metro mean 1.50e-4 at 256, 7.9e-5 at 1024).
pub(super) fn map_size_for(scan: &Mesh, control: &Mesh, level: u32) -> Result<AutoMapSize> {
    let probe = 1024;
    let (_, report) =
        Atlas::generate(control, &AtlasOptions { width: probe, height: probe, gutter_texels: 2.0 })?;
    let scan_spacing = median_edge(scan)?;
    let level_triangles = control.triangle_count() as f64 * 4f64.powi(level.min(64) as i32);
    let level_spacing = scan_spacing * (scan.triangle_count() as f64 / level_triangles).sqrt();
    let spacing = scan_spacing.min(level_spacing);
    let area = control.area_centroid().0;
    let extent = (area / report.utilisation.max(1e-6)).sqrt();
    let mut size = AutoMapSize { side: 2048, scan_spacing, level_spacing, extent };
    if spacing > 0.0 && extent.is_finite() {
        size.side = 2f64
            .powf((TEXELS_PER_EDGE * extent / spacing).log2().round())
            .clamp(AUTO_MAP_RANGE.0 as f64, AUTO_MAP_RANGE.1 as f64) as u32;
    }
    Ok(size)
}

/// The median length of the scan's triangle edges (each edge once per triangle).
fn median_edge(scan: &Mesh) -> Result<f64> {
    let mut edges: Vec<f64> = Vec::new();
    edges.try_reserve_exact(3 * scan.triangle_count()).map_err(|_| {
        Error::OutOfMemory(format!("edge lengths of {} scan triangles", scan.triangle_count()))
    })?;
    for t in scan.triangles() {
        for k in 0..3 {
            edges.push(scan.position_f64(t[k]).distance(scan.position_f64(t[(k + 1) % 3])));
        }
    }
    if edges.is_empty() {
        return Ok(0.0);
    }
    let mid = edges.len() / 2;
    Ok(*edges.select_nth_unstable_by(mid, f64::total_cmp).1)
}

/// Control triangles listed in the report where the map is not one-to-one (the count is full).
const MAX_LISTED: usize = 200;

fn bake(
    scan: &Mesh,
    control: &Mesh,
    param: &Param,
    options: &PipelineOptions,
    files: &mut Files,
    r: &mut StageReport,
    p: &dyn Progress,
) -> Result<(Atlas, DisplacementImage)> {
    let auto = match options.map_size {
        0 => Some(map_size_for(scan, control, options.level)?),
        _ => None,
    };
    let size = auto.as_ref().map_or(options.map_size, |a| a.side);
    let (atlas, a) =
        Atlas::generate(control, &AtlasOptions { width: size, height: size, gutter_texels: 2.0 })?;
    let baked = bake_image(
        param,
        control,
        scan,
        &atlas,
        size,
        size,
        &BakeOptions::default(),
        Some(&part(p, 0.0, 0.9)),
    )?;
    let b = &baked.report;
    let mut image = DisplacementImage { width: size, height: size, values: baked.values };
    let exr = write_displacement(&files.path("displacement.exr"), &image, &atlas, Some(&baked.mask))?;
    let step = options.map_step_relative() * scan.bbox_diagonal();
    let png = write_displacement_with_step(
        &files.path("displacement.png"),
        &image,
        &atlas,
        Some(&baked.mask),
        step,
    )?;
    // What follows (levels, exports) sees the map as the PNG holds it, rounded with the PNG
    // writer's own quantisation.
    if let Some(q) = png.quantisation {
        for (d, _) in image.values.iter_mut().zip(&baked.mask).filter(|(_, m)| **m != 0) {
            *d = q.value(q.code(*d));
        }
    }
    for f in ["displacement.png", "displacement.png.json", "displacement.exr", "displacement.exr.json"] {
        files.written(f)?;
    }
    r.put(&BakeFigures {
        map_size_from: auto.as_ref().map_or("--map", AutoMapSize::decided_by),
        scan_median_edge: auto.as_ref().map(|a| a.scan_spacing),
        level_spacing: auto.as_ref().map(|a| a.level_spacing),
        texel_size: auto.as_ref().map(|a| a.extent / a.side as f64),
        width: size,
        height: size,
        charts: a.charts,
        utilisation: a.utilisation,
        coverage_fraction: b.coverage_fraction(),
        fold_texels: b.fold,
        filled_texels: b.filled(),
        min_d: b.min_d,
        max_d: b.max_d,
        quantisation_step: png.quantisation.map(|q| q.scale),
        quantisation_step_relative: png.quantisation.map(|q| q.scale / scan.bbox_diagonal()),
        png_bytes: png.image_bytes,
        exr_bytes: exr.image_bytes,
    });
    if b.coverage_fraction() < 0.9 {
        r.warnings.push(format!(
            "only {:.1} % of the map's texels are covered by the scan; the rest are filled",
            100.0 * b.coverage_fraction()
        ));
    }
    Ok((atlas, image))
}

#[allow(clippy::too_many_arguments)]
fn levels(
    scan: &Mesh,
    control: &Mesh,
    atlas: &Atlas,
    map: &DisplacementImage,
    options: &PipelineOptions,
    files: &mut Files,
    r: &mut StageReport,
    p: &dyn Progress,
) -> Result<Vec<(Mesh, LevelReport)>> {
    let metro = MetroOptions {
        face_samples: Some(options.metro_samples),
        edge_samples: Some(options.metro_samples),
        ..Default::default()
    };
    // Progress by the work of each level: its triangles (4^l) plus a fixed Metro cost.
    let work: Vec<f32> = (0..=options.level).map(|l| 4f32.powi(l as i32) + 4.0).collect();
    let total: f32 = work.iter().sum();
    let mut done = 0.0;
    let mut out = Vec::new();
    let mut figures = LevelFigures { by_level: Default::default() };
    for level in 0..=options.level {
        let mesh = rebuild_image(control, atlas, &map.values, map.width, map.height, level)?;
        let name = format!("level{level}.obj");
        files.mesh(&name, &mesh)?;
        let m = crate::metro::metro(scan, &mesh, &metro, None)?;
        done += work[level as usize];
        let _ = p.report(done / total);
        let d = m.diagonal;
        figures
            .by_level
            .insert(format!("level{level}_mean_relative"), m.forward.mean.max(m.backward.mean) / d);
        figures.by_level.insert(format!("level{level}_rms_relative"), m.forward.rms.max(m.backward.rms) / d);
        let report = LevelReport {
            level,
            vertices: mesh.vertex_count(),
            triangles: mesh.triangle_count(),
            file: name,
            metro: m,
        };
        out.push((mesh, report));
    }
    r.put(&figures);
    Ok(out)
}

fn skin_stage(
    scan: &Mesh,
    control: &Mesh,
    given: Option<Rig>,
    options: &PipelineOptions,
    r: &mut StageReport,
    p: &dyn Progress,
) -> Result<(Skeleton, SkinWeights, Mesh)> {
    if let Some(Rig { rest, weights, rest_control, .. }) = given {
        r.put(&SkinFigures {
            skeleton: "the template's at its bind pose, with bone offsets refitted into the control mesh",
            weights: "the template's",
            joints: rest.len(),
            automatic: None,
        });
        return Ok((rest, weights, rest_control));
    }
    let (skeleton, a) = crate::skin::principal_skeleton(scan, options.chain_joints)?;
    let _ = p.report(0.3);
    let (weights, h) = crate::skin::bone_heat(control, &skeleton, &Default::default())?;
    r.put(&SkinFigures {
        skeleton: "automatic: a chain along the scan's principal axis",
        weights: "bone heat",
        joints: skeleton.len(),
        automatic: Some(AutoSkinFigures {
            joints_inside: a.inside,
            axis: a.axis,
            invisible_vertices: h.invisible_vertices,
        }),
    });
    if a.inside < skeleton.len() {
        r.warnings.push(format!(
            "{} of {} automatic joints lie outside the surface",
            skeleton.len() - a.inside,
            skeleton.len()
        ));
    }
    if h.invisible_vertices > 0 {
        r.warnings.push(format!(
            "{} control vertices see no bone; they took their weights from their neighbours",
            h.invisible_vertices
        ));
    }
    Ok((skeleton, weights, control.clone()))
}

/// The clip: the given motion or the template's own animation, else the built-in sway cycle.
/// With a template, a motion is first retargeted onto the template's own skeleton (the rig it
/// was made for), then carried through the pose onto the refitted one ([`carry_clip`]); that
/// clip on the template's own skeleton comes second, and what it came from third.
fn clip_for(
    inputs: &Inputs,
    skeleton: &Skeleton,
    carry: Option<&(Similarity, Skeleton, Skeleton)>,
    options: &PipelineOptions,
) -> Result<(Clip, Option<Clip>, ClipSource)> {
    let source = match (inputs.motion, inputs.template) {
        (Some(m), _) => Some((&m.skeleton, &m.clip, m.name.as_str())),
        (None, Some(t)) if !t.clips.is_empty() => Some((&t.skeleton, &t.clips[0], t.name.as_str())),
        _ => None,
    };
    let Some((from, clip, name)) = source else {
        return Ok((
            crate::skin::sway_cycle(skeleton, options.cycle_seconds, 30.0, options.cycle_degrees)?,
            None,
            ClipSource { clip: "built-in sway cycle".to_string(), retarget: None },
        ));
    };
    let mut retarget = None;
    let rig = match (inputs.template, carry) {
        (Some(t), Some(c)) => Some((&t.skeleton, c)),
        _ => None,
    };
    let target = rig.map_or(skeleton, |(original, _)| original);
    let clip = if from == target {
        clip.clone()
    } else {
        let (c, rr) =
            crate::skin::retarget(from, clip, target, &RetargetOptions::default()).map_err(|e| {
                Error::InvalidArgument(format!("the motion of {name} cannot drive the model's skeleton: {e}"))
            })?;
        retarget = Some(RetargetFigures {
            retarget_method: rr.method.to_string(),
            retarget_pairs: rr.pairs.len(),
            retarget_scale: rr.scale,
        });
        c
    };
    let source = ClipSource { clip: name.to_string(), retarget };
    match rig {
        Some((original, (similarity, posed, refitted))) => {
            Ok((carry_clip(original, &clip, similarity, posed, refitted)?, Some(clip), source))
        }
        None => Ok((clip, None, source)),
    }
}

/// Where the animation stage's clip came from (its report's `clip` and `retarget_*`).
struct ClipSource {
    clip: String,
    retarget: Option<RetargetFigures>,
}

/// The template's skeleton at its own bind pose, aligned by `similarity` and with the bone
/// offsets of its `refitted` copy: the bind pose carried as a one-frame clip ([`carry_clip`]).
fn rest_skeleton(
    original: &Skeleton,
    similarity: &Similarity,
    posed: &Skeleton,
    refitted: &Skeleton,
) -> Result<Skeleton> {
    let bind = Clip { name: String::new(), frame_time: 1.0, frames: vec![original.bind_pose()] };
    let pose = &carry_clip(original, &bind, similarity, posed, refitted)?.frames[0];
    let joints = original
        .joints()
        .iter()
        .enumerate()
        .map(|(j, joint)| crate::skin::Joint {
            bind: crate::skin::Rigid::new(pose.rotations[j], pose.translations[j]),
            ..joint.clone()
        })
        .collect();
    Skeleton::new(joints)
}

/// A clip of the template's own skeleton carried onto its posed, aligned (`similarity` S) and
/// refitted copy. Skinning the posed mesh by world joint transforms S o C_j (C_j the template's
/// under the clip) gives exactly S applied to the template animated by the clip; so local
/// rotations stay the clip's, a root's rotation is turned by S, its translation is S of the
/// clip's, other joints' translations are the clip's scaled by S; and every joint adds the
/// refit's move of its offset (its place in the reshaped body).
pub(crate) fn carry_clip(
    original: &Skeleton,
    clip: &Clip,
    similarity: &Similarity,
    posed: &Skeleton,
    refitted: &Skeleton,
) -> Result<Clip> {
    if original.len() != posed.len() || posed.len() != refitted.len() {
        return Err(Error::InvalidArgument(format!(
            "the template's skeleton ({} joints), its posed ({}) and refitted ({}) copies differ",
            original.len(),
            posed.len(),
            refitted.len()
        )));
    }
    clip.check(original)?;
    let frames = clip
        .frames
        .iter()
        .map(|f| {
            let mut pose = refitted.bind_pose();
            for (j, joint) in original.joints().iter().enumerate() {
                // The refit moves a joint's offset from where the pose left it.
                let moved = refitted.joints()[j].bind.translation - posed.joints()[j].bind.translation;
                (pose.rotations[j], pose.translations[j]) = match joint.parent {
                    Some(_) => (f.rotations[j], similarity.scale * f.translations[j] + moved),
                    None => (
                        (similarity.rotation * f.rotations[j]).normalize(),
                        similarity.apply(f.translations[j]) + moved,
                    ),
                };
            }
            pose
        })
        .collect();
    Ok(Clip { name: clip.name.clone(), frame_time: clip.frame_time, frames })
}

#[allow(clippy::too_many_arguments)]
fn animate(
    layered: &LayeredModel,
    clip: &Clip,
    source: ClipSource,
    reference: Option<&super::tearing::Reference>,
    map: Option<(&Atlas, &DisplacementImage)>,
    step: f64,
    weights: WeightFormat,
    files: &mut Files,
    r: &mut StageReport,
    p: &dyn Progress,
) -> Result<((u64, u64, u64), Option<usize>)> {
    clip.check(&layered.skeleton)?;
    let _ = p.report(0.2);
    let layer = map.map(|(atlas, map)| MapLayer {
        atlas,
        values: &map.values,
        width: map.width,
        height: map.height,
        step,
    });
    let detail = layered.detail.is_some();
    let model = layered.to_glb(&LayeredExport { clip: Some(clip), map: layer, detail, weights })?;
    let layers = layered.to_glb(&LayeredExport { clip: None, map: layer, detail: false, weights })?;
    let bare = layered.to_glb(&LayeredExport { weights, ..LayeredExport::default() })?.len() as u64;
    let _ = p.report(0.8);
    let model_bytes = files.write("model.glb", &model)?;
    let layered_bytes = files.write("layered.glb", &layers)?;
    // Validate by reading the export back: the skeleton, skin and animation must survive.
    let back = crate::skin::read_gltf_model(&model, "model.glb", None)?;
    if back.skeleton.len() != layered.skeleton.len()
        || back.clips.len() != 1
        || back.clips[0].frames.len() != clip.frames.len()
    {
        return Err(Error::InvalidArgument(format!(
            "model.glb does not read back as written: {} joints (wrote {}), {} clips",
            back.skeleton.len(),
            layered.skeleton.len(),
            back.clips.len()
        )));
    }
    let tearing = super::tearing::measure(layered, clip, &back, reference)?;
    r.put(&AnimationFigures {
        clip: source.clip,
        retarget: source.retarget,
        frames: clip.frames.len(),
        frame_time: clip.frame_time,
        duration: clip.duration(),
        joints: layered.skeleton.len(),
        detail_vertices: layered.detail.as_ref().map_or(0, |d| d.vertex_count()),
        model_glb_bytes: model_bytes,
        layered_glb_bytes: layered_bytes,
        read_back_vertices: back.mesh.vertex_count(),
        control_skeleton_glb_bytes: bare,
        tearing: tearing.figures(),
    });
    Ok(((layered_bytes, model_bytes, bare), tearing.detail.map(|d| d.worst_frame * tearing.step)))
}
