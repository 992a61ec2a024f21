//! glTF 2.0: `.glb` (binary container) and `.gltf` (JSON) files; triangle geometry, read only.
//!
//! **Container.** A GLB file is a 12-byte header (magic `glTF`, version 2, total length), a JSON
//! chunk and an optional BIN chunk, every chunk length a multiple of 4; chunks of unknown type
//! are skipped. Input that starts with `{` (after an optional UTF-8 BOM and blanks) is read as
//! plain glTF JSON. Buffers come from the GLB BIN chunk (buffer 0 without a `uri`), from base64
//! `data:` URIs (`data:application/octet-stream;base64,...`, `data:application/gltf-buffer;base64,...`;
//! the media type is not checked) or from files relative to the `base_dir` given to
//! [`read_gltf`] (percent-escapes decoded). A buffer is only read when a buffer view used by the
//! mesh needs it.
//!
//! **Geometry.** The default scene (`scene`, else `scenes[0]`, else every root node) is walked
//! from its root nodes, composing the node transforms (`matrix`, or translation × rotation ×
//! scale with the rotation a unit quaternion x, y, z, w) in f64. Every primitive of every
//! node's `mesh` is appended, one output vertex per POSITION element (elements no index uses
//! are kept; nothing is welded: glTF meshes arrive split at UV and normal seams, see
//! [`Mesh::weld`]):
//! - modes TRIANGLES (4, the default), TRIANGLE_STRIP (5; triangle i is (v_i, v_i+1, v_i+2) for
//!   even i and (v_i, v_i+2, v_i+1) for odd i, as the spec gives) and TRIANGLE_FAN (6;
//!   fan-triangulated from the first vertex) are read; POINTS, LINES, LINE_LOOP and LINE_STRIP
//!   (0-3) are skipped and counted in [`LoadReport::skipped_primitives`]. Strips count in
//!   [`LoadReport::strips_read`], fans of more than three vertices in
//!   [`LoadReport::triangulated_polygons`]; a fan of fewer than three in
//!   [`LoadReport::dropped_faces`].
//! - Non-indexed primitives use the implicit indices 0, 1, 2, ... A triangle repeating a vertex
//!   is dropped and counted in [`LoadReport::dropped_triangles`].
//! - POSITION is transformed by the node's world matrix, NORMAL by the inverse transpose of its
//!   3×3 part and renormalised. A world matrix with a negative determinant (a mirror) reverses
//!   the triangles' winding, as the spec asks, so that they stay front-facing.
//! - TEXCOORD_0 becomes the mesh's uvs with v flipped: glTF puts the uv origin at the top-left
//!   of the image with v pointing down; layermesh has v pointing up (as OBJ, Blender and Maya
//!   do; see [`crate::displacement`]), so v' = 1 - v (u is unchanged).
//! - uvs (normals) are attached only if every triangle primitive has TEXCOORD_0 (NORMAL);
//!   otherwise they are dropped and listed in [`LoadReport::dropped_attributes`].
//! - Other attributes (TANGENT, COLOR_0, TEXCOORD_1, JOINTS_0, WEIGHTS_0, ...), morph targets,
//!   materials, textures, cameras and animations are ignored.
//!
//! **Skinned meshes** are read in their bind pose as placed by the node hierarchy: the world
//! matrix of the node holding the mesh is applied as for any node, and the skin is not. (The
//! spec says that a skinned mesh's node transform is ignored and the joints alone place the
//! mesh; this reader applies no joints, and the node placement is what puts such a mesh in
//! scene space.) For CesiumMan the two agree: its mesh data is Z-up, the root node's matrix
//! turns it Y-up, and at the stored rest pose every joint's world matrix times its inverse bind
//! matrix equals that same root matrix (to within 1e-4). The result stands Y-up with its feet at y = 0, 1.507 m
//! tall.
//!
//! **Errors** are [`Error::Parse`] with a location: `"byte N"` for the GLB container (N the
//! offset of the header field or chunk header at fault; truncation messages give the file
//! length), `"JSON"` (syntax, top-level shape), `"asset"`, `"extensionsRequired"`, `"scene"`,
//! `"scenes[i]"`, `"nodes[i]"`, `"meshes[i].primitives[j]"`, `"accessors[i]"`,
//! `"bufferViews[i]"`, `"buffers[i]"`, and `"end of file"` when no usable triangle is left.
//! [`Error::Unsupported`] covers valid files this reader cannot use: GLB container versions
//! other than 2, glTF versions other than 2.x, sparse accessors, accessors without a buffer
//! view, required compression or instancing extensions, external buffers without a
//! `base_dir`, absolute URIs and data URIs that are not base64. Unreadable external buffers are
//! [`Error::Io`].
//!
//! **Accessor layer.** [`Document`], [`Accessor`], [`read_accessor_f32`], [`read_accessor_u32`],
//! [`scene_nodes`] and [`node_matrix`] are crate-internal building blocks for the skin and
//! animation readers (JOINTS_0/WEIGHTS_0, inverse bind matrices, samplers).

