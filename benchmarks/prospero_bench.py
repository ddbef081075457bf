"""Prospero with interval tiles (not a test): render time at N x N, statistics, optional image.

    .venv/bin/python benchmarks/prospero_bench.py [--n 1024] [--repeats 20] [--threads 2]
                                                  [--sizes 128,32,8] [--pgm out.pgm] [--no-peer]

It prints the machine line and, measured in the same run, the plain-gcc peer (`gcc_peer`):
the .vm translated to straight-line C here, built with gcc -O3 -march=native -ffast-math
-fopenmp, its frame on all cores.

The figures of docs/performance.md ("Fields") come from benchmarks/fields_bench.py, which
calls `tile_timings` below.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks._machine import load_line, machine_line  # noqa: E402
from vdsl.core.resources import shared_data  # noqa: E402

PROSPERO = shared_data("prospero", "prospero.vm")   # ../shared/data, or $VDSL_SHARED_DATA


def load(path: Path = PROSPERO):
    import vdsl
    if not path.is_file():
        raise SystemExit(f"{path} is absent: put the shared data at ../shared/data beside the "
                         f"checkout or set $VDSL_SHARED_DATA")
    return vdsl.import_vm(path)


def tile_timings(prog, n: int = 1024, repeats: int = 20, threads=(1, 2), sizes=None) -> dict:
    """Median / min wall time per thread count (after a warm-up), CPU time of 1 thread, the mask
    and the render statistics."""
    from vdsl.backends import tiles
    sizes = tuple(sizes or tiles.DEFAULT_SIZES)
    t0 = time.perf_counter()
    r = tiles.TileRenderer(prog, sizes=sizes)
    build_s = time.perf_counter() - t0
    mask = r.render(n, stats=True)
    out = {"n": n, "repeats": repeats, "sizes": sizes, "tape_len": len(r.tape), "ssa_ops": r.tape.ssa_ops,
           "build_s": build_s, "mask": mask, "stats": r.last_stats, "wall": {}, "cpu1": None}
    buf = np.empty((n, n), np.uint8)
    for th in threads:
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            r.render(n, threads=th, out=buf)
            times.append(time.perf_counter() - t)
        assert np.array_equal(buf, mask)
        out["wall"][th] = (statistics.median(times), min(times))
    cpu = []
    for _ in range(repeats):
        c = time.thread_time()
        r.render(n, threads=1, out=buf)
        cpu.append(time.thread_time() - c)
    out["cpu1"] = (statistics.median(cpu), min(cpu))
    return out


# ---- the plain-gcc peer ------------------------------------------------------------------------
# The yardstick of the Prospero figures: the .vm file translated here, one C statement per
# instruction, by this benchmark itself (not vdsl's code generator, so that the peer measures
# what a user gets from gcc on straight-line code), and built with what a C programmer would
# use. Its row loop runs on all cores (OpenMP), its pixel loop is left to gcc's vectoriser.

PEER_FLAGS = ["-O3", "-march=native", "-ffast-math", "-fopenmp", "-shared", "-fPIC"]
# Compiled with PEER_FLAGS, linked without -ffast-math: gcc 12 links crtfastmath.o into a
# -ffast-math shared library, whose constructor sets flush-to-zero and denormals-are-zero in
# MXCSR for the whole process that loads it, which would change every later float result in
# the benchmark (and in a test process: hypothesis then refuses subnormals).
PEER_LINK = ["-shared", "-fopenmp"]
_VM_C = {"add": "{0} + {1}", "sub": "{0} - {1}", "mul": "{0} * {1}", "div": "{0} / {1}",
         "max": "fmaxf({0}, {1})", "min": "fminf({0}, {1})", "neg": "-{0}", "square": "{0} * {0}",
         "sqrt": "sqrtf({0})", "abs": "fabsf({0})", "exp": "expf({0})", "ln": "logf({0})",
         "sin": "sinf({0})", "cos": "cosf({0})"}


def vm_to_c(path: Path = PROSPERO) -> tuple[str, int]:
    """C source of `void prospero_peer(int n, float *out)` (out[row * n + col], rows top to
    bottom, x, y in [-1, 1], z = 0) and the number of instructions translated. The values are
    the .vm's own: negative inside (vdsl.import_vm negates them, positive inside)."""
    body, last, count = [], None, 0
    for line in path.read_text().splitlines():
        tok = line.split()
        if not tok or tok[0].startswith("#"):
            continue
        name, op, args = "v" + tok[0].lstrip("_"), tok[1], ["v" + a.lstrip("_") for a in tok[2:]]
        if op == "const":
            rhs = repr(float(tok[2])) + "f"
        elif op.startswith("var-"):
            rhs = op[4:]
        elif op in _VM_C:
            rhs = _VM_C[op].format(*args)
        else:
            raise SystemExit(f"{path}: opcode {op!r} has no C form in the peer")
        body.append(f"        const float {name} = {rhs};")
        last, count = name, count + 1
    src = ["#include <math.h>",
           "void prospero_peer(int n, float *out) {",
           "    #pragma omp parallel for schedule(static)",
           "    for (int row = 0; row < n; ++row) {",
           "      const float y = (float)(1.0 - 2.0 * row / (n - 1)), z = 0.0f; (void)z;",
           "      for (int col = 0; col < n; ++col) {",
           "        const float x = (float)(-1.0 + 2.0 * col / (n - 1));",
           *body,
           f"        out[(long)row * n + col] = {last};",
           "      }", "    }", "}", ""]
    return "\n".join(src), count


