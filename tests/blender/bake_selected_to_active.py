"""Blender's selected-to-active AO bake of a high-poly source onto a low-poly glTF, headless: the peer of
aobake's high-to-low bakes (tests/test_high_to_low.py).

    blender -b --factory-startup --python tests/blender/bake_selected_to_active.py -- \\
        LOW.glb HIGH.glb UVMAP SIZE SAMPLES DISTANCE EXTRUSION RAY OUT.npy

Imports LOW (aobake's output, so both bake the same UV layout, on the UV map UVMAP) and HIGH, bakes Cycles'
ambient occlusion (CPU, SAMPLES samples, AO distance DISTANCE) of HIGH's selected objects onto LOW (the
active one) with the cage extrusion EXTRUSION and max ray distance RAY, into a SIZE x SIZE float image
without margin, and saves its red channel as a (SIZE, SIZE) array, row 0 at the image's top (as aobake's
images): raw linear values, no colour management. The low-poly object is hidden from rays (it is the
target, not an occluder, as aobake's default --occluders high).
"""

import sys
from pathlib import Path

import bpy
import numpy

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bake_target import bake_into, cycles_ao_scene  # noqa: E402

if "bool" not in numpy.__dict__:  # Debian's Blender 3.4 importer still uses numpy.bool
    numpy.bool = bool

low, high, uv_map, size, samples, distance, extrusion, ray, out = sys.argv[sys.argv.index("--") + 1:][:9]
size, samples, distance, extrusion, ray = int(size), int(samples), float(distance), float(extrusion), float(ray)


def load(path):
    """Blender's own importer for the file's type."""
    suffix = path.lower().rsplit(".", 1)[-1]
    if suffix in ("glb", "gltf"):
        bpy.ops.import_scene.gltf(filepath=path)
    elif suffix == "ply":
        bpy.ops.import_mesh.ply(filepath=path)
    elif suffix == "obj":
        bpy.ops.wm.obj_import(filepath=path)
    else:
        raise SystemExit(f"{path}: no importer here")


bpy.ops.wm.read_factory_settings(use_empty=True)
load(low)
lows = [o for o in bpy.context.scene.objects if o.type == "MESH"]
load(high)
highs = [o for o in bpy.context.scene.objects if o.type == "MESH" and o not in lows]
scene = cycles_ao_scene(bpy, samples, distance)

target = lows[0]
target.visible_camera = target.visible_diffuse = target.visible_glossy = False
target.visible_transmission = target.visible_volume_scatter = target.visible_shadow = False
target.data.uv_layers.active = target.data.uv_layers[uv_map]
image = bpy.data.images.new("ao_bake", size, size, float_buffer=True)
bake_into(target, image, bpy)

bpy.ops.object.select_all(action="DESELECT")
for obj in highs:
    obj.select_set(True)
target.select_set(True)
bpy.context.view_layer.objects.active = target
bpy.ops.object.bake(type="AO", use_selected_to_active=True, cage_extrusion=extrusion, max_ray_distance=ray,
                    margin=0, use_clear=True)
pixels = numpy.array(image.pixels[:], dtype=numpy.float32).reshape(size, size, 4)[::-1, :, 0]
numpy.save(out, numpy.ascontiguousarray(pixels))
