"""Particles benchmarks (issue 17). `python benchmarks/particles_bench.py [WHAT ...] [--repeat N]`,
WHAT among children, spheres, fog, wisps (default: all).

children  1,000,000 children from 10,000 guides per walk algorithm (and the fills), children/s.
spheres   100,000 spheres of radius 3 voxels at random positions in the unit cube (voxel 1/1024)
          stamped by `stamp(sphere sdf, particles = P, blend = max, band = 3)` into a two-level
          sparse grid, against OpenVDB's tools::ParticlesToLevelSet (half-width 3) in the same
          run: benchmarks/peers/vdb_particles.cpp, built by `make peers` (or here). Both grids
          are compared voxel by voxel: the same active voxels, values equal to float rounding
          (vdsl is positive inside: v_vdsl = -v_openvdb). Time and peak RSS of each process.
fog       density puffs ramp(sphere) stamped with blend add and max (same spheres, radius 6).
wisps     10 million points along random filaments splatted (trilinear) into a 512x512x256
          frustum grid matching a camera.
Each side runs in its own process (peak RSS is per process); medians of --repeat runs.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PEER_SRC = ROOT / "benchmarks" / "peers" / "vdb_particles.cpp"
PEER_BIN = ROOT / "out" / "peers" / "vdb_particles"

METHODS = {
    "random_walk (cartesian)": "random_walk(step = 0.01)",
    "random_walk (correlated 0.9)": "random_walk(step = 0.01, mixin = 0.9)",
    "random_walk (spherical)": "random_walk(step = 0.01, spherical = true)",
    "levy_flight": "levy_flight(mu = 2.2, min = 0.001)",
    "directed_walk": "directed_walk(step = 0.01, direction = (0, 0, 1))",
    "surface_walk (sdf sphere)": "surface_walk(field = ball, step = 0.01)",
    "fill_walk (sdf sphere)": "fill_walk(field = ball, step = 0.01)",
    "sphere_fill": "sphere_fill(radius = 0.05)",
    "box_fill": "box_fill",
}
VOXEL = 1 / 1024
HALF_WIDTH = 3


def children(a) -> None:
    import vdsl
    rng = np.random.default_rng(0)
    g = {"position": rng.normal(size=(a.guides, 3)) * 0.3, "radius": np.full(a.guides, 0.05)}
    print(f"children: {a.guides} guides x {a.count} children")
    for label, m in METHODS.items():
        src = (f"particles g = external()\nsdf ball = sphere(radius = 1)\n"
               f"particles k = children(g, count = {a.count}, method = {m}, radius = 0.3 * radius / pow(count, 1/3))")
        times = []
        for _ in range(a.repeat):
            prog = vdsl.loads(src, particles={"g": g})
            t = time.perf_counter()
            n = len(prog.particles("k")["position"])
            times.append(time.perf_counter() - t)
        med = statistics.median(times)
        print(f"  {label:30s} {n:>9d} children  {med:7.3f} s  {n / med / 1e6:6.2f} M children/s")


def spheres(n: int, radius_voxels: float = 3.0, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.random((n, 3)), np.full(n, radius_voxels * VOXEL)


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


# ---- one measurement per process ---------------------------------------------------------------

SPHERES_SRC = """
particles spheres = external()
sdf ball = sphere(radius = 1)
scalar level = stamp(ball, particles = spheres, grid = sparse(voxel = {voxel!r}, block = {block}, levels = 2),
                     blend = max, band = {band})
"""
FOG_SRC = """
particles spheres = external()
scalar puff = ramp(sphere(radius = 1), 0, 0.5)
scalar fog = stamp(puff, particles = spheres, grid = sparse(voxel = {voxel!r}, block = {block}, levels = 2),
                   blend = {blend})
"""
WISPS_SRC = """
particles wisps = external()
scalar density = stamp(0.02, particles = wisps, splat = true, grid = frustum(res = (512, 512, 256),
                       near = 1.5, far = 4.5, eye = (0, 0, 3), look_at = (0, 0, 0), fov = 40 deg, levels = 1))
