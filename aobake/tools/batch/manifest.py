"""The batch manifest: per input, the content key of its last good bake and the hash of each output."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Sequence

from aobake.core.version import __version__
from aobake.tools.batch.plan import MANIFEST_NAME, TEMP_PATTERN, Job


def file_hash(path: Path) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


class Manifest:
    """Per input (relative path): the content key of its last successful bake and its outputs' hashes."""

    def __init__(self, output_root: Path):
        self.path = Path(output_root) / MANIFEST_NAME
        self.root = Path(output_root)
        self.entries: dict[str, dict] = {}
        if self.path.is_file():
            try:
                data = json.loads(self.path.read_text())
                if data.get("format") == 1 and isinstance(data.get("files"), dict):
                    self.entries = data["files"]
            except (OSError, ValueError):
                self.entries = {}  # a damaged manifest only costs a rebake

    def is_current(self, job: Job) -> bool:
        entry = self.entries.get(job.rel)
        if not entry or entry.get("key") != job.key or not entry.get("outputs"):
            return False
        return all(file_hash(self.root / name) == digest for name, digest in entry["outputs"].items())

    def record(self, job: Job, outputs: Sequence[str], counts: dict | None = None) -> None:
        """``job``'s key and outputs' hashes; a pair's high-poly file and its projection ``counts`` too."""
        hashes = {}
        for out in outputs:
            path = Path(out)
            try:
                name = path.resolve().relative_to(self.root.resolve()).as_posix()
            except ValueError:
                continue
            hashes[name] = file_hash(path)
        self.entries[job.rel] = {"key": job.key, "outputs": hashes, "source": str(job.source)}
        if job.high:
            self.entries[job.rel].update(high=str(job.high), projection=counts or {})

    def forget(self, rel: str) -> None:
        self.entries.pop(rel, None)

    def save(self) -> None:
        from aobake.io.files import commit_files

        self.root.mkdir(parents=True, exist_ok=True)
        data = {"format": 1, "aobake": __version__, "files": dict(sorted(self.entries.items()))}
        commit_files({self.path: json.dumps(data, indent=1).encode()})


def remove_stale_temporaries(output_root: Path) -> int:
    """Delete the temporaries an interrupted bake left (commit_files' ``.NAME.XXXXXXXX.tmp``)."""
    removed = 0
    for folder, _, files in os.walk(output_root):
        for name in files:
            if TEMP_PATTERN.match(name):
                Path(folder, name).unlink(missing_ok=True)
                removed += 1
    return removed
