"""layermesh: captured 3D surface shape to layered animation models (Python bindings).

A thin layer over the library's C ABI (include/layermesh.h) through ctypes: every call
releases the GIL, every failure raises a :class:`layermesh.Error` subclass named after its
LmStatus (``InvalidMesh``, ``ParseError``, ...) carrying the library's message, arrays come
and go as numpy arrays, and long calls take a ``progress`` callable and stop on Ctrl-C.

    import layermesh as lm
    scan = lm.Mesh.load("horse.ply")
    control, param, report = lm.simplify(scan, faces=5000)
    print(lm.metro(scan, control, samples=1_000_000).hausdorff)
"""
from __future__ import annotations

import ctypes
import json as _json
import os
import weakref
from ctypes import POINTER, byref, c_char_p, c_double, c_size_t, c_uint32, c_void_p
from typing import Any, Callable, Dict, Iterable, Optional, Sequence, Tuple, Union

import numpy as np

from . import _abi, _ffi
from ._ffi import STATUS_CLASSES, Error
from ._reports import REPORTS as _REPORTS
from ._reports import dataclass_for as _dataclass_for
from ._reports import new as _new
from ._reports import to_dataclass as _to_dc

__all__ = [
    "Error",
    "LayermeshError",
    "Mesh",
    "Param",
    "Atlas",
    "Skeleton",
    "Motion",
    "Skin",
    "Detail",
    "metro",
    "simplify",
    "pipeline",
    "bake",
    "rebuild",
    "fit",
    "animate_frame",
    "export_gltf",
    "write_displacement",
    "read_displacement",
    "version",
    "LIBRARY_PATH",
]

PathLike = Union[str, "os.PathLike[str]"]
Progress = Optional[Callable[[float], Any]]

LIBRARY_PATH = str(_ffi.LIBRARY_PATH)

# One exception class per LmStatus value, exported by name (layermesh.InvalidMesh, ...).
for _cls in STATUS_CLASSES.values():
    globals()[_cls.__name__] = _cls
    __all__.append(_cls.__name__)

# Report dataclasses (MetroReport, SimplifyReport, ...): the C structs' field names.
for _s in _REPORTS + [_abi.LmSimilarity, _abi.LmFitDrift]:
    _dc = _dataclass_for(_s)
    globals()[_dc.__name__] = _dc
    __all__.append(_dc.__name__)

LayermeshError = Error  # the name in the design notes; the same class as layermesh.Error

_lib = _ffi.lib
_InvalidArgument = STATUS_CLASSES[_abi.LM_STATUS_INVALID_ARGUMENT]
_NotConverged = STATUS_CLASSES[_abi.LM_STATUS_NOT_CONVERGED]


def version() -> str:
    """The loaded library's version string ("layermesh X.Y.Z")."""
    return _lib.lm_version().decode()


def _path(p: PathLike) -> bytes:
    return os.fsencode(os.fspath(p))


def _addr(a: Optional[np.ndarray]) -> Optional[int]:
    return None if a is None else a.ctypes.data


def _threads(threads: int) -> int:
    if threads < 0:
        raise _InvalidArgument(f"threads must be >= 0, got {threads}")
    return int(threads)


from ._arrays import (  # noqa: F401  (_typed_* are also reached as layermesh._typed_*)
    _f32,
    _f64,
    _float3,
    _index_array,
    _readonly,
    _typed_triangles,
    _typed_vertices,
)


class _Handle:
    """Holds one opaque C handle, freed by its lm_*_destroy when the object goes away (C
    handles keep what they were built from alive, so the order does not matter)."""

    _destroy = ""

    def __init__(self, ptr: int):
        if not ptr:
            raise Error("null handle", type(self).__name__)
        self._ptr = ptr
        self._as_parameter_ = c_void_p(ptr)
        self._finalizer = weakref.finalize(self, getattr(_lib, self._destroy), c_void_p(ptr))

    @classmethod
    def _wrap(cls, ptr: Any):
        obj = cls.__new__(cls)
        _Handle.__init__(obj, ptr.value if isinstance(ptr, c_void_p) else ptr)
        return obj


def _out() -> c_void_p:
    return c_void_p()


# ---------------------------------------------------------------------------------------------
# Mesh


