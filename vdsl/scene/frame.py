"""The scene frame: a scene far from the world origin is marched and evaluated near 0.

At |x| = 1e6 float32 world coordinates are 0.0625 apart, coarser than a march step, so a
density evaluated at float world positions is sampled on that lattice whatever the step
(docs/stability.md §7). When the volumes sit far from the origin relative to their size, vdsl
picks a frame origin C near them and hands the marcher everything relative to C: the camera,
the lights, the boxes (subtracted in float64 on the host), and the fields, composed with
X -> C + X and simplified so that the large constants cancel symbolically, in float64, before
any float32 arithmetic: `sphere(center = C + c)` becomes |X - c| exactly. What cannot cancel
(noise or a grid lookup at C + X) is no worse than before.

The frame is the identity unless it pays: one origin serves every volume, so volumes far from
one another (one at 0, one at 1e6) keep world coordinates for the far one.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from vdsl.ir import build as B
from vdsl.model.scene import shift_objects
from vdsl.ir.fieldvalue import FieldValue
from vdsl.ir.node import VARS, Node
from vdsl.ir.rewrite import Rewriter, rewrite
from vdsl.ir.simplify import RULES
from vdsl.scene.volumes import lower_volumes, volume_boxes

# the frame moves only when the volumes' centre is farther from 0 than FAR times their extent
FAR = 16.0


FLT_MAX = 3.4028234663852886e38


def _k(n: Node) -> bool:
    return n.op == "const"


def _ok(v: float) -> bool:
    """A folded constant is used only if float32 code can spell it (no inf from overflow)."""
    return math.isfinite(v) and abs(v) <= FLT_MAX


def _split(n: Node):
    """n as k + s·a with a constant k and s = ±1 (k + a or k - a; the simplifier puts
    constants first), or None."""
    if n.op in ("add", "sub") and _k(n.args[0]) and not _k(n.args[1]) and _ok(n.args[0].attr):
        return n.args[0].attr, (1.0 if n.op == "add" else -1.0), n.args[1]
    return None


def _mk(k: float, s: float, a: Node) -> Node:
    return B.add(k, a) if s > 0 else B.sub(k, a)


def _comb(s1: float, a: Node, s2: float, b: Node) -> Node:
    """s1·a + s2·b."""
    if s1 > 0:
        return B.add(a, b) if s2 > 0 else B.sub(a, b)
    return B.sub(b, a) if s2 > 0 else B.neg(B.add(a, b))


_AFFINE_OPS = ("add", "sub", "neg")
_affine_memo: dict[int, tuple[Node, bool]] = {}


def _affine(node: Node) -> bool:
    """Built from the variables and constants by +, -, negation and products/quotients by a
    constant: moving a constant past such a term only reorders exact cancellations. Past any
    other term (abs(C + x), min, noise, a grid) it would not: abs(x) - x is exactly 0 when both
    round C + x alike, but -C + (abs(C + x) - x) keeps abs's rounding (a review counterexample
    rendered alpha 0 instead of 0.87 at 1e6)."""
    stack = [node]
    while stack:
        n = stack[-1]
        hit = _affine_memo.get(id(n))
        if hit is not None and hit[0] is n:
            stack.pop()
            continue
        if n.op in ("var", "const"):
            _affine_memo[id(n)] = (n, n.op == "var" or _ok(n.attr))
            stack.pop()
            continue
        if n.op in _AFFINE_OPS:
            kids = n.args
        elif n.op == "mul" and (_k(n.args[0]) or _k(n.args[1])):
            kids = n.args
        elif n.op == "div" and _k(n.args[1]):
            kids = n.args[:1]
        else:
            _affine_memo[id(n)] = (n, False)
            stack.pop()
            continue
        pending = [a for a in kids if not (id(a) in _affine_memo and _affine_memo[id(a)][0] is a)]
        if pending:
            stack.extend(pending)
            continue
        _affine_memo[id(n)] = (n, all(_affine_memo[id(a)][1] for a in kids))
        stack.pop()
    return _affine_memo[id(node)][1]


# The rules pull constants to the top of sums, where they meet and fold: the frame's C + x
# then cancels against the script's -c wherever the two end up in one sum. Two constants may
# always meet when one side is a bare constant (one rounding instead of two); a constant moves
# past a non-constant term only when the terms are affine (see _affine).
def _add(n):
    """k1 + (k2 ± a) -> (k1 + k2) ± a; (k1 ± a) + (k2 ± b) -> (k1 + k2) + (±a ± b);
    (k ± a) + b -> k + (±a + b) for affine b (and mirrored)."""
    x, y = n.args
    sx, sy = _split(x), _split(y)
    if _k(x) and sy and _ok(x.attr + sy[0]):
        return _mk(x.attr + sy[0], sy[1], sy[2])
    if sx and sy and _ok(sx[0] + sy[0]) and _affine(sx[2]) and _affine(sy[2]):
        return B.add(sx[0] + sy[0], _comb(sx[1], sx[2], sy[1], sy[2]))
    if sx and not _k(y) and _affine(y) and _affine(sx[2]):
        return B.add(sx[0], _comb(sx[1], sx[2], 1.0, y))
    if sy and not _k(x) and _affine(x) and _affine(sy[2]):
        return B.add(sy[0], _comb(1.0, x, sy[1], sy[2]))
    return None


def _sub(n):
    """(k1 ± a) - k2 -> (k1 - k2) ± a; k2 - (k1 ± a) -> (k2 - k1) ∓ a; (k1 ± a) - (k2 ± b) ->
    (k1 - k2) + (±a ∓ b); x - k -> -k + x (exact); (k ± a) - b and a - (k ± b) for affine
    a, b."""
    x, y = n.args
    sx, sy = _split(x), _split(y)
    if _k(y) and sx and _ok(sx[0] - y.attr):
        return _mk(sx[0] - y.attr, sx[1], sx[2])
    if _k(y) and not _k(x) and _ok(y.attr) and _affine(x):
        return B.add(-y.attr, x)
    if _k(x) and sy and _ok(x.attr - sy[0]):
        return _mk(x.attr - sy[0], -sy[1], sy[2])
    if sx and sy and _ok(sx[0] - sy[0]) and _affine(sx[2]) and _affine(sy[2]):
        return B.add(sx[0] - sy[0], _comb(sx[1], sx[2], -sy[1], sy[2]))
    if sx and not _k(y) and _affine(y) and _affine(sx[2]):
        return B.add(sx[0], _comb(sx[1], sx[2], -1.0, y))
    if sy and not _k(x) and _affine(x) and _affine(sy[2]):
        return B.add(-sy[0], _comb(1.0, x, -sy[1], sy[2]))
    return None


def _mul(n):
    """k1·(k2 ± a) -> k1k2 ± k1·a: a scaled coordinate (0.6 x + 0.8 y - d) meets its offset."""
    a, b = n.args
    sb = _split(b)
    if _k(a) and sb and _ok(a.attr) and _ok(a.attr * sb[0]):
        return _mk(a.attr * sb[0], sb[1], B.mul(a, sb[2]))
    return None


def _div(n):
    """(k2 ± a)/k1 -> k2/k1 ± a/k1."""
    a, b = n.args
    sa = _split(a)
    if _k(b) and sa and _ok(b.attr) and b.attr != 0.0 and _ok(sa[0] / b.attr):
        return _mk(sa[0] / b.attr, sa[1], B.div(sa[2], b))
    return None


def _neg(n):
    """-(k ± a) -> -k ∓ a."""
    (a,) = n.args
    sa = _split(a)
    if sa:
        return _mk(-sa[0], -sa[1], sa[2])
    return None


# the simplifier's table plus re-association and distribution of constants: exact in real
# arithmetic; in floating point the folds are float64 and what remains is small numbers
FRAME_RULES = {op: list(rules) for op, rules in RULES.items()}
for _op, _rule in (("add", _add), ("sub", _sub), ("mul", _mul), ("div", _div), ("neg", _neg)):
    FRAME_RULES[_op] = FRAME_RULES[_op] + [_rule]


def frame_origin(boxes) -> tuple[float, float, float]:
    """C for these (lo, hi) boxes: (0, 0, 0) unless every box is finite and their union's
    centre lies farther than FAR times its half-size from 0. C is rounded to a multiple of a
    power of two near the half-size, so that C and the script's round constants subtract
    exactly and C itself is a float32."""
    if not boxes:
        return (0.0, 0.0, 0.0)
    lo = np.min([np.asarray(b[0], float) for b in boxes], axis=0)
    hi = np.max([np.asarray(b[1], float) for b in boxes], axis=0)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return (0.0, 0.0, 0.0)
    centre, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo))
    if not np.abs(centre).max() > FAR * max(half, 1e-30):
        return (0.0, 0.0, 0.0)
    q = 2.0 ** math.ceil(math.log2(max(half, 2.0 ** -60)))
    return tuple(float(np.float32(round(c / q) * q)) for c in centre)


def to_frame(values: list[FieldValue], origin, rewriter: Rewriter | None = None) -> list[FieldValue]:
    """The fields as functions of frame coordinates: f(C + X), simplified."""
    if not any(origin):
        return values
    shifted = {v.attr: B.add(float(c), v) for c, v in zip(origin, VARS)}
    rw = rewriter or Rewriter(FRAME_RULES)
    out = []
    for fv in values:
        if fv is None:
            out.append(None)
            continue
        comps = rewrite(fv.comps, FRAME_RULES,
                        leaf=lambda n: shifted.get(n.attr) if n.op == "var" else None, rewriter=rw)
        out.append(FieldValue(fv.kind, tuple(comps)))
    return out


def objects_to_frame(camera, vols, lights, settings, origin):
    """Camera, volumes and lights relative to the frame origin, and settings that say so."""
    if not any(origin):
        return camera, vols, lights, settings
    camera, vols, lights = shift_objects(camera, vols, lights, origin, sign=-1.0)
    return camera, vols, lights, replace(settings, origin=tuple(origin))


def scene_origin(program) -> tuple[float, float, float]:
    """The frame origin of the program's scene ((0, 0, 0) when a box is unknown)."""
    boxes = volume_boxes(program)
    if any(b is None for b in boxes):
        return (0.0, 0.0, 0.0)
    return frame_origin(boxes)


def frame_volumes(program):
    """lower_volumes in the scene frame (vdsl/scene/frame.py): what the marcher evaluates."""
    origin = scene_origin(program)
    return [tuple(to_frame(list(v), origin)) for v in lower_volumes(program)], origin
