//! Rebuilding the detailed surface: the control mesh's level-k uniform subdivision with every
//! vertex displaced along the interpolated normal (eq 6 convention) by d read from a baked
//! image (bilinear) or from per-face arrays. The control mesh may be deformed (same topology):
//! its vertex normals are recomputed from its positions, so the detail rides on it.

use glam::{DVec2, Vec3};
use rayon::prelude::*;

use super::Atlas;
use super::subdivide::{Sample, Subdivision, samples_per_face};
use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::param::mapper::control_corners;

/// Bilinear sample of a row-major image at pixel coordinates p (texel centres at +0.5),
/// clamped at the border.
#[inline]
pub fn sample_bilinear(values: &[f32], width: usize, height: usize, p: DVec2) -> f64 {
    let fx = (p.x - 0.5).clamp(0.0, (width - 1) as f64);
    let fy = (p.y - 0.5).clamp(0.0, (height - 1) as f64);
    let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(width - 1), (y0 + 1).min(height - 1));
    let (tx, ty) = (fx - x0 as f64, fy - y0 as f64);
    let at = |x: usize, y: usize| values[y * width + x] as f64;
    let top = at(x0, y0) * (1.0 - tx) + at(x1, y0) * tx;
    let bottom = at(x0, y1) * (1.0 - tx) + at(x1, y1) * tx;
    top * (1.0 - ty) + bottom * ty
}

/// Vertices per unit of parallel work, and how far ahead `displace` announces the samples it
/// will read (the image path prefetches their texels: one cache miss per vertex otherwise).
const CHUNK: usize = 4096;
const AHEAD: usize = 16;

/// Asks the CPU to fetch the two image rows `sample_bilinear` will read at p. Only a hint: no
/// memory is accessed, any address is fine.
#[inline]
fn prefetch_texels(values: &[f32], width: usize, height: usize, p: DVec2) {
    #[cfg(target_arch = "x86_64")]
    {
        let x = (p.x - 0.5).clamp(0.0, (width - 1) as f64) as usize;
        let y = (p.y - 0.5).clamp(0.0, (height - 1) as f64) as usize;
        let below = (y + 1).min(height - 1);
        for row in [y, below] {
            let at = values[row * width + x..].as_ptr();
            // SAFETY: a prefetch hint never faults and reads nothing observable.
            unsafe { std::arch::x86_64::_mm_prefetch(at as *const i8, std::arch::x86_64::_MM_HINT_T0) };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (values, width, height, p);
}

/// Displaces the subdivision's vertices by d(sample) over `control`; `ahead(s)` is called for
/// the sample AHEAD places later in the same chunk before each vertex.
fn displace(
    control: &Mesh,
    sub: Subdivision,
    d: impl Fn(usize, &Sample) -> f64 + Sync,
    ahead: impl Fn(&Sample) + Sync,
) -> Result<Mesh> {
    let corners = control_corners(control);
    let mut positions = vec![Vec3::ZERO; sub.samples.len()];
    positions.par_chunks_mut(CHUNK).zip(sub.samples.par_chunks(CHUNK)).enumerate().for_each(
        |(c, (out, chunk))| {
            for (i, (o, s)) in out.iter_mut().zip(chunk).enumerate() {
                if let Some(next) = chunk.get(i + AHEAD) {
                    ahead(next);
                }
                let v = c * CHUNK + i;
                *o = if s.triangle == u32::MAX {
                    // An unreferenced control vertex stays where it is.
                    control.positions()[v]
                } else {
                    corners[s.triangle as usize].point(s.alpha(), s.beta(), d(v, s)).as_vec3()
                };
            }
        },
    );
    if let Some(i) = positions.iter().position(|p| !p.is_finite()) {
        return Err(Error::InvalidArgument(format!(
            "rebuilt vertex {i} is not finite (a displacement value or the control mesh overflows f32)"
        )));
    }
    // The lattice is valid by construction (distinct in-range indices), positions checked.
    Ok(Mesh::from_valid_parts(positions, sub.triangles))
}

/// A displacement image read over an atlas of the control mesh: d at a subdivision sample is
/// the bilinear value at the sample's point in its triangle's pixel frame (checked by
/// [`pixel_frames`]). What [`rebuild_image`] and the layered model's detail read.
pub(crate) struct ImageLookup<'a> {
    frames: Vec<[DVec2; 3]>,
    values: &'a [f32],
    width: usize,
    height: usize,
}

impl<'a> ImageLookup<'a> {
    pub(crate) fn new(
        control: &Mesh,
        atlas: &Atlas,
        values: &'a [f32],
        width: u32,
        height: u32,
    ) -> Result<ImageLookup<'a>> {
        let frames = pixel_frames(control, atlas, values, width, height)?;
        Ok(ImageLookup { frames, values, width: width as usize, height: height as usize })
    }

    /// d at sample `s` (a sample of a control triangle).
    #[inline]
    pub(crate) fn d(&self, s: &Sample) -> f64 {
        sample_bilinear(self.values, self.width, self.height, sample_pixel(&self.frames, s))
    }

    /// Asks the CPU for the texels [`ImageLookup::d`] will read at `s` (a hint only).
    #[inline]
    pub(crate) fn prefetch(&self, s: &Sample) {
        prefetch_texels(self.values, self.width, self.height, sample_pixel(&self.frames, s))
    }
}

