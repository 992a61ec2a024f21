use super::super::Format;
use super::super::test_util::Rng;
use super::super::{load, save, save_as, test_data_dir};
use super::document::{CHUNK_BIN, CHUNK_JSON, base64_decode, percent_decode};
use super::*;

const NAME: &str = "t.glb";

/// A GLB file from a JSON string and BIN bytes (no BIN chunk if `bin` is empty); both
/// padded to 4 bytes as the spec asks.
fn glb(json: &str, bin: &[u8]) -> Vec<u8> {
    let mut j = json.as_bytes().to_vec();
    while !j.len().is_multiple_of(4) {
        j.push(b' ');
    }
    let mut b = bin.to_vec();
    while !b.len().is_multiple_of(4) {
        b.push(0);
    }
    let total = 12 + 8 + j.len() + if b.is_empty() { 0 } else { 8 + b.len() };
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_JSON.to_le_bytes());
    out.extend_from_slice(&j);
    if !b.is_empty() {
        out.extend_from_slice(&(b.len() as u32).to_le_bytes());
        out.extend_from_slice(&CHUNK_BIN.to_le_bytes());
        out.extend_from_slice(&b);
    }
    out
}

fn f32s(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn u16s(values: &[u16]) -> Vec<u8> {
    values.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn base64_encode(data: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::new();
    for c in data.chunks(3) {
        let n = (u32::from(c[0]) << 16)
            | (u32::from(*c.get(1).unwrap_or(&0)) << 8)
            | u32::from(*c.get(2).unwrap_or(&0));
        for k in 0..4 {
            if k <= c.len() {
                s.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                s.push('=');
            }
        }
    }
    s
}

const TRIANGLE: [f32; 9] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];

/// One triangle: positions (36 bytes) then u16 indices (6 bytes, padded to 8) in buffer 0;
/// `nodes` and `extra` (extra top-level members, with a leading comma) spliced in.
fn triangle_json(nodes: &str, extra: &str, buffer: &str) -> String {
    format!(
        r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":{nodes},
        "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}]}}],
        "accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3"}},
                     {{"bufferView":1,"componentType":5123,"count":3,"type":"SCALAR"}}],
        "bufferViews":[{{"buffer":0,"byteLength":36}},{{"buffer":0,"byteOffset":36,"byteLength":6}}],
        "buffers":[{buffer}]{extra}}}"#
    )
}

fn triangle_bin() -> Vec<u8> {
    let mut bin = f32s(&TRIANGLE);
    bin.extend(u16s(&[0, 1, 2]));
    bin
}

