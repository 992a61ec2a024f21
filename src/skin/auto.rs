//! An automatic skeleton and a built-in animation cycle for objects that come with neither (a
//! scanned horse, a statue): enough for the one-command pipeline to produce a skinned, animated
//! glTF from a bare closed scan.
//!
//! **Skeleton** ([`principal_skeleton`]). A chain along the surface's principal (longest) axis:
//!
//! 1. The area-weighted principal axes of the surface: the eigenvectors of its exact
//!    second-moment matrix about the area centroid (triangles integrated exactly, so vertex
//!    density does not bias it).
//! 2. The surface's extent along the first axis, less 5 % of it at each end (so the end
//!    joints sit inside the tips, not on them), is cut into `joints - 1` equal slabs: the joints'
//!    axis coordinates are the slab planes, evenly spaced.
//! 3. Each joint sits at the centroid of the surface's section by its plane (segment midpoints
//!    weighted by length: the area-weighted centroid of the surface in a thin band around the
//!    plane). Where that centroid falls outside the body (a horse's torso section together with
//!    its legs has its centroid between the legs), the joint moves to the midpoint of the
//!    longest inside chord through the centroid along the second or third principal axis (the
//!    torso); when neither line finds an inside chord, the centroid stays (not counted inside).
//!    A plane that misses the surface (a mesh in separate pieces) keeps the axis point.
//! 4. The root (joint 0, "chain_0") is at the end nearer the plane with the longest section
//!    (the bulkier end); joints follow to the other end ("chain_1", ...). Bind rotations are the
//!    identity, translations the parent-relative offsets.
//!
//! Inside means a generalised winding number (the summed solid angles of the triangles, over
//! 4π) of magnitude at least 1/2: exact for closed meshes of either orientation, with no ray
//! grazing edges.
//!
//! **Cycle** ([`sway_cycle`]). Every non-root joint j of any skeleton rotates about a fixed axis of
//! its bind frame perpendicular to its bone b (parent → j, world bind positions): world up
//! (0, 1, 0) × b, or +x × b when b is within about 6° of vertical, or +z for a zero-length
//! bone. For a horizontal chain this is an up-and-down wave. At depth d (the root's children
//! have d = 1; D is the deepest) the angle is
//!
//! ```text
//! a_d sin(2π (t / T − (d − 1) / D)),   a_d = A (1 − (d − 1) / (2 D))
//! ```
//!
//! (A = `amplitude_degrees`, T = `seconds`): a wave travelling one wavelength along the chain,
//! the amplitude falling linearly to about half at the deepest joints because each joint also
//! carries its ancestors' bends. The largest angle in the clip is A at the depth-1 joints when a
//! frame falls on a crest (frames per cycle a multiple of 4). Roots keep their bind transforms.

use glam::{DQuat, DVec3};
use nalgebra::Matrix3;

use super::motion::Clip;
use super::skeleton::{Joint, Pose, Rigid, Skeleton};
use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::numeric::symmetric_eigen;
use crate::spatial::TriangleBvh;

/// Fraction of the axis extent left out at each end of the chain.
const END_INSET: f64 = 0.05;
/// Most frames [`sway_cycle`] makes (guards against absurd `seconds * fps`).
const MAX_FRAMES: f64 = 1e6;

#[derive(Clone, Debug, PartialEq)]
pub struct AutoSkeletonReport {
    /// Unit principal axis, pointing from the root to the last joint.
    pub axis: [f64; 3],
    /// The surface's extent along `axis`.
    pub length: f64,
    pub joints: usize,
    /// Joints inside the surface (winding number test).
    pub inside: usize,
    /// Distance along `axis` from the root to the last joint (90 % of `length`).
    pub span: f64,
    /// Joints moved off their section centroid because it was outside the body.
    pub moved: usize,
}

