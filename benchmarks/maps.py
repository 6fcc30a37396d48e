"""The maps beside AO (--maps bent-normal,thickness): their accuracy against 1024-ray references, the AO left
as it was, and what they cost (a benchmark, not a test: figures, never asserted).

    python benchmarks/maps.py [--assets ../shared/assets] [--rays 1024] [--size 1024] [--repeat 3]
                              [--skip-cost] [--skip-accuracy]

Accuracy, per vertex (``--vertex-fit point``) of the study assets (truck, spot, bunny, teapot, fandisk, alligator):

- bent normals: the angle (degrees) between each estimator's and a ``--rays``-ray ray-traced bent normal
  at the same vertices (mean, median, 90th percentile, and the mean weighted by the reference's AO: a
  nearly shut sample's direction is noise in both and matters little), for calcAO (whose bent normals
  are the cones'), the cones, and the ray tracer at its default 256 rays;
- thickness: the mean absolute difference of the default thickness (``auto``: the field on one closed
  solid, the rays elsewhere) from the ``--rays``-ray one, and beside it the field's (32 directions a
  vertex, ``--thickness-method field``) and the rays' (64 a vertex, ``--thickness-method rays``);
- AO: the largest difference between each estimator's AO with and without ``--maps`` (0: unchanged).

Cost, in-process (``compute_ao``, the whole bake from the file, best of ``--repeat``; wall and CPU
seconds, the CPU time every thread's), a ``--size`` texture bake of spot and of the truck: cones + bent
normals over the cones alone; calcAO + bent normals and calcAO + thickness (the field's, and the rays') over
calcAO alone; cones + thickness over the cones alone.  Writes benchmarks/results/maps.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aobake import compute_ao  # noqa: E402

STUDY = ["CesiumMilkTruck.glb", "spot/spot_triangulated.obj", "stanford-bunny.obj", "teapot.obj", "fandisk.obj",
         "alligator.obj"]  # (the accuracy study's set, with spot, without the 1.1M bunny)
COST = ["spot/spot_triangulated.obj", "CesiumMilkTruck.glb"]
ESTIMATORS = {"calcao": {"method": "auto"}, "cones": {"method": "cones"}, "raytrace": {"method": "raytrace"}}
MAPS = ("ao", "bent-normal", "thickness")


def angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Degrees between unit rows of ``a`` and ``b``."""
    return np.degrees(np.arccos(np.clip(np.einsum("ni,ni->n", a, b), -1.0, 1.0)))


def accuracy(path: Path, rays: int) -> dict:
    """Bent-normal angle errors, thickness errors and AO changes of each estimator on ``path``'s vertices."""
    reference = compute_ao(path, method="raytrace", rays=rays, maps=MAPS, vertex_fit="point")
    used = reference.scene.used
    out = {"vertices": int(used.sum())}
    for name, how in ESTIMATORS.items():
        both = compute_ao(path, maps=MAPS, vertex_fit="point", **how)
        plain = compute_ao(path, vertex_fit="point", **how)
        error = angles(both.vertex_bent[used], reference.vertex_bent[used])
        open_ = reference.vertex_ao[used]  # how much is open: a nearly shut sample's direction means little
        out[name] = {"bent_mean_deg": float(error.mean()), "bent_median_deg": float(np.median(error)),
                     "bent_p90_deg": float(np.percentile(error, 90)),
                     "bent_open_weighted_deg": float((error * open_).sum() / max(open_.sum(), 1e-12)),
                     "thickness_mean_abs": float(np.abs(both.vertex_thickness
                                                        - reference.vertex_thickness)[used].mean()),
                     "ao_change_max": float(np.abs(both.vertex_ao - plain.vertex_ao).max())}
        if name != "raytrace":  # (its thickness is the rays' already)
            for method in ("rays", "field"):
                made = compute_ao(path, maps=("ao", "thickness"), vertex_fit="point", thickness_method=method, **how)
                out[name][f"thickness_{method}_mean_abs"] = float(np.abs(made.vertex_thickness
                                                                         - reference.vertex_thickness)[used].mean())
    return out


def best_time(path: Path, size: int, repeat: int, **how) -> tuple[float, float]:
    """(wall, CPU) seconds of the best of ``repeat`` in-process texture bakes of ``path`` (nothing written):
    the CPU time (every thread's, ``time.process_time``) is the steadier on a shared machine."""
    best = (float("inf"), float("inf"))
    for _ in range(repeat):
        wall, cpu = time.perf_counter(), time.process_time()
        compute_ao(path, texture=size, **how)
        best = min(best, (time.perf_counter() - wall, time.process_time() - cpu))
    return best


def cost(path: Path, size: int, repeat: int) -> dict:
    """Seconds (wall and CPU) of each bake, and the ratios the issue names, of each."""
    compute_ao(path, texture=64, method="cones", maps=MAPS)  # compile the kernels first
    runs = {"cones": dict(method="cones"), "cones+bent": dict(method="cones", maps=MAPS[:2]),
            "calcao": dict(method="auto"), "calcao+bent": dict(method="auto", maps=MAPS[:2]),
            "calcao+thickness": dict(method="auto", maps=("ao", "thickness")),
            "calcao+thickness-rays": dict(method="auto", maps=("ao", "thickness"), thickness_method="rays"),
            "cones+thickness": dict(method="cones", maps=("ao", "thickness"))}
    found = {name: best_time(path, size, repeat, **how) for name, how in runs.items()}
    out = {}
    for k, clock in enumerate(("wall", "cpu")):
        seconds = {name: times[k] for name, times in found.items()}
        out[clock] = {"seconds": seconds, "cones_bent_over_cones": seconds["cones+bent"] / seconds["cones"],
                      "calcao_bent_over_calcao": seconds["calcao+bent"] / seconds["calcao"],
                      "thickness_over_ao_bake": (seconds["calcao+thickness"] - seconds["calcao"]) / seconds["calcao"],
                      "thickness_over_cones_bake":
                          (seconds["calcao+thickness"] - seconds["calcao"]) / seconds["cones"],
                      "thickness_rays_over_ao_bake":
                          (seconds["calcao+thickness-rays"] - seconds["calcao"]) / seconds["calcao"],
                      "cones_thickness_over_cones_bake":
                          (seconds["cones+thickness"] - seconds["cones"]) / seconds["cones"]}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--assets", type=Path, default=ROOT.parent / "shared" / "assets")
    parser.add_argument("--rays", type=int, default=1024)
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--skip-cost", action="store_true")
    parser.add_argument("--skip-accuracy", action="store_true")
    args = parser.parse_args()
    results = {"rays": args.rays, "accuracy": {}, "cost": {}, "size": args.size,
               "timing": "in-process compute_ao, the whole bake from the file, best of --repeat; "
                         "wall and CPU (process_time) seconds"}
    for name in [] if args.skip_accuracy else STUDY:
        results["accuracy"][name] = found = accuracy(args.assets / name, args.rays)
        print(name, json.dumps({k: v for k, v in found.items()}), flush=True)
    for name in [] if args.skip_cost else COST:
        results["cost"][name] = found = cost(args.assets / name, args.size, args.repeat)
        print(name, json.dumps(found), flush=True)
    out = ROOT / "benchmarks" / "results" / "maps.json"
    last = json.loads(out.read_text()) if out.is_file() else {}
    for part, skipped in (("cost", args.skip_cost), ("accuracy", args.skip_accuracy)):
        if skipped:  # the last run's figures stay
            results[part] = last.get(part, {})
    out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
