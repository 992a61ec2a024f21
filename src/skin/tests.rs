use glam::{DMat4, DQuat, DVec3, Vec3};
use std::f64::consts::{FRAC_PI_2, PI};

use super::*;
use crate::mesh::Mesh;
use crate::mesh::io::test_data_dir;

pub(crate) fn joint(name: &str, parent: Option<usize>, rotation: DQuat, translation: DVec3) -> Joint {
    Joint { name: name.into(), parent, bind: Rigid::new(rotation, translation) }
}

pub(crate) fn cesium_man() -> Option<GltfModel> {
    let dir = test_data_dir()?;
    let path = dir.join("CesiumMan.glb");
    let bytes = std::fs::read(&path).unwrap();
    Some(read_gltf_model(&bytes, "CesiumMan.glb", None).unwrap())
}

fn close(a: DVec3, b: DVec3, tol: f64) -> bool {
    (a - b).length() <= tol
}

#[test]
fn forward_kinematics_matches_hand_computed_chain() {
    // Root at (1,0,0) turned 90° about z; child 1 unit along the root's x, turned 90° more;
    // grandchild 1 unit along the child's x. Root x axis = +y, child's = -x, so the child sits at
    // (1,0,0) + (0,1,0) = (1,1,0) and the grandchild at (1,1,0) + (-1,0,0) = (0,1,0).
    let rz = DQuat::from_rotation_z(FRAC_PI_2);
    let skeleton = Skeleton::new(vec![
        joint("root", None, rz, DVec3::X),
        joint("child", Some(0), rz, DVec3::X),
        joint("tip", Some(1), DQuat::IDENTITY, DVec3::X),
    ])
    .unwrap();
    let world = skeleton.world(&skeleton.bind_pose()).unwrap();
    assert!(close(world[0].translation, DVec3::new(1.0, 0.0, 0.0), 1e-12));
    assert!(close(world[1].translation, DVec3::new(1.0, 1.0, 0.0), 1e-12));
    assert!(close(world[2].translation, DVec3::new(0.0, 1.0, 0.0), 1e-12));
    // Pose: straighten the child (identity local rotation) and move the root up by 2. The root
    // still turns x to +y: child at (1,3,0), tip at (1,3,0) + (0,1,0) = (1,4,0).
    let mut pose = skeleton.bind_pose();
    pose.rotations[1] = DQuat::IDENTITY;
    pose.translations[0] = DVec3::new(1.0, 2.0, 0.0);
    let world = skeleton.world(&pose).unwrap();
    assert!(close(world[1].translation, DVec3::new(1.0, 3.0, 0.0), 1e-12));
    assert!(close(world[2].translation, DVec3::new(1.0, 4.0, 0.0), 1e-12));
    // The skinning transform of the tip maps its bind position to its posed one.
    let skinning = skeleton.skinning_transforms(&pose).unwrap();
    assert!(close(skinning[2].apply(DVec3::new(0.0, 1.0, 0.0)), DVec3::new(1.0, 4.0, 0.0), 1e-12));
    // Joints given children first work the same (order is computed).
    let reordered = Skeleton::new(vec![
        joint("tip", Some(2), DQuat::IDENTITY, DVec3::X),
        joint("child", Some(2), rz, DVec3::X),
        joint("root", None, rz, DVec3::X),
    ])
    .unwrap();
    assert_eq!(reordered.order()[0], 2);
}

#[test]
fn skeleton_errors_are_specific() {
    let id = DQuat::IDENTITY;
    let err = |joints: Vec<Joint>| Skeleton::new(joints).unwrap_err().to_string();
    assert!(err(vec![]).contains("at least one joint"));
    assert!(err(vec![joint("a", Some(3), id, DVec3::ZERO)]).contains("has parent 3"));
    assert!(err(vec![joint("a", Some(0), id, DVec3::ZERO)]).contains("its own parent"));
    assert!(
        err(vec![
            joint("r", None, id, DVec3::ZERO),
            joint("a", Some(2), id, DVec3::ZERO),
            joint("b", Some(1), id, DVec3::ZERO)
        ])
        .contains("cycle")
    );
    assert!(
        err(vec![joint("a", None, id, DVec3::ZERO), joint("a", Some(0), id, DVec3::ZERO)])
            .contains("both named 'a'")
    );
    assert!(err(vec![joint("a", None, id, DVec3::NAN)]).contains("non-finite"));
    let s = Skeleton::new(vec![joint("a", None, id, DVec3::ZERO)]).unwrap();
    let bad = Pose { rotations: vec![DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0)], translations: vec![DVec3::ZERO] };
    assert!(s.world(&bad).unwrap_err().to_string().contains("not a finite non-zero quaternion"));
    let short = Pose { rotations: vec![], translations: vec![] };
    assert!(s.world(&short).unwrap_err().to_string().contains("0 rotations"));
}

