"""Where to test a field: its box, given or inferred from the script."""
from __future__ import annotations

import numpy as np

DEFAULT = ((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5))   # a unit-scale script's neighbourhood
SDF_PAD = 0.25                                     # test an sdf out to this far outside


def field_bounds(prog, name: str | None = None, bounds=None):
    """(lo, hi): `bounds` if given; else the union of the `bounds` the script's volumes give
    (where it is rendered); else,
    for an sdf, the box where f > -SDF_PAD (interval analysis, vdsl/scene/bounds.py); else
    DEFAULT."""
    if bounds is not None:
        lo, hi = (tuple(float(v) for v in b) for b in bounds)
        return lo, hi
    boxes = [v.bounds for v in (getattr(prog.checked, "volumes", None) or ())
             if getattr(v, "bounds", None) is not None]
    if boxes:      # the script's own volume boxes (inferring the others would lower them all)
        lo = np.min([b.lo for b in boxes], axis=0)
        hi = np.max([b.hi for b in boxes], axis=0)
        if np.all(hi > lo):
            return tuple(lo.tolist()), tuple(hi.tolist())
    if name is not None and prog.kinds.get(name) == "sdf":
        from vdsl.ir import build as B
        from vdsl.scene.bounds import infer_bounds
        box = infer_bounds(B.add(prog.ir(name).value[0], SDF_PAD))
        if box is not None and box[0] != box[1]:
            return box
    return DEFAULT


def uniform_points(bounds, n: int, seed: int = 0) -> np.ndarray:
    lo, hi = (np.asarray(b, float) for b in bounds)
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, 3))
