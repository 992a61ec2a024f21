use std::path::{Path, PathBuf};

use glam::Vec3;

use super::*;
use crate::param::tests::icosphere;

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("layermesh-pipeline-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Entries of `dir`'s parent whose names start with `.{dir name}.partial`: staging left behind.
fn leftover_staging(dir: &Path) -> Vec<String> {
    let name = dir.file_name().unwrap().to_string_lossy().into_owned();
    std::fs::read_dir(dir.parent().unwrap())
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&format!(".{name}.partial")))
        .collect()
}

fn small_options() -> PipelineOptions {
    PipelineOptions {
        faces: 80,
        map_size: 128,
        level: 1,
        metro_samples: 5_000,
        fold_samples: 2_000,
        picture_size: 96,
        animation_pictures: 2,
        ..PipelineOptions::default()
    }
}

fn inputs(scan: &Mesh) -> Inputs<'_> {
    Inputs { scan, scan_name: "test sphere", scan_bytes: None, template: None, motion: None }
}

/// An error names its stage, and nothing is left behind: no output, no staging.
fn assert_fails_cleanly(result: PipelineResult<PipelineReport>, stage: &str, words: &str, out: &Path) {
    let e = result.expect_err("the run must fail");
    assert_eq!(e.stage, stage, "{e}");
    assert!(e.to_string().contains(words), "'{e}' should mention '{words}'");
    assert!(e.to_string().starts_with(&format!("stage '{stage}'")), "{e}");
    assert!(!out.exists(), "{} must not be created by a failed run", out.display());
    assert!(leftover_staging(out).is_empty(), "staging left: {:?}", leftover_staging(out));
}

