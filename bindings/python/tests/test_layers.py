"""Displacement (atlas, bake, rebuild, files), fit, skins, motion, animate_frame and
export_gltf against the CLI's `bake`, `rebuild`, `fit` and `animate` on the same inputs."""
import numpy as np
import pytest

import layermesh as lm
from conftest import cli_json, data_dir

SIZE = 256


@pytest.fixture(scope="module")
def c500(small, tmp_path_factory):
    # Without the fold guard (on by default, it stops the small horse at 652).
    control = lm.simplify(small, 500, fold_guard=0, fold_samples=1000, metro=False, param=False)[0]
    path = tmp_path_factory.mktemp("c500") / "c500.obj"
    control.save(path)
    return control, path


def test_bake_and_rebuild_equal_cli(small, small_path, c500, tmp_path):
    control, cpath = c500
    exr = tmp_path / "d.exr"
    ref = cli_json("bake", cpath, small_path, "--size", SIZE, "-o", exr)
    param = lm.Param.build(control, small)
    image, mask, atlas, rep = lm.bake(param, control, small, size=SIZE)
    assert image.shape == mask.shape == (SIZE, SIZE) and atlas.chart_count == ref["charts"]
    assert rep.coverage_fraction == ref["coverage_fraction"]
    assert (rep.covered, rep.fold, rep.ray_filled, rep.diffused, rep.empty) == (
        ref["covered_texels"], ref["fold_texels"], ref["ray_filled_texels"], ref["diffused_texels"],
        ref["empty_texels"])
    assert (rep.min_d, rep.max_d) == (ref["min_d"], ref["max_d"])
    assert rep.samples + rep.empty == SIZE * SIZE
    assert int(np.count_nonzero(mask & lm._abi.LM_BAKE_COVERED)) == rep.covered
    cli_image, cli_atlas = lm.read_displacement(exr, control)
    np.testing.assert_array_equal(cli_image, image)  # EXR holds d exactly
    np.testing.assert_array_equal(cli_atlas.uvs, atlas.uvs)
    # rebuild at level 2 and measure it against the scan, as `rebuild --against`
    out = tmp_path / "r.obj"
    rref = cli_json("rebuild", cpath, exr, "--level", 2, "-o", out, "--against", small_path)
    rebuilt = lm.rebuild(control, atlas, image, 2)
    assert (rebuilt.vertex_count, rebuilt.triangle_count) == (rref["vertices"], rref["triangles"])
    np.testing.assert_array_equal(rebuilt.vertices, lm.Mesh.load(out).vertices)
    m = lm.metro(small, rebuilt)
    assert m.hausdorff == rref["metro"]["hausdorff"] and m.forward.mean == rref["metro"]["forward"]["mean"]
    # our own files: PNG with its quantisation step, read back within half a step
    png = tmp_path / "d.png"
    step = lm.write_displacement(png, image, atlas, mask)
    assert 0 < step < (rep.max_d - rep.min_d) / 60000
    back, _ = lm.read_displacement(png, control)
    used = mask != 0
    assert np.abs(back[used] - image[used]).max() <= step / 2 * 1.01 + 1e-9
    # the same atlas from its corner UVs; the detail layer of the image at level 2
    again = lm.Atlas.from_corner_uvs(control, atlas.uvs)
    np.testing.assert_array_equal(again.charts, atlas.charts)
    layer = lm.Detail.from_image(control, atlas, image, 2)
    assert (layer.vertex_count, layer.triangle_count) == (rebuilt.vertex_count, rebuilt.triangle_count)
    np.testing.assert_array_equal(layer.triangles, rebuilt.triangles)
    with pytest.raises(lm.InvalidArgument):
        lm.rebuild(control, atlas, image, 7)
    with pytest.raises(lm.InvalidAtlas):
        lm.rebuild(small, atlas, image, 1)


