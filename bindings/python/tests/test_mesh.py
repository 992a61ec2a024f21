"""Mesh: arrays in and out, every bad-array path, load/save, topology against the CLI, trimesh
and pymeshlab interop."""
import numpy as np
import pytest

import layermesh as lm
from conftest import cli_json

TET_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
TET_T = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.uint32)


def test_round_trip_arrays():
    m = lm.Mesh.from_arrays(TET_V, TET_T)
    assert (m.vertex_count, m.triangle_count) == (4, 4)
    assert m.vertices.dtype == np.float32 and m.triangles.dtype == np.uint32
    np.testing.assert_array_equal(m.vertices, TET_V)
    np.testing.assert_array_equal(m.triangles, TET_T)
    t = m.topology()
    assert (t.genus, t.components, t.boundary_edges, t.consistently_oriented) == (0, 1, 0, 1)
    assert t.area == pytest.approx(1.5 + np.sqrt(3) / 2)
    with pytest.raises(ValueError):
        m.vertices[0, 0] = 5  # read-only view of the mesh's data


@pytest.mark.parametrize("dtype", [np.float64, np.float16, np.int64, ">f4"])
def test_vertex_dtypes_are_converted(dtype):
    m = lm.Mesh.from_arrays(TET_V.astype(dtype), TET_T)
    np.testing.assert_array_equal(m.vertices, TET_V)


@pytest.mark.parametrize("dtype", [np.int32, np.int64, np.uint16, np.uint64, np.int8])
def test_index_dtypes(dtype):
    m = lm.Mesh.from_arrays(TET_V, TET_T.astype(dtype))
    np.testing.assert_array_equal(m.triangles, TET_T)


def test_strided_arrays_are_read_in_place():
    """No copy in Python: the row stride goes to lm_mesh_create_typed."""
    big = np.zeros((4, 7), np.float32)
    big[:, 2:5] = TET_V
    view = big[:, 2:5]
    arr, code, stride = lm._typed_vertices(view)
    assert arr is view and code == lm._abi.LM_POSITIONS_F32 and stride == 28
    np.testing.assert_array_equal(lm.Mesh.from_arrays(view, TET_T).vertices, TET_V)
    big64 = np.zeros((8, 5))
    big64[::2, 1:4] = TET_V
    view64 = big64[::2, 1:4]  # every other row of a column slice
    arr, code, stride = lm._typed_vertices(view64)
    assert arr is view64 and code == lm._abi.LM_POSITIONS_F64 and stride == 80
    faces = np.zeros((4, 4), np.int64)
    faces[:, :3] = TET_T
    tview = faces[:, :3]
    arr, code, stride = lm._typed_triangles(tview)
    assert arr is tview and code == lm._abi.LM_INDICES_I64 and stride == 32
    m = lm.Mesh.from_arrays(view64, tview)
    np.testing.assert_array_equal(m.vertices, TET_V)
    np.testing.assert_array_equal(m.triangles, TET_T)
    for dt, code in ((np.uint32, 0), (np.int32, 1), (np.uint64, 2), (np.int64, 3)):
        t = TET_T.astype(dt)
        assert lm._typed_triangles(t)[0] is t and lm._typed_triangles(t)[1] == code


def test_float64_rounds_as_numpy_does():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(4, 3)) * 1e3
    np.testing.assert_array_equal(lm.Mesh.from_arrays(v, TET_T).vertices, v.astype(np.float32))


@pytest.mark.parametrize(
    "make",
    [
        lambda v: v[::-1][::-1].copy(order="F"),  # Fortran order
        lambda v: np.ascontiguousarray(v[:, ::-1])[:, ::-1],  # negative column stride
        lambda v: np.repeat(v, 2, axis=0)[::2],  # every other row
        lambda v: np.asfortranarray(v.astype(np.float64)),
    ],
)
def test_non_contiguous_vertices_work(make):
    v = make(TET_V)
    assert not (v.flags.c_contiguous and v.dtype == np.float32)
    m = lm.Mesh.from_arrays(v, np.asfortranarray(TET_T))
    np.testing.assert_array_equal(m.vertices, TET_V)
    np.testing.assert_array_equal(m.triangles, TET_T)


def test_negative_row_stride():
    v = TET_V[::-1]
    m = lm.Mesh.from_arrays(v, 3 - TET_T.astype(np.int64))
    np.testing.assert_array_equal(m.vertices, TET_V[::-1])


