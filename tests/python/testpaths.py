"""Where the data and the built layermesh live: one definition for both pytest suites
(tests/python/conftest.py, and bindings/python/tests/conftest.py through sys.path)."""
import os
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def data_dir():
    d = pathlib.Path(os.environ.get("LAYERMESH_DATA", ROOT.parent / "shared" / "data"))
    if not d.is_dir():
        if os.environ.get("CI"):
            raise RuntimeError(f"test data directory {d} is missing (CI must have ../shared/data)")
        pytest.skip(f"test data directory {d} not found")
    return d


def layermesh_bin():
    b = pathlib.Path(os.environ.get("LAYERMESH_BIN", ROOT / "target" / "release" / "layermesh"))
    if not b.exists():
        raise RuntimeError(f"{b} not built: run cargo build --release first")
    return b
