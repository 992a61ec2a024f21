//! Skinned, animated glTF 2.0 binary (`.glb`) export: a skeleton, meshes (skinned or static),
//! a motion clip and a displacement image, in one self-contained file that the Khronos
//! validator accepts and Blender, three.js and the like import.
//!
//! **Document layout** ([`write_glb`]):
//! - `asset`: version "2.0" and the caller's `generator`. One scene (`scene` 0).
//! - **Nodes.** Node `j` is joint `j` of the skeleton (joint order), named after the joint
//!   (`"joint_<j>"` when the name is empty), with the bind *local* transform as `rotation`
//!   (x, y, z, w) and `translation`, and `children` from the parents; root joints are scene
//!   roots. A skeleton with several roots gets one more node, `"skeleton_root"` (node J, no
//!   transform, not a joint), at the scene root with the root joints as its children: the
//!   validator requires a skin's joints to have a common root (SKIN_NO_COMMON_ROOT). Then one
//!   node per mesh, in the given order, at the scene root with no transform,
//!   holding `mesh` and, for a weighted mesh, `skin` 0. (Skinned meshes sit at the root: a
//!   skinned mesh's node transform is ignored by the spec, and the validator warns about
//!   skinned meshes that are not root nodes, NODE_SKINNED_MESH_NON_ROOT.)
//! - **Skin** (when a skeleton is given): `joints` = the joint nodes in joint order, so that a
//!   JOINTS_0 value is a joint index; `inverseBindMatrices` = MAT4 f32, the inverse of each
//!   joint's bind world transform (computed in f64); `skeleton` = the root joint's node (for
//!   a forest, `"skeleton_root"`).
//!   At the bind pose every joint's world matrix times its inverse bind matrix is the identity
//!   (to f32 precision), so the skin places the mesh's vertices where they are written: the
//!   mesh positions are the bind-pose geometry in world space.
//! - **Meshes**: one triangle primitive (mode 4) per mesh, with POSITION (f32 VEC3 with its
//!   min/max), NORMAL (unit vectors, as the validator requires: the mesh's own normals
//!   renormalised; where it has none or a zero one, the area-weighted vertex normal; where that
//!   is zero too, no incident area, (0, 0, 1)), TEXCOORD_0 when the mesh has uvs (v flipped:
//!   `v_gltf = 1 - v`, glTF's v points down, layermesh's up, see `mesh::io::gltf`; exact when
//!   1 - v is an f32, e.g. for v in [0.5, 1] or dyadic v, else within 2^-25 for v in [0, 1]),
//!   JOINTS_0 (VEC4 UNSIGNED_BYTE below 256 joints, else UNSIGNED_SHORT) and WEIGHTS_0 (VEC4)
//!   when weighted, and the indices (SCALAR UNSIGNED_SHORT below 65536 vertices, else
//!   UNSIGNED_INT). Weights are renormalised in f64 and written as [`GltfExport::weights`]
//!   says: [`WeightFormat::F32`] (the default) rounds to f32 with the rounding residual put on
//!   the largest weight, so that their f32 sum is as close to 1 as f32 allows;
//!   [`WeightFormat::Unorm16`] writes UNSIGNED_SHORT `normalized` codes c / 65535 that sum to
//!   exactly 65535 (the largest remainders take the units the floors lose), every weight within
//!   1.6e-5 of its value, in half the bytes. Unused slots, and weights that round to 0, have
//!   weight 0 and joint 0. One material per mesh (named after it, metallic 0).
//! - **Displacement.** glTF has no displacement slot (only normal, occlusion and emissive maps
//!   beside the base colour and metallic-roughness), so the 16-bit PNG is stored as an image
//!   (in the BIN chunk, `image/png`) with a texture and a clamp-to-edge linear sampler, and the
//!   material of every mesh that asks for it refers to it from its `extras`:
//!   `{"layermesh_displacement": {"index": <texture>, "texCoord": 0, "offset": o, "scale": s,
//!   "convention": "d along the interpolated vertex normal, eq 6"}}`; a texel code c (read as
//!   c / 65535 in [0, 1], as glTF samples 16-bit images) stands for d = o + s * (c / 65535).
//!   Viewers ignore it (the validator counts the texture as unused); layermesh and tools that
//!   know the key read it. The image is written only when some mesh asks for it.
//! - **Animation** (when a clip with at least one frame is given): one animation named after
//!   the clip; every sampler is LINEAR and shares one input accessor, the frame times
//!   `f * frame_time` (f32 SCALAR with min/max). Every joint gets a rotation channel (VEC4 f32;
//!   consecutive quaternions kept on the same hemisphere, unit length in f32); root joints, and
//!   the joints whose translation changes during the clip (any component differing from frame
//!   0's, bitwise), get a translation channel (VEC3 f32). A single frame gives a valid
//!   one-key animation; a clip without frames gives no animation.
//! - **Binary layout.** One buffer, the GLB BIN chunk. One bufferView per accessor and one for
//!   the image, each starting on a 4-byte boundary (so every accessor is aligned to its
//!   component size); vertex attribute views have `target` 34962 (ARRAY_BUFFER), index views
//!   34963 (ELEMENT_ARRAY_BUFFER), the others none. The JSON chunk is padded with spaces, the
//!   BIN chunk with zeros.
//!
//! The output is deterministic: the same input gives the same bytes.
//!
//! **Errors**: [`Error::InvalidArgument`] for input that cannot be written, all checked before
//! anything is built except the size, checked as the data grows: no meshes; weights whose length is not the mesh's vertex count, weights without a
//! skeleton, a weight that is negative or not finite, a positively weighted joint that is not
//! in the skeleton, a vertex with no positive weight; displacement asked for with no image or
//! on a mesh without uvs, an image that is not a PNG, a non-finite offset or scale; a clip
//! without a skeleton, with a bad frame time, with poses of the wrong joint count or
//! non-finite values, with values beyond f32 range or frame times that f32 cannot keep
//! increasing; a bind transform whose inverse does not fit in f32; and a file beyond the
//! u32::MAX bytes (4 GiB) a GLB's u32 lengths can describe.

