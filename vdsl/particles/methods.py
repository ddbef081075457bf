"""Appendix A's child algorithms, vectorised over guides: each returns the children's offsets
from their guide, (G, C, 3), and the per-child values the method adds (level, bump, arclength).

`p` holds the per-guide parameters as arrays ((G,) or (G, 3)); `rng` is a random.Stream over
(guides, child index). Walks recur over the child index (a loop of C vector steps over the
guides); everything else is closed form.
"""
from __future__ import annotations

import numpy as np

from vdsl.particles.random import ALGO

S0 = ALGO                 # stream numbers the methods draw from


def _col(a):
    return np.asarray(a, dtype=np.float64)[:, None]


def _unitize(v, fallback):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 0, v / np.where(n > 0, n, 1.0), fallback)


def box_fill(p, rng, C, fields):
    u = np.stack([rng.u(S0 + k) for k in range(3)], axis=-1) - 0.5
    return {"offset": u * p["size"][:, None, :]}


def sphere_fill(p, rng, C, fields):
    # r = R u^(1/3): radial density ~ r^2 (uniform in the ball). The appendix's code takes
    # r = R u, which crowds the centre (density ~ 1/r^2): docs/particles.md.
    r = _col(p["radius"]) * np.cbrt(rng.u(S0 + 2))
    return {"offset": rng.unit(S0) * r[..., None]}


def sphere_surface(p, rng, C, fields):
    return {"offset": rng.unit(S0) * _col(p["radius"])[..., None]}


def cauliflower(p, rng, C, fields, clumps: int, levels: int):
    G = len(p["radius"])
    offs, lev, bump = [], [], []
    parent = np.zeros((G, 1, 3))
    r = _col(p["radius"])
    scale = _col(p["scale"])
    first = 0
    for k in range(1, levels + 1):
        n = clumps ** k
        idx = np.arange(first, first + n, dtype=np.uint64)[None, :]
        d = rng.unit(S0, idx)
        centre = np.repeat(parent, clumps, axis=1) + d * r[..., None]
        offs.append(centre)
        r = r * scale
        lev.append(np.full((G, n), float(k)))
        bump.append(np.broadcast_to(r, (G, n)))
        parent = centre
        first += n
    return {"offset": np.concatenate(offs, axis=1), "level": np.concatenate(lev, axis=1),
            "bump": np.concatenate(bump, axis=1)}