class Mesh(_Handle):
    """An immutable, validated triangle mesh (float32 positions, uint32 triangles, optional
    per-vertex UVs and normals). Thread-safe; share it freely between threads."""

    _destroy = "lm_mesh_destroy"

    @classmethod
    def from_arrays(
        cls,
        vertices: Any,
        triangles: Any,
        *,
        uvs: Any = None,
        normals: Any = None,
    ) -> "Mesh":
        """A mesh from an (n, 3) float array and an (m, 3) integer array.

        float32 or float64 vertices and uint32, int32, uint64 or int64 triangles are read in
        place through their row stride (no copy in Python: C-contiguous arrays, column slices
        of wider arrays, every other row, ...; lm_mesh_create_typed); other dtypes and layouts
        (Fortran order, reversed columns) are copied once first. The library validates and
        copies, rounding doubles to float: NaN/Inf coordinates (or doubles beyond float's
        range) raise InvalidArgument, negative or out-of-range indices InvalidMesh, each
        naming the element."""
        out = _out()
        if uvs is None and normals is None:
            v, vtype, vstride = _typed_vertices(vertices)
            t, ttype, tstride = _typed_triangles(triangles)
            _ffi.call("lm_mesh_create_typed", _addr(v), vtype, v.shape[0], vstride, _addr(t), ttype, t.shape[0],
                      tstride, byref(out))
        else:
            v, stride = _float3(vertices, "vertices")
            t = _index_array(triangles, "triangles", 3)
            uv = None
            if uvs is not None:
                uv = _f32(uvs, "uvs", 2)
                if uv.shape != (v.shape[0], 2):
                    raise _InvalidArgument(f"uvs must have shape ({v.shape[0]}, 2), got {uv.shape}")
            nn = None
            if normals is not None:
                nn, _ = _float3(normals, "normals")
                nn = np.ascontiguousarray(nn)
                if nn.shape[0] != v.shape[0]:
                    raise _InvalidArgument(f"normals must have shape ({v.shape[0]}, 3), got {nn.shape}")
            _ffi.call(
                "lm_mesh_create_with_attributes",
                _addr(v), v.shape[0], stride, _addr(uv), 0, _addr(nn), 0, _addr(t), t.shape[0], byref(out),
            )
        return cls._wrap(out)

    @classmethod
    def load(cls, path: PathLike) -> "Mesh":
        """Loads an OBJ or PLY file (by extension); polygons are fan-triangulated."""
        out = _out()
        _ffi.call("lm_mesh_load", _path(path), byref(out))
        return cls._wrap(out)

    @classmethod
    def load_with_report(cls, path: PathLike) -> Tuple["Mesh", Any]:
        """As load, with the LoadReport (dropped and triangulated polygons)."""
        out = _out()
        rep = _new(_abi.LmLoadReport)
        _ffi.call("lm_mesh_load_with_report", _path(path), byref(out), byref(rep))
        return cls._wrap(out), _to_dc(rep)

    def save(self, path: PathLike) -> None:
        """Saves as OBJ (.obj) or binary PLY (.ply); reading back is bit-exact."""
        _ffi.call("lm_mesh_save", self, _path(path))

    @property
    def vertex_count(self) -> int:
        return int(_lib.lm_mesh_vertex_count(self))

    @property
    def triangle_count(self) -> int:
        return int(_lib.lm_mesh_triangle_count(self))

    @property
    def vertices(self) -> np.ndarray:
        """The positions, a read-only (n, 3) float32 array (a copy of the mesh's)."""
        v = getattr(self, "_vertices", None)
        if v is None:
            v = np.empty((self.vertex_count, 3), np.float32)
            _ffi.call("lm_mesh_copy_positions", self, _addr(v), v.size)
            self._vertices = v = _readonly(v)
        return v

    @property
    def triangles(self) -> np.ndarray:
        """The triangles, a read-only (m, 3) uint32 array."""
        t = getattr(self, "_triangles", None)
        if t is None:
            t = np.empty((self.triangle_count, 3), np.uint32)
            _ffi.call("lm_mesh_copy_triangles", self, _addr(t), t.size)
            self._triangles = t = _readonly(t)
        return t

    @property
    def uvs(self) -> Optional[np.ndarray]:
        """The per-vertex UVs, (n, 2) float32, or None."""
        if not _lib.lm_mesh_has_uvs(self):
            return None
        a = np.empty((self.vertex_count, 2), np.float32)
        _ffi.call("lm_mesh_copy_uvs", self, _addr(a), a.size)
        return a

    @property
    def normals(self) -> Optional[np.ndarray]:
        """The stored per-vertex normals, (n, 3) float32, or None."""
        if not _lib.lm_mesh_has_normals(self):
            return None
        a = np.empty((self.vertex_count, 3), np.float32)
        _ffi.call("lm_mesh_copy_normals", self, _addr(a), a.size)
        return a

    def vertex_normals(self) -> np.ndarray:
        """The library's unit, area-weighted vertex normals (those the parameterisation uses)."""
        a = np.empty((self.vertex_count, 3), np.float32)
        _ffi.call("lm_mesh_copy_vertex_normals", self, _addr(a), a.size)
        return a

    def topology(self) -> Any:
        """The TopologyReport (components, boundary loops, genus, bounding box, area, ...)."""
        rep = _new(_abi.LmTopologyReport)
        _ffi.call("lm_mesh_topology", self, byref(rep))
        return _to_dc(rep)

    def weld(self, tolerance: float = 0.0) -> Tuple["Mesh", np.ndarray, Any]:
        """(welded mesh, remap: each vertex's index in it, WeldReport)."""
        out = _out()
        remap = np.empty(self.vertex_count, np.uint32)
        rep = _new(_abi.LmWeldReport)
        _ffi.call("lm_mesh_weld", self, float(tolerance), byref(out), _addr(remap), remap.size, byref(rep))
        return Mesh._wrap(out), remap, _to_dc(rep)

    def __repr__(self) -> str:
        return f"<layermesh.Mesh {self.vertex_count} vertices, {self.triangle_count} triangles>"

    # Interop (optional packages, imported only here).

    @classmethod
    def from_trimesh(cls, mesh: Any) -> "Mesh":
        """From a trimesh.Trimesh (its vertices and faces as they are; no processing)."""
        return cls.from_arrays(np.asarray(mesh.vertices), np.asarray(mesh.faces))

    def to_trimesh(self) -> Any:
        """A trimesh.Trimesh (process=False: vertices and faces kept in order)."""
        import trimesh

        return trimesh.Trimesh(vertices=np.array(self.vertices, np.float64), faces=np.array(self.triangles, np.int64),
                               process=False)

    @classmethod
    def from_pymeshlab(cls, mesh: Any) -> "Mesh":
        """From a pymeshlab.Mesh, or a MeshSet's current mesh."""
        if hasattr(mesh, "current_mesh"):
            mesh = mesh.current_mesh()
        return cls.from_arrays(mesh.vertex_matrix(), mesh.face_matrix())

    def to_pymeshlab(self) -> Any:
        """A pymeshlab.Mesh."""
        import pymeshlab

        return pymeshlab.Mesh(vertex_matrix=np.array(self.vertices, np.float64),
                              face_matrix=np.array(self.triangles, np.int32))


def _mesh(m: Any, name: str) -> Mesh:
    if not isinstance(m, Mesh):
        raise _InvalidArgument(f"{name} must be a layermesh.Mesh, got {type(m).__name__}")
    return m


# ---------------------------------------------------------------------------------------------
# Metro


