"""Field evaluation benchmark (not a test): Prospero per backend, interval tiles, the pyro field.

    .venv/bin/python benchmarks/fields_bench.py [--quick] [--out-dir out/bench] [--docs docs/performance.md]

`main(quick=False, out_dir=...)` is what `vdslc bench fields` calls: it writes
<out_dir>/fields_bench.csv and <out_dir>/fields_bench.md, prints the markdown and returns
(rows, markdown). With docs=PATH it also replaces the "## Fields" section of that file.

1. Prospero (../shared/data/prospero/prospero.vm, or $VDSL_SHARED_DATA) at 1024 x 1024, z = 0: per backend (llvm,
   c, opencl on PoCL's CPU device) compile time, then the median of >= 5 evaluations of the
   (N*N, 3) float32 points (one call of the backend's batch entry), inside count, and whether the
   mask equals the tile renderer's. NumPy (the reference evaluator, float64) is timed on a subset
   of the points and scaled linearly. Every ratio is against the NumPy figure of the same run.
   The arithmetic limit is ops x pixels / (cores x float32 SIMD lanes x clock), ops the SSA
   instruction count: the time a machine issuing one vector operation per core per cycle needs.
2. The tile renderer (vdsl/backends/tiles.py) at 1024^2: median of >= 20 renders (1 and 2
   threads) and its speed-up over each brute-force backend.
3. examples/pyro.vol field 'pyro' and its gradient: points per second per backend on 1e6 random
   points in [-1.5, 1.5]^3.
"""
from __future__ import annotations

import argparse
import csv
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks._machine import load_line, machine_info, machine_line, write_section  # noqa: E402
from benchmarks.prospero_bench import gcc_peer, load as load_prospero, tile_timings  # noqa: E402

BACKENDS = ("llvm", "c", "opencl")
# the OpenCL backend held to its scalar kernel (one work-item per point, VDSL_OPENCL_SIMD=0):
# what the opencl row was before the explicitly SIMD kernel, measured in the same run
SCALAR_CL = "opencl, scalar kernel"
NOTE = ("This is a shared 2-vCPU VM: other jobs ran beside these measurements, so wall times "
        "(above all the 2-thread ones) can move by up to 2x between runs; compare rows of one "
        "run. The 1-thread CPU time of the tile renderer is the steadiest figure.")


# ---- the machine ---------------------------------------------------------------------------------

def machine() -> dict:
    """benchmarks/_machine.machine_info(): model, ISA, lanes, cores, clock, compiler, LLVM, PoCL."""
    return dict(machine_info())


def _process_cpu() -> float:
    """CPU seconds of this process, every thread (the backends' worker threads included)."""
    import resource
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _median_time(fn, repeats: int, cpu: list | None = None, between=None,
                 between_times: list | None = None) -> tuple[float, object]:
    """Median wall time of fn() and its last result; with cpu=[], the median process CPU time
    per call is appended to it (steadier than wall time on a shared machine). `between`: a
    baseline called after each call, its times appended to between_times, so the two medians
    see the same load (the ratio of two runs minutes apart moves by up to 1.5x here)."""
    times, cpus, res = [], [], None
    for _ in range(repeats):
        t, c = time.perf_counter(), _process_cpu()
        res = fn()
        times.append(time.perf_counter() - t)
        cpus.append(_process_cpu() - c)
        if between is not None:
            t = time.perf_counter()
            between()
            between_times.append(time.perf_counter() - t)
    if cpu is not None:
        cpu.append(statistics.median(cpus))
    return statistics.median(times), res


def _field(prog, name: str, be: str):
    """prog.field(name, backend=be), or for SCALAR_CL the same entries built with the SIMD
    kernel switched off (compiled apart from the program's cache of fields)."""
    if be != SCALAR_CL:
        return prog.field(name, backend=be)
    from vdsl.backends.opencl import OpenCLExecutable
    from vdsl.codegen.emit import FieldIR
    from vdsl.api.program import Field
    fir = prog.ir(name)
    exes: dict = {}

    def compiled(which):
        if which not in exes:
            part = (FieldIR(name, fir.kind, fir.value, None) if which == "value" else
                    FieldIR(f"{name}_grad", "vector" if len(fir.grad) == 3 else "matrix", fir.grad, None))
            old = os.environ.get("VDSL_OPENCL_SIMD")
            os.environ["VDSL_OPENCL_SIMD"] = "0"
            try:
                exes[which] = OpenCLExecutable([part])
            finally:
                if old is None:
                    del os.environ["VDSL_OPENCL_SIMD"]
                else:
                    os.environ["VDSL_OPENCL_SIMD"] = old
        return exes[which]
    return Field(fir, compiled, "float32")


