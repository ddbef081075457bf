"""Property checks of a compiled field: its gradient, its agreement with the reference, sdf-ness.

Each check takes a field as `Program.field(name, backend, precision)` hands it out (or an
`EmbeddedField` over a user's own compiled library, vdsl/testing/embedded.py: anything with
f(points), f.grad(points), .ir, .precision, .name, .kind) and points (N, 3) or one point (3,),
and returns a result whose `ok` says whether the property held; the `assert_*` forms raise
AssertionError with the worst point instead, so they serve a user's pytest, under @given too.

The gradient check (`check_gradient`) compares the field's symbolic gradient (Jacobian for a
vector field, Hessian on request for scalar|sdf) with Richardson-extrapolated central
differences, (4 D(h/2) - D(h)) / 3, of the field's values: the field's own compiled entry in
float64, the NumPy reference of its IR in float64 when the field is float32 (float32 values
cannot be differenced to better than ~1e-3). The step shrinks near a kink so that the stencil
stays on one side: h = min(H, d / 16), d the estimated distance to the nearest switch surface
(vdsl/testing/kinks.py); points with d < margin are skipped and counted. The tolerance per
point is

    rtol_p (1 + M_g)   + 16 eps64 M_v / h   + rtol_fd (1 + M_g)
    (the backend:        (rounding of the   (the extrapolation's
     docs/embedding.md)   differenced values) truncation, O(h^4))

with M_v and M_g the largest magnitude of any intermediate value of the value and gradient
DAGs at that point whose rounding reaches the result (the agreement rule's M, less what only
feeds a comparison), rtol_p = 2e-4 (float32) or 1e-11 (float64). A
gridded field's gradient is by definition a central difference over one voxel (eq. 4.28), not
the interpolant's derivative: for each grid read the reference adds d f / d read times (the
read's derivative by that definition, from the grid's samples - its Richardson derivative),
and the tolerance 1e-5 (1 + |reference|) for the grid's float32 arithmetic.
"""
from __future__ import annotations

from dataclasses import dataclass, field as dc_field

import numpy as np

from vdsl.backends.base import DTYPE
from vdsl.ir.diff import jacobian
from vdsl.ir.evaluate import evaluate
from vdsl.ir.node import topo_order
from vdsl.ir.simplify import simplifier, simplify
from vdsl.testing.kinks import distance_to_kinks, kinks

RTOL = {"float32": 2e-4, "float64": 1e-11}      # docs/embedding.md, agreement bound
MARGIN = {"float32": 1e-3, "float64": 1e-5}     # skip points nearer a kink than this
STEP = 2e-4                                     # largest central-difference step
RTOL_FD = 1e-5                                  # Richardson truncation, relative to 1 + M_g
EPS64 = float(np.finfo(np.float64).eps)
SDF_TOL = {"float32": 1e-3, "float64": 1e-6}   # allowed | |grad f| - 1 |
SAFETY = 16.0                                   # h <= d / SAFETY


def as_points(points) -> np.ndarray:
    return np.asarray(points, dtype=np.float64).reshape(-1, 3)


def magnitude(roots, pts) -> np.ndarray:
    """Per point, the largest finite |value| of any node the roots depend on."""
    nodes = topo_order(list(roots))
    vals = np.abs(np.stack(evaluate(nodes, pts), axis=1))
    return np.nanmax(np.where(np.isfinite(vals), vals, 0.0), axis=1)


def _arith_args(n):
    """The arguments whose rounding reaches n's value: not those of a comparison, nor a
    select's condition (they choose a branch; a guard like |f| < 1e6 |grad f| scales nothing)."""
    if n.op in ("gt", "ge"):
        return ()
    return n.args[1:] if n.op == "select" else n.args


def arithmetic_magnitude(roots, pts) -> np.ndarray:
    """Per point, the largest finite |value| of any node whose rounding reaches the roots."""
    nodes = topo_order(list(roots), args=_arith_args)
    vals = np.abs(np.stack(evaluate(nodes, pts), axis=1))
    return np.nanmax(np.where(np.isfinite(vals), vals, 0.0), axis=1)


