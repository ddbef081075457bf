"""The gallery: every examples/fig_*.vol and examples/particles_*.vol rendered at its own
settings, plus the phase-function plots of the seed's figs. 3.1-3.2, written to
docs/images/gallery/ and docs/gallery.md.

    .venv/bin/python benchmarks/gallery.py [--repeats 3] [--only fig_2_1_sphere ...]
    make gallery

Each figure is rendered `--repeats` times with the C backend (2 threads); the first render
compiles the scene (and stamps its grids), the reported render time is the median of all the
repeats (so with 3 it is a warm render), the compile time is reported apart. The phase plots
use the marcher's own C phase functions (the test hook tests/runtime/_march_helpers.phase) and
need matplotlib (the optional `plots` extra); without it they are skipped with a note.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

try:                      # imported as benchmarks.<name>, or run as a script from benchmarks/
    from ._machine import describe
except ImportError:
    from _machine import describe

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import vdsl  # noqa: E402

EXAMPLES = ROOT / "examples"
IMAGES = ROOT / "docs" / "images" / "gallery"
PAGE = ROOT / "docs" / "gallery.md"

# name -> (seed figure, the seed's caption, what the script shows)
FIGURES = {
    "fig_2_1_sphere": ("fig. 2.1", "Volume render of the implicit function of a sphere.",
                       "sphere(1) as density ramp(f, 0, 0.1) (eqs. 2.1, 2.17)"),
    "fig_t2_1_implicit_library": ("table 2.1", "Equations for a few useful implicit functions.",
                                  "all nine implicit functions, 3 x 3; plane and cylinder cut by their bounds"),
    "fig_2_2_union": ("fig. 2.2", "CSG union of two spheres.", "union = max (eq. 2.4)"),
    "fig_2_3_intersection": ("fig. 2.3", "CSG intersection of two spheres.", "intersect = min (eq. 2.5)"),
    "fig_2_4_cutout": ("fig. 2.4", "CSG cutout of one sphere from another.", "cutout = min(f, -g) (eq. 2.6)"),
    "fig_2_5_blend": ("fig. 2.5", "Left: a torus and box, unioned together. Right: the Blinn blend of the torus and box.",
                      "union (eq. 2.4) beside blinn(s = 0.1, beta = 1) (eqs. 2.12-2.14)"),
    "fig_2_6_shell": ("fig. 2.6", "A shell sphere, cut away to show the thickness of the shell.",
                      "shell(sphere, 0.16) (eq. 2.15) minus the octant facing the camera"),
    "fig_4_2_stamped_blends": ("fig. 4.2", "Multiple spheres stamped into a volume with various selections of blending operation.",
                               "three spheres, algorithm 4 with add, replace, max, min, alpha(0.5), each stamped into a sparse grid (voxel 0.03)"),
    "fig_11_1_pyroclastic_spheres": ("fig. 11.1", "Examples of classic pyroclastically displaced implicit spheres.",
                                     "eq. 11.3 with three noises"),
    "fig_11_2_pyro_displacement_signs": ("fig. 11.2", "Pyroclastic displacement of a sphere using (a) positive displacement; (b) negative displacement; (c) both.",
                                         "+A|N|, -A|N|, +A N (eq. 11.3 and variants)"),
    "fig_11_3_pyro_gamma": ("fig. 11.3", "Pyroclastic displacement as a function of gamma: 0.2, 1, 2.",
                            "A|N|^gamma, gamma = 0.2, 1, 2 (eq. 11.5)"),
    "fig_11_4_pyro_torus_box": ("fig. 11.4", "Implicit surfaces and their pyroclastic displacements. (a) Torus; (b) Box.",
                                "g + A|N(inpt(g))|^gamma (eq. 11.8, algorithm 5)"),
    "fig_11_5_cumulo": ("fig. 11.5", "Cumulus clouds with multiple layers of bumps.",
                        "three layers of pyroclastic displacement, each on the NPT of the previous (section 11.3)"),
    "fig_11_6_ppt_sphere": ("fig. 11.6", "Pyroclastic sphere generated from a PPT with Perlin noise normal displacement.",
                            "f(X), X = x + |N(n)|^gamma n (eq. 11.9)"),
    "fig_11_7_ppt_torus": ("fig. 11.7", "Pyroclastic torus generated from a PPT with Perlin noise normal displacement.",
                           "f(X), X = x + |N(inpt(f))|^gamma grad f/|grad f| (eq. 11.11)"),
    # particles (issue 17): seed 4.6's particle stamping, appendix A's child algorithms
    "particles_fill_puffs": ("4.6, appendix A", "Children filling each guide (the first child example), stamped as puffs.",
                             "sphere_fill children inside each guide of examples/data/guides.ply, ramp(sphere) puffs, blend add"),
    "particles_cauliflower": ("appendix A", "Cauliflowers: bumps on bumps.",
                              "cauliflower(clumps = 6, levels = 2) children stamped as sphere distances, union (max) in a 3-voxel band"),
    "particles_curves": ("appendix A", "Curves in space, a pulse travelling along them with frame.",
                         "helical curve children whose radius is a pulse in arclength - frame, blend max"),
    "particles_walks": ("appendix A", "Random walks and Levy flights.",
                        "a correlated random walk and a Levy flight per guide, puffs with blend add weighted by position"),
    "particles_implicit": ("appendix A", "Walking on an implicit surface and filling its inside.",
                           "surface_walk children on a sphere (rotated ellipsoid puffs, max) and implicit_fill children inside a torus (add)"),
    "particles_wisps_frustum": ("fig. 4.1, 4.3", "A wisp frame: fine particles in a frustum grid matching the camera.",
                                "correlated-walk children splatted (trilinear) into frustum(res = (160, 90, 96)) (eqs. 4.3-4.6)"),
    # meepzoids (issue 18): seed 11.4's "Noisy Meepzoids", beside figs. 11.6-11.7
    "meepzoid_sphere": ("11.4", "Noisy meepzoids (the seed's empty subsection), beside fig. 11.6.",
                        "sphere(X), X = meepzoid(omega = 1.2 fractal Perlin), least squares on 87^3 nodes (docs/meepzoids.md)"),
    "meepzoid_torus": ("11.4", "Noisy meepzoids, beside fig. 11.7.",
                       "torus sdf at X = meepzoid(omega = fractal Perlin), the seed's iteration eq. 11.20, 54x34x54 nodes, 600 sweeps (docs/meepzoids.md)"),
}


def machine() -> str:
    return describe()


def settings_of(prog) -> dict:
    c = prog.checked
    r = c.render
    ph = r.phase
    phase = ("isotropic" if ph.kind == "isotropic" else f"hg({ph.g:g})" if ph.kind == "hg"
             else f"ff({ph.mu:g}, {ph.n:g})")
    tr = r.transmittance
    trans = f"sampled({tr.samples})" if tr.kind == "sampled" else tr.kind
    lights = []
    for l in c.lights:
        sh = l.shadow.kind if l.shadow.kind != "dsm" else f"dsm(voxel = {l.shadow.voxel:g})"
        lights.append(f"{l.name}: {sh}")
    return {"size": f"{r.width}x{r.height}", "step": f"{r.step:g}", "kappa": f"{r.kappa:g}",
            "phase": phase, "transmittance": trans, "jitter": "yes" if r.jitter else "no",
            "volumes": str(len(c.volumes)),
            "lights": ", ".join(lights) if lights else "none (emission only)"}


def render_figure(path: Path, repeats: int) -> dict:
    prog = vdsl.load(path)
    times, img, compile_s = [], None, 0.0
    for i in range(repeats):
        t = time.perf_counter()
        img = vdsl.render(prog, backend="c")
        times.append(time.perf_counter() - t)
        if i == 0:
            compile_s = img.timings.phases.get("compile", 0.0)
    ph = img.timings.phases
    out = IMAGES / f"{path.stem}.png"
    img.write_png(out)
    a = img.rgba[..., 3]
    return {"name": path.stem, "png": out, "median": statistics.median(times), "times": times,
            "compile": compile_s, "dsm": ph.get("dsm", 0.0), "march": ph.get("march", 0.0),
            "settings": settings_of(prog), "alpha_max": float(a.max()),
            "finite": bool(np.all(np.isfinite(img.rgba))), "nan": img.nan_report}


def phase_plots() -> list[tuple[str, str, str]] | str:
    """Figs. 3.1 and 3.2 from the C phase functions; a note string if matplotlib is absent."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "matplotlib is not installed (pip install '.[plots]'): figs. 3.1-3.2 were not plotted."
    from tests.runtime._march_helpers import phase   # the marcher's C phase functions (a test hook)
    theta = np.linspace(0.0, 180.0, 1441)
    theta[0] = 0.05                       # FF is infinite (integrably) at theta = 0
    cos_t = np.cos(np.radians(theta))
    def plot(curves, ylabel, title, name):
        fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
        for label, values in curves:
            ax.semilogy(theta, values, label=label)
        ax.set_xlabel("scattering angle θ (degrees)")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.tight_layout()
        path = IMAGES / name
        fig.savefig(path)
        plt.close(fig)
        return path

    hg = plot([(f"g = {g:g}", phase("hg", cos_t, g)) for g in (0.99, 0.5, -0.5, -0.99)],
              "P(cos θ)  (1/sr)", "Henyey-Greenstein (eq. 3.8)", "fig_3_1_hg_phase.png")
    ff = plot([(f"μ = {mu:g}, n = 1.05", phase("ff", cos_t, mu, 1.05)) for mu in (3.5, 4.0, 4.5)],
              "P(θ)  (1/sr)", "Fournier-Forand (eqs. 3.9-3.12)", "fig_3_2_ff_phase.png")
    return [("fig. 3.1", "The Henyey Greenstein phase function for g = 0.99, 0.5, -0.5, -0.99.", hg),
            ("fig. 3.2", "The Fournier-Forand phase function for mu = 3.5, 4, 4.5 (the seed's "
             "0.35-0.5 is a typo, docs/marcher.md §6), n = 1.05; Petzold's data are not reproduced.", ff)]


