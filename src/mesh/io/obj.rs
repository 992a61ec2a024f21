//! Wavefront OBJ: `v`, `vt`, `vn` and `f` statements; everything else is ignored.
//!
//! OBJ indexes positions, texture coordinates and normals separately; a [`Mesh`] has one index
//! per vertex. The reader therefore:
//! - uses the file's vertices as they are (output vertex i = `v` number i+1, unreferenced ones
//!   kept) when no attribute is attached, and also when every position is always used with the
//!   same `vt`/`vn` (no seams) and any unreferenced vertex i has `vt`/`vn` number i+1 available
//!   with all corners using equal numbers — the layout [`write_obj`] produces;
//! - otherwise makes one output vertex per distinct (v, vt, vn) corner, in order of first
//!   appearance in the faces (unreferenced positions are then not kept).
//!
//! Texture coordinates (normals) are attached only if every kept face corner has a `vt` (`vn`);
//! if only some do, the attribute is dropped and listed in [`LoadReport::dropped_attributes`].

use std::collections::HashMap;
use std::io::Write;

use glam::{Vec2, Vec3};

use super::{Format, LoadReport, flush_if_full, parse_error, push_fan};
use crate::error::{Error, Result};
use crate::mesh::Mesh;

const NONE: u32 = u32::MAX;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
struct Corner {
    v: u32,
    vt: u32,
    vn: u32,
}

#[derive(Clone, Copy)]
enum Stream {
    Position,
    Uv,
    Normal,
}

impl Stream {
    fn name(self) -> &'static str {
        match self {
            Stream::Position => "vertex",
            Stream::Uv => "texture coordinate",
            Stream::Normal => "normal",
        }
    }
    fn plural(self) -> &'static str {
        match self {
            Stream::Position => "vertices",
            Stream::Uv => "texture coordinates",
            Stream::Normal => "normals",
        }
    }
}

/// A positive index beyond the elements defined so far (checked at the end of the file).
struct Forward {
    line: usize,
    face: usize,
    corner: usize,
    stream: Stream,
    index: i64,
}

fn out_of_range(face: usize, corner: usize, stream: Stream, index: i64, count: usize) -> String {
    format!(
        "face {face} corner {corner}: {} index {index} is out of range ({count} {} defined)",
        stream.name(),
        stream.plural()
    )
}

/// Parses one face-corner index (1-based, or negative = relative to the end so far).
/// Returns the 0-based index and whether it still has to be checked against the final count.
fn resolve(
    text: &str,
    count: usize,
    stream: Stream,
    face: usize,
    corner: usize,
) -> std::result::Result<(u32, bool), String> {
    let index: i64 = text
        .parse()
        .map_err(|_| format!("face {face} corner {corner}: invalid {} index '{text}'", stream.name()))?;
    if index == 0 {
        return Err(format!(
            "face {face} corner {corner}: {} index 0 is invalid (OBJ indices start at 1)",
            stream.name()
        ));
    }
    if index < 0 {
        let back = index.unsigned_abs();
        let zero_based = (count as u64).checked_sub(back);
        return match zero_based.and_then(|i| u32::try_from(i).ok()).filter(|&i| i != NONE) {
            Some(i) => Ok((i, false)),
            None => Err(format!(
                "face {face} corner {corner}: relative {what} index {index} refers before the first {what} ({count} defined so far)",
                what = stream.name()
            )),
        };
    }
    match u32::try_from(index - 1).ok().filter(|&i| i != NONE) {
        Some(i) => Ok((i, i as usize >= count)),
        None => Err(out_of_range(face, corner, stream, index, count)),
    }
}

fn parse_coord(
    tok: Option<&str>,
    keyword: &str,
    needed: usize,
    found: usize,
) -> std::result::Result<f32, String> {
    let tok = tok.ok_or_else(|| format!("'{keyword}' needs {needed} numbers, found {found}"))?;
    let x: f32 = tok.parse().map_err(|_| format!("invalid number '{tok}' in '{keyword}' statement"))?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err(format!(
            "number '{tok}' in '{keyword}' statement is not finite (NaN or Inf, or beyond f32 range)"
        ))
    }
}

