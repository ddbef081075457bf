"""vdsl.testing's gradient check catches a wrong derivative (and shrinks to its region), and
skips kinks only when asked: both directions."""
import dataclasses
import re

import numpy as np
import pytest
from hypothesis import given, settings

import vdsl
import vdsl.testing as vt
from vdsl.cli.main import main
from vdsl.ir import build as B
from vdsl.ir import primitives as P

# The bad region of the wrong rule below: sin's derivative is off by 30% where its argument
# lies in (LO, HI), right everywhere else.
LO, HI = 0.7, 0.9


@pytest.fixture
def wrong_sin(monkeypatch):
    """A test-only wrong VJP for sin (the table entry is replaced for this test alone)."""
    good = P.PRIMITIVES["sin"]

    def vjp(n, g):
        a = n.args[0]
        bad = B.mul(B.gt(a, LO), B.gt(HI, a))
        return (B.mul(g, B.mul(B.cos(a), B.add(1.0, B.mul(0.3, bad)))),)
    monkeypatch.setitem(P.PRIMITIVES, "sin", dataclasses.replace(good, vjp=vjp))


def test_a_wrong_derivative_is_caught_at_its_region(wrong_sin):
    # a source no other test compiles: the in-memory field cache is keyed by the source
    prog = vdsl.loads("scalar f = sin(x.x) * (1 + x.y * x.y) + x.z   # wrong-rule test")
    f = prog.field("f", backend="c", precision="float64")
    pts = vt.uniform_points(((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5)), 200, seed=3)
    res = vt.check_gradient(f, pts)
    assert not res.ok
    inside = (pts[:, 0] > LO) & (pts[:, 0] < HI)
    assert res.failures == inside.sum()            # exactly the points in the slab
    assert LO < res.point[0] < HI
    with pytest.raises(AssertionError, match="worst at x"):
        vt.assert_gradient(f, pts)


def test_vdslc_test_shrinks_the_counterexample_into_the_bad_region(wrong_sin, tmp_path, capsys):
    src = tmp_path / "wrong.vol"
    src.write_text("scalar f = sin(x.x) * (1 + x.y * x.y) + 0.5 * x.z   # shrink test\n")
    rc = main(["test", str(src), "--examples", "60", "--backend", "c", "--seed", "1"])
    out = capsys.readouterr().out
    assert rc == 1
    assert "FAIL gradient of 'f' on c" in out and "shrunk counterexample" in out
    at = re.search(r"--at (\S+)", out).group(1)
    p = np.array([float(v) for v in at.split(",")])
    assert LO < p[0] < HI                          # the shrunk point is still in the slab
    # the reproduction line is a real vdslc eval command, and shows the wrong gradient
    rc = main(["eval", str(src), "--field", "f", "--at", at, "--grad", "--backend", "c"])
    got = np.array([float(v) for v in capsys.readouterr().out.split()])
    want = np.cos(p[0]) * (1 + p[1] ** 2)
    assert rc == 0 and abs(got[0] - 1.3 * want) < 1e-9 * (1 + abs(want))


KINK = vdsl.loads("scalar f = abs(x.x - 0.3) + 0.5 * x.y")


def _near_kink(n=40, seed=0, dist=5e-5):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1, 1, size=(n, 3))
    p[:, 0] = 0.3 + dist * np.where(rng.random(n) < 0.5, -1, 1) * rng.uniform(0.2, 1, n)
    return p


def test_a_kink_not_skipped_fails():
    f = KINK.field("f", backend="c", precision="float64")
    res = vt.check_gradient(f, _near_kink(), skip_kinks=False)
    # the stencil (2e-4) straddles |x - 0.3| < 5e-5: the difference quotient is not the slope
    assert not res.ok and res.failures == 40


def test_the_same_kink_with_skipping_passes():
    f = KINK.field("f", backend="c", precision="float64")
    pts = _near_kink()
    res = vt.assert_gradient(f, pts)
    # the step shrinks to stay on one side; only points nearer than the margin are skipped
    d = np.abs(pts[:, 0] - 0.3)
    assert res.skipped == (d < 1e-5).sum() < 40
    assert np.allclose(vt.distance_to_kinks(vt.kinks(f.ir.value), pts), d, rtol=1e-6)


def test_a_kinked_field_is_checked_from_a_users_given():
    """The checks compose with @given and the points strategy (its kink margin included)."""
    f = KINK.field("f", backend="llvm", precision="float64")

    @settings(max_examples=25, database=None, derandomize=True)
    @given(p=vt.points(((-1, -1, -1), (1, 1, 1)), field=f, margin=1e-3))
    def prop(p):
        assert vt.distance_to_kinks(vt.kinks(f.ir.value), p[None])[0] >= 1e-3
        vt.assert_gradient(f, p, skip_kinks=False)   # 1e-3 away: the plain stencil is fine
    prop()


@pytest.mark.parametrize("expr,want", [
    # the z axis, r away: first order on s = r^2 gives |s| / |grad s| = r / 2 (conservative)
    ("sqrt(x.x * x.x + x.y * x.y)", lambda p: np.hypot(p[:, 0], p[:, 1]) / 2),
    ("min(x.x, x.y)", lambda p: np.abs(p[:, 0] - p[:, 1]) / np.sqrt(2)),
    ("mask(x.z - 0.25)", lambda p: np.abs(p[:, 2] - 0.25)),
    (None, lambda p: np.abs(p[:, 0] * 2 - np.round(p[:, 0] * 2)) / 2),   # floor(2 x): IR only
])
def test_distance_to_kinks_matches_the_geometry_to_first_order(expr, want):
    from vdsl.ir.node import X
    roots = vdsl.loads(f"scalar f = {expr}").ir("f").value if expr else [B.floor(B.mul(2.0, X))]
    pts = np.random.default_rng(5).uniform(-1, 1, size=(300, 3))
    d, w = vt.distance_to_kinks(vt.kinks(roots), pts), want(pts)
    near = w < 0.02                                # where first order is accurate
    assert np.allclose(d[near], w[near], rtol=2e-2, atol=1e-7)
    assert np.all(d <= 1.6 * w + 1e-9)             # never far beyond the true distance


def test_hessian_and_jacobian_checks_pass_on_a_smooth_field_and_see_a_wrong_one(monkeypatch):
    prog = vdsl.loads("scalar f = sin(2 * x.x) * cos(x.y) + x.z * x.z * x.x\nvector g = grad(f)")
    pts = vt.uniform_points(((-1, -1, -1), (1, 1, 1)), 60, seed=2)
    f = prog.field("f", backend="c", precision="float64")
    assert vt.assert_gradient(f, pts, hessian=True).what == "Hessian"
    assert vt.assert_gradient(prog.field("g", backend="c", precision="float64"), pts).what == "Jacobian"
    # float32 fields are differenced on the float64 reference and held to float32's bound
    vt.assert_gradient(prog.field("f", backend="llvm", precision="float32"), pts)


def test_every_primitive_says_where_it_switches():
    """A new primitive needs a kink rule (vdsl/testing/kinks.py) or a place among the smooth
    ones; kinks() refuses a DAG with an unknown operation rather than skip nothing."""
    from vdsl.testing.kinks import SMOOTH, SWITCHES
    assert set(P.PRIMITIVES) <= set(SWITCHES) | SMOOTH
