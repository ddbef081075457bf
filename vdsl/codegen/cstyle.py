"""One C-style renderer for C99 and OpenCL C; the two differ only by the dialect table below.

The renderer turns linear SSA into statements, spelling each operation from the primitive
table's `c` template ({0} {1} {2} arguments, {a0} {a1} attribute fields, $name a math function
the dialect names). Entries (point, gradient, batch over point arrays, batch over a regular
grid) are templates of the dialect, since a C loop is an OpenCL work-item.

OpenCL has an explicitly SIMD variant (`OPENCL_SIMD`, the `vector` of OPENCL): the same SSA
over OpenCL vector types, W points per work-item, spelled from the table's `cvec` slot. PoCL
does not vectorise a long kernel across work-items by itself; a field gets the variant's kernel
(`<fn>_batch_simd`) beside the scalar one when every operation has a vector spelling.

Grids: C reaches them through bound function pointers; OpenCL takes each grid a field reads
as three buffer arguments of its kernels, passed down to the point function (`grid_params`).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Callable

from vdsl.ir import gridref as G
from vdsl.ir.primitives import C_HELPERS, PRIMITIVES
from vdsl.codegen.ssa import SSA
from vdsl.codegen.text import c_comment

_MATH = re.compile(r"\$([a-z][a-z0-9]*)")  # $sqrt, $atan2


@dataclass(frozen=True)
class Dialect:
    name: str
    prelude: Callable[[str], str]           # precision -> text before any field
    math: Callable[[str, str], str]         # (function, precision) -> spelled name
    point_qualifier: str                    # storage class of point functions
    batch: str                              # template: batch entry over a point array
    grid: str                               # template: batch entry over a regular grid
    public: str                             # template: the exported point function
    value: str = "vdsl_real"                # the type of one value of a body
    spelling: str = "c"                     # the primitive-table slot that spells an operation
    constant: Callable[[str], str] = lambda s: s  # a literal as an operand (SIMD: broadcast)
    suffix: str = "_eval"                   # point function: <fn><suffix>
    lanes: dict | None = None               # precision -> points per work-item (SIMD variants)
    vector: "Dialect | None" = None         # the explicitly SIMD variant, if any
    # grids as arguments ("{g}" = grid id): parameter and argument text, and the header placed
    # before the prelude; None: the dialect reaches grids otherwise (C: bound function pointers)
    grid_params: str | None = None
    grid_args: str | None = None
    grid_header: Callable[[], str] | None = None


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
_LANES = {"float32": 16, "float64": 8}  # one 512-bit vector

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

# Vector types of W lanes: values, and the 32-bit integers of integer helpers (hashgrad).
# PoCL does not inline its library's builtins into a kernel (fmin, fmax, sqrt, fabs are calls
# there), and every call spills the live vectors: Prospero's 8,634 min/max and 810 sqrt took
# half the time. So these four are spelled inline, with the same results: fmin/fmax by the NaN
# rule (a NaN argument yields the other; ties yield the second, as PoCL's fmin/fmax do), fabs
# by clearing the sign bit, sqrt by the correctly rounded instruction where the compiler targets
# AVX-512 (PoCL's own sqrt is that instruction behind a call), else the builtin.
_SIMD_PRELUDE = """typedef {real}{w} vdsl_vreal;
typedef int{w} vdsl_vint;
typedef uint{w} vdsl_vuint;
#define vdsl_vint_of convert_int{w}
#define vdsl_vuint_as as_uint{w}
#define vdsl_vreal_of convert_{real}{w}
VDSL_FIELD_INLINE vdsl_vreal vdsl_vfmin(vdsl_vreal a, vdsl_vreal b) {{ return ((a < b) | (b != b)) ? a : b; }}
VDSL_FIELD_INLINE vdsl_vreal vdsl_vfmax(vdsl_vreal a, vdsl_vreal b) {{ return ((a > b) | (b != b)) ? a : b; }}
VDSL_FIELD_INLINE vdsl_vreal vdsl_vfabs(vdsl_vreal a) {{ return as_{real}{w}(as_{bits}{w}(a) & {mask}); }}
#if defined(__AVX512F__) && {w} * {size} == 64
#define vdsl_vsqrt(a) {avx512_sqrt}((a), 4)
#else
#define vdsl_vsqrt sqrt
#endif
"""
_SIMD_BITS = {"float32": dict(bits="uint", mask="0x7FFFFFFFu", size=4, avx512_sqrt="__builtin_ia32_sqrtps512"),
              "float64": dict(bits="ulong", mask="0x7FFFFFFFFFFFFFFFul", size=8,
                              avx512_sqrt="__builtin_ia32_sqrtpd512")}
_SIMD_MATH = {"fmin": "vdsl_vfmin", "fmax": "vdsl_vfmax", "fabs": "vdsl_vfabs", "sqrt": "vdsl_vsqrt"}

# W points per work-item (_LANES: AVX-512 on the CPU device; a GPU runs the same kernel).
# The xyz array is interleaved, so lanes gather with stride 3; the last n % W points take the
# scalar point function, so the kernel needs no padding and its launch is ceil(n / W) items.
OPENCL_SIMD = Dialect(
    name="opencl_simd",
    prelude=lambda p: _SIMD_PRELUDE.format(real=_REAL[p], w=_LANES[p], **_SIMD_BITS[p]),
    math=lambda fn, p: _SIMD_MATH.get(fn, fn),
    point_qualifier="VDSL_FIELD_INLINE",
    public="",
    grid="",  # the grid entry stays scalar
    batch="""__kernel __attribute__((vec_type_hint(vdsl_vreal)))
