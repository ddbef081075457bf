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

__all__ = ["AABB", "Camera", "Light", "RenderSettings", "shift_objects"]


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


@dataclass(frozen=True)
class Light:
    """Point light x^L with colour c^L, no distance fall-off (seed eq. 3.4). shadow: march
    (secondary march, eq. 3.5), dsm (deep shadow map of voxel shadow.voxel, eqs. 3.29-3.30) or
    none."""
    position: Vec3
    color: Vec3 = (1.0, 1.0, 1.0)
    shadow: Shadow = Shadow("march")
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
    span: Span = field(default=NOWHERE, repr=False, compare=False)
    spans: dict[str, Span] = field(default_factory=dict, repr=False, compare=False)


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
