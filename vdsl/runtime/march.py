"""Driver for the ray marcher (runtime_c/march.c with dsm.c, kernels/march.cl) of a compiled scene.

A *scene prelude* (C text, see runtime_c/march.h) defines the effect switches and the scene
functions; `compile_scene(prelude, backend="c"|"opencl", origin=...)` builds it with the marcher
and returns a scene whose `render(...)` gives a `vdsl.formats.image.Image`. The objects are the
one scene model (vdsl/model/scene.py); volumes are their boxes.

    scene = compile_scene(prelude, backend="c")
    img = scene.render(Camera(eye=(0, 0, 4), look_at=(0, 0, 0), fov=math.radians(40)),
                       volumes=[AABB((-1, -1, -1), (1, 1, 1))],
                       lights=[Light((4, 6, 3), (10, 10, 10), shadow=Shadow("dsm", 0.05))],
                       settings=RenderSettings(width=64, height=48, step=0.01, kappa=8))
    img.rgba          # (H, W, 4) float32, premultiplied, alpha = 1 - T, row 0 = top
    img.stats         # RenderStats: nan_count, first_nan, nonfinite_count, samples, times

`origin` is the scene frame the prelude's fields take (vdsl/scene/frame.py); it travels as data
from the code that generated the prelude, and renders check that their settings agree with it.

The C backend renders row ranges from `threads` Python threads (ctypes releases the GIL); the
OpenCL backend runs one work-item per pixel on the device chosen by
vdsl.toolchain.opencl_device (VDSL_OPENCL_DEVICE overrides; PoCL's CPU device by default).

The tests reach the marcher's internals (ray-box, segments, phase functions, camera rays, DSM
lookups, the secondary march) through C hooks that only they compile:
tests/runtime/_march_helpers.py with runtime_c/tests/test_hooks.c.
"""
from __future__ import annotations

import ctypes
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from typing import Sequence

import numpy as np

from vdsl.core.errors import InternalError
from vdsl.core.resources import kernels_dir, runtime_dir
from vdsl.formats.image import Image, render_attributes
from vdsl.model.scene import Camera, Light, RenderSettings, shift_objects
from vdsl.model.values import AABB
from vdsl.runtime.abi import (CL_STATS, CL_STATS_WORDS, CONFIG_KERNEL, CONFIG_KEYS, CStats,
                              DSMFace, MarchWarning, RenderParams, RenderStats, c_library, make_params)
from vdsl.runtime.dsm import dsm_stats, dsm_faces, dsm_lights, dsm_store
from vdsl.toolchain.includes import inline_includes


# deep samples per pixel at most: the marcher's buffer holds W x H x deep_samples x 6 floats
MAX_DEEP_SAMPLES = 1024


def opencl_source(prelude: str) -> str:
    text = prelude + '\n#include "march.cl"\n'
    return inline_includes(text, [kernels_dir(), runtime_dir()]) + CONFIG_KERNEL


def _build_cl(ctx, source: str, options: list[str]):
    """Build an OpenCL program (binaries cached by pyopencl under vdsl's cache folder)."""
    import hashlib

    import pyopencl as cl
    from vdsl.toolchain.cbuild import cache_dir
    folder = cache_dir() / "opencl"
    folder.mkdir(parents=True, exist_ok=True)
    try:
        return cl.Program(ctx, source).build(options=options, cache_dir=str(folder))
    except cl.RuntimeError as exc:
        path = folder / f"failed-march-{hashlib.sha256(source.encode()).hexdigest()[:16]}.cl"
        path.write_text(source)
        raise InternalError(f"marcher OpenCL source failed to build; saved in {path}\n{exc}") from None


def get_cl_context():
    """The OpenCL context (vdsl.toolchain.opencl_device, shared with the OpenCL backend)."""
    from vdsl.toolchain.opencl_device import get_context
    return get_context()


def _report(stats: RenderStats):
    if stats.nan_count:
        warnings.warn(f"{stats.nan_count} density evaluations returned NaN (read as 0); first at "
                      f"{stats.first_nan}", MarchWarning, stacklevel=3)
    if stats.nonfinite_count:
        warnings.warn(f"{stats.nonfinite_count} colour values were NaN or Inf (replaced by 0)",
                      MarchWarning, stacklevel=3)


