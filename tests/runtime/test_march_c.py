"""Build and run the stand-alone C test of the marcher (runtime_c/tests/test_march.c)."""
from __future__ import annotations

import subprocess

from vdsl.toolchain.cbuild import compiler
from vdsl.core.resources import runtime_dir


def test_march_c_program(tmp_path):
    rt = runtime_dir()
    exe = tmp_path / "test_march"
    cmd = [compiler(), "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{rt}",
           str(rt / "tests" / "test_march.c"), "-lm", "-o", str(exe)]
    build = subprocess.run(cmd, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.strip().endswith("ok")
