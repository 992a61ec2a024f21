//! LmMesh: creation, queries, copies, files, topology, welding.

use std::ffi::c_char;

use glam::Vec3;

use super::args::{
    copy_out, read_path, read_positions_screened, read_triangles_screened, read_vec2s, read_vec3s,
    require_aligned, require_capacity, require_out, write_out,
};
use super::guard::{entry, infallible};
use super::handle;
use super::options::{Versioned, report_size, write_report};
use super::status::{FfiError, LmStatus};
use crate::mesh::{Mesh, io, topology};

/// An immutable triangle mesh (f32 positions, u32 triangles, optional UVs and normals).
/// Opaque; create with lm_mesh_create / lm_mesh_load, free with lm_mesh_destroy.
/// Thread-safe: may be used from many threads at once.
pub struct LmMesh {
    pub(crate) mesh: Mesh,
}

const _: fn() = || {
    fn send_sync<T: Send + Sync>() {}
    send_sync::<LmMesh>();
};

/// Topology of a mesh (see lm_mesh_topology). Counts are over the mesh as stored.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmTopologyReport {
    /// Set to sizeof(LmTopologyReport) before the call.
    pub size: u32,
    pub reserved0: u32,
    pub vertices: u64,
    pub triangles: u64,
    /// Vertices no triangle references.
    pub unreferenced_vertices: u64,
    /// Undirected edges.
    pub edges: u64,
    /// Edges used by exactly one triangle.
    pub boundary_edges: u64,
    /// Connected components of the boundary-edge graph (holes).
    pub boundary_loops: u64,
    /// Edges used by more than two triangles.
    pub non_manifold_edges: u64,
    /// Vertices whose triangles form more than one fan.
    pub non_manifold_vertices: u64,
    /// Manifold edges traversed in the same direction by both triangles.
    pub inconsistent_edges: u64,
    /// Triangles with area <= 1e-14 * diagonal^2.
    pub zero_area_triangles: u64,
    /// Triangles repeating another's vertex set.
    pub duplicate_triangles: u64,
    /// Connected components (through shared vertices).
    pub components: u64,
    /// Components without boundary edges.
    pub closed_components: u64,
    /// V - E + F over referenced vertices.
    pub euler_characteristic: i64,
    /// Sum of the components' genera (2 - chi - boundary_loops) / 2; -1 when some component is
    /// non-manifold or non-orientable.
    pub genus: i64,
    /// 1 if every component can be oriented consistently.
    pub orientable: u32,
    /// 1 if every manifold edge is traversed in opposite directions by its triangles.
    pub consistently_oriented: u32,
    pub bbox_min: [f64; 3],
    pub bbox_max: [f64; 3],
    /// Bounding-box diagonal length.
    pub diagonal: f64,
    /// Total surface area.
    pub area: f64,
}

unsafe impl Versioned for LmTopologyReport {
    const MIN_SIZE: usize = std::mem::size_of::<LmTopologyReport>();
}

/// What a file loader did beyond building the mesh (see lm_mesh_load_with_report).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmLoadReport {
    /// Set to sizeof(LmLoadReport) before the call.
    pub size: u32,
    pub reserved0: u32,
    /// Triangles dropped because they repeat a vertex or have fewer than 3 corners
    /// (e.g. PLY strip restarts).
    pub dropped_triangles: u64,
    /// Polygons with more than 3 corners, fan-triangulated.
    pub triangulated_polygons: u64,
}

unsafe impl Versioned for LmLoadReport {
    const MIN_SIZE: usize = std::mem::size_of::<LmLoadReport>();
}

/// What lm_mesh_weld did.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct LmWeldReport {
    /// Set to sizeof(LmWeldReport) before the call.
    pub size: u32,
    pub reserved0: u32,
    /// Vertices merged into another.
    pub merged_vertices: u64,
    /// Triangles dropped because two corners merged.
    pub dropped_triangles: u64,
}

unsafe impl Versioned for LmWeldReport {
    const MIN_SIZE: usize = std::mem::size_of::<LmWeldReport>();
}

