from aobake.cli import run

run()
