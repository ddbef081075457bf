"""Driver for the ray marcher (runtime_c/march.c, kernels/march.cl) of a compiled scene.

A *scene prelude* (C text, see runtime_c/march.h) defines the effect switches and the scene
functions; `compile_scene(prelude, backend="c"|"opencl")` builds it with the marcher and returns
a scene whose `render(...)` gives a `vdsl.formats.image.Image`.

    scene = compile_scene(prelude, backend="c")
    img = scene.render(Camera(eye=(0, 0, 4), look_at=(0, 0, 0), fov=math.radians(40)),
                       volumes=[Volume((-1, -1, -1), (1, 1, 1))],
                       lights=[Light((4, 6, 3), (10, 10, 10), shadow="dsm", dsm_voxel=0.05)],
                       settings=RenderSettings(width=64, height=48, step=0.01, kappa=8))
    img.rgba          # (H, W, 4) float32, premultiplied, alpha = 1 - T, row 0 = top
    img.stats         # RenderStats: nan_count, first_nan, nonfinite_count, samples, times

The C backend renders row ranges from `threads` Python threads (ctypes releases the GIL); the
OpenCL backend runs one work-item per pixel on the device chosen by
vdsl.toolchain.opencl_device (VDSL_OPENCL_DEVICE overrides; PoCL's CPU device by default).
"""
from __future__ import annotations

import ctypes
import math
import re
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from vdsl.toolchain.cbuild import load_library
from vdsl.core.errors import InternalError
from vdsl.core.resources import kernels_dir, runtime_dir

MAX_LIGHTS = 16
MAX_VOLUMES = 16
PARAMS_MAGIC = 0x7644534D
SHADOW = {"none": 0, "march": 1, "dsm": 2}
PHASE = {"isotropic": 0, "hg": 1, "ff": 2}
TRANSMITTANCE = {"constant": 0, "linear": 1, "sampled": 2}

_f4 = ctypes.c_float * 4


class RenderParams(ctypes.Structure):
    """Mirror of vdsl_render_params (runtime_c/march.h); the layout is checked at load."""
    _fields_ = [
        ("magic", ctypes.c_uint32), ("size", ctypes.c_uint32),
        ("width", ctypes.c_int32), ("height", ctypes.c_int32),
        ("eye", _f4), ("dir", _f4), ("up", _f4),
        ("fov", ctypes.c_float), ("aspect", ctypes.c_float),
        ("t_near", ctypes.c_float), ("t_far", ctypes.c_float),
        ("step", ctypes.c_float), ("shadow_step", ctypes.c_float),
        ("kappa", ctypes.c_float), ("threshold", ctypes.c_float),
        ("phase", ctypes.c_int32), ("phase_g", ctypes.c_float),
        ("phase_mu", ctypes.c_float), ("phase_n", ctypes.c_float),
        ("num_volumes", ctypes.c_int32), ("num_lights", ctypes.c_int32),
        ("seed", ctypes.c_uint32), ("frame", ctypes.c_uint32),
        ("vol_lo", _f4 * MAX_VOLUMES), ("vol_hi", _f4 * MAX_VOLUMES),
        ("light_pos", _f4 * MAX_LIGHTS), ("light_color", _f4 * MAX_LIGHTS),
        ("light_shadow", ctypes.c_int32 * MAX_LIGHTS),
        ("dsm_lo", _f4 * MAX_LIGHTS), ("dsm_voxel", ctypes.c_float * MAX_LIGHTS),
        ("dsm_dims", (ctypes.c_int32 * 4) * MAX_LIGHTS),
        ("dsm_offset", ctypes.c_uint32 * MAX_LIGHTS), ("dsm_data", ctypes.c_uint32 * MAX_LIGHTS),
        ("cam_n", _f4), ("cam_u", _f4), ("cam_v", _f4),
        ("tan_u", ctypes.c_float), ("tan_v", ctypes.c_float), ("tau_max", ctypes.c_float),
        ("ff_nu", ctypes.c_float), ("ff_k", ctypes.c_float), ("ff_c2", ctypes.c_float),
        ("ff_b2", ctypes.c_float), ("ff_b3", ctypes.c_float),
        ("pad", ctypes.c_int32 * 3),
    ]


DSM_BLOCK = 8                    # DSM blocks: 8^3 vertices (VDSL_DSM_B)


class DSMFace(ctypes.Structure):
    """Mirror of vdsl_dsm_face (runtime_c/march.h): one cube face of a light's DSM build."""
    _fields_ = [(n, ctypes.c_int32) for n in ("light", "id", "axis", "sign", "axis_b", "axis_c",
                                              "nu", "nv", "k_first", "k_last", "nplanes")] + \
               [(n, ctypes.c_float) for n in ("u0", "du", "v0", "dv")] + [("pad", ctypes.c_int32)]