def metro(
    a: Mesh,
    b: Mesh,
    samples: int = 0,
    *,
    edge_samples: Optional[int] = None,
    vertices: bool = True,
    faces: bool = True,
    edges: bool = True,
    seed: Optional[int] = None,
    diagonal: str = "first",
    threads: int = 0,
    progress: Progress = None,
) -> Any:
    """Surface distance both ways (``layermesh metro A B``): samples on `a` against `b`
    (forward) and on `b` against `a` (backward). `samples` is face samples per direction (0 =
    10 x the larger triangle count, Metro's default, at most 1,000,000); `edge_samples` None = as many as face
    samples, 0 = none; `diagonal` "first" or "metro". Returns a MetroReport."""
    _mesh(a, "a")
    _mesh(b, "b")
    o = _lib.lm_metro_options_default()
    if samples < 0 or (edge_samples is not None and edge_samples < 0):
        raise _InvalidArgument("samples must be >= 0")
    o.face_samples = int(samples)
    flags = 0
    if vertices:
        flags |= _abi.LM_METRO_SAMPLE_VERTICES
    if faces:
        flags |= _abi.LM_METRO_SAMPLE_FACES
    if edges and edge_samples != 0:
        flags |= _abi.LM_METRO_SAMPLE_EDGES
    o.flags = flags
    o.edge_samples = int(edge_samples or 0)
    if seed is not None:
        o.seed = int(seed)
    o.diagonal = {"first": _abi.LM_METRO_DIAGONAL_FIRST_MESH, "metro": _abi.LM_METRO_DIAGONAL_METRO}.get(diagonal, -1)
    if o.diagonal == 2**32 - 1:
        raise _InvalidArgument(f"diagonal must be 'first' or 'metro', got {diagonal!r}")
    o.num_threads = _threads(threads)
    rep = _new(_abi.LmMetroReport)

    def args(fn):
        o.progress = fn
        return a, b, byref(o), byref(rep)

    _ffi.run("lm_metro", progress, args)
    return _to_dc(rep)


# ---------------------------------------------------------------------------------------------
# Param


class Param(_Handle):
    """A normal-volume parameterisation (paper 2.3): for every detail point, the control
    triangle r and (alpha, beta, d) of eq 6, over a private copy of the control mesh."""

    _destroy = "lm_param_destroy"

    @classmethod
    def build(
        cls,
        control: Mesh,
        detail: Any,
        *,
        max_abs_d: float = 0.0,
        barycentric_tolerance: Optional[float] = None,
        threads: int = 0,
        progress: Progress = None,
    ) -> "Param":
        """Parameterises `detail` (a Mesh's vertices, or an (n, 3) array of points) over
        `control`. `max_abs_d` is the envelope (0 = control's diagonal). The build's
        ParamReport is `.report`."""
        _mesh(control, "control")
        o = _lib.lm_param_options_default()
        o.max_abs_d = float(max_abs_d)
        if barycentric_tolerance is not None:
            o.barycentric_tolerance = float(barycentric_tolerance)
        o.num_threads = _threads(threads)
        out = _out()
        rep = _new(_abi.LmParamReport)
        if isinstance(detail, Mesh):

            def args(fn):
                o.progress = fn
                return control, detail, byref(o), byref(out), byref(rep)

            _ffi.run("lm_param_build", progress, args)
        else:
            pts, stride = _float3(detail, "detail")

            def args(fn):
                o.progress = fn
                return control, _addr(pts), pts.shape[0], stride, byref(o), byref(out), byref(rep)

            _ffi.run("lm_param_build_points", progress, args)
        return cls._wrap(out)

    @classmethod
    def load(cls, path: PathLike) -> "Param":
        """Loads a .lmp file (lm_param_save's)."""
        out = _out()
        _ffi.call("lm_param_load", _path(path), byref(out))
        return cls._wrap(out)

    def save(self, path: PathLike) -> None:
        """Saves as a self-contained .lmp file (values exact)."""
        _ffi.call("lm_param_save", self, _path(path))

    @property
    def point_count(self) -> int:
        return int(_lib.lm_param_point_count(self))

    def __len__(self) -> int:
        return self.point_count

    @property
    def report(self) -> Any:
        """The ParamReport (points, mapped, outside, |d| statistics)."""
        rep = _new(_abi.LmParamReport)
        _ffi.call("lm_param_report", self, byref(rep))
        return _to_dc(rep)

    @property
    def control(self) -> Mesh:
        """A copy of the control mesh it was built on."""
        out = _out()
        _ffi.call("lm_param_control", self, byref(out))
        return Mesh._wrap(out)

    def _arrays(self) -> Dict[str, np.ndarray]:
        a = getattr(self, "_cache", None)
        if a is None:
            n = self.point_count
            a = {
                "triangle": np.empty(n, np.uint32),
                "alpha": np.empty(n, np.float64),
                "beta": np.empty(n, np.float64),
                "d": np.empty(n, np.float64),
                "status": np.empty(n, np.uint8),
            }
            _ffi.call("lm_param_copy_f64", self, *(_addr(a[k]) for k in ("triangle", "alpha", "beta", "d", "status")), n)
            for v in a.values():
                _readonly(v)
            self._cache = a
        return a

    @property
    def triangle(self) -> np.ndarray:
        """Per point: the control triangle r (uint32)."""
        return self._arrays()["triangle"]

    @property
    def alpha(self) -> np.ndarray:
        """Per point: alpha of eq 6 (float64, exact)."""
        return self._arrays()["alpha"]

    @property
    def beta(self) -> np.ndarray:
        """Per point: beta of eq 6 (float64, exact)."""
        return self._arrays()["beta"]

    @property
    def d(self) -> np.ndarray:
        """Per point: the offset d along the interpolated normal (float64, exact)."""
        return self._arrays()["d"]

    @property
    def status(self) -> np.ndarray:
        """Per point: LM_PARAM_STATUS_MAPPED (0) or _OUTSIDE (1) (uint8)."""
        return self._arrays()["status"]

    def _check_options(self, fold_samples, seed, threads):
        o = _lib.lm_param_check_options_default()
        if fold_samples is not None:
            if fold_samples < 0:
                raise _InvalidArgument("fold_samples must be >= 0")
            o.fold_samples = int(fold_samples)
        if seed is not None:
            o.seed = int(seed)
        o.num_threads = _threads(threads)
        return o

    def check(
        self,
        detail: Mesh,
        *,
        fold_samples: Optional[int] = None,
        seed: Optional[int] = None,
        threads: int = 0,
        progress: Progress = None,
    ) -> Any:
        """Injectivity (eq 10, flips, unmapped vertices) and the consistent fold test of
        `detail` (the mesh whose vertices it maps). Returns a ParamCheckReport."""
        _mesh(detail, "detail")
        o = self._check_options(fold_samples, seed, threads)
        rep = _new(_abi.LmParamCheckReport)

        def args(fn):
            o.progress = fn
            return self, detail, byref(o), byref(rep)

        _ffi.run("lm_param_check", progress, args)
        return _to_dc(rep)

    def check_triangles(self, detail: Mesh, *, threads: int = 0, progress: Progress = None) -> np.ndarray:
        """Per detail triangle, its LM_PARAM_EQ10 | _FLIPPED | _UNMAPPED_VERTEX bits (uint8)."""
        _mesh(detail, "detail")
        o = self._check_options(None, None, threads)
        flags = np.empty(detail.triangle_count, np.uint8)

        def args(fn):
            o.progress = fn
            return self, detail, byref(o), _addr(flags), flags.size

        _ffi.run("lm_param_check_triangles", progress, args)
        return flags

    def rebuild(self, control_like: Optional[Mesh] = None) -> np.ndarray:
        """Every point rebuilt by eq 6 over `control_like` (the control, default, or a
        deformed copy with its topology): an (n, 3) float32 array."""
        c = self.control if control_like is None else _mesh(control_like, "control_like")
        out = np.empty((self.point_count, 3), np.float32)
        _ffi.call("lm_param_rebuild", self, c, _addr(out), out.size)
        return out

    def __repr__(self) -> str:
        return f"<layermesh.Param {self.point_count} points>"


