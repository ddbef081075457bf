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
<= 0 over the box. The marcher evaluates float32 code at float32 positions, so

* each cell box is padded (PAD_CELLS of a cell plus PAD_ULPS ulps of the coordinates) so that
  it holds every float sample position the DDA may attribute to the cell (its boundary
  crossings are computed in float, a few ulps off);
* every node's interval is widened by the float32 error of that operation (ULPS: per
  primitive, twice the OpenCL full-profile bound, which also covers glibc and LLVM's libm),
  never across 0 (round-to-nearest and faithful libm results keep the sign of the exact
  value), so the widened root bounds the float32 value computed from float32 arguments that
  lie in the widened argument intervals: by induction, the value the compiled field returns;
* a cell counts as non-empty where any node's bound is infinite or beyond float32's range (an
  inf could meet another and give NaN), or an operation may leave its domain (sqrt, log or
  pow of a possibly negative argument), or a grid it samples holds NaN.
`mul(a, a)` (every squared length) gets the square's interval [0, max a^2], tighter than the
product rule and what keeps sqrt(x*x + y*y + z*z) off the NaN list.

This holds under the compilers' default floating-point semantics (no -ffast-math or
-cl-fast-relaxed-math reassociation: vdsl builds with neither). The rendered image with skipping
is bit-identical to the one without wherever the proof holds: the march widens each skipped
segment to the lattice points around it (runtime_c/march.c vdsl_snap_segment), so the pieces
it integrates are pieces of the hook-free march, and the pieces it leaves out had density 0.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np

from vdsl.ir import gridref
from vdsl.ir.node import topo_order
from vdsl.ir.primitives import PRIMITIVES

DEFAULT_CELLS = 32          # cells along the longest axis of a volume's box
MAX_CELLS = 256
PAD_CELLS = 1.0 / 64.0      # cell padding, as a fraction of the cell (DDA and position rounding)
PAD_ULPS = 64.0             # ... plus this many float32 ulps of the largest coordinate
HEADER_WORDS = 16           # runtime_c/skip.h VDSL_SKIP_HEADER
FLT_SAFE = 1.0e37           # a bound beyond this may overflow float32 to inf on the way
_EPS32 = 2.0 ** -23         # ulp(x) <= 2^-23 |x| for normal float32 x
_TINY32 = 2.0 ** -126       # absolute error of a subnormal result or one flushed to zero

# float32 error of each operation, in ulps of the result: twice the OpenCL 1.2 full-profile
# limits (add/sub/mul correctly rounded: 0.5; div 2.5; sqrt 3; exp, log 3; pow 16; sin, cos 4;
# tan, tanh 5; atan2 6); exact operations are 0 (comparisons, select, min, max, abs, neg,
# floor, assume, var). A constant is spelled as a float literal: half an ulp.
ULPS = {"const": 1.0, "add": 1.0, "sub": 1.0, "mul": 1.0, "div": 5.0, "sqrt": 6.0,
        "exp": 6.0, "log": 6.0, "pow": 32.0, "sin": 8.0, "cos": 8.0, "tan": 10.0,
        "tanh": 10.0, "atan2": 12.0, "gridsample": 8.0, "gridgrad": 8.0, "hashgrad": 1.0}


_EXACT_ON_INTEGERS = ("const", "add", "sub", "mul")


@dataclass(frozen=True)
class SkipOptions:
    """enabled: build grids and the hook; cells: cells along the longest box axis."""
    enabled: bool = True
    cells: int = DEFAULT_CELLS

    def __post_init__(self):
        if not 1 <= int(self.cells) <= MAX_CELLS:
            raise ValueError(f"skip cells must be in 1..{MAX_CELLS}, got {self.cells}")


def options(program) -> SkipOptions:
    """The program's skipping options (with_skipping), else the defaults."""
    return getattr(program, "skip_options", None) or SkipOptions()


def with_skipping(program, enabled: bool = True, cells: int = DEFAULT_CELLS):
    """A new Program: `program` with skipping on/off and its grid resolution. Like
    quality.apply_quality it shares the fields and gets its own cache key (the compiled-scene
    cache is keyed by it), so `vdsl.render(with_skipping(prog, False))` renders without."""
    opts = SkipOptions(bool(enabled), int(cells))
    new = object.__new__(type(program))
    new.__dict__.update(program.__dict__)
    new.skip_options = opts
    new.key = hashlib.sha256(f"{program.key}|skip|{opts!r}".encode()).hexdigest()[:16]
    return new


# ------------------------------------------------------------------------------------------
# float32-aware bounds
# ------------------------------------------------------------------------------------------
def _grid_has_nan(gid: int, memo: dict) -> bool:
    if gid not in memo:
        data = getattr(gridref.grid(gid), "data", None)
        memo[gid] = bool(data is None or np.isnan(np.asarray(data)).any())
    return memo[gid]


