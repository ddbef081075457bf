"""VDB read/write: vdsl's reader and writer (vdsl/formats/vdb/) against OpenVDB's own, on a
512^3 fog volume of about 36 M active voxels, at equal compression, in the same run.

    .venv/bin/python benchmarks/vdb_bench.py [--runs 3] [--n 512]

The grid: a fog sphere of radius 0.4 * n voxels, density 1 - r^2/R^2 (36.0 M active voxels,
75,912 leaves at n = 512), written by OpenVDB 10 (the system python's pyopenvdb). OpenVDB's
figures: `pyopenvdb.read`/`write` (Blosc, its default; OPENVDB_DISABLE_DELAYED_LOAD=1 so that
read loads every leaf, as vdsl's does) and, per compression, the read and write times
`vdb_tool` reports for its own `io::File` calls. vdsl's: read_vdb / write_vdb of the same
grid and compression. Medians of --runs runs. Compressions: raw (no compression), active
(active-mask only: vdsl's "none"), zip (+ active mask; the grid written as class "unknown",
since OpenVDB does not zip fog volumes), blosc (+ active mask).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks._machine import load_line, machine_line  # noqa: E402

SYSTEM_PYTHON = "/usr/bin/python3"
OURS = {"raw": "raw", "active": "none", "zip": "zip", "blosc": "blosc"}   # vdb_tool codec -> ours

MAKE = r'''
import sys, time, json, numpy as np, pyopenvdb as vdb
n, out, runs = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
R = 0.4 * n
x = np.arange(n, dtype=np.float32) - n / 2 + 0.5
a = np.empty((n, n, n), np.float32)
for i in range(n):          # slab by slab: 1 GiB less than the whole expression at once
    a[i] = np.maximum(0, 1 - (x[i] ** 2 + x[:, None] ** 2 + x[None, :] ** 2) / R ** 2)
g = vdb.FloatGrid(); g.name = "density"; g.gridClass = vdb.GridClass.FOG_VOLUME
g.copyFromArray(a, ijk=(0, 0, 0), tolerance=0)
del a
g.transform = vdb.createLinearTransform(voxelSize=1.0 / n)
w, r = [], []
for k in range(runs):
    t = time.perf_counter(); vdb.write(out, grids=[g]); w.append(time.perf_counter() - t)
for k in range(runs):
    t = time.perf_counter(); h = vdb.read(out, "density"); r.append(time.perf_counter() - t)
    assert h.activeVoxelCount() == g.activeVoxelCount()
print(json.dumps(dict(active=g.activeVoxelCount(), leaves=g.leafCount(), write=w, read=r)))
'''


def _vdb_tool(args) -> dict:
    r = subprocess.run(["vdb_tool", *args], capture_output=True, text=True, check=True)
    text = r.stdout + r.stderr
    out = {}
    # "completed in 30.9 milliseconds" or "completed in 1 second and 684.2 milliseconds (1684.2ms)"
    for line in text.splitlines():
        m = re.search(r"(Reading|Writing) VDB grid\(s\).*completed in (.*)$", line)
        if not m:
            continue
        t = re.search(r"\(([0-9.]+)ms\)", m.group(2)) or re.match(r"([0-9.]+) milli", m.group(2))
        if t:
            out.setdefault(m.group(1), []).append(float(t.group(1)) / 1e3)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--n", type=int, default=512)
    a = ap.parse_args(argv)
    from vdsl.formats.vdb import read_vdb, write_vdb
    tmp = Path(tempfile.mkdtemp(prefix="vdb_bench."))
    try:
        print(machine_line())
        print(load_line())
        base = tmp / "base.vdb"
        env = dict(os.environ, OPENVDB_DISABLE_DELAYED_LOAD="1")
        peer = json.loads(subprocess.run([SYSTEM_PYTHON, "-c", MAKE, str(a.n), str(base), str(a.runs)],
                                         capture_output=True, text=True, check=True, env=env).stdout)
        print(f"grid: {a.n}^3 fog sphere, {peer['active']:,} active voxels, {peer['leaves']:,} leaves")
        g = read_vdb(base, "density")
        rows = []
        med = statistics.median
        # pyopenvdb (Blosc): its read and write, and ours of the same grid and compression
        ours_r = []
        for _ in range(a.runs):
            t = time.perf_counter(); read_vdb(base, "density"); ours_r.append(time.perf_counter() - t)
        ours_w = []
        for _ in range(a.runs):
            t = time.perf_counter(); write_vdb(tmp / "ours.vdb", [g], compression="blosc")
            ours_w.append(time.perf_counter() - t)
        rows.append(("blosc (pyopenvdb.read/write)", med(peer["read"]), med(ours_r),
                     med(peer["write"]), med(ours_w), base.stat().st_size, (tmp / "ours.vdb").stat().st_size))
        if shutil.which("vdb_tool"):
            plain = tmp / "plain.vdb"      # class unknown: OpenVDB zips only such grids
            g.grid_class = "unknown"
            write_vdb(plain, [g], compression="raw")
            g.grid_class = "fog volume"
            for codec, ours in OURS.items():
                tool = "none" if codec == "raw" else codec
                src = plain if codec == "zip" else base
                theirs = tmp / f"theirs_{codec}.vdb"
                tw, tr, ow, orr = [], [], [], []
                for _ in range(a.runs):
                    tw += _vdb_tool(["-read", str(src), "delayed=false", "-write", f"codec={tool}",
                                     str(theirs)]).get("Writing", [])
                    tr += _vdb_tool(["-read", str(theirs), "delayed=false"]).get("Reading", [])
                gg = read_vdb(src, "density")
                mine = tmp / f"ours_{codec}.vdb"
                for _ in range(a.runs):
                    t = time.perf_counter(); write_vdb(mine, [gg], compression=ours)
                    ow.append(time.perf_counter() - t)
                    t = time.perf_counter(); read_vdb(theirs, "density")
                    orr.append(time.perf_counter() - t)
                rows.append((f"{codec} (vdb_tool)", med(tr), med(orr), med(tw), med(ow),
                             theirs.stat().st_size, mine.stat().st_size))
        print()
        print("| compression (OpenVDB's timer) | OpenVDB read s | vdsl read s | ratio | "
              "OpenVDB write s | vdsl write s | ratio | OpenVDB MB | vdsl MB |")
        print("|---|---|---|---|---|---|---|---|---|")
        for name, tr, orr, tw, ow, ts, osz in rows:
            print(f"| {name} | {tr:.3f} | {orr:.3f} | {orr / tr:.2f} | {tw:.3f} | {ow:.3f} | "
                  f"{ow / tw:.2f} | {ts / 1e6:.1f} | {osz / 1e6:.1f} |")
        print(f"\nmedians of {a.runs} runs; ratio = vdsl / OpenVDB (< 2 is the target)")
        # the mapping into vdsl's grids (not part of the file format): informational
        from vdsl.runtime.vdbgrid import grids_from_vdb, vdb_from_grids
        t = time.perf_counter(); grids = grids_from_vdb(g); t1 = time.perf_counter() - t
        t = time.perf_counter(); vdb_from_grids(grids, "density"); t2 = time.perf_counter() - t
        print(f"VdbGrid -> vdsl Grid (sparse1): {t1:.2f} s; vdsl Grid -> VdbGrid: {t2:.2f} s")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
