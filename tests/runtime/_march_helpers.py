"""Hand-written scene preludes, analytic references and the C test hooks for the marcher tests.

The hooks (runtime_c/tests/test_hooks.c: ray-box, segments, phase functions, camera rays, DSM
lookups, the secondary march) are compiled only here, into a library of their own: the
prelude, the marcher, then the hooks, one translation unit. Shipped scene libraries lack them.
"""
from __future__ import annotations

import ctypes
import math
from pathlib import Path

import numpy as np

from vdsl.core.errors import InternalError
from vdsl.core.resources import runtime_dir
from vdsl.model.values import Phase
from vdsl.runtime import abi
from vdsl.runtime import march as M
from vdsl.toolchain.cbuild import load_library

HOOKS_DIR = Path(__file__).resolve().parents[2] / "runtime_c" / "tests"   # test_hooks.c


def hooks(scene_prelude: str = abi.HOST_PRELUDE, name: str = "vdsl_march_hooks") -> ctypes.CDLL:
    """scene_prelude + march.c + test_hooks.c as a library (cached by content; the include
    folders' files count in the key), with the hooks' argtypes set. The hooks that evaluate
    the scene (shadow_integral) need the scene's own prelude; the others any prelude of the
    same VDSL_REAL."""
    src = scene_prelude + '\n#include "march.c"\n#include "test_hooks.c"\n'
    lib = load_library({f"{name}.c": src}, name=name, include_dirs=[runtime_dir(), HOOKS_DIR])
    if not getattr(lib, "_vdsl_hooks", False):
        P = ctypes.POINTER(abi.RenderParams)
        fp = ctypes.POINTER(ctypes.c_float)
        vp = ctypes.c_void_p
        for fn in (lib.vdsl_test_dsm_lookup, lib.vdsl_test_shadow_integral):
            fn.argtypes = [P, vp, ctypes.c_int32, ctypes.c_int64, vp, vp]
            fn.restype = None
        lib.vdsl_test_ray_box.argtypes = [fp, fp, fp, fp, fp]
        lib.vdsl_test_ray_box.restype = ctypes.c_int32
        lib.vdsl_test_segments.argtypes = [P, fp, fp, ctypes.c_float, ctypes.c_float, fp, ctypes.c_int32]
        lib.vdsl_test_segments.restype = ctypes.c_int32
        lib.vdsl_test_phase.argtypes = [P, vp, vp, ctypes.c_int32]
        lib.vdsl_test_phase.restype = None
        lib.vdsl_test_camera_ray.argtypes = [P, ctypes.c_float, ctypes.c_float, fp]
        lib.vdsl_test_camera_ray.restype = None
        lib._vdsl_hooks = True
    return lib


def ray_box(lo, hi, o, d):
    """C ray-AABB intersection: (t0, t1) or None."""
    F3 = ctypes.c_float * 3
    t = (ctypes.c_float * 2)()
    ok = hooks().vdsl_test_ray_box(F3(*lo), F3(*hi), F3(*o), F3(*d), t)
    return (t[0], t[1]) if ok else None


def segments(boxes, o, d, t_lo=0.0, t_hi=float("inf")):
    """The C segment iteration (corrected algorithms 1-2) over boxes [(lo, hi), ...]."""
    p = abi.RenderParams()
    p.num_volumes = len(boxes)
    for i, (lo, hi) in enumerate(boxes):
        p.vol_lo[i][:3] = list(lo)
        p.vol_hi[i][:3] = list(hi)
    F3 = ctypes.c_float * 3
    out = (ctypes.c_float * 256)()
    n = hooks().vdsl_test_segments(ctypes.byref(p), F3(*o), F3(*d), t_lo, t_hi, out, 128)
    if n < 0:
        raise InternalError("segment iteration did not terminate")
    return [(out[2 * i], out[2 * i + 1]) for i in range(min(n, 128))]


def phase(kind: str, cos_theta, *params) -> np.ndarray:
    """The marcher's phase function (runtime-selected) at cos_theta (double); params: g for
    hg, (mu, n) for ff."""
    c = np.ascontiguousarray(cos_theta, dtype=np.float64)
    out = np.empty_like(c)
    ph = (Phase(kind, mu=params[0], n=params[1]) if kind == "ff"
          else Phase(kind, *((params[0],) if kind == "hg" else ())))
    settings = M.RenderSettings(width=1, height=1, phase=ph)
    p, _ = M.make_params(M.Camera(eye=(0, 0, 1)), [M.AABB((0, 0, 0), (1, 1, 1))], [], settings)
    hooks().vdsl_test_phase(ctypes.byref(p), c.ctypes.data, out.ctypes.data, c.size)
    return out


def camera_ray(camera: M.Camera, width: int, height: int, px: float, py: float):
    """Unit direction of the ray through image point (px, py) (pixels, (0,0) top-left)."""
    p, _ = M.make_params(camera, [M.AABB((0, 0, 0), (1, 1, 1))], [],
                         M.RenderSettings(width=width, height=height))
    out = (ctypes.c_float * 3)()
    hooks().vdsl_test_camera_ray(ctypes.byref(p), px, py, out)
    return np.array(out[:], dtype=np.float64)


def _points(fn, params, ptr, l, pts):
    x = np.ascontiguousarray(pts, dtype=np.float32).reshape(-1, 3)
    out = np.empty(len(x), np.float32)
    fn(ctypes.byref(params), ptr, l, len(x), x.ctypes.data, out.ctypes.data)
    return out


