//! Multiple-view capture (paper section 4, Figure 13): calibrated silhouettes -> a conservative
//! visual hull -> a closed, manifold, outward-oriented triangle mesh that the template path
//! (pose, fit, skin, animate) takes as its data.
//!
//! - [`camera`]: OpenCV pinhole cameras with optional distortion, or a 3x4 P split into K, R, t.
//! - [`rig`]: the JSON rig file and its PNG silhouettes (docs/hull.md, docs/hull-rig.schema.json).
//! - [`carve`]: conservative carving on an adaptive octree. A node's box of voxel centres is
//!   projected into every view; the pixel rectangle bounding the projection is counted in the
//!   view's summed-area table: no foreground pixel in some view carves the node, all foreground
//!   in every view keeps it whole, else its eight children are visited. A leaf is a voxel centre
//!   and is kept when it projects into every silhouette. Nothing the silhouettes allow is carved.
//! - [`surface`]: marching tetrahedra over the voxel centres (the demo mesher's case table), each
//!   crossing placed on its grid edge by bisection against the silhouettes (the exact hull
//!   boundary to 1/256 of the edge, on its inside), so the mesh is closed, manifold and
//!   consistently oriented by construction; optional Laplacian smoothing whose vertices are never
//!   moved outside the hull.
//!
//! The out-of-image rule ([`OutsideRule`]): a point that projects outside an image, or lies
//! behind its camera, is either kept by that view (it gives no evidence there: the default,
//! conservative) or carved (the view's image is taken as the whole world).

pub mod camera;
pub mod carve;
pub mod rig;
pub mod surface;
pub mod testdata;

#[cfg(test)]
mod tests;

use std::time::Instant;

use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::options::OptionError;
use crate::progress::{Progress, Tracker};

pub use camera::Camera;
pub use rig::{Rig, RigView, read_rig};

/// A binary silhouette, row-major, row 0 at the top; `mask[x + width * y]` is 1 on foreground.
#[derive(Clone, Debug, PartialEq)]
pub struct Silhouette {
    pub width: u32,
    pub height: u32,
    pub mask: Vec<u8>,
}

impl Silhouette {
    pub fn foreground_pixels(&self) -> u64 {
        self.mask.iter().filter(|&&m| m != 0).count() as u64
    }
}

/// What a view says about a point that projects outside its image or lies behind the camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum OutsideRule {
    /// The view cannot see there, so it does not carve (conservative; the default).
    #[default]
    Keep,
    /// Outside the image is background: the view carves it.
    Carve,
}

impl OutsideRule {
    pub fn name(self) -> &'static str {
        match self {
            OutsideRule::Keep => "keep",
            OutsideRule::Carve => "carve",
        }
    }
}

/// Largest `resolution` accepted (cells along the longest side of the bounds).
pub const MAX_RESOLUTION: u32 = 2048;
/// Largest smoothing iteration count accepted.
pub const MAX_SMOOTHING: u32 = 1000;

#[derive(Clone, Debug, PartialEq)]
pub struct HullOptions {
    /// Voxel cells along the longest side of the bounds; 8..=MAX_RESOLUTION, default 256.
    pub resolution: u32,
    /// [xmin, ymin, zmin, xmax, ymax, zmax]; None = the region every view sees its silhouette
    /// in (the bounding box of the intersection of the silhouettes' bounding pyramids).
    pub bounds: Option<[f64; 6]>,
    pub outside: OutsideRule,
    /// Laplacian smoothing rounds (0 = none); vertices never move outside the hull.
    pub smoothing_iterations: u32,
    /// Worker threads, 0 = all cores. Results do not depend on it.
    pub num_threads: usize,
}

impl Default for HullOptions {
    fn default() -> Self {
        HullOptions {
            resolution: 256,
            bounds: None,
            outside: OutsideRule::Keep,
            smoothing_iterations: 0,
            num_threads: 0,
        }
    }
}

impl HullOptions {
    /// The rules of the options, in one place (the C ABI and the CLI only name the fields their
    /// way): `resolution` in 8..=MAX_RESOLUTION, `bounds` (when given) finite with min < max on
    /// every axis, `smoothing_iterations` at most MAX_SMOOTHING, `num_threads` at most
    /// `parallel::MAX_THREADS`.
    pub fn validate(&self) -> std::result::Result<(), OptionError> {
        if !(8..=MAX_RESOLUTION).contains(&self.resolution) {
            return Err(OptionError::value(
                "resolution",
                self.resolution,
                format!(": must be in 8..={MAX_RESOLUTION}"),
            ));
        }
        if let Some(b) = self.bounds
            && (b.iter().any(|v| !v.is_finite()) || (0..3).any(|a| b[a] >= b[a + 3]))
        {
            return Err(OptionError::value(
                "bounds",
                format!("{b:?}"),
                ": must be finite with min < max on every axis",
            ));
        }
        if self.smoothing_iterations > MAX_SMOOTHING {
            return Err(OptionError::value(
                "smoothing_iterations",
                self.smoothing_iterations,
                format!(": at most {MAX_SMOOTHING}"),
            ));
        }
        let most = crate::parallel::MAX_THREADS;
        if self.num_threads > most {
            return Err(OptionError::value("num_threads", self.num_threads, format!(": at most {most}")));
        }
        Ok(())
    }
}

