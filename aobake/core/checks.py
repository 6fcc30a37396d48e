"""The settings' validation helpers (``core.settings`` calls them), and the names of the maps a bake can
write beside AO (``--maps``), with how a bent normal map is expressed (``--normal-format``).

Kept apart from ``settings`` so that the one dataclass stays readable; nothing here imports aobake.
"""

from __future__ import annotations

import math
from typing import Any

from aobake.core.errors import SettingsError

MAP_NAMES = ("ao", "bent-normal", "thickness")  # --maps: what a bake writes (AO is always baked)
NORMAL_FORMATS = ("opengl", "directx", "object")  # --normal-format: a bent normal map's space and green
THICKNESS_METHODS = ("auto", "field", "rays")  # --thickness-method: the field (auto: where one is read), or rays
FLOORS = ("off", "auto")


def maps_value(value: Any) -> tuple[str, ...]:
    """``--maps`` as a tuple of ``MAP_NAMES``, AO first, each once: from "ao,bent-normal" or a sequence.

    AO is always baked (the AO stage is the bake); the other names add maps.  Unknown names are refused."""
    names = value.split(",") if isinstance(value, str) else list(value) if isinstance(value, (list, tuple)) else None
    if names is None:
        raise SettingsError(f"setting 'maps' = {value!r} is not valid: give names from {', '.join(MAP_NAMES)}, "
                            f"comma-separated")
    names = [str(n).strip().lower().replace("_", "-") for n in names if str(n).strip()]
    unknown = [n for n in names if n not in MAP_NAMES]
    if unknown:
        raise SettingsError(f"setting 'maps' (--maps): {unknown[0]!r} is not a map: pick from {', '.join(MAP_NAMES)}")
    return tuple(n for n in MAP_NAMES if n == "ao" or n in names)


def floor_value(value: Any) -> str | float:
    """``floor`` as "off", "auto" or a finite height (a number, or text that reads as one)."""
    if value in FLOORS:
        return value
    try:
        height = float(value) if not isinstance(value, bool) else math.nan
    except (TypeError, ValueError):
        height = math.nan
    if not math.isfinite(height):
        raise SettingsError(f"setting 'floor' = {value!r} is not valid: pick off, auto or a height (a number)")
    return height


def choice(name: str, value: Any, choices: tuple[str, ...]) -> None:
    """Refuse ``value`` of setting ``name`` unless it is one of ``choices``."""
    if value not in choices:
        raise SettingsError(f"setting {name!r} = {value!r} is not valid: pick one of {', '.join(choices)}")


def check_ranges(settings, ranges: dict, integers: tuple[str, ...]) -> None:
    """Refuse a numeric setting outside its inclusive ``ranges`` entry (or not a number; not whole where it
    is one of ``integers``); ``None`` passes (auto)."""
    for name, (low, high) in ranges.items():
        value = getattr(settings, name)
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SettingsError(f"setting {name!r} must be a number, got {value!r}")
        if name in integers and int(value) != value:
            raise SettingsError(f"setting {name!r} must be a whole number, got {value!r}")
        if not (math.isfinite(value) and low <= value <= high):
            raise SettingsError(
                f"setting {name!r} = {value!r} is out of range: pick a value in [{low:g}, {high:g}]"
            )


def check_maps(settings) -> None:
    """Refuse map options without the map they shape: ``normal_format`` without "bent-normal",
    ``thickness_distance`` and ``thickness_method`` without "thickness" (in ``settings.maps``); and field
    thickness with the ray tracer, which builds no field."""
    if settings.normal_format != "opengl" and "bent-normal" not in settings.maps:
        raise SettingsError("--normal-format shapes the bent normal map: add --maps ao,bent-normal, or drop it")
    if settings.thickness_distance is not None and "thickness" not in settings.maps:
        raise SettingsError("--thickness-distance shapes the thickness map: add --maps ao,thickness, or drop it")
    if settings.thickness_method != "auto" and "thickness" not in settings.maps:
        raise SettingsError("--thickness-method shapes the thickness map: add --maps ao,thickness, or drop it")
    if settings.thickness_method == "field" and settings.method == "raytrace":
        raise SettingsError("--thickness-method field reads the distance field, which --method raytrace does not "
                            "build: use --thickness-method rays (or auto), or another --method")


def usd_variants_value(value) -> tuple[str, ...]:
    """``usd_variants`` as a tuple of ``"set=selection"`` (a string may hold several, comma-separated)."""
    items = value.split(",") if isinstance(value, str) else list(value or ())
    out = []
    for item in items:
        item = str(item).strip()
        name, sep, choice = item.partition("=")
        if not sep or not name.strip() or not choice.strip():
            raise SettingsError(f"setting 'usd_variants': {item!r} is not SET=SELECTION (e.g. wheels=wheelRed)")
        out.append(f"{name.strip()}={choice.strip()}")
    return tuple(out)
