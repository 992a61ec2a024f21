//! PLY: ASCII, binary little-endian and binary big-endian.
//!
//! Any elements in any order with any properties are accepted; the reader uses
//! - element `vertex`: scalar `x`, `y`, `z` (required), `nx`, `ny`, `nz` (normals, all three or
//!   none), and `u`/`v`, `s`/`t`, `texture_u`/`texture_v` or `texture_s`/`texture_t` (uvs);
//! - element `face`: list `vertex_indices` (or `vertex_index`), fan-triangulated;
//! - element `tristrips`: list `vertex_indices` (or `vertex_index`), `-1` (or the maximum of an
//!   unsigned index type) restarting the strip; strip triangles alternate winding, starting
//!   afresh after each restart;
//!
//! and skips everything else (scalar and list properties, whole elements). Element counts are
//! checked against the data size before anything is allocated.

use std::io::Write;

use glam::{Vec2, Vec3};

use super::{Format, LoadReport, flush_if_full, parse_error, push_fan};
use crate::error::Result;
use crate::mesh::Mesh;

type Res<T> = std::result::Result<T, String>;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn from_name(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn is_int(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }

    fn name(self) -> &'static str {
        match self {
            Scalar::I8 => "char",
            Scalar::U8 => "uchar",
            Scalar::I16 => "short",
            Scalar::U16 => "ushort",
            Scalar::I32 => "int",
            Scalar::U32 => "uint",
            Scalar::F32 => "float",
            Scalar::F64 => "double",
        }
    }

    /// Value range of an integer type.
    fn range(self) -> (i64, i64) {
        match self {
            Scalar::I8 => (i8::MIN.into(), i8::MAX.into()),
            Scalar::U8 => (0, u8::MAX.into()),
            Scalar::I16 => (i16::MIN.into(), i16::MAX.into()),
            Scalar::U16 => (0, u16::MAX.into()),
            Scalar::I32 => (i32::MIN.into(), i32::MAX.into()),
            Scalar::U32 => (0, u32::MAX.into()),
            Scalar::F32 | Scalar::F64 => (i64::MIN, i64::MAX),
        }
    }
}

#[derive(Clone, Copy, Debug)]
enum PropType {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Debug)]
struct Property {
    name: String,
    ty: PropType,
}

#[derive(Debug)]
struct ElementDef {
    name: String,
    count: usize,
    props: Vec<Property>,
    /// Header line of the `element` statement (1-based).
    line: usize,
}

struct Header {
    format: Format,
    elements: Vec<ElementDef>,
    /// Byte offset of the data.
    data_start: usize,
    /// Number of header lines (the data starts on line `lines + 1`).
    lines: usize,
}

type HeaderErr = (String, String);

fn parse_header(bytes: &[u8]) -> std::result::Result<Header, HeaderErr> {
    if !bytes.starts_with(b"ply") {
        return Err(("header line 1".into(), "not a PLY file: it must start with a 'ply' line".into()));
    }
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let mut format = None;
    let mut elements: Vec<ElementDef> = Vec::new();
    loop {
        let rest = bytes.get(pos..).unwrap_or_default();
        let Some(nl) = rest.iter().position(|&b| b == b'\n') else {
            return Err(("header".into(), "no end_header line (truncated or not a PLY file)".into()));
        };
        let raw = rest.get(..nl).unwrap_or_default();
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        pos += nl + 1;
        line_no += 1;
        let here = |message: String| (format!("header line {line_no}"), message);
        let text = std::str::from_utf8(raw).map_err(|_| here("header line is not ASCII text".into()))?;
        let mut tok = text.split_ascii_whitespace();
        let keyword = tok.next();
        if line_no == 1 {
            if keyword != Some("ply") || tok.next().is_some() {
                return Err(here("not a PLY file: it must start with a 'ply' line".into()));
            }
            continue;
        }
        match keyword {
            None | Some("comment") | Some("obj_info") => {}
            Some("format") => {
                if format.is_some() {
                    return Err(here("second format line".into()));
                }
                format = Some(match tok.next() {
                    Some("ascii") => Format::PlyAscii,
                    Some("binary_little_endian") => Format::PlyBinaryLittleEndian,
                    Some("binary_big_endian") => Format::PlyBinaryBigEndian,
                    Some(other) => {
                        return Err(here(format!(
                            "unknown format '{other}' (expected ascii, binary_little_endian or binary_big_endian)"
                        )));
                    }
                    None => return Err(here("format line names no format".into())),
                });
            }
            Some("element") => {
                let (Some(name), Some(count)) = (tok.next(), tok.next()) else {
                    return Err(here("element line needs a name and a count".into()));
                };
                let count = count
                    .parse::<u64>()
                    .ok()
                    .and_then(|c| usize::try_from(c).ok())
                    .ok_or_else(|| here(format!("invalid count '{count}' for element {name}")))?;
                if elements.iter().any(|e| e.name == name) {
                    return Err(here(format!("element {name} declared twice")));
                }
                elements.push(ElementDef { name: name.to_string(), count, props: Vec::new(), line: line_no });
            }
            Some("property") => {
                let scalar = |t: Option<&str>| match t {
                    None => Err(here("incomplete property line".into())),
                    Some(t) => {
                        Scalar::from_name(t).ok_or_else(|| here(format!("unknown property type '{t}'")))
                    }
                };
                let first = tok.next();
                let ty = if first == Some("list") {
                    let count = scalar(tok.next())?;
                    let item = scalar(tok.next())?;
                    if !count.is_int() {
                        return Err(here(format!(
                            "list length type must be an integer type, not {}",
                            count.name()
                        )));
                    }
                    PropType::List { count, item }
                } else {
                    PropType::Scalar(scalar(first)?)
                };
                let name = tok.next().ok_or_else(|| here("property line has no name".into()))?;
                let Some(element) = elements.last_mut() else {
                    return Err(here("property before any element".into()));
                };
                element.props.push(Property { name: name.to_string(), ty });
            }
            Some("end_header") => break,
            Some(other) => return Err(here(format!("unknown header keyword '{other}'"))),
        }
    }
    let format = format.ok_or_else(|| ("header".to_string(), "no format line".to_string()))?;
    Ok(Header { format, elements, data_start: pos, lines: line_no })
}

/// Fewest data bytes one instance of `el` can take.
fn min_instance_bytes(el: &ElementDef, ascii: bool) -> usize {
    if ascii {
        // Every property is at least one token of one character plus a separator.
        2 * el.props.len()
    } else {
        el.props
            .iter()
            .map(|p| match p.ty {
                PropType::Scalar(s) => s.size(),
                PropType::List { count, .. } => count.size(),
            })
            .sum()
    }
}

