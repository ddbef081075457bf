"""The marcher against closed forms: transmittance through slabs and spheres, emission,
single scattering in a thin slab (secondary march and DSM), DSM convergence, orientation,
jitter, NaN accounting, early termination, the global t-lattice, and C vs OpenCL."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from vdsl.model.values import Phase, Shadow
from vdsl.runtime import march as M

from ._march_helpers import (box_chord, const_emission, pixel_rays, prelude, sphere_chord)

CAM = M.Camera(eye=(0.0, 0.0, 4.0), look_at=(0.0, 0.0, 0.0), up=(0, 1, 0), fov=math.radians(40))
UNIT = M.AABB((-1, -1, -1), (1, 1, 1))
_cache: dict = {}


def scene(pre: str, backend: str = "c"):
    key = (pre, backend)
    if key not in _cache:
        _cache[key] = M.compile_scene(pre, backend=backend)
    return _cache[key]


def settings(**kw):
    base = dict(width=16, height=12, step=0.01, kappa=1.0, threshold=1e-6)
    base.update(kw)
    return M.RenderSettings(**base)


UNIFORM_SPHERE = "return (x*x + y*y + z*z < 1.0f) ? 1.5f : 0.0f;"
EMIT = const_emission(0.7, 0.4, 0.2)


# ---------------------------------------------------------------------------------------------
# transmittance and emission closed forms
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", [0, 1, 2])
def test_slab_transmittance_exact(mode):
    lo, hi = (-0.6, -0.5, -0.3), (0.7, 0.4, 0.2)
    sc = scene(prelude("return 2.0f;", emission=EMIT, transmittance=mode))
    s = settings(kappa=0.8, step=0.037)
    img = sc.render(CAM, [M.AABB(lo, hi)], [], s)
    eye, dirs = pixel_rays(CAM, s.width, s.height)
    T = np.exp(-0.8 * 2.0 * box_chord(eye, dirs, lo, hi))
    assert np.allclose(1 - img.rgba[..., 3], T, atol=2e-6, rtol=1e-5)
    assert (T < 0.999).sum() > 20 and (T == 1).sum() > 20      # hits and misses


@pytest.mark.parametrize("mode", [0, 1, 2])
@pytest.mark.parametrize("step", [0.05, 0.01])
def test_sphere_transmittance_within_step_bound(mode, step):
    sc = scene(prelude(UNIFORM_SPHERE, emission=EMIT, transmittance=mode))
    s = settings(kappa=1.0, step=step)
    img = sc.render(CAM, [UNIT], [], s)
    eye, dirs = pixel_rays(CAM, s.width, s.height)
    chord = sphere_chord(eye, dirs, (0, 0, 0), 1.0)
    T = np.clip(1 - img.rgba[..., 3].astype(np.float64), 1e-30, 1)
    est = -np.log(T) / 1.5
    err = np.abs(est - chord)
    assert err.max() <= 2 * step + 1e-4          # each surface crossing costs at most one step
    assert err.mean() <= 0.5 * step


@pytest.mark.parametrize("mode", [0, 1, 2])
@pytest.mark.parametrize("step", [0.3, 0.07, 0.013])
def test_constant_emission_is_exact_at_any_step(mode, step):
    dens = "return 2.0f + 1.5f * sin(5.0f * x) * cos(3.0f * y) + z;"   # > 0 in the box
    sc = scene(prelude(dens, emission=EMIT, transmittance=mode, jitter=1))
    s = settings(kappa=1.3, step=step, seed=3)
    img = sc.render(CAM, [UNIT], [], s)
    a = img.rgba[..., 3]
    assert a.max() > 0.9
    for k, c in enumerate((0.7, 0.4, 0.2)):
        assert np.allclose(img.rgba[..., k], c * a, atol=3e-6, rtol=0)


def test_overlapping_volumes_mix_by_density():
    pre = prelude("return v == 0 ? 1.0f : 3.0f;", volumes=2,
                  emission="if (v == 0) { out[0] = 1; out[1] = 0; out[2] = 0; }"
                           " else { out[0] = 0; out[1] = 0; out[2] = 1; }")
    sc = scene(pre)
    box = M.AABB((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5))
    s = settings(kappa=0.5, step=0.02)
    img = sc.render(CAM, [box, box], [], s)
    a = img.rgba[..., 3]
    eye, dirs = pixel_rays(CAM, s.width, s.height)
    T = np.exp(-0.5 * 4.0 * box_chord(eye, dirs, box.lo, box.hi))
    assert np.allclose(1 - a, T, atol=2e-6)
    assert np.allclose(img.rgba[..., 0], 0.25 * a, atol=2e-6)
    assert np.allclose(img.rgba[..., 2], 0.75 * a, atol=2e-6)


def test_near_far_clipping():
    lo, hi = (-1, -1, -1), (1, 1, 1)
    sc = scene(prelude("return 2.0f;", emission=EMIT))
    cam = M.Camera(eye=(0, 0, 4), look_at=(0, 0, 0), fov=math.radians(30), near=3.4, far=4.5)
    s = settings(kappa=0.7, step=0.013)
    img = sc.render(cam, [M.AABB(lo, hi)], [], s)
    eye, dirs = pixel_rays(cam, s.width, s.height)
    T = np.exp(-0.7 * 2.0 * box_chord(eye, dirs, lo, hi, near=3.4, far=4.5))
    assert np.allclose(1 - img.rgba[..., 3], T, atol=2e-6, rtol=1e-5)


def test_global_lattice_independent_of_near_and_splits():
    dens = "return 1.0f + 0.9f * sin(7.0f * z + 2.0f * x);"
    one = scene(prelude(dens, emission=EMIT))
    two = scene(prelude(dens, volumes=2, emission=EMIT))
    s = settings(kappa=1.0, step=0.05)
    ref = one.render(CAM, [UNIT], [], s).rgba
    cam2 = M.Camera(eye=CAM.eye, look_at=CAM.look_at, fov=CAM.fov, near=1.37)
    assert np.array_equal(one.render(cam2, [UNIT], [], s).rgba, ref)
    # two touching boxes make one segment on the same lattice; the only difference is the
    # extra sub-interval end at the boxes' common face (midpoint-rule accuracy there)
    halves = [M.AABB((-1, -1, -1), (1, 1, 0.0)), M.AABB((-1, -1, 0.0), (1, 1, 1))]
    got = two.render(CAM, halves, [], s).rgba
    assert np.abs(got - ref).max() < 1e-3
    # and the order of the volumes does not matter
    assert np.array_equal(two.render(CAM, halves[::-1], [], s).rgba, got)


def test_interval_hook_skips_empty_blocks():
    dens = "return fabs(z) > 0.4f ? 1.0f : 0.0f;"
    hook = """
