"""A field estimator's AO fitted, per scene, to the ray tracer's on a few samples (``--fit-rays``).

The cone estimator follows ray-traced AO closely in shape (correlation 0.96) but not in level: where a
scene's occluders are thin or let light leak between them (the milk truck's chassis) it reads light by a
few hundredths, where they are smooth and solid (the scans) a little dark.  A map from the estimate to the
ray tracer's answer corrects that, and it is one curve per scene, so a few samples give it:

1. ``FIT_SAMPLES`` active samples, evenly spaced over the bake's order (deterministic), are ray traced with
   ``rays`` stratified rays (a fixed seed);
2. the map is the monotone (isotonic) regression of those values on the estimate, anchored at (0, 0) and
   (1, 1) so an estimate of 1 stays exactly 1 and one of 0 stays 0, and read piecewise linearly between
   the centres of its blocks (no flat steps: a gradient stays a gradient);
3. guard: the map is first fitted on every other sample and checked on the rest; unless it lowers the
   held-out mean error, the estimate is kept as it is (``applied`` false, said in the report).

Monotone and bounded, it keeps the estimate's order (what is darker stays darker) and its range [0, 1].
The cost is ``FIT_SAMPLES`` x ``rays`` rays (2048 x 256 = 0.5M rays: 0.2-0.9 s on 2 cores, docs/accuracy.md)
and scipy.optimize's import.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FIT_SAMPLES = 2048  # samples ray traced to fit the map
FIT_SEED = 11       # their rays' seed (not the reference's of the accuracy study, nor the hidden samples')


@dataclass(frozen=True)
class Fit:
    """The map from an estimate to ray-traced AO (``knots``: x ascending, y non-decreasing), and how it was
    checked."""

    x: np.ndarray
    y: np.ndarray
    samples: int
    rays: int
    held_out_before: float  # the estimate's mean |error| on the held-out half
    held_out_after: float   # the map's, fitted on the other half
    applied: bool

    def __call__(self, estimate: np.ndarray) -> np.ndarray:
        if not self.applied:
            return estimate
        return np.interp(estimate, self.x, self.y)

    def describe(self) -> dict:
        return {"samples": self.samples, "rays": self.rays, "applied": self.applied,
                "held_out_mae_before": round(self.held_out_before, 5),
                "held_out_mae_after": round(self.held_out_after, 5)}


def monotone_map(estimate: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Knots (x, y) of the isotonic regression of ``truth`` on ``estimate``, anchored at (0, 0) and (1, 1)
    (truths lie in [0, 1], so the first block's value is 0 and the last's 1: 0 -> 0 and 1 -> 1 exactly), one
    knot at the mean estimate of each block of equal fitted value between them."""
    from scipy.optimize import isotonic_regression  # (0.4-0.7 s to import: only where a fit is made)

    order = np.argsort(estimate, kind="stable")
    x = np.concatenate([[0.0], np.clip(estimate[order], 0.0, 1.0), [1.0]])
    y = np.concatenate([[0.0], np.clip(truth[order], 0.0, 1.0), [1.0]])
    fitted = isotonic_regression(y, increasing=True)
    starts = np.asarray(fitted.blocks[:-1])
    knots_x = np.add.reduceat(x, starts) / np.diff(fitted.blocks)
    knots_x[0], knots_x[-1] = 0.0, 1.0  # (the anchors' blocks: samples of truth 0, or 1, may join them)
    return knots_x, fitted.x[starts]


def fit_to_rays(estimate: np.ndarray, rows: np.ndarray, trace, rays: int) -> Fit:
    """The map for ``estimate`` (all samples) from ray tracing ``FIT_SAMPLES`` of ``rows`` (the samples the
    estimate is the field's own: active, not already ray traced); ``trace(picked rows) -> AO``."""
    if len(rows) < 16:  # (too few to check a fit on: kept as it is)
        return Fit(np.array([0.0, 1.0]), np.array([0.0, 1.0]), len(rows), rays, 0.0, 0.0, False)
    pick = rows[np.linspace(0, len(rows) - 1, min(len(rows), FIT_SAMPLES)).astype(np.int64)]
    pick = np.unique(pick)
    truth = np.asarray(trace(pick), np.float64)
    guess = estimate[pick]
    a, b = slice(0, None, 2), slice(1, None, 2)
    x, y = monotone_map(guess[a], truth[a])
    before = float(np.abs(guess[b] - truth[b]).mean())
    after = float(np.abs(np.interp(guess[b], x, y) - truth[b]).mean())
    x, y = monotone_map(guess, truth)
    return Fit(x, y, len(pick), rays, before, after, after < before)
