//! Displacement maps (paper section 2.4, eq 7-9) through the C ABI: LmAtlas (the control mesh's
//! texture atlas: generated, from the mesh's UVs or from per-corner UVs), baking d from a
//! parameterisation into an image over the atlas or into per-face lattice arrays, rebuilding the
//! detailed surface from either at a subdivision level, and the image files (16-bit PNG or
//! 32-bit float EXR, each with a JSON sidecar carrying the mapping and the atlas).

use std::ffi::{c_char, c_void};

use glam::DVec2;

use super::args::{
    alloc, copy_out, read_path, read_vec2s, require_aligned, require_capacity, require_out, write_out,
};
use super::guard::{entry, infallible};
use super::handle;
use super::mesh::LmMesh;
use super::metro::check_threads;
use super::options::{Versioned, c_option_error, read_options, report_size, write_report};
use super::param::LmParam;
use super::status::{FfiError, LM_STATUS_INVALID_ATLAS, LmStatus};
use super::{CProgress, LmProgressFn};
use crate::displacement::image::{DisplacementImage, read_displacement, write_displacement};
use crate::displacement::{
    Atlas, AtlasOptions, AtlasReport, BakeOptions, BakeReport, MAX_LEVEL, bake, bake_faces, bake_image,
    rebuild_faces, rebuild_image, samples_per_face,
};
use crate::mesh::Mesh;
use crate::progress::Progress;

/// Bake mask bit (lm_displacement_bake, lm_displacement_bake_faces): the sample is owned by a
/// control triangle, i.e. baked: every chart and gutter texel, every per-face sample. A mask of
/// 0 is an empty texel (value 0).
pub const LM_BAKE_CHART: u8 = 1;
/// Bake mask bit (with LM_BAKE_CHART): the texel is owned by a chart triangle it lies outside
/// of: the chart's gutter, filled from real data the same way (so that bilinear lookups at
/// chart borders stay correct).
pub const LM_BAKE_GUTTER: u8 = 2;
/// Bake mask bit: d comes from a detail triangle covering the sample (eq 7-9).
pub const LM_BAKE_COVERED: u8 = 4;
/// Bake mask bit: several detail triangles with different d cover the sample (a fold-over);
/// the smallest |d| was kept (ties: the smaller detail triangle). Set together with
/// LM_BAKE_COVERED.
pub const LM_BAKE_FOLD: u8 = 8;
/// Bake mask bit: no detail triangle covers the sample; d is the crossing, nearest the control
/// surface, of the sample's interpolated-normal line with the detail mesh.
pub const LM_BAKE_RAY_FILLED: u8 = 16;
/// Bake mask bit: uncovered and missed by the normal line; d by diffusion (harmonic
/// interpolation from the known neighbouring samples).
pub const LM_BAKE_DIFFUSED: u8 = 32;
const _: () = assert!(
    LM_BAKE_CHART == bake::MASK_CHART
        && LM_BAKE_GUTTER == bake::MASK_GUTTER
        && LM_BAKE_COVERED == bake::MASK_COVERED
        && LM_BAKE_FOLD == bake::MASK_FOLD
        && LM_BAKE_RAY_FILLED == bake::MASK_RAY_FILLED
        && LM_BAKE_DIFFUSED == bake::MASK_DIFFUSED
);

/// Largest subdivision level of lm_displacement_rebuild, _bake_faces and _rebuild_faces
/// (N = 2^6 = 64: 4096 triangles per control triangle).
pub const LM_DISPLACEMENT_MAX_LEVEL: u32 = 6;
/// Largest width or height of a baked or rebuilt displacement image.
pub const LM_DISPLACEMENT_MAX_IMAGE_SIDE: u32 = 32768;
/// Largest width or height lm_atlas_generate and lm_atlas_report accept.
pub const LM_ATLAS_MAX_SIZE: u32 = 32768;
const _: () = assert!(
    LM_DISPLACEMENT_MAX_LEVEL == MAX_LEVEL
        && LM_DISPLACEMENT_MAX_IMAGE_SIDE == bake::MAX_IMAGE_SIDE
        && LM_ATLAS_MAX_SIZE == crate::displacement::atlas::MAX_ATLAS_SIZE
);

/// A texture atlas of a control mesh: three UVs per control triangle, in [0, 1]^2, no two
/// triangles overlapping, grouped into charts (connected groups of triangles sharing UV edges).
///
/// **Texture-space convention** (OBJ, Blender, Maya): u to the right, v up. Images are stored
/// row-major with **row 0 at the top (v = 1)**: texel (x, y) is at index y * width + x and covers
/// pixel coordinates [x, x+1) x [y, y+1), where px = u * width and py = (1 - v) * height; its
/// centre is (x + 0.5, y + 0.5).
///
/// The atlas remembers the control mesh it was made for (vertex count and triangle list):
/// functions taking both require that mesh or a deformed copy of it (same vertex count and
/// triangles, other positions), else LM_STATUS_INVALID_ATLAS.
///
/// Opaque; create with lm_atlas_generate, lm_atlas_from_mesh_uvs, lm_atlas_from_corner_uvs or
/// lm_displacement_read; free with lm_atlas_destroy. Immutable and thread-safe: may be used from
/// many threads at once; independent of the mesh handles it was made from.
pub struct LmAtlas {
    pub(crate) atlas: Atlas,
    /// The vertex count and triangle list of the control mesh the atlas was made for.
    vertex_count: usize,
    triangles: Vec<[u32; 3]>,
}

const _: fn() = || {
    fn send_sync<T: Send + Sync>() {}
    send_sync::<LmAtlas>();
};

impl LmAtlas {
    fn new(atlas: Atlas, control: &Mesh) -> Result<LmAtlas, FfiError> {
        let mut triangles = alloc(control.triangle_count(), "the atlas's triangle list")?;
        triangles.extend_from_slice(control.triangles());
        Ok(LmAtlas { atlas, vertex_count: control.vertex_count(), triangles })
    }

    /// Fails unless `control` has the vertex count and triangle list the atlas was made for.
    fn check_control(&self, control: &Mesh, name: &str) -> Result<(), FfiError> {
        let (v, t) = (control.vertex_count(), control.triangle_count());
        if v != self.vertex_count || t != self.triangles.len() {
            return Err(FfiError::new(
                LM_STATUS_INVALID_ATLAS,
                format!(
                    "{name} has {v} vertices and {t} triangles, but the atlas was made for a mesh of {} vertices and {} triangles",
                    self.vertex_count,
                    self.triangles.len()
                ),
            ));
        }
        if let Some(i) = control.triangles().iter().zip(&self.triangles).position(|(a, b)| a != b) {
            let (a, b) = (control.triangles()[i], self.triangles[i]);
            return Err(FfiError::new(
                LM_STATUS_INVALID_ATLAS,
                format!(
                    "{name} has another topology than the mesh the atlas was made for: triangle {i} is {a:?}, the atlas's mesh has {b:?}"
                ),
            ));
        }
        Ok(())
    }
}