#[test]
fn a_small_sphere_runs_end_to_end_without_a_template() {
    let scan = icosphere(4, 1.0);
    let out = tmp("sphere");
    let stages = std::sync::Mutex::new(Vec::new());
    let progress = |s: &'static str, f: f32| {
        assert!((0.0..=1.0).contains(&f));
        let mut v = stages.lock().unwrap();
        if v.last() != Some(&s) {
            v.push(s);
        }
    };
    let report = run(&inputs(&scan), &small_options(), &out, Some(&progress)).unwrap();
    assert_eq!(
        *stages.lock().unwrap(),
        ["load", "control", "param", "displacement", "levels", "skin", "animation", "pictures", "report"]
    );
    assert_eq!(report.path, "no template");
    assert!(report.stage("control").unwrap().number("triangles").unwrap() <= 80.0);
    assert_eq!(report.stage("param").unwrap().number("mapped_fraction"), Some(1.0));
    // The PNG is quantised with the automatic step of the diagonal (level 1: 4 x level 3's);
    // the EXR keeps the exact bake.
    let step = report.stage("displacement").unwrap().number("quantisation_step_relative").unwrap();
    assert!((step / (4.0 * 6.4e-5) - 1.0).abs() < 1e-9, "{step}");
    let png = crate::displacement::image::read_displacement(&out.join("displacement.png")).unwrap();
    let exr = crate::displacement::image::read_displacement(&out.join("displacement.exr")).unwrap();
    let q = png.quantisation.unwrap();
    assert!((q.scale / (step * scan.bbox_diagonal()) - 1.0).abs() < 1e-9);
    // Empty texels are 0 in the EXR and code 0 in the PNG; the others round.
    let inside: Vec<(f32, f32)> = (png.image.values.iter().zip(&exr.image.values))
        .filter(|(_, e)| **e != 0.0)
        .map(|(p, e)| (*p, *e))
        .collect();
    assert!(inside.len() > png.image.values.len() / 4, "{} texels in range", inside.len());
    let off = inside.iter().map(|(p, e)| f64::from((p - e).abs())).fold(0.0, f64::max);
    assert!(off <= q.scale / 2.0 * 1.001 && off > 0.0, "{off} vs step {}", q.scale);
    // Level 1 halves the control's edges: the chord error of the flat pieces falls about 4x
    // (measured 0.0116 of the radius after about 0.04 at level 0).
    let last = report.levels.last().unwrap();
    assert_eq!(last.level, 1);
    assert!(last.metro.forward.mean < 0.02, "{:?}", last.metro.forward);
    assert!(last.metro.forward.mean < 0.5 * report.levels[0].metro.forward.mean);
    for f in output_files(1) {
        assert!(out.join(&f).is_file(), "{} missing", f.display());
    }
    for p in ["scan", "control", "level1", "error", "displacement", "frame0", "frame1"] {
        assert!(out.join(format!("pictures/{p}.png")).is_file(), "{p}.png missing");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert!(json["generator"].as_str().unwrap().starts_with("layermesh pipeline"));
    assert_eq!(json["stages"].as_array().unwrap().len(), 9);
    assert_eq!(json["levels"][1]["level"], 1);
    assert!(std::fs::read_to_string(out.join("report.md")).unwrap().contains("| level | triangles |"));
    assert!(leftover_staging(&out).is_empty());

    // An earlier result is replaced; the replacement is complete.
    std::fs::write(out.join("stale.txt"), "old").unwrap();
    run(&inputs(&scan), &small_options(), &out, None).unwrap();
    assert!(!out.join("stale.txt").exists());
    assert!(out.join("model.glb").is_file());
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn the_automatic_map_follows_the_finer_of_the_scan_and_the_level() {
    use super::stages::map_size_for;
    // The scan as its own control: level L has 4^L times the scan's triangles, so the spacing
    // halves with each level and the side doubles (until the range's end).
    let scan = icosphere(5, 1.0);
    let mut edges: Vec<f64> = (scan.triangles().iter())
        .flat_map(|t| (0..3).map(move |k| (t[k], t[(k + 1) % 3])))
        .map(|(a, b)| scan.position_f64(a).distance(scan.position_f64(b)))
        .collect();
    edges.sort_by(f64::total_cmp);
    let median = edges[edges.len() / 2];
    let side = |extent: f64, spacing: f64| {
        2f64.powf((2.0 * extent / spacing).log2().round()).clamp(256.0, 4096.0) as u32
    };
    let level0 = map_size_for(&scan, &scan, 0).unwrap();
    assert_eq!(level0.scan_spacing, median);
    assert!((level0.level_spacing / median - 1.0).abs() < 1e-12);
    assert_eq!(level0.decided_by(), "the scan's median edge length (automatic)");
    assert_eq!(level0.side, side(level0.extent, median));
    for level in [1, 2] {
        let a = map_size_for(&scan, &scan, level).unwrap();
        let spacing = median / f64::from(1u32 << level);
        assert!((a.level_spacing / spacing - 1.0).abs() < 1e-12, "level {level}");
        assert_eq!(a.decided_by(), "the rebuilt level's triangle count (automatic)");
        assert_eq!(a.side, side(a.extent, spacing), "level {level}");
        assert_eq!(a.side, level0.side << level, "level {level}: doubled per level");
    }
    // A scan four times finer than the control's level 1: the scan decides.
    let fine = icosphere(5, 1.0);
    let coarse = icosphere(2, 1.0);
    let a = map_size_for(&fine, &coarse, 1).unwrap();
    assert_eq!(a.decided_by(), "the scan's median edge length (automatic)");
    assert!(a.level_spacing > a.scan_spacing);
}

#[test]
fn the_automatic_map_step_halves_per_level() {
    let at = |level: u32| PipelineOptions { level, ..PipelineOptions::default() };
    assert_eq!(PipelineOptions::default().map_step, super::MAP_STEP_AUTO);
    assert_eq!(at(3).map_step_relative(), 6.4e-5);
    assert_eq!(at(5).map_step_relative(), 1.6e-5);
    assert_eq!(at(0).map_step_relative(), 5.12e-4);
    // A given step is used as given, at any level.
    assert_eq!(PipelineOptions { map_step: 2e-5, ..at(5) }.map_step_relative(), 2e-5);
    assert_eq!(PipelineOptions { map_step: 0.0, ..at(5) }.map_step_relative(), 0.0);
    assert!(at(6).check().is_ok());
    let e = PipelineOptions { map_step: -2.0, ..at(3) }.check().unwrap_err().to_string();
    assert!(e.contains("map_step is -2: must be in [0, 1e-3] of the diagonal, or -1 (automatic)"), "{e}");
}

#[test]
fn a_foreign_output_directory_is_refused_untouched() {
    let scan = icosphere(2, 1.0);
    let out = tmp("foreign");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("mine.txt"), "keep").unwrap();
    let e = run(&inputs(&scan), &small_options(), &out, None).unwrap_err();
    assert_eq!(e.stage, "output");
    assert!(e.to_string().contains("not an earlier pipeline result"), "{e}");
    assert_eq!(std::fs::read_to_string(out.join("mine.txt")).unwrap(), "keep");
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 1);
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn stray_vertices_are_dropped_and_bad_files_stop_at_load() {
    let out = tmp("bad-scan");
    let sphere = icosphere(2, 1.0);
    let mut positions = sphere.positions().to_vec();
    positions.push(Vec3::new(5.0, 5.0, 5.0));
    // A vertex no triangle uses (scanners leave them) is dropped with a warning.
    let stray = Mesh::new(positions, sphere.triangles().to_vec()).unwrap();
    let report = run(&inputs(&stray), &small_options(), &out, None).unwrap();
    let load = report.stage("load").unwrap();
    assert!(
        load.warnings.iter().any(|w| w.contains("1 scan vertices that no triangle uses were dropped")),
        "{load:?}"
    );
    assert_eq!(report.stage("param").unwrap().number("points"), Some(sphere.vertex_count() as f64));
    std::fs::remove_dir_all(&out).unwrap();

    let missing = out.join("no-such-scan.ply");
    let e = load_scan(&missing).unwrap_err();
    assert_eq!(e.stage, "load");
    assert!(e.to_string().contains("no-such-scan.ply"), "{e}");
    let garbage = std::env::temp_dir().join(format!("layermesh-pipeline-{}-garbage.obj", std::process::id()));
    std::fs::write(&garbage, "v 0 0 0\nf 1 2 3\n").unwrap();
    let e = load_scan(&garbage).unwrap_err();
    assert_eq!(e.stage, "load");
    std::fs::remove_file(&garbage).unwrap();
    let e = load_template(&garbage).unwrap_err();
    assert_eq!(e.stage, "load");
}