/// A chain of `joints` (>= 2) joints along the surface's principal axis; see the module
/// documentation for the construction.
pub fn principal_skeleton(mesh: &Mesh, joints: usize) -> Result<(Skeleton, AutoSkeletonReport)> {
    if joints < 2 {
        return Err(Error::InvalidArgument(format!(
            "an automatic skeleton needs at least 2 joints, not {joints}"
        )));
    }
    if joints > u16::MAX as usize {
        return Err(Error::TooLarge { what: "joint", count: joints });
    }
    let (centre, axes) = principal_axes(mesh)?;
    let axis = axes[0];
    let along: Vec<f64> = mesh.positions().iter().map(|p| (p.as_dvec3() - centre).dot(axis)).collect();
    let (mut smin, mut smax) = (f64::INFINITY, f64::NEG_INFINITY);
    for tri in mesh.triangles() {
        for &v in tri {
            smin = smin.min(along[v as usize]);
            smax = smax.max(along[v as usize]);
        }
    }
    let length = smax - smin;
    let (lo, hi) = (smin + END_INSET * length, smax - END_INSET * length);
    let step = (hi - lo) / (joints - 1) as f64;
    let planes: Vec<f64> = (0..joints).map(|i| lo + step * i as f64).collect();
    let sections = sections(mesh, &along, &planes, lo, step);

    let mut bvh: Option<TriangleBvh> = None;
    let mut moved = 0;
    let mut points = Vec::with_capacity(joints);
    for (i, &(len, sum)) in sections.iter().enumerate() {
        let on_axis = centre + axis * planes[i];
        if len.is_nan() || len <= 0.0 {
            points.push(on_axis);
            continue;
        }
        // Keep the exact plane coordinate: only the in-plane part comes from the section.
        let c = sum / len;
        let c = c - axis * (c - on_axis).dot(axis);
        if inside(mesh, c) {
            points.push(c);
            continue;
        }
        let bvh = bvh.get_or_insert_with(|| TriangleBvh::from_mesh(mesh));
        match [axes[1], axes[2]]
            .iter()
            .filter_map(|&u| longest_inside_chord(mesh, bvh, c, u))
            .reduce(|a, b| if b.1 > a.1 { b } else { a })
        {
            Some((p, _)) => {
                moved += 1;
                points.push(p);
            }
            None => points.push(c),
        }
    }

    // Root at the end nearer the longest section (first maximum; the low end on a tie).
    let widest =
        sections.iter().enumerate().fold(0, |best, (i, s)| if s.0 > sections[best].0 { i } else { best });
    let mut axis_out = axis;
    if 2 * widest > joints - 1 {
        points.reverse();
        axis_out = -axis;
    }
    let inside_count = points.iter().filter(|&&p| inside(mesh, p)).count();
    let chain: Vec<Joint> = points
        .iter()
        .enumerate()
        .map(|(i, &p)| Joint {
            name: format!("chain_{i}"),
            parent: i.checked_sub(1),
            bind: Rigid::new(DQuat::IDENTITY, if i == 0 { p } else { p - points[i - 1] }),
        })
        .collect();
    let skeleton = Skeleton::new(chain)?;
    let report = AutoSkeletonReport {
        axis: axis_out.to_array(),
        length,
        joints,
        inside: inside_count,
        span: hi - lo,
        moved,
    };
    Ok((skeleton, report))
}

/// Area centroid and unit principal axes (largest spread first) of a mesh's surface.
fn principal_axes(mesh: &Mesh) -> Result<(DVec3, [DVec3; 3])> {
    let (area, centre) = mesh.area_centroid();
    if !(area.is_finite() && area > 0.0) {
        return Err(Error::InvalidArgument(format!(
            "an automatic skeleton needs a surface of positive finite area; this mesh's area is {area}"
        )));
    }
    // Exact second moment of a triangle: A/12 (sum d_i d_i^T + s s^T), d_i = corner - centre.
    let mut m = Matrix3::<f64>::zeros();
    for t in 0..mesh.triangle_count() {
        let d = mesh.triangle_f64(t).map(|p| p - centre);
        let s = d[0] + d[1] + d[2];
        let w = mesh.triangle_area(t) / 12.0;
        for r in 0..3 {
            for c in 0..3 {
                m[(r, c)] += w * (d.iter().map(|v| v[r] * v[c]).sum::<f64>() + s[r] * s[c]);
            }
        }
    }
    let not_finite = || Error::InvalidArgument("the mesh's principal axes are not finite".into());
    let (values, vectors) = symmetric_eigen(m).ok_or_else(not_finite)?;
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| values[b].total_cmp(&values[a]).then(a.cmp(&b)));
    let axes = order.map(|k| DVec3::new(vectors[(0, k)], vectors[(1, k)], vectors[(2, k)]).normalize());
    if !axes.iter().all(|a| a.is_finite()) {
        return Err(not_finite());
    }
    Ok((centre, axes))
}

