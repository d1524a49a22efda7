"""`python -m tools.cli` runs the `workbench` command."""

from tools.cli import main

main()
