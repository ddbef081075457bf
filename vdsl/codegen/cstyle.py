"""One C-style renderer for C99 and OpenCL C; the two differ only by the dialect table below.

The renderer turns linear SSA into statements, spelling each operation from the primitive
table's `c` template ({0} {1} {2} arguments, {a0} {a1} attribute fields, $name a math function
the dialect names). Entries (point, gradient, batch over point arrays, batch over a regular
grid) are templates of the dialect, since a C loop is an OpenCL work-item.

Each dialect has an explicitly SIMD variant (its `vector`), the same SSA over vectors of W
points, spelled from the table's `cvec` slot; the slot's text is dialect-neutral (vdsl_vtest,
vdsl_vselect, ... and constants through the dialect's `constant` hook), each SIMD prelude
defines those names. A field gets the variant where every operation has a vector spelling.
- OpenCL (`OPENCL_SIMD`): OpenCL vector types, a kernel `<fn>_batch_simd` beside the scalar
  one (PoCL does not vectorise a long kernel across work-items by itself).
- C (`C_SIMD`): GCC/Clang vector extensions, so the C backend does not depend on the
  auto-vectoriser. The lane count VDSL_LANES is chosen by the preprocessor from the target
  (AVX-512 16 floats / 8 doubles, AVX 8/4, SSE2 and NEON 4/2; -DVDSL_LANES=N overrides, 1 is
  the scalar form, also taken by compilers without vector extensions); under `#if` the batch
  entry is either the vector one (W points per call of `<fn>_veval`, the last partial group
  padded) or the scalar one, so the compiler builds one body. Every C point function
  `<fn>_eval` (fields and the scene prelude) comes with its twin `<fn>_veval` when
  VDSL_LANES > 1. Vector and scalar agree bit for bit: the same IEEE operations lane by lane,
  libm functions called per lane, no contraction (cbuild passes -ffp-contract=off).

Grids: C reaches them through bound function pointers; OpenCL takes each grid a field reads
as three buffer arguments of its kernels, passed down to the point function (`grid_params`).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from typing import Callable

from vdsl.ir import gridref as G
from vdsl.ir.guards import Bounds, unguard
from vdsl.ir.primitives import C_HELPERS, PRIMITIVES
from vdsl.codegen.ssa import SSA, linearise
from vdsl.codegen.text import c_comment

_MATH = re.compile(r"\$([a-z][a-z0-9]*)")  # $sqrt, $atan2


# gcc's register allocator is superlinear in a function's length (Prospero's gradient, one
# 20,000-statement vector function: 220 s at -O1, two thirds in LRA). Longer bodies are split
# into parts of about SPLIT_OPS operations, called in order; values that cross parts pass
# through a slot array on the caller's stack (slots reused once their last reader is done).
# Prospero here, gcc -O1 user time: gradient 11.2 s at 2000, 9.1 s at 1000, 13.1 s at 4000;
# the value runs 2% faster split at 1000 than whole (fewer spills).
SPLIT_OPS = 1000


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
    # a SIMD variant compiled in place of the scalar batch entry under this preprocessor
    # condition (C); None: its kernel stands beside the scalar one (OpenCL)
    guard: str | None = None
    # fold single-use values into their user's expression; C_SIMD names every value instead:
    # gcc evaluates call arguments right to left, so nested vdsl_vfmin(...) calls kept every
    # leaf of a min chain live at once (Prospero: 1.3x slower for the spills)
    inline: bool = True
    split: int = 0                          # split bodies longer than this (0: never)
    # grids as arguments ("{g}" = grid id): parameter and argument text, and the header placed
    # before the prelude; None: the dialect reaches grids otherwise (C: bound function pointers)
    grid_params: str | None = None
    grid_args: str | None = None
    grid_header: Callable[[], str] | None = None
    # where ir/guards.py frees min/max guards: the point function <fn><suffix> as a range test
    # ({radius}) choosing the unguarded body <fn>_vfast or, per lane, the scalar <fn>_eval;
    # None: the dialect keeps every guard
    ranged: str | None = None


# libm's fmin/fmax are calls unless -ffast-math; these keep fmin's NaN rule (a NaN argument
# yields the other one) yet compile to vector blends.
_C_OWN = {"fmin": "vdsl_fmin", "fmax": "vdsl_fmax"}


def _c_math(fn: str, precision: str) -> str:
    if fn in _C_OWN:
        return _C_OWN[fn]
    return fn + "f" if precision == "float32" else fn


# PoCL's kernel library (3.0, LLVM 14) calls floor, fabs, sqrt, fmin and fmax out of line, and
# every call spills the live registers (examples/default.vol's density: 15 floors per sample).
# _CL_PRELUDE spells them inline, with the library's bits (tests/runtime/test_opencl_dsm.py);
# pow in float32 is _CL_POWF's (below). The vector dialect (OPENCL_SIMD) keeps the library's.
_CL_OWN = {"floor": "vdsl_cl_floor", "fabs": "vdsl_cl_fabs", "sqrt": "vdsl_cl_sqrt",
           "fmin": "vdsl_cl_fmin", "fmax": "vdsl_cl_fmax", "pow": "vdsl_cl_pow"}


def _cl_math(fn: str, precision: str) -> str:
    return _CL_OWN.get(fn, fn)


_C_PRELUDE = """#include <math.h>
#include <stdint.h>
typedef {real} vdsl_real;
/* VDSL_LANES: points per vector of the field bodies (C_SIMD), chosen from the target;
   -DVDSL_LANES=N overrides, 1 is the scalar form (also for compilers without GCC/Clang vector
   extensions and __builtin_convertvector) */
