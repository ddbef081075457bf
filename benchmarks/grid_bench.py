"""Grid benchmark (not a test): memory per active voxel and lookup cost, vdsl vs OpenVDB.

    .venv/bin/python benchmarks/grid_bench.py [--quick] [--out docs/performance.md] [--no-write]
        [--scenes sphere,shell] [--rounds 3] [--reps 5]

Scenes: (a) a fog sphere (density 1 - r/R, R = 0.4 N) in a 512^3 grid, (b) a narrow-band shell
(signed distance r - R where |sdf| < 3 voxels, background 3) in a 2048^3 grid. Every grid holds
the same voxels, built from the same float arithmetic. Lookups are timed in C (vdsl) and C++
(OpenVDB, ValueAccessor), never per lookup through Python: "coherent" sweeps a slab of the active
bounding box with i fastest, "random" reads 4M voxels uniform in the active bounding box (the
same coordinates for every structure). Figures are medians of repeated runs. vdsl lookups are
timed per kind (the kind's own lookup, chosen outside the loop) and generic (vdsl_grid_lookup,
dispatching per call); the library is built like the runtime (cbuild, -O2).

OpenVDB comes from Debian's libopenvdb-dev, installed here with apt-get if missing; it is never
a runtime dependency of vdsl.
"""
from __future__ import annotations

import argparse
import ctypes as C
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from vdsl.toolchain.cbuild import load_library  # noqa: E402
from vdsl.core.resources import runtime_dir  # noqa: E402
from vdsl.runtime.grid import Grid  # noqa: E402

try:                      # imported as benchmarks.<name>, or run as a script from benchmarks/
    from ._machine import write_section
except ImportError:
    from _machine import write_section

BENCH_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <time.h>
#include <math.h>
#include "grid.h"
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
float CX, CY, CZ, R, BAND = 3.0f; int MODE; /* 0 fog, 1 shell */
void field(int64_t n, const float *xyz, float *out) {
    for (int64_t p = 0; p < n; p++) {
        float dx = xyz[3*p] - CX, dy = xyz[3*p+1] - CY, dz = xyz[3*p+2] - CZ;
        float r = sqrtf(dx*dx + dy*dy + dz*dz);
        if (MODE == 0) out[p] = r < R ? 1.0f - r / R : 0.0f;
        else { float s = r - R; out[p] = fabsf(s) < BAND ? s : BAND; }
    }
}
void interval(const float *lo, const float *hi, float *out) {
    const float c[3] = {CX, CY, CZ};
    double dmin = 0, dmax = 0;
    for (int d = 0; d < 3; d++) {
        double a = lo[d] - c[d], b = hi[d] - c[d];
        double m = a > 0 ? a : (b < 0 ? -b : 0), M = fabs(a) > fabs(b) ? fabs(a) : fabs(b);
        dmin += m * m; dmax += M * M;
    }
    dmin = sqrt(dmin); dmax = sqrt(dmax);
    if (MODE == 0) {
        if (dmin >= R) { out[0] = out[1] = 0.0f; return; }
        out[0] = -1.0f; out[1] = 1.0f;
    } else {
        if (dmin - R >= BAND + 1e-3 || dmax - R <= -BAND - 1e-3) { out[0] = out[1] = BAND; return; }
        out[0] = -BAND; out[1] = BAND;
    }
}
double bench_random(const vdsl_grid *g, int64_t n, const int32_t *ijk, double *sink) {
    float s = 0; double t0 = now();
    for (int64_t p = 0; p < n; p++)
        s += vdsl_grid_lookup(&g->h, g->index, g->data, ijk[3*p], ijk[3*p+1], ijk[3*p+2]);
    double t = now() - t0; *sink += s; return t / n * 1e9;
}
double bench_coherent(const vdsl_grid *g, const int32_t *lo, const int32_t *hi, double *sink) {
    float s = 0; double t0 = now(); int64_t n = 0;
    for (int64_t k = lo[2]; k < hi[2]; k++)
        for (int64_t j = lo[1]; j < hi[1]; j++)
            for (int64_t i = lo[0]; i < hi[0]; i++) { s += vdsl_grid_lookup(&g->h, g->index, g->data, i, j, k); n++; }
    double t = now() - t0; *sink += s; return t / n * 1e9;
}
/* per-kind lookups (grid_lookup.h): the kind is chosen once, outside the loop, as a loop over
 * one grid (a marcher bound to it, generated code) would; OpenVDB's accessor is likewise
 * specialised for its tree type at compile time */