# ---- Prospero ----------------------------------------------------------------------------------

def bench_prospero(quick: bool, rows: list, notes: list) -> dict:
    from vdsl.backends import tiles
    n = 256 if quick else 1024
    t0 = time.perf_counter()
    prog = load_prospero()
    import_s = time.perf_counter() - t0
    root = prog.ir("prospero").value[0]
    from vdsl.codegen.ssa import linearise
    ops = len(linearise([root]).instrs)
    pts = tiles.pixel_points(n)
    res = {"n": n, "ops": ops, "backends": {}, "import_s": import_s}
    rows.append(["prospero", "import_vm", "import_s", import_s, "s", "parse, fold, simplify (a measurement, not a test)"])
    # the tile renderer first: its mask is compared with every backend's
    tt = tile_timings(prog, n, repeats=5 if quick else 20, threads=(1, 2))
    res["tiles"] = tt
    mask = tt["mask"]
    # NumPy reference on a subset, scaled
    sub = pts[np.linspace(0, len(pts) - 1, 4096 if quick else 16384).astype(int)]
    f_np = prog.field("prospero", backend="numpy")
    t_np, _ = _median_time(lambda: f_np(sub), 3)
    res["numpy_s"] = t_np * len(pts) / len(sub)
    res["numpy_subset"] = len(sub)
    rows.append(["prospero", "numpy", "frame_s", res["numpy_s"], "s", f"{len(sub)} points, scaled to {n}^2"])
    # the plain-gcc peer, in the same run: every backend's ratio is to it (a quick run times
    # no compiled backend, so it has nothing to compare with the peer)
    try:
        if quick:
            raise RuntimeError("skipped in a quick run (no compiled backend to compare)")
        import ctypes
        import tempfile
        work = Path(tempfile.mkdtemp(prefix="prospero-peer-"))
        peer = gcc_peer(n, repeats=5, workdir=work)
        peer_lib = ctypes.CDLL(str(work / "peer.so"))
        peer_lib.prospero_peer.argtypes = [ctypes.c_int, ctypes.c_void_p]
        peer_img = np.empty((n, n), np.float32)
        peer_call = lambda: peer_lib.prospero_peer(n, peer_img.ctypes.data)   # noqa: E731
        pm = peer.pop("image") < 0    # the .vm's sign: negative inside
        peer["mismatch"] = int((pm != mask.astype(bool)).sum())
        res["peer"] = peer
        rows += [["prospero", "gcc peer", "compile_s", peer["compile_s"], "s", peer["command"]],
                 ["prospero", "gcc peer", "frame_s", peer["frame_s"], "s", "median of 5, all cores"]]
    except Exception as exc:   # no gcc: the table says so
        notes.append(f"the plain-gcc peer did not run: {type(exc).__name__}: {str(exc)[:200]}")
        peer_call = None
    for be in (() if quick else BACKENDS + (SCALAR_CL,)):
        t0 = time.perf_counter()
        try:
            f = _field(prog, "prospero", be)
            f(pts[:1024])  # compiles (entries compile on first use) and warms up
        except Exception as exc:  # report, keep going
            notes.append(f"{be}: failed to compile Prospero: {type(exc).__name__}: {str(exc)[:200]}")
            continue
        compile_s = time.perf_counter() - t0
        # the first full frame apart: PoCL generates the work-group code at the first launch
        # of each launch size, so the 1024-point warm-up does not cover it
        t1 = time.perf_counter()
        f(pts)
        first_s = time.perf_counter() - t1
        cpu: list = []
        peer_times: list = []
        t, v = _median_time(lambda: f(pts), 7, cpu, between=peer_call, between_times=peer_times)
        inside = v.reshape(n, n) > 0
        same = bool(np.array_equal(inside, mask.astype(bool)))
        res["backends"][be] = {"compile_s": compile_s, "first_s": first_s, "frame_s": t, "cpu_s": cpu[0],
                               "inside": int(inside.sum()), "same_mask": same,
                               "mismatch": int((inside != mask.astype(bool)).sum()),
                               "peer_frame_s": statistics.median(peer_times) if peer_times else None}
        rows += [["prospero", be, "compile_s", compile_s, "s", "build + a 1024-point call"],
                 ["prospero", be, "first_frame_s", first_s, "s", "first full call, cold"],
                 ["prospero", be, "frame_s", t, "s", "median of 7, the peer called between"],
                 ["prospero", be, "frame_cpu_s", cpu[0], "s", "process CPU time (all threads), median of 7"],
                 ["prospero", be, "inside", int(inside.sum()), "pixels", ""],
                 ["prospero", be, "mask_equals_tiles", same, "", ""]]
    for th, (med, mn) in tt["wall"].items():
        rows.append(["prospero", f"tiles {th} thread(s)", "frame_s", med, "s", f"median of {5 if quick else 20}"])
    rows.append(["prospero", "tiles 1 thread", "cpu_s", tt["cpu1"][0], "s", "thread CPU time, median"])
    rows.append(["prospero", "tiles", "inside", int(mask.sum()), "pixels", ""])
    return res


