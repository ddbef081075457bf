"""Every backend agrees with the NumPy reference, values and gradients, within a stated bound.

The bound (docs/embedding.md): |backend - reference| <= RTOL * (1 + M) where M is the largest
magnitude of any intermediate value of the computation at that point (rounding error scales
with what was rounded, not with the result after cancellation), RTOL = 2e-4 for float32 and
1e-11 for float64, at points at least 1e-3 from a kink (where a float32 rounding of an
intermediate may legitimately take the other branch). The reference is evaluated at the same
(rounded) points.
"""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vdsl.backends import compile_fields
from vdsl.backends.base import DTYPE
from vdsl.codegen.emit import FieldIR
from vdsl.ir.diff import gradient
from vdsl.ir.evaluate import evaluate
from vdsl.ir.node import topo_order
from vdsl.ir.simplify import simplify

from ..ir.strategies import expressions, kink_distance, points

RTOL = {"float32": 2e-4, "float64": 1e-11}
BACKENDS = ["c", "llvm", "opencl"]


def field_ir(expr):
    v = simplify([expr])[0]
    return FieldIR("f", "scalar", (v,), tuple(simplify(list(gradient(v)))))


def magnitude(roots, pts) -> np.ndarray:
    """Per point, the largest finite |value| of any node the roots depend on."""
    vals = np.abs(np.stack(evaluate(topo_order(list(roots)), pts), axis=1))
    return np.nanmax(np.where(np.isfinite(vals), vals, 0.0), axis=1)


def assert_close(got, want, scale, rtol, what=""):
    """got, want: (N, k); scale: (N,). The documented bound."""
    finite = np.isfinite(want)
    assert np.array_equal(np.isfinite(got), finite), what
    err = np.where(finite, np.abs(got - want), 0.0)
    bound = rtol * (1 + scale)[:, None]
    assert np.all(err <= bound), (what, float((err / bound).max()))


def check_agreement(fir, backend, precision, pts):
    exe = compile_fields([fir], backend, precision)
    ref = compile_fields([fir], "numpy")
    pts = pts.astype(DTYPE[precision]).astype(np.float64)
    keep = np.minimum(kink_distance(fir.value[0], pts),
                      kink_distance(fir.grad[0], pts)) > 1e-3
    pts = pts[keep]
    for fn, roots in (("vdsl_f", fir.value), ("vdsl_f_grad", fir.grad)):
        got, want = exe.run(fn, pts).astype(np.float64), ref.run(fn, pts)
        assert_close(got, want, magnitude(roots, pts), RTOL[precision], (backend, precision, fn))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("precision", ["float32", "float64"])
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(expr=expressions(max_ops=10), seed=st.integers(0, 1000))
def test_random_programs_agree(backend, precision, expr, seed):
    check_agreement(field_ir(expr), backend, precision, points(seed, 256))


@pytest.mark.parametrize("backend", ["c", "llvm"])
def test_point_and_grid_entries_match_the_batch_entry(backend):
    """The three entry forms of docs/embedding.md compute the same values."""
    import ctypes

    import vdsl
    prog = vdsl.loads("scalar f = sin(3 * x.x) * x.y + x.z * x.z")
    fir = prog.ir("f")
    if backend == "c":
        exe = compile_fields([fir], backend, "float64")
    else:   # the JIT keeps only the batch entries unless asked for all three
        from vdsl.backends.llvm_jit import LLVMLibrary
        exe = LLVMLibrary([fir], "float64", export_all=True)
    D = ctypes.POINTER(ctypes.c_double)
    if backend == "c":
        point, grid = exe.lib.vdsl_f, exe.lib.vdsl_f_grid
    else:
        point = ctypes.CFUNCTYPE(None, ctypes.c_double, ctypes.c_double, ctypes.c_double, D)(
            exe.engine.get_function_address("vdsl_f"))
        grid = ctypes.CFUNCTYPE(None, ctypes.c_int64, ctypes.c_int64, ctypes.c_int64, D, D, D)(
            exe.engine.get_function_address("vdsl_f_grid"))
    point.argtypes = [ctypes.c_double] * 3 + [D]
    grid.argtypes = [ctypes.c_int64] * 3 + [D] * 3
    origin, spacing = np.array([-1.0, 0.5, 0.25]), np.array([0.1, 0.2, 0.3])
    nx, ny, nz = 5, 4, 3
    out = np.zeros(nx * ny * nz)
    grid(nx, ny, nz, origin.ctypes.data_as(D), spacing.ctypes.data_as(D), out.ctypes.data_as(D))
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    pts = origin + np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1) * spacing
    assert np.array_equal(out, exe.run("vdsl_f", pts)[:, 0])
    one = np.zeros(1)
    point(*pts[7], one.ctypes.data_as(D))
    assert one[0] == exe.run("vdsl_f", pts[7:8])[0, 0]
