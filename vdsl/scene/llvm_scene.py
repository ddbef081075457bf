"""Rendering with the LLVM backend: fields JIT-compiled by LLVM, marched by the C marcher.

The C marcher is compiled with a prelude whose scene functions call the LLVM-compiled batch
entries through function pointers (the scene-data array holds their addresses), so the same
effect switches apply; only the field code comes from LLVM instead of the C compiler.
"""
from __future__ import annotations

import numpy as np

from vdsl.backends.llvm_jit import LLVMLibrary
from vdsl.codegen.emit import FieldIR
from vdsl.runtime import march as M
from vdsl.scene.frame import frame_volumes
from vdsl.scene.prelude import switches
from vdsl.scene.effects import derive
from vdsl.scene.skipping import hook_source as skip_hook_source, pack as pack_grids, scene_grids

# samples per density call: the batch entry's vector width (8 float32 lanes on AVX2) x 2; a
# call with fewer runs its last group padded (codegen/llvm.py)
BATCH = 16
_CALL = ("  VDSL_REAL p[3] = {{x, y, z}};\n"
         "  ((vdsl_llvm_fn)(uintptr_t)scene[3 * v + {slot}])(p, {out}, 1);\n")


def prelude(eff, precision: str, origin=(0.0, 0.0, 0.0), skip_offsets=None) -> str:
    """skip_offsets: float-word offsets of the volumes' skip grids in the scene data (after
    the function table; scene/skipping.py), or None for no skipping."""
    lines = ["/* Scene prelude for the LLVM backend: fields are called through pointers */",
             "#define VDSL_SCENE_DATA_T const uint64_t *"]
    lines += [f"#define VDSL_SCENE_ORIGIN_{a} {float(c)!r}" for a, c in zip("XYZ", origin)]
    lines += switches(eff, precision)
    if skip_offsets is not None:
        lines.append("#define VDSL_HAS_INTERVAL_HOOK 1")
    lines += ['#include "march.h"',
              "typedef void (*vdsl_llvm_fn)(const VDSL_REAL *xyz, VDSL_REAL *out, int64_t n);",
              "VDSL_INLINE VDSL_REAL vdsl_scene_density(VDSL_SCENE_DATA_T scene, int v, VDSL_REAL x,"
              " VDSL_REAL y, VDSL_REAL z) {",
              "  VDSL_REAL r[1];", _CALL.format(slot=0, out="r") + "  return r[0];", "}"]
    # several samples of a ray per call of the batch entry (runtime_c/march.c, VDSL_BATCH)
    lines += [f"#define VDSL_BATCH {BATCH}", "#define VDSL_HAS_DENSITY_BATCH 1",
              "VDSL_INLINE void vdsl_scene_density_n(VDSL_SCENE_DATA_T scene, int v, int n,"
              " const VDSL_REAL *x, const VDSL_REAL *y, const VDSL_REAL *z, VDSL_REAL *out) {",
              "  VDSL_REAL p[3 * VDSL_BATCH];",
              "  for (int j = 0; j < n; ++j) { p[3 * j] = x[j]; p[3 * j + 1] = y[j]; p[3 * j + 2] = z[j]; }",
              "  ((vdsl_llvm_fn)(uintptr_t)scene[3 * v])(p, out, n);", "}"]
    for slot, name, on in ((1, "color", eff.scatter), (2, "emission", eff.emission)):
        if on:
            lines += [f"VDSL_INLINE void vdsl_scene_{name}(VDSL_SCENE_DATA_T scene, int v, VDSL_REAL x,"
                      " VDSL_REAL y, VDSL_REAL z, VDSL_REAL out[3]) {",
                      _CALL.format(slot=slot, out="out"), "}"]
    if skip_offsets is not None:
        lines.append(skip_hook_source(skip_offsets))
    return "\n".join(lines) + "\n"


def compile_llvm_scene(prog, precision: str, threads: int):
    vols, origin = frame_volumes(prog)
    eff = derive(prog, vols)
    fields = []
    for i, (dens, col, emi) in enumerate(vols):
        fields.append(FieldIR(f"vol{i}_density", "scalar", dens.comps, None))
        fields.append(FieldIR(f"vol{i}_color", "color", col.comps, None))
        if emi is not None:
            fields.append(FieldIR(f"vol{i}_emission", "color", emi.comps, None))
    from vdsl.ir import build as B
    fields.append(FieldIR("zero", "color", (B.ZERO,) * 3, None))  # emission of volumes without any
    lib = LLVMLibrary(fields, precision)
    table = np.zeros(3 * len(vols), dtype=np.uint64)
    for i, (_, _, emi) in enumerate(vols):
        table[3 * i] = lib.engine.get_function_address(f"vdsl_vol{i}_density_batch")
        table[3 * i + 1] = lib.engine.get_function_address(f"vdsl_vol{i}_color_batch")
        table[3 * i + 2] = (lib.engine.get_function_address(f"vdsl_vol{i}_emission_batch")
                            if emi is not None else lib.engine.get_function_address("vdsl_zero_batch"))
    grids = scene_grids(prog, vols, origin)
    offs = None
    if grids is not None and any(g is not None for g in grids):
        # the skip grids' words follow the table in the same buffer (viewed as uint64)
        offs, words = pack_grids(grids, 2 * table.size)
        words = np.concatenate([words, np.zeros(words.size % 2, np.float32)])
        table = np.concatenate([table, words.view(np.uint64)])
    scene = M.compile_scene(prelude(eff, precision, origin, offs), "c", origin=origin, threads=threads)
    # the exact fallbacks of guarded batches compiled meanwhile (llvm_jit.LAZY_EXACT): the
    # marcher may call them for any sample outside their cube, so the scene waits for them
    lib.wait_exact()
    scene._llvm = lib            # keeps the machine code alive as long as the scene
    scene.scene_data = table
    return scene, eff