#ifndef VDSL_LANES
#if !(defined(__clang__) || (defined(__GNUC__) && __GNUC__ >= 9))
#define VDSL_LANES 1
#elif defined(__AVX512F__)
#define VDSL_LANES {w512}
#elif defined(__AVX__)
#define VDSL_LANES {w256}
#elif defined(__SSE2__) || defined(__ARM_NEON) || defined(__ARM_NEON__) || defined(__aarch64__)
#define VDSL_LANES {w128}
#else
#define VDSL_LANES 1
#endif
#endif
#if VDSL_LANES != 1 && VDSL_LANES != 2 && VDSL_LANES != 4 && VDSL_LANES != 8 && VDSL_LANES != 16 && VDSL_LANES != 32 && VDSL_LANES != 64
#error "VDSL_LANES must be a power of two from 1 to 64"
#endif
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
#ifndef VDSL_PART
/* the parts of a split body stay functions of their own (gcc would inline a static function
   called once back into its caller) */
#if defined(__GNUC__) || defined(__clang__)
#define VDSL_PART static __attribute__((noinline))
#else
#define VDSL_PART static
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
#ifndef VDSL_CL_OWN_MATH
#define VDSL_CL_OWN_MATH
/* _CL_OWN: inline where the compiler is clang (PoCL, most others): the instruction, not the
   library's out-of-line call; fmin/fmax by the library's rule (a NaN argument yields the
   other, ties the second).  -DVDSL_CL_LIBRARY_MATH: the library's (benchmarks compare) */