fn give(out: *mut *mut LmMesh, mesh: Mesh) {
    // SAFETY: `out` checked non-NULL by the caller before the work.
    unsafe { write_out(out, handle::into_raw(LmMesh { mesh })) };
}

/// Creates a mesh from positions and triangles, validating it.
///
/// - `positions`: `vertex_count` float3 records, `position_stride_bytes` apart (0 = packed,
///   else a multiple of 4 that is >= 12); 4-byte aligned; copied.
/// - `triangles`: `3 * triangle_count` vertex indices; copied.
/// - `out_mesh`: receives a new handle on success (free with lm_mesh_destroy); untouched on
///   failure.
///
/// Returns LM_STATUS_OK; LM_STATUS_NULL_ARGUMENT (a NULL pointer, named in the message);
/// LM_STATUS_INVALID_ARGUMENT (bad stride, misaligned pointer, count above 2^32-1, NaN/Inf
/// coordinate: "positions[7].y is not finite"); LM_STATUS_INVALID_MESH (no vertices or
/// triangles, an index out of range: "triangles[12] corner 2 references vertex 9001,
/// vertex_count is 8000", a triangle repeating a vertex); LM_STATUS_OUT_OF_MEMORY;
/// LM_STATUS_INTERNAL. Zero-area and duplicate triangles and unreferenced vertices are
/// accepted (see lm_mesh_topology). Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_create(
    positions: *const f32,
    vertex_count: usize,
    position_stride_bytes: usize,
    triangles: *const u32,
    triangle_count: usize,
    out_mesh: *mut *mut LmMesh,
) -> LmStatus {
    entry("lm_mesh_create", || {
        require_out(out_mesh, "out_mesh")?;
        // One pass over each input: every block is validated as it is copied (args.rs).
        let (p, p_ok) =
            unsafe { read_positions_screened(positions, vertex_count, position_stride_bytes, "positions")? };
        let (t, t_ok) =
            unsafe { read_triangles_screened(triangles, triangle_count, "triangles", vertex_count)? };
        give(out_mesh, Mesh::from_screened_parts(p, t, p_ok && t_ok)?);
        Ok(())
    })
}

/// As lm_mesh_create, with optional per-vertex UVs (float2) and normals (float3).
///
/// - `uvs`: NULL for none, else `vertex_count` float2 records `uv_stride_bytes` apart (0 = packed).
/// - `normals`: NULL for none, else `vertex_count` float3 records (stored as given).
///
/// Returns as lm_mesh_create; a NaN/Inf UV or normal is LM_STATUS_INVALID_ARGUMENT. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_create_with_attributes(
    positions: *const f32,
    vertex_count: usize,
    position_stride_bytes: usize,
    uvs: *const f32,
    uv_stride_bytes: usize,
    normals: *const f32,
    normal_stride_bytes: usize,
    triangles: *const u32,
    triangle_count: usize,
    out_mesh: *mut *mut LmMesh,
) -> LmStatus {
    entry("lm_mesh_create_with_attributes", || {
        require_out(out_mesh, "out_mesh")?;
        // One pass over each input: every block is validated as it is copied (args.rs).
        let (p, p_ok) =
            unsafe { read_positions_screened(positions, vertex_count, position_stride_bytes, "positions")? };
        let (t, t_ok) =
            unsafe { read_triangles_screened(triangles, triangle_count, "triangles", vertex_count)? };
        let mut mesh = Mesh::from_screened_parts(p, t, p_ok && t_ok)?;
        if !uvs.is_null() {
            mesh = mesh.with_uvs(unsafe { read_vec2s(uvs, vertex_count, uv_stride_bytes, "uvs")? })?;
        }
        if !normals.is_null() {
            mesh = mesh.with_normals(unsafe {
                read_vec3s(normals, vertex_count, normal_stride_bytes, "normals")?
            })?;
        }
        give(out_mesh, mesh);
        Ok(())
    })
}

