//! Automatic articulated pre-posing (paper section 2.2: "the generic model is initially
//! manually aligned with the data using the articulated skeleton"): before shape-constrained
//! fitting, a skinned template is placed by a similarity and its joints are turned so that its
//! limbs lie where the data's are (the fit itself cannot swing an arm through 90 degrees).
//!
//! Method:
//! 1. Similarity: centroids and RMS radii matched ([`super::prealignment`]), then each of the 24
//!    axis-aligned rotations (or the identity only) refined by a few trimmed, symmetric
//!    ICP-similarity iterations; the lowest capped symmetric distance wins.
//! 2. Posing, joints parents first, roots excluded (the similarity places them), joints whose
//!    subtree carries too little skin skipped: the subtree is turned about the joint by the
//!    rotation that minimises the capped symmetric distance between the whole skinned template
//!    and the data (model->data alone lets an arm hug the torso, data->model alone lets it
//!    spread). Linear blend skinning is linear in the subtree's rotation, so a candidate costs a
//!    small kd-tree over the vertices it moves. Candidates: swings of the bone axis on rings up
//!    to `max_degrees`, then a local search over the three axes with halving steps, then
//!    rotation-only Procrustes (articulated ICP) steps about the joint, each kept only if the
//!    score falls. Later sweeps only refine.
//!
//! Distances are capped at `cap` x the data's bounding-box diagonal (a missing or extra part
//! costs the cap, not its full distance); the model side is weighted by vertex area, the data
//! side uniformly over a voxel subsample.

use std::time::Instant;

use glam::{DMat3, DQuat, DVec3};
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::numeric::Similarity;
use crate::skin::{Joint, Pose, Rigid, Skeleton, SkinWeights};
use crate::spatial::{PointTree, voxel_subsample};

#[derive(Clone, Debug, PartialEq)]
pub struct PoseOptions {
    /// Try the 24 axis-aligned rotations of the template before the ICP-similarity (false: the
    /// template's orientation is trusted, only scale and translation are searched from).
    pub orientation_search: bool,
    /// ICP-similarity iterations per orientation tried.
    pub alignment_iterations: u32,
    /// ICP-similarity iterations for the chosen orientation, and before each later sweep
    /// (sliding along the body converges slowly).
    pub refine_alignment_iterations: u32,
    /// Largest swing of a joint in the coarse search, in degrees.
    pub max_degrees: f64,
    /// Ring spacing of the coarse search, in degrees; the local search starts at half of it.
    pub step_degrees: f64,
    /// Halvings of the local search step.
    pub refine_levels: u32,
    /// Articulated ICP (rotation about the joint) steps per joint.
    pub icp_iterations: u32,
    /// Parents-first passes over the joints; passes after the first only refine.
    pub sweeps: u32,
    /// A joint is posed when the area-weighted skin weight of its subtree is at least this
    /// fraction of the template's area.
    pub min_subtree_fraction: f64,
    /// The first sweep swings only joints whose subtree holds at most this fraction of the
    /// template's area (limbs, not the trunk).
    pub max_limb_fraction: f64,
    /// Most data points used (a voxel subsample, then an even stride).
    pub data_samples: usize,
    /// Distance cap, as a fraction of the data's bounding-box diagonal.
    pub cap: f64,
    /// The ICP-similarity keeps this fraction of the closest pairs in each direction.
    pub keep_fraction: f64,
    /// Rotation prior: a joint turned by theta radians from its bind rotation adds stiffness x
    /// diagonal x (its subtree's share of the template's area) x theta^2 to the score, so a
    /// large part is swung far only on strong evidence (a template head larger than the
    /// data's would otherwise be stowed on a shoulder).
    pub stiffness: f64,
}

