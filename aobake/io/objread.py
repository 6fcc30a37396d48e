"""A fast reader for plain triangle OBJ files, the same scene trimesh would load, without trimesh.

Importing trimesh (and the scipy modules it pulls in) costs 0.25-0.3 s, a fifth of a small vertex bake.
Most OBJ files that come out of scanners and mesh tools are plain: ``v`` / ``vt`` / ``vn`` lines, triangles,
at most one material.  ``read_plain_obj`` reads exactly those, and declines (returns None) on anything else,
which then goes to trimesh: polygons, objects and groups, several materials, negative or split indices
(``f 1/5/9``), vertex colours, line continuations, inline comments, numbers in any other form.  What it
accepts it loads the way ``trimesh.load(path, force="scene", process=False)`` does: only the vertices the
triangles use, in file order; UVs and normals of those vertices; the geometry named after the file.
tests/test_objread.py checks it against trimesh on every OBJ asset, generated variants and mutated files.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# Possessive quantifiers (no backtracking): 10x faster on a block of 100k lines.
_NUM = r"[-+]?+(?:\d++\.?+\d*+|\.\d++)(?:[eE][-+]?+\d++)?+"
_ROWS = {  # keyword -> a block of its lines, each exactly this
    "v": re.compile(rf"(?:v ++{_NUM} ++{_NUM} ++{_NUM} *+\n)*+"),
    "vt": re.compile(rf"(?:vt ++{_NUM} ++{_NUM} *+\n)*+"),
    "vn": re.compile(rf"(?:vn ++{_NUM} ++{_NUM} ++{_NUM} *+\n)*+"),
}
_CORNER = {  # a face corner's form -> its pattern, and how many indices it holds
    "v": (r"\d++", 1), "v/t": (r"\d++/\d++", 2), "v//n": (r"\d++//\d++", 2), "v/t/n": (r"\d++/\d++/\d++", 3),
}
_IGNORED = ("#", "s ", "mtllib ", "usemtl ")


@dataclass(frozen=True)
class PlainObj:
    """What trimesh's loader would give for a plain OBJ: one geometry."""

    name: str
    vertices: np.ndarray          # (V, 3) float64, only those the faces use, in file order
    faces: np.ndarray             # (F, 3) int64 into ``vertices``
    normals: np.ndarray | None    # (V, 3) the file's ``vn`` of each vertex, or None
    uv: np.ndarray | None         # (V, 2) the file's ``vt`` (v up), or None


def read_plain_obj(path: Path) -> PlainObj | None:
    """``path`` read as a plain triangle OBJ, or None where it is not one (trimesh reads those)."""
    try:
        text = path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    if "\\" in text or "\r" in text.replace("\r\n", "\n") or "\t" in text:
        return None
    lines = text.replace("\r\n", "\n").split("\n")
    rows = {key: [ln for ln in lines if ln.startswith(key + " ")] for key in ("v", "f")}
    vertex_data = [ln for ln in lines if ln.startswith("v") and not ln.startswith("v ")]
    rows.update({key: [ln for ln in vertex_data if ln.startswith(key + " ")] for key in ("vt", "vn")})
    other = [ln for ln in lines if not ln.startswith(("v", "f "))]
    ignored = [ln for ln in other if ln.startswith(_IGNORED)]
    if sum(map(len, rows.values())) + len(other) != len(lines) or not rows["f"] or not rows["v"] or \
            any(ln.strip() for ln in other if not ln.startswith(_IGNORED)):
        return None  # o, g, l, p, vp, curves, leading spaces...: trimesh's
    if not _one_material(path, text, lines, ignored):
        return None
    columns = {}
    for key, pattern in _ROWS.items():
        block = "\n".join(rows[key]) + "\n" if rows[key] else ""
        if not pattern.fullmatch(block):
            return None
        width = 2 if key == "vt" else 3
        values = _numbers(" ".join(ln[len(key) + 1:] for ln in rows[key]), np.float64)
        if len(values) != width * len(rows[key]):
            return None
        columns[key] = values.reshape(-1, width)
    form = _face_form(rows["f"][0])
    if form is None:
        return None
    corner, count = _CORNER[form]
    block = "\n".join(rows["f"]) + "\n"
    if not re.fullmatch(rf"(?:f ++{corner} ++{corner} ++{corner} *+\n)*+", block):
        return None
    ids = _numbers(" ".join(ln[2:] for ln in rows["f"]).replace("/", " "), np.int64)
    if len(ids) != 3 * count * len(rows["f"]):
        return None
    ids = ids.reshape(-1, 3, count) - 1
    faces = ids[:, :, 0]
    if (ids != faces[:, :, None]).any():
        return None  # a corner's UV or normal index differs from its position's: trimesh splits those
    v, vt, vn = columns["v"], columns["vt"], columns["vn"]
    if faces.min() < 0 or faces.max() >= len(v):
        return None
    has_uv, has_normal = "/t" in form, form.endswith("n")
    if (has_uv and faces.max() >= len(vt)) or (has_normal and faces.max() >= len(vn)):
        return None
    if vn.size and not has_normal:
        return None  # normals given but not referenced: trimesh's choice, not guessed here
    used = np.zeros(len(v), bool)
    used[faces.ravel()] = True
    inverse = np.cumsum(used) - 1
    return PlainObj(name=path.name, vertices=v[used], faces=inverse[faces],
                    normals=vn[used] if has_normal else None, uv=vt[used] if has_uv else None)


def _numbers(text: str, dtype) -> np.ndarray:
    """The whitespace-separated numbers of ``text`` (checked by the row patterns), as trimesh parses them."""
    if not text.strip():
        return np.zeros(0, dtype)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return np.fromstring(text, sep=" ", dtype=dtype)


def _face_form(line: str) -> str | None:
    tokens = line.split()
    first = tokens[1] if len(tokens) > 1 else ""
    for form, (pattern, _) in _CORNER.items():
        if re.fullmatch(pattern, first):
            return form
    return None


def _one_material(path: Path, text: str, lines: list[str], ignored: list[str]) -> bool:
    """At most one ``usemtl``, before every face, and a material library of at most one material: trimesh
    then makes one geometry named after the file."""
    uses = [ln for ln in ignored if ln.startswith("usemtl ")]
    libraries = [ln for ln in ignored if ln.startswith("mtllib ")]
    if len(uses) > 1 or len(libraries) > 1 or text.count("mtllib") != len(libraries):
        return False
    if uses and lines.index(uses[0]) > next(i for i, ln in enumerate(lines) if ln.startswith("f ")):
        return False
    if libraries:
        try:
            mtl = (path.parent / libraries[0][len("mtllib "):].strip()).read_text("utf-8", errors="replace")
        except OSError:
            return True  # trimesh finds no material either
        if len({ln.split(maxsplit=1)[-1].strip() for ln in mtl.splitlines() if ln.strip().startswith("newmtl")}) > 1:
            return False
    return True
