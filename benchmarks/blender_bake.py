"""Blender's Cycles AO bake of a glTF, headless: the peer of benchmarks/perf.py (not part of the package).

    blender -b --factory-startup --python benchmarks/blender_bake.py -- IN.glb UVMAP SIZE SAMPLES DISTANCE OUT.json

Imports IN.glb with Blender's own importer, bakes ambient occlusion (Cycles, CPU, the machine's threads)
of every mesh into one SIZE x SIZE image on the UV map named UVMAP (the layout aobake baked, so both bake
the same texels), AO distance DISTANCE (aobake's radius), SAMPLES samples, margin 16; writes the seconds
of the bake call itself and of the whole script to OUT.json.
"""

import json
import sys
import time
from pathlib import Path

started = time.perf_counter()

import bpy  # noqa: E402
import numpy  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "blender"))
from bake_target import bake_into, cycles_ao_scene  # noqa: E402

if "bool" not in numpy.__dict__:  # Debian's Blender 3.4 importer still uses numpy.bool (see tests/blender)
    numpy.bool = bool

path, uv_map, size, samples, distance, out = sys.argv[sys.argv.index("--") + 1:][:6]
size, samples, distance = int(size), int(samples), float(distance)

bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=path)
scene = cycles_ao_scene(bpy, samples, distance)

image = bpy.data.images.new("ao_bake", size, size, float_buffer=False)
meshes = [o for o in scene.objects if o.type == "MESH"]
for obj in meshes:
    if uv_map in obj.data.uv_layers:
        obj.data.uv_layers.active = obj.data.uv_layers[uv_map]
    bake_into(obj, image)
bpy.ops.object.select_all(action="DESELECT")
for obj in meshes:
    obj.select_set(True)
bpy.context.view_layer.objects.active = meshes[0]

bake_start = time.perf_counter()
bpy.ops.object.bake(type="AO", margin=16, use_clear=True)
bake_seconds = time.perf_counter() - bake_start

with open(out, "w") as fh:
    json.dump({"bake": bake_seconds, "script": time.perf_counter() - started, "objects": len(meshes),
               "blender": bpy.app.version_string, "threads": scene.render.threads}, fh)
