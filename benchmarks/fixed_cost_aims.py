"""Issue 40's aims, each against its peer in the same run, whole ``aobake bake`` processes:

    python benchmarks/fixed_cost_aims.py --baseline /path/to/checkout-of-03975b0 [--runs 5] [--blender-runs 1]
        [--json benchmarks/results/fixed_cost_aims.json]
    python benchmarks/fixed_cost_aims.py --floor [--runs 5] [--json ...]   # the floor alone, against the
                                                                           # aims of the --json record

1. **A game prop's 2048^2 map on its own UVs** (the water bottle: its own ORM multiplied in, a label over
   its body) against Blender's Cycles AO bake of the very layout aobake baked, 64 samples, AO distance =
   aobake's radius (``perf.blender``); aim: 50x.  (And against ``--baseline``, alternating, for the change.)
2. **The Cesium Milk Truck at 2048^2** (a generated layout) against ``--baseline``, the code the issue was
   filed at, runs alternating (A, B, A, B ...), so both meet the same load; aim: at most half its time.
3. **Vertex bakes** of a scan (stanford-bunny, 35k vertices), a CAD part (fandisk) and a game scene (the
   Kenney building) against Embree with 64 cosine rays per vertex at the same radius (``perf.embree``: a
   process that loads the mesh as aobake does and traces the rays), alternating; aim: 1.2x faster.

And, beside the aims, what a batch makes of the fixed costs (start-up, imports, numba's start): the prop
``BATCH`` times in one ``aobake bake FOLDER -j 1``, seconds a file; and **the floor** (``--floor``): each
workload baked ``--runs`` + 1 times in one process, the median of all but the first (whose imports, numba's
start and kernel loads the others don't pay; for the maps also their CPU seconds, which over the cores are
what every core busy throughout would give), against the time its aim asks for, and for the vertex bakes
the Embree peer's own floor (its rays in one process, the same way): what aobake would take if a process
cost nothing before its work (measured after the aims, against their figures of the same run).

Medians of ``--runs``.  The kernels must be compiled in both checkouts (a first run of each does it);
the machine should be otherwise idle (the figures are whole processes on all its cores).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT))

from perf import blender, embree, peer  # noqa: E402
from aobake.tools.study import machine  # noqa: E402

ASSETS = ROOT.parent / "shared" / "assets"
PROP = ("water bottle 2048^2, own UVs", "WaterBottle/PF_WaterBottle_MR.gltf", 2048)
TRUCK = ("Cesium Milk Truck 2048^2, generated layout", "CesiumMilkTruck.glb", 2048)
VERTEX = [("scan: stanford-bunny, 35k vertices", "stanford-bunny.obj"),
          ("CAD part: fandisk, 6.5k vertices", "fandisk.obj"),
          ("game scene: Kenney building, 1.3k vertices", "kenney-city/building-small-c.glb")]
BATCH = 6  # copies of the prop in the batch row


def bake_cmd(path: Path, out: Path, size: int | None, report: Path) -> list[str]:
    return [sys.executable, "-m", "aobake", "bake", str(path), str(out), *(["--texture", str(size)] if size else []),
            "--report", str(report), "-q"]


def ours(cmd: list[str], src: Path = ROOT) -> float:
    """Wall seconds of one ``aobake`` process of checkout ``src`` (run in it, on its PYTHONPATH)."""
    start = time.perf_counter()
    subprocess.run(cmd, cwd=src, env=dict(os.environ, PYTHONPATH=str(src)), check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def warm(kind: str, name: str, size: int | None, runs: int) -> tuple[list[float], list[float]]:
    """(walls, CPU seconds on all cores) of ``runs`` bakes (``kind`` "aobake") or Embree peers ("embree") of
    ``name`` in one fresh process, after a first one that pays the process's fixed costs (``--warm``)."""
    cmd = [sys.executable, __file__, "--warm", kind, name, str(size or 0), str(runs)]
    walls, cpu = json.loads(subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True).stdout)
    return walls, cpu