void {fn}_batch_simd(__global const vdsl_real *xyz, __global vdsl_real *out, const long n) {{
  const long i = get_global_id(0) * {w};
  if (i + {w} <= n) {{
    __global const vdsl_real *p = xyz + 3 * i;
    __global vdsl_real *o = out + {k} * i;
    vdsl_vreal r[{k}];
    {fn}_veval({gx}, {gy}, {gz}, r);
{stores}
  }} else {{
    for (long j = i; j < n; ++j) {{
      vdsl_real s[{k}];
      {fn}_eval(xyz[3 * j], xyz[3 * j + 1], xyz[3 * j + 2], s);
      for (int c = 0; c < {k}; ++c) out[{k} * j + c] = s[c];
    }}
  }}
}}
""",
    value="vdsl_vreal",
    spelling="cvec",
    constant=lambda s: f"((vdsl_vreal){s})",
    suffix="_veval",
    lanes=_LANES,
)

OPENCL = Dialect(
    name="opencl",
    prelude=lambda p: _CL_PRELUDE.format(
        real=_REAL[p], ext="#pragma OPENCL EXTENSION cl_khr_fp64 : enable\n" if p == "float64" else ""),
    math=_cl_math,
    point_qualifier="VDSL_FIELD_INLINE",
    public="""VDSL_INLINE void {fn}(vdsl_real x, vdsl_real y, vdsl_real z, vdsl_real *out{gparams}) {{
  {fn}_eval(x, y, z, out{gargs});
}}
""",
    batch="""__kernel void {fn}_batch(__global const vdsl_real *xyz, __global vdsl_real *out, const long n{gparams}) {{
  const long i = get_global_id(0);
  if (i >= n) return;
  vdsl_real r[{k}];
  {fn}_eval(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], r{gargs});
  for (int c = 0; c < {k}; ++c) out[{k} * i + c] = r[c];
}}
""",
    grid="""__kernel void {fn}_grid(__global vdsl_real *out, const vdsl_real ox, const vdsl_real oy,
    const vdsl_real oz, const vdsl_real sx, const vdsl_real sy, const vdsl_real sz{gparams}) {{
  const long ix = get_global_id(0), iy = get_global_id(1), iz = get_global_id(2);
  const long nx = get_global_size(0), ny = get_global_size(1);
  vdsl_real r[{k}];
  {fn}_eval(ox + (vdsl_real)ix * sx, oy + (vdsl_real)iy * sy, oz + (vdsl_real)iz * sz, r{gargs});
  for (int c = 0; c < {k}; ++c) out[{k} * ((iz * ny + iy) * nx + ix) + c] = r[c];
}}
""",
    vector=OPENCL_SIMD,
    grid_params=G.CL_PARAMS,
    grid_args=G.CL_ARGS,
    grid_header=G.cl_header,
)


DIALECTS = {"c": C, "opencl": OPENCL, "opencl_simd": OPENCL_SIMD}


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
    tmpl = getattr(PRIMITIVES[op], dialect.spelling)
    if tmpl is None:
        raise UnsupportedInDialect(f"'{op}' has no {dialect.name} spelling")
    tmpl = _MATH.sub(lambda m: dialect.math(m.group(1), precision), tmpl)
    fields = {}
    if isinstance(attr, tuple):
        fields = {f"a{i}": v for i, v in enumerate(attr)}
    return tmpl.format(*args, **fields)


def render_body(ssa: SSA, dialect: Dialect, precision: str, out: str = "out", indent: str = "  ") -> str:
    text: dict[int, str] = {}

    def operand(node) -> str:
        if node.op == "const":
            return dialect.constant(literal(node.attr, precision))
        if node.op == "var":
            return node.attr
        return text[id(node)]

    lines = []
    for ins in ssa.instrs:
        e = spell(ins.op, [operand(a) for a in ins.node.args], ins.node.attr, dialect, precision)
        if ins.inline:
            text[id(ins.node)] = e
        else:
            lines.append(f"{indent}const {dialect.value} {ins.name} = {e};")
            text[id(ins.node)] = ins.name
    for k, o in enumerate(ssa.outputs):
        lines.append(f"{indent}{out}[{k}] = {operand(o)};")
    return "\n".join(lines)


class UnsupportedInDialect(Exception):
    """An operation the dialect cannot express (e.g. a grid read in the SIMD OpenCL variant, or
    a grid read where the caller supplies no grid parameters)."""


GRID_OPS = ("gridsample", "gridgrad")


def grid_ids(ssa: SSA) -> list[int]:
    """The stamped grids (gridref ids) an SSA reads, in order."""
    return sorted({ins.node.attr[0] for ins in ssa.instrs if ins.op in GRID_OPS})


def vectorisable(ssa: SSA, dialect: Dialect) -> bool:
    """Every operation has a spelling in `dialect` (and its helpers, where it needs some)."""
    for op in {ins.op for ins in ssa.instrs}:
        if getattr(PRIMITIVES[op], dialect.spelling) is None:
            return False
        if op in C_HELPERS and dialect.name not in C_HELPERS[op]:
            return False
    return True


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


def _grid_text(dialect: Dialect, ssa: SSA, grids: bool) -> tuple[str, str]:
    """(parameters, arguments), each with a leading comma, that carry the SSA's grids."""
    ids = grid_ids(ssa)
    if not ids or dialect.grid_params is None:
        return "", ""
    if not grids:  # the caller has no grid buffers to pass (field kernels and the OpenCL
        # scene prelude both ask for them: scene_codegen derives them from the scene data)
        raise UnsupportedInDialect(f"gridded fields reach {dialect.name} code only with their "
                                   f"grid buffers, not here (use the c or llvm backend)")
    return ("".join(", " + dialect.grid_params.format(g=g) for g in ids),
            "".join(", " + dialect.grid_args.format(g=g) for g in ids))