class _CStats(ctypes.Structure):
    _fields_ = [("nan_count", ctypes.c_int64), ("nonfinite_count", ctypes.c_int64),
                ("samples", ctypes.c_int64), ("first_nan", _f4)]


@dataclass
class RenderStats:
    nan_count: int = 0                 # density evaluations that returned NaN (read as 0)
    first_nan: tuple | None = None     # (x, y, z) of the first NaN density found
    nonfinite_count: int = 0           # colour values / outputs replaced because NaN or Inf
    samples: int = 0                   # density samples (C backend only)
    dsm_seconds: float = 0.0
    render_seconds: float = 0.0
    dsm_samples: int = 0               # density samples of the DSM build (included in samples)
    dsm_blocks: int = 0                # DSM blocks allocated (all DSM lights)
    dsm_bytes: int = 0                 # bytes of the block-sparse DSM store
    dsm_dense_bytes: int = 0           # bytes a dense vertex array would take

    def merge(self, s: _CStats):
        self.nan_count += s.nan_count
        self.nonfinite_count += s.nonfinite_count
        self.samples += s.samples
        if self.first_nan is None and s.first_nan[3] != 0.0:
            self.first_nan = (s.first_nan[0], s.first_nan[1], s.first_nan[2])

    def to_world(self, origin):
        """Positions the marcher reported in the scene frame (RenderSettings.origin) made world."""
        if self.first_nan is not None and any(origin):
            self.first_nan = tuple(float(a) + float(c) for a, c in zip(self.first_nan, origin))


class MarchWarning(UserWarning):
    """A render met NaN densities or non-finite colours (reported once per render)."""


# ------------------------------------------------------------------------------------------
# scene description
# ------------------------------------------------------------------------------------------
@dataclass
class Camera:
    """Pinhole camera (seed 3.4).  Give `look_at` or `direction`.  fov: horizontal, radians.
    aspect: horizontal/vertical extent of the image plane (None: width/height).  near/far:
    march range as distance along each pixel ray."""
    eye: Sequence[float] = (0.0, 0.0, 0.0)
    look_at: Sequence[float] | None = None
    direction: Sequence[float] | None = None
    up: Sequence[float] = (0.0, 1.0, 0.0)
    fov: float = math.radians(40.0)
    aspect: float | None = None
    near: float = 0.0
    far: float = 1e30


@dataclass
class Volume:
    """A volume's AABB (its density is zero outside)."""
    lo: Sequence[float]
    hi: Sequence[float]


@dataclass
class Light:
    """Point light; colour c^L (no distance fall-off, seed eq. 3.4).  shadow: "march" (secondary
    march, eq. 3.5), "dsm" (deep shadow map, eqs. 3.29-3.30, block-sparse vertex grid of voxel `dsm_voxel`),
    or "none"."""
    position: Sequence[float]
    color: Sequence[float] = (1.0, 1.0, 1.0)
    shadow: str = "march"
    dsm_voxel: float | None = None


@dataclass
class RenderSettings:
    width: int = 64
    height: int = 64
    step: float = 0.01
    kappa: float = 1.0
    threshold: float = 1e-4          # early termination when T < threshold
    shadow_step: float | None = None  # None: step
    phase: tuple = ("isotropic",)    # ("isotropic",) | ("hg", g) | ("ff", mu, n) (runtime values)
    seed: int = 0
    frame: int = 0
    # the scene frame (vdsl/scene/frame.py): camera, volumes and lights are given relative to
    # this world point, and the scene functions take frame coordinates; what the render
    # reports (first NaN location, image metadata) is made world again
    origin: tuple = (0.0, 0.0, 0.0)


def _plus(p, c, sign):
    return tuple(float(a) + sign * float(b) for a, b in zip(p, c))


def shift_objects(camera, volumes, lights, by, sign: float = 1.0):
    """Camera, volumes and lights moved by sign * by, in float64 (the marcher reads float32:
    a far scene minus its frame origin is exact to that)."""
    cam = replace(camera, eye=_plus(camera.eye, by, sign),
                  look_at=None if camera.look_at is None else _plus(camera.look_at, by, sign))
    vols = [replace(v, lo=_plus(v.lo, by, sign), hi=_plus(v.hi, by, sign)) for v in volumes]
    lights = [replace(l, position=_plus(l.position, by, sign)) for l in lights]
    return cam, vols, lights


