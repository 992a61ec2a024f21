use glam::{DMat4, Vec2};

use super::*;
use crate::displacement::image::{DisplacementImage, encode_png, quantisation_for};
use crate::mesh::io::gltf::{Document, read_accessor_f32, read_accessor_u32, read_gltf, scene_nodes};
use crate::skin::skeleton::{Joint, Rigid};

const SEGMENTS: u32 = 8;
const RINGS: u32 = 4;

/// Two joints: the root turned and off the origin, the child one unit up and tilted.
fn skeleton() -> Skeleton {
    Skeleton::new(vec![
        Joint {
            name: "hip".into(),
            parent: None,
            bind: Rigid::new(DQuat::from_rotation_y(0.3), DVec3::new(0.5, 0.0, -0.25)),
        },
        Joint {
            name: "knee".into(),
            parent: Some(0),
            bind: Rigid::new(DQuat::from_rotation_z(-0.4), DVec3::new(0.0, 1.0, 0.0)),
        },
    ])
    .unwrap()
}

/// A cylinder bent at the knee (rings 0-2 in the hip's frame, 3-4 in the knee's), with
/// dyadic uvs (exact through v' = 1 - v) and weights blending over the middle rings.
fn leg(skeleton: &Skeleton) -> (Mesh, SkinWeights) {
    let world = skeleton.bind_world();
    let (mut positions, mut uvs, mut lists) = (Vec::new(), Vec::new(), Vec::new());
    for r in 0..=RINGS {
        let y = 2.0 * f64::from(r) / f64::from(RINGS);
        for s in 0..=SEGMENTS {
            let a = std::f64::consts::TAU * f64::from(s) / f64::from(SEGMENTS);
            let (local, frame) = if y <= 1.0 { (y, &world[0]) } else { (y - 1.0, &world[1]) };
            positions.push(frame.apply(DVec3::new(0.2 * a.cos(), local, 0.2 * a.sin())).as_vec3());
            uvs.push(Vec2::new(s as f32 / SEGMENTS as f32, r as f32 / RINGS as f32));
            // Awkward weights: thirds do not round to f32 summing to 1.
            lists.push(match r {
                0 => vec![(0, 1.0)],
                1 => vec![(0, 2.0 / 3.0), (1, 1.0 / 3.0)],
                2 => vec![(0, 0.1), (1, 0.7), (0, 0.2)],
                _ => vec![(1, 1.0)],
            });
        }
    }
    let row = SEGMENTS + 1;
    let mut triangles = Vec::new();
    for r in 0..RINGS {
        for s in 0..SEGMENTS {
            let (a, b, c, d) = (r * row + s, r * row + s + 1, (r + 1) * row + s + 1, (r + 1) * row + s);
            triangles.push([a, c, b]);
            triangles.push([a, d, c]);
        }
    }
    let mesh = Mesh::new(positions, triangles).unwrap().with_uvs(uvs).unwrap();
    (mesh, SkinWeights::from_lists(lists, skeleton.len()).unwrap().0)
}

/// A unit quad on the ground with uvs.
fn ground() -> Mesh {
    let p = vec![
        Vec3::new(-1.0, 0.0, 1.0),
        Vec3::new(1.0, 0.0, 1.0),
        Vec3::new(1.0, 0.0, -1.0),
        Vec3::new(-1.0, 0.0, -1.0),
    ];
    let uv = vec![Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(1.0, 1.0), Vec2::new(0.0, 1.0)];
    Mesh::new(p, vec![[0, 1, 2], [0, 2, 3]]).unwrap().with_uvs(uv).unwrap()
}

/// Three frames: the knee bends, the root moves; frame 2's knee rotation is given with
/// the opposite sign (the same rotation), which the writer must flip back.
fn clip(skeleton: &Skeleton) -> Clip {
    let frames = (0..3)
        .map(|f| {
            let mut pose = skeleton.bind_pose();
            pose.rotations[1] = DQuat::from_rotation_z(-0.4 - 0.6 * f as f64);
            if f == 2 {
                pose.rotations[1] = -pose.rotations[1];
            }
            pose.translations[0] += DVec3::new(0.0, 0.1 * f as f64, 0.0);
            pose
        })
        .collect();
    Clip { name: "bend".into(), frame_time: 1.0 / 30.0, frames }
}

fn png() -> (Vec<u8>, f64, f64) {
    let values: Vec<f32> = (0..64).map(|i| 0.001 * (i as f32 - 20.0)).collect();
    let image = DisplacementImage { width: 8, height: 8, values };
    let q = quantisation_for(&image.values, None);
    (encode_png(&image, None, q, "d.png").unwrap(), q.offset, q.scale * 65535.0)
}