def _metadata(camera, volumes, lights, settings, backend, stats) -> tuple[dict, dict]:
    """The image's string metadata and typed attributes (formats.image.render_attributes:
    OpenEXR's worldToCamera, worldToNDC, ... and vdsl's camera, settings and lights)."""
    return ({"vdsl.backend": backend},
            render_attributes(camera, volumes, lights, settings, stats))


# ------------------------------------------------------------------------------------------
# scenes
# ------------------------------------------------------------------------------------------
class _Scene:
    backend = "?"
    config: dict
    origin = (0.0, 0.0, 0.0)   # the scene frame the prelude's fields take (compile_scene's origin)

    def check_frame(self, settings: RenderSettings):
        """The objects must be in the frame the scene was compiled for: a far scene's prelude
        takes frame coordinates, and world objects would render the wrong place silently."""
        if tuple(float(c) for c in settings.origin) != tuple(self.origin):
            raise ValueError(f"this scene was compiled in the frame at {self.origin}, but "
                             f"the render settings say "
                             f"{tuple(settings.origin)}: give RenderSettings(origin=...) and "
                             f"objects relative to it (vdsl.rendering.frame.scene_objects does)")
    keep_dsm = False     # True: keep the DSM store of the last render as last_dsm (copied back
                         # from the device for OpenCL); off, so cached scenes do not hold it

    def _check(self, volumes, lights):
        if len(volumes) != self.config["num_volumes"]:
            raise ValueError(f"scene compiled for {self.config['num_volumes']} volumes, "
                             f"got {len(volumes)}")
        if len(lights) != self.config["num_lights"]:
            raise ValueError(f"scene compiled for {self.config['num_lights']} lights, "
                             f"got {len(lights)}")

    def render(self, camera: Camera, volumes: Sequence[AABB], lights: Sequence[Light] = (),
               settings: RenderSettings | None = None, scene_data: np.ndarray | None = None,
               report: bool = True, progress=None, dsm_needed=None, deep: bool = False):
        """progress: None, or a callable(rows_done) called as bands of rows finish (C only).
        dsm_needed: None, or a callable(params) -> {light: bool block mask} of the DSM blocks
        a lookup can reach (see dsm_store; default: all blocks). deep: also return the deep
        samples (at most settings.deep_samples per pixel, docs/deep.md) as img.deep, a
        formats.deep.DeepImage (C marcher only: C and LLVM scenes)."""
        settings = settings or RenderSettings()
        self._check(volumes, lights)
        self.check_frame(settings)
        if deep and not isinstance(self, CScene):
            raise ValueError(f"deep output needs the C marcher (backends c and llvm); the "
                             f"{self.backend} backend writes flat images only")
        if deep and not (1 <= int(settings.deep_samples) <= MAX_DEEP_SAMPLES):
            raise ValueError(f"deep_samples must be in 1..{MAX_DEEP_SAMPLES}, got "
                             f"{settings.deep_samples}")
        params, ndsm = make_params(camera, volumes, lights, settings)
        needed = dsm_needed(params) if (dsm_needed and ndsm) else None
        if deep:
            rgba, stats, samples = self._render(params, ndsm, scene_data, progress, needed,
                                                deep_cap=int(settings.deep_samples))
        else:
            rgba, stats = self._render(params, ndsm, scene_data, progress, needed)
        stats.to_world(settings.origin)
        if report:
            _report(stats)
        if any(settings.origin):
            camera, volumes, lights = shift_objects(camera, volumes, lights, settings.origin)
        img = Image(rgba, *_metadata(camera, volumes, lights, settings, self.backend, stats))
        img.stats = stats
        if deep:
            from vdsl.formats.deep import DeepImage
            counts, data = samples
            img.deep = DeepImage.from_padded(counts, data, img.metadata, img.attributes)
        return img


