//! Procedural demo data: a scanned person and the generic model of its class, made here (no
//! downloaded data), for `layermesh demo` to run the whole pipeline on.
//!
//! - The **scan** is the person's signed-distance body ([`implicit::Body`]) plus fine surface
//!   detail ([`implicit::Detail`]: noise bumps and cloth-like wrinkle bands, a few millimetres
//!   high, 1-3 cm across) that a control mesh of about a thousand triangles cannot represent but a
//!   displacement map can, meshed by marching tetrahedra ([`mesher`]) at the cell size that
//!   gives about `scan_triangles` triangles.
//! - The **generic** model has the same layout with other proportions and no detail, meshed
//!   coarsely and simplified by plain QEM; its humanoid **skeleton** sits at its pieces' joints,
//!   its **weights** come from bone heat, and a procedural **walk** cycle animates it.
//!
//! Everything is deterministic: the same options give the same output, bit for bit, whatever
//! the thread count.

pub mod implicit;
pub mod mesher;

use std::time::Instant;

use glam::{DQuat, DVec3};

use crate::error::{Error, Result};
use crate::mesh::{Mesh, topology};
use crate::simplify::{SimplifyOptions, injective};
use crate::skin::{Clip, HeatOptions, HeatReport, Joint, Rigid, Skeleton, SkinWeights, bone_heat};

use implicit::{Body, Detail, Proportions};
use mesher::{Cull, mesh_implicit_culled};

#[derive(Clone, Debug)]
pub struct DemoOptions {
    /// Approximate triangle count of the scan (the result is within a few per cent).
    pub scan_triangles: usize,
}

impl Default for DemoOptions {
    fn default() -> Self {
        DemoOptions { scan_triangles: 300_000 }
    }
}

pub struct DemoCharacter {
    /// The detailed "scan": closed, manifold, one component, genus 0, about `scan_triangles`.
    pub scan: Mesh,
    /// The generic low-resolution model of the character's class: closed, manifold, genus 0.
    pub generic: Mesh,
    /// Humanoid skeleton whose bind pose matches `generic`.
    pub skeleton: Skeleton,
    /// One entry per `generic` vertex.
    pub weights: SkinWeights,
    /// A looping walk cycle on `skeleton`: 31 frames at 30 fps, the last equal to the first.
    pub walk: Clip,
    pub report: DemoReport,
}

impl DemoCharacter {
    /// The generic model as a skinned template: a .glb of `generic` with `skeleton`, `weights`
    /// and the `walk` clip, `asset.generator` = `generator`.
    pub fn generic_glb(&self, generator: &str) -> Result<Vec<u8>> {
        crate::skin::write_glb(&crate::skin::GltfExport {
            skeleton: Some(&self.skeleton),
            meshes: vec![crate::skin::ExportMesh {
                name: "generic",
                mesh: &self.generic,
                weights: Some(&self.weights),
                displacement: false,
            }],
            clip: Some(&self.walk),
            displacement: None,
            generator,
            weights: crate::skin::WeightFormat::F32,
        })
    }
}

/// How the demo data was made.
#[derive(Clone, Debug)]
pub struct DemoReport {
    /// Marching-tetrahedra cell sizes, metres.
    pub scan_cell: f64,
    pub generic_cell: f64,
    /// Triangles of the generic model's meshing before simplification.
    pub generic_meshed_triangles: usize,
    /// Largest and RMS detail displacement over the scan's vertices, metres.
    pub detail_max: f64,
    pub detail_rms: f64,
    pub heat: HeatReport,
    /// Wall-clock seconds: scan (calibration and meshing), generic (meshing and simplification),
    /// weights, total.
    pub scan_seconds: f64,
    pub generic_seconds: f64,
    pub weights_seconds: f64,
    pub seconds: f64,
}

/// Seed of the scan's detail.
const DETAIL_SEED: u64 = 0x6c61_7965_726d_6573;
/// Generic model: meshing cell and simplified triangle count.
const GENERIC_CELL: f64 = 0.015;
const GENERIC_TRIANGLES: usize = 2_500;
/// Calibration meshing cell of the scan.
const CALIBRATION_CELL: f64 = 0.03;
/// Walk cycle: frames per second and frames per cycle.
const WALK_FPS: usize = 30;
const WALK_FRAMES: usize = 30;

