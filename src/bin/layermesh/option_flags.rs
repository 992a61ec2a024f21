//! The library's option field names as this tool's flags: an options struct's `validate()`
//! names the field at fault (`layermesh::options::OptionError`), and the CLI says which flag.

use layermesh::Error;
use layermesh::options::OptionError;
use layermesh::pipeline::PipelineError;

/// The flag that sets the options field `field`; the field's own name when no flag sets it.
pub(crate) fn flag(field: &str) -> String {
    let flag = match field {
        "target_triangles" | "faces" => "--faces",
        "max_error" => "--max-error",
        "max_error_relative" => "--max-error-relative",
        "injective" => "--unconstrained",
        "preserve_boundary" => "--preserve-boundary",
        "locked_vertices" => "--lock-vertices",
        "locked_edges" => "--lock-edges",
        "max_normal_deviation_degrees" => "--max-normal-deviation",
        "min_triangle_quality" => "--min-quality",
        "max_abs_d" => "--max-abs-d",
        "fold_samples" => "--fold-samples",
        "fold_guard" => "--fold-guard",
        "shape_weight" => "--shape-weight",
        "data_weight" => "--data-weight",
        "landmark_weight" => "--landmark-weight",
        "landmarks" => "--landmarks",
        "excluded" => "--exclude",
        "fixed" => "--fix",
        "initial_sigma" => "--initial-sigma",
        "final_sigma" => "--final-sigma",
        "anneal_rate" => "--anneal-rate",
        "final_iterations" => "--iterations",
        "tolerance" => "--tolerance",
        "resolution" => "--resolution",
        "bounds" => "--bounds",
        "smoothing_iterations" => "--smooth",
        "num_threads" => "--threads",
        "gutter_texels" => "--gutter",
        "width" => "--width",
        "height" => "--height",
        "scale" => "--scale",
        "map_size" => "--map",
        "map_step" => "--map-step",
        "level" => "--level",
        "metro_samples" => "--metro-samples",
        "chain_joints" => "--joints",
        "picture_size" => "--picture-size",
        "up" => "--up",
        "face_samples" => "--samples",
        "edge_samples" => "--edge-samples",
        other => return other.to_string(),
    };
    flag.to_string()
}

/// An option error in this tool's words: its fields named by their flags.
pub(crate) fn flag_message(e: &OptionError) -> String {
    e.render(&flag)
}

/// A library error as the tool prints it: option errors name flags, the rest as the library
/// words them.
pub(crate) fn message(e: Error) -> String {
    match e {
        Error::Option(o) => flag_message(&o),
        e => e.to_string(),
    }
}

/// A pipeline error as the tool prints it ("stage 'control': ..."), option errors naming flags.
pub(crate) fn pipeline_message(e: PipelineError) -> String {
    format!("stage '{}': {}", e.stage, message(e.error))
}
