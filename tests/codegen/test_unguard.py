"""min/max without their NaN guards (ir/guards.py) inside a proved cube, exact everywhere.

Three claims, each against the truth: (1) where the pass frees a guard, the compiled float32
value of the second operand is never NaN at any point of the cube (sampled at its corners, faces,
zero, subnormals and random points, through the scalar C build, not through the bounds that
proved it); (2) the C vector build with freed guards gives the scalar build's bits everywhere,
NaN, +-inf, points on and past the cube's faces and every tail included, so the range test sends
each lane where it must; (3) what the pass refuses is what can be NaN (a square root of a
possibly negative value, a quotient by an interval holding 0, an overflowing power).
"""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from vdsl.backends.c import CExecutable
from vdsl.codegen.emit import FieldIR, emit_source
from vdsl.ir import build as B
from vdsl.ir.guards import GUARDED, MIN_FREED, ORDERED, RADII, unguard
from vdsl.ir.node import X, Y, Z, make, topo_order

from .test_simd_c import DT, SCALAR, assert_bitwise, special_points
from ..ir.strategies import expressions


def ordered_args(roots):
    return [n.args[1] for n in topo_order(list(roots)) if n.op in GUARDED]


def cube_points(r: float, dt, n: int = 3000) -> np.ndarray:
    """Corners, face points, 0, subnormals and random points of the cube |x|,|y|,|z| <= r."""
    fi = np.finfo(dt)
    special = np.array([r, -r, 0.0, -0.0, fi.tiny, -fi.smallest_subnormal, 1.0, -1.0, r / 3], dt)
    g = np.stack(np.meshgrid(special, special, special), -1).reshape(-1, 3)
    rng = np.random.default_rng(3)
    rnd = np.concatenate([rng.uniform(-r, r, (n, 3)), rng.uniform(-1, 1, (n, 3)),
                          r * np.sign(rng.normal(size=(n, 3))) * rng.uniform(0.99, 1, (n, 3))])
    return np.ascontiguousarray(np.concatenate([g, rnd]).astype(dt))


def many_minmax(extra=()):
    """A field of sphere-distance unions and intersections (as Prospero is) in x, y, z."""
    d = [B.sub(B.sqrt(B.add(B.add(B.mul(B.sub(X, c), B.sub(X, c)), B.mul(Y, Y)),
                            B.mul(B.add(Z, c), B.add(Z, c)))), 0.3) for c in np.linspace(-1, 1, 7)]
    u = d[0]
    for k, e in enumerate(d[1:]):
        u = B.min_(u, e) if k % 2 else B.max_(B.neg(e), u)
    return (u, B.max_(B.min_(X, Y), B.min_(Z, B.mul(X, Y))), *extra)


def test_frees_the_guards_it_can_prove_and_keeps_the_rest():
    sq_neg = B.min_(X, B.sqrt(Y))                            # sqrt of a possibly negative y
    by_zero = B.max_(Y, B.div(1.0, X))                       # 1/x over an interval holding 0
    ok = [B.min_(X, B.sqrt(B.add(B.mul(Y, Y), 1.0))), B.max_(B.sqrt(Y), X)]   # a may be NaN: fine
    u = unguard([sq_neg, by_zero, *ok, *many_minmax()])
    assert u.radius == RADII[0] and u.freed >= MIN_FREED
    out = dict(zip(["sq_neg", "by_zero", "ok0", "ok1"], u.roots))
    assert out["sq_neg"].op == "min" and out["by_zero"].op == "max"
    assert out["ok0"].op == "min_ordered" and out["ok1"].op == "max_ordered"
    # the relabelling changes nothing else: same structure, min/max spelled ordered
    back = unguard(u.roots, min_freed=10 ** 9)
    assert back.radius is None and back.roots == tuple([sq_neg, by_zero, *ok, *many_minmax()])


def test_an_overflowing_power_picks_the_largest_cube_where_it_stays_finite():
    y8 = B.mul(B.mul(B.mul(Y, Y), B.mul(Y, Y)), B.mul(B.mul(Y, Y), B.mul(Y, Y)))   # y^8
    roots = [B.min_(X, B.add(y8, B.mul(Z, float(k)))) for k in range(MIN_FREED)]
    u = unguard(roots)
    # (2^20)^8 = 2^160 overflows float32; (2^12)^8 = 2^96 does not
    assert u.radius == 2.0 ** 12 and u.freed == MIN_FREED
    assert unguard(roots[:MIN_FREED - 1]).radius is None       # too few to pay for two bodies


