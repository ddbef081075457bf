"""One generic rewriter: bottom-up over the DAG, a rule table per opcode, memoised per node.

`rewrite(roots, rules, leaf)` rebuilds every reachable node from its rewritten arguments and
offers the result to the rules registered for its opcode; a rule returns a replacement node or
None. A replacement is normalised in turn (rules compose to a fixed point). `leaf` may replace
variables and constants first (that is how composition substitutes X for x).

Two memos, both per node: `subst` maps an original node to its rebuilt self; `normal` maps any
node to its normal form under the rules (a property of the node alone, so it is shared by
every node that reaches it). Walks are iterative: deep DAGs need no recursion.
"""
from __future__ import annotations

from typing import Callable, Iterable

from vdsl.ir.node import Node, make

Rule = Callable[[Node], "Node | None"]
MAX_CHAIN = 64


def _post_order(root: Node, done: dict[int, Node]) -> list[Node]:
    """Nodes below root not yet in `done`, arguments first."""
    out: list[Node] = []
    seen: set[int] = set()
    stack = [(root, False)]
    while stack:
        node, expanded = stack.pop()
        if expanded:
            out.append(node)
            continue
        if id(node) in done or id(node) in seen:
            continue
        seen.add(id(node))
        stack.append((node, True))
        stack.extend((a, False) for a in node.args if id(a) not in done and id(a) not in seen)
    return out


class Rewriter:
    def __init__(self, rules: dict[str, list[Rule]]):
        self.rules = rules
        self.normal: dict[int, Node] = {}
        self._keep: list[Node] = []  # keeps memo keys alive, so ids are never reused

    def normalise(self, root: Node) -> Node:
        for node in _post_order(root, self.normal):
            args = tuple(self.normal[id(a)] for a in node.args)
            cur = node if all(x is y for x, y in zip(args, node.args)) else make(node.op, args, node.attr)
            for _ in range(MAX_CHAIN):
                out = None
                for rule in self.rules.get(cur.op, ()):
                    out = rule(cur)
                    if out is not None and out is not cur:
                        break
                    out = None
                if out is None:
                    break
                cur = self.normalise(out) if any(id(a) not in self.normal for a in out.args) else out
                if id(cur) in self.normal:
                    cur = self.normal[id(cur)]
                    break
            self.normal[id(node)] = cur
            self.normal[id(cur)] = cur
            self._keep.extend((node, cur))
        return self.normal[id(root)]


def rewrite(roots: Iterable[Node], rules: dict[str, list[Rule]],
            leaf: Callable[[Node], "Node | None"] | None = None,
            rewriter: Rewriter | None = None) -> list[Node]:
    roots = list(roots)
    rw = rewriter or Rewriter(rules)
    if leaf is None:
        return [rw.normalise(r) for r in roots]
    subst: dict[int, Node] = {}
    keep: list[Node] = []
    for root in roots:
        for node in _post_order(root, subst):
            if not node.args:
                new = leaf(node) or node
            else:
                args = tuple(subst[id(a)] for a in node.args)
                new = node if all(x is y for x, y in zip(args, node.args)) else make(node.op, args, node.attr)
            subst[id(node)] = rw.normalise(new)
            keep.append(node)
    return [subst[id(r)] for r in roots]


def substitute(roots: Iterable[Node], mapping: dict[str, Node]) -> list[Node]:
    """Replace the variables x, y, z by nodes: composition f(X) (eq. 1.11)."""
    return rewrite(roots, {}, leaf=lambda n: mapping.get(n.attr) if n.op == "var" else None)
