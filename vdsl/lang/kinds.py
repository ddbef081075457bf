"""Field kinds (seed 1.1) and THE algebra rule table (seed 1.3).

RULES maps (operator, left kind, right kind) -> result; a missing key is a kind error. Unary
minus is keyed ('neg', kind, None). The result 'sdf?' means: an sdf when the scalar operand is
a constant (a dilation f + c keeps distances, eq. 10.5), otherwise a scalar.
"""
from __future__ import annotations

KINDS = ("scalar", "vector", "matrix", "color", "sdf")
FIELD_KINDS = frozenset(KINDS)
SDF_IF_CONST = "sdf?"

_S, _V, _M, _C, _D = KINDS


def _build() -> dict[tuple[str, str, str | None], str]:
    r: dict[tuple[str, str, str | None], str] = {}
    for k in (_S, _V, _M, _C):                     # like kinds add and subtract
        r["+", k, k] = r["-", k, k] = k
    for k in (_S, _V, _M, _C):                     # scalar times any kind (eqs. 1.4-1.6)
        r["*", _S, k] = r["*", k, _S] = k
        r["/", k, _S] = k                          # any kind over a scalar
    r["*", _C, _C] = _C                            # colors multiply per component
    r["@", _M, _V] = _V                            # eq. 1.7
    r["@", _V, _M] = _V                            # eq. 1.8
    r["@", _M, _M] = _M                            # eq. 1.9
    r["^", _S, _S] = _S
    for k in (_S, _V, _M, _C):
        r["neg", k, None] = k
    # An sdf is a scalar wherever a scalar is expected: every scalar rule also takes an sdf
    # and gives what it gives for a scalar ...
    for (op, a, b), res in list(r.items()):
        if a == _S:
            r.setdefault((op, _D, b), res)
        if b == _S:
            r.setdefault((op, a, _D), res)
        if a == _S and b == _S:
            r.setdefault((op, _D, _D), res)
    # ... except what keeps distances: -d is the sdf of the complement, d +- c and c +- d
    # dilate (c a constant; eq. 10.5). Sums of two sdfs are not distances.
    r["neg", _D, None] = _D
    for op in "+-":
        r[op, _D, _S] = SDF_IF_CONST
        r[op, _S, _D] = SDF_IF_CONST
    return r


RULES = _build()

# What each operator allows, quoted by kind errors ("the rule broken").
OP_RULES = {
    "+": "'+' adds like kinds (scalar+scalar, vector+vector, matrix+matrix, color+color)",
    "-": "'-' subtracts like kinds (scalar-scalar, vector-vector, matrix-matrix, color-color)",
    "*": "'*' multiplies a scalar with any kind, or two colors per component",
    "/": "'/' divides any kind by a scalar",
    "@": "'@' is matrix@vector, vector@matrix or matrix@matrix",
    "^": "'^' raises a scalar to a scalar power",
    "neg": "unary '-' negates any field",
}

_HINTS = {
    ("*", _V, _V): "use dot(v, w), cross(v, w) or outer(v, w)",
    ("*", _M, _V): "use m @ v",
    ("*", _V, _M): "use v @ m",
    ("*", _M, _M): "use m @ n",
    ("/", _S, _V): "divide by a scalar, e.g. a component v.x or length(v)",
    ("^", _V, _S): "raise components, e.g. v.x ^ 2, or use dot(v, v)",
}


def accepts(expected: str, actual: str) -> bool:
    """May a value of kind `actual` stand where `expected` is asked for?"""
    if expected == actual or expected == "any" and actual in FIELD_KINDS:
        return True
    if "|" in expected:
        return any(accepts(e, actual) for e in expected.split("|"))
    return expected == _S and actual == _D


def binary(op: str, left: str, right: str, right_const: bool = False,
           left_const: bool = False) -> str | None:
    """Result kind of `left op right`, or None when the table has no such rule."""
    res = RULES.get((op, left, right))
    if res == SDF_IF_CONST:
        other_const = right_const if left == _D else left_const
        return _D if other_const else _S
    return res


def unary(op: str, kind: str) -> str | None:
    return RULES.get(("neg", kind, None))


def kind_error_message(op: str, left: str, right: str | None) -> str:
    if op == "neg":
        return f"cannot negate a {left}: {OP_RULES['neg']}"
    msg = f"cannot apply '{op}' to {left} and {right}: {OP_RULES[op]}"
    hint = _HINTS.get((op, left, right))
    return f"{msg}; {hint}" if hint else msg


def table_markdown() -> str:
    """The rule table as shown in docs/language.md (a test compares the two)."""
    rows = ["| operator | left | right | result |", "|---|---|---|---|"]
    order = ["+", "-", "*", "/", "@", "^", "neg"]
    for (op, a, b), res in sorted(RULES.items(), key=lambda kv: (order.index(kv[0][0]),
                                                                 KINDS.index(kv[0][1]),
                                                                 KINDS.index(kv[0][2])
                                                                 if kv[0][2] else -1)):
        shown = "sdf if the scalar is a constant, else scalar" if res == SDF_IF_CONST else res
        opname = "unary -" if op == "neg" else f"`{op}`"
        rows.append(f"| {opname} | {a} | {b or ''} | {shown} |")
    return "\n".join(rows)
