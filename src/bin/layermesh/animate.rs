//! `layermesh animate`: a model skinned and animated by a clip, written as .glb.

use std::path::Path;
use std::time::Instant;

use glam::Vec3;
use layermesh::displacement::Atlas;
use layermesh::displacement::image::{DisplacementImage, read_displacement};
use layermesh::mesh::Mesh;
use layermesh::param::Param;
use serde_json::{Value, json};

use layermesh::skin::{
    Clip, Detail, GltfModel, LayeredExport, LayeredModel, MapLayer, RetargetOptions, Skeleton, Skinning,
    WeightFormat, read_bvh, read_gltf_model, retarget,
};

use crate::args::{CommonArgs, check_output_dir, load, median_ms, number, read_fields_file};

/// The skinned control mesh for `animate`: the model's mesh (or `--control`, or the param's
/// control mesh) welded, with weights from the model by vertex index when the counts agree,
/// else from the nearest model vertex; `rest` is the model position each control vertex
/// corresponds to (for refitting the skeleton into a reshaped control mesh).
pub(crate) struct AnimateControl {
    pub(crate) mesh: Mesh,
    pub(crate) weights: layermesh::skin::SkinWeights,
    pub(crate) weights_from: &'static str,
    pub(crate) rest: Vec<Vec3>,
}

pub(crate) fn animate_control(
    model: &layermesh::skin::GltfModel,
    control: Option<Mesh>,
) -> Result<AnimateControl, String> {
    let (model_welded, model_report) = model.mesh.weld(0.0).map_err(|e| e.to_string())?;
    let welded_weights = model.weights.select(&model_report.first_members());
    let given = control.is_some();
    let raw = control.unwrap_or_else(|| model.mesh.clone());
    let (welded, report) = raw.weld(0.0).map_err(|e| e.to_string())?;
    // Welding keeps one copy's uvs across seams: without the model's texture they mean nothing.
    let mesh =
        Mesh::new(welded.positions().to_vec(), welded.triangles().to_vec()).map_err(|e| e.to_string())?;
    if mesh.vertex_count() == model_welded.vertex_count() {
        let rest = model_welded.positions().to_vec();
        return Ok(AnimateControl { mesh, weights: welded_weights, weights_from: "model", rest });
    }
    if given && raw.vertex_count() == model.mesh.vertex_count() {
        let first = report.first_members();
        let rest = first.iter().map(|&v| model.mesh.positions()[v as usize]).collect();
        return Ok(AnimateControl {
            mesh,
            weights: model.weights.select(&first),
            weights_from: "model",
            rest,
        });
    }
    // Another topology: each vertex takes the weights of the nearest model vertex.
    let nearest = layermesh::spatial::nearest_indices(model_welded.positions(), mesh.positions());
    let rest = nearest.iter().map(|&v| model_welded.positions()[v as usize]).collect();
    Ok(AnimateControl {
        mesh,
        weights: welded_weights.select(&nearest),
        weights_from: "nearest model vertex",
        rest,
    })
}

/// A joint map file: one 'SOURCE TARGET' pair of joint names per line.
pub(crate) fn read_joint_map(path: &str) -> Result<Vec<(String, String)>, String> {
    let lines = read_fields_file(path, |bad, fields| match fields {
        [s, t] => Ok((s.to_string(), t.to_string())),
        _ => Err(bad(format!("expected 'SOURCE TARGET' joint names, found {} fields", fields.len()))),
    })?;
    Ok(lines.into_iter().map(|(_, p)| p).collect())
}

/// `layermesh animate`.
#[derive(clap::Args)]
pub(crate) struct AnimateArgs {
    /// The model: a skinned glTF (.glb or .gltf)
    #[arg(long, value_name = "MODEL.glb")]
    pub(crate) model: String,
    /// The motion clip (.bvh, or a glTF's clip)
    #[arg(long, value_name = "CLIP.bvh|CLIP.glb")]
    pub(crate) motion: String,
    /// The animated model written (.glb)
    #[arg(short = 'o', value_name = "OUT.glb")]
    pub(crate) out: String,
    /// Which clip of a glTF motion file (0-based)
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = number::<usize>)]
    pub(crate) clip: usize,
    /// The control mesh (default MODEL's mesh)
    #[arg(long, value_name = "CONTROL")]
    pub(crate) control: Option<String>,
    /// The detail mesh of --param (the exact detail layer)
    #[arg(long, value_name = "DETAIL")]
    pub(crate) detail: Option<String>,
    /// DETAIL's parameterisation (.lmp; its control mesh is used)
    #[arg(long, value_name = "P.lmp")]
    pub(crate) param: Option<String>,
    /// A displacement map as the detail layer (what bake wrote)
    #[arg(long, value_name = "DISP")]
    pub(crate) displacement: Option<String>,
    /// Subdivision level the map is rebuilt at
    #[arg(long, value_name = "K", value_parser = number::<u32>)]
    pub(crate) level: Option<u32>,
    /// Joint map: 'SOURCE TARGET' joint names per line
    #[arg(long, value_name = "MAP.txt")]
    pub(crate) map: Option<String>,
    /// Root motion scale (default from the leg lengths)
    #[arg(long, value_name = "S", value_parser = number::<f64>)]
    pub(crate) scale: Option<f64>,
    /// Frames FIRST (inclusive) to END (exclusive); either may be left out
    #[arg(long, value_name = "FIRST:END")]
    pub(crate) frames: Option<String>,
    /// Every N-th frame
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = number::<usize>)]
    pub(crate) step: usize,
    /// Measure dual-quaternion skinning instead of linear blend
    #[arg(long)]
    pub(crate) dqs: bool,
    /// Bone-heat weights instead of the model's
    #[arg(long)]
    pub(crate) auto_weights: bool,
    /// Leave the detail mesh out of the file
    #[arg(long)]
    pub(crate) no_detail_mesh: bool,
    #[command(flatten)]
    pub(crate) common: CommonArgs,
}

