"""Lowering rules of the built-in forms: one builder per form of vdsl/lang/signatures.py.

A builder gets the lowerer and the form's bound arguments (field parameters as AST, lowered on
demand with L.value / L.scalar; constants as Python values) and returns a FieldValue. Seed
equations are cited per form; where the seed's text disagrees with its mathematics, the
comment says which one is implemented (docs/differentiation.md and docs/language.md record it).
"""
from __future__ import annotations

import math

import numpy as np

from vdsl.ir import build as B
from vdsl.ir.diff import gradient, jacobian
from vdsl.ir.fieldvalue import (FieldValue, const_vec, mat_mat, mat_vec, outer, scalar, transpose, vcross,
                         vdot, vlen, vscale, vsub)
from vdsl.ir.node import VARS, make
from vdsl.ir.primitives import PRIMITIVES

# ---- small helpers ----------------------------------------------------------------------------


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return tuple(float(c) for c in v / np.linalg.norm(v))


def rotation_matrix(axis, angle) -> np.ndarray:
    """Right-hand rotation by `angle` about `axis` (Rodrigues).

    Eq. 1.48 writes the sine term with τ_k (τ_k)_ij = ε_ijk, i.e. v × α̂: that turns the other
    way (a feature at +x goes to -y for +90° about +z). The contract's right-hand rule wins:
    R v = v cos α + (α̂ × v) sin α + α̂ (α̂·v)(1 - cos α). tests/ir/test_transforms.py shows both.
    """
    a = np.asarray(_unit(axis))
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.cos(angle) * np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * np.outer(a, a)


def _mat_nodes(m) -> tuple:
    return tuple(B._n(float(c)) for c in np.asarray(m).reshape(-1))


def _safe_div(a, b, ok):
    """select(ok, a / b, 0) whose derivative is finite where ok is false: the division there
    is by 1, so the reverse sweep never forms 0/0 or 0*inf in the unchosen branch."""
    return B.select(ok, B.div(a, B.select(ok, b, 1.0)), 0.0)


def _safe_normalize(comps):
    """v / |v|, scale-invariant: v is first divided by m = max |v_i|, so |w|^2 is in [1, 3]
    and neither underflows (tiny v) nor overflows (huge v); normalize(0) = 0, derivative 0.
    The scaling cancels exactly in the derivative too (normalize(c w) = normalize(w))."""
    m = _reduce(B.max_, [B.abs_(c) for c in comps])
    ok = B.gt(m, 0.0)
    w = tuple(_safe_div(c, m, ok) for c in comps)
    n2 = vdot(w, w)
    inv = _safe_div(1.0, B.sqrt(n2), B.gt(n2, 0.0))
    return tuple(B.mul(c, inv) for c in w)


def _reduce(op, nodes):
    acc = nodes[0]
    for n in nodes[1:]:
        acc = op(acc, n)
    return acc


# ---- surface maps (chapter 10) -------------------------------------------------------------


def cpt_of(f: FieldValue) -> tuple:
    """x - f ∇f (eq. 5.5 / 10.1)."""
    g = gradient(f.s)
    return tuple(B.sub(x, B.mul(f.s, gi)) for x, gi in zip(VARS, g))


MAX_NPT_STEP = 1e6


def npt_step(f_node, point):
    """One near-point step (eq. 10.15) evaluated at `point`: p - f(p) ∇f(p) / |∇f(p)|².

    Where |∇f|² = 0 (an extremum or saddle) the step is not defined, and where it is tiny the
    step |f|/|∇f| is meaningless (the linearisation finds no surface a million units away) and
    overflows with its Jacobian: the point stays put unless |f| < 1e6 |∇f| (MAX_NPT_STEP).
    """
    g = gradient(f_node)
    fv = FieldValue("scalar", (f_node,)).compose(point).s
    gp = FieldValue("vector", g).compose(point).comps
    g2 = vdot(gp, gp)
    ok = B.gt(B.mul(g2, MAX_NPT_STEP ** 2), B.mul(fv, fv))
    k = _safe_div(fv, g2, ok)   # finite derivative (Jacobian of npt) there too
    return tuple(B.sub(p, B.mul(k, gi)) for p, gi in zip(point, gp)), fv


