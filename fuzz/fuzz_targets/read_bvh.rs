//! BVH motion reader: skeleton and clip; a parsed clip is posed at its first frame.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok((skeleton, clip, _)) = layermesh::skin::read_bvh(data, "fuzz.bvh") {
        if let Some(pose) = clip.frames.first() {
            let _ = skeleton.world(pose);
        }
    }
});
