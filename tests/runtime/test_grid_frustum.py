"""Frustum-grid gradients (seed section 4.3 + eq. 4.28): world-space gradients of fields sampled
in a frustum grid, checked against the analytic gradient of the stamped closed form, including
the convergence order of the finite differences."""
import numpy as np
import pytest

from vdsl.runtime.grid import Frustum, Grid

CAM = dict(eye=(0.3, -0.2, 4.0), view=(0.1, 0.05, -1.0), up=(0, 1, 0), fov_deg=50.0,
           aspect=1.25, near=1.0, far=7.0)

FIELDS = {
    # f, grad f
    "linear": (lambda p: 0.7 * p[:, 0] - 1.3 * p[:, 1] + 0.4 * p[:, 2] + 2.0,
               lambda p: np.broadcast_to([0.7, -1.3, 0.4], p.shape)),
    "quadratic": (lambda p: p[:, 0] ** 2 + 2 * p[:, 1] * p[:, 2] - p[:, 2],
                  lambda p: np.stack([2 * p[:, 0], 2 * p[:, 2], 2 * p[:, 1] - 1], axis=1)),
}


def _grid(res, field, kind="sparse2"):
    fr = Frustum(**CAM, res=res, dtype=np.float64)
    g = Grid(res, kind, block=4, frustum=fr, dtype=np.float64, background=0.0)
    g.stamp(field, ((-100,) * 3, (100,) * 3))
    return g, fr


def _points(fr, res, margin, n=300, seed=5):
    # the same relative cell positions at every resolution, away from the grid's faces by the
    # stencil (interpolation + differences) so the boundary never enters
    rng = np.random.default_rng(seed)
    t = rng.uniform(0.35, 0.65, size=(n, 3))
    res = np.asarray(res, float)
    assert (t * res > margin).all() and (t * res < res - margin).all()
    return fr.cell_to_world(t * res)


def _max_err(name, res, fd_order, interp):
    f, df = FIELDS[name]
    g, fr = _grid(res, f)
    p = _points(fr, res, margin=fd_order + interp + 1)
    err = np.abs(g.gradient(p, fd_order=fd_order, interp=interp) - df(p)).max()
    g.close()
    return err / np.abs(df(p)).max()


@pytest.mark.parametrize("name", sorted(FIELDS))
@pytest.mark.parametrize("fd_order,interp,rate", [(1, 1, 2), (2, 3, 4)])
def test_frustum_gradient_converges_to_analytic(name, fd_order, interp, rate):
    """Doubling the resolution divides the gradient error by about 2^rate: O(h^2) for central
    differences of the trilinear field (the interpolation errors at c +- 1 cancel to O(h^3)),
    O(h^4) for the fourth-order differences of the cubic-exact (order-3 Lagrange) field."""
    coarse = _max_err(name, (20, 18, 20), fd_order, interp)
    fine = _max_err(name, (40, 36, 40), fd_order, interp)
    assert fine < (1e-5 if rate == 4 else 5e-3)           # relative to max |grad f|
    assert coarse / fine > 2 ** rate * 0.75, (coarse, fine)


def test_frustum_gradient_channels_behind_camera_and_far_points():
    res = (12, 10, 12)
    fr = Frustum(**CAM, res=res)
    g = Grid(res, "dense", channels=4, frustum=fr)
    g.stamp(lambda p: np.stack([p[:, 0], -p[:, 1], 2 * p[:, 2], np.ones(len(p))], axis=1),
            ((-100,) * 3, (100,) * 3))
    p = _points(fr, res, margin=3, n=50)
    gr = g.gradient(p, fd_order=1, interp=1)
    assert gr.shape == (50, 3, 4)
    # d/dx of channel c is the c-th column of diag(1, -1, 2) (channel 3 is constant)
    want = np.zeros((3, 4))
    want[0, 0], want[1, 1], want[2, 2] = 1, -1, 2
    np.testing.assert_allclose(gr, np.broadcast_to(want, gr.shape), atol=0.08)
    # behind the camera (and at the eye) the field is constant: zero gradient
    back = np.array([[0.3, -0.2, 5.0], [0.3, -0.2, 4.0], [3.0, 1.0, 9.0]])
    assert (g.gradient(back) == 0).all()
    # points grazing the eye plane (J ~ 1/s), far away or NaN give finite values
    odd = np.array([[0.3 + 1e-3, -0.2, 4.0 - 1e-30], [1e30, 0, 0], [np.nan, 0, 0],
                    [0.3, -0.2, 4.0 - 1e-6]])
    with np.errstate(invalid="ignore"):
        assert np.isfinite(g.gradient(odd, fd_order=3, interp=2, boundary="clamp")).all()
    g.close()
    # review counterexample: s ~ 1e-38 in front of an eye at the origin made 1/s overflow and
    # u * n[d] = inf * 0 = NaN; such points count as on the eye plane (zero gradient)
    fr0 = Frustum(eye=(0, 0, 0), view=(0, 0, -1), up=(0, 1, 0), fov_deg=50.0, aspect=1.0,
                  near=1.0, far=7.0, res=(8, 8, 8))
    g0 = Grid((8, 8, 8), "dense", frustum=fr0)
    g0.stamp(lambda p: p[:, 0] + p[:, 2], ((-100,) * 3, (100,) * 3))
    # (second review: just above the threshold |x - eye|^2 underflows, 1/dist = inf, and
    # lateral/s overflows; the caps read those NaNs as 0)
    gr0 = g0.gradient(np.array([[10.0, 0, -1e-38], [0, 0, -2e-38], [1e-3, 0, -1e-30],
                                [0, 0, -1e-29], [0, 0, -1e-25], [1e30, 0, -1e-10]]))
    assert np.isfinite(gr0).all()
    g0.close()


def test_frustum_gradient_matches_world_space_differences_of_samples():
    """Independent of the Jacobian: small world-space central differences of the sampled field
    (order 3 is C^0 only at knots, so step well inside one cell) approach the chain-rule value."""
    res = (24, 20, 24)
    f, _ = FIELDS["quadratic"]
    g, fr = _grid(res, f, kind="sparse1")
    p = _points(fr, res, margin=6, n=40)
    gr = g.gradient(p, fd_order=3, interp=3)
    h = 1e-5
    num = np.stack([(g.sample(p + h * e, interp=3) - g.sample(p - h * e, interp=3)) / (2 * h)
                    for e in np.eye(3)], axis=1)
    # both approximate grad f; they differ by the FD truncation of the chain-rule value only
    np.testing.assert_allclose(gr, num, rtol=0, atol=5e-3 * np.abs(num).max())
    g.close()