def _warm_worker(kind: str, name: str, size: int, runs: int) -> None:
    from aobake.pipeline import bake

    walls, cpu = [], []
    with tempfile.TemporaryDirectory(prefix="aobake-warm-") as tmp:
        for _ in range(runs + 1):
            start, used = time.perf_counter(), os.times()
            if kind == "aobake":
                suffix = ".gltf" if name.endswith(".gltf") else ".glb"  # (as the aims' own outputs)
                bake(ASSETS / name, Path(tmp) / f"out{suffix}", texture=size or None)
            else:
                peer(ASSETS / name, size, 64)
            walls.append(time.perf_counter() - start)
            now = os.times()
            cpu.append(now.user - used.user + now.system - used.system)
    print(json.dumps([walls[1:], cpu[1:]]))


def alternating(a, b, runs: int) -> tuple[list[float], list[float]]:
    """``runs`` walls of ``a()`` and of ``b()``, taken in turn."""
    first, second = [], []
    for _ in range(runs):
        first.append(a())
        second.append(b())
    return first, second


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", type=Path, help="a checkout of the code to halve (03975b0): needed but with --floor")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--blender-runs", type=int, default=1)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--floor", action="store_true", help="only the floor: each workload warm in one process")
    parser.add_argument("--warm", nargs=4, help=argparse.SUPPRESS)  # kind name size runs: one floor's process
    if "--warm" in sys.argv:
        kind, name, size, runs = parser.parse_known_args()[0].warm
        return _warm_worker(kind, name, int(size), int(runs))
    args = parser.parse_args()
    if args.floor:
        return floor(args)
    if args.baseline is None:
        parser.error("--baseline CHECKOUT is needed (a checkout of 03975b0)")
    median = statistics.median
    record = {"date": time.strftime("%Y-%m-%d"), "machine": machine(), "runs": args.runs,
              "baseline": str(args.baseline), "aims": {}}
    with tempfile.TemporaryDirectory(prefix="aobake-aims-") as tmp:
        tmp = Path(tmp)
        report = tmp / "report.json"

        label, name, size = PROP
        out = tmp / "prop.gltf"
        walls, before = alternating(lambda: ours(bake_cmd(ASSETS / name, out, size, report)),
                                    lambda: ours(bake_cmd(ASSETS / name, tmp / "pb.gltf", size, tmp / "pb.json"),
                                                 args.baseline), args.runs)
        radius = json.loads(report.read_text())["radius"]
        peers = [blender(out, size, radius) for _ in range(args.blender_runs)]
        if peers[0] is None:
            print("Blender is not on PATH: the prop's aim is not measured")
        else:
            peer = median(p["wall"] for p in peers)
            record["aims"]["prop"] = {"label": label, "aobake_s": median(walls), "walls": walls,
                                      "baseline_s": median(before), "baseline_walls": before, "blender_s": peer, "blender": peers[0]["blender"],
                                      "ratio": peer / median(walls), "aim": 50.0}
            print(f"{label}: aobake {median(walls):.2f} s (the baseline {median(before):.2f} s), Blender Cycles 64 "
                  f"spp {peer:.1f} s: {peer / median(walls):.1f}x (aim 50x)", flush=True)

        label, name, size = TRUCK
        new, old = alternating(lambda: ours(bake_cmd(ASSETS / name, tmp / "t.glb", size, report)),
                               lambda: ours(bake_cmd(ASSETS / name, tmp / "b.glb", size, tmp / "b.json"),
                                            args.baseline), args.runs)
        record["aims"]["truck"] = {"label": label, "aobake_s": median(new), "walls": new,
                                   "baseline_s": median(old), "baseline_walls": old,
                                   "share": median(new) / median(old), "aim": 0.5}
        print(f"{label}: {median(new):.2f} s against the baseline's {median(old):.2f} s: "
              f"{median(new) / median(old):.2f} of it (aim 0.5)", flush=True)

        record["aims"]["vertex"] = []
        for label, name in VERTEX:
            path = ASSETS / name
            new, peer = alternating(lambda: ours(bake_cmd(path, tmp / "v.glb", None, report)),
                                    lambda: embree(path, 0, 64)["wall"], args.runs)
            row = {"label": label, "aobake_s": median(new), "walls": new, "embree_s": median(peer),
                   "embree_walls": peer, "ratio": median(peer) / median(new), "aim": 1.2}
            record["aims"]["vertex"].append(row)
            print(f"{label}: aobake {median(new):.2f} s, Embree 64 rays {median(peer):.2f} s: "
                  f"{row['ratio']:.2f}x (aim 1.2x)", flush=True)
        # what a batch makes of the fixed costs: the prop several times over in one `aobake bake FOLDER`
        label, name, size = PROP
        folder = tmp / "batch"
        for k in range(BATCH):
            shutil.copytree((ASSETS / name).parent, folder / f"copy{k}")
        started = time.perf_counter()
        subprocess.run([sys.executable, "-m", "aobake", "bake", str(folder), "-o", str(tmp / "baked"), "--texture",
                        str(size), "-j", "1", "-q"], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
        each = (time.perf_counter() - started) / BATCH
        record["batch"] = {"label": f"{label}, {BATCH} copies in one `aobake bake FOLDER -j 1`", "per_file_s": each}
        if "prop" in record["aims"]:
            record["batch"]["blender_ratio"] = record["aims"]["prop"]["blender_s"] / each
        print(f"{record['batch']['label']}: {each:.2f} s a file", flush=True)
    floor(args, record)


def floor(args, last: dict | None = None) -> None:
    """The floor: each workload warm in one process, against the time its aim asks for (from ``last``, the
    aims just measured, else the ``--json`` record's) and, for the vertex bakes, the peer's own floor;
    written with ``last`` to ``--json``."""
    median = statistics.median
    if last is None:
        last = json.loads(args.json.read_text()) if args.json and args.json.exists() else {}
    aims = last.get("aims", {})
    wanted = {"prop": aims.get("prop", {}).get("blender_s", float("nan")) / 50,
              "truck": aims.get("truck", {}).get("baseline_s", float("nan")) / 2}
    rows = []
    for key, (label, name, size) in (("prop", PROP), ("truck", TRUCK)):
        walls, cpu = warm("aobake", name, size, args.runs)
        seconds, work = median(walls), median(cpu)
        rows.append({"key": key, "label": label, "warm_s": seconds, "warm_cpu_s": work, "aim_s": wanted[key]})
        print(f"{label}: {seconds:.2f} s warm ({work:.2f} s of CPU: {work / (os.cpu_count() or 1):.2f} s if every "
              f"core were busy throughout); the aim asks for {wanted[key]:.2f} s", flush=True)
    for label, name in VERTEX:
        seconds, peer_s = median(warm("aobake", name, None, args.runs)[0]), median(warm("embree", name, 0, args.runs)[0])
        whole = next((r["embree_s"] for r in aims.get("vertex", []) if r["label"] == label), float("nan"))
        rows.append({"key": name, "label": label, "warm_s": seconds, "embree_warm_s": peer_s,
                     "aim_s": whole / 1.2, "embree_s": whole})
        print(f"{label}: {seconds:.2f} s warm, Embree 64 rays {peer_s:.2f} s warm ({peer_s / seconds:.2f}x); against "
              f"the peer's whole process ({whole:.2f} s) the aim asks for {whole / 1.2:.2f} s", flush=True)
    if args.json:
        last["floor"] = {"date": time.strftime("%Y-%m-%d"), "machine": machine(), "runs": args.runs, "rows": rows}
        args.json.write_text(json.dumps(last, indent=2) + "\n")


if __name__ == "__main__":
    main()
