"""tanh(f) and atan2(y, x), two operations added as primitive-table entries only: values against
closed forms, gradients against finite differences on every backend, interval soundness by
sampling, the origin convention of atan2's derivative, constant folding, and a script."""
import math

import numpy as np
import pytest

import vdsl
from vdsl.core.errors import VolValueError
from vdsl.ir.diff import gradient
from vdsl.ir.evaluate import evaluate
from vdsl.ir.node import X, Y, make
from vdsl.ir.primitives import PRIMITIVES

BACKENDS = ["numpy", "c", "llvm", "opencl"]
PTS = np.random.default_rng(11).uniform(-2, 2, size=(500, 3))
# (backend, precision) pairs; the numpy reference evaluates in float64 only
COMBOS = [(b, p) for b in BACKENDS for p in ("float32", "float64") if (b, p) != ("numpy", "float32")]


def _tanh_closed(v):
    """(e^2v - 1) / (e^2v + 1) = -m / (2 + m) with m = e^(-2|v|) - 1 (expm1: no cancellation
    near 0, no overflow), and tanh's odd symmetry."""
    m = np.expm1(-2 * np.abs(v))
    return np.sign(v) * -m / (2 + m)


def test_tanh_values_against_the_closed_form():
    v = np.concatenate([np.linspace(-30, 30, 2001), [0.0, -0.0, 1e-300, 710.0, -710.0]])
    (got,) = evaluate([make("tanh", (X,))], np.stack([v, 0 * v, 0 * v], axis=1))
    np.testing.assert_allclose(got, _tanh_closed(v), rtol=1e-15, atol=0)
    assert math.copysign(1, got[-4]) == -1         # tanh(-0) = -0


def test_atan2_values_are_the_polar_angle():
    """The angle t of (x, y): r cos t = x, r sin t = y, t in [-pi, pi]; closed forms on the axes."""
    rng = np.random.default_rng(2)
    p = rng.normal(size=(5000, 2)) * rng.choice([1e-3, 1, 1e3], size=(5000, 1))
    (t,) = evaluate([make("atan2", (Y, X))], np.stack([p[:, 0], p[:, 1], 0 * p[:, 0]], axis=1))
    r = np.hypot(p[:, 0], p[:, 1])
    assert np.all(np.abs(t) <= np.pi)
    np.testing.assert_allclose(r * np.cos(t), p[:, 0], rtol=0, atol=1e-13 * r.max())
    np.testing.assert_allclose(r * np.sin(t), p[:, 1], rtol=0, atol=1e-13 * r.max())
    q1 = (p[:, 0] > 0)
    np.testing.assert_allclose(t[q1], np.arctan(p[q1, 1] / p[q1, 0]), rtol=1e-15)
    # (x, y, angle); signed zeros: y = -0 on the negative x axis is the cut's lower side
    axes = [(1.0, 0.0, 0.0), (0.0, 1.0, math.pi / 2), (-1.0, 0.0, math.pi), (0.0, -1.0, -math.pi / 2),
            (-1.0, -0.0, -math.pi), (1.0, 1.0, math.pi / 4), (-1.0, 1.0, 3 * math.pi / 4),
            (0.0, 0.0, 0.0), (-0.0, 0.0, math.pi), (-0.0, -0.0, -math.pi), (1.0, -0.0, -0.0)]
    pts = np.array([[x, y, 0.0] for x, y, _ in axes])
    (t,) = evaluate([make("atan2", (Y, X))], pts)
    assert [(float(v), math.copysign(1, v)) for v in t] == [(a, math.copysign(1, a)) for *_, a in axes]


def _field(src: str, name: str, backend: str, precision: str = "float64"):
    return vdsl.loads(src).field(name, backend=backend, precision=precision)