def test_fit_equals_cli(small, small_path, c500, tmp_path):
    control, cpath = c500
    out = tmp_path / "fit.obj"
    ref = cli_json("fit", cpath, small_path, "-o", out)
    fitted, rep = lm.fit(control, small)
    assert rep.converged == 1 and ref["converged"] is True
    assert (rep.iterations, rep.levels) == (ref["iterations"], ref["levels"])
    assert rep.data_energy == ref["data_energy"]
    assert rep.metro.hausdorff == ref["metro"]["hausdorff"]
    np.testing.assert_array_equal(fitted.vertices, lm.Mesh.load(out).vertices)
    np.testing.assert_array_equal(fitted.triangles, control.triangles)  # topology kept
    # points in: the same fit through lm_fit (no normals), still converging onto the data
    fp, rp = lm.fit(control, small.vertices, metro=False, refine=False)
    assert rp.has_metro == 0 and rp.points_used > 0
    with pytest.raises(lm.InvalidArgument, match="unknown option"):
        lm.fit(control, small, shape_wieght=2)
    with pytest.raises(lm.InvalidArgument):
        lm.fit(control, small, anneal_rate=1.5)
    # Symmetric matching: the CLI's `fit --symmetric`, bit for bit, and not the RPM result.
    ref = cli_json("fit", cpath, small_path, "-o", out, "--symmetric", "--no-metro")
    fs, rs = lm.fit(control, small, symmetric=True, metro=False)
    assert ref["matching"] == "symmetric" and rs.iterations == ref["iterations"]
    np.testing.assert_array_equal(fs.vertices, lm.Mesh.load(out).vertices)
    assert not np.array_equal(fs.vertices, fitted.vertices)
    with pytest.raises(lm.InvalidArgument, match="choose one"):
        lm.fit(control, small, closest_point=True, symmetric=True)


def test_skin_motion_animate_export(tmp_path):
    model = data_dir() / "CesiumMan.glb"
    bvh = data_dir() / "cmu_01_01.bvh"
    ref = cli_json("animate", "--model", model, "--motion", bvh, "-o", tmp_path / "cli.glb")
    skin = lm.Skin.load(model, weld=True)
    assert skin.vertex_count == ref["control_vertices"]
    assert skin.repairs.renormalized == ref["repairs"]["renormalized"]
    skel = skin.skeleton
    assert len(skel) == ref["joints"] and -1 in skel.parents
    clip = lm.Motion.load(bvh)
    moved = clip.retarget(skel)
    assert (moved.frame_count, moved.frame_time) == (ref["frames"], ref["frame_time"])
    control = skin.control
    assert control.triangle_count == ref["control_triangles"]
    joints, weights = skin.weights()
    np.testing.assert_allclose(weights.sum(axis=1), 1, atol=1e-5)
    assert joints.max() < len(skel)
    r, t = moved.pose(0)
    posed = skin.pose(r, t)
    assert posed.shape == (skin.vertex_count, 3) and np.isfinite(posed).all()
    # the detail layer of the control over itself follows the skinned control exactly
    detail = lm.Detail.from_param(lm.Param.build(control, control), control)
    frame = lm.animate_frame(skin, detail, r, t)
    diag = control.topology().diagonal
    assert np.abs(frame - posed).max() < 1e-4 * diag
    # the same weights given back through lm_skin_create skin the same way
    again = lm.Skin.create(skel, control, joints, weights)
    assert again.repairs.renormalized == 0
    np.testing.assert_allclose(again.pose(r, t), posed, atol=1e-6 * diag)
    dq = lm.animate_frame(skin, detail, r, t, method="dqs")
    assert not np.array_equal(dq, frame)
    out = tmp_path / "py.glb"
    lm.export_gltf(out, skin, detail, moved)
    data = out.read_bytes()
    assert data[:4] == b"glTF" and len(data) > 100_000
    assert lm.Skin.load(out).vertex_count >= skin.vertex_count
    with pytest.raises(lm.InvalidArgument):
        skin.pose(r[:3], t)
    with pytest.raises(lm.InvalidArgument, match="method"):
        lm.animate_frame(skin, detail, r, t, method="nope")
    with pytest.raises(lm.ParseError):
        bad = tmp_path / "bad.bvh"
        bad.write_text("HIERARCHY\nROOT x {\n")
        lm.Motion.load(bad)


def test_skeleton_from_arrays():
    rot = np.tile([0.0, 0.0, 0.0, 1.0], (3, 1))
    tr = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0]])
    s = lm.Skeleton([-1, 0, 1], rot, tr, names=["hip", "knee", "foot"])
    assert s.names == ["hip", "knee", "foot"] and list(s.parents) == [-1, 0, 1]
    wr, wt = s.world()
    np.testing.assert_allclose(wt, [[1, 0, 0], [1, 2, 0], [1, 2, 3]])
    # a quarter turn about z at the root carries the children along
    q = rot.copy()
    q[0] = [0, 0, np.sqrt(0.5), np.sqrt(0.5)]
    _, wt2 = s.world(q, tr)
    np.testing.assert_allclose(wt2[2], [1 - 2, 0, 3], atol=1e-12)
    with pytest.raises(lm.InvalidArgument):
        lm.Skeleton([-1, 2, 1], rot, tr)  # a cycle
    with pytest.raises(lm.InvalidArgument, match="shape"):
        lm.Skeleton([-1, 0, 1], rot[:, :3], tr)
