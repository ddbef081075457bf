"""Build and run the C unit tests runtime_c/tests/test_grid.c (float and float64 builds)."""
import subprocess

import pytest

from vdsl.toolchain.cbuild import compiler
from vdsl.core.resources import runtime_dir


@pytest.mark.parametrize("flags", [[], ["-DVDSL_GRID_DOUBLE"]], ids=["float", "double"])
def test_c_unit_tests(tmp_path, flags):
    rt = runtime_dir()
    exe = tmp_path / "test_grid"
    cmd = [compiler(), "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", *flags, f"-I{rt}",
           str(rt / "tests" / "test_grid.c"), str(rt / "grid.c"), "-o", str(exe), "-lm"]
    build = subprocess.run(cmd, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "all passed" in run.stdout
