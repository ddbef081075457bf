"""Compile latency (not a test): cold compile of Prospero, of every field of every example and
of every example's scene, per backend, with where the time goes.

    .venv/bin/python benchmarks/compile_bench.py [--quick] [--backends c,llvm,opencl]
                     [--examples default,pyro] [--no-prospero] [--out-dir DIR] [--docs docs/performance.md]

`main(quick=False, out_dir=...)` is what `vdslc bench compile` calls.

Cold means nothing is reused: every measurement runs in a fresh Python process with an empty
build cache (VDSL_CACHE_DIR a new temporary directory) and PoCL's kernel cache off
(POCL_KERNEL_CACHE=0, POCL_CACHE_DIR a new directory), so each field's IR passes, code
generation and native compile all happen. The process first starts the runtimes a compile
does not own (llvmlite's target, the OpenCL context): that is per process, not per script.
Per target the figure is the wall time from the loaded script to a callable result:
  * a field: `prog.ir(name)` (lowering, simplification, symbolic gradient) + `prog.field(name,
    backend)` + its first call on 64 points (the value entry: what `f(points)` builds; OpenCL
    and LLVM finish their code there);
  * a scene: `vdsl.rendering.frame.compile_scene(prog, backend)`, what `vdslc render` counts as
    "compile" plus "stamp" (its fields, the prelude, the marcher's build);
  * Prospero: `vdsl.import_vm` + the field `prospero`, as a field.
Runs under 2 s are repeated in new processes (3 in all) and the median is given.

The breakdown wraps vdsl's own entry points in the child process (exclusive times, children
subtracted): parse (vdsl.load / import_vm), ir (Program.ir), stamp (stamp(): the template's
compile and the grid fill, counted whole), prelude (a scene's prelude: lowering and simplifying
its volumes' fields, and rendering them), ssa (codegen.ssa.linearise), guard (ir/guards.py
unguard: the bounds that free min/max guards), emit (the C/OpenCL renderer, the LLVM IR
builder and its text), llvm (waiting for the LLVM modules' pass pipelines and code generation,
which run on their own threads from the moment each module's text is built: the part the emit
does not overlap), llvm link (MCJIT loading the object files), cc (cbuild.build_library: the C
compiler), pocl (OpenCL program builds
and the scene kernels' first launches), first call (a field's first call: for OpenCL, PoCL's
work-group code), other (the rest: binding, Python).
"""
from __future__ import annotations

import argparse
import csv
import functools
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks._machine import load_line, machine_line, write_section  # noqa: E402

BACKENDS = ("c", "llvm", "opencl")
PHASES = ("parse", "ir", "stamp", "prelude", "ssa", "guard", "emit", "llvm", "llvm link", "cc", "pocl",
          "first call", "other")
REPEAT_BELOW_S = 2.0     # a run shorter than this is repeated (3 runs, median)
QUICK_EXAMPLES = ("default",)


# ---- the child process: one measurement ----------------------------------------------------------

class Probes:
    """Exclusive wall time per phase of wrapped functions (a phase's nested phases are
    subtracted from it; an `inclusive` phase keeps its nested calls)."""

    def __init__(self):
        self.excl: dict[str, float] = defaultdict(float)
        self.stack: list[list] = []

    def wrap(self, phase: str, fn, inclusive: bool = False):
        probes = self

        @functools.wraps(fn)
        def timed(*a, **k):
            # the main thread's wall only: the LLVM backend loads its exact fallbacks on a
            # thread of its own after the library is returned (llvm_jit.LAZY_EXACT)
            if (probes.stack and probes.stack[-1][2]) or threading.current_thread() is not threading.main_thread():
                return fn(*a, **k)
            t = time.perf_counter()
            probes.stack.append([phase, 0.0, inclusive])
            try:
                return fn(*a, **k)
            finally:
                ph, child, _ = probes.stack.pop()
                dt = time.perf_counter() - t
                probes.excl[ph] += dt - child
                if probes.stack:
                    probes.stack[-1][1] += dt
        timed.__vdsl_probe__ = True
        return timed

    def patch_function(self, phase: str, module: str, name: str, inclusive: bool = False) -> bool:
        """Replace module.name, and every from-import of it in vdsl's modules, by a timed copy.
        False when it does not exist (the code moved: that phase then counts as "other")."""
        import importlib
        try:
            orig = getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError):
            return False
        timed = self.wrap(phase, orig, inclusive)
        for mname, mod in list(sys.modules.items()):
            if mod is None or not (mname.startswith("vdsl") or mname == module):
                continue
            for attr, val in list(vars(mod).items()):
                if val is orig:
                    setattr(mod, attr, timed)
        return True

    def patch_method(self, phase: str, cls, name: str) -> bool:
        orig = getattr(cls, name, None)
        if orig is None:
            return False
        setattr(cls, name, self.wrap(phase, orig))
        return True