use glam::{DQuat, DVec3, Vec3};
use serde_json::{Map, Value, json};

use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::skin::motion::Clip;
use crate::skin::skeleton::{Pose, Skeleton};
use crate::skin::weights::{MAX_INFLUENCES, SkinWeights};

/// One mesh to export.
#[derive(Clone, Copy, Debug)]
pub struct ExportMesh<'a> {
    pub name: &'a str,
    /// Bind-pose geometry in world space (what the skeleton's bind pose skins exactly).
    pub mesh: &'a Mesh,
    /// Per-vertex skin weights (len == mesh.vertex_count()); None: a static, unskinned mesh.
    pub weights: Option<&'a SkinWeights>,
    /// Attach the displacement image to this mesh's material (mesh must have uvs, used as
    /// TEXCOORD_0).
    pub displacement: bool,
}

/// A 16-bit greyscale PNG displacement image (as `displacement::image` writes them).
#[derive(Clone, Copy, Debug)]
pub struct ExportImage<'a> {
    /// The PNG file's bytes.
    pub png: &'a [u8],
    /// d = offset + scale * (texel / 65535)
    pub offset: f64,
    pub scale: f64,
}

/// What to write; see the module documentation for the document it becomes.
#[derive(Clone, Debug)]
pub struct GltfExport<'a> {
    pub skeleton: Option<&'a Skeleton>,
    pub meshes: Vec<ExportMesh<'a>>,
    /// Poses of `skeleton`, one per frame.
    pub clip: Option<&'a Clip>,
    pub displacement: Option<ExportImage<'a>>,
    /// `asset.generator`, e.g. "layermesh 0.1.0".
    pub generator: &'a str,
    /// How WEIGHTS_0 is stored.
    pub weights: WeightFormat,
}

