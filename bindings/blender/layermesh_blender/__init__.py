"""layermesh for Blender: injective decimation and layered models (control mesh + displacement
map) of the active mesh, on the layermesh Python package (bindings/python)."""

bl_info = {
    "name": "layermesh",
    "author": "layermesh",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "View3D > Object menu, and Sidebar > layermesh",
    "description": "Injective decimation and layered models (control mesh + displacement map) of scans",
    "category": "Object",
}

import json
import os
import sys
import tempfile
import threading

import bpy
import numpy as np
from bpy.props import FloatProperty, IntProperty

# Blender's Displace modifier reads a 16-bit PNG as value = code / 65535.
PNG_CODES = 65535


def _layermesh():
    """The layermesh package: the copy build_zip.py put into the zip (_vendor/), else whatever
    Blender's Python can import."""
    vendor = os.path.join(os.path.dirname(__file__), "_vendor")
    if os.path.isdir(vendor) and vendor not in sys.path:
        sys.path.insert(0, vendor)
    import layermesh

    return layermesh


def mesh_arrays(me):
    """The vertices ((n, 3) float32, local coordinates) and Blender's own loop triangles
    ((m, 3) uint32) of a Blender mesh; the tests measure evaluated meshes with it too."""
    me.calc_loop_triangles()
    v = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", v)
    t = np.empty(len(me.loop_triangles) * 3, np.uint32)
    me.loop_triangles.foreach_get("vertices", t)
    return v.reshape(-1, 3), t.reshape(-1, 3)


def _scan_mesh(lm, obj):
    """The object's mesh data (modifiers not applied, local coordinates) as a layermesh Mesh."""
    return lm.Mesh.from_arrays(*mesh_arrays(obj.data))


def _new_object(context, source, name, mesh):
    """A new object of a layermesh Mesh, with the source's transform (both work in its local
    coordinates), linked next to it and made active."""
    me = bpy.data.meshes.new(name)
    me.from_pydata(mesh.vertices.tolist(), [], mesh.triangles.tolist())
    me.update()
    obj = bpy.data.objects.new(name, me)
    obj.matrix_world = source.matrix_world.copy()
    context.collection.objects.link(obj)
    source.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj
    return obj


def _run(wm, lo, hi, fn):
    """fn(progress) on a worker thread: the library calls progress from its own threads, where
    bpy must not be used, so this (main) thread polls the fraction and shows it in lo..hi."""
    state = {"fraction": 0.0}
    out = {}

    def work():
        try:
            out["value"] = fn(lambda f: state.__setitem__("fraction", f))
        except BaseException as e:  # re-raised on the main thread
            out["error"] = e

    worker = threading.Thread(target=work)
    worker.start()
    while worker.is_alive():
        worker.join(0.1)
        wm.progress_update(lo + (hi - lo) * state["fraction"])
    if "error" in out:
        raise out["error"]
    return out["value"]


