//! Automatic skin weights by bone-heat diffusion (Baran & Popović 2007, "Automatic Rigging and
//! Animation of 3D Characters", section 4).
//!
//! **Equation.** The weight w_j of joint j is the equilibrium of heat diffusing over the surface
//! from the bones, `-Δ w_j + H w_j = H p_j`. With Δ = -A⁻¹ Lc (Lc the cotangent stiffness
//! matrix, A the lumped vertex areas) and both sides multiplied by A, every joint solves the
//! symmetric positive definite system
//!
//! ```text
//! (Lc + A H) w_j = A H p_j
//! ```
//!
//! - `Lc_ik = -(cot α_ik + cot β_ik) / 2` for an edge ik (α, β the angles opposite it),
//!   `Lc_ii = -Σ_k Lc_ik`; positive semi-definite.
//! - `A_ii` = one third of the area of the triangles around i (barycentric lumping).
//! - `H_ii = c / d_i²`, d_i the distance from vertex i to its nearest *visible* bone (`c` =
//!   [`HeatOptions::heat_constant`]); `H_ii = 0` when no bone is visible from i.
//! - `p_ij = 1 / k` when joint j is one of the k joints whose bones are nearest visible to i
//!   (distances within a relative 1e-6 tie), else 0.
//!
//! Because `Σ_j p_ij = 1` wherever `H_ii > 0`, the exact solutions sum to 1 at every vertex.
//!
//! **Bones.** Joint j owns the segments from its bind world position to each child's. A joint
//! without children owns a segment continuing its parent's bone (parent → joint) by half that
//! bone's length; a root without children is a point. A vertex's distance to a joint is the
//! distance to the nearest of its segments. This is the usual rigging convention (CesiumMan's
//! weights follow it): a limb's vertices follow the joint at the limb's proximal end.
//!
//! **Visibility.** A bone is visible from vertex i when the straight segment from i to its
//! closest point on the bone does not cross the mesh: a ray cast from i with `tmin` = 1e-6 × the
//! mesh's bounding-box diagonal (to skip the triangles around i) and `tmax` = the distance ×
//! (1 − 1e-6). Distances below 1e-6 × the diagonal (a vertex on a bone) count as that, so H
//! stays finite. When every vertex of a connected component sees no bone, the system would be
//! singular there: the whole component then uses its vertices' nearest bones, visible or not
//! (counted in [`HeatReport::components_without_visible_bone`]).
//!
//! **Degenerate triangles.** Cotangents are exact, clamped to [-10, 1e4]; zero-area triangles
//! (twice the area below the smallest normal f64) contribute nothing, neither stiffness nor
//! area. Clamping alone can make a sliver's stiffness indefinite, so when a clamp fires on a
//! triangle with an obtuse corner, that corner's cotangent is raised to at least
//! `(1 − cot_b cot_c) / (cot_b + cot_c)`: the identity `cot_a cot_b + cot_b cot_c + cot_c cot_a
//! = 1` of exact triangles then holds as a lower bound and the triangle's stiffness stays
//! positive semi-definite (rank 2). Unclamped triangles are untouched.
//!
//! **Seams.** The mesh is welded internally (exactly coincident positions, [`Mesh::weld`]`(0)`),
//! so heat crosses UV seams; every input vertex gets the weights of its welded vertex.
//! Vertices with no incident triangle of positive area (unreferenced ones included) take no
//! part in the solve and get their nearest bone's joint (weight 1, ties shared).
//!
//! **Solve.** Jacobi-preconditioned conjugate gradients in f64 from w = 0, stopping at a
//! relative residual `|b − M w| / |b|` ≤ [`HeatOptions::tolerance`] or after
//! [`HeatOptions::max_iterations`]; an unconverged solve still returns its weights and shows in
//! [`HeatReport::max_residual`]. Joints are solved in parallel (rayon, in the caller's pool),
//! each solve sequential and collected in joint order, so the result is bitwise the same for
//! any thread count. A joint that is no vertex's nearest bone has w = 0 without a solve.
//!
//! **Thresholds.** Each weight is clamped to [0, 1]; weights below [`HeatOptions::min_weight`]
//! (absolute) are dropped, the four largest are kept and renormalised to sum 1
//! ([`SkinWeights::from_lists`]). A vertex left with nothing (only possible with more than
//! 1 / min_weight joints or an unconverged solve) gets its nearest bone's joint.
//!
//! **Errors**: [`Error::Option`] for options out of range ([`HeatOptions::validate`]);
//! [`Error::InvalidArgument`] for a skeleton whose segments all
//! have zero length (a single joint, or all joints at one point), non-finite weights from a
//! solve. A mesh with no triangle left after welding is [`Error::EmptyMesh`].

use std::time::Instant;

use glam::DVec3;
use rayon::prelude::*;

use super::skeleton::Skeleton;
use super::weights::SkinWeights;
use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::numeric::{Csr, UnionFind, conjugate_gradients};
use crate::options::{OptionError, positive};
use crate::spatial::TriangleBvh;