#if defined(__clang__) && !defined(VDSL_CL_LIBRARY_MATH)
VDSL_FIELD_INLINE vdsl_real vdsl_cl_floor(vdsl_real a) {{ return __builtin_floor{f}(a); }}
VDSL_FIELD_INLINE vdsl_real vdsl_cl_fabs(vdsl_real a) {{ return __builtin_fabs{f}(a); }}
VDSL_FIELD_INLINE vdsl_real vdsl_cl_sqrt(vdsl_real a) {{ return __builtin_sqrt{f}(a); }}
VDSL_FIELD_INLINE vdsl_real vdsl_cl_fmin(vdsl_real a, vdsl_real b) {{ return ((a < b) | (b != b)) ? a : b; }}
VDSL_FIELD_INLINE vdsl_real vdsl_cl_fmax(vdsl_real a, vdsl_real b) {{ return ((a > b) | (b != b)) ? a : b; }}
{pow}#else
#define vdsl_cl_floor floor
#define vdsl_cl_fabs fabs
#define vdsl_cl_sqrt sqrt
#define vdsl_cl_fmin fmin
#define vdsl_cl_fmax fmax
#define vdsl_cl_pow pow
#endif
#endif
"""

# pow in float32: PoCL's is an out-of-line call of ~250 ns on a Zen core (extended-precision log
# and exp), 8x the rest of a sample of examples/default.vol's density (|n|^0.7). This one, |x|^y
# = 2^(y log2|x|) in double, rounds once at the end: relative error < 2^-43 before that
# rounding, so at most 0.5 + 2^-19 ulp, the correctly rounded result except within 2^-19 ulp of
# a halfway point (PoCL's is 1 ulp off on 8% of inputs, glibc's powf on 0.08%). Special cases as
# C99 F.9.4.4. tests/runtime/test_opencl_dsm.py checks it against numpy's float64 pow rounded to
# float32 (equal on every input drawn) and every pair of special values.
_CL_POWF = """#if defined(cl_khr_fp64)
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
VDSL_FIELD_INLINE float vdsl_cl_pow(float x, float y) {
  const float ax = __builtin_fabsf(x), ay = __builtin_fabsf(y);
  const int yint = ay < INFINITY && y == __builtin_rintf(y);
  const int yodd = yint && ay < 16777216.0f && ((int)y & 1);
  if (!(ax > 0.0f && ax < INFINITY && ay < INFINITY)) {   /* C99 F.9.4.4, in this order */
    if (y == 0.0f || x == 1.0f) return 1.0f;
    if (x != x || y != y) return x + y;
    if (ay == INFINITY) return ax == 1.0f ? 1.0f : ((ax < 1.0f) == (y < 0.0f) ? INFINITY : 0.0f);
    const float r = (ax == 0.0f) == (y < 0.0f) ? INFINITY : 0.0f;
    return yodd ? __builtin_copysignf(r, x) : r;
  }
  if (x < 0.0f && !yint) return NAN;
  /* log2 |x| = k + log(m) / ln 2, m in (sqrt(1/2), sqrt(2)]: log m = 2 atanh(s), s = (m-1)/(m+1) */
  const ulong ix = as_ulong((double)ax);
  int k = (int)(ix >> 52) - 1023;
  double m = as_double((ix & 0x000FFFFFFFFFFFFFUL) | 0x3FF0000000000000UL);
  if (m > 1.4142135623730951) { m *= 0.5; k += 1; }
  const double s = (m - 1.0) / (m + 1.0), s2 = s * s;
  double q = 1.0 / 23.0;
  q = q * s2 + 1.0 / 21.0; q = q * s2 + 1.0 / 19.0; q = q * s2 + 1.0 / 17.0;
  q = q * s2 + 1.0 / 15.0; q = q * s2 + 1.0 / 13.0; q = q * s2 + 1.0 / 11.0;
  q = q * s2 + 1.0 / 9.0; q = q * s2 + 1.0 / 7.0; q = q * s2 + 1.0 / 5.0;
  q = q * s2 + 1.0 / 3.0; q = q * s2 + 1.0;
  double z = (double)y * ((double)k + (2.0 * s * q) * 1.4426950408889634);
  z = z < -200.0 ? -200.0 : (z > 200.0 ? 200.0 : z);     /* past float's range either way */
  /* 2^z = 2^n e^u, u = (z - n) ln 2 in [-0.35, 0.35]: Taylor to u^14 */
  const double n = __builtin_rint(z), u = (z - n) * 0.6931471805599453;
  double p = 1.0 / 87178291200.0;
  p = p * u + 1.0 / 6227020800.0; p = p * u + 1.0 / 479001600.0; p = p * u + 1.0 / 39916800.0;
  p = p * u + 1.0 / 3628800.0; p = p * u + 1.0 / 362880.0; p = p * u + 1.0 / 40320.0;
  p = p * u + 1.0 / 5040.0; p = p * u + 1.0 / 720.0; p = p * u + 1.0 / 120.0;
  p = p * u + 1.0 / 24.0; p = p * u + 1.0 / 6.0; p = p * u + 0.5; p = p * u + 1.0; p = p * u + 1.0;
  const float r = (float)(p * as_double((ulong)((long)n + 1023) << 52));
  return x < 0.0f && yodd ? -r : r;
}
#else
#define vdsl_cl_pow pow
#endif
"""

_REAL = {"float32": "float", "float64": "double"}
_LANES = {"float32": 16, "float64": 8}  # one 512-bit vector

# ---- C_SIMD: GCC/Clang vector extensions ------------------------------------------------------
# What the cvec spellings name, for C. GCC has no vector ?: in C and cannot cast a scalar to a
# vector: selects are bitwise blends (gcc emits blendv), constants are broadcast by initialiser
# lists (exact: no arithmetic, -0 and NaN kept). On x86 with GCC the IEEE min/max, sqrt and
# round instructions come from their builtins (no header: immintrin.h costs ~0.5 s per build),
# fmin/fmax by the NaN rule: minps(a, b) is `a < b ? a : b`, and where b is NaN the result is a.
# Elsewhere, and for the libm functions without a vector form (exp, sin, pow, ...), small lane
# loops over the scalar function: the same function per lane, so the same bits as the scalar form.
_C_SIMD_PRELUDE = r"""/* C_SIMD: VDSL_LANES points per vector */
typedef vdsl_real vdsl_vreal __attribute__((vector_size(VDSL_LANES * @SIZE@)));
typedef @MINT@ vdsl_vmask __attribute__((vector_size(VDSL_LANES * @SIZE@)));   /* a comparison's lanes */
typedef int32_t vdsl_vint __attribute__((vector_size(VDSL_LANES * 4)));
typedef uint32_t vdsl_vuint __attribute__((vector_size(VDSL_LANES * 4)));
#ifndef VDSL_VFIELD_INLINE
#define VDSL_VFIELD_INLINE static inline
#endif
@BROADCAST@
#define vdsl_vint_of(v) __builtin_convertvector((v), vdsl_vint)
#define vdsl_vreal_of(v) __builtin_convertvector((v), vdsl_vreal)
#define vdsl_vuint_as(v) ((vdsl_vuint)(v))
#define vdsl_vint_k(k) ((vdsl_vint){0} + (k))
/* select: blendv where there is one (gcc makes the bitwise form an integer-domain vpblendvb,
   a bypass delay on every select of a min/max chain: Prospero 3% slower on Zen) */
