"""LLVM compile latency (vdsl/backends/llvm_jit.py): the batch entries are explicit vector IR
compiled without the loop vectoriser, in modules built and compiled side by side; what that
must not change is the values. Long arithmetic chains (which made the loop vectoriser's cost
quadratic) compute exactly, and a field split over several modules links and agrees."""
import os

import numpy as np
import pytest

from vdsl.backends.llvm_jit import LLVMLibrary
from vdsl.codegen.emit import FieldIR
from vdsl.ir import build as B
from vdsl.ir.node import X, Y


def horner(n):
    """v <- v * y + x, n times: a chain of 2n arithmetic instructions."""
    v = X
    for _ in range(n):
        v = B.add(B.mul(v, Y), X)
    return v


def reference(n, pts):
    x, y = pts[:, 0], pts[:, 1]
    v = x.copy()
    for _ in range(n):
        v = v * y + x            # two IEEE roundings, as the generated code (no contraction)
    return v


@pytest.mark.parametrize("n", [300, 600])
def test_long_chains_are_exact(n):
    lib = LLVMLibrary([FieldIR("f", "scalar", (horner(n),), None)], "float64")
    pts = np.random.default_rng(n).uniform(-0.9, 0.9, (1001, 3))  # an odd count: a partial group
    assert np.array_equal(lib.run("vdsl_f", pts)[:, 0], reference(n, pts))


def test_fields_spread_over_modules_link_and_agree():
    """Three fields over two modules (and over one): every batch entry is found and exact."""
    fields = [FieldIR(f"f{n}", "scalar", (horner(n),), None) for n in (40, 30, 20)]
    pts = np.random.default_rng(1).uniform(-0.9, 0.9, (77, 3))
    for parts in (1, 2):
        lib = LLVMLibrary(fields, "float64", parts=parts)
        assert len(lib.timings["modules"]) == min(parts, len(fields), os.cpu_count() or 1)
        for n in (40, 30, 20):
            assert np.array_equal(lib.run(f"vdsl_f{n}", pts)[:, 0], reference(n, pts))