def inpt_of(f: FieldValue, threshold: float, iterations: int) -> tuple:
    """Algorithm 5 with a fixed iteration count: points already within `threshold` freeze."""
    point = VARS
    point, _ = npt_step(f.s, point)
    for _ in range(iterations - 1):
        nxt, fv = npt_step(f.s, point)
        moving = B.gt(B.abs_(fv), threshold)
        point = tuple(B.select(moving, n, p) for n, p in zip(nxt, point))
    return point


# ---- Perlin noise (6.2): Perlin's improved noise, expanded into IR ------------------------------


def perlin_node(seed: int, p=VARS):
    cell = [B.floor(c) for c in p]
    frac = [B.sub(c, i) for c, i in zip(p, cell)]

    def fade(t):  # 6t^5 - 15t^4 + 10t^3
        return B.mul(B.mul(t, B.mul(t, t)), B.add(B.mul(t, B.sub(B.mul(t, 6.0), 15.0)), 10.0))

    u = [fade(t) for t in frac]
    corner = {}
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                ix, iy, iz = (B.add(cell[0], float(dx)), B.add(cell[1], float(dy)), B.add(cell[2], float(dz)))
                off = (B.sub(frac[0], float(dx)), B.sub(frac[1], float(dy)), B.sub(frac[2], float(dz)))
                g = [B.hashgrad(ix, iy, iz, seed, k) for k in range(3)]
                corner[dx, dy, dz] = vdot(g, off)

    def lerp(t, a, b):
        return B.add(a, B.mul(t, B.sub(b, a)))

    # |g·d| <= |g| |d| <= √2 · √3 at every corner, and the fade weights are convex, so
    # |noise| <= √6: a proven range for interval analysis (bounds inference, stamping).
    x00 = lerp(u[0], corner[0, 0, 0], corner[1, 0, 0])
    x10 = lerp(u[0], corner[0, 1, 0], corner[1, 1, 0])
    x01 = lerp(u[0], corner[0, 0, 1], corner[1, 0, 1])
    x11 = lerp(u[0], corner[0, 1, 1], corner[1, 1, 1])
    return B.assume(lerp(u[2], lerp(u[1], x00, x10), lerp(u[1], x01, x11)), -math.sqrt(6), math.sqrt(6))


def fractal_of(noise: FieldValue, octaves: int, r: float, freq: float, fjump: float, offset) -> FieldValue:
    """Eq. 6.1 with N octaves n = 0 .. N-1.

    The seed sums n = 0 .. N (N+1 terms) but normalises with (1-r)/(1-r^N), the reciprocal of
    the sum of N terms; the stated intent (keep the noise's range) needs the sum over N terms.
    """
    norm = (1 - r) / (1 - r ** octaves)
    rel = vsub(VARS, const_vec(offset))
    acc = None
    for n in range(octaves):
        s = freq * fjump ** n
        term = noise.compose(vscale(s, rel)).map(lambda c, w=r ** n * norm: B.mul(w, c))
        acc = term if acc is None else FieldValue(noise.kind, tuple(B.add(a, b) for a, b in zip(acc.comps, term.comps)))
    return acc.as_kind("scalar" if noise.kind == "sdf" else noise.kind)


# ---- transforms (1.4, table 1.1) ---------------------------------------------------------------


def translate_of(f: FieldValue, by) -> FieldValue:
    return f.compose(vsub(VARS, const_vec(by)))          # eq. 1.13, every kind


def scale_of(f: FieldValue, t, about) -> FieldValue:
    uniform = not isinstance(t, tuple)
    tv = (float(t),) * 3 if uniform else tuple(float(c) for c in t)
    c = const_vec(about)
    p = tuple(B.add(B.div(B.sub(x, ci), ti), ci) for x, ci, ti in zip(VARS, c, tv))   # eq. 1.15
    g = f.compose(p)
    T = np.diag(tv)
    if f.kind == "vector":      # eq. 1.21: t v(...); per axis: diag(t) v
        return FieldValue("vector", mat_vec(_mat_nodes(T), g.comps))
    if f.kind == "matrix":      # eq. 1.22: t^2 m(...); per axis: diag(t) m diag(t)
        return FieldValue("matrix", mat_mat(mat_mat(_mat_nodes(T), g.comps), _mat_nodes(T)))
    if f.kind == "sdf":         # eq. 1.24: t d(...); only a uniform scale keeps distances
        return g.map(lambda v: B.mul(tv[0], v)) if uniform else g.as_kind("scalar")
    return g                    # scalar (1.16), colour (1.23)


