"""``Surface``s as the GLB the web viewer loads: one mesh and one material a surface, in memory.

Lit surfaces get a plain dielectric (metallic 0, roughness 1: the lights' diffuse term, little specular);
unlit ones ``KHR_materials_unlit``, so the viewer shows their colours as they are, but for one thing:
viser's renderer (react-three-fiber's default) tone maps every material, unlit ones too, with three.js's
ACES Filmic curve.  An unlit surface's colours are therefore written through that curve's inverse
(``untone``), so the screen shows the value the view means: AO 0.5 on screen as 0.5, a heat map black
where two bakes agree.  A texture can't hold values over 1, so its material's base colour factor carries
the scale (three.js multiplies it in).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aobake.tools.preview import linear_to_srgb, srgb_to_linear
from aobake.tools.view.surfaces import Surface

# three.js's ACESFilmicToneMapping (src/renderers/shaders/ShaderChunk/tonemapping_pars_fragment.glsl.js),
# its matrices as numpy rows (GLSL's mat3 takes columns), at viser's exposure of 1
ACES_IN = np.array([[0.59719, 0.35458, 0.04823], [0.07600, 0.90834, 0.01566], [0.02840, 0.13383, 0.83777]])
ACES_OUT = np.array([[1.60475, -0.53108, -0.07367], [-0.10208, 1.10813, -0.00605], [-0.00327, -0.07276, 1.07602]])
WHITE = 0.999  # the brightest linear value untone aims at: the curve reaches 1 only far out


def tone(linear: np.ndarray) -> np.ndarray:
    """three.js's ACES Filmic tone map of (..., 3) linear colours (what the screen shows, before sRGB)."""
    v = (np.asarray(linear, np.float64) / 0.6) @ ACES_IN.T
    fit = (v * (v + 0.0245786) - 0.000090537) / (v * (0.983729 * v + 0.4329510) + 0.238081)
    return np.clip(fit @ ACES_OUT.T, 0, 1)


def untone(target: np.ndarray) -> np.ndarray:
    """The (..., 3) linear colours that ``tone`` maps to ``target`` (linear, clipped to [0, WHITE]): the
    curve's fit inverted channel by channel (a quadratic), the matrices inverted; negative results
    (saturated colours the curve can't reach exactly) clipped to 0."""
    u = np.clip(np.asarray(target, np.float64), 0, WHITE) @ np.linalg.inv(ACES_OUT).T
    u = np.clip(u, 0, 1.0)  # (the fit reaches 1.0165: its inverse is finite up to 1)
    a, b, c = 1 - 0.983729 * u, 0.0245786 - 0.4329510 * u, -(0.000090537 + 0.238081 * u)
    v = (-b + np.sqrt(b * b - 4 * a * c)) / (2 * a)
    return np.maximum(0.6 * (v @ np.linalg.inv(ACES_IN).T), 0)


def as_shown(display: np.ndarray) -> np.ndarray:
    """What the viewer's screen shows of (..., 3) unlit display values, ``untone`` then the tone map: the
    value itself for greys, for saturated colours (the curve mixes channels) the nearest it can reach; a
    legend drawn beside the view goes through this, so that it matches the view."""
    return linear_to_srgb(tone(untone(srgb_to_linear(display))))


def encode(surfaces: list[Surface], offset: np.ndarray | None = None) -> bytes:
    """GLB bytes of ``surfaces``, moved by ``offset`` (3,) (the viewer's origin at the model's centre:
    float32 positions keep their precision there)."""
    import pygltflib

    from aobake.io.gltf import ELEMENT_ARRAY_BUFFER, Document
    from aobake.io.image import encode_png

    gltf = pygltflib.GLTF2(asset=pygltflib.Asset(version="2.0", generator="aobake view"))
    doc = Document(gltf=gltf, buffers=[], path=Path("view.glb"))  # (its accessors and views, in memory)

    shift = np.zeros(3) if offset is None else np.asarray(offset, np.float64)
    for s in surfaces:
        if not len(s.faces):
            continue
        attributes = pygltflib.Attributes(POSITION=doc.add_accessor((s.positions + shift).astype(np.float32),
                                                                    minmax=True))
        factor = [1.0, 1.0, 1.0, 1.0]
        if s.colors is not None:
            attributes.COLOR_0 = doc.add_accessor((s.colors if s.lit else untone(s.colors)).astype(np.float32))
        material = pygltflib.Material(doubleSided=True, pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
            metallicFactor=0.0, roughnessFactor=1.0))
        if s.texture is not None:
            pixels = s.texture
            if not s.lit:  # the scale in the factor, the rest in the (sRGB) texture
                linear = untone(srgb_to_linear(pixels))
                scale = max(float(linear.max()), 1e-6)
                pixels, factor = linear_to_srgb(linear / scale), [scale, scale, scale, 1.0]
            attributes.TEXCOORD_0 = doc.add_accessor(np.asarray(s.uv, np.float32))
            gltf.images.append(pygltflib.Image(bufferView=doc.add_buffer_view(encode_png(pixels)),
                                               mimeType="image/png"))
            gltf.textures.append(pygltflib.Texture(source=len(gltf.images) - 1))
            material.pbrMetallicRoughness.baseColorTexture = pygltflib.TextureInfo(index=len(gltf.textures) - 1)
        material.pbrMetallicRoughness.baseColorFactor = factor
        if not s.lit:
            material.extensions = {"KHR_materials_unlit": {}}
        gltf.materials.append(material)
        gltf.meshes.append(pygltflib.Mesh(primitives=[pygltflib.Primitive(
            attributes=attributes, indices=doc.add_accessor(np.asarray(s.faces, np.uint32).ravel(),
                                                            target=ELEMENT_ARRAY_BUFFER),
            material=len(gltf.materials) - 1)]))
        gltf.nodes.append(pygltflib.Node(mesh=len(gltf.meshes) - 1))
    if any(not s.lit for s in surfaces):
        gltf.extensionsUsed = ["KHR_materials_unlit"]
    gltf.scenes = [pygltflib.Scene(nodes=list(range(len(gltf.nodes))))]
    gltf.scene = 0
    for view in gltf.bufferViews:
        view.buffer = 0  # (the document's new data is the GLB's one buffer)
    gltf.buffers = [pygltflib.Buffer(byteLength=len(doc.new_data))]
    gltf.set_binary_blob(bytes(doc.new_data))
    return b"".join(gltf.save_to_bytes())