#if defined(__GNUC__) && !defined(__clang__) && defined(__AVX__) && VDSL_LANES * @SIZE@ == 32
#define VDSL_VBLEND_(a, b, m) __builtin_ia32_blendv@P@256((a), (b), (vdsl_vreal)(m))
#elif defined(__GNUC__) && !defined(__clang__) && defined(__SSE4_1__) && VDSL_LANES * @SIZE@ == 16
#define VDSL_VBLEND_(a, b, m) __builtin_ia32_blendv@P@((a), (b), (vdsl_vreal)(m))
#endif
VDSL_INLINE vdsl_vreal vdsl_vselect(vdsl_vreal a, vdsl_vreal b, vdsl_vmask m) {
#ifdef VDSL_VBLEND_
  return VDSL_VBLEND_(a, b, m);
#else
  return (vdsl_vreal)(((vdsl_vmask)b & m) | ((vdsl_vmask)a & ~m));
#endif
}
VDSL_INLINE vdsl_vint vdsl_viselect(vdsl_vint a, vdsl_vint b, vdsl_vint m) { return (b & m) | (a & ~m); }
VDSL_INLINE vdsl_vreal vdsl_vtest(vdsl_vmask m) { return (vdsl_vreal)(m & ((vdsl_vmask){0} + @ONE@)); }
VDSL_INLINE vdsl_vreal vdsl_vfabs(vdsl_vreal a) {
  return (vdsl_vreal)((vdsl_vmask)a & ((vdsl_vmask){0} + @ABS@));
}
#if defined(__GNUC__) && !defined(__clang__) && (defined(__x86_64__) || defined(__i386__))
#if defined(__AVX512F__) && VDSL_LANES * @SIZE@ == 64
#define VDSL_VMIN_(a, b) __builtin_ia32_min@P@512_mask((a), (b), (a), -1, 4)
#define VDSL_VMAX_(a, b) __builtin_ia32_max@P@512_mask((a), (b), (a), -1, 4)
#define VDSL_VSQRT_(a) __builtin_ia32_sqrt@P@512_mask((a), (a), -1, 4)
#define VDSL_VFLOOR_(a) __builtin_ia32_rndscale@P@_mask((a), 1, (a), -1, 4)
#elif defined(__AVX__) && VDSL_LANES * @SIZE@ == 32
#define VDSL_VMIN_(a, b) __builtin_ia32_min@P@256((a), (b))
#define VDSL_VMAX_(a, b) __builtin_ia32_max@P@256((a), (b))
#define VDSL_VSQRT_(a) __builtin_ia32_sqrt@P@256(a)
#define VDSL_VFLOOR_(a) __builtin_ia32_round@P@256((a), 1)
#elif defined(__SSE2__) && VDSL_LANES * @SIZE@ == 16
#define VDSL_VMIN_(a, b) __builtin_ia32_min@P@((a), (b))
#define VDSL_VMAX_(a, b) __builtin_ia32_max@P@((a), (b))
#define VDSL_VSQRT_(a) __builtin_ia32_sqrt@P@(a)
#ifdef __SSE4_1__
#define VDSL_VFLOOR_(a) __builtin_ia32_round@P@((a), 1)
#endif
#endif
#endif
/* min_ordered/max_ordered (b proved not NaN, ir/guards.py): the bare instruction, which is
   fmin/fmax wherever b is not NaN; two instructions fewer per min/max than the NaN rule */
#ifdef VDSL_VMIN_
VDSL_INLINE vdsl_vreal vdsl_vmin_ordered(vdsl_vreal a, vdsl_vreal b) { return VDSL_VMIN_(a, b); }
VDSL_INLINE vdsl_vreal vdsl_vmax_ordered(vdsl_vreal a, vdsl_vreal b) { return VDSL_VMAX_(a, b); }
VDSL_INLINE vdsl_vreal vdsl_vfmin(vdsl_vreal a, vdsl_vreal b) { return vdsl_vselect(VDSL_VMIN_(a, b), a, b != b); }
VDSL_INLINE vdsl_vreal vdsl_vfmax(vdsl_vreal a, vdsl_vreal b) { return vdsl_vselect(VDSL_VMAX_(a, b), a, b != b); }
VDSL_INLINE vdsl_vreal vdsl_vsqrt(vdsl_vreal a) { return VDSL_VSQRT_(a); }
#else
VDSL_INLINE vdsl_vreal vdsl_vmin_ordered(vdsl_vreal a, vdsl_vreal b) { return vdsl_vselect(b, a, a < b); }
VDSL_INLINE vdsl_vreal vdsl_vmax_ordered(vdsl_vreal a, vdsl_vreal b) { return vdsl_vselect(b, a, a > b); }
VDSL_INLINE vdsl_vreal vdsl_vfmin(vdsl_vreal a, vdsl_vreal b) { return vdsl_vselect(b, a, (a < b) | (b != b)); }
VDSL_INLINE vdsl_vreal vdsl_vfmax(vdsl_vreal a, vdsl_vreal b) { return vdsl_vselect(b, a, (a > b) | (b != b)); }
#define VDSL_LANE_LOOP_SQRT
#endif
#define VDSL_VMAP1(name, f) VDSL_INLINE vdsl_vreal name(vdsl_vreal a) { \
  vdsl_vreal r = a; for (int j = 0; j < VDSL_LANES; ++j) r[j] = f(a[j]); return r; }
