from aobake.cli import main

main()
