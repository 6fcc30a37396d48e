"""``python -m aobake``: the command line."""

from aobake.tools.cli import run

run()
