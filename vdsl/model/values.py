"""Contextual values the checker folds from settings and form arguments (python values only)."""
from __future__ import annotations

from dataclasses import dataclass, field

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class GridSpec:
    """stamp(grid=...): kind 'sparse' (block, levels used), 'dense' (voxel only) or 'frustum'
    (seed 4.3: a res[0] x res[1] x res[2] grid of cells matching a camera, eqs. 4.3-4.6; levels
    0 = dense storage, 1/2 = sparse; eye/look_at/fov None = the scene's camera, aspect None =
    res[0]/res[1]; fov horizontal, radians)."""
    kind: str
    voxel: float
    block: int = 8
    levels: int = 1
    res: tuple | None = None
    near: float | None = None
    far: float | None = None
    eye: Vec3 | None = None
    look_at: Vec3 | None = None
    up: Vec3 = (0.0, 1.0, 0.0)
    fov: float | None = None
    aspect: float | None = None
    span: object = field(default=None, compare=False, hash=False, repr=False)


@dataclass(frozen=True)
class AABB:
    lo: Vec3
    hi: Vec3


@dataclass(frozen=True)
class Blend:
    """Stamping blend (seed 4.6): add | replace | max | min | alpha (alpha in [0, 1])."""
    mode: str
    alpha: float | None = None


@dataclass(frozen=True)
class Phase:
    """isotropic | hg (g, eq. 3.8) | ff (mu, n, eqs. 3.9-3.12)."""
    kind: str
    g: float | None = None
    mu: float | None = None
    n: float | None = None


@dataclass(frozen=True)
class Transmittance:
    """constant (eq. 3.25) | linear (3.26) | sampled (3.27-3.28, `samples` per step)."""
    kind: str
    samples: int | None = None


@dataclass(frozen=True)
class Shadow:
    """march (secondary ray march, eq. 3.5) | dsm (deep shadow map, 3.3; voxel size) | none."""
    kind: str
    voxel: float | None = None
