"""The marcher on hard cases: optically thick and thin segments, degenerate rays and cameras,
phase functions at their limits, lights inside the volume, far coordinates
(docs/stability.md §4-§6)."""
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vdsl.model.values import Phase, Shadow
from vdsl.runtime import march as M

from ..runtime import _march_helpers as H
from ..runtime._march_helpers import const_emission, prelude
from ._util import FAST

UNIT = M.AABB((-1, -1, -1), (1, 1, 1))
CAM = M.Camera(eye=(0, 0, 4), look_at=(0, 0, 0), fov=math.radians(20))
_scenes = {}


def scene(dens, **kw):
    key = (dens, tuple(sorted(kw.items())))
    if key not in _scenes:
        _scenes[key] = M.compile_scene(prelude(dens, **kw), "c")
    return _scenes[key]


def _clean(img):
    assert np.isfinite(img.rgba).all()
    assert img.stats.nonfinite_count == 0


@pytest.mark.parametrize("mode", [0, 1, 2])
@pytest.mark.parametrize("kappa", [1e-12, 1e-9, 1e-7])
def test_optically_thin_uses_expm1(mode, kappa):
    """tau per step ~ kappa * 0.01: 1 - exp(-tau) would be 0 or a few ulps in float32;
    -expm1(-tau) keeps alpha = 1 - exp(-kappa * chord) to float relative precision."""
    sc = scene("return 1.0f;", emission=const_emission(1.0, 1.0, 1.0), transmittance=mode)
    img = sc.render(CAM, [UNIT], [], M.RenderSettings(width=3, height=3, step=0.01, kappa=kappa))
    _clean(img)
    a = float(img.rgba[1, 1, 3])        # centre ray: chord 2
    assert a == pytest.approx(-math.expm1(-2 * kappa), rel=1e-4)
    assert float(img.rgba[1, 1, 0]) == pytest.approx(a, rel=1e-4)   # L = c (1 - T)


@pytest.mark.parametrize("mode", [0, 1, 2])
@pytest.mark.parametrize("kappa", [1e3, 1e8, 1e30])
def test_optically_thick_underflow(mode, kappa):
    """kappa rho ds >> 1: exp(-tau) underflows to 0; alpha = 1, colour = c, nothing NaN."""
    sc = scene("return 1.0f;", emission=const_emission(0.5, 0.25, 1.0), transmittance=mode,
               lights=1, color="out[0] = out[1] = out[2] = 1;")
    img = sc.render(CAM, [UNIT], [M.Light((3, 3, 3), (1, 1, 1), Shadow("march"))],
                    M.RenderSettings(width=3, height=3, step=0.01, kappa=kappa, threshold=0))
    _clean(img)
    assert float(img.rgba[1, 1, 3]) == 1.0
    assert np.all(img.rgba[1, 1, :3] >= 0.25)


def _slab(lo, hi, o, d):
    t0, t1 = -math.inf, math.inf
    for k in range(3):
        if d[k] == 0:
            if not (lo[k] <= o[k] <= hi[k]):
                return None
        else:
            a, b = sorted(((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]))
            t0, t1 = max(t0, a), min(t1, b)
    return (t0, t1) if t0 <= t1 else None


edge = st.sampled_from([-1.0, 0.0, 1.0, -0.0])
comp = st.one_of(edge, st.integers(-3, 3).map(float))


@FAST
@given(o=st.tuples(comp, comp, comp), d=st.tuples(edge, edge, edge))
def test_ray_box_faces_edges_corners_inside(o, d):
    """Rays along face planes, edges and through corners, starting inside or on the box,
    with +-0 direction components: the C slab test equals the exact one, never NaN."""
    if not any(d):
        return
    got = H.ray_box((-1, -1, -1), (1, 1, 1), o, d)
    want = _slab((-1, -1, -1), (1, 1, 1), o, d)
    assert (got is None) == (want is None), (o, d, got, want)
    if got is not None:
        assert all(math.isfinite(t) or abs(t) == math.inf for t in got)
        assert got == pytest.approx(want)


def test_grazing_and_face_plane_renders_are_finite():
    """A camera in the plane of a face (x = 1) looking along it, and one through an edge."""
    sc = scene("return 1.0f;", emission=const_emission(1.0, 1.0, 1.0))
    for eye, at in (((1, 0, 4), (1, 0, 0)), ((1, 1, 4), (1, 1, 0)), ((0, 0, 0.5), (0, 0, -1))):
        img = sc.render(M.Camera(eye=eye, look_at=at, fov=math.radians(30)), [UNIT], [],
                        M.RenderSettings(width=9, height=9, step=0.05, kappa=1))
        _clean(img)


def test_up_parallel_to_view_and_degenerate_ranges():
    sc = scene("return 1.0f;", emission=const_emission(1.0, 1.0, 1.0))
    s = M.RenderSettings(width=5, height=4, step=0.05, kappa=1)
    # the Python API picks a perpendicular up (vdsl_prepare_params); the checker refuses it
    img = sc.render(M.Camera(eye=(0, 0, 4), look_at=(0, 0, 0), up=(0, 0, 1)), [UNIT], [], s)
    _clean(img)
    assert img.rgba[..., 3].max() > 0
    # near >= far: nothing to march, an empty image (the checker refuses far <= near)
    for near, far in ((5.0, 5.0), (6.0, 2.0)):
        img = sc.render(M.Camera(eye=(0, 0, 4), look_at=(0, 0, 0), near=near, far=far), [UNIT], [], s)
        _clean(img)
        assert np.all(img.rgba == 0)
    # zero area: a clear error, never a crash
    for w, h in ((0, 4), (4, 0), (-1, 3)):
        with pytest.raises(ValueError, match="positive"):
            sc.render(CAM, [UNIT], [], M.RenderSettings(width=w, height=h))


