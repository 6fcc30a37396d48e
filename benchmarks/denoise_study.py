"""The cones' rival (issue 18): a few stratified rays denoised by a geometry-aware filter, against the cones.

    python benchmarks/denoise_study.py [--rays 1024] [--quick]

On the study set's vertex bakes and the truck's 1024^2 texture, against a ray-traced reference of ``--rays``
stratified rays (seed 1), each candidate's error (MAE, bias, correlation), its noise and its cost:

- ``raytrace K``: K stratified rays per sample (Embree), as ``--method raytrace --rays K`` bakes;
- ``raytrace K + filter``: those values averaged over the sample's neighbours in 3D (the 24 nearest samples
  within R/4; weight exp(-d^2 / 2 (R/8)^2) * max(0, n_i . n_j)^8), so across UV seams and over charts alike:
  the geometry-aware filter of the issue;
- ``raytrace K + filter on cones``: the cones' value plus the filtered residual (rays - cones), the cones
  guiding the filter (their detail kept, the rays' level taken locally);
- ``cones 9x4`` and ``cones 9x4 + fit`` (``--quality best``).

Noise is measured, not assumed: each candidate runs with two ray seeds; "noise" is the standard deviation of a
sample's estimate, sqrt(mean (a - b)^2 / 2), and "blotch" the correlation of (a - b) at a sample with its mean
over its neighbours (0: grain, near 1: blotches the filter made of the grain).  Seconds are in process (the
field, the estimator and the filter; the same interpreter start and load for all, about 0.6 s more each
whole process).  Writes ``benchmarks/results/denoise_study.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aobake.core.settings import DEFAULTS  # noqa: E402
from aobake.estimators.raytrace import lift_directions, raytrace_ao  # noqa: E402
from aobake.io.load import load_scene  # noqa: E402
from aobake.pipeline import resolve_radius  # noqa: E402
from aobake.tools.study import _Samples, evaluate, machine  # noqa: E402

ASSETS = ROOT.parent / "shared" / "assets"
SET = [("stanford-bunny.obj", None), ("fandisk.obj", None), ("CesiumMilkTruck.glb", None), ("teapot.obj", None),
       ("CesiumMilkTruck.glb", 1024)]
RECORD = ROOT / "benchmarks" / "results" / "denoise_study.json"
NEIGHBOURS = 24


class Neighbourhood:
    """The filter's weights: each sample's ``NEIGHBOURS`` nearest within R/4, Gaussian in distance (R/8)
    times the normals' agreement to the 8th power (a sample on the far side of a thin wall, or across a
    crease, barely counts)."""

    def __init__(self, points, normals, active, radius):
        self.rows = np.flatnonzero(active)
        p, n = points[self.rows], normals[self.rows]
        distance, index = cKDTree(p).query(p, NEIGHBOURS, distance_upper_bound=radius / 4)
        found = np.isfinite(distance)
        index = np.where(found, index, 0)
        agree = np.clip(np.einsum("ij,ikj->ik", n, n[index]), 0, None) ** 8
        self.weight = np.where(found, np.exp(-distance ** 2 / (2 * (radius / 8) ** 2)) * agree, 0.0)
        self.index = index

    def __call__(self, values):
        v = values[self.rows]
        out = values.copy()
        out[self.rows] = (self.weight * v[self.index]).sum(axis=1) / self.weight.sum(axis=1)
        return out


def errors(got, ref, on):
    e = got[on] - ref[on]
    return {"mae": float(np.abs(e).mean()), "bias": float(e.mean()),
            "corr": float(np.corrcoef(got[on], ref[on])[0, 1]) if got[on].std() > 0 else float("nan")}


def noise(a, b, on, near: Neighbourhood):
    d = (a - b)[on]
    spread = float(np.sqrt(np.mean(d ** 2) / 2))
    local = near(np.where(on, a - b, 0.0))[on]
    blotch = float(np.corrcoef(d, local)[0, 1]) if d.std() > 0 and local.std() > 0 else 0.0
    return {"noise": spread, "blotch": blotch}


def run(name, texture, reference_rays):
    scene = load_scene(ASSETS / name)
    settings = DEFAULTS.replace(texture=texture)
    radius = resolve_radius(settings, scene)
    located = _Samples(scene, settings)
    s = located.samples
    on = s.active
    occluders = scene.occluder_faces(False)

    def rays(k, seed):
        return raytrace_ao(scene.vertices, occluders, s.points, s.normals, radius, k, on, seed=seed,
                           lift=lift_directions(s)).ao

    ref = rays(reference_rays, 1)
    t = time.perf_counter()
    near = Neighbourhood(s.points, s.normals, on, radius)
    neighbourhood_s = time.perf_counter() - t
    rows = []

    def add(label, make, extra=0.0, seeds=(7, 8)):  # (extra: seconds of what it reuses: the filter, the cones)
        t0 = time.perf_counter()
        a = make(seeds[0])
        seconds = time.perf_counter() - t0 + extra
        b = make(seeds[1])
        row = {"label": label, "seconds": seconds, **errors(a, ref, on), **noise(a, b, on, near)}
        rows.append(row)
        print(f"| {name}{f' {texture}^2' if texture else ''} | {label} | {seconds:.2f} | {row['mae']:.3f} | "
              f"{row['bias']:+.3f} | {row['corr']:.3f} | {row['noise']:.4f} | {row['blotch']:.2f} |", flush=True)

    t0 = time.perf_counter()
    cones = evaluate(scene, s, settings.replace(method="cones"), radius)
    cones_s = time.perf_counter() - t0
    add("cones 9x4", lambda seed: evaluate(scene, s, settings.replace(method="cones"), radius))
    add("cones 9x4 + fit (best)", lambda seed: evaluate(scene, s, settings.replace(method="cones", fit_rays=256),
                                                        radius))
    for k in (4, 16, 64):
        add(f"raytrace {k}", lambda seed, k=k: rays(k, seed))
    for k in (4, 16):
        add(f"raytrace {k} + filter", lambda seed, k=k: near(rays(k, seed)), neighbourhood_s)
        add(f"raytrace {k} + filter on cones", lambda seed, k=k: np.clip(cones + near(rays(k, seed) - cones), 0, 1),
            neighbourhood_s + cones_s)
    return {"asset": name, "texture": texture, "samples": int(on.sum()), "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", type=int, default=1024)
    ap.add_argument("--quick", action="store_true", help="the truck per vertex only")
    args = ap.parse_args()
    print("| workload | candidate | s in process | MAE | bias | corr | noise | blotch |\n"
          "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    from aobake.pipeline import compute_ao

    compute_ao(ROOT / "samples" / "blocks.glb", method="cones")  # (numba's kernels loaded before any is timed)
    results = [run(name, texture, args.rays) for name, texture in (SET[2:3] if args.quick else SET)]
    labels = [r["label"] for r in results[0]["rows"]]
    print("\nmeans over the workloads:")
    for label in labels:
        rows = [next(r for r in res["rows"] if r["label"] == label) for res in results]
        print(f"- {label}: MAE {np.mean([r['mae'] for r in rows]):.3f} (worst {max(r['mae'] for r in rows):.3f}), "
              f"noise {np.mean([r['noise'] for r in rows]):.4f}, blotch {np.mean([r['blotch'] for r in rows]):.2f}, "
              f"{np.mean([r['seconds'] for r in rows]):.2f} s")
    RECORD.write_text(json.dumps({"machine": machine(), "reference_rays": args.rays, "results": results}, indent=1)
                      + "\n")


if __name__ == "__main__":
    main()
