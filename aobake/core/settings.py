"""Every bake setting, with the one set of defaults the library and CLI share.

``BakeSettings`` is frozen and validated when built.  A TOML config file uses
exactly the field names below (``radius_fraction = 0.05``); unknown keys are
errors.  The CLI builds its option defaults from ``DEFAULTS``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from aobake.core import registry
from aobake.core.checks import NORMAL_FORMATS, THICKNESS_METHODS, check_maps, check_ranges, floor_value
from aobake.core.checks import maps_value, usd_variants_value
from aobake.core.checks import choice as _choice
from aobake.core.errors import SettingsError
from aobake.core.presets import HIDDEN_NOTE, PRESET_EVALUATES, PRESETS  # noqa: F401 (named here too)

METHODS = tuple(registry.METHODS)  # "auto", "grid", "exact", "raytrace"
ENCODINGS = ("color", "uv", "attribute")
EXISTING_COLOR = ("multiply", "replace", "error")
EXISTING_OCCLUSION = ("multiply", "replace", "keep", "error")
UP_AXES = ("+x", "+y", "+z", "-x", "-y", "-z")
UP_CHOICES = UP_AXES + ("x", "y", "z")  # a bare axis means its + direction
UV_MODES = ("auto", "existing", "generate")  # or a set index, "0", "1", ...
IMAGE_FORMATS = ("png", "exr")
INVERTED = ("room", "solid")
TWO_SIDED = ("auto", "on", "off")
BIT_DEPTHS = (8, 16)
OCCLUDERS = ("high", "low", "both")  # high-to-low bakes: what casts occlusion
PROJECTIONS = ("outside-in", "nearest")  # high-to-low bakes without a cage: which hit a sample's ray takes
OCCLUSION = ("scene", "group")       # high-to-low bakes: occlusion from the whole high scene, or per bake group
CHANNELS = ("r", "g", "b", "a")          # --channel of --pack-into             # or a height along the up axis
COMPRESSIONS = ("auto", "none", "draco", "meshopt")  # --compress: a glTF output's geometry (auto: the input's)
UDIM_PATTERNS = ("mari", "mudbox")  # --udim-pattern: name.1001.png, or name_u1_v1.png
VERTEX_FITS = ("auto", "point", "least-squares")  # --vertex-fit: how vertex values stand for the surface's AO
HIGH_TO_LOW = ("ray_front", "ray_back", "projection", "occluders", "occlusion", "low_suffix", "high_suffix")

# Ranges, stated once: (low, high), both inclusive.
RANGES: dict[str, tuple[float, float]] = {
    "radius": (1e-9, 1e12),
    "radius_fraction": (1e-4, 10.0),
    "taps": (2, 64),
    "falloff": (0.01, 1.0),
    "strength": (0.01, 100.0),
    "cell_ratio": (1 / 64, 1.0),
    "texture": (8, 16384),
    "supersample": (1, 8),
    "padding": (0, 512),
    "rays": (1, 1 << 16),
    "cones": (4, 256),
    "cone_steps": (1, 32),
    "fit_rays": (0, 4096),
    "hidden_rays": (0, 4096),
    "ray_front": (0.0, 1e12),
    "ray_back": (0.0, 1e12),
    "thickness_distance": (1e-9, 1e12),
}
INTEGERS = ("taps", "texture", "supersample", "padding", "rays", "probes", "cones", "cone_steps", "fit_rays",
            "hidden_rays")
PROBE_COUNTS = (1, 5, 9)


@dataclass(frozen=True)
class BakeSettings:
    """What to bake and how.

    radius:          AO radius R in world units (distance of the last tap).
                     ``None``: use ``radius_fraction`` of the scene's bbox diagonal.
    radius_fraction: R as a fraction of the scene's bounding-box diagonal,
                     used when ``radius`` is ``None``.
    taps:            K samples along the normal, at h_i = (0.01 + 0.12 i/(K-1)) R/0.13.
    falloff:         weight factor per tap (0.95 in the original).
    strength:        ao = clamp(1 - strength * occ, 0, 1) (3 in the original).
    sky:             multiply by the sky term 0.5 + 0.5 n.up (a lighting choice).
    up:              the up axis of the sky term; glTF is +y, many OBJ/STL are +z.
    method:          "auto": the grid, or, where the bake has no more taps than
                     the grid would have nodes (small vertex bakes), the exact
                     SDF at the taps themselves (fewer values, and exact);
                     "grid": sparse trilinear SDF grid; "exact": exact mesh SDF
                     at every tap, double precision (the reference for the
                     grid); "raytrace": not calcAO but ray-traced AO
                     (cosine-weighted hemisphere within R, Embree), the
                     reference for calcAO itself; "cones": not calcAO but
                     cones traced through the field over the hemisphere
                     (estimators/cones.py), close to ray-traced AO, without noise.
    rays:            rays per sample with method "raytrace".
    cones:           cones per sample with method "cones" (cosine-weighted, equal shares).
    cone_steps:      field reads along each cone with method "cones" (R/13 to R, geometric).
    fit_rays:        with method "cones": fit its AO per scene to ray tracing at this many
                     rays on 2,048 samples (a monotone map, checked on held-out samples:
                     estimators/fit.py); 0: the cones alone.
    hidden_rays:     rays for each sample a field can't see (inside another solid, under a
                     layer nearer than the first tap: estimators/stage.py), whatever the
                     estimator that reads a field; 0: the field's own answer there; None
                     (auto): 16 for a texture bake's many texels, 64 for vertices.
    probes:          calcAO probes per sample: 1 (along the normal, the
                     original), 5 or 9 (spread over the hemisphere, cosine-weighted).
    cell_ratio:      grid cell size as a fraction of R.  1/12 by default: the
                     largest cell whose mean error against the exact SDF stays
                     under one 8-bit step on the five assets measured (docs/how-it-works.md).
    vertex_fit:      a vertex bake's values: "point" (the AO at each vertex), "least-squares"
                     (those whose interpolation over each triangle is nearest its AO:
                     sampling/vertexfit.py), or "auto" (least squares on parts whose
                     triangles are large against the radius, points elsewhere).
    encoding:        vertex AO in glTF: "color" (COLOR_0), "uv" (spare TEXCOORD
                     + grey-ramp occlusionTexture) or "attribute" (_OCCLUSION).
    existing_color:  when a primitive already has COLOR_0 and encoding is "color":
                     "multiply" it by AO, "replace" it, or "error".  The original
                     is kept in the next free COLOR_n either way.
    texture:         AO texture size in texels (square); ``None``: a vertex bake.
    uv:              the texture bake's UV layout: "auto" (the first existing set
                     that can carry a bake, else a generated one), "existing"
                     (TEXCOORD_0 as it is), "generate" (a new xatlas layout), or
                     a set index "0", "1", ... used as it is.
    image_format:    "png" or "exr" (EXR beside the output; glTF refers to a
                     16-bit PNG copy, since glTF images are PNG or JPEG).
    bit_depth:       PNG bits per channel, 8 or 16.
    supersample:     N: average N x N sub-samples per texel.
    padding:         texels of dilation around every chart (and xatlas's gap
                     between charts); ``None``: max(2, texture / 128).
    pack_into:       a texture bake: also write AO into ``channel`` of a copy of this
                     image (an engine's packed map: Unreal's ORM R, Unity HDRP's mask
                     map G, URP's G), keeping its other channels bit for bit.
    channel:         the channel ``pack_into`` takes: "r", "g", "b" or "a".
    existing_occlusion: a texture bake of a material that already has an occlusionTexture
                     (an artist's AO, often baked from the high-poly): "multiply" (the
                     artist's map times the baked AO), "replace" it, "keep" it (the
                     material is not baked), or "error".
    compress:        a glTF output's geometry: "auto" (the input's), "none", "draco" or "meshopt".
    udim_pattern:    a UDIM bake's tile files: "mari" (name.1001.png) or "mudbox" (name_u1_v1.png).
    pack_orm:        write AO into R of the material's metallicRoughness image
                     (when it shares the UV set), keeping G and B.
    include_unlit:   bake maps for KHR_materials_unlit materials too (they ignore occlusion: none by default).
    blend_occludes:  alpha-blended (BLEND) primitives occlude too; by default
                     they receive AO but cast none (glass, decals).
    inverted:        a closed part wound inside-out (normals into it: a room,
                     a sky box): "room" bounds empty space (it occludes but is
                     not solid); "solid" keeps it solid, as the winding number says.
    two_sided:       open sheets (cards, leaves, panes: parts whose winding number
                     just behind their faces is near 1/2, not 1) seen from both
                     sides: their AO is the mean of calcAO along +n and -n.
                     "auto": sheets whose glTF material is doubleSided; "on":
                     every sheet; "off": none (along +n only).
    device:          where the field is built and the estimator runs: "cpu", "cuda"
                     (an NVIDIA GPU through CuPy, the extra aobake[cuda]), or "auto"
                     (CUDA where it can run, else the CPU).
    ray_front:       high-to-low bakes: how far a low-poly sample's projection
                     ray reaches out along its normal, world units (``None``:
                     5% of the low-poly mesh's bounding-box diagonal).
    ray_back:        the same, behind the sample (into the low-poly mesh).
    projection:      high-to-low bakes without a cage: "nearest" (the nearer hit of a
                     ray each way along the normal) or "outside-in" (the first hit of
                     one ray from ray_front out, inward for ray_front + ray_back, as
                     a cage's: Blender's, Substance's and Marmoset's rule).
    occluders:       high-to-low bakes: what casts occlusion: "high" (the high-poly source), "low" or "both".
    occlusion:       high-to-low: "scene" (all occluders), or "group" (each group its own: exploded assets).
    low_suffix, high_suffix: high-to-low: the name endings that pair bake groups (``body_low``, ``body_high``).
    floor:           "off", "auto" (a floor plane under the scene's lowest
                     point, along ``up``) or a height: the contact shadow of a
                     prop standing on the ground, for every bake.
    maps:            what is baked: AO always, and "bent-normal", "thickness" beside it
                     (docs/maps.md); each is computed only when named.
    normal_format:   a bent normal map's space: "opengl" (tangent space, +Y green: glTF's),
                     "directx" (tangent space, green flipped) or "object" (the scene's space).
    thickness_distance: how far thickness reaches into the inside, world units (``None``: the AO
                     radius); the thickness map is the mean distance over it (1 = this thick or more).
    thickness_method: "field" (read from the distance field into the inside), "rays" (ray traced:
                     the reference) or "auto" (the field where the estimator reads one, calcAO and
                     the cones, and the occluders are one closed solid; rays elsewhere).
    usd_variants:    USD input: ``"set=selection"``s, made on every prim with that set (session layer).
    usd_flatten:     USD output: the composed stage flattened, not a layer sublayering the input.
    usd_display_color: USD vertex bakes: also multiply the AO into ``primvars:displayColor``.
    """

    radius: float | None = None
    radius_fraction: float = 0.1
    taps: int = 5
    falloff: float = 0.95
    strength: float = 3.0
    sky: bool = False
    up: str = "+y"
    method: str = "auto"
    cell_ratio: float = 1 / 12
    rays: int = 256
    cones: int = 9
    cone_steps: int = 4
    fit_rays: int = 0
    hidden_rays: int | None = None
    probes: int = 1
    vertex_fit: str = "auto"
    encoding: str = "color"
    existing_color: str = "multiply"
    texture: int | None = None
    uv: str = "auto"
    image_format: str = "png"
    bit_depth: int = 8
    supersample: int = 1
    padding: int | None = None
    existing_occlusion: str = "multiply"
    compress: str = "auto"
    udim_pattern: str = "mari"
    pack_orm: bool = False
    pack_into: str | None = None
    channel: str = "r"
    include_unlit: bool = False
    blend_occludes: bool = False
    inverted: str = "room"
    two_sided: str = "auto"
    device: str = "auto"
    ray_front: float | None = None
    ray_back: float | None = None
    projection: str = "outside-in"
    occluders: str = "high"
    occlusion: str = "scene"
    low_suffix: str = "_low"
    high_suffix: str = "_high"
    floor: str | float = "off"
    maps: tuple[str, ...] = ("ao",)
    normal_format: str = "opengl"
    thickness_distance: float | None = None
    thickness_method: str = "auto"
    usd_variants: tuple[str, ...] = ()
    usd_flatten: bool = False
    usd_display_color: bool = False

    def __post_init__(self) -> None:
        check_ranges(self, RANGES, INTEGERS)
        if self.up in ("x", "y", "z"):
            object.__setattr__(self, "up", "+" + self.up)
        for name, choices in (("up", UP_AXES), ("method", METHODS), ("encoding", ENCODINGS),
                              ("existing_color", EXISTING_COLOR), ("existing_occlusion", EXISTING_OCCLUSION),
                              ("vertex_fit", VERTEX_FITS), ("compress", COMPRESSIONS), ("occluders", OCCLUDERS),
                              ("udim_pattern", UDIM_PATTERNS), ("projection", PROJECTIONS), ("occlusion", OCCLUSION)):
            _choice(name, getattr(self, name), choices)
        object.__setattr__(self, "usd_variants", usd_variants_value(self.usd_variants))
        for name in ("sky", "pack_orm", "include_unlit", "blend_occludes", "usd_flatten", "usd_display_color"):
            if not isinstance(getattr(self, name), bool):
                raise SettingsError(f"setting {name!r} must be true or false, got {getattr(self, name)!r}")
        if isinstance(self.uv, int) and not isinstance(self.uv, bool):
            object.__setattr__(self, "uv", str(self.uv))
        if not (isinstance(self.uv, str) and (self.uv in UV_MODES or (self.uv.isdigit() and int(self.uv) < 8))):
            raise SettingsError(f"setting 'uv' = {self.uv!r} is not valid: pick one of {', '.join(UV_MODES)} "
                                f"or a UV set index 0..7")
        for name, choices in (("image_format", IMAGE_FORMATS), ("inverted", INVERTED), ("two_sided", TWO_SIDED),
                              ("device", ("auto",) + tuple(registry.BACKENDS)), ("channel", CHANNELS)):
            _choice(name, getattr(self, name), choices)
        if self.pack_into is not None:
            object.__setattr__(self, "pack_into", str(self.pack_into))
            if not self.texture:
                raise SettingsError("pack_into (--pack-into) writes AO into an image: a texture bake's; add "
                                    "--texture SIZE")
            if self.pack_orm:
                raise SettingsError("--pack-into and --pack-orm both pack the AO: pick one")
        for name in ("low_suffix", "high_suffix"):
            if not isinstance(getattr(self, name), str):
                raise SettingsError(f"setting {name!r} must be text, got {getattr(self, name)!r}")
        object.__setattr__(self, "floor", floor_value(self.floor))
        object.__setattr__(self, "maps", maps_value(self.maps))
        _choice("normal_format", self.normal_format, NORMAL_FORMATS)
        _choice("thickness_method", self.thickness_method, THICKNESS_METHODS)
        check_maps(self)
        if self.probes not in PROBE_COUNTS:
            raise SettingsError(f"setting 'probes' = {self.probes!r} is not valid: pick one of "
                                f"{', '.join(map(str, PROBE_COUNTS))}")
        if self.bit_depth not in BIT_DEPTHS:
            raise SettingsError(f"setting 'bit_depth' = {self.bit_depth!r} is not valid: pick 8 or 16")
        for name in INTEGERS:
            if getattr(self, name) is not None:
                object.__setattr__(self, name, int(getattr(self, name)))

    @property
    def texture_padding(self) -> int:
        """Dilation in texels: ``padding``, or max(2, texture / 128) (16 at 2048: four clean mip levels)."""
        if self.padding is not None:
            return self.padding
        return max(2, round((self.texture or 0) / 128))

    @property
    def up_vector(self) -> tuple[float, float, float]:
        """The up axis as a unit vector."""
        axis = "xyz".index(self.up[1])
        vec = [0.0, 0.0, 0.0]
        vec[axis] = 1.0 if self.up[0] == "+" else -1.0
        return tuple(vec)  # type: ignore[return-value]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> "BakeSettings":
        return dataclasses.replace(self, **changes)


DEFAULTS = BakeSettings()
FIELDS = tuple(f.name for f in dataclasses.fields(BakeSettings))

def settings_from_mapping(values: Mapping[str, Any], base: BakeSettings = DEFAULTS, where: str = "settings") -> BakeSettings:
    """Apply ``values`` (field name -> value) over ``base``; unknown keys are errors.

    ``quality`` names a preset (``PRESETS``), applied first; the other keys override it.
    """
    values = dict(values)
    if "quality" in values:
        quality = values.pop("quality")
        if quality not in PRESETS:
            raise SettingsError(f"{where}: quality {quality!r} is not valid: pick one of {', '.join(PRESETS)}")
        values = {**PRESETS[quality], **values}
    unknown = sorted(set(values) - set(FIELDS))
    if unknown:
        raise SettingsError(
            f"{where}: unknown setting(s) {', '.join(map(repr, unknown))}; known settings are {', '.join(FIELDS)}"
        )
    if "radius" in values and "radius_fraction" in values:
        raise SettingsError(f"{where}: 'radius' and 'radius_fraction' can not be used together: pick one")
    changes = dict(values)
    if "radius_fraction" in changes:
        changes["radius"] = None
    try:
        return dataclasses.replace(base, **changes)
    except SettingsError as exc:
        raise SettingsError(f"{where}: {exc}") from None


def resolve_settings(layers: Sequence[tuple[str, Mapping[str, Any]]] = (), quality: str | None = None,
                     flags: Mapping[str, Any] | None = None) -> BakeSettings:
    """Settings from config ``layers`` ((where, values), general first, each overriding the last), then the
    ``quality`` preset named on the command line, then explicit ``flags`` (a flag always wins)."""
    settings = DEFAULTS
    for where, values in layers:
        settings = settings_from_mapping(values, base=settings, where=where)
    if quality:
        settings = settings_from_mapping({"quality": quality}, base=settings)
    flags = dict(flags or {})
    if "radius_fraction" in flags:  # a flag beats a config file's radius
        flags["radius"] = None
    return settings.replace(**flags) if flags else settings


BATCH_OUTPUT_TYPES = ("glb", "gltf", "ply", "usda", "usdc", "usdz")  # what a folder batch may write
INPUT_SUFFIXES = (".gltf", ".glb", ".fbx", ".usd", ".usda", ".usdc", ".usdz", ".obj", ".ply", ".stl", ".off")  # what a bake reads (io.load)


def variant_choices(settings: BakeSettings) -> dict[str, str]:
    return dict(item.split("=", 1) for item in settings.usd_variants)  # usd_variants as {set: selection}


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML settings file into a mapping (validated by ``settings_from_mapping``)."""
    import tomllib  # here: most commands read no config file

    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise SettingsError(f"{path}: config file not found") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SettingsError(f"{path}: not a valid TOML file: {exc}") from None
    nested = [k for k, v in data.items() if isinstance(v, dict)]
    if nested:
        raise SettingsError(f"{path}: tables are not settings ({', '.join(nested)}); use top-level keys")
    return data


def check_high_to_low(settings: BakeSettings, high, cage=None, miss_map=None) -> None:
    """Refuse high-to-low settings and files without ``high`` (``SettingsError`` naming them)."""
    if high:
        if miss_map is not None and not settings.texture:
            raise SettingsError("--miss-map draws a texture bake's projection: add --texture SIZE, or drop it")
        return
    given = [name for name in HIGH_TO_LOW if getattr(settings, name) != getattr(DEFAULTS, name)]
    given += [flag for flag, value in (("cage", cage), ("miss_map", miss_map)) if value is not None]
    if given:
        raise SettingsError(f"--{given[0].replace('_', '-')} is for high-to-low bakes: add --high HIGH, or drop it")


def bake_settings(settings: BakeSettings | None = None, changes: dict | None = None) -> BakeSettings:
    """``settings`` (or ``DEFAULTS``) with ``changes`` by field name; a ``quality`` preset applies first."""
    changes = dict(changes or {})
    quality = changes.pop("quality", None)
    unknown = sorted(set(changes) - set(FIELDS))
    if unknown:
        raise SettingsError(f"unknown setting {unknown[0]!r}: pick one of {', '.join(FIELDS)} (or quality)")
    base = settings if settings is not None else DEFAULTS
    if quality is not None:
        base = settings_from_mapping({"quality": quality}, base=base)
    return base.replace(**changes) if changes else base
