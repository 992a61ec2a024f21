//! The document and accessor layer under the glTF readers: the parsed JSON, the GLB chunks and
//! buffers, typed accessor reads with their checks, and the scene's node placement. The mesh
//! reader (`super`) and the skin and animation reader (`skin::io::gltf`) stand on it.

use std::borrow::Cow;
use std::cell::OnceCell;
use std::path::Path;

use glam::{DMat4, DQuat, DVec3};
use serde_json::{Map, Value};

use super::super::{Format, parse_error};
use crate::error::{Error, Result};

const GLB_MAGIC: &[u8; 4] = b"glTF";
const GLB_HEADER: usize = 12;
pub(super) const CHUNK_JSON: u32 = 0x4E4F_534A;
pub(super) const CHUNK_BIN: u32 = 0x004E_4942;

/// Required extensions that change the geometry and that this reader does not implement.
const UNSUPPORTED_EXTENSIONS: [&str; 4] = [
    "KHR_draco_mesh_compression",
    "EXT_meshopt_compression",
    "KHR_meshopt_compression",
    "EXT_mesh_gpu_instancing",
];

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
        let internal = || doc.internal(&format!("accessors[{}]", self.index));
        if cols == 1 || column_stride == rows * size {
            // Contiguous components (no matrix column padding): whole elements at a time, and
            // the whole accessor at once when tightly packed.
            let element_size = self.ty.components() * size;
            if stride == element_size {
                let bytes = data.get(..self.count * element_size).ok_or_else(internal)?;
                out.extend(bytes.chunks_exact(size).map(&convert));
            } else {
                for e in 0..self.count {
                    let start = e * stride;
                    let element = data.get(start..start + element_size).ok_or_else(internal)?;
                    out.extend(element.chunks_exact(size).map(&convert));
                }
            }
            return Ok(out);
        }
        for e in 0..self.count {
            let start = e * stride;
            let element = data.get(start..start + self.element_size()).ok_or_else(internal)?;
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
        // One loop per component type (the match outside the loop, so each one is tight).
        let norm = self.normalized;
        match self.component {
            ComponentType::I8 => self.decode(doc, |b| {
                let c = f32::from(i8::from_le_bytes(le(b)));
                if norm { (c / 127.0).max(-1.0) } else { c }
            }),
            ComponentType::U8 => self.decode(doc, |b| {
                let c = f32::from(u8::from_le_bytes(le(b)));
                if norm { c / 255.0 } else { c }
            }),
            ComponentType::I16 => self.decode(doc, |b| {
                let c = f32::from(i16::from_le_bytes(le(b)));
                if norm { (c / 32767.0).max(-1.0) } else { c }
            }),
            ComponentType::U16 => self.decode(doc, |b| {
                let c = f32::from(u16::from_le_bytes(le(b)));
                if norm { c / 65535.0 } else { c }
            }),
            ComponentType::U32 => self.decode(doc, |b| u32::from_le_bytes(le(b)) as f32),
            ComponentType::F32 => self.decode(doc, |b| f32::from_le_bytes(le(b))),
        }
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
        match self.component {
            ComponentType::U8 => self.decode(doc, |b| u32::from(u8::from_le_bytes(le(b)))),
            ComponentType::U16 => self.decode(doc, |b| u32::from(u16::from_le_bytes(le(b)))),
            _ => self.decode(doc, |b| u32::from_le_bytes(le(b))),
        }
    }
}

/// `b` as an array (zeros if it is too short, which the callers rule out).
pub(super) fn le<const N: usize>(b: &[u8]) -> [u8; N] {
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
    pub(super) fn internal(&self, location: &str) -> Error {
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
pub(super) fn split_glb<'a>(bytes: &'a [u8], name: &str) -> Result<(&'a [u8], Option<&'a [u8]>)> {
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
pub(super) fn base64_decode(text: &[u8]) -> std::result::Result<Vec<u8>, String> {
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
pub(super) fn percent_decode(uri: &str) -> std::result::Result<String, String> {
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
pub(super) fn describe(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(b) => b.to_string(),
        Value::Number(n) => n.to_string(),
        Value::String(_) => "a string".into(),
        Value::Array(_) => "an array".into(),
        Value::Object(_) => "an object".into(),
    }
}
