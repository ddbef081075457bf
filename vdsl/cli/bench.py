"""`vdslc bench fields|compile|accuracy`: runs the benchmark scripts of the checkout's benchmarks/.

Benchmarks are not part of the installed package (they need the checkout's data and write its
docs), so this looks for benchmarks/ beside the vdsl package.
"""
from __future__ import annotations

import importlib
import sys
from pathlib import Path

from vdsl.core.errors import VolError

SCRIPTS = {"fields": "fields_bench", "compile": "compile_bench", "accuracy": "accuracy"}


def run_bench(what: str, quick: bool = False, out: str = "out/bench") -> int:
    root = Path(__file__).resolve().parents[2]   # the checkout (vdsl/cli/bench.py)
    if not (root / "benchmarks" / f"{SCRIPTS[what]}.py").exists():
        raise VolError(f"benchmarks/{SCRIPTS[what]}.py not found: `vdslc bench` runs from a vdsl checkout",
                       None, "<command line>")
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    mod = importlib.import_module(f"benchmarks.{SCRIPTS[what]}")
    Path(out).mkdir(parents=True, exist_ok=True)
    mod.main(quick=quick, out_dir=out)
    return 0
