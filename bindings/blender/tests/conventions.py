"""Measures which Blender modifier settings reproduce the library's rebuild (the figures of
docs/blender.md): one Layered model of nefertiti-lowres (700 faces, 1024 map), then per
setting the evaluated mesh against the scan with layermesh.metro, next to layermesh.rebuild
at the same level. Not part of the test suite (about a minute):

    bash bindings/blender/tests/run.sh   # once, to install the add-on under target/blender/user
    BLENDER_USER_SCRIPTS=$PWD/target/blender/user/scripts BLENDER_USER_CONFIG=$PWD/target/blender/user/config \
      blender -b --factory-startup --python-exit-code 1 --python bindings/blender/tests/conventions.py
"""

import os
import sys
import tempfile

import addon_utils
import bpy
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
data = os.environ.get("LAYERMESH_DATA") or os.path.join(ROOT, "..", "shared", "data")
addon_utils.enable("layermesh_blender", default_set=True)
addon = sys.modules["layermesh_blender"]
lm = addon._layermesh()


def arrays(me):
    return lm.Mesh.from_arrays(*addon.mesh_arrays(me))


for o in list(bpy.data.objects):
    bpy.data.objects.remove(o)
path = os.path.join(data, "nefertiti-lowres.obj")
bpy.ops.wm.obj_import(filepath=path, forward_axis="Y", up_axis="Z")
src = bpy.context.selected_objects[0]
scan = lm.Mesh.load(path)
bpy.context.view_layer.objects.active = src
bpy.ops.object.layermesh_layered_model(faces=700, level=3, size=1024, fold_guard=0.0)  # as measured: unguarded
lay = bpy.context.active_object
sub, disp = lay.modifiers
control = arrays(lay.data)
with tempfile.TemporaryDirectory() as tmp:
    png = os.path.join(tmp, "d.png")
    with open(png, "wb") as f:
        f.write(disp.texture.image.packed_file.data)
    with open(png + ".json", "w") as f:
        f.write(bpy.data.texts[f"{lay.name}.displacement.json"].as_string())
    image, atlas = lm.read_displacement(png, control)


def row(name, m, ref=None):
    d = m.diagonal
    cells = f"{m.forward.mean / d:.3e} / {m.backward.mean / d:.3e} | {m.forward.rms / d:.3e} / {m.backward.rms / d:.3e}"
    ratio = f"{m.forward.mean / ref.forward.mean:.2f} / {m.backward.mean / ref.backward.mean:.2f}" if ref else ""
    print(f"| {name} | {cells} | {m.hausdorff / d:.3e} | {ratio} |", flush=True)


def evaluated():
    ev = lay.evaluated_get(bpy.context.evaluated_depsgraph_get())
    m = arrays(ev.to_mesh())
    ev.to_mesh_clear()
    return m


print("| setting | mean scan->mesh / mesh->scan | RMS | Hausdorff | mean ratio to rebuild |")
print("|---|---|---|---|---|")
refs = {}
for level in (1, 2, 3, 4):
    refs[level] = lm.metro(scan, lm.rebuild(control, atlas, image, level))
    row(f"layermesh rebuild, level {level}", refs[level])
    sub.levels = level
    row(f"Blender Simple + custom normals (the add-on), level {level}", lm.metro(scan, evaluated()), refs[level])
sub.levels = 3
for scheme, direction, custom in (("SIMPLE", "NORMAL", False), ("CATMULL_CLARK", "NORMAL", False),
                                  ("CATMULL_CLARK", "CUSTOM_NORMAL", True)):
    sub.subdivision_type, disp.direction, sub.use_custom_normals = scheme, direction, custom
    row(f"level 3, {scheme} + {direction}", lm.metro(scan, evaluated()), refs[3])
sub.subdivision_type, disp.direction, sub.use_custom_normals = "SIMPLE", "CUSTOM_NORMAL", True
disp.texture.use_interpolation = False
row("level 3, the add-on's settings, texture interpolation off", lm.metro(scan, evaluated()), refs[3])
disp.texture.use_interpolation = True
disp.show_viewport = False
row("level 3, Subdivision alone (Displace off)", lm.metro(scan, evaluated()), refs[3])
