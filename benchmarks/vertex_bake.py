"""Whole-process wall time and peak memory of `aobake bake` (a benchmark, not a test).

    python benchmarks/vertex_bake.py [--repeat 3] [--assets ../shared/assets]

Runs the installed ``aobake`` command in a fresh process per run, on the
69k-triangle Stanford bunny and its 1.1M-triangle subdivision, with default
settings (sparse grid) and with ``--method exact``; prints the median wall time
and the peak resident memory (from wait4's rusage) of each.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aobake.study import run_process  # noqa: E402
WORKLOADS = ["stanford-bunny.obj", "derived/stanford-bunny_subdiv2_1.1M.ply"]
METHODS = [[], ["--method", "exact"]]


def run_once(cmd: list[str]) -> tuple[float, float]:
    wall, peak, _ = run_process(cmd)
    return wall, peak


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--assets", type=Path, default=ROOT.parent / "shared" / "assets")
    args = ap.parse_args()
    exe = shutil.which("aobake") or str(Path(sys.executable).parent / "aobake")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}; median of {args.repeat}")
    print(f"{'workload':44s} {'method':7s} {'wall s':>8s} {'peak MiB':>9s}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in WORKLOADS:
            for extra in METHODS:
                cmd = [exe, "bake", str(args.assets / name), str(Path(tmp) / "out.glb"), *extra]
                runs = [run_once(cmd) for _ in range(args.repeat)]
                wall = statistics.median(r[0] for r in runs)
                peak = max(r[1] for r in runs)
                print(f"{name:44s} {'exact' if extra else 'grid':7s} {wall:8.2f} {peak:9.0f}", flush=True)


if __name__ == "__main__":
    main()
