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

use std::borrow::Cow;
use std::cell::OnceCell;
use std::path::Path;

use glam::{DMat3, DMat4, DQuat, DVec3, Vec2, Vec3};
use serde_json::{Map, Value};

use super::{Format, LoadReport, parse_error, push_fan};
use crate::error::{Error, Result};
use crate::mesh::Mesh;

const GLB_MAGIC: &[u8; 4] = b"glTF";
const GLB_HEADER: usize = 12;
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;

/// Required extensions that change the geometry and that this reader does not implement.
const UNSUPPORTED_EXTENSIONS: [&str; 4] = [
    "KHR_draco_mesh_compression",
    "EXT_meshopt_compression",
    "KHR_meshopt_compression",
    "EXT_mesh_gpu_instancing",
];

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

// ---------------------------------------------------------------------------------------------
// The document and accessor layer.

/// A parsed glTF document: the JSON, the GLB BIN chunk and the buffers (decoded or read on
/// first use). Every lookup checks what the file says against what it holds, and errors name
/// the JSON element (`"accessors[3]"`, ...).
pub(crate) struct Document<'a> {
    /// The file name used in error messages.
    pub(crate) name: &'a str,
    /// The top-level JSON object.
    pub(crate) root: Map<String, Value>,
    /// The container: [`Format::Glb`] or [`Format::Gltf`].
    pub(crate) format: Format,
    bin: Option<&'a [u8]>,
    base_dir: Option<&'a Path>,
    /// One cell per entry of `buffers`, filled (exactly `byteLength` bytes) on first use.
    buffers: Vec<OnceCell<Cow<'a, [u8]>>>,
}

/// A buffer view's bytes (exactly `byteLength` of them) and its `byteStride`, if given.
pub(crate) struct BufferView<'d> {
    pub(crate) data: &'d [u8],
    pub(crate) stride: Option<usize>,
}

/// An accessor's `componentType`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum ComponentType {
    /// 5120, signed byte.
    I8,
    /// 5121, unsigned byte.
    U8,
    /// 5122, signed short.
    I16,
    /// 5123, unsigned short.
    U16,
    /// 5125, unsigned int.
    U32,
    /// 5126, float.
    F32,
}

impl ComponentType {
    fn from_code(code: usize) -> Option<ComponentType> {
        Some(match code {
            5120 => ComponentType::I8,
            5121 => ComponentType::U8,
            5122 => ComponentType::I16,
            5123 => ComponentType::U16,
            5125 => ComponentType::U32,
            5126 => ComponentType::F32,
            _ => return None,
        })
    }

    /// The glTF code (5120 ...).
    pub(crate) fn code(self) -> u32 {
        match self {
            ComponentType::I8 => 5120,
            ComponentType::U8 => 5121,
            ComponentType::I16 => 5122,
            ComponentType::U16 => 5123,
            ComponentType::U32 => 5125,
            ComponentType::F32 => 5126,
        }
    }

    /// Bytes per component.
    pub(crate) fn size(self) -> usize {
        match self {
            ComponentType::I8 | ComponentType::U8 => 1,
            ComponentType::I16 | ComponentType::U16 => 2,
            ComponentType::U32 | ComponentType::F32 => 4,
        }
    }

    fn name(self) -> &'static str {
        match self {
            ComponentType::I8 => "byte",
            ComponentType::U8 => "unsigned byte",
            ComponentType::I16 => "short",
            ComponentType::U16 => "unsigned short",
            ComponentType::U32 => "unsigned int",
            ComponentType::F32 => "float",
        }
    }
}

/// An accessor's `type`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum AccessorType {
    Scalar,
    Vec2,
    Vec3,
    Vec4,
    Mat2,
    Mat3,
    Mat4,
}

impl AccessorType {
    fn from_name(name: &str) -> Option<AccessorType> {
        Some(match name {
            "SCALAR" => AccessorType::Scalar,
            "VEC2" => AccessorType::Vec2,
            "VEC3" => AccessorType::Vec3,
            "VEC4" => AccessorType::Vec4,
            "MAT2" => AccessorType::Mat2,
            "MAT3" => AccessorType::Mat3,
            "MAT4" => AccessorType::Mat4,
            _ => return None,
        })
    }

