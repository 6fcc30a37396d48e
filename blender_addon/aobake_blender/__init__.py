"""aobake for Blender: bake ambient occlusion of the selected objects with the installed ``aobake`` command.

Object > Bake AO with aobake (or F3, "Bake AO with aobake"). The selection is exported to a temporary GLB
(modifiers applied), baked in the background by the command set in the add-on's preferences (the progress
shows in the status bar), and the result is put back on your own objects:

- vertex AO: a colour attribute ``AO`` (corner domain, linear float), on every selected mesh;
- texture AO: the map on the UVs the bake used (your own: a bake that would need new UVs is refused), packed
  into the .blend, in an Image Texture node ``aobake AO`` of each of the objects' materials (objects without
  one get a material ``aobake AO``), wired into the glTF exporter's Occlusion socket where the material has
  one, so a glTF export carries it.

Object > View AO bake in aobake opens the last bake in aobake's web viewer (``aobake view``: orbit, AO on, off
and alone, the calcAO demo's sky and back lights) in your browser: a vertex bake's GLB, or a texture bake's
map on your UVs through its report.  It stops when the next one starts, or with Blender.

Installs as a Blender extension (4.2 and later: ``blender_manifest.toml``) or as a legacy add-on (``bl_info``).
"""


import atexit
import json
import os
import re
import shlex
import subprocess
import tempfile
import threading
import time

import bpy

bl_info = {
    "name": "aobake",
    "author": "aobake",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "View3D > Object > Bake AO with aobake",
    "description": "Bake ambient occlusion of the selected objects with the aobake command",
    "category": "Object",
}

STAGES = ("load", "uv", "samples", "sdf", "ao", "write")
LAST = {}    # the last bake's result, as "aobake view" reads it: {"path": the vertex bake's GLB, or the report}
VIEWER = {}  # the running "aobake view": {"process": Popen}


class AobakePreferences(bpy.types.AddonPreferences):
    bl_idname = __package__ or __name__

    command: bpy.props.StringProperty(
        name="aobake command", default="aobake",
        description="The aobake command line to run (a path, or e.g. 'python /path/to/cli.py')")

    def draw(self, context):
        self.layout.prop(self, "command")


def _preferences(context):
    addon = context.preferences.addons.get(__package__ or __name__)
    return addon.preferences if addon else None


def _command(context) -> list[str]:
    prefs = _preferences(context)
    return shlex.split(prefs.command if prefs and prefs.command else "aobake")


def export_selection(path: str) -> None:
    """The selected objects as a GLB at ``path`` (modifiers applied, Y up), names kept."""
    bpy.ops.export_scene.gltf(filepath=path, export_format="GLB", use_selection=True, export_apply=True,
                              export_yup=True, export_animations=False)


MAP_NODES = {"bent-normal": ("_bent", "aobake bent normal"), "thickness": ("_thickness", "aobake thickness")}


def bake_arguments(src: str, out: str, report: str, texture: int, radius_fraction: float,
                   maps: tuple = ("ao",), normal_format: str = "opengl") -> list[str]:
    """The command's arguments: ``maps`` beside AO as ``--maps`` (docs/maps.md), ``normal_format`` with a bent
    normal map (the command refuses it without one)."""
    args = ["bake", src, out, "--report", report, "-v", "--radius-fraction", f"{radius_fraction:g}"]
    if len(maps) > 1:
        args += ["--maps", ",".join(maps)]
        if "bent-normal" in maps and normal_format != "opengl":
            args += ["--normal-format", normal_format]
    # a vertex bake's GLB is read back by Blender's importer, which decodes no meshopt (and Draco only where
    # Blender ships its library): plain glTF, whatever the command's default
    return args + (["--texture", str(texture)] if texture else ["--compress", "none"])