def curve(p, rng, C, fields):
    """Constant curvature kappa and torsion tau = helicity*kappa from the guide, tangent T0 and
    normal N0, sampled every length/C in arc length (the Frenet solution; see docs for how the
    appendix's formula differs)."""
    T = _unitize(p["tangent"], np.array([1.0, 0, 0]))
    N = p["normal"] - np.sum(p["normal"] * T, axis=-1, keepdims=True) * T
    alt = np.where(np.abs(T[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    alt = alt - np.sum(alt * T, axis=-1, keepdims=True) * T
    N = _unitize(N, _unitize(alt, np.array([0, 1.0, 0])))
    B = np.cross(T, N)
    k = _col(p["curvature"])
    tau = _col(p["helicity"]) * k
    w = np.sqrt(k * k + tau * tau)
    s = _col(p["length"]) / max(C, 1) * np.arange(C)[None, :]
    safe = np.where(w > 0, w, 1.0)
    ws = w * s
    with np.errstate(invalid="ignore", divide="ignore"):
        a_t = np.where(w > 0, (tau * tau / (safe * safe)) * s + (k * k / safe ** 3) * np.sin(ws), s)
        a_n = np.where(w > 0, (k / (safe * safe)) * (1.0 - np.cos(ws)), 0.0)
        a_b = np.where(w > 0, (k * tau / (safe * safe)) * (s - np.sin(ws) / safe), 0.0)
    off = a_t[..., None] * T[:, None] + a_n[..., None] * N[:, None] + a_b[..., None] * B[:, None]
    return {"offset": off, "arclength": s + np.zeros_like(a_t)}


def _mix(p):
    mixin = np.asarray(p["mixin"], dtype=np.float64)
    mixout = np.asarray(p["mixout"], dtype=np.float64) if "mixout" in p else 1.0 - mixin
    return mixin, mixout


def _recur(raw, mixin, mixout):
    """walk_k = mixin walk_{k-1} + mixout raw_k; positions are the running sums of walk."""
    if not np.any(mixin):
        return np.cumsum(raw * mixout[:, None, None] if np.ndim(mixout) else raw * mixout, axis=1)
    G, C, _ = raw.shape
    out = np.empty_like(raw)
    walk = np.zeros((G, 3))
    pos = np.zeros((G, 3))
    mi, mo = np.broadcast_to(mixin, (G,))[:, None], np.broadcast_to(mixout, (G,))[:, None]
    for c in range(C):
        walk = walk * mi + raw[:, c] * mo
        pos = pos + walk
        out[:, c] = pos
    return out


def random_walk(p, rng, C, fields, spherical: bool):
    if spherical:
        raw = rng.unit(S0)
    else:
        raw = np.stack([rng.u(S0 + k) for k in range(3)], axis=-1) - 0.5
    raw = raw * _col(p["step"])[..., None]
    return {"offset": _recur(raw, *_mix(p))}


def levy_flight(p, rng, C, fields):
    mu = _col(p["mu"])
    length = _col(p["min"]) * np.power(rng.u(S0 + 2), 1.0 / (1.0 - mu))
    return {"offset": _recur(rng.unit(S0) * length[..., None], *_mix(p))}


def directed_walk(p, rng, C, fields):
    d = _unitize(p["direction"], np.zeros(3))
    raw = (rng.unit(S0) + _col(p["bias"])[..., None] * d[:, None, :]) * _col(p["step"])[..., None]
    return {"offset": _recur(raw, *_mix(p))}


def _normal_sign(fields, pts):
    """(outward unit normal, sign of f: +1 inside, -1 outside, 0 on) at pts (M, 3)."""
    g = fields["grad"](pts)
    n = -_unitize(g, np.zeros(3))       # f > 0 inside: the gradient points inwards
    return n, np.sign(fields["f"](pts))


def _tangent_step(rng, c, n):
    u = rng.unit(S0, np.array([[c]], dtype=np.uint64))[:, 0]
    t = u - np.sum(u * n, axis=-1, keepdims=True) * n
    return _unitize(t, u), u


def surface_walk(p, rng, C, fields, guide_pos):
    mixin, mixout = _mix(p)
    G = len(guide_pos)
    mi = np.broadcast_to(mixin, (G,))[:, None]
    mo = np.broadcast_to(mixout, (G,))[:, None]
    step = _col(p["step"])
    pos = guide_pos.copy()
    walk = np.zeros((G, 3))
    out = np.empty((G, C, 3))
    for c in range(C):
        n, sgn = _normal_sign(fields, pos)
        t, _ = _tangent_step(rng, c, n)
        walk = walk * mi + step * (sgn[:, None] * n + t) * mo
        pos = fields["project"](pos + walk)
        out[:, c] = pos
    return {"offset": out - guide_pos[:, None, :]}


def fill_walk(p, rng, C, fields, guide_pos, outside: bool):
    """The appendix's CorrelatedFillIS, plus one rule so that children stay in the region: a
    step from inside that would leave it is halved (up to 10 times) or else not taken."""
    mixin, mixout = _mix(p)
    G = len(guide_pos)
    mi = np.broadcast_to(mixin, (G,))[:, None]
    mo = np.broadcast_to(mixout, (G,))[:, None]
    step = _col(p["step"])
    sign = -1.0 if outside else 1.0
    f = (lambda x: sign * fields["f"](x))
    pos = guide_pos.copy()
    walk = np.zeros((G, 3))
    out = np.empty((G, C, 3))
    fp = f(pos)
    for c in range(C):
        u = rng.unit(S0, np.array([[c]], dtype=np.uint64))[:, 0]
        ins = fp > 0
        nxt = walk * mi + step * u * mo       # inside: let it go
        if not ins.all():
            o = ~ins
            n, _ = _normal_sign(fields, pos[o])
            n = n * sign
            t = u[o] - np.sum(u[o] * n, axis=-1, keepdims=True) * n
            t = _unitize(t, u[o])
            nxt[o] = walk[o] * mi[o] + step[o] * (-n + t) * mo[o]   # outside: back towards it
        cand = pos + nxt
        fc = f(cand)
        bad = ins & ~(fc > 0)
        for _ in range(10):
            if not bad.any():
                break
            nxt[bad] *= 0.5
            cand[bad] = pos[bad] + nxt[bad]
            fc[bad] = f(cand[bad])
            bad = ins & ~(fc > 0)
        nxt[bad] = 0.0
        cand[bad] = pos[bad]
        fc[bad] = fp[bad]
        pos, walk, fp = cand, nxt, fc
        out[:, c] = pos
    return {"offset": out - guide_pos[:, None, :]}


class NoRoom(Exception):
    def __init__(self, guide_row: int, tries: int):
        self.guide_row, self.tries = guide_row, tries


def implicit_fill(p, rng, C, fields, guide_pos, outside: bool, max_tries: int = 200):
    """Uniform in {f > 0} (or f < 0) within the guide's ball: candidates j = 0, 1, .. of each
    guide (counter-based, so chunking cannot change which are kept), the first C accepted."""
    G = len(guide_pos)
    R = np.asarray(p["radius"], dtype=np.float64)
    sign = -1.0 if outside else 1.0
    out = np.empty((G, C, 3))
    have = np.zeros(G, dtype=np.int64)
    tried = 0
    batch = max(2 * C, 16)
    while (have < C).any():
        todo = np.nonzero(have < C)[0]
        if tried >= max_tries * max(C, 1):
            raise NoRoom(int(todo[0]), tried)
        idx = np.arange(tried, tried + batch, dtype=np.uint64)[None, :]
        sub = type(rng)(rng.ids[todo, 0], np.zeros(0), rng.seed)
        d = sub.unit(S0, idx) * (R[todo, None] * np.cbrt(sub.u(S0 + 2, idx)))[..., None]
        pts = guide_pos[todo, None, :] + d
        ok = (sign * fields["f"](pts.reshape(-1, 3))).reshape(len(todo), batch) > 0
        for row, g in enumerate(todo):
            sel = d[row][ok[row]][: C - have[g]]
            out[g, have[g]: have[g] + len(sel)] = sel
            have[g] += len(sel)
        tried += batch
    return {"offset": out}
