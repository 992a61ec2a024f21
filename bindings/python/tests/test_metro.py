"""metro: the CLI's numbers on the same inputs, an independent implementation (pymeshlab's
Hausdorff filter), determinism."""
import pytest

import layermesh as lm
from conftest import cli_json

SAMPLES = 200_000


@pytest.fixture(scope="module")
def ours(horse, low):
    return lm.metro(horse, low, samples=SAMPLES)


def test_metro_equals_cli(horse_path, low_path, ours):
    ref = cli_json("metro", horse_path, low_path, "--samples", SAMPLES)
    for side in ("forward", "backward"):
        got = getattr(ours, side)
        for k in ("max", "mean", "rms", "samples"):
            assert getattr(got, k) == ref[side][k], (side, k)  # deterministic: bit-identical
    assert ours.hausdorff == ref["hausdorff"] and ours.diagonal == ref["diagonal"]
    assert ours.forward.samples > SAMPLES  # vertices + edges + faces


def test_metro_against_pymeshlab(horse_path, low_path, ours):
    pymeshlab = pytest.importorskip("pymeshlab")
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(horse_path))
    ms.load_new_mesh(str(low_path))
    ref = ms.get_hausdorff_distance(sampledmesh=0, targetmesh=1, samplevert=True, sampleface=True, sampleedge=True,
                                    samplenum=SAMPLES, maxdist=pymeshlab.PercentageValue(50))
    # Tolerances of tests/python (issue 2): mean and RMS within 2 %, max within 1 %.
    assert ours.forward.max == pytest.approx(ref["max"], rel=0.01)
    assert ours.forward.mean == pytest.approx(ref["mean"], rel=0.02)
    assert ours.forward.rms == pytest.approx(ref["RMS"], rel=0.02)
    assert ours.diagonal == pytest.approx(ref["diag_mesh_0"], rel=1e-6)


def test_metro_options(horse, low):
    a = lm.metro(low, horse, samples=20_000, seed=7, threads=1)
    b = lm.metro(low, horse, samples=20_000, seed=7, threads=2)
    c = lm.metro(low, horse, samples=20_000, seed=8)
    assert a == b  # any thread count, same result
    assert a != c and a.forward.samples == c.forward.samples
    no_edges = lm.metro(low, horse, samples=20_000, seed=7, edge_samples=0)
    assert no_edges.forward.samples == a.forward.samples - 20_000
    assert a.forward.samples == 20_000 + 20_000 + low.vertex_count
    m = lm.metro(low, horse, samples=20_000, diagonal="metro")
    assert m.diagonal > a.diagonal


def test_metro_errors(low):
    with pytest.raises(lm.InvalidArgument, match="diagonal"):
        lm.metro(low, low, diagonal="nope")
    with pytest.raises(lm.InvalidArgument, match="no samples"):
        lm.metro(low, low, vertices=False, faces=False, edges=False)
    with pytest.raises(lm.InvalidArgument, match="layermesh.Mesh"):
        lm.metro(low, "low.ply")
    with pytest.raises(lm.InvalidArgument):
        lm.metro(low, low, threads=100_000)