# ---------------------------------------------------------------------------------------------
# Simplify


def simplify(
    mesh: Mesh,
    faces: int = 0,
    *,
    max_error: float = 0.0,
    max_error_relative: float = 0.0,
    fold_guard: Optional[float] = None,
    preserve_boundary: bool = False,
    unconstrained: bool = False,
    metro: bool = True,
    max_normal_deviation: Optional[float] = None,
    min_quality: Optional[float] = None,
    max_abs_d: float = 0.0,
    fold_samples: Optional[int] = None,
    metro_samples: int = 0,
    locked_vertices: Any = None,
    locked_edges: Any = None,
    param: bool = True,
    threads: int = 0,
    progress: Progress = None,
) -> Tuple[Mesh, Optional[Param], Any]:
    """Injective edge-collapse simplification (paper 2.5; ``layermesh simplify``): a control
    mesh of `faces` triangles (and/or `max_error`, `max_error_relative`) whose normal-volume
    mapping of `mesh`'s vertices is injective. Returns (control, param, SimplifyReport);
    param is None with param=False. A blocked target is not an error: see
    report.target_reached and report.stop_reason. `fold_guard`: None keeps the library's
    default (on, 1), 0 turns it off."""
    _mesh(mesh, "mesh")
    o = _lib.lm_simplify_options_default()
    if faces < 0:
        raise _InvalidArgument(f"faces must be >= 0, got {faces}")
    o.target_triangles = int(faces)
    o.max_error = float(max_error)
    o.max_error_relative = float(max_error_relative)
    if fold_guard is not None:
        o.fold_guard = float(fold_guard)
    flags = 0
    if unconstrained:
        flags |= _abi.LM_SIMPLIFY_UNCONSTRAINED
    if preserve_boundary:
        flags |= _abi.LM_SIMPLIFY_PRESERVE_BOUNDARY
    if not metro:
        flags |= _abi.LM_SIMPLIFY_NO_METRO
    o.flags = flags
    if max_normal_deviation is not None:
        o.max_normal_deviation_degrees = float(max_normal_deviation)
    if min_quality is not None:
        o.min_triangle_quality = float(min_quality)
    o.max_abs_d = float(max_abs_d)
    if fold_samples is not None:
        o.fold_samples = int(fold_samples)
    o.metro_face_samples = int(metro_samples)
    lv = le = None
    if locked_vertices is not None:
        lv = _index_array(locked_vertices, "locked_vertices", None)
        o.locked_vertices, o.locked_vertex_count = _addr(lv), lv.size
    if locked_edges is not None:
        le = _index_array(locked_edges, "locked_edges", 2)
        o.locked_edges, o.locked_edge_count = _addr(le), le.shape[0]
    o.num_threads = _threads(threads)
    out_c = _out()
    out_p = _out()
    rep = _new(_abi.LmSimplifyReport)
    _ffi.run(
        "lm_simplify_injective",
        progress,
        lambda fn: (mesh, byref(o), fn, None, byref(out_c), byref(out_p) if param else None, byref(rep)),
    )
    del lv, le
    return Mesh._wrap(out_c), (Param._wrap(out_p) if param else None), _to_dc(rep)


# ---------------------------------------------------------------------------------------------
# Pipeline

PipelineReport = _dataclass_for(_abi.LmPipelineReport)

_PIPELINE_ALIASES = {"threads": "num_threads", "template": "template_path", "motion": "motion_path",
                     "map": "map_size", "joints": "chain_joints"}


def _pipeline_options(options: Dict[str, Any]) -> Tuple[Any, list]:
    """pipeline()'s keyword options as an LmPipelineOptions, and the byte strings it points to
    (keep them alive for the call). Unknown names raise InvalidArgument."""
    o = _lib.lm_pipeline_options_default()
    names = {n for n, _ in _abi.LmPipelineOptions._fields_} - {"size"}
    keep = []
    for k, v in options.items():
        k = _PIPELINE_ALIASES.get(k, k)
        if k not in names:
            raise _InvalidArgument(f"pipeline: unknown option {k!r} (one of {', '.join(sorted(names))})")
        if k in ("template_path", "motion_path"):
            v = None if v is None else _path(v)
            keep.append(v)
        elif k == "up":
            v = (c_double * 3)(*[float(x) for x in v])
        setattr(o, k, v)
    return o, keep