/// Options for lm_atlas_generate. Initialise with lm_atlas_options_default().
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct LmAtlasOptions {
    /// sizeof(LmAtlasOptions); set by lm_atlas_options_default().
    pub size: u32,
    /// Reserved; must be 0.
    pub reserved0: u32,
    /// The image size the atlas is laid out for (its gutters are in texels of this size), each
    /// in [1, LM_ATLAS_MAX_SIZE]; default 2048 x 2048.
    pub width: u32,
    pub height: u32,
    /// Empty texels kept around every chart on every side; finite and >= 0, default 2, and
    /// 2 gutters + 1 texel must fit the image's shorter side. Charts
    /// end up at least 2 gutters + 1 texel apart, and a gutter + half a texel from the border.
    pub gutter_texels: f64,
}

unsafe impl Versioned for LmAtlasOptions {
    const MIN_SIZE: usize = std::mem::size_of::<LmAtlasOptions>();
}

/// Figures of an atlas at an image size (lm_atlas_generate, lm_atlas_report).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmAtlasReport {
    /// Set to sizeof(LmAtlasReport) before the call.
    pub size: u32,
    /// Written as 0.
    pub reserved0: u32,
    /// The image size the figures are for.
    pub width: u32,
    pub height: u32,
    /// Number of charts (lm_atlas_chart_count).
    pub charts: u32,
    /// Written as 0.
    pub reserved1: u32,
    /// Fraction of the image's area covered by the charts' triangles (gutters excluded).
    pub utilisation: f64,
    /// Texel density (texels per unit of surface area) of the sparsest and of the densest
    /// control triangle, relative to the atlas's overall density (total UV area / total surface
    /// area); 1 and 1 for an isometric atlas such as lm_atlas_generate's. Degenerate triangles
    /// (area at most 1e-10 of the surface's) are left out; NaN if every triangle is degenerate.
    pub density_min_ratio: f64,
    pub density_max_ratio: f64,
    /// Smallest distance in texels between two different charts; +infinity with one chart.
    pub min_chart_gap_texels: f64,
}

unsafe impl Versioned for LmAtlasReport {
    const MIN_SIZE: usize = std::mem::size_of::<LmAtlasReport>();
}

/// Options for lm_displacement_bake and lm_displacement_bake_faces. Initialise with
/// lm_bake_options_default().
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct LmBakeOptions {
    /// sizeof(LmBakeOptions); set by lm_bake_options_default().
    pub size: u32,
    /// Reserved; must be 0.
    pub reserved0: u32,
    /// Image bakes: texels around every chart that are baked too (the gutter, LM_BAKE_GUTTER),
    /// in [0, 64]; default 2. Match the atlas's gutter. Ignored by per-face bakes (but still
    /// range-checked).
    pub gutter_texels: f64,
    /// Largest |d| the hole-filling normal line searches, in mesh units; finite and > 0, or 0
    /// (default) for, per control triangle, twice the largest |d| of the detail vertices mapped
    /// around it (capped by the parameterisation's envelope).
    pub max_abs_d: f64,
    /// 1 (default): fill uncovered samples (normal line, then diffusion); 0: leave them at 0
    /// (counted as `unfilled`, mask without LM_BAKE_COVERED). Other values are rejected.
    pub fill_holes: u32,
    /// Most iterations of the diffusion fill (conjugate gradients; stops earlier once
    /// converged); default 2000.
    pub diffusion_iterations: u32,
    /// Worker threads; 0 (default) = all cores. Results do not depend on it.
    pub num_threads: u32,
    /// Reserved; must be 0.
    pub reserved1: u32,
    /// Optional progress callback (NULL = none); non-zero return cancels.
    pub progress: LmProgressFn,
    /// Passed to `progress`.
    pub progress_user: *mut c_void,
}

unsafe impl Versioned for LmBakeOptions {
    const MIN_SIZE: usize = std::mem::size_of::<LmBakeOptions>();
}

/// What a bake did. Sample counts are texels for an image, lattice points for per-face arrays
/// (where a point shared by several faces counts once). For every bake:
/// samples + empty = the image's texel count (per-face: the number of distinct lattice points),
/// covered + filled + unfilled = samples, filled = ray_filled + diffused.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmBakeReport {
    /// Set to sizeof(LmBakeReport) before the call.
    pub size: u32,
    /// Written as 0.
    pub reserved0: u32,
    /// Samples owned by a control triangle (image: chart and gutter texels).
    pub samples: u64,
    /// Of those, in a gutter (LM_BAKE_GUTTER; 0 for per-face arrays).
    pub gutter: u64,
    /// Covered by a detail triangle (LM_BAKE_COVERED).
    pub covered: u64,
    /// Covered more than once with different d: fold-overs (LM_BAKE_FOLD), among `covered`.
    pub fold: u64,
    /// Uncovered samples filled from the normal line (LM_BAKE_RAY_FILLED).
    pub ray_filled: u64,
    /// Uncovered samples filled by diffusion (LM_BAKE_DIFFUSED).
    pub diffused: u64,
    /// ray_filled + diffused.
    pub filled: u64,
    /// Uncovered samples left at 0 (fill_holes = 0).
    pub unfilled: u64,
    /// Image texels outside every chart and gutter: value 0, mask 0 (0 for per-face arrays).
    pub empty: u64,
    /// (detail triangle, control triangle) pairs considered for drawing; of those, the ones
    /// skipped because a vertex could not be expressed in the control triangle's extended
    /// normal-volume within the envelope.
    pub pairs: u64,
    pub pairs_skipped: u64,
    /// Of `pairs`, the ones not drawn because the detail triangle, expressed in the control triangle's
    /// extended normal-volume, would be stretched over more than twice its own size (far from
    /// that triangle, where the extended volume no longer describes the surface); the samples
    /// it would have painted are filled as holes instead.
    pub pairs_distorted: u64,
    /// covered / samples (0 when samples is 0).
    pub coverage_fraction: f64,
    /// Smallest and largest d over the owned samples (0 and 0 when there are none).
    pub min_d: f64,
    pub max_d: f64,
}

unsafe impl Versioned for LmBakeReport {
    const MIN_SIZE: usize = std::mem::size_of::<LmBakeReport>();
}

/// Default atlas options: a 2048 x 2048 image, a gutter of 2 texels.
#[unsafe(no_mangle)]
pub extern "C" fn lm_atlas_options_default() -> LmAtlasOptions {
    let d = AtlasOptions::default();
    LmAtlasOptions {
        size: std::mem::size_of::<LmAtlasOptions>() as u32,
        reserved0: 0,
        width: d.width,
        height: d.height,
        gutter_texels: d.gutter_texels,
    }
}

