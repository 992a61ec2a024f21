"""Headless test of the add-on (run by bindings/blender/tests/run.sh):

    blender -b --factory-startup --python-exit-code 1 --python test_addon.py -- ADDON.zip

Installs the zip into $BLENDER_USER_SCRIPTS, imports a real scan, runs both operators, checks
the objects, modifiers, UVs and packed image, and measures the evaluated (subdivided +
displaced) mesh against the scan with layermesh.metro next to the library's own rebuild at
the same level from the same packed map: Blender's error must be within 2x of it."""

import os
import sys
import tempfile
import time

import bpy
import numpy as np

T0 = time.time()
SCAN = "nefertiti-lowres.obj"  # 70,000 triangles, closed
# 800: with the fold guard (on by default) the statue stops at 798 triangles, above 700.
FACES, LEVEL, SIZE = 800, 3, 1024
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))


def fail(msg):
    raise AssertionError(msg)


def check(cond, msg):
    if not cond:
        fail(msg)


def figures(name, m):
    d = m.diagonal
    print(f"{name}: mean {m.forward.mean / d:.3e} / {m.backward.mean / d:.3e}, rms {m.forward.rms / d:.3e} / "
          f"{m.backward.rms / d:.3e}, hausdorff {m.hausdorff / d:.3e} (of the diagonal, scan->mesh / mesh->scan)")


argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
check(len(argv) == 1, "usage: blender -b ... --python test_addon.py -- ADDON.zip")
zip_path = os.path.abspath(argv[0])
data = os.environ.get("LAYERMESH_DATA") or os.path.join(ROOT, "..", "shared", "data")
scan_path = os.path.join(data, SCAN)
if not os.path.isfile(scan_path):
    if os.environ.get("CI"):
        fail(f"{scan_path} is missing (set LAYERMESH_DATA)")
    print(f"SKIP: {scan_path} is missing (set LAYERMESH_DATA)")
    sys.exit(0)

# Install and enable the zip as a user would, into a throw-away user scripts directory.
scripts = os.environ.get("BLENDER_USER_SCRIPTS")
check(scripts, "BLENDER_USER_SCRIPTS must point at a temporary directory (run through run.sh)")
check(bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True) == {"FINISHED"}, "addon_install failed")
check(bpy.ops.preferences.addon_enable(module="layermesh_blender") == {"FINISHED"}, "addon_enable failed")
addon = sys.modules["layermesh_blender"]
mesh_arrays = addon.mesh_arrays  # vertices and loop triangles of a Blender mesh
check(os.path.realpath(addon.__file__).startswith(os.path.realpath(scripts)), f"installed at {addon.__file__}")
check(hasattr(bpy.types, "LAYERMESH_PT_panel"), "the sidebar panel is not registered")
lm = addon._layermesh()
print(f"add-on {addon.__file__}, layermesh {lm.__file__}, library {lm.LIBRARY_PATH}")

for o in list(bpy.data.objects):  # the factory scene's cube, camera and light
    bpy.data.objects.remove(o)

# The scan through Blender's own OBJ importer, axes as in the file (no Y-up to Z-up turn).
check(bpy.ops.wm.obj_import(filepath=scan_path, forward_axis="Y", up_axis="Z") == {"FINISHED"}, "OBJ import failed")
scan_obj = bpy.context.selected_objects[0]
scan = lm.Mesh.load(scan_path)
v, t = mesh_arrays(scan_obj.data)
check((len(v), len(t)) == (scan.vertex_count, scan.triangle_count), f"imported {len(v)} vertices, {len(t)} triangles")
check(np.allclose(v.min(0), scan.vertices.min(0)) and np.allclose(v.max(0), scan.vertices.max(0)), "import moved the scan")


def run(op, **props):
    bpy.context.view_layer.objects.active = scan_obj
    t = time.time()
    r = op(**props)
    print(f"{op.idname_py()}({props}): {r} in {time.time() - t:.1f} s")
    return r


# 1. Injective decimate: a control mesh object of FACES triangles.
check(run(bpy.ops.object.layermesh_injective_decimate, faces=FACES) == {"FINISHED"}, "decimate failed")
ctrl = bpy.data.objects.get(f"{scan_obj.name}.control")
check(ctrl is not None and ctrl.type == "MESH", "no control object")
check(len(ctrl.data.polygons) == FACES and all(len(p.vertices) == 3 for p in ctrl.data.polygons),
      f"control has {len(ctrl.data.polygons)} faces")
check(ctrl.matrix_world == scan_obj.matrix_world, "control lost the scan's transform")