/// Releases a mesh. NULL is a no-op. Must not be called twice on the same handle, nor while
/// another thread uses it. Handles built from this mesh stay valid.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_destroy(mesh: *mut LmMesh) {
    infallible((), || unsafe { handle::destroy(mesh) })
}

/// Number of vertices (0 for NULL). Thread-safe.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_vertex_count(mesh: *const LmMesh) -> usize {
    infallible(0, || unsafe { mesh.as_ref() }.map_or(0, |m| m.mesh.vertex_count()))
}

/// Number of triangles (0 for NULL). Thread-safe.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_triangle_count(mesh: *const LmMesh) -> usize {
    infallible(0, || unsafe { mesh.as_ref() }.map_or(0, |m| m.mesh.triangle_count()))
}

/// 1 if the mesh carries per-vertex UVs, else 0 (also for NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_has_uvs(mesh: *const LmMesh) -> u32 {
    infallible(0, || unsafe { mesh.as_ref() }.map_or(0, |m| u32::from(m.mesh.uvs().is_some())))
}

/// 1 if the mesh carries stored per-vertex normals (from a file or
/// lm_mesh_create_with_attributes), else 0 (also for NULL).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_has_normals(mesh: *const LmMesh) -> u32 {
    infallible(0, || unsafe { mesh.as_ref() }.map_or(0, |m| u32::from(m.mesh.normals().is_some())))
}

unsafe fn copy_floats(out: *mut f32, capacity: usize, values: &[f32]) -> Result<(), FfiError> {
    require_out(out, "out")?;
    require_aligned(out, "out")?;
    require_capacity(capacity, values.len(), "out", "floats")?;
    unsafe { copy_out(out, values) };
    Ok(())
}

fn flat3(v: &[Vec3]) -> &[f32] {
    // Vec3 is three packed f32 (glam's scalar Vec3, size 12, align 4).
    const _: () = assert!(std::mem::size_of::<Vec3>() == 12 && std::mem::align_of::<Vec3>() == 4);
    // SAFETY: Vec3 is repr(C) { x, y, z: f32 }.
    unsafe { std::slice::from_raw_parts(v.as_ptr() as *const f32, v.len() * 3) }
}

/// Copies the positions, packed xyz, into `out` (capacity in floats, >= 3 * vertex_count).
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (out misaligned), _BUFFER_TOO_SMALL
/// (nothing written), _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_copy_positions(
    mesh: *const LmMesh,
    out: *mut f32,
    out_capacity_floats: usize,
) -> LmStatus {
    entry("lm_mesh_copy_positions", || {
        let m = unsafe { handle::borrow(mesh, "mesh")? };
        unsafe { copy_floats(out, out_capacity_floats, flat3(m.mesh.positions())) }
    })
}

/// Copies the triangles' vertex indices into `out` (capacity in uint32 values, >= 3 *
/// triangle_count).
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (out misaligned), _BUFFER_TOO_SMALL
/// (nothing written), _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_copy_triangles(
    mesh: *const LmMesh,
    out: *mut u32,
    out_capacity: usize,
) -> LmStatus {
    entry("lm_mesh_copy_triangles", || {
        let m = unsafe { handle::borrow(mesh, "mesh")? };
        require_out(out, "out")?;
        require_aligned(out, "out")?;
        let flat = m.mesh.triangles().as_flattened();
        require_capacity(out_capacity, flat.len(), "out", "indices")?;
        unsafe { copy_out(out, flat) };
        Ok(())
    })
}

/// Copies the UVs, packed uv, into `out` (capacity in floats, >= 2 * vertex_count).
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (out misaligned, or the mesh has no
/// UVs), _BUFFER_TOO_SMALL, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_copy_uvs(
    mesh: *const LmMesh,
    out: *mut f32,
    out_capacity_floats: usize,
) -> LmStatus {
    entry("lm_mesh_copy_uvs", || {
        let m = unsafe { handle::borrow(mesh, "mesh")? };
        require_out(out, "out")?;
        let uvs = m.mesh.uvs().ok_or_else(|| FfiError::invalid("mesh has no UVs"))?;
        unsafe {
            copy_floats(
                out,
                out_capacity_floats,
                uvs.iter().flat_map(|u| [u.x, u.y]).collect::<Vec<_>>().as_slice(),
            )
        }
    })
}

