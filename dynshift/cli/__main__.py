"""`python -m dynshift.cli`: the `dynshift` command (how recipe steps run)."""

from dynshift.cli import main

main()