#[derive(Clone, Debug, PartialEq)]
pub struct HeatOptions {
    /// c in H_ii = c / d_i² (Baran & Popović use 1). Finite, > 0.
    pub heat_constant: f64,
    /// Weights below this (absolute, after clamping to [0, 1]) are dropped. In [0, 1).
    pub min_weight: f64,
    /// Relative residual at which a joint's conjugate-gradient solve stops. In (0, 1).
    pub tolerance: f64,
    /// Conjugate-gradient iteration cap per joint. At least 1.
    pub max_iterations: usize,
}

impl Default for HeatOptions {
    fn default() -> Self {
        HeatOptions { heat_constant: 1.0, min_weight: 1e-4, tolerance: 1e-8, max_iterations: 5000 }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct HeatReport {
    /// Input vertices.
    pub vertices: usize,
    /// Vertices after welding coincident positions (the vertices heat diffuses over).
    pub welded_vertices: usize,
    /// Bone segments (children links, leaf extensions and points).
    pub bones: usize,
    /// Welded vertices in the solve that see no bone (H = 0 there, or the nearest bone when
    /// their whole component sees none).
    pub invisible_vertices: usize,
    /// Connected components in which no vertex sees a bone (they use the nearest bones).
    pub components_without_visible_bone: usize,
    /// The most conjugate-gradient iterations any joint needed.
    pub max_cg_iterations: usize,
    /// The largest final relative residual |b − M w| / |b| over the joints.
    pub max_residual: f64,
    /// Wall-clock time of the whole computation.
    pub seconds: f64,
}

/// Relative tolerance under which two bone distances tie.
const TIE: f64 = 1e-6;
/// Cotangent clamps against degenerate triangles.
const COT_MIN: f64 = -10.0;
const COT_MAX: f64 = 1e4;
/// Ray offset and smallest distance, as fractions of the bounding-box diagonal.
const RAY_OFFSET: f64 = 1e-6;
const MIN_DISTANCE: f64 = 1e-6;

/// One bone segment and the joint owning it (a point when `a == b`).
#[derive(Clone, Copy, Debug)]
struct Bone {
    joint: usize,
    a: DVec3,
    b: DVec3,
}

impl Bone {
    fn closest(&self, p: DVec3) -> DVec3 {
        let ab = self.b - self.a;
        let len2 = ab.length_squared();
        if len2 == 0.0 {
            return self.a;
        }
        let t = ((p - self.a).dot(ab) / len2).clamp(0.0, 1.0);
        self.a + t * ab
    }
}

/// The bone segments, by joint, then by child in joint order.
fn bones_of(skeleton: &Skeleton) -> Vec<Bone> {
    let world = skeleton.bind_world();
    let mut bones = Vec::new();
    for j in 0..skeleton.len() {
        let a = world[j].translation;
        let mut any = false;
        for c in skeleton.children(j) {
            bones.push(Bone { joint: j, a, b: world[c].translation });
            any = true;
        }
        if !any {
            let b = match skeleton.joints()[j].parent {
                Some(p) => a + 0.5 * (a - world[p].translation),
                None => a,
            };
            bones.push(Bone { joint: j, a, b });
        }
    }
    bones
}

/// The joints nearest a vertex (ascending, ties within `TIE`) and their distance.
#[derive(Clone, Debug, PartialEq)]
struct Nearest {
    distance: f64,
    joints: Vec<usize>,
}

impl Nearest {
    fn list(&self) -> Vec<(usize, f64)> {
        let share = 1.0 / self.joints.len() as f64;
        self.joints.iter().map(|&j| (j, share)).collect()
    }
}

/// The nearest bones of `p`, ignoring visibility.
fn nearest(p: DVec3, bones: &[Bone]) -> Nearest {
    let d: Vec<f64> = bones.iter().map(|b| b.closest(p).distance(p)).collect();
    let best = d.iter().copied().fold(f64::INFINITY, f64::min);
    let mut joints: Vec<usize> =
        bones.iter().zip(&d).filter(|(_, d)| **d <= best * (1.0 + TIE)).map(|(b, _)| b.joint).collect();
    joints.dedup();
    Nearest { distance: best, joints }
}

/// The nearest bones of `p` and the nearest visible ones (None if none is visible).
fn classify(p: DVec3, bones: &[Bone], bvh: &TriangleBvh, offset: f64) -> (Nearest, Option<Nearest>) {
    let mut order: Vec<(f64, usize, DVec3)> = bones
        .iter()
        .enumerate()
        .map(|(s, b)| {
            let q = b.closest(p);
            (q.distance(p), s, q)
        })
        .collect();
    order.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
    let ties = |start: f64| {
        let mut joints: Vec<usize> =
            order.iter().take_while(|e| e.0 <= start * (1.0 + TIE)).map(|e| bones[e.1].joint).collect();
        joints.sort_unstable();
        joints.dedup();
        joints
    };
    let all = Nearest { distance: order[0].0, joints: ties(order[0].0) };
    let sees = |d: f64, q: DVec3| {
        let tmax = d * (1.0 - 1e-6);
        tmax <= offset || bvh.ray_first_hit(p, (q - p) / d, offset, tmax).is_none()
    };
    let Some(first) = order.iter().position(|&(d, _, q)| sees(d, q)) else { return (all, None) };
    let distance = order[first].0;
    let mut joints = vec![bones[order[first].1].joint];
    for &(d, s, q) in &order[first + 1..] {
        if d > distance * (1.0 + TIE) {
            break;
        }
        let j = bones[s].joint;
        if !joints.contains(&j) && sees(d, q) {
            joints.push(j);
        }
    }
    joints.sort_unstable();
    (all, Some(Nearest { distance, joints }))
}

/// The cotangents at the three corners of a triangle (clamped, see the module docs) and twice
/// its area; None for a zero-area triangle or one whose cotangents cannot be made usable.
fn cotangents(p: [DVec3; 3]) -> Option<([f64; 3], f64)> {
    let cross = (p[1] - p[0]).cross(p[2] - p[0]).length();
    if !(cross >= f64::MIN_POSITIVE && cross.is_finite()) {
        return None;
    }
    let mut cot = [0.0; 3];
    let mut clamped = false;
    for (c, slot) in cot.iter_mut().enumerate() {
        let (a, b, o) = (p[(c + 1) % 3], p[(c + 2) % 3], p[c]);
        let raw = (a - o).dot(b - o) / cross;
        *slot = raw.clamp(COT_MIN, COT_MAX);
        clamped |= *slot != raw;
    }
    if clamped && let Some(c) = cot.iter().position(|&x| x < 0.0) {
        let (b, d) = (cot[(c + 1) % 3], cot[(c + 2) % 3]);
        if b + d > 0.0 {
            cot[c] = cot[c].max((1.0 - b * d) / (b + d));
        }
    }
    let s = cot[0] * cot[1] + cot[1] * cot[2] + cot[2] * cot[0];
    (s > 0.0 && cot.iter().all(|c| c.is_finite())).then_some((cot, cross))
}

/// The system matrix Lc + A H over the solved vertices: CSR off-diagonals and the diagonal.
struct System {
    off_diagonal: Csr,
    diag: Vec<f64>,
}

impl System {
    fn multiply(&self, x: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.off_diagonal.row(i).fold(self.diag[i] * x[i], |acc, (c, v)| acc + v * x[c as usize]);
        }
    }

    /// Jacobi-preconditioned CG from 0: (solution, iterations, true relative residual).
    fn solve(&self, b: &[f64], tolerance: f64, max_iterations: usize) -> (Vec<f64>, usize, f64) {
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let b_norm = norm(b);
        let mut x = vec![0.0; b.len()];
        if b_norm == 0.0 {
            return (x, 0, 0.0);
        }
        let apply = |v: &[f64], out: &mut [f64]| self.multiply(v, out);
        let iterations = conjugate_gradients(apply, Some(&self.diag), b, &mut x, tolerance, max_iterations);
        let mut ax = vec![0.0; b.len()];
        self.multiply(&x, &mut ax);
        let residual = b.iter().zip(&ax).map(|(b, a)| (b - a) * (b - a)).sum::<f64>().sqrt() / b_norm;
        (x, iterations, residual)
    }
}

/// One joint's solve: the kept weights (solved-vertex slot, weight), the CG iterations and
/// the final relative residual.
struct JointSolve {
    kept: Vec<(u32, f64)>,
    iterations: usize,
    residual: f64,
}

impl HeatOptions {
    /// The rules of the options, in one place: `heat_constant` finite and > 0, `min_weight` in
    /// [0, 1), `tolerance` in (0, 1), `max_iterations` at least 1.
    pub fn validate(&self) -> std::result::Result<(), OptionError> {
        positive("heat_constant", Some(self.heat_constant))?;
        if !(self.min_weight.is_finite() && (0.0..1.0).contains(&self.min_weight)) {
            return Err(OptionError::value("min_weight", self.min_weight, ": must be in [0, 1)"));
        }
        if !(self.tolerance > 0.0 && self.tolerance < 1.0) {
            return Err(OptionError::value("tolerance", self.tolerance, ": must be in (0, 1)"));
        }
        if self.max_iterations == 0 {
            return Err(OptionError::value("max_iterations", 0, ": must be at least 1"));
        }
        Ok(())
    }
}

/// Bone-heat skin weights for `mesh` bound to `skeleton` at its bind pose (see the module
/// documentation). The weights have one entry per input vertex.
pub fn bone_heat(
    mesh: &Mesh,
    skeleton: &Skeleton,
    options: &HeatOptions,
) -> Result<(SkinWeights, HeatReport)> {
    let start = Instant::now();
    options.validate()?;
    let bones = bones_of(skeleton);
    if bones.iter().all(|b| b.a == b.b) {
        return Err(Error::InvalidArgument(format!(
            "bone heat needs bones of positive length: all {} joints of the skeleton sit at one point",
            skeleton.len()
        )));
    }
    let (welded, weld) = mesh.weld(0.0)?;
    let nw = welded.vertex_count();
    let positions: Vec<DVec3> = (0..nw as u32).map(|i| welded.position_f64(i)).collect();
    let diagonal = welded.bbox_diagonal();

    // Stiffness and lumped areas over the welded mesh.
    let mut area = vec![0.0f64; nw];
    let mut lc_diag = vec![0.0f64; nw];
    let mut triplets: Vec<(u32, u32, f64)> = Vec::new();
    for tri in welded.triangles() {
        let corners = tri.map(|v| positions[v as usize]);
        let Some((cot, cross)) = cotangents(corners) else { continue };
        for c in 0..3 {
            area[tri[c] as usize] += cross / 6.0;
            let (i, k) = (tri[(c + 1) % 3], tri[(c + 2) % 3]);
            let w = 0.5 * cot[c];
            lc_diag[i as usize] += w;
            lc_diag[k as usize] += w;
            triplets.push((i, k, -w));
            triplets.push((k, i, -w));
        }
    }
    // Solved vertices (positive area), compacted.
    let active: Vec<u32> = (0..nw as u32).filter(|&i| area[i as usize] > 0.0).collect();
    let mut slot = vec![u32::MAX; nw];
    for (s, &v) in active.iter().enumerate() {
        slot[v as usize] = s as u32;
    }
    let n = active.len();
    let triplets = triplets.into_iter().map(|(r, c, v)| (slot[r as usize], slot[c as usize], v)).collect();
    let off_diagonal = Csr::from_triplets(n, triplets);

    // Nearest (visible) bones of every solved vertex.
    let bvh = TriangleBvh::from_mesh(&welded);
    let offset = RAY_OFFSET * diagonal;
    let classes: Vec<(Nearest, Option<Nearest>)> =
        active.par_iter().map(|&v| classify(positions[v as usize], &bones, &bvh, offset)).collect();
    let invisible_vertices = classes.iter().filter(|c| c.1.is_none()).count();

    // Connected components of the matrix graph; those seeing no bone use the nearest bones.
    let mut sets = UnionFind::new(n);
    for i in 0..n {
        for (c, v) in off_diagonal.row(i) {
            if v != 0.0 {
                sets.union(i as u32, c);
            }
        }
    }
    let roots: Vec<u32> = (0..n as u32).map(|i| sets.find(i)).collect();
    let mut sees = vec![false; n];
    for (i, c) in classes.iter().enumerate() {
        sees[roots[i] as usize] |= c.1.is_some();
    }
    let components_without_visible_bone = (0..n).filter(|&i| roots[i] as usize == i && !sees[i]).count();
    let min_distance = MIN_DISTANCE * diagonal;
    let mut diag = vec![0.0; n];
    let mut rhs: Vec<Vec<(u32, f64)>> = vec![Vec::new(); skeleton.len()];
    for (s, &v) in active.iter().enumerate() {
        let v = v as usize;
        diag[s] = lc_diag[v];
        let (all, visible) = &classes[s];
        let source = match visible {
            Some(visible) => visible,
            None if !sees[roots[s] as usize] => all,
            None => continue,
        };
        let ah = area[v] * options.heat_constant / source.distance.max(min_distance).powi(2);
        diag[s] += ah;
        let share = ah / source.joints.len() as f64;
        for &j in &source.joints {
            rhs[j].push((s as u32, share));
        }
    }
    let system = System { off_diagonal, diag };

    // One solve per joint, in parallel, collected in joint order.
    let floor = options.min_weight;
    let solved: Vec<Option<JointSolve>> = rhs
        .par_iter()
        .map(|entries| {
            if entries.is_empty() {
                return Some(JointSolve { kept: Vec::new(), iterations: 0, residual: 0.0 });
            }
            let mut b = vec![0.0; n];
            for &(s, v) in entries {
                b[s as usize] = v;
            }
            let (w, iterations, residual) = system.solve(&b, options.tolerance, options.max_iterations);
            if !w.iter().all(|x| x.is_finite()) {
                return None;
            }
            let kept = w
                .iter()
                .enumerate()
                .map(|(s, &x)| (s as u32, x.clamp(0.0, 1.0)))
                .filter(|&(_, x)| x > 0.0 && x >= floor)
                .collect();
            Some(JointSolve { kept, iterations, residual })
        })
        .collect();
    let Some(solved) = solved.into_iter().collect::<Option<Vec<JointSolve>>>() else {
        return Err(Error::InvalidArgument("bone heat: a joint's solve gave non-finite weights".into()));
    };
    let max_cg_iterations = solved.iter().map(|s| s.iterations).max().unwrap_or(0);
    let max_residual = solved.iter().map(|s| s.residual).fold(0.0, f64::max);

    let mut lists: Vec<Vec<(usize, f64)>> = vec![Vec::new(); nw];
    for (j, solve) in solved.iter().enumerate() {
        for &(s, w) in &solve.kept {
            lists[active[s as usize] as usize].push((j, w));
        }
    }
    for (s, &v) in active.iter().enumerate() {
        if lists[v as usize].is_empty() {
            lists[v as usize] = classes[s].0.list();
        }
    }
    for (v, list) in lists.iter_mut().enumerate() {
        if slot[v] == u32::MAX {
            *list = nearest(positions[v], &bones).list();
        }
    }
    let (weights, _) = SkinWeights::from_lists(&lists, skeleton.len())?;
    let weights = weights.select(&weld.remap);
    let report = HeatReport {
        vertices: mesh.vertex_count(),
        welded_vertices: nw,
        bones: bones.len(),
        invisible_vertices,
        components_without_visible_bone,
        max_cg_iterations,
        max_residual,
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok((weights, report))
}

#[cfg(test)]
mod tests {
    use glam::{DMat4, DQuat, Vec3};
    use serde_json::Value;

    use super::*;
    use crate::mesh::io::{read_gltf, test_data_dir};
    use crate::skin::{Joint, MAX_INFLUENCES, Rigid};

    const HEIGHT: f32 = 4.0;
    const AROUND: usize = 24;
    const RINGS: usize = 40;

    /// A closed capped cylinder of radius 0.5 along y from 0 to HEIGHT, stored split along the
    /// seam at angle 0 (column AROUND repeats column 0's positions, as a UV seam would), plus
    /// one unreferenced vertex below it. Vertex (ring k, column a) is k * (AROUND + 1) + a.
    fn cylinder() -> Mesh {
        let columns = AROUND + 1;
        let mut p = Vec::new();
        for k in 0..RINGS {
            let y = HEIGHT * k as f32 / (RINGS - 1) as f32;
            for a in 0..columns {
                let angle = std::f32::consts::TAU * (a % AROUND) as f32 / AROUND as f32;
                p.push(Vec3::new(0.5 * angle.cos(), y, 0.5 * angle.sin()));
            }
        }
        let (bottom, top) = (p.len() as u32, p.len() as u32 + 1);
        p.push(Vec3::ZERO);
        p.push(Vec3::new(0.0, HEIGHT, 0.0));
        p.push(Vec3::new(0.0, -1.0, 0.0));
        let at = |k: usize, a: usize| (k * columns + a) as u32;
        let mut t = Vec::new();
        for a in 0..AROUND {
            for k in 0..RINGS - 1 {
                t.push([at(k, a), at(k + 1, a), at(k + 1, a + 1)]);
                t.push([at(k, a), at(k + 1, a + 1), at(k, a + 1)]);
            }
            t.push([bottom, at(0, a), at(0, a + 1)]);
            t.push([top, at(RINGS - 1, a + 1), at(RINGS - 1, a)]);
        }
        Mesh::new(p, t).unwrap()
    }

    fn joint(name: &str, parent: Option<usize>, t: DVec3) -> Joint {
        Joint { name: name.into(), parent, bind: Rigid::new(DQuat::IDENTITY, t) }
    }

    /// Root at 0.1 h, middle joint at 0.5 h, tip at 0.8 h: the bones (0.1-0.5 h, 0.5-0.8 h and
    /// the tip's extension 0.8-0.95 h) stay inside the cylinder.
    fn chain() -> Skeleton {
        let h = f64::from(HEIGHT);
        Skeleton::new(vec![
            joint("root", None, DVec3::new(0.0, 0.1 * h, 0.0)),
            joint("middle", Some(0), DVec3::new(0.0, 0.4 * h, 0.0)),
            joint("tip", Some(1), DVec3::new(0.0, 0.3 * h, 0.0)),
        ])
        .unwrap()
    }

    fn weight_of(w: &SkinWeights, v: usize, j: usize) -> f64 {
        w.influences()[v].iter().filter(|&(k, _)| k == j).map(|(_, x)| x).sum()
    }

    fn bits(w: &SkinWeights) -> Vec<([u16; 4], [u64; 4])> {
        w.influences().iter().map(|i| (i.joints, i.weights.map(f64::to_bits))).collect()
    }

    #[test]
    fn cylinder_chain() {
        let mesh = cylinder();
        let skeleton = chain();
        let (w, report) = bone_heat(&mesh, &skeleton, &HeatOptions::default()).unwrap();
        eprintln!("cylinder: {report:?}");
        assert_eq!(w.len(), mesh.vertex_count());
        assert_eq!(report.vertices, RINGS * (AROUND + 1) + 3);
        assert_eq!(report.welded_vertices, RINGS * AROUND + 3);
        assert_eq!(report.bones, 3);
        assert_eq!((report.invisible_vertices, report.components_without_visible_bone), (0, 0));
        assert!(report.max_residual <= 1e-8, "{report:?}");
        assert!(report.max_cg_iterations > 0 && report.max_cg_iterations < 5000);

        let h = f64::from(HEIGHT);
        for (v, inf) in w.influences().iter().enumerate() {
            let sum: f64 = inf.weights.iter().sum();
            assert!((sum - 1.0).abs() <= 1e-12, "vertex {v}: sum {sum}");
            assert!(inf.weights.iter().all(|&x| x >= 0.0));
            assert!(inf.iter().count() <= MAX_INFLUENCES);
            if v == mesh.vertex_count() - 1 {
                continue; // the unreferenced vertex
            }
            let y = f64::from(mesh.positions()[v].y);
            if y < 0.25 * h {
                assert!(weight_of(&w, v, 0) > 0.9, "vertex {v} at y {y}: {inf:?}");
            }
            if y > 0.75 * h {
                assert!(weight_of(&w, v, 1) + weight_of(&w, v, 2) > 0.9, "vertex {v} at y {y}: {inf:?}");
            }
            // The bone convention: joint 1 owns 0.5-0.8 h, joint 2 (the tip) 0.8-0.95 h.
            let dominant = inf.joints[0];
            if (0.55 * h..0.75 * h).contains(&y) {
                assert_eq!(dominant, 1, "vertex {v} at y {y}: {inf:?}");
            }
            if y > 0.85 * h {
                assert_eq!(dominant, 2, "vertex {v} at y {y}: {inf:?}");
            }
        }
        // The seam copies (column AROUND) carry exactly their column-0 twins' weights.
        for k in 0..RINGS {
            let row = k * (AROUND + 1);
            assert_eq!(w.influences()[row], w.influences()[row + AROUND]);
        }
        // The unreferenced vertex below the cylinder: the root, weight 1.
        let last = w.influences()[mesh.vertex_count() - 1];
        assert_eq!((last.joints[0], last.weights[0]), (0, 1.0));
        // Smoothness: along column 0, the root's weight falls monotonically with height.
        let line: Vec<f64> = (0..RINGS).map(|k| weight_of(&w, k * (AROUND + 1), 0)).collect();
        eprintln!("root weight up column 0: {line:.4?}");

        for k in 1..RINGS {
            assert!(line[k] <= line[k - 1] + 1e-6, "ring {k}: {} after {}", line[k], line[k - 1]);
        }
        assert!(line[0] > 0.98 && line[RINGS - 1] < 0.05);
        // A 50 / 50 crossing near the middle joint.
        let middle = (0..RINGS).find(|&k| line[k] < 0.5).unwrap();
        let y = h * middle as f64 / (RINGS - 1) as f64;
        assert!((y - 0.5 * h).abs() < 0.1 * h, "root weight crosses 1/2 at y {y}");

        // Bitwise the same with 1 and 2 threads.
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| bone_heat(&mesh, &skeleton, &HeatOptions::default()).unwrap().0)
        };
        let one = bits(&run(1));
        assert_eq!(one, bits(&run(2)));
        assert_eq!(one, bits(&w));
    }