def _hashgrad(args, attr):
    """hashgrad over boxes: exact where the lattice point is one point (a Perlin cell inside
    one lattice cell: floor(x) is one integer), else the rule's [-1, 1]."""
    lo, hi = PRIMITIVES["hashgrad"].interval(*args, attr=attr)
    one = np.ones_like(lo, bool)
    for a in args:
        one &= (a[0] == a[1]) & np.isfinite(a[0])
    if np.any(one):
        pts = [a[0][one] for a in args]
        val = PRIMITIVES["hashgrad"].numpy(*pts, attr=attr)
        lo, hi = lo.copy(), hi.copy()
        lo[one] = val
        hi[one] = val
    return lo, hi


def float32_bounds(node, lo, hi):
    """(upper bound, may_be_nan) of the float32 evaluation of `node` over boxes [lo, hi]
    (each (M, 3)), vectorised: for every box, the value the compiled float32 code returns at
    any float32 point of the box is <= upper bound, or may_be_nan is True."""
    lo = np.atleast_2d(np.asarray(lo, np.float64))
    hi = np.atleast_2d(np.asarray(hi, np.float64))
    m = lo.shape[0]
    coords = {c: (lo[:, i], hi[:, i]) for i, c in enumerate("xyz")}
    vals: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    nan: dict[int, np.ndarray] = {}
    none = np.zeros(m, bool)
    grid_memo: dict = {}
    with np.errstate(all="ignore"):
        for n in topo_order([node]):
            if n.op == "const":
                v = (np.full(m, n.attr), np.full(m, n.attr))
                bad = np.full(m, not math.isfinite(n.attr))
            elif n.op == "var":
                v = coords[n.attr]
                bad = none
            else:
                args = [vals[id(a)] for a in n.args]
                bad = none
                for a in n.args:
                    bad = bad | nan[id(a)]
                if n.op == "mul" and n.args[0] is n.args[1]:     # a square
                    (alo, ahi), = args[:1]
                    sq = np.maximum(alo * alo, ahi * ahi)
                    v = (np.where((alo <= 0) & (ahi >= 0), 0.0, np.minimum(alo * alo, ahi * ahi)), sq)
                elif n.op == "hashgrad":
                    v = _hashgrad(args, n.attr)
                else:
                    v = PRIMITIVES[n.op].interval(*args, attr=n.attr)
                v = (np.where(np.isnan(v[0]), -np.inf, v[0]), np.where(np.isnan(v[1]), np.inf, v[1]))
                if n.op in ("sqrt", "log"):
                    bad = bad | (args[0][0] < 0)
                elif n.op == "pow":
                    bad = bad | (args[0][0] < 0)
                elif n.op in ("gridsample", "gridgrad") and _grid_has_nan(n.attr[0], grid_memo):
                    bad = np.ones(m, bool)
            k = ULPS.get(n.op, 0.0)
            if k:
                # the operation's float32 rounding, never across 0 (it keeps the exact sign)
                mag = np.maximum(np.abs(v[0]), np.abs(v[1]))
                e = k * (_EPS32 * mag + _TINY32)
                if n.op in _EXACT_ON_INTEGERS:
                    # integer operands (lattice coordinates) give an exact float32 integer
                    e = np.where((v[0] == v[1]) & (np.floor(v[0]) == v[0]) & (mag <= 2.0 ** 24), 0.0, e)
                vlo = np.where(v[0] >= 0, np.maximum(v[0] - e, 0.0), v[0] - e)
                vhi = np.where(v[1] <= 0, np.minimum(v[1] + e, 0.0), v[1] + e)
                v = (vlo, vhi)
            bad = bad | ~(np.abs(v[0]) <= FLT_SAFE) | ~(np.abs(v[1]) <= FLT_SAFE)
            vals[id(n)] = v
            nan[id(n)] = bad
    return vals[id(node)][1], nan[id(node)]


# ------------------------------------------------------------------------------------------
# grids
# ------------------------------------------------------------------------------------------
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
        pad = PAD_CELLS * h + PAD_ULPS * _EPS32 * scale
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


def build_grid(density, lo, hi, cells: int = DEFAULT_CELLS) -> SkipGrid | None:
    """The occupancy grid of a density (its IR root) over the float32 box [lo, hi], or None
    where there is nothing to gain or prove (an infinite or flat box, no empty cell)."""
    lo32 = np.asarray(lo, np.float32)
    hi32 = np.asarray(hi, np.float32)
    ext = hi32.astype(np.float64) - lo32.astype(np.float64)
    if not (np.all(np.isfinite(ext)) and np.all(ext > 0)):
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
    for s in range(0, blo.shape[0], 8192):      # bounded memory on big IRs
        ub, bad = float32_bounds(density, blo[s:s + 8192], bhi[s:s + 8192])
        occ[s:s + 8192] = bad | ~(ub <= 0)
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


def hook_source(offsets: list[int | None]) -> str:
    """The prelude's `vdsl_scene_next_interval` (march.h (c)): volume v's grid at word
    offsets[v] of the scene data (None: no grid, the whole box)."""
    lines = ['#include "skip.h"',
             "VDSL_INLINE int vdsl_scene_next_interval(VDSL_SCENE_DATA_T scene, int v, "
             "const VDSL_REAL o[3], const VDSL_REAL d[3], VDSL_REAL box0, VDSL_REAL box1, "
             "VDSL_REAL t, VDSL_REAL *a, VDSL_REAL *b) {",
             "  long off = -1;"]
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
