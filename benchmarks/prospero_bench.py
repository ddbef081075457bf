"""Prospero with interval tiles (not a test): render time at N x N, statistics, optional image.

    .venv/bin/python benchmarks/prospero_bench.py [--n 1024] [--repeats 20] [--threads 2]
                                                  [--sizes 128,32,8] [--pgm out.pgm]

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
    args = ap.parse_args(argv)
    sizes = tuple(int(s) for s in args.sizes.split(",")) if args.sizes else None
    t0 = time.perf_counter()
    prog = load()
    import_s = time.perf_counter() - t0
    res = tile_timings(prog, args.n, args.repeats, threads=sorted({1, args.threads}), sizes=sizes)
    st = res["stats"]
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
