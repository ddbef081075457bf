"""Appendix B's comparison on this machine: dense vs block-sparse grids, memory and render time.

A wisp-like noisy sphere (a pyroclastic displacement) is stamped into dense, one-level and
two-level grids (block 4, as appendix B recommends) at several resolutions, and rendered by the C
marcher with the gridded density; we report the grid's bytes, the fraction of voxels allocated
and the render time (median of 3). Not a test: `python benchmarks/appendix_b.py [--quick]`.
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import vdsl
from vdsl.ir import gridref

SCENE = """
sdf ball = sphere(radius = 0.5)
scalar n = fractal(perlin(seed = 2), octaves = 3, roughness = 0.5, frequency = 3)
scalar puff = ball + 0.25 * abs(n)
scalar g = stamp(ramp(puff, 0, 0.05), grid = {grid}, bounds = aabb((-1, -1, -1), (1, 1, 1)))
volume v {{ density = g; emission = rgb(1, 1, 1); bounds = aabb((-1, -1, -1), (1, 1, 1)) }}
camera c {{ eye = (0, 0, 3); look_at = (0, 0, 0); fov = 45 deg; aspect = 1 }}
render {{ width = 128; height = 128; step = {step}; kappa = 4 }}
"""

GRIDS = {"dense": "dense(voxel = {v})", "sparse1 B=4": "sparse(voxel = {v}, block = 4, levels = 1)",
         "sparse2 B=4": "sparse(voxel = {v}, block = 4, levels = 2)"}


def run(quick: bool = False):
    sizes = [100, 200] if quick else [100, 200, 400]
    rows = []
    for n in sizes:
        voxel = 2.0 / n
        for name, spec in GRIDS.items():
            if name == "dense" and n > 400:
                continue
            src = SCENE.format(grid=spec.format(v=voxel), step=voxel)
            t0 = time.perf_counter()
            prog = vdsl.loads(src, name=f"appendix_b_{n}")
            vdsl.render(prog, backend="c", width=8, height=8)     # stamps and compiles
            stamp_s = time.perf_counter() - t0
            grid = gridref.grid(len(gridref._grids) - 1)
            times = []
            for _ in range(1 if quick else 3):
                t = time.perf_counter()
                vdsl.render(prog, backend="c")
                times.append(time.perf_counter() - t)
            rows.append(dict(n=n, grid=name, bytes=grid.nbytes, fraction=grid.fraction_allocated,
                             stamp_s=stamp_s, render_s=statistics.median(times)))
            print(rows[-1], flush=True)
    return rows


def markdown(rows) -> str:
    out = ["| grid | structure | MB | voxels allocated | render (median of 3) | vs dense |",
           "|---|---|---:|---:|---:|---:|"]
    dense = {r["n"]: r for r in rows if r["grid"] == "dense"}
    for r in rows:
        d = dense.get(r["n"])
        ratio = f"{r['render_s'] / d['render_s']:.2f}×, {r['bytes'] / d['bytes']:.3f}× memory" if d else "-"
        out.append(f"| {r['n']}³ | {r['grid']} | {r['bytes'] / 2**20:.2f} | {100 * r['fraction']:.2f}% | "
                   f"{r['render_s'] * 1e3:.0f} ms | {ratio} |")
    return "\n".join(out)


def main(quick: bool = False, out_dir=None):
    rows = run(quick)
    md = markdown(rows)
    print(md)
    if out_dir:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        (Path(out_dir) / "appendix_b.md").write_text(md + "\n")
    return rows


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("-o", "--out", default="out/bench")
    a = ap.parse_args()
    main(a.quick, a.out)