    /// A cube of half-size s centred at the origin (outward winding).
    fn cube(s: f32, first: u32, p: &mut Vec<Vec3>, t: &mut Vec<[u32; 3]>) {
        for i in 0..8 {
            let c = |bit: u32| if i & bit != 0 { s } else { -s };
            p.push(Vec3::new(c(1), c(2), c(4)));
        }
        let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
        for q in quads {
            t.push([first + q[0], first + q[1], first + q[2]]);
            t.push([first + q[0], first + q[2], first + q[3]]);
        }
    }

    #[test]
    fn hidden_component_uses_the_nearest_bones() {
        // Two nested cubes, the skeleton inside the inner one: no outer corner sees a bone.
        let (mut p, mut t) = (Vec::new(), Vec::new());
        cube(1.0, 0, &mut p, &mut t);
        cube(2.0, 8, &mut p, &mut t);
        let mesh = Mesh::new(p, t).unwrap();
        let skeleton = Skeleton::new(vec![
            joint("a", None, DVec3::new(0.0, -0.3, 0.0)),
            joint("b", Some(0), DVec3::new(0.0, 0.6, 0.0)),
        ])
        .unwrap();
        let (w, report) = bone_heat(&mesh, &skeleton, &HeatOptions::default()).unwrap();
        assert_eq!((report.invisible_vertices, report.components_without_visible_bone), (8, 1));
        for (v, inf) in w.influences().iter().enumerate() {
            assert!((inf.weights.iter().sum::<f64>() - 1.0).abs() <= 1e-12);
            // Lower corners follow the root, upper ones the leaf's extension [0.3, 0.6].
            let lower = mesh.positions()[v].y < 0.0;
            assert_eq!(inf.joints[0] == 0, lower, "vertex {v}: {inf:?}");
        }
    }

