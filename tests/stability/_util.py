"""Shared helpers of the stability tests (docs/stability.md)."""
from __future__ import annotations

import functools

import numpy as np
from hypothesis import HealthCheck, settings

import vdsl

BACKENDS = ["numpy", "c", "llvm", "opencl"]
PRECISIONS = ["float32", "float64"]
# every (backend, precision) pair; numpy is float64 whatever it is asked
COMBOS = [("numpy", "float64")] + [(b, p) for b in ("c", "llvm", "opencl") for p in PRECISIONS]

FAST = settings(max_examples=25, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@functools.lru_cache(maxsize=None)
def program(src: str):
    return vdsl.loads(src)


def field(src: str, name: str, backend: str, precision: str):
    return program(src).field(name, backend=backend, precision=precision)


def values(f, pts):
    """(value, gradient) as 2-D float64 arrays, one row per point."""
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    v = np.asarray(f(pts), dtype=np.float64).reshape(len(pts), -1)
    g = np.asarray(f.grad(pts), dtype=np.float64).reshape(len(pts), -1)
    return v, g
