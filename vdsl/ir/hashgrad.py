"""The lattice hash behind Perlin noise, spelled once per backend from one definition.

hashgrad(ix, iy, iz; seed, k) is component k of the gradient vector Perlin's improved noise
assigns to the integer lattice point (ix, iy, iz): one of the 12 cube-edge directions (16
entries, four repeated, as in Perlin 2002). The hash is integer arithmetic on uint32, so every
backend gives bit-identical gradients.
"""
from __future__ import annotations

import numpy as np

# Perlin 2002: the 12 edge midpoints of the cube, padded to 16 with (1,1,0),(-1,1,0),(0,-1,1),(0,-1,-1).
GRADIENTS = (
    (1, 1, 0), (-1, 1, 0), (1, -1, 0), (-1, -1, 0),
    (1, 0, 1), (-1, 0, 1), (1, 0, -1), (-1, 0, -1),
    (0, 1, 1), (0, -1, 1), (0, 1, -1), (0, -1, -1),
    (1, 1, 0), (-1, 1, 0), (0, -1, 1), (0, -1, -1),
)
M_X, M_Y, M_Z, M_S = 0x8DA6B343, 0xD8163841, 0xCB1AB31F, 0x9E3779B9
MIX1, MIX2 = 0x7FEB352D, 0x846CA68B

C_SOURCE = r"""
/* Perlin lattice hash (vdsl/ir/hashgrad.py is the reference). */
VDSL_INLINE vdsl_real vdsl_hashgrad(vdsl_real fx, vdsl_real fy, vdsl_real fz, uint32_t seed, int k) {
  uint32_t h = (uint32_t)(int32_t)fx * 0x8DA6B343u ^ (uint32_t)(int32_t)fy * 0xD8163841u
             ^ (uint32_t)(int32_t)fz * 0xCB1AB31Fu ^ seed * 0x9E3779B9u;
  h ^= h >> 16; h *= 0x7FEB352Du; h ^= h >> 15; h *= 0x846CA68Bu; h ^= h >> 16;
  h &= 15u;
  /* component k of GRADIENTS[h], as bit tests instead of a table (OpenCL-friendly) */
  if (k == 0) return (h == 8u || h == 9u || h == 10u || h == 11u || h == 14u || h == 15u) ? (vdsl_real)0
                   : ((h & 1u) ? (vdsl_real)-1 : (vdsl_real)1);
  if (k == 1) {
    if (h >= 4u && h < 8u) return (vdsl_real)0;
    if (h < 4u || h == 12u || h == 13u) return (h & 2u) ? (vdsl_real)-1 : (vdsl_real)1;
    return (h == 8u || h == 10u) ? (vdsl_real)1 : (vdsl_real)-1;
  }
  if (h < 4u || h == 12u || h == 13u) return (vdsl_real)0;
  if (h < 8u) return (h & 2u) ? (vdsl_real)-1 : (vdsl_real)1;
  return (h == 8u || h == 9u || h == 14u) ? (vdsl_real)1 : (vdsl_real)-1;
}
"""


def hash_index(fx, fy, fz, seed: int) -> np.ndarray:
    u = np.uint32
    with np.errstate(over="ignore"):
        ix = np.asarray(fx, dtype=np.float64).astype(np.int32).astype(u)
        iy = np.asarray(fy, dtype=np.float64).astype(np.int32).astype(u)
        iz = np.asarray(fz, dtype=np.float64).astype(np.int32).astype(u)
        h = (ix * u(M_X)) ^ (iy * u(M_Y)) ^ (iz * u(M_Z)) ^ (u(seed & 0xFFFFFFFF) * u(M_S))
        h ^= h >> u(16)
        h *= u(MIX1)
        h ^= h >> u(15)
        h *= u(MIX2)
        h ^= h >> u(16)
    return h & u(15)


_G = np.array(GRADIENTS, dtype=np.float64)


def hashgrad_numpy(fx, fy, fz, seed: int, k: int) -> np.ndarray:
    return _G[hash_index(fx, fy, fz, seed).astype(np.intp), k]


def llvm_build(b, fx, fy, fz, seed: int, k: int):
    """The same hash as LLVM IR: fptosi, uint32 arithmetic, then a table lookup."""
    from llvmlite import ir
    i32 = ir.IntType(32)
    real = fx.type

    def lat(v):
        return b.fptosi(v, i32)

    h = b.mul(lat(fx), ir.Constant(i32, M_X))
    h = b.xor(h, b.mul(lat(fy), ir.Constant(i32, M_Y)))
    h = b.xor(h, b.mul(lat(fz), ir.Constant(i32, M_Z)))
    h = b.xor(h, ir.Constant(i32, (seed * M_S) & 0xFFFFFFFF))
    for shift, mult in ((16, MIX1), (15, MIX2), (16, None)):
        h = b.xor(h, b.lshr(h, ir.Constant(i32, shift)))
        if mult is not None:
            h = b.mul(h, ir.Constant(i32, mult))
    h = b.and_(h, ir.Constant(i32, 15))
    module = b.module
    name = f"vdsl_hashgrad_table_{k}_{'f' if real == ir.FloatType() else 'd'}"
    table = module.globals.get(name)
    if table is None:
        arr_t = ir.ArrayType(real, 16)
        table = ir.GlobalVariable(module, arr_t, name)
        table.global_constant = True
        table.linkage = "internal"
        table.initializer = ir.Constant(arr_t, [float(g[k]) for g in GRADIENTS])
    ptr = b.gep(table, [ir.Constant(i32, 0), h], inbounds=True)
    return b.load(ptr)
