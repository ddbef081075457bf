"""What every backend gives: compile a list of FieldIR once, then run entries over points."""
from __future__ import annotations

import os
from abc import ABC, abstractmethod
from concurrent.futures import ThreadPoolExecutor

import numpy as np

PARALLEL_MIN = 65536  # points per call below which one thread is faster than two


def split_run(call, n: int, threads: int | None = None) -> None:
    """call(start, stop) over [0, n) in contiguous chunks on all cores.

    The compiled entries are pure functions of disjoint slices, and ctypes releases the GIL
    during a foreign call, so threads run the chunks in parallel.
    """
    threads = threads or os.cpu_count() or 1
    if threads <= 1 or n < PARALLEL_MIN:
        call(0, n)
        return
    bounds = np.linspace(0, n, threads + 1).astype(np.int64)
    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(lambda ab: call(int(ab[0]), int(ab[1])), zip(bounds[:-1], bounds[1:])))

DTYPE = {"float32": np.float32, "float64": np.float64}
PRECISIONS = tuple(DTYPE)


class Executable(ABC):
    """Compiled entries of one program: run(fn, points (N,3)) -> (N, k) array."""

    precision: str = "float32"
    ncomp: dict[str, int]

    @abstractmethod
    def run(self, fn: str, points) -> np.ndarray:
        """Evaluate entry `fn` at points (N, 3)."""

    def _points(self, points) -> np.ndarray:
        pts = np.ascontiguousarray(np.asarray(points, dtype=DTYPE[self.precision]).reshape(-1, 3))
        return pts
