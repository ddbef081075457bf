"""Helpers: a script with external guides, and the chi-square statistic."""
from __future__ import annotations

import numpy as np

import vdsl


def guides(n=2000, spread=0.0, radius=1.0, seed=3):
    rng = np.random.default_rng(seed)
    return {"position": rng.normal(size=(n, 3)) * spread, "radius": np.full(n, radius),
            "id": np.arange(n) * 7 + 11, "velocity": np.tile([0.0, 0.0, 1.0], (n, 1))}


def children(line: str, g=None, pre: str = "", **params):
    """The children table of `particles kids = children(guides, LINE)`, and the guides."""
    g = guides() if g is None else g
    prog = vdsl.loads(f"particles guides = external()\n{pre}\nparticles kids = children(guides, {line})",
                      particles={"guides": g}, **params)
    return prog.particles("kids"), g, prog


def offsets(kids, g):
    return kids["position"] - g["position"][kids["guide"].astype(int)]


def chi2(samples01: np.ndarray, bins: int) -> tuple[float, int]:
    """Chi-square of samples in [0, 1)^d (d = columns) against uniform bins^d cells; (stat, dof)."""
    s = np.atleast_2d(samples01.T).T
    idx = np.zeros(len(s), dtype=np.int64)
    for j in range(s.shape[1]):
        idx = idx * bins + np.clip((s[:, j] * bins).astype(np.int64), 0, bins - 1)
    cells = bins ** s.shape[1]
    counts = np.bincount(idx, minlength=cells)
    exp = len(s) / cells
    return float(((counts - exp) ** 2 / exp).sum()), cells - 1


def chi2_ok(samples01, bins) -> bool:
    """Below the 99.99% point (Wilson-Hilferty), so a correct sampler essentially never fails."""
    stat, k = chi2(samples01, bins)
    z = 3.719
    crit = k * (1 - 2 / (9 * k) + z * np.sqrt(2 / (9 * k))) ** 3
    return stat < crit