/// A torus (radii 1 and 0.3) of `n` x `n / 2` quads.
fn torus(n: u32) -> Mesh {
    let m = n / 2;
    let mut positions = Vec::new();
    for i in 0..n {
        for j in 0..m {
            let (u, v) =
                (i as f32 / n as f32 * std::f32::consts::TAU, j as f32 / m as f32 * std::f32::consts::TAU);
            let r = 1.0 + 0.3 * v.cos();
            positions.push(Vec3::new(r * u.cos(), 0.3 * v.sin(), r * u.sin()));
        }
    }
    let at = |i: u32, j: u32| (i % n) * m + (j % m);
    let mut triangles = Vec::new();
    for i in 0..n {
        for j in 0..m {
            triangles.push([at(i, j), at(i, j + 1), at(i + 1, j)]);
            triangles.push([at(i + 1, j), at(i, j + 1), at(i + 1, j + 1)]);
        }
    }
    Mesh::new(positions, triangles).unwrap()
}

#[test]
fn an_unreachable_target_stops_at_control() {
    // A sphere simplifies injectively down to a tetrahedron, but a torus keeps its hole: far
    // more than 4 triangles remain when every collapse is blocked.
    let scan = torus(32);
    assert_eq!(crate::mesh::topology::topology(&scan).genus, Some(1));
    let out = tmp("target");
    let o = PipelineOptions { faces: 4, ..small_options() };
    assert_fails_cleanly(run(&inputs(&scan), &o, &out, None), "control", "give faces", &out);
    // The bumpy sphere stops above 4 triangles with the guard, which refused some collapses:
    // the message names the guard's option (the CLI puts its flag there) and says what it cost.
    let scan = crate::param::tests::bumpy(3);
    let e = run(&inputs(&scan), &o, &out, None).expect_err("blocked");
    assert!(e.to_string().contains("the fold guard (fold_guard) refused some of them, so without it"), "{e}");
    // Without the guard the torus is still blocked, and the message does not mention it.
    let o = PipelineOptions { fold_guard: None, ..o };
    let e = run(&inputs(&torus(32)), &o, &out, None).map(|_| ()).expect_err("the hole stays");
    assert!(e.to_string().contains("give faces") && !e.to_string().contains("fold guard"), "{e}");
}

