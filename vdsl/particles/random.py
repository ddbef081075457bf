"""Per-child random numbers from a counter-based hash of (guide id, child index, stream, seed).

No generator state: child i of guide g gets the same numbers whatever the chunking, thread
count or worker split (the seed's srand48(id), without its sequence dependence). The mixer is
SplitMix64's finaliser, applied twice (to the id, then with the index folded in).
"""
from __future__ import annotations

import numpy as np

_M64 = (1 << 64) - 1
_GOLD = 0x9E3779B97F4A7C15
ALGO = 1 << 32           # streams the algorithms draw from start here; rand(k) uses k < ALGO


def _mix_int(z: int) -> int:
    z &= _M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
    return z ^ (z >> 31)


def _mix(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def uniform(ids, index, stream: int, seed: int = 0) -> np.ndarray:
    """Uniform numbers in (0, 1) (never 0 or 1), shaped like broadcast(ids, index)."""
    base = np.uint64(_mix_int(seed * _GOLD + stream * 0xD1B54A32D192ED03 + 0x2545F4914F6CDD1D))
    ids = np.asarray(ids, dtype=np.int64).view(np.uint64) if np.ndim(ids) else \
        np.array(ids, dtype=np.int64).view(np.uint64)
    index = np.asarray(index, dtype=np.uint64)
    with np.errstate(over="ignore"):
        h = _mix(ids ^ base)
        h = _mix(h + index * np.uint64(_GOLD))
    return ((h >> np.uint64(11)).astype(np.float64) + 0.5) * (1.0 / (1 << 53))


class Stream:
    """The random numbers of one children declaration: u(k) over (guides, children)."""

    def __init__(self, ids: np.ndarray, index: np.ndarray, seed: int):
        self.ids = np.asarray(ids, dtype=np.int64)[:, None]
        self.index = np.asarray(index, dtype=np.uint64)[None, :]
        self.seed = seed

    def u(self, stream: int, index=None) -> np.ndarray:
        return uniform(self.ids, self.index if index is None else index, stream, self.seed)

    def unit(self, stream: int, index=None) -> np.ndarray:
        """Uniform directions on the unit sphere (cos(theta) uniform, not theta: see docs)."""
        z = 2.0 * self.u(stream, index) - 1.0
        phi = 2.0 * np.pi * self.u(stream + 1, index)
        r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)
