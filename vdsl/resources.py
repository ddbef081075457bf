"""Where the non-Python parts live: grammar/, runtime_c/ and kernels/.

In a checkout they sit at the top level; in an installed wheel they are package data
(vdsl.grammar, vdsl.runtime_c, vdsl.kernels). Both are found the same way.
"""
from __future__ import annotations

import importlib.resources
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent


def _dir(package: str, folder: str) -> Path:
    local = _ROOT / folder
    if local.is_dir() and (_ROOT / "pyproject.toml").is_file():
        return local
    return Path(str(importlib.resources.files(package)))


def grammar_dir() -> Path:
    return _dir("vdsl.grammar", "grammar")


def runtime_dir() -> Path:
    return _dir("vdsl.runtime_c", "runtime_c")


def kernels_dir() -> Path:
    return _dir("vdsl.kernels", "kernels")
