//! lm_mesh_create / lm_mesh_create_with_attributes with arbitrary arrays, counts and strides
//! (within the bytes given: the C contract is that the arrays hold what the counts say).
#![no_main]
use arbitrary::Arbitrary;
use layermesh::ffi::*;
use libfuzzer_sys::fuzz_target;

#[derive(Arbitrary, Debug)]
struct Input {
    positions: Vec<f32>,
    triangles: Vec<u32>,
    uvs: Vec<f32>,
    normals: Vec<f32>,
    stride_words: u8,
    vertex_slack: u8,
    with_attributes: bool,
    weld: bool,
}

fuzz_target!(|input: Input| {
    let stride_words = usize::from(input.stride_words % 6);
    let stride_bytes = stride_words * 4; // 0 = packed; 4 and 8 are invalid for float3
    let per = if stride_words == 0 { 3 } else { stride_words.max(1) };
    let max_vertices = if input.positions.len() >= 3 { (input.positions.len() - 3) / per + 1 } else { 0 };
    let vertex_count = max_vertices.saturating_sub(usize::from(input.vertex_slack % 3));
    let triangle_count = input.triangles.len() / 3;
    let mut mesh: *mut LmMesh = std::ptr::null_mut();
    let status = unsafe {
        if input.with_attributes {
            let uvs = if input.uvs.len() >= 2 * vertex_count { input.uvs.as_ptr() } else { std::ptr::null() };
            let normals =
                if input.normals.len() >= 3 * vertex_count { input.normals.as_ptr() } else { std::ptr::null() };
            lm_mesh_create_with_attributes(
                input.positions.as_ptr(),
                vertex_count,
                stride_bytes,
                uvs,
                0,
                normals,
                0,
                input.triangles.as_ptr(),
                triangle_count,
                &mut mesh,
            )
        } else {
            lm_mesh_create(input.positions.as_ptr(), vertex_count, stride_bytes, input.triangles.as_ptr(), triangle_count, &mut mesh)
        }
    };
    assert_ne!(status, LM_STATUS_INTERNAL, "a contained panic: {:?}", unsafe {
        std::ffi::CStr::from_ptr(lm_last_error_message())
    });
    if status == LM_STATUS_OK {
        assert!(!mesh.is_null());
        let mut report: LmTopologyReport = unsafe { std::mem::zeroed() };
        report.size = std::mem::size_of::<LmTopologyReport>() as u32;
        assert_eq!(unsafe { lm_mesh_topology(mesh, &mut report) }, LM_STATUS_OK);
        let n = unsafe { lm_mesh_vertex_count(mesh) };
        let mut out = vec![0f32; 3 * n];
        assert_eq!(unsafe { lm_mesh_copy_positions(mesh, out.as_mut_ptr(), out.len()) }, LM_STATUS_OK);
        if input.weld {
            let mut welded: *mut LmMesh = std::ptr::null_mut();
            let s = unsafe { lm_mesh_weld(mesh, 0.0, &mut welded, std::ptr::null_mut(), 0, std::ptr::null_mut()) };
            assert_ne!(s, LM_STATUS_INTERNAL);
            unsafe { lm_mesh_destroy(welded) };
        }
        unsafe { lm_mesh_destroy(mesh) };
    } else {
        assert!(mesh.is_null(), "an output written on failure");
    }
});