/// How [`write_glb`] stores skin weights (WEIGHTS_0); both are core glTF 2.0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum WeightFormat {
    /// FLOAT: the weights to f32 precision, their f32 sum as close to 1 as f32 allows.
    #[default]
    F32,
    /// UNSIGNED_SHORT normalized (c / 65535), summing to exactly 1: every weight within 1.6e-5
    /// of its value, in half the bytes. The pipeline writes computed weights so.
    Unorm16,
}

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const UNSIGNED_BYTE: u32 = 5121;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;
const FLOAT: u32 = 5126;
const LINEAR: u32 = 9729;
const CLAMP_TO_EDGE: u32 = 33071;
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;
const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
/// The largest GLB file: its header and chunk lengths are u32.
const MAX_GLB_BYTES: u64 = u32::MAX as u64;
/// The GLB header (12 bytes) and the two chunk headers (8 bytes each).
const GLB_OVERHEAD: u64 = 28;
/// The name of the node above the root joints of a skeleton with several roots.
const FOREST_ROOT: &str = "skeleton_root";
const DISPLACEMENT_CONVENTION: &str = "d along the interpolated vertex normal, eq 6";

/// Writes `export` as a glTF 2.0 binary file (the bytes of a `.glb`); see the module
/// documentation for the layout and the errors.
pub fn write_glb(export: &GltfExport) -> Result<Vec<u8>> {
    write_glb_limited(export, MAX_GLB_BYTES)
}

