"""Empty-space skipping from what the compiler knows: a coarse occupancy grid per volume.

Built once per scene compile (vdsl/scene/prelude.py `prelude_and_data`; a time-dependent
scene compiles per frame, so its grids follow): the volume's AABB (in the scene frame, as the
marcher's float32 boxes) is cut into cells, and a cell is marked EMPTY only where interval
bounds of the density's IR (the primitive table's `interval` rules, as vdsl/scene/bounds.py and
stamping.py use through `ir.evaluate.interval`) prove that the compiled float32 density is <= 0
(read as 0 by the marcher) and cannot be NaN, anywhere in the cell padded by a margin. The
grid travels in the scene-data buffer (runtime_c/skip.h gives the layout) and the generated
`vdsl_scene_next_interval` walks it with a 3D-DDA, so the march jumps over runs of empty cells.

Why the bounds here are not `evaluate.interval` itself: that proves the REAL-valued density
<= 0 over the box. The marcher evaluates float32 code at float32 positions, so each cell box is
padded (PAD_CELLS of a cell plus PAD_ULPS ulps of the coordinates) so that it holds every float
sample position the DDA may attribute to the cell (its boundary crossings are computed in float,
a few ulps off), and the bounds are ir/float32_bounds.py's: every node widened by its float32
rounding, with a may-be-NaN flag (a cell counts as non-empty wherever the density may be NaN).
Perlin noise nodes are bounded from their argument's interval by the noise's structure (a centred form inside one
lattice cell, a gradient-agnostic table bound everywhere, plus the float32 error of the noise's
own arithmetic) instead of their IR's natural bound (docs/marcher.md §3, "Noise bounds").

This holds under the compilers' default floating-point semantics (no -ffast-math or
-cl-fast-relaxed-math reassociation: vdsl builds with neither). The rendered image with skipping
is bit-identical to the one without wherever the proof holds: the march widens each skipped
segment to the lattice points around it (runtime_c/march.c vdsl_snap_segment), so the pieces
it integrates are pieces of the hook-free march, and the pieces it leaves out had density 0.
"""
from __future__ import annotations

import hashlib
import itertools
import math
import weakref
from dataclasses import dataclass

import numpy as np

from vdsl.ir import hashgrad as H
from vdsl.ir.evaluate import evaluate
from vdsl.ir.float32_bounds import (EPS32, EPS64, TINY32, ULPS, box_coords, natural,
                                    natural_pass)
from vdsl.ir.node import topo_order

DEFAULT_CELLS = 32          # cells along the longest axis of a volume's box
MAX_CELLS = 256
DEFAULT_REFINE = 0          # an undecided cell is split 2x2x2 this many times before it counts
                            # (off: on default.vol one split gains 2.5% of cells for 5x the build)
# node-box evaluations a grid may cost (~1 us each in NumPy): a density this much larger than
# the cells allow gets a coarser grid, and none below MIN_CELLS (csg.vol's redistanced shell,
# ~800 interval nodes, took 170 s at 32^3 with refinement)
WORK_BUDGET = 4_000_000
MIN_CELLS = 8
PAD_CELLS = 1.0 / 64.0      # cell padding, as a fraction of the cell (DDA and position rounding)
PAD_ULPS = 64.0             # ... plus this many float32 ulps of the largest coordinate
HEADER_WORDS = 16           # runtime_c/skip.h VDSL_SKIP_HEADER


@dataclass(frozen=True)
class SkipOptions:
    """enabled: build grids and the hook; cells: cells along the longest box axis;
    lipschitz: also skip by the distance bound of an sdf the density ramps (scene/lipschitz.py),
    where the compile-time cost model says it pays (True), never (False), or wherever a bound
    is found ("force": for measuring the cost model)."""
    enabled: bool = True
    cells: int = DEFAULT_CELLS
    lipschitz: bool | str = True

    def __post_init__(self):
        if not 1 <= int(self.cells) <= MAX_CELLS:
            raise ValueError(f"skip cells must be in 1..{MAX_CELLS}, got {self.cells}")
        if self.lipschitz not in (True, False, "force"):
            raise ValueError(f"skip lipschitz must be True, False or 'force', got {self.lipschitz!r}")


