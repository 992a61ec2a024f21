//! Displacement maps (paper section 2.4, eq 7-9): the captured detail carried as an image over
//! the control mesh's texture atlas, or as per-face sample arrays, and the detailed surface
//! rebuilt from either at any uniform subdivision level.
//!
//! Conventions (fixed; the C ABI and the files use them):
//! - **Texture space.** u to the right, v up, as in OBJ, Blender and Maya. The image is stored
//!   row-major with row 0 at the top (v = 1): texel (x, y) covers pixel coordinates
//!   [x, x+1) x [y, y+1) where px = u * width and py = (1 - v) * height; its centre is at
//!   (x + 0.5, y + 0.5).
//! - **Displacement.** A texel's value is d of eq 6 at its point (alpha, beta) of the control
//!   triangle that owns it: the detail surface point is p(alpha, beta) + d * n(alpha, beta) with
//!   n the unnormalised blend of unit vertex normals, exactly the parameterisation's convention.

pub mod atlas;
pub mod image;

pub use atlas::{Atlas, AtlasOptions, AtlasReport};
pub mod bake;
pub mod rebuild;
pub mod subdivide;
mod validate;

pub use bake::{BakeOptions, BakeReport, BakedFaces, BakedImage, bake_faces, bake_image};
pub use rebuild::{rebuild_faces, rebuild_image};
pub use subdivide::{MAX_LEVEL, Subdivision, lattice_index, samples_per_face};
#[cfg(test)]
mod tests;