# ------------------------------------------------------------------------------------------
# building
# ------------------------------------------------------------------------------------------
_DUMMY_PRELUDE = """
#define VDSL_NUM_VOLUMES 1
#define VDSL_NUM_LIGHTS 0
#include "march.h"
VDSL_INLINE VDSL_REAL vdsl_scene_density(VDSL_SCENE_DATA_T s, int v, VDSL_REAL x, VDSL_REAL y,
                                         VDSL_REAL z) { (void)s; (void)v; (void)x; (void)y; (void)z; return 0; }
"""

_CONFIG_FN = """
int32_t vdsl_compiled_config(int32_t *out) {
    out[0] = VDSL_NUM_VOLUMES; out[1] = VDSL_NUM_LIGHTS; out[2] = VDSL_HAS_EMISSION;
    out[3] = VDSL_HAS_SCATTER; out[4] = VDSL_PHASE; out[5] = VDSL_TRANSMITTANCE;
    out[6] = VDSL_TRANSMITTANCE_SAMPLES; out[7] = VDSL_JITTER; out[8] = (int32_t)sizeof(VDSL_REAL);
    return 9;
}
"""

_CONFIG_KERNEL = """
__kernel void vdsl_config_kernel(__global int *out) {
    out[0] = VDSL_NUM_VOLUMES; out[1] = VDSL_NUM_LIGHTS; out[2] = VDSL_HAS_EMISSION;
    out[3] = VDSL_HAS_SCATTER; out[4] = VDSL_PHASE; out[5] = VDSL_TRANSMITTANCE;
    out[6] = VDSL_TRANSMITTANCE_SAMPLES; out[7] = VDSL_JITTER; out[8] = (int)sizeof(VDSL_REAL);
}
"""
_CONFIG_KEYS = ("num_volumes", "num_lights", "has_emission", "has_scatter", "phase",
                "transmittance", "transmittance_samples", "jitter", "real_size")


def _setup_c(lib):
    P = ctypes.POINTER(RenderParams)
    S = ctypes.POINTER(_CStats)
    fp = ctypes.POINTER(ctypes.c_float)
    lib.vdsl_prepare_params.argtypes = [P]
    lib.vdsl_prepare_params.restype = None
    lib.vdsl_params_size.restype = ctypes.c_int32
    lib.vdsl_stats_size.restype = ctypes.c_int32
    lib.vdsl_check_params.argtypes = [P]
    lib.vdsl_check_params.restype = ctypes.c_int32
    lib.vdsl_render_rows_ex.argtypes = [P, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int32,
                                        ctypes.c_int32, ctypes.c_void_p, S]
    lib.vdsl_render_rows_ex.restype = None
    F = ctypes.POINTER(DSMFace)
    lib.vdsl_dsm_faces.argtypes = [P, ctypes.c_int32, F]
    lib.vdsl_dsm_faces.restype = ctypes.c_int32
    lib.vdsl_dsm_build_face.argtypes = [P, ctypes.c_void_p, F, ctypes.c_int32, ctypes.c_int32,
                                        ctypes.c_void_p, S]
    lib.vdsl_dsm_build_face.restype = ctypes.c_int32
    for fn in (lib.vdsl_test_dsm_lookup, lib.vdsl_test_shadow_integral):
        fn.argtypes = [P, ctypes.c_void_p, ctypes.c_int32, ctypes.c_int64, ctypes.c_void_p,
                       ctypes.c_void_p]
        fn.restype = None
    lib.vdsl_test_ray_box.argtypes = [fp, fp, fp, fp, fp]
    lib.vdsl_test_ray_box.restype = ctypes.c_int32
    lib.vdsl_test_segments.argtypes = [P, fp, fp, ctypes.c_float, ctypes.c_float, fp, ctypes.c_int32]
    lib.vdsl_test_segments.restype = ctypes.c_int32
    lib.vdsl_test_phase.argtypes = [P, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int32]
    lib.vdsl_test_phase.restype = None
    lib.vdsl_test_camera_ray.argtypes = [P, ctypes.c_float, ctypes.c_float, fp]
    lib.vdsl_test_camera_ray.restype = None
    lib.vdsl_compiled_config.argtypes = [ctypes.POINTER(ctypes.c_int32)]
    lib.vdsl_compiled_config.restype = ctypes.c_int32
    if lib.vdsl_params_size() != ctypes.sizeof(RenderParams):
        raise InternalError(f"vdsl_render_params layout mismatch: C {lib.vdsl_params_size()} "
                            f"bytes, Python {ctypes.sizeof(RenderParams)}")
    if lib.vdsl_stats_size() != ctypes.sizeof(_CStats):
        raise InternalError("vdsl_render_stats layout mismatch")
    return lib


