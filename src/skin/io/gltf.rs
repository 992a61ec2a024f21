//! Skinned glTF 2.0 models: the mesh (as [`read_gltf`] reads it), the skin's skeleton and
//! weights, and the animations as motion clips.
//!
//! - **Skeleton.** The joints of `skins[0]`, in the skin's order (JOINTS_0 indexes it), named by
//!   their nodes (`joint_<i>` when a node has no name). A joint's parent is its nearest ancestor
//!   node that is also a joint. Bind world transforms come from the inverse bind matrices:
//!   `bind_world[j] = N * inverseBindMatrices[j]^-1` with N the world matrix of the skinned mesh
//!   node, which is how [`read_gltf`] places the mesh; so the bind pose reproduces the mesh as
//!   read. (Without inverse bind matrices, the node hierarchy's placement is used.) Matrices are
//!   reduced to their rigid part: joint scale is not supported, and one that differs from 1 by
//!   more than 1e-3 is an error.
//! - **Weights.** JOINTS_0/WEIGHTS_0 of every triangle primitive (float, or normalized
//!   unsigned byte/short), repaired as [`SkinWeights::from_slots`] does: real files have sums
//!   other than 1 (210 of CesiumMan's vertices have sums from 0.18 to 0.99), and these are renormalised and reported.
//!   Every mesh instance in the scene must use skin 0.
//! - **Animations.** Each animation becomes a [`Clip`] sampled at a uniform frame time (the
//!   smallest key interval of its samplers, at least 1/240 s) from its first to its last key;
//!   LINEAR (slerp for rotations), STEP and CUBICSPLINE samplers are evaluated as the spec
//!   gives. Channels on joint nodes drive the pose (translation and rotation); a joint without a
//!   channel keeps its node's rest transform. Scale and morph-weight channels, and channels on
//!   non-joint nodes, are ignored and listed in the notes. Node transforms between a joint and
//!   its parent joint (non-joint nodes) are taken at rest.

use std::path::Path;

use glam::{DMat4, DQuat, DVec3};

use crate::error::{Error, Result};
use crate::mesh::Mesh;
use crate::mesh::io::LoadReport;
use crate::mesh::io::gltf::{
    Document, PlacedNode, node_matrix, read_accessor_f32, read_accessor_u32, read_gltf, scene_nodes,
};
use crate::skin::motion::Clip;
use crate::skin::skeleton::{Joint, Pose, Rigid, Skeleton};
use crate::skin::weights::{SkinWeights, WeightRepairs};

/// A skinned model read from glTF.
#[derive(Clone, Debug)]
pub struct GltfModel {
    /// The mesh in its bind pose, placed by the node hierarchy, not welded.
    pub mesh: Mesh,
    pub load: LoadReport,
    pub skeleton: Skeleton,
    /// One entry per mesh vertex.
    pub weights: SkinWeights,
    pub repairs: WeightRepairs,
    pub clips: Vec<Clip>,
    /// What was changed or left out, in words (for reports and the CLI's JSON).
    pub notes: Vec<String>,
}

