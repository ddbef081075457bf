"""Children per second: 1,000,000 children from 10,000 guides, per walk algorithm (and the
fills), median of repeated runs. `python benchmarks/particles_bench.py [--repeat N]`."""
from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

import vdsl

METHODS = {
    "random_walk (cartesian)": "random_walk(step = 0.01)",
    "random_walk (correlated 0.9)": "random_walk(step = 0.01, mixin = 0.9)",
    "random_walk (spherical)": "random_walk(step = 0.01, spherical = true)",
    "levy_flight": "levy_flight(mu = 2.2, min = 0.001)",
    "directed_walk": "directed_walk(step = 0.01, direction = (0, 0, 1))",
    "surface_walk (sdf sphere)": "surface_walk(field = ball, step = 0.01)",
    "fill_walk (sdf sphere)": "fill_walk(field = ball, step = 0.01)",
    "sphere_fill": "sphere_fill(radius = 0.05)",
    "box_fill": "box_fill",
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--guides", type=int, default=10_000)
    ap.add_argument("--count", type=int, default=100)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    g = {"position": rng.normal(size=(a.guides, 3)) * 0.3, "radius": np.full(a.guides, 0.05)}
    print(f"load average {os.getloadavg()[0]:.2f}; {a.guides} guides x {a.count} children")
    for label, m in METHODS.items():
        src = (f"particles g = external()\nsdf ball = sphere(radius = 1)\n"
               f"particles k = children(g, count = {a.count}, method = {m}, radius = 0.3 * radius / pow(count, 1/3))")
        times = []
        for _ in range(a.repeat):
            prog = vdsl.loads(src, particles={"g": g})
            t = time.perf_counter()
            n = len(prog.particles("k")["position"])
            times.append(time.perf_counter() - t)
        med = statistics.median(times)
        print(f"{label:30s} {n:>9d} children  {med:7.3f} s  {n / med / 1e6:6.2f} M children/s")


if __name__ == "__main__":
    main()
