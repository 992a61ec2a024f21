#!/usr/bin/env python3
"""Benchmark: layermesh's lm_metro (through the C ABI, ctypes) against pymeshlab's Hausdorff
filter, on the same mesh pair, at the same sample count, in the same process.

Pair: horse.ply (96,966 triangles) and a 5,000-triangle quadric simplification of it made by
pymeshlab. Both sides sample every vertex, N edge samples and N face samples per direction
(N = 1,000,000 by default). Times exclude file loading; each tool's time covers both
directions, including building its search structure. Prints medians over --runs runs and the
ratio. Usage: python3 benches/metro_vs_pymeshlab.py [--samples N] [--runs R] [--threads T]"""
import argparse
import ctypes
import os
import pathlib
import statistics
import tempfile
import time

import pymeshlab

ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = pathlib.Path(os.environ.get("LAYERMESH_DATA", ROOT.parent / "shared" / "data"))


class LmDistanceStats(ctypes.Structure):
    _fields_ = [("max", ctypes.c_double), ("mean", ctypes.c_double), ("rms", ctypes.c_double),
                ("samples", ctypes.c_uint64)]


class LmMetroOptions(ctypes.Structure):
    _fields_ = [("size", ctypes.c_uint32), ("flags", ctypes.c_uint32), ("face_samples", ctypes.c_uint64),
                ("edge_samples", ctypes.c_uint64), ("seed", ctypes.c_uint64), ("diagonal", ctypes.c_uint32),
                ("num_threads", ctypes.c_uint32), ("progress", ctypes.c_void_p),
                ("progress_user", ctypes.c_void_p)]


class LmMetroReport(ctypes.Structure):
    _fields_ = [("size", ctypes.c_uint32), ("reserved0", ctypes.c_uint32), ("forward", LmDistanceStats),
                ("backward", LmDistanceStats), ("hausdorff", ctypes.c_double), ("diagonal", ctypes.c_double)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=0)
    args = ap.parse_args()

    lib = ctypes.CDLL(os.environ.get("LAYERMESH_LIBRARY", ROOT / "target" / "release" / "liblayermesh.so"))
    lib.lm_mesh_load.argtypes = [ctypes.c_char_p, ctypes.POINTER(ctypes.c_void_p)]
    lib.lm_metro_options_default.restype = LmMetroOptions
    lib.lm_metro.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.POINTER(LmMetroOptions),
                             ctypes.POINTER(LmMetroReport)]
    lib.lm_last_error_message.restype = ctypes.c_char_p
    lib.lm_mesh_destroy.argtypes = [ctypes.c_void_p]

    tmp = pathlib.Path(tempfile.mkdtemp())
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(DATA / "horse.ply"))
    scan = tmp / "scan.ply"
    ms.save_current_mesh(str(scan), binary=True, save_vertex_normal=False)
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=5000)
    low = tmp / "low.ply"
    ms.save_current_mesh(str(low), binary=True, save_vertex_normal=False)

    handles = []
    for p in (scan, low):
        h = ctypes.c_void_p()
        if lib.lm_mesh_load(str(p).encode(), ctypes.byref(h)) != 0:
            raise SystemExit(lib.lm_last_error_message().decode())
        handles.append(h)
    opts = lib.lm_metro_options_default()
    opts.face_samples = args.samples
    opts.edge_samples = args.samples
    opts.num_threads = args.threads

    ours, theirs = [], []
    for _ in range(args.runs):
        rep = LmMetroReport(size=ctypes.sizeof(LmMetroReport))
        t = time.perf_counter()
        st = lib.lm_metro(handles[0], handles[1], ctypes.byref(opts), ctypes.byref(rep))
        ours.append(time.perf_counter() - t)
        if st != 0:
            raise SystemExit(lib.lm_last_error_message().decode())
        pair = pymeshlab.MeshSet()
        pair.load_new_mesh(str(scan))
        pair.load_new_mesh(str(low))
        t = time.perf_counter()
        fw = hausdorff(pair, 0, 1, args.samples)
        bw = hausdorff(pair, 1, 0, args.samples)
        theirs.append(time.perf_counter() - t)
    for h in handles:
        lib.lm_mesh_destroy(h)

    mo, mt = statistics.median(ours), statistics.median(theirs)
    print(f"pair: horse.ply (96,966 tri) vs quadric 5,000-tri simplification; {args.samples:,} face + "
          f"{args.samples:,} edge samples + all vertices per direction; threads={args.threads or os.cpu_count()}")
    print(f"layermesh lm_metro : median {mo:.3f} s over {args.runs} runs (min {min(ours):.3f}, max {max(ours):.3f}); "
          f"forward max {rep.forward.max:.4e} mean {rep.forward.mean:.4e}, backward max {rep.backward.max:.4e}")
    print(f"pymeshlab hausdorff: median {mt:.3f} s over {args.runs} runs (min {min(theirs):.3f}, max {max(theirs):.3f}); "
          f"forward max {fw['max']:.4e} mean {fw['mean']:.4e}, backward max {bw['max']:.4e}")
    print(f"ratio pymeshlab / layermesh: {mt / mo:.2f}x")


def hausdorff(ms, sampled, target, n):
    return ms.get_hausdorff_distance(sampledmesh=sampled, targetmesh=target, samplevert=True, sampleedge=True,
                                     sampleface=True, samplenum=n, maxdist=pymeshlab.PercentageValue(50))


if __name__ == "__main__":
    main()
