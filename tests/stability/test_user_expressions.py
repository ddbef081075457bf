"""User expressions outside their domain: IEEE results, the same class on every backend; the
Blinn blend's log-sum-exp never overflows where its result is finite (docs/stability.md §3)."""
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import vdsl

from ._util import COMBOS, FAST, field

EXPRS = """
scalar d0 = 1 / x.x
scalar l0 = log(x.x)
scalar p0 = x.x ^ 1.5
scalar e0 = exp(x.x)
"""


def _cls(v):
    return np.where(np.isnan(v), "nan", np.where(np.isposinf(v), "+inf",
                    np.where(np.isneginf(v), "-inf", "finite")))


@pytest.mark.parametrize("backend,precision", COMBOS)
def test_domain_errors_are_ieee_on_every_backend(backend, precision):
    pts = np.array([[0.0, 0, 0], [-0.0, 0, 0], [-1.0, 0, 0], [1e3, 0, 0], [2.0, 0, 0]])
    want = {"d0": ["+inf", "-inf", "finite", "finite", "finite"],
            "l0": ["-inf", "-inf", "nan", "finite", "finite"],
            "p0": ["finite", "finite", "nan", "finite", "finite"],
            "e0": ["finite", "finite", "finite", "+inf", "finite"]}
    for name, cls in want.items():
        v = np.asarray(field(EXPRS, name, backend, precision)(pts), float)
        assert list(_cls(v)) == cls, (name, v)


def _blinn(fs, s, beta):
    # the reference: log-sum-exp in exact-ish float64 with math.fsum
    m = max(f / s for f in fs)
    return m + math.log(math.fsum(math.exp(f / s - m) for f in fs)) - math.log(beta)


@pytest.mark.parametrize("backend,precision", COMBOS)
@FAST
@given(a=st.floats(-1e6, 1e6), b=st.floats(-1e6, 1e6), s=st.sampled_from([1e-3, 0.01, 1.0]),
       beta=st.sampled_from([0.5, 1.0, 2.0]))
def test_blinn_never_overflows(backend, precision, a, b, s, beta):
    """blinn(f1, f2) with |f/s| up to 1e9 (exp(f/s) itself would overflow at f/s > 88 in
    float32): finite value and gradient, equal to log(exp(f1/s) + exp(f2/s)) - log(beta)."""
    src = f"scalar h = blinn(x.x, x.y, s={s!r}, beta={beta!r})"
    f = vdsl.loads(src).field("h", backend=backend, precision=precision)
    dt = np.float32 if precision == "float32" else np.float64
    p = np.array([[a, b, 0.0]]).astype(dt).astype(float)
    v = float(np.asarray(f(p))[0])
    g = np.asarray(f.grad(p))[0]
    assert math.isfinite(v) and np.isfinite(g).all()
    want = _blinn([p[0, 0], p[0, 1]], s, beta)
    tol = (1e-5 if precision == "float32" else 1e-12) * (1 + abs(p[0, :2]).max() / s)
    assert abs(v - want) <= tol
    # softmax weights / s: non-negative, summing to 1/s
    assert np.all(g[:2] >= -1e-6 / s) and abs(g[:2].sum() * s - 1) < 1e-4


def test_blinn_with_a_pole_regression():
    """blinn of a field that is -inf somewhere (here -1/0) keeps the other term's value."""
    f = vdsl.loads("scalar h = blinn(-1 / x.x, x.y, s=0.5, beta=1)").field("h", backend="numpy")
    v = float(np.asarray(f(np.array([[0.0, 2.0, 0.0]])))[0])
    assert v == pytest.approx(4.0)
