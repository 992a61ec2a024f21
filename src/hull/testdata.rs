//! Generated multiple-view data: camera rigs around a mesh and its silhouettes rendered with
//! the library's renderer ([`crate::render::silhouette`]).

use glam::DVec3;
use rayon::prelude::*;

use super::{Camera, Silhouette};
use crate::error::Result;
use crate::mesh::Mesh;

/// A camera at `eye` looking at `target` (OpenCV axes: x right, y down, z forward; `up` is the
/// world's up) with focal length `f` pixels and the principal point at the image centre.
pub fn look_at(eye: DVec3, target: DVec3, up: DVec3, f: f64, width: u32, height: u32) -> Camera {
    let z = (target - eye).normalize();
    let x = z.cross(up).normalize();
    let y = z.cross(x);
    let r = [x.to_array(), y.to_array(), z.to_array()];
    let t = [-x.dot(eye), -y.dot(eye), -z.dot(eye)];
    let k = [[f, 0.0, (width as f64 - 1.0) * 0.5], [0.0, f, (height as f64 - 1.0) * 0.5], [0.0, 0.0, 1.0]];
    Camera::new(k, r, t)
}

/// Cameras at (azimuth, elevation) degrees around the mesh's bounding sphere (azimuth 0 looks
/// from +z, the world's up is +y), at the distance where the sphere fills 90 % of the image's
/// smaller side with a 40 degree field of view.
pub fn rig_around(mesh: &Mesh, angles: &[(f64, f64)], width: u32, height: u32) -> Vec<Camera> {
    let (lo, hi) = mesh.bbox();
    let centre = (lo + hi) * 0.5;
    let radius = (hi - lo).length() * 0.5;
    let half_fov = 20f64.to_radians();
    let f = 0.5 * width.min(height) as f64 / half_fov.tan();
    let distance = radius / (0.9 * half_fov).sin();
    angles
        .iter()
        .map(|&(az, el)| {
            let (az, el) = (az.to_radians(), el.to_radians());
            let dir = DVec3::new(az.sin() * el.cos(), el.sin(), az.cos() * el.cos());
            look_at(centre + dir * distance, centre, DVec3::Y, f, width, height)
        })
        .collect()
}

/// The paper's studio (section 4): five cameras in front at different heights and angles and
/// one behind looking down.
pub const PAPER_RIG: [(f64, f64); 6] =
    [(-60.0, 5.0), (-30.0, 20.0), (0.0, -5.0), (30.0, 25.0), (60.0, 10.0), (180.0, 45.0)];

/// `n` cameras on a ring at 10 degrees elevation.
pub fn ring(n: usize) -> Vec<(f64, f64)> {
    (0..n).map(|i| (360.0 * i as f64 / n as f64, 10.0)).collect()
}

/// The silhouettes of `mesh` in each view.
pub fn render_silhouettes(
    mesh: &Mesh,
    cameras: &[Camera],
    width: u32,
    height: u32,
) -> Result<Vec<Silhouette>> {
    cameras
        .par_iter()
        .map(|c| {
            let mask = crate::render::silhouette(mesh, &|p| c.project(p), width, height)?;
            Ok(Silhouette { width, height, mask: mask.into_iter().map(u8::from).collect() })
        })
        .collect()
}
