//! Skeleton, skin and animation (paper sections 2.1 and 3): joints and poses, skin weights
//! (from a model or automatic), linear-blend and dual-quaternion skinning, motion clips from
//! BVH and glTF, retargeting, animating the layered model, and skinned glTF export (the file
//! formats in `io/`).

pub mod animate;
pub mod auto;
pub mod deform;
pub mod heat;
pub mod io;
pub mod motion;
pub mod retarget;
pub mod skeleton;
pub mod stretch;
pub mod weights;

pub use animate::{Detail, Frame, LayeredExport, LayeredModel, MapLayer, refit_skeleton};
pub use auto::{AutoSkeletonReport, principal_skeleton, sway_cycle};
pub use deform::{Skinning, skin_positions, unskin_linear};
pub use heat::{HeatOptions, HeatReport, bone_heat};
pub use io::bvh::{BvhReport, read_bvh};
pub use io::glb::{ExportImage, ExportMesh, GltfExport, WeightFormat, write_glb};
pub use io::gltf::{GltfModel, read_gltf_model};
pub use motion::Clip;
pub use retarget::{RetargetOptions, RetargetReport, RootMotion, retarget};
pub use skeleton::{Joint, Pose, Rigid, Skeleton};
pub use stretch::{Stretch, StretchMeter};
pub use weights::{Influences, MAX_INFLUENCES, SkinWeights, WeightRepairs};

#[cfg(test)]
pub(crate) mod tests;