#[test]
fn bad_options_stop_before_anything_runs() {
    let scan = icosphere(2, 1.0);
    let out = tmp("options");
    for (o, words) in [
        (PipelineOptions { faces: 2, ..small_options() }, "faces"),
        (PipelineOptions { map_size: 8, ..small_options() }, "map_size is 8"),
        (PipelineOptions { map_step: -1e-6, ..small_options() }, "map_step is -0.000001"),
        (PipelineOptions { map_step: f64::INFINITY, ..small_options() }, "map_step is inf"),
        (PipelineOptions { level: 9, ..small_options() }, "level is 9"),
        (PipelineOptions { cycle_seconds: f64::NAN, ..small_options() }, "cycle_seconds is NaN"),
    ] {
        assert_fails_cleanly(run(&inputs(&scan), &o, &out, None), "options", words, &out);
    }
}

#[test]
fn a_template_without_matching_weights_stops_at_load() {
    let scan = icosphere(3, 1.0);
    let out = tmp("template-weights");
    let demo = crate::demo::character(&crate::demo::DemoOptions { scan_triangles: 20_000 }).unwrap();
    let bad = Template {
        name: "broken".into(),
        mesh: scan.clone(),
        skeleton: demo.skeleton.clone(),
        weights: demo.weights.clone(),
        clips: Vec::new(),
    };
    let i = Inputs { template: Some(&bad), ..inputs(&scan) };
    assert_fails_cleanly(run(&i, &small_options(), &out, None), "load", "skin weights", &out);
}

#[test]
fn a_motion_that_cannot_drive_the_chain_stops_at_animation() {
    // The demo's humanoid walk has no humanoid to drive on a sphere's automatic chain.
    let scan = icosphere(4, 1.0);
    let out = tmp("motion");
    let demo = crate::demo::character(&crate::demo::DemoOptions { scan_triangles: 20_000 }).unwrap();
    let motion = Motion { name: "walk".into(), skeleton: demo.skeleton, clip: demo.walk };
    let i = Inputs { motion: Some(&motion), ..inputs(&scan) };
    assert_fails_cleanly(run(&i, &small_options(), &out, None), "animation", "cannot drive", &out);
}

