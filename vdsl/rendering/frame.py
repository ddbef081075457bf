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
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from vdsl.core.errors import NOWHERE, VolRenderError
from vdsl.model.values import AABB
from vdsl.runtime import march as M
from vdsl.runtime.abi import DSM_BLOCK, RenderStats, make_params
from vdsl.runtime.dsm import dsm_block_dims, dsm_lights, dsm_stats
from vdsl.scene.frame import frame_volumes, objects_to_frame, scene_origin
from vdsl.scene.prelude import prelude_and_data
from vdsl.scene.volumes import volume_boxes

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
    w = int(width if width is not None else r.width)
    h = int(height if height is not None else r.height)
    if w <= 0 or h <= 0:
        raise _error(prog, f"the image must have a positive size, got {w}x{h}", r.span)
    vols = []
    for v, b in zip(c.volumes, volume_boxes(prog)):
        if b is None:
            raise _error(prog, f"volume {v.name}: its density has no finite bound that vdsl can "
                               f"prove; give one with bounds = aabb(lo, hi)", v.span)
        vols.append(AABB(*b))
    lights = list(c.lights)
    # the checker's camera and settings are the model the marcher reads; a size given here
    # overrides the script's, and then the aspect follows the new size
    camera = cam if (width is None and height is None) else replace(cam, aspect=None)
    settings = replace(r, width=w, height=h, frame=int(prog.params.get("frame", 0)))
    # the marcher works in the scene frame, like the prelude's fields (vdsl/scene/frame.py)
    camera, vols, lights, settings = objects_to_frame(camera, vols, lights, settings, scene_origin(prog))
    return camera, vols, lights, settings


def frame_attributes(prog, width=None, height=None) -> dict:
    """The typed EXR attributes of the program's frame (formats.image.render_attributes: the
    camera and lights in world space, as a whole render writes them), for an image that is put
    together from parts (tiles: vdsl/rendering/sequence.py)."""
    from vdsl.formats.image import render_attributes
    from vdsl.model.scene import shift_objects
    camera, vols, lights, settings = scene_objects(prog, width, height)
    if any(settings.origin):
        camera, vols, lights = shift_objects(camera, vols, lights, settings.origin)
    return render_attributes(camera, vols, lights, settings)


def compile_scene(prog, backend: str = "c", precision: str = "float32", threads: int | None = None):
    """The compiled scene (cached per program, backend and precision) and its effects."""
    key = (prog.key, backend, precision)
    hit = _scenes.get(key)
    if hit is not None:
        return hit
    if backend == "c":
        from vdsl.backends.c import bind_grids
        text, eff, data = prelude_and_data(prog, "c", precision)   # data: the skip grids
        scene = M.compile_scene(text, "c", origin=scene_origin(prog),
                                threads=threads or os.cpu_count() or 2)
        bind_grids(scene.lib)
        if data is not None:
            data.flags.writeable = False
            scene.scene_data = data
    elif backend == "opencl":
        # the marcher's kernels pass one scene-data buffer: the grids the fields read, packed
        text, eff, data = prelude_and_data(prog, "opencl", precision)
        scene = M.compile_scene(text, "opencl", origin=scene_origin(prog))
        if data is not None:
            data.flags.writeable = False   # fixed: CLScene keeps its device copy across renders
            scene.scene_data = data
    elif backend == "llvm":
        from vdsl.scene.llvm_scene import compile_llvm_scene
        scene, eff = compile_llvm_scene(prog, precision, threads or os.cpu_count() or 2)
    else:
        raise ValueError(f"unknown render backend {backend!r}; choose c, opencl or llvm")
    _scenes[key] = (scene, eff)
    return scene, eff


