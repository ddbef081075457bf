"""Lipschitz skipping: where a density is a ramp of a distance, the distance bounds the gap.

For one volume (its density's IR root, its box in the scene frame) `find_skip` looks for a
sub-expression s of the density, a sign and a threshold t such that

  (1) the compiled float32 density is <= 0 (read as 0 by the marcher) and never NaN wherever
      the compiled sign * s >= t: proved with the float32-aware interval pass of
      scene/skipping.py (ir/float32_bounds.py widening, Perlin enclosures) over the padded box,
      with s's node replaced by [t, s_hi] (sign +1) or [s_lo, t] (sign -1): every other node
      keeps its bound over the whole box, which holds on the subset too;
  (2) the real s is L-Lipschitz over the padded box: the rules of LIPSCHITZ (one per
      primitive of ir/primitives.py; None: unknown), on 4^3 sub-boxes whose largest constant
      is a global one (s is continuous: every rule with a constant is of a continuous op);
  (3) the compiled s is within E of the real s at every float32 point of the box: the forward
      error rules of FORWARD_ERROR (same table shape), from float32_bounds' ULPS per operation.

Then at a ray point p, with sign * s32(p) - t - 2E = L r, no float32 point within r of p has
a compiled density > 0: its real s is >= sign * s32(p) - E - L r' >= t + E (r' <= r), so its
compiled s is >= t and (1) applies. The marcher (runtime_c/skip.h vdsl_lip_next) steps over
that ball, less the rounding of the positions, inside the occupancy grid's runs; march.c
snaps every segment to the ray's lattice, so the image is bit-identical to the march without.

Each test costs an evaluation of s (a field evaluation), so `find_skip` keeps a candidate only
where a cost model says it pays: rays through the box sampled at the march step, the grid's
occupied samples being the cost without, and with it the hook's evaluations (s's size against
the density's, plus HOOK_COST for the answer's own work) plus the samples the tracing
leaves. A density with no sub-expression that has both gets no code; default.vol has one (|x|,
its threshold beyond most of its box) that the model rejects, so its prelude is unchanged.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vdsl.ir.evaluate import evaluate
from vdsl.ir.float32_bounds import EPS32, TINY32, ULPS, box_coords, natural
from vdsl.ir.node import topo_order
from vdsl.scene import skipping as S

SPLIT = 4                 # sub-boxes per axis for the Lipschitz constants and errors
MAX_CANDIDATES = 24       # sub-expressions tried per density (the largest ones)
ROUNDS, POINTS = 6, 32    # threshold search: rounds of POINTS thresholds each (32^6 ~ 1e9)
PAD_FRACTION = 2.0 ** -8  # the analysis box: the volume's box padded by this of its extent
GMIN_STEPS = 2.0          # a ball smaller than this many steps is not worth an evaluation
STRIDE_STEPS = 8.0        # inside density, the hook looks again after this many steps
HOOK_COST = 1.5           # a hook answer's own cost (new segment, lattice snap, grid walk), in
                          # samples: fig_2_6_shell forced on, 6% fewer samples took 40% longer
GAIN = 0.9                # kept where the modelled cost is below this fraction of the grid's
MODEL_RAYS = 160
SIMULATED = 3             # candidates the cost model simulates (the best by mean ball radius)
MODEL_POINTS = 60_000
LIP_SAFETY = 1.0 + 1e-9   # float64 rounding of the constants' own arithmetic
PERR = 2.0 ** -19         # position rounding allowance, per unit of |w| + max |coordinate|


# ------------------------------------------------------------------------------------------
# Lipschitz rules. A node's info is (L, A, Q): L per sub-box (float64 array) bounds |grad| of
# the real node over the sub-box; A is its exact gradient where the node is affine in x, y, z
# (else None); Q an orthonormal basis (3, k) of a subspace holding every gradient it has.
# Arguments: the node, its arguments' infos, their intervals over the sub-boxes.
# ------------------------------------------------------------------------------------------
def _span(*qs):
    m = np.concatenate([q for q in qs if q.shape[1]] or [np.zeros((3, 0))], axis=1)
    if m.shape[1] == 0:
        return np.zeros((3, 0))
    u, sv, _ = np.linalg.svd(m, full_matrices=False)
    return u[:, sv > 1e-9 * max(1.0, sv.max())]


def _mag(iv):
    return np.maximum(np.abs(iv[0]), np.abs(iv[1]))


def _lin(L, A, Q):
    if A is not None:       # an affine node's gradients: the one direction A
        nA = float(np.linalg.norm(A))
        Q = (A / nA)[:, None] if nA > 0 else np.zeros((3, 0))
    return (np.asarray(L, np.float64), A, Q)


def _r_const(n, a, iv, m):
    return _lin(np.zeros(m), np.zeros(3), np.zeros((3, 0)))


def _r_var(n, a, iv, m):
    e = np.zeros(3)
    e["xyz".index(n.attr)] = 1.0
    return _lin(np.ones(m), e, e[:, None])


def _r_addsub(sign):
    def rule(n, a, iv, m):
        (La, Aa, Qa), (Lb, Ab, Qb) = a
        if Aa is not None and Ab is not None:
            A = Aa + sign * Ab
            return _lin(np.full(m, np.linalg.norm(A)), A, _span(Qa, Qb))
        return _lin(La + Lb, None, _span(Qa, Qb))
    return rule


def _r_neg(n, a, iv, m):
    La, Aa, Qa = a[0]
    return _lin(La, None if Aa is None else -Aa, Qa)


def _r_same(n, a, iv, m):         # identity (assume): the same function
    return a[0]


def _r_abs(n, a, iv, m):
    return _lin(a[0][0], None, a[0][2])


def _r_minmax(n, a, iv, m):
    return _lin(np.maximum(a[0][0], a[1][0]), None, _span(a[0][2], a[1][2]))


def _r_mul(n, a, iv, m):
    (La, Aa, Qa), (Lb, Ab, Qb) = a
    for c, (Lx, Ax, Qx) in ((n.args[0], a[1]), (n.args[1], a[0])):
        if c.op == "const":
            k = float(c.attr)
            return _lin(abs(k) * Lx, None if Ax is None else k * Ax, Qx)
    # |ab(x) - ab(y)| <= |a(x)| |b(x) - b(y)| + |b(y)| |a(x) - a(y)|
    return _lin(_mag(iv[0]) * Lb + _mag(iv[1]) * La, None, _span(Qa, Qb))


def _r_div(n, a, iv, m):
    (La, Aa, Qa), (Lb, Ab, Qb) = a
    if n.args[1].op == "const" and n.args[1].attr != 0:
        k = float(n.args[1].attr)
        return _lin(La / abs(k), None if Aa is None else Aa / k, Qa)
    lo, hi = iv[1]
    mb = np.where((lo > 0) | (hi < 0), np.minimum(np.abs(lo), np.abs(hi)), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        L = np.where(mb > 0, (La * _mag(iv[1]) + Lb * _mag(iv[0])) / (mb * mb), np.inf)
    return _lin(L, None, _span(Qa, Qb))


def _squares(n):
    """The leaves of the add-tree n when every one is u*u or a constant >= 0, else None."""
    out, todo = [], [n]
    while todo:
        k = todo.pop()
        if k.op == "add":
            todo += list(k.args)
        elif k.op == "mul" and k.args[0] is k.args[1]:
            out.append(k.args[0])
        elif k.op == "const" and float(k.attr) >= 0:
            continue
        else:
            return None
    return out or None


def _r_sqrt(n, a, iv, m, infos=None):
    comps = _squares(n.args[0])
    if comps is not None and infos is not None and all(infos.get(id(c)) is not None for c in comps):
        ci = [infos[id(c)] for c in comps]
        if all(c[1] is not None for c in ci):
            # the norm of an affine map: |grad| <= the spectral norm of its matrix
            A = np.stack([c[1] for c in ci])
            L = np.full(m, float(np.linalg.norm(A, 2)))
        else:
            # grad |f| = sum f_i grad f_i / |f|; gradients in subspaces at angles with cosines
            # <= c: |sum f_i g_i|^2 <= max L^2 |f|^2 (1 + (k - 1) c), and always <= sum L_i^2
            k = len(ci)
            c = 0.0
            for i in range(k):
                for j in range(i + 1, k):
                    qi, qj = ci[i][2], ci[j][2]
                    if qi.shape[1] and qj.shape[1]:
                        c = max(c, float(np.linalg.norm(qi.T @ qj, 2)))
            Ls = np.stack([x[0] for x in ci])
            L = np.minimum(np.sqrt((Ls * Ls).sum(axis=0)), Ls.max(axis=0) * math.sqrt(1 + (k - 1) * c))
        return _lin(L, None, _span(*[x[2] for x in ci]))
    lo = iv[0][0]
    with np.errstate(divide="ignore", invalid="ignore"):
        L = np.where(lo > 0, a[0][0] / (2 * np.sqrt(np.maximum(lo, 0.0))), np.inf)
    return _lin(L, None, a[0][2])


def _r_scale(f):
    """f(interval) -> per sub-box bound of |h'| for h(a): L = La * that."""
    def rule(n, a, iv, m):
        with np.errstate(all="ignore"):
            k = f(iv[0])
        return _lin(np.where(np.isfinite(k), a[0][0] * k, np.inf), None, a[0][2])
    return rule