    pub(crate) fn name(self) -> &'static str {
        match self {
            AccessorType::Scalar => "SCALAR",
            AccessorType::Vec2 => "VEC2",
            AccessorType::Vec3 => "VEC3",
            AccessorType::Vec4 => "VEC4",
            AccessorType::Mat2 => "MAT2",
            AccessorType::Mat3 => "MAT3",
            AccessorType::Mat4 => "MAT4",
        }
    }

    /// Columns (1 for scalars and vectors) and rows of one element.
    fn shape(self) -> (usize, usize) {
        match self {
            AccessorType::Scalar => (1, 1),
            AccessorType::Vec2 => (1, 2),
            AccessorType::Vec3 => (1, 3),
            AccessorType::Vec4 => (1, 4),
            AccessorType::Mat2 => (2, 2),
            AccessorType::Mat3 => (3, 3),
            AccessorType::Mat4 => (4, 4),
        }
    }

    /// Components per element (16 for MAT4).
    pub(crate) fn components(self) -> usize {
        let (cols, rows) = self.shape();
        cols * rows
    }
}

/// A validated accessor description (the data is read by [`Accessor::read_f32`] and
/// [`Accessor::read_u32`], or [`read_accessor_f32`] and [`read_accessor_u32`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Accessor {
    /// Its index in `accessors`.
    pub(crate) index: usize,
    pub(crate) count: usize,
    pub(crate) ty: AccessorType,
    pub(crate) component: ComponentType,
    pub(crate) normalized: bool,
    buffer_view: usize,
    byte_offset: usize,
}

impl Accessor {
    /// Bytes between the starts of two matrix columns: matrix columns start on 4-byte
    /// boundaries (MAT2 of bytes, MAT3 of bytes and shorts are padded).
    fn column_stride(&self) -> usize {
        let (cols, rows) = self.ty.shape();
        let bytes = rows * self.component.size();
        if cols > 1 { bytes.next_multiple_of(4) } else { bytes }
    }

    /// Bytes of one element, with matrix column padding.
    pub(crate) fn element_size(&self) -> usize {
        self.ty.shape().0 * self.column_stride()
    }

    /// The bytes from the accessor's first element on, with the element stride; every element
    /// is checked to lie inside the buffer view.
    fn data<'d>(&self, doc: &'d Document) -> Result<(&'d [u8], usize)> {
        let loc = format!("accessors[{}]", self.index);
        let view = doc.buffer_view(self.buffer_view)?;
        let element = self.element_size();
        let stride = view.stride.unwrap_or(element);
        if stride < element {
            return Err(doc.error(
                loc,
                format!(
                    "bufferViews[{}] byteStride {stride} is smaller than the {element}-byte {} {} elements",
                    self.buffer_view,
                    self.ty.name(),
                    self.component.name()
                ),
            ));
        }
        if self.count == 0 {
            let empty: &[u8] = &[];
            return Ok((empty, stride));
        }
        // u128: no overflow for any usize inputs.
        let need = self.byte_offset as u128 + (self.count as u128 - 1) * stride as u128 + element as u128;
        if need > view.data.len() as u128 {
            return Err(doc.error(
                loc,
                format!(
                    "{} elements of {element} bytes (stride {stride}) from byteOffset {} need {need} bytes, but bufferViews[{}] has {}",
                    self.count,
                    self.byte_offset,
                    self.buffer_view,
                    view.data.len()
                ),
            ));
        }
        let data = view.data.get(self.byte_offset..).ok_or_else(|| doc.internal(&loc))?;
        Ok((data, stride))
    }

    /// Decodes every component, in element order (matrices column by column).
    fn decode<T>(&self, doc: &Document, convert: impl Fn(&[u8]) -> T) -> Result<Vec<T>> {
        let (data, stride) = self.data(doc)?;
        let (cols, rows) = self.ty.shape();
        let size = self.component.size();
        let column_stride = self.column_stride();
        // Bounded by the data: every element lies inside the view.
        let mut out = Vec::with_capacity(self.count * self.ty.components());
        for e in 0..self.count {
            let start = e * stride;
            let element = data
                .get(start..start + self.element_size())
                .ok_or_else(|| doc.internal(&format!("accessors[{}]", self.index)))?;
            for c in 0..cols {
                for r in 0..rows {
                    let at = c * column_stride + r * size;
                    out.push(convert(element.get(at..at + size).unwrap_or_default()));
                }
            }
        }
        Ok(out)
    }

    /// The components as f32: floats as stored, integers converted, normalized integers mapped
    /// to [0, 1] (unsigned) or [-1, 1] (signed) as the spec gives (c / 255, max(c / 127, -1), ...).
    pub(crate) fn read_f32(&self, doc: &Document) -> Result<Vec<f32>> {
        let (component, normalized) = (self.component, self.normalized);
        self.decode(doc, move |b| match component {
            ComponentType::I8 => {
                let c = f32::from(i8::from_le_bytes(le(b)));
                if normalized { (c / 127.0).max(-1.0) } else { c }
            }
            ComponentType::U8 => {
                let c = f32::from(u8::from_le_bytes(le(b)));
                if normalized { c / 255.0 } else { c }
            }
            ComponentType::I16 => {
                let c = f32::from(i16::from_le_bytes(le(b)));
                if normalized { (c / 32767.0).max(-1.0) } else { c }
            }
            ComponentType::U16 => {
                let c = f32::from(u16::from_le_bytes(le(b)));
                if normalized { c / 65535.0 } else { c }
            }
            ComponentType::U32 => u32::from_le_bytes(le(b)) as f32,
            ComponentType::F32 => f32::from_le_bytes(le(b)),
        })
    }

    /// The components as u32; the component type must be an unsigned integer type (5121, 5123,
    /// 5125) and not normalized.
    pub(crate) fn read_u32(&self, doc: &Document) -> Result<Vec<u32>> {
        let loc = format!("accessors[{}]", self.index);
        if !matches!(self.component, ComponentType::U8 | ComponentType::U16 | ComponentType::U32) {
            return Err(doc.error(
                loc,
                format!(
                    "expected an unsigned integer componentType (5121, 5123 or 5125), found {} ({})",
                    self.component.code(),
                    self.component.name()
                ),
            ));
        }
        if self.normalized {
            return Err(doc.error(loc, "expected integers, found normalized values"));
        }
        let component = self.component;
        self.decode(doc, move |b| match component {
            ComponentType::U8 => u32::from(u8::from_le_bytes(le(b))),
            ComponentType::U16 => u32::from(u16::from_le_bytes(le(b))),
            _ => u32::from_le_bytes(le(b)),
        })
    }
}

