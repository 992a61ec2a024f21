//! The stages' figures in report.json: one typed struct per stage (or per part of a stage that
//! only some runs have), serialised once by serde into the stage's `figures` object. The keys
//! are the field names; an `Option` that is `None` is left out unless it says otherwise.

use serde::Serialize;
use serde_json::Value;

/// A file the stage wrote.
#[derive(Serialize)]
pub(crate) struct FileFigures {
    pub file: &'static str,
    pub bytes: u64,
}

/// The `load` stage: the scan as read, and the counts of the template and motion given.
#[derive(Serialize)]
pub(crate) struct LoadFigures {
    pub vertices: usize,
    pub triangles: usize,
    pub welded_vertices: usize,
    pub boundary_loops: usize,
    pub non_manifold_edges: usize,
    pub non_manifold_vertices: usize,
    pub components: usize,
    pub diagonal: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bytes: Option<u64>,
    #[serde(flatten)]
    pub template: Option<TemplateCounts>,
    #[serde(flatten)]
    pub motion: Option<MotionCounts>,
}

#[derive(Serialize)]
pub(crate) struct TemplateCounts {
    pub template_vertices: usize,
    pub template_triangles: usize,
    pub template_joints: usize,
    pub template_clips: usize,
}

#[derive(Serialize)]
pub(crate) struct MotionCounts {
    pub motion_frames: usize,
    pub motion_joints: usize,
}

/// The `control` stage without a template: the injective simplification.
#[derive(Serialize)]
pub(crate) struct SimplifyFigures {
    pub method: &'static str,
    pub input_triangles: usize,
    pub target_triangles: usize,
    pub triangles: usize,
    pub vertices: usize,
    pub collapses_applied: u64,
    pub collapses_rejected: u64,
    #[serde(flatten)]
    pub fold_guard: Option<FoldGuardFigures>,
    pub max_collapse_error_relative: f64,
}

/// Present when the fold guard was on.
#[derive(Serialize)]
pub(crate) struct FoldGuardFigures {
    pub fold_guard: f64,
    pub collapses_rejected_fold: u64,
}

/// The `control` stage with a template: the pose, the fit and the skeleton's refit.
#[derive(Serialize)]
pub(crate) struct FitFigures {
    pub method: &'static str,
    pub fit_matching: &'static str,
    pub template_vertices_welded: usize,
    pub triangles: usize,
    pub vertices: usize,
    pub pose_scale: f64,
    pub pose_joints_posed: usize,
    pub pose_max_rotation_degrees: f64,
    pub pose_seconds: f64,
    pub fit_seconds: f64,
    pub pose_distance_before_relative: f64,
    pub pose_distance_after_relative: f64,
    pub fit_iterations: u32,
    pub fit_converged: bool,
    pub fit_drift_rms: f64,
    pub fit_matched_vertices: usize,
    pub skeleton_refit_rms_relative: f64,
    pub unposed_fallback_vertices: usize,
}

/// Metro between the fitted control and the data it was fitted to, relative to the data's
/// diagonal (the control stage's `metro_to_data` object).
#[derive(Serialize)]
pub(crate) struct MetroToData {
    pub forward_mean_relative: f64,
    pub forward_rms_relative: f64,
    pub forward_max_relative: f64,
    pub backward_mean_relative: f64,
    pub backward_rms_relative: f64,
    pub backward_max_relative: f64,
    pub hausdorff_relative: f64,
    pub diagonal: f64,
}

/// The `param` stage, beside the injectivity check's own figures (`CheckReport::to_json`).
#[derive(Serialize)]
pub(crate) struct ParamFigures {
    pub source: &'static str,
    pub points: usize,
    pub mapped: usize,
    pub mapped_fraction: f64,
    pub max_abs_d_relative: f64,
    pub envelope_relative: f64,
    pub scan_inverted_triangles: usize,
    pub violations_beyond_scan: usize,
    pub fold_failed_control_triangles: usize,
    pub non_injective_control_triangles: usize,
    /// The first 200 of them (`MAX_LISTED` in stages.rs), in index order.
    pub non_injective_control_triangle_list: Vec<u32>,
}

/// The `displacement` stage: the map's size, its atlas and the bake.
#[derive(Serialize)]
pub(crate) struct BakeFigures {
    pub map_size_from: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scan_median_edge: Option<f64>,
    /// The rebuilt level's spacing: the scan's median edge x sqrt(scan triangles / level
    /// triangles); the map follows it where it is the finer.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub level_spacing: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub texel_size: Option<f64>,
    pub width: u32,
    pub height: u32,
    pub charts: u32,
    pub utilisation: f64,
    pub coverage_fraction: f64,
    pub fold_texels: u64,
    pub filled_texels: u64,
    pub min_d: f64,
    pub max_d: f64,
    /// null when the PNG holds no quantised values.
    pub quantisation_step: Option<f64>,
    pub quantisation_step_relative: Option<f64>,
    pub png_bytes: u64,
    pub exr_bytes: u64,
}

/// The `levels` stage: per level l, `level{l}_mean_relative` and `level{l}_rms_relative`.
#[derive(Serialize)]
pub(crate) struct LevelFigures {
    #[serde(flatten)]
    pub by_level: std::collections::BTreeMap<String, f64>,
}

/// The `skin` stage.
#[derive(Serialize)]
pub(crate) struct SkinFigures {
    pub skeleton: &'static str,
    pub weights: &'static str,
    pub joints: usize,
    #[serde(flatten)]
    pub automatic: Option<AutoSkinFigures>,
}

/// Present for the automatic skeleton and bone-heat weights.
#[derive(Serialize)]
pub(crate) struct AutoSkinFigures {
    pub joints_inside: usize,
    pub axis: [f64; 3],
    pub invisible_vertices: usize,
}

