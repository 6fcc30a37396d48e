"""Batch planning: discover a folder's files, resolve each one's settings and output, and key its content."""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence
from urllib.parse import unquote

from aobake.core.errors import AobakeError, OutputError, SettingsError
from aobake.core.settings import BATCH_OUTPUT_TYPES, INPUT_SUFFIXES, BakeSettings, load_toml, resolve_settings
from aobake.core.version import __version__
from aobake.tools.batch.pairs import pair_files

SUPPORTED = INPUT_SUFFIXES
CONFIG_NAME = "aobake.toml"
MANIFEST_NAME = ".aobake-manifest.json"
TEMP_PATTERN = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp$")  # commit_files' temporaries (mkstemp)


@dataclass(frozen=True)
class Job:
    """One file of a batch: where it is, where its bake goes, with which settings, and its content key."""

    source: Path
    rel: str                       # the input's path under the batch's root, posix
    output: Path
    companions: tuple[Path, ...]   # files the input names (buffers, images, .mtl and its maps)
    settings: BakeSettings
    key: str                       # sha256 of version, settings, input and companion bytes (and the high's)
    estimate: int                  # rough peak memory of the bake, bytes (for scheduling only)
    high: Path | None = None       # a pair batch's high-poly file (``pairs.pair_files``)
    high_companions: tuple[Path, ...] = ()

    @property
    def inputs_beside(self) -> tuple[Path, ...]:
        """The files a bake reads besides the input and its companions: the high-poly file and its own."""
        return (self.high, *self.high_companions) if self.high else ()


@dataclass(frozen=True)
class Outcome:
    """What became of a job: ``baked``, ``skipped`` (unchanged since its last bake) or ``failed``."""

    rel: str
    status: str
    seconds: float = 0.0
    outputs: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    error: str | None = None
    exit_code: int = 0
    counts: dict | None = None     # a high-to-low bake's projection: hits, fallbacks, misses

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class BatchEvents:
    """Callbacks of a running batch (all optional): planned jobs, a job's stage, a finished job."""

    planned: Callable[[list[Job], list[Outcome]], None] = lambda jobs, failed: None
    stage: Callable[[str, str], None] = lambda rel, stage: None
    finished: Callable[[Outcome], None] = lambda outcome: None


# -- discover and plan ----------------------------------------------------------------------------------------

def glob_regex(pattern: str) -> re.Pattern:
    """A gitignore-style glob as a regex over posix relative paths: ``*`` and ``?`` stay inside one folder,
    ``**`` crosses folders; a pattern without ``/`` matches a file name at any depth."""
    if "/" not in pattern.rstrip("/"):
        pattern = "**/" + pattern
    out, i = [], 0
    while i < len(pattern):
        if pattern.startswith("**/", i):
            out.append("(?:.*/)?")
            i += 3
        elif pattern.startswith("**", i):
            out.append(".*")
            i += 2
        elif pattern[i] == "*":
            out.append("[^/]*")
            i += 1
        elif pattern[i] == "?":
            out.append("[^/]")
            i += 1
        else:
            out.append(re.escape(pattern[i]))
            i += 1
    return re.compile("".join(out) + "$")


def discover(root: Path, output_root: Path, include: Sequence[str] = (), exclude: Sequence[str] = ()) -> list[Path]:
    """Every supported mesh file under ``root`` (sorted), filtered by the globs; never inside ``output_root``
    or a hidden folder."""
    root, output_root = Path(root), Path(output_root).resolve()
    includes = [glob_regex(p) for p in include]
    excludes = [glob_regex(p) for p in exclude]
    found = []
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and (Path(folder) / d).resolve() != output_root)
        for name in sorted(files):
            path = Path(folder) / name
            rel = path.relative_to(root).as_posix()
            if path.suffix.lower() not in SUPPORTED:
                continue
            if includes and not any(r.match(rel) for r in includes):
                continue
            if any(r.match(rel) for r in excludes):
                continue
            found.append(path)
    return sorted(found, key=lambda p: p.relative_to(root).as_posix())


def companions(path: Path) -> tuple[Path, ...]:
    """The files ``path`` names and a bake reads or carries along: a .gltf's buffers and images, an .obj's
    material libraries and their texture maps.  Unreadable references are left to the bake to report."""
    path = Path(path)
    suffix = path.suffix.lower()
    found: list[Path] = []
    try:
        if suffix == ".gltf":
            data = json.loads(path.read_text(encoding="utf-8"))
            for item in list(data.get("buffers") or []) + list(data.get("images") or []):
                uri = item.get("uri") if isinstance(item, dict) else None
                if isinstance(uri, str) and uri and not uri.startswith("data:"):
                    found.append(path.parent / unquote(uri))
        elif suffix == ".obj":
            for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
                if line.startswith("mtllib"):
                    mtl = path.parent / line.split(None, 1)[1].strip()
                    found.append(mtl)
                    if mtl.is_file():
                        for entry in mtl.read_text(encoding="utf-8", errors="replace").splitlines():
                            words = entry.split()
                            if words and words[0].startswith(("map_", "bump", "disp", "norm")) and len(words) > 1:
                                found.append(mtl.parent / words[-1])
    except (OSError, ValueError, AttributeError, IndexError):
        pass
    return tuple(dict.fromkeys(found))