def _fmt(p) -> str:
    return ",".join(f"{v:.9g}" for v in np.asarray(p).reshape(-1))


@dataclass
class GradientResult:
    """What check_gradient found. ratio: worst error / tolerance (<= 1 passes)."""
    name: str
    kind: str
    what: str                      # 'gradient', 'Jacobian' or 'Hessian'
    tried: int
    skipped: int
    ratio: float = 0.0
    error: float = 0.0             # the absolute error at the worst point
    point: np.ndarray | None = None
    symbolic: np.ndarray | None = None
    numeric: np.ndarray | None = None
    sides: tuple = ()              # (axis, f(p - h e), f(p), f(p + h e), h) at the worst point
    failures: int = 0
    failing: np.ndarray = dc_field(default_factory=lambda: np.zeros((0, 3)))   # those points

    @property
    def ok(self) -> bool:
        return self.failures == 0

    def __str__(self) -> str:
        head = (f"{self.what} of '{self.name}' ({self.kind}): {self.tried} points, "
                f"{self.skipped} skipped near kinks, worst error/tolerance {self.ratio:.3g}")
        if self.point is None:
            return head
        s = f"{head}\n  worst at x = ({_fmt(self.point)}): |error| = {self.error:.3g}"
        s += f"\n  symbolic  = [{_fmt(self.symbolic)}]\n  numerical = [{_fmt(self.numeric)}]"
        if self.sides:
            ax, lo, mid, hi, h = self.sides
            s += (f"\n  along {'xyz'[ax]}: f(x - {h:.3g}) = [{_fmt(lo)}], f(x) = [{_fmt(mid)}], "
                  f"f(x + {h:.3g}) = [{_fmt(hi)}]")
        return s


def _reference_values(roots):
    """f(points) by the NumPy reference (float64), as (N, k)."""
    return lambda pts: np.stack(evaluate(list(roots), pts), axis=1)


def _call(fn, pts) -> np.ndarray:
    if len(pts) == 0:
        return np.zeros((0, 0))
    out = np.asarray(fn(pts), dtype=np.float64)
    return out.reshape(len(pts), -1)


def _grid_definition(n, pts) -> np.ndarray:
    """(N, 3): the derivative a grid read claims, from its definition and the grid's values
    alone: eq. 4.28's central difference of order fd_order over one voxel of the samples
    (gridsample), or gridgrad's own one-voxel central difference (its Hessian rule), with
    respect to the read's arguments, chained to x through their (smooth) Jacobian. Frustum
    grids difference in cell space: for them the IR's own rule stands in."""
    from vdsl.ir import gridref as G
    from vdsl.ir.diff import gradient
    from vdsl.runtime.gridmath import fd_alpha
    grid = G.grid(n.attr[0])
    if getattr(grid, "frustum", None) is not None:
        return np.stack(evaluate(list(gradient(n)), pts), axis=1)
    args = np.stack(evaluate(list(n.args), pts), axis=1)              # (N, 3) where it reads
    read = _reference_values([_at(n)])
    vs = np.array(grid.header.voxel_size[:], float)
    d = np.zeros_like(args)
    for i in range(3):
        e = np.zeros(3)
        if n.op == "gridsample":
            for k, a in enumerate(fd_alpha(max(1, int(n.attr[3]))), start=1):
                e[i] = k * vs[i]
                d[:, i] += float(a) * (read(args + e)[:, 0] - read(args - e)[:, 0]) / vs[i]
        else:
            e[i] = n.attr[6]
            d[:, i] = (read(args + e)[:, 0] - read(args - e)[:, 0]) / (2 * n.attr[6])
    jac = _richardson(_reference_values(list(n.args)), pts, np.full(len(pts), STEP))  # d a_j/d x_i
    return np.einsum("nij,nj->ni", jac, d)


def _at(n):
    """The grid read of n at its own arguments replaced by the coordinates."""
    from vdsl.ir.node import VARS, make
    return make(n.op, VARS, n.attr)