def options(program) -> SkipOptions:
    """The program's skipping options (with_skipping), else the defaults."""
    return getattr(program, "skip_options", None) or SkipOptions()


def with_skipping(program, enabled: bool = True, cells: int = DEFAULT_CELLS,
                  lipschitz: bool = True):
    """A new Program: `program` with skipping on/off, its grid resolution and the Lipschitz
    skip on/off. Like quality.apply_quality it shares the fields and gets its own cache key
    (the compiled-scene cache is keyed by it), so `vdsl.render(with_skipping(prog, False))`
    renders without."""
    opts = SkipOptions(bool(enabled), int(cells), lipschitz if lipschitz == "force" else bool(lipschitz))
    new = object.__new__(type(program))
    new.__dict__.update(program.__dict__)
    new.skip_options = opts
    new.key = hashlib.sha256(f"{program.key}|skip|{opts!r}".encode()).hexdigest()[:16]
    return new


# ------------------------------------------------------------------------------------------
# Perlin noise: centred forms in the lattice cell, and a gradient-agnostic bound
# ------------------------------------------------------------------------------------------
# The natural interval of the noise IR is close to its whole assumed range (the fade polynomial
# and the trilinear blend each repeat their argument), and so is the interval extension of its
# symbolic gradient (measured: |d noise/dx| bounds of 1e5..1e7 over 0.1-wide cells of
# default.vol), so a centred form through ir/diff.py's gradient gains nothing there. What the
# noise's structure gives instead, for the box Q of its float32 argument q (the natural,
# float32-widened intervals of the q nodes, so every float32 q lies in Q):
#
# * Q inside one lattice cell: the eight corner gradients are known and the noise is
#   sum_c W_c(t) g_c.(t - c), t = q - floor q in T, W_c products of fade(t_j) or 1 - fade(t_j).
#   Centred form: noise(T) in noise(t0) + sum_i D_i(T) (T_i - t0_i), D_i the interval of the
#   analytic partial derivative sum_c dW_c/dt_i g_c.(t - c) + W_c g_ci (fade monotone, fade'
#   unimodal: both enclosed exactly per factor), intersected with the direct enclosure
#   sum_c [W_c](T) [g_c.(t - c)](T).
# * always: |noise(t)| <= M(t) = sum_c W_c(t) s2(t - c), s2 the sum of the two largest |v_j|
#   (|g.v| <= s2(v) for every gradient, two unit components; the weights are >= 0). M is
#   invariant under t_j -> 1 - t_j per axis (fade(1 - t) = 1 - fade(t)), so a Q spanning lattice
#   cells folds, per axis, into one interval of [0, 1]; M's maxima over a 16^3 table of that
#   cube (each bounded on 4^3 sub-boxes by products of per-factor maxima) are range-maxed.
#
# Both bound the REAL noise at any q in Q; the compiled float32 noise at a float32 q differs
# by at most _perlin_poly_err (its own arithmetic's forward error from exact inputs), which is
# added. A q beyond Q_MAX, or a NaN-capable / infinite Q, keeps the natural bound.
Q_MAX = 2.0 ** 22           # beyond this, lattice integers + 1 are no longer exact in float32
_TABLE_K = 16               # M table cells per axis
_TABLE_SUB = 4              # ... each bounded on this many sub-boxes per axis


def _perlin_args(n):
    """(q nodes, seed) when n is lowering.library.perlin_node(seed, q) (as simplified), else
    None: hash-consing makes the rebuilt node identical exactly when the structure is."""
    if n.op != "assume":
        return None
    inner = topo_order([n])
    floors = [m for m in inner if m.op == "floor"]
    hg = next((m for m in inner if m.op == "hashgrad"), None)
    if len(floors) != 3 or hg is None:
        return None
    from vdsl.ir.simplify import simplify
    from vdsl.lowering.library import perlin_node
    for q in itertools.permutations([f.args[0] for f in floors]):
        built = perlin_node(hg.attr[0], q)
        if built is n or simplify([built])[0] is n:
            return tuple(q), hg.attr[0]
    return None


