#!/usr/bin/env python3
"""Checks pipeline results (issue 8): every output file is there, the report lists every stage,
the error falls with the level and stays below the stated bounds at the top level.

    check_pipeline_reports.py DIR...

The bounds (of the scan's diagonal, at the highest level) are about twice the figures measured
on each run (docs/pipeline.md); a directory not listed here gets the loosest one.
"""
import json
import os
import sys

STAGES = ["load", "control", "param", "displacement", "levels", "skin", "animation", "pictures", "report"]
# name: (forward mean, backward mean, forward rms) bounds at the top level
BOUNDS = {
    "no-template": (6e-4, 6e-4, 1e-3),  # quick demo, level 2: 3.3e-4 / 2.7e-4 / 4.7e-4
    "template": (3e-4, 3e-4, 5e-4),  # quick demo, level 2: 1.4e-4 / 1.0e-4 / 2.1e-4
    "horse": (3e-4, 3e-4, 4e-4),  # horse.ply, 504 faces, level 3: 1.3e-4 / 1.1e-4 / 2.0e-4
    "smpl": (3e-4, 3e-3, 1e-3),  # SMPL + CesiumMan, level 3: 1.0e-4 / 1.2e-3 / 4.6e-4
}


def check(d):
    with open(os.path.join(d, "report.json")) as f:
        r = json.load(f)
    problems = []
    names = [s["name"] for s in r["stages"]]
    if names != STAGES:
        problems.append(f"stages {names}")
    levels = r["levels"]
    top = levels[-1]["level"]
    files = ["control.obj", "param.lmp", "displacement.png", "displacement.png.json", "displacement.exr",
             "displacement.exr.json", "model.glb", "layered.glb", "report.md"]
    files += [f"level{l}.obj" for l in range(top + 1)]
    files += [f"pictures/{p}.png" for p in ["scan", "control", f"level{top}", "error", "displacement", "frame0"]]
    problems += [f"missing {f}" for f in files if not os.path.isfile(os.path.join(d, f))]
    fwd = [l["metro"]["forward"]["mean_relative"] for l in levels]
    if any(b >= a for a, b in zip(fwd, fwd[1:])):
        problems.append(f"the forward mean error does not fall with the level: {fwd}")
    fm, bm, fr = BOUNDS.get(os.path.basename(os.path.normpath(d)), (1e-3, 5e-3, 2e-3))
    m = levels[-1]["metro"]
    got = (m["forward"]["mean_relative"], m["backward"]["mean_relative"], m["forward"]["rms_relative"])
    for what, value, bound in zip(["forward mean", "backward mean", "forward rms"], got, (fm, bm, fr)):
        if not value < bound:
            problems.append(f"level {top} {what} {value:.3e} is not below {bound:.1e}")
    print(f"{d}: {r['path']}, level {top}: forward mean {got[0]:.3e}, backward mean {got[1]:.3e}, "
          f"forward rms {got[2]:.3e}; {r['seconds']:.1f} s" + ("" if not problems else " -- FAIL"))
    for p in problems:
        print(f"  {p}")
    return not problems


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    ok = [check(d) for d in sys.argv[1:]]
    sys.exit(0 if all(ok) else 1)
