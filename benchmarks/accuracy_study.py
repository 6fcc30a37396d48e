"""Regenerate docs/accuracy.md: the accuracy-versus-time study on six assets (a benchmark, not a test).

    python benchmarks/accuracy_study.py [--assets ../shared/assets] [--rays 1024]

Needs ``pip install -e ".[raytrace,study]"``.  Runs ``aobake.study.study`` (the
engine of ``aobake bench``) on a scan, a CAD part, a game scene (per vertex and
as a 1024^2 texture), an open mesh, a thin sheet and a large mesh; writes the
tables, ``docs/accuracy_curve.png`` and crops of the truck's AO texture where
the grid and the model differ most from their references.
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

from aobake.tools.study import STEP, _Samples, evaluate, plot, study, table# noqa: E402

STUDY = [  # (file, kind, texture)
    ("stanford-bunny.obj", "scan", None),
    ("fandisk.obj", "CAD part", None),
    ("CesiumMilkTruck.glb", "game scene", None),
    ("CesiumMilkTruck.glb", "game scene, texture", 1024),
    ("teapot.obj", "open mesh", None),
    ("alligator.obj", "thin sheet", None),
    ("derived/stanford-bunny_subdiv2_1.1M.ply", "large mesh", None),
]
DOCS = ROOT / "docs"


def crops(path: Path, size: int, rays: int) -> list[tuple[str, str]]:
    """Side-by-side crops (default | exact | ray-traced) around the largest errors of the default bake."""
    from aobake.io.image import encode_png
    from aobake.io.load import load_scene
    from aobake.pipeline import resolve_radius
    from aobake.estimators.raytrace import lift_directions, raytrace_ao
    from aobake.core.settings import DEFAULTS
    from aobake.sampling.texels import ao_images

    base = DEFAULTS.replace(texture=size)
    scene = load_scene(path)
    radius = resolve_radius(base, scene)
    where = _Samples(scene, base)
    s = where.samples
    images = {
        "default": evaluate(scene, s, base, radius),
        "exact": evaluate(scene, s, base.replace(method="exact"), radius),
        "ray-traced": raytrace_ao(scene.vertices, scene.faces, s.points, s.normals, radius, rays, s.active,
                                  seed=1, lift=lift_directions(s)).ao,
    }
    pictures = {k: ao_images(where.texels, v, where.plan, base.texture_padding)[0] for k, v in images.items()}
    covered = pictures["default"].covered
    out = []
    for name, other in (("grid", "exact"), ("model", "ray-traced")):
        diff = np.where(covered, np.abs(pictures["default"].values - pictures[other].values), 0)
        y, x = np.unravel_index(np.argmax(diff), diff.shape)
        half = 32
        y0, x0 = np.clip(y - half, 0, size - 2 * half), np.clip(x - half, 0, size - 2 * half)
        tiles = [np.kron(pictures[k].values[y0:y0 + 2 * half, x0:x0 + 2 * half], np.ones((4, 4)))
                 for k in ("default", "exact", "ray-traced")]
        gap = np.ones((tiles[0].shape[0], 8))
        strip = np.hstack([tiles[0], gap, tiles[1], gap, tiles[2]])
        file = DOCS / f"accuracy_crop_{name}.png"
        file.write_bytes(encode_png(strip))
        out.append((file.name, f"largest {name} error at texel ({x}, {y}): |default - {other}| = "
                               f"{diff[y, x] / STEP:.0f} steps"))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--assets", type=Path, default=ROOT.parent / "shared" / "assets")
    ap.add_argument("--rays", type=int, default=1024)
    args = ap.parse_args()
    DOCS.mkdir(exist_ok=True)
    started = time.perf_counter()
    results = []
    for name, kind, texture in STUDY:
        result = study(args.assets / name, texture=texture, reference_rays=args.rays,
                       progress=lambda m: print(m, file=sys.stderr, flush=True))
        result["kind"] = kind
        results.append(result)
    (DOCS / "accuracy.json").write_text(json.dumps(results, indent=1))
    plot(results, DOCS / "accuracy_curve.png")
    pictures = crops(args.assets / "CesiumMilkTruck.glb", 1024, 256)
    write_doc(results, pictures, args.rays, time.perf_counter() - started)


def write_doc(results, pictures, rays, seconds) -> None:
    parts = [HEADER.format(rays=rays, machine=results[0]["machine"], minutes=seconds / 60)]
    parts.append(summary(results))
    for result in results:
        parts.append(f"\n### {Path(result['asset']).name} ({result['kind']})\n\n{table(result)}\n")
    parts.append("\n## Where the error is largest\n\nCrops of CesiumMilkTruck.glb's 1024^2 AO atlas, 4x "
                 "enlarged: default | exact SDF | ray-traced (256 rays).\n")
    for file, caption in pictures:
        parts.append(f"\n![{caption}]({file})\n\n{caption}.\n")
    (DOCS / "accuracy.md").write_text("".join(parts))


def summary(results) -> str:
    """Mean over the study set of each setting's figures."""
    labels = [r["label"] for r in results[0]["rows"]]
    lines = ["\n## Summary (mean over the study set)\n",
             "| setting | wall s (mean) | grid error mean / p99 (8-bit steps) | MAE vs ray-traced | bias | corr |",
             "| --- | --- | --- | --- | --- | --- |"]
    for label in labels:
        rows = [r for res in results for r in res["rows"] if r["label"] == label]
        wall = np.mean([r["wall"] for r in rows])
        grids = [r["discretisation"] for r in rows if r["discretisation"]]
        grid = (f"{np.mean([g['mean'] for g in grids]) / STEP:.2f} / {np.mean([g['p99'] for g in grids]) / STEP:.1f}"
                if grids else "-")
        mae = np.mean([r["model"]["mae"] for r in rows])
        bias = np.mean([r["model"]["bias"] for r in rows])
        corr = np.nanmean([r["model"]["corr"] for r in rows])
        lines.append(f"| {label} | {wall:.2f} | {grid} | {mae:.3f} | {bias:+.3f} | {corr:.3f} |")
    return "\n".join(lines) + "\n"


HEADER = """# Accuracy and cost

Regenerate with `python benchmarks/accuracy_study.py` (about {minutes:.0f} minutes;
needs `pip install -e ".[raytrace,study]"`). `aobake bench FILE` runs the same
measurement on any asset.

Machine: {machine}.

Every setting is evaluated on the same samples (vertices; covered texels for
the texture row) and compared with two references:

- **(a) discretisation**: calcAO through the exact SDF with the same taps and
  probes. This is what the sparse grid costs; in 8-bit steps (1/255).
- **(b) model**: ray-traced AO with the same radius R (cosine-weighted
  hemisphere, Embree, {rays} stratified rays per sample; its own noise is
  given per asset and is far below the differences). MAE is the mean
  |AO - ray-traced|, bias the mean signed difference, corr the Pearson
  correlation.

Wall time and peak memory are of a whole `aobake bake` process per setting
(load, UV, samples, SDF, AO, write); `sdf` and `ao` are its stage times.

**What (b) means for users.** calcAO is an estimate, not ray-traced AO: it
reads the distance to the nearest surface along one line, not the visibility
of the hemisphere. On these assets it correlates with what a ray tracer
(Blender, Substance, Embree) bakes at the same distance, but differs by the
MAE shown, with the bias telling whether it is darker (negative) or lighter.
The grid's error (a) is far smaller than (b): past the default cell, refining
the grid buys nothing a user can see against a ray-traced bake; only the
model (probes) or ray tracing itself moves (b).
"""


if __name__ == "__main__":
    main()
