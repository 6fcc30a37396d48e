"""Run inside Blender (blender -b --factory-startup --python export_fbx_as.py -- IN.glb OUT.fbx SCALE_OPTION
[UP FORWARD]).

An FBX of IN written the way an artist's export would be: Blender's FBX exporter with its defaults (Y up,
-Z forward, or the axes UP and FORWARD given) but for ``apply_scale_options`` (FBX_SCALE_NONE, Blender's default, writes the unit as
UnitScaleFactor 100, centimetres, with the geometry in Blender units; FBX_SCALE_ALL bakes the scale into
the data instead).  tests/test_fbx.py checks that each loads at the size of IN.
"""

import sys

import bpy
import numpy

if "bool" not in numpy.__dict__:  # Debian's Blender 3.4 glTF importer still uses numpy.bool
    numpy.bool = bool

source, fbx, option, *axes = sys.argv[sys.argv.index("--") + 1:]
up, forward = axes[:2] if axes else ("Y", "-Z")
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=source)
bpy.ops.export_scene.fbx(filepath=fbx, apply_scale_options=option, axis_up=up, axis_forward=forward)
