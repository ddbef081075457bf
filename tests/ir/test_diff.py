"""Symbolic gradients against finite differences of the reference evaluator (hypothesis)."""
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vdsl.ir import build as B
from vdsl.ir.diff import gradient, jacobian
from vdsl.ir.evaluate import evaluate
from vdsl.ir.node import VARS, X, Y, Z, count_nodes, topo_order
from vdsl.ir.simplify import simplify

from .strategies import expressions, kink_distance, points

H = 1e-4


def central_difference(root, pts):
    """Fourth-order central differences (error ~ H^4 f^(5))."""
    out = np.zeros((len(pts), 3))
    for i in range(3):
        e = np.zeros(3)
        e[i] = H
        f = lambda p: evaluate([root], p)[0]  # noqa: E731
        out[:, i] = (-f(pts + 2 * e) + 8 * f(pts + e) - 8 * f(pts - e) + f(pts - 2 * e)) / (12 * H)
    return out


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(expressions(), st.integers(0, 10_000))
def test_gradient_matches_finite_differences_away_from_kinks(expr, seed):
    pts = points(seed)
    pts = pts[kink_distance(expr, pts) > 1e-2]
    if len(pts) == 0:
        return
    g = np.stack(evaluate(list(gradient(expr)), pts), axis=1)
    fd = central_difference(expr, pts)
    ok = np.all(np.isfinite(fd), axis=1)
    scale = 1 + np.abs(fd[ok])
    assert np.all(np.abs(g[ok] - fd[ok]) <= 1e-5 * scale), (expr, np.abs(g[ok] - fd[ok]).max())


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(expressions(max_ops=8, ops={"add", "sub", "mul", "neg", "sin", "cos", "exp", "sqrt", "log", "div"}),
       st.integers(0, 10_000))
def test_hessians_are_symmetric(expr, seed):
    hess = jacobian(gradient(expr))
    pts = points(seed, 32)
    h = np.stack(evaluate(list(hess), pts), axis=1).reshape(-1, 3, 3)
    assert np.allclose(h, np.transpose(h, (0, 2, 1)), rtol=1e-9, atol=1e-9)


@settings(max_examples=80, deadline=None)
@given(expressions(), st.integers(0, 10_000))
def test_simplification_keeps_values(expr, seed):
    pts = points(seed)
    (s,) = simplify([expr])
    a, b = evaluate([expr], pts)[0], evaluate([s], pts)[0]
    assert np.array_equal(np.isnan(a), np.isnan(b))
    m = ~np.isnan(a)
    assert np.allclose(a[m], b[m], rtol=1e-12, atol=1e-12)
    # Simplification never adds an operation (constants are free) but one: pulling a negation
    # out of a product (a * -b -> -(a * b), the normal form that lets CSE see both spellings
    # as one) adds a `neg` when the inner -b has another use, so the result may grow by at
    # most its own negations (-(a - b) -> b - a trades a neg for a sub)
    ops = lambda r: sum(n.op != "const" for n in topo_order([r]))  # noqa: E731
    negs = sum(n.op == "neg" for n in topo_order([s]))
    assert ops(s) <= ops(expr) + negs


def test_undefined_derivatives_have_finite_documented_values():
    r = B.sqrt(B.add(B.add(B.mul(X, X), B.mul(Y, Y)), B.mul(Z, Z)))
    origin = np.zeros((1, 3))
    assert [float(v[0]) for v in evaluate(list(gradient(r)), origin)] == [0.0, 0.0, 0.0]  # d sqrt at 0 -> 0
    assert [float(v[0]) for v in evaluate(list(gradient(B.abs_(X))), origin)] == [0.0, 0.0, 0.0]  # sign(0) = 0
    # min/max ties: the whole derivative goes to the first argument
    gmax = evaluate(list(gradient(B.max_(X, Y))), origin)
    gmin = evaluate(list(gradient(B.min_(Y, X))), origin)
    assert [float(v[0]) for v in gmax] == [1.0, 0.0, 0.0]
    assert [float(v[0]) for v in gmin] == [0.0, 1.0, 0.0]


def test_shared_subexpressions_are_differentiated_once():
    """A chain of n squarings has n nodes; its gradient DAG stays linear in n (memo per node)."""
    e = B.add(X, Y)
    for _ in range(200):
        e = B.mul(e, B.sin(e))
    g = gradient(e)
    n_f, n_g = count_nodes([e]), count_nodes([e, *g])
    assert n_g < 6 * n_f
    assert len(topo_order([e])) == n_f


def test_deep_dags_do_not_recurse():
    e = X
    for i in range(20_000):
        e = B.add(B.mul(e, 0.5), B.sin(Y)) if i % 2 else B.sub(e, Z)
    g = simplify(gradient(e))
    assert count_nodes(g) > 0