#[test]
fn the_quick_demo_runs_both_paths_with_bounded_errors() {
    let out = tmp("demo");
    let report = run_demo(&out, &DemoRunOptions::quick(), None).unwrap();
    for (name, r) in [("no-template", &report.no_template), ("template", &report.template)] {
        let dir = out.join(name);
        assert!(dir.join("model.glb").is_file() && dir.join("report.md").is_file(), "{name}");
        let level = r.levels.last().unwrap();
        let d = level.metro.diagonal;
        // Measured at level 2 (of the diagonal, forward / backward mean): 3.3e-4 / 2.7e-4 without
        // the template, 1.4e-4 / 1.0e-4 with it; the bound leaves about 2x.
        assert!(level.metro.forward.mean / d < 6e-4, "{name}: {:?}", level.metro.forward);
        assert!(level.metro.backward.mean / d < 6e-4, "{name}: {:?}", level.metro.backward);
        assert!(r.levels[0].metro.forward.mean > level.metro.forward.mean, "{name}: levels improve");
        assert!(r.stage("param").unwrap().number("mapped_fraction").unwrap() > 0.99, "{name}");
        assert!(r.sizes.layered_glb > 0 && r.sizes.scan_binary_ply > r.sizes.layered_glb, "{name}");
        assert!(r.stage("animation").unwrap().number("frames").unwrap() >= 10.0, "{name}");
    }
    assert_eq!(report.template.path, "template");
    // The fitted template (2,500 faces) beats the 400-face simplification at level 0.
    let level0 = |r: &PipelineReport| r.levels[0].metro.forward.mean / r.levels[0].metro.diagonal;
    assert!(level0(&report.template) < level0(&report.no_template));
    let pose = report.template.stage("control").unwrap();
    assert!(pose.figures["fit_converged"] == true, "{:?}", pose.figures);
    assert!(
        pose.number("pose_distance_after_relative").unwrap()
            < pose.number("pose_distance_before_relative").unwrap()
    );
    assert!(out.join("scan.ply").is_file() && out.join("generic.glb").is_file());
    // The multiple-view run: the rig as written reads back, the hull matches every silhouette,
    // no displacement layer.
    let (cameras, silhouettes) = load_views(&out.join("rig/rig.json"), 0.5).unwrap();
    assert_eq!((cameras.len(), silhouettes[0].width), (8, 512));
    let v = &report.views;
    assert_eq!(v.path, "views");
    let names: Vec<&str> = v.stages.iter().map(|s| s.name).collect();
    assert_eq!(names, VIEWS_STAGES);
    assert!(v.stage("hull").unwrap().number("min_reprojection_iou").unwrap() >= 0.99);
    assert!(v.displacement_skipped.is_some() && v.levels.is_empty());
    for f in views_output_files() {
        assert!(out.join("views").join(&f).is_file(), "views/{} missing", f.display());
    }
    assert!(!out.join("views/displacement.png").exists());
    let fit = v.stage("control").unwrap();
    assert!(fit.figures["fit_converged"] == true, "{:?}", fit.figures);
    assert!(
        fit.figures["metro_to_data"]["forward_mean_relative"].as_f64().unwrap() < 1e-3,
        "{:?}",
        fit.figures
    );
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn a_clip_carried_through_the_pose_moves_joints_as_the_similarity_of_the_original() {
    use crate::skin::{Joint, Rigid, Skeleton};
    use glam::{DQuat, DVec3};
    let Some(model) = crate::skin::tests::cesium_man() else { return };
    let (original, clip) = (&model.skeleton, &model.clips[0]);
    let s = crate::fit::Similarity {
        scale: 1.2,
        rotation: DQuat::from_rotation_y(1.3),
        translation: DVec3::new(0.3, -0.2, 0.5),
    };
    // A posed, aligned copy: any rest rotations, offsets scaled, roots placed by the similarity.
    let joints = original
        .joints()
        .iter()
        .enumerate()
        .map(|(j, joint)| {
            let turn = DQuat::from_rotation_x(0.1 * j as f64) * joint.bind.rotation;
            let bind = match joint.parent {
                Some(_) => Rigid::new(turn, s.scale * joint.bind.translation),
                None => Rigid::new(s.rotation * turn, s.apply(joint.bind.translation)),
            };
            Joint { bind, ..joint.clone() }
        })
        .collect();
    let posed = Skeleton::new(joints).unwrap();
    let carried = stages::carry_clip(original, clip, &s, &posed, &posed).unwrap();
    assert_eq!(carried.frames.len(), clip.frames.len());
    for f in [0, clip.frames.len() / 2, clip.frames.len() - 1] {
        let want = original.world(&clip.frames[f]).unwrap();
        let got = posed.world(&carried.frames[f]).unwrap();
        for (w, g) in want.iter().zip(&got) {
            assert!((s.apply(w.translation) - g.translation).length() < 1e-9, "frame {f}");
            assert!((s.rotation * w.rotation).dot(g.rotation).abs() > 1.0 - 1e-12, "frame {f}");
        }
    }
}

#[test]
fn the_fold_guard_goes_to_the_simplifier() {
    let scan = crate::param::tests::bumpy(4);
    let out = tmp("guard");
    assert_eq!(PipelineOptions::default().fold_guard, Some(1.0), "on by default");
    let o = PipelineOptions { fold_guard: Some(1.0), ..small_options() };
    let report = run(&inputs(&scan), &o, &out, None).unwrap();
    let control = report.stage("control").unwrap();
    assert_eq!(control.number("fold_guard"), Some(1.0));
    assert!(control.number("collapses_rejected_fold").is_some());
    assert!(control.number("triangles").unwrap() <= 80.0);
    assert_eq!(report.stage("param").unwrap().number("fold_exactly_once_fraction"), Some(1.0));
    assert_eq!(report.options["fold_guard"], 1.0);
    std::fs::remove_dir_all(&out).unwrap();
    // A bad factor is refused with the other options, before any work, and writes nothing.
    let bad = PipelineOptions { fold_guard: Some(-1.0), ..small_options() };
    assert_fails_cleanly(
        run(&inputs(&scan), &bad, &out, None),
        "options",
        "fold_guard is -1: must be finite and > 0",
        &out,
    );
}

#[test]
fn the_template_path_keeps_the_templates_rig_and_measures_tearing() {
    let Some(dir) = crate::mesh::io::test_data_dir() else { return };
    let (scan, _) = crate::mesh::io::load(&dir.join("smpl_human_man.obj")).unwrap();
    let template = load_template(&dir.join("CesiumMan.glb")).unwrap();
    let out = tmp("template-rig");
    let i = Inputs { template: Some(&template), ..inputs(&scan) };
    let report = run(&i, &small_options(), &out, None).unwrap();
    assert_eq!(report.stage("skin").unwrap().figures["weights"], "the template's");

    // model.glb's control mesh carries the template's own weights, vertex for vertex: its
    // triangles are the control's in order (split at atlas seams), and the control's vertices
    // are the welded template's.
    let (welded, weld) = template.mesh.weld(0.0).unwrap();
    let weights = template.weights.select(&weld.first_members());
    let bytes = std::fs::read(out.join("model.glb")).unwrap();
    let back = crate::skin::read_gltf_model(&bytes, "model.glb", None).unwrap();
    assert_eq!(back.skeleton.len(), template.skeleton.len());
    for (t, (tri, split)) in welded.triangles().iter().zip(back.mesh.triangles()).enumerate() {
        for (k, (&v, &s)) in tri.iter().zip(split).enumerate() {
            let (want, got) = (&weights.influences()[v as usize], &back.weights.influences()[s as usize]);
            for (j, w) in want.iter() {
                let g = got.iter().find(|(gj, _)| *gj == j).map_or(0.0, |(_, gw)| gw);
                assert!((g - w).abs() < 1e-6, "triangle {t} corner {k}: joint {j} weight {g} != {w}");
            }
        }
    }

    // Tearing is measured in both the library's frames and the viewer's skinning of model.glb,
    // which must agree on the control mesh (the same linear blend of the same rig).
    let a = report.stage("animation").unwrap();
    let n = |k: &str| a.number(k).unwrap_or_else(|| panic!("animation.{k} missing: {:?}", a.figures));
    assert!((n("glb_control_stretch_max") / n("control_stretch_max") - 1.0).abs() < 1e-3, "{:?}", a.figures);
    assert!(n("detail_stretch_max") >= 1.0 && n("glb_detail_stretch_max") >= 1.0);
    assert_eq!(n("stretch_frames"), template.clips[0].frames.len() as f64);
    eprintln!("animation: {:?}", a.figures);
    // The control against the template in its own walk, at the 99.9th percentile: issue 17 asks
    // for 1.25x. The symmetric fit gives 1.48 (robust point matching gave 1.06, but folded the
    // chest; re-bound at the posed rest it was 2.3x): a regression guard, not the goal.
    assert!(n("control_to_template_stretch_p999") <= 1.6, "{:?}", a.figures);
    // The detail stretches little more than the control in the library's frames (issue 17's
    // goal of 1.5x; here, level 1 over a 128 map, measured 1.17; a default run 1.43, where
    // robust point matching gave 1.89).
    assert!(n("detail_to_control_stretch") <= 1.6, "{:?}", a.figures);
    let param = report.stage("param").unwrap();
    eprintln!("param: {:?}", param.figures);
    // The fit keeps the template's layout: exactly once on 0.958 of the control (robust point
    // matching: 0.81), and fewer violations beyond the scan's own (451 against 555).
    assert!(param.number("fold_exactly_once_fraction").unwrap() >= 0.94, "{:?}", param.figures);
    assert!(param.number("violations_beyond_scan").unwrap() <= 500.0, "{:?}", param.figures);
    assert!(param.number("violations_beyond_scan").unwrap() <= param.number("violations").unwrap());
    assert_eq!(
        param.number("non_injective_control_triangles").unwrap() > 0.0,
        param.figures["non_injective_control_triangle_list"].as_array().is_some_and(|l| !l.is_empty())
    );
    std::fs::remove_dir_all(&out).unwrap();
}

/// The demo character's silhouettes in the 8-camera ring (512 x 512), and its generic model as
/// the template.
fn character_views()
-> (crate::demo::DemoCharacter, Vec<crate::hull::Camera>, Vec<crate::hull::Silhouette>, Template) {
    use crate::hull::testdata::{render_silhouettes, rig_around, ring};
    let c = crate::demo::character(&crate::demo::DemoOptions { scan_triangles: 40_000 }).unwrap();
    let cameras = rig_around(&c.scan, &ring(8), 512, 512);
    let silhouettes = render_silhouettes(&c.scan, &cameras, 512, 512).unwrap();
    let template = Template {
        name: "the demo's generic model".into(),
        mesh: c.generic.clone(),
        skeleton: c.skeleton.clone(),
        weights: c.weights.clone(),
        clips: vec![c.walk.clone()],
    };
    (c, cameras, silhouettes, template)
}

#[test]
fn the_views_path_fits_the_template_to_the_hull_without_a_displacement_layer() {
    use crate::metro::{MetroOptions, metro};
    let (c, cameras, silhouettes, template) = character_views();
    let hull_options = crate::hull::HullOptions::default();
    let views = Views {
        cameras: &cameras,
        silhouettes: &silhouettes,
        name: "ring of 8",
        hull: &hull_options,
        displacement: false,
    };
    let out = tmp("views");
    let report = run_views(&views, &template, None, &small_options(), &out, None).unwrap();
    assert_eq!(report.path, "views");
    let names: Vec<&str> = report.stages.iter().map(|s| s.name).collect();
    assert_eq!(names, VIEWS_STAGES);
    for f in views_output_files() {
        assert!(out.join(&f).is_file(), "{} missing", f.display());
    }
    for f in ["param.lmp", "displacement.png", "displacement.exr", "level0.obj", "pictures/displacement.png"]
    {
        assert!(!out.join(f).exists(), "{f} written without a displacement layer");
    }
    assert!(report.levels.is_empty() && report.displacement_skipped.is_some());

    // The hull stage: HullReport's figures, and hull.ply as they say.
    let h = report.stage("hull").unwrap();
    let (hull, _) = crate::mesh::io::load(&out.join("hull.ply")).unwrap();
    assert_eq!(h.number("triangles"), Some(hull.triangle_count() as f64));
    assert_eq!(h.number("vertices"), Some(hull.vertex_count() as f64));
    assert_eq!(h.number("resolution"), Some(256.0));
    assert!(h.number("voxels_occupied").unwrap() > 1e5, "{:?}", h.figures["voxels_occupied"]);
    let per_view = h.figures["views"].as_array().unwrap();
    assert_eq!(per_view.len(), 8);
    for (i, v) in per_view.iter().enumerate() {
        assert!(v["reprojection_iou"].as_f64().unwrap() >= 0.99, "view {i}: {v}");
        let pixels = v["silhouette_pixels"].as_u64().unwrap();
        assert_eq!(pixels, silhouettes[i].foreground_pixels(), "view {i}");
    }

    // The template was fitted by closest point; its distance to the hull is in the report.
    let control = report.stage("control").unwrap();
    assert_eq!(control.figures["fit_matching"], "closest point");
    let to_hull = &control.figures["metro_to_data"];
    let (control_mesh, _) = crate::mesh::io::load(&out.join("control.obj")).unwrap();
    let o = MetroOptions { face_samples: Some(100_000), ..Default::default() };
    let independent = metro(&control_mesh, &hull, &o, None).unwrap();
    let d = hull.bbox_diagonal();
    let reported = to_hull["forward_mean_relative"].as_f64().unwrap();
    assert!((reported / (independent.forward.mean / d) - 1.0).abs() < 0.1, "{reported} {independent:?}");

    // Against the true surface (which the pipeline never sees).
    let body = c.scan.bbox_diagonal();
    let fitted = metro(&control_mesh, &c.scan, &o, None).unwrap();
    let of_hull = metro(&hull, &c.scan, &o, None).unwrap();
    let rel = |m: &crate::metro::DistanceStats| m.mean / body;
    eprintln!(
        "views: control -> true mean {:.3e} / back {:.3e}; hull -> true mean {:.3e} / back {:.3e}; control -> hull {reported:.3e}; Hausdorff control {:.3e} hull {:.3e}",
        rel(&fitted.forward),
        rel(&fitted.backward),
        rel(&of_hull.forward),
        rel(&of_hull.backward),
        fitted.hausdorff / body,
        of_hull.hausdorff / body
    );
    // Measured (of the true diagonal): the control 1.99e-3 from the true surface, the hull
    // 2.45e-3 (its extra volume between the limbs); Hausdorff 1.86e-2 against 2.76e-2. The
    // paper's claim is the bound: the fitted model is closer to the true surface than the hull
    // it was fitted to, both on average and at worst; and at most 1.5x the measured mean.
    assert!(rel(&fitted.forward) < rel(&of_hull.forward), "{fitted:?} {of_hull:?}");
    assert!(fitted.hausdorff < of_hull.hausdorff, "{fitted:?} {of_hull:?}");
    assert!(rel(&fitted.forward) < 3e-3 && rel(&fitted.backward) < 2.2e-3, "{fitted:?}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(json["displacement_layer"]["built"], false);
    assert!(json["displacement_layer"]["skipped_because"].as_str().unwrap().contains("section 4"));
    assert!(
        std::fs::read_to_string(out.join("report.md")).unwrap().contains("Not built (no map, no levels)")
    );
    std::fs::remove_dir_all(&out).unwrap();

    // --displacement: the scan path's layer over the hull.
    let views = Views { displacement: true, ..views };
    let out = tmp("views-layer");
    let report = run_views(&views, &template, None, &small_options(), &out, None).unwrap();
    for f in ["param.lmp", "displacement.png", "displacement.exr", "level0.obj", "level1.obj"] {
        assert!(out.join(f).is_file(), "{f} missing with the displacement layer");
    }
    let names: Vec<&str> = report.stages.iter().map(|s| s.name).collect();
    assert_eq!(
        names,
        [
            "hull",
            "load",
            "control",
            "param",
            "displacement",
            "levels",
            "skin",
            "animation",
            "pictures",
            "report"
        ]
    );
    assert_eq!(report.levels.len(), 2);
    assert!(report.displacement_skipped.is_none());
    std::fs::remove_dir_all(&out).unwrap();
}
