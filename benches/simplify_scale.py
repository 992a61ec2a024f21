"""Injective simplification at scale beside CGAL (issue 18, goal 2): the horse after K midpoint
subdivisions (K = 2: 1,551,456 triangles), simplified to N triangles by `layermesh simplify`
and by CGAL's Garland-Heckbert edge_collapse on the same OBJ, one after the other; prints both
times, the ratio, layermesh's peak memory, and its 1-thread time when --threads-compare is given
(with a byte comparison of the two outputs).

    bash benches/simplify_vs_peers.sh --runs 1      # once: builds target/peer-bench/simplify_peers
    python3 benches/simplify_scale.py [--subdivisions 2] [--faces 10000] [--threads-compare] [--million]

Reference: Successive Self-Parameterization's published 185 s for 1,187,520 -> 10,000 (one
thread). Scratch files go to target/scale-bench. Takes minutes (about 8 on the development
machine for the default)."""
import argparse
import json
import os
import pathlib
import subprocess
import tempfile
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]


def read_ply(path):
    """Binary little-endian PLY with float x y z (and maybe more float vertex properties) and
    uchar-int face lists, as horse.ply is."""
    with open(path, "rb") as f:
        header = []
        while True:
            line = f.readline().decode("ascii").strip()
            header.append(line)
            if line == "end_header":
                break
        nv = nf = 0
        props = 0
        for line in header:
            w = line.split()
            if w[:2] == ["element", "vertex"]:
                nv = int(w[2])
            elif w[:2] == ["element", "face"]:
                nf = int(w[2])
            elif w[:2] == ["property", "float"] and nf == 0:
                props += 1
        if "format binary_little_endian 1.0" not in header or props < 3:
            sys.exit(f"{path}: expected a binary little-endian PLY with float vertices")
        v = np.frombuffer(f.read(nv * 4 * props), dtype="<f4").reshape(nv, props)[:, :3].astype(np.float64)
        faces = np.frombuffer(f.read(nf * 13), dtype=np.dtype([("n", "u1"), ("i", "<i4", 3)]))
        if not (faces["n"] == 3).all():
            sys.exit(f"{path}: only triangles are supported")
        return v, faces["i"].astype(np.int64)


def subdivide(v, t):
    """One midpoint subdivision: each triangle into four, shared edge midpoints."""
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    mid = len(v) + inverse.reshape(-1)
    v2 = np.vstack([v, (v[unique[:, 0]] + v[unique[:, 1]]) / 2])
    m = len(t)
    a, b, c = t[:, 0], t[:, 1], t[:, 2]
    ab, bc, ca = mid[:m], mid[m : 2 * m], mid[2 * m :]
    return v2, np.concatenate(
        [np.stack(x, 1) for x in ([a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca])]
    )


def run_measured(cmd, cwd=None):
    """Runs cmd; returns (stdout, wall seconds, the child's own peak RSS in MiB)."""
    with tempfile.TemporaryFile() as out:
        start = time.perf_counter()
        child = subprocess.Popen([str(c) for c in cmd], cwd=cwd, stdout=out)
        _, status, usage = os.wait4(child.pid, 0)
        wall = time.perf_counter() - start
        child.returncode = os.waitstatus_to_exitcode(status)
        if child.returncode != 0:
            sys.exit(f"{cmd[0]} failed with status {child.returncode}")
        out.seek(0)
        return out.read().decode(), wall, usage.ru_maxrss / 1024


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subdivisions", type=int, default=2)
    ap.add_argument("--faces", type=int, default=10000)
    ap.add_argument("--threads-compare", action="store_true", help="also run layermesh on 1 thread")
    ap.add_argument("--million", action="store_true",
                    help="also run the 1 M-triangle test against the definition (simplify::tests::a_million_triangles_to_10000)")
    args = ap.parse_args()
    data = pathlib.Path(os.environ.get("LAYERMESH_DATA", ROOT.parent / "shared" / "data"))
    peers = ROOT / "target" / "peer-bench" / "simplify_peers"
    cli = ROOT / "target" / "release" / "layermesh"
    for p, how in [(peers, "bash benches/simplify_vs_peers.sh --runs 1"), (cli, "cargo build --release")]:
        if not p.exists():
            sys.exit(f"{p} is missing: run {how} first")
    out = ROOT / "target" / "scale-bench"
    out.mkdir(parents=True, exist_ok=True)
    v, t = read_ply(data / "horse.ply")
    for _ in range(args.subdivisions):
        v, t = subdivide(v, t)
    obj = out / f"horse-sub{args.subdivisions}.obj"
    with open(obj, "w") as f:
        f.write("".join("v %.9g %.9g %.9g\n" % tuple(p) for p in v.astype(np.float32)))
        f.write("".join("f %d %d %d\n" % tuple(x) for x in t + 1))
    print(f"input: horse.ply after {args.subdivisions} midpoint subdivisions: {len(v)} vertices, {len(t)} triangles -> {args.faces}")

    text, _, cgal_peak = run_measured([peers, obj, "--faces", args.faces, "--runs", 1, "--tools", "cgal_gh"], cwd=out)
    cgal = json.loads(text.strip().splitlines()[-1])["seconds"][0]
    print(f"CGAL GH: {cgal:.2f} s (its process: peak {cgal_peak:.0f} MiB, with the OBJ reading)")

    results = {}
    for threads in [2, 1] if args.threads_compare else [2]:
        control = out / f"control-{threads}.obj"
        text, wall, peak = run_measured(
            [cli, "simplify", obj, "--faces", args.faces, "-o", control, "--no-metro",
             "--fold-samples", 0, "--threads", threads, "--json"]
        )
        r = json.loads(text)
        results[threads] = (wall, control)
        print(
            f"layermesh injective, {threads} thread{'s' if threads > 1 else ''}: {wall:.2f} s wall (setup {r['seconds_by_phase']['setup']:.2f}, "
            f"collapse {r['seconds_by_phase']['collapse']:.2f}), peak {peak:.0f} MiB, "
            f"{r['triangles']} triangles, stop {r['stop']}, mapped {r['mapped_fraction']:.4f}, "
            f"violations {r['violations']} (the input's own {r['initial_violations']}); / CGAL {wall / cgal:.2f}x (goal <= 3)"
        )
    if args.threads_compare:
        (w2, c2), (w1, c1) = results[2], results[1]
        same = c1.read_bytes() == c2.read_bytes()
        print(f"1 thread / 2 threads: {w1 / w2:.2f}x (goal >= 1.6); outputs byte-identical: {same}")
    print("SSP (Liu et al. 2020) published: 1,187,520 -> 10,000 in 185 s, one thread")
    if args.million:
        t0 = time.time()
        subprocess.run(["cargo", "test", "--release", "--lib", "simplify::tests::a_million_triangles_to_10000",
                        "--", "--ignored", "--nocapture"], cwd=ROOT, check=True)
        print(f"the 1 M-triangle test against the definition passed in {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
