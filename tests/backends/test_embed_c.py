"""examples/embed_c builds with its Makefile against `vdslc emit --target c` and runs."""
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

import vdsl

ROOT = Path(__file__).resolve().parents[2]


def test_embed_c_example_builds_and_agrees_with_python(tmp_path):
    work = tmp_path / "examples"
    shutil.copytree(ROOT / "examples" / "embed_c", work / "embed_c")
    shutil.copy(ROOT / "examples" / "pyro.vol", work / "pyro.vol")
    vdslc = f"{sys.executable} -m vdsl.cli"
    subprocess.run(["make", "-s", f"VDSLC={vdslc}", "CFLAGS=-O2 -std=c99 -Wall -Werror"],
                   cwd=work / "embed_c", check=True, capture_output=True, text=True)
    out = subprocess.run(["./embed", "0.5", "0.25", "0.75"], cwd=work / "embed_c", check=True,
                         capture_output=True, text=True).stdout.splitlines()
    vals = {line.split()[0]: [float(v) for v in line.split()[1:]] for line in out}
    f = vdsl.load(ROOT / "examples" / "pyro.vol").field("pyro", backend="numpy")
    p = np.array([[0.5, 0.25, 0.75]])
    assert np.allclose(vals["value"], f(p), rtol=1e-5, atol=1e-5)
    assert np.allclose(vals["grad"], f.grad(p)[0], rtol=1e-4, atol=1e-4)
    assert np.allclose(vals["batch"], [f(p)[0], f(np.zeros((1, 3)))[0]], rtol=1e-5, atol=1e-5)
    assert (work / "embed_c" / "field.h").read_text().count("vdsl_pyro_grad_batch") == 1
