"""Where the non-Python parts live: grammar/, runtime_c/ and kernels/.

In a checkout they sit at the top level, beside vdsl/; in an installed wheel they are package
data inside vdsl/ (vdsl/grammar, vdsl/runtime_c, vdsl/kernels; see pyproject.toml).
"""
from __future__ import annotations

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
