"""The primitive table: one entry per scalar IR operation.

Each entry gives, for its operation:
  kind     the language-level kind rule (all IR values are scalar components)
  numpy    float64 semantics for the reference evaluator
  vjp      the derivative rule, as a vector-Jacobian product: given the node and the adjoint
           flowing into it, the adjoint contribution to each argument (None = no dependence)
  interval conservative bounds over boxes (vectorised NumPy)
  c        the C-style spelling, shared by C99 and OpenCL C: {0} {1} {2} are arguments, {a0} {a1}
           attribute fields, $name a math function the dialect names (sqrtf, sqrt, ...)
  llvm     a function (cg, args, attr) -> llvmlite value
  cvec     the spelling in the explicitly SIMD OpenCL variant, where each value is a vector of
           points (vdsl_vreal, e.g. float16) and comparisons yield integer masks; by default the
           `c` spelling (arithmetic and OpenCL builtins are overloaded for vectors, constants are
           broadcast); None = no vector form (a field using the op keeps the scalar kernel)
Adding an operation means one entry here (plus grammar/forms if it has syntax, and a test).

Conventions where mathematics leaves a value undefined are part of the rule, documented in
docs/differentiation.md: d sqrt(a) = 0 at a <= 0, d|a| = 0 at a = 0, min/max ties send the
whole derivative to the first argument.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from vdsl.ir import build as B
from vdsl.ir import gridref as G
from vdsl.ir import hashgrad as H

Interval = tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class Primitive:
    name: str
    arity: int
    kind: str
    numpy: Callable
    vjp: Callable
    interval: Callable
    c: str
    llvm: Callable
    cvec: str | None


# ---- interval helpers ------------------------------------------------------------------------

def _iv_mul(a, b):
    with np.errstate(invalid="ignore"):
        p = np.stack([a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]])
    p = np.where(np.isnan(p), 0.0, p)  # 0 * inf inside an interval product: the product is 0 there
    return p.min(axis=0), p.max(axis=0)


def _iv_div(a, b):
    straddles = (b[0] <= 0) & (b[1] >= 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = (1.0 / b[1], 1.0 / b[0])
    lo, hi = _iv_mul(a, inv)
    return np.where(straddles, -np.inf, lo), np.where(straddles, np.inf, hi)


def _iv_mono(f):
    """Interval rule of a non-decreasing function."""
    def rule(a, attr=None):
        with np.errstate(all="ignore"):
            return f(a[0]), f(a[1])
    return rule


def _iv_periodic(f, phase):
    """sin/cos: exact over short intervals, [-1, 1] once an extremum is inside."""
    def rule(a, attr=None):
        lo, hi = a
        with np.errstate(all="ignore"):
            flo, fhi = f(lo), f(hi)
            rlo, rhi = np.minimum(flo, fhi), np.maximum(flo, fhi)
            # extrema of f at phase + k*pi/2 ... test whether a max (f=1) or min (f=-1) lies inside
            kmax = np.ceil((lo - phase) / (2 * np.pi))
            has_max = phase + 2 * np.pi * kmax <= hi
            kmin = np.ceil((lo - phase - np.pi) / (2 * np.pi))
            has_min = phase + np.pi + 2 * np.pi * kmin <= hi
        wide = ~np.isfinite(lo) | ~np.isfinite(hi) | (hi - lo >= 2 * np.pi)
        rhi = np.where(has_max | wide, 1.0, rhi)
        rlo = np.where(has_min | wide, -1.0, rlo)
        return rlo, rhi
    return rule


def _iv_abs(a, attr=None):
    lo, hi = a
    alo = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    return alo, np.maximum(np.abs(lo), np.abs(hi))


def _iv_pow(a, b, attr=None):
    # exact for a >= 0 (monotone in each argument there); else unbounded
    with np.errstate(all="ignore"):
        c = np.stack([a[0] ** b[0], a[0] ** b[1], a[1] ** b[0], a[1] ** b[1]])
    ok = (a[0] >= 0) & np.all(np.isfinite(c), axis=0)
    return np.where(ok, c.min(axis=0), -np.inf), np.where(ok, c.max(axis=0), np.inf)


def _iv_tan(a, attr=None):
    lo, hi = a
    with np.errstate(all="ignore"):
        k = np.floor((lo + np.pi / 2) / np.pi)
        same = np.floor((hi + np.pi / 2) / np.pi) == k
        return np.where(same, np.tan(lo), -np.inf), np.where(same, np.tan(hi), np.inf)


def _iv_cmp(strict):
    def rule(a, b, attr=None):
        if strict:
            surely, maybe = a[0] > b[1], a[1] > b[0]
        else:
            surely, maybe = a[0] >= b[1], a[1] >= b[0]
        return np.where(surely, 1.0, 0.0), np.where(maybe, 1.0, 0.0)
    return rule


def _iv_select(c, a, b, attr=None):
    on = c[0] > 0  # condition certainly non-zero (comparisons give 0/1)
    off = (c[0] == 0) & (c[1] == 0)
    lo = np.where(on, a[0], np.where(off, b[0], np.minimum(a[0], b[0])))
    hi = np.where(on, a[1], np.where(off, b[1], np.maximum(a[1], b[1])))
    return lo, hi


# ---- numpy helpers ---------------------------------------------------------------------------

def _np(f):
    def run(*args, attr=None):
        with np.errstate(all="ignore"):
            return f(*args)
    return run


def _select_np(c, a, b, attr=None):
    return np.where(c != 0, a, b)


# ---- the table ----------------------------------------------------------------------------------

_SAME = object()  # cvec default: the c spelling serves vectors unchanged


def _p(name, arity, kind, numpy, vjp, interval, c, llvm, cvec=_SAME):
    return Primitive(name, arity, kind, numpy, vjp, interval, c, llvm, c if cvec is _SAME else cvec)


def _pow_da(n):
    a, b = n.args
    return B.mul(b, B.pow_(a, B.sub(b, 1.0)))


def _intr(name):
    return lambda cg, args, attr: cg.intrinsic(name, args)


def _libm(name):
    return lambda cg, args, attr: cg.libm(name, args)


def _cmp(op):
    return lambda cg, args, attr: cg.b.uitofp(cg.b.fcmp_ordered(op, args[0], args[1]), cg.real)


PRIMITIVES: dict[str, Primitive] = {p.name: p for p in [
    _p("const", 0, "-> scalar", None, lambda n, g: (), None, "", None),
    _p("var", 0, "-> scalar (a component of x)", None, lambda n, g: (), None, "", None),
    _p("add", 2, "scalar, scalar -> scalar", _np(np.add),
       lambda n, g: (g, g),
       lambda a, b, attr=None: (a[0] + b[0], a[1] + b[1]),
       "({0} + {1})", lambda cg, a, t: cg.b.fadd(a[0], a[1])),
    _p("sub", 2, "scalar, scalar -> scalar", _np(np.subtract),
       lambda n, g: (g, B.neg(g)),
       lambda a, b, attr=None: (a[0] - b[1], a[1] - b[0]),
       "({0} - {1})", lambda cg, a, t: cg.b.fsub(a[0], a[1])),
    _p("mul", 2, "scalar, scalar -> scalar", _np(np.multiply),
       lambda n, g: (B.mul(g, n.args[1]), B.mul(g, n.args[0])),
       lambda a, b, attr=None: _iv_mul(a, b),
       "({0} * {1})", lambda cg, a, t: cg.b.fmul(a[0], a[1])),
    _p("div", 2, "scalar, scalar -> scalar", _np(np.divide),
       lambda n, g: (B.div(g, n.args[1]), B.neg(B.div(B.mul(g, n), n.args[1]))),
       lambda a, b, attr=None: _iv_div(a, b),
       "({0} / {1})", lambda cg, a, t: cg.b.fdiv(a[0], a[1])),
    _p("neg", 1, "scalar -> scalar", _np(np.negative),
       lambda n, g: (B.neg(g),),
       lambda a, attr=None: (-a[1], -a[0]),
       "(-{0})", lambda cg, a, t: cg.b.fneg(a[0])),
    # d/da = b a^(b-1), taken as 0 at a = 0 for b < 1 (±inf there; the sqrt rule's convention);
    # d/db = a^b log a for a > 0 and 0 for a <= 0 (0·log 0 would be NaN; a^b with a < 0 is
    # defined only at integer b, where it is not differentiable in b). The conditions are
    # written so that a NaN base takes the general branch: NaN stays NaN
    _p("pow", 2, "scalar, scalar -> scalar", _np(np.power),
       lambda n, g: (B.mul(g, B.select(B.ge(0.0, B.abs_(n.args[0])),
                                       B.select(B.ge(n.args[1], 1.0), _pow_da(n), 0.0), _pow_da(n))),
                     B.mul(g, B.select(B.ge(0.0, n.args[0]), 0.0, B.mul(n, B.log(n.args[0]))))),
       _iv_pow, "$pow({0}, {1})", _intr("llvm.pow")),
    _p("sqrt", 1, "scalar -> scalar", _np(np.sqrt),
       # d sqrt(a) = 1/(2 sqrt a) for a > 0, and 0 where it is undefined (a <= 0)
       lambda n, g: (B.select(B.gt(n.args[0], 0.0), B.div(B.mul(g, 0.5), n), 0.0),),
       _iv_mono(lambda v: np.sqrt(np.maximum(v, 0.0))), "$sqrt({0})", _intr("llvm.sqrt")),
    _p("exp", 1, "scalar -> scalar", _np(np.exp),
       lambda n, g: (B.mul(g, n),), _iv_mono(np.exp), "$exp({0})", _intr("llvm.exp")),
    _p("log", 1, "scalar -> scalar", _np(np.log),
       lambda n, g: (B.div(g, n.args[0]),),
       _iv_mono(lambda v: np.log(np.where(v < 0, np.nan, v))), "$log({0})", _intr("llvm.log")),
    _p("sin", 1, "scalar -> scalar", _np(np.sin),
       lambda n, g: (B.mul(g, B.cos(n.args[0])),),
       _iv_periodic(np.sin, np.pi / 2), "$sin({0})", _intr("llvm.sin")),
    _p("cos", 1, "scalar -> scalar", _np(np.cos),
       lambda n, g: (B.neg(B.mul(g, B.sin(n.args[0]))),),
       _iv_periodic(np.cos, 0.0), "$cos({0})", _intr("llvm.cos")),
    _p("tan", 1, "scalar -> scalar", _np(np.tan),
       lambda n, g: (B.mul(g, B.add(1.0, B.mul(n, n))),),
       _iv_tan, "$tan({0})", _libm("tan")),
    _p("abs", 1, "scalar -> scalar", _np(np.abs),
       # sign(a), with sign(0) = 0
       lambda n, g: (B.mul(g, B.sign(n.args[0])),),
       _iv_abs, "$fabs({0})", _intr("llvm.fabs")),
    _p("floor", 1, "scalar -> scalar", _np(np.floor),
       lambda n, g: (None,), _iv_mono(np.floor), "$floor({0})", _intr("llvm.floor")),
    _p("min", 2, "scalar, scalar -> scalar", _np(np.fmin),
       # ties (a == b) send the derivative to the first argument
       lambda n, g: (B.select(B.ge(n.args[1], n.args[0]), g, 0.0),
                     B.select(B.ge(n.args[1], n.args[0]), 0.0, g)),
       lambda a, b, attr=None: (np.fmin(a[0], b[0]), np.fmin(a[1], b[1])),
       "$fmin({0}, {1})", _intr("llvm.minnum")),
    _p("max", 2, "scalar, scalar -> scalar", _np(np.fmax),
       lambda n, g: (B.select(B.ge(n.args[0], n.args[1]), g, 0.0),
                     B.select(B.ge(n.args[0], n.args[1]), 0.0, g)),
       lambda a, b, attr=None: (np.fmax(a[0], b[0]), np.fmax(a[1], b[1])),
       "$fmax({0}, {1})", _intr("llvm.maxnum")),
    _p("gt", 2, "scalar, scalar -> scalar (1 or 0)",
       lambda a, b, attr=None: (a > b).astype(np.float64),
       lambda n, g: (None, None), _iv_cmp(True), "((vdsl_real)({0} > {1}))", _cmp(">"),
       # a vector comparison gives -1/0 per lane: select 1/0 from it
       "select((vdsl_vreal)0, (vdsl_vreal)1, {0} > {1})"),
    _p("ge", 2, "scalar, scalar -> scalar (1 or 0)",
       lambda a, b, attr=None: (a >= b).astype(np.float64),
       lambda n, g: (None, None), _iv_cmp(False), "((vdsl_real)({0} >= {1}))", _cmp(">="),
       "select((vdsl_vreal)0, (vdsl_vreal)1, {0} >= {1})"),
    _p("select", 3, "scalar, scalar, scalar -> scalar (c != 0 ? a : b)", _select_np,
       lambda n, g: (None, B.select(n.args[0], g, 0.0), B.select(n.args[0], 0.0, g)),
       _iv_select, "({0} != 0 ? {1} : {2})",
       lambda cg, a, t: cg.b.select(cg.b.fcmp_unordered("!=", a[0], cg.const(0.0)), a[1], a[2]),
       "select({2}, {1}, {0} != (vdsl_vreal)0)"),  # != is true for NaN, as in the scalar form
    # assume(v; lo, hi): the identity, with the proven range [lo, hi] of v for interval analysis
    # (e.g. Perlin noise, which interval arithmetic alone cannot bound). Values are not clamped.
    _p("assume", 1, "scalar -> scalar (identity with a known range)",
       lambda a, attr=None: a,
       lambda n, g: (g,),
       lambda a, attr=None: (np.clip(a[0], attr[0], attr[1]), np.clip(a[1], attr[0], attr[1])),
       "({0})", lambda cg, a, t: a[0]),
    # gridded fields (eq. 4.7): attr = (grid id, interp order, boundary, fd_order, lo, hi, voxel)
    # where [lo, hi] is the range of the stored values and background; the derivative is the
    # finite-difference gradient of order fd_order (eqs. 4.21-4.28)
    _p("gridsample", 3, "vector -> scalar (a stamped grid, interpolated)",
       lambda x, y, z, attr=None: G.sample(attr[0], x, y, z, attr[1], attr[2]),
       lambda n, g: tuple(B.mul(g, B.gridgrad(n.args, n.attr, axis)) for axis in range(3)),
       lambda a, b, c, attr=None: (np.full_like(a[0], attr[4]), np.full_like(a[0], attr[5])),
       "vdsl_gridsample({0}, {1}, {2}, {a0}, {a1}, {a2})",
       lambda cg, a, t: G.llvm_call(cg, a, t[0], "sample", (t[1], t[2])), None),
    # component `axis` of that gradient: attr = gridsample's attr + (axis,); its own derivative
    # is a central difference of it over one voxel (Hessians of gridded fields)
    _p("gridgrad", 3, "vector -> scalar (finite-difference gradient component of a grid)",
       lambda x, y, z, attr=None: G.gradient(attr[0], x, y, z, attr[7], attr[1], attr[2], attr[3]),
       lambda n, g: B.grid_hessian_row(n, g),
       lambda a, b, c, attr=None: (np.full_like(a[0], -np.inf), np.full_like(a[0], np.inf)),
       "vdsl_gridgrad({0}, {1}, {2}, {a0}, {a7}, {a1}, {a2}, {a3})",
       lambda cg, a, t: G.llvm_call(cg, a, t[0], "gradient", (t[7], t[1], t[2], t[3])), None),
    _p("hashgrad", 3, "scalar, scalar, scalar -> scalar (lattice gradient component)",
       lambda ix, iy, iz, attr=None: H.hashgrad_numpy(ix, iy, iz, attr[0], attr[1]),
       lambda n, g: (None, None, None),
       lambda a, b, c, attr=None: (np.full_like(a[0], -1.0), np.full_like(a[0], 1.0)),
       "vdsl_hashgrad({0}, {1}, {2}, {a0}u, {a1})",
       lambda cg, a, t: H.llvm_build(cg.b, a[0], a[1], a[2], t[0], t[1]),
       "vdsl_vhashgrad({0}, {1}, {2}, {a0}u, {a1})"),
]}

# The lattice hash of vdsl/ir/hashgrad.py over the lanes of the SIMD OpenCL variant: the same
# uint32 arithmetic per lane, the gradient component as integer masks (the scalar form's bit
# tests), converted once to vdsl_vreal. k is a constant of the call, so its branches are uniform.
_HASHGRAD_SIMD = r'''
/* Perlin lattice hash, lane by lane (vdsl/ir/hashgrad.py is the reference). */
VDSL_INLINE vdsl_vreal vdsl_vhashgrad(vdsl_vreal fx, vdsl_vreal fy, vdsl_vreal fz, uint32_t seed, int k) {
  vdsl_vuint h = vdsl_vuint_as(vdsl_vint_of(fx)) * 0x%08Xu ^ vdsl_vuint_as(vdsl_vint_of(fy)) * 0x%08Xu
               ^ vdsl_vuint_as(vdsl_vint_of(fz)) * 0x%08Xu ^ seed * 0x%08Xu;
  h ^= h >> 16; h *= 0x%08Xu; h ^= h >> 15; h *= 0x%08Xu; h ^= h >> 16;
  h &= 15u;
  const vdsl_vint one = (vdsl_vint)1, none = (vdsl_vint)(-1), zero = (vdsl_vint)0;
  vdsl_vint g;
  if (k == 0) {
    g = select(select(one, none, (h & 1u) != 0u), zero, ((h >= 8u) & (h <= 11u)) | (h == 14u) | (h == 15u));
  } else if (k == 1) {
    const vdsl_vint a = select(one, none, (h & 2u) != 0u);
    const vdsl_vint b = select(none, one, (h == 8u) | (h == 10u));
    g = select(select(b, a, (h < 4u) | (h == 12u) | (h == 13u)), zero, (h >= 4u) & (h < 8u));
  } else {
    const vdsl_vint a = select(one, none, (h & 2u) != 0u);
    const vdsl_vint b = select(none, one, (h == 8u) | (h == 9u) | (h == 14u));
    g = select(select(b, a, h < 8u), zero, (h < 4u) | (h == 12u) | (h == 13u));
  }
  return vdsl_vreal_of(g);
}
''' % (H.M_X, H.M_Y, H.M_Z, H.M_S, H.MIX1, H.MIX2)

# Which C-side helpers an operation needs in the generated prelude, per dialect; an operation
# with helpers for some dialects only is not available in the others (the renderer says so).
C_HELPERS = {"hashgrad": {"c": H.C_SOURCE, "opencl": H.C_SOURCE, "opencl_simd": _HASHGRAD_SIMD},
             "gridsample": {"c": G.C_HELPER, "opencl": G.CL_HELPER},
             "gridgrad": {"c": G.C_HELPER, "opencl": G.CL_HELPER}}


def primitive(op: str) -> Primitive:
    return PRIMITIVES[op]

# Operations that map finite arguments to finite results (overflow aside). The simplifier
# may fold x*0 -> 0 and x-x -> 0 only when x is built from these alone, so a rewrite never
# hides a NaN or an Inf that the unsimplified expression would produce.
TOTAL_OPS = frozenset({"const", "var", "add", "sub", "mul", "neg", "sin", "cos", "abs", "floor", "assume",
                       "min", "max", "gt", "ge", "select", "hashgrad"})