def apply_vertex_ao(objects, baked_glb: str) -> int:
    """Each selected mesh gets a corner colour attribute ``AO`` read from the baked GLB's COLOR_0 (matched by
    object name and nearest vertex); returns how many meshes got one."""
    from mathutils import kdtree

    before = set(bpy.data.objects)
    active = bpy.context.view_layer.objects.active
    bpy.ops.import_scene.gltf(filepath=baked_glb)
    imported = [o for o in bpy.data.objects if o not in before]
    # the importer's copies take the originals' names with a ".001"-style suffix
    by_name = {re.sub(r"\.\d{3}$", "", o.name): o for o in imported if o.type == "MESH"}
    done = 0
    for obj in objects:
        source = by_name.get(obj.name) or next((o for o in imported if o.type == "MESH" and
                                                o.data.name.startswith(obj.data.name)), None)
        if source is None or not source.data.color_attributes:
            continue
        colours = source.data.color_attributes[0]
        points = [v.co for v in source.data.vertices]
        tree = kdtree.KDTree(len(points))
        for i, co in enumerate(points):
            tree.insert(co, i)
        tree.balance()
        if colours.domain == "CORNER":  # the importer keeps glTF's per-vertex colours per corner
            per_vertex = [None] * len(points)
            for loop in source.data.loops:
                per_vertex[loop.vertex_index] = colours.data[loop.index].color[0]
        else:
            per_vertex = [c.color[0] for c in colours.data]
        mesh = obj.data
        if "AO" in mesh.color_attributes:
            mesh.color_attributes.remove(mesh.color_attributes["AO"])
        target = mesh.color_attributes.new("AO", "FLOAT_COLOR", "CORNER")
        for loop in mesh.loops:
            _, index, _ = tree.find(mesh.vertices[loop.vertex_index].co)
            ao = per_vertex[index] if per_vertex[index] is not None else 1.0
            target.data[loop.index].color = (ao, ao, ao, 1.0)
        done += 1
    for obj in imported:
        bpy.data.objects.remove(obj, do_unlink=True)
    for obj in objects:  # the user's selection and active object, as they were
        obj.select_set(True)
    bpy.context.view_layer.objects.active = active
    return done


def apply_texture_ao(objects, report: dict) -> int:
    """The baked map(s) into an Image Texture node ``aobake AO`` of the objects' materials; returns how many
    materials got one.  The report pairs each map (``outputs``, in group order) with its group (``uv``: the
    material it belongs to, by the name in its label, and the TEXCOORD set it was baked on)."""
    bare = [obj for obj in objects if not any(slot.material for slot in obj.material_slots)]
    if bare:  # (exported without one: the bake's "no material" map is theirs)
        plain = bpy.data.materials.get("aobake AO") or bpy.data.materials.new("aobake AO")
        for obj in bare:
            obj.data.materials.append(plain)
    found, default = {}, None  # material name -> (map, UV set); the map of the group with no material
    outputs = iter(report.get("outputs", []))
    for group in report.get("uv", []):
        # a UDIM map is one file per tile (name.1001.png, ...): the first names the tiled image
        paths = [next(outputs, None) for _ in range(max(1, len(group.get("tiles", []))))]
        path = paths[0]
        uv = group["uv"]
        baked = (path, int(uv.split("_")[-1]) if uv.startswith("TEXCOORD_") else 0)
        label = group["image"]  # "material 0 'name'", or "no material"
        if "'" in label:
            found[label.split("'", 1)[1].rsplit("'", 1)[0]] = baked
        else:
            default = baked
    images: dict = {}
    materials = {slot.material for obj in objects for slot in obj.material_slots if slot.material}
    done = 0
    for material in materials:
        path, k = found.get(material.name, default or (None, 0))
        if path is None:
            continue
        material.use_nodes = True
        nodes = material.node_tree.nodes
        node = _image_node(nodes, "aobake AO", path, images)
        for suffix, name in MAP_NODES.values():  # the maps beside it (--maps), where the bake wrote them
            root, tile = re.match(r"(.*?)(\.1\d{3})?$", os.path.splitext(path)[0]).groups()
            beside = root + suffix + (tile or "") + ".png"
            if os.path.isfile(beside):
                _image_node(nodes, name, beside, images).location = (node.location.x, node.location.y - 300)
        layers = [obj.data.uv_layers for obj in objects if material in [s.material for s in obj.material_slots]]
        if layers and k < len(layers[0]):
            mapping = nodes.get("aobake AO UV") or nodes.new("ShaderNodeUVMap")
            mapping.name = "aobake AO UV"
            mapping.uv_map = layers[0][k].name
            material.node_tree.links.new(mapping.outputs["UV"], node.inputs["Vector"])
        for group in nodes:
            socket = group.inputs.get("Occlusion") if group.type == "GROUP" else None
            if socket is not None:
                material.node_tree.links.new(node.outputs["Color"], socket)
        done += 1
    return done