def _import_all():
    """Import every module the compile paths use, so that patching finds their from-imports."""
    import importlib
    for m in ("vdsl", "vdsl.api.program", "vdsl.backends.c", "vdsl.backends.llvm_jit", "vdsl.ir.guards",
              "vdsl.backends.opencl", "vdsl.codegen.ssa", "vdsl.codegen.emit", "vdsl.codegen.llvm",
              "vdsl.codegen.cstyle", "vdsl.rendering.frame", "vdsl.runtime.march",
              "vdsl.scene.prelude", "vdsl.scene.llvm_scene", "vdsl.scene.stamping",
              "vdsl.toolchain.cbuild"):
        try:
            importlib.import_module(m)
        except ImportError:
            pass


def install_probes() -> Probes:
    _import_all()
    p = Probes()
    import llvmlite.binding as llvm

    from vdsl.api.program import Program
    p.patch_method("ir", Program, "ir")
    p.patch_function("stamp", "vdsl.scene.stamping", "_stamp_component", inclusive=True)
    p.patch_function("ssa", "vdsl.codegen.ssa", "linearise")
    for mod, fn in (("vdsl.codegen.emit", "emit_source"), ("vdsl.codegen.llvm", "emit_module"),
                    ("vdsl.backends.llvm_jit", "_module_text")):
        p.patch_function("emit", mod, fn)
    p.patch_function("guard", "vdsl.ir.guards", "unguard")
    # a scene's prelude lowers its volumes' fields itself (not through Program.ir): one phase
    for mod, fn in (("vdsl.scene.prelude", "prelude"), ("vdsl.scene.prelude", "prelude_and_data"),
                    ("vdsl.scene.llvm_scene", "prelude")):
        p.patch_function("prelude", mod, fn)
    from vdsl.backends.llvm_jit import Compiler
    p.patch_method("llvm", Compiler, "wait")
    p.patch_method("llvm link", llvm.ExecutionEngine, "finalize_object")
    p.patch_function("llvm link", "llvmlite.binding", "create_mcjit_compiler")
    p.patch_function("cc", "vdsl.toolchain.cbuild", "build_library")
    p.patch_function("pocl", "vdsl.backends.opencl", "build_program")
    p.patch_function("pocl", "vdsl.runtime.march", "_build_cl")
    from vdsl.runtime.march import CLScene
    p.patch_method("pocl", CLScene, "_build_kernels")   # PoCL's code at each kernel's first launch
    return p


def _warm_runtimes(backend: str) -> None:
    """What a process starts once, whatever it compiles (not part of any script's compile)."""
    if backend == "opencl":
        from vdsl.toolchain.opencl_device import get_context
        get_context()
    if backend in ("llvm",):
        from vdsl.backends.llvm_jit import _machine
        _machine()