struct Scene {
    skeleton: Skeleton,
    leg: Mesh,
    weights: SkinWeights,
    ground: Mesh,
    clip: Clip,
    png: Vec<u8>,
    offset: f64,
    scale: f64,
}

fn scene() -> Scene {
    let skeleton = skeleton();
    let (leg, weights) = leg(&skeleton);
    let clip = clip(&skeleton);
    let (png, offset, scale) = png();
    Scene { skeleton, leg, weights, ground: ground(), clip, png, offset, scale }
}

impl Scene {
    fn export(&self) -> GltfExport<'_> {
        GltfExport {
            skeleton: Some(&self.skeleton),
            meshes: vec![
                ExportMesh {
                    name: "leg",
                    mesh: &self.leg,
                    weights: Some(&self.weights),
                    displacement: false,
                },
                ExportMesh { name: "ground", mesh: &self.ground, weights: None, displacement: true },
            ],
            clip: Some(&self.clip),
            displacement: Some(ExportImage { png: &self.png, offset: self.offset, scale: self.scale }),
            generator: "layermesh test",
            weights: WeightFormat::F32,
        }
    }
}

fn f32s(doc: &Document, index: &Value) -> Vec<f32> {
    read_accessor_f32(doc, index.as_u64().unwrap() as usize).unwrap()
}

fn u32s(doc: &Document, index: &Value) -> Vec<u32> {
    read_accessor_u32(doc, index.as_u64().unwrap() as usize).unwrap()
}

fn invalid(export: &GltfExport) -> String {
    match write_glb(export) {
        Err(Error::InvalidArgument(m)) => m,
        other => panic!("expected InvalidArgument, got {:?}", other.map(|b| b.len())),
    }
}

