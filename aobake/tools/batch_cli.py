"""``aobake bake FOLDER -o OUT``: plan and run a batch, show its progress, print the summary, write the report.

Progress is a bar on a terminal (files done/total, ETA, the current file and stage), one plain line per
finished file otherwise, nothing with ``-q``.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import click

from aobake.tools.batch import BatchEvents, Outcome, discover, plan, run_batch
from aobake.tools.batch.pairs import unpaired_highs
from aobake.core.errors import EXIT_FAILED
from aobake.io.files import check_folder, commit_files

EXIT_INTERRUPTED = 130


def run_folder(root: Path, output_root: Path, *, config, quality, flags, include, exclude, workers, scheduler,
               force, fail_fast, out_type, report, verbose, quiet, high_root: Path | None = None) -> int:
    """Bake every file under ``root`` into ``output_root``; returns the exit code (1 if any file failed).
    ``high_root``: a pair batch, each file high-to-low from the high-poly file it pairs with
    (``batch.pairs``)."""
    jobs, refused = plan(root, output_root, include=include, exclude=exclude, config=config, quality=quality,
                         flags=flags, out_type=out_type, high_root=high_root)
    lonely = unpaired_highs({job.high for job in jobs}, high_root, discover(high_root, output_root)) \
        if high_root is not None else []
    if lonely and not quiet:
        click.echo(f"{len(lonely)} high-poly file(s) no low-poly file pairs with: {', '.join(lonely)}", err=True)
    Path(output_root).mkdir(parents=True, exist_ok=True)
    if report:
        check_folder(Path(report))
    display = Display(quiet=quiet, verbose=verbose, terminal=sys.stderr.isatty())
    result = run_batch(jobs, refused, output_root, workers=workers or os.cpu_count() or 1, scheduler=scheduler,
                       force=force, fail_fast=fail_fast, events=display.events())
    display.close()
    if not quiet:
        click.echo(summary(result.outcomes, result.seconds))
    if report:
        data = result.to_dict() | ({"unpaired_high": lonely} if high_root is not None else {})
        commit_files({Path(report): json.dumps(data, indent=2).encode()},
                     protected=[p for j in jobs for p in (j.source, *j.inputs_beside)])
    if result.interrupted:
        click.echo("interrupted: rerun the same command to resume (finished files are skipped)", err=True)
        return EXIT_INTERRUPTED
    return EXIT_FAILED if result.failed else 0


class Display:
    """Turns batch events into a tqdm bar (terminal) or plain lines."""

    def __init__(self, quiet: bool, verbose: bool, terminal: bool):
        self.quiet, self.verbose, self.terminal = quiet, verbose, terminal
        self.bar = None
        self.total = 0
        self.done = 0
        self.current: dict[str, str] = {}

    def events(self) -> BatchEvents:
        return BatchEvents(planned=self.planned, stage=self.stage, finished=self.finished)

    def planned(self, jobs, refused) -> None:
        self.total = len(jobs) + len(refused)
        if self.quiet:
            return
        if self.terminal:
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, unit="file", file=sys.stderr, dynamic_ncols=True,
                            bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}] {postfix}")
        else:
            click.echo(f"baking {self.total} file(s)", err=True)

    def stage(self, rel: str, stage: str) -> None:
        self.current[rel] = stage
        if self.bar is not None:
            self.bar.set_postfix_str(", ".join(f"{r}: {s}" for r, s in self.current.items()), refresh=True)
        elif self.verbose and not self.quiet:
            click.echo(f"  {rel}: {stage}", err=True)

    def finished(self, outcome: Outcome) -> None:
        self.done += 1
        self.current.pop(outcome.rel, None)
        if self.quiet:
            return
        line = f"[{self.done}/{self.total}] {outcome.status:<7} {outcome.rel}"
        if outcome.status == "baked":
            line += f" ({outcome.seconds:.1f} s)"
        if outcome.counts:
            c = outcome.counts
            line += (f" [{c.get('projected_hits', 0):,} hit, {c.get('projected_fallbacks', 0):,} fallback, "
                     f"{c.get('projected_misses', 0):,} missed]")
        if outcome.error:
            line += f": {outcome.error.splitlines()[0]}"
        if self.bar is not None:
            self.bar.write(line, file=sys.stderr)
            self.bar.update(1)
        else:
            click.echo(line, err=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def summary(outcomes: list[Outcome], seconds: float) -> str:
    """The end-of-batch table: per file status, time, warnings (or the error), and the totals."""
    width = max([len(o.rel) for o in outcomes] + [4])
    lines = [f"{'file':<{width}}  {'status':<7}  {'time':>7}  warnings / error"]
    for o in outcomes:
        time_text = f"{o.seconds:6.1f}s" if o.status == "baked" else "      -"
        note = o.error.splitlines()[0] if o.error else (f"{len(o.warnings)}: {o.warnings[0]}" if o.warnings else "")
        lines.append(f"{o.rel:<{width}}  {o.status:<7}  {time_text}  {note}")
    counts = {s: sum(o.status == s for o in outcomes) for s in ("baked", "skipped", "failed")}
    lines.append(f"{len(outcomes)} file(s): {counts['baked']} baked, {counts['skipped']} skipped (unchanged), "
                 f"{counts['failed']} failed, in {seconds:.1f} s")
    return "\n".join(lines)
