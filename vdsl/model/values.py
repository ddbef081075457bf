"""Contextual values the checker folds from settings and form arguments (python values only)."""
from __future__ import annotations

from dataclasses import dataclass

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class GridSpec:
    """stamp(grid=...): kind 'sparse' (block, levels used) or 'dense' (voxel only)."""
    kind: str
    voxel: float
    block: int = 8
    levels: int = 1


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
