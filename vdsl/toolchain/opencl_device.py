"""Pick an OpenCL device without prompting (pyopencl.create_some_context is interactive).

VDSL_OPENCL_DEVICE selects one explicitly: "PLATFORM[:DEVICE]", PLATFORM being a
case-insensitive substring of the platform name (e.g. "pocl", "nvidia") or a platform number,
DEVICE a device number on it (default 0); e.g. VDSL_OPENCL_DEVICE=pocl:0. Without it the first
GPU found is used, else the first device of any kind (PoCL's CPU device on a machine without a
GPU).

VDSL_OPENCL_SIMD=1|0 forces or forbids the explicitly SIMD field kernels (`_batch_simd`, W points
per work-item as vector types); by default they run on CPU devices only, where the compiler maps
vector types onto SIMD registers. A GPU already runs work-items in SIMD lanes; there a vector
per work-item would only multiply register pressure.
"""
from __future__ import annotations

import os

from vdsl.core.errors import InternalError

_cache: dict = {}


def _choose():
    import pyopencl as cl
    platforms = cl.get_platforms()
    if not platforms:
        raise InternalError("no OpenCL platform found (install pocl-binary-distribution)")
    spec = os.environ.get("VDSL_OPENCL_DEVICE", "").strip()
    if spec:
        pname, _, dnum = spec.partition(":")
        if pname.isdigit():
            cands = [platforms[int(pname)]] if int(pname) < len(platforms) else []
        else:
            cands = [p for p in platforms if pname.lower() in p.name.lower()
                     or pname.lower() in p.vendor.lower()]
        if not cands:
            raise InternalError(f"VDSL_OPENCL_DEVICE={spec!r}: no platform matches; have "
                                f"{[p.name for p in platforms]}")
        devs = cands[0].get_devices()
        idx = int(dnum) if dnum else 0
        if idx >= len(devs):
            raise InternalError(f"VDSL_OPENCL_DEVICE={spec!r}: platform has {len(devs)} devices")
        return devs[idx]
    every = [d for p in platforms for d in p.get_devices()]
    if not every:
        raise InternalError("no OpenCL device found")
    gpus = [d for d in every if d.type & cl.device_type.GPU]
    return (gpus or every)[0]


def get_device():
    key = os.environ.get("VDSL_OPENCL_DEVICE", "")
    if ("dev", key) not in _cache:
        _cache[("dev", key)] = _choose()
    return _cache[("dev", key)]


def get_context():
    """A cached pyopencl.Context on the chosen device."""
    import pyopencl as cl
    key = os.environ.get("VDSL_OPENCL_DEVICE", "")
    if ("ctx", key) not in _cache:
        _cache[("ctx", key)] = cl.Context([get_device()])
    return _cache[("ctx", key)]


def get_queue():
    import pyopencl as cl
    key = os.environ.get("VDSL_OPENCL_DEVICE", "")
    if ("queue", key) not in _cache:
        _cache[("queue", key)] = cl.CommandQueue(get_context())
    return _cache[("queue", key)]


def prefers_simd() -> bool:
    """Whether field kernels should use their `_batch_simd` form on the chosen device."""
    import pyopencl as cl
    spec = os.environ.get("VDSL_OPENCL_SIMD", "").strip()
    if spec in ("0", "1"):
        return spec == "1"
    return bool(get_device().type & cl.device_type.CPU)