def _image_node(nodes, name: str, path: str, images: dict):
    """The Image Texture node ``name`` of a material's ``nodes`` (made where missing), showing the image at
    ``path``, loaded once (``images``), non-colour data, packed into the .blend.  A UDIM tile's path
    (``name.1001.png``) loads as one tiled image of every tile beside it (Blender finds them)."""
    if path not in images:
        images[path] = bpy.data.images.load(path, check_existing=False)
        if re.search(r"\.1\d{3}\.[A-Za-z]+$", path):
            images[path].source = "TILED"
        images[path].colorspace_settings.name = "Non-Color"
        images[path].pack()
    node = nodes.get(name) or nodes.new("ShaderNodeTexImage")
    node.name = node.label = name
    node.image = images[path]
    return node


class AOBAKE_OT_bake(bpy.types.Operator):
    """Bake ambient occlusion of the selected objects with aobake"""

    bl_idname = "aobake.bake"
    bl_label = "Bake AO with aobake"
    bl_options = {"REGISTER", "UNDO"}

    texture: bpy.props.IntProperty(name="Texture size", default=0, min=0, max=16384,
                                   description="AO map size in texels (0: vertex AO, a colour attribute)")
    radius_fraction: bpy.props.FloatProperty(name="Radius", default=0.1, min=0.001, max=1.0,
                                             description="AO radius as a share of the selection's size")
    bent_normal: bpy.props.BoolProperty(name="Bent normals", default=False,
                                        description="Also bake a bent normal map (texture bakes: an image node "
                                                    "'aobake bent normal' beside the AO's)")
    thickness: bpy.props.BoolProperty(name="Thickness", default=False,
                                      description="Also bake a thickness map (texture bakes: an image node "
                                                  "'aobake thickness' beside the AO's)")
    normal_format: bpy.props.EnumProperty(
        name="Normal format", default="opengl",
        items=[("opengl", "OpenGL", "Tangent space, +Y green (glTF, Blender, Unity)"),
               ("directx", "DirectX", "Tangent space, green flipped (Unreal)"),
               ("object", "Object", "The scene's own axes")],
        description="The bent normal map's space")

    _process = None
    _timer = None

    @classmethod
    def poll(cls, context):
        return any(o.type == "MESH" for o in context.selected_objects)

    def _start(self, context, follow: bool = False):
        self._objects = [o for o in context.selected_objects if o.type == "MESH"]
        self._folder = tempfile.mkdtemp(prefix="aobake_")
        src = os.path.join(self._folder, "selection.glb")
        self._out = os.path.join(self._folder, "ao.png" if self.texture else "baked.glb")
        self._report = os.path.join(self._folder, "report.json")
        export_selection(src)
        maps = ("ao",) + (("bent-normal",) if self.bent_normal else ()) + (("thickness",) if self.thickness else ())
        args = _command(context) + bake_arguments(src, self._out, self._report, self.texture, self.radius_fraction,
                                                  maps, self.normal_format)
        self._process = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self._lines = []
        if follow:  # its lines as they come: "[stage] start" for each stage (-v)
            self._reader = threading.Thread(target=lambda: self._lines.extend(iter(self._process.stdout.readline, "")),
                                            daemon=True)
            self._reader.start()

    def _finish(self, context, output: str):
        if self._process.returncode != 0:
            lines = [line for line in output.splitlines() if line.startswith("error:")] or output.splitlines()[-1:]
            self.report({"ERROR"}, "aobake: " + (lines[0] if lines else f"exit {self._process.returncode}"))
            return {"CANCELLED"}
        with open(self._report) as fh:
            report = json.load(fh)
        LAST["path"] = self._report if self.texture else self._out  # a map alone is viewed through its report
        if self.texture:
            count = apply_texture_ao(self._objects, report)
            self.report({"INFO"}, f"aobake: AO map on {count} material(s)")
        else:
            count = apply_vertex_ao(self._objects, self._out)
            self.report({"INFO"}, f"aobake: colour attribute 'AO' on {count} mesh(es)")
        return {"FINISHED"}

    def execute(self, context):
        """In the background (``blender -b``, scripts) the bake runs to its end here."""
        self._start(context)
        output, _ = self._process.communicate()
        return self._finish(context, output)

    def invoke(self, context, event):
        """In the interface the bake runs beside Blender; the status bar follows its stages."""
        self._start(context, follow=True)
        context.window_manager.progress_begin(0, len(STAGES))
        self._timer = context.window_manager.event_timer_add(0.2, window=context.window)
        context.window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        output = "".join(self._lines)
        reached = [stage for stage, name in enumerate(STAGES) if f"[{name}]" in output]
        if reached:
            context.window_manager.progress_update(max(reached) + 1)
        if self._process.poll() is None:
            return {"PASS_THROUGH"}
        self._process.wait()
        self._reader.join(10)
        output = "".join(self._lines)
        context.window_manager.event_timer_remove(self._timer)
        context.window_manager.progress_end()
        return self._finish(context, output)


