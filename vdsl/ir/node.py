"""Hash-consed IR nodes: structurally equal means identical.

A Node is one scalar operation: an opcode from the primitive table, its argument nodes and a
hashable attribute (the value of a constant, the name of a variable, an exponent, a seed).
`make` returns the existing node when an equal one is alive, so common subexpressions are
shared by construction and every pass can memoise on the node itself (identity == structure).

Vector, matrix and colour values never appear here: lowering splits them into components.
"""
from __future__ import annotations

import math
import weakref

_table: "weakref.WeakValueDictionary[tuple, Node]" = weakref.WeakValueDictionary()
_counter = 0


def _attr_key(attr):
    # 0.0 and -0.0 (and NaN payloads) must stay distinct constants: key floats by their bits.
    if isinstance(attr, float):
        return ("f", attr.hex() if not math.isnan(attr) else "nan")
    return attr


class Node:
    __slots__ = ("op", "args", "attr", "uid", "__weakref__")

    op: str
    args: tuple["Node", ...]
    attr: object
    uid: int  # creation order: a deterministic, structure-respecting sort key

    def __repr__(self) -> str:
        if self.op == "const":
            return repr(self.attr)
        if self.op == "var":
            return str(self.attr)
        inner = ", ".join(f"#{a.uid}" for a in self.args)
        extra = f"; {self.attr!r}" if self.attr is not None else ""
        return f"#{self.uid}={self.op}({inner}{extra})"

    # Nodes are interned, so the default identity hash/eq are the structural ones.

    @property
    def is_const(self) -> bool:
        return self.op == "const"

    @property
    def value(self) -> float:
        assert self.op == "const"
        return self.attr  # type: ignore[return-value]


def make(op: str, args: tuple[Node, ...] = (), attr=None) -> Node:
    """The one constructor: intern (op, args, attr)."""
    global _counter
    key = (op, tuple(id(a) for a in args), _attr_key(attr))
    node = _table.get(key)
    if node is not None:
        return node
    node = Node.__new__(Node)
    node.op = op
    node.args = tuple(args)
    node.attr = attr
    _counter += 1
    node.uid = _counter
    _table[key] = node
    return node


def const(v: float) -> Node:
    return make("const", (), float(v))


def var(name: str) -> Node:
    assert name in ("x", "y", "z")
    return make("var", (), name)


X, Y, Z = var("x"), var("y"), var("z")
VARS = (X, Y, Z)


def topo_order(roots, args=None) -> list[Node]:
    """Every node reachable from roots, arguments before users (iterative, no recursion).
    args(node): the nodes to visit below it (default node.args)."""
    seen: set[int] = set()
    order: list[Node] = []
    stack: list[tuple[Node, bool]] = [(r, False) for r in reversed(list(roots))]
    while stack:
        node, done = stack.pop()
        if done:
            order.append(node)
            continue
        if id(node) in seen:
            continue
        seen.add(id(node))
        stack.append((node, True))
        for a in reversed(node.args if args is None else args(node)):
            if id(a) not in seen:
                stack.append((a, False))
    return order


def count_nodes(roots) -> int:
    return len(topo_order(roots))