@pytest.mark.parametrize("g", [0.999, 0.9999999, 0.99999999, 1 - 1e-12])
def test_hg_near_one_is_finite(g):
    c = np.concatenate([np.linspace(-1, 1, 101), [1 - 1e-7, -1 + 1e-7]])
    for sign in (1, -1):
        p = H.phase("hg", c, sign * g)
        assert np.isfinite(p).all() and np.all(p > 0), (g, p)


def test_hg_regression_g_rounds_to_one():
    """Found while writing these tests: g = 0.99999999 passes the check |g| < 1 but is 1.0 in the
    float parameter block; (3.8) gave NaN at cos = 1 and 0 elsewhere, and g = 0.9999999 gave
    +inf at cos = 1 (1 + g^2 - 2g cancels).  Fixed in runtime_c/march.c (clamped g,
    cancellation-free denominator)."""
    assert np.isfinite(H.phase("hg", np.array([1.0, 0.0, -1.0]), 0.99999999)).all()
    g = 0.999
    assert H.phase("hg", np.array([1.0]), g)[0] == pytest.approx((1 + g) / (4 * math.pi * (1 - g) ** 2), rel=1e-3)


def test_hg_g_equal_one_is_refused():
    with pytest.raises(ValueError):
        M.make_params(CAM, [UNIT], [], M.RenderSettings(phase=Phase("hg", g=1.0)))
    import vdsl
    from vdsl.core.errors import VolError
    with pytest.raises(VolError, match=r"\(-1, 1\)"):
        vdsl.loads("render { phase = hg(-1) }")


@pytest.mark.parametrize("mu,n", [(3.0001, 1.0001), (4.0, 1.1), (4.9999, 1.5), (3.5, 1.05)])
def test_ff_small_angle_and_backward(mu, n):
    c = np.array([1.0, 1 - 1e-15, 1 - 1e-9, 0.5, 0.0, -1 + 1e-12, -1.0])
    p = H.phase("ff", c, mu, n)
    assert np.isfinite(p).all() and np.all(p > 0)
    assert p[0] < 3e38                        # Theta = 0 is clamped (s^2 >= 1e-30), float-finite
    assert p[-1] == pytest.approx(p[-2], rel=1e-6)   # Theta = pi is regular


@pytest.mark.parametrize("shadow", ["march", "dsm"])
def test_light_inside_and_behind_on_the_line_of_sight(shadow):
    sc = scene("return 1.0f;", lights=1, phase=1, color="out[0] = out[1] = out[2] = 1;")
    s = M.RenderSettings(width=7, height=7, step=0.05, kappa=2, phase=Phase("hg", g=0.9))
    # inside: at the centre, which is also a DSM vertex (voxel 0.25) and on the centre ray
    for pos in ((0, 0, 0), (0, 0, -3), (0, 0, 1)):
        img = sc.render(CAM, [UNIT], [M.Light(pos, (5, 5, 5), Shadow(shadow, 0.25))], s)
        _clean(img)
        assert img.stats.nan_count == 0


@pytest.mark.parametrize("D", [1e4, 1e5, 1e6])
def test_camera_far_from_the_volume(D):
    """A camera at distance D looking at a unit ball near the origin (narrow fov): float32
    must match float64.  Before the local ray frame (runtime_c/march.c) t ~ D carried
    ulp(D) = 0.06 at 1e6 into every sample position: alpha was off by 0.07."""
    dens = "VDSL_REAL r2 = x*x + y*y + z*z; return r2 < 1 ? 1 - r2 : 0;"
    off = np.array([2.0, 1.5, 3.0])
    off = off / np.linalg.norm(off) * (D + 4)
    cam = M.Camera(eye=tuple(off), look_at=(0, 0, 0), fov=2 * math.atan(1.5 / (D + 4)), far=2 * D)
    s = M.RenderSettings(width=12, height=12, step=0.01, kappa=1)
    out = {}
    for real in ("float", "double"):
        img = scene(dens, emission=const_emission(1.0, 1.0, 1.0), transmittance=1, real=real).render(
            cam, [UNIT], [], s)
        _clean(img)
        out[real] = img.rgba[..., 3].astype(float)
    assert out["double"].max() > 0.5
    assert np.abs(out["float"] - out["double"]).max() < 1e-4


@pytest.mark.parametrize("D", [1e4, 1e6])
def test_scene_far_from_the_origin(D):
    """Scene and camera translated together by (D, D, D): finite, and within the resolution
    of float32 world coordinates (ulp(1e6) = 0.0625), which the density interface imposes."""
    c = f"(VDSL_REAL){D!r}"
    dens = f"VDSL_REAL a = x - {c}, b = y - {c}, e = z - {c}, r2 = a*a + b*b + e*e; return r2 < 1 ? 1 - r2 : 0;"
    cam = M.Camera(eye=(D + 2, D + 1.5, D + 3), look_at=(D, D, D), fov=math.radians(40))
    vol = M.AABB((D - 1,) * 3, (D + 1,) * 3)
    s = M.RenderSettings(width=12, height=12, step=0.01, kappa=1)
    out = {}
    for real in ("float", "double"):
        img = scene(dens, emission=const_emission(1.0, 1.0, 1.0), transmittance=1, real=real).render(cam, [vol], [], s)
        _clean(img)
        out[real] = img.rgba[..., 3].astype(float)
    assert np.abs(out["float"] - out["double"]).max() < (2e-3 if D <= 1e4 else 2e-2)