#define VDSL_VMAP2(name, f) VDSL_INLINE vdsl_vreal name(vdsl_vreal a, vdsl_vreal b) { \
  vdsl_vreal r = a; for (int j = 0; j < VDSL_LANES; ++j) r[j] = f(a[j], b[j]); return r; }
#ifdef VDSL_LANE_LOOP_SQRT
VDSL_VMAP1(vdsl_vsqrt, @sqrt@)
#endif
#ifdef VDSL_VFLOOR_
VDSL_INLINE vdsl_vreal vdsl_vfloor(vdsl_vreal a) { return VDSL_VFLOOR_(a); }
#else
VDSL_VMAP1(vdsl_vfloor, @floor@)
#endif
@MAPS@"""
_C_SIMD_BITS = {"float32": dict(SIZE="4", MINT="int32_t", P="ps", ONE="0x3F800000", ABS="0x7FFFFFFF"),
                "float64": dict(SIZE="8", MINT="int64_t", P="pd", ONE="0x3FF0000000000000LL", ABS="0x7FFFFFFFFFFFFFFFLL")}
_C_SIMD_OWN = ("fmin", "fmax", "fabs", "sqrt", "floor")   # spelled above, not as lane loops


def _c_math_arity() -> dict[str, int]:
    """Every $function the table's C spellings call, with its number of arguments."""
    out = {}
    for prim in PRIMITIVES.values():
        for m in re.finditer(r"\$([a-z][a-z0-9]*)\(([^()]*)\)", prim.c or ""):
            out[m.group(1)] = m.group(2).count(",") + 1
    return out


def _c_simd_prelude(precision: str) -> str:
    bits = _C_SIMD_BITS[precision]
    libm = lambda fn: fn + "f" if precision == "float32" else fn   # noqa: E731
    bcast = []
    for i, w in enumerate((2, 4, 8, 16, 32, 64)):
        lanes = ", ".join(["(c)"] * w)
        bcast.append(f"#{'el' if i else ''}if VDSL_LANES == {w}\n#define vdsl_vk(c) ((vdsl_vreal){{{lanes}}})")
    maps = "".join(f"VDSL_VMAP{n}(vdsl_v{fn}, {libm(fn)})\n"
                   for fn, n in sorted(_c_math_arity().items()) if fn not in _C_SIMD_OWN)
    text = _C_SIMD_PRELUDE.replace("@BROADCAST@", "\n".join(bcast) + "\n#endif")
    text = text.replace("@MAPS@", maps).replace("@sqrt@", libm("sqrt")).replace("@floor@", libm("floor"))
    for k, v in bits.items():
        text = text.replace(f"@{k}@", v)
    return text


_C_WIDTHS = {"float32": dict(w512=16, w256=8, w128=4), "float64": dict(w512=8, w256=4, w128=2)}

# The vector batch entry: VDSL_LANES points per call of the vector body. The last partial group
# repeats its last point in the lanes beyond n (their results are dropped), so every point takes
# the same arithmetic as in a full group and the scalar form.
C_SIMD = Dialect(
    name="c_simd",
    prelude=_c_simd_prelude,
    math=lambda fn, p: "vdsl_v" + fn,
    point_qualifier="VDSL_VFIELD_INLINE",
    public="",
    grid="",
    batch="""void {fn}_batch(int64_t n, const vdsl_real *restrict xyz, vdsl_real *restrict out) {{
  for (int64_t i = 0; i < n; i += VDSL_LANES) {{
    const int64_t m = n - i < VDSL_LANES ? n - i : VDSL_LANES;
    vdsl_vreal x = vdsl_vk(0), y = x, z = x, r[{k}];
    for (int64_t j = 0; j < VDSL_LANES; ++j) {{
      const vdsl_real *p = xyz + 3 * (i + (j < m ? j : m - 1));
      x[j] = p[0]; y[j] = p[1]; z[j] = p[2];
    }}
    {fn}_veval(x, y, z, r);
    for (int64_t j = 0; j < m; ++j)
      for (int c = 0; c < {k}; ++c) out[{k} * (i + j) + c] = r[c][j];
  }}
}}
""",
    value="vdsl_vreal",
    spelling="cvec",
    constant=lambda s: f"vdsl_vk({s})",
    suffix="_veval",
    guard="VDSL_LANES > 1",
    inline=False,
    split=SPLIT_OPS,
    ranged="""VDSL_VFIELD_INLINE void {fn}_veval(vdsl_vreal x, vdsl_vreal y, vdsl_vreal z, vdsl_vreal *out) {{
  /* every lane inside the cube |x|, |y|, |z| <= {radius} (NaN fails): the unguarded body */
  const vdsl_vreal r = vdsl_vk({radius});
  const vdsl_vmask in = (vdsl_vfabs(x) <= r) & (vdsl_vfabs(y) <= r) & (vdsl_vfabs(z) <= r);
  int all = 1;
  for (int j = 0; j < VDSL_LANES; ++j) all &= in[j] != 0;
  if (all) {{
    {fn}_vfast(x, y, z, out);
    return;
  }}
  for (int j = 0; j < VDSL_LANES; ++j) {{
    vdsl_real s[{k}];
    {fn}_eval(x[j], y[j], z[j], s);
    for (int c = 0; c < {k}; ++c) out[c][j] = s[c];
  }}
}}
""",
)