fn parse3(rest: &str, keyword: &str) -> std::result::Result<Vec3, String> {
    let mut it = rest.split_ascii_whitespace();
    let x = parse_coord(it.next(), keyword, 3, 0)?;
    let y = parse_coord(it.next(), keyword, 3, 1)?;
    let z = parse_coord(it.next(), keyword, 3, 2)?;
    Ok(Vec3::new(x, y, z))
}

/// Splits a line into its keyword and the rest (leading blanks skipped).
fn keyword(line: &[u8]) -> (&[u8], &[u8]) {
    let start = line.iter().position(|b| !b.is_ascii_whitespace()).unwrap_or(line.len());
    let line = line.get(start..).unwrap_or_default();
    let end = line.iter().position(|b| b.is_ascii_whitespace()).unwrap_or(line.len());
    line.split_at(end)
}

/// Reads an OBJ file from memory. `name` is used as the path in error messages.
pub fn read_obj(bytes: &[u8], name: &str) -> Result<(Mesh, LoadReport)> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let obj = ObjStatements::read(bytes, name)?;
    obj.check_forward_indices(name)?;
    if obj.corners.is_empty() {
        return Err(parse_error(
            name,
            "end of file",
            format!(
                "no usable triangles ({} vertices, {} faces, {} dropped faces, {} dropped triangles)",
                obj.positions.len(),
                obj.faces,
                obj.report.dropped_faces,
                obj.report.dropped_triangles
            ),
        ));
    }
    obj.into_mesh(name)
}

/// The statements of an OBJ file that make a mesh (`v`, `vt`, `vn`, `f`), as read in file
/// order, with faces triangulated as fans.
struct ObjStatements {
    positions: Vec<Vec3>,
    uvs: Vec<Vec2>,
    normals: Vec<Vec3>,
    /// Three corners per kept triangle.
    corners: Vec<Corner>,
    /// The face being read (kept to reuse its allocation).
    face: Vec<Corner>,
    forward: Vec<Forward>,
    report: LoadReport,
    faces: usize,
}

/// The error at `line N` of file `name`.
fn line_error(name: &str, line: usize, message: String) -> Error {
    parse_error(name, format!("line {line}"), message)
}

/// The assembly's guard: indices were all checked while reading, so this never happens.
fn internal_error(name: &str) -> Error {
    parse_error(name, "end of file", "internal error: face index out of range")
}

/// Element `i` of an attribute list, with the assembly's guard against a bad index.
fn fetch<T: Copy>(v: &[T], i: u32, name: &str) -> Result<T> {
    v.get(i as usize).copied().ok_or_else(|| internal_error(name))
}

/// A corner with the attributes not used by the mesh set to NONE.
fn masked(c: &Corner, use_vt: bool, use_vn: bool) -> Corner {
    Corner { v: c.v, vt: if use_vt { c.vt } else { NONE }, vn: if use_vn { c.vn } else { NONE } }
}

impl ObjStatements {
    fn read(bytes: &[u8], name: &str) -> Result<ObjStatements> {
        let err = |line: usize, message: String| line_error(name, line, message);
        let mut obj = ObjStatements {
            positions: Vec::new(),
            uvs: Vec::new(),
            normals: Vec::new(),
            corners: Vec::new(),
            face: Vec::new(),
            forward: Vec::new(),
            report: LoadReport { format: Format::Obj, ..LoadReport::default() },
            faces: 0,
        };
        for (i, raw) in bytes.split(|&b| b == b'\n').enumerate() {
            let line_no = i + 1;
            let (kw, rest) = keyword(raw);
            if !matches!(kw, b"v" | b"vt" | b"vn" | b"f") {
                continue; // comments, o, g, s, usemtl, mtllib, l, p, vp, curves, ...
            }
            let rest = std::str::from_utf8(rest)
                .map_err(|_| err(line_no, "statement is not valid UTF-8 text".to_string()))?;
            match kw {
                b"v" => obj.positions.push(parse3(rest, "v").map_err(|m| err(line_no, m))?),
                b"vn" => obj.normals.push(parse3(rest, "vn").map_err(|m| err(line_no, m))?),
                b"vt" => {
                    let mut it = rest.split_ascii_whitespace();
                    let u = parse_coord(it.next(), "vt", 1, 0).map_err(|m| err(line_no, m))?;
                    let v = match it.next() {
                        None => 0.0,
                        tok => parse_coord(tok, "vt", 2, 1).map_err(|m| err(line_no, m))?,
                    };
                    obj.uvs.push(Vec2::new(u, v));
                }
                _ => obj.read_face(rest, line_no, name)?,
            }
        }
        Ok(obj)
    }