/// Rejects element counts that the data cannot possibly hold (before allocating for them).
fn check_sizes(header: &Header, data_len: usize) -> std::result::Result<(), HeaderErr> {
    let ascii = header.format == Format::PlyAscii;
    // A final ASCII token needs no trailing separator.
    let available = if ascii { data_len.saturating_add(1) } else { data_len };
    let mut need = 0usize;
    for el in &header.elements {
        let per = min_instance_bytes(el, ascii);
        let total = el.count.checked_mul(per).and_then(|b| b.checked_add(need));
        match total {
            Some(t) if t <= available => need = t,
            _ => {
                return Err((
                    format!("header line {}", el.line),
                    format!(
                        "element {} declares {} entries of at least {per} bytes each, but only {data_len} bytes of data follow the header",
                        el.name, el.count
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// A stream of typed values: ASCII tokens or binary data.
trait Source {
    /// An integer-typed value.
    fn int(&mut self, ty: Scalar) -> Res<i64>;
    /// Any value, converted to f32.
    fn real(&mut self, ty: Scalar) -> Res<f32>;
    /// Skips `n` values of type `ty` (validating them in ASCII).
    fn skip(&mut self, ty: Scalar, n: u64) -> Res<()>;
    /// Where the reader is, for error messages.
    fn location(&self, element: &str, index: usize) -> String;
    /// Reads up to `count` instances of `el` at once where that is quick and gives exactly what
    /// [`read_instance`] would: the common binary little-endian layouts, stopping before the
    /// first instance that needs the general path (a polygon, an index out of range, a value
    /// that is not finite, truncation). Returns how many were read.
    fn read_run(
        &mut self,
        _el: &ElementDef,
        _kind: &ElementKind,
        _count: usize,
        _vertex_count: usize,
        _out: &mut Output,
    ) -> usize {
        0
    }
}

struct Binary<'a> {
    data: &'a [u8],
    pos: usize,
    /// File offset of `data[0]`.
    offset: usize,
    big_endian: bool,
}

impl Binary<'_> {
    fn truncated(&self, need: u64) -> String {
        format!(
            "unexpected end of data: {need} bytes needed at byte {}, file has {} (truncated?)",
            self.offset.saturating_add(self.pos),
            self.offset.saturating_add(self.data.len())
        )
    }

    fn bytes<const N: usize>(&mut self) -> Res<[u8; N]> {
        let array = self
            .pos
            .checked_add(N)
            .and_then(|end| self.data.get(self.pos..end))
            .and_then(|s| <[u8; N]>::try_from(s).ok());
        match array {
            Some(a) => {
                self.pos += N;
                Ok(a)
            }
            None => Err(self.truncated(N as u64)),
        }
    }
}

macro_rules! binary_read {
    ($self:ident, $t:ty, $n:literal) => {{
        let b = $self.bytes::<$n>()?;
        if $self.big_endian { <$t>::from_be_bytes(b) } else { <$t>::from_le_bytes(b) }
    }};
}

impl Source for Binary<'_> {
    fn int(&mut self, ty: Scalar) -> Res<i64> {
        Ok(match ty {
            Scalar::I8 => i64::from(binary_read!(self, i8, 1)),
            Scalar::U8 => i64::from(binary_read!(self, u8, 1)),
            Scalar::I16 => i64::from(binary_read!(self, i16, 2)),
            Scalar::U16 => i64::from(binary_read!(self, u16, 2)),
            Scalar::I32 => i64::from(binary_read!(self, i32, 4)),
            Scalar::U32 => i64::from(binary_read!(self, u32, 4)),
            Scalar::F32 | Scalar::F64 => {
                return Err(format!("expected an integer type, found {}", ty.name()));
            }
        })
    }

    fn real(&mut self, ty: Scalar) -> Res<f32> {
        Ok(match ty {
            Scalar::F32 => binary_read!(self, f32, 4),
            Scalar::F64 => binary_read!(self, f64, 8) as f32,
            _ => self.int(ty)? as f32,
        })
    }

    fn skip(&mut self, ty: Scalar, n: u64) -> Res<()> {
        let remaining = self.data.len().saturating_sub(self.pos);
        let bytes = n.saturating_mul(ty.size() as u64);
        if bytes > remaining as u64 {
            return Err(self.truncated(bytes));
        }
        self.pos += bytes as usize;
        Ok(())
    }

    fn location(&self, element: &str, index: usize) -> String {
        format!("element {element} {index}")
    }

    fn read_run(
        &mut self,
        el: &ElementDef,
        kind: &ElementKind,
        count: usize,
        vertex_count: usize,
        out: &mut Output,
    ) -> usize {
        if self.big_endian {
            return 0;
        }
        let data = self.data.get(self.pos..).unwrap_or_default();
        let read = match kind {
            ElementKind::Vertex { roles, normals, uvs } => {
                float_vertices(data, el, roles, (*normals, *uvs), count, out)
            }
            ElementKind::Faces { roles } => int_triangles(data, el, roles, count, vertex_count, out),
            _ => (0, 0),
        };
        self.pos += read.1;
        read.0
    }
}

/// [`Source::read_run`] for vertices whose properties are all `float`: (instances, bytes) read.
fn float_vertices(
    data: &[u8],
    el: &ElementDef,
    roles: &[Role],
    (normals, uvs): (bool, bool),
    count: usize,
    out: &mut Output,
) -> (usize, usize) {
    if !el.props.iter().all(|p| matches!(p.ty, PropType::Scalar(Scalar::F32))) {
        return (0, 0);
    }
    let stride = 4 * el.props.len();
    // (slot, byte offset) of every property with a slot, in declaration order.
    let slots: Vec<(usize, usize)> = roles
        .iter()
        .enumerate()
        .filter_map(|(j, r)| if let Role::Slot(s) = r { Some((*s, 4 * j)) } else { None })
        .collect();
    let n = count.min(data.len() / stride.max(1));
    let mut done = 0;
    for record in data.chunks_exact(stride.max(1)).take(n) {
        let mut values = [0f32; SLOTS];
        for &(s, off) in &slots {
            let x = f32::from_le_bytes([record[off], record[off + 1], record[off + 2], record[off + 3]]);
            if !x.is_finite() {
                return (done, done * stride);
            }
            if let Some(v) = values.get_mut(s) {
                *v = x;
            }
        }
        out.positions.push(Vec3::new(values[0], values[1], values[2]));
        if normals {
            out.normals.push(Vec3::new(values[3], values[4], values[5]));
        }
        if uvs {
            out.uvs.push(Vec2::new(values[6], values[7]));
        }
        done += 1;
    }
    (done, done * stride)
}

/// [`Source::read_run`] for faces with the one property `list uchar int` or `list uchar uint`
/// and three distinct in-range corners: (instances, bytes) read.
fn int_triangles(
    data: &[u8],
    el: &ElementDef,
    roles: &[Role],
    count: usize,
    vertex_count: usize,
    out: &mut Output,
) -> (usize, usize) {
    let signed = match (&el.props[..], roles) {
        ([p], [Role::Indices]) => match p.ty {
            PropType::List { count: Scalar::U8, item: Scalar::I32 } => true,
            PropType::List { count: Scalar::U8, item: Scalar::U32 } => false,
            _ => return (0, 0),
        },
        _ => return (0, 0),
    };
    // Indices at or above this are refused (a negative int reads as a large u32).
    let limit = u32::try_from(vertex_count).unwrap_or(u32::MAX).min(if signed {
        i32::MAX as u32 + 1
    } else {
        u32::MAX
    });
    let n = count.min(data.len() / 13);
    let mut done = 0;
    for record in data.chunks_exact(13).take(n) {
        let index = |k: usize| u32::from_le_bytes([record[k], record[k + 1], record[k + 2], record[k + 3]]);
        let (a, b, c) = (index(1), index(5), index(9));
        let clean = record[0] == 3 && a < limit && b < limit && c < limit && a != b && a != c && b != c;
        if !clean {
            break;
        }
        out.triangles.push([a, b, c]);
        done += 1;
    }
    (done, done * 13)
}

struct Ascii<'a> {
    data: &'a [u8],
    pos: usize,
    line: usize,
    /// Line of the last token read.
    token_line: usize,
}

impl<'a> Ascii<'a> {
    fn token(&mut self) -> Res<&'a str> {
        while let Some(&b) = self.data.get(self.pos) {
            if b == b'\n' {
                self.line += 1;
            } else if !b.is_ascii_whitespace() {
                break;
            }
            self.pos += 1;
        }
        let start = self.pos;
        while let Some(&b) = self.data.get(self.pos) {
            if b.is_ascii_whitespace() {
                break;
            }
            self.pos += 1;
        }
        if start == self.pos {
            // Reported at the line of the last token read.
            return Err("unexpected end of file (data truncated?)".into());
        }
        self.token_line = self.line;
        let token = self.data.get(start..self.pos).unwrap_or_default();
        std::str::from_utf8(token).map_err(|_| "data is not ASCII text".to_string())
    }
}

impl Source for Ascii<'_> {
    fn int(&mut self, ty: Scalar) -> Res<i64> {
        let token = self.token()?;
        if !ty.is_int() {
            return Err(format!("expected an integer type, found {}", ty.name()));
        }
        let value: i64 = token.parse().map_err(|_| format!("invalid {} value '{token}'", ty.name()))?;
        let (lo, hi) = ty.range();
        if value < lo || value > hi {
            return Err(format!("value {value} is out of range for type {}", ty.name()));
        }
        Ok(value)
    }

    fn real(&mut self, ty: Scalar) -> Res<f32> {
        match ty {
            Scalar::F32 => {
                let token = self.token()?;
                token.parse::<f32>().map_err(|_| format!("invalid float value '{token}'"))
            }
            Scalar::F64 => {
                let token = self.token()?;
                let x = token.parse::<f64>().map_err(|_| format!("invalid double value '{token}'"))?;
                Ok(x as f32)
            }
            _ => Ok(self.int(ty)? as f32),
        }
    }

    fn skip(&mut self, ty: Scalar, n: u64) -> Res<()> {
        // Every value is one token, so this loop ends within the data.
        for _ in 0..n {
            if ty.is_int() {
                self.int(ty)?;
            } else {
                self.real(ty)?;
            }
        }
        Ok(())
    }

    fn location(&self, _element: &str, _index: usize) -> String {
        format!("line {}", self.token_line)
    }
}

fn list_len(src: &mut impl Source, ty: Scalar) -> Res<u64> {
    let n = src.int(ty)?;
    u64::try_from(n).map_err(|_| format!("negative list length {n}"))
}

fn skip_property(src: &mut impl Source, ty: PropType) -> Res<()> {
    match ty {
        PropType::Scalar(s) => src.skip(s, 1),
        PropType::List { count, item } => {
            let n = list_len(src, count)?;
            src.skip(item, n)
        }
    }
}

const X: usize = 0;
const NX: usize = 3;
const U: usize = 6;
const SLOTS: usize = 8;

#[derive(Clone, Copy, PartialEq)]
enum Role {
    Skip,
    Slot(usize),
    Indices,
}

enum ElementKind {
    Vertex { roles: Vec<Role>, normals: bool, uvs: bool },
    Faces { roles: Vec<Role> },
    Strips { roles: Vec<Role> },
    Other,
}

fn vertex_slot(name: &str) -> Option<(usize, &'static str)> {
    Some(match name {
        "x" => (0, "x"),
        "y" => (1, "y"),
        "z" => (2, "z"),
        "nx" => (3, "nx"),
        "ny" => (4, "ny"),
        "nz" => (5, "nz"),
        "u" => (6, "u"),
        "s" => (6, "s"),
        "texture_u" => (6, "texture_u"),
        "texture_s" => (6, "texture_s"),
        "v" => (7, "v"),
        "t" => (7, "t"),
        "texture_v" => (7, "texture_v"),
        "texture_t" => (7, "texture_t"),
        _ => return None,
    })
}

fn classify(el: &ElementDef, report: &mut LoadReport) -> std::result::Result<ElementKind, HeaderErr> {
    let here = |message: String| (format!("header line {}", el.line), message);
    match el.name.as_str() {
        "vertex" => {
            let mut names = [""; SLOTS];
            let mut roles = Vec::with_capacity(el.props.len());
            for p in &el.props {
                let mut role = Role::Skip;
                if let Some((slot, name)) = vertex_slot(&p.name) {
                    let free = names.get(slot).is_some_and(|n| n.is_empty());
                    match p.ty {
                        PropType::Scalar(_) if free => {
                            if let Some(n) = names.get_mut(slot) {
                                *n = name;
                            }
                            role = Role::Slot(slot);
                        }
                        PropType::List { .. } if slot < NX => {
                            return Err(here(format!(
                                "property {} of element vertex is a list, expected a number",
                                p.name
                            )));
                        }
                        _ => {}
                    }
                }
                roles.push(role);
            }
            for (slot, axis) in ["x", "y", "z"].iter().enumerate() {
                if names.get(X + slot).is_some_and(|n| n.is_empty()) {
                    return Err(here(format!("element vertex has no property {axis}")));
                }
            }
            let has = |range: std::ops::Range<usize>| {
                names.get(range).unwrap_or_default().iter().filter(|n| !n.is_empty()).count()
            };
            let normals = has(NX..NX + 3) == 3;
            if !normals && has(NX..NX + 3) > 0 {
                report.dropped_attributes.push("normals");
            }
            let uvs = has(U..U + 2) == 2;
            if !uvs && has(U..U + 2) > 0 {
                report.dropped_attributes.push("uvs");
            }
            Ok(ElementKind::Vertex { roles, normals, uvs })
        }
        "face" | "tristrips" => {
            let mut found = false;
            let mut roles = Vec::with_capacity(el.props.len());
            for p in &el.props {
                let is_list = matches!(p.name.as_str(), "vertex_indices" | "vertex_index");
                if is_list && !found {
                    match p.ty {
                        PropType::List { item, .. } if item.is_int() => {}
                        _ => {
                            return Err(here(format!(
                                "property {} of element {} must be a list of integers",
                                p.name, el.name
                            )));
                        }
                    }
                    found = true;
                    roles.push(Role::Indices);
                } else {
                    roles.push(Role::Skip);
                }
            }
            if !found && el.count > 0 {
                return Err(here(format!(
                    "element {} has no list property vertex_indices (or vertex_index)",
                    el.name
                )));
            }
            Ok(if el.name == "face" { ElementKind::Faces { roles } } else { ElementKind::Strips { roles } })
        }
        _ => Ok(ElementKind::Other),
    }
}

struct Output {
    positions: Vec<Vec3>,
    uvs: Vec<Vec2>,
    normals: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
    report: LoadReport,
    /// Scratch: the current face or strip.
    corners: Vec<u32>,
}

/// Reads a list of vertex indices into `corners`, checking them; for strips, restarts are
/// stored as `u32::MAX`.
fn read_indices(
    src: &mut impl Source,
    (count, item): (Scalar, Scalar),
    vertex_count: usize,
    index: usize,
    strips: bool,
    corners: &mut Vec<u32>,
) -> Res<()> {
    let what = if strips { "strip" } else { "face" };
    let n = list_len(src, count)?;
    corners.clear();
    let (_, max) = item.range();
    let unsigned = matches!(item, Scalar::U8 | Scalar::U16 | Scalar::U32);
    for k in 0..n {
        let i = src.int(item)?;
        if strips && (i == -1 || (unsigned && i == max)) {
            corners.push(u32::MAX);
            continue;
        }
        match u32::try_from(i) {
            Ok(v) if (v as usize) < vertex_count && v != u32::MAX => corners.push(v),
            _ => {
                return Err(format!(
                    "{what} {index} corner {k}: vertex index {i} is out of range (vertex count {vertex_count})"
                ));
            }
        }
    }
    Ok(())
}

fn strip_triangles(strip: &[u32], out: &mut Vec<[u32; 3]>, report: &mut LoadReport) {
    if strip.is_empty() {
        return;
    }
    report.strips_read += 1;
    for (j, w) in strip.windows(3).enumerate() {
        let t = if j % 2 == 0 { [w[0], w[1], w[2]] } else { [w[1], w[0], w[2]] };
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            report.dropped_triangles += 1;
        } else {
            out.push(t);
        }
    }
}