/// Copies the stored normals (as given; see lm_mesh_has_normals), packed xyz.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (out misaligned, or no stored normals),
/// _BUFFER_TOO_SMALL, _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_copy_normals(
    mesh: *const LmMesh,
    out: *mut f32,
    out_capacity_floats: usize,
) -> LmStatus {
    entry("lm_mesh_copy_normals", || {
        let m = unsafe { handle::borrow(mesh, "mesh")? };
        require_out(out, "out")?;
        let n = m.mesh.normals().ok_or_else(|| FfiError::invalid("mesh has no stored normals"))?;
        unsafe { copy_floats(out, out_capacity_floats, flat3(n)) }
    })
}

/// Computes the library's vertex normals (unit, area-weighted average of face normals; (0,0,0)
/// for a vertex without incident area) and copies them, packed xyz.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (out misaligned), _BUFFER_TOO_SMALL,
/// _INTERNAL.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_copy_vertex_normals(
    mesh: *const LmMesh,
    out: *mut f32,
    out_capacity_floats: usize,
) -> LmStatus {
    entry("lm_mesh_copy_vertex_normals", || {
        let m = unsafe { handle::borrow(mesh, "mesh")? };
        require_out(out, "out")?;
        require_aligned(out, "out")?;
        require_capacity(out_capacity_floats, 3 * m.mesh.vertex_count(), "out", "floats")?;
        let n: Vec<Vec3> = m.mesh.vertex_normals().iter().map(|n| n.as_vec3()).collect();
        unsafe { copy_out(out, flat3(&n)) };
        Ok(())
    })
}

/// Loads a mesh from an OBJ or PLY (ASCII, binary little/big endian) file, chosen by the
/// extension (case-insensitive). Polygons are fan-triangulated; triangles repeating a vertex
/// (e.g. PLY strip restarts) are dropped. UVs and normals are kept when the file has them for
/// every vertex.
///
/// - `path`: NUL-terminated UTF-8.
/// - `out_mesh`: receives a new handle on success; untouched on failure.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (path not UTF-8), _IO (cannot
/// open/read), _PARSE (malformed, with the line or element), _UNSUPPORTED (extension),
/// _OUT_OF_MEMORY, _INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_load(path: *const c_char, out_mesh: *mut *mut LmMesh) -> LmStatus {
    entry("lm_mesh_load", || {
        require_out(out_mesh, "out_mesh")?;
        let path = unsafe { read_path(path, "path")? };
        let (mesh, _) = io::load(&path)?;
        give(out_mesh, mesh);
        Ok(())
    })
}

/// As lm_mesh_load, and fills `out_report` (may be NULL; set its `size` first).
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_load_with_report(
    path: *const c_char,
    out_mesh: *mut *mut LmMesh,
    out_report: *mut LmLoadReport,
) -> LmStatus {
    entry("lm_mesh_load_with_report", || {
        require_out(out_mesh, "out_mesh")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        let path = unsafe { read_path(path, "path")? };
        let (mesh, report) = io::load(&path)?;
        give(out_mesh, mesh);
        let r = LmLoadReport {
            size: 0,
            reserved0: 0,
            dropped_triangles: report.dropped_triangles as u64,
            triangulated_polygons: report.triangulated_polygons as u64,
        };
        unsafe { write_report(out_report, size, r) };
        Ok(())
    })
}

