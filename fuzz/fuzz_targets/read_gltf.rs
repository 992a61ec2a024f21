//! glTF / GLB reader: the mesh reader and the skinned-model reader (skeleton, weights, clips).
//! No base directory, so external buffers are refused rather than read from disk.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok((mesh, _)) = layermesh::mesh::io::read_gltf(data, "fuzz.glb", None) {
        let _ = layermesh::mesh::topology(&mesh);
    }
    let _ = layermesh::skin::read_gltf_model(data, "fuzz.glb", None);
});
