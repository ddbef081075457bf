"""Uniform fills, spheres, cauliflowers and curves against their defining statistics.

Each test also feeds the same statistic a deliberately altered sample (the appendix's literal
code where it differs, or a small distortion) and asserts that it fails, so the statistic is
shown to detect the alteration."""
from __future__ import annotations

import numpy as np

from tests.particles._util import children, chi2_ok, offsets


def test_box_fill_is_uniform_in_the_box():
    kids, g, _ = children("count = 100, method = box_fill(size = (radius, 1.5 * radius, 2 * radius))")
    d = offsets(kids, g) / np.array([1.0, 1.5, 2.0])
    assert np.all(np.abs(d) < 0.5)
    assert chi2_ok(d + 0.5, 5)
    assert not chi2_ok(np.clip((d + 0.5) ** 1.05, 0, 1), 5)      # a slight distortion is caught


def _sphere_stats(d, R):
    r = np.linalg.norm(d, axis=1)
    cos_t = d[:, 2] / r
    return r, cos_t


def test_sphere_fill_is_uniform_in_the_ball():
    kids, g, _ = children("count = 100, method = sphere_fill(radius = 2 * radius)")
    r, cos_t = _sphere_stats(offsets(kids, g), 2.0)
    assert r.max() <= 2.0
    assert chi2_ok((r / 2.0) ** 3, 40)            # P(r < s) = (s/R)^3: density ~ r^2
    assert chi2_ok((cos_t + 1) / 2, 40)           # isotropic directions
    # the appendix's code: theta = pi u (poles crowded), r = R u (centre crowded)
    rng = np.random.default_rng(0)
    th, u = np.pi * rng.random(len(r)), rng.random(len(r))
    assert not chi2_ok(u ** 3, 40)
    assert not chi2_ok((np.cos(th) + 1) / 2, 40)


def test_first_child_example_puts_children_on_the_surface_not_inside():
    """The prose says the children "fit inside" the guide; the code normalises d, so every child
    centre lies on the guide's surface and its sphere pokes out by childradius. sphere_surface
    is that code; sphere_fill with radius - childradius is the prose (docs/particles.md)."""
    line = ("count = 100, method = sphere_surface(radius = radius), "
            "radius = 0.3 * radius / pow(count, 1/3)")
    kids, g, _ = children(line)
    d = np.linalg.norm(offsets(kids, g), axis=1)
    assert np.allclose(d, 1.0, rtol=0, atol=1e-12)
    assert np.allclose(kids["radius"], 0.3 / 100 ** (1 / 3))
    assert np.all(d + kids["radius"] > 1.0)            # not inside
    line = ("count = 100, method = sphere_fill(radius = radius - 0.3 * radius / pow(count, 1/3)), "
            "radius = 0.3 * radius / pow(count, 1/3)")
    kids, g, _ = children(line)
    d = np.linalg.norm(offsets(kids, g), axis=1)
    assert np.all(d + kids["radius"] <= 1.0 + 1e-12)   # inside


def test_cauliflower_places_bumps_on_their_parents():
    kids, g, _ = children("method = cauliflower(clumps = 4, levels = 3, scale = 0.5)", )
    per = 4 + 16 + 64
    assert len(kids["position"]) == len(g["position"]) * per
    d = offsets(kids, g).reshape(-1, per, 3)
    rad = kids["radius"].reshape(-1, per)
    assert np.allclose(rad[:, :4], 0.5) and np.allclose(rad[:, 4:20], 0.25) and np.allclose(rad[:, 20:], 0.125)
    # level 1 on the guide's sphere (radius 1), level k on its parent's sphere (radius 0.5^(k-1))
    assert np.allclose(np.linalg.norm(d[:, :4], axis=2), 1.0)
    parent2 = np.repeat(d[:, :4], 4, axis=1)
    assert np.allclose(np.linalg.norm(d[:, 4:20] - parent2, axis=2), 0.5)
    parent3 = np.repeat(d[:, 4:20], 4, axis=1)
    assert np.allclose(np.linalg.norm(d[:, 20:] - parent3, axis=2), 0.25)
    u = (d[:, :4] / 1.0)[..., 2].ravel()
    assert chi2_ok((u + 1) / 2, 20)


def _curvature_torsion(p, h):
    d1 = (p[2:] - p[:-2]) / (2 * h)
    d2 = (p[2:] - 2 * p[1:-1] + p[:-2]) / h ** 2
    d3 = (p[4:] - 2 * p[3:-1] + 2 * p[1:-3] - p[:-4]) / (2 * h ** 3)
    c = np.cross(d1, d2)
    kappa = np.linalg.norm(c, axis=1) / np.linalg.norm(d1, axis=1) ** 3
    tau = np.sum(c[1:-1] * d3, axis=1) / np.sum(c[1:-1] ** 2, axis=1)
    return kappa, tau


def test_curve_has_the_given_curvature_and_torsion():
    g = {"position": np.array([[0.3, -1.0, 2.0], [0.0, 0.0, 0.0]]), "radius": np.ones(2),
         "velocity": np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 2.0]])}
    kids, g, _ = children("count = 2000, method = curve(length = 20, curvature = 0.8, helicity = 0.5, "
                          "tangent = velocity, normal = (0, 0, 1))", g)
    p = kids["position"].reshape(2, 2000, 3)
    h = 20 / 2000
    for k in range(2):
        assert np.allclose(p[k, 0], g["position"][k])
        steps = np.linalg.norm(np.diff(p[k], axis=0), axis=1)
        assert np.allclose(steps, h, rtol=1e-4)                     # even in arc length
        kappa, tau = _curvature_torsion(p[k], h)
        assert np.allclose(kappa, 0.8, rtol=1e-4)
        assert np.allclose(tau, 0.4, rtol=1e-3)
        t0 = (p[k, 1] - p[k, 0]) / h
        v = g["velocity"][k] / np.linalg.norm(g["velocity"][k])
        assert np.allclose(t0, v, atol=1e-2)
    assert np.allclose(kids["arclength"].reshape(2, -1)[0], np.arange(2000) * h)


def test_the_appendix_curve_formula_has_another_curvature():
    """Why curve() uses the Frenet solution: the appendix's ComputeSpaceCurvePosition is a unit
    speed helix whose curvature is curvature/sqrt(1 + helicity^2), not `curvature` (its
    parameter is the total turning rate sqrt(kappa^2 + tau^2)); the statistic above rejects it."""
    kappa0, hel = 0.8, 0.5
    T, N, B = np.eye(3)
    hh = 1 / np.sqrt(1 + hel ** 2)
    G = (hel * B - T) * hh
    s = np.arange(2000) * 0.01
    th = (s * kappa0)[:, None]
    pos = (T * th - N * np.cos(th) * hh + G * (th - np.sin(th)) * hh) / kappa0
    kappa, tau = _curvature_torsion(pos, 0.01)
    assert np.allclose(kappa, kappa0 * hh, rtol=1e-4) and np.allclose(tau, hel * kappa0 * hh, rtol=1e-3)
    assert not np.allclose(kappa, kappa0, rtol=1e-2)
