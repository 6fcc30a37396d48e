"""The build backend: setuptools', plus the kernels compiled ahead at an editable install.

``pip install -e .`` builds in an environment of its own; this backend asks pip to put the project's
dependencies there too (``get_requires_for_build_editable``, read from pyproject.toml, so nothing is listed
twice), and after setuptools has made the editable wheel it runs ``aobake.tools.warm`` from the checkout:
small bakes that make numba compile every common kernel into its on-disk cache beside the sources, which
the installed package then reads (the same files, the same machine).  A new environment's first bake then
costs what a later one does, instead of ten times as much.

Nothing here can fail an install: where the warm-up can't run (no compiler-free numba for this Python,
``--no-build-isolation`` without the dependencies) it says so on one line and the kernels compile on their
first call, as before.  ``AOBAKE_NO_WARM=1`` skips it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path

from setuptools import build_meta as _setuptools
from setuptools.build_meta import *  # noqa: F401,F403 (every hook setuptools offers, as it offers them)

ROOT = Path(__file__).resolve().parents[2]


def _dependencies() -> list[str]:
    with open(ROOT / "pyproject.toml", "rb") as fh:
        return list(tomllib.load(fh)["project"]["dependencies"])


def warm_requires() -> list[str]:
    """What the warm-up needs in the build environment: the project's dependencies (none if skipped)."""
    return [] if os.environ.get("AOBAKE_NO_WARM") else _dependencies()


def get_requires_for_build_editable(config_settings=None):
    return _setuptools.get_requires_for_build_editable(config_settings) + warm_requires()


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    name = _setuptools.build_editable(wheel_directory, config_settings, metadata_directory)
    if not os.environ.get("AOBAKE_NO_WARM"):
        _warm()
    return name


def _warm() -> None:
    started = time.perf_counter()
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    run = subprocess.run([sys.executable, "-m", "aobake.tools.warm"], cwd=ROOT, env=env, capture_output=True,
                         text=True)
    took = time.perf_counter() - started
    if run.returncode:
        last = (run.stderr.strip().splitlines() or ["no output"])[-1]
        print(f"aobake: kernels not compiled ahead ({last}); they compile on first use", file=sys.stderr)
    else:
        print(f"aobake: kernels compiled ahead in {took:.0f} s (numba's cache, beside the sources)",
              file=sys.stderr)
