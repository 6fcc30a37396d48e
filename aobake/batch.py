"""Batch bakes of folders: discover -> plan (settings, outputs, content keys) -> run -> manifest.

Every file is an independent job.  Jobs run in this process (``workers=1``),
in worker processes (``workers>1``), or as tasks on a Dask cluster
(``scheduler``).  A manifest in the output folder records, per input, the
content key of its last successful bake (input bytes, companion files,
settings, aobake version) and the hash of each output, so a rerun skips what
is unchanged and an interrupted batch resumes.  Outputs are committed
atomically by the bake itself (or, from a cluster, by this process), and the
manifest is rewritten atomically after every finished file.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
import time
import traceback
from itertools import takewhile
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence
from urllib.parse import unquote

from . import __version__
from .errors import EXIT_FAILED, AobakeError, OutputError, SettingsError
from .settings import BATCH_OUTPUT_TYPES, BakeSettings, load_toml, resolve_settings

SUPPORTED = (".glb", ".gltf", ".obj", ".ply", ".stl", ".off")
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
    key: str                       # sha256 of version, settings, input and companion bytes
    estimate: int                  # rough peak memory of the bake, bytes (for scheduling only)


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
         quality: str | None = None, flags: dict | None = None, out_type: str = "glb") -> tuple[list[Job], list[Outcome]]:
    """Jobs for every file under ``root``, and the files refused before baking (bad folder config, an
    output that would land on an input)."""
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
    names = [output_root / Path(p.relative_to(root)).with_suffix("." + out_type) for p in sources]
    clashes = {n for n in names if names.count(n) > 1}
    jobs, refused = [], []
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
        jobs.append(Job(source, rel, output, extra, settings, content_key(source, extra, settings),
                        estimate_bytes(source, extra, settings)))
    inputs = {p.resolve() for job in jobs for p in (job.source, *job.companions)}
    kept = []
    for job in jobs:
        if job.output.resolve() in inputs:
            refused.append(Outcome(job.rel, "failed", error=f"{job.output}: the output would land on an input "
                                                            f"file; pick another output folder",
                                   exit_code=OutputError.exit_code))
        else:
            kept.append(job)
    return kept, refused


# -- the manifest ---------------------------------------------------------------------------------------------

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

    def record(self, job: Job, outputs: Sequence[str]) -> None:
        hashes = {}
        for out in outputs:
            path = Path(out)
            try:
                name = path.resolve().relative_to(self.root.resolve()).as_posix()
            except ValueError:
                continue
            hashes[name] = file_hash(path)
        self.entries[job.rel] = {"key": job.key, "outputs": hashes, "source": str(job.source)}

    def forget(self, rel: str) -> None:
        self.entries.pop(rel, None)

    def save(self) -> None:
        from .write import commit_files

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


# -- running one job ------------------------------------------------------------------------------------------

_stage_queue = None


def _init_worker(queue, threads: int) -> None:
    """Worker-process set-up: where stage messages go, the command line's memory settings (as its own
    process has them), and a fair share of the cores for numba."""
    global _stage_queue
    _stage_queue = queue
    from .budget import tune_command_line

    tune_command_line()
    try:
        import numba

        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    except Exception:
        pass


def run_job(job: Job, stage: Callable[[str, str], None] | None = None) -> Outcome:
    """Bake one job; every failure becomes a failed ``Outcome`` (never an exception)."""
    from .pipeline import bake

    def progress(name, message):
        if stage is not None:
            stage(job.rel, name)
        elif _stage_queue is not None:
            _stage_queue.put((job.rel, name))

    started = time.perf_counter()
    made = next((d for d in reversed([job.output.parent, *job.output.parent.parents]) if not d.exists()), None)
    try:
        job.output.parent.mkdir(parents=True, exist_ok=True)
        report = bake(job.source, job.output, job.settings, progress=progress)
    except Exception as exc:
        if made is not None:  # a failed file leaves no empty folders behind
            _remove_empty(job.output.parent, made)
        return _failure(job, exc, time.perf_counter() - started)
    return Outcome(job.rel, "baked", time.perf_counter() - started, report.outputs, report.warnings)


def _remove_empty(leaf: Path, top: Path) -> None:
    for folder in [leaf, *leaf.parents]:
        try:
            folder.rmdir()
        except OSError:
            return
        if folder == top:
            return


def _failure(job: Job, exc: Exception, seconds: float) -> Outcome:
    if isinstance(exc, AobakeError):
        return Outcome(job.rel, "failed", seconds, error=str(exc), exit_code=exc.exit_code)
    if isinstance(exc, OSError):
        return Outcome(job.rel, "failed", seconds, error=f"{job.source}: {exc.strerror or exc}", exit_code=EXIT_FAILED)
    # a bug in aobake: report it and go on with the batch
    return Outcome(job.rel, "failed", seconds, exit_code=EXIT_FAILED,
                   error=f"{job.source}: internal error ({type(exc).__name__}: {exc}); please report it\n"
                         + "".join(traceback.format_exception(exc, limit=-6)))


def run_job_remote(job: Job, payload: dict[str, bytes]) -> tuple[Outcome, dict[str, bytes]]:
    """A Dask task: bake ``job`` from the input bytes in ``payload`` in a scratch folder of the worker, and
    return the outcome with the output files' bytes (names relative to the output's folder).  Needs no
    storage shared with the client; the client commits the files."""
    with tempfile.TemporaryDirectory(prefix="aobake-") as scratch:
        base = Path(scratch) / "in"
        for name, data in payload.items():
            path = base / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        out_dir = Path(scratch) / "out"
        out_dir.mkdir()
        local = Job(base / next(iter(payload)), job.rel, out_dir / job.output.name, (), job.settings, job.key,
                    job.estimate)
        outcome = run_job(local, stage=lambda rel, name: None)
        if outcome.error:  # name the client's file, not the scratch copy
            outcome = Outcome(outcome.rel, outcome.status, outcome.seconds, error=outcome.error.replace(
                str(local.source), str(job.source)), exit_code=outcome.exit_code)
        files = {}
        if outcome.status == "baked":
            files = {p.relative_to(out_dir).as_posix(): p.read_bytes() for p in out_dir.rglob("*") if p.is_file()}
        return outcome, files


def payload_of(job: Job) -> dict[str, bytes]:
    """The input and its companions as bytes, keyed by paths that keep their relative layout (the input
    first; ``..`` references get enough leading folders to stay inside the scratch folder)."""
    rels = [os.path.normpath(os.path.relpath(p, job.source.parent)) for p in job.companions]
    depth = max((len(list(takewhile(lambda part: part == "..", Path(r).parts))) for r in rels), default=0)
    base = Path(*(["_"] * depth)) if depth else Path()
    payload = {(base / job.source.name).as_posix(): job.source.read_bytes()}
    for path, rel in zip(job.companions, rels):
        name = os.path.normpath(base / rel)
        if path.is_file() and not name.startswith(".."):
            payload[Path(name).as_posix()] = path.read_bytes()
    return payload


# -- running a batch ------------------------------------------------------------------------------------------

@dataclass
class BatchResult:
    outcomes: list[Outcome] = field(default_factory=list)
    seconds: float = 0.0
    interrupted: bool = False

    @property
    def failed(self) -> list[Outcome]:
        return [o for o in self.outcomes if o.status == "failed"]

    def counts(self) -> dict[str, int]:
        return {s: sum(o.status == s for o in self.outcomes) for s in ("baked", "skipped", "failed")}

    def to_dict(self) -> dict[str, Any]:
        return {"aobake": __version__, "seconds": self.seconds, "interrupted": self.interrupted,
                "counts": self.counts(), "files": [o.to_dict() for o in self.outcomes]}


def run_batch(jobs: list[Job], refused: list[Outcome], output_root: Path, *, workers: int = 1,
              scheduler: str | None = None, force: bool = False, fail_fast: bool = False,
              memory_budget: int | None = None, events: BatchEvents | None = None) -> BatchResult:
    """Run ``jobs``: skip the unchanged ones, bake the rest, record each success in the manifest."""
    events = events or BatchEvents()
    started = time.perf_counter()
    output_root = Path(output_root)
    output_root.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(output_root)
    manifest = Manifest(output_root)
    result = BatchResult()
    events.planned(jobs, refused)
    for outcome in refused:
        result.outcomes.append(outcome)
        events.finished(outcome)
    todo = []
    for job in jobs:
        if not force and manifest.is_current(job):
            outcome = Outcome(job.rel, "skipped", outputs=tuple(
                str(output_root / n) for n in manifest.entries[job.rel]["outputs"]))
            result.outcomes.append(outcome)
            events.finished(outcome)
        else:
            todo.append(job)

    def finish(job: Job, outcome: Outcome) -> bool:
        if outcome.status == "baked":
            manifest.record(job, outcome.outputs)
        else:
            manifest.forget(job.rel)
        manifest.save()
        result.outcomes.append(outcome)
        events.finished(outcome)
        return fail_fast and outcome.status == "failed"

    try:
        if scheduler:
            _run_dask(todo, scheduler, finish)
        elif workers <= 1 or len(todo) <= 1:
            for job in todo:
                if finish(job, run_job(job, events.stage)):
                    break
        else:
            _run_processes(todo, workers, finish, events, memory_budget)
    except KeyboardInterrupt:
        result.interrupted = True
    result.seconds = time.perf_counter() - started
    result.outcomes.sort(key=lambda o: o.rel)
    return result


def _run_processes(todo: list[Job], workers: int, finish, events: BatchEvents, memory_budget: int | None):
    """Worker processes; a job starts when a worker is free and its memory estimate fits beside the running
    ones' (one too large for the budget runs alone)."""
    import multiprocessing

    from .budget import SHARE, available_bytes

    budget = memory_budget if memory_budget is not None else int(SHARE * available_bytes())
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    threads = max(1, (os.cpu_count() or 1) // workers)
    pending = list(todo)
    running: dict[Future, Job] = {}
    stop = False
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker,
                             initargs=(queue, threads)) as pool:
        try:
            while (pending and not stop) or running:
                while pending and not stop and len(running) < workers:
                    used = sum(j.estimate for j in running.values())
                    fits = [j for j in pending if used + j.estimate <= budget]
                    job = fits[0] if fits else (pending[0] if not running else None)
                    if job is None:
                        break  # wait for memory to free up
                    pending.remove(job)
                    running[pool.submit(run_job, job)] = job
                done, _ = wait(list(running), timeout=0.2, return_when=FIRST_COMPLETED)
                while not queue.empty():
                    try:
                        events.stage(*queue.get_nowait())
                    except Exception:
                        break
                for future in done:
                    job = running.pop(future)
                    try:
                        outcome = future.result()
                    except Exception as exc:  # the worker died (killed, out of memory)
                        outcome = Outcome(job.rel, "failed", error=f"{job.source}: the worker baking it died "
                                                                   f"({type(exc).__name__}: {exc})",
                                          exit_code=EXIT_FAILED)
                    stop = finish(job, outcome) or stop
        except KeyboardInterrupt:
            for future in running:
                future.cancel()
            for process in list(getattr(pool, "_processes", {}).values()):
                process.terminate()
            raise


