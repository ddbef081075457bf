"""Backends: each compiles a list of FieldIR into an Executable (see base.py)."""
from __future__ import annotations

BACKENDS = ("llvm", "c", "opencl", "numpy")


def compile_fields(fields, backend: str, precision: str = "float32"):
    if backend == "c":
        from vdsl.backends.c import compile_c as comp
    elif backend == "llvm":
        from vdsl.backends.llvm_jit import compile_llvm as comp
    elif backend == "opencl":
        from vdsl.backends.opencl import compile_opencl as comp
    elif backend == "numpy":
        from vdsl.backends.numpy_ref import compile_numpy as comp
    else:
        raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    return comp(fields, precision)