/// [`write_glb`] with a smaller size limit, so that tests can reach it.
fn write_glb_limited(export: &GltfExport, limit: u64) -> Result<Vec<u8>> {
    let frames = check(export)?;
    let mut bin = Bin { data: Vec::new(), views: Vec::new(), accessors: Vec::new(), limit };
    let joint_count = export.skeleton.map_or(0, Skeleton::len);

    // Joint nodes, then mesh nodes.
    let mut nodes: Vec<Value> = Vec::new();
    let mut scene_roots: Vec<usize> = Vec::new();
    if let Some(skeleton) = export.skeleton {
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); joint_count];
        let mut roots = Vec::new();
        for (j, joint) in skeleton.joints().iter().enumerate() {
            match joint.parent {
                Some(p) => children[p].push(j),
                None => roots.push(j),
            }
        }
        for (j, joint) in skeleton.joints().iter().enumerate() {
            let name = if joint.name.is_empty() { format!("joint_{j}") } else { joint.name.clone() };
            let mut node = Map::new();
            node.insert("name".into(), json!(name));
            node.insert("rotation".into(), json!(joint.bind.rotation.to_array()));
            node.insert("translation".into(), json!(joint.bind.translation.to_array()));
            if !children[j].is_empty() {
                node.insert("children".into(), json!(children[j]));
            }
            nodes.push(Value::Object(node));
        }
        // The joints must share a root node (the validator's SKIN_NO_COMMON_ROOT): a forest
        // gets one above its roots.
        if roots.len() > 1 {
            scene_roots.push(nodes.len());
            nodes.push(json!({"name": FOREST_ROOT, "children": roots}));
        } else {
            scene_roots.extend(roots);
        }
    }

    let image = export.displacement.filter(|_| export.meshes.iter().any(|m| m.displacement));
    let texture = image.map(|_| 0usize);
    let mut meshes = Vec::with_capacity(export.meshes.len());
    let mut materials = Vec::with_capacity(export.meshes.len());
    for (i, m) in export.meshes.iter().enumerate() {
        let name = if m.name.is_empty() { format!("mesh_{i}") } else { m.name.to_string() };
        let primitive = write_primitive(&mut bin, m, joint_count, export.weights, i)?;
        meshes.push(json!({"name": name, "primitives": [primitive]}));
        let mut material = json!({"name": name, "pbrMetallicRoughness": {"metallicFactor": 0.0}});
        if let (true, Some(img), Some(t)) = (m.displacement, image, texture) {
            material["extras"] = json!({"layermesh_displacement": {
                "index": t,
                "texCoord": 0,
                "offset": img.offset,
                "scale": img.scale,
                "convention": DISPLACEMENT_CONVENTION,
            }});
        }
        materials.push(material);
        let mut node = json!({"name": name, "mesh": i});
        if m.weights.is_some() {
            node["skin"] = json!(0);
        }
        scene_roots.push(nodes.len());
        nodes.push(node);
    }

    let mut root = Map::new();
    let mut asset = json!({"version": "2.0"});
    if !export.generator.is_empty() {
        asset["generator"] = json!(export.generator);
    }
    root.insert("asset".into(), asset);
    root.insert("scene".into(), json!(0));
    root.insert("scenes".into(), json!([{"nodes": scene_roots}]));

    if let Some(skeleton) = export.skeleton {
        let mut ibm = Vec::with_capacity(16 * joint_count);
        for world in skeleton.bind_world() {
            ibm.extend(world.inverse().to_mat4().to_cols_array().map(|x| x as f32));
        }
        let acc = bin.floats(&ibm, "MAT4", 16, None, false)?;
        // The single root joint, or the node above the roots of a forest.
        let skeleton_node = if skeleton.roots().nth(1).is_some() {
            joint_count
        } else {
            skeleton.roots().next().unwrap_or(0)
        };
        root.insert(
            "skins".into(),
            json!([{
                "joints": (0..joint_count).collect::<Vec<_>>(),
                "inverseBindMatrices": acc,
                "skeleton": skeleton_node,
            }]),
        );
    }

    if let (Some(skeleton), Some(clip)) = (export.skeleton, export.clip)
        && !frames.is_empty()
    {
        root.insert("animations".into(), json!([write_animation(&mut bin, skeleton, clip, &frames)?]));
    }

    if let Some(img) = image {
        let view = bin.view(img.png.len(), None, |out| out.extend_from_slice(img.png))?;
        root.insert("images".into(), json!([{"bufferView": view, "mimeType": "image/png"}]));
        root.insert(
            "samplers".into(),
            json!([{
                "magFilter": LINEAR,
                "minFilter": LINEAR,
                "wrapS": CLAMP_TO_EDGE,
                "wrapT": CLAMP_TO_EDGE,
            }]),
        );
        root.insert("textures".into(), json!([{"sampler": 0, "source": 0}]));
    }

    root.insert("nodes".into(), Value::Array(nodes));
    root.insert("meshes".into(), Value::Array(meshes));
    root.insert("materials".into(), Value::Array(materials));
    bin.data.resize(bin.data.len().next_multiple_of(4), 0);
    root.insert("accessors".into(), Value::Array(std::mem::take(&mut bin.accessors)));
    root.insert("bufferViews".into(), Value::Array(std::mem::take(&mut bin.views)));
    root.insert("buffers".into(), json!([{"byteLength": bin.data.len()}]));

    let mut json = serde_json::to_vec(&Value::Object(root))
        .map_err(|e| Error::InvalidArgument(format!("glTF export: cannot encode the JSON: {e}")))?;
    json.resize(json.len().next_multiple_of(4), b' ');
    let total = GLB_OVERHEAD + json.len() as u64 + bin.data.len() as u64;
    if total > limit {
        return Err(too_large(total));
    }
    let mut out = Vec::with_capacity(total as usize);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_JSON.to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&(bin.data.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_BIN.to_le_bytes());
    out.extend_from_slice(&bin.data);
    Ok(out)
}

fn too_large(bytes: u64) -> Error {
    Error::InvalidArgument(format!(
        "glTF export: the file would take at least {bytes} bytes, more than a GLB file can hold ({MAX_GLB_BYTES} bytes: its lengths are u32)"
    ))
}

/// The binary chunk under construction, with its buffer views and accessors.
struct Bin {
    data: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
    limit: u64,
}

