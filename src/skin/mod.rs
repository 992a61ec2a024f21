//! Skeleton, skin and animation (paper sections 2.1 and 3): joints and poses, skin weights
//! (from a model or automatic), linear-blend and dual-quaternion skinning, motion clips from
//! BVH and glTF, retargeting, animating the layered model, and skinned glTF export.

pub mod export;
pub mod motion;
pub mod skeleton;
pub mod weights;

pub use export::{ExportImage, ExportMesh, GltfExport, write_glb};
pub use motion::Clip;
pub use skeleton::{Joint, Pose, Rigid, Skeleton};
pub use weights::{Influences, MAX_INFLUENCES, SkinWeights, WeightRepairs};