/// Default bake options: gutter 2 texels, holes filled (normal line, then up to 2000 diffusion
/// iterations), the default hole-filling reach (max_abs_d 0), all cores, no progress.
#[unsafe(no_mangle)]
pub extern "C" fn lm_bake_options_default() -> LmBakeOptions {
    let d = BakeOptions::default();
    LmBakeOptions {
        size: std::mem::size_of::<LmBakeOptions>() as u32,
        reserved0: 0,
        gutter_texels: d.gutter_texels,
        max_abs_d: d.max_abs_d.unwrap_or(0.0),
        fill_holes: d.fill_holes as u32,
        diffusion_iterations: d.diffusion_iterations,
        num_threads: 0,
        reserved1: 0,
        progress: None,
        progress_user: std::ptr::null_mut(),
    }
}

/// # Safety
/// As for `read_options`.
unsafe fn read_atlas_options(ptr: *const LmAtlasOptions) -> Result<AtlasOptions, FfiError> {
    let o = unsafe { read_options(ptr, lm_atlas_options_default(), "options")? };
    if o.reserved0 != 0 {
        return Err(FfiError::invalid(format!("options->reserved0 ({}) must be 0", o.reserved0)));
    }
    let core = AtlasOptions { width: o.width, height: o.height, gutter_texels: o.gutter_texels };
    core.validate().map_err(|e| c_option_error(&e, &[]))?;
    Ok(core)
}

/// Bake options from C: core options, thread count, progress adapter.
///
/// # Safety
/// As for `read_options`.
unsafe fn read_bake_options(
    ptr: *const LmBakeOptions,
) -> Result<(BakeOptions, usize, Option<CProgress>), FfiError> {
    let o = unsafe { read_options(ptr, lm_bake_options_default(), "options")? };
    if o.reserved0 != 0 || o.reserved1 != 0 {
        return Err(FfiError::invalid(format!(
            "options->reserved0 ({}) and options->reserved1 ({}) must be 0",
            o.reserved0, o.reserved1
        )));
    }
    let threads = check_threads(o.num_threads)?;
    if o.fill_holes > 1 {
        return Err(FfiError::invalid(format!("options->fill_holes is {}: must be 0 or 1", o.fill_holes)));
    }
    // 0 (or -0) selects the default.
    let max_abs_d = if o.max_abs_d == 0.0 { None } else { Some(o.max_abs_d) };
    let core = BakeOptions {
        gutter_texels: o.gutter_texels,
        fill_holes: o.fill_holes == 1,
        max_abs_d,
        diffusion_iterations: o.diffusion_iterations,
    };
    core.validate().map_err(|e| c_option_error(&e, &[("max_abs_d", "the default")]))?;
    Ok((core, threads, CProgress::new(o.progress, o.progress_user)))
}

fn c_atlas_report(r: &AtlasReport) -> LmAtlasReport {
    LmAtlasReport {
        size: 0,
        reserved0: 0,
        width: r.width,
        height: r.height,
        charts: r.charts,
        reserved1: 0,
        utilisation: r.utilisation,
        density_min_ratio: r.density_min_ratio,
        density_max_ratio: r.density_max_ratio,
        min_chart_gap_texels: r.min_chart_gap_texels,
    }
}

/// Hands a bake to the caller: its values, its mask unless `out_mask` is NULL, and its report.
///
/// SAFETY: `out_values` (and `out_mask` unless NULL) hold at least `values.len()` entries;
/// `out_report` and `size` are as [`report_size`] returned them.
unsafe fn write_baked(
    (values, mask, report): (&[f32], &[u8], &BakeReport),
    out_values: *mut f32,
    out_mask: *mut u8,
    out_report: *mut LmBakeReport,
    size: Option<usize>,
) {
    unsafe { copy_out(out_values, values) };
    if !out_mask.is_null() {
        unsafe { copy_out(out_mask, mask) };
    }
    unsafe { write_report(out_report, size, c_bake_report(report)) };
}

fn c_bake_report(r: &BakeReport) -> LmBakeReport {
    LmBakeReport {
        size: 0,
        reserved0: 0,
        samples: r.samples,
        gutter: r.gutter,
        covered: r.covered,
        fold: r.fold,
        ray_filled: r.ray_filled,
        diffused: r.diffused,
        filled: r.filled(),
        unfilled: r.unfilled,
        empty: r.empty,
        pairs: r.pairs,
        pairs_skipped: r.pairs_skipped,
        pairs_distorted: r.pairs_distorted,
        coverage_fraction: r.coverage_fraction(),
        min_d: r.min_d,
        max_d: r.max_d,
    }
}

/// Hands a new atlas handle to the caller.
///
/// # Safety
/// `out` checked non-NULL and aligned.
unsafe fn give_atlas(out: *mut *mut LmAtlas, atlas: LmAtlas) {
    unsafe { write_out(out, handle::into_raw(atlas)) };
}

/// The texel count of a width x height image, both in [1, LM_DISPLACEMENT_MAX_IMAGE_SIDE].
fn image_texels(width: u32, height: u32) -> Result<usize, FfiError> {
    let side = 1..=LM_DISPLACEMENT_MAX_IMAGE_SIDE;
    if !side.contains(&width) || !side.contains(&height) {
        return Err(FfiError::invalid(format!(
            "image size {width} x {height} is out of range: width and height must be in [1, {LM_DISPLACEMENT_MAX_IMAGE_SIDE}]"
        )));
    }
    Ok(width as usize * height as usize)
}

fn check_level(level: u32) -> Result<usize, FfiError> {
    if level > LM_DISPLACEMENT_MAX_LEVEL {
        return Err(FfiError::invalid(format!(
            "level {level} is out of range: must be in [0, {LM_DISPLACEMENT_MAX_LEVEL}]"
        )));
    }
    Ok(samples_per_face(level))
}

/// Borrows a caller's input array of `count` values (count > 0).
///
/// # Safety
/// `ptr` must be NULL or point to `count` readable values that outlive the returned slice.
unsafe fn borrow_slice<'a, T>(ptr: *const T, count: usize, name: &str) -> Result<&'a [T], FfiError> {
    if ptr.is_null() {
        return Err(FfiError::null(name));
    }
    require_aligned(ptr as *mut T, name)?;
    if count.checked_mul(std::mem::size_of::<T>()).is_none_or(|b| b > isize::MAX as usize) {
        return Err(FfiError::invalid(format!("{name}: {count} values overflow the address space")));
    }
    // SAFETY: non-NULL, aligned, `count` values per the caller's contract.
    Ok(unsafe { std::slice::from_raw_parts(ptr, count) })
}

