//! lm_visual_hull: the visual hull of calibrated silhouettes (paper section 4, docs/hull.md)
//! through the C ABI. Cameras (LmCamera, OpenCV's K, R, t and distortion) and 8-bit masks
//! (LmImage, caller-owned buffers with a row stride) in, a closed, manifold, outward-oriented
//! LmMesh and an LmHullReport out.

use std::ffi::c_void;

use super::args::{alloc, require_aligned, require_out, write_out};
use super::guard::entry;
use super::handle;
use super::mesh::LmMesh;
use super::options::{Versioned, c_option_error, read_options, report_size, write_report};
use super::status::{FfiError, LmStatus};
use super::{CProgress, LmProgressFn};
use crate::hull::{Camera, HullOptions, HullReport, OutsideRule, Silhouette};
use crate::progress::Progress;

/// LmHullOptions.outside: a point that projects outside a view's image, or lies behind its
/// camera, is kept by that view (it has no evidence there; conservative, the default).
pub const LM_HULL_OUTSIDE_KEEP: u32 = 0;
/// LmHullOptions.outside: outside a view's image is background; the view carves it.
pub const LM_HULL_OUTSIDE_CARVE: u32 = 1;

/// One calibrated view in OpenCV's convention: a world point X is at camera coordinates
/// c = R X + t, the camera looks along +z, and the pixel is K (x, y, 1) with (x, y) =
/// (c.x / c.z, c.y / c.z) after the distortion; pixel (0, 0) is the centre of the top-left
/// pixel. Checked per view: finite entries; K upper triangular with last row 0 0 1, focal
/// lengths > 0, the principal point inside the image; R orthonormal (to 1e-6) with det +1.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct LmCamera {
    /// sizeof(LmCamera); every element of a cameras array has the same size.
    pub size: u32,
    /// Reserved; must be 0.
    pub reserved0: u32,
    /// Intrinsics, row-major: fx, s, cx, 0, fy, cy, 0, 0, 1.
    pub k: [f64; 9],
    /// World-to-camera rotation, row-major.
    pub r: [f64; 9],
    /// World-to-camera translation.
    pub t: [f64; 3],
    /// OpenCV's k1, k2, p1, p2, k3; all 0 for none.
    pub distortion: [f64; 5],
}

unsafe impl Versioned for LmCamera {
    const MIN_SIZE: usize = std::mem::size_of::<LmCamera>();
}

/// A silhouette: `height` rows of `width` 8-bit mask values, row 0 at the top, rows
/// `stride_bytes` apart (0 = packed, i.e. `width`). A pixel is foreground when its value
/// exceeds LmHullOptions.mask_threshold (default 0: any non-zero value). Borrowed for the call
/// and not modified.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct LmImage {
    /// sizeof(LmImage); every element of a silhouettes array has the same size.
    pub size: u32,
    pub width: u32,
    pub height: u32,
    /// Reserved; must be 0.
    pub reserved0: u32,
    pub stride_bytes: usize,
    pub pixels: *const u8,
}

unsafe impl Versioned for LmImage {
    const MIN_SIZE: usize = std::mem::size_of::<LmImage>();
}

/// Options for lm_visual_hull. Initialise with lm_hull_options_default().
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct LmHullOptions {
    /// sizeof(LmHullOptions); set by lm_hull_options_default().
    pub size: u32,
    /// Voxel cells along the longest side of the region; 8..=2048, default 256.
    pub resolution: u32,
    /// LM_HULL_OUTSIDE_KEEP (default) or LM_HULL_OUTSIDE_CARVE.
    pub outside: u32,
    /// Laplacian smoothing rounds that never leave the hull; 0 (default) = none, at most 1000.
    pub smoothing_iterations: u32,
    /// Worker threads; 0 (default) = all cores. Results do not depend on it.
    pub num_threads: u32,
    /// A mask value above this is foreground; 0..=254, default 0.
    pub mask_threshold: u32,
    /// 1: carve the box `bounds`; 0 (default): the region every view sees its silhouette in.
    pub use_bounds: u32,
    /// Reserved; must be 0.
    pub reserved0: u32,
    /// xmin, ymin, zmin, xmax, ymax, zmax (with use_bounds = 1): finite, min < max.
    pub bounds: [f64; 6],
}

unsafe impl Versioned for LmHullOptions {
    const MIN_SIZE: usize = std::mem::size_of::<LmHullOptions>();
}