#[test]
fn the_reader_reads_back_what_was_written() {
    let s = scene();
    let glb = write_glb(&s.export()).unwrap();
    assert_eq!(&glb[..4], b"glTF");
    assert_eq!(u32::from_le_bytes(glb[8..12].try_into().unwrap()) as usize, glb.len());
    let doc = Document::parse(&glb, "t.glb", None).unwrap();
    let root = &doc.root;
    assert_eq!(root["asset"], json!({"version": "2.0", "generator": "layermesh test"}));
    assert_eq!(root["scenes"], json!([{"nodes": [0, 2, 3]}]));

    // Joint nodes: names, bind locals, children.
    let nodes = doc.array("nodes").unwrap();
    assert_eq!(nodes.len(), 4);
    assert_eq!(nodes[0]["name"], "hip");
    assert_eq!(nodes[0]["children"], json!([1]));
    assert_eq!(nodes[1]["name"], "knee");
    assert!(nodes[1].get("children").is_none());
    for (j, joint) in s.skeleton.joints().iter().enumerate() {
        assert_eq!(nodes[j]["rotation"], json!(joint.bind.rotation.to_array()));
        assert_eq!(nodes[j]["translation"], json!(joint.bind.translation.to_array()));
    }
    assert_eq!(nodes[2], json!({"name": "leg", "mesh": 0, "skin": 0}));
    assert_eq!(nodes[3], json!({"name": "ground", "mesh": 1}));

    // The skin: joints in joint order; each joint's world matrix (from the nodes) times its
    // inverse bind matrix is the identity, and so is bind world x inverse bind.
    let skin = &doc.array("skins").unwrap()[0];
    assert_eq!(skin["joints"], json!([0, 1]));
    assert_eq!(skin["skeleton"], json!(0));
    let ibm = f32s(&doc, &skin["inverseBindMatrices"]);
    assert_eq!(ibm.len(), 32);
    let placed = scene_nodes(&doc).unwrap();
    for j in 0..2 {
        let m: Vec<f64> = ibm[16 * j..16 * j + 16].iter().map(|&x| f64::from(x)).collect();
        let inverse = DMat4::from_cols_slice(&m);
        let node_world = placed.iter().find(|p| p.node == j).unwrap().world;
        for product in [node_world * inverse, s.skeleton.bind_world()[j].to_mat4() * inverse] {
            let err = (product - DMat4::IDENTITY).to_cols_array().iter().fold(0.0f64, |a, x| a.max(x.abs()));
            assert!(err < 1e-6, "joint {j}: {err}");
        }
    }

    // The meshes, read back by the crate's reader: positions bit for bit, uvs (dyadic, so
    // exact through 1 - v twice), triangles.
    let (read, _) = read_gltf(&glb, "t.glb", None).unwrap();
    let n = s.leg.vertex_count();
    let bits = |p: &[Vec3]| p.iter().map(|v| v.to_array().map(f32::to_bits)).collect::<Vec<_>>();
    assert_eq!(bits(&read.positions()[..n]), bits(s.leg.positions()));
    assert_eq!(bits(&read.positions()[n..]), bits(s.ground.positions()));
    assert_eq!(&read.uvs().unwrap()[..n], s.leg.uvs().unwrap());
    assert_eq!(&read.uvs().unwrap()[n..], s.ground.uvs().unwrap());
    let t = s.leg.triangle_count();
    assert_eq!(&read.triangles()[..t], s.leg.triangles());
    let shifted: Vec<[u32; 3]> = s.ground.triangles().iter().map(|t| t.map(|i| i + n as u32)).collect();
    assert_eq!(&read.triangles()[t..], shifted.as_slice());
    for (k, normal) in read.normals().unwrap().iter().enumerate() {
        assert!((normal.length() - 1.0).abs() < 1e-6, "normal {k}");
    }
    // The ground's normals are its face normal.
    assert!(read.normals().unwrap()[n..].iter().all(|v| (*v - Vec3::Y).length() < 1e-7));

    // Attributes, types and alignment.
    let meshes = doc.array("meshes").unwrap();
    let leg = &meshes[0]["primitives"][0];
    assert_eq!(leg["mode"], 4);
    let attributes = &leg["attributes"];
    let position = doc.accessor(attributes["POSITION"].as_u64().unwrap() as usize).unwrap();
    assert_eq!(position.count, n);
    let (lo, hi) = s.leg.bbox();
    let acc = &doc.array("accessors").unwrap()[position.index];
    assert_eq!(acc["min"], json!(lo.to_array()));
    assert_eq!(acc["max"], json!(hi.to_array()));
    let index_acc = &doc.array("accessors").unwrap()[leg["indices"].as_u64().unwrap() as usize];
    assert_eq!(index_acc["componentType"], UNSIGNED_SHORT);
    for view in doc.array("bufferViews").unwrap() {
        assert_eq!(view["byteOffset"].as_u64().unwrap() % 4, 0, "{view}");
    }
    let target = |acc: &Value| {
        let a = &doc.array("accessors").unwrap()[acc.as_u64().unwrap() as usize];
        doc.array("bufferViews").unwrap()[a["bufferView"].as_u64().unwrap() as usize]["target"].clone()
    };
    assert_eq!(target(&attributes["POSITION"]), json!(ARRAY_BUFFER));
    assert_eq!(target(&attributes["WEIGHTS_0"]), json!(ARRAY_BUFFER));
    assert_eq!(target(&leg["indices"]), json!(ELEMENT_ARRAY_BUFFER));
    assert_eq!(target(&skin["inverseBindMatrices"]), Value::Null);

    // Joints and weights: the input's, unused slots (0, 0), f32 sums 1 within 1e-6.
    let joints_acc = doc.accessor(attributes["JOINTS_0"].as_u64().unwrap() as usize).unwrap();
    assert_eq!(joints_acc.component.code(), UNSIGNED_BYTE);
    let joints = u32s(&doc, &attributes["JOINTS_0"]);
    let weights = f32s(&doc, &attributes["WEIGHTS_0"]);
    assert_eq!(weights.len(), 4 * n);
    for (v, inf) in s.weights.influences().iter().enumerate() {
        let w = &weights[4 * v..4 * v + 4];
        let sum = w.iter().fold(0.0f32, |a, &x| a + x);
        assert!((sum - 1.0).abs() <= 1e-6, "vertex {v}: {sum}");
        for k in 0..4 {
            assert!((f64::from(w[k]) - inf.weights[k]).abs() < 1e-7, "vertex {v} slot {k}");
            let expected = if inf.weights[k] > 0.0 { u32::from(inf.joints[k]) } else { 0 };
            assert_eq!(joints[4 * v + k], expected);
        }
    }
    assert!(
        attributes.get("JOINTS_0").is_some()
            && meshes[1]["primitives"][0]["attributes"].get("JOINTS_0").is_none()
    );

    // The displacement: texture -> image -> the PNG's bytes, the mapping in the extras.
    let materials = doc.array("materials").unwrap();
    assert!(materials[0].get("extras").is_none());
    let extras = &materials[1]["extras"]["layermesh_displacement"];
    assert_eq!(extras["texCoord"], 0);
    assert_eq!(extras["offset"].as_f64(), Some(s.offset));
    assert_eq!(extras["scale"].as_f64(), Some(s.scale));
    assert_eq!(extras["convention"], DISPLACEMENT_CONVENTION);
    let texture = &doc.array("textures").unwrap()[extras["index"].as_u64().unwrap() as usize];
    let image = &doc.array("images").unwrap()[texture["source"].as_u64().unwrap() as usize];
    assert_eq!(image["mimeType"], "image/png");
    let view = doc.buffer_view(image["bufferView"].as_u64().unwrap() as usize).unwrap();
    assert_eq!(view.data, s.png.as_slice());

    // The animation: times f * frame_time, rotations the clip's on one hemisphere,
    // translations for the root only (the knee's never changes).
    let animation = &doc.array("animations").unwrap()[0];
    assert_eq!(animation["name"], "bend");
    let channels = animation["channels"].as_array().unwrap();
    let paths: Vec<(u64, &str)> = channels
        .iter()
        .map(|c| (c["target"]["node"].as_u64().unwrap(), c["target"]["path"].as_str().unwrap()))
        .collect();
    assert_eq!(paths, [(0, "rotation"), (0, "translation"), (1, "rotation")]);
    let samplers = animation["samplers"].as_array().unwrap();
    for c in channels {
        let sampler = &samplers[c["sampler"].as_u64().unwrap() as usize];
        assert_eq!(sampler["interpolation"], "LINEAR");
        let times = f32s(&doc, &sampler["input"]);
        assert_eq!(times, [0.0, (1.0f64 / 30.0) as f32, (2.0f64 / 30.0) as f32]);
        let values = f32s(&doc, &sampler["output"]);
        let j = c["target"]["node"].as_u64().unwrap() as usize;
        for (f, pose) in s.clip.frames.iter().enumerate() {
            if c["target"]["path"] == "rotation" {
                let q = &values[4 * f..4 * f + 4];
                let want = pose.rotations[j].to_array();
                // Frame 2 of the knee was given with the opposite sign.
                let sign = if j == 1 && f == 2 { -1.0 } else { 1.0 };
                for k in 0..4 {
                    assert!((f64::from(q[k]) - sign * want[k]).abs() < 1e-7, "joint {j} frame {f}");
                }
            } else {
                let t = &values[3 * f..3 * f + 3];
                assert_eq!(t, pose.translations[j].as_vec3().to_array());
            }
        }
    }
    let input = &doc.array("accessors").unwrap()[samplers[0]["input"].as_u64().unwrap() as usize];
    assert_eq!(input["min"], json!([0.0]));
    assert_eq!(input["max"], json!([f64::from((2.0f64 / 30.0) as f32)]));
}

