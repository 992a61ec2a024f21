"""Imports a glTF file into Blender (headless) and checks what Blender made of it against the
file's own JSON, for scripts/check_gltf.sh:

    blender -b --factory-startup --python-exit-code 1 \
        --python scripts/blender_import_check.py -- FILE.glb

Prints one line `BLENDER_IMPORT_CHECK {json}` with what Blender sees after the import
(armatures and their bone counts, mesh objects and their vertex counts, which Blender merges or
splits as it likes, actions and their frame ranges, the scene's fps) and what the file implies,
then one line per mismatch. Exits 1 on an import error or any mismatch:
- bones: the sum of the armatures' bones must equal the number of distinct skin joints;
- mesh objects: their number must equal the number of mesh nodes;
- actions: one per animation if the file has animations (each animating one armature, as
  layermesh writes them), none otherwise;
- frame ranges: every action's length (end - start) must be the samplers' time span
  (max - min) x the scene's fps within 1 frame, and its start min x fps within 1 frame;
- placement: every mesh object named after a mesh node, evaluated with its modifiers (the
  armature's skinning) must fill the box of its POSITION min/max (in Blender's z-up axes) to
  1e-4 of its size. It is evaluated in the file's node pose (the bind pose, for layermesh's
  files) when the file has no animation or when every animation's first key equals the
  animated node's TRS, at that first frame: then the skin (inverse bind matrices and joint
  nodes) must reproduce the mesh as written. Otherwise it is evaluated with the armatures at
  their rest pose, which checks the placement only.
"""

import json
import struct
import sys
import warnings

import numpy

# Debian's Blender 3.4 glTF importer uses np.bool, which numpy 1.24 removed.
with warnings.catch_warnings():
    warnings.simplefilter("ignore", FutureWarning)
    if not hasattr(numpy, "bool"):
        numpy.bool = numpy.bool_

import bpy  # noqa: E402


def glb_chunks(path):
    """The JSON (parsed) and BIN chunks of a .glb file (a .gltf file: its JSON, no BIN)."""
    with open(path, "rb") as f:
        data = f.read()
    if data[:4] != b"glTF":
        return json.loads(data.decode("utf-8-sig")), b""
    _magic, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2 or length > len(data):
        raise ValueError(f"{path}: bad GLB header (version {version}, length {length})")
    chunk_length, chunk_type = struct.unpack_from("<II", data, 12)
    if chunk_type != 0x4E4F534A:
        raise ValueError(f"{path}: the first chunk is not JSON")
    doc = json.loads(data[20 : 20 + chunk_length].decode("utf-8").rstrip(" \0"))
    at = 20 + chunk_length
    binary = b""
    if at + 8 <= length:
        bin_length, bin_type = struct.unpack_from("<II", data, at)
        if bin_type == 0x004E4942:
            binary = data[at + 8 : at + 8 + bin_length]
    return doc, binary


COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def first_element(doc, binary, index):
    """Element 0 of a float accessor (buffer 0 = the BIN chunk, no stride)."""
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    if acc["componentType"] != 5126 or view.get("buffer", 0) != 0:
        return None
    n = COMPONENTS[acc["type"]]
    at = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    return list(struct.unpack_from(f"<{n}f", binary, at))


def starts_at_node_pose(doc, binary):
    """True when every animation's first key equals the animated node's own TRS (to 1e-6),
    so that the first frame shows the file's node pose (for layermesh: the bind pose)."""
    defaults = {"translation": [0, 0, 0], "rotation": [0, 0, 0, 1], "scale": [1, 1, 1]}
    for animation in doc.get("animations", []):
        for channel in animation.get("channels", []):
            target = channel["target"]
            path = target.get("path")
            if path not in defaults or "node" not in target:
                return False
            sampler = animation["samplers"][channel["sampler"]]
            if sampler.get("interpolation", "LINEAR") == "CUBICSPLINE":
                return False
            first = first_element(doc, binary, sampler["output"])
            node = doc["nodes"][target["node"]]
            want = node.get(path, defaults[path])
            if first is None or len(first) != len(want):
                return False
            error = max(abs(a - b) for a, b in zip(first, want))
            if path == "rotation":
                error = min(error, max(abs(a + b) for a, b in zip(first, want)))
            if error > 1e-6:
                return False
    return True


def mesh_bounds(doc):
    """Per mesh node name, the box of its primitives' POSITION min/max in Blender's axes
    (glTF's y up becomes Blender's z up: (x, y, z) -> (x, -z, y))."""
    accessors = doc.get("accessors", [])
    meshes = doc.get("meshes", [])
    out = {}
    for node in doc.get("nodes", []):
        if "mesh" not in node or "name" not in node:
            continue
        lo, hi = [float("inf")] * 3, [float("-inf")] * 3
        for p in meshes[node["mesh"]].get("primitives", []):
            acc = accessors[p["attributes"]["POSITION"]]
            lo = [min(a, b) for a, b in zip(lo, acc["min"])]
            hi = [max(a, b) for a, b in zip(hi, acc["max"])]
        out[node["name"]] = ([lo[0], -hi[2], lo[1]], [hi[0], -lo[2], hi[1]])
    return out