mod document;

use document::describe;
pub(crate) use document::{
    Accessor, AccessorType, Document, PlacedNode, node_matrix, read_accessor_f32, read_accessor_u32,
    scene_nodes,
};

use std::path::Path;

use glam::{DMat3, DMat4, Vec2, Vec3};
use serde_json::{Map, Value};

use super::{LoadReport, parse_error, push_fan};
use crate::error::{Error, Result};
use crate::mesh::Mesh;

/// Reads a .glb (binary) or .gltf (JSON) file held in memory. `base_dir` resolves external
/// buffer URIs of .gltf files (None: external buffers are an error).
///
/// The default scene's triangle primitives are placed by the node hierarchy (skinned meshes in
/// their bind pose, the skin not applied) and concatenated; TEXCOORD_0 becomes the uvs with
/// v flipped (v' = 1 - v: glTF's v points down, layermesh's up). `name` is used as the path in
/// error messages. See the module documentation of `mesh::io` for the details.
pub fn read_gltf(bytes: &[u8], name: &str, base_dir: Option<&Path>) -> Result<(Mesh, LoadReport)> {
    let doc = Document::parse(bytes, name, base_dir)?;
    let mut report = LoadReport { format: doc.format, ..LoadReport::default() };

    // The mesh instances of the scene, each mesh decoded once.
    let mesh_count = doc.array("meshes")?.len();
    let mut decoded: Vec<Option<Vec<Option<Primitive>>>> = (0..mesh_count).map(|_| None).collect();
    let mut instances: Vec<(usize, usize, DMat4)> = Vec::new();
    for placed in scene_nodes(&doc)? {
        let loc = format!("nodes[{}]", placed.node);
        let node = doc.object("nodes", placed.node)?;
        let Some(m) = doc.reference(node, "mesh", "meshes", &loc)? else { continue };
        let slot = decoded.get_mut(m).ok_or_else(|| doc.internal(&loc))?;
        if slot.is_none() {
            *slot = Some(decode_mesh(&doc, m)?);
        }
        instances.push((placed.node, m, placed.world));
    }
    let primitives_of = |m: usize| decoded.get(m).and_then(Option::as_ref).map(Vec::as_slice).unwrap_or(&[]);

    // Totals, attribute presence and counters, before anything big is allocated.
    let (mut vertices, mut triangles) = (0usize, 0usize);
    let (mut all_uvs, mut any_uvs, mut all_normals, mut any_normals) = (true, false, true, false);
    for &(_, m, _) in &instances {
        for p in primitives_of(m) {
            let Some(p) = p else {
                report.skipped_primitives = report.skipped_primitives.saturating_add(1);
                continue;
            };
            vertices = vertices.saturating_add(p.positions.len());
            triangles = triangles.saturating_add(p.triangles.len());
            all_uvs &= p.uvs.is_some();
            any_uvs |= p.uvs.is_some();
            all_normals &= p.normals.is_some();
            any_normals |= p.normals.is_some();
            report.dropped_triangles = report.dropped_triangles.saturating_add(p.counts.dropped_triangles);
            report.triangulated_polygons =
                report.triangulated_polygons.saturating_add(p.counts.triangulated_polygons);
            report.dropped_faces = report.dropped_faces.saturating_add(p.counts.dropped_faces);
            report.strips_read = report.strips_read.saturating_add(p.counts.strips_read);
        }
    }
    if vertices > u32::MAX as usize {
        return Err(Error::TooLarge { what: "vertex", count: vertices });
    }
    if triangles > u32::MAX as usize {
        return Err(Error::TooLarge { what: "triangle", count: triangles });
    }
    if triangles == 0 {
        return Err(parse_error(
            name,
            "end of file",
            format!(
                "no usable triangles ({} mesh instances, {vertices} vertices, {} skipped primitives, {} dropped faces, {} dropped triangles)",
                instances.len(),
                report.skipped_primitives,
                report.dropped_faces,
                report.dropped_triangles
            ),
        ));
    }
    if any_uvs && !all_uvs {
        report.dropped_attributes.push("uvs");
    }
    if any_normals && !all_normals {
        report.dropped_attributes.push("normals");
    }

    let mut positions: Vec<Vec3> = Vec::with_capacity(vertices);
    let mut uvs: Vec<Vec2> = Vec::with_capacity(if all_uvs { vertices } else { 0 });
    let mut normals: Vec<Vec3> = Vec::with_capacity(if all_normals { vertices } else { 0 });
    let mut tris: Vec<[u32; 3]> = Vec::with_capacity(triangles);
    for &(node, m, world) in &instances {
        let linear = DMat3::from_mat4(world);
        let det = linear.determinant();
        // Inverse transpose up to a positive factor: the cofactor matrix (defined even when the
        // matrix is singular), negated for a mirror.
        let (a, b, c) = (linear.x_axis, linear.y_axis, linear.z_axis);
        let mut normal_matrix = DMat3::from_cols(b.cross(c), c.cross(a), a.cross(b));
        if det < 0.0 {
            normal_matrix = -normal_matrix;
        }
        for (j, p) in primitives_of(m).iter().enumerate() {
            let Some(p) = p else { continue };
            let base = u32::try_from(positions.len())
                .map_err(|_| Error::TooLarge { what: "vertex", count: positions.len() })?;
            for (k, v) in p.positions.iter().enumerate() {
                let w = world.transform_point3(v.as_dvec3()).as_vec3();
                if !w.is_finite() {
                    return Err(parse_error(
                        name,
                        format!("nodes[{node}]"),
                        format!(
                            "vertex {k} of meshes[{m}].primitives[{j}] is not finite after the node transform"
                        ),
                    ));
                }
                positions.push(w);
            }
            if all_uvs && let Some(t) = &p.uvs {
                uvs.extend_from_slice(t);
            }
            if all_normals && let Some(n) = &p.normals {
                normals
                    .extend(n.iter().map(|n| (normal_matrix * n.as_dvec3()).normalize_or_zero().as_vec3()));
            }
            for t in &p.triangles {
                let [x, y, z] = t.map(|i| i + base);
                tris.push(if det < 0.0 { [x, z, y] } else { [x, y, z] });
            }
        }
    }
    let mut mesh = Mesh::new(positions, tris)?;
    if all_uvs {
        mesh = mesh.with_uvs(uvs)?;
    }
    if all_normals {
        mesh = mesh.with_normals(normals)?;
    }
    Ok((mesh, report))
}