#[test]
fn the_same_input_gives_the_same_bytes() {
    let s = scene();
    let a = write_glb(&s.export()).unwrap();
    let b = write_glb(&s.export()).unwrap();
    assert_eq!(a, b);
    // A copy of the scene, built again, too.
    assert_eq!(write_glb(&scene().export()).unwrap(), a);
}

#[test]
fn bad_input_is_an_invalid_argument_naming_it() {
    let s = scene();
    // `bad!(e => edit, "part of the message")`: the scene's export edited must fail so.
    macro_rules! bad {
        ($e:ident => $edit:expr, $expected:expr) => {{
            #[allow(unused_mut)]
            let mut $e = s.export();
            $edit;
            let m = invalid(&$e);
            assert!(m.starts_with("glTF export: ") && m.contains($expected), "{m}");
        }};
    }
    bad!(e => e.meshes.clear(), "no meshes to write");
    // The leg's weights on the ground.
    bad!(e => e.meshes[1].weights = Some(&s.weights), "mesh 1 ('ground') has 45 skin weights for 4 vertices");
    bad!(e => e.skeleton = None, "mesh 0 ('leg') has skin weights, but the export has no skeleton");
    let (wide, _) = SkinWeights::from_lists((0..s.leg.vertex_count()).map(|v| [(v % 3, 1.0)]), 3).unwrap();
    bad!(
        e => e.meshes[0].weights = Some(&wide),
        "mesh 0 ('leg') vertex 2 is weighted to joint 2, but the skeleton has 2 joints"
    );
    let mut influences = s.weights.influences().to_vec();
    influences[5].weights[0] = f64::NAN;
    let nan = SkinWeights::from_influences(influences);
    bad!(e => e.meshes[0].weights = Some(&nan), "mesh 0 ('leg') vertex 5 has skin weight NaN for joint 0");
    let mut influences = s.weights.influences().to_vec();
    influences[7].weights = [0.0; 4];
    let zero = SkinWeights::from_influences(influences);
    bad!(e => e.meshes[0].weights = Some(&zero), "mesh 0 ('leg') vertex 7 has no positive skin weight");
    bad!(
        e => e.displacement = None,
        "mesh 1 ('ground') asks for the displacement image, but the export has none"
    );
    let bare = Mesh::new(s.ground.positions().to_vec(), s.ground.triangles().to_vec()).unwrap();
    bad!(e => e.meshes[1].mesh = &bare, "mesh 1 ('ground') asks for the displacement image, but has no uvs");
    bad!(
        e => e.displacement = Some(ExportImage { png: b"GIF89a", offset: 0.0, scale: 1.0 }),
        "the displacement image (6 bytes) is not a PNG file"
    );
    bad!(
        e => e.displacement = Some(ExportImage { png: &s.png, offset: f64::INFINITY, scale: 1.0 }),
        "offset inf and scale 1 must be finite"
    );

    // Clips.
    let edited = |edit: &dyn Fn(&mut Clip)| {
        let mut c = s.clip.clone();
        edit(&mut c);
        c
    };
    let short = edited(&|c| {
        c.frames[1].rotations.pop();
    });
    bad!(
        e => e.clip = Some(&short),
        "clip 'bend': frame 1: the pose has 1 rotations and 2 translations for a skeleton of 2 joints"
    );
    let nan = edited(&|c| c.frames[2].translations[0].y = f64::NAN);
    bad!(e => e.clip = Some(&nan), "clip 'bend': frame 2: pose translation 0 ('hip') is not finite");
    let huge = edited(&|c| c.frames[1].translations[1].x = 1e300);
    bad!(e => e.clip = Some(&huge), "clip 'bend': frame 1: joint 1 ('knee') translation (1e300, 1.0, 0.0) does not fit in f32");
    let still = edited(&|c| c.frame_time = 0.0);
    bad!(e => e.clip = Some(&still), "clip 'bend': the clip's frame time 0 is not a positive number");
    // Frame times that f32 cannot tell apart.
    let tiny = edited(&|c| c.frame_time = 1e-46);
    bad!(e => e.clip = Some(&tiny), "clip 'bend': the time of frame 1");
    bad!(
        e => {
            e.skeleton = None;
            e.meshes[0].weights = None;
        },
        "the clip 'bend' needs a skeleton to animate"
    );
    // A bind transform beyond f32.
    let far = Skeleton::new(vec![Joint {
        name: "far".into(),
        parent: None,
        bind: Rigid::new(DQuat::IDENTITY, DVec3::new(1e300, 0.0, 0.0)),
    }])
    .unwrap();
    bad!(
        e => {
            e.skeleton = Some(&far);
            e.meshes[0].weights = None;
            e.clip = None;
        },
        "joint 0 ('far'): the inverse of its bind world transform does not fit in f32"
    );
    // Beyond the GLB's u32 lengths (a smaller limit stands in for 4 GiB).
    let e = s.export();
    match write_glb_limited(&e, 1000) {
        Err(Error::InvalidArgument(m)) => {
            assert!(m.contains("more than a GLB file can hold (4294967295 bytes"), "{m}")
        }
        other => panic!("{:?}", other.map(|b| b.len())),
    }
    let size = write_glb(&e).unwrap().len() as u64;
    assert!(write_glb_limited(&e, size).is_ok());
    assert!(write_glb_limited(&e, size - 1).is_err());
}