/// The scanned person's shape: its body and its detail.
pub struct ScanShape {
    pub body: Body,
    pub detail: Detail,
}

impl ScanShape {
    pub fn new() -> ScanShape {
        let body = Body::new(&Proportions::scanned());
        let detail = Detail::new(&body, DETAIL_SEED);
        ScanShape { body, detail }
    }

    /// Signed-distance bound of the scanned surface (negative inside).
    pub fn distance(&self, p: DVec3) -> f64 {
        self.body.distance(p) - self.detail.displacement(p)
    }

    /// The scan meshed at cell size `cell`.
    pub fn mesh(&self, cell: f64) -> Result<Mesh> {
        let f = |p: DVec3| self.distance(p);
        let body = |p: DVec3| self.body.distance(p);
        let cull = Cull { distance: &body, lipschitz: 1.0, slack: Detail::max_amplitude() };
        let (min, max) = self.body.bounds(0.02);
        mesh_implicit_culled(&f, &cull, min, max, cell)
    }
}

impl Default for ScanShape {
    fn default() -> Self {
        ScanShape::new()
    }
}

/// The scan: meshed once coarsely to measure triangles per area, then at the cell size that
/// gives about `triangles` (the count goes as 1 / cell^2). Returns the mesh and its cell size.
pub fn scan(triangles: usize) -> Result<(Mesh, f64)> {
    // Below about 20K triangles the cells get as wide as the wrists.
    if !(20_000..=50_000_000).contains(&triangles) {
        return Err(Error::InvalidArgument(format!(
            "scan_triangles must be in 20000..=50000000, got {triangles}"
        )));
    }
    let shape = ScanShape::new();
    let coarse = shape.mesh(CALIBRATION_CELL)?;
    let cell = CALIBRATION_CELL * (coarse.triangle_count() as f64 / triangles as f64).sqrt();
    Ok((shape.mesh(cell)?, cell))
}

/// The generic model: its body meshed at `GENERIC_CELL`, simplified by plain QEM. Returns the
/// body, the mesh and the meshing's triangle count.
pub fn generic() -> Result<(Body, Mesh, usize)> {
    let body = Body::new(&Proportions::generic());
    let f = |p: DVec3| body.distance(p);
    let cull = Cull { distance: &f, lipschitz: 1.0, slack: 0.0 };
    let (min, max) = body.bounds(0.02);
    let fine = mesh_implicit_culled(&f, &cull, min, max, GENERIC_CELL)?;
    let options = SimplifyOptions {
        target_triangles: Some(GENERIC_TRIANGLES),
        injective: false,
        metro: None,
        fold_samples: 0,
        ..SimplifyOptions::default()
    };
    let (mesh, _, _) = injective(&fine, &options, None)?;
    Ok((body, mesh, fine.triangle_count()))
}

/// The generic body's skeleton: its joints with identity bind rotations, the offsets in the
/// translations.
pub fn skeleton(body: &Body) -> Result<Skeleton> {
    let joints = body
        .joints
        .iter()
        .map(|j| {
            let offset = match j.parent {
                Some(p) => j.position - body.joints[p].position,
                None => j.position,
            };
            Joint { name: j.name.to_string(), parent: j.parent, bind: Rigid::new(DQuat::IDENTITY, offset) }
        })
        .collect();
    Skeleton::new(joints)
}

