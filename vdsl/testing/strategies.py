"""Hypothesis strategies: points where to test a field, and random well-typed expressions.

`points(bounds)` draws points (NumPy arrays of shape (3,)) in a box; with `field=` and a
`margin`, only points at least that far from the field's kinks (vdsl/testing/kinks.py).
`expressions(kind)` draws .vol expression text of a kind, built from the language's forms
(those that are primitives of vdsl/ir/primitives.py, and the linear-algebra, CSG and implicit
forms), and `ir_expressions()` draws scalar IR nodes straight from the primitive table, for
users who extend the language or fuzz code that embeds vdsl's output.
"""
from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from vdsl.testing.bounds import DEFAULT
from vdsl.testing.kinks import distance_to_kinks, kinks


def points(bounds=DEFAULT, *, field=None, margin: float = 0.0):
    """Points (3,) in the box bounds = (lo, hi); with field (a compiled Field or FieldIR) and
    margin > 0, at least `margin` from its kinks (estimated)."""
    lo, hi = (np.asarray(b, float) for b in bounds)
    coord = [st.floats(float(a), float(b), allow_nan=False, allow_infinity=False)
             for a, b in zip(lo, hi)]
    s = st.tuples(*coord).map(lambda t: np.array(t, dtype=np.float64))
    if field is not None and margin > 0:
        fir = getattr(field, "ir", field)
        k = kinks(list(fir.value))
        s = s.filter(lambda p: distance_to_kinks(k, p[None])[0] >= margin)
    return s


def point_arrays(bounds=DEFAULT, n: int = 16):
    """(n, 3) arrays of points in bounds (for the batched checks)."""
    return st.lists(points(bounds), min_size=n, max_size=n).map(np.stack)


# ---- .vol expressions by kind ----------------------------------------------------------------
# Each rule: (result kind, argument kinds, template). Arguments are drawn recursively; numbers
# stay moderate and every form is used inside its domain (sqrt and log get positive arguments,
# divisions stay away from 0), so a generated program compiles and evaluates finitely.

_RULES = [
    ("scalar", (), "x.x"), ("scalar", (), "x.y"), ("scalar", (), "x.z"),
    ("scalar", ("scalar", "scalar"), "({0} + {1})"),
    ("scalar", ("scalar", "scalar"), "({0} - {1})"),
    ("scalar", ("scalar", "scalar"), "({0} * {1})"),
    ("scalar", ("scalar", "scalar"), "({0} / (1.5 + sin({1})))"),
    ("scalar", ("scalar",), "sin({0})"), ("scalar", ("scalar",), "cos({0})"),
    ("scalar", ("scalar",), "abs({0})"), ("scalar", ("scalar",), "tanh({0})"),
    ("scalar", ("scalar",), "exp(0.25 * sin({0}))"),
    ("scalar", ("scalar",), "sqrt(0.5 + {0} * {0})"),
    ("scalar", ("scalar",), "log(1 + {0} * {0})"),
    ("scalar", ("scalar", "scalar"), "atan2({0}, {1})"),
    ("scalar", ("scalar", "scalar"), "pow(1 + {0} * {0}, 0.5 * cos({1}))"),
    ("scalar", ("scalar",), "clamp({0}, -0.5, 0.5)"),
    ("scalar", ("scalar",), "ramp({0}, -0.25, 0.75)"),
    ("scalar", ("scalar", "scalar"), "union({0}, {1})"),
    ("scalar", ("scalar", "scalar"), "intersect({0}, {1})"),
    ("scalar", ("vector", "vector"), "dot({0}, {1})"),
    ("scalar", ("vector",), "length({0})"),
    ("scalar", ("sdf",), "{0}"),
    ("sdf", (), "sphere(radius = {r})"), ("sdf", (), "plane(normal = (0, 1, 0))"),
    ("sdf", (), "cylinder(radius = {r})"),
    ("sdf", ("sdf",), "translate({0}, ({a}, {b}, {c}))"),
    ("sdf", ("sdf",), "rotate({0}, axis = (1, 0, 0), angle = {a})"),
    ("sdf", ("sdf",), "scale({0}, {r})"),
    ("vector", (), "x"),
    ("vector", ("vector", "vector"), "({0} + {1})"),
    ("vector", ("scalar", "vector"), "({0} * {1})"),
    ("vector", ("vector", "vector"), "cross({0}, {1})"),
    ("vector", ("scalar",), "grad({0})"),
    ("color", ("scalar", "scalar", "scalar"), "rgb({0}, {1}, {2})"),
    ("matrix", ("vector", "vector"), "outer({0}, {1})"),
    ("matrix", ("vector",), "grad({0})"),
]
KINDS = ("scalar", "sdf", "vector", "color", "matrix")
_num = st.floats(-1.5, 1.5, allow_nan=False).map(lambda v: f"{v:.3g}")
_pos = st.floats(0.3, 1.5, allow_nan=False).map(lambda v: f"{v:.3g}")


