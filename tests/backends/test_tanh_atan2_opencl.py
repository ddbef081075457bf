"""tanh and atan2 in the explicitly SIMD OpenCL kernel: spelled as the overloaded builtins (their
table entries' default `cvec`), so a field using them keeps the vector kernel, and it computes
what the scalar kernel does, special values included (signed zeros, infinities, NaN, the cut).

Unlike fmin/fmax/fabs/sqrt (vdsl/codegen/cstyle.py spells those inline because PoCL calls its
builtins out of line and Prospero runs thousands of them), tanh and atan2 have no single
instruction to inline: they stay library calls in either kernel."""
import numpy as np
import pytest

from vdsl.codegen.emit import FieldIR
from vdsl.ir import build as B
from vdsl.ir.node import X, Y, Z, make

from .test_opencl_simd import SPECIAL, _both

pytest.importorskip("pyopencl")


def _close_or_same_special(simd, scalar, pts, dt):
    """Equal within a few ulps; where either is not finite or is zero, the same value and sign."""
    tol = 4 * np.finfo(dt).eps
    special = ~np.isfinite(scalar) | (scalar == 0) | ~np.isfinite(simd) | (simd == 0)
    same_nan = np.isnan(simd) == np.isnan(scalar)
    assert np.all(same_nan), pts[np.argwhere(~same_nan)[:5, 0]]
    s, c = simd[special & ~np.isnan(scalar)], scalar[special & ~np.isnan(scalar)]
    assert np.array_equal(s, c) and np.array_equal(np.signbit(s), np.signbit(c))
    m = ~special
    np.testing.assert_allclose(simd[m], scalar[m], rtol=tol, atol=tol)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_tanh_and_atan2_keep_the_vector_kernel_and_its_values(precision):
    comps = (make("tanh", (X,)), make("tanh", (B.mul(10.0, Y),)),
             make("atan2", (X, Y)), make("atan2", (Y, X)), make("atan2", (B.sub(Z, 0.25), X)))
    fir = FieldIR("f", "vector", comps, None)
    dt = np.float32 if precision == "float32" else np.float64
    grid = np.array(np.meshgrid(SPECIAL, SPECIAL, [np.nan, 0.25]), dtype=dt).reshape(3, -1).T
    rng = np.random.default_rng(12)
    pts = np.concatenate([grid, rng.normal(size=(997, 3)).astype(dt)])   # the tail runs too
    simd, scalar = _both(fir, precision, pts)     # asserts the SIMD kernel exists (lanes)
    _close_or_same_special(simd, scalar, pts, dt)
    # and the values are the functions': atan2's cut and signed zeros, tanh's saturation
    p64 = pts.astype(np.float64)
    want = np.stack([np.tanh(p64[:, 0]), np.tanh(10 * p64[:, 1]), np.arctan2(p64[:, 0], p64[:, 1]),
                     np.arctan2(p64[:, 1], p64[:, 0])], axis=1)
    ok = np.isfinite(want)
    tol = 8 * np.finfo(dt).eps
    np.testing.assert_allclose(simd[:, :4][ok], want[ok].astype(dt), rtol=tol, atol=tol)
    assert np.array_equal(np.isnan(simd[:, :4]), np.isnan(want))
    exact = [(0.0, -1.0, np.pi), (-0.0, -1.0, -np.pi), (0.0, -0.0, np.pi), (-0.0, 0.0, -0.0)]
    for y, x, v in exact:         # (a list: as dict keys, 0.0 and -0.0 are one)
        row = np.where((pts[:, 0] == y) & (np.signbit(pts[:, 0]) == np.signbit(y)) & (pts[:, 1] == x)
                       & (np.signbit(pts[:, 1]) == np.signbit(x)))[0][0]
        assert simd[row, 2] == dt(v) and np.signbit(simd[row, 2]) == np.signbit(v), (y, x, simd[row, 2])
