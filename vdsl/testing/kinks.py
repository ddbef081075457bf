"""Where a field is not smooth: the switch surfaces of its IR DAG.

Every non-smooth operation of the primitive table switches on a scalar `s` built from its
arguments, and is smooth where s != 0: abs at its argument, min/max at a - b, the comparisons
(and with them select, mask, step, ramp, clamp, sign) at a - b, floor at the integers, sqrt
and log at 0 (normalize, length and the guards of `safe` divisions reduce to these), pow at a
zero base (a^0.7 has an infinite slope there), div at a zero denominator, tan at its poles,
atan2 at the origin and on its cut (the negative x axis), and a gridded field on the faces of
its grid's cells. CPT, NPT and redistance have no primitive of their own: their medial axis
(where the closest point jumps) shows up as the switch of a min/max, or as the zero of the
|grad f| inside their normalisation, which these rules already catch.

`distance_to_kinks` estimates, per point, how far the nearest switch surface is, to first
order: |s| / |grad s| (for floor, |a - round(a)| / |grad a|), or to second order where that is
smaller (sqrt(2 |s| / |s''|): where the slope vanishes), with grad s by central differences of the NumPy reference (one
evaluation of the DAG over 7 points per point). It is an estimate, not a bound: where s is
strongly curved the true distance may be smaller; callers keep a factor of safety.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vdsl.ir import gridref as G
from vdsl.ir.evaluate import evaluate
from vdsl.ir.node import Node, topo_order


def _frac(a):
    """(a - round(a), a): a switch at every integer, measured against the slope of a itself
    (a - round(a) jumps halfway between, where its difference quotient means nothing)."""
    return (a - np.round(a), a)


def _pow_switch(a, b, node):
    e = node.args[1]
    if e.op == "const" and float(e.attr).is_integer() and e.attr >= 0:
        return []                       # a^n, n = 0, 1, 2, ...: a polynomial, smooth
    return [a]


def _atan2_switch(y, x, node):
    # the origin, and the cut: y = 0 where x < 0 (away from it, the distance to the origin);
    # measured against y's own slope there (|y| has no central-difference slope at y = 0)
    return [(np.where(x < 0, np.abs(y), np.hypot(x, y)), np.where(x < 0, y, np.hypot(x, y)))]


def _grid_switch(x, y, z, node):
    """Cell faces: piecewise-polynomial interpolation changes piece at integer cell coordinates
    (the FD gradient of a grid, which samples at c +- n, too)."""
    g = G.grid(node.attr[0])
    pts = np.stack([x, y, z], axis=1)
    fr = getattr(g, "frustum", None)
    if fr is not None:
        c = fr.world_to_cell(pts)
    else:
        h = g.header
        c = (pts - np.array(h.origin[:], float)) / np.array(h.voxel_size[:], float)
        # in world units along each axis
        vs = np.array(h.voxel_size[:], float)
        return [(_frac(c[:, i])[0] * vs[i], c[:, i] * vs[i]) for i in range(3)]
    return [_frac(c[:, i]) for i in range(3)]


# op -> (values of the arguments, node) -> the switch functions s (kink where s = 0)
SWITCHES = {
    "abs": lambda a, n: [a],
    "min": lambda a, b, n: [a - b],
    "max": lambda a, b, n: [a - b],
    "min_ordered": lambda a, b, n: [a - b],      # min/max as ir/guards.py relabels them
    "max_ordered": lambda a, b, n: [a - b],
    "gt": lambda a, b, n: [a - b],
    "ge": lambda a, b, n: [a - b],
    "floor": lambda a, n: [_frac(a)],
    "sqrt": lambda a, n: [a],
    "log": lambda a, n: [a],
    "pow": _pow_switch,
    "div": lambda a, b, n: [b],
    "tan": lambda a, n: [np.cos(a)],
    "atan2": _atan2_switch,
    "gridsample": _grid_switch,
    "gridgrad": _grid_switch,
}
# smooth everywhere on their domain; `select` switches only where its condition (a comparison,
# listed above) does; hashgrad reads floor()ed lattice coordinates (floor is listed)
SMOOTH = frozenset({"const", "var", "add", "sub", "mul", "neg", "exp", "sin", "cos", "tanh",
                    "assume", "select", "hashgrad"})


@dataclass(frozen=True)
class Kinks:
    """The switch sites of a DAG, ready to be measured at points."""
    nodes: tuple[Node, ...]

    @property
    def ops(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for n in self.nodes:
            out[n.op] = out.get(n.op, 0) + 1
        return out

    def __bool__(self) -> bool:
        return bool(self.nodes)

    def distance(self, points, step: float = 1e-6) -> np.ndarray:
        return distance_to_kinks(self, points, step)


def kinks(roots) -> Kinks:
    """The switch sites reachable from roots (a node, a FieldIR's value or grad, a list)."""
    if isinstance(roots, Node):
        roots = [roots]
    nodes = tuple(n for n in topo_order(list(roots)) if n.op in SWITCHES)
    unknown = {n.op for n in topo_order(list(roots))} - SMOOTH - set(SWITCHES)
    if unknown:   # a new primitive must say where it switches: fail loudly, never skip nothing
        raise ValueError(f"vdsl.testing.kinks: no switch rule for {sorted(unknown)}")
    return Kinks(nodes)


def switch_values(k: Kinks, points) -> tuple[np.ndarray, np.ndarray]:
    """(s, g), each (N, S): every switch function s of every site at points (N, 3), and the
    continuous function g whose slope measures it (g = s but for floor-like switches)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not k.nodes:
        return np.zeros((len(pts), 0)), np.zeros((len(pts), 0))
    args = list({id(a): a for n in k.nodes for a in n.args}.values())
    vals = dict(zip((id(a) for a in args), evaluate(args, pts)))
    cols, slopes = [], []
    with np.errstate(all="ignore"):
        for n in k.nodes:
            for sw in SWITCHES[n.op](*(vals[id(a)] for a in n.args), n):
                s, g = sw if isinstance(sw, tuple) else (sw, sw)
                cols.append(s)
                slopes.append(g)
    if not cols:
        return np.zeros((len(pts), 0)), np.zeros((len(pts), 0))
    return np.stack(cols, axis=1), np.stack(slopes, axis=1)


def distance_to_kinks(k, points, step: float = 1e-6) -> np.ndarray:
    """Per point (N,), the estimated distance to the nearest switch surface (inf: none):
    min over sites of |s| / |grad s|, grad s by central differences of step `step`. A NaN
    switch value (outside an operation's domain) counts as distance 0, an infinite one as
    infinitely far."""
    if not isinstance(k, Kinks):
        k = kinks(k)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(pts)
    if not k.nodes or n == 0:
        return np.full(n, np.inf)
    offs = np.concatenate([np.zeros((1, 3)), step * np.eye(3), -step * np.eye(3)])
    allp = (pts[None, :, :] + offs[:, None, :]).reshape(-1, 3)
    s, g = switch_values(k, allp)
    s, g = s.reshape(7, n, -1), g.reshape(7, n, -1)
    with np.errstate(all="ignore"):
        grad = (g[1:4] - g[4:7]) / (2 * step)              # (3, N, S)
        gnorm = np.sqrt((grad ** 2).sum(axis=0))
        d = np.abs(s[0]) / gnorm
        d = np.where(gnorm == 0, np.where(s[0] == 0, 0.0, np.inf), d)
        # and to second order, where the slope vanishes (s = r^2 near r = 0, whose slope
        # rounds to 0 in the difference): |s| = |s''| d^2 / 2
        curv = np.abs(g[1:4] + g[4:7] - 2 * g[0]).max(axis=0) / step ** 2
        d = np.minimum(d, np.where(curv > 0, np.sqrt(2 * np.abs(s[0]) / curv), np.inf))
        d = np.where(np.isnan(s[0]) | np.isnan(d), 0.0, d)
        # a comparison with an infinity never switches; a switch function that is exactly 0
        # all around the point (ge(a, max(a, b)) where a wins) is a region, not a surface: its
        # edge is another site's surface (here the max's), measured there
        d = np.where(np.isinf(s[0]), np.inf, d)
        d = np.where(np.all(g == 0, axis=0), np.inf, d)
    return d.min(axis=1)
