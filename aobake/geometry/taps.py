"""The tap geometry the estimators and every field over their taps share: calcAO's tap heights and probe
directions, the cone estimator's cones and steps, and ``tap_pattern``, where a grid must hold values.

For radius R and s = R / 0.13, tap i of K lies at height h_i = (0.01 + 0.12 i / (K - 1)) s along the probe
direction (calcao.md); the last tap is at R.  Defined once, here, below the fields (which build cells where
taps land) and the estimators (which read them).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from aobake.core.jit import njit, prange, use_kernel


def tap_heights(radius: float, taps: int = 5) -> np.ndarray:
    """The K tap distances along the normal, in world units (last one = radius)."""
    s = radius / 0.13
    return (0.01 + 0.12 * np.arange(taps) / (taps - 1)) * s


def tap_points(points: np.ndarray, normals: np.ndarray, radius: float, taps: int) -> np.ndarray:
    """All tap positions, (K, N, 3): p + h_i n."""
    h = tap_heights(radius, taps)
    return points[None, :, :] + h[:, None, None] * normals[None, :, :]


def probe_directions(normals: np.ndarray, probes: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """((P, N, 3) unit probe directions, (P,) weights summing to 1) for ``probes`` probes per point.

    1: the normal alone (the original).  5: the normal and 4 probes tilted 45
    degrees, 9: the normal, 4 at 30 and 4 at 60 degrees (rotated 45 degrees in
    azimuth): a few probes over the hemisphere, in the spirit of Unreal's
    distance-field AO cones.  Each probe weighs cos(tilt), as in cosine-weighted AO.
    """
    rings = {1: [], 5: [(45.0, 0.0)], 9: [(30.0, 0.0), (60.0, 45.0)]}[probes]
    tangent, bitangent = tangent_frame(normals)
    dirs, weights = [normals], [1.0]
    for tilt, turn in rings:  # every probe of a ring shares its tilt, hence its lift cos(tilt)
        t = np.radians(tilt)
        for k in range(4):
            phi = np.radians(turn + 90.0 * k)
            dirs.append(np.cos(t) * normals + np.sin(t) * (np.cos(phi) * tangent + np.sin(phi) * bitangent))
            weights.append(np.cos(t))
    w = np.asarray(weights)
    return np.stack(dirs), w / w.sum()


def tangent_frame(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(tangent, bitangent), (N, 3) each: unit vectors completing each unit normal to a right-handed frame
    (zero for a zero normal)."""
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    tangent = np.cross(normals, helper)
    length = np.linalg.norm(tangent, axis=1, keepdims=True)
    tangent = np.divide(tangent, length, out=np.zeros_like(tangent), where=length > 0)
    return tangent, np.cross(normals, tangent)


GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))


def cone_set(count: int, spread: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cone estimator's cones over the hemisphere: ((C, 3) unit axes in the frame (tangent, bitangent,
    normal), (C,) weights summing to 1, (C,) half-angles in radians).

    The axes are a spherical Fibonacci set of the cosine-weighted hemisphere: cone k sits at sin^2(theta) =
    (k + 1/2) / C, at azimuth k times the golden angle, so each stands for an equal share of cosine-weighted
    AO (weight 1 / C).  Its half-angle gives it the solid angle of that share, pi / (C cos theta), times
    ``spread``, and is clamped to 90 degrees - theta: no cone dips below the tangent plane, so an open plane
    leaves every cone clear (AO 1).
    """
    k = np.arange(count)
    theta = np.arcsin(np.sqrt((k + 0.5) / count))
    phi = k * GOLDEN_ANGLE
    axes = np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    solid = np.pi / (count * np.cos(theta))  # = 2 pi (1 - cos alpha)
    alpha = np.arccos(np.clip(1.0 - spread * solid / (2 * np.pi), -1.0, 1.0))
    alpha = np.minimum(alpha, np.pi / 2 - theta)
    return axes, np.full(count, 1.0 / count), alpha


def cone_steps(radius: float, steps: int) -> np.ndarray:
    """The distances along each cone at which the field is read: geometric from calcAO's first tap height
    (R / 13) to R, so the near field, where creases are, is read densely."""
    first = float(tap_heights(radius, 5)[0])
    if steps == 1:
        return np.array([float(radius)])
    return first * (radius / first) ** (np.arange(steps) / (steps - 1))


def cone_direction(axis: np.ndarray, normals: np.ndarray, frame: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(N, 3) world directions of one cone ``axis`` (in the frame (tangent, bitangent, normal)) about each
    unit normal; ``frame``: ``tangent_frame(normals)``.  The grid and the estimator both call this, so a
    tap's bits, and the cell it lands in, are the same in both."""
    tangent, bitangent = frame
    return axis[0] * tangent + axis[1] * bitangent + axis[2] * normals


def cone_directions(normals: np.ndarray, count: int) -> np.ndarray:
    """(C, N, 3) world directions of the cone axes about each unit normal (``cone_set``'s order)."""
    frame = tangent_frame(normals)
    return np.stack([cone_direction(axis, normals, frame) for axis in cone_set(count)[0]])