def _r_pow(n, a, iv, m):
    e = n.args[1]
    if e.op != "const":
        return None
    c = float(e.attr)
    lo, hi = iv[0]
    if c == 0:
        return _r_const(n, a, iv, m)
    with np.errstate(all="ignore"):
        # a^c on a >= 0: |d/da| = |c| a^(c-1), monotone in a: its max is at an end
        d = np.abs(c) * np.maximum(np.power(np.maximum(lo, 0.0), c - 1), np.power(np.maximum(hi, 0.0), c - 1))
        ok = (lo > 0) if c < 1 else (lo >= 0)
    return _lin(np.where(ok & np.isfinite(d), a[0][0] * d, np.inf), None, a[0][2])


_UNKNOWN = None
# every op of ir/primitives.py PRIMITIVES (tests/scenes/test_lipschitz.py checks the keys):
# a rule, or None where no Lipschitz constant is known (discontinuous or unbounded slopes)
LIPSCHITZ = {
    "const": _r_const, "var": _r_var,
    "add": _r_addsub(1.0), "sub": _r_addsub(-1.0), "neg": _r_neg, "mul": _r_mul,
    "div": _r_div, "sqrt": _r_sqrt, "abs": _r_abs, "assume": _r_same,
    "min": _r_minmax, "max": _r_minmax, "min_ordered": _r_minmax, "max_ordered": _r_minmax,
    "sin": _r_scale(lambda v: np.ones_like(v[0])), "cos": _r_scale(lambda v: np.ones_like(v[0])),
    "tanh": _r_scale(lambda v: np.ones_like(v[0])),
    "exp": _r_scale(lambda v: np.exp(v[1])),
    "log": _r_scale(lambda v: np.where(v[0] > 0, 1.0 / v[0], np.inf)),
    "pow": _r_pow,
    "tan": _UNKNOWN, "atan2": _UNKNOWN, "floor": _UNKNOWN, "gt": _UNKNOWN, "ge": _UNKNOWN,
    "select": _UNKNOWN, "hashgrad": _UNKNOWN, "gridsample": _UNKNOWN, "gridgrad": _UNKNOWN,
}


