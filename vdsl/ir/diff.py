"""Symbolic differentiation on the DAG: reverse accumulation, one sweep per output, memoised.

Each primitive's table entry gives its vector-Jacobian product; `gradient` walks the DAG once,
users before arguments, accumulating adjoints per node (a dict keyed by node: the memo), so a
shared subexpression is differentiated once however often it is used, and nothing recurses.
The result is a DAG that shares the primal: its size is the cheap-gradient bound's business
(docs/differentiation.md records the measured ratios).
"""
from __future__ import annotations

from vdsl.ir import build as B
from vdsl.ir.node import VARS, Node, topo_order
from vdsl.ir.primitives import PRIMITIVES


def _depends(order: list[Node]) -> set[int]:
    """Ids of the nodes that depend on a variable (only those carry derivatives)."""
    dep: set[int] = set()
    for n in order:
        if n.op == "var" or any(id(a) in dep for a in n.args):
            dep.add(id(n))
    return dep


def gradient(root: Node, wrt: tuple[Node, ...] = VARS) -> tuple[Node, ...]:
    """(d root/d x, d root/d y, d root/d z) as IR nodes."""
    order = topo_order([root])
    dep = _depends(order)
    adjoint: dict[int, Node] = {id(root): B.ONE}
    for node in reversed(order):
        g = adjoint.get(id(node))
        if g is None or not node.args:
            continue
        contribs = PRIMITIVES[node.op].vjp(node, g)
        for arg, c in zip(node.args, contribs):
            if c is None or id(arg) not in dep:
                continue
            prev = adjoint.get(id(arg))
            adjoint[id(arg)] = c if prev is None else B.add(prev, c)
    return tuple(adjoint.get(id(v), B.ZERO) for v in wrt)


def jacobian(components: tuple[Node, ...]) -> tuple[Node, ...]:
    """grad of a vector field as a row-major 3x3 matrix M[i][j] = d v_j / d x_i.

    This is the ∇X of eq. 1.12: (∇h)_i = Σ_j (∇X)_ij ((∇g)∘X)_j, i.e. ∇h = (∇X)·((∇g)∘X).
    """
    cols = [gradient(c) for c in components]  # cols[j][i] = d v_j / d x_i
    return tuple(cols[j][i] for i in range(3) for j in range(3))