    /// An `f` statement: its corners `v`, `v/vt`, `v//vn` or `v/vt/vn`, triangulated as a fan.
    fn read_face(&mut self, rest: &str, line_no: usize, name: &str) -> Result<()> {
        let err = |line: usize, message: String| line_error(name, line, message);
        let f = self.faces;
        self.faces += 1;
        self.face.clear();
        for (c, tok) in rest.split_ascii_whitespace().enumerate() {
            let mut parts = tok.split('/');
            let v_text = parts.next().unwrap_or_default();
            let vt_text = parts.next().unwrap_or_default();
            let vn_text = parts.next().unwrap_or_default();
            if v_text.is_empty() || parts.next().is_some() {
                return Err(err(
                    line_no,
                    format!(
                        "face {f} corner {c}: malformed corner '{tok}' (expected v, v/vt, v//vn or v/vt/vn)"
                    ),
                ));
            }
            let forward = &mut self.forward;
            let mut one = |text: &str, count: usize, stream: Stream| {
                if text.is_empty() {
                    return Ok(NONE);
                }
                let (index, check_later) = resolve(text, count, stream, f, c).map_err(|m| err(line_no, m))?;
                if check_later {
                    forward.push(Forward {
                        line: line_no,
                        face: f,
                        corner: c,
                        stream,
                        index: i64::from(index) + 1,
                    });
                }
                Ok::<u32, Error>(index)
            };
            let v = one(v_text, self.positions.len(), Stream::Position)?;
            let vt = one(vt_text, self.uvs.len(), Stream::Uv)?;
            let vn = one(vn_text, self.normals.len(), Stream::Normal)?;
            self.face.push(Corner { v, vt, vn });
        }
        let corners = &mut self.corners;
        push_fan(&self.face, |c| c.v, &mut self.report, |t| corners.extend_from_slice(&t));
        Ok(())
    }

    /// Indices beyond the elements defined when they were used, against the final counts.
    fn check_forward_indices(&self, name: &str) -> Result<()> {
        for fw in &self.forward {
            let count = match fw.stream {
                Stream::Position => self.positions.len(),
                Stream::Uv => self.uvs.len(),
                Stream::Normal => self.normals.len(),
            };
            if fw.index > count as i64 {
                return Err(line_error(
                    name,
                    fw.line,
                    out_of_range(fw.face, fw.corner, fw.stream, fw.index, count),
                ));
            }
        }
        Ok(())
    }

    /// The mesh: UVs and normals kept only if every corner has them; the file's vertex order
    /// when each position has a single (vt, vn) pair, otherwise one vertex per distinct
    /// corner in order of first use.
    fn into_mesh(mut self, name: &str) -> Result<(Mesh, LoadReport)> {
        let corners = &self.corners;
        let use_vt = corners.iter().all(|c| c.vt != NONE);
        let use_vn = corners.iter().all(|c| c.vn != NONE);
        if !use_vt && corners.iter().any(|c| c.vt != NONE) {
            self.report.dropped_attributes.push("uvs");
        }
        if !use_vn && corners.iter().any(|c| c.vn != NONE) {
            self.report.dropped_attributes.push("normals");
        }
        if !use_vt && !use_vn {
            let triangles = corners.chunks_exact(3).map(|t| [t[0].v, t[1].v, t[2].v]).collect();
            return Ok((Mesh::new(self.positions, triangles)?, self.report));
        }
        if !use_vt {
            self.uvs.clear();
        }
        if !use_vn {
            self.normals.clear();
        }

        let (assigned, consistent) = self.file_order(use_vt, use_vn, name)?;
        let (out_positions, out_uvs, out_normals, triangles) = if consistent {
            let n = self.positions.len();
            let mut out_uvs = Vec::with_capacity(if use_vt { n } else { 0 });
            let mut out_normals = Vec::with_capacity(if use_vn { n } else { 0 });
            for &(vt, vn) in assigned.iter().flatten() {
                if use_vt {
                    out_uvs.push(fetch(&self.uvs, vt, name)?);
                }
                if use_vn {
                    out_normals.push(fetch(&self.normals, vn, name)?);
                }
            }
            let triangles = self.corners.chunks_exact(3).map(|t| [t[0].v, t[1].v, t[2].v]).collect();
            (self.positions, out_uvs, out_normals, triangles)
        } else {
            drop(assigned);
            self.weld_corners(use_vt, use_vn, name)?
        };

        let mut mesh = Mesh::new(out_positions, triangles)?;
        if use_vt {
            mesh = mesh.with_uvs(out_uvs)?;
        }
        if use_vn {
            mesh = mesh.with_normals(out_normals)?;
        }
        Ok((mesh, self.report))
    }

