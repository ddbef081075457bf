"""The meepzoid(...) form end to end (C and NumPy backends) and its bad inputs, which must
give FILE:LINE:COL errors."""
from __future__ import annotations

import numpy as np
import pytest

from vdsl.api.program import loads
from vdsl.core.errors import VolError
from vdsl.runtime import meepzoid as mz

W0 = np.array([0.3, -0.2, 0.5])
SRC = """
vector W = (0.3, -0.2, 0.5)
vector X = meepzoid(omega = W, grid = dense(voxel = 0.125), bounds = aabb((-1, -1, -1), (1, 1, 1)),
                    translate = (0.1, 0, -0.1), solver = {solver}, tolerance = 1e-10)
sdf ball = sphere(radius = 0.7)
scalar f = ball(X)
"""


@pytest.mark.parametrize("solver", ["least_squares", "iterate"])
@pytest.mark.parametrize("backend,precision", [("numpy", "float64"), ("c", "float32")])
def test_form_gives_the_rigid_map_and_an_sdf(solver, backend, precision):
    p = loads(SRC.format(solver=solver))
    pts = np.random.default_rng(1).uniform(-0.8, 0.8, size=(300, 3))
    want = pts @ mz.rodrigues(W0).T + np.array([0.1, 0.0, -0.1])   # box centre 0
    X = p.field("X", backend, precision)(pts)
    assert np.abs(X - want).max() < 2e-6
    f = p.field("f", backend, precision)
    assert np.abs(f(pts).ravel() - (0.7 - np.linalg.norm(want, axis=1))).max() < 2e-6
    # the gradient goes through the grids' finite differences: a unit vector for a rigid map
    g = f.grad(pts)
    assert np.abs(np.linalg.norm(g, axis=1) - 1.0).max() < 1e-5


def test_varying_omega_backends_agree():
    src = """
scalar n1 = fractal(perlin(seed = 2), octaves = 2)
scalar n2 = fractal(perlin(seed = 5), octaves = 2)
vector W = 0.3 * (n1, n2, 0)
vector X = meepzoid(omega = W, grid = dense(voxel = 0.1), bounds = aabb((-1, -1, -1), (1, 1, 1)))
sdf ball = sphere(radius = 0.6)
scalar f = ball(X)
"""
    p = loads(src)
    pts = np.random.default_rng(2).uniform(-0.9, 0.9, size=(200, 3))
    a = p.field("f", "numpy", "float64")
    b = p.field("f", "c", "float32")
    assert np.abs(a(pts) - b(pts)).max() < 1e-5
    assert np.abs(a.grad(pts) - b.grad(pts)).max() < 1e-3


def _error(src):
    with pytest.raises(VolError) as exc:
        p = loads(src, name="bad.vol")
        p.field("X", "numpy", "float64")(np.zeros((1, 3)))
    return str(exc.value)


BOX = "bounds = aabb((-1, -1, -1), (1, 1, 1))"


def test_scalar_omega_is_an_error():
    msg = _error(f"scalar W = 0.5\nvector X = meepzoid(omega = W, grid = dense(voxel = 0.1), {BOX})\n")
    assert msg.startswith("bad.vol:2:") and "omega" in msg and "vector" in msg


def test_missing_bounds_is_an_error():
    msg = _error("vector W = (0, 0, 1)\nvector X = meepzoid(omega = W, grid = dense(voxel = 0.1))\n")
    assert msg.startswith("bad.vol:2:") and "bounds" in msg


def test_voxel_too_small_for_memory_is_an_error():
    msg = _error(f"vector W = (0, 0, 1)\nvector X = meepzoid(omega = W, grid = dense(voxel = 1e-5), {BOX})\n")
    assert msg.startswith("bad.vol:2:") and "voxel" in msg and "GiB" in msg


def test_sparse_grid_and_j_above_order_are_errors():
    msg = _error(f"vector W = (0, 0, 1)\nvector X = meepzoid(omega = W, grid = sparse(voxel = 0.1), {BOX})\n")
    assert msg.startswith("bad.vol:2:") and "dense" in msg
    msg = _error(f"vector W = (0, 0, 1)\nvector X = meepzoid(omega = W, {BOX}, solver = iterate, J = 2)\n")
    assert msg.startswith("bad.vol:2:") and "J" in msg


def test_grid_too_small_for_order_is_an_error():
    msg = _error("vector W = (0, 0, 1)\nvector X = meepzoid(omega = W, grid = dense(voxel = 0.5), "
                 "bounds = aabb((-1, -1, -1), (1, 1, 1)), solver = iterate, fd_order = 3)\n")
    assert msg.startswith("bad.vol:2:") and "too small" in msg


def test_diverging_iteration_is_an_error():
    # eq. 11.20 with J = fd_order = 2 grows about 40x a sweep (docs/meepzoids.md)
    msg = _error("vector W = (0.1, 0, 0.2)\nvector X = meepzoid(omega = W, grid = dense(voxel = 0.2), "
                 "bounds = aabb((-1, -1, -1), (1, 1, 1)), solver = iterate, fd_order = 2, J = 2, "
                 "iterations = 400)\n")
    assert msg.startswith("bad.vol:2:") and "diverged" in msg