def view_arguments(path: str) -> list[str]:
    """The command's arguments that open ``path`` (a bake's GLB, or a texture bake's report) in the viewer."""
    return ["view", path]


def stop_viewer() -> None:
    """End the ``aobake view`` this add-on started, if it still runs (Ctrl-C's signal: it stops cleanly)."""
    process = VIEWER.pop("process", None)
    if process is not None and process.poll() is None:
        process.send_signal(2)  # SIGINT
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()


atexit.register(stop_viewer)


class AOBAKE_OT_view(bpy.types.Operator):
    """Open the last aobake bake in aobake's web viewer, in your browser"""

    bl_idname = "aobake.view"
    bl_label = "View AO bake in aobake"

    @classmethod
    def poll(cls, context):
        return "path" in LAST

    def execute(self, context):
        """Start the viewer and wait for the URL it prints (it opens your browser itself), or its error."""
        stop_viewer()
        process = subprocess.Popen(_command(context) + view_arguments(LAST["path"]), stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, text=True)
        lines = []  # its output, as it comes (a thread: a pipe can't be polled on every platform)
        threading.Thread(target=lambda: lines.extend(iter(process.stdout.readline, "")), daemon=True).start()
        VIEWER["process"] = process
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and process.poll() is None and not any("http://" in x for x in lines):
            time.sleep(0.1)
        url = next((x.split("http://", 1)[1].split()[0] for x in lines if "http://" in x), None)
        if url is None:
            errors = [x.strip() for x in lines if x.startswith("error:")] or [x.strip() for x in lines[-1:]]
            self.report({"ERROR"}, "aobake view: " + (errors[0] if errors else "did not start"))
            stop_viewer()
            return {"CANCELLED"}
        VIEWER["url"] = "http://" + url
        self.report({"INFO"}, f"aobake view: {VIEWER['url']} (the next view, or quitting Blender, stops it)")
        return {"FINISHED"}


def menu(self, context):
    self.layout.operator(AOBAKE_OT_bake.bl_idname)
    self.layout.operator(AOBAKE_OT_view.bl_idname)


CLASSES = (AobakePreferences, AOBAKE_OT_bake, AOBAKE_OT_view)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.VIEW3D_MT_object.append(menu)


def unregister():
    stop_viewer()
    bpy.types.VIEW3D_MT_object.remove(menu)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
