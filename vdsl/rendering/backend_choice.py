"""Which backend renders when none is named: the fastest one this machine has.

`RENDER_ORDER` is the one table to revise when the backends' speeds change: fastest first, as
measured by benchmarks/render_backends.py (docs/performance.md, "Default render backend").
`default_backend()` walks it and returns the first backend whose tools are present, with the
reason `vdslc render --stats` prints. Availability is checked lazily (the first available
backend ends the walk), so a machine with llvmlite and cc never starts OpenCL to choose.

What each backend needs to render a scene: the C marcher is built by cc for "c" and for "llvm"
(LLVM JIT-compiles the fields, the C marcher calls them); "opencl" needs pyopencl and a device.
Scenes with stamp() or a vdb() grid also stamp with cc, whatever the backend.
"""
from __future__ import annotations

import os
import shutil

# Fastest first, by time after compile (stamp + dsm + march), each example at its own settings
# (benchmarks/render_backends.py; docs/performance.md, "Default render backend"; 2-core AMD
# EPYC, AVX2, load 2-4), medians of 3:
#                      c        llvm     opencl
#   default.vol        1.12 s   1.81 s   5.31 s
#   fig_11_1           0.71 s   1.14 s   1.63 s
#   stamped.vol        8.83 s   8.16 s   6.59 s   (stamping on C in all three)
# and summed over them c first on post-compile, warm wall, warm CPU and cold first render: the
# C backend emits explicit SIMD and the marcher batches its density calls (issue 16), and only
# C reuses its build cache across processes (LLVM JIT-compiles again in every one). Revise
# this table, and only it, as the backends change.
RENDER_ORDER: tuple[str, ...] = ("c", "llvm", "opencl")


def _cc_missing() -> str | None:
    cc = os.environ.get("CC")
    if cc:
        return None if shutil.which(cc) or os.path.isfile(cc) else f"CC={cc} not found"
    if shutil.which("cc") or shutil.which("gcc") or shutil.which("clang"):
        return None
    return "no C compiler (cc, gcc or clang) on PATH"


def _llvmlite_missing() -> str | None:
    try:
        import llvmlite.binding  # noqa: F401
    except Exception as exc:   # ImportError, or a broken shared library
        return f"llvmlite is not importable ({type(exc).__name__})"
    return None


def _opencl_missing() -> str | None:
    try:
        from vdsl.toolchain.opencl_device import get_device
        get_device()
    except Exception as exc:   # no pyopencl, no platform, no device, a bad VDSL_OPENCL_DEVICE
        return f"no OpenCL device ({type(exc).__name__}: {str(exc).splitlines()[0][:120] if str(exc) else ''})"
    return None


# backend -> the checks it needs (each returns None when satisfied, else why not)
REQUIREMENTS = {
    "llvm": (_llvmlite_missing, _cc_missing),
    "c": (_cc_missing,),
    "opencl": (_opencl_missing,),
}


def unavailable(backend: str) -> str | None:
    """Why `backend` cannot render here, or None when it can."""
    for check in REQUIREMENTS[backend]:
        why = check()
        if why:
            return why
    return None


def default_backend(order: tuple[str, ...] | None = None) -> tuple[str, str]:
    """(backend, reason): the first backend of RENDER_ORDER this machine can run, and the text
    `--stats` shows, e.g. "default: fastest available" or "default: llvm unavailable
    (llvmlite is not importable)". Raises RuntimeError when none is available."""
    skipped = []
    for be in order or RENDER_ORDER:
        why = unavailable(be)
        if why is None:
            if not skipped:
                return be, "default: fastest available"
            return be, "default: fastest available; " + "; ".join(f"{b} unavailable ({w})" for b, w in skipped)
        skipped.append((be, why))
    raise RuntimeError("no render backend is available: " + "; ".join(f"{b}: {w}" for b, w in skipped))
