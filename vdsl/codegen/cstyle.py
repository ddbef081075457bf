"""One C-style renderer for C99 and OpenCL C; the two differ only by the dialect table below.

The renderer turns linear SSA into statements, spelling each operation from the primitive
table's `c` template ({0} {1} {2} arguments, {a0} {a1} attribute fields, $name a math function
the dialect names). Entries (point, gradient, batch over point arrays, batch over a regular
grid) are templates of the dialect, since a C loop is an OpenCL work-item.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Callable

from ..ir.primitives import C_HELPERS, PRIMITIVES
from .ssa import SSA

_MATH = re.compile(r"\$([a-z]+)")


@dataclass(frozen=True)
class Dialect:
    name: str
    prelude: Callable[[str], str]           # precision -> text before any field
    math: Callable[[str, str], str]         # (function, precision) -> spelled name
    point_qualifier: str                    # storage class of point functions
    batch: str                              # template: batch entry over a point array
    grid: str                               # template: batch entry over a regular grid
    public: str                             # template: the exported point function


# libm's fmin/fmax are calls unless -ffast-math; these keep fmin's NaN rule (a NaN argument
# yields the other one) yet compile to vector blends.
_C_OWN = {"fmin": "vdsl_fmin", "fmax": "vdsl_fmax"}


def _c_math(fn: str, precision: str) -> str:
    if fn in _C_OWN:
        return _C_OWN[fn]
    return fn + "f" if precision == "float32" else fn


def _cl_math(fn: str, precision: str) -> str:
    return fn


_C_PRELUDE = """#include <math.h>
#include <stdint.h>
typedef {real} vdsl_real;
#ifndef VDSL_INLINE
#define VDSL_INLINE static inline
#endif
#ifndef VDSL_FIELD_INLINE
/* the field body must be inlined into the batch loop to vectorise; gcc declines to inline a
   very long function even when it is called once, so insist */