    #[test]
    fn clamped_slivers_keep_a_semi_definite_stiffness() {
        let stiffness_sum = |c: [f64; 3]| c[0] * c[1] + c[1] * c[2] + c[2] * c[0];
        // An ordinary obtuse triangle: exact cotangents, the identity holds.
        let (cot, cross) = cotangents([DVec3::ZERO, DVec3::X, DVec3::new(-0.5, 0.3, 0.0)]).unwrap();
        assert!((stiffness_sum(cot) - 1.0).abs() < 1e-12 && (cross - 0.3).abs() < 1e-15);
        assert!(cot[0] < 0.0 && cot[0] > COT_MIN);
        // A sliver with angles 1e-6 at corner 1 and 0.5 rad at corner 2 (corner 0 obtuse):
        // clamping corner 1's cotangent (1e6) to 1e4 alone would give a sum near -3.3.
        let (b, c) = (1e-6f64, 0.5f64);
        let apex = DVec3::new(b.cos(), b.sin(), 0.0) * (c.sin() / (b + c).sin());
        let sliver = [apex, DVec3::ZERO, DVec3::X];
        let exact: [f64; 3] = std::array::from_fn(|k| {
            let (o, u, v) = (sliver[k], sliver[(k + 1) % 3], sliver[(k + 2) % 3]);
            (u - o).dot(v - o) / (u - o).cross(v - o).length()
        });
        assert!(exact[1] > 9e5 && exact[0] < 0.0 && exact[0] > COT_MIN, "{exact:?}");
        let clamped_only = [exact[0], COT_MAX, exact[2]];
        assert!(stiffness_sum(clamped_only) < -3.0, "{clamped_only:?}");
        let (cot, _) = cotangents(sliver).unwrap();
        assert_eq!(cot[1], COT_MAX);
        assert!(stiffness_sum(cot) >= 1.0 - 1e-9, "{cot:?}");
        // Zero area: nothing.
        assert!(cotangents([DVec3::ZERO, DVec3::X, DVec3::new(2.0, 0.0, 0.0)]).is_none());
    }

