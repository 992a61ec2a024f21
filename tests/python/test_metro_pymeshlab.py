"""Cross-check of `layermesh metro` against an independent implementation: pymeshlab's
Hausdorff distance filter, on real scan / simplified-scan pairs, both directions, at the same
sample count: on each side every vertex, N edge samples and N area samples, which is what Metro
does by default and what the filter does with samplevert, sampleedge and sampleface on.
(Edge samples matter for the max: a coarse mesh's largest distance to the scan usually lies on
its creases, which area samples alone find only slowly, so without them two correct samplers
disagree on the max by a few percent at a million samples.)

Tolerances (issue 2): mean and RMS within 2 %, max within 1 %."""
import json
import subprocess

import pymeshlab
import pytest

from conftest import data_dir, layermesh_bin

SAMPLES = 1_000_000

# (scan, target face count of the simplified version made by pymeshlab's quadric collapse)
PAIRS = [
    ("horse.ply", 5000),
    ("nefertiti-lowres.obj", 2000),
    ("bun_zipper.ply", 3000),
]


def make_pair(tmp_path, name, faces):
    """The scan (unreferenced vertices removed: they are not on the surface, and Metro-style
    vertex sampling of them would measure nothing meaningful) and a simplified copy."""
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(data_dir() / name))
    ms.meshing_remove_unreferenced_vertices()
    scan = tmp_path / f"scan_{name}.ply"
    ms.save_current_mesh(str(scan), binary=True, save_vertex_normal=False, save_vertex_color=False,
                         save_vertex_quality=False)
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=faces)
    low = tmp_path / f"low_{name}.ply"
    ms.save_current_mesh(str(low), binary=True, save_vertex_normal=False, save_vertex_color=False,
                         save_vertex_quality=False)
    return scan, low


def pymeshlab_one_sided(a, b):
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(a))
    ms.load_new_mesh(str(b))
    # maxdist large: the filter ignores samples farther than maxdist (default 5 % of diag).
    return ms.get_hausdorff_distance(sampledmesh=0, targetmesh=1, samplevert=True, sampleface=True,
                                     sampleedge=True, samplenum=SAMPLES,
                                     maxdist=pymeshlab.PercentageValue(50))


@pytest.mark.parametrize("name,faces", PAIRS)
def test_metro_agrees_with_pymeshlab(tmp_path, name, faces):
    scan, low = make_pair(tmp_path, name, faces)
    out = subprocess.run([layermesh_bin(), "metro", scan, low, "--samples", str(SAMPLES), "--json"],
                         check=True, capture_output=True, text=True).stdout
    ours = json.loads(out)
    for key, (a, b) in (("forward", (scan, low)), ("backward", (low, scan))):
        ref = pymeshlab_one_sided(a, b)
        got = ours[key]
        print(f"{name} {key}: layermesh max {got['max']:.6e} mean {got['mean']:.6e} rms {got['rms']:.6e} "
              f"n {got['samples']} | pymeshlab max {ref['max']:.6e} mean {ref['mean']:.6e} "
              f"rms {ref['RMS']:.6e} n {ref['n_samples']}")
        # The filter spaces its edge samples evenly by total length (boundary edges differ a
        # little), so its count is N within 0.01 %.
        assert got["samples"] == pytest.approx(ref["n_samples"], rel=1e-4)
        assert got["mean"] == pytest.approx(ref["mean"], rel=0.02)
        assert got["rms"] == pytest.approx(ref["RMS"], rel=0.02)
        assert got["max"] == pytest.approx(ref["max"], rel=0.01)
    assert ours["hausdorff"] == max(ours["forward"]["max"], ours["backward"]["max"])
    # Default diagonal is the first mesh's bounding-box diagonal, as pymeshlab's diag_mesh_0.
    assert ours["diagonal"] == pytest.approx(pymeshlab_one_sided(scan, low)["diag_mesh_0"], rel=1e-6)
