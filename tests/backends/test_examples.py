"""Every field of every example agrees across backends with the NumPy reference."""
from pathlib import Path

import numpy as np
import pytest

import vdsl

from .test_agreement import RTOL, assert_close, magnitude

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / "examples").glob("*.vol"))
PTS = np.random.default_rng(11).uniform(-1.6, 1.6, size=(300, 3)).astype(np.float32).astype(np.float64)


def _fields():
    for path in EXAMPLES:
        prog = vdsl.load(path)
        for name in prog.kinds:
            yield pytest.param(path, name, id=f"{path.stem}:{name}")


@pytest.mark.parametrize("path,name", list(_fields()))
@pytest.mark.parametrize("backend", ["llvm", "c", "opencl"])
def test_example_field_agrees(path, name, backend):
    prog = vdsl.load(path)
    ref = prog.field(name, backend="numpy")
    got = prog.field(name, backend=backend, precision="float64")
    n = len(PTS)
    assert_close(got(PTS).reshape(n, -1), ref(PTS).reshape(n, -1), magnitude(ref.ir.value, PTS),
                 RTOL["float64"], "value")
    if ref.ir.grad is not None:
        assert_close(got.grad(PTS).reshape(n, -1), ref.grad(PTS).reshape(n, -1),
                     magnitude(ref.ir.grad, PTS), RTOL["float64"], "grad")