def _grid_correction(roots, pts, h) -> np.ndarray:
    """(N, 3 k) to add to the Richardson derivative of roots: for each grid read n (gridsample,
    gridgrad), d root / d n times (its derivative by definition - the Richardson derivative of
    the read). A gridded field's gradient is eq. 4.28's central difference over one voxel, not
    the interpolant's derivative; this turns the numerical reference into what the gradient is
    defined to be, so a compiled grid gradient that departs from its definition still fails."""
    from vdsl.ir.diff import gradient
    nodes = [n for n in topo_order(list(roots)) if n.op in ("gridsample", "gridgrad")]
    out = np.zeros((len(pts), 3, len(roots)))
    for n in nodes:
        delta = _grid_definition(n, pts) - _richardson(_reference_values([n]), pts, h)[:, :, 0]
        chain = np.stack(evaluate([gradient(r, wrt=(n,))[0] for r in roots], pts), axis=1)
        out += delta[:, :, None] * chain[:, None, :]
    return out.reshape(len(pts), -1)


def _richardson(fn, pts, h) -> np.ndarray:
    """(N, 3, k): d f_j / d x_i by (4 D(h/2) - D(h)) / 3, h per point (N,)."""
    n = len(pts)
    offs = []
    for i in range(3):
        e = np.zeros(3)
        e[i] = 1.0
        for s in (1.0, -1.0, 0.5, -0.5):
            offs.append(s * e)
    offs = np.array(offs)                                        # (12, 3)
    allp = (pts[None] + offs[:, None, :] * h[None, :, None]).reshape(-1, 3)
    v = _call(fn, allp).reshape(12, n, -1)
    out = []
    for i in range(3):
        fp, fm, hp, hm = v[4 * i: 4 * i + 4]
        d1 = (fp - fm) / (2 * h[:, None])
        d2 = (hp - hm) / h[:, None]
        out.append((4 * d2 - d1) / 3)
    return np.stack(out, axis=1)


def check_gradient(field, points, *, margin: float | None = None, skip_kinks: bool = True,
                   hessian: bool = False, step: float = STEP, rtol_fd: float = RTOL_FD,
                   rtol: float | None = None) -> GradientResult:
    """The symbolic gradient (Jacobian of a vector field; with hessian=True the Hessian of a
    scalar|sdf field) against Richardson-extrapolated central differences, at points.
    skip_kinks=False keeps every point and a fixed step (to see what a kink does)."""
    fir = field.ir
    name, kind, prec = field.name, field.kind, field.precision
    pts = as_points(points)
    if fir.grad is None:
        raise ValueError(f"'{name}' is a {kind} field: it has no gradient to check")
    if hessian:
        if kind not in ("scalar", "sdf"):
            raise ValueError(f"'{name}' is a {kind} field: only scalar|sdf fields have a Hessian")
        what = "Hessian"
        val_roots = tuple(fir.grad)
        hess = tuple(simplify(list(jacobian(val_roots)), simplifier()))
        sym_roots = hess
        sym_fn = _reference_values(hess)
        val_fn = field.grad if prec == "float64" else _reference_values(val_roots)
    else:
        what = "gradient" if kind in ("scalar", "sdf") else "Jacobian"
        val_roots, sym_roots = tuple(fir.value), tuple(fir.grad)
        sym_fn = field.grad
        val_fn = field if prec == "float64" else _reference_values(val_roots)
    margin = MARGIN[prec] if margin is None else margin
    if skip_kinks:
        d = distance_to_kinks(kinks(list(val_roots)), pts)
        keep = d >= margin
        h = np.minimum(step, d / SAFETY)
    else:
        keep = np.ones(len(pts), bool)
        h = np.full(len(pts), step)
    res = GradientResult(name, kind, what, len(pts), int((~keep).sum()))
    pts, h = pts[keep], h[keep]
    if len(pts) == 0:
        return res
    num = _richardson(val_fn, pts, h).reshape(len(pts), -1)          # row-major d v_j / d x_i
    sym = _call(sym_fn, pts)
    m_v, m_g = arithmetic_magnitude(val_roots, pts), arithmetic_magnitude(sym_roots, pts)
    tol = (RTOL[prec] if rtol is None else rtol) * (1 + m_g) + 16 * EPS64 * m_v / h \
        + rtol_fd * (1 + m_g)
    if any(n.op in ("gridsample", "gridgrad") for n in topo_order(list(val_roots))):
        num = num + _grid_correction(val_roots, pts, h)
        # the grid's payload and arithmetic are float32: its differences carry that rounding
        tol = tol + 1e-5 * (1 + np.abs(num).max(axis=1))
    with np.errstate(invalid="ignore"):
        err = np.abs(sym - num)
        # a NaN on one side only is an error; on both (outside a domain) the point says nothing
        err = np.where(np.isnan(sym) & np.isnan(num), 0.0, np.where(np.isnan(err), np.inf, err))
    ratio = err.max(axis=1) / tol
    res.failures = int((ratio > 1).sum())
    res.failing = pts[ratio > 1]
    w = int(np.argmax(ratio))
    res.ratio, res.point = float(ratio[w]), pts[w]
    res.error = float(err[w].max())
    res.symbolic, res.numeric = sym[w], num[w]
    ax = int(np.argmax(err[w])) // (len(sym[w]) // 3)
    e = np.zeros(3)
    e[ax] = h[w]
    three = _call(val_fn, np.stack([pts[w] - e, pts[w], pts[w] + e]))
    res.sides = (ax, three[0], three[1], three[2], float(h[w]))
    return res


