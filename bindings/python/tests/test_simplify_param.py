"""simplify and Param: equal to the CLI's `simplify` and `param` on the same input, .lmp round
trips, rebuild, per-point arrays, error paths."""
import numpy as np
import pytest

import layermesh as lm
from conftest import cli_json

FACES = 700  # the small horse stops at 652 with the fold guard (on by default)
FOLD = 20_000


@pytest.fixture(scope="module")
def simplified(small):
    return lm.simplify(small, FACES, fold_samples=FOLD)


def test_simplify_equals_cli(small_path, small, simplified, tmp_path):
    control, param, rep = simplified
    out, lmp = tmp_path / "c.ply", tmp_path / "c.lmp"
    ref = cli_json("simplify", small_path, "--faces", FACES, "-o", out, "--param", lmp, "--fold-samples", FOLD)
    assert rep.triangles == ref["triangles"] == FACES == control.triangle_count
    assert rep.target_reached == 1 and ref["target_reached"] is True
    for k in ("vertices", "collapses_tried", "collapses_applied", "rejected_total", "violations", "mapped",
              "initial_violations", "max_collapse_error", "fold_exactly_once_fraction", "roundtrip_max_error"):
        assert getattr(rep, k) == ref[k], k
    for k in ("topology", "flip", "quality", "unmappable", "eq10"):
        assert getattr(rep, "rejected_" + k) == ref["rejected"][k], k
    assert rep.metro_hausdorff == ref["metro"]["hausdorff"]
    assert rep.metro_forward.mean == ref["metro"]["forward"]["mean"]
    assert rep.seconds_total > 0
    cli_control = lm.Mesh.load(out)
    np.testing.assert_array_equal(control.vertices, cli_control.vertices)
    np.testing.assert_array_equal(control.triangles, cli_control.triangles)
    cli_param = lm.Param.load(lmp)
    for k in ("triangle", "alpha", "beta", "d", "status"):
        np.testing.assert_array_equal(getattr(param, k), getattr(cli_param, k), err_msg=k)


def test_param_equals_cli(small_path, small, simplified, tmp_path):
    control = simplified[0]
    cpath, lmp = tmp_path / "c.obj", tmp_path / "p.lmp"
    control.save(cpath)
    ref = cli_json("param", cpath, small_path, "-o", lmp, "--fold-samples", FOLD)
    p = lm.Param.build(control, small)
    r = p.report
    assert (r.points, r.mapped, r.outside) == (ref["points"], ref["mapped"], ref["outside"])
    assert r.max_abs_d == ref["max_abs_d"] and r.mean_abs_d == ref["mean_abs_d"]
    c = p.check(small, fold_samples=FOLD)
    for k in ("eq10_violations", "flipped", "violations", "triangles_with_unmapped_vertex",
              "fold_exactly_once_fraction", "fold_none_fraction", "fold_multiple_fraction", "roundtrip_max_error"):
        assert getattr(c, k) == ref[k], k
    flags = p.check_triangles(small)
    assert int(np.count_nonzero(flags)) == c.violations
    assert int(np.count_nonzero(flags & 1)) == c.eq10_violations
    cli = lm.Param.load(lmp)
    np.testing.assert_array_equal(p.d, cli.d)
    np.testing.assert_array_equal(p.triangle, cli.triangle)


def test_param_arrays_save_load_rebuild(small, simplified, tmp_path):
    control, param, rep = simplified
    n = small.vertex_count
    assert len(param) == n == rep.points
    assert param.triangle.dtype == np.uint32 and param.d.dtype == np.float64
    assert param.triangle.max() < control.triangle_count
    assert int((param.status == 0).sum()) == rep.mapped
    assert np.all(param.alpha >= -1e-6) and np.all(param.alpha + param.beta <= 1 + 1e-6)
    # eq 6 by hand from the arrays gives the points back
    v = control.vertices.astype(np.float64)
    nrm = control.vertex_normals().astype(np.float64)
    tri = control.triangles[param.triangle]
    a, b = param.alpha[:, None], param.beta[:, None]
    d = param.d[:, None]
    x = a * (v[tri[:, 0]] + d * nrm[tri[:, 0]]) + b * (v[tri[:, 1]] + d * nrm[tri[:, 1]]) \
        + (1 - a - b) * (v[tri[:, 2]] + d * nrm[tri[:, 2]])
    mapped = param.status == 0
    diag = small.topology().diagonal
    assert np.abs(x[mapped] - small.vertices[mapped]).max() < 1e-5 * diag
    rb = param.rebuild()
    assert np.abs(rb[mapped] - small.vertices[mapped]).max() <= rep.roundtrip_max_error + 1e-7
    # a moved control (translated; normals unchanged): the detail rides on it
    shift = np.array([0.5, -0.25, 1.0], np.float32)
    moved = lm.Mesh.from_arrays(control.vertices + shift, control.triangles)
    np.testing.assert_allclose(param.rebuild(moved)[mapped], small.vertices[mapped] + shift, atol=1e-5 * diag)
    p = tmp_path / "x.lmp"
    param.save(p)
    back = lm.Param.load(p)
    for k in ("triangle", "alpha", "beta", "d", "status"):
        np.testing.assert_array_equal(getattr(back, k), getattr(param, k))
    np.testing.assert_array_equal(back.control.vertices, control.vertices)
    # bare points give the same parameterisation as the mesh's vertices
    pts = lm.Param.build(control, np.array(small.vertices, np.float64))
    np.testing.assert_array_equal(pts.d, lm.Param.build(control, small).d)


def test_simplify_options(small):
    locked = np.array([0, 17, 123], np.int64)
    # fold_guard=0: without the guard (on by default, it stops the small horse at 652).
    c, p, r = lm.simplify(small, 300, locked_vertices=locked, fold_guard=0, metro=False, fold_samples=0, param=False)
    assert p is None and r.metro_computed == 0 and r.triangles == 300 and r.fold_samples == 0
    assert r.rejected_fold == 0
    for i in locked:  # locked vertices survive unmoved
        assert (c.vertices == small.vertices[i]).all(axis=1).any()
    u = lm.simplify(small, 300, unconstrained=True, fold_samples=0, metro=False)[2]
    assert u.rejected_unmappable == u.rejected_eq10 == 0


def test_simplify_and_param_errors(small, simplified, tmp_path):
    with pytest.raises(lm.InvalidArgument, match="stopping criterion|target"):
        lm.simplify(small)
    with pytest.raises(lm.InvalidArgument):
        lm.simplify(small, 100, locked_vertices=[small.vertex_count])
    with pytest.raises(lm.InvalidArgument):
        lm.simplify(small, 100, locked_edges=[[0, 0]])
    with pytest.raises(lm.InvalidArgument):
        lm.simplify(small, 100, max_error=-1.0)
    control, param, _ = simplified
    with pytest.raises(lm.InvalidArgument, match="maps 4002 points"):
        param.check(control)
    with pytest.raises(lm.InvalidArgument):
        param.rebuild(small)
    with pytest.raises(lm.IoError):
        lm.Param.load(tmp_path / "none.lmp")
    bad = tmp_path / "bad.lmp"
    bad.write_bytes(b"not a param file at all" * 10)
    with pytest.raises(lm.ParseError):
        lm.Param.load(bad)
    with pytest.raises(lm.InvalidArgument):
        lm.Param.build(control, small, max_abs_d=-1)
    with pytest.raises(lm.InvalidArgument, match="shape"):
        lm.Param.build(control, np.zeros((5, 2)))
