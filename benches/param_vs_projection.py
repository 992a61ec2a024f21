"""Normal-volume mapping of ~1M points onto a ~5K-triangle control, against closest-point
projection of the same points with the same BVH type in the same process.

    python3 benches/param_vs_projection.py [SCAN] [--faces 5000] [--subdivide 2] [--runs 5]

SCAN (default ../shared/data/horse.ply) is welded; its control is made by pymeshlab's quadric
edge collapse; the point set is SCAN's vertices after midpoint subdivisions (horse: 775,730
points after 2). Prints the medians (wall and CPU time), points per second, the ratio, peak
memory and a checksum of all the parameters (equal checksums: bit-identical results)."""
import argparse
import pathlib
import subprocess
import tempfile

import pymeshlab

ROOT = pathlib.Path(__file__).resolve().parents[1]

p = argparse.ArgumentParser()
p.add_argument("scan", nargs="?", default=str(ROOT.parent / "shared" / "data" / "horse.ply"))
p.add_argument("--faces", type=int, default=5000)
p.add_argument("--subdivide", type=int, default=2)
p.add_argument("--runs", type=int, default=5)
a = p.parse_args()

with tempfile.TemporaryDirectory() as tmp:
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(a.scan)
    ms.meshing_merge_close_vertices()
    ms.meshing_remove_unreferenced_vertices()
    scan = pathlib.Path(tmp) / "scan.ply"
    ms.save_current_mesh(str(scan), binary=True, save_vertex_normal=False)
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=a.faces)
    control = pathlib.Path(tmp) / "control.ply"
    ms.save_current_mesh(str(control), binary=True, save_vertex_normal=False)
    subprocess.run(["cargo", "bench", "--bench", "param_vs_projection", "--", str(control), str(scan),
                    "--subdivide", str(a.subdivide), "--runs", str(a.runs)], cwd=ROOT, check=True)