    #[test]
    fn bad_input_is_an_error() {
        let mesh = cylinder();
        let skeleton = chain();
        for o in [
            HeatOptions { heat_constant: 0.0, ..HeatOptions::default() },
            HeatOptions { heat_constant: f64::NAN, ..HeatOptions::default() },
            HeatOptions { min_weight: -1e-3, ..HeatOptions::default() },
            HeatOptions { min_weight: 1.0, ..HeatOptions::default() },
            HeatOptions { tolerance: 0.0, ..HeatOptions::default() },
            HeatOptions { tolerance: f64::INFINITY, ..HeatOptions::default() },
            HeatOptions { max_iterations: 0, ..HeatOptions::default() },
        ] {
            assert!(matches!(bone_heat(&mesh, &skeleton, &o), Err(Error::Option(_))), "{o:?}");
        }
        let point = Skeleton::new(vec![
            joint("a", None, DVec3::ONE),
            joint("b", Some(0), DVec3::ZERO),
            joint("c", Some(0), DVec3::ZERO),
        ])
        .unwrap();
        assert!(matches!(bone_heat(&mesh, &point, &HeatOptions::default()), Err(Error::InvalidArgument(_))));
        // An unconverged solve still gives valid weights, and says so.
        let o = HeatOptions { max_iterations: 3, ..HeatOptions::default() };
        let (w, report) = bone_heat(&mesh, &skeleton, &o).unwrap();
        assert_eq!(report.max_cg_iterations, 3);
        assert!(report.max_residual > 1e-8);
        assert!(w.influences().iter().all(|i| (i.weights.iter().sum::<f64>() - 1.0).abs() <= 1e-12));
    }