/// The `animation` stage: the clip, the exports and the tearing figures.
#[derive(Serialize)]
pub(crate) struct AnimationFigures {
    pub clip: String,
    #[serde(flatten)]
    pub retarget: Option<RetargetFigures>,
    pub frames: usize,
    pub frame_time: f64,
    pub duration: f64,
    pub joints: usize,
    pub detail_vertices: usize,
    pub model_glb_bytes: u64,
    pub layered_glb_bytes: u64,
    pub read_back_vertices: usize,
    pub control_skeleton_glb_bytes: u64,
    #[serde(flatten)]
    pub tearing: TearingFigures,
}

/// Present when the motion was retargeted onto the model's skeleton.
#[derive(Serialize)]
pub(crate) struct RetargetFigures {
    pub retarget_method: String,
    pub retarget_pairs: usize,
    pub retarget_scale: f64,
}

/// Edge stretch over the clip (issue 17), in the library's frames and in model.glb.
#[derive(Serialize)]
pub(crate) struct TearingFigures {
    pub control_stretch_max: f64,
    pub control_stretch_p999: f64,
    pub glb_control_stretch_max: f64,
    pub stretch_frames: usize,
    pub stretch_frame_step: usize,
    #[serde(flatten)]
    pub detail: Option<DetailStretch>,
    #[serde(flatten)]
    pub template: Option<TemplateStretch>,
}

#[derive(Serialize)]
pub(crate) struct DetailStretch {
    pub detail_stretch_max: f64,
    pub detail_stretch_p999: f64,
    pub detail_worst_frame: usize,
    pub detail_to_control_stretch: f64,
    pub glb_detail_stretch_max: f64,
    pub glb_detail_to_control_stretch: f64,
}

#[derive(Serialize)]
pub(crate) struct TemplateStretch {
    pub template_stretch_p999: f64,
    pub control_to_template_stretch_p999: f64,
}

/// The `pictures` stage.
#[derive(Serialize)]
pub(crate) struct PictureFigures {
    pub error_p99: f64,
    pub error_max: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub worst_frame: Option<usize>,
    pub animation_frames: usize,
}

/// The `hull` stage, beside the hull's own report (`HullReport::to_json`).
#[derive(Serialize)]
pub(crate) struct HullFigures {
    pub min_reprojection_iou: f64,
    #[serde(flatten)]
    pub file: FileFigures,
}

/// The `report` stage.
#[derive(Serialize)]
pub(crate) struct ReportFigures {
    pub files: usize,
}

/// A figures struct as its JSON object's entries.
pub(crate) fn entries(figures: &impl Serialize) -> serde_json::Map<String, Value> {
    // The structs above serialise to objects of numbers, strings and arrays; nothing else can
    // come back, and an empty object would show in every test of the report.
    match serde_json::to_value(figures) {
        Ok(Value::Object(map)) => map,
        _ => serde_json::Map::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keys(figures: &impl Serialize) -> Vec<String> {
        entries(figures).keys().cloned().collect()
    }

    #[test]
    fn optional_parts_are_left_out_and_unquantised_steps_are_null() {
        let load = LoadFigures {
            vertices: 4,
            triangles: 4,
            welded_vertices: 0,
            boundary_loops: 0,
            non_manifold_edges: 0,
            non_manifold_vertices: 0,
            components: 1,
            diagonal: 1.5,
            bytes: None,
            template: None,
            motion: Some(MotionCounts { motion_frames: 10, motion_joints: 3 }),
        };
        // Sorted (serde_json's map), as report.json has always listed them.
        assert_eq!(
            keys(&load),
            [
                "boundary_loops",
                "components",
                "diagonal",
                "motion_frames",
                "motion_joints",
                "non_manifold_edges",
                "non_manifold_vertices",
                "triangles",
                "vertices",
                "welded_vertices",
            ]
        );
        let e = entries(&load);
        assert_eq!(e["diagonal"], serde_json::json!(1.5));
        assert_eq!(e["motion_frames"], serde_json::json!(10));

        let skin = SkinFigures { skeleton: "s", weights: "w", joints: 2, automatic: None };
        assert_eq!(keys(&skin), ["joints", "skeleton", "weights"]);
        let auto = SkinFigures {
            automatic: Some(AutoSkinFigures {
                joints_inside: 2,
                axis: [0.0, 1.0, 0.0],
                invisible_vertices: 0,
            }),
            ..skin
        };
        assert_eq!(entries(&auto)["axis"], serde_json::json!([0.0, 1.0, 0.0]));

        let pictures =
            PictureFigures { error_p99: 0.1, error_max: 0.2, worst_frame: None, animation_frames: 4 };
        assert_eq!(keys(&pictures), ["animation_frames", "error_max", "error_p99"]);

        let bake = BakeFigures {
            map_size_from: "--map",
            scan_median_edge: None,
            level_spacing: None,
            texel_size: None,
            width: 64,
            height: 64,
            charts: 3,
            utilisation: 0.5,
            coverage_fraction: 1.0,
            fold_texels: 0,
            filled_texels: 2,
            min_d: -0.1,
            max_d: 0.1,
            quantisation_step: None,
            quantisation_step_relative: None,
            png_bytes: 10,
            exr_bytes: 20,
        };
        let e = entries(&bake);
        assert!(!e.contains_key("scan_median_edge") && !e.contains_key("texel_size"));
        assert_eq!(e["quantisation_step"], Value::Null);
        assert_eq!(e["quantisation_step_relative"], Value::Null);

        let mut by_level = std::collections::BTreeMap::new();
        by_level.insert("level0_mean_relative".to_string(), 1e-3);
        assert_eq!(keys(&LevelFigures { by_level }), ["level0_mean_relative"]);
    }
}