def child(kind: str, target: str, backend: str) -> list[dict]:
    """Measure in this (fresh) process: kind "fields" (every field of examples/<target>.vol),
    "scene" (its scene) or "prospero". One dict per measured item."""
    import numpy as np
    _warm_runtimes(backend)
    probes = install_probes()
    out = []

    def measure(label, fn):
        probes.excl.clear()
        t = time.perf_counter()
        err = None
        try:
            fn()
        except Exception as exc:   # report it in the table, keep measuring the others
            err = f"{type(exc).__name__}: {str(exc).splitlines()[0][:160] if str(exc) else ''}"
        total = time.perf_counter() - t
        ph = dict(probes.excl)
        ph["other"] = max(0.0, total - sum(ph.values()))
        out.append({"kind": kind, "target": target, "item": label, "backend": backend,
                    "total_s": total, "phases": ph, "error": err})

    import vdsl
    pts = np.random.default_rng(0).uniform(-1, 1, (64, 3)).astype(np.float32)
    if kind == "prospero":
        from benchmarks.prospero_bench import PROSPERO
        holder = {}

        def run():
            t = time.perf_counter()
            holder["prog"] = vdsl.import_vm(PROSPERO)
            probes.excl["parse"] += time.perf_counter() - t - sum(probes.excl.values())
            f = holder["prog"].field("prospero", backend=backend)
            probes.wrap("first call", f)(pts)
        measure("prospero", run)
        return out
    path = ROOT / "examples" / f"{target}.vol"
    t = time.perf_counter()
    prog = vdsl.load(path)
    parse_s = time.perf_counter() - t
    if kind == "scene":
        from vdsl.rendering.frame import compile_scene

        def run():
            compile_scene(prog, backend)
        measure("scene", run)
        out[-1]["phases"]["parse"] = parse_s
        out[-1]["total_s"] += parse_s
        return out
    for i, name in enumerate(prog.kinds):
        def run(name=name):
            f = prog.field(name, backend=backend)
            probes.wrap("first call", f)(pts)
        measure(name, run)
        if i == 0:   # the script is parsed once for all its fields: count it with the first
            out[-1]["phases"]["parse"] = parse_s
            out[-1]["total_s"] += parse_s
    return out


def run_child(kind: str, target: str, backend: str, timeout: float = 1800) -> list[dict]:
    """One cold measurement: a new process, empty build caches."""
    with tempfile.TemporaryDirectory(prefix="vdsl-compile-bench-") as tmp:
        env = dict(os.environ, VDSL_CACHE_DIR=str(Path(tmp) / "vdsl"), POCL_KERNEL_CACHE="0",
                   POCL_CACHE_DIR=str(Path(tmp) / "pocl"), PYTHONPATH=str(ROOT))
        cmd = [sys.executable, str(Path(__file__).resolve()), "--child", kind, target, backend]
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
        except subprocess.TimeoutExpired:
            return [{"kind": kind, "target": target, "item": kind, "backend": backend, "total_s": timeout,
                     "phases": {}, "error": f"timed out after {timeout:.0f} s"}]
        lines = [l for l in p.stdout.splitlines() if l.startswith("{")]
        if p.returncode == 0 and not lines:    # nothing to measure (a script without fields)
            return []
        if p.returncode or not lines:
            return [{"kind": kind, "target": target, "item": kind, "backend": backend, "total_s": float("nan"),
                     "phases": {}, "error": f"exit {p.returncode}: {p.stderr.strip().splitlines()[-1:]}"}]
        return [json.loads(l) for l in lines]