    /// File order, if each position has a single (vt, vn) pair (no seams): the pair of each
    /// position, and whether that holds. Positions no face uses can keep their place only when
    /// every corner's vt and vn equal its v (then each unused position takes its own).
    #[allow(clippy::type_complexity)]
    fn file_order(&self, use_vt: bool, use_vn: bool, name: &str) -> Result<(Vec<Option<(u32, u32)>>, bool)> {
        let n = self.positions.len();
        let mut assigned: Vec<Option<(u32, u32)>> = vec![None; n];
        let mut consistent = true;
        let mut identity = true;
        for c in self.corners.iter().map(|c| masked(c, use_vt, use_vn)) {
            let Some(slot) = assigned.get_mut(c.v as usize) else {
                return Err(internal_error(name));
            };
            match slot {
                None => *slot = Some((c.vt, c.vn)),
                Some(pair) if *pair == (c.vt, c.vn) => {}
                Some(_) => {
                    consistent = false;
                    break;
                }
            }
            identity &= (!use_vt || c.vt == c.v) && (!use_vn || c.vn == c.v);
        }
        if consistent {
            for (i, slot) in assigned.iter_mut().enumerate() {
                if slot.is_none() {
                    let fits = (!use_vt || i < self.uvs.len()) && (!use_vn || i < self.normals.len());
                    match u32::try_from(i) {
                        Ok(i) if identity && fits && i != NONE => {
                            *slot = Some((if use_vt { i } else { NONE }, if use_vn { i } else { NONE }));
                        }
                        _ => {
                            consistent = false;
                            break;
                        }
                    }
                }
            }
        }
        Ok((assigned, consistent))
    }

    /// One vertex per distinct (v, vt, vn) corner, numbered in order of first use.
    #[allow(clippy::type_complexity)]
    fn weld_corners(
        &self,
        use_vt: bool,
        use_vn: bool,
        name: &str,
    ) -> Result<(Vec<Vec3>, Vec<Vec2>, Vec<Vec3>, Vec<[u32; 3]>)> {
        let corners = &self.corners;
        let mut map: HashMap<Corner, u32> = HashMap::with_capacity(corners.len() / 4);
        let mut out_positions = Vec::new();
        let mut out_uvs = Vec::new();
        let mut out_normals = Vec::new();
        let mut triangles = Vec::with_capacity(corners.len() / 3);
        for t in corners.chunks_exact(3) {
            let mut tri = [0u32; 3];
            for (slot, c) in tri.iter_mut().zip(t) {
                let key = masked(c, use_vt, use_vn);
                *slot = match map.get(&key) {
                    Some(&i) => i,
                    None => {
                        let i = u32::try_from(out_positions.len())
                            .map_err(|_| Error::TooLarge { what: "vertex", count: out_positions.len() })?;
                        out_positions.push(fetch(&self.positions, key.v, name)?);
                        if use_vt {
                            out_uvs.push(fetch(&self.uvs, key.vt, name)?);
                        }
                        if use_vn {
                            out_normals.push(fetch(&self.normals, key.vn, name)?);
                        }
                        map.insert(key, i);
                        i
                    }
                };
            }
            triangles.push(tri);
        }
        Ok((out_positions, out_uvs, out_normals, triangles))
    }
}