fn triangle_glb(nodes: &str) -> Vec<u8> {
    glb(&triangle_json(nodes, "", r#"{"byteLength":42}"#), &triangle_bin())
}

fn read(bytes: &[u8]) -> Result<(Mesh, LoadReport)> {
    read_gltf(bytes, NAME, None)
}

fn parse_err(bytes: &[u8]) -> (String, String) {
    match read(bytes) {
        Err(Error::Parse { path, location, message }) => {
            assert_eq!(path, NAME);
            (location, message)
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
}

fn unsupported(bytes: &[u8]) -> String {
    match read(bytes) {
        Err(Error::Unsupported(m)) => m,
        other => panic!("expected Unsupported, got {other:?}"),
    }
}

fn close(a: Vec3, b: Vec3) -> bool {
    (a - b).abs().max_element() < 1e-6
}

/// CesiumMan: counts, attributes, the Y-up placement by the root node, the uv flip.
#[test]
fn cesium_man() {
    let Some(dir) = test_data_dir() else { return };
    let path = dir.join("CesiumMan.glb");
    let (mesh, report) = load(&path).unwrap();
    assert_eq!(mesh.vertex_count(), 3_273);
    assert_eq!(mesh.triangle_count(), 4_672);
    assert!(mesh.uvs().is_some() && mesh.normals().is_some());
    assert_eq!(report, LoadReport { format: Format::Glb, ..LoadReport::default() });
    let (lo, hi) = mesh.bbox();
    let size = hi - lo;
    eprintln!("CesiumMan bbox {lo:?} .. {hi:?}");
    assert!((size.y - 1.507).abs() < 0.01, "height along y: {size:?}");
    assert!(lo.y.abs() < 0.01, "feet at y = 0: {lo:?}");
    assert!((size.x - 0.312).abs() < 0.01 && (size.z - 1.138).abs() < 0.01, "{size:?}");
    assert!(((hi - lo).length() - 1.914).abs() < 0.01);
    let (welded, _) = mesh.weld(0.0).unwrap();
    assert_eq!(welded.vertex_count(), 2_338);

    // Through the accessor layer: mesh space is Z-up, the root matrix maps (x, y, z) to
    // (x, z, -y); uvs are (u, 1 - v); normals are rotated the same way and unit length.
    let bytes = std::fs::read(&path).unwrap();
    let doc = Document::parse(&bytes, "CesiumMan.glb", None).unwrap();
    let raw_positions = read_accessor_f32(&doc, 3).unwrap();
    let raw_normals = read_accessor_f32(&doc, 2).unwrap();
    let raw_uvs = read_accessor_f32(&doc, 4).unwrap();
    let indices = read_accessor_u32(&doc, 0).unwrap();
    assert_eq!((raw_positions.len(), raw_uvs.len(), indices.len()), (3 * 3_273, 2 * 3_273, 3 * 4_672));
    for i in [0usize, 1, 1000, 3272] {
        let p = Vec3::from_slice(&raw_positions[3 * i..]);
        assert!(close(mesh.positions()[i], Vec3::new(p.x, p.z, -p.y)), "vertex {i}");
        let n = Vec3::from_slice(&raw_normals[3 * i..]).normalize();
        assert!(close(mesh.normals().unwrap()[i], Vec3::new(n.x, n.z, -n.y)), "normal {i}");
        assert_eq!(mesh.uvs().unwrap()[i], Vec2::new(raw_uvs[2 * i], 1.0 - raw_uvs[2 * i + 1]));
    }
    assert_eq!(mesh.triangles()[0], [indices[0], indices[1], indices[2]]);
    // The skin's inverse bind matrices read as MAT4 (19 joints).
    let ibm = doc.accessor(82).unwrap();
    assert_eq!((ibm.ty, ibm.count, ibm.element_size()), (AccessorType::Mat4, 19, 64));
    assert_eq!(read_accessor_f32(&doc, 82).unwrap().len(), 19 * 16);
    // JOINTS_0: unsigned shorts, VEC4, interleaved (stride 8) with TEXCOORD_0.
    let joints = read_accessor_u32(&doc, 1).unwrap();
    assert_eq!(joints.len(), 4 * 3_273);
    assert!(joints.iter().all(|&j| j < 19));
    let placed = scene_nodes(&doc).unwrap();
    assert_eq!(placed.len(), 22);
    assert_eq!(placed[0].node, 0);
    // The skinned-mesh decision: at the stored rest pose, joint world x inverse bind is the
    // mesh node's world matrix for every joint, so skinning would place the mesh as read.
    let world_of = |n: usize| placed.iter().find(|p| p.node == n).unwrap().world;
    let joints = doc.references(doc.object("skins", 0).unwrap(), "joints", "nodes", "skins[0]").unwrap();
    let ibm = read_accessor_f32(&doc, 82).unwrap();
    assert_eq!(joints.len(), 19);
    for (k, &j) in joints.iter().enumerate() {
        let inverse_bind = DMat4::from_cols_array(&std::array::from_fn(|i| f64::from(ibm[16 * k + i])));
        assert!((world_of(j) * inverse_bind).abs_diff_eq(world_of(1), 1e-4), "joint {k}");
    }
    assert!(world_of(1).abs_diff_eq(
        DMat4::from_cols_array(&[1., 0., 0., 0., 0., 0., -1., 0., 0., 1., 0., 0., 0., 0., 0., 1.]),
        0.0
    ));
}

#[test]
fn single_triangle() {
    let (m, r) = read(&triangle_glb(r#"[{"mesh":0}]"#)).unwrap();
    assert_eq!(m.positions(), &[Vec3::ZERO, Vec3::X, Vec3::Y]);
    assert_eq!(m.triangles(), &[[0, 1, 2]]);
    assert!(m.uvs().is_none() && m.normals().is_none());
    assert_eq!(r, LoadReport { format: Format::Glb, ..LoadReport::default() });
    // The same as plain JSON with the buffer in a data URI.
    let uri = format!(
        r#"{{"byteLength":42,"uri":"data:application/octet-stream;base64,{}"}}"#,
        base64_encode(&triangle_bin())
    );
    let json = triangle_json(r#"[{"mesh":0}]"#, "", &uri);
    let (m2, r2) = read_gltf(json.as_bytes(), "t.gltf", None).unwrap();
    assert_eq!(m2, m);
    assert_eq!(r2.format, Format::Gltf);
    let json = json.replace("application/octet-stream", "application/gltf-buffer");
    assert_eq!(read_gltf(format!("\u{feff} \n{json}").as_bytes(), "t.gltf", None).unwrap().0, m);
}

#[test]
fn base64_decoder() {
    for (text, bytes) in [
        ("", &b""[..]),
        ("Zg==", b"f"),
        ("Zm8=", b"fo"),
        ("Zm9v", b"foo"),
        ("Zm9vYg", b"foob"),
        ("Zm9vYmE=", b"fooba"),
        ("Zm9vYmFy", b"foobar"),
        ("-_8=", &[0xfb, 0xff]),
        ("+/8=", &[0xfb, 0xff]),
    ] {
        assert_eq!(base64_decode(text.as_bytes()).unwrap(), bytes, "{text}");
    }
    let all: Vec<u8> = (0..=255).collect();
    assert_eq!(base64_decode(base64_encode(&all).as_bytes()).unwrap(), all);
    assert!(base64_decode(b"Zm9v!").unwrap_err().contains("'!' at position 4"));
    assert!(base64_decode(b"Z").unwrap_err().contains("lone"));
    assert!(base64_decode(b"Zg==Zg==").unwrap_err().contains("after '=' padding"));
    assert!(base64_decode(b"Zg===").is_err());
    assert_eq!(percent_decode("a%20b%2Fc.bin").unwrap(), "a b/c.bin");
    assert!(percent_decode("a%2").is_err() && percent_decode("a%zz").is_err());
}

#[test]
fn node_transforms_compose() {
    // Parent: TRS (translate (10, 0, 0), 90 degrees about z, scale 2); child: matrix
    // translating by (0, 1, 0), holding the mesh. Vertex (1, 0, 0) -> (1, 1, 0) -> (2, 2, 0)
    // -> (-2, 2, 0) -> (8, 2, 0).
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let nodes = format!(
        r#"[{{"children":[1],"translation":[10,0,0],"rotation":[0,0,{h},{h}],"scale":[2,2,2]}},
           {{"mesh":0,"matrix":[1,0,0,0, 0,1,0,0, 0,0,1,0, 0,1,0,1]}}]"#
    );
    let (m, _) = read(&triangle_glb(&nodes)).unwrap();
    let expected = [Vec3::new(8.0, 0.0, 0.0), Vec3::new(8.0, 2.0, 0.0), Vec3::new(6.0, 0.0, 0.0)];
    for (p, e) in m.positions().iter().zip(expected) {
        assert!(close(*p, e), "{p} vs {e}");
    }
    assert_eq!(m.triangles(), &[[0, 1, 2]], "a rotation keeps the winding");
    // Rotation by 180 degrees about z is exact: positions compare bit for bit.
    let nodes = r#"[{"children":[1],"translation":[10,0,0],"rotation":[0,0,1,0],"scale":[2,2,2]},
                    {"mesh":0,"translation":[0,1,0]}]"#;
    let (m, _) = read(&triangle_glb(nodes)).unwrap();
    assert_eq!(
        m.positions(),
        &[Vec3::new(10.0, -2.0, 0.0), Vec3::new(8.0, -2.0, 0.0), Vec3::new(10.0, -4.0, 0.0)]
    );
    // A mirror (negative determinant) reverses the winding.
    let (m, _) = read(&triangle_glb(r#"[{"mesh":0,"scale":[-1,1,1]}]"#)).unwrap();
    assert_eq!(m.positions()[1], Vec3::new(-1.0, 0.0, 0.0));
    assert_eq!(m.triangles(), &[[0, 2, 1]]);
    // The same mesh in two nodes is instanced twice; `scene` picks the scene; without
    // scenes every root node is drawn.
    let json = triangle_json(
        r#"[{"mesh":0},{"mesh":0,"translation":[0,0,5]},{"children":[1]}]"#,
        "",
        r#"{"byteLength":42}"#,
    );
    let two = json.replace(
        r#""scene":0,"scenes":[{"nodes":[0]}]"#,
        r#""scene":1,"scenes":[{"nodes":[0]},{"nodes":[0,2]}]"#,
    );
    let (m, _) = read(&glb(&two, &triangle_bin())).unwrap();
    assert_eq!(m.vertex_count(), 6);
    assert_eq!(m.triangles(), &[[0, 1, 2], [3, 4, 5]]);
    assert_eq!(m.positions()[4], Vec3::new(1.0, 0.0, 5.0));
    let none = json.replace(r#""scene":0,"scenes":[{"nodes":[0]}],"#, "");
    let (m, _) = read(&glb(&none, &triangle_bin())).unwrap();
    assert_eq!(m.vertex_count(), 6, "roots 0 and 2 (node 1 is a child)");
    // Normals use the inverse transpose: scale x by 2, the normal (1, 1, 0) becomes
    // (0.5, 1, 0), renormalised.
    let json = r#"{"asset":{"version":"2.0"},"nodes":[{"mesh":0,"scale":[2,1,1]}],
        "meshes":[{"primitives":[{"attributes":{"POSITION":0,"NORMAL":1}}]}],
        "accessors":[{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3"},
                     {"bufferView":0,"byteOffset":36,"componentType":5126,"count":3,"type":"VEC3"}],
        "bufferViews":[{"buffer":0,"byteLength":72}],"buffers":[{"byteLength":72}]}"#;
    let s = std::f32::consts::FRAC_1_SQRT_2;
    let mut bin = f32s(&TRIANGLE);
    bin.extend(f32s(&[s, s, 0.0, s, s, 0.0, 0.0, 0.0, 1.0]));
    let (m, _) = read(&glb(json, &bin)).unwrap();
    let n = m.normals().unwrap();
    assert!(close(n[0], Vec3::new(1.0, 2.0, 0.0) / 5f32.sqrt()), "{}", n[0]);
    assert!(close(n[2], Vec3::Z));
    assert_eq!(m.triangles(), &[[0, 1, 2]], "non-indexed: implicit indices");
}

/// Five vertices on a zigzag, used by several primitives with different modes.
fn modes_json(primitives: &str) -> String {
    format!(
        r#"{{"asset":{{"version":"2.0"}},"nodes":[{{"mesh":0}}],"meshes":[{{"primitives":[{primitives}]}}],
        "accessors":[{{"bufferView":0,"componentType":5126,"count":5,"type":"VEC3"}},
                     {{"bufferView":1,"componentType":5121,"count":6,"type":"SCALAR"}},
                     {{"bufferView":0,"componentType":5126,"count":5,"type":"VEC3"}}],
        "bufferViews":[{{"buffer":0,"byteLength":60}},{{"buffer":0,"byteOffset":60,"byteLength":6}}],
        "buffers":[{{"byteLength":66}}]}}"#
    )
}

fn modes_bin(indices: [u8; 6]) -> Vec<u8> {
    let mut bin = f32s(&[0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 2.0, 0.0, 0.0]);
    bin.extend_from_slice(&indices);
    bin
}

#[test]
fn strips_fans_points_and_lines() {
    // Strip 0 1 2 3 4: (0 1 2), (1 3 2), (2 3 4) -- glTF's odd-triangle order (v_i, v_i+2, v_i+1).
    let json = modes_json(r#"{"attributes":{"POSITION":0},"mode":5}"#);
    let (m, r) = read(&glb(&json, &modes_bin([0; 6]))).unwrap();
    assert_eq!(m.triangles(), &[[0, 1, 2], [1, 3, 2], [2, 3, 4]]);
    assert_eq!((r.strips_read, r.dropped_triangles), (1, 0));
    // Indexed strip with a degenerate join; a fan; points and lines skipped; normals only
    // on some primitives are dropped.
    let json = modes_json(
        r#"{"attributes":{"POSITION":0},"indices":1,"mode":5},
           {"attributes":{"POSITION":0},"indices":1,"mode":6},
           {"attributes":{"POSITION":0},"mode":0},
           {"attributes":{"POSITION":0},"indices":1,"mode":1},
           {"attributes":{"POSITION":2,"NORMAL":0},"mode":4,"indices":1}"#,
    );
    let (m, r) = read(&glb(&json, &modes_bin([0, 1, 2, 2, 3, 4]))).unwrap();
    // Strip: (0 1 2), (1 2 2) dropped, (2 2 3) dropped, (2 4 3) (odd). Fan: (0 1 2),
    // (0 2 2) dropped, (0 2 3), (0 3 4). Triangles: (0 1 2), (2 3 4).
    assert_eq!(
        m.triangles(),
        &[[0, 1, 2], [2, 4, 3], [5, 6, 7], [5, 7, 8], [5, 8, 9], [10, 11, 12], [12, 13, 14]]
    );
    assert_eq!(m.vertex_count(), 15, "three triangle primitives of five vertices");
    assert_eq!(r.strips_read, 1);
    assert_eq!(r.dropped_triangles, 3);
    assert_eq!(r.triangulated_polygons, 1);
    assert_eq!(r.skipped_primitives, 2);
    assert_eq!(r.dropped_attributes, vec!["normals"]);
    assert!(m.normals().is_none());
    // A fan of two vertices is a dropped face; a mode beyond 6 is an error.
    let json = modes_json(
        r#"{"attributes":{"POSITION":0},"mode":4},{"attributes":{"POSITION":0},"indices":3,"mode":6}"#,
    )
    .replace(r#"{"bufferView":0,"componentType":5126,"count":5,"type":"VEC3"}]"#,
             r#"{"bufferView":0,"componentType":5126,"count":5,"type":"VEC3"},{"bufferView":1,"componentType":5121,"count":2,"type":"SCALAR"}]"#);
    let bin = modes_bin([0, 1, 2, 3, 4, 0]);
    let (loc, msg) = parse_err(&glb(&json, &bin));
    assert_eq!(
        (loc.as_str(), msg.as_str()),
        ("meshes[0].primitives[0]", "TRIANGLES primitive has 5 indices, not a multiple of 3")
    );
    let json = json.replace(r#""mode":4"#, r#""mode":5"#);
    let (_, r) = read(&glb(&json, &bin)).unwrap();
    assert_eq!((r.dropped_faces, r.strips_read), (1, 1));
    let (loc, msg) = parse_err(&glb(&json.replace(r#""mode":5"#, r#""mode":7"#), &bin));
    assert_eq!(
        (loc.as_str(), msg.as_str()),
        ("meshes[0].primitives[0]", "unknown primitive mode 7 (expected 0 to 6)")
    );
    // Only points: nothing usable.
    let json = modes_json(r#"{"attributes":{"POSITION":0},"mode":0}"#);
    let (loc, msg) = parse_err(&glb(&json, &bin));
    assert_eq!(loc, "end of file");
    assert!(
        msg.starts_with("no usable triangles (1 mesh instances, 0 vertices, 1 skipped primitives"),
        "{msg}"
    );
}

#[test]
fn index_component_types() {
    for (code, size) in [(5121, 1usize), (5123, 2), (5125, 4)] {
        let json = triangle_json(r#"[{"mesh":0}]"#, "", r#"{"byteLength":48}"#)
            .replace(r#""componentType":5123"#, &format!(r#""componentType":{code}"#))
            .replace(r#""byteLength":6"#, &format!(r#""byteLength":{}"#, 3 * size));
        let mut bin = f32s(&TRIANGLE);
        for i in [2u32, 0, 1] {
            bin.extend_from_slice(&i.to_le_bytes()[..size]);
        }
        bin.resize(48, 0);
        let (m, _) = read(&glb(&json, &bin)).unwrap();
        assert_eq!(m.triangles(), &[[2, 0, 1]], "componentType {code}");
    }
    // Signed or float indices are errors naming the accessor.
    let json = triangle_json(r#"[{"mesh":0}]"#, "", r#"{"byteLength":42}"#)
        .replace(r#""componentType":5123"#, r#""componentType":5122"#);
    let (loc, msg) = parse_err(&glb(&json, &triangle_bin()));
    assert_eq!(loc, "accessors[1]");
    assert_eq!(msg, "expected an unsigned integer componentType (5121, 5123 or 5125), found 5122 (short)");
}

#[test]
fn normalized_texcoords_and_interleaving() {
    // One interleaved view (stride 16): position f32 x3 + uv u16 x2; the view starts at
    // byte 8 of the buffer and the uv accessor at byte 12 of the view.
    let json = r#"{"asset":{"version":"2.0"},"nodes":[{"mesh":0}],
        "meshes":[{"primitives":[{"attributes":{"POSITION":0,"TEXCOORD_0":1}}]}],
        "accessors":[{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3"},
                     {"bufferView":0,"byteOffset":12,"componentType":5123,"normalized":true,"count":3,"type":"VEC2"}],
        "bufferViews":[{"buffer":0,"byteOffset":8,"byteLength":48,"byteStride":16}],
        "buffers":[{"byteLength":56}]}"#;
    let uvs: [[u16; 2]; 3] = [[0, 0], [65535, 32768], [16384, 65535]];
    let mut bin = vec![0xAAu8; 8];
    for (p, uv) in TRIANGLE.chunks(3).zip(uvs) {
        bin.extend(f32s(p));
        bin.extend(u16s(&uv));
    }
    let (m, r) = read(&glb(json, &bin)).unwrap();
    assert_eq!(m.positions(), &[Vec3::ZERO, Vec3::X, Vec3::Y]);
    let n = |c: u16| f32::from(c) / 65535.0;
    let expected: Vec<Vec2> = uvs.iter().map(|&[u, v]| Vec2::new(n(u), 1.0 - n(v))).collect();
    assert_eq!(m.uvs().unwrap(), expected.as_slice());
    assert_eq!(m.uvs().unwrap()[0], Vec2::new(0.0, 1.0), "glTF's v = 0 (top) is layermesh's v = 1");
    assert_eq!(m.uvs().unwrap()[2].y, 0.0);
    assert!(r.dropped_attributes.is_empty());
    // Signed normalized values clamp at -1; unnormalized bytes are plain numbers.
    let json = r#"{"asset":{"version":"2.0"},"accessors":[
        {"bufferView":0,"componentType":5120,"normalized":true,"count":4,"type":"SCALAR"},
        {"bufferView":0,"componentType":5121,"count":4,"type":"SCALAR"},
        {"bufferView":0,"componentType":5122,"normalized":true,"count":2,"type":"SCALAR"}],
        "bufferViews":[{"buffer":0,"byteLength":4}],"buffers":[{"byteLength":4}]}"#;
    let bytes = glb(json, &[0x80, 0x81, 0x7f, 0x00]);
    let doc = Document::parse(&bytes, NAME, None).unwrap();
    assert_eq!(read_accessor_f32(&doc, 0).unwrap(), vec![-1.0, -1.0, 1.0, 0.0]);
    assert_eq!(read_accessor_f32(&doc, 1).unwrap(), vec![128.0, 129.0, 127.0, 0.0]);
    assert_eq!(read_accessor_u32(&doc, 1).unwrap(), vec![128, 129, 127, 0]);
    assert_eq!(read_accessor_f32(&doc, 2).unwrap(), vec![-32384.0f32 / 32767.0, 127.0 / 32767.0]);
    assert!(matches!(read_accessor_u32(&doc, 0), Err(Error::Parse { .. })));
    // MAT2 of bytes: columns padded to 4 bytes.
    let json = r#"{"asset":{"version":"2.0"},"accessors":[
        {"bufferView":0,"componentType":5121,"count":2,"type":"MAT2"}],
        "bufferViews":[{"buffer":0,"byteLength":16}],"buffers":[{"byteLength":16}]}"#;
    let bytes = glb(json, &[1, 2, 9, 9, 3, 4, 9, 9, 5, 6, 9, 9, 7, 8, 9, 9]);
    let doc = Document::parse(&bytes, NAME, None).unwrap();
    assert_eq!(doc.accessor(0).unwrap().element_size(), 8);
    assert_eq!(read_accessor_u32(&doc, 0).unwrap(), vec![1, 2, 3, 4, 5, 6, 7, 8]);
}

#[test]
fn external_buffers_and_load_by_extension() {
    let dir = std::env::temp_dir().join(format!(
        "layermesh-gltf-test-{}-{}",
        std::process::id(),
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    // .glb picked by extension.
    let glb_path = dir.join("tri.GLB");
    std::fs::write(&glb_path, triangle_glb(r#"[{"mesh":0}]"#)).unwrap();
    let (m, r) = load(&glb_path).unwrap();
    assert_eq!((m.triangle_count(), r.format), (1, Format::Glb));
    // .gltf with an external buffer next to it (name percent-escaped).
    std::fs::write(dir.join("tri data.bin"), triangle_bin()).unwrap();
    let json = triangle_json(r#"[{"mesh":0}]"#, "", r#"{"byteLength":42,"uri":"tri%20data.bin"}"#);
    let gltf_path = dir.join("tri.gltf");
    std::fs::write(&gltf_path, &json).unwrap();
    let (m2, r2) = load(&gltf_path).unwrap();
    assert_eq!(m2, m);
    assert_eq!(r2.format, Format::Gltf);
    // Without a base directory, or with a missing file.
    match read_gltf(json.as_bytes(), "t.gltf", None) {
        Err(Error::Unsupported(msg)) => assert!(msg.contains("'tri%20data.bin'"), "{msg}"),
        other => panic!("{other:?}"),
    }
    let missing = json.replace("tri%20data.bin", "nothere.bin");
    match read_gltf(missing.as_bytes(), "t.gltf", Some(&dir)) {
        Err(Error::Io { path, message }) => {
            assert!(path.ends_with("nothere.bin"), "{path}");
            assert!(message.starts_with("cannot read buffers[0] of t.gltf"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    let directory = json.replace("tri%20data.bin", ".");
    match read_gltf(directory.as_bytes(), "t.gltf", Some(&dir)) {
        Err(Error::Io { message, .. }) => assert!(message.ends_with("not a regular file"), "{message}"),
        other => panic!("{other:?}"),
    }
    let absolute = json.replace("tri%20data.bin", "https://example.com/b.bin");
    assert!(matches!(read_gltf(absolute.as_bytes(), "t.gltf", Some(&dir)), Err(Error::Unsupported(_))));
    // Writing glTF is not supported (yet), and leaves no file behind.
    let m = m2;
    for (path, how) in [
        (dir.join("out.glb"), 0),
        (dir.join("out.gltf"), 0),
        (dir.join("out.obj"), 1),
        (dir.join("o2.obj"), 2),
    ] {
        let result = match how {
            0 => save(&m, &path),
            1 => save_as(&m, &path, Format::Glb),
            _ => save_as(&m, &path, Format::Gltf),
        };
        match result {
            Err(Error::Unsupported(msg)) => assert!(msg.contains("glTF"), "{msg}"),
            other => panic!("{other:?}"),
        }
        assert!(!path.exists());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn malformed_containers() {
    let good = triangle_glb(r#"[{"mesh":0}]"#);
    // Bad magic, neither GLB nor JSON.
    let mut bad = good.clone();
    bad[3] = b'X';
    assert_eq!(
        parse_err(&bad),
        ("byte 0".into(), "not a glTF file: no GLB magic 'glTF' and not a JSON object".into())
    );
    assert_eq!(parse_err(b"").0, "byte 0");
    // Version 1 containers are unsupported.
    let mut v1 = good.clone();
    v1[4] = 1;
    assert!(unsupported(&v1).contains("GLB container version 1"));
    // Truncated: the header's length is beyond the file; a short header.
    let cut = &good[..good.len() - 4];
    assert_eq!(
        parse_err(cut),
        (
            "byte 8".into(),
            format!(
                "the GLB header declares {} bytes, but the file has {} (truncated?)",
                good.len(),
                cut.len()
            )
        )
    );
    assert_eq!(parse_err(&good[..10]).0, "byte 0");
    // Truncated chunk: the BIN chunk declares more than the GLB holds.
    let json_len = u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
    let bin_at = 20 + json_len;
    let mut long = good.clone();
    long[bin_at..bin_at + 4].copy_from_slice(&100u32.to_le_bytes());
    let (loc, msg) = parse_err(&long);
    assert_eq!(loc, format!("byte {bin_at}"));
    assert_eq!(
        msg,
        format!(
            "chunk 1 (BIN) declares 100 bytes from byte {}, but the GLB ends at byte {} (truncated?)",
            bin_at + 8,
            good.len()
        )
    );
    // A misaligned chunk length; a truncated chunk header; a first chunk that is not JSON.
    let mut odd = good.clone();
    odd[12..16].copy_from_slice(&((json_len - 1) as u32).to_le_bytes());
    let (loc, msg) = parse_err(&odd);
    assert_eq!(loc, "byte 12");
    assert!(msg.contains("not a multiple of 4"), "{msg}");
    let mut short = good[..bin_at + 4].to_vec();
    short[8..12].copy_from_slice(&((bin_at + 4) as u32).to_le_bytes());
    let (loc, msg) = parse_err(&short);
    assert_eq!(loc, format!("byte {bin_at}"));
    assert!(msg.starts_with("truncated chunk header"), "{msg}");
    let mut swapped = good.clone();
    swapped[16..20].copy_from_slice(&CHUNK_BIN.to_le_bytes());
    assert_eq!(parse_err(&swapped), ("byte 12".into(), "the first chunk must be JSON, found BIN".into()));
    // No BIN chunk for buffer 0.
    let (loc, msg) = parse_err(&glb(&triangle_json(r#"[{"mesh":0}]"#, "", r#"{"byteLength":42}"#), &[]));
    assert_eq!(
        (loc.as_str(), msg.as_str()),
        ("buffers[0]", "buffer has no uri and the GLB file has no BIN chunk")
    );
    // An unknown chunk after BIN is skipped.
    let mut extra = good.clone();
    extra.extend_from_slice(&4u32.to_le_bytes());
    extra.extend_from_slice(b"XTRA");
    extra.extend_from_slice(b"abcd");
    let total = extra.len() as u32;
    extra[8..12].copy_from_slice(&total.to_le_bytes());
    assert!(read(&extra).is_ok());
}

#[test]
fn malformed_documents() {
    let nodes = r#"[{"mesh":0}]"#;
    let buffer = r#"{"byteLength":42}"#;
    let bin = triangle_bin();
    let with = |from: &str, to: &str| {
        let json = triangle_json(nodes, "", buffer);
        assert!(json.contains(from), "{from}");
        glb(&json.replacen(from, to, 1), &bin)
    };
    // JSON syntax error.
    let (loc, msg) = parse_err(&with(r#""scene":0,"#, r#""scene":0,,"#));
    assert_eq!(loc, "JSON");
    assert_eq!(msg, "invalid JSON: key must be a string at line 1 column 38");
    assert_eq!(
        parse_err(&glb("[1, 2]", &[])),
        ("JSON".into(), "the top level is an array, expected an object".into())
    );
    let (loc, msg) = parse_err(b"{\"asset\":{}}");
    assert_eq!((loc.as_str(), msg.as_str()), ("asset", "missing required property asset.version"));
    assert!(unsupported(&with(r#""version":"2.0""#, r#""version":"1.0""#)).contains("glTF version 1.0"));
    let required = triangle_json(nodes, r#","extensionsRequired":["KHR_draco_mesh_compression"]"#, buffer);
    assert!(unsupported(&glb(&required, &bin)).contains("KHR_draco_mesh_compression"));
    let required = triangle_json(nodes, r#","extensionsRequired":["KHR_materials_unlit"]"#, buffer);
    assert!(read(&glb(&required, &bin)).is_ok());
    // Accessor out of its buffer view's bounds.
    let (loc, msg) = parse_err(&with(r#""count":3,"type":"VEC3""#, r#""count":4,"type":"VEC3""#));
    assert_eq!(loc, "accessors[0]");
    assert_eq!(
        msg,
        "4 elements of 12 bytes (stride 12) from byteOffset 0 need 48 bytes, but bufferViews[0] has 36"
    );
    let (loc, _) =
        parse_err(&with(r#""count":3,"type":"VEC3""#, r#""count":18446744073709551615,"type":"VEC3""#));
    assert_eq!(loc, "accessors[0]");
    let (loc, msg) =
        parse_err(&with(r#""count":3,"type":"VEC3""#, r#""count":3,"type":"VEC3","byteOffset":4"#));
    assert_eq!(loc, "accessors[0]");
    assert!(msg.ends_with("need 40 bytes, but bufferViews[0] has 36"), "{msg}");
    // Buffer view out of its buffer's bounds; stride smaller than an element.
    let (loc, msg) =
        parse_err(&with(r#""byteOffset":36,"byteLength":6"#, r#""byteOffset":40,"byteLength":6"#));
    assert_eq!(
        (loc.as_str(), msg.as_str()),
        ("bufferViews[1]", "byteOffset 40 + byteLength 6 is beyond the 42 bytes of buffers[0]")
    );
    let (loc, msg) = parse_err(&with(r#""byteLength":36}"#, r#""byteLength":36,"byteStride":8}"#));
    assert_eq!(loc, "accessors[0]");
    assert!(msg.contains("byteStride 8 is smaller than the 12-byte VEC3 float elements"), "{msg}");
    let (loc, msg) = parse_err(&with(r#"{"byteLength":42}"#, r#"{"byteLength":50}"#));
    assert_eq!(
        (loc.as_str(), msg.as_str()),
        ("buffers[0]", "byteLength is 50, but the buffer data has only 44 bytes")
    );
    // Index out of range.
    let mut bad_index = bin.clone();
    bad_index[40..42].copy_from_slice(&3u16.to_le_bytes());
    let (loc, msg) = parse_err(&glb(&triangle_json(nodes, "", buffer), &bad_index));
    assert_eq!(
        (loc.as_str(), msg.as_str()),
        ("meshes[0].primitives[0]", "index 3 (element 2 of accessors[1]) is out of range (3 vertices)")
    );
    // Missing POSITION; wrong attribute type; attribute reference out of range.
    let (loc, msg) = parse_err(&with(r#""POSITION":0"#, r#""NORMAL":0"#));
    assert_eq!((loc.as_str(), msg.as_str()), ("meshes[0].primitives[0]", "no POSITION attribute"));
    let (loc, msg) = parse_err(&with(r#""POSITION":0"#, r#""POSITION":0,"TEXCOORD_0":0"#));
    assert_eq!(
        (loc.as_str(), msg.as_str()),
        ("meshes[0].primitives[0]", "attribute TEXCOORD_0 must be VEC2, but accessors[0] is VEC3")
    );
    let (loc, msg) = parse_err(&with(r#""POSITION":0"#, r#""POSITION":7"#));
    assert_eq!(
        (loc.as_str(), msg.as_str()),
        ("meshes[0].primitives[0]", "POSITION refers to accessors[7], but the file has 2 accessors")
    );
    // Sparse accessors and accessors without a view are unsupported.
    let sparse = with(r#""count":3,"type":"VEC3""#, r#""count":3,"type":"VEC3","sparse":{"count":1}"#);
    assert_eq!(unsupported(&sparse), "t.glb: accessors[0]: sparse accessors are not supported");
    assert!(unsupported(&with(r#""bufferView":0,"#, "")).contains("without a bufferView"));
    // Bad component type, bad node references, cycles, bad transforms.
    let (loc, msg) = parse_err(&with(r#""componentType":5126"#, r#""componentType":5130"#));
    assert_eq!(loc, "accessors[0]");
    assert!(msg.starts_with("unknown componentType 5130"), "{msg}");
    let (loc, msg) = parse_err(&with(r#""mesh":0"#, r#""mesh":5"#));
    assert_eq!(
        (loc.as_str(), msg.as_str()),
        ("nodes[0]", "mesh refers to meshes[5], but the file has 1 meshes")
    );
    let (loc, msg) = parse_err(&with(r#""mesh":0"#, r#""mesh":0,"children":[0]"#));
    assert_eq!(loc, "nodes[0]");
    assert!(msg.starts_with("node reached twice"), "{msg}");
    let (loc, msg) = parse_err(&with(r#""mesh":0"#, r#""mesh":0,"rotation":[0,0,0]"#));
    assert_eq!((loc.as_str(), msg.as_str()), ("nodes[0]", "rotation must be an array of 4 finite numbers"));
    let (loc, _) = parse_err(&with(r#""mesh":0"#, r#""mesh":0,"rotation":[0,0,0,0]"#));
    assert_eq!(loc, "nodes[0]");
    let (loc, msg) = parse_err(&with(r#""scene":0"#, r#""scene":2"#));
    assert_eq!(
        (loc.as_str(), msg.as_str()),
        ("scene", "scene refers to scenes[2], but the file has 1 scenes")
    );
    let (loc, _) = parse_err(&with(r#""nodes":[0]"#, r#""nodes":[1]"#));
    assert_eq!(loc, "scenes[0]");
    // A non-finite position, from the data or from the transform.
    let mut nan = bin.clone();
    nan[16..20].copy_from_slice(&f32::NAN.to_le_bytes());
    let (loc, msg) = parse_err(&glb(&triangle_json(nodes, "", buffer), &nan));
    assert_eq!(
        (loc.as_str(), msg.as_str()),
        ("meshes[0].primitives[0]", "POSITION (accessors[0]) element 1 is not finite (NaN or Inf)")
    );
    let (loc, msg) = parse_err(&with(r#""mesh":0"#, r#""mesh":0,"scale":[1e300,1,1]"#));
    assert_eq!(
        (loc.as_str(), msg.as_str()),
        ("nodes[0]", "vertex 1 of meshes[0].primitives[0] is not finite after the node transform")
    );
    // A bad data URI.
    let json =
        triangle_json(nodes, "", r#"{"byteLength":42,"uri":"data:application/octet-stream;base64,AAA*"}"#);
    let (loc, msg) = parse_err(json.as_bytes());
    assert_eq!((loc.as_str(), msg.as_str()), ("buffers[0]", "invalid base64 data: '*' at position 3"));
    let json = triangle_json(nodes, "", r#"{"byteLength":42,"uri":"data:application/octet-stream,abc"}"#);
    assert!(unsupported(json.as_bytes()).contains("not base64-encoded"));
}

#[test]
fn fuzz_never_panics() {
    let uv_json = r#"{"asset":{"version":"2.0"},"nodes":[{"mesh":0}],
        "meshes":[{"primitives":[{"attributes":{"POSITION":0,"TEXCOORD_0":1},"mode":5}]}],
        "accessors":[{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3"},
                     {"bufferView":0,"byteOffset":12,"componentType":5123,"normalized":true,"count":3,"type":"VEC2"}],
        "bufferViews":[{"buffer":0,"byteLength":48,"byteStride":16}],
        "buffers":[{"byteLength":48}]}"#;
    let mut uv_bin = Vec::new();
    for p in TRIANGLE.chunks(3) {
        uv_bin.extend(f32s(p));
        uv_bin.extend(u16s(&[1, 2]));
    }
    let inputs = [triangle_glb(r#"[{"mesh":0,"scale":[1,2,3]}]"#), glb(uv_json, &uv_bin)];
    let mut rng = Rng(0x5eed_1234_abcd_0042);
    for input in &inputs {
        assert!(read(input).is_ok());
        for len in 0..=input.len() {
            let _ = read(&input[..len]);
        }
        for pos in 0..input.len() {
            for flip in [0x01u8, 0x80, 0xff] {
                let mut m = input.clone();
                m[pos] ^= flip;
                let _ = read(&m);
            }
        }
        for _ in 0..2000 {
            let mut m = input.clone();
            for _ in 0..1 + rng.below(4) {
                let pos = rng.below(m.len());
                m[pos] = rng.next_u64() as u8;
            }
            let _ = read(&m);
        }
    }
}
