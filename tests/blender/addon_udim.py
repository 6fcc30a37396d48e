"""Run inside Blender (blender -b --factory-startup --python addon_udim.py -- ADDONS COMMAND MODEL OUT.json).

Enables the add-on in ADDONS, points it at COMMAND, imports MODEL (UVs in UDIM tiles), bakes a 64^2 map
through the add-on's operator and records the image each material got: a tiled image, its tiles and sizes.
"""

import json
import os
import sys

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from addon_setup import selected_model  # noqa: E402

meshes, out = selected_model()
found = {"texture": bpy.ops.aobake.bake(texture=64, thickness=True) == {"FINISHED"}, "materials": {}}
for material in {s.material for o in meshes for s in o.material_slots if s.material}:
    record = {}
    for name in ("aobake AO", "aobake thickness"):
        node = material.node_tree.nodes.get(name) if material.use_nodes else None
        image = node.image if node else None
        record[name] = None if image is None else {
            "source": image.source, "file": image.filepath, "packed": bool(image.packed_files),
            "tiles": [[t.number, list(t.size)] for t in image.tiles]}
    found["materials"][material.name] = record
with open(out, "w") as fh:
    json.dump(found, fh)
