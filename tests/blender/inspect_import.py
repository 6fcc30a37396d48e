"""Run inside Blender (blender -b --factory-startup --python inspect_import.py -- FILE OUT.json).

Imports FILE with Blender's own glTF importer and records where a user would find the AO: per material,
the image linked to the occlusion input of the importer's glTF settings group; per mesh, the colour
attributes with their per-corner values.  A bent normal map aobake named in a material's extras (Blender
keeps glTF extras as custom properties) is wired as a tangent-space normal map, as a user would: an Image
Texture (Non-Color) into a Normal Map node on the UV map the extras name, into the BSDF's Normal; what was
built is recorded.
"""

import json
import os
import sys

import bpy
import numpy

# Debian's Blender 3.4 glTF importer still uses numpy.bool, which Debian's numpy 1.24 no longer has: the
# importer fails on any mesh without this alias (a packaging mismatch, not a property of the file).
if "bool" not in numpy.__dict__:
    numpy.bool = bool

path, out = sys.argv[sys.argv.index("--") + 1:][:2]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=path)

materials = {}
for mat in bpy.data.materials:
    if not mat.use_nodes:
        continue
    found = None
    for node in mat.node_tree.nodes:
        if node.type == "GROUP" and node.node_tree is not None and "glTF" in node.node_tree.name:
            socket = node.inputs.get("Occlusion")
            if socket is not None and socket.is_linked:
                link = socket.links[0]
                src = link.from_node
                # the importer puts a Separate RGB between the image and the socket
                while src.type != "TEX_IMAGE" and src.inputs and src.inputs[0].is_linked:
                    src = src.inputs[0].links[0].from_node
                if src.type == "TEX_IMAGE" and src.image is not None:
                    img = src.image
                    found = {"group": node.node_tree.name, "image": img.name, "size": list(img.size),
                             "uv_map": None}
                    vec = src.inputs.get("Vector")
                    if vec is not None and vec.is_linked and vec.links[0].from_node.type == "UVMAP":
                        found["uv_map"] = vec.links[0].from_node.uv_map
                    px = list(img.pixels[:])
                    ch = img.channels
                    found["mean_red"] = sum(px[0::ch]) / max(len(px) // ch, 1)
    materials[mat.name] = found

meshes = {}
for obj in bpy.data.objects:
    if obj.type != "MESH":
        continue
    mesh = obj.data
    attrs = {}
    for attr in getattr(mesh, "color_attributes", []):
        values = [tuple(d.color)[:3] for d in attr.data]
        attrs[attr.name] = {"domain": attr.domain, "count": len(values),
                            "mean": [sum(v[k] for v in values) / max(len(values), 1) for k in range(3)],
                            "min": min((min(v) for v in values), default=None)}
    meshes[obj.name] = {"colors": attrs, "uv_maps": [uv.name for uv in mesh.uv_layers],
                        "vertices": len(mesh.vertices), "materials": [m.name for m in mesh.materials if m]}

bent_maps = {}  # the bent normal maps aobake named in extras, wired as tangent-space normal maps
for mat in bpy.data.materials:
    extras = mat.get("aobake")
    bent = extras.get("bentNormal") if extras is not None else None
    if bent is None:
        continue
    bent = bent.to_dict() if hasattr(bent, "to_dict") else dict(bent)
    image = bpy.data.images.load(os.path.join(os.path.dirname(path), bent["uri"]))
    image.colorspace_settings.name = "Non-Color"
    tree = mat.node_tree
    texture = tree.nodes.new("ShaderNodeTexImage")
    texture.image = image
    normal = tree.nodes.new("ShaderNodeNormalMap")
    normal.space = "TANGENT"
    users = [o for o in bpy.data.objects if o.type == "MESH" and any(s.material == mat for s in o.material_slots)]
    uv_maps = [uv.name for uv in users[0].data.uv_layers] if users else []
    k = int(bent.get("texCoord", 0))
    normal.uv_map = uv_maps[k] if k < len(uv_maps) else ""
    tree.links.new(texture.outputs["Color"], normal.inputs["Color"])
    bsdf = next((n for n in tree.nodes if n.type == "BSDF_PRINCIPLED"), None)
    if bsdf is not None:
        tree.links.new(normal.outputs["Normal"], bsdf.inputs["Normal"])
    bent_maps[mat.name] = {"uri": bent["uri"], "space": bent.get("space"), "size": list(image.size),
                       "channels": image.channels, "normal_map_space": normal.space, "uv_map": normal.uv_map,
                       "uv_maps": uv_maps, "linked": bool(bsdf is not None and bsdf.inputs["Normal"].is_linked),
                       "has_data": bool(image.has_data), "colorspace": image.colorspace_settings.name,
                       "valid_links": all(link.is_valid for link in tree.links)}

with open(out, "w") as fh:
    json.dump({"materials": materials, "meshes": meshes, "bent_maps": bent_maps, "blender": bpy.app.version_string},
              fh, indent=1)
