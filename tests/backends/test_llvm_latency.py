"""LLVM compile latency (vdsl/backends/llvm_jit.py): the measure that decides whether the loop
vectoriser runs, and that the code compiled either way computes the field exactly."""
import numpy as np
import pytest

from vdsl.backends.llvm_jit import VECTORIZE_WORK, LLVMLibrary, chain_work
from vdsl.codegen.emit import FieldIR
from vdsl.codegen.llvm import emit_llvm
from vdsl.ir import build as B
from vdsl.ir.node import X, Y


def horner(n, sqrt_every=0):
    """v <- v * y + x, n times: a chain of 2n arithmetic instructions (a sqrt after every
    `sqrt_every` steps ends the chain there)."""
    v = X
    for k in range(1, n + 1):
        v = B.add(B.mul(v, Y), X)
        if sqrt_every and k % sqrt_every == 0:
            v = B.sqrt(v)
    return v


def field(root):
    return [FieldIR("f", "scalar", (root,), None)]


def test_chain_work_of_one_chain_is_a_triangular_number():
    # instruction i of the chain ends a chain of i arithmetic instructions: 1 + 2 + ... + 2n
    # (the batch and grid loops' own index arithmetic is far less)
    for n in (20, 50):
        assert chain_work(emit_llvm(field(horner(n)), "float64")) == n * (2 * n + 1)


def test_calls_end_chains():
    # each sqrt (a call) restarts the chain: n blocks of (fmul 1, fadd 2, sqrt 0)
    assert chain_work(emit_llvm(field(horner(40, sqrt_every=1)), "float32")) == 40 * 3
    # blocks of 4 steps: 1 + ... + 8 = 36 per block, the sqrt 0
    assert chain_work(emit_llvm(field(horner(40, sqrt_every=4)), "float32")) == 10 * 36


def reference(n, pts):
    x, y = pts[:, 0], pts[:, 1]
    v = x.copy()
    for _ in range(n):
        v = v * y + x            # two IEEE roundings, as the generated code (no contraction)
    return v


@pytest.mark.parametrize("n", [300, 600])
def test_either_side_of_the_threshold_the_code_is_exact(n):
    lib = LLVMLibrary(field(horner(n)), "float64")
    assert lib.vectorize_work == n * (2 * n + 1)
    assert (lib.vectorize_work > VECTORIZE_WORK) == (n == 600)   # 600: no loop vectoriser
    pts = np.random.default_rng(n).uniform(-0.9, 0.9, (1001, 3))  # an odd count: remainder loop
    assert np.array_equal(lib.run("vdsl_f", pts)[:, 0], reference(n, pts))
