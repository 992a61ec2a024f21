"""Arrays in: numpy input checked and handed to the C ABI in place where its layout allows,
else as one packed copy (part of :mod:`layermesh`)."""
from __future__ import annotations

from typing import Any, Dict, Optional, Tuple

import numpy as np

from . import _abi
from ._ffi import STATUS_CLASSES

_InvalidArgument = STATUS_CLASSES[_abi.LM_STATUS_INVALID_ARGUMENT]
_InvalidMesh = STATUS_CLASSES[_abi.LM_STATUS_INVALID_MESH]


def _float3(a: Any, name: str) -> Tuple[np.ndarray, int]:
    """(array, stride_bytes) for an (n, 3) float array: the caller's float32 memory itself
    when its rows hold 3 adjacent float32 values (any row stride), else one float32 copy."""
    arr = np.asarray(a)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise _InvalidArgument(f"{name} must have shape (n, 3), got {arr.shape}")
    if arr.dtype.kind not in "fiu":
        raise _InvalidArgument(f"{name} must be a float array (float32 or float64), got {arr.dtype}")
    if (
        arr.dtype == np.float32
        and arr.dtype.isnative
        and arr.shape[0] > 0
        and arr.strides[1] == 4
        and arr.strides[0] >= 12
        and arr.strides[0] % 4 == 0
        and arr.ctypes.data % 4 == 0
    ):
        return arr, (0 if arr.strides[0] == 12 else arr.strides[0])
    with np.errstate(over="ignore"):  # a float64 above float32's range becomes inf: C says which
        return np.ascontiguousarray(arr, dtype=np.float32), 0


def _records(arr: np.ndarray, types: Dict[Any, int]) -> Optional[Tuple[int, int]]:
    """(type code, row stride) when `arr`'s rows of 3 can go to lm_mesh_create_typed in place:
    a native dtype it takes, values adjacent within a row, any positive aligned row stride."""
    dt = arr.dtype
    code = types.get(dt.newbyteorder("=")) if dt.isnative else None
    size = dt.itemsize
    if (
        code is None
        or arr.shape[0] == 0
        or arr.strides[1] != size
        or arr.strides[0] < 3 * size
        or arr.strides[0] % size != 0
        or arr.ctypes.data % size != 0
    ):
        return None
    return code, arr.strides[0]


_POSITION_TYPES = {np.dtype(np.float32): _abi.LM_POSITIONS_F32, np.dtype(np.float64): _abi.LM_POSITIONS_F64}
_INDEX_TYPES = {
    np.dtype(np.uint32): _abi.LM_INDICES_U32,
    np.dtype(np.int32): _abi.LM_INDICES_I32,
    np.dtype(np.uint64): _abi.LM_INDICES_U64,
    np.dtype(np.int64): _abi.LM_INDICES_I64,
}


def _typed_vertices(a: Any) -> Tuple[np.ndarray, int, int]:
    arr = np.asarray(a)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise _InvalidArgument(f"vertices must have shape (n, 3), got {arr.shape}")
    if arr.dtype.kind not in "fiu":
        raise _InvalidArgument(f"vertices must be a float array (float32 or float64), got {arr.dtype}")
    r = _records(arr, _POSITION_TYPES)
    if r is None:  # another dtype or layout: one packed copy (float64 keeps the values exact)
        wide = arr.dtype.kind != "f" or arr.dtype.itemsize > 4
        arr = np.ascontiguousarray(arr, dtype=np.float64 if wide else np.float32)
        r = (_POSITION_TYPES[arr.dtype], 0) if arr.shape[0] else (_abi.LM_POSITIONS_F32, 0)
    return arr, r[0], r[1]


def _typed_triangles(a: Any) -> Tuple[np.ndarray, int, int]:
    arr = np.asarray(a)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise _InvalidArgument(f"triangles must have shape (m, 3), got {arr.shape}")
    if arr.dtype.kind not in "iu":
        raise _InvalidArgument(f"triangles must be an integer array, got {arr.dtype}")
    r = _records(arr, _INDEX_TYPES)
    if r is None:  # one packed copy, in a type that holds every value (C checks the range)
        arr = np.ascontiguousarray(arr, dtype=np.int64 if arr.dtype.kind == "i" else np.uint64)
        r = (_INDEX_TYPES[arr.dtype], 0)
    return arr, r[0], r[1]


def _index_array(a: Any, name: str, width: Optional[int]) -> np.ndarray:
    """A C-contiguous uint32 array of indices (shape (m, width), or 1-D when width is None):
    uint32 and non-negative int32 input as it is, other integer types range-checked and
    converted."""
    arr = np.asarray(a)
    if width is None:
        if arr.ndim != 1:
            raise _InvalidArgument(f"{name} must be 1-D, got shape {arr.shape}")
    elif arr.ndim != 2 or arr.shape[1] != width:
        raise _InvalidArgument(f"{name} must have shape (m, {width}), got {arr.shape}")
    if arr.dtype.kind not in "iu":
        raise _InvalidArgument(f"{name} must be an integer array, got {arr.dtype}")
    # Only the checks the dtype needs: uint32 and narrower unsigned input can hold no bad
    # value, so the fast path does not read the array in Python at all.
    signed = arr.dtype.kind == "i"
    wide = arr.dtype.itemsize > 4 or (arr.dtype.kind == "u" and arr.dtype.itemsize > 4)
    if arr.size and (signed or wide):
        lo = arr.min() if signed else 0
        if lo < 0:
            flat = int(np.argmax(arr.reshape(-1) < 0))
            where = f"[{flat}]" if width is None else f"[{flat // width}] corner {flat % width}"
            raise _InvalidMesh(f"{name}{where} is {int(arr.reshape(-1)[flat])}: indices must be >= 0")
        hi = arr.max() if wide else 0
        if hi > 0xFFFFFFFF:
            raise _InvalidMesh(f"{name} holds {int(hi)}, above the largest uint32 index")
    if arr.dtype == np.int32 and arr.dtype.isnative and arr.flags.c_contiguous:
        return arr.view(np.uint32)
    return np.ascontiguousarray(arr, dtype=np.uint32)


def _f64(a: Any, shape: Tuple[int, ...], name: str) -> np.ndarray:
    arr = np.ascontiguousarray(a, dtype=np.float64)
    if arr.shape != shape:
        raise _InvalidArgument(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


def _f32(a: Any, name: str, ndim: int) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim != ndim:
        raise _InvalidArgument(f"{name} must be {ndim}-D, got shape {arr.shape}")
    if arr.dtype.kind not in "fiu":
        raise _InvalidArgument(f"{name} must be a float array, got {arr.dtype}")
    return np.ascontiguousarray(arr, dtype=np.float32)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a
