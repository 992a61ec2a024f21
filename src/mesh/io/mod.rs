//! Mesh file formats: Wavefront OBJ, PLY (ASCII, binary little- and big-endian) and glTF 2.0
//! (`.gltf` JSON and `.glb` binary; read only).
//!
//! [`load`] picks the format from the file extension (`.obj`, `.ply`, `.gltf`, `.glb`, any
//! case), [`save`] likewise (`.obj`, `.ply`; glTF files cannot be written yet and give
//! [`Error::Unsupported`]); [`save_as`] takes the format explicitly. [`read_obj`], [`read_ply`],
//! [`read_gltf`], [`write_obj`] and [`write_ply`] work in memory. `load` reads a `.gltf` file's
//! external buffers from the file's directory. (Skinned, animated `.glb` files are written by
//! [`crate::skin::write_glb`].)
//!
//! glTF files give one mesh: the triangle primitives of the default scene, placed by the node
//! hierarchy (skinned meshes in their bind pose, the skin not applied), with TEXCOORD_0 as the
//! uvs, v flipped to layermesh's v-up convention (v' = 1 - v), and NORMAL as the normals
//! (transformed by the inverse transpose); see [`read_gltf`].
//!
//! Readers never panic and never allocate more than the input could hold. Problems in the file
//! are reported as [`Error::Parse`] with a `location`:
//! - OBJ and ASCII PLY data: `"line N"` (1-based, counting the whole file);
//! - the PLY header: `"header line N"` (or `"header"` for something missing altogether);
//! - binary PLY data: `"element NAME I"` (the element instance, counting from 0; truncation
//!   messages also give the byte offset);
//! - the GLB container: `"byte N"` (the offset of the header field or chunk at fault);
//! - glTF JSON: `"JSON"` (syntax), or the element at fault, as glTF names it: `"asset"`,
//!   `"scene"`, `"scenes[0]"`, `"nodes[4]"`, `"meshes[0].primitives[1]"`, `"accessors[3]"`,
//!   `"bufferViews[2]"`, `"buffers[0]"`;
//! - whole-file problems (no usable triangle): `"end of file"`.
//!
//! Valid glTF that this reader cannot use (sparse accessors, compressed geometry, external
//! buffers without a directory, ...) is reported as [`Error::Unsupported`].
//!
//! Faces and face corners in messages are numbered from 0. Polygons are fan-triangulated
//! (corner 0 with each following pair). A triangle that repeats a vertex is dropped and counted
//! in [`LoadReport::dropped_triangles`]; a face with fewer than three corners is dropped and
//! counted in [`LoadReport::dropped_faces`]. Writers use Rust's shortest round-trip float
//! formatting (text formats) or raw IEEE bits (binary), so write-then-read is bit-exact.

pub(crate) mod gltf;
mod obj;
mod ply;

use std::io::Write;
use std::path::Path;
#[cfg(test)]
use std::path::PathBuf;

use super::Mesh;
use crate::error::{Error, Result};

pub use gltf::read_gltf;
pub use obj::{read_obj, write_obj};
pub use ply::{read_ply, write_ply};

/// A mesh file format (for [`save_as`], [`write_ply`] and [`LoadReport::format`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Format {
    /// Wavefront OBJ (text).
    #[default]
    Obj,
    /// PLY, `format ascii 1.0`.
    PlyAscii,
    /// PLY, `format binary_little_endian 1.0` (what [`save`] writes for `.ply`).
    PlyBinaryLittleEndian,
    /// PLY, `format binary_big_endian 1.0`.
    PlyBinaryBigEndian,
    /// glTF 2.0 JSON (`.gltf`); read only: [`save_as`] gives [`Error::Unsupported`].
    Gltf,
    /// glTF 2.0 binary container (`.glb`); read only: [`save_as`] gives [`Error::Unsupported`].
    Glb,
}

