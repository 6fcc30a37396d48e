"""Running batch jobs: in this process, in worker processes, or as tasks on a Dask cluster."""

from __future__ import annotations

import os
import tempfile
import time
import traceback
from itertools import takewhile
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from aobake.core.errors import EXIT_FAILED, AobakeError, SettingsError
from aobake.core.version import __version__
from aobake.tools.batch.manifest import Manifest, remove_stale_temporaries
from aobake.tools.batch.plan import BatchEvents, Job, Outcome


# -- running one job ------------------------------------------------------------------------------------------

_stage_queue = None


def _init_worker(queue, threads: int) -> None:
    """Worker-process set-up: where stage messages go, the command line's memory settings (as its own
    process has them), and a fair share of the cores for numba."""
    global _stage_queue
    _stage_queue = queue
    from aobake.core.budget import tune_command_line

    tune_command_line()
    try:
        import numba

        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    except Exception:
        pass


HIGH_FOLDER = "__high__"  # where a pair's high-poly file goes in a remote task's scratch folder


def run_job(job: Job, stage: Callable[[str, str], None] | None = None) -> Outcome:
    """Bake one job; every failure becomes a failed ``Outcome`` (never an exception)."""
    from aobake import bake

    def progress(name, message):
        if stage is not None:
            stage(job.rel, name)
        elif _stage_queue is not None:
            _stage_queue.put((job.rel, name))

    started = time.perf_counter()
    made = next((d for d in reversed([job.output.parent, *job.output.parent.parents]) if not d.exists()), None)
    try:
        job.output.parent.mkdir(parents=True, exist_ok=True)
        report = bake(job.source, job.output, job.settings, high=job.high, progress=progress)
    except Exception as exc:
        if made is not None:  # a failed file leaves no empty folders behind
            _remove_empty(job.output.parent, made)
        return _failure(job, exc, time.perf_counter() - started)
    projection = {k: v for k, v in report.counts.items() if k.startswith("projected_")} if job.high else None
    return Outcome(job.rel, "baked", time.perf_counter() - started, report.outputs, report.warnings,
                   counts=projection)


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
        high = base / HIGH_FOLDER / job.high.name if job.high else None
        local = Job(base / next(iter(payload)), job.rel, out_dir / job.output.name, (), job.settings, job.key,
                    job.estimate, high)
        outcome = run_job(local, stage=lambda rel, name: None)
        if outcome.error:  # name the client's files, not the scratch copies
            error = outcome.error.replace(str(local.source), str(job.source))
            if job.high:
                error = error.replace(str(local.high), str(job.high))
            outcome = Outcome(outcome.rel, outcome.status, outcome.seconds, error=error, exit_code=outcome.exit_code)
        files = {}
        if outcome.status == "baked":
            files = {p.relative_to(out_dir).as_posix(): p.read_bytes() for p in out_dir.rglob("*") if p.is_file()}
        return outcome, files


def payload_of(job: Job) -> dict[str, bytes]:
    """The input and its companions as bytes, keyed by paths that keep their relative layout (the input
    first; ``..`` references get enough leading folders to stay inside the scratch folder); a pair's
    high-poly file and its companions likewise, under ``HIGH_FOLDER``."""
    payload = _files_of(job.source, job.companions, Path())
    if job.high:
        payload.update(_files_of(job.high, job.high_companions, Path(HIGH_FOLDER)))
    return payload


def _files_of(source: Path, extra: tuple[Path, ...], under: Path) -> dict[str, bytes]:
    rels = [os.path.normpath(os.path.relpath(p, source.parent)) for p in extra]
    depth = max((len(list(takewhile(lambda part: part == "..", Path(r).parts))) for r in rels), default=0)
    base = under / Path(*(["_"] * depth)) if depth else under
    files = {(base / source.name).as_posix(): source.read_bytes()}
    for path, rel in zip(extra, rels):
        name = os.path.normpath(base / rel)
        if path.is_file() and not os.path.relpath(name, under).startswith(".."):
            files[Path(name).as_posix()] = path.read_bytes()
    return files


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
            manifest.record(job, outcome.outputs, outcome.counts)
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

    from aobake.core.budget import SHARE, available_bytes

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
    from aobake.io.files import commit_files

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
                    commit_files(targets, protected=[job.source, *job.companions, *job.inputs_beside])
                    outcome = Outcome(job.rel, "baked", outcome.seconds, tuple(str(p) for p in targets),
                                      outcome.warnings, counts=outcome.counts)
            except AobakeError as exc:
                outcome = Outcome(job.rel, "failed", error=str(exc), exit_code=exc.exit_code)
            except Exception as exc:  # KilledWorker and the like
                outcome = Outcome(job.rel, "failed", error=f"{job.source}: the cluster could not bake it "
                                                           f"({type(exc).__name__}: {exc})", exit_code=EXIT_FAILED)
            if finish(job, outcome):
                for other in futures:
                    other.cancel()
                return