@st.composite
def expressions(draw, kind: str = "scalar", depth: int = 4):
    """.vol text of an expression of `kind` in x (type-correct by construction)."""
    rules = [r for r in _RULES if r[0] == kind and (depth > 0 or not r[1])]
    if not rules:                    # no leaf of this kind: take the shallowest rule
        rules = [min((r for r in _RULES if r[0] == kind), key=lambda r: len(r[1]))]
    _, args, text = draw(st.sampled_from(rules))
    subs = [draw(expressions(a, max(depth - 1, 0))) for a in args]
    return text.format(*subs, r=draw(_pos), a=draw(_num), b=draw(_num), c=draw(_num))


@st.composite
def programs(draw, kind: str = "scalar", depth: int = 4):
    """A one-field .vol script `KIND f = EXPR`."""
    return f"{kind} f = {draw(expressions(kind, depth))}\n"


# ---- IR expressions from the primitive table -----------------------------------------------

def _ir_ops():
    from vdsl.ir import build as B
    from vdsl.ir.node import make
    # the table's scalar operations with domain-safe wrappers (as tests/ir/strategies.py)
    return {
        1: {"neg": B.neg, "sin": B.sin, "cos": B.cos, "abs": B.abs_, "floor": B.floor,
            "exp": lambda a: B.exp(B.mul(0.25, B.sin(a))),
            "sqrt": lambda a: B.sqrt(B.add(0.5, B.mul(a, a))),
            "log": lambda a: B.log(B.add(1.0, B.mul(a, a))),
            "tan": lambda a: B.tan(B.mul(0.3, B.sin(a))),
            "tanh": lambda a: make("tanh", (B.mul(2.0, a),))},
        2: {"add": B.add, "sub": B.sub, "mul": B.mul, "min": B.min_, "max": B.max_,
            "div": lambda a, b: B.div(a, B.add(1.5, B.sin(b))),
            "pow": lambda a, b: B.pow_(B.add(1.0, B.mul(a, a)), B.mul(0.5, B.cos(b))),
            "gt": B.gt, "ge": B.ge, "atan2": lambda a, b: make("atan2", (a, b))},
        3: {"select": lambda c, a, b: B.select(B.gt(c, a), a, b)},
    }


@st.composite
def ir_expressions(draw, max_ops: int = 12):
    """A scalar IR node in x, y, z built from the primitive table's operations."""
    from vdsl.ir import build as B
    from vdsl.ir.node import VARS
    ops = _ir_ops()
    table = [(k, name) for k in sorted(ops) for name in sorted(ops[k])]
    pool = list(VARS) + [B._n(draw(st.floats(-2, 2, allow_nan=False)))]
    for _ in range(draw(st.integers(1, max_ops))):
        k, name = draw(st.sampled_from(table))
        pool.append(ops[k][name](*(draw(st.sampled_from(pool)) for _ in range(k))))
    out = pool[-1]
    for extra in pool[-3:-1]:
        out = B.add(out, B.mul(0.5, extra))
    return out