/// Weights to round: thirds, uneven, tiny, single, equal, unnormalised (divided by the sum
/// first) and ones near the smallest doubles.
const WEIGHT_CASES: [[f64; 4]; 8] = [
    [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0, 0.0],
    [0.1, 0.2, 0.3, 0.4],
    [0.7, 0.1, 0.1, 0.1],
    [0.999_999_9, 1e-7, 0.0, 0.0],
    [1.0, 0.0, 0.0, 0.0],
    [0.25, 0.25, 0.25, 0.25],
    [2.0, 1.0, 1.0, 0.0],
    [1e-300, 1e-300, 0.0, 0.0],
];

#[test]
fn weights_round_to_an_f32_sum_of_one() {
    for w in WEIGHT_CASES {
        let out = weights_f32(w);
        let sum = out.iter().fold(0.0f32, |a, &x| a + x);
        assert!((sum - 1.0).abs() <= f32::EPSILON / 2.0, "{w:?}: {out:?} sums to {sum}");
        let total: f64 = w.iter().sum();
        for k in 0..4 {
            assert!(out[k] >= 0.0);
            assert!((f64::from(out[k]) - w[k] / total).abs() < 1e-7, "{w:?}: {out:?}");
        }
        assert_eq!(out[3] == 0.0, w[3] == 0.0);
    }
    // The residual goes to the largest weight: the others are the nearest f32.
    let out = weights_f32([0.1, 0.2, 0.3, 0.4]);
    assert_eq!(&out[..3], &[0.1f32, 0.2, 0.3]);
}