def write_page(results: list[dict], plots, repeats: int, total: float):
    rel = lambda p: p.relative_to(PAGE.parent).as_posix()
    lines = ["# Gallery", "",
             "Generated by `make gallery` (`benchmarks/gallery.py`): every `examples/fig_*.vol` "
             "and `examples/particles_*.vol` "
             "rendered with the C backend at its own settings, and the phase-function plots of "
             "chapter 3. Each script's header comment says what it shows and which equations it uses.",
             "",
             f"Machine: {machine()}. Render time: the median of {repeats} renders of the whole "
             "image (2 threads; the first render also compiles, its compile time is given apart; builds cached on disk by an earlier run show about 0). "
             "This is a shared VM: times move by up to 2x between runs.",
             f"Total wall time of this gallery run: {total:.0f} s.", "",
             "| figure | script | seed | render s (median) | compile s | DSM s | march s |",
             "|---|---|---|---:|---:|---:|---:|"]
    for r in results:
        seed = FIGURES.get(r["name"], ("-",))[0]
        lines.append(f"| [{r['name']}](#{r['name'].replace('_', '-')}) | `examples/{r['name']}.vol` | {seed} | "
                     f"{r['median']:.2f} | {r['compile']:.2f} | {r['dsm']:.2f} | {r['march']:.2f} |")
    lines.append("")
    for r in results:
        seed, caption, what = FIGURES.get(r["name"], ("-", "-", "-"))
        s = r["settings"]
        lines += [f"## {r['name']}", "",
                  f"![{r['name']}]({rel(r['png'])})", "",
                  (f"Reproduces the seed's **{seed}**: *{caption}*  " if r["name"].startswith("fig_")
                   else f"Seed **{seed}**: *{caption}*  "),
                  f"Shows: {what}.  ",
                  f"Render: {r['median']:.2f} s (median of {repeats}: "
                  + ", ".join(f"{t:.2f}" for t in r["times"]) + f"; compile {r['compile']:.2f} s, "
                  f"DSM {r['dsm']:.2f} s, march {r['march']:.2f} s).  ",
                  f"Settings: {s['size']}, step {s['step']}, kappa {s['kappa']}, phase {s['phase']}, "
                  f"transmittance {s['transmittance']}, jitter {s['jitter']}, {s['volumes']} volume(s); "
                  f"lights: {s['lights']}.", ""]
        if r["nan"]:
            lines += [f"Warning: {r['nan']}", ""]
    lines += ["## Phase functions (figs. 3.1-3.2)", ""]
    if isinstance(plots, str):
        lines += [plots, ""]
    else:
        for seed, caption, p in plots:
            lines += [f"![{seed}]({rel(p)})", "", f"**{seed}**: {caption} Plotted from the marcher's "
                      "C implementation (`tests/runtime/_march_helpers.phase`), log scale.", ""]
    PAGE.write_text("\n".join(lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", nargs="*", help="script stems to render (default: all fig_*.vol and particles_*.vol)")
    ap.add_argument("--no-page", action="store_true", help="render only, do not rewrite docs/gallery.md")
    args = ap.parse_args(argv)
    IMAGES.mkdir(parents=True, exist_ok=True)
    paths = (sorted(EXAMPLES.glob("fig_*.vol"), key=_order)
             + sorted(EXAMPLES.glob("particles_*.vol"), key=lambda p: list(FIGURES).index(p.stem)
                      if p.stem in FIGURES else len(FIGURES))
             + sorted(EXAMPLES.glob("meepzoid_*.vol")))
    if args.only:
        paths = [p for p in paths if p.stem in set(args.only)]
    t0 = time.perf_counter()
    results = []
    for p in paths:
        r = render_figure(p, max(1, args.repeats))
        results.append(r)
        print(f"{p.stem:<36} {r['median']:7.2f} s  (compile {r['compile']:.2f}, dsm {r['dsm']:.2f}, "
              f"march {r['march']:.2f})  alpha max {r['alpha_max']:.3f}", flush=True)
        if not r["finite"] or r["alpha_max"] <= 1e-3:
            print(f"  warning: {p.stem}: non-finite or empty image", file=sys.stderr)
    plots = phase_plots()
    if isinstance(plots, str):
        print(plots, file=sys.stderr)
    total = time.perf_counter() - t0
    if not args.no_page:
        write_page(results, plots, max(1, args.repeats), total)
        print(f"wrote {PAGE.relative_to(ROOT)} and {len(results)} images in {total:.0f} s")
    return 0


def _order(p: Path):
    """Chapter order: fig_2_1, fig_t2_1 (table 2.1 after fig. 2.1), fig_2_2, ..., fig_11_7."""
    parts = p.stem.split("_")
    table = parts[1].startswith("t")
    ch = int(parts[1].lstrip("t"))
    num = int(parts[2])
    return (ch, num + (0.5 if table else 0), p.stem)


if __name__ == "__main__":
    sys.exit(main())