/// Generates an isometric atlas for `control`: charts are pieces of the surface unfolded flat
/// across shared edges (so every triangle keeps its 3D shape up to one global scale and the
/// texel density is uniform), grown greedily while nothing overlaps, each within 65 degrees of
/// its mean normal and half the image side, then packed into the image (options->width x
/// options->height) with options->gutter_texels empty texels around each, at the largest scale
/// that packs. Deterministic; single-threaded.
///
/// - `control`: borrowed; may be destroyed right after the call.
/// - `options`: NULL for defaults; else initialised by lm_atlas_options_default().
/// - `out_atlas`: required; receives a new handle on success (free with lm_atlas_destroy).
/// - `out_report`: may be NULL; else set its `size` first. The atlas's figures at the options'
///   image size (as lm_atlas_report).
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (width or height outside [1,
/// LM_ATLAS_MAX_SIZE], gutter negative, not finite or wider than the image, reserved0, options/report size; the
/// charts do not fit the image at that gutter: too many triangles for the size),
/// _UNSUPPORTED (options from a newer header), _OUT_OF_MEMORY, _INTERNAL. Outputs are written
/// only on success. Thread-safe; reentrant.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_atlas_generate(
    control: *const LmMesh,
    options: *const LmAtlasOptions,
    out_atlas: *mut *mut LmAtlas,
    out_report: *mut LmAtlasReport,
) -> LmStatus {
    entry("lm_atlas_generate", || {
        let control = unsafe { handle::borrow(control, "control")? };
        let core = unsafe { read_atlas_options(options)? };
        require_out(out_atlas, "out_atlas")?;
        require_aligned(out_atlas, "out_atlas")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        let (atlas, report) = Atlas::generate(&control.mesh, &core)?;
        let atlas = LmAtlas::new(atlas, &control.mesh)?;
        unsafe { give_atlas(out_atlas, atlas) };
        unsafe { write_report(out_report, size, c_atlas_report(&report)) };
        Ok(())
    })
}

/// The atlas of the control mesh's own per-vertex UVs (lm_mesh_create_with_attributes, or a
/// loaded OBJ's), validated as lm_atlas_from_corner_uvs does. A vertex has one UV, so a chart
/// seam needs split vertices in the mesh.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ATLAS (the mesh has no UVs, or they fail the
/// validation; the message names the triangle), _OUT_OF_MEMORY, _INTERNAL. `*out_atlas` is
/// written only on success. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_atlas_from_mesh_uvs(
    control: *const LmMesh,
    out_atlas: *mut *mut LmAtlas,
) -> LmStatus {
    entry("lm_atlas_from_mesh_uvs", || {
        let control = unsafe { handle::borrow(control, "control")? };
        require_out(out_atlas, "out_atlas")?;
        require_aligned(out_atlas, "out_atlas")?;
        let atlas = LmAtlas::new(Atlas::from_mesh_uvs(&control.mesh)?, &control.mesh)?;
        unsafe { give_atlas(out_atlas, atlas) };
        Ok(())
    })
}

/// An atlas from per-corner UVs: `uvs` holds 6 floats per control triangle, u0 v0 u1 v1 u2 v2
/// for its corners in order (as lm_mesh_copy_triangles lists them), in the texture-space
/// convention of LmAtlas; copied.
///
/// Validation: `triangle_count` equals lm_mesh_triangle_count(control); every coordinate is in
/// [0, 1] (NaN is not); every UV triangle is non-degenerate (|signed area| > 1e-14 of the unit
/// square); no two triangles overlap (interiors intersecting deeper than 2^-23: sharing an edge
/// or a corner, or touching, is fine). Charts are the connected groups of triangles sharing a UV
/// edge (the same two mesh vertices with identical UVs), numbered in the order of their smallest
/// triangle; a chart may be mirrored, but two triangles sharing a UV edge must lie on opposite
/// sides of it.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT (control, uvs, out_atlas), _INVALID_ARGUMENT (uvs not
/// 4-byte aligned), _INVALID_ATLAS (wrong triangle_count, a coordinate outside [0, 1] or NaN, a
/// degenerate, overlapping or folded triangle; the message names the triangles),
/// _OUT_OF_MEMORY, _INTERNAL. `*out_atlas` is written only on success. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_atlas_from_corner_uvs(
    control: *const LmMesh,
    uvs: *const f32,
    triangle_count: usize,
    out_atlas: *mut *mut LmAtlas,
) -> LmStatus {
    entry("lm_atlas_from_corner_uvs", || {
        let control = unsafe { handle::borrow(control, "control")? };
        require_out(out_atlas, "out_atlas")?;
        require_aligned(out_atlas, "out_atlas")?;
        let t = control.mesh.triangle_count();
        if triangle_count != t {
            return Err(FfiError::new(
                LM_STATUS_INVALID_ATLAS,
                format!("triangle_count is {triangle_count} but the control mesh has {t} triangles"),
            ));
        }
        let flat = unsafe { read_vec2s(uvs, 3 * t, 0, "uvs")? };
        let mut corners: Vec<[DVec2; 3]> = alloc(t, "uvs")?;
        corners.extend(flat.chunks_exact(3).map(|c| [0, 1, 2].map(|k| c[k].as_dvec2())));
        drop(flat);
        let atlas = LmAtlas::new(Atlas::from_corner_uvs(&control.mesh, corners)?, &control.mesh)?;
        unsafe { give_atlas(out_atlas, atlas) };
        Ok(())
    })
}

/// Releases an atlas. NULL is a no-op. Must not be called twice on the same handle, nor while
/// another thread uses it.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_atlas_destroy(atlas: *mut LmAtlas) {
    infallible((), || unsafe { handle::destroy(atlas) })
}

/// Number of triangles the atlas has UVs for: the control mesh's triangle count (0 for NULL).
/// Thread-safe.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_atlas_triangle_count(atlas: *const LmAtlas) -> usize {
    infallible(0, || unsafe { atlas.as_ref() }.map_or(0, |a| a.atlas.triangle_count()))
}

/// Number of charts (0 for NULL); chart ids are 0 .. count-1. Thread-safe.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_atlas_chart_count(atlas: *const LmAtlas) -> u32 {
    infallible(0, || unsafe { atlas.as_ref() }.map_or(0, |a| a.atlas.chart_count()))
}