/// Per view: its silhouette's foreground pixels and the hull's projection against it.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewReport {
    pub silhouette_pixels: u64,
    /// |hull projection AND silhouette| / |hull projection OR silhouette|, pixel centres.
    pub reprojection_iou: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct HullReport {
    pub views: usize,
    pub resolution: u32,
    /// Voxel centres per axis.
    pub grid: [usize; 3],
    pub voxel_size: f64,
    /// The carved region, [xmin, ymin, zmin, xmax, ymax, zmax].
    pub bounds: [f64; 6],
    pub outside: OutsideRule,
    /// Voxel centres inside the hull.
    pub voxels_occupied: u64,
    /// Octree nodes classified (a leaf is one voxel centre).
    pub voxels_visited: u64,
    pub vertices: usize,
    pub triangles: usize,
    pub per_view: Vec<ViewReport>,
    pub seconds: f64,
    /// Seconds of the carving (summed-area tables, bounds, octree, labels), of the isosurface
    /// (and smoothing), and of the reprojection measure; `seconds` is the whole call.
    pub carve_seconds: f64,
    pub surface_seconds: f64,
    pub reprojection_seconds: f64,
}

impl HullReport {
    /// Octree nodes classified per second of carving.
    pub fn voxels_visited_per_second(&self) -> f64 {
        self.voxels_visited as f64 / self.carve_seconds.max(1e-9)
    }

    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "vertices": self.vertices,
            "triangles": self.triangles,
            "voxels_occupied": self.voxels_occupied,
            "voxels_visited": self.voxels_visited,
            "voxels_visited_per_second": self.voxels_visited_per_second(),
            "views": self.per_view.iter().map(|v| serde_json::json!({
                "silhouette_pixels": v.silhouette_pixels,
                "reprojection_iou": v.reprojection_iou,
            })).collect::<Vec<_>>(),
            "resolution": self.resolution,
            "grid": self.grid,
            "voxel_size": self.voxel_size,
            "bounds": self.bounds,
            "outside": self.outside.name(),
            "seconds": self.seconds,
            "carve_seconds": self.carve_seconds,
            "surface_seconds": self.surface_seconds,
            "reprojection_seconds": self.reprojection_seconds,
        })
    }
}

/// Checks the views: at least two, one silhouette per camera, each camera valid for its
/// image, each silhouette with foreground. Errors name the view.
pub fn validate_views(cameras: &[Camera], silhouettes: &[Silhouette]) -> Result<()> {
    if cameras.len() != silhouettes.len() {
        return Err(Error::InvalidArgument(format!(
            "{} cameras but {} silhouettes",
            cameras.len(),
            silhouettes.len()
        )));
    }
    if cameras.len() < 2 {
        return Err(Error::InvalidArgument(format!(
            "a visual hull needs at least 2 views, got {}",
            cameras.len()
        )));
    }
    for (v, (c, s)) in cameras.iter().zip(silhouettes).enumerate() {
        let view = |e: Error| Error::InvalidArgument(format!("views[{v}]: {e}"));
        if s.width == 0 || s.height == 0 || s.mask.len() != s.width as usize * s.height as usize {
            return Err(view(Error::InvalidArgument(format!(
                "silhouette of {} x {} has {} mask bytes",
                s.width,
                s.height,
                s.mask.len()
            ))));
        }
        c.validate(s.width, s.height).map_err(view)?;
        if s.foreground_pixels() == 0 {
            return Err(view(Error::InvalidArgument("the silhouette is empty (no foreground pixel)".into())));
        }
    }
    Ok(())
}

/// The visual hull of the silhouettes seen by the cameras, and its report.
pub fn visual_hull(
    cameras: &[Camera],
    silhouettes: &[Silhouette],
    options: &HullOptions,
    progress: Option<&dyn Progress>,
) -> Result<(Mesh, HullReport)> {
    options.validate()?;
    validate_views(cameras, silhouettes)?;
    crate::parallel::with_threads(options.num_threads, || hull_impl(cameras, silhouettes, options, progress))?
}

fn hull_impl(
    cameras: &[Camera],
    silhouettes: &[Silhouette],
    options: &HullOptions,
    progress: Option<&dyn Progress>,
) -> Result<(Mesh, HullReport)> {
    let start = Instant::now();
    let tracker = Tracker::new(progress, 100);
    let views = carve::Views::new(cameras, silhouettes, options.outside)?;
    let bounds = match options.bounds {
        Some(b) => b,
        None => views.common_bounds()?,
    };
    let grid = carve::Grid::new(bounds, options.resolution)?;
    tracker.check()?;
    let carved = carve::carve(&views, &grid, &tracker)?;
    tracker.advance(50)?;
    let carve_seconds = start.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let mut mesh = surface::isosurface(&views, &grid, &carved.labels, &tracker)?;
    if options.smoothing_iterations > 0 {
        mesh = surface::smooth(&views, &grid, &mesh, options.smoothing_iterations)?;
    }
    tracker.advance(30)?;
    let surface_seconds = t1.elapsed().as_secs_f64();
    let t2 = Instant::now();
    let per_view = views.reprojection(&mesh)?;
    let reprojection_seconds = t2.elapsed().as_secs_f64();
    tracker.finish()?;
    let report = HullReport {
        views: cameras.len(),
        resolution: options.resolution,
        grid: grid.n,
        voxel_size: grid.h,
        bounds,
        outside: options.outside,
        voxels_occupied: carved.occupied,
        voxels_visited: carved.visited,
        vertices: mesh.vertex_count(),
        triangles: mesh.triangle_count(),
        per_view,
        seconds: start.elapsed().as_secs_f64(),
        carve_seconds,
        surface_seconds,
        reprojection_seconds,
    };
    Ok((mesh, report))
}