fn read_file(path: &str) -> Result<Vec<u8>, String> {
    layermesh::files::read(Path::new(path)).map_err(|e| e.to_string())
}

/// A glTF file read as a model (its relative buffers beside it).
fn read_model(path: &str) -> Result<GltfModel, String> {
    let base = Path::new(path).parent().map(Path::to_path_buf);
    read_gltf_model(&read_file(path)?, path, base.as_deref()).map_err(|e| e.to_string())
}

/// The argument combinations animate refuses before reading anything.
fn check_args(args: &AnimateArgs) -> Result<(), String> {
    if !args.out.to_ascii_lowercase().ends_with(".glb") {
        return Err(format!("-o {}: animate writes binary glTF; use a .glb name", args.out));
    }
    check_output_dir("-o", &args.out)?;
    if args.step == 0 {
        return Err("--step must be at least 1".into());
    }
    if args.detail.is_some() != args.param.is_some() {
        return Err("--detail DETAIL and --param P.lmp go together (the exact detail layer)".into());
    }
    if args.param.is_some() && args.displacement.is_some() {
        return Err(
            "give either --detail/--param (exact) or --displacement/--level (the map), not both".into()
        );
    }
    Ok(())
}

/// A baked map and its atlas, kept for the export, with its PNG quantisation step (0 for EXR).
type MapData = (Atlas, DisplacementImage, f64);

/// The detail layer: `--detail`/`--param` (exact) or `--displacement`/`--level` (the map, also
/// returned for the export), or none; and its description for the JSON report.
fn load_detail(
    args: &AnimateArgs,
    param: Option<&Param>,
    control: &Mesh,
) -> Result<(Option<Detail>, Value, Option<MapData>), String> {
    if let Some(p) = param {
        let detail_path = args.detail.as_deref().unwrap_or_default();
        let mut detail_mesh = load(detail_path)?;
        if detail_mesh.vertex_count() != p.points().len() {
            // A .lmp made with --weld maps the welded vertices.
            let (welded, _) = detail_mesh.weld(0.0).map_err(|e| e.to_string())?;
            if welded.vertex_count() == p.points().len() {
                detail_mesh = welded;
            }
        }
        if detail_mesh.vertex_count() != p.points().len() {
            return Err(format!(
                "{detail_path} has {} vertices, the parameterisation {} points: give the mesh it was built from",
                detail_mesh.vertex_count(),
                p.points().len()
            ));
        }
        if p.control().vertex_count() != control.vertex_count() {
            return Err(
                "the parameterisation's control mesh is not welded (build it over a welded control mesh)"
                    .into(),
            );
        }
        let detail = Detail::from_param(p, detail_mesh.triangles().to_vec()).map_err(|e| e.to_string())?;
        return Ok((Some(detail), json!("param"), None));
    }
    let Some(d) = &args.displacement else { return Ok((None, Value::Null, None)) };
    let level = args.level.ok_or("--displacement needs --level K")?;
    let read = read_displacement(Path::new(d)).map_err(|e| e.to_string())?;
    let atlas = Atlas::from_corner_uvs(control, read.uvs).map_err(|e| format!("{d}: {e}"))?;
    let img = read.image;
    let detail = Detail::from_image(control, &atlas, &img.values, img.width, img.height, level)
        .map_err(|e| e.to_string())?;
    // A PNG's own step, so that the export holds the same codes.
    let step = read.quantisation.map_or(0.0, |q| q.scale);
    Ok((Some(detail), json!({"displacement": d, "level": level}), Some((atlas, img, step))))
}