/// What a loader did beyond producing the mesh.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoadReport {
    /// Triangles dropped because they repeat a vertex (degenerate faces, fan triangles of a
    /// polygon with a repeated corner, degenerate joins in PLY triangle strips).
    pub dropped_triangles: usize,
    /// Polygons with more than three corners (and glTF TRIANGLE_FAN primitives with more than
    /// three vertices), fan-triangulated.
    pub triangulated_polygons: usize,
    /// Faces with fewer than three corners (dropped; not counted in `dropped_triangles`),
    /// including glTF triangle fans of fewer than three vertices.
    pub dropped_faces: usize,
    /// Triangle strips read: PLY runs between `-1` restarts in element `tristrips`, and glTF
    /// TRIANGLE_STRIP primitives (one per primitive instance).
    pub strips_read: usize,
    /// Attributes present on some but not all face corners (OBJ `vt`/`vn`), only partly
    /// declared (a PLY vertex with `nx` but no `nz`) or on some but not all glTF triangle
    /// primitives (TEXCOORD_0, NORMAL), and therefore not attached: `"uvs"`, `"normals"`.
    pub dropped_attributes: Vec<&'static str>,
    /// glTF primitives not read because they are points or lines (modes 0-3), counted once
    /// per node that draws them.
    pub skipped_primitives: usize,
    /// The format the data was read as (the default, `Obj`, only in a hand-made report).
    pub format: Format,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Kind {
    Obj,
    Ply,
    /// `.gltf` or `.glb` (the reader tells them apart by content).
    Gltf,
}

fn kind_of(path: &Path) -> Option<Kind> {
    let ext = path.extension()?.to_str()?;
    if ext.eq_ignore_ascii_case("obj") {
        Some(Kind::Obj)
    } else if ext.eq_ignore_ascii_case("ply") {
        Some(Kind::Ply)
    } else if ext.eq_ignore_ascii_case("gltf") || ext.eq_ignore_ascii_case("glb") {
        Some(Kind::Gltf)
    } else {
        None
    }
}

fn unsupported_extension(path: &Path, expected: &str) -> Error {
    let ext = match path.extension() {
        Some(e) => format!("extension '.{}'", e.to_string_lossy()),
        None => "no extension".to_string(),
    };
    Error::Unsupported(format!("{}: unsupported mesh file ({ext}); expected {expected}", path.display()))
}

fn gltf_not_writable(path: &Path) -> Error {
    Error::Unsupported(format!(
        "{}: writing glTF (.gltf, .glb) is not supported yet; save as .obj or .ply",
        path.display()
    ))
}

/// Reads a mesh file; the format comes from the extension (`.obj`, `.ply`, `.gltf` or `.glb`,
/// any case). A `.gltf` file's external buffers are read relative to its directory.
pub fn load(path: &Path) -> Result<(Mesh, LoadReport)> {
    let kind = kind_of(path).ok_or_else(|| unsupported_extension(path, ".obj, .ply, .gltf or .glb"))?;
    let name = path.display().to_string();
    let bytes = crate::files::read(path)?;
    match kind {
        Kind::Obj => read_obj(&bytes, &name),
        Kind::Ply => read_ply(&bytes, &name),
        Kind::Gltf => read_gltf(&bytes, &name, Some(path.parent().unwrap_or(Path::new("")))),
    }
}

/// Writes a mesh file; the format comes from the extension: `.obj` writes OBJ, `.ply` writes
/// binary little-endian PLY. `.gltf` and `.glb` give [`Error::Unsupported`] (not written yet).
pub fn save(mesh: &Mesh, path: &Path) -> Result<()> {
    let format = match kind_of(path) {
        Some(Kind::Obj) => Format::Obj,
        Some(Kind::Ply) => Format::PlyBinaryLittleEndian,
        Some(Kind::Gltf) => return Err(gltf_not_writable(path)),
        None => return Err(unsupported_extension(path, ".obj or .ply")),
    };
    save_as(mesh, path, format)
}

/// Writes a mesh file in the given format, whatever the extension. On a write error the
/// partial file is removed. [`Format::Gltf`] and [`Format::Glb`] give [`Error::Unsupported`]
/// (nothing is created).
pub fn save_as(mesh: &Mesh, path: &Path, format: Format) -> Result<()> {
    if matches!(format, Format::Gltf | Format::Glb) {
        return Err(gltf_not_writable(path));
    }
    crate::files::write_atomic_with(path, |out| match format {
        Format::Obj => write_obj(mesh, out),
        _ => write_ply(mesh, format, out),
    })
}

fn parse_error(path: &str, location: impl Into<String>, message: impl Into<String>) -> Error {
    Error::Parse { path: path.to_string(), location: location.into(), message: message.into() }
}

/// Appends the fan triangulation of one face to `triangles`, updating the report counters.
/// `key` gives the vertex identity used to detect degenerate triangles.
fn push_fan<C: Copy>(
    corners: &[C],
    key: impl Fn(C) -> u32,
    report: &mut LoadReport,
    mut push: impl FnMut([C; 3]),
) {
    let n = corners.len();
    if n < 3 {
        report.dropped_faces += 1;
        return;
    }
    if n > 3 {
        report.triangulated_polygons += 1;
    }
    if let Some((&first, rest)) = corners.split_first() {
        for pair in rest.windows(2) {
            let tri = [first, pair[0], pair[1]];
            let (a, b, c) = (key(tri[0]), key(tri[1]), key(tri[2]));
            if a == b || b == c || a == c {
                report.dropped_triangles += 1;
            } else {
                push(tri);
            }
        }
    }
}

