"""The reference evaluator: NumPy float64 over the DAG, the oracle every backend is tested against."""
from __future__ import annotations

import numpy as np

from vdsl.ir.node import topo_order
from vdsl.ir.primitives import PRIMITIVES


def evaluate(roots, points) -> list[np.ndarray]:
    """Values of each root at points (N, 3), as float64 arrays of shape (N,)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = pts.shape[0]
    coords = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}
    vals: dict[int, np.ndarray] = {}
    for node in topo_order(roots):
        if node.op == "const":
            v = np.full(n, node.attr, dtype=np.float64)
        elif node.op == "var":
            v = coords[node.attr]
        else:
            prim = PRIMITIVES[node.op]
            v = prim.numpy(*(vals[id(a)] for a in node.args), attr=node.attr)
        vals[id(node)] = v
    return [vals[id(r)] for r in roots]


def interval(roots, lo, hi) -> list[tuple[np.ndarray, np.ndarray]]:
    """Conservative bounds of each root over boxes [lo, hi] (each (M, 3)), vectorised over boxes."""
    lo = np.atleast_2d(np.asarray(lo, dtype=np.float64))
    hi = np.atleast_2d(np.asarray(hi, dtype=np.float64))
    m = lo.shape[0]
    coords = {c: (lo[:, i], hi[:, i]) for i, c in enumerate("xyz")}
    vals: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for node in topo_order(roots):
        if node.op == "const":
            v = (np.full(m, node.attr), np.full(m, node.attr))
        elif node.op == "var":
            v = coords[node.attr]
        else:
            prim = PRIMITIVES[node.op]
            v = prim.interval(*(vals[id(a)] for a in node.args), attr=node.attr)
            # an interval rule may produce NaN bounds (inf - inf): widen to the whole line
            v = (np.where(np.isnan(v[0]), -np.inf, v[0]), np.where(np.isnan(v[1]), np.inf, v[1]))
        vals[id(node)] = v
    return [vals[id(r)] for r in roots]