def content_key(source: Path, extra: Iterable[Path], settings: BakeSettings) -> str:
    """sha256 over aobake's version, the settings, and every byte of the input and its companions."""
    digest = hashlib.sha256()
    digest.update(f"aobake {__version__}\n".encode())
    digest.update(json.dumps(settings.to_dict(), sort_keys=True, default=str).encode())
    for path in (source, *extra):
        digest.update(f"\n{path.name}\n".encode())
        try:
            with open(path, "rb") as fh:
                for block in iter(lambda: fh.read(1 << 20), b""):
                    digest.update(block)
        except OSError:
            digest.update(b"<missing>")
    return digest.hexdigest()


def folder_layers(root: Path, source: Path, base: list[tuple[str, dict]]) -> list[tuple[str, dict]]:
    """Config layers for ``source``: ``base`` (--config), then every aobake.toml from ``root`` down to the
    file's folder; the nearer file overrides the farther, key by key."""
    layers = list(base)
    folder = Path(source).parent
    chain = [folder, *folder.parents]
    root = Path(root)
    chain = chain[:chain.index(root) + 1] if root in chain else [folder]
    for directory in reversed(chain):
        config = directory / CONFIG_NAME
        if config.is_file():
            layers.append((str(config), load_toml(config)))
    return layers


def estimate_bytes(source: Path, extra: Iterable[Path], settings: BakeSettings) -> int:
    """A rough peak-memory estimate for scheduling (the bake itself refuses what can't fit): a fixed
    interpreter cost, the mesh's bytes on disk times a measured factor, and the texel samples."""
    size = 0
    for path in (source, *extra):
        try:
            size += path.stat().st_size
        except OSError:
            pass
    texels = 0.6 * settings.texture ** 2 * settings.supersample ** 2 if settings.texture else 0
    return int(300 * 2 ** 20 + 40 * size + 330 * texels)


def plan(root: Path, output_root: Path, *, include=(), exclude=(), config: Path | None = None,
         quality: str | None = None, flags: dict | None = None, out_type: str = "glb",
         high_root: Path | None = None) -> tuple[list[Job], list[Outcome]]:
    """Jobs for every file under ``root``, and the files refused before baking (bad folder config, an
    output that would land on an input; with ``high_root``, a low-poly file no high-poly file pairs with:
    ``pairs.pair_files``)."""
    root, output_root = Path(root), Path(output_root)
    if not root.is_dir():
        raise SettingsError(f"{root}: not a folder")
    if output_root.exists() and not output_root.is_dir():
        raise OutputError(f"{output_root}: output of a folder batch must be a folder")
    if output_root.resolve() == root.resolve():
        raise OutputError(f"{output_root}: the output folder is the input folder; pick another so no output "
                          f"can land on an input")
    if out_type not in BATCH_OUTPUT_TYPES:
        raise SettingsError(f"output type {out_type!r} is not valid: pick one of {', '.join(BATCH_OUTPUT_TYPES)}")
    base = [(str(config), load_toml(config))] if config else []
    sources = discover(root, output_root, include, exclude)
    highs, refused = {}, []
    if high_root is not None:
        if not Path(high_root).is_dir():
            raise SettingsError(f"{high_root}: --high with a folder batch must be a folder of high-poly files")
        suffixes = resolve_settings(base, quality, flags)
        highs, unpaired = pair_files(root, sources, Path(high_root), discover(Path(high_root), output_root),
                                     suffixes.low_suffix, suffixes.high_suffix)
        refused = [Outcome(source.relative_to(root).as_posix(), "failed", error=why, exit_code=SettingsError.exit_code)
                   for source, why in unpaired.items()]
        sources = [s for s in sources if s in highs]
    names = [output_root / Path(p.relative_to(root)).with_suffix("." + out_type) for p in sources]
    clashes = {n for n in names if names.count(n) > 1}
    jobs = []
    for source, name in zip(sources, names):
        rel = source.relative_to(root).as_posix()
        output = name.with_name(source.name + "." + out_type) if name in clashes else name
        extra = companions(source)
        try:
            settings = resolve_settings(folder_layers(root, source, base), quality, flags)
            if settings.texture and out_type == "ply":
                raise OutputError(f"{output}: a texture bake writes glTF; use the glb or gltf output type")
        except AobakeError as exc:
            refused.append(Outcome(rel, "failed", error=str(exc), exit_code=exc.exit_code))
            continue
        high = highs.get(source)
        high_extra = companions(high) if high else ()
        files = (*extra, *((high, *high_extra) if high else ()))
        jobs.append(Job(source, rel, output, extra, settings, content_key(source, files, settings),
                        estimate_bytes(source, files, settings), high, high_extra))
    inputs = {p.resolve() for job in jobs for p in (job.source, *job.companions, *job.inputs_beside)}
    kept = []
    for job in jobs:
        if job.output.resolve() in inputs:
            refused.append(Outcome(job.rel, "failed", error=f"{job.output}: the output would land on an input "
                                                            f"file; pick another output folder",
                                   exit_code=OutputError.exit_code))
        else:
            kept.append(job)
    return kept, refused