def measure_cold(kind: str, target: str, backend: str) -> list[dict]:
    """run_child once, twice more when it was short; per item the median run (its phases too)."""
    runs = [run_child(kind, target, backend)]
    if runs[0] and sum(r["total_s"] for r in runs[0]) < REPEAT_BELOW_S:
        runs += [run_child(kind, target, backend) for _ in range(2)]
    out = []
    for i, first in enumerate(runs[0]):
        same = [r[i] for r in runs if i < len(r) and r[i]["item"] == first["item"]]
        same.sort(key=lambda r: r["total_s"])
        med = dict(same[len(same) // 2])
        med["runs"] = len(same)
        out.append(med)
    return out


# ---- the report ----------------------------------------------------------------------------------

def _fmt(s: float) -> str:
    return "–" if s is None or s != s else (f"{s:.2f}" if s < 10 else f"{s:.1f}")


def _breakdown(ph: dict) -> str:
    parts = [(k, ph.get(k, 0.0)) for k in PHASES if ph.get(k, 0.0) >= 0.005]
    parts.sort(key=lambda kv: -kv[1])
    return ", ".join(f"{k} {v:.2f}" for k, v in parts[:4]) + (" …" if len(parts) > 4 else "") \
        if parts else "–"


def to_markdown(results: list[dict], backends, notes: list[str], load0: str, load1: str,
                peer: dict | None = None) -> str:
    by = defaultdict(dict)      # (kind, target, item) -> backend -> result
    for r in results:
        by[(r["kind"], r["target"], r["item"])][r["backend"]] = r
    L = ["## Compile latency", "",
         "Generated by `benchmarks/compile_bench.py` (`vdslc bench compile`); not a test.", "",
         f"{machine_line()}. During the run: {load0} at the start, {load1} at the end.", "",
         "Cold compiles: each measurement in a new process with empty build caches "
         "(VDSL_CACHE_DIR a new directory, POCL_KERNEL_CACHE=0); seconds of wall time from the "
         "loaded script to a callable result (a field: IR passes, code generation, native "
         "compile and a first call on 64 points, the value entry; a scene: `compile_scene`, "
         "what `vdslc render --stats` reports as compile + stamp). Runs under "
         f"{REPEAT_BELOW_S:.0f} s are medians of 3 processes. The breakdown gives the four "
         "largest phases (exclusive seconds; phases in the module docstring).", ""]
    pro = {k: v for k, v in by.items() if k[0] == "prospero"}
    if pro:
        L += ["### Prospero", ""]
        if peer:
            L.append(f"The plain-gcc peer (`benchmarks/prospero_bench.py gcc_peer`: straight-line "
                     f"C, `{peer['command']}`) builds in **{peer['compile_s']:.1f} s** in this run; "
                     f"targets: LLVM ≤ 1/10 of it, C ≤ it.")
            L.append("")
        L += ["| backend | cold compile s | ÷ gcc peer | breakdown (s) |", "|---|---:|---:|---|"]
        for (_, _, _), per in pro.items():
            for be in backends:
                r = per.get(be)
                if r is None:
                    continue
                ratio = f"{r['total_s'] / peer['compile_s']:.2f}" if peer and r["total_s"] == r["total_s"] else "–"
                L.append(f"| {be} | {_fmt(r['total_s'])} | {ratio} | "
                         f"{r['error'] or _breakdown(r['phases'])} |")
        L.append("")
    scenes = {k: v for k, v in by.items() if k[0] == "scene"}
    if scenes:
        L += ["### Scenes (`compile_scene`, what a first `vdslc render` waits for)", "",
              "| example | " + " | ".join(f"{be} s" for be in backends) + " | breakdown of the slowest (s) |",
              "|---|" + "---:|" * len(backends) + "---|"]
        for (_, target, _), per in sorted(scenes.items(), key=lambda kv: kv[0][1]):
            cells = [("ERR" if per[be]["error"] else _fmt(per[be]["total_s"])) if be in per else "–"
                     for be in backends]
            ok = [r for r in per.values() if not r["error"]]
            slow = max(ok, key=lambda r: r["total_s"]) if ok else None
            L.append(f"| {target} | " + " | ".join(cells) + " | "
                     + (f"{slow['backend']}: {_breakdown(slow['phases'])}" if slow else "–") + " |")
        L.append("")
    fields = {k: v for k, v in by.items() if k[0] == "fields"}
    if fields:
        L += ["### Fields (every field of every example, the value entry)", "",
              "| example | field | " + " | ".join(f"{be} s" for be in backends) + " | breakdown of the slowest (s) |",
              "|---|---|" + "---:|" * len(backends) + "---|"]
        tot = defaultdict(float)
        for (_, target, item), per in sorted(fields.items(), key=lambda kv: (kv[0][1], 0)):
            cells = []
            for be in backends:
                r = per.get(be)
                if r is None:
                    cells.append("–")
                elif r["error"]:
                    cells.append("ERR")
                else:
                    cells.append(_fmt(r["total_s"]))
                    tot[be] += r["total_s"]
            ok = [r for r in per.values() if not r["error"]]
            slow = max(ok, key=lambda r: r["total_s"]) if ok else None
            L.append(f"| {target} | {item} | " + " | ".join(cells) + " | "
                     + (f"{slow['backend']}: {_breakdown(slow['phases'])}" if slow else "–") + " |")
        L.append(f"| **all** | {len(fields)} fields | " + " | ".join(f"**{_fmt(tot[be])}**" for be in backends) + " | |")
        L.append("")
        errs = [(k, be, r["error"]) for k, per in fields.items() for be, r in per.items() if r["error"]]
        errs += [(k, be, r["error"]) for k, per in scenes.items() for be, r in per.items() if r["error"]]
        if errs:
            L += ["ERR (did not compile on that backend):", ""]
            L += [f"- {k[1]} {k[2]}, {be}: {e}" for k, be, e in errs]
            L.append("")
    if notes:
        L += ["Notes from this run:", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(L)


def examples(names=None) -> list[str]:
    have = sorted(p.stem for p in (ROOT / "examples").glob("*.vol"))
    if names:
        missing = [n for n in names if n not in have]
        if missing:
            raise SystemExit(f"no examples/{missing[0]}.vol")
        return list(names)
    return have


def main(quick: bool = False, out_dir=None, docs=None, backends=BACKENDS, example_names=None,
         prospero: bool | None = None, peer: bool | None = None):
    """Run the benchmark; write compile_bench.csv / .md / .json to out_dir (if given), and the
    "## Compile latency" section of docs (if given)."""
    prospero = (not quick) if prospero is None else prospero
    peer = prospero if peer is None else peer
    names = examples(example_names or (QUICK_EXAMPLES if quick else None))
    print(machine_line(), file=sys.stderr, flush=True)
    load0 = load_line()
    results, notes = [], []
    peer_res = None
    if peer:
        from benchmarks.prospero_bench import gcc_peer
        try:
            peer_res = gcc_peer(64, repeats=1)
            peer_res.pop("image", None)
            print(f"gcc peer: compile {peer_res['compile_s']:.1f} s", file=sys.stderr, flush=True)
        except Exception as exc:
            notes.append(f"the plain-gcc peer did not build: {exc}")
    jobs = ([("prospero", "prospero", be) for be in backends] if prospero else [])
    jobs += [(kind, n, be) for n in names for kind in ("scene", "fields") for be in backends]
    for kind, target, be in jobs:
        t = time.perf_counter()
        rs = measure_cold(kind, target, be)
        results += rs
        print(f"{kind:<8} {target:<34} {be:<6} {sum(r['total_s'] for r in rs):7.2f} s "
              f"({len(rs)} item(s), wall {time.perf_counter() - t:.1f} s)"
              + "".join(f"\n    {r['item']}: {r['error']}" for r in rs if r["error"]),
              file=sys.stderr, flush=True)
    md = to_markdown(results, backends, notes, load0, load_line(), peer_res)
    print(md)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "compile_bench.json").write_text(json.dumps({"results": results, "peer": peer_res}, indent=1))
        with open(out / "compile_bench.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["kind", "target", "item", "backend", "total_s", "runs", "error", *PHASES])
            for r in results:
                w.writerow([r["kind"], r["target"], r["item"], r["backend"], f"{r['total_s']:.4f}",
                            r.get("runs", 1), r["error"] or "",
                            *[f"{r['phases'].get(p, 0.0):.4f}" for p in PHASES]])
        (out / "compile_bench.md").write_text(md + "\n")
    if docs is not None:
        write_section(Path(docs), md)
    return results, md


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        for rec in child(*sys.argv[2:5]):
            print(json.dumps(rec), flush=True)
        sys.exit(0)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="examples/default.vol only, no Prospero")
    ap.add_argument("--backends", default=",".join(BACKENDS))
    ap.add_argument("--examples", default=None, help="comma list of example names (default: all)")
    ap.add_argument("--no-prospero", action="store_true")
    ap.add_argument("--out-dir", default=None)
    ap.add_argument("--docs", default=None, help="replace the '## Compile latency' section of this file")
    a = ap.parse_args()
    main(a.quick, a.out_dir, a.docs, tuple(a.backends.split(",")),
         a.examples.split(",") if a.examples else None, prospero=False if a.no_prospero else None)