/// `b` as an array (zeros if it is too short, which the callers rule out).
fn le<const N: usize>(b: &[u8]) -> [u8; N] {
    b.get(..N).and_then(|s| <[u8; N]>::try_from(s).ok()).unwrap_or([0; N])
}

/// The flat f32 components of `accessors[index]` (count × components values; see
/// [`Accessor::read_f32`]).
pub(crate) fn read_accessor_f32(doc: &Document, index: usize) -> Result<Vec<f32>> {
    doc.accessor(index)?.read_f32(doc)
}

/// The flat u32 components of `accessors[index]` (see [`Accessor::read_u32`]).
pub(crate) fn read_accessor_u32(doc: &Document, index: usize) -> Result<Vec<u32>> {
    doc.accessor(index)?.read_u32(doc)
}

/// A node reached from the default scene, with its world (scene-space) matrix.
pub(crate) struct PlacedNode {
    pub(crate) node: usize,
    pub(crate) world: DMat4,
}

/// The nodes of the default scene (`scene`, else `scenes[0]`, else every node that is no
/// node's child), depth first in file order, each with its world matrix. A node reached twice
/// (a cycle, two parents, a root listed twice) is an error.
pub(crate) fn scene_nodes(doc: &Document) -> Result<Vec<PlacedNode>> {
    let nodes = doc.array("nodes")?;
    let scenes = doc.array("scenes")?;
    let scene = match doc.reference(&doc.root, "scene", "scenes", "scene")? {
        Some(s) => Some(s),
        None if !scenes.is_empty() => Some(0),
        None => None,
    };
    let roots = match scene {
        Some(s) => {
            let obj = doc.object("scenes", s)?;
            doc.references(obj, "nodes", "nodes", &format!("scenes[{s}]"))?
        }
        None => {
            let mut is_child = vec![false; nodes.len()];
            for i in 0..nodes.len() {
                let obj = doc.object("nodes", i)?;
                for c in doc.references(obj, "children", "nodes", &format!("nodes[{i}]"))? {
                    if let Some(flag) = is_child.get_mut(c) {
                        *flag = true;
                    }
                }
            }
            (0..nodes.len()).filter(|&i| !is_child.get(i).copied().unwrap_or(true)).collect()
        }
    };
    let mut visited = vec![false; nodes.len()];
    let mut stack: Vec<(usize, DMat4)> = roots.iter().rev().map(|&r| (r, DMat4::IDENTITY)).collect();
    let mut out = Vec::new();
    while let Some((i, parent)) = stack.pop() {
        let loc = format!("nodes[{i}]");
        let seen = visited.get_mut(i).ok_or_else(|| doc.internal(&loc))?;
        if *seen {
            return Err(doc.error(
                loc,
                "node reached twice in the scene hierarchy (a cycle, a node with two parents or a root listed twice)",
            ));
        }
        *seen = true;
        let world = parent * node_matrix(doc, i)?;
        let obj = doc.object("nodes", i)?;
        for c in doc.references(obj, "children", "nodes", &loc)?.into_iter().rev() {
            stack.push((c, world));
        }
        out.push(PlacedNode { node: i, world });
    }
    Ok(out)
}

