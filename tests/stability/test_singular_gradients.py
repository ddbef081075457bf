"""Gradients at singular points are finite and follow the documented conventions, on every
backend (docs/stability.md §1, docs/differentiation.md "Conventions")."""
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ._util import COMBOS, FAST, field, values

SHAPES = """
sdf s = sphere(radius=1, center=(0.25, -0.5, 0.125))
sdf c = cylinder(radius=1, axis=(0, 0, 1))
scalar t = torus(r_major=1, r_minor=0.25, axis=(0, 1, 0))
scalar k = cone(angle=0.5, height=2, axis=(0, 0, 1))
scalar b = box(radius=1, q=16)
vector n = normalize(x)
vector nc = normalize(x - (0.25, -0.5, 0.125))
scalar a = abs(x.x) + abs(x.y)
scalar r = sqrt(x.x)
scalar tie = max(x.x, x.y)
scalar u = union(sphere(radius=1, center=(1, 0, 0)), sphere(radius=1, center=(-1, 0, 0)))
"""

# distances from a singular set: 0 and powers of ten down to well below float32's resolution
tiny = st.one_of(st.just(0.0), st.builds(lambda e, s: s * 10.0 ** e, st.integers(-30, 0),
                                         st.sampled_from([-1.0, 1.0])))


def _finite(f, pts):
    v, g = values(f, pts)
    assert np.isfinite(v).all() and np.isfinite(g).all(), (pts, v, g)
    return v, g


@pytest.mark.parametrize("backend,precision", COMBOS)
@FAST
@given(dx=tiny, dy=tiny, dz=tiny)
def test_sphere_centre_gradient(backend, precision, dx, dy, dz):
    """At the centre the gradient is 0 (d sqrt = 0 at 0); elsewhere a unit vector, to float
    resolution where |x - c|^2 is a normal number."""
    f = field(SHAPES, "s", backend, precision)
    c = np.array([0.25, -0.5, 0.125])
    p = c + [dx, dy, dz]
    _, g = _finite(f, p)
    r = np.linalg.norm(p - c)
    ng = np.linalg.norm(g)
    if r == 0:
        assert ng == 0
    else:
        assert ng <= 1 + 1e-3
        if r > (1e-15 if precision == "float32" else 1e-150) and np.all(np.abs(p - c)[np.abs(p - c) > 0] > 1e-6):
            assert abs(ng - 1) < 1e-3


@pytest.mark.parametrize("backend,precision", COMBOS)
@FAST
@given(h=tiny, w=tiny, z=st.floats(-3, 3))
def test_cylinder_and_torus_axes(backend, precision, h, w, z):
    fc = field(SHAPES, "c", backend, precision)
    ft = field(SHAPES, "t", backend, precision)
    _, g = _finite(fc, [h, w, z])
    if h == 0 and w == 0:
        assert np.all(g == 0)                  # on the axis: no outward direction
    assert abs(g[0, 2]) == 0                   # never along the axis
    _finite(ft, [h, z, w])                     # the torus is a polynomial: finite everywhere


@pytest.mark.parametrize("backend,precision", COMBOS)
@FAST
@given(dx=tiny, dy=tiny, dz=tiny)
def test_cone_apex(backend, precision, dx, dy, dz):
    _finite(field(SHAPES, "k", backend, precision), [dx, dy, dz])


@pytest.mark.parametrize("backend,precision", COMBOS)
@FAST
@given(u=st.floats(0.5, 1.05), e=tiny, corner=st.booleans())
def test_box_edges_at_large_q(backend, precision, u, e, corner):
    """box(q=16) along its edges and corners, inside and just outside the surface."""
    f = field(SHAPES, "b", backend, precision)
    p = [u, u + e, (u if corner else 0.0)]
    v, g = _finite(f, p)
    if abs(e) < 1e-12:
        assert g[0, 0] == pytest.approx(g[0, 1], rel=1e-5, abs=1e-30)   # symmetric at the edge


@pytest.mark.parametrize("backend,precision", COMBOS)
@FAST
@given(dx=tiny, dy=tiny, dz=tiny, scale=st.sampled_from([1.0, 1e-20, 1e18]))
def test_normalize_tiny_zero_and_huge(backend, precision, dx, dy, dz, scale):
    f = field(SHAPES, "n", backend, precision)
    p = np.array([dx, dy, dz]) * scale
    if precision == "float32":
        p = np.where(np.abs(p) < 1e-36, 0.0, p)      # stay out of float32's subnormals
    pts = np.asarray(p, np.float32 if precision == "float32" else np.float64).astype(float)
    v = np.asarray(f(pts.reshape(1, 3)), float)[0]
    J = np.asarray(f.grad(pts.reshape(1, 3)), float)[0]
    assert np.isfinite(v).all()
    if not pts.any():
        assert np.all(v == 0) and np.all(J == 0)     # normalize(0) = 0, derivative 0
        return
    assert abs(np.linalg.norm(v) - 1) < 1e-5
    m = np.abs(pts).max()
    if (precision == "float32" and m > 1e-30) or precision == "float64":
        assert np.isfinite(J).all()
        # (I - n n^T) / |x|: rows are orthogonal to n, scaled back by |x| it is a projector
        P = J * np.linalg.norm(pts)
        assert np.allclose(P @ v, 0, atol=1e-4)


def test_normalize_regression_tiny_vector():
    """Found while writing these tests: normalize((1e-20, 0, 0)) in float32 had a Jacobian of
    -inf and NaN (|x|^2 = 1e-40 is subnormal, 1/|x|^3 overflows), and normalize((1e20, 0, 0))
    was 0 (|x|^2 overflows).  Fixed by dividing by max |x_i| first (vdsl/lowering/library.py)."""
    for backend, precision in COMBOS:
        f = field(SHAPES, "n", backend, precision)
        for p in ([1e-20, 0, 0], [1e20, 0, 0], [0, -3e-25, 4e-25]):
            v, J = values(f, p)
            assert np.isfinite(v).all() and np.isfinite(J).all(), (backend, precision, p, v, J)
            assert abs(np.linalg.norm(v) - 1) < 1e-5, (backend, precision, p, v)


@pytest.mark.parametrize("backend,precision", COMBOS)
def test_abs_sqrt_at_zero_and_ties(backend, precision):
    fa = field(SHAPES, "a", backend, precision)
    _, g = values(fa, [0.0, 0.0, 1.0])
    assert np.all(g == 0)                                # sign(0) = 0
    _, g = values(field(SHAPES, "r", backend, precision), [[0.0, 0, 0], [-1.0, 0, 0]])
    assert np.all(g == 0)                                # d sqrt = 0 at a <= 0
    _, g = values(field(SHAPES, "tie", backend, precision), [0.5, 0.5, 0])
    assert np.array_equal(g[0], [1.0, 0.0, 0.0])         # tie: the first argument
    # CSG tie on the bisector plane of two spheres: the first sphere's gradient
    _, g = values(field(SHAPES, "u", backend, precision), [0.0, 0.3, -0.2])
    p = np.array([0.0, 0.3, -0.2])
    want = -(p - [1, 0, 0]) / np.linalg.norm(p - [1, 0, 0])
    assert np.allclose(g[0], want, atol=1e-5)
