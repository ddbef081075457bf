"""Where the non-Python parts live: grammar/, runtime_c/ and kernels/, and the shared data.

In a checkout they sit at the top level, beside vdsl/; in an installed wheel they are package
data inside vdsl/ (vdsl/grammar, vdsl/runtime_c, vdsl/kernels; see pyproject.toml).

The shared data (Prospero's .vm file and the like) is no part of vdsl: tests and benchmarks
find it beside the checkout, at <checkout>/../shared/data, or wherever $VDSL_SHARED_DATA says.
"""
from __future__ import annotations

import os
from pathlib import Path

_PKG = Path(__file__).resolve().parent.parent   # vdsl/
_ROOT = _PKG.parent


def _dir(folder: str) -> Path:
    installed = _PKG / folder
    if installed.is_dir():
        return installed
    return _ROOT / folder


def grammar_dir() -> Path:
    return _dir("grammar")


def runtime_dir() -> Path:
    return _dir("runtime_c")


def kernels_dir() -> Path:
    return _dir("kernels")


SHARED_DATA_ENV = "VDSL_SHARED_DATA"


def shared_data_dir() -> Path:
    """$VDSL_SHARED_DATA, else <checkout>/../shared/data (which may not exist)."""
    env = os.environ.get(SHARED_DATA_ENV)
    return Path(env) if env else _ROOT.parent / "shared" / "data"


def shared_data(*parts: str) -> Path:
    """A path inside the shared data, e.g. shared_data("prospero", "prospero.vm")."""
    return shared_data_dir().joinpath(*parts)