/// One triangle primitive in mesh space, as decoded from the file.
struct Primitive {
    positions: Vec<Vec3>,
    /// Already flipped to v up.
    uvs: Option<Vec<Vec2>>,
    normals: Option<Vec<Vec3>>,
    /// Indices into `positions`, degenerate triangles removed.
    triangles: Vec<[u32; 3]>,
    /// Per-instance counters (dropped triangles, fans, short fans, strips).
    counts: LoadReport,
}

/// The primitives of `meshes[m]`; `None` for a skipped (points or lines) primitive.
fn decode_mesh(doc: &Document, m: usize) -> Result<Vec<Option<Primitive>>> {
    let loc = format!("meshes[{m}]");
    let mesh = doc.object("meshes", m)?;
    let primitives = match mesh.get("primitives") {
        Some(Value::Array(a)) => a.as_slice(),
        Some(v) => return Err(doc.error(loc, format!("primitives must be an array, found {}", describe(v)))),
        None => &[],
    };
    let mut out = Vec::with_capacity(primitives.len());
    for (j, p) in primitives.iter().enumerate() {
        let loc = format!("{loc}.primitives[{j}]");
        let Value::Object(p) = p else {
            return Err(doc.error(loc, format!("a primitive must be a JSON object, found {}", describe(p))));
        };
        out.push(decode_primitive(doc, p, &loc)?);
    }
    Ok(out)
}

