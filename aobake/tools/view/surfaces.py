"""What ``aobake view`` shows of a baked glTF, as arrays: meshes and the colours on them, in numpy, with no
viewer in sight (``tools.view.server`` hands them to one).

read_look (``tools.preview``: the AO, base colour and maps as a viewer reads them) -> ``Domain``s (where
the colours live) -> ``Surface``s (a domain's triangles and its colours in one view).

A part's colours live where its AO does: at the texels of its occlusionTexture, through that texture's UV
set (a texture bake; the parts of one atlas share one domain, drawn as one mesh), or at its vertices
(COLOR_0, ``_OCCLUSION``, the ``uv`` encoding's 256 x 1 ramp).
Every sample of a domain is a point on a triangle (a triangle of ``Scene.faces`` and barycentric weights),
so the AO, base colour and maps of any bake of the same model are read there alike: that is how a
difference of two bakes is taken, whichever way each stores its AO.

The views (``SHOWS``), as the calcAO demo and ``aobake preview`` show them:

- ``lit``: base colour times AO (AO on) or base colour alone (AO off), shaded by the viewer's lights: the
  demo's sky light and back light, each alone or together;
- ``AO alone``: the AO as the file stores it (1 = unoccluded, white);
- ``bent normal``, ``thickness``: the maps a bake with ``--maps`` wrote beside AO, drawn as stored;
- ``|difference|`` (``difference``): |AO of one bake - AO of the other| as a black-red-yellow-white heat map,
  black at 0, white from a full scale up.

Colours, as glTF stores them: ``Surface.colors`` linear (COLOR_0), ``Surface.texture`` sRGB-encoded (a
baseColorTexture's PNG).  An unlit view's colours are what the screen should show: the AO value 0.5 is
the texture value 0.5, or the linear colour 0.214.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from aobake.core.errors import LoadError, SettingsError
from aobake.tools.mapview import Texture, barycentrics, map_sources, map_values
from aobake.tools.preview import Look, heat, linear_to_srgb, shade, srgb_to_linear

SHOWS = ("lit", "AO alone", "bent normal", "thickness")
MISSING = 0.5  # the grey of a part without the map shown
HEAT_SCALE = 0.25  # |dAO| drawn white by default: the preview's difference panel's


@dataclass(frozen=True)
class Domain:
    """Where the colours of some parts live: one part's vertices (``shape`` None: m = its vertex count,
    sample i at vertex i), or the texels of an H x W map the parts share (``shape`` (H, W), m = H * W in
    rows, each part through its own UVs: an atlas holds several).

    parts:   indices into ``Scene.parts``, in order.
    face:    (m,) int64 triangle of ``Scene.faces`` each sample lies on.
    bary:    (m, 3) float64 its barycentric weights there.
    covered: (m,) bool: the sample is on the surface; a texel no triangle covers takes its nearest covered
             texel's point (so bilinear filtering at a chart's edge reads the chart).
    uv:      (n, 2) the parts' vertex UVs of the map's set, one part after the other (texels), else None.
    """

    parts: tuple[int, ...]
    face: np.ndarray
    bary: np.ndarray
    covered: np.ndarray
    shape: tuple[int, int] | None = None
    uv: np.ndarray | None = None


@dataclass(frozen=True)
class Surface:
    """One part as a viewer draws it in one view.

    positions: (n, 3) float64 world positions; normals: (n, 3) (NaN rows: none); faces: (f, 3) int64.
    colors:    (n, 3) linear vertex colours (multiply the texture), or None.
    texture:   (H, W, 3) sRGB-encoded colour on ``uv`` (n, 2), or None.
    lit:       the viewer's lights shade it; False: shown as its colours are (unlit).
    """

    positions: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    colors: np.ndarray | None = None
    texture: np.ndarray | None = None
    uv: np.ndarray | None = None
    lit: bool = True


def check_viewable(look: Look) -> None:
    """``LoadError`` naming the file where no part holds AO a viewer reads."""
    if look.sources() == ["none"]:
        raise LoadError(f"{look.scene.source}: no AO in it (no occlusionTexture, COLOR_0 or _OCCLUSION): "
                        f"bake it first, e.g. aobake bake {look.scene.source.name} baked.glb")


def domains(look: Look, textures: list | None = None) -> list[Domain]:
    """The domains of ``look``'s parts: the texels of each map (``textures``, one a part or None; default:
    the AO maps) at least 2 x 2 in size, shared by the parts whose map has the same pixels; else each
    part's vertices."""
    textures = [p.ao_texture for p in look.parts] if textures is None else textures
    shared: list[tuple[list[int], Texture]] = []
    alone = []
    for k, texture in enumerate(textures):
        if texture is None or min(texture.pixels.shape[:2]) < 2:
            alone.append(k)
            continue
        same = next((g for g in shared if g[1].pixels.shape == texture.pixels.shape
                     and np.array_equal(g[1].pixels, texture.pixels)), None)
        if same is None:
            shared.append(([k], texture))
        else:
            same[0].append(k)
    out = []
    for parts, texture in shared:
        found = _texel_domain(look, parts, [textures[k] for k in parts])
        if found is None:
            alone.extend(parts)
        else:
            out.append(found)
    out += [_vertex_domain(look, k) for k in alone]
    return sorted(out, key=lambda d: d.parts[0])