impl Bin {
    /// A buffer view of `len` bytes on a 4-byte boundary, filled by `write`.
    fn view(&mut self, len: usize, target: Option<u32>, write: impl FnOnce(&mut Vec<u8>)) -> Result<usize> {
        let start = self.data.len().next_multiple_of(4);
        let end = start as u64 + len as u64;
        if end + GLB_OVERHEAD > self.limit {
            return Err(too_large(end + GLB_OVERHEAD));
        }
        self.data.resize(start, 0);
        self.data.reserve(len);
        write(&mut self.data);
        debug_assert_eq!(self.data.len(), start + len);
        let mut view = json!({"buffer": 0, "byteOffset": start, "byteLength": len});
        if let Some(t) = target {
            view["target"] = json!(t);
        }
        self.views.push(view);
        Ok(self.views.len() - 1)
    }

    fn accessor(&mut self, view: usize, component: u32, count: usize, ty: &str) -> usize {
        self.accessors.push(json!({
            "bufferView": view,
            "componentType": component,
            "count": count,
            "type": ty,
        }));
        self.accessors.len() - 1
    }

    /// An f32 accessor of `values` (`components` per element) in its own view; with its
    /// per-component min and max when `bounds`.
    fn floats(
        &mut self,
        values: &[f32],
        ty: &str,
        components: usize,
        target: Option<u32>,
        bounds: bool,
    ) -> Result<usize> {
        let view = self.view(values.len() * 4, target, |out| {
            values.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
        })?;
        let acc = self.accessor(view, FLOAT, values.len() / components, ty);
        if bounds {
            let mut lo = vec![f32::INFINITY; components];
            let mut hi = vec![f32::NEG_INFINITY; components];
            for e in values.chunks_exact(components) {
                for (c, &v) in e.iter().enumerate() {
                    lo[c] = lo[c].min(v);
                    hi[c] = hi[c].max(v);
                }
            }
            // f32 values written as the f64 they are: exactly what the data holds.
            let f64s = |v: Vec<f32>| v.into_iter().map(f64::from).collect::<Vec<f64>>();
            self.accessors[acc]["min"] = json!(f64s(lo));
            self.accessors[acc]["max"] = json!(f64s(hi));
        }
        Ok(acc)
    }

    /// An unsigned integer accessor of `values` stored as `component` (5121, 5123, 5125; the
    /// values fit, the callers choose the type from the range).
    fn ints(
        &mut self,
        values: &[u32],
        component: u32,
        ty: &str,
        components: usize,
        target: Option<u32>,
    ) -> Result<usize> {
        let size = match component {
            UNSIGNED_BYTE => 1,
            UNSIGNED_SHORT => 2,
            _ => 4,
        };
        let view = self.view(values.len() * size, target, |out| {
            for &v in values {
                match size {
                    1 => out.push(v as u8),
                    2 => out.extend_from_slice(&(v as u16).to_le_bytes()),
                    _ => out.extend_from_slice(&v.to_le_bytes()),
                }
            }
        })?;
        Ok(self.accessor(view, component, values.len() / components, ty))
    }
}