/// Per control triangle, its atlas corners in the image's pixel coordinates, after checking
/// the image size and the atlas against the control mesh.
fn pixel_frames(
    control: &Mesh,
    atlas: &Atlas,
    values: &[f32],
    width: u32,
    height: u32,
) -> Result<Vec<[DVec2; 3]>> {
    let (w, h) = (width as usize, height as usize);
    if w == 0 || h == 0 || values.len() != w * h {
        return Err(Error::InvalidArgument(format!(
            "image of {} values does not match its size {width} x {height}",
            values.len()
        )));
    }
    if atlas.triangle_count() != control.triangle_count() {
        return Err(Error::InvalidAtlas(format!(
            "the atlas has {} triangles, the control mesh {}",
            atlas.triangle_count(),
            control.triangle_count()
        )));
    }
    Ok(atlas.uvs().iter().map(|uv| uv.map(|p| DVec2::new(p.x * w as f64, (1.0 - p.y) * h as f64))).collect())
}

/// Where subdivision sample `s` falls in the image: its barycentric point in its triangle's
/// pixel frame (from [`pixel_frames`]).
fn sample_pixel(frames: &[[DVec2; 3]], s: &Sample) -> DVec2 {
    let f = &frames[s.triangle as usize];
    f[0] * s.alpha() + f[1] * s.beta() + f[2] * (1.0 - s.alpha() - s.beta())
}

/// The level-k surface from a baked image over `atlas`.
pub fn rebuild_image(
    control: &Mesh,
    atlas: &Atlas,
    values: &[f32],
    width: u32,
    height: u32,
    level: u32,
) -> Result<Mesh> {
    let image = ImageLookup::new(control, atlas, values, width, height)?;
    // Non-finite texels matter only where sampled: `displace` reports a non-finite vertex.
    let sub = Subdivision::new(control, level)?;
    displace(
        control,
        sub,
        |_, s| image.d(s),
        |s| {
            if s.triangle != u32::MAX {
                image.prefetch(s)
            }
        },
    )
}

/// The level-k subdivision and its per-vertex d from per-face arrays (checked: count and
/// finite values); a sample shared by several faces is read from its owner, the smallest.
pub(crate) fn face_values_by_vertex(
    control: &Mesh,
    values: &[f32],
    level: u32,
) -> Result<(Subdivision, Vec<f32>)> {
    super::subdivide::check_level(level)?;
    let per_face = samples_per_face(level);
    let expected = control.triangle_count() * per_face;
    if values.len() != expected {
        return Err(Error::InvalidArgument(format!(
            "{} per-face values for {} triangles at level {level}: expected {expected} ({per_face} per face)",
            values.len(),
            control.triangle_count()
        )));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(Error::InvalidArgument(format!(
            "per-face value {i} (face {}, sample {}) is not finite",
            i / per_face,
            i % per_face
        )));
    }
    let sub = Subdivision::new(control, level)?;
    let mut by_vertex = vec![0.0f32; sub.vertex_count()];
    for (slot, &v) in sub.face_vertices.iter().enumerate().rev() {
        // Reversed, so the smallest face (the owner) writes last.
        by_vertex[v as usize] = values[slot];
    }
    Ok((sub, by_vertex))
}

/// The level-k surface from per-face arrays (`samples_per_face(level)` values per control
/// triangle, lattice order). A sample shared by several faces is read from its owner, the
/// smallest of them.
pub fn rebuild_faces(control: &Mesh, values: &[f32], level: u32) -> Result<Mesh> {
    let (sub, by_vertex) = face_values_by_vertex(control, values, level)?;
    displace(control, sub, |v, _| by_vertex[v] as f64, |_| ())
}