def assert_gradient(field, points, **kw) -> GradientResult:
    """check_gradient, raising AssertionError with the worst point when it fails."""
    res = check_gradient(field, points, **kw)
    if not res.ok:
        raise AssertionError(f"{res.failures} of {res.tried - res.skipped} points fail: {res}")
    return res


# ---- agreement with the NumPy reference ----------------------------------------------------

@dataclass
class AgreementResult:
    name: str
    precision: str
    tried: int
    skipped: int
    ratios: dict = dc_field(default_factory=dict)     # backend -> worst error / bound
    worst: dict = dc_field(default_factory=dict)      # backend -> (entry, point, got, want)
    errors: dict = dc_field(default_factory=dict)     # backend -> why it did not run

    @property
    def ok(self) -> bool:
        return not self.errors and all(r <= 1 for r in self.ratios.values())

    def __str__(self) -> str:
        lines = [f"backends on '{self.name}' ({self.precision}, {self.tried} points, "
                 f"{self.skipped} near kinks):"]
        for b, r in self.ratios.items():
            line = f"  {b}: worst error/bound {r:.3g}"
            if r > 1:
                entry, p, got, want = self.worst[b]
                line += f" in {entry} at ({_fmt(p)}): got [{_fmt(got)}], reference [{_fmt(want)}]"
            lines.append(line)
        lines += [f"  {b}: {why}" for b, why in self.errors.items()]
        return "\n".join(lines)


def _compare(got, want, scale, rtol):
    """Worst error/bound of the documented rule, and the index of its point; a finite/NaN
    mismatch is infinitely bad."""
    finite = np.isfinite(want)
    with np.errstate(invalid="ignore"):
        err = np.where(finite, np.abs(got - want), np.where(np.isfinite(got), np.inf, 0.0))
    err = np.where(np.isnan(err), np.inf, err)
    ratio = (err / (rtol * (1 + scale))[:, None]).max(axis=1)
    i = int(np.argmax(ratio))
    return float(ratio[i]), i


