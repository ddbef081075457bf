"""128^3 meepzoid solves to a relative residual of 1e-5 (docs/meepzoids.md "Performance").

    .venv/bin/python benchmarks/meepzoid_bench.py [n] [threads]

omega = 0.3 * (sin 2y, cos 1.5x, sin z) over [-1, 1]^3. Least squares: median of 5 solves
(its residual is round-off). The seed's iteration (N = 1, J = 1, multicolour): sweeps until the
sweep-to-sweep relative residual < 1e-5, with time per sweep. Prints peak RSS growth too."""
from __future__ import annotations

import resource
import statistics
import sys
import time

import numpy as np

from vdsl.runtime import meepzoid as mz


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 128
    threads = int(sys.argv[2]) if len(sys.argv) > 2 else 2
    box = mz.Box.from_bounds((-1,) * 3, (1,) * 3, 2 / n)
    P = box.positions()
    w = 0.3 * np.stack([np.sin(2 * P[..., 1]), np.cos(1.5 * P[..., 0]), np.sin(P[..., 2])], -1)
    del P
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    ts = []
    for _ in range(5):
        t = time.perf_counter()
        X = mz.least_squares(box, w, workers=threads)
        ts.append(time.perf_counter() - t)
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(f"least_squares {n}^3 threads={threads}: median {statistics.median(ts):.3f} s "
          f"(min {min(ts):.3f}), edge misfit {mz.edge_misfit(box, X, w):.3e}, "
          f"peak RSS +{(rss1 - rss0) / 1024:.0f} MiB (omega alone {w.nbytes / 2**20:.0f} MiB)")
    t = time.perf_counter()
    r = mz.iterate(box, w, N=1, J=1, iterations=200000, tolerance=1e-5, threads=threads)
    dt = time.perf_counter() - t
    rss2 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(f"iterate N=1 J=1 multicolor {n}^3 threads={threads}: {r.sweeps} sweeps to "
          f"{r.residuals[-1]:.2e}, {dt:.1f} s ({1e3 * dt / r.sweeps:.1f} ms/sweep), "
          f"max |X_it - X_ls| {np.abs(r.X - X).max():.3e}, peak RSS +{(rss2 - rss0) / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
