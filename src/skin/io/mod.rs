//! The skin's file formats: BVH motion capture in, skinned glTF 2.0 models (skeleton, weights,
//! animations) in, and skinned .glb models out. The triangle meshes of the same files are read
//! by `mesh::io`; this folder reads and writes what a mesh format does not carry.

pub mod bvh;
pub mod glb;
pub mod gltf;