/// Buffered output: appends to `buf` and hands full chunks to `out`.
fn flush_if_full(buf: &mut Vec<u8>, out: &mut impl Write) -> std::io::Result<()> {
    if buf.len() >= (1 << 16) {
        out.write_all(buf)?;
        buf.clear();
    }
    Ok(())
}

/// The developer test-data directory ([`crate::test_fixtures::data_dir`]).
#[cfg(test)]
pub(crate) use crate::test_fixtures::data_dir as test_data_dir;

#[cfg(test)]
pub(crate) mod test_util {
    use glam::{Vec2, Vec3};

    use crate::mesh::Mesh;

    /// A small mesh with awkward floats, a quad split in two and an unreferenced vertex.
    pub fn sample_mesh(uvs: bool, normals: bool) -> Mesh {
        let p = vec![
            Vec3::new(0.1, -0.0, 1e-30),
            Vec3::new(1.0 / 3.0, 2.5e7, -7.25),
            Vec3::new(f32::MAX, f32::MIN_POSITIVE, 0.3),
            Vec3::new(-1.0e-42, 123456.79, -0.000123),
            Vec3::new(5.0, 6.0, 7.0), // unreferenced
        ];
        let t = vec![[0, 1, 2], [0, 2, 3], [3, 2, 1]];
        let mut m = Mesh::new(p, t).unwrap();
        if uvs {
            m = m
                .with_uvs(vec![
                    Vec2::new(0.0, 1.0),
                    Vec2::new(0.7, 0.1),
                    Vec2::new(1.0 / 7.0, -2.0),
                    Vec2::new(3.4e-39, 0.5),
                    Vec2::new(0.25, 0.75),
                ])
                .unwrap();
        }
        if normals {
            m = m
                .with_normals(vec![
                    Vec3::new(0.0, 0.0, 1.0),
                    Vec3::new(0.6, 0.8, 0.0),
                    Vec3::new(-0.57735026, 0.57735026, 0.57735026),
                    Vec3::new(0.1, 0.2, 0.3),
                    Vec3::new(1.0, 0.0, -0.0),
                ])
                .unwrap();
        }
        m
    }

    pub fn bits3(v: &[Vec3]) -> Vec<[u32; 3]> {
        v.iter().map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]).collect()
    }

    pub fn bits2(v: &[Vec2]) -> Vec<[u32; 2]> {
        v.iter().map(|p| [p.x.to_bits(), p.y.to_bits()]).collect()
    }

    /// Asserts that two meshes are bit-identical (positions, triangles, uvs, normals).
    pub fn assert_bit_identical(a: &Mesh, b: &Mesh) {
        assert_eq!(bits3(a.positions()), bits3(b.positions()));
        assert_eq!(a.triangles(), b.triangles());
        assert_eq!(a.uvs().map(bits2), b.uvs().map(bits2));
        assert_eq!(a.normals().map(bits3), b.normals().map(bits3));
    }

    /// A tiny deterministic PRNG (xorshift64*) for the fuzz loops.
    pub struct Rng(pub u64);
    impl Rng {
        pub fn next_u64(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
        }
        pub fn below(&mut self, n: usize) -> usize {
            (self.next_u64() % n.max(1) as u64) as usize
        }
    }
}

#[cfg(test)]
mod tests {
    use std::time::Instant;

    use super::test_util::*;
    use super::*;