#[test]
fn weights_are_repaired_and_counted() {
    let lists = vec![
        vec![(0usize, 0.2), (1, 0.2)],                            // sum 0.4: renormalised
        vec![(0, 0.1), (1, 0.2), (2, 0.3), (3, 0.25), (4, 0.15)], // five: truncated
        vec![(2, 0.5), (2, 0.5), (1, 0.0)],                       // duplicate merged, zero dropped
    ];
    let (w, r) = SkinWeights::from_lists(&lists, 5).unwrap();
    assert_eq!((r.renormalized, r.truncated, r.merged_duplicates, r.zero_influences), (2, 1, 1, 1));
    assert!((r.min_sum - 0.4).abs() < 1e-12 && (r.max_sum - 1.0).abs() < 1e-12);
    for inf in w.influences() {
        let sum: f64 = inf.weights.iter().sum();
        assert!((sum - 1.0).abs() < 1e-12);
        assert!(inf.weights.windows(2).all(|p| p[0] >= p[1]));
    }
    assert_eq!(w.influences()[1].joints, [2, 3, 1, 4]);
    assert_eq!(w.influences()[2].joints[0], 2);
    assert_eq!(w.influences()[2].weights[0], 1.0);
    let e = |l: Vec<Vec<(usize, f64)>>| SkinWeights::from_lists(&l, 3).unwrap_err().to_string();
    assert!(e(vec![vec![(5, 1.0)]]).contains("joint 5 is out of range"));
    assert!(e(vec![vec![(0, -0.5)]]).contains("negative or not finite"));
    assert!(e(vec![vec![(0, 0.0)]]).contains("no positive skin weight"));
    // A barycentric blend keeps four, renormalised.
    let b = w.blend(&[(0, 0.5), (1, 0.25), (2, 0.25)]);
    assert!((b.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    assert_eq!(b.iter().count(), 4);
}

/// The blend of the weight `lists` by `terms`, written out over every joint: the barycentric
/// sums, less the fifth largest and the share of the gap from it to the fourth (the gap at
/// most the fifth), the four above that kept and renormalised.
fn blend_by_definition(lists: &[Vec<(usize, f64)>], terms: &[(usize, f64)], joints: usize) -> Vec<f64> {
    let mut sum = vec![0.0; joints];
    for &(v, t) in terms {
        let total: f64 = lists[v].iter().map(|x| x.1).sum();
        for &(j, w) in &lists[v] {
            sum[j] += t * w / total;
        }
    }
    let mut sorted = sum.clone();
    sorted.sort_by(|a, b| b.total_cmp(a));
    let (fourth, fifth) = (sorted[3], sorted[4]);
    let less = fifth + crate::skin::weights::BLEND_CUT_GAP_SHARE * (fourth - fifth).min(fifth);
    let cut: Vec<f64> = sum.iter().map(|&w| (w - less).max(0.0)).collect();
    let total: f64 = cut.iter().sum();
    cut.iter().map(|w| w / total).collect()
}

#[test]
fn a_blend_cuts_to_four_joints_continuously() {
    // Two corners sharing joints 0-2, one with joint 3 and one with joint 4 as its fourth, and
    // a third corner on joints 5 and 6: across the triangle joints 3, 4, 5 and 6 trade places.
    let lists = vec![
        vec![(0, 0.5), (1, 0.3), (2, 0.15), (3, 0.05)],
        vec![(0, 0.45), (1, 0.25), (2, 0.1), (4, 0.2)],
        vec![(5, 0.6), (6, 0.4)],
    ];
    let (w, _) = SkinWeights::from_lists(&lists, 7).unwrap();
    let at = |a: f64, b: f64| {
        let terms = [(0u32, a), (1, b), (2, 1.0 - a - b)];
        let inf = w.blend(&terms);
        let mut dense = vec![0.0; 7];
        inf.iter().for_each(|(j, x)| dense[j] = x);
        (inf, dense)
    };
    // Against the definition, over a lattice of the triangle.
    let n = 60;
    for i in 0..=n {
        for k in 0..=n - i {
            let (a, b) = (i as f64 / n as f64, k as f64 / n as f64);
            let (inf, dense) = at(a, b);
            assert!(inf.iter().count() <= 4);
            let expected = blend_by_definition(&lists, &[(0, a), (1, b), (2, 1.0 - a - b)], 7);
            for (j, (x, e)) in dense.iter().zip(&expected).enumerate() {
                assert!((x - e).abs() < 1e-12, "at ({a}, {b}) joint {j}: {x} against {e}");
            }
        }
    }
    // Continuous: along the edge from corner 0 to corner 1 and on into the triangle, no weight
    // moves by more than a bounded multiple of the step. Keeping the four largest as they are
    // jumps by the dropped joint's weight where joints 3 and 4 trade places.
    let steps = 2000;
    let path = |s: f64| if s <= 0.5 { (1.0 - 2.0 * s, 2.0 * s) } else { (0.0, 2.0 - 2.0 * s) };
    let mut largest_step = 0.0f64;
    let mut previous = at(1.0, 0.0).1;
    for s in 1..=steps {
        let (a, b) = path(s as f64 / steps as f64);
        let dense = at(a, b).1;
        let change = dense.iter().zip(&previous).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        largest_step = largest_step.max(change);
        previous = dense;
    }
    assert!(largest_step < 10.0 / steps as f64, "a blended weight jumps by {largest_step}");
}

/// A closed cylinder along x from 0 to 2 (radius 0.25), rings every 0.05, with two joints (at
/// x = 0 and x = 1) blended linearly over 0.5 <= x <= 1.5.
fn twist_cylinder() -> (Mesh, Skeleton, SkinWeights) {
    let (around, rings) = (32usize, 41usize);
    let mut positions = Vec::new();
    for r in 0..rings {
        let x = 2.0 * r as f64 / (rings - 1) as f64;
        for a in 0..around {
            let t = 2.0 * PI * a as f64 / around as f64;
            positions.push(Vec3::new(x as f32, (0.25 * t.cos()) as f32, (0.25 * t.sin()) as f32));
        }
    }
    let caps = [positions.len() as u32, positions.len() as u32 + 1];
    positions.push(Vec3::new(0.0, 0.0, 0.0));
    positions.push(Vec3::new(2.0, 0.0, 0.0));
    let mut triangles = Vec::new();
    let at = |r: usize, a: usize| (r * around + a % around) as u32;
    for r in 0..rings - 1 {
        for a in 0..around {
            triangles.push([at(r, a), at(r + 1, a + 1), at(r + 1, a)]);
            triangles.push([at(r, a), at(r, a + 1), at(r + 1, a + 1)]);
        }
    }
    for a in 0..around {
        triangles.push([caps[0], at(0, a + 1), at(0, a)]);
        triangles.push([caps[1], at(rings - 1, a), at(rings - 1, a + 1)]);
    }
    let mesh = Mesh::new(positions, triangles).unwrap();
    let skeleton = Skeleton::new(vec![
        joint("a", None, DQuat::IDENTITY, DVec3::ZERO),
        joint("b", Some(0), DQuat::IDENTITY, DVec3::X),
    ])
    .unwrap();
    let lists: Vec<Vec<(usize, f64)>> = mesh
        .positions()
        .iter()
        .map(|p| {
            let s = ((p.x as f64 - 0.5) / 1.0).clamp(0.0, 1.0);
            vec![(0, 1.0 - s), (1, s)]
        })
        .collect();
    let (weights, _) = SkinWeights::from_lists(&lists, 2).unwrap();
    (mesh, skeleton, weights)
}

fn volume(triangles: &[[u32; 3]], p: &[DVec3]) -> f64 {
    triangles.iter().map(|t| p[t[0] as usize].dot(p[t[1] as usize].cross(p[t[2] as usize])) / 6.0).sum()
}

#[test]
fn dual_quaternions_keep_the_volume_of_a_twist_that_linear_blending_collapses() {
    let (mesh, skeleton, weights) = twist_cylinder();
    let rest: Vec<DVec3> = mesh.positions().iter().map(|p| p.as_dvec3()).collect();
    let v0 = volume(mesh.triangles(), &rest);
    let mut pose = skeleton.bind_pose();
    pose.rotations[1] = DQuat::from_rotation_x(0.9 * PI);
    let lbs = skin_positions(&skeleton, &weights, mesh.positions(), &pose, Skinning::LinearBlend).unwrap();
    let dqs = skin_positions(&skeleton, &weights, mesh.positions(), &pose, Skinning::DualQuaternion).unwrap();
    let (vl, vd) = (volume(mesh.triangles(), &lbs), volume(mesh.triangles(), &dqs));
    eprintln!(
        "twist 162°: rest volume {v0:.5}, LBS {vl:.5} ({:.1}%), DQS {vd:.5} ({:.1}%)",
        100.0 * vl / v0,
        100.0 * vd / v0
    );
    assert!(vl < 0.75 * v0, "linear blending should lose volume: {vl} of {v0}");
    assert!((vd / v0 - 1.0).abs() < 0.02, "dual quaternions should keep it: {vd} of {v0}");
    // Both keep rigid parts rigid: the far end turns exactly with joint b.
    let tip = mesh.vertex_count() - 1;
    assert!(close(lbs[tip], dqs[tip], 1e-9));
    assert!(close(dqs[tip], DVec3::new(2.0, 0.0, 0.0), 1e-9));
    // DQS moves every vertex rigidly: distances to the axis are kept.
    let radius_change =
        rest.iter().zip(&dqs).map(|(p, q)| (p.y.hypot(p.z) - q.y.hypot(q.z)).abs()).fold(0.0, f64::max);
    eprintln!("DQS twist: largest change of a distance to the axis {radius_change:.2e}");
    assert!(radius_change < 1e-9, "a radius changed by {radius_change}");
}

#[test]
fn the_bind_pose_gives_the_rest_mesh_exactly() {
    let (mesh, skeleton, weights) = twist_cylinder();
    for method in [Skinning::LinearBlend, Skinning::DualQuaternion] {
        let out =
            skin_positions(&skeleton, &weights, mesh.positions(), &skeleton.bind_pose(), method).unwrap();
        assert!(out.iter().zip(mesh.positions()).all(|(a, b)| *a == b.as_dvec3()));
    }
    let Some(model) = cesium_man() else { return };
    for method in [Skinning::LinearBlend, Skinning::DualQuaternion] {
        let pose = model.skeleton.bind_pose();
        let out =
            skin_positions(&model.skeleton, &model.weights, model.mesh.positions(), &pose, method).unwrap();
        assert!(out.iter().zip(model.mesh.positions()).all(|(a, b)| *a == b.as_dvec3()), "{method:?}");
    }
}

#[test]
fn cesium_man_skin_and_walk_cycle() {
    let Some(model) = cesium_man() else { return };
    assert_eq!(model.skeleton.len(), 19);
    assert_eq!(model.weights.len(), 3273);
    assert_eq!(model.skeleton.roots().collect::<Vec<_>>(), vec![0]);
    // The file's weight sums run from 0.18 to 1 (the validator reports the same 210 vertices):
    // renormalised and said so.
    assert_eq!(model.repairs.renormalized, 210, "{:?}", model.repairs);
    assert!((model.repairs.min_sum - 0.1847).abs() < 1e-3, "{:?}", model.repairs);
    assert!(model.notes.iter().any(|n| n.contains("renormalised")), "{:?}", model.notes);
    assert!(model.notes.iter().any(|n| n.contains("not a scene root")), "{:?}", model.notes);
    for inf in model.weights.influences() {
        assert!((inf.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(inf.weights.iter().all(|&w| w >= 0.0));
    }
    assert_eq!(model.clips.len(), 1);
    let clip = &model.clips[0];
    assert_eq!(clip.frames.len(), 49);
    assert!((clip.frame_time - 2.0 / 48.0).abs() < 1e-6 && (clip.duration() - 2.0).abs() < 1e-6);
    clip.check(&model.skeleton).unwrap();

    // Our skinning against the spec's formula, sum w_j W_j IBM_j v_mesh, with v_mesh = N^-1 v
    // and N the mesh node's world (the root node's matrix), computed with matrices.
    let bytes = std::fs::read(test_data_dir().unwrap().join("CesiumMan.glb")).unwrap();
    let doc = crate::mesh::io::gltf::Document::parse(&bytes, "CesiumMan.glb", None).unwrap();
    let ibm = crate::mesh::io::gltf::read_accessor_f32(&doc, 82).unwrap();
    let ibm: Vec<DMat4> =
        (0..19).map(|j| DMat4::from_cols_array(&std::array::from_fn(|k| ibm[16 * j + k] as f64))).collect();
    let n = DMat4::from_cols_array(&[
        1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
    ]);
    let mut worst = 0.0f64;
    for f in [0, 12, 30] {
        let pose = &clip.frames[f];
        let ours = skin_positions(
            &model.skeleton,
            &model.weights,
            model.mesh.positions(),
            pose,
            Skinning::LinearBlend,
        )
        .unwrap();
        let world = model.skeleton.world(pose).unwrap();
        for (v, p) in model.mesh.positions().iter().enumerate() {
            let vm = n.inverse().transform_point3(p.as_dvec3());
            let spec: DVec3 = model.weights.influences()[v]
                .iter()
                .map(|(j, w)| (world[j].to_mat4() * ibm[j]).transform_point3(vm) * w)
                .sum();
            worst = worst.max((spec - ours[v]).length());
        }
        // Feet on the ground, head up: the walk is upright.
        let (lo, hi) =
            ours.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.y), b.max(p.y)));
        assert!(lo > -0.05 && lo < 0.12 && hi > 1.35 && hi < 1.6, "frame {f}: y from {lo} to {hi}");
    }
    eprintln!("CesiumMan walk: our LBS vs the spec formula, worst {worst:.2e} m");
    assert!(worst < 1e-5, "skinning differs from the spec formula by {worst}");
}

/// A copy of `s` with joints renamed, bones scaled by `scale` and the given joints' bind
/// rotations turned by `turn` (local), as another rig of the same character would be.
fn other_rig(s: &Skeleton, scale: f64, turned: &[usize], turn: DQuat) -> Skeleton {
    Skeleton::new(
        s.joints()
            .iter()
            .enumerate()
            .map(|(j, jt)| Joint {
                name: format!("rig_{j}"),
                parent: jt.parent,
                bind: Rigid::new(
                    if turned.contains(&j) { jt.bind.rotation * turn } else { jt.bind.rotation },
                    jt.bind.translation * scale,
                ),
            })
            .collect(),
    )
    .unwrap()
}

/// CesiumMan's walk with the non-root joints at their bind translations (the file keys them
/// too, up to 4 mm off), so that only rotations and the root move.
fn rotations_only(model: &GltfModel) -> Clip {
    let mut clip = model.clips[0].clone();
    for pose in &mut clip.frames {
        for (j, joint) in model.skeleton.joints().iter().enumerate() {
            if joint.parent.is_some() {
                pose.translations[j] = joint.bind.translation;
            }
        }
    }
    clip
}

#[test]
fn retargeting_onto_itself_reproduces_the_clip() {
    let Some(model) = cesium_man() else { return };
    let clip = &rotations_only(&model);
    let relative = RetargetOptions { root_motion: RootMotion::Relative, ..Default::default() };
    let (out, report) = retarget(&model.skeleton, clip, &model.skeleton, &relative).unwrap();
    assert_eq!(report.method, "structure");
    assert_eq!(report.pairs.len(), 19, "{report:?}");
    assert!(report.pairs.iter().all(|(s, t)| s == t), "{report:?}");
    assert!(report.frame_rotation_degrees < 1e-6 && (report.scale - 1.0).abs() < 1e-12, "{report:?}");
    let mut moved = 0.0f64;
    for (a, b) in clip.frames.iter().zip(&out.frames) {
        let (wa, wb) = (model.skeleton.world(a).unwrap(), model.skeleton.world(b).unwrap());
        for (x, y) in wa.iter().zip(&wb) {
            assert!(x.rotation.dot(y.rotation).abs() > 1.0 - 1e-12);
            moved = moved.max((x.translation - y.translation).length());
        }
    }
    assert!(moved < 1e-9, "joint positions differ by {moved}");
    // Grounded, the clip only shifts by one constant along the up axis: its lowest joint over
    // the walk goes to the rest pose's lowest.
    let (grounded, _) =
        retarget(&model.skeleton, clip, &model.skeleton, &RetargetOptions::default()).unwrap();
    let shifts: Vec<DVec3> =
        grounded.frames.iter().zip(&out.frames).map(|(a, b)| a.translations[0] - b.translations[0]).collect();
    assert!(shifts.iter().all(|d| (*d - shifts[0]).length() < 1e-9));
    assert!(shifts[0].length() < 0.03, "grounding moved the walk by {}", shifts[0]);
}

#[test]
fn retargeting_handles_other_rest_poses_and_proportions() {
    let Some(model) = cesium_man() else { return };
    let src = &model.skeleton;
    let clip = &rotations_only(&model);
    // The chest's children (the neck and both upper arms) turned by 70 degrees in the target's
    // rest pose, every bone twice as long, new names.
    let upper_arms: Vec<usize> = (0..src.len())
        .filter(|&j| {
            src.children(j).count() == 1
                && src.joints()[j].parent.is_some_and(|p| src.children(p).count() == 3)
                && src.joints()[j].parent != Some(0)
        })
        .collect();
    let target = other_rig(src, 2.0, &upper_arms, DQuat::from_rotation_x(70f64.to_radians()));
    let relative = RetargetOptions { root_motion: RootMotion::Relative, ..Default::default() };
    let (out, report) = retarget(src, clip, &target, &relative).unwrap();
    assert_eq!(report.pairs.len(), 19, "{report:?}");
    assert!((report.scale - 2.0).abs() < 1e-9, "{report:?}");
    // Every bone of the target points where the source's does, at every frame.
    let bones: Vec<(usize, usize)> =
        (0..src.len()).filter_map(|j| src.joints()[j].parent.map(|p| (p, j))).collect();
    let mut worst = 0.0f64;
    for (a, b) in clip.frames.iter().zip(&out.frames) {
        let (ws, wt) = (src.world(a).unwrap(), target.world(b).unwrap());
        for &(p, c) in &bones {
            let ds = (ws[c].translation - ws[p].translation).normalize();
            let dt = (wt[c].translation - wt[p].translation).normalize();
            worst = worst.max(ds.angle_between(dt));
        }
        let root_s = ws[0].translation - src.bind_world()[0].translation;
        let root_t = wt[0].translation - target.bind_world()[0].translation;
        assert!(close(root_t, root_s * 2.0, 1e-9));
    }
    eprintln!("other rest pose and proportions: worst bone direction {worst:.2e} rad");
    assert!(worst < 1e-6, "a bone direction differs by {worst} rad");
}

/// CesiumMan welded (the control mesh: 2,338 vertices), its weights following the weld.
pub(crate) fn cesium_control(model: &GltfModel) -> (Mesh, SkinWeights) {
    let (welded, report) = model.mesh.weld(0.0).unwrap();
    (welded, model.weights.select(&report.first_members()))
}

#[test]
fn the_layered_model_rebuilds_its_detail_on_the_posed_control_mesh() {
    let Some(model) = cesium_man() else { return };
    let (control, weights) = cesium_control(&model);
    let level = 2;
    let per_face = crate::displacement::samples_per_face(level);
    // A ripple of +-5 mm as the "captured detail", per face.
    let values: Vec<f32> =
        (0..control.triangle_count() * per_face).map(|i| 0.005 * ((i % 7) as f32 - 3.0) / 3.0).collect();
    let detail = Detail::from_faces(&control, &values, level).unwrap();
    let layered =
        LayeredModel::new(model.skeleton.clone(), control.clone(), weights.clone(), Skinning::DualQuaternion)
            .unwrap()
            .with_detail(detail.clone())
            .unwrap();
    // Bind pose: control exactly the rest, detail exactly the static rebuild.
    let rest = layered.frame(&model.skeleton.bind_pose()).unwrap();
    assert_eq!(rest.control, control.positions());
    let static_rebuild = crate::displacement::rebuild_faces(&control, &values, level).unwrap();
    assert_eq!(rest.detail.as_deref().unwrap(), static_rebuild.positions());
    // A walk frame: the same as rebuilding from the skinned control mesh, and the detail keeps
    // its offsets from the control surface.
    let pose = &model.clips[0].frames[20];
    let frame = layered.frame(pose).unwrap();
    let posed = layered.pose_control(pose).unwrap();
    let expected = crate::displacement::rebuild_faces(&posed, &values, level).unwrap();
    assert_eq!(frame.detail.as_deref().unwrap(), expected.positions());
    assert!(frame.control != rest.control);

    // The exact path: a parameterisation of those detail vertices over the control mesh,
    // rebuilt on the posed control equals Param::rebuild there.
    let (param, _) =
        crate::param::Param::build(&control, &static_rebuild, &Default::default(), None).unwrap();
    let exact = Detail::from_param(&param, static_rebuild.triangles().to_vec()).unwrap();
    let at_rest = exact.positions(&control).unwrap();
    let roundtrip = at_rest
        .iter()
        .zip(static_rebuild.positions())
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0f32, f32::max);
    assert!(roundtrip < 1e-5, "exact rebuild at rest is off by {roundtrip}");
    let moved = exact.positions(&posed).unwrap();
    let reference = param.rebuild(&posed).unwrap();
    assert!(moved.iter().zip(&reference).all(|(a, b)| *a == b.as_vec3()));

    // Detail weights: at most four, non-negative, summing to 1; a detail vertex on a control
    // vertex takes that vertex's weights.
    let dw = detail.weights(&weights).unwrap();
    assert_eq!(dw.len(), detail.vertex_count());
    for inf in dw.influences() {
        assert!(
            (inf.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12 && inf.weights.iter().all(|&w| w >= 0.0)
        );
    }
    for v in [0usize, 100, 2000] {
        let mut a: Vec<(usize, f64)> = dw.influences()[v].iter().collect();
        let mut b: Vec<(usize, f64)> = weights.influences()[v].iter().collect();
        a.sort_by_key(|x| x.0);
        b.sort_by_key(|x| x.0);
        assert_eq!(a.len(), b.len());
        assert!(a.iter().zip(&b).all(|(x, y)| x.0 == y.0 && (x.1 - y.1).abs() < 1e-12));
    }
    // Wrong topology is refused.
    let (other, _) = model.mesh.weld(0.0).unwrap();
    let shifted = Mesh::new(other.positions().to_vec(), other.triangles()[1..].to_vec()).unwrap();
    assert!(
        detail.positions(&shifted).unwrap_err().to_string().contains("not the one the detail was built over")
    );
}

#[test]
fn a_cmu_clip_is_retargeted_onto_cesium_man() {
    let Some(model) = cesium_man() else { return };
    let dir = test_data_dir().unwrap();
    let bytes = std::fs::read(dir.join("cmu_01_01.bvh")).unwrap();
    let (cmu, clip, _) = read_bvh(&bytes, "cmu_01_01.bvh").unwrap();
    let (out, report) = retarget(&cmu, &clip, &model.skeleton, &RetargetOptions::default()).unwrap();
    eprintln!("{report:?}");
    assert_eq!(report.method, "structure");
    assert_eq!(report.sides, ["names", "rest pose"]);
    assert_eq!(report.pairs.len(), 19, "every CesiumMan joint has a source");
    let target_of = |s: &str| {
        let t =
            &report.pairs.iter().find(|p| p.0 == s).unwrap_or_else(|| panic!("{s} unmapped: {report:?}")).1;
        model.skeleton.find(t).unwrap()
    };
    // CesiumMan faces +x with y up, so its left is -z.
    let z = |s: &str| model.skeleton.bind_world()[target_of(s)].translation.z;
    for (left, right) in [
        ("LeftUpLeg", "RightUpLeg"),
        ("LeftLeg", "RightLeg"),
        ("LeftArm", "RightArm"),
        ("LeftHand", "RightHand"),
    ] {
        assert!(z(left) < -0.03 && z(right) > 0.03, "{left}: z {}, {right}: z {}", z(left), z(right));
    }
    assert_eq!(model.skeleton.joints()[target_of("Hips")].parent, None);
    // Legs: CesiumMan's thigh + shin (0.542 m) over CMU's (14.65 units).
    assert!((report.scale - 0.542 / 14.65).abs() < 0.002, "scale {}", report.scale);
    // The hops stay on the ground and upright; the root travels about 67 units * scale along
    // CesiumMan's forward (+x) axis.
    let (mut lowest, mut highest_low, mut travel) =
        (f64::INFINITY, f64::NEG_INFINITY, (f64::INFINITY, f64::NEG_INFINITY));
    for pose in &out.frames {
        let w = model.skeleton.world(pose).unwrap();
        let low = w.iter().map(|r| r.translation.y).fold(f64::INFINITY, f64::min);
        let head = w[target_of("Head")].translation.y;
        assert!(head > 0.8, "head at {head}");
        lowest = lowest.min(low);
        highest_low = highest_low.max(low);
        travel = (travel.0.min(w[0].translation.x), travel.1.max(w[0].translation.x));
    }
    eprintln!(
        "lowest joint from {lowest:.3} to {highest_low:.3} m; root x from {:.3} to {:.3}",
        travel.0, travel.1
    );
    assert!(
        lowest > -0.05 && lowest < 0.1 && highest_low < 0.6,
        "lowest joint from {lowest} to {highest_low}"
    );
    assert!(
        travel.1 - travel.0 > 1.5 && travel.1 - travel.0 < 4.0,
        "root x from {} to {}",
        travel.0,
        travel.1
    );
}

/// CesiumMan as a layered model: welded control mesh, its weights, a level-1 per-face detail.
pub(crate) fn cesium_layered(model: &GltfModel) -> (LayeredModel, crate::displacement::Atlas, Vec<f32>) {
    let (control, weights) = cesium_control(model);
    let per_face = crate::displacement::samples_per_face(1);
    let faces: Vec<f32> =
        (0..control.triangle_count() * per_face).map(|i| 0.004 * ((i % 5) as f32 - 2.0)).collect();
    let detail = Detail::from_faces(&control, &faces, 1).unwrap();
    let options = crate::displacement::AtlasOptions { width: 256, height: 256, gutter_texels: 1.0 };
    let (atlas, _) = crate::displacement::Atlas::generate(&control, &options).unwrap();
    let image: Vec<f32> = (0..256 * 256).map(|i| 0.01 * ((i % 251) as f32 / 250.0 - 0.5)).collect();
    let layered = LayeredModel::new(model.skeleton.clone(), control, weights, Skinning::LinearBlend)
        .unwrap()
        .with_detail(detail)
        .unwrap();
    (layered, atlas, image)
}

#[test]
fn an_exported_layered_model_reloads_with_the_same_data() {
    let Some(model) = cesium_man() else { return };
    let (layered, atlas, image) = cesium_layered(&model);
    let clip = &model.clips[0];
    let export = LayeredExport {
        clip: Some(clip),
        map: Some(MapLayer { atlas: &atlas, values: &image, width: 256, height: 256, step: 0.0 }),
        detail: true,
        weights: WeightFormat::F32,
    };
    let bytes = layered.to_glb(&export).unwrap();
    assert_eq!(bytes, layered.to_glb(&export).unwrap(), "deterministic");
    let back = read_gltf_model(&bytes, "export.glb", None).unwrap();
    // The skeleton: names, parents, bind transforms (f32 in the file).
    assert_eq!(back.skeleton.len(), 19);
    for (a, b) in layered.skeleton.joints().iter().zip(back.skeleton.joints()) {
        assert_eq!((&a.name, a.parent), (&b.name, b.parent));
        assert!(
            a.bind.rotation.dot(b.bind.rotation).abs() > 1.0 - 1e-6
                && close(a.bind.translation, b.bind.translation, 1e-6)
        );
    }
    // Control (split at the atlas seams) then detail, bit for bit; weights to f32 precision.
    let control_split = back.mesh.vertex_count() - layered.detail.as_ref().unwrap().vertex_count();
    assert!(control_split >= layered.control.vertex_count());
    let detail_rest = layered.detail.as_ref().unwrap().positions(&layered.control).unwrap();
    assert_eq!(&back.mesh.positions()[control_split..], detail_rest.as_slice());
    let (welded, _) = Mesh::new(
        back.mesh.positions()[..control_split].to_vec(),
        back.mesh.triangles()[..layered.control.triangle_count()].to_vec(),
    )
    .unwrap()
    .weld(0.0)
    .unwrap();
    assert_eq!(
        welded.positions(),
        layered.control.positions(),
        "the split control mesh welds back to the control mesh"
    );
    assert!(
        back.repairs.renormalized == 0 && back.notes.iter().all(|n| !n.contains("renormalised")),
        "{:?}",
        back.notes
    );
    let detail_weights = layered.detail.as_ref().unwrap().weights(&layered.weights).unwrap();
    for (a, b) in detail_weights.influences().iter().zip(&back.weights.influences()[control_split..]) {
        let mut a: Vec<(usize, f64)> = a.iter().collect();
        let mut b: Vec<(usize, f64)> = b.iter().collect();
        a.sort_by_key(|x| x.0);
        b.sort_by_key(|x| x.0);
        assert_eq!(a.len(), b.len());
        assert!(a.iter().zip(&b).all(|(x, y)| x.0 == y.0 && (x.1 - y.1).abs() < 1e-6), "{a:?} vs {b:?}");
    }
    // The clip: frame time and every pose to f32 precision.
    assert_eq!(back.clips.len(), 1);
    let c = &back.clips[0];
    assert_eq!(c.frames.len(), clip.frames.len());
    assert!((c.frame_time - clip.frame_time).abs() < 1e-6);
    for (p, q) in clip.frames.iter().zip(&c.frames) {
        for j in 0..19 {
            assert!(p.rotations[j].dot(q.rotations[j]).abs() > 1.0 - 1e-6);
            assert!(close(p.translations[j], q.translations[j], 1e-6));
        }
    }
    // Skinning the reloaded model at a frame gives the same detail as the original.
    let pose = &clip.frames[10];
    let ours = layered.frame(pose).unwrap().detail.unwrap();
    let theirs = skin_positions(
        &back.skeleton,
        &back.weights,
        back.mesh.positions(),
        &c.frames[10],
        Skinning::LinearBlend,
    )
    .unwrap();
    let worst = ours
        .iter()
        .zip(&theirs[control_split..])
        .map(|(a, b)| (a.as_dvec3() - *b).length())
        .fold(0.0, f64::max);
    // The detail rides on the control mesh (eq 6) while the file skins it with blended weights:
    // close, not equal.
    eprintln!(
        "detail: rebuilt on the skinned control vs skinned with blended weights: {worst:.2e} m apart at most"
    );
    assert!(worst < 0.02, "{worst}");
}

#[test]
fn a_skeleton_follows_its_mesh_when_the_mesh_is_reshaped() {
    let Some(model) = cesium_man() else { return };
    let (control, weights) = cesium_control(&model);
    // A rigid similarity of the whole mesh: every joint moves by exactly it.
    let s = crate::numeric::Similarity {
        scale: 1.4,
        rotation: DQuat::from_rotation_y(0.7),
        translation: DVec3::new(0.3, -0.2, 1.0),
    };
    let moved: Vec<Vec3> = control.positions().iter().map(|p| s.apply(p.as_dvec3()).as_vec3()).collect();
    let (refit, rms) = refit_skeleton(&model.skeleton, &weights, control.positions(), &moved).unwrap();
    let moved_by = model
        .skeleton
        .bind_world()
        .iter()
        .zip(refit.bind_world())
        .map(|(a, b)| (s.apply(a.translation) - b.translation).length())
        .fold(0.0, f64::max);
    eprintln!("refit under a similarity: rms {rms:.2e}, worst joint {moved_by:.2e}");
    assert!(rms < 1e-5, "rms {rms}");
    for (a, b) in model.skeleton.bind_world().iter().zip(refit.bind_world()) {
        assert!(
            close(s.apply(a.translation), b.translation, 1e-5),
            "{:?} vs {:?}",
            s.apply(a.translation),
            b.translation
        );
        assert!(a.rotation.dot(b.rotation).abs() > 1.0 - 1e-12, "world rotations are kept");
    }
    // Stretching only the legs (below the hips) moves the knees and feet, not the head.
    let hips_y = model.skeleton.bind_world()[0].translation.y;
    let stretched: Vec<Vec3> = control
        .positions()
        .iter()
        .map(|p| {
            if (p.y as f64) < hips_y {
                Vec3::new(p.x, (hips_y - (hips_y - p.y as f64) * 1.3) as f32, p.z)
            } else {
                *p
            }
        })
        .collect();
    let (legs, _) = refit_skeleton(&model.skeleton, &weights, control.positions(), &stretched).unwrap();
    let low = |s: &Skeleton| s.bind_world().iter().map(|r| r.translation.y).fold(f64::INFINITY, f64::min);
    let top = |s: &Skeleton| s.bind_world().iter().map(|r| r.translation.y).fold(f64::NEG_INFINITY, f64::max);
    assert!(low(&legs) < low(&model.skeleton) - 0.1, "the feet go down");
    assert!((top(&legs) - top(&model.skeleton)).abs() < 0.02, "the head stays");
    assert!(refit_skeleton(&model.skeleton, &weights, &moved[1..], &moved).is_err());
}

/// CesiumMan with its JSON edited by `edit` (the BIN chunk kept), as a GLB.
fn cesium_edited(edit: impl Fn(&mut serde_json::Value)) -> Option<Vec<u8>> {
    let bytes = std::fs::read(test_data_dir()?.join("CesiumMan.glb")).unwrap();
    let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    let mut json: serde_json::Value = serde_json::from_slice(&bytes[20..20 + json_len]).unwrap();
    let bin = &bytes[20 + json_len..];
    edit(&mut json);
    let mut text = serde_json::to_vec(&json).unwrap();
    while !text.len().is_multiple_of(4) {
        text.push(b' ');
    }
    let mut out = Vec::new();
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&((12 + 8 + text.len() + bin.len()) as u32).to_le_bytes());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&text);
    out.extend_from_slice(bin);
    Some(out)
}