/// Reads a skinned .glb/.gltf held in memory (see the module documentation).
pub fn read_gltf_model(bytes: &[u8], name: &str, base_dir: Option<&Path>) -> Result<GltfModel> {
    let (mesh, load) = read_gltf(bytes, name, base_dir)?;
    let doc = Document::parse(bytes, name, base_dir)?;
    let mut notes = Vec::new();
    if doc.array("skins")?.is_empty() {
        return Err(doc.error("skins", "the file has no skin: a skinned model needs skins[0]"));
    }
    let skin = doc.object("skins", 0)?;
    let joint_nodes = doc.references(skin, "joints", "nodes", "skins[0]")?;
    if joint_nodes.is_empty() {
        return Err(doc.error("skins[0]", "the skin has no joints"));
    }
    let nodes_len = doc.array("nodes")?.len();
    let mut parent_node = vec![None; nodes_len];
    for i in 0..nodes_len {
        for c in doc.references(doc.object("nodes", i)?, "children", "nodes", &format!("nodes[{i}]"))? {
            parent_node[c] = Some(i);
        }
    }
    let placed = scene_nodes(&doc)?;
    let mut world_of = vec![None; nodes_len];
    for p in &placed {
        world_of[p.node] = Some(p.world);
    }

    let (mesh_world, slots) = skinned_mesh_slots(&doc, name, &placed, &parent_node, &mut notes)?;
    if slots.0.len() != mesh.vertex_count() {
        return Err(doc.error(
            "skins[0]",
            format!("{} skinned vertices for a mesh of {} vertices", slots.0.len(), mesh.vertex_count()),
        ));
    }

    let ibm = match doc.reference(skin, "inverseBindMatrices", "accessors", "skins[0]")? {
        Some(a) => {
            let values = read_accessor_f32(&doc, a)?;
            if values.len() != 16 * joint_nodes.len() {
                return Err(doc.error(
                    format!("accessors[{a}]"),
                    format!("{} inverse bind matrices for {} joints", values.len() / 16, joint_nodes.len()),
                ));
            }
            Some(values)
        }
        None => None,
    };
    let bind = |n: usize, j: usize| match &ibm {
        Some(v) => {
            let m = DMat4::from_cols_array(&std::array::from_fn(|k| v[16 * j + k] as f64));
            Ok(mesh_world * m.inverse())
        }
        None => {
            world_of[n].ok_or_else(|| doc.error(format!("nodes[{n}]"), "a joint node is not in the scene"))
        }
    };
    let (bind_world, parents, names) = skin_joints(&doc, &joint_nodes, &parent_node, bind)?;
    if names.iter().any(|s| s.starts_with("joint_")) {
        notes.push("some joint nodes have no name: named joint_<index in the skin>".into());
    }
    let joints: Vec<Joint> = (0..joint_nodes.len())
        .map(|j| Joint {
            name: names[j].clone(),
            parent: parents[j],
            bind: match parents[j] {
                Some(p) => bind_world[p].inverse().compose(&bind_world[j]),
                None => bind_world[j],
            },
        })
        .collect();
    let skeleton = Skeleton::new(joints).map_err(|e| doc.error("skins[0]", e.to_string()))?;
    let (weights, repairs) = SkinWeights::from_slots(&slots.0, &slots.1, skeleton.len())
        .map_err(|e| doc.error("skins[0]", format!("JOINTS_0/WEIGHTS_0: {e}")))?;
    if repairs.renormalized > 0 {
        notes.push(format!(
            "WEIGHTS_0: {} of {} vertices had weight sums other than 1 (from {:.4} to {:.4}) and were renormalised",
            repairs.renormalized,
            weights.len(),
            repairs.min_sum,
            repairs.max_sum
        ));
    }

    let prefix = joint_prefixes(&doc, &joint_nodes, &parent_node, &parents)?;
    let rest_local: Vec<Rigid> = joint_nodes
        .iter()
        .map(|&n| rigid(&doc, &node_matrix(&doc, n)?, &format!("nodes[{n}]"), "rest transform"))
        .collect::<Result<_>>()?;

    let mut clips = Vec::new();
    for a in 0..doc.array("animations")?.len() {
        if let Some(clip) = read_animation(&doc, a, &joint_nodes, &prefix, &rest_local, &mut notes)? {
            clips.push(clip);
        }
    }
    Ok(GltfModel { mesh, load, skeleton, weights, repairs, clips, notes })
}

/// The skinned mesh instances, in read_gltf's order, each of which must be skinned with skin
/// 0: the world transform of the first and the JOINTS_0/WEIGHTS_0 slots of all.
#[allow(clippy::type_complexity)]
fn skinned_mesh_slots(
    doc: &Document,
    name: &str,
    placed: &[PlacedNode],
    parent_node: &[Option<usize>],
    notes: &mut Vec<String>,
) -> Result<(DMat4, (Vec<[u32; 4]>, Vec<[f64; 4]>))> {
    let mut mesh_world = None;
    let mut slots: (Vec<[u32; 4]>, Vec<[f64; 4]>) = (Vec::new(), Vec::new());
    for p in placed {
        let loc = format!("nodes[{}]", p.node);
        let node = doc.object("nodes", p.node)?;
        let Some(m) = doc.reference(node, "mesh", "meshes", &loc)? else { continue };
        match doc.reference(node, "skin", "skins", &loc)? {
            Some(0) => {}
            Some(s) => {
                return Err(Error::Unsupported(format!(
                    "{name}: {loc} uses skins[{s}]; only skins[0] is read"
                )));
            }
            None => {
                return Err(Error::Unsupported(format!(
                    "{name}: {loc} holds meshes[{m}] without a skin; a skinned model must skin every mesh"
                )));
            }
        }
        if parent_node[p.node].is_some() {
            notes.push(format!(
                "{loc}: the skinned mesh node is not a scene root; its node transform is applied (as the inverse bind matrices expect)"
            ));
        }
        mesh_world.get_or_insert(p.world);
        read_slots(doc, m, &mut slots)?;
    }
    let mesh_world =
        mesh_world.ok_or_else(|| doc.error("nodes", "no node of the scene holds a skinned mesh"))?;
    Ok((mesh_world, slots))
}