# 2. Layered model: control + UVs + packed map + Subdivision (Simple) + Displace.
check(run(bpy.ops.object.layermesh_layered_model, faces=FACES, level=LEVEL, size=SIZE) == {"FINISHED"}, "layered failed")
lay = bpy.data.objects.get(f"{scan_obj.name}.layered")
check(lay is not None, "no layered object")
me = lay.data
check(len(me.polygons) == FACES, f"layered control has {len(me.polygons)} faces")
check([u.name for u in me.uv_layers] == ["layermesh"], f"UV layers {list(me.uv_layers.keys())}")
uv = np.empty(len(me.loops) * 2, np.float32)
me.uv_layers["layermesh"].data.foreach_get("uv", uv)
check(uv.min() >= 0 and uv.max() <= 1 and np.ptp(uv) > 0.5, "UVs outside [0, 1] or collapsed")
check([m.type for m in lay.modifiers] == ["SUBSURF", "DISPLACE"], f"modifiers {[m.type for m in lay.modifiers]}")
sub, disp = lay.modifiers
check(sub.subdivision_type == "SIMPLE" and sub.levels == LEVEL and sub.render_levels == LEVEL, "subdivision settings")
img = disp.texture.image
check(img.packed_file is not None and img.packed_file.size > 0, "displacement image not packed")
check(img.filepath_raw == f"//{lay.name}.displacement.png", f"image path {img.filepath_raw}")
check(tuple(img.size) == (SIZE, SIZE) and img.colorspace_settings.name == "Non-Color", "image size or colour space")
check(disp.texture_coords == "UV" and disp.uv_layer == "layermesh" and disp.direction == "CUSTOM_NORMAL", "displace")
sidecar = bpy.data.texts.get(f"{lay.name}.displacement.json")
check(sidecar is not None, "sidecar text missing")
check(np.isclose(disp.strength, lay["layermesh_scale"] * 65535, rtol=1e-6), "strength is not scale x 65535")
check(np.isclose(disp.mid_level * disp.strength, -lay["layermesh_offset"], rtol=1e-5), "mid level from offset")

# 3. An error from the library is reported and makes nothing: three triangles on one edge.
bad = bpy.data.meshes.new("bad")
bad.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1)], [], [(0, 1, 2), (1, 0, 3), (0, 1, 4)])
bad_obj = bpy.data.objects.new("bad", bad)
bpy.context.collection.objects.link(bad_obj)
bpy.context.view_layer.objects.active = bad_obj
n_objects = len(bpy.data.objects)
try:  # an operator's ERROR report reaches a script as RuntimeError with its message
    bpy.ops.object.layermesh_layered_model(faces=2)
    fail("a non-manifold mesh did not fail")
except RuntimeError as e:
    check("is not manifold" in str(e), f"the library's message was not reported: {e}")
check(len(bpy.data.objects) == n_objects, "a failed operator left an object")

# 4. Saved and opened again: the map must come from the .blend (the operator's PNG is gone).
lay_name = lay.name
with tempfile.TemporaryDirectory() as tmp:
    blend = os.path.join(tmp, "layered.blend")
    check(bpy.ops.wm.save_as_mainfile(filepath=blend) == {"FINISHED"}, "save failed")
    check(bpy.ops.wm.open_mainfile(filepath=blend) == {"FINISHED"}, "open failed")
    lay = bpy.data.objects[lay_name]
    me = lay.data
    img = lay.modifiers["Displace"].texture.image
    sidecar = bpy.data.texts[f"{lay_name}.displacement.json"]
    check(img.packed_file is not None and tuple(img.size) == (SIZE, SIZE), "the packed image did not survive a save")

    # 5. The evaluated mesh against the scan, next to the library's rebuild of the same map.
    dg = bpy.context.evaluated_depsgraph_get()
    ev = lay.evaluated_get(dg)
    ev_v, ev_t = mesh_arrays(ev.to_mesh())
    ev.to_mesh_clear()
    evaluated = lm.Mesh.from_arrays(ev_v, ev_t)
    control = lm.Mesh.from_arrays(*mesh_arrays(me))
    png = os.path.join(tmp, "displacement.png")
    with open(png, "wb") as f:
        f.write(img.packed_file.data)
    with open(png + ".json", "w") as f:
        f.write(sidecar.as_string())
    image, atlas = lm.read_displacement(png, control)
reference = lm.rebuild(control, atlas, image, LEVEL)
print(f"evaluated: {evaluated.vertex_count} vertices, {evaluated.triangle_count} triangles; "
      f"rebuild: {reference.vertex_count} vertices, {reference.triangle_count} triangles")
m_blender = lm.metro(scan, evaluated)
m_ref = lm.metro(scan, reference)
m_control = lm.metro(scan, control)
figures("control mesh (no detail)", m_control)
figures(f"Blender evaluated, level {LEVEL}", m_blender)
figures(f"layermesh rebuild, level {LEVEL}", m_ref)
for what in ("mean", "rms"):
    for side in ("forward", "backward"):
        b, r = getattr(getattr(m_blender, side), what), getattr(getattr(m_ref, side), what)
        print(f"ratio Blender / rebuild, {side} {what}: {b / r:.3f}")
        check(b <= 2 * r, f"Blender's {side} {what} {b:.4g} is more than 2x the rebuild's {r:.4g}")
# The detail must show: the displaced mesh much closer than the bare control.
check(m_blender.forward.mean < 0.5 * m_control.forward.mean, "the displacement does not bring the detail")
print(f"blender add-on test passed in {time.time() - T0:.1f} s")