def check_backends_agree(prog, name: str, points=None, backends=("c", "llvm", "opencl"),
                         precision: str = "float64", margin: float = 1e-3,
                         fields=None) -> AgreementResult:
    """Values and gradients of `name` on each backend against the NumPy reference, by the
    rule of docs/embedding.md, at the points (rounded to the precision) at least `margin`
    from a kink (default: 200 uniform points of the field's box, vdsl/testing/bounds.py).
    fields: {backend: compiled Field} to use instead of prog.field(...)."""
    if points is None:
        from vdsl.testing.bounds import field_bounds, uniform_points
        points = uniform_points(field_bounds(prog, name), 200, seed=0)
    ref = prog.field(name, backend="numpy")
    fir = ref.ir
    pts = as_points(points).astype(DTYPE[precision]).astype(np.float64)
    roots = list(fir.value) + list(fir.grad or ())
    keep = distance_to_kinks(kinks(roots), pts) >= margin
    res = AgreementResult(name, precision, len(pts), int((~keep).sum()))
    pts = pts[keep]
    entries = [("value", fir.value, ref)] + ([("grad", fir.grad, ref.grad)] if fir.grad else [])
    wants = [(e, r, _call(fn, pts), magnitude(r, pts)) for e, r, fn in entries]
    for b in backends:
        try:
            f = (fields or {}).get(b) or prog.field(name, backend=b, precision=precision)
            worst = (0.0, None)
            for (entry, _, want, scale), fn in zip(wants, [f] + ([f.grad] if fir.grad else [])):
                got = _call(fn, pts)
                r, i = _compare(got, want, scale, RTOL[precision])
                if r >= worst[0]:
                    worst = (r, (entry, pts[i], got[i], want[i]))
            res.ratios[b] = worst[0]
            if worst[1] is not None:
                res.worst[b] = worst[1]
        except Exception as exc:           # a backend that cannot run here says why
            res.errors[b] = f"{type(exc).__name__}: {exc}"
    return res


def assert_backends_agree(prog, name: str, points=None, backends=("c", "llvm", "opencl"),
                          precision: str = "float64", margin: float = 1e-3,
                          fields=None) -> AgreementResult:
    res = check_backends_agree(prog, name, points, backends, precision, margin, fields)
    if not res.ok:
        raise AssertionError(str(res))
    return res


# ---- signed distance -----------------------------------------------------------------------

@dataclass
class SdfResult:
    name: str
    tried: int
    skipped: int
    deviation: float = 0.0            # worst | |grad f| - 1 |
    ratio: float = 0.0
    point: np.ndarray | None = None
    gradient: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return self.ratio <= 1

    def __str__(self) -> str:
        s = (f"sdf '{self.name}': {self.tried} points, {self.skipped} near the medial axis or a "
             f"kink, worst ||grad f| - 1| = {self.deviation:.3g}")
        if self.point is not None:
            s += f" at ({_fmt(self.point)}), grad f = [{_fmt(self.gradient)}]"
        return s


def check_sdf(field, points, margin: float | None = None, rtol: float | None = None) -> SdfResult:
    """|grad f| = 1 (a signed distance, seed 5.1) at the points away from the medial axis: the
    switch surfaces of min/max (where the nearest feature changes) and the zeros under sqrt
    and in normalisations (where the nearest point is not unique) are skipped."""
    fir = field.ir
    if fir.grad is None or len(fir.grad) != 3:
        raise ValueError(f"'{field.name}' is a {field.kind} field: only scalar fields can be sdf")
    pts = as_points(points)
    margin = MARGIN[field.precision] if margin is None else margin
    keep = distance_to_kinks(kinks(list(fir.value)), pts) >= margin
    res = SdfResult(field.name, len(pts), int((~keep).sum()))
    pts = pts[keep]
    if len(pts) == 0:
        return res
    g = _call(field.grad, pts)
    dev = np.abs(np.sqrt((g ** 2).sum(axis=1)) - 1.0)
    dev = np.where(np.isnan(dev), np.inf, dev)
    tol = SDF_TOL[field.precision] if rtol is None else rtol
    ratio = dev / tol
    w = int(np.argmax(ratio))
    res.deviation, res.ratio, res.point, res.gradient = float(dev[w]), float(ratio[w]), pts[w], g[w]
    return res


def assert_sdf(field, points, margin: float | None = None, rtol: float | None = None) -> SdfResult:
    res = check_sdf(field, points, margin, rtol)
    if not res.ok:
        raise AssertionError(str(res))
    return res
