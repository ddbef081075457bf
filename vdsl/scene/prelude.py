"""The scene prelude: the generated code the marcher (runtime_c/march.h) is compiled with.

It holds (a) the effect switches derived in scene_effects.py, as macros, so the marcher's
absent branches vanish at compile time; (b) each volume's density, scattering colour and
emission as inline functions rendered from the IR by the same C-style renderer and dialect
table as every field; (c) the scene functions march.h calls.

Stamped grids: C fields call the grid runtime through bound function pointers. OpenCL fields
take each grid as three buffer arguments (cstyle.render_point with grids), and the marcher's
kernels pass one scene-data buffer, so for OpenCL every grid the scene reads is packed into
that buffer (ir/gridref.cl_layout, offsets fixed when the prelude is generated) and the scene
functions hand the point functions pointers into it (`prelude_and_data`).
"""
from __future__ import annotations

import numpy as np

from vdsl.codegen.cstyle import DIALECTS, grid_ids, helpers_for, render_point, vectorisable
from vdsl.codegen.ssa import linearise
from vdsl.codegen.text import c_comment
from vdsl.ir import gridref
from vdsl.runtime.abi import PHASE, SHADOW, TRANSMITTANCE
from vdsl.scene import lipschitz, skipping
from vdsl.scene.effects import Effects, derive
from vdsl.scene.frame import frame_volumes

WHITE = None


def _shadow_macro(shadows) -> str:
    codes = [SHADOW[s] for s in shadows]
    if len(set(codes)) == 1:
        return f"({codes[0]})"
    expr = str(codes[-1])
    for i in range(len(codes) - 2, -1, -1):
        expr = f"((i) == {i} ? {codes[i]} : {expr})"
    return f"({expr})"


def switches(eff: Effects, precision: str) -> list[str]:
    real = "float" if precision == "float32" else "double"
    out = [f"#define VDSL_REAL {real}",
           f"#define VDSL_NUM_VOLUMES {eff.num_volumes}",
           f"#define VDSL_NUM_LIGHTS {eff.num_lights}",
           f"#define VDSL_HAS_EMISSION {int(eff.emission)}",
           f"#define VDSL_HAS_SCATTER {int(eff.scatter)}",
           f"#define VDSL_PHASE {PHASE[eff.phase]}",
           f"#define VDSL_TRANSMITTANCE {TRANSMITTANCE[eff.transmittance]}",
           f"#define VDSL_TRANSMITTANCE_SAMPLES {eff.samples}",
           f"#define VDSL_JITTER {int(eff.jitter)}"]
    if eff.num_lights:
        out.append(f"#define VDSL_LIGHT_SHADOW(i) {_shadow_macro(eff.shadows)}")
    return out


def _density_batch(vec, has_vector: list[bool]) -> str:
    """vdsl_scene_density_n (runtime_c/march.h) over the densities' W-lane point functions,
    under the vector dialect's guard: VDSL_BATCH = the lane count, lanes past n repeat the last
    point (their results are dropped). A volume whose density has no vector form takes the
    scalar function per sample."""
    cases = []
    for v, ok in enumerate(has_vector):
        if ok:
            cases.append(f"    case {v}: vdsl_vol{v}_density{vec.suffix}(vx, vy, vz, r); break;")
        else:
            cases.append(f"    case {v}: for (int j = 0; j < n; ++j) "
                         f"out[j] = vdsl_scene_density(scene, {v}, x[j], y[j], z[j]); return;")
    return "\n".join([
        f"#if {vec.guard}",
        "#define VDSL_BATCH VDSL_LANES",
        "#define VDSL_HAS_DENSITY_BATCH 1",
        "VDSL_INLINE void vdsl_scene_density_n(VDSL_SCENE_DATA_T scene, int v, int n,",
        "    const VDSL_REAL *x, const VDSL_REAL *y, const VDSL_REAL *z, VDSL_REAL *out) {",
        "  vdsl_vreal vx, vy, vz, r[1];",
        "  (void)scene;",
        "  for (int j = 0; j < VDSL_LANES; ++j) {",
        "    const int s = j < n ? j : n - 1;",
        "    vx[j] = x[s]; vy[j] = y[s]; vz[j] = z[s];",
        "  }",
        "  switch (v) {", *cases, "    default: return;", "  }",
        "  for (int j = 0; j < n; ++j) out[j] = r[0][j];",
        "}",
        "#endif"]) + "\n"