def pipeline(scan: PathLike, out_dir: PathLike, *, progress: Progress = None, **options: Any) -> Any:
    """Runs the whole pipeline (``layermesh pipeline --scan SCAN -o OUT_DIR``). `options` are
    LmPipelineOptions fields (faces, map_size, level, metro_samples, fold_samples,
    chain_joints, picture_size, cycle_seconds, cycle_degrees, up, animation_pictures,
    num_threads, fold_guard, template_path, motion_path, map_step; also threads, template,
    motion, map, joints; map_step defaults to LM_MAP_STEP_AUTO, -1, a step that follows the
    level). Returns the PipelineReport (the C struct's fields); its ``.json``
    is the full report.json as a dict, which is what ``layermesh pipeline --json`` prints."""
    o, _keep = _pipeline_options(options)
    rep = _new(_abi.LmPipelineReport)
    scan_b, out_b = _path(scan), _path(out_dir)
    _ffi.run("lm_pipeline_run", progress, lambda fn: (scan_b, out_b, byref(o), fn, None, byref(rep)))
    n = c_size_t()
    _ffi.call("lm_pipeline_report_json", out_b, None, 0, byref(n))
    buf = ctypes.create_string_buffer(n.value)
    _ffi.call("lm_pipeline_report_json", out_b, buf, n.value, byref(n))
    report = _to_dc(rep)
    # The dataclass is frozen (a report is a value); the full report rides along on it.
    object.__setattr__(report, "json", _json.loads(buf.value.decode("utf-8")))
    return report


# ---------------------------------------------------------------------------------------------
# Displacement: atlas, bake, rebuild


class Atlas(_Handle):
    """A texture atlas of a control mesh (three UVs per triangle, in charts)."""

    _destroy = "lm_atlas_destroy"

    @classmethod
    def generate(cls, control: Mesh, width: int = 2048, height: Optional[int] = None, *, gutter: float = 2.0) -> "Atlas":
        """An isometric atlas laid out for a width x height image; `.report` is its AtlasReport."""
        _mesh(control, "control")
        o = _lib.lm_atlas_options_default()
        o.width, o.height = int(width), int(width if height is None else height)
        o.gutter_texels = float(gutter)
        out = _out()
        rep = _new(_abi.LmAtlasReport)
        _ffi.call("lm_atlas_generate", control, byref(o), byref(out), byref(rep))
        a = cls._wrap(out)
        a.report = _to_dc(rep)
        return a

    @classmethod
    def from_mesh_uvs(cls, control: Mesh) -> "Atlas":
        """The atlas of the control mesh's own per-vertex UVs (validated)."""
        out = _out()
        _ffi.call("lm_atlas_from_mesh_uvs", _mesh(control, "control"), byref(out))
        return cls._wrap(out)

    @classmethod
    def from_corner_uvs(cls, control: Mesh, uvs: Any) -> "Atlas":
        """From per-corner UVs, an (m, 6) or (m, 3, 2) array (u0 v0 u1 v1 u2 v2 per triangle)."""
        a = np.ascontiguousarray(uvs, dtype=np.float32).reshape(-1, 6)
        out = _out()
        _ffi.call("lm_atlas_from_corner_uvs", _mesh(control, "control"), _addr(a), a.shape[0], byref(out))
        return cls._wrap(out)

    @property
    def triangle_count(self) -> int:
        return int(_lib.lm_atlas_triangle_count(self))

    @property
    def chart_count(self) -> int:
        return int(_lib.lm_atlas_chart_count(self))

    @property
    def uvs(self) -> np.ndarray:
        """(m, 3, 2) float32 corner UVs."""
        a = np.empty((self.triangle_count, 3, 2), np.float32)
        _ffi.call("lm_atlas_copy_uvs", self, _addr(a), a.size)
        return a

    @property
    def charts(self) -> np.ndarray:
        """Per triangle its chart id (uint32)."""
        a = np.empty(self.triangle_count, np.uint32)
        _ffi.call("lm_atlas_copy_charts", self, _addr(a), a.size)
        return a


def bake(
    param: Param,
    control: Mesh,
    detail: Mesh,
    *,
    atlas: Optional[Atlas] = None,
    size: int = 2048,
    width: Optional[int] = None,
    height: Optional[int] = None,
    gutter: float = 2.0,
    fill_holes: bool = True,
    max_abs_d: float = 0.0,
    threads: int = 0,
    progress: Progress = None,
) -> Tuple[np.ndarray, np.ndarray, Atlas, Any]:
    """Bakes the displacement map of `detail` over `control` (paper eq 7-9) through `param`
    (built on `control` for `detail`'s vertices). `atlas` None generates one at the image
    size. Returns (image (h, w) float32 with row 0 at the top, mask (h, w) uint8 of LM_BAKE_*
    bits, atlas, BakeReport)."""
    w = int(width if width is not None else size)
    h = int(height if height is not None else w)
    if atlas is None:
        atlas = Atlas.generate(control, w, h, gutter=gutter)
    o = _lib.lm_bake_options_default()
    o.gutter_texels = float(gutter)
    o.max_abs_d = float(max_abs_d)
    o.fill_holes = 1 if fill_holes else 0
    o.num_threads = _threads(threads)
    image = np.empty((h, w), np.float32)
    mask = np.empty((h, w), np.uint8)
    rep = _new(_abi.LmBakeReport)

    def args(fn):
        o.progress = fn
        return param, control, detail, atlas, w, h, byref(o), _addr(image), _addr(mask), image.size, byref(rep)

    _ffi.run("lm_displacement_bake", progress, args)
    return image, mask, atlas, _to_dc(rep)