/// The skin's joints, in skin order: bind world transforms (`bind(node, joint)`), parent
/// joints (the nearest ancestor node that is a joint) and names (`joint_<j>` when unnamed).
#[allow(clippy::type_complexity)]
fn skin_joints(
    doc: &Document,
    joint_nodes: &[usize],
    parent_node: &[Option<usize>],
    bind: impl Fn(usize, usize) -> Result<DMat4>,
) -> Result<(Vec<Rigid>, Vec<Option<usize>>, Vec<String>)> {
    let joint_of_node = |n: usize| joint_nodes.iter().position(|&j| j == n);
    let mut bind_world = Vec::with_capacity(joint_nodes.len());
    let mut parents = Vec::with_capacity(joint_nodes.len());
    let mut names = Vec::with_capacity(joint_nodes.len());
    for (j, &n) in joint_nodes.iter().enumerate() {
        let loc = format!("nodes[{n}]");
        let matrix = bind(n, j)?;
        bind_world.push(rigid(doc, &matrix, &loc, "bind transform")?);
        let mut up = parent_node[n];
        while let Some(p) = up {
            if joint_of_node(p).is_some() {
                break;
            }
            up = parent_node[p];
        }
        parents.push(up.and_then(joint_of_node));
        let node = doc.object("nodes", n)?;
        names.push(match node.get("name").and_then(|v| v.as_str()) {
            Some(s) if !s.is_empty() => s.to_string(),
            _ => format!("joint_{j}"),
        });
    }
    Ok((bind_world, parents, names))
}

/// The fixed transform from each joint's node-local frame to our local frame: the rest
/// transforms of the non-joint nodes between it and its parent joint (for roots, the world
/// of its parent node).
fn joint_prefixes(
    doc: &Document,
    joint_nodes: &[usize],
    parent_node: &[Option<usize>],
    parents: &[Option<usize>],
) -> Result<Vec<Rigid>> {
    let mut prefix = Vec::with_capacity(joint_nodes.len());
    for (j, &n) in joint_nodes.iter().enumerate() {
        let mut m = DMat4::IDENTITY;
        let mut up = parent_node[n];
        while let Some(p) = up {
            if Some(p) == parents[j].map(|pj| joint_nodes[pj]) {
                break;
            }
            m = node_matrix(doc, p)? * m;
            up = parent_node[p];
        }
        prefix.push(rigid(doc, &m, &format!("nodes[{n}]"), "parent transform")?);
    }
    Ok(prefix)
}

/// Appends the JOINTS_0/WEIGHTS_0 slots of meshes[m]'s triangle primitives.
fn read_slots(doc: &Document, m: usize, out: &mut (Vec<[u32; 4]>, Vec<[f64; 4]>)) -> Result<()> {
    let mesh = doc.object("meshes", m)?;
    let primitives = mesh.get("primitives").and_then(|v| v.as_array()).map(Vec::len).unwrap_or(0);
    for k in 0..primitives {
        let loc = format!("meshes[{m}].primitives[{k}]");
        let p = mesh["primitives"][k].as_object().ok_or_else(|| doc.error(&loc, "must be a JSON object"))?;
        if !matches!(doc.opt_index(p, "mode", &loc)?.unwrap_or(4), 4..=6) {
            continue;
        }
        let attributes = p
            .get("attributes")
            .and_then(|v| v.as_object())
            .ok_or_else(|| doc.error(&loc, "no attributes"))?;
        let position = doc.req_index(attributes, "POSITION", &loc)?;
        let count = doc.accessor(position)?.count;
        let (Some(ja), Some(wa)) = (
            doc.reference(attributes, "JOINTS_0", "accessors", &loc)?,
            doc.reference(attributes, "WEIGHTS_0", "accessors", &loc)?,
        ) else {
            return Err(doc.error(&loc, "a skinned primitive needs JOINTS_0 and WEIGHTS_0"));
        };
        let joints = read_accessor_u32(doc, ja)?;
        let weights = read_accessor_f32(doc, wa)?;
        if joints.len() != 4 * count || weights.len() != 4 * count {
            return Err(doc.error(
                &loc,
                format!(
                    "JOINTS_0 and WEIGHTS_0 must be VEC4 with {count} elements (found {} and {} values)",
                    joints.len(),
                    weights.len()
                ),
            ));
        }
        out.0.extend(joints.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]));
        out.1.extend(weights.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]].map(f64::from)));
    }
    Ok(())
}