class _LayermeshOperator:
    """What both operators share: the simplification options, poll, and execute with progress
    and the library's errors reported; each defines make()."""

    bl_options = {"REGISTER", "UNDO"}

    faces: IntProperty(name="Target faces", description="Triangles of the control mesh", default=1000, min=4)
    fold_guard: FloatProperty(
        name="Fold guard",
        description="Also refuse collapses whose normal-volume map folds for |d| up to this factor "
        "times the largest |d| of the scan points around each triangle (default 1); 0 = off",
        default=1.0,
        min=0.0,
    )

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and obj.type == "MESH"

    def execute(self, context):
        wm = context.window_manager
        wm.progress_begin(0, 100)
        try:
            lm = _layermesh()
        except ImportError as e:
            wm.progress_end()
            self.report({"ERROR"}, f"the layermesh Python package is not importable in Blender: {e}")
            return {"CANCELLED"}
        try:
            self.make(context, lm, wm)
        except (lm.Error, OSError, ValueError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        finally:
            wm.progress_end()
        return {"FINISHED"}

    def simplify(self, lm, wm, scan, hi):
        control, param, rep = _run(
            wm, 0, hi, lambda p: lm.simplify(scan, self.faces, fold_guard=self.fold_guard, metro=False, progress=p)
        )
        if not rep.target_reached:
            self.report({"WARNING"}, f"stopped at {control.triangle_count} triangles (target {self.faces})")
        return control, param


class LAYERMESH_OT_injective_decimate(_LayermeshOperator, bpy.types.Operator):
    """Decimate the active mesh by injective edge collapses into a new control mesh object"""

    bl_idname = "object.layermesh_injective_decimate"
    bl_label = "Injective decimate"

    def make(self, context, lm, wm):
        src = context.active_object
        control, _ = self.simplify(lm, wm, _scan_mesh(lm, src), 100)
        _new_object(context, src, f"{src.name}.control", control)
        self.report({"INFO"}, f"{control.triangle_count} triangles")


class LAYERMESH_OT_layered_model(_LayermeshOperator, bpy.types.Operator):
    """Make a layered model of the active mesh: a control mesh with UVs and Subdivision +
    Displace modifiers driven by its baked displacement map (packed into the .blend)"""

    bl_idname = "object.layermesh_layered_model"
    bl_label = "Layered model"

    level: IntProperty(name="Subdivision level", description="Levels of the Subdivision modifier", default=3, min=0, max=6)
    size: IntProperty(name="Image size", description="Displacement map width and height", default=1024, min=64, max=8192)

    def make(self, context, lm, wm):
        src = context.active_object
        scan = _scan_mesh(lm, src)
        control, param = self.simplify(lm, wm, scan, 80)
        image, mask, atlas, _ = _run(wm, 80, 95, lambda p: lm.bake(param, control, scan, size=self.size, progress=p))
        name = f"{src.name}.layered"
        obj = _new_object(context, src, name, control)
        me = obj.data
        # The atlas's corner UVs, in loop order (from_pydata keeps the triangles' corners).
        me.uv_layers.new(name="layermesh").data.foreach_set("uv", atlas.uvs.ravel())
        # The library displaces along the blend of its area-weighted vertex normals: carried
        # as custom normals, which the Subdivision modifier interpolates for the Displace one.
        me.polygons.foreach_set("use_smooth", [True] * len(me.polygons))
        me.use_auto_smooth = True
        me.auto_smooth_angle = np.pi
        me.normals_split_custom_set_from_vertices(control.vertex_normals().tolist())

        with tempfile.TemporaryDirectory() as tmp:
            png = os.path.join(tmp, f"{name}.png")
            lm.write_displacement(png, image, atlas, mask)
            with open(png + ".json") as f:
                sidecar = f.read()
            img = bpy.data.images.load(png)
            img.name = f"{name}.displacement"
            img.colorspace_settings.name = "Non-Color"  # codes, not colours
            img.pack()
            # Not the temporary file: where Unpack writes it, next to the .blend.
            img.filepath_raw = f"//{name}.displacement.png"
        # The sidecar (scale, offset, atlas) kept in the .blend too, for the library's tools.
        text = bpy.data.texts.new(f"{name}.displacement.json")
        text.write(sidecar)
        side = json.loads(sidecar)

        tex = bpy.data.textures.new(f"{name}.displacement", type="IMAGE")
        tex.image = img
        tex.extension = "EXTEND"  # clamp at the border, as the library does
        sub = obj.modifiers.new("Subdivision", "SUBSURF")
        sub.subdivision_type = "SIMPLE"  # the library subdivides linearly (midpoints), no smoothing
        sub.levels = sub.render_levels = self.level
        sub.uv_smooth = "NONE"  # UVs linear too, as the atlas
        sub.use_custom_normals = True
        disp = obj.modifiers.new("Displace", "DISPLACE")
        disp.texture = tex
        disp.texture_coords = "UV"
        disp.uv_layer = "layermesh"
        disp.direction = "CUSTOM_NORMAL"
        # d = offset + scale * code and Blender moves by (code / 65535 - mid_level) * strength.
        disp.strength = side["scale"] * PNG_CODES
        disp.mid_level = -side["offset"] / disp.strength if disp.strength else 0.0
        obj["layermesh_scale"] = side["scale"]
        obj["layermesh_offset"] = side["offset"]
        self.report({"INFO"}, f"{control.triangle_count} triangles, {self.size}x{self.size} map")


class LAYERMESH_PT_panel(bpy.types.Panel):
    """The two operators in the 3D viewport's sidebar (N), tab "layermesh"."""

    bl_label = "layermesh"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "layermesh"

    def draw(self, context):
        col = self.layout.column()
        col.operator(LAYERMESH_OT_injective_decimate.bl_idname)
        col.operator(LAYERMESH_OT_layered_model.bl_idname)


def _menu(self, context):
    self.layout.separator()
    self.layout.operator(LAYERMESH_OT_injective_decimate.bl_idname)
    self.layout.operator(LAYERMESH_OT_layered_model.bl_idname)


_classes = (LAYERMESH_OT_injective_decimate, LAYERMESH_OT_layered_model, LAYERMESH_PT_panel)


def register():
    for c in _classes:
        bpy.utils.register_class(c)
    bpy.types.VIEW3D_MT_object.append(_menu)


def unregister():
    bpy.types.VIEW3D_MT_object.remove(_menu)
    for c in reversed(_classes):
        bpy.utils.unregister_class(c)