#[test]
fn weights_round_to_codes_that_sum_to_one() {
    for w in WEIGHT_CASES {
        let out = weights_unorm16(w);
        let sum: u32 = out.iter().map(|&c| u32::from(c)).sum();
        assert_eq!(sum, 65535, "{w:?}: {out:?}");
        let total: f64 = w.iter().sum();
        for k in 0..4 {
            let exact = w[k] / total * 65535.0;
            assert!((f64::from(out[k]) - exact).abs() < 1.0, "{w:?}: {out:?}");
        }
        assert_eq!(out[3] == 0, w[3] == 0.0);
    }
    // Thirds: 21845 each exactly. 3:1 is 49151.25 and 16383.75: the floors lose one unit, and
    // the larger remainder takes it.
    assert_eq!(weights_unorm16([1.0, 1.0, 1.0, 0.0]), [21845, 21845, 21845, 0]);
    assert_eq!(weights_unorm16([3.0, 1.0, 0.0, 0.0]), [49151, 16384, 0, 0]);
    // Brute force: no other codes summing to 65535 are closer (largest error) for these.
    for w in [[0.1, 0.2, 0.3, 0.4], [0.6, 0.2, 0.15, 0.05], [0.5, 0.5, 0.0, 0.0]] {
        let out = weights_unorm16(w);
        let exact = w.map(|x| x * 65535.0);
        let worst = |c: [i64; 4]| (0..4).map(|k| (c[k] as f64 - exact[k]).abs()).fold(0.0, f64::max);
        let ours = worst(out.map(i64::from));
        let floors = exact.map(|x| x.floor() as i64);
        for bits in 0..16u32 {
            let c: [i64; 4] = std::array::from_fn(|k| floors[k] + i64::from((bits >> k) & 1));
            if c.iter().sum::<i64>() == 65535 {
                assert!(ours <= worst(c) + 1e-9, "{w:?}: {out:?} against {c:?}");
            }
        }
    }
}

#[test]
fn unorm16_weights_read_back_as_normalized_codes_summing_to_one() {
    let s = scene();
    let glb = write_glb(&GltfExport { weights: WeightFormat::Unorm16, ..s.export() }).unwrap();
    let doc = Document::parse(&glb, "t.glb", None).unwrap();
    let attributes = &doc.array("meshes").unwrap()[0]["primitives"][0]["attributes"];
    // Half the weight bytes: 4 x 2 a vertex instead of 4 x 4.
    let n = s.leg.vertex_count();
    let view = |glb: &[u8]| {
        let doc = Document::parse(glb, "t.glb", None).unwrap();
        let a = &doc.array("meshes").unwrap()[0]["primitives"][0]["attributes"]["WEIGHTS_0"];
        let acc = &doc.array("accessors").unwrap()[a.as_u64().unwrap() as usize];
        doc.array("bufferViews").unwrap()[acc["bufferView"].as_u64().unwrap() as usize]["byteLength"].as_u64()
    };
    assert_eq!(view(&glb), Some(8 * n as u64));
    assert_eq!(view(&write_glb(&s.export()).unwrap()), Some(16 * n as u64));
    let weights_acc = doc.accessor(attributes["WEIGHTS_0"].as_u64().unwrap() as usize).unwrap();
    assert_eq!(weights_acc.component.code(), UNSIGNED_SHORT);
    assert!(weights_acc.normalized);
    let joints = u32s(&doc, &attributes["JOINTS_0"]);
    let weights = f32s(&doc, &attributes["WEIGHTS_0"]);
    assert_eq!(weights.len(), 4 * n);
    for (v, inf) in s.weights.influences().iter().enumerate() {
        let w = &weights[4 * v..4 * v + 4];
        let codes: Vec<f64> = w.iter().map(|&x| (f64::from(x) * 65535.0).round()).collect();
        assert_eq!(codes.iter().sum::<f64>(), 65535.0, "vertex {v}: {w:?}");
        let total: f64 = inf.weights.iter().sum();
        for k in 0..4 {
            assert!((f64::from(w[k]) - inf.weights[k] / total).abs() < 1.0 / 65535.0, "vertex {v} slot {k}");
            let expected = if codes[k] > 0.0 { u32::from(inf.joints[k]) } else { 0 };
            assert_eq!(joints[4 * v + k], expected);
        }
    }
    // The skin reader (which wants every mesh skinned: the leg alone) needs no renormalising.
    let leg = GltfExport { weights: WeightFormat::Unorm16, meshes: vec![s.export().meshes[0]], ..s.export() };
    let back = crate::skin::read_gltf_model(&write_glb(&leg).unwrap(), "t.glb", None).unwrap();
    assert_eq!(back.repairs.renormalized, 0);
    assert!(back.weights.influences().iter().zip(s.weights.influences()).all(|(a, b)| {
        let total: f64 = b.weights.iter().sum();
        b.iter().all(|(j, w)| {
            a.iter().any(|(k, x)| k == j && (x - w / total).abs() < 1.0 / 65535.0) || w / total < 1e-5
        })
    }));
}