def rebuild(control: Mesh, atlas: Atlas, image: Any, level: int) -> Mesh:
    """The level-`level` (0..6) subdivision of `control` (or a deformed copy) displaced by
    `image` (an (h, w) array over `atlas`): the detailed surface, as ``layermesh rebuild``."""
    img = _f32(image, "image", 2)
    out = _out()
    _ffi.call("lm_displacement_rebuild", _mesh(control, "control"), atlas, _addr(img), img.shape[1], img.shape[0],
              int(level), byref(out))
    return Mesh._wrap(out)


def write_displacement(path: PathLike, image: Any, atlas: Atlas, mask: Any = None) -> float:
    """Writes a .png (16-bit) or .exr displacement image and its .json sidecar; returns the
    PNG's quantisation step (0 for EXR)."""
    img = _f32(image, "image", 2)
    m = None if mask is None else np.ascontiguousarray(mask, dtype=np.uint8)
    if m is not None and m.shape != img.shape:
        raise _InvalidArgument(f"mask must have shape {img.shape}, got {m.shape}")
    step = c_double()
    _ffi.call("lm_displacement_write", _path(path), _addr(img), img.shape[1], img.shape[0], _addr(m), atlas,
              ctypes.addressof(step))
    return step.value


def read_displacement(path: PathLike, control: Mesh) -> Tuple[np.ndarray, Atlas]:
    """Reads a displacement image pair: (image (h, w) float32, atlas)."""
    w, h = c_uint32(), c_uint32()
    p = _path(path)
    _ffi.call("lm_displacement_read_size", p, ctypes.addressof(w), ctypes.addressof(h))
    img = np.empty((h.value, w.value), np.float32)
    out = _out()
    _ffi.call("lm_displacement_read", p, _mesh(control, "control"), _addr(img), img.size, byref(out))
    return img, Atlas._wrap(out)


# ---------------------------------------------------------------------------------------------
# Fit

_FIT_FLAGS = {
    "similarity_steps": (_abi.LM_FIT_NO_SIMILARITY_STEPS, True),
    "shape_annealing": (_abi.LM_FIT_NO_SHAPE_ANNEALING, True),
    "vertex_slack": (_abi.LM_FIT_NO_VERTEX_SLACK, True),
    "metro": (_abi.LM_FIT_NO_METRO, True),
    "refine": (_abi.LM_FIT_NO_REFINE, True),
}


def fit(
    template: Mesh,
    data: Any,
    *,
    landmarks: Optional[Tuple[Any, Any]] = None,
    exclude: Any = None,
    fix: Any = None,
    closest_point: bool = False,
    symmetric: bool = False,
    gradient_descent: bool = False,
    prealign: bool = True,
    similarity_steps: bool = True,
    shape_annealing: bool = True,
    vertex_slack: bool = True,
    metro: bool = True,
    refine: bool = True,
    point_normals: Any = None,
    threads: int = 0,
    progress: Progress = None,
    **options: Any,
) -> Tuple[Mesh, Any]:
    """Shape-constrained fitting of `template` to `data` (paper 2.2; ``layermesh fit``):
    `data` a Mesh (distances to its surface) or an (n, 3) point array. `landmarks` is
    (template vertex indices, (k, 3) target points); `exclude` / `fix` vertex indices;
    `closest_point` matches nearest points instead of robust point matching, `symmetric`
    closest points both ways (as the pipeline fits a template to a scan). Other
    keyword options are LmFitOptions fields (shape_weight, data_weight, landmark_weight,
    initial_sigma, final_sigma, anneal_rate, tolerance, support, iterations_per_level,
    final_iterations, ...). Returns (fitted mesh, FitReport). A fit that does not converge
    raises NotConverged with `.fitted` and `.report` set (the last iterate)."""
    _mesh(template, "template")
    o = _lib.lm_fit_options_default()
    flags = 0
    for name, value in (("similarity_steps", similarity_steps), ("shape_annealing", shape_annealing),
                        ("vertex_slack", vertex_slack), ("metro", metro), ("refine", refine)):
        if not value:
            flags |= _FIT_FLAGS[name][0]
    o.flags = flags
    if closest_point and symmetric:
        raise _InvalidArgument("closest_point and symmetric are two matchings: choose one")
    o.matching = (_abi.LM_FIT_MATCHING_CLOSEST_POINT if closest_point
                  else _abi.LM_FIT_MATCHING_SYMMETRIC if symmetric else _abi.LM_FIT_MATCHING_RPM)
    o.solver = _abi.LM_FIT_SOLVER_GRADIENT_DESCENT if gradient_descent else _abi.LM_FIT_SOLVER_LINEAR
    o.prealign = _abi.LM_FIT_PREALIGN_SIMILARITY if prealign else _abi.LM_FIT_PREALIGN_NONE
    o.num_threads = _threads(threads)
    fields = {n for n, _ in _abi.LmFitOptions._fields_}
    for k, v in options.items():
        if k not in fields or k in ("size", "flags") or k.endswith(("_vertices", "_points", "_count", "_normals")):
            raise _InvalidArgument(f"fit: unknown option {k!r}")
        setattr(o, k, v)
    keep = []
    if landmarks is not None:
        lv = _index_array(landmarks[0], "landmark vertices", None)
        lp = np.ascontiguousarray(landmarks[1], dtype=np.float32)
        if lp.shape != (lv.size, 3):
            raise _InvalidArgument(f"landmark points must have shape ({lv.size}, 3), got {lp.shape}")
        o.landmark_vertices, o.landmark_points, o.landmark_count = _addr(lv), _addr(lp), lv.size
        keep += [lv, lp]
    if exclude is not None:
        ex = _index_array(exclude, "exclude", None)
        o.excluded_vertices, o.excluded_count = _addr(ex), ex.size
        keep.append(ex)
    if fix is not None:
        fx = _index_array(fix, "fix", None)
        o.fixed_vertices, o.fixed_count = _addr(fx), fx.size
        keep.append(fx)
    out = _out()
    rep = _new(_abi.LmFitReport)
    try:
        if isinstance(data, Mesh):
            if point_normals is not None:
                raise _InvalidArgument("point_normals is for point data; a data mesh uses its own normals")
            _ffi.run("lm_fit_mesh", progress, lambda fn: (template, data, byref(o), fn, None, byref(out), byref(rep)))
        else:
            pts, stride = _float3(data, "data")
            if point_normals is not None:
                pn, pstride = _float3(point_normals, "point_normals")
                if pn.shape != pts.shape:
                    raise _InvalidArgument(f"point_normals must have shape {pts.shape}, got {pn.shape}")
                o.point_normals, o.point_normal_stride_bytes = _addr(pn), pstride
                keep.append(pn)
            _ffi.run("lm_fit", progress,
                     lambda fn: (template, _addr(pts), pts.shape[0], stride, byref(o), fn, None, byref(out), byref(rep)))
    except _NotConverged as e:
        e.fitted = Mesh._wrap(out)
        e.report = _to_dc(rep)
        raise
    return Mesh._wrap(out), _to_dc(rep)