@dataclass(frozen=True)
class TapPattern:
    """Where an estimator reads its field: taps p + heights[j] * direction(k), k < ``count``.  Directions
    are made one at a time (``direction(k)``: (N, 3)), so a pattern of many cones over millions of texels
    is never held whole.  Direction 0 is the normal itself."""

    heights: np.ndarray
    count: int
    direction: Callable[[int], np.ndarray]


def tap_pattern(normals: np.ndarray, radius: float, settings) -> TapPattern:
    """The taps of the estimator ``settings.method`` names about unit ``normals``: calcAO's probes (the
    normal first) at its tap heights, or, for the cones, the normal (the line the checks of inward normals
    and thin walls read) and every cone at its steps."""
    if _reads_cones(settings):
        axes = cone_set(settings.cones)[0]
        frame = tangent_frame(normals)
        return TapPattern(pattern_heights(radius, settings), len(axes) + 1,
                          lambda k: normals if k == 0 else cone_direction(axes[k - 1], normals, frame))
    dirs = probe_directions(normals, settings.probes)[0] if settings.probes > 1 else normals[None]
    return TapPattern(pattern_heights(radius, settings), len(dirs), lambda k: dirs[k])


def pattern_heights(radius: float, settings) -> np.ndarray:
    """The distances ``tap_pattern`` reads along every direction: calcAO's tap heights, or the cones' steps."""
    return cone_steps(radius, settings.cone_steps) if _reads_cones(settings) else tap_heights(radius, settings.taps)


def _reads_cones(settings) -> bool:
    from aobake.core import registry

    return registry.METHODS[settings.method].estimator == "cones"


def thickness_steps(distance: float, steps: int) -> np.ndarray:
    """The distances into the inside at which field thickness reads its field: ``steps`` evenly spaced,
    D / steps .. D (the exit between two reads is found by interpolation, so no spacing is favoured)."""
    return float(distance) * np.arange(1, steps + 1) / steps


def thickness_set(count: int) -> tuple[np.ndarray, np.ndarray]:
    """Field thickness's directions: ((count, 3) unit axes in the frame (tangent, bitangent, normal), all
    below the tangent plane, and (count,) weights summing to 1): the cones' Fibonacci set of the cosine
    lobe (``cone_set``) mirrored through the tangent plane, so each direction stands for an equal share of
    the cosine lobe about -n."""
    axes, weights, _ = cone_set(count)
    return axes * np.array([1.0, 1.0, -1.0]), weights


def thickness_pattern(normals: np.ndarray, distance: float, count: int, steps: int) -> TapPattern:
    """The taps of field thickness about unit outward ``normals``: ``thickness_set(count)``'s directions at
    ``thickness_steps``, made by ``frame_direction`` (whose bits the thickness kernel's reads share)."""
    axes = thickness_set(count)[0]
    normals = np.ascontiguousarray(normals, np.float64)
    return TapPattern(thickness_steps(distance, steps), count, lambda k: frame_direction(normals, axes[k]))


def frame_direction(normals: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(N, 3) world directions of ``axis`` (in the frame (tangent, bitangent, normal), ``frame_axis``'s frame)
    about each unit normal: compiled from ``SMALL`` rows on (``use_kernel``), else ``frame_axis`` run by numpy
    on the columns: the same operations in the same order, the same bits."""
    out = np.empty((len(normals), 3))
    a0, a1, a2 = (float(v) for v in axis)
    if use_kernel(len(normals)):
        _frame_directions(normals, a0, a1, a2, out)
        return out
    out[:, 0], out[:, 1], out[:, 2] = frame_axis.py_func(normals[:, 0], normals[:, 1], normals[:, 2], a0, a1, a2)
    return out


@njit(cache=True, parallel=True)
def _frame_directions(normals, a0, a1, a2, out):
    for i in prange(normals.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = frame_axis(normals[i, 0], normals[i, 1], normals[i, 2], a0, a1, a2)


@njit(cache=True, inline="always")
def frame_axis(nx, ny, nz, a0, a1, a2):
    """The world direction of axis (a0, a1, a2) in the frame (t, b, n) of the unit normal (nx, ny, nz): t = n x
    (the x axis, or y where n is near x), normalised, b = n x t (``raytrace._cosine_kernel``'s frame)."""
    hx = 1.0 * (abs(nx) < 0.9)  # (written for numbers and arrays alike: numpy's path runs it on columns)
    hy = 1.0 - hx
    tx, ty, tz = -nz * hy, nz * hx, nx * hy - ny * hx
    length = np.sqrt(tx * tx + ty * ty + tz * tz)
    tx, ty, tz = tx / length, ty / length, tz / length
    bx, by, bz = ny * tz - nz * ty, nz * tx - nx * tz, nx * ty - ny * tx
    return a0 * tx + a1 * bx + a2 * nx, a0 * ty + a1 * by + a2 * ny, a0 * tz + a1 * bz + a2 * nz


def thickness_directions(normals: np.ndarray, count: int) -> np.ndarray:
    """(count, N, 3) world directions of ``thickness_set`` about each unit outward normal (the pattern's)."""
    normals = np.ascontiguousarray(normals, np.float64)
    return np.stack([frame_direction(normals, axis) for axis in thickness_set(count)[0]])