/// Result of lm_visual_hull. The seconds_* fields are measured times: the only fields that vary
/// between runs.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmHullReport {
    /// Set to sizeof(LmHullReport) before the call.
    pub size: u32,
    /// LM_HULL_OUTSIDE_* used.
    pub outside: u32,
    pub views: u64,
    pub resolution: u64,
    /// Voxel centres per axis.
    pub grid: [u64; 3],
    pub voxel_size: f64,
    /// The carved region: xmin, ymin, zmin, xmax, ymax, zmax.
    pub bounds: [f64; 6],
    /// Voxel centres inside the hull.
    pub voxels_occupied: u64,
    /// Octree nodes classified (a leaf is one voxel centre).
    pub voxels_visited: u64,
    /// The hull's vertex and triangle counts.
    pub vertices: u64,
    pub triangles: u64,
    /// Foreground pixels over all silhouettes.
    pub silhouette_pixels: u64,
    /// The hull's rendered projection against each silhouette (intersection over union of the
    /// pixels): the smallest and the mean over the views.
    pub min_reprojection_iou: f64,
    pub mean_reprojection_iou: f64,
    /// Seconds of the carving, the surface (and smoothing), the reprojection, the whole call.
    pub seconds_carve: f64,
    pub seconds_surface: f64,
    pub seconds_reprojection: f64,
    pub seconds_total: f64,
}

unsafe impl Versioned for LmHullReport {
    const MIN_SIZE: usize = std::mem::size_of::<LmHullReport>();
}

/// Default options: resolution 256, LM_HULL_OUTSIDE_KEEP, no smoothing, all cores, mask
/// threshold 0 (non-zero is foreground), the region every view sees.
#[unsafe(no_mangle)]
pub extern "C" fn lm_hull_options_default() -> LmHullOptions {
    let d = HullOptions::default();
    LmHullOptions {
        size: std::mem::size_of::<LmHullOptions>() as u32,
        resolution: d.resolution,
        outside: LM_HULL_OUTSIDE_KEEP,
        smoothing_iterations: d.smoothing_iterations,
        num_threads: 0,
        mask_threshold: 0,
        use_bounds: 0,
        reserved0: 0,
        bounds: [0.0; 6],
    }
}

/// The core options and the mask threshold from C.
///
/// # Safety
/// As for `read_options`.
unsafe fn read_hull_options(ptr: *const LmHullOptions) -> Result<(HullOptions, u8), FfiError> {
    let o = unsafe { read_options(ptr, lm_hull_options_default(), "options")? };
    if o.reserved0 != 0 {
        return Err(FfiError::invalid(format!("options->reserved0 ({}) must be 0", o.reserved0)));
    }
    let outside = match o.outside {
        LM_HULL_OUTSIDE_KEEP => OutsideRule::Keep,
        LM_HULL_OUTSIDE_CARVE => OutsideRule::Carve,
        n => {
            return Err(FfiError::invalid(format!(
                "options->outside is {n}: must be LM_HULL_OUTSIDE_KEEP (0) or LM_HULL_OUTSIDE_CARVE (1)"
            )));
        }
    };
    let bounds = match o.use_bounds {
        0 => None,
        1 => Some(o.bounds),
        n => return Err(FfiError::invalid(format!("options->use_bounds is {n}: must be 0 or 1"))),
    };
    let threshold = u8::try_from(o.mask_threshold).ok().filter(|&t| t < 255).ok_or_else(|| {
        FfiError::invalid(format!("options->mask_threshold is {}: must be 0..=254", o.mask_threshold))
    })?;
    let core = HullOptions {
        resolution: o.resolution,
        bounds,
        outside,
        smoothing_iterations: o.smoothing_iterations,
        num_threads: o.num_threads as usize,
    };
    core.validate().map_err(|e| c_option_error(&e, &[]))?;
    Ok((core, threshold))
}

/// Reads element `i` of a caller's array of size-prefixed structs, whose stride is the first
/// element's `size` (checked by `read_options` against the versions we know).
///
/// # Safety
/// `base` must point to `count` structs of the first element's size.
unsafe fn read_element<T: Versioned>(
    base: *const T,
    i: usize,
    stride: usize,
    defaults: T,
    name: &str,
) -> Result<T, FfiError> {
    let at = unsafe { (base as *const u8).add(i * stride) } as *const T;
    let size = unsafe { (at as *const u32).read_unaligned() } as usize;
    if size != stride {
        return Err(FfiError::invalid(format!(
            "{name}[{i}].size is {size} but {name}[0].size is {stride}: every element must have the same size"
        )));
    }
    unsafe { read_options(at, defaults, &format!("{name}[{i}]")) }
}