/// Saves a mesh as OBJ (.obj) or binary little-endian PLY (.ply), with UVs and stored normals
/// when present. Floats are written so that reading back is bit-exact.
///
/// The file is written to a temporary file beside `path` and renamed into place, so `path`
/// never holds a partial file (a kill or a full disk leaves the old file or none).
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT, _IO, _UNSUPPORTED (extension),
/// _INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_save(mesh: *const LmMesh, path: *const c_char) -> LmStatus {
    entry("lm_mesh_save", || {
        let m = unsafe { handle::borrow(mesh, "mesh")? };
        let path = unsafe { read_path(path, "path")? };
        io::save(&m.mesh, &path)?;
        Ok(())
    })
}

/// Computes the topology report: counts, components, boundary loops, non-manifold edges and
/// vertices, orientation, Euler characteristic, genus, bounding box, area.
///
/// - `out_report`: required; set `out_report->size = sizeof(LmTopologyReport)` first.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (size), _INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_topology(
    mesh: *const LmMesh,
    out_report: *mut LmTopologyReport,
) -> LmStatus {
    entry("lm_mesh_topology", || {
        let m = unsafe { handle::borrow(mesh, "mesh")? };
        require_out(out_report, "out_report")?;
        let size = unsafe { report_size(out_report, "out_report")? };
        let t = topology(&m.mesh);
        let r = LmTopologyReport {
            size: 0,
            reserved0: 0,
            vertices: t.vertices as u64,
            triangles: t.triangles as u64,
            unreferenced_vertices: t.unreferenced_vertices as u64,
            edges: t.edges as u64,
            boundary_edges: t.boundary_edges as u64,
            boundary_loops: t.boundary_loops as u64,
            non_manifold_edges: t.non_manifold_edges as u64,
            non_manifold_vertices: t.non_manifold_vertices as u64,
            inconsistent_edges: t.inconsistent_edges as u64,
            zero_area_triangles: t.zero_area_triangles as u64,
            duplicate_triangles: t.duplicate_triangles as u64,
            components: t.components as u64,
            closed_components: t.closed_components as u64,
            euler_characteristic: t.euler_characteristic,
            genus: t.genus.unwrap_or(-1),
            orientable: u32::from(t.orientable),
            consistently_oriented: u32::from(t.consistently_oriented),
            bbox_min: t.bbox_min.to_array(),
            bbox_max: t.bbox_max.to_array(),
            diagonal: t.diagonal,
            area: t.area,
        };
        unsafe { write_report(out_report, size, r) };
        Ok(())
    })
}

/// Welds vertices closer than `tolerance` (0 = identical positions) into a new mesh. Each
/// merged vertex keeps the lowest-index member's position and attributes; triangles that
/// collapse are dropped. glTF/OBJ meshes split at UV seams become one surface.
///
/// - `out_remap`: NULL, or a buffer of `remap_capacity` >= vertex_count uint32 receiving each
///   input vertex's index in the welded mesh.
/// - `out_report`: may be NULL; set its `size` first.
///
/// Returns LM_STATUS_OK, _NULL_ARGUMENT, _INVALID_ARGUMENT (negative or non-finite tolerance,
/// misaligned out_remap), _INVALID_MESH (everything collapsed), _BUFFER_TOO_SMALL, _INTERNAL.
/// Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lm_mesh_weld(
    mesh: *const LmMesh,
    tolerance: f64,
    out_mesh: *mut *mut LmMesh,
    out_remap: *mut u32,
    remap_capacity: usize,
    out_report: *mut LmWeldReport,
) -> LmStatus {
    entry("lm_mesh_weld", || {
        let m = unsafe { handle::borrow(mesh, "mesh")? };
        require_out(out_mesh, "out_mesh")?;
        if !out_remap.is_null() {
            require_aligned(out_remap, "out_remap")?;
            require_capacity(remap_capacity, m.mesh.vertex_count(), "out_remap", "indices")?;
        }
        let size = unsafe { report_size(out_report, "out_report")? };
        let (welded, report) = m.mesh.weld(tolerance)?;
        if !out_remap.is_null() {
            unsafe { copy_out(out_remap, &report.remap) };
        }
        give(out_mesh, welded);
        let r = LmWeldReport {
            size: 0,
            reserved0: 0,
            merged_vertices: report.merged_vertices as u64,
            dropped_triangles: report.dropped_triangles as u64,
        };
        unsafe { write_report(out_report, size, r) };
        Ok(())
    })
}

