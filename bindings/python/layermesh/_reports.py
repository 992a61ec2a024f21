"""Report dataclasses: one per C report struct, with the C struct's field names.

`size` and `reserved*` fields are left out; nested structs become nested dataclasses, fixed
arrays tuples. Built from the ctypes mirrors in _abi, so they cannot drift from the header.
"""
from __future__ import annotations

import ctypes
import dataclasses
from typing import Any

from . import _abi

_PY = {
    ctypes.c_double: float,
    ctypes.c_float: float,
}


def _public_name(c_name: str) -> str:
    return c_name[2:] if c_name.startswith("Lm") else c_name


_CLASSES: dict[type, type] = {}


def dataclass_for(struct: type) -> type:
    """The dataclass mirroring a ctypes Structure (created once)."""
    if struct in _CLASSES:
        return _CLASSES[struct]
    fields = []
    for name, ctype in struct._fields_:
        if name == "size" or name.startswith("reserved"):
            continue
        if isinstance(ctype, type) and issubclass(ctype, ctypes.Structure):
            t: Any = dataclass_for(ctype)
        elif isinstance(ctype, type) and issubclass(ctype, ctypes.Array):
            t = tuple
        else:
            t = _PY.get(ctype, int)
        fields.append((name, t))
    cls = dataclasses.make_dataclass(
        _public_name(struct.__name__), fields, frozen=True, namespace={"__module__": "layermesh"}
    )
    cls.__doc__ = f"The fields of the C struct {struct.__name__} (include/layermesh.h)."
    _CLASSES[struct] = cls
    return cls


def to_dataclass(value: ctypes.Structure) -> Any:
    cls = dataclass_for(type(value))
    kwargs = {}
    for f in dataclasses.fields(cls):
        v = getattr(value, f.name)
        if isinstance(v, ctypes.Structure):
            v = to_dataclass(v)
        elif isinstance(v, ctypes.Array):
            v = tuple(v)
        kwargs[f.name] = v
    return cls(**kwargs)


def new(struct: type) -> ctypes.Structure:
    """A zeroed report struct with its `size` set."""
    s = struct()
    s.size = ctypes.sizeof(struct)
    return s


REPORTS = [
    _abi.LmAtlasReport,
    _abi.LmBakeReport,
    _abi.LmDistanceStats,
    _abi.LmFitReport,
    _abi.LmHullReport,
    _abi.LmLoadReport,
    _abi.LmMetroReport,
    _abi.LmParamCheckReport,
    _abi.LmParamReport,
    _abi.LmPipelineReport,
    _abi.LmSimplifyReport,
    _abi.LmTopologyReport,
    _abi.LmWeightRepairs,
    _abi.LmWeldReport,
]

for _s in REPORTS:
    dataclass_for(_s)