def _run_dask(todo: list[Job], scheduler: str, finish):
    """Files as tasks on a Dask cluster; outputs come back as bytes and are committed here.  A worker that
    dies mid-file has its task retried on another (Dask's allowed-failures), else the file is reported."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise SettingsError("--scheduler needs Dask distributed: pip install 'aobake[cluster]'") from None
    from .write import commit_files

    try:
        client = Client(scheduler, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise SettingsError(f"--scheduler {scheduler}: can't connect to the Dask scheduler ({exc})") from None
    with client:
        futures = {}
        for job in todo:
            try:
                payload = payload_of(job)
            except OSError as exc:
                if finish(job, Outcome(job.rel, "failed", error=f"{job.source}: {exc.strerror or exc}",
                                       exit_code=EXIT_FAILED)):
                    return
                continue
            future = client.submit(run_job_remote, job, payload, key=f"aobake-{job.key[:16]}-{job.rel}", pure=False)
            futures[future] = job
        for future in as_completed(list(futures)):
            job = futures[future]
            try:
                outcome, files = future.result()
                if outcome.status == "baked":
                    targets = {job.output.parent / name: data for name, data in files.items()}
                    commit_files(targets, protected=[job.source, *job.companions])
                    outcome = Outcome(job.rel, "baked", outcome.seconds, tuple(str(p) for p in targets),
                                      outcome.warnings)
            except AobakeError as exc:
                outcome = Outcome(job.rel, "failed", error=str(exc), exit_code=exc.exit_code)
            except Exception as exc:  # KilledWorker and the like
                outcome = Outcome(job.rel, "failed", error=f"{job.source}: the cluster could not bake it "
                                                           f"({type(exc).__name__}: {exc})", exit_code=EXIT_FAILED)
            if finish(job, outcome):
                for other in futures:
                    other.cancel()
                return