fn read_instance(
    src: &mut impl Source,
    el: &ElementDef,
    kind: &ElementKind,
    index: usize,
    vertex_count: usize,
    out: &mut Output,
) -> Res<()> {
    match kind {
        ElementKind::Vertex { roles, normals, uvs } => {
            let mut values = [0f32; SLOTS];
            for (p, role) in el.props.iter().zip(roles) {
                match (role, p.ty) {
                    (Role::Slot(s), PropType::Scalar(ty)) => {
                        let x = src.real(ty)?;
                        if !x.is_finite() {
                            return Err(format!(
                                "vertex {index}: {} is not finite ({x}: NaN, Inf or beyond f32 range)",
                                p.name
                            ));
                        }
                        if let Some(v) = values.get_mut(*s) {
                            *v = x;
                        }
                    }
                    _ => skip_property(src, p.ty)?,
                }
            }
            out.positions.push(Vec3::new(values[0], values[1], values[2]));
            if *normals {
                out.normals.push(Vec3::new(values[3], values[4], values[5]));
            }
            if *uvs {
                out.uvs.push(Vec2::new(values[6], values[7]));
            }
        }
        ElementKind::Faces { roles } | ElementKind::Strips { roles } => {
            let strips = matches!(kind, ElementKind::Strips { .. });
            for (p, role) in el.props.iter().zip(roles) {
                match (role, p.ty) {
                    (Role::Indices, PropType::List { count, item }) => {
                        read_indices(src, (count, item), vertex_count, index, strips, &mut out.corners)?;
                        if strips {
                            for strip in out.corners.split(|&c| c == u32::MAX) {
                                strip_triangles(strip, &mut out.triangles, &mut out.report);
                            }
                        } else {
                            let triangles = &mut out.triangles;
                            push_fan(&out.corners, |c| c, &mut out.report, |t| triangles.push(t));
                        }
                    }
                    _ => skip_property(src, p.ty)?,
                }
            }
        }
        ElementKind::Other => {
            for p in &el.props {
                skip_property(src, p.ty)?;
            }
        }
    }
    Ok(())
}

