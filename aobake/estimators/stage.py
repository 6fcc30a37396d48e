"""The AO stage: an estimator over a bake's samples, with the rules every estimator shares.

- **What a field can't see, rays do.**  A field is read at taps off the surface (calcAO's first at R/13,
  the cones' first step too), so what lies nearer than that is past it: a sample inside another solid (a
  part sunk into another; a texel on a chart's rim whose surface point lies inside the neighbouring part)
  or under a layer a hair above it (a decal, a trim panel).  ``analysis.hidden`` finds them with one ray
  each, and they get the ray tracer's answer whatever the estimator, so no rim of a part that touches or
  sinks into another reads black, and a map's seams agree with a ray-traced bake there (docs/accuracy.md,
  "Chart rims").  ``settings.hidden_rays`` stratified rays (by default 16 per texel, 64 per vertex; 64 with
  ``--quality best``), drawn from a hash of the sample's key (``raytrace.point_keys``: its first twin at the
  same point): deterministic, the same wherever the asset stands, and the same at the same point, so the
  copies of a vertex split at a seam agree.  The ray tracer itself needs no such help (``sees_hidden``).
- **Two-sided sheets** (``occlusion.back``): their samples get the mean of their front and back AO (the bent
  normal and thickness are the front's).
- **The maps beside AO** (``--maps``): bent normals come from the estimator where it is directional (the
  cones, the ray tracer); calcAO reads one line per probe and knows no direction, so with it the cones run
  for the bent normals alone, on a field of their own over the same exact SDF (the grid of their taps, as
  ``--method cones`` builds it), and calcAO's AO, from its own field, is bit for bit what it was.  The
  hidden samples' bent normals are ray traced with their AO.  Thickness is read from the field into the
  inside with calcAO and the cones on one closed solid, traced elsewhere (``estimators.thickness``: the
  choice); the hidden samples' thickness is ray traced, as their AO is.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from aobake.analysis.hidden import hidden_samples
from aobake.estimators.base import AoResult, Estimator, wants
from aobake.estimators.cones import cone_ao
from aobake.estimators.thickness import bake_thickness
from aobake.estimators.raytrace import lift_directions, point_keys, raytrace_ao
from aobake.geometry.taps import tap_heights

TEXEL_HIDDEN_RAYS = 16   # --hidden-rays auto on a texture bake (the truck's 2048^2 map: 147k hidden texels)
VERTEX_HIDDEN_RAYS = 64  # and on vertices: few, and each one shown (the truck's cones 0.042 -> 0.039 from 16)
SCREEN = 0.95     # samples reading more than this share of the first read's height there are not hidden


def evaluate(estimator: Estimator, occlusion, samples, radius: float, settings) -> AoResult:
    """The AO stage: ``estimator`` at ``samples`` along the probe normals ``occlusion`` chose, the samples
    its field can't see ray traced.  Samples of two-sided sheets (``occlusion.back``) get the mean of their
    front and back AO."""
    normals = samples.normals if occlusion.normals is None else occlusion.normals
    front, hidden = _seen(estimator, occlusion, dataclasses.replace(samples, normals=normals), radius, settings)
    if wants(settings, "thickness"):
        front = dataclasses.replace(front, thickness=bake_thickness(occlusion, samples, normals, radius, settings,
                                                                    hidden))
    back = occlusion.back
    if not len(back):
        return front
    behind = _seen(estimator, occlusion, dataclasses.replace(samples, points=samples.points[back],
                                                             normals=-normals[back], active=np.ones(len(back), bool),
                                                             part=None), radius, ao_alone(settings))[0]
    ao = front.ao.copy()
    ao[back] = 0.5 * (ao[back] + behind.ao)
    return dataclasses.replace(front, ao=ao, evaluations=front.evaluations + behind.evaluations,
                               stopped=front.stopped + behind.stopped, hidden=front.hidden + behind.hidden,
                               fits=front.fits + behind.fits)


def _seen(estimator: Estimator, occlusion, samples, radius: float, settings) -> tuple[AoResult, np.ndarray]:
    """``estimator``'s AO where its field sees the sample, the ray tracer's where it can't; and the rows it
    can't see (the hidden samples)."""
    rays = settings.hidden_rays if settings.hidden_rays is not None else \
        TEXEL_HIDDEN_RAYS if settings.texture else VERTEX_HIDDEN_RAYS
    none = np.zeros(0, np.int64)
    if not rays or getattr(estimator, "sees_hidden", False) or occlusion.vertices is None:
        return _with_bent(estimator(occlusion, samples, radius, settings), occlusion, samples, radius, settings), none
    first = float(tap_heights(radius, settings.taps)[0])  # R / 13: calcAO's first tap, the cones' first step
    tracer = occlusion.tracer or EmbreeRays(occlusion)
    rows = tracer.hidden(samples.points, samples.normals, tracer.screen(occlusion.field, samples, first), radius,
                         first)
    if not len(rows):
        return _with_bent(estimator(occlusion, samples, radius, settings), occlusion, samples, radius, settings), none
    active = samples.active.copy()
    active[rows] = False  # the estimator skips them (and a fit to rays leaves them out)
    seen = dataclasses.replace(samples, active=active)
    result = _with_bent(estimator(occlusion, seen, radius, settings), occlusion, seen, radius, settings)
    bent = wants(settings, "bent-normal")
    hidden = tracer.traced(samples.points[rows], samples.normals[rows], radius, rays, lift_directions(samples, rows),
                           point_keys(samples.points[rows], occlusion.vertices), bent)
    traced = hidden.ao
    if bent:
        bents = result.bent.copy()
        bents[rows] = hidden.bent
        result = dataclasses.replace(result, bent=bents)
    if settings.sky:
        traced = traced * sky_factor(samples.normals[rows], settings.up_vector)
    ao = result.ao.copy()
    ao[rows] = traced
    return dataclasses.replace(result, ao=ao, evaluations=result.evaluations + len(rows) * rays,
                               hidden=result.hidden + len(rows)), rows