SCRIPT_FIELDS = {
    "t": ("tanh(3 * x.x - x.y)", lambda p: np.tanh(3 * p[:, 0] - p[:, 1])),
    "a": ("atan2(x.y, x.x)", lambda p: np.arctan2(p[:, 1], p[:, 0])),
    "m": ("atan2(x = x.z + 0.5, y = tanh(x.x) * x.y)",
          lambda p: np.arctan2(np.tanh(p[:, 0]) * p[:, 1], p[:, 2] + 0.5)),
}


@pytest.mark.parametrize("backend,precision", COMBOS)
def test_values_on_every_backend(backend, precision):
    pts = PTS.astype(np.float32).astype(np.float64) if precision == "float32" else PTS
    tol = 4e-6 if precision == "float32" else 1e-13
    for name, (expr, want) in SCRIPT_FIELDS.items():
        got = _field(f"scalar {name} = {expr}", name, backend, precision)(pts)
        w = want(pts)
        # float32 coordinates: keep away from atan2's cut, where a rounding may cross it
        keep = np.abs(w) < np.pi - 1e-3
        np.testing.assert_allclose(got[keep], w[keep], rtol=tol, atol=tol, err_msg=f"{backend} {name}")


def _fd(f, pts, h=1e-5):
    out = np.zeros((len(pts), 3))
    for i in range(3):
        e = np.zeros(3)
        e[i] = h
        out[:, i] = (-f(pts + 2 * e) + 8 * f(pts + e) - 8 * f(pts - e) + f(pts - 2 * e)) / (12 * h)
    return out


@pytest.mark.parametrize("backend", BACKENDS)
def test_gradients_against_finite_differences_on_every_backend(backend):
    rng = np.random.default_rng(4)
    pts = rng.uniform(-2, 2, size=(400, 3))
    for name, (expr, want) in SCRIPT_FIELDS.items():
        f = _field(f"scalar {name} = {expr}", name, backend)
        # the FD stencil must not straddle atan2's cut or come near its origin
        y = {"a": pts[:, 1], "m": np.tanh(pts[:, 0]) * pts[:, 1], "t": np.ones(len(pts))}[name]
        x = {"a": pts[:, 0], "m": pts[:, 2] + 0.5, "t": np.ones(len(pts))}[name]
        p = pts[np.where(x > 0, np.hypot(x, y), np.abs(y)) > 0.05]
        g = f.grad(p)
        fd = _fd(want, p)
        np.testing.assert_allclose(g, fd, rtol=1e-7, atol=1e-7, err_msg=f"{backend} {name}")


def test_atan2_gradient_is_the_rotation_field_and_zero_at_the_origin():
    """d atan2(y, x) = (-y, x) / (x^2 + y^2); at the origin, where it is undefined, 0 (documented
    in docs/differentiation.md); the second derivative stays finite there too."""
    g = gradient(make("atan2", (Y, X)))
    pts = np.random.default_rng(6).normal(size=(200, 3))
    gx, gy, gz = evaluate(list(g), pts)
    r2 = pts[:, 0] ** 2 + pts[:, 1] ** 2
    np.testing.assert_allclose(gx, -pts[:, 1] / r2, rtol=1e-14)
    np.testing.assert_allclose(gy, pts[:, 0] / r2, rtol=1e-14)
    assert np.all(gz == 0)
    origin = np.array([[0.0, 0.0, 0.5], [-0.0, 0.0, 0.0], [0.0, -0.0, 1.0]])
    assert all(np.all(v == 0) for v in evaluate(list(g), origin))
    hess = [c for gi in g for c in gradient(gi)]
    assert all(np.all(np.isfinite(v)) for v in evaluate(hess, origin))
    # NaN stays NaN (the rule's condition takes the general branch)
    nan = np.array([[np.nan, 1.0, 0.0]])
    assert np.isnan(evaluate([g[0]], nan)[0][0])