/// The local matrix of `nodes[index]`: `matrix` (column-major), else translation × rotation ×
/// scale (the quaternion x, y, z, w renormalised).
pub(crate) fn node_matrix(doc: &Document, index: usize) -> Result<DMat4> {
    let loc = format!("nodes[{index}]");
    let obj = doc.object("nodes", index)?;
    if let Some(m) = doc.numbers::<16>(obj, "matrix", &loc)? {
        return Ok(DMat4::from_cols_array(&m));
    }
    let t = doc.numbers::<3>(obj, "translation", &loc)?.unwrap_or([0.0; 3]);
    let r = doc.numbers::<4>(obj, "rotation", &loc)?.unwrap_or([0.0, 0.0, 0.0, 1.0]);
    let s = doc.numbers::<3>(obj, "scale", &loc)?.unwrap_or([1.0; 3]);
    let q = DQuat::from_xyzw(r[0], r[1], r[2], r[3]);
    let len = q.length();
    if !(len.is_finite() && len > 0.0) {
        return Err(doc.error(loc, format!("rotation {r:?} is not a usable quaternion (length {len})")));
    }
    Ok(DMat4::from_scale_rotation_translation(DVec3::from_array(s), q / len, DVec3::from_array(t)))
}

impl<'a> Document<'a> {
    /// Splits the container (GLB or JSON), parses the JSON and checks the asset version and
    /// the required extensions. Buffers are loaded later, on first use.
    pub(crate) fn parse(bytes: &'a [u8], name: &'a str, base_dir: Option<&'a Path>) -> Result<Document<'a>> {
        let (json, bin, format) = if bytes.starts_with(GLB_MAGIC) {
            let (json, bin) = split_glb(bytes, name)?;
            (json, bin, Format::Glb)
        } else {
            let text = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
            if text.iter().find(|b| !b.is_ascii_whitespace()) != Some(&b'{') {
                return Err(parse_error(
                    name,
                    "byte 0",
                    "not a glTF file: no GLB magic 'glTF' and not a JSON object",
                ));
            }
            (text, None, Format::Gltf)
        };
        let json = json.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(json);
        // GLB JSON chunks are padded with spaces; some writers pad with zeros.
        let end = json.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
        let value: Value = serde_json::from_slice(json.get(..end).unwrap_or_default())
            .map_err(|e| parse_error(name, "JSON", format!("invalid JSON: {e}")))?;
        let Value::Object(root) = value else {
            return Err(parse_error(
                name,
                "JSON",
                format!("the top level is {}, expected an object", describe(&value)),
            ));
        };
        let buffer_count = match root.get("buffers") {
            Some(Value::Array(a)) => a.len(),
            _ => 0,
        };
        let doc = Document {
            name,
            root,
            format,
            bin,
            base_dir,
            buffers: (0..buffer_count).map(|_| OnceCell::new()).collect(),
        };
        doc.check_asset()?;
        Ok(doc)
    }

    fn check_asset(&self) -> Result<()> {
        let asset = match self.root.get("asset") {
            Some(Value::Object(a)) => a,
            Some(v) => {
                return Err(self.error("asset", format!("asset must be an object, found {}", describe(v))));
            }
            None => return Err(self.error("asset", "missing required property asset")),
        };
        let version = match asset.get("version") {
            Some(Value::String(s)) => s,
            Some(v) => {
                return Err(
                    self.error("asset", format!("asset.version must be a string, found {}", describe(v)))
                );
            }
            None => return Err(self.error("asset", "missing required property asset.version")),
        };
        if version.split('.').next() != Some("2") {
            return Err(Error::Unsupported(format!(
                "{}: glTF version {version} is not supported (only 2.x)",
                self.name
            )));
        }
        let required = match self.root.get("extensionsRequired") {
            Some(Value::Array(a)) => a.as_slice(),
            Some(v) => {
                return Err(self.error(
                    "extensionsRequired",
                    format!("extensionsRequired must be an array, found {}", describe(v)),
                ));
            }
            None => &[],
        };
        for ext in required {
            if let Some(e) = ext.as_str().filter(|e| UNSUPPORTED_EXTENSIONS.contains(e)) {
                return Err(Error::Unsupported(format!(
                    "{}: the file requires the glTF extension {e}, which is not supported",
                    self.name
                )));
            }
        }
        Ok(())
    }

    /// A parse error in this file.
    pub(crate) fn error(&self, location: impl Into<String>, message: impl Into<String>) -> Error {
        parse_error(self.name, location, message)
    }

    /// An error for a state the checks before it rule out.
    fn internal(&self, location: &str) -> Error {
        self.error(location, "internal error: index out of range after validation")
    }

    /// The top-level array `key` (empty if absent).
    pub(crate) fn array(&self, key: &str) -> Result<&[Value]> {
        match self.root.get(key) {
            Some(Value::Array(a)) => Ok(a),
            Some(v) => Err(self.error(key, format!("{key} must be an array, found {}", describe(v)))),
            None => Ok(&[]),
        }
    }

    /// `key[index]` of the top level, which must be an object.
    pub(crate) fn object(&self, key: &str, index: usize) -> Result<&Map<String, Value>> {
        let items = self.array(key)?;
        match items.get(index) {
            Some(Value::Object(o)) => Ok(o),
            Some(v) => Err(self
                .error(format!("{key}[{index}]"), format!("must be a JSON object, found {}", describe(v)))),
            None => Err(self.error(
                format!("{key}[{index}]"),
                format!("there is no {key}[{index}] (the file has {} {key})", items.len()),
            )),
        }
    }

    /// The optional non-negative integer property `key` of `obj` (at `loc`).
    pub(crate) fn opt_index(&self, obj: &Map<String, Value>, key: &str, loc: &str) -> Result<Option<usize>> {
        match obj.get(key) {
            None => Ok(None),
            Some(v) => {
                match v.as_u64().and_then(|i| usize::try_from(i).ok()) {
                    Some(i) => Ok(Some(i)),
                    None => Err(self
                        .error(loc, format!("{key} must be a non-negative integer, found {}", describe(v)))),
                }
            }
        }
    }

    /// The required non-negative integer property `key` of `obj` (at `loc`).
    pub(crate) fn req_index(&self, obj: &Map<String, Value>, key: &str, loc: &str) -> Result<usize> {
        self.opt_index(obj, key, loc)?
            .ok_or_else(|| self.error(loc, format!("missing required property {key}")))
    }

    fn check_reference(&self, what: &str, target: &str, i: usize, loc: &str) -> Result<usize> {
        let n = self.array(target)?.len();
        if i < n {
            Ok(i)
        } else {
            Err(self.error(loc, format!("{what} refers to {target}[{i}], but the file has {n} {target}")))
        }
    }

    /// The optional property `key` of `obj` (at `loc`), an index into the top-level array
    /// `target`, checked.
    pub(crate) fn reference(
        &self,
        obj: &Map<String, Value>,
        key: &str,
        target: &str,
        loc: &str,
    ) -> Result<Option<usize>> {
        match self.opt_index(obj, key, loc)? {
            Some(i) => self.check_reference(key, target, i, loc).map(Some),
            None => Ok(None),
        }
    }

    /// The optional property `key` of `obj` (at `loc`), an array of indices into `target`,
    /// checked (empty if absent).
    pub(crate) fn references(
        &self,
        obj: &Map<String, Value>,
        key: &str,
        target: &str,
        loc: &str,
    ) -> Result<Vec<usize>> {
        let items = match obj.get(key) {
            Some(Value::Array(a)) => a,
            Some(v) => return Err(self.error(loc, format!("{key} must be an array, found {}", describe(v)))),
            None => return Ok(Vec::new()),
        };
        let mut out = Vec::with_capacity(items.len());
        for (k, v) in items.iter().enumerate() {
            let what = format!("{key}[{k}]");
            let Some(i) = v.as_u64().and_then(|i| usize::try_from(i).ok()) else {
                return Err(
                    self.error(loc, format!("{what} must be a non-negative integer, found {}", describe(v)))
                );
            };
            out.push(self.check_reference(&what, target, i, loc)?);
        }
        Ok(out)
    }

    /// The optional property `key` of `obj` (at `loc`): exactly `N` finite numbers.
    pub(crate) fn numbers<const N: usize>(
        &self,
        obj: &Map<String, Value>,
        key: &str,
        loc: &str,
    ) -> Result<Option<[f64; N]>> {
        let Some(v) = obj.get(key) else { return Ok(None) };
        let bad = || self.error(loc, format!("{key} must be an array of {N} finite numbers"));
        let Value::Array(items) = v else { return Err(bad()) };
        if items.len() != N {
            return Err(bad());
        }
        let mut out = [0.0; N];
        for (slot, item) in out.iter_mut().zip(items) {
            *slot = item.as_f64().filter(|x| x.is_finite()).ok_or_else(bad)?;
        }
        Ok(Some(out))
    }

    /// The bytes of `buffers[index]`: exactly `byteLength` of them, loaded on first use.
    pub(crate) fn buffer(&self, index: usize) -> Result<&[u8]> {
        let loc = format!("buffers[{index}]");
        let cell = self.buffers.get(index).ok_or_else(|| {
            self.error(&loc, format!("there is no {loc} (the file has {} buffers)", self.buffers.len()))
        })?;
        if let Some(data) = cell.get() {
            return Ok(&data[..]);
        }
        let data = self.load_buffer(index, &loc)?;
        Ok(&cell.get_or_init(move || data)[..])
    }

    fn load_buffer(&self, index: usize, loc: &str) -> Result<Cow<'a, [u8]>> {
        let obj = self.object("buffers", index)?;
        let length = self.req_index(obj, "byteLength", loc)?;
        let uri = match obj.get("uri") {
            Some(Value::String(s)) => Some(s.as_str()),
            Some(v) => return Err(self.error(loc, format!("uri must be a string, found {}", describe(v)))),
            None => None,
        };
        let data: Cow<'a, [u8]> = match uri {
            None => match self.bin {
                Some(bin) if index == 0 => Cow::Borrowed(bin),
                _ if self.format == Format::Glb && index == 0 => {
                    return Err(self.error(loc, "buffer has no uri and the GLB file has no BIN chunk"));
                }
                _ => {
                    return Err(self.error(
                        loc,
                        "buffer has no uri (only buffer 0 of a GLB file may use the BIN chunk)",
                    ));
                }
            },
            Some(uri) if uri.get(..5).is_some_and(|s| s.eq_ignore_ascii_case("data:")) => {
                let rest = uri.get(5..).unwrap_or_default();
                let Some((header, payload)) = rest.split_once(',') else {
                    return Err(self.error(loc, "data URI has no ',' before its data"));
                };
                if !header.to_ascii_lowercase().ends_with(";base64") {
                    return Err(Error::Unsupported(format!(
                        "{}: {loc}: data URI 'data:{header},...' is not base64-encoded; only base64 data URIs are supported",
                        self.name
                    )));
                }
                Cow::Owned(base64_decode(payload.as_bytes()).map_err(|m| self.error(loc, m))?)
            }
            Some(uri) => Cow::Owned(self.read_external(uri, loc, length)?),
        };
        if data.len() < length {
            return Err(self.error(
                loc,
                format!("byteLength is {length}, but the buffer data has only {} bytes", data.len()),
            ));
        }
        Ok(match data {
            Cow::Borrowed(b) => Cow::Borrowed(b.get(..length).unwrap_or_default()),
            Cow::Owned(mut v) => {
                v.truncate(length);
                Cow::Owned(v)
            }
        })
    }

    /// Reads at most `length` bytes of the regular file `uri` names (relative to `base_dir`).
    fn read_external(&self, uri: &str, loc: &str, length: usize) -> Result<Vec<u8>> {
        let scheme = uri.split_once(':').map(|(s, _)| s).filter(|s| {
            s.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
                && s.chars().all(|c| c.is_ascii_alphanumeric() || "+-.".contains(c))
        });
        if scheme.is_some() || uri.starts_with('/') || uri.starts_with('\\') {
            return Err(Error::Unsupported(format!(
                "{}: {loc}: absolute buffer URI '{uri}' is not supported (only relative file names and data URIs)",
                self.name
            )));
        }
        let Some(base) = self.base_dir else {
            return Err(Error::Unsupported(format!(
                "{}: {loc}: the buffer is the external file '{uri}', but no base directory was given to read it from",
                self.name
            )));
        };
        let relative = percent_decode(uri).map_err(|m| self.error(loc, m))?;
        let path = base.join(relative);
        let io = |e: std::io::Error| Error::Io {
            path: path.display().to_string(),
            message: format!("cannot read {loc} of {}: {e}", self.name),
        };
        let file = std::fs::File::open(&path).map_err(io)?;
        if !file.metadata().map_err(io)?.is_file() {
            return Err(io(std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a regular file")));
        }
        // Never more than the buffer needs (nor than the file holds).
        let mut data = Vec::new();
        std::io::Read::read_to_end(&mut std::io::Read::take(file, length as u64), &mut data).map_err(io)?;
        Ok(data)
    }

    /// `bufferViews[index]`, checked against its buffer.
    pub(crate) fn buffer_view(&self, index: usize) -> Result<BufferView<'_>> {
        let loc = format!("bufferViews[{index}]");
        let obj = self.object("bufferViews", index)?;
        let buffer = self
            .reference(obj, "buffer", "buffers", &loc)?
            .ok_or_else(|| self.error(&loc, "missing required property buffer"))?;
        let offset = self.opt_index(obj, "byteOffset", &loc)?.unwrap_or(0);
        let length = self.req_index(obj, "byteLength", &loc)?;
        let stride = self.opt_index(obj, "byteStride", &loc)?;
        let data = self.buffer(buffer)?;
        let Some(bytes) = offset.checked_add(length).and_then(|end| data.get(offset..end)) else {
            return Err(self.error(
                loc,
                format!(
                    "byteOffset {offset} + byteLength {length} is beyond the {} bytes of buffers[{buffer}]",
                    data.len()
                ),
            ));
        };
        Ok(BufferView { data: bytes, stride })
    }

    /// `accessors[index]`, its properties checked (the data is checked when read).
    pub(crate) fn accessor(&self, index: usize) -> Result<Accessor> {
        let loc = format!("accessors[{index}]");
        let obj = self.object("accessors", index)?;
        if obj.contains_key("sparse") {
            return Err(Error::Unsupported(format!(
                "{}: {loc}: sparse accessors are not supported",
                self.name
            )));
        }
        let code = self.req_index(obj, "componentType", &loc)?;
        let component = ComponentType::from_code(code).ok_or_else(|| {
            self.error(
                &loc,
                format!("unknown componentType {code} (expected 5120, 5121, 5122, 5123, 5125 or 5126)"),
            )
        })?;
        let ty = match obj.get("type") {
            Some(Value::String(s)) => AccessorType::from_name(s).ok_or_else(|| {
                self.error(
                    &loc,
                    format!("unknown type '{s}' (expected SCALAR, VEC2, VEC3, VEC4, MAT2, MAT3 or MAT4)"),
                )
            })?,
            Some(v) => return Err(self.error(loc, format!("type must be a string, found {}", describe(v)))),
            None => return Err(self.error(loc, "missing required property type")),
        };
        let count = self.req_index(obj, "count", &loc)?;
        let normalized = match obj.get("normalized") {
            None => false,
            Some(Value::Bool(b)) => *b,
            Some(v) => {
                return Err(
                    self.error(loc, format!("normalized must be true or false, found {}", describe(v)))
                );
            }
        };
        if normalized && matches!(component, ComponentType::U32 | ComponentType::F32) {
            return Err(self.error(
                loc,
                format!(
                    "normalized is not allowed for componentType {} ({})",
                    component.code(),
                    component.name()
                ),
            ));
        }
        let byte_offset = self.opt_index(obj, "byteOffset", &loc)?.unwrap_or(0);
        let Some(buffer_view) = self.reference(obj, "bufferView", "bufferViews", &loc)? else {
            return Err(Error::Unsupported(format!(
                "{}: {loc}: accessors without a bufferView (all zeros) are not supported",
                self.name
            )));
        };
        Ok(Accessor { index, count, ty, component, normalized, buffer_view, byte_offset })
    }
}