"""


def _stamp_in_process(src: str, name: str, particles: dict, out: str | None, threads: int) -> dict:
    import vdsl
    import vdsl.scene.stamping as S
    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    prog = vdsl.loads(src, particles=particles)
    rss0 = peak_rss_mb()
    S.STAMP_SECONDS[0] = 0.0
    t = time.perf_counter()
    prog.lowered(name)                                   # lowering stamps the particles
    wall = time.perf_counter() - t
    grid = [g for k, g in S._cache.items() if k[0] == "particles"][-1]
    res = dict(seconds=S.STAMP_SECONDS[0], lower_seconds=wall, peak_rss_mb=peak_rss_mb(),
               rss_before_mb=rss0, grid_mb=grid.nbytes / 2**20, blocks=grid.blocks_allocated,
               shape=list(grid.shape))
    bg = float(grid.header.background[0])
    if grid.kind != "dense":
        B = grid.block
        data = grid.data.reshape(-1, B, B, B)              # [block][k][j][i]
        first = 1 if grid.kind == "sparse2" else 0
        data = data[first:]
        active = data != bg
        res["active"] = int(active.sum())
        if out:
            # records (i, j, k int32, v float32) in OpenVDB's index space, a chunk of blocks at
            # a time (86 M voxels would not fit twice in memory)
            bc = grid.block_coords.astype(np.int64)
            org = np.array(grid.header.origin[:], np.float64)
            lattice = np.rint((org + 0.5 * VOXEL) / VOXEL).astype(np.int64)   # k * voxel centres
            rec = np.dtype([("i", "<i4"), ("j", "<i4"), ("k", "<i4"), ("v", "<f4")])
            with open(out, "wb") as fh:
                for c0 in range(0, len(data), 65536):
                    act = active[c0:c0 + 65536]
                    q, kk, jj, ii = np.nonzero(act)
                    ijk = bc[c0 + q] * B + np.stack([ii, jj, kk], 1) + lattice
                    r = np.empty(len(q), rec)
                    r["i"], r["j"], r["k"] = ijk.T
                    r["v"] = data[c0:c0 + 65536][act]
                    r.tofile(fh)
    else:
        res["active"] = int((grid.data != bg).sum())
    res["sum"] = float(np.asarray(grid.data, np.float64).sum() - (0 if grid.kind != "sparse2" else grid.data[:grid.block ** 3].sum()))
    return res


def worker(a) -> None:
    what = a.worker
    threads = a.threads
    if what in ("spheres", "fog-add", "fog-max"):
        rv = 3.0 if what == "spheres" else 6.0
        P, r = spheres(a.n, rv)
        src = (SPHERES_SRC.format(voxel=VOXEL, block=a.block, band=HALF_WIDTH) if what == "spheres"
               else FOG_SRC.format(voxel=VOXEL, block=a.block, blend=what[4:]))
        res = _stamp_in_process(src, "level" if what == "spheres" else "fog",
                                {"spheres": {"position": P, "radius": r}}, a.out, threads)
    else:
        P = wisp_points(a.n)
        res = _stamp_in_process(WISPS_SRC, "density", {"wisps": {"position": P}}, None, threads)
        res["points"] = len(P)
    print(json.dumps(res))


def wisp_points(n: int, filaments: int = 20_000, seed: int = 2) -> np.ndarray:
    """Points along correlated random-walk filaments (a wisp-like distribution), float32."""
    rng = np.random.default_rng(seed)
    per = n // filaments
    start = rng.normal(0, 0.35, (filaments, 1, 3)).astype(np.float32)
    steps = rng.normal(0, 0.004, (filaments, per, 3)).astype(np.float32)
    steps[:, :, 0] += 0.002
    return (start + np.cumsum(steps, axis=1)).reshape(-1, 3)


def run_worker(what: str, a, out: str | None = None, block: int = 4) -> dict:
    cmd = [sys.executable, __file__, "--worker", what, "--n", str(a.n if what != "wisps" else a.wisps),
           "--threads", str(a.threads), "--block", str(block)] + (["--out", out] if out else [])
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if p.returncode:
        raise RuntimeError(p.stderr[-3000:])
    return json.loads(p.stdout.strip().splitlines()[-1])


def build_peer() -> str | None:
    """The OpenVDB peer's path, building it (make peers) when missing; None with the reason
    printed when OpenVDB cannot be had."""
    if PEER_BIN.exists() and PEER_BIN.stat().st_mtime >= PEER_SRC.stat().st_mtime:
        return str(PEER_BIN)
    p = subprocess.run(["make", "-s", "peers"], cwd=ROOT, capture_output=True, text=True)
    if p.returncode or not PEER_BIN.exists():
        print("  OpenVDB peer unavailable: `make peers` failed:\n" + (p.stderr or p.stdout)[-2000:])
        return None
    return str(PEER_BIN)


def run_peer(peer: str, P, r, tmpdir: str, vdsl_voxels: str | None) -> dict:
    tmp = os.path.join(tmpdir, "spheres.f32")
    np.concatenate([P, r[:, None]], 1).astype(np.float32).tofile(tmp)
    p = subprocess.run([peer, tmp, repr(VOXEL), str(HALF_WIDTH), vdsl_voxels or "-"],
                       capture_output=True, text=True)
    if p.returncode:
        raise RuntimeError(p.stderr[-2000:])
    return json.loads(p.stdout.strip().splitlines()[-1])


def bench_spheres(a) -> None:
    print(f"spheres: {a.n} spheres of radius 3 voxels, voxel 1/1024, band 3 voxels, {a.threads} threads")
    P, r = spheres(a.n)
    peer = build_peer()
    with tempfile.TemporaryDirectory() as d:
        runs_v, runs_o = [], []
        for i in range(a.repeat):
            out = os.path.join(d, "vdsl.bin") if i == 0 and peer else None
            runs_v.append(run_worker("spheres", a, out, block=a.block))
            if peer:
                runs_o.append(run_peer(peer, P, r, d, out))
                if out:
                    o = runs_o[-1]
                    cmp = dict(vdsl_active=runs_v[-1]["active"], openvdb_active=o["active"],
                               matched=o["matched"], vdsl_only=o["vdsl_only"],
                               openvdb_only=o["active"] - o["matched"],
                               vdsl_only_on_band_edge=o["vdsl_only_on_edge"],
                               max_abs_diff=o["max_abs_diff"],
                               max_diff_in_voxels=o["max_abs_diff"] / VOXEL)
                    os.remove(out)
        med = lambda runs, k: statistics.median(x[k] for x in runs)
        print(f"  vdsl    {med(runs_v, 'seconds'):7.3f} s stamp  ({med(runs_v, 'lower_seconds'):.3f} s with compile)"
              f"  peak RSS {med(runs_v, 'peak_rss_mb'):7.1f} MB (before {med(runs_v, 'rss_before_mb'):.0f})"
              f"  grid {runs_v[0]['grid_mb']:.1f} MB  {runs_v[0]['active']} active voxels, "
              f"block {a.block}, {runs_v[0]['blocks']} blocks")
        if peer:
            print(f"  OpenVDB {med(runs_o, 'seconds'):7.3f} s         "
                  f"                    peak RSS {med(runs_o, 'peak_rss_mb'):7.1f} MB (before {med(runs_o, 'rss_before_mb'):.0f})"
                  f"  grid {runs_o[0]['mem_bytes'] / 2**20:.1f} MB  {runs_o[0]['active']} active voxels,"
                  f" {runs_o[0]['leaves']} leaves")
            print(f"  compare: {cmp}")


def bench_fog(a) -> None:
    print(f"fog: {a.n} density puffs of radius 6 voxels, voxel 1/1024, {a.threads} threads")
    for blend in ("add", "max"):
        runs = [run_worker(f"fog-{blend}", a, block=a.block) for _ in range(a.repeat)]
        med = lambda k: statistics.median(x[k] for x in runs)
        print(f"  blend {blend:4s} {med('seconds'):7.3f} s  peak RSS {med('peak_rss_mb'):7.1f} MB  "
              f"grid {runs[0]['grid_mb']:.1f} MB  {runs[0]['active']} non-zero voxels")


def bench_wisps(a) -> None:
    print(f"wisps: {a.wisps} points splatted into a 512x512x256 frustum grid, {a.threads} threads")
    runs = [run_worker("wisps", a, block=8) for _ in range(a.repeat)]
    med = lambda k: statistics.median(x[k] for x in runs)
    print(f"  {med('seconds'):7.3f} s  ({runs[0]['points'] / med('seconds') / 1e6:.1f} M points/s)  "
          f"peak RSS {med('peak_rss_mb'):7.1f} MB (before {med('rss_before_mb'):.0f})  "
          f"grid {runs[0]['grid_mb']:.1f} MB  {runs[0]['active']} non-zero voxels, total {runs[0]['sum']:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("what", nargs="*", default=["children", "spheres", "fog", "wisps"])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--guides", type=int, default=10_000)
    ap.add_argument("--count", type=int, default=100)
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--wisps", type=int, default=10_000_000)
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--block", type=int, default=4)
    ap.add_argument("--worker")
    ap.add_argument("--out")
    a = ap.parse_args()
    if a.worker:
        return worker(a)
    print(f"load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} CPUs")
    for w in a.what:
        {"children": children, "spheres": bench_spheres, "fog": bench_fog, "wisps": bench_wisps}[w](a)


if __name__ == "__main__":
    main()
