"""Lipschitz skipping (vdsl/scene/lipschitz.py): density samples and march seconds with the
occupancy grid alone, with the grid plus the Lipschitz skip where its cost model keeps it
("auto", the default), and with it forced on wherever a bound exists ("force"), C backend.

    .venv/bin/python benchmarks/lipschitz_bench.py [--repeats 3] [--only NAME]

Scenes: a benchmark scene of two small spheres' ramped union in a loose 4^3 box (grid at 32
and at 8 cells), examples/fig_2_2_union.vol, fig_2_6_shell.vol (sdf ramps in tight boxes) and
examples/default.vol (noise: no bound, expected unchanged). Every image is checked equal to
the grid-only one, bit for bit. Medians of --repeats renders of the compiled scene (compile
excluded; the three modes interleaved per repeat); march seconds = RenderStats.render_seconds.
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks._machine import load_line, machine_line  # noqa: E402
import vdsl  # noqa: E402
from vdsl.scene import skipping as S  # noqa: E402

TWO = """
sdf a = sphere(radius = 0.35, center = (-0.6, 0.2, 0))
sdf b = sphere(radius = 0.3, center = (0.5, -0.3, 0.3))
volume v { density = 4 * ramp(union(a, b), 0, 0.05); color = rgb(1, 0.8, 0.6)
           bounds = aabb((-2, -2, -2), (2, 2, 2)) }
light key { position = (3, 4, 5); color = rgb(1, 1, 1) * 8; shadow = march }
camera c { eye = (0.3, 0.5, 4); look_at = (0, 0, 0); fov = 45 deg }
render { width = 320; height = 240; step = 0.01; kappa = 4; transmittance = linear }
"""

SCENES = [("two spheres, 4^3 box, 32 cells", TWO, "<two>", 32),
          ("two spheres, 4^3 box, 8 cells", TWO, "<two>", 8),
          ("fig_2_2_union", None, "examples/fig_2_2_union.vol", 32),
          ("fig_2_6_shell", None, "examples/fig_2_6_shell.vol", 32),
          ("pyro.vol", None, "examples/pyro.vol", 32),
          ("default.vol", None, "examples/default.vol", 32)]


def measure(text, name, cells, repeats):
    """Per mode (grid, auto, force): (median march s, median samples, image, Lipschitz code
    compiled). The modes' renders are interleaved, repeat by repeat, so that a load change on
    a shared machine hits them alike."""
    from vdsl.scene.prelude import prelude_and_data
    modes = (False, True, "force")
    progs = [S.with_skipping(vdsl.loads(text, name=name), True, cells, m) for m in modes]
    active = ["VDSL_HAS_LIPSCHITZ 1" in prelude_and_data(p, "c")[0] for p in progs]
    for p in progs:
        vdsl.render(p, backend="c")                 # compile (cached) and warm up
    secs = [[] for _ in modes]
    samples = [[] for _ in modes]
    imgs = [None] * len(modes)
    for _ in range(repeats):
        for i, p in enumerate(progs):
            img = vdsl.render(p, backend="c")
            secs[i].append(img.stats.render_seconds)
            samples[i].append(img.stats.samples)
            imgs[i] = img.rgba
    return [(statistics.median(secs[i]), statistics.median(samples[i]), imgs[i], active[i])
            for i in range(len(modes))]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", default=None)
    a = ap.parse_args(argv)
    print(machine_line())
    print(load_line())
    print(f"| scene | mode | Lipschitz code | density samples | march s (median of {a.repeats}) "
          "| samples vs grid | time vs grid | image = grid |")
    print("|---|---|---|---|---|---|---|---|")
    for label, text, path, cells in SCENES:
        if a.only and a.only not in label:
            continue
        if text is None:
            text = (ROOT / path).read_text()
            path = str(ROOT / path)
        res = measure(text, path, cells, a.repeats)
        base = res[0]
        for mode, (s, n, rgba, active) in zip(("grid", "grid + Lipschitz (auto)",
                                               "grid + Lipschitz (force)"), res):
            print(f"| {label} | {mode} | {'yes' if active else 'no'} | {n:,.0f} | {s:.3f} | "
                  f"{n / base[1]:.3f} | {s / base[0]:.3f} | {np.array_equal(rgba, base[2])} |",
                  flush=True)
    print(load_line())


if __name__ == "__main__":
    main()