/// lm_mesh_create_typed `position_type`: float (32-bit) coordinates.
pub const LM_POSITIONS_F32: u32 = 0;

/// lm_mesh_create_typed `position_type`: double coordinates, rounded to float (the mesh stores
/// float); a finite value beyond float's range is an error, not an infinity.
pub const LM_POSITIONS_F64: u32 = 1;

/// lm_mesh_create_typed `index_type`: uint32_t indices.
pub const LM_INDICES_U32: u32 = 0;

/// lm_mesh_create_typed `index_type`: int32_t indices (negative ones are errors).
pub const LM_INDICES_I32: u32 = 1;

/// lm_mesh_create_typed `index_type`: uint64_t indices (above UINT32_MAX is an error).
pub const LM_INDICES_U64: u32 = 2;

/// lm_mesh_create_typed `index_type`: int64_t indices (negative or above UINT32_MAX: an error).
pub const LM_INDICES_I64: u32 = 3;

/// Reads `count` records of `N` values of type `S`, `stride_bytes` apart (0 = packed; else a
/// multiple of S's size that holds a record), each through `convert`, which also says whether
/// the record is acceptable. Returns the values and the index of the first unacceptable record.
/// A trusted-length `extend` (no capacity check per record, no branch on the flag), so the
/// packed case is one vectorisable pass, as read_positions_screened's.
///
/// # Safety
/// When `count > 0` and `ptr` is not NULL, `ptr` must point to `count` such records.
unsafe fn read_typed<S: Copy, T, const N: usize>(
    ptr: *const std::ffi::c_void,
    count: usize,
    stride_bytes: usize,
    name: &str,
    convert: impl Fn([S; N]) -> (T, bool),
) -> Result<(Vec<T>, Option<usize>), FfiError> {
    if count > u32::MAX as usize {
        return Err(FfiError::invalid(format!("{name} count {count} exceeds the limit {}", u32::MAX)));
    }
    let size = std::mem::size_of::<S>();
    let elem = N * size;
    let stride = if stride_bytes == 0 { elem } else { stride_bytes };
    if stride < elem || stride % size != 0 {
        return Err(FfiError::invalid(format!(
            "{name} stride_bytes {stride_bytes} is invalid: must be 0 (packed) or a multiple of {size} that is at least {elem}"
        )));
    }
    if count == 0 {
        return Ok((Vec::new(), None));
    }
    if ptr.is_null() {
        return Err(FfiError::null(name));
    }
    if !(ptr as usize).is_multiple_of(std::mem::align_of::<S>()) {
        return Err(FfiError::invalid(format!("{name} is not {}-byte aligned", std::mem::align_of::<S>())));
    }
    let span = (count - 1).checked_mul(stride).and_then(|s| s.checked_add(elem));
    if span.is_none_or(|s| s > isize::MAX as usize) {
        return Err(FfiError::invalid(format!(
            "{name}: {count} records of stride {stride} overflow the address space"
        )));
    }
    let mut out: Vec<T> = super::args::alloc(count, name)?;
    let base = ptr as *const u8;
    // SAFETY (both reads): record i lies within the caller's array (checked span) and is
    // aligned for S (aligned base, stride a multiple of S's size); only its N values are read.
    let record = |i: usize| -> [S; N] {
        let rec = unsafe { base.add(i * stride) as *const S };
        std::array::from_fn(|c| unsafe { rec.add(c).read() })
    };
    // Written through the spare capacity with the verdict in a local: accumulated through a
    // closure passed to Vec::extend, it went to memory on every record and kept the loop from
    // vectorising (int64 triangles: 41 % of lm_mesh_create_typed).
    let mut all = true;
    let spare = &mut out.spare_capacity_mut()[..count];
    if stride == elem {
        let flat = unsafe { std::slice::from_raw_parts(ptr as *const S, count * N) };
        for (slot, &r) in spare.iter_mut().zip(flat.as_chunks::<N>().0) {
            let (v, ok) = convert(r);
            all &= ok;
            slot.write(v);
        }
    } else {
        for (i, slot) in spare.iter_mut().enumerate() {
            let (v, ok) = convert(record(i));
            all &= ok;
            slot.write(v);
        }
    }
    // SAFETY: the loop above wrote all `count` slots (alloc reserved at least that many).
    unsafe { out.set_len(count) };
    let first_bad = if all { None } else { (0..count).find(|&i| !convert(record(i)).1) };
    Ok((out, first_bad))
}