/// Writes `mesh` as OBJ: `v` lines, then `vt` and `vn` when present, then one `f` per triangle
/// (`f a b c`, `f a/a b/b c/c`, `f a//a ...` or `f a/a/a ...`; one index per vertex). Floats use
/// Rust's shortest round-trip formatting, so [`read_obj`] gives back bit-identical values.
pub fn write_obj(mesh: &Mesh, out: &mut impl Write) -> std::io::Result<()> {
    let mut buf: Vec<u8> = Vec::with_capacity(1 << 17);
    writeln!(buf, "# layermesh: {} vertices, {} triangles", mesh.vertex_count(), mesh.triangle_count())?;
    for p in mesh.positions() {
        writeln!(buf, "v {} {} {}", p.x, p.y, p.z)?;
        flush_if_full(&mut buf, out)?;
    }
    if let Some(uvs) = mesh.uvs() {
        for t in uvs {
            writeln!(buf, "vt {} {}", t.x, t.y)?;
            flush_if_full(&mut buf, out)?;
        }
    }
    if let Some(normals) = mesh.normals() {
        for n in normals {
            writeln!(buf, "vn {} {} {}", n.x, n.y, n.z)?;
            flush_if_full(&mut buf, out)?;
        }
    }
    let (has_uv, has_n) = (mesh.uvs().is_some(), mesh.normals().is_some());
    for t in mesh.triangles() {
        let [a, b, c] = t.map(|i| u64::from(i) + 1);
        match (has_uv, has_n) {
            (false, false) => writeln!(buf, "f {a} {b} {c}")?,
            (true, false) => writeln!(buf, "f {a}/{a} {b}/{b} {c}/{c}")?,
            (false, true) => writeln!(buf, "f {a}//{a} {b}//{b} {c}//{c}")?,
            (true, true) => writeln!(buf, "f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}")?,
        }
        flush_if_full(&mut buf, out)?;
    }
    out.write_all(&buf)
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::*;

    fn read(text: &str) -> Result<(Mesh, LoadReport)> {
        read_obj(text.as_bytes(), "t.obj")
    }

    fn parse_err(text: &str) -> (String, String) {
        match read(text) {
            Err(Error::Parse { path, location, message }) => {
                assert_eq!(path, "t.obj");
                (location, message)
            }
            other => panic!("expected a parse error, got {other:?}"),
        }
    }

    #[test]
    fn round_trip_all_attribute_combinations() {
        for (uv, n) in [(false, false), (true, false), (false, true), (true, true)] {
            let m = sample_mesh(uv, n);
            let mut buf = Vec::new();
            write_obj(&m, &mut buf).unwrap();
            let (back, report) = read_obj(&buf, "rt").unwrap();
            assert_bit_identical(&m, &back);
            assert_eq!(back.vertex_count(), 5, "unreferenced vertex kept");
            assert_eq!(report, LoadReport::default());
        }
        let text = {
            let mut buf = Vec::new();
            write_obj(&sample_mesh(true, true), &mut buf).unwrap();
            String::from_utf8(buf).unwrap()
        };
        assert!(text.contains("\nf 1/1/1 2/2/2 3/3/3\n"), "{text}");
        assert!(text.contains("\nv 0.33333334 25000000 -7.25\n"), "{text}");
    }

    #[test]
    fn plain_vertices_keep_file_order() {
        let text = "# comment\nmtllib a.mtl\no thing\nv 0 0 0 1\nv 1 0 0 0.5 0.5 0.5\r\nv 0 1 0\n\
                    v 9 9 9\nv 0 0 1\ng grp\nusemtl m\ns off\nf 5 1 3\nl 1 2\np 4\n";
        let (m, r) = read(text).unwrap();
        assert_eq!(m.vertex_count(), 5);
        assert_eq!(m.positions()[1], Vec3::new(1.0, 0.0, 0.0));
        assert_eq!(m.positions()[3], Vec3::new(9.0, 9.0, 9.0));
        assert_eq!(m.triangles(), &[[4, 0, 2]]);
        assert_eq!(r, LoadReport::default());
    }

    #[test]
    fn polygons_negative_indices_and_degenerates() {
        let text = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\n\
                    f 1 2 3 4\n\
                    f -4 -3 -1\n\
                    f 1 2 3 4 5\n\
                    f 1 1 2\n\
                    f 1 2\n\
                    f 1 2 2 3\n";
        let (m, r) = read(text).unwrap();
        assert_eq!(
            m.triangles(),
            &[[0, 1, 2], [0, 2, 3], [1, 2, 4], [0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 1, 2]]
        );
        assert_eq!(r.triangulated_polygons, 3);
        // f 1 1 2 (1) and the (1,2,2) fan triangle of f 1 2 2 3.
        assert_eq!(r.dropped_triangles, 2);
        assert_eq!(r.dropped_faces, 1);
        // Negative indices are relative to the vertices defined so far.
        let (m, _) = read("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 5 5 5\nf -1 -3 -2\n").unwrap();
        assert_eq!(m.triangles(), &[[0, 1, 2], [3, 1, 2]]);
        // Forward references are allowed when the vertex appears later.
        let (m, _) = read("f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n").unwrap();
        assert_eq!(m.triangles(), &[[0, 1, 2]]);
    }

    #[test]
    fn attribute_triples_are_split() {
        // Two triangles share edge 2-3 in position but with different vt on vertex 3 (a seam).
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n\
                    vt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\nvt 0.5 0.5\n\
                    vn 0 0 1\n\
                    f 1/1/1 2/2/1 3/3/1\n\
                    f 2/2/1 4/4/1 3/5/1\n";
        let (m, r) = read(text).unwrap();
        assert_eq!(r, LoadReport::default());
        assert_eq!(m.vertex_count(), 5);
        assert_eq!(m.triangles(), &[[0, 1, 2], [1, 3, 4]]);
        assert_eq!(m.positions()[4], Vec3::new(0.0, 1.0, 0.0));
        assert_eq!(m.positions()[3], Vec3::new(1.0, 1.0, 0.0));
        assert_eq!(
            m.uvs().unwrap(),
            &[
                Vec2::new(0.0, 0.0),
                Vec2::new(1.0, 0.0),
                Vec2::new(0.0, 1.0),
                Vec2::new(1.0, 1.0),
                Vec2::new(0.5, 0.5)
            ]
        );
        assert_eq!(m.normals().unwrap(), &[Vec3::Z; 5]);

        // v//vn with a per-position consistent (but permuted) normal: file order is kept.
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 1 0 0\nvn 0 1 0\nvn 0 0 1\n\
                    f 1//3 2//1 3//2\n";
        let (m, _) = read(text).unwrap();
        assert_eq!(m.triangles(), &[[0, 1, 2]]);
        assert_eq!(m.normals().unwrap(), &[Vec3::Z, Vec3::X, Vec3::Y]);
        assert!(m.uvs().is_none());

        // Consistent but not identity, with an unreferenced vertex: split by first appearance.
        let text = "v 9 9 9\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 2/1 3/2 4/3\n";
        let (m, _) = read(text).unwrap();
        assert_eq!(m.vertex_count(), 3);
        assert_eq!(m.positions()[0], Vec3::ZERO);
        assert_eq!(m.uvs().unwrap()[2], Vec2::new(0.0, 1.0));

        // Mixed: only some corners have vt -> uvs dropped, file order kept.
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 0 1\n\
                    f 1/1 2/2 3/3\nf 2 4 3\n";
        let (m, r) = read(text).unwrap();
        assert!(m.uvs().is_none());
        assert_eq!(r.dropped_attributes, vec!["uvs"]);
        assert_eq!(m.triangles(), &[[0, 1, 2], [1, 3, 2]]);
        // vt with a single value: v defaults to 0.
        let (m, _) = read("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0.25\nf 1/1 2/1 3/1\n").unwrap();
        assert_eq!(m.uvs().unwrap()[1], Vec2::new(0.25, 0.0));
    }

    #[test]
    fn malformed_inputs() {
        let (loc, msg) = parse_err("v 0 0 0\nv 1 0 0\nv 0 1.0.0 0\nf 1 2 3\n");
        assert_eq!(loc, "line 3");
        assert_eq!(msg, "invalid number '1.0.0' in 'v' statement");
        let (loc, msg) = parse_err("v 0 0 0\nv 1 0\n");
        assert_eq!((loc.as_str(), msg.as_str()), ("line 2", "'v' needs 3 numbers, found 2"));
        let (loc, msg) = parse_err("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 7\n");
        assert_eq!(loc, "line 5");
        assert_eq!(msg, "face 1 corner 2: vertex index 7 is out of range (3 vertices defined)");
        let (loc, msg) = parse_err("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 -4 3\n");
        assert_eq!(loc, "line 4");
        assert!(msg.contains("relative vertex index -4"), "{msg}");
        let (loc, msg) = parse_err("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/1 2/1 3/1\n");
        assert_eq!(loc, "line 4");
        assert!(msg.contains("texture coordinate index 1 is out of range"), "{msg}");
        let (loc, msg) = parse_err("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 0 3\n");
        assert_eq!(loc, "line 4");
        assert!(msg.contains("index 0 is invalid"), "{msg}");
        let (loc, msg) = parse_err("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2/x 3\n");
        assert_eq!(loc, "line 4");
        assert!(msg.contains("invalid texture coordinate index 'x'"), "{msg}");
        let (loc, _) = parse_err("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2/1/1/1 3\n");
        assert_eq!(loc, "line 4");
        let (loc, _) = parse_err("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 99999999999999999999 3\n");
        assert_eq!(loc, "line 4");
        let (loc, msg) = parse_err("v 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n");
        assert_eq!(loc, "line 2");
        assert!(msg.contains("not finite"), "{msg}");
        let (loc, _) = parse_err("v 0 0 0\nv 1e39 0 0\nv 0 1 0\nf 1 2 3\n");
        assert_eq!(loc, "line 2");
        let (loc, _) = parse_err("v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 inf 0\nf 1 2 3\n");
        assert_eq!(loc, "line 4");
        // Forward reference never satisfied: reported at the face's line.
        let (loc, msg) = parse_err("f 1 2 4\nv 0 0 0\nv 1 0 0\nv 0 1 0\n");
        assert_eq!(loc, "line 1");
        assert!(msg.contains("vertex index 4 is out of range (3 vertices defined)"), "{msg}");
        // Empty meshes.
        let (loc, msg) = parse_err("v 0 0 0\nv 1 0 0\nv 0 1 0\n");
        assert_eq!(loc, "end of file");
        assert!(msg.starts_with("no usable triangles (3 vertices, 0 faces"), "{msg}");
        let (loc, _) = parse_err("");
        assert_eq!(loc, "end of file");
        let (loc, msg) = parse_err("v 0 0 0\nv 1 0 0\nf 1 2 1\n");
        assert_eq!(loc, "end of file");
        assert!(msg.ends_with("1 dropped triangles)"), "{msg}");
        let (loc, _) = parse_err("v 0 0 0\nv 1 \u{0}\u{ff}\n");
        assert_eq!(loc, "line 2");
        assert!(read_obj(b"v 0 0 0\nv 1 \xff 0\n", "t.obj").is_err());
    }

    #[test]
    fn fuzz_never_panics() {
        let mut buf = Vec::new();
        write_obj(&sample_mesh(true, true), &mut buf).unwrap();
        buf.extend_from_slice(b"f -1/-2/-3 1/1/1 2/2/2 3/3/3\n");
        for len in 0..=buf.len() {
            let _ = read_obj(&buf[..len], "fuzz");
        }
        let mut rng = Rng(0x1234_5678_9abc_def1);
        let alphabet = b"0123456789 /-.\nvtnfe#+\r\x00\xffx";
        for _ in 0..3000 {
            let mut m = buf.clone();
            for _ in 0..1 + rng.below(4) {
                let pos = rng.below(m.len());
                m[pos] = if rng.below(2) == 0 {
                    alphabet[rng.below(alphabet.len())]
                } else {
                    m[pos] ^ (1 << rng.below(8))
                };
            }
            let _ = read_obj(&m, "fuzz");
        }
    }
}
