"""The tap geometry calcAO and every field over its taps share: tap heights and probe directions.

For radius R and s = R / 0.13, tap i of K lies at height h_i = (0.01 + 0.12 i / (K - 1)) s along the probe
direction (calcao.md); the last tap is at R.  Defined once, here, below the fields (which build cells where
taps land) and the estimators (which read them).
"""

from __future__ import annotations

import numpy as np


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
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    tangent = np.cross(normals, helper)
    length = np.linalg.norm(tangent, axis=1, keepdims=True)
    tangent = np.divide(tangent, length, out=np.zeros_like(tangent), where=length > 0)
    bitangent = np.cross(normals, tangent)
    dirs, weights = [normals], [1.0]
    for tilt, turn in rings:  # every probe of a ring shares its tilt, hence its lift cos(tilt)
        t = np.radians(tilt)
        for k in range(4):
            phi = np.radians(turn + 90.0 * k)
            dirs.append(np.cos(t) * normals + np.sin(t) * (np.cos(phi) * tangent + np.sin(phi) * bitangent))
            weights.append(np.cos(t))
    w = np.asarray(weights)
    return np.stack(dirs), w / w.sum()