class EmbreeRays:
    """What finds and traces the hidden samples on the CPU (Embree, ``occlusion.rays``): ``_candidates``'
    screen, ``analysis.hidden``'s rays and the ray tracer's AO at them; the default where the backend's
    ``Occlusion`` brings no ``tracer`` of its own (the CUDA backend's runs the same on the GPU)."""

    def __init__(self, occlusion):
        self.occlusion = occlusion

    def screen(self, field, samples, first: float) -> np.ndarray:
        """(N,) bool: the active samples that may be hidden (``_candidates``)."""
        return _candidates(field, samples, first)

    def hidden(self, points, normals, candidates, radius: float, first: float) -> np.ndarray:
        """(H,) int64: the candidates hidden from the field (``analysis.hidden.hidden_samples``)."""
        o = self.occlusion
        return hidden_samples(o.rays, o.vertices, o.occluders, points, normals, candidates, radius, first)

    def traced(self, points, normals, radius: float, rays: int, lift, keys, bent: bool) -> AoResult:
        """Ray-traced AO (and bent normals) at ``points``, each sample's rays drawn from a hash of its key
        (``raytrace.point_keys``)."""
        o = self.occlusion
        return raytrace_ao(o.vertices, o.occluders, points, normals, radius, rays, built=o.rays, lift=lift,
                           keys=keys, bent=bent)


def ao_alone(settings):
    """``settings`` baking AO alone (no map beside it): the back sides of two-sided sheets keep the front's."""
    return settings.replace(maps=("ao",), normal_format="opengl", thickness_distance=None,
                            thickness_method="auto") if len(settings.maps) > 1 else settings


def _with_bent(result: AoResult, occlusion, samples, radius: float, settings) -> AoResult:
    """``result`` with bent normals where the bake asks for them and its estimator made none: calcAO's are
    the cones' at the same active samples (their AO unused), through a field of the cones' taps; a ray
    tracer's that made none (the GPU's) are Embree's, at its rays."""
    if result.bent is not None or not wants(settings, "bent-normal"):
        return result
    if occlusion.field is None:
        traced = raytrace_ao(occlusion.vertices, occlusion.occluders, samples.points, samples.normals, radius,
                             settings.rays, samples.active, built=occlusion.rays, lift=lift_directions(samples),
                             keys=point_keys(samples.points, occlusion.vertices), bent=True)
        return dataclasses.replace(result, bent=traced.bent)
    cones = cone_ao(_cone_field(occlusion, samples, radius, settings), samples.points, samples.normals, radius,
                    cones=settings.cones, steps=settings.cone_steps, active=samples.active, bent=True)
    return dataclasses.replace(result, bent=cones.bent, evaluations=result.evaluations + cones.evaluations)


def _cone_field(occlusion, samples, radius: float, settings):
    """The field the cones read for calcAO's bent normals: the grid (or the exact SDF at the taps, where
    fewer: "auto") over the cones' taps of the active samples, from the bake's exact SDF."""
    from aobake.fields.grid import auto_field

    cones = settings.replace(method="cones", fit_rays=0)
    on = samples.active
    return auto_field(occlusion.exact, samples.points[on], samples.normals[on], radius, cones)


def _candidates(field, samples, first: float) -> np.ndarray:
    """The active samples that may be hidden: those where the field reads less than ``SCREEN`` x ``first`` at
    the first read.  A hidden sample reads less than ``first`` there (with an exact field): inside a solid
    whose wall the normal meets at t, the first read is inside it (t > first: negative) or within first - t of
    that wall; under a face at t < first, within first - t of it.  So only these need the ray (on the truck's
    2048^2 map 29% of the samples: 0.29 s of rays -> 0.09 s, and not one hidden sample missed); the margin
    takes the grid's interpolation error.  Grids only: other fields would compute the reads exactly."""
    active = samples.active
    if field is None or getattr(field, "exact_at_taps", True) or not active.any():
        return active  # (a field exact at the taps reads each point at a closest-point query's cost: rays are cheaper)
    taps = np.multiply(samples.normals, first)
    taps += samples.points
    read = getattr(field, "read", field)  # (a grid's read: NaN where it holds no cell, taken as a candidate)
    return active & ~(read(taps) >= SCREEN * first)


def sky_factor(normals: np.ndarray, up) -> np.ndarray:
    """calcAO's optional sky term, 0.5 + 0.5 n.up (``--sky``)."""
    return 0.5 + 0.5 * (normals @ np.asarray(up, np.float64))


def combined(results: list[tuple[AoResult, np.ndarray]]) -> AoResult:
    """One result of several (result, samples it was active for) over the same samples (bake groups)."""
    if len(results) == 1:
        return results[0][0]
    first = results[0][0]
    merged = {"ao": first.ao.copy(), "bent": None if first.bent is None else first.bent.copy(),
              "thickness": None if first.thickness is None else first.thickness.copy()}
    for result, active in results:
        for name, values in merged.items():
            if values is not None:
                values[active] = getattr(result, name)[active]
    return AoResult(evaluations=sum(r.evaluations for r, _ in results),
                    stopped=sum(r.stopped for r, _ in results), hidden=sum(r.hidden for r, _ in results),
                    fits=sum((r.fits for r, _ in results), ()), **merged)