fn read_body(
    src: &mut impl Source,
    header: &Header,
    kinds: &[ElementKind],
    vertex_count: usize,
    out: &mut Output,
    name: &str,
) -> Result<()> {
    for (el, kind) in header.elements.iter().zip(kinds) {
        if el.props.is_empty() {
            continue; // instances take no data
        }
        if let ElementKind::Faces { .. } = kind {
            out.triangles.reserve(el.count);
        }
        let mut i = 0;
        while i < el.count {
            i += src.read_run(el, kind, el.count - i, vertex_count, out);
            if i < el.count {
                read_instance(src, el, kind, i, vertex_count, out)
                    .map_err(|m| parse_error(name, src.location(&el.name, i), m))?;
                i += 1;
            }
        }
    }
    Ok(())
}

/// Reads a PLY file from memory. `name` is used as the path in error messages.
pub fn read_ply(bytes: &[u8], name: &str) -> Result<(Mesh, LoadReport)> {
    let herr = |(location, message): HeaderErr| parse_error(name, location, message);
    let header = parse_header(bytes).map_err(herr)?;
    let data = bytes.get(header.data_start..).unwrap_or_default();
    check_sizes(&header, data.len()).map_err(herr)?;

    let mut report = LoadReport { format: header.format, ..LoadReport::default() };
    let mut kinds = Vec::with_capacity(header.elements.len());
    for el in &header.elements {
        kinds.push(classify(el, &mut report).map_err(herr)?);
    }
    let Some(vertex_index) = kinds.iter().position(|k| matches!(k, ElementKind::Vertex { .. })) else {
        return Err(parse_error(name, "header", "no element vertex"));
    };
    let vertex_count = header.elements.get(vertex_index).map_or(0, |e| e.count);
    let (normals, uvs) = match kinds.get(vertex_index) {
        Some(ElementKind::Vertex { normals, uvs, .. }) => (*normals, *uvs),
        _ => (false, false),
    };
    // check_sizes bounded vertex_count by the data size.
    let mut out = Output {
        positions: Vec::with_capacity(vertex_count),
        uvs: Vec::with_capacity(if uvs { vertex_count } else { 0 }),
        normals: Vec::with_capacity(if normals { vertex_count } else { 0 }),
        triangles: Vec::new(),
        report,
        corners: Vec::new(),
    };
    match header.format {
        Format::PlyAscii => {
            let first = header.lines + 1;
            let mut src = Ascii { data, pos: 0, line: first, token_line: first };
            read_body(&mut src, &header, &kinds, vertex_count, &mut out, name)?;
        }
        format => {
            let mut src = Binary {
                data,
                pos: 0,
                offset: header.data_start,
                big_endian: format == Format::PlyBinaryBigEndian,
            };
            read_body(&mut src, &header, &kinds, vertex_count, &mut out, name)?;
        }
    }
    let Output { positions, uvs: out_uvs, normals: out_normals, triangles, report, .. } = out;
    if triangles.is_empty() {
        return Err(parse_error(
            name,
            "end of file",
            format!(
                "no usable triangles ({} vertices, {} dropped faces, {} dropped triangles)",
                positions.len(),
                report.dropped_faces,
                report.dropped_triangles
            ),
        ));
    }
    let mut mesh = Mesh::new(positions, triangles)?;
    if uvs {
        mesh = mesh.with_uvs(out_uvs)?;
    }
    if normals {
        mesh = mesh.with_normals(out_normals)?;
    }
    Ok((mesh, report))
}

