"""Random walks, Levy flights, directed and implicit-function walks against their statistics;
each statistic is also shown to reject an altered walk."""
from __future__ import annotations

import numpy as np
import pytest

from tests.particles._util import children, chi2_ok, guides


def _steps(kids, g, C):
    p = kids["position"].reshape(len(g["position"]), C, 3)
    full = np.concatenate([g["position"][:, None, :], p], axis=1)
    return np.diff(full, axis=1)                       # (G, C, 3): step k = child k - child k-1


def test_cartesian_walk_steps_are_uniform_in_a_cube():
    kids, g, _ = children("count = 200, method = random_walk(step = 0.2)")
    st = _steps(kids, g, 200).reshape(-1, 3) / 0.2
    assert np.all(np.abs(st) < 0.5)
    assert chi2_ok(st + 0.5, 6)
    assert np.isclose(np.mean(np.sum(st ** 2, axis=1)), 0.25, rtol=0.01)   # E|step|^2 = step^2/4
    assert not chi2_ok(np.clip(st + 0.5, 0, 1) ** 1.05, 6)
    # after N steps the mean squared displacement is N step^2 / 4 (independent steps)
    d = kids["position"].reshape(-1, 200, 3)[:, -1] - g["position"]
    assert np.isclose(np.mean(np.sum(d ** 2, axis=1)), 200 * 0.04 / 4, rtol=0.06)


def test_spherical_walk_has_fixed_length_and_isotropic_turns():
    kids, g, _ = children("count = 200, method = random_walk(step = 0.2, spherical = true)")
    st = _steps(kids, g, 200)
    assert np.allclose(np.linalg.norm(st, axis=2), 0.2)
    u = st / 0.2
    cos_turn = np.sum(u[:, 1:] * u[:, :-1], axis=2).ravel()
    assert chi2_ok((cos_turn + 1) / 2, 40)         # uncorrelated: cos(turn) uniform on [-1, 1]
    theta = np.arccos(np.clip(u[..., 2].ravel(), -1, 1))   # the appendix's theta = pi u fails:
    assert not chi2_ok(theta / np.pi, 40)                   # directions are not theta-uniform