def _lipschitz_source(lips, d, precision: str) -> str:
    """The signed sub-expressions s of the volumes' Lipschitz skips (scene/lipschitz.py) as
    point functions, compiled like the densities, and vdsl_scene_lipschitz (runtime_c/skip.h)
    over them."""
    out = ["#define VDSL_HAS_LIPSCHITZ 1"]
    disp = ["VDSL_INLINE VDSL_REAL vdsl_scene_lipschitz(VDSL_SCENE_DATA_T scene, int v, "
            "VDSL_REAL x, VDSL_REAL y, VDSL_REAL z) {", "  vdsl_real r[1];", "  (void)scene;"]
    for v, lp in enumerate(lips):
        if lp is None:
            continue
        fn = f"vdsl_vol{v}_lip"
        out.append(render_point(fn, linearise([lp.node]), d, precision,
                                comment=f"{fn}: density {v} is 0 where s {'>=' if lp.sign > 0 else '<='} "
                                        f"{lp.t!r}; s is {lp.L!r}-Lipschitz",
                                grids=True, vector=False))
        neg = "-" if lp.sign < 0 else ""
        disp.append(f"  if (v == {v}) {{ {fn}_eval(x, y, z, r); return {neg}r[0]; }}")
    disp += ["  return 0;", "}"]
    return "\n".join(out + ["\n".join(disp)])


def _dispatch(fn: str, calls: list[tuple[str, str, list[str]]], returns_scalar: bool) -> str:
    """calls: per volume, (point function, its grid arguments, the declarations they need)."""
    sig = ("VDSL_INLINE VDSL_REAL vdsl_scene_density(VDSL_SCENE_DATA_T scene, int v, "
           "VDSL_REAL x, VDSL_REAL y, VDSL_REAL z) {" if returns_scalar else
           f"VDSL_INLINE void vdsl_scene_{fn}(VDSL_SCENE_DATA_T scene, int v, VDSL_REAL x, "
           "VDSL_REAL y, VDSL_REAL z, VDSL_REAL out[3]) {")
    lines = [sig, "  (void)scene; (void)v;"]
    if returns_scalar:
        lines.append("  vdsl_real r[1];")
    for i, (name, args, decls) in enumerate(calls):
        call = (f"{name}_eval(x, y, z, r{args}); return r[0];" if returns_scalar else
                f"{name}_eval(x, y, z, out{args}); return;")
        head = "" if len(calls) == 1 else f"if (v == {i}) "
        if decls:   # the grids' pointers into the scene buffer, scoped to this volume's call
            lines.append(f"  {head}{{")
            lines += [f"    {d}" for d in decls] + [f"    {call}", "  }"]
        elif head:
            lines.append(f"  {head}{{ {call} }}")
        else:
            lines.append(f"  {call}")
    lines.append("  return 0;" if returns_scalar else "  out[0] = out[1] = out[2] = 0;")
    lines.append("}")
    return "\n".join(lines)


def prelude(program, target: str = "c", precision: str = "float32") -> tuple[str, Effects]:
    """The scene prelude for target "c" or "opencl". An OpenCL prelude that reads grids needs
    the scene-data buffer of prelude_and_data."""
    text, eff, _ = _generate(program, target, precision, pack=False)
    return text, eff


def prelude_and_data(program, target: str = "c", precision: str = "float32"):
    """(prelude, effects, scene data): the scene data is the float32 buffer of the grids an
    OpenCL prelude reads (gridref.cl_pack) followed by the volumes' empty-space grids
    (scene/skipping.py; unless skipping is off for the program), to be passed as the marcher's
    scene-data argument; None where there is none. `prelude` alone has no skipping (its
    callers pass no scene data)."""
    return _generate(program, target, precision, pack=True)