C = Dialect(
    name="c",
    # the SIMD prelude rides along under its guard, so every C text with field bodies (the
    # fields' library, the scene prelude) can hold their vector twins
    prelude=lambda p: (_C_PRELUDE.format(real=_REAL[p], **_C_WIDTHS[p])
                       + f"#if {C_SIMD.guard}\n{_c_simd_prelude(p)}#endif\n"),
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
    vector=C_SIMD,
    split=SPLIT_OPS,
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
#define vdsl_vint_k(k) ((vdsl_vint)(k))
#define vdsl_vselect select
#define vdsl_viselect select
#define vdsl_vtest(m) select((vdsl_vreal)0, (vdsl_vreal)1, m)
VDSL_FIELD_INLINE vdsl_vreal vdsl_vfmin(vdsl_vreal a, vdsl_vreal b) {{ return ((a < b) | (b != b)) ? a : b; }}
VDSL_FIELD_INLINE vdsl_vreal vdsl_vfmax(vdsl_vreal a, vdsl_vreal b) {{ return ((a > b) | (b != b)) ? a : b; }}
/* b proved not NaN (ir/guards.py): `a < b ? a : b`, which PoCL's x86 backend makes one minps */
VDSL_FIELD_INLINE vdsl_vreal vdsl_vmin_ordered(vdsl_vreal a, vdsl_vreal b) {{ return (a < b) ? a : b; }}
VDSL_FIELD_INLINE vdsl_vreal vdsl_vmax_ordered(vdsl_vreal a, vdsl_vreal b) {{ return (a > b) ? a : b; }}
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
    # as C_SIMD's: lanes through private arrays (OpenCL C has no variable vector subscript)
    ranged="""VDSL_FIELD_INLINE void {fn}_veval(vdsl_vreal x, vdsl_vreal y, vdsl_vreal z, vdsl_vreal *out) {{
  /* every lane inside the cube |x|, |y|, |z| <= {radius} (NaN fails): the unguarded body */
  const vdsl_vreal r = (vdsl_vreal)({radius});
  if (all((vdsl_vfabs(x) <= r) & (vdsl_vfabs(y) <= r) & (vdsl_vfabs(z) <= r))) {{
    {fn}_vfast(x, y, z, out);
    return;
  }}
  vdsl_real xs[{w}], ys[{w}], zs[{w}], o[{k}][{w}];
  vstore{w}(x, 0, xs); vstore{w}(y, 0, ys); vstore{w}(z, 0, zs);
  for (int j = 0; j < {w}; ++j) {{
    vdsl_real s[{k}];
    {fn}_eval(xs[j], ys[j], zs[j], s);
    for (int c = 0; c < {k}; ++c) o[c][j] = s[c];
  }}
  for (int c = 0; c < {k}; ++c) out[c] = vload{w}(0, o[c]);
}}
""",
)

