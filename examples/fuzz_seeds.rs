//! Writes the fuzzers' seed corpora (fuzz/corpus/<target>/seed-*): small files made by the
//! project's own code, never the shared scans. Run from the project root:
//!
//!     cargo run --release --example fuzz_seeds
//!
//! The output is deterministic; the seeds are committed.

use std::ffi::CString;
use std::path::{Path, PathBuf};

use glam::Vec3;
use layermesh::Mesh;
use layermesh::displacement::atlas::{Atlas, AtlasOptions};
use layermesh::displacement::image::{DisplacementImage, write_displacement};
use layermesh::ffi::displacement::*;
use layermesh::ffi::*;
use layermesh::mesh::io::{Format, save_as};
use layermesh::param::{Param, ParamOptions};

fn octahedron() -> Mesh {
    let p = vec![Vec3::X, Vec3::NEG_X, Vec3::Y, Vec3::NEG_Y, Vec3::Z, Vec3::NEG_Z];
    let t = vec![[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]];
    Mesh::new(p, t).unwrap()
}

/// The octahedron with each triangle split in four, pushed onto the unit sphere.
fn sphere() -> Mesh {
    let o = octahedron();
    let mut p: Vec<Vec3> = o.positions().to_vec();
    let mut mid = std::collections::HashMap::new();
    let mut t = Vec::new();
    let mut m = |a: u32, b: u32, p: &mut Vec<Vec3>| {
        *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
            p.push(((p[a as usize] + p[b as usize]) * 0.5).normalize());
            p.len() as u32 - 1
        })
    };
    for &[a, b, c] in o.triangles() {
        let (ab, bc, ca) = (m(a, b, &mut p), m(b, c, &mut p), m(c, a, &mut p));
        t.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
    }
    Mesh::new(p, t).unwrap()
}