def render_point(fn: str, ssa: SSA, dialect: Dialect, precision: str, comment: str = "",
                 grids: bool = False) -> str:
    """The point function <fn><suffix>(x, y, z, out[, grid buffers]). `grids`: the caller passes
    grid arguments (OpenCL field kernels do); otherwise an SSA reading grids in a dialect that
    takes them as arguments is unsupported."""
    params, _ = _grid_text(dialect, ssa, grids)
    body = render_body(ssa, dialect, precision)
    head = c_comment(comment) + "\n" if comment else ""   # comments hold names: text.py
    v = dialect.value
    return (f"{head}{dialect.point_qualifier} void {fn}{dialect.suffix}({v} x, {v} y, {v} z, "
            f"{v} *out{params}) {{\n"
            f"  (void)x; (void)y; (void)z;\n{body}\n}}\n")


def _lane(j: int) -> str:
    return "s" + "0123456789abcdef"[j]


def render_entries(fn: str, ncomp: int, dialect: Dialect, ssa: SSA | None = None,
                   precision: str = "float32") -> str:
    gparams, gargs = _grid_text(dialect, ssa, True) if ssa is not None else ("", "")
    fields = {"fn": fn, "k": ncomp, "gparams": gparams, "gargs": gargs}
    if dialect.lanes:
        # W lanes gathered with stride 3 from the interleaved points, stored back interleaved
        # (a single component: one contiguous vstore)
        w = dialect.lanes[precision]
        fields["w"] = w
        for c, name in enumerate("gx gy gz".split()):
            fields[name] = "(vdsl_vreal)(" + ", ".join(f"p[{3 * j + c}]" for j in range(w)) + ")"
        if ncomp == 1:
            fields["stores"] = f"    vstore{w}(r[0], 0, o);"
        else:
            fields["stores"] = "\n".join(
                "    " + " ".join(f"o[{ncomp * j + c}] = r[{c}].{_lane(j)};" for j in range(w))
                for c in range(ncomp))
    # C: batch before the point and grid entries that call it
    return (dialect.batch.format(**fields) + dialect.public.format(**fields)
            + dialect.grid.format(**fields))