/// The primitive of mesh `i`, its data written to `bin`.
fn write_primitive(
    bin: &mut Bin,
    m: &ExportMesh,
    joint_count: usize,
    format: WeightFormat,
    i: usize,
) -> Result<Value> {
    let mesh = m.mesh;
    let mut attributes = Map::new();
    let positions: Vec<f32> = mesh.positions().iter().flat_map(|p| p.to_array()).collect();
    attributes.insert("POSITION".into(), json!(bin.floats(&positions, "VEC3", 3, Some(ARRAY_BUFFER), true)?));
    drop(positions);
    let normals: Vec<f32> = unit_normals(mesh).iter().flat_map(|n| n.to_array()).collect();
    attributes.insert("NORMAL".into(), json!(bin.floats(&normals, "VEC3", 3, Some(ARRAY_BUFFER), false)?));
    drop(normals);
    if let Some(uvs) = mesh.uvs() {
        // glTF's v points down from the top of the image, layermesh's up.
        let flipped: Vec<f32> = uvs.iter().flat_map(|t| [t.x, (1.0 - f64::from(t.y)) as f32]).collect();
        attributes
            .insert("TEXCOORD_0".into(), json!(bin.floats(&flipped, "VEC2", 2, Some(ARRAY_BUFFER), false)?));
    }
    if let Some(weights) = m.weights {
        let influences = weights.influences();
        let (floats, codes): (Vec<f32>, Vec<u32>) = match format {
            WeightFormat::F32 => {
                (influences.iter().flat_map(|inf| weights_f32(inf.weights)).collect(), Vec::new())
            }
            WeightFormat::Unorm16 => (
                Vec::new(),
                influences.iter().flat_map(|inf| weights_unorm16(inf.weights).map(u32::from)).collect(),
            ),
        };
        let positive =
            |s: usize| floats.get(s).is_some_and(|&w| w > 0.0) || codes.get(s).is_some_and(|&c| c > 0);
        let joints: Vec<u32> = (influences.iter().flat_map(|inf| inf.joints).enumerate())
            .map(|(s, joint)| if positive(s) { u32::from(joint) } else { 0 })
            .collect();
        let component = if joint_count < 256 { UNSIGNED_BYTE } else { UNSIGNED_SHORT };
        attributes
            .insert("JOINTS_0".into(), json!(bin.ints(&joints, component, "VEC4", 4, Some(ARRAY_BUFFER))?));
        let weights = match format {
            WeightFormat::F32 => bin.floats(&floats, "VEC4", 4, Some(ARRAY_BUFFER), false)?,
            WeightFormat::Unorm16 => {
                let accessor = bin.ints(&codes, UNSIGNED_SHORT, "VEC4", 4, Some(ARRAY_BUFFER))?;
                bin.accessors[accessor]["normalized"] = json!(true);
                accessor
            }
        };
        attributes.insert("WEIGHTS_0".into(), json!(weights));
    }
    let indices: Vec<u32> = mesh.triangles().iter().flatten().copied().collect();
    let component = if mesh.vertex_count() < 65536 { UNSIGNED_SHORT } else { UNSIGNED_INT };
    let indices = bin.ints(&indices, component, "SCALAR", 1, Some(ELEMENT_ARRAY_BUFFER))?;
    Ok(json!({"attributes": attributes, "indices": indices, "material": i, "mode": 4}))
}

/// Unit vertex normals: the mesh's own (renormalised) where usable, else the area-weighted
/// vertex normal, else +Z.
fn unit_normals(mesh: &Mesh) -> Vec<Vec3> {
    let given = mesh.normals();
    let usable = |n: DVec3| n.try_normalize();
    let needs_area = given.is_none_or(|ns| ns.iter().any(|n| usable(n.as_dvec3()).is_none()));
    let area = if needs_area { mesh.vertex_normals() } else { Vec::new() };
    (0..mesh.vertex_count())
        .map(|v| {
            given
                .and_then(|ns| usable(ns[v].as_dvec3()))
                .or_else(|| area.get(v).and_then(|&n| usable(n)))
                .unwrap_or(DVec3::Z)
                .as_vec3()
        })
        .collect()
}

/// Weights (non-negative, positive sum) as f32 summing to 1 as closely as f32 allows: every
/// weight rounded after renormalising in f64, except the largest, which takes the residual.
fn weights_f32(w: [f64; MAX_INFLUENCES]) -> [f32; MAX_INFLUENCES] {
    let sum: f64 = w.iter().sum();
    let w = w.map(|x| x / sum);
    let big = (0..MAX_INFLUENCES).fold(0, |b, k| if w[k] > w[b] { k } else { b });
    let mut out = w.map(|x| x as f32);
    let rest: f64 = (0..MAX_INFLUENCES).filter(|&k| k != big).map(|k| f64::from(out[k])).sum();
    let target = ((1.0 - rest) as f32).max(0.0);
    // The f32 sum (in order, as a shader adds them) first, then the exact sum.
    let cost = |o: &[f32; MAX_INFLUENCES]| {
        let f32_sum = o.iter().fold(0.0f32, |s, &x| s + x);
        let exact: f64 = o.iter().map(|&x| f64::from(x)).sum();
        ((f64::from(f32_sum) - 1.0).abs(), (exact - 1.0).abs())
    };
    let mut best = out;
    best[big] = target;
    for candidate in [target.next_down(), target.next_up()] {
        if candidate < 0.0 {
            continue;
        }
        out[big] = candidate;
        if cost(&out) < cost(&best) {
            best = out;
        }
    }
    best
}