class CScene(_Scene):
    """A scene compiled with the C marcher."""
    backend = "c"

    def __init__(self, prelude: str, name: str = "scene", threads: int = 2):
        self.lib = c_library(prelude, name=name)
        self.threads = max(1, int(threads))
        cfg = (ctypes.c_int32 * 16)()
        n = self.lib.vdsl_compiled_config(cfg)
        self.config = dict(zip(CONFIG_KEYS, cfg[:n]))

    @staticmethod
    def _data_ptr(scene_data):
        if scene_data is None:
            return None, None
        arr = np.ascontiguousarray(scene_data)
        return arr, arr.ctypes.data

    def _parallel(self, fn, n, chunks):
        bounds = np.linspace(0, n, chunks + 1).astype(np.int64)
        ranges = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
        stats = [CStats() for _ in ranges]
        if self.threads == 1 or len(ranges) <= 1:
            for (a, b), st in zip(ranges, stats):
                fn(a, b, st)
        else:
            with ThreadPoolExecutor(self.threads) as ex:
                list(ex.map(lambda ab_st: fn(ab_st[0][0], ab_st[0][1], ab_st[1]),
                            zip(ranges, stats)))
        return stats

    def build_dsm(self, params: RenderParams, scene_data=None, blocks: dict | None = None):
        """The DSM store of every DSM light (dsm_store: allocates `blocks`, sets the offsets in
        params) built by vdsl_dsm_build_face: per face, bands of texel rows on the threads.
        Returns (store, blocks allocated, [stats])."""
        store, nblocks = dsm_store(params, blocks)
        keep, ptr = self._data_ptr(scene_data)
        pp = ctypes.byref(params)
        out = []
        for l in dsm_lights(params):
            for f in dsm_faces(params, l):
                def one(a, b, st, f=f):
                    if self.lib.vdsl_dsm_build_face(pp, ptr, ctypes.byref(f), a, b,
                                                    store.ctypes.data, ctypes.byref(st)) != 0:
                        raise InternalError("vdsl_dsm_build_face failed")
                # bands of cell rows; each band also marches the ray row after its last cell
                out += self._parallel(one, f.nv - 1, min(f.nv - 1, 4 * self.threads))
        del keep
        return store, nblocks, out

    def march_rows(self, params, scene_data, dsm_ptr, y0: int, y1: int, out: np.ndarray,
                   progress=None, deep=None) -> list:
        """March rows [y0, y1) of the frame into `out` ((y1 - y0, W, 4) float32), on the
        scene's threads, in bands; progress(rows) after each band. Returns the bands' stats.
        deep: None, or (counts (y1 - y0, W) int32, samples (y1 - y0, W, cap, 6) float32) to
        fill with the deep samples (vdsl_render_rows_deep)."""
        keep, ptr = self._data_ptr(scene_data)
        W = params.width
        # vdsl_render_rows_ex writes pixel (x, y) at rgba + (y*W + x)*4: hand it the address
        # that puts row y0 at the start of `out` (only rows [y0, y1) are touched)
        base = out.ctypes.data - y0 * W * 4 * 4
        if deep is not None:
            counts, samples = deep
            cap = samples.shape[2]
            dbase = samples.ctypes.data - y0 * W * cap * 6 * 4
            cbase = counts.ctypes.data - y0 * W * 4
        pp = ctypes.byref(params)
        n = y1 - y0
        bands = min(n, (64 if progress else 8) * self.threads)
        bounds = np.linspace(y0, y1, bands + 1).astype(np.int64)
        ranges = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
        stats = [CStats() for _ in ranges]

        def one(i):
            a, b = ranges[i]
            if deep is None:
                self.lib.vdsl_render_rows_ex(pp, ptr, dsm_ptr, a, b, ctypes.c_void_p(base),
                                             ctypes.byref(stats[i]))
            else:
                self.lib.vdsl_render_rows_deep(pp, ptr, dsm_ptr, a, b, ctypes.c_void_p(base),
                                               ctypes.c_void_p(dbase), ctypes.c_void_p(cbase),
                                               cap, ctypes.byref(stats[i]))
            if progress:
                progress(b - a)
        if self.threads == 1 or len(ranges) <= 1:
            for i in range(len(ranges)):
                one(i)
        else:
            with ThreadPoolExecutor(self.threads) as ex:
                list(ex.map(one, range(len(ranges))))
        del keep
        return stats

    def _render(self, params, ndsm, scene_data, progress=None, needed=None, deep_cap=0):
        stats = RenderStats()
        t0 = time.perf_counter()
        dsm, dsm_ptr = None, None
        if ndsm:
            dsm, nblocks, sts = self.build_dsm(params, scene_data, needed)
            for st in sts:
                stats.merge(st)
                stats.dsm_samples += st.samples
            dsm_stats(stats, params, dsm, nblocks)
            dsm_ptr = dsm.ctypes.data
        if self.keep_dsm:                 # tests and measurements: the store just used
            self.last_dsm = dsm
        t1 = time.perf_counter()
        rgba = np.zeros((params.height, params.width, 4), dtype=np.float32)
        deep = None
        if deep_cap:
            deep = (np.zeros((params.height, params.width), np.int32),
                    np.zeros((params.height, params.width, deep_cap, 6), np.float32))
        for st in self.march_rows(params, scene_data, dsm_ptr, 0, params.height, rgba, progress,
                                  deep):
            stats.merge(st)
        stats.dsm_seconds, stats.render_seconds = t1 - t0, time.perf_counter() - t1
        return (rgba, stats) if deep is None else (rgba, stats, deep)