fn rigid(doc: &Document, m: &DMat4, loc: &str, what: &str) -> Result<Rigid> {
    let r = Rigid::from_mat4(m)
        .ok_or_else(|| doc.error(loc, format!("the {what} is singular, mirrored or not finite")))?;
    let (scale, _, _) = m.to_scale_rotation_translation();
    if (scale - DVec3::ONE).abs().max_element() > 1e-3 {
        return Err(Error::Unsupported(format!(
            "{}: {loc}: the {what} scales by {scale:?}; joints with scale are not supported",
            doc.name
        )));
    }
    Ok(r)
}

/// One sampler: key times and values (components per key: 3 or 4, times 3 for CUBICSPLINE).
struct Sampler {
    times: Vec<f32>,
    values: Vec<f32>,
    interpolation: Interpolation,
}

#[derive(Clone, Copy, PartialEq)]
enum Interpolation {
    Linear,
    Step,
    CubicSpline,
}

impl Sampler {
    /// The value at time t (clamped to the key range); `width` 3 or 4, `rotation` slerps.
    fn sample(&self, t: f64, width: usize, rotation: bool) -> Vec<f64> {
        let n = self.times.len();
        let keys = |k: usize| -> &[f32] {
            let stride = if self.interpolation == Interpolation::CubicSpline { 3 * width } else { width };
            let offset = if self.interpolation == Interpolation::CubicSpline { width } else { 0 };
            &self.values[k * stride + offset..k * stride + offset + width]
        };
        let at = |k: usize| keys(k).iter().map(|&x| x as f64).collect::<Vec<_>>();
        if n == 1 || t <= self.times[0] as f64 {
            return at(0);
        }
        if t >= self.times[n - 1] as f64 {
            return at(n - 1);
        }
        let k = self.times.partition_point(|&x| (x as f64) <= t).clamp(1, n - 1) - 1;
        let (t0, t1) = (self.times[k] as f64, self.times[k + 1] as f64);
        let dt = t1 - t0;
        let s = if dt > 0.0 { (t - t0) / dt } else { 0.0 };
        match self.interpolation {
            Interpolation::Step => at(k),
            Interpolation::Linear if rotation => {
                let q0 = quat(&at(k));
                let q1 = quat(&at(k + 1));
                let q = q0.slerp(q1, s);
                vec![q.x, q.y, q.z, q.w]
            }
            Interpolation::Linear => at(k).iter().zip(at(k + 1)).map(|(a, b)| a + (b - a) * s).collect(),
            Interpolation::CubicSpline => {
                let stride = 3 * width;
                let v =
                    |key: usize, part: usize, c: usize| self.values[key * stride + part * width + c] as f64;
                let (s2, s3) = (s * s, s * s * s);
                let out: Vec<f64> = (0..width)
                    .map(|c| {
                        (2.0 * s3 - 3.0 * s2 + 1.0) * v(k, 1, c)
                            + (s3 - 2.0 * s2 + s) * dt * v(k, 2, c)
                            + (-2.0 * s3 + 3.0 * s2) * v(k + 1, 1, c)
                            + (s3 - s2) * dt * v(k + 1, 0, c)
                    })
                    .collect();
                if rotation {
                    let q = quat(&out).normalize();
                    vec![q.x, q.y, q.z, q.w]
                } else {
                    out
                }
            }
        }
    }
}

fn quat(v: &[f64]) -> DQuat {
    DQuat::from_xyzw(v[0], v[1], v[2], v[3])
}

fn read_sampler(
    doc: &Document,
    a: usize,
    s: usize,
    anim: &serde_json::Map<String, serde_json::Value>,
) -> Result<Sampler> {
    let loc = format!("animations[{a}].samplers[{s}]");
    let obj = anim
        .get("samplers")
        .and_then(|v| v.as_array())
        .and_then(|v| v.get(s))
        .and_then(|v| v.as_object())
        .ok_or_else(|| doc.error(&loc, "no such sampler object"))?;
    let input = doc.req_index(obj, "input", &loc)?;
    let output = doc.req_index(obj, "output", &loc)?;
    let interpolation = match obj.get("interpolation").and_then(|v| v.as_str()).unwrap_or("LINEAR") {
        "LINEAR" => Interpolation::Linear,
        "STEP" => Interpolation::Step,
        "CUBICSPLINE" => Interpolation::CubicSpline,
        other => return Err(doc.error(&loc, format!("unknown interpolation '{other}'"))),
    };
    let times = read_accessor_f32(doc, input)?;
    let values = read_accessor_f32(doc, output)?;
    if times.is_empty() || times.iter().any(|t| !t.is_finite()) || times.windows(2).any(|w| w[1] < w[0]) {
        return Err(doc.error(&loc, "key times must be finite, non-empty and non-decreasing"));
    }
    if values.iter().any(|v| !v.is_finite()) {
        return Err(doc.error(&loc, "an output value is not finite"));
    }
    Ok(Sampler { times, values, interpolation })
}

