"""NPT, INPT and redistance where |grad f| -> 0 and far from the surface (docs/stability.md §2)."""
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ._util import COMBOS, FAST, field, values

MAPS = """
scalar sad = x.x * x.x - x.y * x.y + 0.1
scalar bowl = x.x * x.x + x.y * x.y + x.z * x.z + 1
vector n_sph = npt(sphere(radius=1))
vector i_sph = inpt(sphere(radius=1), threshold=1e-4, iterations=3)
vector n_sad = npt(sad)
vector i_sad = inpt(sad, threshold=1e-4, iterations=3)
vector i_bowl = inpt(bowl, threshold=1e-4, iterations=3)
sdf r_bowl = redistance(bowl, threshold=1e-4, iterations=3)
sdf r_sph = redistance(sphere(radius=1), threshold=1e-4, iterations=3)
"""
NAMES = ["n_sph", "i_sph", "n_sad", "i_sad", "i_bowl", "r_bowl", "r_sph"]

coord = st.one_of(st.just(0.0), st.floats(-1e-6, 1e-6), st.floats(-3, 3),
                  st.sampled_from([1e3, -1e4, 1e5]))


@pytest.mark.parametrize("backend,precision", COMBOS)
@FAST
@given(p=st.tuples(coord, coord, coord))
def test_maps_and_their_jacobians_are_finite(backend, precision, p):
    for name in NAMES:
        v, g = values(field(MAPS, name, backend, precision), p)
        assert np.isfinite(v).all() and np.isfinite(g).all(), (name, p, v, g)


@pytest.mark.parametrize("backend,precision", COMBOS)
def test_critical_points_do_not_move(backend, precision):
    """|grad f|^2 = 0: the sphere's centre (|x| has gradient 0 there), the saddle's origin,
    the bowl's minimum (no surface at all)."""
    for name, p in (("n_sph", [0, 0, 0]), ("i_sph", [0, 0, 0]), ("n_sad", [0, 0, 0.5]),
                    ("i_sad", [0, 0, 0.5]), ("i_bowl", [0, 0, 0])):
        v, g = values(field(MAPS, name, backend, precision), p)
        assert np.allclose(v[0], p), (name, v)
        assert np.isfinite(g).all(), (name, g)


@pytest.mark.parametrize("backend,precision", COMBOS)
def test_redistance_without_a_surface(backend, precision):
    """bowl = |x|^2 + 1 > 0 has no surface: INPT stops at the minimum, redistance is the
    distance to it (with f's sign); finite value and gradient everywhere."""
    f = field(MAPS, "r_bowl", backend, precision)
    pts = np.array([[0, 0, 0], [1, 0, 0], [-1, 0.5, 0], [30, 0, 0]], float)
    v, g = values(f, pts)
    assert np.isfinite(v).all() and np.isfinite(g).all()
    assert np.all(v[:, 0] >= 0)


def test_npt_jacobian_regression_at_critical_points():
    """Found while writing these tests: the Jacobians of npt/inpt at the sphere centre and the
    saddle, and grad(redistance(...)) at the centre and everywhere for a function without a
    surface, were NaN on every backend: select(g2 > 0, f / g2, 0) differentiates the unchosen
    branch as 0 * (f / g2) / g2 = 0/0.  Fixed with a safe divisor (vdsl/lowering/library.py)."""
    for backend, precision in COMBOS:
        for name, p in (("n_sph", [0, 0, 0]), ("i_sad", [0, 0, 0.001]),
                        ("r_bowl", [1, 0, 0]), ("r_sph", [0, 0, 0])):
            _, g = values(field(MAPS, name, backend, precision), p)
            assert np.isfinite(g).all(), (backend, precision, name, g)


@pytest.mark.parametrize("backend,precision", COMBOS)
def test_far_from_the_surface(backend, precision):
    """NPT of a sphere from 1e5 away lands on the sphere (one Newton step is exact for an sdf)."""
    v, _ = values(field(MAPS, "n_sph", backend, precision), [[1e5, 0, 0], [0, -3e4, 4e4]])
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0, atol=0.02 if precision == "float32" else 1e-9)


@pytest.mark.parametrize("backend,precision", COMBOS)
def test_regression_bowl_near_its_minimum_does_not_overflow(backend, precision):
    """Found by hypothesis: inpt of x·x + y·y + z·z + 1 at z = 3.3e-141 took a step of
    |f|/|∇f| ~ 1e140 and its Jacobian overflowed (inf, NaN). Steps beyond 1e6 now stay put."""
    v, g = values(field(MAPS, "i_bowl", backend, precision), (0.0, 0.0, 3.2780217193820653e-141))
    assert np.isfinite(v).all() and np.isfinite(g).all()