/// Splits a GLB file into its JSON chunk and BIN chunk (if any), checking the header and every
/// chunk's length and alignment.
fn split_glb<'a>(bytes: &'a [u8], name: &str) -> Result<(&'a [u8], Option<&'a [u8]>)> {
    let err = |at: usize, message: String| parse_error(name, format!("byte {at}"), message);
    let word = |at: usize| -> Option<u32> {
        let b = bytes.get(at..at.checked_add(4)?)?;
        Some(u32::from_le_bytes(<[u8; 4]>::try_from(b).ok()?))
    };
    let (Some(version), Some(length)) = (word(4), word(8)) else {
        return Err(err(
            0,
            format!("truncated GLB header: {GLB_HEADER} bytes needed, the file has {}", bytes.len()),
        ));
    };
    if version != 2 {
        return Err(Error::Unsupported(format!(
            "{name}: GLB container version {version} is not supported (only version 2, glTF 2.0)"
        )));
    }
    let length = length as usize;
    if length > bytes.len() {
        return Err(err(
            8,
            format!("the GLB header declares {length} bytes, but the file has {} (truncated?)", bytes.len()),
        ));
    }
    if length < GLB_HEADER || !length.is_multiple_of(4) {
        return Err(err(8, format!("invalid GLB length {length} (at least 12 and a multiple of 4)")));
    }
    let mut json = None;
    let mut bin = None;
    let mut pos = GLB_HEADER;
    let mut chunk = 0usize;
    while pos < length {
        let header = word(pos).zip(word(pos + 4)).filter(|_| pos + 8 <= length);
        let Some((chunk_length, chunk_type)) = header else {
            return Err(err(
                pos,
                format!(
                    "truncated chunk header: 8 bytes needed at byte {pos}, the GLB has {length} (truncated?)"
                ),
            ));
        };
        let kind = match chunk_type {
            CHUNK_JSON => "JSON".to_string(),
            CHUNK_BIN => "BIN".to_string(),
            other => format!("type 0x{other:08X}"),
        };
        let start = pos + 8;
        let chunk_length = chunk_length as usize;
        let Some(body) = start
            .checked_add(chunk_length)
            .filter(|&end| end <= length)
            .and_then(|end| bytes.get(start..end))
        else {
            return Err(err(
                pos,
                format!(
                    "chunk {chunk} ({kind}) declares {chunk_length} bytes from byte {start}, but the GLB ends at byte {length} (truncated?)"
                ),
            ));
        };
        if !chunk_length.is_multiple_of(4) {
            return Err(err(
                pos,
                format!(
                    "chunk {chunk} ({kind}) length {chunk_length} is not a multiple of 4 (GLB chunks are 4-byte aligned)"
                ),
            ));
        }
        match (chunk, chunk_type) {
            (0, CHUNK_JSON) => json = Some(body),
            (0, _) => return Err(err(pos, format!("the first chunk must be JSON, found {kind}"))),
            (_, CHUNK_JSON) => return Err(err(pos, format!("chunk {chunk} is a second JSON chunk"))),
            (_, CHUNK_BIN) if bin.is_none() => bin = Some(body),
            (_, CHUNK_BIN) => return Err(err(pos, format!("chunk {chunk} is a second BIN chunk"))),
            _ => {} // unknown chunk types are skipped, as the spec asks
        }
        pos = start + chunk_length;
        chunk += 1;
    }
    let json = json.ok_or_else(|| err(GLB_HEADER, "the GLB file has no JSON chunk".to_string()))?;
    Ok((json, bin))
}

