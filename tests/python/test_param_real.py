"""Normal-volume parameterisation of real scans over control meshes made from them by another
simplifier (pymeshlab's quadric edge collapse, defaults: not injective by construction), with
the injectivity and consistent fold tests. The configurations are those of
../shared/research/peer-baselines.md, whose independent checker measured, for pymeshlab_qec:

  horse -> 504        eq10 144, flips 198, fold once 0.9973 / >1 0.0011 / none 0.0016
  nefertiti -> 84     eq10 614, flips 532, fold once 0.9976
  nefertiti -> 1000   eq10 225, flips 230, fold once 0.9890
  bunny -> 500        eq10 78,  flips 75,  fold once 0.9072 (open scan: holes)

Every scan vertex must map (the peers' checker mapped all of them too), the round trip must
be exact (<= 1e-5 of the diagonal), and the counts must be of the peers' order: these controls
are not injective, and a check that found nothing wrong with them would be broken. (Measured:
eq10 and flip counts equal the checker's in all four cases.)"""
import json
import subprocess

import pymeshlab
import pytest

from conftest import data_dir, layermesh_bin

# (scan, target faces, (eq10, flips, fold once) measured by the independent checker)
CASES = [
    ("horse.ply", 504, (144, 198, 0.9973)),
    ("nefertiti-lowres.obj", 84, (614, 532, 0.9976)),
    ("nefertiti-lowres.obj", 1000, (225, 230, 0.9890)),
    ("bun_zipper.ply", 500, (78, 75, 0.9072)),
]


def save(ms, path):
    ms.save_current_mesh(str(path), binary=True, save_vertex_normal=False, save_vertex_color=False,
                         save_vertex_quality=False)


@pytest.mark.parametrize("name,faces,peer", CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_scan_over_a_simplified_control(tmp_path, name, faces, peer):
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(data_dir() / name))
    ms.meshing_merge_close_vertices()
    ms.meshing_remove_unreferenced_vertices()
    scan = tmp_path / "scan.ply"
    save(ms, scan)
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=faces)
    control = tmp_path / "control.ply"
    save(ms, control)
    out = subprocess.run(
        [str(layermesh_bin()), "param", str(control), str(scan), "--json", "-o", str(tmp_path / "p.lmp")],
        capture_output=True, text=True, check=True)
    r = json.loads(out.stdout)
    tris = r["detail_triangles"]
    print(f"\n{name} -> {faces}: mapped {r['mapped_fraction']:.4f}, eq10 {r['eq10_violations']}, "
          f"flipped {r['flipped']}, violations {r['violations']} of {tris}, fold once "
          f"{r['fold_exactly_once_fraction']:.4f} / none {r['fold_none_fraction']:.4f} / more "
          f"{r['fold_multiple_fraction']:.4f}, max|d|/diag {r['max_abs_d_relative']:.4f}, round trip "
          f"{r['roundtrip_max_error_relative']:.2e}, build {r['build_seconds']:.3f} s, check "
          f"{r['check_seconds']:.3f} s (peer checker: eq10 {peer[0]}, flips {peer[1]}, once {peer[2]})")
    assert r["mapped_fraction"] == 1.0
    assert r["triangles_with_unmapped_vertex"] == 0
    assert r["roundtrip_max_error_relative"] <= 1e-5
    # Of the independent checker's order (same simplifier, same data; small differences come
    # from the simplifier's build and from sampling).
    assert 0.5 * peer[0] <= r["eq10_violations"] <= 2 * peer[0]
    assert 0.5 * peer[1] <= r["flipped"] <= 2 * peer[1]
    assert max(r["eq10_violations"], r["flipped"]) <= r["violations"] <= r["eq10_violations"] + r["flipped"]
    # The checker counts fewer samples as exactly-once on the open bunny (0.907 vs our 0.988)
    # and statue-1000 (0.989 vs 0.997); on horse and statue-84 the two agree within 0.0005.
    # Ours decides "maps back" by the crossing point's own normal-volume mapping (DESIGN.md);
    # peer-baselines.md does not spell out the checker's rule, so only a floor is asserted.
    assert r["fold_exactly_once_fraction"] >= peer[2] - 0.005
    assert r["fold_exactly_once_fraction"] < 1.0
    total = r["fold_exactly_once_fraction"] + r["fold_none_fraction"] + r["fold_multiple_fraction"]
    assert abs(total - 1.0) < 1e-9
