"""Which min/max never see a NaN second argument: the pass that drops their NaN guards.

fmin(a, b) must return a where b is NaN. x86's minps(a, b) is `a < b ? a : b`: right when a is
NaN, wrong when b is, so the vector code spends a compare and a blend per min/max on that case
(Prospero: 2,882 of its 6,346 operations are min/max, and the guards cost it a third of its
time). Wherever b provably is not NaN, minps alone is fmin bit for bit, ties of +-0 included.

`unguard(roots)` proves it with ir/float32_bounds.py's float32-aware intervals over the cube
|x|, |y|, |z| <= R (a few R at once, in one vectorised pass), picks the largest R that frees
the most guards, and rewrites those min/max into `min_ordered`/`max_ordered` (the same
function; only their vector spelling differs). The rewritten body is valid for points in the
cube: the C renderer (codegen/cstyle.py) calls it for vectors whose lanes are all inside and
the exact scalar body per lane otherwise, so the field's values do not change anywhere (NaN
and infinite coordinates fail the range test and take the scalar path).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vdsl.ir.float32_bounds import EPS32, TINY32, box_coords, natural
from vdsl.ir.node import Node, make, topo_order

# the cubes tried, largest first: 2^20 keeps squares of coordinates far below float32's range
# yet is beyond any scene's extent in practice; the small ones rescue fields whose powers
# overflow further out
RADII = (2.0 ** 20, 2.0 ** 12, 2.0 ** 6, 2.0 ** 2, 1.0)
MIN_FREED = 8       # fewer freed guards than this do not pay for the second body it costs
ORDERED = {"min": "min_ordered", "max": "max_ordered"}
GUARDED = {v: k for k, v in ORDERED.items()}


@dataclass(frozen=True)
class Unguarded:
    """roots: the rewritten roots (the input's where nothing is freed); radius: the cube they
    are valid in, None where they are the input's own (valid everywhere); freed: guards dropped."""
    roots: tuple[Node, ...]
    radius: float | None
    freed: int


class Bounds:
    """(interval, may-be-NaN) per node over the cubes of `radii`, each node bounded once: one
    Bounds serves every entry of a compile (a gradient repeats its value's nodes)."""

    def __init__(self, radii=RADII):
        self.radii = tuple(float(r) for r in radii)
        r = np.asarray(self.radii)[:, None] * np.ones(3)
        self.m, self.coords = box_coords(-r, r)
        self.memo: dict[int, tuple] = {}
        self._grids: dict = {}
        self._keep: list[Node] = []     # memo keys stay alive, so ids are never reused

    def bound(self, order) -> None:
        with np.errstate(all="ignore"):
            for n in order:
                if id(n) not in self.memo:
                    self.memo[id(n)] = natural(n, [self.memo[id(a)] for a in n.args], self.m,
                                               self.coords, EPS32, TINY32, self._grids)
                    self._keep.append(n)

    def may_be_nan(self, node: Node) -> np.ndarray:
        return self.memo[id(node)][1]


def unguard(roots, bounds: Bounds | None = None, min_freed: int = MIN_FREED) -> Unguarded:
    roots = tuple(roots)
    bounds = bounds or Bounds()
    order = topo_order(list(roots))
    minmax = [n for n in order if n.op in ORDERED or n.op in GUARDED]
    if not minmax:
        return Unguarded(roots, None, 0)
    bounds.bound(order)
    safe = np.zeros(len(bounds.radii), np.int64)
    for n in minmax:
        safe += ~bounds.may_be_nan(n.args[1])
    j = int(np.argmax(safe))           # the first (largest) cube among those freeing the most
    keep_all = safe[j] < min_freed
    # a relabelling decided on the input's own nodes (the Rewriter's rules would see rebuilt
    # ones, which would need bounding afresh): every min/max becomes min_ordered/max_ordered
    # where its b is proved, and the guarded op elsewhere
    new: dict[int, Node] = {}
    for n in order:
        args = tuple(new[id(a)] for a in n.args)
        op = n.op
        if op in ORDERED or op in GUARDED:
            ordered = not keep_all and not bounds.may_be_nan(n.args[1])[j]
            op = ORDERED.get(op, op) if ordered else GUARDED.get(op, op)
        same = op == n.op and all(a is b for a, b in zip(args, n.args))
        new[id(n)] = n if same else make(op, args, n.attr)
    out = tuple(new[id(r)] for r in roots)
    if keep_all:
        return Unguarded(out, None, 0)
    return Unguarded(out, bounds.radii[j], int(safe[j]))