fn dir(root: &Path, target: &str) -> PathBuf {
    let d = root.join(target);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn main() {
    let root = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "fuzz/corpus".into()));
    let scratch = PathBuf::from("target/fuzz-seeds-scratch");
    std::fs::create_dir_all(&scratch).unwrap();
    let oct = octahedron();

    // OBJ: the writer's output, and a hand-written file with vt/vn, a quad, negative indices.
    let d = dir(&root, "read_obj");
    save_as(&oct, &d.join("seed-octahedron"), Format::Obj).unwrap();
    std::fs::write(
        d.join("seed-attributes"),
        "# quad with uvs and normals\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n\
         vn 0 0 1\nf 1/1/1 2/2/1 3/3/1 4/4/1\nf -4 -2 -1\ng part\ns off\nusemtl m\n",
    )
    .unwrap();

    // PLY in its three encodings.
    let d = dir(&root, "read_ply");
    save_as(&oct, &d.join("seed-ascii"), Format::PlyAscii).unwrap();
    save_as(&oct, &d.join("seed-binary-le"), Format::PlyBinaryLittleEndian).unwrap();
    save_as(&oct, &d.join("seed-binary-be"), Format::PlyBinaryBigEndian).unwrap();

    // GLB: a two-joint skinned octahedron with a displacement map, through the C ABI.
    let d = dir(&root, "read_gltf");
    unsafe {
        let mesh_p: Vec<f32> = oct.positions().iter().flat_map(|p| p.to_array()).collect();
        let mesh_t: Vec<u32> = oct.triangles().iter().flatten().copied().collect();
        let mut m = std::ptr::null_mut();
        assert_eq!(lm_mesh_create(mesh_p.as_ptr(), 6, 0, mesh_t.as_ptr(), 8, &mut m), LM_STATUS_OK);
        let parents = [-1i32, 0];
        let rot = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let tr = [0.0, -1.0, 0.0, 0.0, 1.0, 0.0];
        let mut sk = std::ptr::null_mut();
        assert_eq!(
            lm_skeleton_create(2, parents.as_ptr(), std::ptr::null(), rot.as_ptr(), tr.as_ptr(), &mut sk),
            LM_STATUS_OK
        );
        let joints: Vec<u32> = (0..6).flat_map(|v| [u32::from(v == 2), 0, 0, 0]).collect();
        let weights: Vec<f32> = (0..6).flat_map(|_| [1.0f32, 0.0, 0.0, 0.0]).collect();
        let mut skin = std::ptr::null_mut();
        assert_eq!(
            lm_skin_create(sk, m, joints.as_ptr(), weights.as_ptr(), &mut skin, std::ptr::null_mut()),
            LM_STATUS_OK
        );
        let path = CString::new(d.join("seed-skinned.glb").to_str().unwrap()).unwrap();
        let (no_detail, no_motion, no_atlas) = (std::ptr::null(), std::ptr::null(), std::ptr::null());
        assert_eq!(
            lm_export_gltf(path.as_ptr(), skin, no_detail, no_motion, no_atlas, std::ptr::null(), 0, 0),
            LM_STATUS_OK
        );
        let mut ao = lm_atlas_options_default();
        ao.width = 16;
        ao.height = 16;
        ao.gutter_texels = 1.0;
        let mut atlas = std::ptr::null_mut();
        assert_eq!(lm_atlas_generate(m, &ao, &mut atlas, std::ptr::null_mut()), LM_STATUS_OK);
        let map: Vec<f32> = (0..256).map(|i| (i % 5) as f32 * 0.01).collect();
        let path = CString::new(d.join("seed-with-map.glb").to_str().unwrap()).unwrap();
        assert_eq!(
            lm_export_gltf(path.as_ptr(), skin, no_detail, no_motion, atlas, map.as_ptr(), 16, 16),
            LM_STATUS_OK
        );
        lm_atlas_destroy(atlas);
        lm_skin_destroy(skin);
        lm_skeleton_destroy(sk);
        lm_mesh_destroy(m);
    }

    // BVH: two joints, two frames.
    let d = dir(&root, "read_bvh");
    std::fs::write(
        d.join("seed-two-joints"),
        "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
         \x20 JOINT Chest\n  {\n    OFFSET 0 5 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n    End Site\n    {\n      OFFSET 0 5 0\n    }\n  }\n}\n\
         MOTION\nFrames: 2\nFrame Time: 0.033333\n0 0 0 0 0 0 0 0 0\n1 2 3 10 20 30 5 -5 15\n",
    )
    .unwrap();

    // .lmp: a 32-triangle sphere over the octahedron.
    let d = dir(&root, "read_lmp");
    let (param, _) = Param::build(&oct, &sphere(), &ParamOptions::default(), None).unwrap();
    std::fs::write(d.join("seed-sphere"), param.to_bytes()).unwrap();

    // Maps: [format byte][u16 sidecar length][sidecar][image], PNG and EXR.
    let d = dir(&root, "read_map");
    let (atlas, _) =
        Atlas::generate(&oct, &AtlasOptions { width: 16, height: 16, gutter_texels: 1.0 }).unwrap();
    let image = DisplacementImage {
        width: 16,
        height: 16,
        values: (0..256).map(|i| (i % 7) as f32 * 0.01 - 0.02).collect(),
    };
    for (format, ext) in [(0u8, "png"), (1, "exr")] {
        let path = scratch.join(format!("map.{ext}"));
        let written = write_displacement(&path, &image, &atlas, None).unwrap();
        let side = std::fs::read(&written.sidecar_path).unwrap();
        let img = std::fs::read(&path).unwrap();
        let mut seed = vec![format];
        seed.extend((side.len() as u16).to_le_bytes());
        seed.extend(side);
        seed.extend(img);
        std::fs::write(d.join(format!("seed-{ext}")), seed).unwrap();
    }

    // Lock files: [vertex count / 37][text].
    let d = dir(&root, "read_locks");
    std::fs::write(d.join("seed-edges"), b"\x04# locked edges\n0 1\n\n2 3 # trailing comment\n").unwrap();
    std::fs::write(d.join("seed-vertices"), b"\x0117\n5\n36\n").unwrap();

    // The arbitrary-driven targets: a few deterministic byte strings.
    for (target, n) in [("mesh_create", 3u64), ("abi_sequence", 3)] {
        let d = dir(&root, target);
        for k in 0..n {
            let mut x = 0x9e37_79b9_7f4a_7c15u64 ^ k;
            let bytes: Vec<u8> = (0..64 * (k + 1))
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    x as u8
                })
                .collect();
            std::fs::write(d.join(format!("seed-{k}")), bytes).unwrap();
        }
    }
    println!("seeds written under {}", root.display());
}