fn decode_primitive(doc: &Document, p: &Map<String, Value>, loc: &str) -> Result<Option<Primitive>> {
    let mode = doc.opt_index(p, "mode", loc)?.unwrap_or(4);
    match mode {
        0..=3 => return Ok(None),
        4..=6 => {}
        _ => return Err(doc.error(loc, format!("unknown primitive mode {mode} (expected 0 to 6)"))),
    }
    let attributes = match p.get("attributes") {
        Some(Value::Object(a)) => a,
        Some(v) => return Err(doc.error(loc, format!("attributes must be an object, found {}", describe(v)))),
        None => return Err(doc.error(loc, "missing required property attributes")),
    };
    let attribute = |key: &str, ty: AccessorType| -> Result<Option<(usize, Accessor)>> {
        let Some(i) = doc.reference(attributes, key, "accessors", loc)? else { return Ok(None) };
        let acc = doc.accessor(i)?;
        if acc.ty != ty {
            return Err(doc.error(
                loc,
                format!("attribute {key} must be {}, but accessors[{i}] is {}", ty.name(), acc.ty.name()),
            ));
        }
        Ok(Some((i, acc)))
    };
    let finite = |values: &[f32], what: &str, i: usize| {
        let width = if what == "TEXCOORD_0" { 2 } else { 3 };
        match values.iter().position(|x| !x.is_finite()) {
            Some(k) => Err(doc.error(
                loc,
                format!("{what} (accessors[{i}]) element {} is not finite (NaN or Inf)", k / width),
            )),
            None => Ok(()),
        }
    };

    let Some((pi, pacc)) = attribute("POSITION", AccessorType::Vec3)? else {
        return Err(doc.error(loc, "no POSITION attribute"));
    };
    let n = pacc.count;
    // Read (and so bounds-checked against the file) before the count is judged.
    let raw = read_accessor_f32(doc, pi)?;
    if n > u32::MAX as usize {
        return Err(Error::TooLarge { what: "vertex", count: n });
    }
    finite(&raw, "POSITION", pi)?;
    let positions: Vec<Vec3> = raw.chunks_exact(3).map(Vec3::from_slice).collect();
    drop(raw);

    let same_count = |key: &str, i: usize, acc: &Accessor| {
        if acc.count == n {
            Ok(())
        } else {
            Err(doc.error(
                loc,
                format!("attribute {key} (accessors[{i}]) has {} elements, POSITION has {n}", acc.count),
            ))
        }
    };
    let normals = match attribute("NORMAL", AccessorType::Vec3)? {
        Some((i, acc)) => {
            same_count("NORMAL", i, &acc)?;
            let raw = read_accessor_f32(doc, i)?;
            finite(&raw, "NORMAL", i)?;
            Some(raw.chunks_exact(3).map(Vec3::from_slice).collect())
        }
        None => None,
    };
    let uvs = match attribute("TEXCOORD_0", AccessorType::Vec2)? {
        Some((i, acc)) => {
            same_count("TEXCOORD_0", i, &acc)?;
            let raw = read_accessor_f32(doc, i)?;
            finite(&raw, "TEXCOORD_0", i)?;
            // glTF: v down from the top of the image; layermesh: v up.
            Some(raw.chunks_exact(2).map(|t| Vec2::new(t[0], 1.0 - t[1])).collect())
        }
        None => None,
    };

    let indices: Vec<u32> = match doc.reference(p, "indices", "accessors", loc)? {
        Some(i) => {
            let acc = doc.accessor(i)?;
            if acc.ty != AccessorType::Scalar {
                return Err(doc.error(
                    loc,
                    format!("indices (accessors[{i}]) must be SCALAR, found {}", acc.ty.name()),
                ));
            }
            let values = read_accessor_u32(doc, i)?;
            if let Some((k, &v)) = values.iter().enumerate().find(|&(_, &v)| v as usize >= n) {
                return Err(doc.error(
                    loc,
                    format!("index {v} (element {k} of accessors[{i}]) is out of range ({n} vertices)"),
                ));
            }
            values
        }
        None => (0..n as u32).collect(),
    };

    let mut counts = LoadReport::default();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let push = |triangles: &mut Vec<[u32; 3]>, counts: &mut LoadReport, t: [u32; 3]| {
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            counts.dropped_triangles += 1;
        } else {
            triangles.push(t);
        }
    };
    match mode {
        4 => {
            if !indices.len().is_multiple_of(3) {
                return Err(doc.error(
                    loc,
                    format!("TRIANGLES primitive has {} indices, not a multiple of 3", indices.len()),
                ));
            }
            for t in indices.chunks_exact(3) {
                push(&mut triangles, &mut counts, [t[0], t[1], t[2]]);
            }
        }
        5 => {
            if !indices.is_empty() {
                counts.strips_read += 1;
            }
            for (i, w) in indices.windows(3).enumerate() {
                let t = if i % 2 == 0 { [w[0], w[1], w[2]] } else { [w[0], w[2], w[1]] };
                push(&mut triangles, &mut counts, t);
            }
        }
        _ => push_fan(&indices, |c| c, &mut counts, |t| triangles.push(t)),
    }
    Ok(Some(Primitive { positions, uvs, normals, triangles, counts }))
}

#[cfg(test)]
mod tests;
