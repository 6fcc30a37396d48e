"""What the add-on scripts (addon_bake.py, addon_udim.py) share, inside Blender: the add-on enabled from
ADDONS and pointed at COMMAND, MODEL imported and its meshes selected (the first active)."""

import sys

import addon_utils
import bpy
import numpy

if "bool" not in numpy.__dict__:  # Debian's Blender 3.4 glTF importer and numpy 1.24 (see inspect_import.py)
    numpy.bool = bool


def selected_model():
    """(the imported meshes, OUT.json) from the script's arguments ``-- ADDONS COMMAND MODEL OUT.json``."""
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
    return meshes, out
