"""What each scene effect costs: one pyroclastic sphere rendered with one effect changed at a
time, timed against the emission-only base measured in the same run.

    .venv/bin/python benchmarks/effects_bench.py [--repeats 5] [--size 160x90] [--no-doc]

Every variant is its own .vol text (the compiler emits only the effects a scene asks for, so
each variant is a different kernel); each is compiled and rendered once untimed (compile, and
the DSM's first build, are not counted), then `--repeats` rounds render every variant in turn
(interleaved, so that drift on a shared machine hits all rows alike). Times are the wall time of
vdsl.render (C backend, 2 threads), medians over the rounds. The table goes to the section
"Effects" of docs/performance.md (replaced in place, the rest of the page untouched).
"""
from __future__ import annotations

import argparse
import re
import statistics
import sys
import time
from pathlib import Path

try:                      # imported as benchmarks.<name>, or run as a script from benchmarks/
    from ._machine import describe, load_line, machine_line, write_section
except ImportError:
    from _machine import describe, load_line, machine_line, write_section

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import vdsl  # noqa: E402

DOC = ROOT / "docs" / "performance.md"

FIELDS = """\
sdf    ball = sphere(radius = 0.8)
scalar n    = fractal(perlin(seed = 7), octaves = 4, roughness = 0.5, frequency = 2.0, fjump = 2.1)
scalar pyro = ball + 0.4 * abs(n(cpt(ball)))^0.7
camera main {{ eye = (0, 0.3, 3.6); look_at = (0, 0, 0); fov = 40 deg; near = 0.5; far = 10 }}
"""
BOUNDS = "aabb((-1.22, -1.22, -1.22), (1.22, 1.22, 1.22))"
CONST_COLOR = "rgb(0.9, 0.85, 0.8)"
VARYING_COLOR = "rgb(0.9, 0.85, 0.8) * (0.5 + 0.5 * ramp(pyro, 0, 0.3))"
KEY = "light key {{ position = (3, 4, 4); color = rgb(1, 1, 1) * 12; shadow = {shadow} }}"
FILL = "light fill { position = (-4, 1, 3); color = rgb(0.6, 0.7, 1) * 6; shadow = march }"

# name, what changes, reference row for the "vs ref" column, scene options
VARIANTS = [
    ("base", "emission only: no light, constant transmittance, no jitter", None, {}),
    ("+1 light, march shadow", "one point light, secondary-march shadows (eq. 3.5), isotropic", "base",
     {"lights": ["march"]}),
    ("+1 light, DSM shadow", "the same light with a deep shadow map, voxel 0.05 (eqs. 3.29-3.30)",
     "+1 light, march shadow", {"lights": ["dsm(voxel = 0.05)"]}),
    ("+2 lights, march", "a second light, both with march shadows", "+1 light, march shadow",
     {"lights": ["march"], "fill": True}),
    ("phase hg(0.4)", "1 light (march) with Henyey-Greenstein (eq. 3.8)", "+1 light, march shadow",
     {"lights": ["march"], "phase": "hg(0.4)"}),
    ("phase ff(4, 1.1)", "1 light (march) with Fournier-Forand (eqs. 3.9-3.12)", "+1 light, march shadow",
     {"lights": ["march"], "phase": "ff(4, 1.1)"}),
    ("transmittance linear", "base with eq. 3.26", "base", {"transmittance": "linear"}),
    ("transmittance sampled(4)", "base with eqs. 3.27-3.28, 4 samples", "base",
     {"transmittance": "sampled(4)"}),
    ("jitter", "base with a hashed lattice offset per pixel", "base", {"jitter": True}),
    ("varying colour", "1 light (march), c^S a field (evaluated per lit sample)", "+1 light, march shadow",
     {"lights": ["march"], "color": VARYING_COLOR}),
]


