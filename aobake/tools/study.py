"""The accuracy study behind ``aobake bench``: what each setting costs, and how far it is from the references.

On one asset, the samples (vertices, or texels with ``texture``) are located
once; every configuration of the sweep then evaluates AO on those very
samples, and is compared with two references:

(a) discretisation: calcAO through the exact SDF with the same formula
    settings (taps, probes): what the grid costs in accuracy;
(b) model: ray-traced AO with the same radius (cosine-weighted hemisphere,
    Embree, ``reference_rays`` stratified rays): how far calcAO, an estimate,
    is from what a ray-tracing baker (Blender, Substance) computes.  The
    reference's own Monte Carlo noise is reported with it.

With ``texture``, errors are per covered texel (sub-samples averaged), and
the references are taken at one sample per texel, so ``supersample`` shows as
the small antialiasing difference it is.

Cost: each configuration is also baked in a fresh ``aobake bake`` process,
for whole-process wall time, peak memory and the per-stage timings of its
report.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from aobake.analysis.shells import classify_parts
from aobake.backends import estimator_for
from aobake.core.settings import DEFAULTS, BakeSettings
from aobake.estimators.stage import evaluate as evaluate_stage
from aobake.estimators.raytrace import lift_directions, raytrace_ao
from aobake.fields.build import build_field, exact_sdf
from aobake.fields.exact import ExactSdf
from aobake.io.load import load_scene
from aobake.pipeline import resolve_radius
from aobake.sampling.vertices import vertex_samples

STEP = 1 / 255  # one 8-bit step


@dataclass(frozen=True)
class Config:
    """One point of the sweep: a label and the settings it changes."""

    label: str
    changes: dict = field(default_factory=dict)


def sweep(texture: bool = False, quick: bool = False) -> list[Config]:
    """The configurations to measure: cell size, taps, probes (and supersampling for textures), exact, rays."""
    if quick:
        configs = [Config("cell R/6", {"cell_ratio": 1 / 6}), Config("default"),
                   Config("exact", {"method": "exact"}), Config("raytrace 16", {"method": "raytrace", "rays": 16})]
        return configs
    configs = [Config(f"cell R/{k}", {"cell_ratio": 1 / k}) for k in (4, 6, 8)]
    configs += [Config("default")]
    configs += [Config(f"cell R/{k}", {"cell_ratio": 1 / k}) for k in (16, 24)]
    configs += [Config(f"taps {k}", {"taps": k}) for k in (3, 8, 12)]
    configs += [Config(f"probes {k}", {"probes": k}) for k in (5, 9)]
    if texture:
        configs += [Config("supersample 2", {"supersample": 2})]
    configs += [Config("exact", {"method": "exact"})]
    configs += [Config("cones 9x4", {"method": "cones"}),
                Config("cones 9x4 + fit (best)", {"method": "cones", "fit_rays": 256}),
                Config("cones 16x6", {"method": "cones", "cones": 16, "cone_steps": 6})]
    configs += [Config(f"raytrace {k}", {"method": "raytrace", "rays": k}) for k in (16, 64, 256)]
    return configs


def discretisation_error(got: np.ndarray, ref: np.ndarray) -> dict:
    """|got - ref|: mean, 99th percentile and max, in AO units."""
    d = np.abs(np.asarray(got, float) - np.asarray(ref, float))
    if d.size == 0:
        return {"mean": 0.0, "p99": 0.0, "max": 0.0}
    return {"mean": float(d.mean()), "p99": float(np.percentile(d, 99)), "max": float(d.max())}


def model_error(got: np.ndarray, ref: np.ndarray) -> dict:
    """Against a reference: mean absolute error, bias (mean of got - ref) and Pearson correlation."""
    got, ref = np.asarray(got, float), np.asarray(ref, float)
    diff = got - ref
    if got.std() > 0 and ref.std() > 0:
        corr = float(np.corrcoef(got, ref)[0, 1])
    else:
        corr = float("nan")
    return {"mae": float(np.abs(diff).mean()) if diff.size else 0.0,
            "bias": float(diff.mean()) if diff.size else 0.0, "corr": corr}


def reference_noise(ao: np.ndarray, rays: int) -> float:
    """Mean Monte Carlo standard error of ray-traced AO values: sqrt(ao (1 - ao) / rays) (an upper bound
    for stratified rays)."""
    ao = np.asarray(ao, float)
    return float(np.sqrt(np.clip(ao * (1 - ao), 0, None) / rays).mean()) if ao.size else 0.0


class _Samples:
    """The samples of one asset at one supersampling, and texel averaging for texture studies."""

    def __init__(self, scene, settings: BakeSettings):
        self.scene = scene
        if settings.texture:
            from aobake.sampling.texels import texel_samples
            from aobake.sampling.uv import plan_uvs

            self.plan = plan_uvs(scene, settings)
            self.texels = texel_samples(scene, self.plan, vertex_samples(scene).normals, settings.supersample)
            self.samples = self.texels.samples
        else:
            self.texels = None
            self.samples = vertex_samples(scene)

    def values(self, ao: np.ndarray):
        """(keys, values): per covered texel (image, texel) for textures, else per active vertex."""
        if self.texels is None:
            on = self.samples.active
            return np.flatnonzero(on), ao[on]
        t = self.texels
        key = t.image * (1 << 40) + t.texel
        keys, inverse = np.unique(key, return_inverse=True)
        total = np.bincount(inverse, weights=t.weight * ao)
        weight = np.bincount(inverse, weights=t.weight)
        return keys, total / weight


def evaluate(scene, samples, settings: BakeSettings, radius: float, exact: ExactSdf | None = None) -> np.ndarray:
    """AO on ``samples`` with ``settings``: the pipeline's sdf and ao stages (``exact`` reused if given)."""
    return evaluate_stage(estimator_for(settings), build_field(scene, samples, radius, settings, exact), samples, radius,
                          settings).ao


