"""Prospero 1024^2 brute force, each backend's frame against the plain-gcc peer, interleaved.

    .venv/bin/python benchmarks/prospero_ratio.py [--n 1024] [--rounds 15] [--threads 1,2]
                                                  [--backends c,llvm,opencl]

On a shared, noisy machine two medians taken minutes apart can differ by 1.5x, so here every
round calls each backend and the peer once, one after the other, and the ratio is of the
medians over the rounds (every call of a round sees the same load). Threads: the vdsl backends'
split_run and the peer's OpenMP team, both set per run (a fresh process per thread count).
The peer is prospero_bench.gcc_peer (straight-line C, gcc -O3 -march=native -ffast-math
-fopenmp), built cold in the same run.
"""
from __future__ import annotations

import argparse
import ctypes
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def one_run(n: int, rounds: int, threads: int, backends: list[str]) -> dict:
    os.cpu_count = lambda: threads      # split_run's thread count (this process only)
    import numpy as np

    from benchmarks.prospero_bench import gcc_peer, load
    from vdsl.backends import tiles
    prog = load()
    pts = tiles.pixel_points(n)
    work = Path(tempfile.mkdtemp(prefix="prospero-ratio-"))
    peer = gcc_peer(n, repeats=1, workdir=work)
    lib = ctypes.CDLL(str(work / "peer.so"))
    lib.prospero_peer.argtypes = [ctypes.c_int, ctypes.c_void_p]
    img = np.empty((n, n), np.float32)
    calls = {}
    for be in backends:
        f = prog.field("prospero", backend=be)
        f(pts)                          # compiles, warms up (PoCL: the launch size's code)
        calls[be] = (lambda f=f: f(pts))
    calls["peer"] = lambda: lib.prospero_peer(n, img.ctypes.data)
    times = {k: [] for k in calls}
    for _ in range(rounds):
        for k, call in calls.items():
            t = time.perf_counter()
            call()
            times[k].append(time.perf_counter() - t)
    med = {k: statistics.median(v) for k, v in times.items()}
    return {"threads": threads, "median_s": med, "ratio": {k: v / med["peer"] for k, v in med.items()},
            "peer_compile_s": peer["compile_s"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--backends", default="c,llvm,opencl")
    ap.add_argument("--one", type=int, default=0, help=argparse.SUPPRESS)   # the child run
    args = ap.parse_args(argv)
    backends = args.backends.split(",")
    if args.one:
        os.environ["OMP_NUM_THREADS"] = str(args.one)
        print(json.dumps(one_run(args.n, args.rounds, args.one, backends)))
        return
    from benchmarks._machine import load_line, machine_line
    print(machine_line())
    print(f"  {load_line()}")
    print(f"Prospero {args.n}^2, {args.rounds} interleaved rounds; medians, ratio to the gcc peer")
    for th in (int(t) for t in args.threads.split(",")):
        env = dict(os.environ, OMP_NUM_THREADS=str(th))
        out = subprocess.run([sys.executable, __file__, "--one", str(th), "--n", str(args.n),
                              "--rounds", str(args.rounds), "--backends", args.backends],
                             env=env, capture_output=True, text=True)
        if out.returncode:
            print(out.stderr[-2000:])
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        cells = ", ".join(f"{k} {r['median_s'][k] * 1e3:.1f} ms ({r['ratio'][k]:.2f}x)"
                          for k in [*backends, "peer"])
        print(f"  {th} thread(s): {cells}")
    print(f"  {load_line()}")


if __name__ == "__main__":
    main()