/// For each plane `along = planes[i]`: the total length of the surface's section and the sum of
/// its segments' midpoints times their lengths. A corner exactly on a plane counts as above it.
fn sections(mesh: &Mesh, along: &[f64], planes: &[f64], lo: f64, step: f64) -> Vec<(f64, DVec3)> {
    let mut out = vec![(0.0, DVec3::ZERO); planes.len()];
    let last = planes.len() - 1;
    for (t, tri) in mesh.triangles().iter().enumerate() {
        let s = tri.map(|v| along[v as usize]);
        let (tmin, tmax) = (s[0].min(s[1]).min(s[2]), s[0].max(s[1]).max(s[2]));
        let first = ((tmin - lo) / step).floor().max(0.0) as usize;
        let end = (((tmax - lo) / step).ceil().max(0.0) as usize).min(last);
        if first > last {
            continue;
        }
        let corners = mesh.triangle_f64(t);
        for (i, &plane) in planes.iter().enumerate().take(end + 1).skip(first) {
            let d = s.map(|x| x - plane);
            let mut ends = [DVec3::ZERO; 2];
            let mut n = 0;
            for e in 0..3 {
                let (a, b) = (e, (e + 1) % 3);
                if (d[a] >= 0.0) != (d[b] >= 0.0) && n < 2 {
                    let f = d[a] / (d[a] - d[b]);
                    ends[n] = corners[a] + (corners[b] - corners[a]) * f;
                    n += 1;
                }
            }
            if n == 2 {
                let len = ends[0].distance(ends[1]);
                out[i].0 += len;
                out[i].1 += (ends[0] + ends[1]) * (0.5 * len);
            }
        }
    }
    out
}

/// Generalised winding number of the surface around `p` (van Oosterom & Strackee's solid angle
/// per triangle); ±1 inside a closed mesh, 0 outside.
pub(crate) fn winding_number(mesh: &Mesh, p: DVec3) -> f64 {
    let mut total = 0.0;
    for t in 0..mesh.triangle_count() {
        let [a, b, c] = mesh.triangle_f64(t).map(|v| v - p);
        let (la, lb, lc) = (a.length(), b.length(), c.length());
        let num = a.dot(b.cross(c));
        let den = la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb;
        total += 2.0 * num.atan2(den);
    }
    total / (4.0 * std::f64::consts::PI)
}

fn inside(mesh: &Mesh, p: DVec3) -> bool {
    winding_number(mesh, p).abs() >= 0.5
}

/// The midpoint and length of the longest inside interval of the line `p + t u`.
fn longest_inside_chord(mesh: &Mesh, bvh: &TriangleBvh, p: DVec3, u: DVec3) -> Option<(DVec3, f64)> {
    let reach = 2.0 * mesh.bbox_diagonal();
    let mut ts: Vec<f64> = bvh.line_hits(p, u, -reach, reach).iter().map(|h| h.t).collect();
    // One crossing of a shared edge or vertex is reported by each triangle touching it.
    ts.dedup_by(|b, a| (*b - *a).abs() <= 1e-9 * reach);
    let mut best: Option<(DVec3, f64)> = None;
    for w in ts.windows(2) {
        let len = w[1] - w[0];
        let mid = p + u * (0.5 * (w[0] + w[1]));
        if best.is_none_or(|b| len > b.1) && inside(mesh, mid) {
            best = Some((mid, len));
        }
    }
    best
}