OPENCL = Dialect(
    name="opencl",
    prelude=lambda p: _CL_PRELUDE.format(
        real=_REAL[p], ext="#pragma OPENCL EXTENSION cl_khr_fp64 : enable\n" if p == "float64" else "",
        f="f" if p == "float32" else "", pow=_CL_POWF if p == "float32" else "#define vdsl_cl_pow pow\n"),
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


DIALECTS = {"c": C, "c_simd": C_SIMD, "opencl": OPENCL, "opencl_simd": OPENCL_SIMD}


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
    fields = {"zero": dialect.constant(literal(0.0, precision))}   # {zero}: 0 as an operand
    if isinstance(attr, tuple):
        fields.update({f"a{i}": v for i, v in enumerate(attr)})
    return tmpl.format(*args, **fields)


def render_body(ssa: SSA, dialect: Dialect, precision: str, out: str = "out", indent: str = "  ") -> str:
    return _render_instrs(ssa, ssa.instrs, dialect, precision, out, indent, outputs=True)


def _render_instrs(ssa: SSA, instrs, dialect: Dialect, precision: str, out: str = "out",
                   indent: str = "  ", outputs: bool = True, load: dict | None = None,
                   store: dict | None = None, named: set | None = None) -> str:
    """Statements for `instrs` (a run of ssa.instrs). load: node id -> slot of a value an earlier
    part computed, read from `vdsl_s[slot]` before its first use here; store: node id -> slot
    of a value a later part reads; named: values not folded into their user (their user is in
    another part)."""
    text: dict[int, str] = {}
    load, store, named = load or {}, store or {}, named or set()
    lines = []

    def operand(node) -> str:
        if node.op == "const":
            return dialect.constant(literal(node.attr, precision))
        if node.op == "var":
            return node.attr
        key = id(node)
        if key not in text:     # from an earlier part
            name = ssa.index[key].name
            lines.append(f"{indent}const {dialect.value} {name} = vdsl_s[{load[key]}];")
            text[key] = name
        return text[key]

    for ins in instrs:
        e = spell(ins.op, [operand(a) for a in ins.node.args], ins.node.attr, dialect, precision)
        key = id(ins.node)
        if ins.inline and dialect.inline and key not in named:
            text[key] = e
        else:
            lines.append(f"{indent}const {dialect.value} {ins.name} = {e};")
            text[key] = ins.name
            if key in store:
                lines.append(f"{indent}vdsl_s[{store[key]}] = {ins.name};")
    if outputs:
        for k, o in enumerate(ssa.outputs):
            lines.append(f"{indent}{out}[{k}] = {operand(o)};")
    return "\n".join(lines)




def _parts(ssa: SSA, dialect: Dialect):
    """(runs of instructions, load per run, store per run, named, number of slots), or None
    where the body stays one function."""
    if not dialect.split or ssa.ops_count <= dialect.split * 3 // 2:
        return None
    n = dialect.split
    instrs = ssa.instrs
    runs = [instrs[i:i + n] for i in range(0, len(instrs), n)]
    part = {id(ins.node): k for k, run in enumerate(runs) for ins in run}
    last = len(runs) - 1
    uses: dict[int, set] = {}       # node id -> parts that read it
    for k, run in enumerate(runs):
        for ins in run:
            for a in ins.node.args:
                if id(a) in part:
                    uses.setdefault(id(a), set()).add(k)
    for o in ssa.outputs:
        if id(o) in part:
            uses.setdefault(id(o), set()).add(last)
    crossing = {key: max(ks) for key, ks in uses.items() if max(ks) > part[key]}
    # slots: a value holds one from its part to the last part that reads it
    free: list[int] = []
    nslots = 0
    slot: dict[int, int] = {}
    ends: dict[int, list[int]] = {}
    for k, run in enumerate(runs):
        free += ends.pop(k - 1, [])
        for ins in run:
            key = id(ins.node)
            if key in crossing:
                if free:
                    slot[key] = free.pop()
                else:
                    slot[key] = nslots
                    nslots += 1
                ends.setdefault(crossing[key], []).append(slot[key])
    loads = [{} for _ in runs]
    stores = [{} for _ in runs]
    for key, end in crossing.items():
        stores[part[key]][key] = slot[key]
        for k in uses[key]:
            if k != part[key]:
                loads[k][key] = slot[key]
    return runs, loads, stores, set(crossing), nslots


def part_suffixes(ssa: SSA, dialect: Dialect) -> set[str]:
    """The symbols <fn><suffix> the parts of a split body define."""
    p = _parts(ssa, dialect)
    return {f"{dialect.suffix}_p{k}" for k in range(len(p[0]))} if p else set()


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
    """The helpers the SSAs' operations need in `dialect` (default C). A dialect whose SIMD
    variant is guarded (C) gets the variant's helpers too, under the guard, for the SSAs the
    variant can express."""
    dialect = dialect or C
    name = dialect.name
    ops = {ins.op for s in ssas for ins in s.instrs}
    texts = []
    for o in sorted(ops):
        if o in C_HELPERS:
            if name not in C_HELPERS[o]:
                raise UnsupportedInDialect(f"'{o}' has no {name} spelling yet (use the c or llvm backend)")
            if C_HELPERS[o][name] not in texts:
                texts.append(C_HELPERS[o][name])
    v = dialect.vector
    if v is not None and v.guard:
        vec = helpers_for([s for s in ssas if vectorisable(s, v)], v)
        if vec:
            texts.append(f"#if {v.guard}\n{vec}#endif\n")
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
                 grids: bool = False, vector: bool = True) -> str:
    """The point function <fn><suffix>(x, y, z, out[, grid buffers]). `grids`: the caller passes
    grid arguments (OpenCL field kernels do); otherwise an SSA reading grids in a dialect that
    takes them as arguments is unsupported. In a dialect whose SIMD variant is guarded (C), the
    variant's point function <fn>_veval(vx, vy, vz, vout) follows under the guard where the SSA
    is vectorisable (and `vector`): the scene prelude's C densities have their W-lane form
    beside the scalar one."""
    text = render_one_point(fn, ssa, dialect, precision, comment, grids)
    v = dialect.vector
    if vector and v is not None and v.guard and vectorisable(ssa, v):
        text += (f"#if {v.guard}\n" + render_vector_point(fn, ssa, v, precision, comment, grids,
                                                            unguarded_body(ssa, v)) + "#endif\n")
    return text