/// Writes `mesh` as PLY in `format` (`PlyAscii`, `PlyBinaryLittleEndian` or
/// `PlyBinaryBigEndian`; other formats are an `InvalidInput` error): `float` x y z, then nx ny nz and
/// u v when present, and `face` as `list uchar int vertex_indices` (`uint` above 2^31 - 1
/// vertices). ASCII floats use Rust's shortest round-trip formatting.
pub fn write_ply(mesh: &Mesh, format: Format, out: &mut impl Write) -> std::io::Result<()> {
    let (encoding, big_endian) = match format {
        Format::PlyAscii => ("ascii", false),
        Format::PlyBinaryLittleEndian => ("binary_little_endian", false),
        Format::PlyBinaryBigEndian => ("binary_big_endian", true),
        Format::Obj | Format::Gltf | Format::Glb => {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("write_ply needs a PLY format, got Format::{format:?}"),
            ));
        }
    };
    let index_type = if mesh.vertex_count() > i32::MAX as usize { "uint" } else { "int" };
    let mut buf: Vec<u8> = Vec::with_capacity(1 << 17);
    write!(buf, "ply\nformat {encoding} 1.0\ncomment layermesh\n")?;
    writeln!(buf, "element vertex {}", mesh.vertex_count())?;
    buf.extend_from_slice(b"property float x\nproperty float y\nproperty float z\n");
    if mesh.normals().is_some() {
        buf.extend_from_slice(b"property float nx\nproperty float ny\nproperty float nz\n");
    }
    if mesh.uvs().is_some() {
        buf.extend_from_slice(b"property float u\nproperty float v\n");
    }
    writeln!(buf, "element face {}", mesh.triangle_count())?;
    writeln!(buf, "property list uchar {index_type} vertex_indices\nend_header")?;

    let ascii = format == Format::PlyAscii;
    let put = |buf: &mut Vec<u8>, x: f32| {
        buf.extend_from_slice(&if big_endian { x.to_be_bytes() } else { x.to_le_bytes() })
    };
    for (i, p) in mesh.positions().iter().enumerate() {
        let mut values = [0f32; SLOTS];
        let mut n = 3;
        values[..3].copy_from_slice(&p.to_array());
        if let Some(normal) = mesh.normals().and_then(|v| v.get(i)) {
            values[n..n + 3].copy_from_slice(&normal.to_array());
            n += 3;
        }
        if let Some(uv) = mesh.uvs().and_then(|v| v.get(i)) {
            values[n..n + 2].copy_from_slice(&uv.to_array());
            n += 2;
        }
        for (k, &x) in values[..n].iter().enumerate() {
            if ascii {
                write!(buf, "{}{x}", if k == 0 { "" } else { " " })?;
            } else {
                put(&mut buf, x);
            }
        }
        if ascii {
            buf.push(b'\n');
        }
        flush_if_full(&mut buf, out)?;
    }
    for &[a, b, c] in mesh.triangles() {
        if ascii {
            writeln!(buf, "3 {a} {b} {c}")?;
        } else {
            buf.push(3);
            for i in [a, b, c] {
                buf.extend_from_slice(&if big_endian { i.to_be_bytes() } else { i.to_le_bytes() });
            }
        }
        flush_if_full(&mut buf, out)?;
    }
    out.write_all(&buf)
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;
    use crate::error::Error;

    fn parse_err(bytes: &[u8]) -> (String, String) {
        match read_ply(bytes, "t.ply") {
            Err(Error::Parse { path, location, message }) => {
                assert_eq!(path, "t.ply");
                (location, message)
            }
            other => panic!("expected a parse error, got {other:?}"),
        }
    }

    fn ascii(text: &str) -> Result<(Mesh, LoadReport)> {
        read_ply(text.as_bytes(), "t.ply")
    }

    const FORMATS: [Format; 3] =
        [Format::PlyAscii, Format::PlyBinaryLittleEndian, Format::PlyBinaryBigEndian];

    #[test]
    fn round_trip_all_formats() {
        for format in FORMATS {
            for (uv, n) in [(false, false), (true, false), (false, true), (true, true)] {
                let m = sample_mesh(uv, n);
                let mut buf = Vec::new();
                write_ply(&m, format, &mut buf).unwrap();
                let (back, report) = read_ply(&buf, "rt").unwrap();
                assert_bit_identical(&m, &back);
                assert_eq!(report, LoadReport { format, ..LoadReport::default() });
            }
        }
        let mut buf = Vec::new();
        write_ply(&sample_mesh(true, true), Format::PlyAscii, &mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        assert!(text.contains("property float nx\nproperty float ny\nproperty float nz\nproperty float u\n"));
        assert!(text.contains("\n3 0 1 2\n3 0 2 3\n3 3 2 1\n"), "{text}");
        assert!(write_ply(&sample_mesh(false, false), Format::Obj, &mut Vec::new()).is_err());
    }

    #[test]
    fn ascii_polygons_uv_names_and_extra_properties() {
        let text = "ply\r\nformat ascii 1.0\r\ncomment hi\r\nobj_info x\r\n\
                    element vertex 5\nproperty float x\nproperty float y\nproperty float z\n\
                    property float confidence\nproperty float s\nproperty double t\n\
                    element face 4\nproperty list uchar int vertex_indices\nproperty uchar red\n\
                    end_header\n\
                    0 0 0 1 0 0\n1 0 0 1 1 0\n1 1 0 1 1 1\n0 1 0 1 0 1\n2 2 2 1 0.5 0.5\n\
                    4 0 1 2 3 7\n3 1 4 2 0\n2 0 1 0\n3 0 0 1 9\n";
        let (m, r) = ascii(text).unwrap();
        assert_eq!(m.triangles(), &[[0, 1, 2], [0, 2, 3], [1, 4, 2]]);
        assert_eq!(m.uvs().unwrap()[4], Vec2::new(0.5, 0.5));
        assert_eq!(m.uvs().unwrap()[1], Vec2::new(1.0, 0.0));
        assert!(m.normals().is_none());
        assert_eq!((r.triangulated_polygons, r.dropped_faces, r.dropped_triangles), (1, 1, 1));
        // Partial normals are dropped and reported.
        let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                    property float z\nproperty float nx\nelement face 1\n\
                    property list uchar uint vertex_index\nend_header\n0 0 0 1\n1 0 0 1\n0 1 0 1\n3 0 1 2\n";
        let (m, r) = ascii(text).unwrap();
        assert!(m.normals().is_none());
        assert_eq!(r.dropped_attributes, vec!["normals"]);
    }

    #[test]
    fn triangle_strips_with_restarts() {
        let text = "ply\nformat ascii 1.0\nelement vertex 6\nproperty float x\nproperty float y\n\
                    property float z\nelement tristrips 2\nproperty list int int vertex_indices\n\
                    end_header\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n0 2 0\n1 2 0\n\
                    8 0 1 2 3 -1 3 4 5\n\
                    6 0 1 2 2 3 4\n";
        let (m, r) = ascii(text).unwrap();
        assert_eq!(m.triangles(), &[[0, 1, 2], [2, 1, 3], [3, 4, 5], [0, 1, 2], [3, 2, 4]]);
        assert_eq!(r.dropped_triangles, 2);
        assert_eq!(r.strips_read, 3);
        // Unsigned index type: the maximum value is the restart marker.
        let text = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n\
                    property float z\nelement tristrips 1\nproperty list int uint vertex_indices\n\
                    end_header\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n7 0 1 2 4294967295 1 3 2\n";
        let (m, r) = ascii(text).unwrap();
        assert_eq!(m.triangles(), &[[0, 1, 2], [1, 3, 2]]);
        assert_eq!((r.strips_read, r.dropped_triangles), (2, 0));
        // A strip index out of range is named.
        let (loc, msg) = parse_err(text.replace("1 3 2\n", "1 3 9\n").as_bytes());
        assert_eq!(loc, "line 14");
        assert_eq!(msg, "strip 0 corner 6: vertex index 9 is out of range (vertex count 4)");
    }

    /// Binary writer for hand-built test files.
    struct Bytes(Vec<u8>, bool);
    impl Bytes {
        fn f32(&mut self, x: f32) -> &mut Self {
            self.0.extend_from_slice(&if self.1 { x.to_be_bytes() } else { x.to_le_bytes() });
            self
        }
        fn f64(&mut self, x: f64) -> &mut Self {
            self.0.extend_from_slice(&if self.1 { x.to_be_bytes() } else { x.to_le_bytes() });
            self
        }
        fn i32(&mut self, x: i32) -> &mut Self {
            self.0.extend_from_slice(&if self.1 { x.to_be_bytes() } else { x.to_le_bytes() });
            self
        }
        fn u16(&mut self, x: u16) -> &mut Self {
            self.0.extend_from_slice(&if self.1 { x.to_be_bytes() } else { x.to_le_bytes() });
            self
        }
        fn u8(&mut self, x: u8) -> &mut Self {
            self.0.push(x);
            self
        }
    }

    #[test]
    fn binary_big_endian_by_hand() {
        let mut b = Bytes(
            b"ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty float x\n\
              property float y\nproperty float z\nproperty double nx\nproperty double ny\n\
              property double nz\nelement face 1\nproperty list uchar ushort vertex_indices\nend_header\n"
                .to_vec(),
            true,
        );
        for (i, p) in
            [[0.0, 0.0, 0.0], [1.5, 0.0, -2.0], [0.0, 1.0, 1e-3], [1.0, 1.0, 7.0]].iter().enumerate()
        {
            b.f32(p[0]).f32(p[1]).f32(p[2]).f64(0.0).f64(0.0).f64(i as f64);
        }
        b.u8(4).u16(0).u16(1).u16(3).u16(2);
        let (m, r) = read_ply(&b.0, "be").unwrap();
        assert_eq!(r.format, Format::PlyBinaryBigEndian);
        assert_eq!(r.triangulated_polygons, 1);
        assert_eq!(m.positions()[1], Vec3::new(1.5, 0.0, -2.0));
        assert_eq!(m.positions()[2].z, 1e-3);
        assert_eq!(m.normals().unwrap()[3], Vec3::new(0.0, 0.0, 3.0));
        assert_eq!(m.triangles(), &[[0, 1, 3], [0, 3, 2]]);
        // The same bytes read as little-endian are garbage, but must not panic.
        let le: Vec<u8> = String::from_utf8_lossy(&b.0).replace("big", "little").into_bytes();
        let _ = read_ply(&le, "le");
    }

    #[test]
    fn unknown_elements_and_list_properties_are_skipped() {
        let mut b = Bytes(
            b"ply\nformat binary_little_endian 1.0\ncomment with junk\n\
              element material 2\nproperty list uchar float params\nproperty int id\n\
              element face 2\nproperty uchar flags\nproperty list int uint vertex_indices\n\
              property list uchar float texcoord\n\
              element vertex 4\nproperty list ushort double history\nproperty double x\n\
              property float y\nproperty float z\nproperty uchar red\nproperty char q\n\
              element edge 1\nproperty int vertex1\nproperty int vertex2\nproperty list uchar uchar tags\n\
              element empty 1000000000\n\
              end_header\n"
                .to_vec(),
            false,
        );
        // material: 2 entries with lists of 3 and 0 floats.
        b.u8(3).f32(1.0).f32(2.0).f32(3.0).i32(7);
        b.u8(0).i32(8);
        // faces (before the vertices!): flags, list of indices, texcoord list.
        b.u8(1).i32(3).i32(0).i32(1).i32(2).u8(6);
        for k in 0..6 {
            b.f32(k as f32);
        }
        b.u8(0).i32(4).i32(0).i32(2).i32(3).i32(1).u8(0);
        for (i, p) in
            [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]].iter().enumerate()
        {
            b.u16(i as u16);
            for k in 0..i {
                b.f64(k as f64);
            }
            b.f64(f64::from(p[0])).f32(p[1]).f32(p[2]).u8(255).u8(0x80);
        }
        b.i32(0).i32(1).u8(2).u8(9).u8(9);
        let (m, r) = read_ply(&b.0, "skip").unwrap();
        assert_eq!(m.vertex_count(), 4);
        assert_eq!(m.positions()[2], Vec3::new(1.0, 1.0, 0.0));
        assert_eq!(m.triangles(), &[[0, 1, 2], [0, 2, 3], [0, 3, 1]]);
        assert_eq!(r.triangulated_polygons, 1);
        // Truncating inside the trailing element is an error naming it.
        let (loc, msg) = parse_err(&b.0[..b.0.len() - 1]);
        assert_eq!(loc, "element edge 0");
        assert!(msg.starts_with("unexpected end of data: 2 bytes needed at byte"), "{msg}");
    }

    fn binary_triangle(vertex_count: &str) -> Vec<u8> {
        let mut b = Bytes(
            format!(
                "ply\nformat binary_little_endian 1.0\nelement vertex {vertex_count}\nproperty float x\n\
                 property float y\nproperty float z\nelement face 2\n\
                 property list uchar int vertex_indices\nend_header\n"
            )
            .into_bytes(),
            false,
        );
        for p in [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]] {
            b.f32(p[0]).f32(p[1]).f32(p[2]);
        }
        b.u8(3).i32(0).i32(1).i32(2).u8(3).i32(1).i32(3).i32(2);
        b.0
    }

    /// The quick runs of binary little-endian vertices and triangles hand over to the general
    /// path at a polygon, a degenerate triangle or a bad value, and back: the same mesh and
    /// report as the ASCII form of the same file, and the general path's errors.
    #[test]
    fn binary_runs_hand_over_to_the_general_path_and_back() {
        let faces: [&[i32]; 6] = [&[0, 1, 2], &[1, 3, 2], &[0, 1, 3, 2], &[2, 2, 3], &[4, 0, 2], &[3, 4, 1]];
        let points = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.5, 0.5, 1.0]];
        let header = |format: &str, item: &str, faces: usize| {
            format!(
                "ply\nformat {format} 1.0\nelement vertex 5\nproperty float x\nproperty float y\n\
                 property float z\nelement face {faces}\nproperty list uchar {item} vertex_indices\nend_header\n"
            )
        };
        let mut ascii = header("ascii", "int", faces.len());
        for p in points {
            ascii += &format!("{} {} {}\n", p[0], p[1], p[2]);
        }
        for f in faces {
            ascii +=
                &format!("{} {}\n", f.len(), f.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(" "));
        }
        let expected = read_ply(ascii.as_bytes(), "a.ply").unwrap();
        assert_eq!((expected.1.triangulated_polygons, expected.1.dropped_triangles), (1, 1));
        for item in ["int", "uint"] {
            let mut b = Bytes(header("binary_little_endian", item, faces.len()).into_bytes(), false);
            for p in points {
                b.f32(p[0]).f32(p[1]).f32(p[2]);
            }
            for f in faces {
                b.u8(f.len() as u8);
                for &i in f {
                    b.i32(i);
                }
            }
            let mut got = read_ply(&b.0, "b.ply").unwrap();
            got.1.format = expected.1.format;
            assert_eq!(got, expected, "{item}");
            // A header claiming one face more than the file holds: the general path's error.
            let mut more = b.0.clone();
            let at = more.windows(12).position(|w| w == b"element face").unwrap();
            more.splice(at..at + 14, b"element face 7".iter().copied());
            assert_eq!(parse_err(&more).0, "element face 6", "{item}");
            // An index out of range after a quick run: the general path's error and location.
            let mut bad = b.0.clone();
            let last = bad.len() - 4;
            bad[last..].copy_from_slice(&5i32.to_le_bytes());
            assert_eq!(
                parse_err(&bad),
                (
                    "element face 5".into(),
                    "face 5 corner 2: vertex index 5 is out of range (vertex count 5)".into()
                )
            );
        }
    }

    #[test]
    fn malformed_inputs() {
        let good = binary_triangle("4");
        assert_eq!(read_ply(&good, "t.ply").unwrap().0.triangle_count(), 2);
        let header_len = good.len() - 4 * 12 - 2 * 13;

        // Truncated binary data: inside face 1.
        let (loc, msg) = parse_err(&good[..good.len() - 2]);
        assert_eq!(loc, "element face 1");
        assert_eq!(
            msg,
            format!(
                "unexpected end of data: 4 bytes needed at byte {}, file has {} (truncated?)",
                good.len() - 4,
                good.len() - 2
            )
        );
        // NaN coordinate (vertex 2, y).
        let mut nan = good.clone();
        nan[header_len + 2 * 12 + 4..][..4].copy_from_slice(&f32::NAN.to_le_bytes());
        let (loc, msg) = parse_err(&nan);
        assert_eq!(loc, "element vertex 2");
        assert!(msg.starts_with("vertex 2: y is not finite"), "{msg}");
        // Face index out of range.
        let mut bad = good.clone();
        let at = good.len() - 4;
        bad[at..].copy_from_slice(&9i32.to_le_bytes());
        let (loc, msg) = parse_err(&bad);
        assert_eq!(loc, "element face 1");
        assert_eq!(msg, "face 1 corner 2: vertex index 9 is out of range (vertex count 4)");
        bad[at..].copy_from_slice(&(-3i32).to_le_bytes());
        assert_eq!(parse_err(&bad).1, "face 1 corner 2: vertex index -3 is out of range (vertex count 4)");
        // Huge vertex count with a tiny file: rejected before allocating.
        let (loc, msg) = parse_err(&binary_triangle("4000000000"));
        assert_eq!(loc, "header line 3");
        assert!(
            msg.starts_with("element vertex declares 4000000000 entries of at least 12 bytes each"),
            "{msg}"
        );
        let (loc, _) = parse_err(&binary_triangle("18446744073709551615"));
        assert_eq!(loc, "header line 3");
        let (loc, _) = parse_err(&binary_triangle("99999999999999999999999"));
        assert_eq!(loc, "header line 3");
        let (loc, _) = parse_err(b"ply\nformat ascii 1.0\nelement vertex 100000\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n");
        assert_eq!(loc, "header line 3");
        // Bogus headers.
        assert_eq!(parse_err(b"plyx\nformat ascii 1.0\n").0, "header line 1");
        assert_eq!(parse_err(b"").0, "header line 1");
        assert_eq!(parse_err(b"solid cube\n").0, "header line 1");
        let (loc, msg) = parse_err(b"ply\nformat binary_middle_endian 1.0\nend_header\n");
        assert_eq!(loc, "header line 2");
        assert!(msg.starts_with("unknown format 'binary_middle_endian'"), "{msg}");
        let (loc, msg) = parse_err(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n");
        assert_eq!(
            (loc.as_str(), msg.as_str()),
            ("header", "no end_header line (truncated or not a PLY file)")
        );
        let (loc, msg) = parse_err(b"ply\nformat ascii 1.0\nproperty float x\nend_header\n");
        assert_eq!((loc.as_str(), msg.as_str()), ("header line 3", "property before any element"));
        let (loc, msg) =
            parse_err(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty int64 x\nend_header\n");
        assert_eq!((loc.as_str(), msg.as_str()), ("header line 4", "unknown property type 'int64'"));
        let (loc, _) = parse_err(b"ply\nformat ascii 1.0\nelemental vertex 1\nend_header\n");
        assert_eq!(loc, "header line 3");
        let (loc, msg) = parse_err(b"ply\nelement vertex 0\nend_header\n");
        assert_eq!((loc.as_str(), msg.as_str()), ("header", "no format line"));
        // Missing x/y/z.
        let (loc, msg) = parse_err(
            b"ply\nformat ascii 1.0\ncomment c\nelement vertex 1\nproperty float x\nproperty float z\nend_header\n0 0\n",
        );
        assert_eq!((loc.as_str(), msg.as_str()), ("header line 4", "element vertex has no property y"));
        let (loc, msg) = parse_err(b"ply\nformat ascii 1.0\nelement face 0\nend_header\n");
        assert_eq!((loc.as_str(), msg.as_str()), ("header", "no element vertex"));
        let (loc, _) = parse_err(
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n\
              element face 1\nproperty list uchar float vertex_indices\nend_header\n0 0 0\n0\n",
        );
        assert_eq!(loc, "header line 7");

        // ASCII: bad float on line 3 of the data (line 12 of the file), counted from the top.
        let head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                    property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
        let (loc, msg) = parse_err(format!("{head}0 0 0\n1 0 0\n0 1x 0\n3 0 1 2\n").as_bytes());
        assert_eq!((loc.as_str(), msg.as_str()), ("line 12", "invalid float value '1x'"));
        let (loc, msg) = parse_err(format!("{head}0 0 0\n1 0 0\n0 nan 0\n3 0 1 2\n").as_bytes());
        assert_eq!(loc, "line 12");
        assert!(msg.starts_with("vertex 2: y is not finite"), "{msg}");
        let (loc, msg) = parse_err(format!("{head}0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n").as_bytes());
        assert_eq!(
            (loc.as_str(), msg.as_str()),
            ("line 13", "face 0 corner 2: vertex index 3 is out of range (vertex count 3)")
        );
        let (loc, msg) = parse_err(format!("{head}0 0 0\n1 0 0\n0 1 0\n3 0 1\n").as_bytes());
        assert_eq!((loc.as_str(), msg.as_str()), ("line 13", "unexpected end of file (data truncated?)"));
        let (loc, msg) = parse_err(format!("{head}0 0 0\n1 0 0\n0 1 0\n256 0 1 2\n").as_bytes());
        assert_eq!((loc.as_str(), msg.as_str()), ("line 13", "value 256 is out of range for type uchar"));
        let (loc, msg) = parse_err(format!("{head}0 0 0\n1 0 0\n0 1 0\n3 0 1.5 2\n").as_bytes());
        assert_eq!((loc.as_str(), msg.as_str()), ("line 13", "invalid int value '1.5'"));
        // Empty mesh.
        let (loc, msg) = parse_err(format!("{head}0 0 0\n1 0 0\n0 1 0\n3 0 1 1\n").as_bytes());
        assert_eq!(loc, "end of file");
        assert_eq!(msg, "no usable triangles (3 vertices, 0 dropped faces, 1 dropped triangles)");
    }

    #[test]
    fn fuzz_never_panics() {
        let mut inputs = Vec::new();
        for format in FORMATS {
            let mut buf = Vec::new();
            write_ply(&sample_mesh(true, true), format, &mut buf).unwrap();
            inputs.push(buf);
        }
        let strips = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n\
                      property float z\nelement tristrips 1\nproperty list int int vertex_indices\n\
                      end_header\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n7 0 1 2 -1 1 3 2\n";
        inputs.push(strips.as_bytes().to_vec());
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        for input in &inputs {
            for len in 0..=input.len() {
                let _ = read_ply(&input[..len], "fuzz");
            }
            for pos in 0..input.len() {
                for flip in [0x01u8, 0x80, 0xff] {
                    let mut m = input.clone();
                    m[pos] ^= flip;
                    let _ = read_ply(&m, "fuzz");
                }
            }
            for _ in 0..2000 {
                let mut m = input.clone();
                for _ in 0..1 + rng.below(4) {
                    let pos = rng.below(m.len());
                    m[pos] = rng.next_u64() as u8;
                }
                let _ = read_ply(&m, "fuzz");
            }
        }
    }
}