/// Decodes standard (or URL-safe) base64, padding optional.
fn base64_decode(text: &[u8]) -> std::result::Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(text.len() / 4 * 3 + 2);
    let (mut acc, mut bits, mut padding) = (0u32, 0u32, 0usize);
    for (i, &c) in text.iter().enumerate() {
        let v = match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' | b'-' => 62,
            b'/' | b'_' => 63,
            b'=' => {
                padding += 1;
                if padding > 2 {
                    return Err(format!("invalid base64 data: too much '=' padding at position {i}"));
                }
                continue;
            }
            _ => {
                let shown =
                    if c.is_ascii_graphic() { format!("'{}'", c as char) } else { format!("byte 0x{c:02x}") };
                return Err(format!("invalid base64 data: {shown} at position {i}"));
            }
        };
        if padding > 0 {
            return Err(format!("invalid base64 data: data after '=' padding at position {i}"));
        }
        acc = (acc << 6) | u32::from(v);
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    if bits >= 6 {
        return Err(format!(
            "invalid base64 data: {} characters leave a lone 6-bit group",
            text.len() - padding
        ));
    }
    Ok(out)
}

/// Decodes `%XX` escapes in a relative URI.
fn percent_decode(uri: &str) -> std::result::Result<String, String> {
    let bytes = uri.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while let Some(&c) = bytes.get(i) {
        if c == b'%' {
            let hex = bytes
                .get(i + 1..i + 3)
                .filter(|h| h.iter().all(u8::is_ascii_hexdigit))
                .and_then(|h| std::str::from_utf8(h).ok())
                .and_then(|h| u8::from_str_radix(h, 16).ok());
            let Some(v) = hex else {
                return Err(format!("invalid percent-escape at position {i} of uri '{uri}'"));
            };
            out.push(v);
            i += 3;
        } else {
            out.push(c);
            i += 1;
        }
    }
    String::from_utf8(out).map_err(|_| format!("uri '{uri}' does not decode to UTF-8"))
}

/// A short description of a JSON value for messages.
fn describe(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(b) => b.to_string(),
        Value::Number(n) => n.to_string(),
        Value::String(_) => "a string".into(),
        Value::Array(_) => "an array".into(),
        Value::Object(_) => "an object".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::Rng;
    use super::super::{load, save, save_as, test_data_dir};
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
        assert_eq!(
            msg,
            "expected an unsigned integer componentType (5121, 5123 or 5125), found 5122 (short)"
        );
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
        let required =
            triangle_json(nodes, r#","extensionsRequired":["KHR_draco_mesh_compression"]"#, buffer);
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
        assert_eq!(
            (loc.as_str(), msg.as_str()),
            ("nodes[0]", "rotation must be an array of 4 finite numbers")
        );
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
        let json = triangle_json(
            nodes,
            "",
            r#"{"byteLength":42,"uri":"data:application/octet-stream;base64,AAA*"}"#,
        );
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
}