#[test]
fn normals_are_unit_vectors() {
    // Given normals: renormalised; a zero one falls back to the area normal; an
    // unreferenced vertex with a zero normal gets +Z.
    let p = vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::new(5.0, 5.0, 5.0)];
    let base = Mesh::new(p, vec![[0, 1, 2]]).unwrap();
    let given =
        base.clone().with_normals(vec![Vec3::new(0.0, 0.0, 3.0), Vec3::ZERO, Vec3::X, Vec3::ZERO]).unwrap();
    assert_eq!(unit_normals(&given), [Vec3::Z, Vec3::Z, Vec3::X, Vec3::Z]);
    assert_eq!(unit_normals(&base), [Vec3::Z, Vec3::Z, Vec3::Z, Vec3::Z]);
    let export = GltfExport {
        skeleton: None,
        meshes: vec![ExportMesh { name: "", mesh: &given, weights: None, displacement: false }],
        clip: None,
        displacement: None,
        generator: "",
        weights: WeightFormat::F32,
    };
    let glb = write_glb(&export).unwrap();
    let doc = Document::parse(&glb, "t.glb", None).unwrap();
    assert_eq!(doc.array("nodes").unwrap()[0], json!({"name": "mesh_0", "mesh": 0}));
    assert!(doc.root.get("skins").is_none() && doc.root.get("animations").is_none());
    assert!(doc.root.get("images").is_none() && doc.root["asset"].get("generator").is_none());
    let normals = f32s(&doc, &doc.array("meshes").unwrap()[0]["primitives"][0]["attributes"]["NORMAL"]);
    assert_eq!(normals, [0., 0., 1., 0., 0., 1., 1., 0., 0., 0., 0., 1.]);
}

#[test]
fn component_types_follow_the_ranges() {
    // 300 joints in a chain: JOINTS_0 as unsigned shorts; 70000 vertices (mostly
    // unreferenced): indices as unsigned ints.
    let joints: Vec<Joint> = (0..300usize)
        .map(|j| Joint {
            name: format!("j{j}"),
            parent: j.checked_sub(1),
            bind: Rigid::new(DQuat::IDENTITY, DVec3::new(0.0, 0.01, 0.0)),
        })
        .collect();
    let skeleton = Skeleton::new(joints).unwrap();
    let mut p = vec![Vec3::ZERO; 70_000];
    p[1] = Vec3::X;
    p[2] = Vec3::Y;
    let mesh = Mesh::new(p, vec![[0, 1, 2]]).unwrap();
    let (weights, _) =
        SkinWeights::from_lists((0..70_000).map(|v| [(v % 300, 0.5), ((v + 1) % 300, 0.5)]), 300).unwrap();
    let export = GltfExport {
        skeleton: Some(&skeleton),
        meshes: vec![ExportMesh { name: "big", mesh: &mesh, weights: Some(&weights), displacement: false }],
        clip: None,
        displacement: None,
        generator: "t",
        weights: WeightFormat::F32,
    };
    let glb = write_glb(&export).unwrap();
    let doc = Document::parse(&glb, "t.glb", None).unwrap();
    let primitive = &doc.array("meshes").unwrap()[0]["primitives"][0];
    let accessor = |v: &Value| doc.accessor(v.as_u64().unwrap() as usize).unwrap();
    assert_eq!(accessor(&primitive["attributes"]["JOINTS_0"]).component.code(), UNSIGNED_SHORT);
    assert_eq!(accessor(&primitive["indices"]).component.code(), UNSIGNED_INT);
    let joints = u32s(&doc, &primitive["attributes"]["JOINTS_0"]);
    assert_eq!(&joints[4 * 299..4 * 301], &[0, 299, 0, 0, 0, 1, 0, 0]);
    assert_eq!(u32s(&doc, &primitive["indices"]), [0, 1, 2]);
    assert_eq!(doc.array("nodes").unwrap()[299]["name"], "j299");
    assert_eq!(doc.array("skins").unwrap()[0]["joints"].as_array().unwrap().len(), 300);
}