/// # Safety
/// `cameras` must point to `count` LmCamera structs.
unsafe fn read_cameras(cameras: *const LmCamera, count: usize) -> Result<Vec<Camera>, FfiError> {
    let stride = unsafe { (cameras as *const u32).read_unaligned() } as usize;
    let zero =
        LmCamera { size: 0, reserved0: 0, k: [0.0; 9], r: [0.0; 9], t: [0.0; 3], distortion: [0.0; 5] };
    let mut out = alloc(count, "cameras")?;
    for i in 0..count {
        let c = unsafe { read_element(cameras, i, stride, zero, "cameras")? };
        if c.reserved0 != 0 {
            return Err(FfiError::invalid(format!("cameras[{i}].reserved0 ({}) must be 0", c.reserved0)));
        }
        let m = |a: [f64; 9]| -> [[f64; 3]; 3] {
            std::array::from_fn(|r| std::array::from_fn(|col| a[3 * r + col]))
        };
        out.push(Camera { k: m(c.k), r: m(c.r), t: c.t, distortion: c.distortion });
    }
    Ok(out)
}

/// The masks copied out of the caller's buffers (foreground = value > threshold).
///
/// # Safety
/// `images` must point to `count` LmImage structs whose pixel buffers hold `height` rows of
/// `stride_bytes` (the last row `width` bytes).
unsafe fn read_silhouettes(
    images: *const LmImage,
    count: usize,
    threshold: u8,
) -> Result<Vec<Silhouette>, FfiError> {
    let stride = unsafe { (images as *const u32).read_unaligned() } as usize;
    let zero =
        LmImage { size: 0, width: 0, height: 0, reserved0: 0, stride_bytes: 0, pixels: std::ptr::null() };
    let mut out = alloc(count, "silhouettes")?;
    for i in 0..count {
        let s = unsafe { read_element(images, i, stride, zero, "silhouettes")? };
        let name = format!("silhouettes[{i}]");
        if s.reserved0 != 0 {
            return Err(FfiError::invalid(format!("{name}.reserved0 ({}) must be 0", s.reserved0)));
        }
        let (w, h) = (s.width as usize, s.height as usize);
        if w == 0 || h == 0 {
            return Err(FfiError::invalid(format!("{name} is {w} x {h}: both must be > 0")));
        }
        let row = if s.stride_bytes == 0 { w } else { s.stride_bytes };
        if row < w {
            return Err(FfiError::invalid(format!(
                "{name}.stride_bytes {} is smaller than its width {w}",
                s.stride_bytes
            )));
        }
        let pixels = w
            .checked_mul(h)
            .filter(|&n| n as u64 <= crate::hull::rig::MAX_IMAGE_PIXELS && row.checked_mul(h).is_some())
            .ok_or_else(|| {
                FfiError::invalid(format!(
                    "{name} is {w} x {h}: more than {} pixels",
                    crate::hull::rig::MAX_IMAGE_PIXELS
                ))
            })?;
        if s.pixels.is_null() {
            return Err(FfiError::null(&format!("{name}.pixels")));
        }
        let mut mask: Vec<u8> = alloc(pixels, &name)?;
        for y in 0..h {
            // SAFETY: row y of the caller's buffer (contract above).
            let line = unsafe { std::slice::from_raw_parts(s.pixels.add(y * row), w) };
            mask.extend(line.iter().map(|&v| u8::from(v > threshold)));
        }
        out.push(Silhouette { width: s.width, height: s.height, mask });
    }
    Ok(out)
}

fn c_report(r: &HullReport) -> LmHullReport {
    let n = r.per_view.len().max(1) as f64;
    LmHullReport {
        size: 0,
        outside: match r.outside {
            OutsideRule::Keep => LM_HULL_OUTSIDE_KEEP,
            OutsideRule::Carve => LM_HULL_OUTSIDE_CARVE,
        },
        views: r.views as u64,
        resolution: r.resolution as u64,
        grid: r.grid.map(|g| g as u64),
        voxel_size: r.voxel_size,
        bounds: r.bounds,
        voxels_occupied: r.voxels_occupied,
        voxels_visited: r.voxels_visited,
        vertices: r.vertices as u64,
        triangles: r.triangles as u64,
        silhouette_pixels: r.per_view.iter().map(|v| v.silhouette_pixels).sum(),
        min_reprojection_iou: r.per_view.iter().map(|v| v.reprojection_iou).fold(1.0, f64::min),
        mean_reprojection_iou: r.per_view.iter().map(|v| v.reprojection_iou).sum::<f64>() / n,
        seconds_carve: r.carve_seconds,
        seconds_surface: r.surface_seconds,
        seconds_reprojection: r.reprojection_seconds,
        seconds_total: r.seconds,
    }
}