/// A looping travelling-wave cycle for any skeleton, `seconds` long at about `fps` frames per
/// second (round(seconds × fps) intervals, at least one; the last frame is a copy of the first).
/// See the module documentation for the motion.
pub fn sway_cycle(skeleton: &Skeleton, seconds: f64, fps: f64, amplitude_degrees: f64) -> Result<Clip> {
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(Error::InvalidArgument(format!("the cycle length {seconds} s is not a positive number")));
    }
    if !(fps.is_finite() && fps > 0.0) {
        return Err(Error::InvalidArgument(format!("the frame rate {fps} is not a positive number")));
    }
    if !amplitude_degrees.is_finite() {
        return Err(Error::InvalidArgument(format!("the amplitude {amplitude_degrees}° is not finite")));
    }
    let intervals = (seconds * fps).round().max(1.0);
    if intervals > MAX_FRAMES {
        return Err(Error::InvalidArgument(format!(
            "{seconds} s at {fps} frames per second is {intervals} frames; at most {MAX_FRAMES} are made"
        )));
    }
    let intervals = intervals as usize;

    let n = skeleton.len();
    let joints = skeleton.joints();
    let mut depth = vec![0usize; n];
    for &j in skeleton.order() {
        if let Some(p) = joints[j].parent {
            depth[j] = depth[p] + 1;
        }
    }
    let deepest = depth.iter().copied().max().unwrap_or(0).max(1) as f64;
    let world = skeleton.bind_world();
    // Per joint: the rotation axis in its own bind frame, amplitude (radians) and phase lag.
    let waves: Vec<Option<(DVec3, f64, f64)>> = (0..n)
        .map(|j| {
            let p = joints[j].parent?;
            let bone = world[j].translation - world[p].translation;
            let axis = if bone.length() > 0.0 {
                let b = bone.normalize();
                let up = DVec3::Y.cross(b);
                if up.length() > 0.1 { up.normalize() } else { DVec3::X.cross(b).normalize() }
            } else {
                DVec3::Z
            };
            let d = (depth[j] - 1) as f64;
            let amplitude = amplitude_degrees.to_radians() * (1.0 - d / (2.0 * deepest));
            Some((world[j].rotation.conjugate() * axis, amplitude, d / deepest))
        })
        .collect();

    let bind = skeleton.bind_pose();
    let mut frames: Vec<Pose> = (0..intervals)
        .map(|f| {
            let phase = f as f64 / intervals as f64;
            let mut pose = bind.clone();
            for (j, wave) in waves.iter().enumerate() {
                if let Some((axis, amplitude, lag)) = *wave {
                    let angle = amplitude * (std::f64::consts::TAU * (phase - lag)).sin();
                    pose.rotations[j] = (bind.rotations[j] * DQuat::from_axis_angle(axis, angle)).normalize();
                }
            }
            pose
        })
        .collect();
    frames.push(frames[0].clone());
    Ok(Clip { name: "sway".into(), frame_time: seconds / intervals as f64, frames })
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;
    use std::time::Instant;

    use glam::Vec3;

    use super::*;
    use crate::skin::{HeatOptions, Skinning, bone_heat, skin_positions};

    /// A closed capsule (cylinder of length `l` and radius `r`, hemispherical caps) along the
    /// unit `dir` through `origin`, outward facing.
    fn capsule(origin: DVec3, dir: DVec3, l: f64, r: f64) -> Mesh {
        let (around, cap) = (24usize, 8usize);
        // Profile (x along the axis, radius), pole to pole, poles excluded.
        let mut profile = Vec::new();
        for k in 1..=cap {
            let a = 0.5 * PI * k as f64 / cap as f64;
            profile.push((-0.5 * l - r * a.cos(), r * a.sin()));
        }
        for k in 1..10 {
            profile.push((-0.5 * l + l * k as f64 / 10.0, r));
        }
        for k in (1..=cap).rev() {
            let a = 0.5 * PI * k as f64 / cap as f64;
            profile.push((0.5 * l + r * a.cos(), r * a.sin()));
        }
        let q = DQuat::from_rotation_arc(DVec3::X, dir);
        let place = |x: f64, y: f64, z: f64| (origin + q * DVec3::new(x, y, z)).as_vec3();
        let mut positions = Vec::new();
        for &(x, rad) in &profile {
            for a in 0..around {
                let t = 2.0 * PI * a as f64 / around as f64;
                positions.push(place(x, rad * t.cos(), rad * t.sin()));
            }
        }
        let poles = [positions.len() as u32, positions.len() as u32 + 1];
        positions.push(place(-0.5 * l - r, 0.0, 0.0));
        positions.push(place(0.5 * l + r, 0.0, 0.0));
        let at = |ring: usize, a: usize| (ring * around + a % around) as u32;
        let mut triangles = Vec::new();
        for ring in 0..profile.len() - 1 {
            for a in 0..around {
                triangles.push([at(ring, a), at(ring + 1, a + 1), at(ring + 1, a)]);
                triangles.push([at(ring, a), at(ring, a + 1), at(ring + 1, a + 1)]);
            }
        }
        for a in 0..around {
            triangles.push([poles[0], at(0, a + 1), at(0, a)]);
            triangles.push([poles[1], at(profile.len() - 1, a), at(profile.len() - 1, a + 1)]);
        }
        Mesh::new(positions, triangles).unwrap()
    }

    fn tilted_capsule() -> (Mesh, DVec3, DVec3) {
        let (origin, dir) = (DVec3::new(0.5, -1.0, 2.0), DVec3::new(1.0, 2.0, -0.5).normalize());
        (capsule(origin, dir, 3.0, 0.3), origin, dir)
    }

    fn horse() -> Option<Mesh> {
        let dir = crate::mesh::io::test_data_dir()?;
        Some(crate::mesh::io::load(&dir.join("horse.ply")).unwrap().0)
    }

    #[test]
    fn a_capsule_gets_an_even_chain_along_its_axis() {
        let (mesh, origin, dir) = tilted_capsule();
        assert!((winding_number(&mesh, origin) - 1.0).abs() < 1e-9);
        assert!(winding_number(&mesh, origin + DVec3::splat(3.0)).abs() < 1e-9);
        let (skeleton, report) = principal_skeleton(&mesh, 5).unwrap();
        let axis = DVec3::from_array(report.axis);
        assert!(axis.dot(dir).abs() > 0.999_999, "axis {axis} vs {dir}");
        assert_eq!((report.joints, report.inside, report.moved), (5, 5, 0));
        // Extent 3.6 (f32 positions), chain 90 % of it, four equal bones.
        assert!((report.length - 3.6).abs() < 1e-5, "{}", report.length);
        assert!((report.span - 0.9 * report.length).abs() < 1e-12);
        let world: Vec<DVec3> = skeleton.bind_world().iter().map(|r| r.translation).collect();
        for (i, p) in world.iter().enumerate() {
            let s = (*p - origin).dot(axis);
            assert!(
                (s - (-0.45 * report.length + i as f64 * report.span / 4.0)).abs() < 1e-5,
                "joint {i}: {s}"
            );
            assert!((*p - origin - axis * s).length() < 1e-5, "joint {i} off the axis");
        }
        for j in skeleton.joints() {
            assert_eq!(j.bind.rotation, DQuat::IDENTITY);
        }
        assert_eq!(skeleton.joints()[3].name, "chain_3");
        assert_eq!(skeleton.joints()[3].parent, Some(2));
    }

    #[test]
    fn bad_arguments_are_invalid_arguments() {
        let (mesh, _, _) = tilted_capsule();
        let message = |e: Error| match e {
            Error::InvalidArgument(m) => m,
            other => panic!("{other:?}"),
        };
        assert!(message(principal_skeleton(&mesh, 1).unwrap_err()).contains("at least 2 joints"));
        let flat = Mesh::new(vec![Vec3::ZERO, Vec3::X, Vec3::X * 2.0], vec![[0, 1, 2]]).unwrap();
        assert!(message(principal_skeleton(&flat, 3).unwrap_err()).contains("positive finite area"));
        let (skeleton, _) = principal_skeleton(&mesh, 3).unwrap();
        assert!(message(sway_cycle(&skeleton, 0.0, 30.0, 10.0).unwrap_err()).contains("cycle length"));
        assert!(message(sway_cycle(&skeleton, -1.0, 30.0, 10.0).unwrap_err()).contains("cycle length"));
        assert!(message(sway_cycle(&skeleton, f64::NAN, 30.0, 10.0).unwrap_err()).contains("cycle length"));
        assert!(message(sway_cycle(&skeleton, 1.0, 0.0, 10.0).unwrap_err()).contains("frame rate"));
        assert!(message(sway_cycle(&skeleton, 1.0, f64::INFINITY, 10.0).unwrap_err()).contains("frame rate"));
        assert!(message(sway_cycle(&skeleton, 1.0, 30.0, f64::NAN).unwrap_err()).contains("amplitude"));
        assert!(message(sway_cycle(&skeleton, 1e9, 1e3, 10.0).unwrap_err()).contains("at most"));
    }

    #[test]
    fn the_sway_cycle_loops_and_bends_the_chain() {
        let (mesh, _, _) = tilted_capsule();
        let (skeleton, report) = principal_skeleton(&mesh, 6).unwrap();
        let clip = sway_cycle(&skeleton, 2.0, 24.0, 20.0).unwrap();
        clip.check(&skeleton).unwrap();
        assert_eq!(clip.frames.len(), 49);
        assert!((clip.duration() - 2.0).abs() < 1e-12);
        assert_eq!(clip.frames[0], clip.frames[48]);
        assert_eq!(clip, sway_cycle(&skeleton, 2.0, 24.0, 20.0).unwrap());
        let bind = skeleton.bind_pose();
        // Per joint: the largest angle over the frames against the formula's (48 frames per
        // cycle hit every crest: the lags are multiples of 1/5 cycle, not of 1/48, so only
        // depth 1 is checked for the exact amplitude).
        let mut top = 0.0f64;
        for j in 0..skeleton.len() {
            let most = clip
                .frames
                .iter()
                .map(|f| f.rotations[j].angle_between(bind.rotations[j]))
                .fold(0.0, f64::max);
            for f in &clip.frames {
                assert_eq!(f.translations[j], bind.translations[j]);
            }
            if j == 0 {
                assert_eq!(most, 0.0);
                continue;
            }
            let d = (j - 1) as f64;
            let a = 20f64.to_radians() * (1.0 - d / 10.0);
            let expected = (0..48)
                .map(|k| (a * (2.0 * PI * (k as f64 / 48.0 - d / 5.0)).sin()).abs())
                .fold(0.0, f64::max);
            assert!((most - expected).abs() < 1e-9, "joint {j}: {most} vs {expected}");
            top = top.max(most);
        }
        assert!((top - 20f64.to_radians()).abs() < 1e-9, "{top}");
        // The rotation axes are perpendicular to the bones.
        let f = &clip.frames[6];
        for j in 1..skeleton.len() {
            let delta = bind.rotations[j].conjugate() * f.rotations[j];
            let bone = skeleton.joints()[j].bind.translation;
            let (axis, _) = delta.to_axis_angle();
            assert!(axis.dot(bone.normalize()).abs() < 1e-9, "joint {j}");
        }

        // Skin a mid frame: the far tip moves by a fraction of the length, finitely.
        let (weights, heat) = bone_heat(&mesh, &skeleton, &HeatOptions::default()).unwrap();
        assert_eq!(heat.components_without_visible_bone, 0);
        let posed =
            skin_positions(&skeleton, &weights, mesh.positions(), &clip.frames[12], Skinning::DualQuaternion)
                .unwrap();
        assert!(posed.iter().all(|p| p.is_finite()));
        let axis = DVec3::from_array(report.axis);
        let tip = (0..mesh.vertex_count())
            .max_by(|&a, &b| {
                let s = |v: usize| mesh.positions()[v].as_dvec3().dot(axis);
                s(a).total_cmp(&s(b))
            })
            .unwrap();
        let moved = posed[tip].distance(mesh.positions()[tip].as_dvec3());
        let most =
            posed.iter().zip(mesh.positions()).map(|(p, r)| p.distance(r.as_dvec3())).fold(0.0, f64::max);
        eprintln!("capsule tip moved {moved:.4} (length {:.2}), most {most:.4}", report.length);
        assert!(moved > 0.1 && moved < 0.5 * report.length, "{moved}");
        assert!(most < 0.6 * report.length);
    }

    #[test]
    fn a_single_joint_skeleton_gets_a_still_cycle() {
        let s = Skeleton::new(vec![Joint { name: "a".into(), parent: None, bind: Rigid::IDENTITY }]).unwrap();
        let clip = sway_cycle(&s, 1.0, 10.0, 30.0).unwrap();
        assert_eq!(clip.frames.len(), 11);
        assert!(clip.frames.iter().all(|f| *f == s.bind_pose()));
    }

    #[test]
    fn the_horse_gets_a_chain_inside_its_body() {
        let Some(mesh) = horse() else { return };
        let start = Instant::now();
        let (skeleton, report) = principal_skeleton(&mesh, 6).unwrap();
        let seconds = start.elapsed().as_secs_f64();
        let (lo, hi) = mesh.bbox();
        let longest = (hi - lo).max_element();
        let world: Vec<DVec3> = skeleton.bind_world().iter().map(|r| r.translation).collect();
        let chain_span = (world[5] - world[0]).dot(DVec3::from_array(report.axis));
        eprintln!(
            "horse: axis {:?}, extent {:.4} (bbox longest {longest:.4}), span {chain_span:.4}, inside {}/6, moved {}, {seconds:.3} s",
            report.axis, report.length, report.inside, report.moved
        );
        for (i, p) in world.iter().enumerate() {
            eprintln!("  chain_{i} {p:.4} winding {:.3}", winding_number(&mesh, *p));
        }
        assert!(chain_span > 0.8 * longest, "{chain_span} vs {longest}");
        assert!(report.inside >= 5, "{report:?}");
        assert_eq!(principal_skeleton(&mesh, 6).unwrap(), (skeleton.clone(), report.clone()));

        // Bone heat on a plain-QEM 1000-triangle horse: every vertex weighted.
        let options = crate::simplify::SimplifyOptions {
            target_triangles: Some(1000),
            injective: false,
            metro: None,
            fold_samples: 0,
            ..Default::default()
        };
        let (small, _, _) = crate::simplify::injective(&mesh, &options, None).unwrap();
        let (weights, heat) = bone_heat(&small, &skeleton, &HeatOptions::default()).unwrap();
        eprintln!("horse heat: {heat:?}");
        assert_eq!(weights.len(), small.vertex_count());
        for inf in weights.influences() {
            let sum: f64 = inf.iter().map(|(_, w)| w).sum();
            assert!((sum - 1.0).abs() < 1e-9);
        }
        let clip = sway_cycle(&skeleton, 1.0, 30.0, 15.0).unwrap();
        let posed =
            skin_positions(&skeleton, &weights, small.positions(), &clip.frames[8], Skinning::LinearBlend)
                .unwrap();
        let most =
            posed.iter().zip(small.positions()).map(|(p, r)| p.distance(r.as_dvec3())).fold(0.0, f64::max);
        eprintln!("horse frame 8: largest vertex move {most:.4}");
        assert!(posed.iter().all(|p| p.is_finite()) && most > 0.0 && most < report.length);
    }
}