def dsm_blocks_needed(prog, vols, params) -> dict:
    """Per DSM light, the 8³-vertex blocks a lookup can reach, as a bool mask [bi, bj, bk]
    (march.dsm_store allocates only those): blocks where interval analysis of some volume's
    density (inside its box, over the cells touching the block's vertices) allows a positive
    value, dilated by one block. A DSM is looked up only at samples with positive density and
    trilinear lookups there read the vertices of the sample's cell, so the other blocks are
    never read (unallocated blocks read 0). Samples whose own density is 0 but whose step's
    mean is not (linear and sampled transmittance) lie within half a step of positive density:
    the interval test's box is widened by that, whatever the step (a review found a step of
    0.9 against a 0.02 voxel reading unallocated blocks when only the one-block dilation
    covered them)."""
    import itertools

    from vdsl.ir.evaluate import interval
    dens = [d.s for d, _, _ in frame_volumes(prog)[0]]   # vols and params are in the frame
    B = DSM_BLOCK
    out = {}
    for l in dsm_lights(params):
        lo = np.array(params.dsm_lo[l][:3], float)
        h = float(params.dsm_voxel[l])
        nb = dsm_block_dims(params, l)
        b = np.stack(np.meshgrid(*[np.arange(n) for n in nb], indexing="ij"), -1).reshape(-1, 3)
        # linear and sampled transmittance light a step's midpoint when the step's mean is
        # positive, up to half a step from the positive density: widen the test by that
        pad = h + 0.5 * float(params.step)
        blo = lo + b * B * h - pad
        bhi = lo + (b * B + B - 1) * h + pad
        keep = np.zeros(len(b), bool)
        for node, v in zip(dens, vols):
            vlo, vhi = np.maximum(blo, v.lo), np.minimum(bhi, v.hi)
            overlap = np.all(vlo <= vhi, axis=1)
            if not overlap.any():
                continue
            (_, ihi), = interval([node], vlo[overlap], vhi[overlap])
            keep[np.flatnonzero(overlap)[ihi > 0]] = True
        grid = keep.reshape(nb)
        dil = grid.copy()
        for d in itertools.product((-1, 0, 1), repeat=3):
            dil |= np.roll(grid, d, axis=(0, 1, 2)) & _inside_after_roll(grid.shape, d)
        out[l] = dil
    return out


def _inside_after_roll(shape, d):
    """Mask of cells whose value np.roll(…, d) brought from inside (no wrap-around)."""
    m = np.ones(shape, bool)
    for axis, s in enumerate(d):
        idx = [slice(None)] * 3
        if s > 0:
            idx[axis] = slice(0, s)
            m[tuple(idx)] = False
        elif s < 0:
            idx[axis] = slice(s, None)
            m[tuple(idx)] = False
    return m


class _progress_bar:
    """A tqdm bar of rows on stderr while marching, only when stderr is a terminal (or asked)."""

    def __init__(self, rows: int, enabled: bool | None):
        self.rows, self.bar = rows, None
        self.enabled = sys.stderr.isatty() if enabled is None else enabled

    def __enter__(self):
        if not self.enabled:
            return None
        from tqdm import tqdm
        self.bar = tqdm(total=self.rows, unit="row", desc="march", file=sys.stderr, leave=False)
        import threading
        lock = threading.Lock()

        def update(n):
            with lock:
                self.bar.update(n)
        return update

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()
        return False


def render(prog, backend: str = "c", width: int | None = None, height: int | None = None,
           precision: str | None = None, threads: int | None = None, timings: Timings | None = None,
           progress: bool | None = None, quality: str | None = None, deep: bool = False):
    """The program's scene rendered: an Image. deep: also img.deep, the deep samples
    (formats.deep.DeepImage, at most the script's deep_samples per pixel; backends c and
    llvm, whose marcher is runtime_c/march.c)."""
    if deep and backend == "opencl":
        raise ValueError("deep output needs the c or llvm backend: the OpenCL marcher writes "
                         "flat images only")
    if quality is not None:
        from vdsl.scene.quality import apply_quality
        prog = apply_quality(prog, quality)   # a new Program (and cache key) with the preset's settings
    timings = timings or Timings()
    precision = precision or prog.checked.render.precision or "float32"
    from vdsl.scene.stamping import STAMP_SECONDS
    t0, s0 = time.perf_counter(), STAMP_SECONDS[0]
    camera, vols, lights, settings = scene_objects(prog, width, height)
    scene, eff = compile_scene(prog, backend, precision, threads)
    stamped = STAMP_SECONDS[0] - s0     # stamping happens while the scene's fields are lowered
    timings.add("compile", time.perf_counter() - t0 - stamped)
    timings.add("stamp", stamped)
    data = getattr(scene, "scene_data", None)
    with _progress_bar(settings.height, progress) as bar:
        img = scene.render(camera, vols, lights, settings, scene_data=data, report=False,
                           progress=bar, dsm_needed=lambda p: dsm_blocks_needed(prog, vols, p),
                           deep=deep)
    st = img.stats
    timings.add("dsm", st.dsm_seconds)
    timings.add("march", st.render_seconds)
    img.metadata.update({"vdsl.source": prog.filename, "vdsl.backend": backend,
                         "vdsl.precision": precision, "vdsl.kappa": str(settings.kappa),
                         "vdsl.step": str(settings.step), "vdsl.quality": quality or "script"})
    if os.path.isfile(prog.filename):
        # a typed path: written relative to the EXR's folder (formats/image.py)
        img.attributes["vdsl.source"] = Path(prog.filename)
    if deep:
        img.deep.metadata.update(img.metadata)
        img.deep.attributes.update(img.attributes)
    img.nan_report = None
    if st.nan_count:
        img.nan_report = (f"{st.nan_count} density evaluations gave NaN and were read as 0; "
                          f"the first at {tuple(round(float(v), 6) for v in st.first_nan)}")
    img.timings = timings
    return img


