"""The .vm importer (../shared/data/prospero) and the expression-swell bound on real inputs."""
from pathlib import Path

import numpy as np
import pytest

import vdsl
from vdsl.core.errors import VolSyntaxError

from .._shared import PROSPERO as VM, needs

needs_vm = needs(VM)


def interpret_vm(text, x, y):
    """An independent reading of the format: a plain interpreter over NumPy arrays."""
    env = {}
    ops = {"add": np.add, "sub": np.subtract, "mul": np.multiply, "min": np.fmin, "max": np.fmax,
           "neg": np.negative, "square": np.square, "sqrt": np.sqrt}
    last = None
    for line in text.splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        out, op, *args = line.split()
        if op == "var-x":
            v = x
        elif op == "var-y":
            v = y
        elif op == "const":
            v = np.full_like(x, float(args[0]))
        else:
            v = ops[op](*[env[a] for a in args])
        env[out] = last = v
    return last


@needs_vm
def test_prospero_imports_with_vdsl_sign_convention():
    prog = vdsl.import_vm(VM)     # its time is a measurement: benchmarks/prospero_bench.py
    assert prog.kinds == {"prospero": "scalar"}
    rng = np.random.default_rng(0)
    pts = np.stack([rng.uniform(-1, 1, 2000), rng.uniform(-1, 1, 2000), np.zeros(2000)], axis=1)
    want = -interpret_vm(VM.read_text(), pts[:, 0], pts[:, 1])   # negative inside -> positive inside
    got = prog.field("prospero", backend="numpy")(pts)
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12)


@needs_vm
def test_prospero_gradient_swell_is_within_the_cheap_gradient_bound():
    s = vdsl.import_vm(VM).stats("prospero")
    assert s.grad_nodes_simplified <= 4 * s.nodes_simplified


def test_pyroclastic_sphere_gradient_swell_is_within_the_cheap_gradient_bound():
    prog = vdsl.load(Path(__file__).resolve().parents[2] / "examples" / "pyro.vol")
    s = prog.stats("pyro")
    assert s.grad_nodes_simplified <= 4 * s.nodes_simplified


@pytest.mark.parametrize("text,line,col,msg", [
    ("_0 var-x\n_1 frob _0\n", 2, 4, "unsupported opcode 'frob'"),
    ("_0 var-x\n_1 add _0 _9\n", 2, 11, "'_9' is used before it is assigned"),
    ("_0 const abc\n", 1, 10, "'abc' is not a number"),
    ("# only a comment\n", 1, 1, "no instructions"),
])
def test_bad_vm_files_get_positioned_errors(tmp_path, text, line, col, msg):
    p = tmp_path / "bad.vm"
    p.write_text(text)
    with pytest.raises(VolSyntaxError) as e:
        vdsl.import_vm(p)
    assert (e.value.line, e.value.column) == (line, col)
    assert msg in e.value.message
