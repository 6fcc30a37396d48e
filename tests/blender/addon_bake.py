"""Run inside Blender (blender -b --factory-startup --python addon_bake.py -- ADDONS COMMAND SAMPLE OUT.json).

Enables the add-on in ADDONS (blender_addon/), points its preferences at COMMAND, imports SAMPLE, bakes the
selection through the add-on's operator, per vertex, then (after a Smart UV Project packs every object's
islands into one layout) as a 64^2 map, then again with the bent normal and thickness maps (DirectX
normals), and records what landed on the user's own objects; after the first two bakes, the add-on's View
button opens each in ``aobake view`` (its page fetched from the URL the command prints), a viewer that
can't start says why, and the viewer stops with the add-on.
"""

import json
import os
import sys
import urllib.request

import addon_utils
import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from addon_setup import selected_model  # noqa: E402



def view() -> dict:
    """The View button: what it ran, and what its viewer served at the URL it printed."""
    import aobake_blender

    done = bpy.ops.aobake.view() == {"FINISHED"}
    process, url = aobake_blender.VIEWER["process"], aobake_blender.VIEWER.get("url")
    page = urllib.request.urlopen(url, timeout=30).read() if url else b""
    return {"done": done, "args": list(process.args), "url": url, "page": len(page),
            "html": b"<html" in page.lower()}


meshes, out = selected_model()
found = {"vertex": bpy.ops.aobake.bake(texture=0) == {"FINISHED"}, "meshes": {}}
found["view_vertex"] = view()
first = __import__("aobake_blender").VIEWER["process"]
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
found["view_texture"] = view()
found["first_stopped"] = first.poll()  # the first viewer, ended by the second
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
last = __import__("aobake_blender").VIEWER["process"]
__import__("aobake_blender").LAST["path"] = os.path.join(os.path.dirname(out), "gone.glb")
try:  # a viewer that can't start: its error, said by the button
    found["view_error"] = str(bpy.ops.aobake.view())
except RuntimeError as exc:
    found["view_error"] = str(exc)
addon_utils.disable("aobake_blender")
found["last_stopped"] = last.poll()
with open(out, "w") as fh:
    json.dump(found, fh)