def _err(n, args, v, eps, tiny):
    """(err, is_integer) of node n: a bound on |float32 value - real value| over the box, from
    its arguments' (interval, bad, err, is_integer) and its own (widened) interval v. Only the
    operations Perlin's arithmetic uses, plus the usual smooth ones; others are unbounded."""
    op = n.op
    mag = np.maximum(np.abs(v[0]), np.abs(v[1]))
    isint = np.zeros(mag.shape, bool)
    if op == "const":
        isint = np.full(mag.shape, float(n.attr).is_integer() and abs(n.attr) <= 2.0 ** 24)
        return np.where(isint, 0.0, ULPS["const"] * (eps * mag + tiny)), isint
    if op == "var":
        return np.zeros(mag.shape), isint
    iv = [a[0] for a in args]
    E = [a[2] for a in args]
    am = [np.maximum(np.abs(x[0]), np.abs(x[1])) for x in iv]
    r = ULPS.get(op, 0.0) * (eps * mag + tiny)
    if op in ("add", "sub", "mul", "neg"):
        isint = np.logical_and.reduce([a[3] for a in args]) & (mag <= 2.0 ** 24)
        r = np.where(isint, 0.0, r)        # integer results below 2^24 are exact
    if op in ("add", "sub"):
        e = E[0] + E[1] + r
    elif op == "mul":                      # |ab - a'b'| <= |a||b - b'| + |b'||a - a'|
        e = am[0] * E[1] + am[1] * E[0] + r
    elif op in ("neg", "abs", "assume"):
        e = E[0]
    elif op in ("min", "max"):
        e = np.maximum(E[0], E[1])
    elif op in ("sin", "cos", "tanh"):     # 1-Lipschitz
        e = E[0] + r
    elif op in ("floor", "hashgrad"):
        # exact (integer) inputs give the exact result; else only a constant is safe
        exact = np.logical_and.reduce([x == 0 for x in E])
        e = np.where(exact | (v[0] == v[1]), 0.0, np.inf)
        if op == "floor":
            isint = np.isfinite(e)
    else:
        e = np.full(mag.shape, np.inf)
    bad = args[0][1]
    for a in args[1:]:
        bad = bad | a[1]
    return np.where(bad | np.isnan(e), np.inf, e), isint


_PERLIN_ERR: dict[int, float] = {}


