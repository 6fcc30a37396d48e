"""Shared by the Blender bake scripts (run inside Blender's Python): where a Cycles bake writes."""


def bake_into(obj, image, bpy=None) -> None:
    """Make ``image`` the active image-texture node of every material of ``obj``, which Blender bakes into
    (a material is added first when ``obj`` has none and ``bpy`` is given)."""
    if bpy is not None and not any(slot.material for slot in obj.material_slots):
        obj.data.materials.append(bpy.data.materials.new("ao_target"))
    for slot in obj.material_slots:
        mat = slot.material
        if mat is None:
            continue
        mat.use_nodes = True
        node = mat.node_tree.nodes.new("ShaderNodeTexImage")
        node.image = image
        mat.node_tree.nodes.active = node


def cycles_ao_scene(bpy, samples: int, distance: float):
    """The current scene, set for a Cycles AO bake on the CPU: ``samples`` samples, no denoising, AO distance
    ``distance``."""
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    if scene.world is None:
        scene.world = bpy.data.worlds.new("World")
    scene.world.light_settings.distance = distance
    return scene