/// Fills `out_report` (required; set its `size` first) with the atlas's figures at a `width` x
/// `height` image. `control` is the mesh the atlas was made for, or a deformed copy of it (the
/// density ratios are measured on its positions).
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (width or height outside [1,
/// LM_ATLAS_MAX_SIZE], report size), _INVALID_ATLAS (`control` is not the atlas's mesh),
/// _INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_atlas_report(
    atlas: *const LmAtlas,
    control: *const LmMesh,
    width: u32,
    height: u32,
    out_report: *mut LmAtlasReport,
) -> LmStatus {
    entry("lm_atlas_report", || {
        let atlas = unsafe { handle::borrow(atlas, "atlas")? };
        let control = unsafe { handle::borrow(control, "control")? };
        require_out(out_report, "out_report")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        let side = 1..=LM_ATLAS_MAX_SIZE;
        if !side.contains(&width) || !side.contains(&height) {
            return Err(FfiError::invalid(format!(
                "size {width} x {height} is out of range: width and height must be in [1, {LM_ATLAS_MAX_SIZE}]"
            )));
        }
        atlas.check_control(&control.mesh, "control")?;
        let report = atlas.atlas.report(&control.mesh, width, height);
        unsafe { write_report(out_report, size, c_atlas_report(&report)) };
        Ok(())
    })
}

/// Copies the corner UVs into `out`: 6 floats per triangle (u0 v0 u1 v1 u2 v2, triangle order),
/// `capacity` floats >= 6 * lm_atlas_triangle_count; 4-byte aligned. The atlas stores doubles:
/// these are rounded to float (lm_atlas_from_corner_uvs accepts the rounded layout).
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (misaligned), _BUFFER_TOO_SMALL
/// (nothing written), _INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_atlas_copy_uvs(
    atlas: *const LmAtlas,
    out: *mut f32,
    capacity: usize,
) -> LmStatus {
    entry("lm_atlas_copy_uvs", || {
        let atlas = unsafe { handle::borrow(atlas, "atlas")? };
        require_out(out, "out")?;
        require_aligned(out, "out")?;
        let uvs = atlas.atlas.uvs();
        require_capacity(capacity, uvs.len() * 6, "out", "floats")?;
        for (t, tri) in uvs.iter().enumerate() {
            for (c, p) in tri.iter().enumerate() {
                // SAFETY: 6 t + 2 c + 1 < 6 * uvs.len() <= capacity; aligned (checked).
                unsafe {
                    out.add(6 * t + 2 * c).write(p.x as f32);
                    out.add(6 * t + 2 * c + 1).write(p.y as f32);
                }
            }
        }
        Ok(())
    })
}

/// Copies every triangle's chart id (in [0, lm_atlas_chart_count)) into `out`, `capacity` >=
/// lm_atlas_triangle_count; 4-byte aligned.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (misaligned), _BUFFER_TOO_SMALL
/// (nothing written), _INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_atlas_copy_charts(
    atlas: *const LmAtlas,
    out: *mut u32,
    capacity: usize,
) -> LmStatus {
    entry("lm_atlas_copy_charts", || {
        let atlas = unsafe { handle::borrow(atlas, "atlas")? };
        require_out(out, "out")?;
        require_aligned(out, "out")?;
        let charts = atlas.atlas.charts();
        require_capacity(capacity, charts.len(), "out", "triangles")?;
        // SAFETY: charts.len() <= capacity.
        unsafe { copy_out(out, charts) };
        Ok(())
    })
}

/// Samples per control triangle of a level's lattice, (N + 1)(N + 2) / 2 with N = 2^level
/// (3, 6, 15, 45, 153, 561, 2145 for levels 0..6); 0 for a level above
/// LM_DISPLACEMENT_MAX_LEVEL. Per-face arrays hold this many values per control triangle.
#[unsafe(no_mangle)]
pub extern "C" fn lm_displacement_face_samples(level: u32) -> usize {
    infallible(0, || if level > LM_DISPLACEMENT_MAX_LEVEL { 0 } else { samples_per_face(level) })
}

