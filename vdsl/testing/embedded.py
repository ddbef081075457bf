"""The checks against a user's own compiled library: vdsl's generated C, built by the user,
loaded with ctypes by the ABI of docs/embedding.md.

    lib = vdsl.testing.embedded.load("libfield.so", "pyro.vol", precision="float32")
    f = lib["pyro"]                      # an EmbeddedField: f(points), f.grad(points)
    vdsl.testing.assert_gradient(f, pts)
    vdsl.testing.assert_embedded_agrees(f, pts)   # against the .vol source's NumPy reference

Only the `_batch` entries are called (`vdsl_NAME_batch(int64_t n, const vdsl_real *xyz,
vdsl_real *out)`, and `vdsl_NAME_grad_batch`); `vdsl_real` is float or double as the file was
emitted (--precision). A library whose fields read stamped grids needs its grids bound by the
host first (vdsl_bind_grids): `load` refuses it, naming the symbol.
"""
from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from vdsl.backends.base import DTYPE
from vdsl.codegen.emit import NCOMP

_CT = {"float32": ctypes.c_float, "float64": ctypes.c_double}


class EmbeddedField:
    """One field of a user's library, with the interface the checks read."""

    def __init__(self, lib: ctypes.CDLL, fir, precision: str, keep=None):
        self.ir, self.name, self.kind, self.precision = fir, fir.name, fir.kind, precision
        self._lib, self._keep = lib, keep
        P = ctypes.POINTER(_CT[precision])
        self._entries = {}
        for suffix in ("", "_grad"):
            sym = f"vdsl_{fir.name}{suffix}_batch"
            if suffix and fir.grad is None:
                continue
            fn = getattr(lib, sym, None)
            if fn is None:
                raise AttributeError(f"the library has no {sym} (was it emitted from this script, "
                                     f"with --field {fir.name}?)")
            fn.argtypes, fn.restype = [ctypes.c_int64, P, P], None
            self._entries[suffix] = fn

    def _run(self, suffix: str, points, k: int) -> np.ndarray:
        pts = np.ascontiguousarray(np.asarray(points, dtype=DTYPE[self.precision]).reshape(-1, 3))
        out = np.empty((len(pts), k), dtype=DTYPE[self.precision])
        P = ctypes.POINTER(_CT[self.precision])
        self._entries[suffix](len(pts), pts.ctypes.data_as(P), out.ctypes.data_as(P))
        return out.astype(np.float64)

    @staticmethod
    def _shape(out, k):
        return out[:, 0] if k == 1 else (out.reshape(-1, 3, 3) if k == 9 else out)

    def __call__(self, points) -> np.ndarray:
        k = NCOMP[self.kind]
        return self._shape(self._run("", points, k), k)

    def grad(self, points) -> np.ndarray:
        if self.ir.grad is None:
            raise ValueError(f"'{self.name}' is a {self.kind} field: no gradient entry")
        k = len(self.ir.grad)
        return self._shape(self._run("_grad", points, k), k)


def load(library, source, names=None, precision: str = "float32") -> dict:
    """{name: EmbeddedField} for the fields of `source` (a .vol path or a vdsl Program) found
    in the shared library `library` (a path or a loaded ctypes.CDLL)."""
    from vdsl.api.program import Program, load as load_vol
    prog = source if isinstance(source, Program) else load_vol(source)
    lib = library if isinstance(library, ctypes.CDLL) else ctypes.CDLL(str(Path(library).resolve()))
    if getattr(lib, "vdsl_bind_grids", None) is not None:
        raise ValueError("the library reads stamped grids: bind them (vdsl_bind_grids, "
                         "docs/embedding.md) and wrap its entries yourself")
    names = list(names) if names else [n for n in prog.kinds
                                       if hasattr(lib, f"vdsl_{n}_batch")]
    out = {n: EmbeddedField(lib, prog.ir(n), precision, keep=prog) for n in names}
    for f in out.values():
        f.program = prog
    return out


def check_embedded_agrees(field: EmbeddedField, points, margin: float = 1e-3):
    """The library's values and gradients against the NumPy reference of its .vol source, by
    the agreement rule of docs/embedding.md at the library's precision."""
    from vdsl.testing.checks import AgreementResult, RTOL, _call, _compare, as_points, magnitude
    from vdsl.testing.kinks import distance_to_kinks, kinks
    from vdsl.ir.evaluate import evaluate
    fir = field.ir
    pts = as_points(points).astype(DTYPE[field.precision]).astype(np.float64)
    roots = list(fir.value) + list(fir.grad or ())
    keep = distance_to_kinks(kinks(roots), pts) >= margin
    res = AgreementResult(field.name, field.precision, len(pts), int((~keep).sum()))
    pts = pts[keep]
    worst = (0.0, None)
    for entry, rs, fn in [("value", fir.value, field)] + (
            [("grad", fir.grad, field.grad)] if fir.grad else []):
        want = np.stack(evaluate(list(rs), pts), axis=1)
        got = _call(fn, pts)
        r, i = _compare(got, want, magnitude(rs, pts), RTOL[field.precision])
        if r >= worst[0]:
            worst = (r, (entry, pts[i], got[i], want[i]))
    res.ratios["embedded"] = worst[0]
    if worst[1] is not None:
        res.worst["embedded"] = worst[1]
    return res


def assert_embedded_agrees(field: EmbeddedField, points, margin: float = 1e-3):
    res = check_embedded_agrees(field, points, margin)
    if not res.ok:
        raise AssertionError(str(res))
    return res