    fn temp_path(file: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("layermesh-io-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(file)
    }

    #[test]
    fn save_and_load_by_extension() {
        let m = sample_mesh(true, true);
        for file in ["a.obj", "b.PLY", "c.Obj"] {
            let path = temp_path(file);
            save(&m, &path).unwrap();
            let (back, report) = load(&path).unwrap();
            assert_bit_identical(&m, &back);
            let expected = if file.ends_with("obj") || file.ends_with("Obj") {
                Format::Obj
            } else {
                Format::PlyBinaryLittleEndian
            };
            assert_eq!(report.format, expected);
            assert_eq!(report.dropped_triangles, 0);
            std::fs::remove_file(&path).unwrap();
        }
        // .ply from save() is binary little-endian.
        let path = temp_path("d.ply");
        save(&m, &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
        // save_as honours the format, whatever the extension.
        for format in [Format::Obj, Format::PlyAscii, Format::PlyBinaryBigEndian] {
            let path = temp_path("e.ply");
            save_as(&m, &path, format).unwrap();
            let bytes = std::fs::read(&path).unwrap();
            let back = if format == Format::Obj {
                read_obj(&bytes, "e").unwrap()
            } else {
                read_ply(&bytes, "e").unwrap()
            };
            assert_eq!(back.1.format, format);
            assert_bit_identical(&m, &back.0);
        }
    }

    #[test]
    fn extensions_and_io_errors() {
        let m = sample_mesh(false, false);
        for file in ["x.stl", "x", "x.obj.gz"] {
            let path = temp_path(file);
            assert!(matches!(save(&m, &path), Err(Error::Unsupported(_))), "{file}");
            assert!(matches!(load(&path), Err(Error::Unsupported(_))), "{file}");
        }
        let missing = temp_path("does-not-exist.ply");
        match load(&missing) {
            Err(Error::Io { path, message }) => {
                assert_eq!(path, missing.display().to_string());
                assert!(message.starts_with("cannot read file"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        let bad_dir = temp_path("no-such-dir").join("x.obj");
        assert!(matches!(save(&m, &bad_dir), Err(Error::Io { .. })));
    }

    #[test]
    fn push_fan_counts() {
        let mut r = LoadReport::default();
        let mut out = Vec::new();
        push_fan(&[0u32, 1, 2, 3, 3], |c| c, &mut r, |t| out.push(t));
        assert_eq!(out, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!((r.dropped_triangles, r.triangulated_polygons, r.dropped_faces), (1, 1, 0));
        push_fan(&[0u32, 1], |c| c, &mut r, |t| out.push(t));
        push_fan(&[], |c: u32| c, &mut r, |t| out.push(t));
        assert_eq!(r.dropped_faces, 2);
        assert_eq!(out.len(), 2);
    }

    /// The developer data files load with exactly the documented counts.
    #[test]
    fn real_data_files() {
        let Some(dir) = test_data_dir() else { return };
        let cases: [(&str, usize, usize, bool, Format); 4] = [
            ("horse.ply", 48_485, 96_966, true, Format::PlyBinaryLittleEndian),
            ("bun_zipper.ply", 35_947, 69_451, false, Format::PlyAscii),
            ("nefertiti-lowres.obj", 35_002, 70_000, false, Format::Obj),
            ("smpl_human_man.obj", 6_890, 13_776, false, Format::Obj),
        ];
        for (file, v, t, normals, format) in cases {
            let path = dir.join(file);
            let start = Instant::now();
            let (mesh, report) = load(&path).unwrap_or_else(|e| panic!("{file}: {e}"));
            let elapsed = start.elapsed();
            eprintln!("{file}: {v} vertices, {t} triangles, loaded in {elapsed:.2?}");
            assert_eq!(mesh.vertex_count(), v, "{file}");
            assert_eq!(mesh.triangle_count(), t, "{file}");
            assert_eq!(mesh.normals().is_some(), normals, "{file}");
            assert!(mesh.uvs().is_none(), "{file}");
            assert_eq!(
                report,
                LoadReport { format, ..LoadReport::default() },
                "{file}: nothing dropped or triangulated"
            );
            // Diagonals from the data README.
            let diag = mesh.bbox_diagonal();
            let expected = match file {
                "horse.ply" => 0.2530,
                "bun_zipper.ply" => 0.2502,
                "nefertiti-lowres.obj" => 658.15,
                _ => 2.584,
            };
            assert!((diag / expected - 1.0).abs() < 1e-3, "{file}: diagonal {diag}");
            // Every format round-trips the real mesh exactly.
            for out_format in [Format::Obj, Format::PlyAscii, Format::PlyBinaryBigEndian] {
                let mut buf = Vec::new();
                let back = if out_format == Format::Obj {
                    write_obj(&mesh, &mut buf).unwrap();
                    read_obj(&buf, file).unwrap().0
                } else {
                    write_ply(&mesh, out_format, &mut buf).unwrap();
                    read_ply(&buf, file).unwrap().0
                };
                assert_bit_identical(&mesh, &back);
            }
        }
        // First vertex / face of the bunny, as written in the file.
        let (bunny, _) = load(&dir.join("bun_zipper.ply")).unwrap();
        assert_eq!(bunny.positions()[0], glam::Vec3::new(-0.0378297, 0.12794, 0.00447467));
        let (man, _) = load(&dir.join("smpl_human_man.obj")).unwrap();
        assert_eq!(man.triangles()[0], [0, 1, 2]);
        assert_eq!(man.triangles()[1], [2, 1, 3]);
    }
}