@pytest.mark.parametrize("spherical", ["false", "true"])
@pytest.mark.parametrize("mixin", [0.5, 0.9])
def test_correlated_walk_lag_correlation_is_mixin(mixin, spherical):
    C = 400
    kids, g, _ = children(f"count = {C}, method = random_walk(step = 0.1, mixin = {mixin}, "
                          f"spherical = {spherical})")
    w = _steps(kids, g, C)[:, 100:]                # past the start-up transient (mixin^100 ~ 0)
    a, b = w[:, 1:].reshape(-1, 3), w[:, :-1].reshape(-1, 3)
    rho = np.mean(np.sum(a * b, axis=1)) / np.mean(np.sum(a * a, axis=1))
    assert abs(rho - mixin) < 0.01
    # stationary E|w|^2 = mixout^2 E|r|^2 / (1 - mixin^2), mixout = 1 - mixin
    er2 = 0.01 if spherical == "true" else 0.01 / 4
    assert np.isclose(np.mean(np.sum(a * a, axis=1)), (1 - mixin) ** 2 * er2 / (1 - mixin ** 2), rtol=0.02)
    # the mean cosine of the turning angle grows with mixin (smooth paths)
    cosang = np.sum(a * b, axis=1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
    assert np.mean(cosang) > 0.3 if mixin == 0.5 else np.mean(cosang) > 0.8


def test_levy_flight_tail_exponent():
    kids, g, _ = children("count = 200, method = levy_flight(mu = 2.2, min = 0.01)")
    L = np.linalg.norm(_steps(kids, g, 200), axis=2).ravel()
    assert L.min() >= 0.01 * (1 - 1e-12)
    alpha = len(L) / np.sum(np.log(L / 0.01))           # Hill / maximum-likelihood estimate
    assert abs(alpha - 1.2) < 0.01                      # density ~ l^-mu: survival ~ l^-(mu-1)
    # a log-log fit of the survival function over its tail gives the same exponent
    Ls = np.sort(L)[::-1]
    surv = np.arange(1, len(Ls) + 1) / len(Ls)
    sel = (Ls > 0.05) & (surv > 1e-4)
    slope = np.polyfit(np.log(Ls[sel]), np.log(surv[sel]), 1)[0]
    assert abs(-slope - 1.2) < 0.03
    kids2, g2, _ = children("count = 200, method = levy_flight(mu = 2.5, min = 0.01)")
    L2 = np.linalg.norm(_steps(kids2, g2, 200), axis=2).ravel()
    assert abs(len(L2) / np.sum(np.log(L2 / 0.01)) - 1.2) > 0.1     # another mu is told apart


def test_directed_walk_drifts_along_its_direction():
    kids, g, _ = children("count = 200, method = directed_walk(step = 0.1, bias = 0.5)")
    st = _steps(kids, g, 200).reshape(-1, 3)
    m = st.mean(axis=0)
    assert np.allclose(m, [0, 0, 0.05], atol=2e-4)      # bias * step along velocity (0, 0, 1)
    kids, g, _ = children("count = 200, method = directed_walk(step = 0.1, bias = 0.5, "
                          "direction = (1, 0, 0), mixin = 0.8)")
    st = _steps(kids, g, 200)[:, 50:].reshape(-1, 3)
    assert np.allclose(st.mean(axis=0), [0.05, 0, 0], atol=5e-4)


SPHERE = "scalar blob = 1 - dot(x, x) / 4\nsdf ball = sphere(radius = 1.5)"


@pytest.mark.parametrize("field,f", [("blob", lambda p: 1 - np.sum(p * p, 1) / 4),
                                     ("ball", lambda p: 1.5 - np.linalg.norm(p, axis=1))])
def test_surface_walk_stays_on_the_surface(field, f):
    g = guides(200, spread=0.3)
    kids, g, _ = children(f"count = 50, method = surface_walk(field = {field}, step = 0.05, mixin = 0.5)",
                          g, pre=SPHERE)
    p = kids["position"]
    assert np.max(np.abs(f(p))) < 1e-6
    # it walks: consecutive children are apart, and paths wander over the surface
    q = p.reshape(200, 50, 3)
    assert np.median(np.linalg.norm(np.diff(q, axis=1), axis=2)) > 0.01
    assert np.median(np.linalg.norm(q[:, -1] - q[:, 0], axis=1)) > 0.1


def test_surface_walk_without_projection_would_leave_the_surface():
    """The statistic is sensitive: the appendix's walk alone (no projection) is off the surface."""
    from vdsl.particles import methods as M
    g = guides(200, spread=0.3)
    kids, g, prog = children("count = 50, method = surface_walk(field = ball, step = 0.05)", g, pre=SPHERE)
    spec = prog._particle_set("numpy").specs["kids"]
    fields = prog._particle_set("numpy")._fields(spec)
    fields["project"] = lambda p: p
    from vdsl.particles.random import Stream
    rng = Stream(g["id"], np.arange(50, dtype=np.uint64), 0)
    res = M.surface_walk({"step": np.full(200, 0.05), "mixin": np.zeros(200)}, rng, 50, fields, g["position"])
    p = (res["offset"] + g["position"][:, None]).reshape(-1, 3)
    assert np.max(np.abs(1.5 - np.linalg.norm(p, axis=1))) > 1e-3


@pytest.mark.parametrize("outside", [False, True])
def test_fill_walk_stays_inside_or_outside(outside):
    g = guides(300, spread=0.4)
    if outside:
        g["position"] = g["position"] + np.array([3.0, 0, 0])
    flag = "true" if outside else "false"
    kids, g, _ = children(f"count = 100, method = fill_walk(field = blob, step = 0.2, mixin = 0.5, "
                          f"outside = {flag})", g, pre=SPHERE)
    fv = 1 - np.sum(kids["position"] ** 2, 1) / 4
    assert np.all(fv < 0) if outside else np.all(fv > 0)
    spread = np.linalg.norm(kids["position"].reshape(300, 100, 3)[:, -1] - g["position"], axis=1)
    assert np.median(spread) > 0.3                    # it does move


def test_implicit_fill_is_uniform_in_the_region():
    g = guides(500, spread=0.0)
    kids, g, _ = children("count = 200, method = implicit_fill(field = half, radius = 1)", g,
                          pre="scalar half = -x.z")
    p = kids["position"]
    assert np.all(p[:, 2] < 0) and np.all(np.linalg.norm(p, axis=1) <= 1)
    r = np.linalg.norm(p, axis=1)
    assert chi2_ok(r ** 3, 30)
    assert chi2_ok((p[:, 2] / r + 1), 30)             # cos(theta) uniform on [-1, 0)
    assert not chi2_ok(r ** 2.8, 30)
