"""Output files committed atomically: paths checked before a bake, temporaries renamed only when all
are complete, the input never overwritten."""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote

from aobake.core.errors import OutputError
from aobake.io.gltf import Document
from aobake.io.usd import USD_SUFFIXES

OUTPUT_SUFFIXES = (".glb", ".gltf", ".ply", ".png", ".exr",  # .png, .exr: a texture bake's maps alone
                   ".usda", ".usdc", ".usd", ".usdz")  # USD: a layer over a USD input (output.usd)


@dataclass(frozen=True)
class Written:
    """What the writer produced: the files (final paths) and how the document changed."""

    files: tuple[Path, ...]
    changes: tuple[str, ...]
    warnings: tuple[str, ...]

    def plus(self, other: "Written") -> "Written":
        return Written(self.files + other.files, self.changes + other.changes, self.warnings + other.warnings)


def check_output(input_path: Path, output_path: Path, texture: bool = False, other_inputs=(),
                 compress: str = "auto") -> None:
    """Refuse bad output paths before any expensive stage (``other_inputs``: files the bake also reads, a
    high-poly source or a cage, which it must not overwrite either; ``compress``: ``--compress``, which only
    a glTF output has)."""
    input_path, output_path = Path(input_path), Path(output_path)
    if output_path.suffix.lower() not in OUTPUT_SUFFIXES:
        raise OutputError(f"{output_path}: unsupported output type {output_path.suffix or '(none)'!r}; "
                          f"pick one of {', '.join(OUTPUT_SUFFIXES)}")
    if compress in ("draco", "meshopt") and output_path.suffix.lower() not in (".glb", ".gltf"):
        raise OutputError(f"{output_path}: --compress {compress} compresses a glTF's geometry, and a "
                          f"{output_path.suffix} output has none: bake to a .glb or .gltf, or drop --compress")
    if not texture and output_path.suffix.lower() in (".png", ".exr"):
        raise OutputError(f"{output_path}: an image output is a texture bake's AO map alone: add --texture SIZE, "
                          f"or bake vertex AO to a .glb, .gltf or .ply")
    if output_path.suffix.lower() in USD_SUFFIXES and input_path.suffix.lower() not in USD_SUFFIXES:
        raise OutputError(f"{output_path}: a USD output is a layer over a USD input's stage; {input_path.name} "
                          f"is not USD: bake it to a .glb or .gltf")
    if texture and output_path.suffix.lower() == ".ply":
        raise OutputError(f"{output_path}: a texture bake writes glTF (the image is wired in as the "
                          f"occlusionTexture): pick a .glb or .gltf output")
    for read in (input_path, *map(Path, other_inputs)):
        if output_path.resolve() == read.resolve() or (
                output_path.exists() and read.exists() and os.path.samefile(output_path, read)):
            what = "the input file" if read is input_path else f"an input of the bake ({read})"
            raise OutputError(f"{output_path}: output is {what}; aobake never overwrites its input, "
                              f"pick another output path")
    check_folder(output_path)


def check_folder(path: Path) -> None:
    """Refuse a file path whose folder is missing or read-only, or that is a folder."""
    path = Path(path)
    folder = path.parent
    if not folder.is_dir():
        raise OutputError(f"{path}: output folder {str(folder)!r} does not exist")
    if not os.access(folder, os.W_OK):
        raise OutputError(f"{path}: output folder {str(folder)!r} is not writable")
    if path.is_dir():
        raise OutputError(f"{path}: is a folder; give an output file name")


def external_files(doc: Document | None, source: Path) -> list[Path]:
    """The files an input glTF names by URI (buffers, images): never to be overwritten."""
    if doc is None:
        return []
    uris = [getattr(item, "uri", None) for item in list(doc.gltf.buffers) + list(doc.gltf.images)]
    return [source.parent / unquote(u) for u in uris if u and not u.startswith("data:")]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def commit_files(files: dict[Path, bytes], changes=(), warnings=(), protected=()) -> Written:
    """Write every file to a temporary beside it, then rename all; on failure leave nothing.

    A destination that is one of the ``protected`` files (the input and what it
    references) is refused before anything is written.
    """
    guarded = {Path(p).resolve() for p in protected}
    for final in files:
        if Path(final).resolve() in guarded:
            raise OutputError(f"{final}: writing it would overwrite an input file; pick another output name "
                              f"or folder")
    temps: list[tuple[Path, Path]] = []
    mode = 0o666 & ~_umask()
    try:
        for final, data in files.items():
            final.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
            temps.append((Path(tmp), final))
            os.chmod(tmp, mode)  # mkstemp makes 0600; an output gets the usual permissions
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        for tmp, final in temps:
            os.replace(tmp, final)
    except OSError as exc:
        for tmp, _ in temps:
            tmp.unlink(missing_ok=True)
        raise OutputError(f"can't write {exc.filename or 'output'}: {exc.strerror or exc}") from None
    return Written(tuple(files), tuple(changes), tuple(warnings))
