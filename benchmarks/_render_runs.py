"""`vdslc render --stats` in a child process, its phase times parsed: what the render
benchmarks (render_backends.py, baseline_compare.py) share.

A child process per render, so that each run pays what a user's `vdslc render` pays (the
checkout under test is chosen by PYTHONPATH; the build cache by VDSL_CACHE_DIR)."""
from __future__ import annotations

import os
import re
import resource
import subprocess
import sys
import time
from pathlib import Path

POST_COMPILE = ("stamp", "dsm", "march")   # "time after compile" of issue 16
_ROW = re.compile(r"^(\w+)\s+([\d.]+) ms$")


def parse_stats(stderr: str) -> tuple[dict[str, float], str | None]:
    """({phase: seconds}, the backend line's text or None) from `--stats` output."""
    phases, backend = {}, None
    for line in stderr.splitlines():
        line = line.strip()
        m = _ROW.match(line)
        if m:
            phases[m.group(1)] = float(m.group(2)) / 1e3
        elif line.startswith("backend "):
            backend = line[len("backend"):].strip()
    return phases, backend


def render_once(tree: Path, script: Path, out: Path, backend: str | None, cache: Path,
                extra=(), python: str = sys.executable, timeout: float = 1200) -> dict:
    """One `vdslc render SCRIPT -o OUT --stats [--backend B]` of the checkout at `tree`.
    Returns the phases (s), post = stamp + dsm + march, wall and cpu (s, the whole process,
    all its threads and children) and the backend line."""
    env = dict(os.environ, PYTHONPATH=str(tree), VDSL_CACHE_DIR=str(cache), POCL_CACHE_DIR=str(cache / "pocl"))
    env.pop("VDSL_TRACEBACK", None)
    cmd = [python, "-m", "vdsl.cli", "render", str(script), "-o", str(out), "--stats", *extra]
    if backend:
        cmd += ["--backend", backend]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=str(tree), timeout=timeout)
    wall = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)   # the child's CPU time: steadier under load
    cpu = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
    if p.returncode:
        raise RuntimeError(f"{' '.join(cmd)} (PYTHONPATH={tree}) exited {p.returncode}:\n{p.stderr[-3000:]}")
    phases, line = parse_stats(p.stderr)
    return {"phases": phases, "post": sum(phases.get(k, 0.0) for k in POST_COMPILE), "wall": wall,
            "cpu": cpu, "backend_line": line}
