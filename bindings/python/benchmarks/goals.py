#!/usr/bin/env python3
"""The two goals of bindings/python/README.md, measured:

(a) layermesh.metro(horse, control) against the `seconds` the CLI reports for
    `layermesh metro horse.ply control.ply --json` (the same inputs and default options;
    the CLI times the Metro call alone, loading excluded), runs interleaved, medians;
(b) Mesh.from_arrays on a 1,000 x 1,000 grid (1 M vertices, 1,996,002 triangles) from
    float32 and from float64 arrays, medians.

    python3 bindings/python/benchmarks/goals.py [--runs N] [--control PATH]

The control defaults to the horse decimated by pymeshlab to 5,000 triangles (written to
$TMPDIR). Needs the CLI (LAYERMESH_BIN or target/release/layermesh)."""
import argparse
import json
import os
import pathlib
import statistics
import subprocess
import tempfile
import time

import numpy as np

import layermesh as lm

ROOT = pathlib.Path(__file__).resolve().parents[3]
DATA = pathlib.Path(os.environ.get("LAYERMESH_DATA", ROOT.parent / "shared" / "data"))
BIN = os.environ.get("LAYERMESH_BIN", str(ROOT / "target" / "release" / "layermesh"))


def control_of_horse(faces=5000):
    import pymeshlab

    out = pathlib.Path(tempfile.gettempdir()) / f"horse-{faces}.ply"
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(DATA / "horse.ply"))
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=faces, preservetopology=True)
    ms.save_current_mesh(str(out), binary=True, save_vertex_normal=False, save_vertex_color=False,
                         save_vertex_quality=False)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--control")
    args = ap.parse_args()
    horse_path = DATA / "horse.ply"
    control_path = pathlib.Path(args.control) if args.control else control_of_horse()
    horse, control = lm.Mesh.load(horse_path), lm.Mesh.load(control_path)
    print(f"(a) metro {horse_path.name} ({horse.triangle_count} triangles) vs {control_path.name} "
          f"({control.triangle_count} triangles), default options, {args.runs} runs each, interleaved")
    py, cli = [], []
    lm.metro(horse, control)  # warm-up (thread pool, page cache)
    for _ in range(args.runs):
        t0 = time.perf_counter()
        r = lm.metro(horse, control)
        py.append(time.perf_counter() - t0)
        out = subprocess.run([BIN, "metro", str(horse_path), str(control_path), "--json"], check=True,
                             capture_output=True, text=True).stdout
        ref = json.loads(out)
        cli.append(ref["seconds"])
        assert r.hausdorff == ref["hausdorff"] and r.forward.mean == ref["forward"]["mean"]
    mp, mc = statistics.median(py), statistics.median(cli)
    print(f"    python  median {mp:.3f} s  runs {', '.join(f'{x:.3f}' for x in py)}")
    print(f"    cli     median {mc:.3f} s  runs {', '.join(f'{x:.3f}' for x in cli)}")
    print(f"    ratio python / cli = {mp / mc:.3f}  (goal <= 1.05)")

    n = 1000
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2)
    v32 = np.concatenate([g, np.zeros((n * n, 1))], 1).astype(np.float32)
    v32[:, 2] = np.sin(v32[:, 0] * 0.01) * np.cos(v32[:, 1] * 0.01)
    v64 = v32.astype(np.float64)
    i = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]).reshape(-1).astype(np.uint32)
    tris = np.concatenate([np.stack([i, i + n, i + 1], 1), np.stack([i + 1, i + n, i + n + 1], 1)])
    print(f"(b) Mesh.from_arrays: {n * n} vertices, {len(tris)} triangles (uint32), {args.runs * 3} runs")
    wide = np.zeros((n * n, 4), np.float32)
    wide[:, :3] = v32
    tris64 = tris.astype(np.int64)
    cases = (
        ("float32", v32, tris),
        ("float64", v64, tris),
        ("float32 rows of an (n, 4) array", wide[:, :3], tris),
        ("float64, int64 triangles", v64, tris64),
        ("float64 Fortran order (copied)", np.asfortranarray(v64), tris),
    )
    for name, v, t in cases:
        ts = []
        for _ in range(args.runs * 3):
            t0 = time.perf_counter()
            m = lm.Mesh.from_arrays(v, t)
            ts.append(time.perf_counter() - t0)
            del m
        print(f"    {name:32s} median {statistics.median(ts) * 1e3:.1f} ms  (min {min(ts) * 1e3:.1f}, "
              f"max {max(ts) * 1e3:.1f})  goal <= 10 ms")


if __name__ == "__main__":
    main()