@pytest.mark.parametrize("backend,precision", COMBOS)
def test_atan2_gradient_near_the_origin_is_finite_and_right(backend, precision):
    """1/r up to 1e30 in float32, where x^2 + y^2 alone would underflow (r < 1e-19)."""
    f = _field("scalar a = atan2(x.y, x.x)", "a", backend, precision)
    r = 10.0 ** -np.arange(0, 31, 3)
    ang = np.linspace(-3, 3, len(r))
    pts = np.stack([r * np.cos(ang), r * np.sin(ang), 0 * r], axis=1)
    pts = pts.astype(np.float32).astype(np.float64)
    g = f.grad(np.concatenate([pts, [[0.0, 0.0, 0.0]]]))
    assert np.all(np.isfinite(g)) and np.all(g[-1] == 0)
    r2 = pts[:, 0] ** 2 + pts[:, 1] ** 2
    want = np.stack([-pts[:, 1] / r2, pts[:, 0] / r2, 0 * r2], axis=1)
    tol = 1e-5 if precision == "float32" else 1e-13
    np.testing.assert_allclose(g[:-1], want, rtol=tol, atol=0)


def test_tanh_gradient_is_one_minus_tanh_squared():
    v = np.linspace(-20, 20, 401)
    pts = np.stack([v, 0 * v, 0 * v], axis=1)
    (d, _, _) = evaluate(list(gradient(make("tanh", (X,)))), pts)
    # 1 - tanh^2 is accurate to an ulp of 1 (it is 0 once tanh rounds to +-1)
    np.testing.assert_allclose(d, 1 / np.cosh(v) ** 2, rtol=1e-12, atol=4e-16)


def _box_samples(rng, lo, hi, n=2000):
    s = rng.uniform(lo, hi, size=(n, len(lo)))
    corners = np.array(np.meshgrid(*zip(lo, hi))).reshape(len(lo), -1).T
    inside = (lo <= 0) & (hi >= 0)                   # +0 and -0 where the box holds 0
    return np.concatenate([s, corners, [np.where(inside, 0.0, lo), np.where(inside, -0.0, lo)]])


def test_atan2_interval_contains_every_value_including_the_cut():
    rng = np.random.default_rng(8)
    iv = PRIMITIVES["atan2"].interval
    boxes = [((-1, -2), (1, -1)),          # straddles the negative x axis: [-pi, pi]
             ((0, -2), (1, -1)),           # touches it from above (y = 0 and y = -0 give +-pi)
             ((-1, -1), (0, 1)),           # the origin on the left edge
             ((-1, 0), (1, 1)),            # contains the origin
             ((-1, 1), (1, 2)),            # the positive x axis: continuous
             ((0.5, -3), (2, -0.1)),       # second quadrant
             ((-2, -3), (-0.5, -0.1)),     # third quadrant
             ((1, 1), (np.inf, np.inf)),   # unbounded
             ((-np.inf, -np.inf), (np.inf, np.inf))]
    for _ in range(300):
        c, w = rng.uniform(-3, 3, 2), rng.uniform(0, 2, 2)
        boxes.append((tuple(c - w), tuple(c + w)))
    for lo, hi in boxes:
        lo, hi = np.array(lo, float), np.array(hi, float)
        ilo, ihi = iv((np.array([lo[0]]), np.array([hi[0]])), (np.array([lo[1]]), np.array([hi[1]])))
        s = _box_samples(rng, np.where(np.isinf(lo), -1e300, lo), np.where(np.isinf(hi), 1e300, hi))
        for y, x in [(s[:, 0], s[:, 1]), (lo[0] + 0 * s[:, 0], s[:, 1])]:
            v = np.arctan2(y, x)
            assert np.all(v >= ilo[0]) and np.all(v <= ihi[0]), (lo, hi, v.min(), v.max(), ilo, ihi)
        if lo[1] > 0:      # off the cut: tight, the corners' hull
            corners = np.arctan2([lo[0], lo[0], hi[0], hi[0]], [lo[1], hi[1], lo[1], hi[1]])
            assert ilo[0] >= corners.min() - 1e-15 and ihi[0] <= corners.max() + 1e-15
    # across the cut: the whole range, in float32 too (atan2f(+-0, -1) = +-3.14159274 > pi)
    ilo, ihi = iv((np.array([-1.0]), np.array([1.0])), (np.array([-2.0]), np.array([-1.0])))
    pi32 = float(np.arctan2(np.float32(0), np.float32(-1)))
    assert ilo[0] <= -pi32 and ihi[0] >= pi32 > np.pi


