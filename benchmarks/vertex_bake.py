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
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WORKLOADS = ["stanford-bunny.obj", "derived/stanford-bunny_subdiv2_1.1M.ply"]
METHODS = [[], ["--method", "exact"]]


def run_once(cmd: list[str]) -> tuple[float, float]:
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{proc.stderr.read().decode()}")
    return wall, usage.ru_maxrss / 1024  # KiB -> MiB on Linux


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