/// The clip of `--motion` (`--clip`, `--frames`, `--step`) on `skeleton`: retargeted unless it
/// is the same skeleton and no `--map` is given; with the retarget's JSON report (or null).
fn load_clip(args: &AnimateArgs, skeleton: &Skeleton) -> Result<(Clip, Value), String> {
    let motion_path = &args.motion;
    let (source, clips) = if motion_path.to_ascii_lowercase().ends_with(".bvh") {
        let (s, c, _) = read_bvh(&read_file(motion_path)?, motion_path).map_err(|e| e.to_string())?;
        (s, vec![c])
    } else {
        let m = read_model(motion_path)?;
        (m.skeleton, m.clips)
    };
    let clip_index = args.clip;
    let clip: &Clip = clips.get(clip_index).ok_or_else(|| {
        format!("{motion_path}: --clip {clip_index}, but the file has {} clips", clips.len())
    })?;
    let (first, last) = match &args.frames {
        Some(r) => frame_range(r, clip.frames.len())?,
        None => (0, clip.frames.len()),
    };
    let clip = clip.subclip(first, last, args.step);
    let map = args.map.as_deref().map(read_joint_map).transpose()?;
    if source == *skeleton && map.is_none() {
        return Ok((clip, Value::Null));
    }
    let options = RetargetOptions { map, scale: args.scale, ..Default::default() };
    let (c, r) = retarget(&source, &clip, skeleton, &options).map_err(crate::option_flags::message)?;
    let j = json!({
        "method": r.method, "pairs": r.pairs.len(), "scale": r.scale,
        "frame_rotation_degrees": r.frame_rotation_degrees, "sides": r.sides,
        "unmapped_target_joints": r.unmapped_target_joints,
        "map": r.pairs.iter().map(|(s, t)| json!([s, t])).collect::<Vec<_>>(),
    });
    Ok((c, j))
}

/// `--frames FIRST:END` of a clip of `frames` frames (FIRST default 0, END default `frames`).
fn frame_range(r: &str, frames: usize) -> Result<(usize, usize), String> {
    let (a, b) = r.split_once(':').ok_or_else(|| format!("--frames '{r}': expected FIRST:END"))?;
    let a: usize =
        if a.is_empty() { 0 } else { a.parse().map_err(|_| format!("--frames '{r}': bad FIRST"))? };
    let b: usize =
        if b.is_empty() { frames } else { b.parse().map_err(|_| format!("--frames '{r}': bad END"))? };
    if a >= b || b > frames {
        return Err(format!("--frames {a}:{b} is not inside the clip's 0:{frames}"));
    }
    Ok((a, b))
}

/// Per-frame cost, measured on up to 60 frames spread over the clip: the skinning times and,
/// with a detail layer, the skinning + detail rebuild times (seconds).
fn time_frames(layered: &LayeredModel, clip: &Clip, threads: usize) -> Result<(Vec<f64>, Vec<f64>), String> {
    let samples: Vec<usize> = (0..60.min(clip.frames.len()))
        .map(|k| k * clip.frames.len() / 60.min(clip.frames.len()).max(1))
        .collect();
    let (mut skin_times, mut frame_times) = (Vec::new(), Vec::new());
    layermesh::parallel::with_threads(threads, || -> Result<(), String> {
        for &f in &samples {
            let t0 = Instant::now();
            let posed = layered.pose_control(&clip.frames[f]).map_err(|e| e.to_string())?;
            skin_times.push(t0.elapsed().as_secs_f64());
            if let Some(d) = &layered.detail {
                d.positions(&posed).map_err(|e| e.to_string())?;
                frame_times.push(t0.elapsed().as_secs_f64());
            }
        }
        Ok(())
    })
    .map_err(|e| e.to_string())??;
    Ok((skin_times, frame_times))
}

/// What [`build_layered`] makes.
struct Layered {
    model: LayeredModel,
    control: AnimateControl,
    refit_rms: Option<f64>,
    /// The detail layer's description in the JSON report.
    detail_kind: Value,
    map_data: Option<MapData>,
}