#define VDSL_HAS_INTERVAL_HOOK 1
"""
    hook_fn = """
VDSL_INLINE int vdsl_scene_next_interval(VDSL_SCENE_DATA_T scene, int v, const VDSL_REAL o[3],
        const VDSL_REAL d[3], VDSL_REAL box0, VDSL_REAL box1, VDSL_REAL t, VDSL_REAL *a, VDSL_REAL *b) {
    /* two blocks: z > 0.4 and z < -0.4 of the box; the ray's pieces in them */
    VDSL_REAL lo[2] = {box0, box0}, hi[2] = {box1, box1};
    for (int blk = 0; blk < 2; ++blk) {
        VDSL_REAL z0 = blk ? -1.0f : 0.4f, z1 = blk ? -0.4f : 1.0f;
        if (d[2] != 0) {
            VDSL_REAL ta = (z0 - o[2]) / d[2], tb = (z1 - o[2]) / d[2];
            if (ta > tb) { VDSL_REAL s = ta; ta = tb; tb = s; }
            lo[blk] = fmax(lo[blk], ta); hi[blk] = fmin(hi[blk], tb);
        } else if (o[2] < z0 || o[2] > z1) { lo[blk] = 1; hi[blk] = 0; }
    }
    int best = -1;
    for (int blk = 0; blk < 2; ++blk)
        if (lo[blk] <= hi[blk] && hi[blk] > t && (best < 0 || lo[blk] < lo[best])) best = blk;
    if (best < 0) return 0;
    *a = lo[best]; *b = hi[best];
    return 1;
}
"""
    plain = scene(prelude(dens, emission=EMIT))
    hooked = scene(prelude(dens, emission=EMIT, extra=hook).replace(
        '#include "march.h"', '#include "march.h"\n' + hook_fn))
    s = settings(kappa=1.0, step=0.01)
    a = plain.render(CAM, [UNIT], [], s)
    b = hooked.render(CAM, [UNIT], [], s)
    assert b.stats.samples < 0.8 * a.stats.samples
    assert np.allclose(a.rgba, b.rgba, atol=0.02)
    la, lb = -np.log(1 - a.rgba[..., 3]), -np.log(1 - b.rgba[..., 3])
    assert np.allclose(la, lb, atol=2 * s.step * 1.0 * 2)


# ---------------------------------------------------------------------------------------------
# single scattering
# ---------------------------------------------------------------------------------------------
SLAB_LO, SLAB_HI = (-2.0, -2.0, -0.25), (2.0, 2.0, 0.25)
LIGHT_POS = np.array([0.5, 0.3, -3.0])
LIGHT_C = np.array([2.0, 2.0, 2.0])
CS = np.array([1.0, 0.5, 0.25])
RHO, KAPPA, G = 1.0, 0.4, 0.5
SLAB_CAM = M.Camera(eye=(0.0, 0.0, 3.0), look_at=(0.0, 0.0, 0.0), fov=math.radians(20))


def _hg(c, g):
    return (1 - g * g) / (4 * math.pi * (1 + g * g - 2 * g * c) ** 1.5)


def single_scatter_reference(width, height, shadows=True):
    """L = int c^S c^L T^L P(n_P . n^L) kappa rho exp(-kappa rho (s - s0)) ds by Gauss-Legendre
    on the exact chord; T^L = exp(-kappa rho l), l the light ray's length in the slab."""
    eye, dirs = pixel_rays(SLAB_CAM, width, height)
    xg, wg = np.polynomial.legendre.leggauss(64)
    out = np.zeros((height, width, 4))
    for j in range(height):
        for i in range(width):
            d = dirs[j, i]
            s0 = (SLAB_HI[2] - eye[2]) / d[2]
            s1 = (SLAB_LO[2] - eye[2]) / d[2]
            s = 0.5 * (s1 - s0) * xg + 0.5 * (s1 + s0)
            x = eye + s[:, None] * d
            to_l = LIGHT_POS - x
            D = np.linalg.norm(to_l, axis=1)
            nl = to_l / D[:, None]
            ell = (x[:, 2] - SLAB_LO[2]) / np.abs(nl[:, 2])
            TL = np.exp(-KAPPA * RHO * ell) if shadows else 1.0
            f = TL * _hg(nl @ d, G) * KAPPA * RHO * np.exp(-KAPPA * RHO * (s - s0))
            val = 0.5 * (s1 - s0) * np.sum(wg * f)
            out[j, i, :3] = CS * LIGHT_C * val
            out[j, i, 3] = 1 - math.exp(-KAPPA * RHO * (s1 - s0))
    return out


