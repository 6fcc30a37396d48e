"""Run inside Blender (blender -b --factory-startup --python addon_udim.py -- ADDONS COMMAND MODEL OUT.json).

Enables the add-on in ADDONS, points it at COMMAND, imports MODEL (UVs in UDIM tiles), bakes a 64^2 map
through the add-on's operator and records the image each material got: a tiled image, its tiles and sizes.
"""

import json
import sys

import addon_utils
import bpy
import numpy

if "bool" not in numpy.__dict__:  # Debian's Blender 3.4 glTF importer and numpy 1.24 (see inspect_import.py)
    numpy.bool = bool

addons, command, model, out = sys.argv[sys.argv.index("--") + 1:][:4]
bpy.ops.wm.read_factory_settings(use_empty=True)
sys.path.insert(0, addons)
addon_utils.enable("aobake_blender", default_set=True, handle_error=None)
bpy.context.preferences.addons["aobake_blender"].preferences.command = command
bpy.ops.import_scene.gltf(filepath=model)
meshes = [o for o in bpy.data.objects if o.type == "MESH"]
for o in bpy.data.objects:
    o.select_set(o.type == "MESH")
bpy.context.view_layer.objects.active = meshes[0]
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
