"""Where a whole ``aobake bake`` process spends its time, fixed costs apart from the work (issue 40):

    python benchmarks/fixed_costs.py [--runs 3] [--json benchmarks/results/fixed_costs.json]

For each workload (a game prop's map on its own UVs, the truck's on a generated layout, vertex bakes of a
scan, a CAD part and a game scene), median of ``--runs`` fresh processes:

- **start-up**: the interpreter alone (``python -c pass``);
- **imports**: what ``import aobake.tools.cli`` adds (``-X importtime``'s cumulative figure);
- **numba**: importing numba and loading a cached kernel (``aobake.core.jit``'s deferred start, timed in a
  process of its own: a small vertex bake takes numpy paths and never pays it);
- **stages**: each stage's seconds from the bake's own report (load, uv, samples, project, sdf, ao, fit,
  write), and what is left of the process's wall time (the report, the writer's last bytes, exit).

The kernels must be compiled already (an editable install compiles them: docs/performance.md); a first
run after changing a kernel shows its compile in its stage.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aobake.tools.study import machine  # noqa: E402

ASSETS = ROOT.parent / "shared" / "assets"
WORKLOADS = [("prop 2048^2, own UVs", "WaterBottle/PF_WaterBottle_MR.gltf", ["--texture", "2048"]),
             ("truck 2048^2, generated", "CesiumMilkTruck.glb", ["--texture", "2048"]),
             ("scan per vertex", "stanford-bunny.obj", []),
             ("CAD part per vertex", "fandisk.obj", []),
             ("game scene per vertex", "kenney-city/building-small-c.glb", [])]


def wall(cmd: list[str], cwd=None) -> float:
    started = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return time.perf_counter() - started


def import_seconds() -> float:
    """``import aobake.tools.cli``'s cumulative import time, from ``-X importtime``."""
    run = subprocess.run([sys.executable, "-X", "importtime", "-c", "import aobake.tools.cli"], cwd=ROOT,
                         capture_output=True, text=True, check=True)
    found = [int(m.group(1)) for m in re.finditer(r"\|\s*(\d+) \| aobake\.tools\.cli$", run.stderr, re.M)]
    return found[-1] / 1e6 if found else float("nan")


NUMBA = ("import time; t = time.perf_counter(); import numpy as np; from aobake.io.scene import _cross_kernel; "
         "v = np.zeros((3, 3)); f = np.array([[0, 1, 2]]); o = np.empty((1, 3)); _cross_kernel(v, f, o); "
         "print(time.perf_counter() - t)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    median = statistics.median
    start = median(wall([sys.executable, "-c", "pass"]) for _ in range(args.runs))
    imports = median(import_seconds() for _ in range(args.runs))
    numba = median(float(subprocess.run([sys.executable, "-c", NUMBA], cwd=ROOT, capture_output=True, text=True,
                                        check=True).stdout) for _ in range(args.runs))
    print(f"start-up {start:.3f} s | imports {imports:.3f} s | numba's start (import + a cached kernel) "
          f"{numba:.3f} s")
    record = {"date": time.strftime("%Y-%m-%d"), "machine": machine(), "startup_s": start, "imports_s": imports, "numba_s": numba,
              "workloads": {}}
    with tempfile.TemporaryDirectory(prefix="aobake-fixed-") as tmp:
        report = Path(tmp) / "report.json"
        for label, name, extra in WORKLOADS:
            cmd = [sys.executable, "-m", "aobake", "bake", str(ASSETS / name), str(Path(tmp) / "out.glb"), *extra,
                   "--report", str(report), "-q"]
            runs = []
            for _ in range(args.runs):
                seconds = wall(cmd, cwd=ROOT)
                runs.append((seconds, json.loads(report.read_text())["timings"]))
            whole = median(r[0] for r in runs)
            stages = {k: median(r[1].get(k, 0.0) for r in runs) for k in runs[0][1]}
            inside = stages.pop("total", sum(stages.values()))  # (the report's own sum of the stages)
            rest = whole - inside
            record["workloads"][label] = {"wall_s": whole, "stages": stages, "outside_stages_s": rest}
            parts = ", ".join(f"{k} {v:.2f}" for k, v in stages.items() if v >= 0.005)
            print(f"{label:<24} {whole:6.2f} s | {parts} | outside the stages {rest:.2f} s", flush=True)
    if args.json:
        args.json.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