/// The layered model: MODEL's skeleton (refitted into a given control mesh) and weights (or
/// bone heat), the control mesh, the detail layer; with the control, the refit's RMS and the
/// detail's JSON description and map.
fn build_layered(args: &AnimateArgs, model: &GltfModel) -> Result<Layered, String> {
    let skinning = if args.dqs { Skinning::DualQuaternion } else { Skinning::LinearBlend };
    let param = args.param.as_ref().map(|p| Param::load(p).map_err(|e| e.to_string())).transpose()?;
    let control_input = match (&param, &args.control) {
        (Some(p), None) => Some(p.control().clone()),
        (Some(_), Some(_)) => {
            return Err("--control is not needed with --param: its control mesh is in the .lmp".into());
        }
        (None, Some(c)) => Some(load(c)?),
        (None, None) => None,
    };
    let reshaped = control_input.is_some();
    let mut control = animate_control(model, control_input)?;
    // A reshaped control mesh (e.g. the model fitted to a scan) carries its skeleton along.
    let (skeleton, refit_rms) = if reshaped {
        let (s, rms) = layermesh::skin::refit_skeleton(
            &model.skeleton,
            &control.weights,
            &control.rest,
            control.mesh.positions(),
        )
        .map_err(|e| e.to_string())?;
        (s, Some(rms))
    } else {
        (model.skeleton.clone(), None)
    };
    if args.auto_weights {
        let (w, _) = layermesh::skin::bone_heat(&control.mesh, &skeleton, &Default::default())
            .map_err(|e| e.to_string())?;
        control.weights = w;
        control.weights_from = "bone heat";
    }
    let (detail, detail_kind, map_data) = load_detail(args, param.as_ref(), &control.mesh)?;
    let mut layered = LayeredModel::new(skeleton, control.mesh.clone(), control.weights.clone(), skinning)
        .map_err(|e| e.to_string())?;
    if let Some(d) = detail {
        layered = layered.with_detail(d).map_err(|e| e.to_string())?;
    }
    Ok(Layered { model: layered, control, refit_rms, detail_kind, map_data })
}

pub(crate) fn animate_cmd(args: &AnimateArgs) -> Result<(), String> {
    check_args(args)?;
    let (model_path, motion_path, out) = (&args.model, &args.motion, &args.out);
    let start = Instant::now();
    let model = read_model(model_path)?;
    let Layered { model: layered, control, refit_rms, detail_kind, map_data } = build_layered(args, &model)?;
    let (clip, retarget_json) = load_clip(args, &layered.skeleton)?;
    let (skin_times, frame_times) = time_frames(&layered, &clip, args.common.threads)?;

    let map_layer = map_data.as_ref().map(|(atlas, img, step)| MapLayer {
        atlas,
        values: &img.values,
        width: img.width,
        height: img.height,
        step: *step,
    });
    let with_detail = layered.detail.is_some() && !args.no_detail_mesh;
    let bytes = layered
        .to_glb(&LayeredExport {
            clip: Some(&clip),
            map: map_layer,
            detail: with_detail,
            weights: WeightFormat::F32,
        })
        .map_err(|e| e.to_string())?;
    layermesh::files::write_atomic(Path::new(out), &bytes).map_err(|e| e.to_string())?;
    let seconds = start.elapsed().as_secs_f64();
    let r = &model.repairs;
    if args.common.output.json {
        let v = json!({
            "model": model_path, "motion": motion_path, "output": out, "bytes": bytes.len(),
            "joints": model.skeleton.len(), "frames": clip.frames.len(), "frame_time": clip.frame_time,
            "duration": clip.duration(),
            "skinning": if args.dqs { "dual_quaternion" } else { "linear_blend" },
            "control_vertices": control.mesh.vertex_count(), "control_triangles": control.mesh.triangle_count(),
            "weights_from": control.weights_from,
            "skeleton_refit_rms": refit_rms,
            "detail": detail_kind,
            "detail_vertices": layered.detail.as_ref().map(|d| d.vertex_count()),
            "detail_triangles": layered.detail.as_ref().map(|d| d.triangles().len()),
            "retarget": retarget_json,
            "repairs": {"renormalized": r.renormalized, "min_sum": r.min_sum, "max_sum": r.max_sum,
                        "truncated": r.truncated, "merged_duplicates": r.merged_duplicates},
            "notes": model.notes,
            "skin_ms_median": median_ms(skin_times),
            "frame_ms_median": if frame_times.is_empty() { Value::Null } else { json!(median_ms(frame_times)) },
            "seconds": seconds,
        });
        println!("{v}");
    } else {
        println!(
            "animate {model_path} with {motion_path} -> {out}: {} joints, {} frames at {:.1} fps, control {} vertices (weights: {}){}",
            model.skeleton.len(),
            clip.frames.len(),
            1.0 / clip.frame_time,
            control.mesh.vertex_count(),
            control.weights_from,
            layered
                .detail
                .as_ref()
                .map(|d| format!(", detail {} vertices", d.vertex_count()))
                .unwrap_or_default()
        );
        for n in &model.notes {
            println!("  note: {n}");
        }
        if let Some(p) = retarget_json.get("pairs") {
            println!(
                "  retargeted ({}): {p} joints mapped, scale {:.4}",
                retarget_json["method"], retarget_json["scale"]
            );
        }
        println!("  per frame: skinning {:.3} ms (median)", median_ms(skin_times.clone()));
        if !frame_times.is_empty() {
            println!(
                "  per frame: skinning + detail rebuild {:.3} ms (median)",
                median_ms(frame_times.clone())
            );
        }
    }
    Ok(())
}