def _slab_scene(mode=0, backend="c"):
    return scene(prelude("return 1.0f;", lights=1, phase=1, transmittance=mode,
                         color="out[0] = 1.0f; out[1] = 0.5f; out[2] = 0.25f;"), backend)


@pytest.mark.parametrize("shadow, mode, rtol", [
    ("march", 0, 1e-3), ("march", 1, 1e-3), ("march", 2, 1e-3), ("none", 0, 1e-3),
    ("dsm", 0, 3e-3),
])
def test_single_scatter_thin_slab(shadow, mode, rtol):
    w, h = 6, 5
    light = M.Light(tuple(LIGHT_POS), tuple(LIGHT_C), shadow=Shadow(shadow, 0.05))
    s = settings(width=w, height=h, kappa=KAPPA, step=0.005, phase=Phase("hg", g=G))
    img = _slab_scene(mode).render(SLAB_CAM, [M.AABB(SLAB_LO, SLAB_HI)], [light], s)
    ref = single_scatter_reference(w, h, shadows=shadow != "none")
    assert np.allclose(img.rgba[..., :3], ref[..., :3], rtol=rtol, atol=0)
    assert np.allclose(img.rgba[..., 3], ref[..., 3], atol=2e-6)


def test_forward_scattering_convention():
    """g > 0: a light behind the slab (seen through it) is brighter than the same light in
    front of it, at the same distance."""
    w, h = 4, 4
    s = settings(width=w, height=h, kappa=KAPPA, step=0.01, phase=Phase("hg", g=0.7))
    sc = _slab_scene()
    vol = [M.AABB(SLAB_LO, SLAB_HI)]
    behind = sc.render(SLAB_CAM, vol, [M.Light((0, 0, -3), (1, 1, 1), Shadow("none"))], s).rgba
    front = sc.render(SLAB_CAM, vol, [M.Light((0, 0, 3), (1, 1, 1), Shadow("none"))], s).rgba
    assert behind[..., 0].mean() > 5 * front[..., 0].mean()


