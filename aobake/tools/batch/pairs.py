"""Pair batches: ``aobake bake LOWS/ -o OUT/ --high HIGHS/`` pairs each low-poly file with a high-poly one.

A low-poly file ``x_low.*`` (the ``--low-suffix``, as for bake groups) pairs with the high-poly file
``x_high.*`` (the ``--high-suffix``) or ``x.*`` under the high-poly folder, in the same sub-folder
(``LOWS/props/crate_low.fbx`` with ``HIGHS/props/crate_high.obj``), or anywhere under it when that name
is found once.  Names compare case-insensitively, whatever the formats.  A low-poly file with no high-poly
partner, or with several, is refused by name (the rest of the batch goes on); high-poly files no low-poly
file pairs with are listed (``unpaired_highs``).
"""

from __future__ import annotations

from pathlib import Path


def pair_key(path: Path, root: Path, suffix: str) -> tuple[str, str]:
    """(sub-folder, name without ``suffix``), lowercase: what pairs a file."""
    rel = path.relative_to(root)
    stem = path.stem.lower()
    if suffix and stem.endswith(suffix.lower()) and len(stem) > len(suffix):
        stem = stem[: -len(suffix)]
    return rel.parent.as_posix().lower(), stem


def pair_files(root: Path, lows: list[Path], high_root: Path, highs: list[Path], low_suffix: str,
               high_suffix: str) -> tuple[dict[Path, Path], dict[Path, str]]:
    """({low file: its high file}, {unpaired low file: why}) for ``lows`` under ``root`` and ``highs``, the
    high-poly files found under ``high_root``."""
    by_key: dict[tuple[str, str], list[Path]] = {}
    by_name: dict[str, list[Path]] = {}
    for high in highs:
        key = pair_key(high, high_root, high_suffix)
        by_key.setdefault(key, []).append(high)
        by_name.setdefault(key[1], []).append(high)
    paired, unpaired = {}, {}
    for low in lows:
        folder, name = pair_key(low, root, low_suffix)
        found = by_key.get((folder, name)) or by_name.get(name, [])
        if len(found) == 1:
            paired[low] = found[0]
        elif not found:
            unpaired[low] = (f"{low}: no high-poly file pairs with it (looked for {name}{high_suffix}.* or "
                             f"{name}.* under {high_root})")
        else:
            unpaired[low] = (f"{low}: several high-poly files pair with it ({', '.join(str(p) for p in found)}): "
                             f"rename all but one, or keep them in the low-poly file's sub-folder")
    return paired, unpaired


def unpaired_highs(paired_with: set[Path], high_root: Path, highs: list[Path]) -> list[str]:
    """The high-poly files of ``highs`` (under ``high_root``) not in ``paired_with`` (posix paths under it)."""
    return [h.relative_to(high_root).as_posix() for h in highs if h not in paired_with]