# ------------------------------------------------------------------------------------------
# forward error of the float32 evaluation: |s32 - s| per sub-box, from the arguments' errors
# E, their float32-widened intervals (which hold both the real and the float32 values) and
# the node's own rounding (ULPS ulps of its result). None: unbounded.
# ------------------------------------------------------------------------------------------
def _own(n, v):
    return ULPS.get(n.op, 0.0) * (EPS32 * _mag(v) + TINY32)


def _e_const(n, E, iv, v):
    c = float(n.attr)
    exact = math.isfinite(c) and float(np.float32(c)) == c
    return np.zeros_like(v[0]) if exact else _own(n, v)


def _e_var(n, E, iv, v):
    return np.zeros_like(v[0])      # the float32 point itself is the argument of the real s


def _e_addsub(n, E, iv, v):
    return E[0] + E[1] + _own(n, v)


def _e_mul(n, E, iv, v):
    return _mag(iv[0]) * E[1] + _mag(iv[1]) * E[0] + _own(n, v)


def _e_div(n, E, iv, v):
    lo, hi = iv[1]
    mb = np.where((lo > 0) | (hi < 0), np.minimum(np.abs(lo), np.abs(hi)), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.where(mb > 0, E[0] / mb + _mag(iv[0]) * E[1] / (mb * mb), np.inf)
    return e + _own(n, v)


def _e_first(n, E, iv, v):          # exact 1-Lipschitz maps of one argument
    return E[0]


def _e_minmax(n, E, iv, v):
    return np.maximum(E[0], E[1])


def _e_sqrt(n, E, iv, v):
    lo = np.maximum(iv[0][0], 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.minimum(np.sqrt(E[0]), np.where(lo > 0, E[0] / (2 * np.sqrt(lo)), np.inf))
    return e + _own(n, v)


def _e_norm(n, comps, errs, ivs, v):
    """|float32 |u| - |u|| for sqrt(u_1^2 + ... (+ c >= 0)), every term >= 0: the sum's roundings
    are relative (|theta| <= nops ulps), so sqrt(a') = |u'| sqrt(1 + theta) is within
    |theta| |u'| of |u'|, which is within |u' - u| <= sqrt(sum E_i^2) of |u|; plus a
    subnormal's absolute error per operation and the sqrt's own rounding. None: no pattern."""
    if comps is None or any(errs.get(id(c)) is None for c in comps):
        return None
    nops = 2 * len(comps) + sum(1 for k in topo_order([n.args[0]]) if k.op == "const")
    theta = 1.01 * nops * EPS32
    Eu = np.sqrt(sum(errs[id(c)] ** 2 for c in comps))
    top = np.sqrt(np.maximum(ivs[id(n.args[0])][0][1], 0.0))
    return Eu + theta * top + math.sqrt(2 * nops * TINY32) + _own(n, v)


def _e_lip1(n, E, iv, v):           # 1-Lipschitz libm functions
    return E[0] + _own(n, v)


def _e_exp(n, E, iv, v):
    with np.errstate(over="ignore"):
        return np.exp(iv[0][1]) * E[0] + _own(n, v)


def _e_log(n, E, iv, v):
    lo = iv[0][0]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(lo > 0, E[0] / lo, np.inf) + _own(n, v)


FORWARD_ERROR = {
    "const": _e_const, "var": _e_var, "add": _e_addsub, "sub": _e_addsub, "mul": _e_mul,
    "div": _e_div, "neg": _e_first, "abs": _e_first, "assume": _e_first,
    "min": _e_minmax, "max": _e_minmax, "min_ordered": _e_minmax, "max_ordered": _e_minmax,
    "sqrt": _e_sqrt, "sin": _e_lip1, "cos": _e_lip1, "tanh": _e_lip1, "exp": _e_exp,
    "log": _e_log,
    "pow": None, "tan": None, "atan2": None, "floor": None, "gt": None, "ge": None,
    "select": None, "hashgrad": None, "gridsample": None, "gridgrad": None,
}


def _subboxes(lo, hi, k=SPLIT):
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    i = np.array(list(np.ndindex(k, k, k)), np.float64)
    h = (hi - lo) / k
    blo = lo + i * h
    bhi = np.where(i + 1 >= k, hi, lo + (i + 1) * h)
    return blo, bhi


def node_bounds(root, lo, hi, k: int = SPLIT) -> dict:
    """{id(node): (L, A, E)} for every node of root's DAG over the box [lo, hi]: L a Lipschitz
    constant of the real node (inf: unknown), A its gradient where affine (else None), E a
    bound of |float32 value - real value| at float32 points of the box (inf: unknown)."""
    blo, bhi = _subboxes(lo, hi, k)
    m, coords = box_coords(blo, bhi)
    order = topo_order([root])
    ivs: dict[int, tuple] = {}
    lips: dict[int, tuple | None] = {}
    errs: dict[int, np.ndarray | None] = {}
    out = {}
    memo: dict = {}
    with np.errstate(all="ignore"):
        for n in order:
            i = id(n)
            ivs[i] = natural(n, [ivs[id(a)] for a in n.args], m, coords, EPS32, TINY32, memo)
            (v, bad) = ivs[i]
            a_iv = [ivs[id(a)][0] for a in n.args]
            # Lipschitz
            rule = LIPSCHITZ[n.op]
            info = None
            if rule is not None and all(lips.get(id(a)) is not None for a in n.args):
                a_inf = [lips[id(a)] for a in n.args]
                info = (rule(n, a_inf, a_iv, m, lips) if rule is _r_sqrt else rule(n, a_inf, a_iv, m))
                if info is not None and not np.all(np.isfinite(info[0])):
                    info = None
            lips[i] = info
            # forward error
            er = FORWARD_ERROR[n.op]
            e = None
            if er is not None and all(errs.get(id(a)) is not None for a in n.args):
                e = er(n, [errs[id(a)] for a in n.args], a_iv, v)
                if n.op == "sqrt":
                    en = _e_norm(n, _squares(n.args[0]), errs, ivs, v)
                    if en is not None:
                        e = np.minimum(e, en)
                if np.any(bad) or not np.all(np.isfinite(e)):
                    e = None
            errs[i] = e
            L = math.inf if info is None else float(info[0].max()) * LIP_SAFETY
            E = math.inf if e is None else float(e.max()) * LIP_SAFETY
            out[i] = (L, None if info is None else info[1], E)
    return out


# ------------------------------------------------------------------------------------------
# thresholds: the density over {sign * s >= t}, batched over candidates and thresholds
# ------------------------------------------------------------------------------------------
def _proofs(plan, lo, hi, rows_over) -> np.ndarray:
    """One tight pass over len(rows) copies of the box [lo, hi]; rows_over: per row
    (node, lo, hi) of the override. Returns the proven-empty flag per row."""
    r = len(rows_over)
    blo = np.repeat(np.asarray(lo, np.float64)[None], r, axis=0)
    bhi = np.repeat(np.asarray(hi, np.float64)[None], r, axis=0)
    over: dict[int, list] = {}
    for j, (node, l, h) in enumerate(rows_over):
        e = over.setdefault(id(node), [np.zeros(r), np.zeros(r), np.zeros(r, bool)])
        e[0][j], e[1][j], e[2][j] = l, h, True
    res = S._tight_pass(plan, blo, bhi, {k: tuple(v) for k, v in over.items()})
    (_, ub), bad = res[id(plan.order[-1])]
    return ~bad & (ub <= 0)


def thresholds(plan, cands, lo, hi, s_iv) -> list:
    """Per candidate (node, sign): the threshold t (sign * s >= t proves the density <= 0;
    t a value that passed the proof, the least found to ~1e-9 of s's range), or None."""
    lo_s = [s_iv[id(n)][0] for n, _ in cands]
    hi_s = [s_iv[id(n)][1] for n, _ in cands]

    def row(c, t):
        n, sg = cands[c]
        return (n, t, hi_s[c]) if sg > 0 else (n, lo_s[c], t)
    # feasibility at the far end of s's range
    ends = [hi_s[c] if sg > 0 else lo_s[c] for c, (_, sg) in enumerate(cands)]
    ok = _proofs(plan, lo, hi, [row(c, ends[c]) for c in range(len(cands))])
    live = [c for c in range(len(cands)) if ok[c] and np.isfinite(lo_s[c]) and np.isfinite(hi_s[c])]
    # bracket in "distance from the far end" d in [0, hi - lo]: t = end - sign * d; the proof
    # holds at d = 0; find the largest d where it holds
    br = {c: [0.0, hi_s[c] - lo_s[c]] for c in live}
    for _ in range(ROUNDS):
        if not live:
            break
        rows = []
        for c in live:
            d0, d1 = br[c]
            rows += [row(c, ends[c] - cands[c][1] * (d0 + (d1 - d0) * j / POINTS))
                     for j in range(1, POINTS + 1)]
        ok = _proofs(plan, lo, hi, rows).reshape(len(live), POINTS)
        for i, c in enumerate(live):
            d0, d1 = br[c]
            # the proof is monotone in d (a wider override gives a wider bound): keep the last
            # passing point before the first failure; only points that passed are ever kept
            j = int(np.argmin(ok[i])) if not ok[i].all() else POINTS
            best = d0 + (d1 - d0) * j / POINTS if j else d0
            br[c] = [best, min(best + (d1 - d0) / POINTS, d1)]
    out = [None] * len(cands)
    for c in live:
        out[c] = ends[c] - cands[c][1] * br[c][0]
    return out


# ------------------------------------------------------------------------------------------
# the skip of one volume
# ------------------------------------------------------------------------------------------
@dataclass
class LipschitzSkip:
    node: object            # s (IR node)
    sign: float             # +1: the density is 0 where s >= t; -1: where s <= t
    t: float                # the threshold, in s's own units
    L: float                # Lipschitz constant of s over the padded box
    E: float                # |float32 s - real s| bound there
    cmax: float             # max |coordinate| of the padded box
    step: float             # the march step the cost model assumed
    cost_on: float = 0.0    # modelled cost (density-evaluation units) with / without
    cost_off: float = 0.0

    @property
    def thr(self) -> float:
        """sign * s must exceed this for a ball: sign t + 2E (the hook's own rounding of
        (s - thr) / L is relative to the result: skip.h shrinks the radius by 2^-16 for it)."""
        return self.sign * self.t + 2.0 * self.E

    def c_args(self) -> str:
        """The constants of skip.h vdsl_lip_next: thr (rounded up), inv_l (rounded down),
        perr, gmin, stride, as exact float32 literals."""
        f32 = np.float32
        thr = f32(self.thr)
        if float(thr) < self.thr:
            thr = np.nextafter(thr, f32(np.inf))
        thr = np.nextafter(thr, f32(np.inf))                 # one more ulp: the literal's own
        inv = f32(1.0 / self.L)
        if float(inv) > 1.0 / self.L:
            inv = np.nextafter(inv, f32(0))
        inv = np.nextafter(inv, f32(0))
        perr = f32(PERR * (1.0 + self.cmax))
        vals = [thr, inv, perr, f32(GMIN_STEPS * self.step), f32(STRIDE_STEPS * self.step)]
        return ", ".join(f"(VDSL_REAL){float(v)!r}" for v in vals)

    def gap(self, s_value) -> np.ndarray:
        """The radius of the proved empty ball at points whose compiled s is s_value (NumPy,
        float64: the hook's arithmetic without its position allowance)."""
        return (self.sign * np.asarray(s_value, np.float64) - self.thr) / self.L


def _padded(lo, hi):
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    pad = PAD_FRACTION * (hi - lo) + S.PAD_ULPS * EPS32 * np.max(np.abs(np.concatenate([lo, hi])))
    return lo - pad, hi + pad


def _model(lo, hi, step, grid, seed=0):
    """Rays through the box sampled at the march step: (points (N, 3), ray index, occupied)."""
    rng = np.random.default_rng(seed)
    ext = hi - lo
    diag = float(np.linalg.norm(ext))
    per = max(2, int(diag / step) + 2)
    nr = max(8, min(MODEL_RAYS, MODEL_POINTS // per))
    c = lo + rng.random((nr, 3)) * ext
    d = rng.normal(size=(nr, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts, ray = [], []
    for j in range(nr):
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (lo - c[j]) / d[j], (hi - c[j]) / d[j]
        t0 = np.max(np.nan_to_num(np.minimum(ta, tb), nan=-np.inf))
        t1 = np.min(np.nan_to_num(np.maximum(ta, tb), nan=np.inf))
        ts = np.arange(t0 + step / 2, t1, step)
        pts.append(c[j] + ts[:, None] * d[j])
        ray.append(np.full(ts.size, j))
    pts, ray = np.concatenate(pts), np.concatenate(ray)
    if grid is None:
        occ = np.ones(len(pts), bool)
    else:
        idx = np.floor((pts - grid.lo.astype(np.float64)) / grid.h.astype(np.float64)).astype(int)
        idx = np.clip(idx, 0, np.array(grid.n) - 1)
        occ = grid.occupied[idx[:, 2], idx[:, 1], idx[:, 0]]
    return pts, ray, occ


def _simulate(gap, ray, occ, step) -> tuple[int, int]:
    """(samples, evaluations) of the march with the hook along the model's rays, in steps."""
    samples = evals = 0
    gmin = GMIN_STEPS * step
    stride = int(STRIDE_STEPS)
    bounds = np.flatnonzero(np.diff(ray)) + 1
    for a, b in zip(np.concatenate([[0], bounds]), np.concatenate([bounds, [len(ray)]])):
        g, o = gap[a:b], occ[a:b]
        k, n = 0, b - a
        while k < n:
            if not o[k]:
                k += 1
                continue
            evals += 1
            if g[k] >= gmin:
                k += max(1, int(g[k] / step))
                continue
            m = max(stride, int(-g[k] / step)) if g[k] < 0 else stride
            samples += int(o[k:k + m].sum())
            k += m
    return samples, evals


def _size(node) -> int:
    return sum(1 for n in topo_order([node]) if n.op not in ("const", "var"))


def find_skip(density, lo, hi, step: float, grid=None, force: bool = False) -> LipschitzSkip | None:
    """The Lipschitz skip of a density (IR root) over the float32 box [lo, hi] in the scene
    frame, for a march of this step inside `grid` (the volume's SkipGrid, None: none), or None
    where no sub-expression has a proved threshold and Lipschitz constant, or where the cost
    model says it does not pay (force: keep the best candidate anyway)."""
    lo = np.asarray(lo, np.float64)
    hi = np.asarray(hi, np.float64)
    if not (np.all(np.isfinite(hi - lo)) and np.all(hi > lo)) or not step > 0:
        return None
    plo, phi = _padded(lo, hi)
    plan = S._plan(density)
    nb = node_bounds(density, plo, phi)
    outer = {id(n) for n in plan.outer}
    base = S._tight_pass(plan, plo[None], phi[None])
    pool = [n for n in plan.order
            if n.op not in ("const", "var") and id(n) in outer and n is not plan.order[-1]
            and math.isfinite(nb[id(n)][0]) and nb[id(n)][0] > 0 and math.isfinite(nb[id(n)][2])
            and not base[id(n)][1][0]]
    if not pool:
        return None
    sizes = {id(n): _size(n) for n in pool}
    pool = sorted(pool, key=lambda n: -sizes[id(n)])[:MAX_CANDIDATES]
    cands = [(n, sg) for n in pool for sg in (1.0, -1.0)]
    s_iv = {id(n): (float(base[id(n)][0][0][0]), float(base[id(n)][0][1][0])) for n in pool}
    ts = thresholds(plan, cands, plo, phi, s_iv)
    found = [(c, t) for c, t in zip(cands, ts) if t is not None]
    if not found:
        return None
    cmax = float(np.max(np.abs(np.concatenate([plo, phi]))))
    pts, ray, occ = _model(lo, hi, step, grid)
    nodes = list({id(n): n for (n, _), _ in found}.values())
    with np.errstate(all="ignore"):
        vals = dict(zip((id(n) for n in nodes), evaluate(nodes, pts)))
    cd = max(1, _size(density))
    base_cost = float(occ.sum())
    # a sample can only be skipped where its own ball is non-empty: candidates whose balls
    # miss more than GAIN of the occupied samples cannot pay; the others are ranked by their
    # mean ball radius there and the best few simulated
    ranked = []
    for (n, sg), t in found:
        L, _, E = nb[id(n)]
        sk = LipschitzSkip(n, sg, float(t), L, E, cmax, float(step))
        g = np.nan_to_num(sk.gap(vals[id(n)]), nan=-np.inf)
        go = g[occ]
        if go.size == 0 or (not force and np.mean(go > 0) < 1.0 - GAIN):
            continue
        ranked.append((-float(np.mean(np.clip(go, 0.0, None))), sizes[id(n)], len(ranked), sk, g))
    best = None
    for _, _, _, sk, g in sorted(ranked, key=lambda r: r[:3])[:SIMULATED]:
        n = sk.node
        samples, evals = _simulate(g, ray, occ, step)
        sk.cost_on = samples + evals * (sizes[id(n)] / cd + HOOK_COST)
        sk.cost_off = base_cost
        key = (sk.cost_on, sizes[id(n)])
        if best is None or key < best[0]:
            best = (key, sk)
    if best is None:
        return None
    sk = best[1]
    if not force and not sk.cost_on < GAIN * sk.cost_off:
        return None
    return sk


def march_step(program) -> float | None:
    """The primary march step of a program's scene (None: no render settings)."""
    r = getattr(getattr(program, "checked", None), "render", None)
    st = getattr(r, "step", None)
    return float(st) if st else None


def scene_skips(program, vols, origin, grids) -> list | None:
    """Per volume its LipschitzSkip or None (None for all: skipping or its Lipschitz part off)."""
    opts = S.options(program)
    if not (opts.enabled and opts.lipschitz):
        return None
    step = march_step(program)
    if step is None:
        return None
    force = opts.lipschitz == "force"      # measurements: keep it where the model says no
    out = []
    for v, ((dens, _, _), box) in enumerate(zip(vols, S.frame_boxes(program, origin))):
        g = grids[v] if grids is not None else None
        out.append(None if box is None else find_skip(dens.s, box[0], box[1], step, g, force))
    return out if any(o is not None for o in out) else None