def dsm_lookup(params, store: np.ndarray, l: int, pts, scene_prelude: str = abi.HOST_PRELUDE):
    """The marcher's DSM lookup (integrated density) of light l at points (n, 3), in the
    precision of scene_prelude (the lookup reads no scene function)."""
    return _points(hooks(scene_prelude).vdsl_test_dsm_lookup, params, store.ctypes.data, l, pts)


def shadow_integral(scene_prelude: str, params, l: int, pts, scene_data=None) -> np.ndarray:
    """The secondary march's integral of density from points (n, 3) to light l, through the
    densities of scene_prelude."""
    keep = None if scene_data is None else np.ascontiguousarray(scene_data)
    ptr = None if keep is None else keep.ctypes.data
    return _points(hooks(scene_prelude).vdsl_test_shadow_integral, params, ptr, l, pts)


def prelude(density: str, *, volumes: int = 1, lights: int = 0, emission: str | None = None,
            color: str | None = None, phase: int = 0, transmittance: int = 0, samples: int = 4,
            jitter: int = 0, extra: str = "", real: str = "float", shadow: str | None = None) -> str:
    """density/emission/color: C statement bodies; in scope: scene, v, x, y, z (and out[3])."""
    has_scatter = 1 if lights else 0
    lines = [
        f"#define VDSL_REAL {real}",
        f"#define VDSL_NUM_VOLUMES {volumes}",
        f"#define VDSL_NUM_LIGHTS {lights}",
        f"#define VDSL_HAS_EMISSION {1 if emission else 0}",
        f"#define VDSL_HAS_SCATTER {has_scatter}",
        f"#define VDSL_PHASE {phase}",
        f"#define VDSL_TRANSMITTANCE {transmittance}",
        f"#define VDSL_TRANSMITTANCE_SAMPLES {samples}",
        f"#define VDSL_JITTER {jitter}",
    ]
    if shadow is not None:
        lines.append(f"#define VDSL_LIGHT_SHADOW(i) ({shadow})")
    lines += [
        extra,
        '#include "march.h"',
        "VDSL_INLINE VDSL_REAL vdsl_scene_density(VDSL_SCENE_DATA_T scene, int v, VDSL_REAL x,"
        " VDSL_REAL y, VDSL_REAL z) {",
        "  (void)scene; (void)v; (void)x; (void)y; (void)z;",
        f"  {density}",
        "}",
    ]
    if emission:
        lines += ["VDSL_INLINE void vdsl_scene_emission(VDSL_SCENE_DATA_T scene, int v, VDSL_REAL x,"
                  " VDSL_REAL y, VDSL_REAL z, VDSL_REAL out[3]) {",
                  "  (void)scene; (void)v; (void)x; (void)y; (void)z;", f"  {emission}", "}"]
    if lights:
        color = color or "out[0] = out[1] = out[2] = 1;"
        lines += ["VDSL_INLINE void vdsl_scene_color(VDSL_SCENE_DATA_T scene, int v, VDSL_REAL x,"
                  " VDSL_REAL y, VDSL_REAL z, VDSL_REAL out[3]) {",
                  "  (void)scene; (void)v; (void)x; (void)y; (void)z;", f"  {color}", "}"]
    return "\n".join(lines) + "\n"


def const_emission(r, g, b) -> str:
    return f"out[0] = {r}f; out[1] = {g}f; out[2] = {b}f;"


def pixel_rays(camera: M.Camera, width: int, height: int):
    """Analytic pixel-centre rays (eqs. 3.35-3.37, u = n x v), float64 (H, W, 3)."""
    eye = np.asarray(camera.eye, float)
    d = (np.asarray(camera.look_at, float) - eye) if camera.look_at is not None \
        else np.asarray(camera.direction, float)
    n = d / np.linalg.norm(d)
    up = np.asarray(camera.up, float)
    v = up - up.dot(n) * n
    v /= np.linalg.norm(v)
    u = np.cross(n, v)
    aspect = camera.aspect or width / height
    tu = math.tan(camera.fov / 2)
    xs = (np.arange(width) + 0.5) / width
    ys = 1 - (np.arange(height) + 0.5) / height
    uu = (2 * xs - 1) * tu
    vv = (2 * ys - 1) * tu / aspect
    q = uu[None, :, None] * u + vv[:, None, None] * v + n
    return eye, q / np.linalg.norm(q, axis=2, keepdims=True)


def box_chord(eye, dirs, lo, hi, near=0.0, far=np.inf):
    """Length of each ray inside the box (float64 slab method)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - eye) / dirs
        t2 = (hi - eye) / dirs
    tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
    tmin = np.maximum(tmin, near)
    tmax = np.minimum(tmax, far)
    return np.maximum(tmax - tmin, 0.0)


def sphere_chord(eye, dirs, center, radius):
    oc = eye - np.asarray(center, float)
    b = np.einsum("...k,k->...", dirs, oc)
    c = oc.dot(oc) - radius ** 2
    disc = b * b - c
    return 2 * np.sqrt(np.maximum(disc, 0.0))


def interval_union(intervals):
    """Union of closed intervals [(a, b)], touching ones merged, zero-length ones dropped
    unless isolated (returned anyway; callers filter measure-zero parts)."""
    iv = sorted((a, b) for a, b in intervals if a <= b)
    out = []
    for a, b in iv:
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [tuple(x) for x in out]
