"""User expressions outside their domain: IEEE results, the same class on every backend; the
Blinn blend's log-sum-exp never overflows where its result is finite (docs/stability.md §3)."""
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import vdsl

from ._util import COMBOS, FAST, field, values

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


@pytest.mark.parametrize("backend,precision", COMBOS)
def test_blinn_with_infinite_arguments_regression(backend, precision):
    """An argument +inf, or every argument -inf: h is that infinity (the limit of
    log Σ exp(f_i/s)), not NaN from inf - inf; the gradient puts weight 1/s on the infinite
    term and stays finite."""
    f = field("scalar h = blinn(x.x, x.y, s=0.5, beta=2)", "h", backend, precision)
    inf = math.inf
    v, g = values(f, [[inf, 1, 0], [-inf, -inf, 0], [inf, inf, 0], [-inf, 3, 0]])
    assert v[:3, 0].tolist() == [inf, -inf, inf]
    assert v[3, 0] == pytest.approx(6 - math.log(2), rel=1e-6)
    assert np.isfinite(g).all()
    assert g[0, :2].tolist() == [2.0, 0.0] and g[3, :2].tolist() == [0.0, 2.0]
    # a finite tie keeps the symmetric softmax (review: the inf guard once sent it all to one term)
    _, g = values(f, [[0.5, 0.5, 0], [3.0, 3.0, 0]])
    assert np.allclose(g[:, :2], 1.0, rtol=1e-6)


@pytest.mark.parametrize("backend,precision", COMBOS)
def test_pow_derivatives_at_a_zero_base_regression(backend, precision):
    """d/da a^b at a = 0: b·a^(b-1) for b >= 1 (1 at b = 1, 0 above), 0 by convention for
    b < 1 (as sqrt); d/db a^b = a^b log a, 0 at a = 0 (its limit for b > 0) instead of 0·(-inf).
    Away from 0 both equal the closed forms."""
    f = field("scalar h = x.x ^ x.y", "h", backend, precision)
    v, g = values(f, [[0, 0.5, 0], [0, 1, 0], [0, 3, 0], [2, 3, 0], [-2, 3, 0]])
    assert v[:, 0].tolist() == [0, 0, 0, 8, -8]
    assert g[:3, :2].tolist() == [[0, 0], [1, 0], [0, 0]]
    assert g[3, :2] == pytest.approx([12, 8 * math.log(2)], rel=1e-6)
    assert g[4, :2] == pytest.approx([12, 0], rel=1e-6)   # d/db undefined at a < 0: 0
    # the conventions never hide a NaN base: value and both derivatives stay NaN
    v, g = values(f, [[math.nan, 0.7, 0]])
    assert math.isnan(v[0, 0]) and np.isnan(g[0, :2]).all()