/// Weights (non-negative, positive sum) as 16-bit unsigned normalized codes (c / 65535) whose
/// sum is exactly 65535, so that a viewer's sum is 1: each weight renormalised in f64, floored,
/// and the remaining units given one each to the largest remainders (ties to the lower slot).
/// Every code is within one unit of its exact w * 65535, so a weight is off by under 1.6e-5.
fn weights_unorm16(w: [f64; MAX_INFLUENCES]) -> [u16; MAX_INFLUENCES] {
    let sum: f64 = w.iter().sum();
    let scaled = w.map(|x| x / sum * f64::from(u16::MAX));
    let mut codes = scaled.map(|x| x.floor().clamp(0.0, f64::from(u16::MAX)) as u16);
    let given: u32 = codes.iter().map(|&c| u32::from(c)).sum();
    let mut order: [usize; MAX_INFLUENCES] = std::array::from_fn(|k| k);
    let remainder = |k: usize| scaled[k] - f64::from(codes[k]);
    order.sort_by(|&a, &b| remainder(b).total_cmp(&remainder(a)).then(a.cmp(&b)));
    // The floors lose less than one unit each, so at most MAX_INFLUENCES - 1 units remain.
    let missing = (u32::from(u16::MAX).saturating_sub(given) as usize).min(MAX_INFLUENCES);
    for &k in &order[..missing] {
        codes[k] += 1;
    }
    codes
}

/// The animation of `clip` (its frames checked and normalised in `frames`).
fn write_animation(bin: &mut Bin, skeleton: &Skeleton, clip: &Clip, frames: &[Pose]) -> Result<Value> {
    let n = frames.len();
    let times: Vec<f32> = (0..n).map(|f| (f as f64 * clip.frame_time) as f32).collect();
    let input = bin.floats(&times, "SCALAR", 1, None, true)?;
    let mut samplers = Vec::new();
    let mut channels = Vec::new();
    let mut channel = |bin: &mut Bin, j: usize, path: &str, values: &[f32], ty: &str, comps: usize| {
        let output = bin.floats(values, ty, comps, None, false)?;
        samplers.push(json!({"input": input, "output": output, "interpolation": "LINEAR"}));
        channels.push(json!({"sampler": samplers.len() - 1, "target": {"node": j, "path": path}}));
        Ok::<(), Error>(())
    };
    for (j, joint) in skeleton.joints().iter().enumerate() {
        let mut rotations = Vec::with_capacity(4 * n);
        let mut previous: Option<DQuat> = None;
        for pose in frames {
            let mut q = pose.rotations[j].normalize();
            if previous.is_some_and(|p| p.dot(q) < 0.0) {
                q = -q;
            }
            previous = Some(q);
            rotations.extend(q.to_array().map(|x| x as f32));
        }
        channel(bin, j, "rotation", &rotations, "VEC4", 4)?;
        let first = frames[0].translations[j];
        if joint.parent.is_none() || frames.iter().any(|p| p.translations[j] != first) {
            let translations: Vec<f32> =
                frames.iter().flat_map(|p| p.translations[j].to_array().map(|x| x as f32)).collect();
            channel(bin, j, "translation", &translations, "VEC3", 3)?;
        }
    }
    Ok(json!({"name": clip.name, "samplers": samplers, "channels": channels}))
}