/// A walk cycle in place: 1 s, 31 frames at 30 fps, frame 30 equal to frame 0. The hips bob
/// (vertically only) and turn a little, the thighs swing ±25 degrees, the knees bend 0..50
/// degrees, the arms swing against the legs and the chest counter-turns.
pub fn walk(skeleton: &Skeleton) -> Result<Clip> {
    let find = |name: &str| {
        skeleton
            .find(name)
            .ok_or_else(|| Error::InvalidArgument(format!("the walk needs a joint named '{name}'")))
    };
    let hips = find("hips")?;
    let chest = find("chest")?;
    let legs = [
        (find("left_hip")?, find("left_knee")?, find("left_ankle")?, 0.0),
        (find("right_hip")?, find("right_knee")?, find("right_ankle")?, std::f64::consts::PI),
    ];
    let arms = [
        (find("left_shoulder")?, find("left_elbow")?, 0.0),
        (find("right_shoulder")?, find("right_elbow")?, std::f64::consts::PI),
    ];
    let bind = skeleton.bind_pose();
    let about_x = |degrees: f64| DQuat::from_rotation_x(degrees.to_radians());
    let about_y = |degrees: f64| DQuat::from_rotation_y(degrees.to_radians());
    let mut frames = Vec::with_capacity(WALK_FRAMES + 1);
    for f in 0..=WALK_FRAMES {
        // The phase of frame 30 is that of frame 0 exactly, so the loop closes bit for bit.
        let phase = std::f64::consts::TAU * (f % WALK_FRAMES) as f64 / WALK_FRAMES as f64;
        let mut pose = bind.clone();
        // Lowest at each heel strike (twice a cycle), in place: only y changes.
        pose.translations[hips].y += 0.015 * (2.0 * phase).cos() - 0.015;
        pose.rotations[hips] = about_y(5.0 * phase.sin());
        pose.rotations[chest] = about_y(-7.0 * phase.sin());
        for &(hip, knee, ankle, offset) in &legs {
            let p = phase + offset;
            // Negative about x swings the leg forward; the knee bends most mid-swing (p = 0).
            let swing = -25.0 * p.sin();
            let bend = 50.0 * (0.5 * (1.0 + p.cos())).powi(2);
            pose.rotations[hip] = about_x(swing);
            pose.rotations[knee] = about_x(bend);
            // The foot stays near level: the ankle undoes part of thigh and knee.
            pose.rotations[ankle] = about_x(-0.5 * (swing + bend));
        }
        for &(shoulder, elbow, offset) in &arms {
            let p = phase + offset;
            // Against the leg of the same side; the forearm bends forward more on the forward swing.
            pose.rotations[shoulder] = about_x(20.0 * p.sin());
            pose.rotations[elbow] = about_x(-12.0 - 8.0 * (1.0 - p.sin()));
        }
        frames.push(pose);
    }
    let clip = Clip { name: "walk".into(), frame_time: 1.0 / WALK_FPS as f64, frames };
    clip.check(skeleton)?;
    Ok(clip)
}

/// Checks that a demo mesh is one closed, manifold, genus-0 surface.
fn check_sphere_like(mesh: &Mesh, what: &str) -> Result<()> {
    let t = topology(mesh);
    let ok = t.components == 1
        && t.closed_components == 1
        && t.non_manifold_edges == 0
        && t.non_manifold_vertices == 0
        && t.consistently_oriented
        && t.genus == Some(0);
    if ok {
        Ok(())
    } else {
        Err(Error::NotManifold(format!(
            "the demo {what} is not one closed genus-0 surface: {} components, {} boundary edges, {} non-manifold edges, {} non-manifold vertices, genus {:?}",
            t.components, t.boundary_edges, t.non_manifold_edges, t.non_manifold_vertices, t.genus
        )))
    }
}

/// The demo character: scan, generic model, skeleton, weights and walk.
pub fn character(options: &DemoOptions) -> Result<DemoCharacter> {
    let start = Instant::now();
    let (scan, scan_cell) = scan(options.scan_triangles)?;
    let scan_seconds = start.elapsed().as_secs_f64();
    check_sphere_like(&scan, "scan")?;
    let t = Instant::now();
    let (body, generic, generic_meshed_triangles) = generic()?;
    check_sphere_like(&generic, "generic model")?;
    let generic_seconds = t.elapsed().as_secs_f64();
    let skeleton = skeleton(&body)?;
    let t = Instant::now();
    let (weights, heat) = bone_heat(&generic, &skeleton, &HeatOptions::default())?;
    let weights_seconds = t.elapsed().as_secs_f64();
    let walk = walk(&skeleton)?;
    let detail = ScanShape::new().detail;
    let d: Vec<f64> = scan.positions().iter().map(|p| detail.displacement(p.as_dvec3())).collect();
    let detail_max = d.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let detail_rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    let report = DemoReport {
        scan_cell,
        generic_cell: GENERIC_CELL,
        generic_meshed_triangles,
        detail_max,
        detail_rms,
        heat,
        scan_seconds,
        generic_seconds,
        weights_seconds,
        seconds: start.elapsed().as_secs_f64(),
    };
    Ok(DemoCharacter { scan, generic, skeleton, weights, walk, report })
}

#[cfg(test)]
mod tests;
