"""Float32-aware interval bounds of the IR: what the compiled code can return over a box.

`evaluate.interval` bounds the REAL-valued expression. Compiled float32 code rounds at every
operation, so here every node's interval is widened by the float32 error of that operation
(ULPS: per primitive, twice the OpenCL full-profile bound, which also covers glibc and LLVM's
libm), never across 0 (round-to-nearest and faithful libm results keep the sign of the exact
value); the widened root then bounds the float32 value computed from float32 arguments that lie
in the widened argument intervals: by induction, the value the compiled field returns. Beside
each interval goes a may-be-NaN flag, set where any bound is infinite or beyond float32's range
(an inf could meet another and give NaN), where an operation may leave its domain (sqrt, log or
pow of a possibly negative argument), or where a grid it samples holds NaN. `mul(a, a)` (every
squared length) gets the square's interval [0, max a^2], tighter than the product rule and what
keeps sqrt(x*x + y*y + z*z) off the NaN list. The float32 widening also bounds float64 code
(smaller errors); FLT_SAFE is then merely cautious.

Users: scene/skipping.py (empty cells), scene/stamping.py (stamp bounds) and ir/guards.py
(which min/max operands can never be NaN). Valid under the compilers' default floating-point
semantics (no -ffast-math or -cl-fast-relaxed-math reassociation: vdsl builds with neither).
"""
from __future__ import annotations

import math

import numpy as np

from vdsl.ir import gridref
from vdsl.ir.node import topo_order
from vdsl.ir.primitives import PRIMITIVES

FLT_SAFE = 1.0e37           # a bound beyond this may overflow float32 to inf on the way
EPS32 = 2.0 ** -23         # ulp(x) <= 2^-23 |x| for normal float32 x
TINY32 = 2.0 ** -126       # absolute error of a subnormal result or one flushed to zero
EPS64 = 2.0 ** -52

# float32 error of each operation, in ulps of the result: twice the OpenCL 1.2 full-profile
# limits (add/sub/mul correctly rounded: 0.5; div 2.5; sqrt 3; exp, log 3; pow 16; sin, cos 4;
# tan, tanh 5; atan2 6); exact operations are 0 (comparisons, select, min, max, abs, neg,
# floor, assume, var). A constant is spelled as a float literal: half an ulp.
ULPS = {"const": 1.0, "add": 1.0, "sub": 1.0, "mul": 1.0, "div": 5.0, "sqrt": 6.0,
        "exp": 6.0, "log": 6.0, "pow": 32.0, "sin": 8.0, "cos": 8.0, "tan": 10.0,
        "tanh": 10.0, "atan2": 12.0, "gridsample": 8.0, "gridgrad": 8.0, "hashgrad": 1.0}


_EXACT_ON_INTEGERS = ("const", "add", "sub", "mul")


def _grid_has_nan(gid: int, memo: dict) -> bool:
    if gid not in memo:
        data = getattr(gridref.grid(gid), "data", None)
        memo[gid] = bool(data is None or np.isnan(np.asarray(data)).any())
    return memo[gid]


def _hashgrad(args, attr):
    """hashgrad over boxes: exact where the lattice point is one point (a Perlin cell inside
    one lattice cell: floor(x) is one integer), else the rule's [-1, 1]."""
    lo, hi = PRIMITIVES["hashgrad"].interval(*args, attr=attr)
    one = np.ones_like(lo, bool)
    for a in args:
        one &= (a[0] == a[1]) & np.isfinite(a[0])
    if np.any(one):
        pts = [a[0][one] for a in args]
        val = PRIMITIVES["hashgrad"].numpy(*pts, attr=attr)
        lo, hi = lo.copy(), hi.copy()
        lo[one] = val
        hi[one] = val
    return lo, hi


def widen(v, k, eps, tiny, exact_int):
    """v widened by k ulps (eps: the unit roundoff's 2x, tiny: a subnormal's error), never
    across 0 (round-to-nearest and faithful libm results keep the sign of the exact value)."""
    mag = np.maximum(np.abs(v[0]), np.abs(v[1]))
    e = k * (eps * mag + tiny)
    if exact_int:
        # integer operands (lattice coordinates) give an exact float32 integer
        e = np.where((v[0] == v[1]) & (np.floor(v[0]) == v[0]) & (mag <= 2.0 ** 24), 0.0, e)
    return (np.where(v[0] >= 0, np.maximum(v[0] - e, 0.0), v[0] - e),
            np.where(v[1] <= 0, np.minimum(v[1] + e, 0.0), v[1] + e))


def natural(n, args, m, coords, eps, tiny, memo):
    """(interval, may-be-NaN) of one node from its arguments' (widened) intervals, widened by
    the node's own rounding: the rule of the docstring, shared by every pass."""
    if n.op == "const":
        v = (np.full(m, n.attr), np.full(m, n.attr))
        bad = np.full(m, not math.isfinite(n.attr))
    elif n.op == "var":
        v = coords[n.attr]
        bad = np.zeros(m, bool)
    else:
        vs = [a[0] for a in args]
        bad = args[0][1]
        for a in args[1:]:
            bad = bad | a[1]
        if n.op == "mul" and n.args[0] is n.args[1]:     # a square
            alo, ahi = vs[0]
            sq = np.maximum(alo * alo, ahi * ahi)
            v = (np.where((alo <= 0) & (ahi >= 0), 0.0, np.minimum(alo * alo, ahi * ahi)), sq)
        elif n.op == "hashgrad":
            v = _hashgrad(vs, n.attr)
        else:
            v = PRIMITIVES[n.op].interval(*vs, attr=n.attr)
        v = (np.where(np.isnan(v[0]), -np.inf, v[0]), np.where(np.isnan(v[1]), np.inf, v[1]))
        if n.op in ("sqrt", "log", "pow"):
            bad = bad | (vs[0][0] < 0)
        elif n.op in ("gridsample", "gridgrad") and _grid_has_nan(n.attr[0], memo):
            bad = np.ones(m, bool)
    k = ULPS.get(n.op, 0.0)
    if k:
        v = widen(v, k, eps, tiny, n.op in _EXACT_ON_INTEGERS)
    bad = bad | ~(np.abs(v[0]) <= FLT_SAFE) | ~(np.abs(v[1]) <= FLT_SAFE)
    return v, bad


def box_coords(lo, hi):
    lo = np.atleast_2d(np.asarray(lo, np.float64))
    hi = np.atleast_2d(np.asarray(hi, np.float64))
    return lo.shape[0], {c: (lo[:, i], hi[:, i]) for i, c in enumerate("xyz")}


def natural_pass(order, lo, hi, eps=EPS32, tiny=TINY32):
    """{id: (interval, may_be_nan)} over `order` (arguments first), boxes [lo, hi]."""
    m, coords = box_coords(lo, hi)
    out: dict[int, tuple] = {}
    memo: dict = {}
    with np.errstate(all="ignore"):
        for n in order:
            out[id(n)] = natural(n, [out[id(a)] for a in n.args], m, coords, eps, tiny, memo)
    return out


def float32_bounds(node, lo, hi):
    """(upper bound, may_be_nan) of the float32 evaluation of `node` over boxes [lo, hi]
    (each (M, 3)), vectorised: for every box, the value the compiled float32 code returns at
    any float32 point of the box is <= upper bound, or may_be_nan is True. The natural
    (interval-rule) bound only; build_grid adds centred forms and refinement."""
    r = natural_pass(topo_order([node]), lo, hi)[id(node)]
    return r[0][1], r[1]
