//! PLY reader (ASCII and both binary encodings).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok((mesh, _)) = layermesh::mesh::io::read_ply(data, "fuzz.ply") {
        let _ = layermesh::mesh::topology(&mesh);
    }
});
