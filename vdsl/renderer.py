"""Rendering a program's scene: compile, (stamp,) build the DSMs, march, write.

`render(prog, backend=...)` returns an Image; `render_cli` is `vdslc render`. The scene's
kernels come from scene_codegen (only the effects the scene calls for), the marcher from
runtime_c/march.c (C, 2 threads over rows) or kernels/march.cl (OpenCL). With backend "llvm"
the fields are JIT-compiled by LLVM and the C marcher calls them through function pointers.
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from .errors import NOWHERE, VolRenderError
from .runtime import march as M
from .scene_codegen import lower_volumes, prelude

_scenes: dict[tuple, object] = {}


@dataclass
class Timings:
    phases: dict[str, float] = field(default_factory=dict)

    def add(self, name: str, seconds: float):
        self.phases[name] = self.phases.get(name, 0.0) + seconds

    def report(self) -> str:
        total = sum(self.phases.values())
        rows = [f"{k:<8} {v * 1e3:10.1f} ms" for k, v in self.phases.items()]
        return "\n".join(rows + [f"{'total':<8} {total * 1e3:10.1f} ms"])


def _error(prog, msg, span=None):
    return VolRenderError(msg, span or NOWHERE, prog.filename, prog.source)


def scene_objects(prog, width=None, height=None):
    """The marcher's camera, volumes, lights and settings for the program's scene."""
    c = prog.checked
    if not getattr(c, "volumes", None):
        raise _error(prog, "the script has no volume block: nothing to render")
    cam = c.camera
    if cam is None:
        raise _error(prog, "the script has no camera block: add e.g. "
                           "camera main { eye = (0, 0, 4); look_at = (0, 0, 0) }")
    r = c.render
    w = int(width or r.width)
    h = int(height or r.height)
    if w <= 0 or h <= 0:
        raise _error(prog, f"the image must have a positive size, got {w}x{h}", r.span)
    vols = []
    dens = lower_volumes(prog)
    from .bounds import infer_bounds
    for v, (d, _, _) in zip(c.volumes, dens):
        if v.bounds is not None:
            lo, hi = v.bounds.lo, v.bounds.hi
        else:
            b = infer_bounds(d.s)
            if b is None:
                raise _error(prog, f"volume {v.name}: its density has no finite bound that vdsl can "
                                   f"prove; give one with bounds = aabb(lo, hi)", v.span)
            lo, hi = b
        vols.append(M.Volume(lo, hi))
    lights = [M.Light(l.position, l.color, l.shadow.kind, l.shadow.voxel) for l in c.lights]
    phase = {"isotropic": ("isotropic",), "hg": ("hg", r.phase.g), "ff": ("ff", r.phase.mu, r.phase.n)}[r.phase.kind]
    camera = M.Camera(eye=cam.eye, look_at=cam.look_at, up=cam.up, fov=cam.fov,
                      aspect=cam.aspect if (width is None and height is None) else None,
                      near=cam.near, far=cam.far)
    settings = M.RenderSettings(width=w, height=h, step=r.step, kappa=r.kappa,
                                threshold=r.threshold, phase=phase,
                                frame=int(prog.params.get("frame", 0)))
    return camera, vols, lights, settings


def compile_scene(prog, backend: str = "c", precision: str = "float32", threads: int | None = None):
    """The compiled scene (cached per program, backend and precision) and its effects."""
    key = (prog.key, backend, precision)
    hit = _scenes.get(key)
    if hit is not None:
        return hit
    if backend == "c":
        from .backends.c import bind_grids
        text, eff = prelude(prog, "c", precision)
        scene = M.compile_scene(text, "c", threads=threads or os.cpu_count() or 2)
        bind_grids(scene.lib)
    elif backend == "opencl":
        text, eff = prelude(prog, "opencl", precision)
        scene = M.compile_scene(text, "opencl")
    elif backend == "llvm":
        from .scene_llvm import compile_llvm_scene
        scene, eff = compile_llvm_scene(prog, precision, threads or os.cpu_count() or 2)
    else:
        raise ValueError(f"unknown render backend {backend!r}; choose c, opencl or llvm")
    _scenes[key] = (scene, eff)
    return scene, eff


def render(prog, backend: str = "c", width: int | None = None, height: int | None = None,
           precision: str | None = None, threads: int | None = None, timings: Timings | None = None):
    timings = timings or Timings()
    precision = precision or prog.checked.render.precision or "float32"
    t0 = time.perf_counter()
    camera, vols, lights, settings = scene_objects(prog, width, height)
    scene, eff = compile_scene(prog, backend, precision, threads)
    timings.add("compile", time.perf_counter() - t0)
    data = getattr(scene, "scene_data", None)
    img = scene.render(camera, vols, lights, settings, scene_data=data, report=False)
    st = img.stats
    timings.add("dsm", st.dsm_seconds)
    timings.add("march", st.render_seconds)
    img.metadata.update({"vdsl.source": prog.filename, "vdsl.backend": backend,
                         "vdsl.precision": precision, "vdsl.kappa": str(settings.kappa),
                         "vdsl.step": str(settings.step)})
    img.nan_report = None
    if st.nan_count:
        img.nan_report = (f"{st.nan_count} density evaluations gave NaN and were read as 0; "
                          f"the first at {tuple(round(float(v), 6) for v in st.first_nan)}")
    img.timings = timings
    return img


def render_cli(args) -> int:
    from .program import load
    from .cli import _defines
    prog = load(args.file, **_defines(args.define))
    timings = Timings()
    img = render(prog, backend=args.backend, width=args.width, height=args.height,
                 threads=args.threads or None, timings=timings)
    t = time.perf_counter()
    img.write(args.output)
    if args.preview:
        img.write_png(args.preview)
    timings.add("write", time.perf_counter() - t)
    if img.nan_report:
        print(f"vdslc: warning: {img.nan_report}", file=sys.stderr)
    if args.stats:
        print(timings.report(), file=sys.stderr)
    return 0