# ---- pyro ----------------------------------------------------------------------------------

def bench_pyro(quick: bool, rows: list, notes: list) -> dict:
    import vdsl
    prog = vdsl.load(ROOT / "examples" / "pyro.vol")
    npts = 100_000 if quick else 1_000_000
    pts = np.random.default_rng(1).uniform(-1.5, 1.5, (npts, 3)).astype(np.float32)
    out = {"npts": npts, "rows": []}
    for be in BACKENDS + (SCALAR_CL, "numpy"):
        t0 = time.perf_counter()
        try:
            f = _field(prog, "pyro", be)
            use = pts if be != "numpy" else pts[: npts // 20]
            f(use[:1024]); f.grad(use[:1024])   # compiles both entries and warms up
        except Exception as exc:
            notes.append(f"{be}: failed to compile pyro: {type(exc).__name__}: {str(exc)[:200]}")
            continue
        compile_s = time.perf_counter() - t0
        tv, _ = _median_time(lambda: f(use), 5 if be != "numpy" else 3)
        tg, _ = _median_time(lambda: f.grad(use), 5 if be != "numpy" else 3)
        r = {"backend": be, "compile_s": compile_s, "value_pps": len(use) / tv, "grad_pps": len(use) / tg,
             "points": len(use)}
        out["rows"].append(r)
        rows += [["pyro", be, "compile_s", compile_s, "s", "value + gradient entries"],
                 ["pyro", be, "value_points_per_s", r["value_pps"], "1/s", f"{len(use)} points"],
                 ["pyro", be, "grad_points_per_s", r["grad_pps"], "1/s", f"{len(use)} points"]]
    return out


# ---- report ---------------------------------------------------------------------------------

def _x_peer(r: dict, peer: dict | None) -> str:
    """frame ÷ the peer's frame measured between its calls (else the peer's own median)."""
    if not peer:
        return "–"
    return f"{r['frame_s'] / (r.get('peer_frame_s') or peer['frame_s']):.2f}"


def to_markdown(mach: dict, pro: dict, pyro: dict, notes: list) -> str:
    n, ops = pro["n"], pro["ops"]
    ghz = (mach["mhz"] or 0) / 1e3
    lanes, cores = mach["lanes"], mach["cores"]
    limit = ops * n * n / (cores * lanes * ghz * 1e9) if ghz else float("nan")
    peer = pro.get("peer")
    L = ["## Fields", "",
         "Generated by `benchmarks/fields_bench.py` (`vdslc bench fields`); not a test.", "",
         f"{machine_line()}; {ghz:.2f} GHz, {mach['mem_gib']:.0f} GiB RAM, float32 SIMD lanes "
         f"{lanes}. During the run: {pro.get('load', load_line())}.", "", NOTE, "",
         f"### Prospero, {n}×{n}", "",
         f"The image of ../shared/data/prospero/prospero.vm over x, y in [-1, 1], z = 0; "
         f"{ops} SSA instructions after vdsl's simplifier (import_vm: {pro.get('import_s', float('nan')):.1f} s). Frame = one batch call over the "
         f"{n * n:,} float32 points; medians of 7. Compile = build (cold build cache) and a "
         f"1024-point call; first frame = the first full call after it (OpenCL: PoCL generates "
         f"the work-group code for each launch size at its first launch).", "",
         f"Arithmetic limit = ops × pixels ÷ (cores × SIMD lanes × clock) = {ops} × {n * n:,} ÷ "
         f"({cores} × {lanes} × {ghz:.2f}e9) = **{limit * 1e3:.1f} ms** "
         f"(one float32 vector operation per core per cycle, every SSA instruction counted as one "
         f"operation; the brute-force LLVM and C batch entries run on all {cores} cores).", "",
         ("The plain-gcc peer, measured in the same run, is the yardstick: "
          f"../shared/data/prospero/prospero.vm translated to straight-line C by the benchmark "
          f"itself (`benchmarks/prospero_bench.py vm_to_c`, one statement per instruction, "
          f"not vdsl's code generator), built cold with `{peer['command']}` "
          f"({peer['source_bytes'] / 1e3:.0f} KB of C), rows on all cores, the pixel loop left to "
          f"gcc's vectoriser; × peer = frame time ÷ the peer's, the peer called after each of the "
          f"backend's 7 calls (so both medians see the same load); compile ÷ peer = compile time ÷ "
          f"the peer's build." if peer else "The plain-gcc peer did not run (see the notes)."), "",
         "| evaluator | compile s | compile ÷ peer | first frame s | frame ms | × peer | CPU ms (all threads) | × NumPy | ÷ arithmetic limit | inside pixels | mask = tiles |",
         "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    np_s = pro["numpy_s"]

    def vs_peer(t, key="frame_s"):
        return f"{t / peer[key]:.2f}" if peer else "–"
    if peer:
        L.append(f"| **gcc peer** (straight-line C, {peer['instructions']} statements) | "
                 f"{peer['compile_s']:.1f} | 1 | – | {peer['frame_s'] * 1e3:.1f} | 1 | – | "
                 f"{np_s / peer['frame_s']:.0f} | {peer['frame_s'] / limit:.1f} | – | "
                 f"{'yes' if peer['mismatch'] == 0 else 'NO (' + str(peer['mismatch']) + ' pixels)'} |")
    L.append(f"| numpy (float64 reference; {pro['numpy_subset']:,} points, scaled) | – | – | – | "
             f"{np_s * 1e3:.0f} | {vs_peer(np_s)} | – | 1 | {np_s / limit:.0f} | – | – |")
    for be, r in pro["backends"].items():
        L.append(f"| {be} | {r['compile_s']:.1f} | {vs_peer(r['compile_s'], 'compile_s')} | "
                 f"{r['first_s']:.2f} | {r['frame_s'] * 1e3:.1f} | {_x_peer(r, peer)} | "
                 f"{r['cpu_s'] * 1e3:.0f} | {np_s / r['frame_s']:.0f} | "
                 f"{r['frame_s'] / limit:.1f} | {r['inside']:,} | "
                 f"{'yes' if r['same_mask'] else 'NO (' + str(r['mismatch']) + ' pixels)'} |")
    tt = pro["tiles"]
    for th, (med, mn) in tt["wall"].items():
        L.append(f"| tiles, {th} thread{'s' if th > 1 else ''} (median of {tt['repeats']}) | "
                 f"{tt['build_s']:.2f} (tape) | – | – | {med * 1e3:.2f} | {vs_peer(med)} | – | {np_s / med:.0f} | {med / limit:.2f} | "
                 f"{int(tt['mask'].sum()):,} | – |")
    L.append(f"| tiles, 1 thread, CPU time | – | – | – | {tt['cpu1'][0] * 1e3:.2f} | – | {tt['cpu1'][0] * 1e3:.2f} | {np_s / tt['cpu1'][0]:.0f} | "
             f"{tt['cpu1'][0] / limit:.2f} | | |")
    L.append("")
    st = tt["stats"]
    L.append(f"Tiles {tt['sizes']} (tile edge per level; each tile's ≤ 16 sub-tiles are one interval "
             f"evaluation, one SIMD lane each): tape {tt['tape_len']} instructions;")
    for lvl, size in enumerate(tt["sizes"]):
        L.append(f"level {lvl} ({size} px): {st.tiles[lvl]:,} tiles, {st.filled_in[lvl]:,} filled inside, "
                 f"{st.filled_out[lvl]:,} outside, mean tape {st.mean_tape[lvl]:.0f};")
    L.append(f"pixels evaluated pointwise {st.leaf_pixels:,} ({st.leaf_pixels / n / n:.1%}), "
             f"mean leaf tape {st.leaf_ops / max(1, st.leaf_pixels / 64):.0f} instructions.")
    L.append("")
    best2 = tt["wall"].get(2, tt["wall"][1])[0]
    tg = ["Targets:", ""]
    tg.append(f"- tiles < 10 ms at 1024² on 2 threads: {best2 * 1e3:.2f} ms wall "
              f"({'met' if n == 1024 and best2 < 0.010 else 'NOT met' if n == 1024 else 'n/a (quick run)'}); "
              f"1-thread CPU time {tt['cpu1'][0] * 1e3:.2f} ms.")
    tg.append("- same image as brute force: " + (", ".join(
        f"{be} {'identical' if r['same_mask'] else str(r['mismatch']) + ' pixels differ'}"
        for be, r in pro["backends"].items()) or "no brute-force backend in this run")
              + " (tests/backends/test_tiles.py checks it bit for bit against a float32 evaluation of the same SSA).")
    goal = {"c": 1.25, "llvm": 1.25, "opencl": 2.0}
    for be, r in pro["backends"].items():
        if peer and be in goal:
            x, cx = r["frame_s"] / (r.get("peer_frame_s") or peer["frame_s"]), r["compile_s"] / peer["compile_s"]
            cgoal = {"llvm": 0.1, "c": 1.0}.get(be)
            tg.append(f"- {be} brute force {x:.2f}× the gcc peer "
                      f"({'met' if x <= goal[be] else 'NOT met'}: ≤ {goal[be]}×)"
                      + (f"; cold compile {cx:.2f}× the peer's ({'met' if cx <= cgoal else 'NOT met'}: ≤ {cgoal}×)"
                         if cgoal else "") + ".")
    for be, r in pro["backends"].items():
        tg.append(f"- {be}: {np_s / r['frame_s']:.0f}× NumPy ({'met' if np_s / r['frame_s'] >= 50 else 'NOT met'}: ≥ 50×); "
                  f"{r['frame_s'] / limit:.1f}× the arithmetic limit ({'met' if r['frame_s'] <= 3 * limit else 'NOT met'}: ≤ 3×); "
                  f"tiles (2 threads) are {r['frame_s'] / best2:.0f}× faster.")
    L += tg + [""]
    L += [f"### Pyroclastic sphere (examples/pyro.vol, field `pyro`)", "",
          f"{pyro['npts']:,} random points in [-1.5, 1.5]³ (NumPy: a 1/20 subset), one batch call; medians of 5 (NumPy 3). "
          f"The tile renderer does not apply: the field uses operations the tape VM does not have "
          f"(hashgrad, floor, pow, select, gt), so `render_mask` falls back to the LLVM backend.", "",
          "| backend | compile s | value Mpoints/s | gradient Mpoints/s | value × NumPy |", "|---|---:|---:|---:|---:|"]
    npr = next((r for r in pyro["rows"] if r["backend"] == "numpy"), None)
    for r in pyro["rows"]:
        ratio = f"{r['value_pps'] / npr['value_pps']:.0f}" if npr else "–"
        L.append(f"| {r['backend']} | {r['compile_s']:.2f} | {r['value_pps'] / 1e6:.2f} | {r['grad_pps'] / 1e6:.2f} | {ratio} |")
    L.append("")
    L += ["### What each backend does here", "",
          "API: `vdsl.backends.tiles.render_mask(prog_or_field_ir_or_node, n=1024, extent=1.0, "
          "threads=2, field=None, z=0.0, sizes=(128, 32, 8), fallback=True)` → uint8 (n, n), 1 "
          "inside (value > 0), rows top to bottom (y up); `TileRenderer(...).render(n, values=True, "
          "stats=True)` also gives the float32 values (NaN in interval-decided tiles) and per-level "
          "statistics; `time_render(...)` times it; `Tape` exposes `interval`, `shorten` and `eval` "
          "of the C VM. Tape operations: const, var, add, sub, mul (x·x as square), div, neg, sqrt, "
          "min, max, abs, exp, log, sin, cos; anything else raises `TapeUnsupported` (or falls back).",
          "",
          "- **tiles** (runtime_c/tape.c through vdsl/backends/tiles.py): the SSA of `linearise` "
          "as a flat tape; float32 interval arithmetic over 16 sub-tiles per pass (one SIMD lane "
          "each), decided min/max dropped and dead code removed per tile, leaves evaluated per "
          "pixel 64 lanes at a time; POSIX threads share the top-level tiles. Exactness: float32 "
          "rounding is monotone, so the float32 interval bounds contain every float32 pointwise "
          "value; a branch is pruned only where every pixel takes it; the leaves run the same IEEE "
          "operations as the backends, so the values (not just the mask) are bit-identical.",
          "- **LLVM**: brute force over all pixels (the JIT-compiled batch loop on both cores), the "
          "reference and the fallback of `render_mask` for fields the tape VM cannot read. LLVM "
          "does *not* JIT-compile the pruned tapes: they are interpreted by the C tape VM (a "
          "per-tile JIT would cost more to compile than the tile takes to interpret). `<fn>_batch` "
          "is explicit vector IR of the host's width (8 float32 lanes on AVX2), so no vectoriser "
          "pass runs (O2 pipeline); min/max lose their NaN guard where ir/guards.py proves it "
          "(a group with a lane outside the cube runs the exact point function per lane, compiled "
          "at O0 in the background); each module is compiled on its own thread and the objects "
          "are linked into MCJIT.",
          "- **C**: brute force, the generated C99 compiled by cc on both cores: explicit SIMD "
          "(the `c_simd` dialect, GCC vector types of VDSL_LANES = 8 float32 lanes on AVX2, 16 on "
          "AVX-512), W points per step of the batch loop, min/max without their NaN guard where "
          "ir/guards.py proves the second operand never NaN in the cube |x|, |y|, |z| <= 2^20 "
          "(lanes outside it take the scalar body); bodies over 1,500 operations are split "
          "into `noinline` parts, and sources above 400 KB build at `-O1 -fno-tree-dse -fno-dse` "
          "(Prospero's gradient: 219 s → 13 s to build).",
          "- **OpenCL**: brute force on PoCL's CPU device (all cores), the `_batch_simd` kernel: "
          "each work-item evaluates 16 points as `float16` vectors (PoCL does not vectorise a "
          "long kernel across work-items itself); fields with an operation that has no vector "
          "form (grid reads) take the scalar kernel, one work-item per point; min/max unguarded as "
          "in C (range test, lanes outside through the scalar function).",
          f"- **{SCALAR_CL}**: the same backend with `VDSL_OPENCL_SIMD=0`, the scalar `_batch` "
          "kernel, one work-item per point (what the opencl row ran before the SIMD kernel; the "
          "default on GPUs).",
          ""]
    if notes:
        L += ["Notes from this run:", ""] + [f"- {x}" for x in notes] + [""]
    return "\n".join(L)


def main(quick: bool = False, out_dir=None, docs=None):
    """Run the benchmark; write fields_bench.csv / .md to out_dir (if given); print the table."""
    import os
    import tempfile
    # compile times are cold: a fresh build cache for this run
    os.environ["VDSL_CACHE_DIR"] = tempfile.mkdtemp(prefix="vdsl-bench-cache-")
    os.environ.setdefault("POCL_KERNEL_CACHE", "0")   # and PoCL's own cache of built kernels
    rows: list = []
    notes: list = []
    mach = machine()
    print(machine_line(), file=sys.stderr, flush=True)
    load0 = load_line()
    pro = bench_prospero(quick, rows, notes)
    pro["load"] = f"{load0} at the start, {load_line()} at the end of the Prospero section"
    pyro = bench_pyro(quick, rows, notes)
    md = to_markdown(mach, pro, pyro, notes)
    print(md)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "fields_bench.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["section", "evaluator", "metric", "value", "unit", "note"])
            w.writerows(rows)
        (out / "fields_bench.md").write_text(md + "\n")
    if docs is not None:
        write_section(Path(docs), md)
    return rows, md


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="256² Prospero without compiled brute force, 1e5 pyro points")
    ap.add_argument("--out-dir", default=None)
    ap.add_argument("--docs", default=None, help="replace the '## Fields' section of this file")
    a = ap.parse_args()
    main(a.quick, a.out_dir, a.docs)
