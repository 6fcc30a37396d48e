"""High-to-low judged by the peer: Blender's selected-to-active Cycles AO bake and aobake's ``--method
raytrace`` bake of the same pair on the same layout agree (tests/pairs.py: a scan onto its decimation, a
sculpt's overhangs, a prop's floaters).  Both are Monte Carlo at 512 samples; a 9 x 9 box blur inside the
layout averages their noise out (its residue about 0.002), and texels where either's projection has no
hit (aobake's fallbacks and misses, where Blender writes nothing) are left out.  The aims: a mean
difference of at most 0.005 and at most 1% of texels off by more than 0.1.  ``benchmarks/blender_pairs.py``
prints the same figures for the default and ``--quality best`` beside them."""

from __future__ import annotations

import pytest

from aobake.tools.seams import rim_bands

import pairs
from conftest import blender

SIZE, SAMPLES = 256, 512


@pytest.mark.parametrize("name", sorted(pairs.PAIRS))
def test_blender_and_the_ray_traced_bake_agree_on_a_real_pair(name, tmp_path):
    exe = blender()  # (skips where Blender is missing; fails in CI)
    high, low, diagonal, distance = pairs.PAIRS[name](tmp_path)
    radius = 0.1 * diagonal
    low_uv = pairs.laid_out(low, SIZE)
    theirs = pairs.blender_bake(exe, low_uv, high, SIZE, SAMPLES, radius, distance, distance)
    baked, hit = pairs.our_bake(low_uv, high, SIZE, radius, distance, tmp_path, method="raytrace", rays=SAMPLES)
    bands = rim_bands(baked.plan, 0)
    inside = (bands["border"] | bands["near"] | bands["interior"]) & hit
    figures = pairs.agreement(baked.images[0].values, theirs, inside)
    assert figures["texels"] > 0.15 * SIZE * SIZE
    assert theirs[inside].min() < 0.6  # occlusion to agree on (so the comparison can fail)
    assert figures["mean"] <= 0.005 and figures["off"] <= 0.01, figures