fn read_animation(
    doc: &Document,
    a: usize,
    joint_nodes: &[usize],
    prefix: &[Rigid],
    rest_local: &[Rigid],
    notes: &mut Vec<String>,
) -> Result<Option<Clip>> {
    let loc = format!("animations[{a}]");
    let anim = doc.object("animations", a)?;
    let channels = anim.get("channels").and_then(|v| v.as_array()).cloned().unwrap_or_default();
    let n = joint_nodes.len();
    let mut rotation: Vec<Option<usize>> = vec![None; n];
    let mut translation: Vec<Option<usize>> = vec![None; n];
    let mut samplers: Vec<Sampler> = Vec::new();
    let mut ignored = 0usize;
    for (c, ch) in channels.iter().enumerate() {
        let cloc = format!("{loc}.channels[{c}]");
        let ch = ch.as_object().ok_or_else(|| doc.error(&cloc, "must be a JSON object"))?;
        let s = doc.req_index(ch, "sampler", &cloc)?;
        let target =
            ch.get("target").and_then(|v| v.as_object()).ok_or_else(|| doc.error(&cloc, "no target"))?;
        let path = target.get("path").and_then(|v| v.as_str()).unwrap_or("");
        let node = doc.reference(target, "node", "nodes", &cloc)?;
        let joint = node.and_then(|nd| joint_nodes.iter().position(|&j| j == nd));
        let (Some(j), "rotation" | "translation") = (joint, path) else {
            ignored += 1;
            continue;
        };
        let sampler = read_sampler(doc, a, s, anim)?;
        let width = if path == "rotation" { 4 } else { 3 };
        let per_key = if sampler.interpolation == Interpolation::CubicSpline { 3 * width } else { width };
        if sampler.values.len() != per_key * sampler.times.len() {
            return Err(doc.error(
                &cloc,
                format!(
                    "{} output values for {} keys of a {path} channel",
                    sampler.values.len(),
                    sampler.times.len()
                ),
            ));
        }
        samplers.push(sampler);
        let slot = if path == "rotation" { &mut rotation[j] } else { &mut translation[j] };
        *slot = Some(samplers.len() - 1);
    }
    if ignored > 0 {
        notes.push(format!("{loc}: {ignored} channels (scale, weights or non-joint nodes) ignored"));
    }
    if samplers.is_empty() {
        return Ok(None);
    }
    let start = samplers.iter().map(|s| s.times[0]).fold(f32::INFINITY, f32::min) as f64;
    let end = samplers.iter().map(|s| s.times[s.times.len() - 1]).fold(f32::NEG_INFINITY, f32::max) as f64;
    let step = samplers
        .iter()
        .flat_map(|s| s.times.windows(2).map(|w| (w[1] - w[0]) as f64))
        .filter(|&d| d > 1e-6)
        .fold(f64::INFINITY, f64::min)
        .max(1.0 / 240.0);
    let frames = if step.is_finite() { ((end - start) / step).round() as usize + 1 } else { 1 };
    let frame_time = if frames > 1 { (end - start) / (frames - 1) as f64 } else { 1.0 / 30.0 };
    let mut poses = Vec::with_capacity(frames);
    for f in 0..frames {
        let t = start + f as f64 * frame_time;
        let mut pose = Pose { rotations: Vec::with_capacity(n), translations: Vec::with_capacity(n) };
        for j in 0..n {
            let r = match rotation[j] {
                Some(s) => {
                    let q = quat(&samplers[s].sample(t, 4, true));
                    if q.length_squared().is_nan() || q.length_squared() <= 1e-12 {
                        return Err(doc.error(
                            &loc,
                            format!("the rotation of joint {j} at {t} s is not a usable quaternion ({q})"),
                        ));
                    }
                    q.normalize()
                }
                None => rest_local[j].rotation,
            };
            let tr = match translation[j] {
                Some(s) => DVec3::from_slice(&samplers[s].sample(t, 3, false)),
                None => rest_local[j].translation,
            };
            let local = prefix[j].compose(&Rigid::new(r, tr));
            pose.rotations.push(local.rotation);
            pose.translations.push(local.translation);
        }
        poses.push(pose);
    }
    let name = anim
        .get("name")
        .and_then(|v| v.as_str())
        .map(str::to_string)
        .unwrap_or_else(|| format!("animation_{a}"));
    Ok(Some(Clip { name, frame_time, frames: poses }))
}
