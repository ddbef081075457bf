"""The `vdslc` command line: `main(argv)` (vdsl/cli/main.py) and `python -m vdsl.cli`."""
from vdsl.cli.main import main

__all__ = ["main"]