def c_library(prelude: str, *, name: str = "scene"):
    """Build prelude + marcher into a shared library (cached by content) with argtypes set."""
    src = prelude + '\n#include "march.c"\n' + _CONFIG_FN
    lib = load_library({f"{name}.c": src}, name=name, include_dirs=[runtime_dir()])
    if not getattr(lib, "_vdsl_setup", False):
        _setup_c(lib)
        lib._vdsl_setup = True
    return lib


_host = None


def host_library():
    """The marcher built with a trivial scene: params preparation and the test helpers."""
    global _host
    if _host is None:
        _host = c_library(_DUMMY_PRELUDE, name="vdsl_march_host")
    return _host


def inline_includes(text: str, dirs: Sequence[Path], _seen: set | None = None) -> str:
    """Replace #include "file" (found in dirs) by the file's text, each file once (the
    headers are guarded anyway); <...> includes are left alone."""
    seen = set() if _seen is None else _seen
    out = []
    for line in text.splitlines():
        m = re.match(r'\s*#\s*include\s+"([^"]+)"', line)
        if m:
            fname = m.group(1)
            for d in dirs:
                p = Path(d) / fname
                if p.is_file():
                    break
            else:
                raise InternalError(f"#include \"{fname}\" not found in {list(map(str, dirs))}")
            if fname not in seen:
                seen.add(fname)
                out.append(f"/* ---- {fname} ---- */")
                out.append(inline_includes(p.read_text(), dirs, seen))
            continue
        out.append(line)
    return "\n".join(out)


def opencl_source(prelude: str) -> str:
    text = prelude + '\n#include "march.cl"\n'
    return inline_includes(text, [kernels_dir(), runtime_dir()]) + _CONFIG_KERNEL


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


# ------------------------------------------------------------------------------------------
# parameters
# ------------------------------------------------------------------------------------------
def _vec(v, n=3):
    a = [float(x) for x in v]
    if len(a) != n:
        raise ValueError(f"expected {n} components, got {v!r}")
    return a


def dsm_layout(volumes: Sequence[Volume], voxel: float):
    """Vertex-grid layout of a light's DSM: covers the union of the volumes' AABBs."""
    lo = np.min([_vec(v.lo) for v in volumes], axis=0)
    hi = np.max([_vec(v.hi) for v in volumes], axis=0)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("a deep shadow map needs finite volume bounds")
    if not voxel or voxel <= 0:
        raise ValueError("dsm voxel must be > 0")
    dims = np.maximum(np.ceil((hi - lo) / voxel).astype(np.int64) + 1, 2)
    return lo, dims


def make_params(camera: Camera, volumes: Sequence[Volume], lights: Sequence[Light],
                settings: RenderSettings) -> tuple[RenderParams, int]:
    """Fill a RenderParams (derived fields by the C vdsl_prepare_params); also returns the
    number of DSM vertices of a dense layout (0 if no light has a DSM).  The DSM store
    offsets are set later, by `dsm_store`, once the allocated blocks are known."""
    s = settings
    if not (1 <= len(volumes) <= MAX_VOLUMES):
        raise ValueError(f"1..{MAX_VOLUMES} volumes supported, got {len(volumes)}")
    if len(lights) > MAX_LIGHTS:
        raise ValueError(f"at most {MAX_LIGHTS} lights")
    if s.width <= 0 or s.height <= 0:
        raise ValueError("width and height must be positive")
    if not (s.step > 0):
        raise ValueError("step must be > 0")
    p = RenderParams()
    p.magic = PARAMS_MAGIC
    p.size = ctypes.sizeof(RenderParams)
    p.width, p.height = int(s.width), int(s.height)
    eye = _vec(camera.eye)
    if camera.direction is not None:
        d = _vec(camera.direction)
    elif camera.look_at is not None:
        d = [a - b for a, b in zip(_vec(camera.look_at), eye)]
    else:
        d = [0.0, 0.0, -1.0]
    p.eye[:3] = eye
    p.dir[:3] = d
    p.up[:3] = _vec(camera.up)
    if not (0 < camera.fov < math.pi):
        raise ValueError("fov must be in (0, pi) radians")
    p.fov = camera.fov
    p.aspect = camera.aspect if camera.aspect else s.width / s.height
    p.t_near, p.t_far = max(0.0, float(camera.near)), float(camera.far)
    p.step = s.step
    p.shadow_step = s.shadow_step if s.shadow_step else s.step
    p.kappa = s.kappa
    p.threshold = s.threshold
    kind = s.phase[0] if isinstance(s.phase, (tuple, list)) else s.phase
    p.phase = PHASE[kind]
    p.phase_mu, p.phase_n = 4.0, 1.1
    if kind == "hg":
        g = float(s.phase[1])
        if not (-1 < g < 1):
            raise ValueError("hg(g) needs -1 < g < 1")
        p.phase_g = g
    elif kind == "ff":
        mu, n = float(s.phase[1]), float(s.phase[2])
        if not (3 < mu < 5) or not (n > 1):
            raise ValueError("ff(mu, n) needs 3 < mu < 5 and n > 1")
        p.phase_mu, p.phase_n = mu, n
    p.num_volumes, p.num_lights = len(volumes), len(lights)
    p.seed, p.frame = int(s.seed) & 0xFFFFFFFF, int(s.frame) & 0xFFFFFFFF
    for i, v in enumerate(volumes):
        p.vol_lo[i][:3] = _vec(v.lo)
        p.vol_hi[i][:3] = _vec(v.hi)
    total = 0
    for i, l in enumerate(lights):
        p.light_pos[i][:3] = _vec(l.position)
        p.light_color[i][:3] = _vec(l.color)
        p.light_shadow[i] = SHADOW[l.shadow]
        if l.shadow == "dsm":
            lo, dims = dsm_layout(volumes, l.dsm_voxel)
            p.dsm_lo[i][:3] = lo.tolist()
            p.dsm_voxel[i] = l.dsm_voxel
            p.dsm_dims[i][:3] = dims.tolist()
            total += int(np.prod(dims))
            if np.any(dims >= 2 ** 31 - DSM_BLOCK):
                raise ValueError("DSM too large (more than 2^31 vertices along an axis)")
    host_library().vdsl_prepare_params(ctypes.byref(p))
    return p, total


