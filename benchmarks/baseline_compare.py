"""A render against an older commit, measured in the same run (not a test): issue 16's target
"examples/default.vol at its own settings: time after compile (stamp + DSM + march) at least
4x faster than commit 035cda6 built beside it".

    .venv/bin/python benchmarks/baseline_compare.py [--commit 035cda6] [--worktree /tmp/base035]
        [--script examples/default.vol] [--backends c,llvm,opencl] [--repeats 3]
        [--size WxH] [--out-dir out/baseline] [--docs docs/performance.md]

The old commit is checked out read-only with `git worktree add` (made when absent, never
committed to) and run with this venv's Python and PYTHONPATH=<worktree>; each tree has its own
build cache (VDSL_CACHE_DIR), so the old one's compiled code never serves the new one. Every
render is `vdslc render SCRIPT --stats --backend B` in a new process, at the script's own
settings. A first, untimed round per tree and backend fills the caches; then `--repeats`
rounds alternate old and new (old, new, new, old, ...) for each backend so that drift on a
shared machine hits both alike. Reported per backend: the medians of post-compile time (stamp +
dsm + march from --stats) and of the whole process, their ratio old ÷ new, and the difference
of the two images (max |a - b| and RMS over RGBA).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks._machine import load_line, machine_line, write_section  # noqa: E402
from benchmarks._render_runs import render_once  # noqa: E402

TARGET = 4.0    # issue 16: at least 4x faster after compile


def worktree(commit: str, path: Path) -> Path:
    """`git worktree add path commit` unless path already holds that commit."""
    if (path / "vdsl" / "__init__.py").exists():
        head = subprocess.run(["git", "-C", str(path), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
        want = subprocess.run(["git", "-C", str(ROOT), "rev-parse", commit], capture_output=True, text=True).stdout.strip()
        if head and head == want:
            return path
        raise SystemExit(f"{path} holds {head[:10] or 'something else'}, not {commit}: give --worktree another path")
    p = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(path), commit],
                       capture_output=True, text=True)
    if p.returncode:
        raise SystemExit(f"git worktree add {path} {commit} failed: {p.stderr}")
    return path


def compare(commit: str, tree: Path, script: Path, backends, repeats: int, out_dir: Path, size=None) -> dict:
    from vdsl.formats.image import read_exr
    trees = {"base": tree, "new": ROOT}
    extra = ["--width", str(size[0]), "--height", str(size[1])] if size else []
    caches = {k: Path(tempfile.mkdtemp(prefix=f"vdsl-cmp-{k}-")) for k in trees}
    res = {"commit": commit, "script": str(script.relative_to(ROOT) if script.is_relative_to(ROOT) else script),
           "load_start": load_line(), "backends": {}}
    out_dir.mkdir(parents=True, exist_ok=True)
    for be in backends:
        runs = {k: [] for k in trees}
        cold = {}
        try:
            for k, t in trees.items():   # untimed: compiles and fills this tree's cache
                cold[k] = render_once(t, script, out_dir / f"{k}_{be}.exr", be, caches[k], extra)
            for r in range(repeats):
                order = ("base", "new") if r % 2 == 0 else ("new", "base")
                for k in order:
                    runs[k].append(render_once(trees[k], script, out_dir / f"{k}_{be}.exr", be, caches[k], extra))
        except (RuntimeError, subprocess.TimeoutExpired) as exc:
            res["backends"][be] = {"error": str(exc)[-600:]}
            print(f"{be}: {exc}", file=sys.stderr)
            continue
        a, b = read_exr(out_dir / f"base_{be}.exr").rgba, read_exr(out_dir / f"new_{be}.exr").rgba
        d = np.abs(a.astype(np.float64) - b.astype(np.float64))
        med = {k: {"post": statistics.median(x["post"] for x in v), "wall": statistics.median(x["wall"] for x in v),
                   **{ph: statistics.median(x["phases"].get(ph, 0.0) for x in v)
                      for ph in ("compile", "stamp", "dsm", "march")}} for k, v in runs.items()}
        res["backends"][be] = {
            "median": med, "cold_compile": {k: c["phases"].get("compile", float("nan")) for k, c in cold.items()},
            "ratio_post": med["base"]["post"] / med["new"]["post"],
            "ratio_wall": med["base"]["wall"] / med["new"]["wall"],
            "max_abs": float(d.max()), "rms": float(np.sqrt((d ** 2).mean())),
            "max_value": float(np.abs(a).max()), "runs": {k: [x["post"] for x in v] for k, v in runs.items()}}
        r = res["backends"][be]
        print(f"{be}: post-compile {med['base']['post']:.2f} s (at {commit}) -> {med['new']['post']:.2f} s "
              f"= {r['ratio_post']:.2f}x; image max |d| {r['max_abs']:.3g}, RMS {r['rms']:.3g}",
              file=sys.stderr, flush=True)
    res["load_end"] = load_line()
    return res


def to_markdown(res: dict, repeats: int) -> str:
    c = res["commit"]
    L = [f"## Against commit {c}", "",
         f"Generated by `benchmarks/baseline_compare.py --commit {c}`; not a test.", "",
         f"{machine_line()}. During the run: {res['load_start']} at the start, {res['load_end']} at the end.", "",
         f"`vdslc render {res['script']} --stats --backend B` at the script's own settings, the tree at "
         f"{c} (a `git worktree`, run with PYTHONPATH) and this one, each with its own build cache, "
         f"after one untimed render each; medians of {repeats} renders, old and new alternating. "
         f"Post-compile = stamp + dsm + march of `--stats`; wall = the whole process (Python start, "
         f"load, warm-cache compile, write). Target: post-compile ≥ {TARGET:.0f}× faster.", "",
         f"| backend | post-compile at {c} s | now s | × faster | stamp / dsm / march now s | wall at {c} s | now s | × | cold compile at {c} / now s | image max abs diff | RMS |",
         "|---|---:|---:|---:|---|---:|---:|---:|---|---:|---:|"]
    for be, r in res["backends"].items():
        if "error" in r:
            L.append(f"| {be} | failed: {r['error'].splitlines()[-1][:120]} |" + " |" * 10)
            continue
        m = r["median"]
        L.append(f"| {be} | {m['base']['post']:.2f} | {m['new']['post']:.2f} | **{r['ratio_post']:.2f}** "
                 f"({'met' if r['ratio_post'] >= TARGET else 'not met'}) | "
                 f"{m['new']['stamp']:.2f} / {m['new']['dsm']:.2f} / {m['new']['march']:.2f} | "
                 f"{m['base']['wall']:.2f} | {m['new']['wall']:.2f} | {r['ratio_wall']:.2f} | "
                 f"{r['cold_compile']['base']:.1f} / {r['cold_compile']['new']:.1f} | "
                 f"{r['max_abs']:.3g} | {r['rms']:.3g} |")
    L += ["", "Image difference: over RGBA of the two EXRs (float32, premultiplied; the brightest "
          "value of the old image is " + ", ".join(f"{be} {r['max_value']:.3g}" for be, r in res["backends"].items()
                                                   if "error" not in r) + ").", ""]
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--commit", default="035cda6")
    ap.add_argument("--worktree", default=None, help="default /tmp/base<commit>")
    ap.add_argument("--script", default=str(ROOT / "examples" / "default.vol"))
    ap.add_argument("--backends", default="c,llvm,opencl")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--size", default=None, help="WxH instead of the script's (for a quick check)")
    ap.add_argument("--out-dir", default=str(ROOT / "out" / "baseline"))
    ap.add_argument("--docs", default=None, help="replace this commit's section of this file")
    a = ap.parse_args(argv)
    tree = worktree(a.commit, Path(a.worktree or f"/tmp/base{a.commit[:6]}"))
    size = tuple(int(v) for v in a.size.lower().split("x")) if a.size else None
    print(machine_line(), file=sys.stderr, flush=True)
    res = compare(a.commit, tree, Path(a.script).resolve(), a.backends.split(","), a.repeats, Path(a.out_dir), size)
    (Path(a.out_dir) / "baseline_compare.json").write_text(json.dumps(res, indent=1))
    md = to_markdown(res, a.repeats)
    print(md)
    if a.docs:
        write_section(Path(a.docs), md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