def evaluated_bounds(obj):
    """The box of the object's evaluated vertices (modifiers, so the armature's skinning,
    applied) in world space."""
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    points = [evaluated.matrix_world @ v.co for v in mesh.vertices]
    evaluated.to_mesh_clear()
    lo = [min(p[k] for p in points) for k in range(3)]
    hi = [max(p[k] for p in points) for k in range(3)]
    return lo, hi


def expectations(doc):
    joints = set()
    for skin in doc.get("skins", []):
        joints.update(skin.get("joints", []))
    accessors = doc.get("accessors", [])
    times = []
    for animation in doc.get("animations", []):
        for sampler in animation.get("samplers", []):
            acc = accessors[sampler["input"]]
            times += [acc["min"][0], acc["max"][0]]
    return {
        "bones": len(joints),
        "mesh_objects": sum(1 for n in doc.get("nodes", []) if "mesh" in n),
        "actions": len(doc.get("animations", [])),
        "time_min": min(times) if times else None,
        "time_max": max(times) if times else None,
    }


def main():
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
    if len(argv) != 1:
        print("usage: blender -b --python blender_import_check.py -- FILE.glb")
        sys.exit(2)
    path = argv[0]
    doc, binary = glb_chunks(path)
    expected = expectations(doc)
    bounds = mesh_bounds(doc)

    # An empty scene (no default cube, camera, light), then the import.
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bpy.ops.import_scene.gltf(filepath=path)
    if "FINISHED" not in result:
        print(f"BLENDER_IMPORT_CHECK import failed: {result}")
        sys.exit(1)

    scene = bpy.context.scene
    fps = scene.render.fps / scene.render.fps_base
    seen = {
        "armatures": {o.name: len(o.data.bones) for o in scene.objects if o.type == "ARMATURE"},
        "mesh_objects": {o.name: len(o.data.vertices) for o in scene.objects if o.type == "MESH"},
        "actions": {a.name: list(a.frame_range) for a in bpy.data.actions},
        "fps": fps,
        "scene_frames": [scene.frame_start, scene.frame_end],
    }
    # Where the skinned meshes are in the file's node pose: posed at the first frame when the
    # animation starts there (or has no animation), else (placement only) at the rest pose.
    if starts_at_node_pose(doc, binary):
        pose = "node pose"
        if expected["time_min"] is not None:
            scene.frame_set(round(expected["time_min"] * fps))
    else:
        pose = "rest pose"
        for o in scene.objects:
            if o.type == "ARMATURE":
                o.data.pose_position = "REST"
    bpy.context.view_layer.update()
    seen["bounds_at"] = pose
    seen["bounds"] = {
        o.name: evaluated_bounds(o) for o in scene.objects if o.type == "MESH" and o.name in bounds
    }
    print("BLENDER_IMPORT_CHECK " + json.dumps({"file": path, "blender": seen, "expected": expected}))

    problems = []
    bones = sum(seen["armatures"].values())
    if bones != expected["bones"]:
        problems.append(f"{bones} bones in {len(seen['armatures'])} armatures, the file's skins have {expected['bones']} joints")
    if len(seen["mesh_objects"]) != expected["mesh_objects"]:
        problems.append(f"{len(seen['mesh_objects'])} mesh objects, the file has {expected['mesh_objects']} mesh nodes")
    if len(seen["actions"]) != expected["actions"]:
        problems.append(f"{len(seen['actions'])} actions, the file has {expected['actions']} animations")
    if expected["time_max"] is not None:
        span = (expected["time_max"] - expected["time_min"]) * fps
        start = expected["time_min"] * fps
        for name, (first, last) in seen["actions"].items():
            # Blender reports a one-key action as [f, f + 1].
            length = last - first if span > 0 else 0.0
            if abs(length - span) > 1.0 or abs(first - start) > 1.0:
                problems.append(
                    f"action {name!r} spans frames {first}..{last}, the samplers {expected['time_min']}..{expected['time_max']} s at {fps} fps"
                )
    for name, (lo, hi) in seen["bounds"].items():
        want_lo, want_hi = bounds[name]
        size = max(max(b - a for a, b in zip(want_lo, want_hi)), 1e-6)
        error = max(abs(a - b) for a, b in zip(lo + hi, want_lo + want_hi))
        if error > 1e-4 * size:
            problems.append(
                f"mesh {name!r} at the {pose} spans {lo}..{hi}, its POSITION {want_lo}..{want_hi} (Blender axes)"
            )
    for p in problems:
        print(f"BLENDER_IMPORT_CHECK mismatch: {p}")
    sys.exit(1 if problems else 0)


main()