    /// A minimal GLB reader for this test (on this branch the crate's glTF accessor layer is
    /// private to `mesh::io`): the JSON and the BIN chunk.
    fn glb(bytes: &[u8]) -> (Value, &[u8]) {
        let word = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap()) as usize;
        let json_len = word(12);
        let json = serde_json::from_slice(&bytes[20..20 + json_len]).unwrap();
        let bin = 20 + json_len;
        (json, &bytes[bin + 8..bin + 8 + word(bin)])
    }

    /// Accessor `a` of a GLB as VEC4 elements (unsigned-short or float components).
    fn vec4s(json: &Value, bin: &[u8], a: usize) -> Vec<[f64; 4]> {
        let index = |v: &Value| v.as_u64().unwrap_or(0) as usize;
        let acc = &json["accessors"][a];
        let view = &json["bufferViews"][index(&acc["bufferView"])];
        assert_eq!(acc["type"], "VEC4");
        let size = match index(&acc["componentType"]) {
            5123 => 2,
            5126 => 4,
            c => panic!("component type {c}"),
        };
        let stride = view["byteStride"].as_u64().map_or(4 * size, |s| s as usize);
        let start = index(&view["byteOffset"]) + index(&acc["byteOffset"]);
        (0..index(&acc["count"]))
            .map(|e| {
                std::array::from_fn(|c| {
                    let at = start + e * stride + c * size;
                    let b = &bin[at..at + size];
                    if size == 2 {
                        f64::from(u16::from_le_bytes([b[0], b[1]]))
                    } else {
                        f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    }
                })
            })
            .collect()
    }

    /// A glTF node's local matrix: `matrix`, else translation × rotation × scale.
    fn node_local(node: &Value) -> DMat4 {
        let numbers = |key: &str| -> Option<Vec<f64>> {
            node.get(key).map(|v| v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
        };
        if let Some(m) = numbers("matrix") {
            return DMat4::from_cols_slice(&m);
        }
        let t = numbers("translation").unwrap_or(vec![0.0; 3]);
        let r = numbers("rotation").unwrap_or(vec![0.0, 0.0, 0.0, 1.0]);
        let s = numbers("scale").unwrap_or(vec![1.0; 3]);
        let q = DQuat::from_xyzw(r[0], r[1], r[2], r[3]).normalize();
        DMat4::from_scale_rotation_translation(DVec3::from_slice(&s), q, DVec3::from_slice(&t))
    }

    /// CesiumMan's 19-joint skin as a Skeleton: bind world = the node's world matrix (with the
    /// root node's Z-up to Y-up turn, as `read_gltf` places the mesh), local = the parent
    /// joint's world⁻¹ × world.
    fn cesium_skeleton(json: &Value) -> Skeleton {
        let nodes = json["nodes"].as_array().unwrap();
        let mut node_parent = vec![None; nodes.len()];
        for (i, node) in nodes.iter().enumerate() {
            for c in node["children"].as_array().into_iter().flatten() {
                node_parent[c.as_u64().unwrap() as usize] = Some(i);
            }
        }
        let world = |mut n: usize| {
            let mut m = node_local(&nodes[n]);
            while let Some(p) = node_parent[n] {
                m = node_local(&nodes[p]) * m;
                n = p;
            }
            m
        };
        let joints: Vec<usize> = json["skins"][0]["joints"]
            .as_array()
            .unwrap()
            .iter()
            .map(|j| j.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(joints, [2, 11, 12, 19, 20, 16, 13, 17, 14, 18, 15, 7, 3, 8, 4, 9, 5, 10, 6]);
        let rigid = |m: DMat4| Rigid::from_mat4(&m).unwrap();
        let list = joints
            .iter()
            .map(|&node| {
                let mut up = node_parent[node];
                while let Some(n) = up.filter(|n| !joints.contains(n)) {
                    up = node_parent[n];
                }
                let parent = up.map(|n| joints.iter().position(|&j| j == n).unwrap());
                let bind = match up {
                    Some(n) => rigid(world(n)).inverse().compose(&rigid(world(node))),
                    None => rigid(world(node)),
                };
                Joint { name: format!("node{node}"), parent, bind }
            })
            .collect();
        Skeleton::new(list).unwrap()
    }

    #[test]
    fn cesium_man_agrees_with_its_artist_weights() {
        let Some(dir) = test_data_dir() else { return };
        let bytes = std::fs::read(dir.join("CesiumMan.glb")).unwrap();
        let (mesh, _) = read_gltf(&bytes, "CesiumMan.glb", None).unwrap();
        let (json, bin) = glb(&bytes);
        let skeleton = cesium_skeleton(&json);
        let (w, report) = bone_heat(&mesh, &skeleton, &HeatOptions::default()).unwrap();
        eprintln!("CesiumMan: {report:?}");
        assert_eq!((report.vertices, report.welded_vertices, report.bones), (3_273, 2_338, 23));
        assert!(report.max_residual <= 1e-8, "{report:?}");

        // The file's own weights (one primitive: its vertex order is read_gltf's).
        let attributes = &json["meshes"][0]["primitives"][0]["attributes"];
        let accessor = |name: &str| attributes[name].as_u64().unwrap() as usize;
        let file_joints = vec4s(&json, bin, accessor("JOINTS_0"));
        let file_weights = vec4s(&json, bin, accessor("WEIGHTS_0"));
        assert_eq!((file_joints.len(), file_weights.len()), (mesh.vertex_count(), mesh.vertex_count()));
        let mut agree = 0usize;
        let mut confusion = vec![vec![0usize; 19]; 19];
        for v in 0..mesh.vertex_count() {
            let slots = &file_weights[v];
            let best = (0..4).fold(0, |b, k| if slots[k] > slots[b] { k } else { b });
            let theirs = file_joints[v][best] as usize;
            let ours = w.influences()[v].joints[0] as usize;
            agree += usize::from(theirs == ours);
            confusion[theirs][ours] += 1;
            let inf = &w.influences()[v];
            assert!((inf.weights.iter().sum::<f64>() - 1.0).abs() <= 1e-12);
        }
        let n = mesh.vertex_count();
        let fraction = agree as f64 / n as f64;
        // The head (joint 4) holds 2,104 of the file's vertices; the rest, alone, is the harder
        // test (limbs and trunk, where the conventions meet at every joint).
        let head: usize = confusion[4].iter().sum();
        let body = (agree - confusion[4][4]) as f64 / (n - head) as f64;
        eprintln!(
            "CesiumMan: dominant joint agrees for {agree} of {n} vertices ({fraction:.4}); \
             without the head {body:.4}; {:.3} s, {} CG iterations at most",
            report.seconds, report.max_cg_iterations
        );
        for (j, row) in confusion.iter().enumerate() {
            eprintln!("  file joint {j:2} -> ours {row:?}");
        }
        // Measured 0.9533 and 0.8743: the disagreements are between neighbouring joints of a
        // chain (the confusion matrix is near-diagonal), where the file's artist painted the
        // blend zones off the bones' ends. The margins allow for tie and threshold changes.
        assert!(fraction > 0.93, "{fraction}");
        assert!(body > 0.85, "{body}");
    }
}