def _vertex_domain(look: Look, k: int) -> Domain:
    part = look.scene.parts[k]
    first = np.zeros(part.vertex_count, np.int64)
    used, at = np.unique(_local_faces(look, k).ravel(), return_index=True)
    first[used] = at  # each vertex: a corner of a triangle it belongs to (unused vertices: any, never drawn)
    covered = np.zeros(part.vertex_count, bool)
    covered[used] = True
    return Domain((k,), part.face_offset + first // 3, np.eye(3)[first % 3], covered)


def _local_faces(look: Look, k: int) -> np.ndarray:
    part = look.scene.parts[k]
    return look.scene.faces[part.face_offset: part.face_offset + part.face_count] - part.vertex_offset


def _texel_domain(look: Look, parts: list[int], textures: list[Texture]) -> Domain | None:
    """Every texel of the grid ``textures`` share (one a part of ``parts``): the point of the parts' surface
    its centre lies on, each part through its texture's UVs (the first triangle that covers it), or its
    nearest covered texel's; None where no triangle covers a texel."""
    from aobake.sampling.raster import rasterize
    from aobake.sampling.texels import nearest_covered

    height, width = textures[0].pixels.shape[:2]
    scale = np.array([width, height], np.float64)  # texel units, y down as glTF's v
    tri = np.concatenate([t.uv[_local_faces(look, k)] * scale for k, t in zip(parts, textures)])
    faces = np.concatenate([np.arange(look.scene.parts[k].face_count) + look.scene.parts[k].face_offset
                            for k in parts])
    hits = rasterize(tri, width, height)
    texel, first = np.unique(hits.sample, return_index=True)
    if not len(texel):
        return None
    t = hits.tri[first]
    centres = np.column_stack([texel % width + 0.5, texel // width + 0.5])
    bary = barycentrics(tri[t], centres)
    covered = np.zeros(height * width, bool)
    covered[texel] = True
    _, iy, ix = nearest_covered(covered.reshape(height, width))
    row = np.full(height * width, -1, np.int64)
    row[texel] = np.arange(len(texel))
    source = row[(iy * width + ix).ravel()]
    return Domain(tuple(parts), faces[t[source]], bary[source], covered, (height, width),
                  np.concatenate([t.uv for t in textures]))


def _surface(look: Look, where: Domain, values: np.ndarray, lit: bool) -> Surface:
    """The parts of ``where`` with display ``values`` (m, 3) on it: vertex colours (linear) or a texture
    (sRGB-encoded), one mesh; ``values`` are linear where ``lit``, display values where not."""
    scene = look.scene
    rows = np.concatenate([np.arange(scene.parts[k].vertex_count) + scene.parts[k].vertex_offset
                           for k in where.parts])
    starts = np.cumsum([0] + [scene.parts[k].vertex_count for k in where.parts])
    faces = np.concatenate([_local_faces(look, k) + start for k, start in zip(where.parts, starts)])
    mesh = Surface(scene.vertices[rows], scene.normals[rows], faces, lit=lit)
    values = np.clip(values, 0, 1)
    if where.shape is None:
        return replace(mesh, colors=values if lit else srgb_to_linear(values))
    texture = (linear_to_srgb(values) if lit else values).reshape(*where.shape, 3)
    return replace(mesh, texture=texture, uv=where.uv)


def surfaces(look: Look, show: str = "lit", ao: bool = True) -> list[Surface]:
    """``look`` in view ``show`` (``SHOWS``), a surface a domain; ``ao``: AO on (lit view)."""
    if show not in SHOWS:
        raise SettingsError(f"view {show!r} is not valid: pick from {', '.join(SHOWS)}")
    if show in ("bent normal", "thickness"):
        sources = map_sources(look, show.replace(" ", "-"))
        return [_surface(look, where, map_values(look, sources, where.face, where.bary, MISSING), False)
                for where in domains(look, [texture for texture, _ in sources])]
    out = []
    for where in domains(look):
        occlusion, albedo = shade(look, where.face, where.bary)
        if show == "AO alone":
            out.append(_surface(look, where, np.repeat(occlusion[:, None], 3, axis=1), False))
        elif where.shape is not None:  # base colour times AO at every texel
            out.append(_surface(look, where, albedo * (occlusion[:, None] if ao else 1.0), True))
        else:  # per vertex: the AO and the base colour factor in the vertex colours, its texture kept
            part_look = look.parts[where.parts[0]]
            base = np.broadcast_to(part_look.base_factor, (len(occlusion), 3))
            if part_look.vertex_color is not None:
                base = base * part_look.vertex_color
            mesh = _surface(look, where, base * (occlusion[:, None] if ao else 1.0), True)
            if part_look.base_texture is not None:
                pixels = part_look.base_texture.pixels
                mesh = replace(mesh, texture=pixels[..., :3] if pixels.shape[2] >= 3 else
                               np.repeat(pixels[..., :1], 3, axis=2), uv=part_look.base_texture.uv)
            out.append(mesh)
    return out


def blank(look: Look) -> list[Surface]:
    """Every part of ``look`` in the grey of a map it has not got (unlit)."""
    return [_surface(look, _vertex_domain(look, k), np.full((p.vertex_count, 3), MISSING), False)
            for k, p in enumerate(look.scene.parts)]


# -- two bakes of one model -----------------------------------------------------------------------------------

def check_same_model(look: Look, other: Look) -> None:
    """``SettingsError`` naming both files unless they hold the same triangles in the same parts (two bakes
    of one model: a generated layout may split vertices, never move a corner)."""
    a, b = look.scene, other.scene
    same = (len(a.faces) == len(b.faces) and [(p.face_offset, p.face_count) for p in a.parts]
            == [(p.face_offset, p.face_count) for p in b.parts])
    if same:
        tolerance = 1e-5 * max(a.diagonal, 1e-30)  # float32 positions, written and read again
        same = bool(np.all(np.abs(a.vertices[a.faces] - b.vertices[b.faces]) <= tolerance))
    if not same:
        raise SettingsError(f"{b.source} is not a bake of the model in {a.source}: --compare needs the same "
                            f"triangles ({len(b.faces)} against {len(a.faces)}, or moved corners)")


@dataclass(frozen=True)
class Difference:
    """|AO of one bake - AO of the other| on each part's domain (``values`` (m,)), and over the surface:
    mean, 99th percentile and maximum (covered samples only)."""

    domains: tuple[Domain, ...]
    values: tuple[np.ndarray, ...]
    look: Look  # the bake whose domains they are: its geometry and UVs draw them
    mean: float
    p99: float
    max: float


def difference(look: Look, other: Look) -> Difference:
    """|AO(look) - AO(other)| at the texels of ``look``'s AO maps (else, where it has none, of ``other``'s),
    else at the vertices: both bakes read at the same points of the same triangles."""
    check_same_model(look, other)
    mapped = lambda x: any(p.ao_texture is not None for p in x.parts)  # noqa: E731
    on = look if mapped(look) or not mapped(other) else other
    found = domains(on)
    values = [np.abs(shade(look, d.face, d.bary)[0] - shade(other, d.face, d.bary)[0]) for d in found]
    seen = np.concatenate([v[d.covered] for v, d in zip(values, found)] or [np.zeros(1)])
    seen = seen if len(seen) else np.zeros(1)
    return Difference(tuple(found), tuple(values), on, float(seen.mean()), float(np.percentile(seen, 99)),
                      float(seen.max()))


def heat_surfaces(found: Difference, scale: float = HEAT_SCALE) -> list[Surface]:
    """The difference as a heat map on every part (unlit): black where the bakes agree, white from
    ``scale`` up."""
    return [_surface(found.look, where, heat(values, scale), False)
            for where, values in zip(found.domains, found.values)]


def legend(scale: float = HEAT_SCALE, width: int = 256, height: int = 20) -> np.ndarray:
    """(height, width, 3) display values of the heat map's scale: |dAO| from 0 (left) to ``scale``."""
    return np.repeat(heat(np.linspace(0.0, scale, width), scale)[None], height, axis=0)


# -- the split and the side by side -----------------------------------------------------------------------------

def clip(surface: Surface, axis: int, at: float, below: bool = True) -> Surface:
    """``surface`` cut by the plane ``position[axis] = at``: the side below it (``below``) or above it,
    triangles that cross the plane cut along it, every vertex attribute interpolated."""
    d = surface.positions[:, axis] - at
    d = d if below else -d
    inside = d <= 0
    corner_in = inside[surface.faces]
    count = corner_in.sum(axis=1)
    keep = [surface.faces[count == 3]]
    crossing = surface.faces[(count == 1) | (count == 2)]
    lone = corner_in[(count == 1) | (count == 2)]
    one_in = lone.sum(axis=1) == 1
    odd = np.argmax(lone == one_in[:, None], axis=1)  # the corner alone on its side, rolled first
    p, q, r = (crossing[np.arange(len(crossing)), (odd + i) % 3] for i in range(3))
    fields = {"positions": surface.positions, "normals": surface.normals, "colors": surface.colors,
              "uv": surface.uv}
    n = len(surface.positions)
    edge = {name: [] for name, values in fields.items() if values is not None}
    for a, b in ((p, q), (p, r)):
        t = (d[a] / np.where(d[a] == d[b], 1.0, d[a] - d[b]))[:, None]
        for name in edge:
            edge[name].append(fields[name][a] + t * (fields[name][b] - fields[name][a]))
    m = len(crossing)
    pq, pr = n + np.arange(m), n + m + np.arange(m)
    keep.append(np.column_stack([p, pq, pr])[one_in])  # one corner inside: its tip
    keep.append(np.column_stack([pq, q, r])[~one_in])  # two inside: the quad between the cut and them
    keep.append(np.column_stack([pq, r, pr])[~one_in])
    grown = {name: np.concatenate([fields[name], *edge[name]]) for name in edge}
    return replace(surface, faces=np.concatenate(keep).astype(np.int64), **grown)


def shifted(surface: Surface, offset: np.ndarray) -> Surface:
    """``surface`` moved by ``offset`` (3,): the second bake beside the first."""
    return replace(surface, positions=surface.positions + offset)


def beside_offset(look: Look, up: np.ndarray) -> np.ndarray:
    """How far the second of two bakes stands beside the first: the model's width and a tenth, along the
    horizontal world axis (x, or z where x is up)."""
    axis = 2 if abs(up[0]) > 0.9 else 0
    offset = np.zeros(3)
    extent = np.ptp(look.scene.vertices[:, axis]) if len(look.scene.vertices) else 1.0
    offset[axis] = 1.1 * max(extent, 1e-12)
    return offset
