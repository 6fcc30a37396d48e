"""Bake groups: which parts of the low-poly mesh take their detail from which parts of the high-poly one.

Parts are paired by name, as Substance and Marmoset pair them: ``body_low`` with ``body_high`` (the
suffixes are settings).  A part's name is its glTF node's name (else its mesh's), or the object's name
in an OBJ; where the high-poly source comes as several files, each file is a group of its own, named
after the file.  Projection never crosses groups, so exploded or touching parts can't project onto each
other.  Where no name pairs up at all and neither side was given as named pieces, everything is one
group: a single sculpt over a single game mesh.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aobake.core.errors import LoadError
from aobake.io.scene import Scene

MESH_SUFFIX = re.compile(r"\.(gltf|glb|obj|ply|stl|off)$", re.IGNORECASE)


@dataclass(frozen=True)
class Groups:
    """The pairing of LOW's and HIGH's parts.

    names:        the group names, in order (``("scene",)`` when everything is one group).
    low:          (L,) int64 group of each LOW part; -1: unpaired (its samples project nowhere, AO 1).
    high:         (H,) int64 group of each HIGH part; -1: unpaired (it occludes, nothing projects onto it).
    unpaired_low, unpaired_high: the names of the parts left out, for the report.
    """

    names: tuple[str, ...]
    low: np.ndarray
    high: np.ndarray
    unpaired_low: tuple[str, ...] = ()
    unpaired_high: tuple[str, ...] = ()

    def warnings(self) -> list[str]:
        out = []
        if self.unpaired_low:
            out.append(f"{len(self.unpaired_low)} low-poly parts have no high-poly part of the same name (their "
                       f"AO is 1): {', '.join(self.unpaired_low[:5])}" + (", ..." if len(self.unpaired_low) > 5 else ""))
        if self.unpaired_high:
            out.append(f"{len(self.unpaired_high)} high-poly parts pair with no low-poly part (they only occlude): "
                       f"{', '.join(self.unpaired_high[:5])}" + (", ..." if len(self.unpaired_high) > 5 else ""))
        return out


def part_names(scene: Scene) -> list[str]:
    """The name of each part: its glTF node's (else its mesh's), or its object's, without a file suffix."""
    out = []
    for part in scene.parts:
        name = None
        if scene.document is not None and part.node is not None:
            gltf = scene.document.gltf
            name = gltf.nodes[part.node].name or (gltf.meshes[part.mesh].name if part.mesh is not None else None)
        out.append(MESH_SUFFIX.sub("", name if name else part.name))
    return out


def strip(name: str, suffix: str) -> str:
    """``name`` without ``suffix`` at its end (case-insensitive), lower-cased: the key parts pair on."""
    key = name.lower()
    return key[: -len(suffix)] if suffix and key.endswith(suffix.lower()) and len(key) > len(suffix) else key


def pair_groups(low: Scene, high: Scene, low_suffix: str, high_suffix: str,
                high_files: tuple[str, ...] | None = None, where: str = "--high") -> Groups:
    """Pair LOW's parts with HIGH's by name (``high_files``: the file each HIGH part came from, when HIGH
    was several files: a group per file)."""
    low_names = part_names(low)
    high_names = list(high_files) if high_files is not None else part_names(high)
    low_keys = [strip(n, low_suffix) for n in low_names]
    high_keys = [strip(Path(n).stem if high_files is not None else n, high_suffix) for n in high_names]
    shared = sorted(set(low_keys) & set(high_keys))
    if not shared:
        if high_files is not None and len(set(high_files)) > 1:
            raise LoadError(f"{where}: no high-poly file pairs with a low-poly part by name (low parts: "
                            f"{', '.join(sorted(set(low_keys))[:6])}; high files: "
                            f"{', '.join(sorted(set(high_keys))[:6])}); name them body{low_suffix} / "
                            f"body{high_suffix}, or give one high-poly file")
        return Groups(("scene",), np.zeros(len(low.parts), np.int64), np.zeros(len(high.parts), np.int64))
    index = {key: i for i, key in enumerate(shared)}
    low_group = np.array([index.get(k, -1) for k in low_keys], np.int64)
    high_group = np.array([index.get(k, -1) for k in high_keys], np.int64)
    return Groups(tuple(shared), low_group, high_group,
                  tuple(n for n, g in zip(low_names, low_group) if g < 0),
                  tuple(sorted({n for n, g in zip(high_names, high_group) if g < 0})))
