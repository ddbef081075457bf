"""Every backend agrees with the NumPy reference, values and gradients, within a stated bound.

The bound (docs/embedding.md): |backend - reference| <= RTOL * (1 + |reference|) with
RTOL = 2e-4 for float32 and 1e-11 for float64, at points at least 1e-3 from a kink (where a
float32 rounding of an intermediate may legitimately take the other branch). The reference is
evaluated at the same (rounded) points.
"""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vdsl.backends import compile_fields
from vdsl.backends.base import DTYPE
from vdsl.codegen.emit import FieldIR
from vdsl.ir.diff import gradient
from vdsl.ir.simplify import simplify

from ..ir.strategies import expressions, kink_distance, points

RTOL = {"float32": 2e-4, "float64": 1e-11}
BACKENDS = ["c", "llvm", "opencl"]


def field_ir(expr):
    v = simplify([expr])[0]
    return FieldIR("f", "scalar", (v,), tuple(simplify(list(gradient(v)))))


def check_agreement(fir, backend, precision, pts):
    exe = compile_fields([fir], backend, precision)
    ref = compile_fields([fir], "numpy")
    pts = pts.astype(DTYPE[precision]).astype(np.float64)
    keep = np.minimum(kink_distance(fir.value[0], pts),
                      kink_distance(fir.grad[0], pts)) > 1e-3
    pts = pts[keep]
    for fn in ("vdsl_f", "vdsl_f_grad"):
        got, want = exe.run(fn, pts).astype(np.float64), ref.run(fn, pts)
        finite = np.isfinite(want)
        assert np.array_equal(np.isfinite(got), finite), (backend, fn)
        err = np.abs(got[finite] - want[finite])
        bound = RTOL[precision] * (1 + np.abs(want[finite]))
        assert np.all(err <= bound), (backend, precision, fn, float(err.max()))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("precision", ["float32", "float64"])
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(expr=expressions(max_ops=10), seed=st.integers(0, 1000))
def test_random_programs_agree(backend, precision, expr, seed):
    check_agreement(field_ir(expr), backend, precision, points(seed, 256))