@pytest.mark.parametrize(
    "vertices,triangles,cls,text",
    [
        (TET_V[:, :2], TET_T, lm.InvalidArgument, "shape (n, 3)"),
        (TET_V.reshape(-1), TET_T, lm.InvalidArgument, "shape (n, 3)"),
        (TET_V[None], TET_T, lm.InvalidArgument, "shape (n, 3)"),
        (TET_V, TET_T[:, :2], lm.InvalidArgument, "shape (m, 3)"),
        (TET_V.astype(np.complex64), TET_T, lm.InvalidArgument, "float array"),
        (TET_V.astype(bool), TET_T, lm.InvalidArgument, "float array"),
        (TET_V.astype(str), TET_T, lm.InvalidArgument, "float array"),
        (TET_V, TET_T.astype(np.float32), lm.InvalidArgument, "integer array"),
        (TET_V, TET_T.astype(bool), lm.InvalidArgument, "integer array"),
        (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32), lm.InvalidMesh, ""),
    ],
)
def test_bad_arrays(vertices, triangles, cls, text):
    with pytest.raises(cls) as e:
        lm.Mesh.from_arrays(vertices, triangles)
    assert text in str(e.value)
    assert isinstance(e.value, lm.Error) and isinstance(e.value, ValueError)


def test_nan_and_inf_are_named():
    v = TET_V.copy()
    v[2, 1] = np.nan
    with pytest.raises(lm.InvalidArgument) as e:
        lm.Mesh.from_arrays(v, TET_T)
    assert "positions[2].y is not finite" in str(e.value)
    assert e.value.status == 2 and e.value.status_name == "LM_STATUS_INVALID_ARGUMENT"
    assert e.value.function == "lm_mesh_create_typed"
    v64 = TET_V.astype(np.float64)
    v64[3, 2] = 1e300  # above float32's range: inf once converted
    with pytest.raises(lm.InvalidArgument, match=r"positions\[3\]\.z is not finite as a float \(1e300\)"):
        lm.Mesh.from_arrays(v64, TET_T)


def test_out_of_range_indices():
    t = TET_T.copy()
    t[3, 2] = 4
    with pytest.raises(lm.InvalidMesh, match=r"triangles\[3\] corner 2 references vertex 4, vertex_count is 4"):
        lm.Mesh.from_arrays(TET_V, t)
    t = TET_T.astype(np.int64)
    t[1, 0] = -1
    with pytest.raises(lm.InvalidMesh, match=r"triangles\[1\] corner 0 is -1: indices must be >= 0"):
        lm.Mesh.from_arrays(TET_V, t)
    t[1, 0] = 2**33
    with pytest.raises(lm.InvalidMesh, match="above the largest uint32"):
        lm.Mesh.from_arrays(TET_V, t)
    t = TET_T.copy()
    t[0] = [1, 1, 2]
    with pytest.raises(lm.InvalidMesh):
        lm.Mesh.from_arrays(TET_V, t)


@pytest.mark.parametrize("dtype", [np.uint32, np.int32, np.uint64, np.int64])
@pytest.mark.parametrize("strided", [False, True])
def test_each_index_type_is_screened_with_the_mesh_rule(dtype, strided):
    """Every index type is screened as it is read (the packed loops fused with the range
    and repeat tests): the first refused triangle is named, whatever comes after it."""

    def tris(t):
        t = np.asarray(t, dtype)
        if strided:  # every other row of a taller array
            t = np.repeat(t, 2, axis=0)[::2]
        return t

    assert lm.Mesh.from_arrays(TET_V, tris(TET_T)).triangle_count == 4
    t = TET_T.astype(np.int64)
    t[2] = [3, 0, 3]
    with pytest.raises(lm.InvalidMesh, match=r"triangles\[2\] uses vertex 3 more than once"):
        lm.Mesh.from_arrays(TET_V, tris(t))
    t[3, 1] = 2**32 - 1 if dtype in (np.uint32, np.uint64, np.int64) else 2**31 - 1
    with pytest.raises(lm.InvalidMesh, match=r"triangles\[2\] uses vertex 3 more than once"):
        lm.Mesh.from_arrays(TET_V, tris(t))
    t[2] = TET_T[2]
    with pytest.raises(lm.InvalidMesh, match=r"triangles\[3\] corner 1 references vertex"):
        lm.Mesh.from_arrays(TET_V, tris(t))


