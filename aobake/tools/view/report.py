"""A map alone, looked at through its bake's report: ``aobake bake crate.glb crate_ao.png --texture 1024
--report r.json``, then ``aobake view r.json`` (what the Blender add-on's button does after a texture bake).

The report names the model (``input``), the files written (``outputs``: the AO maps, one a group in the
groups' order, and any maps beside them) and, per map, the UV set it fits and its materials (``uv``).  The
model is read as it is and each map put on its materials' parts through that set, as a viewer would read
it from an occlusionTexture.  A report of a bake that wrote a glTF (the output, or the layout beside a map
on a generated atlas) is viewed through that glTF.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

from aobake.core.errors import LoadError
from aobake.core.settings import CHANNELS
from aobake.tools.mapview import Texture
from aobake.tools.preview import Look, read_look

EXTRA = ("_bent", "_thickness")  # the maps beside an AO map (output.extramaps): not AO


def read_report(path: Path) -> Look:
    """The ``Look`` of the bake ``path`` (a ``--report`` JSON) reports, or ``LoadError`` naming it."""
    from aobake.io.image import decode

    try:
        data = json.loads(Path(path).read_text())
        model, outputs, groups = data["input"], [Path(p) for p in data["outputs"]], data.get("uv") or []
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise LoadError(f"{path}: not the report of an aobake bake (--report): {exc}") from None
    outputs = [_found(p, path) for p in outputs]
    viewable = [p for p in outputs if p.suffix.lower() in (".glb", ".gltf")]
    if viewable:
        return read_look(viewable[-1])
    stems = {p.stem for p in outputs}
    maps = [p for p in outputs if not any(p.stem.endswith(e) and p.stem[:-len(e)] in stems for e in EXTRA)]
    if not groups or len(maps) != len(groups):
        raise LoadError(f"{path}: reports {len(maps)} map(s) for {len(groups)} UV layout(s): no map alone to view")
    look = read_look(_found(Path(model), path))
    parts = list(look.parts)
    channel = CHANNELS.index((data.get("settings") or {}).get("channel", "r")) if (
        data.get("settings") or {}).get("pack_into") else 0
    for group, map_path in zip(groups, maps):
        sets = re.findall(r"TEXCOORD_(\d+)", str(group.get("uv", "")))  # the file's own set, or an earlier atlas
        if group.get("tiles") or len(sets) != 1:
            raise LoadError(f"{path}: {map_path.name} is on {group.get('uv')}"
                            f"{' in UDIM tiles' if group.get('tiles') else ''}: aobake view can't show it")
        k = int(sets[0])
        materials = {m["material"] for m in group.get("materials", [])}
        pixels = decode(map_path.read_bytes(), map_path.suffix)
        pixels = pixels[..., [min(channel, pixels.shape[2] - 1)]]
        for i, part in enumerate(look.scene.parts):
            uv = look.scene.part_texcoords(part, k) if part.material in materials else None
            if uv is not None:
                parts[i] = dataclasses.replace(parts[i], ao_source="occlusionTexture",
                                               ao_texture=Texture(pixels, uv), ao_strength=1.0)
    return Look(look.scene, tuple(parts))


def _found(file: Path, report: Path) -> Path:
    """``file`` as the report names it: from the working folder, else from the report's folder."""
    return file if file.is_absolute() or file.exists() else Path(report).parent / file