/// Bakes the displacement of `detail` over `control` (paper eq 7-9) into a `width` x `height`
/// image over `atlas`.
///
/// A texel's value is d of eq 6 at its point (alpha, beta) of the control triangle owning it:
/// the detail surface point is p + d n, where p = alpha c0 + beta c1 + (1 - alpha - beta) c2 on
/// the triangle's corners and n the same blend of the corners' unit area-weighted vertex normals
/// (lm_mesh_copy_vertex_normals), **not renormalised**: exactly the parameterisation's
/// convention. Texel layout and texture space: see LmAtlas (row-major, row 0 at the top, v = 1).
/// Every texel of a chart belongs to its triangle; a texel within options->gutter_texels of a
/// chart belongs to the chart's nearest triangle and is filled the same way (LM_BAKE_GUTTER);
/// the others are empty (value 0, mask 0). Detail triangles are drawn into every control
/// triangle's frame they reach through its extended normal-volume (unless stretched there to
/// more than twice their size: LmBakeReport.pairs_distorted); where several cover a
/// texel the smallest |d| wins (LM_BAKE_FOLD); uncovered texels are filled by the normal line,
/// then diffusion (options->fill_holes).
///
/// - `param`: the parameterisation of `detail`'s vertices over `control` (lm_param_build);
///   `control` must be the mesh it was built on (the same positions and triangles) and `atlas`
///   an atlas of that mesh; `detail` must have lm_param_point_count(param) vertices.
/// - `width`, `height`: in [1, LM_DISPLACEMENT_MAX_IMAGE_SIDE]; normally the size the atlas was
///   generated for.
/// - `options`: NULL for defaults; else initialised by lm_bake_options_default().
/// - `out_image`: required; `capacity` floats >= width * height, 4-byte aligned.
/// - `out_mask`: may be NULL; else `capacity` bytes receiving each texel's LM_BAKE_* bits.
/// - `out_report`: may be NULL; else set its `size` first.
///
/// Outputs are written only on success; on failure or cancel nothing is written.
/// Deterministic: bit-identical outputs for any num_threads.
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (image size, `control` not the
/// parameterisation's mesh, detail vertex count, options values, num_threads, reserved fields,
/// options/report size, a misaligned buffer), _INVALID_ATLAS (`atlas` is not an atlas of
/// `control`), _BUFFER_TOO_SMALL (nothing written), _UNSUPPORTED (options from a newer
/// header), _CANCELLED, _OUT_OF_MEMORY, _INTERNAL. Thread-safe; reentrant.
#[must_use]
#[unsafe(no_mangle)]
#[allow(clippy::too_many_arguments)] // the C signature's arguments
pub unsafe extern "C" fn lm_displacement_bake(
    param: *const LmParam,
    control: *const LmMesh,
    detail: *const LmMesh,
    atlas: *const LmAtlas,
    width: u32,
    height: u32,
    options: *const LmBakeOptions,
    out_image: *mut f32,
    out_mask: *mut u8,
    capacity: usize,
    out_report: *mut LmBakeReport,
) -> LmStatus {
    entry("lm_displacement_bake", || {
        let p = unsafe { handle::borrow(param, "param")? };
        let control = unsafe { handle::borrow(control, "control")? };
        let detail = unsafe { handle::borrow(detail, "detail")? };
        let atlas = unsafe { handle::borrow(atlas, "atlas")? };
        let (core, threads, progress) = unsafe { read_bake_options(options)? };
        require_out(out_image, "out_image")?;
        require_aligned(out_image, "out_image")?;
        let texels = image_texels(width, height)?;
        let name = if out_mask.is_null() { "out_image" } else { "out_image and out_mask" };
        require_capacity(capacity, texels, name, "texels")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        atlas.check_control(&control.mesh, "control")?;
        let baked = crate::parallel::with_threads(threads, || {
            let progress = progress.as_ref().map(|p| p as &dyn Progress);
            bake_image(&p.param, &control.mesh, &detail.mesh, &atlas.atlas, width, height, &core, progress)
        })??;
        // SAFETY: values and mask hold width * height <= capacity entries.
        unsafe {
            write_baked((&baked.values, &baked.mask, &baked.report), out_image, out_mask, out_report, size)
        };
        Ok(())
    })
}

/// Bakes the displacement of `detail` over `control` at the lattice points of every control
/// triangle's level-`level` subdivision: per-face arrays, no atlas needed.
///
/// Values (d, as lm_displacement_bake defines it) are per control triangle t, at
/// `t * lm_displacement_face_samples(level) + index`. **Lattice order** within a triangle with
/// corners (c0, c1, c2) and N = 2^level: row j = 0..N, then i = 0..N-j; point (i, j) has
/// barycentric weights ((N-i-j)/N, i/N, j/N) on (c0, c1, c2) and index
/// j (N + 1) - j (j - 1) / 2 + i. A point on a control edge or vertex is shared by the faces
/// around it and has identical values (and mask) in each of their arrays.
///
/// - `param`, `control`, `detail`, `options`, `out_report`: as lm_displacement_bake
///   (options->gutter_texels is ignored; the report counts distinct lattice points, gutter and
///   empty are 0).
/// - `level`: in [0, LM_DISPLACEMENT_MAX_LEVEL].
/// - `out_values`: required; `capacity` floats >= lm_mesh_triangle_count(control) *
///   lm_displacement_face_samples(level), 4-byte aligned.
/// - `out_mask`: may be NULL; else `capacity` bytes of LM_BAKE_* bits, in the same layout.
///
/// Returns as lm_displacement_bake (a level above LM_DISPLACEMENT_MAX_LEVEL is
/// _INVALID_ARGUMENT; no _INVALID_ATLAS). Thread-safe; reentrant.
#[must_use]
#[unsafe(no_mangle)]
#[allow(clippy::too_many_arguments)] // the C signature's arguments
pub unsafe extern "C" fn lm_displacement_bake_faces(
    param: *const LmParam,
    control: *const LmMesh,
    detail: *const LmMesh,
    level: u32,
    options: *const LmBakeOptions,
    out_values: *mut f32,
    out_mask: *mut u8,
    capacity: usize,
    out_report: *mut LmBakeReport,
) -> LmStatus {
    entry("lm_displacement_bake_faces", || {
        let p = unsafe { handle::borrow(param, "param")? };
        let control = unsafe { handle::borrow(control, "control")? };
        let detail = unsafe { handle::borrow(detail, "detail")? };
        let (core, threads, progress) = unsafe { read_bake_options(options)? };
        require_out(out_values, "out_values")?;
        require_aligned(out_values, "out_values")?;
        let per_face = check_level(level)?;
        let needed = control.mesh.triangle_count().saturating_mul(per_face);
        let name = if out_mask.is_null() { "out_values" } else { "out_values and out_mask" };
        require_capacity(capacity, needed, name, "values")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        let baked = crate::parallel::with_threads(threads, || {
            let progress = progress.as_ref().map(|p| p as &dyn Progress);
            bake_faces(&p.param, &control.mesh, &detail.mesh, level, &core, progress)
        })??;
        // SAFETY: values and mask hold `needed` <= capacity entries.
        unsafe {
            write_baked((&baked.values, &baked.mask, &baked.report), out_values, out_mask, out_report, size)
        };
        Ok(())
    })
}

/// Rebuilds the detailed surface from a displacement image: `control`'s level-`level` uniform
/// subdivision (the lattice of lm_displacement_bake_faces, 4^level triangles per control
/// triangle, watertight wherever `control` is) with every vertex moved along the control
/// surface's interpolated normal (unnormalised, as lm_displacement_bake defines d) by d sampled
/// bilinearly from `image` at its UV (texel centres at +0.5, clamped at the border).
///
/// - `control`: the mesh `atlas` was made for, or a deformed copy (same vertex count and
///   triangles): its vertex normals are recomputed from its positions, so the detail rides on
///   the deformed surface.
/// - `image`: `width * height` floats, row-major, row 0 at the top (v = 1); 4-byte aligned;
///   borrowed. width and height in [1, LM_DISPLACEMENT_MAX_IMAGE_SIDE].
/// - `level`: in [0, LM_DISPLACEMENT_MAX_LEVEL].
/// - `out_mesh`: required; receives a new mesh on success (free with lm_mesh_destroy).
///   Vertex order: the control vertices; then per control edge (in order of (smaller, larger)
///   vertex index) its 2^level - 1 inner points from the smaller vertex; then per control
///   triangle its inner points in lattice order.
///
/// Runs on all cores. Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (image size,
/// level, a misaligned image, a rebuilt vertex not finite: a NaN/Inf texel where sampled),
/// _INVALID_ATLAS (`control` has another vertex count or triangle list than the atlas's mesh),
/// _OUT_OF_MEMORY, _INTERNAL. `*out_mesh` is written only on success. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_displacement_rebuild(
    control: *const LmMesh,
    atlas: *const LmAtlas,
    image: *const f32,
    width: u32,
    height: u32,
    level: u32,
    out_mesh: *mut *mut LmMesh,
) -> LmStatus {
    entry("lm_displacement_rebuild", || {
        let control = unsafe { handle::borrow(control, "control")? };
        let atlas = unsafe { handle::borrow(atlas, "atlas")? };
        require_out(out_mesh, "out_mesh")?;
        require_aligned(out_mesh, "out_mesh")?;
        let texels = image_texels(width, height)?;
        let image = unsafe { borrow_slice(image, texels, "image")? };
        check_level(level)?;
        atlas.check_control(&control.mesh, "control")?;
        let mesh = crate::parallel::with_threads(0, || {
            rebuild_image(&control.mesh, &atlas.atlas, image, width, height, level)
        })??;
        unsafe { write_out(out_mesh, handle::into_raw(LmMesh { mesh })) };
        Ok(())
    })
}

