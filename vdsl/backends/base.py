"""What every backend gives: compile a list of FieldIR once, then run entries over points."""
from __future__ import annotations

import numpy as np

DTYPE = {"float32": np.float32, "float64": np.float64}
PRECISIONS = tuple(DTYPE)


class Executable:
    """Compiled entries of one program: run(fn, points (N,3)) -> (N, k) array."""

    precision: str = "float32"
    ncomp: dict[str, int]

    def run(self, fn: str, points) -> np.ndarray:
        raise NotImplementedError  # each backend's own class overrides this

    def _points(self, points) -> np.ndarray:
        pts = np.ascontiguousarray(np.asarray(points, dtype=DTYPE[self.precision]).reshape(-1, 3))
        return pts