#define RANDOM_LOOP(FN) for (int64_t p = 0; p < n; p++) s += FN(&g->h, g->index, g->data, ijk[3*p], ijk[3*p+1], ijk[3*p+2])
double bench_random_kind(const vdsl_grid *g, int64_t n, const int32_t *ijk, double *sink) {
    float s = 0; double t0 = now();
    switch (g->h.kind) {
    case VDSL_GRID_SPARSE2: RANDOM_LOOP(vdsl_grid_lookup_sparse2); break;
    case VDSL_GRID_SPARSE1: RANDOM_LOOP(vdsl_grid_lookup_sparse1); break;
    default: RANDOM_LOOP(vdsl_grid_lookup_dense); break;
    }
    double t = now() - t0; *sink += s; return t / n * 1e9;
}
#define COHERENT_LOOP(FN) for (int64_t k = lo[2]; k < hi[2]; k++) for (int64_t j = lo[1]; j < hi[1]; j++) \
    for (int64_t i = lo[0]; i < hi[0]; i++) { s += FN(&g->h, g->index, g->data, i, j, k); n++; }
double bench_coherent_kind(const vdsl_grid *g, const int32_t *lo, const int32_t *hi, double *sink) {
    float s = 0; double t0 = now(); int64_t n = 0;
    switch (g->h.kind) {
    case VDSL_GRID_SPARSE2: COHERENT_LOOP(vdsl_grid_lookup_sparse2); break;
    case VDSL_GRID_SPARSE1: COHERENT_LOOP(vdsl_grid_lookup_sparse1); break;
    default: COHERENT_LOOP(vdsl_grid_lookup_dense); break;
    }
    double t = now() - t0; *sink += s; return t / n * 1e9;
}
int64_t count_active(const vdsl_grid *g) {
    int64_t n = 0;
    for (int64_t e = 0; e < g->h.data_len; e++) n += g->data[e] != g->h.background[0];
    return n;
}
"""

VDB_CPP = r"""
#include <openvdb/openvdb.h>
#include <openvdb/tools/Prune.h>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <vector>
using namespace openvdb;
static double now() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }
int main(int argc, char **argv) {
    if (argc < 11) return 2;
    int N = atoi(argv[1]), MODE = atoi(argv[2]);
    float R = atof(argv[3]), CX = atof(argv[4]), CY = atof(argv[5]), CZ = atof(argv[6]), BAND = 3.0f;
    const char *coords = argv[7]; long n = atol(argv[8]); int reps = atoi(argv[9]);
    int slab = atoi(argv[10]);
    initialize();
    float bg = MODE == 0 ? 0.0f : BAND;
    FloatGrid::Ptr grid = FloatGrid::create(bg);
    {
        auto acc = grid->getAccessor();
        const int B = 8, nb = (N + B - 1) / B;
        for (int bk = 0; bk < nb; bk++) for (int bj = 0; bj < nb; bj++) for (int bi = 0; bi < nb; bi++) {
            // same pruning as the vdsl interval callback (conservative; voxels decide)
            double dmin = 0; const double c[3] = {CX, CY, CZ}; const int b[3] = {bi, bj, bk}; double dmax = 0;
            for (int d = 0; d < 3; d++) {
                double a = b[d] * B + 0.5 - c[d], e = std::min(b[d] * B + B, N) - 0.5 - c[d];
                double m = a > 0 ? a : (e < 0 ? -e : 0), M = std::max(std::fabs(a), std::fabs(e));
                dmin += m * m; dmax += M * M;
            }
            dmin = std::sqrt(dmin); dmax = std::sqrt(dmax);
            if (MODE == 0 && dmin >= R) continue;
            if (MODE == 1 && (dmin - R >= BAND + 1e-3 || dmax - R <= -BAND - 1e-3)) continue;
            for (int k = bk * B; k < std::min(bk * B + B, N); k++)
                for (int j = bj * B; j < std::min(bj * B + B, N); j++)
                    for (int i = bi * B; i < std::min(bi * B + B, N); i++) {
                        float dx = (i + 0.5f) - CX, dy = (j + 0.5f) - CY, dz = (k + 0.5f) - CZ;
                        float r = sqrtf(dx * dx + dy * dy + dz * dz), v;
                        if (MODE == 0) v = r < R ? 1.0f - r / R : 0.0f;
                        else { float s = r - R; v = std::fabs(s) < BAND ? s : BAND; }
                        if (v != bg) acc.setValueOn(Coord(i, j, k), v);
                    }
        }
    }
    tools::prune(grid->tree());
    std::vector<int> ijk(3 * n);
    FILE *f = fopen(coords, "rb");
    if (!f || fread(ijk.data(), sizeof(int), 3 * n, f) != (size_t)(3 * n)) return 3;
    fclose(f);
    int lo[3], hi[3];
    for (int d = 0; d < 3; d++) { lo[d] = atoi(argv[11 + d]); hi[d] = atoi(argv[14 + d]); }
    std::vector<double> tr, tc; double sink = 0;
    for (int r = 0; r < reps; r++) {
        auto acc = grid->getConstAccessor();
        float s = 0; double t0 = now();
        for (long p = 0; p < n; p++) s += acc.getValue(Coord(ijk[3 * p], ijk[3 * p + 1], ijk[3 * p + 2]));
        tr.push_back((now() - t0) / n * 1e9); sink += s;
        auto acc2 = grid->getConstAccessor();
        s = 0; t0 = now(); long m = 0;
        for (int k = lo[2]; k < hi[2]; k++) for (int j = lo[1]; j < hi[1]; j++) for (int i = lo[0]; i < hi[0]; i++) {
            s += acc2.getValue(Coord(i, j, k)); m++;
        }
        tc.push_back((now() - t0) / m * 1e9); sink += s;
    }
    std::sort(tr.begin(), tr.end()); std::sort(tc.begin(), tc.end());
    printf("bytes %llu\nactive %llu\nrandom_ns %.3f\ncoherent_ns %.3f\nsink %g\n",
           (unsigned long long)grid->memUsage(), (unsigned long long)grid->activeVoxelCount(),
           tr[reps / 2], tc[reps / 2], sink);
    (void)slab;
    return 0;
}
"""


HEADERS = ("/usr/include/openvdb/openvdb.h",
           "/usr/include/boost/numeric/conversion/conversion_traits.hpp")


def ensure_openvdb() -> bool:
    if all(Path(h).exists() for h in HEADERS):
        return True
    if shutil.which("apt-get") is None:
        return False
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    subprocess.run(["apt-get", "update", "-q"], check=False, env=env)
    # libopenvdb-dev's headers need boost headers it does not depend on (Debian bookworm)
    subprocess.run(["apt-get", "install", "-y", "-q", "libopenvdb-dev", "python3-openvdb",
                    "libboost-dev"], check=False, env=env)
    return all(Path(h).exists() for h in HEADERS)


def build_vdb(tmp: Path) -> Path | None:
    src = tmp / "vdb_bench.cpp"
    src.write_text(VDB_CPP)
    exe = tmp / "vdb_bench"
    for extra in (["-lImath-3_1"], ["-lImath"], ["-lHalf"], []):
        cmd = ["g++", "-O3", "-march=native", "-std=c++17", str(src), "-o", str(exe),
               "-lopenvdb", "-ltbb", *extra, "-lpthread"]
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode == 0:
            return exe
    print(p.stderr[-3000:], file=sys.stderr)
    return None


def machine() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        model = re.search(r"Model name:\s*(.+)", out).group(1).strip()
        cpus = re.search(r"^CPU\(s\):\s*(\d+)", out, re.M).group(1)
        l2 = re.search(r"L2 cache:\s*(.+)", out)
        l3 = re.search(r"L3 cache:\s*(.+)", out)
    except Exception:
        model, cpus, l2, l3 = platform.processor(), str(os.cpu_count()), None, None
    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2 ** 30
    cc = subprocess.run(["cc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    return (f"{model}, {cpus} CPUs, {mem:.0f} GiB RAM"
            + (f", L2 {l2.group(1).strip()}" if l2 else "") + (f", L3 {l3.group(1).strip()}" if l3 else "")
            + f"; {cc}; single-threaded")


def run(quick: bool, scenes_wanted=("sphere", "shell"), rounds=None, reps=None):
    lib = load_library({"grid.c": (runtime_dir() / "grid.c").read_text(), "bench.c": BENCH_C},
                       name="grid_bench", include_dirs=[runtime_dir()])
    lib.bench_random.restype = C.c_double
    lib.bench_random.argtypes = [C.c_void_p, C.c_int64, C.c_void_p, C.POINTER(C.c_double)]
    lib.bench_coherent.restype = C.c_double
    lib.bench_coherent.argtypes = [C.c_void_p, C.c_void_p, C.c_void_p, C.POINTER(C.c_double)]
    for fn in ("bench_random_kind", "bench_coherent_kind"):
        getattr(lib, fn).restype = C.c_double
    lib.bench_random_kind.argtypes = lib.bench_random.argtypes
    lib.bench_coherent_kind.argtypes = lib.bench_coherent.argtypes
    lib.count_active.restype = C.c_int64
    lib.count_active.argtypes = [C.c_void_p]
    field = C.cast(lib.field, C.c_void_p).value
    interval = C.cast(lib.interval, C.c_void_p).value
    have_vdb = ensure_openvdb()
    tmp = Path(tempfile.mkdtemp(prefix="gridbench-"))
    vdb = build_vdb(tmp) if have_vdb else None
    reps = reps or (3 if quick else 5)
    rounds = rounds or (2 if quick else 3)
    nrand = 1 << (20 if quick else 22)
    scenes = [("fog sphere", 512, 0), ("narrow-band shell", 256 if quick else 2048, 1)]
    scenes = [s for s in scenes if s[0].split()[-1] in scenes_wanted]
    results = []
    rng = np.random.default_rng(0)
    sink = C.c_double(0)
    for name, N, mode in scenes:
        R = 0.4 * N
        c = (N / 2 + 0.3, N / 2 - 0.2, N / 2 + 0.1)
        for nm, v in zip(("CX", "CY", "CZ", "R"), (*c, R)):
            C.c_float.in_dll(lib, nm).value = v
        C.c_int.in_dll(lib, "MODE").value = mode
        bg = 0.0 if mode == 0 else 3.0
        ext = R + 4
        lo = np.clip(np.floor(np.array(c) - ext), 0, N).astype(np.int32)
        hi = np.clip(np.ceil(np.array(c) + ext), 0, N).astype(np.int32)
        # coherent: a 16-voxel slab through the centre (whole bbox for the small scene)
        clo, chi = lo.copy(), hi.copy()
        if mode == 1:
            clo[2] = int(c[2]) - 8
            chi[2] = int(c[2]) + 8
        ijk = np.ascontiguousarray(rng.integers(lo, hi, size=(nrand, 3)).astype(np.int32))
        coords = tmp / f"coords{N}.bin"
        ijk.tofile(coords)
        configs = [("dense", 8)] if N ** 3 * 4 < 8e9 else []
        configs += [("sparse1", 4), ("sparse1", 8), ("sparse2", 4), ("sparse2", 8)]
        active = None
        grids, rows = [], []
        for kind, B in configs:
            t0 = time.perf_counter()
            g = Grid((N, N, N), kind, block=B, background=bg)
            g.stamp(field, ((0, 0, 0), (N, N, N)), blend="replace", interval=interval)
            g.shrink_to_fit()
            build = time.perf_counter() - t0
            act = lib.count_active(g.address)
            active = act if active is None else active
            assert act == active, "all structures hold the same voxels"
            grids.append(g)
            rows.append(dict(scene=name, N=N, struct=f"vdsl {kind}" + ("" if kind == "dense" else f" B={B}"),
                             bytes=g.nbytes, active=active, bpv=g.nbytes / active, blocks=g.blocks_allocated,
                             build=build, tr=[], tc=[], trg=[], tcg=[]))
        vdb_runs = []
        # rounds interleave every structure (and the OpenVDB process) so that drift on a shared
        # machine affects all alike; each figure is the median over rounds x repetitions
        for rnd in range(rounds):
            for g, row in zip(grids, rows):
                for _ in range(reps):
                    row["tr"].append(lib.bench_random_kind(g.address, nrand, ijk.ctypes.data, C.byref(sink)))
                    row["tc"].append(lib.bench_coherent_kind(g.address, clo.ctypes.data, chi.ctypes.data, C.byref(sink)))
                    row["trg"].append(lib.bench_random(g.address, nrand, ijk.ctypes.data, C.byref(sink)))
                    row["tcg"].append(lib.bench_coherent(g.address, clo.ctypes.data, chi.ctypes.data, C.byref(sink)))
            if vdb is not None:
                p = subprocess.run([str(vdb), str(N), str(mode), repr(R), *map(repr, c), str(coords),
                                    str(nrand), str(reps), "0", *map(str, clo), *map(str, chi)],
                                   capture_output=True, text=True)
                if p.returncode == 0:
                    vdb_runs.append(dict(line.split(" ", 1) for line in p.stdout.strip().splitlines()))
                else:
                    print("openvdb bench failed", p.stdout, p.stderr, file=sys.stderr)
        for g, row in zip(grids, rows):
            row["random"] = float(np.median(row.pop("tr")))
            row["coherent"] = float(np.median(row.pop("tc")))
            row["random_generic"] = float(np.median(row.pop("trg")))
            row["coherent_generic"] = float(np.median(row.pop("tcg")))
            results.append(row)
            print(row, flush=True)
            g.close()
        if vdb_runs:
            kv = vdb_runs[0]
            results.append(dict(scene=name, N=N, struct="OpenVDB 5-4-3 (C++ accessor)",
                                bytes=int(kv["bytes"]), active=int(kv["active"]),
                                bpv=int(kv["bytes"]) / int(kv["active"]),
                                random=float(np.median([float(k["random_ns"]) for k in vdb_runs])),
                                coherent=float(np.median([float(k["coherent_ns"]) for k in vdb_runs])),
                                random_generic=None, coherent_generic=None,
                                blocks=0, build=0.0))
            print(results[-1], flush=True)
    shutil.rmtree(tmp, ignore_errors=True)
    return results


def stamp_cost(reps: int = 3) -> list[dict]:
    """Stamping a small sphere into a huge grid costs the sphere's blocks, not the grid's: the
    wall time of (a) the runtime stamping a radius-40 fog sphere into a 4096^3 grid with interval
    culling over the whole box, (b) a script stamping a radius-0.05 sphere at voxel 0.002 into
    bounds of 8^3 (4000^3 voxels), compile included. The tests assert the block and evaluation
    counts (tests/runtime/test_grid.py, tests/ir/test_gridded.py); the times are measured here."""
    import vdsl
    lib = load_library({"grid.c": (runtime_dir() / "grid.c").read_text(), "bench.c": BENCH_C},
                       name="grid_bench", include_dirs=[runtime_dir()])
    field = C.cast(lib.field, C.c_void_p).value
    interval = C.cast(lib.interval, C.c_void_p).value
    for nm, v in zip(("CX", "CY", "CZ", "R"), (1000.3, 2000.7, 3000.1, 40.0)):
        C.c_float.in_dll(lib, nm).value = v
    C.c_int.in_dll(lib, "MODE").value = 0
    rows = []
    for kind in ("sparse1", "sparse2"):
        ts, blocks = [], 0
        for _ in range(reps):
            g = Grid((4096, 4096, 4096), kind, block=8)
            t0 = time.perf_counter()
            g.stamp(field, ((0, 0, 0), (4096, 4096, 4096)), blend="replace", interval=interval)
            ts.append(time.perf_counter() - t0)
            blocks = g.blocks_allocated
            g.close()
        rows.append(dict(what=f"runtime: r = 40 sphere into 4096³ {kind} B=8", seconds=float(np.median(ts)),
                         blocks=blocks))
    src = ("sdf b = sphere(radius = 0.05, center = (0.5, 0.1, -0.3))\n"
           "scalar g = stamp(ramp(b, 0, 0.01), grid = sparse(voxel = 0.002, block = 8),"
           " bounds = aabb((-4, -4, -4), (4, 4, 4)))")
    t0 = time.perf_counter()
    vdsl.loads(src).field("g", backend="c")(np.array([[0.5, 0.1, -0.3]]))
    rows.append(dict(what="script: r = 0.05 sphere into 4000³ voxels (compile + stamp + 1 call)",
                     seconds=time.perf_counter() - t0, blocks=None))
    for r in rows:
        print(r, flush=True)
    return rows


def stamp_markdown(rows) -> str:
    lines = ["### Stamping a small sphere into a huge grid", "",
             "Interval bounds decide which blocks are evaluated, so the cost is the sphere's blocks "
             "(the tests count blocks and evaluations; the times are measured here; median of 3, "
             "the script row once, its compile included).", "",
             "| stamp | seconds | blocks |", "|---|---:|---:|"]
    lines += [f"| {r['what']} | {r['seconds']:.3f} | {'–' if r['blocks'] is None else r['blocks']} |"
              for r in rows]
    return "\n".join(lines + [""])


NOTE = ("Caveat: this is a shared 2-vCPU VM; absolute figures moved by up to 2x between whole "
        "runs, so compare rows of one table (measured interleaved), not across runs.")


def to_markdown(results, mach: str) -> str:
    lines = ["## Grids", "",
             "Generated by `benchmarks/grid_bench.py` (lookups timed in C / C++; medians over interleaved rounds × runs; "
             "not a test).", "", f"Machine: {mach}.", "",
             "Memory is the structure's bytes after `shrink_to_fit` (header + index + data + block "
             "list; OpenVDB: `Grid::memUsage()`), divided by the number of active (non-background) "
             "voxels. Random: 4M voxels uniform in the active bounding box; coherent: a sweep with i "
             "fastest over the bounding box (the shell: a 16-voxel slab through the centre). Every "
             "structure holds the same voxels.", "",
             NOTE, "",
             "Lookups are timed two ways: *per-kind* calls the kind's own lookup "
             "(`vdsl_grid_lookup_sparse2` etc., the kind chosen once outside the loop, as a loop over one "
             "grid should; OpenVDB's accessor is likewise specialised at compile time), *generic* calls "
             "`vdsl_grid_lookup`, which dispatches on the kind per call. The targets are judged on "
             "per-kind, generic ratios are given too.", "",
             "| scene | structure | active voxels | MB | bytes/active voxel | random ns/lookup | coherent ns/lookup | random, generic | coherent, generic |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    fmt = lambda v: "–" if v is None else f"{v:.2f}"
    for r in results:
        lines.append(f"| {r['scene']} {r['N']}³ | {r['struct']} | {r['active']:,} | "
                     f"{r['bytes'] / 1e6:.1f} | {r['bpv']:.2f} | {r['random']:.2f} | {r['coherent']:.2f} | "
                     f"{fmt(r.get('random_generic'))} | {fmt(r.get('coherent_generic'))} |")
    lines.append("")
    # targets
    out = ["Targets:", ""]
    for scene in dict.fromkeys(r["scene"] for r in results):
        rs = [r for r in results if r["scene"] == scene]
        dense = next((r for r in rs if r["struct"] == "vdsl dense"), None)
        vdb = next((r for r in rs if r["struct"].startswith("OpenVDB")), None)
        sparse = [r for r in rs if "sparse" in r["struct"]]
        for r in sparse:
            notes = []
            if dense:
                notes.append(f"random {r['random'] / dense['random']:.2f}× dense "
                             f"({'met' if r['random'] <= 2 * dense['random'] else 'NOT met'}: ≤ 2×; "
                             f"generic {r['random_generic'] / dense['random_generic']:.2f}×)")
            if vdb:
                notes.append(f"random {r['random'] / vdb['random']:.2f}× OpenVDB, coherent "
                             f"{r['coherent'] / vdb['coherent']:.2f}× "
                             f"({'met' if r['random'] < vdb['random'] and r['coherent'] < vdb['coherent'] else 'NOT met'}: cheaper)")
                if "shell" in scene:
                    notes.append(f"memory {r['bytes'] / vdb['bytes']:.2f}× OpenVDB "
                                 f"({'met' if r['bytes'] <= vdb['bytes'] else 'NOT met'}: ≤ 1×)")
            out.append(f"- {scene}, {r['struct']}: " + "; ".join(notes))
    if not any(r["struct"] == "vdsl dense" for r in results if "shell" in r["scene"]):
        out.append("- the 2048³ dense grid (32 GiB) does not fit in this machine's memory: no dense "
                   "baseline for the shell.")
    out.append("")
    out.append("The appendix-B sparse-vs-dense *render* comparison is its own section below.")
    out.append("")
    return "\n".join(lines + out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small shell, fewer repetitions")
    ap.add_argument("--out", default=str(ROOT / "docs" / "performance.md"))
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--scenes", default="sphere,shell", help="comma list: sphere, shell")
    ap.add_argument("--rounds", type=int, default=None)
    ap.add_argument("--reps", type=int, default=None)
    a = ap.parse_args()
    res = run(a.quick, tuple(a.scenes.split(",")), a.rounds, a.reps)
    md = to_markdown(res, machine()) + "\n" + stamp_markdown(stamp_cost())
    print(md)
    if not a.no_write:
        write_section(Path(a.out), md)


if __name__ == "__main__":
    main()