def exact_reference(scene, samples, settings: BakeSettings, radius: float, exact: ExactSdf) -> np.ndarray:
    """The same estimator and formula through the exact SDF: what the grid costs (reference (a))."""
    through_exact = settings.replace(method="exact")
    occlusion = build_field(scene, samples, radius, through_exact, exact)
    return evaluate_stage(estimator_for(settings), occlusion, samples, radius, through_exact).ao


def study(path: str | Path, texture: int | None = None, configs: list[Config] | None = None,
          reference_rays: int = 1024, whole_process: bool = True, progress=None) -> dict:
    """Measure every configuration on ``path``; returns {"asset", "machine", "reference", "rows"}."""
    say = progress or (lambda message: None)
    path = Path(path)
    base = DEFAULTS.replace(texture=texture, method="grid")  # the grid's own cost ("auto" may skip it)
    configs = configs if configs is not None else sweep(texture=bool(texture))
    scene = load_scene(path)
    radius = resolve_radius(base, scene)
    t0 = time.perf_counter()
    located = {1: _Samples(scene, base)}
    say(f"{path.name}: {len(located[1].samples.points):,} samples located in {time.perf_counter() - t0:.1f} s")
    t0 = time.perf_counter()
    s1 = located[1].samples
    ref_rt = raytrace_ao(scene.vertices, scene.occluder_faces(False), s1.points, s1.normals, radius,
                         reference_rays, s1.active, seed=1, lift=lift_directions(s1)).ao  # not the configurations' seed
    keys, ref_rt_values = located[1].values(ref_rt)
    say(f"ray-traced reference ({reference_rays} rays): {time.perf_counter() - t0:.1f} s")
    exact = exact_sdf(scene, base, classify_parts(scene, base))
    exact_refs: dict = {}
    rows = []
    for config in configs:
        settings = base.replace(**config.changes)
        ss = settings.supersample
        if ss not in located:
            located[ss] = _Samples(scene, base.replace(supersample=ss))
        where = located[ss]
        t0 = time.perf_counter()
        ao = evaluate(scene, where.samples, settings, radius, exact)
        seconds = time.perf_counter() - t0
        got_keys, got = where.values(ao)
        common, gi, ri = np.intersect1d(got_keys, keys, return_indices=True)
        got = got[gi]
        formula = (settings.method == "cones", settings.taps, settings.probes, settings.cones, settings.cone_steps,
                   settings.fit_rays)
        if formula not in exact_refs:
            exact_refs[formula] = located[1].values(exact_reference(scene, located[1].samples, settings, radius,
                                                                    exact))[1]
        row = {"label": config.label, "changes": config.changes, "ao_seconds": seconds,
               "discretisation": discretisation_error(got, exact_refs[formula][ri])
               if settings.method != "raytrace" else None,
               "model": model_error(got, ref_rt_values[ri])}
        if whole_process:
            row.update(_whole_process(path, settings, config.changes, texture))
        rows.append(row)
        say(f"  {config.label}: {seconds:.2f} s in process")
    return {"asset": str(path), "samples": int(len(keys)), "texture": texture, "radius": radius,
            "machine": machine(), "reference": {"rays": reference_rays,
                                                "noise": reference_noise(ref_rt_values, reference_rays)},
            "rows": rows}


