"""``python -m dualdob``: the command line."""

from dualdob.cli.main import main

main()
