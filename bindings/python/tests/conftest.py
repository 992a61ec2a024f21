"""Shared fixtures of the package suite: the data folder (LAYERMESH_DATA or ../shared/data
beside the repository; missing data fails loudly when CI is set, as tests/python does), the
CLI (LAYERMESH_BIN or target/release/layermesh) and small real inputs made once per session.

The suite must stay under 60 s on a 2-core machine, so the heavy inputs are cut down once:
`low` is the horse decimated by pymeshlab to 5,000 triangles, `small` to 8,000 (the input
of the simplify, param, bake and pipeline comparisons)."""
import json
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[3]
# data_dir() and layermesh_bin() are tests/python's (one definition for both suites).
sys.path.append(str(ROOT / "tests" / "python"))
from testpaths import data_dir, layermesh_bin  # noqa: E402,F401 (the test modules import them from here)


def cli_json(*args):
    """Runs the CLI with --json and returns the parsed object."""
    out = subprocess.run([str(layermesh_bin()), *map(str, args), "--json"], check=True, capture_output=True,
                         text=True).stdout
    return json.loads(out)


def _decimate(src, dst, faces):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(src))
    ms.meshing_remove_unreferenced_vertices()
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=faces, preservetopology=True)
    ms.save_current_mesh(str(dst), binary=True, save_vertex_normal=False, save_vertex_color=False,
                         save_vertex_quality=False)
    return dst


@pytest.fixture(scope="session")
def horse_path():
    return data_dir() / "horse.ply"


@pytest.fixture(scope="session")
def low_path(horse_path, tmp_path_factory):
    return _decimate(horse_path, tmp_path_factory.mktemp("low") / "low5000.ply", 5000)


@pytest.fixture(scope="session")
def small_path(horse_path, tmp_path_factory):
    return _decimate(horse_path, tmp_path_factory.mktemp("small") / "small8000.ply", 8000)


@pytest.fixture(scope="session")
def horse(horse_path):
    import layermesh

    return layermesh.Mesh.load(horse_path)


@pytest.fixture(scope="session")
def low(low_path):
    import layermesh

    return layermesh.Mesh.load(low_path)


@pytest.fixture(scope="session")
def small(small_path):
    import layermesh

    return layermesh.Mesh.load(small_path)