# ---------------------------------------------------------------------------------------------
# Skeletons, motion, skins, the layered model


def _pose(rotations: Any, translations: Any, joints: int) -> Tuple[Optional[np.ndarray], Optional[np.ndarray]]:
    r = None if rotations is None else _f64(rotations, (joints, 4), "rotations")
    t = None if translations is None else _f64(translations, (joints, 3), "translations")
    return r, t


_METHODS = {"linear": _abi.LM_SKINNING_LINEAR, "dqs": _abi.LM_SKINNING_DUAL_QUATERNION,
            "dual_quaternion": _abi.LM_SKINNING_DUAL_QUATERNION}


def _method(m: str) -> int:
    if m not in _METHODS:
        raise _InvalidArgument(f"method must be one of {', '.join(_METHODS)}, got {m!r}")
    return _METHODS[m]


class Skeleton(_Handle):
    """Joints with names, parents and bind local transforms (rotations as x, y, z, w)."""

    _destroy = "lm_skeleton_destroy"

    def __init__(self, parents: Sequence[int], rotations: Any, translations: Any, names: Optional[Sequence[str]] = None):
        p = np.ascontiguousarray(parents, dtype=np.int32)
        if p.ndim != 1:
            raise _InvalidArgument("parents must be 1-D")
        n = p.size
        r = _f64(rotations, (n, 4), "rotations")
        t = _f64(translations, (n, 3), "translations")
        names_arr = None
        if names is not None:
            if len(names) != n:
                raise _InvalidArgument(f"names must have {n} entries, got {len(names)}")
            names_arr = (c_char_p * n)(*[s.encode() for s in names])
        out = _out()
        _ffi.call("lm_skeleton_create", n, _addr(p), names_arr and ctypes.addressof(names_arr), _addr(r), _addr(t),
                  byref(out))
        _Handle.__init__(self, out.value)

    @classmethod
    def load(cls, path: PathLike) -> "Skeleton":
        """A BVH hierarchy or a glTF file's skins[0] joints."""
        out = _out()
        _ffi.call("lm_skeleton_load", _path(path), byref(out))
        return cls._wrap(out)

    @property
    def joint_count(self) -> int:
        return int(_lib.lm_skeleton_joint_count(self))

    def __len__(self) -> int:
        return self.joint_count

    @property
    def parents(self) -> np.ndarray:
        return np.array([_lib.lm_skeleton_joint_parent(self, j) for j in range(self.joint_count)], np.int32)

    @property
    def names(self) -> list:
        return [_lib.lm_skeleton_joint_name(self, j).decode() for j in range(self.joint_count)]

    def world(self, rotations: Any = None, translations: Any = None) -> Tuple[np.ndarray, np.ndarray]:
        """Forward kinematics of a pose (None: the bind pose): world (rotations (J, 4),
        translations (J, 3))."""
        n = self.joint_count
        r, t = _pose(rotations, translations, n)
        orr, ot = np.empty((n, 4)), np.empty((n, 3))
        _ffi.call("lm_skeleton_world", self, _addr(r), _addr(t), _addr(orr), _addr(ot))
        return orr, ot


class Motion(_Handle):
    """A motion clip: a pose of its skeleton per frame."""

    _destroy = "lm_motion_destroy"

    @classmethod
    def load(cls, path: PathLike, clip: int = 0) -> "Motion":
        """A BVH file's motion or a glTF file's animations[clip]."""
        out = _out()
        _ffi.call("lm_motion_load", _path(path), int(clip), byref(out))
        return cls._wrap(out)

    @property
    def frame_count(self) -> int:
        return int(_lib.lm_motion_frame_count(self))

    def __len__(self) -> int:
        return self.frame_count

    @property
    def frame_time(self) -> float:
        return float(_lib.lm_motion_frame_time(self))

    @property
    def skeleton(self) -> Skeleton:
        out = _out()
        _ffi.call("lm_motion_skeleton", self, byref(out))
        return Skeleton._wrap(out)

    def pose(self, frame: int) -> Tuple[np.ndarray, np.ndarray]:
        """Frame `frame`'s local (rotations (J, 4), translations (J, 3))."""
        n = self.skeleton.joint_count
        r, t = np.empty((n, 4)), np.empty((n, 3))
        _ffi.call("lm_motion_pose", self, int(frame), _addr(r), _addr(t))
        return r, t

    def retarget(self, target: Skeleton, joint_map: Optional[Dict[str, str]] = None, scale: float = 0.0) -> "Motion":
        """The clip retargeted onto `target` (`joint_map` source -> target names, None to guess)."""
        src = tgt = None
        n = 0
        if joint_map:
            n = len(joint_map)
            src = (c_char_p * n)(*[k.encode() for k in joint_map])
            tgt = (c_char_p * n)(*[v.encode() for v in joint_map.values()])
        out = _out()
        _ffi.call("lm_motion_retarget", self, target, src and ctypes.addressof(src), tgt and ctypes.addressof(tgt), n,
                  float(scale), byref(out))
        return Motion._wrap(out)