def rotate_of(f: FieldValue, axis, angle, about) -> FieldValue:
    R = rotation_matrix(axis, angle)
    c = np.asarray(about, dtype=np.float64)
    Rn, RTn = _mat_nodes(R), _mat_nodes(R.T)
    rel = vsub(VARS, const_vec(c))
    p = tuple(B.add(q, B._n(float(ci))) for q, ci in zip(mat_vec(RTn, rel), c))      # eq. 1.26
    g = f.compose(p)
    if f.kind == "vector":
        return FieldValue("vector", mat_vec(Rn, g.comps))                          # eq. 1.28
    if f.kind == "matrix":
        return FieldValue("matrix", mat_mat(mat_mat(Rn, g.comps), RTn))            # eq. 1.29
    return g                                                                       # 1.27, 1.30


# ---- the builders --------------------------------------------------------------------------


def _primitive(op, params):
    """The builder of a form that is one primitive (its `form` slot in the primitive table)."""
    return lambda L, a: scalar(make(op, tuple(L.scalar(a[name]) for name in params)))


def _variadic(fn):
    return lambda L, a: scalar(_reduce(fn, [L.scalar(e) for e in a["fields"]]))


def _sphere(L, a):
    return scalar(B.sub(a["radius"], vlen(vsub(VARS, const_vec(a["center"])))), "sdf")


def _axial(axis):
    n = const_vec(_unit(axis))
    z = vdot(VARS, n)
    perp = vsub(VARS, vscale(z, n))
    return z, perp


def _ellipse(L, a):
    z, perp = _axial(a["axis"])
    return scalar(B.sub(B.sub(1.0, B.div(B.mul(z, z), a["r_major"] ** 2)),
                        B.div(vdot(perp, perp), a["r_minor"] ** 2)))


def _torus(L, a):
    R, r = a["r_major"], a["r_minor"]
    _, perp = _axial(a["axis"])
    inner = B.add(vdot(VARS, VARS), R * R - r * r)
    return scalar(B.sub(B.mul(4 * R * R, vdot(perp, perp)), B.mul(inner, inner)))


def _box(L, a):
    q = int(a["q"])
    terms = [B.powi(c, 2 * q) for c in VARS]
    return scalar(B.sub(a["radius"] ** (2 * q), B.sum_(terms)))


def _plane(L, a):
    n = const_vec(_unit(a["normal"]))
    return scalar(B.neg(vdot(vsub(VARS, const_vec(a["point"])), n)), "sdf")


def _cone(L, a):
    """Table 2.1's piecewise cone: x·n where x·n < 0, h - x·n where x·n > h, else x·n - |x| cos θ."""
    n = const_vec(_unit(a["axis"]))
    z = vdot(VARS, n)
    h = float(a["height"])
    side = B.sub(z, B.mul(math.cos(a["angle"]), vlen(VARS)))
    return scalar(B.select(B.gt(0.0, z), z, B.select(B.gt(z, h), B.sub(h, z), side)))


def _cylinder(L, a):
    _, perp = _axial(a["axis"])
    return scalar(B.sub(a["radius"], vlen(perp)), "sdf")


GOLDEN = (1 + math.sqrt(5)) / 2


def _icosahedron(L, a):
    """Table 2.1: the cosine sum inside |x| <= 1.8π, the constant -1.8π outside (its outer condition)."""
    x, y, z = VARS
    T = GOLDEN
    terms = [B.cos(B.add(x, B.mul(T, y))), B.cos(B.sub(x, B.mul(T, y))),
             B.cos(B.add(y, B.mul(T, z))), B.cos(B.sub(y, B.mul(T, z))),
             B.cos(B.sub(z, B.mul(T, x))), B.cos(B.add(z, B.mul(T, x)))]
    inside = B.sub(B.sum_(terms), 2.0)
    return scalar(B.select(B.gt(vlen(VARS), 1.8 * math.pi), -1.8 * math.pi, inside))


