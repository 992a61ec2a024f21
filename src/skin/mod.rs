//! Skeleton, skin and animation (paper sections 2.1 and 3): joints and poses, skin weights
//! (from a model or automatic), linear-blend and dual-quaternion skinning, motion clips from
//! BVH and glTF, retargeting, animating the layered model, and skinned glTF export.

pub mod bvh;
pub mod motion;
pub mod skeleton;
pub mod weights;

pub use bvh::{BvhReport, read_bvh};
pub use motion::Clip;
pub use skeleton::{Joint, Pose, Rigid, Skeleton};
pub use weights::{Influences, MAX_INFLUENCES, SkinWeights, WeightRepairs};
pub mod deform;
pub mod gltf;

pub use deform::{Skinning, skin_positions};
pub use gltf::{GltfModel, read_gltf_model};

pub mod retarget;
#[cfg(test)]
pub(crate) mod tests;
pub use retarget::{RetargetOptions, RetargetReport, RootMotion, retarget};
pub mod animate;
pub use animate::{Detail, Frame, LayeredModel};