def test_tanh_interval_contains_every_value():
    rng = np.random.default_rng(9)
    iv = PRIMITIVES["tanh"].interval
    for _ in range(300):
        c, w = rng.uniform(-5, 5), rng.uniform(0, 4)
        ilo, ihi = iv((np.array([c - w]), np.array([c + w])))
        v = np.tanh(rng.uniform(c - w, c + w, 500))
        assert np.all(v >= ilo[0]) and np.all(v <= ihi[0])
    ilo, ihi = iv((np.array([-np.inf]), np.array([np.inf])))
    assert (ilo[0], ihi[0]) == (-1.0, 1.0)


def test_constants_fold_through_the_table():
    prog = vdsl.loads("param a = atan2(1, -1)\nparam b = tanh(0.5) + atan2(x = -1, y = -0.0)\n"
                      "scalar f = a * x.x + b")
    assert prog.params["a"] == math.atan2(1, -1) == 3 * math.pi / 4
    assert prog.params["b"] == float(np.tanh(0.5)) + (-math.pi)


@pytest.mark.parametrize("text, what", [("log(-1)", "log(-1) is nan"), ("exp(1000)", "exp(1000) is inf"),
                                        ("sqrt(-2)", "sqrt(-2) is nan"), ("2 ^ 2000", "pow(2, 2000) is inf"),
                                        ("1 / 0", "division by zero")])
def test_constants_without_a_finite_value_are_errors(text, what):
    with pytest.raises(VolValueError) as e:
        vdsl.loads(f"param a = {text}\nscalar f = a * x.x", name="k.vol")
    assert "no finite real value" in e.value.message and what in e.value.message
    assert str(e.value).startswith("k.vol:1:11:")


SCRIPT = """
# a swirl: the polar angle (atan2) drives the phase, tanh a soft shell of radius 1
param turns = atan2(0, -1) * 2          # 2 pi, folded through the table
scalar angle = atan2(x.y, x.x)
scalar crust = tanh(4 * (1 - length(x)))
scalar swirl = crust * cos(3 * angle + turns * x.z)
vector flow = grad(swirl)
"""


def _swirl(p):
    ang = np.arctan2(p[:, 1], p[:, 0])
    shell = np.tanh(4 * (1 - np.linalg.norm(p, axis=1)))
    return shell * np.cos(3 * ang + 2 * np.pi * p[:, 2])


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_script_using_both_checks_and_evaluates_on_every_backend(backend):
    prog = vdsl.loads(SCRIPT, name="swirl.vol")
    assert prog.params["turns"] == 2 * math.pi
    assert prog.kinds["swirl"] == "scalar" and prog.kinds["flow"] == "vector"
    pts = PTS[np.hypot(PTS[:, 0], PTS[:, 1]) > 0.05]
    pts = pts[~((pts[:, 0] < 0) & (np.abs(pts[:, 1]) < 0.05))]   # keep the FD stencil off the cut
    got = prog.field("swirl", backend=backend, precision="float64")(pts)
    np.testing.assert_allclose(got, _swirl(pts), rtol=1e-12, atol=1e-12)
    flow = prog.field("flow", backend=backend, precision="float64")(pts)
    np.testing.assert_allclose(flow, _fd(_swirl, pts), rtol=1e-6, atol=1e-6)
    f32 = prog.field("swirl", backend=backend, precision="float32")(pts)
    np.testing.assert_allclose(f32, _swirl(pts), rtol=0, atol=2e-5)
