"""Random well-typed IR expressions, generated from the primitive table (hypothesis)."""
from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from vdsl.ir import build as B
from vdsl.ir.node import VARS, make
from vdsl.ir.primitives import PRIMITIVES

# How far a point is from where each operation is not differentiable (None: smooth everywhere
# on its domain). The gradient test skips points closer than a margin to any kink.
KINKS = {
    "abs": lambda a: np.abs(a),
    "min": lambda a, b: np.abs(a - b),
    "max": lambda a, b: np.abs(a - b),
    "min_ordered": lambda a, b: np.abs(a - b),     # min/max as ir/guards.py relabels them
    "max_ordered": lambda a, b: np.abs(a - b),
    "floor": lambda a: np.abs(a - np.round(a)),
    "gt": lambda a, b: np.abs(a - b),
    "ge": lambda a, b: np.abs(a - b),
    "select": lambda c, a, b: np.full_like(a, np.inf),  # c is 0/1 from comparisons: their kinks count
    "hashgrad": lambda a, b, c: np.minimum(np.minimum(np.abs(a - np.round(a)), np.abs(b - np.round(b))),
                                           np.abs(c - np.round(c))),
    "sqrt": lambda a: a,        # kink (and domain edge) at 0
    "log": lambda a: a,         # domain edge at 0
    "pow": lambda a, b: a,      # a > 0 required for real powers
    "tan": lambda a: np.abs(np.cos(a)),
    "div": lambda a, b: np.abs(b),
    # atan2(y, x) jumps across the negative x axis and is undefined at the origin: distance to
    # that closed half-line
    "atan2": lambda y, x: np.where(x > 0, np.hypot(x, y), np.abs(y)),
    # piecewise polynomial in each voxel: kinks on every voxel face; never generated here,
    # tested against finite differences in tests/ir/test_gridded.py
    "gridsample": lambda x, y, z: np.zeros_like(x),
    "gridgrad": lambda x, y, z: np.zeros_like(x),
}
SMOOTH = {"add", "sub", "mul", "neg", "exp", "sin", "cos", "tanh", "assume"}

# Domain-safe wrappers so generated expressions stay finite and moderate.
UNARY = {
    "neg": B.neg, "sin": B.sin, "cos": B.cos, "abs": B.abs_, "floor": B.floor,
    "exp": lambda a: B.exp(B.mul(0.25, B.sin(a))),
    "sqrt": lambda a: B.sqrt(B.add(0.5, B.mul(a, a))),
    "log": lambda a: B.log(B.add(1.0, B.mul(a, a))),
    "tan": lambda a: B.tan(B.mul(0.3, B.sin(a))),
    "tanh": lambda a: make("tanh", (B.mul(2.0, a),)),
}
BINARY = {
    "add": B.add, "sub": B.sub, "mul": B.mul, "min": B.min_, "max": B.max_,
    "div": lambda a, b: B.div(a, B.add(1.5, B.sin(b))),
    "pow": lambda a, b: B.pow_(B.add(1.0, B.mul(a, a)), B.mul(0.5, B.cos(b))),
    "gt": B.gt, "ge": B.ge,
    "atan2": lambda a, b: make("atan2", (a, b)),   # every quadrant and the cut (kink distance)
}


@st.composite
def expressions(draw, max_ops: int = 12, ops=None):
    """A random scalar expression in x, y, z using the table's operations."""
    pool = list(VARS) + [B._n(draw(st.floats(-2, 2, allow_nan=False)))]
    n = draw(st.integers(1, max_ops))
    un = sorted(UNARY) if ops is None else [o for o in sorted(UNARY) if o in ops]
    bi = sorted(BINARY) + ["select", "hashgrad"] if ops is None else [o for o in sorted(BINARY) if o in ops]
    for _ in range(n):
        choice = draw(st.sampled_from(un + bi))
        pick = lambda: draw(st.sampled_from(pool))  # noqa: E731
        if choice in UNARY:
            node = UNARY[choice](pick())
        elif choice in BINARY:
            node = BINARY[choice](pick(), pick())
        elif choice == "select":
            node = B.select(B.gt(pick(), pick()), pick(), pick())
        else:
            node = make("hashgrad", (B.floor(pick()), B.floor(pick()), B.floor(pick())),
                        (draw(st.integers(0, 9)), draw(st.integers(0, 2))))
        pool.append(node)
    # combine the last few so most of the pool is used
    out = pool[-1]
    for extra in pool[-3:-1]:
        out = B.add(out, B.mul(0.5, extra))
    return out


def points(seed: int, n: int = 64, scale: float = 1.5) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-scale, scale, size=(n, 3))


def kink_distance(root, pts) -> np.ndarray:
    """Smallest distance of each point to a kink of any operation in root's DAG."""
    from vdsl.ir.evaluate import evaluate
    from vdsl.ir.node import topo_order
    nodes = [n for n in topo_order([root]) if n.op in KINKS]
    if not nodes:
        return np.full(len(pts), np.inf)
    args = sorted({id(a): a for n in nodes for a in n.args}.items())
    vals = dict(zip([k for k, _ in args], evaluate([a for _, a in args], pts)))
    d = np.full(len(pts), np.inf)
    for n in nodes:
        d = np.minimum(d, KINKS[n.op](*[vals[id(a)] for a in n.args]))
    return d