def test_dsm_converges_to_march():
    dens = "float r2 = x*x + y*y + z*z; return r2 < 1.0f ? 2.0f * (1.0f - r2) : 0.0f;"
    sc = scene(prelude(dens, lights=1, phase=0))
    s = settings(width=12, height=12, kappa=2.0, step=0.02)
    pos, col = (3.0, 2.0, 1.0), (4.0, 4.0, 4.0)
    ref = sc.render(CAM, [UNIT], [M.Light(pos, col, Shadow("march"))], s).rgba
    errs = []
    for h in (0.4, 0.2, 0.1, 0.05):
        img = sc.render(CAM, [UNIT], [M.Light(pos, col, Shadow("dsm", h))], s).rgba
        errs.append(np.abs(img[..., :3] - ref[..., :3]).max())
    assert all(b < a for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < 0.1 * errs[0]
    assert errs[-1] < 0.02 * ref[..., :3].max()


# ---------------------------------------------------------------------------------------------
# orientation, jitter, NaN, termination
# ---------------------------------------------------------------------------------------------
def _blob(cx, cy):
    return f"float dx = x - {cx}f, dy = y - {cy}f; return (dx*dx + dy*dy + z*z < 0.04f) ? 50.0f : 0.0f;"


@pytest.mark.parametrize("cx, cy, where", [(0.8, 0.0, "right"), (0.0, 0.8, "top"),
                                           (-0.8, 0.0, "left"), (0.0, -0.8, "bottom")])
def test_camera_orientation(cx, cy, where):
    sc = scene(prelude(_blob(cx, cy), emission=EMIT))
    cam = M.Camera(eye=(0, 0, 3), direction=(0, 0, -1), up=(0, 1, 0), fov=math.radians(60))
    s = settings(width=16, height=16, step=0.01, kappa=1.0)
    a = sc.render(cam, [UNIT], [], s).rgba[..., 3]
    assert a.sum() > 1
    half = {"right": a[:, 8:], "left": a[:, :8], "top": a[:8, :], "bottom": a[8:, :]}[where]
    assert half.sum() > 0.99 * a.sum()


def test_jitter_deterministic():
    dens = "return 1.0f + 0.9f * sin(9.0f * z + 3.0f * x);"
    sc = scene(prelude(dens, emission=EMIT, jitter=1))
    s = settings(step=0.1, seed=7, frame=2)
    a = sc.render(CAM, [UNIT], [], s).rgba
    b = sc.render(CAM, [UNIT], [], s).rgba
    assert np.array_equal(a, b)
    c = sc.render(CAM, [UNIT], [], settings(step=0.1, seed=7, frame=3)).rgba
    assert not np.array_equal(a, c)
    # jitter averages to the fine-step answer
    fine = scene(prelude(dens, emission=EMIT)).render(CAM, [UNIT], [], settings(step=0.002)).rgba
    mean = np.mean([sc.render(CAM, [UNIT], [], settings(step=0.1, frame=f)).rgba
                    for f in range(16)], axis=0)
    plain = scene(prelude(dens, emission=EMIT)).render(CAM, [UNIT], [], settings(step=0.1)).rgba
    assert np.abs(mean - fine).mean() < np.abs(plain - fine).mean() + 1e-4


def test_nan_density_counted_and_reported_once():
    dens = "return (x > 0.5f) ? NAN : 1.0f;"
    sc = scene(prelude(dens, emission=EMIT))
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        img = sc.render(CAM, [UNIT], [], settings())
    assert np.all(np.isfinite(img.rgba))
    assert img.stats.nan_count > 0
    assert img.stats.first_nan[0] > 0.5
    assert len([w for w in rec if issubclass(w.category, M.MarchWarning)]) == 1


def test_early_termination_threshold():
    sc = scene(prelude(UNIFORM_SPHERE, emission=EMIT))
    deep = sc.render(CAM, [UNIT], [], settings(kappa=20.0, threshold=1e-8))
    early = sc.render(CAM, [UNIT], [], settings(kappa=20.0, threshold=1e-2))
    eye, dirs = pixel_rays(CAM, 16, 12)
    hit = sphere_chord(eye, dirs, (0, 0, 0), 1.0) > 0.5
    assert np.all(early.rgba[..., 3][hit] >= 1 - 1e-2)
    assert np.all(early.rgba[..., 3] <= 1)
    assert early.stats.samples < 0.8 * deep.stats.samples


def test_double_precision_prelude():
    sc = scene(prelude("return 2.0f;", emission=EMIT, real="double"))
    assert sc.config["real_size"] == 8
    lo, hi = (-0.6, -0.5, -0.3), (0.7, 0.4, 0.2)
    s = settings(kappa=0.8, step=0.037)
    img = sc.render(CAM, [M.AABB(lo, hi)], [], s)
    eye, dirs = pixel_rays(CAM, s.width, s.height)
    T = np.exp(-0.8 * 2.0 * box_chord(eye, dirs, lo, hi))
    assert np.allclose(1 - img.rgba[..., 3], T, atol=1e-6)


def test_scene_config_checked():
    sc = scene(prelude("return 1.0f;", emission=EMIT))
    with pytest.raises(ValueError):
        sc.render(CAM, [UNIT, UNIT], [], settings())
    with pytest.raises(ValueError):
        sc.render(CAM, [UNIT], [], settings(phase=Phase("hg", g=1.0)))


# ---------------------------------------------------------------------------------------------
# C and OpenCL agree
# ---------------------------------------------------------------------------------------------
CL_TOL = 2e-4   # absolute, on values of order 1 (float32, different compilers / FMA)


@pytest.mark.parametrize("mode", [0, 1])
def test_c_and_opencl_agree(mode):
    dens = ("float r2 = x*x + y*y + z*z; "
            "return v == 0 ? (r2 < 1.0f ? 2.0f * (1.0f - r2) : 0.0f) : 0.5f + 0.4f * sin(6.0f * x);")
    pre = prelude(dens, volumes=2, lights=2, phase=1, transmittance=mode, jitter=1,
                  emission="out[0] = 0.1f * v; out[1] = 0.05f; out[2] = 0.0f;",
                  color="out[0] = 1.0f; out[1] = 0.8f; out[2] = 0.6f + 0.2f * z;")
    vols = [UNIT, M.AABB((0.5, -0.5, -0.5), (1.5, 0.5, 0.5))]
    lights = [M.Light((3, 2, 1), (3, 3, 3), Shadow("march")), M.Light((-2, 3, -2), (1, 2, 3), Shadow("dsm", 0.1))]
    s = settings(width=12, height=10, kappa=1.5, step=0.02, phase=Phase("hg", g=0.3), seed=5)
    c = scene(pre, "c").render(CAM, vols, lights, s)
    cl = scene(pre, "opencl").render(CAM, vols, lights, s)
    assert c.rgba[..., :3].max() > 0.05
    assert np.abs(c.rgba - cl.rgba).max() < CL_TOL


def test_opencl_nan_stats():
    sc = scene(prelude("return (x > 0.5f) ? NAN : 1.0f;", emission=EMIT), "opencl")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        img = sc.render(CAM, [UNIT], [], settings())
    assert np.all(np.isfinite(img.rgba))
    assert img.stats.nan_count > 0 and img.stats.first_nan[0] > 0.5