/// Rebuilds the detailed surface from per-face arrays (lm_displacement_bake_faces' layout):
/// `control`'s level-`level` subdivision with every lattice vertex moved by its d along the
/// interpolated normal. A vertex shared by several faces takes the value of the smallest-index
/// face containing it (identical in a bake's arrays). Mesh layout as lm_displacement_rebuild.
///
/// - `control`: the mesh the values were baked over, or a deformed copy (vertex normals are
///   recomputed from its positions).
/// - `values`: `count` floats, count = lm_mesh_triangle_count(control) *
///   lm_displacement_face_samples(level), all finite; 4-byte aligned; borrowed.
/// - `out_mesh`: required; receives a new mesh on success (free with lm_mesh_destroy).
///
/// Runs on all cores. Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (level, count,
/// a NaN/Inf value, a misaligned array), _OUT_OF_MEMORY, _INTERNAL. `*out_mesh` is written only
/// on success. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_displacement_rebuild_faces(
    control: *const LmMesh,
    values: *const f32,
    count: usize,
    level: u32,
    out_mesh: *mut *mut LmMesh,
) -> LmStatus {
    entry("lm_displacement_rebuild_faces", || {
        let control = unsafe { handle::borrow(control, "control")? };
        require_out(out_mesh, "out_mesh")?;
        require_aligned(out_mesh, "out_mesh")?;
        let per_face = check_level(level)?;
        let t = control.mesh.triangle_count();
        let needed = t.saturating_mul(per_face);
        if count != needed {
            return Err(FfiError::invalid(format!(
                "count is {count}, but {t} control triangles at level {level} need {needed} values ({per_face} per face)"
            )));
        }
        let values = unsafe { borrow_slice(values, count, "values")? };
        let mesh = crate::parallel::with_threads(0, || rebuild_faces(&control.mesh, values, level))??;
        unsafe { write_out(out_mesh, handle::into_raw(LmMesh { mesh })) };
        Ok(())
    })
}

/// Writes a displacement image to `path` and its sidecar `<path>.json` (e.g. disp.png and
/// disp.png.json), which carries the size, the value mapping and the atlas: the pair is all
/// lm_displacement_read needs. The format follows the extension (any case):
/// - `.png`: 16-bit greyscale; code c stands for d = offset + scale c with offset = the smallest
///   and scale = (largest - smallest) / 65535 of the values that matter, so every value reads
///   back within scale / 2 (plus float rounding).
/// - `.exr`: one 32-bit float channel "Y" holding d exactly (PIZ, lossless).
///
/// - `image`: `width * height` floats in the LmAtlas texel layout (row 0 at the top); 4-byte
///   aligned; borrowed. width and height in [1, LM_DISPLACEMENT_MAX_IMAGE_SIDE].
/// - `mask`: NULL (every texel matters), or `width * height` bytes, 0 = empty (e.g. the bake's
///   mask): empty texels are left out of the PNG's value range and stored as code 0 (PNG; reads
///   back as the offset) or 0.0 (EXR), and may hold any value, NaN included.
/// - `atlas`: the atlas the image was baked over; stored in the sidecar.
/// - `out_quantisation_step`: may be NULL; else receives the PNG's step `scale` (the largest
///   rounding error is half of it), or 0 for EXR.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (path empty or not UTF-8, image size,
/// a NaN/Inf value in a texel that matters, a misaligned pointer), _UNSUPPORTED (an extension
/// other than .png and .exr), _IO (a file cannot be written; no half-written pair is left
/// behind), _OUT_OF_MEMORY, _INTERNAL. Thread-safe (concurrent writes to the same path race).
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_displacement_write(
    path: *const c_char,
    image: *const f32,
    width: u32,
    height: u32,
    mask: *const u8,
    atlas: *const LmAtlas,
    out_quantisation_step: *mut f64,
) -> LmStatus {
    entry("lm_displacement_write", || {
        let path = unsafe { read_path(path, "path")? };
        let atlas = unsafe { handle::borrow(atlas, "atlas")? };
        require_aligned(out_quantisation_step, "out_quantisation_step")?;
        let texels = image_texels(width, height)?;
        let values = unsafe { borrow_slice(image, texels, "image")? };
        let mask = if mask.is_null() { None } else { Some(unsafe { borrow_slice(mask, texels, "mask")? }) };
        let mut owned = alloc(texels, "image")?;
        owned.extend_from_slice(values);
        let image = DisplacementImage { width, height, values: owned };
        let written = write_displacement(&path, &image, &atlas.atlas, mask)?;
        if !out_quantisation_step.is_null() {
            let step = written.quantisation.map_or(0.0, |q| q.scale);
            unsafe { write_out(out_quantisation_step, step) };
        }
        Ok(())
    })
}

/// The size of the displacement image at `path` (a pair written by lm_displacement_write), to
/// allocate lm_displacement_read's buffer. The file and its sidecar are read and checked in full
/// (as lm_displacement_read does, which costs about as much).
///
/// - `out_width`, `out_height`: required; written only on success.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (path empty or not UTF-8, a
/// misaligned pointer, a sidecar whose values are out of range), _UNSUPPORTED (an extension
/// other than .png/.exr, or a valid image of another kind, e.g. an 8-bit PNG), _IO (the image or
/// its sidecar cannot be read), _PARSE (a malformed file, or a sidecar that does not describe
/// the image; the message names the key), _OUT_OF_MEMORY, _INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_displacement_read_size(
    path: *const c_char,
    out_width: *mut u32,
    out_height: *mut u32,
) -> LmStatus {
    entry("lm_displacement_read_size", || {
        let path = unsafe { read_path(path, "path")? };
        require_out(out_width, "out_width")?;
        require_aligned(out_width, "out_width")?;
        require_out(out_height, "out_height")?;
        require_aligned(out_height, "out_height")?;
        let read = read_displacement(&path)?;
        unsafe {
            write_out(out_width, read.image.width);
            write_out(out_height, read.image.height);
        }
        Ok(())
    })
}

