"""An FBX file's GlobalSettings, read from the file itself (binary or ASCII): its unit and its axes.

Assimp (through assimp_py) applies the unit (``io.fbx``) but exposes no scene metadata, so the axes are read
here: ``UpAxis``, ``FrontAxis``, ``CoordAxis`` (0, 1, 2 for X, Y, Z) with their ``...Sign`` (+1 or -1), and
``UnitScaleFactor`` (centimetres per unit).  ``to_gltf`` is the rotation that takes the file's axes to
glTF's: its up to +Y, its front to +Z, its coord (right) axis to +X.  Blender's default export writes Y
up, Z front, X coord (the identity); a Z-up file gives the usual -90 degree turn about X.

The binary format: a 27-byte header (magic, version), then node records, each with its end offset, its
property count and bytes (32-bit fields before version 7500, 64-bit from it), a name and typed properties
('S' strings, 'I' ints, 'D' doubles, ...), then nested records ended by a null record.  Only the records
down to ``GlobalSettings/Properties70/P`` are decoded; the others are skipped by their end offsets.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MAGIC = b"Kaydara FBX Binary  \x00"
AXES = ("UpAxis", "FrontAxis", "CoordAxis")
DEFAULTS = {"UpAxis": 1, "UpAxisSign": 1, "FrontAxis": 2, "FrontAxisSign": 1, "CoordAxis": 0, "CoordAxisSign": 1,
            "UnitScaleFactor": 1.0}  # Y up, Z front, X coord, centimetres: FBX's own defaults


@dataclass(frozen=True)
class FbxSettings:
    """What the file says (or the defaults, with ``problem`` saying why)."""

    up: tuple[int, int]      # (axis, sign)
    front: tuple[int, int]
    coord: tuple[int, int]
    unit_cm: float           # UnitScaleFactor: centimetres per file unit
    problem: str | None = None

    @property
    def to_gltf(self) -> np.ndarray:
        """(3, 3) the rotation from the file's axes to glTF's (rows: where +X, +Y, +Z come from)."""
        rows = np.zeros((3, 3))
        for row, (axis, sign) in zip((0, 1, 2), (self.coord, self.up, self.front)):
            rows[row, axis] = sign
        return rows

    def describe(self) -> str:
        names = "XYZ"
        axes = ", ".join(f"{label} {'+-'[sign < 0]}{names[axis]}" for label, (axis, sign) in
                         (("up", self.up), ("front", self.front), ("right", self.coord)))
        return f"unit {self.unit_cm:g} cm, {axes}" + (f" ({self.problem})" if self.problem else "")


def read_settings(path: Path) -> FbxSettings:
    """The GlobalSettings of the FBX at ``path``; FBX's defaults, with ``problem`` set, where they are missing
    or contradictory (two axes the same, a sign not +-1)."""
    data = Path(path).read_bytes()
    try:
        found = _binary(data) if data.startswith(MAGIC) else _ascii(data.decode("utf-8", "replace"))
    except (struct.error, ValueError, IndexError) as exc:
        found, problem = {}, f"its GlobalSettings could not be read ({exc})"
    else:
        problem = None if found else "it has no GlobalSettings"
    values = {**DEFAULTS, **{k: v for k, v in found.items() if k in DEFAULTS}}
    axes = [int(values[a]) for a in AXES]
    signs = [int(values[a + "Sign"]) for a in AXES]
    if sorted(axes) != [0, 1, 2] or any(s not in (1, -1) for s in signs):
        problem = (f"its axes are contradictory (UpAxis {axes[0]}, FrontAxis {axes[1]}, CoordAxis {axes[2]}, "
                   f"signs {signs})")
        axes, signs = [DEFAULTS[a] for a in AXES], [1, 1, 1]
    unit = float(values["UnitScaleFactor"])
    if not np.isfinite(unit) or unit <= 0:
        problem, unit = f"its UnitScaleFactor {unit} is not a positive number", 1.0
    return FbxSettings(*zip(axes, signs), unit_cm=unit, problem=problem)


def _ascii(text: str) -> dict:
    """``P: "Name", "type", "label", "flags", value`` lines inside the ASCII file's GlobalSettings block."""
    start = text.find("GlobalSettings:")
    if start < 0:
        return {}
    out = {}
    for name, value in re.findall(r'P:\s*"(\w+)"\s*,\s*"[^"]*"\s*,\s*"[^"]*"\s*,\s*"[^"]*"\s*,\s*([-+0-9.eE]+)',
                                  text[start:start + 20000]):
        if name in DEFAULTS and name not in out:
            out[name] = float(value) if name == "UnitScaleFactor" else int(float(value))
    return out


def _binary(data: bytes) -> dict:
    version = struct.unpack_from("<I", data, 23)[0]
    wide = version >= 7500
    offset = 27
    while offset < len(data):
        end, name, props, children = _record(data, offset, wide)
        if end == 0:
            break
        if name == b"GlobalSettings":
            return _global_settings(data, children, end, wide)
        offset = end
    return {}


def _record(data: bytes, offset: int, wide: bool):
    """(end offset, name, properties' offset, children's offset) of the record at ``offset``; end 0: null."""
    fmt, size = ("<QQQ", 24) if wide else ("<III", 12)
    end, count, length = struct.unpack_from(fmt, data, offset)
    if end == 0:
        return 0, b"", (0, 0), 0
    if not offset < end <= len(data):  # a damaged file: an end that does not move on, or lies past the file
        raise ValueError(f"a record at byte {offset} ends at {end}")
    name_length = data[offset + size]
    name = data[offset + size + 1: offset + size + 1 + name_length]
    props = offset + size + 1 + name_length
    return end, name, (props, count), props + length


def _global_settings(data: bytes, offset: int, end: int, wide: bool) -> dict:
    out = {}
    while offset < end:
        child_end, name, props, children = _record(data, offset, wide)
        if child_end == 0:
            break
        if name == b"Properties70":
            p = children
            while p < child_end:
                p_end, p_name, (at, count), _ = _record(data, p, wide)
                if p_end == 0:
                    break
                values = _properties(data, at, count)
                if p_name == b"P" and len(values) >= 5 and isinstance(values[0], str) and values[0] in DEFAULTS:
                    out[values[0]] = values[4]
                p = p_end
        offset = child_end
    return out


def _properties(data: bytes, at: int, count: int) -> list:
    """The typed properties of a record (scalars and strings; arrays are skipped)."""
    scalars = {b"Y": "<h", b"C": "<?", b"I": "<i", b"F": "<f", b"D": "<d", b"L": "<q"}
    out = []
    for _ in range(count):
        kind = data[at: at + 1]
        at += 1
        if kind in scalars:
            value = struct.unpack_from(scalars[kind], data, at)[0]
            at += struct.calcsize(scalars[kind])
            out.append(value)
        elif kind in (b"S", b"R"):
            length = struct.unpack_from("<I", data, at)[0]
            raw = data[at + 4: at + 4 + length]
            at += 4 + length
            out.append(raw.decode("utf-8", "replace") if kind == b"S" else raw)
        elif kind in (b"f", b"d", b"l", b"i", b"b"):
            _, _, compressed = struct.unpack_from("<III", data, at)
            at += 12 + compressed
            out.append(None)
        else:
            raise ValueError(f"unknown property type {kind!r}")
    return out