/// Checks everything [`write_glb`] needs of its input; returns the clip's poses checked (unit
/// rotations), empty without a clip.
fn check(export: &GltfExport) -> Result<Vec<Pose>> {
    let bad = |m: String| Err(Error::InvalidArgument(format!("glTF export: {m}")));
    if export.meshes.is_empty() {
        return bad("no meshes to write (a glTF export needs at least one mesh)".into());
    }
    for (i, m) in export.meshes.iter().enumerate() {
        let what = format!("mesh {i} ('{}')", m.name);
        if let Some(weights) = m.weights {
            let Some(skeleton) = export.skeleton else {
                return bad(format!("{what} has skin weights, but the export has no skeleton"));
            };
            if weights.len() != m.mesh.vertex_count() {
                return bad(format!(
                    "{what} has {} skin weights for {} vertices (one per vertex needed)",
                    weights.len(),
                    m.mesh.vertex_count()
                ));
            }
            for (v, inf) in weights.influences().iter().enumerate() {
                let mut sum = 0.0;
                for (&j, &w) in inf.joints.iter().zip(&inf.weights) {
                    if !(w.is_finite() && w >= 0.0) {
                        return bad(format!(
                            "{what} vertex {v} has skin weight {w} for joint {j}; weights must be finite and non-negative"
                        ));
                    }
                    if w > 0.0 && usize::from(j) >= skeleton.len() {
                        return bad(format!(
                            "{what} vertex {v} is weighted to joint {j}, but the skeleton has {} joints",
                            skeleton.len()
                        ));
                    }
                    sum += w;
                }
                if !(sum > 0.0 && sum.is_finite()) {
                    return bad(format!("{what} vertex {v} has no positive skin weight"));
                }
            }
        }
        if m.displacement {
            if export.displacement.is_none() {
                return bad(format!("{what} asks for the displacement image, but the export has none"));
            }
            if m.mesh.uvs().is_none() {
                return bad(format!(
                    "{what} asks for the displacement image, but has no uvs to map it (TEXCOORD_0)"
                ));
            }
        }
    }
    if let Some(img) = export.displacement {
        if !img.png.starts_with(&PNG_SIGNATURE) {
            return bad(format!(
                "the displacement image ({} bytes) is not a PNG file (no PNG signature)",
                img.png.len()
            ));
        }
        if !(img.offset.is_finite() && img.scale.is_finite()) {
            return bad(format!(
                "the displacement image's offset {} and scale {} must be finite",
                img.offset, img.scale
            ));
        }
    }
    if let Some(skeleton) = export.skeleton {
        for (j, world) in skeleton.bind_world().iter().enumerate() {
            let inverse = world.inverse().to_mat4().to_cols_array();
            if inverse.iter().any(|&x| !(x as f32).is_finite()) {
                return bad(format!(
                    "joint {j} ('{}'): the inverse of its bind world transform does not fit in f32",
                    skeleton.joints()[j].name
                ));
            }
        }
    }
    let Some(clip) = export.clip else { return Ok(Vec::new()) };
    let Some(skeleton) = export.skeleton else {
        return bad(format!("the clip '{}' needs a skeleton to animate, but the export has none", clip.name));
    };
    clip.check(skeleton)
        .map_err(|e| Error::InvalidArgument(format!("glTF export: clip '{}': {e}", clip.name)))?;
    let mut frames = Vec::with_capacity(clip.frames.len());
    for (f, pose) in clip.frames.iter().enumerate() {
        let pose = skeleton.check_pose(pose)?;
        if let Some(j) = pose.translations.iter().position(|t| !t.as_vec3().is_finite()) {
            let t = pose.translations[j];
            return bad(format!(
                "clip '{}': frame {f}: joint {j} ('{}') translation ({:?}, {:?}, {:?}) does not fit in f32",
                clip.name,
                skeleton.joints()[j].name,
                t.x,
                t.y,
                t.z
            ));
        }
        frames.push(pose);
    }
    let mut previous = None;
    for f in 0..frames.len() {
        let t = (f as f64 * clip.frame_time) as f32;
        if !t.is_finite() || previous.is_some_and(|p| t <= p) {
            return bad(format!(
                "clip '{}': the time of frame {f} ({} s) is not finite or not after the previous frame's in f32",
                clip.name,
                f as f64 * clip.frame_time
            ));
        }
        previous = Some(t);
    }
    Ok(frames)
}

#[cfg(test)]
mod tests;