/// The visual hull of `view_count` calibrated silhouettes (docs/hull.md): conservative carving
/// on an adaptive octree at options->resolution cells along the longest side of the region
/// (options->bounds, or the region every view sees its silhouette in), then marching
/// tetrahedra with every vertex placed on the silhouette boundaries. The mesh is closed,
/// manifold and outward oriented; it contains every point that projects into every silhouette.
///
/// - `cameras`, `silhouettes`: `view_count` each (view i is cameras[i] with silhouettes[i]);
///   borrowed for the call, not modified. At least 2 views; each camera valid for its image
///   (see LmCamera), each silhouette with a foreground pixel. Errors name the view
///   ("views[i]: K is singular ...", "views[i]: the silhouette is empty ...").
/// - `options`: from lm_hull_options_default(), or NULL for the defaults.
/// - `progress`, `user`: optional progress callback (NULL = none) and its argument; a non-zero
///   return cancels.
/// - `out_hull`: required; receives the hull (free with lm_mesh_destroy).
/// - `out_report`: may be NULL; else set its `size` first.
///
/// Outputs are written only on success; on failure or cancel *out_hull and *out_report are
/// untouched. Deterministic: bit-identical outputs for any num_threads (the report's seconds_*
/// aside).
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT (cameras, silhouettes, a pixels pointer, out_hull),
/// _INVALID_ARGUMENT (fewer than 2 views, a camera or silhouette as above, a size of 0 or a
/// stride smaller than the width, options out of range, reserved fields, struct sizes, views
/// that no region is common to), _UNSUPPORTED (structs from a newer header), _CANCELLED,
/// _OUT_OF_MEMORY, _INTERNAL. Thread-safe; reentrant.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_visual_hull(
    cameras: *const LmCamera,
    silhouettes: *const LmImage,
    view_count: usize,
    options: *const LmHullOptions,
    progress: LmProgressFn,
    user: *mut c_void,
    out_hull: *mut *mut LmMesh,
    out_report: *mut LmHullReport,
) -> LmStatus {
    entry("lm_visual_hull", || {
        if cameras.is_null() {
            return Err(FfiError::null("cameras"));
        }
        if silhouettes.is_null() {
            return Err(FfiError::null("silhouettes"));
        }
        require_out(out_hull, "out_hull")?;
        require_aligned(out_hull, "out_hull")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        let (core, threshold) = unsafe { read_hull_options(options)? };
        if view_count < 2 {
            return Err(FfiError::invalid(format!(
                "a visual hull needs at least 2 views, got view_count {view_count}"
            )));
        }
        if view_count > u16::MAX as usize {
            return Err(FfiError::invalid(format!("view_count {view_count} exceeds {}", u16::MAX)));
        }
        let cams = unsafe { read_cameras(cameras, view_count)? };
        let sils = unsafe { read_silhouettes(silhouettes, view_count, threshold)? };
        let progress = CProgress::new(progress, user);
        let (hull, report) =
            crate::hull::visual_hull(&cams, &sils, &core, progress.as_ref().map(|p| p as &dyn Progress))?;
        let c = c_report(&report);
        // Outputs last, once nothing can fail.
        unsafe { write_out(out_hull, handle::into_raw(LmMesh { mesh: hull })) };
        unsafe { write_report(out_report, size, c) };
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_mirror_the_core() {
        let o = lm_hull_options_default();
        let d = HullOptions::default();
        assert_eq!(o.size as usize, std::mem::size_of::<LmHullOptions>());
        assert_eq!(o.resolution, d.resolution);
        assert_eq!(o.smoothing_iterations, d.smoothing_iterations);
        assert_eq!((o.outside, o.use_bounds, o.mask_threshold), (LM_HULL_OUTSIDE_KEEP, 0, 0));
        let (core, threshold) = unsafe { read_hull_options(&o) }.unwrap();
        assert_eq!((core, threshold), (d, 0));
    }
}
