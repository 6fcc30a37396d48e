from aobake.tools.cli import run

run()
