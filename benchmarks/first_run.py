"""The first bake after a fresh install against the second, in clean virtual environments:

    python benchmarks/first_run.py [--runs 2] [--json benchmarks/results/first_run.json]

For each of two installs of a copy of this checkout (``pip install -e``; pip's cache serves the wheels):
the kernels compiled ahead by the build backend (the default, ``tools/packaging/backend.py``), and with
``AOBAKE_NO_WARM=1`` (numba compiles each kernel on its first call, as before), it times whole
``aobake bake`` processes, first and then warm: a game prop's map on its own UVs (the water bottle at
1024^2), the truck at 2048^2 on a generated layout, and the bunny per vertex.  It prints the install's
seconds, each bake's, and the first-to-warm ratio (the aim: at most 1.5).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT.parent / "shared" / "assets"
BAKES = [("bottle-1024", "WaterBottle/PF_WaterBottle_MR.gltf", ["--texture", "1024"]),
         ("truck-2048", "CesiumMilkTruck.glb", ["--texture", "2048"]),
         ("bunny-vertex", "stanford-bunny.obj", [])]


def timed(cmd, env=None, cwd=None) -> float:
    started = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return time.perf_counter() - started


def install(tmp: Path, warm: bool) -> tuple[Path, float]:
    """A copy of the checkout's tracked files installed editable into a new venv: (its python, seconds)."""
    tree = tmp / "checkout"
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for name in filter(None, files.decode().split("\0")):
        (tree / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, tree / name)
    subprocess.run([sys.executable, "-m", "venv", str(tmp / "venv")], check=True)
    python = tmp / "venv" / "bin" / "python"
    subprocess.run([python, "-m", "pip", "install", "-q", "--upgrade", "pip"], check=True)
    env = {**os.environ, **({} if warm else {"AOBAKE_NO_WARM": "1"})}
    return python, timed([python, "-m", "pip", "install", "-q", "-e", str(tree)], env)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=2, help="warm bakes after the first (the median is kept)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    record = {"date": time.strftime("%Y-%m-%d"), "cores": os.cpu_count(), "installs": {}}
    for warm in (True, False):
        label = "compiled ahead" if warm else "AOBAKE_NO_WARM=1"
        with tempfile.TemporaryDirectory(prefix="aobake-first-") as tmp:
            python, seconds = install(Path(tmp), warm)
            where = subprocess.run([python, "-c", "import aobake; print(aobake.__file__)"], cwd=tmp, check=True,
                                   capture_output=True, text=True).stdout.strip()
            assert where.startswith(tmp), f"the bakes would import {where}, not the fresh install"
            rows = {}
            for key, name, extra in BAKES:
                cmd = [str(python), "-m", "aobake", "bake", str(ASSETS / name), str(Path(tmp) / "out.glb"), *extra,
                       "-q"]
                first = timed(cmd, cwd=tmp)  # (from the checkout's folder, python -m would import its aobake)
                later = sorted(timed(cmd, cwd=tmp) for _ in range(args.runs))[args.runs // 2]
                rows[key] = {"first_s": round(first, 2), "warm_s": round(later, 2), "ratio": round(first / later, 2)}
                print(f"{label:>18} | {key:<13} | first {first:6.2f} s | warm {later:6.2f} s | "
                      f"{first / later:5.2f}x", flush=True)
            record["installs"][label] = {"install_s": round(seconds, 1), "bakes": rows}
            print(f"{label:>18} | install {seconds:.1f} s", flush=True)
    if args.json:
        args.json.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
