//! OBJ reader: any bytes give a mesh or an error, never a panic, abort or unbounded allocation.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok((mesh, _)) = layermesh::mesh::io::read_obj(data, "fuzz.obj") {
        layermesh_fuzz_check(&mesh);
    }
});

fn layermesh_fuzz_check(mesh: &layermesh::Mesh) {
    // What the reader returns is a valid mesh: topology runs on it.
    let _ = layermesh::mesh::topology(mesh);
}