#if defined(__GNUC__) || defined(__clang__)
#define VDSL_FIELD_INLINE static inline __attribute__((always_inline))
#else
#define VDSL_FIELD_INLINE static inline
#endif
#endif
#ifndef VDSL_SIMD
#ifdef VDSL_USE_OMP_SIMD
#define VDSL_SIMD _Pragma("omp simd")
#else
#define VDSL_SIMD
#endif
#endif
#ifndef VDSL_FMINMAX
#define VDSL_FMINMAX
VDSL_INLINE vdsl_real vdsl_fmin(vdsl_real a, vdsl_real b) {{ return (a < b || b != b) ? a : b; }}
VDSL_INLINE vdsl_real vdsl_fmax(vdsl_real a, vdsl_real b) {{ return (a > b || b != b) ? a : b; }}
#endif
"""

_CL_PRELUDE = """{ext}typedef {real} vdsl_real;
#ifndef VDSL_INLINE
#define VDSL_INLINE static inline
#endif
#ifndef VDSL_FIELD_INLINE
#define VDSL_FIELD_INLINE static inline __attribute__((always_inline))
#endif
#ifndef VDSL_PLATFORM_H
typedef uint uint32_t;
typedef int int32_t;
typedef long int64_t;
#endif
"""

_REAL = {"float32": "float", "float64": "double"}

C = Dialect(
    name="c",
    prelude=lambda p: _C_PRELUDE.format(real=_REAL[p]),
    math=_c_math,
    point_qualifier="VDSL_FIELD_INLINE",
    # the body is inlined once, into the batch loop (so it vectorises); point and grid entries
    # go through the batch entry
    public="""void {fn}(vdsl_real x, vdsl_real y, vdsl_real z, vdsl_real *out) {{
  const vdsl_real p[3] = {{x, y, z}};
  {fn}_batch(1, p, out);
}}
""",
    batch="""void {fn}_batch(int64_t n, const vdsl_real *restrict xyz, vdsl_real *restrict out) {{
  VDSL_SIMD
  for (int64_t i = 0; i < n; ++i)
    {fn}_eval(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], out + {k} * i);
}}
""",
    grid="""void {fn}_grid(int64_t nx, int64_t ny, int64_t nz, const vdsl_real *origin,
    const vdsl_real *spacing, vdsl_real *out) {{
  vdsl_real row[3 * 256];
  for (int64_t iz = 0; iz < nz; ++iz)
    for (int64_t iy = 0; iy < ny; ++iy)
      for (int64_t i0 = 0; i0 < nx; i0 += 256) {{
        const int64_t m = nx - i0 < 256 ? nx - i0 : 256;
        for (int64_t i = 0; i < m; ++i) {{
          row[3 * i] = origin[0] + (vdsl_real)(i0 + i) * spacing[0];
          row[3 * i + 1] = origin[1] + (vdsl_real)iy * spacing[1];
          row[3 * i + 2] = origin[2] + (vdsl_real)iz * spacing[2];
        }}
        {fn}_batch(m, row, out + {k} * ((iz * ny + iy) * nx + i0));
      }}
}}
""",
)

OPENCL = Dialect(
    name="opencl",
    prelude=lambda p: _CL_PRELUDE.format(
        real=_REAL[p], ext="#pragma OPENCL EXTENSION cl_khr_fp64 : enable\n" if p == "float64" else ""),
    math=_cl_math,
    point_qualifier="VDSL_FIELD_INLINE",
    public="""VDSL_INLINE void {fn}(vdsl_real x, vdsl_real y, vdsl_real z, vdsl_real *out) {{
  {fn}_eval(x, y, z, out);
}}
""",
    batch="""__kernel void {fn}_batch(__global const vdsl_real *xyz, __global vdsl_real *out, const long n) {{
  const long i = get_global_id(0);
  if (i >= n) return;
  vdsl_real r[{k}];
  {fn}_eval(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], r);
  for (int c = 0; c < {k}; ++c) out[{k} * i + c] = r[c];
}}
""",
    grid="""__kernel void {fn}_grid(__global vdsl_real *out, const vdsl_real ox, const vdsl_real oy,
    const vdsl_real oz, const vdsl_real sx, const vdsl_real sy, const vdsl_real sz) {{
  const long ix = get_global_id(0), iy = get_global_id(1), iz = get_global_id(2);
  const long nx = get_global_size(0), ny = get_global_size(1);
  vdsl_real r[{k}];
  {fn}_eval(ox + (vdsl_real)ix * sx, oy + (vdsl_real)iy * sy, oz + (vdsl_real)iz * sz, r);
  for (int c = 0; c < {k}; ++c) out[{k} * ((iz * ny + iy) * nx + ix) + c] = r[c];
}}
""",
)

DIALECTS = {"c": C, "opencl": OPENCL}


def literal(v: float, precision: str) -> str:
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    if precision == "float32":
        s = "%.9g" % v
        s = s if any(c in s for c in ".e") else s + ".0"
        s += "f"
    else:
        s = repr(float(v))
    return f"({s})" if v < 0 or s.startswith("-") else s


def spell(op: str, args: list[str], attr, dialect: Dialect, precision: str) -> str:
    tmpl = PRIMITIVES[op].c
    tmpl = _MATH.sub(lambda m: dialect.math(m.group(1), precision), tmpl)
    fields = {}
    if isinstance(attr, tuple):
        fields = {f"a{i}": v for i, v in enumerate(attr)}
    return tmpl.format(*args, **fields)


def render_body(ssa: SSA, dialect: Dialect, precision: str, out: str = "out", indent: str = "  ") -> str:
    text: dict[int, str] = {}

    def operand(node) -> str:
        if node.op == "const":
            return literal(node.attr, precision)
        if node.op == "var":
            return node.attr
        return text[id(node)]

    lines = []
    for ins in ssa.instrs:
        e = spell(ins.op, [operand(a) for a in ins.node.args], ins.node.attr, dialect, precision)
        if ins.inline:
            text[id(ins.node)] = e
        else:
            lines.append(f"{indent}const vdsl_real {ins.name} = {e};")
            text[id(ins.node)] = ins.name
    for k, o in enumerate(ssa.outputs):
        lines.append(f"{indent}{out}[{k}] = {operand(o)};")
    return "\n".join(lines)


class UnsupportedInDialect(Exception):
    """An operation the dialect cannot express (e.g. gridded fields in OpenCL C)."""


def helpers_for(ssas: list[SSA], dialect: Dialect | None = None) -> str:
    name = dialect.name if dialect else "c"
    ops = {ins.op for s in ssas for ins in s.instrs}
    texts = []
    for o in sorted(ops):
        if o in C_HELPERS:
            if name not in C_HELPERS[o]:
                raise UnsupportedInDialect(f"'{o}' has no {name} spelling yet (use the c or llvm backend)")
            if C_HELPERS[o][name] not in texts:
                texts.append(C_HELPERS[o][name])
    return "".join(texts)


def render_point(fn: str, ssa: SSA, dialect: Dialect, precision: str, comment: str = "") -> str:
    body = render_body(ssa, dialect, precision)
    head = f"/* {comment} */\n" if comment else ""
    return (f"{head}{dialect.point_qualifier} void {fn}_eval(vdsl_real x, vdsl_real y, vdsl_real z, "
            f"vdsl_real *out) {{\n"
            f"  (void)x; (void)y; (void)z;\n{body}\n}}\n")


def render_entries(fn: str, ncomp: int, dialect: Dialect) -> str:
    # C: batch before the point and grid entries that call it
    return (dialect.batch.format(fn=fn, k=ncomp) + dialect.public.format(fn=fn, k=ncomp)
            + dialect.grid.format(fn=fn, k=ncomp))