class Skin(_Handle):
    """A skeleton, a control mesh at the bind pose and up to 4 weights per vertex."""

    _destroy = "lm_skin_destroy"

    @classmethod
    def create(cls, skeleton: Skeleton, control: Mesh, joints: Any, weights: Any) -> "Skin":
        """From per-vertex (n, 4) joint indices and (n, 4) weights (renormalised); the
        WeightRepairs are `.repairs`."""
        n = _mesh(control, "control").vertex_count
        j = _index_array(joints, "joints", 4)
        w = np.ascontiguousarray(weights, dtype=np.float32)
        if j.shape != (n, 4) or w.shape != (n, 4):
            raise _InvalidArgument(f"joints and weights must have shape ({n}, 4), got {j.shape} and {w.shape}")
        out = _out()
        rep = _new(_abi.LmWeightRepairs)
        _ffi.call("lm_skin_create", skeleton, control, _addr(j), _addr(w), byref(out), byref(rep))
        s = cls._wrap(out)
        s.repairs = _to_dc(rep)
        return s

    @classmethod
    def automatic(cls, skeleton: Skeleton, control: Mesh) -> "Skin":
        """Bone-heat automatic weights (the skeleton inside the mesh at the bind pose)."""
        out = _out()
        _ffi.call("lm_skin_create_automatic", skeleton, _mesh(control, "control"), byref(out))
        return cls._wrap(out)

    @classmethod
    def load(cls, path: PathLike, weld: bool = False) -> "Skin":
        """A skinned glTF model (.glb/.gltf); `weld` merges vertices at identical positions."""
        out = _out()
        rep = _new(_abi.LmWeightRepairs)
        _ffi.call("lm_skin_load", _path(path), 1 if weld else 0, byref(out), byref(rep))
        s = cls._wrap(out)
        s.repairs = _to_dc(rep)
        return s

    @property
    def vertex_count(self) -> int:
        return int(_lib.lm_skin_vertex_count(self))

    @property
    def skeleton(self) -> Skeleton:
        out = _out()
        _ffi.call("lm_skin_parts", self, byref(out), None)
        return Skeleton._wrap(out)

    @property
    def control(self) -> Mesh:
        out = _out()
        _ffi.call("lm_skin_parts", self, None, byref(out))
        return Mesh._wrap(out)

    def weights(self) -> Tuple[np.ndarray, np.ndarray]:
        """(joints (n, 4) uint32, weights (n, 4) float32), largest first."""
        n = self.vertex_count
        j, w = np.empty((n, 4), np.uint32), np.empty((n, 4), np.float32)
        _ffi.call("lm_skin_copy_weights", self, _addr(j), _addr(w), n)
        return j, w

    def pose(self, rotations: Any, translations: Any, method: str = "linear") -> np.ndarray:
        """The control mesh skinned into a pose: (n, 3) float32."""
        r, t = _pose(rotations, translations, self.skeleton.joint_count)
        out = np.empty((self.vertex_count, 3), np.float32)
        _ffi.call("lm_skin_pose", self, _addr(r), _addr(t), _method(method), _addr(out), out.size)
        return out


class Detail(_Handle):
    """The detail layer over a control mesh, rebuilt on any deformation of it."""

    _destroy = "lm_detail_destroy"

    @classmethod
    def from_param(cls, param: Param, detail: Mesh) -> "Detail":
        """The exact layer: `param`'s points with `detail`'s triangles."""
        out = _out()
        _ffi.call("lm_detail_from_param", param, _mesh(detail, "detail"), byref(out))
        return cls._wrap(out)

    @classmethod
    def from_image(cls, control: Mesh, atlas: Atlas, image: Any, level: int) -> "Detail":
        """The level-`level` layer from a displacement image over `atlas`."""
        img = _f32(image, "image", 2)
        out = _out()
        _ffi.call("lm_detail_from_image", _mesh(control, "control"), atlas, _addr(img), img.shape[1], img.shape[0],
                  int(level), byref(out))
        return cls._wrap(out)

    @property
    def vertex_count(self) -> int:
        return int(_lib.lm_detail_vertex_count(self))

    @property
    def triangle_count(self) -> int:
        return int(_lib.lm_detail_triangle_count(self))

    @property
    def triangles(self) -> np.ndarray:
        t = np.empty((self.triangle_count, 3), np.uint32)
        _ffi.call("lm_detail_copy_triangles", self, _addr(t), t.size)
        return t


def animate_frame(skin: Skin, detail: Detail, rotations: Any, translations: Any, method: str = "linear") -> np.ndarray:
    """One frame of the layered model: the control skinned into the pose, the detail rebuilt
    on it; (detail vertices, 3) float32."""
    r, t = _pose(rotations, translations, skin.skeleton.joint_count)
    out = np.empty((detail.vertex_count, 3), np.float32)
    _ffi.call("lm_animate_frame", skin, detail, _addr(r), _addr(t), _method(method), _addr(out), out.size)
    return out


def export_gltf(
    path: PathLike,
    skin: Skin,
    detail: Optional[Detail] = None,
    motion: Optional[Motion] = None,
    atlas: Optional[Atlas] = None,
    displacement: Any = None,
) -> None:
    """Writes a skinned (and, with `motion`, animated) .glb; with `atlas` and `displacement`
    (an (h, w) image) the map as a 16-bit PNG."""
    img = None if displacement is None else _f32(displacement, "displacement", 2)
    h, w = (0, 0) if img is None else img.shape
    _ffi.call("lm_export_gltf", _path(path), skin, detail, motion, atlas, _addr(img), w, h)


def __getattr__(name: str) -> Any:
    """`layermesh.batch`, imported on first use (PEP 562): it imports multiprocessing and
    concurrent.futures, which crash Blender's Python at exit (the add-on never uses them)."""
    if name == "batch":
        import importlib

        return importlib.import_module(".batch", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