def scene_text(width, height, lights=(), fill=False, phase=None, transmittance=None, jitter=False,
               color=CONST_COLOR) -> str:
    emission = "" if lights else "; emission = rgb(0.9, 0.85, 0.8)"
    vol = f"volume puff {{ density = ramp(pyro, 0, 0.05); color = {color}{emission}; bounds = {BOUNDS} }}"
    ls = [KEY.format(shadow=s) for s in lights] + ([FILL] if fill else [])
    r = [f"width = {width}", f"height = {height}", "step = 0.02", "kappa = 8"]
    if phase:
        r.append(f"phase = {phase}")
    if transmittance:
        r.append(f"transmittance = {transmittance}")
    if jitter:
        r.append("jitter = true")
    return "\n".join([FIELDS.format(), vol, *ls, "render { " + "; ".join(r) + " }"]) + "\n"


def machine() -> str:
    return describe()


def run(width: int, height: int, repeats: int):
    progs = {}
    for name, _, _, opts in VARIANTS:
        progs[name] = vdsl.loads(scene_text(width, height, **opts), name=f"effects_{len(progs)}.vol")
        t = time.perf_counter()
        vdsl.render(progs[name], backend="c")                 # compile + warm (untimed)
        print(f"warm {name:<26} {time.perf_counter() - t:6.2f} s", file=sys.stderr, flush=True)
    times = {name: [] for name in progs}
    for _ in range(repeats):
        for name, prog in progs.items():
            t = time.perf_counter()
            vdsl.render(prog, backend="c")
            times[name].append(time.perf_counter() - t)
    return {name: statistics.median(ts) for name, ts in times.items()}, times


def table(med, times, width, height, repeats, loads=None) -> str:
    base = med["base"]
    lines = ["## Effects", "",
             "Generated by `benchmarks/effects_bench.py` (`.venv/bin/python benchmarks/effects_bench.py "
             f"--repeats {repeats}`); not a test.", "",
             f"Machine: {machine()}; C backend, 2 threads. A shared VM: compare rows of one run"
             + (f" ({loads[0]} at the start, {loads[1]} at the end)." if loads else "."), "",
             f"Scene: one pyroclastic sphere (sphere(0.8) + 0.4 |fractal(perlin, 4 octaves)(cpt)|^0.7, "
             f"density ramp(f, 0, 0.05)), {width}×{height}, step 0.02, kappa 8, bounds ±1.22. Each row "
             "changes one effect of the scene (a different generated kernel: only what the scene asks "
             "for is compiled in); times are the wall time of `vdsl.render` after an untimed first "
             f"render (compile and grid stamping excluded; a DSM is rebuilt on every render and is "
             f"included), medians of {repeats} interleaved rounds. The ratio is to the base measured in "
             "the same run; \"vs ref\" is to the row the effect is added to.", "",
             "| variant | what changes | median s | × base | ref | × ref |",
             "|---|---|---:|---:|---|---:|"]
    for name, what, ref, _ in VARIANTS:
        r = f"{med[name] / med[ref]:.2f}" if ref else "–"
        lines.append(f"| {name} | {what} | {med[name]:.3f} | {med[name] / base:.2f} | {ref or '–'} | {r} |")
    spread = max((max(t) - min(t)) / statistics.median(t) for t in times.values())
    lines += ["", f"Largest spread (max − min) / median of one row over the rounds: {spread:.0%}. "
              "A ratio closer to 1 than that spread (e.g. the phase functions and the varying colour "
              "against one march-shadowed light, whose cost is the secondary march per lit sample) "
              "is within the noise of this machine.", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--size", default="160x90")
    ap.add_argument("--no-doc", action="store_true", help="print the table, leave docs/ alone")
    args = ap.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    print(machine_line(), file=sys.stderr, flush=True)
    load0 = load_line()
    med, times = run(width, height, max(3, args.repeats))
    text = table(med, times, width, height, max(3, args.repeats), (load0, load_line()))
    print(text)
    if not args.no_doc:
        write_section(DOC, text)
        print(f"wrote the section Effects of {DOC.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