class CLScene(_Scene):
    """A scene compiled with the OpenCL marcher."""
    backend = "opencl"

    def __init__(self, prelude: str, context=None, options: Sequence[str] = (),
                 dsm_batched: bool = True):
        import pyopencl as cl
        self.dsm_batched = bool(dsm_batched)
        self.ctx = context or get_cl_context()
        self.queue = cl.CommandQueue(self.ctx)
        self.source = opencl_source(prelude)
        self.program = _build_cl(self.ctx, self.source, list(options))
        mf = cl.mem_flags
        out = np.zeros(16, dtype=np.int32)
        buf = cl.Buffer(self.ctx, mf.WRITE_ONLY, out.nbytes)
        self.program.vdsl_config_kernel(self.queue, (1,), None, buf)
        cl.enqueue_copy(self.queue, out, buf)
        self.config = dict(zip(CONFIG_KEYS, out[:len(CONFIG_KEYS)].tolist()))
        # zero parameters: light_shadow all NONE, so out[1] counts only the DSM lights the
        # prelude fixes (VDSL_LIGHT_SHADOW); more than the host's size, should the layouts differ
        zeros = np.zeros(2 * ctypes.sizeof(RenderParams), np.uint8)
        d_zero = cl.Buffer(self.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=zeros)
        self.program.vdsl_params_size_kernel(self.queue, (1,), None, d_zero, buf)
        cl.enqueue_copy(self.queue, out, buf)
        if out[0] != ctypes.sizeof(RenderParams):
            raise InternalError(f"vdsl_render_params layout mismatch: OpenCL {out[0]} bytes, "
                                f"host {ctypes.sizeof(RenderParams)}")
        self._render_k = self.program.vdsl_render_kernel
        # _advance_k takes the running integrals through one plane: the batched build's sum
        # kernel (after its list and density kernels) or the scalar advance kernel
        self._advance_k = (self.program.vdsl_dsm_sum_kernel if self.dsm_batched
                           else self.program.vdsl_dsm_advance_kernel)
        self._resample_k = self.program.vdsl_dsm_resample_kernel
        self._list_k = self.program.vdsl_dsm_list_kernel
        self._density_k = self.program.vdsl_dsm_density_kernel
        wg, dev = cl.kernel_work_group_info.WORK_GROUP_SIZE, self.queue.device
        limit = {k: k.get_work_group_info(wg, dev)
                 for k in (self._render_k, self._advance_k, self._resample_k, self._list_k,
                           self._density_k)}
        self.RENDER_LOCAL = self._fit(self.RENDER_LOCAL, limit[self._render_k])
        self.DSM_LOCAL = self._fit(self.DSM_LOCAL, min(limit[self._advance_k],
                                                       limit[self._resample_k],
                                                       limit[self._list_k]))
        self.DENSITY_LOCAL = min(self.DENSITY_LOCAL, limit[self._density_k])
        self.dsm_lights_compiled = int(out[1])
        self._build_kernels(d_zero, dsm=self.dsm_lights_compiled > 0)

    # PoCL builds a kernel's machine code at its first launch, once per work-group shape, and
    # picks the shape from the global size when none is given: every DSM face and every image
    # size cost another build, ~2 s each on a 2-core EPYC for the kernels that hold the
    # scene's density and interval code. So each kernel always runs at one shape (RENDER_LOCAL,
    # DSM_LOCAL), its global size padded to it (the items past the image, face or plane return
    # at once): one build per kernel and program (docs/performance.md, "OpenCL deep shadow
    # maps"). 64 items, 16 along x, suit PoCL (it runs a group's items as one loop) and GPUs.
    RENDER_LOCAL = DSM_LOCAL = (16, 4)
    # dsm_batched (the constructor's): the DSM build lists each plane's samples and evaluates
    # their densities in a kernel of their own, vectorised across work-items (kernels/march.cl,
    # "batched DSM build"); False: one scalar advance kernel per plane, the reference the tests
    # compare it with bit for bit
    DENSITY_LOCAL = 64          # the batched build's density kernel (1D)
    DSM_CAP = 32                # pieces listed per ray and plane at most (march.cl VDSL_DSM_CAP)
    DSM_SLOTS = 1 << 21         # list slots at most (~36 bytes each)

    @staticmethod
    def _fit(local: tuple[int, int], limit: int) -> tuple[int, int]:
        """`local`, halved (y first) until a device whose kernels allow `limit` items runs it."""
        x, y = local
        while x * y > limit and y > 1:
            y //= 2
        while x * y > limit and x > 1:
            x //= 2
        return x, y

    @staticmethod
    def _global(n0: int, n1: int, local: tuple[int, int]) -> tuple[int, int]:
        """The global size covering n0 x n1 items in whole work-groups of shape `local`."""
        return tuple(-(-int(n) // m) * m for n, m in zip((n0, n1), local))

    def _build_kernels(self, d_zero, dsm: bool):
        """Have the render kernel (and, for a scene with DSM lights, the DSM kernels) built
        now, while the scene compiles, as the C backend compiles march.c and dsm.c, rather
        than inside the first render's DSM and march times: one work-group of each at the
        launch shape _render uses, on zero parameters and an empty face (width = height =
        nu = nv = 0, zero DSM dims: every item returns before reading anything else)."""
        import pyopencl as cl
        mf = cl.mem_flags
        d_w = cl.Buffer(self.ctx, mf.READ_WRITE, 4 * CL_STATS_WORDS)
        z = np.int32(0)
        self._render_k(self.queue, self.RENDER_LOCAL, self.RENDER_LOCAL, d_zero, d_w, d_w, z,
                       d_w, d_w)
        if dsm:
            face = np.zeros(ctypes.sizeof(DSMFace), np.uint8)
            d_face = cl.Buffer(self.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=face)
            loc = self.DSM_LOCAL
            if self.dsm_batched:
                self._list_k(self.queue, loc, loc, d_zero, d_w, d_face, z, z, z, d_w, d_w, d_w,
                             d_w, d_w, z, d_w, d_w, d_w, d_w)
                self._advance_k(self.queue, loc, loc, d_zero, d_face, z, *([d_w] * 6), z,
                                *([d_w] * 5))
                # one group on no sample (n = 0: the kernel returns before any density, which
                # would read grids from the scene data this dummy buffer stands in for)
                n = self.DENSITY_LOCAL
                d_s = cl.Buffer(self.ctx, mf.READ_WRITE | mf.COPY_HOST_PTR,
                                hostbuf=np.zeros(3 * n, np.float64))
                self._density_k(self.queue, (n,), (n,), d_s, np.int32(0), np.int32(n), d_s,
                                d_s, d_s)
            else:
                self._advance_k(self.queue, loc, loc, d_zero, d_w, d_face, z, z, d_w, d_w)
            self._resample_k(self.queue, loc, loc, d_zero, d_face, z, z, d_w, d_w)
        self.queue.finish()

    def _dsm_face(self, params, l, fi, f, d_p, d_scene, d_faces, d_dsm, d_st):
        """Face fi of light l, one advance kernel per plane (every work-item marches its ray's
        piece, densities scalar)."""
        import pyopencl as cl
        mf = cl.mem_flags
        # the running integrals of the face's rays, from the light (0) plane by plane
        d_I = cl.Buffer(self.ctx, mf.READ_WRITE | mf.COPY_HOST_PTR,
                        hostbuf=np.zeros(f.nu * f.nv, np.float32))
        loc = self.DSM_LOCAL
        rays = self._global(f.nu, f.nv, loc)
        plane = self._global(params.dsm_dims[l][f.axis_b], params.dsm_dims[l][f.axis_c], loc)
        for q in range(f.nplanes):
            self._advance_k(self.queue, rays, loc, d_p, d_scene, d_faces, np.int32(fi),
                            np.int32(q), d_I, d_st)
            self._resample_k(self.queue, plane, loc, d_p, d_faces, np.int32(fi), np.int32(q),
                             d_I, d_dsm)

    def _dsm_face_cap(self, params, f) -> tuple[int, int]:
        """(pieces listed per ray and plane, list slots) for face f: a plane's piece of a ray
        is at most sqrt(3) voxels long, so ~sqrt(3) voxel / step lattice pieces plus its ends
        and events; a ray with more lists the rest in further rounds of the plane. Bounded by
        DSM_CAP and by DSM_SLOTS over the face's rays."""
        h = float(params.shadow_step if params.shadow_step > 0 else params.step)
        voxel = float(params.dsm_voxel[f.light])
        per = int(np.ceil(voxel * 3 ** 0.5 / h)) + 4 if h > 0 else self.DSM_CAP
        rays = f.nu * f.nv
        cap = max(1, min(per, self.DSM_CAP, self.DSM_SLOTS // max(rays, 1)))
        return cap, -(-rays * cap // self.DENSITY_LOCAL) * self.DENSITY_LOCAL   # whole groups

    def _dsm_face_batched(self, params, l, fi, f, d_p, d_scene, d_faces, d_dsm, d_st):
        """Face fi of light l, batched (kernels/march.cl, "batched DSM build"): per plane, the
        list kernel (each ray's pieces into one sample list), the listed samples' densities in
        one kernel whose work-items PoCL runs a vector lane each and the sum (advance) kernel,
        in rounds while some ray has more than `cap` pieces; then the resample."""
        import pyopencl as cl
        mf = cl.mem_flags
        rays_n = f.nu * f.nv
        cap, slots = self._dsm_face_cap(params, f)
        real = 8          # bytes of a list value: vdsl_real is float or double
        zi = np.zeros(rays_n, np.int32)
        d_I = cl.Buffer(self.ctx, mf.READ_WRITE | mf.COPY_HOST_PTR,
                        hostbuf=np.zeros(rays_n, np.float32))
        d_cnt, d_base, d_ovf, d_skip = (
            cl.Buffer(self.ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=zi) for _ in range(4))
        d_part = cl.Buffer(self.ctx, mf.READ_WRITE, real * rays_n)
        nvol = max(1, int(self.config.get("num_volumes", 1)))
        d_xyz = cl.Buffer(self.ctx, mf.READ_WRITE, 3 * real * slots)
        d_len = cl.Buffer(self.ctx, mf.READ_WRITE, real * slots)
        d_raw = cl.Buffer(self.ctx, mf.READ_WRITE, real * slots * nvol)
        d_mask = cl.Buffer(self.ctx, mf.READ_WRITE, 4 * slots)
        count = np.zeros(2, np.int32)           # [slots taken, some ray has more pieces]
        d_count = cl.Buffer(self.ctx, mf.READ_WRITE, count.nbytes)
        loc, dl = self.DSM_LOCAL, self.DENSITY_LOCAL
        rays = self._global(f.nu, f.nv, loc)
        plane = self._global(params.dsm_dims[l][f.axis_b], params.dsm_dims[l][f.axis_c], loc)
        zero = np.zeros(2, np.int32)
        fi_, cap_, slots_ = np.int32(fi), np.int32(cap), np.int32(slots)
        for q in range(f.nplanes):
            more, rnd = True, 0
            while more:             # one round, unless some ray has more than cap pieces
                cl.enqueue_copy(self.queue, d_count, zero, is_blocking=False)
                self._list_k(self.queue, rays, loc, d_p, d_scene, d_faces, fi_, np.int32(q),
                             np.int32(rnd), d_I, d_cnt, d_base, d_ovf, d_skip, cap_, d_xyz,
                             d_len, d_mask, d_count)
                cl.enqueue_copy(self.queue, count, d_count)     # blocking: the density launch
                n, more = int(count[0]), bool(count[1])
                if n > 0:
                    self._density_k(self.queue, (-(-n // dl) * dl,), (dl,), d_scene,
                                    np.int32(n), slots_, d_xyz, d_mask, d_raw)
                self._advance_k(self.queue, rays, loc, d_p, d_faces, fi_, d_I, d_part, d_cnt,
                                d_base, d_ovf, d_skip, slots_, d_xyz, d_len, d_mask, d_raw, d_st)
                rnd += 1
            self.dsm_rounds += rnd
            self._resample_k(self.queue, plane, loc, d_p, d_faces, fi_, np.int32(q), d_I, d_dsm)

    def _scene_buffer(self, scene_data):
        """The device copy of scene_data. The scene's own packed grids (`self.scene_data`, set
        read-only by renderer.compile_scene) are uploaded once and kept; any other array may
        change between renders (even a read-only view of a writeable one), so it is copied
        each time."""
        import pyopencl as cl
        mf = cl.mem_flags
        kept = getattr(self, "_scene_kept", None)
        if kept is not None and kept[0] is scene_data:
            return kept[1]
        data = (np.ascontiguousarray(scene_data) if scene_data is not None
                else np.zeros(1, np.float32))
        buf = cl.Buffer(self.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=data)
        if scene_data is not None and scene_data is getattr(self, "scene_data", None):
            self._scene_kept = (scene_data, buf)
        return buf

    def _render(self, params, ndsm, scene_data, progress=None, needed=None):
        import pyopencl as cl
        mf = cl.mem_flags
        stats = RenderStats()
        t0 = time.perf_counter()
        store, nblocks = dsm_store(params, needed) if ndsm else (np.zeros(1, np.float32), 0)
        pbytes = np.frombuffer(bytes(params), dtype=np.uint8)   # after dsm_store's offsets
        d_p = cl.Buffer(self.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=pbytes)
        d_scene = self._scene_buffer(scene_data)
        st = np.zeros(CL_STATS_WORDS, dtype=np.int32)
        d_st = cl.Buffer(self.ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=st)
        d_dsm = cl.Buffer(self.ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=store)
        self.dsm_rounds = 0     # batched build: list/density/sum rounds (= planes, or more)
        for l in dsm_lights(params) if ndsm else ():
            faces = dsm_faces(params, l)
            if not faces:
                continue
            fbytes = np.frombuffer(b"".join(bytes(f) for f in faces), dtype=np.uint8)
            d_faces = cl.Buffer(self.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=fbytes)
            for fi, f in enumerate(faces):
                build = self._dsm_face_batched if self.dsm_batched else self._dsm_face
                build(params, l, fi, f, d_p, d_scene, d_faces, d_dsm, d_st)
        self.queue.finish()
        if ndsm:
            dsm_stats(stats, params, store, nblocks)
            if self.keep_dsm:           # tests compare the C and OpenCL stores
                self.last_dsm = np.empty_like(store)
                cl.enqueue_copy(self.queue, self.last_dsm, d_dsm)
        t1 = time.perf_counter()
        rgba = np.empty((params.height, params.width, 4), dtype=np.float32)
        d_out = cl.Buffer(self.ctx, mf.WRITE_ONLY, rgba.nbytes)
        self._render_k(self.queue, self._global(params.width, params.height, self.RENDER_LOCAL),
                       self.RENDER_LOCAL, d_p, d_scene, d_dsm, np.int32(1 if ndsm else 0),
                       d_out, d_st)
        cl.enqueue_copy(self.queue, rgba, d_out)
        cl.enqueue_copy(self.queue, st, d_st)
        self.queue.finish()
        t2 = time.perf_counter()
        stats.nan_count = int(st[CL_STATS["nan_count"]])
        if st[CL_STATS["have_first"]]:
            i = CL_STATS["first_nan"]
            stats.first_nan = tuple(float(x) for x in st[i:i + 3].view(np.float32))
        stats.nonfinite_count = int(st[CL_STATS["nonfinite_count"]])
        stats.dsm_seconds, stats.render_seconds = t1 - t0, t2 - t1
        return rgba, stats


def compile_scene(prelude: str, backend: str = "c", origin=(0.0, 0.0, 0.0), **kw) -> _Scene:
    """Compile a scene prelude with the marcher: backend "c" (kw: name, threads) or
    "opencl" (kw: context, options, dsm_batched). `origin`: the scene frame the prelude's
    fields were generated in (vdsl/scene/frame.py), given by whoever generated them."""
    if backend == "c":
        scene = CScene(prelude, **kw)
    elif backend == "opencl":
        scene = CLScene(prelude, **kw)
    else:
        raise ValueError(f"unknown marcher backend {backend!r} (c | opencl)")
    scene.origin = tuple(float(c) for c in origin)
    return scene

