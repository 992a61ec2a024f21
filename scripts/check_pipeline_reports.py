#!/usr/bin/env python3
"""Checks pipeline results (issue 8): every output file is there, the report lists every stage,
the error falls with the level and stays below the stated bounds at the top level. A
multiple-view run (`pipeline --views`, path "views", issue 23) without the displacement layer is
checked for its own stages and files, the hull's reprojection IoU and the fitted control's
distance to the hull instead.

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
    # horse.ply, the default 1500 faces with the fold guard, level 3: 8.0e-5 / 7.8e-5 / 1.2e-4
    # (1000 faces, where the guard stops the horse: 2.1e-4 / 1.5e-4 / 3.1e-4; 504 faces without
    # the guard: 1.3e-4 / 1.1e-4 / 2.0e-4)
    "horse": (1.6e-4, 1.6e-4, 2.4e-4),
    # SMPL + CesiumMan, level 3, automatic 1024 map (the level's spacing), symmetric fit:
    # 7.9e-5 / 1.06e-4 / 1.56e-4 (at 256: 1.5e-4 / 1.8e-4 / 2.6e-4; robust point matching:
    # 1.8e-4 / 1.3e-3 / 4.0e-4; before the fit's refinement: 2.4e-4 / 1.3e-3 / 8.3e-4)
    "smpl": (1.6e-4, 2.2e-4, 3.2e-4),
}


# name: bound on layered.glb / the scan as binary PLY (issue 17's compact goal: at most 1/5)
SIZE_BOUNDS = {
    "horse": 0.2,  # default 512 map, PNG step 6.4e-5, 16-bit weights: 0.129
}

# name: bound on the largest detail edge stretch over the control's, in the library's frames
# and in model.glb (issue 17's no-tearing goal: at most 1.5)
TEARING_BOUNDS = {
    "smpl": 1.5,  # its own walk: 1.477 in the library's frames, 1.489 in model.glb
}


VIEWS_STAGES = ["hull", "load", "control", "skin", "animation", "pictures", "report"]
# name: bound on the fitted control's forward mean distance to the hull (of its diagonal)
VIEWS_BOUNDS = {
    "views": 1e-3,  # quick demo, 8-camera ring at 512 px: see docs/hull.md
}


def check_views(d, r):
    problems = []
    names = [s["name"] for s in r["stages"]]
    if names != VIEWS_STAGES:
        problems.append(f"stages {names}")
    if r["displacement_layer"]["built"] or not r["displacement_layer"]["skipped_because"]:
        problems.append(f"displacement_layer {r['displacement_layer']}")
    files = ["hull.ply", "control.obj", "model.glb", "layered.glb", "report.md"]
    files += [f"pictures/{p}.png" for p in ["scan", "control", "error", "frame0"]]
    problems += [f"missing {f}" for f in files if not os.path.isfile(os.path.join(d, f))]
    problems += [f"written without a layer: {f}" for f in ["param.lmp", "displacement.png", "level0.obj"]
                 if os.path.exists(os.path.join(d, f))]
    hull = r["stages"][0]["figures"]
    iou = min(v["reprojection_iou"] for v in hull["views"])
    if not iou >= 0.99:
        problems.append(f"the hull's worst reprojection IoU {iou:.4f} is below 0.99")
    control = next(s for s in r["stages"] if s["name"] == "control")["figures"]
    fit = control["metro_to_data"]["forward_mean_relative"]
    bound = VIEWS_BOUNDS.get(os.path.basename(os.path.normpath(d)), 5e-3)
    if not fit < bound:
        problems.append(f"the fitted control's mean distance to the hull {fit:.3e} is not below {bound:.1e}")
    if control.get("fit_matching") != "closest point":
        problems.append(f"fit_matching {control.get('fit_matching')}")
    print(f"{d}: views, {len(hull['views'])} views, hull {hull['triangles']} triangles, worst IoU {iou:.4f}; "
          f"control -> hull mean {fit:.3e}; {r['seconds']:.1f} s" + ("" if not problems else " -- FAIL"))
    for p in problems:
        print(f"  {p}")
    return not problems


def check(d):
    with open(os.path.join(d, "report.json")) as f:
        r = json.load(f)
    if r["path"] == "views" and not r["displacement_layer"]["built"]:
        return check_views(d, r)
    problems = []
    names = [s["name"] for s in r["stages"]]
    # A views run with --displacement: the hull stage, then the scan path's stages.
    expected = ["hull"] + STAGES if r["path"] == "views" else STAGES
    if names != expected:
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
    # Tearing (issue 17): measured in the library's frames and in model.glb as a viewer skins
    # it, which agree on the control mesh; with a template, the control deforms like it.
    anim = next(s for s in r["stages"] if s["name"] == "animation")["figures"]
    stretch = {k: anim.get(k) for k in ["detail_stretch_max", "control_stretch_max", "glb_detail_stretch_max",
                                        "glb_control_stretch_max", "control_to_template_stretch_p999"]}
    if any(stretch[k] is None or not stretch[k] >= 1.0 for k in list(stretch)[:4]):
        problems.append(f"stretch figures missing or below 1: {stretch}")
        stretch = {k: v or float("nan") for k, v in stretch.items()}
    elif abs(stretch["glb_control_stretch_max"] / stretch["control_stretch_max"] - 1) > 1e-3:
        problems.append(f"model.glb's control stretch differs from the library's: {stretch}")
    # Issue 17 asks for 1.25x; the symmetric fit gives 1.48 on SMPL (robust point matching 1.06,
    # but it folded the chest): a regression guard until the goal is met.
    if r["path"] == "template" and not (stretch["control_to_template_stretch_p999"] or 9) <= 1.6:
        problems.append(f"the control deforms more than 1.6x the template: {stretch}")
    tearing_bound = TEARING_BOUNDS.get(os.path.basename(os.path.normpath(d)))
    for key in ["detail_to_control_stretch", "glb_detail_to_control_stretch"]:
        if tearing_bound is not None and not anim.get(key, 9) <= tearing_bound:
            problems.append(f"{key} is {anim.get(key)}, not at most {tearing_bound}")
    if "layered_to_scan_ratio" not in r["sizes"]:
        problems.append("sizes.layered_to_scan_ratio missing")
    size_bound = SIZE_BOUNDS.get(os.path.basename(os.path.normpath(d)))
    if size_bound is not None and not r["sizes"].get("layered_to_scan_ratio", 9) <= size_bound:
        problems.append(f"layered.glb is {r['sizes'].get('layered_to_scan_ratio')} of the scan's PLY, "
                        f"not at most {size_bound}")
    print(f"{d}: {r['path']}, level {top}: forward mean {got[0]:.3e}, backward mean {got[1]:.3e}, "
          f"forward rms {got[2]:.3e}; {r['seconds']:.1f} s; stretch detail/control "
          f"{stretch['detail_stretch_max']:.2f}/{stretch['control_stretch_max']:.2f} (model.glb "
          f"{stretch['glb_detail_stretch_max']:.2f}/{stretch['glb_control_stretch_max']:.2f}); layered/scan "
          f"{r['sizes'].get('layered_to_scan_ratio', float('nan')):.3f}" + ("" if not problems else " -- FAIL"))
    for p in problems:
        print(f"  {p}")
    return not problems


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    ok = [check(d) for d in sys.argv[1:]]
    sys.exit(0 if all(ok) else 1)
