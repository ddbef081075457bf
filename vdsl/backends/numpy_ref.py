"""The NumPy backend: the reference evaluator behind the common interface (float64 always)."""
from __future__ import annotations

import numpy as np

from vdsl.codegen.emit import FieldIR, entry_names
from vdsl.ir.evaluate import evaluate
from vdsl.backends.base import Executable


class NumpyExecutable(Executable):
    def __init__(self, fields: list[FieldIR], precision: str = "float64"):
        self.precision = "float64"
        self.entries = {fn: comps for f in fields for fn, comps in entry_names(f)}
        self.ncomp = {fn: len(c) for fn, c in self.entries.items()}

    def run(self, fn: str, points) -> np.ndarray:
        pts = self._points(points)
        cols = evaluate(list(self.entries[fn]), pts)
        return np.stack(cols, axis=1) if cols else np.zeros((len(pts), 0))


def compile_numpy(fields, precision="float64"):
    return NumpyExecutable(fields, precision)