impl Default for PoseOptions {
    fn default() -> Self {
        PoseOptions {
            orientation_search: true,
            alignment_iterations: 8,
            refine_alignment_iterations: 40,
            max_degrees: 100.0,
            step_degrees: 20.0,
            refine_levels: 3,
            icp_iterations: 6,
            sweeps: 3,
            min_subtree_fraction: 0.01,
            max_limb_fraction: 0.35,
            data_samples: 3000,
            cap: 0.05,
            keep_fraction: 0.9,
            stiffness: 0.02,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct PoseReport {
    /// The global alignment applied first (template -> data).
    pub similarity: Similarity,
    /// Joints whose rotation changed.
    pub joints_posed: usize,
    /// Largest joint rotation applied, in degrees.
    pub max_rotation_degrees: f64,
    /// Symmetric mean distance (the mean of the area-weighted template-vertex-to-data and the
    /// data-sample-to-template-vertex means) after the similarity only, in data units.
    pub distance_before: f64,
    /// The same after posing.
    pub distance_after: f64,
    pub seconds: f64,
}

/// Aligns (similarity) and poses `mesh` (the template at its skeleton's bind pose, welded,
/// skinned by `weights`) to the data points, returning the posed mesh (same topology), the
/// skeleton re-bound so that its bind pose IS the found pose (joint world bind transforms
/// moved; scale from the similarity baked into the translations; rotations rigid), and the
/// report. Weights stay valid for the returned pair.
pub fn pose_to_data(
    mesh: &Mesh,
    skeleton: &Skeleton,
    weights: &SkinWeights,
    data: &[DVec3],
    options: &PoseOptions,
) -> Result<(Mesh, Skeleton, PoseReport)> {
    let start = Instant::now();
    check(mesh, skeleton, weights, data, options)?;
    let lo = data.iter().fold(DVec3::splat(f64::INFINITY), |a, &p| a.min(p));
    let hi = data.iter().fold(DVec3::splat(f64::NEG_INFINITY), |a, &p| a.max(p));
    let diag = (hi - lo).length();
    if diag.is_nan() || diag <= 0.0 {
        return Err(Error::InvalidArgument("pose_to_data: the data points all coincide".into()));
    }
    let samples = subsample(data, diag, options.data_samples);
    let scene = Scene {
        tree: PointTree::new(&samples),
        data: samples,
        mass: super::vertex_masses(mesh),
        cap: options.cap * diag,
        diagonal: diag,
        keep: options.keep_fraction,
    };
    let rest: Vec<DVec3> = mesh.positions().iter().map(|p| p.as_dvec3()).collect();

    let mut similarity = align(mesh, &rest, &scene, diag, options);
    // Work in data space: the skeleton carried by the similarity, the rest mesh moved with it.
    let mut skel = transformed(skeleton, &similarity)?;
    let mut rest: Vec<DVec3> = rest.iter().map(|&p| similarity.apply(p)).collect();
    let mut pose = skel.bind_pose();
    let shares = subtree_shares(&skel, weights, &scene.mass);
    for sweep in 0..options.sweeps {
        if sweep >= 1 {
            // Re-fit the similarity to the posed template: with the limbs in place its scale
            // and placement are no longer biased by them.
            let x = skin(&skel, weights, &rest, &pose);
            let c = icp_similarity(&x, &scene, Similarity::IDENTITY, options.refine_alignment_iterations);
            skel = transformed(&skel, &c)?;
            pose = carried(&skel, &pose, &c);
            rest = rest.iter().map(|&p| c.apply(p)).collect();
            similarity = c.compose(&similarity);
        }
        for &j in skel.order() {
            // Roots are placed by the similarity; the first sweep swings limbs only (a trunk
            // joint turned first would tilt the chest to reach a raised arm).
            let posable = skel.joints()[j].parent.is_some() && shares[j] >= options.min_subtree_fraction;
            let coarse = sweep == 0;
            if !posable || (coarse && shares[j] > options.max_limb_fraction) {
                continue;
            }
            pose_joint(&skel, weights, &rest, &scene, &mut pose, j, coarse, options);
        }
    }
    let distance_before = scene.mean_distance(&rest);

    let positions = skin(&skel, weights, &rest, &pose);
    let distance_after = scene.mean_distance(&positions);
    let bind = skel.bind_pose();
    let angles: Vec<f64> =
        pose.rotations.iter().zip(&bind.rotations).map(|(a, b)| a.angle_between(*b).to_degrees()).collect();
    let joints_posed = angles.iter().filter(|&&a| a > 1e-9).count();
    let max_rotation_degrees = angles.iter().fold(0.0, |a: f64, &b| a.max(b));
    let joints = skel
        .joints()
        .iter()
        .enumerate()
        .map(|(j, joint)| Joint {
            bind: Rigid::new(pose.rotations[j], pose.translations[j]),
            ..joint.clone()
        })
        .collect();
    let posed_skeleton = Skeleton::new(joints)?;
    let posed = super::fitted_mesh(mesh, &positions)?;
    let report = PoseReport {
        similarity,
        joints_posed,
        max_rotation_degrees,
        distance_before,
        distance_after,
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok((posed, posed_skeleton, report))
}

fn check(
    mesh: &Mesh,
    skeleton: &Skeleton,
    weights: &SkinWeights,
    data: &[DVec3],
    o: &PoseOptions,
) -> Result<()> {
    let bad = |m: String| Err(Error::InvalidArgument(format!("pose_to_data: {m}")));
    if weights.len() != mesh.vertex_count() {
        return bad(format!("{} skin weights for {} vertices", weights.len(), mesh.vertex_count()));
    }
    if let Some(v) = weights.influences().iter().position(|inf| inf.iter().any(|(j, _)| j >= skeleton.len()))
    {
        return bad(format!(
            "vertex {v} is weighted to a joint the skeleton ({} joints) does not have",
            skeleton.len()
        ));
    }
    if mesh.vertex_count() < 3 || mesh.triangle_count() == 0 {
        return bad("the template needs at least one triangle".into());
    }
    if data.is_empty() {
        return bad("no data points".into());
    }
    if let Some(i) = data.iter().position(|p| !p.is_finite()) {
        return bad(format!("data point {i} is not finite"));
    }
    for (what, v, ok) in [
        ("max_degrees", o.max_degrees, o.max_degrees.is_finite() && (0.0..=180.0).contains(&o.max_degrees)),
        ("step_degrees", o.step_degrees, o.step_degrees.is_finite() && o.step_degrees > 0.0),
        (
            "min_subtree_fraction",
            o.min_subtree_fraction,
            o.min_subtree_fraction.is_finite() && o.min_subtree_fraction >= 0.0,
        ),
        ("max_limb_fraction", o.max_limb_fraction, (0.0..=1.0).contains(&o.max_limb_fraction)),
        ("cap", o.cap, o.cap.is_finite() && o.cap > 0.0),
        ("keep_fraction", o.keep_fraction, o.keep_fraction > 0.0 && o.keep_fraction <= 1.0),
        ("stiffness", o.stiffness, o.stiffness.is_finite() && o.stiffness >= 0.0),
    ] {
        if !ok {
            return bad(format!("option {what} = {v} is out of range"));
        }
    }
    if o.data_samples < 3 {
        return bad(format!("option data_samples = {} is below 3", o.data_samples));
    }
    Ok(())
}

/// At most `count` points: a voxel subsample at 0.5 % of the diagonal (uniform in space),
/// then an even stride.
fn subsample(data: &[DVec3], diag: f64, count: usize) -> Vec<DVec3> {
    let kept = voxel_subsample(data, 0.005 * diag);
    let stride = kept.len().div_ceil(count).max(1);
    kept.iter().step_by(stride).map(|&i| data[i as usize]).collect()
}

/// The data (subsampled, with its tree), the template's vertex areas and the distance cap.
struct Scene {
    data: Vec<DVec3>,
    tree: PointTree,
    /// Per template vertex, its area over the mean (0 for unused vertices).
    mass: Vec<f64>,
    cap: f64,
    diagonal: f64,
    keep: f64,
}

impl Scene {
    fn total_mass(&self) -> f64 {
        self.mass.iter().sum::<f64>().max(f64::MIN_POSITIVE)
    }

    /// Uncapped symmetric mean distance between template positions `x` and the data.
    fn mean_distance(&self, x: &[DVec3]) -> f64 {
        let (forward, backward) = self.directions(x, f64::INFINITY);
        0.5 * (forward + backward)
    }

    /// Capped symmetric score (the sum of both capped means).
    fn score(&self, x: &[DVec3]) -> f64 {
        let (forward, backward) = self.directions(x, self.cap);
        forward + backward
    }

    /// Area-weighted mean of min(template vertex to data, cap) and mean of min(data to
    /// template vertex, cap).
    fn directions(&self, x: &[DVec3], cap: f64) -> (f64, f64) {
        let forward: f64 = x
            .iter()
            .zip(&self.mass)
            .filter(|(_, m)| **m > 0.0)
            .map(|(&p, &m)| m * self.tree.nearest(p).map_or(cap, |(_, d2)| d2.sqrt().min(cap)))
            .sum();
        let used: Vec<DVec3> = x.iter().zip(&self.mass).filter(|(_, m)| **m > 0.0).map(|(&p, _)| p).collect();
        let model = PointTree::new(&used);
        let backward: f64 =
            self.data.iter().map(|&d| model.nearest(d).map_or(cap, |(_, d2)| d2.sqrt().min(cap))).sum();
        (forward / self.total_mass(), backward / self.data.len() as f64)
    }
}

/// The similarity template -> data (see the module documentation, step 1).
fn align(mesh: &Mesh, rest: &[DVec3], scene: &Scene, diag: f64, options: &PoseOptions) -> Similarity {
    let data = super::FitData { points: scene.data.clone(), normals: None, mesh: None };
    let moments = super::data_moments(&data, diag);
    let start = super::prealignment(mesh, moments, &[]);
    let (centre, _) = super::surface_moments(mesh);
    let rotations = if options.orientation_search { axis_rotations() } else { vec![DQuat::IDENTITY] };
    let tried: Vec<(Similarity, f64)> = rotations
        .par_iter()
        .map(|&rotation| {
            // Turned about the template's centroid, which still lands on the data's.
            let s = Similarity {
                scale: start.scale,
                rotation,
                translation: moments.0 - start.scale * (rotation * centre),
            };
            let s = icp_similarity(rest, scene, s, options.alignment_iterations);
            let x: Vec<DVec3> = rest.iter().map(|&p| s.apply(p)).collect();
            (s, scene.score(&x))
        })
        .collect();
    let mut best = 0;
    for (k, t) in tried.iter().enumerate() {
        if t.1 < tried[best].1 {
            best = k;
        }
    }
    icp_similarity(rest, scene, tried[best].0, options.refine_alignment_iterations)
}

/// The 24 rotations taking the coordinate axes to coordinate axes, the identity first.
fn axis_rotations() -> Vec<DQuat> {
    let axes = [DVec3::X, DVec3::Y, DVec3::Z, -DVec3::X, -DVec3::Y, -DVec3::Z];
    let mut out = Vec::with_capacity(24);
    for &x in &axes {
        for &y in &axes {
            if x.dot(y) == 0.0 {
                out.push(DQuat::from_mat3(&DMat3::from_cols(x, y, x.cross(y))).normalize());
            }
        }
    }
    out
}

/// Trimmed symmetric ICP-similarity from `s`: pairs template vertex -> nearest data point and
/// data point -> nearest template vertex, the closest `keep_fraction` of each kept.
fn icp_similarity(rest: &[DVec3], scene: &Scene, mut s: Similarity, iterations: u32) -> Similarity {
    let used: Vec<u32> = (0..rest.len() as u32).filter(|&v| scene.mass[v as usize] > 0.0).collect();
    let total = scene.total_mass();
    for _ in 0..iterations {
        let x: Vec<DVec3> = used.iter().map(|&v| s.apply(rest[v as usize])).collect();
        let model = PointTree::new(&x);
        // (template rest position, data point, weight, distance)
        let mut forward: Vec<(DVec3, DVec3, f64, f64)> = Vec::with_capacity(used.len());
        for (k, &v) in used.iter().enumerate() {
            if let Some((i, d2)) = scene.tree.nearest(x[k]) {
                forward.push((rest[v as usize], scene.data[i as usize], scene.mass[v as usize] / total, d2));
            }
        }
        let mut backward: Vec<(DVec3, DVec3, f64, f64)> = Vec::with_capacity(scene.data.len());
        for &d in &scene.data {
            if let Some((k, d2)) = model.nearest(d) {
                backward.push((rest[used[k as usize] as usize], d, 1.0 / scene.data.len() as f64, d2));
            }
        }
        trim(&mut forward, scene.keep);
        trim(&mut backward, scene.keep);
        let pairs = forward.iter().chain(&backward).map(|&(a, b, w, _)| (a, b, w));
        match Similarity::fit(pairs, true) {
            Some(next) => s = next,
            None => break,
        }
    }
    s
}

/// Keeps the closest `fraction` of the pairs (by distance, then order: deterministic).
fn trim(pairs: &mut Vec<(DVec3, DVec3, f64, f64)>, fraction: f64) {
    let keep = ((pairs.len() as f64 * fraction).ceil() as usize).min(pairs.len());
    let mut order: Vec<usize> = (0..pairs.len()).collect();
    order.sort_by(|&a, &b| pairs[a].3.total_cmp(&pairs[b].3).then(a.cmp(&b)));
    let mut kept: Vec<_> = order[..keep].iter().map(|&i| pairs[i]).collect();
    kept.sort_by(|a, b| a.0.x.total_cmp(&b.0.x)); // any fixed order; the fit is a sum
    *pairs = kept;
}

/// `skeleton` with every world bind transform carried by `s` (scale into the translations).
fn transformed(skeleton: &Skeleton, s: &Similarity) -> Result<Skeleton> {
    let joints = skeleton
        .joints()
        .iter()
        .map(|joint| {
            let b = joint.bind;
            let bind = match joint.parent {
                Some(_) => Rigid::new(b.rotation, s.scale * b.translation),
                None => Rigid::new((s.rotation * b.rotation).normalize(), s.apply(b.translation)),
            };
            Joint { bind, ..joint.clone() }
        })
        .collect();
    Skeleton::new(joints)
}

/// Each joint's subtree's area-weighted skin weight, as a fraction of the template's area.
fn subtree_shares(skel: &Skeleton, weights: &SkinWeights, mass: &[f64]) -> Vec<f64> {
    let mut share = vec![0.0; skel.len()];
    for (inf, &m) in weights.influences().iter().zip(mass) {
        for (j, w) in inf.iter() {
            share[j] += w * m;
        }
    }
    for &j in skel.order().iter().rev() {
        if let Some(p) = skel.joints()[j].parent {
            share[p] += share[j];
        }
    }
    let total = mass.iter().sum::<f64>().max(f64::MIN_POSITIVE);
    share.iter().map(|s| s / total).collect()
}

/// `pose` of a skeleton carried by `c` (see [`transformed`]): roots moved, translations scaled.
fn carried(skel: &Skeleton, pose: &Pose, c: &Similarity) -> Pose {
    let mut out = pose.clone();
    for (j, joint) in skel.joints().iter().enumerate() {
        if joint.parent.is_some() {
            out.translations[j] *= c.scale;
        } else {
            out.rotations[j] = (c.rotation * pose.rotations[j]).normalize();
            out.translations[j] = c.apply(pose.translations[j]);
        }
    }
    out
}

/// Linear blend skinning of `rest` into `pose`, in f64.
fn skin(skel: &Skeleton, weights: &SkinWeights, rest: &[DVec3], pose: &Pose) -> Vec<DVec3> {
    let t = transforms(skel, pose);
    rest.iter()
        .zip(weights.influences())
        .map(|(&p, inf)| inf.iter().map(|(j, w)| w * t[j].apply(p)).sum())
        .collect()
}

/// Skinning transforms world_pose * world_bind^-1.
fn transforms(skel: &Skeleton, pose: &Pose) -> Vec<Rigid> {
    let world = skel.world_unchecked(pose);
    world.iter().zip(skel.bind_world()).map(|(w, b)| w.compose(&b.inverse())).collect()
}

/// One joint's subtree, turned by a world rotation D about the joint at `centre`: vertex v goes
/// to `base[v] + D * arm[v]` (linear blend skinning is linear in D).
struct Limb {
    centre: DVec3,
    /// Vertices moved by the subtree (some weight in it).
    moved: Vec<u32>,
    base: Vec<DVec3>,
    arm: Vec<DVec3>,
    /// Data point -> distance to the vertices not moved (capped).
    still: Vec<f64>,
    /// Sum over the unmoved vertices of mass x capped distance (constant for the joint).
    still_forward: f64,
    /// The joint's parent world rotation, current and bind local rotations.
    parent: DQuat,
    local: DQuat,
    bind: DQuat,
    /// Prior weight: stiffness x diagonal x the subtree's area share.
    prior: f64,
}

impl Limb {
    /// The joint's local rotation after turning its subtree by `d` in the world.
    fn local_after(&self, d: DQuat) -> DQuat {
        (self.parent.conjugate() * d * self.parent * self.local).normalize()
    }

    fn positions(&self, d: DQuat) -> Vec<DVec3> {
        self.base.iter().zip(&self.arm).map(|(&b, &a)| b + d * a).collect()
    }

    /// The capped symmetric score of the whole template with the subtree turned by `d`.
    fn score(&self, scene: &Scene, d: DQuat) -> f64 {
        let x = self.positions(d);
        let forward: f64 = self
            .moved
            .iter()
            .zip(&x)
            .map(|(&v, &p)| {
                scene.mass[v as usize]
                    * scene.tree.nearest(p).map_or(scene.cap, |(_, d2)| d2.sqrt().min(scene.cap))
            })
            .sum::<f64>()
            + self.still_forward;
        let tree = PointTree::new(&x);
        let backward: f64 = scene
            .data
            .iter()
            .zip(&self.still)
            .map(|(&p, &s)| tree.nearest_within(p, s * s).map_or(s, |(_, d2)| d2.sqrt()))
            .sum();
        let angle = self.local_after(d).angle_between(self.bind);
        forward / scene.total_mass() + backward / scene.data.len() as f64 + self.prior * angle * angle
    }
}

#[allow(clippy::too_many_arguments)]
fn pose_joint(
    skel: &Skeleton,
    weights: &SkinWeights,
    rest: &[DVec3],
    scene: &Scene,
    pose: &mut Pose,
    j: usize,
    coarse: bool,
    options: &PoseOptions,
) {
    let Some(limb) = limb(skel, weights, rest, scene, pose, j, options.stiffness) else { return };
    let mut best = DQuat::IDENTITY;
    let mut best_score = limb.score(scene, best);
    if coarse {
        let candidates = swings(&limb, scene, options);
        let scores: Vec<f64> = candidates.par_iter().map(|&d| limb.score(scene, d)).collect();
        for (&d, &s) in candidates.iter().zip(&scores) {
            if s < best_score {
                (best, best_score) = (d, s);
            }
        }
    }
    // Local search: small turns about the three axes, halving the step.
    let mut step = (0.5 * options.step_degrees).to_radians();
    for _ in 0..options.refine_levels {
        loop {
            let candidates: Vec<DQuat> = [DVec3::X, DVec3::Y, DVec3::Z]
                .iter()
                .flat_map(|&a| [step, -step].map(|s| (DQuat::from_axis_angle(a, s) * best).normalize()))
                .collect();
            let scores: Vec<f64> = candidates.par_iter().map(|&d| limb.score(scene, d)).collect();
            let mut improved = false;
            for (&d, &s) in candidates.iter().zip(&scores) {
                if s < best_score {
                    (best, best_score, improved) = (d, s, true);
                }
            }
            if !improved {
                break;
            }
        }
        step *= 0.5;
    }
    for _ in 0..options.icp_iterations {
        match articulated_icp(&limb, scene, best) {
            Some(d) => {
                let s = limb.score(scene, d);
                if s < best_score {
                    (best, best_score) = (d, s);
                } else {
                    break;
                }
            }
            None => break,
        }
    }
    if best != DQuat::IDENTITY {
        pose.rotations[j] = limb.local_after(best);
    }
}

/// The subtree of `j` in `pose`, or None when nothing moves with it.
fn limb(
    skel: &Skeleton,
    weights: &SkinWeights,
    rest: &[DVec3],
    scene: &Scene,
    pose: &Pose,
    j: usize,
    stiffness: f64,
) -> Option<Limb> {
    let n = skel.len();
    let mut inside = vec![false; n];
    for &k in skel.order() {
        inside[k] = k == j || skel.joints()[k].parent.is_some_and(|p| inside[p]);
    }
    let t = transforms(skel, pose);
    let world = skel.world_unchecked(pose);
    let centre = world[j].translation;
    let mut share_mass = 0.0;
    let (mut moved, mut base, mut arm) = (Vec::new(), Vec::new(), Vec::new());
    let mut still_points = Vec::new();
    let mut still_forward = 0.0;
    for (v, (&p, inf)) in rest.iter().zip(weights.influences()).enumerate() {
        if scene.mass[v] <= 0.0 {
            continue;
        }
        let (mut fixed, mut turned, mut share) = (DVec3::ZERO, DVec3::ZERO, 0.0);
        for (k, w) in inf.iter() {
            if inside[k] {
                turned += w * t[k].apply(p);
                share += w;
            } else {
                fixed += w * t[k].apply(p);
            }
        }
        if share > 0.0 {
            share_mass += share * scene.mass[v];
            moved.push(v as u32);
            base.push(fixed + share * centre);
            arm.push(turned - share * centre);
        } else {
            still_points.push(fixed);
            still_forward += scene.mass[v]
                * scene.tree.nearest(fixed).map_or(scene.cap, |(_, d2)| d2.sqrt().min(scene.cap));
        }
    }
    if moved.len() < 3 {
        return None;
    }
    let still_tree = PointTree::new(&still_points);
    let still = scene
        .data
        .par_iter()
        .map(|&d| still_tree.nearest(d).map_or(scene.cap, |(_, d2)| d2.sqrt().min(scene.cap)))
        .collect();
    let joint = &skel.joints()[j];
    Some(Limb {
        centre,
        moved,
        base,
        arm,
        still,
        still_forward,
        parent: joint.parent.map_or(DQuat::IDENTITY, |p| world[p].rotation),
        local: pose.rotations[j],
        bind: joint.bind.rotation,
        prior: stiffness * scene.diagonal * share_mass / scene.total_mass(),
    })
}

/// Swings of the subtree's axis (joint -> its vertices' centroid) on rings every
/// `step_degrees` up to `max_degrees`, each ring's azimuths about as far apart.
fn swings(limb: &Limb, scene: &Scene, options: &PoseOptions) -> Vec<DQuat> {
    let mut axis = DVec3::ZERO;
    for ((&v, &b), &a) in limb.moved.iter().zip(&limb.base).zip(&limb.arm) {
        axis += scene.mass[v as usize] * (b + a - limb.centre);
    }
    let Some(axis) = axis.try_normalize() else { return Vec::new() };
    let side = axis.any_orthonormal_vector();
    let step = options.step_degrees.to_radians();
    let rings = (options.max_degrees / options.step_degrees).floor() as usize;
    let mut out = Vec::new();
    for r in 1..=rings {
        let polar = r as f64 * step;
        let count = ((std::f64::consts::TAU * polar.sin() / step).round() as usize).max(1);
        for k in 0..count {
            let azimuth = std::f64::consts::TAU * k as f64 / count as f64;
            let about = DQuat::from_axis_angle(axis, azimuth) * side;
            out.push(DQuat::from_axis_angle(about, polar));
        }
    }
    out
}

/// One rotation-only Procrustes step about the joint from `d`: the moved vertices' nearest data
/// points, and the data points whose nearest template vertex moves, both within the cap.
fn articulated_icp(limb: &Limb, scene: &Scene, d: DQuat) -> Option<DQuat> {
    let x = limb.positions(d);
    let total = scene.total_mass();
    // (arm, target arm, weight): D * arm should reach target - base.
    let mut pairs: Vec<(DVec3, DVec3, f64)> = Vec::new();
    for (k, &p) in x.iter().enumerate() {
        if let Some((i, d2)) = scene.tree.nearest_within(p, scene.cap * scene.cap) {
            let _ = d2;
            let target = scene.data[i as usize] - limb.base[k];
            pairs.push((limb.arm[k], target, scene.mass[limb.moved[k] as usize] / total));
        }
    }
    let tree = PointTree::new(&x);
    for (&p, &s) in scene.data.iter().zip(&limb.still) {
        if let Some((k, _)) = tree.nearest_within(p, s * s) {
            let k = k as usize;
            pairs.push((limb.arm[k], p - limb.base[k], 1.0 / scene.data.len() as f64));
        }
    }
    // Each pair and its reflection through the origin: the centroids are the origin, so the
    // fitted similarity is a rotation about it (no translation).
    let mirrored = pairs.iter().flat_map(|&(a, b, w)| [(a, b, w), (-a, -b, w)]);
    Similarity::fit(mirrored, false).map(|s| s.rotation)
}

#[cfg(test)]
mod tests {
    use glam::Vec3;

    use super::*;
    use crate::mesh::io::{load, test_data_dir};
    use crate::skin::{Skinning, skin_positions};

    /// CesiumMan welded, with its welded weights.
    fn template() -> Option<(Mesh, Skeleton, SkinWeights)> {
        let model = crate::skin::tests::cesium_man()?;
        let (mesh, report) = model.mesh.weld(0.0).unwrap();
        let weights = model.weights.select(&report.first_members());
        Some((mesh, model.skeleton, weights))
    }

    /// `pose` with joint `j`'s subtree turned by the world rotation `d` about the joint.
    fn turn(skel: &Skeleton, pose: &mut Pose, j: usize, d: DQuat) {
        let parent = skel.world(pose).unwrap()[skel.joints()[j].parent.unwrap()].rotation;
        pose.rotations[j] = (parent.conjugate() * d * parent * pose.rotations[j]).normalize();
    }

    /// Vertices and triangle centroids: a deterministic surface sample.
    fn surface(triangles: &[[u32; 3]], x: &[DVec3]) -> Vec<DVec3> {
        let mut out = x.to_vec();
        out.extend(triangles.iter().map(|t| t.iter().map(|&v| x[v as usize]).sum::<DVec3>() / 3.0));
        out
    }

    fn rms(a: &[Vec3], b: &[DVec3]) -> f64 {
        (a.iter().zip(b).map(|(p, q)| p.as_dvec3().distance_squared(*q)).sum::<f64>() / a.len() as f64).sqrt()
    }

    #[test]
    fn recovers_known_joint_rotations() {
        let Some((mesh, skel, weights)) = template() else { return };
        // CesiumMan (Y-up, facing +x): joints 5 and 6 are the shoulders (arms along -z and +z),
        // 7 the left elbow. Raise both arms by 70 degrees about x and bend the elbow by 30.
        let mut truth = skel.bind_pose();
        turn(&skel, &mut truth, 5, DQuat::from_rotation_x(70f64.to_radians()));
        turn(&skel, &mut truth, 6, DQuat::from_rotation_x(-70f64.to_radians()));
        turn(&skel, &mut truth, 7, DQuat::from_rotation_x(30f64.to_radians()));
        let target =
            skin_positions(&skel, &weights, mesh.positions(), &truth, Skinning::LinearBlend).unwrap();
        let data = surface(mesh.triangles(), &target);
        let (posed, posed_skel, report) =
            pose_to_data(&mesh, &skel, &weights, &data, &PoseOptions::default()).unwrap();
        let height = 1.507;
        let error = rms(posed.positions(), &target);
        let start = rms(mesh.positions(), &target);
        eprintln!("synthetic: {report:?}; vertex RMS {error:.5} (from {start:.5})");
        assert!(error < 0.01 * height, "vertex RMS {error}");
        // The floor is the spacing of the data samples against the template vertices.
        assert!(report.distance_after < 0.4 * report.distance_before);
        assert!((report.similarity.scale - 1.0).abs() < 0.02 && report.similarity.angle_degrees() < 3.0);
        assert!(report.max_rotation_degrees > 60.0);
        // The elbow's world position follows the raised shoulder.
        let truth_world = skel.world(&truth).unwrap();
        let found = posed_skel.bind_world();
        for j in [7, 8, 9, 10] {
            let d = found[j].translation.distance(truth_world[j].translation);
            assert!(d < 0.02 * height, "joint {j} is {d} from the truth");
        }
    }

    #[test]
    fn poses_cesium_man_to_the_t_posed_smpl_body() {
        let Some((mesh, skel, weights)) = template() else { return };
        let (man, _) = load(&test_data_dir().unwrap().join("smpl_human_man.obj")).unwrap();
        let data: Vec<DVec3> = man.positions().iter().map(|p| p.as_dvec3()).collect();
        let (posed, posed_skel, report) =
            pose_to_data(&mesh, &skel, &weights, &data, &PoseOptions::default()).unwrap();
        let world = posed_skel.bind_world();
        let (shoulders, wrists) = ([5, 6], [9, 10]);
        let heights: Vec<(f64, f64)> = shoulders
            .iter()
            .zip(&wrists)
            .map(|(&s, &w)| (world[s].translation.y, world[w].translation.y))
            .collect();
        eprintln!("smpl: {report:?}; shoulder/wrist heights {heights:?}");
        assert!(report.distance_after * 2.0 < report.distance_before, "{report:?}");
        for (s, w) in heights {
            assert!((s - w).abs() < 0.15, "shoulder at {s}, wrist at {w}");
        }
        // Arms out sideways (the data's x), wrists beyond 0.5 m from the middle.
        assert!(world[9].translation.x.abs() > 0.5 && world[10].translation.x.abs() > 0.5);
        assert!(world[9].translation.x * world[10].translation.x < 0.0);

        // The returned skeleton's bind pose reproduces the returned mesh ...
        let bind = skin_positions(
            &posed_skel,
            &weights,
            posed.positions(),
            &posed_skel.bind_pose(),
            Skinning::LinearBlend,
        )
        .unwrap();
        assert!(rms(posed.positions(), &bind) == 0.0);
        // ... and is the template's skeleton in the found pose, carried by the similarity: the
        // found local rotations on the original skeleton skin the template onto the result.
        let s = report.similarity;
        let mut found = skel.bind_pose();
        for (j, joint) in posed_skel.joints().iter().enumerate() {
            found.rotations[j] = joint.bind.rotation;
            found.translations[j] = joint.bind.translation / s.scale;
            if joint.parent.is_none() {
                found.rotations[j] = (s.rotation.conjugate() * joint.bind.rotation).normalize();
                found.translations[j] =
                    s.rotation.conjugate() * (joint.bind.translation - s.translation) / s.scale;
            }
        }
        let again: Vec<DVec3> =
            skin_positions(&skel, &weights, mesh.positions(), &found, Skinning::LinearBlend)
                .unwrap()
                .iter()
                .map(|&p| s.apply(p))
                .collect();
        let error = rms(posed.positions(), &again);
        assert!(error < 1e-5 * 1.8, "re-skinned RMS {error}");
    }

    #[test]
    fn bad_input_is_an_invalid_argument() {
        let Some((mesh, skel, weights)) = template() else { return };
        let data =
            surface(mesh.triangles(), &mesh.positions().iter().map(|p| p.as_dvec3()).collect::<Vec<_>>());
        let o = PoseOptions::default();
        let message = |r: Result<(Mesh, Skeleton, PoseReport)>| match r {
            Err(Error::InvalidArgument(m)) => m,
            other => panic!("expected InvalidArgument, got {:?}", other.map(|r| r.2)),
        };
        let fewer = weights.select(&[0, 1, 2]);
        assert!(
            message(pose_to_data(&mesh, &skel, &fewer, &data, &o))
                .contains("3 skin weights for 2338 vertices")
        );
        assert!(message(pose_to_data(&mesh, &skel, &weights, &[], &o)).contains("no data points"));
        let mut bad = data.clone();
        bad[7].y = f64::NAN;
        assert!(
            message(pose_to_data(&mesh, &skel, &weights, &bad, &o)).contains("data point 7 is not finite")
        );
        let same = vec![DVec3::ONE; 10];
        assert!(message(pose_to_data(&mesh, &skel, &weights, &same, &o)).contains("coincide"));
        let o = PoseOptions { cap: -1.0, ..PoseOptions::default() };
        assert!(message(pose_to_data(&mesh, &skel, &weights, &data, &o)).contains("cap"));
    }

    #[test]
    fn one_and_two_threads_agree_bit_for_bit() {
        let Some((mesh, skel, weights)) = template() else { return };
        let mut truth = skel.bind_pose();
        turn(&skel, &mut truth, 6, DQuat::from_rotation_x(-50f64.to_radians()));
        let target =
            skin_positions(&skel, &weights, mesh.positions(), &truth, Skinning::LinearBlend).unwrap();
        let data = surface(mesh.triangles(), &target);
        let run = |threads| {
            crate::parallel::with_threads(threads, || {
                pose_to_data(&mesh, &skel, &weights, &data, &PoseOptions::default()).unwrap()
            })
            .unwrap()
        };
        let (a, b) = (run(1), run(2));
        assert_eq!(a.0, b.0);
        assert_eq!(a.1, b.1);
        let (mut ra, mut rb) = (a.2, b.2);
        (ra.seconds, rb.seconds) = (0.0, 0.0);
        assert_eq!(ra, rb);
    }
}