def unguarded_body(ssa: SSA, dialect: Dialect, bounds: Bounds | None = None):
    """For a dialect with a `ranged` point function: (the SSA as ir/guards.py relabels it, the
    radius of the cube it holds in, or None where it holds everywhere), or None where the pass
    changes nothing (or the dialect keeps every guard). `bounds`: one per compile."""
    if dialect.ranged is None:
        return None
    u = unguard(ssa.outputs, bounds)
    if u.radius is None and all(a is b for a, b in zip(u.roots, ssa.outputs)):
        return None
    return linearise(list(u.roots)), u.radius


def fast_suffixes(fast, dialect: Dialect) -> set[str]:
    """The symbols <fn><suffix> the unguarded body of render_vector_point defines."""
    if fast is None or fast[1] is None:
        return set()
    return {"_vfast"} | part_suffixes(fast[0], replace(dialect, suffix="_vfast"))


def render_vector_point(fn: str, ssa: SSA, dialect: Dialect, precision: str, comment: str = "",
                        grids: bool = False, fast=None) -> str:
    """The SIMD point function <fn><suffix>: the SSA's body, or with `fast` (unguarded_body's
    result) the unguarded body <fn>_vfast and the dialect's range test in front of it, which
    hands vectors with a lane outside the cube to the scalar <fn>_eval (the caller renders
    it) lane by lane: the values are the guarded body's everywhere. (A relabelled body valid
    everywhere, radius None, is rendered as it is.)"""
    if fast is None:
        return render_one_point(fn, ssa, dialect, precision, comment, grids)
    body, radius = fast
    if radius is None:
        return render_one_point(fn, body, dialect, precision, comment, grids)
    return (render_one_point(fn, body, replace(dialect, suffix="_vfast"), precision,
                             f"{comment}, min/max unguarded inside the cube of {radius:g}", grids)
            + dialect.ranged.format(fn=fn, k=len(ssa.outputs), radius=literal(radius, precision),
                                    w=dialect.lanes[precision] if dialect.lanes else 0))


def render_one_point(fn: str, ssa: SSA, dialect: Dialect, precision: str, comment: str = "",
                     grids: bool = False) -> str:
    """render_point for `dialect` alone."""
    params, args = _grid_text(dialect, ssa, grids)
    head = c_comment(comment) + "\n" if comment else ""   # comments hold names: text.py
    v = dialect.value
    sig = f"{v} x, {v} y, {v} z, {v} *out{params}"
    parts = _parts(ssa, dialect)
    if parts is None:
        body = render_body(ssa, dialect, precision)
        return (f"{head}{dialect.point_qualifier} void {fn}{dialect.suffix}({sig}) {{\n"
                f"  (void)x; (void)y; (void)z;\n{body}\n}}\n")
    runs, loads, stores, named, nslots = parts
    name = f"{fn}{dialect.suffix}"
    text = []
    for k, run in enumerate(runs):
        body = _render_instrs(ssa, run, dialect, precision, outputs=k == len(runs) - 1,
                              load=loads[k], store=stores[k], named=named)
        text.append(f"VDSL_PART void {name}_p{k}({sig}, {v} *restrict vdsl_s) {{\n"
                    f"  (void)x; (void)y; (void)z; (void)out; (void)vdsl_s;\n{body}\n}}\n")
    calls = "".join(f"  {name}_p{k}(x, y, z, out{args}, vdsl_s);\n" for k in range(len(runs)))
    text.append(f"{head}{dialect.point_qualifier} void {name}({sig}) {{\n"
                f"  {v} vdsl_s[{max(nslots, 1)}];   /* values that cross parts */\n{calls}}}\n")
    return "".join(text)


def _lane(j: int) -> str:
    return "s" + "0123456789abcdef"[j]


def render_entries(fn: str, ncomp: int, dialect: Dialect, ssa: SSA | None = None,
                   precision: str = "float32", parts: tuple[str, ...] = ("batch", "public", "grid")) -> str:
    """The dialect's entry templates for <fn>, those named in `parts`, in that order."""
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
    return "".join(getattr(dialect, part).format(**fields) for part in parts)