#[test]
fn clips_of_zero_and_one_frame() {
    let s = scene();
    let mut one = s.clip.clone();
    one.frames.truncate(1);
    let mut export = s.export();
    export.clip = Some(&one);
    let glb = write_glb(&export).unwrap();
    let doc = Document::parse(&glb, "t.glb", None).unwrap();
    let animation = &doc.array("animations").unwrap()[0];
    let sampler = &animation["samplers"][0];
    assert_eq!(f32s(&doc, &sampler["input"]), [0.0]);
    assert_eq!(doc.accessor(sampler["input"].as_u64().unwrap() as usize).unwrap().count, 1);
    // One frame: nothing varies, so only the root has a translation channel.
    assert_eq!(animation["channels"].as_array().unwrap().len(), 3);

    let mut none = s.clip.clone();
    none.frames.clear();
    export.clip = Some(&none);
    let glb = write_glb(&export).unwrap();
    let doc = Document::parse(&glb, "t.glb", None).unwrap();
    assert!(doc.root.get("animations").is_none());
    // Without a clip, the same bytes.
    export.clip = None;
    assert_eq!(write_glb(&export).unwrap(), glb);
}

#[test]
fn a_varying_child_translation_gets_a_channel() {
    let s = scene();
    let mut clip = s.clip.clone();
    clip.frames[2].translations[1].z += 0.25;
    let mut export = s.export();
    export.clip = Some(&clip);
    let glb = write_glb(&export).unwrap();
    let doc = Document::parse(&glb, "t.glb", None).unwrap();
    let channels = doc.array("animations").unwrap()[0]["channels"].as_array().unwrap().clone();
    let last = &channels[channels.len() - 1]["target"];
    assert_eq!(last, &json!({"node": 1, "path": "translation"}));
    assert_eq!(channels.len(), 4);
}

#[test]
fn a_forest_gets_a_common_root() {
    let s = scene();
    let mut joints = s.skeleton.joints().to_vec();
    joints.push(Joint {
        name: String::new(),
        parent: None,
        bind: Rigid::new(DQuat::from_rotation_x(0.2), DVec3::new(-1.0, 0.5, 0.0)),
    });
    let forest = Skeleton::new(joints).unwrap();
    let mut clip = s.clip.clone();
    for pose in &mut clip.frames {
        pose.rotations.push(forest.joints()[2].bind.rotation);
        pose.translations.push(forest.joints()[2].bind.translation);
    }
    let mut export = s.export();
    export.skeleton = Some(&forest);
    export.clip = Some(&clip);
    let glb = write_glb(&export).unwrap();
    let doc = Document::parse(&glb, "t.glb", None).unwrap();
    let nodes = doc.array("nodes").unwrap();
    assert_eq!(nodes.len(), 6);
    assert_eq!(nodes[2]["name"], "joint_2");
    assert_eq!(nodes[3], json!({"name": "skeleton_root", "children": [0, 2]}));
    assert_eq!(nodes[4]["name"], "leg");
    assert_eq!(doc.root["scenes"], json!([{"nodes": [3, 4, 5]}]));
    let skin = &doc.array("skins").unwrap()[0];
    assert_eq!(skin["joints"], json!([0, 1, 2]));
    assert_eq!(skin["skeleton"], json!(3));
    let ibm = f32s(&doc, &skin["inverseBindMatrices"]);
    for placed in scene_nodes(&doc).unwrap().iter().filter(|p| p.node < 3) {
        let j = placed.node;
        let m: Vec<f64> = ibm[16 * j..16 * j + 16].iter().map(|&x| f64::from(x)).collect();
        let product = placed.world * DMat4::from_cols_slice(&m);
        let err = (product - DMat4::IDENTITY).to_cols_array().iter().fold(0.0f64, |a, x| a.max(x.abs()));
        assert!(err < 1e-6, "joint {j}: {err}");
    }
    // Both roots get translation channels, on joint nodes.
    let channels = doc.array("animations").unwrap()[0]["channels"].as_array().unwrap().clone();
    let translated: Vec<u64> = channels
        .iter()
        .filter(|c| c["target"]["path"] == "translation")
        .map(|c| c["target"]["node"].as_u64().unwrap())
        .collect();
    assert_eq!(translated, [0, 2]);
}