# ------------------------------------------------------------------------------------------
# parts of a frame (for tiles: vdsl/rendering/sequence.py)
# ------------------------------------------------------------------------------------------
def render_region(prog, y0: int, y1: int, x0: int = 0, x1: int | None = None,
                  backend: str = "c", width: int | None = None, height: int | None = None,
                  precision: str | None = None, threads: int | None = None, quality: str | None = None):
    """Render the rectangle rows [y0, y1) x columns [x0, x1) of the frame `render(prog, ...)`
    would give, as an Image of shape (y1 - y0, x1 - x0, 4).

    The pixels are bit for bit those of the whole-frame render: the same parameters (image
    size, camera, jitter key = pixel index in the whole image, frame and seed) reach the
    marcher, and the DSMs are rebuilt from the same parameters (a vertex's value depends only
    on the light's face lattices, not on how the build is split into bands or threads). The C
    marcher renders whole rows (vdsl_render_rows_ex), so a rectangle renders its rows and
    keeps its columns; the OpenCL scene renders the whole frame and crops."""
    if quality is not None:
        from vdsl.scene.quality import apply_quality
        prog = apply_quality(prog, quality)
    precision = precision or prog.checked.render.precision or "float32"
    camera, vols, lights, settings = scene_objects(prog, width, height)
    W, H = settings.width, settings.height
    x1 = W if x1 is None else int(x1)
    y0, y1, x0 = int(y0), int(y1), int(x0)
    if not (0 <= y0 < y1 <= H and 0 <= x0 < x1 <= W):
        raise ValueError(f"region rows [{y0}, {y1}) x columns [{x0}, {x1}) is not inside the "
                         f"{W}x{H} image")
    scene, eff = compile_scene(prog, backend, precision, threads)
    data = getattr(scene, "scene_data", None)
    if not isinstance(scene, M.CScene):
        img = scene.render(camera, vols, lights, settings, scene_data=data, report=False,
                           dsm_needed=lambda p: dsm_blocks_needed(prog, vols, p))
        rgba = img.rgba[y0:y1, x0:x1]
        stats = img.stats
    else:
        rgba, stats = _c_rows(scene, camera, vols, lights, settings, data, y0, y1, threads,
                              dsm_needed=lambda p: dsm_blocks_needed(prog, vols, p))
        rgba = rgba[:, x0:x1]
    from vdsl.formats.image import Image
    out = Image(np.ascontiguousarray(rgba),
                {"vdsl.source": prog.filename, "vdsl.backend": backend,
                 "vdsl.precision": precision, "vdsl.region": f"{y0}:{y1},{x0}:{x1}"})
    out.stats = stats
    return out


_dsms: "OrderedDict[tuple, tuple]" = OrderedDict()   # DSMs of the last regions' frames
_DSM_KEEP = 4


def _c_rows(scene, camera, vols, lights, settings, data, y0, y1, threads, dsm_needed=None):
    """Rows [y0, y1) of the C marcher's image: (y1 - y0, W, 4) float32, and RenderStats.
    dsm_needed: callable(params) -> DSM block masks (dsm_blocks_needed), or None for all."""
    scene._check(vols, lights)
    scene.check_frame(settings)
    params, ndsm = make_params(camera, vols, lights, settings)
    stats = RenderStats()
    t0 = time.perf_counter()
    dsm_ptr = None
    if ndsm:
        # the tiles of one frame share its DSMs: keep the last few built in this process
        # (keyed before dsm_store sets the offsets; those follow from the same inputs)
        key = (id(scene), bytes(params), None if data is None else hash(np.asarray(data).tobytes()))
        hit = _dsms.get(key)
        if hit is not None:
            _dsms.move_to_end(key)
            dsm, offsets, nblocks = hit[0], hit[2], hit[3]
            params.dsm_offset[:], params.dsm_data[:] = offsets
        else:
            blocks = dsm_needed(params) if dsm_needed else None
            dsm, nblocks, sts = scene.build_dsm(params, data, blocks)
            for st in sts:
                stats.merge(st)
                stats.dsm_samples += st.samples
            _dsms[key] = (dsm, scene, (list(params.dsm_offset), list(params.dsm_data)), nblocks)
            while len(_dsms) > _DSM_KEEP:   # the scene is kept so that id(scene) stays unique
                _dsms.popitem(last=False)
        dsm_ptr = dsm.ctypes.data
        dsm_stats(stats, params, dsm, nblocks)
    t1 = time.perf_counter()
    rows = np.zeros((y1 - y0, params.width, 4), dtype=np.float32)
    cst = scene.march_rows(params, data, dsm_ptr, y0, y1, rows)
    for st in cst:
        stats.merge(st)
    stats.dsm_seconds, stats.render_seconds = t1 - t0, time.perf_counter() - t1
    stats.to_world(settings.origin)
    return rows, stats