def test_an_unproved_ordered_op_in_the_input_is_guarded_again():
    bad = make("min_ordered", (X, B.sqrt(Y)))
    u = unguard([bad, *many_minmax()])
    assert u.roots[0].op == "min"


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_freed_operands_are_never_nan_in_the_cube(precision):
    roots = list(many_minmax((B.min_(X, B.sqrt(B.add(B.mul(Y, Y), B.mul(Z, Z)))),
                              B.max_(B.mul(X, X), B.sub(B.mul(Y, Z), B.mul(Z, Z))))))
    u = unguard(roots)
    args = ordered_args(u.roots)
    assert len(args) == u.freed
    assert_never_nan(args, u.radius, precision)


def assert_never_nan(args, radius, precision, n=3000):
    """The compiled (scalar C) value of each operand at the cube's points."""
    sca = CExecutable([FieldIR(f"b{i}", "scalar", (a,), None) for i, a in enumerate(args)],
                      precision, SCALAR)
    pts = cube_points(radius, DT[precision], n)
    for fn in sca.fns:
        assert not np.isnan(sca.run(fn, pts)).any(), fn


@settings(max_examples=12, deadline=None)
@given(st.lists(expressions(max_ops=8), min_size=4, max_size=6))
def test_freed_operands_of_random_expressions_are_never_nan(exprs):
    """Random table expressions (with the unsafe ops in domain-unsafe positions too) as second
    operands: whatever the pass frees is never NaN at the cube's points, compiled in float32."""
    roots = [B.min_(X, e) for e in exprs] + [B.max_(e, Y) for e in exprs] + [B.min_(Y, B.div(X, e)) for e in exprs]
    u = unguard(roots, min_freed=1)
    args = ordered_args(u.roots)
    if args:
        assert_never_nan(args, u.radius, "float32", 200)


def ranged_field() -> FieldIR:
    """Enough min/max to free, with second operands in x, y and z (a NaN in any coordinate
    reaches one), so a range test that let a NaN lane through would change a result."""
    return FieldIR("f", "vector", many_minmax()[:1] + (B.min_(B.mul(X, Z), B.sub(Y, Z)),
                                                       B.max_(B.sqrt(B.add(B.mul(X, X), B.mul(Z, Z))), B.neg(Y))),
                   None)


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_vector_build_with_freed_guards_gives_the_scalar_bits_everywhere(precision):
    dt = DT[precision]
    fir = ranged_field()
    src = emit_source([fir], "c", precision)
    assert "vdsl_f_vfast" in src and "vdsl_vmin_ordered" in src      # the unguarded path exists
    vec, sca = CExecutable([fir], precision), CExecutable([fir], precision, SCALAR)
    r = unguard(fir.value).radius
    over = np.array([r, -r, r * (1 + 4 * np.finfo(dt).eps), np.nextafter(dt(r), dt(np.inf))], dt)
    edge = np.stack(np.meshgrid(over, [0.5, np.nan], [0.25, np.inf]), -1).reshape(-1, 3).astype(dt)
    pts = np.ascontiguousarray(np.concatenate([special_points(dt), cube_points(r, dt, 500), edge]))
    for n in (len(pts), 1, 3, 7, 9, 17, 33):           # every tail of every lane width
        p = np.ascontiguousarray(pts[-n:])
        assert_bitwise(vec.run("vdsl_f", p), sca.run("vdsl_f", p), p, precision, n)


def test_ordered_ops_are_min_and_max_in_every_scalar_slot():
    from vdsl.ir.primitives import PRIMITIVES
    v = np.array([np.nan, -0.0, 0.0, 1.0, -np.inf, 2.5])
    a, b = np.meshgrid(v, v)
    for guarded, ordered in ORDERED.items():
        p, q = PRIMITIVES[guarded], PRIMITIVES[ordered]
        assert (p.c, p.vjp, p.interval, p.arity) == (q.c, q.vjp, q.interval, q.arity)
        np.testing.assert_array_equal(p.numpy(a, b), q.numpy(a, b))
        assert q.cvec != p.cvec      # only the vector spelling differs


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_opencl_simd_kernel_with_freed_guards_gives_the_scalar_kernels_bits(precision):
    """The OpenCL SIMD kernel's range test and per-lane fallback, as C's above."""
    from ..backends.test_opencl_simd import _both
    dt = DT[precision]
    fir = ranged_field()
    assert "vdsl_f_vfast" in emit_source([fir], "opencl", precision)
    r = unguard(fir.value).radius
    edge = np.stack(np.meshgrid([r, -r, np.nextafter(dt(r), dt(np.inf))], [0.5, np.nan], [0.25, np.inf]),
                    -1).reshape(-1, 3).astype(dt)
    pts = np.ascontiguousarray(np.concatenate([special_points(dt), cube_points(r, dt, 300), edge]))
    simd, scalar = _both(fir, precision, pts)
    assert_bitwise(simd, scalar, pts, precision, "opencl")