def dsm_lights(params: RenderParams) -> list[int]:
    return [l for l in range(params.num_lights)
            if params.light_shadow[l] == SHADOW["dsm"] and params.dsm_dims[l][0] > 0]


def dsm_block_dims(params: RenderParams, l: int) -> tuple[int, int, int]:
    return tuple(-(-int(n) // DSM_BLOCK) for n in params.dsm_dims[l][:3])


def dsm_store(params: RenderParams, blocks: dict | None = None) -> tuple[np.ndarray, int]:
    """The block-sparse DSM store of every DSM light (runtime_c/march.h, dsm_offset): sets
    params.dsm_offset / dsm_data and returns (store, blocks allocated).  blocks: {light: bool
    array of shape dsm_block_dims, [bi, bj, bk]} of the blocks to allocate; a light not in it
    gets every block.  The store is float32; its index words are int32 (a view)."""
    words, layout = 0, []
    for l in dsm_lights(params):
        nb = dsm_block_dims(params, l)
        mask = None if blocks is None else blocks.get(l)
        mask = np.ones(nb, bool) if mask is None else np.asarray(mask, bool)
        if mask.shape != nb:
            raise ValueError(f"DSM block mask of light {l}: shape {mask.shape}, expected {nb}")
        flat = mask.ravel(order="F")                     # bi fastest, as the C index
        index = np.full(flat.size, -1, np.int32)
        index[flat] = np.arange(int(flat.sum()), dtype=np.int32)
        params.dsm_offset[l] = words
        words += index.size
        params.dsm_data[l] = words
        words += int(flat.sum()) * DSM_BLOCK ** 3
        layout.append((int(params.dsm_offset[l]), index))
        if words >= 2 ** 32:
            raise ValueError("DSMs too large (more than 2^32 words)")
    store = np.zeros(max(words, 1), np.float32)
    iv = store.view(np.int32)
    for off, index in layout:
        iv[off:off + index.size] = index
    return store, sum(int((idx >= 0).sum()) for _, idx in layout)


def dsm_faces(params: RenderParams, l: int) -> list[DSMFace]:
    """The cube faces of light l's DSM build (vdsl_dsm_faces, host C in double)."""
    arr = (DSMFace * 6)()
    n = host_library().vdsl_dsm_faces(ctypes.byref(params), l, arr)
    return [arr[i] for i in range(n)]


def _dsm_stats(stats: RenderStats, params: RenderParams, store: np.ndarray, nblocks: int):
    stats.dsm_blocks = nblocks
    stats.dsm_bytes = int(store.nbytes)
    stats.dsm_dense_bytes = 4 * sum(int(np.prod(list(params.dsm_dims[l])[:3]))
                                    for l in dsm_lights(params))


def _report(stats: RenderStats):
    if stats.nan_count:
        warnings.warn(f"{stats.nan_count} density evaluations returned NaN (read as 0); first at "
                      f"{stats.first_nan}", MarchWarning, stacklevel=3)
    if stats.nonfinite_count:
        warnings.warn(f"{stats.nonfinite_count} colour values were NaN or Inf (replaced by 0)",
                      MarchWarning, stacklevel=3)


def _metadata(camera, volumes, lights, settings, backend, stats) -> dict:
    return {
        "vdsl.backend": backend,
        "vdsl.camera": repr(camera),
        "vdsl.settings": repr(settings),
        "vdsl.volumes": repr(list(volumes)),
        "vdsl.lights": repr(list(lights)),
        "vdsl.render_seconds": f"{stats.render_seconds:.6f}",
        "vdsl.dsm_seconds": f"{stats.dsm_seconds:.6f}",
    }


# ------------------------------------------------------------------------------------------
# scenes
# ------------------------------------------------------------------------------------------
class _Scene:
    backend = "?"
    config: dict
    origin = (0.0, 0.0, 0.0)   # the scene frame the prelude's fields take (VDSL_SCENE_ORIGIN_*)

    def check_frame(self, settings: RenderSettings):
        """The objects must be in the frame the scene was compiled for: a far scene's prelude
        takes frame coordinates, and world objects would render the wrong place silently."""
        if tuple(float(c) for c in settings.origin) != tuple(self.origin):
            raise ValueError(f"this scene was compiled in the frame at {self.origin} (its "
                             f"prelude's VDSL_SCENE_ORIGIN_*), but the render settings say "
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

    def render(self, camera: Camera, volumes: Sequence[Volume], lights: Sequence[Light] = (),
               settings: RenderSettings | None = None, scene_data: np.ndarray | None = None,
               report: bool = True, progress=None, dsm_needed=None):
        """progress: None, or a callable(rows_done) called as bands of rows finish (C only).
        dsm_needed: None, or a callable(params) -> {light: bool block mask} of the DSM blocks
        a lookup can reach (see dsm_store; default: all blocks)."""
        from vdsl.formats.image import Image
        settings = settings or RenderSettings()
        self._check(volumes, lights)
        self.check_frame(settings)
        params, ndsm = make_params(camera, volumes, lights, settings)
        needed = dsm_needed(params) if (dsm_needed and ndsm) else None
        rgba, stats = self._render(params, ndsm, scene_data, progress, needed)
        stats.to_world(settings.origin)
        if report:
            _report(stats)
        if any(settings.origin):
            camera, volumes, lights = shift_objects(camera, volumes, lights, settings.origin)
        img = Image(rgba, _metadata(camera, volumes, lights, settings, self.backend, stats))
        img.stats = stats
        return img


class CScene(_Scene):
    """A scene compiled with the C marcher."""
    backend = "c"

    def __init__(self, prelude: str, name: str = "scene", threads: int = 2):
        self.lib = c_library(prelude, name=name)
        self.threads = max(1, int(threads))
        cfg = (ctypes.c_int32 * 16)()
        n = self.lib.vdsl_compiled_config(cfg)
        self.config = dict(zip(_CONFIG_KEYS, cfg[:n]))

    @staticmethod
    def _data_ptr(scene_data):
        if scene_data is None:
            return None, None
        arr = np.ascontiguousarray(scene_data)
        return arr, arr.ctypes.data

    def _parallel(self, fn, n, chunks):
        bounds = np.linspace(0, n, chunks + 1).astype(np.int64)
        ranges = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
        stats = [_CStats() for _ in ranges]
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

    def dsm_lookup(self, params: RenderParams, store: np.ndarray, l: int, pts) -> np.ndarray:
        """The marcher's DSM lookup (integrated density) at points (n, 3)."""
        return self._points(self.lib.vdsl_test_dsm_lookup, params, store.ctypes.data, l, pts)

    def shadow_integral(self, params: RenderParams, l: int, pts, scene_data=None) -> np.ndarray:
        """The secondary march's integral of density from points (n, 3) to light l."""
        keep, ptr = self._data_ptr(scene_data)
        out = self._points(self.lib.vdsl_test_shadow_integral, params, ptr, l, pts)
        del keep
        return out

    @staticmethod
    def _points(fn, params, ptr, l, pts):
        x = np.ascontiguousarray(pts, dtype=np.float32).reshape(-1, 3)
        out = np.empty(len(x), np.float32)
        fn(ctypes.byref(params), ptr, l, len(x), x.ctypes.data, out.ctypes.data)
        return out

    def march_rows(self, params, scene_data, dsm_ptr, y0: int, y1: int, out: np.ndarray,
                   progress=None) -> list:
        """March rows [y0, y1) of the frame into `out` ((y1 - y0, W, 4) float32), on the
        scene's threads, in bands; progress(rows) after each band. Returns the bands' stats."""
        keep, ptr = self._data_ptr(scene_data)
        W = params.width
        # vdsl_render_rows_ex writes pixel (x, y) at rgba + (y*W + x)*4: hand it the address
        # that puts row y0 at the start of `out` (only rows [y0, y1) are touched)
        base = out.ctypes.data - y0 * W * 4 * 4
        pp = ctypes.byref(params)
        n = y1 - y0
        bands = min(n, (64 if progress else 8) * self.threads)
        bounds = np.linspace(y0, y1, bands + 1).astype(np.int64)
        ranges = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
        stats = [_CStats() for _ in ranges]

        def one(i):
            a, b = ranges[i]
            self.lib.vdsl_render_rows_ex(pp, ptr, dsm_ptr, a, b, ctypes.c_void_p(base),
                                         ctypes.byref(stats[i]))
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

    def _render(self, params, ndsm, scene_data, progress=None, needed=None):
        stats = RenderStats()
        t0 = time.perf_counter()
        dsm, dsm_ptr = None, None
        if ndsm:
            dsm, nblocks, sts = self.build_dsm(params, scene_data, needed)
            for st in sts:
                stats.merge(st)
                stats.dsm_samples += st.samples
            _dsm_stats(stats, params, dsm, nblocks)
            dsm_ptr = dsm.ctypes.data
        if self.keep_dsm:                 # tests and measurements: the store just used
            self.last_dsm = dsm
        t1 = time.perf_counter()
        rgba = np.zeros((params.height, params.width, 4), dtype=np.float32)
        for st in self.march_rows(params, scene_data, dsm_ptr, 0, params.height, rgba, progress):
            stats.merge(st)
        stats.dsm_seconds, stats.render_seconds = t1 - t0, time.perf_counter() - t1
        return rgba, stats


class CLScene(_Scene):
    """A scene compiled with the OpenCL marcher."""
    backend = "opencl"

    def __init__(self, prelude: str, context=None, options: Sequence[str] = ()):
        import pyopencl as cl
        self.ctx = context or get_cl_context()
        self.queue = cl.CommandQueue(self.ctx)
        self.source = opencl_source(prelude)
        self.program = _build_cl(self.ctx, self.source, list(options))
        mf = cl.mem_flags
        out = np.zeros(16, dtype=np.int32)
        buf = cl.Buffer(self.ctx, mf.WRITE_ONLY, out.nbytes)
        self.program.vdsl_config_kernel(self.queue, (1,), None, buf)
        cl.enqueue_copy(self.queue, out, buf)
        self.config = dict(zip(_CONFIG_KEYS, out[:9].tolist()))
        self.program.vdsl_params_size_kernel(self.queue, (1,), None, buf)
        cl.enqueue_copy(self.queue, out, buf)
        if out[0] != ctypes.sizeof(RenderParams):
            raise InternalError(f"vdsl_render_params layout mismatch: OpenCL {out[0]} bytes, "
                                f"host {ctypes.sizeof(RenderParams)}")
        self._render_k = self.program.vdsl_render_kernel
        self._advance_k = self.program.vdsl_dsm_advance_kernel
        self._resample_k = self.program.vdsl_dsm_resample_kernel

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
        st = np.zeros(8, dtype=np.int32)
        d_st = cl.Buffer(self.ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=st)
        d_dsm = cl.Buffer(self.ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=store)
        for l in dsm_lights(params) if ndsm else ():
            faces = dsm_faces(params, l)
            if not faces:
                continue
            fbytes = np.frombuffer(b"".join(bytes(f) for f in faces), dtype=np.uint8)
            d_faces = cl.Buffer(self.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=fbytes)
            for fi, f in enumerate(faces):
                # the running integrals of the face's rays, from the light (0) plane by plane
                d_I = cl.Buffer(self.ctx, mf.READ_WRITE | mf.COPY_HOST_PTR,
                                hostbuf=np.zeros(f.nu * f.nv, np.float32))
                plane = (int(params.dsm_dims[l][f.axis_b]), int(params.dsm_dims[l][f.axis_c]))
                for q in range(f.nplanes):
                    self._advance_k(self.queue, (f.nu, f.nv), None, d_p, d_scene, d_faces,
                                    np.int32(fi), np.int32(q), d_I, d_st)
                    self._resample_k(self.queue, plane, None, d_p, d_faces, np.int32(fi),
                                     np.int32(q), d_I, d_dsm)
        self.queue.finish()
        if ndsm:
            _dsm_stats(stats, params, store, nblocks)
            if self.keep_dsm:           # tests compare the C and OpenCL stores
                self.last_dsm = np.empty_like(store)
                cl.enqueue_copy(self.queue, self.last_dsm, d_dsm)
        t1 = time.perf_counter()
        rgba = np.empty((params.height, params.width, 4), dtype=np.float32)
        d_out = cl.Buffer(self.ctx, mf.WRITE_ONLY, rgba.nbytes)
        self._render_k(self.queue, (params.width, params.height), None, d_p, d_scene, d_dsm,
                       np.int32(1 if ndsm else 0), d_out, d_st)
        cl.enqueue_copy(self.queue, rgba, d_out)
        cl.enqueue_copy(self.queue, st, d_st)
        self.queue.finish()
        t2 = time.perf_counter()
        stats.nan_count = int(st[0])
        if st[1]:
            stats.first_nan = tuple(float(x) for x in st[2:5].view(np.float32))
        stats.nonfinite_count = int(st[5])
        stats.dsm_seconds, stats.render_seconds = t1 - t0, t2 - t1
        return rgba, stats


def compile_scene(prelude: str, backend: str = "c", **kw) -> _Scene:
    """Compile a scene prelude with the marcher: backend "c" (kw: name, threads) or
    "opencl" (kw: context, options)."""
    if backend == "c":
        scene = CScene(prelude, **kw)
    elif backend == "opencl":
        scene = CLScene(prelude, **kw)
    else:
        raise ValueError(f"unknown marcher backend {backend!r} (c | opencl)")
    scene.origin = prelude_origin(prelude)
    return scene


def prelude_origin(prelude: str) -> tuple:
    """The scene frame a prelude declares (#define VDSL_SCENE_ORIGIN_X/Y/Z), (0, 0, 0) if none."""
    found = dict(re.findall(r"^#define VDSL_SCENE_ORIGIN_([XYZ])\s+(\S+)", prelude, re.M))
    try:   # vdsl writes Python float reprs; a hand-written prelude may say (1e6f)
        return tuple(float(str(found.get(a, 0.0)).strip("()").rstrip("fF")) for a in "XYZ")
    except ValueError:
        raise ValueError(f"VDSL_SCENE_ORIGIN_* must be plain numbers, got {found}") from None


# ------------------------------------------------------------------------------------------
# helpers for tests
# ------------------------------------------------------------------------------------------
def ray_box(lo, hi, o, d):
    """C ray-AABB intersection: (t0, t1) or None."""
    lib = host_library()
    F3 = ctypes.c_float * 3
    t = (ctypes.c_float * 2)()
    ok = lib.vdsl_test_ray_box(F3(*lo), F3(*hi), F3(*o), F3(*d), t)
    return (t[0], t[1]) if ok else None


def segments(boxes, o, d, t_lo=0.0, t_hi=float("inf")):
    """The C segment iteration (corrected algorithms 1-2) over boxes [(lo, hi), ...]."""
    lib = host_library()
    p = RenderParams()
    p.num_volumes = len(boxes)
    for i, (lo, hi) in enumerate(boxes):
        p.vol_lo[i][:3] = list(lo)
        p.vol_hi[i][:3] = list(hi)
    F3 = ctypes.c_float * 3
    out = (ctypes.c_float * 256)()
    n = lib.vdsl_test_segments(ctypes.byref(p), F3(*o), F3(*d), t_lo, t_hi, out, 128)
    if n < 0:
        raise InternalError("segment iteration did not terminate")
    return [(out[2 * i], out[2 * i + 1]) for i in range(min(n, 128))]


def phase(kind: str, cos_theta, *params) -> np.ndarray:
    """The marcher's phase function (runtime-selected) at cos_theta (double)."""
    lib = host_library()
    c = np.ascontiguousarray(cos_theta, dtype=np.float64)
    out = np.empty_like(c)
    settings = RenderSettings(width=1, height=1, phase=(kind, *params))
    p, _ = make_params(Camera(), [Volume((0, 0, 0), (1, 1, 1))], [], settings)
    lib.vdsl_test_phase(ctypes.byref(p), c.ctypes.data, out.ctypes.data, c.size)
    return out


def camera_ray(camera: Camera, width: int, height: int, px: float, py: float):
    """Unit direction of the ray through image point (px, py) (pixels, (0,0) top-left)."""
    lib = host_library()
    p, _ = make_params(camera, [Volume((0, 0, 0), (1, 1, 1))], [],
                       RenderSettings(width=width, height=height))
    out = (ctypes.c_float * 3)()
    lib.vdsl_test_camera_ray(ctypes.byref(p), px, py, out)
    return np.array(out[:], dtype=np.float64)