def _whole_process(path: Path, settings: BakeSettings, changes: dict, texture) -> dict:
    """Bake in a fresh process: wall seconds, peak MiB, per-stage seconds."""
    with tempfile.TemporaryDirectory() as tmp:
        config = Path(tmp) / "settings.toml"
        values = dict(changes)
        values.setdefault("method", settings.method)
        if texture:
            values["texture"] = texture
        config.write_text("".join(f"{k} = {_toml(v)}\n" for k, v in values.items()))
        report = Path(tmp) / "report.json"
        cmd = [sys.executable, "-m", "aobake", "bake", str(path), str(Path(tmp) / "out.glb"),
               "--config", str(config), "--report", str(report), "-q"]
        try:
            wall, _, _ = run_process(cmd)
        except RuntimeError as exc:
            raise RuntimeError(f"bake failed: {exc}") from None
        data = json.loads(report.read_text())
    # The child's own VmHWM: wait4's ru_maxrss would include this (large) process's size at fork.
    return {"wall": wall, "peak_mib": data["peak_mib"], "stages": data["timings"]}


def run_process(cmd: list[str], capture: bool = False) -> tuple[float, float, str]:
    """Run ``cmd`` in a fresh process: (wall seconds, peak MiB from wait4's rusage, stdout if ``capture``).

    On Linux a child's ru_maxrss starts at its parent's size when forked: start
    it from a small process, or read its own VmHWM (``console.peak_memory_mib``).
    """
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE if capture else subprocess.DEVNULL, stderr=subprocess.PIPE)
    out = proc.stdout.read().decode() if capture else ""
    err = proc.stderr.read().decode()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {err}")
    return wall, usage.ru_maxrss / 1024, out


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


def machine() -> str:
    """The machine, in words."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    memory = ""
    try:
        pages = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        memory = f", {pages / 2 ** 30:.0f} GiB"
    except (ValueError, OSError):
        pass
    return f"{cpu}, {os.cpu_count()} cores{memory}, {platform.system()}, Python {platform.python_version()}"


def table(result: dict) -> str:
    """The study as a Markdown table."""
    ref = result["reference"]
    lines = [f"{Path(result['asset']).name}: {result['samples']:,} "
             f"{'texels' if result['texture'] else 'vertices'}, R = {result['radius']:.4g}; reference "
             f"{ref['rays']} rays (noise {ref['noise']:.4f}); {result['machine']}", "",
             "| setting | wall s | peak MiB | load / uv / samples / sdf / ao / write s "
             "| grid error mean / p99 / max (8-bit steps) | vs ray-traced: MAE / bias / corr |",
             "| --- | --- | --- | --- | --- | --- |"]
    for row in result["rows"]:
        d = row["discretisation"]
        grid = f"{d['mean'] / STEP:.2f} / {d['p99'] / STEP:.1f} / {d['max'] / STEP:.1f}" if d else "-"
        m = row["model"]
        stages = row.get("stages", {})
        wall = f"{row['wall']:.2f}" if "wall" in row else "-"
        peak = f"{row['peak_mib']:.0f}" if "peak_mib" in row else "-"
        parts = " / ".join(f"{stages[k]:.2f}" if k in stages else "-"
                           for k in ("load", "uv", "samples", "sdf", "ao", "write"))
        lines.append(f"| {row['label']} | {wall} | {peak} | {parts} | {grid} | "
                     f"{m['mae']:.3f} / {m['bias']:+.3f} / {m['corr']:.3f} |")
    return "\n".join(lines)


def plot(results: list[dict], path: Path) -> None:
    """Error against time, one line per asset: grid error (a) and model error (b)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        from aobake.core.errors import SettingsError

        raise SettingsError("--plot needs matplotlib: pip install \"aobake[study]\"") from None
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for result in results:
        name = Path(result["asset"]).name
        rows = [r for r in result["rows"] if "wall" in r]
        grid = [r for r in rows if r["discretisation"] is not None]
        axes[0].plot([r["wall"] for r in grid], [r["discretisation"]["mean"] / STEP for r in grid], "o", label=name)
        for r in grid:
            axes[0].annotate(r["label"], (r["wall"], r["discretisation"]["mean"] / STEP), fontsize=6)
        axes[1].plot([r["wall"] for r in rows], [r["model"]["mae"] for r in rows], "o", label=name)
        for r in rows:
            axes[1].annotate(r["label"], (r["wall"], r["model"]["mae"]), fontsize=6)
    axes[0].set(xlabel="whole-process wall time (s)", ylabel="mean |grid - exact| (8-bit steps)",
                title="(a) discretisation: against the exact SDF", xscale="log")
    axes[1].set(xlabel="whole-process wall time (s)", ylabel="mean |AO - ray-traced AO|",
                title="(b) model: against ray-traced AO", xscale="log")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
