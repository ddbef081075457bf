"""`vdslc test` over every example on every backend: the summary table of docs/testing.md.

    .venv/bin/python benchmarks/testing_table.py [--examples N] [-o out/testing_table.md]

Each (example, backend) runs `vdslc test EXAMPLE --backend B --examples N` in a fresh process
(so compile caches on disk count as they would for a user, in-memory ones do not); the table
gives its exit status, fields, points skipped near kinks, the worst gradient error/tolerance
and the worst sdf deviation. Then the time of `vdslc test examples/default.vol` (default
options: every backend, 100 points), median of 3 runs, beside `vdslc check` of the same file
as a baseline, with the machine's load.
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BACKENDS = ("c", "llvm", "opencl")


def run(args: list[str]) -> tuple[int, str, float]:
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "vdsl.cli", *args], cwd=ROOT, capture_output=True,
                       text=True, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    return p.returncode, p.stdout, time.perf_counter() - t


def summarise(out: str) -> tuple[int, int, int, float, str]:
    """fields, points, skipped, worst err/tol, worst sdf cell."""
    lines = [ln for ln in out.splitlines() if ln.strip()]
    if not lines or not lines[0].startswith("field"):
        return 0, 0, 0, float("nan"), "-"
    rows, fields, pts, skipped, worst, sdf = [], 0, 0, 0, 0.0, "-"
    for ln in lines[1:]:
        if ln.startswith(("note", "FAIL", " ")):
            break
        cells = re.split(r"\s{2,}", ln.strip())
        fields += 1
        if cells[3] != "-":
            pts += int(cells[2])
            skipped += int(cells[3])
            worst = max(worst, float(cells[5]))
        else:
            pts += int(cells[2])
        if cells[-1].startswith(("yes", "NO")):
            sdf = cells[-1] if sdf == "-" or cells[-1].startswith("NO") else sdf
    return fields, pts, skipped, worst, sdf


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--examples", type=int, default=50)
    ap.add_argument("-o", "--output", default="out/testing_table.md")
    ap.add_argument("--backend", action="append", choices=BACKENDS)
    a = ap.parse_args()
    backends = a.backend or list(BACKENDS)
    lines = ["| example | " + " | ".join(backends) + " | fields | points | skipped | worst err/tol | sdf |",
             "|---|" + "---|" * (len(backends) + 5)]
    failed = []
    for path in sorted((ROOT / "examples").glob("*.vol")):
        cells, info = [], None
        for b in backends:
            rc, out, dt = run(["test", str(path.relative_to(ROOT)), "--backend", b,
                               "--examples", str(a.examples)])
            cells.append(("pass" if rc == 0 else f"FAIL ({rc})") + f" {dt:.1f} s")
            if rc:
                failed.append((path.name, b, out[-2000:]))
            s = summarise(out)
            info = s if info is None or s[3] > info[3] else info
        f, p, sk, w, sdf = info
        lines.append(f"| {path.name} | " + " | ".join(cells) + f" | {f} | {p} | {sk} | {w:.2g} | {sdf} |")
        print(lines[-1], flush=True)
    times, base = [], []
    for _ in range(3):
        times.append(run(["test", "examples/default.vol"])[2])
        base.append(run(["check", "examples/default.vol"])[2])
    load = os.getloadavg()
    lines += ["", f"`vdslc test examples/default.vol` (every backend, 100 points a field): median "
              f"{statistics.median(times):.1f} s of {[round(t, 1) for t in times]}; `vdslc check` "
              f"of the same file (start-up and checking alone): {statistics.median(base):.1f} s. "
              f"Load average {load[0]:.1f}, {os.cpu_count()} CPUs."]
    text = "\n".join(lines) + "\n"
    Path(a.output).parent.mkdir(parents=True, exist_ok=True)
    from vdsl.core.fileio import atomic_write_text
    atomic_write_text(a.output, text)
    print(text)
    for name, b, out in failed:
        print(f"--- {name} on {b}:\n{out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
