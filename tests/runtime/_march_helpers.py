"""Hand-written scene preludes and analytic references for the marcher tests."""
from __future__ import annotations

import math

import numpy as np

from vdsl.runtime import march as M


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