def _steiner(L, a):
    x, y, z = VARS
    xx, yy, zz = B.mul(x, x), B.mul(y, y), B.mul(z, z)
    s = B.sub(B.add(B.add(B.mul(xx, yy), B.mul(xx, zz)), B.mul(yy, zz)), B.mul(B.mul(x, y), z))
    return scalar(B.neg(s))


def _ramp(L, a):
    lo, hi = float(a["lo"]), float(a["hi"])
    f = L.scalar(a["f"])
    return scalar(B.clamp(B.div(B.sub(f, lo), hi - lo), 0.0, 1.0))


def _blinn(L, a):
    """Eq. 2.14, h = Σ exp(f_i/s) - β, computed as log Σ exp(f_i/s) - log β (β > 0).

    The two have the same sign everywhere (log is increasing), so the same surface and inside;
    the log-sum-exp form, shifted by the largest term, never overflows where h's sign is finite.
    For β <= 0, h > 0 everywhere, and the field is the constant 1.
    """
    s, beta = float(a["s"]), float(a["beta"])
    terms = [B.div(L.scalar(e), s) for e in a["fields"]]
    if beta <= 0:
        return scalar(1.0)
    m = _reduce(B.max_, terms)
    # t - m is NaN when both are the same infinity (an argument +inf, or all of them -inf);
    # the largest terms contribute exp(0) = 1 then, so h = m = ±inf as the limit says. Only
    # then: at a finite tie t - m must stay differentiable, or the softmax weight of the tied
    # terms would all go to the one max() picks
    inf_m = B.ge(B.abs_(m), math.inf)
    shifted = [B.select(inf_m, B.select(B.ge(t, m), 0.0, B.sub(t, m)), B.sub(t, m)) for t in terms]
    lse = B.add(m, B.log(B.sum_(B.exp(d) for d in shifted)))
    return scalar(B.sub(lse, math.log(beta)))


def _shell(L, a):
    f, h = L.scalar(a["f"]), float(a["thickness"])
    return scalar(B.min_(B.add(f, h / 2), B.neg(B.sub(f, h / 2))))     # eq. 2.15 via 2.6


def _grad(L, a):
    f = L.value(a["f"])
    if f.kind in ("scalar", "sdf"):
        return FieldValue("vector", gradient(f.s))
    return FieldValue("matrix", jacobian(f.comps))


def _terrain(L, a):
    n = L.scalar(a["noise"])
    mag = B.abs_(n)
    pos = B.mul(a["a_plus"], B.pow_(mag, a["gamma_plus"]))
    negv = B.neg(B.mul(a["a_minus"], B.pow_(mag, a["gamma_minus"])))
    return scalar(B.select(B.ge(n, 0.0), pos, negv))


def _redistance(L, a):
    f = L.value(a["f"])
    p = inpt_of(f, a["threshold"], a["iterations"])
    return scalar(B.mul(B.sign(f.s), vlen(vsub(p, VARS))), "sdf")


def _vdb(L, a) -> FieldValue:
    """vdb(file, grid = ...): the file's grid as gridded fields (one gridsample per component),
    read by vdsl/runtime/vdbgrid.py; the checker resolved the path and the grid's name."""
    from vdsl.core.errors import NOWHERE, VolValueError
    from vdsl.formats.vdb import VdbFileError
    from vdsl.ir import gridref
    from vdsl.runtime.vdbgrid import load_field_grids
    try:
        gclass, comps, box = load_field_grids(a["file"], a["grid"])
    except (VdbFileError, OSError) as e:
        raise VolValueError(f"vdb(): {getattr(e, 'message', e)}", NOWHERE, L.c.filename,
                            L.c.source) from None
    nodes = []
    for g, lo, hi, voxel in comps:
        gid = _VDB_GIDS.get(id(g))
        if gid is None:
            gid = _VDB_GIDS[id(g)] = gridref.register(g)
        attr = (gid, int(a["interp"]), gridref.BOUNDARY["background"], int(a["fd_order"]), lo, hi, voxel)
        node = B.gridsample(*VARS, attr)
        if box is not None and len(comps) == 1 and gclass != "level set":
            # the background beyond the active voxels' box, padded by the interpolation and
            # difference stencils: the same values, and a box interval analysis can prove
            # (a volume's bounds come from the file)
            pad = (int(a["interp"]) + int(a["fd_order"]) + 1) * box[2]
            bg = float(g.header.background[0])
            inside = B.mul(B.mul(B.ge(VARS[0], box[0][0] - pad[0]), B.ge(box[1][0] + pad[0], VARS[0])),
                           B.mul(B.mul(B.ge(VARS[1], box[0][1] - pad[1]), B.ge(box[1][1] + pad[1], VARS[1])),
                                 B.mul(B.ge(VARS[2], box[0][2] - pad[2]), B.ge(box[1][2] + pad[2], VARS[2]))))
            node = B.select(inside, node, bg)
        nodes.append(node)
    if len(nodes) == 3:
        return FieldValue("vector", tuple(nodes))
    return FieldValue("sdf" if gclass == "level set" else "scalar", tuple(nodes))


