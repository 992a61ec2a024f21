//! `layermesh animate`: a model skinned and animated by a clip, written as .glb.

use std::path::Path;
use std::time::Instant;

use glam::Vec3;
use layermesh::displacement::Atlas;
use layermesh::displacement::image::read_displacement;
use layermesh::mesh::Mesh;
use layermesh::param::Param;
use serde_json::{Value, json};

use crate::args::{Args, check_output_dir, load, median_ms, read_fields_file};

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

pub(crate) fn animate_cmd(args: &Args) -> Result<(), String> {
    use layermesh::skin::{
        Clip, Detail, LayeredExport, LayeredModel, MapLayer, RetargetOptions, Skinning, read_bvh,
        read_gltf_model, retarget,
    };
    args.only(&[
        "--json",
        "-o",
        "--model",
        "--motion",
        "--clip",
        "--control",
        "--detail",
        "--param",
        "--displacement",
        "--level",
        "--map",
        "--scale",
        "--frames",
        "--step",
        "--dqs",
        "--auto-weights",
        "--no-detail-mesh",
        "--threads",
    ])?;
    if !args.positional.is_empty() {
        return Err(format!("animate takes options only, found '{}'", args.positional[0]));
    }
    let model_path = args.value("--model").ok_or("animate needs --model MODEL.glb")?;
    let motion_path = args.value("--motion").ok_or("animate needs --motion CLIP.bvh|CLIP.glb")?;
    let out = args.value("-o").ok_or("animate needs -o OUT.glb")?;
    if !out.to_ascii_lowercase().ends_with(".glb") {
        return Err(format!("-o {out}: animate writes binary glTF; use a .glb name"));
    }
    check_output_dir("-o", out)?;
    let threads = args.number::<usize>("--threads")?.unwrap_or(0);
    let step = args.number::<usize>("--step")?.unwrap_or(1);
    if step == 0 {
        return Err("--step must be at least 1".into());
    }
    let clip_index = args.number::<usize>("--clip")?.unwrap_or(0);
    let scale = args.number::<f64>("--scale")?;
    let skinning = if args.has("--dqs") { Skinning::DualQuaternion } else { Skinning::LinearBlend };
    if args.has("--detail") != args.has("--param") {
        return Err("--detail DETAIL and --param P.lmp go together (the exact detail layer)".into());
    }
    if args.has("--param") && args.has("--displacement") {
        return Err(
            "give either --detail/--param (exact) or --displacement/--level (the map), not both".into()
        );
    }
    let start = Instant::now();

    let read = |path: &str| layermesh::files::read(Path::new(path)).map_err(|e| e.to_string());
    let base = |path: &str| Path::new(path).parent().map(Path::to_path_buf);
    let model = read_gltf_model(&read(model_path)?, model_path, base(model_path).as_deref())
        .map_err(|e| e.to_string())?;

    // The control mesh, its weights, and the detail layer.
    let param = args.value("--param").map(|p| Param::load(p).map_err(|e| e.to_string())).transpose()?;
    let displacement = args.value("--displacement");
    let control_input = match (&param, args.value("--control")) {
        (Some(p), None) => Some(p.control().clone()),
        (Some(_), Some(_)) => {
            return Err("--control is not needed with --param: its control mesh is in the .lmp".into());
        }
        (None, Some(c)) => Some(load(c)?),
        (None, None) => None,
    };
    let reshaped = control_input.is_some();
    let mut control = animate_control(&model, control_input)?;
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
    if args.has("--auto-weights") {
        let (w, _) = layermesh::skin::bone_heat(&control.mesh, &skeleton, &Default::default())
            .map_err(|e| e.to_string())?;
        control.weights = w;
        control.weights_from = "bone heat";
    }
    let mut detail_kind = Value::Null;
    let mut map_data = None;
    let detail = if let Some(p) = &param {
        let detail_path = args.value("--detail").unwrap_or_default();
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
        if p.control().vertex_count() != control.mesh.vertex_count() {
            return Err(
                "the parameterisation's control mesh is not welded (build it over a welded control mesh)"
                    .into(),
            );
        }
        detail_kind = json!("param");
        Some(Detail::from_param(p, detail_mesh.triangles().to_vec()).map_err(|e| e.to_string())?)
    } else if let Some(d) = displacement {
        let level = args.number::<u32>("--level")?.ok_or("--displacement needs --level K")?;
        let read = read_displacement(Path::new(d)).map_err(|e| e.to_string())?;
        let atlas = Atlas::from_corner_uvs(&control.mesh, read.uvs).map_err(|e| format!("{d}: {e}"))?;
        let img = read.image;
        let detail = Detail::from_image(&control.mesh, &atlas, &img.values, img.width, img.height, level)
            .map_err(|e| e.to_string())?;
        detail_kind = json!({"displacement": d, "level": level});
        // A PNG's own step, so that the export holds the same codes.
        let step = read.quantisation.map_or(0.0, |q| q.scale);
        map_data = Some((atlas, img, step));
        Some(detail)
    } else {
        None
    };
    let mut layered =
        LayeredModel::new(skeleton.clone(), control.mesh.clone(), control.weights.clone(), skinning)
            .map_err(|e| e.to_string())?;
    if let Some(d) = detail {
        layered = layered.with_detail(d).map_err(|e| e.to_string())?;
    }

    // The motion, retargeted when its skeleton is not the model's.
    let (source, clips) = if motion_path.to_ascii_lowercase().ends_with(".bvh") {
        let (s, c, _) = read_bvh(&read(motion_path)?, motion_path).map_err(|e| e.to_string())?;
        (s, vec![c])
    } else {
        let m = read_gltf_model(&read(motion_path)?, motion_path, base(motion_path).as_deref())
            .map_err(|e| e.to_string())?;
        (m.skeleton, m.clips)
    };
    let clip: &Clip = clips.get(clip_index).ok_or_else(|| {
        format!("{motion_path}: --clip {clip_index}, but the file has {} clips", clips.len())
    })?;
    let (first, last) = match args.value("--frames") {
        Some(r) => {
            let (a, b) = r.split_once(':').ok_or_else(|| format!("--frames '{r}': expected FIRST:END"))?;
            let a: usize =
                if a.is_empty() { 0 } else { a.parse().map_err(|_| format!("--frames '{r}': bad FIRST"))? };
            let b: usize = if b.is_empty() {
                clip.frames.len()
            } else {
                b.parse().map_err(|_| format!("--frames '{r}': bad END"))?
            };
            if a >= b || b > clip.frames.len() {
                return Err(format!("--frames {a}:{b} is not inside the clip's 0:{}", clip.frames.len()));
            }
            (a, b)
        }
        None => (0, clip.frames.len()),
    };
    let clip = clip.subclip(first, last, step);
    let same_skeleton = source == skeleton;
    let map = args.value("--map").map(read_joint_map).transpose()?;
    let (clip, retarget_json) = if same_skeleton && map.is_none() {
        (clip, Value::Null)
    } else {
        let options = RetargetOptions { map, scale, ..Default::default() };
        let (c, r) = retarget(&source, &clip, &skeleton, &options).map_err(|e| e.to_string())?;
        let j = json!({
            "method": r.method, "pairs": r.pairs.len(), "scale": r.scale,
            "frame_rotation_degrees": r.frame_rotation_degrees, "sides": r.sides,
            "unmapped_target_joints": r.unmapped_target_joints,
            "map": r.pairs.iter().map(|(s, t)| json!([s, t])).collect::<Vec<_>>(),
        });
        (c, j)
    };

    // Per-frame cost, measured on up to 60 frames spread over the clip.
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

    let map_layer = map_data.as_ref().map(|(atlas, img, step)| MapLayer {
        atlas,
        values: &img.values,
        width: img.width,
        height: img.height,
        step: *step,
    });
    let with_detail = layered.detail.is_some() && !args.has("--no-detail-mesh");
    let bytes = layered
        .to_glb(&LayeredExport { clip: Some(&clip), map: map_layer, detail: with_detail })
        .map_err(|e| e.to_string())?;
    layermesh::files::write_atomic(Path::new(out), &bytes).map_err(|e| e.to_string())?;
    let seconds = start.elapsed().as_secs_f64();
    let r = &model.repairs;
    if args.has("--json") {
        let v = json!({
            "model": model_path, "motion": motion_path, "output": out, "bytes": bytes.len(),
            "joints": model.skeleton.len(), "frames": clip.frames.len(), "frame_time": clip.frame_time,
            "duration": clip.duration(),
            "skinning": if skinning == Skinning::DualQuaternion { "dual_quaternion" } else { "linear_blend" },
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