/// Reads a displacement image pair written by lm_displacement_write: the values in d units
/// (PNG codes mapped back through the sidecar's scale and offset; EXR exactly), and the atlas
/// from the sidecar, validated against `control` as lm_atlas_from_corner_uvs does (plus the
/// stored chart ids must be those the UVs give over `control`: a mesh with the same triangle
/// count but another topology is refused).
///
/// - `control`: the mesh the image was baked for (or a deformed copy of it).
/// - `out_image`: required; `capacity` floats >= width * height (lm_displacement_read_size);
///   4-byte aligned; row-major, row 0 at the top.
/// - `out_atlas`: may be NULL (atlas not wanted; it is still validated); else receives a new
///   handle (free with lm_atlas_destroy).
///
/// Returns as lm_displacement_read_size, and _NULL_ARGUMENT (control, out_image),
/// _BUFFER_TOO_SMALL (nothing written), _INVALID_ATLAS (the stored atlas does not fit
/// `control`: triangle count, UVs or charts). Outputs are written only on success.
/// Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_displacement_read(
    path: *const c_char,
    control: *const LmMesh,
    out_image: *mut f32,
    capacity: usize,
    out_atlas: *mut *mut LmAtlas,
) -> LmStatus {
    entry("lm_displacement_read", || {
        let path = unsafe { read_path(path, "path")? };
        let control = unsafe { handle::borrow(control, "control")? };
        require_out(out_image, "out_image")?;
        require_aligned(out_image, "out_image")?;
        require_aligned(out_atlas, "out_atlas")?;
        let read = read_displacement(&path)?;
        let (w, h) = (read.image.width, read.image.height);
        require_capacity(
            capacity,
            read.image.values.len(),
            &format!("out_image (the image is {w} x {h})"),
            "texels",
        )?;
        let atlas = Atlas::from_corner_uvs(&control.mesh, read.uvs)?;
        if atlas.charts() != read.charts.as_slice() {
            let t = atlas.charts().iter().zip(&read.charts).position(|(a, b)| a != b).unwrap_or(0);
            return Err(FfiError::new(
                LM_STATUS_INVALID_ATLAS,
                format!(
                    "the file's atlas does not fit the control mesh: triangle {t} is in chart {} of the file but in chart {} over this mesh (another topology?)",
                    read.charts.get(t).copied().unwrap_or(0),
                    atlas.charts()[t]
                ),
            ));
        }
        let handle = if out_atlas.is_null() { None } else { Some(LmAtlas::new(atlas, &control.mesh)?) };
        // SAFETY: values.len() = w * h <= capacity.
        unsafe { copy_out(out_image, &read.image.values) };
        if let Some(a) = handle {
            unsafe { give_atlas(out_atlas, a) };
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ffi::status::{LM_STATUS_INVALID_ARGUMENT, LM_STATUS_OK};
    use crate::ffi::test_support::{last, square};

    #[test]
    fn defaults_mirror_the_core() {
        let a = lm_atlas_options_default();
        assert_eq!(a.size as usize, std::mem::size_of::<LmAtlasOptions>());
        assert_eq!(unsafe { read_atlas_options(&a) }.unwrap(), AtlasOptions::default());
        assert_eq!(unsafe { read_atlas_options(std::ptr::null()) }.unwrap(), AtlasOptions::default());
        let b = lm_bake_options_default();
        assert_eq!(b.size as usize, std::mem::size_of::<LmBakeOptions>());
        let (core, threads, progress) = unsafe { read_bake_options(&b) }.unwrap();
        assert_eq!(core, BakeOptions::default());
        assert_eq!(threads, 0);
        assert!(progress.is_none());
    }

    /// The structs have no hidden padding: their sizes are the sums of their fields'.
    #[test]
    fn structs_have_no_padding() {
        assert_eq!(std::mem::size_of::<LmAtlasOptions>(), 4 * 4 + 8);
        assert_eq!(std::mem::size_of::<LmAtlasReport>(), 6 * 4 + 4 * 8);
        assert_eq!(std::mem::size_of::<LmBakeOptions>(), 8 + 2 * 8 + 4 * 4 + 2 * 8);
        assert_eq!(std::mem::size_of::<LmBakeReport>(), 8 + 12 * 8 + 3 * 8);
    }

    #[test]
    fn bake_options_convert_and_are_validated() {
        let mut o = lm_bake_options_default();
        o.fill_holes = 0;
        o.max_abs_d = 0.25;
        o.gutter_texels = 3.5;
        o.diffusion_iterations = 7;
        o.num_threads = 2;
        let (c, threads, _) = unsafe { read_bake_options(&o) }.unwrap();
        assert_eq!(
            c,
            BakeOptions {
                gutter_texels: 3.5,
                fill_holes: false,
                max_abs_d: Some(0.25),
                diffusion_iterations: 7
            }
        );
        assert_eq!(threads, 2);
        let fails = |o: LmBakeOptions, text: &str| {
            let e = unsafe { read_bake_options(&o) }.err().expect("rejected");
            assert_eq!(e.status, LM_STATUS_INVALID_ARGUMENT);
            assert!(e.message.contains(text), "{}", e.message);
        };
        fails(LmBakeOptions { fill_holes: 2, ..lm_bake_options_default() }, "fill_holes is 2");
        fails(LmBakeOptions { max_abs_d: f64::NAN, ..lm_bake_options_default() }, "max_abs_d is NaN");
        fails(LmBakeOptions { max_abs_d: -1.0, ..lm_bake_options_default() }, "max_abs_d is -1");
        fails(LmBakeOptions { gutter_texels: 65.0, ..lm_bake_options_default() }, "gutter_texels is 65");
        fails(LmBakeOptions { reserved1: 1, ..lm_bake_options_default() }, "reserved1 (1)");
    }

    #[test]
    fn the_atlas_refuses_another_topology() {
        let m = square();
        let uvs: Vec<[DVec2; 3]> = m
            .triangles()
            .iter()
            .map(|t| t.map(|v| m.positions()[v as usize].truncate().as_dvec2()))
            .collect();
        let a = LmAtlas::new(Atlas::from_corner_uvs(&m, uvs).unwrap(), &m).unwrap();
        assert!(a.check_control(&m, "control").is_ok());
        let moved =
            Mesh::new(m.positions().iter().map(|p| *p * 2.0).collect(), m.triangles().to_vec()).unwrap();
        assert!(a.check_control(&moved, "control").is_ok(), "a deformed copy is fine");
        let other = Mesh::new(m.positions().to_vec(), vec![[0, 1, 3], [1, 2, 3]]).unwrap();
        let e = a.check_control(&other, "control").unwrap_err();
        assert_eq!(e.status, LM_STATUS_INVALID_ATLAS);
        assert!(e.message.contains("triangle 0 is [0, 1, 3]"), "{}", e.message);
        let one = Mesh::new(m.positions().to_vec(), vec![[0, 1, 2]]).unwrap();
        let e = a.check_control(&one, "control").unwrap_err();
        assert!(e.message.contains("4 vertices and 1 triangles"), "{}", e.message);
    }

    #[test]
    fn face_samples_and_levels() {
        let expected = [3, 6, 15, 45, 153, 561, 2145];
        for (level, &n) in expected.iter().enumerate() {
            assert_eq!(lm_displacement_face_samples(level as u32), n);
        }
        assert_eq!(lm_displacement_face_samples(LM_DISPLACEMENT_MAX_LEVEL + 1), 0);
        assert_eq!(lm_displacement_face_samples(u32::MAX), 0);
        let m = handle::into_raw(LmMesh { mesh: square() });
        let mut out: *mut LmMesh = std::ptr::null_mut();
        let v = [0f32; 6];
        unsafe {
            assert_eq!(lm_displacement_rebuild_faces(m, v.as_ptr(), 6, 0, &mut out), LM_STATUS_OK);
            assert_eq!(crate::ffi::lm_mesh_vertex_count(out), 4);
            crate::ffi::lm_mesh_destroy(out);
            out = std::ptr::null_mut();
            let s = lm_displacement_rebuild_faces(m, v.as_ptr(), 6, 7, &mut out);
            assert_eq!(s, LM_STATUS_INVALID_ARGUMENT);
            assert!(last().contains("level 7 is out of range"), "{}", last());
            assert!(out.is_null());
            crate::ffi::lm_mesh_destroy(m);
        }
    }
}
