"""Run inside Blender (blender -b --factory-startup --python addon_bake.py -- ADDONS COMMAND SAMPLE OUT.json).

Enables the add-on in ADDONS (blender_addon/), points its preferences at COMMAND, imports SAMPLE, bakes the
selection through the add-on's operator, per vertex, then (after a Smart UV Project packs every object's
islands into one layout) as a 64^2 map, then again with the bent normal and thickness maps (DirectX
normals), and records what landed on the user's own objects.
"""

import json
import os
import sys

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from addon_setup import selected_model  # noqa: E402

meshes, out = selected_model()
found = {"vertex": bpy.ops.aobake.bake(texture=0) == {"FINISHED"}, "meshes": {}}
for o in meshes:
    attribute = o.data.color_attributes.get("AO")
    values = [attribute.data[i].color[0] for i in range(len(attribute.data))] if attribute else []
    found["meshes"][o.name] = {"domain": attribute.domain if attribute else None, "loops": len(o.data.loops),
                               "values": len(values), "min": min(values, default=None),
                               "max": max(values, default=None)}
bpy.ops.object.mode_set(mode="EDIT")
bpy.ops.mesh.select_all(action="SELECT")
bpy.ops.uv.smart_project(island_margin=0.02)
bpy.ops.object.mode_set(mode="OBJECT")
found["texture"] = bpy.ops.aobake.bake(texture=64) == {"FINISHED"}
found["materials"] = {}
for material in {s.material for o in meshes for s in o.material_slots if s.material}:
    node = material.node_tree.nodes.get("aobake AO") if material.use_nodes else None
    image = node.image if node else None
    pixels = list(image.pixels)[0::4] if image else []
    found["materials"][material.name] = {"image": image.name if image else None,
                                         "size": list(image.size) if image else None,
                                         "packed": bool(image and image.packed_file),
                                         "min": min(pixels, default=None), "max": max(pixels, default=None)}
found["maps"] = bpy.ops.aobake.bake(texture=64, bent_normal=True, thickness=True,
                                    normal_format="directx") == {"FINISHED"}
for material in {s.material for o in meshes for s in o.material_slots if s.material}:
    for name in ("aobake bent normal", "aobake thickness"):
        node = material.node_tree.nodes.get(name)
        image = node.image if node else None
        pixels = list(image.pixels) if image else []
        found["materials"][material.name][name] = {
            "size": list(image.size) if image else None, "packed": bool(image and image.packed_file),
            "file": os.path.basename(image.filepath) if image else None,
            "green": pixels[1::4], "red": pixels[0::4]}
with open(out, "w") as fh:
    json.dump(found, fh)