def test_one_million_vertices():
    rng = np.random.default_rng(1)
    v = rng.random((1_000_000, 3), dtype=np.float32)
    t = np.arange(999_999, dtype=np.uint32)[:, None] + np.array([0, 1, 2], np.uint32)
    t[-1] = [0, 1, 2]
    m = lm.Mesh.from_arrays(v, t[:-2])
    assert m.vertex_count == 1_000_000
    np.testing.assert_array_equal(m.vertices[::9973], v[::9973])


def test_load_save_round_trip(horse_path, tmp_path):
    m = lm.Mesh.load(horse_path)
    for ext in ("obj", "ply"):
        p = tmp_path / f"h.{ext}"
        m.save(p)
        back = lm.Mesh.load(str(p))
        np.testing.assert_array_equal(back.vertices, m.vertices)  # bit-exact
        np.testing.assert_array_equal(back.triangles, m.triangles)
    again = lm.Mesh.from_arrays(m.vertices, m.triangles)
    np.testing.assert_array_equal(again.vertices, m.vertices)


def test_topology_equals_cli(horse_path, horse):
    ref = cli_json("info", horse_path)
    t = horse.topology()
    for k in ("vertices", "triangles", "edges", "boundary_loops", "non_manifold_edges", "components", "genus",
              "euler_characteristic", "unreferenced_vertices"):
        assert getattr(t, k) == ref[k], k
    assert t.diagonal == ref["diagonal"] and t.area == ref["area"]
    assert list(t.bbox_min) == ref["bbox_min"]


def test_load_errors(tmp_path):
    with pytest.raises(lm.IoError) as e:
        lm.Mesh.load(tmp_path / "missing.obj")
    assert isinstance(e.value, OSError) and "missing.obj" in str(e.value)
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n")
    with pytest.raises(lm.ParseError, match="line 4"):
        lm.Mesh.load(bad)
    with pytest.raises(lm.UnsupportedError):
        lm.Mesh.load(tmp_path / "x.stl")
    with pytest.raises(lm.UnsupportedError):
        lm.Mesh.from_arrays(TET_V, TET_T).save(tmp_path / "x.stl")


def test_weld():
    v = np.concatenate([TET_V, TET_V[:1]])
    t = TET_T.copy()
    t[0, 0] = 4  # vertex 4 duplicates vertex 0
    w, remap, rep = lm.Mesh.from_arrays(v, t).weld()
    assert (w.vertex_count, rep.merged_vertices, rep.dropped_triangles) == (4, 1, 0)
    assert remap[4] == 0


def test_trimesh_round_trip(low):
    trimesh = pytest.importorskip("trimesh")
    tm = low.to_trimesh()
    assert isinstance(tm, trimesh.Trimesh)
    assert tm.area == pytest.approx(low.topology().area, rel=1e-6)
    back = lm.Mesh.from_trimesh(tm)
    np.testing.assert_array_equal(back.vertices, low.vertices)
    np.testing.assert_array_equal(back.triangles, low.triangles)


def test_pymeshlab_round_trip(low):
    pymeshlab = pytest.importorskip("pymeshlab")
    pm = low.to_pymeshlab()
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pm)
    assert ms.current_mesh().face_number() == 5000
    back = lm.Mesh.from_pymeshlab(ms)
    np.testing.assert_array_equal(back.vertices, low.vertices)
    np.testing.assert_array_equal(back.triangles, low.triangles)


def test_attributes_round_trip(tmp_path):
    uv = np.array([[0, 0], [1, 0], [0, 1], [0.5, 0.5]], np.float64)
    nrm = TET_V - TET_V.mean(axis=0)
    m = lm.Mesh.from_arrays(TET_V, TET_T, uvs=uv, normals=nrm)
    np.testing.assert_array_equal(m.uvs, uv.astype(np.float32))
    np.testing.assert_array_equal(m.normals, nrm)
    p = tmp_path / "a.obj"
    m.save(p)
    back = lm.Mesh.load(p)
    np.testing.assert_array_equal(back.uvs, m.uvs)
    assert lm.Mesh.from_arrays(TET_V, TET_T).uvs is None
    with pytest.raises(lm.InvalidArgument, match="uvs must have shape"):
        lm.Mesh.from_arrays(TET_V, TET_T, uvs=uv[:3])
    bad = uv.copy()
    bad[1, 1] = np.inf
    with pytest.raises(lm.InvalidArgument, match="not finite"):
        lm.Mesh.from_arrays(TET_V, TET_T, uvs=bad)