def _generate(program, target: str, precision: str, pack: bool):
    vols, origin = frame_volumes(program)
    eff = derive(program, vols)
    d = DIALECTS[target]
    parts = [c_comment("Scene prelude generated by vdsl from " + program.filename)]  # any path: text.py
    if any(origin):
        parts.append("/* The scene functions take coordinates in the scene frame: world = frame + "
                     "VDSL_SCENE_ORIGIN (docs/stability.md, far coordinates) */")
    parts.append("#define VDSL_SCENE_ORIGIN_X %r\n#define VDSL_SCENE_ORIGIN_Y %r\n"
                 "#define VDSL_SCENE_ORIGIN_Z %r" % tuple(float(c) for c in origin))
    parts += switches(eff, precision)
    grids = skipping.scene_grids(program, vols, origin) if pack else None
    # Lipschitz skips (scene/lipschitz.py) inside the grids' runs, where they pay
    lips = lipschitz.scene_skips(program, vols, origin, grids) if pack else None
    if grids is not None and not any(g is not None for g in grids):
        grids = None
    if grids is not None or lips is not None:
        parts.append("#define VDSL_HAS_INTERVAL_HOOK 1")
    parts.append('#include "march.h"')
    entries = []
    for i, (dens, col, emi) in enumerate(vols):
        entries.append((f"vdsl_vol{i}_density", dens.comps))
        if eff.scatter:
            entries.append((f"vdsl_vol{i}_color", col.comps))
        if eff.emission:
            emi_comps = emi.comps if emi is not None else None
            entries.append((f"vdsl_vol{i}_emission", emi_comps))
    ssas = {fn: linearise(list(comps)) for fn, comps in entries if comps is not None}
    # grids as arguments (OpenCL): pointers into the packed scene buffer, at fixed offsets
    gids = [g for s in ssas.values() for g in grid_ids(s)] if d.grid_params else []
    offsets, _ = gridref.cl_layout(gids)
    if gids:
        parts.append(d.grid_header())   # grid_lookup.h: the payload is vdsl_grid_real
    parts.append(d.prelude(precision))
    parts.append(helpers_for(list(ssas.values()), d))

    def call(fn):
        ids = grid_ids(ssas[fn]) if fn in ssas and gids else []
        return (fn, "".join(", " + d.grid_args.format(g=g) for g in ids),
                [p for g in ids for p in gridref.cl_scene_pointers(g, offsets[g])])
    for fn, comps in entries:
        if comps is None:  # a volume without emission in a scene where another has some
            parts.append(f"VDSL_INLINE void {fn}_eval(vdsl_real x, vdsl_real y, vdsl_real z, vdsl_real *out) "
                         "{ (void)x; (void)y; (void)z; out[0] = out[1] = out[2] = 0; }")
        else:
            # grids: the scene functions pass them (OpenCL); C fields reach theirs otherwise.
            # Densities also get their W-lane form where the dialect has one (C): the marcher
            # evaluates several samples of a ray per call (_density_batch)
            parts.append(render_point(fn, ssas[fn], d, precision, comment=fn, grids=True,
                                      vector=fn.endswith("_density")))
    n = len(vols)
    parts.append(_dispatch("density", [call(f"vdsl_vol{i}_density") for i in range(n)], True))
    if d.vector is not None and d.vector.guard:
        parts.append(_density_batch(d.vector, [vectorisable(ssas[f"vdsl_vol{i}_density"], d.vector)
                                               for i in range(n)]))
    if eff.scatter:
        parts.append(_dispatch("color", [call(f"vdsl_vol{i}_color") for i in range(n)], False))
    if eff.emission:
        parts.append(_dispatch("emission", [call(f"vdsl_vol{i}_emission") for i in range(n)], False))
    if gids:
        parts.append(f"/* Scene data: {len(offsets)} grid(s) packed at these byte offsets (header, "
                     f"index, data): {offsets} */")
    data = gridref.cl_pack(gids) if pack and gids else None
    if grids is not None or lips is not None:
        woffs = [None] * n
        if grids is not None:
            # the skip grids after the stamped grids, at word offsets fixed here (runtime_c/skip.h)
            base = 0 if data is None else data.size
            woffs, words = skipping.pack(grids, base)
            data = words if data is None else np.concatenate([data, words])
            parts.append(f"/* Empty-space grids (scene/skipping.py) at scene-data words {woffs} */")
        if lips is not None:
            parts.append(_lipschitz_source(lips, d, precision))
        parts.append(skipping.hook_source(woffs, lips))
    return "\n".join(parts) + "\n", eff, data
