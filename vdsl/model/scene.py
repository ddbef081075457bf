"""The one scene model: camera, point lights and render settings.

The checker builds these from a script's scene blocks (vdsl/lang/check.py, with the settings
table of vdsl/lang/scene.py giving names, types and ranges), the scene layer moves them into the
scene frame, and the runtime binding packs them into the marcher's vdsl_render_params
(vdsl/runtime/march.py). Volumes reach the runtime as their boxes (`values.AABB`). The defaults
here are the language's defaults, the ones docs/language.md lists.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from vdsl.core.errors import NOWHERE, Span
from vdsl.model.values import AABB, Phase, Shadow, Transmittance, Vec3

__all__ = ["AABB", "Camera", "Light", "RenderSettings", "shift_objects", "camera_frame"]


@dataclass(frozen=True)
class Camera:
    """Pinhole camera (seed 3.4). fov: horizontal, radians. aspect: horizontal/vertical extent of
    the image plane (None: render width / height). near/far: the march range along each ray.
    `direction`, when given, replaces look_at (the Python API; scripts give look_at)."""
    eye: Vec3 = (0.0, 0.0, 0.0)
    look_at: Vec3 | None = (0.0, 0.0, 0.0)
    up: Vec3 = (0.0, 1.0, 0.0)
    fov: float = math.radians(40.0)
    aspect: float | None = None
    near: float = 0.1
    far: float = 100.0
    direction: Vec3 | None = None
    name: str = field(default="", repr=False)
    span: Span = field(default=NOWHERE, repr=False, compare=False)
    spans: dict[str, Span] = field(default_factory=dict, repr=False, compare=False)


# the words of `light { falloff = ... }` and the exponent p of c^L / D^p each stands for
FALLOFF_POWER = {"none": 0, "linear": 1, "inverse_square": 2, "cubic": 3}


@dataclass(frozen=True)
class Light:
    """Point light x^L with colour c^L (seed eq. 3.4). shadow: march (secondary march, eq. 3.5),
    dsm (deep shadow map of voxel shadow.voxel, eqs. 3.29-3.30) or none. falloff: the exponent
    p of the distance fall-off, radiance c^L / D^p at distance D from the light: 0 the seed's
    eq. 3.4 (none), 2 inverse square (Blender, Mitsuba, pbrt, Arnold; c^L at D = 1), 1 and 3
    Maya's linear and cubic decay."""
    position: Vec3
    color: Vec3 = (1.0, 1.0, 1.0)
    shadow: Shadow = Shadow("march")
    falloff: int = 0
    name: str = field(default="", repr=False)
    span: Span = field(default=NOWHERE, repr=False, compare=False)
    spans: dict[str, Span] = field(default_factory=dict, repr=False, compare=False)


@dataclass(frozen=True)
class RenderSettings:
    width: int = 640
    height: int = 360
    step: float = 0.01
    kappa: float = 1.0
    phase: Phase = Phase("isotropic")
    transmittance: Transmittance = Transmittance("constant")
    jitter: bool = False
    threshold: float = 1e-4            # a ray stops once its transmittance is below this
    shadow_step: float | None = None   # None: step
    precision: str | None = None       # float32 | float64; None: the backend's default
    seed: int = 0                      # of the jitter
    frame: int = 0
    # the scene frame (vdsl/scene/frame.py): camera, volumes and lights are given relative to
    # this world point and the scene functions take frame coordinates; what a render reports
    # (first NaN location, image metadata) is made world again
    origin: Vec3 = (0.0, 0.0, 0.0)
    # deep output (`vdslc render --deep`, docs/deep.md): at most this many samples per pixel
    deep_samples: int = 16
    span: Span = field(default=NOWHERE, repr=False, compare=False)
    spans: dict[str, Span] = field(default_factory=dict, repr=False, compare=False)


def camera_frame(camera: Camera, width: int, height: int):
    """The marcher's camera frame in float64, as vdsl_prepare_params (runtime_c/march.c) builds
    it: (eye, n, u, v, tan_u, tan_v) with n the unit view direction, v the up direction
    orthogonalised against n, u = n x v (right), tan_u = tan(fov/2), tan_v = tan_u / aspect.
    Pixel centre (px + 1/2, py + 1/2), row 0 at the top, looks along
    normalise(n + (2 xn - 1) tan_u u + (2 yn - 1) tan_v v), xn = (px + 1/2)/W, yn = 1 - (py + 1/2)/H."""
    eye = [float(c) for c in camera.eye]
    if camera.direction is not None:
        n = [float(c) for c in camera.direction]
    elif camera.look_at is not None:
        n = [float(a) - e for a, e in zip(camera.look_at, eye)]
    else:
        n = [0.0, 0.0, -1.0]
    ln = math.sqrt(sum(c * c for c in n))
    n = [c / ln for c in n] if ln > 0 else [0.0, 0.0, -1.0]

    def ortho(a):
        d = sum(x * y for x, y in zip(a, n))
        w = [x - d * y for x, y in zip(a, n)]
        return w, math.sqrt(sum(c * c for c in w))
    v, lv = ortho([float(c) for c in camera.up])
    if not lv > 1e-12:      # up parallel to the view: the marcher's fallback
        v, lv = ortho([0.0, 0.0, 1.0] if abs(n[1]) > 0.9 else [0.0, 1.0, 0.0])
    v = [c / lv for c in v]
    u = [n[1] * v[2] - n[2] * v[1], n[2] * v[0] - n[0] * v[2], n[0] * v[1] - n[1] * v[0]]
    aspect = camera.aspect if camera.aspect else width / height
    tu = math.tan(0.5 * camera.fov)
    return eye, n, u, v, tu, tu / aspect


def _plus(p, c, sign):
    return tuple(float(a) + sign * float(b) for a, b in zip(p, c))


def shift_objects(camera: Camera, volumes, lights, by, sign: float = 1.0):
    """Camera, volume boxes and lights moved by sign * by, in float64 (the marcher reads
    float32: a far scene minus its frame origin is exact to that)."""
    from dataclasses import replace
    cam = replace(camera, eye=_plus(camera.eye, by, sign),
                  look_at=None if camera.look_at is None else _plus(camera.look_at, by, sign))
    vols = [AABB(_plus(v.lo, by, sign), _plus(v.hi, by, sign)) for v in volumes]
    lights = [replace(l, position=_plus(l.position, by, sign)) for l in lights]
    return cam, vols, lights