#[test]
fn malformed_skins_are_parse_errors_with_the_element() {
    let parse = |edit: &dyn Fn(&mut serde_json::Value)| -> Option<(String, String)> {
        let bytes = cesium_edited(edit)?;
        match read_gltf_model(&bytes, "edited.glb", None) {
            Err(crate::Error::Parse { location, message, .. }) => Some((location, message)),
            other => panic!("expected a parse error, got {other:?}"),
        }
    };
    let Some((loc, msg)) = parse(&|j| j["skins"][0]["joints"][3] = serde_json::json!(99)) else { return };
    assert_eq!(loc, "skins[0]");
    assert!(msg.contains("nodes[99]"), "{msg}");
    let (loc, msg) = parse(&|j| {
        j["meshes"][0]["primitives"][0]["attributes"].as_object_mut().unwrap().remove("WEIGHTS_0");
    })
    .unwrap();
    assert_eq!(loc, "meshes[0].primitives[0]");
    assert!(msg.contains("JOINTS_0 and WEIGHTS_0"), "{msg}");
    let (loc, msg) = parse(&|j| j["skins"][0]["inverseBindMatrices"] = serde_json::json!(0)).unwrap();
    assert_eq!(loc, "accessors[0]");
    assert!(msg.contains("inverse bind matrices for 19 joints"), "{msg}");
    let (loc, msg) =
        parse(&|j| j["animations"][0]["samplers"][1]["interpolation"] = serde_json::json!("SMOOTH")).unwrap();
    assert_eq!(loc, "animations[0].samplers[1]");
    assert!(msg.contains("unknown interpolation 'SMOOTH'"), "{msg}");
    let (loc, msg) = parse(&|j| {
        j.as_object_mut().unwrap().remove("skins");
        j["nodes"][1].as_object_mut().unwrap().remove("skin");
    })
    .unwrap();
    assert_eq!(loc, "skins");
    assert!(msg.contains("no skin"), "{msg}");
}

#[test]
fn unskinning_inverts_linear_blend_skinning_on_the_walk() {
    let Some(model) = cesium_man() else { return };
    let rest = model.mesh.positions();
    for f in [0, 17, 40] {
        let pose = &model.clips[0].frames[f];
        let posed: Vec<Vec3> =
            super::skin_positions(&model.skeleton, &model.weights, rest, pose, Skinning::LinearBlend)
                .unwrap()
                .iter()
                .map(|v| v.as_vec3())
                .collect();
        let (back, fallbacks) = super::unskin_linear(&model.skeleton, &model.weights, &posed, pose).unwrap();
        assert_eq!(fallbacks, 0);
        let worst = rest.iter().zip(&back).map(|(a, b)| a.distance(*b)).fold(0.0f32, f32::max);
        // f32 positions on a 1.9 m model: a few ulps.
        assert!(worst < 2e-6, "frame {f}: unskinned vertices off by {worst}");
    }
    let wrong = super::unskin_linear(&model.skeleton, &model.weights, &rest[..10], &model.clips[0].frames[0]);
    assert!(wrong.is_err());
}