def gcc_peer(n: int = 1024, repeats: int = 5, path: Path = PROSPERO, workdir: Path | None = None) -> dict:
    """Build the peer (cold: a fresh directory, nothing cached) and time it: compile seconds,
    the median frame over `repeats` calls on all cores, the image (n, n) float32."""
    import ctypes
    import os
    import shutil
    import subprocess
    import tempfile
    src, count = vm_to_c(path)
    tmp = Path(workdir or tempfile.mkdtemp(prefix="prospero-peer-"))
    (tmp / "peer.c").write_text(src)
    cc = os.environ.get("CC") or shutil.which("gcc") or "cc"
    cmds = [[cc, *PEER_FLAGS, "-c", str(tmp / "peer.c"), "-o", str(tmp / "peer.o")],
            [cc, *PEER_LINK, str(tmp / "peer.o"), "-o", str(tmp / "peer.so"), "-lm"]]
    t0 = time.perf_counter()
    for cmd in cmds:
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode:
            raise RuntimeError(f"the gcc peer did not build: {p.stderr[-2000:]}")
    compile_s = time.perf_counter() - t0
    lib = ctypes.CDLL(str(tmp / "peer.so"))
    lib.prospero_peer.argtypes = [ctypes.c_int, ctypes.c_void_p]
    img = np.empty((n, n), np.float32)
    lib.prospero_peer(n, img.ctypes.data)   # warm-up: OpenMP starts its threads
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        lib.prospero_peer(n, img.ctypes.data)
        times.append(time.perf_counter() - t)
    return {"compile_s": compile_s, "frame_s": statistics.median(times), "times": times, "image": img,
            "instructions": count, "source_bytes": len(src), "command": " ".join([Path(cc).name, *PEER_FLAGS])}


def write_pgm(mask: np.ndarray, path: Path) -> None:
    img = (mask.astype(np.uint8) * 255)
    with open(path, "wb") as f:
        f.write(b"P5\n%d %d\n255\n" % (img.shape[1], img.shape[0]))
        f.write(img.tobytes())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1024)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--sizes", default=None, help="tile edge per level, e.g. 128,32,8")
    ap.add_argument("--pgm", default=None, help="write the mask as a PGM image")
    ap.add_argument("--no-peer", action="store_true", help="skip the plain-gcc peer")
    args = ap.parse_args(argv)
    sizes = tuple(int(s) for s in args.sizes.split(",")) if args.sizes else None
    t0 = time.perf_counter()
    prog = load()
    import_s = time.perf_counter() - t0
    res = tile_timings(prog, args.n, args.repeats, threads=sorted({1, args.threads}), sizes=sizes)
    st = res["stats"]
    print(machine_line())
    print(f"  {load_line()}")
    if not args.no_peer:
        peer = gcc_peer(args.n)
        same = int(((peer["image"] < 0) != res["mask"].astype(bool)).sum())   # .vm: inside < 0
        print(f"Plain-gcc peer ({peer['instructions']} statements, {peer['command']}): compile "
              f"{peer['compile_s']:.1f} s, frame median of 5 {peer['frame_s'] * 1e3:.1f} ms "
              f"({same} pixels differ from the tiles' mask)")
    print(f"Prospero {args.n}x{args.n}, tiles {res['sizes']}, tape {res['tape_len']} instructions")
    print(f"  import_vm: {import_s:.2f} s (parse, fold, simplify); tile build {res['build_s']:.2f} s")
    for th, (med, mn) in res["wall"].items():
        print(f"  {th} thread(s): median {med * 1e3:.2f} ms, min {mn * 1e3:.2f} ms")
    print(f"  1 thread CPU time: median {res['cpu1'][0] * 1e3:.2f} ms")
    print(f"  inside pixels: {int(res['mask'].sum())}")
    for lvl, size in enumerate(res["sizes"]):
        print(f"  level {lvl} ({size} px): {st.tiles[lvl]} tiles, {st.filled_in[lvl]} inside, "
              f"{st.filled_out[lvl]} outside, mean tape {st.mean_tape[lvl]:.0f}")
    print(f"  pixels evaluated pointwise: {st.leaf_pixels} ({st.leaf_pixels / args.n ** 2:.1%})")
    if args.pgm:
        write_pgm(res["mask"], Path(args.pgm))
        print(f"  wrote {args.pgm}")


if __name__ == "__main__":
    main()
