"""Ray-box robustness, the segment iteration (corrected seed algorithms 1-2), the camera and
the phase functions of the marcher, through the C host library."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vdsl.runtime import march as M

from . import _march_helpers as H
from ._march_helpers import interval_union, pixel_rays

INF = float("inf")
BOX = ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))


# ---------------------------------------------------------------------------------------------
# ray - box
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("o, d, expect", [
    ((0.5, 0.5, 2.0), (0.0, 0.0, -1.0), (1.0, 2.0)),          # axis-parallel hit
    ((1.5, 0.5, 2.0), (0.0, 0.0, -1.0), None),                # axis-parallel miss
    ((0.5, 0.5, 2.0), (-0.0, 0.0, -1.0), (1.0, 2.0)),         # -0 component
    ((0.5, 0.5, 2.0), (0.0, -0.0, -1.0), (1.0, 2.0)),
    ((0.0, 0.5, 2.0), (-0.0, 0.0, -1.0), (1.0, 2.0)),         # grazing the face x = 0, -0
    ((0.0, 0.5, 2.0), (0.0, 0.0, -1.0), (1.0, 2.0)),          # grazing the face x = 0, +0
    ((1.0, 0.5, 2.0), (-0.0, 0.0, -1.0), (1.0, 2.0)),         # grazing the face x = 1
    ((1.0000001, 0.5, 2.0), (0.0, 0.0, -1.0), None),          # just outside
    ((0.0, 0.0, 2.0), (0.0, 0.0, -1.0), (1.0, 2.0)),          # along an edge
    ((1.0, 1.0, 2.0), (-0.0, -0.0, -1.0), (1.0, 2.0)),        # along the opposite edge
    ((0.5, 0.5, 0.5), (1.0, 0.0, 0.0), (-0.5, 0.5)),          # starting inside
    ((0.5, 0.5, 0.5), (0.0, 0.0, -1.0), (-0.5, 0.5)),
    ((0.5, 0.5, 3.0), (0.0, 0.0, 1.0), (-3.0, -2.0)),         # box behind (callers clip)
    ((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0), (1.0, 2.0)),        # through two corners
    ((2.0, 0.0, 1.0), (-1.0, 1.0, 0.0), (1.0, 1.0)),          # touching only the corner (1,1,1)
])
def test_ray_box_cases(o, d, expect):
    d = np.asarray(d, float)
    n = np.linalg.norm(d)
    du = tuple(d / n) if n else tuple(d)
    got = H.ray_box(*BOX, o, du)
    if expect is None:
        assert got is None
    else:
        assert got is not None
        assert got[0] == pytest.approx(expect[0] * n, abs=1e-6)
        assert got[1] == pytest.approx(expect[1] * n, abs=1e-6)
        assert got[0] <= got[1]


def test_ray_box_degenerate_boxes():
    assert H.ray_box((1, 0, 0), (0, 1, 1), (0.5, 0.5, 2), (0, 0, -1)) is None      # empty box
    assert H.ray_box((float("nan"), 0, 0), (1, 1, 1), (0.5, 0.5, 2), (0, 0, -1)) is None
    got = H.ray_box((-INF, -INF, -1), (INF, INF, 1), (0.3, 0.2, 5), (0, 0, -1))    # infinite slab
    assert got == (4.0, 6.0)
    got = H.ray_box((-INF, -INF, -INF), (INF, INF, INF), (0, 0, 0), (0.6, 0.0, -0.8))
    assert got == (-INF, INF)
    flat = H.ray_box((0, 0, 0.5), (1, 1, 0.5), (0.5, 0.5, 2), (0, 0, -1))            # zero thickness
    assert flat == (1.5, 1.5)


def _ref_ray_box(lo, hi, o, d):
    lo, hi, o, d = (np.asarray(a, float) for a in (lo, hi, o, d))
    a, b = -INF, INF
    for k in range(3):
        if d[k] == 0:
            if o[k] < lo[k] or o[k] > hi[k]:
                return None
        else:
            t0, t1 = sorted(((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]))
            a, b = max(a, t0), min(b, t1)
    return (a, b) if a <= b else None


coord = st.integers(-4, 4).map(float)
box_st = st.tuples(coord, coord, coord, coord, coord, coord).map(
    lambda c: (tuple(min(c[i], c[i + 3]) for i in range(3)), tuple(max(c[i], c[i + 3]) for i in range(3))))
comp = st.one_of(st.sampled_from([-1.0, -0.0, 0.0, 1.0, 0.5, -0.5]),
                 st.floats(-1, 1, allow_nan=False, width=32))
origin_st = st.tuples(*(st.one_of(coord, st.floats(-6, 6, width=32)) for _ in range(3)))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(box=box_st, o=origin_st, d=st.tuples(comp, comp, comp))
def test_ray_box_matches_reference(box, o, d):
    if not any(d):
        d = (0.0, 0.0, -1.0)
    got = H.ray_box(box[0], box[1], o, d)
    ref = _ref_ray_box(box[0], box[1], o, d)
    if ref is None or got is None:
        # only a float32 rounding at a touching configuration may disagree
        if (ref is None) != (got is None):
            other = ref or got
            assert other[1] - other[0] <= 1e-5 * max(1.0, abs(other[0]))
        return
    # the marcher is float32: a parameter beyond its range (a subnormal direction component)
    # is +-inf there
    with np.errstate(over="ignore"):
        ref = tuple(float(np.float32(t)) for t in ref)
    assert got[0] == pytest.approx(ref[0], rel=1e-5, abs=1e-5)
    assert got[1] == pytest.approx(ref[1], rel=1e-5, abs=1e-5)


# ---------------------------------------------------------------------------------------------
# segments = exactly the union of the box intervals, for any order / nesting / touching
# ---------------------------------------------------------------------------------------------
def _positive(segs):
    return [(a, b) for a, b in segs if b > a]


def _check_union(boxes, o, d, t_lo=0.0, t_hi=INF):
    segs = H.segments(boxes, o, d, t_lo, t_hi)
    assert len(segs) <= 2 * len(boxes) + 1      # terminates with a bounded number of segments
    ivs = []
    for lo, hi in boxes:
        r = H.ray_box(lo, hi, o, d)
        if r is not None:
            a, b = max(r[0], t_lo), min(r[1], t_hi)
            if a <= b:
                ivs.append((a, b))
    ref = interval_union(ivs)
    assert _positive(segs) == _positive(ref)
    for (a0, b0), (a1, b1) in zip(segs, segs[1:]):   # strictly increasing, disjoint
        assert b0 < a1 or (b0 <= a1 and a1 == b1) or (a0 == b0 and b0 <= a1)
    return segs


def test_seed_algorithm2_counterexamples():
    o, d = (0.5, 0.5, 10.0), (0.0, 0.0, -1.0)
    z = lambda a, b: ((0, 0, 10 - b), (1, 1, 10 - a))   # a box covering t in [a, b]
    # nested: the seed sets tmax <- t1 of the inner box, cutting the outer one short
    assert _check_union([z(1, 9), z(2, 3)], o, d) == [(1.0, 9.0)]
    # a closer box that contains the current one: the seed keeps the old (shorter) tmax
    assert _check_union([z(2, 3), z(1, 9)], o, d) == [(1.0, 9.0)]
    # one pass is order dependent: [0,1], [2,3], [0.5,2.5] is one segment [0,3]
    assert _check_union([z(1, 2), z(3, 4), z(1.5, 3.5)], o, d) == [(1.0, 4.0)]
    # touching boxes: one segment; advancing to tmax does not find a zero-length repeat
    assert _check_union([z(1, 2), z(2, 3)], o, d) == [(1.0, 3.0)]
    # separated boxes: two segments in order, whatever the list order
    assert _check_union([z(5, 6), z(1, 2)], o, d) == [(1.0, 2.0), (5.0, 6.0)]
    # ray starting inside a box, and near/far clipping
    assert _check_union([z(1, 9)], o, d, t_lo=4.0, t_hi=7.0) == [(4.0, 7.0)]
    assert _check_union([z(1, 2), z(5, 6)], o, d, t_lo=2.0) == [(5.0, 6.0)]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(boxes=st.lists(box_st, min_size=1, max_size=10), o=origin_st, d=st.tuples(comp, comp, comp),
       t_lo=st.sampled_from([0.0, 0.5, 2.0]))
def test_segments_are_the_union(boxes, o, d, t_lo):
    d = np.asarray(d, float)
    if not np.any(d):
        d = np.array([0.0, 0.0, -1.0])
    n = np.linalg.norm(d)
    du = tuple(np.float32(d / n).tolist())
    du = tuple(c if dc != 0 else dc for c, dc in zip(du, d))   # keep the signed zeros
    _check_union(boxes, o, du, t_lo=t_lo)


# ---------------------------------------------------------------------------------------------
# camera
# ---------------------------------------------------------------------------------------------
def test_camera_rays_match_eqs_335_337():
    cam = M.Camera(eye=(1, 2, 3), look_at=(0.5, 0, -1), up=(0.2, 1, 0), fov=math.radians(50),
                   aspect=1.5)
    w, h = 7, 5
    eye, dirs = pixel_rays(cam, w, h)
    for j in range(h):
        for i in range(w):
            got = H.camera_ray(cam, w, h, i + 0.5, j + 0.5)
            assert np.allclose(got, dirs[j, i], atol=2e-6)


def test_camera_orientation_contract():
    cam = M.Camera(eye=(0, 0, 0), direction=(0, 0, -1), up=(0, 1, 0), fov=math.radians(60))
    right = H.camera_ray(cam, 10, 10, 9.5, 5.0)
    top = H.camera_ray(cam, 10, 10, 5.0, 0.5)
    assert right[0] > 0.3 and abs(right[1]) < 1e-6          # right side of the image sees +x
    assert top[1] > 0.3 and abs(top[0]) < 1e-6              # top row sees +y
    centre = H.camera_ray(cam, 10, 10, 5.0, 5.0)
    assert np.allclose(centre, (0, 0, -1), atol=1e-7)
    # horizontal fov: the left/right image edges are at +-fov/2
    edge = H.camera_ray(cam, 10, 10, 10.0, 5.0)
    assert math.degrees(math.atan2(edge[0], -edge[2])) == pytest.approx(30.0, abs=1e-4)


# ---------------------------------------------------------------------------------------------
# phase functions: normalised over the sphere, forward convention
# ---------------------------------------------------------------------------------------------
def _sphere_integral(kind, *params):
    # theta on a log grid near 0 (FF is singular there, HG strongly peaked), uniform after
    u = np.linspace(math.log(1e-12), math.log(0.05), 40001)
    th1 = np.exp(u)
    th2 = np.linspace(0.05, math.pi, 40001)
    f1 = H.phase(kind, np.cos(th1), *params) * 2 * math.pi * np.sin(th1) * th1
    f2 = H.phase(kind, np.cos(th2), *params) * 2 * math.pi * np.sin(th2)
    # cos(th) of tiny th rounds to 1: evaluate there via the (1 - cos) the function sees
    return np.trapezoid(f1, u) + np.trapezoid(f2, th2)


@pytest.mark.parametrize("kind, params", [
    ("isotropic", ()), ("hg", (0.0,)), ("hg", (0.5,)), ("hg", (-0.3,)), ("hg", (0.8,)),
    ("hg", (-0.8,)), ("ff", (3.5, 1.05)), ("ff", (4.0, 1.1)), ("ff", (4.5, 1.2)),
    ("ff", (3.8, 1.15)), ("ff", (4.2, 1.5)),
])
def test_phase_normalised(kind, params):
    if kind == "ff":
        # integrate in log(s2), s2 = sin^2(theta/2) = (1 - cos)/2, dOmega = 4 pi ds2.  Below
        # s2 = S = 1e-12 (where a double cos no longer resolves s2 well) the mass is the
        # analytic integral of the leading term -nu / (4 pi k^nu s2^(1+nu)): (k S)^(-nu).
        S = 1e-12
        s2 = np.exp(np.linspace(math.log(S), 0.0, 200001))
        f = H.phase(kind, 1 - 2 * s2, *params)
        mu, n = params
        nu, k = (3 - mu) / 2, 4 / (3 * (n - 1) ** 2)
        total = np.trapezoid(f * 4 * math.pi * s2, np.log(s2)) + (k * S) ** (-nu)
    else:
        total = _sphere_integral(kind, *params)
    assert total == pytest.approx(1.0, abs=1e-3)


def test_phase_values_and_convention():
    c = np.array([1.0, 0.0, -1.0])
    hg = H.phase("hg", c, 0.6)
    assert hg[0] > hg[1] > hg[2]                    # g > 0: peaked at cos = 1 (forward)
    ref = (1 - 0.36) / (4 * math.pi * (1 + 0.36 - 1.2 * c) ** 1.5)
    assert np.allclose(hg, ref, rtol=1e-5)
    assert np.allclose(H.phase("isotropic", c), 1 / (4 * math.pi))
    ff = H.phase("ff", np.linspace(-1, 1, 20001), 4.0, 1.1)
    assert np.all(np.isfinite(ff)) and np.all(ff > 0)
    # FF smooth across delta = 1 (removable 0/0 of the bracket): no spike
    k = 4 / (3 * 0.1 ** 2)
    s2 = 1 / k
    cs = 1 - 2 * (s2 + np.linspace(-1e-3, 1e-3, 2001) * s2)
    v = H.phase("ff", cs, 4.0, 1.1)
    assert np.all(np.isfinite(v))
    assert np.max(np.abs(np.diff(v))) < 1e-3 * np.max(v)
    # FF against the seed's formula 3.9 (direct, double) away from the singular points
    th = np.linspace(0.01, math.pi, 500)
    mu, n = 4.0, 1.1
    nu = (3 - mu) / 2
    d = 4 / (3 * (n - 1) ** 2) * np.sin(th / 2) ** 2
    d180 = 4 / (3 * (n - 1) ** 2)
    seed = (1 / (4 * math.pi * (1 - d) ** 2 * d ** nu) * (nu * (1 - d) - (1 - d ** nu)
            + (d * (1 - d ** nu) - nu * (1 - d)) / np.sin(th / 2) ** 2)
            + (1 - d180 ** nu) / (16 * math.pi * (d180 - 1) * d180 ** nu) * (3 * np.cos(th) ** 2 - 1))
    ok = np.abs(d - 1) > 1e-2
    assert np.allclose(H.phase("ff", np.cos(th), mu, n)[ok], seed[ok], rtol=1e-4)