_VDB_GIDS: dict[int, int] = {}   # id(Grid) -> gridref id (the loader keeps the Grids alive)


BUILDERS = {
    **{op: _primitive(op, p.form.params) for op, p in PRIMITIVES.items() if p.form is not None},
    "min": _variadic(B.min_), "max": _variadic(B.max_),
    "pow": lambda L, a: scalar(L.power(L.scalar(a["f"]), a["e"])),
    "clamp": lambda L, a: scalar(B.clamp(L.scalar(a["f"]), float(a["lo"]), float(a["hi"]))),
    "dot": lambda L, a: scalar(vdot(L.comps(a["v"]), L.comps(a["w"]))),
    "cross": lambda L, a: FieldValue("vector", vcross(L.comps(a["v"]), L.comps(a["w"]))),
    "outer": lambda L, a: FieldValue("matrix", outer(L.comps(a["v"]), L.comps(a["w"]))),
    "length": lambda L, a: scalar(vlen(L.comps(a["v"]))),
    "normalize": lambda L, a: FieldValue("vector", _safe_normalize(L.comps(a["v"]))),
    "transpose": lambda L, a: FieldValue("matrix", transpose(L.comps(a["m"]))),
    "union": _variadic(B.max_), "intersect": _variadic(B.min_),
    "cutout": lambda L, a: scalar(B.min_(L.scalar(a["a"]), B.neg(L.scalar(a["b"])))),
    "mask": lambda L, a: scalar(B.gt(L.scalar(a["f"]), 0.0)),
    "ramp": _ramp, "blinn": _blinn, "shell": _shell,
    "sphere": _sphere, "ellipse": _ellipse, "torus": _torus, "box": _box, "plane": _plane,
    "cone": _cone, "cylinder": _cylinder, "icosahedron": _icosahedron, "steiner": _steiner,
    "translate": lambda L, a: translate_of(L.value(a["f"]), a["by"]),
    "scale": lambda L, a: scale_of(L.value(a["f"]), a["t"], a["about"]),
    "rotate": lambda L, a: rotate_of(L.value(a["f"]), a["axis"], a["angle"], a["about"]),
    "grad": _grad,
    "cpt": lambda L, a: FieldValue("vector", cpt_of(L.value(a["f"]))),
    "npt": lambda L, a: FieldValue("vector", npt_step(L.scalar(a["f"]), VARS)[0]),
    "inpt": lambda L, a: FieldValue("vector", inpt_of(L.value(a["f"]), a["threshold"], a["iterations"])),
    "redistance": _redistance,
    "as_sdf": lambda L, a: L.value(a["f"]).as_kind("sdf"),
    "perlin": lambda L, a: scalar(perlin_node(int(a["seed"]))),
    "fractal": lambda L, a: fractal_of(L.value(a["noise"]), int(a["octaves"]), float(a["roughness"]),
                                       float(a["frequency"]), float(a["fjump"]), a["offset"]),
    "terrain": _terrain,
    "rgb": lambda L, a: FieldValue("color", (L.scalar(a["r"]), L.scalar(a["g"]), L.scalar(a["b"]))),
    "mat": lambda L, a: FieldValue("matrix", L.comps(a["r0"]) + L.comps(a["r1"]) + L.comps(a["r2"])),
    "stamp": lambda L, a: L.stamp(a),
    "meepzoid": lambda L, a: L.meepzoid(a),
    "vdb": lambda L, a: _vdb(L, a),
}