/// The size in bytes of one index of an LM_INDICES_* type (a valid one).
fn typed_index_size(index_type: u32) -> usize {
    if index_type >= LM_INDICES_U64 { 8 } else { 4 }
}

/// Index `c` of the record at `rec`, of LM_INDICES_* type `index_type` (a valid one), widened.
///
/// # Safety
/// `rec` must point to a record of 3 such indices, aligned for the type.
unsafe fn typed_index_read(rec: *const u8, index_type: u32, c: usize) -> i128 {
    unsafe {
        match index_type {
            LM_INDICES_U32 => i128::from(rec.cast::<u32>().add(c).read()),
            LM_INDICES_I32 => i128::from(rec.cast::<i32>().add(c).read()),
            LM_INDICES_U64 => i128::from(rec.cast::<u64>().add(c).read()),
            _ => i128::from(rec.cast::<i64>().add(c).read()),
        }
    }
}

/// As lm_mesh_create, for positions and indices of other types and layouts, read in place
/// (numpy arrays, Python's buffers, other libraries' vertex structs):
/// - `positions`: `vertex_count` records of 3 coordinates of `position_type`
///   (LM_POSITIONS_F32 or LM_POSITIONS_F64), `position_stride_bytes` apart (0 = packed, else a
///   multiple of the coordinate size that is at least 3 coordinates); aligned for the type;
///   copied (doubles rounded to float).
/// - `triangles`: `triangle_count` records of 3 indices of `index_type` (LM_INDICES_U32, _I32,
///   _U64, _I64), `triangle_stride_bytes` apart (0 = packed, else a multiple of the index size
///   that is at least 3 indices); aligned for the type; copied.
/// - `out_mesh`: receives a new handle on success (free with lm_mesh_destroy); untouched on
///   failure.
///
/// The mesh equals lm_mesh_create's of the same values converted to float and uint32_t.
/// Returns LM_STATUS_OK; LM_STATUS_NULL_ARGUMENT (a NULL pointer, named in the message);
/// LM_STATUS_INVALID_ARGUMENT (an unknown type, a bad stride, a misaligned pointer, a count
/// above 2^32-1, a NaN/Inf coordinate or a double beyond float's range: "positions[7].y is not
/// finite"); LM_STATUS_INVALID_MESH (no vertices or triangles, a negative index or one out of
/// range: "triangles[12] corner 2 is -1: indices must be >= 0", a triangle repeating a vertex);
/// LM_STATUS_OUT_OF_MEMORY; LM_STATUS_INTERNAL. Thread-safe.
#[must_use]
#[unsafe(no_mangle)]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn lm_mesh_create_typed(
    positions: *const std::ffi::c_void,
    position_type: u32,
    vertex_count: usize,
    position_stride_bytes: usize,
    triangles: *const std::ffi::c_void,
    index_type: u32,
    triangle_count: usize,
    triangle_stride_bytes: usize,
    out_mesh: *mut *mut LmMesh,
) -> LmStatus {
    entry("lm_mesh_create_typed", || {
        require_out(out_mesh, "out_mesh")?;
        let name = "positions";
        let (p, p_ok) = match position_type {
            // float records: lm_mesh_create's own reader (memcpy by blocks when packed).
            LM_POSITIONS_F32 => unsafe {
                read_positions_screened(positions as *const f32, vertex_count, position_stride_bytes, name)?
            },
            LM_POSITIONS_F64 => {
                let (p, bad) = unsafe {
                    read_typed::<f64, _, 3>(positions, vertex_count, position_stride_bytes, name, |r| {
                        let v = Vec3::new(r[0] as f32, r[1] as f32, r[2] as f32);
                        (v, Mesh::accepts_position(v))
                    })?
                };
                if let Some(i) = bad {
                    let v = p[i];
                    let c = (0..3).find(|&c| !v[c].is_finite()).unwrap_or(0);
                    // The double as given (NaN, inf, or beyond float's range).
                    let given = unsafe {
                        let stride = if position_stride_bytes == 0 { 24 } else { position_stride_bytes };
                        (positions as *const u8).add(i * stride).cast::<f64>().add(c).read()
                    };
                    return Err(FfiError::invalid(format!(
                        "{name}[{i}].{} is not finite as a float ({given:e})",
                        ["x", "y", "z"][c]
                    )));
                }
                (p, true)
            }
            other => {
                return Err(FfiError::invalid(format!(
                    "position_type {other} is not LM_POSITIONS_F32 (0) or LM_POSITIONS_F64 (1)"
                )));
            }
        };
        let name = "triangles";
        let (n, s) = (triangle_count, triangle_stride_bytes);
        let accepts = |r: [u64; 3]| Mesh::accepts_wide_triangle(r, vertex_count);
        let (t, bad): (Vec<[u32; 3]>, Option<usize>) = unsafe {
            match index_type {
                // packed uint32: lm_mesh_create's own reader.
                LM_INDICES_U32 if s == 0 || s == 12 => {
                    let (t, ok) = read_triangles_screened(triangles as *const u32, n, name, vertex_count)?;
                    (t, if ok { None } else { Some(usize::MAX) })
                }
                // The other types are screened as they are read, widened to u64, with Mesh's
                // own rule (branch-free, so that the packed loops vectorise).
                LM_INDICES_U32 => {
                    read_typed::<u32, _, 3>(triangles, n, s, name, |r| (r, accepts(r.map(u64::from))))?
                }
                LM_INDICES_I32 => read_typed::<i32, _, 3>(triangles, n, s, name, |r| {
                    (r.map(|i| i as u32), accepts(r.map(|i| i64::from(i) as u64)))
                })?,
                LM_INDICES_U64 => {
                    read_typed::<u64, _, 3>(triangles, n, s, name, |r| (r.map(|i| i as u32), accepts(r)))?
                }
                LM_INDICES_I64 => read_typed::<i64, _, 3>(triangles, n, s, name, |r| {
                    (r.map(|i| i as u32), accepts(r.map(|i| i as u64)))
                })?,
                other => {
                    return Err(FfiError::invalid(format!(
                        "index_type {other} is not LM_INDICES_U32 (0), _I32 (1), _U64 (2) or _I64 (3)"
                    )));
                }
            }
        };
        if let Some(i) = bad.filter(|&i| i != usize::MAX) {
            // The first refused triangle: an index that does not fit a uint32_t is named here,
            // as the caller gave it; otherwise Mesh::new names it (out of range or repeated).
            let stride = if s == 0 { 3 * typed_index_size(index_type) } else { s };
            let rec = unsafe { (triangles as *const u8).add(i * stride) };
            let values: [i128; 3] = std::array::from_fn(|c| unsafe { typed_index_read(rec, index_type, c) });
            if let Some(c) = values.iter().position(|&v| !(0..=u32::MAX as i128).contains(&v)) {
                let why =
                    if values[c] < 0 { "indices must be >= 0" } else { "above the largest uint32_t index" };
                return Err(FfiError::new(
                    super::status::LM_STATUS_INVALID_MESH,
                    format!("{name}[{i}] corner {c} is {}: {why}", values[c]),
                ));
            }
        }
        give(out_mesh, Mesh::from_screened_parts(p, t, p_ok && bad.is_none())?);
        Ok(())
    })
}
