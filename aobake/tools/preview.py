"""Preview renders: what a viewer shows of a baked file, headless, on the CPU.

read_look (the file as a viewer reads it) -> render (Embree primary rays, numpy shading) -> contact_sheet.

A viewer reads AO from the material's occlusionTexture through its UV set
(texture bakes and the ``uv`` encoding's grey ramp), or from COLOR_0, which
multiplies the base colour (the ``color`` encoding); aobake's own
``_OCCLUSION`` attribute is read too, though viewers ignore it.  The base
colour is baseColorFactor x baseColorTexture x the vertex colour that is not
the AO (aobake keeps an original COLOR_0 as the next COLOR_n).  Lighting
follows the calcAO demo: a sky (hemisphere) light 0.5 + 0.5 n.up and a back
light (horizontal, opposite the key light, fixed to the scene as in the demo:
it lights what the "back" view sees), each shown with AO applied and without; AO alone is shown as its linear value (the value the file holds).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from aobake.core.errors import SettingsError
from aobake.io.load import load_scene
from aobake.io.scene import Scene
from aobake.tools.mapview import Texture, map_panel

VIEWS = {  # name -> (azimuth, elevation) in degrees about the up axis; 0 azimuth looks from +z (glTF front)
    "front": (30.0, 20.0),
    "back": (210.0, 25.0),
    "top": (60.0, 65.0),
    "side": (110.0, 5.0),
}
FOV = 35.0
KEY_AZIMUTH = 70.0  # the demo's key light, fixed to the scene: front right of the "front" view
SKY_COLOR = np.array([0.62, 0.74, 1.0])
BACK_COLOR = np.array([1.0, 0.93, 0.85])
BACKGROUND = 0.16
PANELS = ("AO", "sky", "sky x AO", "back light", "back light x AO")


@dataclass(frozen=True)
class PartLook:
    """What a viewer reads for one part: where its AO comes from, and its base colour."""

    ao_source: str                       # "occlusionTexture", "COLOR_0", "_OCCLUSION" or "none"
    vertex_ao: np.ndarray | None = None  # (n,) for COLOR_0 / _OCCLUSION
    ao_texture: Texture | None = None
    ao_strength: float = 1.0
    base_factor: np.ndarray = field(default_factory=lambda: np.array([0.8, 0.8, 0.8]))
    base_texture: Texture | None = None
    vertex_color: np.ndarray | None = None  # (n, 3) base-colour multiplier that is not AO


@dataclass(frozen=True)
class Look:
    scene: Scene
    parts: tuple[PartLook, ...]

    def sources(self) -> list[str]:
        return sorted({p.ao_source for p in self.parts})


@dataclass(frozen=True)
class Frame:
    """One view's render: hit mask, AO, albedo, shading normal (H, W[, 3]), and the two lights' intensity."""

    hit: np.ndarray
    ao: np.ndarray
    albedo: np.ndarray
    sky: np.ndarray
    back: np.ndarray
    face: np.ndarray      # (H, W) triangle index, -1 for background
    position: np.ndarray  # (H, W, 3) world position of the hit (NaN for background)


# -- reading --------------------------------------------------------------------------------------------------

def read_look(path: str | Path) -> Look:
    """The scene and, per part, the AO and base colour a viewer reads from ``path``."""
    scene = load_scene(path)
    if scene.document is None:
        return Look(scene, _mesh_file_looks(scene))
    return Look(scene, tuple(_gltf_look(scene, part) for part in scene.parts))


def _mesh_file_looks(scene: Scene) -> tuple[PartLook, ...]:
    """PLY (and other mesh files), read once: the float ``ao`` property of aobake's PLY output, else vertex
    colours, are the AO; none where the file has neither or they don't match the scene's vertices."""
    import trimesh

    try:
        mesh = trimesh.load(scene.source, process=False, force="mesh")
        raw = mesh.metadata.get("_ply_raw", {}).get("vertex", {}).get("data")
        if raw is not None and "ao" in (raw.dtype.names or ()):
            ao = np.asarray(raw["ao"], np.float64).reshape(-1)
        elif getattr(mesh.visual, "kind", None) == "vertex":
            ao = np.asarray(mesh.visual.vertex_colors, np.float64)[:, :3].mean(axis=1) / 255
        else:
            ao = None
    except Exception:
        ao = None
    if ao is None or len(ao) != len(scene.vertices):
        return tuple(PartLook("none") for _ in scene.parts)
    return tuple(PartLook("COLOR_0", vertex_ao=ao[p.vertex_offset: p.vertex_offset + p.vertex_count])
                 for p in scene.parts)


def _gltf_look(scene: Scene, part) -> PartLook:
    from aobake.io.image import read_texture_image

    doc = scene.document
    gltf = doc.gltf
    prim = gltf.meshes[part.mesh].primitives[part.primitive]
    attrs = prim.attributes
    material = gltf.materials[prim.material] if prim.material is not None else None

    def texture(info) -> Texture | None:
        if info is None or info.index is None:
            return None
        pixels = read_texture_image(doc, info.index)
        uv = scene.part_texcoords(part, info.texCoord or 0)
        if pixels is None or uv is None:
            return None
        sampler = gltf.textures[info.index].sampler
        s = gltf.samplers[sampler] if sampler is not None else None
        wrap = ((s.wrapS or 10497), (s.wrapT or 10497)) if s is not None else (10497, 10497)
        return Texture(np.asarray(pixels, np.float64), uv, wrap)

    def colors(k: int) -> np.ndarray | None:
        index = getattr(attrs, f"COLOR_{k}", None)
        return None if index is None else doc.accessor(index).astype(np.float64)[:, :3]

    base_factor, base_texture = np.array([1.0, 1.0, 1.0]), None
    if material is not None and material.pbrMetallicRoughness is not None:
        pbr = material.pbrMetallicRoughness
        base_factor = np.array((pbr.baseColorFactor or [1, 1, 1, 1])[:3], np.float64)
        base_texture = texture(pbr.baseColorTexture)
    if material is not None and material.occlusionTexture is not None:
        occ = texture(material.occlusionTexture)
        if occ is not None:
            strength = material.occlusionTexture.strength
            return PartLook("occlusionTexture", ao_texture=occ, ao_strength=1.0 if strength is None else strength,
                            base_factor=base_factor, base_texture=base_texture, vertex_color=colors(0))
    if getattr(attrs, "_OCCLUSION", None) is not None:
        ao = doc.accessor(attrs._OCCLUSION).astype(np.float64).reshape(-1)
        return PartLook("_OCCLUSION", vertex_ao=ao, base_factor=base_factor, base_texture=base_texture,
                        vertex_color=colors(0))
    color0, color1 = colors(0), colors(1)
    if color0 is not None:
        if color1 is not None:  # an original COLOR_0 kept as COLOR_1: the AO is their ratio
            ratio = np.where(color1 > 1e-6, color0 / np.maximum(color1, 1e-6), np.nan)
            ao = np.nan_to_num(np.nanmean(ratio, axis=1), nan=1.0)
        else:
            ao = color0.mean(axis=1)
        return PartLook("COLOR_0", vertex_ao=np.clip(ao, 0, 1), base_factor=base_factor, base_texture=base_texture,
                        vertex_color=color1)
    return PartLook("none", base_factor=base_factor, base_texture=base_texture)


# -- rendering ------------------------------------------------------------------------------------------------

def direction(azimuth: float, elevation: float, up: np.ndarray) -> np.ndarray:
    """The unit vector at ``azimuth`` about ``up`` (0 = +z, or +y for a z-up scene) and ``elevation`` (radians)."""
    helper = np.array([0.0, 0.0, 1.0]) if abs(up[2]) < 0.9 else np.array([0.0, -1.0, 0.0])
    e1 = helper - up * (helper @ up)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    return math.cos(elevation) * (math.cos(azimuth) * e1 + math.sin(azimuth) * e2) + math.sin(elevation) * up


def camera_rays(scene: Scene, view, size: int, up: np.ndarray):
    """The eye and (size*size, 3) ray directions of a perspective camera framing the scene's bounds;
    ``view`` is a name of ``VIEWS`` or an (azimuth, elevation) pair in degrees."""
    if isinstance(view, str) and view not in VIEWS:
        raise SettingsError(f"view {view!r} is not valid: pick from {', '.join(VIEWS)}")
    azimuth, elevation = (math.radians(a) for a in (VIEWS[view] if isinstance(view, str) else view))
    if abs(elevation) > math.radians(89):
        raise SettingsError("a view's elevation must be within 89 degrees of the horizon")
    lo, hi = scene.vertices.min(axis=0), scene.vertices.max(axis=0)
    center, radius = (lo + hi) / 2, max(np.linalg.norm(hi - lo) / 2, 1e-12)
    toward = direction(azimuth, elevation, up)
    half = math.tan(math.radians(FOV) / 2)
    forward = -toward
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, forward)
    # The nearest distance at which every bbox corner projects inside 92% of the frame.
    corners = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])]) - center
    side = np.maximum(np.abs(corners @ right), np.abs(corners @ cam_up))
    distance = max(float(np.max(side / (0.92 * half) + corners @ toward)), float(np.max(corners @ toward)) + radius
                   * 1e-3, 1e-12)
    eye = center + toward * distance
    t = (np.arange(size) + 0.5) / size * 2 - 1
    x, y = np.meshgrid(t * half, -t * half)
    dirs = forward + x.reshape(-1, 1) * right + y.reshape(-1, 1) * cam_up
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return eye, dirs, right, forward


def render(look: Look, view="front", size: int = 512, up=(0.0, 1.0, 0.0)) -> Frame:
    """Primary rays through Embree; AO, albedo and both lights at every pixel."""
    from aobake.geometry.rays import embree_scene

    scene = look.scene
    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    eye, dirs, right, forward = camera_rays(scene, view, size, up)
    embree, center = embree_scene(scene.vertices, scene.faces)
    hits = embree.run(np.repeat((eye - center)[None], len(dirs), axis=0),
                      dirs.astype(np.float32), output=1)
    face = np.asarray(hits["primID"], np.int64)
    on = face >= 0
    f = face[on]
    bary = np.column_stack([1 - hits["u"][on] - hits["v"][on], hits["u"][on], hits["v"][on]]).astype(np.float64)
    corners = scene.faces[f]
    geometric = np.asarray(hits["Ng"], np.float64)[on]
    shading = np.einsum("mk,mkj->mj", bary, np.nan_to_num(scene.normals[corners]))
    bad = np.linalg.norm(shading, axis=1) < 1e-8
    shading[bad] = geometric[bad]
    normal = shading / np.maximum(np.linalg.norm(shading, axis=1, keepdims=True), 1e-30)
    normal[(normal * dirs[on]).sum(axis=1) > 0] *= -1  # seen from behind: light the side the camera sees
    ao, albedo = shade(look, f, bary)
    back_dir = direction(math.radians(KEY_AZIMUTH + 180), 0.0, up)  # the key light's horizontal opposite
    sky = np.clip(0.5 + 0.5 * normal @ up, 0, 1)
    back = np.clip(normal @ back_dir, 0, 1)
    full = lambda values, fill: _image(on, values, size, fill)  # noqa: E731
    position = eye + dirs[on] * np.asarray(hits["tfar"], np.float64)[on, None]
    return Frame(hit=on.reshape(size, size), ao=full(ao, 1.0), albedo=full(albedo, 0.0), sky=full(sky, 0.0),
                 back=full(back, 0.0), face=np.where(on, face, -1).reshape(size, size),
                 position=full(position, np.nan))


def shade(look: Look, face: np.ndarray, bary: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """AO (m,) and linear albedo (m, 3) a viewer reads at points of ``look``'s scene: (m,) triangles of
    ``scene.faces`` and (m, 3) barycentric weights on them."""
    scene = look.scene
    ao, albedo = np.ones(len(face)), np.zeros((len(face), 3))
    offsets = np.array([p.face_offset for p in scene.parts])
    owner = np.searchsorted(offsets, face, side="right") - 1
    for k in np.unique(owner):
        rows = np.flatnonzero(owner == k)
        local = scene.faces[face[rows]] - scene.parts[k].vertex_offset
        ao[rows], albedo[rows] = _shade_part(look.parts[k], local, bary[rows])
    return ao, albedo


def _shade_part(look: PartLook, corners: np.ndarray, bary: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """AO and albedo at hits on one part (corners: part-local vertex indices, bary: weights)."""
    def vertex(values):
        return np.einsum("mk,mk...->m...", bary, values[corners])

    def uv_of(texture):
        return vertex(texture.uv)

    ao = np.ones(len(bary))
    if look.ao_texture is not None:
        occ = look.ao_texture.sample(uv_of(look.ao_texture))[:, 0]
        ao = 1 + look.ao_strength * (occ - 1)
    elif look.vertex_ao is not None:
        ao = vertex(look.vertex_ao)
    albedo = np.broadcast_to(look.base_factor, (len(bary), 3)).copy()
    if look.base_texture is not None:
        sample = look.base_texture.sample(uv_of(look.base_texture))
        albedo *= srgb_to_linear(sample[:, :3] if sample.shape[1] >= 3 else np.repeat(sample[:, :1], 3, axis=1))
    if look.vertex_color is not None:
        albedo *= vertex(look.vertex_color)
    return np.clip(ao, 0, 1), albedo


def _image(on, values, size, fill):
    shape = (size * size,) + values.shape[1:]
    out = np.full(shape, fill, np.float64)
    out[on] = values
    return out.reshape((size, size) + values.shape[1:])


def srgb_to_linear(c):
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c):
    c = np.clip(c, 0, 1)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055)


def panels(frame: Frame) -> list[np.ndarray]:
    """The five panels of a view as (H, W, 3) display values: AO (linear, as stored), then sky and back
    light without and with AO (sRGB-encoded)."""
    hit = frame.hit[..., None]
    ao = frame.ao[..., None]
    sky = frame.albedo * SKY_COLOR * frame.sky[..., None]
    back = frame.albedo * BACK_COLOR * frame.back[..., None]
    lit = [np.where(hit, linear_to_srgb(x), BACKGROUND) for x in (sky, sky * ao, back, back * ao)]
    return [ao_panel(frame)] + lit


def ao_panel(frame: Frame) -> np.ndarray:
    """AO alone as (H, W, 3) display values: the linear value the file holds, background grey."""
    return np.where(frame.hit[..., None], np.repeat(frame.ao[..., None], 3, axis=2), BACKGROUND)


def difference(a: Frame, b: Frame) -> np.ndarray:
    """|AO a - AO b| where both hit, NaN elsewhere."""
    both = a.hit & b.hit
    return np.where(both, np.abs(a.ao - b.ao), np.nan)


def heat(diff: np.ndarray, full_scale: float = 0.25) -> np.ndarray:
    """A black-red-yellow-white map of ``diff`` / full_scale, one (..., 3) colour a value (NaN: background
    grey): display values, black where the difference is 0, white from ``full_scale`` up."""
    t = np.clip(np.nan_to_num(diff, nan=0.0) / full_scale, 0, 1)[..., None]
    rgb = np.concatenate([np.clip(3 * t, 0, 1), np.clip(3 * t - 1, 0, 1), np.clip(3 * t - 2, 0, 1)], axis=-1)
    return np.where(np.isnan(diff)[..., None], BACKGROUND, rgb)


# -- the contact sheet ----------------------------------------------------------------------------------------

def contact_sheet(rows: list[tuple[str, list[tuple[str, np.ndarray]]]], title: str) -> bytes:
    """PNG bytes of labelled panels: one row per view, each panel (label, (H, W, 3) display values in [0, 1])."""
    from PIL import Image, ImageDraw, ImageFont

    size = rows[0][1][0][1].shape[0]
    cols = max(len(r[1]) for r in rows)
    label_h, margin = max(14, size // 24), max(4, size // 64)
    font_px = label_h - 2
    try:
        font = ImageFont.load_default(size=font_px)
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()
    width = cols * (size + margin) + margin
    height = label_h + margin + len(rows) * (size + label_h + margin) + margin
    sheet = Image.new("RGB", (width, height), (24, 24, 24))
    draw = ImageDraw.Draw(sheet)
    draw.text((margin, margin // 2), title, fill=(230, 230, 230), font=font)
    y = label_h + margin
    for view, items in rows:
        for c, (label, pixels) in enumerate(items):
            x = margin + c * (size + margin)
            draw.text((x, y), f"{view}: {label}", fill=(210, 210, 210), font=font)
            array = np.round(np.clip(pixels, 0, 1) * 255).astype(np.uint8)
            sheet.paste(Image.fromarray(array, "RGB"), (x, y + label_h))
        y += size + label_h + margin
    import io

    out = io.BytesIO()
    sheet.save(out, format="PNG")
    return out.getvalue()


def preview(path: str | Path, output: str | Path, *, views=("front", "back", "top"), size: int = 512,
            up=(0.0, 1.0, 0.0), compare: str | Path | None = None, map: str = "ao") -> dict:
    """Render ``path``'s contact sheet (or, with ``compare``, this | reference | difference) into ``output``;
    ``map`` "bent-normal" or "thickness": that map's panel first, in place of AO's (``tools.mapview``)."""
    from aobake.io.files import check_folder, commit_files
    output = Path(output)
    if output.suffix.lower() != ".png":
        raise SettingsError(f"{output}: a preview is a PNG image: give a .png output")
    check_folder(output)
    look, reference = read_look(path), read_look(compare) if compare else None
    rows, stats, diffs = [], {"file": str(path), "ao_sources": look.sources(), "views": list(views), "size": size}, []
    for view in views:
        frame = render(look, view, size, up)
        if reference is None:  # (another map than AO: its panel first, in AO's place)
            shown = [map_panel(look, frame, map, BACKGROUND)] + panels(frame)[1:] if map != "ao" else panels(frame)
            rows.append((view, list(zip(((map,) if map != "ao" else PANELS[:1]) + PANELS[1:], shown))))
            continue
        ref = render(reference, view, size, up)
        diff = difference(frame, ref)
        diffs.append(diff[~np.isnan(diff)])
        rows.append((view, [("AO", ao_panel(frame)), ("reference AO", ao_panel(ref)),
                            ("|difference| (white = 0.25)", heat(diff))]))
    if reference is not None:
        values = np.concatenate(diffs) if diffs else np.zeros(1)
        stats.update(compare=str(compare), mean_abs_difference=float(values.mean()) if len(values) else 0.0,
                     p99_abs_difference=float(np.percentile(values, 99)) if len(values) else 0.0)
        title = (f"{Path(path).name} vs {Path(compare).name}: mean |dAO| {stats['mean_abs_difference']:.4f}, "
                 f"p99 {stats['p99_abs_difference']:.4f}")
    else:
        title = f"{Path(path).name}: AO from {', '.join(look.sources())}"
    png = contact_sheet(rows, title)
    commit_files({output: png}, protected=[Path(path)] + ([Path(compare)] if compare else []))
    stats["output"] = str(output)
    return stats