def _perlin_poly_err(seed: int) -> float:
    """|float32 Perlin(q) - Perlin(q)| at any float32 q with |q| <= Q_MAX: the forward error of
    the noise's own arithmetic from exact inputs (floor and the lattice integers are exact, the
    fractional part and every corner term lie in the same ranges for every cell), so the unit
    box's magnitudes bound it everywhere."""
    if seed not in _PERLIN_ERR:
        from vdsl.ir.simplify import simplify
        from vdsl.lowering.library import perlin_node
        root = simplify([perlin_node(seed)])[0]
        # the fractional part over [0, 1] (1 included: float32 q - floor q may round up to it)
        # in 8^3 boxes, floor held at the cell's integer 0 and every corner gradient left free
        # in [-1, 1]: the magnitudes of any cell
        i = np.stack(np.meshgrid(*[np.arange(8.0)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
        lo, hi = i / 8, (i + 1) / 8
        m, coords = box_coords(lo, hi)
        st: dict[int, tuple] = {}
        with np.errstate(all="ignore"):
            for n in topo_order([root]):
                args = [st[id(a)] for a in n.args]
                v, bad = natural(n, [(a[0], a[1]) for a in args], m, coords, EPS32, TINY32, {})
                if n.op == "hashgrad":
                    v = (np.full(m, -1.0), np.full(m, 1.0))
                elif n.op == "floor":
                    v = (np.zeros(m), np.zeros(m))
                e, isint = _err(n, args, v, EPS32, TINY32)
                st[id(n)] = (v, bad, e, isint)
        e = float(st[id(root)][2].max())
        assert math.isfinite(e), "Perlin's arithmetic must have a finite error bound"
        _PERLIN_ERR[seed] = e
    return _PERLIN_ERR[seed]


def _fade(t):
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def _dfade_iv(lo, hi):
    """The exact range of fade'(t) = 30 t^2 (1 - t)^2 over [lo, hi] within [0, 1]."""
    f = lambda t: 30.0 * t * t * (1.0 - t) * (1.0 - t)
    a, b = f(lo), f(hi)
    return np.minimum(a, b), np.where((lo <= 0.5) & (hi >= 0.5), f(0.5), np.maximum(a, b))


def _weights_iv(tl, th):
    """Intervals of the per-axis weights (1 - u, u), u = fade(t), over [tl, th] (fade rises)."""
    ul, uh = _fade(tl), _fade(th)
    return (1.0 - uh, 1.0 - ul), (ul, uh)


_CUBE = np.array(list(np.ndindex(2, 2, 2)), np.float64)      # corner c = (cx, cy, cz)
_GRADS = np.array(H.GRADIENTS, np.float64)
_M_TABLE = None


def _m_upper(tl, th):
    """Upper bound of M(t) over boxes [tl, th] (..., 3) in [0, 1]^3: sum over corners of the
    product of per-factor maxima."""
    w = _weights_iv(tl, th)
    tot = 0.0
    for c in _CUBE:
        wc = 1.0
        for j in range(3):
            wc = wc * w[int(c[j])][1][..., j]
        far = np.maximum(np.abs(tl - c), np.abs(th - c))              # max |t_j - c_j|
        s2 = far.sum(axis=-1) - far.min(axis=-1)                       # two largest
        tot = tot + wc * s2
    return tot


def _m_table():
    """Range-max tables of M's bound over the 16^3 table cells, for every dyadic range length
    2^l per axis, as one array [l0, l1, l2, i0, i1, i2] (the max over [i, i + 2^l) per axis;
    -inf past the end)."""
    global _M_TABLE
    if _M_TABLE is None:
        n, k = _TABLE_K * _TABLE_SUB, _TABLE_K
        i = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), axis=-1).astype(np.float64)
        fine = _m_upper(i / n, (i + 1) / n)
        base = fine.reshape(k, _TABLE_SUB, k, _TABLE_SUB, k, _TABLE_SUB).max(axis=(1, 3, 5))
        L = int(math.log2(k)) + 1
        tab = np.full((L, L, L, k, k, k), -np.inf)
        tab[0, 0, 0] = base
        for l0, l1, l2 in sorted(np.ndindex(L, L, L), key=sum):
            if (l0, l1, l2) == (0, 0, 0):
                continue
            # grow one axis from the table one level below on it
            ax = 0 if l0 else 1 if l1 else 2
            prev = [l0, l1, l2]
            prev[ax] -= 1
            h = 1 << prev[ax]
            a = np.moveaxis(tab[tuple(prev)], ax, 0)
            out = np.full_like(a, -np.inf)
            out[:k - h] = np.maximum(a[:k - h], a[h:])
            tab[l0, l1, l2] = np.moveaxis(out, 0, ax)
        _M_TABLE = tab
    return _M_TABLE


def _m_bound(tl, th):
    """max of M over [tl, th] (m, 3) in [0, 1]^3, from the table (cells outward)."""
    tab = _m_table()
    k = _TABLE_K
    i0 = np.clip(np.floor(tl * k), 0, k - 1).astype(np.intp)
    i1 = np.maximum(np.clip(np.ceil(th * k) - 1, 0, k - 1).astype(np.intp), i0)
    lv = np.floor(np.log2(i1 - i0 + 1)).astype(np.intp)
    b = i1 - (1 << lv) + 1                        # two (overlapping) dyadic ranges per axis
    out = np.full(tl.shape[0], -np.inf)
    for s in np.ndindex(2, 2, 2):
        ix = [b[:, j] if s[j] else i0[:, j] for j in range(3)]
        out = np.maximum(out, tab[lv[:, 0], lv[:, 1], lv[:, 2], ix[0], ix[1], ix[2]])
    return out


def _fold(ql, qh):
    """Per axis, the local coordinates of [ql, qh] folded into one interval of [0, 1]."""
    kl, kh = np.floor(ql), np.floor(qh)
    tl, th = ql - kl, qh - kh
    one = kl == kh
    two = kh == kl + 1
    flo = np.where(one, tl, 0.0)
    fhi = np.where(one, th, np.where(two, np.maximum(1.0 - tl, th), 1.0))
    return np.clip(flo - 1e-12, 0.0, 1.0), np.clip(fhi + 1e-12, 0.0, 1.0)


def _perlin_enclosure(ql, qh, seed: int):
    """(lo, hi) of the real Perlin noise over boxes [ql, qh] (m, 3), finite q only."""
    fl, fh = _fold(ql, qh)
    mb = _m_bound(fl, fh)
    lo, hi = -mb, mb
    one = np.all(np.floor(ql) == np.floor(qh), axis=1)
    if np.any(one):
        k = np.floor(ql[one])
        tl = np.clip(ql[one] - k - 1e-12, 0.0, 1.0)
        th = np.clip(qh[one] - k + 1e-12, 0.0, 1.0)
        t0 = (tl + th) / 2
        w = _weights_iv(tl, th)
        dfl, dfh = _dfade_iv(tl, th)
        u0 = _fade(t0)
        val = 0.0
        dl = [0.0, 0.0, 0.0]
        dh = [0.0, 0.0, 0.0]
        dlo = dhi = 0.0
        for c in _CUBE:
            ci = c.astype(int)
            g = _GRADS[H.hash_index(k[:, 0] + c[0], k[:, 1] + c[1], k[:, 2] + c[2], seed).astype(np.intp)]
            # corner term d = g.(t - c): linear, exact bounds per component
            a0, a1 = g * (tl - c), g * (th - c)
            d_lo, d_hi = np.minimum(a0, a1).sum(axis=1), np.maximum(a0, a1).sum(axis=1)
            d0 = (g * (t0 - c)).sum(axis=1)
            w0 = np.prod(np.where(ci == 1, u0, 1.0 - u0), axis=1)
            val = val + w0 * d0
            wl = np.prod(np.where(ci == 1, w[1][0], w[0][0]), axis=1)
            wh = np.prod(np.where(ci == 1, w[1][1], w[0][1]), axis=1)
            p = np.stack([wl * d_lo, wl * d_hi, wh * d_lo, wh * d_hi])
            dlo, dhi = dlo + p.min(axis=0), dhi + p.max(axis=0)
            for i in range(3):
                # dW_c/dt_i = (+-) fade'(t_i) prod_{j != i} w_j, then times d; plus W_c g_ci
                ol = np.prod(np.where(ci == 1, w[1][0], w[0][0])[:, [j for j in range(3) if j != i]], axis=1)
                oh = np.prod(np.where(ci == 1, w[1][1], w[0][1])[:, [j for j in range(3) if j != i]], axis=1)
                sg = 1.0 if ci[i] == 1 else -1.0
                fl_, fh_ = dfl[:, i] * ol, dfh[:, i] * oh              # >= 0
                q = np.stack([fl_ * d_lo, fl_ * d_hi, fh_ * d_lo, fh_ * d_hi]) * sg
                r = np.stack([wl * g[:, i], wh * g[:, i]])
                dl[i] = dl[i] + q.min(axis=0) + r.min(axis=0)
                dh[i] = dh[i] + q.max(axis=0) + r.max(axis=0)
        clo, chi = val, val
        scale = np.abs(val) + 2.0
        for i in range(3):
            h0, h1 = tl[:, i] - t0[:, i], th[:, i] - t0[:, i]          # h0 <= 0 <= h1
            p = np.stack([dl[i] * h0, dl[i] * h1, dh[i] * h0, dh[i] * h1])
            clo, chi = clo + p.min(axis=0), chi + p.max(axis=0)
            scale = scale + np.abs(p).max(axis=0)
        # float64 rounding of these few dozen operations on O(1) values
        marg = 64 * EPS64 * (scale + np.abs(dlo) + np.abs(dhi) + 8.0)
        lo1 = np.maximum(np.maximum(clo, dlo) - marg, lo[one])
        hi1 = np.minimum(np.minimum(chi, dhi) + marg, hi[one])
        lo[one], hi[one] = lo1, hi1
    return lo, hi


def _perlin_interval(n, q, seed, args, attr_range):
    """(interval, bad) of Perlin node n from its q arguments' (interval, bad): the assumed range
    intersected with the enclosures above plus the float32 error of the noise's arithmetic."""
    (ql, qh), qbad = (np.stack([a[0][0] for a in args], axis=1), np.stack([a[0][1] for a in args], axis=1)), \
        args[0][1] | args[1][1] | args[2][1]
    lo, hi = np.full(ql.shape[0], attr_range[0]), np.full(ql.shape[0], attr_range[1])
    ok = ~qbad & np.all(np.abs(ql) <= Q_MAX, axis=1) & np.all(np.abs(qh) <= Q_MAX, axis=1)
    if np.any(ok):
        elo, ehi = _perlin_enclosure(ql[ok], qh[ok], seed)
        e = _perlin_poly_err(seed)
        lo[ok] = np.maximum(lo[ok], elo - e)
        hi[ok] = np.minimum(hi[ok], ehi + e)
    return (lo, hi), qbad


def _tight_pass(plan, lo, hi, override=None) -> dict:
    """The natural pass with each Perlin node bounded by _perlin_interval instead of its IR
    (whose natural bound is its whole assumed range), so the noise interiors are not walked.
    override: {id(node): (lo, hi, rows)}: on those rows the node's interval is replaced by
    [lo, hi] (not NaN) before its users read it (scene/lipschitz.py: the density over the set
    where a sub-expression lies beyond a threshold)."""
    m, coords = box_coords(lo, hi)
    out: dict[int, tuple] = {}
    memo: dict = {}
    with np.errstate(all="ignore"):
        for n in plan.outer:
            i = id(n)
            if i in plan.perlin:
                q, seed = plan.perlin[i]
                out[i] = _perlin_interval(n, q, seed, [out[id(a)] for a in q], n.attr)
            else:
                out[i] = natural(n, [out[id(a)] for a in n.args], m, coords, EPS32, TINY32, memo)
            if override and i in override:
                olo, ohi, rows = override[i]
                (vl, vh), bad = out[i]
                out[i] = ((np.where(rows, olo, vl), np.where(rows, ohi, vh)), np.where(rows, False, bad))
    return out


@dataclass
class _Plan:
    order: list                 # the density DAG, arguments first
    perlin: dict                # id -> (q nodes, seed) of its Perlin nodes
    outer: list                 # the DAG with each Perlin node's arguments read as its q nodes


_PLANS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _plan(root) -> _Plan:
    plan = _PLANS.get(root)
    if plan is None:
        order = topo_order([root])
        perlin = {id(n): p for n in order if (p := _perlin_args(n)) is not None}
        # arguments before users, a Perlin node's arguments being its q nodes
        outer = topo_order([root], lambda n: perlin[id(n)][0] if id(n) in perlin else n.args)
        plan = _PLANS[root] = _Plan(order, perlin, outer)
    return plan


def _prove_empty(plan: _Plan, lo, hi, centred: bool = True):
    """Per box: proven where the bounds show the float32 density <= 0 and never NaN."""
    res = _tight_pass(plan, lo, hi) if centred else natural_pass(plan.order, lo, hi)
    (_, ub), bad = res[id(plan.order[-1])]
    return ~bad & (ub <= 0)


_CORNERS = np.array(list(np.ndindex(2, 2, 2)), np.float64)[:, ::-1]   # (dx, dy, dz), dz slowest


def _decide(plan: _Plan, lo, hi, refine: int, centred: bool = True) -> np.ndarray:
    """Proven-empty flag per box; an undecided box is split 2x2x2 up to `refine` times and is
    empty when all its parts are. A box whose centre has density > 0 (or NaN) in the float64
    reference cannot be proven empty (every bound holds the real value there): not split."""
    empty = _prove_empty(plan, lo, hi, centred)
    und = np.flatnonzero(~empty)
    if refine > 0 and und.size:
        with np.errstate(all="ignore"):
            rho, = evaluate([plan.order[-1]], (lo[und] + hi[und]) / 2)
        und = und[rho <= 0]
    if refine > 0 and und.size:
        l, h = lo[und], hi[und]
        mid = (l + h) / 2
        # child k: [lo or mid, mid or hi] per axis; the children cover the box exactly
        slo = np.where(_CORNERS[None] > 0, mid[:, None], l[:, None]).reshape(-1, 3)
        shi = np.where(_CORNERS[None] > 0, h[:, None], mid[:, None]).reshape(-1, 3)
        empty[und] = _decide(plan, slo, shi, refine - 1, centred).reshape(-1, 8).all(axis=1)
    return empty


@dataclass
class SkipGrid:
    lo: np.ndarray          # float32 corner of cell (0, 0, 0)
    h: np.ndarray           # float32 cell sizes
    n: tuple[int, int, int]
    occupied: np.ndarray    # bool, shape (n2, n1, n0): [k, j, i]

    def cell_boxes(self):
        """(lo, hi) of every cell, padded, float64, in the order i + n0 (j + n1 k)."""
        n0, n1, n2 = self.n
        k, j, i = np.meshgrid(np.arange(n2), np.arange(n1), np.arange(n0), indexing="ij")
        idx = np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1).astype(np.float64)
        lo, h = self.lo.astype(np.float64), self.h.astype(np.float64)
        clo, chi = lo + idx * h, lo + (idx + 1) * h
        scale = np.max(np.abs(np.concatenate([lo, lo + np.array(self.n) * h]))) + np.sum(np.array(self.n) * h)
        pad = PAD_CELLS * h + PAD_ULPS * EPS32 * scale
        return clo - pad, chi + pad

    def words(self) -> np.ndarray:
        """The scene-data words (runtime_c/skip.h), as float32."""
        bits = np.packbits(self.occupied.ravel().astype(np.uint8), bitorder="little")
        nwords = -(-bits.size // 4)
        b = np.zeros(4 * nwords, np.uint8)
        b[:bits.size] = bits
        head = np.zeros(HEADER_WORDS, np.float32)
        head[0:3], head[3:6], head[6:9] = self.lo, self.h, np.array(self.n, np.float32)
        return np.concatenate([head, b.view(np.float32)])

    @property
    def empty_fraction(self) -> float:
        return float(1.0 - self.occupied.mean())


def build_grid(density, lo, hi, cells: int = DEFAULT_CELLS, refine: int | None = None,
               centred: bool = True) -> SkipGrid | None:
    """The occupancy grid of a density (its IR root) over the float32 box [lo, hi], or None
    where there is nothing to gain or prove (an infinite or flat box, no empty cell, a density
    too large for WORK_BUDGET even at MIN_CELLS).
    refine: how many times an undecided cell is split 2x2x2; centred: use centred forms."""
    lo32 = np.asarray(lo, np.float32)
    hi32 = np.asarray(hi, np.float32)
    ext = hi32.astype(np.float64) - lo32.astype(np.float64)
    if not (np.all(np.isfinite(ext)) and np.all(ext > 0)):
        return None
    plan = _plan(density)
    refine = DEFAULT_REFINE if refine is None else int(refine)
    # the cost budget: cells^3 boxes (x 8 per refinement, at most) times the nodes walked
    cost = len(plan.outer) * (1 + 8 * refine)
    cells = min(int(cells), int((WORK_BUDGET / cost) ** (1.0 / 3.0)))
    if cells < MIN_CELLS:
        return None
    n = [max(1, int(math.ceil(cells * e / ext.max() - 1e-9))) for e in ext]
    h = (ext / n).astype(np.float32)
    # cells must reach hi in float: round each size up until n h >= extent
    for k in range(3):
        while float(lo32[k]) + n[k] * float(h[k]) < float(hi32[k]):
            h[k] = np.nextafter(h[k], np.float32(np.inf))
    g = SkipGrid(lo32, h, tuple(n), np.ones((n[2], n[1], n[0]), bool))
    blo, bhi = g.cell_boxes()
    occ = np.ones(blo.shape[0], bool)
    step = 4096                                 # bounded memory on big IRs
    for s in range(0, blo.shape[0], step):
        occ[s:s + step] = ~_decide(plan, blo[s:s + step], bhi[s:s + step], refine, centred)
    g.occupied = occ.reshape(n[2], n[1], n[0])
    return None if occ.all() else g      # nothing to skip: no hook, no DDA cost


def volume_grids(densities, boxes, cells: int = DEFAULT_CELLS) -> list[SkipGrid | None]:
    """Per volume (density root, (lo, hi) in the scene frame) its grid or None."""
    return [build_grid(d, lo, hi, cells) for d, (lo, hi) in zip(densities, boxes)]


def pack(grids, base_word: int, align_words: int = 4) -> tuple[list[int | None], np.ndarray]:
    """Word offsets (from the start of the scene buffer; the first at or after base_word) and
    the float32 words of the grids that exist, each 16-byte aligned."""
    offs, parts, at = [], [], base_word
    for g in grids:
        if g is None:
            offs.append(None)
            continue
        pad = (-at) % align_words
        if pad:
            parts.append(np.zeros(pad, np.float32))
            at += pad
        w = g.words()
        offs.append(at)
        parts.append(w)
        at += w.size
    data = np.concatenate(parts) if parts else np.zeros(0, np.float32)
    return offs, data


def hook_source(offsets: list[int | None], lips: list | None = None) -> str:
    """The prelude's `vdsl_scene_next_interval` (march.h (c)): volume v's grid at word
    offsets[v] of the scene data (None: no grid, the whole box). lips: per volume a
    scene/lipschitz.py LipschitzSkip or None; where one is given, the hook sphere-traces with
    it (skip.h vdsl_lip_next, which calls the prelude's vdsl_scene_lipschitz) inside the grid's
    runs."""
    lines = ['#include "skip.h"',
             "VDSL_INLINE int vdsl_scene_next_interval(VDSL_SCENE_DATA_T scene, int v, "
             "const VDSL_REAL o[3], const VDSL_REAL d[3], VDSL_REAL box0, VDSL_REAL box1, "
             "VDSL_REAL t, VDSL_REAL *a, VDSL_REAL *b) {",
             "  long off = -1;"]
    for v, lp in enumerate(lips or []):
        if lp is None:
            continue
        o = offsets[v] if v < len(offsets) else None
        g = f"(VDSL_GLOBAL const float *)scene + {int(o)}l" if o is not None else "0"
        lines.append(f"  if (v == {v}) return vdsl_lip_next(scene, {v}, scene ? {g} : 0, o, d, "
                     f"box0, box1, t, a, b, {lp.c_args()});")
    for v, o in enumerate(offsets):
        if o is not None:
            lines.append(f"  if (v == {v}) off = {int(o)}l;")
    lines += ["  if (off < 0 || !scene) {   /* no grid (or no scene data): the whole box */",
              "    if (!(box1 > t)) return 0;",
              "    *a = box0; *b = box1; return 1;",
              "  }",
              "  return vdsl_skip_next((VDSL_GLOBAL const float *)scene + off, o, d, box0, box1, t, a, b);",
              "}"]
    return "\n".join(lines)


def frame_boxes(program, origin) -> list:
    """The volumes' boxes as the marcher gets them: world boxes minus the frame origin in
    float64 (model.scene.shift_objects), then float32 (the parameter block)."""
    from vdsl.scene.volumes import volume_boxes
    out = []
    for b in volume_boxes(program):
        if b is None:
            out.append(None)
            continue
        lo = np.asarray(b[0], np.float64) - np.asarray(origin, np.float64)
        hi = np.asarray(b[1], np.float64) - np.asarray(origin, np.float64)
        out.append((lo.astype(np.float32), hi.astype(np.float32)))
    return out


def scene_grids(program, vols, origin) -> list[SkipGrid | None] | None:
    """The grids of a program's scene (vols: frame_volumes' lowered volumes), or None when
    skipping is off."""
    opts = options(program)
    if not opts.enabled:
        return None
    out = []
    for (dens, _, _), box in zip(vols, frame_boxes(program, origin)):
        out.append(None if box is None else build_grid(dens.s, box[0], box[1], opts.cells))
    return out
