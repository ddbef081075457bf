"""A compiled field as the Python API hands it out: f(points), f.grad(points)."""
from __future__ import annotations

import numpy as np

from vdsl.codegen.emit import NCOMP, FieldIR
from vdsl.core.errors import VolKindError


class Field:
    """A compiled field: f(points) and f.grad(points) over (N, 3) arrays."""

    def __init__(self, fir, compiled, precision: str, name: str | None = None,
                 kind: str | None = None):
        """fir: the FieldIR, or a function giving it on first use (with name and kind given:
        the gradient is then derived only when asked for)."""
        self._fir = fir
        self.name = name if name is not None else fir.name
        self.kind = kind if kind is not None else fir.kind
        self._compiled = compiled
        self.precision = precision

    @property
    def ir(self) -> FieldIR:
        if callable(self._fir):
            self._fir = self._fir()
        return self._fir

    @staticmethod
    def _shape(out: np.ndarray, k: int) -> np.ndarray:
        if k == 1:
            return out[:, 0]
        if k == 9:
            return out.reshape(-1, 3, 3)
        return out

    def __call__(self, points) -> np.ndarray:
        return self._shape(self._compiled("value").run(f"vdsl_{self.name}", points), NCOMP[self.kind])

    def grad(self, points) -> np.ndarray:
        if self.ir.grad is None:
            raise VolKindError(f"grad of a {self.kind} field is not defined: seed §1.2 never needs "
                               f"gradients of colour or matrix fields", None, "<api>")
        return self._shape(self._compiled("grad").run(f"vdsl_{self.name}_grad", points), len(self.ir.grad))
